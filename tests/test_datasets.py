"""Expert trajectory data sets (smc_envs.datasets, `smc-envs dataset`): deterministic, pickle-free, checked input."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_envs.__main__ import main
from smc_envs.datasets import read_trajectories, write_trajectories

THROW = "SMC/Throw-v0"


def test_a_data_set_is_the_same_whatever_the_workers_and_replays(tmp_path):
    one = write_trajectories(THROW, 4, seed=2, path=str(tmp_path / "one.npz"), jobs=1, progress=False)
    meta, two = read_trajectories(str(tmp_path / "one.npz"))
    assert meta["env_id"] == THROW and meta["n"] == 4 and meta["expert"] == "ThrowExpert"
    assert set(meta["parameters"]) == {"release_angle", "speed", "pan", "distance"}
    assert all(np.array_equal(one[key], two[key]) for key in one)
    assert two["images"].shape == (4, 64, 64, 3) and two["images"].dtype == np.uint8 and two["actions"].shape == (4, 20, 7)
    # each episode replays: its seed and its trajectory give its outcome, and its image is the pixel observation
    env = gym.make(THROW)
    for index in (0, 3):
        obs, _ = env.reset(seed=int(two["seeds"][index]))
        np.testing.assert_array_equal(obs, two["images"][index])
        for action in two["actions"][index]:
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        assert info["is_success"] == two["success"][index] and info["task_error"] == pytest.approx(two["task_error"][index])


def test_workers_split_the_episodes_without_changing_them(tmp_path):
    alone = write_trajectories(THROW, 3, seed=5, path=str(tmp_path / "a.npz"), jobs=1, progress=False)
    shared = write_trajectories(THROW, 3, seed=5, path=str(tmp_path / "b.npz"), jobs=2, progress=False)
    assert all(np.array_equal(alone[key], shared[key]) for key in alone)


def test_bad_input_and_foreign_files_raise_clearly(tmp_path, capsys):
    with pytest.raises(ValueError, match="no scripted expert"):
        write_trajectories("SMC/ArmDynamics-v0", 2, 0, str(tmp_path / "x.npz"))
    with pytest.raises(ValueError, match="n must be"):
        write_trajectories(THROW, 0, 0, str(tmp_path / "x.npz"))
    with pytest.raises(ValueError, match="seed must be"):
        write_trajectories(THROW, 1, -1, str(tmp_path / "x.npz"))
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="not an SMC trajectory data set"):
        read_trajectories(str(tmp_path / "other.npz"))
    np.savez(tmp_path / "future.npz", meta=np.array(json.dumps({"format": "smc_envs.trajectories/99"})))
    with pytest.raises(ValueError, match="format"):
        read_trajectories(str(tmp_path / "future.npz"))
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", "--env", "SMC/Nothing-v0", "-n", "2", "-o", str(tmp_path / "x.npz")])
    assert exit_info.value.code == 2 and "no scripted expert" in capsys.readouterr().err
    assert main(["dataset", "--env", THROW, "-n", "1", "-o", str(tmp_path / "y.npz"), "--no-progress"]) == 0
    assert "1 episodes" in capsys.readouterr().out


def assert_boxes_hold_their_centres(read: dict) -> None:
    """A seen object's box holds its projected centre (within a pixel); an unseen one has no box."""
    for boxes, centres, pixels in zip(read["labeled_boxes"], read["labeled_centres"], read["labeled_pixels"]):
        for box, centre, count in zip(boxes, centres, pixels):
            if count:
                assert box[0] - 1 <= centre[0] <= box[2] + 1 and box[1] - 1 <= centre[1] <= box[3] + 1
            else:
                assert (box == -1).all()


def test_screw_labels_its_cap_and_bottle(tmp_path):
    write_trajectories("SMC/Screw-v0", 2, seed=1, path=str(tmp_path / "s.npz"), progress=False, labeled=4)
    meta, read = read_trajectories(str(tmp_path / "s.npz"))
    assert meta["classes"] == ["cap", "bottle"] and meta["expert"] == "ScrewExpert" and read["success"].all()
    np.testing.assert_array_equal(read["labeled_classes"], np.tile([0, 1], (4, 1)))
    assert (read["labeled_pixels"] > 0).all()  # the cap and the bottle are in every view
    assert_boxes_hold_their_centres(read)


def test_labeled_images_have_boxes_around_their_objects_and_repeat_from_the_seed(tmp_path):
    arrays = write_trajectories(THROW, 1, seed=4, path=str(tmp_path / "l.npz"), progress=False, labeled=6)
    meta, read = read_trajectories(str(tmp_path / "l.npz"))
    assert meta["labeled"] == 6 and meta["classes"] == ["target_bin", "distractor_bin", "ball"]
    assert read["labeled_images"].shape == (6, 64, 64, 3) and read["labeled_boxes"].shape == (6, 4, 4)
    np.testing.assert_array_equal(read["labeled_classes"], np.tile([0, 1, 1, 2], (6, 1)))
    seen = read["labeled_pixels"] > 0
    assert seen[:, :3].mean() > 0.8  # the bins are mostly in view
    assert_boxes_hold_their_centres(read)
    red = read["labeled_images"][..., 0].astype(int) - read["labeled_images"][..., 1:].max(axis=-1)
    for image, box, shown in zip(red, read["labeled_boxes"][:, 0], seen[:, 0]):  # the target bin is the red thing in its box
        if shown:
            assert image[box[1]:box[3] + 1, box[0]:box[2] + 1].max() > 100
    assert len({img.tobytes() for img in read["labeled_images"]}) == 6  # every scene is drawn anew
    again = write_trajectories(THROW, 1, seed=4, path=str(tmp_path / "m.npz"), progress=False, labeled=6)
    assert all(np.array_equal(arrays[key], again[key]) for key in arrays)
    with pytest.raises(ValueError, match="labeled must be"):
        write_trajectories(THROW, 1, 0, str(tmp_path / "x.npz"), labeled=-1)


def test_pour_expert_data_and_labeled_images(tmp_path):
    """The Pour expert's data set replays like Throw's; its labeled images box the mug and the bottle."""
    pour = "SMC/Pour-v0"
    arrays = write_trajectories(pour, 2, seed=3, path=str(tmp_path / "p.npz"), progress=False, labeled=4)
    meta, read = read_trajectories(str(tmp_path / "p.npz"))
    assert meta["expert"] == "PourExpert" and meta["classes"] == ["mug", "bottle"] and read["actions"].shape == (2, 50, 7)
    assert {"tilt", "tilt_speed", "side", "heading"} <= set(meta["parameters"]) and read["success"].all()
    assert read["labeled_images"].shape == (4, 64, 64, 3) and read["labeled_boxes"].shape == (4, 2, 4)
    np.testing.assert_array_equal(read["labeled_classes"], np.tile([0, 1], (4, 1)))
    seen = read["labeled_pixels"] > 0
    assert seen.all()  # the mug and the bottle are always in view
    for boxes, centres in zip(read["labeled_boxes"], read["labeled_centres"]):
        for box, centre in zip(boxes, centres):
            assert box[0] - 1 <= centre[0] <= box[2] + 1 and box[1] - 1 <= centre[1] <= box[3] + 1
    again = write_trajectories(pour, 2, seed=3, path=str(tmp_path / "q.npz"), progress=False, labeled=4)
    assert all(np.array_equal(arrays[key], again[key]) for key in arrays)
