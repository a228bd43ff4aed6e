"""The paper's tables as experiments over `evlp` runs: systems x training seeds, resumable.

`python evlp.py table1 | ablations | budget | dagger | vision` (run_table), `python evlp.py compressibility`
(App. B.1), `python evlp.py fig6`, `python evlp.py subgoal_spread` and `python evlp.py soak` land here. Each
system is a set of `evlp.Config` overrides (TABLES); a system starts from the reference system's stages that it
would train identically (SHARES), so a table costs only what differs. Every system x seed result is written to
results/<table>.json as it finishes.
"""
import json
import os
import shutil
import time
from dataclasses import replace

import numpy as np
import torch

import envs
from evlp import (ARCH_FIELDS, TRAIN_FIELDS, Config, System, config_diff, config_from_dict, evaluate, heldout_batch,
                  load_run, machine, pipeline, quick, targets_to_ids, to_tensors)

BATCH24 = dict(batch=24, pretrain_steps=400, sft_steps=1800, rsft_steps=200, policy_steps=600)   # the default until session 22
BATCH12 = dict(batch=12, pretrain_steps=800, sft_steps=3600, rsft_steps=400, policy_steps=1200)   # BATCH24's samples, 2x the updates
TABLES = {  # table -> {system: Config overrides}; the first system is the reference whose stages others reuse
    "table1": {
        "evlp_rsft": dict(),
        "evlp_sft": dict(rl=False),
        "evlp_ar": dict(ar=True),                                      # autoregressive image tokens (SFT only)
        "visual_planner": dict(plan_text=False, policy="image"),       # subgoal images only (SuSIE-like)
        "language_planner": dict(generate=False, policy="language"),   # EVLP w/o Gen (EmbodiedGPT-like; table 5)
        "end_to_end": dict(policy="instruction"),                      # CLIPort-like: instruction -> pick/place
    },
    "ablations": {  # table 3, A-G; its next-state columns (FDM given x_t and the action) are table 4
        "A_full": dict(), "B_wo_en": dict(use_spatial=False), "C_wo_se": dict(use_semantic=False),
        "D_wo_idm": dict(idm=False), "E_wo_fdm": dict(fdm=False), "F_wo_rl": dict(rl=False), "G_rl_only": dict(sft=False),
    },
    "dagger": {  # not in the paper: DAgger rounds after the policy, against the same fine-tuning on demos only
        "A_full": dict(), "dagger_r2": dict(dagger_rounds=2), "control_r2": dict(dagger_rounds=2, dagger_episodes=0),
        "dagger_r4": dict(dagger_rounds=4), "control_r4": dict(dagger_rounds=4, dagger_episodes=0),
    },
    "budget": {  # not in the paper: RSFT vs SFT when SFT trains 2x and the policy 3x the default's steps
        "A_full": dict(), "long_rsft": dict(sft_steps=3600, policy_steps=1800),
        "long_sft": dict(sft_steps=3600, policy_steps=1800, rl=False),
        "long_no_last": dict(sft_steps=3600, policy_steps=1800, rsft_steps=0),   # the SFT checkpoint itself
        "long_lang": dict(sft_steps=3600, policy_steps=1800, generate=False, policy="language"),   # w/o Gen
        "long_qxt": dict(sft_steps=3600, policy_steps=1800, query_from_image=True),   # ... with the copy-prior queries
        "long_half_lr": dict(sft_steps=3600, policy_steps=1800, lr=1e-3),   # ... at half the peak LR
        "long_pre3": dict(sft_steps=3600, policy_steps=1800, pretrain_steps=1200),   # ... after 3x the pretraining
        "long_pre3_hn": dict(sft_steps=3600, policy_steps=1800, pretrain_steps=1200,   # ... on vision's sem_hardneg_x2 encoder
                             sem_hard_negatives=True, sem_steps=1600),
        "batch12": BATCH12,   # the default's samples in half-size batches: twice the updates at about the same cost
        # (the default planner does not fit its training rows)
        "batch8": dict(batch=8, pretrain_steps=1200, sft_steps=5400, rsft_steps=600, policy_steps=1800),   # ... a third: 3x the updates
        "long_pre3_b12": dict(batch=12, pretrain_steps=2400, sft_steps=7200, rsft_steps=400, policy_steps=3600),   # long_pre3's samples at 12
        "batch12_hn": dict(**BATCH12, sem_hard_negatives=True, sem_steps=1600),   # on vision's sem_hardneg_x2 encoder: do the gains add?
        "batch12_sft": dict(**BATCH12, rl=False),   # their SFT-only controls: 400 more SFT steps instead of RSFT
        "batch12_hn_sft": dict(**BATCH12, rl=False, sem_hard_negatives=True, sem_steps=1600),
    },
    "vision": {  # not in the paper: can the planner read letters when a position's adapter sees 3 x 3 tokens,
        "A_full": dict(), "adapter_k3": dict(adapter_kernel=3),
        "query_xt": dict(query_from_image=True),   # ... or when each query starts from x_t's token (a copy prior)
        "wide": dict(d_model=256),   # ... or when the backbone and the adapter's output are twice as wide
        "wide_lr": dict(d_model=256, lr=1e-3),   # ... at half the peak LR (wider nets usually want a lower one)
        "half_lr": dict(lr=1e-3),   # the default width at that LR: which of the two makes wide_lr's difference
        "quarter_lr": dict(lr=5e-4),   # ... and at a quarter of it: does the trend go on?
        "half_lr_qxt": dict(lr=1e-3, query_from_image=True),   # the two cheap levers together
        "adapter_mlp": dict(adapter_hidden=128),   # a 3x3 conv + GELU before the pooling: can it assemble a glyph?
        "pretrain_x3": dict(pretrain_steps=1200),   # IDM names the tile that moved: does 3x its pretraining teach letters?
        "pre800_sft1100": dict(pretrain_steps=800, sft_steps=1100),   # the default's cost, moved from SFT to pretraining
        "pre1200_sft400": dict(pretrain_steps=1200, sft_steps=400),   # ... all of 3x pretraining's cost moved
        "group1": dict(group=1),   # one planner position per tokenizer token (256, no pooling): 4-5x the planner's compute per step
        "sem_hardneg": dict(sem_hard_negatives=True),   # a semantic encoder trained to reject captions with one letter swapped
        "sem_hardneg_x2": dict(sem_hard_negatives=True, sem_steps=1600),   # ... for twice the steps (at 800 only one seed of three learns the swaps)
        "sem_x2": dict(sem_steps=1600),   # the control: twice the semantic steps without the hard negatives
        "caption": dict(caption_weight=1.0),   # pretraining and SFT also caption x_t: dense supervision to read every tile
    },
}
TABLES["table1_b12"] = {system: {**BATCH12, **o} for system, o in TABLES["table1"].items()}   # table 1 on batch12's schedule
TABLES["ablations_b12"] = {system: {**BATCH12, **o} for system, o in TABLES["ablations"].items()}   # ... and table 3
for table in ("table1", "ablations", "dagger", "budget", "vision"):   # trained before batch 12 became the default:
    TABLES[table] = {system: {**BATCH24, **o} for system, o in TABLES[table].items()}   # their overrides are on BATCH24
for table in TABLES:   # every table trained before the semantic warmup became 10% (session 23) and the planner's
    TABLES[table] = {system: {"sem_warmup": 0.03, "lr": 2e-3, **o} for system, o in TABLES[table].items()}   # LR 1e-3 (27)
for table in ("table1", "ablations"):   # tables 1 and 3 at session 27-54's default: the b12 tables without the two pins
    TABLES[f"{table}_lr1e3"] = {system: {k: v for k, v in o.items() if k not in ("sem_warmup", "lr")}
                                for system, o in TABLES[f"{table}_b12"].items()}
TABLES["language_policy"] = {  # not in the paper: table 1's systems (first the language planner) with their policies trained 3x as long
    "language_planner": TABLES["table1_lr1e3"]["language_planner"],
    "language_policy_x3": {**TABLES["table1_lr1e3"]["language_planner"], "policy_steps": 3600},
    "evlp_policy_x3": {**TABLES["table1_lr1e3"]["evlp_rsft"], "policy_steps": 3600},   # ... and EVLP's multimodal one
    "visual_policy_x3": {**TABLES["table1_lr1e3"]["visual_planner"], "policy_steps": 3600},   # ... the image-goal one
    "end_to_end_x3": {**TABLES["table1_lr1e3"]["end_to_end"], "policy_steps": 3600},   # ... and the end-to-end CLIPort
}
DEFAULT_27_54 = dict(tok_batch=64, sft_steps=3600)   # session 27-54's default: today's with the tokenizer's full batch
for table in TABLES:   # every table was trained before session 55 gave the quarter batch's time to SFT (sft_steps is
    TABLES[table] = {system: {**DEFAULT_27_54, **o} for system, o in TABLES[table].items()}   # pinned by BATCH12 / 24)
AT_LR1E3 = ("table1_lr1e3", "ablations_lr1e3", "language_policy")   # the tables trained at session 27-54's default config
for table in ("table1", "ablations"):   # tables 1 and 3 at today's default (session 55: 16 frames, 5,200 SFT steps)
    TABLES[f"{table}_tokb16"] = {system: {k: v for k, v in o.items() if k not in ("tok_batch", "sft_steps")}
                                 for system, o in TABLES[f"{table}_lr1e3"].items()}
AT_TODAY = ("table1_tokb16", "ablations_tokb16")   # the tables at today's default config (pin it here when it moves again)
SHARES = {  # system -> stages it takes from the reference because they are trained identically
    "evlp_sft": ("planner_pretrain.pt", "planner_sft.pt"), "F_wo_rl": ("planner_pretrain.pt", "planner_sft.pt"),
    "visual_planner": ("planner_pretrain.pt",), "G_rl_only": ("planner_pretrain.pt",),
    **{s: ("planner_pretrain.pt", "planner_sft.pt", "planner_rsft.pt") for s in ("dagger_r2", "control_r2", "dagger_r4", "control_r4")},
    "long_rsft": ("planner_pretrain.pt",),   # "[table:]system/file": from that system's run of this (or that) table, same seed
    **{s: ("planner_pretrain.pt", "long_rsft/planner_sft.pt", "long_rsft/policy_multimodal.pt") for s in ("long_sft", "long_no_last")},
    **{s: ("long_rsft/policy_multimodal.pt",) for s in ("long_qxt", "long_half_lr")},   # the policy does not depend on the planner
    "pre1200_sft400": ("pretrain_x3/planner_pretrain.pt",),
    "language_policy_x3": ("planner_pretrain.pt", "planner_sft.pt", "planner_sft_more.pt"),   # the same planner
    **{f"{s}_policy_x3": tuple(f"table1_lr1e3:{p}/planner_{t}.pt" for t in ("pretrain", "sft", "rsft"))   # table 1's planners
       for s, p in (("evlp", "evlp_rsft"), ("visual", "visual_planner"))},
    "long_pre3": ("vision:pretrain_x3/planner_pretrain.pt", "long_rsft/policy_multimodal.pt", "long_half_lr/policy_multimodal.pt"),
    "long_pre3_hn": ("vision:sem_hardneg_x2/semantic.pt", "long_pre3/policy_multimodal.pt", "long_rsft/policy_multimodal.pt"),
    "batch12_hn": ("vision:sem_hardneg_x2/semantic.pt", "batch12/policy_multimodal.pt"),
    "batch12_sft": ("batch12/planner_pretrain.pt", "batch12/planner_sft.pt", "batch12/policy_multimodal.pt"),
    "batch12_hn_sft": ("vision:sem_hardneg_x2/semantic.pt", "batch12_hn/planner_pretrain.pt", "batch12_hn/planner_sft.pt",
                       "batch12/policy_multimodal.pt"),
}
POLICY_FIELDS = ARCH_FIELDS["policy"] + TRAIN_FIELDS["policy"]   # what a fresh policy depends on
# (its initialization follows the number of stages before it: G_rl_only and long_no_last, one planner stage short,
# would draw another one training their own; the shared policy is trained identically from another draw)
SEMANTIC_FIELDS = ARCH_FIELDS["semantic"] + TRAIN_FIELDS["semantic"]   # ... and the semantic encoder
UP_TO_SFT = ("demos.npz", "tokenizer.pt", "semantic.pt", "planner_pretrain.pt", "planner_sft.pt")   # a last-stage variant's start


def run_table(table, base, seeds=(0, 1, 2), systems=None, out_path=None):
    """python evlp.py table1 | ablations: closed-loop SR of every system x seed on the same held-out test
    seeds, with the learned policy and, for systems that write actions, with the oracle actor. Each result
    is saved as it finishes; a rerun skips finished ones, so a table can be filled over several runs."""
    spec = TABLES[table]
    systems = list(spec) if systems is None else [s for s in spec if s in systems]
    out_path = out_path or f"results/{table}.json"
    res = json.load(open(out_path)) if os.path.exists(out_path) else {}
    res.update({"command": _command(table, out_path), "eval_episodes": base.eval_episodes,
                "seeds": sorted(set(res.get("seeds", [])) | set(seeds))})
    runs = res.setdefault("runs", {})
    ref = next(iter(spec))
    for seed in seeds:
        for system in sorted(systems, key=lambda s: s != ref):   # the reference first: the others reuse its stages
            key = f"{system}/seed{seed}"
            cfg = replace(base, seed=seed, name=f"{table}_s{seed}_{system}", **spec[system])
            if key in runs:
                if runs[key].get("heldout_tasks") is None and _finished(cfg.name):   # measured on the first rows:
                    # loading its stages measures them again (SR, which covered every task, is kept)
                    runs[key].update(_heldout_row(pipeline(cfg)[0], cfg))
                    _write_table(res, out_path)
                continue
            # a finished run of exactly this system is reused whole; else the reference's stages, from its own run
            # or any run with its config
            if not _reuse_finished(cfg) and system != ref:
                ref_cfg = replace(base, seed=seed, name=f"{table}_s{seed}_{ref}", **spec[ref])
                src = ref_cfg.name if os.path.isdir(os.path.join("runs", ref_cfg.name)) else _run_with_config(ref_cfg)
                for run, f in shared_stages(table, system, cfg, ref_cfg, src or ref_cfg.name):
                    _share(run, cfg.name, [f])
            m, (tok, _, planner, _) = pipeline(cfg)
            row = {k: m["eval"].get(k) for k in ("sr_mean", "sr_family", "valid", "exact", "psnr", "ssim", "reward")}
            if cfg.plan_text and cfg.policy != "instruction":   # planner + oracle actor: words alone
                ev = evaluate(System(system, cfg, tok, planner, "oracle", text=True, image=False),
                              episodes=cfg.eval_episodes)
                row["oracle_actor"] = {"sr_mean": ev["sr_mean"], "sr_family": ev["sr_family"]}
            row.update(_heldout_row(m, cfg))
            row["seconds"], row["machine"] = m["seconds"]["total"], machine()
            if "dagger_rollouts" in m:   # train-seed SR of the system each DAgger round rolled out
                row["dagger_rollouts"] = m["dagger_rollouts"]
            runs[key] = row
            _write_table(res, out_path)
    return _write_table(res, out_path)


def _heldout_row(m, cfg):
    """A table row's held-out (V) measurements, from the last planner and policy stages of a run."""
    row = {}
    last = [v for k, v in m["stages"].items() if k.startswith("planner_")]
    if last and "fdm_psnr" in last[-1]:
        row["next_state"] = {"psnr": last[-1]["fdm_psnr"], "ssim": last[-1].get("fdm_ssim")}
    if last and "plan_exact" in last[-1]:
        row["plan_exact"] = last[-1]["plan_exact"]
    pol = [v for k, v in m["stages"].items() if k.startswith("policy_")][-1]   # the last (DAgger) round's
    row["policy"] = {"mode": cfg.policy, "pick_acc": pol["pick_acc"], "place_acc": pol["place_acc"]}
    row["heldout_tasks"] = pol.get("heldout_tasks")   # None: measured on the first held-out rows (old runs)
    return row


def _finished(name):
    path = os.path.join("runs", name, "metrics.json")
    return os.path.exists(path) and "eval" in json.load(open(path))


def shared_stages(table, system, cfg, ref_cfg, ref_run):
    """(run, file) pairs a table's system starts from: the reference's data, tokenizer and semantic encoder,
    its policy when every field a policy depends on matches, and the stages SHARES names."""
    same_policy = all(getattr(cfg, f) == getattr(ref_cfg, f) for f in POLICY_FIELDS)
    same_semantic = all(getattr(cfg, f) == getattr(ref_cfg, f) for f in SEMANTIC_FIELDS)
    files = ["demos.npz", "tokenizer.pt", *["semantic.pt"] * same_semantic, *["policy_multimodal.pt"] * same_policy,
             *SHARES.get(system, ())]
    return [_source(table, cfg.seed, f) if "/" in f else (ref_run, f) for f in files]


def _source(table, seed, shared):
    """A SHARES entry "[table:]system/file" -> (run, file): that system's run at this seed, in this table or the named one."""
    run, _, file = shared.rpartition("/")
    other, _, system = run.rpartition(":")
    return f"{other or table}_s{seed}_{system}", file


def _same_config(name, cfg):
    """Was run `name` trained with cfg in every field but the name?"""
    stored = json.load(open(os.path.join("runs", name, "metrics.json"))).get("config", {})
    return set(config_diff(stored, cfg)) <= {"name"}


def _run_with_config(cfg):
    """Another finished run directory trained with cfg in every field but the name, or None."""
    for name in sorted(os.listdir("runs")) if os.path.isdir("runs") else []:
        if name != cfg.name and _finished(name) and _same_config(name, cfg):
            return name
    return None


def _command(name, out_path):
    default = f"results/{name}.json"
    return f"python evlp.py {name}" + (f" --out {out_path}" if out_path != default else "")


def _reuse_finished(cfg):
    """Start run cfg.name as a copy of a finished run trained with cfg, if there is one (e.g. by `python evlp.py`
    or a table's reference: the same run, bit for bit on one machine); returns that run's name or None."""
    same = _run_with_config(cfg)
    if same:
        _share(same, cfg.name, os.listdir(os.path.join("runs", same)))
    return same


def _share(src, dst, files):
    """Start run `dst` from run `src`'s files for stages trained identically (the pipeline then skips them)."""
    os.makedirs(os.path.join("runs", dst), exist_ok=True)
    for f in files:
        a, b = os.path.join("runs", src, f), os.path.join("runs", dst, f)
        if os.path.exists(a) and not os.path.exists(b):
            shutil.copy(a, b)


def _trained_run(cfg, command):
    """The finished run trained with cfg: run cfg.name, or any other with that config (e.g. a table's reference)."""
    src = cfg.name if _finished(cfg.name) and _same_config(cfg.name, cfg) else _run_with_config(cfg)
    if src is None:
        raise SystemExit(f"{command}: no finished run with the config of seed {cfg.seed}; train it first "
                         f"(`python evlp.py --seed {cfg.seed} --name <name>`)")
    return src


def _last_stage_variants(command, base, seeds, variants, record, out_path, **header):
    """For each seed's finished run trained with `base`, each variant of its last planner stage ({kind: Config
    overrides}) trained from that run's SFT checkpoint and policy, or reused whole where a finished run has its
    config; row `kind/seed<n>` = record(kind, metrics), saved as each finishes (resumable)."""
    res = json.load(open(out_path)) if os.path.exists(out_path) else {}
    res.update({"command": _command(command, out_path), "machine": machine(), **header})
    runs = res.setdefault("runs", {})
    for seed in seeds:
        ref = replace(base, seed=seed)
        src = _trained_run(ref, command)
        for kind, overrides in variants.items():
            key, cfg = f"{kind}/seed{seed}", replace(ref, name=f"{command}_s{seed}_{kind}", **overrides)
            if key in runs:
                continue
            if not _reuse_finished(cfg):   # else from its SFT checkpoint and policy
                _share(src, cfg.name, [*UP_TO_SFT, f"policy_{cfg.policy}.pt"])
            runs[key] = {"from": src, **record(kind, pipeline(cfg)[0])}
            os.makedirs(os.path.dirname(out_path), exist_ok=True)
            json.dump(res, open(out_path, "w"), indent=1)
    return res


def compressibility(base, seeds=(0,), out_path="results/compressibility.json"):
    """App. B.1 (DDPO's sanity check of the RL term): from the SFT checkpoint of the run trained with `base` at each
    seed, RSFT with the JPEG (in)compressibility reward instead of the dynamic reward; held-out JPEG size of greedy
    subgoals along the way. The dynamic-reward row, that run itself, is the control."""
    def record(reward, m):
        st = m["stages"]["planner_rsft"]
        return {"heldout_curve": st["heldout_curve"], "train_reward": st["train_reward"], "sr_mean": m["eval"]["sr_mean"],
                "sr_family": m["eval"]["sr_family"], "subgoal_reward": st.get("subgoal_reward")}
    variants = {r: {"reward": r} for r in ("dynamic", "compress", "incompress")}
    res = _last_stage_variants("compressibility", base, seeds, variants, record, out_path)
    for k, v in sorted(res["runs"].items(), key=lambda kv: kv[0].split("/")[::-1]):
        c = v["heldout_curve"]
        print(f"{k:17s} held-out JPEG kB {c[0][1]['jpeg_kb']:.2f} -> {c[-1][1]['jpeg_kb']:.2f}, "
              f"dynamic reward {c[0][1]['dynamic']:.3f} -> {c[-1][1]['dynamic']:.3f}, SR {v['sr_mean']:.3f}")
    return res


def fig6(base, seeds=(0,), out_path="results/fig6.json"):
    """Fig. 6: held-out dynamic reward along the last planner stage, RSFT (Eq. 5) against as many SFT-only steps
    and against RSFT with the reward differenced against x_t's reconstruction (not in the paper), all from the
    SFT checkpoint of the run trained with `base` at each seed (runs/default for seed 0, or any finished run
    with that config, e.g. a table's reference). Each run is also evaluated in closed loop."""
    def record(kind, m):
        st = m["stages"]["planner_sft_more" if kind == "sft" else "planner_rsft"]
        return {"heldout_curve": st["heldout_curve"], "train_reward": st["train_reward"],
                "plan_exact": st.get("plan_exact"), "subgoal_reward": st.get("subgoal_reward"),
                "subgoal_psnr": st.get("subgoal_psnr"), "sr_mean": m["eval"]["sr_mean"],
                "sr_family": m["eval"]["sr_family"], "valid": m["eval"].get("valid")}
    variants = {"rsft": {"rl": True}, "sft": {"rl": False},
                "rsft_decoded": {"rl": True, "reward": "dynamic_decoded"}}   # the reward against x_t's reconstruction
    res = _last_stage_variants("fig6", base, seeds, variants, record, out_path, eval_episodes=base.eval_episodes)
    _plot_fig6(res, out_path.replace(".json", ".png"))
    for k, v in sorted(res["runs"].items(), key=lambda kv: kv[0].split("/")[::-1]):
        c = v["heldout_curve"]
        print(f"{k:12s} held-out dynamic reward {c[0][1]['dynamic']:.3f} -> {c[-1][1]['dynamic']:.3f}, "
              f"plan exact {v['plan_exact']:.3f}, SR {v['sr_mean']:.3f}")
    return res


def _plot_fig6(res, path):
    """Left: every run's held-out curve (colour = seed); right: each kind's mean over its seeds, +- std shaded."""
    from matplotlib.figure import Figure   # no pyplot: leaves a notebook's backend alone
    fig = Figure(figsize=(9, 3.4))
    runs, means = fig.subplots(1, 2, sharey=True)
    styles = {"rsft": ("o-", "RSFT"), "sft": ("s--", "SFT only"), "rsft_decoded": ("^:", "RSFT, decoded-x_t reward")}
    for k, v in sorted(res["runs"].items()):
        kind, seed = k.split("/seed")
        c = v["heldout_curve"]
        runs.plot([s for s, _ in c], [x["dynamic"] for _, x in c], styles[kind][0], color=f"C{seed}", ms=3, lw=1,
                  label=f"{styles[kind][1]}, seed {seed}")
    for i, (kind, (style, label)) in enumerate(styles.items()):
        curves = [v["heldout_curve"] for k, v in res["runs"].items() if k.split("/")[0] == kind]
        if not curves:
            continue
        steps, ys = [s for s, _ in curves[0]], np.array([[x["dynamic"] for _, x in c] for c in curves])
        means.plot(steps, ys.mean(0), style, color=f"C{i}", label=f"{label} ({len(curves)} seeds)")
        means.fill_between(steps, ys.mean(0) - ys.std(0), ys.mean(0) + ys.std(0), color=f"C{i}", alpha=0.15)
    runs.set(xlabel="step of the last planner stage", ylabel="held-out dynamic reward", title="Fig. 6 analog: each run")
    means.set(xlabel="step of the last planner stage", title="mean over seeds (+- std)")
    runs.legend(fontsize=5, ncol=2)
    means.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


@torch.no_grad()
def subgoal_spread(planner, tok, b):
    """Greedy subgoals (as closed loop plans them) for a batch of different inputs: how many distinct sub-id grids
    among them, and the decoded images' pixel std across inputs, mean over pixels. A planner that imagines one
    image whatever it sees scores 1 and 0."""
    _, ids = planner.plan(b["x_t"], b["instr"], text=planner.cfg.plan_text)
    images = tok.decode(targets_to_ids(ids[:, 0], planner.cfg))                  # (B, 3, S, S)
    return len({tuple(grid.flatten().tolist()) for grid in ids[:, 0]}), float(images.std(0).mean())


def subgoal_spreads(table_names=("table1_tokb16", "ablations_tokb16"), n=16, out_path="results/subgoal_spread.json"):
    """python evlp.py subgoal_spread: subgoal_spread of every finished run of these tables' results files that
    imagines subgoals, on n held-out states spread over the 20 tasks (heldout_batch); each row saved as it finishes."""
    res = json.load(open(out_path)) if os.path.exists(out_path) else {}
    res.update({"command": _command("subgoal_spread", out_path), "n_inputs": n})
    runs = res.setdefault("runs", {})
    for table in table_names:
        for key, table_row in json.load(open(f"results/{table}.json"))["runs"].items():
            system, seed = key.split("/seed")
            name = f"{table}_s{seed}_{system}"
            if f"{table}/{key}" in runs or not _finished(name):
                continue
            m = json.load(open(os.path.join("runs", name, "metrics.json")))
            if m["eval"]["sr_mean"] != table_row["sr_mean"]:   # the directory holds another run (trained again elsewhere)
                print(f"{table}/{key}: runs/{name} is not the run of the table's row (its SR differs); skipped")
                continue
            cfg = config_from_dict(m["config"])
            if not cfg.generate or cfg.policy == "instruction":   # no subgoal images to compare
                continue
            _, _, (tok, _, planner, _) = load_run(name, until="planner")
            _, V = envs.split_by_episode(to_tensors(envs.load_npz(os.path.join("runs", name, "demos.npz"))))
            distinct, std = subgoal_spread(planner, tok, heldout_batch(V, n))
            runs[f"{table}/{key}"] = {"run": name, "distinct": distinct, "pixel_std": std}
            print(f"{table}/{key:22s} {distinct:3d} distinct subgoals of {n}, pixel std across inputs {std:.4f}")
            os.makedirs(os.path.dirname(out_path), exist_ok=True)
            json.dump(res, open(out_path, "w"), indent=1)
    return res


def _write_table(res, out_path):
    """Aggregate the finished runs into {system: {family: {mean, std}}} over the seeds each has."""
    res["systems"], res["oracle_actor"] = {}, {}
    for system in dict.fromkeys(k.split("/")[0] for k in res["runs"]):
        rows = [r for k, r in res["runs"].items() if k.split("/")[0] == system]
        for out, get in ((res["systems"], lambda r: r), (res["oracle_actor"], lambda r: r.get("oracle_actor"))):
            rs = [get(r) for r in rows if get(r)]
            if rs:
                out[system] = {f: {"mean": float(np.mean([r["sr_family"][f] for r in rs])),
                                   "std": float(np.std([r["sr_family"][f] for r in rs])), "n_seeds": len(rs)}
                               for f in envs.FAMILIES}
                sr = [r["sr_mean"] for r in rs]
                out[system]["mean"] = {"mean": float(np.mean(sr)), "std": float(np.std(sr)), "n_seeds": len(rs)}
    os.makedirs(os.path.dirname(out_path), exist_ok=True)
    json.dump(res, open(out_path, "w"), indent=1)
    print_table(res)
    return res


def print_table(res):
    for title, rows in (("closed-loop SR, learned policy", res["systems"]), ("planner + oracle actor SR", res["oracle_actor"])):
        if not rows:
            continue
        print(f"\n{title} ({res['eval_episodes']} test episodes per task; mean +- std over seeds)")
        print(f"{'system':18s}" + "".join(f"{f:>14s}" for f in [*envs.FAMILIES, "mean"]))
        for system, fam in rows.items():
            print(f"{system:18s}" + "".join(f"{fam[f]['mean']:8.3f}+-{fam[f]['std']:.2f}" for f in [*envs.FAMILIES, "mean"])
                  + f"  ({fam['mean']['n_seeds']} seeds)")


def _rss_mb():
    """Current resident memory of this process (Linux /proc; the peak elsewhere)."""
    try:
        return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except OSError:
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def soak(repeats=3, out_path="results/soak.json"):
    """python evlp.py soak: the quick pipeline `repeats` times in one process, from scratch each time;
    reports current and peak RSS after each run (a leak shows as RSS growing run after run)."""
    import gc
    import resource
    res = {"command": "python evlp.py soak", "runs": []}
    for i in range(repeats):
        cfg = replace(quick(Config()), name="soak")
        shutil.rmtree(os.path.join("runs", cfg.name), ignore_errors=True)
        t0 = time.perf_counter()
        m, _ = pipeline(cfg, progress=False)
        gc.collect()
        res["runs"].append({"seconds": time.perf_counter() - t0, "sr_mean": m["eval"]["sr_mean"], "rss_mb": _rss_mb(),
                            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
        print(f"soak run {i + 1}/{repeats}: {res['runs'][-1]}")
    res["rss_growth_mb"] = res["runs"][-1]["rss_mb"] - res["runs"][0]["rss_mb"]
    res["same_result_each_run"] = len({r["sr_mean"] for r in res["runs"]}) == 1
    shutil.rmtree(os.path.join("runs", "soak"), ignore_errors=True)
    os.makedirs(os.path.dirname(out_path), exist_ok=True)
    json.dump(res, open(out_path, "w"), indent=1)
    return res
