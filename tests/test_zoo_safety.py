"""The zoo's resource and concurrency safety: envs closed on failure, atomic run folders, the log-folder lock, safe archive extraction."""

import io
import json
import os
import socket
import subprocess
import sys
import tarfile

import pytest

import zoo.train
from conftest import run_cli
from zoo import compare, registry
from zoo.compare import LOCK_FILE, LogFolderBusy, LogFolderLock, safe_extract

ENV = "SMC/ArmDynamics-v0"
ENV_DIR = "SMC-ArmDynamics-v0"
SAC_FILE = os.path.join(registry.HYPERPARAMS_DIR, "sac.yml")


def failing_make(env, seed=None, verbose=0, **hyperparams):
    raise RuntimeError("model factory failed")


@pytest.fixture
def failing_algo():
    """An algorithm whose construction raises (after the zoo made its training and evaluation envs)."""
    registry.register(registry.AlgoSpec(name="failing", target="stable_baselines3:SAC", make=failing_make, hyperparams_file=SAC_FILE))
    yield "failing"
    registry.unregister("failing")


@pytest.fixture
def closed(monkeypatch):
    """Records which of the zoo's envs get closed: {"train": n, "eval": n} (spied on zoo.train's env factories)."""
    counts = {"train": 0, "eval": 0}

    def spy(env, kind):
        original = env.close

        def close():
            counts[kind] += 1
            original()

        env.close = close
        return env

    real_train, real_eval = zoo.train.make_train_env, zoo.train.make_eval_env
    monkeypatch.setattr(zoo.train, "make_train_env", lambda *a, **k: (lambda env, counters: (spy(env, "train"), counters))(*real_train(*a, **k)))
    monkeypatch.setattr(zoo.train, "make_eval_env", lambda *a, **k: spy(real_eval(*a, **k), "eval"))
    return counts


# ---- leaks --------------------------------------------------------------------------------------


def test_a_failing_train_closes_its_envs_and_records_the_failure(failing_algo, closed, tmp_path):
    with pytest.raises(RuntimeError, match="model factory failed"):
        zoo.train.train(zoo.train.RunSpec(failing_algo, ENV, n_timesteps=100, eval_freq=50, eval_episodes=1), str(tmp_path))
    assert closed == {"train": 1, "eval": 1}
    record = json.loads((tmp_path / failing_algo / f"{ENV_DIR}_1" / "run.json").read_text())
    assert record["status"] == "failed" and "model factory failed" in record["error"]


def test_a_failing_evaluate_closes_its_env(closed, tmp_path):
    run_dir = tmp_path / "sac" / f"{ENV_DIR}_1"
    run_dir.mkdir(parents=True)
    (run_dir / f"{ENV_DIR}.zip").write_bytes(b"not a zip archive")
    (run_dir / "run.json").write_text(json.dumps({"status": "finished", "algo": "sac", "env": ENV}))
    with pytest.raises(Exception):
        zoo.train.evaluate("sac", ENV, str(tmp_path), n_episodes=1)
    assert closed["eval"] == 1


def test_a_failing_tune_trial_closes_its_envs(failing_algo, closed, tmp_path, monkeypatch):
    pytest.importorskip("optuna")
    from zoo import tune

    monkeypatch.setitem(tune.SEARCH_SPACES, failing_algo, lambda trial: {"tau": trial.suggest_float("tau", 0.01, 0.02)})
    summary = tune.tune(failing_algo, ENV, 1, str(tmp_path), n_timesteps=100, eval_freq=50, eval_episodes=1, sampler="random",
                        pruner="none", log=lambda text: None)
    assert summary["failed"] == 1 and closed == {"train": 1, "eval": 1}


def test_the_demo_closes_every_env_even_when_it_fails(monkeypatch, tmp_path):
    import gymnasium as gym

    from zoo import demo

    made, closed = [], []
    real_make = gym.make

    def make(env_id, **kwargs):
        env = real_make(env_id, **kwargs)
        original = env.close

        def close():
            closed.append(env_id)
            original()

        env.close = close
        made.append(env_id)
        return env

    monkeypatch.setattr(demo.gym, "make", make)
    monkeypatch.setattr(demo, "run_episode", lambda env, seed, policy: {"return": 0.0, "steps": 1, "success": 0.0, "task_error": 0.0})

    class Broken:
        @staticmethod
        def fromarray(_):
            raise OSError("disk full")

    monkeypatch.setattr(demo, "Image", Broken)
    with pytest.raises(OSError, match="disk full"):
        demo.demo_task("ArmDynamics", 0, 1, str(tmp_path))
    assert made == ["SMC/ArmDynamics-v0", "SMC/ArmDynamicsBandit-v0", "SMC/ArmDynamics-v0"]  # episodes, bandit, viewer
    assert sorted(closed) == sorted(made)


# ---- races: run folders and the log-folder lock ---------------------------------------------------


def test_run_folders_are_created_atomically(tmp_path, monkeypatch, failing_algo):
    log_path = tmp_path / "algo"
    log_path.mkdir()
    (log_path / "E_1").mkdir()  # another process created E_1 after our scan saw none
    monkeypatch.setattr(zoo.train, "latest_run_id", lambda *a: 0)
    assert zoo.train.create_run_dir(str(log_path), "E") == str(log_path / "E_2")
    assert zoo.train.create_run_dir(str(log_path), "E") == str(log_path / "E_3")
    # through train: two runs that both see "no run yet" still get folders of their own
    for _ in range(2):
        with pytest.raises(RuntimeError):
            zoo.train.train(zoo.train.RunSpec(failing_algo, ENV, n_timesteps=100, eval_freq=50, eval_episodes=1), str(tmp_path))
    assert sorted(os.listdir(tmp_path / failing_algo)) == [f"{ENV_DIR}_1", f"{ENV_DIR}_2"]


COMPARE = ["compare", "--algos", "a2c", "--envs", ENV, "--seeds", "1", "-n", "100", "--eval-freq", "50", "--eval-episodes", "1",
           "--no-progress"]


def test_a_held_log_folder_refuses_a_second_compare_naming_the_holder(tmp_path, capsys):
    run_dir = tmp_path / "a2c" / f"{ENV_DIR}_seed0"
    run_dir.mkdir(parents=True)
    (run_dir / "marker").write_text("the other compare's run in progress")
    with LogFolderLock(str(tmp_path), command="smc-zoo compare --algos a2c (the first one)"):
        status, _, err = run_cli(capsys, *COMPARE, "-f", str(tmp_path))
        assert status == 2
        assert f"pid {os.getpid()} on {socket.gethostname()}" in err and "(the first one)" in err and LOCK_FILE in err
        assert (run_dir / "marker").exists()  # nothing of the other run was deleted
    assert not (tmp_path / LOCK_FILE).exists()  # released


def dead_pid():
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_a_stale_lock_is_taken_over_but_another_hosts_is_not(tmp_path):
    lock_path = tmp_path / LOCK_FILE
    lock_path.write_text(json.dumps({"pid": dead_pid(), "host": socket.gethostname(), "started_at": "then", "command": "killed"}))
    with LogFolderLock(str(tmp_path)):
        assert json.loads(lock_path.read_text())["pid"] == os.getpid()
    lock_path.write_text(json.dumps({"pid": dead_pid(), "host": "another-host", "started_at": "then", "command": "smc-zoo compare"}))
    with pytest.raises(LogFolderBusy, match="another-host"):
        LogFolderLock(str(tmp_path)).acquire()
    assert json.loads(lock_path.read_text())["host"] == "another-host"  # left alone


def test_compare_holds_the_lock_while_it_runs(tmp_path, monkeypatch):
    seen = []

    def execute(run, log_folder, progress_position=None, num_threads=1):
        seen.append(json.loads((tmp_path / LOCK_FILE).read_text()))
        return {"status": "failed", "error": "not run", "run": run, "algo": run["algo"], "env": run["env"], "seed": run["seed"]}

    monkeypatch.setattr(compare, "execute", execute)
    runs = compare.plan(["a2c"], [ENV], [0], 100, 50, 1)
    compare.run_all(runs, str(tmp_path), progress=False, command="smc-zoo compare (test)")
    assert seen and seen[0]["pid"] == os.getpid() and seen[0]["command"] == "smc-zoo compare (test)"
    assert not (tmp_path / LOCK_FILE).exists()


# ---- archives from Ray workers ----------------------------------------------------------------------


def archive(*members):
    """A tar.gz of (TarInfo fields, content) members."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for fields, content in members:
            info = tarfile.TarInfo(fields.pop("name"))
            for key, value in fields.items():
                setattr(info, key, value)
            data = content.encode() if content is not None else None
            if data is not None:
                info.size = len(data)
            tar.addfile(info, io.BytesIO(data) if data is not None else None)
    return buffer.getvalue()


MALICIOUS = {
    "parent": archive(({"name": "../escaped.txt"}, "x")),
    "nested parent": archive(({"name": "sub/../../escaped.txt"}, "x")),
    "absolute": archive(({"name": "/tmp/zoo_test_escaped.txt"}, "x")),
    "symlink out": archive(({"name": "link", "type": tarfile.SYMTYPE, "linkname": "../../etc"}, None)),
    "absolute symlink": archive(({"name": "link", "type": tarfile.SYMTYPE, "linkname": "/etc/passwd"}, None)),
    "hard link out": archive(({"name": "hard", "type": tarfile.LNKTYPE, "linkname": "../escaped.txt"}, None)),
    "device": archive(({"name": "dev", "type": tarfile.CHRTYPE}, None)),
}


@pytest.mark.parametrize("with_data_filter", [True, False])
@pytest.mark.parametrize("kind", sorted(MALICIOUS))
def test_malicious_archives_are_refused_on_every_python(tmp_path, monkeypatch, kind, with_data_filter):
    if not with_data_filter:  # Python < 3.10.12 / 3.11.4: no tarfile.data_filter, the zoo's own check alone
        monkeypatch.delattr(tarfile, "data_filter", raising=False)
    run_dir = tmp_path / "logs" / "a2c" / "E_seed0"
    run_dir.mkdir(parents=True)
    (run_dir / "run.json").write_text("{}")
    with pytest.raises(ValueError, match="refusing to extract"):
        compare._unpack(MALICIOUS[kind], str(run_dir))
    assert not (tmp_path / "logs" / "a2c" / "escaped.txt").exists() and not (tmp_path / "logs" / "escaped.txt").exists()
    assert not os.path.exists("/tmp/zoo_test_escaped.txt")
    assert (run_dir / "run.json").read_text() == "{}"  # a refused archive changes nothing
    assert sorted(os.listdir(run_dir.parent)) == ["E_seed0"]  # no staging folder left behind


def test_a_workers_archive_extracts(tmp_path):
    data = archive(({"name": ".", "type": tarfile.DIRTYPE}, None), ({"name": "./run.json", "type": tarfile.REGTYPE}, '{"status": "finished"}'),
                   ({"name": "./E", "type": tarfile.DIRTYPE}, None), ({"name": "./E/config.yml"}, "a: 1\n"),
                   ({"name": "./latest", "type": tarfile.SYMTYPE, "linkname": "E/config.yml"}, None))
    run_dir = tmp_path / "a2c" / "E_seed0"
    compare._unpack(data, str(run_dir))
    assert json.loads((run_dir / "run.json").read_text()) == {"status": "finished"}
    assert (run_dir / "E" / "config.yml").read_text() == "a: 1\n"
    safe_extract(data, str(tmp_path / "again"))
    assert (tmp_path / "again" / "latest").read_text() == "a: 1\n"


def test_runs_made_before_the_newer_settings_still_resume(tmp_path):
    """A finished run whose recorded key predates eval_seed_offset / reset_options had their defaults: it is kept, not redone."""
    run = compare.plan(["a2c"], [ENV], [0], 100, 50, 1)[0]
    run_dir = tmp_path / "a2c" / f"{ENV_DIR}_seed0"
    run_dir.mkdir(parents=True)
    old_key = {k: v for k, v in run.key().items() if k not in ("eval_seed_offset", "reset_options")}
    (run_dir / "run.json").write_text(json.dumps({"status": "finished", "run": old_key}))
    assert compare.status(str(tmp_path), run) == "finished"
    fresh = compare.plan(["a2c"], [ENV], [0], 100, 50, 1, eval_seed_offset=20_000)[0]
    assert compare.status(str(tmp_path), fresh) == "different"
