"""Expert trajectory data sets (npz, no pickle): what the deep agents' behaviour super-layer is trained on.

`write_trajectories` runs a task's scripted expert (`smc_envs.experts`) for `n` episodes and
saves, per episode: the episode's seed, the first image (the policy's input) and task state,
the whole open-loop trajectory (the bandit action), the expert's random parameters and the
outcome (success, task error, qualitative category). Episode `i` of a data set made with
`seed` uses env seed `seed * 1_000_000 + i` and its own generator for the expert's draws, so
the file is the same whatever `jobs` splits the work. `read_trajectories` loads one back
without unpickling anything.

    smc-envs dataset --env SMC/Throw-v0 -n 5000 --seed 0 -o throw.npz [--jobs 2] [--labeled 2000]

With `labeled`, the same file holds labeled images for auxiliary vision losses (thesis equations
4.10 and 4.11): domain-randomised scenes with each object's class, box, centre and visible pixels
(`labeled_images`), from segmentation renders.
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
    probe = gym.make(env_id, obs_mode="pixels")
    size = probe.observation_space.shape[0]
    probe.close()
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


def _label_classes(env_id: str) -> tuple[str, ...]:
    """The object classes a task labels in its images (its env class's `label_classes`; empty: none)."""
    import importlib

    import gymnasium as gym

    module, name = gym.spec(env_id).entry_point.split(":")

    return tuple(getattr(getattr(importlib.import_module(module), name), "label_classes", ()))


def _random_colour(rng: np.random.Generator) -> np.ndarray:
    """An RGBA colour that is not red (hue 0.12-0.88): only a red target may be red."""
    import colorsys

    return np.array([*colorsys.hsv_to_rgb(rng.uniform(0.12, 0.88), rng.uniform(0.4, 1.0), rng.uniform(0.45, 1.0)), 1.0])


def labeled_images(env_id: str, indices: range, seed: int) -> dict[str, np.ndarray]:
    """Images of random scenes with their objects' labels, for auxiliary detection and localisation losses.

    The task declares what is labeled: its `label_classes` and, per scene, `labeled_objects()`
    (class index, body, centre), each object made of the geoms `labeled_geoms(body)` (default: all the body's). Each image `i`: the task reset with seed `seed * SEED_STRIDE + i`
    (a larger start-pose noise) and domain randomisation from its own generator: the floor's tint,
    the light, and every labeled object's colour (never red, except objects of class 0 where the
    task's `label_target_red` says its target is the red one: their shade varies). Per object: its
    class, its box (u_min, v_min, u_max, v_max, pixels inclusive; -1 where not seen) and its
    visible pixels from a segmentation render, and its centre's projection (u, v), seen or not.
    """
    import gymnasium as gym
    import mujoco

    from smc_envs.vision import PinholeCamera

    classes = _label_classes(env_id)
    if not classes:
        raise ValueError(f"env_id={env_id!r} has no labeled images; accepted values: {_labeled_ids()}")
    env = gym.make(env_id, obs_mode="pixels", reset_noise_scale=0.1)
    task = env.unwrapped
    model = task.model
    camera = PinholeCamera(model, task.observation_camera, task.width, task.height)
    floor, nominal_rgba = model.mat("floor").id, model.geom_rgba.copy()
    columns: dict[str, list] = {}
    for index in indices:
        rng = np.random.default_rng([seed, 1, index])
        model.geom_rgba[:] = nominal_rgba
        env.reset(seed=seed * SEED_STRIDE + index)
        objects = task.labeled_objects()
        model.mat_rgba[floor, :3] = rng.uniform(0.55, 1.0, 3)
        model.vis.headlight.diffuse[:] = rng.uniform(0.3, 0.7)
        model.vis.headlight.ambient[:] = rng.uniform(0.3, 0.6)
        for label, body, _ in objects:
            red = task.label_target_red and label == 0
            colour = (rng.uniform(0.7, 1.0), rng.uniform(0.0, 0.2), rng.uniform(0.0, 0.2), 1.0) if red else _random_colour(rng)
            model.geom_rgba[task.labeled_geoms(body)] = colour
        mujoco.mj_forward(model, task.data)
        owner = np.full(model.ngeom + 1, -1)  # geom id + 1 -> object index (-1: none), so that background -1 maps to -1
        for k, (_, body, _) in enumerate(objects):
            owner[1 + task.labeled_geoms(body)] = k
        renderer = task.observation_renderer
        renderer.update(task.data)
        image, segmentation = renderer.rgb(), owner[renderer.segmentation() + 1]
        boxes, pixels = np.full((len(objects), 4), -1), np.zeros(len(objects), dtype=np.int64)
        for k in range(len(objects)):
            v, u = np.nonzero(segmentation == k)
            pixels[k] = len(u)
            if len(u):
                boxes[k] = (u.min(), v.min(), u.max(), v.max())
        uv, _ = camera.project(np.array([centre for _, _, centre in objects]), camera.pose(task.data))
        for key, value in (("labeled_images", image), ("labeled_boxes", boxes), ("labeled_pixels", pixels),
                           ("labeled_centres", np.nan_to_num(uv, nan=-1.0)), ("labeled_classes", np.array([c for c, _, _ in objects]))):
            columns.setdefault(key, []).append(value)
    env.close()
    return {key: np.array(values) for key, values in columns.items()}


def _labeled_ids() -> list[str]:
    """The registered SMC ids whose tasks label images."""
    from smc_envs import TASKS

    return [f"SMC/{name}-v0" for name in TASKS if _label_classes(f"SMC/{name}-v0")]


def _labeled_chunk(arguments: tuple[str, int, range]) -> dict[str, np.ndarray]:
    env_id, seed, indices = arguments
    return labeled_images(env_id, indices, seed)


def write_trajectories(env_id: str, n: int, seed: int, path: str, jobs: int = 1, progress: bool = True,
                       labeled: int = 0) -> dict[str, np.ndarray]:
    """Write `n` expert episodes of `env_id` (and `labeled` labeled images, see `labeled_images`) to `path` (npz).

    Returns the arrays written. Work goes out in chunks of 50 episodes (images) to `jobs` spawned
    processes (1: this process), with a progress bar.
    """
    if env_id not in _experts():
        raise ValueError(f"env_id={env_id!r} has no scripted expert; accepted values: {sorted(_experts())}")
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if not (isinstance(labeled, (int, np.integer)) and labeled >= 0):
        raise ValueError(f"labeled must be an integer >= 0, got {labeled!r}")
    if labeled and not _label_classes(env_id):
        raise ValueError(f"env_id={env_id!r} has no labeled images; accepted values: {_labeled_ids()}")
    arrays = _run_chunks(_episodes, env_id, seed, n, jobs, progress, "expert episodes")
    if labeled:
        arrays.update(_run_chunks(_labeled_chunk, env_id, seed, labeled, jobs, progress, "labeled images"))
    meta = {"format": FORMAT, "env_id": env_id, "n": int(n), "seed": int(seed), "expert": _experts()[env_id].__name__,
            "parameters": sorted(key[len("param_"):] for key in arrays if key.startswith("param_")),
            "labeled": int(labeled), "classes": list(_label_classes(env_id))}
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)
    return arrays


def _run_chunks(work: Any, env_id: str, seed: int, n: int, jobs: int, progress: bool, what: str) -> dict[str, np.ndarray]:
    """`work` over chunks of 50 of `range(n)`, here or in `jobs` spawned processes, in order, with a progress bar."""
    from tqdm import tqdm

    chunks = [(env_id, int(seed), range(start, min(start + 50, n))) for start in range(0, n, 50)]
    bar = tqdm(total=n, desc=f"{env_id} {what}", unit="", disable=not progress)
    parts = []
    if jobs <= 1:
        for chunk in chunks:
            parts.append(work(chunk))
            bar.update(len(chunk[2]))
    else:
        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            for chunk, part in zip(chunks, pool.imap(work, chunks)):
                parts.append(part)
                bar.update(len(chunk[2]))
    bar.close()
    return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}


def read_trajectories(path: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A data set written by `write_trajectories`: its metadata and its arrays (loaded without pickle)."""
    with np.load(path, allow_pickle=False) as data:
        if "meta" not in data.files:
            raise ValueError(f"{path} is not an SMC trajectory data set (no 'meta' entry)")
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path} has format {meta.get('format')!r}; this version reads {FORMAT!r}")
        return meta, {key: data[key] for key in data.files if key != "meta"}
