"""A GP Q-function over (state, action) with bootstrapped targets from a GP forward model (thesis 3.3).

Each stored point is a state-action pair x = (s[state_dims], a) and a *backup*: the forward
model's predictive distribution of the next state, N(m', diag(v')), and the expected reward
E[r(s, a, s')] under it. Its target is equation 3.4,

    Q(s, a) <- E[r(s, a, s')] + gamma * max_a' E_{s' ~ N(m', v')}[mu_q(s', a')],

where the inner expectation of the Q-function's GP mean is analytic for the SE kernel
(equation 3.5, `ExactGP.predict_mean_uncertain`) and the max is taken over a fixed set of
candidate actions, refined by projected gradient ascent with the analytic gradient. The
expected reward is the agent's business (it knows the cost; see `sigma_point_expectation`).
Targets are clipped to [min r, max r] / (1 - gamma) over the stored expected rewards: every
policy's value lies there, and fitted-Q iteration with a GP is not guaranteed to contract.

The targets go stale whenever the Q-function changes: `refresh` recomputes every target
with the current Q-function (one fitted-Q sweep each), keeping the inputs and with them the
factorisation, so a sweep is O(n^2). The data are kept bounded by the forward model's
rules (`IncrementalGPDataset`: add / replace / adapt / forget).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch

from smc_agents.gp.data_manager import RULES, Decision, IncrementalGPDataset
from smc_agents.gp.exact import ExactGP

# A backup: next-state means (B, S), next-state variances (B, S), expected rewards (B,).
Backup = tuple[np.ndarray, np.ndarray, np.ndarray]


def candidate_actions(action_dim: int, count: int) -> np.ndarray:
    """A fixed set of `count` actions in [-1, 1]^action_dim: a grid for one action dimension, else the
    zero action, the 2 * action_dim axis extremes and fixed-seed uniform draws (the same set every run)."""
    if action_dim == 1:
        return np.linspace(-1.0, 1.0, count)[:, None]
    axes = np.vstack((np.eye(action_dim), -np.eye(action_dim)))
    draws = np.random.default_rng(0).uniform(-1.0, 1.0, (max(count - 1 - len(axes), 0), action_dim))
    return np.vstack((np.zeros((1, action_dim)), axes, draws))[:count]


def goal_offsets(cost: Callable[..., torch.Tensor], states: np.ndarray, actions: np.ndarray, goal_dims: np.ndarray,
                 reference_dims: np.ndarray) -> np.ndarray:
    """(K, 2) pairs (goal dim, reference dim) where the cost reads the goal as an offset from a reference.

    A goal g pairs with the reference d whose cost gradient is the opposite of g's on the most
    transitions where g's is not zero (the cost then depends on s[d] - s[g] there, as a distance
    to a set-point does), if that is at least half of them. Found on data, as `cost_relevant_dims`,
    so no task's indices are written into the agent."""
    if len(goal_dims) == 0 or len(reference_dims) == 0 or len(states) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    next_states = torch.tensor(states, dtype=torch.float64, requires_grad=True)
    (grad,) = torch.autograd.grad(cost(torch.tensor(states), torch.tensor(actions), next_states).sum(), next_states)
    grad = grad.numpy()
    pairs = []
    for goal in goal_dims:
        reads = grad[:, goal] != 0.0
        if not reads.any():
            continue
        matches = [np.sum(reads & np.isclose(grad[:, goal], -grad[:, d], rtol=1e-6, atol=1e-12)) for d in reference_dims]
        best = int(np.argmax(matches))
        if matches[best] >= 0.5 * reads.sum():
            pairs.append((int(goal), int(reference_dims[best])))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def sigma_point_expectation(cost: Callable[..., torch.Tensor], states: np.ndarray, actions: np.ndarray,
                            next_means: np.ndarray, next_vars: np.ndarray, kappa: float = 1.0) -> np.ndarray:
    """E[cost(s, a, s')] for s' ~ N(next_means, diag(next_vars)), by the unscented transform (B,).

    2k + 1 sigma points over the k dimensions with variance: the mean (weight kappa / (k + kappa)) and
    mean +- sqrt((k + kappa) v_j) along each (weight 1 / (2 (k + kappa)) each). Exact for a cost that
    is quadratic in s'; the task's cost is a black-box torch function (a norm, an indicator), so no
    closed form is assumed.
    """
    batch, state_dim = next_means.shape
    dims = np.flatnonzero(np.any(next_vars > 0.0, axis=0))
    k = len(dims)
    offsets = np.zeros((2 * k + 1, state_dim))
    spread = np.sqrt(k + kappa)
    offsets[1 + np.arange(k), dims] = spread
    offsets[1 + k + np.arange(k), dims] = -spread
    weights = np.full(2 * k + 1, 0.5 / (k + kappa))
    weights[0] = kappa / (k + kappa)
    points = next_means[:, None, :] + offsets[None] * np.sqrt(next_vars)[:, None, :]  # (B, P, S)
    repeat = 2 * k + 1
    with torch.no_grad():
        costs = cost(torch.as_tensor(np.repeat(states, repeat, axis=0)), torch.as_tensor(np.repeat(actions, repeat, axis=0)),
                     torch.as_tensor(points.reshape(batch * repeat, state_dim))).numpy().reshape(batch, repeat)
    return costs @ weights


class GPQFunction:
    """Q(s, a) as a GP (`ExactGP`, SE-ARD) on (s[state_dims], a), trained by fitted-Q sweeps on model backups.

    Args:
        state_dims: the state dimensions the Q-function sees.
        offsets: (K, 2) pairs (goal dim, reference dim): the Q-function sees s[reference] - s[goal] in the
            goal's place (the error the cost measures, e.g. ball minus set-point), not the raw goal (`goal_offsets`).
        action_dim: size of the action (in [-1, 1] units).
        gamma: discount factor of equation 3.4.
        candidates: (K, action_dim) actions the value's max starts from (`candidate_actions`).
        value_steps: projected gradient-ascent steps that refine the max over actions.
        snr_max: bound on the Q GP's signal-to-noise ratio sf / sn (a smoother fit keeps fitted-Q sweeps stable).
        manager_settings: `IncrementalGPDataset` settings (max_points, variance_threshold, ...).
    """

    def __init__(self, state_dims: np.ndarray, action_dim: int, gamma: float, candidates: np.ndarray, value_steps: int,
                 snr_max: float = 10.0, offsets: np.ndarray | None = None, **manager_settings: Any) -> None:
        self.state_dims = np.asarray(state_dims, dtype=np.int64)
        self.offsets = np.zeros((0, 2), dtype=np.int64) if offsets is None else np.asarray(offsets, dtype=np.int64).reshape(-1, 2)
        self.action_dim = int(action_dim)
        self.gamma = float(gamma)
        self.candidates = np.asarray(candidates, dtype=np.float64)
        self.value_steps = int(value_steps)
        self.snr_max = float(snr_max)
        self.manager_settings = dict(manager_settings)
        self.data = IncrementalGPDataset(ExactGP(len(self.state_dims) + self.action_dim, 1, snr_max=self.snr_max), **self.manager_settings)
        # id -> (state, action, next-state mean, next-state variance, expected reward), as the data manager keeps them.
        self.records: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] = {}
        self.fitted_once = False  # hyperparameters fitted at least once (later fits warm-start)

    # ---- inputs --------------------------------------------------------------------------------
    @property
    def gp(self) -> ExactGP:
        return self.data.gp

    @property
    def n_points(self) -> int:
        return len(self.data)

    def features(self, states: np.ndarray, variances: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """The Q-function's state inputs (..., len(state_dims)): each goal of `offsets` replaced by its offset
        s[reference] - s[goal]; with `variances` (independent dims), the inputs' variances too."""
        if len(self.offsets):
            goal, reference = self.offsets[:, 0], self.offsets[:, 1]
            states = states.copy()
            states[..., goal] = states[..., reference] - states[..., goal]
            if variances is not None:
                variances = variances.copy()
                variances[..., goal] = variances[..., reference] + variances[..., goal]
        return states[..., self.state_dims], None if variances is None else variances[..., self.state_dims]

    def inputs(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return np.concatenate((self.features(states)[0], actions), axis=-1)

    def _stored(self) -> tuple[np.ndarray, ...]:
        """The records in the GP's row order: states, actions, next means, next variances, rewards."""
        rows = [self.records[int(i)] for i in self.data.ids]
        return tuple(np.array(column) for column in zip(*rows))

    # ---- values ----------------------------------------------------------------------------------
    def values(self, next_means: np.ndarray, next_vars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """max_a' E[mu_q(s', a')] over s' ~ N(next_means, diag(next_vars)) (B,), and the maximising actions (B, A).

        0 for a Q-function without data (its prior mean)."""
        batch, n_candidates = len(next_means), len(self.candidates)
        if self.n_points == 0:
            return np.zeros(batch), np.zeros((batch, self.action_dim))
        state_means, state_vars = self.features(next_means, next_vars)
        n_state = len(self.state_dims)

        def evaluate(actions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            means = np.concatenate((state_means[rows], actions), axis=1)
            variances = np.concatenate((state_vars[rows], np.zeros_like(actions)), axis=1)
            value, grad = self.gp.predict_mean_uncertain(means, variances)
            return value[:, 0], grad[:, 0, n_state:]

        rows = np.repeat(np.arange(batch), n_candidates)
        value, _ = evaluate(np.tile(self.candidates, (batch, 1)), rows)
        value = value.reshape(batch, n_candidates)
        best = np.argmax(value, axis=1)
        actions, best_values = self.candidates[best].copy(), value[np.arange(batch), best]
        step = np.full(batch, 0.25)
        everyone = np.arange(batch)
        _, grad = evaluate(actions, everyone)
        for _ in range(self.value_steps):  # projected gradient ascent with a per-row step size (halved on failure)
            trial = np.clip(actions + step[:, None] * grad / (np.linalg.norm(grad, axis=1, keepdims=True) + 1e-12), -1.0, 1.0)
            trial_values, trial_grad = evaluate(trial, everyone)
            better = trial_values > best_values
            actions[better], best_values[better], grad[better] = trial[better], trial_values[better], trial_grad[better]
            step = np.where(better, step, 0.5 * step)
        return best_values, actions

    def targets(self, rewards: np.ndarray, next_means: np.ndarray, next_vars: np.ndarray, reward_range: tuple[float, float]) -> np.ndarray:
        """Equation 3.4 for a batch of backups, clipped to the discounted reward range."""
        values, _ = self.values(next_means, next_vars)
        low, high = (bound / (1.0 - self.gamma) for bound in reward_range)
        return np.clip(rewards + self.gamma * values, low, high)

    def reward_range(self, extra: np.ndarray | None = None) -> tuple[float, float]:
        rewards = [record[4] for record in self.records.values()]
        if extra is not None:
            rewards += list(extra)
        return (float(min(rewards)), float(max(rewards))) if rewards else (0.0, 0.0)

    def greedy_actions(self, states: np.ndarray) -> np.ndarray:
        """The candidate action of highest Q mean at each state (B, A): cheap, for imagined rollouts."""
        if self.n_points == 0:
            return np.zeros((len(states), self.action_dim))
        batch, n_candidates = len(states), len(self.candidates)
        inputs = self.inputs(np.repeat(states, n_candidates, axis=0), np.tile(self.candidates, (batch, 1)))
        mean, _ = self.gp.predict_mean_with_grad(inputs)
        return self.candidates[np.argmax(mean[:, 0].reshape(batch, n_candidates), axis=1)]

    def ucb(self, state: np.ndarray, actions: np.ndarray, omega: float) -> tuple[np.ndarray, np.ndarray]:
        """Equation 3.6, mu_q(s, a) - omega * sigma_q(s, a), for actions (K, A) at one state, and its
        analytic gradient with respect to the actions (K, A). sigma_q is the predictive standard deviation."""
        inputs = self.inputs(np.repeat(state[None], len(actions), axis=0), actions)
        mean, var, dmean, dvar = self.gp.predict_with_grad(inputs)
        std = np.sqrt(var[:, 0] + 1e-12)
        n_state = len(self.state_dims)
        value = mean[:, 0] - omega * std
        grad = dmean[:, 0, n_state:] - omega * dvar[:, 0, n_state:] / (2.0 * std[:, None])
        return value, grad

    # ---- data --------------------------------------------------------------------------------------
    def observe(self, states: np.ndarray, actions: np.ndarray, backup: Backup) -> list[Decision]:
        """Offer new points to the data manager, each with its target from the current Q-function."""
        next_means, next_vars, rewards = backup
        targets = self.targets(rewards, next_means, next_vars, self.reward_range(rewards))
        decisions = []
        for record in zip(states, actions, next_means, next_vars, rewards, targets):
            new_id = self.data._next_id
            decision = self.data.update(self.inputs(record[0], record[1]), np.array([record[5]]))
            self.records[new_id] = tuple(np.array(value, dtype=np.float64) for value in record[:4]) + (float(record[4]),)
            for removed in decision.removed:
                self.records.pop(int(removed), None)
            decisions.append(decision)
        return decisions

    def reset(self, states: np.ndarray, actions: np.ndarray, backup: Backup, state_dims: np.ndarray | None = None,
              offsets: np.ndarray | None = None, targets: np.ndarray | None = None) -> None:
        """Start the data afresh from these points, keeping the hyperparameters when the inputs keep their meaning
        (same state_dims and offsets); at most max_points of them, the last ones. Their targets start at `targets`
        (a rebuilt Q-function's: what it has learned carries over to the new inputs), else at their expected rewards."""
        offsets = self.offsets if offsets is None else np.asarray(offsets, dtype=np.int64).reshape(-1, 2)
        if (state_dims is not None and not np.array_equal(state_dims, self.state_dims)) or not np.array_equal(offsets, self.offsets):
            self.state_dims = self.state_dims if state_dims is None else np.asarray(state_dims, dtype=np.int64)
            self.offsets = offsets
            gp = ExactGP(len(self.state_dims) + self.action_dim, 1, snr_max=self.snr_max)
            self.fitted_once = False
        else:
            gp = self.gp
            gp.set_data(np.empty((0, gp.input_dim)), np.empty((0, 1)))
        keep = slice(-self.data.max_points, None)
        next_means, next_vars, rewards = (x[keep] for x in backup)
        states, actions = states[keep], actions[keep]
        targets = rewards if targets is None else np.asarray(targets, dtype=np.float64)[keep]
        counts = self.data.counts
        self.data = IncrementalGPDataset(gp, **self.manager_settings)
        self.data.counts = counts
        gp.set_data(self.inputs(states, actions), targets[:, None])
        self.data.ids = np.arange(len(states), dtype=np.int64)
        self.data._next_id = len(states)
        self.records = {i: (s, a, m, v, float(r)) for i, (s, a, m, v, r) in enumerate(zip(states, actions, next_means, next_vars, rewards))}

    def configure(self, **manager_settings: Any) -> None:
        """Change data manager settings (validated; used at the next decision)."""
        self.manager_settings.update(manager_settings)
        self.data.configure(**self.manager_settings)

    def refresh(self, sweeps: int = 1) -> float:
        """`sweeps` fitted-Q sweeps: every stored target recomputed with the current Q-function.

        Returns the mean absolute change of the targets in the last sweep (how stale they were)."""
        if self.n_points == 0:
            return 0.0
        _, _, next_means, next_vars, rewards = self._stored()
        change = 0.0
        for _ in range(sweeps):
            targets = self.targets(rewards, next_means, next_vars, self.reward_range())
            change = float(np.mean(np.abs(targets - self.gp.Y[:, 0])))
            self.gp.set_targets(targets[:, None])
        return change

    def rebackup(self, backup_fn: Callable[[np.ndarray, np.ndarray], Backup]) -> None:
        """Recompute every stored backup with `backup_fn(states, actions)` (the forward model changed)."""
        if self.n_points == 0:
            return
        states, actions, *_ = self._stored()
        next_means, next_vars, rewards = backup_fn(states, actions)
        for i, (s, a, m, v, r) in zip(self.data.ids, zip(states, actions, next_means, next_vars, rewards)):
            self.records[int(i)] = (s, a, m, v, float(r))

    def fit(self, rng: np.random.Generator, fit_points: int, n_restarts: int = 0) -> None:
        """Fit the GP's hyperparameters to the current targets (on at most fit_points points), then
        condition on every point. Warm-started from the current hyperparameters once they were fitted."""
        X, Y = self.gp.X.copy(), self.gp.Y.copy()
        if len(X) < 2:
            return
        subset = np.sort(rng.permutation(len(X))[:fit_points])
        fitted = ExactGP(self.gp.input_dim, 1, snr_max=self.snr_max)
        fitted.fit(X[subset], Y[subset], n_restarts=n_restarts, rng=rng, maxiter=200)
        if self.fitted_once and self.gp.log_lengthscales.shape == fitted.log_lengthscales.shape:
            # Also from the previous hyperparameters; the better likelihood wins (a warm start alone can stay
            # in a degenerate optimum, every lengthscale at its floor, where the Q-function is flat).
            warm = ExactGP(self.gp.input_dim, 1, snr_max=self.snr_max)
            warm.set_hyperparameters(self.gp.log_lengthscales, self.gp.log_signal_var, self.gp.log_noise_var)
            warm.fit(X[subset], Y[subset], n_restarts=0, init_from_data=False, maxiter=200)
            if warm.log_marginal_likelihood()[0] > fitted.log_marginal_likelihood()[0]:
                fitted = warm
        fitted.set_data(X, Y)
        self.data.gp = fitted
        self.fitted_once = True

    # ---- persistence -------------------------------------------------------------------------------
    def state_dict(self, include_factors: bool = True) -> dict[str, Any]:
        """Arrays that load_state_dict restores (the GP, its data manager's ids and counts, the records)."""
        state = {f"data_{key}": value for key, value in self.data.state_dict(include_factors).items()}
        ids = np.array(sorted(self.records), dtype=np.int64)
        columns = list(zip(*(self.records[int(i)] for i in ids))) if len(ids) else [[]] * 5
        state.update(state_dims=self.state_dims, offsets=self.offsets, fitted_once=int(self.fitted_once), record_ids=ids,
                     **{f"record_{name}": np.array(column, dtype=np.float64)
                        for name, column in zip(("states", "actions", "next_means", "next_vars", "rewards"), columns)})
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.state_dims = np.asarray(state["state_dims"], dtype=np.int64)
        self.offsets = np.asarray(state["offsets"], dtype=np.int64).reshape(-1, 2)
        self.fitted_once = bool(int(state["fitted_once"]))
        self.data = IncrementalGPDataset(ExactGP(len(self.state_dims) + self.action_dim, 1, snr_max=self.snr_max), **self.manager_settings)
        self.data.load_state_dict({key[5:]: value for key, value in state.items() if key.startswith("data_")})
        names = ("states", "actions", "next_means", "next_vars", "rewards")
        columns = [np.asarray(state[f"record_{name}"], dtype=np.float64) for name in names]
        self.records = {int(i): (s, a, m, v, float(r)) for i, s, a, m, v, r in zip(state["record_ids"], *columns)}


__all__ = ["GPQFunction", "candidate_actions", "goal_offsets", "sigma_point_expectation", "RULES"]
