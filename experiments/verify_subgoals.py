"""python experiments/verify_subgoals.py --runs a,b [--k 8] [--temperatures 0.5,1] [--loop idm:0.5,consensus:0.5] [--out FILE]:
can the planner pick the best of its K one-pass subgoal images? (not in the paper)

The one-pass head gives K subgoal images for the price of one (Fig. 2), but closed loop executes only the argmax
image, and a run's SR moves with how well its subgoal images show the move (results/swap_policy_amd48_s*.json). Here
the argmax image and K - 1 samples, given the words, compete (`verifiers.subgoal_candidates`), scored without the true
next frame by: the model's own inverse dynamics, log P(words | x_t, candidate) (Eq. 1, `verifiers.idm_scores`); the same
with the weights after pretraining, before SFT (the IDM is trained there only); and the candidates' consensus, each
one's mean dynamic reward against the others (minimum Bayes risk, `verifiers.consensus_scores`).

Readings per finished run:
- whether the IDM reads x_{t+1} at all, per planner stage: how often the true next frame explains the true words
  better than x_t itself (nothing moved) or another transition's next frame;
- held out (demo episodes the run never trained on, the true words, 256 transitions over all 20 tasks): dynamic
  reward (Algorithm 1) and PSNR of the argmax image, of an average sample, of each scorer's pick, and of the best of
  K by the true reward (what a perfect scorer would reach);
- closed loop (`--loop scorer:T`, the pipeline's test episodes): `VerifyingSystem(verify=K, verify_by=scorer,
  verify_temperature=T)` against the pipeline's own greedy SR.
Temperatures are chosen on the held-out reading, never on test episodes. Writes results/verify_subgoals.json (resumable per
run and reading).
"""
import argparse
import copy
import json
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402
import verifiers  # noqa: E402  (this script's folder is on sys.path)


@torch.no_grad()
def idm_reads_next_frame(run, model, b):
    """Does the IDM read x_{t+1}? Per planner stage: how often log P(words | x_t, true next) beats the same with x_t
    as the next frame (nothing moved) and with another held-out transition's next frame (rows rolled by one)."""
    out = {}
    for stage in ("planner_pretrain", "planner_sft", "planner_rsft"):
        evlp.load_ckpt(os.path.join("runs", run, f"{stage}.pt"), {"planner": model}, model.cfg, "planner")
        true, copy, other = (evlp.idm_logprob(model, b["x_t"], x, b["act"])
                             for x in (b["x_next"], b["x_t"], b["x_next"].roll(1, 0)))
        out[stage] = {"true_beats_copy_x_t": float((true > copy).float().mean()),
                      "true_beats_other_next": float((true > other).float().mean()),
                      "logprob_true": float(true.mean()), "logprob_copy_x_t": float(copy.mean()),
                      "logprob_other_next": float(other.mean())}
    return out


@torch.no_grad()
def heldout(b, model, pretrained, tok, k, temperature, chunk=32):
    """The held-out reading at one temperature (seeded: the same samples on a rerun). Scorers: the final model's IDM
    (what VerifyingSystem(verify=K) uses), the pretraining stage's IDM, and the candidates' consensus."""
    torch.manual_seed(0)
    reward, psnr, scores = [], [], {"idm": [], "idm_pretrain": [], "consensus": []}
    for i in range(0, len(b["x_t"]), chunk):
        c = {key: v[i:i + chunk] for key, v in b.items()}
        cand = verifiers.subgoal_candidates(model, tok, c["x_t"], c["instr"], c["act"], k, temperature)
        x_t, x_next = evlp.to_u8(c["x_t"]), evlp.to_u8(c["x_next"])
        gen = evlp.to_u8(cand.flatten(0, 1)).reshape(*cand.shape[:2], *x_t.shape[1:])   # (B, K, S, S, 3)
        reward.append([[evlp.dynamic_reward(x_t[r], gen[r, j], x_next[r]) for j in range(k)] for r in range(len(x_t))])
        psnr.append([[float(evlp.psnr(gen[r, j], x_next[r])[0]) for j in range(k)] for r in range(len(x_t))])
        scores["idm"].append(verifiers.idm_scores(model, c["x_t"], cand, c["act"]).numpy())
        scores["idm_pretrain"].append(verifiers.idm_scores(pretrained, c["x_t"], cand, c["act"]).numpy())
        scores["consensus"].append(verifiers.consensus_scores(c["x_t"], cand).numpy())
    reward, psnr = np.concatenate(reward), np.concatenate(psnr)   # (n, K); candidate 0 is the argmax image
    rows = np.arange(len(reward))
    out = {"temperature": temperature, "k": k, "transitions": len(reward),
           "argmax": {"reward": float(reward[:, 0].mean()), "psnr": float(psnr[:, 0].mean())},
           "sample_mean": {"reward": float(reward[:, 1:].mean()), "psnr": float(psnr[:, 1:].mean())},
           "best_of_k_by_true_reward": {"reward": float(reward.max(1).mean()),
                                        "psnr": float(psnr[rows, reward.argmax(1)].mean())}}
    for name, s in scores.items():
        pick = np.concatenate(s).argmax(1)
        out[name] = {"reward": float(reward[rows, pick].mean()), "psnr": float(psnr[rows, pick].mean()),
                     "keeps_argmax": float(np.mean(pick == 0)),
                     "beats_argmax": float(np.mean(reward[rows, pick] > reward[:, 0])),
                     "loses_to_argmax": float(np.mean(reward[rows, pick] < reward[:, 0]))}
    return out


def closed_loop(system, episodes):
    """The pipeline's test episodes for a verifying System: its summary metrics and the evaluation's seconds."""
    t0 = time.perf_counter()
    ev = evlp.evaluate(system, episodes=episodes)
    row = {k: ev[k] for k in ("sr_mean", "sr_family", "valid", "exact", "psnr", "ssim", "reward", *evlp.FAILED_STEPS)}
    return {**row, "seconds": time.perf_counter() - t0}   # against the pipeline's own eval stage


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="comma-separated finished run names under runs/")
    ap.add_argument("--k", type=int, default=8, help="candidates per step: the argmax image and k - 1 samples")
    ap.add_argument("--temperatures", default="0.5,1", help="held-out reading: sampling temperatures")
    ap.add_argument("--loop", default="", help="closed loop: VerifyingSystem(verify=k) as scorer:temperature pairs, e.g. "
                                               "consensus:0.5,idm:0.5")
    ap.add_argument("--out", default="results/verify_subgoals.json")
    args = ap.parse_args()
    if args.k < 2:
        ap.error("--k: at least 2 candidates (the argmax image and one sample)")
    loops = [x.split(":") for x in args.loop.split(",") if x]
    if any(len(x) != 2 or x[0] not in verifiers.VerifyingSystem.SCORERS for x in loops):
        ap.error(f"--loop: scorer:temperature pairs, scorers {', '.join(verifiers.VerifyingSystem.SCORERS)}")
    res = json.load(open(args.out)) if os.path.exists(args.out) else {"runs": {}}
    evlp.record_command(res)
    for run in args.runs.split(","):
        m, cfg, (tok, _, planner, pol) = evlp.load_run(run)
        out = res["runs"].setdefault(run, {"pipeline_sr": m["eval"]["sr_mean"],
                                          "pipeline_sr_family": m["eval"]["sr_family"]})
        _, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
        b = evlp.heldout_batch(V, 256)
        pretrained = copy.deepcopy(planner)
        if "idm_reads_next_frame" not in out:
            out["idm_reads_next_frame"] = idm_reads_next_frame(run, pretrained, b)
            print(run, "IDM: true next frame beats x_t / another next frame, by stage:", ", ".join(
                f"{st} {v['true_beats_copy_x_t']:.2f} / {v['true_beats_other_next']:.2f}"
                for st, v in out["idm_reads_next_frame"].items()))
        evlp.load_ckpt(os.path.join("runs", run, "planner_pretrain.pt"), {"planner": pretrained}, cfg, "planner")
        for t in (float(x) for x in args.temperatures.split(",") if x):
            key = f"heldout_k{args.k}_t{t:g}"
            if key not in out:
                out[key] = h = heldout(b, planner, pretrained, tok, args.k, t)
                print(f"{run} {key}: dynamic reward of the argmax image {h['argmax']['reward']:.3f}, a sample "
                      f"{h['sample_mean']['reward']:.3f}, the best of K {h['best_of_k_by_true_reward']['reward']:.3f}; "
                      "picked by " + ", ".join(f"{n} {h[n]['reward']:.3f}" for n in ("idm", "idm_pretrain", "consensus")))
                json.dump(res, open(args.out, "w"), indent=1)
        for by, t in loops:
            key = f"loop_{by}_k{args.k}_t{float(t):g}"
            if key not in out:
                system = verifiers.VerifyingSystem.of_run(cfg, tok, planner, pol, verify=args.k, verify_by=by,
                                                          verify_temperature=float(t))
                out[key] = ev = closed_loop(system, cfg.eval_episodes)
                print(f"{run} {key}: SR {ev['sr_mean']:.3f} (pipeline greedy {out['pipeline_sr']:.3f}), subgoal PSNR "
                      f"{ev['psnr']:.2f}")
                json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
