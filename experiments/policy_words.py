"""python experiments/policy_words.py --runs a,b [--out FILE]: does the low-level policy read its words? (not in the paper)

The pipeline's policy metric (`evlp.policy_metrics`) gives the multimodal policy the true next frame as its goal
image, which shows which object moved and where. Here the same held-out transitions (512, all 20 tasks) are also
read with x_t as the goal image, i.e. the words alone (the policy trains with goal dropout for this): pick within
0.03 of the expert's, per family. For a policy with the absent output (`--policy_absent`), its detector on the same
transitions: P(present) > 1/2 for the demo's own words, and P(present) < 1/2 for the words with one word of the
object's name changed (`evlp.swap_object_word`, seeded) where no object on the table has the new name.
Writes results/policy_words.json (one entry per run, replaced on a rerun).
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
import verifiers  # noqa: E402  (this script's folder is on sys.path)


def rates(hit, tasks):
    return {"all": float(np.mean(hit)), **evlp.per_family(hit, tasks)} if len(hit) else {"all": float("nan")}


@torch.no_grad()
def policy_words(pol, V, n=512):
    b = evlp.heldout_batch(V, n)
    tasks = np.array(b["task"])
    out = {"transitions": len(tasks)}
    for name, goal in (("pick_goal_next", b["x_next"]), ("pick_words_only", b["x_t"])):
        pick, _ = pol.act(b["x_t"], goal, b["act"])
        out[name] = rates(((pick - b["pick"]).norm(dim=-1) < 0.03).numpy(), list(tasks))
    if pol.absent is not None:
        torch.manual_seed(0)   # the same swapped words on a rerun
        swapped, xy, rows = evlp.swap_object_word(b["act"], b["obj_name"], b["obj_xy"], 1.0)
        absent = (rows & xy[:, 0].isnan()).numpy()
        p_true = verifiers.policy_scores(pol, b["x_t"], b["act"][:, None])[:, 0].exp().numpy()
        p_swap = verifiers.policy_scores(pol, b["x_t"], swapped[:, None])[:, 0].exp().numpy()
        out["present_found"] = rates(p_true > 0.5, list(tasks))
        out["absent_found"] = rates(p_swap[absent] < 0.5, list(tasks[absent]))
        out["absent_swaps"] = int(absent.sum())
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="comma-separated finished run names under runs/")
    ap.add_argument("--out", default="results/policy_words.json")
    args = ap.parse_args()
    res = json.load(open(args.out)) if os.path.exists(args.out) else {"runs": {}}
    evlp.record_command(res)
    for run in args.runs.split(","):
        m, cfg, (_, _, _, pol) = evlp.load_run(run)
        _, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
        res["runs"][run] = r = {"policy_absent": cfg.policy_absent, "policy_steps": cfg.policy_steps,
                                "sr": m["eval"]["sr_mean"], "sr_family": m["eval"]["sr_family"],
                                "valid": m["eval"]["valid"], **policy_words(pol, V)}
        print(f"{run}: pick with the next frame {r['pick_goal_next']['all']:.3f}, words only "
              f"{r['pick_words_only']['all']:.3f}" + (f", present found {r['present_found']['all']:.3f}, absent found "
                                                      f"{r['absent_found']['all']:.3f}" if "absent_found" in r else ""))
        json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
