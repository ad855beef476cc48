"""Throw: a 7-joint arm throws a ball into the red one of three bins (thesis paper E, IROS 2017)."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from smc_envs.arm7 import SevenJointArm, weld_at_current_pose
from smc_envs.base import CAMERA_ROLL, POSITIVE, SMCMujocoEnv, safe_norm
from smc_envs.vision import roll_camera

DEFAULT_CAMERA_CONFIG = {"distance": 3.6, "azimuth": -60.0, "elevation": -18.0, "lookat": np.array([1.3, 0.0, 0.5])}
START_POSE = np.array([0.0, 1.4, 0.0, 0.0, 0.0, 0.0, 0.0])  # rad: the arm hanging forward-down, ready for an underarm swing
N_BINS = 3  # bin 0 (red) is the target; bins 1 and 2 (green, blue) are distractors
BALL_RADIUS, BIN_HEIGHT = 0.03, 0.16  # m
LANDING_CEILING = BIN_HEIGHT + BALL_RADIUS + 0.02  # m: above this the ball's centre touches nothing it can land on
GRAVITY = 9.81  # m/s^2, as in throw.xml
BIN_INNER_RADIUS, BIN_SEGMENTS = 0.2, 16  # m: the wall's inner faces (16 segments)
# The farthest a ball inside can be from the centre: in a corner of the 16-gon, plus 1 cm for the soft contacts' give
# (a ball outside is at least 0.245 m from the centre).
IN_BIN = (BIN_INNER_RADIUS - BALL_RADIUS) / math.cos(math.pi / BIN_SEGMENTS) + 0.01
BIN_DISTANCE, BIN_ANGLE, BIN_SEPARATION = (1.0, 3.0), 0.6, 0.6  # m, rad, m: where bins may stand
FLIGHT_LIMIT, SETTLE_LIMIT, SETTLED_SPEED = 4.0, 1.5, 0.05  # s, s, m/s
OPEN_AROUND_BALL, OPEN_WIDE = 0.035, 0.05  # m: finger openings while holding (no finger touches the ball) and after the release


class ThrowEnv(SMCMujocoEnv):
    """
    ## Description
    The PR2-like 7-joint arm of the manipulation tasks (`smc_envs/assets/arm7.xml`) stands on
    a pedestal, its shoulder 1.3 m above the floor, holding a ball. Three round bins stand on the
    floor 1 to 3 m ahead, at random places redrawn at every reset: the red one is the target,
    the green and the blue ones are distractors. The arm swings for 20 steps; the ball is
    released at a set step (or, with `release="action"`, when the policy says so); the
    episode ends when the ball has landed: on the floor (a ball there can no longer get into a
    bin), or in or on a bin once it has come to rest. The task reproduces the throwing
    experiment of the thesis's paper E (IROS 2017): a policy sees one image of the scene and
    must produce the whole arm trajectory that puts the ball in the red bin.

    The ball is held by a weld to the hand (the fingers stay open around it, touching
    nothing), so the release is exact: the ball leaves with the hand's velocity at that
    instant. The ball, the bins and the floor collide; the arm's links collide with the
    floor. Each bin: inner radius 0.2 m, walls 0.16 m high.

    A scripted expert, `smc_envs.experts.ThrowExpert`, makes valid throws from the true task
    state (`info["task_state"]`), its release angle drawn at random: the data a trajectory
    model is trained on. `benchmarks/experts.py` measures its success (docs/benchmarks.md).

    ## Action Space
    `Box(-1, 1, (7,), float32)`: joint position increments, in units of `max_step` (0.4 rad)
    a step (8 rad/s at 20 Hz), for shoulder pan, shoulder lift, upper-arm roll, elbow flex,
    forearm roll, wrist flex and wrist roll, in that order; stiff position servos follow the
    commanded angles, clipped to the joint ranges. With `release="action"`,
    `Box(-1, 1, (8,), float32)`: the eighth value releases the ball the first time it is
    positive. For `SMC/ThrowBandit-v0` the action is the whole `(20, 7)` trajectory.

    | Num | Action | Joint | Range (rad) |
    |-----|--------|-------|-------------|
    | 0 | shoulder pan increment | shoulder_pan | -1.7 .. 1.7 |
    | 1 | shoulder lift increment (positive: down) | shoulder_lift | -1.6 .. 1.4 |
    | 2 | upper-arm roll increment | upper_arm_roll | -1.6 .. 1.6 |
    | 3 | elbow flex increment (positive: down) | elbow_flex | -0.2 .. 2.4 |
    | 4 | forearm roll increment | forearm_roll | -3.14 .. 3.14 |
    | 5 | wrist flex increment | wrist_flex | -2.0 .. 2.0 |
    | 6 | wrist roll increment | wrist_roll | -6.28 .. 6.28 |
    | 7 | release when > 0 (`release="action"` only) | | |

    ## Observation Space
    `obs_mode="pixels"` (default): the `observer` camera's image of the scene (behind and above
    the robot, looking at the bins), `Box(0, 255, (height, width, 3), uint8)`, 64x64 by
    default. `obs_mode="state"`: `Box(-inf, inf, (26,), float64)`, below. `obs_mode="dict"`:
    both.

    | Num | State observation | Unit |
    |-----|-------------------|------|
    | 0-6 | arm joint angles | rad |
    | 7-13 | arm joint velocities | rad/s |
    | 14-16 | ball position (world) | m |
    | 17-19 | ball velocity | m/s |
    | 20-21 | target (red) bin centre (x, y) | m |
    | 22-23 | touchdown point (x, y): where the ball first touched the floor or a bin (0 before) | m |
    | 24 | released: 1 once the ball has left the hand | |
    | 25 | landed: 1 once the ball has landed (touched the floor, or come to rest after touching a bin) | |

    `env.unwrapped.observation_structure` is
    `{"arm_qpos": 7, "arm_qvel": 7, "ball_pos": 3, "ball_vel": 3, "target": 2, "touchdown": 2, "released": 1, "landed": 1}`.
    `info["task_state"]` adds the centres (x, y) of all three bins, target first.

    ## Rewards
    `task_error` is the horizontal distance (m) to the target bin's centre: of the touchdown
    point (the landing distance) once the ball has landed, of the ball before. With
    `reward_mode="dense"` (default):

    `reward = -w_dist * landing * task_error - w_ctrl * ||action||^2`

    with `landing` 1 on the step the ball lands (0 before and after), `w_dist =
    reward_dist_weight` (1.0) and `w_ctrl = reward_ctrl_weight` (0.001): over an episode the
    landing distance is counted once. `reward_mode="terminal"` gives `-task_error` on the last
    step; `reward_mode="qualitative"` gives the category on the last step: 3 (excellent)
    exactly when the ball rests in the target bin, else 2 (good) for a touchdown within 0.5 m
    of its centre, 1 (fair) within 1 m, 0 (bad) beyond. `is_success` is true exactly when the
    ball has landed and rests in the target bin (its centre at most 0.183 m from the bin's
    centre and below the rim). The last step is the one where the ball lands, or the
    episode's length (`max_episode_steps` of `gymnasium.make`, `episode_steps`, or the
    registered 20) if that comes first; a ball still in the air then is flown until it lands
    within that step.

    ## Starting State
    The arm starts at rest hanging forward and down (shoulder lift 1.4 rad, the other joints
    0), each joint uniform in +-`reset_noise_scale` (0.01 rad) around it (`reset_noise_scale=0`:
    the same start for every seed), the ball in its hand. The bins (redrawn whatever the noise
    scale) stand 1 to 3 m from the pedestal, within 34 degrees (0.6 rad) of straight ahead, at least
    0.6 m apart. `options={"target": [x, y]}` (m) places the red bin instead.
    `dt = frame_skip * timestep = 25 * 0.002 s`.

    Perturbations (`reset(options={...})`; each a number, in effect from the start, or
    `{"value": v, "start_step": k}`, in effect from the k-th step on):

    | Option | Effect |
    |--------|--------|
    | `motor_gain` | multiply every joint increment by this factor (a weak motor < 1) |
    | `ball_mass` | multiply the ball's mass (and inertia) by this factor |
    | `camera_offset` | roll the observer camera by this many degrees about its optical axis |

    ## Episode End
    ### Termination
    When the ball has landed (touched the floor, or come to rest after touching a bin), or if
    the simulation becomes unstable (`info["sim_unstable"]`).
    ### Truncation
    After 20 steps (1 s of swinging), by the `TimeLimit` wrapper that `gymnasium.make` adds.

    ## Arguments
    ## Version History
    - v0: first version.
    """

    obs_modes = ("pixels", "state", "dict")
    default_episode_steps = 20
    success_hold_steps = 1
    perturbations = {
        "motor_gain": "factor on every joint increment",
        "ball_mass": "factor on the ball's mass and inertia",
        "camera_offset": "roll (degrees) of the observer camera about its optical axis",
    }
    perturbation_limits = {"motor_gain": POSITIVE, "ball_mass": POSITIVE, "camera_offset": CAMERA_ROLL}
    extra_reset_options = {"target": "the red bin's centre (x, y) in m, instead of a random place"}
    perturbed_model_fields = ("body_mass", "body_inertia", "cam_quat")
    observation_camera = "observer"
    task_error_unit = "m"
    releases = ("step", "action")
    label_classes = ("target_bin", "distractor_bin", "ball")  # labeled images (smc_envs.datasets), class 0 red
    object_state_parts = ("target",)  # the red bin's centre
    label_target_red = True

    def __init__(
        self,
        xml_file: str = "throw.xml",
        frame_skip: int = 25,
        obs_mode: str = "pixels",
        reward_mode: str = "dense",
        episode_steps: int | None = None,
        release: str = "step",
        release_step: int = 10,
        max_step: float = 0.4,
        reward_dist_weight: float = 1.0,
        reward_ctrl_weight: float = 0.001,
        reset_noise_scale: float = 0.01,
        render_mode: str | None = None,
        width: int | None = None,
        height: int | None = None,
        default_camera_config: dict[str, Any] | None = DEFAULT_CAMERA_CONFIG,
        **kwargs: Any,
    ) -> None:
        """Create the task.

        Args:
            xml_file: MJCF model; a bare name is looked up in `smc_envs/assets/`.
            frame_skip: MuJoCo steps (0.002 s each) per control step.
            obs_mode: `"pixels"`, `"state"` or `"dict"`.
            reward_mode: `"dense"`, `"terminal"` or `"qualitative"`.
            episode_steps: control steps per episode, where the terminal reward comes at the latest (None: the
                `max_episode_steps` of the `TimeLimit` from `gymnasium.make`, else 20; an explicit value must
                equal that `max_episode_steps`).
            release: `"step"` (the ball leaves the hand at the end of step `release_step`) or `"action"` (an
                eighth action value releases it; at the episode's last step at the latest).
            release_step: with `release="step"`, the control step (1-based) at whose end the ball is released.
            max_step: the largest joint increment per step, rad (action 1).
            reward_dist_weight: weight of the ball's landing distance to the target bin (m).
            reward_ctrl_weight: weight of the squared action.
            reset_noise_scale: half-width (rad) of the uniform noise on the initial joint angles.
            render_mode: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` or None.
            width: width of the camera image and of `render()` (64 by default with pixel observations, else 480).
            height: height of the camera image and of `render()`.
            default_camera_config: free-camera settings for `render()`.
        """
        if release not in self.releases:
            raise ValueError(f"release={release!r} is not accepted; accepted values: {self.releases}")
        if not (isinstance(release_step, (int, np.integer)) and release_step >= 1):
            raise ValueError(f"release_step must be an integer >= 1, got {release_step!r}")
        if not 0 < max_step <= 1.0:
            raise ValueError(f"max_step must be in (0, 1] rad, got {max_step!r}")
        if not 0 <= reset_noise_scale <= 0.2:
            raise ValueError(f"reset_noise_scale must be in [0, 0.2] rad, got {reset_noise_scale!r}")
        self.release = release
        self.release_step = int(release_step)
        self.max_step = float(max_step)
        self.reward_dist_weight = float(reward_dist_weight)
        self.reward_ctrl_weight = float(reward_ctrl_weight)
        self.qualitative_thresholds = (IN_BIN, 0.5, 1.0)
        self.action_dim = 8 if release == "action" else 7
        self.observation_structure = {"arm_qpos": 7, "arm_qvel": 7, "ball_pos": 3, "ball_vel": 3, "target": 2, "touchdown": 2,
                                      "released": 1, "landed": 1}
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
            episode_steps=episode_steps, release=release, release_step=release_step, max_step=max_step,
            reward_dist_weight=reward_dist_weight, reward_ctrl_weight=reward_ctrl_weight,
            reset_noise_scale=reset_noise_scale, render_mode=render_mode, width=width, height=height,
            default_camera_config=default_camera_config, **kwargs,
        )

    # ---- task hooks -----------------------------------------------------------------------
    def _setup_task(self) -> None:
        model = self.model
        self._arm = SevenJointArm(model, self.max_step)
        self._ball = model.body("ball").id
        self._ball_geom = model.geom("ball").id
        joint = model.joint("ball")
        self._ball_qpos, self._ball_dof = joint.qposadr[0], joint.dofadr[0]
        self._hold = model.equality("hold").id
        self._bins = np.array([model.body(f"bin{index}").id for index in range(N_BINS)])
        self._ground = model.geom("ground").id
        self._is_landing_geom = [g == self._ground or int(model.geom_bodyid[g]) in self._bins for g in range(model.ngeom)]
        self._camera = model.camera(self.observation_camera).id
        model.geom_size[model.geom("floor").id, 0:2] = 5.0  # the shared scene's floor is 6 m square: bins stand up to 3.2 m out
        self._motor_gain = 1.0
        self._released = self._landed = self._touched_down = self._touched_bin = False
        self._touchdown = np.zeros(2)

    def reset_model(self) -> None:
        rng = self.np_random
        self._motor_gain = 1.0
        self._released = self._landed = self._touched_down = self._touched_bin = False
        self._touchdown = np.zeros(2)
        noise = self._reset_noise_scale
        self._place_bins(self._draw_bins(rng))
        self._arm.place(self.data, START_POSE + rng.uniform(-noise, noise, size=7), OPEN_AROUND_BALL)
        mujoco.mj_forward(self.model, self.data)
        self.data.qpos[self._ball_qpos:self._ball_qpos + 3] = self._arm.grip_position(self.data)
        self.data.qpos[self._ball_qpos + 3:self._ball_qpos + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[self._ball_dof:self._ball_dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        weld_at_current_pose(self.model, self.data, self._hold)

    def _draw_bins(self, rng: np.random.Generator, target: np.ndarray | None = None) -> np.ndarray:
        """Bin centres (N_BINS, 2): BIN_DISTANCE from the pedestal, within BIN_ANGLE of ahead, BIN_SEPARATION apart.

        Rejection sampling, each bin at most 200 draws (the last is kept if none passes, which the seeds tried never needed).
        """
        centres = [] if target is None else [np.asarray(target, dtype=np.float64)]
        while len(centres) < N_BINS:
            for _ in range(200):
                distance, angle = rng.uniform(*BIN_DISTANCE), rng.uniform(-BIN_ANGLE, BIN_ANGLE)
                point = distance * np.array([math.cos(angle), math.sin(angle)])
                if all(np.hypot(*(point - other)) >= BIN_SEPARATION for other in centres):
                    break
            centres.append(point)
        return np.array(centres)

    def _place_bins(self, centres: np.ndarray) -> None:
        self.model.body_pos[self._bins, 0:2] = centres
        self._bin_centres = centres.copy()

    def _apply_reset_option(self, name: str, value: Any) -> None:
        target = np.asarray(value, dtype=np.float64)
        if target.shape != (2,) or not np.isfinite(target).all() or not 0.5 <= np.hypot(*target) <= 4.0:
            raise ValueError(f"reset option 'target' must be a finite (x, y) in m, 0.5 to 4 m from the pedestal, got {value!r}")
        keep = np.random.default_rng(self.np_random.integers(2**63))  # the distractors' places still come from the seed
        self._place_bins(self._draw_bins(keep, target))
        mujoco.mj_forward(self.model, self.data)

    def _simulate(self, action: np.ndarray) -> None:
        self._arm.shift(self.data, action[:7], self._motor_gain)
        last = self._step_count + 1 >= self._final_step
        release_now = not self._released and (
            (self.release == "step" and self._step_count + 1 == self.release_step) or (self.release == "action" and action[7] > 0))
        self._advance(self.frame_skip)
        if release_now or (last and not self._released):
            self.data.eq_active[self._hold] = 0
            self._arm.set_opening(self.data, OPEN_WIDE)
            self._released = True
        if last and self._released and not self._touched_down:  # the episode's last step: fly the ball until it lands
            self._advance(int(round(FLIGHT_LIMIT / self.model.opt.timestep)))
        if self._touched_down and not self._landed:
            self._settle()
        mujoco.mj_kinematics(self.model, self.data)  # the poses at the step's end (all the task and its images read of the step)

    def _advance(self, substeps: int) -> None:
        """Step the physics `substeps` times; once the ball is released, stop at the substep it first touches down.

        High in the air the ball cannot touch anything it lands on, so the steps until it could
        (by the projectile formula, less a margin) go to MuJoCo in one call; only the last part of
        the descent is checked substep by substep. The physics is the same either way.
        """
        if not self._released:
            mujoco.mj_step(self.model, self.data, nstep=substeps)
            return
        while substeps > 0:
            clear = min(self._substeps_clear(), substeps)
            if clear > 0:
                mujoco.mj_step(self.model, self.data, nstep=clear)
                substeps -= clear
                continue
            mujoco.mj_step(self.model, self.data)
            substeps -= 1
            touched = self._ball_touches_down()
            if touched is not None:
                self._touched_down, self._touched_bin = True, touched != self._ground
                self._touchdown = self.data.qpos[self._ball_qpos:self._ball_qpos + 2].copy()
                return

    def _substeps_clear(self) -> int:
        """Whole substeps the flying ball surely stays above everything it can land on (a bin's rim), 0 when it is low."""
        height = self.data.qpos[self._ball_qpos + 2] - LANDING_CEILING
        if height <= 0.0:
            return 0
        rise = self.data.qvel[self._ball_dof + 2]
        time = (rise + math.sqrt(rise * rise + 2.0 * GRAVITY * height)) / GRAVITY
        return max(int(time / self.model.opt.timestep) - 2, 0)

    def _ball_touches_down(self) -> int | None:
        """The floor or bin geom the ball touches now (None: none): the first in MuJoCo's contact list.

        Called at every substep of the ball's last descent, so a plain loop over the few contacts
        (faster there than array operations).
        """
        ncon = self.data.ncon
        if ncon == 0:
            return None
        ball, landing = self._ball_geom, self._is_landing_geom
        for first, second in self.data.contact.geom[:ncon].tolist():
            if first == ball or second == ball:
                if landing[first]:
                    return first
                if landing[second]:
                    return second
        return None

    def _settle(self) -> None:
        """After the ball touched down: mark it landed, after letting it come to rest if it touched a bin.

        A ball on the floor can no longer get into a bin (the walls stand 0.16 m high, and the
        contacts hardly bounce), so its episode ends at once; one on a bin's rim or floor may
        still fall in or out, so it is stepped, a control step's substeps at a time, until it
        rests (or SETTLE_LIMIT).
        """
        velocity = self.data.qvel[self._ball_dof:self._ball_dof + 3]
        for _ in range(int(round(SETTLE_LIMIT / self.dt)) if self._touched_bin else 0):
            mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
            if velocity @ velocity < SETTLED_SPEED**2:
                break
        self._landed = True

    def _state_obs(self) -> np.ndarray:
        data = self.data
        ball = data.qpos[self._ball_qpos:self._ball_qpos + 3]
        velocity = data.qvel[self._ball_dof:self._ball_dof + 3]
        return np.concatenate((*self._arm.joint_views(data), ball, velocity, self._bin_centres[0],
                               self._touchdown, (float(self._released), float(self._landed))))

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        landing = next_obs[..., 25] - obs[..., 25]  # 1 on the step the ball lands
        return {
            "dist": -self.reward_dist_weight * landing * safe_norm(next_obs[..., 22:24] - next_obs[..., 20:22]),
            "ctrl": -self.reward_ctrl_weight * (action**2).sum(-1),
        }

    def _task_error(self, state: np.ndarray) -> float:
        """Horizontal distance to the target's centre: of the touchdown point once landed, else of the ball now."""
        offset = (state[22:24] if state[25] else state[14:16]) - state[20:22]
        return math.sqrt(offset @ offset)

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        """The ball has landed and rests in the target bin."""
        if not state[25]:
            return False
        offset = state[14:16] - state[20:22]
        return bool(offset @ offset <= IN_BIN**2 and state[16] < BIN_HEIGHT)

    def _qualitative(self, state: np.ndarray, task_error: float) -> int:
        """3 exactly when the ball rests in the target bin; else 2 within 0.5 m of a touchdown, 1 within 1 m, 0 beyond."""
        if self._success_condition(state, task_error):
            return 3
        return min(2, super()._qualitative(state, task_error))

    def _terminated(self, state: np.ndarray) -> bool:
        return bool(state[25])

    def _task_state(self, state: np.ndarray) -> np.ndarray:
        return np.concatenate((state, self._bin_centres.ravel()))

    def labeled_objects(self) -> list[tuple[int, int, np.ndarray]]:
        """(class, body, centre in the world) of each labeled object: the red bin, the two others, the ball."""
        data = self.data
        bins = [(0 if index == 0 else 1, int(body), data.xpos[body] + (0.0, 0.0, BIN_HEIGHT / 2)) for index, body in enumerate(self._bins)]
        return bins + [(2, int(self._ball), data.xpos[self._ball].copy())]

    @property
    def goal(self) -> np.ndarray:
        """The target (red) bin's centre (x, y) in m: the task error is measured against it."""
        return self._bin_centres[0].copy()

    def _apply_perturbation(self, name: str, value: float) -> None:
        model, nominal = self.model, self._nominal_model
        if name == "motor_gain":
            self._motor_gain = float(value)
        elif name == "ball_mass":
            model.body_mass[self._ball] = nominal["body_mass"][self._ball] * value
            model.body_inertia[self._ball] = nominal["body_inertia"][self._ball] * value
        elif name == "camera_offset":
            roll_camera(model, self._camera, nominal["cam_quat"][self._camera], value)
