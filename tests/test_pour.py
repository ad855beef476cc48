"""SMC/Pour-v0: the bottle of particles, the mug splits, counting, settling, rewards, the expert and bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_envs.pour import MAX_PARTICLES, MUG_SPLITS, MUGS, TABLE_TOP

POUR = "SMC/Pour-v0"


def run(env: gym.Env, actions, seed: int, options: dict | None = None) -> tuple[list, list, list]:
    observations, rewards, infos = [env.reset(seed=seed, options=options)[0]], [], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs), rewards.append(reward), infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


def expert_pour(env: gym.Env, seed: int, rng: np.random.Generator, options: dict | None = None) -> tuple[list, list, list, dict]:
    from smc_envs.experts import PourExpert

    _, info = env.reset(seed=seed, options=options)
    actions, parameters = PourExpert(env.unwrapped).trajectory(info["task_state"], rng)
    observations, rewards, infos = run(env, actions, seed, options)
    return observations, rewards, infos, parameters


def test_the_bottle_starts_full_and_held_and_the_model_has_exactly_n_particles():
    env = gym.make(POUR, obs_mode="state", n_particles=7)
    obs, info = env.reset(seed=0)
    unwrapped = env.unwrapped
    assert env.action_space.shape == (7,) and obs.shape == (30,) and info["task_state"].shape == (31,)
    assert sum(unwrapped.model.body(b).name.startswith("particle") for b in range(unwrapped.model.nbody)) == 7
    assert (info["particles_in_bottle"], info["particles_in_mug"], info["particles_spilled"]) == (7, 0, 0)
    np.testing.assert_array_equal(obs[27:30], [1.0, 0.0, 0.0])
    # the particles have settled in reset: the first step does not start with them falling
    velocities = unwrapped.data.qvel[unwrapped._particle_dof:unwrapped._particle_dof + 42].reshape(7, 6)[:, :3]
    assert np.abs(velocities).max() < 0.3
    # the mug stands on the table where the state says; its shape parameters are the table's
    mug = unwrapped.mug_index
    np.testing.assert_allclose(unwrapped.data.xpos[unwrapped._mugs[mug]], [*obs[21:23], TABLE_TOP])
    np.testing.assert_array_equal(obs[23:27], [MUGS[mug].sides, MUGS[mug].base, MUGS[mug].rim, MUGS[mug].height])
    assert info["task_state"][30] == mug and info["task_error"] == pytest.approx(1.0) and not info["is_success"]
    default = gym.make(POUR, obs_mode="state")
    assert default.reset(seed=0)[1]["particles_in_bottle"] == 40


def test_each_split_draws_its_own_mugs_and_the_options_choose_one():
    for split, allowed in MUG_SPLITS.items():
        env = gym.make(POUR, obs_mode="state", mugs=split)
        drawn = {int(env.reset(seed=seed)[1]["task_state"][30]) for seed in range(24)}
        assert drawn == set(allowed), (split, drawn)
    assert not set(MUG_SPLITS["train"]) & set(MUG_SPLITS["test"])
    env = gym.make(POUR, obs_mode="state")
    obs, info = env.reset(seed=1, options={"mug": 5, "mug_position": [0.6, -0.1]})  # a test mug, asked for by index
    assert info["task_state"][30] == 5 and np.allclose(obs[21:23], [0.6, -0.1])
    np.testing.assert_allclose(env.unwrapped.goal, [0.6, -0.1])


def test_particles_are_classified_by_their_centres():
    env = gym.make(POUR, obs_mode="state", n_particles=4)
    env.reset(seed=0, options={"mug": 2, "mug_position": [0.6, 0.1]})
    unwrapped = env.unwrapped
    qpos = unwrapped.data.qpos[unwrapped._particle_qpos:unwrapped._particle_qpos + 28].reshape(4, 7)
    qpos[1, 0:3] = (0.62, 0.12, TABLE_TOP + 0.02)  # inside the square mug, low
    qpos[2, 0:3] = (0.6 + MUGS[2].base + 0.014, 0.1, TABLE_TOP + 0.02)  # just outside its wall
    qpos[3, 0:3] = (0.6, 0.1, TABLE_TOP + MUGS[2].height + 0.01)  # above its rim
    np.testing.assert_array_equal(unwrapped.classify(), [0, 1, 2, 2])


def test_an_upright_bottle_spills_nothing_and_the_rewards_follow_the_counts():
    terminal = gym.make(POUR, obs_mode="state", reward_mode="terminal")
    _, rewards, infos = run(terminal, [np.zeros(7)] * 50, seed=2)
    assert len(rewards) == 50 and sum(rewards[:-1]) == 0.0
    assert infos[-1]["particles_in_bottle"] == 40 and rewards[-1] == -infos[-1]["task_error"] == -1.0
    qualitative = gym.make(POUR, obs_mode="state", reward_mode="qualitative")
    _, rewards, infos = run(qualitative, [np.zeros(7)] * 50, seed=2)
    assert rewards[-1] == 0.0 and infos[-1]["qualitative_reward"] == 0 and not infos[-1]["is_success"]


def test_the_categories_have_the_documented_thresholds():
    env = gym.make(POUR, obs_mode="state").unwrapped
    state = np.zeros(30)
    for in_mug, spilled, category in [(1.0, 0.0, 3), (0.9, 0.05, 3), (0.9, 0.1, 2), (0.7, 0.15, 2), (0.7, 0.2, 1), (0.3, 0.7, 1),
                                      (0.25, 0.0, 0), (0.0, 1.0, 0)]:
        state[27:30] = (1.0 - in_mug - spilled, in_mug, spilled)
        error = env._task_error(state)
        assert error == pytest.approx(1.0 - in_mug + spilled)
        assert env._qualitative(state, error) == category and env._success_condition(state, error) == (category >= 2)


def test_the_expert_pours_into_train_and_test_mugs_and_the_dense_reward_counts_the_pour_once():
    """PourExpert on seeds it was not developed on (development used 100-119)."""
    dense = gym.make(POUR, obs_mode="state", mugs="all")
    rng = np.random.default_rng(0)
    successes, tilts = [], []
    for seed in range(300, 306):
        observations, rewards, infos, parameters = expert_pour(dense, seed, rng)
        final = observations[-1]
        successes.append(infos[-1]["is_success"])
        tilts.append(parameters["tilt"])
        assert sum(info["reward_mug"] for info in infos) == pytest.approx(final[28])
        assert sum(info["reward_spill"] for info in infos) == pytest.approx(-final[29])
        assert sum(rewards) == pytest.approx(final[28] - final[29] + sum(info["reward_ctrl"] for info in infos))
    assert sum(successes) >= 5, successes
    assert np.ptp(tilts) > 0.1  # the free parameters are drawn: the pours differ


def test_a_tilted_bottle_without_a_mug_below_spills_and_the_episode_ends_settled():
    env = gym.make(POUR, obs_mode="state", reward_mode="terminal")
    actions = [np.array([0, 0, 0, 0, 0, 0, 1.0])] * 20 + [np.zeros(7)] * 30  # roll the hand 3 rad where it stands
    _, rewards, infos = run(env, actions, seed=4, options={"mug_position": [0.8, 0.35]})
    unwrapped = env.unwrapped
    assert infos[-1]["particles_spilled"] >= 30 and unwrapped._settled
    velocities = unwrapped.data.qvel[unwrapped._particle_dof:].reshape(-1, 6)[:, :3]
    assert (np.linalg.norm(velocities, axis=1) < 0.05).all() or unwrapped.data.time > 2.5  # settled, or the time limit
    assert rewards[-1] == pytest.approx(-(1.0 + infos[-1]["particles_spilled"] / 40 - infos[-1]["particles_in_mug"] / 40))


def test_perturbations_change_the_particles_and_the_motor():
    env = gym.make(POUR, obs_mode="state")
    unwrapped = env.unwrapped
    particle = unwrapped._particles[0]
    mass = unwrapped.model.body_mass[particle]
    env.reset(seed=0, options={"particle_mass": 2.0, "particle_friction": 0.5})
    assert unwrapped.model.body_mass[particle] == pytest.approx(2 * mass)
    geom = unwrapped.model.body_geomadr[particle]
    assert unwrapped.model.geom_friction[geom, 0] == pytest.approx(0.5 * unwrapped._nominal_model["geom_friction"][geom, 0])
    env.reset(seed=0)
    assert unwrapped.model.body_mass[particle] == pytest.approx(mass)  # restored at the next reset
    _, _, infos = run(env, [np.zeros(7)] * 3, seed=0, options={"particle_mass": {"value": 3.0, "start_step": 2}})
    assert [info["perturbation_active"] for info in infos] == [False, False, True]  # from the third step (0-based 2) on
    strong, _, _ = run(env, [np.full(7, 0.5)] * 3, seed=0)
    weak, _, _ = run(env, [np.full(7, 0.5)] * 3, seed=0, options={"motor_gain": 0.5})
    assert np.abs(weak[3][:7] - weak[0][:7]).sum() < 0.7 * np.abs(strong[3][:7] - strong[0][:7]).sum()


def test_bad_input_raises_clearly():
    with pytest.raises(ValueError, match=r"mugs='kitchen'.*accepted values.*train.*test.*all"):
        gym.make(POUR, mugs="kitchen")
    for bad in (0, -3, MAX_PARTICLES + 1, 2.5, True):
        with pytest.raises(ValueError, match="n_particles must be an integer from 1 to 72"):
            gym.make(POUR, n_particles=bad)
    with pytest.raises(ValueError, match="max_step"):
        gym.make(POUR, max_step=0.0)
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make(POUR, obs_mode="features")
    env = gym.make(POUR, obs_mode="state")
    with pytest.raises(ValueError, match="'mug' must be a mug index from 0 to 5"):
        env.reset(seed=0, options={"mug": 6})
    with pytest.raises(ValueError, match="mug_position"):
        env.reset(seed=0, options={"mug_position": [2.0, 0.0]})
    with pytest.raises(ValueError, match="particle_mass"):
        env.reset(seed=0, options={"particle_mass": 0.0})
    with pytest.raises(ValueError, match="camera_offset"):
        env.reset(seed=0, options={"camera_offset": 45})
    bandit = gym.make("SMC/PourBandit-v0", obs_mode="state")
    bandit.reset(seed=0)
    assert bandit.action_space.shape == (50, 7)
    with pytest.raises(ValueError, match=r"shape.*\(50, 7\)"):
        bandit.step(np.zeros((20, 7)))
    from smc_envs.experts import PourExpert

    with pytest.raises(ValueError, match="PourEnv"):
        PourExpert(gym.make("SMC/Throw-v0", obs_mode="state").unwrapped)
