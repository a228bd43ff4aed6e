"""python experiments/profile_steps.py [--only flops|threads [--run r]] [--amp] [--out FILE]: where a training
step's time goes, and the speed levers tried on it.

Times (2 threads, untrained weights at the default config, real demo frames from envs.collect) a tokenizer step
(batch 64) and an SFT step (batch 24) with their top torch.profiler ops; the attention of one SFT layer with
SDPA + boolean block mask (what evlp uses), SDPA + float mask and explicit softmax attention; contiguous vs
channels-last tokenizer training and decoding; float32 vs bfloat16 autocast (fast only where the CPU has AMX or
AVX-512 BF16). Writes results/profile_steps.json.

`--only flops` instead: each pipeline stage's training step at its own batch (on run r's weights and demos where
given), its FLOPs counted by torch.utils.flop_counter (forward + backward) against its time, beside a 1024 x 1024
matmul's rate (what the CPU gives, the best of 5 rounds), and the FLOPs of the whole default schedule: is a stage
compute-bound, and what would the 20-minute target need? With `--amp`, each step also under bfloat16 autocast, in
alternating rounds with the float32 step: the speed-up `--amp true` gives each stage, free of the VM's drift.

`--only threads --run r`: the SFT stage's step (the pipeline's own train_planner loop, on run r's pretrained planner
and demos) in one process at 1 and at 2 threads, and under `torchrun --nproc_per_node=2` with one thread per rank
(DDP, each rank half the batch): is the second core better spent inside a step or on a second rank?
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

import torch
import torch.nn.functional as F
from torch.profiler import profile

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402


def seconds(fn, n=10, warm=3):
    for _ in range(warm):
        fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def top_ops(fn, n=6):
    """Share of self CPU time of the n largest ops over 3 calls of fn."""
    with profile() as p:
        for _ in range(3):
            fn()
    ops = sorted(p.key_averages(), key=lambda e: -e.self_cpu_time_total)
    total = sum(e.self_cpu_time_total for e in ops)
    return {e.key: round(e.self_cpu_time_total / total, 3) for e in ops[:n]}


def train_step(module, loss_fn, amp=False):
    opt = torch.optim.AdamW([p for p in module.parameters() if p.requires_grad], 1e-3)

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):   # as evlp._loop with --amp true
            loss = loss_fn()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return step


def flops_of(fn):
    """FLOPs torch.utils.flop_counter counts in one call of fn (matmuls, convolutions, attention; not elementwise).
    Its attention formulas cover the CUDA kernels only: the CPU flash kernel gets the same ones here."""
    from torch.utils import flop_counter as fc
    aten = torch.ops.aten
    cpu_attention = {
        aten._scaled_dot_product_flash_attention_for_cpu:
            lambda q, k, v, *_, out_shape=None, **__: fc.sdpa_flop_count(q, k, v),
        aten._scaled_dot_product_flash_attention_for_cpu_backward:
            lambda g, q, k, v, *_, out_shape=None, **__: fc.sdpa_backward_flop_count(g, q, k, v)}
    with fc.FlopCounterMode(display=False, custom_mapping=cpu_attention) as counter:
        fn()
    return counter.get_total_flops()


def stage_flops(cfg, D, tok, sem, model=None, pol=None, amp=False):
    """Per pipeline stage: GFLOP per training step, seconds per step, GFLOP/s, and the stage's GFLOP over its
    default steps; plus a 1024 x 1024 float32 matmul's GFLOP/s on the same threads. model / pol: a finished run's
    planner and policy to time (the RSFT reward's cost depends on the images it scores), else untrained ones.
    amp: each step also under bfloat16 autocast, the two timed in alternating rounds (`step_s_amp`)."""
    a, b_ = torch.randn(1024, 1024), torch.randn(1024, 1024)
    best = min(seconds(lambda: a @ b_, n=10) for _ in range(5))   # the best of 5 rounds: what the CPU gives at most
    out = {"matmul_1024_gflops_per_s": 2 * 1024 ** 3 / best / 1e9, "stages": {}}
    b = evlp.batch_of(D, torch.arange(cfg.batch))
    frames = torch.cat([D["x_t"], D["x_next"]])[:cfg.tok_batch]
    caps = D["caption"][:64]
    t, s = evlp.Tokenizer(cfg), evlp.SemanticEncoder(cfg)
    model = (model or evlp.EVLP(cfg, tok, sem)).train()
    pol = (pol or evlp.Policy(cfg, "multimodal")).train()
    reward_fn = evlp.make_reward_fn(tok, cfg)
    steps = {   # (module, loss, steps in the default schedule, batch)
        "tokenizer": (t, lambda: evlp.tokenizer_loss(t, frames, cfg)[0], cfg.tok_steps, cfg.tok_batch),
        "semantic": (s, lambda: evlp.siglip_loss(s.embed_image(D["x_t"][:64]), s.embed_text(caps), s.t, s.b),
                     cfg.sem_steps, 64),
        "planner_pretrain": (model, lambda: evlp.idm_loss(model, b) + evlp.fdm_loss(model, b), cfg.pretrain_steps,
                             cfg.batch),
        "planner_sft": (model, lambda: evlp.sft_loss(model, b)[0], cfg.sft_steps, cfg.batch),
        "planner_rsft": (model, lambda: evlp.rsft_loss(model, b, reward_fn, cfg)[0], cfg.rsft_steps, cfg.batch),
        "policy_multimodal": (pol, lambda: evlp.policy_loss(pol, b, cfg.goal_dropout), cfg.policy_steps, cfg.batch)}
    for name, (module, loss_fn, n_steps, batch) in steps.items():
        step = train_step(module, loss_fn)
        gflop = flops_of(step) / 1e9
        if amp:   # the best of 3 alternating rounds each, so both see the same minutes of the VM
            fast = train_step(module, loss_fn, amp=True)
            rounds = [(seconds(step, n=5, warm=2), seconds(fast, n=5, warm=2)) for _ in range(3)]
            sec, sec_amp = min(r[0] for r in rounds), min(r[1] for r in rounds)
        else:
            sec = seconds(step, n=5, warm=2)
        out["stages"][name] = {"batch": batch, "gflop_per_step": gflop, "step_s": sec, "gflops_per_s": gflop / sec,
                               "steps": n_steps, "stage_gflop": gflop * n_steps}
        if amp:
            out["stages"][name].update(step_s_amp=sec_amp, amp_speedup=sec / sec_amp)
    out["schedule_gflop"] = sum(v["stage_gflop"] for v in out["stages"].values())
    out["schedule_s_at_matmul_rate"] = out["schedule_gflop"] / out["matmul_1024_gflops_per_s"]
    return out


def sft_step_ms(run, threads, steps=60):
    """ms per SFT step of train_planner on run's pretrained planner at `threads` CPU threads (under torchrun the
    pipeline gives each rank threads // world of them, and the sampler batch // world rows)."""
    m = json.load(open(os.path.join("runs", run, "metrics.json")))
    cfg = replace(evlp.config_from_dict(m["config"]), threads=threads)
    _, (tok, sem, model, _) = evlp.pipeline(cfg, progress=False, until="planner_pretrain")   # loads, trains nothing
    D, _ = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
    D = evlp.add_image_targets(D, tok, cfg)
    evlp.train_planner(cfg, model, D, "sft", 5)   # warm-up: first calls allocate
    t0 = time.perf_counter()
    evlp.train_planner(cfg, model, D, "sft", steps)
    return {"sft_step_ms": 1000 * (time.perf_counter() - t0) / steps, "world": evlp.dist_world(),
            "threads_per_rank": torch.get_num_threads(), "rows_per_rank": max(1, cfg.batch // evlp.dist_world())}


def thread_layouts(run):
    """The same SFT step in three layouts of 2 cores, each in a fresh process (torch fixes its threads per process)."""
    out = {}
    for name, launch, threads in (("1_process_1_thread", [sys.executable], 1),
                                  ("1_process_2_threads", [sys.executable], 2),
                                  ("2_ranks_1_thread_each", ["torchrun", "--nproc_per_node=2"], 2)):
        with tempfile.NamedTemporaryFile(suffix=".json") as f:   # torchrun would take --run for its own --run-path
            subprocess.run([*launch, os.path.abspath(__file__), "--only", "threads_child", "--out", f.name], check=True,
                           env={**os.environ, "PROFILE_RUN": run, "PROFILE_THREADS": str(threads)})
            out[name] = json.load(open(f.name))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/profile_steps.json")
    ap.add_argument("--only", default="", choices=["", "flops", "threads", "threads_child"],
                    help="flops: the per-stage FLOP rates instead; threads: the SFT step at 1 / 2 threads and 2 ranks")
    ap.add_argument("--amp", action="store_true", help="with --only flops: also time each step under bfloat16 autocast")
    ap.add_argument("--run", default="", help="with --only flops: time the planner and policy steps on this finished "
                    "run's weights (demos, tokenizer and encoder too); with --only threads: the run to train on")
    args = ap.parse_args()
    if args.only == "threads_child":   # one layout of thread_layouts, in its own process (or rank)
        res = sft_step_ms(os.environ["PROFILE_RUN"], int(os.environ["PROFILE_THREADS"]))
        if evlp.dist_rank() == 0:
            json.dump(res, open(args.out, "w"))
        if evlp.dist_world() > 1:
            torch.distributed.destroy_process_group()
        return
    if args.only == "threads":
        if not args.run:
            ap.error("--only threads needs --run (a finished run to train its SFT stage on)")
        res = {"command": "python " + " ".join(sys.argv), "machine": evlp.machine(), "run": args.run,
               "layouts": thread_layouts(args.run)}
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        json.dump(res, open(args.out, "w"), indent=1)
        print(json.dumps(res, indent=1))
        return
    torch.set_num_threads(2)
    torch.set_flush_denormal(True)   # as the pipeline
    torch.manual_seed(0)
    cfg = evlp.Config()
    D = evlp.to_tensors(envs.collect(list(envs.TASKS), 2, seed=0))
    tok, sem = evlp.Tokenizer(cfg), evlp.SemanticEncoder(cfg).eval().requires_grad_(False)
    res = {"command": "python " + " ".join(sys.argv), "machine": evlp.machine()}
    if args.only == "flops":
        model = pol = None
        if args.run:
            _, cfg, (tok, sem, model, pol) = evlp.load_run(args.run)
            D = evlp.to_tensors(envs.load_npz(os.path.join("runs", args.run, "demos.npz")))
            D = evlp.batch_of(D, torch.randperm(len(D["x_t"]), generator=torch.Generator().manual_seed(0))[:256])
            res["run"] = args.run
        D = evlp.add_image_targets(D, tok.eval().requires_grad_(False), cfg)
        res["flops"] = stage_flops(cfg, D, tok, sem, model, pol, amp=args.amp)
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        json.dump(res, open(args.out, "w"), indent=1)
        print(json.dumps(res, indent=1))
        return

    x = D["x_t"][:64]
    tok_step = train_step(tok, lambda: evlp.tokenizer_loss(tok, x, cfg)[0])
    res["tokenizer_step_s"], res["tokenizer_top_ops"] = seconds(tok_step), top_ops(tok_step)

    D = evlp.add_image_targets(D, tok.eval().requires_grad_(False), cfg)
    model = evlp.EVLP(cfg, tok, sem)
    b = evlp.batch_of(D, torch.arange(cfg.batch))
    sft_step = train_step(model, lambda: evlp.sft_loss(model, b)[0])
    res["sft_step_s"], res["sft_top_ops"] = seconds(sft_step), top_ops(sft_step)

    # one layer's attention at the SFT step's shapes, forward + backward
    _, kinds, valid = model.context([b["x_t"]], evlp._task(cfg.batch, "<plan>", "cpu"), b["instr"], b["act_in"])
    kinds = kinds + [99] * cfg.n_pos
    valid = torch.cat([valid, torch.ones(cfg.batch, cfg.n_pos, dtype=torch.bool)], 1)
    mask = evlp.block_mask(kinds, valid)
    B, T, c = cfg.batch, len(kinds), cfg.d_model // cfg.n_head
    q, k, v = [torch.randn(B, cfg.n_head, T, c, requires_grad=True) for _ in range(3)]
    float_mask = torch.zeros(mask.shape).masked_fill(~mask, float("-inf"))

    def explicit():
        a = (q @ k.transpose(-1, -2)) * c ** -0.5
        return a.masked_fill(~mask, float("-inf")).softmax(-1) @ v
    variants = {"sdpa_bool_mask": lambda: F.scaled_dot_product_attention(q, k, v, attn_mask=mask),
                "sdpa_float_mask": lambda: F.scaled_dot_product_attention(q, k, v, attn_mask=float_mask),
                "explicit_softmax": explicit}
    res["attention_positions"] = T
    res["attention_fwd_bwd_ms"] = {n: 1000 * seconds(lambda: f().sum().backward(), n=20) for n, f in variants.items()}

    # channels-last convolutions for the tokenizer
    res["tokenizer_channels_last"] = {}
    for name, fmt in (("contiguous", torch.contiguous_format), ("channels_last", torch.channels_last)):
        t = evlp.Tokenizer(cfg).to(memory_format=fmt)
        xx = x.contiguous(memory_format=fmt)
        step = train_step(t, lambda: evlp.tokenizer_loss(t, xx, cfg)[0])
        ids = t.encode(xx[:8])
        res["tokenizer_channels_last"][name] = {"train_step_s": seconds(step),
                                                "decode_8_ms": 1000 * seconds(lambda: t.decode(ids), n=30)}
    # bfloat16 autocast (numerics change: not used by evlp, measured as a lever)
    def autocast(fn, dtype):
        def run():
            with torch.autocast("cpu", dtype=dtype, enabled=dtype is not None):
                return fn()
        return run
    res["bf16_autocast"] = {}
    for name, dtype in (("float32", None), ("bfloat16", torch.bfloat16)):
        t = evlp.Tokenizer(cfg)
        ids = t.encode(x[:8])
        res["bf16_autocast"][name] = {
            "tokenizer_step_s": seconds(train_step(t, autocast(lambda: evlp.tokenizer_loss(t, x, cfg)[0], dtype))),
            "sft_step_s": seconds(train_step(model, autocast(lambda: evlp.sft_loss(model, b)[0], dtype))),
            "decode_8_ms": 1000 * seconds(autocast(lambda: t.decode(ids), dtype), n=30),
            "sft_top_ops": top_ops(train_step(model, autocast(lambda: evlp.sft_loss(model, b)[0], dtype)), n=10)}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    json.dump(res, open(args.out, "w"), indent=1)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
