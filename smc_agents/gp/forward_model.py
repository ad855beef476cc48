"""A GP forward model of state deltas, s' = s + delta(s, a), for model-based agents.

The model (thesis chapter 3.1):
- predicts state *deltas* from (state, action), one GP per modelled state dimension on
  shared inputs, on top of a linear mean fitted by ridge regression (the GP models the
  residual, so the model extrapolates gracefully where data are sparse);
- models only the state dimensions the task cost depends on, directly or through the
  dynamics of other modelled dimensions; dimensions that never change in the data
  (a goal in the observation, a set-point that jumps now and then) are carried over unchanged;
- drops input dimensions whose fitted lengthscales say they do not matter (relevance
  determination), so distractor signals leave the model;
- is kept small and current by the incremental data manager (add / replace / adapt / forget);
- is differentiable in torch: `step(states, actions)` returns next states and the
  normalised predictive variance, with analytic GP input gradients in the backward pass.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch

from smc_agents.gp.data_manager import Decision, IncrementalGPDataset, check_settings
from smc_agents.gp.compiled import mean_rollout
from smc_agents.gp.exact import ExactGP

CostFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


class _GPPosterior(torch.autograd.Function):
    """GP predictive mean and variance as a torch op; the backward uses the analytic input gradients."""

    @staticmethod
    def forward(ctx: Any, inputs: torch.Tensor, gp: ExactGP, with_variance: bool) -> tuple[torch.Tensor, torch.Tensor]:
        x = inputs.detach().cpu().numpy()
        if with_variance:
            mean, var, dmean, dvar = gp.predict_with_grad(x)
        else:  # the O(n) mean path; the variance is reported as unknown (nan)
            mean, dmean = gp.predict_mean_with_grad(x)
            var, dvar = np.full_like(mean, np.nan), np.zeros_like(dmean)
        ctx.save_for_backward(torch.from_numpy(dmean), torch.from_numpy(dvar))
        return torch.from_numpy(mean), torch.from_numpy(var)

    @staticmethod
    def backward(ctx: Any, grad_mean: torch.Tensor, grad_var: torch.Tensor) -> tuple[torch.Tensor, None, None]:
        dmean, dvar = ctx.saved_tensors
        grad = torch.einsum("mo,mod->md", grad_mean, dmean) + torch.einsum("mo,mod->md", torch.nan_to_num(grad_var), dvar)
        return grad, None, None


def cost_relevant_dims(cost_fn: CostFn, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """State dimensions of next_obs whose value changes the task cost (gradient test on data).

    A NaN or infinite gradient is an error, not "irrelevant": a norm at zero (a state at its
    goal) has one, and comparing NaN with 0 would silently drop every output it touches.
    """
    next_states = torch.tensor(states, dtype=torch.float64, requires_grad=True)
    cost = cost_fn(torch.tensor(states), torch.tensor(actions), next_states)
    (grad,) = torch.autograd.grad(cost.sum(), next_states)
    finite = torch.isfinite(grad).numpy()
    if not finite.all():
        rows = np.flatnonzero(~finite.all(axis=1))
        dims = np.flatnonzero(~finite.all(axis=0)).tolist()
        name = getattr(cost_fn, "__qualname__", None) or repr(cost_fn)
        raise ValueError(
            f"the task cost {name} has a NaN or infinite gradient with respect to next_obs dimensions {dims} "
            f"on {len(rows)} of {len(states)} transitions (first: state {states[rows[0]].tolist()}): the forward model "
            "cannot tell which dimensions the cost depends on. Make the cost differentiable on the data, e.g. a norm "
            "that is safe at zero (sqrt(sum(x**2) + eps))"
        )
    return (grad.abs().sum(dim=0) > 0).numpy()


class GPForwardModel:
    """State-delta model: linear mean + GP residual on the relevant inputs, managed incrementally.

    Args:
        state_dim, action_dim: sizes of the state observation and of the action.
        max_points: dataset cap of the data manager.
        variance_threshold, adapt_threshold, neighbour_correlation, replace, noise_threshold,
            adapt_max_remove: data manager rules (see IncrementalGPDataset).
        relevance_threshold: an input is irrelevant when its lengthscale exceeds this many
            times its spread in the data, for every modelled output.
        ridge: regularisation of the linear mean.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        max_points: int = 500,
        variance_threshold: float = 0.05,
        adapt_threshold: float = 5.0,
        neighbour_correlation: float = 0.6,
        replace: str = "closest",
        noise_threshold: float = 2.0,
        adapt_max_remove: int | None = 10,
        relevance_threshold: float = 10.0,
        ridge: float = 1e-3,
    ) -> None:
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self.relevance_threshold = float(relevance_threshold)
        self.ridge = float(ridge)
        self.manager_kwargs = dict(max_points=max_points, variance_threshold=variance_threshold,
                                   adapt_threshold=adapt_threshold, neighbour_correlation=neighbour_correlation, replace=replace,
                                   noise_threshold=noise_threshold, adapt_max_remove=adapt_max_remove)
        check_settings(max_points=max_points, replace=replace, adapt_max_remove=adapt_max_remove)
        # Filled by fit():
        self.output_dims = np.arange(self.state_dim)  # modelled state dimensions
        self.input_state_dims = np.arange(self.state_dim)  # state dimensions used as inputs
        self.input_action_dims = np.arange(self.action_dim)
        self.linear_weights = np.zeros((self.state_dim + self.action_dim + 1, self.state_dim))
        self.data: IncrementalGPDataset | None = None
        self._transitions: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def configure(self, relevance_threshold: float | None = None, **manager_settings: Any) -> None:
        """Change settings after construction: the relevance threshold (used at the next fit) and
        data manager settings (IncrementalGPDataset.configure's arguments, used at the next decision)."""
        if relevance_threshold is not None:
            self.relevance_threshold = float(relevance_threshold)
        unknown = set(manager_settings) - set(self.manager_kwargs)
        if unknown:
            raise ValueError(f"unknown data manager settings {sorted(unknown)}; accepted: {sorted(self.manager_kwargs)}")
        settings = {**self.manager_kwargs, **manager_settings}
        check_settings(max_points=settings["max_points"], replace=settings["replace"], adapt_max_remove=settings["adapt_max_remove"])
        self.manager_kwargs = settings
        if self.data is not None:
            self.data.configure(**settings)

    # ---- inputs and targets ----------------------------------------------------------------
    def inputs(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return np.concatenate((states[..., self.input_state_dims], actions[..., self.input_action_dims]), axis=-1)

    def _linear(self, inputs: np.ndarray) -> np.ndarray:
        return inputs @ self.linear_weights[:-1] + self.linear_weights[-1]

    def _fit_linear(self, inputs: np.ndarray, deltas: np.ndarray) -> None:
        design = np.concatenate((inputs, np.ones((len(inputs), 1))), axis=1)
        scale = design.std(axis=0) + 1e-12
        scale[-1] = 1.0
        regulariser = self.ridge * len(inputs) * np.diag(1.0 / scale**2)
        regulariser[-1, -1] = 0.0
        self.linear_weights = np.linalg.solve(design.T @ design + regulariser, design.T @ deltas)

    @property
    def n_points(self) -> int:
        return 0 if self.data is None else len(self.data)

    # ---- fitting -------------------------------------------------------------------------------
    def fit(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        next_states: np.ndarray,
        cost_fn: CostFn,
        rng: np.random.Generator,
        n_restarts: int = 1,
        max_fit_points: int = 250,
        warm_start: bool = False,
        ids: np.ndarray | None = None,
    ) -> None:
        """Choose outputs and inputs, fit the linear mean and the GP hyperparameters on the data.

        Hyperparameters are fitted on at most `max_fit_points` points (a random subset, to
        keep refits fast), then the GP is conditioned on every point.

        With `warm_start` (a refit), the choice of outputs and inputs only grows: a refit
        keeps every dimension chosen before. Data from a well-controlled system (a balanced
        ball) stops exciting the dimensions its motion depends on, and a model that dropped
        them would no longer know how to recover from a disturbance.
        """
        deltas = next_states - states
        # A dimension that stays put in most transitions (a goal, a set-point that jumps now
        # and then) is carried over, not modelled: its jumps are not the robot's doing.
        changing = (np.abs(deltas) > 1e-12).mean(axis=0) > 0.2
        outputs = cost_relevant_dims(cost_fn, states, actions) & changing
        subset = rng.permutation(len(states))[:max_fit_points]
        previous = self.data.gp if (warm_start and self.data is not None) else None
        kept_state = np.zeros(self.state_dim, dtype=bool)
        kept_action = np.zeros(self.action_dim, dtype=bool)
        if previous is not None:
            outputs[self.output_dims] = True
            kept_state[self.input_state_dims] = True
            kept_action[self.input_action_dims] = True
            changing |= outputs | kept_state

        # An input the model cannot predict one step ahead (i.i.d. noise) is held constant in a
        # planned rollout, which is wrong after one step; and a GP fitted on few points finds
        # spurious structure in it, which the closure below would then turn into outputs.
        predictable = self._predictable(states, actions, next_states, changing) | outputs | kept_state
        inputs_state = np.arange(self.state_dim)[changing & predictable]
        inputs_action = np.arange(self.action_dim)
        for _ in range(self.state_dim + 1):  # grow the set of outputs until it is closed
            self.output_dims, self.input_state_dims, self.input_action_dims = np.flatnonzero(outputs), inputs_state, inputs_action
            gp = self._fit_gp(states[subset], actions[subset], deltas[subset], rng, n_restarts, previous)
            relevant = gp.relevant_inputs(self.relevance_threshold, per_output=True).any(axis=0)
            relevant |= self._linearly_relevant(self.inputs(states[subset], actions[subset]), deltas[subset][:, self.output_dims])
            n_state = len(inputs_state)
            needed = np.zeros(self.state_dim, dtype=bool)
            needed[inputs_state[relevant[:n_state]]] = True
            grown = outputs | (needed & changing)
            if np.array_equal(grown, outputs):
                break
            outputs = grown
        # Keep only the relevant inputs, refit on them.
        keep_state = relevant[:n_state] | kept_state[inputs_state]
        keep_action = relevant[n_state:] | kept_action[inputs_action]
        if not keep_action.any():
            keep_action[:] = True  # the model must respond to actions
        if not (keep_state.all() and keep_action.all()):
            self.input_state_dims, self.input_action_dims = inputs_state[keep_state], inputs_action[keep_action]
            gp = self._fit_gp(states[subset], actions[subset], deltas[subset], rng, n_restarts, None)
        inputs = self.inputs(states, actions)
        self._fit_linear(inputs, deltas[:, self.output_dims])
        residuals = deltas[:, self.output_dims] - self._linear(inputs)
        gp.set_data(inputs, residuals)
        counts = self.data.counts if self.data is not None else None
        self.data = IncrementalGPDataset(gp, **self.manager_kwargs)
        ids = np.arange(len(inputs)) if ids is None else np.asarray(ids, dtype=np.int64)
        self.data.ids = ids
        self.data._next_id = int(ids.max()) + 1 if len(ids) else 0
        if counts is not None:
            self.data.counts = counts
        self._transitions = {int(i): (s, a, n) for i, s, a, n in zip(ids, states, actions, next_states)}
        self._drop_forgotten(self.data.forget())

    @staticmethod
    def _predictable(states: np.ndarray, actions: np.ndarray, next_states: np.ndarray, dims: np.ndarray,
                     min_r2: float = 0.1) -> np.ndarray:
        """Mask of the state dims whose next value a linear map of (state[dims], action) predicts.

        Predicts means a leave-one-out R^2 of at least `min_r2`: better than the dim's mean.
        The leave-one-out residuals of least squares are r_i / (1 - h_ii) (h the hat matrix),
        so the test is one QR decomposition. Physical states pass easily (the next value is
        close to the current one); independent noise scores about -p/n. Too few points to
        tell (n <= 2 p) or a dimension that hardly varies count as predictable.
        """
        result = np.ones(states.shape[1], dtype=bool)
        design = np.concatenate((states[:, dims], actions, np.ones((len(states), 1))), axis=1)
        if len(states) <= 2 * design.shape[1]:
            return result
        q, _ = np.linalg.qr(design)
        targets = next_states[:, dims]
        residuals = targets - q @ (q.T @ targets)
        leverage = np.minimum(np.sum(q**2, axis=1), 1.0 - 1e-9)
        loo = residuals / (1.0 - leverage)[:, None]
        spread = np.sum((targets - targets.mean(axis=0)) ** 2, axis=0)
        r2 = 1.0 - np.sum(loo**2, axis=0) / np.maximum(spread, 1e-300)
        result[np.flatnonzero(dims)] = (r2 >= min_r2) | (spread <= 1e-12 * len(states))
        return result

    def _linearly_relevant(self, inputs: np.ndarray, targets: np.ndarray, min_share: float = 0.02) -> np.ndarray:
        """Inputs the linear mean needs: leaving one out raises some output's residual variance by min_share."""
        def residual_variance(columns: np.ndarray) -> np.ndarray:
            design = np.concatenate((inputs[:, columns], np.ones((len(inputs), 1))), axis=1)
            weights, *_ = np.linalg.lstsq(design, targets, rcond=None)
            return (targets - design @ weights).var(axis=0)

        total = targets.var(axis=0) + 1e-300
        full = residual_variance(np.arange(inputs.shape[1]))
        relevant = np.zeros(inputs.shape[1], dtype=bool)
        for j in range(inputs.shape[1]):
            without = residual_variance(np.delete(np.arange(inputs.shape[1]), j))
            relevant[j] = np.any((without - full) / total > min_share)
        return relevant

    def _fit_gp(self, states, actions, deltas, rng, n_restarts, previous: ExactGP | None) -> ExactGP:
        inputs = self.inputs(states, actions)
        targets = deltas[:, self.output_dims]
        self._fit_linear(inputs, targets)
        residuals = targets - self._linear(inputs)
        gp = ExactGP(inputs.shape[1], len(self.output_dims))
        same_shape = previous is not None and previous.log_lengthscales.shape == gp.log_lengthscales.shape
        if same_shape:
            gp.set_hyperparameters(previous.log_lengthscales, previous.log_signal_var, previous.log_noise_var)
        gp.fit(inputs, residuals, n_restarts=n_restarts, rng=rng, init_from_data=not same_shape, maxiter=200)
        return gp

    def refit(self, cost_fn: CostFn, rng: np.random.Generator, n_restarts: int = 0, max_fit_points: int = 250) -> None:
        """Refit outputs, inputs and hyperparameters (warm start) on the points the data manager kept."""
        self._require_data()
        states, actions, next_states = self.stored_transitions()
        self.fit(states, actions, next_states, cost_fn, rng, n_restarts, max_fit_points, warm_start=True, ids=self.data.ids.copy())

    def stored_transitions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The full (state, action, next_state) transitions behind the stored points, oldest first."""
        self._require_data()
        records = [self._transitions[int(i)] for i in np.sort(self.data.ids)]
        return tuple(np.array(column) for column in zip(*records))

    def _drop_forgotten(self, removed_ids: list[int]) -> None:
        for i in removed_ids:
            self._transitions.pop(int(i), None)

    # ---- incremental learning -----------------------------------------------------------------
    def observe(self, state: np.ndarray, action: np.ndarray, next_state: np.ndarray) -> tuple[Decision, np.ndarray]:
        """Show the model one transition; returns the data manager's decision and the prediction error."""
        self._require_data()
        x = self.inputs(state, action)
        target = (next_state - state)[self.output_dims] - self._linear(x)
        error = np.abs(self.data.gp.predict(x[None, :])[0][0] - target)
        self._transitions[self.data._next_id] = (state.copy(), action.copy(), next_state.copy())
        decision = self.data.update(x, target)
        self._drop_forgotten(decision.removed)
        return decision, error

    def _require_data(self) -> None:
        if self.data is None:
            raise RuntimeError("the forward model has no data yet: call fit() first")

    # ---- prediction ------------------------------------------------------------------------------
    def step(self, states: torch.Tensor, actions: torch.Tensor, with_variance: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """Next states (mean) and the normalised predictive variance (m,) of a batch of transitions.

        The variance is the mean over modelled outputs of var / prior variance: 0 where the
        model has dense data, 1 far from any data. `with_variance=False` skips it (nan),
        which makes a prediction O(n) instead of O(n^2).
        """
        self._require_data()
        gp = self.data.gp
        inputs = torch.cat((states[:, torch.as_tensor(self.input_state_dims)], actions[:, torch.as_tensor(self.input_action_dims)]), dim=1)
        weights = torch.from_numpy(self.linear_weights)
        mean, var = _GPPosterior.apply(inputs, gp, with_variance)
        delta = inputs @ weights[:-1] + weights[-1] + mean
        next_states = states.clone()
        next_states[:, torch.as_tensor(self.output_dims)] = states[:, torch.as_tensor(self.output_dims)] + delta
        variance_ratio = (var / torch.from_numpy(gp.signal_var)).mean(dim=1)
        return next_states, variance_ratio

    def rollout_with_jacobians(self, state: np.ndarray, actions: np.ndarray, variance_steps: int,
                               disturbance: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Follow the predictive mean from `state` (S,) under action sequences (B, H, A), with the
        Jacobians a planner backpropagates through, in one compiled call (`compiled.mean_rollout`).

        The first `variance_steps` steps also get the normalised variance `ratio` of `step` and
        its gradient (nan after). `disturbance` (S,), when given, is added to every next state.
        Returns `states` (H+1, B, S), `ratios` (B, H), `d_next_d_state` (H, B, S, S),
        `d_next_d_action` (H, B, S, A), `d_ratio_d_state` (H, B, S), `d_ratio_d_action` (H, B, A).
        """
        self._require_data()
        offset = np.zeros(self.state_dim) if disturbance is None else np.asarray(disturbance, dtype=np.float64)
        arrays = mean_rollout(np.asarray(state, dtype=np.float64), np.ascontiguousarray(actions, dtype=np.float64),
                              self.input_state_dims, self.input_action_dims, self.output_dims, *self.data.gp.prediction_arrays(),
                              np.ascontiguousarray(self.linear_weights[:-1]), self.linear_weights[-1], int(variance_steps), offset)
        names = ("states", "ratios", "d_next_d_state", "d_next_d_action", "d_ratio_d_state", "d_ratio_d_action")
        return dict(zip(names, arrays))

    def predict_distribution(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The predictive distribution of the next state: mean (B, S), per-dimension variance (B, S), and
        the normalised variance ratio (B,) of `step` (the trust-region measure).

        The variance is the GP's (noise included: the next observation carries it) on the
        modelled dimensions and 0 on those carried over; the outputs are independent GPs, so
        the covariance is diagonal. For agents that take expectations over the next state (GP-Q).
        """
        self._require_data()
        states, actions = np.atleast_2d(states).astype(np.float64), np.atleast_2d(actions).astype(np.float64)
        inputs = self.inputs(states, actions)
        gp = self.data.gp
        mean, var = gp.predict(inputs)
        next_states = states.copy()
        next_states[:, self.output_dims] += self._linear(inputs) + mean
        variances = np.zeros_like(next_states)
        variances[:, self.output_dims] = var + gp.noise_var
        return next_states, variances, (var / gp.signal_var).mean(axis=1)

    def predict_mean(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Next states (B, S) by the predictive mean alone: O(n) a transition, for long looks through the model (GP-Q)."""
        self._require_data()
        states, actions = np.atleast_2d(states).astype(np.float64), np.atleast_2d(actions).astype(np.float64)
        inputs = self.inputs(states, actions)
        next_states = states.copy()
        next_states[:, self.output_dims] += self._linear(inputs) + self.data.gp.predict_mean(inputs)
        return next_states

    def predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """numpy version of step: next states and normalised variances."""
        with torch.no_grad():
            next_states, ratio = self.step(torch.as_tensor(np.atleast_2d(states), dtype=torch.float64),
                                           torch.as_tensor(np.atleast_2d(actions), dtype=torch.float64))
        return next_states.numpy(), ratio.numpy()

    # ---- persistence -------------------------------------------------------------------------------
    def state_dict(self, include_factors: bool = False) -> dict[str, Any]:
        """Arrays and numbers that load_state_dict restores; `include_factors` as in ExactGP.state_dict."""
        self._require_data()
        state = {f"data_{key}": value for key, value in self.data.state_dict(include_factors).items()}
        states, actions, next_states = self.stored_transitions()
        state.update(output_dims=self.output_dims, input_state_dims=self.input_state_dims,
                     input_action_dims=self.input_action_dims, linear_weights=self.linear_weights,
                     transition_ids=np.sort(self.data.ids), transition_states=states,
                     transition_actions=actions, transition_next_states=next_states)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.output_dims = np.asarray(state["output_dims"], dtype=np.int64)
        self.input_state_dims = np.asarray(state["input_state_dims"], dtype=np.int64)
        self.input_action_dims = np.asarray(state["input_action_dims"], dtype=np.int64)
        self.linear_weights = np.asarray(state["linear_weights"], dtype=np.float64)
        gp = ExactGP(len(self.input_state_dims) + len(self.input_action_dims), len(self.output_dims))
        self.data = IncrementalGPDataset(gp, **self.manager_kwargs)
        self.data.load_state_dict({key[5:]: value for key, value in state.items() if key.startswith("data_")})
        self._transitions = {
            int(i): (s, a, n) for i, s, a, n in zip(state["transition_ids"], state["transition_states"],
                                                    state["transition_actions"], state["transition_next_states"])
        }
