"""The zoo end to end on tiny budgets: train, evaluate, compare, resume, crash handling, report numbers."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from zoo import cli, registry, report
from zoo.report import Run, analyse
from conftest import run_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = "SMC/ArmDynamics-v0"
ENV_DIR = "SMC-ArmDynamics-v0"
TINY = ["-n", "400", "--eval-freq", "100", "--eval-episodes", "2"]


def load_npz(path):
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


# ---- train / evaluate ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Two identical a2c trainings (ENV_1, ENV_2) in one log folder."""
    folder = tmp_path_factory.mktemp("train")
    for _ in range(2):
        assert cli.main(["train", "--algo", "a2c", "--env", ENV, "--seed", "3", "-f", str(folder)] + TINY) == 0
    return folder


def test_train_writes_the_rl_zoo_layout(trained):
    run_dir = trained / "a2c" / f"{ENV_DIR}_1"
    for name in ("evaluations.npz", "best_model.zip", f"{ENV_DIR}.zip", "0.monitor.csv", "3.monitor.csv", "run.json",
                 f"{ENV_DIR}/config.yml", f"{ENV_DIR}/args.yml", f"{ENV_DIR}/command.txt", f"{ENV_DIR}/vecnormalize.pkl"):
        assert (run_dir / name).exists(), name
    assert (trained / "a2c" / f"{ENV_DIR}_2").is_dir()  # rl-baselines3-zoo's run ids: N = last + 1
    evals = load_npz(run_dir / "evaluations.npz")
    assert evals["checkpoints"].tolist() == [0, 100, 200, 300, 400]
    assert evals["timesteps"].tolist() == [0, 100, 200, 300, 400]
    assert evals["episodes"].tolist() == [0, 0, 0, 0, 4]  # 4 envs, 100-step episodes
    for key in ("results", "ep_lengths", "successes", "task_errors"):
        assert evals[key].shape == (5, 2), key
    assert np.all(evals["ep_lengths"] == 100)
    assert np.all(np.diff(evals["wall_time"]) > 0)
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "finished" and record["timesteps"] == 400 and record["episodes"] == 4
    assert record["final"]["return_mean"] == pytest.approx(evals["results"][-1].mean())
    assert record["final"]["task_error_mean"] == pytest.approx(evals["task_errors"][-1].mean())
    assert "smc-zoo train --algo a2c" in (run_dir / ENV_DIR / "command.txt").read_text()


def test_same_seed_gives_the_same_numbers(trained):
    first = load_npz(trained / "a2c" / f"{ENV_DIR}_1" / "evaluations.npz")
    second = load_npz(trained / "a2c" / f"{ENV_DIR}_2" / "evaluations.npz")
    for key in ("results", "successes", "task_errors", "episodes", "timesteps"):
        np.testing.assert_array_equal(first[key], second[key])


def test_evaluate_reports_return_success_and_task_error(trained, capsys):
    status, out, _ = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(trained), "-n", "3", "--exp-id", "1")
    assert status == 0
    assert f"{ENV_DIR}_1" in out and "return" in out and "success rate" in out and "task error" in out
    returns = float(re.search(r"return\s+(-?[\d.]+)", out).group(1))
    again = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(trained), "-n", "3", "--exp-id", "1")[1]
    assert float(re.search(r"return\s+(-?[\d.]+)", again).group(1)) == returns  # seeded
    status, out, _ = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(trained), "--load-best", "-n", "1")
    assert status == 0 and f"{ENV_DIR}_2/best_model.zip" in out  # exp-id 0: the latest run


def test_gp_mpc_trains_saves_and_evaluates_through_the_zoo(tmp_path, capsys):
    """GP-MPC's registry entry (no policy argument, single env, .npz save) on a budget that stays in its babbling phase."""
    ok, reason = registry.get("gp_mpc").availability()
    if not ok:
        pytest.skip(f"gp_mpc unavailable: {reason}")
    status, out, err = run_cli(capsys, "train", "--algo", "gp_mpc", "--env", ENV, "-n", "150", "--eval-freq", "50", "--eval-episodes", "1",
                               "-f", str(tmp_path), "--hyperparams", "exploration_episodes:5")
    assert status == 0, err
    run_dir = tmp_path / "gp_mpc" / f"{ENV_DIR}_1"
    assert (run_dir / f"{ENV_DIR}.npz").exists() and (run_dir / "best_model.npz").exists()
    evals = load_npz(run_dir / "evaluations.npz")
    assert evals["checkpoints"].tolist() == [0, 50, 100, 150] and evals["episodes"].tolist() == [0, 0, 1, 1]
    status, out, err = run_cli(capsys, "evaluate", "--algo", "gp_mpc", "--env", ENV, "-f", str(tmp_path), "-n", "1")
    assert status == 0, err
    assert f"{ENV_DIR}.npz" in out


# ---- compare, report, resume ------------------------------------------------------------------

COMPARE = ["compare", "--algos", "a2c", "ppo", "--envs", ENV, "--seeds", "2"] + TINY + ["--no-progress"]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    argv = [a for a in COMPARE if a != "--no-progress"]  # bars over runs and, in each worker, over steps
    assert cli.main(argv + ["-f", str(folder), "--n-jobs", "2"]) == 0
    return folder


def run_dirs(folder):
    return {(algo, seed): folder / algo / f"{ENV_DIR}_seed{seed}" for algo in ("a2c", "ppo") for seed in (0, 1)}


def test_compare_runs_every_algorithm_and_seed_at_the_same_checkpoints(compared):
    for (algo, seed), path in run_dirs(compared).items():
        record = json.loads((path / "run.json").read_text())
        assert record["status"] == "finished" and record["seed"] == seed and record["algo"] == algo
        assert load_npz(path / "evaluations.npz")["checkpoints"].tolist() == [0, 100, 200, 300, 400]
    assert (compared / "report.md").exists() and (compared / "report.json").exists()
    for png in (f"{ENV_DIR}_curves.png", "final_iqm.png"):
        assert (compared / "plots" / png).stat().st_size > 10_000


def test_report_numbers_match_the_runs_evaluations(compared):
    text = (compared / "report.md").read_text()
    result = json.loads((compared / "report.json").read_text())
    env = result["envs"][ENV]
    assert env["algos"] == ["a2c", "ppo"]
    for algo in ("a2c", "ppo"):
        evals = [load_npz(run_dirs(compared)[(algo, seed)] / "evaluations.npz") for seed in (0, 1)]
        per_seed_curves = np.array([e["results"].mean(axis=1) for e in evals])
        info = env["per_algo"][algo]
        np.testing.assert_allclose(info["curves"]["return_vs_steps"]["mean"], per_seed_curves.mean(axis=0))
        np.testing.assert_allclose(info["curves"]["success_vs_steps"]["mean"], np.mean([e["successes"].mean(axis=1) for e in evals], axis=0))
        final = per_seed_curves[:, -1]
        assert info["final"]["return_mean"] == pytest.approx(final.mean())
        assert info["final"]["return_iqm"][0] == pytest.approx(final.mean())  # IQM of 2 values is their mean
        low, high = info["final"]["return_iqm"][1:]
        assert final.min() - 1e-9 <= low <= high <= final.max() + 1e-9
        error = np.mean([e["task_errors"][-1].mean() for e in evals])
        final_section = text.split("### Final performance")[1]
        row = next(line for line in final_section.splitlines() if line.startswith(f"| {algo} | 400 |"))
        assert f"| {final.mean():.2f} |" in row and f"{error:.3f}" in row
        assert "| 200 | " in text and f"{per_seed_curves.mean(axis=0)[2]:.2f} [" in text  # the learning-curve table
    assert "![learning curves of SMC/ArmDynamics-v0](plots/SMC-ArmDynamics-v0_curves.png)" in text
    assert "a2c/SMC-ArmDynamics-v0_seed0" in text and "wall time (s)" in text


def test_report_and_plot_rebuild_the_same_report(compared, capsys):
    before = (compared / "report.md").read_text()
    status, out, _ = run_cli(capsys, "report", "-f", str(compared), "--algos", "a2c", "ppo")
    assert status == 0 and "report.md" in out
    assert (compared / "report.md").read_text() == before  # seeded bootstrap: identical
    os.remove(compared / "plots" / "final_iqm.png")
    status, out, _ = run_cli(capsys, "plot", "-f", str(compared))
    assert status == 0 and (compared / "plots" / "final_iqm.png").exists()


def test_rerunning_compare_skips_finished_runs_and_redoes_missing_or_failed_ones(compared, capsys):
    dirs = run_dirs(compared)
    stamps = {key: os.path.getmtime(path / "run.json") for key, path in dirs.items()}
    status, out, err = run_cli(capsys, *COMPARE, "-f", str(compared))
    assert status == 0 and "skipping 4 finished run(s)" in out + err
    assert {key: os.path.getmtime(path / "run.json") for key, path in dirs.items()} == stamps

    os.remove(dirs[("ppo", 1)] / "run.json")  # killed half-way: no run.json
    record = json.loads((dirs[("a2c", 0)] / "run.json").read_text())
    (dirs[("a2c", 0)] / "run.json").write_text(json.dumps({**record, "status": "failed", "error": "RuntimeError: boom"}))
    time.sleep(0.01)
    status, out, err = run_cli(capsys, *COMPARE, "-f", str(compared))
    assert status == 0 and "skipping 2 finished run(s)" in out + err
    assert os.path.getmtime(dirs[("a2c", 1)] / "run.json") == stamps[("a2c", 1)]
    assert os.path.getmtime(dirs[("ppo", 0)] / "run.json") == stamps[("ppo", 0)]
    redone = json.loads((dirs[("a2c", 0)] / "run.json").read_text())
    assert redone["status"] == "finished"
    # redone with the same seed: the same numbers as the report built before
    before = json.loads((compared / "report.json").read_text())["envs"][ENV]["per_algo"]["a2c"]["curves"]["return_vs_steps"]["per_seed"][0]
    np.testing.assert_allclose(load_npz(dirs[("a2c", 0)] / "evaluations.npz")["results"].mean(axis=1), before)
    assert redone["final"]["return_mean"] == pytest.approx(record["final"]["return_mean"])


def test_compare_refuses_to_mix_runs_made_with_other_settings(compared, capsys):
    argv = [a if a != "400" else "300" for a in COMPARE]
    status, _, err = run_cli(capsys, *argv, "-f", str(compared))
    assert status == 2 and "other settings" in err and "--overwrite" in err


class Crashing(__import__("stable_baselines3").A2C):
    """A2C that crashes after 50 steps."""

    def learn(self, total_timesteps, callback=None, **kwargs):
        from stable_baselines3.common.callbacks import BaseCallback

        class Crash(BaseCallback):
            def _on_step(self):
                if self.num_timesteps >= 50:
                    raise RuntimeError("simulated crash at 50 steps")
                return True

        from stable_baselines3.common.callbacks import CallbackList

        return super().learn(total_timesteps, callback=CallbackList([callback, Crash()]), **kwargs)


def test_a_crashing_run_is_recorded_in_the_report_and_the_others_go_on(tmp_path, capsys):
    a2c_file = os.path.join(registry.HYPERPARAMS_DIR, "a2c.yml")
    registry.register(registry.AlgoSpec(name="crashing", target=Crashing, hyperparams_file=a2c_file))
    try:
        status, out, err = run_cli(capsys, "compare", "--algos", "crashing", "a2c", "--envs", ENV, "--seeds", "1", "-n", "200",
                                   "--eval-freq", "100", "--eval-episodes", "1", "-f", str(tmp_path), "--no-progress")
    finally:
        registry.unregister("crashing")
    assert status == 1
    assert "1 failed" in out
    record = json.loads((tmp_path / "crashing" / f"{ENV_DIR}_seed0" / "run.json").read_text())
    assert record["status"] == "failed" and "simulated crash at 50 steps" in record["error"]
    assert "simulated crash" in (tmp_path / "crashing" / f"{ENV_DIR}_seed0" / "error.txt").read_text()
    assert json.loads((tmp_path / "a2c" / f"{ENV_DIR}_seed0" / "run.json").read_text())["status"] == "finished"
    text = (tmp_path / "report.md").read_text()
    assert "## Failed runs" in text and "RuntimeError: simulated crash at 50 steps" in text
    assert "crashing/SMC-ArmDynamics-v0_seed0/error.txt" in text


def test_killing_compare_midway_loses_nothing_that_finished(tmp_path, capsys):
    argv = ["compare", "--algos", "a2c", "sac", "--envs", ENV, "--seeds", "1", "-n", "300", "--eval-freq", "100",
            "--eval-episodes", "1", "-f", str(tmp_path), "--no-progress"]
    process = subprocess.Popen([sys.executable, "-m", "zoo"] + argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    first = tmp_path / "a2c" / f"{ENV_DIR}_seed0" / "run.json"
    second = tmp_path / "sac" / f"{ENV_DIR}_seed0"
    try:
        deadline = time.time() + 120
        while not first.exists() and time.time() < deadline and process.poll() is None:
            time.sleep(0.05)
        assert first.exists(), "the first run did not finish"
        os.kill(process.pid, signal.SIGKILL)
    finally:
        process.wait(timeout=30)
    assert not (second / "run.json").exists(), "the second run finished before the kill"
    stamp = os.path.getmtime(first)
    status, out, err = run_cli(capsys, *argv)
    assert status == 0 and "skipping 1 finished run(s)" in out + err
    assert os.path.getmtime(first) == stamp
    assert json.loads((second / "run.json").read_text())["status"] == "finished"
    assert "| sac | 300 |" in (tmp_path / "report.md").read_text()


# ---- the report's analysis on made-up runs -----------------------------------------------------


def fake_run(algo, seed, success, baseline=True, episodes=None):
    checkpoints = np.arange(0, 100 * len(success), 100)
    success = np.asarray(success, dtype=float)
    evals = {"checkpoints": checkpoints, "timesteps": checkpoints, "episodes": np.asarray(episodes if episodes is not None else checkpoints // 10),
             "results": np.repeat((10 * success)[:, None], 2, axis=1), "successes": np.repeat(success[:, None], 2, axis=1),
             "task_errors": np.repeat((1 - success)[:, None], 2, axis=1), "ep_lengths": np.full((len(success), 2), 10)}
    record = {"status": "finished", "algo": algo, "env": "E-v0", "seed": seed, "baseline": baseline, "timesteps": int(checkpoints[-1])}
    return Run(f"/runs/{algo}/{seed}", record, evals)


def test_steps_to_threshold_ratios_and_censoring():
    runs = [
        fake_run("agent", 0, [0, 0.9, 1, 1, 1], baseline=False), fake_run("agent", 1, [0, 0.5, 0.8, 1, 1], baseline=False),
        fake_run("fast", 0, [0, 0, 0, 0.8, 1]), fake_run("fast", 1, [0, 0, 0.6, 0.9, 1]),
        fake_run("slow", 0, [0, 0, 0, 0, 0.9]), fake_run("slow", 1, [0, 0, 0, 0, 0.1]),
        fake_run("never", 0, [0, 0, 0, 0, 0], baseline=False), fake_run("never", 1, [0, 0, 0, 0, 0], baseline=False),
    ]
    result = analyse(runs, threshold=0.8, reps=200)
    env = result["envs"]["E-v0"]
    assert env["best_baseline"] == "fast"
    agent, fast, slow, never = (env["per_algo"][a]["to_threshold"] for a in ("agent", "fast", "slow", "never"))
    assert agent["per_seed_steps"] == [100, 200] and agent["steps"] == 150 and not agent["censored"]
    assert fast["steps"] == 300 and fast["episodes"] == 30
    assert slow["per_seed_steps"] == [400, 400] and slow["reached"] == 1 and slow["censored"]
    assert never["reached"] == 0
    ratio = env["per_algo"]["agent"]["vs_best_baseline"]["steps_ratio"]
    assert ratio == {"value": pytest.approx(0.5), "bound": "exact"}
    assert env["per_algo"]["never"]["vs_best_baseline"]["steps_ratio"]["bound"] == "greater"
    assert env["per_algo"]["agent"]["vs_best_baseline"]["poi_return"][0] == 0.5  # both end at success 1
    to_return = {a: env["per_algo"][a]["to_baseline_return"] for a in ("agent", "fast", "never")}
    assert to_return["fast"]["target"] == 10 and to_return["fast"]["steps"] == 400  # fast's final mean return is 10 (success 1)
    assert to_return["agent"]["steps"] == 300 and to_return["agent"]["steps_ratio"] == pytest.approx(0.75)
    assert to_return["never"]["steps"] is None and to_return["never"]["steps_ratio"] is None
    text = report.markdown(result, "/runs", {})
    assert "| agent | 300 | 30 | 0.75 | 0.75 |" in text and "| never | > 400 | - | - | - |" in text
    assert "| agent | 150 | 15 | 2/2 | 0.50 | 0.50 |" in text
    assert "| slow | >= 400 | >= 40 | 1/2 | > 1.33 | > 1.33 |" in text
    assert "| never | > 400 | > 40 | 0/2 | > 1.33 | > 1.33 |" in text


def test_episode_axis_interpolates_when_seeds_differ():
    runs = [fake_run("a", 0, [0, 0.5, 1], episodes=[0, 5, 10]), fake_run("a", 1, [0, 1, 1], episodes=[0, 10, 20])]
    curve = analyse(runs, reps=100)["envs"]["E-v0"]["per_algo"]["a"]["curves"]["success_vs_episodes"]
    assert curve["x"] == [0, 5, 10]
    np.testing.assert_allclose(curve["mean"], [0, (0.5 + 0.5) / 2, (1 + 1) / 2])
