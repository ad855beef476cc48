"""The deep predictive policy on SMC/HandEyeReachBandit-v0 from the head camera's image: issue 13's second task.

    python benchmarks/dppt_hand_eye.py [--seeds 0 1 2] [--trials 180] [--variants dppt rwr ppo reps-dual state raw raw-rwr trials] [--jobs 2]
                                       [--no-write] [--from-results]
    python benchmarks/dppt_hand_eye.py --variants dppt --search-seeds 100 101 102 103 104 105 106

The same protocol as benchmarks/dppt_throw.py (its run_variant does the work), on the reaching
task of thesis paper B turned into a bandit: one image of the scene, then the whole open-loop
50 x 4 trajectory of joint increments; the qualitative category of the final image-plane distance
between the hand's marker and the target (3: within 3 px, 2: within 9 px, 1: within 24 px, else 0).
Pretraining: 5,000 reaches of `HandEyeReachExpert` and 2,000 labeled images (`smc-envs dataset
--env SMC/HandEyeReach-v0 -n 5000 --labeled 2000 --seed 0`), made once. Per seed and variant
(`dppt`, `rwr`, `ppo`, `reps-dual`, `state`: the target's true 3-D position, `raw`: no VAE, `raw-rwr`: no VAE with RWR,
`trials`: dppt with std_schedule="trials", the default before 2026-12-24),
every 30 trials, 50 reaches at held-out targets (seeds 710000-710049) with the mean latent.
`--search-seeds`: the spread over search seeds on the same pretrainings, as in dppt_throw.py
(docs/images/bench_dppt_hand_eye_spread.png).

Goal (set here, before the first measurement, 2026-12-18): at least 80% of the reaches "good" or
better (within 9 px of the target in the 64x64 image) after at most 180 trials on every seed; the
fraction "excellent" (within 3 px) is reported beside it. Numbers: benchmarks/results/dppt_hand_eye.json,
each run dated; a run of some `--variants` replaces only their runs.
"""

from __future__ import annotations

import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402
from dppt_throw import (EVAL_EVERY, EVAL_SEEDS, ROOT, VARIANTS, benchmark_parser, measured_dates, plot_curves, plot_spread,  # noqa: E402
                        run_variants, spread_paragraph, spread_summaries, store_runs, store_spread)

START, END = "<!-- bench-dppt-hand-eye:start -->", "<!-- bench-dppt-hand-eye:end -->"
BANDIT = "SMC/HandEyeReachBandit-v0"
RESULTS = os.path.join(ROOT, "benchmarks", "results", "dppt_hand_eye.json")
CURVES_PLOT = os.path.join(ROOT, "docs", "images", "bench_dppt_hand_eye_curves.png")
SPREAD_PLOT = os.path.join(ROOT, "docs", "images", "bench_dppt_hand_eye_spread.png")
GOAL = 0.8  # of the reaches "good" or better (within 9 px)


def section(results: list[dict], seeds: list[int], trials: int, conditions: str = "", spread: list[dict] | None = None) -> str:
    rows = []
    for variant in VARIANTS:
        runs = sorted((r for r in results if r["variant"] == variant), key=lambda r: r["seed"])
        if not runs:
            continue
        good = [r["good"][-1] for r in runs]
        excellent = [r["excellent"][-1] for r in runs]
        met = "yes" if min(good) >= GOAL else "**no**"
        rows.append(f"| {variant} | {', '.join(f'{100 * g:.0f}%' for g in good)} | {100 * np.mean(good):.0f}% | "
                    f"{', '.join(f'{100 * e:.0f}%' for e in excellent)} | {np.mean([r['category'][-1] for r in runs]):.2f} | "
                    f"{100 * np.mean([r['good'][0] for r in runs]):.0f}% | {np.mean([r['pretraining_s'] for r in runs]) / 60:.1f} | "
                    f"{np.mean([r['search_s'] for r in runs]) / 60:.1f} | {met if variant == 'dppt' else '-'} |")
    dppt = [r for r in results if r["variant"] == "dppt"]
    report = dppt[0]["report"] if dppt else {}
    return "\n".join([
        START,
        "## Deep predictive policy on HandEyeReachBandit (the second task)",
        "",
        f"Measured {measured_dates(results)} by `python benchmarks/dppt_hand_eye.py --seeds {' '.join(map(str, seeds))} "
        f"--trials {trials} [--variants ...]`, with the protocol of the ThrowBandit benchmark above: 5,000 expert reaches (`HandEyeReachExpert`, "
        "200/200 successful) and 2,000 labeled images pretrain the VAE (50 x 4 trajectories, 5-D latent) and the perception; "
        f"then bandit trials with the qualitative terminal reward; every {EVAL_EVERY} trials, 50 reaches at held-out targets "
        f"(seeds {EVAL_SEEDS.start}-{EVAL_SEEDS.stop - 1}) with the mean latent. `state`: the target's true 3-D position instead "
        f"of the perception; `trials`: `dppt` with the spread narrowing with every trial (`std_schedule=\"trials\"`, the "
        f"default before 2026-12-24); `model`: the search with a GP reward model (`search=\"model\"`, `RewardModelSearch`, "
        f"as on ThrowBandit above). Goal: at least {GOAL:.0%} of the reaches good or better (the marker within 9 px of the target in "
        "the 64x64 image) after at most 180 trials on every seed." + (f" {conditions}" if conditions else ""),
        "",
        f"| variant | good or better after {trials} trials, per seed | mean | excellent (3 px), per seed | mean category (0-3) | "
        "good before the trials | pretraining (min) | trials + evaluations (min) | goal met |",
        "|---|---|---:|---|---:|---:|---:|---:|:---:|",
        *rows,
        *spread_paragraph(spread or [], "benchmarks/dppt_hand_eye.py", "reaches good or better", GOAL),
        *(["", f"![DPPT on HandEyeReachBandit over search seeds](images/{os.path.basename(SPREAD_PLOT)})"] if spread else []),
        "",
        (f"Pretraining of `dppt` seed 0: the VAE's reconstruction RMS {report.get('vae_rmse', float('nan')):.4f} action units; "
         f"the perception's keypoint RMS error {report.get('keypoint_rmse', float('nan')):.3f} (keypoint units, [-1, 1] over the "
         "image: 1 unit is 32 px)."),
        "",
        f"![DPPT on HandEyeReachBandit](images/{os.path.basename(CURVES_PLOT)})",
        END,
    ])


def main(argv: list[str] | None = None) -> int:
    parser = benchmark_parser(__doc__)
    parser.add_argument("--conditions", default="", help="a sentence on the run's conditions (kept in the results), e.g. what else ran")
    args = parser.parse_args(argv)
    if args.from_results:
        with open(RESULTS) as handle:
            stored = json.load(handle)
        if args.conditions:
            stored["conditions"] = args.conditions
            with open(RESULTS, "w") as handle:
                json.dump(stored, handle, indent=1)
    elif args.search_seeds:
        stored = store_spread(RESULTS, run_variants(BANDIT, args.seeds, args.variants, args.trials, args.jobs, args.search_seeds))
    else:
        stored = store_runs(RESULTS, run_variants(BANDIT, args.seeds, args.variants, args.trials, args.jobs), args.seeds, args.trials)
        if args.conditions:
            stored["conditions"] = args.conditions
            with open(RESULTS, "w") as handle:
                json.dump(stored, handle, indent=1)
    plot_curves(stored["runs"], CURVES_PLOT, "reaches within 9 px (50 held-out targets)", key="good")
    spread = spread_summaries(stored, "good", GOAL)
    plot_spread(spread, SPREAD_PLOT, "reaches within 9 px (50 held-out targets)", GOAL)
    text = section(stored["runs"], stored["seeds"], stored["trials"], stored.get("conditions", ""), spread)
    print(text)
    if not args.no_write:
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
