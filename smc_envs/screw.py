"""Screw: a 7-joint arm turns a bottle's screw cap down its thread until it is seated (thesis paper F)."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from smc_envs.arm7 import SevenJointArm
from smc_envs.base import CAMERA_ROLL, POSITIVE, SMCMujocoEnv, safe_norm
from smc_envs.vision import roll_camera

DEFAULT_CAMERA_CONFIG = {"distance": 1.6, "azimuth": 135.0, "elevation": -25.0, "lookat": np.array([0.5, 0.0, 0.85])}
START_POSE = np.array([0.0, -1.2, 0.0, 2.1, 0.0, 0.7, 0.0])  # rad: the hand above the table, pointing down
TABLE_TOP = 0.7  # m
PITCH = 0.004  # m the cap goes down per turn (assets/screw.xml's "thread" equality)
SEAT_TURN = 1.5  # turns: the hinge's upper limit, where the cap is seated
TURNS_NEEDED = (0.5, 1.0)  # turns from the start to the seat, drawn at every reset
SEATED = 0.02  # turns: the cap counts as seated this close to the seat (7 degrees)
BOTTLE_AREA = ((0.45, 0.65), (-0.25, 0.25))  # m: where the bottle may stand (x, y)
CAP_HALF_HEIGHT = 0.013  # m: the grip point at the centre of the cap's top face holds the cap between the fingers' middles
GRASP_LIFT = np.array([0.0, 0.0, CAP_HALF_HEIGHT])  # the grasp point from the cap's centre (m)
GRASP_DISTANCE = 0.015  # m: the fingers close when the grip point comes this near the grasp point
ALIGN_ANGLE, ALIGN_OFFSET = 0.2, 0.015  # rad, m: the thread engages within these of the cap's axis
NEAR, CLOSE = 0.08, 0.03  # m: the qualitative reward's "fair" and "good": the grip point came this near the grasp point
OPEN, CLOSED = 0.045, 0.0  # m per finger


class ScrewEnv(SMCMujocoEnv):
    """
    ## Description
    The PR2-like 7-joint arm of the manipulation tasks (`smc_envs/assets/arm7.xml`) stands
    beside a table, its shoulder 0.35 m above the top. A bottle stands on the table at a random
    place; its cap sits loose on the thread, half a turn to one turn from seated. The arm must
    bring its gripper over the cap pointing straight down, close on it and turn it clockwise
    until it is seated. The task reproduces the cap-screwing experiment of the thesis's paper F.

    The cap is held by a thread, as a real one: a hinge and a slide coupled by a joint equality,
    so that every turn drives it 4 mm down, and the hinge stops at the seat. The thread engages
    only when the gripper is aligned with the cap: its pointing axis within 0.2 rad (11 degrees)
    of the cap's axis and its grip point within 15 mm of it (the cap's radius is 26 mm).
    Otherwise a second equality locks the hinge (cross-threading), so the fingers slip around a
    cap that does not turn. Alignment is checked at every control step. The cap is turned by
    the fingers' friction alone; they close by themselves (a grasp reflex) the first time the
    grip point comes within 1.5 cm of the grasp point, the centre of the cap's top face, and
    stay closed for the rest of the episode.

    A scripted expert, `smc_envs.experts.ScrewExpert`, fastens the cap from the true task state
    (`info["task_state"]`), its approach and turning speed drawn at random: the data a
    trajectory model is trained on. `benchmarks/experts.py` measures its success.

    ## Action Space
    `Box(-1, 1, (7,), float32)`: joint position increments, in units of `max_step` (0.4 rad) a
    step (8 rad/s at 20 Hz), for shoulder pan, shoulder lift, upper-arm roll, elbow flex,
    forearm roll, wrist flex and wrist roll, in that order; stiff position servos follow the
    commanded angles, clipped to the joint ranges (the table of `SMC/Throw-v0`; the wrist roll
    spans two turns each way, so one grasp can turn the cap a whole turn and more). For
    `SMC/ScrewBandit-v0` the action is the whole `(40, 7)` trajectory.

    ## Observation Space
    `obs_mode="pixels"` (default): the `observer` camera's image of the table (in front of the
    robot, to its right), `Box(0, 255, (height, width, 3), uint8)`, 64x64 by default.
    `obs_mode="state"`: `Box(-inf, inf, (24,), float64)`, below. `obs_mode="dict"`: both.

    | Num | State observation | Unit |
    |-----|-------------------|------|
    | 0-6 | arm joint angles | rad |
    | 7-13 | arm joint velocities | rad/s |
    | 14-16 | grasp point: the centre of the cap's top face (world) | m |
    | 17-19 | grip point, between the fingertips (world) | m |
    | 20 | turns made since the episode's start (clockwise positive) | turns |
    | 21 | turns left to the seat | turns |
    | 22 | engaged: 1 while the gripper is aligned with the cap (the thread turns) | |
    | 23 | grasped: 1 once the fingers have closed | |

    `env.unwrapped.observation_structure` is
    `{"arm_qpos": 7, "arm_qvel": 7, "grasp_point": 3, "grip_pos": 3, "turns_done": 1, "turns_left": 1, "engaged": 1, "grasped": 1}`.
    `info["task_state"]` adds the bottle's
    base position (x, y, z) and the turns needed at the start.

    ## Rewards
    `task_error` is the turns left to the seat. With `reward_mode="dense"` (default):

    `reward = -w_dist * ||grip - grasp point|| + w_turn * turns made this step - w_ctrl * ||action||^2`

    with `w_dist = reward_dist_weight` (1.0), `w_turn = reward_turn_weight` (5.0) and `w_ctrl =
    reward_ctrl_weight` (0.001).
    `reward_mode="terminal"` gives, on the last step, the fraction of the needed turns made plus
    1 if the cap is seated (0 to 2); `reward_mode="qualitative"` gives the category on the last
    step: 3 (excellent) exactly when the cap is seated (at most 0.02 turns left), 2 (good) when
    the fingers closed on the cap, or the grip point came within 3 cm of the grasp point, but
    the cap is not seated, 1 (fair) when the grip point came within 8 cm of the grasp point
    during the episode, 0 (bad) when it never came that near. The steps below "excellent" grade
    the approach, so that a learner whose first attempts never touch the cap still gets a signal.
    `is_success` is true exactly when the cap is seated.

    ## Starting State
    The arm starts at rest with its hand above the table pointing down (`START_POSE`), each
    joint uniform in +-`reset_noise_scale` (0.01 rad) around it, the fingers open. The bottle
    stands at a uniform place 0.45 to 0.65 m ahead and up to 0.25 m to either side; the cap is
    uniform 0.5 to 1 turn from seated (redrawn whatever the noise scale).
    `options={"bottle": [x, y]}` (m) places the bottle instead, `options={"turns": t}` sets the
    turns needed (0.05 to 1.5). `dt = frame_skip * timestep = 25 * 0.002 s`.

    Perturbations (`reset(options={...})`; each a number, in effect from the start, or
    `{"value": v, "start_step": k}`, in effect from the k-th step on):

    | Option | Effect |
    |--------|--------|
    | `motor_gain` | multiply every joint increment by this factor (a weak motor < 1) |
    | `cap_friction` | multiply the thread's friction and damping by this factor (a stiff cap > 1) |
    | `camera_offset` | roll the observer camera by this many degrees about its optical axis |

    ## Episode End
    ### Termination
    When the cap is seated, or if the simulation becomes unstable (`info["sim_unstable"]`).
    ### Truncation
    After 40 steps (2 s), by the `TimeLimit` wrapper that `gymnasium.make` adds.

    ## Arguments
    ## Version History
    - v0: first version.
    - v0, changed 2026-12-20 (unreleased, so the id stays v0): the thread engages within 15 mm
      of the cap's axis (was 6 mm: a trajectory decoded by a VAE trained on the expert's
      trajectories came 6 to 12 mm off the axis, so 55% of the expert's own trajectories failed
      after encoding and decoding); the qualitative categories below "excellent" grade the
      approach (grasped; within 5 cm) instead of the turns left (a quarter turn; half a turn).
    - v0, changed 2026-12-20 (unreleased): "good" also when the grip point came within 3 cm of
      the grasp point, "fair" within 8 cm (was: good only grasped, fair within 5 cm). Latents
      drawn from the VAE prior: 17% fair or better (was 9%); on a development run of EM guided
      RL (seed 0, its reward model of that day), 300 trials seated the cap in 14% of the
      development screws (was 8%).
    """

    obs_modes = ("pixels", "state", "dict")
    default_episode_steps = 40
    success_hold_steps = 1
    perturbations = {
        "motor_gain": "factor on every joint increment",
        "cap_friction": "factor on the thread's friction and damping",
        "camera_offset": "roll (degrees) of the observer camera about its optical axis",
    }
    perturbation_limits = {"motor_gain": POSITIVE, "cap_friction": POSITIVE, "camera_offset": CAMERA_ROLL}
    extra_reset_options = {"bottle": "the bottle's place (x, y) in m, instead of a random one",
                           "turns": "the turns from the start to the seat (0.05 to 1.5), instead of a random number"}
    perturbed_model_fields = ("dof_frictionloss", "dof_damping", "cam_quat")
    observation_camera = "observer"
    task_error_unit = "turns"
    label_classes = ("cap", "bottle")  # labeled images (smc_envs.datasets)
    object_state_parts = ("grasp_point", "turns_left")

    def __init__(
        self,
        xml_file: str = "screw.xml",
        frame_skip: int = 25,
        obs_mode: str = "pixels",
        reward_mode: str = "dense",
        episode_steps: int | None = None,
        max_step: float = 0.4,
        reward_dist_weight: float = 1.0,
        reward_turn_weight: float = 5.0,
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
                `max_episode_steps` of the `TimeLimit` from `gymnasium.make`, else 40; an explicit value must
                equal that `max_episode_steps`).
            max_step: the largest joint increment per step, rad (action 1).
            reward_dist_weight: weight of the grip point's distance to the cap's grasp point (m).
            reward_turn_weight: weight of the turns made.
            reward_ctrl_weight: weight of the squared action.
            reset_noise_scale: half-width (rad) of the uniform noise on the initial joint angles.
            render_mode: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` or None.
            width: width of the camera image and of `render()` (64 by default with pixel observations, else 480).
            height: height of the camera image and of `render()`.
            default_camera_config: free-camera settings for `render()`.
        """
        if not 0 < max_step <= 1.0:
            raise ValueError(f"max_step must be in (0, 1] rad, got {max_step!r}")
        if not 0 <= reset_noise_scale <= 0.2:
            raise ValueError(f"reset_noise_scale must be in [0, 0.2] rad, got {reset_noise_scale!r}")
        self.max_step = float(max_step)
        self.reward_dist_weight = float(reward_dist_weight)
        self.reward_turn_weight = float(reward_turn_weight)
        self.reward_ctrl_weight = float(reward_ctrl_weight)
        self.action_dim = 7
        self.observation_structure = {"arm_qpos": 7, "arm_qvel": 7, "grasp_point": 3, "grip_pos": 3, "turns_done": 1, "turns_left": 1,
                                      "engaged": 1, "grasped": 1}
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
            episode_steps=episode_steps, max_step=max_step, reward_dist_weight=reward_dist_weight,
            reward_turn_weight=reward_turn_weight, reward_ctrl_weight=reward_ctrl_weight,
            reset_noise_scale=reset_noise_scale, render_mode=render_mode, width=width, height=height,
            default_camera_config=default_camera_config, **kwargs,
        )

    # ---- task hooks -----------------------------------------------------------------------
    def _setup_task(self) -> None:
        model = self.model
        self._arm = SevenJointArm(model, self.max_step)
        self._bottle = model.body("bottle").id
        self._cap = model.body("cap").id
        turn, slide = model.joint("cap_turn"), model.joint("cap_slide")
        self._turn_qpos, self._turn_dof = turn.qposadr[0], turn.dofadr[0]
        self._slide_qpos, self._slide_dof = slide.qposadr[0], slide.dofadr[0]
        self._lock = model.equality("lock").id
        self._camera = model.camera(self.observation_camera).id
        self._motor_gain = 1.0
        self._turn_start = 0.0
        self._turns_needed = 1.0
        self._engaged = self._grasped = False
        self._closest = math.inf  # the grip point's closest approach to the grasp point this episode (m)

    def reset_model(self) -> None:
        rng = self.np_random
        self._motor_gain = 1.0
        self._engaged = self._grasped = False
        noise = self._reset_noise_scale
        (x_low, x_high), (y_low, y_high) = BOTTLE_AREA
        self._place_bottle(np.array([rng.uniform(x_low, x_high), rng.uniform(y_low, y_high)]))
        self._set_turns(rng.uniform(*TURNS_NEEDED))
        self._arm.place(self.data, START_POSE + rng.uniform(-noise, noise, size=7), OPEN)
        self._closest = math.inf

    def _place_bottle(self, xy: np.ndarray) -> None:
        self.model.body_pos[self._bottle] = (xy[0], xy[1], TABLE_TOP)

    def _set_turns(self, turns: float) -> None:
        """Put the cap `turns` from the seat, on the thread, at rest, with the thread locked."""
        angle = 2 * math.pi * (SEAT_TURN - turns)
        self.data.qpos[self._turn_qpos] = angle
        self.data.qpos[self._slide_qpos] = -PITCH * angle / (2 * math.pi)
        self.data.qvel[[self._turn_dof, self._slide_dof]] = 0.0
        self.model.eq_data[self._lock, 0] = angle
        self.data.eq_active[self._lock] = 1
        self._turn_start, self._turns_needed = angle, float(turns)

    def _apply_reset_option(self, name: str, value: Any) -> None:
        if name == "bottle":
            place = np.asarray(value, dtype=np.float64)
            if place.shape != (2,) or not np.isfinite(place).all() or not (0.3 <= place[0] <= 0.85 and abs(place[1]) <= 0.4):
                raise ValueError(f"reset option 'bottle' must be a finite (x, y) in m on the table (x 0.3 to 0.85, |y| <= 0.4), "
                                 f"got {value!r}")
            self._place_bottle(place)
        else:
            if not (isinstance(value, (int, float, np.integer, np.floating)) and 0.05 <= value <= SEAT_TURN):
                raise ValueError(f"reset option 'turns' must be a number from 0.05 to {SEAT_TURN}, got {value!r}")
            self._set_turns(float(value))
        mujoco.mj_forward(self.model, self.data)

    def _grasp_point(self) -> np.ndarray:
        """The centre of the cap's top face (world, m): where the grip point holds the cap."""
        return self.data.xpos[self._cap] + GRASP_LIFT

    def _grip_offset(self) -> np.ndarray:
        """The grip point minus the grasp point (world, m): the grasp reflex and the closest approach both read it."""
        return self._arm.grip_position(self.data) - self._grasp_point()

    def _aligned(self) -> bool:
        """Whether the gripper points along the cap's axis (within ALIGN_ANGLE) with its grip point on it (within ALIGN_OFFSET)."""
        pointing_down = -self.data.xmat[self._arm.hand_body][6]  # minus the z component of the hand's x axis
        offset = self.data.site_xpos[self._arm.grip_site][:2] - self.data.xpos[self._cap][:2]
        return bool(pointing_down >= math.cos(ALIGN_ANGLE) and offset @ offset <= ALIGN_OFFSET**2)

    def _simulate(self, action: np.ndarray) -> None:
        data = self.data
        self._engaged = self._aligned()
        if self._engaged and data.eq_active[self._lock]:
            data.eq_active[self._lock] = 0
        elif not self._engaged and not data.eq_active[self._lock]:
            self.model.eq_data[self._lock, 0] = data.qpos[self._turn_qpos]  # hold the cap where it is
            data.eq_active[self._lock] = 1
        if not self._grasped:
            offset = self._grip_offset()
            if offset @ offset <= GRASP_DISTANCE**2:
                self._grasped = True
                self._arm.set_opening(data, CLOSED)
        self._arm.shift(data, action, self._motor_gain)
        mujoco.mj_step(self.model, data, nstep=self.frame_skip)
        mujoco.mj_kinematics(self.model, data)  # the poses at the step's end (all the task and its images read of the step)
        offset = self._grip_offset()
        self._closest = min(self._closest, math.sqrt(offset @ offset))  # np.linalg.norm's arithmetic, without its checks

    def _state_obs(self) -> np.ndarray:
        data = self.data
        angle = data.qpos[self._turn_qpos]
        turns_done = (angle - self._turn_start) / (2 * math.pi)
        turns_left = max(SEAT_TURN - angle / (2 * math.pi), 0.0)
        return np.concatenate((*self._arm.joint_views(data), self._grasp_point(), data.site_xpos[self._arm.grip_site],
                               (turns_done, turns_left, float(self._engaged), float(self._grasped))))

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        return {
            "dist": -self.reward_dist_weight * safe_norm(next_obs[..., 17:20] - next_obs[..., 14:17]),
            "turn": self.reward_turn_weight * (next_obs[..., 20] - obs[..., 20]),
            "ctrl": -self.reward_ctrl_weight * (action**2).sum(-1),
        }

    def _task_error(self, state: np.ndarray) -> float:
        return float(state[21])

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        return task_error <= SEATED

    def _qualitative(self, state: np.ndarray, task_error: float) -> int:
        """3 seated; 2 grasped, or the grip point came within CLOSE of the grasp point; 1 within NEAR; 0 never."""
        if task_error <= SEATED:
            return 3
        if state[23] or self._closest <= CLOSE:
            return 2
        return int(self._closest <= NEAR)

    def _terminal_reward(self, task_error: float) -> float:
        """The fraction of the needed turns made, plus 1 if the cap is seated."""
        made = min(max((self._turns_needed - task_error) / self._turns_needed, 0.0), 1.0)
        return made + float(task_error <= SEATED)

    def _terminated(self, state: np.ndarray) -> bool:
        return bool(state[21] <= SEATED)

    def _task_state(self, state: np.ndarray) -> np.ndarray:
        return np.concatenate((state, self.model.body_pos[self._bottle], [self._turns_needed]))

    def labeled_objects(self) -> list[tuple[int, int, np.ndarray]]:
        """(class, body, centre in the world) of each labeled object: the cap and the bottle."""
        bottle_centre = self.model.body_pos[self._bottle] + (0.0, 0.0, 0.07)
        return [(0, int(self._cap), self.data.xpos[self._cap].copy()), (1, int(self._bottle), bottle_centre)]

    @property
    def goal(self) -> np.ndarray:
        """The cap's grasp point (world, m): the dense reward's distance term is measured to it."""
        return self._grasp_point()

    def _apply_perturbation(self, name: str, value: float) -> None:
        model, nominal = self.model, self._nominal_model
        if name == "motor_gain":
            self._motor_gain = float(value)
        elif name == "cap_friction":
            model.dof_frictionloss[self._turn_dof] = nominal["dof_frictionloss"][self._turn_dof] * value
            model.dof_damping[self._turn_dof] = nominal["dof_damping"][self._turn_dof] * value
        elif name == "camera_offset":
            roll_camera(model, self._camera, nominal["cam_quat"][self._camera], value)
