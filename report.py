"""python report.py [--write]: the results tables of README.md and RESULTS.md, generated from results/*.json.

Every number in a generated block comes from a file in results/, which names the command that wrote it.
README.md holds the paper's own tables (targets, table 1, ablations, Fig. 6, App. B.1, table 6); RESULTS.md
every study beyond them (budget, vision, word errors, probes, DAgger, tokenizer studies, soak).
--write replaces the block between each file's `results:begin` / `results:end` markers; without it, print.
"""
import json
import os
import statistics
import sys

FAMILIES = ("stacking", "sort", "matching", "shape", "orders", "spell")
BEGIN, END = "<!-- results:begin (python report.py --write) -->", "<!-- results:end -->"


def load(name):
    path = os.path.join("results", name)
    return json.load(open(path)) if os.path.exists(path) else None


def f(x, d=3):
    return "-" if x is None else f"{x:.{d}f}"


def pm(xs):
    """Mean +- population std over seeds (the mean alone for one)."""
    return f"{statistics.mean(xs):.3f}" + (f" +- {statistics.pstdev(xs):.3f}" if len(xs) > 1 else "")


def row(*cells):
    return "| " + " | ".join(str(c) for c in cells) + " |"


def header(*cells):
    return row(*cells) + "\n" + row(*["---"] * len(cells))


def commands_of(r):
    """Every command that wrote to a resumable results file, quoted for the heading."""
    return " and ".join(f"`{c}`" for c in r.get("commands", [r["command"]]))


def held(v, text):
    """Held-out cells of a table row measured before 2026-12-15 on the first held-out rows (stacking only)."""
    return text if v.get("heldout_tasks") else f"{text} *"


STALE = ("`*`: measured on the first held-out rows only, which are stacking transitions (the run's checkpoints "
         "were not kept, so it could not be measured again on all 20 tasks).")


def stale(r):
    """The `*` footnote, under a table that has a row measured the old way."""
    return ["", STALE] if any(not v.get("heldout_tasks") for v in r["runs"].values()) else []


def machine(res):
    return res.get("machine", "the session-2 machine (CPU model not recorded)")


def cpu(machine_text):
    """A machine string's vendor, e.g. "Intel" or "AMD": the tag a table row or probe row carries."""
    return machine_text.split("(")[0].split()[0] if machine_text else ""


def world():
    path = "results/world_check.txt"
    if not os.path.exists(path):
        return []
    return ["### The world: `python envs.py --check --seeds 200` (`results/world_check.txt`)",
            "```", open(path).read().rstrip(), "```"]


def pipeline(r, name="pipeline_default.json", title="The main job", intro=""):
    st, ev, sec = r["stages"], r["eval"], r["seconds"]
    tok, pre = st["tokenizer"], st["planner_pretrain"]
    fam = ", ".join(f"{k} {v['psnr']:.1f} / {v['ssim']:.3f}" for k, v in tok["per_family"].items())
    out = [f"### {title}: `{r['command']}` (`results/{name}`)",
           intro + "Held-out measurements use transitions spread over all 20 tasks (`heldout_batch`; 256 for the planner, 512 for the policy). "
           f"Measured on {machine(r)}. Stage seconds: "
           + ", ".join(f"{k} {v:.0f}" for k, v in sec.items() if k != "total") + f"; **total {sec['total']:.0f}** (budget 1200).", "",
           header("stage", "held-out measurement", "value", "reference"),
           row("LFQ tokenizer", "PSNR / SSIM", f"{tok['psnr']:.2f} dB / {tok['ssim']:.4f}", "target 30 dB / 0.95"),
           row("", "per family PSNR / SSIM", fam, ""),
           row("", "codebook perplexity / codes used", f"{tok['perplexity']:.1f} / {tok['codes_used']}", f"of 2^{r['config']['tok_bits']}"),
           row("SigLIP stand-in", "frame -> caption top-1 of 64 random / 64 of its own task",
               f"{f(st['semantic']['retrieval_top1'])} / {f(st['semantic'].get('retrieval_top1_same_task'))}", "aim 0.90"),
           *([row("", "object centre -> its name, top-1 of every name (all / letter tiles)",
                  f"{f(st['semantic']['region_top1'])} / {f(st['semantic']['region_top1_letters'])}",
                  f"{st['semantic']['region_names']} names")] if "region_top1" in st["semantic"] else []),
           row("IDM + FDM pretraining", "IDM exact action (teacher-forced)", f(pre.get("idm_exact")),
               f"most frequent action {f(pre.get('idm_most_frequent_baseline'))}"),
           row("", "FDM next-frame PSNR / sub-token accuracy", f"{f(pre.get('fdm_psnr'), 2)} dB / {f(pre.get('fdm_token_acc'))}",
               f"copy x_t {f(pre.get('copy_xt_psnr'), 2)} dB")]
    for name in ("planner_sft", "planner_rsft", "planner_sft_more"):
        if name in st:
            s = st[name]
            out.append(row(name.replace("planner_", "").upper(), "plan exact / subgoal PSNR / SSIM / dynamic reward",
                           f"{f(s.get('plan_exact'))} / {f(s.get('subgoal_psnr'), 2)} / {f(s.get('subgoal_ssim'))} / {f(s.get('subgoal_reward'))}", ""))
            if "plan_exact_family" in s:
                out.append(row("", "plan exact per family", ", ".join(f"{k} {v:.2f}" for k, v in s["plan_exact_family"].items()), ""))
    pol = next((k, v) for k, v in st.items() if k.startswith("policy_"))
    out += [row(pol[0].replace("_", " "), "pick / place accuracy (true action and next frame)",
                f"{f(pol[1]['pick_acc'])} / {f(pol[1]['place_acc'])}", ""), "",
            f"Closed loop, {ev['episodes']} test episodes per task (odd seeds from 10001), learned policy:", "",
            header(*FAMILIES, "mean"), row(*[f(ev["sr_family"][x], 2) for x in FAMILIES], f(ev["sr_mean"])), "",
            f"LA (words in `valid_actions()`) {f(ev.get('valid'))}, exact match to the oracle {f(ev.get('exact'))}; "
            f"closed-loop subgoal PSNR {f(ev.get('psnr'), 2)} dB, SSIM {f(ev.get('ssim'))}, dynamic reward {f(ev.get('reward'))}."]
    return out


def sr_table(res, key="systems"):
    out = [header("system", "seeds", *FAMILIES, "mean")]
    for s, v in res[key].items():
        n = v["mean"].get("n_seeds", "-")
        out.append(row(s, n, *[f"{v[x]['mean']:.2f} +- {v[x]['std']:.2f}" for x in FAMILIES],
                       f"{v['mean']['mean']:.3f} +- {v['mean']['std']:.3f}"))
    return out


def table1(r, name="table1.json", title="Table 1 analog", intro=""):
    out = [f"### {title}: `{r['command']} --seeds {','.join(map(str, r['seeds']))}` (`results/{name}`)",
           f"{intro}SR per family, {r['eval_episodes']} test episodes per task, mean +- std over the seeds each system has finished.", ""]
    out += sr_table(r) + ["", "Planner + oracle actor (the planner's words executed by `env.ground`):", ""]
    out += sr_table(r, "oracle_actor") + ["", "Per run: LA valid / exact, closed-loop subgoal PSNR / SSIM / reward, "
                                          "the policy's held-out single-step pick / place accuracy, and the seconds of the stages the run trained "
                                          "itself (stages shared with the reference run are not counted):", "",
                                          header("run", "LA valid", "LA exact", "PSNR", "SSIM", "reward", "policy", "pick", "place", "s")]
    for k, v in sorted(r["runs"].items(), key=lambda kv: kv[0].split("/")[::-1]):
        p = v["policy"]
        out.append(row(k, f(v.get("valid")), f(v.get("exact")), f(v.get("psnr"), 2), f(v.get("ssim")), f(v.get("reward")),
                       p["mode"], held(v, f(p["pick_acc"])), held(v, f(p["place_acc"])), f(v.get("seconds"), 0)))
    return out + stale(r)


MAIN = ("Today's default config at seed 0 (since session 55: the tokenizer on 16 frames a step and 5,200 SFT steps, "
        "RESULTS.md \"The quarter batch's time given to SFT\"): `python evlp.py` in a fresh clone (no `runs/`, nothing "
        "copied), with nothing else running on the machine, so its stage seconds are a measurement of that machine "
        "(session 55). The main job of sessions 28-54, session 27-54's default (64 frames, 3,600 SFT steps): RESULTS.md, "
        "\"The main job on another CPU kind\" (`results/pipeline_default_amd28.json`); the Intel Xeon's run of session "
        "23's default: RESULTS.md, \"The main job on the Intel machine\". ")


def same_run(r, name):
    """results/<name> if it holds pipeline run r bit for bit (every held-out and closed-loop number), else None."""
    twin = load(name)
    return twin if twin is not None and twin["stages"] == r["stages"] and twin["eval"] == r["eval"] else None


def main_intro(r):
    """MAIN, and whether the run repeats tokb16_sft5200_amd54 (the same config and seed, assembled from earlier stages)."""
    return MAIN + ("Every held-out and closed-loop number equals tokb16_sft5200_amd54's (RESULTS.md), the same config and "
                   "seed assembled in sessions 53-54 from tokb16_amd53's stages up to pretraining: the pipeline repeats "
                   "itself bit for bit on one machine across sessions and commits. "
                   if same_run(r, "pipeline_tokb16_sft5200_amd54.json") else "")


MAIN_BF16 = ("Since session 68 the default autocasts the training steps in bfloat16 where the CPU has bfloat16 units "
             "(`Config.amp`'s default, `evlp.native_bf16()`: AVX512-BF16 or AMX; weights, the held-out measurements and "
             "evaluation stay float32) and stays float32 elsewhere, so the main job above, on the AVX2 host, is unchanged; "
             "since session 69 attention under autocast runs in bfloat16 too, as explicit matmuls (`Config.amp_attention`; "
             "the fused CPU kernel it replaces is slow in bfloat16, so sessions 47-68 attended in float32). This is the "
             "same command in a fresh clone (no `runs/`, nothing copied) with nothing else running, on the AVX-512 AMD host "
             "in session 69 (its results file renamed from pipeline_default.json). ")


def main_bf16_intro(r):
    """MAIN_BF16, and the same command in session 68, when attention was float32 (default_amp_amd67's twin)."""
    before = load("pipeline_default_amd68.json")
    return MAIN_BF16 + (f"In session 68, attention float32, it took {before['seconds']['total']:,.0f} s (SFT "
                        f"{before['seconds']['planner_sft']:.0f} s, pretraining {before['seconds']['planner_pretrain']:.0f}, "
                        f"semantic {before['seconds']['semantic']:.0f}) against {r['seconds']['total']:,.0f} s here (SFT "
                        f"{r['seconds']['planner_sft']:.0f}, {r['seconds']['planner_pretrain']:.0f}, "
                        f"{r['seconds']['semantic']:.0f}), SR {before['eval']['sr_mean']:.3f} against "
                        f"{r['eval']['sr_mean']:.3f}: another rounding, so another run of the same seed (`results/"
                        "pipeline_default_amd68.json`, bit for bit default_amp_amd67 of the section \"bfloat16 autocast at "
                        "today's default on the AVX-512 host\", where all five seeds of both are). " if before else "")


MAIN_INTEL = ("`python evlp.py` on the Intel Xeon in session 23 (7a2b5f8's code), the README's main job until session 28: "
              "the default of its day, the planner's peak LR 2e-3 (at later commits add `--lr 2e-3`). The Intel machine "
              "has not been lent since, so session 27-54's default has not run on it. ")
LR2_AT = ("Trained at the default of its day, the planner's peak LR 2e-3 (the default until session 27, when three seed "
          "pairs moved it to 1e-3: the LR table in RESULTS.md); at later commits add `--lr 2e-3` to the command to "
          "reproduce it. ")
TABLE1_B12 = ("The README's table 1 until session 30: the paper's table 1 systems on the default config's schedule (batch 12: "
              "800 pretraining, 3,600 SFT, 400 RSFT / SFT-more and 1,200 policy steps, at the peak LR 2e-3 and the 3% "
              "semantic warmup of their day, which tables.py keeps for it; "
              "`BATCH12` in tables.py, the default since session 22 and the budget table's "
              "`batch12`: batch 24's samples in twice the updates, 3.3x its SR over three seeds at about its cost). evlp_rsft "
              "and evlp_sft are the budget table's batch12 and batch12_sft runs, reused whole. ")
TABLE1_LR1E3 = ("The paper's table 1 systems at session 27-54's default config (batch 12's schedule as in table1_b12 of RESULTS.md, the semantic warmup "
                "10% and the planner's peak LR 1e-3; `TABLES[\"table1_lr1e3\"]` in tables.py), on the AMD EPYC. Each seed's evlp_rsft "
                "is that seed's default run reused whole (lr1e3_amd25, lr1e3_s1_amd26, lr1e3_s2_amd26: the same config); the "
                "others start from its demos, tokenizer, semantic encoder and, where the fields match, its policy. Filled over "
                "sessions (resumable); rows trained while the job was paused for the tests count the pause in their seconds. ")
TABLE1_B24 = ("The same six systems on the batch-24 schedule that was the default until session 22 (`BATCH24` in tables.py: "
              "batch 24, 400 pretraining, 1,800 SFT, 200 RSFT / SFT-more and 600 policy steps; `python evlp.py table1` "
              "trains them so). ")


ABLATIONS = ("On the batch-24 schedule (the default until session 22, `BATCH24`). Seed 0 shares session 3's default run "
             "(the AMD EPYC machine; C: session 2's machine), seed 1 the batch-24 default "
             "trained from scratch on the Intel Xeon one (`ablations_s1_A_full`; seed 2 has only A_full, also Intel: the vision "
             "table's seed-2 base). ")
ABLATIONS_LR1E3 = ("At session 27-54's default config (`TABLES[\"ablations_lr1e3\"]` in tables.py: ablations_b12's systems without its two "
                   "pins, the planner's peak LR 2e-3 and the 3% semantic warmup), on the AMD EPYC. A_full is each seed's default run "
                   "reused whole (lr1e3_amd25, lr1e3_s1_amd26, lr1e3_s2_amd26) and F_wo_rl table 1's evlp_sft (the same config; at "
                   "seed 2 both retrained in session 34, after the runs of session 26 were not kept, to every measurement "
                   "the same as before, bit for bit); "
                   "G_rl_only starts from A_full's pretraining, the others train their own planner stages on A_full's demos, "
                   "tokenizer, semantic encoder and policy. Filled over sessions (resumable): a system with fewer seeds has not "
                   "run at the others yet; rows trained while the job was paused count the pause in their seconds. ")
ABLATIONS_B12 = ("The README's tables 3 and 4 until session 31, on the default config's schedule (batch 12: 800 pretraining, 3,600 SFT, "
                 "400 RSFT / SFT-more and 1,200 policy steps), all on the Intel Xeon. A_full and F_wo_rl are the budget table's "
                 "batch12 and batch12_sft runs, reused whole; G_rl_only starts from A_full's pretraining, the others train "
                 "their own planner stages on A_full's demos, tokenizer, semantic encoder and policy. ")


PIPELINE_B24 = ("`python evlp.py` with the config that was the default until session 22 (batch 24: 400 pretraining, 1,800 SFT, "
                "200 RSFT and 600 policy steps), renamed from `runs/default` to `runs/default_b24`; today's command for it is "
                "`python evlp.py --name default_b24 --sem_warmup 0.03 --lr 2e-3 --tok_batch 64 --batch 24 --pretrain_steps 400 --sft_steps 1800 --rsft_steps 200 "
                "--policy_steps 600`. ")
PIPELINE_S22A = ("`python evlp.py` at commit d7497fb (`git checkout d7497fb`): the default config of session 22, before the pipeline "
                 "reseeded after every stage, renamed `runs/default_b12_s22a`. Its demos, tokenizer and semantic encoder are the "
                 "same bytes as those of the budget table's `budget_s0_batch12` (same config and seed, SR 0.137), which loaded them "
                 "instead of training them, so the two planners start from other random numbers. ")
PIPELINE_AMD24 = ("The default config of session 24 (peak LR 2e-3, the default until session 27: at later commits add "
                  "`--lr 2e-3`) at seed 0 on the AMD EPYC machine: the same config and seed as the Intel "
                  "main job (\"The main job on the Intel machine\" above), other kernels and so other weights. Its collect, tokenizer and semantic stages "
                  "were trained by `evlp.pipeline(Config(), until=\"semantic\")` as runs/default and copied into "
                  "runs/default_amd24, the rest by the command above (a resumed run trains what an uninterrupted one does: "
                  "tested). ")
BENCH = "bench_default_amd55.json"   # the bench the targets and README read: today's main job's weights
BENCH_TODAY = ("Today's default at seed 0 on the AMD EPYC (AVX2): the main job's weights (`runs/default` copied "
               "to `runs/default_amd55`), timed as session 39's bench on session 27-54's weights (RESULTS.md, \"Sampling "
               "cost with session 27-54's default weights\"): after a warm-up round, each of 5 rounds calls every variant "
               "once and the best of each is kept, so no ratio compares two different minutes of the VM. Rerun in session "
               "57 with nothing else running, after `onepass_sample` stopped computing the log-probability the sampler "
               "does not use and with the tokenizer's throughput timed at its 16-frame batch (`tok_batch`; 64 before): "
               "one-pass 8 images 13.6 ms against session 55's 15.3 (a fast hour of the VM there), AR 200 ms against 212, "
               "so AR / one-pass is 14.7x against 13.9x, 24.0x before decoding against 20.6x. The world's steps/s (1,626 "
               "against 2,396) and every other stage's samples/s are below session 55's: a slower hour of the VM, not "
               "the code (the world's and these stages' did not change, but RSFT's now computes its log-probability once, "
               "not twice). AR and MaskGIT run on the "
               "one-pass weights with their input embedding untrained: a cost reference (the cost does not depend on the "
               "weights); the N sweep's other group sizes likewise. ")
BENCH_S0_FILE = "bench_ablations_lr1e3_s0_A_full.json"   # the README's bench in sessions 39-54
BENCH_S0 = ("Session 27-54's default config at seed 0 on the AMD EPYC (AVX2), session 39: `runs/ablations_lr1e3_s0_A_full`, the "
            "ablation table's A_full, whose every measurement equals session 27-54's main job's (`results/pipeline_default_amd28.json`). Every sampling time in the "
            "file comes from one set of interleaved rounds (after a warm-up round, each of 5 rounds calls every variant "
            "once and the best of each is kept), so no ratio compares two different minutes of the VM. AR and MaskGIT "
            "run on the one-pass weights with their input embedding (the sub-ids read back in) untrained: a cost "
            "reference, the cost does not depend on the weights; the N sweep's other group sizes likewise. A trained "
            "MaskGIT planner is in RESULTS.md.")
BENCH_AMD24 = "bench_default_amd24.json"   # the README's bench in sessions 27-38
BENCH_AMD = ("Session 24's default run (`python evlp.py --name default_amd24`) on the AMD EPYC (AVX2). Since session 27 "
             "every sampling time in the file (this table, the K sweep, the N sweep) comes from one set of interleaved "
             "rounds: after a warm-up round, each of 5 rounds calls every variant once and the best of each is kept, so "
             "no ratio compares two different minutes of a VM whose speed drifts ~1.6x within minutes (timed one after "
             "another, six runs on this VM spread 12.4-22.8x at K = 8). The N sweep's other group sizes run with "
             "untrained weights of their shape (the cost does not depend on the weights).")
BENCH_INTEL = ("Session 14's `python evlp.py bench` on the Intel Xeon (AVX-512), the README's bench until session 27, timed "
               "with the old protocol: each variant in its own calls (best of 3, AR once), the sweeps in separate calls "
               "minutes apart. The Intel machine has not been lent since, so it has not been timed again.")
CPU_KINDS = (("pipeline_default_amd28.json", "AVX2"), ("pipeline_default_amd47.json", "AVX-512"),
             ("pipeline_default_amp_amd47.json", "AVX-512, `--amp true`"))   # session 27-54's default at seed 0 on two AMD kinds
CPU_KINDS_INTRO = ("Session 47 was lent a third kind of 2-core host, an AMD EPYC @ 2596 MHz with AVX-512 and its "
                   "BF16 instructions (the README's runs used one @ 2445 MHz with AVX2 only), and trained session 27-54's default "
                   "at seed 0 on it from scratch, one run after the other with nothing else running: as it is, "
                   "`python evlp.py --name default_amd47`, and with every training step under bfloat16 autocast, "
                   "`python evlp.py --name default_amp_amd47 --amp true` (not in the paper, not the default: the weights, "
                   "the optimizer and attention stay float32, held-out measurements and evaluation run in float32; the "
                   "first version, c348156's, attention in bfloat16 too, took 1,947 s: RESULTS.md, \"Where the time goes\"). The "
                   "first row is the README's main job of sessions 28-54 (`python evlp.py` in session 28), the same config and seed on "
                   "the AVX2 host. ")
MAIN_AMD65 = ("Today's default at seed 0 on the AVX-512 AMD host (AMD EPYC @ 2596 MHz), session 65: `python evlp.py "
              "--name default_amd65` from scratch, with nothing else running. The README's main job is the same "
              "config and seed on the AVX2 host ({seconds:,.0f} s, SR {sr:.3f}, tokenizer {tok:.2f} dB): on the other "
              "kernels it is another run, as another seed would be. ")


def main_amd65_intro():
    """MAIN_AMD65 with the AVX2 host's main job (pipeline_default.json) filled in."""
    r = load("pipeline_default.json")
    return MAIN_AMD65.format(seconds=r["seconds"]["total"], sr=r["eval"]["sr_mean"], tok=r["stages"]["tokenizer"]["psnr"])


BENCH_AMD65 = ("Session 65's bench on the AVX-512 AMD host at today's default config, with the weights of table 1's "
               "seed-3 EVLP RSFT trained on that host (`runs/table1_tokb16_s3_evlp_rsft` copied to "
               "`runs/tokb16_s3_amd65`; the section \"Table 1's seed 3 on both hosts\" in the README), timed as the "
               "README's bench (one set of interleaved rounds; the cost does not depend on the seed's weights). ")
BENCH_AMD47 = ("Session 47's bench on the AVX-512 AMD host, with the weights of `python evlp.py --name default_amd47` "
               "(the section above), timed as the README's bench (one set of interleaved rounds).")
PIPELINE_LOC6 = ("Session 25's default (peak LR 2e-3: at later commits add `--lr 2e-3`) with `--query_locality 6` (not in the paper: the locality prior of the pretraining screen "
                 "below, started at 6), seed 0, AMD EPYC (session 25); its collect, tokenizer and semantic stages copied "
                 "from runs/default_amd24 (so the same demos and encoders as the section above, whose SR is 0.133), the "
                 "rest trained by the command above. The stage seconds are not comparable with the section above: the "
                 "policy stage, which the flag does not touch, took 208 s against 156 s (the VM ran slower that hour). ")
PIPELINE_TOKDEC = ("Session 27-54's default with its 2,000 tokenizer steps split into 1,400 joint and 600 of the decoder alone "
                   "(`--tok_dec_steps`, not in the paper; RESULTS \"Is it the decoder?\"), seed 0, from scratch in session "
                   "52 on the CPU kind of default_amd51 (session 27-54's main job again: SR 0.125, tokenizer 27.46 dB / 0.948, RSFT plan "
                   "exact 0.309, closed-loop subgoal PSNR 22.52; 1,993 s, tokenizer stage 441 s). One seed: the tokenizer "
                   "gains 0.98 dB and passes SSIM 0.95 overall (not in the matching and shape families) in 369 s, the "
                   "planner's held-out words and subgoals and the closed loop move up with it (SR 0.140); the policy trains "
                   "on true frames and has the default's held-out pick / place (0.998 / 0.984). At seeds 1 and 2 (session "
                   "53, the next section) the words and subgoals gain again and SR does not. "
                   "Other stages' seconds moved too (semantic 233 against 261 s, untouched by the flag): the VM's speed. ")
TOK_BATCH_READING = ("16 frames a step reach 28.06 dB (SSIM 0.953) in 180 s, 32 frames 27.48 (0.946) in 254 s, 64 "
                     "frames 27.92 (0.951) in 435 s, 32 frames last in every family. The batch does not limit the "
                     "tokenizer at 2,000 steps: the three lie within the spread a seed gives (the default's pipeline "
                     "tokenizer: 27.46-28.53 dB over seeds 0-2), not in the batch's order, and a quarter of it trains "
                     "2.4x faster. One initialization, though: in the pipeline the quarter batch gains 0.23 dB at seed 0 "
                     "and loses 0.91 at seed 1 (the sections below).")
PIPELINE_TOKB16 = ("Session 27-54's default with `--tok_batch 16` (not in the paper: the batch screen above), seed 0, from scratch "
                   "in session 53 on the CPU kind of default_amd51 (session 27-54's main job again: SR 0.125, tokenizer 27.46 dB / "
                   "0.948 in 441 s, 1,993 s in all), nothing else running. The tokenizer gets 27.69 dB / 0.949 (2,581 "
                   "codes against 2,585) in 139 s instead of 441; the semantic encoder is the default's bit for bit "
                   "(the same retrieval); the planner's held-out words (RSFT plan exact 0.305 against 0.309), its "
                   "subgoals (22.24 against 22.26 dB) and the policy (pick / place 0.998 / 0.984, the same) are the "
                   "default's within a seed's spread, and so is SR: 0.121 against 0.125 (the default over seeds 0-2: "
                   "0.125-0.161). The pipeline took 1,688 s against 1,993, -302 s of it in the tokenizer stage. At seed "
                   "1 (the next section) the tokenizer loses 0.91 dB and SR 0.038: not the default. ")
TOKB16_SEEDS = ("Session 27-54's default (the lr1e3 runs of the LR table) against `--tok_batch 16`, seed for seed on the AMD EPYC @ "
                "2445 MHz: tokb16_amd53 (the section above) and `python evlp.py --name tokb16_s1_amd53 --seed 1 "
                "--tok_batch 16` (session 53, from scratch, nothing else running; the demos and semantic encoder are its "
                "partner's bit for bit). Seed 2 (session 54, `python evlp.py --name tokb16_s2_amd54 --seed 2 --tok_batch 16`) "
                "reused tokb16_sft5200_s2_amd54's tokenizer and pretrained planner (trained in that run at these settings) "
                "and tokdec_s2_amd53's demos and semantic encoder (its partner's); its SR is 0.153 against 0.161. At seed 1 the smaller batch costs what seed 0 did not: the "
                "tokenizer 27.62 dB / 0.948 against 28.53 / 0.956, RSFT plan exact 0.301 against 0.324, held-out subgoals "
                "22.38 against 22.69 dB, closed-loop subgoals 22.60 against 22.94, and SR 0.111 against 0.149 (the policy's "
                "held-out pick / place, trained on true frames, the same). Its tokenizer stage took 119 s (seed 0: 139; "
                "64 frames: 441 s in default_amd51), the pipeline 1,692 s. The batch screen's single initialization hid "
                "this spread: at three seeds the quarter batch is a -0.02 SR trade for ~300 s, not a free one, and the "
                "default stayed at 64 in session 53; spent on SFT steps instead, those ~300 s win more than that back (the sections below). ")
PIPELINE_SFT5200 = ("Session 27-54's default with `--tok_batch 16 --sft_steps 5200` (not in the paper; session 54; the "
                    "default since session 55, whose main job in the README repeats this run bit for bit): the ~300 s the quarter "
                    "tokenizer batch saves (the sections above) given to SFT, whose steps cost ~0.185 s each in default_amd51 "
                    "(667 s for 3,600): 1,600 more. Seed 0, on the AMD EPYC @ 2445 MHz, from tokb16_amd53's demos, tokenizer, "
                    "semantic encoder and pretrained planner (copied into the run directory: the stage seconds below start at "
                    "SFT; two short test commands shared the cores for seconds of it). By those runs' own stage seconds the "
                    "config costs about the default's from scratch: tokb16_amd53's 689 s up to pretraining, then this run's 1,129 "
                    "(SFT 824 s at 0.158 s a step on a faster hour), 1,818 s in all against default_amd51's 1,993; at "
                    "default_amd51's SFT pace ~1,960. Against the same seed's tokb16_amd53 (3,600 SFT steps, the same tokenizer, "
                    "encoder, pretrained planner and policy) only the SFT budget differs: RSFT plan exact 0.336 against 0.305, "
                    "held-out subgoals 22.70 against 22.24 dB, closed-loop exact words 0.236 against 0.207, SR 0.169 against 0.121 "
                    "(the default: 0.125), stacking 0.505 against 0.355. ")
SFT5200_SEEDS = ("Session 27-54's default (the lr1e3 runs of the LR table) against `--tok_batch 16 --sft_steps 5200`, the default's cost "
                 "spent otherwise (the section above), seed for seed on the AMD EPYC @ 2445 MHz (session 54): "
                 "tokb16_sft5200_amd54 and tokb16_sft5200_s1_amd54 from tokb16_amd53's / tokb16_s1_amd53's stages up to "
                 "pretraining (`python evlp.py --name tokb16_sft5200_s1_amd54 --seed 1 --tok_batch 16 --sft_steps 5200`), "
                 "tokb16_sft5200_s2_amd54 from tokdec_s2_amd53's demos and semantic encoder (its partner's), its tokenizer and "
                 "pretraining trained in the run. Two settings differ from the default here (the table shows sft_steps; "
                 "tok_batch is 64 in the default's rows, 16 in the others); the next section holds the tokenizer fixed. The policy (trained on true frames) is "
                 "each seed's default policy bit for bit (the same held-out pick / place). tokb16_sft5200_s1_amd54's SFT seconds "
                 "(1,206) are not a measurement: other commands shared the cores for ~8 minutes of that stage. The cost, "
                 "by results/profile_flops.json's counts (my arithmetic, the tokenizer's FLOPs taken in proportion to its "
                 "batch): the tokenizer stage 33.7 -> 8.4 TFLOP, SFT +1,600 x 13.6 GFLOP = +21.7, the schedule 134.7 TFLOP "
                 "against 138.3, 2.6% less. Reading: SR is higher at every seed (+0.044 / +0.024 / +0.022), the closed-loop "
                 "subgoals at every seed (23.04 / 23.16 / 23.25 against 22.52 / 22.94 / 22.91 dB) and the closed-loop exact "
                 "words (0.236 / 0.265 / 0.248 against 0.176 / 0.201 / 0.232); the held-out RSFT words at seeds 0 and 1 "
                 "(0.336 / 0.398 against 0.309 / 0.324), not at seed 2 (0.320 against 0.324); stacking gains most (0.51 / "
                 "0.54 / 0.55 against 0.39 / 0.43 / 0.45). The default's budget is better spent on SFT steps than on the "
                 "tokenizer's batch, at every seed and at no extra cost: session 55 made it the default (the main job above is its "
                 "seed 0 from scratch); the tables, Fig. 6 and App. B.1 stay at session 27-54's default (tables.py pins "
                 "`tok_batch=64`, `sft_steps=3600` for them). ")
SFTSTEPS_SEEDS = ("The same tokenizer (`--tok_batch 16`), semantic encoder, pretrained planner and policy at each seed, SFT for "
                  "3,600 or 5,200 steps (each on its own cosine schedule, then the same 400 RSFT steps): the SFT budget "
                  "alone. tokb16_s2_amd54 (`python evlp.py --name tokb16_s2_amd54 --seed 2 --tok_batch 16`, session 54) "
                  "reused tokb16_sft5200_s2_amd54's stages up to pretraining. ")
TOKDEC_SEEDS = ("Session 27-54's default (the lr1e3 runs of the LR table, whose seed 0 is default_amd51, session 27-54's main job again, bit for bit) "
                "against the same 2,000 tokenizer steps split into 1,400 joint and 600 of the decoder alone, seed for seed "
                "on the AMD EPYC @ 2445 MHz: tokdec_amd52 (session 52, the section above) and `python evlp.py --name "
                "tokdec_sS_amd53 --seed S --tok_steps 1400 --tok_dec_steps 600` for S = 1, 2 (session 53), each from "
                "scratch with nothing else running; the demos and the semantic encoder are their partner's bit for bit "
                "(the same held-out retrieval), so only the tokenizer and what is trained on it differ. "
                "The tokenizer gains at every seed (+0.98 / +0.13 / +0.39 dB; SSIM 0.955 / 0.957 / 0.954 against 0.948 / "
                "0.956 / 0.952; every family up or equal, matching and shape still 24.9-25.5 dB), and so do the planner's "
                "held-out words after RSFT (plan exact +0.023 / +0.020 / +0.031) and its held-out subgoals (+0.22 / +0.01 / "
                "+0.24 dB); in closed loop its exact words (0.215 / 0.220 / 0.234 against 0.176 / 0.201 / 0.232) and "
                "subgoals (23.01 / 23.06 / 22.93 dB against 22.52 / 22.94 / 22.91) too, but not SR: the seed-0 gain was "
                "that seed's spread. The tokenizer stage took 369 / 406 / 408 s, 33-72 s less than the 2,000 joint steps' 441 s "
                "in default_amd51 (the seed 1-2 partners copied their tokenizers: no stage time of their own). Not a default change: SR does not "
                "move, and every table and study at session 27-54's default (table 1, the ablations, Fig. 6, App. B.1, the "
                "notebooks' run) would leave its config for that time and a better tokenizer that the "
                "closed loop does not use. ")
PIPELINE_LR1E3 = ("Session 25's default with the planner's peak LR halved (`--lr 1e-3`, the default since session 27, so at "
                  "sessions 27-54's commits this is `python evlp.py`'s config at seed 0; at batch 24 it wrote better words and got a "
                  "higher SR at each of seeds 0, 1 and 2), seed 0, AMD EPYC (session 25), its collect, tokenizer and semantic "
                  "stages copied from runs/default_amd24 (SR 0.133) as in the section above. Stage seconds: the VM ran "
                  "~1.5x slower that hour (policy stage 231 s against 156 s). ")
PIPELINE_ET01 = ("Session 27-54's default (peak LR 1e-3) with the LFQ entropy temperature at 0.1 instead of 0.01 (`--entropy_temp "
                 "0.1`: the tokenizer screen's best setting at the default's 2,000 steps, 29.58 dB trained alone), seed 0, "
                 "AMD EPYC (session 27), on runs/default_amd24's demos (copied; collect is deterministic). Its semantic "
                 "encoder came out bit for bit default_amd24's (each stage reseeds), so against lr1e3_amd25 (session 27-54's default "
                 "at seed 0 on the same demos and semantic encoder) only the tokenizer, and through it the spatial "
                 "encoder's start and the planner's image targets, differ. Its stage seconds are not a measurement: the "
                 "tokenizer stage was paused ~5 minutes while CI ran. ")
PIPELINE_MASKGIT = ("Not in the paper's tables 1-5: the planner with `--maskgit_steps 8`, MaskGIT-style decoding (Chang et "
                    "al. 2022) in 8 passes of the query block instead of the one-pass head, table 6's multi-step (diffusion) "
                    "reference trained for real. Training gives the queries the true sub-ids of a cosine-distributed share of "
                    "the positions (`maskgit_training_known`) and the image loss counts the rest; there is no RSFT (Eq. 4's "
                    "log P is the one-pass head's), so the last stage is 400 more SFT steps, as for SFT only. Seed 0, AMD "
                    "EPYC, session 39, nothing else running; its demos, tokenizer, semantic encoder and policy copied from "
                    "`runs/ablations_lr1e3_s0_A_full` (session 27-54's main job's: the stages the command alone trains), the planner "
                    "stages trained by the command. Teacher-forced FDM numbers are the first pass's (no sub-ids given); plan "
                    "and subgoal numbers use the 8-pass greedy decoding. Against SFT only, the same seed, stages and budget "
                    "with the one-pass head (table 1's evlp_sft/seed0): SR 0.062 vs 0.129 (EVLP RSFT 0.125, EVLP-AR 0.029), "
                    "lower in every family; closed-loop subgoal PSNR 21.74 vs 22.53 dB, SSIM 0.867 vs 0.887, dynamic reward "
                    "-1.360 vs -0.890; held-out after the last stage plan exact 0.301 vs 0.320, subgoal PSNR 21.63 vs 22.23, "
                    "reward -0.716 vs -0.689, first-pass sub-token accuracy 0.858 vs 0.832 (on the tokens that change 0.385 vs "
                    "0.428). Its closed-loop words are a little better (LA valid 0.331 vs 0.300, exact 0.211 vs 0.178; "
                    "EVLP-AR's 0.324 / 0.215), its images worse, and SR halves: the multimodal policy follows the image. Algorithm "
                    "1's parts of the held-out subgoals (`python experiments/subgoal_regions.py --runs fig6_s0_sft,maskgit8_s0 "
                    "--out results/subgoal_regions_maskgit.json`, below): against x_t's own reconstruction MaskGIT imagines "
                    "more changes (5.19 regions vs 4.72; the real step has 1.93) and matches every real change slightly more "
                    "often (0.590 vs 0.492): it finds the move as well, and alters more of the scene around it. 0.067 is about "
                    "five binomial standard errors; seeds 1 and 2 (next sections) repeat the direction with smaller gaps. ")
PIPELINE_MASKGIT_S1 = ("The section above at seed 1 (`python evlp.py --name maskgit8_s1 --seed 1 --maskgit_steps 8`, its demos, "
                       "tokenizer, semantic encoder and policy copied from `runs/ablations_lr1e3_s1_A_full`, seed 1's default "
                       "run), session 39, nothing else running. Against table 1's evlp_sft/seed1 (one-pass, the same stages and "
                       "budget): SR 0.106 vs 0.139, lower in four families (stacking 0.305 vs 0.405, sort 0.085 vs 0.170, "
                       "matching 0.100 vs 0.127, shape 0.033 vs 0.040), higher in orders (0.113 vs 0.093), spell 0 in both; "
                       "closed-loop subgoal PSNR 22.31 vs 22.91 dB, reward -1.150 vs -0.822; words about equal (LA exact 0.204 "
                       "vs 0.199). Over the two seeds: SR 0.084 +- 0.022 vs 0.134 +- 0.005 (paired -0.050 +- 0.017). ")
PIPELINE_MASKGIT_S2 = ("The section above at seed 2 (`python evlp.py --name maskgit8_s2 --seed 2 --maskgit_steps 8`, its demos, "
                       "tokenizer, semantic encoder and policy copied from `runs/ablations_lr1e3_s2_A_full`), session 40. Its "
                       "stage seconds are not a measurement: for ~15 minutes of the pretraining another evaluation shared the two "
                       "cores (the stage took 1,007 s; seeds 0-1 took 338-379 s alone). Against table 1's evlp_sft/seed2: SR "
                       "0.122 vs 0.162, lower in every family (stacking 0.315 vs 0.450, sort 0.130 vs 0.180, matching 0.113 vs "
                       "0.127, shape 0.047 vs 0.060, orders 0.127 vs 0.147, spell 0.000 vs 0.007); closed-loop subgoal PSNR "
                       "22.45 vs 22.92 dB, reward -0.934 vs -0.748; words equal (LA exact 0.230 vs 0.226, valid 0.351 vs 0.357). "
                       "Over the three seeds: **SR 0.097 +- 0.025 vs 0.143 +- 0.014, paired -0.047 +- 0.015**, the one-pass head "
                       "ahead at every seed. ")
PIPELINE_REGSEM = ("Session 27-54's default with the region-level SigLIP loss for the semantic stand-in (`--sem_region_weight 1`, not "
                   "in the paper, session 32): besides the caption loss, every semantic step pairs the feature at each visible "
                   "object's drawn centre with the object's name (\"pink letter B\", \"small red block\"; `region_siglip_loss`), "
                   "the dense image-text knowledge a web-pretrained SigLIP brings and this stand-in lacked (session 27-54's default rejects a "
                   "caption with one letter swapped in 0.57-0.61 of held-out frames over seeds 0-2, chance 0.5; a linear probe "
                   "reads a tile's letter from its features in 0.44, `letter_probe.py --run lr1e3_amd25`). Seed 0, AMD EPYC, its tokenizer copied from "
                   "runs/default (the same config and seed; its demos were collected again, bit for bit the default's plus the "
                   "objects' names and centres), so against session 27-54's main job (that default at seed 0) only the semantic "
                   "encoder differs, and through it the planner's frozen features. Its semantic stage shared the CPU with a "
                   "short test run (its seconds are not a measurement); the later stages ran alone. ")
PRETRAIN_COPY = (" Every row starts from the tokenizer and semantic encoder of a runs/default trained in session 24 on the AMD "
                 "machine (`pipeline(Config(), until=\"semantic\")`, the default's first stages) and trains 400 steps: the "
                 "default, whose spatial encoder (a copy of the tokenizer's encoder) is fine-tuned with the planner; "
                 "`train_spatial=false`, which keeps it frozen, so that the code bits stay a linear readout of its features "
                 "(these two ran with `--out results/pretrain_spatial.json`, the file's name until the third row); and "
                 "`grid_pos_init=0.3` and `1.0`: the grid positions that image tokens and queries share start at the image "
                 "features' scale (~0.3) or above it instead of 0.02, so that a query could find its own position's image "
                 "token by position from the start.")
PRETRAIN_LOCALITY = (" The same start as the section above (runs/default's tokenizer and semantic encoder, session 24, AMD), 400 "
                     "steps, with `query_locality` (not in the paper): a learnable attention bias per layer and head, "
                     "started at 3, 6 or 10, on each query's logit for x_t's token at its own grid position (e^6 = 403 against "
                     "the 143 other keys: ~74% of the attention at the start). The default row (no bias) is the first one "
                     "of the section above.")
PRETRAIN_COPYHEAD = (" The same start (runs/default's tokenizer and semantic encoder, session 24, AMD), 400 steps, with "
                     "`copy_logit` (not in the paper, "
                     "session 27): a learnable logit bonus, started at 4 or 8, on the sub-id x_t itself has at each position "
                     "(read by a frozen copy of the tokenizer's encoder), so the head starts as a copy of x_t's tokens and "
                     "only has to learn the changes. The default row (no prior) is the first one of \"What keeps the FDM "
                     "from reading x_t?\" above. The first run trained at the peak LR 2e-3 (before the default moved; at later commits add `lr=2e-3` to "
                     "`--set`); the second started just after it moved, so at 1e-3 (its seconds include a 3-minute pause "
                     "while tests ran); the third is the second at 2e-3.")
PIPELINE_W3 = ("`python evlp.py` at commit c764915 (`git checkout c764915`): session 22's default, whose semantic stage warmed "
               "up over 3% of its steps (10% since session 23), renamed `runs/default_semwarm3`; today's command for it is "
               "`python evlp.py --name default_semwarm3 --sem_warmup 0.03 --lr 2e-3 --tok_batch 64 --sft_steps 3600`. ")
FIG6_TODAY = ("At today's default (session 55), seeds 0-4. The RSFT and SFT-only rows are the five default runs and their "
              "SFT-only controls (the section \"RSFT against SFT only at today's default\"), reused whole: the command found "
              "finished runs with their configs; only the decoded-reference RSFT is trained here. RSFT's held-out reward ends "
              "above SFT-only's at 3 of 5 seeds (paired +0.006 +- 0.012; session 27-54's: 3 of 5, +0.011 +- 0.035), and "
              "both end below the SFT checkpoint's reward at 4 of 5: 400 more steps of either do not raise it. ")
FIG6_LR1E3 = ("At session 27-54's default config (peak LR 1e-3; since session 55 the command needs `--tok_batch 64 --sft_steps 3600` for it), seeds 0-2 (sessions 34-35) and 3-4 (session 43). Each seed's "
              "default run is the ablation table's A_full (`ablations_lr1e3_s<seed>_A_full`, trained again by `python evlp.py "
              "--name ablations_lr1e3_s<seed>_A_full --seed <seed>`: seed 2 in session 34, seeds 0 and 1 in session 35, every "
              "measurement and the SR per family equal to the earlier runs of that config; seeds 3 and 4 by the five-seed "
              "command above, session 43). Its RSFT and SFT-only runs have exactly the configs of the ablation table's "
              "A_full and F_wo_rl rows (the SFT-only runs of seeds 0 and 1, trained here, equal F_wo_rl's SR per family and "
              "plan exact; at seeds 3 and 4 both are those rows, reused whole); only the decoded-reference RSFT is new. ")
COMPRESS_TODAY = ("At today's default (session 59, the AMD EPYC @ 2445 MHz), seeds 0-4, from each seed's default run, "
                  "which is also the dynamic-reward row, reused whole: the main job (`default`) at seed 0, the ablation "
                  "table's A_full at seeds 1 and 2, the five-seed section's `default_s3_amd55` and `default_s4_amd55` at "
                  "seeds 3 and 4; only the two JPEG rewards' last stages and their closed loops are trained here (203-245 "
                  "s each alone; seed 0's two and seed 1's compress 851-941 s, while `python evlp.py subgoal_spread` "
                  "shared the cores). Reading: the RL term does what each reward asks, at each of the five seeds: with "
                  "the compressibility reward the held-out greedy subgoals end 0.005-0.021 kB smaller than they start "
                  "(0.005-0.016 kB below the dynamic row's end), with the incompressibility reward 0.012-0.022 kB larger "
                  "(0.014-0.025 kB above), as at session 27-54's default (below). SR does not move (paired with the "
                  "dynamic row +0.001 +- 0.008 and +0.003 +- 0.006). The dynamic reward's own row ends below its start "
                  "in held-out dynamic reward at 4 of 5 seeds, and below the compressibility row's at 4 of 5: on held-out "
                  "transitions RSFT with the dynamic reward does not raise it (Fig. 6's reading). ")
COMPRESS_LR1E3 = ("At session 27-54's default config (peak LR 1e-3; since session 55 the command needs `--tok_batch 64 --sft_steps 3600` for it), from each seed's default run (`ablations_lr1e3_s<seed>_A_full`, the "
                  "ablation table's A_full, which is also the dynamic-reward row, reused whole; seed 2's rows were written in "
                  "session 34 by the one-seed command of that day and rewritten, equal, from its runs; seeds 3 and 4 added in session 46, "
                  "`--seeds 3` then `--seeds 4`). ")
W3_AT = ("Trained from session 22's default (3% semantic warmup, `runs/default_semwarm3`) by the command above at "
         "commit 93542d8 (`git checkout 93542d8`; its runs renamed with `semwarm3`). ")
B24_AT = ("Trained from the batch-24 default (the default until session 22) by the command above at commit f5038b2 "
          "(`git checkout f5038b2`; at later commits the command trains from the default of that commit). ")


def ablations(r, name="ablations.json", title="Ablations, tables 3 and 4", intro=ABLATIONS):
    seeds = lambda k: sorted(s.split("/seed")[1] for s in r["runs"] if s.split("/")[0] == k)
    systems = sorted({k.split("/")[0] for k in r["runs"]})
    out = [f"### {title}: `{r['command']} --seeds {','.join(map(str, r['seeds']))}` (`results/{name}`)",
           f"{intro}First each system over its seeds (mean +- std), then every run.", "", header("system", "seeds", "SR", "oracle-actor SR", "held-out plan exact")]
    for k in systems:
        vals = lambda get: [x for x in (get(r["runs"][f"{k}/seed{s}"]) for s in seeds(k)) if x is not None]
        ms = lambda xs: ("-" if not xs else f"{xs[0]:.3f} (one seed)" if len(xs) == 1
                         else f"{statistics.mean(xs):.3f} +- {statistics.pstdev(xs):.3f}")
        out.append(row(k, ",".join(seeds(k)), ms(vals(lambda v: v["sr_mean"])),
                       ms(vals(lambda v: (v.get("oracle_actor") or {}).get("sr_mean"))), ms(vals(lambda v: v.get("plan_exact")))))
    out += ["", header("run", "SR", "oracle-actor SR", "LA valid", "held-out plan exact", "subgoal PSNR / SSIM",
                       "next-state PSNR / SSIM (table 4)")]
    for k, v in sorted(r["runs"].items()):
        ns = v.get("next_state") or {}
        out.append(row(k, f(v["sr_mean"]), f((v.get("oracle_actor") or {}).get("sr_mean")), f(v.get("valid")), f(v.get("plan_exact")),
                       f"{f(v.get('psnr'), 2)} / {f(v.get('ssim'))}", held(v, f"{f(ns.get('psnr'), 2)} / {f(ns.get('ssim'))}")))
    return out + stale(r)


def runs_table(r, title, intro):
    """One row per run of a single-seed table: SR per family, the words alone, LA, subgoals, the policy."""
    out = [f"### {title}: `{r['command']} --seeds {','.join(map(str, r['seeds']))}` (`results/{r['command'].split()[-1]}.json`)",
           intro, "", header("run", *FAMILIES, "SR", "oracle-actor SR", "LA valid / exact", "held-out plan exact",
                             "subgoal PSNR", "policy pick / place")]
    for k, v in r["runs"].items():
        p = v["policy"]
        k += f" ({cpu(v['machine'])})" if v.get("machine") else ""
        out.append(row(k, *[f(v["sr_family"][x], 2) for x in FAMILIES], f(v["sr_mean"]),
                       f((v.get("oracle_actor") or {}).get("sr_mean")), f"{f(v.get('valid'))} / {f(v.get('exact'))}",
                       f(v.get("plan_exact")), f(v.get("psnr"), 2), held(v, f"{f(p['pick_acc'])} / {f(p['place_acc'])}")))
    return out


def budget(r):
    return runs_table(r, "Training budget (not in the paper)",
                      "On the batch-24 schedule (the default until session 22; `batch12` is the schedule of every default since, with 5,200 SFT steps since session 55). "
                      "The batch-24 default (`A_full`) against SFT trained 3600 instead of 1800 steps and the policy 1800 instead of 600, "
                      "then 200 steps of RSFT (`long_rsft`), of more SFT (`long_sft`, the no-RL control) or none (`long_no_last`), the language planner (w/o Gen, table 5) at the same budget (`long_lang`) "
                      "long_rsft with the copy-prior queries (`long_qxt`, `--query_from_image true`) and at half the peak LR "
                      "(`long_half_lr`, `--lr 1e-3`, Intel, on that machine's batch-24 default run: its own pretraining and policy) and after 3x "
                      "the pretraining (`long_pre3`, `--pretrain_steps 1200`, Intel: vision's pretrain_x3 pretraining and "
                      "long_half_lr's policy, both trained identically), and long_pre3 on the vision table's sem_hardneg_x2 "
                      "semantic encoder (`long_pre3_hn`: `--sem_hard_negatives true --sem_steps 1600`, that encoder and "
                      "long_pre3's policy, its own pretraining, SFT and RSFT on the new encoder), and A_full's budget in half-size "
                      "batches (`batch12`: `--batch 12` with 800 pretraining, 3,600 SFT, 400 RSFT and 1,200 policy steps, the "
                      "same samples in twice the updates at about the same cost, the default since session 22; `batch8`: a third of the batch, 3x the steps; `long_pre3_b12`: long_pre3's samples at batch 12, 2,400 / 7,200 / 400 / 3,600 steps; their own planner and policy), "
                      "batch12 on the vision table's sem_hardneg_x2 semantic encoder (`batch12_hn`: that encoder, batch12's policy, its own "
                      "planner stages) and the SFT-only controls of both (`batch12_sft`, `batch12_hn_sft`: 400 more SFT steps in place of "
                      "RSFT from their pretraining and SFT checkpoints); "
                      "all take A_full's demos, tokenizer and semantic encoder, the EVLP rows its pretraining too "
                      "(`long_lang` trains its own IDM-only pretraining, SFT and language policy; `long_qxt` its own pretraining "
                      "and long_rsft's policy).") + intel_summary(r)


def dagger(r):
    out = runs_table(r, "DAgger (not in the paper)",
                     "On the batch-24 schedule (the default until session 22). From A_full's policy stage, each round rolls the system out on 50 train-seed episodes per task, "
                     "the oracle labels every state it reaches (words, pick / place, and the frame its step gives), and planner and "
                     "policy are fine-tuned for 400 steps each on demos + all relabelled states. The control takes the same "
                     "fine-tuning steps on the demos alone (`--dagger_episodes 0`).")
    curves = {k: v["dagger_rollouts"] for k, v in r["runs"].items() if v.get("dagger_rollouts")}
    for k, c in curves.items():
        out += ["", f"{k}: train-seed SR of the rollouts by round (the system before that round's fine-tuning): "
                + ", ".join(f"round {n} {f(x['sr_mean'])}" for n, x in c.items())
                + ("." if "0" in c else "; rounds 0-1 were shared from the 2-round run, rolled out before the SR was logged.")]
    return out


INTEL_DEFAULT = {0: ("table1.json", "evlp_rsft/seed0"), 1: ("ablations.json", "A_full/seed1"),
                 2: ("ablations.json", "A_full/seed2")}   # the batch-24 default trained on the Intel machine, per seed


def vision(r):
    out = runs_table(r, "Can the planner read letters? (not in the paper)",
                     "On the batch-24 schedule (the default until session 22). "
                     "The batch-24 default (`A_full`) against a conv-pooling adapter with a 3 x 3-token kernel at stride 2 (`--adapter_kernel 3`), "
                     "so that every letter glyph lies whole inside some position's window, and against one-pass queries that "
                     "start from x_t's context token at their position instead of from the learnable query alone "
                     "(`--query_from_image true`, a copy prior the paper does not have), and against a backbone twice as wide "
                     "(`wide`: `--d_model 256`, so the adapter's output per position is 256-wide too; ~2.5x the planner's compute), "
                     "also at half the peak LR (`wide_lr`: `--d_model 256 --lr 1e-3`), and the default width at that LR (`half_lr`: `--lr 1e-3`), "
                     "at a quarter of it (`quarter_lr`: `--lr 5e-4`) and at half of it with the copy-prior queries (`half_lr_qxt`), "
                     "and against a nonlinear adapter (`adapter_mlp`: `--adapter_hidden 128`, a 3 x 3 conv + GELU before the "
                     "pooling, so a position's output is a learned function of 4 x 4 tokens) and against 3x the IDM + FDM "
                     "pretraining (`pretrain_x3`: `--pretrain_steps 1200`; IDM must name the tile that moved), and against the "
                     "default's planner cost moved from SFT to pretraining (`pre800_sft1100`: 800 pretraining and 1,100 SFT steps; "
                     "`pre1200_sft400`: 1,200 and 400, starting from pretrain_x3's pretraining), and against one planner position per "
                     "tokenizer token (`group1`: `--group 1`, 256 positions, the adapter a 1 x 1 conv with no pooling), "
                     "and against a semantic encoder trained with hard negatives (`sem_hardneg`: `--sem_hard_negatives true`, "
                     "each caption also a negative with one letter word swapped, see the semantic-swap table; its own semantic "
                     "encoder, the default's policy; `sem_hardneg_x2`: the same for 1,600 semantic steps; `sem_x2`: 1,600 steps without "
                     "the hard negatives), and against a planner that also captions x_t in pretraining and SFT (`caption`: "
                     "`--caption_weight 1`, envs describe()'s caption naming every tile's colour, letter and place; not in the paper); "
                     "same demos, tokenizer, semantic encoder and policy, each its own pretraining, SFT and RSFT. "
                     "A row that names a CPU (`(Intel)`) ran on that machine, against that machine's own batch-24 default run at its seed "
                     "(the next table); the others on the AMD EPYC one, against its A_full rows.")
    return out + intel_summary(r)


def intel_summary(r):
    """A table's Intel rows against the batch-24 default trained on that machine at the same seeds."""
    files = {file: load(file) or {"runs": {}} for file, _ in INTEL_DEFAULT.values()}
    bases = {s: files[file]["runs"].get(key) for s, (file, key) in INTEL_DEFAULT.items()}
    intel = {}
    for k, v in r["runs"].items():
        system, seed = k.split("/seed")
        if v.get("machine") and bases.get(int(seed)) and system != "A_full":
            intel.setdefault(system, []).append((seed, v, bases[int(seed)]))
    intel = {system: sorted(rows, key=lambda x: int(x[0])) for system, rows in intel.items()}
    if not intel:
        return []
    pair = lambda rows, get: f"{pm([get(v) for _, v, _ in rows])} vs {pm([get(b) for _, _, b in rows])}"
    out = ["", "The Intel rows against the batch-24 default trained on the same machine at the same seeds (seed 0: "
           "table 1's evlp_rsft, seeds 1 and 2: the ablations' A_full), mean +- std over the seeds:", "",
           header("system", "seeds", "SR vs default", "oracle-actor SR vs default", "held-out plan exact vs default")]
    for system, rows in intel.items():
        out.append(row(system, ",".join(s for s, _, _ in rows), pair(rows, lambda v: v["sr_mean"]),
                       pair(rows, lambda v: v["oracle_actor"]["sr_mean"]), pair(rows, lambda v: v["plan_exact"])))
    return out


def word_errors(r, name="word_errors.json"):
    parts = ("exact", "on_table", "object", "colour", "identity", "target")
    if all("identity_on_table" in v for v in r["runs"].values()):   # files written since session 33
        parts += ("identity_on_table", "colour_on_table", "identity_on_table_chance")
    states = "training" if any("train_transitions" in v for v in r["runs"].values()) else "held-out"
    out = [f"### Which words are wrong: `{r['command']}` (`results/{name}`)",
           f"Greedy plans on {states} demo states (all 20 tasks) split into their parts: the whole action, an object that is on "
           "the table at all, the right object, its colour, its letter / size, the right target"
           + ("; whether its letter / size and its colour each belong to some object on the table, and the share of the "
              "letters (sizes) on the table's tiles (blocks), i.e. how often a letter drawn at random would be there"
              if "identity_on_table_chance" in parts else "") + ".", "",
           header("run", "family", *parts)]
    for run, v in r["runs"].items():
        for fam in ("all", *FAMILIES):
            out.append(row(run if fam == "all" else "", fam, *[f(v[p][fam], 2) for p in parts]))
    named = {run: v for run, v in r["runs"].items() if v.get("named_colour", {}).get("rows")}
    if named:   # files written since session 54
        out += ["", "Where the instruction names the blocks' colour (move-color-to-zone, \"move all the {color} blocks to the "
                "{zcolor} zone\"), the colour is there to copy, as the zone's is: " + "; ".join(
                    f"{run}: the block's colour {v['named_colour']['all']:.2f}, the zone {v['named_target']['all']:.2f}, the whole "
                    f"action {v['named_exact']['all']:.2f} of its {v['named_colour']['rows']} rows" for run, v in named.items()) + "."]
    return out


def letter_probe(r):
    out = [f"### Where the letter is lost: `{r['command']}` (`results/letter_probe.json`)",
           "A linear probe (logistic regression) fit on letter tiles of train-seed frames of the 9 letter tasks and scored on "
           "test-seed frames, at each stage of the planner's vision path (`--untrained --width 512`: the run's encoders "
           "with a freshly initialized, 512-wide planner). The CPU each run's probe ran on is under its name.", "",
           header("run", "stage", "dims", "letter (26-way)", "colour")]
    for run, v in r["runs"].items():
        for k, (stage, s) in enumerate(v["stages"].items()):
            out.append(row({0: run, 1: cpu(v.get("machine", r.get("machine", "")))}.get(k, ""), stage, s["dims"], f(s["letter_acc"]), f(s["colour_acc"])))
    return out


def letter_sft(r):
    """experiments/letter_sft.py: the letter families' SFT budget alone (and more demos) against the run's own SFT."""
    out = ["### Letters: read, or memorized? `experiments/letter_sft.py` (`results/letter_sft.json`)",
           f"Measured on {machine(r)}. From the run's own IDM + FDM pretrained planner, the pipeline's SFT stage (same steps, "
           "batch and schedule) on the letter families' training demos only (shape, orders, spell), against the run's own "
           "SFT planner (all 20 tasks). Greedy plans on held-out and on training states of the letter tasks (exact; names a "
           "tile that is on the table; the right letter; train rows: the letter families' training transitions), and the closed loop on the 9 letter tasks' test episodes (50 each) "
           "with the oracle actor executing the words. Each row's command is in the file.", "",
           header("run", "planner", "demos per task", "train rows", "SFT steps", "exact held-out / train", "on the table held-out / train",
                  "right letter held-out / train", "oracle-actor SR", "LA valid")]
    for run, v in r["runs"].items():
        for k, x in v.items():
            label = "SFT, all 20 tasks" if k == "all_tasks_sft" else "SFT, letter families only"
            cell = lambda m: f"{f(x['heldout'][m]['all'], 2)} / {f(x['train'][m]['all'], 2)}"
            out.append(row(run, label, x["episodes"], x["train_rows"], x["steps"], cell("exact"), cell("on_table"), cell("identity"),
                           f(x["oracle_actor"]["sr_mean"]), f(x["oracle_actor"]["valid"])))
    return out


def pretrain_signal(r, name="pretrain_signal.json", title="Does dynamic pretraining beat trivial baselines?", intro=""):
    out = [f"### {title} `python experiments/pretrain_signal.py` (`results/{name}`)",
           "The IDM + FDM stage (Sec. 2.2) trained alone from a run's tokenizer and semantic encoder, measured on 256 held-out "
           "transitions (all 20 tasks) along one cosine schedule. Token accuracy is per 8-bit sub-id; `changed` / `unchanged`: "
           "the tokens that differ / agree between x_t and x_t+1." + intro, ""]
    for key, v in r.items():
        b = v["baselines"]
        out += [f"`{v['command']}` ({v['seconds']:.0f} s, {cpu(v['machine'])}). Baselines: most frequent action "
                f"{f(b['idm_most_frequent'])}; "
                f"copying x_t {f(b['copy_xt_psnr'], 2)} dB, its tokens decoded {f(b['copy_xt_tokens_psnr'], 2)} dB, token "
                f"accuracy {f(b['copy_xt_token_acc'])}; the true next tokens decoded {f(b['true_next_tokens_psnr'], 2)} dB"
                + (f"; each slot's commonest training sub-id, blind to x_t: token accuracy {f(b['prior_token_acc'])}, changed "
                   f"{f(b['prior_token_acc_changed'])}, unchanged {f(b['prior_token_acc_unchanged'])}" if "prior_token_acc" in b else "")
                + ".", "",
                header("step", "IDM exact", "IDM words", "FDM PSNR", "FDM tokens", "changed", "unchanged")]
        for step, m in v["curve"]:
            out.append(row(step, f(m["idm_exact"]), f(m["idm_word_acc"]), f(m["fdm_psnr"], 2), f(m["fdm_token_acc"]),
                           f(m["fdm_token_acc_changed"]), f(m["fdm_token_acc_unchanged"])))
        if "attention" in v:   # rows written before session 24's attention probe lack it
            a = v["attention"]
            out += ["", f"At the end, each query's attention to the x_t token at its own grid position, per layer: "
                    f"{' / '.join(f(x) for x in a['own_position'])} (uniform over the keys it sees: {f(a['uniform'], 4)}); "
                    f"that token is its most attended key for {' / '.join(f(x) for x in a['own_is_top'])} of the queries"
                    + (f"; the learned locality bias ended at {' / '.join(f(x, 2) for x in a['locality_bias'])} (mean over heads)"
                       if "locality_bias" in a else "") + "."]
        out.append("")
    return out[:-1]


def fig6(r, name="fig6.json", intro=""):
    steps = len(next(v["train_reward"] for k, v in r["runs"].items() if k.startswith("rsft/")))
    out = [f"### RSFT vs SFT on held-out data, Fig. 6: `{r['command']} --seeds "
           f"{','.join(sorted({k.split('seed')[1] for k in r['runs']}))}` (`results/{name}`, `results/{name.replace('.json', '.png')}`)",
           intro + f"From each seed's default run, its SFT checkpoint trained {steps} more steps three ways: RSFT (Eq. 5, the dynamic reward), "
           "SFT only, and RSFT with the reward's imagined changes found against x_t's own reconstruction (`--reward "
           "dynamic_decoded`, not in the paper); the held-out dynamic reward of greedy subgoals (128 transitions over all 20 "
           "tasks) is probed 9 times along the way (the decoded-reference reward too, for runs trained since it exists). "
           f"Closed loop: {r['eval_episodes']} test episodes per task, the run's multimodal policy.", "",
           header("run", "from", "held-out reward, start -> end", "best probe", "decoded-reference reward", "held-out plan exact",
                  "subgoal PSNR", *FAMILIES, "SR")]
    for k, v in sorted(r["runs"].items(), key=lambda kv: kv[0].split("/")[::-1]):
        c = [x["dynamic"] for _, x in v["heldout_curve"]]
        d = [x.get("dynamic_decoded") for _, x in v["heldout_curve"]]
        out.append(row(k, f"`{v['from']}`", f"{c[0]:.3f} -> {c[-1]:.3f}", f"{max(c):.3f}",
                       f"{d[0]:.3f} -> {d[-1]:.3f}" if d[0] is not None else "-", f(v["plan_exact"]),
                       f(v["subgoal_psnr"], 2), *[f(v["sr_family"][x], 2) for x in FAMILIES], f(v["sr_mean"])))
    for kind in ("rsft", "sft", "rsft_decoded"):
        vs = [v for k, v in r["runs"].items() if k.split("/")[0] == kind]
        if len(vs) > 1:
            mean = lambda get: pm([get(v) for v in vs])
            end = mean(lambda v: v["heldout_curve"][-1][1]["dynamic"])
            out.append(row(f"{kind}, mean +- std over {len(vs)} seeds", "", f"-> {end}", "", "", mean(lambda v: v["plan_exact"]),
                           mean(lambda v: v["subgoal_psnr"]), *[""] * len(FAMILIES), mean(lambda v: v["sr_mean"])))
    return out


def subgoal_regions(r, name="subgoal_regions.json"):
    keys = ("reward", "psnr", "label_regions", "gen_regions", "matched_regions", "matched_iou", "every_real_change_matched",
            "more_changes_than_real", "no_change_imagined")
    out = [f"### Algorithm 1's parts of the subgoals: `{r['command']}` (`results/{name}`)",
           "Greedy subgoals on 256 held-out demo states (all 20 tasks): mean dynamic reward and PSNR, the change regions of the "
           "real step (label) and of the imagined one (gen), the Hungarian matches and their IoU, how often every real change "
           "is matched, how often the subgoal shows more changes than the real step, or none. `copy x_t`: the subgoal is x_t "
           "itself; `true next tokens`: the real next frame through the run's tokenizer; `vs decoded x t`: the imagined changes "
           "found against x_t's own reconstruction (`dynamic_reward(..., x_t_gen=)`, not in the paper) instead of x_t.", "", header("run", "subgoal", *keys)]
    for run, v in r["runs"].items():
        names = [n for n in ("subgoals", "copy_x_t", "true_next_tokens", "subgoals_vs_decoded_x_t",
                             "true_next_tokens_vs_decoded_x_t") if n in v]
        for k, name in enumerate(names):
            out.append(row(run if k == 0 else "", name.replace("_", " "), *[f(v[name][x], 2) for x in keys]))
    return out


def ar_exposure(r):
    out = [f"### Does EVLP-AR's own image prefix mislead it? `{r['command']}` (`results/ar_exposure.json`)",
           "Greedy image tokens on held-out demo states (all 20 tasks), free-running (`plan()`: AR after its own previous "
           "positions) and teacher-forced (the SFT forward with the true words and, for AR, the true previous positions; the "
           "one-pass queries never see the targets). PSNR of the decoded subgoal against the real next frame; `positions "
           "right`: planner positions whose every sub-id matches the true next tokens, overall and by quarter of the raster "
           "order; for AR, a position's accuracy after a wrong and after a right previous one. `words right`: only the "
           "states whose greedy words are exactly the oracle's.", "",
           header("run", "states", "way", "PSNR", "positions right", "by quarter", "after wrong / right")]
    cells = lambda x: (f(x["psnr"], 2), f(x["position_acc"]), " / ".join(f(q, 2) for q in x["position_acc_by_quarter"]),
                       f"{f(x['acc_after_wrong'])} / {f(x['acc_after_right'])}" if "acc_after_wrong" in x else "-")
    for run, v in r["runs"].items():
        for rows in ("all", "words_right"):
            n = v["heldout_transitions"] if rows == "all" else f"{v['words_right_share']:.2f} of them"
            out += [row(run, n, way.replace("_", "-"), *cells(x)) for way, x in v[rows].items()]
        out.append(row(run, v["heldout_transitions"], "copy x_t", *cells(v["copy_x_t"])))
    return out


def dec_steps(v):
    """A tokenizer variant's steps of the decoder alone (tok_dec_steps; 0 in rows stored before the field)."""
    return v.get("config", {}).get("tok_dec_steps", 0)


def tok_steps(v):
    """A tokenizer variant's training steps: the joint ones and those of the decoder alone."""
    return v["tok_steps"] + dec_steps(v)


def tokenizer_budget(r, title="Is the tokenizer's 30 dB a budget or a capacity limit?", file="tokenizer_budget.json",
                     intro=None):
    commands = commands_of(r)
    out = [f"### {title} {commands} (`results/{file}`)", intro or
           f"The LFQ tokenizer trained alone on runs/{r['run']}'s demos per variant, measured on all {r['heldout_frames']} "
           "held-out next frames (PSNR / SSIM) along its one cosine schedule (`curve`: PSNR at each probe); then Algorithm 1 "
           "with the true next frame through that tokenizer as the imagined frame (a perfect tokenizer: the real step's "
           "regions and a reward of ~1). `codes / patches`: codes used on the held-out frames / distinct 4 x 4 patches "
           "in them; `bound`: PSNR when every patch is replaced by the mean of the patches that share its code (what the "
           "encoder's code assignment allows a one-code decoder). `run`: the run's own tokenizer, not retrained.", "",
           header("variant", "steps", "PSNR", "SSIM", *FAMILIES, "codes / patches", "bound", "true-next reward",
                  "regions (real)", "curve PSNR", "s")]
    for name, v in r["variants"].items():
        fl, pb = v["reward_floor"], v.get("partition_bound")
        curve = " ".join(f"{m['psnr']:.1f}" for _, m in v.get("curve", []))
        out.append(row(name, f"{v['tok_steps']} + {dec_steps(v)}" if dec_steps(v) else v["tok_steps"], f(v["psnr"], 2), f(v["ssim"]), *[f(v["per_family"][x]["psnr"], 1) for x in FAMILIES],
                       f"{pb['codes_used']} / {pb['distinct_patches']}" if pb else "-", f(pb and pb["psnr"], 2),
                       f(fl["reward"], 2), f"{fl['gen_regions']:.2f} ({fl['label_regions']:.2f})", curve or "-", f(v.get("seconds"), 0)))
    lb = r.get("lookup_bound")
    if lb:   # the demos' own: what a code per patch allows with no learning
        out.append(row("lookup table, no learning", "-", f(lb["psnr"], 2), f(lb["ssim"]), *[f(lb["per_family"][x], 1) for x in FAMILIES],
                       f"{lb['table_patches']} / -", "-", "-", "-", "-", "-"))
        out += ["", f"`lookup table, no learning` (session 54, `lookup_bound`): every distinct 4 x 4 patch of the training "
                f"frames gets its own code ({lb['table_patches']:,} of the {lb['codebook']:,} a {lb['codebook'].bit_length() - 1}-bit token "
                f"names), and each held-out patch is coded as itself where the table has it ({lb['heldout_patches_seen']:.2%} of "
                f"them), else as its nearest table entry. PSNR is the per-frame mean as in every row (an identical frame counts "
                f"100 dB, and {lb['frames_exact']:.0%} of the held-out frames come out identical); median {lb['psnr_median']:.1f} dB, "
                f"{lb['psnr_pooled_mse']:.1f} dB from the pooled squared error. So the codebook and the patch size are not what "
                "holds the learned tokenizers under 30 dB: it is what the encoder learns to tell apart and the decoder learns to draw."]
    return out


def word_policy(r):
    out = [f"### Why does the word-only policy miss? `{r['command']}` (`results/word_policy.json`)",
           f"The low-level policy trained alone on runs/{r['run']}'s demos per variant (Config overrides; the same draws, "
           "the initialization of a fresh process at the run's seed), with the expert's own action words as input, probed 9 "
           "times along its one cosine schedule (`curve`: pick / place). Held-out single-step accuracy (`evlp.policy_metrics`: "
           "pick within 0.03, place within 0.05 of the expert's, 512 steps over all tasks) and place accuracy per family. "
           "First row: the run's multimodal policy, untrained further, with its subgoal image and with x_t in its place "
           "(the words alone).", "", header("variant", "steps", "pick", "place", *FAMILIES, "curve (pick / place)", "s")]
    for name, v in r["variants"].items():
        if "curve" not in v:
            for label, m in (("with the goal image", v["with_goal"]), ("words only (goal = x_t)", v["words_only"])):
                out.append(row(f"{name}: {label}", "-", f(m["pick_acc"]), f(m["place_acc"]),
                               *[f(m["place_acc_family"].get(x), 2) for x in FAMILIES], "-", "-"))
            continue
        curve = " ".join(f"{p:.2f}/{q:.2f}" for _, p, q in v["curve"])
        out.append(row(name, v["policy_steps"], f(v["pick_acc"]), f(v["place_acc"]),
                       *[f(v["place_acc_family"].get(x), 2) for x in FAMILIES], curve, f(v["seconds"], 0)))
    return out


LANGUAGE_POLICY = ("Table 1's language planner (w/o Gen) at session 27-54's default, reused whole from table1_lr1e3, against the same "
                   "planner (its three planner stages shared) with a word-only policy trained 3x as long (3,600 steps), and "
                   "table 1's EVLP RSFT planner with its multimodal policy trained as long (`evlp_policy_x3`); not in the "
                   "paper. The visual planner (its planner stages from table 1) and the end-to-end CLIPort at 3,600 policy steps "
                   "(`visual_policy_x3`, `end_to_end_x3`, session 31) ask whether table 1's order holds at the longer policy "
                   "budget; they have fewer seeds so far (resumable). Does a better word policy close the language planner's gap to EVLP (table 1: EVLP RSFT "
                   "0.145 +- 0.015), and does EVLP gain as much from the same budget? ")


def tokenizer_screen(r):
    return tokenizer_budget(r, "Which tokenizer loss setting separates more patches? A short screen:", "tokenizer_screen.json",
                            "The same measurements as the table above; most variants train for a fifth of the default's steps "
                            "to rank loss settings cheaply (`steps` says which); `run` is again the default run's own tokenizer.")


def tokenizer_stability(r):
    return tokenizer_budget(r, "Is entropy_temp = 0.1 stable at a longer schedule?", "tokenizer_stability.json",
                            "The same measurements as the table above, on " + r["machine"] + ", from that machine's own "
                            "default run (`run`): the screen's best setting again at 2,000 and 4,000 steps, each at the default "
                            "peak learning rate and at half of it.")


def tokenizer_capacity(r):
    return tokenizer_budget(r, "Is it the encoder's width? A capacity screen:", "tokenizer_capacity.json",
                            "The same measurements as the tables above, on " + r["machine"] + ", from that machine's own "
                            "default run (`run`): 400-step runs (a fifth of the default's) of the default tokenizer, of "
                            "wider encoders alone (`tok_enc_width`: the 1 x 1 encoder and so the planner's spatial encoder; "
                            "the decoder keeps 64 channels), and of the whole tokenizer twice as wide (`tok_width=128`).")


def tokenizer_weighting(r):
    return tokenizer_budget(r, "Does weighting the objects' pixels more help the thin ones?", "tokenizer_weighting.json",
                            "The same measurements, machine and run as the capacity screen: 400-step runs with the extra "
                            "reconstruction weight on non-background pixels (`fg_weight`, default 5: such a pixel weighs 6x) "
                            "at 1 and 20, and at 20 with the softer entropy temperature.")


def tokenizer_kernel(r):
    return tokenizer_budget(r, "Would an encoder that sees its neighbours separate more patches?", "tokenizer_kernel.json",
                            "The same measurements and machine as the capacity screen (session 44), on runs/" + r["run"] + "'s demos "
                            "(the default config at seed 0; its tokenizer, the `run` row, is session 27-54's main job's): 400-step runs of "
                            "the default tokenizer and of its encoder with 3 x 3 instead of 1 x 1 convolutions "
                            "(`tok_enc_kernel=3`: each token's bits then depend on the neighbouring patches too; the "
                            "planner's spatial encoder is this encoder), alone and with the softer entropy temperature. "
                            "`codes / patches` can exceed 1 here: one patch gets different codes in different surroundings. Reading: "
                            "the neighbours cost 3.8 dB at 400 steps, and 3.0 dB with the softer temperature (23.36 against "
                            "that temperature's 26.32 in the screen above), at every family: a patch's code no longer names the patch, "
                            "so the decoder sees more codes with less meaning each. The 1 x 1 default stays.")



def tokenizer_bits(r):
    return tokenizer_budget(r, "Do more bits per token separate the patches? A codebook screen:", "tokenizer_bits.json",
                            "The same measurements as the tables above, on " + r["machine"] + ", on runs/" + r["run"] + "'s "
                            "demos (the default config at seed 0; its tokenizer, the `run` row, is session 27-54's main job's, retrained "
                            "in session 52 to the same 27.46 dB): 400-step runs of the default 16-bit tokenizer and of 18 "
                            "(Open-MAGVIT2's), 24 and 32 bits per token (`tok_bits`; 18 bits with `head_bits=9`, the planner's "
                            "sub-id split), 24 bits with the softer entropy temperature, and at the default's 2,000 steps 24 and "
                            "32 bits, and 24 bits with the softer temperature. Reading: more bits do separate the patches (at "
                            "2,000 steps 4,711 and 5,713 codes for the 7,193 distinct held-out patches, against 2,585 at 16 "
                            "bits; the code assignment then allows 33.1 and 36.4 dB against 28.8), but the reconstruction "
                            "does not follow: 27.70 and 27.77 dB against 27.46, SSIM 0.947 / 0.946 against 0.948; at 400 steps "
                            "24.77-24.81 against 24.82. With the softer temperature 24 bits reach 29.63 dB (SSIM 0.963, bound "
                            "33.4), where 16 bits reached 29.58 (bound 29.5; tokenizer_screen.json, the same demos): the bound "
                            "was never what held the tokenizer under 30 dB, and the temperature's gain does not come from "
                            "separating more patches. What is left is the decoder's training (4,000 steps: 29.89 dB).")


def tokenizer_decoder(r):
    return tokenizer_budget(r, "Is it the decoder? A decoder screen:", "tokenizer_decoder.json",
                            "The same measurements, machine and run as the codebook screen (not in the paper): 400-step runs "
                            "of the default tokenizer (the screen's own reference, reproduced to the digit) and of decoders "
                            "that first read each token's bits through a 1 x 1 MLP (`tok_dec_hidden`: bits -> hidden -> GELU "
                            "-> 64 channels, then the default's ResBlocks), at 16 and at 24 bits; then the decoder trained "
                            "alone after the joint steps on the codes the encoder has settled on (`tok_dec_steps`, peak LR "
                            "`tok_dec_lr` 3e-3; the curve goes on past the joint steps): 1,500 such steps after the default's "
                            "2,000 at 16 and 24 bits, and the default's 2,000 steps split into 1,400 joint + 600 decoder "
                            "steps. Trained by this script a tokenizer starts from another initialization than the "
                            "pipeline's (its 2,000 joint steps: 27.9 dB at 16 bits, the curves' 2000 column; the run's own: "
                            "27.46). Reading: the wider first layer moves PSNR by +0.39 dB at width 256 and -0.04 at 512 "
                            "(25.21 / 24.78 against 24.82 at 400 steps; at 24 bits 25.16 against 24.77): not its capacity. "
                            "Training the decoder alone is what moves it: +1.5 dB after 2,000 joint steps (27.9 -> 29.43, "
                            "SSIM 0.963, 29.12 the bound; at 24 bits 27.7 -> 29.33), and in the default's own budget 1,400 + "
                            "600 steps reach 29.01 dB (SSIM 0.960) in 401 s, where 2,000 joint steps take ~440 s. In the joint "
                            "steps the codes move under the decoder, so it underfits: with them fixed it learns the patches "
                            "(past the one-code bound: it also reads the neighbours' codes). Still under 30 dB, and bowls and "
                            "letters lowest (25.5-27.7).")


def tokenizer_batch(r):
    return tokenizer_budget(r, "Does the tokenizer need 64 frames a step? A batch screen:", "tokenizer_batch.json",
                            "The same measurements, machine and run as the decoder screen (session 53, not in the paper): the "
                            "default tokenizer's 2,000 steps at 16, 32 and 64 frames per step (`tok_batch`; 64 is the default "
                            "and reproduces the decoder screen's 2,000-step probe, 27.92 dB), from the script's one "
                            "initialization, the same draws but fewer frames each. The tokenizer stage is a quarter of the "
                            "default pipeline's FLOPs (results/profile_flops.json: 33.7 of 138.3 TFLOP), in proportion to "
                            "the batch. Reading: " + TOK_BATCH_READING)


def semantic_steps(r):
    out = [f"### Does a stuck SigLIP stand-in learn later? `{r['command']}` (`results/semantic_steps.json`)",
           "The semantic encoder trained alone on the default run's demos from the pipeline's initialization at that seed, "
           "held-out caption top-1 among 64 random captions (and among 64 of the frame's own task) probed 9 times along "
           "its one cosine schedule.", "", header("seed / steps", "top-1", "own-task top-1", "curve (step: top-1)", "s")]
    for k, v in r["runs"].items():
        out.append(row(k, f(v["retrieval_top1"]), f(v["retrieval_top1_same_task"]),
                       " ".join(f"{s}: {m['retrieval_top1']:.2f}" for s, m in v["curve"]), f(v["seconds"], 0)))
    return out


def semantic_schedule(r):
    out = [f"### Which schedule makes the SigLIP stand-in learn at every seed? `{r['command']}` (`results/semantic_schedule.json`)",
           "The semantic encoder trained alone on the default run's demos from the pipeline's initialization at each seed "
           "(800 steps, batch 64), held-out caption top-1 among 64 random captions and among 64 of the frame's own task. "
           f"`base` is the schedule until session 23, `warm10` the default since. On the {cpu(r['machine'])} machine.", "",
           header("schedule", "peak LR", "warmup", *[f"seed {s}" for s in sorted({v['seed'] for v in r['runs'].values()})],
                  "min", "mean", "own-task mean")]
    for variant in dict.fromkeys(v["variant"] for v in r["runs"].values()):
        rs = sorted((v for v in r["runs"].values() if v["variant"] == variant), key=lambda v: v["seed"])
        top = [v["retrieval_top1"] for v in rs]
        out.append(row(variant, rs[0]["overrides"]["sem_lr"], rs[0]["overrides"]["sem_warmup"], *map(f, top),
                       f(min(top)), f(statistics.mean(top)), f(statistics.mean(v["retrieval_top1_same_task"] for v in rs))))
    return out


def semantic_swap(r):
    out = [f"### Does the semantic encoder read letters? `{r['command']}` (`results/semantic_swap.json`)",
           "Each run's frozen semantic encoder on held-out frames: caption top-1 among 64 random captions and among 64 of the "
           "frame's own task; how often the frame's caption scores above the same caption with one letter word swapped "
           "(captions without tiles: one colour word; chance 0.5); a linear probe of its features for a tile's letter "
           "(26-way) and colour (experiments/letter_probe.py's probe). `vision_s1_pretrain_x3` and `ablations_s2_A_full` "
           "hold the default's semantic encoders at seeds 1 and 2.", "",
           header("run", "hard negatives", "top-1", "own-task top-1", "letter swap rejected", "colour swap rejected",
                  "probe letter", "probe colour")]
    for run, v in r["runs"].items():
        out.append(row(f"{run} ({cpu(v['machine'])})", v["sem_hard_negatives"], f(v["retrieval_top1"]),
                       f(v["retrieval_top1_same_task"]), f(v["swap_letter_rejected"]), f(v["swap_colour_rejected"]),
                       f(v["probe_letter"]), f(v["probe_colour"])))
    return out


def swap(r, name="swap_policy.json"):
    out = [f"### Planner vs policy: `{r['command']}` (`results/{name}`)",
           "The two cross pairs of two runs' planners and policies, in the same closed loop "
           f"({r['episodes']} test episodes per task):", "", header("pair", "planner", "policy", *FAMILIES, "SR", "LA valid")]
    for k, v in r["pairs"].items():
        out.append(row(k, f"`{v['planner']}`", f"`{v['policy']}`", *[f(v["sr_family"][x], 2) for x in FAMILIES],
                       f(v["sr_mean"]), f(v["valid"])))
    return out


def compressibility(r, name="compressibility.json", intro=""):
    seeds = sorted({k.split("/seed")[1] for k in r["runs"] if "/seed" in k})   # files before session 35: one run, no seeds
    command = r["command"] + (f" --seeds {','.join(seeds)}" if seeds else "")
    out = [f"### Compressibility, App. B.1: `{command}` (`results/{name}`)", *([intro] if intro else []), "",
           header("reward", *(["from"] if seeds else []), "held-out JPEG kB start -> end", "held-out dynamic reward start -> end",
                  "closed-loop SR")]
    order = lambda k: (k.split("/seed")[1] if "/seed" in k else "", ("dynamic", "compress", "incompress").index(k.split("/")[0]))
    for k in sorted(r["runs"], key=order):
        v, c = r["runs"][k], r["runs"][k]["heldout_curve"]
        out.append(row(k, *([f"`{v['from']}`"] if seeds else []), f"{c[0][1]['jpeg_kb']:.3f} -> {c[-1][1]['jpeg_kb']:.3f}",
                       f"{c[0][1]['dynamic']:.3f} -> {c[-1][1]['dynamic']:.3f}", f(v.get("sr_mean"))))
    for reward in ("dynamic", "compress", "incompress") if len(seeds) > 1 else ():
        vs = [v for k, v in r["runs"].items() if k.split("/")[0] == reward]
        end = lambda x: pm([v["heldout_curve"][-1][1][x] for v in vs])
        out.append(row(f"{reward}, mean +- std over {len(vs)} seeds", "", f"-> {end('jpeg_kb')}", f"-> {end('dynamic')}",
                       pm([v["sr_mean"] for v in vs])))
    return out


RL_OBJECTIVE = ("Each RSFT run of Fig. 6 (400 last-stage steps, `fig6_s<seed>_rsft`), of the 3x screen (1200, "
                "`rsft1200_s<seed>`) and with a heavier RL term (lambda 4 or 16 in Eq. 5: `python evlp.py --name "
                "rlw4_s<seed> --seed <seed> --rl_weight 4`, from the default run's stages up to SFT and its policy, "
                "copied into `runs/<name>/`) against its SFT-only control, and the SFT checkpoint both start from, scored on all "
                "held-out transitions and as many training ones (spread over the 20 tasks) with the dynamic reward it trains "
                "on. `teacher`: the image logits given the true action words, as Eq. 4 samples them in training; `own`: "
                "after the planner's own greedy words (`plan()`, as in closed loop); `sampled`: mean over K = 8 samples; "
                "`greedy`: the argmax image (own greedy is Fig. 6's y-axis). Cells: start / SFT only / RSFT (RSFT - SFT, "
                "paired per transition, +- its standard error); every planner sees the same random numbers.")


def rl_objective(r):
    ways, pairs = r["ways"], r["pairs"].values()
    cell = lambda v, s, w: (f"{v['start'][s][w]['mean']:.3f} / {v['sft'][s][w]['mean']:.3f} / {v['rsft'][s][w]['mean']:.3f} "
                            f"({v['rsft'][s][w]['diff']:+.3f} +- {v['rsft'][s][w]['diff_se']:.3f})")
    commands = commands_of(r)
    out = [f"### Does RSFT raise the reward it trains on? {commands} (`results/rl_objective.json`)",
           f"{RL_OBJECTIVE} Measured on {r['machine']}.", "", header("RSFT run", "control", "split", *ways)]
    for run, v in r["pairs"].items():
        out += [row(f"`{run}`", f"`{v['control']}`", s, *[cell(v, s, w) for w in ways]) for s in ("heldout", "train")]
    last_stage = lambda v: (v["last_steps"], v.get("rl_weight", 1.0))   # rows before rl_weight was recorded: lambda 1
    groups = {key: [v for v in pairs if last_stage(v) == key] for key in sorted(set(map(last_stage, pairs)))}
    for (steps, weight), vs in groups.items():
        out += [row(f"{steps} steps, lambda {weight:g}: RSFT - SFT over {len(vs)} seed{'s' * (len(vs) > 1)}", "", s,
                    *[pm([v["rsft"][s][w]["diff"] for v in vs]) for w in ways]) for s in ("heldout", "train")]
    if all("entropy" in v["rsft"]["heldout"] for v in pairs):
        out += ["", "The image head given the true words: mean entropy per sub-id (nats; 8-bit sub-ids, at most 5.545) and the "
                "share of the greedy image's sub-ids that moved from the SFT checkpoint's; after the planner's own words, the "
                "share of the greedy image's sub-ids that differ from x_t's (how much it imagines changing; the true next "
                "frame's share beside it):", "",
                header("RSFT run", "split", "entropy start / SFT / RSFT", "moved from start: SFT / RSFT", "RSFT differs from SFT",
                       "own greedy changed vs x_t: start / SFT / RSFT (true)")]
        for run, v in r["pairs"].items():
            out += [row(f"`{run}`", s, " / ".join(f(v[k][s]["entropy"]) for k in ("start", "sft", "rsft")),
                        f"{f(v['sft'][s]['argmax_moved'])} / {f(v['rsft'][s]['argmax_moved'])}",
                        f(v["rsft"][s]["argmax_differs_from_sft"]),
                        " / ".join(f(v[k][s].get("changed")) for k in ("start", "sft", "rsft"))
                        + f" ({f(v.get('true_changed', {}).get(s))})") for s in ("heldout", "train")]
    if all("diff_family" in v["rsft"]["heldout"][ways[0]] for v in pairs):
        fams = list(pairs)[0]["rsft"]["heldout"][ways[0]]["diff_family"]
        out += ["", "Held-out RSFT - SFT per family (mean +- std over seeds):", "", header("last stage", "way", *fams)]
        for (steps, weight), vs in groups.items():
            out += [row(f"{steps} steps, lambda {weight:g}", w, *[pm([v["rsft"]["heldout"][w]["diff_family"][f] for v in vs])
                                                               for f in fams]) for w in ("teacher_sampled", "own_greedy")]
            if all("changed_family" in v["rsft"]["heldout"] for v in vs):
                out.append(row(f"{steps} steps, lambda {weight:g}", "own greedy changed vs x_t",
                               *[pm([v["rsft"]["heldout"]["changed_family"][f] - v["sft"]["heldout"]["changed_family"][f]
                                     for v in vs]) for f in fams]))
    if all("diff_by_start_quartile" in v["rsft"]["heldout"][ways[0]] for v in pairs):
        out += ["", "RSFT - SFT by quartile of each transition's reward at the shared SFT start, in the same way (Q1: the "
                "quarter the start did worst on; binned on the start so that the control's own per-row luck stays out of "
                "the bins; mean +- std over seeds):", "", header("last stage", "split", "way", "Q1", "Q2", "Q3", "Q4")]
        for (steps, weight), vs in groups.items():
            out += [row(f"{steps} steps, lambda {weight:g}", s, w, *[pm([v["rsft"][s][w]["diff_by_start_quartile"][q]
                                                                        for v in vs]) for q in range(4)])
                    for s in ("heldout", "train") for w in ("teacher_greedy", "own_greedy")]
    if all("diff_by_words" in v["rsft"]["heldout"][ways[0]] for v in pairs):
        verdicts = ("both_right", "both_wrong")
        out += ["", "RSFT - SFT on the transitions where both planners' own greedy words are right, and where both are "
                "wrong (given the true words, `teacher`, or after their own, `own`; the rest, where they disagree, left "
                "out; share of the transitions in brackets; mean +- std over seeds):", "",
                header("last stage", "split", "way", *(v.replace("_", " ") for v in verdicts))]
        for (steps, weight), vs in groups.items():
            out += [row(f"{steps} steps, lambda {weight:g}", s, w, *[
                f"{pm([v['rsft'][s][w]['diff_by_words'][k] for v in vs])} ({f(statistics.mean(v['words_verdict'][s][k] for v in vs))})"
                for k in verdicts]) for s in ("heldout", "train") for w in ("teacher_greedy", "own_greedy")]
    return out


def last_stage_lr():
    runs = {n: load(f"pipeline_{n}.json") for n in ("default_amd", "lastlr_rsft", "lastlr_sftmore")}
    if any(r is None for r in runs.values()):
        return []
    sft = runs["default_amd"]["stages"]["planner_sft"]
    out = ["### The last planner stage's learning rate (`results/pipeline_{default_amd,lastlr_rsft,lastlr_sftmore}.json`)",
           "The lastlr runs start from session 3's `runs/default` (`default_amd`: `python evlp.py` on the AMD EPYC machine) "
           "stages up to SFT and its policy (copied into `runs/<name>/`), then "
           "`python evlp.py --name lastlr_rsft --last_lr 2e-4` and `python evlp.py --name lastlr_sftmore --last_lr 2e-4 --rl false`. "
           f"Held-out plan exact of the shared SFT checkpoint: {f(sft['plan_exact'])}.", "",
           header("run", "last stage", "peak LR", "held-out plan exact", "held-out subgoal reward", "closed-loop SR", "LA valid")]
    for n, r in runs.items():
        c, st = r["config"], r["stages"]
        last = "planner_rsft" if "planner_rsft" in st else "planner_sft_more"
        out.append(row(n, last.replace("planner_", ""), c.get("last_lr") or c["lr"], f(st[last]["plan_exact"]),
                       f(st[last]["subgoal_reward"]), f(r["eval"]["sr_mean"]), f(r["eval"]["valid"])))
    return out


LR1E3_RUNS = ("lr1e3_amd25", "lr1e3_s1_amd26", "lr1e3_s2_amd26")   # session 27-54's default at seeds 0-2: the pairs' reference
DEFAULT_RUNS = LR1E3_RUNS + ("ablations_lr1e3_s3_A_full", "ablations_lr1e3_s4_A_full")   # session 27-54's default, seeds 0-4
LR_PAIRS = (("default_amd24", "lr1e3_amd25"), ("default_s1_amd26", "lr1e3_s1_amd26"), ("default_s2_amd26", "lr1e3_s2_amd26"))
ET_PAIRS = tuple(zip(LR1E3_RUNS, ("et01_amd27", "et01_s1_amd28", "et01_s2_amd28")))
TOKDEC_PAIRS = tuple(zip(LR1E3_RUNS, ("tokdec_amd52", "tokdec_s1_amd53", "tokdec_s2_amd53")))
TOKB16_PAIRS = tuple(zip(LR1E3_RUNS, ("tokb16_amd53", "tokb16_s1_amd53", "tokb16_s2_amd54")))
SFT5200_PAIRS = tuple(zip(LR1E3_RUNS, ("tokb16_sft5200_amd54", "tokb16_sft5200_s1_amd54", "tokb16_sft5200_s2_amd54")))
SFTSTEPS_PAIRS = tuple((a, b) for (_, a), (_, b) in zip(TOKB16_PAIRS, SFT5200_PAIRS))   # the same tokenizer, SFT 3,600 vs 5,200
TODAY_RUNS = ("default", *(b for _, b in SFT5200_PAIRS[1:]), "default_s3_amd55", "default_s4_amd55")   # seeds 0-4
TODAY_PAIRS = tuple(zip(DEFAULT_RUNS, TODAY_RUNS))
TODAY_SFT_PAIRS = tuple((f"default_sft{'' if s == 0 else f'_s{s}'}_amd55", n) for s, n in enumerate(TODAY_RUNS))
TODAY_SFT = ("Today's default (EVLP RSFT: 5,200 SFT steps, then 400 of RSFT) against its SFT-only control (`--rl false`: "
             "400 more SFT steps instead, table 3's F), seed for seed on the AMD EPYC @ 2445 MHz, session 55. Each control "
             "starts from its seed's default run (the five runs of the section above): its demos, tokenizer, semantic "
             "encoder, pretrained and SFT planner and its policy copied into the run directory, then `python evlp.py "
             "--name default_sft_sS_amd55 --seed S --rl false` trains the last stage alone (seed 0: "
             "`default_sft_amd55`), so only that stage differs. Session 27-54's pair at five seeds: +0.001 +- 0.006 "
             "(\"EVLP RSFT vs SFT at five seeds\" below). With 1,600 more SFT steps before it the RL term is as "
             "invisible: RSFT is ahead at one seed of five (one tie), its words after the last stage better at three "
             "(plan exact), its held-out subgoals within 0.08 dB at each. ")
TODAY_SEEDS = ("Today's default (`tok_batch` 16, 5,200 SFT steps) against session 27-54's (64 frames, 3,600 SFT steps), "
               "seed for seed on the AMD EPYC @ 2445 MHz: the main job and session 54's tokb16_sft5200 runs at seeds 1 and "
               "2 (RESULTS.md, \"The quarter batch's time given to SFT\"), and `python evlp.py --name default_sS_amd55 "
               "--seed S` for S = 3, 4 (session 55, from scratch, one after the other with nothing else running); "
               "session 27-54's rows are the README's five-seed runs (the LR table's lr1e3 runs and the ablation table's "
               "A_full at seeds 3 and 4). The three runs from scratch took 1,721 / 1,767 / 1,849 s (seeds 0, 3, 4; seeds 1 "
               "and 2 reused earlier stages, so their seconds are not the pipeline's). SR is higher at every seed, and so "
               "are the closed-loop subgoals (23.04-23.25 dB against 22.52-22.94) and exact words (0.207-0.265 against "
               "0.176-0.232); by family stacking gains at every seed (0.52 against 0.39 in the mean), the letter "
               "families stay at 0.01-0.11. The tokenizer is not what moved: at 16 frames it is below 64's at seeds "
               "1, 2 and 4 (27.17 against 28.07 dB at seed 4) and SR still gains there. ")
LR_SEEDS = ("`python evlp.py --name default_sS_amd26 --seed S` and `python evlp.py --name lr1e3_sS_amd26 --seed S --lr 1e-3` "
            "for S = 1, 2 (each 1e-3 run on its 2e-3 partner's demos, tokenizer and semantic encoder, copied into its run "
            "directory, as lr1e3_amd25 used default_amd24's at seed 0), all on the AMD EPYC. Those runs' "
            "stage seconds are not a measurement: they were paused while other commands ran. The 2e-3 runs trained at "
            "the default of their day; since session 27 (this table's third pair) the default is 1e-3, so at later "
            "commits their commands need `--lr 2e-3`.")
REG_PAIRS = tuple(zip(LR1E3_RUNS, [f"regsem_s{s}" for s in range(3)]))
REG_SEEDS = ("Session 27-54's default (the lr1e3 runs of the LR table above) against `--sem_region_weight 1`, seed for seed on the AMD: "
             "`python evlp.py --name regsem_sS --seed S --sem_region_weight 1` for S = 0, 1, 2 (session 32), each with its "
             "partner's tokenizer copied into its run directory (the same config and seed; the demos collected again, "
             "bit for bit the partner's plus the objects' names and centres). Only the semantic encoder, and through it "
             "the planner's frozen features, differs. Stage seconds are not a measurement (another job was paused beside them).")
ET_SEEDS = ("Session 27-54's default (the lr1e3 runs of the section above) against `--entropy_temp 0.1`, seed for seed on the AMD: "
            "`python evlp.py --name et01_sS_amd28 --seed S --entropy_temp 0.1` for S = 1, 2 (session 28, on its partner's "
            "demos and semantic encoder, copied: neither depends on the tokenizer) and et01_amd27 at seed 0 (section above). "
            "Each trains its own tokenizer, and through it the spatial encoder's start and the planner's image targets "
            "differ. Stage seconds are not a measurement (runs were paused while other commands ran).")


PGEN_PAIRS = tuple(zip(LR1E3_RUNS, [f"pgen_s{s}" for s in range(3)]))
PGEN_SEEDS = ("Not in the paper. Session 27-54's default (the lr1e3 runs of the LR table above, whose every stage and SR "
              "ablations_lr1e3_s<seed>_A_full repeats) against `--policy_goal generated`, seed for seed: `python evlp.py "
              "--name pgen_sS --seed S --policy_goal generated` for S = 0, 1, 2 (session 41), each started from "
              "ablations_lr1e3_sS_A_full's demos, tokenizer, semantic encoder and planner stages (copied into its run "
              "directory, `tables._share`), so only the policy differs: it trains on the planner's greedy subgoal for "
              "each training transition, given the demo's own words, in place of the true next frame (the same "
              "initialization, batches and goal dropout). Generating the 13,551 subgoals took 91 s at seed 0 (the `subgoals` timer). ")
PGEN_READING = ("Reading: SR rises at every seed, by +0.008 +- 0.003 (0.125 / 0.149 / 0.161 -> 0.132 / 0.153 / 0.173), "
                "most in stacking (0.39 / 0.43 / 0.45 -> 0.43 / 0.46 / 0.51); the letter families stay where they were. "
                "The policy's held-out accuracy given the true next frame falls (pick 0.998-1.000 -> 0.908-0.943, place "
                "0.984-0.994 -> 0.871-0.912): it now reads images like its planner's. How it gains is in 'Each step again' "
                "below: not by executing right words better. The default keeps App. E's true frames.")
PMIX_PAIRS = tuple(zip(DEFAULT_RUNS, [f"pmix_s{s}" for s in range(5)]))
PMIX_SEEDS = ("Not in the paper. As the section above, with `--policy_goal mixed`: `python evlp.py --name pmix_sS --seed S "
              "--policy_goal mixed` for S = 0, 1, 2 (session 42) and 3, 4 (session 43, against the default runs of those seeds, "
              "`ablations_lr1e3_sS_A_full`, trained in that session), from the same copied stages, so only the policy differs: "
              "a coin per training row (its own seeded generator, so the policy's initialization and batches stay those of "
              "pgen_sS) gives it the planner's subgoal or the true next frame, half and half; goal dropout on top as always. ")
PMIX_READING = ("Reading: SR rises at every one of the five seeds against the default, +0.012 +- 0.004 (0.125 / 0.149 / "
                "0.161 / 0.119 / 0.116 -> 0.133 / 0.161 / 0.179 / 0.126 / 0.132; the standard error of the mean gain "
                "0.002), and at seeds 0-2 against the policy trained on subgoals alone (0.132 / 0.153 / 0.173, the section "
                "above) by +0.001 / +0.008 / +0.006, while its held-out accuracy given true frames stays near the "
                "default's (pick 0.963-0.984, place 0.949-0.967, against 0.908-0.943 / 0.871-0.912 on subgoals alone). "
                "The gains are in stacking and matching; the letter families stay where they were. Each seed's gain is "
                "about one binomial standard error (~0.012), but all five point the same way (seeds 3-4 were run after "
                "the first three had suggested it): a small, real gain on the execution side. The default keeps App. "
                "E's true frames.")
POLICY_VARIANTS = (   # (label, goals, policy steps, per-seed source): the same three planners, only the policy differs
    ("default (App. E)", "true", 1200, [f"pipeline_{r}" for r in LR1E3_RUNS]),
    ("3x the steps", "true", 3600, [f"language_policy:evlp_policy_x3/seed{s}" for s in range(3)]),
    ("subgoals", "generated", 1200, [f"pipeline_pgen_s{s}" for s in range(3)]),
    ("half and half", "mixed", 1200, [f"pipeline_pmix_s{s}" for s in range(3)]),
    ("half and half, 3x the steps", "mixed", 3600, [f"pipeline_pmix3x_s{s}" for s in range(3)]))
POLICY_VARIANTS_READING = (
    "Reading: every variant beats App. E's policy at every seed, on average by one to two binomial standard errors "
    "(~0.012 per seed); "
    "3x the steps and the half-and-half goals gain alike (+0.013), and together +0.023 +- 0.013 (0.153 / 0.154 / 0.198: "
    "seed 2's stacking 0.61 against 0.45, seed 1 below the half-and-half policy at 1,200 steps), so the two add up only "
    "in part and unevenly. The execution side is worth ~0.01-0.03 of SR here; the words (the planner's, the same in "
    "every row) bound the rest, and the letter families stay at 0.00-0.13 in every row.")


def policy_variants():
    """The low-level policy's variants on the same planners (seed for seed): closed-loop SR and held-out pick / place."""
    rows, base = [], None
    for label, goals, steps, sources in POLICY_VARIANTS:
        cells = []
        for src in sources:
            if src.startswith("language_policy:"):
                r = (load("language_policy.json") or {}).get("runs", {}).get(src.split(":", 1)[1])
                cells.append(r and (r["sr_mean"], r["policy"]["pick_acc"], r["policy"]["place_acc"]))
            else:
                r = load(src + ".json")
                p = r and r["stages"]["policy_multimodal"]
                cells.append(r and (r["eval"]["sr_mean"], p["pick_acc"], p["place_acc"]))
        if not all(cells):
            continue
        sr = [c[0] for c in cells]
        base = base or sr
        gain = [a - b for a, b in zip(sr, base)]
        rows.append(row(label, goals, steps, " / ".join(f(x) for x in sr), pm(sr),
                        f"{statistics.mean(gain):+.3f} +- {statistics.pstdev(gain):.3f}" if any(gain) else "-",
                        f"{min(c[1] for c in cells):.3f}-{max(c[1] for c in cells):.3f} / "
                        f"{min(c[2] for c in cells):.3f}-{max(c[2] for c in cells):.3f}"))
    if len(rows) < 2:
        return []
    return ["### The low-level policy's variants on the same planners (`results/pipeline_{lr1e3_*,pgen_s*,pmix_s*,"
            "pmix3x_s*}.json`, `results/language_policy.json`)",
            "Not in the paper beyond the first row. Session 27-54's default planners at seeds 0-2 (the lr1e3 runs, whose stages "
            "ablations_lr1e3_sS_A_full repeats and the other rows copy), each with its own multimodal policy: App. E's "
            "(true next frames, 1,200 steps), the same trained 3x as long (`python evlp.py language_policy`, "
            "evlp_policy_x3), on its planner's subgoals (`--policy_goal generated`), on a coin per row between the two "
            "(`--policy_goal mixed`), and that at 3x the steps (`python evlp.py --name pmix3x_sS --seed S --policy_goal "
            "mixed --policy_steps 3600`, session 42). Greedy closed loop, 50 test episodes per task; held-out pick / "
            "place given the true next frame (the range over seeds).", "",
            header("policy", "goals", "steps", "SR seeds 0 / 1 / 2", "SR", "paired vs default", "pick / place"),
            *rows, "", POLICY_VARIANTS_READING]


BUDGET_GROUPS = [("RSFT 400 steps (default)", ["ablations_lr1e3_s0_A_full"]), ("RSFT 1,200 steps", ["rsft1200_s0"])]
STEP_ERRORS_BUDGET = (
    "Reading (seed 0 only: the other seeds' rsft1200 runs are not on this machine): 3x the last planner stage raises SR "
    "0.125 -> 0.162 mostly through its words. Over all steps, exact words 0.172 -> 0.207 (stacking 0.41 -> 0.50, sort "
    "0.26 -> 0.35, matching 0.17 -> 0.22, the letter families 0.02-0.07 both); with exact words the generated subgoal "
    "raises progress about as often (0.590 -> 0.609; stacking 0.68 -> 0.75, matching 0.31 -> 0.23), and the policy given "
    "the tokenized true frame 0.85 -> 0.86. The default run's rows equal its rows in results/step_errors.json exactly "
    "(the study is deterministic).")
MASKGIT_GROUPS = [("one-pass, SFT only", [f"fig6_s{s}_sft" for s in range(3)]),
                  ("MaskGIT 8 passes", [f"maskgit8_s{s}" for s in range(3)])]
STEP_ERRORS_MASKGIT = (
    "Reading: MaskGIT's lower SR (0.097 +- 0.025 vs 0.143 +- 0.014, the MaskGIT sections) is its subgoal images. Its "
    "words are as good or better (closed-loop LA exact 0.211 / 0.204 / 0.230 vs 0.178 / 0.199 / 0.226; here more of its failed episodes' steps have exact words, "
    "0.19 vs 0.15, and words that would raise progress, 0.33 vs 0.28), and the policy given the true next frame executes "
    "both systems' exact words alike (0.84 / 0.86). With its own generated subgoal it raises progress at 0.35 of the "
    "exact-word steps against the one-pass head's 0.60 (sort 0.29 vs 0.68, stacking 0.55 vs 0.73, matching 0.14 vs 0.26), "
    "and its policy picks nothing in 0.32 of the failed episodes' steps (0.16). Closed-loop subgoal PSNR differs by only "
    "0.5-0.8 dB (21.74 / 22.31 / 22.45 vs 22.53 / 22.91 / 22.92): the images the multi-step decoder draws are wrong where the policy looks, the block to "
    "pick and where it goes, more than PSNR shows.")
RETRY_PGEN = (
    "With the policy trained on its planner's subgoals 40-49% of the failed episodes' steps move nothing (the default "
    "policy: 16-23%, 'Stuck on a step that moves nothing' above), and the retry rule gains at every seed, +0.013 +- 0.001 "
    "against +0.003 +- 0.003 with the default policy. The two options fit together: the policy leaves the table alone "
    "where the image shows it no move it can make, and the planner then samples other words. Together 0.144 / 0.167 / "
    "0.185 (0.166 +- 0.017) against the default's 0.125 / 0.149 / 0.161, paired +0.020 +- 0.003, as much as 3x the last "
    "planner stage gives (rsft1200, 0.166 +- 0.008) for 91-101 s of subgoal generation; the letter families stay at "
    "0.00-0.12. Sampling the policy's pick on such a step instead (`pick`, session 42) gains as much as sampling the "
    "words, +0.014 +- 0.006, and the two rules together +0.020 +- 0.000, the same at every seed: with both rules this "
    "system reaches 0.153 / 0.174 / 0.193 (0.173 +- 0.016), paired +0.028 +- 0.003 over the default (the default policy "
    "with both rules: +0.006 +- 0.001). None of this is in the paper, and the default keeps it all off.")
RETRY_PMIX = (
    "The policy trained on half true frames, half subgoals (the mixed-goal section above) also leaves the table alone "
    "where unsure (0.31-0.42 of the failed episodes' steps move nothing, against 0.16-0.23 for the default policy and "
    "0.40-0.49 on subgoals alone), and the rules gain less than with the subgoal-only policy: both together +0.012 +- "
    "0.004 over five seeds, up at each (0.147 / 0.169 / 0.189 / 0.145 / 0.141, 0.158 +- 0.018; seeds 3 and 4 added in "
    "session 44), against +0.020 there (three seeds). Paired over the default's greedy SR the mixed-goal policy with "
    "both rules gains +0.024 +- 0.003 at five seeds (+0.023 +- 0.004 at seeds 0-2) and the subgoal-only one +0.028 +- "
    "0.003 at three: the subgoal-only policy's extra no-ops are worth more to the rules than the mixed policy's better "
    "single-step accuracy is to greedy execution. The differences between these options are each within about one "
    "binomial standard error.")
STEP_ERRORS_PMIX = (
    "Reading, against the two sections above (the same planners): mixing does part of what training on subgoals was "
    "meant to do. Where the words are exact, the mixed-goal policy raises progress at 0.630 of the steps with its "
    "planner's subgoal (the default policy 0.589, the subgoal-only one 0.606) and at 0.79 with the tokenized true next "
    "frame (0.84 / 0.74): it executes the generated images best of the three and true frames nearly as well as the "
    "default. Of the failed episodes' steps it picks nothing in 0.26-0.39 (0.13-0.22 / 0.36-0.48) and an object the "
    "instruction does not name in 0.08-0.10 (0.12-0.14 / 0.06-0.08): between the two. The words are the same planners' "
    "(failed-episode steps with exact words 0.15 in all three), so they still bound SR.")
STEP_ERRORS_PGEN = (
    "Reading, against the section above (the same planners, words and episodes up to where the policies differ): the gain "
    "is not the one intended. Where the words are exact, the policy trained on its planner's subgoals raises progress at "
    "0.61 of the steps with the generated subgoal, against 0.59 for the default policy (the block families +0.02 to +0.05, "
    "spell 0.09 against 0.21), and at 0.74 with the true next frame (0.87). What changed is what it does when the image "
    "does not show it a move it can make: of the failed episodes' steps it picks nothing in 0.36-0.48 (the default "
    "0.13-0.22), so 0.41-0.51 move nothing (0.15-0.23), and it picks an object the instruction does not name in "
    "0.06-0.08 (0.12-0.14). A missed pick costs a step, a moved distractor the episode: trained on goals that often "
    "disagree with their labels, the policy leaves the table alone more often where it is unsure.")


FIVE_SEEDS = ("Session 43 added seeds 3 and 4 to the ablation table's A_full (session 27-54's default) and F_wo_rl (its SFT-only "
              "control, Eq. 5 without the RL term): `python evlp.py ablations_lr1e3 --seeds 3,4 --systems A_full,F_wo_rl "
              "--out results/ablations_lr1e3_s34.json`, both trained from scratch (F_wo_rl from A_full's stages up to SFT and "
              "its policy, as at seeds 0-2), then `python evlp.py --name ablations_lr1e3_sS_A_full --seed S`, which loads the "
              "finished run and writes its `results/pipeline_*.json`. Seeds 0-2 are `results/ablations_lr1e3.json` and the pipeline files of "
              "the LR table in RESULTS.md (the same runs). The demos and test episodes are the same at every seed; a seed "
              "changes every initialization and batch. SR over 1,000 test episodes (50 per task); its binomial standard "
              "error at these rates is ~0.011 per run.")


def ablation_runs_lr1e3():
    """The ablation table's runs at session 27-54's default, seeds 0-2 and 3-4 in one dict ("system/seedS" -> row), or None."""
    tables = [load("ablations_lr1e3.json"), load("ablations_lr1e3_s34.json")]
    return None if None in tables else {k: v for t in tables for k, v in t["runs"].items()}


def mean_std_se(xs, sign=""):
    """Per-seed values as mean +- std and the standard error of the mean."""
    return f"{statistics.mean(xs):{sign}.3f} +- {statistics.pstdev(xs):.3f} (s.e. {statistics.stdev(xs) / len(xs) ** 0.5:.3f})"


def five_seeds():
    """Session 27-54's default (EVLP RSFT) and its SFT-only control at seeds 0-4, seed for seed."""
    runs = ablation_runs_lr1e3()
    if runs is None:
        return []
    seeds = [s for s, n in enumerate(DEFAULT_RUNS)
             if f"A_full/seed{s}" in runs and f"F_wo_rl/seed{s}" in runs and load(f"pipeline_{n}.json")]
    if len(seeds) < 4:
        return []
    words = {4: "four", 5: "five"}.get(len(seeds), str(len(seeds)))
    out = [f"### EVLP RSFT vs SFT at {words} seeds (`results/ablations_lr1e3.json`, `results/ablations_lr1e3_s34.json`, "
           f"`results/pipeline_{{{','.join(DEFAULT_RUNS[s] for s in seeds)}}}.json`)",
           FIVE_SEEDS, "", header("seed", "tokenizer PSNR", "plan exact RSFT / SFT only", "oracle-actor SR RSFT / SFT only",
                                  "SR RSFT", "SR SFT only", "RSFT - SFT", *FAMILIES)]
    cols = {k: [] for k in ("rsft", "sft", "gain", "orsft", "osft")}
    fam = {x: [] for x in FAMILIES}
    for s in seeds:
        p, a, b = load(f"pipeline_{DEFAULT_RUNS[s]}.json"), runs[f"A_full/seed{s}"], runs[f"F_wo_rl/seed{s}"]
        assert abs(p["eval"]["sr_mean"] - a["sr_mean"]) < 1e-9, f"{DEFAULT_RUNS[s]} is not A_full/seed{s}"
        vals = {"rsft": a["sr_mean"], "sft": b["sr_mean"], "gain": a["sr_mean"] - b["sr_mean"],
                "orsft": a["oracle_actor"]["sr_mean"], "osft": b["oracle_actor"]["sr_mean"]}
        for k, v in vals.items():
            cols[k].append(v)
        for x in FAMILIES:
            fam[x].append(a["sr_family"][x])
        out.append(row(s, f(p["stages"]["tokenizer"]["psnr"], 2), f"{f(a['plan_exact'])} / {f(b['plan_exact'])}",
                       f"{f(vals['orsft'])} / {f(vals['osft'])}", f(vals["rsft"]), f(vals["sft"]), f"{vals['gain']:+.3f}",
                       *(f(a["sr_family"][x], 2) for x in FAMILIES)))
    out += ["", f"Over the {len(seeds)} seeds (mean +- std; s.e.: the standard error of the mean): EVLP RSFT "
            f"{mean_std_se(cols['rsft'])}, SFT only {mean_std_se(cols['sft'])}; paired RSFT - SFT {mean_std_se(cols['gain'], '+')}, higher at {sum(g > 0 for g in cols['gain'])} of {len(seeds)} seeds. With the oracle "
            f"actor: RSFT {mean_std_se(cols['orsft'])}, SFT only {mean_std_se(cols['osft'])}. EVLP RSFT per family: "
            + ", ".join(f"{x} {statistics.mean(v):.2f}" for x, v in fam.items()) + "."]
    return out


ABLATIONS_FIVE = ("Session 44 added seeds 3 and 4 of the FDM and IDM ablations (`python evlp.py ablations_lr1e3 --seeds 3,4 "
                  "--systems E_wo_fdm --out results/ablations_lr1e3_s34.json`, then the same with D_wo_idm), each from its "
                  "seed's A_full demos, tokenizer, semantic encoder and policy, with its own pretraining, SFT and RSFT, as at "
                  "seeds 0-2 (`results/ablations_lr1e3.json`). Each ablation against A_full (session 27-54's default, the five-seed "
                  "section above) seed for seed: SR, the paired difference, the words alone (oracle actor) and the closed-loop "
                  "subgoals' PSNR. Reading: without the FDM the words are the full model's and the imagined subgoals are "
                  "worse, and SR falls at every seed; without the IDM the words are a little worse and the subgoals a "
                  "little better, and SR is within the seeds' spread. Session 45 added RL only (`--systems G_rl_only`, 319-323 s "
                  "per seed: it shares A_full's pretraining and policy) the same way: with no SFT term it writes no right "
                  "words (plan exact 0.000, oracle actor 0.000 at every seed) and SR falls at every seed. Session 46 added w/o Se "
                  "and w/o En (`--systems C_wo_se`, then `B_wo_en`, 1,471-1,535 s per seed: their own pretraining, SFT and RSFT, "
                  "A_full's policy) the same way: without the semantic encoder the words are worse (oracle actor 0.070 vs "
                  "0.125) and the subgoals about as good, and SR falls at every seed, at seed 4 by most (0.040 vs 0.116; its "
                  "closed-loop subgoals' dynamic reward -1.96 against A_full's -0.86); "
                  "without the spatial encoder both are worse (oracle actor 0.020, subgoals 20.4 dB) and SR falls at every seed.")


def seeds_of(runs, system):
    """The seeds a system has in a {"system/seedS": row} dict, sorted."""
    return sorted(int(k.split("/seed")[1]) for k in runs if k.split("/")[0] == system)


def ablations_five_seeds():
    """Each ablation with at least four seeds in the two ablation files, paired seed for seed with A_full."""
    runs = ablation_runs_lr1e3()
    if runs is None:
        return []
    seeds = lambda k: [s for s in seeds_of(runs, k) if f"A_full/seed{s}" in runs]   # where k and A_full both finished
    systems = [k for k in sorted({k.split("/")[0] for k in runs}) if k not in ("A_full", "F_wo_rl") and len(seeds(k)) >= 4]
    if not systems:
        return []
    out = ["### The ablations with seeds 3 and 4 added (`results/ablations_lr1e3.json`, `results/ablations_lr1e3_s34.json`)",
           ABLATIONS_FIVE, "", header("system", "seeds", "SR per seed (A_full)", "SR", "paired - A_full", "below A at",
                                      "oracle-actor SR (A_full)", "subgoal PSNR (A_full)")]
    for k in systems:
        ss = seeds(k)
        a, b = [runs[f"A_full/seed{s}"] for s in ss], [runs[f"{k}/seed{s}"] for s in ss]
        gain = [y["sr_mean"] - x["sr_mean"] for x, y in zip(a, b)]
        mean = lambda rs, get: statistics.mean(get(r) for r in rs)
        out.append(row(k, ",".join(map(str, ss)), " / ".join(f"{y['sr_mean']:.3f} ({x['sr_mean']:.3f})" for x, y in zip(a, b)),
                       mean_std_se([y["sr_mean"] for y in b]), mean_std_se(gain, "+"), f"{sum(g < 0 for g in gain)} of {len(ss)}",
                       f"{mean(b, lambda r: r['oracle_actor']['sr_mean']):.3f} ({mean(a, lambda r: r['oracle_actor']['sr_mean']):.3f})",
                       f"{mean(b, lambda r: r['psnr']):.2f} ({mean(a, lambda r: r['psnr']):.2f})"))
    return out


TABLE1_FIVE = ("Session 45 trained seeds 3 and 4 of table 1's other systems (`python evlp.py table1_lr1e3 --seeds S --systems X "
               "--out results/table1_lr1e3_s34.json`, one system and seed per call), each from its seed's default run (the "
               "ablation table's A_full: the same config) as at seeds 0-2; EVLP RSFT and SFT at seeds 3 and 4 are the ablation "
               "table's A_full and F_wo_rl (their configs). SR per family and mean +- std over the seeds each system has; "
               "each system against EVLP RSFT seed for seed (paired difference, and at how many seeds it is below). Reading: "
               "every system but EVLP SFT is below EVLP RSFT at each seed; EVLP-AR's words are as good as EVLP's (oracle actor) and "
               "its subgoal images are not (19.5-19.6 dB at seeds 3-4 against EVLP RSFT's 22.5-22.7); the "
               "three lowest systems lie within 0.007 of each other and change places from seed to seed.")


TABLE1_TOKB16 = ("The paper's table 1 systems at today's default config (since session 55: the tokenizer on 16 frames a step "
                 "and 5,200 SFT steps; `TABLES[\"table1_tokb16\"]` in tables.py), seeds 0-1 in session 56 and seed 2 "
                 "in session 57 on the AMD EPYC @ 2445 MHz, seed 3 in sessions 63-65, seed 4 in session 66 (each call "
                 "alone on the machine). "
                 "Each seed's evlp_rsft and evlp_sft are the five-seed sections' runs reused whole (the table found finished "
                 "runs with their configs: default, tokb16_sft5200_sS_amd54 and their SFT-only controls "
                 "default_sft*_amd55; at seed 3 the ablation table's A_full and F_wo_rl, trained again in session 63 "
                 "from that seed's data, tokenizer and semantic encoder: their SR and PSNRs to every digit); the other "
                 "four systems start from evlp_rsft's demos, tokenizer, semantic encoder and, where the fields "
                 "match, its policy, and train the rest. Seed 3's other four (sessions 64-65) ran on the AVX-512 AMD "
                 "host (AMD EPYC @ 2596 MHz) in checkouts without evlp_rsft's run directory: evlp_ar and visual_planner "
                 "trained the first stages again (part of their seconds), language_planner and end_to_end started "
                 "from visual_planner's. Its kernels give other numbers from one seed (tokenizer 27.35 dB against "
                 "27.29 on the AVX2 host; end_to_end 0.036 against session 45's 0.044, where seeds 0-2 repeated bit "
                 "for bit), so seed 3's paired differences also hold a change of host: the next section reruns "
                 "evlp_rsft and evlp_sft at seed 3 there. Seed 4's six systems ran in one call (`--seeds 4`) on the "
                 "AVX-512 host, in a checkout without seed 4's A_full and F_wo_rl of the AVX2 host: evlp_rsft trained "
                 "every stage from scratch (1,566 s) and the other five started from it as at seeds 0-2; the section "
                 "\"Table 1's seeds 0, 1, 4 on both hosts\" sets its evlp_rsft and evlp_sft beside the AVX2 host's. "
                 "Seeds 0-3 ran one system and seed per call, seed after seed (`--seeds S --systems X`; resumable). "
                 "A row's seconds are the stages it trained itself; some of seed 0's ran beside the tests "
                 "(visual_planner/seed0's 2,524 s most). ")


ABLATIONS_TOKB16 = ("The paper's table 3 ablations at today's default config (`TABLES[\"ablations_tokb16\"]` in "
                    "tables.py: ablations_lr1e3's systems without its pins of `tok_batch` 64 and 3,600 SFT steps), "
                    "on the AMD EPYC @ 2445 MHz, sessions 57-62: seeds 0-4 of every system. A_full and F_wo_rl are "
                    "the five-seed sections' runs of each seed reused whole (the table finds finished runs by their "
                    "configs, directly or through table 1's copies: default and default_sft_amd55 at seed 0); the "
                    "others start from A_full's demos, tokenizer, semantic encoder and, where the fields match, its "
                    "pretraining and policy, and train the rest (1,105-1,598 s each; G_rl_only 204-252 s). Seed 4's "
                    "B-E (sessions 61-62, in a checkout without A_full's run directories) trained those stages again "
                    "themselves, bit for bit A_full's (held-out tokenizer PSNR 27.165132177580784 and semantic "
                    "retrieval 0.939 to every digit, policy pick / place 1.000 / 0.992), hence their 2,017-2,257 s. "
                    "One system and seed per call (`--seeds S --systems X`; resumable), each alone on the machine "
                    "(but for a 3-minute test as seed 3's w/o En ended and w/o Se began, and seed 4's w/o En "
                    "tokenizer stage, 273 s against 130-147, beside a test run). Reading: the groups of session "
                    "27-54's five seeds (below) hold. Without RL or the IDM SR stays within a run's noise of "
                    "A_full's (paired +0.002 and -0.005 over five seeds; w/o IDM is below at seeds 0-3, by "
                    "0.004-0.011, and above at seed 4 by 0.005, its subgoals a little better at seeds 0-2 and 4, "
                    "23.30 / 23.36 / 23.49 / 23.13 dB against 23.04 / 23.16 / 23.25 / 23.09, and not at seed 3, "
                    "23.09 against 23.16, its words with the oracle actor as good at seed 0 and worse at seeds 1-4, "
                    "0.137 / 0.156 / 0.130 / 0.156 against 0.178 / 0.189 / 0.145 / 0.170). Without the semantic "
                    "encoder (-0.038) it falls at each seed: its words are worse (oracle actor 0.104 / 0.102 / 0.105 "
                    "/ 0.085 / 0.091 against 0.172 / 0.178 / 0.189 / 0.145 / 0.170), its subgoals 0.18-0.32 dB lower "
                    "(22.84 / 22.97 / 23.07 / 22.84 / 22.77 dB). Without the FDM (-0.029) it falls at each seed too, "
                    "by 0.041-0.048 at seeds 0-2 and by 0.003 and 0.011 at seeds 3 and 4 (0.154 against 0.157, 0.145 "
                    "against 0.156): its words are about as good (oracle actor 0.158 / 0.185 / 0.153 / 0.162 / "
                    "0.191) and its subgoals worse (22.62 / 22.36 / 22.53 / 22.86 / 22.71 dB). Without the spatial "
                    "encoder it falls further (-0.073, below at each seed): its words (oracle actor 0.025 / 0.049 / "
                    "0.037 / 0.034 / 0.040) and its subgoals (20.87 / 21.09 / 20.89 / 21.06 / 20.86 dB) both worse. "
                    "RL only writes no right words (oracle actor 0.000 at each seed, SR 0.011 +- 0.008 over five "
                    "seeds); its imagined next states score 17.93 dB at seeds 0, 1 and 3 and at four of session "
                    "27-54's five seeds, equal to four digits, as one fixed image would (at seeds 2 and 4 others, "
                    "13.69 and 12.73 dB, as at session 27-54's seed 0, 12.58 dB), and its greedy subgoal is one "
                    "image for 16 different held-out inputs at each of seeds 0-3 and nearly one at seed 4 (14 "
                    "distinct, pixel std 0.033 against 0.091-0.106; `python evlp.py subgoal_spread`, RESULTS.md, run "
                    "on seeds 0-2, seed 4 and seed 3's RL only; every other system there imagines 16 different "
                    "ones): RL alone collapses to one image. Against session 27-54's rows every system but RL only "
                    "gains at each seed (+0.021 to +0.057 paired); w/o FDM's large gains at seeds 0, 3 and 4 (0.125 "
                    "against 0.047, 0.154 against 0.062, 0.145 against 0.059) and w/o Se's at seed 4 (0.139 against "
                    "0.040) are mostly those seeds' old low runs: at seeds 1 and 2 w/o FDM gains +0.009 and +0.022. ")


SUBGOAL_SPREAD = ("Each finished run of table 1 and the ablations at today's default whose planner imagines "
                  "subgoals, loaded (`evlp.load_run`) and asked for its greedy subgoal (`plan()`, as closed loop "
                  "plans: its own greedy words first where it writes words) for the same 16 held-out states spread "
                  "over the 20 tasks (`heldout_batch`). `distinct`: how many of the 16 sub-id grids differ; `pixel "
                  "std`: the decoded images' std across the 16 inputs, mean over pixels (one fixed image: 1 and "
                  "0.0000). Session 59, on runs trained in sessions 55-59; seed 4's C-E added in session 61, seed "
                  "4's B and G in session 62 and seed 3's G in session 63 (trained again from its first stage, its "
                  "own policy too: 1,142 s; its imagined next states 17.931711219131135 dB, the ablation row's to "
                  "every digit; SR 0.019 against the row's 0.020 with A_full's policy, pick / place 0.994 / 0.988 "
                  "against 0.998 / 0.990, its policy drawn from another seed as the fifth stage where A_full's is "
                  "the sixth); table 1's seed 4 and seed 3's visual planner in session 66 (AVX-512 AMD host; seed 3's "
                  "evlp_rsft and evlp_sft directories there hold that host's rerun, not the table's rows, and are "
                  "skipped). Reading: RL only (Eq. 4 from the pretrained planner, no SFT) imagines one image "
                  "whatever it sees at seeds 0-3 (std exactly 0; at seed 2 another image than at seeds 0, 1 and 3, "
                  "hence its other next-state PSNR) and nearly one at seed 4 (14 distinct of 16, std 0.033, a "
                  "third of any other one-pass planner's: one green-grey texture over the frame; its imagined next "
                  "states score 12.73 dB); every one-pass planner trained with SFT imagines 16 different ones (std "
                  "0.091-0.106), the ablations that fall (w/o En, Se, FDM) included; EVLP-AR only 12-13 of 16 and "
                  "half the spread (std 0.047-0.057): its images vary less with the input. ")


def subgoal_spread(r):
    n = r["n_inputs"]
    out = [f"### Does a planner imagine one image whatever it sees? `{r['command']}` (`results/subgoal_spread.json`)",
           SUBGOAL_SPREAD, "", header("table / system / seed", "run", f"distinct subgoals of {n}", "pixel std across inputs")]
    out += [row(k, f"`{v['run']}`", v["distinct"], f"{v['pixel_std']:.4f}") for k, v in r["runs"].items()]
    return out


def against_before(r, old, ref="evlp_rsft", where="table 1 with seeds 3 and 4 added, below"):
    """A table at today's default (its results file r), each system paired seed for seed with the reference system
    and with itself at session 27-54's default (old: {"system/seedS": row})."""
    if old is None:
        return []
    runs, label = r["runs"], ref.replace("evlp_rsft", "EVLP RSFT")
    out = [f"Each system against {label} and against itself at session 27-54's default ({where}), seed for seed over "
           "the seeds it has here:", "",
           header("system", "seeds", "SR per seed (session 27-54's)", f"paired - {label}", f"below {label} at",
                  "paired - session 27-54's", "higher at")]
    for s in r["systems"]:
        ss = [i for i in seeds_of(runs, s) if f"{ref}/seed{i}" in runs]
        now, before = [runs[f"{s}/seed{i}"]["sr_mean"] for i in ss], [old[f"{s}/seed{i}"]["sr_mean"] for i in ss]
        vs_ref = [runs[f"{s}/seed{i}"]["sr_mean"] - runs[f"{ref}/seed{i}"]["sr_mean"] for i in ss]
        gain = [a - b for a, b in zip(now, before)]
        fmt = lambda xs: (mean_std_se(xs, "+") if len(xs) > 1 else f"{xs[0]:+.3f}")
        out.append(row(s, ",".join(map(str, ss)), " / ".join(f"{a:.3f} ({b:.3f})" for a, b in zip(now, before)),
                       "-" if s == ref else fmt(vs_ref), "-" if s == ref else f"{sum(g < 0 for g in vs_ref)} of {len(ss)}",
                       fmt(gain), f"{sum(g > 0 for g in gain)} of {len(ss)}"))
    return out


TABLE1_S3_HOST = ("Table 1's seed 3 of EVLP RSFT and SFT trained again on the AVX-512 AMD host (AMD EPYC @ 2596 MHz), "
                  "where seed 3's other four systems ran (session 65), from the demos, tokenizer and semantic encoder "
                  "the visual planner trained there; beside the AVX2 host's rows of table 1 (the ablation table's "
                  "A_full and F_wo_rl). The same code, config and seed on two hosts: how far a change of kernels moves "
                  "one run. Reading: the policy repeats to every digit (pick / place), the planner does not: SR +0.005 "
                  "and +0.011, the oracle actor +0.042 and +0.036 (plan exact +0.07 and +0.08), as far as one seed "
                  "from another (EVLP RSFT's SR std 0.009 and oracle actor's 0.016 over table 1's five seeds). "
                  "Against this host's EVLP RSFT, seed 3's other four systems are still below it (-0.093 to "
                  "-0.127) and EVLP SFT above it by 0.006 (below by 0.000 on the AVX2 host). ")


def host_check(title, command, name, intro, pairs):
    """The same systems and seeds trained on two hosts: pairs of (run, AVX2 host's row, AVX-512 host's row)."""
    out = [f"### {title}: `{command}` (`results/{name}`)", f"{intro}Each cell: AVX2 host / AVX-512 host.", "",
           header("run", "SR", "oracle-actor SR", "subgoal PSNR", "next-state PSNR", "plan exact", "pick", "place", "s")]
    for k, b, v in pairs:
        both = lambda get, d=3: " / ".join(f(get(x), d) for x in (b, v))
        out.append(row(k, both(lambda x: x["sr_mean"]), both(lambda x: x["oracle_actor"]["sr_mean"]),
                       both(lambda x: x.get("psnr"), 2), both(lambda x: x["next_state"]["psnr"], 2),
                       both(lambda x: x.get("plan_exact")),
                       both(lambda x: x["policy"]["pick_acc"]), both(lambda x: x["policy"]["place_acc"]),
                       both(lambda x: x["seconds"], 0)))
    return out


def host_check_s3(r, name="table1_tokb16_s3_amd2596.json"):
    """Seed 3: table 1's AVX2 rows (the ablations' A_full / F_wo_rl reused) against their rerun on the AVX-512 host."""
    base = load("table1_tokb16.json")["runs"]
    return host_check("Table 1's seed 3 on both hosts", f"{r['command']} --seeds {','.join(map(str, r['seeds']))}",
                      name, TABLE1_S3_HOST, [(k, base[k], v) for k, v in sorted(r["runs"].items())])


TABLE1_S4_HOST = ("Table 1's seed 4 of EVLP RSFT and SFT, trained on the AVX-512 AMD host (AMD EPYC @ 2596 MHz, "
                  "session 66) from scratch, beside the AVX2 host's runs of the same config and seed (the ablation "
                  "table's A_full and F_wo_rl: `python evlp.py --name default_s4_amd55 --seed 4` and its SFT-only "
                  "control, session 55); first, seeds 0 and 1 of today's default on each host: table 1's EVLP RSFT "
                  "rows (`python evlp.py` and `tokb16_sft5200_s1_amd54`, reused whole) against `python evlp.py --name "
                  "default_amd65` (session 65) and `python evlp.py --name default_s1_amd66 --seed 1` (session 66, "
                  "alone on the machine), their words executed by the oracle actor in session 66 (`python "
                  "experiments/oracle_actor.py --runs R --out results/oracle_actor_amd66.json`). Reading: a change "
                  "of host moves a run as far as a change of seed, in either direction. At seed 4 SR +0.007 and "
                  "-0.001, the oracle actor +0.016 and +0.009, plan exact +0.027 and +0.023, next-state PSNR -0.75 "
                  "and -0.70 dB; at seed 0 SR -0.006, the oracle actor -0.005, plan exact +0.020, next-state -0.64 "
                  "dB; at seed 1 the other way and further: SR -0.028 (0.145, below each of table 1's five EVLP "
                  "RSFT rows), the oracle actor -0.033, plan exact -0.06, next-state +1.36 dB. Over seeds 0, 1, 3 "
                  "and 4 EVLP RSFT gets 0.158 on the AVX-512 host against 0.164 on the AVX2 host. The policy "
                  "repeats to every digit at seed 3 only. Seconds: seed 4's AVX-512 run took 1,566 s against 1,855 "
                  "s (tokenizer 63 against 120 s, SFT 851 against 898 s), seed 0's 1,756 against 1,723 s; seed 1's "
                  "AVX2 row counts only the stages it trained itself. ")


def pipeline_row(m, oracle_actor):
    """A pipeline run (results/pipeline_<run>.json) as a table row, plus its stage seconds and tokenizer PSNR."""
    last = m["stages"]["planner_rsft"]
    return {"sr_mean": m["eval"]["sr_mean"], "sr_family": m["eval"]["sr_family"], "oracle_actor": oracle_actor,
            "psnr": m["eval"]["psnr"], "next_state": {"psnr": last["fdm_psnr"]}, "plan_exact": last["plan_exact"],
            "policy": m["stages"]["policy_multimodal"], "seconds": m["seconds"]["total"], "stage_seconds": m["seconds"],
            "tokenizer_psnr": m["stages"]["tokenizer"]["psnr"], "pretrain": m["stages"]["planner_pretrain"]}


def host_check_s4(r):
    """Seed 4: the ablations' A_full / F_wo_rl (today's default and its SFT-only control, AVX2 host) against table 1's
    evlp_rsft / evlp_sft trained from scratch on the AVX-512 host (r: table1_tokb16.json)."""
    a, runs = load("ablations_tokb16.json")["runs"], r["runs"]
    pairs = [(k, a[o], runs[k]) for k, o in (("evlp_rsft/seed4", "A_full/seed4"), ("evlp_sft/seed4", "F_wo_rl/seed4"))
             if k in runs and o in a]
    if not pairs:
        return []
    oracle = (load("oracle_actor_amd66.json") or {}).get("runs", {})
    mains = [(seed, run, load(f"pipeline_{run}.json")) for seed, run in ((0, "default_amd65"), (1, "default_s1_amd66"))]
    mains = [(seed, run, m) for seed, run, m in mains if m and run in oracle]
    for seed, run, m in reversed(mains):   # seeds 0 and 1: `python evlp.py` on the AVX-512 host, as a table row
        pairs.insert(0, (f"evlp_rsft/seed{seed} (`{run}`)", runs[f"evlp_rsft/seed{seed}"],
                         pipeline_row(m, oracle[run]["oracle_actor"])))
    seeds = ", ".join([*(str(seed) for seed, *_ in mains), "4"])
    return host_check(f"Table 1's seed{'s' * bool(mains)} {seeds} on both hosts",
                      "python evlp.py table1_tokb16 --seeds 4", "table1_tokb16.json", TABLE1_S4_HOST, pairs)


AMP_TODAY_INTRO = (
    "Session 67, on the AVX-512 AMD host (AMD EPYC @ 2596 MHz, with AVX-512 BF16), trained today's default with `--amp "
    "true` (bfloat16 autocast in the training steps, weights and attention float32; not in the paper, the default "
    "on such CPUs since session 68) at seeds 0, 1 and 4 (`python evlp.py --name default_amp_amd67 --amp true`, `python evlp.py --name "
    "default_amp_sS_amd67 --amp true --seed S`), then gave the time it saves to SFT, 6,200 steps against 5,200 "
    "(`python evlp.py --name amp_sft6200_amd67 --amp true --sft_steps 6200`, `... --name amp_sft6200_sS_amd67 ... "
    "--seed S`), one run after the other with nothing else running, and executed each run's words by the oracle actor "
    "(`python experiments/oracle_actor.py --runs <runs> --out results/oracle_actor_amd67.json`). Session 68 made "
    "autocast the default there and added seeds 2 and 3 the same way with the plain command (`python evlp.py --name "
    "default_sS_amd68 --seed S`, `python evlp.py --name amp_sft6200_sS_amd68 --seed S --sft_steps 6200`; oracle actor "
    "into `results/oracle_actor_amd68.json`). Beside them, the same seed in float32 on this host: `default_amd65` "
    "(session 65), `default_s1_amd66` and table 1's EVLP RSFT at seeds 3 and 4 (sessions 65-66; the table files keep "
    "only its total seconds, and at seed 3 it took its first stages from the table's visual planner); seed 2 has no "
    "float32 run on this host. Reading: the autocast runs are the first of today's "
    "default to finish within the 20-minute target (954-1,014 s against 1,538-1,756 s in float32), and their SR moves "
    "within the seeds' spread, as at session 27-54's default (sessions 47-48). The float32 runs ran in other sessions, "
    "but the drift-free control below gives SFT, half the float32 run's time, the speed-up the runs show (1.66x in "
    "both), and the other stages 1.20-1.59x against the runs' 1.37-2.00x (the rest is the VM's drift). With "
    "6,200 SFT steps the runs at seeds 0, 1 and 4 still finish within the target, with under 5% to spare in an hour when "
    "seed 0's tokenizer stage, identical to the 5,200-step run's, took 64 s against 47 s. Session 68's seeds 2 and 3 "
    "hold both readings: autocast at 5,200 steps, now the default there, finishes in 1,040-1,046 s with SR 0.169 +- "
    "0.018 over the five seeds (float32's five on the AVX2 host: 0.168 +- 0.010, the five-seed section above); 6,200 "
    "steps give 0.182 +- 0.009, above 5,200 at 4 of 5 seeds (paired +0.013 +- 0.018, oracle actor above at 4, level "
    "at seed 0), the direction of the budget bullet (more SFT steps raise SR), but seed 3's run took 1,272 s, over the "
    "target in a slower hour. So session 68 made autocast the default where the CPU has bfloat16 units (elsewhere, as "
    "on the AVX2 host, it is emulated and the default stays float32), and not the 6,200 steps: they leave no room "
    "for the VM's slow hours. Session 69 put attention under autocast too, as explicit bfloat16 matmuls "
    "(`Config.amp_attention`, the default since; the fused CPU kernel those runs used is slow in bfloat16), and trained the five seeds again with the "
    "plain command (`python evlp.py` in a fresh worktree, renamed default_amd69, and `python evlp.py --name "
    "default_sS_amd69 --seed S`; oracle actor into `results/oracle_actor_amd69.json`), one after the other with nothing "
    "else running: the last row of each seed, compared with the float32-attention autocast runs at the end (the "
    "autocast commands above repeat their runs at later commits with `--amp_attention false`); then 6,200 SFT steps "
    "with bfloat16 attention at seeds 0-2 (`python evlp.py --name amp_sft6200_amd69 --sft_steps 6200`, `... --name "
    "amp_sft6200_sS_amd69 --seed S ...`), the last row of those seeds. Session 70 added seeds 3 and 4 of those "
    "(`python evlp.py --name amp_sft6200_sS_amd70 --seed S --sft_steps 6200`; oracle actor into "
    "`results/oracle_actor_amd70.json`) and tried the other use of the saved time at seeds 0-2, twice the IDM + FDM "
    "pretraining with SFT at 5,200 steps (`python evlp.py --name pre1600_sS_amd70 --seed S --pretrain_steps 1600`, "
    "seed 0 named pre1600_amd70), then both at once (`python evlp.py --name pre1600_sft6200_sS_amd70 --seed S "
    "--pretrain_steps 1600 --sft_steps 6200`), one after the other in a worktree with nothing else running; session 71 "
    "added seeds 3 and 4 of both at once (`... --name pre1600_sft6200_sS_amd71 ...`; oracle actor into "
    "`results/oracle_actor_amd71.json`).")
AMP_TODAY = ((0, "default_amd65", "default_amp_amd67", "amp_sft6200_amd67", "default_amd69", "amp_sft6200_amd69",
              "pre1600_amd70", "pre1600_sft6200_amd70"),
             (1, "default_s1_amd66", "default_amp_s1_amd67", "amp_sft6200_s1_amd67", "default_s1_amd69",
              "amp_sft6200_s1_amd69", "pre1600_s1_amd70", "pre1600_sft6200_s1_amd70"),
             (2, None, "default_s2_amd68", "amp_sft6200_s2_amd68", "default_s2_amd69", "amp_sft6200_s2_amd69",
              "pre1600_s2_amd70", "pre1600_sft6200_s2_amd70"),
             (3, "table1_tokb16_s3_amd2596.json", "default_s3_amd68", "amp_sft6200_s3_amd68", "default_s3_amd69",
              "amp_sft6200_s3_amd70", None, "pre1600_sft6200_s3_amd71"),
             (4, "table1_tokb16.json", "default_amp_s4_amd67", "amp_sft6200_s4_amd67", "default_s4_amd69",
              "amp_sft6200_s4_amd70", None, "pre1600_sft6200_s4_amd71"))
# seed, float32 run (a pipeline run, a table file holding it as evlp_rsft/seedS, or None: none on this host), autocast
# (`--amp true`; the plain command here in session 68), autocast with 6,200 SFT steps, both with float32 attention;
# autocast with bfloat16 attention (the plain command here since session 69), and with 6,200 SFT steps (seeds 0-2
# in session 69, 3-4 in 70), or instead with 1,600 pretraining steps (session 70, seeds 0-2), or with both (seeds 0-2
# in session 70, 3-4 in 71); all on the AVX-512 host
AMP_LABELS = ("float32", "autocast", "autocast, 6,200 SFT steps", "autocast, bfloat16 attention",
              "autocast, bfloat16 attention, 6,200 SFT steps", "autocast, bfloat16 attention, 1,600 pretraining steps",
              "autocast, bfloat16 attention, 1,600 pretraining and 6,200 SFT steps")
TIMED = (("tokenizer", "tokenizer"), ("semantic", "semantic"), ("pretrain", "planner_pretrain"), ("SFT", "planner_sft"),
         ("RSFT", "planner_rsft"), ("policy", "policy_multimodal"), ("eval", "eval"))


def amp_today():
    """Today's default with and without bfloat16 autocast on the AVX-512 host, seed for seed (sessions 67-71); with
    autocast also with the time it saves given to SFT or pretraining steps, where those runs have finished."""
    oracle = {k: v for n in (66, 67, 68, 69, 70, 71) for k, v in (load(f"oracle_actor_amd{n}.json") or {}).get("runs", {}).items()}

    def cell(seed, n):   # (name, table row) of one variant, None where its run or oracle-actor entry is missing
        if n is None:
            return None
        if n.endswith(".json"):   # float32: a table's EVLP RSFT row
            r = (load(n) or {"runs": {}})["runs"].get(f"evlp_rsft/seed{seed}")
            if r and n != "table1_tokb16.json":   # seed 3's took its first stages from the table's visual planner
                r = {**r, "seconds": None}
            return r and (f"evlp_rsft/seed{seed}", r)
        m = load(f"pipeline_{n}.json")
        return (f"`{n}`", pipeline_row(m, oracle[n]["oracle_actor"])) if m and n in oracle else None
    seeds = [(seed, [cell(seed, n) for n in names]) for seed, *names in AMP_TODAY]
    seeds = [(seed, cells) for seed, cells in seeds if cells[1]]   # the seeds whose autocast run has finished
    if len(seeds) < 3:
        return []
    files = [c[i][0].strip("`") for _, c in seeds for i in range(1, len(c)) if c[i]]
    out = ["### bfloat16 autocast at today's default on the AVX-512 host (`results/pipeline_{" + ",".join(files)
           + "}.json`, `results/oracle_actor_amd{67,68,69,70,71}.json`)", AMP_TODAY_INTRO, "",
           header("run", "seed", "config", "total s", *(f"{k} s" for k, _ in TIMED), "tokenizer PSNR", "plan exact",
                  "subgoal PSNR", "lowest family", "SR", "oracle-actor SR")]
    for seed, cells in seeds:
        for i, c in enumerate(cells):
            if c:
                name, r = c
                out.append(row(name, seed, AMP_LABELS[i], f(r["seconds"], 0),
                               *(f(r.get("stage_seconds", {}).get(s), 0) for _, s in TIMED), f(r.get("tokenizer_psnr"), 2),
                               f(r["plan_exact"]), f(r["psnr"], 2), f(min(r["sr_family"].values()), 2), f(r["sr_mean"]),
                               f(r["oracle_actor"]["sr_mean"])))
    get = {"sr": lambda r: r["sr_mean"], "oracle": lambda r: r["oracle_actor"]["sr_mean"], "exact": lambda r: r["plan_exact"]}
    both = lambda i, j: [(seed, c[i][1], c[j][1]) for seed, c in seeds if c[i] and c[j]]   # the seeds with both variants

    def compare(i, j):   # "SR +a, +b (mean x against y), oracle actor ..., plan exact ..." of variant i minus j
        pairs = both(i, j)
        diff = lambda key: ", ".join(f"{get[key](a) - get[key](b):+.3f}" for _, a, b in pairs)
        mean = lambda key, k: statistics.mean(get[key](p[k]) for p in pairs)
        return (f"at seeds {', '.join(str(p[0]) for p in pairs)}: SR {diff('sr')} (mean {mean('sr', 1):.3f} against "
                f"{mean('sr', 2):.3f}), oracle actor {diff('oracle')}, plan exact {diff('exact')}")
    totals = lambda i: ", ".join(f(c[i][1]["seconds"], 0) for _, c in seeds if c[i])

    def speed(i, j):   # each stage's speed-up of variant i over j, summed over the seeds where both timed their stages
        timed = [(a, b) for _, a, b in both(i, j) if "stage_seconds" in b]   # float32 table rows do not
        total = lambda k, s: sum(p[k]["stage_seconds"][s] for p in timed)
        return ", ".join(f"{k} {total(1, s) / total(0, s):.2f}x" for k, s in TIMED)
    amp = [c[1][1]["sr_mean"] for _, c in seeds]
    out += ["", f"Autocast minus float32 {compare(1, 0)}. Autocast at every seed {', '.join(str(s) for s, _ in seeds)}: "
            f"SR {statistics.mean(amp):.3f} +- {statistics.pstdev(amp):.3f}, seconds in all {totals(1)} (target 1,200; "
            f"float32 {totals(0)}, - where a run took stages from another); each stage's speed-up where float32 timed its "
            f"stages: {speed(1, 0)}."]
    prof = load("profile_flops_amp_amd67.json")   # the same steps in both dtypes, in alternating rounds
    prof69 = load("profile_flops_amp_amd69.json")   # ... with bfloat16 attention (session 69)
    speedups = lambda p: ", ".join(f"{k} {p['flops']['stages'][s]['amp_speedup']:.2f}x" for k, s in TIMED
                                   if s in p["flops"]["stages"])
    if prof:
        out[-1] += (f" Free of the drift, each stage's step in both dtypes in alternating rounds (`{prof['command']}`, "
                    f"`results/profile_flops_amp_amd67.json`, on seed 0's weights and demos): {speedups(prof)}.")

    def versus(i, j, what, against):   # " With <what>, minus <against> at seeds ...; SR m +- s, seconds in all ..."
        sr = [a["sr_mean"] for _, a, _ in both(i, j)]
        return (f" With {what}, minus {against} {compare(i, j)}; SR {statistics.mean(sr):.3f} +- "
                f"{statistics.pstdev(sr):.3f}, seconds in all {totals(i)}")
    if len(both(2, 1)) >= 3:
        out[-1] += versus(2, 1, "the saved time given to SFT (6,200 steps against 5,200)", "autocast at 5,200") + "."
    if len(both(3, 1)) >= 3:
        out[-1] += (versus(3, 1, "attention in bfloat16 too (session 69's default there)", "float32 attention")
                    + f"; each stage's speed-up over float32 attention: {speed(3, 1)}.")
        if prof and prof69:
            out[-1] += (f" Free of the drift again, autocast with bfloat16 attention against float32 (`{prof69['command']}`, "
                        f"on default_amd69's weights): {speedups(prof69)}; the tokenizer and policy, which have no "
                        "transformer attention and did not change, show how far these ratios move between two runs of "
                        "the script.")
    if len(both(4, 3)) >= 3:
        out[-1] += versus(4, 3, "bfloat16 attention and 6,200 SFT steps", "bfloat16 attention at 5,200") + "."
    if len(both(5, 3)) >= 3:   # the other use of the saved time: twice the IDM + FDM pretraining (session 70)
        pre = lambda key, k: " / ".join(f"{p[k]['pretrain'][key]:.3f}" for p in both(5, 3))
        out[-1] += (versus(5, 3, "twice the IDM + FDM pretraining instead (1,600 steps, SFT at 5,200)", "800 pretraining "
                           "steps") + f". After pretraining, held out: IDM exact {pre('idm_exact', 1)} against "
                    f"{pre('idm_exact', 2)}, FDM PSNR {pre('fdm_psnr', 1)} against {pre('fdm_psnr', 2)} dB.")
    if len(both(6, 4)) >= 3:   # ... and both uses of it at once (sessions 70-71)
        out[-1] += (versus(6, 4, "1,600 pretraining steps and 6,200 SFT steps", "6,200 SFT steps after 800 pretraining")
                    + f"; against 1,600 pretraining steps with SFT at 5,200 {compare(6, 5)}.")
    return out


def table1_runs_lr1e3():
    """Table 1's runs at session 27-54's default, seeds 0-4 ("system/seedS" -> row): seeds 0-2 and the other systems' seeds 3-4
    from the two table-1 files, EVLP RSFT / SFT at seeds 3-4 from the ablation file (A_full / F_wo_rl), or None."""
    t0, t34, abl = load("table1_lr1e3.json"), load("table1_lr1e3_s34.json"), load("ablations_lr1e3_s34.json")
    if None in (t0, t34, abl):
        return None
    same = {"A_full": "evlp_rsft", "F_wo_rl": "evlp_sft"}
    runs = {**t0["runs"], **t34["runs"]}
    runs.update({f"{same[k.split('/')[0]]}/{k.split('/')[1]}": v for k, v in abl["runs"].items() if k.split("/")[0] in same})
    return runs


def table1_five_seeds():
    """Table 1 at session 27-54's default over every seed each system has (up to five), paired with EVLP RSFT."""
    runs = table1_runs_lr1e3()
    if runs is None:
        return []
    systems = list(load("table1_lr1e3.json")["systems"])
    seeds = {s: seeds_of(runs, s) for s in systems}
    out = ["### Table 1 with seeds 3 and 4 added (`results/table1_lr1e3.json`, `results/table1_lr1e3_s34.json`, "
           "`results/ablations_lr1e3_s34.json`)", TABLE1_FIVE, "",
           header("system", "seeds", *FAMILIES, "mean SR", "oracle-actor SR", "paired - EVLP RSFT", "below at")]
    for s in systems:
        rs = [runs[f"{s}/seed{i}"] for i in seeds[s]]
        fam = [f"{statistics.mean(r['sr_family'][x] for r in rs):.2f} +- {statistics.pstdev([r['sr_family'][x] for r in rs]):.2f}"
               for x in FAMILIES]
        oracle = [r["oracle_actor"]["sr_mean"] for r in rs if "oracle_actor" in r]
        both = [i for i in seeds[s] if f"evlp_rsft/seed{i}" in runs]
        gain = [runs[f"{s}/seed{i}"]["sr_mean"] - runs[f"evlp_rsft/seed{i}"]["sr_mean"] for i in both]
        paired = "-" if s == "evlp_rsft" else mean_std_se(gain, "+")
        below = "-" if s == "evlp_rsft" else f"{sum(g < 0 for g in gain)} of {len(gain)}"
        out.append(row(s, ",".join(map(str, seeds[s])), *fam, mean_std_se([r["sr_mean"] for r in rs]),
                       pm(oracle) if oracle else "-", paired, below))
    order = sorted(systems, key=lambda s: -statistics.mean(runs[f"{s}/seed{i}"]["sr_mean"] for i in seeds[s]))
    steps = []
    for hi, lo in zip(order, order[1:]):   # is each system ahead of the next one down at every seed both have?
        gain = [runs[f"{hi}/seed{i}"]["sr_mean"] - runs[f"{lo}/seed{i}"]["sr_mean"] for i in seeds[hi] if i in seeds[lo]]
        steps.append(f"{hi} - {lo} {statistics.mean(gain):+.3f} (higher at {sum(g > 0 for g in gain)} of {len(gain)})")
    return out + ["", "Each system against the next one down by mean SR, paired over the seeds both have: " + "; ".join(steps) + "."]


def paired_seeds(title, pairs, field, intro, before=0.0, policy=False):
    """Two configs that differ in one Config `field`, seed for seed on one machine (the pairs that finished);
    `before`: the field's value in runs saved before it existed (its default then); `policy`: also the policy's
    held-out pick / place accuracy (given the true next frame)."""
    pairs = [(load(f"pipeline_{a}.json"), load(f"pipeline_{b}.json"), a, b) for a, b in pairs]
    pairs = [p for p in pairs if p[0] is not None and p[1] is not None]
    if len(pairs) < 2:
        return []
    names = [n for p in pairs for n in p[2:]]
    words = {2: "two", 3: "three", 4: "four", 5: "five"}.get(len(pairs), str(len(pairs)))
    last = lambda st: st.get("planner_rsft") or st["planner_sft_more"]   # an SFT-only run's last stage is more SFT
    sft_only = any("planner_rsft" not in r["stages"] for p in pairs for r in p[:2])
    out = [f"### {title}, {words} seeds (`results/pipeline_{{{','.join(names)}}}.json`)", intro, "",
           header("run", "seed", field, "tokenizer PSNR", "plan exact SFT / " + ("last stage" if sft_only else "RSFT"),
                  "subgoal PSNR", "LA valid",
                  *(["policy pick / place"] if policy else []), "closed-loop SR", *FAMILIES)]
    by_value = {}
    for r in (r for p in pairs for r in p[:2]):
        c, st, ev = {field: before, **r["config"]}, r["stages"], r["eval"]
        by_value.setdefault(c[field], []).append(ev["sr_mean"])
        out.append(row(c["name"], c["seed"], c[field], f(st["tokenizer"]["psnr"], 2),
                       f"{f(st['planner_sft']['plan_exact'])} / {f(last(st)['plan_exact'])}",
                       f(last(st)["subgoal_psnr"], 2), f(ev["valid"]),
                       *([f"{f(st['policy_multimodal']['pick_acc'])} / {f(st['policy_multimodal']['place_acc'])}"]
                         if policy else []), f(ev["sr_mean"]),
                       *(f(ev["sr_family"][x], 2) for x in FAMILIES)))
    gain = [b["eval"]["sr_mean"] - a["eval"]["sr_mean"] for a, b, *_ in pairs]
    (v0, sr0), (v1, sr1) = by_value.items()
    out += ["", f"Mean SR over the {words} seeds: {field} {v0}: {statistics.mean(sr0):.3f} +- {statistics.pstdev(sr0):.3f}, "
            f"{field} {v1}: {statistics.mean(sr1):.3f} +- {statistics.pstdev(sr1):.3f}; paired difference "
            f"{statistics.mean(gain):+.3f} +- {statistics.pstdev(gain):.3f} (per seed "
            + " / ".join(f"{g:+.3f}" for g in gain) + ")."]
    return out


RETRY_READING = ("With the learned multimodal policy, what fails is not being stuck: of the failed episodes' steps 16-23% "
                 "move nothing, 6-7% undo progress, 19-21% make some, and the other half move an object without changing "
                 "the task's progress. The retry rule cuts the steps that move nothing by a quarter to a third and SR moves "
                 "by +0.003 +- 0.003. Executed by the oracle actor the words are stuck far more often (73-77% of the failed "
                 "episodes' steps move nothing: a plan that names an object that is not on the table, or no object, is "
                 "planned again from the same frame), and there the retry gains **+0.032 +- 0.013** (0.112 / 0.120 / 0.151 "
                 "-> 0.135 / 0.142 / 0.202), in the block families; the letter families stay at 0.00-0.01. So the greedy "
                 "planner's words lose episodes by repeating an unexecutable plan, and the learned policy, which follows the "
                 "subgoal image, does not suffer from it. Sampling the policy's pick instead (`pick`, session 42) cuts the "
                 "steps that move nothing about as much (0.227 / 0.172 / 0.161 -> 0.184 / 0.143 / 0.131) and moves SR by "
                 "+0.003 +- 0.002; both rules together +0.006 +- 0.001 (0.131 / 0.154 / 0.169). Seeds 3 and 4 (session 44, the "
                 "learned policy only): greedy 0.119 / 0.116 with 0.26 / 0.23 of the failed episodes' steps moving nothing, "
                 "both rules 0.131 / 0.126; over the five seeds retry +0.005 +- 0.003, pick +0.003 +- 0.002, both +0.008 +- "
                 "0.003, up at each seed. The pipeline and the tables "
                 "keep the greedy rule (the paper states none; `System(retry=True)` and `retry_pick=True` are the options).")


RETRY_RULES = ("greedy", "retry", "pick", "both")   # experiments/retry.py's rules, greedy first


def retry(r, name="retry.json", title="Stuck on a step that moves nothing, and a retry rule", reading=RETRY_READING):
    """Stuck episodes and the retry rules (experiments/retry.py): greedy vs each rule per run and actor."""
    commands = commands_of(r)
    out = [f"### {title}: {commands} (`results/{name}`)",
           f"Measured on {machine(r)}. Not in the paper. Each finished run's system on the pipeline's test episodes "
           "(50 per task), as the pipeline evaluates it (greedy: the argmax plan from the frame alone, so a step that moved "
           "nothing is planned again) and with `System(retry=True)`: a row whose last step moved nothing samples its words "
           "from the planner (temperature 1; the subgoal image follows them). Where a run has them (session 42): `pick`, "
           "`System(retry_pick=True)`: such a row's learned policy samples its pick from its pick heatmap's softmax (the "
           "place is its argmax given that pick; the words stay greedy); `both`: the two at once. The failed episodes' "
           "steps: the share that moved nothing (`noop`), lowered the task's progress (`undo`), raised it (`progress`); "
           "the rest moved something and left progress where it was (`-`: measured before evaluate counted it). The "
           "greedy rows reproduce the pipeline's own SR (`pipeline SR`).", "",
           header("run", "actor", "rule", *FAMILIES, "SR", "LA exact", "noop", "undo", "progress", "pipeline SR")]
    gains = {}
    for run, v in r["runs"].items():
        for actor in ("policy", "oracle"):
            for rule in RETRY_RULES:
                e = v.get(f"{actor}_{rule}")
                if e:
                    out.append(row(run, actor, rule, *(f(e["sr_family"][x], 2) for x in FAMILIES), f(e["sr_mean"]),
                                   f(e.get("exact")), *(f(e.get(k)) for k in ("noop_failed", "undo_failed", "progress_failed")),
                                   f(v.get("pipeline_sr")) if rule == "greedy"
                                   and actor == "policy" else ""))
            for rule in RETRY_RULES[1:]:
                if f"{actor}_{rule}" in v and f"{actor}_greedy" in v:
                    gain = v[f"{actor}_{rule}"]["sr_mean"] - v[f"{actor}_greedy"]["sr_mean"]
                    gains.setdefault((actor, rule), []).append(gain)
    if gains:
        out += ["", "Each rule minus greedy, paired per run: " + "; ".join(
            f"{a} {rule} {statistics.mean(g):+.3f}" + (f" +- {statistics.pstdev(g):.3f}" if len(g) > 1 else "")
            + " (" + " / ".join(f"{x:+.3f}" for x in g) + ")" for (a, rule), g in gains.items()) + ". " + reading]
    return out


STEP_ERRORS_READING = (
    "Reading (EVLP RSFT at session 27-54's default, seeds 0-2). The words are the larger cause: of the failed episodes' steps "
    "that did not raise progress, the words would have in only 0.21 +- 0.02 (matching 0.52, sort 0.37, stacking 0.28, "
    "the letter families 0.03-0.09). In the letter families 86-94% of those steps' words name a tile that is not on "
    "the table (the letter is written, not read: 'Letters: read, or memorized?'); the policy, following the subgoal "
    "image, still moves a tile, the wrong one, and in shape and spell 0.36 and 0.29 of the steps move a tile the "
    "instruction does not name, which loses the episode for good. Of all the steps that raised progress, 0.40 +- 0.02 had words "
    "that would not have (0.80-0.89 in the letter families): the image carried those moves. Where the words are right, "
    "the generated subgoal costs a quarter of the steps: the policy raises progress at 0.59 of the exact-word steps "
    "with it and at 0.84 with the tokenizer's reconstruction of the true next frame (0.87 with the frame itself); in "
    "the letter families 0.21-0.35 against 0.96-1.00, so there the subgoal image is wrong even when the words are "
    "right. The policy's own misses are the rest, largest in matching (0.66 with the true frame). Fixing the subgoal alone would lift at most the exact-word steps, 15% of the failed "
    "episodes' steps.")


def step_errors(r, name="step_errors.json", title="What each step of a failed episode did", reading=STEP_ERRORS_READING,
                groups=None):
    """What each closed-loop step of the learned policy did, beside what its words would have done
    (experiments/step_errors.py): class shares of the failed episodes' steps per run, then per family pooled over
    the runs of each group (`groups`: [(label, runs)], default one group of all)."""
    cls, runs = r["classes"], r["runs"]
    groups = groups or [("", list(runs))]
    label = ("system",) if len(groups) > 1 else ()
    cols = [*(f"words {c}" for c in cls["words"]), "words would raise", *(f"picked {c}" for c in cls["pick"]),
            *cls["outcome"]]

    def cells(s):
        return [*(f(s["words"][c]) for c in cls["words"]), f(s["words_gain"]), *(f(s["pick"][c]) for c in cls["pick"]),
                *(f(s["outcome"][c]) for c in cls["outcome"])]
    commands = commands_of(r)
    out = [f"### {title}: {commands} (`results/{name}`)",
           f"Measured on {machine(r)}. Not in the paper. Every step of the pipeline's own closed-loop evaluation (greedy "
           "planner, the run's multimodal policy, 50 episodes per task), set beside what its words would have done. "
           "Words: the oracle's next step (`exact`), another step that raises progress (`valid`), a groundable step that "
           "does not (`wrong`), or text the env cannot ground: its object is not on the table (`no_object`), is under "
           "another (`covered`), its target is missing or cannot take it (`bad_target`), it does not parse. `words would "
           "raise`: executing the words (the oracle actor, on a copy of the env) would raise progress. Picked: the words' "
           "object, another object the instruction names, one it does not name (those must stay put: moving one halves "
           "progress for good), nothing (a missed pick). Outcome: moved nothing, lowered progress, left it, raised it. "
           "Shares of the failed episodes' steps, all tasks pooled:", "",
           header("run", "SR", "steps", *cols)]
    for run, v in runs.items():
        s = v["shares"]["failed"]["pooled"]
        out.append(row(run, f(v["sr_mean"]), s["steps"], *cells(s)))
    out += ["", "Per family, the failed episodes' steps pooled over the runs" + (" of each system" if label else "")
            + "; `stalled, words would raise`: of the steps that did not raise progress, the share whose words would have "
            "(the policy's miss); `raised, words would not`: of the steps that raised progress, the share whose words "
            "would not have (the image carried the move):", "",
            header(*label, "family", "steps", *cols, "stalled, words would raise", "raised, words would not")]
    for g, members in groups:
        for fam in (*FAMILIES, "pooled"):
            counts = {}
            for run in members:
                for k, n in runs[run]["failed"][fam].items():
                    counts[k] = counts.get(k, 0) + n

            def part(i, c, raised=None):   # the share of key field i == c, among the steps that raised progress or not
                keep = {k: n for k, n in counts.items() if raised is None or k.endswith("|progress") == raised}
                return sum(n for k, n in keep.items() if k.split("|")[i] == str(c)) / sum(keep.values())
            out.append(row(*([g] if label else []), fam, sum(counts.values()), *(f(part(0, c)) for c in cls["words"]),
                           f(part(1, 1)), *(f(part(2, c)) for c in cls["pick"]), *(f(part(3, c)) for c in cls["outcome"]),
                           f(part(1, 1, raised=False)), f(part(1, 0, raised=True))))
    for g, members in groups:
        blame = [runs[run]["shares"]["failed"]["pooled"] for run in members]
        out += ["", (f"{g}: o" if label else "O") + "f the failed episodes' steps that did not raise progress, the share "
                "whose words would have: " + pm([b["stalled_told_well"] for b in blame]) + "; of those the policy picked "
                "the words' object " + pm([b["stalled_told_well_pick"]["words_object"] for b in blame]) + ", nothing "
                + pm([b["stalled_told_well_pick"]["nothing"] for b in blame]) + ". Of the steps that left progress where "
                "it was, the policy had picked the words' object " + pm([b["neutral_pick"]["words_object"] for b in blame])
                + ", another named object " + pm([b["neutral_pick"]["named_other"] for b in blame]) + ", an unnamed one "
                + pm([b["neutral_pick"]["unnamed"] for b in blame]) + ". Of the steps that raised progress, the words "
                "would not have in " + pm([b["raised_told_badly"] for b in blame]) + " (over runs)."]
    out += ["", "Where the words are exact (all episodes), the share of steps that raised progress in closed loop (the "
            "generated subgoal as the policy's goal), and replayed from the same state with the true next frame or its "
            "tokenizer reconstruction as the goal; per family, pooled over the runs" + (" of each system" if label else "")
            + ":", "", header(*label, "family", "steps", "generated subgoal", "true next frame, tokenized", "true next frame")]
    for g, members in groups:
        for fam in (*FAMILIES, "pooled"):
            c = {k: sum(runs[run]["exact_words"][fam].get(k, 0) for run in members)
                 for k in ("steps", "raised", "raised_recon_goal", "raised_true_goal")}
            n = c["steps"]
            out.append(row(*([g] if label else []), fam, n,
                           *(f(c[k] / n if n else None) for k in ("raised", "raised_recon_goal", "raised_true_goal"))))
    return out + ["", reading]


def oracle_actor(r, name="oracle_actor_regsem.json", pairs=REG_PAIRS, intro=""):
    """Planner + oracle actor on plain pipeline runs (experiments/oracle_actor.py), paired seed for seed."""
    runs = r["runs"]
    out = [f"### Their words executed by the oracle actor: `{r['command']}` (`results/{name}`)", intro
           + f"Measured on {machine(r)}. The runs' planners, their greedy words grounded by `env.ground` on the pipeline's "
           "test episodes (50 per task); the learned-policy SR is the pipeline's own.", "",
           header("run", *FAMILIES, "oracle-actor SR", "LA valid", "learned-policy SR")]
    for a, b in pairs:
        for n in (a, b):
            if n in runs:
                o = runs[n]["oracle_actor"]
                out.append(row(n, *(f(o["sr_family"][x], 2) for x in FAMILIES), f(o["sr_mean"]), f(o["valid"]),
                               f(runs[n]["learned_policy"]["sr_mean"])))
    done = [(runs[a], runs[b]) for a, b in pairs if a in runs and b in runs]
    if len(done) > 1:
        diff = lambda k: [y[k]["sr_mean"] - x[k]["sr_mean"] for x, y in done]
        out += ["", "Paired differences (second run of each pair minus the first): oracle actor "
                f"{statistics.mean(diff('oracle_actor')):+.3f} +- {statistics.pstdev(diff('oracle_actor')):.3f} (per seed "
                + " / ".join(f"{g:+.3f}" for g in diff("oracle_actor")) + "), learned policy "
                f"{statistics.mean(diff('learned_policy')):+.3f} +- {statistics.pstdev(diff('learned_policy')):.3f}."]
    return out


PROFILE_FLOPS_READING = (
    "Reading: the default schedule is ~138 TFLOP of counted work (matmuls, convolutions, attention; elementwise ops "
    "and the reward's CPU code are not counted), 35% of it SFT. With collection, tokenizing and the closed loop taking "
    "~90 s (pipeline_default_amd31), the 20-minute target leaves ~1,110 s for training: ~125 GFLOP/s over the whole "
    "schedule, 0.9-1.05x the rate of a large square matmul on these two cores (118-142 GFLOP/s over this session's "
    "runs: the VM's speed moves), against ~80 GFLOP/s now. The planner's matmuls are 128 wide and the convolutions "
    "small; they run at half to three quarters of the large-matmul rate, the policy lowest. So faster kernels cannot "
    "close the gap on this machine; less work can (a smaller schedule, which costs SR: the budget table), or a faster "
    "CPU (the Intel's 1,357 s). Step times of one stage vary up to ~30% between runs of the script minutes apart; the "
    "FLOP counts do not.")


PROFILE_FLOPS_TODAY = ("Today's default (session 55), the same count on the main job's weights: the tokenizer's step "
                       "is a quarter of 64 frames' (4.2 against 16.9 GFLOP) and SFT takes 1,600 more steps, 134.7 TFLOP "
                       "against session 27-54's 138.3 (the section above), the 2.6% session 54 had computed by hand. "
                       "The matmul ran faster this hour than in the section above (the VM's speed moves), and so did the "
                       "steps; by the pipeline's own timers the schedule ran at 82 GFLOP/s (the planner's stages at 71-86), "
                       "session 31's ~80, and the quarter-batch tokenizer step as efficiently as the full one (72).")


def profile_flops(r, name="profile_flops.json", timed="pipeline_default_amd31.json", when="session 31", reading=None):
    """Per-stage FLOPs of a training step (experiments/profile_steps.py --only flops) against its time, here and by
    the pipeline's own stage timers (`timed`: a run of the same config on the same machine kind, in `when`)."""
    fl, p = r["flops"], load(timed) or {}
    timers = p.get("seconds", {})
    out = [f"### What a training step computes: `{r['command']}` (`results/{name}`)",
           f"Measured on {machine(r)}, on runs/{r.get('run', '-')}'s weights and demos (the RSFT reward's cost depends on "
           "the images it scores). FLOPs counted by `torch.utils.flop_counter` over one training step (forward + "
           "backward), the CPU flash-attention kernel given the library's attention formulas; a 1024 x 1024 float32 "
           f"matmul runs at {fl['matmul_1024_gflops_per_s']:.0f} GFLOP/s on the same two threads (the best of 5 "
           f"rounds). The last two columns divide each stage's FLOPs by its seconds in `{p.get('command')}` ({when}, "
           "the same config; the timer includes the stage's held-out measurement).", "",
           header("stage", "batch", "GFLOP / step", "steps", "stage TFLOP", "s / step", "GFLOP/s",
                  "s / step (pipeline)", "GFLOP/s (pipeline)")]
    for stage, v in fl["stages"].items():
        sec = timers.get(stage)
        out.append(row(stage, v["batch"], f(v["gflop_per_step"], 2), v["steps"], f(v["stage_gflop"] / 1000, 1),
                       f(v["step_s"]), f(v["gflops_per_s"], 0), f(sec / v["steps"]) if sec else "-",
                       f(v["stage_gflop"] / sec, 0) if sec else "-"))
    total = sum(timers.get(k, 0) for k in fl["stages"])
    out += ["", f"The schedule: {fl['schedule_gflop'] / 1000:.1f} TFLOP, {fl['schedule_s_at_matmul_rate']:.0f} s at "
            f"the matmul's rate; the pipeline's stages took {total:.0f} s "
            f"({fl['schedule_gflop'] / total:.0f} GFLOP/s). " + (PROFILE_FLOPS_READING if reading is None else reading)
            if total else ""]
    return out


def bench(r, name="bench.json", title="Sampling efficiency and throughput", intro=""):
    k, n = r["scaling_k"], r["scaling_n"]
    ratio_8 = f"{r['ar_over_onepass_8']:.1f}x (target >= 20) with the K sequences batched"
    if "ar_sequential_8_s" in r:
        ratio_8 += f", {r['ar_sequential_over_onepass_8']:.1f}x drawn one after another"
    if "decode_8_s" in r:
        ratio_8 += (f"; both include decoding the 8 images ({r['decode_8_s'] * 1000:.1f} ms), without which it is "
                    f"{r['ar_over_onepass_8_before_decoding']:.1f}x")
    return [f"### {title}: `{r['command']}` (`results/{name}`, `results/{name.replace('.json', '.png')}`)",
            *([intro] if intro else []),
            f"Measured on {machine(r)}, weights {r.get('weights', 'untrained')}, N = {r['n_tokens']} image positions.", "",
            header("seconds for", "1 subgoal image", "8 subgoal images"),
            row("one-pass head", f(r["onepass_1_s"], 4), f(r["onepass_8_s"], 4)),
            row("EVLP-AR (KV cache; the 8 as one batch)", f(r["ar_1_s"], 4), f(r["ar_8_s"], 4)),
            *([row("EVLP-AR, the 8 one after another (as table 6)", f(r["ar_1_s"], 4), f(r["ar_sequential_8_s"], 4))]
              if "ar_sequential_8_s" in r else []),
            *([row(f"MaskGIT-style, {r['maskgit_steps']} steps (the 8 as one batch)", f(r["maskgit_1_s"], 4),
                   f(r["maskgit_8_s"], 4))] if "maskgit_8_s" in r else []),
            row("paper table 6 (1.5B, GPU)", "one-pass 0.05, AR 5.31, diffusion 4.41",
                "one-pass 0.13, AR 42.64, diffusion 35.36"), "",
            f"One-pass 8/1 = {r['onepass_8_over_1']:.2f}x (target <= 1.3). AR / one-pass at K = 8: {ratio_8}. "
            "AR / one-pass at K = 1 over N: " + ", ".join(f"N={x}: {v['ar_s'] / v['onepass_s']:.1f}x" for x, v in n.items())
            + "; over K at N = 64: " + ", ".join(f"K={x}: {v['ar_s'] / v['onepass_s']:.1f}x" for x, v in k.items())
            + (f". MaskGIT in {r['maskgit_steps']} steps / one-pass at K = 8: {r['maskgit_over_onepass_8']:.1f}x, at K = 1 "
               "over N: " + ", ".join(f"N={x}: {v['maskgit_s'] / v['onepass_s']:.1f}x" for x, v in n.items())
               if "maskgit_8_s" in r else "")
            + f". Dynamic reward {r['reward_ms']:.2f} ms per triple (target <= 1). World {r['env_env_steps_per_s']:.0f} pick-place "
            f"steps/s with rendering, {r['env_collect_episodes_per_s']:.0f} demo episodes/s. Training samples/s: "
            + ", ".join(f"{a} {b:.0f}" for a, b in r["train_samples_per_s"].items()) + f". Peak RSS {r['peak_rss_mb']:.0f} MB."]


def cpu_kinds():
    """Session 27-54's default at seed 0 on the AVX2 and the AVX-512 AMD hosts, and with bfloat16 autocast on the latter."""
    runs = [(label, load(name)) for name, label in CPU_KINDS]
    if not all(r for _, r in runs):
        return []
    stages = [k for k in runs[0][1]["seconds"] if k != "total"]
    out = ["### The main job on another CPU kind, and bfloat16 autocast (`results/"
           + "`, `results/".join(n for n, _ in CPU_KINDS) + "`)", CPU_KINDS_INTRO, "",
           header("run", "machine", *stages, "total s", "tokenizer PSNR", "plan exact", "subgoal PSNR", *FAMILIES, "SR")]
    for label, r in runs:
        st, ev = r["stages"], r["eval"]
        out.append(row(label, machine(r).split(",")[0], *[f"{r['seconds'][k]:.0f}" for k in stages],
                       f"**{r['seconds']['total']:.0f}**", f(st["tokenizer"]["psnr"], 2), f(st["planner_rsft"]["plan_exact"]),
                       f(ev["psnr"], 2), *[f(ev["sr_family"][x], 2) for x in FAMILIES], f(ev["sr_mean"])))
    (_, a), (_, b), (_, c) = runs
    speed = ", ".join(f"{k} {b['seconds'][k] / c['seconds'][k]:.2f}x" for k in stages
                      if k.startswith(("tokenizer", "semantic", "planner", "policy")))
    out += ["", f"The same config and seed on the other kernels is another run, as another seed would be: the tokenizer "
            f"{f(a['stages']['tokenizer']['psnr'], 2)} -> {f(b['stages']['tokenizer']['psnr'], 2)} dB, SR {f(a['eval']['sr_mean'])} "
            f"-> {f(b['eval']['sr_mean'])} (five seeds on the AVX2 host: the README's five-seed section). The AVX-512 host "
            f"takes {b['seconds']['total']:.0f} s against {a['seconds']['total']:.0f}. bfloat16 autocast makes its training "
            f"stages faster by {speed}, {c['seconds']['total']:.0f} s in all ({b['seconds']['total'] / c['seconds']['total']:.2f}x), "
            f"still over the 1,200 s target; with it the run gets SR {f(c['eval']['sr_mean'])} (tokenizer "
            f"{f(c['stages']['tokenizer']['psnr'], 2)} dB): one run each, within the seeds' spread (more seeds: the next "
            "section)."]
    return out


AMP_SEEDS = (("default_amd47", "float32", 0), ("default_s1_amd48", "float32", 1), ("default_s2_amd48", "float32", 2),
             ("default_amp_amd47", "`--amp true`", 0), ("default_amp_s1_amd48", "`--amp true`", 1),
             ("default_amp_s2_amd48", "`--amp true`", 2))   # all on the AVX-512 AMD
AMP_SEEDS_INTRO = ("Session 48, on the same AVX-512 AMD host as session 47, trained session 27-54's default with `--amp true` at seeds "
                   "1 and 2 (`python evlp.py --name default_amp_sS_amd48 --amp true --seed S`) and without it at seed 1 "
                   "(`python evlp.py --name default_s1_amd48 --seed 1`); session 49 added float32 at seed 2 (`python evlp.py "
                   "--name default_s2_amd48 --seed 2`, while the VM ran slow: its tokenizer stage took 534 s, the seed-1 "
                   "run's 311 s). One run after the other with nothing else running; each run's words were then executed by "
                   "the oracle actor (`python experiments/oracle_actor.py --runs <runs> --out results/oracle_actor_amd48.json`, "
                   "the five session-48 runs in one call, default_s2_amd48 in a second), which splits an SR into the words "
                   "and their execution, and each closed-loop step was classified (`python experiments/step_errors.py`, the "
                   "section below). `no-op`: the share of the failed episodes' steps that moved nothing.")

VERIFY_INTRO = ("The one-pass head gives K subgoal images for the price of one, and closed loop executes only the argmax "
                "image. Given the words, the argmax image and K - 1 samples at a temperature compete (`verifiers.subgoal_candidates` in experiments/verifiers.py), "
                "scored without the true next frame by the run's own IDM (Eq. 1: log P(words | x_t, candidate), `idm`), "
                "by the IDM of the same run's weights after pretraining, before SFT (`idm_pretrain`), or by the candidates' "
                "consensus: each one's mean dynamic reward against the other K - 1 as the reference (minimum Bayes risk, "
                "`consensus`). Session 49, the six AVX-512 runs of session 27-54's default (float32 and `--amp true`, seeds 0-2); "
                "temperatures were compared on the held-out demo transitions only, the test episodes ran at the one chosen. "
                "Session 50 added the `sftidm_*` rows: runs whose SFT and RSFT kept the IDM loss (next section), held "
                "out at temperature 0.5 only.")
VERIFY_READING = (
    "Reading: after pretraining the IDM reads x_{t+1}: the true next frame explains the true words better than x_t "
    "itself in 0.79-0.84 of the held-out transitions and better than another transition's next frame in 0.72-0.84. SFT "
    "erases it: afterwards the words are likelier with the frame where nothing moved than with the true one (the true "
    "frame wins in only 0.32-0.39), and another transition's next frame does nearly as well as the true one (0.52-0.68); "
    "RSFT leaves it there. SFT trains the plan task alone (Eq. 3), so the pretraining's IDM is forgotten, which agrees "
    "with table 3's w/o IDM row (no effect on SR). As a scorer neither IDM helps: the final one's pick is the argmax "
    "image's reward on average (-0.008 +- 0.018 at temperature 0.5), the pretraining weights' a little below (-0.021 +- "
    "0.041); telling a real move from none is not telling a good sample from a poor one. The consensus pick is above the "
    "argmax image at every run held out (+0.098 +- 0.028 at temperature 0.5, +0.075 +- 0.048 at 1, so 0.5 ran closed "
    "loop), at 0.08-0.14 dB less PSNR; the best of K by the true reward (-0.109 to -0.222 against the argmax image's "
    "-0.397 to -0.624) shows how much a perfect scorer would find among the 8. Closed loop the consensus gains nothing "
    "measurable: +0.001 +- 0.003 over the six runs (above at 4 of 6), sort up in all six and matching down in five "
    "(rounded family SRs), subgoal PSNR 0.02-0.07 dB below greedy. In closed loop the words are wrong in most failed "
    "steps (exact in 0.151-0.198 of them, the step-class sections), and a better image of a wrong step cannot help; "
    "whether the policy already finds in the argmax image what the consensus pick adds, where the words are right, "
    "was not measured. Scoring the 8 candidates pairwise took ~7-8 minutes per run's evaluation (its progress bars) "
    "against the pipeline's 71-109 s eval stage. The pipeline and the tables keep the argmax image (`evlp.System`; `verifiers.VerifyingSystem` picks among the K).")

AMD48_GROUPS = [(label, [n for n, l, _ in AMP_SEEDS if l == label]) for label in ("float32", "`--amp true`")]
STEP_ERRORS_AMD48 = (
    "Reading: the words are alike in every run (exact in 0.151-0.198 of the failed episodes' steps, words that would "
    "raise progress 0.280-0.339). What separates the two low runs (float32 at seed 0, SR 0.104; autocast at seed 1, 0.076) "
    "from the other four (0.137-0.159) is a missed pick: the policy picked nothing in 0.380 / 0.423 of their failed "
    "episodes' steps against 0.138-0.228, and those steps moved nothing in 0.392 / 0.445 against 0.160-0.252. Where the "
    "words are exact, the generated subgoal raised progress in 0.368 / 0.327 of those two runs' steps and in 0.484-0.583 "
    "in the others', the tokenized true next frame in 0.823 / 0.853 against 0.801-0.888 (each run's `exact_words` in the "
    "file): the spread between runs is the subgoal images', with either dtype. The cross pairs below say the same: SR "
    "follows the planner, not the policy (`python experiments/swap_policy.py --a <run>/planner_rsft.pt,<run>/policy_multimodal.pt "
    "--b ...` over each seed's two runs, which share the demos: a low run's planner with the other run's policy 0.097 / "
    "0.074, the other planner with the low run's policy 0.136 / 0.132, at seeds 0 / 1). So at these seeds bfloat16 "
    "autocast changed neither the words nor SR measurably; the planners' run-to-run spread, in their images, is larger "
    "than any effect it may have.")


def amp_seeds():
    """Session 27-54's default with and without bfloat16 autocast over seeds on the AVX-512 AMD host, with the oracle actor."""
    oracle = (load("oracle_actor_amd48.json") or {}).get("runs", {})
    runs = [(name, label, seed, load(f"pipeline_{name}.json")) for name, label, seed in AMP_SEEDS]
    if not all(r for *_, r in runs) or not all(n in oracle for n, *_ in AMP_SEEDS):
        return []
    out = ["### bfloat16 autocast over three seeds on the AVX-512 host (`results/pipeline_{"
           + ",".join(n for n, *_ in runs) + "}.json`, `results/oracle_actor_amd48.json`)", AMP_SEEDS_INTRO, "",
           header("run", "seed", "total s", "tokenizer PSNR", "plan exact", "LA valid", "subgoal PSNR", "no-op",
                  *FAMILIES, "SR", "oracle actor SR")]
    for name, label, seed, r in runs:
        ev, oa = r["eval"], oracle[name]["oracle_actor"]
        out.append(row(label, seed, f"{r['seconds']['total']:.0f}", f(r["stages"]["tokenizer"]["psnr"], 2),
                       f(r["stages"]["planner_rsft"]["plan_exact"]), f(ev["valid"]), f(ev["psnr"], 2),
                       f(ev.get("noop_failed"), 2), *[f(ev["sr_family"][x], 2) for x in FAMILIES], f(ev["sr_mean"]),
                       f(oa["sr_mean"])))
    by = {label: [(n, s, r) for n, l, s, r in runs if l == label] for label in ("float32", "`--amp true`")}
    sr = {label: [r["eval"]["sr_mean"] for _, _, r in xs] for label, xs in by.items()}
    secs = {label: [r["seconds"]["total"] for _, _, r in xs] for label, xs in by.items()}
    words = {label: [oracle[n]["oracle_actor"]["sr_mean"] for n, _, _ in xs] for label, xs in by.items()}
    fp32 = {s: r["eval"]["sr_mean"] for _, s, r in by["float32"]}
    pairs = [(s, r["eval"]["sr_mean"] - fp32[s]) for _, s, r in by["`--amp true`"] if s in fp32]
    gap, label, seed = max((oracle[n]["oracle_actor"]["sr_mean"] - r["eval"]["sr_mean"], l, s) for n, l, s, r in runs)
    five = [load(f"pipeline_{n}.json")["eval"]["sr_mean"] for n in DEFAULT_RUNS]
    out += ["", f"SR with `--amp true` {pm(sr['`--amp true`'])} over seeds {', '.join(str(s) for _, s, _ in by['`--amp true`'])} "
            f"against {pm(sr['float32'])} in float32 on this host (seeds {', '.join(str(s) for s in fp32)}) and {pm(five)} over "
            "the five float32 seeds on the AVX2 host; paired by seed on this host, amp minus float32: "
            + ", ".join(f"seed {s} {d:+.3f}" for s, d in pairs) + f". The oracle actor executes the words at "
            f"{pm(words['`--amp true`'])} with autocast and {pm(words['float32'])} without; the largest loss from the words to "
            f"the learned policy's SR is {label} at seed {seed}, {gap:.3f}. Seconds in all: "
            + " and ".join(f"{statistics.mean(v):.0f}" + (f" +- {statistics.pstdev(v):.0f}" if len(v) > 1 else "")
                           + (" with autocast" if k != "float32" else " without") for k, v in secs.items())
            + " (the VM's speed drifts between runs)."]
    return out


def verify_subgoals(r, name="verify_subgoals.json"):
    """Best of K one-pass subgoal images by a scorer that does not see the true next frame (experiments/verify_subgoals.py)."""
    commands = commands_of(r)
    runs = r["runs"]
    stages = ("planner_pretrain", "planner_sft", "planner_rsft")
    out = [f"### Can the planner pick the best of its K subgoal images? {commands} (`results/{name}`)",
           f"Measured on {machine(r)}. Not in the paper. {VERIFY_INTRO}", "",
           "Does the IDM read x_{t+1}? How often log P(true words | x_t, true next frame) beats the same with x_t as the "
           "next frame / with another held-out transition's next frame, after each planner stage (256 held-out "
           "transitions):", "", header("run", *(s.replace("planner_", "") for s in stages))]
    for run, v in runs.items():
        st = v["idm_reads_next_frame"]
        out.append(row(run, *(f"{f(st[s]['true_beats_copy_x_t'], 2)} / {f(st[s]['true_beats_other_next'], 2)}" for s in stages)))
    keys = sorted({k for v in runs.values() for k in v if k.startswith("heldout_")})
    scorers = ("idm", "idm_pretrain", "consensus")
    out += ["", "Held out, the true words: mean dynamic reward (PSNR in dB) of the argmax image, of one sample, of each "
            "scorer's pick among the K candidates (`keeps`: how often it picks the argmax image) and of the best of K by "
            "the true reward:", "",
            header("run", "K, temperature", "argmax", "a sample", *(f"{s} pick (keeps)" for s in scorers), "best of K")]
    for run, v in runs.items():
        for k in keys:
            if k in v:
                h = v[k]
                out.append(row(run, f"{h['k']}, {h['temperature']:g}", f"{f(h['argmax']['reward'])} ({f(h['argmax']['psnr'], 2)})",
                               f"{f(h['sample_mean']['reward'])} ({f(h['sample_mean']['psnr'], 2)})",
                               *(f"{f(h[s]['reward'])} ({f(h[s]['psnr'], 2)}, {f(h[s]['keeps_argmax'], 2)})" for s in scorers),
                               f"{f(h['best_of_k_by_true_reward']['reward'])} ({f(h['best_of_k_by_true_reward']['psnr'], 2)})"))
    default = [n for n, *_ in AMP_SEEDS if n in runs]   # session 27-54's default; the other runs (e.g. sftidm_*) apart
    for k in keys:
        for label, names in (("runs of session 27-54's default", default),
                             ("runs with the IDM kept through SFT (`sftidm_*`)", [n for n in runs if n not in default])):
            gain = {s: [runs[n][k][s]["reward"] - runs[n][k]["argmax"]["reward"] for n in names if k in runs[n]]
                    for s in scorers}
            if gain["idm"]:
                out += ["", f"{k}: each scorer's pick minus the argmax image, paired over the {len(gain['idm'])} {label}: "
                        + ", ".join(f"{s} {statistics.mean(g):+.3f} +- {statistics.pstdev(g):.3f} (above at "
                                    f"{sum(x > 0 for x in g)} of {len(g)})" for s, g in gain.items()) + "."]
    loops = sorted({k for v in runs.values() for k in v if k.startswith("loop_")})
    if loops:
        out += ["", "Closed loop, the pipeline's test episodes (50 per task), the run's multimodal policy:", "",
                header("run", "system", *FAMILIES, "SR", "subgoal PSNR", "no-op")]
        for run, v in runs.items():
            if not any(k in v for k in loops):
                continue
            ev = (load(f"pipeline_{run}.json") or {}).get("eval", {})
            out.append(row(run, "greedy (the pipeline's)", *[f(v["pipeline_sr_family"][x], 2) for x in FAMILIES],
                           f(v["pipeline_sr"]), f(ev.get("psnr"), 2), f(ev.get("noop_failed"), 2)))
            for k in loops:
                if k in v:
                    e = v[k]
                    out.append(row(run, f"`{k}`", *[f(e["sr_family"][x], 2) for x in FAMILIES], f(e["sr_mean"]),
                                   f(e["psnr"], 2), f(e.get("noop_failed"), 2)))
        for k in loops:
            d = [runs[n][k]["sr_mean"] - runs[n]["pipeline_sr"] for n in default if k in runs[n]]
            out.append("")
            out.append(f"`{k}` minus greedy, paired over {len(d)} runs: {statistics.mean(d):+.3f} +- "
                       f"{statistics.pstdev(d):.3f} (above at {sum(x > 0 for x in d)} of {len(d)}).")
    return out + ["", VERIFY_READING] if VERIFY_READING else out



SFT_IDM_PAIRS = (("sftidm_amd50", "default_amd47", 0), ("sftidm_s1_amd50", "default_s1_amd48", 1),
                 ("sftidm_s2_amd50", "default_s2_amd48", 2))
SFT_IDM_INTRO = ("SFT trains the plan task alone (Eq. 3) and forgets the pretraining's IDM (the previous section). "
                 "`--sft_idm_weight 1` keeps Eq. 1 in SFT and RSFT at the pretraining's weight (`idm_loss` on the same "
                 "batch, added to each step's loss). Each run starts from its float32 default twin's demos, tokenizer, "
                 "semantic encoder, pretrained planner and policy (the files copied into `runs/<run>/`, so only SFT, "
                 "RSFT and the evaluation are trained again: `python evlp.py --name sftidm_amd50 --sft_idm_weight 1.0`, "
                 "`--name sftidm_s1_amd50 --seed 1 ...`, `--name sftidm_s2_amd50 --seed 2 ...`); same SFT batches, same "
                 "schedule. Session 50, the same AVX-512 host; the seed-0 run's SFT seconds were measured with other "
                 "jobs sharing the two cores part of the time.")
SFT_IDM_READING = (
    "Reading: kept through SFT and RSFT, the IDM learns far more than pretraining taught it: after RSFT it names the "
    "words of 0.34-0.45 of the held-out true frame pairs exactly, against 0.06-0.08 after pretraining's 800 steps and "
    "0.07-0.10 when SFT forgets it, and it reads x_{t+1} again (at seeds 0 and 1 the true next frame beats x_t in "
    "0.87-0.88 of the transitions, the previous section's first table). It costs the planner's own job at every seed: "
    "held-out plan exact after RSFT 0.277 / 0.312 / 0.285 against 0.367 / 0.324 / 0.324, subgoal images 0.6-1.5 dB lower "
    "held out and closed loop, and SR -0.054 / -0.077 / -0.106, stacking the most (0.30 -> 0.14, 0.42 -> 0.20, 0.38 -> "
    "0.12): in a 4-layer, 128-wide backbone the IDM term takes from the words and images the policy executes. As a "
    "scorer it does not pay that back: at seeds 0 and 1 its pick among 8 subgoal images is +0.017 / -0.028 from the "
    "argmax image's reward (the previous section), its pick among 8 word candidates below the greedy words (-0.043 / "
    "-0.039, the next). The SFT seconds (1.8-3.2x the twins') overstate its cost: the VM ran slow that evening (20% "
    "steal time at times) and at seed 0 other jobs shared the cores part of the time; by its work the IDM term adds "
    "one two-image forward and backward per step. `--sft_idm_weight` stays 0.")


def sft_idm():
    """Keeping the IDM loss through SFT and RSFT (--sft_idm_weight), against each run's default twin."""
    pairs = [(a, b, s, load(f"pipeline_{a}.json"), load(f"pipeline_{b}.json")) for a, b, s in SFT_IDM_PAIRS]
    pairs = [p for p in pairs if p[3] and p[4]]
    if not pairs:
        return []
    out = ["### Does keeping the IDM through SFT help? `python evlp.py --sft_idm_weight 1.0` (`results/pipeline_sftidm*.json`)",
           f"Measured on {machine(pairs[0][3])}. Not in the paper. {SFT_IDM_INTRO}", "",
           header("seed", "run", "IDM exact (pretrain / SFT / RSFT)", "plan exact (SFT / RSFT)", "held-out subgoal PSNR",
                  *FAMILIES, "SR", "words valid / exact", "subgoal PSNR", "SFT s")]
    for a, b, seed, ra, rb in pairs:
        for run, r in ((b, rb), (a, ra)):
            st, ev = r["stages"], r["eval"]
            out.append(row(seed, run, " / ".join(f(st[k]["idm_exact"]) for k in ("planner_pretrain", "planner_sft", "planner_rsft")),
                           " / ".join(f(st[k]["plan_exact"]) for k in ("planner_sft", "planner_rsft")),
                           f(st["planner_rsft"]["subgoal_psnr"], 2), *(f(ev["sr_family"][x], 2) for x in FAMILIES),
                           f(ev["sr_mean"]), f"{f(ev['valid'])} / {f(ev['exact'])}", f(ev["psnr"], 2),
                           f(r["seconds"]["planner_sft"], 0)))
    d = [ra["eval"]["sr_mean"] - rb["eval"]["sr_mean"] for _, _, _, ra, rb in pairs]
    out += ["", f"SR with the kept IDM minus its twin, paired over {len(d)} seed(s): " + " / ".join(f"{x:+.3f}" for x in d) + "."]
    return out + ["", SFT_IDM_READING] if SFT_IDM_READING else out

WORDS_SCORERS = ("likelihood", "idm", "idm_pretrain", "consensus", "idm_plus_likelihood")
VERIFY_WORDS_INTRO = ("The greedy words are the planner's weakest part, and sampled words often hold the demo's step when "
                      "the greedy ones miss it. The greedy words and K - 1 samples compete (`verifiers.word_candidates`); each "
                      "one's subgoal image is imagined in one pass given those words (`verifiers.imagined_subgoals`), and the pick "
                      "is the candidate with the highest: planner likelihood log P(words | x_t, g) (`likelihood`); IDM score "
                      "log P(words | x_t, imagined image) with the run's final weights (`idm`) or its weights after "
                      "pretraining (`idm_pretrain`); consensus of its imagined image with the other candidates' (each one's "
                      "mean dynamic reward against the others, `consensus`); IDM + likelihood. 256 held-out demo transitions "
                      "over all 20 tasks, exact match with the demo's words. Session 50: the six AVX-512 runs of session 27-54's default "
                      "(float32 and `--amp true`, seeds 0-2) and the `sftidm_*` runs of the previous section. Session 51 added "
                      "`default_amd51` and its policy variants (the next section) on the AMD EPYC @ 2445 MHz; the machine "
                      "line names the latest invocation's host (no timing is read here).")
VERIFY_WORDS_READING = (
    "Reading: among the greedy words and 7 samples the demo's words are there in 0.512-0.551 of the held-out transitions "
    "against the greedy words' 0.324-0.367 (the six runs of session 27-54's default), on the letter families 0.15-0.30 against "
    "0.00-0.13: a perfect scorer would gain 0.17-0.23. None of these finds it. The planner's likelihood keeps the greedy "
    "words in 0.97-0.99 of the rows (+0.005 +- 0.003). The IDM on each candidate's imagined subgoal picks worse words at "
    "every run (-0.087 +- 0.016; with the pretraining weights -0.111 +- 0.018), and so does the IDM that SFT kept "
    "(`sftidm_*` rows, the previous section), which names the words of the true frame pair far more often: the image "
    "is imagined from the words, so it shows the move the words ask for, wrong words included, and the IDM reads that "
    "move back; what it prefers is the candidate whose move is drawn most legibly, not the step the task needs. The "
    "imagined moves' consensus is a vote that mostly keeps the greedy words (0.60-0.64) and is a little below them "
    "(-0.021 +- 0.011). Choosing among the planner's own candidates needs what the planner lacks, which step comes next "
    "given what is on the table (the letter families: which tile), and no scorer here sees more of the scene than the "
    "planner does. No scorer was chosen on the held-out reading, so none ran closed loop (`--loop` is there).")


def verify_words(r, name="verify_words.json"):
    """Best of K action words by imagining each one's subgoal (experiments/verify_words.py)."""
    commands = commands_of(r)
    runs = r["runs"]
    out = [f"### Can the planner pick the right words from K by imagining each one's subgoal? {commands} (`results/{name}`)",
           f"Measured on {machine(r)}. Not in the paper. {VERIFY_WORDS_INTRO}", "",
           header("run", "K", "greedy", "a sample", *(f"{s} (keeps)" for s in WORDS_SCORERS), "best of K")]
    keys = sorted({k for v in runs.values() for k in v if k.startswith("heldout_")})
    default = [n for n, *_ in AMP_SEEDS if n in runs]
    runs = {n: runs[n] for n in sorted(runs, key=lambda n: n not in default)}   # session 27-54's default first
    for run, v in runs.items():
        for k in keys:
            if k in v:
                h = v[k]
                out.append(row(run, h["k"], f(h["greedy"]["exact"]), f(h["sample_mean"]["exact"]),
                               *(f"{f(h[s]['exact'])} ({f(h[s]['keeps_greedy'], 2)})" for s in WORDS_SCORERS),
                               f(h["best_of_k"]["exact"])))
    out += ["", "Per family, greedy / best of K / consensus pick:", "", header("run", *FAMILIES)]
    for run, v in runs.items():
        for k in keys:
            if k in v:
                h = v[k]
                out.append(row(run, *(f"{f(h['greedy']['family'][x], 2)} / {f(h['best_of_k']['family'][x], 2)} / "
                                      f"{f(h['consensus']['family'][x], 2)}" for x in FAMILIES)))
    for k in keys:
        gain = {s: [runs[n][k][s]["exact"] - runs[n][k]["greedy"]["exact"] for n in default if k in runs[n]]
                for s in WORDS_SCORERS}
        out += ["", f"{k}: each scorer's pick minus the greedy words, paired over the {len(gain['idm'])} runs of today's "
                    "default: " + ", ".join(f"{s} {statistics.mean(g):+.3f} +- {statistics.pstdev(g):.3f} (above at "
                                            f"{sum(x > 0 for x in g)} of {len(g)})" for s, g in gain.items()) + "."]
    return out + ["", VERIFY_WORDS_READING] if VERIFY_WORDS_READING else out

POLICY_WORDS_INTRO = (
    "The pipeline's policy metric gives the multimodal policy the true next frame as its goal image, which shows which "
    "object moved and where. Here the same 512 held-out transitions are also read with x_t as the goal image, the words "
    "alone (`pick_words_only`; the policy trains with goal dropout 0.5 for this), and `--policy_absent` (not in the "
    "paper) adds an absent output to the pick, trained on that share of each batch with one word of the object's name "
    "changed (`evlp.swap_object_word`: colour, letter or size; the target is the object so named, or absent). Its detector "
    "on the held-out words: the demo's words found present, and swapped words naming nothing on the table found absent. "
    "Every run is session 27-54's default at seed 0 with only the policy retrained: its demos, tokenizer, semantic encoder and "
    "planner files copied from `default_amd51` (`python evlp.py --name default_amd51`) into the run dir, then `python "
    "evlp.py --name <run> --policy_steps N [--policy_absent q]`.")
POLICY_WORDS_READING = (
    "Reading (seed 0, one run per row): the default policy picks the right object from its words alone in 0.270 of the "
    "held-out transitions (letter families 0.08 / 0.02 / 0.03) against 0.998 with the true next frame: it executes the "
    "goal image and barely reads its words, so a generated subgoal that does not show the move leaves it guessing. "
    "Name-swapped words make it read them: 0.461 at the same 1,200 steps with a quarter of each batch swapped, 0.740 at "
    "3,600 steps with half (0.604 at 3,600 steps without swaps); with half swapped the stacking, sort and matching "
    "families reach 0.97-1.00, the letter families stay at 0.32-0.46 even at 10,800 steps. The absent output learns colours and sizes "
    "(at 3,600 and 10,800 steps, present found 0.90-1.00 and absent found 0.93-1.00 there) but not letters: on the "
    "letter families it calls the demo's own tile absent as often as a swapped one (present found 0.20-0.32, absent "
    "found 0.83-0.95). As a verifier of the planner's words it therefore finds nothing: the likeliest candidate it "
    "finds present is exact in 0.301-0.305 of the held-out transitions, the greedy words in 0.309, while the same rule "
    "with the table's true object list would reach 0.375, the whole gain in the letter families (0.04 -> 0.20 exact), "
    "where neither the planner nor the policy reads the glyph. SR, one seed: 0.125 at the default, 0.124 / 0.136 / "
    "0.161 with the absent output at 1,200 / 3,600 / 10,800 policy steps, 0.147 at 3,600 steps without it; that a longer "
    "policy helps matches table 1's three-seed `evlp_policy_x3` row (0.158 +- 0.011, `results/language_policy.json`), "
    "and one seed does not separate the swaps from the longer training. No scorer won held out, so none ran closed "
    "loop; `policy_absent` stays 0.")


def policy_words(r):
    """Does the policy read its words, and can it tell the planner's words name nothing? (experiments/policy_words.py)"""
    commands = commands_of(r)
    out = [f"### Does the policy read its words? {commands} (`results/policy_words.json`, `results/pipeline_"
           "{default,absent,absent2,absent3,p3600}_amd51.json`)",
           f"Measured on {machine(r)}. {POLICY_WORDS_INTRO}", "",
           header("run", "policy_absent", "policy steps", "pick, next frame as goal", "pick, words only",
                  *(f"words only: {x}" for x in FAMILIES), "present found (letters)", "absent found (letters)", "SR",
                  "LA valid")]
    letters = ("shape", "orders", "spell")
    for run, v in r["runs"].items():
        det = [f"{f(v[k]['all'], 2)} ({f(statistics.mean(v[k][x] for x in letters), 2)})" if k in v else "-"
               for k in ("present_found", "absent_found")]
        out.append(row(run, v["policy_absent"], v["policy_steps"], f(v["pick_goal_next"]["all"]),
                       f(v["pick_words_only"]["all"]), *(f(v["pick_words_only"][x], 2) for x in FAMILIES), *det,
                       f(v["sr"]), f(v["valid"])))
    vw = load("verify_words.json")["runs"]
    picked = [n for n in r["runs"] if "policy" in vw.get(n, {}).get("heldout_k8", {})]
    if picked:
        out += ["", "The same runs' words (`python experiments/verify_words.py --runs " + ",".join(picked) + "`, "
                "`results/verify_words.json`): the greedy words and 7 samples on 256 held-out transitions; exact words and "
                "the share naming an object on the table, for the greedy words, the likeliest candidate the absent output "
                "finds present (else the greedy words), the same rule with the table's true object list (a perfect detector), "
                "likelihood + log P(present) (without the absent output: + the policy's log-probability of its argmax pick "
                "and place), and any candidate (best of K / any on the table); in brackets the letter families' exact.",
                "", header("run", "greedy exact / on table (letters)", "likelihood if present", "likelihood if on table",
                           "policy + likelihood", "detector on the candidates: accuracy, present found, absent found",
                           "best of K / any on table")]
        def cell(p):   # exact / on the table (the letter families' exact)
            return f"{f(p['exact'])} / {f(p['on_table'], 2)} ({f(statistics.mean(p['family'][x] for x in letters), 2)})"
        for n in picked:
            h = vw[n]["heldout_k8"]
            lip = h.get("likelihood_if_present")
            d = h.get("present_detector")
            out.append(row(n, cell(h["greedy"]), cell(lip) if lip else "-", cell(h["likelihood_if_on_table"]),
                           f"{f(h['policy_plus_likelihood']['exact'])} / {f(h['policy_plus_likelihood']['on_table'], 2)}",
                           f"{f(d['accuracy'], 2)}, {f(d['on_table_found'], 2)}, {f(d['absent_found'], 2)}" if d else "-",
                           f"{f(h['best_of_k']['exact'])} / {f(h['any_on_table'], 2)}"))
    return out + ["", POLICY_WORDS_READING] if POLICY_WORDS_READING else out


def soak(r):
    return [f"### Soak: `{r['command']}` (`results/soak.json`): the quick pipeline {len(r['runs'])} times in one process",
            "Seconds " + " / ".join(f"{x['seconds']:.0f}" for x in r["runs"]) + "; RSS after each run "
            + " / ".join(f"{x['rss_mb']:.0f}" for x in r["runs"]) + f" MB (growth {r['rss_growth_mb']:+.0f} MB); "
            f"same result each run: {r['same_result_each_run']}."]




def best_tokenizers():
    """The highest held-out PSNR of any tokenizer variant trained alone: at the default's 2,000 steps, and at any budget."""
    rows = [(file, name, v) for file in ("tokenizer_budget.json", "tokenizer_screen.json", "tokenizer_stability.json",
                                         "tokenizer_capacity.json", "tokenizer_weighting.json", "tokenizer_kernel.json",
                                         "tokenizer_bits.json", "tokenizer_decoder.json")
            for name, v in (load(file) or {"variants": {}})["variants"].items() if name != "run" and tok_steps(v) >= 2000]
    best = lambda rs: max(rs, key=lambda r: r[2]["psnr"])
    at_default = [r for r in rows if tok_steps(r[2]) == 2000]
    return {**({"2,000 steps": best(at_default)} if at_default else {}), **({"any budget": best(rows)} if rows else {})}


def targets():
    """SPEC section 5 / the issues' targets against the measured values, each with the file it comes from."""
    p, b, bench39 = load("pipeline_default.json"), load(BENCH), load(BENCH_S0_FILE)
    if p is None or b is None:
        return []
    ok = lambda c: "yes" if c else "**no**"
    st, ev, sec = p["stages"], p["eval"], p["seconds"]
    tok, pre = st["tokenizer"], st["planner_pretrain"]
    tokdec = [(load(f"pipeline_{n}.json") or {}).get("stages", {}).get("tokenizer") for _, n in TOKDEC_PAIRS]
    tables = {n: load(f"{n}.json") for n in ("table1", "table1_b12", "table1_lr1e3", "ablations", "budget", "vision", "dagger")}
    t1, t1_today = tables["table1_lr1e3"], load("table1_tokb16.json")   # table 1 at session 27-54's default and today's
    t1_runs = table1_runs_lr1e3() or {}
    t1_seeds = {s: len(seeds_of(t1_runs, s)) for s in (t1["systems"] if t1 and t1_runs else ())}
    older = [(label, n, (tables[n] or {}).get("systems", {}).get("evlp_rsft", {}).get("mean")) for label, n in (
        ("at the planner's peak LR 2e-3, the default until session 27", "table1_b12"),
        ("on the batch-24 schedule, the default until session 22", "table1"))]   # earlier defaults' table 1
    runs = [(f"{n} {k}", v) for n, r in tables.items() if r for k, v in r["runs"].items()]
    best_name, best = max(runs, key=lambda kv: kv[1]["sr_mean"]) if runs else ("-", {"sr_mean": None, "sr_family": {}})
    n_ar = {int(n): v["ar_s"] / v["onepass_s"] for n, v in b["scaling_n"].items()}
    growing = all(n_ar[a] < n_ar[c] for a, c in zip(sorted(n_ar), sorted(n_ar)[1:]))
    quick, loc, intel = load("pipeline_quick.json"), load("pipeline_loc6_amd25.json"), load("pipeline_default_intel.json")
    old = load("pipeline_default_amd28.json")   # session 27-54's default at seed 0: the main job of sessions 28-54
    again = load("pipeline_default_amd31.json")   # the same config and seed from scratch in session 31, another AMD host
    amd47, amp47, bench47 = (load(f"{n}_amd47.json") for n in ("pipeline_default", "pipeline_default_amp", "bench_default"))
    bench65 = load("bench_tokb16_s3_amd65.json")
    amd65 = load("pipeline_default_amd65.json")
    s4 = (load("table1_tokb16.json") or {"runs": {}})["runs"].get("evlp_rsft/seed4")   # trained from scratch there (session 66)
    s4 = s4 if s4 and "2596 MHz" in s4["machine"] else None
    s1_66 = load("pipeline_default_s1_amd66.json")
    amp_runs = lambda i: [(seed, names[i], names[i] and load(f"pipeline_{names[i]}.json")) for seed, *names in AMP_TODAY]
    # AMP_TODAY's columns after float32: autocast (sessions 67-68), ... with 6,200 SFT steps, bfloat16 attention (the
    # default there since session 69), ... with 6,200 SFT steps, with 1,600 pretraining steps, with both
    variants = [[(s, n, r) for s, n, r in amp_runs(i) if r] for i in (1, 2, 3, 4, 5, 6)]
    autocast, autocast_sft, bf16_attn, bf16_sft, bf16_pre, bf16_both = (runs if len(runs) >= 3 else [] for runs in variants)
    amp_seeds = lambda runs: ", ".join(str(s) for s, _, _ in runs)
    amp_files = lambda runs: "pipeline_{" + ",".join(n for _, n, _ in runs) + "}.json"

    def amp_seconds_row(label, runs):   # a targets row of these runs' pipeline seconds ([] until 3 have finished)
        return [(label, "<= 1200 s", " / ".join(f"{r['seconds']['total']:.0f} s" for _, _, r in runs),
                 ok(max(r["seconds"]["total"] for _, _, r in runs) <= 1200), amp_files(runs))] if runs else []

    def amp_sr_row(label, runs):   # ... and of their closed-loop SR
        low = min(min(r["eval"]["sr_family"].values()) for _, _, r in runs) if runs else None
        return [(label, "(same)", f"{pm([r['eval']['sr_mean'] for _, _, r in runs])} (lowest family {low:.2f})",
                 ok(min(r["eval"]["sr_mean"] for _, _, r in runs) >= 0.9), amp_files(runs))] if runs else []

    avx512 = [(label, seed, load(f"pipeline_{n}.json")) for n, label, seed in AMP_SEEDS]   # session 27-54's default there, by seed
    amp48 = [r for label, seed, r in avx512 if r and label != "float32" and seed > 0]
    fp32_48 = [r for label, seed, r in avx512 if r and label == "float32" and seed > 0]
    fp32_512 = [r["eval"] for label, _, r in avx512 if r and label == "float32"]
    amp_sr = [r["eval"] for label, _, r in avx512 if r and label != "float32"]
    same = old is not None and same_run(old, "pipeline_default_amd31.json") is not None
    today = [load(f"pipeline_{b}.json") for _, b in LR_PAIRS]   # session 27-54's default config at seeds 0, 1, 2
    today = today if all(today) else []
    new = [r["eval"]["sr_mean"] for r in today]
    low = min((statistics.mean(r["eval"]["sr_family"][x] for r in today) for x in FAMILIES), default=0)   # seed-mean
    runs5 = [load(f"pipeline_{n}.json") for n in DEFAULT_RUNS]   # ... and at seeds 0-4
    five = [r["eval"]["sr_mean"] for r in runs5] if all(runs5) else []
    low5 = min((statistics.mean(r["eval"]["sr_family"][x] for r in runs5) for x in FAMILIES), default=0) if five else 0
    lp = loc["stages"]["planner_pretrain"] if loc else None
    today5 = [load(f"pipeline_{n}.json") for n in TODAY_RUNS]   # today's default at seeds 0-4 (seed 0: the main job)
    sft5200 = today5[:3]   # ... and at seeds 0-2, session 54's pairs
    bf16 = load("pipeline_default_amd69.json")   # the main job where the default autocasts (session 69)
    rows = [
        ("default pipeline (`python evlp.py`)", "<= 1200 s", f"{sec['total']:.0f} s", ok(sec["total"] <= 1200), "pipeline_default.json"),
        *([("... on a CPU with bfloat16 units, where the default autocasts since session 68 (attention too since session 69): "
            "`python evlp.py` on the AMD EPYC @ 2596 MHz with AVX-512 BF16", "<= 1200 s", f"{bf16['seconds']['total']:.0f} s",
            ok(bf16["seconds"]["total"] <= 1200), "pipeline_default_amd69.json")] if bf16 else []),
        *([("... today's default at seeds 3 and 4, from scratch in session 55 (`python evlp.py --name default_sS_amd55 --seed S`)",
            "<= 1200 s", " / ".join(f"{r['seconds']['total']:.0f} s" for r in today5[3:]),
            ok(max(r["seconds"]["total"] for r in today5[3:]) <= 1200), "pipeline_default_s{3,4}_amd55.json")]
          if all(today5[3:]) else []),
        *([("... session 27-54's default (`--tok_batch 64 --sft_steps 3600`), the main job of sessions 28-54 (`python evlp.py` "
            "in session 28)", "<= 1200 s", f"{old['seconds']['total']:.0f} s", ok(old["seconds"]["total"] <= 1200),
            "pipeline_default_amd28.json")] if old else []),
        *([("... that run repeated from scratch in session 31 (`python evlp.py --name default_amd31`"
            + (", every measurement bit-identical" if same else "") + ")", "<= 1200 s", f"{again['seconds']['total']:.0f} s",
            ok(again["seconds"]["total"] <= 1200), "pipeline_default_amd31.json")] if again else []),
        *([("... on the Intel Xeon, session 23's default (peak LR 2e-3)", "<= 1200 s", f"{intel['seconds']['total']:.0f} s",
            ok(intel["seconds"]["total"] <= 1200), "pipeline_default_intel.json")] if intel else []),
        *([(f"... today's default on the AMD EPYC @ 2596 MHz with AVX-512, session 65 (`{amd65['command']}`)", "<= 1200 s",
            f"{amd65['seconds']['total']:.0f} s", ok(amd65["seconds"]["total"] <= 1200), "pipeline_default_amd65.json")]
          if amd65 else []),
        *([("... there at seed 4, session 66: table 1's EVLP RSFT, the first system of `python evlp.py table1_tokb16 --seeds 4`, "
            "every stage from scratch", "<= 1200 s", f"{s4['seconds']:.0f} s", ok(s4["seconds"] <= 1200), "table1_tokb16.json")]
          if s4 else []),
        *([(f"... there at seed 1, session 66 (`{s1_66['command']}`)", "<= 1200 s", f"{s1_66['seconds']['total']:.0f} s",
            ok(s1_66["seconds"]["total"] <= 1200), "pipeline_default_s1_amd66.json")] if s1_66 else []),
        *amp_seconds_row(f"... there with bfloat16 autocast at seeds {amp_seeds(autocast)}, sessions 67-68 (`python evlp.py "
                     "--name default_amp_amd67 --amp true`, `--name default_amp_sS_amd67 --seed S`; session 68's "
                     "default there, attention float32: `python evlp.py --name default_sS_amd68 --seed S`)", autocast),
        *amp_seconds_row(f"... and with the time it saves given to SFT, 6,200 steps (`... --sft_steps 6200`, sessions 67-68), "
                     f"seeds {amp_seeds(autocast_sft)}", autocast_sft),
        *amp_seconds_row(f"... with attention in bfloat16 too, the default there since session 69 (`python evlp.py`, "
                     f"`python evlp.py --name default_sS_amd69 --seed S`), seeds {amp_seeds(bf16_attn)}", bf16_attn),
        *amp_seconds_row(f"... and with 6,200 SFT steps (`python evlp.py --name amp_sft6200_sS_amd69 --seed S --sft_steps "
                     f"6200`, seeds 3-4 as ..._amd70, sessions 69-70), seeds {amp_seeds(bf16_sft)}", bf16_sft),
        *amp_seconds_row(f"... or with 1,600 pretraining steps instead (`python evlp.py --name pre1600_sS_amd70 --seed S "
                     f"--pretrain_steps 1600`, session 70), seeds {amp_seeds(bf16_pre)}", bf16_pre),
        *amp_seconds_row(f"... and with both (`python evlp.py --name pre1600_sft6200_sS_amd70 --seed S --pretrain_steps 1600 "
                     f"--sft_steps 6200`, seeds 3-4 as ..._amd71, sessions 70-71), seeds {amp_seeds(bf16_both)}", bf16_both),
        *([(f"... session 27-54's default on the AMD EPYC @ 2596 MHz with AVX-512, session 47 (`{amd47['command']}`)", "<= 1200 s",
            f"{amd47['seconds']['total']:.0f} s", ok(amd47["seconds"]["total"] <= 1200), "pipeline_default_amd47.json")] if amd47 else []),
        *([(f"... there with bfloat16 autocast (`{amp47['command']}`, not the default)", "<= 1200 s",
            f"{amp47['seconds']['total']:.0f} s", ok(amp47["seconds"]["total"] <= 1200), "pipeline_default_amp_amd47.json")]
          if amp47 else []),
        *([("... float32 there at seeds 1 and 2, sessions 48-49 (`python evlp.py --name default_sS_amd48 --seed S`)",
            "<= 1200 s", " / ".join(f"{r['seconds']['total']:.0f} s" for r in fp32_48),
            ok(max(r["seconds"]["total"] for r in fp32_48) <= 1200), "pipeline_default_s{1,2}_amd48.json")] if fp32_48 else []),
        *([("... bfloat16 autocast there at seeds 1 and 2, session 48 (`python evlp.py --name default_amp_sS_amd48 --amp true --seed S`)",
            "<= 1200 s", " / ".join(f"{r['seconds']['total']:.0f} s" for r in amp48),
            ok(max(r["seconds"]["total"] for r in amp48) <= 1200), "pipeline_default_amp_s{1,2}_amd48.json")] if amp48 else []),
        *([("quick pipeline (`python evlp.py --quick`)", "<= 120 s", f"{quick['seconds']['total']:.0f} s",
            ok(quick["seconds"]["total"] <= 120), "pipeline_quick.json")] if quick else []),
        ("EVLP RSFT closed-loop SR (`python evlp.py`, seed 0)", ">= 0.90 mean, every family >= 0.80",
         f"{ev['sr_mean']:.3f} (lowest family {min(ev['sr_family'].values()):.2f})",
         ok(ev["sr_mean"] >= 0.9 and min(ev["sr_family"].values()) >= 0.8), "pipeline_default.json"),
        *([("... `python evlp.py` on the CPU with bfloat16 units (autocast, attention too, session 69)", "(same)",
            f"{bf16['eval']['sr_mean']:.3f} (lowest family {min(bf16['eval']['sr_family'].values()):.2f})",
            ok(bf16["eval"]["sr_mean"] >= 0.9 and min(bf16["eval"]["sr_family"].values()) >= 0.8),
            "pipeline_default_amd69.json")] if bf16 else []),
        *([("... today's default, three seeds on the AMD (the main job; `python evlp.py --name tokb16_sft5200_sS_amd54 "
            "--seed S --tok_batch 16 --sft_steps 5200` for S = 1, 2, session 54)", "(same)",
            f"{pm([r['eval']['sr_mean'] for r in sft5200])} (lowest family "
            f"{min(statistics.mean(r['eval']['sr_family'][x] for r in sft5200) for x in FAMILIES):.2f})",
            ok(min(r["eval"]["sr_mean"] for r in sft5200) >= 0.9), "pipeline_{default,tokb16_sft5200_s1_amd54,tokb16_sft5200_s2_amd54}.json")]
          if all(sft5200) else []),
        *([("... today's default, five seeds on the AMD (seeds 3 and 4: `python evlp.py --name default_sS_amd55 --seed S`, "
            "session 55; the five-seed section below)", "(same)", f"{pm([r['eval']['sr_mean'] for r in today5])} (lowest "
            f"family {min(statistics.mean(r['eval']['sr_family'][x] for r in today5) for x in FAMILIES):.2f})",
            ok(min(r["eval"]["sr_mean"] for r in today5) >= 0.9), "pipeline_{" + ",".join(TODAY_RUNS) + "}.json")]
          if all(today5) else []),
        *([("... session 27-54's default, three seeds on the AMD (table 1's EVLP RSFT rows, `python evlp.py table1_lr1e3`)", "(same)", f"{statistics.mean(new):.3f} +- "
            f"{statistics.pstdev(new):.3f} (lowest family {low:.2f})", ok(statistics.mean(new) >= 0.9 and low >= 0.8),
            "pipeline_{" + ",".join(b for _, b in LR_PAIRS) + "}.json")] if new else []),
        *([("... session 27-54's default, five seeds on the AMD (seeds 3-4 added in session 43, RSFT vs SFT at five seeds below)",
            "(same)", f"{statistics.mean(five):.3f} +- {statistics.pstdev(five):.3f} (lowest family {low5:.2f})",
            ok(statistics.mean(five) >= 0.9 and low5 >= 0.8), "pipeline_{" + ",".join(DEFAULT_RUNS) + "}.json")] if five else []),
        *([(f"... session 27-54's default at seeds 0-2 on the AVX-512 AMD host, sessions 47-49 (`{amd47['command']}`, "
            "`python evlp.py --name default_sS_amd48 --seed S`: other kernels, other runs)", "(same)",
            f"{pm([e['sr_mean'] for e in fp32_512])} (lowest family {min(min(e['sr_family'].values()) for e in fp32_512):.2f})",
            ok(min(e["sr_mean"] for e in fp32_512) >= 0.9), "pipeline_default_{amd47,s1_amd48,s2_amd48}.json")]
          if len(fp32_512) == 3 else []),
        *([("... with bfloat16 autocast (`--amp true`, not the default) at seeds 0-2 on the AVX-512 AMD host, sessions 47-48",
            "(same)", f"{pm([e['sr_mean'] for e in amp_sr])} (lowest family {min(min(e['sr_family'].values()) for e in amp_sr):.2f})",
            ok(min(e["sr_mean"] for e in amp_sr) >= 0.9), "pipeline_default_amp_{amd47,s1_amd48,s2_amd48}.json")]
          if len(amp_sr) == 3 else []),
        *amp_sr_row(f"... today's default with bfloat16 autocast at seeds {amp_seeds(autocast)} on the AVX-512 AMD host, "
                "sessions 67-68, attention float32 (the default there in session 68)", autocast),
        *amp_sr_row(f"... and with 6,200 SFT steps (`--sft_steps 6200`) at seeds {amp_seeds(autocast_sft)}, sessions 67-68",
                autocast_sft),
        *amp_sr_row(f"... with attention in bfloat16 too (the default there since session 69) at seeds "
                    f"{amp_seeds(bf16_attn)}", bf16_attn),
        *amp_sr_row(f"... and with 6,200 SFT steps at seeds {amp_seeds(bf16_sft)}, sessions 69-70", bf16_sft),
        *amp_sr_row(f"... or with 1,600 pretraining steps instead at seeds {amp_seeds(bf16_pre)}, session 70", bf16_pre),
        *amp_sr_row(f"... and with both at seeds {amp_seeds(bf16_both)}, sessions 70-71", bf16_both),
        *[(f"... {label} (`python evlp.py {n}`)", "(same)", f"{m['mean']:.3f} +- {m['std']:.3f} over {m['n_seeds']} seeds",
           ok(m["mean"] >= 0.9), f"{n}.json") for label, n, m in older if m],
        ("best closed-loop SR of any run", "(same)", f"{f(best['sr_mean'])} ({best_name})",
         ok((best["sr_mean"] or 0) >= 0.9 and min(best["sr_family"].values(), default=0) >= 0.8), f"{best_name.split()[0]}.json"),
        *([("table 1 training seeds per system, today's default", ">= 3",
            ", ".join(f"{s} {v['mean']['n_seeds']}" for s, v in t1_today["systems"].items()),
            ok(min(v["mean"]["n_seeds"] for v in t1_today["systems"].values()) >= 3), "table1_tokb16.json")] if t1_today else []),
        ("... at session 27-54's default", ">= 3", ", ".join(f"{s} {v['mean']['n_seeds']}" for s, v in t1["systems"].items())
         if t1 else "0", ok(t1 and min(v["mean"]["n_seeds"] for v in t1["systems"].values()) >= 3), "table1_lr1e3.json"),
        *([("... with seeds 3 and 4 added (session 45, the five-seed table below)", ">= 3",
            ", ".join(f"{s} {n}" for s, n in t1_seeds.items()), ok(min(t1_seeds.values()) >= 3),
            "table1_lr1e3{,_s34}.json, ablations_lr1e3_s34.json")] if t1_seeds else []),
        ("LFQ tokenizer held-out PSNR / SSIM", ">= 30 dB / 0.95", f"{tok['psnr']:.2f} / {tok['ssim']:.3f}",
         ok(tok["psnr"] >= 30 and tok["ssim"] >= 0.95), "pipeline_default.json"),
        *([("... in the pipeline, 1,400 joint + 600 decoder-alone steps (`--tok_steps 1400 --tok_dec_steps 600`, not "
            "the default), seeds 0-2", "(same)", ", ".join(f"{t['psnr']:.2f} / {t['ssim']:.3f}" for t in tokdec),
            ok(all(t["psnr"] >= 30 and t["ssim"] >= 0.95 for t in tokdec)), "pipeline_tokdec_{amd52,s1_amd53,s2_amd53}.json")]
          if all(tokdec) else []),
        *([(f"... best trained alone at {label} (`{name}`, not the default)", "(same)", f"{v['psnr']:.2f} / {v['ssim']:.3f}",
            ok(v["psnr"] >= 30 and v["ssim"] >= 0.95), file) for label, (file, name, v) in best_tokenizers().items()]),
        ("SigLIP stand-in: caption top-1 of 64", ">= 0.90", f(st["semantic"]["retrieval_top1"]),
         ok(st["semantic"]["retrieval_top1"] >= 0.9), "pipeline_default.json"),
        ("IDM after pretraining vs most frequent action", "above", f"{f(pre.get('idm_exact'))} vs {f(pre.get('idm_most_frequent_baseline'))}",
         ok(pre.get("idm_exact", 0) > pre.get("idm_most_frequent_baseline", 1)), "pipeline_default.json"),
        ("FDM after pretraining vs copying x_t (PSNR)", "above", f"{f(pre.get('fdm_psnr'), 2)} vs {f(pre.get('copy_xt_psnr'), 2)} dB",
         ok(pre.get("fdm_psnr", 0) > pre.get("copy_xt_psnr", 99)), "pipeline_default.json"),
        *([("... with the locality prior (`--query_locality 6`, not in the paper, not the default; AMD)", "above",
            f"{f(lp['fdm_psnr'], 2)} vs {f(lp['copy_xt_psnr'], 2)} dB (after RSFT {f(loc['stages']['planner_rsft']['fdm_psnr'], 2)})",
            ok(lp["fdm_psnr"] > lp["copy_xt_psnr"]), "pipeline_loc6_amd25.json")]
          if loc else []),
        ("8 one-pass samples / 1", "<= 1.3x", f"{b['onepass_8_over_1']:.2f}x", ok(b["onepass_8_over_1"] <= 1.3), BENCH),
        ("AR / one-pass, 8 decoded images, N = 64", ">= 20x", f"{b['ar_over_onepass_8']:.1f}x "
         f"({b['ar_over_onepass_8_before_decoding']:.1f}x before decoding)", ok(b["ar_over_onepass_8"] >= 20), BENCH),
        *([(f"... session 39's bench on session 27-54's weights, the README's until session 54 (`{bench39['command']}`)",
            ">= 20x", f"{bench39['ar_over_onepass_8']:.1f}x ({bench39['ar_over_onepass_8_before_decoding']:.1f}x before "
            "decoding)", ok(bench39["ar_over_onepass_8"] >= 20), BENCH_S0_FILE)] if bench39 else []),
        *([(f"... on the AVX-512 AMD host, session 47 (`{bench47['command']}`)", ">= 20x", f"{bench47['ar_over_onepass_8']:.1f}x "
            f"({bench47['ar_over_onepass_8_before_decoding']:.1f}x before decoding)", ok(bench47["ar_over_onepass_8"] >= 20),
            "bench_default_amd47.json")] if bench47 else []),
        *([(f"... today's default on the AVX-512 AMD host, session 65 (`{bench65['command']}`)", ">= 20x",
            f"{bench65['ar_over_onepass_8']:.1f}x ({bench65['ar_over_onepass_8_before_decoding']:.1f}x before decoding)",
            ok(bench65["ar_over_onepass_8"] >= 20), "bench_tokb16_s3_amd65.json")] if bench65 else []),
        *([("... AR drawing the 8 one after another, as table 6 does (42.64 s = 8 x 5.33 s)", ">= 20x",
            f"{b['ar_sequential_over_onepass_8']:.1f}x", ok(b["ar_sequential_over_onepass_8"] >= 20), BENCH)]
          if "ar_sequential_over_onepass_8" in b else []),
        ("AR / one-pass grows with N", "growing", ", ".join(f"N={n}: {v:.1f}x" for n, v in sorted(n_ar.items())), ok(growing), BENCH),
        ("world steps/s with rendering", ">= 1000", f"{b['env_env_steps_per_s']:.0f}", ok(b["env_env_steps_per_s"] >= 1000), BENCH),
        ("demo collection, episodes/s", ">= 50", f"{b['env_collect_episodes_per_s']:.0f}", ok(b["env_collect_episodes_per_s"] >= 50), BENCH),
        ("dynamic reward per triple", "<= 1 ms", f"{b['reward_ms']:.2f} ms", ok(b["reward_ms"] <= 1), BENCH)]
    where = machine(p) if machine(p) == machine(b) else f"{machine(p)} for the pipeline, {machine(b)} for the bench"
    return ["### Targets at a glance", f"Each measured value is read from the results file named beside it (timings: {where}).", "",
            header("target", "wanted", "measured", "met", "file"), *[row(*r) for r in rows]]


def report():
    """(README's block, RESULTS.md's block): the paper's tables, then every study beyond them."""
    def section(fn, name):   # a section is left out until the command that writes its file has run
        r = load(name)
        return fn(r) if r is not None else []

    def sections(fn, names):   # one study written to several files, e.g. word_errors*.json
        return [section(lambda r, n=n: fn(r, n), n) for n in names]
    paper = [targets(), world(), section(lambda r: pipeline(r, intro=main_intro(r)), "pipeline_default.json"),
             section(lambda r: pipeline(r, "pipeline_default_amd69.json", "The main job on a CPU with bfloat16 units",
                                        main_bf16_intro(r)), "pipeline_default_amd69.json"),
             paired_seeds("Today's default against session 27-54's", TODAY_PAIRS, "sft_steps", TODAY_SEEDS)
             if all(load(f"pipeline_{n}.json") for n in TODAY_RUNS) else [],
             paired_seeds("RSFT against SFT only at today's default", TODAY_SFT_PAIRS, "rl", TODAY_SFT),
             section(lambda r: table1(r, "table1_tokb16.json", "Table 1 at today's default", TABLE1_TOKB16)
                     + [""] + against_before(r, table1_runs_lr1e3()), "table1_tokb16.json"),
             section(host_check_s3, "table1_tokb16_s3_amd2596.json"),
             section(host_check_s4, "table1_tokb16.json"),
             amp_today(),
             section(lambda r: ablations(r, "ablations_tokb16.json", "Ablations at today's default", ABLATIONS_TOKB16)
                     + [""] + against_before(r, ablation_runs_lr1e3(), "A_full",
                                             "the five-seed ablations below"), "ablations_tokb16.json"),
             section(lambda r: table1(r, "table1_lr1e3.json", "Table 1 analog at session 27-54's default", TABLE1_LR1E3),
                     "table1_lr1e3.json"),
             section(lambda r: ablations(r, "ablations_lr1e3.json", "Ablations, tables 3 and 4", ABLATIONS_LR1E3),
                     "ablations_lr1e3.json"),
             five_seeds(),
             table1_five_seeds(),
             ablations_five_seeds(),
             section(lambda r: fig6(r, "fig6_amd55.json", FIG6_TODAY), "fig6_amd55.json"),
             section(lambda r: fig6(r, "fig6_lr1e3.json", FIG6_LR1E3), "fig6_lr1e3.json"),
             section(lambda r: compressibility(r, "compressibility_tokb16.json", COMPRESS_TODAY), "compressibility_tokb16.json"),
             section(lambda r: compressibility(r, "compressibility_lr1e3.json", COMPRESS_LR1E3), "compressibility_lr1e3.json"),
             section(lambda r: bench(r, BENCH, intro=BENCH_TODAY), BENCH)]
    studies = [section(lambda r: pipeline(r, "pipeline_default_intel.json", "The main job on the Intel machine", MAIN_INTEL),
                       "pipeline_default_intel.json"),
               section(lambda r: table1(r, "table1_b12.json", "Table 1 analog at the planner's peak LR 2e-3", TABLE1_B12),
                       "table1_b12.json"),
               section(lambda r: table1(r, "table1.json", "Table 1 analog on the batch-24 schedule", TABLE1_B24), "table1.json"),
               section(lambda r: ablations(r, "ablations_b12.json", "Ablations at the planner's peak LR 2e-3", ABLATIONS_B12),
                       "ablations_b12.json"),
               section(lambda r: ablations(r, "ablations.json", "Ablations on the batch-24 schedule"), "ablations.json"),
               section(lambda r: pipeline(r, "pipeline_default_semwarm3.json", "The default before the semantic warmup moved",
                                          PIPELINE_W3), "pipeline_default_semwarm3.json"),
               section(lambda r: pipeline(r, "pipeline_default_amd24.json", "Session 24's default on the AMD machine", PIPELINE_AMD24),
                       "pipeline_default_amd24.json"),
               section(lambda r: pipeline(r, "pipeline_loc6_amd25.json", "The locality prior in the whole pipeline", PIPELINE_LOC6),
                       "pipeline_loc6_amd25.json"),
               section(lambda r: pipeline(r, "pipeline_lr1e3_amd25.json", "Half the planner's peak LR at batch 12", PIPELINE_LR1E3),
                       "pipeline_lr1e3_amd25.json"),
               paired_seeds("The planner's peak LR at batch 12", LR_PAIRS, "lr", LR_SEEDS),
               section(lambda r: pipeline(r, "pipeline_et01_amd27.json", "A softer LFQ entropy temperature in the whole pipeline",
                                          PIPELINE_ET01), "pipeline_et01_amd27.json"),
               paired_seeds("The softer LFQ entropy temperature", ET_PAIRS, "entropy_temp", ET_SEEDS),
               section(lambda r: pipeline(r, "pipeline_regsem_s0.json", "A semantic stand-in that names each object",
                                          PIPELINE_REGSEM), "pipeline_regsem_s0.json"),
               paired_seeds("The semantic stand-in that names each object", REG_PAIRS, "sem_region_weight", REG_SEEDS),
               section(oracle_actor, "oracle_actor_regsem.json"),
               paired_seeds("The policy trained on the planner's subgoals", PGEN_PAIRS, "policy_goal",
                            PGEN_SEEDS + PGEN_READING, before="true", policy=True),
               paired_seeds("The policy trained on a mix of true frames and its planner's subgoals", PMIX_PAIRS,
                            "policy_goal", PMIX_SEEDS + PMIX_READING, before="true", policy=True),
               policy_variants(),
               section(retry, "retry.json"), section(step_errors, "step_errors.json"),
               section(lambda r: step_errors(r, "step_errors_pgen.json", "Each step again, with the policy trained on the "
                                             "planner's subgoals", STEP_ERRORS_PGEN), "step_errors_pgen.json"),
               section(lambda r: step_errors(r, "step_errors_pmix.json", "Each step with the policy trained on a mix of "
                                             "true frames and subgoals", STEP_ERRORS_PMIX), "step_errors_pmix.json"),
               section(lambda r: step_errors(r, "step_errors_maskgit.json", "Each step of the one-pass head's and MaskGIT's "
                                             "systems", STEP_ERRORS_MASKGIT, MASKGIT_GROUPS), "step_errors_maskgit.json"),
               section(lambda r: step_errors(r, "step_errors_budget.json", "Each step after 3x the last planner stage",
                                             STEP_ERRORS_BUDGET, BUDGET_GROUPS), "step_errors_budget.json"),
               section(lambda r: retry(r, "retry_pgen.json", "The retry rule with the policy trained on the planner's "
                                       "subgoals", RETRY_PGEN), "retry_pgen.json"),
               section(lambda r: retry(r, "retry_pmix.json", "The retry rules with the policy trained on a mix of true "
                                       "frames and subgoals", RETRY_PMIX), "retry_pmix.json"),
               section(lambda r: pipeline(r, "pipeline_maskgit8_s0.json", "MaskGIT-style decoding, the multi-step reference, "
                                          "trained", PIPELINE_MASKGIT), "pipeline_maskgit8_s0.json"),
               section(lambda r: pipeline(r, "pipeline_maskgit8_s1.json", "MaskGIT-style decoding at seed 1",
                                          PIPELINE_MASKGIT_S1), "pipeline_maskgit8_s1.json"),
               section(lambda r: pipeline(r, "pipeline_maskgit8_s2.json", "MaskGIT-style decoding at seed 2",
                                          PIPELINE_MASKGIT_S2), "pipeline_maskgit8_s2.json"),
               cpu_kinds(),
               amp_seeds(),
               section(lambda r: step_errors(r, "step_errors_amd48.json", "Each step of the float32 and autocast runs on the "
                                             "AVX-512 host", STEP_ERRORS_AMD48, AMD48_GROUPS), "step_errors_amd48.json"),
               *sections(swap, ("swap_policy_amd48_s0.json", "swap_policy_amd48_s1.json")),
               section(verify_subgoals, "verify_subgoals.json"),
               sft_idm(),
               section(verify_words, "verify_words.json"),
               section(policy_words, "policy_words.json"),
               section(lambda r: pipeline(r, "pipeline_default_amd65.json", "Today's main job on the AVX-512 AMD host",
                                          main_amd65_intro()), "pipeline_default_amd65.json"),
               section(lambda r: bench(r, "bench_tokb16_s3_amd65.json", "Sampling cost at today's default on the AVX-512 AMD "
                                       "host", BENCH_AMD65), "bench_tokb16_s3_amd65.json"),
               section(lambda r: bench(r, "bench_default_amd47.json", "Sampling cost on the AVX-512 AMD host", BENCH_AMD47),
                       "bench_default_amd47.json"),
               section(profile_flops, "profile_flops.json"),
               section(lambda r: profile_flops(r, "profile_flops_amd55.json", "pipeline_default.json", "session 55",
                                               PROFILE_FLOPS_TODAY), "profile_flops_amd55.json"),
               section(lambda r: bench(r, BENCH_S0_FILE, "Sampling cost with session 27-54's default weights (the README's bench "
                                       "in sessions 39-54)", BENCH_S0), BENCH_S0_FILE),
               section(lambda r: bench(r, BENCH_AMD24, "Sampling cost with session 24's default weights (the README's bench in "
                                       "sessions 27-38)", BENCH_AMD), BENCH_AMD24),
               section(lambda r: bench(r, "bench.json", "Sampling cost on the Intel machine, timed one after another",
                                       BENCH_INTEL), "bench.json"),
               section(lambda r: pipeline(r, "pipeline_default_b24.json", "The batch-24 default", PIPELINE_B24), "pipeline_default_b24.json"),
               section(lambda r: pipeline(r, "pipeline_default_b12_s22a.json", "The batch-12 default before each stage reseeded",
                                          PIPELINE_S22A), "pipeline_default_b12_s22a.json"),
               section(lambda r: fig6(r, intro=LR2_AT), "fig6.json"),
               section(lambda r: compressibility(r, intro=LR2_AT), "compressibility.json"),
               section(lambda r: fig6(r, "fig6_semwarm3.json", W3_AT), "fig6_semwarm3.json"),
               section(lambda r: compressibility(r, "compressibility_semwarm3.json", W3_AT), "compressibility_semwarm3.json"),
               section(lambda r: fig6(r, "fig6_b24.json", B24_AT), "fig6_b24.json"),
               section(lambda r: compressibility(r, "compressibility_b24.json", B24_AT), "compressibility_b24.json"),
               section(rl_objective, "rl_objective.json"), last_stage_lr(), section(budget, "budget.json"), section(vision, "vision.json"),
               *sections(word_errors, [f"word_errors{k}.json" for k in ("", "_wide", "_adapter", "_group1", "_caption", "_budget", "_train", "_regsem",
                                                                "_amd54", "_amd54_train")]),
               section(letter_probe, "letter_probe.json"), section(letter_sft, "letter_sft.json"),
               section(pretrain_signal, "pretrain_signal.json"),
               section(lambda r: pretrain_signal(r, "pretrain_copy.json", "What keeps the FDM from reading x_t?", PRETRAIN_COPY),
                       "pretrain_copy.json"),
               section(lambda r: pretrain_signal(r, "pretrain_locality.json", "Does a locality prior let the FDM copy x_t?",
                                                 PRETRAIN_LOCALITY), "pretrain_locality.json"),
               section(lambda r: pretrain_signal(r, "pretrain_copyhead.json", "Does a copy prior in the head let the FDM beat "
                                                 "copying x_t?", PRETRAIN_COPYHEAD), "pretrain_copyhead.json"), section(dagger, "dagger.json"), *sections(swap, ("swap_policy.json", "swap_policy_batch12.json")),
               *sections(subgoal_regions, ("subgoal_regions.json", "subgoal_regions_b12.json", "subgoal_regions_maskgit.json")),
               section(ar_exposure, "ar_exposure.json"),
               section(word_policy, "word_policy.json"),
               section(lambda r: table1(r, "language_policy.json", "Longer policies: table 1's systems at 3x the policy steps",
                                        LANGUAGE_POLICY), "language_policy.json"),
               section(tokenizer_budget, "tokenizer_budget.json"), section(tokenizer_screen, "tokenizer_screen.json"),
               section(tokenizer_stability, "tokenizer_stability.json"), section(tokenizer_capacity, "tokenizer_capacity.json"),
               section(tokenizer_weighting, "tokenizer_weighting.json"), section(tokenizer_kernel, "tokenizer_kernel.json"),
               section(tokenizer_bits, "tokenizer_bits.json"), section(tokenizer_decoder, "tokenizer_decoder.json"),
               section(tokenizer_batch, "tokenizer_batch.json"),
               section(lambda r: pipeline(r, "pipeline_tokb16_amd53.json", "A quarter of the tokenizer's batch in the whole "
                                          "pipeline", PIPELINE_TOKB16), "pipeline_tokb16_amd53.json"),
               paired_seeds("A quarter of the tokenizer's batch", TOKB16_PAIRS, "tok_batch", TOKB16_SEEDS, before=64),
               section(lambda r: pipeline(r, "pipeline_tokb16_sft5200_amd54.json", "The quarter batch's time given to SFT",
                                          PIPELINE_SFT5200), "pipeline_tokb16_sft5200_amd54.json"),
               paired_seeds("The quarter batch's time given to SFT", SFT5200_PAIRS, "sft_steps", SFT5200_SEEDS),
               paired_seeds("More SFT steps at the quarter batch", SFTSTEPS_PAIRS, "sft_steps", SFTSTEPS_SEEDS),
               section(lambda r: pipeline(r, "pipeline_tokdec_amd52.json", "The decoder trained alone in the whole pipeline",
                                          PIPELINE_TOKDEC), "pipeline_tokdec_amd52.json"),
               paired_seeds("The decoder trained alone", TOKDEC_PAIRS, "tok_dec_steps", TOKDEC_SEEDS, before=0),
               section(semantic_schedule, "semantic_schedule.json"), section(semantic_steps, "semantic_steps.json"), section(semantic_swap, "semantic_swap.json"),
               section(subgoal_spread, "subgoal_spread.json"),
               section(soak, "soak.json")]
    return tuple("\n\n".join("\n".join(p) for p in parts if p) for parts in (paper, studies))


def write_block(path, text):
    """Replace the generated block of `path` (between BEGIN and END) with `text`; the rest is hand-written."""
    doc = open(path).read()
    if BEGIN not in doc or END not in doc:
        sys.exit(f"{path} has no {BEGIN} ... {END} block to replace")
    head, rest = doc.split(BEGIN, 1)
    open(path, "w").write(head + BEGIN + "\n" + text + "\n" + END + rest.split(END, 1)[1])
    print(f"{path} results block rewritten from results/*.json")


if __name__ == "__main__":
    paper, studies = report()
    if "--write" not in sys.argv:
        print(paper + "\n\n" + studies)
        sys.exit()
    write_block("README.md", paper)
    write_block("RESULTS.md", studies)
