"""python experiments/semantic_steps.py [--seed 2 --steps 1600]: does the SigLIP stand-in that stayed near chance in a
run (seed 2: held-out caption top-1 0.096 after its 800 steps; seeds 0 and 1: 0.93-0.94) learn later, or never?

Trains the semantic encoder alone on runs/<run>'s demos from the initialization the pipeline had at that seed
before c764915 reseeded after every stage (the same torch draws: it built two tokenizers, its own and the one
train_tokenizer trains, then its semantic encoder, before train_semantic builds the one it trains), with session
22's 3% warmup, `--steps` steps on one cosine schedule, and measures held-out retrieval
(`evlp.semantic_metrics`: top-1 among 64 random captions and among 64 of the frame's own task) 9 times along it.
Writes results/semantic_steps.json (one row per seed x steps, resumable).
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


def train(cfg, D, V):
    """evlp.train_semantic from the pipeline's initialization before c764915, with a held-out probe every steps / 8."""
    evlp.set_seed(cfg.seed)
    evlp.Tokenizer(cfg), evlp.Tokenizer(cfg), evlp.SemanticEncoder(cfg)   # the draws the pipeline makes first

    def probe(sem):
        m = evlp.semantic_metrics(sem, V, cfg)
        return {k: m[k] for k in ("retrieval_top1", "retrieval_top1_same_task")}
    return evlp.train_semantic(cfg, D, probe=probe)[1]["heldout_curve"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="default", help="runs/<run> gives the demos (the same at every seed)")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--steps", type=int, default=1600)
    ap.add_argument("--out", default="results/semantic_steps.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    torch.set_flush_denormal(True)
    run = os.path.join("runs", args.run)
    cfg = replace(evlp.config_from_dict(json.load(open(os.path.join(run, "metrics.json")))["config"]),
                  seed=args.seed, sem_steps=args.steps, sem_warmup=0.03)   # the warmup it studied (until session 23)
    D, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join(run, "demos.npz"))))
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    res.update({"command": "python experiments/semantic_steps.py --seed S --steps N", "machine": evlp.machine()})
    rows = res.setdefault("runs", {})
    key = f"seed{args.seed}/steps{args.steps}"
    if key not in rows:
        t0 = time.perf_counter()
        curve = train(cfg, D, V)
        rows[key] = {"seed": args.seed, "steps": args.steps, "seconds": time.perf_counter() - t0, **curve[-1][1],
                     "curve": curve}
        json.dump(res, open(args.out, "w"), indent=1)
    for k, r in rows.items():
        print(f"{k:18s} top-1 {r['retrieval_top1']:.3f} (own task {r['retrieval_top1_same_task']:.3f}) | curve "
              + " ".join(f"{s}:{m['retrieval_top1']:.2f}" for s, m in r["curve"]))


if __name__ == "__main__":
    main()
