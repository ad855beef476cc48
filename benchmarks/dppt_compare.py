"""DPPT against PPO and SAC on SMC/ThrowBandit-v0 through the zoo's compare: success against trials (issue 13).

    python benchmarks/dppt_compare.py [--jobs 2] [-f logs/dppt_compare] [--no-write]

The runs are those of

    smc-zoo compare --algos ppo sac --envs SMC/ThrowBandit-v0 --seeds 3 --eval-freq 30 --eval-episodes 20 -n 18000
    smc-zoo compare --algos dppt --envs SMC/ThrowBandit-v0 --seeds 3 --eval-freq 30 --eval-episodes 20 -n 1800

(resumable: finished runs in the log folder are kept; their run.json and evaluations.npz are copied
to benchmarks/results/dppt_compare/, committed, and restored from there in a fresh checkout). The
baselines get 18,000 trials (100x DPPT's 180), DPPT 1,800 (10x: its pixel trials cost more, and a
shorter budget can only hurt it); the same checkpoint grid (every 30 trials, 20 evaluation throws
on the zoo's evaluation seeds, the deterministic action) and the zoo entries of zoo/hyperparams/:
DPPT from the image with the qualitative category; PPO and SAC from the state observation with the
terminal reward (minus the landing distance), which tell them more. PPO's settings are tuned on this
bandit (`smc-zoo tune`, 16 trials of 6,000 steps, seed 500: zoo/hyperparams/ppo.yml says how); SAC's
are those tuned on ArmDynamicsBandit (not re-tuned: one 18,000-trial run takes 26 minutes of a core).
PPO's runs with the ArmDynamicsBandit settings it had before are kept as a row of their own.
DPPT starts from the pretraining benchmarks/dppt_throw.py keeps for the same
seed (benchmarks/data, not committed) where it is there, else pretrains (same settings either way).

Reported: the success rate (the ball rests in the red bin) after 180, 1,800 and 18,000 trials, the
mean over seeds with a 95% bootstrap interval; the trials each baseline needs to reach DPPT's
success at 180 trials (the first checkpoint at or above it, per seed; a seed that never does counts
at the budget, a lower bound) and its ratio to 180. Goal (issue 13): at least 10x.
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402
from dppt_throw import pretrained_path  # noqa: E402
from fair_headline import bootstrap_mean, copy_results, load_run, measured_days  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
START, END = "<!-- bench-dppt-compare:start -->", "<!-- bench-dppt-compare:end -->"
ENV = "SMC/ThrowBandit-v0"
BUDGETS = {"dppt": 1_800, "ppo": 18_000, "sac": 18_000}
ALGOS = list(BUDGETS)
SEEDS = [0, 1, 2]
EVAL_FREQ, EVAL_EPISODES = 30, 20
CHECKPOINTS = (180, 1_800, 18_000)
DPPT_TRIALS = 180
GOAL_RATIO = 10.0
RESULTS = os.path.join(ROOT, "benchmarks", "results", "dppt_compare")
# PPO's runs with the settings it had before it was tuned on this bandit (ArmDynamicsBandit's), measured 2026-12-18 to
# 2026-12-22 and kept for the table: they end higher after 18,000 trials than the tuned ones, which learn faster early.
BEFORE_TUNING = os.path.join(ROOT, "benchmarks", "results", "dppt_compare_ppo_before_tuning")
PPO_BEFORE_TUNING = "ppo (ArmDynamicsBandit settings)"
PLOT = os.path.join(ROOT, "docs", "images", "bench_dppt_compare.png")


def run(log_folder: str, jobs: int) -> dict[str, list[dict]]:
    """Every run of the comparison (made, resumed or restored), loaded: algo -> per-seed checkpoints."""
    from zoo import compare
    from zoo.train import read_run

    runs = [spec for algo in reversed(ALGOS) if algo != "dppt" for spec in compare.plan([algo], [ENV], SEEDS, BUDGETS[algo], EVAL_FREQ, EVAL_EPISODES)]
    for seed in SEEDS:  # DPPT starts from the pretraining the DPPT benchmark keeps for the same seed, where it is there
        pretrained = os.path.relpath(pretrained_path(ENV, "dppt", seed), ROOT)  # relative: main() works in ROOT
        stored = read_run(os.path.join(RESULTS, "dppt", f"{ENV.replace('/', '-')}_seed{seed}")) or {}
        used = os.path.isfile(pretrained) or (stored.get("run") or {}).get("hyperparams", {}).get("pretrained") == pretrained
        hyperparams = {"pretrained": pretrained} if used else {}  # a committed run keeps its settings in a fresh checkout
        runs += compare.plan(["dppt"], [ENV], [seed], BUDGETS["dppt"], EVAL_FREQ, EVAL_EPISODES, hyperparams)
    copy_results(RESULTS, log_folder, runs, only_missing=True)
    compare.run_all(runs, log_folder, "local", jobs, None, True, False, 1)
    copy_results(log_folder, RESULTS, runs)
    loaded: dict[str, list[dict]] = {algo: [] for algo in ALGOS}
    for spec in runs:
        loaded[spec.algo].append(load_run(log_folder, spec))
    if os.path.isdir(BEFORE_TUNING):
        loaded[PPO_BEFORE_TUNING] = [load_run(BEFORE_TUNING, spec) for spec in runs if spec.algo == "ppo"]
    return loaded


def success_at(run: dict, trials: int) -> float | None:
    """The success rate at the last checkpoint at or before `trials` (None: beyond the run's budget)."""
    if trials > run["budget"]:
        return None
    inside = np.flatnonzero(run["steps"] <= trials)
    return float(run["success"][inside[-1]]) if len(inside) else 0.0


def trials_to(run: dict, level: float) -> tuple[int, bool]:
    """(trials at the first checkpoint with success >= level, reached); the budget if never."""
    hits = np.flatnonzero(run["success"] >= level)
    return (int(run["steps"][hits[0]]), True) if len(hits) else (int(run["budget"]), False)


def plot(results: dict[str, list[dict]], rng: np.random.Generator, path: str = PLOT, title: str | None = None,
         ylabel: str = "throws in the red bin (20 evaluation throws)", marks: tuple[int, ...] = CHECKPOINTS, log_x: bool = True) -> None:
    """Success against trials, one curve per algorithm: the mean over seeds and its 95% bootstrap band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4))
    colours = dict(zip(results, ["tab:blue", "tab:orange", "tab:green", "tab:red"]))
    for algo, runs in results.items():
        steps = runs[0]["steps"]
        success = np.array([r["success"][: len(steps)] for r in runs])
        bands = np.array([bootstrap_mean(success[:, column], rng) for column in range(success.shape[1])])
        axis.plot(steps, bands[:, 0], color=colours[algo], label=f"{algo} ({len(runs)} seeds)")
        axis.fill_between(steps, bands[:, 1], bands[:, 2], color=colours[algo], alpha=0.15)
    for trials in marks:
        axis.axvline(trials, color="grey", linestyle=":", linewidth=0.8)
    if log_x:
        axis.set_xscale("log")
    axis.set_xlabel("bandit trials" + (" (log scale)" if log_x else ""))
    axis.set_ylabel(ylabel)
    axis.set_ylim(0, 1)
    axis.set_title(title or "ThrowBandit: DPPT from pixels against PPO and SAC from the state (95% bootstrap bands)", fontsize=9)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    plt.close(figure)


def section(results: dict[str, list[dict]], rng: np.random.Generator) -> str:
    level = float(np.mean([success_at(r, DPPT_TRIALS) for r in results["dppt"]]))
    rows, ratios = [], []
    for algo, runs in results.items():
        cells = []
        for trials in CHECKPOINTS:
            values = [success_at(r, trials) for r in runs]
            if None in values:
                cells.append("- (beyond its budget)")
                continue
            mean, low, high = bootstrap_mean(np.array(values), rng)
            cells.append(f"{100 * mean:.0f}% [{100 * low:.0f}, {100 * high:.0f}]")
        if algo == "dppt":
            reach = f"{DPPT_TRIALS} (by definition)"
        else:
            reached = [trials_to(r, level) for r in runs]
            counts = np.array([count for count, _ in reached])
            hits = sum(ok for _, ok in reached)
            ratio = counts.mean() / DPPT_TRIALS
            ratios.append((ratio, hits < len(reached)))
            reach = (f"{', '.join(f'{c:,}' + ('' if ok else '+') for c, ok in reached)} (mean {counts.mean():,.0f}"
                     f"{'' if hits == len(reached) else ', a lower bound'}; {ratio:.0f}x)")
        rows.append(f"| {algo} | {' | '.join(cells)} | {reach} |")
    best, bound = min(ratios) if ratios else (float("nan"), False)
    met = "met" if best >= GOAL_RATIO else "**missed**"
    return "\n".join([
        START,
        "## DPPT against PPO and SAC on ThrowBandit",
        "",
        f"Measured {measured_days(results, ALGOS)} by `python benchmarks/dppt_compare.py` (the runs of `smc-zoo compare --algos "
        f"ppo sac --envs {ENV} --seeds 3 --eval-freq {EVAL_FREQ} --eval-episodes {EVAL_EPISODES} -n 18000`, and the same for dppt "
        "with `-n 1800`; every run's `run.json` and "
        "`evaluations.npz` in benchmarks/results/dppt_compare/). PPO and SAC: 18,000 trials (100x DPPT's 180); DPPT: 1,800 (its "
        "pixel trials cost more; a shorter budget can only hurt it). A checkpoint every "
        f"{EVAL_FREQ} trials with {EVAL_EPISODES} evaluation throws (the zoo's evaluation seeds, the deterministic action), seeds 0-2. "
        "DPPT sees the image and gets the qualitative category; PPO and SAC see the state and get minus the landing distance, "
        "which tell them more. PPO's settings are tuned on this bandit (`smc-zoo tune`, 16 trials of 6,000 steps, seed 500, "
        f"2026-12-22; the row `{PPO_BEFORE_TUNING}` is its runs with the settings it had before, kept in "
        f"benchmarks/results/{os.path.basename(BEFORE_TUNING)}/); "
        "SAC's are those tuned on ArmDynamicsBandit (not re-tuned: one run takes 26 minutes of a core). Cells: success rate, mean over seeds [95% bootstrap "
        "interval]. Last column: the trials each baseline needs to reach DPPT's success after 180 trials "
        f"({100 * level:.0f}%), per seed (`+`: not reached within the budget). Goal: at least {GOAL_RATIO:.0f}x fewer trials for "
        f"DPPT than the best baseline: {met} ({'at least ' if bound else ''}{best:.0f}x).",
        "",
        "| algorithm | after 180 trials | after 1,800 | after 18,000 | trials to DPPT's 180-trial success |",
        "|---|---:|---:|---:|---|",
        *rows,
        "",
        f"![DPPT against PPO and SAC](images/{os.path.basename(PLOT)})",
        END,
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("-f", "--log-folder", default=os.path.join("logs", "dppt_compare"))
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    log_folder = os.path.abspath(args.log_folder)
    os.chdir(ROOT)  # the runs' settings name the pretraining files relative to the checkout
    results = run(log_folder, args.jobs)
    plot(results, np.random.default_rng(0))
    text = section(results, np.random.default_rng(0))
    print(text)
    if not args.no_write:
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
