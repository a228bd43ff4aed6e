"""python experiments/word_policy.py [--variants "policy=language,policy_steps=3600"]: why does the word-only policy (the language
planner's, table 1) pick the wrong place far more often than the multimodal one, given the same expert words?

Trains the low-level policy alone on runs/<run>'s demos, once per variant (evlp.Config overrides, any mode via
`policy=`), with the held-out single-step probe (`evlp.policy_metrics`: pick within 0.03, place within 0.05 of the
expert's, the expert's own action words as input) logged 9 times along its one cosine schedule: is it a budget or a
ceiling? First row: the run's multimodal policy read with its goal image replaced by x_t (the words alone; goal
dropout trains it that way half the time), measured without training. Each variant is saved as it finishes
(resumable) to results/word_policy.json.
"""
import argparse
import json
import os
import shlex
import sys
import time
from dataclasses import replace

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402
from tokenizer_budget import parse_overrides  # noqa: E402


@torch.no_grad()
def words_only(pol, V, cfg):
    """evlp.policy_metrics with x_t as the goal image: what a multimodal policy makes of the words alone."""
    return evlp.policy_metrics(pol, {**V, "x_next": V["x_t"]}, cfg)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="lr1e3_amd25", help="runs/<run> gives the demos and the multimodal policy read first")
    ap.add_argument("--variants", default="policy=language;policy=language,policy_steps=3600",
                    help="';'-separated Config overrides, one variant each")
    ap.add_argument("--out", default="results/word_policy.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    torch.set_flush_denormal(True)
    run = os.path.join("runs", args.run)
    base = evlp.config_from_dict(json.load(open(os.path.join(run, "metrics.json")))["config"])
    D, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join(run, "demos.npz"))))
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    res.update({"machine": evlp.machine(), "run": args.run})
    rows = res.setdefault("variants", {})

    def save():   # the command names every row's variant: rerun, it reproduces them all
        res["command"] = f"python experiments/word_policy.py --run {args.run} --variants " + shlex.quote(
            ";".join(k for k in rows if "curve" in rows[k]))
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        json.dump(res, open(args.out, "w"), indent=1)
    if "run_multimodal_words_only" not in rows:
        pol = evlp.Policy(base, "multimodal").eval()
        evlp.load_ckpt(os.path.join(run, "policy_multimodal.pt"), {"policy": pol}, base, "policy")
        rows["run_multimodal_words_only"] = {"with_goal": evlp.policy_metrics(pol, V, base),
                                             "words_only": words_only(pol, V, base)}
    for text in filter(None, args.variants.split(";")):
        if text in rows:
            continue
        overrides = parse_overrides(text)
        cfg = replace(base, **overrides)
        evlp.set_seed(cfg.seed)
        t0 = time.perf_counter()
        pol, m = evlp.train_policy(cfg, cfg.policy, D, probe=lambda p: evlp.policy_metrics(p, V, cfg))
        pol.eval()
        row = {"overrides": overrides, "policy_steps": cfg.policy_steps, "seconds": time.perf_counter() - t0,
               **evlp.policy_metrics(pol, V, cfg), "curve": [(s, c["pick_acc"], c["place_acc"]) for s, c in m["heldout_curve"]]}
        if cfg.policy == "multimodal":
            row["words_only"] = words_only(pol, V, cfg)
        rows[text] = row
        save()
    save()
    for name, r in rows.items():
        if "curve" in r:
            print(f"{name:40s} pick {r['pick_acc']:.3f} place {r['place_acc']:.3f} ({r['seconds']:.0f} s)  curve "
                  + " ".join(f"{s}:{p:.2f}/{q:.2f}" for s, p, q in r["curve"]))
        else:
            print(f"{name:40s} with goal: pick {r['with_goal']['pick_acc']:.3f} place {r['with_goal']['place_acc']:.3f}; "
                  f"words only: pick {r['words_only']['pick_acc']:.3f} place {r['words_only']['place_acc']:.3f}")


if __name__ == "__main__":
    main()
