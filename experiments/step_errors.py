"""python experiments/step_errors.py --runs a,b [--out FILE]: what each closed-loop step of the learned policy did,
set beside what the planner's words would have done (not in the paper).

Half of a failed episode's steps move an object without changing the task's progress (results/retry.json). For
every step of the pipeline's own evaluation (greedy planner, the run's multimodal policy) this records
- the words: the oracle's next step (`exact`), another step that raises progress (`valid`), a groundable step
  that does not (`wrong`), or text the env cannot ground: its object is not on the table (`no_object`), is under
  another (`covered`), its target is not there or cannot take it (`bad_target`), or it does not parse;
- whether executing the words (the oracle actor, on a copy of the env) would have raised progress;
- what the policy picked: the words' object, another object the instruction names, an object it does not name
  (moving one costs the episode: such objects must stay put), or nothing (a missed pick);
- the step's outcome: moved nothing, lowered progress, left it (`neutral`), raised it.
Counts per family, over all steps and over the failed episodes' steps, go to results/step_errors.json. Where the
words are exact, the step is also replayed from the same state with the policy given the true next frame (the
oracle's step executed) and its tokenizer reconstruction as its goal instead of the generated subgoal: how often
each raises progress separates the subgoal image's share of a missed step from the policy's own.
"""
import argparse
import copy
import json
import os
import sys
from collections import Counter

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402

WORDS = ("exact", "valid", "wrong", "no_object", "covered", "bad_target", "unparsable")
PICKS = ("words_object", "named_other", "unnamed", "nothing")
OUTCOMES = ("noop", "undo", "neutral", "progress")


def words_class(env, text):
    """(class of the words in WORDS, whether the oracle actor executing them would raise progress)."""
    expert = env.oracle_step()
    if expert is not None and text == expert[0]:
        kind = "exact"
    elif text in env.valid_actions():
        kind = "valid"
    else:
        kind = "wrong"
    try:
        g = env.ground(text)
    except envs.GroundingError as err:
        m = envs.ACTION_RE.match(" ".join(text.split())) if isinstance(text, str) else None
        if m is None:
            return "unparsable", False
        return ("no_object" if str(err) == f"no {m['obj']} on the table" else
                "covered" if str(err).startswith(f"the {m['obj']} is under") else "bad_target"), False
    if g is None:   # "done" (never the oracle's step, never valid while the task is unsolved): nothing moves
        return kind, False
    gain = copy.deepcopy(env).step(np.array([*g[0], *g[1]], np.float32))[1]
    return kind, gain > 0


def pick_class(env, text, action):
    j = env._topmost(*np.clip(action[:2], 0, 1), kinds=("block", "letter")) if action is not None else None
    if j is None:
        return "nothing"
    m = envs.ACTION_RE.match(" ".join(text.split())) if text else None
    if m is not None and env.objects[j].name == m["obj"]:
        return "words_object"
    return "named_other" if j in env.goal.named else "unnamed"


def replay_with_goal(env, pol, goal, text):
    """Does the policy raise progress from env's state given `goal` (B=1, 3, S, S) and the words `text`?"""
    x = torch.from_numpy(env.render()[None]).permute(0, 3, 1, 2).float() / 255
    pick, place = pol.act(x, goal, evlp._encode_texts([text], evlp.L_ACT))
    return copy.deepcopy(env).step(np.array([*pick[0].tolist(), *place[0].tolist()], np.float32))[1] > 0


def true_goal_steps(env, pol, tok, text):
    """For exact words: (raised with the true next frame as goal, raised with its tokenizer reconstruction)."""
    pick, place = env.ground(text)
    x_next = copy.deepcopy(env).step(np.array([*pick, *place], np.float32))[0]["image"]
    goal = torch.from_numpy(x_next[None]).permute(0, 3, 1, 2).float() / 255
    with torch.no_grad():
        recon = tok.decode(tok.encode(goal))
    return replay_with_goal(env, pol, goal, text), replay_with_goal(env, pol, recon, text)


def trace(run, tasks=None, episodes=None):
    """Evaluate a finished run as its pipeline did; returns (eval metrics, per-step rows)."""
    _, cfg, (tok, _, planner, pol) = evlp.load_run(run)
    rows = []

    def on_step(task, episode, before, after, text, action, gain, moved):
        outcome = "noop" if not moved else "undo" if gain < 0 else "progress" if gain > 0 else "neutral"
        words, words_gain = words_class(before, text)
        true_goal = true_goal_steps(before, pol, tok, text) if words == "exact" else None
        rows.append({"task": task, "episode": episode, "words": words, "words_gain": words_gain,
                     "pick": pick_class(before, text, action), "outcome": outcome, "true_goal": true_goal,
                     "success": after.is_success()})

    system = evlp.System.of_run(cfg, tok, planner, pol)
    ev = evlp.evaluate(system, tasks, episodes or cfg.eval_episodes, on_step=on_step)
    return ev, rows


def summarize(rows):
    """Counts keyed 'words|words_gain|pick|outcome', per family and pooled over all tasks, for all episodes' steps and
    for the failed episodes' steps."""
    solved = {(r["task"], r["episode"]) for r in rows if r["success"]}
    out = {}
    for scope in ("all", "failed"):
        keep = [r for r in rows if scope == "all" or (r["task"], r["episode"]) not in solved]
        by = {f: Counter() for f in (*envs.FAMILIES, "pooled")}
        for r in keep:
            key = f"{r['words']}|{int(r['words_gain'])}|{r['pick']}|{r['outcome']}"
            by[envs.TASKS[r["task"]].family][key] += 1
            by["pooled"][key] += 1
        out[scope] = {f: dict(sorted(c.items())) for f, c in by.items()}
    exact = {f: Counter() for f in (*envs.FAMILIES, "pooled")}   # the steps with exact words, every episode
    for r in rows:
        if r["true_goal"] is not None:
            for f in (envs.TASKS[r["task"]].family, "pooled"):
                exact[f].update(steps=1, raised=int(r["outcome"] == "progress"), raised_true_goal=int(r["true_goal"][0]),
                                raised_recon_goal=int(r["true_goal"][1]))
    out["exact_words"] = {f: dict(c) for f, c in exact.items()}
    return out


def share(counts, **where):
    """The share of the steps in `counts` whose key matches every field given (words, words_gain, pick, outcome)."""
    fields = ("words", "words_gain", "pick", "outcome")
    total = sum(counts.values())
    hit = sum(n for k, n in counts.items()
              if all(str(where[f]) == v for f, v in zip(fields, k.split("|")) if f in where))
    return hit / total if total else None


def shares(counts):
    """The marginal shares of each class, and what the steps that did not raise progress had been told to do."""
    stalled = {k: n for k, n in counts.items() if not k.endswith("|progress")}
    told_well = {k: n for k, n in stalled.items() if k.split("|")[1] == "1"}
    raised = {k: n for k, n in counts.items() if k.endswith("|progress")}
    neutral = {k: n for k, n in counts.items() if k.endswith("|neutral")}
    return {"steps": sum(counts.values()), **{field: {c: share(counts, **{field: c}) for c in classes}
                                              for field, classes in (("words", WORDS), ("pick", PICKS), ("outcome", OUTCOMES))},
            "words_gain": share(counts, words_gain=1),
            "stalled_told_well": share(stalled, words_gain=1),   # the words would have raised progress: the policy's miss
            "stalled_told_well_pick": {p: share(told_well, pick=p) for p in PICKS},
            "neutral_pick": {p: share(neutral, pick=p) for p in PICKS},
            "raised_told_badly": share(raised, words_gain=0)}   # the policy raised progress the words would not have


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="comma-separated finished run names under runs/")
    ap.add_argument("--out", default="results/step_errors.json")
    args = ap.parse_args()
    res = json.load(open(args.out)) if os.path.exists(args.out) else {"runs": {}}
    evlp.record_command(res).update(classes={"words": WORDS, "pick": PICKS, "outcome": OUTCOMES})
    for run in args.runs.split(","):
        if run not in res["runs"]:
            ev, rows = trace(run)
            res["runs"][run] = {"sr_mean": ev["sr_mean"], "steps": len(rows), **summarize(rows)}
        v = res["runs"][run]
        v["shares"] = {scope: {fam: shares(c) for fam, c in v[scope].items()} for scope in ("all", "failed")}
        f = v["failed"]["pooled"]
        print(f"{run}: SR {v['sr_mean']:.3f}; failed episodes' steps: words exact {share(f, words='exact'):.3f}, "
              f"would progress {share(f, words_gain=1):.3f}; picked the words' object {share(f, pick='words_object'):.3f},"
              f" an unnamed one {share(f, pick='unnamed'):.3f}, nothing {share(f, pick='nothing'):.3f}")
        json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
