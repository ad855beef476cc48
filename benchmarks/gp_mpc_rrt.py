"""Does the RRT* global planner help where the local optimiser stalls? A swing-up, measured.

    python benchmarks/gp_mpc_rrt.py [--seeds 0 1 2] [--episodes 8] [--jobs 2] [--no-write]

SMC/ArmDynamics-v0 with every motor at 35% of its torque (`motor_gain=0.35`) and the
target [2.6, 0, 0] rad: the straight arm raised to 150 degrees. Holding it there needs
about 2.8 N m at the shoulder, which the weak motor has (3.5 N m), but passing the
horizontal needs 5.5 N m, which it has not: the arm must swing to get there. (At 45% the
local planner alone swings it up within two episodes; at 35% it stalls about 1.9 rad short.)
GPMPC trains in three variants, otherwise with the same settings and seeds, for
`--episodes` episodes of 200 steps:
- local: `use_rrt=False`, the gradient planner alone;
- RRT*: `use_rrt=True, rrt_explore=False`, a tree path is executed only when it ends
  cheaper than the stall;
- RRT* + edge: `use_rrt=True` (the default `rrt_explore=True`), otherwise the tree's path
  to the edge of the known region is executed.
Reported: each variant's final error per episode, the best error reached, the global plans
and explorations executed, and the final errors of 3 episodes acted by the trained agent's
`predict` (no learning; global planning where `use_rrt` is on); a plot of the training
episodes' final errors. Written into docs/benchmarks.md and
docs/images/bench_gp_mpc_rrt.png.
"""

from __future__ import annotations

import argparse
import contextlib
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
from gp_mpc_learning import run_episode  # noqa: E402

START, END = "<!-- bench-gp-mpc-rrt:start -->", "<!-- bench-gp-mpc-rrt:end -->"
PLOT = os.path.join(os.path.dirname(REPORT), "images", "bench_gp_mpc_rrt.png")
VARIANTS = {  # name -> GPMPC settings
    "local": {"use_rrt": False},
    "RRT*": {"use_rrt": True, "rrt_explore": False},
    "RRT* + edge": {"use_rrt": True, "rrt_explore": True},
}
SWING_UP = {"motor_gain": 0.35, "target": [2.6, 0.0, 0.0]}
EPISODE_STEPS = 200
DEPLOY_SEEDS = (100, 101, 102)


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


def train(task: tuple[int, str, int]) -> dict:
    """One variant on one seed: final and best task error per training episode."""
    seed, variant, episodes = task
    torch.set_num_threads(1)
    env = swing_up_env()
    agent = GPMPC(env, seed=seed, **VARIANTS[variant])
    agent.set_logger(configure(None, []))
    final, best, successes = [], [], []
    start = time.perf_counter()
    with contextlib.closing(agent.env):
        train_episodes(agent, seed, variant, episodes, final, best, successes)
    plans, explorations = agent.rrt_plans, agent.rrt_explorations  # while training
    # Acted by predict alone: no learning (global planning where use_rrt is on).
    deployed = []
    for episode_seed in DEPLOY_SEEDS:
        with contextlib.closing(swing_up_env()) as env:
            deployed.append(run_episode(agent, env, episode_seed)["error"])
    return {"seed": seed, "variant": variant, "final": final, "best": best, "successes": successes, "deployed": deployed,
            "rrt_plans": plans, "rrt_explorations": explorations, "wall_s": time.perf_counter() - start}


def train_episodes(agent: GPMPC, seed: int, variant: str, episodes: int, final: list, best: list, successes: list) -> None:
    """Train `episodes` episodes one by one, appending each one's final and best error and success."""
    for episode in range(episodes):
        trace = OneEpisodeErrors()
        agent.learn(10**6, callback=trace, reset_num_timesteps=episode == 0)
        errors = trace.errors
        final.append(errors[-1])
        best.append(min(errors))
        successes.append(bool(agent.ep_success_buffer[-1]))
        print(f"seed {seed} {variant}: episode {episode + 1}: final error {errors[-1]:.2f} rad, best {min(errors):.2f}, "
              f"RRT* plans {agent.rrt_plans}, explorations {agent.rrt_explorations}", flush=True)


def plot(results: list[dict], path: str) -> None:
    """Final error per training episode, one line per seed, one colour per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6.4, 3.6))
    colours = dict(zip(VARIANTS, ("tab:grey", "tab:blue", "tab:orange")))
    for result in results:
        episodes = range(1, len(result["final"]) + 1)
        label = result["variant"] if result["seed"] == min(r["seed"] for r in results) else None
        style = "--" if result["variant"] == "local" else "-"  # local and RRT* overlap: dashed shows both
        axis.plot(episodes, result["final"], marker="o", linestyle=style, color=colours[result["variant"]], alpha=0.8, label=label)
    axis.axhline(0.05, color="black", linewidth=0.8, linestyle=":")
    axis.set(xlabel="training episode", ylabel="final error (rad)", title="GP-MPC swing-up, motor_gain 0.35")
    axis.legend()
    figure.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    tasks = [(seed, variant, args.episodes) for seed in args.seeds for variant in VARIANTS]
    with multiprocessing.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
        results = pool.map(train, tasks, chunksize=1)
    rows = []
    for r in results:
        finals = " ".join(f"{e:.2f}" for e in r["final"])
        rows.append(f"| {r['seed']} | {r['variant']} | {finals} | {min(r['best']):.2f} | "
                    f"{sum(r['successes'])}/{len(r['successes'])} | {r['rrt_plans']} | {r['rrt_explorations']} | "
                    f"{' '.join(f'{e:.2f}' for e in r['deployed'])} |")
    totals = []
    for variant in VARIANTS:
        mine = [r for r in results if r["variant"] == variant]
        reached = sum(min(r["final"]) < 0.05 for r in mine)
        ended_there = sum(sum(e < 0.05 for e in r["final"]) for r in mine)
        episodes = sum(len(r["final"]) for r in mine)
        totals.append(f"- {variant}: swung up (final error under 0.05 rad in some episode) on {reached}/{len(mine)} seeds; "
                      f"episodes ending within 0.05 rad {ended_there}/{episodes}, successes (also still) "
                      f"{sum(sum(r['successes']) for r in mine)}/{episodes}; deployed episodes ending within 0.05 rad "
                      f"{sum(sum(e < 0.05 for e in r['deployed']) for r in mine)}/{sum(len(r['deployed']) for r in mine)}")
    if not args.no_write:
        plot(results, PLOT)
    section = "\n".join([
        START,
        "## GP-MPC global planning: RRT* on a swing-up",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/gp_mpc_rrt.py --seeds "
        f"{' '.join(map(str, args.seeds))} --episodes {args.episodes}` ({(time.perf_counter() - start) / 60:.0f} min). "
        f"SMC/ArmDynamics-v0, `motor_gain` {SWING_UP['motor_gain']}, target {SWING_UP['target']} rad (the arm raised to "
        f"150 degrees: reachable only by swinging), {EPISODE_STEPS}-step episodes; default GPMPC settings but: "
        "*local* `use_rrt=False`; *RRT\\** `use_rrt=True, rrt_explore=False` (a tree path is executed only when it ends "
        "cheaper than the stall); *RRT\\* + edge* `use_rrt=True` (otherwise the tree's path to its farthest node, "
        "the edge of what the model knows, is executed).",
        "",
        "RRT* plans counts the tree paths executed because they ended cheaper than the stall; explorations the paths "
        "to the edge executed because nothing cheaper was known, both while training. *Deployed*: after training, "
        f"{len(DEPLOY_SEEDS)} episodes (seeds {', '.join(map(str, DEPLOY_SEEDS))}) acted by `predict` alone: no "
        "learning, and global planning as while training where `use_rrt` is on.",
        "",
        "| seed | variant | final error per training episode (rad) | best error reached | successes | RRT* plans | explorations "
        "| deployed: final error (rad) |",
        "|---:|:---|:---|---:|---:|---:|---:|:---|",
        *rows,
        "",
        *totals,
        "",
        "![final error per training episode](images/bench_gp_mpc_rrt.png)",
        END,
    ])
    print(section)
    if not args.no_write:
        write_section(section, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
