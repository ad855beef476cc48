"""The data manager's four rules on constructed data, and relevance determination on ArmDynamics."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import smc_envs  # noqa: F401
from smc_agents.gp import ExactGP
from smc_agents.gp.data_manager import IncrementalGPDataset
from smc_agents.gp.forward_model import GPForwardModel, cost_relevant_dims
from smc_agents.gp_mpc import single_threaded


def sine_dataset(n: int = 30, **kwargs) -> IncrementalGPDataset:
    """A 1-D GP on sin(x), x in [0, 3], with fixed, known hyperparameters."""
    gp = ExactGP(1, 1)
    gp.set_hyperparameters(np.log([[0.5]]), np.log([1.0]), np.log([1e-4]))
    data = IncrementalGPDataset(gp, **kwargs)
    x = np.linspace(0.0, 3.0, n)[:, None]
    data.extend(x, np.sin(x))
    return data


def test_add_where_the_model_lacks_data():
    data = sine_dataset()
    decision = data.update(np.array([6.0]), np.array([np.sin(6.0)]))
    assert decision.rule == "add" and decision.variance_ratio > 0.5
    assert len(data) == 31 and data.counts["add"] == 1


def test_replace_the_closest_neighbour_at_noise_level():
    data = sine_dataset()
    closest = int(np.argmin(np.abs(data.gp.X[:, 0] - 1.51)))
    closest_id = int(data.ids[closest])
    decision = data.update(np.array([1.51]), np.array([np.sin(1.51)]))
    assert decision.rule == "replace" and decision.removed == [closest_id]
    assert len(data) == 30 and closest_id not in data.ids
    assert np.isclose(data.gp.X[:, 0], 1.51).any()


def test_replace_the_oldest_neighbour_when_asked():
    data = sine_dataset(replace="oldest")
    neighbours = data.neighbours(np.array([1.51]))
    oldest = int(data.ids[neighbours].min())
    decision = data.update(np.array([1.51]), np.array([np.sin(1.51)]))
    assert decision.rule == "replace" and decision.removed == [oldest]


def test_adapt_removes_interfering_neighbours_when_a_confident_prediction_is_wrong():
    data = sine_dataset(adapt_max_remove=None)
    neighbours = set(int(i) for i in data.ids[data.neighbours(np.array([1.5]))])
    assert len(neighbours) >= 2
    decision = data.update(np.array([1.5]), np.array([np.sin(1.5) + 2.0]))  # the system changed
    assert decision.rule == "adapt" and set(decision.removed) == neighbours
    assert len(data) == 30 - len(neighbours) + 1
    mean, _ = data.gp.predict(np.array([[1.5]]))
    assert mean[0, 0] == pytest.approx(np.sin(1.5) + 2.0, abs=0.05)  # it now predicts the new system


def test_one_adapt_removes_at_most_the_cap_keeping_the_closest_first():
    data = sine_dataset(adapt_max_remove=3)
    x = np.array([1.5])
    neighbours = data.neighbours(x)
    assert len(neighbours) > 3
    closest = data.ids[neighbours[np.argsort(-data.correlations(x)[neighbours])[:3]]]
    decision = data.update(x, np.array([np.sin(1.5) + 2.0]))
    assert decision.rule == "adapt" and sorted(decision.removed) == sorted(int(i) for i in closest)
    assert len(data) == 30 - 3 + 1
    with pytest.raises(ValueError, match="adapt_max_remove"):
        sine_dataset(adapt_max_remove=0)


def test_adapt_removes_the_neighbours_of_the_output_that_was_wrong():
    """Two outputs on shared inputs: a local one (short lengthscale) and a smooth one (long).

    A surprise in the smooth output must clear that output's neighbourhood, which is wider
    than the local output's; the local output's kernel would leave the interfering points in.
    """
    gp = ExactGP(1, 2)
    gp.set_hyperparameters(np.log([[0.1], [1.0]]), np.log([1.0, 1.0]), np.log([1e-4, 1e-4]))
    data = IncrementalGPDataset(gp, adapt_max_remove=None)
    x = np.linspace(0.0, 3.0, 30)[:, None]
    data.extend(x, np.hstack((np.sin(5 * x), np.cos(x))))
    query = np.array([1.5])
    local = set(int(i) for i in data.ids[data.neighbours(query)])  # default: the most local output
    smooth = set(int(i) for i in data.ids[np.flatnonzero(data.correlations(query, output=1) > data.neighbour_correlation)])
    assert local < smooth
    decision = data.update(query, np.array([np.sin(7.5), np.cos(1.5) + 1.0]))  # only the smooth output changed
    assert decision.rule == "adapt" and set(decision.removed) == smooth
    mean, _ = data.gp.predict(query[None])
    assert mean[0, 1] == pytest.approx(np.cos(1.5) + 1.0, abs=0.05)


def test_add_when_the_error_is_above_noise_but_not_a_change():
    data = sine_dataset(noise_threshold=2.0, adapt_threshold=1e9)
    decision = data.update(np.array([1.5]), np.array([np.sin(1.5) + 0.5]))
    assert decision.rule == "add"


def test_forget_the_oldest_beyond_the_cap():
    data = sine_dataset(n=10, max_points=10)
    first_ids = data.ids.copy()
    for k in range(5):
        data.update(np.array([10.0 + 3 * k]), np.array([0.0]))
    assert len(data) == 10 and data.counts["forget"] == 5
    assert set(first_ids[:5]).isdisjoint(data.ids) and set(first_ids[5:]) <= set(data.ids)


def test_rule_counts_and_state_round_trip():
    data = sine_dataset()
    data.update(np.array([6.0]), np.array([0.0]))
    data.update(np.array([1.51]), np.array([np.sin(1.51)]))
    copy = IncrementalGPDataset(ExactGP(1, 1))
    copy.load_state_dict(data.state_dict())
    assert copy.counts == data.counts and np.array_equal(copy.ids, data.ids)
    query = np.linspace(0, 6, 7)[:, None]
    np.testing.assert_allclose(copy.gp.predict(query)[0], data.gp.predict(query)[0], atol=1e-9)  # refactored vs updated


def arm_transitions(distractor_dims: int, steps: int = 300, seed: int = 0, distractor_type: str = "drift"):
    env = gym.make("SMC/ArmDynamics-v0", distractor_dims=distractor_dims, distractor_type=distractor_type)
    rng = np.random.default_rng(seed)
    states, actions, next_states = [], [], []
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        action = rng.uniform(-0.6, 0.6, 3)
        next_obs, _, terminated, truncated, _ = env.step(action)
        states.append(obs), actions.append(action), next_states.append(next_obs)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    return env.unwrapped, np.array(states), np.array(actions), np.array(next_states)


def test_relevance_determination_drops_distractors_and_keeps_the_arm():
    env, states, actions, next_states = arm_transitions(distractor_dims=3)
    model = GPForwardModel(states.shape[1], 3, max_points=400)
    with single_threaded():  # BLAS threads on these small matrices stall on a busy 2-core machine (CI)
        model.fit(states[:200], actions[:200], next_states[:200], env.task_cost, np.random.default_rng(0), n_restarts=0, max_fit_points=200)
    assert list(model.output_dims) == [0, 1, 2, 3, 4, 5]  # joint angles and velocities: what the cost needs
    assert list(model.input_state_dims) == [0, 1, 2, 3, 4, 5]  # distractors (9-11) and the static target (6-8) dropped
    assert list(model.input_action_dims) == [0, 1, 2]
    predicted, _ = model.predict(states[200:], actions[200:])
    error = np.abs(predicted[:, :6] - next_states[200:, :6]).mean()
    baseline = np.abs(states[200:, :6] - next_states[200:, :6]).mean()  # "nothing changes"
    assert error < 0.2 * baseline


def test_noise_distractors_are_dropped_from_few_points():
    """12 i.i.d. noise signals, 100 babbling points (GPMPC's first fit): before the predictability test, an ARD fit
    kept one noise input by chance, the closure made it an output, and its GP pulled in the other eleven."""
    env, states, actions, next_states = arm_transitions(distractor_dims=12, steps=100, distractor_type="noise")
    model = GPForwardModel(states.shape[1], 3)
    changing = np.ones(states.shape[1], dtype=bool)
    changing[6:9] = False  # the target stays put
    predictable = model._predictable(states, actions, next_states, changing)
    assert list(np.flatnonzero(changing & ~predictable)) == list(range(9, 21))  # every noise signal, and no arm dimension
    with single_threaded():
        model.fit(states, actions, next_states, env.task_cost, np.random.default_rng(0), n_restarts=1, max_fit_points=200)
    assert list(model.output_dims) == [0, 1, 2, 3, 4, 5]
    assert list(model.input_state_dims) == [0, 1, 2, 3, 4, 5]


def test_a_refit_keeps_the_dimensions_chosen_before_even_when_the_data_stops_exciting_them():
    """A balanced system's data no longer shows what its motion depends on; a refit must not forget it."""
    rng = np.random.default_rng(0)

    def transitions(n, velocity_spread):
        states = np.column_stack((rng.uniform(-1, 1, n), velocity_spread * rng.uniform(-1, 1, n)))
        actions = rng.uniform(-1, 1, (n, 1))
        next_states = states + np.column_stack((0.1 * states[:, 1], 0.1 * actions[:, 0]))
        return states, actions, next_states

    def cost(obs, action, next_obs):  # only the position matters
        return next_obs[..., 0] ** 2

    model = GPForwardModel(2, 1)
    model.fit(*transitions(120, 1.0), cost, rng, n_restarts=0)
    assert list(model.output_dims) == [0, 1] and list(model.input_state_dims) == [1]  # x' - x = 0.1 v: v matters
    # Then it was held at v = 0 (each step starts at rest): the position never moves in this data.
    model.fit(*transitions(120, 0.0), cost, rng, n_restarts=0, warm_start=True)
    assert list(model.output_dims) == [0, 1] and list(model.input_state_dims) == [1]


def test_a_cost_with_a_nan_gradient_is_an_error_not_irrelevance():
    """sqrt(sum(x**2)) has a NaN gradient at 0 (a state at its goal): before, the relevance test kept no output at all."""
    import torch

    rng = np.random.default_rng(1)
    states, actions = rng.normal(size=(20, 3)), rng.normal(size=(20, 1))
    states[7, :2] = 0.0  # exactly at the goal

    def unsafe_distance(obs, action, next_obs):
        return (next_obs[..., :2] ** 2).sum(-1) ** 0.5

    def safe_distance(obs, action, next_obs):
        return ((next_obs[..., :2] ** 2).sum(-1) + 1e-12) ** 0.5

    with pytest.raises(ValueError, match=r"task cost .*unsafe_distance has a NaN or infinite gradient .*dimensions \[0, 1\] on 1 of 20"):
        cost_relevant_dims(unsafe_distance, states, actions)
    np.testing.assert_array_equal(cost_relevant_dims(safe_distance, states, actions), [True, True, False])
    np.testing.assert_array_equal(cost_relevant_dims(lambda o, a, n: torch.linalg.vector_norm(n[..., :2], dim=-1), states, actions),
                                  [True, True, False])  # torch's norm is safe at zero too
    next_states = states + 0.1 * np.column_stack((actions, actions, np.zeros(20)))
    with pytest.raises(ValueError, match="unsafe_distance"):
        GPForwardModel(3, 1).fit(states, actions, next_states, unsafe_distance, rng, n_restarts=0)


def test_compiled_rollout_matches_the_numpy_gp_and_its_jacobians_match_finite_differences():
    """`rollout_with_jacobians` (compiled) against `predict_mean` / `predict_distribution` step by step (numpy), on a
    model that drops inputs (distractors) and keeps dims it does not model (the target), with a disturbance."""
    env, states, actions, next_states = arm_transitions(distractor_dims=3)
    model = GPForwardModel(states.shape[1], 3)
    with single_threaded():
        model.fit(states[:150], actions[:150], next_states[:150], env.task_cost, np.random.default_rng(0), n_restarts=0)
    assert len(model.input_state_dims) < model.state_dim  # a partial model: the index maps are exercised
    rng = np.random.default_rng(1)
    plans = rng.uniform(-1, 1, (2, 5, 3))
    start, disturbance = states[160], rng.normal(0.0, 0.01, model.state_dim)
    rollout = model.rollout_with_jacobians(start, plans, 2, disturbance)
    expected = np.repeat(start[None], 2, axis=0)
    for k in range(5):
        if k < 2:
            _, _, ratio = model.predict_distribution(expected, plans[:, k])
            np.testing.assert_allclose(rollout["ratios"][:, k], ratio, rtol=1e-7, atol=1e-10)
        else:
            assert np.all(np.isnan(rollout["ratios"][:, k]))
        expected = model.predict_mean(expected, plans[:, k]) + disturbance
        np.testing.assert_allclose(rollout["states"][k + 1], expected, rtol=1e-10, atol=1e-12)
    here, first = np.repeat(start[None], 2, axis=0), plans[:, 0]

    def central(measure, wrt, size):  # d measure(state, action) / d wrt at the first step, by central differences
        columns = []
        for j in range(size):
            bump = np.zeros(size)
            bump[j] = 1e-6
            up = measure(here + bump, first) if wrt == "state" else measure(here, first + bump)
            down = measure(here - bump, first) if wrt == "state" else measure(here, first - bump)
            columns.append((up - down) / 2e-6)
        return np.stack(columns, axis=-1)

    ratio_of = lambda s, a: model.predict_distribution(s, a)[2]  # noqa: E731
    np.testing.assert_allclose(rollout["d_next_d_state"][0], central(model.predict_mean, "state", model.state_dim), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(rollout["d_next_d_action"][0], central(model.predict_mean, "action", 3), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(rollout["d_ratio_d_state"][0], central(ratio_of, "state", model.state_dim), rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(rollout["d_ratio_d_action"][0], central(ratio_of, "action", 3), rtol=1e-3, atol=1e-6)
