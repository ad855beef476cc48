"""The conformance suite: every registered id behaves like a Gymnasium MuJoCo v5 env.

Parametrised over `smc_envs.registered_ids()`, so a task is covered the moment it is registered.
"""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.envs.mujoco.utils import check_mujoco_reset_state
from gymnasium.utils.env_checker import check_env as gym_check_env, data_equivalence
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import smc_envs
from conftest import ALL_IDS, BANDIT_IDS, EPISODIC_IDS

# Goal-reaching tasks offer obs_mode="goal" (a GoalEnv-style dict): the suite runs over it too.
GOAL_IDS = [env_id for env_id in EPISODIC_IDS if "goal" in smc_envs.bandit.load_task_class(gym.spec(env_id).entry_point).obs_modes]
# (id, make kwargs): every registered id as registered, and every goal-reaching task in goal mode.
VARIANTS = [(env_id, {}) for env_id in ALL_IDS] + [(env_id, {"obs_mode": "goal"}) for env_id in GOAL_IDS]
VARIANT_IDS = [env_id + "".join(f"-{value}" for value in kwargs.values()) for env_id, kwargs in VARIANTS]

# The only warnings Gymnasium's own test-suite tolerates from check_env.
TOLERATED_WARNINGS = (
    "A Box observation space minimum value is -infinity. This is probably too low.",
    "A Box observation space maximum value is infinity. This is probably too high.",
    "For Box action spaces, we recommend using a symmetric and normalized space (range=[-1, 1] or [0, 1]).",
)


def untolerated(caught: list[warnings.WarningMessage]) -> list[str]:
    messages = [str(w.message) for w in caught]
    return [m for m in messages if not any(t in m for t in TOLERATED_WARNINGS)]


def all_finite(obs) -> bool:
    parts = obs.values() if isinstance(obs, dict) else [obs]
    return all(np.isfinite(part).all() for part in parts)


# A bandit step is a whole open-loop trajectory (a pour is about 0.6 s of simulation): its rollouts are capped at this.
BANDIT_ROLLOUT_STEPS = 10


def rollout(env: gym.Env, seed: int, steps: int) -> list[tuple]:
    """Seeded random rollout: (obs, reward, terminated, truncated, info) per step, reseeding on done."""
    if env.spec is not None and env.spec.id in BANDIT_IDS:
        steps = min(steps, BANDIT_ROLLOUT_STEPS)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    records = [(obs, 0.0, False, False, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        records.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            records.append((obs, 0.0, False, False, info))
    return records


@pytest.mark.parametrize("env_id, kwargs", VARIANTS, ids=VARIANT_IDS)
def test_gymnasium_check_env(env_id, kwargs):
    env = gym.make(env_id, **kwargs).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env, skip_render_check=True)
    assert untolerated(caught) == []
    env.close()


@pytest.mark.parametrize("env_id, kwargs", VARIANTS, ids=VARIANT_IDS)
def test_passive_checker_silent(env_id, kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id, **kwargs)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id, kwargs", VARIANTS, ids=VARIANT_IDS)
def test_sb3_check_env(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    if kwargs.get("obs_mode") == "goal":
        env = env.unwrapped  # SB3's GoalEnv checks call env.compute_reward, which gymnasium's wrappers do not forward
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True, skip_render_check=True)
    assert untolerated(caught) == []
    env.close()


@pytest.mark.parametrize("env_id, kwargs", VARIANTS, ids=VARIANT_IDS)
def test_seeded_rollouts_are_bit_identical(env_id, kwargs):
    first = rollout(gym.make(env_id, **kwargs), seed=7, steps=50)
    second = rollout(gym.make(env_id, **kwargs), seed=7, steps=50)
    assert len(first) == len(second)
    for a, b in zip(first, second):
        assert data_equivalence(a[0], b[0], exact=True)
        assert a[1] == b[1] and a[2] == b[2] and a[3] == b[3]
        assert data_equivalence(a[4], b[4], exact=True)
    different = rollout(gym.make(env_id, **kwargs), seed=8, steps=5)
    assert not data_equivalence(first[1][0], different[1][0], exact=True)


@pytest.mark.parametrize("env_id, kwargs", VARIANTS, ids=VARIANT_IDS)
def test_observations_finite_and_in_space(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    for obs, reward, terminated, truncated, info in rollout(env, seed=3, steps=60):
        assert env.observation_space.contains(obs)
        assert all_finite(obs) and np.isfinite(reward)
        assert type(reward) is float and type(terminated) is bool and type(truncated) is bool


@pytest.mark.parametrize("env_id, kwargs", VARIANTS, ids=VARIANT_IDS)
def test_pickle_round_trip(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    clone = pickle.loads(pickle.dumps(env))
    obs_a, info_a = env.reset(seed=123)
    obs_b, info_b = clone.reset(seed=123)
    assert data_equivalence(obs_a, obs_b, exact=True) and data_equivalence(info_a, info_b, exact=True)
    action = env.action_space.sample()
    assert data_equivalence(env.step(action), clone.step(action), exact=True)


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_mujoco_reset_state(env_id):
    env = gym.make(env_id).unwrapped
    check_mujoco_reset_state(env, seed=1234, state_type=mujoco.mjtState.mjSTATE_INTEGRATION)


@pytest.mark.parametrize("env_id, kwargs", VARIANTS, ids=VARIANT_IDS)
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(env_id, kwargs, mode):
    # Subprocesses are spawned: a forked child inherits this process's EGL contexts (earlier tests rendered) and hangs
    # when it renders (camera tasks render every step).
    vector_kwargs = {"context": "spawn"} if mode == "async" else None
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, vector_kwargs=vector_kwargs, **kwargs)
    obs, _ = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)
    for _ in range(3):
        obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert rewards.shape == (2,) and all_finite(obs) and envs.observation_space.contains(obs)
    envs.close()


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
@pytest.mark.parametrize("render_mode", ["rgb_array", "depth_array", "rgbd_tuple"])
def test_render_modes(env_id, render_mode):
    env = gym.make(env_id, render_mode=render_mode, width=96, height=72)
    env.reset(seed=0)
    for _ in range(2):
        frame = env.render()
        if render_mode == "rgb_array":
            assert frame.shape == (72, 96, 3) and frame.dtype == np.uint8 and frame.std() > 0
        elif render_mode == "depth_array":
            assert frame.shape == (72, 96) and np.issubdtype(frame.dtype, np.floating)
        else:
            rgb, depth = frame
            assert rgb.shape == (72, 96, 3) and depth.shape == (72, 96)
        env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_pixel_and_dict_observations(env_id):
    env = gym.make(env_id, obs_mode="dict")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["pixels"].shape == (64, 64, 3) and obs["pixels"].dtype == np.uint8
    state_env = gym.make(env_id, obs_mode="state")
    state_obs, _ = state_env.reset(seed=0)
    np.testing.assert_array_equal(obs["state"], state_obs)
    if "features" in obs:  # camera tasks: the dict's features are the features observation
        np.testing.assert_array_equal(obs["features"], gym.make(env_id, obs_mode="features").reset(seed=0)[0])
    again = gym.make(env_id, obs_mode="pixels")
    pixels, _ = again.reset(seed=0)
    np.testing.assert_array_equal(pixels, obs["pixels"])  # images are deterministic too
    action = env.action_space.sample()
    np.testing.assert_array_equal(again.step(action)[0], env.step(action)[0]["pixels"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(gym.make(env_id, obs_mode="pixels").unwrapped, skip_render_check=True)
    assert untolerated(caught) == []


# ---- bad input ---------------------------------------------------------------------------

@pytest.mark.parametrize("env_id", ALL_IDS)
def test_bad_actions_raise(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    shape = env.action_space.shape
    with pytest.raises(ValueError, match=r"^Action dimension mismatch\. Expected \(.*\), found \(.*\).*shape"):
        env.step(np.zeros((*shape, 2)))
    with pytest.raises(ValueError, match=r"^Action dimension mismatch\. Expected "):
        env.step(np.zeros(shape[:-1] + (shape[-1] + 1,)))
    for bad in (np.nan, np.inf, -np.inf):
        action = np.zeros(shape)
        action.flat[0] = bad
        with pytest.raises(ValueError, match="NaN or infinite"):
            env.step(action)


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_out_of_range_actions_are_clipped(env_id):
    env_a, env_b = gym.make(env_id), gym.make(env_id)
    env_a.reset(seed=0)
    env_b.reset(seed=0)
    big = np.full(env_a.action_space.shape, 5.0)
    assert data_equivalence(env_a.step(big), env_b.step(np.ones_like(big)), exact=True)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_bad_modes_and_kwargs_raise(env_id):
    with pytest.raises(ValueError, match="accepted values"):
        gym.make(env_id, obs_mode="telepathy")
    with pytest.raises(ValueError, match="accepted values"):
        gym.make(env_id, reward_mode="money")
    with pytest.raises(TypeError, match="not_an_argument"):
        gym.make(env_id, not_an_argument=1)
    env = gym.make(env_id)
    with pytest.raises(ValueError, match="accepted"):
        env.reset(options={"not_an_option": 1})


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_malformed_xml_file_raises(env_id, tmp_path):
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body name='x'><geom type='sphere'</body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="xml_file"):
        gym.make(env_id, xml_file=str(broken))
    wrong = tmp_path / "wrong.xml"
    wrong.write_text("<mujoco><worldbody><body name='x'><joint type='hinge'/><geom type='sphere' size='0.1'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="xml_file"):
        gym.make(env_id, xml_file=str(wrong))
    with pytest.raises(ValueError, match="xml_file"):
        gym.make(env_id, xml_file=str(tmp_path / "missing.xml"))


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_instability_ends_episode_without_nan(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e30  # an exploding state
    with pytest.warns(smc_envs.base.MujocoWarning, match="unstable"):  # MuJoCo's warning, as a Python warning
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert terminated and info["sim_unstable"] is True
    assert np.isfinite(obs).all() and np.isfinite(reward)


# ---- the info and model-based contracts ---------------------------------------------------

@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("reward_mode", ["dense", "terminal", "qualitative"])
def test_info_contract_and_reward_terms_sum(env_id, reward_mode):
    env = gym.make(env_id, reward_mode=reward_mode)
    for obs, reward, terminated, truncated, info in rollout(env, seed=5, steps=40)[1:]:
        terms = [value for key, value in info.items() if key.startswith("reward_")]
        if terms:
            assert sum(terms) == reward
        assert type(info["is_success"]) is bool and type(info["sim_unstable"]) is bool
        assert info["task_error"] >= 0 and info["qualitative_reward"] in (0, 1, 2, 3)
        assert np.isfinite(info["task_state"]).all()


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
@pytest.mark.parametrize("reward_mode", ["terminal", "qualitative"])
@pytest.mark.parametrize("length", [7, 12, None])
def test_terminal_and_qualitative_rewards_come_on_the_last_step_however_long(env_id, reward_mode, length):
    """gym.make(..., max_episode_steps=N) ends every episode with its final reward, whatever N."""
    env = gym.make(env_id, reward_mode=reward_mode, max_episode_steps=length)
    expected_length = length or gym.spec(env_id).max_episode_steps
    for seed in (1, 2):
        env.reset(seed=seed)
        for step in range(1, expected_length + 1):
            obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
            if terminated or truncated:
                break
            assert reward == 0.0
        assert truncated == (step == expected_length) and (terminated or truncated)
        # the task's terminal reward of its final task error (minus the error, unless the task says otherwise)
        final = env.unwrapped._terminal_reward(info["task_error"]) if reward_mode == "terminal" else float(info["qualitative_reward"])
        assert reward == final and (reward != 0.0 or reward_mode == "qualitative")


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_explicit_episode_steps_must_agree_with_the_time_limit(env_id):
    env = gym.make(env_id, reward_mode="terminal", episode_steps=9, max_episode_steps=9)
    env.reset(seed=0)
    rewards = [env.step(np.zeros(env.action_space.shape))[1] for _ in range(9)]
    assert rewards[:8] == [0.0] * 8 and rewards[8] != 0.0
    with pytest.raises(ValueError, match="episode_steps=9 but the TimeLimit ends episodes after max_episode_steps=20"):
        gym.make(env_id, episode_steps=9, max_episode_steps=20).reset(seed=0)
    direct = gym.make(env_id).unwrapped.__class__(reward_mode="terminal", episode_steps=5)  # no TimeLimit: its own length
    direct.reset(seed=0)
    assert [direct.step(np.zeros(direct.action_space.shape))[1] != 0.0 for _ in range(5)] == [False] * 4 + [True]
    assert type(direct).default_episode_steps == type(direct)(reward_mode="terminal").episode_steps


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_task_cost_is_minus_dense_reward(env_id):
    env = gym.make(env_id, obs_mode="state")  # task_cost takes state observations (a camera task's default is its image)
    unwrapped = env.unwrapped
    obs_list, action_list, next_list, rewards = [], [], [], []
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    for _ in range(60):
        action = env.action_space.sample() * 1.3  # some out of range: task_cost clips like step
        next_obs, reward, terminated, truncated, _ = env.step(action)
        obs_list.append(obs), action_list.append(action), next_list.append(next_obs), rewards.append(reward)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    batch = [torch.tensor(np.array(x), dtype=torch.float64, requires_grad=True) for x in (obs_list, action_list, next_list)]
    cost = unwrapped.task_cost(*batch)
    assert cost.shape == (len(rewards),)
    np.testing.assert_allclose(cost.detach().numpy(), -np.array(rewards), rtol=1e-12, atol=1e-12)
    cost.sum().backward()
    assert torch.isfinite(batch[2].grad).all() and batch[2].grad.abs().sum() > 0
    assert np.isfinite(unwrapped.goal).all()


@pytest.mark.parametrize("env_id", [i for i in EPISODIC_IDS if hasattr(gym.make(i).unwrapped, "task_cost_gradient")])
def test_closed_form_task_cost_gradient_equals_autograd(env_id):
    """A task's `task_cost_gradient` (the planners' fast path) gives task_cost and its autograd gradients."""
    env = gym.make(env_id, obs_mode="state")
    unwrapped = env.unwrapped
    env.action_space.seed(1)
    obs, _ = env.reset(seed=1)
    obs_list, action_list, next_list = [], [], []
    for step in range(40):
        action = env.action_space.sample() * 1.3  # some clipped
        if step % 5 == 0:
            action[0] = 1.0  # on the bound: the clip passes the gradient there
        next_obs, _, terminated, truncated, _ = env.step(action)
        obs_list.append(obs), action_list.append(action), next_list.append(next_obs)
        obs = env.reset()[0] if terminated or truncated else next_obs
    arrays = [np.array(x, dtype=np.float64).reshape(len(obs_list) // 2, 2, -1) for x in (obs_list, action_list, next_list)]  # any batch shape
    tensors = [torch.tensor(x, requires_grad=True) for x in arrays]
    cost = unwrapped.task_cost(*tensors)
    expected = torch.autograd.grad(cost.sum(), tensors, allow_unused=True)
    closed_form = unwrapped.task_cost_gradient(*arrays)
    np.testing.assert_allclose(closed_form[0], cost.detach().numpy(), rtol=1e-12, atol=1e-12)
    for got, grad, array in zip(closed_form[1:], expected, arrays):
        np.testing.assert_allclose(got, np.zeros(array.shape) if grad is None else grad.numpy(), rtol=1e-12, atol=1e-12)
    assert np.isfinite(closed_form[3]).all()


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_reset_info_has_the_state_keys(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    for key in ("is_success", "task_error", "qualitative_reward", "task_state", "sim_unstable"):
        assert key in info


# ---- the bandit interface ---------------------------------------------------------------------

@pytest.mark.parametrize("env_id", BANDIT_IDS)
def test_bandit_equals_episodic_replay(env_id):
    episodic_id = env_id.replace("Bandit", "")
    bandit = gym.make(env_id)
    horizon = bandit.unwrapped.horizon
    episodic = gym.make(episodic_id, reward_mode="terminal", max_episode_steps=horizon)  # GazeForwardModel's bandit: 1 of 10 steps
    assert bandit.action_space.shape == (horizon, *episodic.action_space.shape)
    rng = np.random.default_rng(0)
    trajectory = rng.uniform(-0.3, 0.3, size=bandit.action_space.shape).astype(np.float32)
    obs_b, _ = bandit.reset(seed=11)
    obs_e, _ = episodic.reset(seed=11)
    np.testing.assert_array_equal(obs_b, obs_e)
    final_b, reward_b, terminated_b, _, info_b = bandit.step(trajectory)
    total, steps = 0.0, 0
    for row in trajectory:
        final_e, reward_e, terminated_e, truncated_e, info_e = episodic.step(row)
        total += reward_e
        steps += 1
        if terminated_e or truncated_e:
            break
    assert terminated_b is True
    assert info_b["rollout_steps"] == steps
    np.testing.assert_array_equal(final_b, final_e)
    assert reward_b == total
    assert info_b["task_error"] == info_e["task_error"] and info_b["is_success"] == info_e["is_success"]
