"""python experiments/semantic_swap.py [--runs default,...]: does the frozen semantic encoder
read what a caption says at a place? Writes results/semantic_swap.json.

For each run's semantic encoder (loaded, not trained): held-out retrieval (evlp.semantic_metrics: top-1 among 64
random captions and among 64 of the frame's own task), how often a held-out frame's caption scores above the same
caption with one letter word swapped for another letter (captions without tiles: one colour word; 0.5 is chance),
and a linear probe of the encoder's features for a tile's letter and colour (experiments/letter_probe.py's probe,
3 x 3 tokens around the tile, fit on train-seed frames of the 9 letter tasks, scored on test seeds).
"""
import argparse
import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import envs  # noqa: E402
import evlp  # noqa: E402
import letter_probe  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="default,vision_s1_pretrain_x3,ablations_s2_A_full,vision_s0_sem_hardneg,"
                    "vision_s1_sem_hardneg,vision_s2_sem_hardneg,vision_s0_sem_hardneg_x2,"
                    "vision_s1_sem_hardneg_x2,vision_s2_sem_hardneg_x2,vision_s0_sem_x2")
    ap.add_argument("--episodes", type=int, default=240, help="probe frames per letter task for each of fit and score")
    ap.add_argument("--out", default="results/semantic_swap.json")
    args = ap.parse_args()
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    res.update({"command": "python experiments/semantic_swap.py", "machine": evlp.machine()})
    for run in args.runs.split(","):
        stored = json.load(open(os.path.join("runs", run, "metrics.json")))
        cfg = evlp.config_from_dict({**stored.get("config", {}), "name": run})
        if "config" not in stored:   # a run stopped after its semantic stage: its flags are in the stage's checkpoint
            ck = torch.load(os.path.join("runs", run, "semantic.pt"), map_location="cpu", weights_only=True)
            cfg = evlp.config_from_dict({**ck["config"], "name": run})
        _, (tok, sem, _, _) = evlp.pipeline(cfg, progress=False, until="semantic")
        _, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
        row = {"sem_hard_negatives": cfg.sem_hard_negatives, "sem_steps": cfg.sem_steps,
               **evlp.semantic_metrics(sem.eval(), V, cfg)}
        torch.manual_seed(0)
        parts = {}
        for split, seeds in (("train", range(0, 2 * args.episodes, 2)), ("test", range(10001, 10001 + 2 * args.episodes, 2))):
            x, _, rows = letter_probe.tiles(seeds)
            parts[split] = (letter_probe.encoder_features(tok, sem, x, rows)["semantic encoder"], rows)
        (ftr, rtr), (fte, rte) = parts["train"], parts["test"]
        row["probe_letter"] = letter_probe.probe(ftr, rtr[:, 3], fte, rte[:, 3], 26)
        row["probe_colour"] = letter_probe.probe(ftr, rtr[:, 4], fte, rte[:, 4], len(envs.COLORS))
        row["machine"] = evlp.machine()
        res.setdefault("runs", {})[run] = row
        print(run, {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()})
        os.makedirs(os.path.dirname(args.out), exist_ok=True)
        json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
