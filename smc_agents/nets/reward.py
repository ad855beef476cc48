"""The reward model p(r | alpha, z) of EM guided RL: a classifier over a trial's outcome categories.

The qualitative terminal reward is a category (0 bad .. K-1 best, `reward_mode="qualitative"`), or
success / failure; the classifier predicts its distribution from the latent action and the true
task state (thesis 4.4: "the expectation term is estimated by modeling the reward probability").
`log_prob_at_least(inputs, k)` is log P(r >= k), the likelihood the E-step raises.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from smc_agents.nets.heads import polynomial_design


class CategoryClassifier(nn.Module):
    """Inputs (N, in_features) -> logits (N, num_categories): an MLP (`hidden` layers, tanh)."""

    def __init__(self, in_features: int, num_categories: int, hidden: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        if num_categories < 2:
            raise ValueError(f"num_categories must be >= 2, got {num_categories!r}")
        self.in_features, self.num_categories = int(in_features), int(num_categories)
        sizes = [self.in_features, *hidden]
        layers: list[nn.Module] = []
        for index in range(len(sizes) - 1):
            layers += [nn.Linear(sizes[index], sizes[index + 1]), nn.Tanh()]
        layers.append(nn.Linear(sizes[-1], self.num_categories))
        self.net = nn.Sequential(*layers)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.net(inputs)

    def probabilities(self, inputs: torch.Tensor) -> torch.Tensor:
        """(N, num_categories) predicted probabilities of the categories."""
        return torch.softmax(self(inputs), dim=-1)

    def log_prob_at_least(self, inputs: torch.Tensor, category: int) -> torch.Tensor:
        """(N,) log P(r >= category | inputs)."""
        log_probs = torch.log_softmax(self(inputs), dim=-1)
        return torch.logsumexp(log_probs[..., category:], dim=-1)

    def loss(self, inputs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Mean cross-entropy of the categories `labels` (N,) (integers 0 .. num_categories - 1)."""
        return F.cross_entropy(self(inputs), labels)


def fit_classifier(model: CategoryClassifier, inputs: torch.Tensor, labels: torch.Tensor, optimiser: torch.optim.Optimizer,
                   steps: int) -> float:
    """`steps` full-batch steps of cross-entropy on (inputs, labels), from the model's current weights; the last loss."""
    loss = torch.zeros(())
    for _ in range(steps):
        loss = model.loss(inputs, labels)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return float(loss.detach())


class OrdinalClassifier(nn.Module):
    """Ordered categories by cumulative logits: P(r >= k | x) = sigmoid(s(x) - c_k) for k = 1 .. K-1, c_1 <= c_2 <= ...

    The score s(x) is quadratic in the inputs (`polynomial_design` of degree 2, `hidden=()`: a success
    region shaped like an ellipsoid around the best action for each state, with few parameters to fit
    from a few hundred trials) or an MLP (`hidden` layers, tanh). Every category shares the score, so
    trials of any outcome teach where the better ones lie.

    A quadratic score puts the best action a linear function of the state. With `state_degree=2` the
    last `state_features` inputs are the state z, and the score is quadratic in the action with
    coefficients quadratic in z: s = c(z) + b(z) . a + a' P a, so the best action -P^-1 b(z) / 2 bends
    with the state (Screw's best latent is quadratic in the cap's place: a linear map of it, fitted
    to the expert's latents, seats 8 of 60 held-out caps, a quadratic one 55).
    """

    STATE_DEGREES = (1, 2)

    def __init__(self, in_features: int, num_categories: int, hidden: Sequence[int] = (), state_features: int = 0,
                 state_degree: int = 1) -> None:
        super().__init__()
        if num_categories < 2:
            raise ValueError(f"num_categories must be >= 2, got {num_categories!r}")
        if state_degree not in self.STATE_DEGREES:
            raise ValueError(f"state_degree must be one of {self.STATE_DEGREES}, got {state_degree!r}")
        if state_degree == 2 and (hidden or not 0 < state_features < in_features):
            raise ValueError("state_degree=2 needs the quadratic score (hidden=()) and 0 < state_features < in_features, "
                             f"got hidden={tuple(hidden)!r}, state_features={state_features!r}, in_features={in_features!r}")
        self.in_features, self.num_categories, self.hidden = int(in_features), int(num_categories), tuple(hidden)
        self.state_features, self.state_degree = int(state_features), int(state_degree)
        if self.state_degree == 2:
            actions, states = self.in_features - self.state_features, self.state_features
            state_terms = states + states * (states + 1) // 2 + 1  # polynomial_design(z, 2), its constant last
            self.score_net = nn.Linear(state_terms - 1 + actions * state_terms + actions * (actions + 1) // 2, 1)
        elif self.hidden:
            sizes = [self.in_features, *self.hidden]
            layers: list[nn.Module] = []
            for index in range(len(sizes) - 1):
                layers += [nn.Linear(sizes[index], sizes[index + 1]), nn.Tanh()]
            layers.append(nn.Linear(sizes[-1], 1))
            self.score_net: nn.Module = nn.Sequential(*layers)
        else:
            width = self.in_features + self.in_features * (self.in_features + 1) // 2
            self.score_net = nn.Linear(width, 1)  # the design's constant column is the thresholds' job
        self.first_threshold = nn.Parameter(torch.zeros(()))
        self.threshold_gaps = nn.Parameter(torch.zeros(self.num_categories - 2))

    def score(self, inputs: torch.Tensor) -> torch.Tensor:
        """(N,) the score s(x): the higher, the better the predicted outcome."""
        if self.hidden:
            return self.score_net(inputs).squeeze(-1)
        if self.state_degree == 2:
            return self.score_net(self._state_quadratic_design(inputs)).squeeze(-1)
        return self.score_net(polynomial_design(inputs, 2)[..., :-1]).squeeze(-1)

    def _state_quadratic_design(self, inputs: torch.Tensor) -> torch.Tensor:
        """(N, F) -> the terms of s = c(z) + b(z) . a + a' P a: z's monomials to degree 2, a times each of them and 1, a_i a_j."""
        actions, states = inputs[:, : -self.state_features], inputs[:, -self.state_features:]
        state_terms = polynomial_design(states, 2)
        rows, cols = torch.triu_indices(actions.shape[-1], actions.shape[-1])
        mixed = (actions[:, :, None] * state_terms[:, None, :]).reshape(inputs.shape[0], -1)
        return torch.cat([state_terms[:, :-1], mixed, actions[:, rows] * actions[:, cols]], dim=-1)

    def thresholds(self) -> torch.Tensor:
        """(K-1,) c_1 <= .. <= c_{K-1}."""
        gaps = torch.nn.functional.softplus(self.threshold_gaps)
        return self.first_threshold + torch.cat([torch.zeros(1, device=gaps.device), torch.cumsum(gaps, 0)])

    def log_prob_at_least(self, inputs: torch.Tensor, category: int) -> torch.Tensor:
        """(N,) log P(r >= category | inputs)."""
        if category <= 0:
            return torch.zeros(inputs.shape[0], device=inputs.device)
        return F.logsigmoid(self.score(inputs) - self.thresholds()[category - 1])

    def probabilities(self, inputs: torch.Tensor) -> torch.Tensor:
        """(N, num_categories) predicted probabilities of the categories."""
        at_least = torch.sigmoid(self.score(inputs)[:, None] - self.thresholds()[None])  # (N, K-1)
        ones, zeros = torch.ones_like(at_least[:, :1]), torch.zeros_like(at_least[:, :1])
        return torch.cat([ones, at_least], dim=1) - torch.cat([at_least, zeros], dim=1)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """(N, num_categories) log-probabilities of the categories."""
        return torch.log(self.probabilities(inputs).clamp(min=1e-12))

    def loss(self, inputs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Mean negative log-likelihood of the categories `labels` (N,)."""
        return F.nll_loss(self(inputs), labels)
