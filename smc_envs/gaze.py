"""GazeForwardModel: a pan-tilt camera head learns how its own gaze shifts move the image (thesis paper A, RO-MAN 2014)."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from smc_envs.base import CAMERA_ROLL, POSITIVE, Limits, SMCMujocoEnv, safe_norm
from smc_envs.vision import CameraHead, LogPolarRetina, PinholeCamera, camera_flow, observe_point, roll_camera, transport_mask

DEFAULT_CAMERA_CONFIG = {"distance": 2.8, "azimuth": 20.0, "elevation": -20.0, "lookat": np.array([1.0, 0.0, 1.0])}
EYE = "eye"
N_PATCHES, N_OBJECTS = 64, 4
WALL_INNER = 2.998  # m: the room is 6 x 6 x 3 m; patches sit just in front of its walls' inner faces (3 m)
PATCH_SPACING, PATCH_HALF_THICKNESS = 0.001, 0.0004  # m
TARGET_DISTANCE = (1.5, 2.5)  # m from the eye
MOVER_PERIOD = 24  # control steps for the moving ball to go along its track and back
MOVER_TRACK_X, MOVER_TRACK_HALF = 2.6, 1.6  # m: the track runs along y at this x, +-this far


def _atan2(y: Any, x: Any) -> Any:
    """atan2 for numpy and torch alike (the dense reward serves both)."""
    if type(y).__module__.startswith("torch"):
        import torch

        return torch.atan2(y, x)
    return np.arctan2(y, x)


def angle_off_axis(target_in_camera: Any) -> Any:
    """Degrees between a camera's optical axis (-z) and the direction to points given in camera coordinates (..., 3)."""
    return _atan2(safe_norm(target_in_camera[..., 0:2]), -target_in_camera[..., 2]) * (180.0 / math.pi)


def _quat_mul_many(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternion rows (w, x, y, z), as MuJoCo's mju_mulQuat, for many at once."""
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.column_stack((w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2))


def _reddish(red: Any, green: Any, blue: Any) -> Any:
    """Whether colours (arrays or single values of their channels) are red-dominant, as the target is."""
    return (red > 0.5) & (red > 1.5 * green) & (red > 1.5 * blue)


def _not_target_red(colours: np.ndarray) -> np.ndarray:
    """Colours (N, 3) with every red-dominant one made green-dominant (red and green swapped): the target stays the only red thing."""
    colours = colours.copy()
    reddish = _reddish(colours[:, 0], colours[:, 1], colours[:, 2])
    colours[reddish] = colours[reddish][:, [1, 0, 2]]
    return colours


def _not_target_red_one(colour: np.ndarray) -> np.ndarray:
    """`_not_target_red` of one colour (3,), without the array indexing (an object's colour at every reset)."""
    red, green, blue = colour
    return np.array((green, red, blue)) if _reddish(red, green, blue) else colour


# The walls patches go on (front, left, right): their inward normals, how often each is drawn, and the
# quaternion turning a patch's local z axis onto the normal.
WALL_NORMALS = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
WALL_SHARES = np.array([0.6, 0.2, 0.2])
WALL_QUATS = np.array([[math.cos(math.pi / 4), *(math.sin(math.pi / 4) * axis)]
                       for axis in np.cross([0.0, 0.0, 1.0], WALL_NORMALS)])


class GazeForwardModelEnv(SMCMujocoEnv):
    """
    ## Description
    A pan-tilt camera head stands in a closed room whose walls carry random coloured
    patches, with a few objects on the floor and a small red target sphere in front of it.
    Each step is a gaze shift: the head turns by the commanded pan and tilt angles and the
    step lasts until it has settled. The task reproduces the experiment of the thesis's
    paper A (RO-MAN 2014): a robot learns, from its own gaze shifts, how each shift moves
    every pixel of its image (a forward model of self-induced image motion), and with it
    tells motion it caused from motion in the world, and finds the saccade that brings a
    target to the fovea. The task's reward asks for that saccade: bring the target to the
    image centre.

    On every reset the scene is re-drawn from the seed: the 64 wall patches (wall, position,
    size, in-plane angle, colour), the 4 objects (position, size, colour), the initial gaze
    and the target. No patch or object is red-dominant: the target is the one salient red
    thing, so it can be found in the image by its colour. With `external_motion=True` a blue ball moves along a horizontal track
    in front of the far wall on its own (a full back-and-forth every 24 steps, from a random
    phase), so that a learner must tell its motion from the motion its gaze shifts cause.

    The eye camera has a 45 degree vertical field of view and sits 6 cm in front of the tilt
    axis (a real head's eyes are not on its axes, so a shift also translates the eye a
    little: near and far points move slightly differently). The picture above is `render()`'s
    view (the free camera) of the head and the room; below are the eye's 64x64 image and its
    retinal (log-polar) version at the start of an episode (the retinal image's columns are
    log-distance from the image centre, its rows the angle about it).

    ![The eye's 64x64 image and its retinal version, shown 4x](../images/gaze_forward_model_observation.png)

    ## Action Space
    `Box(-1, 1, (2,), float32)`: the gaze shift, pan and tilt, in units of `max_shift`
    (10 degrees). Positive pan turns to the left (the image content moves right), positive
    tilt up (it moves down). The commanded head angles are clipped to the joint limits
    (pan +-50, tilt +-35 degrees); position servos then move the head there within the step
    (0.25 s), so a shift of up to 10 degrees has settled to within 0.01 degree when the
    step ends. Actions outside [-1, 1] are clipped.

    | Num | Action | Min | Max | Name (in XML) | Joint | Type (Unit) |
    |-----|--------|-----|-----|---------------|-------|-------------|
    | 0 | pan shift | -1 | 1 | pan | hinge | angle (degrees) / 10 |
    | 1 | tilt shift | -1 | 1 | tilt | hinge | angle (degrees) / 10 |

    ## Observation Space
    `obs_mode="pixels"` (default): the eye camera image, `Box(0, 255, (height, width, 3), uint8)`
    (64x64 by default, any size), through the retinal mapping when `retina=True`.
    `obs_mode="features"`: `Box(-inf, inf, (5,), float64)`: the target's image coordinates
    `(u, v)` in pixels (column, row from the top-left pixel's centre; retinal `(rho, phi)` when
    `retina=True`), a flag that is 1 when the target is in view and not occluded (else 0; the
    coordinates are then where it projects, or 0 when it is behind the camera), and the pan and
    tilt angles (rad).
    `obs_mode="state"`: `Box(-inf, inf, (5,), float64)`: pan and tilt (rad) and the target's
    position in the eye camera's frame (m; x right, y up, the camera looking along -z).
    `obs_mode="dict"`: `"state"`, `"pixels"` and `"features"` together.

    | Num | State observation | Unit |
    |-----|-------------------|------|
    | 0 | pan angle | rad |
    | 1 | tilt angle | rad |
    | 2-4 | target position in the eye camera's frame | m |

    `env.unwrapped.observation_structure` is `{"qpos": 2, "target": 3}`;
    `env.unwrapped.observation_slices` gives where each part lies in the state vector.

    Rendering uses an offscreen OpenGL (EGL) context per env. With `gymnasium.vector.AsyncVectorEnv`
    (or `make_vec(..., vectorization_mode="async")`), pass `context="spawn"` if the parent process
    has rendered anything: a forked child inherits the parent's contexts and can hang when it renders.

    With `info_flow=True`, `info` has the ground-truth image motion of the step:
    `info["flow"]`, float32 `(height, width, 2)`, the displacement (du, dv) in pixels of the
    point each pixel of the previous image sees, caused by the gaze shift alone (from the
    previous image's metric depth and the two camera poses; the scene taken as static), and
    `info["external_mask"]`, bool `(height, width)`, the pixels of the new image that the
    moving ball changed (a motion of the world, not of the head): where the ball is now, and
    where it was in the previous image, carried into the new one by the gaze shift's flow. With
    `retina=True` both are in retinal coordinates (displacements in (d rho, d phi), the angle
    the short way round). After a reset the flow is 0 and the mask empty.

    ## Rewards
    With `reward_mode="dense"` (default), on the state after the step:

    `reward = -w_angle * angle`

    where `angle` is the angle in degrees between the eye's optical axis and the direction
    from the eye to the target, and `w_angle = reward_angle_weight` (0.1); `info` has it as
    `reward_angle`. `reward_mode="terminal"` gives `-task_error` on the last step of the
    episode and 0 before, as `reward_terminal`; `reward_mode="qualitative"` gives the category
    on the last step, as `reward_qualitative`. The last step is the episode's length however it
    is set (`max_episode_steps` of `gymnasium.make`, `episode_steps`, or the registered 10).

    `task_error` is that angle in degrees. `qualitative_reward` is 3 (excellent) at most
    2 degrees, 2 (good) at most 5, 1 (fair) at most 10, else 0 (bad). `is_success` is true
    while the angle is under 2 degrees (the target in the fovea).

    ## Starting State
    The initial pan is uniform in +-`reset_noise_scale` (0.35 rad, 20 degrees) and the tilt in
    half that, the head at rest there; `reset_noise_scale=0` starts the head straight ahead
    for every seed. The target (the task's goal, drawn whatever the noise scale, as Reacher-v5
    draws its target) sits 1.5 to 2.5 m from the eye, on the optical axis the eye would have
    after a gaze shift of `(d_pan, d_tilt)`, each uniform in +-`target_range` (8 degrees):
    within one shift's reach, so one saccade can bring it to the fovea (the bandit's task).
    `options={"target_offset": [d_pan, d_tilt]}` (degrees), or `[d_pan, d_tilt, distance]`
    (distance in m), fixes it instead. The scene is re-drawn as described above.
    `dt = frame_skip * timestep = 50 * 0.005 s`.

    Perturbations (`reset(options={...})`; each a number, in effect from the start, or
    `{"value": v, "start_step": k}`, in effect from the k-th step on):

    | Option | Effect |
    |--------|--------|
    | `motor_gain` | multiply every gaze shift by this factor (a weak motor < 1) |
    | `camera_offset` | roll the eye camera on the head by this many degrees about its optical axis (a pan then also moves the image vertically) |
    | `camera_fovy` | set the eye camera's vertical field of view to this many degrees (a zoom) |

    ## Episode End
    ### Termination
    Never (the head cannot become unstable; `info["sim_unstable"]` would end it).
    ### Truncation
    After 10 gaze shifts, by the `TimeLimit` wrapper that `gymnasium.make` adds.

    `SMC/GazeForwardModelBandit-v0` is one saccade: its action is one gaze shift
    (shape `(1, 2)`), its reward the terminal reward after it.

    ## Arguments
    ## Version History
    - v0: first version.
    """

    obs_modes = ("pixels", "features", "state", "dict")
    default_episode_steps = 10
    bandit_horizon = 1
    perturbations = {
        "motor_gain": "factor on every gaze shift",
        "camera_offset": "roll (degrees) of the eye camera about its optical axis",
        "camera_fovy": "vertical field of view (degrees) of the eye camera",
    }
    perturbation_limits = {"motor_gain": POSITIVE, "camera_offset": CAMERA_ROLL, "camera_fovy": Limits(5.0, 120.0, unit="degrees")}
    extra_reset_options = {"target_offset": "the gaze shift (pan, tilt) in degrees that brings the target to the fovea, and optionally its distance (m)"}
    qualitative_thresholds = (2.0, 5.0, 10.0)
    success_hold_steps = 1
    perturbed_model_fields = ("cam_quat", "cam_fovy")
    observation_camera = EYE
    task_error_unit = "degrees"
    image_size_default = 64
    action_dim = 2

    def __init__(
        self,
        xml_file: str = "gaze.xml",
        frame_skip: int = 50,
        obs_mode: str = "pixels",
        reward_mode: str = "dense",
        episode_steps: int | None = None,
        reward_angle_weight: float = 0.1,
        max_shift: float = 10.0,
        target_range: float = 8.0,
        retina: bool = False,
        info_flow: bool = False,
        external_motion: bool = False,
        reset_noise_scale: float = 0.35,
        render_mode: str | None = None,
        width: int | None = None,
        height: int | None = None,
        default_camera_config: dict[str, Any] | None = DEFAULT_CAMERA_CONFIG,
        **kwargs: Any,
    ) -> None:
        """Create the task.

        Args:
            xml_file: MJCF model; a bare name is looked up in `smc_envs/assets/`.
            frame_skip: MuJoCo steps (0.005 s each) per gaze shift: long enough for the head to settle.
            obs_mode: `"pixels"`, `"features"`, `"state"` or `"dict"`.
            reward_mode: `"dense"`, `"terminal"` or `"qualitative"`.
            episode_steps: gaze shifts per episode, where the terminal reward comes (None: the
                `max_episode_steps` of the `TimeLimit` from `gymnasium.make`, else 10; an explicit
                value must equal that `max_episode_steps`).
            reward_angle_weight: weight of the angle (degrees) between the optical axis and the target.
            max_shift: the largest gaze shift per step and axis, degrees (action 1).
            target_range: the target is within a gaze shift of +-target_range degrees per axis.
            retina: observe (and get flow and features) through the log-polar retinal mapping; needs pixels.
            info_flow: put the ground-truth image motion of each step in `info` (`flow`, `external_mask`).
            external_motion: a ball moves along a track in the room on its own.
            reset_noise_scale: the initial pan is uniform in +-reset_noise_scale rad, the tilt in half that (0: straight ahead for every seed).
            render_mode: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` or None.
            width: width of the eye image and of `render()` (default 64, in every obs mode: features are its pixels).
            height: height of the eye image and of `render()` (default 64).
            default_camera_config: free-camera settings for `render()`.
        """
        if retina and obs_mode not in ("pixels", "dict"):
            raise ValueError(f"retina=True maps the image, so it needs obs_mode 'pixels' or 'dict', got obs_mode={obs_mode!r}; "
                             "accepted values with retina=True: ('pixels', 'dict')")
        if not 0 < max_shift <= 45:
            raise ValueError(f"max_shift must be in (0, 45] degrees, got {max_shift!r}")
        if not 0 <= target_range <= 30:
            raise ValueError(f"target_range must be in [0, 30] degrees, got {target_range!r}")
        if not 0 <= reset_noise_scale <= 0.5:
            raise ValueError(f"reset_noise_scale must be in [0, 0.5] rad (the pan limit is 0.87 rad), got {reset_noise_scale!r}")
        self.reward_angle_weight = float(reward_angle_weight)
        self.max_shift = float(max_shift)
        self.target_range = float(target_range)
        self.retina_enabled = bool(retina)
        self.info_flow = bool(info_flow)
        self.external_motion = bool(external_motion)
        self.observation_structure = {"qpos": 2, "target": 3}
        SMCMujocoEnv.__init__(
            self,
            xml_file=xml_file,
            frame_skip=frame_skip,
            obs_mode=obs_mode,
            reward_mode=reward_mode,
            episode_steps=episode_steps,
            reset_noise_scale=reset_noise_scale,
            render_mode=render_mode,
            width=width,
            height=height,
            render_kwargs={"default_camera_config": default_camera_config, **kwargs},
        )
        EzPickle.__init__(
            self,
            xml_file=xml_file, frame_skip=frame_skip, obs_mode=obs_mode, reward_mode=reward_mode,
            episode_steps=episode_steps, reward_angle_weight=reward_angle_weight, max_shift=max_shift,
            target_range=target_range, retina=retina, info_flow=info_flow, external_motion=external_motion,
            reset_noise_scale=reset_noise_scale, render_mode=render_mode, width=width, height=height,
            default_camera_config=default_camera_config, **kwargs,
        )

    # ---- task hooks -----------------------------------------------------------------------
    def _setup_task(self) -> None:
        model = self.model
        self._head = CameraHead(model)
        self._joint_qpos = self._head.qpos
        self._patches = np.array([model.geom(f"patch{i}").id for i in range(N_PATCHES)])
        self._objects = np.array([model.geom(f"object{i}").id for i in range(N_OBJECTS)])
        self._target_geom, self._mover_geom = model.geom("target").id, model.geom("mover").id
        self._target_mocap = model.body_mocapid[model.body("target").id]
        self._mover_mocap = model.body_mocapid[model.body("mover").id]
        self._eye = PinholeCamera(model, EYE, self.width, self.height)
        self._retina = LogPolarRetina(self.width, self.height) if self.retina_enabled else None
        self._motor_gain = 1.0
        self._mover_phase = 0.0
        self._mover_height = 1.2
        self._previous_view: tuple[np.ndarray, Any, np.ndarray] | None = None  # depth, camera pose, mover mask
        self._flow_info: dict[str, np.ndarray] = {}

    def reset_model(self) -> None:
        rng = self.np_random
        self._motor_gain = 1.0
        self._draw_scene(rng)
        noise = self._reset_noise_scale
        self._set_head(np.array([rng.uniform(-noise, noise), rng.uniform(-noise / 2, noise / 2)]))
        self._target_offset = rng.uniform(-self.target_range, self.target_range, size=2)
        self._target_distance = rng.uniform(*TARGET_DISTANCE)
        self._mover_phase = rng.uniform(0.0, 2.0 * math.pi)
        self._mover_height = rng.uniform(0.9, 1.6)
        self._place_mover(0)

    def _draw_scene(self, rng: np.random.Generator) -> None:
        """Re-draw the wall patches and the floor objects (model arrays: deterministic given the generator)."""
        model, n = self.model, N_PATCHES
        walls = rng.choice(len(WALL_NORMALS), size=n, p=WALL_SHARES)
        along, height = rng.uniform(-2.7, 2.7, size=n), rng.uniform(0.2, 2.8, size=n)
        inner = WALL_INNER - PATCH_SPACING * np.arange(n)  # each patch its own distance from the wall: overlaps never z-fight
        normals = WALL_NORMALS[walls]
        # On the wall at `inner` metres from the room's centre along -normal; `along` runs in the wall's plane.
        positions = -normals * inner[:, None] + np.where(normals[:, :1] != 0, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]]) * along[:, None]
        positions[:, 2] = height
        # Local z to the wall's normal, then a random turn about the normal (in the wall's plane).
        spin = rng.uniform(0.0, math.pi, size=n)
        turns = np.concatenate((np.cos(spin / 2)[:, None], np.sin(spin / 2)[:, None] * normals), axis=1)
        model.geom_pos[self._patches] = positions
        model.geom_quat[self._patches] = _quat_mul_many(turns, WALL_QUATS[walls])
        sizes = np.column_stack((rng.uniform(0.05, 0.25, size=n), rng.uniform(0.05, 0.25, size=n), np.full(n, PATCH_HALF_THICKNESS)))
        model.geom_size[self._patches] = sizes
        model.geom_rbound[self._patches] = np.linalg.norm(sizes, axis=1)  # the bounds MuJoCo's ray casting reads
        model.geom_aabb[self._patches] = np.column_stack((np.zeros((n, 3)), sizes))
        model.geom_rgba[self._patches, :3] = _not_target_red(rng.uniform(0.0, 1.0, size=(n, 3)))
        for geom in self._objects:
            scale = rng.uniform(0.7, 1.4)
            kind = model.geom_type[geom]
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                size, half_height = np.array([0.15 * scale, 0.15 * rng.uniform(0.7, 1.4), 0.15 * scale]), 0.15 * scale
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                size, half_height = np.array([0.12 * scale, 0.2 * scale, 0.0]), 0.2 * scale
            else:
                size, half_height = np.array([0.18 * scale, 0.0, 0.0]), 0.18 * scale
            self._resize(geom, size)
            model.geom_pos[geom] = (rng.uniform(1.2, 2.7), rng.uniform(-2.0, 2.0), half_height)
            model.geom_rgba[geom, :3] = _not_target_red_one(rng.uniform(0.1, 0.9, size=3))

    def _resize(self, geom: int, size: Any) -> None:
        """Set a geom's size and the bounds MuJoCo's ray casting reads (rbound, aabb)."""
        model = self.model
        size = np.asarray(size, dtype=np.float64)
        model.geom_size[geom] = size
        kind = model.geom_type[geom]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            half = size
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            half = np.array([size[0], size[0], size[1]])
        else:
            half = np.full(3, size[0])
        model.geom_rbound[geom] = math.sqrt(half @ half)  # np.linalg.norm's arithmetic, without its checks
        model.geom_aabb[geom] = np.concatenate((np.zeros(3), half))

    def _set_head(self, angles: np.ndarray) -> None:
        self._head.place(self.data, angles)
        self.set_state(self.data.qpos.copy(), np.zeros(self.model.nv))

    def _finish_reset(self) -> None:
        """Place the target on the optical axis the eye has after the target-offset shift (perturbations included)."""
        model, data = self.model, self.data
        start = data.qpos[self._joint_qpos].copy()
        data.qpos[self._joint_qpos] = start + np.radians(self._target_offset)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        pose = self._eye.pose(data)
        data.mocap_pos[self._target_mocap] = pose.position - self._target_distance * pose.rotation[:, 2]
        data.qpos[self._joint_qpos] = start
        self._previous_view = None

    def _apply_reset_option(self, name: str, value: Any) -> None:
        offset = np.asarray(value, dtype=np.float64)
        if (offset.shape not in ((2,), (3,)) or not np.isfinite(offset).all() or np.abs(offset[:2]).max() > 30
                or (offset.shape == (3,) and not 0.3 <= offset[2] <= 2.8)):
            raise ValueError(f"reset option 'target_offset' must be 2 angles (pan, tilt) in [-30, 30] degrees, optionally "
                             f"followed by a distance in [0.3, 2.8] m, got {value!r}")
        self._target_offset = offset[:2].copy()
        if offset.shape == (3,):
            self._target_distance = float(offset[2])

    def _place_mover(self, step: int) -> None:
        if not self.external_motion:
            self.data.mocap_pos[self._mover_mocap] = (0.0, 0.0, -5.0)  # under the floor: out of every view
            return
        along = MOVER_TRACK_HALF * math.sin(self._mover_phase + 2.0 * math.pi * step / MOVER_PERIOD)
        self.data.mocap_pos[self._mover_mocap] = (MOVER_TRACK_X, along, self._mover_height)

    def _simulate(self, action: np.ndarray) -> None:
        self._head.shift(self.data, np.radians(self.max_shift) * self._motor_gain * action)
        self._place_mover(self._step_count + 1)
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)  # the controls are set above
        mujoco.mj_forward(self.model, self.data)  # poses of the settled head, for the images and the flow

    def _state_obs(self) -> np.ndarray:
        pose = self._eye.pose(self.data)
        target = self._eye.to_camera(self.data.mocap_pos[self._target_mocap], pose)
        return np.concatenate((self.data.qpos[self._joint_qpos], target))

    def _target_image_point(self) -> tuple[np.ndarray, bool]:
        """The target's coordinates in the observation image (retinal with a retina), and whether it is seen."""
        return observe_point(self._eye, self.model, self.data, self.data.mocap_pos[self._target_mocap], self._target_geom, self._retina)

    def _features_obs(self) -> np.ndarray:
        uv, seen = self._target_image_point()
        return np.concatenate((uv, [float(seen)], self.data.qpos[self._joint_qpos]))

    def _features_obs_shape(self) -> tuple[int, ...]:
        return (5,)

    def _pixels(self) -> np.ndarray:
        image = super()._pixels()
        return self._retina.warp(image) if self._retina is not None else image

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        return {"angle": -self.reward_angle_weight * angle_off_axis(next_obs[..., 2:5])}

    def _task_error(self, state: np.ndarray) -> float:
        return float(angle_off_axis(state[2:5]))

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        return task_error < 2.0

    def _task_state(self, state: np.ndarray) -> np.ndarray:
        """Head angles, the target in the eye's frame, the target and the moving ball in the world (m)."""
        return np.concatenate((state, self.data.mocap_pos[self._target_mocap], self.data.mocap_pos[self._mover_mocap]))

    def _extra_info(self, state: np.ndarray) -> dict[str, Any]:
        info: dict[str, Any] = {"target_visible": self._target_image_point()[1]}
        if self.info_flow:
            info.update(self._ground_truth_motion())
        return info

    def _ground_truth_motion(self) -> dict[str, np.ndarray]:
        """The step's self-induced flow and the externally moving pixels (from the previous view to this one)."""
        renderer = self.observation_renderer
        renderer.update(self.data)
        depth = renderer.depth()
        mover = renderer.segmentation() == self._mover_geom
        pose = self._eye.pose(self.data)
        if self._retina is not None:
            mover = self._retina.warp(mover.astype(np.uint8), nearest=True).astype(bool)
        if self._previous_view is None:
            flow = np.zeros((self.height, self.width, 2), dtype=np.float32)
            mask = np.zeros((self.height, self.width), dtype=bool)
        else:
            previous_depth, previous_pose, previous_mover = self._previous_view
            flow = camera_flow(previous_depth, self._eye, previous_pose, pose, self._retina)
            # Changed by the ball: where it is now, and where it was, carried along by the camera's own flow.
            mask = mover | transport_mask(previous_mover, flow, None if self._retina is None else self.height)
        self._previous_view = (depth, pose, mover)
        return {"flow": flow, "external_mask": mask}

    @property
    def goal(self) -> np.ndarray:
        """The target's world position (m): the task error is the angle to it."""
        return self.data.mocap_pos[self._target_mocap].copy()

    @property
    def eye_camera(self) -> PinholeCamera:
        """The eye camera's intrinsics at the observation size, for projecting points and flows."""
        return self._eye

    @property
    def retina(self) -> LogPolarRetina | None:
        """The retinal mapping of the observations (None without `retina=True`)."""
        return self._retina

    def _apply_perturbation(self, name: str, value: float) -> None:
        eye = self._eye.id
        if name == "motor_gain":
            self._motor_gain = float(value)
        elif name == "camera_offset":
            roll_camera(self.model, eye, self._nominal_model["cam_quat"][eye], value)
        elif name == "camera_fovy":
            self.model.cam_fovy[eye] = float(value)
