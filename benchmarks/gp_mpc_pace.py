"""GP-MPC at the thesis's pace (paper C, issue 16): success on ArmDynamics after a few hundred steps.

    python benchmarks/gp_mpc_pace.py [--seeds 0 1 2 3 4] [--parts reach distractors] [--jobs 2]
                                     [--variants ...] [--no-write] [--from-results]

In one run, on one machine, written into docs/benchmarks.md (section bench-gp-mpc-pace; results in
benchmarks/results/gp_mpc_pace.json). Each seed is a separate, single-threaded process.
- `reach`: SMC/ArmDynamics-v0 with its default random targets and GPMPC's default settings
  (the first 100 steps babble; the disturbance estimate on, `disturbance_rate=0.3`). After 100,
  200, 240, 300, 500 and 1,000 training steps (5 to 50 s of interaction at 20 Hz), 10 evaluation
  episodes with `predict` (no learning) on seeds 9000-9009, never used in training or while
  developing (development used 5000-5009). Also a `disturbance_rate=0` run, the ablation.
- `distractors`: the same with `distractor_dims=12` (noise signals): 21 state and 3 action
  dimensions, 24 model inputs before relevance determination, which should drop the 12.
- `adaptation`: the agent trained for 300 steps meets a 0.5 kg payload at the hand, or the weak
  motor (`motor_gain=0.5`), from step 50 of an episode, and keeps it in the next two episodes
  (episode seeds 8000 + seed, fresh). Four variants from the same saved agent on the same
  episodes: *online* (GP-MPC as it is: it learns while it acts), *no adapt rule* (the same,
  the adapt rule switched off), *frozen* (`predict`, no learning; the disturbance estimate
  still runs, it is part of the controller) and *frozen, no estimate*. Goal (issue 16):
  success again within one episode of the change (at the end of the next episode), on every seed.
- `ratio`: steps to 80% success of GP-MPC and of SAC + HER, the best baseline of the headline
  (benchmarks/fair_headline.py: on its 500-step grid SAC+HER needed 7,400 steps, tuned SAC, TD3
  and PPO at least 17,900, 20,000 and 48,200), through the zoo's `compare` runs on one 100-step
  grid (10 episodes a checkpoint, every run stopping at its first checkpoint at 80%), seeds
  200-204 (evaluation seeds 10200-10204). Run numbers in benchmarks/results/gp_mpc_pace_ratio/
  (committed: a fresh checkout restores them instead of rerunning). Goal (issue 16): 20x.
Reported per checkpoint (reach, distractors): the success rate (mean over seeds, 95% bootstrap interval, per seed),
the median final error, the model's points and inputs, the median decision time of the
evaluation decisions, and the training's compute time. Goals (issue 16): at least 80% success
after at most 300 steps on every seed (240 as the stretch), median decision under 25 ms.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import multiprocessing
import os
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

import smc_envs  # noqa: E402, F401
from smc_agents import GPMPC  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402
from fair_headline import bootstrap_mean, bootstrap_ratio, run_compare, steps_to_threshold  # noqa: E402
from gp_mpc_learning import run_episode  # noqa: E402

START, END = "<!-- bench-gp-mpc-pace:start -->", "<!-- bench-gp-mpc-pace:end -->"
RESULTS = os.path.join(ROOT, "benchmarks", "results", "gp_mpc_pace.json")
ARM = "SMC/ArmDynamics-v0"
EVAL_SEEDS = range(9000, 9010)
CHECKPOINTS = (100, 200, 240, 300, 500, 1000)  # runs made before 2026-12-20 stop at 500
GOAL_STEPS, STRETCH_STEPS, GOAL_RATE, LATENCY_GOAL_MS = 300, 240, 0.8, 25.0
# the adaptation part: a perturbation from CHANGE_STEP of the first of ADAPT_EPISODES episodes, then from their start
PERTURBATIONS = {"payload 0.5 kg": {"payload_mass": 0.5}, "weak motor (gain 0.5)": {"motor_gain": 0.5}}
ADAPT_STEPS, CHANGE_STEP, ADAPT_EPISODES, ADAPT_SEED = 300, 50, 3, 8000
# variant -> (GPMPC arguments, learns while it acts)
ADAPT_VARIANTS = {"online": ({}, True), "no adapt rule": ({"adapt_threshold": float("inf")}, True),
                  "frozen": ({}, False), "frozen, no estimate": ({"disturbance_rate": 0.0}, False)}
ADAPT_PLOT = os.path.join(ROOT, "docs", "images", "bench_gp_mpc_adaptation.png")
PACE_PLOT = os.path.join(ROOT, "docs", "images", "bench_gp_mpc_pace.png")
# the ratio part: algo -> budget (steps), through the zoo's compare on one grid
RATIO_ALGOS, RATIO_SEEDS, RATIO_GRID = {"gp_mpc": 1000, "her": 20000}, list(range(200, 205)), 100
RATIO_RESULTS = os.path.join(ROOT, "benchmarks", "results", "gp_mpc_pace_ratio")
RATIO_LOGS = os.path.join("logs", "gp_mpc_pace_ratio")
RATIO_GOAL = 20.0
# part -> (env kwargs, GPMPC arguments) per variant; the adaptation part's variants are its perturbations
PARTS = {
    "reach": {"default": ({}, {}), "no disturbance estimate": ({}, {"disturbance_rate": 0.0})},
    "distractors": {"default, 12 distractors": ({"distractor_dims": 12}, {})},
    "adaptation": {name: ({}, {}) for name in PERTURBATIONS},
    "ratio": {},
}


def evaluate(agent: GPMPC, env_kwargs: dict) -> dict:
    """EVAL_SEEDS episodes with predict (no learning): successes, final errors, decision times (s)."""
    successes, errors, decisions = [], [], []
    with contextlib.closing(gym.make(ARM, **env_kwargs)) as env:
        for seed in EVAL_SEEDS:
            obs, _ = env.reset(seed=seed)
            start, done = True, False
            while not done:
                began = time.perf_counter()
                action, _ = agent.predict(obs, episode_start=np.array([start]), deterministic=True)
                decisions.append(time.perf_counter() - began)
                start = False
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            successes.append(bool(info["is_success"]))
            errors.append(float(info["task_error"]))
    return {"successes": successes, "errors": errors, "decision_ms": 1e3 * float(np.median(decisions))}


class ChangeFromStep(gym.Wrapper):
    """The perturbation from CHANGE_STEP of the first episode, then from the start of every later one."""

    def __init__(self, env: gym.Env, perturbation: dict) -> None:
        super().__init__(env)
        self.perturbation, self.resets = perturbation, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        start = CHANGE_STEP if self.resets == 0 else 0
        self.resets += 1
        return self.env.reset(seed=seed, options={name: {"value": value, "start_step": start} for name, value in self.perturbation.items()})


class Trace(BaseCallback):
    """Per training step: the task error and the adapt rule's firings so far; stops after ADAPT_EPISODES episodes."""

    def __init__(self) -> None:
        super().__init__()
        self.errors, self.adapts, self.successes, self.ends = [], [], [], []

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        self.errors.append(float(info["task_error"]))
        self.adapts.append(int(self.model.total_rules["adapt"]))
        if self.locals["dones"][0]:
            self.successes.append(bool(info["is_success"]))
            self.ends.append(len(self.errors))
        return len(self.successes) < ADAPT_EPISODES


def adapt_variant(path: str, perturbation: dict, seed: int, variant: str) -> dict:
    """ADAPT_EPISODES episodes across the change from the saved agent: per step errors and adapt firings."""
    overrides, learns = ADAPT_VARIANTS[variant]
    env = ChangeFromStep(gym.make(ARM), perturbation)
    agent = GPMPC.load(path, env=env, **overrides)
    agent.set_logger(configure(None, []))
    with contextlib.closing(agent.env):
        if learns:
            trace, before = Trace(), agent.total_rules["adapt"]
            agent.env.seed(ADAPT_SEED + seed)
            agent.learn(10**6, callback=trace, reset_num_timesteps=False)
            errors, successes, ends = trace.errors, trace.successes, trace.ends
            adapts = np.diff([before] + trace.adapts)
        else:  # the same episodes: the first reset seeded, the next ones following the env's generator
            errors, successes, ends = [], [], []
            for episode in range(ADAPT_EPISODES):
                result = run_episode(agent, env, ADAPT_SEED + seed if episode == 0 else None)
                errors += [float(error) for error in result["errors"]]
                successes.append(result["success"])
                ends.append(len(errors))
            adapts = [0] * len(errors)
    print(f"adaptation / {next(n for n, p in PERTURBATIONS.items() if p == perturbation)} / seed {seed} / {variant}: "
          f"successes {successes}, adapt rule {sum(adapts)}", flush=True)
    return {"errors": [round(e, 6) for e in errors], "adapt_firings": [int(a) for a in adapts], "successes": successes, "episode_ends": ends}


def adapt_seed(variant: str, seed: int) -> dict:
    """Train ADAPT_STEPS steps (as the reach part's default), then every adaptation variant from that agent."""
    agent = GPMPC(gym.make(ARM), seed=seed)
    agent.set_logger(configure(None, []))
    agent.learn(ADAPT_STEPS)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "agent")
        agent.save(path)
        runs = {name: adapt_variant(path, PERTURBATIONS[variant], seed, name) for name in ADAPT_VARIANTS}
    return {"part": "adaptation", "variant": variant, "seed": seed, "date": datetime.date.today().isoformat(), "variants": runs}


def run_seed(arguments: tuple) -> dict:
    """One variant on one seed: train to each checkpoint, evaluate there (the adaptation part: `adapt_seed`)."""
    part, variant, seed = arguments
    torch.set_num_threads(1)
    if part == "adaptation":
        return adapt_seed(variant, seed)
    env_kwargs, agent_kwargs = PARTS[part][variant]
    agent = GPMPC(gym.make(ARM, **env_kwargs), seed=seed, **agent_kwargs)
    agent.set_logger(configure(None, []))
    checkpoints, train_s = [], 0.0
    for steps in CHECKPOINTS:
        began = time.process_time()
        agent.learn(steps - agent.num_timesteps, reset_num_timesteps=agent.num_timesteps == 0)
        train_s += time.process_time() - began
        result = evaluate(agent, env_kwargs)
        result.update(steps=steps, train_cpu_s=train_s, points=agent.model.n_points,
                      inputs=len(agent.model.input_state_dims) + len(agent.model.input_action_dims),
                      distractors_kept=int(np.sum(agent.model.input_state_dims >= 9)))
        checkpoints.append(result)
        print(f"{part} / {variant} / seed {seed}: {steps} steps, success {np.mean(result['successes']):.0%}, "
              f"median decision {result['decision_ms']:.1f} ms, {result['points']} points", flush=True)
    return {"part": part, "variant": variant, "seed": seed, "date": datetime.date.today().isoformat(), "checkpoints": checkpoints}


def section(results: list[dict], seeds: list[int], ratio: dict[str, list[dict]] | None = None) -> str:
    rng = np.random.default_rng(0)
    lines = []
    goal_met = stretch_met = False
    latency_ms = float("nan")
    for part, variants in PARTS.items():
        for variant in variants:
            runs = sorted((r for r in results if r["part"] == part and r["variant"] == variant), key=lambda r: r["seed"])
            if not runs or part == "adaptation":
                continue
            lines += [f"### {variant} (seeds {', '.join(str(r['seed']) for r in runs)}; {measured_on(runs)})", "",
                      "| training steps | interaction (s) | success: mean [95% interval] | per seed | median final error (rad) | "
                      "model points | model inputs | median decision (ms) | training CPU time (s) |",
                      "|---:|---:|---|---|---:|---:|---:|---:|---:|"]
            for steps in CHECKPOINTS:
                cells = [c for r in runs for c in r["checkpoints"] if c["steps"] == steps]
                if len(cells) < len(runs):  # a checkpoint added after these runs were made
                    continue
                rates = np.array([np.mean(c["successes"]) for c in cells])
                mean, low, high = bootstrap_mean(rates, rng)
                if variant == "default" and steps == GOAL_STEPS:
                    goal_met = bool((rates >= GOAL_RATE).all())
                    latency_ms = float(np.median([c["decision_ms"] for c in cells]))
                if variant == "default" and steps == STRETCH_STEPS:
                    stretch_met = bool((rates >= GOAL_RATE).all())
                lines.append(f"| {steps} | {steps / 20:.0f} | {100 * mean:.0f}% [{100 * low:.0f}, {100 * high:.0f}] | "
                             f"{', '.join(f'{100 * r:.0f}%' for r in rates)} | {np.median([e for c in cells for e in c['errors']]):.3f} | "
                             f"{np.mean([c['points'] for c in cells]):.0f} | {np.mean([c['inputs'] for c in cells]):.0f} | "
                             f"{np.median([c['decision_ms'] for c in cells]):.1f} | {np.mean([c['train_cpu_s'] for c in cells]):.1f} |")
            if part == "distractors":
                kept = [c["distractors_kept"] for r in runs for c in r["checkpoints"] if c["steps"] == GOAL_STEPS]
                lines.append(f"\nDistractor inputs the model kept at {GOAL_STEPS} steps, per seed: {', '.join(map(str, kept))} of 12.")
            lines.append("")
    if lines:
        lines += [f"![GP-MPC success against training steps](images/{os.path.basename(PACE_PLOT)})", ""]
    return "\n".join([
        START,
        "## GP-MPC at the thesis's pace: ArmDynamics in a few hundred steps",
        "",
        f"Written {datetime.date.today().isoformat()} by `python benchmarks/gp_mpc_pace.py` (each variant and seed a "
        "single-threaded process, at most 2 at a time, on 2 CPU cores; results in benchmarks/results/gp_mpc_pace.json). SMC/ArmDynamics-v0 with its default random targets, "
        "GPMPC's default settings (100 steps of babbling, then planning; the disturbance estimate `disturbance_rate=0.3`). "
        f"Evaluation after each checkpoint: {len(EVAL_SEEDS)} episodes with `predict`, no learning, seeds 9000-9009 (never used in "
        "training or while developing); success = `info['is_success']` at the episode's end (within 0.05 rad and still). "
        f"Goal (issue 16): at least {100 * GOAL_RATE:.0f}% after at most {GOAL_STEPS} steps on every seed: "
        f"{'met' if goal_met else '**missed**'}; after {STRETCH_STEPS} (the stretch): {'met' if stretch_met else '**missed**'}; median "
        f"decision under {LATENCY_GOAL_MS:.0f} ms: {'met' if latency_ms < LATENCY_GOAL_MS else '**missed**'} ({latency_ms:.0f} ms at "
        f"{GOAL_STEPS} steps, timed in the evaluation episodes with two runs sharing the two cores). The ablation switches the "
        "disturbance estimate off and changes nothing else.",
        "",
        *lines,
        *adaptation_lines(results),
        *(ratio_lines(ratio) if ratio else []),
        END,
    ])


def measured_on(runs: list[dict]) -> str:
    """When a variant's runs were made (the results file keeps runs a later invocation did not redo)."""
    dates = sorted({r.get("date", "2026-12-19") for r in runs})  # the first runs, made 2026-12-19, carry no date
    return f"measured {', '.join(dates)}"


def adaptation_lines(results: list[dict]) -> list[str]:
    """Per perturbation: successes per episode and variant, the adapt rule's firings, the goal's verdict."""
    lines = []
    for perturbation in PERTURBATIONS:
        runs = sorted((r for r in results if r["part"] == "adaptation" and r["variant"] == perturbation), key=lambda r: r["seed"])
        if not runs:
            continue
        lines += [f"### Adaptation within one episode: {perturbation} (seeds {', '.join(str(r['seed']) for r in runs)}; "
                  f"{measured_on(runs)})", "",
                  f"The agent after {ADAPT_STEPS} training steps (the default above) meets the change at step {CHANGE_STEP} of "
                  f"episode 1 (of 100 steps); episodes 2 and {ADAPT_EPISODES} have it from their start (episode seeds "
                  f"{ADAPT_SEED} + seed). *online* learns while it acts (GP-MPC as it is), *no adapt rule* is the same with "
                  "the adapt rule off (`adapt_threshold=inf`: surprising points are only added), *frozen* does not learn (its "
                  "disturbance estimate still runs), *frozen, no estimate* neither. Cells: success at the end of episodes "
                  "1, 2, 3 (1/0) and, in brackets, the adapt rule's firings in each.", "",
                  f"| seed | {' | '.join(ADAPT_VARIANTS)} |", "|---:|" + ":---|" * len(ADAPT_VARIANTS)]
        for run in runs:
            cells = []
            for variant, (_, learns) in ADAPT_VARIANTS.items():
                result = run["variants"][variant]
                firings = [sum(result["adapt_firings"][a:b]) for a, b in zip([0] + result["episode_ends"][:-1], result["episode_ends"])]
                cells.append(" ".join(f"{int(s)}({f})" if learns else f"{int(s)}" for s, f in zip(result["successes"], firings)))
            lines.append(f"| {run['seed']} | {' | '.join(cells)} |")
        lines.append("")
        summary = []
        for variant in ADAPT_VARIANTS:
            per_episode = np.array([run["variants"][variant]["successes"] for run in runs], dtype=float)
            after_change = [np.mean(run["variants"][variant]["errors"][CHANGE_STEP:100]) for run in runs]
            summary.append(f"*{variant}* {', '.join(f'{int(per_episode[:, e].sum())}/{len(runs)}' for e in range(ADAPT_EPISODES))} "
                           f"(mean error after the change in episode 1: {np.mean(after_change):.3f} rad)")
        recovered = all(run["variants"]["online"]["successes"][1] for run in runs)
        near = []  # failed episodes that ended within 0.05 rad: the arm was there, but not still for the last 5 steps
        for run in runs:
            result = run["variants"]["online"]
            near += [result["errors"][end - 1] for success, end in zip(result["successes"], result["episode_ends"])
                     if not success and result["errors"][end - 1] < 0.05]
        failed = sum(not s for run in runs for s in run["variants"]["online"]["successes"])
        misses = (f" Of online's {failed} failed episodes, {len(near)} ended within 0.05 rad of the target "
                  f"({', '.join(f'{e:.3f}' for e in near) or 'none'} rad): there the arm was still moving (success needs "
                  "the error under 0.05 rad and the speed under 0.1 rad/s for the last 5 steps).") if failed else ""
        lines += [f"Successes in episodes 1, 2, 3 over the seeds: {'; '.join(summary)}. Goal: success again at the end of "
                  f"the episode after the change on every seed (online): {'met' if recovered else '**missed**'}.{misses}", ""]
    if lines:
        lines += [f"![GP-MPC adaptation](images/{os.path.basename(ADAPT_PLOT)})", ""]
    return lines


def ratio_runs(jobs: int) -> dict[str, list[dict]]:
    """The ratio part's compare runs (finished ones restored from RATIO_RESULTS, the rest run)."""
    return {algo: run_compare(RATIO_LOGS, algo, ARM, RATIO_SEEDS, budget, RATIO_GRID, {}, {}, jobs, GOAL_RATE, RATIO_RESULTS)
            for algo, budget in RATIO_ALGOS.items()}


def ratio_lines(runs: dict[str, list[dict]]) -> list[str]:
    """Steps to 80% per algorithm and seed, and the ratio of the means with its bootstrap interval."""
    rng = np.random.default_rng(0)
    lines = [f"### Steps to {100 * GOAL_RATE:.0f}% success against the best baseline (seeds {RATIO_SEEDS[0]}-{RATIO_SEEDS[-1]})", "",
             f"Through the zoo's `compare` runs (`smc-zoo compare --algos gp_mpc her --envs {ARM} --eval-freq {RATIO_GRID} "
             f"--eval-episodes 10 --stop-at-success {GOAL_RATE}`, budgets as below; settings: zoo/hyperparams/gp_mpc.yml and "
             "her.yml), evaluation seeds 10200-10204. SAC + HER is the best baseline of the headline section below (on its "
             "500-step grid: 7,400 steps to 80%, 5 of 5 seeds; tuned SAC, TD3 and PPO at least 17,900, 20,000 and 48,200): "
             "they are not rerun here. A seed that never reaches 80% counts at its budget.", "",
             "| algorithm | budget | steps to 80% per seed | reached | mean steps [95% interval] | wall time per run (min) |",
             "|---|---:|---|---:|---|---:|"]
    steps = {}
    for algo, budget in RATIO_ALGOS.items():
        hits = [steps_to_threshold(run) for run in runs[algo]]
        steps[algo] = np.array([budget if h is None else h for h in hits], dtype=float)
        mean, low, high = bootstrap_mean(steps[algo], rng)
        lines.append(f"| {algo} | {budget:,} | {', '.join('>' + f'{budget:,}' if h is None else f'{h:,}' for h in hits)} | "
                     f"{sum(h is not None for h in hits)}/{len(hits)} | {mean:,.0f} [{low:,.0f}, {high:,.0f}] | "
                     f"{np.mean([(r['wall_s'] or 0.0) / 60 for r in runs[algo]]):.1f} |")
    first = [float(run["success"][run["steps"] == RATIO_GRID][0]) for run in runs["gp_mpc"] if (run["steps"] == RATIO_GRID).any()]
    ratio, low, high = bootstrap_ratio(steps["her"], steps["gp_mpc"], rng)
    lines += ["", f"**GP-MPC needs {ratio:.0f}x fewer environment steps than SAC + HER to reach 80% success** (95% interval "
              f"[{low:.0f}, {high:.0f}]; {steps['her'].mean():,.0f} against {steps['gp_mpc'].mean():,.0f} steps, mean over "
              f"{len(RATIO_SEEDS)} seeds, checkpoints every {RATIO_GRID} steps). Goal (issue 16): at least {RATIO_GOAL:.0f}x: "
              f"{'met' if ratio >= RATIO_GOAL else '**missed**'}.", "",
              f"GP-MPC's success at the {RATIO_GRID}-step checkpoint, per seed: {', '.join(f'{100 * r:.0f}%' for r in first)}. "
              "The zoo's evaluation callback runs after a step and before the learning that step triggers (as SB3's "
              "off-policy algorithms train after their callbacks), and GP-MPC fits its first model when the babbling "
              f"episode ends, at step {RATIO_GRID}: it is evaluated there without one. The pace table above evaluates "
              "after the fit.", ""]
    return lines


def plot_pace(results: list[dict], ratio: dict[str, list[dict]] | None, path: str) -> None:
    """Success against training steps: the pace parts' variants (mean and range over seeds), and the ratio's compare runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2 if ratio else 1, figsize=(11 if ratio else 5.5, 3.8), squeeze=False)
    axis = axes[0, 0]
    for part, variants in PARTS.items():
        for variant in variants:
            runs = [r for r in results if r["part"] == part and r["variant"] == variant and part != "adaptation"]
            if not runs:
                continue
            steps = [s for s in CHECKPOINTS if all(any(c["steps"] == s for c in r["checkpoints"]) for r in runs)]
            rates = np.array([[np.mean(next(c["successes"] for c in r["checkpoints"] if c["steps"] == s)) for s in steps] for r in runs])
            line, = axis.plot(steps, 100 * rates.mean(axis=0), marker="o", markersize=3, label=f"{variant} ({len(runs)} seeds)")
            axis.fill_between(steps, 100 * rates.min(axis=0), 100 * rates.max(axis=0), color=line.get_color(), alpha=0.15)
    axis.axhline(100 * GOAL_RATE, color="black", linestyle=":", linewidth=0.8)
    axis.axvline(GOAL_STEPS, color="red", linestyle=":", linewidth=0.8)
    axis.set(xscale="log", xlabel="training steps (red: the goal's 300)", ylabel="success on 10 evaluation episodes (%)",
             title="GP-MPC, pace checkpoints (band: range over seeds)", ylim=(-3, 103))
    axis.legend(fontsize=7, loc="lower right")
    if ratio:
        axis = axes[0, 1]
        for algo, runs in ratio.items():
            for index, run in enumerate(runs):
                axis.plot(run["steps"], 100 * np.asarray(run["success"]), color="C0" if algo == "gp_mpc" else "C3",
                          linewidth=1.0, alpha=0.8, label=f"{algo} ({len(runs)} seeds)" if index == 0 else None)
        axis.axhline(100 * GOAL_RATE, color="black", linestyle=":", linewidth=0.8)
        axis.set(xscale="log", xlabel="environment steps", title="through smc-zoo compare (each run stops at 80%)", ylim=(-3, 103))
        axis.legend(fontsize=7, loc="center")
    figure.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def plot_adaptation(results: list[dict], path: str) -> None:
    """Median task error over the seeds against the step, across the change, one panel per perturbation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(PERTURBATIONS), figsize=(11, 3.8), sharey=True)
    for axis, perturbation in zip(np.atleast_1d(axes), PERTURBATIONS):
        runs = [r for r in results if r["part"] == "adaptation" and r["variant"] == perturbation]
        if not runs:
            continue
        length = min(len(r["variants"][v]["errors"]) for r in runs for v in ADAPT_VARIANTS)  # an unstable episode ends early
        for variant in ADAPT_VARIANTS:
            errors = np.array([r["variants"][variant]["errors"][:length] for r in runs])
            axis.plot(np.arange(errors.shape[1]), np.median(errors, axis=0), label=variant, linewidth=1.2)
        firings = np.array([r["variants"]["online"]["adapt_firings"][:length] for r in runs]).sum(axis=0)
        steps = np.flatnonzero(firings)
        axis.plot(steps, np.full(len(steps), 1.5), "|", color="black", markersize=6, label="adapt rule fires (online, any seed)")
        axis.axvline(CHANGE_STEP, color="red", linestyle=":", linewidth=1.0)
        for start in range(100, 100 * ADAPT_EPISODES, 100):
            axis.axvline(start, color="grey", linestyle="--", linewidth=0.8)
        axis.axhline(0.05, color="black", linestyle=":", linewidth=0.8)
        axis.set(yscale="log", xlabel="step (episodes of 100; red: the change)", title=f"{perturbation}, {len(runs)} seeds")
    np.atleast_1d(axes)[0].set_ylabel("median task error (rad)")
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="lower left")
    figure.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--parts", nargs="+", default=list(PARTS), choices=list(PARTS))
    parser.add_argument("--variants", nargs="+", help="run only these variants of the parts (default: all)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--from-results", action="store_true", help="rebuild the section from the stored results")
    args = parser.parse_args(argv)
    if args.from_results:
        with open(RESULTS) as handle:
            stored = json.load(handle)
        results, seeds = stored["runs"], stored["seeds"]
    else:
        work = [(part, variant, seed) for part in args.parts for variant in PARTS[part] for seed in args.seeds
                if args.variants is None or variant in args.variants]
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            results = list(pool.imap_unordered(run_seed, work))
        if os.path.isfile(RESULTS):  # keep the stored runs this invocation did not redo (--parts, --variants, --seeds)
            with open(RESULTS) as handle:
                redone = {(r["part"], r["variant"], r["seed"]) for r in results}
                results += [r for r in json.load(handle)["runs"] if (r["part"], r["variant"], r["seed"]) not in redone]
        seeds = sorted({r["seed"] for r in results})
        os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
        with open(RESULTS, "w") as handle:
            json.dump({"runs": results, "seeds": seeds}, handle, indent=1)
    # the ratio part: run (what is missing) when asked; otherwise restored from its committed run numbers, if any
    asked = "ratio" in args.parts and not args.from_results
    ratio = ratio_runs(args.jobs) if asked or os.path.isdir(RATIO_RESULTS) else None
    text = section(results, seeds, ratio)
    print(text)
    if not args.no_write:
        if any(r["part"] == "adaptation" for r in results):
            plot_adaptation(results, ADAPT_PLOT)
        plot_pace(results, ratio, PACE_PLOT)
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
