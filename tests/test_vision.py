"""The vision pieces (smc_envs.vision) and the GazeForwardModel task that uses them, against known geometry."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the ids)
from smc_envs.gaze import angle_off_axis
from smc_envs.vision import LogPolarRetina, camera_flow, match_flow_samples, occluded

GAZE = "SMC/GazeForwardModel-v0"


def gaze(**kwargs):
    return gym.make(GAZE, **kwargs)


def foveate(env, seed: int = 0, **options):
    """Reset, then make the one gaze shift that brings the target to the fovea; the step's outcome."""
    env.reset(seed=seed, options=options or None)
    return env.step(env.unwrapped._target_offset / env.unwrapped.max_shift)


def test_depth_is_metric_at_a_known_distance():
    """After the ideal saccade the target sphere is on the optical axis: the centre pixel's depth is its near surface."""
    env = gaze(obs_mode="state")
    foveate(env, seed=3)
    unwrapped = env.unwrapped
    renderer = unwrapped.observation_renderer
    renderer.update(unwrapped.data)
    depth = renderer.depth()
    expected = unwrapped._target_distance - unwrapped.model.geom_size[unwrapped._target_geom, 0]
    centre = depth[31:33, 31:33]
    assert np.abs(centre - expected).max() < 0.01
    env.close()


def test_depth_array_render_mode_is_metric_and_matches_the_renderer():
    env = gaze(render_mode="depth_array", camera_name="eye")
    foveate(env, seed=3)
    depth = env.render()
    unwrapped = env.unwrapped
    renderer = unwrapped.observation_renderer
    renderer.update(unwrapped.data)
    assert depth.shape == (64, 64) and depth.dtype == np.float32
    assert np.allclose(depth, renderer.depth(), rtol=2e-3)
    # Back-projected with their depth, every pixel's point lies in the closed 6 x 6 x 3 m room, the farthest on its walls.
    camera = unwrapped.eye_camera
    points = camera.backproject(camera.pixel_grid(), depth, camera.pose(unwrapped.data)).reshape(-1, 3)
    assert (np.abs(points[:, :2]) <= 3.01).all() and (points[:, 2] >= -0.01).all() and (points[:, 2] <= 3.01).all()
    assert np.abs(points[np.argmax(depth)]).max() > 2.99
    env.close()


def test_projection_hits_the_target_pixels():
    env = gaze(obs_mode="dict")
    obs, _ = env.reset(seed=5)
    unwrapped = env.unwrapped
    u, v, seen = obs["features"][:3]
    assert seen == 1.0
    pixel = obs["pixels"][int(round(v)), int(round(u))]
    assert pixel[0] > 150 and pixel[1] < 80 and pixel[2] < 80  # the red target
    renderer = unwrapped.observation_renderer
    renderer.update(unwrapped.data)
    assert renderer.segmentation()[int(round(v)), int(round(u))] == unwrapped._target_geom
    env.close()


def test_flow_predicts_where_the_image_moves():
    """Ground-truth flow: the previous image, moved by the flow, is the new image (away from occlusion edges)."""
    env = gaze(obs_mode="pixels", info_flow=True)
    before, _ = env.reset(seed=1)
    after, _, _, _, info = env.step(np.array([0.7, -0.5]))
    flow = info["flow"]
    assert flow.shape == (64, 64, 2) and flow.dtype == np.float32
    assert 8.0 < np.median(np.abs(flow[..., 0])) < 11.0  # 7 degrees of pan at about 1.35 pixels per degree
    v, u = np.mgrid[0:64, 0:64]
    target_u, target_v = np.rint(u + flow[..., 0]).astype(int), np.rint(v + flow[..., 1]).astype(int)
    inside = (target_u >= 0) & (target_u < 64) & (target_v >= 0) & (target_v < 64)
    moved = after[target_v[inside], target_u[inside]].astype(int)
    original = before[v[inside], u[inside]].astype(int)
    matches = np.abs(moved - original).max(axis=1) <= 12
    assert matches.mean() > 0.95
    # The target itself: its projections before and after differ by the flow at its pixel.
    env.close()


def test_flow_follows_the_target_projection():
    env = gaze(obs_mode="features", info_flow=True)
    obs, _ = env.reset(seed=2)
    before = obs[:2]
    obs, _, _, _, info = env.step(np.array([-0.4, 0.3]))
    u, v = np.rint(before).astype(int)
    assert np.allclose(before + info["flow"][v, u], obs[:2], atol=0.6)  # within the pixel's extent
    env.close()


def test_retina_coordinates_match_opencv_warp():
    """warpPolar samples each retinal pixel at `from_retina` of its coordinates: checked on images linear in u and v."""
    retina = LogPolarRetina(64, 64)
    v, u = np.mgrid[0:64, 0:64].astype(np.float32)
    sources = retina.pixel_sources()
    inner = np.hypot(sources[..., 0] - 31.5, sources[..., 1] - 31.5) < 30  # inside the image, away from its border
    assert np.abs(retina.warp(u)[inner] - sources[..., 0][inner]).max() < 0.05
    assert np.abs(retina.warp(v)[inner] - sources[..., 1][inner]).max() < 0.05
    points = np.random.default_rng(0).uniform(0, 63, size=(100, 2))
    assert np.allclose(retina.from_retina(retina.to_retina(points)), points, atol=1e-9)


def test_retinal_flow_is_the_plain_flow_seen_through_the_retina():
    env = gaze(obs_mode="pixels", retina=True, info_flow=True)
    env.reset(seed=4)
    unwrapped = env.unwrapped
    renderer = unwrapped.observation_renderer
    renderer.update(unwrapped.data)
    depth, before = renderer.depth(), unwrapped.eye_camera.pose(unwrapped.data)
    _, _, _, _, info = env.step(np.array([0.5, 0.5]))
    after = unwrapped.eye_camera.pose(unwrapped.data)
    plain = camera_flow(depth, unwrapped.eye_camera, before, after)
    retinal = info["flow"]
    assert np.allclose(retinal, camera_flow(depth, unwrapped.eye_camera, before, after, unwrapped.retina))
    # A retinal pixel whose source is a pixel centre: its retinal displacement is that of the plain one.
    retina = unwrapped.retina
    source = np.array([40.0, 20.0])
    rho, phi = retina.to_retina(source)
    end = retina.to_retina(source + plain[20, 40])
    row, column = int(round(phi)), int(round(rho))
    expected = retina.wrap_angle(end - np.array([rho, phi]))
    assert np.abs(retinal[row, column] - expected).max() < 1.0  # neighbouring retinal pixels differ by under a pixel here
    env.close()


def test_external_mask_marks_the_moving_ball():
    env = gaze(obs_mode="pixels", info_flow=True, external_motion=True)
    counts = []
    env.reset(seed=0)
    unwrapped = env.unwrapped
    for _ in range(8):
        _, _, _, _, info = env.step(np.zeros(2))
        renderer = unwrapped.observation_renderer
        renderer.update(unwrapped.data)
        now = renderer.segmentation() == unwrapped._mover_geom
        assert not (now & ~info["external_mask"]).any()  # every pixel the ball covers now is flagged
        counts.append(int(info["external_mask"].sum()))
    assert max(counts) > 10  # the ball crossed the view
    assert np.abs(info["flow"]).max() < 0.05  # the head did not move: no self-induced flow
    env.close()
    quiet = gaze(obs_mode="pixels", info_flow=True)
    quiet.reset(seed=0)
    assert not quiet.step(np.zeros(2))[4]["external_mask"].any()
    quiet.close()


def test_feature_matches_agree_with_ground_truth_flow():
    env = gaze(obs_mode="pixels", info_flow=True)
    rates, counts = [], []
    for seed in range(3):
        before, _ = env.reset(seed=seed)
        command = np.array([0.6, 0.4])
        after, _, _, _, info = env.step(command)
        samples = match_flow_samples(before, after, command)
        assert samples.inputs.shape == (len(samples.points), 4)
        u, v = np.rint(samples.points).astype(int).T
        error = np.linalg.norm(samples.displacements - info["flow"][v, u], axis=1)
        rates.append(float(np.mean(error > 1.5)))
        counts.append(len(samples.points))
    assert min(counts) >= 10
    assert max(rates) < 0.15
    env.close()


def test_match_flow_samples_rejects_bad_input():
    image = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(ValueError, match="detector"):
        match_flow_samples(image, image, detector="surf")
    with pytest.raises(ValueError, match="same shape"):
        match_flow_samples(image, image[:32])
    assert len(match_flow_samples(image, image).points) == 0  # nothing to match in a blank image


def test_occlusion_test_uses_the_points_own_geom():
    env = gaze(obs_mode="state")
    env.reset(seed=0)
    unwrapped = env.unwrapped
    pose = unwrapped.eye_camera.pose(unwrapped.data)
    target = unwrapped.goal
    assert not occluded(unwrapped.model, unwrapped.data, pose.position, target, unwrapped._target_geom)
    assert occluded(unwrapped.model, unwrapped.data, pose.position, target, -2)  # the target hides its own centre
    env.close()


def test_ideal_saccade_solves_the_bandit():
    bandit = gym.make("SMC/GazeForwardModelBandit-v0")
    assert bandit.action_space.shape == (1, 2)
    bandit.reset(seed=7)
    offset = bandit.unwrapped.task._target_offset
    _, reward, terminated, _, info = bandit.step((offset / 10.0)[None])
    assert terminated and info["is_success"] and info["task_error"] < 0.05
    assert reward == pytest.approx(-info["task_error"])
    bandit.close()


def test_head_settles_within_the_step():
    env = gaze(obs_mode="state")
    env.reset(seed=0)
    for action in ([1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]):
        env.step(np.array(action))
        unwrapped = env.unwrapped
        residual = np.degrees(unwrapped.data.qpos[unwrapped._joint_qpos] - unwrapped._head.command)
        assert np.abs(residual).max() < 0.01
    env.close()


def test_angle_error_is_the_task_error():
    env = gaze(obs_mode="state")
    obs, info = env.reset(seed=0)
    assert angle_off_axis(obs[2:5]) == pytest.approx(info["task_error"])
    assert info["task_error"] == pytest.approx(math.hypot(*env.unwrapped._target_offset), rel=0.1)
    env.close()


def test_same_seed_same_images_and_scene_redrawn_per_seed():
    images = []
    for _ in range(2):
        env = gaze(external_motion=True, retina=True)
        frames = [env.reset(seed=11)[0]]
        frames += [env.step(np.array([0.3, -0.2]))[0] for _ in range(3)]
        images.append(np.stack(frames))
        env.close()
    assert np.array_equal(images[0], images[1])
    other = gaze()
    assert not np.array_equal(other.reset(seed=12)[0], gaze().reset(seed=11)[0])
    other.close()


def test_perturbations_change_the_image_motion():
    def first_flow(**options):
        env = gaze(obs_mode="pixels", info_flow=True)
        env.reset(seed=0, options=options or None)
        flow = env.step(np.array([1.0, 0.0]))[4]["flow"]
        env.close()
        return np.median(flow.reshape(-1, 2), axis=0)

    nominal = first_flow()
    assert first_flow(motor_gain=0.5)[0] == pytest.approx(nominal[0] / 2, rel=0.05)
    zoom = first_flow(camera_fovy=22.5)
    assert zoom[0] == pytest.approx(nominal[0] * math.tan(math.radians(22.5)) / math.tan(math.radians(11.25)), rel=0.05)
    rolled = first_flow(camera_offset=20.0)
    assert abs(rolled[1]) > 0.25 * abs(rolled[0])  # a pan moves a rolled image vertically too
    assert abs(nominal[1]) < 0.05 * abs(nominal[0])
    late = gaze(obs_mode="state")
    pans = [late.reset(seed=0, options={"motor_gain": {"value": 0.5, "start_step": 1}})[0][0]]
    pans += [late.step(np.array([1.0, 0.0]))[0][0] for _ in range(2)]
    first, second = np.diff(pans)
    assert second == pytest.approx(first / 2, rel=0.02)
    late.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"obs_mode": "state", "retina": True}, "retina=True"),
    ({"camera_name": "nose"}, "camera_name='nose'"),
    ({"width": 0}, "width and height"),
    ({"max_shift": 0}, "max_shift"),
    ({"obs_mode": "goal"}, "obs_mode='goal'"),
])
def test_bad_arguments_are_refused_at_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gaze(**kwargs)


def test_bad_reset_options_are_refused():
    env = gaze(obs_mode="state")
    with pytest.raises(ValueError, match="target_offset"):
        env.reset(seed=0, options={"target_offset": [1.0]})
    with pytest.raises(ValueError, match="camera_fovy"):
        env.reset(seed=0, options={"camera_fovy": 500.0})
    env.close()


def test_a_mask_carried_by_the_flow_lands_on_the_object():
    """The target's pixels before a gaze shift, carried by the ground-truth flow, are its pixels after it."""
    from smc_envs.vision import transport_mask

    env = gaze(obs_mode="pixels", info_flow=True)
    env.reset(seed=6)
    unwrapped = env.unwrapped
    renderer = unwrapped.observation_renderer

    def target_pixels():
        renderer.update(unwrapped.data)
        return renderer.segmentation() == unwrapped._target_geom

    before = target_pixels()
    flow = env.step(np.array([0.9, 0.6]))[4]["flow"]
    after, carried = target_pixels(), transport_mask(before, flow)
    assert before.sum() >= 4 and (carried & after).sum() / (carried | after).sum() > 0.6
    assert not (carried & before).any()  # it moved: about 12 pixels
    env.close()
