"""GP-MPC reaching visual targets on SMC/HandEyeReach-v0 from its features (thesis paper B), over seeds.

    python benchmarks/gp_mpc_hand_eye.py [--seeds 0 1 2] [--jobs 2] [--episodes 20] [--no-write] [--from-results]
    python benchmarks/gp_mpc_hand_eye.py --compare [-f logs/hand_eye] [--jobs 2] [--no-write]

In one run, on one machine, written into docs/benchmarks.md with a plot
(docs/images/bench_gp_mpc_hand_eye.png); each seed is a separate, single-threaded process:
1. Training: GPMPC with the zoo's entry for SMC/HandEyeReach-v0 (`zoo/hyperparams/gp_mpc.yml`)
   in `features` mode (the marker's and the target's pixels with their visibility flags, the
   joint and head angles): it learns how its own joint commands move the hand in the image and
   plans on that; 50-step episodes, in chunks of 5 up to `--episodes`.
2. After each chunk, 10 evaluation episodes (seeds 9000-9009, not used while developing:
   that used 3000-3004), deterministic, no learning: success (the marker within 3 pixels of
   the target for 3 steps), the final image distance, and the decision latency.
The zero action on the same evaluation seeds, for scale. Goal: at least 80% success after at
most 20 training episodes on every seed. The numbers are kept in
benchmarks/results/gp_mpc_hand_eye.json; `--from-results` rewrites the section from them.

`--compare`: the runs of `smc-zoo compare --algos gp_mpc sac her --envs SMC/HandEyeReach-v0
--seeds 3 -n 30000 --eval-freq 250 --stop-at-success 0.8` (resumable, in `-f`; the finished runs'
numbers are copied to benchmarks/results/hand_eye_compare/, committed), reported as the
headline is (`fair_headline.py`): steps to 80% success per seed, bootstrap intervals, the ratio.
SAC and SAC + HER use their zoo entries, the defaults (not tuned for this task).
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
sys.path.insert(0, ROOT)
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-gp-mpc-hand-eye:start -->", "<!-- bench-gp-mpc-hand-eye:end -->"
REACH = "SMC/HandEyeReach-v0"
EVAL_SEEDS = range(9000, 9010)
CHUNK = 5  # training episodes between evaluations
PLOT = os.path.join(ROOT, "docs", "images", "bench_gp_mpc_hand_eye.png")
RESULTS = os.path.join(ROOT, "benchmarks", "results", "gp_mpc_hand_eye.json")
COMPARE_START, COMPARE_END = "<!-- bench-hand-eye-compare:start -->", "<!-- bench-hand-eye-compare:end -->"
COMPARE_ALGOS, COMPARE_BUDGET, COMPARE_GRID = ("gp_mpc", "sac", "her"), 30_000, 250
COMPARE_RESULTS = os.path.join(ROOT, "benchmarks", "results", "hand_eye_compare")
COMPARE_PLOT = os.path.join(ROOT, "docs", "images", "bench_hand_eye_compare.png")


def zoo_hyperparams() -> dict:
    """The zoo's GP-MPC entry for HandEyeReach, without the zoo's own keys."""
    from zoo.hyperparams import get_hyperparams, preprocess
    from zoo.registry import get

    hyperparams, _ = get_hyperparams(get("gp_mpc").hyperparams_path(), REACH)
    return preprocess(hyperparams).algo_kwargs


def evaluate(policy, env: gym.Env) -> dict:
    """Success rate, final pixel distances and decision latencies of `policy(obs, start)` on the evaluation seeds."""
    successes, errors, latencies = [], [], []
    for seed in EVAL_SEEDS:
        obs, _ = env.reset(seed=seed)
        done, start = False, True
        while not done:
            began = time.perf_counter()
            action = policy(obs, start)
            latencies.append(time.perf_counter() - began)
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(bool(info["is_success"]))
        errors.append(float(info["task_error"]))
    return {"success": float(np.mean(successes)), "final_pixels": errors, "latency_ms": 1e3 * float(np.median(latencies))}


def task(seed: int, episodes: int) -> dict:
    torch.set_num_threads(1)
    env = gym.make(REACH)
    agent = GPMPC(env, seed=seed, **zoo_hyperparams())
    agent.set_logger(configure(None, []))
    steps = env.spec.max_episode_steps
    chunks, train_s = [], 0.0

    def policy(obs, start):
        return agent.predict(obs, episode_start=np.array([start]), deterministic=True)[0]

    with contextlib.closing(gym.make(REACH)) as evaluation:
        for chunk in range(max(episodes // CHUNK, 1)):
            began = time.perf_counter()
            agent.learn(CHUNK * steps, reset_num_timesteps=chunk == 0)
            train_s += time.perf_counter() - began
            result = evaluate(policy, evaluation)
            chunks.append({"episodes": agent._episode_num, "train_s": train_s, "points": agent.model.n_points, **result})
            print(f"seed {seed}: {agent._episode_num} episodes, success {result['success']:.0%}, "
                  f"median final {np.median(result['final_pixels']):.1f} px, {train_s:.0f} s", flush=True)
    env.close()
    return {"seed": seed, "chunks": chunks}


def _run(arguments: tuple) -> dict:
    return task(*arguments)


def zero_action_success() -> dict:
    with contextlib.closing(gym.make(REACH)) as env:
        return evaluate(lambda obs, start: np.zeros(env.action_space.shape), env)


def plot(results: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5.5, 3.5))
    for result in results:
        axis.plot([c["episodes"] for c in result["chunks"]], [100 * c["success"] for c in result["chunks"]], "o-", label=f"seed {result['seed']}")
    axis.axhline(80, color="grey", linestyle="--", label="goal: 80%")
    axis.set_xlabel("training episodes (50 steps each)")
    axis.set_ylabel("success, 10 evaluation episodes (%)")
    axis.set_ylim(-5, 105)
    axis.legend()
    figure.tight_layout()
    figure.savefig(PLOT, dpi=110)


def section(run: dict) -> str:
    results, zero, args = run["results"], run["zero"], run["args"]
    episodes = [c["episodes"] for c in results[0]["chunks"]]
    lines = [START, "## GP-MPC on HandEyeReach (paper B)", "",
             f"Measured {run['date']} by `python benchmarks/gp_mpc_hand_eye.py --seeds "
             f"{' '.join(map(str, args['seeds']))} --episodes {args['episodes']}` ({run['minutes']:.0f} min, {args['jobs']} seeds at once, "
             "one thread each). GPMPC with the zoo's SMC/HandEyeReach-v0 entry, in `features` mode: it learns how its joint "
             "commands move the hand's marker in the camera image and plans on the image distance. Evaluation: 10 episodes "
             "(seeds 9000-9009, not used while developing), deterministic, after every 5 training episodes; success = the "
             "marker within 3 pixels of the target for 3 steps.", "",
             "![GP-MPC success on HandEyeReach against training episodes](images/bench_gp_mpc_hand_eye.png)", "",
             "| seed | " + " | ".join(f"{e} episodes" for e in episodes) + " | median final distance (px) | model points | training time (s) | median decision (ms) |",
             "|---:|" + "---:|" * (len(episodes) + 4)]
    for result in results:
        last = result["chunks"][-1]
        lines.append(f"| {result['seed']} | " + " | ".join(f"{c['success']:.0%}" for c in result["chunks"])
                     + f" | {np.median(last['final_pixels']):.1f} | {last['points']} | {last['train_s']:.0f} | {last['latency_ms']:.0f} |")
    first = [next((c["episodes"] for c in r["chunks"] if c["success"] >= 0.8 and c["episodes"] <= 20), None) for r in results]
    final = [r["chunks"][-1]["success"] for r in results]
    reached = all(e is not None for e in first)
    lines += ["", "Goal (at least 80% of the 10 evaluation episodes after at most 20 training episodes, every seed): "
              f"{'met' if reached else '**not met**'}: every seed's first checkpoint at 80% or more came after "
              + ", ".join("none within 20" if e is None else f"{e}" for e in first) + " episodes. "
              f"It does not always stay there: after {episodes[-1]} episodes the seeds are at "
              + ", ".join(f"{v:.0%}" for v in final) + f"{' (below 80% on some seed)' if min(final) < 0.8 else ''}. "
              f"The zero action, for scale: {zero['success']:.0%} success, median final distance {np.median(zero['final_pixels']):.1f} px.",
              END]
    return "\n".join(lines)


def compare(log_folder: str, jobs: int, write: bool) -> None:
    """GP-MPC against SAC and SAC + HER through the zoo's compare runs, reported as the headline is."""
    import fair_headline as headline

    setup = headline.Setup(eval_freq=COMPARE_GRID, budgets=dict.fromkeys(COMPARE_ALGOS, COMPARE_BUDGET), check_budgets={},
                           check_eval_freq=COMPARE_GRID, stop_at_threshold=True)
    start = time.perf_counter()
    results = {algo: headline.run_compare(log_folder, algo, REACH, [0, 1, 2], COMPARE_BUDGET, COMPARE_GRID, {}, {}, jobs,
                                          stop_at_success=headline.THRESHOLD, results_folder=COMPARE_RESULTS)
               for algo in COMPARE_ALGOS}
    measured = (f"Measured {datetime.date.today().isoformat()} by `python benchmarks/gp_mpc_hand_eye.py --compare` "
                f"(the runs of `smc-zoo compare --algos {' '.join(COMPARE_ALGOS)} --envs {REACH} --seeds 3 -n {COMPARE_BUDGET} "
                f"--eval-freq {COMPARE_GRID} --stop-at-success 0.8`; this call {(time.perf_counter() - start) / 60:.0f} min, reusing "
                "finished runs). GP-MPC plans on the features; SAC observes the same features; SAC + HER the goal observation "
                "(the marker's and the target's pixels as the goals). SAC and SAC + HER use the zoo's default entries: they "
                "are not tuned for this task.")
    lines = [COMPARE_START, "## GP-MPC against SAC on HandEyeReach (`smc-zoo compare`)", "",
             *headline.env_section(REACH, setup, {}, results, COMPARE_PLOT, measured), COMPARE_END]
    text = "\n".join(lines)
    print(text)
    if write:
        headline.plot(REACH, setup, results, COMPARE_PLOT)
        write_section(text, COMPARE_START, COMPARE_END)
        print(f"wrote {COMPARE_PLOT}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=20, help="training episodes (chunks of 5)")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--from-results", action="store_true", help=f"rewrite the section from {os.path.relpath(RESULTS, ROOT)}")
    parser.add_argument("--compare", action="store_true", help="GP-MPC, SAC and SAC + HER through the zoo's compare runs")
    parser.add_argument("-f", "--log-folder", default=os.path.join(ROOT, "logs", "hand_eye"), help="the compare runs' folder")
    args = parser.parse_args(argv)
    if args.compare:
        compare(args.log_folder, args.jobs, not args.no_write)
        return 0
    if args.from_results:
        with open(RESULTS) as handle:
            run = json.load(handle)
    else:
        start = time.perf_counter()
        with multiprocessing.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
            results = pool.map(_run, [(seed, args.episodes) for seed in args.seeds], chunksize=1)
        run = {"date": datetime.date.today().isoformat(), "minutes": (time.perf_counter() - start) / 60, "results": results,
               "zero": zero_action_success(), "args": {"seeds": args.seeds, "episodes": args.episodes, "jobs": args.jobs}}
    text = section(run)
    print(text)
    if not args.no_write:
        if not args.from_results:
            os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
            with open(RESULTS, "w") as handle:
                json.dump(run, handle, indent=1)
        plot(run["results"])
        write_section(text, START, END)
        print(f"wrote {PLOT} and {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
