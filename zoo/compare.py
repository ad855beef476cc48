"""Every algorithm on every env for every seed: resumable, locally or on Ray.

Runs live in `LOGDIR/ALGO/ENV_seed<S>/` (the train layout with the seed as run id). A run
counts as done when its `run.json` says "finished" and was made with the same settings
(`RunSpec.key()`); anything else (missing, failed, killed half-way) is redone from
scratch. A crash is recorded in the run's `run.json` and `error.txt`; the others go on.
While runs execute, `LOGDIR/.smc-zoo.lock` holds the log folder (`LogFolderLock`), so that a
second `compare` on the same folder stops at once instead of deleting the first one's runs.
"""

from __future__ import annotations

import datetime
import io
import json
import multiprocessing
import os
import posixpath
import shutil
import socket
import sys
import tarfile
import tempfile
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from typing import Any

from zoo import plural, registry
from zoo.envs import check_env_id, env_name
from zoo.hyperparams import get_hyperparams
from zoo.train import EVAL_OFF, EVAL_SEED_OFFSET, RunSpec, read_run, resolve, train

RAY_MISSING = "the ray backend needs Ray: pip install 'smc-gym[ray]'  (or: pip install 'ray>=2.9')"
LOCK_FILE = ".smc-zoo.lock"
KEY_DEFAULTS = {"eval_seed_offset": EVAL_SEED_OFFSET, "reset_options": {}}  # RunSpec fields added after runs were made


class LogFolderBusy(ValueError):
    """Another process holds the log folder's lock."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


class LogFolderLock:
    """An exclusive lock on a log folder: the file LOGDIR/.smc-zoo.lock, created with O_CREAT | O_EXCL,
    holding the holder's pid, host, start time and command.

    A lock left by a process that is gone (same host, pid no longer running) is stale and taken
    over; any other existing lock raises LogFolderBusy naming its holder. Use as a context manager.
    """

    def __init__(self, log_folder: str, command: str | None = None) -> None:
        self.path = os.path.join(log_folder, LOCK_FILE)
        self.command = command or " ".join(sys.argv)
        self.held = False

    def holder(self) -> dict[str, Any] | None:
        """The lock file's contents, {} if unreadable, None if there is no lock."""
        try:
            with open(self.path) as handle:
                data = json.load(handle)
            return data if isinstance(data, dict) else {}
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {}

    def acquire(self) -> None:
        os.makedirs(os.path.dirname(self.path) or ".", exist_ok=True)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started_at": datetime.datetime.now().isoformat(timespec="seconds"),
              "command": self.command}
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self.holder()
                if holder is None:
                    continue  # released meanwhile: try again
                if holder.get("host") == me["host"] and isinstance(holder.get("pid"), int) and not _pid_alive(holder["pid"]):
                    os.remove(self.path)  # stale: its process is gone
                    continue
                who = (f"pid {holder.get('pid')} on {holder.get('host')} since {holder.get('started_at')}: {holder.get('command')}"
                       if holder else "a lock file that cannot be read")
                raise LogFolderBusy(f"log folder {os.path.dirname(self.path) or '.'} is in use by {who}. Wait for it to finish, use "
                                    f"another -f LOGDIR, or delete {self.path} if that process is gone") from None
            with os.fdopen(fd, "w") as handle:
                json.dump(me, handle)
            self.held = True
            return
        raise LogFolderBusy(f"could not take the lock {self.path} (it keeps changing hands)")

    def release(self) -> None:
        if self.held:
            holder = self.holder()
            if holder and holder.get("pid") == os.getpid():
                os.remove(self.path)
            self.held = False

    def __enter__(self) -> LogFolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()


def run_dir_of(log_folder: str, run: RunSpec) -> str:
    return os.path.join(log_folder, run.algo, f"{env_name(run.env)}_seed{run.seed}")


def default_budget(algos: list[str], env_id: str, hyperparams: dict[str, Any]) -> int | None:
    """The budget for an env when -n is not given: the largest n_timesteps of the algorithms' files."""
    budgets = []
    for algo in algos:
        hp, _ = get_hyperparams(registry.get(algo).hyperparams_path(), env_id, hyperparams)
        if hp.get("n_timesteps") is not None:
            budgets.append(int(float(hp["n_timesteps"])))
    return max(budgets) if budgets else None


def plan(
    algos: list[str], envs: list[str], seeds: list[int], n_timesteps: int | None = None, eval_freq: int | None = None,
    eval_episodes: int = 5, hyperparams: dict[str, Any] | None = None, env_kwargs: dict[str, Any] | None = None,
    eval_seed_offset: int = EVAL_SEED_OFFSET, reset_options: dict[str, Any] | None = None,
    stop_at_success: float | None = None,
) -> list[RunSpec]:
    """The run list (validated: unknown or unavailable algorithms and envs, bad budgets raise)."""
    if not algos or not envs or not seeds:
        raise ValueError("compare needs at least one algorithm (--algos), one env (--envs) and one seed (--seeds N)")
    if eval_freq == EVAL_OFF:
        raise ValueError("compare needs evaluations for its report: --eval-freq -1 (no evaluation) is for train only")
    for algo in algos:
        registry.get_available(algo)
    envs = [check_env_id(env) for env in envs]
    if n_timesteps is not None and n_timesteps <= 0:
        raise ValueError(f"the budget must be a positive number of environment steps, got -n {n_timesteps}")
    runs = []
    for env in envs:
        budget = n_timesteps if n_timesteps is not None else default_budget(algos, env, hyperparams or {})
        for algo in algos:
            for seed in seeds:
                run = RunSpec(algo=algo, env=env, seed=seed, n_timesteps=budget, eval_freq=eval_freq, eval_episodes=eval_episodes,
                              hyperparams=dict(hyperparams or {}), env_kwargs=dict(env_kwargs or {}),
                              eval_seed_offset=eval_seed_offset, reset_options=dict(reset_options or {}),
                              stop_at_success=stop_at_success)
                resolve(run)  # fail at once on bad hyperparameters, budgets, frequencies
                runs.append(run)
    return runs


def status(log_folder: str, run: RunSpec) -> str:
    """'finished', 'failed', 'missing' or 'different' (finished with other settings)."""
    record = read_run(run_dir_of(log_folder, run))
    if record is None:
        return "missing"
    if record.get("status") != "finished":
        return "failed"
    stored = {**KEY_DEFAULTS, **(record.get("run") or {})}  # runs from before these settings existed had their defaults
    return "finished" if stored == run.key() else "different"


def execute(run: dict[str, Any], log_folder: str, progress_position: int | None = None, num_threads: int = 1) -> dict[str, Any]:
    """Train one run from scratch into its folder; never raises for a crash of the run itself."""
    spec = RunSpec(**run)
    run_dir = run_dir_of(log_folder, spec)
    if os.path.exists(run_dir):
        shutil.rmtree(run_dir)
    try:
        return train(spec, log_folder=log_folder, run_dir=run_dir, progress=progress_position is not None,
                     progress_position=progress_position or 0, num_threads=num_threads)
    except Exception as error:  # noqa: BLE001 - recorded, the other runs go on
        record = read_run(run_dir) or {}
        if record.get("status") != "failed":  # failed before the run folder existed
            os.makedirs(run_dir, exist_ok=True)
            with open(os.path.join(run_dir, "error.txt"), "w") as handle:
                handle.write(traceback.format_exc())
        return {**record, "status": "failed", "run": spec.key(), "algo": spec.algo, "env": spec.env, "seed": spec.seed,
                "error": record.get("error") or f"{type(error).__name__}: {error}"}


_SLOT: int | None = None


def _init_worker(slots: Any, progress: bool) -> None:
    global _SLOT
    os.environ.setdefault("MUJOCO_GL", "egl")
    _SLOT = slots.get() if progress else None


def _pool_execute(run: dict[str, Any], log_folder: str, num_threads: int) -> dict[str, Any]:
    return execute(run, log_folder, None if _SLOT is None else _SLOT, num_threads)


def _ray_execute(run: dict[str, Any], num_threads: int) -> tuple[dict[str, Any], bytes]:
    """On a Ray worker: train into a temporary folder and send the run folder back as a tar."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    with tempfile.TemporaryDirectory(prefix="smc-zoo-") as folder:
        record = execute(run, folder, None, num_threads)
        run_dir = run_dir_of(folder, RunSpec(**run))
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
            if os.path.isdir(run_dir):
                tar.add(run_dir, arcname=".")
        return record, buffer.getvalue()


def _inside(name: str) -> bool:
    """Whether a relative archive path stays inside the folder it is extracted to."""
    normal = posixpath.normpath(name.replace("\\", "/"))
    return not (name.startswith(("/", "\\")) or os.path.isabs(name) or normal == ".." or normal.startswith("../")
                or (len(name) > 1 and name[1] == ":"))


def checked_members(tar: tarfile.TarFile) -> list[tarfile.TarInfo]:
    """Every member of `tar`, refusing (ValueError) absolute paths, '..', links that leave the folder,
    and anything but files, folders and such links: the check made on every Python version,
    before tarfile's own "data" filter where it exists."""
    members = tar.getmembers()
    for member in members:
        if not _inside(member.name):
            raise ValueError(f"refusing to extract {member.name!r}: it would land outside the run folder")
        if member.issym() or member.islnk():
            # a hard link names a member of the archive; a symbolic link is relative to its own folder
            target = member.linkname if member.islnk() else posixpath.join(posixpath.dirname(member.name), member.linkname)
            if posixpath.isabs(member.linkname) or not _inside(target):
                raise ValueError(f"refusing to extract {member.name!r}: a link to {member.linkname!r}, outside the run folder")
        elif not (member.isfile() or member.isdir()):
            raise ValueError(f"refusing to extract {member.name!r}: not a file or folder")
    return members


def safe_extract(data: bytes, folder: str) -> None:
    """Extract a tar.gz into `folder` after `checked_members` (with filter="data" too where tarfile has it)."""
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        members = checked_members(tar)
        if hasattr(tarfile, "data_filter"):  # Python >= 3.10.12 / 3.11.4
            tar.extractall(folder, members=members, filter="data")
        else:
            tar.extractall(folder, members=members)  # noqa: S202 - every member checked above


def _unpack(data: bytes, run_dir: str) -> None:
    """Replace `run_dir` with a Ray worker's archive of it (extracted beside it first, so a refused archive changes nothing)."""
    parent = os.path.dirname(run_dir) or "."
    os.makedirs(parent, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=".unpack-", dir=parent)
    try:
        safe_extract(data, staging)
        if os.path.exists(run_dir):
            shutil.rmtree(run_dir)
        os.replace(staging, run_dir)
    finally:
        if os.path.exists(staging):
            shutil.rmtree(staging)


def run_all(
    runs: list[RunSpec], log_folder: str, backend: str = "local", n_jobs: int = 1, ray_address: str | None = None,
    progress: bool = True, overwrite: bool = False, num_threads: int = 1, command: str | None = None,
) -> list[dict[str, Any]]:
    """Run what is not finished yet; return one record per run (finished, failed or skipped).

    Holds the log folder's lock (LogFolderLock) throughout; LogFolderBusy if another process has it."""
    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}; accepted: local, ray")
    if n_jobs < 1:
        raise ValueError(f"--n-jobs must be >= 1, got {n_jobs}")
    with LogFolderLock(log_folder, command):
        return _run_all_locked(runs, log_folder, backend, n_jobs, ray_address, progress, overwrite, num_threads)


def _run_all_locked(runs: list[RunSpec], log_folder: str, backend: str, n_jobs: int, ray_address: str | None, progress: bool,
                    overwrite: bool, num_threads: int) -> list[dict[str, Any]]:
    from tqdm import tqdm

    states = {id(run): status(log_folder, run) for run in runs}
    different = [run for run in runs if states[id(run)] == "different"]
    if different and not overwrite:
        names = ", ".join(run_dir_of(log_folder, run) for run in different[:3])
        raise ValueError(f"{plural(len(different), 'run folder')} hold finished runs made with other settings ({names}, ...): "
                         f"use another -f LOGDIR, or --overwrite to redo them")
    records: dict[int, dict[str, Any]] = {id(run): read_run(run_dir_of(log_folder, run)) for run in runs if states[id(run)] == "finished"}
    todo = [run for run in runs if states[id(run)] != "finished"]
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as error:
            raise RuntimeError(RAY_MISSING) from error
    bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc="runs", unit="run", position=0, disable=not progress,
               dynamic_ncols=True)
    if len(runs) > len(todo):
        bar.write(f"skipping {plural(len(runs) - len(todo), 'finished run')} in {log_folder}")

    def done(run: RunSpec, record: dict[str, Any]) -> None:
        records[id(run)] = record
        if record.get("status") != "finished":
            bar.write(f"run failed: {run.algo} on {run.env} seed {run.seed}: {record.get('error')}")
        bar.update(1)

    try:
        if not todo:
            pass
        elif backend == "ray":
            _run_ray(todo, log_folder, n_jobs, ray_address, num_threads, done)
        elif n_jobs == 1:
            for run in todo:
                done(run, execute(asdict(run), log_folder, 1 if progress else None, num_threads))
        else:
            _run_pool(todo, log_folder, n_jobs, progress, num_threads, done)
    finally:
        bar.close()
    return [records[id(run)] for run in runs]


def _run_pool(todo: list[RunSpec], log_folder: str, n_jobs: int, progress: bool, num_threads: int, done) -> None:
    """The runs in a pool of n_jobs spawned processes; each worker owns a progress-bar line."""
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager:
        slots = manager.Queue()
        for slot in range(1, n_jobs + 1):
            slots.put(slot)
        with ProcessPoolExecutor(max_workers=n_jobs, mp_context=context, initializer=_init_worker, initargs=(slots, progress)) as pool:
            futures = {pool.submit(_pool_execute, asdict(run), log_folder, num_threads): run for run in todo}
            for future in as_completed(futures):
                run = futures[future]
                try:
                    record = future.result()
                except Exception as error:  # noqa: BLE001 - a worker died (segfault, out of memory)
                    record = {"status": "failed", "run": run.key(), "algo": run.algo, "env": run.env, "seed": run.seed,
                              "error": f"worker died: {type(error).__name__}: {error}"}
                done(run, record)


def _run_ray(todo: list[RunSpec], log_folder: str, n_jobs: int, address: str | None, num_threads: int, done) -> None:
    """The same runs as Ray tasks (1 CPU each, at most n_jobs in flight); results come back as tars."""
    import ray

    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address, "include_dashboard": False, "log_to_driver": False,
                                  "runtime_env": {"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}}}
        if address is None:
            kwargs["num_cpus"] = n_jobs
        ray.init(**kwargs)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)
        pending: dict[Any, RunSpec] = {}
        queue = list(todo)
        while queue or pending:
            while queue and len(pending) < n_jobs:
                run = queue.pop(0)
                pending[remote.remote(asdict(run), num_threads)] = run
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                run = pending.pop(ref)
                try:
                    record, data = ray.get(ref)
                    _unpack(data, run_dir_of(log_folder, run))
                except Exception as error:  # noqa: BLE001 - the worker or the node died
                    record = {"status": "failed", "run": run.key(), "algo": run.algo, "env": run.env, "seed": run.seed,
                              "error": f"ray task failed: {type(error).__name__}: {error}"}
                done(run, record)
    finally:
        if started:
            ray.shutdown()
