"""The planners on a model whose answers are known: a point that moves by 0.1 x action a step."""

from __future__ import annotations

import numpy as np
import torch

from smc_agents.planning import ModelRRTStar, optimise_actions

GOAL = torch.tensor([1.0, 0.6], dtype=torch.float64)


class PointModel:
    """s' = s + 0.1 a; the model 'knows' only the band |y| <= 0.8 (variance 0 inside, 1 outside)."""

    def step(self, states, actions, with_variance=True):
        next_states = states + 0.1 * actions
        known = (next_states[:, 1].abs() <= 0.8).to(torch.float64)
        return next_states, 1.0 - known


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
    path, arrival = planner.plan(np.zeros(2))
    assert len(path) >= 8  # at least 1.17 / 0.1 steps
    state = np.zeros(2)
    for action in path:
        state = state + 0.1 * action
        assert abs(state[1]) <= 0.8  # never leaves what the model knows
    assert np.linalg.norm(state - GOAL.numpy()) == arrival or abs(np.linalg.norm(state - GOAL.numpy()) - arrival) < 1e-9
    assert arrival < 0.1
    assert planner.rewires > 0  # rewiring found cheaper parents
