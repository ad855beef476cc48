"""HandEyeReach: a 4-joint arm reaches visual targets, seen through a pan-tilt camera head (thesis paper B, IROS 2015)."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from smc_envs.base import CAMERA_ROLL, POSITIVE, Limits, SMCMujocoEnv, safe_norm
from smc_envs.vision import CameraHead, PinholeCamera, observe_point, occluded, roll_camera

DEFAULT_CAMERA_CONFIG = {"distance": 2.5, "azimuth": 150.0, "elevation": -20.0, "lookat": np.array([0.35, 0.1, 0.9])}
ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex")
HOME = np.array([0.0, 0.2, 0.0, 1.0])  # rad: the hand 10 cm above the table, in front of the shoulder
TABLE_TOP = 0.45  # m
TARGET_BOX = ((0.3, 0.85), (-0.45, 0.45), (TABLE_TOP + 0.05, TABLE_TOP + 0.35))  # m: where targets may be (x, y, z)
TARGET_JOINT_RANGES = ((-0.8, 0.8), (-0.2, 1.0), (-0.8, 0.8), (0.3, 1.9))  # rad: configurations targets are drawn from
MIN_DEPTH = 0.05  # m: points nearer the camera plane project as if this far (finite pixels, never a division by 0)


class HandEyeReachEnv(SMCMujocoEnv):
    """
    ## Description
    A 4-joint arm with PR2-like proportions (shoulder pan, shoulder lift, upper-arm roll,
    elbow flex) stands beside a table; a yellow marker is on its hand, a red target sphere on a
    thin stand above the table, and the pan-tilt camera head (the one of GazeForwardModel)
    above the shoulder and to its left looks at the table. The arm must bring its marker onto
    the target *in the camera image*. The task reproduces the experiment of the thesis's paper
    B (IROS 2015): a robot learns, from its own joint commands, how its hand moves in its
    image, and reaches visual targets with that model, without a calibrated arm or camera.
    `info` also has the 3-D distance, so that estimating 3-D positions from gaze shifts (the
    paper's second result) can be checked.

    Upper arm 0.40 m, forearm and hand 0.42 m to the marker; the arm touches the table (it
    cannot pass through it), nothing else collides. Joint angles are 0 with the arm straight
    forward; shoulder lift and elbow flex are positive downwards.

    A scripted expert, `smc_envs.experts.HandEyeReachExpert`, reaches the target from the
    true task state (`info["task_state"]`): the marker onto the target by inverse kinematics
    (`smc_envs.kinematics.solve_ik`), arriving at a random step and held there: the data a
    trajectory model is trained on. `benchmarks/experts.py` measures its success. Labeled
    images (`smc_envs.datasets.labeled_images`) box the target sphere (class 0, kept red) and
    the marker (class 1).

    ## Action Space
    `Box(-1, 1, (4,), float32)`: joint position increments, in units of `max_step` (0.1 rad)
    a step; position servos move the joints to the commanded angles (within 0.01 rad by the
    end of the 0.1 s step for a full increment). With `head_control=True`,
    `Box(-1, 1, (6,), float32)`: two more for the head's pan and tilt, in units of
    `max_head_step` (0.1 rad). Commands are clipped to the joint limits; actions outside
    [-1, 1] are clipped.

    | Num | Action | Min | Max | Name (in XML) | Joint | Type (Unit) |
    |-----|--------|-----|-----|---------------|-------|-------------|
    | 0 | shoulder pan increment | -1 | 1 | shoulder_pan | hinge | angle (rad) / 0.1 |
    | 1 | shoulder lift increment | -1 | 1 | shoulder_lift | hinge | angle (rad) / 0.1 |
    | 2 | upper-arm roll increment | -1 | 1 | upper_arm_roll | hinge | angle (rad) / 0.1 |
    | 3 | elbow flex increment | -1 | 1 | elbow_flex | hinge | angle (rad) / 0.1 |
    | 4 | head pan increment (`head_control=True`) | -1 | 1 | pan | hinge | angle (rad) / 0.1 |
    | 5 | head tilt increment (`head_control=True`) | -1 | 1 | tilt | hinge | angle (rad) / 0.1 |

    ## Observation Space
    `obs_mode="features"` (default): `Box(-inf, inf, (12,), float64)`: the marker's and the
    target's image coordinates in the head camera (`u`, `v` in pixels, column and row from the
    top-left pixel's centre, each followed by a flag that is 1 when the point is in view and
    not occluded), the 4 arm joint angles and the 2 head angles (rad). The features carry all
    the reward reads, so with `obs_mode="features"` `env.unwrapped.task_cost` takes feature
    observations: a model-based agent can learn and plan on the features alone.
    `obs_mode="pixels"`: the head camera image, `Box(0, 255, (height, width, 3), uint8)` (64x64
    by default, any size). `obs_mode="state"`: `Box(-inf, inf, (16,), float64)`, below.
    `obs_mode="dict"`: `"state"`, `"pixels"` and `"features"` together. `obs_mode="goal"`: a
    gymnasium-robotics `GoalEnv`-style `Dict` for goal relabelling (SB3's `HerReplayBuffer`):
    `"achieved_goal"` the marker's image coordinates `(2,)`, `"desired_goal"` the target's
    `(2,)`, `"observation"` the state without the target (joint and head angles, the marker's
    world position and pixel: `(11,)`); the target's world position is left out, as it would give
    the desired goal away. With `head_control=True` the desired goal moves when the head does.

    | Num | State observation | Unit |
    |-----|-------------------|------|
    | 0-3 | arm joint angles | rad |
    | 4-5 | head pan and tilt | rad |
    | 6-8 | marker position (world) | m |
    | 9-11 | target position (world) | m |
    | 12-13 | marker image coordinates (u, v) | pixels |
    | 14-15 | target image coordinates (u, v) | pixels |

    Image coordinates of points nearer than 5 cm to the camera plane are computed as if at 5 cm
    (finite, far outside the image). `env.unwrapped.observation_structure` is
    `{"arm_qpos": 4, "head_qpos": 2, "hand": 3, "target": 3, "hand_pixel": 2, "target_pixel": 2}`.

    Rendering uses an offscreen OpenGL (EGL) context per env. With `gymnasium.vector.AsyncVectorEnv`
    (or `make_vec(..., vectorization_mode="async")`), pass `context="spawn"` if the parent process
    has rendered anything: a forked child inherits the parent's contexts and can hang when it renders.

    ## Rewards
    With `reward_mode="dense"` (default), on the state after the step:

    `reward = -w_dist * ||uv_marker - uv_target||`

    the image-plane distance in pixels, with `w_dist = reward_dist_weight` (0.1); `info` has it
    as `reward_dist`. `reward_mode="terminal"` gives `-task_error` on the last step of the
    episode and 0 before; `reward_mode="qualitative"` gives the category on the last step. The
    last step is the episode's length however it is set (`max_episode_steps` of
    `gymnasium.make`, `episode_steps`, or the registered 50). With `obs_mode="goal"` (which
    needs `reward_mode="dense"`) the reward is the same distance, from the goals alone:
    `env.unwrapped.compute_reward(achieved_goal, desired_goal, info)` computes it, vectorised
    over batches of goals; `compute_terminated` is `info["sim_unstable"]`, `compute_truncated`
    is False.

    `task_error` is the image-plane distance in pixels; `info["distance_3d"]` the distance
    between marker and target centres in metres; `info["hand_visible"]` and
    `info["target_visible"]` the features' flags. `qualitative_reward` is 3 (excellent) at most
    `success_pixels`, 2 (good) at most 3 times that, 1 (fair) at most 8 times, else 0.
    `is_success` is true once the distance has stayed within `success_pixels` (3) for 3
    consecutive steps.

    ## Starting State
    The arm starts near its home configuration (0, 0.2, 0, 1.0) rad, each joint uniform in
    +-`reset_noise_scale` (0.1 rad) around it and at rest (`reset_noise_scale=0`: the same
    start for every seed), the head straight at the table (pan = tilt = 0). The target (the
    goal, drawn whatever the noise scale) is where the marker would be at a random
    configuration that puts it above the table and in the camera's view: so every target is
    reachable and seen at the start. `options={"target": [x, y, z]}` (m) places it instead.
    `dt = frame_skip * timestep = 20 * 0.005 s`.

    Perturbations (`reset(options={...})`; each a number, in effect from the start, or
    `{"value": v, "start_step": k}`, in effect from the k-th step on):

    | Option | Effect |
    |--------|--------|
    | `motor_gain` | multiply every arm joint increment by this factor (a weak motor < 1) |
    | `forearm_scale` | scale the forearm's length (to the marker) by this factor |
    | `camera_offset` | roll the head camera by this many degrees about its optical axis |

    ## Episode End
    ### Termination
    Only if the simulation becomes unstable (`info["sim_unstable"]`).
    ### Truncation
    After 50 steps (5 s), by the `TimeLimit` wrapper that `gymnasium.make` adds.

    ## Arguments
    ## Version History
    - v0: first version; `obs_mode="goal"` added (2026-12-17, same id: nothing else changed).
    """

    obs_modes = ("features", "pixels", "state", "dict", "goal")
    goal_parts = ("hand_pixel", "target_pixel")  # achieved goal: the marker's pixel; desired goal: the target's
    goal_hidden_parts = ("target",)  # the target's world position would give the desired goal away
    default_episode_steps = 50
    success_hold_steps = 3
    perturbations = {
        "motor_gain": "factor on every arm joint increment",
        "forearm_scale": "factor on the forearm's length",
        "camera_offset": "roll (degrees) of the head camera about its optical axis",
    }
    perturbation_limits = {"motor_gain": POSITIVE, "forearm_scale": Limits(0.5, 1.5), "camera_offset": CAMERA_ROLL}
    extra_reset_options = {"target": "the target's position (x, y, z) in m, instead of a random one"}
    perturbed_model_fields = ("cam_quat", "geom_pos", "geom_size", "geom_rbound")
    observation_camera = "eye"
    task_error_unit = "pixels"
    image_size_default = 64
    label_classes = ("target", "marker")  # labeled images (smc_envs.datasets): the red sphere, the hand's marker
    object_state_parts = ("target",)  # the target's world position
    label_target_red = True

    def __init__(
        self,
        xml_file: str = "hand_eye.xml",
        frame_skip: int = 20,
        obs_mode: str = "features",
        reward_mode: str = "dense",
        episode_steps: int | None = None,
        reward_dist_weight: float = 0.1,
        max_step: float = 0.1,
        max_head_step: float = 0.1,
        head_control: bool = False,
        success_pixels: float = 3.0,
        reset_noise_scale: float = 0.1,
        render_mode: str | None = None,
        width: int | None = None,
        height: int | None = None,
        default_camera_config: dict[str, Any] | None = DEFAULT_CAMERA_CONFIG,
        **kwargs: Any,
    ) -> None:
        """Create the task.

        Args:
            xml_file: MJCF model; a bare name is looked up in `smc_envs/assets/`.
            frame_skip: MuJoCo steps (0.005 s each) per control step.
            obs_mode: `"features"`, `"pixels"`, `"state"`, `"dict"` or `"goal"` (a `GoalEnv`-style dict).
            reward_mode: `"dense"`, `"terminal"` or `"qualitative"`.
            episode_steps: control steps per episode, where the terminal reward comes (None: the
                `max_episode_steps` of the `TimeLimit` from `gymnasium.make`, else 50; an explicit
                value must equal that `max_episode_steps`).
            reward_dist_weight: weight of the image-plane distance (pixels) between marker and target.
            max_step: the largest arm joint increment per step, rad (action 1).
            max_head_step: the largest head increment per step, rad (with `head_control`).
            head_control: the action also moves the head (6 values instead of 4).
            success_pixels: success radius in the image, pixels.
            reset_noise_scale: half-width (rad) of the uniform noise on the initial arm angles.
            render_mode: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` or None.
            width: width of the camera image and of `render()` (default 64, in every obs mode: features are its pixels).
            height: height of the camera image and of `render()` (default 64).
            default_camera_config: free-camera settings for `render()`.
        """
        if not 0 < max_step <= 0.5:
            raise ValueError(f"max_step must be in (0, 0.5] rad, got {max_step!r}")
        if not 0 < max_head_step <= 0.5:
            raise ValueError(f"max_head_step must be in (0, 0.5] rad, got {max_head_step!r}")
        if not success_pixels > 0:
            raise ValueError(f"success_pixels must be > 0, got {success_pixels!r}")
        if not 0 <= reset_noise_scale <= 0.5:
            raise ValueError(f"reset_noise_scale must be in [0, 0.5] rad, got {reset_noise_scale!r}")
        self.reward_dist_weight = float(reward_dist_weight)
        self.max_step = float(max_step)
        self.max_head_step = float(max_head_step)
        self.head_control = bool(head_control)
        self.success_pixels = float(success_pixels)
        self.qualitative_thresholds = (self.success_pixels, 3 * self.success_pixels, 8 * self.success_pixels)
        self.action_dim = 6 if self.head_control else 4
        self.observation_structure = {"arm_qpos": 4, "head_qpos": 2, "hand": 3, "target": 3, "hand_pixel": 2, "target_pixel": 2}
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
            episode_steps=episode_steps, reward_dist_weight=reward_dist_weight, max_step=max_step,
            max_head_step=max_head_step, head_control=head_control, success_pixels=success_pixels,
            reset_noise_scale=reset_noise_scale, render_mode=render_mode, width=width, height=height,
            default_camera_config=default_camera_config, **kwargs,
        )

    # ---- task hooks -----------------------------------------------------------------------
    def _setup_task(self) -> None:
        model = self.model
        self._arm_qpos = np.array([model.joint(name).qposadr[0] for name in ARM_JOINTS])
        self._arm_actuators = np.array([model.actuator(name).id for name in ARM_JOINTS])
        self._arm_low, self._arm_high = model.actuator_ctrlrange[self._arm_actuators].T.copy()
        self._head = CameraHead(model)
        self._eye = PinholeCamera(model, "eye", self.width, self.height)
        self._marker_geom, self._target_geom = model.geom("hand_marker").id, model.geom("target").id
        self._stand_geom = model.geom("target_stand").id
        self._forearm_geoms = np.array([model.geom(name).id for name in ("forearm", "hand", "hand_marker")])
        self._target_mocap = model.body_mocapid[model.body("target").id]
        self._arm_command = HOME.copy()
        self._motor_gain = 1.0
        self._points: tuple[np.ndarray, np.ndarray] | None = None  # _image_points' cache, cleared whenever the scene changes

    def reset_model(self) -> None:
        rng = self.np_random
        self._motor_gain = 1.0
        noise = self._reset_noise_scale
        start = np.clip(HOME + rng.uniform(-noise, noise, size=4), self._arm_low, self._arm_high)
        qpos, qvel = self.init_qpos.copy(), np.zeros(self.model.nv)
        qpos[self._arm_qpos] = start
        self._arm_command = start.copy()
        self.data.ctrl[self._arm_actuators] = start
        self._head.place(self.data, np.zeros(2))
        qpos[self._head.qpos] = 0.0
        self.set_state(qpos, qvel)
        self._place_target(self._draw_target(rng))

    def _draw_target(self, rng: np.random.Generator) -> np.ndarray:
        """Where the marker is at a random configuration, above the table and seen by the camera with the arm at its start.

        Rejection sampling (at most 200 draws; the last is kept if none passes, which the seeds tried never needed).
        """
        model, data, start = self.model, self.data, self.data.qpos.copy()
        data.mocap_pos[self._target_mocap] = (0.0, 0.0, -5.0)  # the old target out of the way of the visibility test
        for _ in range(200):
            data.qpos[self._arm_qpos] = [rng.uniform(*bounds) for bounds in TARGET_JOINT_RANGES]
            mujoco.mj_kinematics(model, data)
            point = data.geom_xpos[self._marker_geom].copy()
            if not all(low <= value <= high for value, (low, high) in zip(point, TARGET_BOX)):
                continue
            data.qpos[:] = start
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            if observe_point(self._eye, model, data, point, -1)[1]:  # nothing between the camera and the point
                break
        data.qpos[:] = start
        mujoco.mj_kinematics(model, data)
        return point

    def _place_target(self, point: np.ndarray) -> None:
        """The target sphere at `point`, its stand reaching down to the table."""
        self.data.mocap_pos[self._target_mocap] = point
        half = max(0.5 * (point[2] - TABLE_TOP), 1e-3)
        self.model.geom_size[self._stand_geom, 1] = half
        self.model.geom_pos[self._stand_geom] = (0.0, 0.0, -half)
        self.model.geom_rbound[self._stand_geom] = math.hypot(half, self.model.geom_size[self._stand_geom, 0])
        self._points = None

    def _apply_reset_option(self, name: str, value: Any) -> None:
        point = np.asarray(value, dtype=np.float64)
        if point.shape != (3,) or not np.isfinite(point).all() or not TABLE_TOP <= point[2] <= 2.0:
            raise ValueError(f"reset option 'target' must be a finite position (x, y, z) in m with z in [{TABLE_TOP}, 2], got {value!r}")
        self._place_target(point)

    def _simulate(self, action: np.ndarray) -> None:
        increment = self.max_step * self._motor_gain * action[:4]
        self._arm_command = np.clip(self._arm_command + increment, self._arm_low, self._arm_high)
        self.data.ctrl[self._arm_actuators] = self._arm_command
        if self.head_control:
            self._head.shift(self.data, self.max_head_step * action[4:6])
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)  # the controls are set above
        mujoco.mj_forward(self.model, self.data)  # poses at the step's end, for the images and the projections
        self._points = None

    def _image_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The marker's and the target's image coordinates (2, 2) and whether each is seen (2,): in view and not occluded.

        Computed once per scene change (a step, a reset, a perturbation) with one camera pose: the
        state, the features and `info` all read them. Points nearer than MIN_DEPTH to the camera
        plane project as if that far (finite pixels); whether they are in view uses their true depth.
        """
        if self._points is None:
            eye, data = self._eye, self.data
            pose = eye.pose(data)
            points = np.stack((data.geom_xpos[self._marker_geom], data.mocap_pos[self._target_mocap]))
            local = np.stack([eye.to_camera(point, pose) for point in points])  # one at a time: the same bits as a single point's
            depth = -local[:, 2]
            clamped = np.maximum(depth, MIN_DEPTH)
            focal = eye.focal
            uv = np.stack((eye.cx + focal * local[:, 0] / clamped, eye.cy - focal * local[:, 1] / clamped), axis=-1)
            seen = np.zeros(2, dtype=bool)
            for index, geom in enumerate((self._marker_geom, self._target_geom)):
                if depth[index] > 0:
                    true_uv = uv[index] if depth[index] >= MIN_DEPTH else np.array(
                        [eye.cx + focal * local[index, 0] / depth[index], eye.cy - focal * local[index, 1] / depth[index]])
                    seen[index] = bool(eye.in_view(true_uv, depth[index])) and not occluded(
                        self.model, data, pose.position, points[index], geom)
            self._points = (uv, seen)
        return self._points

    def _state_obs(self) -> np.ndarray:
        hand, target = self.data.geom_xpos[self._marker_geom], self.data.mocap_pos[self._target_mocap]
        uv, _ = self._image_points()
        return np.concatenate((self.data.qpos[self._arm_qpos], self.data.qpos[self._head.qpos], hand, target, uv.ravel()))

    def _features_obs(self) -> np.ndarray:
        """Marker and target pixels (the state's: so the features' cost is the reward exactly), their flags, the joints."""
        uv, seen = self._image_points()
        return np.concatenate((uv[0], [float(seen[0])], uv[1], [float(seen[1])],
                               self.data.qpos[self._arm_qpos], self.data.qpos[self._head.qpos]))

    def features_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        return {"dist": -self.reward_dist_weight * safe_norm(next_obs[..., 0:2] - next_obs[..., 3:5])}

    def _features_obs_shape(self) -> tuple[int, ...]:
        return (12,)

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        return self.goal_reward_terms(next_obs[..., 12:14], next_obs[..., 14:16])

    def goal_reward_terms(self, achieved_goal: Any, desired_goal: Any) -> dict[str, Any]:
        return {"dist": -self.reward_dist_weight * safe_norm(achieved_goal - desired_goal)}

    def _task_error(self, state: np.ndarray) -> float:
        offset = state[12:14] - state[14:16]
        return math.sqrt(offset @ offset)

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        return task_error <= self.success_pixels

    def _extra_info(self, state: np.ndarray) -> dict[str, Any]:
        offset = state[6:9] - state[9:12]
        _, seen = self._image_points()
        return {"distance_3d": math.sqrt(offset @ offset), "hand_visible": bool(seen[0]), "target_visible": bool(seen[1])}

    def labeled_objects(self) -> list[tuple[int, int, np.ndarray]]:
        """(class, body, centre in the world) of each labeled object: the target sphere and the marker."""
        model, data = self.model, self.data
        return [(0, int(model.geom_bodyid[self._target_geom]), data.mocap_pos[self._target_mocap].copy()),
                (1, int(model.geom_bodyid[self._marker_geom]), data.geom_xpos[self._marker_geom].copy())]

    def labeled_geoms(self, body: int) -> np.ndarray:
        """The labeled objects are single geoms: the target sphere (not its stand), the marker (not the forearm it is on)."""
        own = {int(self.model.geom_bodyid[geom]): geom for geom in (self._target_geom, self._marker_geom)}
        return np.array([own[body]]) if body in own else super().labeled_geoms(body)

    @property
    def goal(self) -> np.ndarray:
        """The target's image coordinates (u, v) in pixels: the task error is measured against them."""
        return self._image_points()[0][1].copy()

    @property
    def eye_camera(self) -> PinholeCamera:
        """The head camera's intrinsics at the observation size."""
        return self._eye

    def _apply_perturbation(self, name: str, value: float) -> None:
        model, nominal = self.model, self._nominal_model
        self._points = None
        if name == "motor_gain":
            self._motor_gain = float(value)
        elif name == "forearm_scale":
            for geom in self._forearm_geoms:
                model.geom_pos[geom] = nominal["geom_pos"][geom] * value
            forearm = self._forearm_geoms[0]
            model.geom_size[forearm, 1] = nominal["geom_size"][forearm, 1] * value
            model.geom_rbound[forearm] = nominal["geom_rbound"][forearm] * value
        elif name == "camera_offset":
            roll_camera(model, self._eye.id, nominal["cam_quat"][self._eye.id], value)
