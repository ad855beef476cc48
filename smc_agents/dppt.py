"""The deep predictive policy (DPPT, thesis chapter 4, paper E): perception, policy and behaviour super-layers.

One decision per episode, on a bandit env (`SMC/<Task>Bandit-v0`): the image goes through the
**perception** super-layer (a conv encoder ending in a spatial soft-argmax: feature points), the
**policy** super-layer maps the feature points to a Gaussian over a low-dimensional latent
action, and the **behaviour** super-layer (the decoder of a trajectory VAE) turns the latent into
the whole open-loop `T x action_dim` trajectory. Perception and behaviour are pretrained on
simulated data (the task's scripted expert, `smc_envs.experts`, and its labeled images,
`smc_envs.datasets`) and then frozen; the trials train only the small policy, by bandit policy
search on the task's terminal reward (the qualitative category with `reward_mode="qualitative"`):
by default contextual REPS (`smc_agents.policy_search.ContextualREPS`: every trial so far refits a
policy quadratic in the target's feature point, each weighted against what its context usually
gets), plain reward-weighted regression (`search="rwr"`, `RewardWeightedRegression`), or
PPO-style clipped updates (`search="ppo"`, `BanditPolicySearch`). The latent turns a
search over 140 numbers into a search over 5: paper E's 180 trials rest on that
(docs/benchmarks.md says what this implementation reaches).

Ablations (the same class): `behaviour="raw"` searches the raw trajectory space directly (no
VAE), and `perception="state"` replaces the image by the state observation (make the bandit with
`obs_mode="state"`): the upper bound of what a perfect perception could give.

Pretraining is a step of its own (`pretrain`), with its own artefact (`save_pretrained`,
`load_pretrained`, or the `pretrained=` argument), so policy-search runs can share it and its time
is reported apart (`pretraining_seconds`).
"""

from __future__ import annotations

import json
import os
import time
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.type_aliases import MaybeCallback

from smc_agents.base import SMCAlgorithm
from smc_agents.nets.heads import GaussianHead, PolynomialGaussianHead, count_parameters
from smc_agents.nets.perception import ConvEncoder, LabeledImageSet, SpatialDecoder
from smc_agents.nets.vae import TrajectoryVAE, beta_staircase, fit_trajectory_vae
from smc_agents.policy_search import (REPS_BASELINES, SPREAD_SCHEDULES, BanditPolicySearch, ContextualREPS, RewardModelSearch,
                                      RewardWeightedRegression)

SAVE_FORMAT = "smc_agents.DeepPredictivePolicy/1"
PRETRAINED_FORMAT = "smc_agents.DeepPredictivePolicy.pretrained/1"
PERCEPTIONS = ("image", "state")
BEHAVIOURS = ("vae", "raw")
SEARCHES = ("rwr", "reps", "model", "ppo")
DEVICES = ("auto", "cpu", "cuda")
STATE_SCALE_FLOOR = 0.05  # perception="state": the smallest spread a state part is divided by (its units: rad, m, ...)
DEFAULT_DATA_DIR = os.path.join(os.path.expanduser("~"), ".cache", "smc_gym", "datasets")

# What each logger record means (the docs page is generated from this).
LOG_KEYS = {
    "rollout/ep_rew_mean": "mean trial reward over the last 100 trials (the qualitative category with reward_mode='qualitative')",
    "rollout/success_rate": "fraction of the last 100 trials that ended with info['is_success']",
    "time/trials": "bandit trials (episodes) so far",
    "time/total_timesteps": "environment steps so far (one per trial)",
    "time/time_elapsed": "seconds since this learn() call started",
    "search/reward_mean": "mean reward of the last policy-search batch",
    "search/approx_kl": "approximate KL between the policy before and after the last update (search='ppo')",
    "search/best_reward": "the best trial reward so far (search='rwr', 'reps' or 'model')",
    "search/effective_trials": "effective number of trials the last reward-weighted fit rested on (search='rwr' or 'reps'; 'model': the trials the model rests on)",
    "search/temperature": "REPS's temperature of the last update: the weights are exp((r - V(features)) / temperature) (search='reps')",
    "search/model_noise_std": "the reward model's fitted noise standard deviation at the last update (search='model')",
    "search/std_mean": "mean standard deviation of the latent-action Gaussian after the last update",
    "search/updates": "policy updates so far",
}
HYPERPARAMETERS = (
    "perception", "behaviour", "task_id", "n_trajectories", "n_labeled", "data_seed", "data_dir", "data_jobs",
    "latent_dim", "vae_hidden", "vae_epochs", "vae_batch_size", "vae_lr", "vae_beta",
    "num_points", "policy_points", "state_parts", "perception_channels", "perception_epochs", "perception_batch_size", "perception_lr",
    "search", "policy_degree", "rwr_beta", "rwr_ridge", "reps_epsilon", "reps_baseline", "std_end", "std_decay_trials", "std_schedule",
    "model_samples", "model_epsilon", "model_select", "model_kappa",
    "policy_hidden", "log_std_init", "learning_rate", "clip", "n_epochs", "batch_trials", "target_kl", "entropy_coef",
)


def resolve_device(device: str | torch.device) -> torch.device:
    """SB3's meaning: "auto" is CUDA when present, else the CPU."""
    name = str(device)
    if name not in DEVICES and not name.startswith("cuda:"):
        raise ValueError(f"device={device!r} is not accepted; accepted values: {DEVICES} or 'cuda:N'")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def as_hwc_images(observation: np.ndarray) -> np.ndarray:
    """A batch of image observations as (N, H, W, 3): channels-first ones (SB3's VecTransposeImage) are moved back."""
    images = np.asarray(observation)
    return np.ascontiguousarray(np.moveaxis(images, -3, -1)) if images.shape[-1] != 3 else images


def task_id_of(env: Any) -> str:
    """The episodic task id of a bandit env (`SMC/ThrowBandit-v0` -> `SMC/Throw-v0`), from its spec."""
    spec = getattr(env, "spec", None)
    if spec is None and hasattr(env, "envs"):  # a VecEnv of one
        spec = getattr(env.envs[0], "spec", None)
    if spec is None or not spec.id.endswith("Bandit-v0"):
        raise ValueError("task_id is needed: the env is not a registered SMC/<Task>Bandit-v0 (its spec says "
                         f"{getattr(spec, 'id', None)!r})")
    return spec.id[: -len("Bandit-v0")] + "-v0"


class DeepPredictivePolicy(SMCAlgorithm):
    """DPPT with the Stable-Baselines3 surface (learn / predict / save / load, logger, callbacks).

    Args:
        env: a bandit env (`SMC/<Task>Bandit-v0`, one (T, action_dim) trajectory per episode) with a
            pixel observation (perception="image") or a 1-D state (perception="state").
        perception: "image" (the conv encoder with spatial soft-argmax) or "state" (the state observation, standardised).
        behaviour: "vae" (search over the trajectory VAE's latent) or "raw" (search over the whole trajectory).
        task_id: the episodic id whose expert makes the pretraining data (default: from the env's spec).
        n_trajectories: expert trajectories for the VAE.
        n_labeled: labeled images for the perception.
        data_seed: seed of the pretraining data set (`smc-envs dataset --seed`).
        data_dir: where data sets are cached (default ~/.cache/smc_gym/datasets; reused when present).
        data_jobs: processes that write the data set.
        latent_dim: the latent action's size (the thesis's code: 5).
        vae_hidden: the VAE's hidden layers (the decoder mirrors them).
        vae_epochs, vae_batch_size, vae_lr: VAE training.
        vae_beta: the KL weight the staircase schedule ends at.
        num_points: feature points of the perception.
        policy_points: the feature points the policy sees: the first `policy_points` (None: all). Point m is
            trained to the centre of labeled object m, and object 0 is the task's target (Throw: the red bin;
            Screw: the cap; Pour: the mug), so the default 1 gives the policy the target's image position.
            The free points carry the scene's other variation, which the few trials cannot tell from noise
            (a development run on Throw: 0% excellent after 180 trials with all 16 points, 32-42% with the first).
        state_parts: perception="state": the parts of the env's `observation_structure` the policy sees
            (for instance `("target",)`; None: the whole state observation).
        perception_channels: the encoder's conv channels.
        perception_epochs, perception_batch_size, perception_lr: perception training.
        search: "reps" (the default since 2026-12-22; `ContextualREPS`: every trial so far refits a
            `PolynomialGaussianHead`, each weighted by contextual REPS against a baseline for its context within
            a KL bound, the exploration spread on a schedule), "model" (`RewardModelSearch`: the same head and
            schedule, refitted through a GP model of the reward, which also picks each trial's latent), "rwr"
            (`RewardWeightedRegression`: the same fit and schedule, each trial weighted against the best reward
            anywhere; the default before) or "ppo" (`BanditPolicySearch`, PPO's clipped update of a
            `GaussianHead`). On ThrowBandit from pixels after
            180 trials (benchmarks/dppt_throw.py, held-out targets, 24 runs: 8 search seeds on each of 3
            pretrainings): 73% excellent with "model", 64% with "reps", 60% with its dual baseline, 45% with "rwr",
            30% with "ppo";
            on HandEyeReachBandit (benchmarks/dppt_hand_eye.py, the same 24 runs) 68% within 9 px with "reps",
            67% with "model", 64% with its dual baseline, 61% with "rwr", 53% with "ppo".
        model_samples, model_epsilon, model_select, model_kappa: search="model" (`RewardModelSearch`: a GP of the
            reward over features x latent, fitted to every trial so far; per context `model_samples` candidate latents
            scored by it, weighted within a KL bound `model_epsilon` from uniform, the head regressed onto their
            weighted means; each trial the best of `model_select` policy draws by the model's mean + `model_kappa`
            standard deviations). Over the same 24 held-out ThrowBandit runs as below: 73% [67, 78] excellent, 9 runs at
            80% or more, +8 points [+1, +15] against "reps" run for run (benchmarks/dppt_throw.py, variant `model`);
            on HandEyeReachBandit level with it (67% [63, 71], -1 point [-8, +7]). Not the default: it gains on one
            of the two bandits, and on ScrewBandit from the true state (two development runs of 300 trials, 2026-12-25,
            evaluation seeds 700000-) it seated 2% and 12% of the caps against 40% and 10% with "reps", its GP over
            4 state + 5 latent inputs taking minutes where "reps" takes seconds.
        policy_degree, rwr_ridge, std_end, std_decay_trials: search="rwr", "reps" or "model": the head's polynomial
            degree (1 or 2), the ridge towards the previous weights, and the spread's schedule from
            exp(log_std_init) to `std_end` over `std_decay_trials` trials.
        std_schedule: search="rwr", "reps" or "model": what the spread's schedule counts: "progress" (the default since
            2026-12-24: only batches whose mean reward matched the best so far, so the spread stays wide while the
            trials stall; see `RewardWeightedRegression`) or "trials" (every trial; the default before). Over 24
            held-out runs each: ThrowBandit 64% against 58% excellent, HandEyeReachBandit 68% against 63% good.
        rwr_beta: search="rwr": the reward weights' exp(beta (r - r_max)).
        reps_epsilon: search="reps": the KL bound (nats) between the reweighted and the sampled trials.
        reps_baseline: search="reps": "loo" (a ridge regression of the rewards on the head's design, each
            trial against its leave-one-out prediction) or "dual" (REPS's own linear baseline, fitted by its
            dual: it absorbs the rewards when the design has many terms). See `ContextualREPS`.
        policy_hidden: search="ppo": the policy head's hidden layers.
        log_std_init: the latent Gaussian's initial log standard deviation (0: the VAE prior's spread).
        batch_trials: trials per policy update (every search).
        learning_rate, clip, n_epochs, target_kl, entropy_coef: search="ppo" (`BanditPolicySearch`: Adam
            step size, PPO clip range, epochs per batch, early stop of a batch's epochs, entropy bonus).
        pretrained: a `save_pretrained` file to start from instead of pretraining.
        seed: seed of the networks' initialisation, the data shuffles and the trials' sampling.
        verbose: 0 silent, 1 logs every `log_interval` trials and pretraining progress.
        device: "auto" (CUDA when present), "cpu" or "cuda"; CPU is the tested default.
        _init_setup_model: SB3 convention: build the model in the constructor.
    """

    save_format = SAVE_FORMAT
    hyperparameter_names = HYPERPARAMETERS
    policy_aliases: dict[str, Any] = {}
    optional_pretrained: tuple[str, ...] = ()  # `_pretrained_modules` a pretraining file may lack (they then keep their start)

    def __init__(
        self,
        env: gym.Env | Any,
        perception: str = "image",
        behaviour: str = "vae",
        task_id: str | None = None,
        n_trajectories: int = 5000,
        n_labeled: int = 2000,
        data_seed: int = 0,
        data_dir: str | None = None,
        data_jobs: int = 1,
        latent_dim: int = 5,
        vae_hidden: Sequence[int] = (512, 256, 128),
        vae_epochs: int = 300,
        vae_batch_size: int = 128,
        vae_lr: float = 1e-3,
        vae_beta: float = 0.001,
        num_points: int = 16,
        policy_points: int | None = 1,
        state_parts: Sequence[str] | None = None,
        perception_channels: Sequence[int] = (32, 32, 16),
        perception_epochs: int = 20,
        perception_batch_size: int = 64,
        perception_lr: float = 1e-3,
        search: str = "reps",
        policy_degree: int = 2,
        rwr_beta: float = 4.0,
        rwr_ridge: float = 0.1,
        reps_epsilon: float = 2.0,
        reps_baseline: str = "loo",
        model_samples: int = 32,
        model_epsilon: float = 1.0,
        model_select: int = 64,
        model_kappa: float = 1.0,
        std_end: float = 0.1,
        std_decay_trials: int = 180,
        std_schedule: str = "progress",
        policy_hidden: Sequence[int] = (),
        log_std_init: float = 0.0,
        learning_rate: float = 0.05,
        clip: float = 0.2,
        n_epochs: int = 10,
        batch_trials: int = 10,
        target_kl: float | None = 0.1,
        entropy_coef: float = 0.0,
        pretrained: str | None = None,
        seed: int | None = None,
        verbose: int = 0,
        device: str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if perception not in PERCEPTIONS:
            raise ValueError(f"perception={perception!r} is not accepted; accepted values: {PERCEPTIONS}")
        if behaviour not in BEHAVIOURS:
            raise ValueError(f"behaviour={behaviour!r} is not accepted; accepted values: {BEHAVIOURS}")
        if search not in SEARCHES:
            raise ValueError(f"search={search!r} is not accepted; accepted values: {SEARCHES}")
        if not (model_samples >= 2 and model_epsilon > 0 and model_select >= 1 and model_kappa >= 0):
            raise ValueError("model_samples must be >= 2, model_epsilon > 0, model_select >= 1 and model_kappa >= 0; got "
                             f"{model_samples!r}, {model_epsilon!r}, {model_select!r}, {model_kappa!r}")
        if not reps_epsilon > 0:
            raise ValueError(f"reps_epsilon must be > 0 (a KL bound in nats), got {reps_epsilon!r}")
        if std_schedule not in SPREAD_SCHEDULES:
            raise ValueError(f"std_schedule={std_schedule!r} is not accepted; accepted values: {SPREAD_SCHEDULES}")
        if reps_baseline not in REPS_BASELINES:
            raise ValueError(f"reps_baseline={reps_baseline!r} is not accepted; accepted values: {REPS_BASELINES}")
        torch_device = resolve_device(device)
        super().__init__(policy=None, env=env, learning_rate=learning_rate, verbose=verbose, device=torch_device,  # type: ignore[arg-type]
                         seed=seed, support_multi_env=False, supported_action_spaces=(spaces.Box,))
        if len(self.action_space.shape) != 2:
            raise ValueError(f"{type(self).__name__} needs a bandit env's (T, action_dim) Box action (SMC/<Task>Bandit-v0), "
                             f"got {self.action_space}")
        shape = self.observation_space.shape
        if perception == "image" and not (self.observation_space.dtype == np.uint8 and len(shape) == 3 and 3 in (shape[0], shape[2])):
            raise ValueError(f"perception='image' needs a (H, W, 3) uint8 image observation (obs_mode='pixels'), got {self.observation_space}")
        if perception == "state" and len(shape) != 1:
            raise ValueError(f"perception='state' needs a 1-D state observation (obs_mode='state'), got {self.observation_space}")
        values = dict(
            perception=perception, behaviour=behaviour, task_id=task_id or task_id_of(env), n_trajectories=int(n_trajectories),
            n_labeled=int(n_labeled), data_seed=int(data_seed), data_dir=data_dir, data_jobs=int(data_jobs), latent_dim=int(latent_dim),
            vae_hidden=tuple(vae_hidden), vae_epochs=int(vae_epochs), vae_batch_size=int(vae_batch_size), vae_lr=float(vae_lr),
            vae_beta=float(vae_beta), num_points=int(num_points), policy_points=None if policy_points is None else int(policy_points),
            state_parts=None if state_parts is None else tuple(state_parts), search=search, policy_degree=int(policy_degree),
            rwr_beta=float(rwr_beta), rwr_ridge=float(rwr_ridge), reps_epsilon=float(reps_epsilon), reps_baseline=reps_baseline,
            std_end=float(std_end), std_decay_trials=int(std_decay_trials), std_schedule=std_schedule,
            model_samples=int(model_samples), model_epsilon=float(model_epsilon), model_select=int(model_select),
            model_kappa=float(model_kappa),
            perception_channels=tuple(perception_channels),
            perception_epochs=int(perception_epochs), perception_batch_size=int(perception_batch_size),
            perception_lr=float(perception_lr), policy_hidden=tuple(policy_hidden), log_std_init=float(log_std_init),
            learning_rate=float(learning_rate), clip=float(clip), n_epochs=int(n_epochs), batch_trials=int(batch_trials),
            target_kl=target_kl, entropy_coef=float(entropy_coef),
        )
        for name, value in values.items():
            setattr(self, name, value)
        self.pretrained_path = pretrained
        if _init_setup_model:
            self._setup_model()

    # ---- set-up ----------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self.set_random_seed(self.seed)  # torch, numpy, the action space and the env's next reset (SB3)
        # The seed of the search's and predict()'s generators and the data shuffles (no seed: fresh entropy).
        self._base_seed = self.seed if self.seed is not None else int(np.random.SeedSequence().entropy % 2**31)
        self.horizon, self.action_dim = (int(n) for n in self.action_space.shape)
        if self.behaviour == "vae":
            self.vae: TrajectoryVAE | None = TrajectoryVAE(self.horizon, self.action_dim, self.latent_dim, self.vae_hidden).to(self.device)
            search_dim = self.latent_dim
        else:
            self.vae, search_dim = None, self.horizon * self.action_dim
        if self.perception == "image":
            if self.policy_points is not None and not 1 <= self.policy_points <= self.num_points:
                raise ValueError(f"policy_points must be None or from 1 to num_points ({self.num_points}), got {self.policy_points!r}")
            self.encoder: ConvEncoder | None = ConvEncoder(self.perception_channels, self.num_points).to(self.device)
            feature_dim = 2 * (self.num_points if self.policy_points is None else self.policy_points)
        else:
            self.encoder = None
            self.state_index = self._state_index()
            feature_dim = len(self.state_index)
        self.register_state_scaling(np.zeros(feature_dim), np.ones(feature_dim))
        self._setup_policy(feature_dim, search_dim)
        self._predict_generator = torch.Generator().manual_seed(self._base_seed + 1)
        self.is_pretrained = False
        self.pretraining_seconds: dict[str, float] = {}
        self.pretraining_report: dict[str, float] = {}
        self._last_search_stats: dict[str, float] = {}
        if self.pretrained_path is not None:
            self.load_pretrained(self.pretrained_path)

    def _setup_policy(self, feature_dim: int, search_dim: int) -> None:
        """The policy super-layer and what trains it (`self.searcher`: sample / act / state_dict)."""
        if self.search in ("rwr", "reps", "model"):
            self.policy_head: torch.nn.Module = PolynomialGaussianHead(feature_dim, search_dim, degree=self.policy_degree,
                                                                       log_std_init=self.log_std_init).to(self.device)
            schedule = dict(batch_trials=self.batch_trials, ridge=self.rwr_ridge, std_start=float(np.exp(self.log_std_init)),
                            std_end=self.std_end, decay_trials=self.std_decay_trials, schedule=self.std_schedule,
                            seed=self._base_seed)
            self.searcher: BanditPolicySearch | RewardWeightedRegression
            if self.search == "rwr":
                self.searcher = RewardWeightedRegression(self.policy_head, beta=self.rwr_beta, **schedule)
            elif self.search == "reps":
                self.searcher = ContextualREPS(self.policy_head, epsilon=self.reps_epsilon, baseline=self.reps_baseline, **schedule)
            else:
                self.searcher = RewardModelSearch(self.policy_head, samples=self.model_samples, epsilon=self.model_epsilon,
                                                  select=self.model_select, kappa=self.model_kappa, **schedule)
        else:
            self.policy_head = GaussianHead(feature_dim, search_dim, hidden=self.policy_hidden, log_std_init=self.log_std_init).to(self.device)
            self.searcher = BanditPolicySearch(self.policy_head, lr=self.learning_rate, clip=self.clip, epochs=self.n_epochs,
                                               batch_trials=self.batch_trials, entropy_coef=self.entropy_coef,
                                               seed=self._base_seed, target_kl=self.target_kl)

    def _task(self) -> Any:
        """The SMC task behind the training env (a bandit env's `task`, else the env itself)."""
        env = self.env.envs[0] if hasattr(self.env, "envs") else self.env
        return getattr(env.unwrapped, "task", env.unwrapped)

    def _state_index(self) -> np.ndarray:
        """perception="state": the state observation's entries the policy sees (`state_parts` of `observation_structure`)."""
        size = int(self.observation_space.shape[0])
        if self.state_parts is None:
            return np.arange(size)
        slices = self._task().observation_slices
        unknown = [part for part in self.state_parts if part not in slices]
        if unknown:
            raise ValueError(f"state_parts {unknown} are not parts of the observation; accepted values: {tuple(slices)}")
        return np.concatenate([np.arange(size)[slices[part]] for part in self.state_parts])

    def register_state_scaling(self, mean: np.ndarray, std: np.ndarray) -> None:
        """perception='state': the standardisation of the state observation (from the pretraining data)."""
        self.state_mean = torch.as_tensor(mean, dtype=torch.float32, device=self.device)
        self.state_std = torch.as_tensor(np.maximum(std, 1e-6), dtype=torch.float32, device=self.device)

    @property
    def parameter_counts(self) -> dict[str, int]:
        """Parameters of each super-layer (the policy is well under 1% of the whole with perception='image')."""
        counts = {"policy": count_parameters(self.policy_head, trainable_only=False)}
        if self.encoder is not None:
            counts["perception"] = count_parameters(self.encoder, trainable_only=False)
        if self.vae is not None:
            counts["behaviour"] = count_parameters(self.vae, trainable_only=False)
        return counts

    # ---- pretraining -------------------------------------------------------------------------------
    def dataset_path(self) -> str:
        """Where the pretraining data set is cached."""
        labeled = self.n_labeled if self.perception == "image" else 0
        name = f"{self.task_id.replace('/', '_')}-n{self.n_trajectories}-l{labeled}-s{self.data_seed}.npz"
        return os.path.join(self.data_dir or DEFAULT_DATA_DIR, name)

    def load_dataset(self, progress: bool = False) -> dict[str, np.ndarray]:
        """The pretraining data set: read from the cache, or written there first (`smc_envs.datasets`)."""
        from smc_envs.datasets import read_trajectories, write_trajectories

        path = self.dataset_path()
        if not os.path.isfile(path) and self.perception == "state":
            # The same trajectories with labeled images (an image agent's data set) serve as well: the images are not read.
            with_images = os.path.join(os.path.dirname(path), os.path.basename(path).replace("-l0-", f"-l{self.n_labeled}-"))
            path = with_images if os.path.isfile(with_images) else path
        if not os.path.isfile(path):
            labeled = self.n_labeled if self.perception == "image" else 0
            write_trajectories(self.task_id, self.n_trajectories, self.data_seed, path, jobs=self.data_jobs, progress=progress,
                               labeled=labeled)
        return read_trajectories(path)[1]

    def pretrain(self, progress_bar: bool = False) -> "DeepPredictivePolicy":
        """Fit the behaviour (VAE) and perception super-layers on simulated data, then freeze them. Not counted as trials."""
        started = time.perf_counter()
        data = self.load_dataset(progress=progress_bar)
        self.pretraining_seconds["data"] = time.perf_counter() - started
        seed = self._base_seed
        if self.vae is not None:
            started = time.perf_counter()
            history = fit_trajectory_vae(self.vae, data["actions"].astype(np.float32), epochs=self.vae_epochs,
                                         batch_size=self.vae_batch_size, lr=self.vae_lr, seed=seed, progress=progress_bar,
                                         beta=beta_staircase(self.vae_beta, 20, max(self.vae_epochs // 40, 1)))
            self.pretraining_seconds["behaviour"] = time.perf_counter() - started
            self.pretraining_report["vae_rmse"] = history["rmse"][-1]
            self.pretraining_report["vae_kl"] = history["kl"][-1]
        if self.encoder is not None:
            if self.uses_labeled_images:
                started = time.perf_counter()
                labeled = self._labeled_images(data)
                self.pretraining_report["keypoint_rmse"] = self._fit_perception(labeled, self._detection_decoder(labeled), seed, progress_bar)
                self.pretraining_seconds["perception"] = time.perf_counter() - started
        else:
            states = data["task_states"][:, : self.observation_space.shape[0]][:, self.state_index]
            # A floor on the spread, so that parts which hardly vary (the start pose's noise) are not blown up to unit noise.
            self.register_state_scaling(states.mean(axis=0), np.maximum(states.std(axis=0), STATE_SCALE_FLOOR))
        self._freeze()
        return self

    def _fit_perception(self, labeled: LabeledImageSet, decoder: SpatialDecoder, seed: int, progress: bool) -> float:
        """Train the encoder as a spatial autoencoder that restores the labeled objects' masks, with keypoint regression.

        Feature point m regresses the centre of labeled object m (its class and place from the
        segmentation renders); the decoder restores, from all feature points, the masks of the
        objects' classes. Returns the keypoint error (keypoint units, RMS over valid objects) at the end.
        """
        images, targets, valid = labeled.images, labeled.targets, labeled.valid
        parameters = list(self.encoder.parameters()) + list(decoder.parameters())
        optimiser = torch.optim.Adam(parameters, lr=self.perception_lr)
        generator = torch.Generator().manual_seed(seed)
        n = images.shape[0]
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=self.perception_epochs, desc="perception")
        self.encoder.train()
        for _ in range(self.perception_epochs):
            order = torch.randperm(n, generator=generator)
            for start in range(0, n, self.perception_batch_size):
                index = order[start:start + self.perception_batch_size]
                points = self.encoder(torch.as_tensor(images[index.numpy()], device=self.device))
                detection, localisation = labeled.losses(points, decoder, index)
                loss = localisation + detection
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            if bar is not None:
                bar.update()
        if bar is not None:
            bar.close()
        self.encoder.eval()
        with torch.no_grad():
            points = torch.cat([self.encoder(torch.as_tensor(images[start:start + 256], device=self.device))
                                for start in range(0, n, 256)]).reshape(n, -1, 2)[:, : targets.shape[1]].cpu()
        squared = ((points - targets) ** 2).sum(-1)
        return float((squared[valid].mean()).sqrt())

    @property
    def uses_labeled_images(self) -> bool:
        """Whether the perception is trained on the data set's labeled images (DPPT: always, before the trials)."""
        return True

    def _labeled_images(self, data: dict[str, np.ndarray], num_classes: int | None = None) -> LabeledImageSet:
        """The data set's labeled images (masks of `num_classes` classes; None: as many as it labels), checked against num_points."""
        labeled = LabeledImageSet(data, num_classes=num_classes)
        if labeled.num_objects > self.num_points:
            raise ValueError(f"num_points={self.num_points} is fewer than the {labeled.num_objects} labeled objects of {self.task_id}")
        return labeled

    def _detection_decoder(self, labeled: LabeledImageSet) -> SpatialDecoder:
        """The decoder of the detection loss during pretraining (DPPT: a new one, dropped afterwards)."""
        return SpatialDecoder(self.num_points, out_shape=tuple(labeled.masks.shape[1:])).to(self.device)

    def _frozen_modules(self) -> tuple[torch.nn.Module | None, ...]:
        """The super-layers frozen after pretraining (DPPT: behaviour and perception)."""
        return (self.vae, self.encoder)

    def _freeze(self) -> None:
        for module in self._frozen_modules():
            if module is not None:
                module.eval()
                module.requires_grad_(False)
        self.is_pretrained = True

    def _pretrained_modules(self) -> dict[str, torch.nn.Module]:
        """The modules `pretrain` trains and `save_pretrained` keeps: the VAE, and the encoder when it learnt from labeled images."""
        modules: dict[str, torch.nn.Module] = {}
        if self.vae is not None:
            modules["vae"] = self.vae
        if self.encoder is not None and self.uses_labeled_images:
            modules["encoder"] = self.encoder
        return modules

    def save_pretrained(self, path: str) -> None:
        """Save the pretrained super-layers (torch.save of tensors and plain values; loads with weights_only=True)."""
        if not self.is_pretrained:
            raise RuntimeError("nothing to save: call pretrain() first")
        artefact = {"format": PRETRAINED_FORMAT, "config": json.dumps(self._pretraining_config()),
                    "state_mean": self.state_mean.cpu(), "state_std": self.state_std.cpu(),
                    "seconds": json.dumps(self.pretraining_seconds), "report": json.dumps(self.pretraining_report)}
        artefact.update({name: module.state_dict() for name, module in self._pretrained_modules().items()})
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        torch.save(artefact, path)

    def load_pretrained(self, path: str) -> None:
        """Load `save_pretrained`'s file; it must have been made with the same pretraining settings (any seed: a
        pretraining can serve policy searches of other seeds)."""
        artefact = torch.load(path, map_location=self.device, weights_only=True)
        if artefact.get("format") != PRETRAINED_FORMAT:
            raise ValueError(f"{path} is not a pretrained {type(self).__name__} (format {artefact.get('format')!r})")
        saved = json.loads(artefact["config"])
        if saved != json.loads(json.dumps(self._pretraining_config())):
            raise ValueError(f"{path} was pretrained with {saved}, this agent has {self._pretraining_config()}")
        for name, module in self._pretrained_modules().items():
            if name in artefact:
                module.load_state_dict(artefact[name])
            elif name not in self.optional_pretrained:
                raise ValueError(f"{path} has no pretrained {name!r}")
        self.register_state_scaling(artefact["state_mean"].numpy(), artefact["state_std"].numpy())
        self.pretraining_seconds = json.loads(artefact["seconds"])
        self.pretraining_report = json.loads(artefact["report"])
        self._freeze()

    def _pretraining_config(self) -> dict[str, Any]:
        names = ("perception", "behaviour", "task_id", "n_trajectories", "n_labeled", "data_seed", "latent_dim", "vae_hidden",
                 "vae_epochs", "vae_batch_size", "vae_lr", "vae_beta", "num_points", "perception_channels", "perception_epochs",
                 "perception_batch_size", "perception_lr")
        return {name: getattr(self, name) for name in names} | {"horizon": self.horizon, "action_dim": self.action_dim}

    # ---- acting ----------------------------------------------------------------------------------------
    @torch.no_grad()
    def features(self, observation: np.ndarray) -> torch.Tensor:
        """The perception state (N, F) of a batch of observations: feature points, or the standardised state."""
        if self.encoder is not None:
            points = self.encoder(torch.as_tensor(as_hwc_images(observation), device=self.device))
            return points if self.policy_points is None else points[:, : 2 * self.policy_points]
        state = torch.as_tensor(np.asarray(observation)[..., self.state_index], dtype=torch.float32, device=self.device)
        return (state - self.state_mean) / self.state_std

    @torch.no_grad()
    def trajectories(self, latents: torch.Tensor) -> np.ndarray:
        """The behaviour super-layer: latents (N, latent_dim) -> trajectories (N, T, action_dim) in the action bounds."""
        if self.vae is not None:
            decoded = self.vae.decode(latents)
        else:
            decoded = latents.reshape(-1, self.horizon, self.action_dim)
        low = torch.as_tensor(self.action_space.low, device=decoded.device)
        high = torch.as_tensor(self.action_space.high, device=decoded.device)
        return torch.minimum(torch.maximum(decoded, low), high).cpu().numpy().astype(self.action_space.dtype)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Whole trajectories for one observation or a batch: the mean latent if `deterministic`, else a sample.

        Samples come from predict()'s own generator, never the search's, so evaluating never changes training.
        """
        obs = np.asarray(observation)
        batched = obs.ndim == len(self.observation_space.shape) + 1
        obs = obs if batched else obs[None]
        features = self.features(obs)
        if deterministic:
            latents = self.searcher.act(features)
        else:
            latents, _ = self.searcher.sample(features, generator=self._predict_generator)
        result = self.trajectories(latents)
        return (result if batched else result[0]), state

    # ---- learning --------------------------------------------------------------------------------------
    def learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 10,
        tb_log_name: str = "DPPT",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> "DeepPredictivePolicy":
        """Pretrain if needed (not counted), then run `total_timesteps` bandit trials of policy search."""
        if not self.is_pretrained:
            self.pretrain(progress_bar=progress_bar)
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        callback.on_training_start(locals(), globals())
        obs = self._last_obs
        while self.num_timesteps < total_timesteps:
            new_obs, rewards, dones, infos = self._trial(obs)
            self.num_timesteps += 1
            self._episode_num += 1
            self._update_info_buffer(infos, dones)
            callback.update_locals(locals())
            keep_going = callback.on_step()
            if log_interval and self._episode_num % log_interval == 0:
                self._dump_logs()
            obs = new_obs
            self._last_obs = obs
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            if not keep_going:
                break
        callback.on_training_end()
        return self

    def _trial(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """One bandit trial from the observation `obs`, and the search's update when it is due; the env step's results."""
        features = self.features(obs)
        latents, log_probs = self.searcher.explore(features)
        new_obs, rewards, dones, infos = self.env.step(self.trajectories(latents))
        stats = self.searcher.observe(features, latents, log_probs, torch.as_tensor(rewards, dtype=torch.float32))
        if stats is not None:
            self._last_search_stats = stats
        return new_obs, rewards, dones, infos

    def _dump_logs(self) -> None:
        """SB3 logger records: see LOG_KEYS."""
        self._record_rollout_and_time()
        self.logger.record("time/trials", self._episode_num)
        self._log_search_stats()
        self.logger.dump(step=self.num_timesteps)

    def _log_search_stats(self) -> None:
        """The last policy-search update's records (search/...)."""
        for key in ("reward_mean", "approx_kl", "best_reward", "effective_trials", "temperature", "model_noise_std", "std_mean", "updates"):
            if key in self._last_search_stats:
                self.logger.record(f"search/{key}", self._last_search_stats[key])

    # ---- persistence ---------------------------------------------------------------------------------------
    def save(self, path: str, exclude: Any = None, include: Any = None) -> None:  # type: ignore[override]
        """Save the whole agent to `path` (.pt added if missing): tensors and JSON, loadable with `torch.load(weights_only=True)`.

        Saved: the hyperparameters, the pretrained super-layers, the policy search (policy, optimiser,
        generator, kept trials), predict()'s generator, counters and episode statistics. Not saved: the env.
        """
        path = path if str(path).endswith(".pt") else f"{path}.pt"
        meta = {"hyperparameters": self.hyperparameters, **self._statistics(), "is_pretrained": self.is_pretrained,
                "pretraining_seconds": self.pretraining_seconds, "pretraining_report": self.pretraining_report}
        archive = {"format": self.save_format, "meta": json.dumps(meta), "search": self.searcher.state_dict(),
                   "predict_generator": self._predict_generator.get_state(),
                   "state_mean": self.state_mean.cpu(), "state_std": self.state_std.cpu()}
        if self.vae is not None:
            archive["vae"] = self.vae.state_dict()
        if self.encoder is not None:
            archive["encoder"] = self.encoder.state_dict()
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        torch.save(archive, path)

    @classmethod
    def load(cls, path: str, env: gym.Env | Any = None, device: str = "auto", **kwargs: Any) -> "DeepPredictivePolicy":  # type: ignore[override]
        """Load a saved agent without unpickling code; `env` is needed to act and learn on."""
        path = path if str(path).endswith(".pt") else f"{path}.pt"
        try:
            archive = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:  # noqa: BLE001 - torch raises many kinds for a bad file
            raise ValueError(f"{path} is not a saved {cls.__name__} (or it is corrupt): {error}") from error
        if not isinstance(archive, dict) or archive.get("format") != cls.save_format:
            raise ValueError(f"{path} is not a saved {cls.__name__} (format {archive.get('format') if isinstance(archive, dict) else None!r})")
        if env is None:
            raise ValueError(f"{cls.__name__}.load needs env= (the bandit env the agent acts on)")
        meta = json.loads(archive["meta"])
        seed, verbose, overrides = cls._load_arguments(meta, kwargs)
        saved = dict(meta["hyperparameters"])
        cls._upgrade_hyperparameters(saved)
        agent = cls(env, seed=seed, verbose=verbose, device=device, **{**saved, **overrides})
        if agent.vae is not None:
            agent.vae.load_state_dict(archive["vae"])
        if agent.encoder is not None:
            agent.encoder.load_state_dict(archive["encoder"])
        agent.register_state_scaling(archive["state_mean"].numpy(), archive["state_std"].numpy())
        if meta["is_pretrained"]:
            agent._freeze()
        agent.searcher.load_state_dict(archive["search"])
        agent._predict_generator.set_state(archive["predict_generator"])
        agent._restore_statistics(meta)
        agent.pretraining_seconds, agent.pretraining_report = meta["pretraining_seconds"], meta["pretraining_report"]
        return agent

    @staticmethod
    def _upgrade_hyperparameters(saved: dict[str, Any]) -> None:
        """Fill in hyperparameters that files saved by earlier versions lack."""
        saved.setdefault("search", "ppo")  # files saved before `search` existed were trained with the clipped search
        saved.setdefault("reps_baseline", "dual")  # files saved before `reps_baseline` existed used REPS's own baseline
