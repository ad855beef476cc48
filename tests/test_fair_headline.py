"""The headline benchmark's pieces: the default-entry overrides, steps to threshold, the intervals."""

import importlib.util
import inspect
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_headline():
    spec = importlib.util.spec_from_file_location("fair_headline", os.path.join(ROOT, "benchmarks", "fair_headline.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


def test_default_overrides_turn_the_tuned_entry_into_the_default_one():
    from zoo import registry
    from zoo.hyperparams import get_hyperparams

    headline = load_headline()
    for algo in headline.BASELINES:
        path = registry.get_available(algo).hyperparams_path()
        for env_id in headline.SETUPS:
            tuned, _ = get_hyperparams(path, env_id, {})
            overrides = headline.default_overrides(algo, env_id)
            assert overrides, f"{algo} on {env_id}: the tuned entry equals the default one, nothing to check"
            restored, _ = get_hyperparams(path, env_id, overrides)
            default, _ = get_hyperparams(path, "no/such-env-v0", {})  # an unlisted env gets the default entry
            signature = inspect.signature(registry.get_available(algo).load_class().__init__).parameters
            for key, value in restored.items():
                if key == "n_timesteps":
                    continue
                expected = default[key] if key in default else signature[key].default  # a key only the tuned entry sets
                assert value == expected, (algo, env_id, key)


def test_steps_to_threshold_is_the_first_checkpoint_at_80_percent():
    headline = load_headline()
    run = {"steps": np.array([0, 500, 1000, 1500]), "success": np.array([0.0, 0.7, 0.8, 0.6])}
    assert headline.steps_to_threshold(run) == 1000
    assert headline.steps_to_threshold({**run, "success": np.array([0.0, 0.7, 0.7, 0.6])}) is None


def test_bootstrap_intervals_bracket_the_point_estimates():
    headline = load_headline()
    rng = np.random.default_rng(0)
    theirs, ours = np.array([9000.0, 12000.0, 20000.0]), np.array([1000.0, 1000.0, 1500.0])
    mean, lo, hi = headline.bootstrap_mean(theirs, rng)
    assert lo <= mean <= hi and mean == theirs.mean()
    ratio, lo, hi = headline.bootstrap_ratio(theirs, ours, rng)
    assert lo <= ratio <= hi and ratio == theirs.mean() / ours.mean()


def test_an_env_section_from_runs_that_stop_at_80_percent(tmp_path):
    headline = load_headline()
    setup = headline.Setup(eval_freq=1500, budgets={"gp_mpc": 4500, "sac": 15000}, check_budgets={"sac": 15000},
                           check_eval_freq=1500, stop_at_threshold=True)

    def run(seed, success, budget):  # a run stopped at its first checkpoint at >= 80%
        steps = np.arange(len(success)) * 1500
        return {"seed": seed, "steps": steps, "success": np.array(success), "returns": np.zeros(len(success)), "budget": budget}

    results = {"gp_mpc": [run(200, [0.0, 0.9], 4500), run(201, [0.0, 1.0], 4500)],
               "sac": [run(200, [0.0, 0.3, 0.8], 15000), run(201, [0.0, 0.5, 0.6, 0.9], 15000)]}
    choices = {"sac": {"variant": "tuned", "scores": {"tuned": (0.8, 1.0), "default": (0.6, 0.5)}, "budget": 15000}}
    image = str(tmp_path / "plot.png")
    headline.plot("SMC/BallBalance-v0", setup, results, image)
    assert os.path.getsize(image) > 0
    text = "\n".join(headline.env_section("SMC/BallBalance-v0", setup, choices, results, image, "Measured now."))
    assert "| gp_mpc | zoo/hyperparams/gp_mpc.yml | 4,500 | 1,500, 1,500 | 2/2 |" in text
    assert "| sac | tuned entry" in text and "3,000, 4,500 | 2/2 |" in text
    assert "2.5x fewer environment steps than the best baseline (sac)" in text  # 3,750 against 1,500
    assert "stops at its first checkpoint" in text and "upper bound" in text
    assert headline.env_markers("SMC/BallBalance-v0") == ("<!-- bench-headline-ballbalance:start -->",
                                                          "<!-- bench-headline-ballbalance:end -->")


def test_finished_runs_are_copied_to_the_results_and_restored_from_them(tmp_path):
    import json

    from zoo.compare import plan, run_dir_of

    headline = load_headline()
    runs = plan(["a2c"], ["SMC/ArmDynamics-v0"], [0, 1], 100, 50, 1)
    logs, results = str(tmp_path / "logs"), str(tmp_path / "results")
    for run, status in zip(runs, ("finished", "failed")):
        os.makedirs(run_dir_of(logs, run))
        with open(os.path.join(run_dir_of(logs, run), "run.json"), "w") as handle:
            json.dump({"status": status, "run": run.key()}, handle)
        np.savez(os.path.join(run_dir_of(logs, run), "evaluations.npz"), timesteps=np.arange(3))
        open(os.path.join(run_dir_of(logs, run), "model.zip"), "w").close()
    headline.copy_results(logs, results, runs)
    assert sorted(os.listdir(run_dir_of(results, runs[0]))) == ["evaluations.npz", "run.json"]  # no model
    assert not os.path.exists(run_dir_of(results, runs[1]))  # an unfinished run is not a result
    fresh = str(tmp_path / "fresh")
    headline.copy_results(results, fresh, runs, only_missing=True)
    with open(os.path.join(run_dir_of(fresh, runs[0]), "run.json")) as handle:
        assert json.load(handle)["status"] == "finished"
    with open(os.path.join(run_dir_of(logs, runs[0]), "run.json"), "w") as handle:
        json.dump({"status": "running"}, handle)
    headline.copy_results(results, logs, runs, only_missing=True)  # a run the log folder has is left alone
    with open(os.path.join(run_dir_of(logs, runs[0]), "run.json")) as handle:
        assert json.load(handle)["status"] == "running"


def test_measured_days_names_each_algorithms_own_days():
    headline = load_headline()
    runs = {"dppt": [{"finished": "2026-12-24"}, {"finished": "2026-12-24"}], "ppo": [{"finished": "2026-12-22"}],
            "sac": [{"finished": "2026-12-22"}, {"finished": ""}]}
    assert headline.measured_days(runs, ["dppt", "ppo", "sac"]) == "dppt 2026-12-24; ppo, sac 2026-12-22"
    assert headline.measured_days(runs, ["ppo", "sac"]) == "2026-12-22"
    assert headline.measured_days({"ppo": [{"finished": "2026-12-20"}, {"finished": "2026-12-22"}]}, ["ppo"]) == "2026-12-20, 2026-12-22"
