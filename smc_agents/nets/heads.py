"""The policy super-layer: small Gaussian policies over the action manifold, and a parameter counter.

A policy here is any module whose `forward(features)` returns a `torch.distributions.Distribution`
with batch shape (N,) and event shape (latent_dim,) (`Independent(Normal)`), which is what
`smc_agents.policy_search.BanditPolicySearch` trains. Both heads start at the trajectory VAE's
prior N(0, I) (mean 0, standard deviation `exp(log_std_init)` = 1 by default), so the first trials
decode to trajectories like the training data.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn
from torch.distributions import Independent, Normal


def count_parameters(module: nn.Module, trainable_only: bool = True) -> int:
    """Number of scalar parameters of `module` (only those with requires_grad, unless `trainable_only=False`)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


class GaussianPolicy(nn.Module):
    """Base of the heads: a diagonal Gaussian from `mean_and_log_std(features)`, with the distribution and its helpers."""

    latent_dim: int
    min_log_std: float
    max_log_std: float

    def mean_and_log_std(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and (clamped) log standard deviation, each (N, latent_dim)."""
        raise NotImplementedError

    def distribution(self, features: torch.Tensor) -> Independent:
        """The policy at `features`: Independent(Normal(mean, std), 1), batch (N,), event (latent_dim,)."""
        mean, log_std = self.mean_and_log_std(features)
        return Independent(Normal(mean, log_std.exp()), 1)

    def forward(self, features: torch.Tensor) -> Independent:
        return self.distribution(features)

    def log_prob(self, features: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """(N,) log-density of `latents` (N, latent_dim) under the policy at `features`."""
        return self.distribution(features).log_prob(latents)

    def entropy(self, features: torch.Tensor) -> torch.Tensor:
        """(N,) entropy of the policy at `features`."""
        return self.distribution(features).entropy()


class GaussianHead(GaussianPolicy):
    """Features (N, in_features) -> a diagonal Gaussian over latents (N, latent_dim).

    The mean is an MLP (`hidden` layers, tanh; `hidden=()`: linear) whose last layer starts at zero.
    The log standard deviation is state-independent by default (one learnable vector, as in PPO);
    with `state_dependent_std=True` it is a second output of the last layer. Either way it is clamped
    to [min_log_std, max_log_std], so a policy search cannot collapse it to zero.
    """

    def __init__(self, in_features: int, latent_dim: int = 5, hidden: Sequence[int] = (32,), log_std_init: float = 0.0,
                 state_dependent_std: bool = False, min_log_std: float = -5.0, max_log_std: float = 2.0) -> None:
        super().__init__()
        self.in_features, self.latent_dim = int(in_features), int(latent_dim)
        self.state_dependent_std = bool(state_dependent_std)
        self.min_log_std, self.max_log_std = float(min_log_std), float(max_log_std)
        layers: list[nn.Module] = []
        previous = self.in_features
        for width in hidden:
            layers += [nn.Linear(previous, width), nn.Tanh()]
            previous = width
        self.body = nn.Sequential(*layers)
        self.out = nn.Linear(previous, latent_dim * (2 if state_dependent_std else 1))
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        if state_dependent_std:
            with torch.no_grad():
                self.out.bias[latent_dim:] = log_std_init
        else:
            self.log_std = nn.Parameter(torch.full((latent_dim,), float(log_std_init)))

    def mean_and_log_std(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and (clamped) log standard deviation, each (N, latent_dim)."""
        out = self.out(self.body(features))
        if self.state_dependent_std:
            mean, log_std = out.split(self.latent_dim, dim=-1)
        else:
            mean, log_std = out, self.log_std.expand_as(out)
        return mean, log_std.clamp(self.min_log_std, self.max_log_std)


class UnconditionalGaussian(GaussianPolicy):
    """A diagonal Gaussian that ignores its input: one learnable mean and log-std (one context, or no perception).

    `forward(features)` takes any (N, ...) tensor (e.g. `torch.zeros(N, 0)`) and returns a batch of N copies.
    """

    def __init__(self, latent_dim: int = 5, log_std_init: float = 0.0, min_log_std: float = -5.0, max_log_std: float = 2.0) -> None:
        super().__init__()
        self.latent_dim = int(latent_dim)
        self.min_log_std, self.max_log_std = float(min_log_std), float(max_log_std)
        self.mean = nn.Parameter(torch.zeros(latent_dim))
        self.log_std = nn.Parameter(torch.full((latent_dim,), float(log_std_init)))

    def mean_and_log_std(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = features.shape[0]
        return self.mean.expand(n, -1), self.log_std.clamp(self.min_log_std, self.max_log_std).expand(n, -1)


def polynomial_design(features: torch.Tensor, degree: int) -> torch.Tensor:
    """(N, F) -> (N, P): the features, with degree 2 also every product x_i x_j (i <= j), then a constant 1."""
    columns = [features]
    if degree == 2:
        rows, cols = torch.triu_indices(features.shape[-1], features.shape[-1])
        columns.append(features[:, rows] * features[:, cols])
    columns.append(torch.ones_like(features[:, :1]))
    return torch.cat(columns, dim=-1)


class PolynomialGaussianHead(GaussianPolicy):
    """Features (N, in_features) -> a diagonal Gaussian whose mean is linear in a polynomial design of the features.

    mean = polynomial_design(features, degree) @ weight, the weight starting at zero (the VAE prior's
    mean); one log standard deviation vector for all inputs. Linear in its parameters, so a weighted
    least-squares fit is its exact maximum-likelihood update (`smc_agents.policy_search.RewardWeightedRegression`).
    Degree 2 on the target's image point (u, v) has 6 design columns: 30 weights for a 5-D latent.
    """

    DEGREES = (1, 2)

    def __init__(self, in_features: int, latent_dim: int = 5, degree: int = 2, log_std_init: float = 0.0,
                 min_log_std: float = -5.0, max_log_std: float = 2.0) -> None:
        super().__init__()
        if degree not in self.DEGREES:
            raise ValueError(f"degree must be one of {self.DEGREES}, got {degree!r}")
        self.in_features, self.latent_dim, self.degree = int(in_features), int(latent_dim), int(degree)
        self.min_log_std, self.max_log_std = float(min_log_std), float(max_log_std)
        width = self.in_features + (self.in_features * (self.in_features + 1) // 2 if degree == 2 else 0) + 1
        self.weight = nn.Parameter(torch.zeros(width, latent_dim))
        self.log_std = nn.Parameter(torch.full((latent_dim,), float(log_std_init)))

    def design(self, features: torch.Tensor) -> torch.Tensor:
        """The design matrix (N, P) the mean is linear in."""
        return polynomial_design(features, self.degree)

    def mean_and_log_std(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.design(features) @ self.weight
        return mean, self.log_std.clamp(self.min_log_std, self.max_log_std).expand_as(mean)


def diagonal_gaussian_kl(mean_q: torch.Tensor, log_std_q: torch.Tensor, mean_p: torch.Tensor, log_std_p: torch.Tensor) -> torch.Tensor:
    """KL(q || p) of two diagonal Gaussians, in closed form, summed over the last dimension: (..., D) -> (...).

    sum_d [log(s_p / s_q) + (s_q^2 + (m_q - m_p)^2) / (2 s_p^2) - 1/2].
    """
    variance_ratio = torch.exp(2.0 * (log_std_q - log_std_p))
    scaled_gap = (mean_q - mean_p) ** 2 * torch.exp(-2.0 * log_std_p)
    return (log_std_p - log_std_q + 0.5 * (variance_ratio + scaled_gap) - 0.5).sum(dim=-1)
