"""The zoo's command line, registry, entry points and hyperparameter files (no training beyond a few hundred steps)."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml

import smc_envs
from zoo import cli, registry
from conftest import run_cli
from zoo.hyperparams import HyperparamsError, check_algo_kwargs, load_file, parse_kv, preprocess, safe_literal

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASELINES = ("a2c", "ppo", "sac", "td3")


def test_list_shows_envs_algorithms_and_availability(capsys):
    status, out, _ = run_cli(capsys, "list")
    assert status == 0
    for env_id in smc_envs.registered_ids():
        assert env_id in out
    for name in BASELINES + ("gp_mpc",):
        assert name in out
    assert "stable_baselines3:SAC" in out and "smc_agents.gp_mpc:GPMPC" in out


def test_python_dash_m_zoo_runs():
    result = subprocess.run([sys.executable, "-m", "zoo", "list"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "SMC/ArmDynamics-v0" in result.stdout


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["train", "--algo", "nope", "--env", "SMC/ArmDynamics-v0", "-n", "100"], ["unknown algorithm 'nope'", "a2c", "ppo", "sac", "td3", "gp_mpc"]),
        (["train", "--algo", "ppo", "--env", "SMC/ArmDynamic-v0", "-n", "100"], ["unknown env", "Did you mean SMC/ArmDynamics-v0", "SMC/BallBalance-v0"]),
        (["train", "--algo", "ppo", "--env", "SMC/ArmDynamics-v0", "-n", "100", "--hyperparams", "learning_rate=3"], ["malformed item", "key:value"]),
        (["train", "--algo", "ppo", "--env", "SMC/ArmDynamics-v0", "-n", "100", "--env-kwargs", ":3"], ["--env-kwargs", "malformed"]),
        (["train", "--algo", "ppo", "--env", "SMC/ArmDynamics-v0", "-n", "0"], ["positive integer"]),
        (["train", "--algo", "ppo", "--env", "SMC/ArmDynamics-v0", "-n", "100", "--hyperparams", "not_a_param:1"],
         ["does not take hyperparameter(s) ['not_a_param']", "learning_rate", "n_timesteps"]),
        (["train", "--algo", "a2c", "--env", "SMC/ArmDynamics-v0", "-n", "100", "--eval-freq", "2"], ["at least n_envs (4)"]),
        (["train", "--algo", "ppo", "--env", "SMC/ArmDynamics-v0", "-n", "100", "--hyperparams", "learning_rate:fast"], ["lin_<initial value>"]),
        (["compare", "--algos", "ppo", "nope", "--envs", "SMC/ArmDynamics-v0", "--seeds", "1"], ["unknown algorithm 'nope'", "accepted"]),
        (["compare", "--algos", "ppo", "--envs", "SMC/ArmDynamics-v0", "--seeds", "0"], ["positive integer"]),
        (["compare", "--algos", "ppo", "--envs", "SMC/ArmDynamics-v0", "--seeds", "1", "--backend", "dask"], ["invalid choice", "local", "ray"]),
        (["compare", "--algos", "ppo", "--envs", "SMC/ArmDynamics-v0", "--seeds", "1", "--success-threshold", "80"], ["(0, 1]"]),
        (["evaluate", "--algo", "ppo", "--env", "SMC/ArmDynamics-v0", "-f", "/nonexistent/logs"], ["no run of ppo"]),
        (["report", "-f", "/nonexistent/logs"], ["no runs under"]),
        (["bench", "nope"], ["invalid choice", "envs", "gp"]),
    ],
)
def test_bad_arguments_fail_at_once_naming_accepted_values(capsys, argv, expected):
    status, out, err = run_cli(capsys, *argv)
    assert status == 2
    for text in expected:
        assert text in err, f"{text!r} not in {err!r}"


def test_ray_backend_without_ray_says_how_to_install(capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a))
    status, _, err = run_cli(capsys, "compare", "--algos", "a2c", "--envs", "SMC/ArmDynamics-v0", "--seeds", "1", "--backend", "ray")
    assert status == 2
    assert "pip install 'smc-gym[ray]'" in err


def test_parse_kv_values():
    values = parse_kv(["learning_rate:1e-3", "n_steps:64", "policy_kwargs:{net_arch: [64, 64]}", "train_freq:[1, episode]",
                       "normalize:true", "xml_file:/tmp/a:b.xml", "schedule:lin_3e-4"], "--hyperparams")
    assert values == {"learning_rate": 0.001, "n_steps": 64, "policy_kwargs": {"net_arch": [64, 64]}, "train_freq": [1, "episode"],
                      "normalize": True, "xml_file": "/tmp/a:b.xml", "schedule": "lin_3e-4"}
    assert isinstance(values["learning_rate"], float)


def test_safe_literal_parses_rl_zoo_strings_without_eval():
    assert safe_literal("dict(net_arch=[64, 64], activation_fn=nn.ReLU, log_std_init=-2)") == {
        "net_arch": [64, 64], "activation_fn": "nn.ReLU", "log_std_init": -2}
    with pytest.raises(HyperparamsError):
        safe_literal("__import__('os').system('echo owned')")


def test_preprocess_schedules_classes_noise_and_zoo_keys():
    import torch
    from stable_baselines3.common.noise import NormalActionNoise

    config = preprocess({"n_timesteps": "2e4", "n_envs": 2, "normalize": "{'norm_obs': True, 'norm_reward': False}", "gamma": 0.9,
                         "learning_rate": "lin_1e-3", "policy_kwargs": "dict(activation_fn=nn.Tanh, net_arch=[32])",
                         "train_freq": [1, "episode"], "noise_type": "normal", "noise_std": 0.2, "env_kwargs": {"frame_skip": 2}},
                        action_shape=(3,))
    assert config.n_timesteps == 20000 and config.n_envs == 2 and config.env_kwargs == {"frame_skip": 2}
    assert config.normalize == {"norm_obs": True, "norm_reward": False, "gamma": 0.9}
    assert config.algo_kwargs["learning_rate"](1.0) == pytest.approx(1e-3) and config.algo_kwargs["learning_rate"](0.5) == pytest.approx(5e-4)
    assert config.algo_kwargs["policy_kwargs"]["activation_fn"] is torch.nn.Tanh
    assert config.algo_kwargs["train_freq"] == (1, "episode")
    assert isinstance(config.algo_kwargs["action_noise"], NormalActionNoise)
    assert np.allclose(config.algo_kwargs["action_noise"]._sigma, 0.2)


def test_yaml_is_read_with_the_safe_loader(tmp_path):
    path = tmp_path / "evil.yml"
    path.write_text("default:\n  policy: !!python/object/apply:os.system ['echo owned']\n")
    with pytest.raises(HyperparamsError, match="safe"):
        load_file(str(path))


@pytest.mark.parametrize("algo", BASELINES + ("gp_mpc",))
def test_hyperparameter_files_have_default_and_every_task(algo):
    spec = registry.get(algo)
    data = load_file(spec.hyperparams_path())
    assert "default" in data
    env_ids = smc_envs.registered_ids() if spec.baseline else [e for e in smc_envs.registered_ids() if "Bandit" not in e]
    for env_id in env_ids:
        assert env_id in data, f"{algo}.yml has no entry for {env_id}"
    accepted = spec.accepted_hyperparams()
    for env_id, hyperparams in data.items():
        assert hyperparams.get("n_timesteps", 0) > 0, f"{algo}.yml {env_id}: no n_timesteps"
        config = preprocess(hyperparams, action_shape=(3,))
        check_algo_kwargs(config.algo_kwargs, accepted, algo)


def test_gp_mpc_entry_is_lazy_and_constructs_without_policy():
    spec = registry.get("gp_mpc")
    assert spec.target == "smc_agents.gp_mpc:GPMPC" and not spec.takes_policy and spec.single_env and not spec.baseline
    assert spec.model_file("/nonexistent/model") is None
    broken = registry.AlgoSpec(name="broken", target="smc_agents.does_not_exist:Agent")
    ok, reason = broken.availability()
    assert not ok and "ModuleNotFoundError" in reason
    registry.register(broken)
    try:
        rows = {row["name"]: row for row in registry.table()}
        assert rows["broken"]["status"].startswith("unavailable (ModuleNotFoundError")
        with pytest.raises(ValueError, match="registered but unavailable"):
            registry.get_available("broken")
    finally:
        registry.unregister("broken")


PLUGIN = '''
from stable_baselines3 import A2C

SPEC = {"target": "stable_baselines3:A2C", "baseline": True, "description": "A2C from a plugin"}


class Plain(A2C):
    """An A2C subclass registered as a class."""
'''


def test_entry_point_plugins_register_without_editing_the_zoo(tmp_path, monkeypatch, capsys):
    (tmp_path / "zoo_test_plugin.py").write_text(PLUGIN)
    dist = tmp_path / "zoo_test_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: zoo-test-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent("""\
        [smc_gym.algorithms]
        plugin_a2c = zoo_test_plugin:SPEC
        plugin_class = zoo_test_plugin:Plain
        plugin_broken = zoo_test_plugin_missing:SPEC
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.reload()
    try:
        assert {"plugin_a2c", "plugin_class", "plugin_broken"} <= set(registry.names())
        spec = registry.get_available("plugin_a2c")
        assert spec.baseline and spec.takes_policy
        assert registry.get_available("plugin_class").takes_policy
        with pytest.raises(ValueError, match="entry point that failed"):
            registry.get("plugin_broken")
        status, out, _ = run_cli(capsys, "list")
        assert "plugin_a2c" in out and "A2C from a plugin" in out and "plugin_broken" in out
        status, out, err = run_cli(capsys, "train", "--algo", "plugin_a2c", "--env", "SMC/ArmDynamics-v0", "-n", "64",
                                   "--eval-freq", "32", "--eval-episodes", "1", "-f", str(tmp_path / "logs"))
        assert status == 0, err
        assert os.path.exists(tmp_path / "logs" / "plugin_a2c" / "SMC-ArmDynamics-v0_1" / "SMC-ArmDynamics-v0.zip")
    finally:
        monkeypatch.undo()
        registry.reload()
    assert "plugin_a2c" not in registry.names()


def test_bench_says_clearly_when_the_script_is_missing(capsys, monkeypatch):
    monkeypatch.setitem(cli.BENCHMARKS, "gp", "bench_gp_that_does_not_exist.py")
    status, _, err = run_cli(capsys, "bench", "gp")
    assert status == 2
    assert "does not exist" in err and "source checkout" in err


def test_bench_envs_runs_into_the_log_folder_and_leaves_the_docs_alone(capsys, tmp_path):
    docs = os.path.join(ROOT, "docs", "benchmarks.md")
    before = open(docs).read()
    status, out, _ = run_cli(capsys, "bench", "envs", "-f", str(tmp_path), "--duration", "0.02", "--memory-steps", "50",
                             "--memory-resets", "1", "--tasks", "ArmDynamics", "BallBalance")
    assert status == 0  # it ran: missed targets (likely at 0.02 s per measurement) are printed, not an exit status
    assert "SMC/ArmDynamics-v0" in out and "steps/s" in out and "docs/benchmarks.md left alone" in out
    assert "SMC/Pour-v0" not in out  # --tasks keeps the run short
    assert open(docs).read() == before
    assert "SMC/ArmDynamics-v0" in (tmp_path / "bench" / "envs.txt").read_text()


FAKE_BENCH = """
def main(argv):
    print("fake benchmark", argv)
    return 1  # a target missed
"""


@pytest.mark.parametrize("check, expected", [(False, 0), (True, 1)])
def test_bench_exit_status_is_about_running_unless_check_asks_about_targets(capsys, monkeypatch, tmp_path, check, expected):
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / f"zoo_fake_bench_{check}.py").write_text(FAKE_BENCH)
    monkeypatch.setattr(cli, "ROOT", str(tmp_path))
    monkeypatch.setitem(cli.BENCHMARKS, "gp", f"zoo_fake_bench_{check}.py")
    monkeypatch.syspath_prepend(str(tmp_path / "benchmarks"))
    status, out, _ = run_cli(capsys, "bench", "gp", "-f", str(tmp_path / "logs"), *(["--check"] if check else []), "--repeats", "1")
    assert status == expected
    assert "fake benchmark ['--repeats', '1', '--no-write']" in out and "a target was missed" in out


def test_config_yml_is_plain_yaml(tmp_path, capsys):
    status, _, err = run_cli(capsys, "train", "--algo", "ppo", "--env", "SMC/ArmDynamics-v0", "-n", "64", "--eval-freq", "32",
                             "--eval-episodes", "1", "-f", str(tmp_path), "--hyperparams", "n_steps:16", "batch_size:32",
                             "policy_kwargs:{net_arch: [16]}", "--env-kwargs", "distractor_dims:2", "-P")
    assert status == 0, err
    assert "64/64" in err  # the step progress bar
    assert "evaluating at 32 steps" in err and "training" in err and "steps/s" in err  # evaluation shows as its own phase
    config_dir = tmp_path / "ppo" / "SMC-ArmDynamics-v0_1" / "SMC-ArmDynamics-v0"
    config = yaml.safe_load((config_dir / "config.yml").read_text())
    assert config["n_steps"] == 16 and config["policy_kwargs"] == {"net_arch": [16]} and config["env_kwargs"] == {"distractor_dims": 2}
    entry = load_file(registry.get("ppo").hyperparams_path())["SMC/ArmDynamics-v0"]  # the rest comes from the file
    assert config["n_envs"] == entry["n_envs"] == 4 and config["normalize"] is True
    assert config["learning_rate"] == entry["learning_rate"] and str(config["learning_rate"]).startswith("lin_")
    assert config["n_timesteps"] == 64  # the budget this run used (-n), not the file's
    args = yaml.safe_load((config_dir / "args.yml").read_text())
    assert args["algo"] == "ppo" and args["n_timesteps"] == 64 and args["hyperparams_entry"] == "SMC/ArmDynamics-v0"
    assert (config_dir / "command.txt").read_text().startswith("smc-zoo train")
    from stable_baselines3 import PPO

    model = PPO.load(str(tmp_path / "ppo" / "SMC-ArmDynamics-v0_1" / "SMC-ArmDynamics-v0.zip"))
    assert model.observation_space.shape == (11,)  # 9 + 2 distractors


def test_bench_gp_dispatches_to_the_gp_benchmark(capsys, tmp_path):
    status, out, _ = run_cli(capsys, "bench", "gp", "-f", str(tmp_path), "--help")
    assert status == 0 and "bench_gp.py" in out


# ---- hyperparameter types, replay buffers, wrappers, reset options -------------------------------


def test_hyperparameter_values_are_checked_against_the_constructor_signature(capsys, tmp_path):
    from zoo.hyperparams import check_algo_types

    sac = registry.get("sac").hyperparam_hints()
    with pytest.raises(HyperparamsError, match=r"batch_size: expected int .*got 'big' \(str\)"):
        check_algo_types({"batch_size": "big"}, sac, "sac")
    with pytest.raises(HyperparamsError, match="gamma: expected float"):
        check_algo_types({"gamma": "high"}, sac, "sac")
    with pytest.raises(HyperparamsError, match="use_sde: expected bool"):
        check_algo_types({"use_sde": 1}, sac, "sac")
    with pytest.raises(HyperparamsError, match="train_freq"):
        check_algo_types({"train_freq": "often"}, sac, "sac")
    ok = check_algo_types({"batch_size": 1e3, "gamma": 1, "train_freq": (1, "episode"), "ent_coef": "auto", "learning_rate": lambda p: p,
                           "policy_kwargs": {"net_arch": [8]}, "replay_buffer_class": None}, sac, "sac")
    assert ok["batch_size"] == 1000 and isinstance(ok["batch_size"], int)
    gp_mpc = registry.get("gp_mpc").hyperparam_hints()  # string annotations (from __future__ import annotations)
    with pytest.raises(HyperparamsError, match="horizon: expected int"):
        check_algo_types({"horizon": "long"}, gp_mpc, "gp_mpc")
    assert check_algo_types({"horizon": 8, "adapt_max_remove": None, "replace": "oldest"}, gp_mpc, "gp_mpc")["horizon"] == 8
    status, _, err = run_cli(capsys, "train", "--algo", "sac", "--env", "SMC/ArmDynamics-v0", "-n", "100", "-f", str(tmp_path),
                             "--hyperparams", "batch_size:big")
    assert status == 2 and "batch_size: expected int" in err and "Traceback" not in err
    assert not (tmp_path / "sac").exists()  # refused before any run folder


def test_replay_buffer_class_is_looked_up_by_name_in_a_whitelist():
    from stable_baselines3 import HerReplayBuffer

    config = preprocess({"replay_buffer_class": "HerReplayBuffer", "replay_buffer_kwargs": "dict(n_sampled_goal=4, goal_selection_strategy='future')"})
    assert config.algo_kwargs["replay_buffer_class"] is HerReplayBuffer
    assert config.algo_kwargs["replay_buffer_kwargs"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    with pytest.raises(HyperparamsError, match="accepted: ReplayBuffer, DictReplayBuffer, HerReplayBuffer"):
        preprocess({"replay_buffer_class": "os.system"})


def test_env_wrapper_the_rl_zoo_way_with_an_import_whitelist():
    import gymnasium as gym

    from smc_envs import PersistentResetOptions
    from zoo.hyperparams import parse_env_wrapper

    assert parse_env_wrapper("gymnasium.wrappers.TimeAwareObservation") == [(gym.wrappers.TimeAwareObservation, {})]
    wrappers = parse_env_wrapper([{"smc_envs.PersistentResetOptions": {"options": {"payload_mass": 0.5}}}, "gymnasium.wrappers.ClipAction"])
    assert wrappers == [(PersistentResetOptions, {"options": {"payload_mass": 0.5}}), (gym.wrappers.ClipAction, {})]
    with pytest.raises(HyperparamsError, match="not accepted: wrappers come from gymnasium"):
        parse_env_wrapper("zoo_test_never_imported_module.Wrapper")
    assert "zoo_test_never_imported_module" not in sys.modules
    with pytest.raises(HyperparamsError, match="not a gymnasium.Wrapper subclass"):
        parse_env_wrapper("smc_envs.registered_ids")
    with pytest.raises(HyperparamsError, match="'module.Class'"):
        parse_env_wrapper([42])


def test_reset_options_and_env_wrapper_apply_to_every_reset_of_the_env():
    from zoo.envs import make_env, make_train_env
    from zoo.hyperparams import env_settings

    for hyperparams in ({"reset_options": {"payload_mass": 0.5}},
                        {"env_wrapper": [{"smc_envs.PersistentResetOptions": {"options": {"payload_mass": 0.5}}}]},
                        {"reset_options": "{'payload_mass': 0.5}"}):
        settings = env_settings(hyperparams)
        with make_env("SMC/ArmDynamics-v0", settings) as env:
            assert env.reset(seed=0)[1]["perturbation_active"]
            assert env.reset()[1]["perturbation_active"]  # a plain reset keeps it (as SB3's auto-reset does)
        vec_env, _ = make_train_env("SMC/ArmDynamics-v0", settings, 2, False, None, None)
        vec_env.reset()
        infos = [vec_env.reset_infos[i] for i in range(2)]
        vec_env.close()
        assert all(info["perturbation_active"] for info in infos)
    with make_env("SMC/ArmDynamics-v0", env_settings({})) as env:
        assert not env.reset(seed=0)[1]["perturbation_active"]


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--env-kwargs", "foo:1"], ["cannot make SMC/ArmDynamics-v0 with env_kwargs {'foo': 1}", "--env-kwargs", "unknown keyword"]),
        (["--reset-options", "payload_mas:0.5"], ["refuses reset_options {'payload_mas': 0.5}", "--reset-options"]),
        (["--hyperparams", "env_wrapper:zoo_test_not_imported.Wrapper"], ["env_wrapper: module 'zoo_test_not_imported' is not accepted"]),
        (["--eval-freq", "0"], ["or -1 for no evaluation"]),
    ],
)
def test_train_refuses_bad_env_arguments_at_once_without_a_run_folder(capsys, tmp_path, extra, expected):
    status, _, err = run_cli(capsys, "train", "--algo", "a2c", "--env", "SMC/ArmDynamics-v0", "-n", "100", "-f", str(tmp_path), *extra)
    assert status == 2 and "Traceback" not in err
    for text in expected:
        assert text in err, f"{text!r} not in {err!r}"
    assert not (tmp_path / "a2c").exists()


def test_eval_freq_minus_one_is_for_train_only(capsys, tmp_path):
    status, _, err = run_cli(capsys, "compare", "--algos", "a2c", "--envs", "SMC/ArmDynamics-v0", "--seeds", "1", "-n", "100",
                             "--eval-freq", "-1", "-f", str(tmp_path))
    assert status == 2 and "compare needs evaluations" in err


def test_list_tells_tuned_entries_from_budget_only_ones(capsys):
    status, out, _ = run_cli(capsys, "list")
    assert status == 0
    arm = next(line for line in out.splitlines() if line.strip().startswith("SMC/ArmDynamics-v0 "))
    ball = next(line for line in out.splitlines() if line.strip().startswith("SMC/BallBalance-v0 "))
    assert "budget only: gp_mpc" in arm and "sac" in arm.split("(budget only")[0]  # gp_mpc.yml only sets n_timesteps for the arm
    assert "gp_mpc" in ball.split("(budget only")[0]
    assert "her" in out and "HerReplayBuffer" in out


def test_evaluate_help_says_to_load_only_runs_you_trust(capsys):
    status, out, _ = run_cli(capsys, "evaluate", "--help")
    assert status == 0
    assert "Only load runs you trust" in out and "pickles" in out
    assert "--episodes" in out and "enjoy -n" in out and "--video" in out


def test_her_entry_is_sac_with_a_her_buffer_on_the_goal_observation():
    from stable_baselines3 import SAC, HerReplayBuffer

    spec = registry.get("her")
    assert spec.baseline and spec.load_class() is SAC and spec.default_policy == "MultiInputPolicy"
    data = load_file(spec.hyperparams_path())
    entry = data["SMC/ArmDynamics-v0"]
    assert entry["env_kwargs"] == {"obs_mode": "goal"} and entry["policy"] == "MultiInputPolicy"
    assert entry["replay_buffer_kwargs"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    for hyperparams in data.values():
        config = preprocess(hyperparams, action_shape=(3,))
        assert config.algo_kwargs["replay_buffer_class"] is HerReplayBuffer
        check_algo_kwargs(config.algo_kwargs, spec.accepted_hyperparams(), "her")
    sac = load_file(registry.get("sac").hyperparams_path())["SMC/ArmDynamics-v0"]  # the tuned SAC values it starts from
    assert {k: entry[k] for k in ("learning_rate", "train_freq", "gradient_steps")} == {k: sac[k] for k in ("learning_rate", "train_freq", "gradient_steps")}


def test_her_on_a_box_observation_says_which_obs_mode_to_use(capsys, tmp_path):
    status, _, err = run_cli(capsys, "train", "--algo", "her", "--env", "SMC/BallBalance-v0", "-n", "400", "-f", str(tmp_path))
    assert status == 2 and "HerReplayBuffer needs a goal-conditioned env" in err and "obs_mode:goal" in err
