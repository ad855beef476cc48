"""GP-MPC at the thesis's pace (paper C, issue 16): success on ArmDynamics after a few hundred steps.

    python benchmarks/gp_mpc_pace.py [--seeds 0 1 2 3 4] [--parts reach distractors] [--jobs 2]
                                     [--variants ...] [--no-write] [--from-results]

In one run, on one machine, written into docs/benchmarks.md (section bench-gp-mpc-pace; results in
benchmarks/results/gp_mpc_pace.json). Each seed is a separate, single-threaded process.
- `reach`: SMC/ArmDynamics-v0 with its default random targets and GPMPC's default settings
  (the first 100 steps babble; the disturbance estimate on, `disturbance_rate=0.3`). After 100,
  200, 240, 300 and 500 training steps (5 to 25 s of interaction at 20 Hz), 10 evaluation
  episodes with `predict` (no learning) on seeds 9000-9009, never used in training or while
  developing (development used 5000-5009). Also a `disturbance_rate=0` run, the ablation.
- `distractors`: the same with `distractor_dims=12` (noise signals): 21 state and 3 action
  dimensions, 24 model inputs before relevance determination, which should drop the 12.
Reported per checkpoint: the success rate (mean over seeds, 95% bootstrap interval, per seed),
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
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

import smc_envs  # noqa: E402, F401
from smc_agents import GPMPC  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import REPORT, write_section  # noqa: E402
from fair_headline import bootstrap_mean  # noqa: E402

START, END = "<!-- bench-gp-mpc-pace:start -->", "<!-- bench-gp-mpc-pace:end -->"
RESULTS = os.path.join(ROOT, "benchmarks", "results", "gp_mpc_pace.json")
ARM = "SMC/ArmDynamics-v0"
EVAL_SEEDS = range(9000, 9010)
CHECKPOINTS = (100, 200, 240, 300, 500)
GOAL_STEPS, STRETCH_STEPS, GOAL_RATE, LATENCY_GOAL_MS = 300, 240, 0.8, 25.0
# part -> (env kwargs, GPMPC arguments) per variant
PARTS = {
    "reach": {"default": ({}, {}), "no disturbance estimate": ({}, {"disturbance_rate": 0.0})},
    "distractors": {"default, 12 distractors": ({"distractor_dims": 12}, {})},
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


def run_seed(arguments: tuple) -> dict:
    """One variant on one seed: train to each checkpoint, evaluate there."""
    part, variant, seed = arguments
    torch.set_num_threads(1)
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
    return {"part": part, "variant": variant, "seed": seed, "checkpoints": checkpoints}


def section(results: list[dict], seeds: list[int]) -> str:
    rng = np.random.default_rng(0)
    lines = []
    goal_met = stretch_met = False
    latency_ms = float("nan")
    for part, variants in PARTS.items():
        for variant in variants:
            runs = sorted((r for r in results if r["part"] == part and r["variant"] == variant), key=lambda r: r["seed"])
            if not runs:
                continue
            lines += [f"### {variant} (seeds {', '.join(str(r['seed']) for r in runs)})", "",
                      "| training steps | interaction (s) | success: mean [95% interval] | per seed | median final error (rad) | "
                      "model points | model inputs | median decision (ms) | training CPU time (s) |",
                      "|---:|---:|---|---|---:|---:|---:|---:|---:|"]
            for index, steps in enumerate(CHECKPOINTS):
                cells = [r["checkpoints"][index] for r in runs]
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
                kept = [r["checkpoints"][CHECKPOINTS.index(GOAL_STEPS)]["distractors_kept"] for r in runs]
                lines.append(f"\nDistractor inputs the model kept at {GOAL_STEPS} steps, per seed: {', '.join(map(str, kept))} of 12.")
            lines.append("")
    return "\n".join([
        START,
        "## GP-MPC at the thesis's pace: ArmDynamics in a few hundred steps",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/gp_mpc_pace.py` (each variant and seed a "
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
        END,
    ])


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
    text = section(results, seeds)
    print(text)
    if not args.no_write:
        write_section(text, START, END)
        print(f"wrote {REPORT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
