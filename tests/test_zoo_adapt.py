"""`smc-zoo adapt` (train nominal, then on under a perturbation) and safety counts in the compare report, on tiny budgets."""

import csv
import json

import gymnasium as gym
import numpy as np
import pytest

from conftest import run_cli
from zoo import registry
from zoo.adapt import PerturbAfterEpisodes, PerturbationSchedule, read_episodes

ENV = "SMC/ArmDynamics-v0"
ENV_DIR = "SMC-ArmDynamics-v0"
TINY = ["--env", ENV, "--perturbation", "payload_mass:0.5", "--nominal-episodes", "2", "--perturbed-episodes", "2"]


def test_perturbation_starts_with_the_first_episode_after_the_change():
    schedule = PerturbationSchedule(after_episodes=1, options={"payload_mass": 0.5})
    env = PerturbAfterEpisodes(gym.make(ENV, max_episode_steps=3), schedule)
    seen = []
    for episode in range(3):
        _, info = env.reset(seed=episode)
        flags = [(info["adapt_perturbed"], info["perturbation_active"])]
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            flags.append((info["adapt_perturbed"], info["perturbation_active"]))
            done = terminated or truncated
        seen.append(set(flags))
    env.close()
    assert seen == [{(False, False)}, {(True, True)}, {(True, True)}] and schedule.finished == 3


@pytest.fixture(scope="module")
def gp_mpc_adapted(tmp_path_factory):
    ok, reason = registry.get("gp_mpc").availability()
    if not ok:
        pytest.skip(f"gp_mpc unavailable: {reason}")
    folder = tmp_path_factory.mktemp("adapt")
    from zoo import cli

    assert cli.main(["adapt", "--algo", "gp_mpc", *TINY, "--seeds", "1", "-f", str(folder)]) == 0
    return folder


def test_adapt_trains_one_agent_nominal_then_perturbed_and_writes_the_report(gp_mpc_adapted):
    run_dir = gp_mpc_adapted / "adapt" / "gp_mpc" / f"{ENV_DIR}_seed0"
    rows = read_episodes(run_dir / "episodes.csv")
    assert [row["episode"] for row in rows] == [1, 2, 3, 4]
    assert [row["timesteps"] for row in rows] == [100, 200, 300, 400]  # one learn call: the step count runs on across the change
    assert [row["perturbed"] for row in rows] == [0, 0, 1, 1]
    assert [row["perturbation_active"] for row in rows] == [0, 0, 1, 1]  # the env's own word: the payload was on
    assert all(np.isfinite(row["task_error"]) and row["is_success"] in (0, 1) for row in rows)
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "finished" and record["kind"] == "adapt" and record["timesteps"] == 400
    summary = record["summary"]
    assert summary["nominal_episodes"] == 2 and summary["perturbed_episodes"] == 2 and summary["first_perturbed_episode"] == 3
    # the rule columns add up to the rule counts the saved agent keeps (babbling transitions are not counted by either)
    with np.load(run_dir / f"{ENV_DIR}.npz", allow_pickle=False) as archive:
        total_rules = json.loads(str(archive["meta"]))["total_rules"]
    assert set(total_rules) == {"add", "replace", "adapt", "forget"}
    for rule, total in total_rules.items():
        assert sum(row[f"rule_{rule}"] for row in rows) == total, rule
        assert summary[f"rule_{rule}"]["nominal"] + summary[f"rule_{rule}"]["perturbed"] == total
    successes = [i for i, row in enumerate(rows[2:]) if row["is_success"]]
    expected = None if not successes else {"perturbed_episode": successes[0] + 1, "episode": successes[0] + 3}
    assert summary["first_success_after_change"] == expected
    monitor = list(csv.reader(open(run_dir / "0.monitor.csv")))[1:]
    assert monitor[0][-1] == "perturbation_active" and [r[-1] for r in monitor[1:]] == ["False", "False", "True", "True"]
    report = (gp_mpc_adapted / "adapt" / "report.md").read_text()
    png = gp_mpc_adapted / "adapt" / "plots" / f"{ENV_DIR}_payload_mass-0.5_after2.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"](plots/{png.name})" in report and "payload_mass 0.5 after 2 nominal episodes" in report
    assert "adapt-rule firings nominal / perturbed" in report
    assert f"| {summary['rule_adapt']['nominal']} / {summary['rule_adapt']['perturbed']} |" in report
    assert "smc-zoo adapt --algo gp_mpc" in (run_dir / ENV_DIR / "command.txt").read_text()


def test_rerunning_adapt_keeps_finished_runs_and_refuses_other_settings(gp_mpc_adapted, capsys):
    run_dir = gp_mpc_adapted / "adapt" / "gp_mpc" / f"{ENV_DIR}_seed0"
    before = (run_dir / "run.json").read_text()
    status, out, _ = run_cli(capsys, "adapt", "--algo", "gp_mpc", *TINY, "--seeds", "1", "-f", str(gp_mpc_adapted))
    assert status == 0 and "kept from an earlier run" in out and (run_dir / "run.json").read_text() == before
    other = [a if a != "payload_mass:0.5" else "payload_mass:1.0" for a in TINY]
    status, _, err = run_cli(capsys, "adapt", "--algo", "gp_mpc", *other, "--seeds", "1", "-f", str(gp_mpc_adapted))
    assert status == 2 and "finished runs made with other settings" in err and "--overwrite" in err


def test_adapt_runs_sb3_algorithms_over_seeds_with_a_band(tmp_path, capsys):
    argv = ["adapt", "--algo", "a2c", *TINY, "--seeds", "2", "-f", str(tmp_path)]
    status, _, err = run_cli(capsys, *argv)
    assert status == 2 and "n_envs 4" in err and "--hyperparams n_envs:1" in err and not (tmp_path / "adapt").exists()
    status, out, err = run_cli(capsys, *argv, "--hyperparams", "n_envs:1")
    assert status == 0, err
    for seed in (0, 1):
        rows = read_episodes(tmp_path / "adapt" / "a2c" / f"{ENV_DIR}_seed{seed}" / "episodes.csv")
        assert [row["perturbation_active"] for row in rows] == [0, 0, 1, 1]
    curve = json.loads((tmp_path / "adapt" / "report.json").read_text())["experiments"][0]["curves"]["a2c"]
    assert curve["seeds"] == [0, 1] and curve["episodes"] == [1, 2, 3, 4]
    assert all(lo <= mean <= hi for lo, mean, hi in zip(curve["return"]["min"], curve["return"]["mean"], curve["return"]["max"]))
    assert curve["return"]["min"] != curve["return"]["max"]  # two seeds, two different runs
    assert "adapt-rule" not in (tmp_path / "adapt" / "report.md").read_text()  # a2c keeps no data rules: no column


@pytest.mark.parametrize("perturbation, expected", [
    (["payload_mas:0.5"], ["'payload_mas' is not a perturbation of SMC/ArmDynamics-v0", "accepted: damping_scale, locked_joint, motor_gain, payload_mass"]),
    (["target:[0, 0, 0]"], ["'target' is not a perturbation"]),
    (["payload_mass:heavy"], ["refuses it", "finite number"]),
    (["payload_mass"], ["--perturbation: malformed item"]),
])
def test_bad_perturbations_exit_2_before_any_run_folder(tmp_path, capsys, perturbation, expected):
    status, _, err = run_cli(capsys, "adapt", "--algo", "sac", "--env", ENV, "--perturbation", *perturbation, "--nominal-episodes", "1",
                             "--perturbed-episodes", "1", "-f", str(tmp_path))
    assert status == 2 and "smc-zoo adapt: error:" in err
    for text in expected:
        assert text in err
    assert not (tmp_path / "adapt").exists()


def test_compare_reports_safety_interventions_over_training_when_the_env_counts_them(tmp_path, capsys):
    status, _, err = run_cli(capsys, "compare", "--algos", "a2c", "--envs", "SMC/BallBalance-v0", "--seeds", "2", "-n", "300",
                             "--eval-freq", "300", "--eval-episodes", "1", "--hyperparams", "n_envs:1", "-f", str(tmp_path), "--no-progress")
    assert status == 0, err
    totals = []
    for seed in (0, 1):
        with open(tmp_path / "a2c" / f"SMC-BallBalance-v0_seed{seed}" / "0.monitor.csv") as handle:
            handle.readline()
            totals.append(sum(int(row["safety_interventions"]) for row in csv.DictReader(handle)))
    assert min(totals) > 0  # an untrained policy on the plank trips the safety layer
    result = json.loads((tmp_path / "report.json").read_text())
    safety = result["envs"]["SMC/BallBalance-v0"]["per_algo"]["a2c"]["safety_interventions"]
    assert safety["per_seed"] == totals and safety["mean"][0] == pytest.approx(np.mean(totals))
    assert safety["mean"][1] <= safety["mean"][0] <= safety["mean"][2]
    text = (tmp_path / "report.md").read_text()
    final = text.split("### Final performance")[1].split("<details>")[0]
    assert "safety interventions in training |" in final
    assert f" {np.mean(totals):.1f} [{safety['mean'][1]:.1f}, {safety['mean'][2]:.1f}] |" in final
    runs = text.split("### Runs")[1]
    assert f"| {totals[0]} | [a2c/SMC-BallBalance-v0_seed0]" in runs


def test_the_report_has_no_safety_column_for_envs_without_safety_counts(tmp_path, capsys):
    status, _, err = run_cli(capsys, "compare", "--algos", "a2c", "--envs", ENV, "--seeds", "1", "-n", "100", "--eval-freq", "100",
                             "--eval-episodes", "1", "--hyperparams", "n_envs:1", "-f", str(tmp_path), "--no-progress")
    assert status == 0, err
    assert "safety interventions" not in (tmp_path / "report.md").read_text()
    assert json.loads((tmp_path / "report.json").read_text())["envs"][ENV]["per_algo"]["a2c"]["safety_interventions"] is None


def test_a_crashing_adapt_run_is_recorded_its_env_closed_and_the_exit_status_is_1(tmp_path, capsys, monkeypatch):
    import os

    import zoo.adapt

    def failing_make(env, seed=None, verbose=0, **hyperparams):
        raise RuntimeError("model factory failed")

    closed = []
    real_make = zoo.adapt.make_train_env

    def spying_make(*args, **kwargs):
        env, counters = real_make(*args, **kwargs)
        original = env.close
        env.close = lambda: (closed.append(True), original())
        return env, counters

    monkeypatch.setattr(zoo.adapt, "make_train_env", spying_make)
    registry.register(registry.AlgoSpec(name="failing", target="stable_baselines3:SAC", make=failing_make,
                                        hyperparams_file=os.path.join(registry.HYPERPARAMS_DIR, "sac.yml")))
    try:
        status, out, _ = run_cli(capsys, "adapt", "--algo", "failing", *TINY, "--seeds", "1", "-f", str(tmp_path))
    finally:
        registry.unregister("failing")
    run_dir = tmp_path / "adapt" / "failing" / f"{ENV_DIR}_seed0"
    assert status == 1 and "seed 0: failed (RuntimeError: model factory failed" in out and closed == [True]
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "failed" and "model factory failed" in record["error"]
    assert "Traceback" in (run_dir / "error.txt").read_text()
