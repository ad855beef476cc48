"""GP-MPC: model-predictive control on an incrementally learned GP forward model (thesis 3.1-3.2).

The loop, per environment step:
1. plan: optimise an action sequence over a short horizon against the task's own cost
   (`env.unwrapped.task_cost`), by gradient descent through the GP's analytic input
   gradients (the cost's own gradient in closed form where the env gives
   `task_cost_gradient`, else by torch autograd), warm-started from the previous plan;
   transitions the model is unsure of are penalised, and the first action is only taken
   where the model's variance is under the bound (the trust region). Every predicted next
   state gets the disturbance estimate added (offset-free MPC: an exponential average of
   the episode's one-step prediction errors, `disturbance_rate`), so a small model error
   near the goal, or a payload the model has not learnt yet, leaves no steady offset. When
   the local optimiser stalls far from the goal, an RRT* over the model plans a longer path,
   which is executed and refines the model; when the tree knows nothing cheaper than the
   stall, its path to the edge of the known region is executed instead, so the next tree
   reaches further;
2. act, observe the transition, and let the data manager decide what the model keeps
   (add / replace / adapt / forget; one surprising point removes at most
   `adapt_max_remove` interfering neighbours, so a real change, which keeps surprising the
   model, clears its region while a lone outlier cannot wipe a well-learnt one);
3. at episode ends, every `refit_every` steps, refit hyperparameters and relevance (a
   refit may add model inputs and outputs, never drop ones chosen before: well-controlled
   data stops exciting the dimensions recovery depends on). A state input must also be
   predictable one step ahead (a linear map of state and action beats its mean out of
   sample): i.i.d. noise signals are never inputs, however a fit on few points scores them.

The first `exploration_episodes` episodes (and at least `exploration_steps` steps) babble:
random actions scaled by `exploration_scale`, so the model has data to start from.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.type_aliases import MaybeCallback
from threadpoolctl import ThreadpoolController

from smc_agents.base import SMCAlgorithm
from smc_agents.gp.data_manager import RULES
from smc_agents.gp.forward_model import GPForwardModel
from smc_agents.planning import ModelRRTStar, autograd_cost_gradient, optimise_actions

SAVE_FORMAT = "smc_agents.GPMPC/3"
# Still loaded: the hyperparameters, the model and the counters; /1's generators start afresh from the seed. /2 is
# restored whole; it predates `disturbance_rate`, so its agents load with the disturbance estimate off, as they ran.
OLD_SAVE_FORMATS = ("smc_agents.GPMPC/2", "smc_agents.GPMPC/1")
RESTORED_OLD_FORMATS = ("smc_agents.GPMPC/2",)  # old formats whose counters, buffers and planner states are restored too
DEVICES = ("auto", "cpu")
LATENCY_WINDOW = 1000  # decision latencies kept per planner state (the log line's mean is over these)
# Hyperparameters that configure the forward model and its data manager (synchronised before each use).
MODEL_SETTINGS = ("max_points", "variance_threshold", "adapt_threshold", "noise_threshold", "neighbour_correlation",
                  "replace", "adapt_max_remove")

# What each logger record means (the docs page is generated from this).
LOG_KEYS = {
    "rollout/ep_rew_mean": "mean episode return over the last 100 episodes (Monitor)",
    "rollout/ep_len_mean": "mean episode length over the last 100 episodes",
    "rollout/success_rate": "fraction of the last 100 episodes that ended with info['is_success']",
    "time/episodes": "training episodes so far",
    "time/total_timesteps": "environment steps so far",
    "time/fps": "environment steps per second in this learn() call",
    "time/time_elapsed": "seconds since this learn() call started",
    "gp/dataset_size": "points the forward model holds now",
    "gp/input_dims": "GP input dimensions left after relevance determination",
    "gp/rule_add": "points added since the last log line (the model lacked data there, or was inaccurate)",
    "gp/rule_replace": "points that replaced a neighbour (noise-level error where the model knew the region)",
    "gp/rule_adapt": "points that triggered adaptation (a confident prediction was wrong: the system changed)",
    "gp/rule_forget": "oldest points dropped beyond max_points",
    "gp/prediction_error": "mean absolute one-step error of the model on the transitions just seen (state units)",
    "time/decision_latency_ms": f"mean planning time per training action since the last log line (at most the last {LATENCY_WINDOW})",
    "planner/rrt_plans": "global RRT* plans executed in training so far (the local optimiser had stalled; the tree found a cheaper state)",
    "planner/rrt_explorations": "RRT* paths to the edge of the known region executed in training so far (the tree found nothing cheaper)",
    "planner/rrt_path_length": "actions in the last training RRT* plan",
    "planner/rrt_rewires": "rewirings in the last training RRT* tree",
}


@functools.lru_cache(maxsize=1)
def _threadpool_controller() -> ThreadpoolController:
    """The loaded BLAS libraries, found once: finding them took 8% of a decision when every predict call did it."""
    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Run BLAS and torch on one thread inside, and restore them after.

    The planner's matrices are small (a few hundred rows): threads only add synchronisation,
    and on a machine shared with an env or another run they compete for the same cores.
    """
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with _threadpool_controller().limit(limits=1, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(torch_threads)


def _env_attribute(env: Any, name: str) -> Any:
    """`env.unwrapped.<name>`, also through a VecEnv (its first env); None when there is none."""
    if hasattr(env, "get_attr"):  # a VecEnv
        try:
            return env.get_attr(name, indices=[0])[0]
        except AttributeError:
            return None
    return getattr(env.unwrapped, name, None)


def model_based_contract(env: Any) -> Callable[..., torch.Tensor]:
    """Return the env's task_cost, or say clearly that it is missing."""
    task_cost = _env_attribute(env, "task_cost")
    if not callable(task_cost):
        raise ValueError(
            "GPMPC and GPQ need the model-based contract: env.unwrapped.task_cost(obs, action, next_obs), a batched, "
            "differentiable torch cost equal to minus the dense reward (SMC envs provide it); this env has none"
        )
    return task_cost


class PlanningCost:
    """The env's task cost on planning-unit actions: [-1, 1] mapped linearly onto the action box.

    `with_gradient` gives the cost and its gradients in numpy for the planner's optimiser: from
    the env's closed-form `task_cost_gradient` when it has one, else by autograd on `task_cost`.
    """

    def __init__(self, task_cost: Callable[..., torch.Tensor], low: np.ndarray, high: np.ndarray,
                 task_cost_gradient: Callable[..., tuple[np.ndarray, ...]] | None = None) -> None:
        self.task_cost = task_cost
        self.low, self.high = torch.from_numpy(low), torch.from_numpy(high)
        self.low_array = np.asarray(low, dtype=np.float64)  # the numpy path's copy (with_gradient runs per optimiser step)
        self.identity = bool(np.all(low == -1.0) and np.all(high == 1.0))  # the box is [-1, 1]: nothing to map (a planner calls this often)
        self.half_range = 0.5 * (high - low)
        self.task_cost_gradient = task_cost_gradient if callable(task_cost_gradient) else autograd_cost_gradient(task_cost)

    def __call__(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        if self.identity:
            return self.task_cost(obs, action, next_obs)
        return self.task_cost(obs, self.low + (action + 1.0) * 0.5 * (self.high - self.low), next_obs)

    def with_gradient(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> tuple[np.ndarray, ...]:
        """(cost, d_obs, d_action, d_next_obs) in numpy, the action gradient in planning units."""
        if self.identity:
            return self.task_cost_gradient(obs, action, next_obs)
        cost, d_obs, d_action, d_next_obs = self.task_cost_gradient(obs, self.low_array + (action + 1.0) * self.half_range, next_obs)
        return cost, d_obs, d_action * self.half_range, d_next_obs

    def __repr__(self) -> str:
        return f"{getattr(self.task_cost, '__qualname__', repr(self.task_cost))} (on GPMPC's planning-unit actions)"


def is_stalled(costs: Sequence[float], first_cost: float, floor: float, stall_fraction: float,
               min_improvement: float = 0.05) -> bool:
    """Whether a window of transition costs (an earlier half, then a recent half) is a stall far from the goal.

    Improving: the recent half's mean is below the earlier half's by more than `min_improvement`
    of the earlier mean's magnitude (relative, so it holds for negative costs too). Near the
    goal: the recent mean is within `stall_fraction` of the way from `floor` (the lowest cost
    the task is known to reach) to the episode's first cost. A stall is neither.
    """
    half = len(costs) // 2
    earlier, recent = float(np.mean(costs[:half])), float(np.mean(costs[half:]))
    improving = recent < earlier - min_improvement * abs(earlier)
    near_goal = recent - floor < stall_fraction * (first_cost - floor)
    return not improving and not near_goal


# PlannerState fields that belong to one episode of one env (cleared when it ends).
EPISODE_MEMORY = ("plans", "last_actions", "queued", "recent_costs", "first_costs", "best_costs", "disturbances",
                  "last_decisions")


@dataclass
class PlannerState:
    """What the planner remembers for one caller, learn() or predict(): per-env episode memory,
    its random generator, decision latencies and RRT* counters.

    Each caller has its own, so an evaluation in the middle of a training episode leaves the
    warm start, stall history, queued path and random draws of training untouched.
    """

    rng: np.random.Generator
    plans: dict[int, np.ndarray] = field(default_factory=dict)  # warm start: the last optimised sequence
    last_actions: dict[int, np.ndarray] = field(default_factory=dict)  # the action just taken (smoothness penalty)
    queued: dict[int, list[np.ndarray]] = field(default_factory=dict)  # an RRT* path being executed
    recent_costs: dict[int, deque] = field(default_factory=dict)  # the stall detector's window of transition costs
    first_costs: dict[int, float] = field(default_factory=dict)  # the episode's first transition cost
    best_costs: dict[int, float] = field(default_factory=dict)  # the episode's lowest transition cost
    disturbances: dict[int, np.ndarray] = field(default_factory=dict)  # the offset estimate added to the model's predictions
    last_decisions: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # (obs, action) of the last decision
    latencies: deque = field(default_factory=lambda: deque(maxlen=LATENCY_WINDOW))  # seconds per decision
    rrt_plans: int = 0
    rrt_explorations: int = 0
    last_tree: dict[str, int] = field(default_factory=dict)  # the last executed tree's log records

    def forget_episode(self, env_index: int | None = None) -> None:
        """Drop the episode memory of env `env_index` (every env if None): a new episode starts."""
        for name in EPISODE_MEMORY:
            memory = getattr(self, name)
            if env_index is None:
                memory.clear()
            else:
                memory.pop(env_index, None)

    def to_json(self) -> dict[str, Any]:
        """Everything but the generator as JSON values (floats round-trip exactly)."""
        def per_env(memory: dict, encode: Callable[[Any], Any]) -> dict[str, Any]:
            return {str(index): encode(value) for index, value in memory.items()}

        return {
            "plans": per_env(self.plans, lambda plan: plan.tolist()),
            "last_actions": per_env(self.last_actions, lambda action: action.tolist()),
            "queued": per_env(self.queued, lambda path: [action.tolist() for action in path]),
            "recent_costs": per_env(self.recent_costs, lambda window: {"maxlen": window.maxlen, "costs": list(window)}),
            "first_costs": per_env(self.first_costs, float),
            "best_costs": per_env(self.best_costs, float),
            "disturbances": per_env(self.disturbances, lambda offset: offset.tolist()),
            "last_decisions": per_env(self.last_decisions, lambda start: [start[0].tolist(), start[1].tolist()]),
            "latencies": list(self.latencies),
            "rrt_plans": self.rrt_plans,
            "rrt_explorations": self.rrt_explorations,
            "last_tree": dict(self.last_tree),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], rng: np.random.Generator) -> "PlannerState":
        """The inverse of to_json, with `rng` as the generator."""
        def per_env(name: str, decode: Callable[[Any], Any]) -> dict[int, Any]:
            return {int(index): decode(value) for index, value in data.get(name, {}).items()}  # absent: saved before it existed

        def array(values: Any) -> np.ndarray:
            return np.asarray(values, dtype=np.float64)

        return cls(
            rng=rng,
            plans=per_env("plans", array),
            last_actions=per_env("last_actions", array),
            queued=per_env("queued", lambda path: [array(action) for action in path]),
            recent_costs=per_env("recent_costs", lambda window: deque(window["costs"], maxlen=window["maxlen"])),
            first_costs=per_env("first_costs", float),
            best_costs=per_env("best_costs", float),
            disturbances=per_env("disturbances", array),
            # saves made before last_decisions existed kept predict's last (obs, action) as last_transition_start
            last_decisions=per_env("last_decisions" if "last_decisions" in data else "last_transition_start",
                                   lambda start: (array(start[0]), array(start[1]))),
            latencies=deque(data["latencies"], maxlen=LATENCY_WINDOW),
            rrt_plans=int(data["rrt_plans"]),
            rrt_explorations=int(data["rrt_explorations"]),
            last_tree=dict(data["last_tree"]),
        )


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A numpy Generator restored from its `bit_generator.state` (a JSON-serialisable dict)."""
    rng = np.random.Generator(getattr(np.random, state["bit_generator"])())
    rng.bit_generator.state = state
    return rng


def _json_value(value: Any) -> Any:
    """json.dumps fallback for numpy scalars and arrays."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


class GPMPC(SMCAlgorithm):
    """GP-MPC agent with the Stable-Baselines3 surface (learn / predict / save / load, logger, callbacks).

    Args:
        env: a Gymnasium env (or a 1-env VecEnv) with a 1-D Box observation (a state vector),
            a 1-D Box action (one action per step: a bandit env's whole-trajectory action is
            refused) and the model-based contract (`task_cost`). As SB3 does, a plain env is
            wrapped in a `Monitor` (unless it has one) and a 1-env `DummyVecEnv` (`verbose=1` says so).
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
            learn() and predict() each keep their own planner state (`learn_state`, `predict_state`)
            and generator, so evaluating in the middle of training does not change training.
        rrt_iterations: RRT* tree expansions per global plan.
        rrt_explore: when the tree finds no state cheaper than the stall, execute its path to
            the edge of the known region instead (exploration; the next tree reaches further).
        stall_steps: steps without cost improvement that count as a stall: the mean task cost of the
            last `stall_steps` transitions is not below that of the `stall_steps` before by more
            than 5% of its magnitude (learn() and predict() both use the transitions' `task_cost`).
        stall_fraction: a stall only counts far from the goal: while the recent mean cost is above
            floor + stall_fraction * (episode's first cost - floor). The floor is 0 for a cost that
            is never negative (a distance, as ArmDynamics'), else the lowest cost seen in training
            or in the episode (a bonus term makes BallBalance's cost negative).
        variance_steps: the trust region is checked on this many first steps of the horizon.
        smoothness: weight of the planner's penalty on squared action changes (anti-chattering:
            near a goal the distance cost's gradient does not vanish, and a heavy payload held
            near the torque limit made the arm chatter, moving too fast to count as still). 6.0
            since 2026-12-20 (3.0 before): at 3.0 the arm still chattered at the target after a
            payload or a weak motor arrived (the joint speeds jumping between 0.0 and 0.2 rad/s
            from step to step, the position still) and failed the stillness of success in 5 of 30
            development episodes; at 6.0 in none.
        disturbance_rate: offset-free MPC: the planner adds a constant disturbance to every
            predicted next state, an exponential moving average of the episode's one-step
            prediction errors (observed minus predicted, on the modelled dimensions) with this
            weight on the newest; 0 turns it off. A small model error near the goal (gravity at a
            pose with few data, a payload) otherwise leaves a steady offset the planner cannot see.
        seed: seed of every random choice: learn()'s generator, predict()'s own generator (reseeded
            from it whenever every env in a predict call starts an episode, so an evaluation's actions
            do not depend on the evaluations before it), SB3's global seeds and the env.
        verbose: 0 silent, 1 episode logs.
        device: accepted for SB3 compatibility, "auto" or "cpu", both meaning the CPU: the GP and
            the planner run in float64 on the CPU (numpy, and numba-compiled loops for the planner's
            rollouts) and the task cost in torch on the CPU
            (there is no GPU path); any other device is refused.
        _init_setup_model: SB3 convention: build the model in the constructor.
    """

    save_format = SAVE_FORMAT  # what save writes; load reads it and old_save_formats
    old_save_formats = OLD_SAVE_FORMATS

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
        smoothness: float = 6.0,
        disturbance_rate: float = 0.3,
        seed: int | None = None,
        verbose: int = 0,
        device: str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if str(device) not in DEVICES:
            raise ValueError(f"device={device!r} is not accepted; accepted values: {DEVICES} (both mean the CPU: "
                             f"{type(self).__name__}'s GPs run in float64 numpy on the CPU)")
        if not 0.0 <= disturbance_rate <= 1.0:
            raise ValueError(f"disturbance_rate={disturbance_rate!r} is not accepted; accepted values: a number in [0, 1] "
                             "(0 turns the disturbance estimate off)")
        super().__init__(
            policy=None,  # type: ignore[arg-type]  # no neural policy: the planner is the policy
            env=env,
            learning_rate=0.0,  # unused: planning, not gradient training of a policy
            verbose=verbose,
            device="cpu",
            seed=seed,
            support_multi_env=False,
            supported_action_spaces=(spaces.Box,),
        )
        if len(self.action_space.shape) != 1:
            raise ValueError(
                f"{type(self).__name__} needs a 1-D Box action space (one action per step), got {self.action_space}: a bandit env "
                "(SMC/<Task>Bandit-v0) takes a whole (T, action_dim) trajectory per episode; use the step-by-step SMC/<Task>-v0"
            )
        if not (isinstance(self.observation_space, spaces.Box) and len(self.observation_space.shape) == 1):
            raise ValueError(f"{type(self).__name__} needs a 1-D Box observation space (a state vector), got {self.observation_space}")
        hyperparameters = dict(
            horizon=horizon, n_candidates=n_candidates, optimizer_steps=optimizer_steps,
            variance_bound=variance_bound, trust_penalty=trust_penalty, max_points=max_points,
            variance_threshold=variance_threshold, adapt_threshold=adapt_threshold,
            noise_threshold=noise_threshold, neighbour_correlation=neighbour_correlation, replace=replace,
            adapt_max_remove=adapt_max_remove, relevance_threshold=relevance_threshold,
            exploration_episodes=exploration_episodes, exploration_scale=exploration_scale,
            exploration_steps=exploration_steps, refit_every=refit_every,
            fit_points=fit_points, n_restarts=n_restarts, use_rrt=use_rrt, rrt_iterations=rrt_iterations, rrt_explore=rrt_explore,
            stall_steps=stall_steps, stall_fraction=stall_fraction, variance_steps=variance_steps, smoothness=smoothness,
            disturbance_rate=disturbance_rate,
        )
        self.hyperparameter_names = tuple(hyperparameters)
        for name, value in hyperparameters.items():
            setattr(self, name, value)
        if _init_setup_model:
            self._setup_model()

    # ---- set-up --------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self.task_cost = model_based_contract(self.env) if self.env is not None else None
        self.set_random_seed(self.seed)  # torch, numpy, the action space and the env's next reset
        self.rng = np.random.default_rng(self.seed)  # learn(): babbling, planning, fits
        # predict()'s generator comes from the same seed on its own stream (no seed: fresh entropy, kept for save).
        self._predict_entropy = self.seed if self.seed is not None else int(np.random.SeedSequence().entropy)
        self.state_dim = int(self.observation_space.shape[0])
        self.action_dim = int(self.action_space.shape[0])
        self.action_low = self.action_space.low.astype(np.float64)
        self.action_high = self.action_space.high.astype(np.float64)
        cost_gradient = _env_attribute(self.env, "task_cost_gradient") if self.env is not None else None
        self._cost = PlanningCost(self.task_cost, self.action_low, self.action_high, cost_gradient)
        self.model = GPForwardModel(self.state_dim, self.action_dim, relevance_threshold=self.relevance_threshold,
                                    **{name: getattr(self, name) for name in MODEL_SETTINGS})
        self._babble: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.learn_state = PlannerState(rng=self.rng)
        self.predict_state = PlannerState(rng=self._predict_generator())
        self._lowest_training_cost = np.inf  # the lowest transition cost the stall detector has seen in training
        self.episode_rules = {rule: 0 for rule in RULES}
        self.total_rules = {rule: 0 for rule in RULES}
        self.prediction_errors: list[float] = []
        self._last_refit = 0

    def _predict_generator(self) -> np.random.Generator:
        """predict()'s generator, fresh from the seed: evaluation draws nothing from training's generator."""
        return np.random.default_rng(np.random.SeedSequence(self._predict_entropy, spawn_key=(1,)))

    def _configure_model(self) -> None:
        """Pass the model's hyperparameters' current values on to it (they may be changed after construction)."""
        self.model.configure(relevance_threshold=self.relevance_threshold, **{name: getattr(self, name) for name in MODEL_SETTINGS})

    def _denormalise(self, action: np.ndarray) -> np.ndarray:
        """[-1, 1] planning units -> env action."""
        return self.action_low + (action + 1.0) * 0.5 * (self.action_high - self.action_low)

    def _transition_cost(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> float:
        """The task cost of one transition (planning-unit action)."""
        cost = self._cost.with_gradient(*(np.asarray(x, dtype=np.float64)[None] for x in (obs, action, next_obs)))[0]
        return float(cost[0])

    @property
    def is_exploring(self) -> bool:
        return self.model.n_points == 0

    @property
    def rrt_plans(self) -> int:
        """Global RRT* plans executed in training (predict's are in `predict_state.rrt_plans`)."""
        return self.learn_state.rrt_plans

    @property
    def rrt_explorations(self) -> int:
        """RRT* paths to the edge of the known region executed in training (predict's: `predict_state`)."""
        return self.learn_state.rrt_explorations

    # ---- acting --------------------------------------------------------------------------------
    def _decide(self, state: PlannerState, obs: np.ndarray, env_index: int = 0) -> np.ndarray:
        """One planning decision (planning units) from a state observation."""
        start = time.perf_counter()
        self._update_disturbance(state, obs, env_index)
        queued = state.queued.get(env_index)
        if queued:
            action = queued.pop(0)
        else:
            action = self._plan_locally(state, obs, env_index)
        state.last_decisions[env_index] = (obs.copy(), action.copy())
        state.latencies.append(time.perf_counter() - start)
        return action

    def _update_disturbance(self, state: PlannerState, obs: np.ndarray, env_index: int) -> None:
        """Move the env's disturbance estimate toward the last decision's one-step prediction error (modelled dims only)."""
        previous = state.last_decisions.get(env_index)
        if not self.disturbance_rate or previous is None:
            return
        predicted = self.model.predict_mean(*previous)[0]
        error = np.zeros(self.state_dim)
        outputs = self.model.output_dims
        error[outputs] = obs[outputs] - predicted[outputs]
        estimate = state.disturbances.get(env_index, np.zeros(self.state_dim))
        estimate[np.setdiff1d(np.arange(self.state_dim), outputs)] = 0.0  # a refit may have changed the modelled dims
        state.disturbances[env_index] = (1.0 - self.disturbance_rate) * estimate + self.disturbance_rate * error

    def _disturbance(self, state: PlannerState, env_index: int) -> np.ndarray | None:
        return state.disturbances.get(env_index) if self.disturbance_rate else None

    def _plan_locally(self, state: PlannerState, obs: np.ndarray, env_index: int) -> np.ndarray:
        previous = state.plans.get(env_index)
        shape = (self.horizon, self.action_dim)
        warm = np.zeros(shape) if previous is None else np.vstack((previous[1:], previous[-1:]))
        initial = [warm, np.zeros(shape)]
        initial += [state.rng.uniform(-0.5, 0.5, shape) for _ in range(max(self.n_candidates - 2, 0))]
        plan = optimise_actions(self.model, self._cost, obs, np.array(initial[: max(self.n_candidates, 1)]),
                                iterations=self.optimizer_steps, previous_action=state.last_actions.get(env_index),
                                smoothness=self.smoothness, variance_bound=self.variance_bound, trust_penalty=self.trust_penalty,
                                variance_steps=self.variance_steps, disturbance=self._disturbance(state, env_index))
        action = plan.actions[0]
        if plan.variance_ratios[0] > self.variance_bound:
            action = self._edge_action(state.rng, obs, action, self._disturbance(state, env_index))
        state.plans[env_index] = plan.actions
        state.last_actions[env_index] = action
        return action

    def _edge_action(self, rng: np.random.Generator, obs: np.ndarray, proposed: np.ndarray,
                     disturbance: np.ndarray | None = None) -> np.ndarray:
        """The proposal lies outside the trust region: the cheapest known action, or the nearest to known."""
        candidates = np.vstack((proposed[None], rng.uniform(-1, 1, (31, self.action_dim)),
                                proposed[None] * np.linspace(0.9, 0.0, 8)[:, None]))
        with torch.no_grad():
            states = torch.as_tensor(np.repeat(obs[None], len(candidates), 0), dtype=torch.float64)
            actions = torch.as_tensor(candidates, dtype=torch.float64)
            next_states, ratios = self.model.step(states, actions)
            if disturbance is not None:
                next_states = next_states + torch.as_tensor(disturbance)
            costs = self._cost(states, actions, next_states).numpy()
        ratios = ratios.numpy()
        inside = ratios <= self.variance_bound
        if inside.any():
            return candidates[np.flatnonzero(inside)[np.argmin(costs[inside])]]
        return candidates[int(np.argmin(ratios))]

    def _maybe_plan_globally(self, state: PlannerState, obs: np.ndarray, cost: float, env_index: int = 0) -> None:
        """Run RRT* when the task cost has stalled far from the goal (`is_stalled`, see `stall_fraction`).

        A robot holding still at its goal also stops improving, and must not be sent exploring.
        """
        if not self.use_rrt:
            return
        first_cost = state.first_costs.setdefault(env_index, cost)
        best_cost = state.best_costs[env_index] = min(state.best_costs.get(env_index, np.inf), cost)
        history = state.recent_costs.setdefault(env_index, deque(maxlen=2 * self.stall_steps))
        history.append(cost)
        if len(history) < history.maxlen or state.queued.get(env_index):
            return
        floor = min(0.0, best_cost, self._lowest_training_cost)
        if not is_stalled(list(history), first_cost, floor, self.stall_fraction):
            return
        recent_mean = float(np.mean(list(history)[len(history) // 2:]))
        states, _, _ = self.model.stored_transitions()
        planner = ModelRRTStar(self.model, self._cost, self.action_dim, states.min(axis=0), states.max(axis=0),
                               variance_bound=self.variance_bound, iterations=self.rrt_iterations, rng=state.rng)
        tree = planner.plan(obs)
        if len(tree.actions) and tree.arrival < recent_mean:
            path = tree.actions
            state.rrt_plans += 1
        elif self.rrt_explore and len(tree.frontier_actions):
            # Nothing the model knows is better than where the robot is stuck: go to the edge
            # of the known region, so the data there lets the next tree reach further.
            path = tree.frontier_actions
            state.rrt_explorations += 1
        else:
            path = np.zeros((0, self.action_dim))
        if len(path):
            state.queued[env_index] = list(path)
            state.last_tree = {"planner/rrt_path_length": len(path), "planner/rrt_rewires": planner.rewires}
        history.clear()

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions for one observation (obs_dim,) or a batch (n_envs, obs_dim).

        Uses `predict_state`, never learn()'s planner state or generator. Given the model, the
        actions depend only on the observations since the last call in which every env started
        an episode (the generator is reseeded then), so `deterministic` changes nothing.
        """
        obs = np.asarray(observation, dtype=np.float64)
        batched = obs.ndim == 2
        obs = obs if batched else obs[None]
        if obs.shape[1:] != (self.state_dim,):
            raise ValueError(f"observation has shape {obs.shape[1:]}; expected ({self.state_dim},)")
        if episode_start is not None and np.all(episode_start):
            self.predict_state.rng = self._predict_generator()
        with single_threaded():
            actions = [self._predict_one(single, index, episode_start) for index, single in enumerate(obs)]
        result = self._denormalise(np.array(actions)).astype(self.action_space.dtype)
        return (result if batched else result[0]), state

    def _predict_one(self, obs: np.ndarray, index: int, episode_start: np.ndarray | None) -> np.ndarray:
        """Planning-unit action for env `index`; a new episode forgets that env's plan."""
        state = self.predict_state
        if episode_start is not None and episode_start[index]:
            state.forget_episode(index)
        if self.is_exploring:
            return np.zeros(self.action_dim)
        previous = state.last_decisions.get(index)  # the (obs, action) this observation follows
        if self.use_rrt and previous is not None:  # the same global planning as in learn(), on the task cost
            self._maybe_plan_globally(state, obs, self._transition_cost(*previous, obs), index)
        return self._decide(state, obs, index)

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

    def _babble_action(self, state: PlannerState) -> np.ndarray:
        """One babbling action of learn(): uniform in +-exploration_scale (GPQ limits its change, see there)."""
        return self.rng.uniform(-self.exploration_scale, self.exploration_scale, self.action_dim)

    def _learn(self, total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar) -> "GPMPC":
        env_reset = reset_num_timesteps or self._last_obs is None  # as in _setup_learn, which resets the env then
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if env_reset:  # a new episode: what the planner remembers belongs to another one
            self.learn_state.forget_episode()
        callback.on_training_start(locals(), globals())
        obs = self._last_obs
        while self.num_timesteps < total_timesteps:
            state = np.asarray(obs[0], dtype=np.float64)
            if self.is_exploring:
                action = self._babble_action(self.learn_state)
            else:
                action = self._decide(self.learn_state, state)
            new_obs, rewards, dones, infos = self.env.step(self._denormalise(action)[None].astype(self.action_space.dtype))
            next_state = np.asarray(infos[0]["terminal_observation"] if dones[0] else new_obs[0], dtype=np.float64)
            self._learn_from(state, action, next_state)
            if self.use_rrt and not self.is_exploring:
                cost = self._transition_cost(state, action, next_state)  # not -reward: that is 0 in terminal reward modes
                self._lowest_training_cost = min(self._lowest_training_cost, cost)
                self._maybe_plan_globally(self.learn_state, next_state, cost)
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
        self._configure_model()
        decision, error = self.model.observe(state, action, next_state)
        for rule, count in ((decision.rule, 1), ("forget", decision.forgotten)):
            self.episode_rules[rule] += count
            self.total_rules[rule] += count
        self.prediction_errors.append(float(np.mean(error)))

    def _end_episode(self) -> None:
        self.learn_state.forget_episode()
        self._configure_model()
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
        """SB3 logger records (as OffPolicyAlgorithm.dump_logs, plus the model's and planner's): see LOG_KEYS."""
        time_elapsed = self._record_rollout_and_time()
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_len_mean", float(np.mean([info["l"] for info in self.ep_info_buffer])))
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        self.logger.record("time/fps", int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed))
        self.logger.record("gp/dataset_size", self.model.n_points)
        for rule in RULES:
            self.logger.record(f"gp/rule_{rule}", self.episode_rules[rule])
        if self.model.data is not None:
            self.logger.record("gp/input_dims", len(self.model.input_state_dims) + len(self.model.input_action_dims))
        if self.prediction_errors:
            self.logger.record("gp/prediction_error", float(np.mean(self.prediction_errors)))
        if self.learn_state.latencies:
            self.logger.record("time/decision_latency_ms", 1e3 * float(np.mean(self.learn_state.latencies)))
        self.logger.record("planner/rrt_plans", self.learn_state.rrt_plans)
        self.logger.record("planner/rrt_explorations", self.learn_state.rrt_explorations)
        for key, value in self.learn_state.last_tree.items():
            self.logger.record(key, value)
        self.logger.dump(step=self.num_timesteps)
        self.episode_rules = {rule: 0 for rule in RULES}
        self.prediction_errors = []
        self.learn_state.latencies.clear()

    # ---- persistence ---------------------------------------------------------------------------------
    def save(self, path: str, exclude: Any = None, include: Any = None, exact: bool = True) -> None:  # type: ignore[override]
        """Save the whole agent to `path` (.npz added if missing): arrays and a JSON header, no pickle.

        Saved: the hyperparameters' current values, the forward model, the babbling buffer, the
        counters, learn()'s and predict()'s planner states and generators, and the episode
        statistics. With `exact` (default) the model's factorisation is saved too, so the loaded
        model predicts bit for bit as this one: 16 n^2 bytes per modelled output for n points
        (24 MB at 500 points and 6 outputs); `exact=False` leaves it out (the loaded model is
        refactored and agrees to rounding, so a resumed run drifts from an unbroken one).
        Not saved: the env. As with SB3's load, `learn(..., reset_num_timesteps=False)` after
        `load` starts with `env.reset()`, so a run split at an episode end continues exactly as
        an unbroken run does; one split mid-episode starts a new episode. `exclude` and
        `include` are accepted for SB3 compatibility and ignored: everything listed is saved.
        """
        path = path if str(path).endswith(".npz") else f"{path}.npz"
        meta = {
            "format": self.save_format, "hyperparameters": self.hyperparameters, **self._statistics(),
            "state_dim": self.state_dim, "action_dim": self.action_dim,
            "action_low": self.action_low.tolist(), "action_high": self.action_high.tolist(), "total_rules": self.total_rules,
            "episode_rules": self.episode_rules, "prediction_errors": self.prediction_errors, "last_refit": self._last_refit,
            "lowest_training_cost": self._lowest_training_cost, "has_model": self.model.data is not None,
            "rng": self.rng.bit_generator.state, "predict_entropy": self._predict_entropy,
            "predict_rng": self.predict_state.rng.bit_generator.state,
            "learn_state": self.learn_state.to_json(), "predict_state": self.predict_state.to_json(),
        }
        arrays = {}
        if self.model.data is not None:
            arrays.update({f"model_{key}": np.asarray(value) for key, value in self.model.state_dict(include_factors=exact).items()})
        if self._babble:
            for name, column in zip(("states", "actions", "next_states"), zip(*self._babble)):
                arrays[f"babble_{name}"] = np.array(column)
        self._save_extra(meta, arrays)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        np.savez(path, meta=np.array(json.dumps(meta, default=_json_value)), **arrays)

    @classmethod
    def load(cls, path: str, env: gym.Env | Any = None, device: str = "auto", **kwargs: Any) -> "GPMPC":  # type: ignore[override]
        """Load a saved agent (no unpickling); `env` is needed to act (it provides task_cost).

        `kwargs` override saved hyperparameters. The env is seeded with the agent's seed, as SB3's
        load does; the agent's generators continue where they were saved, unless `seed=` is given:
        then everything random starts afresh from that seed.
        """
        path = path if str(path).endswith(".npz") else f"{path}.npz"
        try:
            with np.load(path, allow_pickle=False) as archive:
                meta = json.loads(str(archive["meta"]))
                arrays = {key: archive[key] for key in archive.files if key != "meta"}
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as error:
            raise ValueError(f"{path} is not a saved {cls.__name__} agent (or it is corrupt): {error}") from error
        formats = (cls.save_format, *cls.old_save_formats)
        if meta.get("format") not in formats:
            raise ValueError(f"{path} has format {meta.get('format')!r}; {cls.__name__} reads {formats}")
        if env is None:
            raise ValueError(f"{cls.__name__}.load needs env= (the agent acts through the env's task_cost)")
        reseed = "seed" in kwargs
        seed, verbose, overrides = cls._load_arguments(meta, kwargs)
        saved = dict(meta["hyperparameters"])
        if meta["format"] in OLD_SAVE_FORMATS:  # GPMPC's own old formats (a subclass has its own)
            saved.setdefault("disturbance_rate", 0.0)  # saved before the disturbance estimate existed: it ran without
        agent = cls(env, seed=seed, verbose=verbose, device=device, **{**saved, **overrides})
        if agent.state_dim != meta["state_dim"] or agent.action_dim != meta["action_dim"]:
            raise ValueError(f"{path} was saved for state/action dims {meta['state_dim']}/{meta['action_dim']}, "
                             f"the env has {agent.state_dim}/{agent.action_dim}")
        try:
            if meta["has_model"]:
                agent.model.load_state_dict({key[6:]: value for key, value in arrays.items() if key.startswith("model_")})
            agent._load_extra(meta, arrays)
        except (KeyError, ValueError, IndexError) as error:
            raise ValueError(f"{path}: the saved forward model or agent state is corrupt: {error}") from error
        agent.num_timesteps, agent._episode_num = meta["num_timesteps"], meta["episodes"]  # every format; the rest in _restore
        agent.total_rules = meta["total_rules"]
        if meta["format"] == cls.save_format or meta["format"] in RESTORED_OLD_FORMATS:
            agent._restore(meta, arrays, generators=not reseed)
        return agent

    def _save_extra(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Hook for subclasses: add their own state to a save's JSON header and arrays (GPMPC has none)."""

    def _load_extra(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Hook for subclasses: restore what `_save_extra` added (GPMPC has nothing to restore)."""

    def _restore(self, meta: dict[str, Any], arrays: dict[str, np.ndarray], generators: bool) -> None:
        """The rest of a current-format save: counters, buffers, planner states and (unless reseeded) generators."""
        self.episode_rules = dict(meta["episode_rules"])
        self.prediction_errors = list(meta["prediction_errors"])
        self._last_refit = int(meta["last_refit"])
        self._lowest_training_cost = float(meta["lowest_training_cost"])
        if "babble_states" in arrays:
            self._babble = list(zip(arrays["babble_states"], arrays["babble_actions"], arrays["babble_next_states"]))
        self._restore_statistics(meta)
        if generators:
            self.rng.bit_generator.state = meta["rng"]
            self._predict_entropy = meta["predict_entropy"]
        self.learn_state = PlannerState.from_json(meta["learn_state"], rng=self.rng)
        predict_rng = generator_from_state(meta["predict_rng"]) if generators else self._predict_generator()
        self.predict_state = PlannerState.from_json(meta["predict_state"], rng=predict_rng)
