"""GP-MPC: the SB3 surface, save/load without pickle, determinism, and that it learns."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor

import smc_envs  # noqa: F401
from smc_agents.gp_mpc import GPMPC

FAST = dict(horizon=3, n_candidates=2, optimizer_steps=3, use_rrt=False, max_points=200, fit_points=100, n_restarts=0,
            exploration_steps=40)


class ErrorTrace(BaseCallback):
    """Collects info['task_error'] at every training step."""

    def __init__(self) -> None:
        super().__init__()
        self.errors: list[float] = []

    def _on_step(self) -> bool:
        self.errors.append(float(self.locals["infos"][0]["task_error"]))
        return True


@pytest.fixture(scope="module")
def trained():
    """One babbling episode and 60 planned steps on a short ArmDynamics episode."""
    env = gym.make("SMC/ArmDynamics-v0", episode_steps=40, max_episode_steps=40)
    agent = GPMPC(env, seed=3, **FAST)
    agent.set_logger(configure(None, []))
    agent.learn(100)
    return agent, env


@pytest.fixture
def planning_globally(trained, monkeypatch):
    """The trained agent with RRT* on and a short stall window; every change is undone after the test, pass or fail."""
    agent, env = trained
    for name, value in (("use_rrt", True), ("stall_steps", 3), ("rrt_iterations", 40)):
        monkeypatch.setattr(agent, name, value)
    for name in ("learn_state", "predict_state", "_lowest_training_cost"):
        monkeypatch.setattr(agent, name, copy.deepcopy(getattr(agent, name)))
    return agent, env


def test_a_callback_that_stops_at_an_episode_end_still_closes_the_episode():
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

    env = gym.make("SMC/ArmDynamics-v0", episode_steps=40, max_episode_steps=40)
    agent = GPMPC(env, seed=3, **FAST)
    agent.set_logger(configure(None, []))
    agent.learn(10_000, callback=StopTrainingOnMaxEpisodes(1))
    assert (agent._episode_num, agent.num_timesteps) == (1, 40)
    assert agent.model.n_points == 40  # the babble was fitted at that episode end
    agent.learn(10_000, callback=StopTrainingOnMaxEpisodes(1), reset_num_timesteps=False)
    assert (agent._episode_num, agent.num_timesteps) == (2, 80)  # the next call ran one whole, fresh episode
    assert sum(agent.total_rules.values()) >= 40


def test_env_without_the_model_based_contract_is_refused():
    with pytest.raises(ValueError, match="task_cost"):
        GPMPC(gym.make("Pendulum-v1"))


def test_learn_builds_a_model_and_counts_its_decisions(trained):
    agent, _ = trained
    assert agent.num_timesteps == 100 and agent._episode_num == 2
    assert 0 < agent.model.n_points <= 200
    assert sum(agent.total_rules.values()) == 60 - 0  # every planned step went through the data manager
    assert list(agent.model.output_dims) == [0, 1, 2, 3, 4, 5]


def test_predict_and_evaluate_policy(trained):
    agent, env = trained
    obs, _ = env.reset(seed=0)
    action, state = agent.predict(obs, deterministic=True)
    assert action.shape == (3,) and state is None and env.action_space.contains(action)
    batch, _ = agent.predict(np.stack([obs, obs]), episode_start=np.array([True, True]))
    assert batch.shape == (2, 3)
    mean_return, _ = evaluate_policy(agent, Monitor(env), n_eval_episodes=1)
    assert np.isfinite(mean_return)


def test_save_load_round_trip_without_pickle(trained, tmp_path):
    agent, env = trained
    agent.save(tmp_path / "agent")
    with np.load(tmp_path / "agent.npz", allow_pickle=False) as archive:
        assert "meta" in archive.files
    loaded = GPMPC.load(tmp_path / "agent", env=env)
    obs, _ = env.reset(seed=4)
    for a, b in zip(agent.predict(obs, episode_start=np.array([True]))[0], loaded.predict(obs, episode_start=np.array([True]))[0]):
        assert a == pytest.approx(b, abs=1e-9)
    assert loaded.model.n_points == agent.model.n_points and loaded.total_rules == agent.total_rules
    agent.save(tmp_path / "small", exact=False)  # without the factorisation: refactored on load, equal to rounding
    assert (tmp_path / "small.npz").stat().st_size < 0.5 * (tmp_path / "agent.npz").stat().st_size
    refactored = GPMPC.load(tmp_path / "small", env=env)
    np.testing.assert_allclose(refactored.model.predict(obs, np.zeros(3))[0], agent.model.predict(obs, np.zeros(3))[0], atol=1e-9)


def test_corrupt_or_foreign_files_raise_clearly(tmp_path, trained):
    _, env = trained
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a saved GPMPC agent"):
        GPMPC.load(tmp_path / "junk", env=env)
    np.savez(tmp_path / "other.npz", meta=np.array('{"format": "something else"}'))
    with pytest.raises(ValueError, match="format"):
        GPMPC.load(tmp_path / "other", env=env)


def test_same_seed_same_decisions():
    def run():
        env = gym.make("SMC/ArmDynamics-v0", episode_steps=30, max_episode_steps=30)
        agent = GPMPC(env, seed=11, **FAST)
        agent.set_logger(configure(None, []))
        agent.learn(45)
        obs, _ = env.reset(seed=2)
        return agent.predict(obs, episode_start=np.array([True]))[0]
    np.testing.assert_array_equal(run(), run())


def run_episodes(policy, seeds):
    """Mean return and final task errors of `policy(obs, start)` on seeded ArmDynamics episodes."""
    env = gym.make("SMC/ArmDynamics-v0")
    returns, errors = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        total, start, done = 0.0, True, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs, start))
            total, start, done = total + reward, False, terminated or truncated
        returns.append(total)
        errors.append(info["task_error"])
    return float(np.mean(returns)), errors


def test_gp_mpc_learns_to_reach_better_than_holding_still(tmp_path):
    """Seeded: after 3 episodes (1 babbling, 2 planned) GP-MPC beats zero torque by a wide margin,
    and a payload at the hand makes the adapt rule fire far more than the nominal arm does."""
    env = gym.make("SMC/ArmDynamics-v0")
    agent = GPMPC(env, seed=0, use_rrt=False, max_points=300)
    agent.set_logger(configure(None, []))
    agent.learn(300)
    seeds = [1000, 1001]
    zero_return, _ = run_episodes(lambda obs, start: np.zeros(3), seeds)
    gp_return, gp_errors = run_episodes(lambda obs, start: agent.predict(obs, episode_start=np.array([start]))[0], seeds)
    assert zero_return < -30  # holding still leaves the arm hanging, far from the target
    assert gp_return > zero_return + 20
    assert max(gp_errors) < 0.1  # within 0.1 rad of the target at the end

    from smc_envs import PersistentResetOptions

    agent.save(tmp_path / "trained")
    adapted = {}
    for name, options in (("nominal", {}), ("payload", {"payload_mass": 0.5})):
        copy = GPMPC.load(tmp_path / "trained", env=PersistentResetOptions(gym.make("SMC/ArmDynamics-v0"), options))
        copy.set_logger(configure(None, []))
        before = copy.total_rules["adapt"]
        copy.learn(200)
        adapted[name] = copy.total_rules["adapt"] - before
    assert adapted["payload"] >= adapted["nominal"] + 5, adapted  # seeded: 8 against 1


def test_a_stall_triggers_an_rrt_star_plan_that_is_executed(planning_globally):
    agent, env = planning_globally
    obs, _ = env.reset(seed=9)
    before = agent.rrt_plans
    agent.learn_state.forget_episode()
    for _ in range(6):  # the cost has not improved for 2 x stall_steps steps
        agent._maybe_plan_globally(agent.learn_state, obs, 100.0)
    assert agent.rrt_plans == before + 1
    queued = list(agent.learn_state.queued[0])
    assert len(queued) >= 1 and all(np.all(np.abs(a) <= 1) for a in queued)
    action = agent._decide(agent.learn_state, obs)
    np.testing.assert_array_equal(action, queued[0])  # the plan is what gets executed


def stall(agent, obs, costs) -> None:
    """Feed the stall detector a fresh episode's costs, as learn() does after each step."""
    agent.learn_state.forget_episode()
    for cost in costs:
        agent._maybe_plan_globally(agent.learn_state, obs, cost)


def test_a_stall_with_nothing_cheaper_known_explores_the_edge_of_the_model(planning_globally, monkeypatch):
    agent, env = planning_globally
    obs, _ = env.reset(seed=9)
    plans, explorations = agent.rrt_plans, agent.rrt_explorations
    stall(agent, obs, [1e-9] * 6)  # stuck at a cost no state the model knows beats
    assert (agent.rrt_plans, agent.rrt_explorations) == (plans, explorations + 1)
    frontier = list(agent.learn_state.queued[0])
    assert len(frontier) >= 1 and all(np.all(np.abs(a) <= 1) for a in frontier)
    monkeypatch.setattr(agent, "rrt_explore", False)
    stall(agent, obs, [1e-9] * 6)
    assert not agent.learn_state.queued.get(0) and agent.rrt_explorations == explorations + 1  # exploitation only: nothing to do


def test_no_global_planning_once_the_cost_is_a_small_fraction_of_the_episodes_first(planning_globally):
    agent, env = planning_globally
    obs, _ = env.reset(seed=9)
    plans, explorations = agent.rrt_plans, agent.rrt_explorations
    stall(agent, obs, [100.0] + [1.0] * 6)  # holding still near the goal: not a stall
    assert (agent.rrt_plans, agent.rrt_explorations) == (plans, explorations) and not agent.learn_state.queued.get(0)
    stall(agent, obs, [100.0] + [30.0] * 6)  # stuck far from it
    assert agent.rrt_plans + agent.rrt_explorations == plans + explorations + 1


def test_rrt_star_exploring_the_edge_swings_up_a_weak_arm_the_local_planner_cannot():
    """Seeded, 2 episodes (1 babbling): a weak motor (35% torque) cannot lift the arm to 150
    degrees directly. The local planner stalls about 1.9 rad short; RRT* with edge
    exploration reaches the target in its first planned episode (benchmarks/gp_mpc_rrt.py
    measures this over seeds and episodes)."""
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

    from smc_envs import PersistentResetOptions

    best = {}
    for use_rrt in (False, True):
        env = PersistentResetOptions(gym.make("SMC/ArmDynamics-v0", episode_steps=200, max_episode_steps=200),
                                     {"motor_gain": 0.35, "target": [2.6, 0.0, 0.0]})
        agent = GPMPC(env, seed=0, use_rrt=use_rrt)
        agent.set_logger(configure(None, []))
        agent.learn(10**6, callback=StopTrainingOnMaxEpisodes(1))  # babbling
        trace = ErrorTrace()
        agent.learn(10**6, callback=[StopTrainingOnMaxEpisodes(1), trace], reset_num_timesteps=False)
        best[use_rrt] = min(trace.errors)
        if use_rrt:
            assert agent.rrt_explorations >= 1
    assert best[False] > 1.0 and best[True] < 0.05, best


def test_predict_plans_globally_when_stuck_and_a_new_episode_starts_afresh(planning_globally):
    """With use_rrt, predict() runs the same stall detection as learn(), on the task cost of
    the transitions it is shown; episode_start forgets the costs seen so far."""
    agent, env = planning_globally
    obs, _ = env.reset(seed=9)
    obs = obs.astype(np.float64)
    before = agent.predict_state.rrt_plans + agent.predict_state.rrt_explorations
    in_training = (agent.rrt_plans, agent.rrt_explorations)
    agent.predict(obs, episode_start=np.array([True]))
    for _ in range(2 * agent.stall_steps):  # the arm does not move: the cost stays where it is
        assert agent.predict_state.rrt_plans + agent.predict_state.rrt_explorations == before
        agent.predict(obs, episode_start=np.array([False]))
    assert agent.predict_state.rrt_plans + agent.predict_state.rrt_explorations == before + 1
    assert agent.predict_state.queued.get(0)  # the plan is queued for the next actions
    assert (agent.rrt_plans, agent.rrt_explorations) == in_training and not agent.learn_state.queued  # training's are apart
    agent.predict(obs, episode_start=np.array([True]))
    assert not agent.predict_state.recent_costs.get(0) and not agent.predict_state.queued.get(0)


# ---- evaluation does not change training ------------------------------------------------------------
SMALL = dict(horizon=3, n_candidates=3, optimizer_steps=3, max_points=100, fit_points=60, n_restarts=0,
             exploration_steps=20, refit_every=20, seed=5)
SMALL_RRT = dict(SMALL, use_rrt=True, stall_steps=2, rrt_iterations=15, stall_fraction=0.0)


def fixed_start_env(steps: int = 20) -> gym.Env:
    """ArmDynamics with the same start and target at every reset: resuming after load resets the env
    and continues exactly as an unbroken run (the env's own state is not part of a saved agent)."""
    from smc_envs import PersistentResetOptions

    return PersistentResetOptions(gym.make("SMC/ArmDynamics-v0", max_episode_steps=steps, reset_noise_scale=0.0),
                                  {"target": [0.6, -0.4, 0.3]})


class ActionTrace(BaseCallback):
    """Records every training action; optionally evaluates the agent on its own env every `every` steps."""

    def __init__(self, eval_env: gym.Env | None = None, every: int = 0) -> None:
        super().__init__()
        self.actions: list[np.ndarray] = []
        self.eval_env, self.every = eval_env, every
        self.evaluations = 0

    def _on_step(self) -> bool:
        self.actions.append(np.array(self.locals["action"]))
        if self.eval_env is not None and self.num_timesteps % self.every == 0:
            evaluate_policy(self.model, self.eval_env, n_eval_episodes=1)
            self.evaluations += 1
        return True


def model_arrays(agent: GPMPC) -> dict[str, np.ndarray]:
    return {key: np.asarray(value) for key, value in agent.model.state_dict(include_factors=True).items()}


def assert_same_training(a: GPMPC, trace_a: ActionTrace, b: GPMPC, trace_b: ActionTrace) -> None:
    """Bit-identical training: the actions taken, every model array, the generator and the counters."""
    assert len(trace_a.actions) == len(trace_b.actions)
    np.testing.assert_array_equal(np.array(trace_a.actions), np.array(trace_b.actions))
    arrays_a, arrays_b = model_arrays(a), model_arrays(b)
    assert arrays_a.keys() == arrays_b.keys()
    for key in arrays_a:
        np.testing.assert_array_equal(arrays_a[key], arrays_b[key], err_msg=key)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    assert (a.total_rules, a.rrt_plans, a.rrt_explorations, a._last_refit) == (b.total_rules, b.rrt_plans, b.rrt_explorations, b._last_refit)


@pytest.mark.parametrize("settings", [SMALL, SMALL_RRT], ids=["local", "rrt"])
def test_evaluating_in_the_middle_of_training_episodes_does_not_change_training(settings):
    """Every 7 steps (mid-episode: episodes are 20 steps) a whole evaluation episode runs on another env;
    the training run is bit-identical to one without evaluations."""
    runs = []
    for evaluate in (False, True):
        agent = GPMPC(fixed_start_env(), **settings)
        agent.set_logger(configure(None, []))
        trace = ActionTrace(Monitor(gym.make("SMC/ArmDynamics-v0", max_episode_steps=8)) if evaluate else None, every=7)
        agent.learn(80, callback=trace)
        runs.append((agent, trace))
    (plain, plain_trace), (evaluated, evaluated_trace) = runs
    assert evaluated_trace.evaluations == 11 and evaluated.predict_state.latencies  # evaluations planned
    if settings.get("use_rrt"):
        assert plain.rrt_plans + plain.rrt_explorations >= 1  # global planning took part in training
    assert_same_training(plain, plain_trace, evaluated, evaluated_trace)


def test_evaluation_is_reproducible_whatever_was_evaluated_before(trained, monkeypatch):
    """predict reseeds its own generator when every env starts an episode: an evaluation's actions depend on the
    model and the observations only."""
    agent, _ = trained
    monkeypatch.setattr(agent, "n_candidates", 4)  # random restarts: the generator matters

    def actions(seed: int) -> np.ndarray:
        env = gym.make("SMC/ArmDynamics-v0", max_episode_steps=5)
        obs, _ = env.reset(seed=seed)
        taken, start = [], True
        for _ in range(5):
            action, _ = agent.predict(obs, episode_start=np.array([start]))
            taken.append(action)
            obs, *_ = env.step(action)
            start = False
        return np.array(taken)

    first = actions(21)
    actions(22)
    np.testing.assert_array_equal(actions(21), first)


def test_decision_latencies_are_bounded_under_predict(trained, monkeypatch):
    import smc_agents.gp_mpc as gp_mpc

    monkeypatch.setattr(gp_mpc, "LATENCY_WINDOW", 5)
    agent, env = trained
    monkeypatch.setattr(agent, "predict_state", gp_mpc.PlannerState(rng=agent._predict_generator()))
    obs, _ = env.reset(seed=3)
    training = list(agent.learn_state.latencies)
    for _ in range(12):
        agent.predict(obs)
    assert len(agent.predict_state.latencies) == 5
    assert list(agent.learn_state.latencies) == training  # the training log's latencies are apart


# ---- the stall detector ------------------------------------------------------------------------------
def test_stall_detection_works_for_negative_costs():
    from smc_agents.gp_mpc import is_stalled

    # Positive costs (floor 0): as before.
    assert is_stalled([30.0] * 6, first_cost=100.0, floor=0.0, stall_fraction=0.2)
    assert not is_stalled([1.0] * 6, first_cost=100.0, floor=0.0, stall_fraction=0.2)  # near the goal
    assert not is_stalled([40.0] * 3 + [30.0] * 3, first_cost=100.0, floor=0.0, stall_fraction=0.2)  # improving
    # The same situations shifted by -110 (a bonus term makes the cost negative): the same answers.
    assert is_stalled([-80.0] * 6, first_cost=-10.0, floor=-110.0, stall_fraction=0.2)
    assert not is_stalled([-109.0] * 6, first_cost=-10.0, floor=-110.0, stall_fraction=0.2)
    assert not is_stalled([-70.0] * 3 + [-80.0] * 3, first_cost=-10.0, floor=-110.0, stall_fraction=0.2)
    # A negative cost that does not move is not "improving" (0.95 * a negative mean is above it).
    assert is_stalled([-5.0] * 6, first_cost=-5.0, floor=-10.0, stall_fraction=0.2)


def test_a_stall_at_a_negative_cost_triggers_global_planning(planning_globally):
    agent, env = planning_globally
    obs, _ = env.reset(seed=9)
    before = agent.rrt_plans + agent.rrt_explorations
    agent._lowest_training_cost = -10.0  # the task is known to reach -10
    stall(agent, obs, [-5.0] * 6)  # stuck half-way
    assert agent.rrt_plans + agent.rrt_explorations == before + 1
    stall(agent, obs, [-5.0] + [-9.9] * 6)  # holding still near the best known cost: not a stall
    assert agent.rrt_plans + agent.rrt_explorations == before + 1 and not agent.learn_state.queued.get(0)


def test_learn_feeds_the_stall_detector_the_task_cost_also_in_terminal_reward_mode():
    """With reward_mode="terminal" the reward is 0 until the last step; the detector sees the task cost."""
    env = gym.make("SMC/ArmDynamics-v0", reward_mode="terminal", max_episode_steps=30)
    agent = GPMPC(env, **dict(SMALL, use_rrt=True, stall_steps=20, exploration_steps=30))
    agent.set_logger(configure(None, []))
    costs = []

    class Costs(BaseCallback):
        def _on_step(self) -> bool:
            if self.model.model.n_points:
                scaled = torch.as_tensor(self.model._denormalise(self.locals["action"]))[None]
                transition = [torch.as_tensor(self.locals[name])[None] for name in ("state", "next_state")]
                costs.append(float(env.unwrapped.task_cost(transition[0], scaled, transition[1])[0]))
            return True

    agent.learn(45, callback=Costs())  # 30 babbling steps, then 15 planned ones (no stall: fewer than 40)
    assert len(costs) == 15 and min(costs) > 0
    np.testing.assert_allclose(list(agent.learn_state.recent_costs[0]), costs, rtol=1e-12)
    assert agent._lowest_training_cost == pytest.approx(min(costs), rel=1e-12)


# ---- save / load is a round trip -----------------------------------------------------------------------
@pytest.mark.parametrize("settings", [SMALL, SMALL_RRT], ids=["local", "rrt"])
def test_learn_save_load_learn_is_learning_without_the_break(settings, tmp_path):
    """N steps, save, load, M more steps (reset_num_timesteps=False, as SB3 users resume) is bit for bit
    N + M steps in one go: the split is at an episode end, after babbling and mid-way between refits, with an
    attribute changed after construction and an evaluation (predict state) in between."""
    settings = dict(settings, refit_every=30)  # fitted at step 20, refitted at 60 and 100: after the split at 40
    reference = GPMPC(fixed_start_env(), **settings)
    reference.set_logger(configure(None, []))
    reference.smoothness = 5.0
    whole = ActionTrace()
    reference.learn(100, callback=whole)

    first = GPMPC(fixed_start_env(), **settings)
    first.set_logger(configure(None, []))
    first.smoothness = 5.0
    head = ActionTrace()
    first.learn(40, callback=head)
    first.predict(fixed_start_env().reset()[0], episode_start=np.array([True]))
    first.save(tmp_path / "agent")
    resumed = GPMPC.load(tmp_path / "agent", env=fixed_start_env())
    assert resumed.smoothness == 5.0 and resumed.hyperparameters == first.hyperparameters
    assert resumed._last_refit == first._last_refit == 20 and resumed._episode_num == 2
    for name in ("plans", "last_actions", "last_decisions"):
        assert getattr(resumed.predict_state, name).keys() == getattr(first.predict_state, name).keys() == {0}
    assert resumed.predict_state.rng.bit_generator.state == first.predict_state.rng.bit_generator.state
    resumed.set_logger(configure(None, []))
    tail = ActionTrace()
    resumed.learn(60, callback=tail, reset_num_timesteps=False)
    assert resumed.num_timesteps == 100
    head.actions += tail.actions
    assert_same_training(reference, whole, resumed, head)
    assert len(resumed.ep_info_buffer) == 5


def test_a_planner_state_saved_before_last_decisions_existed_loads_it_from_last_transition_start():
    from smc_agents.gp_mpc import PlannerState

    saved = PlannerState(rng=np.random.default_rng(0)).to_json()
    del saved["last_decisions"]
    saved["last_transition_start"] = {"0": [[0.5, -0.5], [0.25]]}
    loaded = PlannerState.from_json(saved, np.random.default_rng(0))
    assert list(loaded.last_decisions) == [0]
    np.testing.assert_array_equal(loaded.last_decisions[0][0], [0.5, -0.5])
    np.testing.assert_array_equal(loaded.last_decisions[0][1], [0.25])


def test_save_load_keeps_the_babbling_buffer_and_generator(tmp_path):
    agent = GPMPC(fixed_start_env(), **dict(SMALL, exploration_steps=40))
    agent.set_logger(configure(None, []))
    agent.learn(20)  # one episode of babbling, not yet fitted: 40 steps are needed
    assert agent.is_exploring and len(agent._babble) == 20
    agent.save(tmp_path / "agent")
    loaded = GPMPC.load(tmp_path / "agent", env=fixed_start_env())
    assert loaded.is_exploring and len(loaded._babble) == 20
    for saved, restored in zip(agent._babble, loaded._babble):
        for a, b in zip(saved, restored):
            np.testing.assert_array_equal(a, b)
    assert loaded.rng.bit_generator.state == agent.rng.bit_generator.state


def test_load_with_an_explicit_seed_reseeds(trained, tmp_path):
    agent, env = trained
    agent.save(tmp_path / "agent")
    loaded = GPMPC.load(tmp_path / "agent", env=env, seed=123)
    assert loaded.seed == 123
    assert loaded.rng.bit_generator.state == np.random.default_rng(123).bit_generator.state
    assert loaded.model.n_points == agent.model.n_points and loaded.total_rules == agent.total_rules
    same = GPMPC.load(tmp_path / "agent", env=env)
    assert same.seed == agent.seed and same.rng.bit_generator.state == agent.rng.bit_generator.state


def test_an_agent_saved_in_the_previous_format_still_loads(trained, tmp_path):
    """Format 1 held the constructor's hyperparameters, the model (without factors) and the counters."""
    import json

    agent, env = trained
    meta = {"format": "smc_agents.GPMPC/1", "hyperparameters": agent.hyperparameters, "seed": agent.seed,
            "state_dim": agent.state_dim, "action_dim": agent.action_dim, "action_low": agent.action_low.tolist(),
            "action_high": agent.action_high.tolist(), "num_timesteps": agent.num_timesteps, "episodes": agent._episode_num,
            "total_rules": agent.total_rules, "has_model": True}
    arrays = {f"model_{key}": np.asarray(value) for key, value in agent.model.state_dict().items()}
    np.savez(tmp_path / "old.npz", meta=np.array(json.dumps(meta)), **arrays)
    loaded = GPMPC.load(tmp_path / "old", env=env)
    assert loaded.model.n_points == agent.model.n_points and loaded.num_timesteps == agent.num_timesteps
    obs, _ = env.reset(seed=4)
    np.testing.assert_allclose(loaded.model.predict(obs, np.zeros(3))[0], agent.model.predict(obs, np.zeros(3))[0], atol=1e-9)


def test_the_disturbance_estimate_tracks_a_constant_model_error_on_the_modelled_dimensions(trained):
    agent, env = trained
    state = copy.deepcopy(agent.predict_state)  # the agent's own planner states stay untouched
    obs, _ = env.reset(seed=11)
    action = np.full(agent.action_dim, 0.2)
    predicted = agent.model.step(torch.as_tensor(obs[None]), torch.as_tensor(action[None]), with_variance=False)[0].numpy()[0]
    modelled = np.zeros(agent.state_dim, dtype=bool)
    modelled[agent.model.output_dims] = True
    assert modelled.any() and not modelled.all()  # the target is carried over, not modelled
    offset = np.where(modelled, 0.01 * (-1.0) ** np.arange(agent.state_dim), 0.0)
    for _ in range(40):  # (1 - 0.3)^40: the first error is forgotten
        state.last_decisions[0] = (obs, action)
        agent._update_disturbance(state, predicted + offset + np.where(modelled, 0.0, 1.0), 0)
    np.testing.assert_allclose(state.disturbances[0], offset, atol=1e-5)  # 0.1% of the offset (run alone: within 1e-9; in CI's order 1.2e-7)
    state.forget_episode(0)
    assert 0 not in state.disturbances and 0 not in state.last_decisions  # a new episode starts without an estimate


def test_the_disturbance_estimate_removes_the_offset_the_babbled_model_leaves():
    """Seeded: after the 100 babbling steps alone, planning with the estimate (the default) ends 2 held-out episodes
    within 0.05 rad of the target; the same model without it (disturbance_rate=0) stops further away (measured: final
    errors 0.0016 and 0.0029 rad against 0.079 and 0.051)."""
    torch.set_num_threads(1)
    agent = GPMPC(gym.make("SMC/ArmDynamics-v0"), seed=0)
    agent.set_logger(configure(None, []))
    agent.learn(100)
    seeds = [1000, 1001]
    _, with_estimate = run_episodes(lambda obs, start: agent.predict(obs, episode_start=np.array([start]))[0], seeds)
    agent.disturbance_rate = 0.0
    _, without = run_episodes(lambda obs, start: agent.predict(obs, episode_start=np.array([start]))[0], seeds)
    assert max(with_estimate) < 0.05, with_estimate
    assert min(without) > 5 * max(with_estimate), (without, with_estimate)


def test_a_disturbance_rate_outside_zero_to_one_is_refused():
    with pytest.raises(ValueError, match=r"disturbance_rate=1\.5 is not accepted; accepted values: a number in \[0, 1\]"):
        GPMPC(gym.make("SMC/ArmDynamics-v0"), disturbance_rate=1.5)


def test_an_agent_saved_before_the_disturbance_estimate_loads_with_it_off(trained, tmp_path):
    """Format 2 agents ran without the estimate: they load with disturbance_rate 0 and their planner states."""
    import json

    agent, env = trained
    agent.save(tmp_path / "agent")
    with np.load(tmp_path / "agent.npz") as archive:
        arrays = {key: archive[key] for key in archive.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta["format"] = "smc_agents.GPMPC/2"
    del meta["hyperparameters"]["disturbance_rate"]
    for name in ("learn_state", "predict_state"):
        for key in ("disturbances", "last_decisions"):
            del meta[name][key]
    np.savez(tmp_path / "old.npz", meta=np.array(json.dumps(meta)), **arrays)
    loaded = GPMPC.load(tmp_path / "old", env=env)
    assert loaded.disturbance_rate == 0.0 and GPMPC.load(tmp_path / "agent", env=env).disturbance_rate == agent.disturbance_rate
    assert loaded.num_timesteps == agent.num_timesteps and loaded.rng.bit_generator.state == agent.rng.bit_generator.state


# ---- interfaces that do what they say ------------------------------------------------------------------
def test_the_documented_imports_work_and_import_smc_agents_stays_light():
    import subprocess
    import sys

    import smc_agents
    from smc_agents import GPMPC as Exported, ExactGP, GPForwardModel, IncrementalGPDataset, ModelRRTStar, optimise_actions  # noqa: F401

    assert Exported is GPMPC and isinstance(smc_agents.__version__, str) and smc_agents.__version__
    assert set(smc_agents.__all__) <= set(dir(smc_agents))
    code = "import sys, smc_agents; print(sorted({'torch', 'scipy', 'stable_baselines3'} & set(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


def test_the_agents_share_one_base_class_for_the_sb3_surface():
    from stable_baselines3.common.base_class import BaseAlgorithm

    from smc_agents import GPQ, DeepPredictivePolicy, EMGuidedRL, SMCAlgorithm

    assert issubclass(SMCAlgorithm, BaseAlgorithm)
    for agent in (GPMPC, GPQ, DeepPredictivePolicy, EMGuidedRL):
        assert issubclass(agent, SMCAlgorithm) and agent.hyperparameters is SMCAlgorithm.hyperparameters
        assert agent._get_torch_save_params is SMCAlgorithm._get_torch_save_params


def test_device_is_validated_and_means_the_cpu():
    env = gym.make("SMC/ArmDynamics-v0")
    for device in ("auto", "cpu"):
        assert GPMPC(env, device=device).device.type == "cpu"
    with pytest.raises(ValueError, match=r"device='cuda' is not accepted; accepted values: \('auto', 'cpu'\)"):
        GPMPC(env, device="cuda")


def test_a_bandit_env_is_refused_at_construction():
    with pytest.raises(ValueError, match=r"1-D Box action space.*bandit"):
        GPMPC(gym.make("SMC/ArmDynamicsBandit-v0"))


def test_log_lines_have_sb3s_time_keys_and_only_documented_keys():
    from stable_baselines3.common.logger import KVWriter, Logger

    from smc_agents.gp_mpc import LOG_KEYS

    class Capture(KVWriter):
        def __init__(self) -> None:
            self.lines: list[dict] = []

        def write(self, key_values, key_excluded, step=0) -> None:
            self.lines.append(dict(key_values))

    capture = Capture()
    agent = GPMPC(gym.make("SMC/ArmDynamics-v0", max_episode_steps=20), **SMALL)
    agent.set_logger(Logger(None, [capture]))
    agent.learn(40)
    assert len(capture.lines) == 2
    last = capture.lines[-1]
    assert last["time/total_timesteps"] == 40 and last["time/episodes"] == 2
    assert last["time/fps"] > 0 and last["time/time_elapsed"] >= 0
    assert set(last) <= set(LOG_KEYS), set(last) - set(LOG_KEYS)
    assert {"time/total_timesteps", "time/fps", "time/time_elapsed", "time/decision_latency_ms"} <= set(last)


def test_model_hyperparameters_changed_after_construction_take_effect():
    agent = GPMPC(gym.make("SMC/ArmDynamics-v0", max_episode_steps=20), **SMALL)
    agent.set_logger(configure(None, []))
    agent.learn(20)
    agent.adapt_threshold, agent.max_points = 99.0, 30
    agent.learn(10, reset_num_timesteps=False)
    assert agent.model.data.adapt_threshold == 99.0 and agent.model.n_points == 30
    agent.replace = "sometimes"
    with pytest.raises(ValueError, match="replace='sometimes' is not accepted"):
        agent.learn(1, reset_num_timesteps=False)
    with pytest.raises(ValueError, match="replace='sometimes' is not accepted"):
        GPMPC(gym.make("SMC/ArmDynamics-v0"), replace="sometimes")
