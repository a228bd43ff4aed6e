"""python experiments/verify_words.py --runs a,b [--k 8] [--loop idm,consensus] [--out FILE]: can the planner pick the
right action words from K candidates by imagining each one's subgoal? (not in the paper)

Closed loop the planner's greedy words are its weakest part (held-out plan exact ~0.33; with the oracle actor the
words alone solve about what the whole system does). Sampled words often hold the right step when the greedy ones
miss it. Here the greedy words and K - 1 samples compete (`verifiers.word_candidates`); each candidate's subgoal image is
imagined in one pass (`verifiers.imagined_subgoals`, which also gives the planner's own log P(words | x_t, g)), and the
inverse dynamics model scores whether that image shows those words happening: log P(words | x_t, imagined image)
(Eq. 1, `evlp.idm_logprob`), with the run's final weights and with its weights after pretraining (where the IDM
was trained; SFT forgets it unless --sft_idm_weight keeps it). Words naming an object that is not there, or a move
that cannot happen, should imagine an image that does not show them. A third scorer needs no IDM: the candidates'
consensus, each imagined image's mean dynamic reward against the others' (`verifiers.consensus_scores`), a vote over
the imagined moves; and the planner's own likelihood of the words. With the run's learned policy (session 51): how
surely it grounds each candidate's words alone in x_t (`verifiers.policy_scores`); with its absent output
(`--policy_absent`), the likeliest candidate whose named object it finds on the table, against the same rule with the
table's true object list (`likelihood_if_on_table`: what a perfect detector of the named object reaches).

Held out (demo episodes the run never trained on, 256 transitions over all 20 tasks): exact match of the picked
words with the demo's per scorer, per family, against the greedy words and against the best of the K (any
candidate exact: what a perfect scorer reaches). Closed loop (`--loop idm,consensus`, the pipeline's test
episodes): `VerifyingSystem(verify_words=K, verify_by=scorer)` against the pipeline's own greedy SR. Writes
results/verify_words.json (resumable per run and reading).
"""
import argparse
import copy
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402
import evlp  # noqa: E402
import verifiers  # noqa: E402  (this script's folder is on sys.path)
from verify_subgoals import closed_loop  # noqa: E402  (this script's folder is on sys.path)


@torch.no_grad()
def heldout(b, model, pretrained, tok, k, policy=None, chunk=32):
    """The held-out reading: exact words of the greedy candidate, of each scorer's pick and of the best of K."""
    torch.manual_seed(0)   # the same samples on a rerun
    exact, on_table, scores = [], [], {"likelihood": [], "idm": [], "idm_pretrain": [], "consensus": []}
    if policy is not None:
        scores.update(policy=[], policy_imagined=[])
    for i in range(0, len(b["x_t"]), chunk):
        c = {key: v[i:i + chunk] for key, v in b.items()}
        words = verifiers.word_candidates(model, c["x_t"], c["instr"], k)                     # (B, K, L)
        goal, loglik = verifiers.imagined_subgoals(model, tok, c["x_t"], c["instr"], words)
        exact.append((words == c["act"][:, None]).all(-1).numpy())                       # (B, K)
        # the candidate's object is one of the pickable objects on the table (a picking action's words 2-4)
        on_table.append((words[:, :, None, 2:5] == c["obj_name"][:, None, :, :3]).all(-1).any(-1).numpy())
        scores["likelihood"].append(loglik.numpy())
        scores["consensus"].append(verifiers.consensus_scores(c["x_t"], goal).numpy())   # the move most candidates imagine
        for name, m in (("idm", model), ("idm_pretrain", pretrained)):
            scores[name].append(verifiers.idm_scores(m, c["x_t"], goal, words).numpy())
        if policy is not None:   # the policy grounds the words alone, and with each one's imagined subgoal
            scores["policy"].append(verifiers.policy_scores(policy, c["x_t"], words).numpy())
            scores["policy_imagined"].append(verifiers.policy_scores(policy, c["x_t"], words, goal).numpy())
    exact, on_table, tasks = np.concatenate(exact), np.concatenate(on_table), list(b["task"])
    scores = {name: np.concatenate(s) for name, s in scores.items()}                   # (N, K) each
    rows, lik = np.arange(len(exact)), scores["likelihood"]

    def likeliest_where(mask):   # the likeliest candidate the mask admits; the greedy one where it admits none
        return np.where(mask.any(1), np.where(mask, lik, -np.inf).argmax(1), 0)
    picks = {name: s.argmax(1) for name, s in scores.items()}
    picks["likelihood_if_on_table"] = likeliest_where(on_table)   # what a perfect detector of the named object reaches
    for name in ("idm", "idm_pretrain") + (("policy",) if policy is not None else ()):
        picks[f"{name}_plus_likelihood"] = (scores[name] + lik).argmax(1)
    present = scores["policy"] > np.log(0.5) if policy is not None and policy.absent is not None else None
    if present is not None:   # the likeliest candidate whose object the policy's absent output finds (P > 1/2)
        picks["likelihood_if_present"] = likeliest_where(present)
    out = {"k": k, "transitions": len(exact),
           "greedy": {"exact": float(exact[:, 0].mean()), "family": evlp.per_family(exact[:, 0], tasks),
                      "on_table": float(on_table[:, 0].mean())},
           "any_on_table": float(on_table.any(1).mean()),
           "sample_mean": {"exact": float(exact[:, 1:].mean())},
           "best_of_k": {"exact": float(exact.any(1).mean()), "family": evlp.per_family(exact.any(1), tasks)}}
    for name, pick in picks.items():
        hit = exact[rows, pick]
        out[name] = {"exact": float(hit.mean()), "family": evlp.per_family(hit, tasks),
                     "keeps_greedy": float(np.mean(pick == 0)), "on_table": float(on_table[rows, pick].mean())}
    if present is not None:   # the absent output as a detector, over all candidates
        out["present_detector"] = {"accuracy": float(np.mean(present == on_table)),
                                   "on_table_found": float(present[on_table].mean()),
                                   "absent_found": float((~present[~on_table]).mean())}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="comma-separated finished run names under runs/")
    ap.add_argument("--k", type=int, default=8, help="candidates per step: the greedy words and k - 1 samples")
    ap.add_argument("--loop", default="", help="closed loop: VerifyingSystem(verify_words=k) with these scorers, e.g. idm,consensus")
    ap.add_argument("--out", default="results/verify_words.json")
    args = ap.parse_args()
    if args.k < 2:
        ap.error("--k: at least 2 candidates (the greedy words and one sample)")
    loops = [x for x in args.loop.split(",") if x]
    if not set(loops) <= set(verifiers.VerifyingSystem.SCORERS):
        ap.error(f"--loop: scorers {', '.join(verifiers.VerifyingSystem.SCORERS)}")
    res = json.load(open(args.out)) if os.path.exists(args.out) else {"runs": {}}
    evlp.record_command(res)
    for run in args.runs.split(","):
        m, cfg, (tok, _, planner, pol) = evlp.load_run(run)
        out = res["runs"].setdefault(run, {})
        out.update(pipeline_sr=m["eval"]["sr_mean"], pipeline_sr_family=m["eval"]["sr_family"])
        key = f"heldout_k{args.k}"
        if "likelihood_if_on_table" not in out.get(key, {}):   # older readings are redone (the same samples)
            _, V = envs.split_by_episode(evlp.to_tensors(envs.load_npz(os.path.join("runs", run, "demos.npz"))))
            pretrained = copy.deepcopy(planner)
            evlp.load_ckpt(os.path.join("runs", run, "planner_pretrain.pt"), {"planner": pretrained}, cfg, "planner")
            out[key] = h = heldout(evlp.heldout_batch(V, 256), planner, pretrained, tok, args.k, pol)
            print(f"{run} {key}: exact words greedy {h['greedy']['exact']:.3f}, best of K {h['best_of_k']['exact']:.3f}; "
                  "picked by " + ", ".join(f"{n} {h[n]['exact']:.3f}" for n in h
                                           if isinstance(h[n], dict) and "keeps_greedy" in h[n]))
            json.dump(res, open(args.out, "w"), indent=1)
        for by in loops:
            key = f"loop_{by}_k{args.k}"
            if key not in out:
                system = verifiers.VerifyingSystem.of_run(cfg, tok, planner, pol, verify_words=args.k, verify_by=by)
                out[key] = ev = closed_loop(system, cfg.eval_episodes)
                print(f"{run} {key}: SR {ev['sr_mean']:.3f} (pipeline greedy {out['pipeline_sr']:.3f}), words valid "
                      f"{ev['valid']:.3f}, exact {ev['exact']:.3f}")
                json.dump(res, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()
