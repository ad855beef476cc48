"""Train one run in the rl-baselines3-zoo layout, and evaluate a trained one.

A run lives in `LOGDIR/ALGO/ENV_N/` (ENV is the env id with '/' and ':' as '-'):

    evaluations.npz       evaluations at the checkpoints (see zoo.callbacks; absent with --eval-freq -1)
    best_model.zip        the best model by mean evaluation return (suffix per algorithm)
    ENV.zip               the final model
    0.monitor.csv         SB3 Monitor log of the training episodes (one per training env)
    run.json              status (finished / failed), budget, timing, final numbers, versions
    error.txt             the traceback, if the run failed
    ENV/config.yml        the hyperparameters used (zoo keys included, sorted)
    ENV/args.yml          the run's arguments
    ENV/command.txt       a command that reproduces the run
    ENV/vecnormalize.pkl  VecNormalize statistics, if `normalize` was used
    videos/               what `smc-zoo evaluate --video N` recorded

`evaluate` loads `ENV.zip` / `best_model.zip` (SB3 zips hold pickles) and `vecnormalize.pkl`
(a pickle): loading a run folder runs code from it, so only load runs you trust.
"""

from __future__ import annotations

import datetime
import glob
import json
import math
import os
import platform
import shlex
import time
import traceback
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from zoo import EVAL_OFF, EVAL_SEED_OFFSET, registry  # noqa: E402
from zoo.envs import check_env_id, env_name, make_env, make_eval_env, make_train_env  # noqa: E402
from zoo.hyperparams import (  # noqa: E402
    EnvSettings,
    HyperparamsError,
    ZooConfig,
    check_algo_kwargs,
    check_algo_types,
    env_settings,
    get_hyperparams,
    preprocess,
)

RUN_FILE = "run.json"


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
    eval_seed_offset: int = EVAL_SEED_OFFSET
    reset_options: dict[str, Any] = field(default_factory=dict)
    stop_at_success: float | None = None  # stop at the first checkpoint with at least this success rate

    def key(self) -> dict[str, Any]:
        key = json.loads(json.dumps(asdict(self), sort_keys=True, default=str))
        if self.stop_at_success is None:  # runs made before the option existed keep their key
            del key["stop_at_success"]
        return key

    def train_command(self) -> str:
        """The `smc-zoo train` command that reproduces this run."""
        parts = ["smc-zoo", "train", "--algo", self.algo, "--env", self.env, "--seed", str(self.seed)]
        if self.n_timesteps is not None:
            parts += ["-n", str(self.n_timesteps)]
        if self.eval_freq is not None:
            parts += ["--eval-freq", str(self.eval_freq)]
        parts += ["--eval-episodes", str(self.eval_episodes)]
        if self.eval_seed_offset != EVAL_SEED_OFFSET:
            parts += ["--eval-seed-offset", str(self.eval_seed_offset)]
        if self.stop_at_success is not None:
            parts += ["--stop-at-success", str(self.stop_at_success)]
        for option, values in (("--hyperparams", self.hyperparams), ("--env-kwargs", self.env_kwargs),
                               ("--reset-options", self.reset_options)):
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
    eval_freq: int  # EVAL_OFF: no evaluation

    @property
    def evaluates(self) -> bool:
        return self.eval_freq != EVAL_OFF


def probe_env(env_id: str, settings: EnvSettings) -> tuple[Any, Any]:
    """Make the env once with the run's settings (and reset it if there are reset options): its
    (observation_space, action_space). Bad env_kwargs, reset_options or wrappers fail here, before any run folder exists."""
    try:
        env = make_env(env_id, settings)
    except Exception as error:  # noqa: BLE001 - any failure of the env's constructor is the user's arguments
        wrappers = f" and env_wrapper {[c.__name__ for c, _ in settings.wrappers]}" if settings.wrappers else ""
        raise HyperparamsError(f"cannot make {env_id} with env_kwargs {settings.env_kwargs} (--env-kwargs, or the file's env_kwargs)"
                               f"{wrappers}: {type(error).__name__}: {error}") from error
    try:
        if settings.reset_options:
            try:
                env.reset(seed=0)
            except Exception as error:  # noqa: BLE001
                raise HyperparamsError(f"{env_id} refuses reset_options {settings.reset_options} (--reset-options, or the file's "
                                       f"reset_options): {type(error).__name__}: {error}") from error
        return env.observation_space, env.action_space
    finally:
        env.close()


def resolve(run: RunSpec) -> Resolved:
    """Check a run's arguments and resolve its hyperparameters; ValueError on anything wrong."""
    import gymnasium as gym

    spec = registry.get_available(run.algo)
    env_id = check_env_id(run.env)
    if env_id != run.env:
        run = RunSpec(**{**asdict(run), "env": env_id})
    overrides = dict(run.hyperparams)
    for key, values in (("env_kwargs", run.env_kwargs), ("reset_options", run.reset_options)):
        if values:
            overrides[key] = {**(overrides.get(key) or {}), **values}
    hyperparams, entry = get_hyperparams(spec.hyperparams_path(), env_id, overrides)
    observation_space, action_space = probe_env(env_id, env_settings(hyperparams))
    config = preprocess(hyperparams, action_space.shape if isinstance(action_space, gym.spaces.Box) else None)
    check_algo_kwargs(config.algo_kwargs, spec.accepted_hyperparams(), run.algo)
    config.algo_kwargs = check_algo_types(config.algo_kwargs, spec.hyperparam_hints(), run.algo)
    buffer = config.algo_kwargs.get("replay_buffer_class")
    if buffer is not None and buffer.__name__ == "HerReplayBuffer" and not isinstance(observation_space, gym.spaces.Dict):
        raise HyperparamsError(f"{run.algo}: HerReplayBuffer needs a goal-conditioned env (a Dict observation with observation, "
                               f"achieved_goal and desired_goal); {env_id} with env_kwargs {config.env_kwargs} gives {observation_space}. "
                               "SMC goal-reaching tasks give one with --env-kwargs obs_mode:goal")
    if run.eval_seed_offset < 0:
        raise HyperparamsError(f"--eval-seed-offset must be >= 0, got {run.eval_seed_offset}")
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
    if eval_freq <= 0 and eval_freq != EVAL_OFF:
        raise HyperparamsError(f"--eval-freq must be a positive number of environment steps, or -1 for no evaluation, got {eval_freq}")
    if eval_freq != EVAL_OFF and eval_freq < config.n_envs:
        raise HyperparamsError(f"--eval-freq ({eval_freq}) must be at least n_envs ({config.n_envs}): one env step advances n_envs steps")
    if run.eval_episodes <= 0:
        raise HyperparamsError(f"--eval-episodes must be positive, got {run.eval_episodes}")
    if run.stop_at_success is not None and not 0 < run.stop_at_success <= 1:
        raise HyperparamsError(f"--stop-at-success is a success rate in (0, 1], got {run.stop_at_success}")
    if run.stop_at_success is not None and eval_freq == EVAL_OFF:
        raise HyperparamsError("--stop-at-success needs evaluations: it cannot be used with --eval-freq -1")
    return Resolved(run, spec, hyperparams, entry, config, n_timesteps, eval_freq)


def create_run_dir(log_path: str, name: str) -> str:
    """Create `log_path/name_N` with N = latest run id + 1, atomically: if another process took
    that N first (os.mkdir fails), try the next one."""
    os.makedirs(log_path, exist_ok=True)
    run_id = latest_run_id(log_path, name) + 1
    while True:
        path = os.path.join(log_path, f"{name}_{run_id}")
        try:
            os.mkdir(path)
            return path
        except FileExistsError:
            run_id += 1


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


def write_json(path: str, data: dict[str, Any]) -> None:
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


def close_envs(*envs: Any) -> None:
    """Close every env given (None skipped); a failing close is a warning, so the others still close."""
    for env in envs:
        if env is None:
            continue
        try:
            env.close()
        except Exception as error:  # noqa: BLE001 - closing must not hide the run's own error
            warnings.warn(f"closing {type(env).__name__} failed: {type(error).__name__}: {error}", stacklevel=2)


def write_run_files(run_dir: str, env_id: str, hyperparams: dict[str, Any], args: dict[str, Any], command: str) -> str:
    """Write RUN/ENV/config.yml (the hyperparameters used), args.yml (the run's arguments) and command.txt; returns RUN/ENV."""
    config_dir = os.path.join(run_dir, env_name(env_id))
    os.makedirs(config_dir, exist_ok=True)
    with open(os.path.join(config_dir, "config.yml"), "w") as handle:
        yaml.safe_dump(json.loads(json.dumps(hyperparams, default=str)), handle, sort_keys=True)
    with open(os.path.join(config_dir, "args.yml"), "w") as handle:
        yaml.safe_dump(json.loads(json.dumps(args, default=str)), handle, sort_keys=True)
    with open(os.path.join(config_dir, "command.txt"), "w") as handle:
        handle.write(command + "\n")
    return config_dir


def record_failure(run_dir: str, record: dict[str, Any], error: BaseException, start: float) -> None:
    """Record a crashed run: run.json with status "failed" and the error, error.txt with the traceback (call inside `except`)."""
    record.update(status="failed", error=f"{type(error).__name__}: {error}".strip(), wall_time_s=time.perf_counter() - start)
    with open(os.path.join(run_dir, "error.txt"), "w") as handle:
        handle.write(traceback.format_exc())
    write_json(os.path.join(run_dir, RUN_FILE), record)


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
    """Train one run and return its run.json contents plus `run_dir`. Raises on bad arguments or a
    crash (a crash after the run folder exists is recorded there as status "failed" first); the
    envs are closed either way.

    Without `run_dir`, the run goes to a new `LOGDIR/ALGO/ENV_N` (created atomically, so two
    trainings at once never share a folder). `on_evaluation(timesteps, mean_return)` is called
    after each evaluation; returning False stops the run there (run.json: `stopped_early`;
    `smc-zoo tune` prunes trials this way)."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from zoo.callbacks import CheckpointEvalCallback, StepProgressBar

    resolved = resolved or resolve(run)
    run, spec, config = resolved.run, resolved.spec, resolved.config
    name = env_name(run.env)
    if run_dir is None:
        run_dir = create_run_dir(os.path.join(log_folder, run.algo), name)
    config_dir = write_run_files(
        run_dir, run.env, {**resolved.hyperparams, "n_timesteps": resolved.n_timesteps},  # the budget this run used (-n or the file's)
        {**run.key(), "n_timesteps": resolved.n_timesteps, "eval_freq": resolved.eval_freq, "log_folder": log_folder,
         "num_threads": num_threads, "hyperparams_entry": resolved.entry, "hyperparams_file": spec.hyperparams_path()},
        command or run.train_command())

    record: dict[str, Any] = {"status": "running", "run": run.key(), "algo": run.algo, "env": run.env, "seed": run.seed,
                              "n_timesteps": resolved.n_timesteps, "eval_freq": resolved.eval_freq,
                              "eval_seed_offset": run.eval_seed_offset, "hyperparams_entry": resolved.entry,
                              "baseline": spec.baseline, "versions": versions(),
                              "started_at": datetime.datetime.now().isoformat(timespec="seconds")}
    start = time.perf_counter()
    env = eval_env = None
    try:
        if num_threads > 0:
            torch.set_num_threads(num_threads)
        env, counters = make_train_env(run.env, config.env, config.n_envs, spec.single_env, config.normalize, run_dir)
        if resolved.evaluates:
            eval_env = make_eval_env(run.env, config.env, config.normalize)
        model = spec.create(env, seed=run.seed, verbose=verbose, hyperparams=config.algo_kwargs, policy=config.policy)
        bar = None
        if progress:
            bar = StepProgressBar(resolved.n_timesteps, desc=f"{run.algo} {run.env} seed {run.seed}",
                                  position=progress_position, leave=progress_position == 0)
        evaluation = CheckpointEvalCallback(
            eval_env, resolved.n_timesteps, resolved.eval_freq, run.eval_episodes, run.seed + run.eval_seed_offset, counters,
            log_path=os.path.join(run_dir, "evaluations.npz"), save_best=lambda m: m.save(os.path.join(run_dir, "best_model")),
            verbose=verbose, on_evaluation=on_evaluation, progress=bar, stop_at_success=run.stop_at_success,
        )
        callbacks = ([bar] if bar else []) + [evaluation]  # the bar first: it starts its clock before the step-0 evaluation
        model.learn(total_timesteps=resolved.n_timesteps, callback=CallbackList(callbacks), progress_bar=False)
        model.save(os.path.join(run_dir, name))
        if config.normalize is not None:
            model.get_vec_normalize_env().save(os.path.join(config_dir, "vecnormalize.pkl"))
    except BaseException as error:
        record_failure(run_dir, record, error, start)
        raise
    finally:
        close_envs(env, eval_env)
    wall = time.perf_counter() - start
    final = None
    if evaluation.records["timesteps"]:
        last = {k: v[-1] for k, v in evaluation.records.items()}
        final = {"timesteps": int(last["timesteps"]), "return_mean": float(np.mean(last["results"])),
                 "success_rate": float(np.nanmean(last["successes"])) if np.isfinite(last["successes"]).any() else None,
                 "task_error_mean": float(np.nanmean(last["task_errors"])) if np.isfinite(last["task_errors"]).any() else None}
    record.update(
        status="finished",
        timesteps=int(model.num_timesteps),
        episodes=evaluation.episodes,
        stopped_early=evaluation.stopped_early,
        stopped_at_success=evaluation.reached_success,
        wall_time_s=wall,
        eval_time_s=evaluation.eval_seconds,
        train_time_s=wall - evaluation.eval_seconds,
        final=final,
        model=os.path.basename(spec.model_file(os.path.join(run_dir, name)) or name),
        finished_at=datetime.datetime.now().isoformat(timespec="seconds"),
    )
    write_json(os.path.join(run_dir, RUN_FILE), record)
    return {**record, "run_dir": run_dir}


def _run_folders(log_path: str, name: str) -> list[str]:
    """The run folders `log_path/name_*`, latest first: `name_N` by N descending, then the others (name_seed0, ...) newest first."""
    numbered, others = [], []
    for path in glob.glob(os.path.join(glob.escape(log_path), f"{glob.escape(name)}_*")):
        if not os.path.isdir(path):
            continue
        suffix = os.path.basename(path)[len(name) + 1:]
        (numbered if suffix.isdigit() else others).append(path)
    numbered.sort(key=lambda p: int(os.path.basename(p)[len(name) + 1:]), reverse=True)
    others.sort(key=os.path.getmtime, reverse=True)
    return numbered + others


def _why_not_finished(path: str) -> str:
    record = read_run(path)
    if record is None:
        return "has no run.json (still running, or killed)"
    if record.get("status") == "running":
        return "is still running (or was killed)"
    return f"failed ({record.get('error', 'no error recorded')}; see {os.path.join(path, 'error.txt')})"


def find_run_dir(log_folder: str, algo: str, env_id: str, exp_id: str | int = 0) -> tuple[str, str | None]:
    """(`LOGDIR/ALGO/ENV_<exp_id>`, a note or None). exp_id 0 means the latest finished run: runs
    that failed or are unfinished are skipped, and the note says which were and which run was picked."""
    name = env_name(env_id)
    log_path = os.path.join(log_folder, algo)
    if str(exp_id) not in ("0", ""):
        path = os.path.join(log_path, f"{name}_{exp_id}")
        if not os.path.isdir(path):
            raise ValueError(f"no run folder {path}")
        record = read_run(path)
        if record is None or record.get("status") != "finished":
            raise ValueError(f"run {path} {_why_not_finished(path)}; pick a finished one with --exp-id, or --exp-id 0 for the latest finished")
        return path, None
    folders = _run_folders(log_path, name)
    if not folders:
        raise ValueError(f"no run of {algo} on {env_id} under {log_folder} (looked for {log_path}/{name}_N)")
    for index, path in enumerate(folders):
        record = read_run(path)
        if record is not None and record.get("status") == "finished":
            if index == 0:
                return path, None
            skipped = folders[0]
            return path, (f"the latest run, {os.path.basename(skipped)}, {_why_not_finished(skipped)}"
                          + (f" ({index - 1} more unfinished)" if index > 1 else "")
                          + f"; using {os.path.basename(path)}, the latest finished run")
    raise ValueError(f"no finished run of {algo} on {env_id} under {log_path}: the latest, {os.path.basename(folders[0])}, "
                     f"{_why_not_finished(folders[0])}")


def run_env_settings(run_dir: str, env_id: str, reset_options: dict[str, Any] | None = None,
                     env_kwargs: dict[str, Any] | None = None) -> EnvSettings:
    """The env settings a run trained with (its config.yml), with `reset_options` and `env_kwargs` laid over its own."""
    config_path = os.path.join(run_dir, env_name(env_id), "config.yml")
    hyperparams: dict[str, Any] = {}
    if os.path.exists(config_path):
        with open(config_path) as handle:
            hyperparams = yaml.safe_load(handle) or {}
    if reset_options:
        hyperparams["reset_options"] = {**(hyperparams.get("reset_options") or {}), **reset_options}
    if env_kwargs:
        hyperparams["env_kwargs"] = {**(hyperparams.get("env_kwargs") or {}), **env_kwargs}
    return env_settings(hyperparams)


def evaluate(algo: str, env_id: str, log_folder: str, exp_id: str | int = 0, n_episodes: int | None = 10, seed: int = 0,
             load_best: bool = False, deterministic: bool = True, n_timesteps: int | None = None,
             reset_options: dict[str, Any] | None = None, video_episodes: int = 0,
             env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Load a trained model and evaluate it on seeded episodes: `n_episodes` of them, or, given
    `n_timesteps` (rl-baselines3-zoo's enjoy -n), as many whole episodes as that many steps make.

    `reset_options` (e.g. a perturbation) and `env_kwargs` (e.g. PourBandit's held-out mugs,
    `{"mugs": "test"}`) are laid over the run's own; `video_episodes` > 0 also
    records that many episodes into `RUN/videos/` (see zoo.video). The model files and
    vecnormalize.pkl are unpickled: only load runs you trust."""
    from stable_baselines3.common.vec_env import VecNormalize

    from zoo.callbacks import evaluate_episodes

    spec = registry.get_available(algo)
    env_id = check_env_id(env_id)
    if n_timesteps is not None and n_timesteps <= 0:
        raise ValueError(f"-n/--n-timesteps must be a positive number of steps, got {n_timesteps}")
    if n_timesteps is None and (n_episodes is None or n_episodes <= 0):
        raise ValueError(f"the number of episodes must be positive, got {n_episodes}")
    if video_episodes < 0:
        raise ValueError(f"--video must be a number of episodes >= 0, got {video_episodes}")
    run_dir, note = find_run_dir(log_folder, algo, env_id, exp_id)
    name = env_name(env_id)
    settings = run_env_settings(run_dir, env_id, reset_options, env_kwargs)
    if env_kwargs:
        probe_env(env_id, settings)  # bad env_kwargs fail here, with the argument named
    base = os.path.join(run_dir, "best_model" if load_best else name)
    model_path = spec.model_file(base)
    if model_path is None:
        raise ValueError(f"no model at {base} (looked for suffixes {', '.join(spec.model_suffixes)})")
    stats_path = os.path.join(run_dir, name, "vecnormalize.pkl")
    eval_env = make_eval_env(env_id, settings, None)
    try:
        if n_timesteps is not None:
            length = eval_env.envs[0].spec.max_episode_steps if eval_env.envs[0].spec is not None else None
            if not length:
                raise ValueError(f"-n counts steps, and {env_id} has no max_episode_steps to turn them into episodes; use --episodes")
            n_episodes = math.ceil(n_timesteps / length)
        if os.path.exists(stats_path):
            eval_env = VecNormalize.load(stats_path, eval_env)  # a pickle: see the module docstring
            eval_env.training, eval_env.norm_reward = False, False
        model = spec.load_model(base, env=eval_env)
        result = evaluate_episodes(model, eval_env, n_episodes, seed, deterministic)
        video = None
        if video_episodes:
            from zoo.video import record_video

            video = record_video(model, env_id, settings, stats_path if os.path.exists(stats_path) else None, video_episodes, seed,
                                 deterministic, os.path.join(run_dir, "videos", f"{'best_model' if load_best else name}-seed{seed}"))
    finally:
        close_envs(eval_env)
    successes, errors = result["successes"], result["task_errors"]
    return {
        "run_dir": run_dir, "note": note, "model": model_path, "episodes": n_episodes, "steps": int(result["lengths"].sum()),
        "reset_options": settings.reset_options, "env_kwargs": settings.env_kwargs, "video": video,
        "return_mean": float(result["returns"].mean()), "return_std": float(result["returns"].std()),
        "length_mean": float(result["lengths"].mean()),
        "success_rate": float(np.nanmean(successes)) if np.isfinite(successes).any() else None,
        "task_error_mean": float(np.nanmean(errors)) if np.isfinite(errors).any() else None,
        "task_error_std": float(np.nanstd(errors)) if np.isfinite(errors).any() else None,
    }
