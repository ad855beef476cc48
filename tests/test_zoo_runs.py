"""The zoo end to end on tiny budgets: train, evaluate, compare, resume, crash handling, report numbers."""

import json
import os
import re
import shutil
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
    status, out, _ = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(trained), "--episodes", "3", "--exp-id", "1")
    assert status == 0
    assert f"{ENV_DIR}_1" in out and "return" in out and "success rate" in out and "task error" in out
    returns = float(re.search(r"return\s+(-?[\d.]+)", out).group(1))
    again = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(trained), "-n", "300", "--exp-id", "1")[1]
    assert "3 episodes, 300 steps" in again  # -n counts steps, as rl-baselines3-zoo's enjoy: 300 steps = 3 episodes of 100
    assert float(re.search(r"return\s+(-?[\d.]+)", again).group(1)) == returns  # seeded
    status, out, _ = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(trained), "--load-best", "--episodes", "1")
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
    status, out, err = run_cli(capsys, "evaluate", "--algo", "gp_mpc", "--env", ENV, "-f", str(tmp_path), "--episodes", "1")
    assert status == 0, err
    assert f"{ENV_DIR}.npz" in out


def test_dppt_trains_on_a_bandit_saves_and_evaluates_through_the_zoo(tmp_path, capsys):
    """DPPT's registry entry (single bandit env, .pt save; tiny pretraining): train records run.json, evaluate loads it."""
    status, out, err = run_cli(capsys, "train", "--algo", "dppt", "--env", "SMC/ThrowBandit-v0", "-n", "20", "--eval-freq", "10",
                               "--eval-episodes", "2", "-f", str(tmp_path), "--hyperparams", "n_trajectories:60", "n_labeled:40",
                               "vae_epochs:3", "perception_epochs:1", "vae_hidden:[32, 16]", "perception_channels:[8, 8, 4]", "num_points:4",
                               f"data_dir:{tmp_path / 'data'}")
    assert status == 0, err
    run_dir = tmp_path / "dppt" / "SMC-ThrowBandit-v0_1"
    run = json.loads((run_dir / "run.json").read_text())
    assert (run_dir / "SMC-ThrowBandit-v0.pt").exists() and run["final"]["timesteps"] == 20 and run["final"]["success_rate"] is not None
    status, out, err = run_cli(capsys, "evaluate", "--algo", "dppt", "--env", "SMC/ThrowBandit-v0", "-f", str(tmp_path), "--episodes", "2")
    assert status == 0, err


def test_em_grl_trains_on_the_training_mugs_and_evaluates_on_the_unseen_ones(tmp_path, capsys):
    """EM guided RL's registry entry on PourBandit (tiny pretraining): train records run.json; evaluate takes --env-kwargs mugs:test."""
    status, out, err = run_cli(capsys, "train", "--algo", "em_grl", "--env", "SMC/PourBandit-v0", "--env-kwargs", "mugs:train", "n_particles:8", "-n", "10",
                               "--eval-freq", "10", "--eval-episodes", "2", "-f", str(tmp_path), "--hyperparams", "n_trajectories:10",
                               "n_labeled:10", "vae_epochs:3", "perception_epochs:1", "vae_hidden:[32, 16]", "perception_channels:[8, 8, 4]",
                               "num_points:4", "batch_trials:5", "e_steps:5", "m_steps:2", "reward_steps:5", f"data_dir:{tmp_path / 'data'}")
    assert status == 0, err
    run_dir = tmp_path / "em_grl" / "SMC-PourBandit-v0_1"
    run = json.loads((run_dir / "run.json").read_text())
    assert (run_dir / "SMC-PourBandit-v0.pt").exists() and run["final"]["timesteps"] == 10 and run["final"]["success_rate"] is not None
    status, out, err = run_cli(capsys, "evaluate", "--algo", "em_grl", "--env", "SMC/PourBandit-v0", "-f", str(tmp_path), "--episodes", "2",
                               "--env-kwargs", "mugs:test")
    assert status == 0, err
    assert "env kwargs {" in out and "'mugs': 'test'" in out
    status, out, err = run_cli(capsys, "evaluate", "--algo", "em_grl", "--env", "SMC/PourBandit-v0", "-f", str(tmp_path), "--episodes", "1",
                               "--env-kwargs", "mugs:unseen")
    assert status == 2 and "mugs='unseen' is not accepted" in err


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


def copy_of(folder, tmp_path):
    """A copy of a shared fixture's folder (mtimes kept) for a test that changes it: the fixture stays as it was, pass or fail."""
    return shutil.copytree(folder, tmp_path / folder.name)


def test_report_and_plot_rebuild_the_same_report(compared, capsys, tmp_path):
    original, compared = compared, copy_of(compared, tmp_path)
    before = (original / "report.md").read_text().replace(str(original), str(compared))  # the report names its folder
    status, out, _ = run_cli(capsys, "report", "-f", str(compared), "--algos", "a2c", "ppo")
    assert status == 0 and "report.md" in out
    assert (compared / "report.md").read_text() == before  # seeded bootstrap: identical
    os.remove(compared / "plots" / "final_iqm.png")
    status, out, _ = run_cli(capsys, "plot", "-f", str(compared))
    assert status == 0 and (compared / "plots" / "final_iqm.png").exists()


def test_rerunning_compare_skips_finished_runs_and_redoes_missing_or_failed_ones(compared, capsys, tmp_path):
    compared = copy_of(compared, tmp_path)
    dirs = run_dirs(compared)
    stamps = {key: os.path.getmtime(path / "run.json") for key, path in dirs.items()}
    status, out, err = run_cli(capsys, *COMPARE, "-f", str(compared))
    assert status == 0 and "skipping 4 finished runs" in out + err
    assert {key: os.path.getmtime(path / "run.json") for key, path in dirs.items()} == stamps

    os.remove(dirs[("ppo", 1)] / "run.json")  # killed half-way: no run.json
    record = json.loads((dirs[("a2c", 0)] / "run.json").read_text())
    (dirs[("a2c", 0)] / "run.json").write_text(json.dumps({**record, "status": "failed", "error": "RuntimeError: boom"}))
    time.sleep(0.01)
    status, out, err = run_cli(capsys, *COMPARE, "-f", str(compared))
    assert status == 0 and "skipping 2 finished runs" in out + err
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
    assert status == 0 and "skipping 1 finished run" in out + err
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


# ---- evaluation seeds, evaluation off, picking runs, videos, perturbations ---------------------------


def test_eval_seed_offset_gives_fresh_evaluation_seeds_recorded_in_the_run(tmp_path, capsys):
    argv = ["train", "--algo", "a2c", "--env", ENV, "--seed", "3", "-n", "100", "--eval-freq", "100", "--eval-episodes", "2",
            "-f", str(tmp_path)]
    assert run_cli(capsys, *argv)[0] == 0
    status, out, err = run_cli(capsys, *argv, "--eval-seed-offset", "20000")
    assert status == 0, err
    assert "seeds from 20003" in out
    default, fresh = (json.loads((tmp_path / "a2c" / f"{ENV_DIR}_{n}" / "run.json").read_text()) for n in (1, 2))
    assert default["eval_seed_offset"] == 10_000 and default["run"]["eval_seed_offset"] == 10_000
    assert fresh["eval_seed_offset"] == 20_000 and fresh["run"]["eval_seed_offset"] == 20_000 and default["run"] != fresh["run"]
    assert "--eval-seed-offset 20000" in (tmp_path / "a2c" / f"{ENV_DIR}_2" / ENV_DIR / "command.txt").read_text()
    first, second = (load_npz(tmp_path / "a2c" / f"{ENV_DIR}_{n}" / "evaluations.npz") for n in (1, 2))
    assert not np.array_equal(first["task_errors"][0], second["task_errors"][0])  # the same untrained policy, other episodes
    plan = __import__("zoo.compare", fromlist=["plan"]).plan
    runs = plan(["a2c"], [ENV], [0], 100, 50, 1, eval_seed_offset=20_000)
    assert runs[0].key()["eval_seed_offset"] == 20_000 and runs[0].key() != plan(["a2c"], [ENV], [0], 100, 50, 1)[0].key()


def test_eval_freq_minus_one_trains_without_evaluating(tmp_path, capsys):
    status, out, err = run_cli(capsys, "train", "--algo", "a2c", "--env", ENV, "-n", "200", "--eval-freq", "-1", "-f", str(tmp_path), "-P")
    assert status == 0, err
    assert "no evaluation (--eval-freq -1)" in out and "not evaluated" in out and "evaluating" not in err
    run_dir = tmp_path / "a2c" / f"{ENV_DIR}_1"
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "finished" and record["final"] is None and record["eval_time_s"] == 0 and record["timesteps"] == 200
    assert not (run_dir / "evaluations.npz").exists() and not (run_dir / "best_model.zip").exists()
    status, out, _ = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(tmp_path), "--episodes", "1")
    assert status == 0 and "return" in out


def test_evaluate_skips_failed_runs_and_says_which_it_picked(trained, capsys, tmp_path):
    folder = copy_of(trained, tmp_path)
    failed = folder / "a2c" / f"{ENV_DIR}_3"
    failed.mkdir()
    (failed / "run.json").write_text(json.dumps({"status": "failed", "algo": "a2c", "env": ENV, "error": "RuntimeError: boom"}))
    (folder / "a2c" / f"{ENV_DIR}_4").mkdir()  # killed before it wrote run.json
    status, out, err = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(folder), "--episodes", "1")
    assert status == 0, err
    assert f"the latest run, {ENV_DIR}_4, has no run.json" in out and f"using {ENV_DIR}_2, the latest finished run" in out
    assert f"{ENV_DIR}_2/{ENV_DIR}.zip" in out
    status, _, err = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(folder), "--exp-id", "3")
    assert status == 2 and "failed (RuntimeError: boom" in err and "error.txt" in err
    for n in (1, 2):
        os.remove(folder / "a2c" / f"{ENV_DIR}_{n}" / "run.json")
    status, _, err = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(folder))
    assert status == 2 and "no finished run of a2c" in err and f"{ENV_DIR}_4" in err


def test_evaluate_records_a_video_next_to_the_run(trained, capsys, tmp_path):
    folder = copy_of(trained, tmp_path)
    status, out, err = run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(folder), "--exp-id", "1", "--episodes", "1",
                               "--video", "1")
    assert status == 0, err
    path = re.search(r"video: (\S+)", out).group(1)
    assert path.startswith(str(folder / "a2c" / f"{ENV_DIR}_1" / "videos")) and "100 frames" in out  # one 100-step episode
    if path.endswith(".gif"):
        from PIL import Image

        with Image.open(path) as image:
            assert image.n_frames == 100 and image.size == (320, 240)
            frames = []
            for index in (0, 60):
                image.seek(index)
                frames.append(np.asarray(image.convert("RGB")))
    else:
        import imageio

        frames = imageio.mimread(path)
        assert len(frames) == 100
        frames = [frames[0], frames[60]]
    assert frames[0].std() > 1 and not np.array_equal(frames[0], frames[1])  # a rendered scene that moves


def test_a_run_under_a_perturbation_from_the_command_line(tmp_path, capsys):
    argv = ["train", "--algo", "a2c", "--env", ENV, "-n", "100", "--eval-freq", "100", "--eval-episodes", "1", "-f", str(tmp_path)]
    assert run_cli(capsys, *argv)[0] == 0
    assert run_cli(capsys, *argv, "--reset-options", "payload_mass:2.0")[0] == 0
    nominal, heavy = (tmp_path / "a2c" / f"{ENV_DIR}_{n}" for n in (1, 2))
    import yaml

    assert yaml.safe_load((heavy / ENV_DIR / "config.yml").read_text())["reset_options"] == {"payload_mass": 2.0}
    assert "--reset-options payload_mass:2.0" in (heavy / ENV_DIR / "command.txt").read_text()
    # training and evaluation ran on the perturbed arm: the same untrained policy ends elsewhere at step 0
    assert not np.array_equal(load_npz(nominal / "evaluations.npz")["task_errors"][0], load_npz(heavy / "evaluations.npz")["task_errors"][0])
    # evaluate uses the run's own reset options, and --reset-options lays others over them
    outs = [run_cli(capsys, "evaluate", "--algo", "a2c", "--env", ENV, "-f", str(tmp_path), "--exp-id", "1", "--episodes", "1", *extra)[1]
            for extra in ([], ["--reset-options", "payload_mass:2.0"])]
    assert "reset options" not in outs[0] and "reset options {'payload_mass': 2.0}" in outs[1]
    returns = [float(re.search(r"return\s+(-?[\d.]+)", out).group(1)) for out in outs]
    assert returns[0] != returns[1]


# ---- reports at small scale --------------------------------------------------------------------


def test_one_seed_reports_say_intervals_need_two_seeds_and_omit_them():
    runs = [fake_run("agent", 0, [0, 0.5, 1], baseline=False), fake_run("base", 0, [0, 0.2, 0.4])]
    result = analyse(runs, reps=100)
    text = report.markdown(result, "/runs", {})
    assert "Intervals need 2+ seeds" in text and "2 runs in" in text
    final = text.split("### Final performance")[1].split("<details>")[0].replace("[95% CI]", "")
    assert "[" not in final  # no degenerate [x, x] intervals
    assert "| agent | 200 | 10.00 | 10.00 | 1.00 | 0.000 | 1.00 |" in final
    curves = text.split("<details>")[1]
    assert "[" not in curves.split("</details>")[0].replace("[95% CI]", "")
    runs.append(fake_run("base", 1, [0, 0.3, 0.6]))
    text = report.markdown(analyse(runs, reps=100), "/runs", {})
    assert "| base | 200 | 5.00 | 5.00 [4.00, 6.00] |" in text  # 2 seeds: the interval is back
    assert "Intervals need 2+ seeds; they are omitted where only 1 seed ran (agent on E-v0)" in text


def test_data_to_the_baselines_final_return_is_not_computed_when_it_got_worse():
    runs = [fake_run("agent", s, [0.1, 0.5, 1], baseline=False) for s in (0, 1)] + [fake_run("base", s, [0.6, 0.3, 0.2]) for s in (0, 1)]
    env = analyse(runs, reps=100)["envs"]["E-v0"]
    assert env["best_baseline"] == "base"
    assert env["per_algo"]["agent"]["to_baseline_return"]["not_improved"] and env["per_algo"]["agent"]["to_baseline_return"]["steps"] is None
    text = report.markdown(analyse(runs, reps=100), "/runs", {})
    section = text.split("### Data to reach the best baseline's final return")[1].split("###")[0]
    assert "Not computed" in section and "no better than its 6.00 at step 0" in section and "| agent | 0 |" not in section


def test_final_return_plot_draws_points_not_bars_from_zero(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.axes import Axes

    def no_bars(*args, **kwargs):
        raise AssertionError("a bar from 0 makes the worse of two negative returns the longer bar")

    monkeypatch.setattr(Axes, "barh", no_bars)
    runs = [fake_run("agent", s, [0.1, 0.5, 1], baseline=False) for s in (0, 1)] + [fake_run("base", s, [0.6, 0.3, 0.2]) for s in (0, 1)]
    for run in runs:
        run.evals["results"] = run.evals["results"] - 20  # negative returns
    written = report.plot(analyse(runs, reps=100), str(tmp_path))
    assert os.path.getsize(written["final_iqm"]) > 5000


def test_stop_at_success_ends_the_run_at_the_first_checkpoint_over_the_rate(tmp_path, capsys, monkeypatch):
    from zoo import callbacks
    from zoo.train import RunSpec

    real = callbacks.evaluate_episodes
    calls = []

    def success_from_the_third_checkpoint(*args, **kwargs):  # real episodes; success flags set by checkpoint
        result = real(*args, **kwargs)
        calls.append(1)
        result["successes"] = np.full(len(result["returns"]), float(len(calls) >= 3))
        return result

    monkeypatch.setattr(callbacks, "evaluate_episodes", success_from_the_third_checkpoint)
    argv = ["train", "--algo", "a2c", "--env", ENV, "-n", "500", "--eval-freq", "100", "--eval-episodes", "1", "-f", str(tmp_path)]
    status, _, err = run_cli(capsys, *argv, "--stop-at-success", "0.8")
    assert status == 0, err
    run_dir = tmp_path / "a2c" / f"{ENV_DIR}_1"
    record = json.loads((run_dir / "run.json").read_text())
    assert record["stopped_at_success"] and record["stopped_early"] and record["timesteps"] == 200
    assert list(load_npz(run_dir / "evaluations.npz")["checkpoints"]) == [0, 100, 200]
    assert record["run"]["stop_at_success"] == 0.8
    assert "--stop-at-success 0.8" in (run_dir / ENV_DIR / "command.txt").read_text()
    # without the option the run key is what it was before the option existed, so older runs still resume
    assert "stop_at_success" not in RunSpec("a2c", ENV).key()
    for bad in ("0", "1.5"):
        status, _, err = run_cli(capsys, *argv, "--stop-at-success", bad)
        assert status != 0 and "--stop-at-success is a success rate in (0, 1]" in err
    status, _, err = run_cli(capsys, "train", "--algo", "a2c", "--env", ENV, "-n", "100", "--eval-freq", "-1", "--stop-at-success", "0.8")
    assert status != 0 and "--stop-at-success needs evaluations" in err
