"""What GP-MPC learns, measured over seeds: success, adaptation, ball balancing.

    python benchmarks/gp_mpc_learning.py [--seeds 0 1 2] [--jobs 2] [--parts arm ball] [--no-write]

In one run, on one machine, written into docs/benchmarks.md (each seed is a separate,
single-threaded task; `--jobs` run at once; `--parts arm` is 1 and 2, `--parts ball` is 3, each its own section):
1. SMC/ArmDynamics-v0: GP-MPC (default settings) trains in chunks of 5 episodes up to 20;
   after each chunk, 10 evaluation episodes (seeds 1000-1009, no learning) give the success
   rate (goal: >= 80% after at most 20 training episodes).
2. Adaptation: the trained agent then meets a 0.5 kg payload at the hand on every episode,
   6 episodes with new goals, in three variants from the same saved agent and the same
   episode seeds: "online" (GP-MPC as it is: it learns while it acts), "no adapt rule"
   (the same, with the adapt rule switched off) and "frozen" (no learning). Goal: success
   again within 3 episodes, with the adapt rule firing.
3. SMC/BallBalance-v0 with the passive human and the settings of zoo/hyperparams/gp_mpc.yml:
   training; after 1,000, 2,000 and 3,000 environment steps (the zoo entry's budget), 3
   evaluation episodes (seeds 500-502): an episode holds the ball when it lasts the full 300
   steps with the ball within 5 cm of the set-point for at least 80% of the last 100 (goal:
   held after at most 3,000 steps). Steps, not episodes: an episode that drops the ball is
   short, so a count of episodes says little about how much data the agent had.
The comparison with the SB3 baselines (tuned, on fresh evaluation seeds, through the zoo) is
benchmarks/fair_headline.py; this script measures GP-MPC alone.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import multiprocessing
import os
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

import smc_envs  # noqa: E402
from smc_agents.gp_mpc import GPMPC  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-gp-mpc-learning:start -->", "<!-- bench-gp-mpc-learning:end -->"  # parts 1 and 2
BALL_START, BALL_END = "<!-- bench-gp-mpc-ball:start -->", "<!-- bench-gp-mpc-ball:end -->"  # part 3
ARM, BALL = "SMC/ArmDynamics-v0", "SMC/BallBalance-v0"
EVAL_SEEDS = range(1000, 1010)
BALL_EVAL_SEEDS = range(500, 503)
BALL_CHECKPOINTS = (1000, 2000, 3000)  # environment steps (failed episodes are short: counting episodes would hide how much data)
PAYLOAD = {"payload_mass": 0.5}
ADAPT_EPISODES = 6
VARIANTS = ("online", "no adapt rule", "frozen")


def run_episode(agent, env, seed: int | None) -> dict:
    """One episode with the agent's deterministic actions, no learning."""
    obs, _ = env.reset(seed=seed)
    start, done, errors, episode_return = True, False, [], 0.0
    while not done:
        action, _ = agent.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        obs, reward, terminated, truncated, info = env.step(action)
        errors.append(info["task_error"])
        episode_return += float(reward)
        done = terminated or truncated
    return {"success": bool(info["is_success"]), "error": float(info["task_error"]), "errors": errors, "return": episode_return}


def success_rate(agent, env_id: str, seeds=EVAL_SEEDS, **env_kwargs) -> tuple[float, float]:
    """Fraction of seeded evaluation episodes that end with is_success, and their mean final error."""
    with contextlib.closing(gym.make(env_id, **env_kwargs)) as env:
        episodes = [run_episode(agent, env, seed) for seed in seeds]
    return float(np.mean([e["success"] for e in episodes])), float(np.mean([e["error"] for e in episodes]))


def _agent(env, seed: int, **kwargs) -> GPMPC:
    agent = GPMPC(env, seed=seed, **kwargs)
    agent.set_logger(configure(None, []))
    return agent


def arm_task(seed: int) -> dict:
    """Learning on ArmDynamics, then the three adaptation variants from the trained agent."""
    torch.set_num_threads(1)
    agent = _agent(gym.make(ARM), seed)
    chunks = []
    with contextlib.closing(agent.env):
        for chunk in range(4):
            start = time.perf_counter()
            agent.learn(500, reset_num_timesteps=chunk == 0)
            train_time = time.perf_counter() - start
            rate, error = success_rate(agent, ARM)
            chunks.append({"episodes": agent._episode_num, "steps": agent.num_timesteps, "success": rate, "error": error,
                           "dataset": agent.model.n_points, "train_s": train_time})
            print(f"seed {seed} ArmDynamics: {agent._episode_num} episodes, success {rate:.0%}, error {error:.3f}", flush=True)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "arm")
        agent.save(path)
        adaptation = {variant: adapt_variant(path, seed, variant) for variant in VARIANTS}
    return {"seed": seed, "chunks": chunks, "adaptation": adaptation}


def adapt_variant(path: str, seed: int, variant: str) -> dict:
    """ADAPT_EPISODES payload episodes from the saved agent; the env's episode seeds are the same in every variant."""
    env = smc_envs.PersistentResetOptions(gym.make(ARM), PAYLOAD)
    switched_off = {"adapt_threshold": float("inf")} if variant == "no adapt rule" else {}
    agent = GPMPC.load(path, env=env, **switched_off)  # seeds the env: its first reset uses `seed`, the next ones follow
    agent.set_logger(configure(None, []))
    successes, adapts, returns = [], [], []
    with contextlib.closing(agent.env):
        if variant == "frozen":
            with contextlib.closing(smc_envs.PersistentResetOptions(gym.make(ARM), PAYLOAD)) as probe:
                for episode in range(ADAPT_EPISODES):
                    result = run_episode(agent, probe, seed if episode == 0 else None)
                    successes.append(result["success"])
                    returns.append(result["return"])
                    adapts.append(0)
        else:
            for episode in range(ADAPT_EPISODES):
                before = agent.total_rules["adapt"]
                agent.learn(10**6, callback=StopTrainingOnMaxEpisodes(1), reset_num_timesteps=episode == 0)
                successes.append(bool(agent.ep_success_buffer[-1]))
                returns.append(float(agent.ep_info_buffer[-1]["r"]))
                adapts.append(agent.total_rules["adapt"] - before)
    print(f"seed {seed} payload, {variant}: successes {successes}, adapt rule {adapts}, returns {np.round(returns, 1)}", flush=True)
    return {"successes": successes, "adapts": adapts, "returns": returns}


def ball_hyperparams() -> dict:
    """GP-MPC's BallBalance entry of zoo/hyperparams/gp_mpc.yml, without the zoo's own keys."""
    from zoo.hyperparams import get_hyperparams, preprocess
    from zoo.registry import get

    hyperparams, _ = get_hyperparams(get("gp_mpc").hyperparams_path(), BALL)
    return preprocess(hyperparams).algo_kwargs


def held(episode: dict) -> bool:
    errors = np.array(episode["errors"])
    return len(errors) >= 300 and float(np.mean(errors[-100:] < 0.05)) >= 0.8


def ball_task(seed: int) -> dict:
    """BallBalance, passive human: train, and evaluate after each of BALL_CHECKPOINTS environment steps."""
    torch.set_num_threads(1)
    agent = _agent(gym.make(BALL, human="passive"), seed, **ball_hyperparams())
    evaluation = gym.make(BALL, human="passive")
    checkpoints = []
    with contextlib.closing(agent.env), contextlib.closing(evaluation):
        ball_checkpoints(agent, evaluation, seed, checkpoints)
    return {"seed": seed, "checkpoints": checkpoints}


def ball_checkpoints(agent: GPMPC, evaluation: gym.Env, seed: int, checkpoints: list[dict]) -> None:
    """Train up to each of BALL_CHECKPOINTS environment steps and append the evaluation there to `checkpoints`."""
    for steps in BALL_CHECKPOINTS:
        agent.learn(steps - agent.num_timesteps, reset_num_timesteps=not checkpoints)  # a later call goes on with the episode
        episodes = [run_episode(agent, evaluation, s) for s in BALL_EVAL_SEEDS]
        fractions = [float(np.mean(np.array(e["errors"][-100:]) < 0.05)) for e in episodes]
        checkpoints.append({"steps": agent.num_timesteps, "episodes": agent._episode_num, "held": [held(e) for e in episodes],
                            "lengths": [len(e["errors"]) for e in episodes], "fractions": fractions,
                            "dataset": agent.model.n_points})
        print(f"seed {seed} BallBalance: {agent.num_timesteps} steps ({agent._episode_num} episodes), lengths "
              f"{checkpoints[-1]['lengths']}, within 5 cm {['%.0f%%' % (100 * f) for f in fractions]}", flush=True)


def _run(task: tuple) -> dict:
    name, args = task
    return {"arm": arm_task, "ball": ball_task}[name](*args)


def arm_section(arms: list[dict]) -> list[str]:
    lines = ["### SMC/ArmDynamics-v0: success after training episodes (goal: >= 80% within 20)", "",
             "Success rate on the 10 evaluation episodes, per seed, and the mean final error (rad) over seeds.", "",
             "| training episodes | env steps | " + " | ".join(f"seed {a['seed']}" for a in arms) + " | mean final error | dataset (mean) |",
             "|---:|---:|" + "---:|" * len(arms) + "---:|---:|"]
    for i, chunk in enumerate(arms[0]["chunks"]):
        rates = " | ".join(f"{a['chunks'][i]['success']:.0%}" for a in arms)
        error = np.mean([a["chunks"][i]["error"] for a in arms])
        dataset = np.mean([a["chunks"][i]["dataset"] for a in arms])
        lines.append(f"| {chunk['episodes']} | {chunk['steps']} | {rates} | {error:.3f} | {dataset:.0f} |")
    reached = [next((c["steps"] for c in a["chunks"] if c["success"] >= 0.8), None) for a in arms]
    lines += ["", f"Environment steps to 80% success, per seed: {', '.join(str(r) if r else 'not reached' for r in reached)}."]
    lines += ["", "How that compares with tuned SB3 baselines: the headline section, benchmarks/fair_headline.py."]
    return lines


def adaptation_section(arms: list[dict]) -> list[str]:
    lines = ["### Adaptation: a 0.5 kg payload at the hand from then on (goal: success again within 3 episodes)", "",
             f"{ADAPT_EPISODES} payload episodes (new goals each) after the 20 training episodes, from the same saved agent "
             "with the same episode seeds: *online* is GP-MPC as it is (it learns while it acts); *no adapt rule* "
             "switches rule 3 off (surprising points are only added); *frozen* does not learn. Cells: success per episode "
             "(1/0) and, in brackets, how often the adapt rule fired in it. Success needs the arm within 0.05 rad and "
             "still at the end, so the episode returns (dense reward, -|q - q*| summed) are given too.", "",
             "| seed | " + " | ".join(VARIANTS) + " | first success (online) |", "|---:|" + ":---|" * len(VARIANTS) + "---:|"]
    totals = {v: 0 for v in VARIANTS}
    returns = {v: [] for v in VARIANTS}
    for arm in arms:
        cells = []
        for variant in VARIANTS:
            result = arm["adaptation"][variant]
            totals[variant] += sum(result["successes"])
            returns[variant] += result["returns"]
            cells.append(" ".join(f"{int(s)}" + (f"({a})" if variant != "frozen" else "")
                                  for s, a in zip(result["successes"], result["adapts"])))
        online = arm["adaptation"]["online"]["successes"]
        first = next((i + 1 for i, s in enumerate(online) if s), None)
        lines.append(f"| {arm['seed']} | " + " | ".join(cells) + f" | {first if first else 'none'} |")
    n = ADAPT_EPISODES * len(arms)
    lines += ["", "Over all seeds: successes " + ", ".join(f"{v} {totals[v]}/{n}" for v in VARIANTS)
              + "; mean episode return (worst episode) " + ", ".join(f"{v} {np.mean(returns[v]):.1f} ({min(returns[v]):.1f})"
                                                           for v in VARIANTS) + "."]
    return lines


def ball_section(balls: list[dict]) -> list[str]:
    lines = ["### SMC/BallBalance-v0, passive human (goal: ball held within 5 cm after at most 3,000 steps)", "",
             "Settings of `zoo/hyperparams/gp_mpc.yml`. Cells: evaluation episodes (seeds 500-502) that held the ball "
             "(all 300 steps on the plank, within 5 cm of the set-point in >= 80% of the last 100), then each episode's "
             "fraction of the last 100 steps within 5 cm (a short episode: the ball rolled off); in brackets after the seed's "
             "cell, the training episodes it had taken by then.", "",
             "| training steps | " + " | ".join(f"seed {b['seed']}" for b in balls) + " |", "|---:|" + ":---|" * len(balls)]
    for i, steps in enumerate(BALL_CHECKPOINTS):
        cells = []
        for ball in balls:
            c = ball["checkpoints"][i]
            detail = ", ".join(f"{f:.0%}" if n >= 300 else f"off at {n}" for f, n in zip(c["fractions"], c["lengths"]))
            cells.append(f"{sum(c['held'])}/{len(c['held'])} ({detail}) [{c['episodes']} episodes]")
        lines.append(f"| {steps:,} | " + " | ".join(cells) + " |")
    first = [next((f"{steps:,}" for steps, c in zip(BALL_CHECKPOINTS, ball["checkpoints"]) if all(c["held"])), "never") for ball in balls]
    last = [ball["checkpoints"][-1]["held"] for ball in balls]
    lines += ["", f"First checkpoint at which every evaluation episode held the ball, per seed: {', '.join(first)}. "
              f"At {BALL_CHECKPOINTS[-1]:,} steps {sum(map(sum, last))}/{sum(map(len, last))} episodes held: more data does not "
              "always help (a seed that held everything earlier can drop the ball later)."]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2, help="tasks at once (each single-threaded)")
    parser.add_argument("--parts", nargs="+", choices=("arm", "ball"), default=["arm", "ball"])
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    tasks = [(part, (seed,)) for part in args.parts for seed in args.seeds]
    with multiprocessing.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
        outputs = pool.map(_run, tasks, chunksize=1)
    results = {(part, seed): output for (part, (seed,)), output in zip(tasks, outputs)}
    minutes = (time.perf_counter() - start) / 60
    measured = (f"Measured {datetime.date.today().isoformat()} by `python benchmarks/gp_mpc_learning.py --seeds "
                f"{' '.join(map(str, args.seeds))} --parts {' '.join(args.parts)}` ({minutes:.0f} min for the parts run together, "
                f"{args.jobs} {'task' if args.jobs == 1 else 'tasks'} at once, one thread each).")
    sections = []
    if "arm" in args.parts:
        arms = [results[("arm", seed)] for seed in args.seeds]
        sections.append((START, END, "\n".join([
            START, "## GP-MPC learning", "",
            f"{measured} Default GPMPC settings (RRT* off) on ArmDynamics. Evaluation: 10 episodes with seeds "
            "1000-1009, success = `info['is_success']` at the end.", "",
            *arm_section(arms), "", *adaptation_section(arms), END])))
    if "ball" in args.parts:
        balls = [results[("ball", seed)] for seed in args.seeds]
        sections.append((BALL_START, BALL_END, "\n".join([BALL_START, "## GP-MPC ball balancing", "", measured, "", *ball_section(balls), BALL_END])))
    for start_marker, end_marker, section in sections:
        print(section)
        if not args.no_write:
            write_section(section, start_marker, end_marker)
    return 0


if __name__ == "__main__":
    sys.exit(main())
