"""python experiments/retry.py --runs a,b [--actors policy,oracle] [--rules greedy,retry,pick,both] [--out FILE]: how
often a failed closed-loop episode is stuck, and what a retry rule does about it (not in the paper).

A greedy planner that sees the frame it saw before plans the same step again: when that step moved nothing (a
place the policy misses, a tile that is not on the table) the episode repeats it until max_steps. For each
finished run this evaluates, on the pipeline's test episodes, the system as the pipeline does (greedy) and with
`System(retry=True)`: a row whose last step moved nothing samples its words from the planner (a visual planner:
its subgoal image) instead of taking the argmax; `pick` (`System(retry_pick=True)`, learned policies only): such a
row's policy samples its pick from its pick heatmap instead; `both`: the two at once. Each rule reports where the
failed episodes' steps went (evaluate's `noop_failed`, `undo_failed`, `progress_failed`: moved nothing, lowered the
task's progress, raised it; the rest moved something and left progress where it was). Writes results/retry.json
(resumable per run, actor and rule).
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import evlp  # noqa: E402

RULES = ("greedy", "retry", "pick", "both")   # greedy as the pipeline; sample the plan, the policy's pick, or both
KEEP = ("sr_mean", "sr_family", "valid", "exact", "psnr", *evlp.FAILED_STEPS)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="comma-separated finished run names under runs/")
    ap.add_argument("--actors", default="policy", help="policy (the run's learned policy) and / or oracle")
    ap.add_argument("--rules", default="greedy,retry", help="greedy, retry (the plan), pick (the policy's pick), both")
    ap.add_argument("--out", default="results/retry.json")
    args = ap.parse_args()
    unknown = set(args.rules.split(",")) - set(RULES)
    if unknown:
        ap.error(f"unknown --rules {sorted(unknown)}: choose from {', '.join(RULES)}")
    res = json.load(open(args.out)) if os.path.exists(args.out) else {"runs": {}}
    evlp.record_command(res)
    for run in args.runs.split(","):
        m, cfg, (tok, _, planner, pol) = evlp.load_run(run)
        for actor in args.actors.split(","):
            for rule in args.rules.split(","):
                key = f"{actor}_{rule}"
                if key in res["runs"].get(run, {}) or (actor == "oracle" and rule in ("pick", "both")):
                    continue
                options = {"retry": rule in ("retry", "both"), "retry_pick": rule in ("pick", "both")}
                system = (evlp.System.of_run(cfg, tok, planner, pol, **options) if actor == "policy" else
                          evlp.System(run, cfg, tok, planner, "oracle", text=True, image=False, **options))
                ev = evlp.evaluate(system, episodes=cfg.eval_episodes)
                res["runs"].setdefault(run, {})[key] = {k: ev[k] for k in KEEP if k in ev}
                print(f"{run} {key}: SR {ev['sr_mean']:.3f}; failed episodes' steps: moved nothing "
                      f"{ev['noop_failed']:.3f}, undid progress {ev['undo_failed']:.3f}, made progress "
                      f"{ev['progress_failed']:.3f}")
                json.dump(res, open(args.out, "w"), indent=1)
        if "policy_greedy" in res["runs"][run]:   # the pipeline's own evaluation, reproduced
            res["runs"][run]["pipeline_sr"] = m["eval"]["sr_mean"]
            json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
