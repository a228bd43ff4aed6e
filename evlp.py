"""EVLP-mini: a unified embodied vision-language planner, small enough to train on a laptop CPU.

One file holds the method of the EVLP paper (`../shared/paper/EVLP.tex`):
  - an LFQ image tokenizer (Sec. 2.1 "image generation"; Open-MAGVIT2 / MAGVIT-v2 lookup-free quantizer),
  - a vision tower: frozen semantic encoder (a SigLIP stand-in trained here with SigLIP's sigmoid loss,
    since no pretrained weights can be downloaded) + trainable spatial encoder + conv-pooling adapter,
  - a pre-LN decoder-only transformer with N learnable image query tokens whose one-pass head predicts
    every image token at once, so K subgoal samples cost ONE forward pass (Sec. 2.1, Fig. 2),
  - EVLP-AR, the same backbone decoding image tokens one position at a time with a KV cache (ablation D),
  - the IDM (Eq. 1), FDM (Eq. 2), SFT (Eq. 3), RL (Eq. 4) and RSFT (Eq. 5, Algorithm 2) losses,
  - the dynamic-alignment reward (App. C.1, Algorithm 1) and DDPO's JPEG (in)compressibility rewards,
  - a mini-CLIPort low-level policy (App. E), the training stages, closed-loop evaluation and benchmarks.

References: EVLP (this repo's paper); Open-MAGVIT2 (Luo et al. 2024); MAGVIT-v2 (Yu et al. 2023);
SigLIP (Zhai et al. 2023); Janus (Wu et al. 2024); CLIPort (Shridhar et al. 2022); Transporter (Zeng et
al. 2020); DDPO (Black et al. 2023); nanoGPT (Karpathy) for the transformer layout.

Run `python evlp.py --help`.
"""
import argparse
import copy
import hashlib
import inspect
import json
import math
import os
import platform
import re
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

import envs

# ----------------------------------------------------------------------------- config


def native_bf16():
    """Whether this CPU has bfloat16 units (AVX512-BF16 or AMX), where autocast pays; elsewhere it is emulated."""
    return torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()


@dataclass
class Config:
    """Everything that defines a run. Variants of the paper's tables are flags on this one dataclass."""
    name: str = "default"           # run directory: runs/<name>/
    seed: int = 0                   # torch / numpy seed (data seeds follow envs.collect's even/odd rule)
    device: str = "cpu"             # cpu | cuda | mps
    threads: int = 2                # torch CPU threads
    amp: bool = field(default_factory=native_bf16)  # not in the paper: bfloat16 autocast in the training steps, weights
                                    # kept float32; by default on where the CPU has bfloat16 units (there 1.2-2x faster,
                                    # SR alike: README), float32 elsewhere; evaluation is float32 either way
    amp_attention: bool = True      # under amp, attention in bfloat16 too, as explicit matmuls (the CPU's fused attention
                                    # is slow in bfloat16); False: float32 fused attention, as sessions 47-68 trained
    episodes: int = 200             # training demos per task (even seeds from 0)
    image_size: int = 64            # rendered frame side in pixels
    # LFQ tokenizer (Sec. 2.1)
    tok_down: int = 4               # downsampling factor f: frames become (S/f)^2 LFQ tokens
    tok_bits: int = 16              # bits per LFQ token (codebook 2^bits)
    tok_width: int = 64             # conv channels
    tok_enc_width: int = 0          # encoder (= spatial encoder) channels; 0 = tok_width (the decoder keeps tok_width)
    tok_enc_kernel: int = 1         # encoder conv kernel: 1 = each token sees only its own f x f patch (stable codes)
    tok_dec_steps: int = 0          # not in the paper: > 0 = after tok_steps, this many steps train the decoder alone on the
                                    # encoder's codes (in the joint steps the codes move under it and it underfits)
    tok_dec_lr: float = 3e-3        # peak learning rate of those decoder steps
    tok_dec_hidden: int = 0         # not in the paper: > 0 = the decoder reads each token's bits through a 1 x 1 MLP of this
                                    # width first (a code's patch is a lookup more than a smooth function of its bits)
    tok_steps: int = 2000           # training steps
    tok_batch: int = 16             # frames per step (64 until session 55: the quarter batch's time went to SFT steps)
    tok_lr: float = 6e-3            # peak learning rate
    entropy_weight: float = 0.1     # LFQ entropy loss weight (per-sample minus codebook entropy)
    entropy_temp: float = 0.01      # LFQ entropy temperature
    entropy_group: int = 6          # bits per factorized group in the entropy loss (2^6 codes per softmax)
    commit_weight: float = 0.25     # commitment loss weight
    fg_weight: float = 5.0          # extra reconstruction weight on non-background pixels (objects are small)
    # semantic encoder (SigLIP stand-in)
    sem_dim: int = 64               # feature channels
    sem_steps: int = 800            # sigmoid-loss training steps (batch 64)
    sem_lr: float = 2e-3            # peak learning rate
    sem_warmup: float = 0.1         # warmup, a fraction of the steps (0.03 until session 23 stalled at some seeds)
    sem_hard_negatives: bool = False  # not in the paper: captions with one letter / colour word swapped as extra negatives
    sem_region_weight: float = 0.0  # not in the paper: > 0 adds region_siglip_loss (each object's feature vs its name)
    # planner
    group: int = 2                  # g: one planner image position = g x g tokenizer tokens (adapter stride too)
    adapter_kernel: int = 0         # conv-pooling adapter kernel in tokens: 0 = g; > g also sees the neighbours
    adapter_hidden: int = 0         # not in the paper: > 0 puts a 3x3 conv + GELU of this width before the pooling
    head_bits: int = 8              # each token id is predicted as tok_bits/head_bits factorized sub-ids
    d_model: int = 128              # transformer width
    n_layer: int = 4                # transformer blocks
    n_head: int = 4                 # attention heads
    grid_pos_init: float = 0.02     # init std of grid_pos, the positions image tokens and queries share (image features ~0.3)
    batch: int = 12                 # planner (and policy) batch size (24 until session 22: 12 doubles the updates)
    lr: float = 1e-3                # planner peak learning rate (AdamW, 3% warmup, cosine; App. C.2); 2e-3 until session 27
    weight_decay: float = 0.01      # AdamW weight decay (App. C.2)
    pretrain_steps: int = 800       # IDM + FDM joint pretraining steps (Sec. 2.2)
    sft_steps: int = 5200           # SFT steps (Eq. 3); 3600 until session 55
    rsft_steps: int = 400           # RSFT steps (Eq. 5); SFT-only variants train as long with SFT
    last_lr: float = 0.0            # peak LR of that last stage (RSFT / SFT-more); 0 = lr (re-warms to the peak)
    samples: int = 8                # K: subgoal samples per condition for the RL term
    rl_weight: float = 1.0          # lambda in Eq. 5
    reward: str = "dynamic"         # dynamic | dynamic_decoded (vs x_t's own reconstruction) | compress | incompress
    # ablation flags (table 3 / 4 / 5 and table 1 baselines)
    use_semantic: bool = True       # False = "w/o Se"
    use_spatial: bool = True        # False = "w/o En"
    train_spatial: bool = True      # fine-tune the spatial encoder with the planner
    idm: bool = True                # False = "w/o IDM"
    fdm: bool = True                # False = "w/o FDM"
    sft: bool = True                # False with rl = "RL only"
    rl: bool = True                 # False = "w/o RL" (SFT only)
    generate: bool = True           # False = "w/o Gen": language planner only
    plan_text: bool = True          # False = visual planner only (subgoal images, no text)
    ar: bool = False                # True = EVLP-AR: autoregressive image tokens with a KV cache
    maskgit_steps: int = 0          # > 0 = MaskGIT-style decoding in T steps, the multi-step reference (table 6's diffusion
                                    # row); training then gives the queries a random share of the true sub-ids
    query_from_image: bool = False  # not in the paper: each query starts from x_t's token at its position (a copy prior)
    query_locality: float = 0.0     # not in the paper: > 0 = initial learnable attention bias (per layer and head) from
                                    # each query to x_t's token at its own grid position (a locality prior)
    caption_weight: float = 0.0     # not in the paper: > 0 adds caption_loss (read the scene) to pretraining and SFT
    sft_idm_weight: float = 0.0     # not in the paper: > 0 keeps the IDM loss (Eq. 1) at this weight in SFT and RSFT, which
                                    # otherwise forget it (an IDM verifier reads it: System's verify_by="idm")
    copy_logit: float = 0.0         # not in the paper: > 0 = initial learnable logit bonus (per sub-id slot) on the sub-id
                                    # x_t itself has at each position, read by a frozen copy of the tokenizer's encoder
    # low-level policy (App. E)
    policy: str = "multimodal"      # language | image | multimodal | instruction (end-to-end CLIPort)
    policy_steps: int = 1200        # policy training steps
    policy_width: int = 16          # policy conv channels
    goal_dropout: float = 0.5       # multimodal policy: chance a training goal image is replaced by x_t
    policy_coords: bool = False     # not in the paper: x, y coordinate input channels (CoordConv) for words naming places
    policy_absent: float = 0.0      # not in the paper: > 0 = the pick has an "absent" output, trained on this share of
                                    # each batch with one word of the object's name changed (absent, or another object)
    policy_goal: str = "true"       # goal images the policy trains on: "true" next frames (App. E) | "generated" (not in
                                    # the paper): the trained planner's greedy subgoal for the demo's own words | "mixed":
                                    # a seeded coin per training row picks one of the two
    # DAgger (Ross et al. 2011; not in the paper): the oracle relabels the states the system itself reaches
    dagger_rounds: int = 0          # rounds after the policy stage: roll out, relabel, fine-tune planner + policy
    dagger_episodes: int = 50       # rollouts per task per round on train seeds (0 = the same fine-tuning, no new data)
    dagger_steps: int = 400         # planner SFT steps per round on demos + relabelled states (policy: as many)
    # evaluation
    eval_episodes: int = 50         # closed-loop test episodes per task (odd seeds from 10001)

    CHOICES = {"reward": ("dynamic", "dynamic_decoded", "compress", "incompress"),
               "policy": ("language", "image", "multimodal", "instruction"), "policy_goal": ("true", "generated", "mixed")}

    AT_LEAST_ONE = ("threads", "episodes", "image_size", "tok_down", "tok_bits", "tok_width", "tok_enc_kernel", "tok_batch",
                    "entropy_group", "sem_dim", "group", "head_bits", "d_model", "n_layer", "n_head", "batch", "samples",
                    "policy_width", "eval_episodes")

    def __post_init__(self):   # a misspelt choice or a bad size fails here, before any stage trains (SPEC section 6)
        for name, ok in self.CHOICES.items():
            if getattr(self, name) not in ok:
                raise ValueError(f"{name} must be one of {', '.join(ok)}; got {getattr(self, name)!r}")
        if self.policy_goal != "true" and (self.ar or self.maskgit_steps):
            raise ValueError(f"policy_goal={self.policy_goal!r} reads the one-pass head's teacher-forced subgoals, "
                             "not AR / MaskGIT's")
        for name in self.AT_LEAST_ONE:   # a 0 here trained on empty batches, or failed only at evaluation
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)}")
        for f in fields(self):
            if f.type is int and getattr(self, f.name) < 0:
                raise ValueError(f"{f.name} must be >= 0; got {getattr(self, f.name)}")
        for a, b in (("image_size", "tok_down"), ("tok_bits", "head_bits"), ("d_model", "n_head")):
            if getattr(self, a) % getattr(self, b):   # else a shape error deep in a stage, or bits silently dropped
                raise ValueError(f"{a} ({getattr(self, a)}) must be a multiple of {b} ({getattr(self, b)})")
        if self.grid % self.group:
            raise ValueError(f"the token grid ({self.grid} = image_size / tok_down) must be a multiple of group ({self.group})")

    @property
    def grid(self):                 # tokenizer token grid side
        return self.image_size // self.tok_down

    @property
    def n_pos(self):                # N: planner image positions (query tokens)
        return (self.grid // self.group) ** 2

    @property
    def n_sub(self):                # factorized sub-ids per position
        return self.group ** 2 * (self.tok_bits // self.head_bits)


def quick(cfg):
    """The --quick profile: every stage, tiny budgets (CI and notebook smoke runs)."""
    return replace(cfg, episodes=6, tok_steps=60, sem_steps=40, pretrain_steps=30, sft_steps=30, rsft_steps=10,
                   policy_steps=40, eval_episodes=2, batch=16, samples=4)


def toy_widths(cfg):
    """Toy model widths for smoke runs whose numbers mean nothing (the tests, the notebooks under CI)."""
    return replace(cfg, d_model=32, n_layer=2, n_head=2, tok_width=16, sem_dim=8, policy_width=8)


def set_seed(seed):
    torch.manual_seed(seed)
    np.random.seed(seed)


def cosine_lr(step, total, peak, warmup=0.03):
    """3% linear warmup then cosine decay (App. C.2)."""
    w = max(1, int(total * warmup))
    return peak * (step + 1) / w if step < w else peak * 0.5 * (1 + math.cos(math.pi * (step - w) / max(1, total - w)))

# ----------------------------------------------------------------------------- text


class Vocab:
    """Word-level vocabulary from the world's action grammar and instruction templates (envs.VOCAB)."""
    SPECIAL = ["<pad>", "<bos>", "<eos>", "<unk>", "<idm>", "<fdm>", "<plan>"]

    def __init__(self, words=envs.VOCAB):
        self.itos = self.SPECIAL + list(words)
        self.stoi = {w: i for i, w in enumerate(self.itos)}
        self.pad, self.bos, self.eos, self.unk = 0, 1, 2, 3

    def __len__(self):
        return len(self.itos)

    def encode(self, text, length, eos=True):
        ids = [self.stoi.get(w, self.unk) for w in text.split()] + ([self.eos] if eos else [])
        if len(ids) > length:
            raise ValueError(f"text longer than {length} words: {text!r}")
        return ids + [self.pad] * (length - len(ids))

    def decode(self, ids):
        out = []
        for i in ids:
            if i == self.eos:
                break
            if i >= len(self.SPECIAL):
                out.append(self.itos[i])
        return " ".join(out)


VOCAB = Vocab()
L_INSTR, L_ACT, L_CAPTION, L_NAME = 14, 15, 96, 4   # max words (+eos) of an instruction, an action, a caption, a name
QUERY = 99   # segment kind of the one-pass query block (block_mask)

def shift_right(ids):
    """Word ids (B, L) -> a decoder's inputs: <bos>, then the words but the last (teacher forcing)."""
    return torch.cat([torch.full_like(ids[:, :1], VOCAB.bos), ids[:, :-1]], 1)


# ----------------------------------------------------------------------------- LFQ tokenizer (Sec. 2.1)


def lfq_quantize(z):
    """Lookup-free quantization: q = sign(z) in {-1, +1}, with a straight-through gradient."""
    return z + (torch.where(z > 0, 1.0, -1.0) - z).detach()


def bits_to_ids(q):
    """(B, C, H, W) signs -> (B, H, W) int ids. Bit order: channel c contributes 2^c (LSB = channel 0)."""
    w = 2 ** torch.arange(q.shape[1], device=q.device)
    return ((q > 0).long() * w[None, :, None, None]).sum(1)


def ids_to_bits(ids, bits):
    """(B, H, W) ids -> (B, C, H, W) signs in {-1, +1}; the inverse of bits_to_ids."""
    b = (ids[:, None] >> torch.arange(bits, device=ids.device)[None, :, None, None]) & 1
    return b.float() * 2 - 1


def lfq_entropy_loss(z, temp=0.01, group=6):
    """MAGVIT-v2 entropy penalty: mean per-sample entropy minus codebook (batch-marginal) entropy.
    The code distribution is softmax(2 z.c / temp) over the 2^group codes c of each bit group
    (Open-MAGVIT2 factorizes large codebooks into groups so the softmax stays small)."""
    z = z.permute(0, 2, 3, 1).reshape(-1, z.shape[1])
    loss = 0.0
    for g in range(0, z.shape[1], group):
        zg = z[:, g:g + group]
        n = zg.shape[1]
        codes = ids_to_bits(torch.arange(2 ** n, device=z.device)[:, None, None], n)[:, :, 0, 0]  # (2^n, n)
        p = torch.softmax(2 * zg @ codes.T / temp, dim=-1)
        per_sample = -(p * torch.log(p + 1e-8)).sum(-1).mean()
        marginal = p.mean(0)
        loss = loss + per_sample + (marginal * torch.log(marginal + 1e-8)).sum()
    return loss


class ResBlock(nn.Module):
    def __init__(self, c, k=3):
        super().__init__()
        self.conv1, self.conv2 = nn.Conv2d(c, c, k, padding=k // 2), nn.Conv2d(c, c, k, padding=k // 2)

    def forward(self, x):
        return x + self.conv2(F.gelu(self.conv1(F.gelu(x))))


class Tokenizer(nn.Module):
    """Conv autoencoder with an LFQ bottleneck. A wide first stride (pixel-unshuffle by f) keeps it cheap
    on a CPU; crisp rendering means each f x f patch comes from a finite vocabulary."""

    def __init__(self, cfg):
        super().__init__()
        f, w, k = cfg.tok_down, cfg.tok_width, cfg.tok_enc_kernel
        e = cfg.tok_enc_width or w
        self.bits = cfg.tok_bits
        self.trunk = nn.Sequential(nn.PixelUnshuffle(f), nn.Conv2d(3 * f * f, e, k, padding=k // 2),
                                   ResBlock(e, k), ResBlock(e, k))
        self.to_bits = nn.Conv2d(e, cfg.tok_bits, 1)
        h = cfg.tok_dec_hidden
        bits_in = [nn.Conv2d(cfg.tok_bits, h, 1), nn.GELU(), nn.Conv2d(h, w, 1)] if h else [nn.Conv2d(cfg.tok_bits, w, 1)]
        self.decoder = nn.Sequential(*bits_in, ResBlock(w), ResBlock(w), nn.GELU(), nn.Conv2d(w, 3 * f * f, 1),
                                     nn.PixelShuffle(f))
        self.out_channels = e

    def features(self, x):                       # (B, 3, S, S) in [0,1] -> (B, out_channels, S/f, S/f)
        return self.trunk(x * 2 - 1)

    def forward(self, x):
        z = self.to_bits(self.features(x))      # (B, bits, S/f, S/f)
        q = lfq_quantize(z)
        return self.decoder(q), z

    @torch.no_grad()
    def encode(self, x):                         # -> (B, S/f, S/f) token ids
        return bits_to_ids(self.to_bits(self.features(x)))

    @torch.no_grad()
    def decode(self, ids):                       # (B, S/f, S/f) ids -> (B, 3, S, S) in [0,1]
        return self.decoder(ids_to_bits(ids, self.bits)).clamp(0, 1)


def reconstruction_loss(recon, x, cfg):
    """L1 + MSE, the objects' pixels (those off the frame's median colour) up-weighted: objects are small."""
    fg = ((x - x.flatten(2).median(-1).values[..., None, None]).abs().sum(1, keepdim=True) > 0.02).float()
    w = 1 + cfg.fg_weight * fg
    w = w / w.mean()
    return (w * (recon - x).abs()).mean() + (w * (recon - x) ** 2).mean()


def tokenizer_loss(tok, x, cfg):
    """Reconstruction + commitment + LFQ entropy loss."""
    recon, z = tok(x)
    rec = reconstruction_loss(recon, x, cfg)
    commit = ((z - torch.where(z > 0, 1.0, -1.0)) ** 2).mean()
    ent = lfq_entropy_loss(z, cfg.entropy_temp, cfg.entropy_group)
    return rec + cfg.commit_weight * commit + cfg.entropy_weight * ent, rec

# ----------------------------------------------------------------------------- transformer (nanoGPT-style, pre-LN)


def additive_mask(mask):
    """A boolean attention mask (True = attend) as the float bias added to the logits; a float mask is one already."""
    return mask if mask.is_floating_point() else torch.zeros(mask.shape, device=mask.device).masked_fill(~mask, -math.inf)


class Attention(nn.Module):
    def __init__(self, d, n_head, amp_attention=False):
        super().__init__()
        self.qkv, self.proj, self.n_head = nn.Linear(d, 3 * d), nn.Linear(d, d), n_head
        self.amp_attention = amp_attention        # under autocast: bfloat16 matmuls, not the fused kernel

    def forward(self, x, mask, cache=None):
        B, T, C = x.shape
        q, k, v = self.qkv(x).view(B, T, 3, self.n_head, C // self.n_head).permute(2, 0, 3, 1, 4)  # (B, h, T, c)
        if cache is not None:                     # KV cache: keys/values of earlier chunks
            if "k" in cache:
                k, v = torch.cat([cache["k"], k], 2), torch.cat([cache["v"], v], 2)
            cache["k"], cache["v"] = k, v
        if self.amp_attention and torch.is_autocast_enabled(x.device.type):
            # --amp: bfloat16 matmuls, the softmax in float32 (autocast's rule); SFT's step 1.97x float32's, not 1.66x
            att = (q @ k.transpose(-2, -1)) * (C // self.n_head) ** -0.5 + additive_mask(mask)   # (B, h, T, S)
            y = att.softmax(-1) @ v
        else:
            with torch.autocast(x.device.type, enabled=False):   # --amp: the fused kernel's backward is slow in bfloat16
                y = F.scaled_dot_product_attention(q.float(), k.float(), v.float(), attn_mask=mask)
        return self.proj(y.transpose(1, 2).reshape(B, T, C))


class Block(nn.Module):
    def __init__(self, d, n_head, amp_attention=False):
        super().__init__()
        self.ln1, self.attn, self.ln2 = nn.LayerNorm(d), Attention(d, n_head, amp_attention), nn.LayerNorm(d)
        self.mlp = nn.Sequential(nn.Linear(d, 4 * d), nn.GELU(), nn.Linear(4 * d, d))

    def forward(self, x, mask, cache=None):
        x = x + self.attn(self.ln1(x), mask, cache)
        return x + self.mlp(self.ln2(x))


def block_mask(kinds, valid, cached_valid=None):
    """Attention mask for one chunk. kinds: per-position segment ids with sign: text/AR positions are
    causal (negative ids); positions of one image or query segment (same positive id) see each other.
    valid: (B, T) key mask (False = padding). cached_valid: (B, T0) keys already in the KV cache."""
    kinds = torch.as_tensor(kinds)
    T = len(kinds)
    causal = torch.ones(T, T, dtype=torch.bool).tril()
    same = (kinds[:, None] == kinds[None, :]) & (kinds[:, None] > 0)
    m = (causal | same)[None] & valid[:, None, :]                               # (B, T, T)
    if cached_valid is not None:
        m = torch.cat([cached_valid[:, None, :].expand(-1, T, -1), m], 2)
    return m[:, None]                                                            # (B, 1, T, T0 + T)

# ----------------------------------------------------------------------------- vision tower


class SemanticEncoder(nn.Module):
    """SigLIP stand-in: a small CNN image tower and word-transformer text tower trained with the sigmoid
    pairwise loss on (frame, envs describe() caption) pairs, then frozen. No pretrained weights exist here."""

    def __init__(self, cfg, embed=128):
        super().__init__()
        f, c = cfg.tok_down, cfg.sem_dim
        self.features = nn.Sequential(nn.PixelUnshuffle(f), nn.Conv2d(3 * f * f, c, 3, padding=1), nn.GELU(),
                                      nn.Conv2d(c, c, 3, padding=1), nn.GELU(), nn.Conv2d(c, c, 3, padding=1))
        self.img_proj = nn.Linear(9 * c, embed)   # pooled per cell of the 3x3 grid the captions speak of
        self.word = nn.Embedding(len(VOCAB), embed)
        self.pos = nn.Parameter(torch.zeros(L_CAPTION, embed))
        self.text = nn.ModuleList([Block(embed, 4, cfg.amp_attention) for _ in range(2)])
        self.txt_proj = nn.Linear(embed, embed)
        self.t, self.b = nn.Parameter(torch.tensor(math.log(10.0))), nn.Parameter(torch.tensor(-10.0))
        if cfg.sem_region_weight:   # created last, so the rest initializes as without it
            self.region_proj = nn.Linear(c, embed)
            self.t_region, self.b_region = nn.Parameter(torch.tensor(math.log(10.0))), nn.Parameter(torch.tensor(-10.0))

    def embed_image(self, x, xy=None):           # (B, 3, S, S) -> (B, E), unit norm; with xy (B, M, 2) also (B, M, E)
        h = F.gelu(self.features(x * 2 - 1))                                   # (B, c, S/f, S/f)
        img = F.normalize(self.img_proj(F.adaptive_avg_pool2d(h, 3).flatten(1)), dim=-1)
        if xy is None:
            return img
        at = F.grid_sample(h, xy[:, :, None] * 2 - 1, align_corners=False)[..., 0].transpose(1, 2)   # (B, M, c)
        return img, F.normalize(self.region_proj(at), dim=-1)

    def embed_text(self, ids):                   # (B, L) word ids -> (B, E), unit norm
        valid = ids != VOCAB.pad
        h = self.word(ids) + self.pos[: ids.shape[1]]
        mask = (valid[:, None, :] & valid[:, :, None] | torch.eye(ids.shape[1], dtype=torch.bool)[None])[:, None]
        for blk in self.text:
            h = blk(h, mask)
        h = (h * valid[..., None]).sum(1) / valid.sum(1, keepdim=True)
        return F.normalize(self.txt_proj(h), dim=-1)


def siglip_loss(img_emb, txt_emb, t, b, match=None):
    """SigLIP: -mean log sigmoid(z_ij * (t <x_i, y_j> + b)), z_ij = +1 on matching pairs, -1 otherwise.
    txt_emb (M >= B rows): text j < B belongs to image j; rows past B are extra negatives for every image.
    match (B, M) bool, if given, marks the matching pairs instead."""
    logits = img_emb @ txt_emb.T * t.exp() + b                                   # (B, M)
    match = torch.eye(*logits.shape, device=logits.device) if match is None else match.float()
    return -F.logsigmoid((2 * match - 1) * logits).sum() / len(logits)


def region_siglip_loss(sem, x, xy, names):
    """Not in the paper: SigLIP between the feature at each object's centre and the object's name, so that the
    frozen encoder's tokens say which tile (letter, colour) lies under them, as a web-pretrained SigLIP's can
    (dense image-text pretraining, e.g. RegionCLIP, Zhong et al. 2022). x (B, 3, S, S); xy (B, M, 2) centres;
    names (B, M, L) word ids, all padding where there is no object. Returns (global embeddings, loss)."""
    img, reg = sem.embed_image(x, xy)
    valid = names[..., 0] != VOCAB.pad                                           # (B, M)
    uniq, which = torch.unique(names[valid], dim=0, return_inverse=True)         # each distinct name once
    match = which[:, None] == torch.arange(len(uniq), device=x.device)[None]      # (R, U)
    return img, siglip_loss(reg[valid], sem.embed_text(uniq), sem.t_region, sem.b_region, match)


_LETTER_IDS = torch.tensor([VOCAB.stoi[c] for c in envs.LETTERS])
_COLOR_IDS = torch.tensor([VOCAB.stoi[c] for c in envs.COLORS])


def swap_one_word(ids, generator=None):
    """Hard negative captions (NegCLIP-style, Yuksekgonul et al. 2023): (B, L) caption ids -> the same captions
    with one letter word replaced by another letter (captions without tiles: one colour word by another colour),
    so that rejecting them takes reading the glyph (colour) at that place, not the scene's layout."""
    is_letter, is_color = torch.isin(ids, _LETTER_IDS), torch.isin(ids, _COLOR_IDS)
    pool = torch.where(is_letter.any(1, keepdim=True), is_letter, is_color)
    if not pool.any(1).all():
        raise ValueError("swap_one_word: a caption names no letter and no colour")
    pos = torch.multinomial(pool.float(), 1, generator=generator)[:, 0]          # (B,) the word to swap
    old, out = ids[torch.arange(len(ids)), pos], ids.clone()
    for words in (_LETTER_IDS, _COLOR_IDS):
        rows = torch.isin(old, words).nonzero()[:, 0]
        idx = (words[None] == old[rows, None]).float().argmax(1)                  # the old word's place in its list
        shift = torch.randint(1, len(words), (len(rows),), generator=generator)   # any other word of the list
        out[rows, pos[rows]] = words[(idx + shift) % len(words)]
    return out


class VisionTower(nn.Module):
    """[frozen semantic features, trainable spatial features] -> conv pooling (stride g) -> d_model tokens."""

    def __init__(self, cfg, tokenizer, semantic):
        super().__init__()
        self.cfg = cfg
        self.spatial = copy.deepcopy(tokenizer.trunk) if cfg.use_spatial else None
        if self.spatial is not None:
            self.spatial.requires_grad_(cfg.train_spatial)
        self.semantic = copy.deepcopy(semantic.features) if cfg.use_semantic else None
        if self.semantic is not None:
            self.semantic.requires_grad_(False)
        c_in = tokenizer.out_channels * cfg.use_spatial + cfg.sem_dim * cfg.use_semantic
        if c_in == 0:
            raise ValueError("the vision tower needs at least one of use_semantic / use_spatial")
        k, g = cfg.adapter_kernel or cfg.group, cfg.group   # padding keeps (S/f)/g positions per side
        if k < g:
            raise ValueError(f"adapter_kernel {k} must be 0 or >= group {g}")
        h = cfg.adapter_hidden   # a nonlinear layer that can assemble a glyph spread over 3 x 3 tokens first
        pool = nn.Conv2d(h or c_in, cfg.d_model, k, stride=g, padding=(k - g + 1) // 2)
        self.adapter = nn.Sequential(nn.Conv2d(c_in, h, 3, padding=1), nn.GELU(), pool) if h else pool

    def forward(self, x):                        # (B, 3, S, S) -> (B, N, d)
        feats = []
        if self.spatial is not None:
            feats.append(self.spatial(x * 2 - 1))
        if self.semantic is not None:
            with torch.no_grad():
                feats.append(self.semantic.eval()(x * 2 - 1))
        return self.adapter(torch.cat(feats, 1)).flatten(2).transpose(1, 2)

# ----------------------------------------------------------------------------- the unified model (Sec. 2.1)


def ids_to_targets(ids, cfg):
    """Tokenizer ids (B, G, G) -> planner targets (B, N, n_sub): each of the N positions holds a g x g
    block of ids, each id split into tok_bits/head_bits sub-ids (low bits first, as Open-MAGVIT2 factorizes)."""
    B, g, n = ids.shape[0], cfg.group, cfg.grid // cfg.group
    x = ids.view(B, n, g, n, g).permute(0, 1, 3, 2, 4).reshape(B, n * n, g * g)
    shifts = cfg.head_bits * torch.arange(cfg.tok_bits // cfg.head_bits, device=ids.device)
    return ((x[..., None] >> shifts) & (2 ** cfg.head_bits - 1)).reshape(B, n * n, -1)


def targets_to_ids(t, cfg):
    """Inverse of ids_to_targets: (..., N, n_sub) -> (..., G, G)."""
    lead, g, n = t.shape[:-2], cfg.group, cfg.grid // cfg.group
    chunks = cfg.tok_bits // cfg.head_bits
    shifts = cfg.head_bits * torch.arange(chunks, device=t.device)
    x = (t.reshape(*lead, n * n, g * g, chunks) << shifts).sum(-1)
    return x.reshape(-1, n, n, g, g).permute(0, 1, 3, 2, 4).reshape(*lead, n * g, n * g)


def onepass_sample(logits, k, greedy=False):
    """The one-pass head's sampler (Fig. 2): K image samples drawn from ONE set of logits, every position's
    sub-ids independently. logits: (B, N, n_sub, C) -> ids (B, K, N, n_sub)."""
    if greedy:
        return logits.argmax(-1)[:, None].expand(-1, k, -1, -1)
    return torch.distributions.Categorical(logits=logits).sample((k,)).transpose(0, 1)


def image_logprob(logits, ids):
    """log p(x) = sum_i log softmax(logits_i)[x_i] of image samples ids (B, K, N, S) under per-position logits
    (B, N, S, C): what the RL term (Eq. 4) differentiates. (B, K)"""
    logp = F.log_softmax(logits, -1)[:, None].expand(-1, ids.shape[1], -1, -1, -1)
    return logp.gather(-1, ids[..., None]).squeeze(-1).sum((2, 3))


class EVLP(nn.Module):
    """Vision tower + pre-LN transformer over [image tokens | task | instruction | action | N queries].
    Text is causal; each image segment and the query block attend within themselves and to all context."""
    T_MAX = 400   # position table size (grown when N is large: two images + text + N queries)

    def __init__(self, cfg, tokenizer, semantic):
        super().__init__()
        d, n_cls = cfg.d_model, 2 ** cfg.head_bits
        self.cfg = cfg
        self.vision = VisionTower(cfg, tokenizer, semantic)
        self.word = nn.Embedding(len(VOCAB), d)
        self.pos = nn.Parameter(torch.randn(max(self.T_MAX, 3 * cfg.n_pos + L_INSTR + L_ACT + 2), d) * 0.02)
        self.grid_pos = nn.Parameter(torch.randn(cfg.n_pos, d) * cfg.grid_pos_init)   # shared by image tokens and queries
        self.queries = nn.Parameter(torch.randn(cfg.n_pos, d) * 0.02)    # the learnable image query tokens
        if cfg.query_locality:   # (n_layer, n_head) logit bonus on the own position's x_t token
            self.locality = nn.Parameter(torch.full((cfg.n_layer, cfg.n_head), float(cfg.query_locality)))
        self.blocks = nn.ModuleList([Block(d, cfg.n_head, cfg.amp_attention) for _ in range(cfg.n_layer)])
        self.ln_f = nn.LayerNorm(d)
        self.lm_head = nn.Linear(d, len(VOCAB), bias=False)
        self.img_head = nn.Linear(d, cfg.n_sub * n_cls)                  # one-pass image head
        if cfg.copy_logit:   # a copy prior in the head: the image head predicts changes to x_t's own tokens
            if cfg.ar:
                raise ValueError("copy_logit is a one-pass head prior (EVLP-AR has no x_t ids at its steps)")
            self.copy_tok = copy.deepcopy(tokenizer).requires_grad_(False)   # frozen: codes x_t as the targets are coded
            self.copy_gain = nn.Parameter(torch.full((cfg.n_sub,), float(cfg.copy_logit)))
        if cfg.ar and cfg.maskgit_steps:
            raise ValueError("ar and maskgit_steps are two decoders of the image tokens: choose one")
        if cfg.ar or cfg.maskgit_steps:   # EVLP-AR and MaskGIT read sub-ids back in
            self.sub_embed = nn.Embedding(cfg.n_sub * n_cls, d)
        if cfg.ar:
            self.img_bos = nn.Parameter(torch.randn(d) * 0.02)

    # --- sequence assembly
    def _text(self, ids):
        return self.word(ids), ids != VOCAB.pad

    def context(self, images, task, instr=None, act_in=None):
        """Embeddings, segment kinds and key mask of [images | task | instr | <bos> action]."""
        B = images[0].shape[0]
        parts, kinds, valid = [], [], []
        for k, img in enumerate(images):
            parts.append(self.vision(img) + self.grid_pos)
            kinds += [k + 1] * self.cfg.n_pos
            valid.append(torch.ones(B, self.cfg.n_pos, dtype=torch.bool, device=img.device))
        for ids in [task] + [t for t in (instr, act_in) if t is not None]:
            e, v = self._text(ids)
            parts.append(e)
            valid.append(v | (ids == VOCAB.bos))
            kinds += [-1] * ids.shape[1]
        return torch.cat(parts, 1), kinds, torch.cat(valid, 1)

    def _image_inputs(self, B, prev_targets=None, frame=None, known=None):
        """Query block (one-pass) or, for AR, [<img-bos>, embedded positions 0..N-2] (causal). frame: x_t's
        context tokens (B, N, d), added to the queries under query_from_image. known (B, N): MaskGIT's decided
        positions, whose sub-ids (prev_targets) enter their queries."""
        if not self.cfg.ar:
            q = (self.queries + (frame if self.cfg.query_from_image else self.grid_pos)).expand(B, -1, -1)
            if known is not None:
                q = q + self._embed_sub(prev_targets) * known[..., None]
            return q, [QUERY] * self.cfg.n_pos
        emb = self._embed_sub(prev_targets[:, :-1])
        x = torch.cat([self.img_bos.expand(B, 1, -1), emb], 1) + self.grid_pos
        return x, [-1] * self.cfg.n_pos

    def _embed_sub(self, t):                     # (B, n, n_sub) -> (B, n, d)
        offs = torch.arange(self.cfg.n_sub, device=t.device) * 2 ** self.cfg.head_bits
        return self.sub_embed(t + offs).sum(-2)

    def run(self, x, kinds, valid, cache=None):
        """Run one chunk through the blocks, appending to `cache` (dict) when given."""
        T0 = cache["valid"].shape[1] if cache and "valid" in cache else 0
        x = x + self.pos[T0:T0 + x.shape[1]]
        mask = block_mask(kinds, valid, cache["valid"] if T0 else None).to(x.device)   # (B, 1, T, S)
        own = self._own_position(kinds, mask.shape[-1], x.device) if self.cfg.query_locality else None
        if own is not None:   # the bias needs an additive (float) mask
            mask = additive_mask(mask)
        layers = None
        if cache is not None:
            layers = cache.setdefault("layers", [dict() for _ in self.blocks])
            cache["valid"] = torch.cat([cache["valid"], valid], 1) if T0 else valid
        for i, blk in enumerate(self.blocks):
            m = mask if own is None else mask + self.locality[i][:, None, None] * own   # (B, h, T, S)
            x = blk(x, m, layers[i] if layers else None)
        return self.ln_f(x)

    def _own_position(self, kinds, n_keys, device):
        """(T, S) indicator: query i (this chunk's QUERY rows, in grid order) -> key i, x_t's token at the same
        grid position (x_t is always the first image, keys 0..N-1). None when the chunk has no queries."""
        rows = [t for t, k in enumerate(kinds) if k == QUERY]
        if not rows:
            return None
        own = torch.zeros(len(kinds), n_keys, device=device)
        own[rows, torch.arange(len(rows))] = 1.0
        return own

    def image_logits(self, h, x_t=None):         # (B, N, d) -> (B, N, n_sub, C)
        logits = self.img_head(h).view(*h.shape[:2], self.cfg.n_sub, 2 ** self.cfg.head_bits)
        if not self.cfg.copy_logit:
            return logits
        own = ids_to_targets(self.copy_tok.encode(x_t), self.cfg)                  # (B, N, n_sub) x_t's own sub-ids
        return logits + self.copy_gain[:, None] * F.one_hot(own, logits.shape[-1])

    def forward(self, images, task, instr=None, act_in=None, image_targets=None, want_image=True, known=None):
        """Teacher-forced pass. Returns (action logits (B, L, V) or None, image logits or None). known (B, N):
        MaskGIT's positions whose true sub-ids (image_targets) the queries are given."""
        x, kinds, valid = self.context(images, task, instr, act_in)
        n_ctx = x.shape[1]
        if want_image:
            q, qk = self._image_inputs(x.shape[0], image_targets, x[:, :self.cfg.n_pos], known)
            x, kinds = torch.cat([x, q], 1), kinds + qk
            valid = torch.cat([valid, torch.ones(q.shape[:2], dtype=torch.bool, device=q.device)], 1)
        h = self.run(x, kinds, valid)
        act = self.lm_head(h[:, n_ctx - act_in.shape[1]:n_ctx]) if act_in is not None else None
        img = self.image_logits(h[:, n_ctx:], images[0]) if want_image else None
        return act, img

    # --- inference
    @torch.no_grad()
    def plan(self, images, instr, k=1, greedy=True, text=True, image=True, resample=None):
        """Closed-loop planning: greedy action words, then K subgoal images (one pass, or AR steps).
        resample (B,) bool: rows that sample their words (a visual planner: its image) instead of the argmax.
        Returns action ids (B, L) or None, image sub-ids (B, K, N, n_sub) or None."""
        B, dev = images.shape[0], images.device
        task = torch.full((B, 1), VOCAB.stoi["<plan>"], device=dev)
        x, kinds, valid = self.context([images], task, instr)
        frame, cache = x[:, :self.cfg.n_pos], {}
        act = None
        if text:
            tok = torch.full((B, 1), VOCAB.bos, device=dev)
            x, kinds, valid = torch.cat([x, self.word(tok)], 1), kinds + [-1], torch.cat([valid, valid[:, :1]], 1)
            out, done = [], torch.zeros(B, dtype=torch.bool, device=dev)
            for i in range(L_ACT):
                logits = self.lm_head(self.run(x, kinds, valid, cache)[:, -1])
                nxt = logits.argmax(-1)
                if resample is not None:
                    nxt = torch.where(resample, torch.distributions.Categorical(logits=logits).sample(), nxt)
                nxt = torch.where(done, torch.full_like(nxt, VOCAB.pad), nxt)
                out.append(nxt)
                done |= nxt == VOCAB.eos
                if i < L_ACT - 1:   # feed it back (kept to the training length L_ACT so positions line up)
                    x, kinds, valid = self.word(nxt[:, None]), [-1], (nxt != VOCAB.pad)[:, None]
            act = torch.stack(out, 1)
        if not image:
            return act, None
        if not text:  # the context has not been run yet: it enters the cache with the image inputs below
            x0, k0, v0 = x, kinds, valid
        else:
            x0, k0, v0 = x[:, :0], [], valid[:, :0]
        if self.cfg.ar:
            return act, self._ar_sample(x0, k0, v0, cache, B, k, greedy)
        if self.cfg.maskgit_steps:
            return act, self._maskgit_sample(x0, k0, v0, cache, images, frame, k, greedy)
        q, qk = self._image_inputs(B, frame=frame)
        ones = torch.ones(q.shape[:2], dtype=torch.bool, device=dev)
        h = self.run(torch.cat([x0, q], 1), k0 + qk, torch.cat([v0, ones], 1), cache)
        logits = self.image_logits(h[:, -self.cfg.n_pos:], images)
        ids = onepass_sample(logits, k, greedy)
        if resample is not None and not text:   # with words, the image follows the (sampled) words
            ids = torch.where(resample[:, None, None, None], onepass_sample(logits, k), ids)
        return act, ids

    def _shared_prefix(self, x0, k0, v0, cache, k):
        """The context's KV cache (running x0 into it first if it has not run yet), repeated for K samples: B -> B*K."""
        if x0.shape[1]:
            self.run(x0, k0, v0, cache)
        rep = lambda t: t.repeat_interleave(k, 0)
        return {"valid": rep(cache["valid"]), "layers": [{n: rep(t) for n, t in l.items()} for l in cache["layers"]]}

    def _ar_sample(self, x0, k0, v0, cache, B, k, greedy):
        """EVLP-AR (Janus-style): N sequential steps, each one position's sub-ids, reusing a KV cache."""
        cache = self._shared_prefix(x0, k0, v0, cache, k)
        tok = (self.img_bos + self.grid_pos[0]).expand(B * k, 1, -1)
        ones = torch.ones(B * k, 1, dtype=torch.bool, device=tok.device)
        out = []
        for i in range(self.cfg.n_pos):
            logits = self.image_logits(self.run(tok, [-1], ones, cache))[:, 0]     # (B*K, n_sub, C)
            ids = logits.argmax(-1) if greedy else torch.distributions.Categorical(logits=logits).sample()
            out.append(ids)
            if i + 1 < self.cfg.n_pos:
                tok = self._embed_sub(ids[:, None]) + self.grid_pos[i + 1]
        return torch.stack(out, 1).view(B, k, self.cfg.n_pos, -1)

    def _maskgit_sample(self, x0, k0, v0, cache, images, frame, k, greedy):
        """MaskGIT-style decoding (Chang et al. 2022), the multi-step reference: T passes of the query block over
        the cached context. Each pass samples every undecided position, keeps the most confident ones up to a
        cosine schedule's count and feeds their sub-ids back in; after T passes every position is decided."""
        N, T = self.cfg.n_pos, self.cfg.maskgit_steps
        prefix = self._shared_prefix(x0, k0, v0, cache, k)
        images, frame = images.repeat_interleave(k, 0), frame.repeat_interleave(k, 0)   # (B*K, ...)
        ids = torch.zeros(len(frame), N, self.cfg.n_sub, dtype=torch.long, device=frame.device)   # (B*K, N, S)
        known = torch.zeros(len(frame), N, dtype=torch.bool, device=frame.device)
        for t in range(1, T + 1):
            q, qk = self._image_inputs(len(frame), ids, frame, known)
            step = {"valid": prefix["valid"], "layers": [dict(l) for l in prefix["layers"]]}   # queries stay uncached
            logits = self.image_logits(self.run(q, qk, torch.ones_like(known), step), images)     # (B*K, N, S, C)
            new = logits.argmax(-1) if greedy else torch.distributions.Categorical(logits=logits).sample()
            conf = F.log_softmax(logits, -1).gather(-1, new[..., None]).squeeze(-1).sum(-1)       # (B*K, N)
            n_known = N - math.floor(N * math.cos(math.pi / 2 * t / T))                          # N after step T
            keep = conf.masked_fill(known, float("inf")).argsort(1, descending=True).argsort(1) < n_known
            ids = torch.where((keep & ~known)[..., None], new, ids)
            known = keep
        return ids.view(-1, k, N, self.cfg.n_sub)


def maskgit_training_known(model, b):
    """MaskGIT's training mask (None unless --maskgit_steps, and in eval mode: the first pass's logits): per row,
    ceil(cos(pi/2 u) N) positions hidden (u ~ U[0, 1)), the rest given. (B, N) bool, True = the queries are given
    that position's true sub-ids."""
    if not (model.cfg.maskgit_steps and model.training):
        return None
    (B, N), dev = b["tgt_next"].shape[:2], b["tgt_next"].device
    hidden = torch.ceil(torch.cos(math.pi / 2 * torch.rand(B, 1, device=dev)) * N)
    return torch.rand(B, N, device=dev).argsort(1).argsort(1) >= hidden

# ----------------------------------------------------------------------------- losses (Sec. 2.2, 2.3)


def _lm_loss(logits, targets):
    """Mean over the L action words of -log P(a_i | a_<i, ...) (padding ignored)."""
    return F.cross_entropy(logits.flatten(0, 1), targets.flatten(), ignore_index=VOCAB.pad)


def _image_loss(logits, targets, known=None):
    """-log P(x^(0:N) | ...), averaged per sub-token (a constant rescaling of the sum in Eq. 2); under MaskGIT
    over the hidden positions only (F.cross_entropy ignores -100)."""
    if known is not None:
        targets = targets.masked_fill(known[..., None], -100)
    return F.cross_entropy(logits.flatten(0, 2), targets.flatten())


def _task(B, name, device):
    return torch.full((B, 1), VOCAB.stoi[name], device=device)


def idm_loss(model, b):
    """Eq. 1, inverse dynamics: the action words between x_t and x_{t+1}."""
    act, _ = model([b["x_t"], b["x_next"]], _task(len(b["x_t"]), "<idm>", b["x_t"].device),
                   act_in=b["act_in"], want_image=False)
    return _lm_loss(act, b["act"])


def idm_logprob(model, x_t, x_next, act):
    """log P(a | x_t, x_{t+1}) per row (B,): Eq. 1's likelihood of the words `act` (B, L) given a frame pair."""
    logits, _ = model([x_t, x_next], _task(len(x_t), "<idm>", x_t.device), act_in=shift_right(act), want_image=False)
    logp = F.log_softmax(logits.float(), -1).gather(-1, act[..., None]).squeeze(-1)   # (B, L)
    return (logp * (act != VOCAB.pad)).sum(1)


def fdm_loss(model, b):
    """Eq. 2, forward dynamics: the image tokens of x_{t+1} given x_t and the action."""
    known = maskgit_training_known(model, b)
    _, img = model([b["x_t"]], _task(len(b["x_t"]), "<fdm>", b["x_t"].device), act_in=b["act_in"],
                   image_targets=b["tgt_next"], known=known)
    return _image_loss(img, b["tgt_next"], known)


def caption_loss(model, b):
    """Not in the paper: the scene's caption (envs describe(): every object's colour, letter / size and place)
    from x_t alone, a stand-in for the image-text pretraining the paper's VLM brings. Its task marker is the
    <unk> slot, which no caption or instruction word maps to, so the vocabulary stays the default's."""
    cap = b["caption"][:, :int((b["caption"] != VOCAB.pad).sum(1).max())]   # (B, L) trimmed to the longest
    logits, _ = model([b["x_t"]], torch.full_like(cap[:, :1], VOCAB.unk), act_in=shift_right(cap), want_image=False)
    return _lm_loss(logits, cap)


def sft_loss(model, b):
    """Eq. 3: action words and subgoal image tokens given the instruction g and x_t (flags drop either)."""
    cfg, known = model.cfg, maskgit_training_known(model, b)
    act, img = model([b["x_t"]], _task(len(b["x_t"]), "<plan>", b["x_t"].device), b["instr"],
                     b["act_in"] if cfg.plan_text else None, image_targets=b["tgt_next"], want_image=cfg.generate,
                     known=known)
    loss = _lm_loss(act, b["act"]) if cfg.plan_text else 0.0
    return loss + (_image_loss(img, b["tgt_next"], known) if cfg.generate else 0.0), img


def group_advantages(rewards, eps=1e-6):
    """Rewards (B, K) -> advantages normalized within each group of K samples of one condition
    (Algorithm 2 normalizes 'per batch'; per group removes the condition's difficulty). std = 0 gives 0."""
    std = rewards.std(1, keepdim=True, unbiased=False)
    adv = (rewards - rewards.mean(1, keepdim=True)) / (std + eps)
    return torch.where(std > eps, adv, torch.zeros_like(adv))   # equal rewards carry no signal (and no rounding noise)


def rl_loss(logp, advantages, n_tokens):
    """Eq. 4: -1/K sum_k A_k log P(x^k | g, x_t, a_t); log P is divided by the token count so lambda is
    independent of N."""
    return -(advantages.detach() * logp / n_tokens).mean()


def rsft_loss(model, b, reward_fn, cfg):
    """Eq. 5 / Algorithm 2: L = L_SFT + lambda * L_RL, with the K samples drawn from the SAME forward
    pass that gives the SFT image logits (the one-pass head makes the RL term almost free)."""
    sft, logits = sft_loss(model, b)
    ids = onepass_sample(logits.detach(), cfg.samples)                 # (B, K, N, S): no extra forward
    logp = image_logprob(logits, ids)                                  # differentiable log P of each sample
    rewards = reward_fn(ids, b)                                        # (B, K)
    rl = rl_loss(logp, group_advantages(rewards), ids.shape[2] * ids.shape[3])
    return (sft if cfg.sft else 0.0) + cfg.rl_weight * rl, rewards

# ----------------------------------------------------------------------------- rewards (App. C.1, App. B.1)


@dataclass
class RewardConfig:
    """Algorithm 1 hyper-parameters (pixel units at 64 x 64)."""
    blur: int = 3            # Gaussian blur kernel before differencing
    thresh: int = 30         # absdiff threshold (max over RGB channels, 0-255)
    close: int = 3           # morphological closing kernel
    min_area: int = 4        # smallest change region kept, in pixels
    nms_iou: float = 0.5     # non-maximum suppression IoU
    tau: float = 0.3         # a Hungarian match counts if IoU >= tau
    lam: float = 1.0         # weight of the crop MSE (crops in [0, 1])
    gamma: float = 0.5       # penalty per unmatched region
    crop: int = 12           # crops are resized to crop x crop before the MSE


def _as_uint8(img, name):
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 4 or a.shape[1] < 4:
        raise ValueError(f"{name} must be an HxWx3 image with H, W >= 4, got shape {a.shape}")
    if a.dtype != np.uint8:
        a = np.nan_to_num(a.astype(np.float64), nan=0.0, posinf=1.0, neginf=0.0)
        a = (np.clip(a, 0, 1) * 255).round().astype(np.uint8) if a.max() <= 1.0 else np.clip(a, 0, 255).astype(np.uint8)
    return a


def box_iou(a, b):
    """Pairwise IoU of boxes (n, 4) and (m, 4) given as x0, y0, x1, y1 (exclusive)."""
    lt, rb = np.maximum(a[:, None, :2], b[None, :, :2]), np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.maximum(rb - lt, 0)                                                   # (n, m, 2) overlap sides
    inter = wh[..., 0] * wh[..., 1]
    area = lambda x: (x[:, 2] - x[:, 0]) * (x[:, 3] - x[:, 1])
    return inter / (area(a)[:, None] + area(b)[None] - inter + 1e-9)


def detect_regions(x0, x1, rc=RewardConfig()):
    """Dynamic regions between two frames: blur, absdiff, threshold, closing, contours -> boxes, NMS."""
    k = (rc.blur, rc.blur)
    d = cv2.absdiff(cv2.GaussianBlur(x0, k, 0), cv2.GaussianBlur(x1, k, 0))
    diff = np.maximum(np.maximum(d[..., 0], d[..., 1]), d[..., 2])   # max over RGB (10x faster than d.max(-1))
    mask = cv2.morphologyEx((diff > rc.thresh).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((rc.close, rc.close), np.uint8))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    boxes = [(x, y, x + w, y + h) for x, y, w, h in map(cv2.boundingRect, contours) if w * h >= rc.min_area]
    boxes = np.array(sorted(boxes, key=lambda b: -(b[2] - b[0]) * (b[3] - b[1])), np.float64).reshape(-1, 4)
    keep = []
    for i in range(len(boxes)):   # greedy NMS, largest first
        if not keep or box_iou(boxes[i:i + 1], boxes[keep]).max() < rc.nms_iou:
            keep.append(i)
    return boxes[keep]


def _crop(img, box, size):
    x0, y0, x1, y1 = box.astype(int)
    return cv2.resize(img[y0:max(y1, y0 + 1), x0:max(x1, x0 + 1)], (size, size), interpolation=cv2.INTER_AREA) / 255.0


def dynamic_reward(x_t, x_gen, x_real, rc=RewardConfig(), return_details=False, x_t_gen=None):
    """Algorithm 1, dynamic-alignment reward: do the regions that change from x_t to the generated frame
    match, in place and appearance, the regions that change in the real next frame?
    r = (sum_M [IoU - lam * MSE(crops)] - gamma (|B_label| + |B_gen| - 2|M|)) / max(1, min(|B_label|, |B_gen|)).
    Both-empty case (nothing changed, nothing imagined): r = 1, the score of one perfect match.
    x_t_gen (not in the paper): the frame the generated one is differenced against instead of x_t, e.g. x_t
    through the same tokenizer, so that its reconstruction errors do not count as imagined moves."""
    x_t, x_gen, x_real = _as_uint8(x_t, "x_t"), _as_uint8(x_gen, "x_gen"), _as_uint8(x_real, "x_real")
    x_t_gen = x_t if x_t_gen is None else _as_uint8(x_t_gen, "x_t_gen")
    if not x_t.shape == x_gen.shape == x_real.shape == x_t_gen.shape:
        raise ValueError(f"frames must share one shape, got {x_t.shape}, {x_gen.shape}, {x_real.shape}, {x_t_gen.shape}")
    b_label, b_gen = detect_regions(x_t, x_real, rc), detect_regions(x_t_gen, x_gen, rc)
    matches = []
    if len(b_label) and len(b_gen):
        iou = box_iou(b_label, b_gen)
        rows, cols = linear_sum_assignment(-iou)
        matches = [(i, j, iou[i, j]) for i, j in zip(rows, cols) if iou[i, j] >= rc.tau]
    if not len(b_label) and not len(b_gen):
        r = 1.0
    else:
        score = sum(v - rc.lam * np.mean((_crop(x_real, b_label[i], rc.crop) - _crop(x_gen, b_gen[j], rc.crop)) ** 2)
                    for i, j, v in matches)
        r = (score - rc.gamma * (len(b_label) + len(b_gen) - 2 * len(matches))) / max(1, min(len(b_label), len(b_gen)))
    if return_details:
        return float(r), {"label": b_label, "gen": b_gen, "matches": matches}
    return float(r)


def jpeg_kb(img, quality=95):
    """JPEG size in kB: DDPO's compressibility (reward = -size) and incompressibility (+size), App. B.1."""
    ok, buf = cv2.imencode(".jpg", _as_uint8(img, "img")[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    return len(buf) / 1000.0


def psnr(a, b):
    """PSNR in dB of uint8 images (H, W, 3) or (B, H, W, 3), per image; identical images give 100."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim == 3:
        a, b = a[None], b[None]
    mse = ((a - b) ** 2).reshape(len(a), -1).mean(1)
    return np.where(mse == 0, 100.0, 10 * np.log10(255.0 ** 2 / np.maximum(mse, 1e-12)))


def ssim(a, b):
    """Mean SSIM (Wang et al. 2004, 7x7 Gaussian window) of uint8 RGB images, per image."""
    a, b = np.atleast_3d(a), np.atleast_3d(b)
    a, b = (a[None], b[None]) if a.ndim == 3 else (a, b)
    out = []
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    for x, y in zip(a.astype(np.float64), b.astype(np.float64)):
        blur = lambda z: cv2.GaussianBlur(z, (7, 7), 1.5)
        mx, my = blur(x), blur(y)
        vx, vy, cxy = blur(x * x) - mx ** 2, blur(y * y) - my ** 2, blur(x * y) - mx * my
        out.append((((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (vx + vy + c2))).mean())
    return np.array(out)

# ----------------------------------------------------------------------------- low-level policy (App. E)


class Policy(nn.Module):
    """Mini-CLIPort / Transporter: a fully convolutional net giving pick and place heatmaps over the image.
    Conditioning: `language` (the planner's action words, by cross-attention from the bottleneck to the
    words), `image` (the subgoal frame as extra input channels), `multimodal` (both; the paper's variant),
    `instruction` (the high-level instruction alone: the end-to-end CLIPort baseline). The place pass also
    sees a heatmap of the chosen pick, as Transporter conditions placing on the picked object. `policy_coords` adds
    two channels holding each pixel's x and y (CoordConv, Liu et al. 2018): a fully convolutional net barely knows
    where on the table a pixel is, which words like "the top left corner" or "the bottom side" ask for.
    `policy_absent` (not in the paper) adds one logit after the S*S pick pixels: the words name nothing on the table."""

    def __init__(self, cfg, mode):
        super().__init__()
        if mode not in ("language", "image", "multimodal", "instruction"):
            raise ValueError(f"unknown policy mode {mode!r}")
        c, self.mode = cfg.policy_width, mode
        self.uses_goal, self.uses_text = mode in ("image", "multimodal"), mode != "image"
        self.coords = cfg.policy_coords
        self.enc1 = nn.Conv2d(3 + 3 * self.uses_goal + 1 + 2 * self.coords, c, 3, padding=1)
        self.enc2 = nn.Conv2d(c, 2 * c, 4, stride=2, padding=1)
        self.enc3 = nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1)
        if self.uses_text:
            self.word = nn.Embedding(len(VOCAB), 4 * c)
            self.wpos = nn.Parameter(torch.randn(max(L_ACT, L_INSTR), 4 * c) * 0.02)
            self.xattn = nn.MultiheadAttention(4 * c, 4, batch_first=True)
        self.mid = nn.Conv2d(4 * c, 4 * c, 3, padding=1)
        self.dec2 = nn.ConvTranspose2d(4 * c, 2 * c, 2, stride=2)   # k = stride: cheap, no checkerboard
        self.dec1 = nn.ConvTranspose2d(4 * c, c, 2, stride=2)
        self.out = nn.Conv2d(2 * c, 1, 3, padding=1)
        self.absent = nn.Linear(4 * c, 1) if cfg.policy_absent > 0 and self.uses_text and mode != "instruction" else None

    def forward(self, img, goal, text, pick_map):
        """img, goal: (B, 3, S, S) in [0,1]; text: (B, L) word ids; pick_map: (B, 1, S, S) -> (B, S*S) logits
        (B, S*S + 1 with the absent output: the last one, from the bottleneck's strongest response to the words)."""
        x = torch.cat([img * 2 - 1] + ([goal * 2 - 1] if self.uses_goal else []) + [pick_map], 1)
        if self.coords:   # (B, 2, S, S): x and y in [-1, 1]
            g = torch.linspace(-1, 1, img.shape[-1], device=img.device)
            x = torch.cat([x, torch.stack(torch.meshgrid(g, g, indexing="xy")).expand(len(x), -1, -1, -1)], 1)
        h1 = F.gelu(self.enc1(x))                                    # (B, c, S, S)
        h2 = F.gelu(self.enc2(h1))                                   # (B, 2c, S/2, S/2)
        h3 = F.gelu(self.enc3(h2))                                   # (B, 4c, S/4, S/4)
        if self.uses_text:
            B, C, H, W = h3.shape
            words = self.word(text) + self.wpos[: text.shape[1]]
            q = h3.flatten(2).transpose(1, 2)
            att, _ = self.xattn(q, words, words, key_padding_mask=text == VOCAB.pad)
            h3 = h3 + att.transpose(1, 2).view(B, C, H, W)
        h3 = F.gelu(self.mid(h3))
        u2 = F.gelu(self.dec2(h3))
        u1 = F.gelu(self.dec1(torch.cat([u2, h2], 1)))
        pixels = self.out(torch.cat([u1, h1], 1)).flatten(1)                       # (B, S*S)
        return pixels if self.absent is None else torch.cat([pixels, self.absent(h3.amax((2, 3)))], 1)

    @staticmethod
    def heatmap(xy, S, sigma=1.5):
        """(B, 2) table coordinates -> (B, 1, S, S) Gaussian blob."""
        g = torch.arange(S, dtype=torch.float32, device=xy.device) + 0.5
        px = xy * S
        d = (g[None, None, :] - px[:, 0, None, None]) ** 2 + (g[None, :, None] - px[:, 1, None, None]) ** 2
        return torch.exp(-d / (2 * sigma ** 2))[:, None]

    @torch.no_grad()
    def act(self, img, goal, text, resample=None):
        """Greedy pick then place (table coordinates, (B, 2) each). resample (B,) bool: rows that sample their pick
        from the pick heatmap's softmax instead (System's retry_pick); the place stays the argmax given the pick."""
        S = img.shape[-1]
        zero = torch.zeros(img.shape[0], 1, S, S, device=img.device)
        logits = self(img, goal, text, zero)[:, :S * S]                               # (B, S*S): the table only
        idx = logits.argmax(-1)
        if resample is not None:
            idx = torch.where(resample, torch.distributions.Categorical(logits=logits).sample(), idx)
        pick = _pixel_to_xy(idx, S)
        place = _pixel_to_xy(self(img, goal, text, self.heatmap(pick, S))[:, :S * S].argmax(-1), S)
        return pick, place


def _pixel_to_xy(idx, S):
    return torch.stack([(idx % S).float() + 0.5, (idx // S).float() + 0.5], -1) / S


def _xy_to_pixel(xy, S):
    p = (xy * S).long().clamp(0, S - 1)
    return p[:, 1] * S + p[:, 0]


def swap_object_word(act, names, xy, share):
    """Not in the paper: negatives for the policy's absent output. For a `share` of the rows of action words act
    (B, L) (those that pick), one word of the object's name ("pink letter B", "small red block": act[:, 2:5]) is
    changed to another word of its kind (colour, letter or size). names (B, M, L_NAME) / xy (B, M, 2): the pickable
    objects on the table (`_object_names`). Returns the words, the pick target pixel's table xy where the new name is
    on the table (else NaN: absent) and the rows changed (B,) bool."""
    B, dev = len(act), act.device
    rows = (act[:, 0] == VOCAB.stoi["pick"]) & (torch.rand(B, device=dev) < share)
    obj = act[:, 2:5].clone()                                                      # (B, 3)
    kinds = [_COLOR_IDS.to(dev), _LETTER_IDS.to(dev), torch.tensor([VOCAB.stoi[w] for w in envs.SIZES], device=dev)]
    pos = torch.multinomial(torch.stack([sum(torch.isin(obj[:, i], k) for k in kinds) for i in range(3)], 1).float()
                            .clamp(min=1e-6), 1)[:, 0]                             # (B,) which word changes
    old = obj[torch.arange(B), pos]
    for words in kinds:
        r = (torch.isin(old, words) & rows).nonzero()[:, 0]
        idx = (words[None] == old[r, None]).float().argmax(1)
        obj[r, pos[r]] = words[(idx + torch.randint(1, len(words), (len(r),), device=dev)) % len(words)]
    out = act.clone()
    out[rows, 2:5] = obj[rows]
    match = (names[..., :3] == obj[:, None]).all(-1)                               # (B, M): the new name's object
    target = torch.where(match.any(1, keepdim=True), xy[torch.arange(B), match.float().argmax(1)], float("nan"))
    return out, target, rows


def policy_loss(policy, b, goal_dropout=0.0, absent_share=0.0):
    """Cross-entropy of the expert pick and place pixels (App. E); the place pass sees the expert pick.
    goal_dropout (multimodal only): the chance that a sample's goal image is x_t itself, i.e. carries no
    information, so the words must suffice when an imagined subgoal is poor. absent_share (not in the paper, needs
    the absent output): that share of the pick pass reads words naming another object (`swap_object_word`), with
    x_t as its goal image, and its target is that object or the absent output; the place pass keeps the true words."""
    S = b["x_t"].shape[-1]
    text = b["instr"] if policy.mode == "instruction" else b["act"]
    zero = torch.zeros(len(b["x_t"]), 1, S, S, device=b["x_t"].device)
    goal = b.get("goal", b["x_next"])   # the planner's subgoals where the policy trains on them (policy_goal)
    if policy.mode == "multimodal" and goal_dropout > 0:
        drop = torch.rand(len(goal), 1, 1, 1, device=goal.device) < goal_dropout
        goal = torch.where(drop, b["x_t"], goal)
    pick_text, pick_goal, pick_target = text, goal, _xy_to_pixel(b["pick"], S)
    if absent_share > 0 and policy.absent is not None:
        pick_text, xy, swapped = swap_object_word(b["act"], b["obj_name"], b["obj_xy"], absent_share)
        pick_goal = torch.where(swapped[:, None, None, None], b["x_t"], goal) if policy.uses_goal else goal
        absent = torch.full_like(pick_target, S * S)
        pick_target = torch.where(swapped, torch.where(xy[:, 0].isnan(), absent, _xy_to_pixel(xy.nan_to_num(), S)),
                                  pick_target)
    lp = policy(b["x_t"], pick_goal, pick_text, zero)
    lq = policy(b["x_t"], goal, text, Policy.heatmap(b["pick"], S))[:, :S * S]
    return F.cross_entropy(lp, pick_target) + F.cross_entropy(lq, _xy_to_pixel(b["place"], S))

# ----------------------------------------------------------------------------- data


def _encode_texts(texts, length, truncate=False):
    out = []
    for t in texts:
        words = str(t).split()
        if truncate:
            words = words[: length - 1]
        out.append(VOCAB.encode(" ".join(words), length))
    return torch.tensor(out, dtype=torch.long)


def _object_names(demos):
    """visible_objects() rows -> {"obj_name": (n, M, L_NAME) word ids, all padding where there is no object,
    "obj_xy": (n, M, 2)}."""
    names = demos["obj_name"]
    ids = _encode_texts(names.ravel(), L_NAME).view(*names.shape, L_NAME)
    return {"obj_name": ids * torch.from_numpy(names != "")[..., None], "obj_xy": torch.from_numpy(demos["obj_xy"])}


def to_tensors(demos):
    """envs.collect arrays -> torch tensors used by every stage (frames in [0, 1], word ids)."""
    img = lambda a: torch.from_numpy(a).permute(0, 3, 1, 2).float() / 255
    act = _encode_texts(demos["action"], L_ACT)
    return {"x_t": img(demos["x_t"]), "x_next": img(demos["x_next"]), "act": act,
            "act_in": shift_right(act),
            "instr": _encode_texts(demos["instruction"], L_INSTR),
            "caption": _encode_texts(demos["caption"], L_CAPTION, truncate=True),
            **(_object_names(demos) if "obj_name" in demos else {}),   # demos collected since session 32
            "pick": torch.from_numpy(demos["pick"]).float(), "place": torch.from_numpy(demos["place"]).float(),
            "task": np.asarray(demos["task"]), "episode": np.asarray(demos["episode"])}


def to_u8(t):                                   # (B, 3, S, S) in [0, 1] -> (B, S, S, 3) uint8
    return (t.permute(0, 2, 3, 1).float().cpu().numpy() * 255).round().astype(np.uint8)


def batch_of(D, idx, device="cpu"):
    return {k: (v[idx].to(device) if torch.is_tensor(v) else v[idx]) for k, v in D.items()}


def _family_of(tasks):
    return np.array([envs.TASKS[t].family for t in tasks])


def heldout_batch(V, n, device="cpu"):
    """n held-out transitions spread evenly over V. V is in task order (envs.collect), so its first n rows
    would hold only the first tasks (before 2026-12-15 every held-out planner / policy metric was stacking only)."""
    idx = torch.linspace(0, len(V["x_t"]) - 1, min(n, len(V["x_t"]))).round().long()
    return batch_of(V, idx, device)


def per_family(hits, tasks):
    """Mean of a per-row 0/1 list by family (which families the planner's words fail on)."""
    hits, fam = np.asarray(hits, float), _family_of(tasks)
    return {f: float(hits[fam == f].mean()) for f in envs.FAMILIES if (fam == f).any()}

# ----------------------------------------------------------------------------- checkpoints


ARCH_FIELDS = {  # the config fields a stage's weights depend on (a mismatch is refused on load)
    "tokenizer": ("image_size", "tok_down", "tok_bits", "tok_width", "tok_enc_width", "tok_enc_kernel", "tok_dec_hidden",
                  "head_bits"),
    "semantic": ("image_size", "tok_down", "sem_dim", "sem_region_weight"),
    "planner": ("image_size", "tok_down", "tok_bits", "tok_width", "tok_enc_width", "tok_enc_kernel", "sem_dim", "group",
                "adapter_kernel", "adapter_hidden", "head_bits", "d_model", "n_layer", "n_head", "use_semantic",
                "use_spatial", "ar", "maskgit_steps", "query_from_image", "query_locality", "copy_logit"),
    "policy": ("image_size", "policy_width", "policy_coords", "policy_absent"),
}
_PRETRAIN = ("seed", "amp", "amp_attention", "episodes", "batch", "lr", "weight_decay", "pretrain_steps", "idm", "fdm",
             "generate", "caption_weight", "train_spatial", "grid_pos_init", "maskgit_steps")
_SFT = (*_PRETRAIN, "sft_steps", "plan_text", "sft_idm_weight")   # each planner stage continues from the one before it
_LAST = (*_SFT, "sft", "rsft_steps", "rl", "rl_weight", "samples", "reward", "last_lr")
TRAIN_FIELDS = {  # ... and the fields a stage's training reads: a run resumed with other values refuses that stage
    "tokenizer": ("seed", "amp", "episodes", "tok_steps", "tok_batch", "tok_lr", "entropy_weight", "entropy_temp", "entropy_group",
                  "commit_weight", "fg_weight", "tok_dec_steps", "tok_dec_lr"),
    "semantic": ("seed", "amp", "amp_attention", "episodes", "sem_steps", "sem_lr", "sem_warmup", "sem_hard_negatives",
                 "sem_region_weight"),
    "planner_pretrain": _PRETRAIN, "planner_sft": _SFT, "planner_rsft": _LAST, "planner_sft_more": _LAST,
    "planner_dagger": (*_LAST, "dagger_steps"),
    "policy": ("seed", "amp", "episodes", "batch", "policy_steps", "goal_dropout", "policy_goal", "policy_absent"),
}


def train_fields(stage):
    """TRAIN_FIELDS of a pipeline stage name (policy_<mode>, planner_dagger<r> and policy_dagger<r> by prefix)."""
    key = "policy" if stage.startswith("policy_") else stage.rstrip("0123456789")
    return TRAIN_FIELDS[key] + (("dagger_steps",) if stage.startswith("policy_dagger") else ())


def save_ckpt(path, modules, cfg, metrics):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    torch.save({"config": asdict(cfg), "state": {k: m.state_dict() for k, m in modules.items()}, "metrics": metrics}, tmp)
    os.replace(tmp, path)   # a crash mid-write never leaves a truncated checkpoint behind


# a field's value in configs saved before it existed
BEFORE_FIELD = {"sem_warmup": 0.03, "tok_batch": 64, "amp": False, "amp_attention": False}


def config_from_dict(d):
    """A stored config dict as a Config: fields added after it was saved take the behaviour before they existed
    (their default, or BEFORE_FIELD's value), the adapter kernel is made explicit (0 means g) and amp_attention
    counts only under amp (a float32 run attends in float32 whatever it says)."""
    c = replace(Config(), **{**BEFORE_FIELD, **{k: v for k, v in d.items() if k in Config.__dataclass_fields__}})
    return replace(c, adapter_kernel=c.adapter_kernel or c.group, amp_attention=c.amp and c.amp_attention)


def load_run(name, until="policy"):
    """A finished run under runs/<name>: its metrics.json, its Config and (tok, sem, planner, policy) loaded stage by
    stage by the pipeline (None past `until`)."""
    m = json.load(open(os.path.join("runs", name, "metrics.json")))
    cfg = config_from_dict(m["config"])
    return m, cfg, pipeline(cfg, progress=False, until=until)[1]


def config_diff(stored, cfg, fields=None):
    """{field: (stored, now)} for the `fields` (default: all) where a stored config dict and cfg differ."""
    a, b = asdict(config_from_dict(stored)), asdict(config_from_dict(asdict(cfg)))
    return {f: (a[f], b[f]) for f in fields or a if a[f] != b[f]}


def load_ckpt(path, modules, cfg, kind, stage=None):
    """Load state dicts saved by save_ckpt (weights_only=True: no code runs from the file). The stored config must
    match cfg in the ARCH_FIELDS of `kind` and, given the pipeline `stage` the file holds, in its train_fields."""
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise RuntimeError(f"checkpoint {path} is corrupt or truncated ({type(e).__name__}: {e}); delete it to retrain") from None
    if not isinstance(ck, dict) or not {"config", "state", "metrics"} <= set(ck):
        raise RuntimeError(f"checkpoint {path} is not an EVLP-mini checkpoint")
    diff = config_diff(ck["config"], cfg, ARCH_FIELDS[kind] + (train_fields(stage) if stage else ()))
    if diff:
        raise ValueError(f"checkpoint {path} was trained with another config {diff} (stored, now); "
                         "use another --name or delete it")
    for k, m in modules.items():
        try:
            m.load_state_dict(ck["state"][k])
        except (KeyError, RuntimeError) as e:
            raise ValueError(f"checkpoint {path} does not match the {k} model: {e}") from None
    return ck["metrics"]

# ----------------------------------------------------------------------------- scale-out (torchrun + DDP)


def dist_rank():
    return torch.distributed.get_rank() if torch.distributed.is_initialized() else 0


def dist_world():
    return torch.distributed.get_world_size() if torch.distributed.is_initialized() else 1


def init_distributed(cfg):
    """Under `torchrun --nproc_per_node=N` join the process group (gloo on CPU, nccl on CUDA), give each
    rank its GPU and its share of the CPU threads. A plain `python evlp.py` changes nothing."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1 or torch.distributed.is_initialized():
        return cfg
    cuda = cfg.device.startswith("cuda")
    torch.distributed.init_process_group("nccl" if cuda else "gloo")
    if cuda:
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        cfg = replace(cfg, device=f"cuda:{local}")
    return replace(cfg, threads=max(1, cfg.threads // world))


def _barrier():
    if dist_world() > 1:
        torch.distributed.barrier()


def weights_digest(modules):
    """sha1 over every tensor of the modules' state dicts: equal digests = bit-identical weights."""
    h = hashlib.sha1()
    for m in modules.values():
        for k, v in m.state_dict().items():
            h.update(k.encode())
            h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _rank_digests(modules):
    """The weights digest of every rank (all_gather), for the in-sync check after each DDP stage."""
    d = weights_digest(modules)
    if dist_world() == 1:
        return [d]
    out = [None] * dist_world()
    torch.distributed.all_gather_object(out, d)
    return out

# ----------------------------------------------------------------------------- training stages


class _StepModule(nn.Module):
    """One training step as a module, so DDP sees exactly one forward per step however often the stage's
    loss calls its models (IDM + FDM, K reward samples)."""

    def __init__(self, module, step_fn):
        super().__init__()
        self.module, self.step_fn = module, step_fn

    def forward(self, step):
        return self.step_fn(step)


def _loop(module, steps, lr, desc, step_fn, cfg, clip=1.0, probe=None, warmup=0.03):
    """AdamW + warmup/cosine loop with a tqdm bar; returns the loss trace and `probe()` (a held-out score, no
    gradients) logged 9 times along the schedule. Under torchrun the step runs in DistributedDataParallel
    (weights broadcast from rank 0, gradients averaged over ranks)."""
    params = [p for p in module.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=cfg.weight_decay)
    net = _StepModule(module, step_fn)
    if dist_world() > 1:
        net = torch.nn.parallel.DistributedDataParallel(net, find_unused_parameters=True)
    trace, curve, every = [], [], max(1, steps // 8)
    bar = tqdm(range(steps), desc=desc, leave=False, mininterval=1.0, disable=dist_rank() > 0)
    for step in bar:
        if probe is not None and step % every == 0:
            curve.append((step, probe()))
        for g in opt.param_groups:
            g["lr"] = cosine_lr(step, steps, lr, warmup)
        with torch.autocast(torch.device(cfg.device).type, dtype=torch.bfloat16, enabled=cfg.amp):
            loss = net(step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if clip:
            torch.nn.utils.clip_grad_norm_(params, clip)
        opt.step()
        trace.append(loss.item())
        if step % 20 == 0:
            bar.set_postfix(loss=f"{trace[-1]:.3f}")
    if probe is not None:
        curve.append((steps, probe()))
    return trace, curve


def _sampler(n, batch, seed):
    """Random batch indices; under DDP each rank draws its own batch/world share (the global batch stays)."""
    g = torch.Generator().manual_seed(seed + 1000 * dist_rank())
    return lambda: torch.randint(0, n, (max(1, batch // dist_world()),), generator=g)


def train_tokenizer(cfg, D, V, probe=None):
    """The LFQ tokenizer on every collected frame (Sec. 2.1); `probe(tok)` is logged 9 times as "heldout_curve"."""
    tok = Tokenizer(cfg).to(cfg.device)
    frames = torch.cat([D["x_t"], D["x_next"]])
    draw = _sampler(len(frames), cfg.tok_batch, cfg.seed)
    _, curve = _loop(tok, cfg.tok_steps, cfg.tok_lr, "tokenizer",
                     lambda s: tokenizer_loss(tok, frames[draw()].to(cfg.device), cfg)[0], cfg,
                     probe=probe and (lambda: probe(tok)))
    if cfg.tok_dec_steps:   # not in the paper: the decoder alone, on codes that no longer move under it
        def decoder_step(s):
            x = frames[draw()].to(cfg.device)
            q = ids_to_bits(tok.encode(x), cfg.tok_bits)   # encode runs under no_grad: only the decoder learns
            return reconstruction_loss(tok.decoder(q), x, cfg)
        _, dec_curve = _loop(tok.decoder, cfg.tok_dec_steps, cfg.tok_dec_lr, "tokenizer decoder", decoder_step, cfg,
                             probe=probe and (lambda: probe(tok)))
        curve += [(cfg.tok_steps + s, m) for s, m in dec_curve[1:]]   # its first probe is the joint steps' last
    return tok, {**tokenizer_metrics(tok, V, cfg), **({"heldout_curve": curve} if probe else {})}


def tokenizer_metrics(tok, V, cfg):
    """Held-out reconstruction PSNR / SSIM per family and codebook perplexity."""
    x = V["x_next"]
    rec, ids = [], []
    for i in range(0, len(x), 256):
        t = tok.encode(x[i:i + 256].to(cfg.device))
        ids.append(t.flatten().cpu())
        rec.append(tok.decode(t).cpu())
    real, rec = to_u8(x), to_u8(torch.cat(rec))
    p, s, fam = psnr(real, rec), ssim(real, rec), _family_of(V["task"])
    counts = torch.unique(torch.cat(ids), return_counts=True)[1].float()   # codes used only: 2^bits may not fit
    prob = counts / counts.sum()
    ppl = float(torch.exp(-(prob * prob.log()).sum()))
    return {"psnr": float(p.mean()), "ssim": float(s.mean()), "perplexity": ppl, "codes_used": len(counts),
            "per_family": {f: {"psnr": float(p[fam == f].mean()), "ssim": float(s[fam == f].mean())}
                           for f in envs.FAMILIES if (fam == f).any()}}


def train_semantic(cfg, D, probe=None):
    """The SigLIP stand-in on (frame, caption) pairs; `probe(sem)` is logged 9 times as "heldout_curve"."""
    sem = SemanticEncoder(cfg).to(cfg.device)
    draw = _sampler(len(D["x_t"]), 64, cfg.seed + 1)
    swaps = torch.Generator().manual_seed(cfg.seed + 7)   # the hard negatives' own stream: the batches stay the same

    if cfg.sem_region_weight and "obj_name" not in D:
        raise ValueError("sem_region_weight needs demos with obj_name / obj_xy (collected since session 32): "
                         "use a new --name")

    def step(s):
        i = draw()
        caps, x = D["caption"][i], D["x_t"][i].to(cfg.device)
        if cfg.sem_hard_negatives:
            caps = torch.cat([caps, swap_one_word(caps, swaps)])
        if not cfg.sem_region_weight:
            return siglip_loss(sem.embed_image(x), sem.embed_text(caps.to(cfg.device)), sem.t, sem.b)
        img, region = region_siglip_loss(sem, x, D["obj_xy"][i].to(cfg.device), D["obj_name"][i].to(cfg.device))
        return siglip_loss(img, sem.embed_text(caps.to(cfg.device)), sem.t, sem.b) + cfg.sem_region_weight * region
    _, curve = _loop(sem, cfg.sem_steps, cfg.sem_lr, "semantic", step, cfg, probe=probe and (lambda: probe(sem)),
                     warmup=cfg.sem_warmup)
    return sem, ({"heldout_curve": curve} if probe else {})


@torch.no_grad()
def semantic_metrics(sem, V, cfg, n=64, trials=20):
    """Held-out frame -> caption retrieval: top-1 among n candidates drawn at random (captions of other tasks
    are easy negatives) and among n drawn from the frame's own task (they differ in which objects are where);
    and how often the frame's own caption beats it with one letter (colour) word swapped (swap_one_word)."""
    rng = np.random.default_rng(0)
    caps, tasks = V["caption"], np.asarray(V["task"])

    def top1(groups):
        hits = total = 0
        for idx in groups:
            sim = sem.embed_image(V["x_t"][idx].to(cfg.device)) @ sem.embed_text(caps[idx].to(cfg.device)).T
            same = (caps[idx][:, None] == caps[idx][None]).all(-1)      # duplicate captions count as correct
            hits += int(same[torch.arange(len(idx)), sim.argmax(1).cpu()].sum())
            total += len(idx)
        return hits / total
    mixed = [rng.choice(len(caps), size=min(n, len(caps)), replace=False) for _ in range(trials)]
    own = [rng.choice(np.flatnonzero(tasks == t), size=min(n, int((tasks == t).sum())), replace=False) for t in np.unique(tasks)]
    # does the encoder read what a caption says at a place? its caption against it with one word swapped
    swapped = swap_one_word(caps, torch.Generator().manual_seed(0))
    img = torch.cat([sem.embed_image(V["x_t"][i:i + 256].to(cfg.device)) for i in range(0, len(caps), 256)])
    sim = lambda c: torch.cat([(img[i:i + 256] * sem.embed_text(c[i:i + 256].to(cfg.device))).sum(-1)
                               for i in range(0, len(c), 256)]).cpu()
    wins, letter = sim(caps) > sim(swapped), torch.isin(caps, _LETTER_IDS).any(1)
    rate = lambda rows: float(wins[rows].float().mean()) if rows.any() else None
    out = {"heldout_tasks": len(own), "retrieval_top1": top1(mixed), "candidates": min(n, len(caps)),
           "retrieval_top1_same_task": top1(own),
           "swap_letter_rejected": rate(letter), "swap_colour_rejected": rate(~letter)}
    if hasattr(sem, "region_proj") and "obj_name" in V:   # the feature at an object's centre -> its name, of every name
        valid = V["obj_name"][..., 0] != VOCAB.pad
        reg = torch.cat([sem.embed_image(V["x_t"][i:i + 256].to(cfg.device), V["obj_xy"][i:i + 256].to(cfg.device))[1]
                         for i in range(0, len(caps), 256)])[valid.to(cfg.device)]
        uniq, which = torch.unique(V["obj_name"][valid], dim=0, return_inverse=True)
        hit = (reg @ sem.embed_text(uniq.to(cfg.device)).T).argmax(1).cpu() == which
        tile = torch.isin(V["obj_name"][valid], _LETTER_IDS).any(1)
        out.update(region_top1=float(hit.float().mean()), region_top1_letters=float(hit[tile].float().mean()),
                   region_names=len(uniq))
    return out


def add_image_targets(D, tok, cfg):
    """Tokenize every next frame once (cached for all planner stages)."""
    ids = torch.cat([tok.encode(D["x_next"][i:i + 256].to(cfg.device)).cpu() for i in range(0, len(D["x_next"]), 256)])
    D["tgt_next"] = ids_to_targets(ids, cfg)
    return D


def train_planner(cfg, model, D, stage, steps, reward_fn=None, probe=None):
    """One planner stage: 'pretrain' (IDM + FDM, Sec. 2.2), 'sft' (Eq. 3), 'rsft' (Eq. 5) or 'sft_more'
    (SFT for the RSFT stage's steps: the no-RL control). `probe()` (a held-out score) is logged 9 times."""
    # a DAgger round's seed follows the (growing) data size, so each round draws other batches
    seed = cfg.seed + {"pretrain": 2, "sft": 3, "rsft": 4, "sft_more": 4}.get(stage, 6 + len(D["x_t"]))
    draw = _sampler(len(D["x_t"]), cfg.batch, seed)
    rewards = []

    def read_scene(b):   # not in the paper: the caption term, added to pretraining and SFT only
        return cfg.caption_weight * caption_loss(model, b) if cfg.caption_weight else 0.0

    def keep_idm(b):     # not in the paper: Eq. 1 kept in the stages after pretraining
        return cfg.sft_idm_weight * idm_loss(model, b) if cfg.sft_idm_weight else 0.0

    def step(s):
        b = batch_of(D, draw(), cfg.device)
        if stage == "pretrain":
            loss = 0.0
            if cfg.idm:
                loss = loss + idm_loss(model, b)
            if cfg.fdm and cfg.generate:
                loss = loss + fdm_loss(model, b)
            return loss + read_scene(b)
        if stage in ("sft", "sft_more", "dagger"):
            return sft_loss(model, b)[0] + read_scene(b) + keep_idm(b)
        loss, r = rsft_loss(model, b, reward_fn, cfg)
        rewards.append(float(r.mean()))
        return loss + keep_idm(b)
    lr = cfg.last_lr if stage in ("rsft", "sft_more", "dagger") and cfg.last_lr > 0 else cfg.lr
    trace, curve = _loop(model, steps, lr, stage, step, cfg, probe=probe)
    return {"loss": trace, "train_reward": rewards, "heldout_curve": curve}


@torch.no_grad()
def heldout_reward(model, tok, V, cfg, n=128):
    """Greedy subgoals for n held-out transitions (all tasks): mean dynamic reward (Fig. 6's y-axis) and
    JPEG size in kB (App. B.1)."""
    was = model.training
    model.eval()
    b = heldout_batch(V, n, cfg.device)
    _, ids = model.plan(b["x_t"], b["instr"], text=cfg.plan_text, image=True)
    gen, x_t, x_n = (to_u8(t) for t in (tok.decode(targets_to_ids(ids[:, 0], cfg)), b["x_t"], b["x_next"]))
    x_dec = to_u8(tok.decode(tok.encode(b["x_t"])))
    model.train(was)
    return {"dynamic": float(np.mean([dynamic_reward(a, g, c) for a, g, c in zip(x_t, gen, x_n)])),
            "dynamic_decoded": float(np.mean([dynamic_reward(a, g, c, x_t_gen=d) for a, g, c, d in zip(x_t, gen, x_n, x_dec)])),
            "jpeg_kb": float(np.mean([jpeg_kb(g) for g in gen]))}


def make_reward_fn(tok, cfg):
    """(sampled sub-ids (B, K, N, S), batch) -> rewards (B, K): decode each sample, score it (App. C.1 / B.1)."""
    def reward(ids, b):
        B, K = ids.shape[:2]
        with torch.no_grad():
            gen = tok.decode(targets_to_ids(ids, cfg).flatten(0, 1))
        gen = to_u8(gen).reshape(B, K, *gen.shape[2:], 3)
        x_t, x_n = to_u8(b["x_t"]), to_u8(b["x_next"])
        if cfg.reward in ("dynamic", "dynamic_decoded"):   # decoded: tokenizer errors shared with x_t cancel
            ref = to_u8(tok.decode(tok.encode(b["x_t"]))) if cfg.reward == "dynamic_decoded" else x_t
            r = [[dynamic_reward(x_t[i], gen[i, k], x_n[i], x_t_gen=ref[i]) for k in range(K)] for i in range(B)]
        elif cfg.reward in ("compress", "incompress"):
            sign = -1.0 if cfg.reward == "compress" else 1.0
            r = [[sign * jpeg_kb(gen[i, k]) for k in range(K)] for i in range(B)]
        else:
            raise ValueError(f"unknown reward {cfg.reward!r}")
        return torch.tensor(r, dtype=torch.float32, device=ids.device)
    return reward


@torch.no_grad()
def planner_metrics(model, tok, V, cfg, reward=True):
    """Held-out: action exact match (IDM and plan), subgoal PSNR / SSIM / dynamic reward, FDM vs copy-x_t."""
    model.eval()
    b = heldout_batch(V, 256, cfg.device)
    n = len(b["x_t"])
    out = {"heldout_tasks": len(set(b["task"]))}
    x_t, x_n = to_u8(b["x_t"]), to_u8(b["x_next"])
    truth = [VOCAB.decode(a) for a in b["act"].tolist()]
    if cfg.idm:
        act, _ = model([b["x_t"], b["x_next"]], _task(n, "<idm>", cfg.device), act_in=b["act_in"], want_image=False)
        pred, valid = act.argmax(-1), b["act"] != VOCAB.pad               # teacher-forced argmax
        hits = [VOCAB.decode(a) == t for a, t in zip(pred.tolist(), truth)]
        out["idm_exact"], out["idm_exact_family"] = float(np.mean(hits)), per_family(hits, b["task"])
        out["idm_word_acc"] = float((pred == b["act"])[valid].float().mean())
        common = max(set(truth), key=truth.count)
        out["idm_most_frequent_baseline"] = float(np.mean([t == common for t in truth]))
    if cfg.generate and cfg.fdm:
        _, img = model([b["x_t"]], _task(n, "<fdm>", cfg.device), act_in=b["act_in"], image_targets=b["tgt_next"])
        gen = to_u8(tok.decode(targets_to_ids(img.argmax(-1), cfg)))
        out["fdm_psnr"], out["copy_xt_psnr"] = float(psnr(gen, x_n).mean()), float(psnr(x_t, x_n).mean())
        out["fdm_ssim"] = float(ssim(gen, x_n).mean())
        ok = img.argmax(-1) == b["tgt_next"]
        changed = ids_to_targets(tok.encode(b["x_t"]), cfg) != b["tgt_next"]   # the sub-ids a copy of x_t gets wrong
        out["fdm_token_acc"] = float(ok.float().mean())
        out["fdm_token_acc_changed"] = float(ok[changed].float().mean())
        out["fdm_token_acc_unchanged"] = float(ok[~changed].float().mean())
    act, ids = model.plan(b["x_t"], b["instr"], k=1, greedy=True, text=cfg.plan_text, image=cfg.generate)
    if act is not None:
        hits = [VOCAB.decode(a) == t for a, t in zip(act.tolist(), truth)]
        out["plan_exact"], out["plan_exact_family"] = float(np.mean(hits)), per_family(hits, b["task"])
    if ids is not None:
        gen = to_u8(tok.decode(targets_to_ids(ids[:, 0], cfg)))
        out["subgoal_psnr"], out["subgoal_ssim"] = float(psnr(gen, x_n).mean()), float(ssim(gen, x_n).mean())
        if reward:
            out["subgoal_reward"] = float(np.mean([dynamic_reward(a, g, c) for a, g, c in zip(x_t, gen, x_n)]))
    model.train()
    return out


@torch.no_grad()
def generated_goals(model, tok, D, cfg, batch=64):
    """The planner's greedy subgoal image for each transition, given its instruction, x_t and the demo's own words
    (teacher-forced, one pass): what the policy is shown in closed loop, where the words are right. (n, 3, S, S).
    Under policy_goal="mixed" a seeded coin per row keeps its true next frame instead."""
    out = []
    for i in tqdm(range(0, len(D["x_t"]), batch), desc="subgoals", leave=False):
        b = batch_of(D, slice(i, i + batch), cfg.device)
        _, img = model([b["x_t"]], _task(len(b["x_t"]), "<plan>", cfg.device), b["instr"],
                       b["act_in"] if cfg.plan_text else None)
        out.append(tok.decode(targets_to_ids(img.argmax(-1), cfg)).cpu())
    goals = torch.cat(out)
    if cfg.policy_goal == "mixed":   # its own generator: the policy's init and batches stay those of "generated"
        coin = torch.rand(len(goals), generator=torch.Generator().manual_seed(cfg.seed + 8)) < 0.5
        goals = torch.where(coin[:, None, None, None], goals, D["x_next"])
    return goals


def train_policy(cfg, mode, D, pol=None, steps=None, probe=None):
    """Train a fresh policy, or fine-tune `pol` for `steps` (DAgger rounds); `probe(pol)` is logged 9 times."""
    fresh = pol is None
    pol = Policy(cfg, mode).to(cfg.device) if fresh else pol.train()
    draw = _sampler(len(D["x_t"]), cfg.batch, cfg.seed + 5 + (0 if fresh else len(D["x_t"])))   # each round: new batches
    trace, curve = _loop(pol, steps or cfg.policy_steps, 2e-3, f"policy-{mode}",
                         lambda s: policy_loss(pol, batch_of(D, draw(), cfg.device), cfg.goal_dropout,
                                               cfg.policy_absent), cfg,
                         probe=probe and (lambda: probe(pol)))
    return pol, {"loss": trace[-20:], **({"heldout_curve": curve} if probe else {})}


@torch.no_grad()
def policy_metrics(pol, V, cfg):
    """Held-out single-step accuracy: pick within 0.03 of the expert pick, place within 0.05 of it."""
    b = heldout_batch(V, 512, cfg.device)
    pick, place = pol.act(b["x_t"], b["x_next"], b["instr"] if pol.mode == "instruction" else b["act"])
    pick_ok, place_ok = (pick - b["pick"]).norm(dim=-1) < 0.03, (place - b["place"]).norm(dim=-1) < 0.05
    return {"heldout_tasks": len(set(b["task"])), "pick_acc": float(pick_ok.float().mean()),
            "place_acc": float(place_ok.float().mean()), "place_acc_family": per_family(place_ok.cpu(), b["task"])}

# ----------------------------------------------------------------------------- closed-loop evaluation (Sec. 3)


class System:
    """A planner (or none) plus an actor; `act` is all the evaluation loop sees of it.
    actor: a Policy, or "oracle" to execute the planner's words with env.ground (planner + oracle actor).
    retry (not in the paper): where the last step moved nothing, the planner samples its plan instead of repeating
    the argmax, which sees the same frame and would give the same plan again. retry_pick (not in the paper): there
    the learned policy samples its pick from its heatmap instead (with retry too: both). experiments/verifiers.py's
    VerifyingSystem picks among K candidates instead of the argmax."""
    samples_each_step = False   # draws random numbers at every step, not only where stuck (seeded per call)

    def __init__(self, name, cfg, tok=None, planner=None, actor=None, text=True, image=True, retry=False,
                 retry_pick=False):
        self.name, self.cfg, self.tok, self.planner, self.actor = name, cfg, tok, planner, actor
        self.text, self.image, self.retry, self.retry_pick, self.calls = text, image, retry, retry_pick, 0

    @classmethod
    def of_run(cls, cfg, tok, planner, policy, **options):
        """The system the pipeline evaluates for a run's models (the end-to-end baseline: its policy alone)."""
        return cls(cfg.name, cfg, tok, planner if policy.mode != "instruction" else None, policy,
                   text=cfg.plan_text, image=cfg.generate, **options)

    @torch.no_grad()
    def act(self, frames, instructions, still=None):
        """frames (B, S, S, 3) uint8, instructions list[str], still (B,) bool (the last step moved nothing) ->
        texts or None, subgoals (B,S,S,3) or None, pick/place (B, 2) arrays or None (the oracle actor grounds
        the texts itself)."""
        stuck = (self.retry or self.retry_pick) and still is not None and still.any()
        if not (stuck or self.samples_each_step):
            return self._act(frames, instructions)
        self.calls += 1
        with torch.random.fork_rng(devices=[]):   # the samples: the same for a rerun, the caller's RNG untouched
            torch.manual_seed(self.cfg.seed * 100003 + self.calls)
            return self._act(frames, instructions, torch.as_tensor(still, device=self.cfg.device) if stuck else None)

    def plan(self, x, instr, resample=None):
        """The planner's greedy words (B, L) or None, and its subgoal image (B, 3, S, S) or None."""
        if self.planner is None:
            return None, None
        act, ids = self.planner.plan(x, instr, text=self.text, image=self.image, resample=resample if self.retry else None)
        return act, None if ids is None else self.tok.decode(targets_to_ids(ids[:, 0], self.cfg))

    def _act(self, frames, instructions, resample=None):
        x = torch.from_numpy(frames).permute(0, 3, 1, 2).float().to(self.cfg.device) / 255
        instr = _encode_texts(instructions, L_INSTR).to(self.cfg.device)
        act, goal = self.plan(x, instr, resample)
        texts = None if act is None else [VOCAB.decode(a) for a in act.tolist()]
        subgoals = None if goal is None else to_u8(goal)
        if self.actor == "oracle":
            return texts, subgoals, None, None
        if self.actor.mode in ("language", "multimodal") and act is None:
            raise ValueError(f"{self.actor.mode} policy needs a planner that writes actions")
        words = instr if act is None or self.actor.mode == "instruction" else act
        pick, place = self.actor.act(x, x if goal is None else goal, words, resample if self.retry_pick else None)
        return texts, subgoals, pick.cpu().numpy(), place.cpu().numpy()


FAILED_STEPS = ("noop_failed", "undo_failed", "progress_failed")   # shares of the failed episodes' steps


def evaluate(system, tasks=None, episodes=20, seed=10001, progress=True, record=None, on_step=None):
    """Closed loop on held-out test seeds (odd, from 10001): act, step, until success or max_steps.
    Runs all episodes of a task as one batch. Ungroundable text counts as a failed step and goes on.
    `record` (a dict of lists with envs.collect's keys) receives, for every state the system reaches, the
    oracle's step from it and the frame that step would give (DAgger's relabelling; use train seeds).
    `on_step(task, episode, env_before, env_after, text, action, gain, moved)` sees every step (a copy of the env
    before it; text None without words, action None for a failed step; moved: the frame changed)."""
    tasks = list(envs.TASKS) if tasks is None else tasks
    per_task = {}
    for task in tqdm(tasks, desc=f"eval {system.name}", disable=not progress, leave=False):
        es = [envs.BlockWorldEnv(task) for _ in range(episodes)]
        obs = [e.reset(seed=seed + 2 * i)[0]["image"] for i, e in enumerate(es)]
        live = list(range(episodes))
        stats = {k: [] for k in ("valid", "exact", "psnr", "ssim", "reward", "grounding_errors")}
        still = np.zeros(episodes, bool)   # the episode's last step moved nothing: what its system observes
        outcome = np.zeros((episodes, 3))   # per episode: steps that moved nothing, lowered progress, raised it
        while live:
            texts, subgoals, picks, places = system.act(np.stack([obs[i] for i in live]), [es[i].instruction for i in live],
                                                        still[live])
            for n, i in enumerate(live):
                e = es[i]
                expert = e.oracle_step() if texts is not None or record is not None else None
                if texts is not None:
                    stats["valid"].append(texts[n] in e.valid_actions())
                    stats["exact"].append(expert is not None and texts[n] == expert[0])
                if record is not None and expert is not None:
                    x_next = copy.deepcopy(e).step(np.array([*expert[1], *expert[2]], np.float32))[0]["image"]
                    for k, v in zip(record, (task, e.instruction, obs[i], expert[0], x_next, expert[1], expert[2],
                                             i, e.steps, e.describe(), *e.visible_objects())):
                        record[k].append(v)
                if picks is None:
                    try:
                        g = e.ground(texts[n])
                        a = np.array([*g[0], *g[1]], np.float32) if g else None
                    except envs.GroundingError:
                        a = None
                        stats["grounding_errors"].append(1)
                else:
                    a = np.array([*picks[n], *places[n]], np.float32)
                prev, before = obs[i], copy.deepcopy(e) if on_step is not None else None
                if a is None:   # a failed step: nothing moves, the step still counts
                    e.steps += 1
                    term, trunc, gain = e.is_success(), e.steps >= e.max_steps, 0.0
                else:
                    o, gain, term, trunc, _ = e.step(a)   # gain: the change of envs' progress
                    obs[i] = o["image"]
                still[i] = np.array_equal(prev, obs[i])
                if on_step is not None:
                    on_step(task, i, before, e, texts[n] if texts is not None else None, a, gain, not still[i])
                outcome[i] += [still[i], gain < 0, gain > 0]
                if subgoals is not None:
                    stats["psnr"].append(float(psnr(subgoals[n], obs[i])[0]))
                    stats["ssim"].append(float(ssim(subgoals[n], obs[i])[0]))
                    stats["reward"].append(dynamic_reward(prev, subgoals[n], obs[i]))
                e._done = term or trunc
            live = [i for i in live if not es[i]._done]
        failed = np.array([not e.is_success() for e in es])
        # where the failed episodes' steps went: moved nothing (a repeated plan is stuck), undid or made progress
        shares = outcome[failed].sum(0) / sum(es[i].steps for i in np.flatnonzero(failed)) if failed.any() else [None] * 3
        per_task[task] = {"sr": float(np.mean(~failed)),
                          **{k: float(np.mean(v)) if v else None for k, v in stats.items() if k != "grounding_errors"},
                          "grounding_errors": len(stats["grounding_errors"]),
                          **{k: None if v is None else float(v) for k, v in zip(FAILED_STEPS, shares)}}
    fam = {f: float(np.mean([v["sr"] for t, v in per_task.items() if envs.TASKS[t].family == f]))
           for f in envs.FAMILIES if any(envs.TASKS[t].family == f for t in per_task)}
    keys = ("valid", "exact", "psnr", "ssim", "reward", *FAILED_STEPS)
    mean = {k: float(np.mean([v[k] for v in per_task.values() if v[k] is not None]))
            for k in keys if any(v[k] is not None for v in per_task.values())}
    return {"sr_mean": float(np.mean(list(fam.values()))), "sr_family": fam, "per_task": per_task, **mean}

# ----------------------------------------------------------------------------- the pipeline


RERUN_FIELDS = ("name", "device", "threads", "eval_episodes", "dagger_rounds", "dagger_episodes")   # may change on a rerun


def pipeline(cfg, progress=True, until=None):
    """collect -> tokenizer -> semantic encoder -> IDM+FDM pretraining -> SFT -> RSFT -> policy -> eval.
    Every stage saves runs/<name>/<stage>.pt; a rerun loads finished stages instead of retraining (a finished run
    asked for with another config, beyond RERUN_FIELDS, is refused).
    `until` ("semantic" | "planner_pretrain" | "planner" | "policy") stops after that stage; the models not
    reached yet come back as None. Under torchrun every rank trains (DDP) and rank 0 alone writes files and
    runs the evaluation."""
    cfg = init_distributed(cfg)
    rank = dist_rank()
    progress = progress and rank == 0
    torch.set_num_threads(cfg.threads)
    torch.set_flush_denormal(True)   # denormals after a loss spike slow CPU kernels several-fold
    set_seed(cfg.seed)
    run = os.path.join("runs", cfg.name)
    os.makedirs(run, exist_ok=True)
    mpath = os.path.join(run, "metrics.json")
    metrics = json.load(open(mpath)) if os.path.exists(mpath) else {}
    if "config" in metrics:   # a finished run: its stages were trained with that config and would load silently
        diff = {k: v for k, v in config_diff(metrics["config"], cfg).items() if k not in RERUN_FIELDS}
        if diff:
            raise ValueError(f"{run} was trained with another config {diff} (stored, now); use another --name or delete it")
    metrics.setdefault("stages", {})
    timers = metrics.setdefault("seconds", {})

    def timed(name, fn):
        t0 = time.perf_counter()
        out = fn()
        timers[name] = time.perf_counter() - t0   # the latest run of the stage: what a fresh run costs
        return out

    used = []   # the stages whose weights this call's system is made of

    def stage(name, kind, modules, train, measure=None):
        """Load runs/<name>/<stage>.pt if it exists, else train and save it. `measure()` gives the held-out
        metrics; a loaded stage measured on the old first-rows subset (no "heldout_tasks") is measured again."""
        path = os.path.join(run, f"{name}.pt")
        used.append(name)
        if os.path.exists(path):
            m = metrics["stages"][name] = load_ckpt(path, modules, cfg, kind, name)
            if measure is not None and "heldout_tasks" not in m and rank == 0:
                m.update(measure())
                save_ckpt(path, modules, cfg, m)
                json.dump(metrics, open(mpath, "w"), indent=1)
        else:
            m = timed(name, lambda: {**train(), **(measure() if measure else {})})
            metrics["stages"][name] = m
            if dist_world() > 1:   # every rank must hold the same weights after a DDP stage
                metrics.setdefault("ddp", {"world_size": dist_world(), "digests": {}})["digests"][name] = _rank_digests(modules)
            if rank == 0:
                save_ckpt(path, modules, cfg, m)
                json.dump(metrics, open(mpath, "w"), indent=1)
            _barrier()
            if progress:
                print(f"[{name}] {time.strftime('%H:%M:%S')} {_short(m)}")
        # training draws random numbers and loading does not: reseed, so that the next model's initialization and
        # training are the same whether this stage trained or was loaded (a resumed run is the same run). The seed
        # counts stages, so a run with fewer planner stages (RL only: no SFT) draws its policy from another seed
        set_seed(cfg.seed + 1000 * len(used))

    demo_path = os.path.join(run, "demos.npz")
    if rank == 0 and not os.path.exists(demo_path):
        demos = timed("collect", lambda: envs.collect(list(envs.TASKS), cfg.episodes, seed=0, image_size=cfg.image_size,
                                                      progress=progress))
        envs.save_npz(demo_path, demos)
    _barrier()
    D, V = envs.split_by_episode(to_tensors(envs.load_npz(demo_path)))

    tok = Tokenizer(cfg).to(cfg.device)
    stage("tokenizer", "tokenizer", {"tokenizer": tok}, lambda: _train_into(tok, train_tokenizer(cfg, D, V)))
    tok.eval().requires_grad_(False)
    sem = SemanticEncoder(cfg).to(cfg.device)
    stage("semantic", "semantic", {"semantic": sem}, lambda: _train_into(sem, train_semantic(cfg, D)),
          lambda: semantic_metrics(sem.eval(), V, cfg))
    sem.eval().requires_grad_(False)
    if until == "semantic":
        return metrics, (tok, sem, None, None)
    D, V = timed("tokenize", lambda: (add_image_targets(D, tok, cfg), add_image_targets(V, tok, cfg)))

    model = EVLP(cfg, tok, sem).to(cfg.device)
    reward_fn = make_reward_fn(tok, cfg)
    planner = cfg.policy != "instruction"   # the end-to-end baseline has no planner to train
    # Eq. 4's log P is the one-pass head's; AR and MaskGIT train their last stage with more SFT (equal step budgets)
    rsft = cfg.rl and cfg.generate and not cfg.ar and not cfg.maskgit_steps
    for name, steps, on in (("pretrain", cfg.pretrain_steps, planner and (cfg.idm or cfg.fdm)),
                            ("sft", cfg.sft_steps, planner and cfg.sft),
                            ("rsft" if rsft else "sft_more", cfg.rsft_steps, planner and (cfg.sft or rsft))):
        probe = (lambda: heldout_reward(model, tok, V, cfg)) if name in ("rsft", "sft_more") and cfg.generate else None
        if on and steps > 0:
            stage(f"planner_{name}", "planner", {"planner": model},
                  lambda: train_planner(cfg, model, D, name, steps, reward_fn, probe),
                  lambda: planner_metrics(model.eval(), tok, V, cfg))
        if until == f"planner_{name}":
            return metrics, (tok, sem, model.eval(), None)
    model.eval()
    if until == "planner":
        return metrics, (tok, sem, model, None)

    mode = cfg.policy if cfg.plan_text or cfg.policy in ("image", "instruction") else "image"
    seen = D   # the policy's training rows, with the planner's subgoals where it trains on them
    if cfg.policy_goal != "true" and mode in ("image", "multimodal") and not os.path.exists(
            os.path.join(run, f"policy_{mode}.pt")):
        seen = {**D, "goal": timed("subgoals", lambda: generated_goals(model, tok, D, cfg))}
    pol = Policy(cfg, mode).to(cfg.device)
    stage(f"policy_{mode}", "policy", {"policy": pol}, lambda: _train_into(pol, train_policy(cfg, mode, seen)),
          lambda: policy_metrics(pol.eval(), V, cfg))
    pol.eval()
    if until == "policy":
        return metrics, (tok, sem, model, pol)

    system = System.of_run(cfg, tok, model, pol)
    for r in range(cfg.dagger_rounds):   # DAgger: train on demos + the oracle's steps from the system's own states
        path = os.path.join(run, f"dagger{r}.npz")
        if rank == 0 and not os.path.exists(path):
            rows = {k: [] for k in envs.collect([], 0)}
            if cfg.dagger_episodes > 0:   # the rollouts' SR on train seeds is logged: a learning curve over rounds
                ev = timed(f"dagger{r}_rollout", lambda: evaluate(system, episodes=cfg.dagger_episodes, seed=0,
                                                                  progress=progress, record=rows))
                metrics.setdefault("dagger_rollouts", {})[str(r)] = {k: ev[k] for k in ("sr_mean", "sr_family", "valid")}
            envs.save_npz(path, {k: np.array(v) for k, v in rows.items()})
        _barrier()
        new = envs.load_npz(path)
        if len(new["x_t"]):
            new = add_image_targets(to_tensors(new), tok, cfg)
            D = {k: (torch.cat if torch.is_tensor(v) else np.concatenate)([v, new[k]]) for k, v in D.items()}
        if planner:
            stage(f"planner_dagger{r}", "planner", {"planner": model.train()},
                  lambda: {**train_planner(cfg, model, D, "dagger", cfg.dagger_steps), "rows": len(D["x_t"])},
                  lambda: planner_metrics(model.eval(), tok, V, cfg))
            model.eval()
        stage(f"policy_dagger{r}", "policy", {"policy": pol},
              lambda: train_policy(cfg, mode, D, pol, cfg.dagger_steps)[1], lambda: policy_metrics(pol.eval(), V, cfg))
        pol.eval()
    if rank > 0:
        return metrics, (tok, sem, model, pol)
    prev = metrics.get("eval", {})   # a rerun with other stages (e.g. more DAgger rounds) evaluates again
    if prev.get("episodes") != cfg.eval_episodes or prev.get("after", used) != used:
        metrics["eval"] = timed("eval", lambda: {**evaluate(system, episodes=cfg.eval_episodes, progress=progress),
                                                 "episodes": cfg.eval_episodes, "after": used})
    metrics["config"] = asdict(cfg)
    metrics["seconds"]["total"] = sum(v for k, v in timers.items() if k != "total")
    json.dump(metrics, open(mpath, "w"), indent=1)
    return metrics, (tok, sem, model, pol)


def notebook_config(quick_mode=False):
    """The run the notebooks share: runs/default once `python evlp.py` has finished it, else a notebook-sized
    run that the first notebook to need a stage trains (the next ones load it); for CI, --quick budgets at toy
    widths (a smoke run of every cell: its numbers mean nothing)."""
    if quick_mode:
        return replace(toy_widths(quick(Config())), name="nb_quick")
    done = os.path.join("runs", "default", "metrics.json")
    stored = json.load(open(done)) if os.path.exists(done) else {}
    if "eval" in stored:   # as it was trained (amp follows the CPU it ran on)
        return config_from_dict(stored["config"])
    return replace(Config(), name="notebook", episodes=12, tok_steps=300, sem_steps=300, pretrain_steps=200,
                   sft_steps=200, rsft_steps=60, policy_steps=300, eval_episodes=4)   # each notebook's share <= 5 min


def _train_into(module, result):
    """Stages train a fresh module; copy its weights into the pipeline's instance and return the metrics."""
    trained, m = result
    module.load_state_dict(trained.state_dict())
    return m


def _short(m):
    return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in m.items() if not isinstance(v, (list, dict))}


def print_sr_table(metrics):
    ev = metrics["eval"]
    print(f"\nclosed-loop SR over {ev['episodes']} test episodes per task (mean {ev['sr_mean']:.3f})")
    print(" | ".join(f"{f:>8s}" for f in ev["sr_family"]))
    print(" | ".join(f"{v:8.3f}" for v in ev["sr_family"].values()))
    for t, v in ev["per_task"].items():
        print(f"  {t:24s} SR {v['sr']:.2f}" + (f"  LA {v['valid']:.2f}" if v.get("valid") is not None else ""))

# ----------------------------------------------------------------------------- benchmarks (table 6, SPEC section 5)


def _time(fn, repeat=3):
    """Best of `repeat` timed calls after one warm-up call (the minimum: a shared VM only ever adds time)."""
    return _time_rounds({"t": fn}, repeat)["t"]


def _time_rounds(fns, repeat=3):
    """Best time of each fn over `repeat` rounds that call every fn once, after a warm-up round. Interleaved,
    so that ratios between the fns compare the same minutes of a VM whose speed drifts (1.6x within minutes)."""
    best = dict.fromkeys(fns, float("inf"))
    for r in range(repeat + 1):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            if r > 0:
                best[name] = min(best[name], time.perf_counter() - t0)
    return best


MASKGIT_BENCH_STEPS = 8   # T of the multi-step reference in the bench (MaskGIT's own default)


def _sampling_runs(cfg, tok, sem, k_list, weights=None, sequential_k=0, tag=""):
    """{name + tag: fn} producing K decoded subgoal images for one observation, one-pass vs AR vs MaskGIT in T steps,
    SAME weights. AR and MaskGIT draw the K images as one batch of K rows; with sequential_k > 0 AR also draws
    sequential_k images as single-image passes."""
    one = EVLP(replace(cfg, ar=False, maskgit_steps=0), tok, sem).eval()
    ar = EVLP(replace(cfg, ar=True, maskgit_steps=0), tok, sem).eval()
    mg = EVLP(replace(cfg, ar=False, maskgit_steps=MASKGIT_BENCH_STEPS), tok, sem).eval()
    if weights is not None:
        one.load_state_dict(weights)
    ar.load_state_dict(one.state_dict(), strict=False)   # AR and MaskGIT add only their input embeddings
    mg.load_state_dict(one.state_dict(), strict=False)
    x = torch.rand(1, 3, cfg.image_size, cfg.image_size)
    instr = _encode_texts(["stack all the blocks"], L_INSTR)
    decode = lambda ids: tok.decode(targets_to_ids(ids[0], cfg))
    sample = lambda m, k: m.plan(x, instr, k=k, greedy=False, text=False)[1]
    runs = {f"{name}_{k}_s{tag}": (lambda m=m, k=k: decode(sample(m, k)))
            for name, m in (("onepass", one), ("ar", ar), ("maskgit", mg)) for k in k_list}
    for k in k_list:   # all pay the same decoding: the planner's own share of each time is the rest
        runs[f"decode_{k}_s{tag}"] = lambda ids=sample(one, k): decode(ids)
    if sequential_k:   # AR drawing the K images one after another, as the paper's table 6 (42.64 s = 8 x 5.33 s)
        seq = lambda: decode(torch.cat([sample(ar, 1) for _ in range(sequential_k)], 1))
        runs[f"ar_sequential_{sequential_k}_s{tag}"] = seq
    return runs


@torch.no_grad()
def sampling_times(cfg, tok, sem, k_list=(1, 8), weights=None, sequential_ar=False, repeat=5):
    """Seconds to produce K decoded subgoal images (one-pass, AR, MaskGIT, decoding alone), in interleaved rounds;
    sequential_ar also times AR drawing the largest K one image after another."""
    return _time_rounds(_sampling_runs(cfg, tok, sem, k_list, weights, max(k_list) if sequential_ar else 0), repeat)


def machine():
    """The CPU a number was measured on (timings differ ~3x between the 2-core machines this project ran on)."""
    info = {}
    for line in open("/proc/cpuinfo") if os.path.exists("/proc/cpuinfo") else ():
        key, _, value = line.partition(":")
        info[key.strip()] = value.strip()
    model = f"{info['model name']} @ {float(info.get('cpu MHz', 0)):.0f} MHz" if "model name" in info else platform.processor()
    return f"{model}, {os.cpu_count()} cores, torch {torch.__version__}"


def record_command(res):
    """Stamp a resumable results dict with this invocation: `command` (the latest), `commands` (every invocation that
    added to it) and `machine`."""
    command = "python " + shlex.join(sys.argv)   # quoted where a shell needs it (--variants 'a=1;b=2')
    commands = res.get("commands", [res["command"]] if "command" in res else [])
    res.update(command=command, commands=commands + [command] * (command not in commands), machine=machine())
    return res


def bench(quick_mode=False, out_path=None, name="default"):
    """python evlp.py bench [--name run]: sampling efficiency (one-pass vs AR over K and N), stage throughput, env
    and reward speed, peak memory, with runs/<name>'s trained weights when it has them. Writes results/bench.json
    and .png (another run: results/bench_<name>.*; --quick: results/bench_quick.*)."""
    import resource
    torch.set_num_threads(2)
    set_seed(0)
    cfg = replace(Config(), name=name)
    if quick_mode:
        cfg = replace(quick(cfg), tok_steps=5)
    suffix = "_quick" if quick_mode else "" if name == "default" else f"_{name}"
    out_path = out_path or f"results/bench{suffix}.json"
    command = "python evlp.py bench" + (" --quick" if quick_mode else "") + (f" --name {name}" if name != "default" else "")
    res = {"command": command, "threads": 2, "machine": machine()}
    weights, tok, sem = None, Tokenizer(cfg).eval(), SemanticEncoder(cfg).eval()
    ck = os.path.join("runs", cfg.name, "planner_rsft.pt")
    if os.path.exists(ck) and not quick_mode:   # trained weights once that run has finished RSFT (else untrained)
        load_ckpt(os.path.join("runs", cfg.name, "tokenizer.pt"), {"tokenizer": tok}, cfg, "tokenizer")
        load_ckpt(os.path.join("runs", cfg.name, "semantic.pt"), {"semantic": sem}, cfg, "semantic")
        w = torch.load(ck, map_location="cpu", weights_only=True)["state"]["planner"]
        weights, res["weights"] = w, ck
    res["n_tokens"] = cfg.n_pos
    # every sampling time in one set of interleaved rounds, so that no two of them come from different minutes of the
    # VM: K = 1, 8 at N = 64 (the table), the K sweep at N = 64, the N sweep at K = 1 (other group sizes: untrained)
    ks, groups = ((1, 4, 8, 16, 64), (4, 2, 1)) if not quick_mode else ((1, 8), (4, 2))   # groups: N ascending
    tag = lambda g: "" if g == cfg.group else f"@{g}"   # the config's own group is the table's and the K sweep's runs
    runs = _sampling_runs(cfg, tok, sem, ks, weights, sequential_k=8)
    for g in groups:
        if g != cfg.group:
            runs.update(_sampling_runs(replace(cfg, group=g), tok, sem, (1,), tag=tag(g)))
    t = _time_rounds(runs, 2 if quick_mode else 5)
    methods = ("onepass", "ar", "maskgit", "decode")
    res.update({f"{m}_{k}_s": t[f"{m}_{k}_s"] for m in methods for k in (1, 8)})
    res["ar_sequential_8_s"] = t["ar_sequential_8_s"]
    res["maskgit_steps"] = MASKGIT_BENCH_STEPS
    res["onepass_8_over_1"] = res["onepass_8_s"] / res["onepass_1_s"]
    res["ar_over_onepass_8"] = res["ar_8_s"] / res["onepass_8_s"]
    res["ar_over_onepass_8_before_decoding"] = (res["ar_8_s"] - res["decode_8_s"]) / (res["onepass_8_s"] - res["decode_8_s"])
    res["ar_sequential_over_onepass_8"] = res["ar_sequential_8_s"] / res["onepass_8_s"]
    res["maskgit_over_onepass_8"] = res["maskgit_8_s"] / res["onepass_8_s"]
    res["scaling_k"] = {k: {f"{m}_s": t[f"{m}_{k}_s"] for m in methods} for k in ks}
    res["scaling_n"] = {replace(cfg, group=g).n_pos: {f"{m}_s": t[f"{m}_1_s{tag(g)}"] for m in methods} for g in groups}
    # the reward and the world
    d = envs.collect(["move-all-to-area"], 4, seed=0)
    trip = [(d["x_t"][i], d["x_next"][(i + 1) % len(d["x_t"])], d["x_next"][i]) for i in range(len(d["x_t"]))]
    n = 200
    res["reward_ms"] = _time(lambda: [dynamic_reward(*trip[i % len(trip)]) for i in range(n)]) / n * 1000
    res.update({f"env_{k}": v for k, v in envs.bench(1.0 if quick_mode else 2.0).items()})
    # training throughput of every stage (samples/s)
    D = to_tensors(envs.collect(list(envs.TASKS), 2, seed=0))
    D = add_image_targets(D, tok, cfg)
    model = EVLP(cfg, tok, sem)
    reward_fn = make_reward_fn(tok, cfg)
    steps = 2 if quick_mode else 4
    thr = {}
    for name, fn, bs in (
            ("tokenizer", lambda: tokenizer_loss(tok.train(), D["x_t"][:cfg.tok_batch], cfg)[0], cfg.tok_batch),
            ("semantic", lambda: siglip_loss(sem.embed_image(D["x_t"][:64]), sem.embed_text(D["caption"][:64]), sem.t, sem.b), 64),
            ("pretrain", lambda: idm_loss(model, batch_of(D, torch.arange(cfg.batch))) + fdm_loss(model, batch_of(D, torch.arange(cfg.batch))), cfg.batch),
            ("sft", lambda: sft_loss(model, batch_of(D, torch.arange(cfg.batch)))[0], cfg.batch),
            ("rsft", lambda: rsft_loss(model, batch_of(D, torch.arange(cfg.batch)), reward_fn, cfg)[0], cfg.batch),
            ("policy", lambda: policy_loss(Policy(cfg, "multimodal"), batch_of(D, torch.arange(cfg.batch))), cfg.batch)):
        def one():
            fn().backward()
        thr[name] = bs / _time(one, steps)
    tok.eval()
    res["train_samples_per_s"] = thr
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    os.makedirs(os.path.dirname(out_path), exist_ok=True)
    json.dump(res, open(out_path, "w"), indent=1)
    _plot_bench(res, out_path.replace(".json", ".png"))
    print_bench(res)
    return res


def print_bench(res):
    print(f"\nsubgoal sampling, N = {res['n_tokens']} image positions (seconds, 2 CPU threads)")
    print(f"{'':10s} {'1 image':>9s} {'8 images':>9s}   paper table 6 (1.5B, GPU): one-pass 0.05 / 0.13 s, AR 5.31 / 42.64 s")
    methods = [m for m in ("onepass", "ar", "maskgit") if f"{m}_1_s" in res]   # files before 2026-12-20 lack MaskGIT
    if "maskgit" in methods:
        print(f"{'':10s} {'':9s} {'':9s}   diffusion (SuSIE) 4.41 / 35.36 s")
    for m in methods:
        print(f"{m:10s} {res[f'{m}_1_s']:9.4f} {res[f'{m}_8_s']:9.4f}")
    print(f"one-pass 8/1 = {res['onepass_8_over_1']:.2f}x (target <= 1.3; paper 2.6x)   "
          f"AR/one-pass at K=8 = {res['ar_over_onepass_8']:.1f}x (target >= 20; paper 328x)")
    if "maskgit_8_s" in res:
        print(f"MaskGIT in {res['maskgit_steps']} steps / one-pass at K=8 = {res['maskgit_over_onepass_8']:.1f}x "
              f"(paper, diffusion / one-pass: 272x)")
    print(f"decoding 8 images {res['decode_8_s']:.4f} s, paid by each; before decoding AR/one-pass = "
          f"{res['ar_over_onepass_8_before_decoding']:.1f}x")
    if "ar_sequential_8_s" in res:   # bench files from before 2026-12-16 lack it
        print(f"AR drawing the 8 images one after another (the paper's protocol): {res['ar_sequential_8_s']:.4f} s, "
              f"{res['ar_sequential_over_onepass_8']:.1f}x one-pass")
    print(f"reward {res['reward_ms']:.3f} ms/triple | env {res['env_env_steps_per_s']:.0f} steps/s | "
          f"collect {res['env_collect_episodes_per_s']:.0f} episodes/s | peak RSS {res['peak_rss_mb']:.0f} MB")
    print("training samples/s: " + ", ".join(f"{k} {v:.0f}" for k, v in res["train_samples_per_s"].items()))


def _plot_bench(res, path):
    from matplotlib.figure import Figure   # no pyplot: leaves a notebook's backend alone
    from matplotlib.ticker import NullLocator
    fig = Figure(figsize=(9, 3.5))
    ax = fig.subplots(1, 2)
    for key, a, label in (("scaling_k", ax[0], "K samples"), ("scaling_n", ax[1], "N image positions")):
        xs = sorted(res[key], key=float)
        for m in ("onepass", "ar", "maskgit"):
            if f"{m}_s" in res[key][xs[0]]:
                a.plot([float(x) for x in xs], [res[key][x][f"{m}_s"] for x in xs], "o-", label=m)
        a.set(xscale="log", yscale="log", xlabel=label, ylabel="seconds")
        a.xaxis.set_minor_locator(NullLocator())   # the log axis' minor labels overlap at these few points
        a.set_xticks([float(x) for x in xs], [str(x) for x in xs])
        a.legend()
    fig.suptitle("subgoal sampling cost: one forward pass vs autoregressive (KV cache) vs MaskGIT steps")
    fig.tight_layout()
    fig.savefig(path, dpi=90)

# ----------------------------------------------------------------------------- command line


def _config_from_args(args):
    cfg = Config()
    if args.quick:
        cfg = quick(cfg)
    overrides = {}
    for f in fields(Config):
        v = getattr(args, f.name, None)
        if v is not None:
            overrides[f.name] = v
    try:
        cfg = replace(cfg, **overrides)
    except ValueError as e:   # Config's own check of a choice
        raise SystemExit(f"evlp.py: error: {e}") from None
    if args.quick and "name" not in overrides:
        cfg = replace(cfg, name="quick")
    return cfg


def _field_help():
    """Each Config field's comment in the dataclass source, shown by --help (written once, read in both places); a
    comment continues on the deeper-indented comment lines below it (a section's header comment is indented 4)."""
    helps, last = {}, None
    for line in inspect.getsource(Config).splitlines():
        head, more = re.match(r" +(\w+): \w+ = .+?# (.+)$", line), re.match(r" {8,}# (.+)$", line)
        if head:
            last, helps[head[1]] = head[1], head[2]
        elif more and last:
            helps[last] += " " + more[1]
        else:
            last = None
    return helps


def _device(name):
    if name == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device here")
    if name == "mps" and not torch.backends.mps.is_available():
        raise SystemExit("--device mps: no MPS device here")
    return name


def _seed_list(text):
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: comma-separated integers, e.g. 0,1,2") from None


def main(argv=None):
    import tables   # the paper's tables live beside the method (tables.py imports this module)
    ap = argparse.ArgumentParser(description="EVLP-mini: train and evaluate the whole pipeline (default) or bench")
    commands = ["run", "bench", "soak", "compressibility", "fig6", "subgoal_spread", *tables.TABLES]
    ap.add_argument("command", nargs="?", default="run", choices=commands)
    ap.add_argument("--quick", action="store_true", help="tiny budgets, every stage (<= 2 min)")
    ap.add_argument("--seeds", default="0,1,2", type=_seed_list,
                    help=f"table commands ({', '.join(tables.TABLES)}), fig6 and compressibility: training seeds")
    ap.add_argument("--systems", default=None, help="table commands: only these systems (comma-separated)")
    ap.add_argument("--out", default=None, help="table commands, fig6, compressibility, subgoal_spread: results file "
                                                 "(default results/<command>.json)")
    docs, defaults = _field_help(), Config()   # a default may depend on this machine (amp)
    for f in fields(Config):
        value = getattr(defaults, f.name)
        kind = {bool: lambda s: s.lower() in ("1", "true", "yes"), int: int, float: float, str: str}[type(value)]
        ap.add_argument(f"--{f.name}", type=kind, default=None, help=f"{docs[f.name]} (default {value})".replace("%", "%%"))
    args = ap.parse_args(argv)
    per_seed = args.command in ("fig6", "compressibility", *tables.TABLES)   # experiments over --seeds
    if per_seed and args.amp is None:   # they ran in float32: a rerun finds their runs
        args.amp = False
    out, seeds = args.out or f"results/{args.command}.json", args.seeds
    if args.seed is not None and per_seed:
        ap.error(f"--seed: {args.command} trains at each of --seeds (now {','.join(map(str, seeds))})")
    if args.command == "bench":
        return bench(args.quick, name=args.name or "default")
    if args.command == "soak":
        return tables.soak()
    if args.command == "compressibility":
        return tables.compressibility(_config_from_args(args), seeds=seeds, out_path=out)
    if args.command == "fig6":
        return tables.fig6(_config_from_args(args), seeds=seeds, out_path=out)
    if args.command == "subgoal_spread":
        return tables.subgoal_spreads(out_path=out)
    if args.command in tables.TABLES:
        systems = args.systems.split(",") if args.systems else None
        if systems and not set(systems) <= set(tables.TABLES[args.command]):
            ap.error(f"--systems: {args.command} has {', '.join(tables.TABLES[args.command])}")
        return tables.run_table(args.command, _config_from_args(args), seeds=seeds,
                                systems=systems, out_path=out)
    cfg = _config_from_args(args)
    _device(cfg.device)
    t0 = time.perf_counter()
    metrics, _ = pipeline(cfg)
    if dist_world() > 1:
        # rank 0 evaluates alone; the others wait for it, so every rank leaves the group together (rank 1
        # destroying it mid-evaluation aborted in gloo's teardown once, in a CI run of session 66)
        _barrier()
        torch.distributed.destroy_process_group()
        if int(os.environ["RANK"]) > 0:
            return metrics
    print_sr_table(metrics)
    os.makedirs("results", exist_ok=True)
    command = " ".join(["python evlp.py", *(sys.argv[1:] if argv is None else argv)])   # the flags that made this run
    summary = {"command": command, "machine": machine(), "config": asdict(cfg),
               "seconds": metrics["seconds"], "eval": {k: v for k, v in metrics["eval"].items() if k != "per_task"},
               "sr_per_task": {t: v["sr"] for t, v in metrics["eval"]["per_task"].items()},
               "stages": {k: {m: v for m, v in st.items() if not isinstance(v, list)} for k, st in metrics["stages"].items()}}
    json.dump(summary, open(f"results/pipeline_{cfg.name}.json", "w"), indent=1)
    print(f"\nwall time {time.perf_counter() - t0:.0f} s; stage seconds: "
          + ", ".join(f"{k} {v:.0f}" for k, v in metrics["seconds"].items()))
    return metrics


if __name__ == "__main__":
    sys.modules["evlp"] = sys.modules["__main__"]   # `import evlp` in tables.py must find this module, not a second copy
    main()
