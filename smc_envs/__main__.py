"""`python -m smc_envs`: list every registered SMC environment with its spaces."""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

import smc_envs  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m smc_envs", description=__doc__)
    parser.parse_args(argv)
    for env_id in smc_envs.registered_ids():
        spec = gym.spec(env_id)
        env = gym.make(env_id)
        print(f"{env_id}  (max_episode_steps={spec.max_episode_steps})")
        print(f"    action:      {env.action_space}")
        print(f"    observation: {env.observation_space}")
        env.close()


if __name__ == "__main__":
    main()
