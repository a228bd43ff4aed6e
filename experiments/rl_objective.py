"""python experiments/rl_objective.py [--pairs rsft:sft,...] [--seeds 0,1,2]: does RSFT raise the reward it is
trained on, and where does that gain go? Writes results/rl_objective.json.

Fig. 6 probes one number (the dynamic reward of greedy subgoals, with the planner's own words, on 128 held-out
transitions) whose spread over a run's last probes is as large as the RSFT - SFT gap. Here each planner of a pair
(an RSFT run and its SFT-only control, both from one SFT checkpoint, which is measured too) is scored on every
held-out transition and as many training transitions, in four ways:

  - teacher_sampled: K samples from the image logits given the TRUE action words (what Eq. 4 optimizes),
  - teacher_greedy:  the argmax image of those logits,
  - own_sampled:     K samples after the planner's own greedy words (model.plan, as closed-loop evaluation),
  - own_greedy:      the argmax image after its own words (Fig. 6's y-axis, evlp.heldout_reward).

The reward is the one the run trained with (evlp.make_reward_fn). Each planner sees the same random numbers, and
the differences to the control are paired per transition, with their standard error (and per family). Also the
image head's mean entropy given the true words, how many sub-ids of its argmax image moved from the SFT start, and
how many sub-ids of the greedy image after its own words differ from x_t's (how much it imagines changing), and
each difference per quartile of the transitions' reward at the SFT start (does the gain go where the start did worst)
and split by whether both planners' own words are right or both wrong.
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

WAYS = ("teacher_sampled", "teacher_greedy", "own_sampled", "own_greedy")
SPLITS = ("heldout", "train")


@torch.no_grad()
def scores(model, tok, cfg, b, k, chunk=128):
    """{way: (n,) per-transition reward (sampled: mean over the K samples)} for batch b, seeded per chunk; also
    "changed", each transition's share of sub-ids in which the own greedy image differs from x_t's tokens (how much
    it imagines changing), and "true_changed", the same share for the true next frame's tokens."""
    reward_fn = evlp.make_reward_fn(tok, cfg)
    out = {w: [] for w in (*WAYS, "changed", "true_changed")}
    for i in range(0, len(b["x_t"]), chunk):
        c = {key: v[i:i + chunk] for key, v in b.items()}
        torch.manual_seed(i)   # the same random numbers for every planner scored
        _, logits = evlp.sft_loss(model, c)                                      # (B, N, S, C) given the true words
        out["teacher_sampled"].append(reward_fn(evlp.onepass_sample(logits, k), c).mean(1))
        out["teacher_greedy"].append(reward_fn(logits.argmax(-1)[:, None], c)[:, 0])
        _, ids = model.plan(c["x_t"], c["instr"], k=k, greedy=False, text=cfg.plan_text)
        out["own_sampled"].append(reward_fn(ids, c).mean(1))
        _, ids = model.plan(c["x_t"], c["instr"], k=1, greedy=True, text=cfg.plan_text)
        out["own_greedy"].append(reward_fn(ids, c)[:, 0])
        x_t = evlp.ids_to_targets(tok.encode(c["x_t"]), cfg)                     # (B, N, S)
        out["changed"].append((ids[:, 0] != x_t).float().mean((1, 2)))
        out["true_changed"].append((c["tgt_next"] != x_t).float().mean((1, 2)))
    return {w: torch.cat(v).numpy() for w, v in out.items()}


@torch.no_grad()
def teacher_stats(model, b, chunk=128):
    """The image head given the true words: each transition's mean entropy per sub-id (nats) and its argmax sub-ids."""
    ent, top = [], []
    for i in range(0, len(b["x_t"]), chunk):
        _, logits = evlp.sft_loss(model, {key: v[i:i + chunk] for key, v in b.items()})   # (B, N, S, C)
        logp = torch.log_softmax(logits, -1)
        ent.append(-(logp.exp() * logp).sum(-1).mean((1, 2)))
        top.append(logits.argmax(-1).to(torch.uint8 if logits.shape[-1] <= 256 else torch.int32))
    return {"entropy": torch.cat(ent).numpy(), "argmax": torch.cat(top).numpy()}


@torch.no_grad()
def words_exact(model, b, chunk=256):
    """Whether the planner's own greedy action words (model.plan, as in closed loop) are each transition's true ones."""
    truth = [evlp.VOCAB.decode(a) for a in b["act"].tolist()]
    hits = []
    for i in range(0, len(truth), chunk):
        act, _ = model.plan(b["x_t"][i:i + chunk], b["instr"][i:i + chunk], text=True, image=False)
        hits += [evlp.VOCAB.decode(a) == t for a, t in zip(act.tolist(), truth[i:i + chunk])]
    return np.array(hits)


def scored_rows(D, V):
    """{split: batch} of the rows every planner is scored on: all held-out transitions and as many training ones."""
    return {"heldout": evlp.heldout_batch(V, len(V["x_t"])), "train": evlp.heldout_batch(D, len(V["x_t"]))}


def load(run, stage):
    """A finished run's config, tokenizer and the planner weights of one of its stages, with its data split."""
    cfg = run_config(run)
    _, (tok, _, model, _) = evlp.pipeline(cfg, progress=False, until="planner")   # loads the finished stages
    evlp.load_ckpt(os.path.join("runs", run, f"{stage}.pt"), {"planner": model}, cfg, "planner")
    D, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
    D, V = evlp.add_image_targets(D, tok, cfg), evlp.add_image_targets(V, tok, cfg)
    return cfg, tok, model.eval(), D, V


def run_config(run):
    return evlp.config_from_dict(json.load(open(os.path.join("runs", run, "metrics.json")))["config"])


def planner_scores(run, stage, k):
    """{split: {**scores(), **teacher_stats()}} of a run's planner stage on all its held-out transitions and as many
    training ones, cached beside the checkpoint (a shared control is scored once)."""
    keys = (*WAYS, "changed", "true_changed", "entropy", "argmax")
    path = os.path.join("runs", run, f"rl_objective_{stage}_k{k}.npz")
    z = dict(np.load(path)) if os.path.exists(path) else {}
    if any(f"{s}-{key}" not in z for s in SPLITS for key in keys):   # a cache from older code is scored again
        cfg, tok, model, D, V = load(run, stage)
        for s, b in scored_rows(D, V).items():
            z.update({f"{s}-{key}": x for key, x in {**scores(model, tok, cfg, b, k), **teacher_stats(model, b)}.items()})
        np.savez(path, **z)
    return {s: {key: z[f"{s}-{key}"] for key in keys} for s in SPLITS}


def planner_words(run, stage):
    """{split: words_exact()} of a run's planner stage on planner_scores' rows, cached beside the checkpoint."""
    path = os.path.join("runs", run, f"rl_objective_{stage}_words.npz")
    if not os.path.exists(path):
        cfg, tok, model, D, V = load(run, stage)
        np.savez(path, **{s: words_exact(model, b) for s, b in scored_rows(D, V).items()})
    z = np.load(path)
    return {s: z[s] for s in SPLITS}


def split_families(run):
    """{split: the family of each row planner_scores scores}, in its order (heldout_batch's rows)."""
    D, V = envs.split_by_episode(envs.load_npz(os.path.join("runs", run, "demos.npz")))
    out = {}
    for s, d in (("heldout", V), ("train", D)):
        rows = torch.linspace(0, len(d["task"]) - 1, len(V["task"])).round().long().numpy()
        out[s] = np.array([envs.TASKS[t].family for t in d["task"][rows]])
    return out


def summary(x, ref=None, family=None, start=None, words=None):
    """Mean of per-transition rewards and, against a control measured on the same rows, the paired difference
    (overall, per family given each row's family, and per quartile of the rows' reward at the shared start: whether
    the gain goes to the transitions the SFT checkpoint did worst on; binning on the start, not on the control, keeps
    the control's own per-row luck out of the bins), and per verdict on the planners' own words (`words`: each row's
    "both_right", "both_wrong" or "split")."""
    out = {"mean": float(x.mean())}
    if ref is not None:
        d = x - ref
        out.update(diff=float(d.mean()), diff_se=float(d.std(ddof=1) / np.sqrt(len(d))))
        if family is not None:
            out["diff_family"] = {f: float(d[family == f].mean()) for f in envs.FAMILIES if (family == f).any()}
        if start is not None:
            quartile = np.digitize(start, np.quantile(start, [0.25, 0.5, 0.75]))
            out["diff_by_start_quartile"] = [float(d[quartile == q].mean()) for q in range(4)]
        if words is not None:
            out["diff_by_words"] = {v: float(d[words == v].mean()) for v in ("both_right", "both_wrong") if (words == v).any()}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", default="fig6_s{seed}_rsft:fig6_s{seed}_sft,rsft1200_s{seed}:sft1200_s{seed}",
                    help="RSFT run:its SFT-only control, {seed} filled in from --seeds")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--k", type=int, default=8, help="samples per transition in the sampled ways")
    ap.add_argument("--out", default="results/rl_objective.json")
    ap.add_argument("--resummarize", action="store_true", help="recompute pairs already in --out from their caches")
    args = ap.parse_args()
    torch.set_num_threads(2)
    res = json.load(open(args.out)) if os.path.exists(args.out) else {}
    evlp.record_command(res).update(k=args.k, ways=list(WAYS))
    rows = res.setdefault("pairs", {})
    for seed in args.seeds.split(","):
        for pair in args.pairs.split(","):
            rl_run, ctl_run = (r.format(seed=seed) for r in pair.split(":"))
            if rl_run in rows and not args.resummarize:
                continue
            cells = {role: planner_scores(run, stage, args.k) for role, run, stage in (
                ("start", ctl_run, "planner_sft"), ("sft", ctl_run, "planner_sft_more"), ("rsft", rl_run, "planner_rsft"))}
            cfg = run_config(rl_run)
            rows[rl_run] = r = {"control": ctl_run, "seed": int(seed), "last_steps": cfg.rsft_steps,
                                "transitions": len(cells["rsft"]["heldout"]["own_greedy"]), "reward": cfg.reward,
                                "rl_weight": cfg.rl_weight, "command": rows.get(rl_run, {}).get("command", res["command"])}
            r["true_changed"] = {s: float(cells["rsft"][s]["true_changed"].mean()) for s in SPLITS}
            fam = split_families(rl_run)
            ok = {role: planner_words(run, stage) for role, run, stage in (
                ("sft", ctl_run, "planner_sft_more"), ("rsft", rl_run, "planner_rsft"))}
            verdict = {s: np.where(ok["sft"][s] & ok["rsft"][s], "both_right",
                                   np.where(~ok["sft"][s] & ~ok["rsft"][s], "both_wrong", "split")) for s in SPLITS}
            r["words_verdict"] = {s: {v: float((verdict[s] == v).mean()) for v in ("both_right", "both_wrong", "split")}
                                  for s in SPLITS}
            for role in ("start", "sft", "rsft"):   # (start - SFT binned on the start itself would regress to the mean)
                bins = lambda s, w: {"start": cells["start"][s][w], "words": verdict[s]} if role == "rsft" else {}
                r[role] = {s: {w: summary(cells[role][s][w], cells["sft"][s][w] if role != "sft" else None, fam[s],
                                          **bins(s, w)) for w in WAYS} for s in SPLITS}
                for s in SPLITS:   # how sure the head is, and how many of the greedy image's sub-ids moved from the start
                    c = cells[role][s]
                    r[role][s].update(entropy=float(c["entropy"].mean()),
                                      argmax_moved=float((c["argmax"] != cells["start"][s]["argmax"]).mean()),
                                      argmax_differs_from_sft=float((c["argmax"] != cells["sft"][s]["argmax"]).mean()),
                                      changed=float(c["changed"].mean()),
                                      **({"words_exact": float(ok[role][s].mean())} if role in ok else {}),
                                      changed_family={f: float(c["changed"][fam[s] == f].mean()) for f in envs.FAMILIES
                                                      if (fam[s] == f).any()})
            for s in SPLITS:
                print(f"{rl_run:16s} {s:8s} " + "  ".join(
                    f"{w} {r['start'][s][w]['mean']:.3f}/{r['sft'][s][w]['mean']:.3f}/{r['rsft'][s][w]['mean']:.3f}"
                    f" ({r['rsft'][s][w]['diff']:+.3f}+-{r['rsft'][s][w]['diff_se']:.3f})" for w in WAYS)
                    + "  entropy " + "/".join(f"{r[role][s]['entropy']:.3f}" for role in ("start", "sft", "rsft")))
            os.makedirs(os.path.dirname(args.out), exist_ok=True)
            json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
