"""python experiments/letter_sft.py --run regsem_s0 [--episodes 1000] [--steps 10800]: can the planner learn the letter
families' words when its SFT budget goes to them alone (on the run's demos, or on more)? Writes results/letter_sft.json.

The pipeline's planner names a tile that is not on the table in most letter-family plans, on training states too
(results/word_errors_train.json), so it has not learned to read the tiles at the SFT budget it shares with the block
families. This starts from the run's own IDM + FDM pretrained planner and trains the pipeline's SFT stage (same steps,
batch, schedule) on the letter families' training demos only (shape, orders, spell: about 2x the updates per letter
transition), then compares it with the run's own SFT planner (all 20 tasks) on the letter tasks: word errors on
held-out and training states, and the closed loop on the test seeds with the oracle actor executing the words.
Each letter-only entry records its command, and `seconds`: the SFT and its measurements.
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402
from word_errors import plan_parts  # noqa: E402

LETTER_FAMILIES = ("shape", "orders", "spell")


def subset(D, families):
    return evlp.batch_of(D, np.flatnonzero(np.isin(evlp._family_of(D["task"]), families)))


def measure(name, cfg, tok, model, T_raw, V_raw, tasks):
    model.eval()
    ev = evlp.evaluate(evlp.System(name, cfg, tok, model, "oracle", text=True, image=False), tasks=tasks,
                       episodes=cfg.eval_episodes)
    out = {"heldout": plan_parts(model, V_raw), "train": plan_parts(model, T_raw),
           "oracle_actor": {k: ev[k] for k in ("sr_mean", "sr_family", "valid", "exact")},
           "oracle_actor_per_task": {t: {k: v[k] for k in ("sr", "valid", "exact")} for t, v in ev["per_task"].items()}}
    print(f"{name}: oracle-actor SR {ev['sr_mean']:.3f} (LA {ev['valid']:.3f}); on the table: held-out "
          f"{out['heldout']['on_table']['all']:.2f}, train {out['train']['on_table']['all']:.2f}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="regsem_s0", help="a finished pipeline run under runs/")
    ap.add_argument("--steps", type=int, default=0, help="letter-only SFT steps (0 = the run's sft_steps)")
    ap.add_argument("--episodes", type=int, default=0,
                    help="train on this many fresh demos per letter task (0 = the run's own demos)")
    ap.add_argument("--out", default="results/letter_sft.json")
    args = ap.parse_args()
    cfg = evlp.config_from_dict(json.load(open(os.path.join("runs", args.run, "metrics.json")))["config"])
    steps = args.steps or cfg.sft_steps
    res = json.load(open(args.out)) if os.path.exists(args.out) else {"runs": {}}
    res.update(command="python " + " ".join(sys.argv), machine=evlp.machine())
    tasks = [t for t in envs.TASKS if envs.TASKS[t].family in LETTER_FAMILIES]
    raw = envs.load_npz(os.path.join("runs", args.run, "demos.npz"))
    T_raw, V_raw = (subset(d, LETTER_FAMILIES) for d in envs.split_by_episode(raw))

    out = res["runs"].setdefault(args.run, {})
    if "all_tasks_sft" not in out:   # the run's own planner after SFT on all 20 tasks (same pretraining and steps)
        _, (tok, sem, model, _) = evlp.pipeline(cfg, progress=False, until="planner_sft")
        out["all_tasks_sft"] = {"episodes": cfg.episodes, "train_rows": len(T_raw["x_t"]),   # its letter-family rows
                                "steps": cfg.sft_steps,
                                **measure(f"{args.run} SFT (all tasks)", cfg, tok, model, T_raw, V_raw, tasks)}

    # the same pretrained planner, SFT on the letter families alone
    episodes = args.episodes or cfg.episodes
    if args.episodes:   # episode e keeps its seed 2e, and split_by_episode holds out the same e (every 10th) as in the run
        T_raw = envs.split_by_episode(envs.collect(tasks, episodes, seed=0, image_size=cfg.image_size, progress=True))[0]
    _, (tok, sem, model, _) = evlp.pipeline(cfg, progress=False, until="planner_pretrain")
    T = evlp.add_image_targets(evlp.to_tensors(T_raw), tok, cfg)
    evlp.set_seed(cfg.seed + 1000 * 3)   # as the pipeline seeds its SFT stage (after three stages)
    model.train()
    t0 = evlp.time.perf_counter()
    loss = evlp.train_planner(cfg, model, T, "sft", steps)["loss"][-20:]
    v = measure(f"{args.run} SFT (letter families only, {episodes} episodes per task)", cfg, tok, model, T_raw, V_raw, tasks)
    key = f"letter_only_sft_e{episodes}" + (f"_steps{steps}" if steps != cfg.sft_steps else "")
    out[key] = {"command": res["command"], "episodes": episodes, "train_rows": len(T["x_t"]), "steps": steps,
                "seconds": evlp.time.perf_counter() - t0, "loss": loss, **v}
    json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
