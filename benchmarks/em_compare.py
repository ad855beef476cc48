"""EM guided RL against DPPT and PPO on SMC/PourBandit-v0 from pixels through the zoo's compare (issue 14).

    python benchmarks/em_compare.py [--jobs 2] [-f logs/em_compare] [--no-write]

The runs are those of

    smc-zoo compare --algos em_grl dppt ppo --envs SMC/PourBandit-v0 --seeds 3 --eval-freq 30 --eval-episodes 20 -n 300 \
        --env-kwargs mugs:train obs_mode:pixels reward_mode:qualitative

(resumable: finished runs in the log folder are kept; their run.json and evaluations.npz are copied
to benchmarks/results/em_compare/, committed, and restored from there in a fresh checkout). Every
algorithm gets the same 300 trials on the four training mugs, the 64x64 image and the qualitative
category; the same checkpoint grid (every 30 trials, 20 evaluation pours on the zoo's evaluation
seeds with the training mugs, the deterministic action). EM and DPPT use the zoo entries of
zoo/hyperparams/ and start from the same pretraining (VAE and perception, 2,000 expert pours and
2,000 labeled images) that benchmarks/em_guided_rl.py keeps for the same seed in benchmarks/data
(not committed) where it is there, else pretrain (same settings either way). PPO's zoo entry for
this bandit observes the state; from the image it takes SB3's CnnPolicy (NatureCNN), no
observation normalisation, and a rollout of 50 trials with minibatches of 25, so that 300 trials
make six updates rather than one (its other settings are the entry's, tuned on ArmDynamicsBandit).

Reported: the success rate (good or better) after 30, 150 and 300 trials, the mean over seeds with
a 95% bootstrap interval, and each run's wall time on one core.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402
from dppt_compare import plot, success_at  # noqa: E402
from em_guided_rl import pretrained_path  # noqa: E402
from fair_headline import bootstrap_mean, copy_results, load_run  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
START, END = "<!-- bench-em-compare:start -->", "<!-- bench-em-compare:end -->"
ENV = "SMC/PourBandit-v0"
ENV_KWARGS = {"mugs": "train", "obs_mode": "pixels", "reward_mode": "qualitative"}
ALGOS = ["em_grl", "dppt", "ppo"]
PPO_FROM_PIXELS = {"policy": "CnnPolicy", "normalize": False, "n_steps": 50, "batch_size": 25}
BUDGET, SEEDS = 300, [0, 1, 2]
EVAL_FREQ, EVAL_EPISODES = 30, 20
CHECKPOINTS = (30, 150, 300)
RESULTS = os.path.join(ROOT, "benchmarks", "results", "em_compare")
PLOT = os.path.join(ROOT, "docs", "images", "bench_em_compare.png")


def run(log_folder: str, jobs: int) -> dict[str, list[dict]]:
    """Every run of the comparison (made, resumed or restored), loaded: algo -> per-seed checkpoints."""
    from zoo import compare
    from zoo.train import read_run

    runs = compare.plan(["ppo"], [ENV], SEEDS, BUDGET, EVAL_FREQ, EVAL_EPISODES, PPO_FROM_PIXELS, ENV_KWARGS)
    for algo in ("em_grl", "dppt"):
        for seed in SEEDS:  # the pretraining benchmarks/em_guided_rl.py keeps for the same seed, where it is there
            pretrained = os.path.relpath(pretrained_path("pour", seed), ROOT)  # relative: main() works in ROOT
            stored = read_run(os.path.join(RESULTS, algo, f"{ENV.replace('/', '-')}_seed{seed}")) or {}
            used = os.path.isfile(pretrained) or (stored.get("run") or {}).get("hyperparams", {}).get("pretrained") == pretrained
            hyperparams = {"pretrained": pretrained} if used else {}  # a committed run keeps its settings in a fresh checkout
            runs += compare.plan([algo], [ENV], [seed], BUDGET, EVAL_FREQ, EVAL_EPISODES, hyperparams, ENV_KWARGS)
    copy_results(RESULTS, log_folder, runs, only_missing=True)
    compare.run_all(runs, log_folder, "local", jobs, None, True, False, 1)
    copy_results(log_folder, RESULTS, runs)
    loaded: dict[str, list[dict]] = {algo: [] for algo in ALGOS}
    for spec in runs:
        loaded[spec.algo].append(load_run(log_folder, spec))
    return loaded


def section(results: dict[str, list[dict]], rng: np.random.Generator) -> str:
    rows, final = [], {}
    for algo, runs in results.items():
        cells = []
        for trials in CHECKPOINTS:
            mean, low, high = bootstrap_mean(np.array([success_at(r, trials) for r in runs]), rng)
            cells.append(f"{100 * mean:.0f}% [{100 * low:.0f}, {100 * high:.0f}]")
            final[algo] = (mean, low, high)
        wall = np.mean([r["wall_s"] or np.nan for r in runs]) / 60
        rows.append(f"| {algo} | {' | '.join(cells)} | {wall:.1f} |")
    return "\n".join([
        START,
        "## EM guided RL against DPPT and PPO on PourBandit",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/em_compare.py` (the runs of `smc-zoo compare --algos "
        f"{' '.join(ALGOS)} --envs {ENV} --seeds 3 --eval-freq {EVAL_FREQ} --eval-episodes {EVAL_EPISODES} -n {BUDGET} --env-kwargs "
        f"{' '.join(f'{k}:{v}' for k, v in ENV_KWARGS.items())}`, PPO with `--hyperparams "
        f"{' '.join(f'{k}:{v}' for k, v in PPO_FROM_PIXELS.items())}`; every run's `run.json` and `evaluations.npz` in "
        f"benchmarks/results/em_compare/). All three: {BUDGET} trials on the four training mugs from the 64x64 image with the "
        f"qualitative category, a checkpoint every {EVAL_FREQ} trials with {EVAL_EPISODES} evaluation pours (the zoo's evaluation "
        "seeds, the training mugs, the deterministic action), seeds 0-2. EM and DPPT: their zoo entries, from the same pretraining "
        "(2,000 expert pours, 2,000 labeled images; not counted as trials). PPO: SB3's CnnPolicy, a 50-trial rollout and "
        "minibatches of 25 (six updates in the budget), otherwise its zoo entry (tuned on ArmDynamicsBandit); untuned for pixels. "
        "Cells: pours good or better, mean over seeds [95% bootstrap interval]. The unseen mugs are measured in the EM section above.",
        "",
        "| algorithm | after 30 trials | after 150 | after 300 | wall time per run (min, 1 core) |",
        "|---|---:|---:|---:|---:|",
        *rows,
        "",
        f"After {BUDGET} trials EM is {'ahead of' if final['em_grl'][0] > final['dppt'][0] else 'not ahead of'} DPPT "
        f"({100 * final['em_grl'][0]:.0f}% against {100 * final['dppt'][0]:.0f}%), "
        + ("but their intervals overlap: with 3 seeds the difference is not established. " if final["em_grl"][1] <= final["dppt"][2]
           else "and their intervals do not overlap. ")
        + f"PPO from pixels: {100 * final['ppo'][0]:.0f}%. Both deep agents are far from the issue's 80%.",
        "",
        f"![EM guided RL against DPPT and PPO](images/{os.path.basename(PLOT)})",
        END,
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("-f", "--log-folder", default=os.path.join("logs", "em_compare"))
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    log_folder = os.path.abspath(args.log_folder)
    os.chdir(ROOT)  # the runs' settings name the pretraining files relative to the checkout
    results = run(log_folder, args.jobs)
    text = section(results, np.random.default_rng(0))
    print(text)
    if not args.no_write:
        plot(results, np.random.default_rng(0), PLOT, "PourBandit, training mugs: EM guided RL, DPPT and PPO from pixels "
             "(95% bootstrap bands)", "pours good or better (20 evaluation pours)", CHECKPOINTS, log_x=False)
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
