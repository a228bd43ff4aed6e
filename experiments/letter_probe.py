"""python experiments/letter_probe.py [--run default]: is a letter tile's letter in the planner's image features?
Writes results/letter_probe.json.

Frames of the 9 letter tasks (train seeds to fit, test seeds to score); for every letter tile, the features at
its centre are read from each stage of the planner's vision path and a linear classifier (multinomial logistic
regression) is fit to its letter (26-way) and its colour. Stages: the raw 12 x 12-pixel patch (the reference: a
linear read-out of the pixels), the spatial encoder (3 x 3 tokens around the centre), the frozen semantic encoder
(the same window), the adapter's output (the 2 x 2 planner positions nearest the centre) and the transformer's
last hidden states at those positions. "adapter input, the same 2 x 2 positions" is what the adapter sees there
(spatial + semantic features, g x g tokens per position): against the centred 3 x 3 window it shows the cost of
the glyph sitting at any offset in the positions' fixed grid; against the adapter output, the cost of the adapter.
A probe is a lower bound on what a stage holds (fit on ~11k tiles).
"""
import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402

LETTER_TASKS = [t for t, v in envs.TASKS.items() if v.family in ("shape", "orders", "spell")]


def tiles(seeds):
    """Frames of the letter tasks, their instructions and, per tile, (frame index, x, y, letter id, colour id)."""
    frames, texts, rows = [], [], []
    for task in LETTER_TASKS:
        for seed in seeds:
            env = envs.BlockWorldEnv(task)
            obs, info = env.reset(seed=seed)
            texts.append(info["instruction"])
            for o in env.objects:
                if o.kind == "letter":
                    rows.append((len(frames), o.x, o.y, ord(o.letter) - 65, list(envs.COLORS).index(o.color)))
            frames.append(obs["image"])
    x = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float() / 255
    return x, evlp._encode_texts(texts, evlp.L_INSTR), np.array(rows)


def window(fmap, rows, k):
    """(B, C, G, G) feature map -> (n_tiles, C * k * k): the k x k cells nearest each tile centre."""
    G = fmap.shape[-1]
    pad = F.pad(fmap, (k, k, k, k))
    out = []
    for f, x, y, *_ in rows:
        cx, cy = x * G - k / 2, y * G - k / 2           # top-left corner of the k x k window, in cells
        i, j = int(round(cy)) + k, int(round(cx)) + k
        out.append(pad[int(f), :, i:i + k, j:j + k].flatten())
    return torch.stack(out)


@torch.no_grad()
def encoder_features(tok, sem, x, rows):
    """Before the planner: the tokenizer's encoder (what the spatial encoder starts from) and the semantic encoder."""
    return {"pixels (12 x 12)": window(x, rows, 12), "tokenizer encoder": window(tok.features(x), rows, 3),
            "semantic encoder": window(sem.features(x * 2 - 1), rows, 3)}


@torch.no_grad()
def features(model, x, rows, instr):
    vis = model.vision
    spatial = vis.spatial(x * 2 - 1)
    semantic = vis.semantic(x * 2 - 1)
    fused = torch.cat([f for f in (spatial, semantic) if f is not None], 1)   # what the adapter convolves
    g = model.cfg.group
    tokens = vis(x)                                               # (B, N, d)
    n = int(model.cfg.n_pos ** 0.5)
    grid = lambda t: t.transpose(1, 2).reshape(len(x), -1, n, n)  # (B, N, d) -> (B, d, n, n)
    task = torch.full((len(x), 1), evlp.VOCAB.stoi["<plan>"])
    h, kinds, valid = model.context([x], task, instr)
    hidden = model.run(h, kinds, valid)[:, :model.cfg.n_pos]      # last hidden states at the image positions
    return {"pixels (12 x 12)": window(x, rows, 12), "spatial encoder": window(spatial, rows, 3),
            "semantic encoder": window(semantic, rows, 3),
            "adapter input, the same 2 x 2 positions": window(F.pixel_unshuffle(fused, g), rows, 2),
            "adapter output": window(grid(tokens), rows, 2),
            "transformer hidden": window(grid(hidden), rows, 2)}


def probe(train, y_train, test, y_test, classes, steps=300):
    """Multinomial logistic regression (Adam, weight decay) on standardized features; test accuracy."""
    mu, sd = train.mean(0), train.std(0) + 1e-5
    a, b = (train - mu) / sd, (test - mu) / sd
    lin = torch.nn.Linear(a.shape[1], classes)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-2, weight_decay=1e-3)
    ya, yb = torch.from_numpy(y_train).long(), torch.from_numpy(y_test).long()
    for _ in range(steps):
        opt.zero_grad()
        F.cross_entropy(lin(a), ya).backward()
        opt.step()
    with torch.no_grad():
        return float((lin(b).argmax(1) == yb).float().mean())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="default")
    ap.add_argument("--episodes", type=int, default=240, help="frames per task for each of fit and score")
    ap.add_argument("--encoders_only", action="store_true", help="probe the run's tokenizer and semantic encoder only")
    ap.add_argument("--untrained", action="store_true", help="the run's encoders with a freshly initialized planner")
    ap.add_argument("--width", type=int, default=0, help="with --untrained: the fresh planner's d_model")
    ap.add_argument("--out", default="results/letter_probe.json")
    args = ap.parse_args()
    torch.manual_seed(0)
    _, cfg, (tok, sem, model, _) = evlp.load_run(args.run, until="semantic" if args.encoders_only or args.untrained else "planner")
    if args.untrained:   # is the letter lost by the adapter's shape, or by what SFT trains it to keep?
        model = evlp.EVLP(evlp.replace(cfg, d_model=args.width or cfg.d_model), tok, sem).eval()
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    for row in res.setdefault("runs", {}).values():   # rows written before each said its machine
        row.setdefault("machine", res.get("machine"))
    res.update({"command": "python experiments/letter_probe.py", "machine": evlp.machine()})
    key = args.run + " (encoders)" * args.encoders_only
    key += f" (untrained planner{f', d_model {args.width}' if args.width else ''})" * args.untrained
    res["runs"][key] = out = {"command": "python " + " ".join(sys.argv), "machine": evlp.machine(), "stages": {}}
    parts = {}
    for split, seeds in (("train", range(0, 2 * args.episodes, 2)), ("test", range(10001, 10001 + 2 * args.episodes, 2))):
        x, instr, rows = tiles(seeds)
        parts[split] = (encoder_features(tok, sem, x, rows) if args.encoders_only else features(model, x, rows, instr), rows)
    (ftr, rtr), (fte, rte) = parts["train"], parts["test"]
    out["tiles"] = {"train": len(rtr), "test": len(rte)}
    out["majority_letter"] = float(np.mean(rte[:, 3] == np.bincount(rtr[:, 3].astype(int)).argmax()))
    for name in ftr:
        out["stages"][name] = {"dims": int(ftr[name].shape[1]),
                               "letter_acc": probe(ftr[name], rtr[:, 3], fte[name], rte[:, 3], 26),
                               "colour_acc": probe(ftr[name], rtr[:, 4], fte[name], rte[:, 4], len(envs.COLORS))}
        print(f"{name:20s} dims {out['stages'][name]['dims']:5d}  letter {out['stages'][name]['letter_acc']:.3f}  "
              f"colour {out['stages'][name]['colour_acc']:.3f}")
    print(f"majority letter {out['majority_letter']:.3f}; tiles fit / scored {len(rtr)} / {len(rte)}")
    json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
