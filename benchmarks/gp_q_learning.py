"""What GP-Q learns, next to GP-MPC and SAC: ball balancing, safety while learning, arm reaching, latency, memory.

    python benchmarks/gp_q_learning.py [--seeds 0 1 2] [--jobs 2] [--steps 3000] [--arm-episodes 20] [--humans ...] [--agents gp_q gp_q_no_limits gp_mpc sac]
                                       [--no-arm] [--no-write]

In one run, on one machine, written into docs/benchmarks.md (each seed and agent is a
separate, single-threaded process; `--jobs` run at once):
1. SMC/BallBalance-v0 with the cooperative, passive and noisy human: GP-Q and GP-MPC (the
   settings of zoo/hyperparams/gp_q.yml and gp_mpc.yml) and SB3 SAC (the zoo's tuned entry of zoo/hyperparams/sac.yml) train for
   `--steps` environment steps (3000 = 5 minutes at 10 Hz); then 3 evaluation episodes
   (seeds 800-802, no learning) give the hold fraction: the fraction of the 300 steps with
   the ball within 5 cm of the set-point (steps after the ball left the plank count as not
   held). Goal for GP-Q with the cooperative human: at least 80%. `gp_q_no_limits` is GP-Q without the
   zoo's plank-angle bound on its looks (`state_limits`), as it was before 2026-12-22. The same trained GP-Q agents are
   evaluated a second time acting on their look's rewards alone (`lookahead_value=False`): what
   the Q-function adds to the model's look.
2. Safety while learning, same runs: the safety layer's interventions summed over all
   training episodes (`info["safety_interventions"]` at each episode's end: acceleration,
   angle and height limits) and the height/angle limit hits among them. Goal: GP-Q's count
   at most a tenth of SAC's. The layer guarantees that no executed command exceeds a limit.
3. SMC/ArmDynamics-v0: GP-Q and GP-MPC (default settings) train in chunks of 5 episodes up
   to `--arm-episodes`; after each chunk, 10 evaluation episodes (seeds 1000-1009) give the
   success rate.
4. Decision latency of `predict` (median, 95th percentile) during the BallBalance evaluation
   and the peak resident memory of each process (it holds the agent at its data caps).
Each finished task's result is kept in benchmarks/results/gp_q_learning/ (one JSON per task,
committed, named by the task and a hash of the agent's settings and the evaluation seeds); a rerun
reuses them, so an interrupted run continues where it stopped, also in a fresh checkout, and a
changed setting reruns only the tasks it changes.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import multiprocessing
import os
import resource
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

import smc_envs  # noqa: E402, F401
from smc_agents.gp_mpc import GPMPC  # noqa: E402
from smc_agents.gp_q import GPQ  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-gp-q-learning:start -->", "<!-- bench-gp-q-learning:end -->"
ARM, BALL = "SMC/ArmDynamics-v0", "SMC/BallBalance-v0"
HUMANS = ("cooperative", "passive", "noisy")
BALL_EVAL_SEEDS = (800, 801, 802)  # never used while GP-Q's settings were chosen (that used 500-502 and 600-602)
ARM_EVAL_SEEDS = range(1000, 1010)
AGENTS = ("gp_q", "gp_q_no_limits", "gp_mpc", "sac")  # gp_q_no_limits: the zoo's gp_q without its state_limits (see gp_q.yml)


class SafetyCount(BaseCallback):
    """Sums the safety layer's per-episode counts over every training episode (read at each episode's end)."""

    def __init__(self) -> None:
        super().__init__()
        self.interventions, self.limit_hits, self.episodes = 0, 0, 0

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"]):
            if done:
                self.episodes += 1
                self.interventions += int(info["safety_interventions"])
                self.limit_hits += int(info["safety_angle"]) + int(info["safety_height"])
        return True


def zoo_hyperparams(algo: str, env_id: str) -> dict:
    """The zoo's entry for `algo` on `env_id`, without the zoo's own keys."""
    from zoo.hyperparams import get_hyperparams, preprocess
    from zoo.registry import get

    hyperparams, _ = get_hyperparams(get(algo).hyperparams_path(), env_id)
    return preprocess(hyperparams).algo_kwargs


def agent_hyperparams(algo: str, env_id: str) -> dict:
    """The zoo's settings of `algo`; gp_q_no_limits: gp_q's without `state_limits`."""
    if algo == "gp_q_no_limits":
        return {key: value for key, value in zoo_hyperparams("gp_q", env_id).items() if key != "state_limits"}
    return zoo_hyperparams(algo, env_id)


def make_agent(algo: str, env: gym.Env, seed: int, env_id: str):
    if algo == "sac":  # the zoo's tuned entry (plain env: the entry has no n_envs or normalize)
        agent = SAC("MlpPolicy", env, seed=seed, verbose=0, **zoo_hyperparams("sac", env_id))
    else:
        agent = {"gp_q": GPQ, "gp_q_no_limits": GPQ, "gp_mpc": GPMPC}[algo](env, seed=seed, **agent_hyperparams(algo, env_id))
    agent.set_logger(configure(None, []))
    return agent


def evaluate(agent, env: gym.Env, seed: int) -> tuple[dict, list[float]]:
    """One episode of deterministic actions, no learning: return, length, hold fraction, success; predict latencies."""
    obs, _ = env.reset(seed=seed)
    start, done, errors, latencies, episode_return = True, False, [], [], 0.0
    while not done:
        began = time.perf_counter()
        action, _ = agent.predict(obs, episode_start=np.array([start]), deterministic=True)
        latencies.append(time.perf_counter() - began)
        start = False
        obs, reward, terminated, truncated, info = env.step(action)
        errors.append(info["task_error"])
        episode_return += float(reward)
        done = terminated or truncated
    steps = env.spec.max_episode_steps or len(errors)
    held = float(np.sum(np.array(errors) < 0.05)) / steps
    return {"return": episode_return, "length": len(errors), "held": held, "success": bool(info["is_success"])}, latencies


def ball_task(algo: str, human: str, seed: int, steps: int) -> dict:
    torch.set_num_threads(1)
    env = gym.make(BALL, human=human)
    agent = make_agent(algo, env, seed, BALL)
    safety = SafetyCount()
    began = time.perf_counter()
    agent.learn(steps, callback=safety)
    train_s = time.perf_counter() - began
    episodes, latencies, ablation = [], [], []
    with contextlib.closing(gym.make(BALL, human=human)) as evaluation:
        for s in BALL_EVAL_SEEDS:
            episode, times = evaluate(agent, evaluation, s)
            episodes.append(episode)
            latencies += times
        if algo.startswith("gp_q") and agent.lookahead_actions:  # the same trained agent, acting on its look's rewards alone
            agent.lookahead_value = False
            ablation = [evaluate(agent, evaluation, s)[0] for s in BALL_EVAL_SEEDS]
    env.close()
    result = {"algo": algo, "human": human, "seed": seed, "episodes": episodes, "ablation_episodes": ablation, "interventions": safety.interventions,
              "limit_hits": safety.limit_hits, "train_episodes": safety.episodes, "train_s": train_s,
              "latency_ms": 1e3 * np.array(latencies), "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    print(f"{algo} {human} seed {seed}: held {[round(e['held'], 2) for e in episodes]}, interventions {safety.interventions}, "
          f"limit hits {safety.limit_hits}, {train_s:.0f} s", flush=True)
    return result


def arm_task(algo: str, seed: int, episodes: int) -> dict:
    torch.set_num_threads(1)
    agent = make_agent(algo, gym.make(ARM), seed, ARM)
    chunks = []
    with contextlib.closing(gym.make(ARM)) as evaluation:
        for chunk in range(max(episodes // 5, 1)):
            agent.learn(5 * 100 if episodes >= 5 else episodes * 100, reset_num_timesteps=chunk == 0)
            results = [evaluate(agent, evaluation, s)[0] for s in ARM_EVAL_SEEDS]
            chunks.append({"episodes": agent._episode_num, "success": float(np.mean([r["success"] for r in results]))})
            print(f"{algo} ArmDynamics seed {seed}: {agent._episode_num} episodes, success {chunks[-1]['success']:.0%}", flush=True)
    agent.env.close()
    return {"algo": algo, "seed": seed, "chunks": chunks}


CACHE = os.path.join(ROOT, "benchmarks", "results", "gp_q_learning")  # one JSON per finished task: a rerun reuses them


def _cache_path(task: tuple) -> str:
    """The task's result file: its arguments and a hash of what else makes its numbers (settings, evaluation seeds)."""
    import hashlib

    name, args = task
    algo, env_id, seeds = (args[0], BALL, BALL_EVAL_SEEDS) if name == "ball" else (args[0], ARM, tuple(ARM_EVAL_SEEDS))
    hyperparams = agent_hyperparams(algo, env_id)
    settings = {"hyperparams": hyperparams, "eval_seeds": seeds}
    if algo.startswith("gp_q") and hyperparams.get("max_action_change") is not None:
        settings["babbling"] = "rate-limited"  # GP-Q's babbling under max_action_change changed on 2026-12-17 (same settings)
    if algo.startswith("gp_q") and hyperparams.get("state_limits"):
        settings["limits"] = "in every branch"  # since 2026-12-22 the no-known-option fallback keeps to state_limits too
    if algo.startswith("gp_q"):
        settings["q_rebuild"] = "keeps the learned targets"  # since 2026-12-22 (before: the rebuilt Q-function restarted from the rewards)
    settings = json.dumps(settings, sort_keys=True, default=str)
    digest = hashlib.sha256(settings.encode()).hexdigest()[:10]
    return os.path.join(CACHE, f"{name}-" + "-".join(map(str, args)) + f"-{digest}.json")


def _task_name(task: tuple) -> str:
    name, args = task
    return f"{args[0]} {args[1]} seed {args[2]}" if name == "ball" else f"{args[0]} ArmDynamics seed {args[1]}"


def _run(task: tuple) -> dict:
    """Run one task, or read its result from CACHE when an earlier (interrupted) run finished it."""
    name, args = task
    path = _cache_path(task)
    if os.path.exists(path):
        with open(path) as handle:
            result = json.load(handle)
    else:
        result = {"ball": ball_task, "arm": arm_task}[name](*args)
        os.makedirs(CACHE, exist_ok=True)
        with open(path + ".tmp", "w") as handle:
            json.dump(result, handle, default=lambda x: x.tolist() if isinstance(x, np.ndarray) else float(x))
        os.replace(path + ".tmp", path)
    if "latency_ms" in result:
        result["latency_ms"] = np.asarray(result["latency_ms"])
    return result


class HoldStill:
    """The reference the hold fractions are read against: the robot's end never moves (the zero command), no learning."""

    def __init__(self, action_space: gym.spaces.Box) -> None:
        self.action = np.zeros(action_space.shape, dtype=action_space.dtype)

    def predict(self, obs: np.ndarray, **_: object) -> tuple[np.ndarray, None]:
        return self.action, None


def hold_still_episodes(human: str) -> list[dict]:
    """The evaluation episodes of `HoldStill` with `human` (seconds: nothing learns)."""
    with contextlib.closing(gym.make(BALL, human=human)) as env:
        return [evaluate(HoldStill(env.action_space), env, seed)[0] for seed in BALL_EVAL_SEEDS]


def ball_section(balls: list[dict], steps: int) -> list[str]:
    lines = [f"### SMC/BallBalance-v0 after {steps} training steps: hold fraction and safety while learning", "",
             "Hold: fraction of each evaluation episode's 300 steps with the ball within 5 cm of the set-point (seeds "
             f"{BALL_EVAL_SEEDS[0]}-{BALL_EVAL_SEEDS[-1]}; "
             "mean over seeds and episodes, worst episode in brackets). Interventions: the safety layer's, summed over every "
             "training episode (mean over seeds); limit hits: its angle and height interventions among them. `hold still`: the "
             "robot's end never moves (no learning), the reference a hold fraction is read against; the cooperative human "
             "balances the ball alone for much of the time.", "",
             "| human | agent | seeds | hold (worst) | interventions | limit hits | training episodes | training time (s) |",
             "|:---|:---|:---|---:|---:|---:|---:|---:|"]
    for human in HUMANS:
        if any(b["human"] == human for b in balls):
            still = [e["held"] for e in hold_still_episodes(human)]
            lines.append(f"| {human} | hold still | - | {np.mean(still):.0%} ({min(still):.0%}) | - | - | - | - |")
        for algo in AGENTS:
            runs = [b for b in balls if b["human"] == human and b["algo"] == algo]
            if not runs:
                continue
            held = [e["held"] for b in runs for e in b["episodes"]]
            seeds = ", ".join(str(b["seed"]) for b in sorted(runs, key=lambda b: b["seed"]))
            lines.append(f"| {human} | {algo} | {seeds} | {np.mean(held):.0%} ({min(held):.0%}) | {np.mean([b['interventions'] for b in runs]):.0f} | "
                         f"{np.mean([b['limit_hits'] for b in runs]):.0f} | {np.mean([b['train_episodes'] for b in runs]):.0f} | "
                         f"{np.mean([b['train_s'] for b in runs]):.0f} |")
            ablated = [e["held"] for b in runs for e in b.get("ablation_episodes", [])]
            if ablated:
                lines.append(f"| {human} | {algo}, look without the Q value (same agents) | {seeds} | {np.mean(ablated):.0%} ({min(ablated):.0%}) | - | - | - | - |")
    return lines


def latency_section(balls: list[dict]) -> list[str]:
    lines = ["### Decision latency and memory (BallBalance evaluation, at the data caps)", "",
             "| agent | median latency (ms) | 95th percentile (ms) | peak process memory (MB) |", "|:---|---:|---:|---:|"]
    for algo in AGENTS:
        runs = [b for b in balls if b["algo"] == algo]
        if runs:
            latency = np.concatenate([b["latency_ms"] for b in runs])
            lines.append(f"| {algo} | {np.median(latency):.1f} | {np.percentile(latency, 95):.1f} | "
                         f"{max(b['peak_rss_mb'] for b in runs):.0f} |")
    return lines


def arm_section(arms: list[dict]) -> list[str]:
    seeds = sorted({a["seed"] for a in arms})
    lines = ["### SMC/ArmDynamics-v0: success against training episodes, GP-Q next to GP-MPC", "",
             "Success rate on 10 evaluation episodes (seeds 1000-1009) per seed.", "",
             "| training episodes | " + " | ".join(f"gp_q seed {s}" for s in seeds) + " | " + " | ".join(f"gp_mpc seed {s}" for s in seeds) + " |",
             "|---:|" + "---:|" * (2 * len(seeds))]
    by = {(a["algo"], a["seed"]): a for a in arms}
    for i, chunk in enumerate(by[("gp_q", seeds[0])]["chunks"]):
        cells = [f"{by[(algo, s)]['chunks'][i]['success']:.0%}" for algo in ("gp_q", "gp_mpc") for s in seeds]
        lines.append(f"| {chunk['episodes']} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2, help="tasks at once (each single-threaded)")
    parser.add_argument("--steps", type=int, default=3000, help="BallBalance training steps per run")
    parser.add_argument("--arm-episodes", type=int, default=20, help="ArmDynamics training episodes (chunks of 5)")
    parser.add_argument("--humans", nargs="+", default=list(HUMANS), choices=HUMANS)
    parser.add_argument("--agents", nargs="+", default=list(AGENTS), choices=AGENTS, help="BallBalance agents")
    parser.add_argument("--no-arm", action="store_true", help="leave out the ArmDynamics part")
    parser.add_argument("--cached-only", action="store_true",
                        help="write the section from the tasks finished so far (logs/bench/gp_q_learning/), naming the missing ones")
    parser.add_argument("--no-write", action="store_true", help="print only, leave docs/benchmarks.md alone")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    tasks = [("ball", (algo, human, seed, args.steps)) for human in args.humans for algo in args.agents for seed in args.seeds]
    if not args.no_arm:
        tasks += [("arm", (algo, seed, args.arm_episodes)) for algo in ("gp_q", "gp_mpc") for seed in args.seeds]
    missing = []
    if args.cached_only:
        missing = [task for task in tasks if not os.path.exists(_cache_path(task))]
        tasks = [task for task in tasks if task not in missing]
    with multiprocessing.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
        results = pool.map(_run, tasks, chunksize=1)
    balls = [r for r in results if "human" in r]
    arms = [r for r in results if "chunks" in r]
    section = "\n".join([
        START,
        "## GP-Q learning",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/gp_q_learning.py --seeds {' '.join(map(str, args.seeds))} "
        f"--steps {args.steps} --arm-episodes {args.arm_episodes} --humans {' '.join(args.humans)} --agents {' '.join(args.agents)}"
        f"{' --no-arm' if args.no_arm else ''}{' --cached-only' if args.cached_only else ''}` (this call {(time.perf_counter() - start) / 60:.0f} min, reusing the tasks "
        f"finished earlier; {args.jobs} tasks at once, one thread each, on a shared 2-core machine). GP-Q, GP-MPC and SAC with the settings of zoo/hyperparams/gp_q.yml, gp_mpc.yml and sac.yml (SAC's tuned by `smc-zoo tune`). "
        f"GP-Q's BallBalance settings were chosen by hand on training seed 0 with evaluation seeds 500-502 and 600-602; the "
        f"evaluation seeds here ({', '.join(map(str, BALL_EVAL_SEEDS))}) were not used while choosing them, but the choice of the "
        f"plank-angle `state_limits` as the setting (2026-12-22) was made on this benchmark's results; the compare section below "
        f"(fresh seeds) is its held-out test. `gp_q_no_limits`: the same without `state_limits` (the setting before).",
        "",
        *([f"Not finished yet, so not in the tables: {', '.join(map(_task_name, missing))}.", ""] if missing else []),
        *ball_section(balls, args.steps),
        "",
        *latency_section(balls),
        "",
        *(arm_section(arms) if arms else ["ArmDynamics: not measured in this run (run without `--no-arm`)."]),
        END,
    ])
    print(section)
    if not args.no_write:
        write_section(section, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
