"""python experiments/oracle_actor.py --runs a,b [--out FILE]: each finished run's planner words executed by the oracle
actor (env.ground), on the same test episodes as the pipeline's closed loop. Writes results/oracle_actor.json.

The pipeline's own evaluation runs the learned policy; the tables add this planner + oracle actor reading for their
systems. This does it for plain pipeline runs, so that a change to the planner's inputs can be split into its words
(this SR) and its execution (the pipeline's SR against this one).
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import evlp  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="comma-separated run names under runs/")
    ap.add_argument("--out", default="results/oracle_actor.json")
    args = ap.parse_args()
    res = json.load(open(args.out)) if os.path.exists(args.out) else {"runs": {}}
    evlp.record_command(res)
    for run in args.runs.split(","):
        m, cfg, (tok, _, planner, _) = evlp.load_run(run, until="planner")
        ev = evlp.evaluate(evlp.System(run, cfg, tok, planner, "oracle", text=True, image=False),
                           episodes=cfg.eval_episodes)
        res["runs"][run] = {"oracle_actor": {k: ev[k] for k in ("sr_mean", "sr_family", "valid", "exact")},
                            "learned_policy": {k: m["eval"][k] for k in ("sr_mean", "sr_family")}}
        print(f"{run}: oracle actor {ev['sr_mean']:.3f} (LA {ev['valid']:.3f}), learned policy {m['eval']['sr_mean']:.3f}")
        json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
