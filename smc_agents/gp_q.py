"""GP-Q: model-based Q-learning with a GP Q-function and uncertainty-penalised actions (thesis 3.3, paper D).

The forward model is GP-MPC's (`GPForwardModel`, the same data manager and refits); instead
of planning through it, GP-Q learns an action-value function Q(s, a), a GP over (state,
action), from transitions the model imagines, and acts on it. Per environment step:
1. act: maximise the upper-confidence objective of equation 3.6,
   `mu_q(s, a) - omega * sigma_q(s, a)` (sigma_q the Q-function's predictive standard
   deviation, so unknown actions look worse, not better), by L-BFGS-B within the action
   bounds with the GP's analytic input gradients, from the `action_restarts` best of a fixed
   set of `action_candidates` actions and the previous action. The action taken is the best
   of these whose transition the forward model knows (normalised variance under
   `variance_bound`, GP-MPC's trust region); when none is, the known candidate of best
   objective, or failing that the one nearest to the model's data.
   Or, with `lookahead_actions` (the setting the zoo uses for BallBalance), act on a short look
   through the model: each of a grid of actions (or, with `lookahead_switch`, each pair: one
   held for K steps, then the other) is rolled out `lookahead_steps` steps (the first in
   expectation under the model's predictive distribution, the rest through its mean), scored by
   its discounted rewards plus the discounted Q value of the state it ends in, minus
   `omega * sigma_q`; the first action of the best look is taken (trust region as
   above). This is where the implementation departs from equation 3.6 as written; see Status;
2. learn the model from the transition (add / replace / adapt / forget), then give the
   Q-function new points: the real (s, a), and `imagined_rollouts` rollouts of
   `imagined_horizon` steps through the model's mean from states sampled from its data
   (greedy candidate actions plus Gaussian noise `imagined_noise`; a rollout stops where the
   model leaves its trust region). The Q data are kept bounded with the same add / replace /
   adapt / forget rules (`q_max_points`, `q_variance_threshold`);
3. every `target_refresh` steps, `q_sweeps` fitted-Q sweeps recompute every stored target
   (bootstrapped targets go stale as Q changes); at every model (re)fit (episode ends, as
   GP-MPC's `refit_every`), the stored backups are recomputed with the new model, the Q
   hyperparameters are refitted and `refit_sweeps` sweeps follow. Where the model's inputs
   grew at the fit, the Q-function is rebuilt on the new inputs from its stored points and
   their current targets, so what it has learned carries over (restarting from the rewards
   forgot it: the kernel was fitted to the one-step reward, which ignores the plank's angle).

Targets, equation 3.4: `Q(s, a) <- E[r(s, a, s')] + gamma * max_a' E[mu_q(s', a')]` with
s' ~ N(m', diag(v')) the model's predictive distribution (the outputs are independent GPs):
- `E[mu_q(s', a')]` is analytic for the SE kernel (equation 3.5, moment matching:
  `ExactGP.predict_mean_uncertain`); the max over a' starts from the candidate set and is
  refined by `value_steps` projected gradient steps. V(s') is the value of the greedy mean
  (eq. 3.4 as written), not of the pessimistic acting rule; targets are clipped to the
  discounted range of the stored expected rewards;
- `E[r]` is the env's `task_cost` (a black-box torch function: a norm, an indicator) by the
  unscented transform: 2k + 1 sigma points over the k modelled dimensions (exact for a cost
  quadratic in s').
The Q-function's inputs are the state dimensions the model uses or the cost reads (a goal,
a set-point), and the action in [-1, 1] units. The first `exploration_episodes` episodes
(and at least `exploration_steps` steps) babble, as in GP-MPC.

Status: available (issue 10). Every piece above is implemented and unit-tested (the Q update against a
hand-computed case, the closed-form expectation against Monte Carlo, the action and value
gradients against finite differences, the looks against their definition, the save/load round
trip). Acting on mu_q alone does not learn the plank task: the Q GP's action lengthscale comes
out far longer than the action range, so mu_q hardly ranks actions; nor does the one-step
backup (4% of the time within 5 cm with the cooperative human after 3,000 steps, on one seed).
A 10-step look with a switch after 2 steps does (zoo/hyperparams/gp_q.yml), and the Q-function's
value at the look's end is most of it: with the cooperative human, 86% of the time within 5 cm
against 53% for the same agents scoring their looks' rewards alone (benchmarks/gp_q_learning.py;
a robot that holds its end still gets 58% there, as the cooperative human balances the ball alone
much of the time, and 1% with the passive human, where GP-Q gets 89%).
With the plank's acceleration limit as `max_action_change`, every action it chooses stays within
it of the one before and the look ramps to its second action at that rate, so the layer's rate
limiter never steps in on them; babbling is held to the same rate, so what still counts is the
angle and height limits. `state_limits` on the plank angle (0.15 rad, inside the layer's 0.2; the
zoo's setting since 2026-12-22) keeps every look the agent takes away from where the layer must
brake the plank: over 9 benchmark runs (three humans, seeds 0-2) 4 limit hits, all in one early
episode of one run, against 52 without it, for about the same hold (docs/benchmarks.md,
`gp_q_no_limits`). A run with it (passive human, seed 1) used to lose the ball after its Q-function
was rebuilt on grown model inputs from the one-step rewards; rebuilds now start from the learned
targets (see 3. above).
On fresh seeds through `smc-zoo compare` (benchmarks/gp_q_compare.py: 5 seeds, 3,000 steps, 3
evaluation episodes every 1,000), GP-Q succeeds in every evaluation episode from 1,000 steps
on with the cooperative and the passive human (before learning: 60% and 0%), with 0 and 0.6 safety interventions a
run while learning (tuned SAC: 1,170 and 1,012); with the noisy human 4 of 5 seeds do, with 12
interventions a run (SAC: 1,133). The fifth succeeds at no checkpoint, and its training episodes
end early again from 1,500 steps on, when its forward model's inputs grew from 4 to 8 of the 9
state dimensions. GP-MPC on the same seeds ends at 93%, 67% and 93% success with the three
humans, with 64, 63 and 99 interventions a run.
On ArmDynamics no setting tried reaches the target at rest (0% success where GP-MPC has
90-100%; zoo/hyperparams/gp_q.yml lists what was tried): the Q-function does
not learn to brake a 3-joint arm from a few hundred points, and looks that hold one action
overshoot, so GP-Q is a plank-task agent for now.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import scipy.optimize
import torch

from smc_agents.gp.data_manager import RULES
from smc_agents.gp.forward_model import cost_relevant_dims
from smc_agents.gp_mpc import GPMPC, LOG_KEYS as GPMPC_LOG_KEYS, PlannerState
from smc_agents.q_function import Backup, GPQFunction, candidate_actions, goal_offsets, sigma_point_expectation

SAVE_FORMAT = "smc_agents.GPQ/1"
# GPQ's own hyperparameters, then the forward model's and the babbling's (GP-MPC's names and meanings).
Q_HYPERPARAMETERS = ("gamma", "omega", "imagined_rollouts", "imagined_horizon", "imagined_noise", "target_refresh", "q_sweeps",
                     "refit_sweeps", "q_max_points", "q_variance_threshold", "q_fit_points", "action_candidates", "action_restarts",
                     "action_steps", "value_steps", "lookahead_actions", "lookahead_steps", "lookahead_switch", "lookahead_value", "goal_offsets",
                     "max_action_change", "state_limits")
MODEL_HYPERPARAMETERS = ("variance_bound", "max_points", "variance_threshold", "adapt_threshold", "noise_threshold",
                         "neighbour_correlation", "replace", "adapt_max_remove", "relevance_threshold", "exploration_episodes",
                         "exploration_scale", "exploration_steps", "refit_every", "fit_points", "n_restarts")

# What each logger record means (the docs page is generated from this).
LOG_KEYS = {
    **{key: meaning for key, meaning in GPMPC_LOG_KEYS.items() if not key.startswith("planner/rrt_path") and key != "planner/rrt_rewires"},
    "planner/rrt_plans": "always 0: GP-Q plans no RRT* (the record is GP-MPC's)",
    "planner/rrt_explorations": "always 0: GP-Q plans no RRT* (the record is GP-MPC's)",
    "time/decision_latency_ms": "mean time of the UCB action choice per training action since the last log line (at most the last 1000)",
    "q/dataset_size": "points the Q-function holds now",
    "q/input_dims": "Q-function input dimensions (state dimensions used, plus the action's)",
    "q/rule_add": "Q points added since the last log line",
    "q/rule_replace": "Q points that replaced a neighbour since the last log line",
    "q/rule_adapt": "Q points whose surprising target removed stale neighbours since the last log line",
    "q/rule_forget": "oldest Q points dropped beyond q_max_points since the last log line",
    "q/imagined_points": "imagined transitions offered to the Q-function since the last log line",
    "q/target_change": "mean absolute change of the stored targets in the last fitted-Q sweep (their staleness)",
    "q/mean_target": "mean stored Q target (the value of the visited and imagined state-actions)",
    "q/gamma": "discount factor (hyperparameter gamma)",
    "q/omega": "uncertainty weight of the acting rule (hyperparameter omega)",
    "q/imagined_budget": "imagined transitions per environment step at most (imagined_rollouts * imagined_horizon)",
}


class GPQ(GPMPC):
    """GP-Q agent with the Stable-Baselines3 surface of GPMPC (learn / predict / save / load, logger, callbacks).

    Args:
        env: a Gymnasium env (or a 1-env VecEnv) with a 1-D Box state observation, a 1-D Box
            action and the model-based contract (`task_cost`), as GPMPC needs.
        gamma: discount factor of the Q update (equation 3.4), in [0, 1).
        omega: weight of the Q-function's predictive standard deviation in the acting rule (equation 3.6), >= 0.
        imagined_rollouts: rollouts through the forward model per environment step, from stored states.
        imagined_horizon: steps per imagined rollout (it stops earlier where the model leaves its trust region).
        imagined_noise: standard deviation of the Gaussian noise on the imagined rollouts' greedy actions ([-1, 1] units).
        target_refresh: environment steps between fitted-Q refreshes of every stored target.
        q_sweeps: fitted-Q sweeps per refresh.
        refit_sweeps: fitted-Q sweeps after each fit of the Q hyperparameters (at model fits and refits).
        q_max_points: dataset cap of the Q-function (its data manager forgets the oldest beyond it).
        q_variance_threshold: Q data manager: variance ratio above which a point is added (the rest
            of its rules use the forward model's settings).
        q_fit_points: the Q hyperparameters are fitted on at most this many points.
        action_candidates: fixed actions the action choice and the value's max start from (a grid for one action dimension).
        action_restarts: L-BFGS-B starts of the action choice (the best candidates and the previous action).
        action_steps: L-BFGS-B iterations per start of the action choice.
        value_steps: projected gradient steps refining the max over actions in each target.
        lookahead_actions: 0: act on the Q-function's own mean (equation 3.6 as written). N > 0: act on
            a look through the model over N fixed actions (`candidate_actions`: a grid for one action
            dimension; no gradient steps): with `lookahead_steps` 1 the one-step backup
            `E[r(s, a, s')] + gamma * max_a' E[mu_q(s', a')] - omega * sigma_q(s, a)`. Use it
            where one action changes the Q-function little against the state (BallBalance: the action's
            fitted lengthscale is many times its range, so mu_q hardly ranks actions while the model does).
        lookahead_steps: with `lookahead_actions`, model steps each grid action is held for before the
            Q-function's value takes over: `sum_t gamma^t r_t + gamma^H max_a' mu_q(s_H, a')`, the first
            step in expectation (the backup), the rest through the model's mean (1: the one-step backup).
            Longer looks see an action's effect on a slow state (the ball's position) that one step hides
            in the Q-function's error.
        lookahead_switch: 0: each grid action is held for all `lookahead_steps`. K > 0: the look scores every
            pair of grid actions, the first held for K steps and the second for the rest (N^2 looks), and takes
            the first of the best pair: a look that can brake after accelerating, as a balancing move must.
        lookahead_value: add the Q-function's value of the state the look ends in (True, the method); False
            scores the look's rewards alone, an ablation that shows what the Q-function adds.
        goal_offsets: give the Q-function a goal the cost reads as an offset (a set-point) as that offset,
            s[reference] - s[goal], instead of the raw goal (found on data: `q_function.goal_offsets`).
        max_action_change: None, or the largest change of the action from one step to the next ([-1, 1]
            units), as the robot's acceleration limit allows: every action chosen stays within it of
            the one before, so a rate-limiting safety layer never has to step in (BallBalance:
            1 m/s^2 * 0.1 s / 0.25 m/s = 0.4). With `lookahead_actions` the grid then spans previous
            +- max_action_change, and with `lookahead_switch` the look goes to its second action at
            that rate. Babbling moves toward each uniform draw at most that far a step.
        state_limits: None, or `(dim, low, high)` triples in observation units: bounds the agent keeps
            the forward model's predicted states inside (BallBalance: the plank angle, inside the
            safety layer's own limit, so the layer never has to brake the plank). An action is taken
            only if every state of its look (with `lookahead_actions`; else its predicted next state)
            stays inside, among the actions the model knows; when none does, the known action whose
            look leaves the bounds least; when the model knows none, the one nearest its data among
            those that leave the bounds least. Babbling is not limited.
        variance_bound: trust region: largest normalised predictive variance of the forward model for an action taken.
        max_points: dataset cap of the forward model.
        variance_threshold: forward model's data manager: variance ratio above which a point is added.
        adapt_threshold: data managers: error (in predictive sd) above which the model adapts.
        noise_threshold: data managers: error (in predictive sd) up to which a point is noise level.
        neighbour_correlation: data managers: kernel correlation that makes a neighbour.
        replace: data managers: neighbour a noise-level point replaces, "closest" or "oldest".
        adapt_max_remove: data managers: most neighbours one surprising point removes.
        relevance_threshold: forward model: lengthscale / input spread above which an input is dropped.
        exploration_episodes: episodes of random babbling before the model and the Q-function are built.
        exploration_scale: amplitude of the babbling actions.
        exploration_steps: babbling also lasts until this many transitions are collected.
        refit_every: refit the model and the Q-function at the first episode end at least this many steps after the last.
        fit_points: the forward model's hyperparameters are fitted on at most this many points.
        n_restarts: extra random starts of the first hyperparameter fits.
        seed: seed of every random choice (learn()'s and predict()'s own generators, SB3's global seeds, the env).
        verbose: 0 silent, 1 episode logs.
        device: "auto" or "cpu", both meaning the CPU (float64 numpy); any other device is refused.
        _init_setup_model: SB3 convention: build the model in the constructor.
    """

    def __init__(
        self,
        env: gym.Env | Any,
        gamma: float = 0.9,
        omega: float = 1.0,
        imagined_rollouts: int = 2,
        imagined_horizon: int = 5,
        imagined_noise: float = 0.3,
        target_refresh: int = 10,
        q_sweeps: int = 1,
        refit_sweeps: int = 30,
        q_max_points: int = 400,
        q_variance_threshold: float = 0.05,
        q_fit_points: int = 300,
        action_candidates: int = 9,
        action_restarts: int = 2,
        action_steps: int = 8,
        value_steps: int = 2,
        lookahead_actions: int = 0,
        lookahead_steps: int = 1,
        lookahead_switch: int = 0,
        lookahead_value: bool = True,
        goal_offsets: bool = False,
        max_action_change: float | None = None,
        state_limits: list[tuple[int, float, float]] | None = None,
        variance_bound: float = 0.2,
        max_points: int = 500,
        variance_threshold: float = 0.02,
        adapt_threshold: float = 6.0,
        noise_threshold: float = 1.0,
        neighbour_correlation: float = 0.8,
        replace: str = "closest",
        adapt_max_remove: int | None = 10,
        relevance_threshold: float = 10.0,
        exploration_episodes: int = 1,
        exploration_scale: float = 0.6,
        exploration_steps: int = 100,
        refit_every: int = 100,
        fit_points: int = 200,
        n_restarts: int = 1,
        seed: int | None = None,
        verbose: int = 0,
        device: str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            env, variance_bound=variance_bound, max_points=max_points, variance_threshold=variance_threshold,
            adapt_threshold=adapt_threshold, noise_threshold=noise_threshold, neighbour_correlation=neighbour_correlation,
            replace=replace, adapt_max_remove=adapt_max_remove, relevance_threshold=relevance_threshold,
            exploration_episodes=exploration_episodes, exploration_scale=exploration_scale, exploration_steps=exploration_steps,
            refit_every=refit_every, fit_points=fit_points, n_restarts=n_restarts, use_rrt=False, seed=seed, verbose=verbose,
            device=device, _init_setup_model=False,
        )
        check_q_settings(gamma=gamma, omega=omega, imagined_rollouts=imagined_rollouts, imagined_horizon=imagined_horizon,
                         imagined_noise=imagined_noise, target_refresh=target_refresh, q_sweeps=q_sweeps, refit_sweeps=refit_sweeps,
                         q_max_points=q_max_points, q_fit_points=q_fit_points, action_candidates=action_candidates,
                         action_restarts=action_restarts, action_steps=action_steps, value_steps=value_steps, lookahead_actions=lookahead_actions,
                         lookahead_steps=lookahead_steps, lookahead_switch=lookahead_switch, max_action_change=max_action_change,
                         state_limits=state_limits)
        for name, value in dict(gamma=gamma, omega=omega, imagined_rollouts=imagined_rollouts, imagined_horizon=imagined_horizon,
                                imagined_noise=imagined_noise, target_refresh=target_refresh, q_sweeps=q_sweeps,
                                refit_sweeps=refit_sweeps, q_max_points=q_max_points, q_variance_threshold=q_variance_threshold,
                                q_fit_points=q_fit_points, action_candidates=action_candidates, action_restarts=action_restarts,
                                action_steps=action_steps, value_steps=value_steps, lookahead_actions=lookahead_actions,
                                lookahead_steps=lookahead_steps, lookahead_switch=lookahead_switch, lookahead_value=bool(lookahead_value),
                                goal_offsets=bool(goal_offsets),
                                max_action_change=None if max_action_change is None else float(max_action_change),
                                state_limits=None if state_limits is None else [[int(d), float(lo), float(hi)] for d, lo, hi in state_limits]).items():
            setattr(self, name, value)
        self.hyperparameter_names = Q_HYPERPARAMETERS + MODEL_HYPERPARAMETERS
        if _init_setup_model:
            self._setup_model()

    # ---- set-up --------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        super()._setup_model()
        for dim, _, _ in self.state_limits or ():
            if dim >= self.state_dim:
                raise ValueError(f"state_limits dims must be < the observation's {self.state_dim} dimensions, got {dim}")
        self.q = GPQFunction(np.arange(self.state_dim), self.action_dim, self.gamma,
                             candidate_actions(self.action_dim, self.action_candidates), self.value_steps, **self._q_manager_settings())
        self.q_ready = False  # the Q-function is built at the forward model's first fit
        self.goal_dims = np.zeros(0, dtype=np.int64)  # state dimensions imagined transitions relabel (_relabel_goals)
        self.q_episode_rules = {rule: 0 for rule in RULES}
        self.q_total_rules = {rule: 0 for rule in RULES}
        self.imagined_points = 0
        self.target_change = 0.0
        self._steps_since_refresh = 0

    def _q_manager_settings(self) -> dict[str, Any]:
        return dict(max_points=self.q_max_points, variance_threshold=self.q_variance_threshold, adapt_threshold=self.adapt_threshold,
                    noise_threshold=self.noise_threshold, neighbour_correlation=self.neighbour_correlation, replace=self.replace,
                    adapt_max_remove=self.adapt_max_remove)

    def _configure_q(self) -> None:
        """Pass the Q hyperparameters' current values on (they may be changed after construction)."""
        check_q_settings(**{name: getattr(self, name) for name in Q_HYPERPARAMETERS
                            if name not in ("q_variance_threshold", "goal_offsets", "lookahead_value")})
        self.q.gamma, self.q.value_steps = float(self.gamma), int(self.value_steps)
        if len(self.q.candidates) != self.action_candidates:
            self.q.candidates = candidate_actions(self.action_dim, self.action_candidates)
        self.q.configure(**self._q_manager_settings())

    # ---- backups and imagination ------------------------------------------------------------------
    def backup(self, states: np.ndarray, actions: np.ndarray) -> Backup:
        """The model's next-state distribution and the expected reward (sigma points on task_cost) of transitions."""
        next_means, next_vars, _ = self.model.predict_distribution(states, actions)
        return next_means, next_vars, -sigma_point_expectation(self._cost, states, actions, next_means, next_vars)

    def _mean_step(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Next states by the model's mean (no variance: O(n) per prediction) and the reward there."""
        next_states = self.model.predict_mean(states, actions)
        with torch.no_grad():
            cost = self._cost(*(torch.as_tensor(x, dtype=torch.float64) for x in (states, actions, next_states)))
        return next_states, -cost.numpy()

    def _q_state_dims(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """State dimensions the Q-function sees (those the model uses or predicts, and those the task cost
        reads), among them the goal dimensions (read by the cost, neither predicted nor used by the model),
        and the goals the cost reads as offsets from a modelled dimension (`goal_offsets`; the Q-function
        sees the offset, so one value generalises over set-points)."""
        states, actions, _ = self.model.stored_transitions()
        read = np.flatnonzero(cost_relevant_dims(self._cost, states, actions))
        dynamic = np.union1d(self.model.input_state_dims, self.model.output_dims)
        goals = np.setdiff1d(read, dynamic).astype(np.int64)
        offsets = goal_offsets(self._cost, states, actions, goals, np.intersect1d(read, dynamic)) if self.goal_offsets else None
        return np.union1d(dynamic, read).astype(np.int64), goals, np.zeros((0, 2), dtype=np.int64) if offsets is None else offsets

    def _relabel_goals(self, states: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """States with their goal dimensions drawn uniformly from the range the stored data span.

        The model says the goal changes nothing in the dynamics (it neither predicts nor uses
        it), so an imagined transition is as valid for any goal; without this the Q-function
        sees only the few goals of the episodes so far and cannot tell a new one's value.
        """
        if len(self.goal_dims) == 0 or len(states) == 0:
            return states
        stored, _, _ = self.model.stored_transitions()
        low, high = stored[:, self.goal_dims].min(axis=0), stored[:, self.goal_dims].max(axis=0)
        states = states.copy()
        states[:, self.goal_dims] = rng.uniform(low, high, (len(states), len(self.goal_dims)))
        return states

    def _imagine(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, Backup]:
        """Imagined transitions: rollouts through the model's mean from stored states (goals relabelled),
        inside its trust region."""
        stored, _, _ = self.model.stored_transitions()
        states = self._relabel_goals(stored[rng.integers(len(stored), size=self.imagined_rollouts)], rng)
        columns: list[list[np.ndarray]] = [[], [], [], [], []]
        for _ in range(self.imagined_horizon):
            if len(states) == 0:
                break
            actions = np.clip(self.q.greedy_actions(states) + self.imagined_noise * rng.standard_normal((len(states), self.action_dim)),
                              -1.0, 1.0)
            next_means, next_vars, ratios = self.model.predict_distribution(states, actions)
            known = ratios <= self.variance_bound
            states, actions, next_means, next_vars = states[known], actions[known], next_means[known], next_vars[known]
            rewards = -sigma_point_expectation(self._cost, states, actions, next_means, next_vars) if len(states) else np.zeros(0)
            for column, value in zip(columns, (states, actions, next_means, next_vars, rewards)):
                column.append(value)
            states = next_means
        if not columns[0]:
            empty = np.zeros((0, self.state_dim))
            return empty, np.zeros((0, self.action_dim)), (empty, empty, np.zeros(0))
        states, actions, next_means, next_vars, rewards = (np.concatenate(column) for column in columns)
        return states, actions, (next_means, next_vars, rewards)

    # ---- acting --------------------------------------------------------------------------------
    def _decide(self, state: PlannerState, obs: np.ndarray, env_index: int = 0) -> np.ndarray:
        """One action (planning units [-1, 1]): equation 3.6 maximised inside the model's trust region."""
        start = time.perf_counter()
        action = self.choose_action(obs, state.last_actions.get(env_index))
        state.last_actions[env_index] = action
        state.latencies.append(time.perf_counter() - start)
        return action

    def choose_action(self, obs: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        """argmax of mu_q - omega * sigma_q over the action box, by L-BFGS-B from the best starts, within the trust region
        (or of a look through the model over a grid, with `lookahead_actions`)."""
        if self.lookahead_actions:
            return self._lookahead_action(obs, previous)
        low, high = self._reachable(previous)
        starts = self.q.candidates if previous is None else np.vstack((self.q.candidates, previous[None]))
        starts = np.clip(starts, low, high)
        values, _ = self.q.ucb(obs, starts, self.omega)
        best_starts = starts[np.argsort(-values, kind="stable")[: self.action_restarts]]

        def negative_ucb(action: np.ndarray) -> tuple[float, np.ndarray]:
            value, grad = self.q.ucb(obs, action[None], self.omega)
            return -float(value[0]), -grad[0]

        optimised = [scipy.optimize.minimize(negative_ucb, x0, jac=True, method="L-BFGS-B", bounds=list(zip(low, high)),
                                             options={"maxiter": self.action_steps}).x for x0 in best_starts]
        options = np.vstack((np.array(optimised), starts))
        values, _ = self.q.ucb(obs, options, self.omega)
        next_means, _, ratios = self.model.predict_distribution(np.repeat(obs[None], len(options), axis=0), options)
        return _best_known(options, values, ratios <= self.variance_bound, ratios, self._limit_excess(next_means))

    def _babble_action(self, state: PlannerState) -> np.ndarray:
        """GP-MPC's uniform babbling; with `max_action_change`, each draw is moved at most that far from the
        previous action (the robot's acceleration limit), so the safety layer's rate limiter never steps in."""
        action = super()._babble_action(state)
        if self.max_action_change is not None:
            low, high = self._reachable(state.last_actions.get(0))
            action = np.clip(action, low, high)
            state.last_actions[0] = action
        return action

    def _reachable(self, previous: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The box of actions `max_action_change` allows after `previous` (None: an episode's first step, after rest)."""
        if self.max_action_change is None:
            return -np.ones(self.action_dim), np.ones(self.action_dim)
        base = np.zeros(self.action_dim) if previous is None else np.asarray(previous, dtype=np.float64)
        return np.maximum(base - self.max_action_change, -1.0), np.minimum(base + self.max_action_change, 1.0)

    def _lookahead_action(self, obs: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        """The grid action of best `lookahead_steps`-step model backup minus omega * sigma_q, within the trust region.

        The model's predictive distribution carries the action's effect on the next states; the
        Q-function then only has to rank the states the look ends in. With `lookahead_switch` K,
        each look holds a first grid action for K steps and then goes to a second grid action for
        the rest. With `max_action_change` the first grid spans the actions reachable from
        `previous`, and the look goes from the first action to the second at that rate (a ramp: a
        rate-limited robot brakes that way), instead of jumping to it."""
        unit = candidate_actions(self.action_dim, self.lookahead_actions)  # a grid over [-1, 1]
        rate = self.max_action_change
        if rate is None:
            grid = unit
        else:
            low, high = self._reachable(previous)
            grid = low + (unit + 1.0) / 2.0 * (high - low)
        first = actions = grid
        states = np.repeat(obs[None], len(grid), axis=0)
        next_means, next_vars, ratios = self.model.predict_distribution(states, grid)
        values = -sigma_point_expectation(self._cost, states, grid, next_means, next_vars)  # the first step in expectation
        excess = self._limit_excess(next_means)
        discount = self.gamma
        for step in range(1, self.lookahead_steps):  # the rest through the model's mean, O(n) a prediction
            if step == self.lookahead_switch:  # the looks part here: each first action goes on to every second one
                first = actions = np.repeat(grid, len(grid), axis=0)
                seconds = np.tile(unit, (len(grid), 1))
                next_means, values, ratios, excess = (np.repeat(x, len(grid), axis=0) for x in (next_means, values, ratios, excess))
            if self.lookahead_switch and step >= self.lookahead_switch:
                actions = seconds if rate is None else np.clip(seconds, actions - rate, actions + rate)
            next_means, rewards = self._mean_step(next_means, actions)
            excess = np.maximum(excess, self._limit_excess(next_means))
            next_vars = np.zeros_like(next_means)
            values = values + discount * rewards
            discount *= self.gamma
        if self.lookahead_value:
            values += discount * self.q.values(next_means, next_vars)[0]
        if self.omega:
            values -= self.q.ucb(obs, first, 0.0)[0] - self.q.ucb(obs, first, self.omega)[0]  # omega * sigma_q(s, a)
        return _best_known(first, values, ratios <= self.variance_bound, ratios, excess)

    def _limit_excess(self, states: np.ndarray) -> np.ndarray:
        """How far each state lies outside `state_limits` (the largest excess over the bounded dimensions; 0 inside)."""
        excess = np.zeros(len(states))
        for dim, low, high in self.state_limits or ():
            excess = np.maximum(excess, np.maximum(low - states[:, dim], states[:, dim] - high))
        return np.maximum(excess, 0.0)

    # ---- learning --------------------------------------------------------------------------------
    def _learn_from(self, state: np.ndarray, action: np.ndarray, next_state: np.ndarray) -> None:
        super()._learn_from(state, action, next_state)
        if not self.q_ready:
            return
        self._configure_q()
        real_backup = self.backup(state[None], action[None])
        states, actions, imagined = self._imagine(self.rng)
        self.imagined_points += len(states)
        backup = tuple(np.concatenate((real, more)) for real, more in zip(real_backup, imagined))
        decisions = self.q.observe(np.vstack((state[None], states)), np.vstack((action[None], actions)), backup)  # type: ignore[arg-type]
        for decision in decisions:
            for rule, count in ((decision.rule, 1), ("forget", decision.forgotten)):
                self.q_episode_rules[rule] += count
                self.q_total_rules[rule] += count
        self._steps_since_refresh += 1
        if self._steps_since_refresh >= self.target_refresh:
            self.target_change = self.q.refresh(self.q_sweeps)
            self._steps_since_refresh = 0

    def _end_episode(self) -> None:
        was_exploring, last_refit = self.is_exploring, self._last_refit
        super()._end_episode()
        if self.is_exploring or not (was_exploring or self._last_refit != last_refit):
            return
        self._configure_q()
        dims, self.goal_dims, offsets = self._q_state_dims()
        if not self.q_ready or not np.array_equal(dims, self.q.state_dims) or not np.array_equal(offsets, self.q.offsets):
            # Built afresh (first fit, or the model's inputs grew): from the model's data, or the Q data kept so far.
            targets = None  # a first build starts from the expected rewards
            if self.q_ready:  # a rebuild keeps the targets learned so far: refitting from the rewards forgets what was learned
                states, actions, *_ = self.q._stored()
                targets = self.q.gp.Y[:, 0].copy()
            else:
                states, actions, _ = self.model.stored_transitions()
                states = self._relabel_goals(states, self.rng)
            self.q.reset(states, actions, self.backup(states, actions), state_dims=dims, offsets=offsets, targets=targets)
            self.q.fit(self.rng, self.q_fit_points, n_restarts=self.n_restarts)
            self.q.refresh(self.refit_sweeps)
        else:
            self.q.rebackup(self.backup)
        self.q.fit(self.rng, self.q_fit_points)
        self.target_change = self.q.refresh(self.refit_sweeps)
        self.q_ready = True

    def _dump_logs(self) -> None:
        """GP-MPC's records (see LOG_KEYS) plus the Q-function's."""
        self.logger.record("q/dataset_size", self.q.n_points)
        self.logger.record("q/input_dims", self.q.gp.input_dim)
        for rule in RULES:
            self.logger.record(f"q/rule_{rule}", self.q_episode_rules[rule])
        self.logger.record("q/imagined_points", self.imagined_points)
        self.logger.record("q/target_change", self.target_change)
        if self.q.n_points:
            self.logger.record("q/mean_target", float(np.mean(self.q.gp.Y)))
        self.logger.record("q/gamma", float(self.gamma))
        self.logger.record("q/omega", float(self.omega))
        self.logger.record("q/imagined_budget", int(self.imagined_rollouts * self.imagined_horizon))
        self.q_episode_rules = {rule: 0 for rule in RULES}
        self.imagined_points = 0
        super()._dump_logs()

    # ---- persistence ---------------------------------------------------------------------------------
    save_format = SAVE_FORMAT
    old_save_formats = ()

    def save(self, path: str, exclude: Any = None, include: Any = None, exact: bool = True) -> None:  # type: ignore[override]
        """Save the whole agent to `path` (.npz added if missing): arrays and a JSON header, no pickle.

        What GPMPC.save saves (hyperparameters, forward model, counters, planner states and
        generators), plus the Q-function (its GP with the factorisation, so a loaded agent acts
        bit for bit as this one, its records and data manager). `exact=False` leaves the
        forward model's factorisation out (see GPMPC.save); the Q-function's is always kept.
        """
        super().save(path, exclude=exclude, include=include, exact=exact)

    def _save_extra(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        meta.update(q_ready=self.q_ready, q_total_rules=self.q_total_rules, q_episode_rules=self.q_episode_rules,
                    imagined_points=self.imagined_points, target_change=self.target_change, steps_since_refresh=self._steps_since_refresh,
                    goal_dims=self.goal_dims.tolist())
        arrays.update({f"q_{key}": np.asarray(value) for key, value in self.q.state_dict().items()})

    def _load_extra(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.q.load_state_dict({key[2:]: value for key, value in arrays.items() if key.startswith("q_")})
        self.q_ready, self.imagined_points = bool(meta["q_ready"]), int(meta["imagined_points"])
        self.q_total_rules, self.q_episode_rules = dict(meta["q_total_rules"]), dict(meta["q_episode_rules"])
        self.target_change, self._steps_since_refresh = float(meta["target_change"]), int(meta["steps_since_refresh"])
        self.goal_dims = np.asarray(meta["goal_dims"], dtype=np.int64)

    @classmethod
    def load(cls, path: str, env: gym.Env | Any = None, device: str = "auto", **kwargs: Any) -> "GPQ":  # type: ignore[override]
        """Load a saved agent (no unpickling); `env` is needed to act (it provides task_cost).

        `kwargs` override saved hyperparameters; as GPMPC.load, the env is seeded with the agent's
        seed and the generators continue where they were saved, unless `seed=` is given.
        """
        return super().load(path, env=env, device=device, **kwargs)  # type: ignore[return-value]


def _best_known(options: np.ndarray, values: np.ndarray, known: np.ndarray, ratios: np.ndarray, excess: np.ndarray) -> np.ndarray:
    """The option of best value among those the model knows whose predicted states stay inside the state limits
    (`excess` 0); else the known option that leaves them least; else, when the model knows none, the one nearest to
    its data (smallest variance ratio) among those that leave the limits least (the limits hold in every branch)."""
    values = values - 1e-9 * np.sum(options**2, axis=1)  # a tie (a Q-function that knows nothing here) goes to the smallest action
    safe = known & (excess <= 0.0)
    if safe.any():
        return options[np.flatnonzero(safe)[np.argmax(values[safe])]].copy()
    if known.any():
        return options[np.flatnonzero(known)[np.argmin(excess[known])]].copy()
    least = np.flatnonzero(excess <= excess.min())
    return options[least[np.argmin(ratios[least])]].copy()


def check_q_settings(gamma: float, omega: float, imagined_rollouts: int, imagined_horizon: int, imagined_noise: float,
                     target_refresh: int, q_sweeps: int, refit_sweeps: int, q_max_points: int, q_fit_points: int,
                     action_candidates: int, action_restarts: int, action_steps: int, value_steps: int, lookahead_actions: int = 0,
                     lookahead_steps: int = 1, lookahead_switch: int = 0, max_action_change: float | None = None,
                     state_limits: list[tuple[int, float, float]] | None = None) -> None:
    """Raise a ValueError naming the setting if one of GPQ's own settings is out of range."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma}")
    if omega < 0.0 or imagined_noise < 0.0:
        raise ValueError(f"omega and imagined_noise must be >= 0, got omega={omega}, imagined_noise={imagined_noise}")
    at_least = {"imagined_rollouts": (imagined_rollouts, 0), "imagined_horizon": (imagined_horizon, 1),
                "target_refresh": (target_refresh, 1), "q_sweeps": (q_sweeps, 1), "refit_sweeps": (refit_sweeps, 0),
                "q_max_points": (q_max_points, 2), "q_fit_points": (q_fit_points, 2), "action_candidates": (action_candidates, 2),
                "action_restarts": (action_restarts, 1), "action_steps": (action_steps, 1), "value_steps": (value_steps, 0),
                "lookahead_actions": (lookahead_actions, 0), "lookahead_steps": (lookahead_steps, 1),
                "lookahead_switch": (lookahead_switch, 0)}
    for name, (value, minimum) in at_least.items():
        if int(value) != value or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if lookahead_actions == 1:
        raise ValueError("lookahead_actions must be 0 (act on mu_q) or an integer >= 2 (grid size), got 1")
    if lookahead_switch >= lookahead_steps and lookahead_switch:
        raise ValueError(f"lookahead_switch must be 0 or less than lookahead_steps ({lookahead_steps}), got {lookahead_switch}")
    if max_action_change is not None and not 0.0 < max_action_change <= 2.0:
        raise ValueError(f"max_action_change must be None or in (0, 2] (action units), got {max_action_change!r}")
    for limit in state_limits or ():
        if len(limit) != 3 or int(limit[0]) != limit[0] or limit[0] < 0 or not limit[1] < limit[2]:
            raise ValueError(f"state_limits must be None or a list of (dim, low, high) with an integer dim >= 0 and low < high, got {limit!r}")


__all__ = ["GPQ", "LOG_KEYS", "SAVE_FORMAT", "check_q_settings"]
