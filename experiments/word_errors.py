"""python experiments/word_errors.py [--runs default,budget_s0_long_no_last] [--split train]: which words of the
planner's held-out plans are wrong, per family. Writes results/word_errors.json. `--split train` scores the
training demos' states instead: whether the planner fits what it was trained on.

On held-out demo states (the oracle's next step is the truth), each greedy plan is split into its parts:
does it parse, does it name an object that is on the table (the state's caption lists every object), the
right object, its colour, its letter / size, and the right target; and whether its letter / size and its colour
each belong to some object on the table (both true while the object is not: it binds one object's colour to
another's letter), against the share of letters (sizes) on the table's tiles (blocks), where a letter drawn at
random would be. An object that is not on the table means the planner cannot read the scene (which colour goes
with which letter); a real but wrong object means it reads the scene and picks the wrong step. `named_*`: the rows
whose instruction names the blocks' colour (move-color-to-zone), a colour there to be copied, as the zone's is.
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402


def parts(text):
    """'pick the pink letter B and place it at the slot 1' -> (('pink', 'letter', 'B'), 'slot 1') or None."""
    m = envs.ACTION_RE.match(text)
    if m is None:
        return None
    words = m["obj"].split()
    if words[1] == "letter":                          # <colour> letter <L>
        return {"colour": words[0], "identity": words[2], "object": m["obj"], "target": m["tgt"]}
    return {"colour": words[1], "identity": words[0], "object": m["obj"], "target": m["tgt"]}   # <size> <colour> block


def scene_parts(caption):
    """The movable objects of a describe() caption, as parts() gives an action's object (target left empty)."""
    objs = []
    for clause in str(caption).split(" and "):
        w = clause.split()
        if len(w) >= 3 and (w[1] == "letter" or w[2] == "block"):
            objs.append(parts(f"pick the {' '.join(w[:3])} and place it in the top area"))
    return [o for o in objs if o is not None]


def word_errors(run, n=1024, split="heldout"):
    _, cfg, (tok, _, model, _) = evlp.load_run(run, until="planner")
    T, V = envs.split_by_episode(envs.load_npz(os.path.join("runs", run, "demos.npz")))
    return {f"{split}_transitions": min(n, len(V["task"] if split == "heldout" else T["task"])),
            **plan_parts(model, T if split == "train" else V, n)}


def plan_parts(model, demos, n=1024):
    """Greedy plans on n states spread over `demos` (envs arrays), split into parts: {part: {"all", family: rate}}."""
    raw = evlp.heldout_batch(demos, n)   # the rows' texts; the planner sees them below
    b = evlp.to_tensors(raw)
    act, _ = model.plan(b["x_t"], b["instr"], text=True, image=False)
    rows = {k: [] for k in ("exact", "parses", "on_table", "object", "colour", "identity", "target",
                            "identity_on_table", "colour_on_table", "identity_on_table_chance")}
    for a, truth, caption in zip(act.tolist(), raw["action"], raw["caption"]):
        pred, caption = evlp.VOCAB.decode(a), str(caption)
        p, t = parts(pred), parts(truth)
        rows["exact"].append(pred == truth)
        rows["parses"].append(p is not None)
        rows["on_table"].append(p is not None and p["object"] in caption)
        for k in ("object", "colour", "identity", "target"):
            rows[k].append(p is not None and p[k] == t[k])
        # reading vs binding: is the named letter / size, and the named colour, on some object of the table?
        scene = scene_parts(caption)
        for k in ("identity", "colour"):
            rows[f"{k}_on_table"].append(p is not None and any(o[k] == p[k] for o in scene))
        # ... and how often a letter (size) drawn uniformly would be: the share of them on the table's tiles (blocks)
        kind = [o for o in scene if (o["object"].split()[1] == "letter") == (t["object"].split()[1] == "letter")]
        options = envs.LETTERS if t["object"].split()[1] == "letter" else envs.SIZES
        rows["identity_on_table_chance"].append(len({o["identity"] for o in kind}) / len(options))
    out = {k: {"all": float(np.mean(v)), **evlp.per_family(v, raw["task"])} for k, v in rows.items()}
    # where the instruction itself names the blocks' colour (move-color-to-zone: "move all the {color} blocks to the
    # {zcolor} zone"), the colour is there to copy: is it copied as the target's colour is?
    named = [i for i, task in enumerate(raw["task"]) if "{color}" in envs.TASKS[str(task)].template]
    for k in ("colour", "target", "exact"):
        hits = [rows[k][i] for i in named]
        out[f"named_{k}"] = {"all": float(np.mean(hits)) if hits else None, "rows": len(hits),
                             **evlp.per_family(hits, [raw["task"][i] for i in named])}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="default,budget_s0_long_no_last")
    ap.add_argument("--split", default="heldout", choices=["heldout", "train"], help="score held-out or training states")
    ap.add_argument("--out", default="results/word_errors.json")
    args = ap.parse_args()
    res = {"command": "python " + " ".join(sys.argv), "machine": evlp.machine(), "runs": {}}
    for run in args.runs.split(","):
        res["runs"][run] = r = word_errors(run, split=args.split)
        print(run)
        print(f"{'':10s}" + "".join(f"{f:>9s}" for f in ("all", *envs.FAMILIES)))
        for k, v in r.items():
            if isinstance(v, dict):
                print(f"{k:10s}" + "".join(f"{v.get(f, float('nan')):9.2f}" for f in ("all", *envs.FAMILIES)))
    json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
