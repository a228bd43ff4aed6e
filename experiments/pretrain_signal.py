"""python experiments/pretrain_signal.py: when does IDM + FDM pretraining (Sec. 2.2, Eq. 1-2) beat trivial baselines?

Trains the pretraining stage alone for --steps (one cosine schedule over all of them) on runs/<run>'s demos with its
tokenizer and semantic encoder, and measures 9 times on 256 held-out transitions spread over all 20 tasks: IDM exact
match and word accuracy (teacher-forced), FDM next-frame PSNR and sub-token accuracy, split into the tokens that
change between x_t and x_t+1 and those that do not. Baselines: the most frequent action; copying x_t (pixels, and
its tokens decoded, which is what a perfect copy by the planner would give); each token slot's commonest sub-id in the
training next frames (a prior that never looks at x_t). Writes results/pretrain_signal.json.
"""
import argparse
import json
import os
import sys
import time
from dataclasses import replace

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402
from tokenizer_budget import parse_overrides  # noqa: E402


KEYS = ("idm_exact", "idm_word_acc", "idm_exact_family", "fdm_psnr", "fdm_token_acc", "fdm_token_acc_changed",
        "fdm_token_acc_unchanged")


@torch.no_grad()
def own_position_attention(model, b, cfg):
    """Per layer, the FDM's attention from each query to the x_t token at its own grid position (mean over heads,
    queries and transitions; uniform attention would give 1 / the keys a query sees), and how often that token is
    the query's most attended key: does a query find the patch it should copy?"""
    N, i, own, top, seen = cfg.n_pos, torch.arange(cfg.n_pos), [], [], []

    def probe(attn, args):   # the model's own forward: each layer's attention input and mask
        x, mask = args[0], args[1]
        if mask.dtype == torch.bool:   # as SDPA reads it; a float mask is already additive (it holds the locality bias)
            mask = torch.zeros(mask.shape).masked_fill(~mask, float("-inf"))
        q, k, _ = attn.qkv(x).view(*x.shape[:2], 3, attn.n_head, -1).permute(2, 0, 3, 1, 4)   # (B, h, T, c)
        w = (q @ k.transpose(-1, -2) * q.shape[-1] ** -0.5 + mask).softmax(-1)[:, :, -N:]
        own.append(float(w[:, :, i, i].mean()))                                          # queries are the last N
        top.append(float((w.argmax(-1) == i).float().mean()))
        seen.append((mask[:, 0, -N:] > float("-inf")).sum(-1).float())
    hooks = [blk.attn.register_forward_pre_hook(probe) for blk in model.blocks]
    model.eval()
    try:
        evlp.fdm_loss(model, b)
    finally:
        for h in hooks:
            h.remove()
        model.train()
    out = {"own_position": own, "own_is_top": top, "uniform": float((1.0 / seen[0]).mean())}
    if cfg.query_locality:   # where training took the learnable bias, per layer (mean over heads)
        out["locality_bias"] = model.locality.mean(1).tolist()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="default", help="runs/<run> gives the demos, tokenizer and semantic encoder")
    ap.add_argument("--steps", type=int, default=1200)
    ap.add_argument("--query_from_image", action="store_true", help="the copy-prior queries (evlp.Config)")
    ap.add_argument("--set", default="", help='other evlp.Config overrides, e.g. "train_spatial=false"')
    ap.add_argument("--out", default="results/pretrain_signal.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    evlp.set_seed(0)
    overrides = parse_overrides(args.set)
    cfg = replace(evlp.Config(), name=args.run, pretrain_steps=args.steps, query_from_image=args.query_from_image,
                  **overrides)
    tok, sem = evlp.Tokenizer(cfg).eval(), evlp.SemanticEncoder(cfg).eval()
    evlp.load_ckpt(f"runs/{args.run}/tokenizer.pt", {"tokenizer": tok}, cfg, "tokenizer")
    evlp.load_ckpt(f"runs/{args.run}/semantic.pt", {"semantic": sem}, cfg, "semantic")
    tok.requires_grad_(False)
    sem.requires_grad_(False)
    D, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(f"runs/{args.run}/demos.npz")))
    D, V = evlp.add_image_targets(D, tok, cfg), evlp.add_image_targets(V, tok, cfg)
    b = evlp.heldout_batch(V, 256)
    copy_targets = evlp.ids_to_targets(tok.encode(b["x_t"]), cfg)
    truth = [evlp.VOCAB.decode(a) for a in b["act"].tolist()]
    x_n = evlp.to_u8(b["x_next"])
    baselines = {"idm_most_frequent": max(truth.count(t) for t in set(truth)) / len(truth),
                 "copy_xt_psnr": float(evlp.psnr(evlp.to_u8(b["x_t"]), x_n).mean()),
                 "copy_xt_tokens_psnr": float(evlp.psnr(evlp.to_u8(tok.decode(tok.encode(b["x_t"]))), x_n).mean()),
                 "copy_xt_token_acc": float((copy_targets == b["tgt_next"]).float().mean()),
                 "true_next_tokens_psnr": float(evlp.psnr(evlp.to_u8(tok.decode(evlp.targets_to_ids(b["tgt_next"], cfg))), x_n).mean())}
    prior = torch.mode(D["tgt_next"], 0).values[None] == b["tgt_next"]   # each slot's commonest training sub-id: blind to x_t
    changed = copy_targets != b["tgt_next"]
    baselines.update({"prior_token_acc": float(prior.float().mean()), "prior_token_acc_changed": float(prior[changed].float().mean()),
                      "prior_token_acc_unchanged": float(prior[~changed].float().mean())})
    print("baselines", {k: round(v, 3) for k, v in baselines.items()})
    model = evlp.EVLP(cfg, tok, sem)
    t0 = time.perf_counter()
    probe = lambda: {k: v for k, v in evlp.planner_metrics(model, tok, V, cfg, reward=False).items() if k in KEYS}
    out = evlp.train_planner(cfg, model, D, "pretrain", args.steps, probe=probe)
    for s, m in out["heldout_curve"]:
        print(f"step {s:5d}", {k: round(v, 3) for k, v in m.items() if not isinstance(v, dict)})
    attention = own_position_attention(model, evlp.heldout_batch(V, 64), cfg)
    print("attention to the own position's x_t token", attention)
    flag = (" --query_from_image" if args.query_from_image else "") + (f' --set "{args.set}"' if args.set else "") \
        + (f" --out {args.out}" if args.out != "results/pretrain_signal.json" else "")
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    res[f"{args.run}{'_query_xt' if args.query_from_image else ''}{'_' + args.set if args.set else ''}_{args.steps}"] = {
        "command": f"python experiments/pretrain_signal.py --run {args.run} --steps {args.steps}{flag}",
        "machine": evlp.machine(), "seconds": time.perf_counter() - t0, "baselines": baselines,
        "curve": out["heldout_curve"], "loss": out["loss"][::10], "attention": attention}
    json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
