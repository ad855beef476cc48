"""The planners on a model whose answers are known: a point that moves by 0.1 x action a step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from smc_agents.planning import ModelRRTStar, optimise_actions

GOAL = torch.tensor([1.0, 0.6], dtype=torch.float64)


def rollout_from_steps(step_with_jacobians, state, actions, variance_steps, disturbance=None):
    """`rollout_with_jacobians`'s arrays from a one-step model: the layout the planner reads."""
    states, steps = [np.repeat(np.asarray(state, dtype=np.float64)[None], len(actions), axis=0)], []
    for k in range(actions.shape[1]):
        step = step_with_jacobians(states[-1], actions[:, k])
        steps.append(step)
        states.append(step["next"] + (0.0 if disturbance is None else disturbance))
    ratios = np.stack([step["ratio"] for step in steps], axis=1)
    ratios[:, variance_steps:] = np.nan
    return {"states": np.stack(states), "ratios": ratios,
            **{name: np.stack([step[name] for step in steps]) for name in
               ("d_next_d_state", "d_next_d_action", "d_ratio_d_state", "d_ratio_d_action")}}


class PointModel:
    """s' = s + 0.1 a; the model 'knows' only the band |y| <= 0.8 (variance 0 inside, 1 outside)."""

    def rollout_with_jacobians(self, state, actions, variance_steps, disturbance=None):
        return rollout_from_steps(self.step_with_jacobians, state, actions, variance_steps, disturbance)

    def step(self, states, actions, with_variance=True):
        next_states = states + 0.1 * actions
        known = (next_states[:, 1].abs() <= 0.8).to(torch.float64)
        return next_states, 1.0 - known

    def step_with_jacobians(self, states, actions, with_variance=True):
        next_states = states + 0.1 * actions
        batch = len(states)
        return {
            "next": next_states,
            "ratio": (np.abs(next_states[:, 1]) > 0.8).astype(float),
            "d_next_d_state": np.broadcast_to(np.eye(2), (batch, 2, 2)).copy(),
            "d_next_d_action": np.broadcast_to(0.1 * np.eye(2), (batch, 2, 2)).copy(),
            "d_ratio_d_state": np.zeros((batch, 2)),
            "d_ratio_d_action": np.zeros((batch, 2)),
        }


def distance_cost(obs, action, next_obs):
    return ((next_obs - GOAL) ** 2).sum(-1) ** 0.5


def test_local_optimiser_moves_toward_the_goal_inside_the_trust_region():
    start = np.zeros(2)
    plan = optimise_actions(PointModel(), distance_cost, start, np.zeros((2, 4, 2)), iterations=30, variance_bound=0.5)
    zero_cost = 4 * float(np.linalg.norm(GOAL.numpy()))
    assert plan.cost < 0.8 * zero_cost
    assert plan.actions.shape == (4, 2) and np.all(np.abs(plan.actions) <= 1.0)
    assert np.all(plan.variance_ratios <= 0.5)


def test_rrt_star_finds_a_path_to_the_goal_through_known_transitions():
    planner = ModelRRTStar(PointModel(), distance_cost, 2, np.array([-0.2, -1.0]), np.array([1.2, 1.0]),
                           variance_bound=0.5, iterations=400, rewire_radius=0.15, steer_tolerance=0.05,
                           rng=np.random.default_rng(0))
    tree = planner.plan(np.zeros(2))
    path, arrival = tree.actions, tree.arrival
    assert len(path) >= 8  # at least 1.17 / 0.1 steps
    state = np.zeros(2)
    for action in path:
        state = state + 0.1 * action
        assert abs(state[1]) <= 0.8  # never leaves what the model knows
    assert np.linalg.norm(state - GOAL.numpy()) == arrival or abs(np.linalg.norm(state - GOAL.numpy()) - arrival) < 1e-9
    assert arrival < 0.1
    assert planner.rewires > 0  # rewiring found cheaper parents


def test_rrt_star_frontier_path_ends_at_the_edge_of_what_the_model_knows():
    """A goal outside the known band: the cheapest node cannot reach it; the frontier path goes
    as far as the model knows (|y| up to 0.8), without leaving the band."""
    def far_goal_cost(obs, action, next_obs):
        return ((next_obs - torch.tensor([0.0, 3.0], dtype=torch.float64)) ** 2).sum(-1) ** 0.5

    planner = ModelRRTStar(PointModel(), far_goal_cost, 2, np.array([-0.5, -0.5]), np.array([0.5, 0.5]),
                           variance_bound=0.5, iterations=300, rng=np.random.default_rng(1))
    tree = planner.plan(np.zeros(2))
    states = np.cumsum(0.1 * tree.frontier_actions, axis=0)
    assert len(states) >= 5 and np.all(np.abs(states[:, 1]) <= 0.8)
    assert tree.reach == pytest.approx(np.linalg.norm(states[-1]), rel=1e-9)  # the box is 1 wide: distances are in state units
    assert tree.reach > 0.7  # past the data's box (0.5 from the start), to the edge of the known band
    assert tree.arrival > 2.2  # nothing the model knows comes close to the goal


def test_rollout_gradient_equals_finite_differences():
    from smc_agents.planning import rollout_with_gradient

    class Curved(PointModel):
        """s' = s + 0.1 tanh(a) + 0.05 sin(s): a model with real Jacobians."""

        def step_with_jacobians(self, states, actions, with_variance=True):
            next_states = states + 0.1 * np.tanh(actions) + 0.05 * np.sin(states)
            ratio = 0.5 * (next_states**2).sum(axis=1)
            d_state = np.eye(2)[None] + 0.05 * np.cos(states)[:, :, None] * np.eye(2)[None]
            d_action = 0.1 * (1 - np.tanh(actions) ** 2)[:, :, None] * np.eye(2)[None]
            return {"next": next_states, "ratio": ratio, "d_next_d_state": d_state, "d_next_d_action": d_action,
                    "d_ratio_d_state": np.einsum("bs,bst->bt", next_states, d_state),
                    "d_ratio_d_action": np.einsum("bs,bsa->ba", next_states, d_action)}

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (2, 4, 2))
    args = (0.01, 10.0, 3, np.array([0.2, -0.1]), 0.5)
    start = np.array([0.3, 0.1])
    loss, gradient, _, _ = rollout_with_gradient(Curved(), distance_cost, start, actions, *args)
    numeric = np.zeros_like(actions)
    for index in np.ndindex(actions.shape):
        up, down = actions.copy(), actions.copy()
        up[index] += 1e-6
        down[index] -= 1e-6
        numeric[index] = (rollout_with_gradient(Curved(), distance_cost, start, up, *args)[0].sum()
                          - rollout_with_gradient(Curved(), distance_cost, start, down, *args)[0].sum()) / 2e-6
    np.testing.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-7)
