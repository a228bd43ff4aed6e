"""python experiments/ar_exposure.py [--runs table1_b12_s0_evlp_rsft,table1_b12_s0_evlp_ar]: are EVLP-AR's subgoals
worse because its own earlier image tokens mislead it (exposure bias), or already given the true ones?
Writes results/ar_exposure.json.

On held-out demo states (all 20 tasks) each run's image tokens are read two ways from the same weights:
  - free-running: `plan()`'s greedy subgoal (AR: each position after the model's own previous positions),
  - teacher-forced: the SFT forward with the true action words and, for AR, the true previous positions
    (Eq. 3's conditioning), argmax per position. For the one-pass head both are the same computation up to
    the words (its queries never see the targets), so its two rows differ only where its own words differ.
Per way: decoded PSNR against the real next frame, the share of planner positions whose every sub-id matches
the true next tokens (overall, and by quarter of the raster order), and for AR free-running the accuracy of a
position after a wrong previous one against after a right one: compounding errors show up as the gap.
The states whose greedy words are exactly right are reported apart, so the words cannot explain the gap.
"""
import argparse
import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402


def scores(tok, cfg, ids, b, rows):
    """ids (B, N, n_sub) -> PSNR and position accuracy over the selected rows."""
    ok = (ids == b["tgt_next"]).all(-1)[rows]                              # (R, N): whole position right
    gen = evlp.to_u8(tok.decode(evlp.targets_to_ids(ids[rows], cfg)))
    quarters = ok.float().view(len(ok), 4, -1).mean((0, 2))
    return {"psnr": float(evlp.psnr(gen, evlp.to_u8(b["x_next"][rows])).mean()), "position_acc": float(ok.float().mean()),
            "position_acc_by_quarter": [float(q) for q in quarters]}


def after_error(ids, b, rows):
    """AR free-running: P(position i right | position i-1 wrong) and P(... | i-1 right)."""
    ok = (ids == b["tgt_next"]).all(-1)[rows]
    prev, cur = ok[:, :-1].flatten(), ok[:, 1:].flatten()
    return {"acc_after_wrong": float(cur[~prev].float().mean()), "acc_after_right": float(cur[prev].float().mean())}


@torch.no_grad()
def exposure(run, n=256):
    _, cfg, (tok, _, model, _) = evlp.load_run(run, until="planner")
    model.eval()
    _, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
    b = evlp.heldout_batch(evlp.add_image_targets(V, tok, cfg), n)
    act, free = model.plan(b["x_t"], b["instr"], k=1, greedy=True, text=cfg.plan_text, image=True)
    _, logits = evlp.sft_loss(model, b)                                    # teacher-forced, true words and tokens
    forced = logits.argmax(-1)
    truth = [evlp.VOCAB.decode(a) for a in b["act"].tolist()]
    words_right = torch.tensor([evlp.VOCAB.decode(a) == t for a, t in zip(act.tolist(), truth)])
    out = {"ar": cfg.ar, "heldout_transitions": len(truth), "words_right_share": float(words_right.float().mean())}
    for name, rows in (("all", torch.ones_like(words_right)), ("words_right", words_right)):
        out[name] = {"free_running": scores(tok, cfg, free[:, 0], b, rows), "teacher_forced": scores(tok, cfg, forced, b, rows)}
        if cfg.ar:
            out[name]["free_running"].update(after_error(free[:, 0], b, rows))
            out[name]["teacher_forced"].update(after_error(forced, b, rows))
    copy = evlp.ids_to_targets(tok.encode(b["x_t"]), cfg)                  # the reference a copy of x_t gets
    out["copy_x_t"] = scores(tok, cfg, copy, b, torch.ones_like(words_right))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="table1_b12_s0_evlp_rsft,table1_b12_s0_evlp_ar")
    ap.add_argument("--out", default="results/ar_exposure.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    res = {"command": "python " + " ".join(sys.argv), "machine": evlp.machine(), "runs": {}}
    for run in args.runs.split(","):
        res["runs"][run] = r = exposure(run)
        for rows in ("all", "words_right"):
            for way, v in r[rows].items():
                print(f"{run:28s} {rows:11s} {way:14s} " + " ".join(
                    f"{k} {x:.3f}" if isinstance(x, float) else f"{k} {[round(q, 3) for q in x]}" for k, x in v.items()))
        print(f"{run:28s} copy x_t: {r['copy_x_t']}")
    json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
