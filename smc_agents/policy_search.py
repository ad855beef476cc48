"""Bandit policy search over a latent action: one decision per episode, one scalar reward (thesis 4.4).

With the perception and motor-trajectory super-layers pretrained and frozen, a trial is: features of
the first observation -> a latent alpha ~ pi(alpha | features) -> the decoded trajectory runs open-loop
-> a terminal (qualitative, 0-3) reward. There is no credit assignment left, so the policy gradient is
a contextual-bandit one. `BanditPolicySearch` uses PPO's clipped surrogate on it:

- a batch of `batch_trials` trials (sampled from the policy as it was, their log-probabilities kept);
- advantages r - b with the baseline b the batch's mean reward (`baseline="batch"`) or a running mean
  of past rewards (`baseline="running"`, exponential with `baseline_decay`), divided by the batch's
  reward spread (`normalise_advantages`); a batch whose rewards are all equal teaches nothing but the
  entropy term;
- `epochs` full-batch Adam steps on -mean(min(rho A, clip(rho, 1 - clip, 1 + clip) A)) - entropy_coef H,
  rho = pi(alpha | f) / pi_old(alpha | f), stopping early once the mean approximate KL(old || new)
  exceeds `target_kl` (if given). Reusing each batch for several epochs inside the trust region is what
  makes a few hundred trials enough.

`RewardWeightedRegression` is the default of the deep predictive policy: after each batch it refits
the mean of a `PolynomialGaussianHead` to *every* trial so far, each weighted by exp(beta (r - r_max))
(weighted least squares with a ridge pull towards the current weights: the exact maximum-likelihood
step of reward-weighted regression, Peters and Schaal 2007), while the exploration spread follows a
fixed geometric schedule from `std_start` to `std_end` over `decay_trials` trials. Reusing all trials,
not only the last batch, made it more sample-efficient than the clipped update on development
runs (ThrowBandit from pixels, one pretraining: 30-72% excellent after 180 trials against 10-60%);
on the benchmark's held-out targets, each seed with its own pretraining, the two were level (33%
and 31% mean: docs/benchmarks.md). Fitting the spread too (plain RWR) collapsed it within a few
batches and stalled.

`ContextualREPS` (`search="reps"` of the deep predictive policy) is the same fit and schedule with
the weights of contextual REPS: exp((r - V(f)) / eta), V a baseline in the features and eta set by a
KL bound, so that each context's trials compete with what that context usually gets.

The policy is any module whose `forward(features)` returns a distribution with batch shape (N,) and
event shape (latent_dim,) (the heads of `smc_agents.nets`); a `Normal` with batch shape (N, D) is
treated as independent over D. Sampling draws from the search's own generator (seeded by `seed`), and
updates are full-batch, so a run is deterministic on CPU given the seed and the policy's initial weights.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.optimize
import torch
from torch import nn
from torch.distributions import Distribution, Independent, Normal

from smc_agents.gp import ExactGP
from smc_agents.nets.heads import PolynomialGaussianHead

BASELINES = ("batch", "running")
REPS_BASELINES = ("loo", "dual")
SPREAD_SCHEDULES = ("trials", "progress")

# What each key of `update`'s stats means.
STATS = {
    "reward_mean": "mean reward of the batch",
    "reward_std": "reward standard deviation of the batch",
    "baseline": "the baseline subtracted from the rewards",
    "loss": "clipped surrogate loss (with the entropy term) at the last epoch run",
    "approx_kl": "mean approximate KL(old || new) of the batch after the update",
    "clip_fraction": "fraction of trials whose ratio left [1 - clip, 1 + clip] at the last epoch run",
    "entropy": "mean policy entropy over the batch after the update",
    "std_mean": "mean policy standard deviation over the batch after the update (Gaussian policies)",
    "epochs_run": "epochs run (fewer than `epochs` when target_kl stopped the update)",
    "updates": "updates so far",
    "trials": "trials learnt from so far",
}
# What each key of RewardWeightedRegression's stats means.
RWR_STATS = {
    "reward_mean": "mean reward of the last batch",
    "reward_std": "reward standard deviation of the last batch",
    "best_reward": "the best reward of all trials so far (the weights are relative to it)",
    "effective_trials": "effective number of trials in the fit, (sum w)^2 / sum w^2",
    "std_mean": "mean exploration standard deviation after the update (the schedule's value)",
    "updates": "updates so far",
    "trials": "trials learnt from so far",
}
# What each key of ContextualREPS's stats means (RWR_STATS and these).
REPS_STATS = {
    **RWR_STATS,
    "temperature": "REPS's temperature eta: the weights are exp((r - V(f)) / eta)",
    "kl": "KL divergence of the reweighted trials from the trials as sampled (at most epsilon)",
    "baseline_ridge": "baseline=\"loo\": the ridge the leave-one-out error chose (inf: the mean reward); \"dual\": 0",
}


def _independent(distribution: Distribution) -> Distribution:
    """The distribution with one event dimension: a (N, D)-batched Normal becomes Independent(Normal, 1)."""
    if isinstance(distribution, Normal) and len(distribution.batch_shape) == 2:
        return Independent(distribution, 1)
    return distribution


def _gaussian(distribution: Distribution) -> Normal | None:
    """The Normal underneath an Independent(Normal) or a Normal, else None."""
    if isinstance(distribution, Independent) and isinstance(distribution.base_dist, Normal):
        return distribution.base_dist
    return distribution if isinstance(distribution, Normal) else None


class LatentSearch:
    """What the policy searches share: the policy, their own seeded generator, sampling and the mean action."""

    def __init__(self, policy: nn.Module, seed: int = 0) -> None:
        self.policy = policy
        self.seed = int(seed)
        self.generator = torch.Generator().manual_seed(self.seed)

    def distribution(self, features: torch.Tensor) -> Distribution:
        """The policy's distribution at `features` (N, F), with one event dimension."""
        return _independent(self.policy(features))

    @torch.no_grad()
    def sample(self, features: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Latents (N, latent_dim) drawn from the policy at `features` (N, F), and their log-probabilities (N,).

        Draws from `generator`, or the search's own (seeded by `seed`). Gaussian policies use
        mean + std * noise; other distributions sample under a torch seed drawn from the generator.
        """
        generator = self.generator if generator is None else generator
        distribution = self.distribution(features)
        gaussian = _gaussian(distribution)
        if gaussian is not None:
            noise = torch.randn(gaussian.loc.shape, generator=generator, dtype=gaussian.loc.dtype)
            latents = gaussian.loc + gaussian.scale * noise.to(gaussian.loc.device)
        else:
            seed = int(torch.randint(0, 2 ** 62, (), generator=generator))
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                latents = distribution.sample()
        return latents, distribution.log_prob(latents)

    @torch.no_grad()
    def act(self, features: torch.Tensor) -> torch.Tensor:
        """The deterministic choice: the policy's mean latent (N, latent_dim) at `features`."""
        return self.distribution(features).mean

    def explore(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The latents a training trial tries at `features`, and their log-probabilities: a policy draw (`sample`)."""
        return self.sample(features)


class BanditPolicySearch(LatentSearch):
    """PPO-style clipped-surrogate policy search for a (contextual) bandit over latent actions.

    Use: `latents, log_probs = search.sample(features)`, run the trials, then
    `search.update(features, latents, log_probs, rewards)` (or hand trials one at a time to `observe`,
    which updates whenever `batch_trials` have arrived). Defaults suit 5-D latents, rewards 0-3 and
    a few hundred trials.
    """

    def __init__(self, policy: nn.Module, lr: float = 0.01, clip: float = 0.2, epochs: int = 10, batch_trials: int = 10,
                 entropy_coef: float = 0.0, seed: int = 0, baseline: str = "batch", baseline_decay: float = 0.9,
                 normalise_advantages: bool = True, target_kl: float | None = 0.1, max_grad_norm: float | None = 1.0) -> None:
        if baseline not in BASELINES:
            raise ValueError(f"baseline must be one of {BASELINES}, got {baseline!r}")
        if not (lr > 0 and clip > 0 and epochs >= 1 and batch_trials >= 1 and 0.0 <= baseline_decay < 1.0):
            raise ValueError(f"need lr > 0, clip > 0, epochs >= 1, batch_trials >= 1, 0 <= baseline_decay < 1; got {lr!r}, {clip!r}, "
                             f"{epochs!r}, {batch_trials!r}, {baseline_decay!r}")
        super().__init__(policy, seed)
        self.lr, self.clip, self.epochs, self.batch_trials = float(lr), float(clip), int(epochs), int(batch_trials)
        self.entropy_coef, self.baseline, self.baseline_decay = float(entropy_coef), baseline, float(baseline_decay)
        self.normalise_advantages, self.target_kl, self.max_grad_norm = bool(normalise_advantages), target_kl, max_grad_norm
        self.optimiser = torch.optim.Adam(policy.parameters(), lr=self.lr)
        self.running_baseline: float | None = None
        self.updates = 0
        self.trials = 0
        self._pending: list[tuple[torch.Tensor, ...]] = []

    def advantages(self, rewards: torch.Tensor) -> tuple[torch.Tensor, float]:
        """Advantages (N,) of a batch's rewards and the baseline used (the running baseline is updated after)."""
        rewards = rewards.to(torch.float32)
        batch_mean = float(rewards.mean())
        base = batch_mean if self.baseline == "batch" or self.running_baseline is None else self.running_baseline
        advantages = rewards - base
        if self.normalise_advantages:
            spread = float(rewards.std(unbiased=False)) if rewards.numel() > 1 else 0.0
            advantages = advantages / spread if spread > 1e-8 else torch.zeros_like(advantages)
        if self.baseline == "running":
            self.running_baseline = batch_mean if self.running_baseline is None else (
                self.baseline_decay * self.running_baseline + (1.0 - self.baseline_decay) * batch_mean)
        return advantages, base

    def update(self, features: torch.Tensor, latents: torch.Tensor, old_log_probs: torch.Tensor,
               rewards: torch.Tensor | Any) -> dict[str, float]:
        """One policy update on a batch of trials: features (N, F), latents (N, D), their log-probabilities (N,) when sampled, rewards (N,).

        Features are constants here (detached: the perception is frozen while the policy is searched).
        Returns the logged stats (keys and meanings: `STATS`).
        """
        features, latents = torch.as_tensor(features).detach(), torch.as_tensor(latents).detach()
        old_log_probs = torch.as_tensor(old_log_probs).detach()
        rewards = torch.as_tensor(rewards, dtype=torch.float32).reshape(-1)
        if not (features.shape[0] == latents.shape[0] == old_log_probs.shape[0] == rewards.shape[0]):
            raise ValueError(f"features, latents, old_log_probs and rewards need one row per trial; got {features.shape[0]}, "
                             f"{latents.shape[0]}, {old_log_probs.shape[0]}, {rewards.shape[0]}")
        advantages, base = self.advantages(rewards)
        loss_value, clip_fraction, epochs_run = 0.0, 0.0, 0
        for _ in range(self.epochs):
            distribution = self.distribution(features)
            log_ratio = distribution.log_prob(latents) - old_log_probs
            ratio = log_ratio.exp()
            surrogate = torch.min(ratio * advantages, ratio.clamp(1.0 - self.clip, 1.0 + self.clip) * advantages)
            loss = -surrogate.mean() - self.entropy_coef * distribution.entropy().mean()
            self.optimiser.zero_grad()
            loss.backward()
            if self.max_grad_norm is not None:
                nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.optimiser.step()
            epochs_run += 1
            loss_value = float(loss.detach())
            clip_fraction = float(((ratio - 1.0).abs() > self.clip).float().mean())
            if self.target_kl is not None and float(self._approx_kl(features, latents, old_log_probs)) > self.target_kl:
                break
        self.updates += 1
        self.trials += int(rewards.shape[0])
        with torch.no_grad():
            distribution = self.distribution(features)
            gaussian = _gaussian(distribution)
            stats = {
                "reward_mean": float(rewards.mean()),
                "reward_std": float(rewards.std(unbiased=False)),
                "baseline": base,
                "loss": loss_value,
                "approx_kl": float(self._approx_kl(features, latents, old_log_probs)),
                "clip_fraction": clip_fraction,
                "entropy": float(distribution.entropy().mean()),
                "std_mean": float(gaussian.scale.mean()) if gaussian is not None else float("nan"),
                "epochs_run": float(epochs_run),
                "updates": float(self.updates),
                "trials": float(self.trials),
            }
        return stats

    @torch.no_grad()
    def _approx_kl(self, features: torch.Tensor, latents: torch.Tensor, old_log_probs: torch.Tensor) -> torch.Tensor:
        """Mean of (ratio - 1) - log ratio over the batch: an unbiased, non-negative estimate of KL(old || new)."""
        log_ratio = self.distribution(features).log_prob(latents) - old_log_probs
        return (log_ratio.exp() - 1.0 - log_ratio).mean()

    def observe(self, features: torch.Tensor, latents: torch.Tensor, log_probs: torch.Tensor,
                rewards: torch.Tensor | Any) -> dict[str, float] | None:
        """Keep trials (batched as `update` takes them, any number of rows); update once `batch_trials` are kept.

        Returns the update's stats, or None while the batch is not full. Trials beyond a full batch wait for the next.
        """
        rewards = torch.as_tensor(rewards, dtype=torch.float32).reshape(-1)
        for row in range(rewards.shape[0]):
            self._pending.append((features[row].detach(), latents[row].detach(), log_probs[row].detach(), rewards[row]))
        stats = None
        while len(self._pending) >= self.batch_trials:
            batch, self._pending = self._pending[:self.batch_trials], self._pending[self.batch_trials:]
            stats = self.update(*(torch.stack(column) for column in zip(*batch)))
        return stats

    def state_dict(self) -> dict[str, Any]:
        """Everything to resume exactly: the policy's and the optimiser's state, the generator, the baseline, counters, kept trials."""
        pending = [torch.stack(column) for column in zip(*self._pending)] if self._pending else []
        return {"policy": self.policy.state_dict(), "optimiser": self.optimiser.state_dict(), "generator": self.generator.get_state(),
                "running_baseline": self.running_baseline, "updates": self.updates, "trials": self.trials, "pending": pending}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (loadable with `torch.load(weights_only=True)`)."""
        self.policy.load_state_dict(state["policy"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.generator.set_state(state["generator"])
        self.running_baseline = state["running_baseline"]
        self.updates, self.trials = int(state["updates"]), int(state["trials"])
        pending = state.get("pending") or []
        self._pending = list(zip(*(list(column) for column in pending))) if pending else []


class RewardWeightedRegression(LatentSearch):
    """Reward-weighted regression of a `PolynomialGaussianHead`'s mean on every trial so far, with scheduled exploration.

    Use as `BanditPolicySearch`: `sample`, run the trials, `observe` (an update whenever
    `batch_trials` new trials have arrived). An update solves
    W = argmin sum_i w_i |z_i - phi(f_i) W|^2 + ridge |W - W_old|^2, with w_i = exp(beta (r_i - max r))
    over all trials, in float64; then sets the spread to
    std_start (std_end / std_start)^(min(n, decay_trials) / decay_trials). With rewards 0-3 and
    beta 4, a trial of the top category outweighs one of the next by e^4 (about 55).

    `schedule` says what n counts: "trials" (default), every trial so far; "progress", only the
    batches whose mean reward was at least the best batch mean before them, so the spread stays
    wide while the trials stop improving (a batch that ties the best also advances it).
    """

    def __init__(self, policy: PolynomialGaussianHead, batch_trials: int = 10, beta: float = 4.0, ridge: float = 0.1,
                 std_start: float = 1.0, std_end: float = 0.1, decay_trials: int = 180, schedule: str = "trials",
                 seed: int = 0) -> None:
        if not isinstance(policy, PolynomialGaussianHead):
            raise ValueError(f"RewardWeightedRegression needs a PolynomialGaussianHead policy, got {type(policy).__name__}")
        if not (batch_trials >= 1 and beta >= 0 and ridge > 0 and std_start > 0 and std_end > 0 and decay_trials >= 1):
            raise ValueError(f"need batch_trials >= 1, beta >= 0, ridge > 0, std_start > 0, std_end > 0, decay_trials >= 1; got "
                             f"{batch_trials!r}, {beta!r}, {ridge!r}, {std_start!r}, {std_end!r}, {decay_trials!r}")
        if schedule not in SPREAD_SCHEDULES:
            raise ValueError(f"schedule must be one of {SPREAD_SCHEDULES}, got {schedule!r}")
        super().__init__(policy, seed)
        self.schedule = schedule
        self.schedule_trials = 0  # the n of the spread's schedule
        self.best_batch_reward = -math.inf
        self.batch_trials, self.beta, self.ridge = int(batch_trials), float(beta), float(ridge)
        self.std_start, self.std_end, self.decay_trials = float(std_start), float(std_end), int(decay_trials)
        with torch.no_grad():
            policy.log_std.fill_(torch.log(torch.tensor(self.std_start)).item())
        policy.requires_grad_(False)  # fitted in closed form, never by gradients
        self.updates = 0
        self.trials = 0
        self._features: list[torch.Tensor] = []
        self._latents: list[torch.Tensor] = []
        self._rewards: list[torch.Tensor] = []
        self._new = 0

    def std_at(self, trials: int) -> float:
        """The exploration spread the schedule gives after `trials` trials."""
        progress = min(trials, self.decay_trials) / self.decay_trials
        return self.std_start * (self.std_end / self.std_start) ** progress

    def observe(self, features: torch.Tensor, latents: torch.Tensor, log_probs: torch.Tensor | None,
                rewards: torch.Tensor | Any) -> dict[str, float] | None:
        """Keep trials (any number of rows; `log_probs` are not needed); update once `batch_trials` new ones are kept."""
        rewards = torch.as_tensor(rewards, dtype=torch.float32).reshape(-1)
        for row in range(rewards.shape[0]):
            self._features.append(features[row].detach().cpu().to(torch.float64))
            self._latents.append(latents[row].detach().cpu().to(torch.float64))
            self._rewards.append(rewards[row].to(torch.float64))
        self._new += int(rewards.shape[0])
        stats = None
        while self._new >= self.batch_trials:
            self._new -= self.batch_trials
            stats = self.update(len(self._rewards) - self._new)
        return stats

    @torch.no_grad()
    def update(self, count: int | None = None) -> dict[str, float]:
        """Refit the mean to the first `count` kept trials (default: all) and step the spread's schedule; returns the stats (`RWR_STATS`)."""
        count = len(self._rewards) if count is None else int(count)
        if count == 0:
            raise ValueError("no trials to fit: observe some first")
        features, latents = torch.stack(self._features[:count]), torch.stack(self._latents[:count])
        rewards = torch.stack(self._rewards[:count])
        design = self.policy.design(features)
        weights, weight_stats = self._weights(design, rewards)
        old = self.policy.weight.detach().cpu().to(torch.float64)
        eye = torch.eye(design.shape[1], dtype=torch.float64)
        gram = design.T @ (weights[:, None] * design) + self.ridge * eye
        new = torch.linalg.solve(gram, design.T @ (weights[:, None] * latents) + self.ridge * old)
        self.policy.weight.copy_(new.to(self.policy.weight.dtype))
        return {**self._step_schedule(rewards, count), "effective_trials": float(weights.sum() ** 2 / (weights ** 2).sum()), **weight_stats}

    def _step_schedule(self, rewards: torch.Tensor, count: int) -> dict[str, float]:
        """After a fit to the first `count` trials (`rewards` theirs): the spread's schedule, the counters, the batch's stats."""
        batch = rewards[-self.batch_trials:]
        if self.schedule == "trials":
            self.schedule_trials = count
        else:
            if float(batch.mean()) >= self.best_batch_reward:
                self.schedule_trials += len(batch)
            self.best_batch_reward = max(self.best_batch_reward, float(batch.mean()))
        std = self.std_at(self.schedule_trials)
        self.policy.log_std.fill_(float(torch.log(torch.tensor(std))))
        self.updates += 1
        self.trials = count
        return {"reward_mean": float(batch.mean()), "reward_std": float(batch.std(unbiased=False)), "best_reward": float(rewards.max()),
                "std_mean": std, "updates": float(self.updates), "trials": float(self.trials)}

    def _weights(self, design: torch.Tensor, rewards: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Each trial's weight in the fit (`design` (N, P) of its features, `rewards` (N,)): exp(beta (r - max r)); and stats to add (none)."""
        return torch.exp(self.beta * (rewards - rewards.max())), {}

    def state_dict(self) -> dict[str, Any]:
        """Everything to resume exactly: the policy, the generator, every kept trial, the counters."""
        kept = [torch.stack(column) for column in (self._features, self._latents, self._rewards)] if self._rewards else []
        return {"policy": self.policy.state_dict(), "generator": self.generator.get_state(), "kept": kept,
                "new": self._new, "updates": self.updates, "trials": self.trials, "schedule_trials": self.schedule_trials,
                "best_batch_reward": self.best_batch_reward}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (loadable with `torch.load(weights_only=True)`)."""
        self.policy.load_state_dict(state["policy"])
        self.generator.set_state(state["generator"])
        kept = state.get("kept") or []
        self._features, self._latents, self._rewards = ([list(column) for column in kept] if kept else ([], [], []))
        self._new, self.updates, self.trials = int(state["new"]), int(state["updates"]), int(state["trials"])
        self.schedule_trials = int(state.get("schedule_trials", self.trials))  # files before 2026-12-24 counted trials
        self.best_batch_reward = float(state.get("best_batch_reward", -math.inf))


class ContextualREPS(RewardWeightedRegression):
    """Contextual relative entropy policy search (episodic C-REPS, Kupcsik et al. 2013) over a `PolynomialGaussianHead`.

    As `RewardWeightedRegression` (every trial so far refits the mean; the spread on the same schedule),
    but the weights are w_i = exp((r_i - V(f_i)) / eta): a baseline V of the features (what the context
    alone is worth) and a temperature eta set so that the reweighted trials stay within a KL bound
    `epsilon` (nats) of the trials as sampled. A fixed beta weighs every trial against the best reward
    anywhere, so contexts that are easy to serve dominate the fit; here each context's trials compete
    with what that context usually gets, and a batch of ties cannot make the fit greedy.

    The baseline (`baseline`):
    - "loo" (default): a ridge regression of the rewards on the policy's polynomial design, the ridge
      chosen from none to infinite (the mean reward) by the least leave-one-out error, and each trial's
      advantage its leave-one-out residual: no trial's own reward can explain it away, so with many
      features and few trials the baseline falls back towards the mean reward; eta then minimises the
      dual with V fixed.
    - "dual": REPS as published, V linear in the design and fitted jointly with eta by the dual
      g(eta, theta) = eta epsilon + mean(phi) theta + eta log mean exp((r - phi theta) / eta). Its
      baseline has as many parameters as the design: with many features and few trials it fits the
      rewards themselves and the advantages vanish (on the whole 26-D Throw state, 378 quadratic terms,
      150 trials lowered the mean category from 0.9 to 0.75; "loo" raised it to 1.7, reward-weighted
      regression to 1.6).

    On ThrowBandit from pixels after 180 trials (development seeds, 12 search seeds on each of two
    pretrainings): "loo" 57% and 66% excellent, "dual" 66% and 43%, reward-weighted regression 48% and
    35%; held-out numbers in docs/benchmarks.md. Epsilon 2 was chosen there with "dual"; with "loo",
    epsilon 1, 1.5 and 3 gave 59% and 62%, 64% and 64%, 36% and 40% (1.5 is within the seeds' spread
    of 2; 2 is kept, the setting the held-out benchmark measured). Tried there and not kept: with
    "dual", epsilon 0.5-1.5 and 3-4 (lower), the spread fitted to the weighted trials (it shrank too
    early), a window of the last 100 trials, the fit pulled towards the old policy's or the VAE prior's
    means (no better, or worse), a baseline linear in the features alone (better on development, worse
    held out), and the in-sample residual of the leave-one-out ridge (57% and 59%).

    A second development round (2026-12-24; 24-36 runs each: search seeds 10-21 on three pretrainings,
    evaluation seeds 700000-700099) found the search seed deciding most of a run: 49% excellent on average
    with the defaults, single runs from 12% to 84%; a failing run's own trials stall at "good" (the bin's
    neighbourhood). Within that spread, no setting changed the picture: epsilon 1 or 1.5 (49%, 53%),
    batch_trials 5 (50%), ridge 0.01 (54%; 0.001 45%, 1 22%), std_end 0.2 (54%), decay over 240 trials
    (52%), a linear head (44%), exploration shaped per latent dimension by the weighted trials' spread
    (46%), each weight times a kernel around the current mean (37-50%). The head is not the limit: fitted
    to the expert throws' latents it puts 93% of throws in the bin. What helped was keeping the spread wide
    while the trials stall: `schedule="progress"` (57%, +8 points run for run [+3, +13]); held out, over 24
    runs, +7 points on ThrowBandit and +5 on HandEyeReachBandit (docs/benchmarks.md: `dppt` against its
    variant `trials`). DPPT's default since (`std_schedule`); this class keeps "trials" as its own default.
    """

    def __init__(self, policy: PolynomialGaussianHead, batch_trials: int = 10, epsilon: float = 2.0, ridge: float = 0.1,
                 std_start: float = 1.0, std_end: float = 0.1, decay_trials: int = 180, baseline: str = "loo",
                 schedule: str = "trials", seed: int = 0) -> None:
        if not epsilon > 0:
            raise ValueError(f"need epsilon > 0, got {epsilon!r}")
        if baseline not in REPS_BASELINES:
            raise ValueError(f"baseline must be one of {REPS_BASELINES}, got {baseline!r}")
        super().__init__(policy, batch_trials=batch_trials, beta=1.0, ridge=ridge, std_start=std_start, std_end=std_end,
                         decay_trials=decay_trials, schedule=schedule, seed=seed)
        self.epsilon, self.baseline = float(epsilon), baseline

    def _weights(self, design: torch.Tensor, rewards: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """exp((r - V) / eta), V by `baseline`; and the stats temperature, kl and baseline_ridge (`REPS_STATS`)."""
        phi, reward = design.numpy(), rewards.numpy()
        if self.baseline == "loo":
            advantage, chosen = _loo_residuals(phi, reward)
            eta = self._temperature(advantage)
        else:
            advantage, eta = self._dual(phi, reward)
            chosen = 0.0
        weights = np.exp((advantage - advantage.max()) / eta)
        p = weights / weights.sum()
        kl = float(np.log(len(p)) + np.sum(p * np.log(np.maximum(p, 1e-300))))
        return torch.as_tensor(weights, dtype=torch.float64), {"temperature": eta, "kl": kl, "baseline_ridge": chosen}

    def _temperature(self, advantage: np.ndarray) -> float:
        """The eta minimising the dual eta epsilon + eta log mean exp(A / eta) for fixed advantages A."""
        shifted = advantage - advantage.max()

        def dual(log_eta: float) -> float:
            eta = np.exp(log_eta)
            return eta * self.epsilon + eta * np.log(np.mean(np.exp(shifted / eta)))

        return float(np.exp(scipy.optimize.minimize_scalar(dual, bounds=(np.log(1e-3), np.log(1e3)), method="bounded").x))

    def _dual(self, phi: np.ndarray, reward: np.ndarray) -> tuple[np.ndarray, float]:
        """The advantages r - phi theta and eta at the joint minimum of REPS's dual g(eta, theta) (L-BFGS-B, analytic gradients)."""
        phi_mean = phi.mean(axis=0)

        def dual(x: np.ndarray) -> tuple[float, np.ndarray]:
            eta, theta = x[0], x[1:]
            advantage = reward - phi @ theta
            top = advantage.max()
            scaled = np.exp((advantage - top) / eta)
            mean = scaled.mean()
            p = scaled / scaled.sum()
            value = eta * self.epsilon + phi_mean @ theta + top + eta * np.log(mean)
            d_eta = self.epsilon + np.log(mean) - p @ (advantage - top) / eta
            return float(value), np.concatenate(([d_eta], phi_mean - p @ phi))

        start = np.concatenate(([max(float(reward.std()), 1.0)], np.zeros(phi.shape[1])))
        bounds = [(1e-3, 1e3)] + [(None, None)] * phi.shape[1]
        result = scipy.optimize.minimize(dual, start, jac=True, method="L-BFGS-B", bounds=bounds)
        return reward - phi @ result.x[1:], float(result.x[0])


# What each key of RewardModelSearch's stats means (RWR_STATS and these).
MODEL_STATS = {
    **RWR_STATS,
    "model_noise_std": "the reward model's fitted noise standard deviation (reward units)",
    "model_signal_std": "the reward model's fitted signal standard deviation (reward units)",
}


class RewardModelSearch(RewardWeightedRegression):
    """Contextual policy search with a learnt reward model: a GP of the reward over (features, latent), every trial so far.

    A trial's reward says little (a category 0-3); a model of it over features x latent pools what
    every trial says, "good" ones included, about where the top category lies for each context
    (model-based contextual policy search in the manner of GPREPS, Kupcsik et al. 2013, with a
    model of the reward instead of the dynamics; here it is the one-step Q-function of the bandit).
    After each batch of `batch_trials`:

    - the model: an exact GP (the shared GP core, SE-ARD, hyperparameters by marginal likelihood)
      with inputs the standardised features and the latent, target the reward;
    - the mean: for each trial's context, `samples` candidate latents drawn from the current policy
      (its mean among them) are scored by the model's mean; their weights exp(score / eta) are as
      peaked as a KL bound `epsilon` (nats) from uniform allows, each context its own eta (contextual
      REPS's per-context normalisation); the head's mean is regressed (ridge towards the old weights)
      onto the weighted candidate means of all contexts;
    - the spread follows the schedule of `RewardWeightedRegression`.

    Exploration (`explore`, a training trial's latent): the best of `select` draws from the policy
    by the model's upper confidence bound, mean + `kappa` standard deviations (a plain draw while
    there is no model: before the first update, or while every reward is the same). `sample` and
    `act` stay the policy's own.

    Development (2026-12-24, ThrowBandit from pixels, 180 trials, evaluation seeds 700000-700099,
    search seeds from 10-21 on three pretrainings): with the defaults 67% excellent against 54% for
    DPPT's default search (contextual REPS) on the same 20 runs; without the model's exploration
    (trials drawn from the policy, only the mean regressed onto the model's choices) 61% against
    57% (36 runs), and with epsilon 2 then 56%. Held-out numbers: docs/benchmarks.md, variant `model`.
    """

    def __init__(self, policy: PolynomialGaussianHead, batch_trials: int = 10, ridge: float = 0.1, samples: int = 32,
                 epsilon: float = 1.0, select: int = 64, kappa: float = 1.0, std_start: float = 1.0, std_end: float = 0.1,
                 decay_trials: int = 180, schedule: str = "progress", seed: int = 0) -> None:
        if not (samples >= 2 and epsilon > 0 and select >= 1 and kappa >= 0):
            raise ValueError(f"need samples >= 2, epsilon > 0, select >= 1, kappa >= 0; got {samples!r}, {epsilon!r}, {select!r}, {kappa!r}")
        super().__init__(policy, batch_trials=batch_trials, ridge=ridge, std_start=std_start, std_end=std_end,
                         decay_trials=decay_trials, schedule=schedule, seed=seed)
        self.samples, self.epsilon, self.select, self.kappa = int(samples), float(epsilon), int(select), float(kappa)
        self.model: ExactGP | None = None
        self._feature_mean = self._feature_std = None

    def _model_inputs(self, features: np.ndarray, latents: np.ndarray) -> np.ndarray:
        return np.concatenate(((features - self._feature_mean) / self._feature_std, latents), axis=-1)

    @torch.no_grad()
    def update(self, count: int | None = None) -> dict[str, float]:
        """Refit the model to the first `count` kept trials (default: all), then the mean, and step the spread (`MODEL_STATS`)."""
        count = len(self._rewards) if count is None else int(count)
        if count == 0:
            raise ValueError("no trials to fit: observe some first")
        features = torch.stack(self._features[:count])
        latents, rewards = torch.stack(self._latents[:count]).numpy(), torch.stack(self._rewards[:count])
        reward = rewards.numpy()
        feature = features.numpy()
        rng = np.random.default_rng(int(torch.randint(0, 2**62, (), generator=self.generator)))
        self._feature_mean, self._feature_std = feature.mean(axis=0), np.maximum(feature.std(axis=0), 1e-6)
        self.model = None
        if count >= 2 and reward.std() > 0:
            self.model = ExactGP(feature.shape[1] + latents.shape[1], 1).fit(self._model_inputs(feature, latents), reward[:, None],
                                                                              n_restarts=1, rng=rng)
        design = self.policy.design(features)
        old = self.policy.weight.detach().cpu().to(torch.float64)
        mean = (design @ old).numpy()
        std = float(torch.exp(self.policy.log_std).mean())
        candidates = mean[:, None, :] + std * rng.standard_normal((count, self.samples, mean.shape[1]))
        candidates[:, 0] = mean  # staying put is among the choices
        if self.model is not None:
            inputs = self._model_inputs(np.repeat(feature[:, None], self.samples, axis=1), candidates)
            score = self.model.predict(inputs.reshape(count * self.samples, -1))[0][:, 0].reshape(count, self.samples)
            improved = np.einsum("ns,nsd->nd", np.stack([_kl_bounded_weights(row, self.epsilon) for row in score]), candidates)
        else:
            improved = mean
        eye = torch.eye(design.shape[1], dtype=torch.float64)
        new = torch.linalg.solve(design.T @ design + self.ridge * eye, design.T @ torch.as_tensor(improved) + self.ridge * old)
        self.policy.weight.copy_(new.to(self.policy.weight.dtype))
        stats = self._step_schedule(rewards, count)
        noise, signal = (np.sqrt(self.model.noise_var[0]), np.sqrt(self.model.signal_var[0])) if self.model is not None else (0.0, 0.0)
        return {**stats, "effective_trials": float(count), "model_noise_std": float(noise), "model_signal_std": float(signal)}

    @torch.no_grad()
    def explore(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The best of `select` policy draws at each row of `features` by the model's mean + kappa std (a policy draw without a model)."""
        if self.model is None:
            return self.sample(features)
        gaussian = _gaussian(self.distribution(features))
        noise = torch.randn((self.select, *gaussian.loc.shape), generator=self.generator, dtype=gaussian.loc.dtype)
        candidates = (gaussian.loc + gaussian.scale * noise.to(gaussian.loc.device)).cpu().to(torch.float64).numpy()  # (select, N, D)
        feature = features.detach().cpu().to(torch.float64).numpy()
        chosen = []
        for row in range(feature.shape[0]):
            inputs = self._model_inputs(np.repeat(feature[row][None], self.select, axis=0), candidates[:, row])
            mean, var = self.model.predict(inputs)
            chosen.append(candidates[int(np.argmax(mean[:, 0] + self.kappa * np.sqrt(var[:, 0]))), row])
        latents = torch.as_tensor(np.stack(chosen), dtype=gaussian.loc.dtype, device=gaussian.loc.device)
        return latents, self.distribution(features).log_prob(latents)

    def state_dict(self) -> dict[str, Any]:
        """`RewardWeightedRegression`'s state, the model (its data, hyperparameters and factors: it predicts bit for bit
        after a load) and the feature scaling, as tensors."""
        state = super().state_dict()
        if self.model is not None:
            state["model"] = {key: torch.as_tensor(value) for key, value in self.model.state_dict(include_factors=True).items()}
            state["feature_scale"] = torch.as_tensor(np.stack((self._feature_mean, self._feature_std)))
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.model = None
        if "model" in state:
            self.model = ExactGP.from_state_dict({key: value.numpy() for key, value in state["model"].items()})
            self._feature_mean, self._feature_std = state["feature_scale"].numpy()


def _kl_bounded_weights(score: np.ndarray, epsilon: float) -> np.ndarray:
    """Weights exp(score / eta) / Z over one context's candidates, eta the smallest (by bisection in log eta over
    [e^-8, e^8]) whose KL divergence from uniform is at most `epsilon`; uniform when all scores tie."""
    shifted = score - score.max()
    if not (shifted < 0).any():
        return np.full(len(score), 1.0 / len(score))
    low, high = -8.0, 8.0
    for _ in range(40):
        middle = 0.5 * (low + high)
        weights = np.exp(shifted / math.exp(middle))
        p = weights / weights.sum()
        if math.log(len(p)) + float(np.sum(p * np.log(np.maximum(p, 1e-300)))) > epsilon:
            low = middle
        else:
            high = middle
    weights = np.exp(shifted / math.exp(high))
    return weights / weights.sum()


def _loo_residuals(phi: np.ndarray, reward: np.ndarray) -> tuple[np.ndarray, float]:
    """Leave-one-out residuals of a ridge regression of `reward` on `phi`'s non-constant columns (standardised;
    the intercept unpenalised), the ridge of least leave-one-out error among 25 from 1e-2 n / 100 to 1e4 n / 100
    and infinity (the others' mean); returns the residuals and that ridge."""
    n = len(reward)
    centred = reward - reward.mean()
    best, chosen = centred * n / max(n - 1, 1), np.inf  # infinite ridge: each trial against the mean of the others
    columns = phi[:, phi.std(axis=0) > 1e-12]
    if n > 2 and columns.shape[1]:
        u, singular, _ = np.linalg.svd((columns - columns.mean(axis=0)) / columns.std(axis=0), full_matrices=False)
        projected = u.T @ centred
        for ridge in np.logspace(-2, 4, 25) * n / 100.0:
            shrink = singular**2 / (singular**2 + ridge)
            leverage = 1.0 / n + (u**2) @ shrink
            residual = (centred - u @ (shrink * projected)) / np.maximum(1.0 - leverage, 1e-6)
            if np.mean(residual**2) < np.mean(best**2):
                best, chosen = residual, float(ridge)
    return best, chosen
