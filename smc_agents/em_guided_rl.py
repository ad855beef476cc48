"""EM guided reinforcement learning (thesis 4.4, equations 4.5 to 4.11 and figure 4.3; paper F).

A deep image policy pi_theta(alpha | o) (the perception super-layer's feature points, then a small
Gaussian head over the latent action alpha) is trained end to end from a few hundred bandit trials,
guided by a variational policy q(alpha | z) that sees the true task state z (the poses of the
task-relevant objects, `info["task_state"]`, known only in training). The trajectory VAE's decoder
(the behaviour super-layer, pretrained on the task's expert data and frozen) turns alpha into the
whole open-loop trajectory, as in the deep predictive policy (`smc_agents.dppt`), whose pretraining
this agent reuses. The loop of figure 4.3, after every `batch_trials` trials sampled with pi_theta:

1. **Reward model** p(r | alpha, z): a classifier over the trial's outcome category (the qualitative
   reward, or success), refitted to every trial so far. By default an ordinal one
   (`smc_agents.nets.reward.OrdinalClassifier`: the categories share one score, quadratic in alpha and
   z), which on development runs (ThrowBandit) learnt where a plain softmax MLP over the categories,
   fitted to a hundred trials, memorised them and guided q nowhere. A quadratic score puts the best
   alpha linear in z; `reward_state_degree=2` lets it bend with z (Screw's zoo entry).
2. **E-step** (equation 4.7): q minimises
   L_E = -E_q[log p(r >= target | alpha, z)] + kl_weight * KL(q(alpha | z) || pi_theta(alpha | o)),
   the expectation estimated with `e_samples` reparameterised samples through the reward model, the
   KL in closed form, on every trial's (z, o) pair; pi_theta is held fixed.
3. **M-step** (equations 4.9 to 4.11): pi_theta (the encoder and the head) minimises
   L_M = KL(q(alpha | z) || pi_theta(alpha | o)) on the trials' image-state pairs, plus
   det_weight * L_det + loc_weight * L_loc on the task's labeled images (`smc_envs.datasets`), which
   share the perception super-layer: L_det restores where each object class is (`SpatialDecoder` of
   class masks), L_loc regresses feature point m onto labeled object m (`keypoint_loss`).

With the auxiliary losses (the default) the perception starts pretrained on the labeled images, as
DPPT's does, and keeps training on them in every M-step; with `det_weight=loc_weight=0` (the
ablation) no labeled image is used: the encoder starts from its random initialisation and learns
from the trials alone. The variational policy never sees an image, and the image policy never sees
z: z is read from the env's reset info only while learning, never by `predict`.
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.type_aliases import MaybeCallback

from smc_agents.dppt import STATE_SCALE_FLOOR, DeepPredictivePolicy, as_hwc_images
from smc_agents.nets.heads import GaussianHead, diagonal_gaussian_kl
from smc_agents.nets.perception import ConvEncoder, LabeledImageSet, SpatialDecoder
from smc_agents.nets.reward import CategoryClassifier, OrdinalClassifier, fit_classifier
from smc_agents.policy_search import LatentSearch

SAVE_FORMAT = "smc_agents.EMGuidedRL/1"
OUTCOMES = ("qualitative", "success")
REWARD_KINDS = ("ordinal", "softmax")
MASK_SIZE = 32  # the detection decoder's class masks are MASK_SIZE x MASK_SIZE
# DeepPredictivePolicy's arguments that shape the pretraining, which this agent shares.
PRETRAINING_NAMES = (
    "task_id", "n_trajectories", "n_labeled", "data_seed", "data_dir", "data_jobs", "latent_dim", "vae_hidden", "vae_epochs",
    "vae_batch_size", "vae_lr", "vae_beta", "num_points", "perception_channels", "perception_epochs", "perception_batch_size",
    "perception_lr",
)
EM_NAMES = (
    "state_parts", "outcome", "num_categories", "target_category", "kl_weight", "det_weight", "loc_weight", "batch_trials",
    "e_steps", "e_samples", "e_lr", "m_steps", "m_batch_size", "m_lr", "reward_kind", "reward_hidden", "reward_state_degree",
    "reward_steps", "reward_lr", "reward_weight_decay", "variational_hidden", "policy_hidden", "policy_points", "log_std_init", "min_log_std",
)

# What each logger record means (the docs page is generated from this).
LOG_KEYS = {
    "rollout/ep_rew_mean": "mean trial reward over the last 100 trials (the qualitative category with reward_mode='qualitative')",
    "rollout/success_rate": "fraction of the last 100 trials that ended with info['is_success']",
    "time/trials": "bandit trials (episodes) so far",
    "time/total_timesteps": "environment steps so far (one per trial)",
    "time/time_elapsed": "seconds since this learn() call started",
    "em/iterations": "EM iterations so far (one per batch_trials trials)",
    "em/iteration_seconds": "seconds the last iteration's reward-model fit, E-step and M-step took (the trials not counted)",
    "em/total_seconds": "seconds all iterations so far took (the trials not counted)",
    "em/reward_loss": "the reward model's negative log-likelihood of every trial's category so far, after its fit",
    "em/e_log_likelihood": "E_q[log p(r >= target | alpha, z)] over the trials' states after the E-step",
    "em/e_kl": "KL(q || pi_theta) over the trials after the E-step (the trust region the E-step pays for)",
    "em/kl_weight": "the weight of the E-step's KL term",
    "em/m_kl": "KL(q || pi_theta) of the M-step's last batch (the supervised imitation loss, equation 4.9)",
    "em/m_detection": "the detection loss of the M-step's last labeled batch (0 without auxiliary losses)",
    "em/m_localisation": "the localisation loss of the M-step's last labeled batch (0 without auxiliary losses)",
    "em/det_weight": "the weight of the detection loss",
    "em/loc_weight": "the weight of the localisation loss",
    "em/std_mean": "mean standard deviation of pi_theta's latent Gaussian after the M-step",
}
STATS = tuple(key.split("/", 1)[1] for key in LOG_KEYS if key.startswith("em/"))


class ExpectationMaximisation(LatentSearch):
    """The trials kept so far and the three updates of figure 4.3 (reward model, E-step, M-step).

    Acting (`sample`, `act`) uses the image policy `policy` on the encoder's features. `add` keeps a
    trial; `iterate` runs one EM iteration on every kept trial. Random draws (the E-step's samples,
    the M-step's batches, the trials' latents) come from the search's own generator.
    """

    def __init__(self, encoder: ConvEncoder, policy: GaussianHead, variational: GaussianHead, reward_model: CategoryClassifier,
                 decoder: SpatialDecoder, *, policy_points: int | None, target_category: int, kl_weight: float, det_weight: float,
                 loc_weight: float, e_steps: int, e_samples: int, e_lr: float, m_steps: int, m_batch_size: int, m_lr: float,
                 reward_steps: int, reward_lr: float, reward_weight_decay: float, seed: int = 0) -> None:
        super().__init__(policy, seed)
        self.encoder, self.variational, self.reward_model, self.decoder = encoder, variational, reward_model, decoder
        self.policy_points, self.target_category = policy_points, int(target_category)
        self.kl_weight, self.det_weight, self.loc_weight = float(kl_weight), float(det_weight), float(loc_weight)
        self.e_steps, self.e_samples, self.m_steps, self.m_batch_size = int(e_steps), int(e_samples), int(m_steps), int(m_batch_size)
        self.reward_steps = int(reward_steps)
        self.reward_optimiser = torch.optim.Adam(reward_model.parameters(), lr=reward_lr, weight_decay=reward_weight_decay)
        self.e_optimiser = torch.optim.Adam(variational.parameters(), lr=e_lr)
        image_parameters = list(encoder.parameters()) + list(policy.parameters())
        if self.uses_labeled_images:
            image_parameters += list(decoder.parameters())
        self.m_optimiser = torch.optim.Adam(image_parameters, lr=m_lr)
        device = next(policy.parameters()).device
        self.state_mean = torch.zeros(variational.in_features, device=device)
        self.state_std = torch.ones(variational.in_features, device=device)
        self._images: list[torch.Tensor] = []
        self._states: list[torch.Tensor] = []
        self._latents: list[torch.Tensor] = []
        self._categories: list[int] = []
        self._new = 0
        self.iterations = 0
        self.total_seconds = 0.0

    @property
    def uses_labeled_images(self) -> bool:
        return self.det_weight > 0 or self.loc_weight > 0

    @property
    def pending(self) -> int:
        """Trials added since the last iteration."""
        return self._new

    @property
    def trials(self) -> int:
        return len(self._categories)

    def policy_features(self, points: torch.Tensor) -> torch.Tensor:
        """The image policy's input from the encoder's feature points (N, 2K): the first `policy_points` (None: all)."""
        return points if self.policy_points is None else points[:, : 2 * self.policy_points]

    def standardise(self, states: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Object states (N, Z) in their units -> the variational policy's and the reward model's input."""
        states = torch.as_tensor(np.asarray(states), dtype=torch.float32, device=self.state_mean.device)
        return (states - self.state_mean) / self.state_std

    def add(self, image: np.ndarray, state: torch.Tensor, latent: torch.Tensor, category: int) -> None:
        """Keep one trial: its first image (H, W, 3) uint8, standardised object state (Z,), latent (D,) and outcome category."""
        self._images.append(torch.as_tensor(np.ascontiguousarray(image)))
        self._states.append(state.detach().cpu())
        self._latents.append(latent.detach().cpu())
        self._categories.append(int(category))
        self._new += 1

    def _kept(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        device = self.state_mean.device
        return (torch.stack(self._images), torch.stack(self._states).to(device), torch.stack(self._latents).to(device),
                torch.as_tensor(self._categories, device=device))

    def log_likelihood(self, latents: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        """log p(r >= target | alpha, z) under the reward model, for latents (..., D) and states (..., Z)."""
        inputs = torch.cat([latents, states.expand(*latents.shape[:-1], states.shape[-1])], dim=-1)
        shape = inputs.shape[:-1]
        return self.reward_model.log_prob_at_least(inputs.reshape(-1, inputs.shape[-1]), self.target_category).reshape(shape)

    def e_step_loss(self, states: torch.Tensor, policy_mean: torch.Tensor, policy_log_std: torch.Tensor,
                    noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Equation 4.7 on the trials' states (N, Z), pi_theta's (N, D) Gaussians and standard-normal `noise` (S, N, D).

        Returns (loss, mean log-likelihood, mean KL): loss = -mean E_q[log p] + kl_weight * mean KL(q || pi_theta).
        """
        mean, log_std = self.variational.mean_and_log_std(states)
        latents = mean + log_std.exp() * noise  # (S, N, D): reparameterised samples of q
        log_likelihood = self.log_likelihood(latents, states).mean(dim=0)
        kl = diagonal_gaussian_kl(mean, log_std, policy_mean, policy_log_std)
        return (-log_likelihood + self.kl_weight * kl).mean(), log_likelihood.mean(), kl.mean()

    def m_step_loss(self, features: torch.Tensor, variational_mean: torch.Tensor, variational_log_std: torch.Tensor) -> torch.Tensor:
        """Equation 4.9: mean KL(q || pi_theta) of pi_theta at `features` (N, F) against q's (N, D) Gaussians."""
        mean, log_std = self.policy.mean_and_log_std(features)
        return diagonal_gaussian_kl(variational_mean, variational_log_std, mean, log_std).mean()

    def iterate(self, labeled: LabeledImageSet | None = None) -> dict[str, float]:
        """One EM iteration on every kept trial: the reward model, the E-step, the M-step. Returns the stats (STATS)."""
        if self.uses_labeled_images and labeled is None:
            raise ValueError("the auxiliary vision losses need the labeled images (det_weight or loc_weight > 0)")
        started = time.perf_counter()
        images, states, latents, categories = self._kept()
        n = images.shape[0]
        stats: dict[str, float] = {}
        # 1. The reward model on every trial so far.
        self.reward_model.train()
        stats["reward_loss"] = fit_classifier(self.reward_model, torch.cat([latents, states], dim=-1), categories,
                                              self.reward_optimiser, self.reward_steps)
        # 2. E-step: q against the reward model and the current image policy (held fixed).
        self.reward_model.requires_grad_(False)
        with torch.no_grad():
            policy_mean, policy_log_std = self.policy.mean_and_log_std(self._features_of(images))
        for _ in range(self.e_steps):
            noise = torch.randn((self.e_samples, n, latents.shape[1]), generator=self.generator).to(states.device)
            loss, log_likelihood, kl = self.e_step_loss(states, policy_mean, policy_log_std, noise)
            self.e_optimiser.zero_grad()
            loss.backward()
            self.e_optimiser.step()
        with torch.no_grad():
            noise = torch.randn((self.e_samples, n, latents.shape[1]), generator=self.generator).to(states.device)
            _, log_likelihood, kl = self.e_step_loss(states, policy_mean, policy_log_std, noise)
            variational_mean, variational_log_std = self.variational.mean_and_log_std(states)
        self.reward_model.requires_grad_(True)
        stats.update(e_log_likelihood=float(log_likelihood), e_kl=float(kl), kl_weight=self.kl_weight)
        # 3. M-step: the image policy (encoder and head) towards q, with the auxiliary vision losses.
        self.encoder.train()
        detection = localisation = kl = torch.zeros(())
        for _ in range(self.m_steps):
            index = torch.randint(0, n, (min(self.m_batch_size, n),), generator=self.generator)
            batch = images[index]
            if self.uses_labeled_images:
                labeled_index = torch.randint(0, len(labeled), (self.m_batch_size,), generator=self.generator)
                batch = torch.cat([batch, torch.as_tensor(labeled.images[labeled_index.numpy()])])
            points = self.encoder(batch)
            features = self.policy_features(points[: len(index)])
            device_index = index.to(states.device)
            loss = self.m_step_loss(features, variational_mean[device_index], variational_log_std[device_index])
            kl = loss.detach()
            if self.uses_labeled_images:
                detection, localisation = labeled.losses(points[len(index):], self.decoder, labeled_index)
                loss = loss + self.det_weight * detection + self.loc_weight * localisation
                detection, localisation = detection.detach(), localisation.detach()
            self.m_optimiser.zero_grad()
            loss.backward()
            self.m_optimiser.step()
        with torch.no_grad():
            _, log_std = self.policy.mean_and_log_std(self._features_of(images[:1]))
        stats.update(m_kl=float(kl), m_detection=float(detection), m_localisation=float(localisation), det_weight=self.det_weight,
                     loc_weight=self.loc_weight, std_mean=float(log_std.exp().mean()))
        self._new = 0
        self.iterations += 1
        seconds = time.perf_counter() - started
        self.total_seconds += seconds
        stats.update(iterations=self.iterations, iteration_seconds=seconds, total_seconds=self.total_seconds)
        return stats

    @torch.no_grad()
    def _features_of(self, images: torch.Tensor) -> torch.Tensor:
        """The image policy's features of many images, in chunks (evaluation mode)."""
        self.encoder.eval()
        return torch.cat([self.policy_features(self.encoder(images[start:start + 256])) for start in range(0, images.shape[0], 256)])

    def state_dict(self) -> dict[str, Any]:
        """Everything to resume exactly: the networks (the encoder is saved by the agent), optimisers, generator, trials, counters."""
        kept = list(self._kept()) if self._categories else []
        return {"policy": self.policy.state_dict(), "variational": self.variational.state_dict(),
                "reward_model": self.reward_model.state_dict(), "decoder": self.decoder.state_dict(),
                "reward_optimiser": self.reward_optimiser.state_dict(), "e_optimiser": self.e_optimiser.state_dict(),
                "m_optimiser": self.m_optimiser.state_dict(), "generator": self.generator.get_state(),
                "state_mean": self.state_mean.cpu(), "state_std": self.state_std.cpu(), "kept": [t.cpu() for t in kept],
                "new": self._new, "iterations": self.iterations, "total_seconds": self.total_seconds}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (loadable with `torch.load(weights_only=True)`)."""
        for name in ("policy", "variational", "reward_model", "decoder"):
            getattr(self, name).load_state_dict(state[name])
        for name in ("reward_optimiser", "e_optimiser", "m_optimiser"):
            getattr(self, name).load_state_dict(state[name])
        self.generator.set_state(state["generator"])
        self.state_mean = state["state_mean"].to(self.state_mean.device)
        self.state_std = state["state_std"].to(self.state_std.device)
        kept = state["kept"]
        if kept:
            images, states, latents, categories = kept
            self._images, self._states, self._latents = list(images), list(states), list(latents)
            self._categories = [int(c) for c in categories]
        else:
            self._images, self._states, self._latents, self._categories = [], [], [], []
        self._new, self.iterations, self.total_seconds = int(state["new"]), int(state["iterations"]), float(state["total_seconds"])


class EMGuidedRL(DeepPredictivePolicy):
    """EM guided RL with the Stable-Baselines3 surface (learn / predict / save / load, logger, callbacks).

    Args:
        env: a bandit env (`SMC/<Task>Bandit-v0`) with a pixel observation (obs_mode="pixels") whose reset info
            has `task_state` (every SMC task's does).
        state_parts: the parts of the task's `observation_structure` that make the variational policy's true
            state z (default: the task's `object_state_parts`, the poses of its task-relevant objects; Pour:
            the mug's place and shape).
        outcome: "qualitative" (the reward is the category 0 .. num_categories - 1: reward_mode="qualitative")
            or "success" (info["is_success"], two categories).
        num_categories: categories of the qualitative reward (the SMC tasks: 4, bad .. excellent).
        target_category: the E-step raises log p(r >= target_category) (default: the best category; with
            outcome="success": success).
        kl_weight: the weight of KL(q || pi_theta) in the E-step (equation 4.7: 1).
        det_weight, loc_weight: the weights of the auxiliary detection and localisation losses in the M-step
            (equation 4.10: 1 each); both 0: no labeled image is used and the perception is not pretrained.
        batch_trials: trials per EM iteration.
        e_steps, e_samples, e_lr: E-step: full-batch Adam steps, samples of q per state, step size.
        m_steps, m_batch_size, m_lr: M-step: Adam steps, trials (and as many labeled images) per step, step size.
        reward_kind: "ordinal" (`OrdinalClassifier`, cumulative logits on one score) or "softmax"
            (`CategoryClassifier`, one logit per category).
        reward_hidden, reward_steps, reward_lr, reward_weight_decay: the reward model's hidden layers (none: the
            score is quadratic in (alpha, z)) and its refit every iteration (full-batch Adam steps, step size, weight decay).
        reward_state_degree: with the ordinal quadratic score, 1: quadratic in (alpha, z), so the best alpha is
            linear in z; 2: quadratic in alpha with coefficients quadratic in z, so the best alpha can bend with z
            (`OrdinalClassifier`'s `state_degree`; Screw needs it).
        variational_hidden: q's hidden layers (tanh); q's spread is one learned vector.
        policy_hidden: pi_theta's head's hidden layers on the feature points.
        policy_points: the feature points pi_theta sees: the first `policy_points` (None: all). With the
            auxiliary losses, point m is tied to labeled object m (Pour: 0 the mug, 1 the bottle).
        log_std_init: both policies' initial log standard deviation (0: the VAE prior's spread).
        min_log_std: the floor of both policies' log standard deviation (keeps some exploration).
        pretrained: a `save_pretrained` file (DPPT's or this agent's, made with the same pretraining settings)
            to start from; without the auxiliary losses only its VAE is used. This agent's file also keeps the
            detection decoder the perception was pretrained with, so a run from it is the run that pretrained in
            process; from DPPT's file (which has none) the decoder starts fresh.
        seed, verbose, device: as in Stable-Baselines3 ("auto": CUDA when present; CPU is the tested default).
        _init_setup_model: SB3 convention: build the model in the constructor.
        **pretraining: DeepPredictivePolicy's pretraining arguments (PRETRAINING_NAMES: the expert and labeled data
            set, the VAE, the perception network).
    """

    save_format = SAVE_FORMAT
    hyperparameter_names = PRETRAINING_NAMES + EM_NAMES
    optional_pretrained = ("detection_decoder",)  # DPPT's pretraining files have none

    def __init__(
        self,
        env: gym.Env | Any,
        state_parts: Sequence[str] | None = None,
        outcome: str = "qualitative",
        num_categories: int = 4,
        target_category: int | None = None,
        kl_weight: float = 1.0,
        det_weight: float = 1.0,
        loc_weight: float = 1.0,
        batch_trials: int = 10,
        e_steps: int = 100,
        e_samples: int = 16,
        e_lr: float = 3e-3,
        m_steps: int = 50,
        m_batch_size: int = 32,
        m_lr: float = 1e-3,
        reward_kind: str = "ordinal",
        reward_hidden: Sequence[int] = (),
        reward_state_degree: int = 1,
        reward_steps: int = 200,
        reward_lr: float = 3e-3,
        reward_weight_decay: float = 1e-3,
        variational_hidden: Sequence[int] = (64, 64),
        policy_hidden: Sequence[int] = (64,),
        policy_points: int | None = None,
        log_std_init: float = 0.0,
        min_log_std: float = -3.0,
        pretrained: str | None = None,
        seed: int | None = None,
        verbose: int = 0,
        device: str = "auto",
        _init_setup_model: bool = True,
        **pretraining: Any,
    ) -> None:
        unknown = sorted(set(pretraining) - set(PRETRAINING_NAMES))
        if unknown:
            raise TypeError(f"{type(self).__name__} got unexpected arguments {unknown}; besides its own it takes {PRETRAINING_NAMES}")
        if outcome not in OUTCOMES:
            raise ValueError(f"outcome={outcome!r} is not accepted; accepted values: {OUTCOMES}")
        if reward_kind not in REWARD_KINDS:
            raise ValueError(f"reward_kind={reward_kind!r} is not accepted; accepted values: {REWARD_KINDS}")
        num_categories = 2 if outcome == "success" else int(num_categories)
        if num_categories < 2:
            raise ValueError(f"num_categories must be >= 2, got {num_categories!r}")
        target = num_categories - 1 if target_category is None else int(target_category)
        if not 1 <= target < num_categories:
            raise ValueError(f"target_category must be from 1 to num_categories - 1 ({num_categories - 1}), got {target_category!r}")
        bends = reward_state_degree == 2
        if reward_state_degree not in OrdinalClassifier.STATE_DEGREES or (bends and (reward_kind != "ordinal" or reward_hidden)):
            raise ValueError(f"reward_state_degree must be one of {OrdinalClassifier.STATE_DEGREES} (2 only with reward_kind='ordinal' "
                             f"and reward_hidden=()), got {reward_state_degree!r}")
        for name, value in (("kl_weight", kl_weight), ("det_weight", det_weight), ("loc_weight", loc_weight)):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        for name, value in (("batch_trials", batch_trials), ("e_samples", e_samples), ("m_batch_size", m_batch_size)):
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        super().__init__(env, perception="image", behaviour="vae", policy_points=policy_points, policy_hidden=policy_hidden,
                         log_std_init=log_std_init, batch_trials=batch_trials, pretrained=pretrained, seed=seed, verbose=verbose,
                         device=device, _init_setup_model=False, **pretraining)
        values = dict(
            state_parts=None if state_parts is None else tuple(state_parts), outcome=outcome, num_categories=num_categories,
            target_category=target_category, kl_weight=float(kl_weight), det_weight=float(det_weight), loc_weight=float(loc_weight),
            e_steps=int(e_steps), e_samples=int(e_samples), e_lr=float(e_lr), m_steps=int(m_steps), m_batch_size=int(m_batch_size),
            m_lr=float(m_lr), reward_hidden=tuple(reward_hidden), reward_state_degree=int(reward_state_degree), reward_steps=int(reward_steps),
            reward_lr=float(reward_lr), reward_weight_decay=float(reward_weight_decay), reward_kind=reward_kind,
            variational_hidden=tuple(variational_hidden), min_log_std=float(min_log_std),
        )
        for name, value in values.items():
            setattr(self, name, value)
        self._dataset: dict[str, np.ndarray] | None = None
        self.labeled: LabeledImageSet | None = None
        if _init_setup_model:
            self._setup_model()

    # ---- set-up -------------------------------------------------------------------------------------
    @property
    def uses_labeled_images(self) -> bool:
        """Whether the auxiliary vision losses are on (then the perception is also pretrained on the labeled images)."""
        return self.det_weight > 0 or self.loc_weight > 0

    def _object_state_index(self) -> np.ndarray:
        """The entries of `info["task_state"]` that make z (`state_parts` of the task's observation_structure)."""
        task = self._task()
        parts = self.state_parts if self.state_parts is not None else tuple(getattr(task, "object_state_parts", ()))
        slices = task.observation_slices
        if not parts:
            raise ValueError(f"{type(task).__name__} declares no object_state_parts: pass state_parts, from {tuple(slices)}")
        unknown = [part for part in parts if part not in slices]
        if unknown:
            raise ValueError(f"state_parts {unknown} are not parts of the task state; accepted values: {tuple(slices)}")
        size = sum(task.observation_structure.values())
        return np.concatenate([np.arange(size)[slices[part]] for part in parts])

    def _setup_policy(self, feature_dim: int, search_dim: int) -> None:
        """The image policy pi_theta, the variational policy q, the reward model and the detection decoder."""
        self.object_index = self._object_state_index()
        state_dim = len(self.object_index)
        self.policy_head = GaussianHead(feature_dim, search_dim, hidden=self.policy_hidden, log_std_init=self.log_std_init,
                                        min_log_std=self.min_log_std).to(self.device)
        self.variational_policy = GaussianHead(state_dim, search_dim, hidden=self.variational_hidden, log_std_init=self.log_std_init,
                                               min_log_std=self.min_log_std).to(self.device)
        if self.reward_kind == "ordinal":
            self.reward_model = OrdinalClassifier(search_dim + state_dim, self.num_categories, self.reward_hidden, state_features=state_dim,
                                                  state_degree=self.reward_state_degree).to(self.device)
        else:
            self.reward_model = CategoryClassifier(search_dim + state_dim, self.num_categories, self.reward_hidden).to(self.device)
        num_classes = max(len(getattr(self._task(), "label_classes", ())), 1)
        self.detection_decoder = SpatialDecoder(self.num_points, out_shape=(num_classes, MASK_SIZE, MASK_SIZE)).to(self.device)
        target = self.num_categories - 1 if self.target_category is None else self.target_category
        self.searcher: ExpectationMaximisation = ExpectationMaximisation(
            self.encoder, self.policy_head, self.variational_policy, self.reward_model, self.detection_decoder,
            policy_points=self.policy_points, target_category=target, kl_weight=self.kl_weight, det_weight=self.det_weight,
            loc_weight=self.loc_weight, e_steps=self.e_steps, e_samples=self.e_samples, e_lr=self.e_lr, m_steps=self.m_steps,
            m_batch_size=self.m_batch_size, m_lr=self.m_lr, reward_steps=self.reward_steps, reward_lr=self.reward_lr,
            reward_weight_decay=self.reward_weight_decay, seed=self._base_seed)
        self._data_ready = False

    def _frozen_modules(self) -> tuple[torch.nn.Module | None, ...]:
        """Only the behaviour super-layer is frozen: the M-step trains the perception."""
        return (self.vae,)

    def _detection_decoder(self, labeled: LabeledImageSet) -> SpatialDecoder:
        """The perception is pretrained with the decoder the M-steps go on training."""
        return self.detection_decoder

    def _pretrained_modules(self) -> dict[str, torch.nn.Module]:
        """DPPT's, and with the auxiliary losses the detection decoder the perception was pretrained with (the M-steps go on
        training it: a run from a saved pretraining must start where a run that pretrained in process does)."""
        modules = super()._pretrained_modules()
        if self.uses_labeled_images:
            modules["detection_decoder"] = self.detection_decoder
        return modules

    def _labeled_images(self, data: dict[str, np.ndarray], num_classes: int | None = None) -> LabeledImageSet:
        """The labeled images with one mask per class the task declares (kept: every M-step uses them)."""
        if self.labeled is None:
            self.labeled = super()._labeled_images(data, num_classes=self.detection_decoder.out_shape[0])
        return self.labeled

    def load_dataset(self, progress: bool = False) -> dict[str, np.ndarray]:
        """The pretraining data set (read once per agent: the M-steps go on using its labeled images)."""
        if self._dataset is None:
            self._dataset = super().load_dataset(progress=progress)
        return self._dataset

    def _prepare_training_data(self, progress: bool) -> None:
        """Before the first trials: the standardisation of z (from the data set's task states) and the labeled images."""
        if self._data_ready:
            return
        data = self.load_dataset(progress=progress)
        if self.searcher.iterations == 0 and not self.searcher.trials:  # a loaded agent keeps its saved scaling
            states = data["task_states"][:, self.object_index]
            self.searcher.state_mean = torch.as_tensor(states.mean(axis=0), dtype=torch.float32, device=self.device)
            self.searcher.state_std = torch.as_tensor(np.maximum(states.std(axis=0), STATE_SCALE_FLOOR), dtype=torch.float32,
                                                      device=self.device)
        if self.uses_labeled_images:
            self._labeled_images(data)
        self._data_ready = True

    # ---- learning ----------------------------------------------------------------------------------------
    def _decision_state(self) -> torch.Tensor:
        """z of the trial about to run: the object parts of the reset info's task_state, standardised (training only)."""
        venv = self.env.unwrapped if hasattr(self.env, "unwrapped") else self.env
        info = venv.reset_infos[0]
        if "task_state" not in info:
            raise ValueError("EMGuidedRL needs info['task_state'] in the env's reset info (the SMC tasks give it)")
        return self.searcher.standardise(np.asarray(info["task_state"])[self.object_index][None])[0]

    def _category(self, reward: float, info: dict[str, Any]) -> int:
        """The trial's outcome category from its reward (outcome="qualitative") or info["is_success"]."""
        if self.outcome == "success":
            return int(bool(info.get("is_success", False)))
        category = int(round(float(reward)))
        if abs(float(reward) - category) > 1e-6 or not 0 <= category < self.num_categories:
            raise ValueError(f"outcome='qualitative' needs a category reward 0 .. {self.num_categories - 1} "
                             f"(make the bandit with reward_mode='qualitative', or use outcome='success'); got {reward!r}")
        return category

    def learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 10,
        tb_log_name: str = "EMGuidedRL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> "EMGuidedRL":
        """Pretrain if needed (not counted), then `total_timesteps` bandit trials, an EM iteration after every `batch_trials`."""
        if not self.is_pretrained:
            self.pretrain(progress_bar=progress_bar)
        self._prepare_training_data(progress_bar)
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    def _trial(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """One trial sampled with the image policy, kept with its true object state; an EM iteration when a batch is full."""
        state = self._decision_state()
        features = self.features(obs)
        latents, _ = self.searcher.sample(features)
        new_obs, rewards, dones, infos = self.env.step(self.trajectories(latents))
        self.searcher.add(as_hwc_images(obs)[0], state, latents[0], self._category(rewards[0], infos[0]))
        if self.searcher.pending >= self.batch_trials:
            self._last_search_stats = self.searcher.iterate(self.labeled)
        return new_obs, rewards, dones, infos

    def _log_search_stats(self) -> None:
        for key in STATS:
            if key in self._last_search_stats:
                self.logger.record(f"em/{key}", self._last_search_stats[key])

    @staticmethod
    def _upgrade_hyperparameters(saved: dict[str, Any]) -> None:
        """Nothing to fill in: this is the first version of the file format."""
