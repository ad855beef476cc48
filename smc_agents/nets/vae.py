"""The motor-trajectory super-layer: a variational autoencoder over whole open-loop trajectories (thesis 4.3).

Its decoder is the generative model g(alpha) that maps a point alpha of the low-dimensional action
manifold to a trajectory (T, action_dim); policy search then samples alpha, not trajectories. The
layout follows the DPPT author's behaviour VAE (fully connected 512-256-128 both ways, latent 5,
beta annealed 0 -> 0.01), with the textbook Gaussian KL.

Loss scale (as in that VAE, so beta ~ 0.01 means the same thing): reconstruction is the mean squared
error per trajectory element in *normalised* units, the KL is summed over the latent dimensions;
both are averaged over the batch.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
import torch
from torch import nn


def gaussian_kl(mean: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, exp(log_var)) || N(0, I)) per row (..., D) -> (...): 0.5 * sum(exp(log_var) + mean^2 - 1 - log_var)."""
    return 0.5 * (log_var.exp() + mean ** 2 - 1.0 - log_var).sum(dim=-1)


def beta_staircase(beta_max: float = 0.01, steps: int = 20, epochs: int = 1, beta_min: float = 0.0) -> Callable[[int], float]:
    """The author's annealing: beta rises from `beta_min` to `beta_max` in `steps` equal steps spread over `epochs`.

    Epoch e (0-based) gets beta_min + (beta_max - beta_min) * min(steps, floor(e * steps / epochs)) / steps, so the
    first epochs train a plain autoencoder and beta_max is reached at the last step.
    """
    if steps < 1 or epochs < 1:
        raise ValueError(f"steps and epochs must be >= 1, got {steps!r}, {epochs!r}")

    def beta(epoch: int) -> float:
        return beta_min + (beta_max - beta_min) * min(steps, (epoch * steps) // epochs) / steps

    return beta


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for index in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[index], sizes[index + 1]))
        if index < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class TrajectoryVAE(nn.Module):
    """VAE over trajectories (N, T, action_dim) in action units, flattened to T * action_dim inputs.

    - Normalisation: per-element mean and standard deviation buffers (part of the state_dict), set by
      `fit_normalisation(trajectories)`; identity until then. The networks see normalised trajectories.
    - `encode(x) -> (mean, log_var)` of q(alpha | x); `decode(z) -> (N, T, action_dim)` in action units,
      **clipped** (hard clamp) to [low, high] = the action bounds (default [-1, 1]) after de-normalisation;
      the loss uses the unclipped decoder output, so clipping never stops a gradient in training.
    - `loss(x, beta) -> {"total", "reconstruction", "kl"}` (see the module docstring for the scale).
    """

    def __init__(self, horizon: int = 20, action_dim: int = 7, latent_dim: int = 5, hidden: Sequence[int] = (512, 256, 128),
                 low: float = -1.0, high: float = 1.0, min_std: float = 1e-2) -> None:
        super().__init__()
        if not low < high:
            raise ValueError(f"need low < high, got {low!r}, {high!r}")
        self.horizon, self.action_dim, self.latent_dim = int(horizon), int(action_dim), int(latent_dim)
        self.low, self.high, self.min_std = float(low), float(high), float(min_std)
        size = self.horizon * self.action_dim
        self.encoder = _mlp([size, *hidden])
        self.encoder.append(nn.ReLU())
        self.to_mean = nn.Linear(hidden[-1], latent_dim)
        self.to_log_var = nn.Linear(hidden[-1], latent_dim)
        self.decoder = _mlp([latent_dim, *reversed(hidden), size])
        self.register_buffer("data_mean", torch.zeros(self.horizon, self.action_dim))
        self.register_buffer("data_std", torch.ones(self.horizon, self.action_dim))

    @torch.no_grad()
    def fit_normalisation(self, trajectories: np.ndarray | torch.Tensor) -> None:
        """Set the normalisation from data (n, T, action_dim): per-element mean and std (floored at `min_std`)."""
        x = self._check(trajectories)
        self.data_mean.copy_(x.mean(dim=0))
        self.data_std.copy_(x.std(dim=0, unbiased=False).clamp(min=self.min_std))

    def _check(self, trajectories: np.ndarray | torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(trajectories, dtype=self.data_mean.dtype, device=self.data_mean.device)
        if x.dim() != 3 or x.shape[1:] != (self.horizon, self.action_dim):
            raise ValueError(f"trajectories must be (N, {self.horizon}, {self.action_dim}), got shape {tuple(x.shape)}")
        return x

    def normalise(self, trajectories: torch.Tensor) -> torch.Tensor:
        """(N, T, D) action units -> (N, T * D) normalised."""
        return ((trajectories - self.data_mean) / self.data_std).flatten(1)

    def denormalise(self, y: torch.Tensor) -> torch.Tensor:
        """(N, T * D) normalised -> (N, T, D) action units (not clipped)."""
        return y.reshape(-1, self.horizon, self.action_dim) * self.data_std + self.data_mean

    def encode(self, trajectories: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, T, D) action units -> mean and log-variance (N, latent_dim) of q(alpha | trajectory)."""
        h = self.encoder(self.normalise(self._check(trajectories)))
        return self.to_mean(h), self.to_log_var(h)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents (N, latent_dim) -> trajectories (N, T, D) in action units, clipped to [low, high]."""
        return self.denormalise(self.decoder(z)).clamp(self.low, self.high)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.decode(z)

    def loss(self, trajectories: np.ndarray | torch.Tensor, beta: float = 0.01,
             generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """{"total": reconstruction + beta * kl, "reconstruction", "kl"} on a batch (N, T, D), one reparameterised sample each."""
        x = self._check(trajectories)
        mean, log_var = self.encode(x)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        z = mean + (0.5 * log_var).exp() * noise
        reconstruction = ((self.decoder(z) - self.normalise(x)) ** 2).mean()
        kl = gaussian_kl(mean, log_var).mean()
        return {"total": reconstruction + beta * kl, "reconstruction": reconstruction, "kl": kl}

    @torch.no_grad()
    def reconstruct(self, trajectories: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Trajectories through the encoder's mean and the decoder: (N, T, D) action units, clipped."""
        mean, _ = self.encode(trajectories)
        return self.decode(mean)

    @torch.no_grad()
    def reconstruction_rmse(self, trajectories: np.ndarray | torch.Tensor) -> float:
        """Root-mean-square reconstruction error in action units (through the mean latent), over all elements."""
        x = self._check(trajectories)
        return float(((self.reconstruct(x) - x) ** 2).mean().sqrt())

    @torch.no_grad()
    def sample(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n trajectories (n, T, D) decoded from the prior N(0, I)."""
        z = torch.randn((n, self.latent_dim), generator=generator, dtype=self.data_mean.dtype, device=self.data_mean.device)
        return self.decode(z)


def fit_trajectory_vae(vae: TrajectoryVAE, trajectories: np.ndarray | torch.Tensor, epochs: int = 1000, batch_size: int = 64,
                       lr: float = 1e-3, beta: float | Callable[[int], float] | None = None, seed: int = 0,
                       progress: bool = False, fit_normalisation: bool = True) -> dict[str, list[float]]:
    """Train `vae` on trajectories (n, T, D) with Adam; returns the per-epoch history.

    `beta`: a constant, a function epoch -> beta, or None for `beta_staircase(0.01, 20, epochs)`. The run is
    deterministic on CPU given `seed` (one generator for the shuffles and the reparameterisation noise; the
    initial weights are the caller's). History keys, one entry per epoch: "total", "reconstruction", "kl"
    (batch means), "beta", and "rmse": the reconstruction error in action units on all the data at the epoch's end.
    """
    if fit_normalisation:
        vae.fit_normalisation(trajectories)
    data = vae._check(trajectories)
    schedule = beta_staircase(0.01, 20, epochs) if beta is None else (beta if callable(beta) else (lambda _epoch: float(beta)))
    generator = torch.Generator().manual_seed(seed)
    optimiser = torch.optim.Adam(vae.parameters(), lr=lr)
    history: dict[str, list[float]] = {key: [] for key in ("total", "reconstruction", "kl", "beta", "rmse")}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=epochs, desc="trajectory VAE")
    n = data.shape[0]
    vae.train()
    for epoch in range(epochs):
        b = float(schedule(epoch))
        sums = {"total": 0.0, "reconstruction": 0.0, "kl": 0.0}
        order = torch.randperm(n, generator=generator)
        batches = math.ceil(n / batch_size)
        for index in range(batches):
            losses = vae.loss(data[order[index * batch_size:(index + 1) * batch_size]], b, generator)
            optimiser.zero_grad()
            losses["total"].backward()
            optimiser.step()
            for key in sums:
                sums[key] += float(losses[key].detach())
        for key, value in sums.items():
            history[key].append(value / batches)
        history["beta"].append(b)
        history["rmse"].append(vae.reconstruction_rmse(data))
        if bar is not None:
            bar.set_postfix(rmse=f"{history['rmse'][-1]:.4f}", kl=f"{history['kl'][-1]:.3g}")
            bar.update()
    if bar is not None:
        bar.close()
    vae.eval()
    return history
