"""What the frozen behaviour super-layer allows on PourBandit and ScrewBandit (issue 14): the success a perfect policy
over the latent would reach, and what imitating the experts' average latent reaches.

    python benchmarks/behaviour_ceiling.py [--tasks pour screw] [--seeds 0 1 2] [--episodes N] [--jobs 2]
                                           [--no-write] [--from-results]

On held-out placements (env seeds 9,100,000 + i: in no data set and no evaluation of the agents), the task's
scripted expert plans its trajectory from the true task state (its random parameters from generator [99, i]). Each
plan is then replayed on the bandit (the same reset seed, the qualitative reward) in these ways:

- `expert`: as planned (the quality of the data the VAE learnt from);
- `through the VAE`: encoded to its mean latent by the pretraining's VAE and decoded (what benchmarks/em_guided_rl.py
  keeps in benchmarks/data per seed, the VAE every EM and DPPT run of issue 14 acts through): for that placement, the
  best a policy over the latent can be sure of;
- `VAE + 0.05`, `VAE + 0.1`: that latent moved by Gaussian noise of spread 0.05 or 0.1 (the prior's is 1): how
  precisely a policy must place its latent;
- `experts' average`: the latent a quadratic function of the true object state z (the variational policy's input),
  fitted by least squares to the data set's expert latents (Pour: 2,000, Screw: 5,000), whose random parameters vary;
- `one expert's map`: the same fit to the latents of 300 plans (env seeds 8,000,000-, training split) made with the
  expert's random parameters at the middle of their ranges, so that the best latent is a function of z alone: what a
  policy of the agents' form (a latent quadratic in the state) can reach, found without trials;
- `prior draw`: a latent drawn from the prior (chance).

Success is the category the E-step raises (Pour: good or better; Screw: the cap seated). Intervals: 95% bootstrap,
over pretraining seeds and within each over the placements.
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

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from bench_envs import write_section  # noqa: E402
from em_guided_rl import TASKS, hierarchical_interval, make_agent, pretrained_path  # noqa: E402

START, END = "<!-- bench-behaviour-ceiling:start -->", "<!-- bench-behaviour-ceiling:end -->"
RESULTS = os.path.join(ROOT, "benchmarks", "results", "behaviour_ceiling.json")
PLACEMENT_START = 9_100_000
WAYS = ("expert", "through the VAE", "VAE + 0.05", "VAE + 0.1", "experts' average", "one expert's map", "prior draw")
NOISE = {"VAE + 0.05": 0.05, "VAE + 0.1": 0.1}  # the spread (in the prior's units) added to the encoded latent
EPISODES = {"pour": 60, "screw": 100}  # held-out placements per split (a pour costs about 0.6 s, a screw 0.04 s)
FIT_PLACEMENTS, FIT_START = 300, 8_000_000  # the placements one expert's map is fitted on (planned only, never replayed)


class MidRangeDraws:
    """Stands in for an expert's generator: every random parameter at the middle of its range (one expert, not many)."""

    def uniform(self, low: float, high: float) -> float:
        return 0.5 * (low + high)

    def integers(self, low: int, high: int) -> int:
        return (low + high - 1) // 2  # high is exclusive, as numpy's

    def choice(self, options):
        return options[0]


def quadratic_features(states: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """(N, Z) states -> (N, 1 + Z + Z(Z+1)/2): a constant, the standardised state and its pairwise products."""
    s = (states - mean) / std
    rows, columns = np.triu_indices(s.shape[1])
    return np.concatenate([np.ones((len(s), 1)), s, s[:, rows] * s[:, columns]], axis=1)


def measure(arguments: tuple[str, int, int]) -> dict:
    """One task and pretraining seed: each split's categories of every way (WAYS) over `episodes` placements; single-threaded."""
    import gymnasium as gym
    import torch

    from smc_envs.experts import EXPERTS

    task, seed, episodes = arguments
    torch.set_num_threads(1)
    os.chdir(ROOT)
    agent = make_agent(task, "em", seed)
    path = pretrained_path(task, seed)
    if os.path.isfile(path):
        agent.load_pretrained(path)
    else:
        agent.pretrain()
        agent.save_pretrained(path)
    data = agent.load_dataset()
    objects = agent._object_state_index()
    with torch.no_grad():
        latents = agent.vae.encode(torch.as_tensor(data["actions"], dtype=torch.float32))[0].numpy()
    states = data["task_states"][:, objects]
    mean, std = states.mean(axis=0), np.maximum(states.std(axis=0), 1e-9)
    features = quadratic_features(states, mean, std)
    weights = np.linalg.solve(features.T @ features + 1e-3 * np.eye(features.shape[1]), features.T @ latents)
    residual = latents - features @ weights

    bandit_id, _, splits, *_ = TASKS[task]
    episodic_id = bandit_id.replace("Bandit-v0", "-v0")
    started = time.perf_counter()
    # One expert's map: the same least-squares quadratic, fitted to the latents of plans made with the expert's random
    # parameters at mid-range (on the training split), so that the latent is a function of z alone.
    planner = gym.make(episodic_id, obs_mode="state", **next(iter(splits.values()))[0]).unwrapped
    expert = EXPERTS[episodic_id](planner)
    fit_states, fit_plans = [], []
    for index in range(FIT_PLACEMENTS):
        _, info = planner.reset(seed=FIT_START + index)
        fit_states.append(np.asarray(info["task_state"])[objects])
        fit_plans.append(expert.trajectory(info["task_state"], MidRangeDraws())[0])
    with torch.no_grad():
        one_expert = agent.vae.encode(torch.as_tensor(np.array(fit_plans), dtype=torch.float32))[0].numpy()
    features = quadratic_features(np.array(fit_states), mean, std)
    one_expert_weights = np.linalg.solve(features.T @ features + 1e-3 * np.eye(features.shape[1]), features.T @ one_expert)
    outcome: dict[str, dict[str, list[int]]] = {}
    for split, (kwargs, _) in splits.items():
        planner = gym.make(episodic_id, obs_mode="state", **kwargs).unwrapped
        expert = EXPERTS[episodic_id](planner)
        bandit = gym.make(bandit_id, obs_mode="state", reward_mode="qualitative", **kwargs)
        categories: dict[str, list[int]] = {way: [] for way in WAYS}
        for index in range(episodes):
            placement = PLACEMENT_START + index
            _, info = planner.reset(seed=placement)
            plan, _ = expert.trajectory(info["task_state"], np.random.default_rng([99, index]))
            noise = np.random.default_rng([seed, index]).normal(size=(len(NOISE) + 1, latents.shape[1]))
            with torch.no_grad():
                encoded = agent.vae.encode(torch.as_tensor(plan[None], dtype=torch.float32))[0]
                state_features = quadratic_features(np.asarray(info["task_state"])[objects][None], mean, std)
                chosen = {"through the VAE": encoded, "experts' average": state_features @ weights,
                          "one expert's map": state_features @ one_expert_weights, "prior draw": noise[-1:]}
                chosen.update({way: encoded + spread * noise[k:k + 1] for k, (way, spread) in enumerate(NOISE.items())})
                plans = {way: agent.trajectories(torch.as_tensor(latent, dtype=torch.float32))[0] for way, latent in chosen.items()}
            plans["expert"] = plan.astype(np.float32)
            for way in WAYS:
                trajectory = plans[way]
                bandit.reset(seed=placement)
                _, reward, *_ = bandit.step(trajectory)
                categories[way].append(int(round(reward)))
        outcome[split] = categories
    return {"task": task, "seed": seed, "episodes": episodes, "categories": outcome, "seconds": time.perf_counter() - started,
            "latent_std": latents.std(axis=0).tolist(), "map_residual_std": residual.std(axis=0).tolist(),
            "data_trajectories": int(len(latents))}


def section(results: list[dict]) -> str:
    days = sorted({r["measured"] for r in results})
    lines = [START, "## What the behaviour super-layer allows on PourBandit and ScrewBandit", "",
             f"Measured {', '.join(days)} by `python benchmarks/behaviour_ceiling.py` (single-threaded processes). "
             "On held-out placements (env seeds 9,100,000-: in no data set and no evaluation), the scripted expert plans a "
             "trajectory from the true state, replayed on the bandit: as planned (`expert`); encoded by the pretraining's VAE "
             "(the one every EM and DPPT run above acts through, per seed) to its mean latent and decoded (`through the VAE`: "
             "for that placement, what a policy over the latent can be sure of); the same latent moved by Gaussian noise of "
             "spread 0.05 or 0.1 (the prior's is 1: how precisely a policy must place its latent); the latent of a quadratic "
             "least-squares map from the true object state z to the data set's expert latents (`experts' average`), and to "
             "the latents of 300 plans made with the expert's random parameters at mid-range (`one expert's map`: what a "
             "policy of the agents' form, a latent quadratic in the state, can reach); and a latent drawn from the prior "
             "(`prior draw`: chance). Cells: the share at the E-step's target category (Pour: good or better; Screw: the cap "
             "seated), the mean over "
             "pretraining seeds [95% bootstrap interval over seeds and placements] (per seed).", "",
             "| bandit | placements | " + " | ".join(f"`{way}`" for way in WAYS) + " |", "|---|---|" + "---:|" * len(WAYS)]
    notes = []
    for task in TASKS:
        runs = sorted((r for r in results if r["task"] == task), key=lambda r: r["seed"])
        if not runs:
            continue
        bandit_id, _, splits, category, _ = TASKS[task]
        for split in splits:
            cells, means = [], {}
            for way in WAYS:
                outcomes = [np.array(r["categories"][split][way]) >= category for r in runs]
                point, low, high = hierarchical_interval(outcomes)
                means[way] = point
                cells.append(f"{100 * point:.0f}% [{100 * low:.0f}, {100 * high:.0f}] ({', '.join(f'{100 * o.mean():.0f}%' for o in outcomes)})")
            lines.append(f"| {bandit_id} | {split}, {runs[0]['episodes']} x {len(runs)} seeds | {' | '.join(cells)} |")
            vae, off, one, average = (100 * means[way] for way in ("through the VAE", "VAE + 0.1", "one expert's map", "experts' average"))
            notes.append(f"{bandit_id}, {split}: the VAE keeps {vae:.0f}% of the experts' successes ({'at or above' if vae >= 80 else 'below'} "
                         f"the issue's 80%), {off:.0f}% with its latent off by a spread of 0.1; a latent quadratic in z reaches {one:.0f}% "
                         f"when it follows one expert, {average:.0f}% when it averages them.")
        spread = np.mean([r["latent_std"] for r in runs], axis=0)
        residual = np.mean([r["map_residual_std"] for r in runs], axis=0)
        notes.append(f"{bandit_id}: the expert latents' spread per dimension {', '.join(f'{v:.2f}' for v in spread)}, of which "
                     f"the map from z leaves {', '.join(f'{v:.2f}' for v in residual)} (the experts' random parameters, which z "
                     f"does not fix; {runs[0]['data_trajectories']:,} trajectories).")
    lines += ["", *(f"- {note}" for note in notes), "",
              "So, to meet the goal, a run's policy must put its latent, for every placement, about as near to one that "
              "decodes to a success as the noise columns say; a latent quadratic in the state (the form of the agents' "
              "policies and reward models) can reach at least the `one expert's map` column.",
              END]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, help=f"held-out placements per split (default: {EPISODES})")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--from-results", action="store_true", help="rebuild the section from benchmarks/results/behaviour_ceiling.json")
    args = parser.parse_args(argv)
    stored = json.load(open(RESULTS)) if os.path.isfile(RESULTS) else []
    if args.from_results:
        results = stored
    else:
        work = [(task, seed, args.episodes or EPISODES[task]) for task in args.tasks for seed in args.seeds]
        results = []
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            for result in pool.imap_unordered(measure, work):
                result["measured"] = datetime.date.today().isoformat()
                results.append(result)
                print(f"{result['task']} seed {result['seed']} ({result['seconds']:.0f} s): "
                      + "; ".join(f"{split}: " + ", ".join(f"{way} {np.bincount(c, minlength=4).tolist()}" for way, c in ways.items())
                                  for split, ways in result["categories"].items()), flush=True)
        results = [r for r in stored if r["task"] not in args.tasks] + results
        os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
        with open(RESULTS, "w") as handle:
            json.dump(results, handle, indent=1)
    text = section(results)
    print(text)
    if not args.no_write:
        write_section(text, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
