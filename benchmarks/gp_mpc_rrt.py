"""Does the RRT* global planner help where the local optimiser stalls? A swing-up, measured.

    python benchmarks/gp_mpc_rrt.py [--seeds 0 1] [--episodes 8] [--jobs 2] [--no-write]

SMC/ArmDynamics-v0 with every motor at 35% of its torque (`motor_gain=0.35`) and the
target [2.6, 0, 0] rad: the straight arm raised to 150 degrees. Holding it there needs
about 2.8 N m at the shoulder, which the weak motor has (3.5 N m), but passing the
horizontal needs 5.5 N m, which it has not: the arm must swing to get there. (At 45% the
local planner alone swings it up within two episodes; at 35% it stalls about 1.9 rad short.)
GPMPC trains with `use_rrt=True` and `use_rrt=False` (otherwise the same settings and
seeds) for `--episodes` episodes of 200 steps; reported: each variant's final error per
episode, the best error reached, and the RRT* plans made. Written into docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import datetime
import multiprocessing
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

import smc_envs  # noqa: E402
from smc_agents.gp_mpc import GPMPC  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import REPORT, write_section  # noqa: E402

START, END = "<!-- bench-gp-mpc-rrt:start -->", "<!-- bench-gp-mpc-rrt:end -->"
SWING_UP = {"motor_gain": 0.35, "target": [2.6, 0.0, 0.0]}
EPISODE_STEPS = 200


def swing_up_env() -> gym.Env:
    return smc_envs.PersistentResetOptions(
        gym.make("SMC/ArmDynamics-v0", episode_steps=EPISODE_STEPS, max_episode_steps=EPISODE_STEPS), SWING_UP)


class OneEpisodeErrors(StopTrainingOnMaxEpisodes):
    """Stops after one episode and keeps its task error at every step."""

    def __init__(self) -> None:
        super().__init__(max_episodes=1)
        self.errors: list[float] = []

    def _on_step(self) -> bool:
        self.errors.append(float(self.locals["infos"][0]["task_error"]))
        return super()._on_step()


def train(task: tuple[int, bool, int]) -> dict:
    """One variant on one seed: final and best task error per training episode."""
    seed, use_rrt, episodes = task
    torch.set_num_threads(1)
    env = swing_up_env()
    agent = GPMPC(env, seed=seed, use_rrt=use_rrt)
    agent.set_logger(configure(None, []))
    final, best, successes = [], [], []
    start = time.perf_counter()
    for episode in range(episodes):
        trace = OneEpisodeErrors()
        agent.learn(10**6, callback=trace, reset_num_timesteps=episode == 0)
        errors = trace.errors
        final.append(errors[-1])
        best.append(min(errors))
        successes.append(bool(agent.ep_success_buffer[-1]))
        print(f"seed {seed} use_rrt={use_rrt} episode {episode + 1}: final error {errors[-1]:.2f} rad, best {min(errors):.2f}, "
              f"RRT* plans so far {agent.rrt_plans}", flush=True)
    return {"seed": seed, "use_rrt": use_rrt, "final": final, "best": best, "successes": successes,
            "rrt_plans": agent.rrt_plans, "wall_s": time.perf_counter() - start}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    tasks = [(seed, use_rrt, args.episodes) for seed in args.seeds for use_rrt in (True, False)]
    with multiprocessing.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
        results = pool.map(train, tasks, chunksize=1)
    rows = []
    for r in results:
        finals = " ".join(f"{e:.2f}" for e in r["final"])
        rows.append(f"| {r['seed']} | {'on' if r['use_rrt'] else 'off'} | {finals} | {min(r['best']):.2f} | "
                    f"{sum(r['successes'])}/{len(r['successes'])} | {r['rrt_plans']} |")
    section = "\n".join([
        START,
        "## GP-MPC global planning: RRT* on a swing-up",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/gp_mpc_rrt.py --seeds "
        f"{' '.join(map(str, args.seeds))} --episodes {args.episodes}` ({(time.perf_counter() - start) / 60:.0f} min). "
        f"SMC/ArmDynamics-v0, `motor_gain` {SWING_UP['motor_gain']}, target {SWING_UP['target']} rad (the arm raised to "
        f"150 degrees: reachable only by swinging), {EPISODE_STEPS}-step episodes; default GPMPC settings but `use_rrt`.",
        "",
        "RRT* plans counts the global plans accepted (a tree path ending cheaper than the stalled cost) and executed.",
        "",
        "| seed | RRT* | final error per training episode (rad) | best error reached | successes | RRT* plans |",
        "|---:|:---:|:---|---:|---:|---:|",
        *rows,
        END,
    ])
    print(section)
    if not args.no_write:
        write_section(section, START, END)
        print(f"wrote {REPORT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
