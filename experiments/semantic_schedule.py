"""python experiments/semantic_schedule.py --seeds 0,1,2,3 --variants base,lr1e-3,warm10: which schedule makes the
SigLIP stand-in learn at every initialization? (Its 800 steps at peak LR 2e-3 with 3% warmup gave held-out caption
top-1 0.743 at seed 0 and 0.938 at seed 2 in session 22's default pipeline; early on the loss sits at the collapsed
value log(64) + 63 log(64/63) = 5.15, every image and caption embedded alike, for as long as it takes to escape.)

Trains the semantic encoder alone on runs/<run>'s demos from the pipeline's initialization at each seed (the
pipeline reseeds to seed + 1000 after the tokenizer stage, builds its semantic encoder, then train_semantic builds
the one it trains) and measures `evlp.semantic_metrics` on the held-out episodes. Writes
results/semantic_schedule.json, one row per variant x seed, saved as each finishes (a rerun skips done rows).
"""
import argparse
import json
import os
import sys
import time
from dataclasses import replace

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402

VARIANTS = {  # the semantic stage's schedule (800 steps, the default's, unless named)
    "base": {"sem_lr": 2e-3, "sem_warmup": 0.03},    # the default until session 23
    "lr1e-3": {"sem_lr": 1e-3, "sem_warmup": 0.03},
    "warm10": {"sem_lr": 2e-3, "sem_warmup": 0.1},   # the default since
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="default", help="runs/<run> gives the demos and the config")
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--variants", default="base,lr1e-3,warm10")
    ap.add_argument("--out", default="results/semantic_schedule.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    torch.set_flush_denormal(True)
    run = os.path.join("runs", args.run)
    base = evlp.config_from_dict(json.load(open(os.path.join(run, "metrics.json")))["config"])
    D, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join(run, "demos.npz"))))
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    res.update({"command": "python experiments/semantic_schedule.py --seeds S --variants V", "machine": evlp.machine()})
    rows = res.setdefault("runs", {})
    for variant in args.variants.split(","):
        for seed in map(int, args.seeds.split(",")):
            key = f"{variant}/seed{seed}"
            if key in rows:
                continue
            cfg = replace(base, seed=seed, **VARIANTS[variant])
            t0 = time.perf_counter()
            evlp.set_seed(seed + 1000)            # the pipeline's state after the tokenizer stage
            evlp.SemanticEncoder(cfg)             # the pipeline's own encoder, built before train_semantic's
            sem, _ = evlp.train_semantic(cfg, D)
            m = evlp.semantic_metrics(sem.eval(), V, cfg)
            rows[key] = {"variant": variant, "seed": seed, "overrides": VARIANTS[variant],
                         "seconds": time.perf_counter() - t0, **m}
            json.dump(res, open(args.out, "w"), indent=1)
            print(f"{key:22s} top-1 {m['retrieval_top1']:.3f} own task {m['retrieval_top1_same_task']:.3f}", flush=True)
    for v in dict.fromkeys(r["variant"] for r in rows.values()):
        tops = [r["retrieval_top1"] for r in rows.values() if r["variant"] == v]
        print(f"{v:14s} top-1 per seed " + " ".join(f"{t:.3f}" for t in tops) + f" | min {min(tops):.3f}")


if __name__ == "__main__":
    main()
