"""`smc-envs` (or `python -m smc_envs`): list every registered SMC environment with its spaces, or write a data set.

    smc-envs                                   list the environments
    smc-envs dataset --env SMC/Throw-v0 -n 5000 --seed 0 -o throw.npz [--jobs 2] [--labeled 2000] [--no-progress]
                                               expert trajectories (smc_envs.datasets)
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

import smc_envs  # noqa: E402


def list_envs() -> None:
    for env_id in smc_envs.registered_ids():
        spec = gym.spec(env_id)
        env = gym.make(env_id)
        print(f"{env_id}  (max_episode_steps={spec.max_episode_steps})")
        print(f"    action:      {env.action_space}")
        print(f"    observation: {env.observation_space}")
        env.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="smc-envs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command")
    dataset = commands.add_parser("dataset", help="write a scripted expert's trajectories (npz, no pickle)")
    dataset.add_argument("--env", required=True, help="a task with a scripted expert, e.g. SMC/Throw-v0")
    dataset.add_argument("-n", type=int, required=True, help="episodes")
    dataset.add_argument("--seed", type=int, default=0)
    dataset.add_argument("-o", "--output", required=True, help="the .npz file to write")
    dataset.add_argument("--jobs", type=int, default=1, help="worker processes")
    dataset.add_argument("--labeled", type=int, default=0, help="labeled images to add (domain-randomised, with boxes)")
    dataset.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.command is None:
        list_envs()
        return 0
    from smc_envs.datasets import write_trajectories

    try:
        arrays = write_trajectories(args.env, args.n, args.seed, args.output, jobs=args.jobs, progress=not args.no_progress,
                                    labeled=args.labeled)
    except ValueError as error:
        parser.error(str(error))
    print(f"wrote {args.output}: {len(arrays['seeds'])} episodes, success {arrays['success'].mean():.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
