"""`smc-zoo tune`: a tiny real Optuna study, its outputs, resuming, pruning, bad arguments."""

import csv
import os
import sys

import numpy as np
import pytest
import yaml

from conftest import run_cli
from zoo.train import RunSpec, resolve, train
from zoo.tune import SEARCH_SPACES, learning_curve_score, sample_hyperparams, study_dir

pytest.importorskip("optuna")

ENV = "SMC/ArmDynamics-v0"
TINY = ["--algo", "sac", "--env", ENV, "-n", "300", "--eval-freq", "150", "--eval-episodes", "1", "--sampler", "random",
        "--pruner", "none"]


def read_trials(folder):
    with open(os.path.join(folder, "trials.csv")) as handle:
        return list(csv.DictReader(handle))


def test_a_study_writes_trials_best_entry_and_plot_then_resumes(capsys, tmp_path):
    status, out, err = run_cli(capsys, "tune", *TINY, "--n-trials", "2", "-f", str(tmp_path))
    assert status == 0, err
    folder = study_dir(str(tmp_path), "sac", ENV)
    rows = read_trials(folder)
    assert [row["state"] for row in rows] == ["complete", "complete"]
    assert os.path.getsize(os.path.join(folder, "tune.png")) > 1000
    # the score is the mean of the run's evaluation returns (area under its learning curve)
    best_row = max(rows, key=lambda row: float(row["score"]))
    evaluations = np.load(os.path.join(folder, f"trial_{best_row['number']}", "evaluations.npz"))
    assert float(best_row["score"]) == pytest.approx(evaluations["results"].mean(axis=1).mean(), rel=1e-5)
    # best.yml is a valid entry for the hyperparameter file, holding the best trial's values
    with open(os.path.join(folder, "best.yml")) as handle:
        text = handle.read()
    assert text.startswith("# Tuned by `smc-zoo tune --algo sac")
    entry = yaml.safe_load(text)[ENV]
    assert entry["learning_rate"] == pytest.approx(float(best_row["learning_rate"]))
    assert entry["gradient_steps"] == entry["train_freq"] == int(best_row["train_freq"])
    resolve(RunSpec("sac", ENV, n_timesteps=100, hyperparams={k: v for k, v in entry.items() if k != "n_timesteps"}))
    assert "score" in out and "best.yml" in out

    # rerunning asks for 3 trials in all: only the missing one runs
    status, out, _ = run_cli(capsys, "tune", *TINY, "--n-trials", "3", "-f", str(tmp_path))
    assert status == 0 and "resuming" in out and "2 of 3 trials done" in out
    assert len(read_trials(folder)) == 3
    assert sorted(p for p in os.listdir(folder) if p.startswith("trial_")) == ["trial_0", "trial_1", "trial_2"]


def test_on_evaluation_returning_false_stops_the_run_early(tmp_path):
    seen = []

    def stop_at_the_second(timesteps, mean_return):  # checkpoints: 0 (untrained), 100, 200, ...
        seen.append((timesteps, mean_return))
        return len(seen) < 2

    record = train(RunSpec("sac", ENV, n_timesteps=400, eval_freq=100, eval_episodes=1), str(tmp_path), on_evaluation=stop_at_the_second)
    assert record["stopped_early"] and record["timesteps"] == 100 and len(seen) == 2
    evaluations = np.load(os.path.join(tmp_path, "sac", "SMC-ArmDynamics-v0_1", "evaluations.npz"))
    assert list(evaluations["checkpoints"]) == [0, 100]
    assert [s[1] for s in seen] == pytest.approx(evaluations["results"].mean(axis=1).tolist())


def test_every_search_space_gives_constructor_arguments_the_zoo_accepts():
    import optuna

    for algo in SEARCH_SPACES:
        env_id = "SMC/BallBalance-v0"
        trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
        base = {"policy_kwargs": {"ortho_init": False}} if algo in ("ppo", "a2c") else {}
        params = sample_hyperparams(algo, trial, base)
        if "policy_kwargs" in params and base:
            assert params["policy_kwargs"]["ortho_init"] is False  # sampled keys merge into the entry's policy_kwargs
        resolve(RunSpec(algo, env_id, n_timesteps=1000, hyperparams=params))
    assert learning_curve_score([1.0, 3.0]) == 2.0


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--algo", "nope", "--env", ENV], "no search space for algo 'nope'"),
        (["--algo", "sac", "--env", "SMC/Nope-v0"], "SMC/Nope-v0"),
        (["--algo", "sac", "--env", ENV, "--n-trials", "0"], "positive integer"),
        (["--algo", "sac", "--env", ENV, "--sampler", "grid"], "invalid choice: 'grid'"),
    ],
)
def test_bad_arguments_fail_at_once_naming_the_accepted_values(capsys, tmp_path, extra, message):
    status, _, err = run_cli(capsys, "tune", *extra, "-f", str(tmp_path))
    assert status == 2 and message in err
    assert not os.path.exists(os.path.join(tmp_path, "tune", "sac", "SMC-ArmDynamics-v0", "trial_0"))


def test_without_optuna_it_says_how_to_install_it(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)
    status, _, err = run_cli(capsys, "tune", *TINY, "--n-trials", "1", "-f", str(tmp_path))
    assert status == 2 and 'pip install -e ".[tune]"' in err
