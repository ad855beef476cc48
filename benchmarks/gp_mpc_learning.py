"""What GP-MPC learns, measured: success, adaptation, ball balancing, and SAC for scale.

    python benchmarks/gp_mpc_learning.py [--seed 0] [--sac-budget 20000] [--no-write]

In one run, on one machine, written into docs/benchmarks.md:
1. SMC/ArmDynamics-v0: GP-MPC trains in chunks of 5 episodes up to 20; after each chunk,
   10 evaluation episodes (seeds 1000-1009) give the success rate (goal: >= 80% after at
   most 20 training episodes).
2. Adaptation: the trained agent then meets a 0.5 kg payload at the hand on every episode;
   episodes until an episode succeeds again (goal: within 3), and how many points the
   adapt rule handled.
3. SMC/BallBalance-v0 with the passive human: 3,000 training steps, then 3 evaluation
   episodes: fraction of the last 100 steps with the ball within 5 cm of the set-point.
4. SB3 SAC with default settings on ArmDynamics, evaluated every 5,000 steps on the same
   10 episodes, up to `--sac-budget` steps: environment steps to 80% success, for the ratio.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

import smc_envs  # noqa: E402
from smc_agents.gp_mpc import GPMPC  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import REPORT, write_section  # noqa: E402

START, END = "<!-- bench-gp-mpc-learning:start -->", "<!-- bench-gp-mpc-learning:end -->"
EVAL_SEEDS = range(1000, 1010)


def success_rate(agent, env_id: str, seeds=EVAL_SEEDS, **env_kwargs) -> tuple[float, float]:
    """Fraction of seeded evaluation episodes that end with is_success, and their mean final error."""
    env = gym.make(env_id, **env_kwargs)
    successes, errors = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        start, done = True, False
        while not done:
            action, _ = agent.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(info["is_success"])
        errors.append(info["task_error"])
    return float(np.mean(successes)), float(np.mean(errors))


def arm_learning(seed: int) -> tuple[list[str], GPMPC, int | None]:
    env = gym.make("SMC/ArmDynamics-v0")
    agent = GPMPC(env, seed=seed, use_rrt=False)
    agent.set_logger(configure(None, []))
    rows, steps_to_80 = [], None
    for chunk in range(4):
        start = time.perf_counter()
        agent.learn(500, reset_num_timesteps=chunk == 0)
        train_time = time.perf_counter() - start
        rate, error = success_rate(agent, "SMC/ArmDynamics-v0")
        episodes = agent._episode_num
        print(f"ArmDynamics: {episodes} training episodes ({agent.num_timesteps} steps): success {rate:.0%}, "
              f"final error {error:.3f} rad, dataset {agent.model.n_points}, rules {agent.total_rules}", flush=True)
        rows.append(f"| {episodes} | {agent.num_timesteps} | {rate:.0%} | {error:.3f} | {agent.model.n_points} | {train_time:.0f} |")
        if steps_to_80 is None and rate >= 0.8:
            steps_to_80 = agent.num_timesteps
    return rows, agent, steps_to_80


def adaptation(agent: GPMPC, max_episodes: int = 5) -> tuple[list[str], int | None]:
    env = smc_envs.PersistentResetOptions(gym.make("SMC/ArmDynamics-v0"), {"payload_mass": 0.5})
    agent.set_env(env)
    rows, recovered = [], None
    for episode in range(1, max_episodes + 1):
        adapt_before = agent.total_rules["adapt"]
        agent.learn(100, reset_num_timesteps=False)
        success = bool(agent.ep_success_buffer[-1])
        adapted = agent.total_rules["adapt"] - adapt_before
        print(f"payload 0.5 kg, episode {episode}: success {success}, adapt rule fired {adapted} times", flush=True)
        rows.append(f"| {episode} | {'yes' if success else 'no'} | {adapted} |")
        if success and recovered is None:
            recovered = episode
    return rows, recovered


def ball_balance(seed: int) -> tuple[str, float]:
    env = gym.make("SMC/BallBalance-v0", human="passive")
    agent = GPMPC(env, seed=seed, horizon=15, exploration_scale=0.3, exploration_steps=200)  # zoo/hyperparams/gp_mpc.yml
    agent.set_logger(configure(None, []))
    agent.learn(3000)
    episodes = agent._episode_num
    evaluation = gym.make("SMC/BallBalance-v0", human="passive")
    fractions, lengths = [], []
    for episode_seed in range(500, 503):
        obs, _ = evaluation.reset(seed=episode_seed)
        start, errors = True, []
        for _ in range(300):
            action, _ = agent.predict(obs, episode_start=np.array([start]))
            start = False
            obs, _, terminated, truncated, info = evaluation.step(action)
            errors.append(info["task_error"])
            if terminated or truncated:
                break
        lengths.append(len(errors))
        fractions.append(float(np.mean(np.array(errors[-100:]) < 0.05)))
    print(f"BallBalance passive: {episodes} training episodes, episode lengths {lengths}, fraction of the last 100 steps within 5 cm {fractions}", flush=True)
    return (f"After 3,000 training steps ({episodes} episodes: the early ones end within seconds, when the ball rolls off; "
            "10 full episodes' worth of steps), horizon 15. "
            f"Evaluation episode lengths {lengths} (300 = the ball stayed on the plank); fraction of the last 100 steps with the "
            f"ball within 5 cm of the set-point: {', '.join(f'{f:.0%}' for f in fractions)}."), float(np.mean(fractions))


def sac_steps_to_80(seed: int, budget: int, every: int = 5000) -> tuple[int | None, list[str]]:
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("SMC/ArmDynamics-v0"), seed=seed, verbose=0)
    rows = []
    for steps in range(every, budget + 1, every):
        model.learn(every, reset_num_timesteps=False)
        rate, error = success_rate(model, "SMC/ArmDynamics-v0")
        print(f"SAC {steps} steps: success {rate:.0%}, final error {error:.3f}", flush=True)
        rows.append(f"{steps}: {rate:.0%}")
        if rate >= 0.8:
            return steps, rows
    return None, rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sac-budget", type=int, default=20000)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    start = time.perf_counter()
    arm_rows, agent, gp_steps = arm_learning(args.seed)
    adapt_rows, recovered = adaptation(agent)
    ball_text, _ = ball_balance(args.seed)
    sac_steps, sac_rows = sac_steps_to_80(args.seed, args.sac_budget)
    if gp_steps and sac_steps:
        ratio = f"SAC needed **{sac_steps / gp_steps:.0f}x** the environment steps ({sac_steps:,} against {gp_steps:,})."
    elif gp_steps:
        ratio = (f"SAC did not reach 80% within {args.sac_budget:,} steps (its success by steps: {'; '.join(sac_rows)}), "
                 f"so the ratio is more than **{args.sac_budget / gp_steps:.0f}x** ({args.sac_budget:,} against {gp_steps:,}).")
    else:
        ratio = "GP-MPC did not reach 80% in 20 episodes in this run."
    section = "\n".join([
        START,
        "## GP-MPC learning",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/gp_mpc_learning.py --seed {args.seed}` "
        f"({(time.perf_counter() - start) / 60:.0f} min). Default GPMPC settings (RRT* off) on ArmDynamics, one seed. "
        "Evaluation: 10 episodes with seeds 1000-1009, success = `info['is_success']` at the end.",
        "",
        "### SMC/ArmDynamics-v0: success after training episodes (goal: >= 80% within 20)",
        "",
        "| training episodes | env steps | success (10 episodes) | mean final error (rad) | dataset | train s |",
        "|---:|---:|---:|---:|---:|---:|",
        *arm_rows,
        "",
        f"Environment steps to 80% success: GP-MPC {gp_steps if gp_steps else 'not reached'}. {ratio}",
        "",
        "### Adaptation: a 0.5 kg payload at the hand from then on (goal: success again within 3 episodes)",
        "",
        "| episode with payload | success | adapt rule fired |",
        "|---:|:---:|---:|",
        *adapt_rows,
        "",
        f"Success returned in episode {recovered if recovered else 'none of 5'}.",
        "",
        "### SMC/BallBalance-v0, passive human (goal: ball held within 5 cm after at most 10 episodes)",
        "",
        ball_text,
        END,
    ])
    if not args.no_write:
        write_section(section, START, END)
        print(f"wrote {REPORT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
