"""smc_agents.EMGuidedRL: the E-step and M-step losses by hand, the reward model's calibration, who sees what, resume, learning."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Normal, kl_divergence

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_agents.em_guided_rl import EMGuidedRL
from smc_agents.nets.heads import GaussianHead, diagonal_gaussian_kl
from smc_agents.nets.reward import CategoryClassifier, OrdinalClassifier, fit_classifier

TINY = dict(n_trajectories=60, n_labeled=40, vae_epochs=5, perception_epochs=2, vae_hidden=(32, 16), perception_channels=(8, 8, 4),
            num_points=4, e_steps=10, m_steps=3, reward_steps=20, batch_trials=5)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("em_data"))


def make_agent(data_dir: str, seed: int = 0, **kwargs) -> EMGuidedRL:
    env = gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative")
    return EMGuidedRL(env, data_dir=data_dir, seed=seed, **{**TINY, **kwargs})


def parameters(agent: EMGuidedRL) -> list[torch.Tensor]:
    modules = (agent.encoder, agent.policy_head, agent.variational_policy, agent.reward_model, agent.detection_decoder)
    return [p.detach().clone() for module in modules for p in module.parameters()]


def test_the_closed_form_kl_matches_hand_values_and_torch():
    # KL(N(1, 0.5^2) || N(0, 1)) = log(1 / 0.5) + (0.25 + 1) / 2 - 1/2
    kl = diagonal_gaussian_kl(torch.tensor([1.0]), torch.tensor([math.log(0.5)]), torch.tensor([0.0]), torch.tensor([0.0]))
    assert kl.item() == pytest.approx(math.log(2.0) + 0.625 - 0.5, abs=1e-6)
    # Two dimensions add: the second, KL(N(0, 2^2) || N(3, 1)) = -log 2 + (4 + 9) / 2 - 1/2.
    kl = diagonal_gaussian_kl(torch.tensor([1.0, 0.0]), torch.tensor([math.log(0.5), math.log(2.0)]), torch.tensor([0.0, 3.0]),
                              torch.zeros(2))
    assert kl.item() == pytest.approx(math.log(2.0) + 0.125 + (-math.log(2.0) + 6.5 - 0.5), abs=1e-5)
    generator = torch.Generator().manual_seed(0)
    mq, lq, mp, lp = (torch.randn(7, 5, generator=generator) for _ in range(4))
    expected = kl_divergence(Normal(mq, lq.exp()), Normal(mp, lp.exp())).sum(-1)
    torch.testing.assert_close(diagonal_gaussian_kl(mq, lq, mp, lp), expected)


def constant_reward_model(probabilities: list[float], in_features: int) -> CategoryClassifier:
    """A classifier that gives `probabilities` whatever its input (zero weights, log-probability biases)."""
    model = CategoryClassifier(in_features, len(probabilities), hidden=())
    with torch.no_grad():
        model.net[-1].weight.zero_()
        model.net[-1].bias.copy_(torch.log(torch.tensor(probabilities)))
    return model


def test_the_e_step_and_m_step_losses_match_hand_computed_values(data_dir):
    agent = make_agent(data_dir, kl_weight=0.5, target_category=2)
    em = agent.searcher
    # A reward model that ignores its input: p(r >= 2) = 0.3 + 0.4.
    constant = constant_reward_model([0.1, 0.2, 0.3, 0.4], em.reward_model.in_features)
    em.reward_model = constant
    # q at every state: N(1, 0.5^2) in each of the 5 latent dimensions (a zero-weight linear head with set biases).
    state_dim = em.variational.in_features
    em.variational = GaussianHead(state_dim, 5, hidden=(), log_std_init=math.log(0.5))
    with torch.no_grad():
        em.variational.out.bias.fill_(1.0)
    states = torch.randn(4, state_dim)
    policy_mean, policy_log_std = torch.zeros(4, 5), torch.zeros(4, 5)
    noise = torch.randn(16, 4, 5)
    loss, log_likelihood, kl = em.e_step_loss(states, policy_mean, policy_log_std, noise)
    kl_per_dim = math.log(2.0) + 0.625 - 0.5
    assert log_likelihood.item() == pytest.approx(math.log(0.7), abs=1e-6)
    assert kl.item() == pytest.approx(5 * kl_per_dim, abs=1e-5)
    assert loss.item() == pytest.approx(-math.log(0.7) + 0.5 * 5 * kl_per_dim, abs=1e-5)
    # M-step: pi_theta's head starts at N(0, 1) whatever the features, so KL(q || pi) is the same 5 * kl_per_dim.
    features = torch.randn(4, em.policy.in_features)
    variational_mean, variational_log_std = torch.ones(4, 5), torch.full((4, 5), math.log(0.5))
    assert em.m_step_loss(features, variational_mean, variational_log_std).item() == pytest.approx(5 * kl_per_dim, abs=1e-5)


@pytest.mark.parametrize("kind, hidden", [(OrdinalClassifier, ()), (CategoryClassifier, (32,))])
def test_the_reward_model_is_calibrated_on_a_synthetic_bandit(kind, hidden):
    """Three ordered outcomes with P(r >= 1) = sigmoid(s + 1), P(r >= 2) = sigmoid(s - 1), s = 2 alpha_0 - z - alpha_1^2:
    the fitted probabilities of r >= 1 and r >= 2 match the truth, and their calibration error is small."""
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(1)

    def draw(n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        inputs = torch.rand(n, 3, generator=generator) * 4 - 2
        score = 2 * inputs[:, 0] - inputs[:, 2] - inputs[:, 1] ** 2
        truth = torch.stack([torch.sigmoid(score + 1), torch.sigmoid(score - 1)], dim=1)  # P(r >= 1), P(r >= 2)
        uniform = torch.rand(n, 1, generator=generator)
        return inputs, (uniform < truth).sum(dim=1), truth

    inputs, labels, _ = draw(4000)
    model = kind(3, 3, hidden=hidden)
    fit_classifier(model, inputs, labels, torch.optim.Adam(model.parameters(), lr=0.01), steps=600)
    test_inputs, test_labels, truth = draw(4000)
    with torch.no_grad():
        probabilities = model.probabilities(test_inputs)
        torch.testing.assert_close(probabilities.sum(dim=1), torch.ones(len(test_inputs)))
        for category in (1, 2):
            predicted = model.log_prob_at_least(test_inputs, category).exp()
            torch.testing.assert_close(predicted, probabilities[:, category:].sum(dim=1), atol=1e-5, rtol=1e-4)
            assert (predicted - truth[:, category - 1]).abs().mean() < 0.05
            observed = (test_labels >= category).float()
            bins = torch.clamp((predicted * 10).long(), max=9)
            calibration_error = sum(((bins == b).sum() / len(bins)) * (predicted[bins == b].mean() - observed[bins == b].mean()).abs()
                                    for b in range(10) if (bins == b).any())
            assert calibration_error < 0.04


def test_the_variational_policy_never_sees_images_and_the_image_policy_never_sees_the_task_state(data_dir):
    agent = make_agent(data_dir)
    seen: dict[str, list[tuple[int, ...]]] = {"variational": [], "policy": [], "encoder": []}
    for name, head in (("variational", agent.variational_policy), ("policy", agent.policy_head)):  # what each head's first layer gets
        first = next(module for module in head.modules() if isinstance(module, torch.nn.Linear))
        first.register_forward_hook(lambda module, inputs, output, name=name: seen[name].append(tuple(inputs[0].shape)))
    agent.encoder.register_forward_hook(lambda module, inputs, output: seen["encoder"].append(tuple(inputs[0].shape)))
    agent.learn(10)
    state_dim, feature_dim = len(agent.object_index), 2 * agent.num_points
    assert state_dim == 2 and seen["variational"] and all(shape[-1] == state_dim and len(shape) <= 3 for shape in seen["variational"])
    assert seen["policy"] and all(shape[-1] == feature_dim and len(shape) == 2 for shape in seen["policy"])
    assert all(len(shape) == 4 and shape[-1] == 3 for shape in seen["encoder"])  # images only: (N, H, W, 3)
    for name in seen:
        seen[name].clear()
    observation, _ = gym.make("SMC/ThrowBandit-v0").reset(seed=5)
    agent.predict(observation, deterministic=True)
    agent.predict(observation)
    assert not seen["variational"] and len(seen["policy"]) == 2 and len(seen["encoder"]) == 2


def test_learn_predict_save_load_and_evaluation_leaves_training_alone(data_dir, tmp_path):
    torch.set_num_threads(1)
    straight = make_agent(data_dir)
    straight.learn(12)
    split = make_agent(data_dir)
    split.learn(6)
    observation, _ = gym.make("SMC/ThrowBandit-v0").reset(seed=3)
    for _ in range(3):  # evaluation in the middle of training
        trajectory, _ = split.predict(observation)
    assert trajectory.shape == (20, 7) and trajectory.dtype == np.float32 and np.abs(trajectory).max() <= 1.0
    split.learn(6, reset_num_timesteps=False)
    assert split.num_timesteps == straight.num_timesteps == 12 and straight.searcher.iterations == 2
    for a, b in zip(parameters(straight), parameters(split)):
        assert torch.equal(a, b)
    straight.save(str(tmp_path / "agent"))
    loaded = EMGuidedRL.load(str(tmp_path / "agent"), env=gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative"))
    assert loaded.hyperparameters == straight.hyperparameters and loaded.searcher.trials == 12
    np.testing.assert_array_equal(loaded.predict(observation, deterministic=True)[0], straight.predict(observation, deterministic=True)[0])
    np.testing.assert_array_equal(loaded.predict(observation)[0], straight.predict(observation)[0])
    for agent in (loaded, straight):  # the same next episodes for both (the env's state is not the agent's to save)
        agent.env.seed(123)
        agent.learn(7)
    for a, b in zip(parameters(straight), parameters(loaded)):
        assert torch.equal(a, b)


def test_a_run_from_a_saved_pretraining_is_the_run_that_pretrained_in_process(data_dir, tmp_path):
    """The M-steps go on training the detection decoder of the pretraining, so the file must keep it."""
    torch.set_num_threads(1)
    in_process = make_agent(data_dir).pretrain()
    in_process.save_pretrained(str(tmp_path / "pretrained.pt"))
    from_file = make_agent(data_dir, pretrained=str(tmp_path / "pretrained.pt"))
    for agent in (in_process, from_file):
        agent.learn(10)
    for a, b in zip(parameters(in_process), parameters(from_file)):
        assert torch.equal(a, b)


def test_without_auxiliary_losses_no_labeled_image_is_used(data_dir, tmp_path):
    pretrained = make_agent(data_dir).pretrain()
    pretrained.save_pretrained(str(tmp_path / "pretrained.pt"))
    fresh = make_agent(data_dir, det_weight=0.0, loc_weight=0.0)
    initial = [p.detach().clone() for p in fresh.encoder.parameters()]
    ablation = make_agent(data_dir, det_weight=0.0, loc_weight=0.0, pretrained=str(tmp_path / "pretrained.pt"))
    assert not ablation.uses_labeled_images and ablation.labeled is None
    for a, b in zip(initial, ablation.encoder.parameters()):  # the pretrained perception is not taken: the random start is kept
        assert torch.equal(a, b)
    for a, b in zip(pretrained.vae.parameters(), ablation.vae.parameters()):  # the VAE is
        assert torch.equal(a, b)
    ablation.learn(5)
    assert ablation.labeled is None and ablation._last_search_stats["m_detection"] == 0.0
    assert any(not torch.equal(a, b) for a, b in zip(initial, ablation.encoder.parameters()))  # the trials train the perception


def test_the_state_quadratic_reward_model_bends_its_best_action_with_the_state():
    """Two outcomes, P(r = 1) = sigmoid(2 - 4 (alpha - z^2)^2): the best alpha is z^2. With state_degree=2 the fitted
    score's best alpha follows z^2; the plain quadratic score's best alpha is linear in z and misses it."""
    generator = torch.Generator().manual_seed(2)
    inputs = torch.rand(1000, 2, generator=generator) * torch.tensor([3.0, 2.0]) - torch.tensor([0.5, 1.0])  # alpha, z
    truth = torch.sigmoid(2 - 4 * (inputs[:, 0] - inputs[:, 1] ** 2) ** 2)
    labels = (torch.rand(1000, generator=generator) < truth).long()
    grid = torch.linspace(-0.5, 2.5, 301)
    errors = {}
    for degree in (1, 2):
        torch.manual_seed(0)
        model = OrdinalClassifier(2, 2, state_features=1, state_degree=degree)
        fit_classifier(model, inputs, labels, torch.optim.Adam(model.parameters(), lr=0.05), steps=300)
        with torch.no_grad():
            best = [float(grid[model.score(torch.stack([grid, torch.full_like(grid, z)], dim=1)).argmax()]) for z in (-0.9, 0.0, 0.9)]
        errors[degree] = max(abs(b - z**2) for b, z in zip(best, (-0.9, 0.0, 0.9)))
    assert errors[2] < 0.15 < 0.4 < errors[1]
    with pytest.raises(ValueError, match="state_degree"):
        OrdinalClassifier(3, 4, state_degree=3)
    with pytest.raises(ValueError, match="state_features"):
        OrdinalClassifier(3, 4, state_features=0, state_degree=2)


def test_bad_arguments_are_refused(data_dir):
    env = gym.make("SMC/ThrowBandit-v0")
    with pytest.raises(ValueError, match="outcome="):
        EMGuidedRL(env, outcome="stars")
    with pytest.raises(ValueError, match="reward_kind="):
        EMGuidedRL(env, reward_kind="forest")
    with pytest.raises(ValueError, match="target_category"):
        EMGuidedRL(env, target_category=4)
    with pytest.raises(ValueError, match="kl_weight"):
        EMGuidedRL(env, kl_weight=-1.0)
    with pytest.raises(ValueError, match="reward_state_degree"):
        EMGuidedRL(env, reward_state_degree=2, reward_kind="softmax")
    with pytest.raises(ValueError, match="state_parts"):
        EMGuidedRL(env, state_parts=("bins",))
    with pytest.raises(TypeError, match="search"):
        EMGuidedRL(env, search="rwr")
    with pytest.raises(ValueError, match="perception='image'"):
        EMGuidedRL(gym.make("SMC/ThrowBandit-v0", obs_mode="state"))
    # A terminal (not categorical) reward is refused, with the way out named.
    with pytest.raises(ValueError, match="reward_mode='qualitative'"):
        EMGuidedRL(gym.make("SMC/ThrowBandit-v0", reward_mode="terminal"), data_dir=data_dir, seed=0, **TINY).learn(1)


def test_em_guided_rl_learns_to_throw_from_pixels(data_dir):
    """Seeded: 60 trials from pixels raise the mean category of 40 held-out throws by at least 0.6 (measured: 0.90 -> 2.00;
    2.43 after 100 trials).

    A small pretraining (300 expert throws, 300 labeled images, a small encoder) and M-step batches of 16 keep it within
    CI's budget (about 75 s on one core, 40 s of it making the data set).
    """
    torch.set_num_threads(1)
    env = gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative")
    agent = EMGuidedRL(env, n_trajectories=300, n_labeled=300, vae_epochs=60, vae_hidden=(128, 64), perception_channels=(16, 16, 8),
                       perception_epochs=5, num_points=4, m_batch_size=16, data_dir=data_dir, seed=0).pretrain()
    evaluation = gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative")

    def mean_category() -> float:
        rewards = []
        for seed in range(5000, 5040):  # targets the trials never saw
            observation, _ = evaluation.reset(seed=seed)
            rewards.append(evaluation.step(agent.predict(observation, deterministic=True)[0])[1])
        return float(np.mean(rewards))

    before = mean_category()
    agent.learn(60)
    assert mean_category() >= before + 0.6
