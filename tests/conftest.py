"""Test set-up: headless rendering, and the registered ids every conformance test runs over."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import smc_envs  # noqa: E402  (registers the ids)

ALL_IDS = smc_envs.registered_ids()
EPISODIC_IDS = [env_id for env_id in ALL_IDS if not env_id.split("/")[1].split("-")[0].endswith("Bandit")]
BANDIT_IDS = [env_id for env_id in ALL_IDS if env_id not in EPISODIC_IDS]


def run_cli(capsys, *argv):
    """The zoo's cli.main in-process: (exit status, stdout, stderr)."""
    from zoo import cli

    try:
        status = cli.main(list(argv))
    except SystemExit as error:
        status = error.code
    out, err = capsys.readouterr()
    return status, out, err
