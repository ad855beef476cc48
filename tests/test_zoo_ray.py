"""The Ray backend runs the same run list as the local one and gives the same numbers (a local ray.init)."""

import json

import numpy as np
import pytest

pytest.importorskip("ray")

from zoo import cli  # noqa: E402

ARGS = ["compare", "--algos", "a2c", "--envs", "SMC/ArmDynamics-v0", "--seeds", "2", "-n", "300", "--eval-freq", "100",
        "--eval-episodes", "2", "--no-progress"]


def test_ray_backend_gives_the_local_numbers(tmp_path):
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert cli.main(ARGS + ["-f", str(local)]) == 0
    assert cli.main(ARGS + ["-f", str(on_ray), "--backend", "ray", "--n-jobs", "2"]) == 0
    for seed in (0, 1):
        run = f"a2c/SMC-ArmDynamics-v0_seed{seed}"
        with np.load(local / run / "evaluations.npz") as a, np.load(on_ray / run / "evaluations.npz") as b:
            for key in ("results", "successes", "task_errors", "episodes", "timesteps"):
                np.testing.assert_array_equal(a[key], b[key])
        assert (on_ray / run / "SMC-ArmDynamics-v0.zip").exists()  # the run folder came back from the worker
        assert json.loads((on_ray / run / "run.json").read_text())["status"] == "finished"
    assert (on_ray / "report.md").exists()
    # resumable on Ray too: nothing left to run
    assert cli.main(ARGS + ["-f", str(on_ray), "--backend", "ray"]) == 0
