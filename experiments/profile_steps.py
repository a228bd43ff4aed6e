"""python experiments/profile_steps.py: where a training step's time goes, and the speed levers tried on it.

Times (2 threads, untrained weights at the default config, real demo frames from envs.collect) a tokenizer step
(batch 64) and an SFT step (batch 24) with their top torch.profiler ops; the attention of one SFT layer with
SDPA + boolean block mask (what evlp uses), SDPA + float mask and explicit softmax attention; contiguous vs
channels-last tokenizer training and decoding; float32 vs bfloat16 autocast (fast only where the CPU has AMX or
AVX-512 BF16). Writes results/profile_steps.json.
"""
import json
import os
import sys
import time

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


def train_step(module, loss_fn):
    opt = torch.optim.AdamW([p for p in module.parameters() if p.requires_grad], 1e-3)

    def step():
        loss = loss_fn()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return step


def main():
    torch.set_num_threads(2)
    torch.manual_seed(0)
    cfg = evlp.Config()
    D = evlp.to_tensors(envs.collect(list(envs.TASKS), 2, seed=0))
    tok, sem = evlp.Tokenizer(cfg), evlp.SemanticEncoder(cfg).eval().requires_grad_(False)
    res = {"command": "python experiments/profile_steps.py", "machine": evlp.machine()}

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
            "decode_8_ms": 1000 * seconds(autocast(lambda: t.decode(ids), dtype), n=30)}
    os.makedirs("results", exist_ok=True)
    json.dump(res, open("results/profile_steps.json", "w"), indent=1)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
