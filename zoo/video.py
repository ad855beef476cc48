"""`smc-zoo evaluate --video N`: record N episodes of a trained agent (rl-baselines3-zoo's record_video).

The agent acts on an env made as in training (env_kwargs, reset options, wrappers, VecNormalize
statistics) with `render_mode="rgb_array"` at a small size; one frame is rendered before every
action. The video is an MP4 when imageio with its ffmpeg plugin is installed
(`pip install imageio[ffmpeg]`), else an animated GIF written with Pillow. Headless machines
need `MUJOCO_GL=egl` (the zoo sets it when unset).
"""

from __future__ import annotations

import importlib.util
import os
from typing import Any

import numpy as np

from zoo.envs import make_eval_env
from zoo.hyperparams import EnvSettings

VIDEO_SIZE = (320, 240)  # width, height: small files, still legible


def _video_env(env_id: str, settings: EnvSettings) -> Any:
    """The eval env with rgb_array rendering at VIDEO_SIZE (at the env's own size if it takes no width/height)."""
    width, height = VIDEO_SIZE
    try:
        return make_eval_env(env_id, settings, None, render_mode="rgb_array", width=width, height=height)
    except TypeError:
        return make_eval_env(env_id, settings, None, render_mode="rgb_array")


def write_frames(frames: list[np.ndarray], path_base: str, fps: float) -> str:
    """Write frames as path_base.mp4 (imageio + ffmpeg) or path_base.gif (Pillow); returns the file written."""
    os.makedirs(os.path.dirname(path_base) or ".", exist_ok=True)
    if importlib.util.find_spec("imageio") is not None and importlib.util.find_spec("imageio_ffmpeg") is not None:
        import imageio

        path = path_base + ".mp4"
        imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
        return path
    from PIL import Image

    path = path_base + ".gif"
    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(int(round(1000 / fps)), 20), loop=0)
    return path


def record_video(model: Any, env_id: str, settings: EnvSettings, stats_path: str | None, n_episodes: int, seed: int,
                 deterministic: bool, path_base: str) -> dict[str, Any]:
    """Run `n_episodes` seeded episodes with `model`, rendering each step; returns {path, frames, episodes}."""
    from stable_baselines3.common.vec_env import VecNormalize

    if n_episodes <= 0:
        raise ValueError(f"--video must be a positive number of episodes, got {n_episodes}")
    env = _video_env(env_id, settings)
    try:
        fps = float(env.get_attr("metadata")[0].get("render_fps") or 30)
        if stats_path is not None:
            env = VecNormalize.load(stats_path, env)  # a pickle: only load runs you trust
            env.training, env.norm_reward = False, False
        env.seed(seed)
        obs = env.reset()
        state, starts = None, np.ones((1,), dtype=bool)
        frames, finished = [], 0
        while finished < n_episodes:
            frames.append(np.asarray(env.get_images()[0], dtype=np.uint8))
            action, state = model.predict(obs, state=state, episode_start=starts, deterministic=deterministic)
            obs, _, starts, _ = env.step(action)
            finished += int(starts[0])
    finally:
        env.close()
    return {"path": write_frames(frames, path_base, fps), "frames": len(frames), "episodes": n_episodes}
