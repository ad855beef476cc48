"""EM guided RL (thesis 4.4, paper F) on the pixel bandits of Pour and Screw, over seeds, with the auxiliary-loss ablation.

    python benchmarks/em_guided_rl.py [--tasks pour screw] [--seeds 0 1 2] [--trials 300] [--jobs 2]
                                      [--variants em no_aux] [--dev] [--no-write] [--from-results]

In one run, on one machine, written into docs/benchmarks.md with plots (docs/images/bench_em_*.png):
1. The pretraining data, made once per task (not counted as trials): expert trajectories
   (Pour: 2,000 pours on the training mugs; Screw: 5,000) and 2,000 labeled images
   (`smc-envs dataset --env SMC/Pour-v0 -n 2000 --labeled 2000 --seed 0`).
2. Per task, seed and variant, one single-threaded process: `em` (the defaults, with the auxiliary
   detection and localisation losses; it pretrains the VAE and the perception, timed and kept in
   benchmarks/data per seed) and `no_aux` (det_weight = loc_weight = 0: the same VAE, the
   perception from its random start, trained by the trials alone). Then `--trials` bandit trials
   from pixels with the qualitative reward, PourBandit on `mugs="train"`; every 100 trials (Screw: 50),
   evaluation trials with the image policy's mean latent, no learning: PourBandit on 40 held-out
   placements (seeds 720000-720039, never used in training or while developing) with the
   training mugs and the same 40 with the unseen mugs (`mugs="test"`); ScrewBandit on 50
   (seeds 720000-720049).
Goals (issue 14): Pour, on the unseen mugs, at least 80% of pours good or better after at most
300 trials, and at least 0.8 of the training mugs' rate; Screw, at least 80% seated. Intervals:
95% bootstrap over seeds and, within each, over the evaluation episodes. `--dev` evaluates on
the development seeds (700000-) and writes nothing to the docs.
"""

from __future__ import annotations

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
from dppt_throw import DATA_DIR, benchmark_parser  # noqa: E402

START, END = "<!-- bench-em:start -->", "<!-- bench-em:end -->"
RESULTS = os.path.join(ROOT, "benchmarks", "results", "em_guided_rl.json")
DEV_RESULTS = os.path.join(ROOT, "logs", "em_guided_rl_dev.json")  # not committed
CURVES_PLOT = os.path.join(ROOT, "docs", "images", "bench_em_curves.png")
EVAL_START, DEV_EVAL_START = 720_000, 700_000
GOAL = 0.8
# task -> (bandit id, EMGuidedRL arguments, evaluation splits: name -> (env kwargs, episodes), success category, trials between
# evaluations). A pour costs about 0.5 s, a screw 0.04 s.
TASKS = {
    "pour": ("SMC/PourBandit-v0", {"n_trajectories": 2000, "target_category": 2},
             {"train mugs": ({"mugs": "train"}, 40), "unseen mugs": ({"mugs": "test"}, 40)}, 2, 100),
    "screw": ("SMC/ScrewBandit-v0", {"reward_state_degree": 2}, {"bottles": ({}, 50)}, 3, 50),
}
VARIANTS = {"em": {}, "no_aux": {"det_weight": 0.0, "loc_weight": 0.0}}


def pretrained_path(task: str, seed: int) -> str:
    """Where `em`'s pretraining (VAE and perception) of one task and seed is kept; `no_aux` takes its VAE."""
    return os.path.join(DATA_DIR, f"em_pretrained_{task}_seed{seed}.pt")


def make_agent(task: str, variant: str, seed: int):
    from smc_agents import EMGuidedRL

    bandit, arguments, splits, *_ = TASKS[task]
    train_kwargs = next(iter(splits.values()))[0]
    env = gym.make(bandit, reward_mode="qualitative", **train_kwargs)
    return EMGuidedRL(env, seed=seed, data_dir=DATA_DIR, **arguments, **VARIANTS[variant])


def evaluate(agent, task: str, dev: bool) -> dict[str, list[int]]:
    """Per split, the category of each evaluation trial with the mean latent (no learning)."""
    bandit, _, splits, *_ = TASKS[task]
    start = DEV_EVAL_START if dev else EVAL_START
    outcomes = {}
    for split, (kwargs, episodes) in splits.items():
        env = gym.make(bandit, reward_mode="qualitative", **kwargs)
        categories = []
        for seed in range(start, start + episodes):
            observation, _ = env.reset(seed=seed)
            categories.append(int(env.step(agent.predict(observation, deterministic=True)[0])[1]))
        env.close()
        outcomes[split] = categories
    return outcomes


def run_variant(arguments: tuple) -> dict:
    """One variant of one task on one seed: pretrain (or load), then trials with evaluations; single-threaded."""
    task, variant, seed, trials, dev = arguments
    torch.set_num_threads(1)
    agent = make_agent(task, variant, seed)
    pretrained = pretrained_path(task, seed)
    if os.path.isfile(pretrained):
        agent.load_pretrained(pretrained)  # its recorded times are the pretraining's
    else:
        agent.pretrain()
        if variant == "em":
            agent.save_pretrained(pretrained)
    pretraining_s = sum(seconds for name, seconds in agent.pretraining_seconds.items()
                        if name == "behaviour" or (name == "perception" and agent.uses_labeled_images))
    every = TASKS[task][4]
    checkpoints, evaluations = [0], [evaluate(agent, task, dev)]
    trial_seconds = 0.0
    while agent.num_timesteps < trials:
        began = time.perf_counter()
        agent.learn(min(every, trials - agent.num_timesteps), reset_num_timesteps=agent.num_timesteps == 0)
        trial_seconds += time.perf_counter() - began
        checkpoints.append(agent.num_timesteps)
        evaluations.append(evaluate(agent, task, dev))
        print(f"{task} {variant} seed {seed}: {agent.num_timesteps} trials, "
              + ", ".join(f"{split} {np.mean(np.array(c) >= TASKS[task][3]):.2f}" for split, c in evaluations[-1].items()), flush=True)
    return {"task": task, "variant": variant, "seed": seed, "checkpoints": checkpoints, "evaluations": evaluations,
            "pretraining_s": pretraining_s, "learn_s": trial_seconds, "em_s": agent.searcher.total_seconds,
            "iterations": agent.searcher.iterations, "report": agent.pretraining_report, "parameters": agent.parameter_counts}


def success_rates(run: dict, split: str, category: int) -> list[float]:
    """The fraction of evaluation trials at `category` or better, at each checkpoint."""
    return [float(np.mean(np.array(evaluation[split]) >= category)) for evaluation in run["evaluations"]]


def hierarchical_interval(outcomes: list[np.ndarray], reps: int = 4000, seed: int = 0) -> tuple[float, float, float]:
    """Mean and 95% interval of the success rate: the seeds resampled, then each seed's episodes (1 = success)."""
    rng = np.random.default_rng(seed)
    point = float(np.mean([o.mean() for o in outcomes]))
    samples = np.empty(reps)
    for r in range(reps):
        chosen = rng.integers(0, len(outcomes), len(outcomes))
        samples[r] = np.mean([rng.choice(outcomes[i], len(outcomes[i])).mean() for i in chosen])
    low, high = np.percentile(samples, [2.5, 97.5])
    return point, float(low), float(high)


def gap_interval(train: list[np.ndarray], test: list[np.ndarray], reps: int = 4000, seed: int = 0) -> tuple[float, float, float]:
    """Training-mug minus unseen-mug success, mean and 95% interval (seeds resampled together, episodes within)."""
    rng = np.random.default_rng(seed)
    point = float(np.mean([a.mean() - b.mean() for a, b in zip(train, test)]))
    samples = np.empty(reps)
    for r in range(reps):
        chosen = rng.integers(0, len(train), len(train))
        samples[r] = np.mean([rng.choice(train[i], len(train[i])).mean() - rng.choice(test[i], len(test[i])).mean() for i in chosen])
    low, high = np.percentile(samples, [2.5, 97.5])
    return point, float(low), float(high)


def plot_curves(results: list[dict], path: str = CURVES_PLOT) -> None:
    """Success against trials per task, split and variant: the mean over seeds and the seeds' range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [task for task in TASKS if any(r["task"] == task for r in results)]
    figure, axes = plt.subplots(1, len(tasks), figsize=(6.5 * len(tasks), 4), squeeze=False)
    colours = {"em": "tab:blue", "no_aux": "tab:orange"}
    styles = ["-", "--"]
    for axis, task in zip(axes[0], tasks):
        bandit, _, splits, category, _ = TASKS[task]
        for variant in VARIANTS:
            runs = [r for r in results if r["task"] == task and r["variant"] == variant]
            if not runs:
                continue
            for style, split in zip(styles, splits):
                rates = np.array([success_rates(r, split, category) for r in runs])
                axis.plot(runs[0]["checkpoints"], rates.mean(axis=0), color=colours[variant], linestyle=style,
                          label=f"{variant}, {split} ({len(runs)} seeds)")
                axis.fill_between(runs[0]["checkpoints"], rates.min(axis=0), rates.max(axis=0), color=colours[variant], alpha=0.12)
        axis.axhline(GOAL, color="grey", linestyle=":", linewidth=1, label="goal 80%")
        axis.set_title(bandit)
        axis.set_xlabel("bandit trials")
        axis.set_ylabel("good or better" if task == "pour" else "cap seated")
        axis.set_ylim(0, 1)
        axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    plt.close(figure)


def measured_by(results: list[dict], seeds: list[int], trials: int) -> str:
    """When and by which command each task's runs were made (runs stored before 2026-12-20 have neither: Pour's of 2026-12-19)."""
    parts = []
    for task in TASKS:
        runs = [r for r in results if r["task"] == task]
        if runs:
            when = runs[0].get("measured", "2026-12-19")
            command = runs[0].get("command", f"python benchmarks/em_guided_rl.py --tasks {task} --seeds {' '.join(map(str, seeds))} --trials {trials}")
            parts.append(f"{TASKS[task][0].split('/')[1]} {when} by `{command}`")
    return "; ".join(parts)


def section(results: list[dict], seeds: list[int], trials: int) -> str:
    rows, gaps = [], []
    for task in TASKS:
        bandit, _, splits, category, _ = TASKS[task]
        for variant in VARIANTS:
            runs = sorted((r for r in results if r["task"] == task and r["variant"] == variant), key=lambda r: r["seed"])
            if not runs:
                continue
            finals = {split: [np.array(r["evaluations"][-1][split]) >= category for r in runs] for split in splits}
            cells = []
            for split in splits:
                point, low, high = hierarchical_interval(finals[split])
                per_seed = ", ".join(f"{100 * f.mean():.0f}%" for f in finals[split])
                cells.append(f"{split}: **{100 * point:.0f}%** [{100 * low:.0f}, {100 * high:.0f}] ({per_seed})")
            split_names = list(splits)
            goal_rate = np.mean([f.mean() for f in finals[split_names[-1]]])
            met = goal_rate >= GOAL
            if len(split_names) == 2:
                train_rate = np.mean([f.mean() for f in finals[split_names[0]]])
                ratio = goal_rate / train_rate if train_rate > 0 else float("nan")
                met = met and ratio >= 0.8
                cells.append(f"unseen / train {ratio:.2f}")
                gaps.append((variant, gap_interval(finals[split_names[0]], finals[split_names[1]])))
            iteration_s = np.mean([r["em_s"] / max(r["iterations"], 1) for r in runs])
            rows.append(f"| {bandit} | {variant} | {'; '.join(cells)} | {np.mean([r['pretraining_s'] for r in runs]) / 60:.1f} | "
                        f"{iteration_s:.1f} | {np.mean([r['em_s'] for r in runs]) / 60:.1f} | "
                        f"{np.mean([r['learn_s'] for r in runs]) / 60:.1f} | {'yes' if met else '**no**'} |")
    measured = [TASKS[task][0].split("/")[1].replace("-v0", "") for task in TASKS if any(r["task"] == task for r in results)]
    missing = [TASKS[task][0] for task in TASKS if not any(r["task"] == task for r in results)]
    gap_text = "; ".join(f"`{variant}` {100 * p:+.0f} points [{100 * lo:+.0f}, {100 * hi:+.0f}]" for variant, (p, lo, hi) in gaps)
    return "\n".join([
        START,
        f"## EM guided RL on {' and '.join(measured)} (paper F)",
        "",
        f"Measured {measured_by(results, seeds, trials)}, on 2 CPU cores, each run a single-threaded process, 2 at a time. "
        "Each run: pretraining (not counted as "
        f"trials), then {trials} bandit trials from 64x64 pixels with the qualitative reward, an EM iteration every 10; evaluation "
        "with the image policy's mean latent on held-out placements (seeds 720000-; PourBandit: 40 with the training mugs, the "
        "same 40 with the two unseen mugs; ScrewBandit: 50). `em`: the task's zoo entry (Pour: the defaults with target_category 2; "
        "Screw: `reward_state_degree=2`), with the auxiliary detection and localisation losses on the task's 2,000 labeled "
        "images (Pour: of the training mugs); `no_aux`: the same without them (no labeled image, the perception "
        "from its random start). Success: good or better for Pour, the cap seated for Screw; brackets: 95% bootstrap interval "
        "over seeds and episodes. Goals: Pour, at least 80% on the unseen mugs after at most 300 trials and at least 0.8 of the "
        "training mugs' rate; Screw, at least 80% seated." + (f" Not measured in this run: {', '.join(missing)}." if missing else ""),
        "",
        f"| bandit | variant | success after {trials} trials: mean [interval] (per seed) | pretraining (min) | "
        "per EM iteration (s) | EM updates in total (min) | trials + updates (min) | goal met |",
        "|---|---|---|---:|---:|---:|---:|:---:|",
        *rows,
        "",
        f"Training-mug minus unseen-mug success on Pour (the gap the auxiliary losses should close): {gap_text or 'not measured'}.",
        "",
        f"![EM guided RL learning curves](images/{os.path.basename(CURVES_PLOT)})",
        END,
    ])


def main(argv: list[str] | None = None) -> int:
    parser = benchmark_parser(__doc__)
    parser.set_defaults(trials=300, variants=list(VARIANTS))
    parser._option_string_actions["--variants"].choices = list(VARIANTS)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--dev", action="store_true", help="evaluate on the development seeds; write nothing to the docs")
    args = parser.parse_args(argv)
    results_path = DEV_RESULTS if args.dev else RESULTS
    if args.from_results:
        with open(results_path) as handle:
            stored = json.load(handle)
        results, seeds, trials = stored["runs"], stored["seeds"], stored["trials"]
    else:
        from tqdm import tqdm

        from smc_agents import EMGuidedRL

        os.makedirs(DATA_DIR, exist_ok=True)
        for task in args.tasks:  # the data sets, made once before the workers read them
            bandit, arguments, *_ = TASKS[task]
            EMGuidedRL(gym.make(bandit), data_dir=DATA_DIR, data_jobs=args.jobs, **arguments).load_dataset(progress=True)
        # `no_aux` after `em`: it takes the VAE `em` saves.
        work = sorted(((task, variant, seed, args.trials, args.dev) for task in args.tasks for seed in args.seeds
                       for variant in args.variants), key=lambda item: (item[1] != "em", item[0], item[2]))
        results = []
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            for result in tqdm(pool.imap_unordered(run_variant, work), total=len(work), desc="EM runs"):
                results.append(result)
                _, _, splits, category, _ = TASKS[result["task"]]
                print(f"{result['task']} {result['variant']} seed {result['seed']}: "
                      + "; ".join(f"{split} {success_rates(result, split, category)}" for split in splits), flush=True)
        command = "python benchmarks/em_guided_rl.py " + " ".join(argv if argv is not None else sys.argv[1:])
        for result in results:
            result.update(measured=datetime.date.today().isoformat(), command=command)
        seeds, trials = args.seeds, args.trials
        if os.path.isfile(results_path):  # the stored runs of the tasks not rerun stay
            with open(results_path) as handle:
                stored = json.load(handle)
            results = [r for r in stored["runs"] if r["task"] not in args.tasks] + results
            seeds = sorted(set(seeds) | set(stored["seeds"])) if stored["trials"] == trials else seeds
        os.makedirs(os.path.dirname(results_path), exist_ok=True)
        with open(results_path, "w") as handle:
            json.dump({"runs": results, "seeds": seeds, "trials": trials}, handle, indent=1)
    text = section(results, seeds, trials)
    print(text)
    if not args.no_write and not args.dev:
        plot_curves(results)
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
