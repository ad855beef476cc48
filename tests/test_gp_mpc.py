"""GP-MPC: the SB3 surface, save/load without pickle, determinism, and that it learns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure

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
    mean_return, _ = evaluate_policy(agent, env, n_eval_episodes=1)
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


def test_a_stall_triggers_an_rrt_star_plan_that_is_executed(trained):
    agent, env = trained
    agent.use_rrt, agent.stall_steps, agent.rrt_iterations = True, 3, 40
    obs, _ = env.reset(seed=9)
    before = agent.rrt_plans
    agent._recent_costs.clear()
    for _ in range(6):  # the cost has not improved for 2 x stall_steps steps
        agent._maybe_plan_globally(obs, 100.0)
    assert agent.rrt_plans == before + 1
    queued = list(agent._queued[0])
    assert len(queued) >= 1 and all(np.all(np.abs(a) <= 1) for a in queued)
    action = agent._decide(obs)
    np.testing.assert_array_equal(action, queued[0])  # the plan is what gets executed
    agent.use_rrt = False


def stall(agent, obs, costs) -> None:
    """Feed the stall detector a fresh episode's costs, as learn() does after each step."""
    agent._recent_costs.clear()
    agent._first_costs.clear()
    agent._queued.clear()
    for cost in costs:
        agent._maybe_plan_globally(obs, cost)


def test_a_stall_with_nothing_cheaper_known_explores_the_edge_of_the_model(trained):
    agent, env = trained
    agent.use_rrt, agent.stall_steps, agent.rrt_iterations = True, 3, 40
    obs, _ = env.reset(seed=9)
    plans, explorations = agent.rrt_plans, agent.rrt_explorations
    stall(agent, obs, [1e-9] * 6)  # stuck at a cost no state the model knows beats
    assert (agent.rrt_plans, agent.rrt_explorations) == (plans, explorations + 1)
    frontier = list(agent._queued[0])
    assert len(frontier) >= 1 and all(np.all(np.abs(a) <= 1) for a in frontier)
    agent.rrt_explore = False
    stall(agent, obs, [1e-9] * 6)
    assert not agent._queued.get(0) and agent.rrt_explorations == explorations + 1  # exploitation only: nothing to do
    agent.use_rrt, agent.rrt_explore = False, True


def test_no_global_planning_once_the_cost_is_a_small_fraction_of_the_episodes_first(trained):
    agent, env = trained
    agent.use_rrt, agent.stall_steps, agent.rrt_iterations = True, 3, 40
    obs, _ = env.reset(seed=9)
    plans, explorations = agent.rrt_plans, agent.rrt_explorations
    stall(agent, obs, [100.0] + [1.0] * 6)  # holding still near the goal: not a stall
    assert (agent.rrt_plans, agent.rrt_explorations) == (plans, explorations) and not agent._queued.get(0)
    stall(agent, obs, [100.0] + [30.0] * 6)  # stuck far from it
    assert agent.rrt_plans + agent.rrt_explorations == plans + explorations + 1
    agent.use_rrt = False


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



def test_predict_plans_globally_when_stuck_and_a_new_episode_starts_afresh(trained):
    """With use_rrt, predict() runs the same stall detection as learn(), on the task cost of
    the transitions it is shown; episode_start forgets the costs seen so far."""
    agent, env = trained
    agent.use_rrt, agent.stall_steps, agent.rrt_iterations = True, 3, 40
    obs, _ = env.reset(seed=9)
    obs = obs.astype(np.float64)
    before = agent.rrt_plans + agent.rrt_explorations
    agent.predict(obs, episode_start=np.array([True]))
    for _ in range(2 * agent.stall_steps):  # the arm does not move: the cost stays where it is
        assert agent.rrt_plans + agent.rrt_explorations == before
        agent.predict(obs, episode_start=np.array([False]))
    assert agent.rrt_plans + agent.rrt_explorations == before + 1
    assert agent._queued.get(0)  # the plan is queued for the next actions
    agent.predict(obs, episode_start=np.array([True]))
    assert not agent._recent_costs.get(0) and not agent._queued.get(0)
    agent.use_rrt = False
