"""Train one run in the rl-baselines3-zoo layout, and evaluate a trained one.

A run lives in `LOGDIR/ALGO/ENV_N/` (ENV is the env id with '/' and ':' as '-'):

    evaluations.npz       evaluations at the checkpoints (see zoo.callbacks)
    best_model.zip        the best model by mean evaluation return (suffix per algorithm)
    ENV.zip               the final model
    0.monitor.csv         SB3 Monitor log of the training episodes (one per training env)
    run.json              status (finished / failed), budget, timing, final numbers, versions
    error.txt             the traceback, if the run failed
    ENV/config.yml        the hyperparameters used (zoo keys included, sorted)
    ENV/args.yml          the run's arguments
    ENV/command.txt       a command that reproduces the run
    ENV/vecnormalize.pkl  VecNormalize statistics, if `normalize` was used
"""

from __future__ import annotations

import datetime
import glob
import json
import os
import platform
import shlex
import time
import traceback
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from zoo import registry  # noqa: E402
from zoo.envs import check_env_id, env_name, make_eval_env, make_train_env  # noqa: E402
from zoo.hyperparams import HyperparamsError, ZooConfig, check_algo_kwargs, get_hyperparams, preprocess  # noqa: E402

RUN_FILE = "run.json"
EVAL_SEED_OFFSET = 10_000  # evaluation episodes use seed + this (the same for every algorithm)


@dataclass
class RunSpec:
    """Everything that defines a run's numbers (the key `compare` resumes by)."""

    algo: str
    env: str
    seed: int = 0
    n_timesteps: int | None = None
    eval_freq: int | None = None
    eval_episodes: int = 5
    hyperparams: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def key(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self), sort_keys=True, default=str))

    def train_command(self) -> str:
        """The `smc-zoo train` command that reproduces this run."""
        parts = ["smc-zoo", "train", "--algo", self.algo, "--env", self.env, "--seed", str(self.seed)]
        if self.n_timesteps is not None:
            parts += ["-n", str(self.n_timesteps)]
        if self.eval_freq is not None:
            parts += ["--eval-freq", str(self.eval_freq)]
        parts += ["--eval-episodes", str(self.eval_episodes)]
        for option, values in (("--hyperparams", self.hyperparams), ("--env-kwargs", self.env_kwargs)):
            if values:
                parts += [option] + [f"{k}:{yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}" for k, v in values.items()]
        return " ".join(shlex.quote(p) for p in parts)


@dataclass
class Resolved:
    """A RunSpec checked and resolved: algorithm spec, hyperparameters, budget, checkpoints."""

    run: RunSpec
    spec: registry.AlgoSpec
    hyperparams: dict[str, Any]
    entry: str
    config: ZooConfig
    n_timesteps: int
    eval_freq: int


def resolve(run: RunSpec) -> Resolved:
    """Check a run's arguments and resolve its hyperparameters; ValueError on anything wrong."""
    spec = registry.get_available(run.algo)
    env_id = check_env_id(run.env)
    if env_id != run.env:
        run = RunSpec(**{**asdict(run), "env": env_id})
    overrides = dict(run.hyperparams)
    if run.env_kwargs:
        overrides["env_kwargs"] = {**(overrides.get("env_kwargs") or {}), **run.env_kwargs}
    hyperparams, entry = get_hyperparams(spec.hyperparams_path(), env_id, overrides)
    action_shape = None
    if "noise_type" in hyperparams:
        import gymnasium as gym

        probe = gym.make(env_id, **(hyperparams.get("env_kwargs") or {}))
        action_shape = probe.action_space.shape
        probe.close()
    config = preprocess(hyperparams, action_shape)
    check_algo_kwargs(config.algo_kwargs, spec.accepted_hyperparams(), run.algo)
    if spec.single_env and config.n_envs != 1:
        raise HyperparamsError(f"{run.algo} trains on a single env; n_envs must be 1, got {config.n_envs}")
    if spec.single_env and config.normalize is not None:
        raise HyperparamsError(f"{run.algo} trains on a single plain env; normalize is not supported")
    n_timesteps = run.n_timesteps if run.n_timesteps is not None else config.n_timesteps
    if n_timesteps is None:
        raise HyperparamsError(f"no budget for {run.algo} on {env_id}: pass -n STEPS or set n_timesteps in {spec.hyperparams_path()}")
    if int(n_timesteps) <= 0:
        raise HyperparamsError(f"the budget must be a positive number of environment steps, got {n_timesteps}")
    n_timesteps = int(n_timesteps)
    eval_freq = run.eval_freq if run.eval_freq is not None else max(n_timesteps // 10, 1)
    if eval_freq <= 0:
        raise HyperparamsError(f"--eval-freq must be a positive number of environment steps, got {eval_freq}")
    if eval_freq < config.n_envs:
        raise HyperparamsError(f"--eval-freq ({eval_freq}) must be at least n_envs ({config.n_envs}): one env step advances n_envs steps")
    if run.eval_episodes <= 0:
        raise HyperparamsError(f"--eval-episodes must be positive, got {run.eval_episodes}")
    return Resolved(run, spec, hyperparams, entry, config, n_timesteps, eval_freq)


def latest_run_id(log_path: str, name: str) -> int:
    """The largest N of `log_path/name_N` folders (0 if none), as rl-baselines3-zoo."""
    best = 0
    for path in glob.glob(os.path.join(glob.escape(log_path), f"{glob.escape(name)}_[0-9]*")):
        suffix = os.path.basename(path)[len(name) + 1:]
        if suffix.isdigit():
            best = max(best, int(suffix))
    return best


def versions() -> dict[str, str]:
    import gymnasium
    import mujoco
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "platform": platform.platform(), "numpy": np.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__, "mujoco": mujoco.__version__}


def _write_json(path: str, data: dict[str, Any]) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as handle:
        json.dump(data, handle, indent=2, sort_keys=True, default=float)
    os.replace(tmp, path)


def read_run(run_dir: str) -> dict[str, Any] | None:
    """The run.json of a run folder, or None if it has none (never started or killed)."""
    path = os.path.join(run_dir, RUN_FILE)
    if not os.path.exists(path):
        return None
    try:
        with open(path) as handle:
            return json.load(handle)
    except (OSError, json.JSONDecodeError):
        return None


def train(
    run: RunSpec,
    log_folder: str = "logs",
    run_dir: str | None = None,
    progress: bool = False,
    progress_position: int = 0,
    verbose: int = 0,
    num_threads: int = 1,
    command: str | None = None,
    resolved: Resolved | None = None,
    on_evaluation: Callable[[int, float], bool] | None = None,
) -> dict[str, Any]:
    """Train one run and return its run.json contents. Raises on bad arguments or a crash
    (a crash after the run folder exists is recorded there as status "failed" first).

    `on_evaluation(timesteps, mean_return)` is called after each evaluation; returning False
    stops the run there (run.json: `stopped_early`; `smc-zoo tune` prunes trials this way)."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from zoo.callbacks import CheckpointEvalCallback, StepProgressBar

    resolved = resolved or resolve(run)
    run, spec, config = resolved.run, resolved.spec, resolved.config
    name = env_name(run.env)
    if run_dir is None:
        log_path = os.path.join(log_folder, run.algo)
        run_dir = os.path.join(log_path, f"{name}_{latest_run_id(log_path, name) + 1}")
    config_dir = os.path.join(run_dir, name)
    os.makedirs(config_dir, exist_ok=True)
    with open(os.path.join(config_dir, "config.yml"), "w") as handle:
        yaml.safe_dump(json.loads(json.dumps(resolved.hyperparams, default=str)), handle, sort_keys=True)
    args = {**run.key(), "n_timesteps": resolved.n_timesteps, "eval_freq": resolved.eval_freq, "log_folder": log_folder,
            "num_threads": num_threads, "hyperparams_entry": resolved.entry, "hyperparams_file": spec.hyperparams_path()}
    with open(os.path.join(config_dir, "args.yml"), "w") as handle:
        yaml.safe_dump(args, handle, sort_keys=True)
    with open(os.path.join(config_dir, "command.txt"), "w") as handle:
        handle.write((command or run.train_command()) + "\n")

    record: dict[str, Any] = {"status": "running", "run": run.key(), "algo": run.algo, "env": run.env, "seed": run.seed,
                              "n_timesteps": resolved.n_timesteps, "eval_freq": resolved.eval_freq, "hyperparams_entry": resolved.entry,
                              "baseline": spec.baseline, "versions": versions(),
                              "started_at": datetime.datetime.now().isoformat(timespec="seconds")}
    start = time.perf_counter()
    try:
        if num_threads > 0:
            torch.set_num_threads(num_threads)
        env, counters = make_train_env(run.env, config.env_kwargs, config.n_envs, spec.single_env, config.normalize, run_dir)
        eval_env = make_eval_env(run.env, config.env_kwargs, config.normalize)
        model = spec.create(env, seed=run.seed, verbose=verbose, hyperparams=config.algo_kwargs, policy=config.policy)
        evaluation = CheckpointEvalCallback(
            eval_env, resolved.n_timesteps, resolved.eval_freq, run.eval_episodes, run.seed + EVAL_SEED_OFFSET, counters,
            log_path=os.path.join(run_dir, "evaluations.npz"), save_best=lambda m: m.save(os.path.join(run_dir, "best_model")),
            verbose=verbose, on_evaluation=on_evaluation,
        )
        callbacks = [evaluation]
        if progress:
            callbacks.append(StepProgressBar(resolved.n_timesteps, desc=f"{run.algo} {run.env} seed {run.seed}",
                                             position=progress_position, leave=progress_position == 0))
        model.learn(total_timesteps=resolved.n_timesteps, callback=CallbackList(callbacks), progress_bar=False)
        model.save(os.path.join(run_dir, name))
        if config.normalize is not None:
            model.get_vec_normalize_env().save(os.path.join(config_dir, "vecnormalize.pkl"))
    except BaseException as error:
        record.update(status="failed", error=f"{type(error).__name__}: {error}".strip(), wall_time_s=time.perf_counter() - start)
        with open(os.path.join(run_dir, "error.txt"), "w") as handle:
            handle.write(traceback.format_exc())
        _write_json(os.path.join(run_dir, RUN_FILE), record)
        raise
    wall = time.perf_counter() - start
    last = {k: v[-1] for k, v in evaluation.records.items()}
    record.update(
        status="finished",
        timesteps=int(model.num_timesteps),
        episodes=evaluation.episodes,
        stopped_early=evaluation.stopped_early,
        wall_time_s=wall,
        eval_time_s=evaluation._eval_seconds,
        train_time_s=wall - evaluation._eval_seconds,
        final={"timesteps": int(last["timesteps"]), "return_mean": float(np.mean(last["results"])),
               "success_rate": float(np.nanmean(last["successes"])) if np.isfinite(last["successes"]).any() else None,
               "task_error_mean": float(np.nanmean(last["task_errors"])) if np.isfinite(last["task_errors"]).any() else None},
        model=os.path.basename(spec.model_file(os.path.join(run_dir, name)) or name),
        finished_at=datetime.datetime.now().isoformat(timespec="seconds"),
    )
    _write_json(os.path.join(run_dir, RUN_FILE), record)
    env.close()
    eval_env.close()
    return record


def find_run_dir(log_folder: str, algo: str, env_id: str, exp_id: str | int = 0) -> str:
    """`LOGDIR/ALGO/ENV_<exp_id>`; exp_id 0 means the latest (highest N, else newest folder)."""
    name = env_name(env_id)
    log_path = os.path.join(log_folder, algo)
    if str(exp_id) not in ("0", ""):
        path = os.path.join(log_path, f"{name}_{exp_id}")
        if not os.path.isdir(path):
            raise ValueError(f"no run folder {path}")
        return path
    latest = latest_run_id(log_path, name)
    if latest > 0:
        return os.path.join(log_path, f"{name}_{latest}")
    candidates = [p for p in glob.glob(os.path.join(glob.escape(log_path), f"{glob.escape(name)}_*")) if os.path.isdir(p)]
    if not candidates:
        raise ValueError(f"no run of {algo} on {env_id} under {log_folder} (looked for {log_path}/{name}_N)")
    return max(candidates, key=os.path.getmtime)


def evaluate(algo: str, env_id: str, log_folder: str, exp_id: str | int = 0, n_episodes: int = 10, seed: int = 0,
             load_best: bool = False, deterministic: bool = True) -> dict[str, Any]:
    """Load a trained model and evaluate it on `n_episodes` seeded episodes."""
    from stable_baselines3.common.vec_env import VecNormalize

    from zoo.callbacks import evaluate_episodes

    spec = registry.get_available(algo)
    env_id = check_env_id(env_id)
    if n_episodes <= 0:
        raise ValueError(f"the number of episodes must be positive, got {n_episodes}")
    run_dir = find_run_dir(log_folder, algo, env_id, exp_id)
    name = env_name(env_id)
    config_path = os.path.join(run_dir, name, "config.yml")
    hyperparams = {}
    if os.path.exists(config_path):
        with open(config_path) as handle:
            hyperparams = yaml.safe_load(handle) or {}
    env_kwargs = hyperparams.get("env_kwargs") or {}
    base = os.path.join(run_dir, "best_model" if load_best else name)
    model_path = spec.model_file(base)
    if model_path is None:
        raise ValueError(f"no model at {base} (looked for suffixes {', '.join(spec.model_suffixes)})")
    eval_env = make_eval_env(env_id, env_kwargs, None)
    stats_path = os.path.join(run_dir, name, "vecnormalize.pkl")
    if os.path.exists(stats_path):
        eval_env = VecNormalize.load(stats_path, eval_env)
        eval_env.training, eval_env.norm_reward = False, False
    model = spec.load_model(base, env=eval_env)
    result = evaluate_episodes(model, eval_env, n_episodes, seed, deterministic)
    eval_env.close()
    successes, errors = result["successes"], result["task_errors"]
    return {
        "run_dir": run_dir, "model": model_path, "episodes": n_episodes,
        "return_mean": float(result["returns"].mean()), "return_std": float(result["returns"].std()),
        "length_mean": float(result["lengths"].mean()),
        "success_rate": float(np.nanmean(successes)) if np.isfinite(successes).any() else None,
        "task_error_mean": float(np.nanmean(errors)) if np.isfinite(errors).any() else None,
        "task_error_std": float(np.nanstd(errors)) if np.isfinite(errors).any() else None,
    }
