"""Expert trajectory data sets (npz, no pickle): what the deep agents' behaviour super-layer is trained on.

`write_trajectories` runs a task's scripted expert (`smc_envs.experts`) for `n` episodes and
saves, per episode: the episode's seed, the first image (the policy's input) and task state,
the whole open-loop trajectory (the bandit action), the expert's random parameters and the
outcome (success, task error, qualitative category). Episode `i` of a data set made with
`seed` uses env seed `seed * 1_000_000 + i` and its own generator for the expert's draws, so
the file is the same whatever `jobs` splits the work. `read_trajectories` loads one back
without unpickling anything.

    smc-envs dataset --env SMC/Throw-v0 -n 5000 --seed 0 -o throw.npz [--jobs 2]
"""

from __future__ import annotations

import json
import multiprocessing
import os
from typing import Any

import numpy as np

FORMAT = "smc_envs.trajectories/1"
SEED_STRIDE = 1_000_000


def _experts() -> dict[str, Any]:
    from smc_envs.experts import EXPERTS

    return EXPERTS


_CALIBRATED: dict[str, Any] = {}  # env id -> expert, calibrated once per process


def _episodes(arguments: tuple[str, int, range]) -> dict[str, np.ndarray]:
    """Run the expert on episodes `indices` of the data set made with `seed` (one worker's share)."""
    import gymnasium as gym

    env_id, seed, indices = arguments
    if env_id not in _CALIBRATED:
        _CALIBRATED[env_id] = _experts()[env_id](gym.make(env_id, obs_mode="state").unwrapped)
    expert = _CALIBRATED[env_id]
    # The first image is rendered alone, at the pixel observation's default size: the rollout needs none.
    size = gym.make(env_id, obs_mode="pixels").observation_space.shape[0]
    env = gym.make(env_id, obs_mode="state", width=size, height=size)
    columns: dict[str, list] = {}
    for index in indices:
        _, info = env.reset(seed=seed * SEED_STRIDE + index)
        image = env.unwrapped._pixels()  # the pixel observation obs_mode="pixels" would give
        actions, parameters = expert.trajectory(info["task_state"], np.random.default_rng([seed, index]))
        record = {"seeds": seed * SEED_STRIDE + index, "images": image, "task_states": info["task_state"],
                  "actions": actions.astype(np.float32), **{f"param_{key}": value for key, value in parameters.items()}}
        for action in actions:
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        record.update(success=bool(info["is_success"]), task_error=float(info["task_error"]), qualitative=int(info["qualitative_reward"]))
        for key, value in record.items():
            columns.setdefault(key, []).append(value)
    env.close()
    return {key: np.array(values) for key, values in columns.items()}


def write_trajectories(env_id: str, n: int, seed: int, path: str, jobs: int = 1, progress: bool = True) -> dict[str, np.ndarray]:
    """Write `n` expert episodes of `env_id` to `path` (npz); return the arrays written.

    Work goes out in chunks of 50 episodes to `jobs` spawned processes (1: this process), with a progress bar.
    """
    if env_id not in _experts():
        raise ValueError(f"env_id={env_id!r} has no scripted expert; accepted values: {sorted(_experts())}")
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    from tqdm import tqdm

    chunks = [(env_id, int(seed), range(start, min(start + 50, n))) for start in range(0, n, 50)]
    bar = tqdm(total=n, desc=f"{env_id} expert episodes", unit="ep", disable=not progress)
    parts = []
    if jobs <= 1:
        for chunk in chunks:
            parts.append(_episodes(chunk))
            bar.update(len(chunk[2]))
    else:
        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            for part in pool.imap(_episodes, chunks):
                parts.append(part)
                bar.update(len(part["seeds"]))
    bar.close()
    arrays = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
    meta = {"format": FORMAT, "env_id": env_id, "n": int(n), "seed": int(seed), "expert": _experts()[env_id].__name__,
            "parameters": sorted(key[len("param_"):] for key in arrays if key.startswith("param_"))}
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)
    return arrays


def read_trajectories(path: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A data set written by `write_trajectories`: its metadata and its arrays (loaded without pickle)."""
    with np.load(path, allow_pickle=False) as data:
        if "meta" not in data.files:
            raise ValueError(f"{path} is not an SMC trajectory data set (no 'meta' entry)")
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path} has format {meta.get('format')!r}; this version reads {FORMAT!r}")
        return meta, {key: data[key] for key in data.files if key != "meta"}
