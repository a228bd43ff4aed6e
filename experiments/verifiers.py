"""Not in the paper: choosing among the K candidates the one-pass head gives for free, without the true next frame.

The one-pass head draws K subgoal images for the price of one forward (Sec. 2.1, Fig. 2), but closed loop executes
only the argmax image (and the greedy words). These are the scorers and the `VerifyingSystem` that
experiments/verify_subgoals.py and experiments/verify_words.py try in place of the argmax (RESULTS.md, "Can the
planner pick the best of its K subgoal images?" and "Can the planner pick the right words from K by imagining each
one's subgoal?"): the planner's own IDM (Eq. 1), the candidates' consensus under Algorithm 1 (minimum Bayes risk), and
the low-level policy's confidence. None of them raises closed-loop SR measurably there.
"""
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from evlp import (VOCAB, Policy, System, _pixel_to_xy, _task, dynamic_reward, idm_logprob, onepass_sample,  # noqa: E402
                  shift_right, targets_to_ids, to_u8)


@torch.no_grad()
def subgoal_candidates(model, tok, x, instr, act, k, temperature=1.0):
    """Not in the paper: K candidate subgoal images from ONE pass given the words `act` (B, L): the argmax image and
    K - 1 samples at `temperature`, decoded. (B, K, 3, S, S); a verifying System executes the best-scored one."""
    _, logits = model([x], _task(len(x), "<plan>", x.device), instr, shift_right(act))   # (B, N, S, C), as plan() gives
    ids = onepass_sample(logits / temperature, k)                                    # (B, K, N, S)
    ids[:, 0] = logits.argmax(-1)                                                    # the greedy image competes too
    cand = tok.decode(targets_to_ids(ids.flatten(0, 1), model.cfg))                  # (B*K, 3, S, S)
    return cand.view(len(x), k, *cand.shape[1:])


def idm_scores(model, x, cand, act):
    """Each candidate's log P(act | x_t, candidate) under the model's own IDM (Eq. 1); act (B, L): the same words for
    every candidate, or (B, K, L): each candidate's own. (B, K)"""
    B, K = cand.shape[:2]
    words = act.flatten(0, 1) if act.dim() == 3 else act.repeat_interleave(K, 0)
    return idm_logprob(model, x.repeat_interleave(K, 0), cand.flatten(0, 1), words).view(B, K)


@torch.no_grad()
def word_candidates(model, x, instr, k):
    """Not in the paper: K candidate action word sequences per row, (B, K, L): the greedy words and K - 1 samples."""
    resample = torch.arange(len(x) * k, device=x.device) % k != 0                   # slot 0 of each row stays greedy
    act, _ = model.plan(x.repeat_interleave(k, 0), instr.repeat_interleave(k, 0), image=False, resample=resample)
    return act.view(len(x), k, -1)


@torch.no_grad()
def imagined_subgoals(model, tok, x, instr, words):
    """Each candidate's words (B, K, L) -> its argmax subgoal image (B, K, 3, S, S), decoded, and the planner's own
    log P(words | x_t, g) (B, K): one teacher-forced pass over the B*K rows."""
    B, K = words.shape[:2]
    w = words.flatten(0, 1)                                                         # (B*K, L)
    logits, img = model([x.repeat_interleave(K, 0)], _task(B * K, "<plan>", x.device), instr.repeat_interleave(K, 0),
                        shift_right(w))
    logp = (F.log_softmax(logits.float(), -1).gather(-1, w[..., None]).squeeze(-1) * (w != VOCAB.pad)).sum(1)
    goal = tok.decode(targets_to_ids(img.argmax(-1), model.cfg))                    # (B*K, 3, S, S)
    return goal.view(B, K, *goal.shape[1:]), logp.view(B, K)


def consensus_scores(x, cand):
    """Minimum Bayes risk with Algorithm 1 as the utility: each candidate's mean dynamic reward against the other
    K - 1 candidates as the reference (the move most samples agree on; no true next frame needed). (B, K)"""
    x_t, gen = to_u8(x), to_u8(cand.flatten(0, 1)).reshape(*cand.shape[:2], *x.shape[2:], 3)
    K = gen.shape[1]
    return torch.tensor([[np.mean([dynamic_reward(x_t[r], gen[r, j], gen[r, m]) for m in range(K) if m != j])
                          for j in range(K)] for r in range(len(x_t))])


@torch.no_grad()
def policy_scores(policy, x, act, goal=None):
    """Not in the paper: whether the low-level policy can ground each candidate's words (B, K, L) in x_t; it reads the
    table at full resolution (trained with the absent output it reads colours and sizes, not letters: RESULTS.md,
    "Does the policy read its words?"). With the absent output (policy_absent > 0): log P(the named object is on the
    table); without it: the log-probability of its argmax pick plus that of its argmax place given that pick (its
    confidence). goal (B, K, 3, S, S): each candidate's subgoal image; None: x_t itself, i.e. the words alone (the
    multimodal policy trains with goal dropout for this). (B, K)"""
    B, K = act.shape[:2]
    S = x.shape[-1]
    x_k = x.repeat_interleave(K, 0)                                                 # (B*K, 3, S, S)
    g = x_k if goal is None else goal.flatten(0, 1)
    words = act.flatten(0, 1)
    pick = F.log_softmax(policy(x_k, g, words, torch.zeros_like(x_k[:, :1])), -1)  # (B*K, S*S [+ 1])
    if policy.absent is not None:
        return pick[:, :S * S].logsumexp(-1).view(B, K)
    best = pick.max(-1)
    place = F.log_softmax(policy(x_k, g, words, Policy.heatmap(_pixel_to_xy(best.indices, S), S)), -1).max(-1)
    return (best.values + place.values).view(B, K)


class VerifyingSystem(System):
    """evlp.System whose step is the best of K one-pass candidates instead of the argmax (words and images only).
    verify = K > 1: the greedy words, and the best of K subgoal images (`subgoal_candidates`: the argmax image and
    K - 1 samples at verify_temperature). verify_words = K > 1: the best of K candidate words (`word_candidates`: the
    greedy words and K - 1 samples), each with its imagined argmax subgoal (`imagined_subgoals`). Scored by
    `verify_by`: "idm" (the planner's own IDM, `idm_scores`), "consensus" (`consensus_scores`) or "policy"
    (`policy_scores`: the learned policy's confidence given each image, or the words alone for verify_words; with its
    absent output P(the words' object is there)). The samples are seeded per call: the same on a rerun."""
    SCORERS = {"idm": lambda self, x, cand, act: idm_scores(self.planner, x, cand, act),
               "consensus": lambda self, x, cand, act: consensus_scores(x, cand),
               "policy": lambda self, x, cand, act: policy_scores(self.actor, x, act) if act.dim() == 3
               else policy_scores(self.actor, x, act[:, None].expand(-1, cand.shape[1], -1), cand)}

    def __init__(self, *args, verify=0, verify_temperature=1.0, verify_by="idm", verify_words=0, **options):
        super().__init__(*args, **options)
        one_pass = self.planner is not None and not (self.planner.cfg.ar or self.planner.cfg.maskgit_steps)
        if max(verify, verify_words) > 1 and not (self.text and self.image and one_pass):
            raise ValueError("verify needs a one-pass planner that writes words and images")
        if verify_by not in self.SCORERS:
            raise ValueError(f"verify_by {verify_by!r}: choose from {', '.join(self.SCORERS)}")
        if verify_by == "policy" and not (isinstance(self.actor, Policy) and self.actor.mode == "multimodal"):
            raise ValueError("verify_by='policy' needs a learned multimodal policy as the actor")
        if verify_words > 1 and (verify > 1 or self.retry):
            raise ValueError("verify_words picks both the words and the image: not with verify or retry")
        self.verify, self.verify_temperature, self.verify_by = verify if verify > 1 else 0, verify_temperature, verify_by
        self.verify_words = verify_words if verify_words > 1 else 0
        self.samples_each_step = bool(self.verify or self.verify_words)

    def plan(self, x, instr, resample=None):
        rows = torch.arange(len(x))
        if self.verify_words:
            words = word_candidates(self.planner, x, instr, self.verify_words)           # (B, K, L)
            cand, _ = imagined_subgoals(self.planner, self.tok, x, instr, words)         # (B, K, 3, S, S)
            best = self.SCORERS[self.verify_by](self, x, cand, words).argmax(1)
            return words[rows, best], cand[rows, best]
        if not self.verify:
            return super().plan(x, instr, resample)
        act, _ = self.planner.plan(x, instr, image=False, resample=resample if self.retry else None)
        cand = subgoal_candidates(self.planner, self.tok, x, instr, act, self.verify, self.verify_temperature)
        return act, cand[rows, self.SCORERS[self.verify_by](self, x, cand, act).argmax(1)]
