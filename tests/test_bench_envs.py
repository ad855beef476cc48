"""The env benchmark's in-run timing of MuJoCo's calls: what it measures, and that it leaves MuJoCo as it was."""

import importlib.util
import os

import mujoco
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_envs", os.path.join(ROOT, "benchmarks", "bench_envs.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_state_mode_time_is_physics_and_the_tasks_layer_only(bench):
    plain_step = mujoco.mj_step
    rate, physics, render = bench.time_in_mujoco("SMC/Throw-v0", 0.2, obs_mode="state")
    assert mujoco.mj_step is plain_step  # the wrapper is gone after the measurement
    assert rate > 0 and 0.2 < physics < 1.0 and render == 0.0
    assert bench.python_layer_share("SMC/Screw-v0", 0.1) > 0.0


def test_pixel_mode_counts_the_renders_of_the_tasks_own_frames(bench):
    plain_render = mujoco.Renderer.render
    rate, physics, render = bench.time_in_mujoco("SMC/HandEyeReach-v0", 0.2, obs_mode="pixels", width=32, height=32)
    assert mujoco.Renderer.render is plain_render
    assert rate > 0 and physics > 0 and render > 0 and physics + render < 1.0
    task, alone = bench.pixel_rates("SMC/HandEyeReach-v0", 32, 0.2)
    assert 0 < task < alone


def test_run_steps_repeats_the_same_seeded_run(bench):
    import gymnasium as gym

    env = gym.make("SMC/HandEyeReach-v0", obs_mode="state")
    actions = bench.seeded_actions(env, 120)
    assert bench.run_steps(env, actions, float("inf"))[0] == 120
    first = env.unwrapped.data.qpos.copy()
    bench.run_steps(env, actions, float("inf"))
    assert (env.unwrapped.data.qpos == first).all()
    env.close()


def test_alternating_rates_measure_an_env_against_itself_near_one(bench):
    import gymnasium as gym

    import smc_envs  # noqa: F401

    rate, ratio = bench.alternating_rates(gym.make("SMC/ArmDynamics-v0"), gym.make("SMC/ArmDynamics-v0"), 0.25, rounds=5)
    assert rate > 100 and 0.3 < ratio < 3.0  # the same work in turn: the bursts' ratios straddle 1
