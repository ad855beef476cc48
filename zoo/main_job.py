"""The README's main job: GP-MPC against SAC on SMC/ArmDynamics-v0, 2 seeds, with a report.

    python -m zoo.main_job [-f logs/main_job] [-n 1000] [--eval-freq 250] [--eval-episodes 3] [--seeds 2] [--n-jobs 2]

It is `smc-zoo compare` with a small budget that finishes in minutes on 2 cores, and it is
resumable the same way (rerun to redo only what is missing). An algorithm that cannot be
imported is left out with a warning (printed, and noted at the top of the report) so the
baseline half still runs. Prints a summary and where the report is.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from zoo import compare, plural, registry, report  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-f", "--log-folder", default=os.path.join("logs", "main_job"))
    parser.add_argument("--algos", nargs="+", default=["gp_mpc", "sac"])
    parser.add_argument("--env", default="SMC/ArmDynamics-v0")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("-n", "--n-timesteps", type=int, default=1000, help="budget in environment steps (default 1000 = 10 episodes)")
    parser.add_argument("--eval-freq", type=int, default=250)
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    notes, algos = [], []
    for algo in args.algos:
        ok, reason = registry.get(algo).availability()
        if ok:
            algos.append(algo)
        else:
            message = f"{algo} left out: it does not import ({reason})"
            print(f"WARNING: {message}", file=sys.stderr)
            notes.append(message)
    if not algos:
        print("no algorithm available", file=sys.stderr)
        return 1
    start = time.perf_counter()
    seeds = list(range(args.seeds))
    runs = compare.plan(algos, [args.env], seeds, args.n_timesteps, args.eval_freq, args.eval_episodes)
    print(f"main job: {', '.join(algos)} on {args.env}, seeds {seeds}, {args.n_timesteps} steps each, "
          f"evaluated every {args.eval_freq} steps on {args.eval_episodes} episodes; {args.n_jobs} runs at once")
    records = compare.run_all(runs, args.log_folder, args.backend, args.n_jobs, progress=not args.no_progress)
    written = report.build(args.log_folder, algos=algos, envs=[args.env], seeds=seeds, notes=notes)
    result = report.analyse(report.load_runs(args.log_folder, algos, [args.env], seeds))
    env = result["envs"].get(args.env)
    if env:
        for algo in env["algos"]:
            info = env["per_algo"][algo]
            ratio = info["vs_best_baseline"]["steps_ratio"] if info["vs_best_baseline"] else None
            print(f"  {algo:8s} final return {info['final']['return_mean']:9.2f}   success {info['final']['success_mean'] or 0:.2f}   "
                  f"task error {info['final']['task_error_mean'] or float('nan'):.3f}   "
                  f"steps to {result['threshold']:g} success: {report._threshold_cell(info['to_threshold'], 'steps')}"
                  + (f" (x{report._ratio_text(ratio)} the best baseline)" if ratio and ratio["value"] is not None else ""))
    failed = [r for r in records if r.get("status") != "finished"]
    print(f"{len(records) - len(failed)} of {plural(len(records), 'run')} finished in {time.perf_counter() - start:.0f} s"
          + (f"; {len(failed)} failed (see the report)" if failed else ""))
    print(f"report: {written['report']}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
