"""GP-Q (smc_agents.gp_q, smc_agents.q_function): the Q update, the action gradient, the SB3 surface."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_agents.gp.exact import ExactGP
from smc_agents.gp_q import GPQ, LOG_KEYS, _best_known
from smc_agents.q_function import GPQFunction, candidate_actions, goal_offsets, sigma_point_expectation

BALL = "SMC/BallBalance-v0"
SMALL = dict(exploration_steps=40, exploration_scale=0.3, max_points=150, q_max_points=120, q_fit_points=80, refit_sweeps=5,
             imagined_rollouts=1, imagined_horizon=3, fit_points=80, refit_every=40, n_restarts=0)


def ball_env(steps: int = 40) -> gym.Env:
    return gym.make(BALL, max_episode_steps=steps)


@pytest.fixture(scope="module")
def trained() -> GPQ:
    agent = GPQ(ball_env(), seed=3, **SMALL)
    agent.learn(120)
    assert agent.q_ready and agent.q.n_points > 0
    return agent


# ---- the maths --------------------------------------------------------------------------------------
def two_point_q(gamma: float = 0.5) -> GPQFunction:
    """A Q-function over (s, a), both 1-D, with two points and set hyperparameters."""
    q = GPQFunction(np.array([0]), 1, gamma, candidate_actions(1, 5), value_steps=0, max_points=10, variance_threshold=0.05,
                    adapt_threshold=5.0, noise_threshold=2.0, neighbour_correlation=0.6, replace="closest", adapt_max_remove=10)
    q.gp.set_hyperparameters(np.log([[0.7, 0.5]]), np.log([2.0]), np.log([0.1]))
    q.gp.set_data(np.array([[0.0, -0.5], [1.0, 0.5]]), np.array([[1.0], [3.0]]))
    return q


def test_the_q_update_matches_a_hand_computed_case():
    q = two_point_q(gamma=0.5)
    # By hand: y_mean = 2, alpha = (K + sn2 I)^-1 (y - 2) with K_12 = 2 exp(-(1/0.49 + 1/0.25) / 2).
    k12 = 2.0 * np.exp(-0.5 * (1.0 / 0.49 + 1.0 / 0.25))
    alpha = np.linalg.solve(np.array([[2.1, k12], [k12, 2.1]]), np.array([-1.0, 1.0]))
    m, v = 0.8, 0.09  # next state ~ N(0.8, 0.09)

    def expected_q(a: float) -> float:  # eq. 3.5 for the SE kernel, one point at a time
        width = 0.49 + v
        e_k = [2.0 * np.sqrt(0.49 / width) * np.exp(-0.5 * (m - s) ** 2 / width) * np.exp(-0.5 * (a - ai) ** 2 / 0.25)
               for s, ai in ((0.0, -0.5), (1.0, 0.5))]
        return 2.0 + float(alpha @ e_k)

    value = max(expected_q(a) for a in (-1.0, -0.5, 0.0, 0.5, 1.0))  # the candidate grid; value_steps=0
    reward = 0.3
    target = q.targets(np.array([reward]), np.array([[m]]), np.array([[v]]), reward_range=(-10.0, 10.0))
    assert target[0] == pytest.approx(reward + 0.5 * value, rel=1e-12)
    # The clip to the discounted reward range applies.
    clipped = q.targets(np.array([reward]), np.array([[m]]), np.array([[v]]), reward_range=(0.0, 0.5))
    assert clipped[0] == pytest.approx(min(reward + 0.5 * value, 1.0))


def test_the_expected_mean_under_an_uncertain_input_is_the_monte_carlo_mean():
    rng = np.random.default_rng(0)
    gp = ExactGP(3, 2).set_hyperparameters(np.log([[0.5, 0.8, 1.0], [1.2, 0.4, 0.6]]), np.log([1.0, 2.0]), np.log([0.01, 0.02]))
    gp.set_data(rng.normal(size=(30, 3)), rng.normal(size=(30, 2)))
    mean, var = np.array([0.2, -0.1, 0.4]), np.array([0.05, 0.2, 0.0])
    analytic, _ = gp.predict_mean_uncertain(mean[None], var[None])
    samples = mean + np.sqrt(var) * rng.standard_normal((200_000, 3))
    monte_carlo = gp.predict(samples)[0].mean(axis=0)
    np.testing.assert_allclose(analytic[0], monte_carlo, atol=5e-3)
    np.testing.assert_allclose(gp.predict_mean_uncertain(mean[None], np.zeros((1, 3)))[0], gp.predict(mean[None])[0], rtol=1e-10)
    with pytest.raises(ValueError, match="input_vars"):
        gp.predict_mean_uncertain(mean[None], -var[None])


def test_gradients_match_finite_differences():
    q = two_point_q()
    state, actions, h = np.array([0.4]), np.array([[-0.3], [0.2], [0.9]]), 1e-6
    value, grad = q.ucb(state, actions, omega=1.5)
    numeric = (q.ucb(state, actions + h, 1.5)[0] - q.ucb(state, actions - h, 1.5)[0]) / (2 * h)
    np.testing.assert_allclose(grad[:, 0], numeric, rtol=1e-5, atol=1e-8)
    means, variances = np.array([[0.3, 0.1], [0.9, -0.6]]), np.array([[0.05, 0.0], [0.2, 0.0]])
    _, dmean = q.gp.predict_mean_uncertain(means, variances)
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        numeric = (q.gp.predict_mean_uncertain(means + step, variances)[0] - q.gp.predict_mean_uncertain(means - step, variances)[0]) / (2 * h)
        np.testing.assert_allclose(dmean[:, 0, j], numeric[:, 0], rtol=1e-5, atol=1e-8)


def test_sigma_points_are_exact_for_a_quadratic_cost():
    def cost(obs, action, next_obs):
        return (next_obs**2).sum(-1) + 3.0 * next_obs[..., 0] + action[..., 0]

    means, variances = np.array([[0.5, -1.0, 2.0]]), np.array([[0.3, 0.0, 0.7]])
    expected = float((means**2).sum() + variances.sum() + 3.0 * 0.5 + 0.25)
    value = sigma_point_expectation(cost, np.zeros((1, 3)), np.array([[0.25]]), means, variances)
    assert value[0] == pytest.approx(expected, rel=1e-12)


def test_a_refresh_recomputes_stale_targets_and_keeps_the_factorisation():
    q = two_point_q(gamma=0.5)
    for i, (s, a) in enumerate(((0.0, -0.5), (1.0, 0.5))):
        q.records[i] = (np.array([s]), np.array([a]), np.array([s + 0.1]), np.array([0.01]), 0.2)
    q.data.ids = np.array([0, 1])
    factor = q.gp.cholesky.copy()
    change = q.refresh(1)
    assert change > 0.0
    np.testing.assert_array_equal(q.gp.cholesky, factor)
    expected = q.targets(np.array([0.2, 0.2]), np.array([[0.1], [1.1]]), np.array([[0.01], [0.01]]), (0.2, 0.2))
    np.testing.assert_allclose(q.gp.Y[:, 0], np.full(2, 0.2 / 0.5))  # the clip: every reward 0.2, so Q = 0.2 / (1 - gamma)
    assert expected[0] == pytest.approx(0.4)


def test_a_rebuild_on_new_inputs_keeps_the_learned_targets():
    """When the model's inputs grow, the Q-function is rebuilt on them; it starts from the targets learned so far
    (starting from the one-step rewards lost what had been learned and fitted the kernel to the reward)."""
    q = two_point_q()
    states, actions = np.array([[0.0, 0.3], [1.0, -0.2]]), np.array([[-0.5], [0.5]])
    backup = (states + 0.1, np.full_like(states, 0.01), np.array([0.2, 0.4]))
    q.reset(states, actions, backup, state_dims=np.array([0, 1]), targets=q.gp.Y[:, 0].copy())
    np.testing.assert_array_equal(q.state_dims, [0, 1])
    np.testing.assert_array_equal(q.gp.X, np.hstack((states, actions)))
    np.testing.assert_array_equal(q.gp.Y[:, 0], [1.0, 3.0])  # the learned targets, not the rewards
    q.reset(states, actions, backup)  # a first build: the expected rewards
    np.testing.assert_array_equal(q.gp.Y[:, 0], [0.2, 0.4])


# ---- the agent ----------------------------------------------------------------------------------------
def test_learn_builds_the_q_function_inside_the_bounds(trained):
    assert trained.q.n_points <= trained.q_max_points
    assert set(trained.q.records) == set(int(i) for i in trained.q.data.ids)
    assert sum(trained.q_total_rules.values()) > 0
    assert 7 in trained.q.state_dims and 7 in trained.goal_dims  # the set-point: read by the cost, not by the model
    obs, _ = trained.env.envs[0].reset(seed=5)
    action = trained.choose_action(obs)
    assert np.all(np.abs(action) <= 1.0)


def test_predict_and_evaluate_policy(trained):
    env = ball_env(20)
    mean_return, _ = evaluate_policy(trained, env, n_eval_episodes=1, deterministic=True)
    assert np.isfinite(mean_return)
    action, _ = trained.predict(env.reset(seed=1)[0], deterministic=True)
    assert action.shape == (1,) and env.action_space.contains(action)


def test_save_load_round_trip_without_pickle(trained, tmp_path):
    path = str(tmp_path / "gp_q")
    trained.save(path)
    with np.load(path + ".npz", allow_pickle=False) as archive:  # no object arrays anywhere
        assert all(archive[key].dtype != object for key in archive.files)
    loaded = GPQ.load(path, env=ball_env())
    for name in ("X", "Y", "alpha", "cholesky", "log_lengthscales"):
        np.testing.assert_array_equal(getattr(loaded.q.gp, name), getattr(trained.q.gp, name))
    assert loaded.hyperparameters == trained.hyperparameters
    assert loaded.q_total_rules == trained.q_total_rules
    np.testing.assert_array_equal(loaded.goal_dims, trained.goal_dims)
    obs = ball_env().reset(seed=7)[0]
    for _ in range(3):
        np.testing.assert_array_equal(loaded.choose_action(obs), trained.choose_action(obs))
        obs = obs + 0.01


def test_corrupt_or_foreign_files_and_bad_settings_raise_clearly(trained, tmp_path):
    path = tmp_path / "not_an_agent.npz"
    path.write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a saved GPQ agent"):
        GPQ.load(str(path), env=ball_env())
    from smc_agents.gp_mpc import GPMPC

    GPMPC(ball_env(), seed=0).save(str(tmp_path / "mpc"))
    with pytest.raises(ValueError, match="GPQ reads"):
        GPQ.load(str(tmp_path / "mpc"), env=ball_env())
    for bad, match in ((dict(gamma=1.0), "gamma"), (dict(imagined_horizon=0), "imagined_horizon"), (dict(omega=-1.0), "omega"),
                       (dict(action_candidates=1), "action_candidates"), (dict(replace="newest"), "replace")):
        with pytest.raises(ValueError, match=match):
            GPQ(ball_env(), **bad)


class EvaluateEvery(BaseCallback):
    """Records training actions; optionally runs predict() on another env every few steps."""

    def __init__(self, evaluate: bool) -> None:
        super().__init__()
        self.evaluate, self.actions = evaluate, []
        self.eval_env = ball_env(10)

    def _on_step(self) -> bool:
        self.actions.append(np.array(self.locals["action"]))
        if self.evaluate and self.num_timesteps % 25 == 0:
            evaluate_policy(self.model, self.eval_env, n_eval_episodes=1)
        return True


def test_evaluating_in_the_middle_of_training_does_not_change_training():
    runs = []
    for evaluate in (False, True):
        agent = GPQ(ball_env(), seed=11, **SMALL)
        trace = EvaluateEvery(evaluate)
        agent.learn(100, callback=trace)
        runs.append((agent, np.array(trace.actions)))
    (a, actions_a), (b, actions_b) = runs
    np.testing.assert_array_equal(actions_a, actions_b)
    np.testing.assert_array_equal(a.q.gp.Y, b.q.gp.Y)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state


def test_log_lines_are_documented_and_carry_the_q_settings():
    from stable_baselines3.common.logger import KVWriter, Logger

    class Capture(KVWriter):
        def __init__(self) -> None:
            self.records: list[dict] = []

        def write(self, key_values, key_excluded, step=0) -> None:
            self.records.append(dict(key_values))

    capture = Capture()
    agent = GPQ(ball_env(), seed=0, **SMALL)
    agent.set_logger(Logger(None, [capture]))
    agent.learn(100)
    keys = set().union(*capture.records)
    assert keys <= set(LOG_KEYS), sorted(keys - set(LOG_KEYS))
    last = capture.records[-1]
    assert last["q/gamma"] == agent.gamma and last["q/omega"] == agent.omega
    assert last["q/imagined_budget"] == agent.imagined_rollouts * agent.imagined_horizon
    assert 0 < last["q/dataset_size"] <= agent.q_max_points  # logged at the last episode end, before the last steps


def test_the_zoo_knows_gp_q_and_its_hyperparameters_are_constructor_arguments():
    from zoo.hyperparams import get_hyperparams, preprocess
    from zoo.registry import get

    spec = get("gp_q")
    accepted = set(spec.accepted_hyperparams())
    for env_id in ("SMC/ArmDynamics-v0", BALL):
        hyperparams, _ = get_hyperparams(spec.hyperparams_path(), env_id)
        assert set(preprocess(hyperparams).algo_kwargs) <= accepted


def test_same_seed_same_decisions():
    def run() -> np.ndarray:
        agent = GPQ(ball_env(), seed=5, **SMALL)
        trace = EvaluateEvery(False)
        agent.learn(80, callback=trace)
        return np.array(trace.actions)

    np.testing.assert_array_equal(run(), run())


def test_the_task_cost_is_taken_in_expectation_not_at_the_mean(trained):
    """With the predicted ball exactly at the set-point, E|ball - setpoint| > 0 = |E ball - setpoint|: the backup's
    expected reward is below the reward at the mean by the sigma points' spread."""
    states, actions, _ = trained.model.stored_transitions()
    states, actions = states[:5].copy(), actions[:5]
    means, _, _ = trained.backup(states, actions)
    states[:, 7] = means[:, 0]  # the set-point is carried over, so the next one sits on the predicted ball
    means, variances, rewards = trained.backup(states, actions)
    with torch.no_grad():
        at_mean = -trained._cost(torch.as_tensor(states), torch.as_tensor(actions), torch.as_tensor(means)).numpy()
    assert np.all(variances[:, 0] > 0.0) and np.all(variances[:, 7] == 0.0)
    k = int(np.sum(np.any(variances > 0.0, axis=0)))  # sigma points at +-sqrt(k + 1) sd, weight 1 / (2 (k + 1)) each
    np.testing.assert_allclose(at_mean - rewards, 2.0 * np.sqrt(variances[:, 0]) / np.sqrt(k + 1), rtol=1e-6)


# ---- learning the plank task (issue 10) ------------------------------------------------------------
def test_goal_offsets_pair_a_set_point_with_the_ball_from_the_cost_alone():
    env = ball_env()
    rng = np.random.default_rng(0)
    states = rng.uniform(-0.4, 0.4, (50, env.observation_space.shape[0]))
    actions = rng.uniform(-1.0, 1.0, (50, 1))
    cost = env.unwrapped.task_cost
    assert goal_offsets(cost, states, actions, np.array([7]), np.array([0, 1, 2])).tolist() == [[7, 0]]
    # A goal the cost reads alone (no opposite gradient anywhere) is no offset.
    assert goal_offsets(lambda s, a, n: (n[:, 7] ** 2), states, actions, np.array([7]), np.array([0, 1])).shape == (0, 2)


def test_offset_inputs_are_the_offset_and_its_variance_adds_up():
    q = GPQFunction(np.array([0, 1]), 1, 0.5, candidate_actions(1, 3), value_steps=0, offsets=np.array([[1, 0]]), max_points=10,
                    variance_threshold=0.05, adapt_threshold=5.0, noise_threshold=2.0, neighbour_correlation=0.6, replace="closest",
                    adapt_max_remove=10)
    states = np.array([[0.3, 0.1], [-0.2, 0.4]])
    np.testing.assert_allclose(q.inputs(states, np.zeros((2, 1))), [[0.3, 0.2, 0.0], [-0.2, -0.6, 0.0]])
    means, variances = q.features(states, np.array([[0.01, 0.0], [0.02, 0.03]]))
    np.testing.assert_allclose(variances, [[0.01, 0.01], [0.02, 0.05]])
    np.testing.assert_allclose(states, [[0.3, 0.1], [-0.2, 0.4]])  # the caller's arrays are not changed


def test_lookahead_acting_picks_the_best_one_step_backup(tmp_path):
    agent = GPQ(ball_env(), seed=3, lookahead_actions=5, goal_offsets=True, omega=0.0, **SMALL)
    agent.learn(120)
    assert agent.q.offsets.tolist() == [[7, 0]]
    obs = agent.model.stored_transitions()[0][-1]
    grid = candidate_actions(1, 5)
    means, variances, rewards = agent.backup(np.repeat(obs[None], 5, axis=0), grid)
    backups = rewards + agent.gamma * agent.q.values(means, variances)[0]
    _, _, ratios = agent.model.predict_distribution(np.repeat(obs[None], 5, axis=0), grid)
    known = ratios <= agent.variance_bound
    assert known.any()
    assert agent.choose_action(obs)[0] == grid[np.flatnonzero(known)[np.argmax(backups[known])], 0]
    agent.save(str(tmp_path / "look"))
    loaded = GPQ.load(str(tmp_path / "look"), env=ball_env())
    assert loaded.lookahead_actions == 5 and loaded.goal_offsets and loaded.q.offsets.tolist() == [[7, 0]]
    np.testing.assert_array_equal(loaded.choose_action(obs), agent.choose_action(obs))
    with pytest.raises(ValueError, match="lookahead_actions"):
        GPQ(ball_env(), lookahead_actions=1)

    # Held for 3 model steps, then the Q-function's value: the first step's backup, then the model's mean.
    def look(first, second, switch):
        means, variances, values = agent.backup(np.repeat(obs[None], len(first), axis=0), first)
        discount = agent.gamma
        for step in range(1, 3):
            actions = first if step < switch else second
            with torch.no_grad():
                s, a = torch.as_tensor(means), torch.as_tensor(actions)
                means = agent.model.step(s, a, with_variance=False)[0].numpy()
                values = values - discount * agent._cost(s, a, torch.as_tensor(means)).numpy()
            discount *= agent.gamma
        return values, discount, means

    agent.lookahead_steps = 3
    values, discount, means = look(grid, grid, 3)
    variances = np.zeros_like(means)
    values += discount * agent.q.values(means, variances)[0]
    assert agent.choose_action(obs)[0] == grid[np.flatnonzero(known)[np.argmax(values[known])], 0]
    agent.lookahead_value = False  # the ablation: the look's rewards alone
    no_value = values - discount * agent.q.values(means, variances)[0]
    assert agent.choose_action(obs)[0] == grid[np.flatnonzero(known)[np.argmax(no_value[known])], 0]
    agent.lookahead_value = True

    # A pair of grid actions per look: the first held for 1 step, the second for the other 2; the first of the best pair is taken.
    agent.lookahead_switch = 1
    first, second = np.repeat(grid, 5, axis=0), np.tile(grid, (5, 1))
    values, discount, means = look(first, second, 1)
    values += discount * agent.q.values(means, np.zeros_like(means))[0]
    pair_known = np.repeat(known, 5)
    assert agent.choose_action(obs)[0] == first[np.flatnonzero(pair_known)[np.argmax(values[pair_known])], 0]

    # With max_action_change the grid spans previous +- the change, and the look goes to its second action at that rate.
    agent.max_action_change = 0.3
    previous = np.array([0.2])
    reachable = np.linspace(-0.1, 0.5, 5)[:, None]
    first = np.repeat(reachable, 5, axis=0)
    targets = np.tile(grid, (5, 1))
    means, variances, values = agent.backup(np.repeat(obs[None], 25, axis=0), first)
    actions, discount = first, agent.gamma
    for step in range(1, 3):
        actions = np.clip(targets, actions - 0.3, actions + 0.3)  # step 1 on: toward the second action, 0.3 a step
        with torch.no_grad():
            s, a = torch.as_tensor(means), torch.as_tensor(actions)
            means = agent.model.step(s, a, with_variance=False)[0].numpy()
            values = values - discount * agent._cost(s, a, torch.as_tensor(means)).numpy()
        discount *= agent.gamma
    values += discount * agent.q.values(means, np.zeros_like(means))[0]
    _, _, ratios = agent.model.predict_distribution(np.repeat(obs[None], 5, axis=0), reachable)
    pair_known = np.repeat(ratios <= agent.variance_bound, 5)
    chosen = agent.choose_action(obs, previous)
    assert pair_known.any()
    assert chosen[0] == pytest.approx(first[np.flatnonzero(pair_known)[np.argmax(values[pair_known])], 0])
    assert -0.1 - 1e-12 <= chosen[0] <= 0.5 + 1e-12
    agent.lookahead_actions, agent.lookahead_steps = 11, 3  # a finer grid: without the limit it jumps by more than 0.1

    def action_changes(limit):  # acting by predict for one episode
        agent.max_action_change = limit
        env = gym.make(BALL, max_episode_steps=60)
        obs_env, _ = env.reset(seed=4)
        actions = [np.zeros(1)]  # the episode starts at rest
        for start in [True] + [False] * 59:
            action, _ = agent.predict(obs_env, episode_start=np.array([start]), deterministic=True)
            actions.append(action)
            obs_env, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        return np.abs(np.diff(np.array(actions), axis=0)).max()

    assert action_changes(None) > 0.1 >= action_changes(0.1) - 1e-6
    agent.lookahead_actions, agent.lookahead_steps = 5, 3
    agent.max_action_change = None
    with pytest.raises(ValueError, match="max_action_change"):
        GPQ(ball_env(), max_action_change=0.0)
    with pytest.raises(ValueError, match="lookahead_steps"):
        GPQ(ball_env(), lookahead_actions=5, lookahead_steps=0)
    with pytest.raises(ValueError, match="lookahead_switch"):
        GPQ(ball_env(), lookahead_actions=5, lookahead_steps=3, lookahead_switch=3)


def looks_at(agent: GPQ, obs: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each grid action held 3 steps from `obs` (the agent's look with 5 actions, no switch): its value, the plank
    angle's peak and trough along it, and whether the model knows its first step."""
    grid = candidate_actions(1, 5)
    means, _, values = agent.backup(np.repeat(obs[None], 5, axis=0), grid)
    angles, discount = [means[:, 2]], agent.gamma
    for _ in range(2):
        with torch.no_grad():
            s, a = torch.as_tensor(means), torch.as_tensor(grid)
            means = agent.model.step(s, a, with_variance=False)[0].numpy()
            values = values - discount * agent._cost(s, a, torch.as_tensor(means)).numpy()
        angles.append(means[:, 2])
        discount *= agent.gamma
    values += discount * agent.q.values(means, np.zeros_like(means))[0]
    _, _, ratios = agent.model.predict_distribution(np.repeat(obs[None], 5, axis=0), grid)
    return values, np.max(angles, axis=0), np.min(angles, axis=0), ratios <= agent.variance_bound


def test_state_limits_keep_the_looks_predicted_states_inside(trained):
    """With state_limits, the look of best value among those whose predicted states all stay inside the bounds is
    taken; when none stays inside, the known look that leaves them least."""
    agent = trained
    settings = (agent.lookahead_actions, agent.lookahead_steps, agent.lookahead_switch, agent.omega, agent.state_limits)
    agent.lookahead_actions, agent.lookahead_steps, agent.lookahead_switch, agent.omega = 5, 3, 0, 0.0
    grid = candidate_actions(1, 5)
    for obs in agent.model.stored_transitions()[0][::-1]:  # a state where another known look keeps to a bound the best one crosses
        values, peaks, troughs, known = looks_at(agent, obs)
        best = int(np.flatnonzero(known)[np.argmax(values[known])]) if known.any() else 0
        if (known & ((peaks < peaks[best] - 1e-6) | (troughs > troughs[best] + 1e-6))).any():
            break
    else:
        pytest.fail("no stored state has two known looks apart in the plank angle")
    try:
        assert agent.choose_action(obs)[0] == grid[best, 0]
        # A bound the free choice's look crosses and another known look keeps to: the next best of those is taken.
        below = known & (peaks < peaks[best] - 1e-6)
        if below.any():
            agent.state_limits, inside = [[2, -10.0, peaks[best] - 1e-6]], below
        else:
            agent.state_limits, inside = [[2, troughs[best] + 1e-6, 10.0]], known & (troughs > troughs[best] + 1e-6)
        assert inside.any()
        assert agent.choose_action(obs)[0] == grid[np.flatnonzero(inside)[np.argmax(values[inside])], 0]
        # Bounds above every look: the known look that comes closest (its largest excess, 5 minus its lowest angle, is least).
        agent.state_limits = [[2, 5.0, 6.0]]
        assert agent.choose_action(obs)[0] == grid[np.flatnonzero(known)[np.argmax(troughs[known])], 0]
    finally:
        agent.lookahead_actions, agent.lookahead_steps, agent.lookahead_switch, agent.omega, agent.state_limits = settings
    with pytest.raises(ValueError, match="state_limits"):
        GPQ(ball_env(), state_limits=[[2, 0.1, -0.1]])
    with pytest.raises(ValueError, match="state_limits"):
        GPQ(ball_env(), state_limits=[[9, -0.1, 0.1]])  # the observation has 9 dimensions


def test_state_limits_hold_when_the_model_knows_no_option():
    """With no option known, the one nearest the model's data is taken among those that leave the limits least, not
    the nearest overall (the fallback that let a passive-human run hit the plank's angle limit)."""
    options = np.array([[-1.0], [0.0], [1.0]])
    values, unknown = np.zeros(3), np.zeros(3, dtype=bool)
    ratios, excess = np.array([0.1, 0.5, 0.3]), np.array([0.2, 0.0, 0.0])
    assert _best_known(options, values, unknown, ratios, excess)[0] == 1.0
    assert _best_known(options, values, unknown, ratios, np.zeros(3))[0] == -1.0  # no limit crossed: the nearest
    assert _best_known(options, values, unknown, ratios, np.array([0.3, 0.2, 0.1]))[0] == 1.0  # all cross: the least


class ActionRecorder(BaseCallback):
    """The planning-unit actions learn() takes, and whether each was babbled."""

    def __init__(self) -> None:
        super().__init__()
        self.actions, self.babbled, self.interventions = [], [], 0

    def _on_step(self) -> bool:
        self.actions.append(np.array(self.locals["action"]))
        self.babbled.append(self.model.is_exploring)
        if self.locals["dones"][0]:
            self.interventions += int(self.locals["infos"][0]["safety_interventions"])
        return True


def test_babbling_keeps_to_max_action_change():
    """With max_action_change, babbling moves toward its uniform draws at most that far a step (from rest at an
    episode's start), so the plank's rate limiter never steps in while the agent babbles; without it, it jumps."""
    def babble(limit):
        agent = GPQ(ball_env(20), seed=0, max_action_change=limit, **{**SMALL, "exploration_steps": 80})
        recorder = ActionRecorder()
        agent.learn(80, callback=recorder)
        assert all(recorder.babbled)
        steps = np.array(recorder.actions)[:, 0].reshape(4, 20)  # four episodes of 20 babbling steps
        changes = np.abs(np.diff(np.hstack((np.zeros((4, 1)), steps)), axis=1))
        return changes.max(), np.abs(steps).max(), recorder.interventions

    change, amplitude, interventions = babble(0.1)
    assert change <= 0.1 + 1e-12 and amplitude <= 0.3 and interventions == 0
    change, amplitude, interventions = babble(None)
    assert change > 0.2 and amplitude <= 0.3 and interventions > 0  # the rate limiter had to step in


def episode_lengths(policy, seeds) -> list[int]:
    env = gym.make(BALL, human="passive")
    lengths = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        steps, done, start = 0, False, True
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs, start))
            steps, start, done = steps + 1, False, terminated or truncated
        lengths.append(steps)
    return lengths


def test_gp_q_keeps_the_ball_on_the_plank_longer_than_holding_still():
    """Seeded learning check: 600 steps (60 s at 10 Hz) with the zoo's BallBalance settings, then 2
    evaluation episodes with the passive human. The zero action loses the ball after 72 and 52 steps on
    these seeds; GP-Q must keep it on at least twice as long on average (measured: 300, 300; after
    300 steps 133, 265, and after 500 steps 139, 122: the test fails for an agent that learns less)."""
    from zoo.hyperparams import get_hyperparams, preprocess
    from zoo.registry import get

    torch.set_num_threads(1)
    hyperparams, _ = get_hyperparams(get("gp_q").hyperparams_path(), BALL)
    agent = GPQ(gym.make(BALL, human="passive"), seed=0, **preprocess(hyperparams).algo_kwargs)
    agent.learn(600)
    seeds = (500, 501)
    zero = episode_lengths(lambda obs, start: np.zeros(1), seeds)
    learned = episode_lengths(lambda obs, start: agent.predict(obs, episode_start=np.array([start]), deterministic=True)[0], seeds)
    assert np.mean(learned) >= 2.0 * np.mean(zero), (learned, zero)
