"""The behaviour-ceiling benchmark's least-squares features and the section it writes from stored results."""

import importlib.util
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_bench():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    spec = importlib.util.spec_from_file_location("behaviour_ceiling", os.path.join(ROOT, "benchmarks", "behaviour_ceiling.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_quadratic_of_the_state_is_fitted_exactly_by_the_features():
    bench = load_bench()
    rng = np.random.default_rng(0)
    states = rng.normal(size=(200, 3)) * [1.0, 5.0, 0.1] + [0.0, 2.0, -1.0]
    target = 0.5 + states[:, 0] - 2.0 * states[:, 1] * states[:, 2] + 3.0 * states[:, 2] ** 2
    features = bench.quadratic_features(states, states.mean(axis=0), states.std(axis=0))
    assert features.shape == (200, 1 + 3 + 6)
    weights, *_ = np.linalg.lstsq(features, target, rcond=None)
    assert np.allclose(features @ weights, target)


def test_the_section_reports_each_way_per_seed_and_against_the_goal():
    bench = load_bench()
    ways = {way: [3] * 8 + [0] * 2 for way in bench.WAYS}  # 80% seated
    ways["expert"] = [3] * 10
    ways["prior draw"] = [0] * 10
    results = [{"task": "screw", "seed": seed, "episodes": 10, "categories": {"bottles": ways}, "latent_std": [1.0] * 5,
                "map_residual_std": [0.5] * 5, "data_trajectories": 5000, "measured": "2026-12-25"} for seed in (0, 1)]
    text = bench.section(results)
    assert text.startswith(bench.START) and text.endswith(bench.END)
    row = next(line for line in text.splitlines() if line.startswith("| SMC/ScrewBandit-v0"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells[1] == "bottles, 10 x 2 seeds"
    assert cells[2].startswith("100% [100, 100] (100%, 100%)") and cells[-1].startswith("0% [0, 0] (0%, 0%)")
    assert cells[3].startswith("80% [") and cells[3].endswith("(80%, 80%)")
    assert "the VAE keeps 80% of the experts' successes (at or above the issue's 80%)" in text
    assert "PourBandit" not in row and "SMC/PourBandit-v0 |" not in text  # no pour runs, no pour row
