"""VisualForwardModel: the GP forward model of self-induced image motion, on known flows and on the gaze task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the ids)
from smc_agents.visual_forward_model import VisualForwardModel


def linear_flow(points: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """A known field: a command moves the image against itself, 12 pixels per unit, slightly more at the edges."""
    return -12.0 * commands * (1.0 + 0.002 * np.abs(points - 31.5))


def synthetic_model(n: int = 300, seed: int = 0) -> VisualForwardModel:
    rng = np.random.default_rng(seed)
    points, commands = rng.uniform(0, 63, size=(n, 2)), rng.uniform(-1, 1, size=(n, 2))
    model = VisualForwardModel(seed=seed)
    model.add_samples(np.concatenate((points, commands), axis=1), linear_flow(points, commands) + rng.normal(0, 0.1, size=(n, 2)))
    return model


def test_predicts_a_known_flow_field():
    model = synthetic_model()
    assert model.n_points > 50 and model.counts["mismatches"] == 0
    command = np.array([0.4, -0.7])
    flow = model.predict_flow(command)
    v, u = np.mgrid[0:64, 0:64]
    truth = linear_flow(np.stack((u, v), axis=-1).astype(float), command)
    assert flow.shape == (64, 64, 2) and np.abs(flow - truth).mean() < 0.25  # of a field up to 12 pixels


def test_saccade_inverts_the_model():
    model = synthetic_model()
    point = np.array([40.0, 22.0])
    command = model.saccade(point)
    assert np.allclose(point + linear_flow(point, command), model.fovea, atol=0.2)
    assert np.all(np.abs(model.saccade([500.0, 500.0])) <= 1.0)  # out of reach: the command stays in bounds


def test_mismatched_samples_are_dropped_once_the_model_is_confident():
    model = synthetic_model()
    before = model.n_points
    model.add_samples(np.array([[30.0, 30.0, 0.5, 0.5]]), np.array([[25.0, -25.0]]))  # a wrong match: 6 px predicted
    assert model.counts["mismatches"] == 1 and model.n_points == before


def red_blob(image: np.ndarray) -> np.ndarray:
    """Centre of the red pixels: the gaze task's target is its only red thing."""
    v, u = np.nonzero((image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80))
    return np.array([u.mean(), v.mean()])


@pytest.fixture(scope="module")
def learned_on_gaze():
    """30 random gaze shifts of learning from image pairs (seeded)."""
    env = gym.make("SMC/GazeForwardModel-v0", max_episode_steps=1000)
    model, rng = VisualForwardModel(seed=0), np.random.default_rng(0)
    image, _ = env.reset(seed=0)
    for shift in range(30):
        command = rng.uniform(-1, 1, size=2)
        after, *_ = env.step(command)
        model.observe(image, after, command)
        image = after if (shift + 1) % 10 else env.reset(seed=100 + shift)[0]
    env.close()
    return model


def test_learned_flow_matches_the_ground_truth(learned_on_gaze):
    env = gym.make("SMC/GazeForwardModel-v0", info_flow=True)
    errors = []
    for seed in range(3):
        env.reset(seed=900 + seed)
        command = np.array([0.8, -0.5]) * (-1) ** seed
        flow = env.step(command)[4]["flow"]
        errors.append(np.linalg.norm(learned_on_gaze.predict_flow(command) - flow, axis=-1).mean())
    assert np.mean(errors) < 1.5  # pixels; a shift moves the image about 10
    env.close()


def test_saccades_from_the_image_solve_the_gaze_bandit(learned_on_gaze):
    """The learned model's saccade to the red blob beats the zero action (which leaves the target where it was)."""
    bandit = gym.make("SMC/GazeForwardModelBandit-v0")
    learned, still = [], []
    for seed in range(10):
        image, _ = bandit.reset(seed=700 + seed)
        learned.append(bandit.step(learned_on_gaze.saccade(red_blob(image))[None])[4]["is_success"])
        bandit.reset(seed=700 + seed)
        still.append(bandit.step(np.zeros((1, 2)))[4]["is_success"])
    assert np.mean(learned) >= 0.8 and np.mean(still) <= 0.2
    bandit.close()


def test_external_motion_flags_the_moving_ball(learned_on_gaze):
    env = gym.make("SMC/GazeForwardModel-v0", info_flow=True, external_motion=True, max_episode_steps=100)
    before, _ = env.reset(seed=3)
    recalls = []
    for _ in range(12):  # the head keeps still: every change is the ball's
        after, _, _, _, info = env.step(np.zeros(2))
        mask, truth = learned_on_gaze.external_motion(before, after, np.zeros(2)), info["external_mask"]
        if truth.sum() >= 10:
            recalls.append((mask & truth).sum() / truth.sum())
            assert (mask & ~truth).sum() <= 0.2 * max(mask.sum(), 1)
        before = after
    assert recalls and np.mean(recalls) > 0.5
    quiet = gym.make("SMC/GazeForwardModel-v0")
    image, _ = quiet.reset(seed=3)
    assert learned_on_gaze.external_motion(image, quiet.step(np.zeros(2))[0], np.zeros(2)).sum() == 0
    env.close()


def test_save_and_load_round_trip(learned_on_gaze, tmp_path):
    path = str(tmp_path / "vfm")
    learned_on_gaze.save(path)
    loaded = VisualForwardModel.load(path)
    command = np.array([0.3, 0.3])
    np.testing.assert_array_equal(loaded.predict_flow(command), learned_on_gaze.predict_flow(command))
    assert loaded.counts == learned_on_gaze.counts
    with np.load(path + ".npz", allow_pickle=False) as stored:  # no pickled objects inside
        assert "header" in stored.files


def test_bad_arguments():
    with pytest.raises(ValueError, match="command_dim"):
        VisualForwardModel(command_dim=0)
    with pytest.raises(RuntimeError, match="no samples"):
        VisualForwardModel().predict_flow([0.0, 0.0])
    with pytest.raises(ValueError, match="command must have 2"):
        synthetic_model(60).predict([[1.0, 2.0]], [0.0])


def test_retinal_model_learns_in_plain_coordinates_and_predicts_through_the_retina():
    """With retina=True samples are stored in plain coordinates and flows come out retinal, through the known warp."""
    from smc_envs.vision import LogPolarRetina

    rng = np.random.default_rng(0)
    points, commands = rng.uniform(0, 63, size=(300, 2)), rng.uniform(-1, 1, size=(300, 2))
    model = VisualForwardModel(retina=True, seed=0)
    model.add_samples(np.concatenate((points, commands), axis=1), linear_flow(points, commands))
    retina, command = LogPolarRetina(64, 64), np.array([0.5, -0.2])
    flow = model.predict_flow(command)
    phi, rho = np.mgrid[0:64, 0:64].astype(float)
    grid = np.stack((rho, phi), axis=-1)
    sources = retina.from_retina(grid)
    expected = retina.wrap_angle(retina.to_retina(sources + linear_flow(sources, command)) - grid)
    outer = np.hypot(*(sources - 31.5).transpose(2, 0, 1)) > 8  # away from the fovea, where the warp magnifies errors
    assert np.abs(flow - expected)[outer].mean() < 0.5 and np.abs(flow[..., 1]).max() <= 32

    env = gym.make("SMC/GazeForwardModel-v0", retina=True, max_episode_steps=1000)  # and from retinal images
    learner = VisualForwardModel(retina=True, seed=0)
    image, _ = env.reset(seed=0)
    for _ in range(5):
        command = rng.uniform(-1, 1, size=2)
        after, *_ = env.step(command)
        learner.observe(image, after, command)
        image = after
    assert learner.n_points > 10 and np.abs(learner.gp.X[:, :2] - 31.5).max() < 50  # plain pixel positions
    env.close()
