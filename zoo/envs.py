"""Environment ids, training and evaluation envs, and the training-episode counter."""

from __future__ import annotations

import difflib
import importlib
import os
from typing import Any

import gymnasium as gym

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from zoo.hyperparams import EnvSettings


def import_packages(packages: list[str] | None) -> None:
    """Import modules that register envs (rl-baselines3-zoo's `--gym-packages`)."""
    for name in packages or []:
        importlib.import_module(name)


def check_env_id(env_id: str) -> str:
    """The registered id for `env_id` (a `module:Id` form imports `module` first).

    Raises a ValueError with close matches and the SMC ids otherwise.
    """
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env id must be a non-empty string, got {env_id!r}")
    if ":" in env_id:
        module, _, env_id = env_id.partition(":")
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise ValueError(f"cannot import {module!r} for env {env_id!r}: {error}") from error
    if env_id in gym.registry:
        return env_id
    close = difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    raise ValueError(f"unknown env {env_id!r}.{hint} Accepted: any registered Gymnasium id, e.g. {', '.join(smc_envs.registered_ids())}")


def env_name(env_id: str) -> str:
    """The folder name of an env id (rl-baselines3-zoo: '/' -> '-'; also ':' -> '-')."""
    return env_id.replace("/", "-").replace(":", "-")


class EpisodeCounter(gym.Wrapper):
    """Counts finished episodes (terminated or truncated): the report's "trials" axis."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.episode_count = 0

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self.episode_count += 1
        return obs, reward, terminated, truncated, info


# info keys logged at each training episode's end, where the env reports them: success, task error,
# BallBalance's safety interventions (counted within the episode, so the last step has the episode's total),
# and whether a perturbation was in effect
MONITOR_INFO_KEYS = ("is_success", "task_error", "safety_interventions", "perturbation_active")


def info_keywords(env_id: str, env_kwargs: dict[str, Any]) -> tuple[str, ...]:
    """The episode-end info keys Monitor should log: those of MONITOR_INFO_KEYS the env's reset info has."""
    env = gym.make(env_id, **env_kwargs)
    try:
        _, info = env.reset(seed=0)
    finally:
        env.close()
    return tuple(key for key in MONITOR_INFO_KEYS if key in info)


def make_env(env_id: str, settings: EnvSettings, **make_kwargs: Any) -> gym.Env:
    """gym.make(env_id, **env_kwargs, **make_kwargs), then the run's reset options and env_wrapper list.

    The env is closed again if a wrapper fails."""
    env = gym.make(env_id, **settings.env_kwargs, **make_kwargs)
    try:
        return settings.wrap(env)
    except BaseException:
        env.close()
        raise


def make_single_env(env_id: str, settings: EnvSettings, monitor_file: str | None, keywords: tuple[str, ...]) -> tuple[gym.Env, EpisodeCounter]:
    """One env: make_env -> EpisodeCounter -> Monitor. Returns the env and its counter."""
    from stable_baselines3.common.monitor import Monitor

    counter = EpisodeCounter(make_env(env_id, settings))
    return Monitor(counter, filename=monitor_file, info_keywords=keywords), counter


def make_train_env(
    env_id: str,
    settings: EnvSettings,
    n_envs: int,
    single_env: bool,
    normalize: dict[str, Any] | None,
    log_dir: str | None,
) -> tuple[Any, list[EpisodeCounter]]:
    """The training env (a DummyVecEnv, or a plain env for `single_env` algorithms) and its counters.

    Seeding is left to the algorithm (`seed=` seeds the envs it is given, as SB3 does). If
    building one of the envs fails, the ones already made are closed.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    keywords = info_keywords(env_id, settings.env_kwargs)
    counters: list[EpisodeCounter] = []

    def monitor_file(rank: int) -> str | None:
        return None if log_dir is None else os.path.join(log_dir, f"{rank}")

    if single_env:
        env, counter = make_single_env(env_id, settings, monitor_file(0), keywords)
        return env, [counter]

    def factory(rank: int):
        def make() -> gym.Env:
            env, counter = make_single_env(env_id, settings, monitor_file(rank), keywords)
            counters.append(counter)
            return env

        return make

    try:
        vec_env = DummyVecEnv([factory(rank) for rank in range(n_envs)])
        if normalize is not None:
            vec_env = VecNormalize(vec_env, **normalize)
    except BaseException:
        for counter in counters:
            counter.close()
        raise
    return vec_env, counters


def make_eval_env(env_id: str, settings: EnvSettings, normalize: dict[str, Any] | None, **make_kwargs: Any) -> Any:
    """A one-env DummyVecEnv (Monitor-wrapped) for evaluation; VecNormalize in test mode if used.

    `make_kwargs` go to gym.make as well (e.g. render_mode="rgb_array" for videos)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    vec_env = DummyVecEnv([lambda: Monitor(make_env(env_id, settings, **make_kwargs))])
    if normalize is not None:
        kwargs = {k: v for k, v in normalize.items() if k not in ("norm_reward",)}
        try:
            vec_env = VecNormalize(vec_env, training=False, norm_reward=False, **kwargs)
        except BaseException:
            vec_env.close()
            raise
    return vec_env
