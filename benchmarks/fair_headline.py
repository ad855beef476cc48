"""The headline comparison: GP-MPC against tuned SB3 baselines, steps to 80% success, over fresh seeds.

    python benchmarks/fair_headline.py [--envs SMC/ArmDynamics-v0 SMC/BallBalance-v0] [--jobs 2] [-f logs/headline] [--no-write]

Everything runs through the zoo's `compare` machinery (the runs `smc-zoo compare` makes), in two stages:

1. *Choice of settings* (development seeds 0-2): every baseline runs with its tuned entry of
   `zoo/hyperparams/ALGO.yml` and with the file's `default` entry (the tuned keys put back to the
   default values), on a shorter budget; the variant with the larger area under its success curve
   (mean over seeds and checkpoints; where both stay under 0.1, the larger mean evaluation return
   over the checkpoints) is used in stage 2, and the page says which.
2. *Headline* (fresh seeds): every algorithm, 5 seeds starting at `HEADLINE_SEED_OFFSET`, whose
   evaluation episodes (seeds + 10,000, the zoo's evaluation offset) were never used while the
   agents and envs were developed (development and tuning used seeds 0-2 and their evaluation
   seeds 10,000-10,002; the GP-MPC benchmarks use evaluation seeds 100-102, 500-502, 1000-1009).
   Every algorithm is evaluated on the same checkpoint grid (every `eval_freq` steps, 10 episodes);
   budgets differ only where an algorithm's cost forbids more (GP-MPC's budget is far larger than
   the steps it needs): a longer budget can only help the baselines.

Where an env's setup says so (BallBalance), every headline run stops at its first checkpoint at
80% or more (`--stop-at-success 0.8`): the metric needs nothing after it, and GP-MPC's evaluations
are its largest cost. Each env's part of the report section is rewritten on its own, so
`--envs SMC/BallBalance-v0` leaves the ArmDynamics part as it was measured.

Every finished run's `run.json` and `evaluations.npz` (all that the resume check and this report
read; no models) are copied to `benchmarks/results/headline/`, which is committed: a later run in
a fresh checkout restores them and reruns only what is missing, and a reader can check every
number in the tables against them.

Steps to 80% success: the first checkpoint whose success rate (10 episodes) is at least 0.8. A
seed that never reaches it counts at its budget (so a mean including one is a lower bound, and the
table says how many reached). Intervals: 95% percentile bootstrap over seeds (10,000 resamples);
the ratio's interval resamples the seeds of both algorithms independently.
"""

from __future__ import annotations

import argparse
import datetime
import inspect
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-headline:start -->", "<!-- bench-headline:end -->"
THRESHOLD = 0.8
EVAL_EPISODES = 10
CHECK_SEEDS = [0, 1, 2]
HEADLINE_SEED_OFFSET = 200
HEADLINE_SEEDS = 5
BOOTSTRAP_REPS = 10_000
RESULTS = os.path.join(ROOT, "benchmarks", "results", "headline")  # committed copies of every run's numbers
RESULT_FILES = ("run.json", "evaluations.npz")  # all a finished run's resume check and this report read (no models)


@dataclass
class Setup:
    """One env's comparison: the checkpoint grid and each algorithm's budget."""

    eval_freq: int
    budgets: dict[str, int]  # algo -> headline budget (environment steps)
    check_budgets: dict[str, int]  # baseline -> budget of the settings check
    check_eval_freq: int  # the settings check's checkpoint grid
    stop_at_threshold: bool = False  # headline runs end at their first checkpoint at >= 80% success (`--stop-at-success`)


SETUPS = {
    "SMC/ArmDynamics-v0": Setup(
        eval_freq=500,
        budgets={"gp_mpc": 3000, "sac": 20000, "td3": 20000, "her": 20000, "ppo": 50000},
        check_budgets={"sac": 10000, "td3": 10000, "ppo": 30000},
        check_eval_freq=1000,
    ),
    # SAC and TD3 at 15,000 steps: the settings check (same budget) has tuned SAC at >= 80% success by 3,000 steps.
    # Every headline run stops at its first checkpoint at >= 80%: GP-MPC's 10 evaluation episodes cost
    # about 12 minutes a checkpoint here, and steps to 80% need nothing after it.
    "SMC/BallBalance-v0": Setup(
        eval_freq=1500,
        budgets={"gp_mpc": 4500, "sac": 15000, "td3": 15000, "ppo": 60000},
        check_budgets={"sac": 15000, "td3": 15000, "ppo": 30000},
        check_eval_freq=1500,
        stop_at_threshold=True,
    ),
}
BASELINES = ("sac", "td3", "ppo")  # the ones with a tuned and a default variant


def default_overrides(algo: str, env_id: str) -> dict[str, Any]:
    """Hyperparameter overrides that turn the env's tuned entry back into the file's `default` entry."""
    from zoo import registry
    from zoo.hyperparams import get_hyperparams, load_file

    spec = registry.get_available(algo)
    tuned, _ = get_hyperparams(spec.hyperparams_path(), env_id, {})
    default = load_file(spec.hyperparams_path()).get("default", {})
    signature = inspect.signature(spec.load_class().__init__).parameters
    overrides = {}
    for key, value in tuned.items():
        if key == "n_timesteps":
            continue
        if key in default:
            if default[key] != value:
                overrides[key] = default[key]
        elif key in signature and signature[key].default is not inspect.Parameter.empty:
            overrides[key] = signature[key].default  # a key only the tuned entry sets: the library default
    return overrides


def run_compare(log_folder: str, algo: str, env_id: str, seeds: list[int], budget: int, eval_freq: int,
                hyperparams: dict[str, Any], env_kwargs: dict[str, Any], jobs: int,
                stop_at_success: float | None = None, results_folder: str | None = None, eval_episodes: int = EVAL_EPISODES,
                files: tuple[str, ...] = RESULT_FILES, progress: bool = False) -> list[dict[str, Any]]:
    """The runs `smc-zoo compare --algos ALGO --envs ENV ...` makes (resumable: finished runs are kept;
    `progress`: the zoo's progress bars).

    With `results_folder`, each finished run's `files` (by default `run.json` and `evaluations.npz`)
    are copied there (committed, so the numbers outlive the log folder), and a run missing from the
    log folder but present there is restored from it instead of being rerun."""
    from zoo import compare

    runs = compare.plan([algo], [env_id], seeds, budget, eval_freq, eval_episodes, hyperparams, env_kwargs,
                        stop_at_success=stop_at_success)
    print(f"[{time.strftime('%H:%M:%S')}] {algo} on {env_id}: seeds {seeds}, {budget} steps, grid {eval_freq} -> {log_folder}", flush=True)
    if results_folder:
        copy_results(results_folder, log_folder, runs, only_missing=True, files=files)
    compare.run_all(runs, log_folder, "local", jobs, None, progress, False, 1)
    if results_folder:
        copy_results(log_folder, results_folder, runs, files=files)
    return [load_run(log_folder, run) for run in runs]


def copy_results(source: str, target: str, runs: list[Any], only_missing: bool = False,
                 files: tuple[str, ...] = RESULT_FILES) -> None:
    """Copy the finished runs' `files` (names or glob patterns) from one folder layout (LOGDIR/ALGO/ENV_seedN) to another."""
    import glob
    import shutil

    from zoo.compare import run_dir_of
    from zoo.train import read_run

    for run in runs:
        source_dir, target_dir = run_dir_of(source, run), run_dir_of(target, run)
        if (read_run(source_dir) or {}).get("status") != "finished" or (only_missing and read_run(target_dir) is not None):
            continue
        os.makedirs(target_dir, exist_ok=True)
        for pattern in files:
            for path in glob.glob(os.path.join(glob.escape(source_dir), pattern)):
                shutil.copyfile(path, os.path.join(target_dir, os.path.basename(path)))


def load_run(log_folder: str, run: Any) -> dict[str, Any]:
    """A finished run's checkpoints: steps, success rate and mean return per checkpoint."""
    from zoo.compare import run_dir_of
    from zoo.train import read_run

    run_dir = run_dir_of(log_folder, run)
    record = read_run(run_dir) or {}
    if record.get("status") != "finished":
        raise RuntimeError(f"run {run_dir} did not finish: {record.get('error')}")
    with np.load(os.path.join(run_dir, "evaluations.npz")) as data:
        steps = data["timesteps"].astype(int)
        success = np.nanmean(data["successes"], axis=1)
        returns = data["results"].mean(axis=1)
    return {"seed": run.seed, "steps": steps, "success": success, "returns": returns, "budget": run.n_timesteps,
            "wall_s": record.get("wall_time_s"), "finished": (record.get("finished_at") or "")[:10]}


def measured_days(results: dict[str, list[dict[str, Any]]], algos: Sequence[str]) -> str:
    """The days the loaded runs of `algos` finished: "2026-12-22" if one day for all, else "dppt 2026-12-24; ppo, sac 2026-12-22"."""
    groups: dict[str, list[str]] = {}
    for algo in algos:
        days = sorted({run["finished"] for run in results.get(algo, []) if run["finished"]})
        if days:
            groups.setdefault(", ".join(days), []).append(algo)
    if len(groups) <= 1:
        return next(iter(groups), datetime.date.today().isoformat())
    return "; ".join(f"{', '.join(names)} {day}" for day, names in groups.items())


def steps_to_threshold(run: dict[str, Any]) -> int | None:
    hits = np.flatnonzero(run["success"] >= THRESHOLD)
    return int(run["steps"][hits[0]]) if len(hits) else None


def success_area(run: dict[str, Any], budget: int) -> float:
    """Mean success rate over the checkpoints up to `budget` (the settings check's score)."""
    inside = run["steps"] <= budget
    return float(np.mean(run["success"][inside]))


def bootstrap_mean(values: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    samples = rng.choice(values, size=(BOOTSTRAP_REPS, len(values))).mean(axis=1)
    return float(values.mean()), float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))


def bootstrap_ratio(numerator: np.ndarray, denominator: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    top = rng.choice(numerator, size=(BOOTSTRAP_REPS, len(numerator))).mean(axis=1)
    bottom = rng.choice(denominator, size=(BOOTSTRAP_REPS, len(denominator))).mean(axis=1)
    ratios = top / bottom
    return float(numerator.mean() / denominator.mean()), float(np.percentile(ratios, 2.5)), float(np.percentile(ratios, 97.5))


def choose_settings(env_id: str, setup: Setup, log_folder: str, jobs: int, only: str | None = None,
                    results_folder: str | None = None) -> dict[str, dict[str, Any]]:
    """Stage 1: tuned or default entry for each baseline, by the success-curve area on the development seeds."""
    choices = {}
    for algo in BASELINES:
        if algo not in setup.budgets or (only is not None and algo != only):
            continue
        budget = setup.check_budgets[algo]
        scores = {}
        overrides = {"tuned": {}, "default": default_overrides(algo, env_id)}
        for variant, hyperparams in overrides.items():
            folder = os.path.join("check", f"{algo}_{variant}")
            runs = run_compare(os.path.join(log_folder, folder), algo, env_id, CHECK_SEEDS, budget, setup.check_eval_freq, hyperparams,
                               {}, jobs, results_folder=results_folder and os.path.join(results_folder, folder))
            scores[variant] = (float(np.mean([success_area(r, budget) for r in runs])), float(np.mean([r["returns"].mean() for r in runs])))
        if max(score[0] for score in scores.values()) >= 0.1:
            best = max(scores, key=lambda v: scores[v])
        else:  # neither succeeds yet at the check's budget: the return curve tells them apart
            best = max(scores, key=lambda v: scores[v][1])
        choices[algo] = {"variant": best, "hyperparams": overrides[best], "scores": scores, "budget": budget}
        print(f"  {algo}: {best} (success area tuned {scores['tuned'][0]:.3f}, default {scores['default'][0]:.3f})", flush=True)
    return choices


def plot(env_id: str, setup: Setup, results: dict[str, list[dict[str, Any]]], path: str) -> None:
    """Success against steps (mean, min-max band); where runs stop at 80%, the fraction of seeds there by then."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    n_seeds = len(next(iter(results.values())))
    for algo, runs in results.items():
        if setup.stop_at_threshold:
            grid = np.arange(0, max(r["budget"] for r in runs) + 1, setup.eval_freq)
            reach = [steps_to_threshold(r) for r in runs]
            reached = [np.mean([s is not None and s <= step for s in reach]) for step in grid]
            ax.step(grid, reached, where="post", label=algo, linewidth=1.6)
            continue
        grid = runs[0]["steps"]
        length = min(len(r["success"]) for r in runs)
        success = np.array([r["success"][:length] for r in runs])
        ax.plot(grid[:length], success.mean(axis=0), label=algo, linewidth=1.6)
        ax.fill_between(grid[:length], success.min(axis=0), success.max(axis=0), alpha=0.15)
    if setup.stop_at_threshold:
        ax.set_ylabel(f"fraction of seeds at >= {THRESHOLD:.0%} success")
        ax.set_title(f"{env_id}: {n_seeds} seeds, each stopped at its first checkpoint at {THRESHOLD:.0%}", fontsize=9)
    else:
        ax.axhline(THRESHOLD, color="grey", linestyle="--", linewidth=1)
        ax.set_ylabel(f"success rate ({EVAL_EPISODES} episodes)")
        ax.set_title(f"{env_id}: mean over {n_seeds} seeds (band: min-max)", fontsize=9)
    ax.set_xscale("symlog", linthresh=setup.eval_freq)
    ax.set_xlabel("environment steps (log scale above the first checkpoint)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def env_markers(env_id: str) -> tuple[str, str]:
    """The markers of one env's part of the headline section (each env is rewritten on its own)."""
    name = env_id.split("/")[1].split("-")[0].lower()
    return f"<!-- bench-headline-{name}:start -->", f"<!-- bench-headline-{name}:end -->"


def env_section(env_id: str, setup: Setup, choices: dict[str, dict[str, Any]], results: dict[str, list[dict[str, Any]]],
                image: str, measured: str) -> list[str]:
    rng = np.random.default_rng(0)
    seeds = [r["seed"] for r in next(iter(results.values()))]
    stop = (f" Every run stops at its first checkpoint at >= {THRESHOLD:.0%} success (`--stop-at-success {THRESHOLD}`), so "
            "the last column is the success at the checkpoint where it stopped." if setup.stop_at_threshold else "")
    lines = [f"### {env_id}", "", measured, "",
             f"Seeds {seeds[0]}-{seeds[-1]} (evaluation seeds {seeds[0] + 10_000}-{seeds[-1] + 10_000}); checkpoints every "
             f"{setup.eval_freq:,} steps, {EVAL_EPISODES} episodes each.{stop}", "",
             "| algorithm | settings | budget | steps to 80% per seed | reached | mean steps [95% CI] | success at the last checkpoint (mean) |",
             "|---|---|---:|---|---:|---|---:|"]
    summary = {}
    for algo, runs in results.items():
        reach = [steps_to_threshold(r) for r in runs]
        counted = np.array([s if s is not None else r["budget"] for s, r in zip(reach, runs)], dtype=float)
        mean, lo, hi = bootstrap_mean(counted, rng)
        reached = sum(s is not None for s in reach)
        summary[algo] = (counted, reached)
        if algo in choices:
            c = choices[algo]
            tuned, default = c["scores"]["tuned"], c["scores"]["default"]
            settings = (f"{c['variant']} entry (check, {c['budget']:,} steps: success area {tuned[0]:.2f} tuned, {default[0]:.2f} default; "
                        f"mean return {tuned[1]:.1f} tuned, {default[1]:.1f} default)")
        elif algo == "her":
            settings = "zoo/hyperparams/her.yml (SAC + HerReplayBuffer, `obs_mode=\"goal\"`)"
        else:
            settings = f"zoo/hyperparams/{algo}.yml"
        per_seed = ", ".join(f"{s:,}" if s is not None else f">{r['budget']:,}" for s, r in zip(reach, runs))
        bound = "" if reached == len(runs) else " (lower bound)"
        final = np.mean([r["success"][-1] for r in runs])
        lines.append(f"| {algo} | {settings} | {runs[0]['budget']:,} | {per_seed} | {reached}/{len(runs)} | "
                     f"{mean:,.0f} [{lo:,.0f}, {hi:,.0f}]{bound} | {final:.0%} |")
    lines.append("")
    if "gp_mpc" in summary:
        ours, ours_reached = summary["gp_mpc"]
        baselines = [a for a in summary if a != "gp_mpc"]
        # the best baseline: most seeds reaching, then fewest mean steps
        best = min(baselines, key=lambda a: (-summary[a][1], summary[a][0].mean()))
        theirs, theirs_reached = summary[best]
        ratio, lo, hi = bootstrap_ratio(theirs, ours, rng)
        caveat = ""
        if theirs_reached < len(theirs):
            caveat = (f" {len(theirs) - theirs_reached} of {len(theirs)} {best} seeds did not reach 80% and count at the budget, "
                      "so the ratio is a lower bound.")
        if ours_reached < len(ours):
            caveat += f" {len(ours) - ours_reached} GP-MPC seeds did not reach 80% and count at GP-MPC's budget."
        if ours_reached == len(ours) and np.all(ours == setup.eval_freq):
            caveat += (" Every GP-MPC seed reached 80% at the first checkpoint after step 0, so GP-MPC's steps are an upper "
                       "bound and so is the ratio's denominator: a finer grid could only raise the ratio.")
        lines.append(f"**GP-MPC needs {ratio:.1f}x fewer environment steps than the best baseline ({best}) to reach 80% "
                     f"success** (95% CI [{lo:.1f}, {hi:.1f}]; {theirs.mean():,.0f} against {ours.mean():,.0f} steps, "
                     f"mean over {len(ours)} seeds).{caveat}")
        lines.append("")
    lines += [f"![success against steps](images/{os.path.basename(image)})", ""]
    return lines


def run_pieces(args: argparse.Namespace) -> int:
    """Only the runs of `--algos` (settings check first for a baseline); a later full run reuses them."""
    seeds = list(range(HEADLINE_SEED_OFFSET, HEADLINE_SEED_OFFSET + HEADLINE_SEEDS))
    for env_id in args.envs:
        setup = SETUPS[env_id]
        env_folder = os.path.join(args.log_folder, env_id.replace("/", "-"))
        results_folder = os.path.join(args.results, env_id.replace("/", "-")) if args.results else None
        for algo in args.algos:
            if algo not in setup.budgets:
                continue
            hyperparams = {}
            if algo in BASELINES:
                hyperparams = choose_settings(env_id, setup, env_folder, args.jobs, only=algo, results_folder=results_folder)[algo]["hyperparams"]
            run_compare(env_folder, algo, env_id, seeds, setup.budgets[algo], setup.eval_freq, hyperparams, {}, args.jobs,
                        THRESHOLD if setup.stop_at_threshold else None, results_folder)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(SETUPS), choices=list(SETUPS))
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (one thread each)")
    parser.add_argument("-f", "--log-folder", default=os.path.join("logs", "headline"))
    parser.add_argument("--algos", nargs="+", default=None, help="only these algorithms' runs, no report (to run pieces in parallel)")
    parser.add_argument("--no-write", action="store_true", help="print the sections instead of writing docs/benchmarks.md")
    parser.add_argument("--results", default=RESULTS,
                        help="folder of the committed run numbers: finished runs are copied there and restored from it "
                             "('' to leave it alone)")
    args = parser.parse_args(argv)
    if args.algos:
        return run_pieces(args)

    headline_seeds = list(range(HEADLINE_SEED_OFFSET, HEADLINE_SEED_OFFSET + HEADLINE_SEEDS))
    sections = [(START, END, "\n".join(method_text(headline_seeds)))]
    for env_id in args.envs:
        started = time.perf_counter()
        setup = SETUPS[env_id]
        env_folder = os.path.join(args.log_folder, env_id.replace("/", "-"))
        results_folder = os.path.join(args.results, env_id.replace("/", "-")) if args.results else None
        choices = choose_settings(env_id, setup, env_folder, args.jobs, results_folder=results_folder)
        results = {}
        for algo, budget in setup.budgets.items():
            hyperparams = choices[algo]["hyperparams"] if algo in choices else {}
            results[algo] = run_compare(env_folder, algo, env_id, headline_seeds, budget, setup.eval_freq, hyperparams, {}, args.jobs,
                                        THRESHOLD if setup.stop_at_threshold else None, results_folder)
        run_minutes = sum((r["wall_s"] or 0.0) for runs in results.values() for r in runs) / 60
        image = os.path.join(ROOT, "docs", "images", f"bench_headline_{env_id.split('/')[1].split('-')[0].lower()}.png")
        plot(env_id, setup, results, image)
        measured = (f"Measured {datetime.date.today().isoformat()} by `python benchmarks/fair_headline.py --envs {env_id} "
                    f"--jobs {args.jobs}` (this call {(time.perf_counter() - started) / 60:.0f} min; the headline runs, reused "
                    f"where finished, took {run_minutes:.0f} min of wall time in all, one thread each, on a shared 2-core machine).")
        start, end = env_markers(env_id)
        sections.append((start, end, "\n".join(env_section(env_id, setup, choices, results, image, measured))))
    for start, end, text in sections:
        if args.no_write:
            print(text)
        else:
            write_section(f"{start}\n{text}\n{end}", start, end)
    return 0


def method_text(headline_seeds: list[int]) -> list[str]:
    """The headline section's opening: how every env's comparison is made."""
    return ["## Headline: GP-MPC against tuned baselines", "",
            "Each env's comparison below runs through the zoo's `compare` (`python benchmarks/fair_headline.py --envs ENV`) "
            "and is rewritten on its own; its first line says when and how long it took.", "",
            "1. *Settings* (development seeds 0-2, a shorter budget): each SB3 baseline with its tuned entry of "
            "`zoo/hyperparams/ALGO.yml` and with the file's `default` entry; the variant with the larger area under its "
            "success curve (where both stay under 0.1: the larger mean evaluation return) goes on to stage 2.",
            f"2. *Headline* (seeds {headline_seeds[0]}-{headline_seeds[-1]}): every algorithm on the same checkpoint grid, "
            f"{EVAL_EPISODES} evaluation episodes each, whose seeds ({headline_seeds[0] + 10_000}-{headline_seeds[-1] + 10_000}) "
            "were never used while the agents and envs were developed (development and tuning: seeds 0-2, evaluation "
            "10,000-10,002; the GP-MPC benchmarks: 100-102, 500-502, 1000-1009). Budgets differ only where an algorithm's "
            "cost forbids more (GP-MPC's: the table shows it reaches the threshold well inside it), and a longer budget can "
            "only help the baselines.", "",
            f"Steps to 80% success: the first checkpoint with a success rate of at least {THRESHOLD}; a seed that never "
            "gets there counts at its budget (the mean is then a lower bound). 95% percentile bootstrap intervals over seeds "
            f"({BOOTSTRAP_REPS:,} resamples); the ratio's resamples both algorithms' seeds independently.", ""]


if __name__ == "__main__":
    sys.exit(main())
