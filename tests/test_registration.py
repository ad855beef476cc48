"""Registration and v5 conventions: ids, make paths, the listing command, frame_skip, reset noise."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import smc_envs
from conftest import EPISODIC_IDS
from test_conformance import untolerated


def test_every_task_has_an_episodic_and_a_bandit_id():
    ids = smc_envs.registered_ids()
    for name, (_, steps) in smc_envs.TASKS.items():
        assert gym.spec(f"SMC/{name}-v0").max_episode_steps == steps
        assert gym.spec(f"SMC/{name}Bandit-v0").max_episode_steps == 1
        assert {f"SMC/{name}-v0", f"SMC/{name}Bandit-v0"} <= set(ids)


def test_module_prefixed_make_and_register_envs_work_in_a_fresh_process():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('smc_envs:SMC/ArmDynamics-v0'); env.reset(seed=0)\n"
        "import smc_envs; gym.register_envs(smc_envs)\n"
        "gym.make('SMC/BallBalanceBandit-v0').reset(seed=0)\n"
        "print('ok')\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


def test_listing_command_prints_every_id_with_spaces():
    result = subprocess.run([sys.executable, "-m", "smc_envs"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    for env_id in smc_envs.registered_ids():
        assert env_id in result.stdout
    assert result.stdout.count("action:") == len(smc_envs.registered_ids())


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
@pytest.mark.parametrize("frame_skip", [1, 3])
def test_frame_skip_values_pass_check_env(env_id, frame_skip):
    env = gym.make(env_id, frame_skip=frame_skip).unwrapped
    assert env.dt == pytest.approx(env.model.opt.timestep * frame_skip)
    assert env.metadata["render_fps"] == int(np.round(1 / env.dt))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert untolerated(caught) == []


def test_zero_reset_noise_gives_the_initial_configuration():
    env = gym.make("SMC/ArmDynamics-v0", reset_noise_scale=0.0).unwrapped
    env.reset(seed=5)
    np.testing.assert_array_equal(env.data.qpos, env.init_qpos)
    np.testing.assert_array_equal(env.data.qvel, env.init_qvel)


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_observation_structure_has_the_v5_meaning_and_slices_cover_the_observation(env_id):
    env = gym.make(env_id, obs_mode="state").unwrapped  # the state observation (a camera task's default is its image)
    obs, _ = env.reset(seed=0)
    structure, slices = env.observation_structure, env.observation_slices
    assert all(isinstance(size, int) for size in structure.values())  # part name -> number of elements, as in Ant-v5
    assert sum(structure.values()) == obs.shape[0] == env.state_dim
    assert list(slices) == list(structure)
    covered = [index for part in slices.values() for index in range(obs.shape[0])[part]]
    assert covered == list(range(obs.shape[0]))  # in order, each element once
    assert all(len(range(obs.shape[0])[slices[name]]) == size for name, size in structure.items())


def test_arm_observation_structure_counts_the_distractors():
    env = gym.make("SMC/ArmDynamics-v0", distractor_dims=4).unwrapped
    assert env.observation_structure == {"qpos": 3, "qvel": 3, "target": 3, "distractors": 4}
    assert env.observation_slices["distractors"] == slice(9, 13)


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_task_lengths_agree_with_the_registry(env_id):
    name = env_id.split("/")[1].split("-")[0]
    cls = smc_envs.bandit.load_task_class(smc_envs.TASKS[name][0])
    assert cls.default_episode_steps == smc_envs.TASKS[name][1] == gym.spec(env_id).max_episode_steps
