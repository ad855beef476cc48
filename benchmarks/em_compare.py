"""EM guided RL against DPPT and PPO from pixels through the zoo's compare (issue 14): PourBandit and ScrewBandit.

    python benchmarks/em_compare.py [--tasks pour screw] [--jobs 2] [-f logs/em_compare] [--no-write]

The runs are those of

    smc-zoo compare --algos em_grl dppt ppo --envs SMC/PourBandit-v0 --seeds 3 --eval-freq 30 --eval-episodes 20 -n 300 \
        --env-kwargs mugs:train obs_mode:pixels reward_mode:qualitative
    smc-zoo compare --algos em_grl dppt ppo --envs SMC/ScrewBandit-v0 --seeds 3 --eval-freq 30 --eval-episodes 20 -n 300 \
        --env-kwargs obs_mode:pixels reward_mode:qualitative

(resumable: finished runs in the log folder are kept; their run.json and evaluations.npz are copied
to benchmarks/results/em_compare/, committed, and restored from there in a fresh checkout). Every
algorithm gets the same 300 trials (Pour: on the four training mugs), the 64x64 image and the
qualitative category; the same checkpoint grid (every 30 trials, 20 evaluation trials on the zoo's
evaluation seeds, the deterministic action). EM and DPPT use the zoo entries of zoo/hyperparams/
and start from the same pretraining (VAE and perception on the task's expert trajectories and
2,000 labeled images), the one benchmarks/em_guided_rl.py keeps for the same task and seed in
benchmarks/data (not committed); where it is missing this script makes it first (once per seed,
shared by both). PPO's zoo entry for these bandits observes the state; from the image it takes
SB3's CnnPolicy (NatureCNN), no observation normalisation, and a rollout of 50 trials with
minibatches of 25, so that 300 trials make six updates rather than one (its other settings are the
entry's, tuned on ArmDynamicsBandit).

Reported per task: the success rate (Pour: good or better; Screw: the cap seated) after 30, 150 and
300 trials, the mean over seeds with a 95% bootstrap interval, and each run's wall time on one core.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402
from dppt_compare import plot, success_at  # noqa: E402
from em_guided_rl import pretrained_path  # noqa: E402
from fair_headline import bootstrap_mean, copy_results, load_run, measured_days  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
ALGOS = ["em_grl", "dppt", "ppo"]
PPO_FROM_PIXELS = {"policy": "CnnPolicy", "normalize": False, "n_steps": 50, "batch_size": 25}
BUDGET, SEEDS = 300, [0, 1, 2]
EVAL_FREQ, EVAL_EPISODES = 30, 20
CHECKPOINTS = (30, 150, 300)
DECODER_KEPT = "2026-12-25"  # since then a saved pretraining keeps EM's detection decoder (before: a run from it began with a fresh one)
RESULTS = os.path.join(ROOT, "benchmarks", "results", "em_compare")


@dataclass(frozen=True)
class CompareTask:
    """One bandit of the comparison: its env, its section of docs/benchmarks.md and the words its text uses."""

    env: str
    env_kwargs: dict
    marker: str  # the section is between <!-- MARKER:start --> and <!-- MARKER:end -->
    plot: str
    trials_word: str  # what an evaluation trial is: "pours"
    success_words: str  # the successful ones: "pours good or better"
    pretraining_words: str  # the pretraining's data
    training_words: str = ""  # where the trials train, if not everywhere: " on the four training mugs"
    evaluation_words: str = ""  # where the evaluations are, if not everywhere: ", the training mugs"
    note: str = ""  # a sentence after the table's caption


TASKS = {
    "pour": CompareTask("SMC/PourBandit-v0", {"mugs": "train", "obs_mode": "pixels", "reward_mode": "qualitative"}, "bench-em-compare",
                        os.path.join(ROOT, "docs", "images", "bench_em_compare.png"), "pours", "pours good or better",
                        "2,000 expert pours, 2,000 labeled images", " on the four training mugs", ", the training mugs",
                        "The unseen mugs are measured in the EM section above."),
    "screw": CompareTask("SMC/ScrewBandit-v0", {"obs_mode": "pixels", "reward_mode": "qualitative"}, "bench-em-compare-screw",
                         os.path.join(ROOT, "docs", "images", "bench_em_compare_screw.png"), "screws", "screws with the cap seated",
                         "5,000 expert screws, 2,000 labeled images"),
}


def pretrain_missing(task: str, jobs: int) -> None:
    """Make the shared pretraining of every seed that lacks it (the data set once, then one process per seed)."""
    import multiprocessing

    import gymnasium as gym

    from em_guided_rl import DATA_DIR, TASKS as EM_TASKS
    from smc_agents import EMGuidedRL

    missing = [seed for seed in SEEDS if not os.path.isfile(pretrained_path(task, seed))]
    if not missing:
        return
    os.makedirs(DATA_DIR, exist_ok=True)
    bandit, arguments, *_ = EM_TASKS[task]
    EMGuidedRL(gym.make(bandit), data_dir=DATA_DIR, data_jobs=jobs, **arguments).load_dataset(progress=True)
    with multiprocessing.get_context("spawn").Pool(min(jobs, len(missing))) as pool:
        for seed in pool.imap_unordered(_pretrain, [(task, seed) for seed in missing]):
            print(f"{task}: pretraining of seed {seed} kept in {pretrained_path(task, seed)}", flush=True)


def _pretrain(arguments: tuple[str, int]) -> int:
    """One seed's pretraining, as benchmarks/em_guided_rl.py makes it for its `em` variant; single-threaded."""
    import torch

    from em_guided_rl import make_agent

    task, seed = arguments
    torch.set_num_threads(1)
    agent = make_agent(task, "em", seed)
    agent.pretrain()
    agent.save_pretrained(pretrained_path(task, seed))
    return seed


def run(task: str, log_folder: str, jobs: int) -> dict[str, list[dict]]:
    """Every run of one task's comparison (made, resumed or restored), loaded: algo -> per-seed checkpoints."""
    from zoo import compare
    from zoo.train import read_run

    settings = TASKS[task]
    runs = compare.plan(["ppo"], [settings.env], SEEDS, BUDGET, EVAL_FREQ, EVAL_EPISODES, PPO_FROM_PIXELS, settings.env_kwargs)
    stored = {(algo, seed): read_run(os.path.join(RESULTS, algo, f"{settings.env.replace('/', '-')}_seed{seed}")) or {}
              for algo in ("em_grl", "dppt") for seed in SEEDS}
    if not all(stored.values()):
        pretrain_missing(task, jobs)
    for algo in ("em_grl", "dppt"):
        for seed in SEEDS:  # the pretraining benchmarks/em_guided_rl.py keeps for the same seed
            pretrained = os.path.relpath(pretrained_path(task, seed), ROOT)  # relative: main() works in ROOT
            kept = (stored[algo, seed].get("run") or {}).get("hyperparams", {}).get("pretrained") == pretrained
            hyperparams = {"pretrained": pretrained} if os.path.isfile(pretrained) or kept else {}  # a committed run keeps its settings
            runs += compare.plan([algo], [settings.env], [seed], BUDGET, EVAL_FREQ, EVAL_EPISODES, hyperparams, settings.env_kwargs)
    copy_results(RESULTS, log_folder, runs, only_missing=True)
    compare.run_all(runs, log_folder, "local", jobs, None, True, False, 1)
    copy_results(log_folder, RESULTS, runs)
    loaded: dict[str, list[dict]] = {algo: [] for algo in ALGOS}
    for spec in runs:
        loaded[spec.algo].append(load_run(log_folder, spec))
    return loaded


def section(task: str, results: dict[str, list[dict]], rng: np.random.Generator) -> str:
    settings = TASKS[task]
    name = settings.env.split("/")[1].replace("-v0", "")
    rows, final = [], {}
    for algo, runs in results.items():
        cells = []
        for trials in CHECKPOINTS:
            mean, low, high = bootstrap_mean(np.array([success_at(r, trials) for r in runs]), rng)
            cells.append(f"{100 * mean:.0f}% [{100 * low:.0f}, {100 * high:.0f}]")
            final[algo] = (mean, low, high)
        wall = np.mean([r["wall_s"] or np.nan for r in runs]) / 60
        rows.append(f"| {algo} | {' | '.join(cells)} | {wall:.1f} |")
    kwargs = " ".join(f"{k}:{v}" for k, v in settings.env_kwargs.items())
    return "\n".join([
        f"<!-- {settings.marker}:start -->",
        f"## EM guided RL against DPPT and PPO on {name}",
        "",
        f"Measured {measured_days(results, ALGOS)} by `python benchmarks/em_compare.py --tasks {task}` (the runs of `smc-zoo "
        f"compare --algos {' '.join(ALGOS)} --envs {settings.env} --seeds 3 --eval-freq {EVAL_FREQ} --eval-episodes {EVAL_EPISODES} "
        f"-n {BUDGET} --env-kwargs {kwargs}`, PPO with `--hyperparams {' '.join(f'{k}:{v}' for k, v in PPO_FROM_PIXELS.items())}`; "
        f"every run's `run.json` and `evaluations.npz` in benchmarks/results/em_compare/). All three: {BUDGET} trials"
        f"{settings.training_words} from the 64x64 image with the qualitative category, a checkpoint every {EVAL_FREQ} trials with "
        f"{EVAL_EPISODES} evaluation {settings.trials_word} (the zoo's evaluation seeds{settings.evaluation_words}, "
        "the deterministic action), seeds 0-2. EM and DPPT: their zoo entries, from the same pretraining "
        f"({settings.pretraining_words}; not counted as trials). PPO: SB3's CnnPolicy, a 50-trial rollout and "
        "minibatches of 25 (six updates in the budget), otherwise its zoo entry (tuned on ArmDynamicsBandit); untuned for pixels. "
        f"Cells: {settings.success_words}, mean over seeds [95% bootstrap interval]."
        + (f" {settings.note}" if settings.note else "")
        + (f" The em_grl runs finished before {DECODER_KEPT} began their M-steps with a fresh detection decoder: the pretraining file "
           "they loaded did not keep the one the perception was pretrained with (it does since)."
           if any(run["finished"] < DECODER_KEPT for run in results["em_grl"]) else ""),
        "",
        "| algorithm | after 30 trials | after 150 | after 300 | wall time per run (min, 1 core) |",
        "|---|---:|---:|---:|---:|",
        *rows,
        "",
        f"After {BUDGET} trials EM is {'ahead of' if final['em_grl'][0] > final['dppt'][0] else 'not ahead of'} DPPT "
        f"({100 * final['em_grl'][0]:.0f}% against {100 * final['dppt'][0]:.0f}%), "
        + (("but" if final["em_grl"][0] > final["dppt"][0] else "and") + " their intervals overlap: with 3 seeds the difference is not "
           "established. " if final["em_grl"][1] <= final["dppt"][2] and final["dppt"][1] <= final["em_grl"][2]
           else "and their intervals do not overlap. ")
        + f"PPO from pixels: {100 * final['ppo'][0]:.0f}%. "
        + ("Both deep agents are far from the issue's 80%." if max(final["em_grl"][0], final["dppt"][0]) < 0.6
           else f"The issue's goal for EM is 80% ({'met' if final['em_grl'][0] >= 0.8 else 'missed'})."),
        "",
        f"![EM guided RL against DPPT and PPO on {name}](images/{os.path.basename(settings.plot)})",
        f"<!-- {settings.marker}:end -->",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("-f", "--log-folder", default=os.path.join("logs", "em_compare"))
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    log_folder = os.path.abspath(args.log_folder)
    os.chdir(ROOT)  # the runs' settings name the pretraining files relative to the checkout
    for task in args.tasks:
        settings = TASKS[task]
        results = run(task, log_folder, args.jobs)
        text = section(task, results, np.random.default_rng(0))
        print(text)
        if not args.no_write:
            name = settings.env.split("/")[1].replace("-v0", "")
            plot(results, np.random.default_rng(0), settings.plot, f"{name}: EM guided RL, DPPT and PPO from pixels (95% bootstrap bands)",
                 f"{settings.success_words} ({EVAL_EPISODES} evaluation {settings.trials_word})", CHECKPOINTS,
                 log_x=False)
            write_section(text, f"<!-- {settings.marker}:start -->", f"<!-- {settings.marker}:end -->")
    return 0


if __name__ == "__main__":
    sys.exit(main())
