"""BanditPolicySearch, RewardWeightedRegression and ContextualREPS: bandits with known optima (one context, two contexts), determinism, batching, resuming."""

from __future__ import annotations

import io
import math

import pytest
import torch

from smc_agents.nets import GaussianHead, PolynomialGaussianHead, UnconditionalGaussian
from smc_agents.policy_search import (MODEL_STATS, REPS_BASELINES, REPS_STATS, RWR_STATS, STATS, BanditPolicySearch, ContextualREPS,
                                      RewardModelSearch, RewardWeightedRegression)

OPTIMA = torch.tensor([[0.8, -0.5, 0.3, 0.6, -0.4], [-0.6, 0.4, -0.7, -0.2, 0.5]])  # latent dim 5, inside the VAE prior


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def qualitative_reward(latents: torch.Tensor, optima: torch.Tensor, scale: float = 2.0) -> torch.Tensor:
    """3 exp(-|a - a*|^2 / scale) quantised into the categories 0..3 (3 within 0.76 of a*, 0 beyond 1.67)."""
    return (4.0 * torch.exp(-((latents - optima) ** 2).sum(-1) / scale)).floor().clamp(max=3.0)


def mean_reward(mean: torch.Tensor, std: torch.Tensor, optimum: torch.Tensor, n: int = 2000) -> float:
    """Expected reward of the Gaussian policy (mean, std), by Monte Carlo on a fixed generator."""
    noise = torch.randn(n, mean.shape[-1], generator=torch.Generator().manual_seed(123))
    return float(qualitative_reward(mean + std * noise, optimum).mean())


def run_unconditional(trials: int, seed: int) -> tuple[UnconditionalGaussian, BanditPolicySearch, list[dict]]:
    torch.manual_seed(seed)
    policy = UnconditionalGaussian(5)
    search = BanditPolicySearch(policy, seed=seed)
    features, stats = torch.zeros(search.batch_trials, 0), []
    for _ in range(trials // search.batch_trials):
        latents, log_probs = search.sample(features)
        stats.append(search.update(features, latents, log_probs, qualitative_reward(latents, OPTIMA[0])))
    return policy, search, stats


@pytest.mark.parametrize("seed", [0, 1])
def test_finds_the_optimum_of_a_qualitative_bandit_in_300_trials(seed):
    policy, search, stats = run_unconditional(300, seed)
    mean, std = policy.mean.detach(), policy.log_std.exp().detach()
    initial = mean_reward(torch.zeros(5), torch.ones(5), OPTIMA[0])  # the prior N(0, I): about 0.18
    assert float((mean - OPTIMA[0]).norm()) < 0.5  # the top category is 0.76 wide
    assert mean_reward(mean, std, OPTIMA[0]) > initial + 2.0
    assert set(stats[-1]) == set(STATS) and stats[-1]["trials"] == 300 and stats[-1]["updates"] == 30
    assert stats[-1]["std_mean"] < 0.6  # it narrowed its search


@pytest.mark.parametrize("hidden, trials", [((), 300), ((32,), 400)])
def test_contextual_bandit_learns_both_optima(hidden, trials):
    torch.manual_seed(0)
    policy = GaussianHead(2, 5, hidden=hidden)
    search = BanditPolicySearch(policy, seed=0)
    contexts = torch.Generator().manual_seed(1)
    for _ in range(trials // search.batch_trials):
        context = torch.randint(0, 2, (search.batch_trials,), generator=contexts)
        features = 2.0 * torch.nn.functional.one_hot(context, 2).float() - 1.0
        latents, log_probs = search.sample(features)
        search.update(features, latents, log_probs, qualitative_reward(latents, OPTIMA[context]))
    means = search.act(torch.tensor([[1.0, -1.0], [-1.0, 1.0]]))
    assert (means - OPTIMA).norm(dim=-1).max() < 0.6, means
    assert qualitative_reward(means, OPTIMA).tolist() == [3.0, 3.0]


def test_deterministic_given_the_seed():
    a, _, stats_a = run_unconditional(60, 3)
    b, _, stats_b = run_unconditional(60, 3)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.log_std, b.log_std) and stats_a == stats_b
    torch.manual_seed(3)
    c = BanditPolicySearch(UnconditionalGaussian(5), seed=4)
    assert not torch.equal(c.sample(torch.zeros(3, 0))[0], BanditPolicySearch(UnconditionalGaussian(5), seed=3).sample(torch.zeros(3, 0))[0])


def test_equal_rewards_teach_nothing_without_entropy():
    torch.manual_seed(0)
    policy = UnconditionalGaussian(5)
    search = BanditPolicySearch(policy, seed=0)
    latents, log_probs = search.sample(torch.zeros(10, 0))
    stats = search.update(torch.zeros(10, 0), latents, log_probs, torch.full((10,), 2.0))
    assert torch.equal(policy.mean.detach(), torch.zeros(5)) and torch.equal(policy.log_std.detach(), torch.zeros(5))
    assert stats["approx_kl"] == 0.0 and stats["baseline"] == 2.0


def test_running_baseline():
    search = BanditPolicySearch(UnconditionalGaussian(2), baseline="running", baseline_decay=0.5, normalise_advantages=False)
    advantages, base = search.advantages(torch.tensor([1.0, 3.0]))
    assert base == 2.0 and advantages.tolist() == [-1.0, 1.0]  # the first batch is its own baseline
    advantages, base = search.advantages(torch.tensor([0.0, 0.0]))
    assert base == 2.0 and advantages.tolist() == [-2.0, -2.0] and search.running_baseline == 1.0
    with pytest.raises(ValueError, match="baseline must be one of"):
        BanditPolicySearch(UnconditionalGaussian(2), baseline="learned")


def test_observe_batches_trials_and_a_saved_search_resumes_exactly():
    def make() -> BanditPolicySearch:
        torch.manual_seed(0)
        return BanditPolicySearch(GaussianHead(2, 5, hidden=()), batch_trials=4, seed=5)

    def trial(search: BanditPolicySearch, step: int):
        features = torch.tensor([[1.0, float(step % 3)]])
        latents, log_probs = search.sample(features)
        return search.observe(features, latents, log_probs, qualitative_reward(latents, OPTIMA[0], scale=8.0))

    straight = make()
    results = [trial(straight, step) for step in range(10)]
    assert [r is not None for r in results] == [False, False, False, True] * 2 + [False, False]
    assert straight.updates == 2 and straight.trials == 8

    first = make()
    for step in range(6):
        trial(first, step)
    buffer = io.BytesIO()
    torch.save(first.state_dict(), buffer)
    buffer.seek(0)
    resumed = make()
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    for step in range(6, 10):
        trial(resumed, step)
    assert resumed.updates == 2 and len(resumed._pending) == 2
    for p, q in zip(straight.policy.parameters(), resumed.policy.parameters()):
        assert torch.equal(p, q)
    assert torch.equal(straight.generator.get_state(), resumed.generator.get_state())


class PlainNormal(torch.nn.Module):
    """A policy returning a (N, D)-batched Normal (not Independent), or a MultivariateNormal: other policy modules work too."""

    def __init__(self, multivariate: bool = False) -> None:
        super().__init__()
        self.mean, self.multivariate = torch.nn.Parameter(torch.zeros(3)), multivariate

    def forward(self, features: torch.Tensor) -> torch.distributions.Distribution:
        mean = self.mean.expand(features.shape[0], -1)
        if self.multivariate:
            return torch.distributions.MultivariateNormal(mean, scale_tril=torch.eye(3).expand(features.shape[0], 3, 3))
        return torch.distributions.Normal(mean, torch.ones_like(mean))


@pytest.mark.parametrize("multivariate", [False, True])
def test_any_policy_module_returning_a_distribution(multivariate):
    def run() -> tuple[torch.Tensor, torch.Tensor]:
        search = BanditPolicySearch(PlainNormal(multivariate), seed=0)
        for _ in range(10):
            latents, log_probs = search.sample(torch.zeros(10, 0))
            assert latents.shape == (10, 3) and log_probs.shape == (10,)
            search.update(torch.zeros(10, 0), latents, log_probs, latents[:, 0])  # reward: the first coordinate
        return latents, search.policy.mean.detach()

    (latents, mean), (again, mean_again) = run(), run()
    assert torch.equal(latents, again) and torch.equal(mean, mean_again)
    assert mean[0] > 0.5 and mean[1:].abs().max() < 0.5 * mean[0]


# ---- RewardWeightedRegression: the default of the deep predictive policy ------------------------

def run_rwr(trials: int, seed: int, degree: int = 1, search_class: type = RewardWeightedRegression,
            **search_arguments) -> tuple[PolynomialGaussianHead, RewardWeightedRegression, list[dict]]:
    """A contextual bandit with two contexts (features +-1), each its own optimum; trials in batches of the search's size."""
    policy = PolynomialGaussianHead(2, 5, degree=degree)
    search = search_class(policy, decay_trials=trials, seed=seed, **search_arguments)
    contexts, stats = torch.Generator().manual_seed(seed + 1), []
    for _ in range(trials // search.batch_trials):
        context = torch.randint(0, 2, (search.batch_trials,), generator=contexts)
        features = 2.0 * torch.nn.functional.one_hot(context, 2).float() - 1.0
        latents, log_probs = search.sample(features)
        result = search.observe(features, latents, log_probs, qualitative_reward(latents, OPTIMA[context]))
        stats.append(result)
    return policy, search, stats


def test_rwr_learns_both_optima_of_a_contextual_bandit():
    policy, search, stats = run_rwr(200, 0)
    means = search.act(torch.tensor([[1.0, -1.0], [-1.0, 1.0]]))
    initial = mean_reward(torch.zeros(5), torch.ones(5), OPTIMA[0])
    assert (means - OPTIMA).norm(dim=-1).max() < 0.7, means  # the top category is 0.76 wide
    assert qualitative_reward(means, OPTIMA).tolist() == [3.0, 3.0]
    assert mean_reward(means[0], policy.log_std.exp(), OPTIMA[0]) > initial + 2.0
    assert set(stats[-1]) == set(RWR_STATS) and stats[-1]["trials"] == 200 and stats[-1]["updates"] == 20
    assert stats[-1]["std_mean"] == pytest.approx(0.1)  # the schedule's end
    assert all(stat is not None for stat in stats)


def test_rwr_fits_an_optimum_quadratic_in_a_continuous_context():
    def optimum(context: torch.Tensor) -> torch.Tensor:
        return OPTIMA[0] * context[:, None] + OPTIMA[1] * context[:, None] ** 2

    policy = PolynomialGaussianHead(1, 5, degree=2)
    search = RewardWeightedRegression(policy, decay_trials=300, seed=0)
    contexts = torch.Generator().manual_seed(1)
    for _ in range(30):
        context = 2.0 * torch.rand(search.batch_trials, generator=contexts) - 1.0
        latents, log_probs = search.sample(context[:, None])
        search.observe(context[:, None], latents, log_probs, qualitative_reward(latents, optimum(context)))
    grid = torch.linspace(-1.0, 1.0, 9)
    prior = float(qualitative_reward(torch.randn(2000, 5, generator=torch.Generator().manual_seed(2)), optimum(torch.zeros(2000))).mean())
    assert float(qualitative_reward(search.act(grid[:, None]), optimum(grid)).mean()) >= max(2.5, prior + 2.0)


def test_rwr_schedule_weights_and_validation():
    policy = PolynomialGaussianHead(1, 2, degree=1)
    search = RewardWeightedRegression(policy, batch_trials=2, beta=4.0, std_start=1.0, std_end=0.25, decay_trials=4)
    assert [search.std_at(t) for t in (0, 2, 4, 8)] == pytest.approx([1.0, 0.5, 0.25, 0.25])
    # Two trials at one context: the top category's latent dominates the fit (weight 1 against e^-4).
    features = torch.zeros(2, 1)
    stats = search.observe(features, torch.tensor([[1.0, 1.0], [-1.0, -1.0]]), None, torch.tensor([3.0, 2.0]))
    mean = search.act(torch.zeros(1, 1))[0]
    assert torch.allclose(mean, torch.full((2,), (1 - math.exp(-4)) / (1 + math.exp(-4) + 0.1)), atol=1e-5)
    assert stats["best_reward"] == 3.0 and stats["effective_trials"] == pytest.approx(1.0, abs=0.05)
    assert float(policy.log_std.exp()[0]) == pytest.approx(0.5)
    assert not any(p.requires_grad for p in policy.parameters())
    with pytest.raises(ValueError, match="PolynomialGaussianHead"):
        RewardWeightedRegression(GaussianHead(1, 2))
    with pytest.raises(ValueError, match="ridge > 0"):
        RewardWeightedRegression(PolynomialGaussianHead(1, 2), ridge=0.0)
    with pytest.raises(ValueError, match="degree must be one of"):
        PolynomialGaussianHead(1, 2, degree=3)


def test_the_progress_schedule_narrows_the_spread_only_after_batches_that_match_the_best():
    search = RewardWeightedRegression(PolynomialGaussianHead(1, 2, degree=1), batch_trials=2, std_start=1.0, std_end=0.25,
                                      decay_trials=4, schedule="progress")
    features, latents = torch.zeros(2, 1), torch.zeros(2, 2)
    spreads = []
    for batch_rewards in ([1.0, 1.0], [0.0, 1.0], [2.0, 1.0], [1.5, 1.5]):  # means 1, 0.5 (worse), 1.5 (best), 1.5 (a tie)
        search.observe(features, latents, None, torch.tensor(batch_rewards))
        spreads.append(float(search.policy.log_std.exp()[0]))
    assert spreads == pytest.approx([0.5, 0.5, 0.25, 0.25])
    assert (search.schedule_trials, search.trials) == (6, 8)
    by_trials = RewardWeightedRegression(PolynomialGaussianHead(1, 2, degree=1), batch_trials=2, std_end=0.25, decay_trials=4)
    by_trials.observe(torch.zeros(4, 1), torch.zeros(4, 2), None, torch.tensor([1.0, 1.0, 0.0, 1.0]))
    assert float(by_trials.policy.log_std.exp()[0]) == pytest.approx(0.25)  # "trials": the worse batch counts as well
    with pytest.raises(ValueError, match="schedule must be one of"):
        ContextualREPS(PolynomialGaussianHead(1, 2), schedule="reward")


@pytest.mark.parametrize("schedule", ["trials", "progress"])
@pytest.mark.parametrize("search_class", [RewardWeightedRegression, ContextualREPS])
def test_rwr_and_reps_resume_exactly_from_their_state_dict(search_class, schedule):
    _, first, _ = run_rwr(60, 5, search_class=search_class, schedule=schedule)
    buffer = io.BytesIO()
    torch.save(first.state_dict(), buffer)
    buffer.seek(0)
    copy = search_class(PolynomialGaussianHead(2, 5, degree=1), decay_trials=60, schedule=schedule, seed=99)
    copy.load_state_dict(torch.load(buffer, weights_only=True))
    features = torch.tensor([[1.0, -1.0]] * 10)
    a, b = first.sample(features), copy.sample(features)
    assert torch.equal(a[0], b[0])
    rewards = qualitative_reward(a[0], OPTIMA[0])
    assert first.observe(features, a[0], a[1], rewards) == copy.observe(features, b[0], b[1], rewards)
    assert torch.equal(first.policy.weight, copy.policy.weight) and torch.equal(first.policy.log_std, copy.policy.log_std)
    assert (first.schedule_trials, first.best_batch_reward) == (copy.schedule_trials, copy.best_batch_reward)


# ---- ContextualREPS: the weights from REPS's dual, with a baseline per context ----------------------

@pytest.mark.parametrize("baseline", REPS_BASELINES)
def test_reps_learns_both_optima_of_a_contextual_bandit(baseline):
    """Slower than RWR here (contexts alike in difficulty: at 200 trials 6 of 8 seeds have both), every seed by 300."""
    policy, search, stats = run_rwr(300, 0, search_class=ContextualREPS, baseline=baseline)
    means = search.act(torch.tensor([[1.0, -1.0], [-1.0, 1.0]]))
    assert qualitative_reward(means, OPTIMA).tolist() == [3.0, 3.0], means
    assert set(stats[-1]) == set(REPS_STATS) and stats[-1]["trials"] == 300
    assert all(stat["kl"] <= search.epsilon + 1e-3 for stat in stats)  # the bound holds at every update


@pytest.mark.parametrize("baseline", REPS_BASELINES)
def test_reps_weights_ignore_what_a_context_alone_is_worth_and_keep_the_kl_bound(baseline):
    """Shifting one context's rewards by a constant leaves the dual baseline's weights as they were (it takes the
    shift) and the contexts' shares of the leave-one-out baseline's weights nearly so (its ridge, chosen on the data,
    leaves a little of the shift); RWR's weights go to the shifted context."""
    generator = torch.Generator().manual_seed(3)
    features = torch.cat([torch.full((20, 1), 1.0), torch.full((20, 1), -1.0)]).to(torch.float64)
    rewards = torch.randint(0, 4, (40,), generator=generator).to(torch.float64)
    shifted = rewards + 2.0 * (features[:, 0] > 0)
    reps = ContextualREPS(PolynomialGaussianHead(1, 2, degree=1), epsilon=1.0, baseline=baseline)
    design = reps.policy.design(features)

    def share(weights: torch.Tensor) -> float:  # the shifted context's share of the weight
        return float(weights[:20].sum() / weights.sum())

    (weights, stats), (weights_shifted, _) = reps._weights(design, rewards), reps._weights(design, shifted)
    if baseline == "dual":
        assert torch.allclose(weights / weights.sum(), weights_shifted / weights_shifted.sum(), atol=1e-4)
    assert abs(share(weights) - share(weights_shifted)) < 0.15  # measured: dual 0.50 -> 0.50, loo 0.52 -> 0.63
    assert stats["kl"] == pytest.approx(1.0, abs=1e-3)  # the bound is active: ties are not all greedy
    rwr = RewardWeightedRegression(PolynomialGaussianHead(1, 2, degree=1))
    assert share(rwr._weights(design, shifted)[0]) - share(rwr._weights(design, rewards)[0]) > 0.3  # measured: 0.56 -> 1.00


def test_the_leave_one_out_baseline_keeps_the_rewards_where_the_dual_one_absorbs_them():
    """With more design terms than trials, REPS's dual fits its baseline to the rewards themselves: every advantage
    vanishes and the weights are all alike. The leave-one-out baseline cannot explain a trial's own reward, so
    the weights still rank the trials by reward."""
    generator = torch.Generator().manual_seed(4)
    features = torch.randn(40, 8, generator=generator, dtype=torch.float64)  # 45 quadratic terms, none telling
    rewards = torch.randint(0, 4, (40,), generator=generator).to(torch.float64)
    design = PolynomialGaussianHead(8, 2, degree=2).design(features)
    assert design.shape == (40, 45)
    weights = {baseline: ContextualREPS(PolynomialGaussianHead(8, 2, degree=2), baseline=baseline)._weights(design, rewards)
               for baseline in REPS_BASELINES}
    dual, _ = weights["dual"]
    assert float(dual.max() / dual.min()) < 1.5
    loo, stats = weights["loo"]
    means = [float(loo[rewards == category].mean()) for category in range(4)]
    assert means == sorted(means) and means[3] > 5.0 * means[0], means
    assert stats["baseline_ridge"] > 1.0 and stats["kl"] <= 2.0 + 1e-3


def test_reps_validation():
    with pytest.raises(ValueError, match="epsilon > 0"):
        ContextualREPS(PolynomialGaussianHead(1, 2), epsilon=0.0)
    with pytest.raises(ValueError, match="baseline must be one of"):
        ContextualREPS(PolynomialGaussianHead(1, 2), baseline="mean")


# ---- RewardModelSearch: a GP of the reward over features x latent, UCB exploration -----------------

def quadratic_optimum(context: torch.Tensor) -> torch.Tensor:
    return OPTIMA[0] * context[:, None] + OPTIMA[1] * context[:, None] ** 2


def run_continuous(search: RewardWeightedRegression, batches: int, seed: int = 1) -> RewardWeightedRegression:
    """Trials on a 1-D continuous context in [-1, 1] with an optimum quadratic in it; each trial's latent from `explore`."""
    contexts = torch.Generator().manual_seed(seed)
    for _ in range(batches):
        context = 2.0 * torch.rand(search.batch_trials, generator=contexts) - 1.0
        latents, log_probs = search.explore(context[:, None])
        search.observe(context[:, None], latents, log_probs, qualitative_reward(latents, quadratic_optimum(context)))
    return search


def grid_reward(search: RewardWeightedRegression) -> float:
    grid = torch.linspace(-1.0, 1.0, 9)
    return float(qualitative_reward(search.act(grid[:, None]), quadratic_optimum(grid)).mean())


def test_reward_model_search_beats_rwr_on_a_continuous_context_in_fewer_trials():
    model = run_continuous(RewardModelSearch(PolynomialGaussianHead(1, 5, degree=2), decay_trials=150, seed=0), 15)
    rwr = run_continuous(RewardWeightedRegression(PolynomialGaussianHead(1, 5, degree=2), decay_trials=150, schedule="progress", seed=0), 15)
    assert grid_reward(model) >= 2.5 and grid_reward(model) > grid_reward(rwr), (grid_reward(model), grid_reward(rwr))
    assert model.model is not None and model.model.n_points == 150


def test_reward_model_search_explores_by_the_model_and_resumes_exactly():
    search = RewardModelSearch(PolynomialGaussianHead(1, 5, degree=2), decay_trials=60, seed=3)
    features = torch.zeros(4, 1)
    assert torch.equal(search.explore(features)[0], RewardModelSearch(PolynomialGaussianHead(1, 5, degree=2), seed=3).sample(features)[0])
    run_continuous(search, 6)
    buffer = io.BytesIO()
    torch.save(search.state_dict(), buffer)
    buffer.seek(0)
    copy = RewardModelSearch(PolynomialGaussianHead(1, 5, degree=2), decay_trials=60, seed=99)
    copy.load_state_dict(torch.load(buffer, weights_only=True))
    run_continuous(search, 2, seed=7), run_continuous(copy, 2, seed=7)
    assert torch.equal(search.policy.weight, copy.policy.weight) and torch.equal(search.policy.log_std, copy.policy.log_std)
    assert torch.equal(search.explore(features)[0], copy.explore(features)[0])
    stats = search.update()
    assert set(stats) == set(MODEL_STATS) and stats["model_noise_std"] > 0


def test_reward_model_search_validation_and_ties():
    with pytest.raises(ValueError, match="samples >= 2"):
        RewardModelSearch(PolynomialGaussianHead(1, 2), samples=1)
    with pytest.raises(ValueError, match="kappa >= 0"):
        RewardModelSearch(PolynomialGaussianHead(1, 2), kappa=-1.0)
    search = RewardModelSearch(PolynomialGaussianHead(1, 2, degree=1), batch_trials=2)
    search.observe(torch.zeros(2, 1), torch.ones(2, 2), None, torch.tensor([1.0, 1.0]))
    assert search.model is None  # equal rewards: nothing to model, so the mean stays (up to the ridge) and explore is a plain draw
    assert torch.equal(search.act(torch.zeros(1, 1)), torch.zeros(1, 2))
