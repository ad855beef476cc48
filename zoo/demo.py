"""A short demo of every registered task: seeded random rollouts, a picture, a summary.

    python -m zoo.demo [--out demo_output] [--seed 0] [--episodes 2]

For each episodic task it runs seeded random-action episodes and a zero-action episode,
saves a rendered PNG of the scene, runs the bandit variant once, and prints the returns,
episode lengths, success and task errors. A markdown summary goes to OUT/demo.md.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

import smc_envs  # noqa: E402


def run_episode(env: gym.Env, seed: int, policy: str) -> dict[str, float]:
    """One episode with random (seeded) or zero actions; returns its summary."""
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    total, steps, done = 0.0, 0, False
    while not done:
        action = env.action_space.sample() if policy == "random" else np.zeros(env.action_space.shape, dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        steps += 1
        done = terminated or truncated
    return {"return": total, "steps": steps, "success": float(info["is_success"]), "task_error": info["task_error"]}


def demo_task(name: str, seed: int, episodes: int, out: str) -> list[str]:
    """One task's demo (episodes, bandit decision, picture); returns its markdown lines. Every env is closed, even on failure."""
    env_id = f"SMC/{name}-v0"
    start = time.perf_counter()
    lines = []
    with gym.make(env_id) as env:
        results = [("random", e, run_episode(env, seed + e, "random")) for e in range(episodes)]
        results.append(("zero", 0, run_episode(env, seed, "zero")))
        unit = env.unwrapped.task_error_unit
    for policy, episode, result in results:
        print(f"{env_id:24s} {policy:6s} episode {episode}: return {result['return']:9.2f} over {result['steps']:3d} steps, "
              f"success {bool(result['success'])}, task error {result['task_error']:.3f} {unit}")
        lines.append(f"| {env_id} | {policy} | {episode} | {result['return']:.2f} | {result['steps']} | {bool(result['success'])} | {result['task_error']:.3f} |")
    with gym.make(f"SMC/{name}Bandit-v0") as bandit:
        bandit.reset(seed=seed)
        bandit.action_space.seed(seed)
        _, reward, _, _, info = bandit.step(bandit.action_space.sample() * 0.2)
        shape = bandit.action_space.shape
    print(f"{'SMC/' + name + 'Bandit-v0':24s} one trajectory {shape}: terminal reward {reward:.3f}, {info['rollout_steps']} steps rolled out")
    lines.append(f"| SMC/{name}Bandit-v0 | random trajectory x 0.2 | 0 | {reward:.2f} | {info['rollout_steps']} | {info['is_success']} | {info['task_error']:.3f} |")
    with gym.make(env_id, render_mode="rgb_array", width=480, height=320) as viewer:
        viewer.reset(seed=seed)
        viewer.action_space.seed(seed)
        for _ in range(10):
            viewer.step(viewer.action_space.sample())
        picture = os.path.join(out, f"{name}.png")
        Image.fromarray(viewer.render()).save(picture)
    print(f"{env_id:24s} picture: {picture} ({time.perf_counter() - start:.1f} s)")
    return lines + ["", f"![{name}]({name}.png)", ""]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="demo_output", help="folder for the pictures and demo.md")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=2, help="random-action episodes per task")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    lines = ["# SMC Gym demo", "", f"Seed {args.seed}; random actions unless noted.", "",
             "| env | policy | episode | return | steps | success | task error |", "|---|---|---:|---:|---:|---:|---:|"]
    for name in smc_envs.TASKS:
        lines += demo_task(name, args.seed, args.episodes, args.out)
    report = os.path.join(args.out, "demo.md")
    with open(report, "w") as handle:
        handle.write("\n".join(lines) + "\n")
    print(f"summary: {report}")


if __name__ == "__main__":
    main()
