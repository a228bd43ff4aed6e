"""python experiments/subgoal_regions.py [--runs vision_s0_A_full,vision_s0_query_xt]: why the dynamic reward
(Algorithm 1) and PSNR can disagree about a run's subgoal images. Writes results/subgoal_regions.json.

For greedy subgoals on held-out demo states (all 20 tasks), Algorithm 1's parts: the change regions of the real
step (B_label) and of the imagined one (B_gen), the Hungarian matches, and how often the imagined frame shows no
change at all (a copy of x_t) or more changes than the real step. Two references with the same tokenizer:
"copy x_t" (the subgoal is x_t itself) and "true next tokens" (the real next frame, encoded and decoded); and
both the subgoals and the true next tokens with the imagined changes found against x_t's own reconstruction
(`dynamic_reward(..., x_t_gen=...)`, not in the paper) instead of against x_t.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402


def regions(x_t, gen, x_next, x_t_gen=None):
    """Algorithm 1's counts and the PSNR for each (x_t, generated, real next) triple; x_t_gen: what the generated
    frame is differenced against (default x_t itself, as in the paper)."""
    rows = []
    for k, (a, g, c) in enumerate(zip(x_t, gen, x_next)):
        r, d = evlp.dynamic_reward(a, g, c, return_details=True, x_t_gen=None if x_t_gen is None else x_t_gen[k])
        rows.append({"reward": r, "psnr": float(evlp.psnr(g, c)[0]), "label": len(d["label"]), "gen": len(d["gen"]),
                     "matched": len(d["matches"]), "iou": [float(m[2]) for m in d["matches"]]})
    lab, gen_n, mat = (np.array([x[k] for x in rows]) for k in ("label", "gen", "matched"))
    ious = [i for x in rows for i in x["iou"]]
    return {"reward": float(np.mean([x["reward"] for x in rows])), "psnr": float(np.mean([x["psnr"] for x in rows])),
            "no_change_imagined": float(np.mean(gen_n == 0)), "more_changes_than_real": float(np.mean(gen_n > lab)),
            "every_real_change_matched": float(np.mean(mat == lab)), "label_regions": float(lab.mean()),
            "gen_regions": float(gen_n.mean()), "matched_regions": float(mat.mean()),
            "matched_iou": float(np.mean(ious)) if ious else None}


@torch.no_grad()
def subgoal_regions(run, n=256):
    _, cfg, (tok, _, model, _) = evlp.load_run(run, until="planner")
    _, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
    b = evlp.heldout_batch(V, n)
    _, ids = model.plan(b["x_t"], b["instr"], k=1, greedy=True, text=cfg.plan_text, image=True)
    gen = evlp.to_u8(tok.decode(evlp.targets_to_ids(ids[:, 0], cfg)))
    x_t, x_next = evlp.to_u8(b["x_t"]), evlp.to_u8(b["x_next"])
    true_next = evlp.to_u8(tok.decode(tok.encode(b["x_next"])))
    x_t_dec = evlp.to_u8(tok.decode(tok.encode(b["x_t"])))   # differencing against it cancels shared tokenizer errors
    return {"heldout_transitions": len(x_t), "subgoals": regions(x_t, gen, x_next),
            "copy_x_t": regions(x_t, x_t, x_next), "true_next_tokens": regions(x_t, true_next, x_next),
            "subgoals_vs_decoded_x_t": regions(x_t, gen, x_next, x_t_dec),
            "true_next_tokens_vs_decoded_x_t": regions(x_t, true_next, x_next, x_t_dec)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="vision_s0_A_full,vision_s0_query_xt")
    ap.add_argument("--out", default="results/subgoal_regions.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    res = {"command": "python " + " ".join(sys.argv), "machine": evlp.machine(), "runs": {}}
    for run in args.runs.split(","):
        res["runs"][run] = r = subgoal_regions(run)
        for name, v in r.items():
            if isinstance(v, dict):
                print(f"{run:24s} {name:17s} " + " ".join(f"{k} {x:.3f}" for k, x in v.items() if x is not None))
    json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
