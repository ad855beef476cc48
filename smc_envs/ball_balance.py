"""BallBalance: a robot and a simulated human carry a plank with a ball on it (thesis paper D, IROS 2016)."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from smc_envs.base import Limits, SMCMujocoEnv

DEFAULT_CAMERA_CONFIG = {"distance": 2.4, "azimuth": 90.0, "elevation": -12.0, "lookat": np.array([0.5, 0.0, 0.95])}
HUMAN_MODELS = ("passive", "cooperative", "noisy")
PLANK_LENGTH = 1.0
# Human partner parameters (documented in the class docstring).
HUMAN_MAX_SPEED = 0.05  # m/s
HUMAN_RANGE = 0.08  # m, around the rest height
SAFETY_COUNT_TOLERANCE = 1e-6  # a safety-layer change below this fraction of max_speed is rounding, not an intervention
COOPERATIVE_GAINS = (0.15, 0.15)  # m per m of ball error, m per m/s of ball velocity


class BallBalanceEnv(SMCMujocoEnv):
    """
    ## Description
    A robot and a human partner carry a 1 m plank between them; a ball rolls in a groove
    along it. The robot holds the left end in its gripper and moves it up and down; the human
    holds the right end. The human's intention is a set-point on the plank where the ball
    should rest; it changes during the episode and is observed. The task reproduces the
    human-robot collaboration experiment of the thesis's paper D (IROS 2016): the robot
    learns, from its own data, how its motion and its partner's move the ball.

    The ball rolls without slipping (modelled by its slide joint's armature, 2/5 of its mass,
    so it accelerates at 5/7 g sin(angle)); the human's hand is a vertical spring-damper on
    the plank's far end (500 N/m, 25 N s/m) that yields horizontally; a force sensor at the
    robot's wrist reads the load the gripper carries. The green post on the plank marks the
    set-point; it moves when the set-point changes.

    Human partner models (`human=`):
    - `"passive"`: holds its end at rest height with tremor, an AR(1) process
      `e <- 0.9 e + tremor_std * N(0, 1)` (`tremor_std` 2 mm).
    - `"cooperative"`: moves its end to bring the ball to the set-point, from what it saw
      `reaction_delay` steps ago (3, i.e. 0.3 s): desired height offset
      `0.15 * (ball - setpoint) + 0.15 * ball_velocity`, plus tremor.
    - `"noisy"`: random intent: every 20 steps on average it picks a new random height offset
      in +-8 cm, and it changes the set-point twice as often; plus tremor.
    Every human moves its end at most 0.05 m/s and at most 8 cm from rest height.

    ## Action Space
    `Box(-1, 1, (1,), float32)`: the robot end's requested vertical velocity, in units of
    `max_speed` (0.25 m/s). Actions outside [-1, 1] are clipped. A safety layer then limits
    the executed velocity command: acceleration at most `max_accel` (1 m/s^2), speed at most
    `max_speed`, height within +-0.3 m of rest, and the plank's angle within `max_angle`
    (0.2 rad) with room to brake. Each step on which the layer changed the request is
    counted in `info` (`safety_accel`, `safety_angle`, `safety_height`, total
    `safety_interventions` for the episode); the executed commands never exceed the limits.

    | Num | Action | Min | Max | Name (in XML) | Joint | Type (Unit) |
    |-----|--------|-----|-----|---------------|-------|-------------|
    | 0 | vertical velocity of the robot's end | -1 | 1 | robot_lift | slide | velocity (m/s) / 0.25 |

    ## Observation Space
    `obs_mode="state"` (default): `Box(-inf, inf, (9,), float64)`.
    `obs_mode="pixels"`: the `observer` camera image, `Box(0, 255, (height, width, 3), uint8)`.
    `obs_mode="dict"`: both, under `"state"` and `"pixels"`.

    ![The 64x64 pixel observation at the start of an episode, shown 4x](../images/ball_balance_observation.png)

    The pixel observation (64x64 by default, above at 4x) frames the plank from above its front
    edge so that what the task is about reads at that size: the ball is drawn there at 9 cm
    (its 5 cm physical size plus a marker in geom group 3, which only pixel observations
    show) and the set-point is the green post on the plank.

    | Num | Observation | Unit |
    |-----|-------------|------|
    | 0 | ball position along the plank (0 = centre, + toward the human) | m |
    | 1 | ball velocity along the plank | m/s |
    | 2 | plank angle (+ = human end lower) | rad |
    | 3 | plank angular velocity | rad/s |
    | 4 | robot end height, relative to rest | m |
    | 5 | human end height, relative to rest | m |
    | 6 | vertical force the robot's wrist carries | N |
    | 7 | set-point of the ball | m |
    | 8 | executed velocity command of the robot end | m/s |

    ## Rewards
    With `reward_mode="dense"` (default), on the state after the step and the clipped action:

    `reward = w_alive * [ball on plank] - w_dist * |ball - setpoint| - w_ctrl * a^2`

    with `w_alive = reward_alive_weight` (1.0), `w_dist = reward_dist_weight` (2.0),
    `w_ctrl = reward_ctrl_weight` (0.01); `info` has them as `reward_alive`, `reward_dist`,
    `reward_ctrl`. `reward_mode="terminal"` gives `-task_error` on the last step,
    `"qualitative"` the category. The last step is the episode's length however it is set:
    `gymnasium.make(..., max_episode_steps=N)` (the task learns `N` from its `TimeLimit` at
    every reset), `episode_steps=N`, or the registered 300 steps.

    `env.unwrapped.observation_structure` gives, as in Gymnasium's v5 MuJoCo envs, the number of
    elements of each part (1 each, in the order of the table); `observation_slices` where they lie.

    `task_error` is `|ball - setpoint|` in metres. `qualitative_reward` is 3 (excellent) at most
    0.05 m, 2 (good) at most 0.1 m, 1 (fair) at most 0.2 m, else 0. `is_success` is true
    once the ball has stayed within 0.05 m of the set-point for 10 steps (1 s).

    ## Starting State
    The ball at rest at a position uniform in `[-reset_noise_scale, reset_noise_scale]` (0.2 m)
    of the plank's centre; the robot's and the human's ends at rest in static equilibrium: the
    robot's servo and the human's hand, springs around rest height (1 m), already carry the
    plank and the ball, so the ends start about 1 cm below rest height and the wrist force
    reads the load from the first observation. With `reset_noise_scale=0` the physical start
    is the same for every seed. The set-point is the task's goal and is drawn whatever the
    noise scale (as Gymnasium's `Reacher-v5` draws its target): uniform in
    +-`setpoint_range` (0.3 m); `options={"setpoint": s}` fixes it (with `reset_noise_scale=0`
    the whole first observation is then the same for every seed). A new set-point comes
    every `setpoint_interval` steps (100; 50 for the noisy human), never on the episode's
    last step. `dt = frame_skip * timestep = 5 * 0.02 s`.

    Perturbations (`reset(options={...})`; a number from the start, or
    `{"value": v, "start_step": k}` from the k-th step on):

    | Option | Effect |
    |--------|--------|
    | `ball_mass` | the ball's mass in kg (nominal 0.1), rolling inertia scaled with it |
    | `rolling_damping` | the ball's rolling damping in N s/m (nominal 0.002) |
    | `human_offset` | the human's end jumps to this height offset (m, within +-0.08) and holds it |

    `options={"setpoint": s, "ball_position": x}` fix the first set-point and the ball's start.

    ## Episode End
    ### Termination
    When the ball leaves the plank (`|ball| > 0.5` m), or the simulation becomes unstable.
    ### Truncation
    After 300 steps (30 s), by the `TimeLimit` wrapper that `gymnasium.make` adds.

    ## Arguments
    ## Version History
    - v0: first version.
    - v0, changed 2026-12-15 (unreleased, so the id stays v0):
      - the set-point is never redrawn on the episode's last step (before, a new one was
        drawn whenever the step count was a multiple of `setpoint_interval`, step 300
        included, so the final reward, `task_error` and `is_success`, and with them the
        bandit's terminal reward, measured a set-point nobody saw);
      - the terminal and qualitative rewards come on the last step however the episode's
        length is set (before, only at `episode_steps`); `episode_steps` defaults to None;
      - `reset_noise_scale` now scales the ball's start position (default 0.2, the same
        +-0.2 m distribution as before) and the ball starts at rest (before: the position
        was drawn regardless and `reset_noise_scale`, default 0, was the ball's velocity
        noise), so `reset_noise_scale=0` gives the same start for every seed; seeded starts
        differ from before (one random draw fewer);
      - the rig starts in static equilibrium (before: level at rest height, in free fall for
        the first instant, the wrist force reading 0 and then jumping to the load);
      - the set-point is drawn (a green post on the plank), the pixel observation's camera
        frames the plank and shows the ball larger;
      - Gymnasium v5 conventions: "Action dimension mismatch" errors, `observation_structure`
        counts elements (slices in `observation_slices`), `render_mode="human"` without a
        display raises at construction.
    - v0, changed 2026-12-17: a safety-layer change smaller than 1e-6 of `max_speed` is not
      counted as an intervention (the float32 rounding of a request at exactly the
      acceleration limit counted before); the executed commands are unchanged.
    - v0, changed 2026-12-17: `render_mode="depth_array"` (and the depth of `"rgbd_tuple"`)
      returns metric depth in metres along the optical axis, not the raw depth buffer; a
      `camera_name` or `camera_id` the model lacks raises a ValueError at construction.
    - v0, changed 2026-12-20: `task_cost_gradient` added (task_cost with its gradients in
      closed form, numpy); rewards, observations and dynamics unchanged.
    """

    obs_modes = ("state", "pixels", "dict")
    perturbations = {
        "ball_mass": "ball mass (kg)",
        "rolling_damping": "ball rolling damping (N s/m)",
        "human_offset": "human end height offset it jumps to and holds (m)",
    }
    perturbation_limits = {"ball_mass": Limits(0.0, low_open=True, unit="kg"), "rolling_damping": Limits(0.0),
                           "human_offset": Limits(-HUMAN_RANGE, HUMAN_RANGE, unit="m")}
    extra_reset_options = {"setpoint": "first set-point (m)", "ball_position": "initial ball position (m)"}
    qualitative_thresholds = (0.05, 0.1, 0.2)
    success_hold_steps = 10
    perturbed_model_fields = ("body_mass", "dof_armature", "dof_damping")
    task_error_unit = "m"
    observation_geom_groups = (3,)  # the enlarged ball marker
    action_dim = 1
    default_episode_steps = 300

    def __init__(
        self,
        xml_file: str = "ball_balance.xml",
        frame_skip: int = 5,
        obs_mode: str = "state",
        reward_mode: str = "dense",
        episode_steps: int | None = None,
        human: str = "passive",
        reward_alive_weight: float = 1.0,
        reward_dist_weight: float = 2.0,
        reward_ctrl_weight: float = 0.01,
        max_speed: float = 0.25,
        max_accel: float = 1.0,
        max_angle: float = 0.2,
        setpoint_range: float = 0.3,
        setpoint_interval: int | None = None,
        reaction_delay: int = 3,
        tremor_std: float = 0.002,
        reset_noise_scale: float = 0.2,
        render_mode: str | None = None,
        width: int | None = None,
        height: int | None = None,
        default_camera_config: dict[str, Any] | None = DEFAULT_CAMERA_CONFIG,
        **kwargs: Any,
    ) -> None:
        """Create the task.

        Args:
            xml_file: MJCF model; a bare name is looked up in `smc_envs/assets/`.
            frame_skip: MuJoCo steps (0.02 s each) per control step.
            obs_mode: `"state"`, `"pixels"` or `"dict"`.
            reward_mode: `"dense"`, `"terminal"` or `"qualitative"`.
            episode_steps: control steps per episode, where the terminal reward comes (None: the
                `max_episode_steps` of the `TimeLimit` from `gymnasium.make`, else 300; an
                explicit value must equal that `max_episode_steps`).
            human: partner model, `"passive"`, `"cooperative"` or `"noisy"`.
            reward_alive_weight: reward per step while the ball is on the plank.
            reward_dist_weight: weight of the ball's distance to the set-point.
            reward_ctrl_weight: weight of the squared normalised action.
            max_speed: largest vertical speed of the robot end (m/s); the action's scale.
            max_accel: largest vertical acceleration of the robot end's command (m/s^2).
            max_angle: largest plank angle the robot may cause (rad).
            setpoint_range: set-points are uniform in +-setpoint_range (m).
            setpoint_interval: steps between set-point changes (None: 100, 50 for the noisy human).
            reaction_delay: steps of delay of the cooperative human's perception.
            tremor_std: standard deviation of the human's tremor innovation (m).
            reset_noise_scale: half-width of the ball's uniform start position around the centre (m, < 0.5; 0: the same start for every seed).
            render_mode: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` or None.
            width: image width (default 64 for pixel observations, else 480).
            height: image height (default 64 for pixel observations, else 480).
            default_camera_config: free-camera settings for `render()`.
        """
        if human not in HUMAN_MODELS:
            raise ValueError(f"human={human!r} is not accepted; accepted values: {HUMAN_MODELS}")
        for name, value in (("max_speed", max_speed), ("max_accel", max_accel), ("max_angle", max_angle), ("setpoint_range", setpoint_range)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if not 0 < max_angle < 0.5:
            raise ValueError(f"max_angle must be in (0, 0.5) rad, got {max_angle!r}")
        if setpoint_range >= PLANK_LENGTH / 2:
            raise ValueError(f"setpoint_range must be < {PLANK_LENGTH / 2} m (half the plank), got {setpoint_range!r}")
        if setpoint_interval is not None and not (isinstance(setpoint_interval, (int, np.integer)) and setpoint_interval >= 1):
            raise ValueError(f"setpoint_interval must be an integer >= 1 or None, got {setpoint_interval!r}")
        if not (isinstance(reaction_delay, (int, np.integer)) and reaction_delay >= 0):
            raise ValueError(f"reaction_delay must be an integer >= 0, got {reaction_delay!r}")
        if not tremor_std >= 0:
            raise ValueError(f"tremor_std must be >= 0, got {tremor_std!r}")
        if not reset_noise_scale < PLANK_LENGTH / 2:
            raise ValueError(f"reset_noise_scale (the ball's start range) must be < {PLANK_LENGTH / 2} m (half the plank), got {reset_noise_scale!r}")
        self.human = human
        self.reward_alive_weight = float(reward_alive_weight)
        self.reward_dist_weight = float(reward_dist_weight)
        self.reward_ctrl_weight = float(reward_ctrl_weight)
        self.max_speed = float(max_speed)
        self.max_accel = float(max_accel)
        self.max_angle = float(max_angle)
        self.setpoint_range = float(setpoint_range)
        self.setpoint_interval = int(setpoint_interval) if setpoint_interval is not None else (50 if human == "noisy" else 100)
        self.reaction_delay = int(reaction_delay)
        self.tremor_std = float(tremor_std)
        self.observation_structure = {
            "ball_position": 1, "ball_velocity": 1, "plank_angle": 1, "plank_angular_velocity": 1,
            "robot_height": 1, "human_height": 1, "wrist_force": 1, "setpoint": 1, "robot_velocity_command": 1,
        }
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
            episode_steps=episode_steps, human=human, reward_alive_weight=reward_alive_weight,
            reward_dist_weight=reward_dist_weight, reward_ctrl_weight=reward_ctrl_weight,
            max_speed=max_speed, max_accel=max_accel, max_angle=max_angle, setpoint_range=setpoint_range,
            setpoint_interval=setpoint_interval, reaction_delay=reaction_delay, tremor_std=tremor_std,
            reset_noise_scale=reset_noise_scale, render_mode=render_mode, width=width, height=height,
            default_camera_config=default_camera_config, **kwargs,
        )

    # ---- task hooks -----------------------------------------------------------------------
    def _setup_task(self) -> None:
        model = self.model
        self._ball_q = model.joint("ball_slide").qposadr[0]
        self._ball_v = model.joint("ball_slide").dofadr[0]
        self._pitch_q = model.joint("plank_pitch").qposadr[0]
        self._pitch_v = model.joint("plank_pitch").dofadr[0]
        self._robot_q = model.joint("robot_lift").qposadr[0]
        self._robot_v = model.joint("robot_lift").dofadr[0]
        self._robot_act = model.actuator("robot_lift").id
        self._robot_actadr = model.actuator_actadr[self._robot_act]
        self._human_act = model.actuator("human_lift").id
        self._ball_body = model.body("ball").id
        self._setpoint_site = model.site("setpoint_marker").id
        self._wrist_site = model.site("wrist").id
        sensor = model.sensor("wrist_force")
        self._force_adr = slice(sensor.adr[0], sensor.adr[0] + 3)
        self._height_limit = float(model.actuator_actrange[self._robot_act, 1])
        self._control_dt = self.dt  # cached: the property reads the model on every call
        # The braking bound's constants (see _safe_velocity): -1.5 dt and (1.5 dt)^2.
        self._brake_offset, self._brake_square = -1.5 * self._control_dt, 2.25 * self._control_dt**2
        self._human_step_size = HUMAN_MAX_SPEED * self._control_dt  # the most the human's target moves per step
        # Views of mjData's buffers (they live as long as self.data): one attribute access per step each.
        data = self.data
        self._qpos, self._qvel, self._act, self._ctrl = data.qpos, data.qvel, data.act, data.ctrl
        # The wrist site frame's axes' world z components, and the force sensor's 3 readings.
        self._wrist_vertical = data.site_xmat[self._wrist_site, 6:9]
        self._wrist_sensor = data.sensordata[self._force_adr]
        self._actuator_force, self._actuator_length = data.actuator_force, data.actuator_length
        # The height difference between the ends at which the plank reaches max_angle.
        self._max_height_gap = PLANK_LENGTH * np.sin(self.max_angle)
        self._set_setpoint(0.0)
        self._velocity_command = 0.0
        self._human_target = 0.0
        self._human_intent = 0.0
        self._tremor = 0.0
        self._human_hold: float | None = None
        self._seen: deque[tuple[float, float]] = deque(maxlen=self.reaction_delay + 1)
        self._safety = {"safety_accel": 0, "safety_angle": 0, "safety_height": 0}
        # The nominal statics (ball at the centre): the start of every reset's equilibrium solve.
        self._statics_jacobian = None
        self._rest_configuration = (0.0, 0.0)
        mujoco.mj_resetData(model, data)
        self._settle()
        self._rest_configuration = (float(data.qpos[self._robot_q]), float(data.qpos[self._pitch_q]))
        mujoco.mj_resetData(model, data)

    def reset_model(self) -> None:
        rng = self.np_random
        noise = self._reset_noise_scale
        # mj_resetData has set qpos0 and zero velocities: the ball at rest at the centre, the rig at rest height.
        self.data.qpos[self._ball_q] += rng.uniform(-noise, noise)
        self._set_setpoint(rng.uniform(-self.setpoint_range, self.setpoint_range))
        self._velocity_command = 0.0
        self._human_target = 0.0
        self._human_intent = 0.0
        self._tremor = 0.0
        self._human_hold = None
        self._seen = deque(maxlen=self.reaction_delay + 1)
        self._safety = {key: 0 for key in self._safety}
        self.data.ctrl[:] = 0.0

    def _apply_reset_option(self, name: str, value: Any) -> None:
        if not (isinstance(value, (int, float, np.integer, np.floating)) and np.isfinite(value)):
            raise ValueError(f"reset option {name!r} needs a finite number, got {value!r}")
        if name == "setpoint":
            if abs(value) > self.setpoint_range:
                raise ValueError(f"reset option 'setpoint' must be within +-{self.setpoint_range} m, got {value!r}")
            self._set_setpoint(float(value))
        else:
            if abs(value) >= PLANK_LENGTH / 2:
                raise ValueError(f"reset option 'ball_position' must be within +-{PLANK_LENGTH / 2} m, got {value!r}")
            self.data.qpos[self._ball_q] = float(value)

    def _finish_reset(self) -> None:
        self._settle()

    def _settle(self) -> None:
        """Put the rig in static equilibrium: the robot's servo and the human's hand already carry the load.

        Both actuators are springs around their targets (rest height), so they carry the plank
        only once it has sagged a little (about 1 cm). Starting level at rest height instead would
        start in free fall: the wrist force would read 0 and jump to the load on the first step.
        Solves for the robot's height and the plank's angle (the ball stays where it was put, at
        rest) until both accelerate by less than 1e-9 m/s^2 (rad/s^2): the chord method (Newton's
        with a fixed Jacobian of the accelerations) from the nominal equilibrium, with the
        nominal Jacobian, taken again where a step does not shrink the residual 100-fold (a
        heavy ball). Deterministic: the result depends on the model and the ball only.
        """
        model, data = self.model, self.data
        qpos, qacc = data.qpos, data.qacc
        robot_q, pitch_q, robot_v, pitch_v = self._robot_q, self._pitch_q, self._robot_v, self._pitch_v
        qpos[robot_q], qpos[pitch_q] = self._rest_configuration
        mujoco.mj_forward(model, data)
        residual = (qacc[robot_v], qacc[pitch_v])
        jacobian = self._statics_jacobian
        for _ in range(30):
            size = max(abs(residual[0]), abs(residual[1]))
            if size < 1e-9:
                return
            if jacobian is None:
                jacobian = self._statics_jacobian_here(residual)
                if self._statics_jacobian is None:
                    self._statics_jacobian = jacobian  # the nominal one, from _setup_task
            (a, b), (c, d) = jacobian
            determinant = a * d - b * c
            qpos[robot_q] -= (d * residual[0] - b * residual[1]) / determinant
            qpos[pitch_q] -= (a * residual[1] - c * residual[0]) / determinant
            mujoco.mj_forward(model, data)
            residual = (qacc[robot_v], qacc[pitch_v])
            if max(abs(residual[0]), abs(residual[1])) > 0.01 * size:
                jacobian = None  # too slow with this Jacobian: take it here

    def _statics_jacobian_here(self, residual: tuple[float, float]) -> tuple[tuple[float, float], tuple[float, float]]:
        """d(robot, pitch accelerations) / d(robot height, plank angle) by forward differences (mj_forward'ed state)."""
        qpos, qacc, step = self.data.qpos, self.data.qacc, 1e-6
        columns = []
        for coordinate in (self._robot_q, self._pitch_q):
            qpos[coordinate] += step
            mujoco.mj_forward(self.model, self.data)
            columns.append(((qacc[self._robot_v] - residual[0]) / step, (qacc[self._pitch_v] - residual[1]) / step))
            qpos[coordinate] -= step
        (a, c), (b, d) = columns
        return (a, b), (c, d)

    def _apply_perturbation(self, name: str, value: float) -> None:
        if name == "ball_mass":
            self.model.body_mass[self._ball_body] = value
            self.model.dof_armature[self._ball_v] = 0.4 * value
        elif name == "rolling_damping":
            self.model.dof_damping[self._ball_v] = value
        elif name == "human_offset":
            self._human_hold = float(value)

    # ---- the partner and the safety layer ---------------------------------------------------
    def _human_step(self) -> None:
        """Advance the human model one control step and set its servo target."""
        rng = self.np_random
        self._tremor = 0.9 * self._tremor + self.tremor_std * rng.standard_normal()
        if self.human == "cooperative":  # what it saw: a deque of reaction_delay + 1
            ball, ball_velocity = float(self._qpos[self._ball_q]), float(self._qvel[self._ball_v])
            self._seen.append((ball - self._setpoint, ball_velocity))
        if self._human_hold is not None:
            desired = self._human_hold
        elif self.human == "cooperative":
            error, velocity = self._seen[0]
            desired = COOPERATIVE_GAINS[0] * error + COOPERATIVE_GAINS[1] * velocity
        elif self.human == "noisy":
            if rng.random() < 1.0 / 20.0:
                self._human_intent = rng.uniform(-HUMAN_RANGE, HUMAN_RANGE)
            desired = self._human_intent
        else:
            desired = 0.0
        desired = min(max(desired + self._tremor, -HUMAN_RANGE), HUMAN_RANGE)
        step = self._human_step_size
        self._human_target += min(max(desired - self._human_target, -step), step)
        self._ctrl[self._human_act] = self._human_target

    def _safe_velocity(self, requested: float) -> float:
        """Limit the requested velocity: acceleration and speed, then height and angle with braking room.

        The bound keeps an invariant: if the command could stop inside the allowed band before
        this step, braking at `max_accel` still stops it inside after, even while the human's
        end moves toward it at the human's top speed. So the limits hold together.
        """
        dt, accel = self._control_dt, self.max_accel
        previous = self._velocity_command
        low = max(previous - accel * dt, -self.max_speed)
        high = min(previous + accel * dt, self.max_speed)
        velocity = min(max(requested, low), high)
        tolerance = SAFETY_COUNT_TOLERANCE * self.max_speed  # float32 actions at a limit round across it
        if abs(velocity - requested) > tolerance:
            self._safety["safety_accel"] += 1

        target = float(self._act[self._robot_actadr])
        human, gap, limit = self._human_target, self._max_height_gap, self._height_limit
        # The largest speed that can run one control step and then brake within `room` at max_accel,
        # for the room up and down to the angle limits and to the height limits.
        offset, square = self._brake_offset, self._brake_square
        rooms = (human + gap - target, target - (human - gap), limit - target, target + limit)
        angle_up, angle_down, height_up, height_down = [
            accel * (offset + math.sqrt(square + 2.0 * room / accel)) if room > 0.0 else 0.0 for room in rooms
        ]
        angle_up, angle_down = angle_up - HUMAN_MAX_SPEED, angle_down - HUMAN_MAX_SPEED
        bounded = min(max(velocity, -min(angle_down, height_down)), min(angle_up, height_up))
        if abs(bounded - velocity) > tolerance:
            near_height = min(height_up, height_down) < min(angle_up, angle_down)
            self._safety["safety_height" if near_height else "safety_angle"] += 1
        return bounded

    def _simulate(self, action: np.ndarray) -> None:
        self._human_step()
        velocity = self._safe_velocity(float(action[0]) * self.max_speed)
        self._velocity_command = velocity
        self._ctrl[self._robot_act] = velocity  # the servo integrates m/s into its target
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)  # the controls are set in data.ctrl already

    def _after_simulation(self) -> None:
        # A new set-point every setpoint_interval steps, never on the episode's last step: the
        # last reward, task_error and is_success measure the set-point the robot was working to.
        if self._step_count % self.setpoint_interval == 0 and self._step_count != self._final_step:
            self._set_setpoint(self.np_random.uniform(-self.setpoint_range, self.setpoint_range))

    def _set_setpoint(self, setpoint: float) -> None:
        """Change the set-point and move its marker on the plank (plank frame: x = 0.5 m + set-point)."""
        self._setpoint = setpoint
        self.model.site_pos[self._setpoint_site, 0] = PLANK_LENGTH / 2 + setpoint

    # ---- observations and rewards --------------------------------------------------------------
    def _wrist_force(self) -> float:
        """Vertical force (N) the robot's gripper exerts on the plank.

        MuJoCo's force sensor gives the force the parent must supply to the plank subtree
        from the subtree's motion and external forces; the human's hand acts through an
        actuator (a generalised force), which the sensor does not see, so it is subtracted.
        """
        supported = self._wrist_vertical @ self._wrist_sensor
        return float(supported - self._actuator_force[self._human_act])

    def _state_obs(self) -> np.ndarray:
        qpos, qvel = self._qpos, self._qvel
        return np.array([
            qpos[self._ball_q], qvel[self._ball_v], qpos[self._pitch_q], qvel[self._pitch_v],
            qpos[self._robot_q], self._actuator_length[self._human_act], self._wrist_force(), self._setpoint, self._velocity_command,
        ])

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        if next_obs.ndim == 1:  # one transition (step): plain indexing gives scalars, not 0-d arrays (faster)
            ball, setpoint, push = next_obs[0], next_obs[7], action[0]
        else:
            ball, setpoint, push = next_obs[..., 0], next_obs[..., 7], action[..., 0]
        return {
            "alive": self.reward_alive_weight * (abs(ball) <= PLANK_LENGTH / 2),
            "dist": -self.reward_dist_weight * abs(ball - setpoint),
            "ctrl": -self.reward_ctrl_weight * push**2,  # the one action element: no reduction
        }

    def task_cost_gradient(self, obs: Any, action: Any, next_obs: Any) -> tuple[np.ndarray, ...]:
        """`task_cost` in numpy with its gradients with respect to obs, action and next_obs, in closed form
        (the model-based contract's fast path for planners; see ArmDynamics). The alive term is a
        step function: its gradient is zero, as autograd's is."""
        obs, action, next_obs = (np.asarray(x, dtype=np.float64) for x in (obs, action, next_obs))
        clipped = action.clip(-1.0, 1.0)
        cost = -sum(self.dense_reward_terms(obs, clipped, next_obs).values())
        toward = self.reward_dist_weight * np.sign(next_obs[..., 0] - next_obs[..., 7])
        d_next_obs = np.zeros_like(next_obs)
        d_next_obs[..., 0], d_next_obs[..., 7] = toward, -toward
        d_action = 2.0 * self.reward_ctrl_weight * clipped * (np.abs(action) <= 1.0)
        return cost, np.zeros_like(obs), d_action, d_next_obs

    def _task_error(self, state: np.ndarray) -> float:
        return abs(state[0] - state[7])

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        return task_error <= 0.05

    def _terminated(self, state: np.ndarray) -> bool:
        return abs(state[0]) > PLANK_LENGTH / 2

    def _task_state(self, state: np.ndarray) -> np.ndarray:
        task_state = state.copy()
        task_state[6] = self._human_target  # the partner's intent replaces the wrist force
        return task_state

    def _extra_info(self, state: np.ndarray) -> dict[str, Any]:
        return {
            "plank_angle": float(state[2]),
            "wrist_force": float(state[6]),
            "robot_velocity_command": self._velocity_command,
            "human_target": self._human_target,
            **self._safety,
            "safety_interventions": sum(self._safety.values()),
        }

    @property
    def goal(self) -> np.ndarray:
        return np.array([self._setpoint])
