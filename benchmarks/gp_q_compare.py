"""GP-Q, GP-MPC, SAC and PPO through the zoo's compare on BallBalance (three humans) and ArmDynamics (issue 10).

    python benchmarks/gp_q_compare.py [--tasks cooperative passive noisy arm] [--algos sac ppo gp_q gp_mpc]
                                      [--jobs 1] [-f logs/gp_q_compare] [--no-write]

Each task's runs are those of

    smc-zoo compare --algos gp_q gp_mpc sac ppo --envs SMC/BallBalance-v0 --env-kwargs human:HUMAN \\
        --seeds 5 --seed-offset 300 -n 3000 --eval-freq 1000 --eval-episodes 3
    smc-zoo compare --algos gp_q gp_mpc sac ppo --envs SMC/ArmDynamics-v0 \\
        --seeds 5 --seed-offset 300 -n 2000 --eval-freq 400 --eval-episodes 5

the comparison a user of the zoo runs: every algorithm with its entry of zoo/hyperparams/ (SAC's and
PPO's tuned by `smc-zoo tune`), the same budget (the GP agents' zoo budget: 3,000 steps, five minutes
at 10 Hz, on BallBalance; 2,000 on ArmDynamics) and the same checkpoint grid. Training seeds 300-304,
evaluation seeds 10300-10304 (the zoo's offset): neither was used while any agent was developed.
BallBalance's grid is coarse and short (3 episodes every 1,000 steps) because GP-MPC's evaluation
costs about 0.3 s a decision there: each of its runs takes 15-20 minutes of one core, 6-7 of them
evaluating (GP-Q's about 7).

Resumable: finished runs in the log folder are kept; each finished run's `run.json`,
`evaluations.npz` and Monitor logs (which hold the safety counts) are copied to
benchmarks/results/gp_q_compare/TASK/, committed, and restored from there in a fresh checkout, so the
comparison can be finished over several sittings (`--algos` runs a part). The zoo's report
(report.md, with its plots) is rebuilt in that folder from whatever has finished, and the section
`bench-gp-q-compare` of docs/benchmarks.md summarises it, naming the runs still missing.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402
from fair_headline import RESULT_FILES, run_compare  # noqa: E402

START, END = "<!-- bench-gp-q-compare:start -->", "<!-- bench-gp-q-compare:end -->"
RESULTS = os.path.join("benchmarks", "results", "gp_q_compare")  # relative to ROOT: the reports name their folder
FILES = (*RESULT_FILES, "*.monitor.csv")  # the Monitor logs carry the safety interventions of every training episode
ALGOS = ["gp_q", "gp_mpc", "sac", "ppo"]
SEEDS = [300, 301, 302, 303, 304]
THRESHOLD = 0.8


@dataclass
class Task:
    """One env (with its constructor arguments) and the grid every algorithm shares on it."""

    env_id: str
    budget: int
    eval_freq: int
    eval_episodes: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)


TASKS = {
    **{human: Task("SMC/BallBalance-v0", 3000, 1000, 3, {"human": human}) for human in ("cooperative", "passive", "noisy")},
    "arm": Task("SMC/ArmDynamics-v0", 2000, 400, 5),
}
RUN_ORDER = ["sac", "ppo", "gp_mpc", "gp_q"]  # cheapest first; GP-MPC's BallBalance runs are the long ones


def plan(task: Task, algo: str) -> list[Any]:
    from zoo import compare

    return compare.plan([algo], [task.env_id], SEEDS, task.budget, task.eval_freq, task.eval_episodes, {}, task.env_kwargs)


def run_task(name: str, task: Task, algos: list[str], log_folder: str, jobs: int) -> None:
    """Make (or restore) the task's runs of `algos`, and keep each finished one's files in RESULTS/name (`jobs` at a time)."""
    for algo in algos:
        for first in range(0, len(SEEDS), jobs):  # kept after every batch, so that a sitting cut short loses little
            run_compare(os.path.join(log_folder, name), algo, task.env_id, SEEDS[first:first + jobs], task.budget, task.eval_freq, {},
                        task.env_kwargs, jobs, results_folder=os.path.join(RESULTS, name), eval_episodes=task.eval_episodes,
                        files=FILES, progress=True)


def missing_runs(name: str, task: Task) -> dict[str, list[int]]:
    """algo -> seeds whose run has not finished (with these settings) in the committed results."""
    from zoo import compare

    results = os.path.join(RESULTS, name)
    return {algo: [run.seed for run in plan(task, algo) if compare.status(results, run) != "finished"] for algo in ALGOS}


def first_success(results: str, algo: str, env_id: str) -> float:
    """The mean success rate at a run's first checkpoint (0 steps: before it has learnt anything) over the kept runs."""
    import glob

    rates = []
    for path in glob.glob(os.path.join(results, algo, f"{env_id.replace('/', '-')}_seed*", "evaluations.npz")):
        with np.load(path) as data:
            rates.append(float(np.nanmean(data["successes"][0])))
    return float(np.mean(rates)) if rates else float("nan")


def task_section(name: str, task: Task) -> list[str]:
    """The zoo's report rebuilt in the task's results folder, and a summary of it."""
    from zoo import report

    results = os.path.join(RESULTS, name)
    missing = missing_runs(name, task)
    humans = f", `human={name}`" if "human" in task.env_kwargs else ""
    lines = [f"### {task.env_id}{humans}", ""]
    if not os.path.isdir(results) or all(len(seeds) == len(SEEDS) for seeds in missing.values()):
        return lines + ["No run has finished yet.", ""]
    report.build(results, algos=ALGOS, envs=[task.env_id], seeds=SEEDS, threshold=THRESHOLD)
    env = report.analyse(report.load_runs(results, ALGOS, [task.env_id], SEEDS), THRESHOLD)["envs"][task.env_id]
    lines += [f"{task.budget:,} steps; checkpoints every {task.eval_freq:,} steps, {task.eval_episodes} evaluation episodes each. "
              f"The zoo's full report: [{results}/report.md](../{results}/report.md).", "",
              "| algorithm | seeds finished | success before learning (mean) | steps to 80% success (mean; seeds reaching) | "
              "final success (mean) | final return (mean) | safety interventions in training (mean [95% CI]) | not finished yet |",
              "|---|---:|---:|---:|---:|---:|---:|---|"]
    for algo in ALGOS:
        if algo not in env["per_algo"]:
            lines.append(f"| {algo} | 0 | - | - | - | - | - | seeds {', '.join(map(str, missing[algo]))} |")
            continue
        info = env["per_algo"][algo]
        reach = info["to_threshold"]
        bound = "" if reach["reached"] == reach["seeds"] else (">= " if reach["reached"] else "> ")
        safety = info["safety_interventions"]
        safety_text = "-" if safety is None else f"{safety['mean'][0]:.1f} [{safety['mean'][1]:.1f}, {safety['mean'][2]:.1f}]"
        left = f"seeds {', '.join(map(str, missing[algo]))}" if missing[algo] else "-"
        lines.append(f"| {algo} | {len(info['seeds'])} | {first_success(results, algo, task.env_id):.0%} | {bound}{reach['steps']:,.0f} ({reach['reached']}/{reach['seeds']}) | "
                     f"{info['final']['success_mean']:.0%} | {info['final']['return_mean']:.1f} | {safety_text} | {left} |")
    lines += ["", f"![learning curves](../{results}/plots/{task.env_id.replace('/', '-')}_curves.png)", ""]
    return lines


def section(tasks: list[str], started: float, argv_text: str) -> str:
    lines = [START, "## GP-Q against GP-MPC, SAC and PPO through `smc-zoo compare`", "",
             f"Rebuilt {datetime.date.today().isoformat()} by `python benchmarks/gp_q_compare.py{argv_text}` "
             f"(this call {(time.perf_counter() - started) / 60:.0f} min) from the finished runs kept in "
             f"`{RESULTS}/`. Every algorithm with its zoo entry, seeds {SEEDS[0]}-{SEEDS[-1]} (evaluation seeds "
             f"{SEEDS[0] + 10_000}-{SEEDS[-1] + 10_000}, never used while developing), the same budget and checkpoints per env. "
             "Steps to 80%: the first checkpoint whose success rate is at least 0.8; a seed that never gets there counts at "
             "the budget, so the mean is then a lower bound. Safety interventions: the safety layer's, summed over every "
             "finished training episode of a run (BallBalance's `info[\"safety_interventions\"]`; ArmDynamics has none). "
             "Success: the env's `is_success` at an evaluation episode's end (BallBalance: the ball within 5 cm of the set-point "
             "for the last second). Before learning (the checkpoint at 0 steps) the GP agents act near zero, and with the "
             "cooperative human, who balances the ball alone much of the time, that already succeeds in a third to two thirds of "
             "the episodes: the passive and noisy humans' rows show what is learnt. "
             "The script's docstring gives the commands and why BallBalance's grid is coarse.", ""]
    for name in tasks:
        lines += task_section(name, TASKS[name])
    return "\n".join(lines + [END])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--algos", nargs="+", default=RUN_ORDER, choices=ALGOS, help="run only these (in this order)")
    parser.add_argument("--jobs", type=int, default=1, help="runs at once (one thread each)")
    parser.add_argument("-f", "--log-folder", default=os.path.join("logs", "gp_q_compare"))
    parser.add_argument("--cached-only", action="store_true", help="run nothing: rebuild the reports from the kept runs")
    parser.add_argument("--no-write", action="store_true", help="print the section instead of writing docs/benchmarks.md")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    log_folder = os.path.abspath(args.log_folder)
    os.chdir(ROOT)  # the reports name their folder relative to the repository
    if not args.cached_only:
        for algo in args.algos:
            for name in args.tasks:
                run_task(name, TASKS[name], [algo], log_folder, args.jobs)
    text = section(list(TASKS), started, " " + " ".join(argv if argv is not None else sys.argv[1:]))
    if args.no_write:
        print(text)
    else:
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
