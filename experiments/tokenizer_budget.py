"""python experiments/tokenizer_budget.py [--variants "tok_steps=4000"]: is the LFQ tokenizer's 30 dB target a matter of
training budget or of capacity, and how much of the dynamic reward's noise would a better tokenizer remove?

Trains the tokenizer alone on runs/<run>'s demos, once per variant (evlp.Config overrides), and measures 9 times
along its one cosine schedule: held-out reconstruction PSNR / SSIM per family (`evlp.tokenizer_metrics`, every
held-out next frame). At the end, Algorithm 1 on 256 held-out transitions with the true next frame passed through
the tokenizer as the "imagined" one: with a perfect tokenizer it would show the real step's change regions and
score ~1 (`results/subgoal_regions.json` has it for the pipeline's tokenizers); and `partition_bound`: how many codes
the held-out patches get and the PSNR that code assignment allows. Once per file, `lookup_bound`: what a code per
patch allows with no learning at all (a table of the distinct training patches). The run's own tokenizer is the first row,
measured without training. Each variant is saved as it finishes (resumable) to
results/tokenizer_budget.json.
"""
import argparse
import json
import os
import sys
import time
from dataclasses import asdict, replace

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402
from subgoal_regions import regions  # noqa: E402


def parse_overrides(text):
    """"tok_steps=4000,tok_width=96" -> {"tok_steps": 4000, "tok_width": 96}, typed like evlp.Config's fields."""
    out = {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        if key not in evlp.Config.__dataclass_fields__:
            raise SystemExit(f"--variants: {key!r} is not an evlp.Config field")
        kind = type(getattr(evlp.Config(), key))
        out[key] = value.lower() in ("1", "true", "yes") if kind is bool else kind(value)
    return out


@torch.no_grad()
def reward_floor(tok, V, n=256):
    """Algorithm 1 with the true next frame through the tokenizer as the imagined frame."""
    b = evlp.heldout_batch(V, n)
    x_t, x_next = evlp.to_u8(b["x_t"]), evlp.to_u8(b["x_next"])
    return regions(x_t, evlp.to_u8(tok.decode(tok.encode(b["x_next"]))), x_next)


def _patches(x, f):
    """(B, 3, S, S) frames in [0, 1] -> (B * (S/f)^2, 3 f^2) uint8 rows, one per f x f patch."""
    real = evlp.to_u8(x)
    B, G = len(real), real.shape[1] // f
    return real.reshape(B, G, f, G, f, 3).transpose(0, 1, 3, 2, 4, 5).reshape(B * G * G, -1)


def _frames(patches, B, S, f):
    """The inverse of _patches: (B * (S/f)^2, 3 f^2) rows -> (B, S, S, 3) frames."""
    return patches.reshape(B, S // f, S // f, f, f, 3).transpose(0, 1, 3, 2, 4, 5).reshape(B, S, S, 3)


def _as_void(patches):
    """Each row as one opaque value, for np.unique / np.isin over whole patches."""
    return np.ascontiguousarray(patches).view(np.dtype((np.void, patches.shape[1]))).ravel()


@torch.no_grad()
def partition_bound(tok, V, cfg):
    """What the encoder's code assignment alone allows: every held-out f x f patch replaced by the mean of the
    held-out patches that got the same code (a decoder that reads one code, no context). With the 1 x 1 encoder
    a patch always gets one code, so distinct patches > codes used means patches share codes."""
    x, f = V["x_next"], cfg.tok_down
    ids = torch.cat([tok.encode(x[i:i + 256].to(cfg.device)).cpu() for i in range(0, len(x), 256)]).flatten().numpy()
    patches, B = _patches(x, f), len(x)
    codes, inv = np.unique(ids, return_inverse=True)
    sums = np.zeros((len(codes), patches.shape[1]))
    np.add.at(sums, inv, patches)
    mean = np.round(sums / np.bincount(inv)[:, None])[inv].astype(np.uint8)
    bound = evlp.psnr(_frames(patches, B, cfg.image_size, f), _frames(mean, B, cfg.image_size, f))
    fam = evlp._family_of(V["task"])
    distinct = len(np.unique(_as_void(patches)))
    return {"distinct_patches": distinct, "codes_used": len(codes), "psnr": float(bound.mean()),
            "per_family": {k: float(bound[fam == k].mean()) for k in envs.FAMILIES if (fam == k).any()}}


def lookup_bound(D, V, cfg):
    """What a code per patch allows, with no learning: a table of the distinct training patches (x_t and x_next),
    each its own code (valid while they number <= 2^tok_bits), and every held-out patch coded as itself where the
    table has it, else as its nearest (L2) table entry. A property of the demos, not of a tokenizer: reported
    beside the learned tokenizers to tell a codebook limit from a learning limit."""
    f = cfg.tok_down
    table = np.unique(_patches(torch.cat([D["x_t"], D["x_next"]]), f), axis=0)
    held = _patches(V["x_next"], f)
    seen = np.isin(_as_void(held), _as_void(table))
    rec, missing = held.copy(), np.flatnonzero(~seen)
    entries = torch.tensor(table, dtype=torch.float32)
    for i in range(0, len(missing), 4096):
        rows = missing[i:i + 4096]
        rec[rows] = table[torch.cdist(torch.tensor(held[rows], dtype=torch.float32), entries).argmin(1).numpy()]
    B, S = len(V["x_next"]), cfg.image_size
    real, recon = _frames(held, B, S, f), _frames(rec, B, S, f)
    p, fam = evlp.psnr(real, recon), evlp._family_of(V["task"])
    pooled_mse = ((real.astype(np.float64) - recon) ** 2).mean()
    pooled = float(10 * np.log10(255.0 ** 2 / pooled_mse)) if pooled_mse else 100.0   # identical: psnr's 100 dB
    return {"table_patches": len(table), "codebook": 2 ** cfg.tok_bits, "heldout_patches_seen": float(seen.mean()),
            "psnr": float(p.mean()), "psnr_median": float(np.median(p)), "psnr_pooled_mse": pooled,
            "frames_exact": float((p == 100.0).mean()), "ssim": float(evlp.ssim(real, recon).mean()),
            "per_family": {k: float(p[fam == k].mean()) for k in envs.FAMILIES if (fam == k).any()}}


def measure(tok, V, cfg):
    m = evlp.tokenizer_metrics(tok, V, cfg)
    return {"psnr": m["psnr"], "ssim": m["ssim"], "perplexity": m["perplexity"], "codes_used": m["codes_used"],
            "per_family": m["per_family"]}


def train(cfg, D, V):
    """evlp.train_tokenizer with a held-out probe every steps / 8."""
    tok, m = evlp.train_tokenizer(cfg, D, V, probe=lambda tok: measure(tok, V, cfg))
    return tok.eval(), m["heldout_curve"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="default", help="runs/<run> gives the demos and the reference tokenizer")
    ap.add_argument("--variants", default="tok_steps=4000", help="';'-separated Config overrides, one variant each")
    ap.add_argument("--out", default="results/tokenizer_budget.json", help="results file (a screen of short runs: its own)")
    args = ap.parse_args()
    torch.set_num_threads(2)
    torch.set_flush_denormal(True)
    run = os.path.join("runs", args.run)
    stored = json.load(open(os.path.join(run, "metrics.json"))).get("config")
    if stored is None:   # a run stopped after its early stages (pipeline(until=...)) has not written its config yet
        print(f"{run} is unfinished: taking it to be evlp.Config(name={args.run!r}) (its tokenizer's shape is checked)")
    base = evlp.config_from_dict(stored or {"name": args.run})
    D, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join(run, "demos.npz"))))
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    res.update({"run": args.run, "heldout_frames": len(V["x_next"])})
    evlp.record_command(res)   # `commands`: every invocation that added variants (files before session 52: `command`)
    rows = res.setdefault("variants", {})
    if "partition_bound" not in rows.get("run", {}):   # the run's own tokenizer (rows stored before the bound gain it)
        tok = evlp.Tokenizer(base).eval()
        evlp.load_ckpt(os.path.join(run, "tokenizer.pt"), {"tokenizer": tok}, base, "tokenizer")
        stored = rows.get("run") or {"overrides": {}, "tok_steps": base.tok_steps, "reward_floor": reward_floor(tok, V)}
        rows["run"] = {**stored, **measure(tok, V, base), "partition_bound": partition_bound(tok, V, base)}
    if "lookup_bound" not in res:   # the demos' own (files before session 54 gain it on their next invocation)
        res["lookup_bound"] = lookup_bound(D, V, base)
    for text in filter(None, args.variants.split(";")):
        if text in rows:
            continue
        cfg = replace(base, **parse_overrides(text))
        evlp.set_seed(cfg.seed)
        t0 = time.perf_counter()
        tok, curve = train(cfg, D, V)
        rows[text] = {"overrides": parse_overrides(text), "tok_steps": cfg.tok_steps, "seconds": time.perf_counter() - t0,
                      **curve[-1][1], "curve": curve, "reward_floor": reward_floor(tok, V),
                      "partition_bound": partition_bound(tok, V, cfg),
                      "config": {k: v for k, v in asdict(cfg).items() if k.startswith("tok_") or k in ("entropy_weight", "fg_weight")}}
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        json.dump(res, open(args.out, "w"), indent=1)
    json.dump(res, open(args.out, "w"), indent=1)
    lb = res["lookup_bound"]
    print(f"lookup table of the {lb['table_patches']} distinct training patches ({lb['codebook']} codes): "
          f"PSNR {lb['psnr']:.2f} (median {lb['psnr_median']:.2f}, pooled MSE {lb['psnr_pooled_mse']:.2f}), "
          f"SSIM {lb['ssim']:.4f}, frames exact {lb['frames_exact']:.2f}, held-out patches seen {lb['heldout_patches_seen']:.4f}")
    for name, r in rows.items():
        fl = r["reward_floor"]
        print(f"{name:28s} steps {r['tok_steps']:5d}  PSNR {r['psnr']:.2f}  SSIM {r['ssim']:.3f}  "
              + " ".join(f"{k} {v['psnr']:.1f}" for k, v in r["per_family"].items())
              + f" | true next tokens: reward {fl['reward']:.2f}, regions {fl['gen_regions']:.2f} vs real {fl['label_regions']:.2f}")


if __name__ == "__main__":
    main()
