"""How often the scripted experts of the manipulation tasks succeed, written into docs/benchmarks.md.

    python benchmarks/experts.py [--episodes 200] [--dataset 5000] [--jobs 2] [--env SMC/Throw-v0 ...] [--no-write]

For each task with an expert (SMC/Throw-v0: `smc_envs.experts.ThrowExpert`; SMC/Screw-v0: `ScrewExpert`;
SMC/Pour-v0: `PourExpert`, on the training mugs and on the held-out ones; SMC/HandEyeReach-v0:
`HandEyeReachExpert`), or only those of `--env` (then nothing is written unless all are measured): the
expert's trajectory for each of `--episodes` episodes (seeds 20000 on, never used while the
expert was developed: that used 100-199, the tests 300-309), replayed step by step; the
success rate with a 95% Wilson interval, the median task error, and the time a trajectory
takes (calibration apart). Goal: at least 90% on each task. With `--dataset N`, also the wall
time of `smc-envs dataset --env ENV -n N --jobs J` (written to a temporary file). Goal: 5,000
throwing trajectories in under 10 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import smc_envs  # noqa: E402, F401
from smc_envs.experts import EXPERTS  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-experts:start -->", "<!-- bench-experts:end -->"
FIRST_SEED = 20_000
# The settings each expert is measured in: env id -> the env_kwargs of each row ({}: the defaults).
VARIANTS = {"SMC/Pour-v0": ({}, {"mugs": "test"})}


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate."""
    rate = successes / n
    centre = (rate + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def measure(env_id: str, episodes: int, env_kwargs: dict | None = None) -> dict:
    env_kwargs = env_kwargs or {}
    began = time.perf_counter()
    expert = EXPERTS[env_id](gym.make(env_id, obs_mode="state", **env_kwargs).unwrapped)
    calibration_s = time.perf_counter() - began
    env = gym.make(env_id, obs_mode="state", **env_kwargs)
    rng = np.random.default_rng(FIRST_SEED)
    successes, errors, began = 0, [], time.perf_counter()
    for seed in range(FIRST_SEED, FIRST_SEED + episodes):
        _, info = env.reset(seed=seed)
        actions, _ = expert.trajectory(info["task_state"], rng)
        for action in actions:
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        successes += bool(info["is_success"])
        errors.append(info["task_error"])
    env.close()
    return {"env": env_id, "episodes": episodes, "successes": successes, "median_error": float(np.median(errors)),
            "unit": env.unwrapped.task_error_unit, "episode_s": (time.perf_counter() - began) / episodes, "calibration_s": calibration_s}


def dataset_minutes(env_id: str, episodes: int, jobs: int) -> float:
    """Wall-clock minutes of writing an expert data set of `episodes` episodes with `jobs` workers."""
    import tempfile

    from smc_envs.datasets import write_trajectories

    with tempfile.TemporaryDirectory() as folder:
        began = time.perf_counter()
        write_trajectories(env_id, episodes, 0, os.path.join(folder, "data.npz"), jobs=jobs, progress=True)
        return (time.perf_counter() - began) / 60


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--dataset", type=int, default=0, help="also time writing a data set of this many episodes")
    parser.add_argument("--jobs", type=int, default=2, help="workers for --dataset")
    parser.add_argument("--env", action="append", choices=sorted(EXPERTS), help="measure only this task's expert (repeatable)")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    env_ids = [env_id for env_id in EXPERTS if args.env is None or env_id in args.env]
    rows, timings = [], []
    for env_id, env_kwargs in ((env_id, kwargs) for env_id in env_ids for kwargs in VARIANTS.get(env_id, ({},))):
        result = measure(env_id, args.episodes, env_kwargs)
        low, high = wilson(result["successes"], result["episodes"])
        rate = result["successes"] / result["episodes"]
        label = env_id + "".join(f" ({key}={value})" for key, value in env_kwargs.items())
        rows.append(f"| {label} | {EXPERTS[env_id].__name__} | {result['successes']}/{result['episodes']} = {rate:.1%} "
                    f"[{low:.1%}, {high:.1%}] | {result['median_error']:.3f}{' ' + result['unit'] if result['unit'] else ''} | {1e3 * result['episode_s']:.0f} | "
                    f"{result['calibration_s']:.1f} | {'yes' if rate >= 0.9 else '**no**'} |")
        print(rows[-1], flush=True)
        if args.dataset and not env_kwargs:
            minutes = dataset_minutes(env_id, args.dataset, args.jobs)
            timings.append(f"`smc-envs dataset --env {env_id} -n {args.dataset} --jobs {args.jobs}`: {minutes:.1f} min "
                           f"(goal for Throw: 5,000 in under 10 min on 2 cores).")
            print(timings[-1], flush=True)
    text = "\n".join([
        START, "## Scripted experts of the manipulation tasks", "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/experts.py --episodes {args.episodes}` (one thread): each "
        f"expert's trajectory replayed in the episodic task on seeds {FIRST_SEED}-{FIRST_SEED + args.episodes - 1} (not used while "
        "developing the experts); success = the task's `is_success`, with a 95% Wilson interval. Goal: at least 90%.", "",
        "| task | expert | success [95% CI] | median task error | ms an episode | calibration (s) | goal met |",
        "|---|---|---:|---:|---:|---:|:---:|", *rows, *(["", *timings] if timings else []), END])
    print(text)
    if not args.no_write and len(env_ids) < len(EXPERTS):
        print("not written: only some of the experts were measured (docs/benchmarks.md keeps its table)")
    elif not args.no_write:
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
