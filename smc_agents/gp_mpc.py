"""GP-MPC: model-predictive control on an incrementally learned GP forward model (thesis 3.1-3.2).

The loop, per environment step:
1. plan: optimise an action sequence over a short horizon against the task's own cost
   (`env.unwrapped.task_cost`), by gradient descent through the GP's analytic input
   gradients, warm-started from the previous plan; transitions the model is unsure of are
   penalised, and the first action is only taken where the model's variance is under the
   bound (the trust region). When the local optimiser stalls far from the goal, an RRT*
   over the model plans a longer path, which is executed and refines the model; when the
   tree knows nothing cheaper than the stall, its path to the edge of the known region is
   executed instead, so the next tree reaches further;
2. act, observe the transition, and let the data manager decide what the model keeps
   (add / replace / adapt / forget; one surprising point removes at most
   `adapt_max_remove` interfering neighbours, so a real change, which keeps surprising the
   model, clears its region while a lone outlier cannot wipe a well-learnt one);
3. at episode ends, every `refit_every` steps, refit hyperparameters and relevance (a
   refit may add model inputs and outputs, never drop ones chosen before: well-controlled
   data stops exciting the dimensions recovery depends on).

The first `exploration_episodes` episodes (and at least `exploration_steps` steps) babble:
random actions scaled by `exploration_scale`, so the model has data to start from.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections import deque
from typing import Any, Iterator

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import MaybeCallback
from threadpoolctl import threadpool_limits

from smc_agents.gp.data_manager import RULES
from smc_agents.gp.forward_model import GPForwardModel
from smc_agents.planning import ModelRRTStar, optimise_actions

SAVE_FORMAT = "smc_agents.GPMPC/1"

# What each logger record means (the docs page is generated from this).
LOG_KEYS = {
    "rollout/ep_rew_mean": "mean episode return over the last 100 episodes (Monitor)",
    "rollout/ep_len_mean": "mean episode length over the last 100 episodes",
    "rollout/success_rate": "fraction of the last 100 episodes that ended with info['is_success']",
    "time/episodes": "training episodes so far",
    "gp/dataset_size": "points the forward model holds now",
    "gp/input_dims": "GP input dimensions left after relevance determination",
    "gp/rule_add": "points added since the last log line (the model lacked data there, or was inaccurate)",
    "gp/rule_replace": "points that replaced a neighbour (noise-level error where the model knew the region)",
    "gp/rule_adapt": "points that triggered adaptation (a confident prediction was wrong: the system changed)",
    "gp/rule_forget": "oldest points dropped beyond max_points",
    "gp/prediction_error": "mean absolute one-step error of the model on the transitions just seen (state units)",
    "time/decision_latency_ms": "mean planning time per action (ms)",
    "planner/rrt_plans": "global RRT* plans executed so far (the local optimiser had stalled; the tree found a cheaper state)",
    "planner/rrt_explorations": "RRT* paths to the edge of the known region executed so far (the tree found nothing cheaper)",
    "planner/rrt_path_length": "actions in the last RRT* plan",
    "planner/rrt_rewires": "rewirings in the last RRT* tree",
}


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Run BLAS and torch on one thread inside, and restore them after.

    The planner's matrices are small (a few hundred rows): threads only add synchronisation,
    and on a 2-core machine shared with an env or another run they make decisions 2-3x slower.
    """
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(torch_threads)


def model_based_contract(env: Any) -> tuple[Any, Any]:
    """Return the env's (task_cost, goal getter), or say clearly what is missing."""
    if hasattr(env, "get_attr"):  # a VecEnv
        try:
            task_cost = env.get_attr("task_cost", indices=[0])[0]
        except AttributeError:
            task_cost = None
    else:
        task_cost = getattr(env.unwrapped, "task_cost", None)
    if not callable(task_cost):
        raise ValueError(
            "GPMPC needs the model-based contract: env.unwrapped.task_cost(obs, action, next_obs), a batched, "
            "differentiable torch cost equal to minus the dense reward (SMC envs provide it); this env has none"
        )
    return task_cost


class GPMPC(BaseAlgorithm):
    """GP-MPC agent with the Stable-Baselines3 surface (learn / predict / save / load, logger, callbacks).

    Args:
        env: a Gymnasium env (or a 1-env VecEnv) with Box observations and actions and the
            model-based contract (`task_cost`).
        horizon: planning horizon in steps.
        n_candidates: action sequences optimised in parallel (warm start, zero, random).
        optimizer_steps: loss-and-gradient evaluations of the L-BFGS-B planner per decision.
        variance_bound: trust region: largest normalised predictive variance (var / prior var)
            of a transition the planner may use.
        trust_penalty: weight of the squared variance excess in the planning loss.
        max_points: dataset cap of the forward model.
        variance_threshold: data manager: variance ratio above which a point is added.
        adapt_threshold: data manager: error (in predictive sd) above which the model adapts.
        noise_threshold: data manager: error (in predictive sd) up to which a point is noise level.
        neighbour_correlation: data manager: kernel correlation that makes a neighbour.
        replace: data manager: neighbour a noise-level point replaces, "closest" or "oldest".
        adapt_max_remove: data manager: most neighbours one surprising point removes (adapt rule).
        relevance_threshold: lengthscale / input spread above which an input is dropped.
        exploration_episodes: episodes of random babbling before planning starts.
        exploration_scale: amplitude of the babbling actions.
        exploration_steps: babbling also lasts until this many transitions are collected.
        refit_every: refit hyperparameters at the first episode end at least this many steps after the last refit.
        fit_points: hyperparameters are fitted on at most this many points.
        n_restarts: extra random starts of the hyperparameter fit (first fit).
        use_rrt: plan globally with RRT* when the local optimiser stalls (off by default: the
            local planner solves ArmDynamics and BallBalance; turn it on for tasks with traps,
            such as a swing-up: benchmarks/gp_mpc_rrt.py). `predict` plans globally too, on
            the task cost of the transitions it sees (pass `episode_start`, as evaluate_policy does).
        rrt_iterations: RRT* tree expansions per global plan.
        rrt_explore: when the tree finds no state cheaper than the stall, execute its path to
            the edge of the known region instead (exploration; the next tree reaches further).
        stall_steps: steps without cost improvement that count as a stall.
        stall_fraction: a stall only counts while the cost is above this fraction of the
            episode's first cost (far from the goal).
        variance_steps: the trust region is checked on this many first steps of the horizon.
        smoothness: weight of the planner's penalty on squared action changes (anti-chattering:
            near a goal the distance cost's gradient does not vanish, and a heavy payload held
            near the torque limit made the arm chatter, moving too fast to count as still).
        seed: seed of every random choice (numpy, torch, env).
        verbose: 0 silent, 1 episode logs.
        device: torch device of the planner's tensors (the GP itself runs in numpy on the CPU).
        _init_setup_model: SB3 convention: build the model in the constructor.
    """

    policy_aliases: dict[str, Any] = {}

    def __init__(
        self,
        env: gym.Env | Any,
        horizon: int = 8,
        n_candidates: int = 1,
        optimizer_steps: int = 10,
        variance_bound: float = 0.2,
        trust_penalty: float = 50.0,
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
        use_rrt: bool = False,
        rrt_iterations: int = 120,
        rrt_explore: bool = True,
        stall_steps: int = 15,
        stall_fraction: float = 0.2,
        variance_steps: int = 1,
        smoothness: float = 3.0,
        seed: int | None = None,
        verbose: int = 0,
        device: str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy=None,  # type: ignore[arg-type]  # no neural policy: the planner is the policy
            env=env,
            learning_rate=0.0,  # unused: planning, not gradient training of a policy
            verbose=verbose,
            device=device,
            seed=seed,
            support_multi_env=False,
            supported_action_spaces=(spaces.Box,),
        )
        if not (isinstance(self.observation_space, spaces.Box) and len(self.observation_space.shape) == 1):
            raise ValueError(f"GPMPC needs a 1-D Box observation space (a state vector), got {self.observation_space}")
        self.hyperparameters = dict(
            horizon=horizon, n_candidates=n_candidates, optimizer_steps=optimizer_steps,
            variance_bound=variance_bound, trust_penalty=trust_penalty, max_points=max_points,
            variance_threshold=variance_threshold, adapt_threshold=adapt_threshold,
            noise_threshold=noise_threshold, neighbour_correlation=neighbour_correlation, replace=replace,
            adapt_max_remove=adapt_max_remove, relevance_threshold=relevance_threshold,
            exploration_episodes=exploration_episodes, exploration_scale=exploration_scale,
            exploration_steps=exploration_steps, refit_every=refit_every,
            fit_points=fit_points, n_restarts=n_restarts, use_rrt=use_rrt, rrt_iterations=rrt_iterations, rrt_explore=rrt_explore,
            stall_steps=stall_steps, stall_fraction=stall_fraction, variance_steps=variance_steps, smoothness=smoothness,
        )
        for name, value in self.hyperparameters.items():
            setattr(self, name, value)
        if _init_setup_model:
            self._setup_model()

    # ---- set-up --------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self.task_cost = model_based_contract(self.env) if self.env is not None else None
        self.set_random_seed(self.seed)  # torch, numpy, the action space and the env's next reset
        self.rng = np.random.default_rng(self.seed)
        self.state_dim = int(self.observation_space.shape[0])
        self.action_dim = int(self.action_space.shape[0])
        self.action_low = self.action_space.low.astype(np.float64)
        self.action_high = self.action_space.high.astype(np.float64)
        self.model = GPForwardModel(
            self.state_dim, self.action_dim, max_points=self.max_points, variance_threshold=self.variance_threshold,
            adapt_threshold=self.adapt_threshold, noise_threshold=self.noise_threshold,
            neighbour_correlation=self.neighbour_correlation,
            replace=self.replace, adapt_max_remove=self.adapt_max_remove, relevance_threshold=self.relevance_threshold,
        )
        self._babble: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._plans: dict[int, np.ndarray] = {}
        self._queued: dict[int, list[np.ndarray]] = {}
        self._last_actions: dict[int, np.ndarray] = {}
        self._recent_costs: dict[int, deque] = {}
        self._first_costs: dict[int, float] = {}
        self._last_transition_start: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # predict(): (obs, action) per env
        self.episode_rules = {rule: 0 for rule in RULES}
        self.total_rules = {rule: 0 for rule in RULES}
        self.prediction_errors: list[float] = []
        self.decision_latencies: list[float] = []
        self.rrt_plans = 0
        self.rrt_explorations = 0
        self._last_rrt_tree: dict[str, int] = {}  # logged at the next log line (predict() has no logger)
        self._last_refit = 0

    def _denormalise(self, action: np.ndarray) -> np.ndarray:
        """[-1, 1] planning units -> env action."""
        return self.action_low + (action + 1.0) * 0.5 * (self.action_high - self.action_low)

    def _cost(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """The task cost on planning-unit actions."""
        low, high = torch.from_numpy(self.action_low), torch.from_numpy(self.action_high)
        return self.task_cost(obs, low + (action + 1.0) * 0.5 * (high - low), next_obs)

    @property
    def is_exploring(self) -> bool:
        return self.model.n_points == 0

    # ---- acting --------------------------------------------------------------------------------
    def _decide(self, obs: np.ndarray, env_index: int = 0) -> np.ndarray:
        """One planning decision (planning units) from a state observation."""
        start = time.perf_counter()
        queued = self._queued.get(env_index)
        if queued:
            action = queued.pop(0)
        else:
            action = self._plan_locally(obs, env_index)
        self.decision_latencies.append(time.perf_counter() - start)
        return action

    def _plan_locally(self, obs: np.ndarray, env_index: int) -> np.ndarray:
        previous = self._plans.get(env_index)
        shape = (self.horizon, self.action_dim)
        warm = np.zeros(shape) if previous is None else np.vstack((previous[1:], previous[-1:]))
        initial = [warm, np.zeros(shape)]
        initial += [self.rng.uniform(-0.5, 0.5, shape) for _ in range(max(self.n_candidates - 2, 0))]
        plan = optimise_actions(self.model, self._cost, obs, np.array(initial[: max(self.n_candidates, 1)]),
                                iterations=self.optimizer_steps, previous_action=self._last_actions.get(env_index),
                                smoothness=self.smoothness, variance_bound=self.variance_bound, trust_penalty=self.trust_penalty,
                                variance_steps=self.variance_steps)
        action = plan.actions[0]
        if plan.variance_ratios[0] > self.variance_bound:
            action = self._edge_action(obs, action)
        self._plans[env_index] = plan.actions
        self._last_actions[env_index] = action
        return action

    def _edge_action(self, obs: np.ndarray, proposed: np.ndarray) -> np.ndarray:
        """The proposal lies outside the trust region: the cheapest known action, or the nearest to known."""
        candidates = np.vstack((proposed[None], self.rng.uniform(-1, 1, (31, self.action_dim)),
                                proposed[None] * np.linspace(0.9, 0.0, 8)[:, None]))
        with torch.no_grad():
            states = torch.as_tensor(np.repeat(obs[None], len(candidates), 0), dtype=torch.float64)
            actions = torch.as_tensor(candidates, dtype=torch.float64)
            next_states, ratios = self.model.step(states, actions)
            costs = self._cost(states, actions, next_states).numpy()
        ratios = ratios.numpy()
        inside = ratios <= self.variance_bound
        if inside.any():
            return candidates[np.flatnonzero(inside)[np.argmin(costs[inside])]]
        return candidates[int(np.argmin(ratios))]

    def _maybe_plan_globally(self, obs: np.ndarray, cost: float, env_index: int = 0) -> None:
        """Run RRT* when the cost has not improved for `stall_steps` steps, far from the goal.

        Far means the cost is still above `stall_fraction` of the episode's first cost: a
        robot holding still at its goal also stops improving, and must not be sent exploring.
        """
        if not self.use_rrt:
            return
        first_cost = self._first_costs.setdefault(env_index, cost)
        history = self._recent_costs.setdefault(env_index, deque(maxlen=2 * self.stall_steps))
        history.append(cost)
        if len(history) < history.maxlen or self._queued.get(env_index):
            return
        recent, earlier = list(history)[self.stall_steps:], list(history)[: self.stall_steps]
        if np.mean(recent) < 0.95 * np.mean(earlier) or np.mean(recent) < self.stall_fraction * first_cost:
            return
        states, _, _ = self.model.stored_transitions()
        planner = ModelRRTStar(self.model, self._cost, self.action_dim, states.min(axis=0), states.max(axis=0),
                               variance_bound=self.variance_bound, iterations=self.rrt_iterations, rng=self.rng)
        tree = planner.plan(obs)
        if len(tree.actions) and tree.arrival < np.mean(recent):
            path = tree.actions
            self.rrt_plans += 1
        elif self.rrt_explore and len(tree.frontier_actions):
            # Nothing the model knows is better than where the robot is stuck: go to the edge
            # of the known region, so the data there lets the next tree reach further.
            path = tree.frontier_actions
            self.rrt_explorations += 1
        else:
            path = np.zeros((0, self.action_dim))
        if len(path):
            self._queued[env_index] = list(path)
            self._last_rrt_tree = {"planner/rrt_path_length": len(path), "planner/rrt_rewires": planner.rewires}
        history.clear()

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions for one observation (obs_dim,) or a batch (n_envs, obs_dim); planning is deterministic."""
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        obs = obs if batched else obs[None]
        if obs.shape[1:] != (self.state_dim,):
            raise ValueError(f"observation has shape {obs.shape[1:]}; expected ({self.state_dim},)")
        with single_threaded():
            actions = [self._predict_one(single, index, episode_start) for index, single in enumerate(obs)]
        result = self._denormalise(np.array(actions)).astype(self.action_space.dtype)
        return (result if batched else result[0]), state

    def _predict_one(self, obs: np.ndarray, index: int, episode_start: np.ndarray | None) -> np.ndarray:
        """Planning-unit action for env `index`; a new episode forgets that env's plan."""
        if episode_start is not None and episode_start[index]:
            for per_env in (self._plans, self._queued, self._last_actions, self._recent_costs, self._first_costs,
                            self._last_transition_start):
                per_env.pop(index, None)
        if self.is_exploring:
            return np.zeros(self.action_dim)
        previous = self._last_transition_start.get(index)
        if self.use_rrt and previous is not None:  # the same global planning as in learn(), on the task cost
            with torch.no_grad():
                cost = self._cost(*(torch.as_tensor(x[None], dtype=torch.float64) for x in (*previous, obs)))
            self._maybe_plan_globally(obs, float(cost[0]), index)
        action = self._decide(obs, index)
        self._last_transition_start[index] = (obs.copy(), action)
        return action

    # ---- learning --------------------------------------------------------------------------------
    def learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "GPMPC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> "GPMPC":
        with single_threaded():
            return self._learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    def _learn(self, total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar) -> "GPMPC":
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        callback.on_training_start(locals(), globals())
        obs = self._last_obs
        while self.num_timesteps < total_timesteps:
            state = np.asarray(obs[0], dtype=np.float64)
            if self.is_exploring:
                action = self.rng.uniform(-self.exploration_scale, self.exploration_scale, self.action_dim)
            else:
                action = self._decide(state)
            new_obs, rewards, dones, infos = self.env.step(self._denormalise(action)[None].astype(self.action_space.dtype))
            next_state = np.asarray(infos[0]["terminal_observation"] if dones[0] else new_obs[0], dtype=np.float64)
            self._learn_from(state, action, next_state)
            if not self.is_exploring:
                self._maybe_plan_globally(next_state, -float(rewards[0]))
            self.num_timesteps += 1
            self._update_info_buffer(infos, dones)
            callback.update_locals(locals())
            keep_going = callback.on_step()
            if dones[0]:  # the episode's bookkeeping happens even when a callback stops training here
                self._episode_num += 1
                self._end_episode()
                if log_interval and self._episode_num % log_interval == 0:
                    self._dump_logs()
            obs = new_obs
            self._last_obs = obs
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            if not keep_going:
                break
        callback.on_training_end()
        return self

    def _learn_from(self, state: np.ndarray, action: np.ndarray, next_state: np.ndarray) -> None:
        if self.is_exploring:
            self._babble.append((state, action, next_state))
            return
        decision, error = self.model.observe(state, action, next_state)
        for rule, count in ((decision.rule, 1), ("forget", decision.forgotten)):
            self.episode_rules[rule] += count
            self.total_rules[rule] += count
        self.prediction_errors.append(float(np.mean(error)))

    def _end_episode(self) -> None:
        self._plans.clear()
        self._queued.clear()
        self._last_actions.clear()
        self._recent_costs.clear()
        self._first_costs.clear()
        self._last_transition_start.clear()
        babbled = self._episode_num >= self.exploration_episodes and len(self._babble) >= self.exploration_steps
        if self.is_exploring and babbled:
            states, actions, next_states = (np.array(x) for x in zip(*self._babble))
            self.model.fit(states, actions, next_states, self._cost, self.rng, n_restarts=self.n_restarts,
                           max_fit_points=self.fit_points)
            self._babble = []
            self._last_refit = self.num_timesteps
        elif not self.is_exploring and self.num_timesteps - self._last_refit >= self.refit_every:
            self.model.refit(self._cost, self.rng, n_restarts=0, max_fit_points=self.fit_points)
            self._last_refit = self.num_timesteps

    def _dump_logs(self) -> None:
        """SB3 logger records: episode stats, dataset, rule counts, prediction error, latency."""
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", float(np.mean([info["r"] for info in self.ep_info_buffer])))
            self.logger.record("rollout/ep_len_mean", float(np.mean([info["l"] for info in self.ep_info_buffer])))
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", float(np.mean(self.ep_success_buffer)))
        self.logger.record("time/episodes", self._episode_num)
        self.logger.record("gp/dataset_size", self.model.n_points)
        for rule in RULES:
            self.logger.record(f"gp/rule_{rule}", self.episode_rules[rule])
        if self.model.data is not None:
            self.logger.record("gp/input_dims", len(self.model.input_state_dims) + len(self.model.input_action_dims))
        if self.prediction_errors:
            self.logger.record("gp/prediction_error", float(np.mean(self.prediction_errors)))
        if self.decision_latencies:
            self.logger.record("time/decision_latency_ms", 1e3 * float(np.mean(self.decision_latencies)))
        self.logger.record("planner/rrt_plans", self.rrt_plans)
        self.logger.record("planner/rrt_explorations", self.rrt_explorations)
        for key, value in self._last_rrt_tree.items():
            self.logger.record(key, value)
        self.logger.dump(step=self.num_timesteps)
        self.episode_rules = {rule: 0 for rule in RULES}
        self.prediction_errors, self.decision_latencies = [], []

    # ---- persistence ---------------------------------------------------------------------------------
    def save(self, path: str, exclude: Any = None, include: Any = None) -> None:  # type: ignore[override]
        """Save to `path` (.npz added if missing): arrays and a JSON header, no pickle."""
        path = path if str(path).endswith(".npz") else f"{path}.npz"
        meta = {
            "format": SAVE_FORMAT, "hyperparameters": self.hyperparameters, "seed": self.seed,
            "state_dim": self.state_dim, "action_dim": self.action_dim,
            "action_low": self.action_low.tolist(), "action_high": self.action_high.tolist(),
            "num_timesteps": self.num_timesteps, "episodes": self._episode_num, "total_rules": self.total_rules,
            "has_model": self.model.data is not None,
        }
        arrays = {f"model_{key}": np.asarray(value) for key, value in self.model.state_dict().items()} if self.model.data is not None else {}
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        np.savez(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str, env: gym.Env | Any = None, device: str = "cpu", **kwargs: Any) -> "GPMPC":  # type: ignore[override]
        """Load a saved agent (no unpickling); `env` is needed to act (it provides task_cost)."""
        path = path if str(path).endswith(".npz") else f"{path}.npz"
        try:
            with np.load(path, allow_pickle=False) as archive:
                meta = json.loads(str(archive["meta"]))
                arrays = {key[6:]: archive[key] for key in archive.files if key.startswith("model_")}
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as error:
            raise ValueError(f"{path} is not a saved GPMPC agent (or it is corrupt): {error}") from error
        if meta.get("format") != SAVE_FORMAT:
            raise ValueError(f"{path} has format {meta.get('format')!r}; expected {SAVE_FORMAT!r}")
        if env is None:
            raise ValueError("GPMPC.load needs env= (the planner uses the env's task_cost)")
        agent = cls(env, seed=meta["seed"], device=device, **{**meta["hyperparameters"], **kwargs})
        if agent.state_dim != meta["state_dim"] or agent.action_dim != meta["action_dim"]:
            raise ValueError(f"{path} was saved for state/action dims {meta['state_dim']}/{meta['action_dim']}, "
                             f"the env has {agent.state_dim}/{agent.action_dim}")
        if meta["has_model"]:
            try:
                agent.model.load_state_dict(arrays)
            except (KeyError, ValueError, IndexError) as error:
                raise ValueError(f"{path}: the saved forward model is corrupt: {error}") from error
        agent.num_timesteps, agent._episode_num = meta["num_timesteps"], meta["episodes"]
        agent.total_rules = meta["total_rules"]
        return agent

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return [], []
