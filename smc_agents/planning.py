"""Planning over a learned forward model: local gradient optimisation and a global RRT*.

Both plan only where the model knows what will happen: a transition whose normalised
predictive variance exceeds `variance_bound` is penalised (local) or rejected (global).
This is the trust region of the thesis (section 3.2): the robot acts inside the part of
the state-action space it has data for, and explores at its edge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numba
import numpy as np
import scipy.optimize
import torch

CostFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


class Model(Protocol):
    def step(self, states: torch.Tensor, actions: torch.Tensor, with_variance: bool = True) -> tuple[torch.Tensor, torch.Tensor]: ...


class DifferentiableModel(Protocol):
    """What `optimise_actions` needs of a model: a mean rollout with its Jacobians (see `GPForwardModel`)."""

    def rollout_with_jacobians(self, state: np.ndarray, actions: np.ndarray, variance_steps: int,
                               disturbance: np.ndarray | None = None) -> dict[str, np.ndarray]: ...


@dataclass
class LocalPlan:
    actions: np.ndarray  # (horizon, action_dim), the best sequence
    cost: float  # its predicted cost over the horizon
    variance_ratios: np.ndarray  # (horizon,) normalised predictive variance along it (nan: not checked)


@numba.njit(cache=True)
def _chain_rule(d_current, d_taken, d_following, d_next_d_state, d_next_d_action):  # pragma: no cover - compiled
    """The gradient (B, H, A) of a rollout's loss with respect to its actions, backward through the dynamics.

    `d_current`, `d_taken`, `d_following` are the loss's direct gradients (H, B, .) with respect
    to each transition's state, action and next state; the Jacobians (H, B, S, S) and (H, B, S, A)
    those of the model's next state. A loop in compiled code: in numpy its many tiny products
    cost more than the rest of the backward pass.
    """
    horizon, batch, state_dim = d_current.shape
    action_dim = d_taken.shape[2]
    gradient = np.empty((batch, horizon, action_dim))
    later = np.zeros(state_dim)  # dL/d s_{k+1} through the terms after transition k
    d_next = np.empty(state_dim)
    for b in range(batch):
        later[:] = 0.0
        for k in range(horizon - 1, -1, -1):
            for s in range(state_dim):
                d_next[s] = d_following[k, b, s] + later[s]
            for a in range(action_dim):
                total = d_taken[k, b, a]
                for s in range(state_dim):
                    total += d_next[s] * d_next_d_action[k, b, s, a]
                gradient[b, k, a] = total
            for t in range(state_dim):
                total = d_current[k, b, t]
                for s in range(state_dim):
                    total += d_next[s] * d_next_d_state[k, b, s, t]
                later[t] = total
    return gradient


def autograd_cost_gradient(cost_fn: CostFn) -> Callable[..., tuple[np.ndarray, ...]]:
    """A torch cost as numpy `(obs, action, next_obs) -> (cost, d_obs, d_action, d_next_obs)`, by autograd."""

    def with_gradient(obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> tuple[np.ndarray, ...]:
        inputs = [torch.from_numpy(np.asarray(x, dtype=np.float64)).requires_grad_() for x in (obs, action, next_obs)]
        cost = cost_fn(*inputs)
        grads = torch.autograd.grad(cost.sum(), inputs, allow_unused=True)
        return (cost.detach().numpy(), *(np.zeros(x.shape) if g is None else g.numpy() for g, x in zip(grads, inputs)))

    return with_gradient


def rollout_with_gradient(
    model: DifferentiableModel,
    cost_fn: CostFn,
    state: np.ndarray,
    actions: np.ndarray,
    variance_bound: float,
    trust_penalty: float,
    variance_steps: int | None,
    previous_action: np.ndarray | None,
    smoothness: float,
    disturbance: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Loss of action sequences (B, H, A) and its exact gradient, by backpropagation.

    The forward pass follows the model's mean with `model.rollout_with_jacobians`; the task
    cost of all H x B transitions and its gradients are one call (`cost_fn.with_gradient` where
    the cost has it, else torch autograd on `cost_fn`); the chain rule through the dynamics
    runs on the model's Jacobians in compiled code (`_chain_rule`), so no torch graph is built
    through the rollout. `disturbance` (S,), when given, is added to every predicted next
    state (a constant offset: the Jacobians are unchanged). Returns (loss (B,), gradient,
    cost (B,), variance ratios (B, H)).
    """
    batch, horizon, action_dim = actions.shape
    checked = horizon if variance_steps is None else min(variance_steps, horizon)
    rollout = model.rollout_with_jacobians(state, actions, checked, disturbance)
    states = rollout["states"]  # (H+1, B, S)
    taken = np.ascontiguousarray(actions.transpose(1, 0, 2), dtype=np.float64)
    with_gradient = getattr(cost_fn, "with_gradient", None)
    costs, d_current, d_taken, d_following = (with_gradient or autograd_cost_gradient(cost_fn))(states[:-1], taken, states[1:])
    # the trust region's penalty on the checked steps, and its gradient through the variance ratio
    over = np.maximum(rollout["ratios"][:, :checked] - variance_bound, 0.0)  # (B, checked)
    excess = (over**2).sum(axis=1)
    push = (2.0 * trust_penalty * over.T)[:, :, None]  # (checked, B, 1)
    d_taken[:checked] += push * rollout["d_ratio_d_action"][:checked]
    d_current[:checked] += push * rollout["d_ratio_d_state"][:checked]
    gradient = _chain_rule(d_current, d_taken, d_following, rollout["d_next_d_state"], rollout["d_next_d_action"])
    cost = costs.sum(axis=0)
    loss = cost + trust_penalty * excess
    if smoothness:
        sequence = actions if previous_action is None else np.concatenate((np.repeat(previous_action[None, None], batch, 0), actions), axis=1)
        change = sequence[:, 1:] - sequence[:, :-1]
        loss = loss + smoothness * (change**2).sum(axis=(1, 2))
        on_sequence = np.zeros_like(sequence)
        on_sequence[:, 1:] += 2.0 * smoothness * change
        on_sequence[:, :-1] -= 2.0 * smoothness * change
        gradient = gradient + on_sequence[:, sequence.shape[1] - horizon:]
    return loss, gradient, cost, rollout["ratios"]


def optimise_actions(
    model: DifferentiableModel,
    cost_fn: CostFn,
    state: np.ndarray,
    initial: np.ndarray,
    iterations: int = 8,
    variance_bound: float = 0.1,
    trust_penalty: float = 100.0,
    variance_steps: int | None = None,
    previous_action: np.ndarray | None = None,
    smoothness: float = 0.0,
    disturbance: np.ndarray | None = None,
) -> LocalPlan:
    """Gradient-based optimisation of action sequences in [-1, 1], best of a batch.

    `initial` is (batch, horizon, action_dim): warm start and restarts, optimised together
    (their losses are independent) by L-BFGS-B with the bounds, using at most `iterations`
    evaluations of the loss and its exact gradient (`rollout_with_gradient`). The loss is
    the predicted cost, plus `trust_penalty` times the squared excess of variance over the
    bound, plus `smoothness` times the squared change between consecutive actions (from
    `previous_action`, the one just executed): an input-rate penalty that keeps the
    controller from chattering around a kink of the cost. `disturbance` is added to every
    predicted next state (offset-free MPC; see `rollout_with_gradient`).
    """
    shape = initial.shape
    previous = None if previous_action is None else np.asarray(previous_action, dtype=np.float64)
    options = (variance_bound, trust_penalty, variance_steps, previous, smoothness, disturbance)

    evaluated: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # x -> (loss, cost, ratios), to skip a re-evaluation

    def loss_and_grad(flat: np.ndarray) -> tuple[float, np.ndarray]:
        loss, gradient, cost, ratios = rollout_with_gradient(model, cost_fn, state, flat.reshape(shape), *options)
        evaluated[flat.tobytes()] = (loss, cost, ratios)
        return float(loss.sum()), gradient.ravel()

    start = np.clip(np.asarray(initial, dtype=np.float64), -1.0, 1.0).ravel()
    result = scipy.optimize.minimize(loss_and_grad, start, jac=True, method="L-BFGS-B", bounds=[(-1.0, 1.0)] * start.size,
                                     options={"maxfun": max(int(iterations), 1), "maxiter": max(int(iterations), 1)})
    flat = np.clip(result.x, -1.0, 1.0)
    actions = flat.reshape(shape)
    if flat.tobytes() in evaluated:  # L-BFGS-B returns a point it evaluated (clipping changes nothing in the bounds)
        loss, cost, ratios = evaluated[flat.tobytes()]
    else:
        loss, _, cost, ratios = rollout_with_gradient(model, cost_fn, state, actions, *options)
    best = int(np.argmin(loss))
    return LocalPlan(actions[best].copy(), float(cost[best]), ratios[best])


@dataclass
class TreePlan:
    """What one RRT* tree offers: a path to its cheapest node and a path to its edge."""

    actions: np.ndarray  # (k, action_dim) to the node of lowest arrival cost
    arrival: float  # that node's arrival cost (inf when the tree did not grow)
    frontier_actions: np.ndarray  # (k, action_dim) to the node farthest from the start
    reach: float  # that node's distance from the start, in units of the data's spread


class ModelRRTStar:
    """RRT* over a learned model: a tree of predicted states grown by sampled actions.

    Each expansion picks a random target state (from the box spanned by the model's data,
    or, with probability `goal_bias`, the node of lowest cost), extends the nearest node by
    the best of `actions_per_expansion` sampled actions, propagated with the model's mean,
    and rejects transitions whose variance exceeds the bound. New nodes are rewired: a
    neighbour is re-parented to the new node when the model predicts the new node can reach
    it (within `steer_tolerance`) at a lower cost-to-come.

    `plan` returns two paths of the same tree: to the node whose arrival cost is lowest
    (exploitation), and to the node the tree reached farthest from the start (exploration:
    the edge of what the model knows). Random targets are drawn from the data's box widened
    by `sample_margin` of its size on each side, so the tree is pulled to that edge. When
    no node is cheaper than where the robot is stuck, executing the frontier path yields
    data past the edge, and the next tree reaches further: the model and the tree are
    updated in turns (thesis 3.2, "Action planning").
    """

    def __init__(
        self,
        model: Model,
        cost_fn: CostFn,
        action_dim: int,
        state_low: np.ndarray,
        state_high: np.ndarray,
        variance_bound: float = 0.1,
        iterations: int = 150,
        actions_per_expansion: int = 16,
        goal_bias: float = 0.3,
        rewire_radius: float = 0.3,
        steer_tolerance: float = 0.05,
        max_depth: int = 30,
        sample_margin: float = 0.25,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.model, self.cost_fn, self.action_dim = model, cost_fn, action_dim
        low, high = np.asarray(state_low, float), np.asarray(state_high, float)
        self.scale = np.maximum(high - low, 1e-9)
        self.state_low, self.state_high = low - sample_margin * (high - low), high + sample_margin * (high - low)
        self.variance_bound = variance_bound
        self.iterations, self.actions_per_expansion = iterations, actions_per_expansion
        self.goal_bias, self.rewire_radius, self.steer_tolerance = goal_bias, rewire_radius, steer_tolerance
        self.max_depth = max_depth
        self.rng = rng if rng is not None else np.random.default_rng()
        self.rewires = 0

    def _predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with torch.no_grad():
            s = torch.as_tensor(states, dtype=torch.float64)
            a = torch.as_tensor(actions, dtype=torch.float64)
            next_states, ratio = self.model.step(s, a)
            cost = self.cost_fn(s, a, next_states)
        return next_states.numpy(), ratio.numpy(), cost.numpy()

    def _distance(self, states: np.ndarray, target: np.ndarray) -> np.ndarray:
        return np.sqrt((((states - target) / self.scale) ** 2).sum(axis=-1))

    def plan(self, start: np.ndarray) -> TreePlan:
        """Grow the tree from `start`; returns the paths to its cheapest and to its farthest node."""
        states = [np.asarray(start, float)]
        parents, actions, step_costs = [-1], [np.zeros(self.action_dim)], [0.0]
        cost_to_come, arrival, depth = [0.0], [np.inf], [0]
        for _ in range(self.iterations):
            nodes = np.array(states)
            if self.rng.random() < self.goal_bias and len(states) > 1:
                nearest = int(np.argmin(arrival))
                target = None
            else:
                target = self.rng.uniform(self.state_low, self.state_high)
                nearest = int(np.argmin(self._distance(nodes, target)))
            if depth[nearest] >= self.max_depth:
                continue
            candidates = self.rng.uniform(-1.0, 1.0, (self.actions_per_expansion, self.action_dim))
            source = np.repeat(nodes[nearest][None], len(candidates), axis=0)
            next_states, ratios, costs = self._predict(source, candidates)
            valid = ratios <= self.variance_bound
            if not valid.any():
                continue
            score = costs if target is None else self._distance(next_states, target)
            score = np.where(valid, score, np.inf)
            best = int(np.argmin(score))
            new = len(states)
            states.append(next_states[best])
            parents.append(nearest)
            actions.append(candidates[best])
            step_costs.append(float(costs[best]))
            cost_to_come.append(cost_to_come[nearest] + float(costs[best]))
            arrival.append(float(costs[best]))
            depth.append(depth[nearest] + 1)
            self._rewire(new, states, parents, actions, step_costs, cost_to_come, depth)
        cheapest = int(np.argmin(arrival))
        farthest = int(np.argmax(self._distance(np.array(states), states[0])))
        path, frontier = self._path_to(cheapest, parents, actions), self._path_to(farthest, parents, actions)
        # A rewired node keeps the state it was created with, while its new parent's action
        # only reaches it within `steer_tolerance`: what is reported is what the model
        # predicts for the paths as they will be executed.
        _, cost = self._follow(states[0], path)
        frontier_end, _ = self._follow(states[0], frontier)
        reach = float(self._distance(frontier_end[None], states[0])[0])
        return TreePlan(path, cost if len(path) else np.inf, frontier, reach)

    def _follow(self, start: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, float]:
        """The model's mean prediction along an action path: final state and last step's cost."""
        state, cost = np.asarray(start, float), np.inf
        for action in path:
            next_state, _, step_cost = self._predict(state[None], action[None])
            state, cost = next_state[0], float(step_cost[0])
        return state, cost

    def _path_to(self, node: int, parents: list[int], actions: list[np.ndarray]) -> np.ndarray:
        path = []
        while parents[node] >= 0:
            path.append(actions[node])
            node = parents[node]
        return np.array(path[::-1]).reshape(-1, self.action_dim)

    def _rewire(self, new, states, parents, actions, step_costs, cost_to_come, depth) -> None:
        """Re-parent neighbours of the new node through it where that is cheaper and predictable."""
        nodes = np.array(states)
        distance = self._distance(nodes, nodes[new])
        neighbours = [i for i in np.flatnonzero(distance < self.rewire_radius) if i != new and i != 0 and parents[new] != i]
        if not neighbours:
            return
        # Steer: one gradient-free try, the best of sampled actions toward each neighbour.
        candidates = self.rng.uniform(-1.0, 1.0, (self.actions_per_expansion, self.action_dim))
        source = np.repeat(nodes[new][None], len(candidates), axis=0)
        next_states, ratios, costs = self._predict(source, candidates)
        for i in neighbours:
            if self._is_ancestor(i, new, parents):
                continue
            gaps = self._distance(next_states, nodes[i])
            gaps = np.where(ratios <= self.variance_bound, gaps, np.inf)
            best = int(np.argmin(gaps))
            if gaps[best] > self.steer_tolerance:
                continue
            through_new = cost_to_come[new] + float(costs[best])
            if through_new < cost_to_come[i]:
                parents[i], actions[i], step_costs[i] = new, candidates[best], float(costs[best])
                shift = through_new - cost_to_come[i]
                cost_to_come[i] = through_new
                depth[i] = depth[new] + 1
                self._propagate(i, shift, parents, cost_to_come)
                self.rewires += 1

    @staticmethod
    def _is_ancestor(candidate: int, node: int, parents: list[int]) -> bool:
        while node >= 0:
            if node == candidate:
                return True
            node = parents[node]
        return False

    @staticmethod
    def _propagate(root: int, shift: float, parents: list[int], cost_to_come: list[float]) -> None:
        for node in range(len(parents)):
            ancestor = parents[node]
            while ancestor >= 0:
                if ancestor == root:
                    cost_to_come[node] += shift
                    break
                ancestor = parents[ancestor]
