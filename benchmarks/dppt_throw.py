"""The deep predictive policy on SMC/ThrowBandit-v0 from pixels (thesis paper E), over seeds, with its ablations.

    python benchmarks/dppt_throw.py [--seeds 0 1 2] [--trials 180] [--variants dppt rwr ppo reps-dual state raw raw-rwr trials model] [--jobs 2]
                                    [--no-write] [--from-results]
    python benchmarks/dppt_throw.py --variants dppt --search-seeds 100 101 102 103 104 105 106

In one run, on one machine, written into docs/benchmarks.md with plots (docs/images/bench_dppt_*.png):
1. The pretraining data, made once: 5,000 expert throws and 2,000 labeled images
   (`smc-envs dataset --env SMC/Throw-v0 -n 5000 --labeled 2000 --seed 0`), and 200 more
   throws (seed 1) held out for the VAE's reconstruction error.
2. Per seed, one single-threaded process per variant: DPPT with its defaults (`dppt`: image,
   VAE latent, contextual REPS with its leave-one-out baseline); `rwr`: the same with
   reward-weighted regression (search="rwr", the default until 2026-12-22); `ppo`: the same with
   the clipped policy search (search="ppo"); `reps-dual`: REPS with its own dual-fitted baseline
   (reps_baseline="dual"); `state`: the target bin's true position (x, y) in place of the
   perception (the upper bound); `raw`: policy search over the whole 20x7 trajectory, no VAE;
   `raw-rwr`: the same with reward-weighted regression (as it was measured before 2026-12-22);
   `trials`: `dppt` with std_schedule="trials" (the spread narrows with every trial; the default
   before 2026-12-24, when "progress" became it: the spread narrows only after batches whose
   mean reward matched the best so far); `model`: the search with a GP reward model over
   features x latent and exploration by its upper confidence bound (search="model",
   `RewardModelSearch`, 2026-12-24). Each pretrains
   (timed, not counted as trials; kept in benchmarks/data per seed, so `rwr`, `ppo`,
   `reps-dual`, `trials` and `model` reuse `dppt`'s),
   then runs `--trials` bandit trials with the qualitative reward; every 30 trials, 50
   evaluation throws (seeds 710000-710049: target placements never used in training or while
   developing; 700000-700099 were, in diagnostics on 2026-12-18 and 2026-12-24), the mean latent, no
   learning: the fraction "excellent" (in the red bin) and the mean category.
3. The behaviour super-layer of seed 0: its reconstruction error in radians (action units x
   `max_step` 0.4 rad) on the held-out throws; the fraction of 200 latents drawn from the prior
   whose decoded trajectories are valid (every commanded joint angle within its range to 0.05 rad, and the
   throw lands in a bin placed where it first touches down); a plot of trajectories decoded
   along each latent axis. And the feature points of seed 0's perception drawn on images.
4. With --search-seeds: the spread behind the seeds' numbers. Each variant again on each seed's
   pretraining, the policy search run with each search seed instead (its exploration and its
   trials' targets; the same held-out evaluation), kept apart under "spread" in the results; the
   section gains each variant's mean over all its runs with a bootstrap interval, how many reach
   the goal, its difference against `dppt` run for run (the same seeds; paired bootstrap), and a
   plot of every run (docs/images/bench_dppt_spread.png). Search seeds 10-21 served development
   (2026-12-24, on 700000-700099); 100-106 did not.
Goal (issue 13): at least 80% excellent after at most 180 trials on every seed. The numbers are
kept in benchmarks/results/dppt_throw.json, each run with the date it was measured; a run of some
`--variants` replaces only their runs. `--from-results` rewrites the section from the file.
"""

from __future__ import annotations

import argparse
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

import smc_envs  # noqa: E402, F401

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-dppt:start -->", "<!-- bench-dppt:end -->"
BANDIT = "SMC/ThrowBandit-v0"
EVAL_SEEDS = range(710_000, 710_050)
EVAL_EVERY = 30
DATA_DIR = os.path.join(ROOT, "benchmarks", "data")  # cached data sets (not committed)
RESULTS = os.path.join(ROOT, "benchmarks", "results", "dppt_throw.json")
CURVES_PLOT = os.path.join(ROOT, "docs", "images", "bench_dppt_curves.png")
LATENT_PLOT = os.path.join(ROOT, "docs", "images", "bench_dppt_latents.png")
POINTS_PLOT = os.path.join(ROOT, "docs", "images", "bench_dppt_feature_points.png")
SPREAD_PLOT = os.path.join(ROOT, "docs", "images", "bench_dppt_spread.png")
VARIANTS = {  # name -> (DeepPredictivePolicy arguments, bandit obs_mode)
    "dppt": ({}, "pixels"),
    "rwr": ({"search": "rwr"}, "pixels"),
    "ppo": ({"search": "ppo"}, "pixels"),
    "reps-dual": ({"search": "reps", "reps_baseline": "dual"}, "pixels"),
    "state": ({"perception": "state", "state_parts": ("target",)}, "state"),
    "raw": ({"behaviour": "raw"}, "pixels"),
    "raw-rwr": ({"behaviour": "raw", "search": "rwr"}, "pixels"),  # the raw ablation as measured before REPS became the default
    "trials": ({"std_schedule": "trials"}, "pixels"),  # the spread narrowing with every trial (the default before 2026-12-24)
    "model": ({"search": "model"}, "pixels"),  # a GP reward model over features x latent (RewardModelSearch)
}
PRETRAINING = {"dppt": "image-vae", "ppo": "image-vae", "rwr": "image-vae", "reps-dual": "image-vae", "state": "state-vae", "raw": "image-raw", "raw-rwr": "image-raw",
               "trials": "image-vae", "model": "image-vae"}  # variants that share a pretraining
GOAL = 0.8
LIMIT_TOLERANCE = 0.05  # rad: a decoded trajectory's commanded angles may pass a joint's range by this much (the servo clips them)


def pretrained_path(bandit: str, variant: str, seed: int) -> str:
    """Where a variant's pretraining for one bandit and seed is kept (variants in PRETRAINING's groups share it)."""
    task = bandit.split("/")[-1].split("-")[0]
    return os.path.join(DATA_DIR, f"dppt_pretrained_{task}_{PRETRAINING[variant]}_seed{seed}.pt")


def make_agent(variant: str, seed: int, bandit: str = BANDIT):
    from smc_agents import DeepPredictivePolicy

    arguments, obs_mode = VARIANTS[variant]
    env = gym.make(bandit, obs_mode=obs_mode, reward_mode="qualitative")
    return DeepPredictivePolicy(env, seed=seed, data_dir=DATA_DIR, **arguments), obs_mode


def evaluate(agent, obs_mode: str, bandit: str = BANDIT) -> tuple[float, float, float]:
    """(fraction excellent, fraction good or better, mean category) of the mean latent's trials on EVAL_SEEDS."""
    env = gym.make(bandit, obs_mode=obs_mode, reward_mode="qualitative")
    rewards = []
    for seed in EVAL_SEEDS:
        observation, _ = env.reset(seed=seed)
        rewards.append(env.step(agent.predict(observation, deterministic=True)[0])[1])
    env.close()
    rewards = np.array(rewards)
    return float(np.mean(rewards == 3)), float(np.mean(rewards >= 2)), float(np.mean(rewards))


def ensure_pretrained(arguments: tuple) -> str:
    """The kept pretraining of (variant, seed, bandit), made with `seed` first if it is not there; single-threaded."""
    variant, seed, bandit = arguments
    torch.set_num_threads(1)
    pretrained = pretrained_path(bandit, variant, seed)
    if not os.path.isfile(pretrained):
        agent, _ = make_agent(variant, seed, bandit)
        agent.pretrain()
        agent.save_pretrained(pretrained)
    return pretrained


def run_variant(arguments: tuple) -> dict:
    """One variant on one seed (on BANDIT, or the bandit given fourth): pretrain, then trials with evaluations; single-threaded.

    A fifth item is a search seed: the policy search (its exploration and its trials' targets) then runs with that seed
    on the pretraining of `seed`.
    """
    variant, seed, trials, *rest = arguments
    bandit = rest[0] if rest else BANDIT
    search_seed = rest[1] if len(rest) > 1 else seed
    pretrained = ensure_pretrained((variant, seed, bandit))
    agent, obs_mode = make_agent(variant, search_seed, bandit)
    agent.load_pretrained(pretrained)  # its recorded times are the pretraining's
    pretraining_s = sum(seconds for name, seconds in agent.pretraining_seconds.items() if name != "data")
    checkpoints, excellent, good, categories = [0], *([value] for value in evaluate(agent, obs_mode, bandit))
    began = time.perf_counter()
    while agent.num_timesteps < trials:
        agent.learn(min(EVAL_EVERY, trials - agent.num_timesteps), reset_num_timesteps=agent.num_timesteps == 0)
        checkpoints.append(agent.num_timesteps)
        rate, good_rate, category = evaluate(agent, obs_mode, bandit)
        excellent.append(rate), good.append(good_rate), categories.append(category)
    search_s = time.perf_counter() - began  # the evaluations included
    return {"variant": variant, "seed": seed, "search_seed": search_seed, "checkpoints": checkpoints, "excellent": excellent, "good": good, "category": categories,
            "pretraining_s": pretraining_s, "pretraining_parts_s": agent.pretraining_seconds, "report": agent.pretraining_report,
            "search_s": search_s, "parameters": agent.parameter_counts}


def behaviour_report(seed: int = 0) -> dict:
    """Reconstruction error (rad), prior validity and the latent-axis plot of `seed`'s VAE (from the saved pretraining)."""
    from smc_envs.datasets import write_trajectories
    from smc_envs.throw import START_POSE

    torch.set_num_threads(1)
    agent, _ = make_agent("dppt", seed)
    agent.load_pretrained(pretrained_path(BANDIT, "dppt", seed))
    held_out = os.path.join(DATA_DIR, "throw_held_out_200_seed1.npz")
    if not os.path.isfile(held_out):
        write_trajectories("SMC/Throw-v0", 200, 1, held_out, progress=False)
    actions = np.load(held_out)["actions"].astype(np.float32)
    task = gym.make("SMC/Throw-v0", obs_mode="state", reward_mode="qualitative")
    max_step = task.unwrapped.max_step
    rmse_rad = agent.vae.reconstruction_rmse(actions) * max_step
    generator = torch.Generator().manual_seed(seed)
    latents = torch.randn(200, agent.latent_dim, generator=generator)
    decoded = agent.trajectories(latents)
    low, high = task.unwrapped._arm.low, task.unwrapped._arm.high
    valid = []
    for index, trajectory in enumerate(decoded):
        targets = START_POSE + max_step * np.cumsum(trajectory, axis=0)
        within = bool(((targets >= low - LIMIT_TOLERANCE) & (targets <= high + LIMIT_TOLERANCE)).all())
        task.reset(seed=800_000 + index)
        for action in trajectory:
            state, _, terminated, truncated, info = task.step(action)
            if terminated or truncated:
                break
        touchdown = state[22:24]
        landed_ok = False
        if within and np.hypot(*touchdown) >= 0.5:
            task.reset(seed=800_000 + index, options={"target": touchdown.tolist()})
            for action in trajectory:
                _, _, terminated, truncated, info = task.step(action)
                if terminated or truncated:
                    break
            landed_ok = bool(info["is_success"])
        valid.append(within and landed_ok)
    plot_latent_axes(agent)
    plot_feature_points(agent)
    return {"rmse_rad": float(rmse_rad), "prior_valid": float(np.mean(valid)), "prior_samples": len(valid)}


def plot_latent_axes(agent) -> None:
    """Trajectories decoded along each latent axis (the others 0): the pan and shoulder-lift increments over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.linspace(-2.0, 2.0, 5)
    figure, axes = plt.subplots(2, agent.latent_dim, figsize=(3 * agent.latent_dim, 5), sharex=True, sharey="row")
    for axis in range(agent.latent_dim):
        latents = torch.zeros(len(values), agent.latent_dim)
        latents[:, axis] = torch.as_tensor(values, dtype=torch.float32)
        trajectories = agent.trajectories(latents)
        for value, trajectory in zip(values, trajectories):
            colour = plt.cm.viridis((value + 2.0) / 4.0)
            axes[0, axis].plot(trajectory[:, 0], color=colour, label=f"{value:+.0f}")
            axes[1, axis].plot(trajectory[:, 1], color=colour)
        axes[0, axis].set_title(f"latent {axis}")
        axes[1, axis].set_xlabel("step")
    axes[0, 0].set_ylabel("pan increment")
    axes[1, 0].set_ylabel("shoulder-lift increment")
    axes[0, -1].legend(title="value", fontsize=7)
    figure.suptitle("DPPT behaviour super-layer: trajectories decoded along each latent axis (seed 0)")
    figure.tight_layout()
    figure.savefig(LATENT_PLOT, dpi=80)
    plt.close(figure)


def plot_feature_points(agent) -> None:
    """The perception's feature points on four evaluation images (the first three are trained to the bins, the fourth to the ball)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smc_agents.nets.spatial import keypoints_to_pixels

    env = gym.make(BANDIT, reward_mode="qualitative")
    figure, axes = plt.subplots(1, 4, figsize=(12, 3.2))
    for axis, seed in zip(axes, list(EVAL_SEEDS)[:4]):
        image, _ = env.reset(seed=seed)
        with torch.no_grad():
            points = agent.encoder(torch.as_tensor(image[None])).reshape(-1, 2)
        points = keypoints_to_pixels(points, image.shape[1], image.shape[0]).numpy()
        axis.imshow(image)
        axis.scatter(points[4:, 0], points[4:, 1], s=12, c="white", edgecolors="black", linewidths=0.5)
        axis.scatter(points[:4, 0], points[:4, 1], s=30, c=["red", "lime", "cyan", "yellow"], edgecolors="black", linewidths=0.5)
        axis.set_axis_off()
    figure.suptitle("DPPT perception's feature points. Red: trained to the red bin (the policy sees this one); lime, cyan: to the other\n"
                    "two bins (random colours in the labeled images, so the two points average them); yellow: the ball; white: free",
                    fontsize=9)
    figure.tight_layout()
    figure.savefig(POINTS_PLOT, dpi=80)
    plt.close(figure)


def plot_curves(results: list[dict], path: str = CURVES_PLOT, ylabel: str = "throws in the red bin (50 held-out targets)",
                key: str = "excellent") -> None:
    """A fraction (`key`: "excellent" or "good") against trials, per variant: the mean over seeds and the seeds' range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4))
    colours = {"dppt": "tab:blue", "ppo": "tab:purple", "rwr": "tab:orange", "reps-dual": "tab:brown", "state": "tab:green", "raw": "tab:red", "raw-rwr": "tab:pink",
               "trials": "tab:cyan", "model": "tab:olive"}
    for variant in VARIANTS:
        runs = [r for r in results if r["variant"] == variant]
        if not runs:
            continue
        checkpoints = runs[0]["checkpoints"]
        rates = np.array([r[key] for r in runs])
        axis.plot(checkpoints, rates.mean(axis=0), color=colours[variant], label=f"{variant} (mean of {len(runs)} seeds)")
        axis.fill_between(checkpoints, rates.min(axis=0), rates.max(axis=0), color=colours[variant], alpha=0.15)
    axis.axhline(GOAL, color="grey", linestyle="--", linewidth=1, label="goal 80%")
    axis.set_xlabel("bandit trials")
    axis.set_ylabel(ylabel)
    axis.set_ylim(0, 1)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    plt.close(figure)


def section(results: list[dict], behaviour: dict, seeds: list[int], trials: int, spread: list[dict] | None = None) -> str:
    rows = []
    for variant in VARIANTS:
        runs = sorted((r for r in results if r["variant"] == variant), key=lambda r: r["seed"])
        if not runs:
            continue
        finals = [r["excellent"][-1] for r in runs]
        categories = [r["category"][-1] for r in runs]
        pretraining = np.mean([r["pretraining_s"] for r in runs]) / 60
        search = np.mean([r["search_s"] for r in runs]) / 60
        met = "yes" if min(finals) >= GOAL else "**no**"
        rows.append(f"| {variant} | {', '.join(f'{100 * f:.0f}%' for f in finals)} | {100 * np.mean(finals):.0f}% | "
                    f"{np.mean(categories):.2f} | {100 * runs[0]['excellent'][0]:.0f}% | {pretraining:.1f} | {search:.1f} | "
                    f"{met if variant == 'dppt' else '-'} |")
    dppt = [r for r in results if r["variant"] == "dppt"]
    parts = dppt[0]["pretraining_parts_s"] if dppt else {}
    counts = dppt[0]["parameters"] if dppt else {}
    share = counts.get("policy", 0) / max(sum(counts.values()), 1)
    return "\n".join([
        START,
        "## Deep predictive policy on ThrowBandit (paper E)",
        "",
        f"Measured {measured_dates(results)} by `python benchmarks/dppt_throw.py --seeds {' '.join(map(str, seeds))} "
        f"--trials {trials} [--variants ...]`: each seed and variant a single-threaded process, 2 at a time on 2 cores. Pretraining: 5,000 expert "
        "throws and 2,000 labeled images (made once, not counted as trials); then bandit trials with the qualitative terminal "
        f"reward; every {EVAL_EVERY} trials, 50 throws at held-out target placements (seeds {EVAL_SEEDS.start}-{EVAL_SEEDS.stop - 1}) "
        "with the mean latent. `dppt`: the image through the perception super-layer (the policy sees the target's feature point), "
        "contextual REPS over the 5-D VAE latent (the default: each trial weighted against a baseline for its context within a KL "
        "bound, the baseline a ridge regression, each trial against its leave-one-out prediction); `rwr`: the same with "
        "reward-weighted regression (the default until 2026-12-22); `ppo`: the same with the clipped policy search; `reps-dual`: "
        "REPS's own baseline, fitted by its dual; `state`: the target bin's true position instead of the perception (upper bound); "
        "`raw`: policy search over the whole 20x7 trajectory, no VAE; `raw-rwr`: the same with reward-weighted regression; "
        "`trials`: `dppt` with the spread narrowing with every trial (`std_schedule=\"trials\"`, the default before 2026-12-24; "
        "every other variant narrows it only after batches whose mean reward matched the best so far); `model`: the search with a "
        "GP reward model over the feature point and the latent, fitted to every trial so far, the mean regressed onto the "
        "latents it rates best near the policy, each trial the best of 64 policy draws by its upper confidence bound "
        "(`search=\"model\"`, `RewardModelSearch`, 2026-12-24). "
        "Pretraining times exclude making the data set (once for all). "
        f"Goal: at least {GOAL:.0%} excellent (in the red bin) after at most 180 trials on every seed.",
        "",
        f"| variant | excellent after {trials} trials, per seed | mean | mean category (0-3) | before the trials | pretraining (min) | "
        "trials + evaluations (min) | goal met |",
        "|---|---|---:|---:|---:|---:|---:|:---:|",
        *rows,
        *spread_paragraph(spread or [], "benchmarks/dppt_throw.py", "excellent", GOAL),
        *(["", f"![DPPT over search seeds](images/{os.path.basename(SPREAD_PLOT)})"] if spread else []),
        "",
        f"Behaviour super-layer (seed 0): reconstruction error {behaviour.get('rmse_rad', float('nan')):.4f} rad (RMS over 200 "
        f"held-out expert throws); {100 * behaviour.get('prior_valid', float('nan')):.0f}% of {behaviour.get('prior_samples', 0)} "
        "latents drawn from the prior decode to valid throws (every commanded angle within its joint's range to 0.05 rad, and the ball lands "
        "in a bin placed where it first touched down). Pretraining of `dppt` seed 0: "
        + ", ".join(f"{name} {seconds / 60:.1f} min" for name, seconds in parts.items())
        + " (goal: the VAE on 5,000 trajectories in under 5 min). Parameters: "
        + ", ".join(f"{name} {count:,}" for name, count in counts.items())
        + f" (the policy is {100 * share:.3f}% of them).",
        "",
        f"![DPPT learning curves](images/{os.path.basename(CURVES_PLOT)})",
        "",
        f"![trajectories along each latent axis](images/{os.path.basename(LATENT_PLOT)})",
        "",
        f"![feature points](images/{os.path.basename(POINTS_PLOT)})",
        END,
    ])


def store_runs(path: str, fresh: list[dict], seeds: list[int], trials: int) -> dict:
    """Write the fresh runs (dated today) into the results file at `path`, keeping its runs of other variants; returns what it holds.

    Stored runs of the same variant and seed are replaced; a file of another protocol (seeds, trials) is started afresh.
    """
    for run in fresh:
        run["measured"] = datetime.date.today().isoformat()
    stored: dict = {}
    if os.path.isfile(path):
        with open(path) as handle:
            stored = json.load(handle)
    if stored.get("seeds") != seeds or stored.get("trials") != trials:
        stored = {"seeds": seeds, "trials": trials}
    replaced = {(run["variant"], run["seed"]) for run in fresh}
    stored["runs"] = [run for run in stored.get("runs", []) if (run["variant"], run["seed"]) not in replaced] + fresh
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as handle:
        json.dump(stored, handle, indent=1)
    return stored


def measured_dates(results: list[dict]) -> str:
    """When each variant was measured ("2026-12-18" if all on one day, else "dppt, ppo on 2026-12-18; reps on 2026-12-22")."""
    dates: dict[str, list[str]] = {}
    for variant in VARIANTS:
        days = sorted({run["measured"] for run in results if run["variant"] == variant})
        if days:
            dates.setdefault(", ".join(days), []).append(variant)
    if len(dates) == 1:
        return next(iter(dates))
    return "; ".join(f"{', '.join(f'`{v}`' for v in variants)} on {day}" for day, variants in dates.items())


def benchmark_parser(description: str) -> argparse.ArgumentParser:
    """The options the DPPT benchmarks share."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--trials", type=int, default=180)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--from-results", action="store_true", help="rewrite the section and plots from the results file")
    parser.add_argument("--search-seeds", type=int, nargs="+", default=None,
                        help="measure the spread instead: each --variants on each --seeds' pretraining with these search seeds "
                             "(kept apart, under 'spread' in the results file)")
    return parser


def store_spread(path: str, fresh: list[dict]) -> dict:
    """Write search-seed runs (dated today) under "spread" in the results file, replacing stored ones of the same
    (variant, seed, search seed); returns what the file holds."""
    for run in fresh:
        run["measured"] = datetime.date.today().isoformat()
    with open(path) as handle:
        stored = json.load(handle)
    replaced = {(run["variant"], run["seed"], run["search_seed"]) for run in fresh}
    stored["spread"] = [run for run in stored.get("spread", [])
                        if (run["variant"], run["seed"], run["search_seed"]) not in replaced] + fresh
    with open(path, "w") as handle:
        json.dump(stored, handle, indent=1)
    return stored


def spread_summaries(stored: dict, key: str, goal: float) -> list[dict]:
    """Per variant with search-seed runs (in VARIANTS' order), its final `key` rate over those runs and its runs of the
    main protocol: mean, 95% bootstrap interval over runs, per pretraining seed, how many reach `goal`."""
    from fair_headline import bootstrap_mean

    every = stored.get("spread", []) + [dict(r, search_seed=r["seed"]) for r in stored["runs"]]
    reference = {(r["seed"], r["search_seed"]): r[key][-1] for r in every if r["variant"] == "dppt"}
    summaries = []
    for variant in VARIANTS:
        if not any(r["variant"] == variant for r in stored.get("spread", [])):
            continue
        runs = [r for r in every if r["variant"] == variant]
        finals = np.array([r[key][-1] for r in runs])
        mean, low, high = bootstrap_mean(finals, np.random.default_rng(0))
        seeds = sorted({r["seed"] for r in runs})
        paired = np.array([r[key][-1] - reference[r["seed"], r["search_seed"]] for r in runs
                           if (r["seed"], r["search_seed"]) in reference])
        against_dppt = bootstrap_mean(paired, np.random.default_rng(0)) + (len(paired),) if variant != "dppt" and len(paired) else None
        summaries.append({
            "variant": variant, "runs": len(runs), "mean": mean, "low": low, "high": high, "min": float(finals.min()),
            "max": float(finals.max()), "reached": int(np.sum(finals >= goal)), "seeds": seeds,
            "measured": sorted({r["measured"] for r in runs}),
            "search_seeds": sorted({r["search_seed"] for r in runs if r["search_seed"] != r["seed"]}),
            "per_seed": {seed: float(np.mean([r[key][-1] for r in runs if r["seed"] == seed])) for seed in seeds},
            "finals": {seed: [r[key][-1] for r in runs if r["seed"] == seed] for seed in seeds}, "against_dppt": against_dppt})
    return summaries


def spread_paragraph(summaries: list[dict], script: str, what: str, goal: float) -> list[str]:
    """The section's lines on the search-seed spread: one sentence per variant (none without spread runs)."""
    if not summaries:
        return []
    first = summaries[0]
    names = ", ".join(f"`{summary['variant']}`" for summary in summaries)
    sentences = [f"How much the {len(first['seeds'])} seeds above say: {names} again on "
                 f"the same pretrainings with search seeds {first['search_seeds'][0]}-{first['search_seeds'][-1]} (measured "
                 f"{', '.join(sorted({day for s in summaries for day in s['measured']}))} by `python {script} --variants ... "
                 "--search-seeds ...`: the policy search, its exploration and its trials' targets drawn from another seed; the same "
                 f"held-out evaluation). {what.capitalize()} after the trials, mean over the runs with those above [95% bootstrap "
                 "interval over runs]:"]
    for summary in summaries:
        per_seed = ", ".join(f"{100 * rate:.0f}% on pretraining {seed}" for seed, rate in summary["per_seed"].items())
        means = list(summary["per_seed"].values())
        widest = max(max(finals) - min(finals) for finals in summary["finals"].values())
        sentences.append(
            f"`{summary['variant']}` **{100 * summary['mean']:.0f}%** [{100 * summary['low']:.0f}, {100 * summary['high']:.0f}] over "
            f"{summary['runs']} runs ({per_seed}; from {100 * summary['min']:.0f}% to {100 * summary['max']:.0f}%), {summary['reached']} "
            f"of them at {goal:.0%} or more; its pretrainings' means lie within {100 * (max(means) - min(means)):.0f} points of each "
            f"other, the runs on one pretraining spread over up to {100 * widest:.0f} points"
            + ("." if summary["against_dppt"] is None else
               "; against `dppt` run for run (the same seeds) {:+d} points [{:+d}, {:+d}] over {} pairs.".format(
                   *(round(100 * value) for value in summary["against_dppt"][:3]), summary["against_dppt"][3])))
    return ["", " ".join(sentences)]


def plot_spread(summaries: list[dict], path: str, ylabel: str, goal: float) -> None:
    """Each spread run's final rate, one column per pretraining seed and a colour per variant, with the goal."""
    if not summaries:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7.5, 3.5))
    jitter = np.random.default_rng(0)
    width = 0.8 / len(summaries)
    for index, (summary, colour) in enumerate(zip(summaries, plt.cm.tab10.colors)):
        for column, finals in enumerate(summary["finals"].values()):
            centre = column - 0.4 + width * (index + 0.5)
            axis.scatter(centre + jitter.uniform(-0.3, 0.3, len(finals)) * width, finals, color=colour, alpha=0.7,
                         label=f"{summary['variant']} ({summary['runs']} runs)" if column == 0 else None)
            axis.hlines(np.mean(finals), centre - 0.4 * width, centre + 0.4 * width, color="black")
    axis.axhline(goal, color="grey", linestyle="--", linewidth=1, label=f"goal {goal:.0%}")
    seeds = summaries[0]["finals"]
    axis.set_xticks(range(len(seeds)), [f"pretraining {seed}" for seed in seeds])
    axis.set_ylabel(ylabel)
    axis.set_ylim(0, 1)
    axis.set_title("DPPT after the trials, one dot per search seed (bars: means)", fontsize=9)
    axis.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    plt.close(figure)


def run_variants(bandit: str, seeds: list[int], variants: list[str], trials: int, jobs: int,
                 search_seeds: list[int] | None = None) -> list[dict]:
    """Every variant on every seed, `jobs` single-threaded processes at a time; the data set is made first, once.

    With `search_seeds`: every variant on every seed's pretraining with each of those search seeds instead (`run_variant`).
    """
    from smc_agents import DeepPredictivePolicy
    from tqdm import tqdm

    os.makedirs(DATA_DIR, exist_ok=True)
    probe = DeepPredictivePolicy(gym.make(bandit, obs_mode="pixels"), data_dir=DATA_DIR, data_jobs=jobs)
    probe.load_dataset(progress=True)  # made once, before the workers read it
    # The pretrainings first, one process each, so that no two workers make the same one (variants in a group share it).
    pretrainings = sorted({(PRETRAINING[variant], seed): (variant, seed, bandit) for variant in variants for seed in seeds}.values())
    with multiprocessing.get_context("spawn").Pool(jobs) as pool:
        list(tqdm(pool.imap_unordered(ensure_pretrained, pretrainings), total=len(pretrainings), desc="DPPT pretrainings"))
    if search_seeds:
        work = [(variant, seed, trials, bandit, search) for variant in variants for seed in seeds for search in search_seeds]
    else:
        work = [(variant, seed, trials, bandit) for seed in seeds for variant in variants]
    results = []
    with multiprocessing.get_context("spawn").Pool(jobs) as pool:
        for result in tqdm(pool.imap_unordered(run_variant, work), total=len(work), desc="DPPT runs"):
            results.append(result)
            print(f"{result['variant']} seed {result['seed']}: excellent {result['excellent']} good {result['good']}", flush=True)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = benchmark_parser(__doc__)
    parser.add_argument("--behaviour-only", action="store_true",
                        help="with --from-results: measure the behaviour report again from the saved seed-0 pretraining")
    args = parser.parse_args(argv)
    if args.from_results:
        with open(RESULTS) as handle:
            stored = json.load(handle)
        if args.behaviour_only:
            stored["behaviour"] = behaviour_report()
            with open(RESULTS, "w") as handle:
                json.dump(stored, handle, indent=1)
        results, behaviour, seeds, trials = stored["runs"], stored["behaviour"], stored["seeds"], stored["trials"]
    elif args.search_seeds:
        stored = store_spread(RESULTS, run_variants(BANDIT, args.seeds, args.variants, args.trials, args.jobs, args.search_seeds))
        results, behaviour, seeds, trials = stored["runs"], stored["behaviour"], stored["seeds"], stored["trials"]
    else:
        stored = store_runs(RESULTS, run_variants(BANDIT, args.seeds, args.variants, args.trials, args.jobs), args.seeds, args.trials)
        stored.setdefault("behaviour", {})
        results, seeds, trials = stored["runs"], args.seeds, args.trials
        if "dppt" in args.variants and 0 in args.seeds:
            stored["behaviour"] = behaviour_report()
        behaviour = stored["behaviour"]
        with open(RESULTS, "w") as handle:
            json.dump(stored, handle, indent=1)
    plot_curves(results)
    spread = spread_summaries(stored, "excellent", GOAL)
    plot_spread(spread, SPREAD_PLOT, "throws in the red bin (50 held-out targets)", GOAL)
    text = section(results, behaviour, seeds, trials, spread)
    print(text)
    if not args.no_write:
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
