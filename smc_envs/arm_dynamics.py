"""ArmDynamics: learning to control a 3-joint arm's dynamics under gravity (thesis paper C, ICRA 2016)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gymnasium.utils import EzPickle

from smc_envs.base import POSITIVE, Limits, SMCMujocoEnv, safe_norm

DEFAULT_CAMERA_CONFIG = {"distance": 2.2, "azimuth": 90.0, "elevation": -5.0, "lookat": np.array([0.0, 0.0, 0.7])}
JOINTS = ("shoulder", "elbow", "wrist")
LINK_LENGTHS = np.array([0.30, 0.25, 0.15])
SHOULDER_POSITION = np.array([0.0, 0.0, 1.0])


def fingertip_position(joint_angles: np.ndarray) -> np.ndarray:
    """Forward kinematics of the planar arm: the fingertip in world coordinates (m)."""
    absolute = np.cumsum(joint_angles)
    offsets = LINK_LENGTHS[:, None] * np.stack((-np.sin(absolute), np.zeros(3), -np.cos(absolute)), axis=1)
    return SHOULDER_POSITION + offsets.sum(axis=0)


class ArmDynamicsEnv(SMCMujocoEnv):
    """
    ## Description
    A planar 3-joint arm (shoulder, elbow, wrist) hangs from a stand and moves in a vertical
    plane under gravity. It is torque-controlled at 20 Hz, and each episode asks it to reach
    and hold a new target joint configuration. The task reproduces the experiment of the
    thesis's paper C (ICRA 2016): a robot learns a forward model of its own arm dynamics from
    its own data and uses it to control the arm, and keeps doing so when the arm changes
    (a payload in the hand, stiffer or looser joints, a weaker motor, a halted joint).
    Task-irrelevant input signals (`distractor_dims`) can be appended to the observation so
    that relevance determination can be shown to discard them.

    Links: upper arm 0.30 m / 0.8 kg, forearm 0.25 m / 0.6 kg, hand 0.15 m / 0.3 kg; joint
    angles are 0 when the arm hangs straight down and limited to +-2.6 rad.

    The picture above shows the arm 0.6 s (12 steps) into an episode under a constant random
    torque, swung up from where every episode starts, hanging straight down. The translucent
    green sphere marks the target: where the fingertip is when the joints are at the target
    angles (a marker without physics; the task error is measured in joint space).

    ## Action Space
    `Box(-1, 1, (3,), float32)`: normalised joint torques. Action `a_i` applies
    `a_i * max_torque_i` with maximum torques of 10, 4 and 1.5 N m (shoulder, elbow, wrist;
    the `gear` of the MJCF motors). Actions outside [-1, 1] are clipped.

    | Num | Action | Min | Max | Name (in XML) | Joint | Type (Unit) |
    |-----|--------|-----|-----|---------------|-------|-------------|
    | 0 | torque at the shoulder | -1 | 1 | shoulder | hinge | torque (N m) / 10 |
    | 1 | torque at the elbow | -1 | 1 | elbow | hinge | torque (N m) / 4 |
    | 2 | torque at the wrist | -1 | 1 | wrist | hinge | torque (N m) / 1.5 |

    ## Observation Space
    `obs_mode="state"` (default): `Box(-inf, inf, (9 + distractor_dims,), float64)`.
    `obs_mode="pixels"`: the `observer` camera image, `Box(0, 255, (height, width, 3), uint8)`.
    `obs_mode="dict"`: both, under the keys `"state"` and `"pixels"`.
    `obs_mode="goal"`: a gymnasium-robotics `GoalEnv`-style `Dict` for goal relabelling
    (SB3's `HerReplayBuffer`): `"observation"` the state without the target (joint angles,
    velocities, distractors: `(6 + distractor_dims,)`), `"achieved_goal"` the joint angles
    `(3,)`, `"desired_goal"` the target joint angles `(3,)`; see Rewards for its reward.

    ![The 64x64 pixel observation at the start of an episode, shown 4x](../images/arm_dynamics_observation.png)

    | Num | Observation | Unit |
    |-----|-------------|------|
    | 0-2 | joint angles (shoulder, elbow, wrist) | rad |
    | 3-5 | joint angular velocities | rad/s |
    | 6-8 | target joint angles | rad |
    | 9.. | distractor signals (`distractor_dims` of them) | - |

    Distractors are independent standard-normal noise each step (`distractor_type="noise"`)
    or slowly drifting mean-reverting random walks (`"drift"`: `x <- 0.98 x + 0.05 eps`).
    `env.unwrapped.observation_structure` gives, as in Gymnasium's v5 MuJoCo envs, the
    number of elements of each part (`{"qpos": 3, "qvel": 3, "target": 3, "distractors": d}`);
    `env.unwrapped.observation_slices` gives where each part lies in the state vector.

    ## Rewards
    With `reward_mode="dense"` (default), on the state after the step and the clipped action:

    `reward = -w_dist * ||q - q_target|| - w_vel * ||dq/dt||^2 - w_ctrl * ||a||^2`

    with `w_dist = reward_dist_weight` (1.0), `w_vel = reward_vel_weight` (0.01) and
    `w_ctrl = reward_ctrl_weight` (0.01); `info` has them as `reward_dist`, `reward_vel`,
    `reward_ctrl`. `reward_mode="terminal"` gives `-task_error` on the last step of the
    episode and 0 before, as `reward_terminal`; `reward_mode="qualitative"` gives the category
    on the last step, as `reward_qualitative`. The last step is the episode's length however
    it is set: `gymnasium.make(..., max_episode_steps=N)` (the task learns `N` from its
    `TimeLimit` at every reset), `episode_steps=N`, or the registered 100 steps.

    With `obs_mode="goal"` the reward is the distance term alone,
    `reward = -w_dist * ||achieved_goal - desired_goal||` (`info["reward_dist"]`), and
    `env.unwrapped.compute_reward(achieved_goal, desired_goal, info)` computes it, vectorised
    over batches of goals, from the goals only (SB3's `HerReplayBuffer` passes empty infos
    unless `copy_info_dict=True`): so a relabelled goal gets exactly the reward the step
    would have had. The velocity and effort terms are left out there; `task_cost` is still
    minus the full dense reward. `compute_terminated` is `info["sim_unstable"]` (no goal ends
    an episode), `compute_truncated` is False (the `TimeLimit` truncates). Goal mode needs
    `reward_mode="dense"`.

    `task_error` is `||q - q_target||` in radians. `qualitative_reward` is 3 (excellent) at
    most 0.05 rad, 2 (good) at most 0.15 rad, 1 (fair) at most 0.4 rad, else 0 (bad).
    `is_success` is true once the error has stayed under 0.05 rad with `||dq/dt|| < 0.1` rad/s
    for 5 consecutive steps.

    ## Starting State
    The arm hangs straight down: joint angles and velocities are uniform in
    `[-reset_noise_scale, reset_noise_scale]` (0.01), so `reset_noise_scale=0` starts the arm
    at exactly the same state for every seed. The target joint angles are the task's goal and
    are drawn whatever the noise scale (as Gymnasium's `Reacher-v5` draws its target): uniform
    in `[-target_range, target_range]` (1.0 rad) per joint; `options={"target": ...}` fixes
    them. `dt = frame_skip * timestep = 5 * 0.01 s`.

    Perturbations (`reset(options={...})`; each a number, in effect from the start, or
    `{"value": v, "start_step": k}`, in effect from the k-th step on):

    | Option | Effect |
    |--------|--------|
    | `payload_mass` | a point mass of this many kg at the hand (a 3.5 cm sphere) |
    | `damping_scale` | multiply every joint's damping by this factor |
    | `motor_gain` | multiply every motor's maximum torque by this factor (weak motor < 1) |
    | `locked_joint` | halt joint 0, 1 or 2 at the angle it has when the perturbation starts |

    `options={"target": [q0, q1, q2]}` sets the target instead of sampling it.

    ## Episode End
    ### Termination
    Only if the simulation becomes unstable (`info["sim_unstable"]`).
    ### Truncation
    After 100 steps (5 s), by the `TimeLimit` wrapper that `gymnasium.make` adds.

    ## Arguments
    ## Version History
    - v0: first version.
    - v0, changed 2026-12-15 (unreleased, so the id stays v0): the terminal and qualitative
      rewards come on the last step of every episode however its length is set
      (`max_episode_steps` of `gymnasium.make`; before, only at `episode_steps`, so other
      lengths got 0 for the whole episode); `episode_steps` defaults to None (follow the
      `TimeLimit`) and an explicit value must agree with it; `task_cost` has a zero, not a NaN,
      gradient at the target (same values); a wrong action shape raises Gymnasium's
      "Action dimension mismatch" error; `observation_structure` counts elements as in
      Gymnasium v5, the slices moved to `observation_slices`; `obs_mode="goal"` added;
      `render_mode="human"` without a display raises at construction.
    - v0, changed 2026-12-17: `render_mode="depth_array"` (and the depth of `"rgbd_tuple"`)
      returns metric depth in metres along the optical axis, not the raw depth buffer; a
      `camera_name` or `camera_id` the model lacks raises a ValueError at construction.
    - v0, changed 2026-12-20: `task_cost_gradient` added (task_cost with its gradients in
      closed form, numpy); rewards, observations and dynamics unchanged.
    """

    obs_modes = ("state", "pixels", "dict", "goal")
    goal_parts = ("qpos", "target")  # achieved goal: the joint angles; desired goal: the target
    default_episode_steps = 100
    perturbations = {
        "payload_mass": "point mass (kg) at the hand",
        "damping_scale": "factor on every joint's damping",
        "motor_gain": "factor on every motor's maximum torque",
        "locked_joint": "index (0, 1, 2) of a joint halted where it is",
    }
    perturbation_limits = {"payload_mass": Limits(0.0, unit="kg"), "damping_scale": POSITIVE, "motor_gain": POSITIVE}
    extra_reset_options = {"target": "target joint angles (3,), instead of a random target"}
    qualitative_thresholds = (0.05, 0.15, 0.4)
    success_hold_steps = 5
    perturbed_model_fields = ("body_mass", "body_inertia", "geom_rgba", "dof_damping", "actuator_gear", "eq_data")
    task_error_unit = "rad"
    action_dim = 3

    def __init__(
        self,
        xml_file: str = "arm_dynamics.xml",
        frame_skip: int = 5,
        obs_mode: str = "state",
        reward_mode: str = "dense",
        episode_steps: int | None = None,
        reward_dist_weight: float = 1.0,
        reward_vel_weight: float = 0.01,
        reward_ctrl_weight: float = 0.01,
        target_range: float = 1.0,
        distractor_dims: int = 0,
        distractor_type: str = "noise",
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
            frame_skip: MuJoCo steps (0.01 s each) per control step.
            obs_mode: `"state"`, `"pixels"`, `"dict"` or `"goal"` (a `GoalEnv`-style dict).
            reward_mode: `"dense"`, `"terminal"` or `"qualitative"`.
            episode_steps: control steps per episode, where the terminal reward comes (None: the
                `max_episode_steps` of the `TimeLimit` from `gymnasium.make`, else 100; an
                explicit value must equal that `max_episode_steps`).
            reward_dist_weight: weight of the joint-space distance to the target.
            reward_vel_weight: weight of the squared joint velocity.
            reward_ctrl_weight: weight of the squared normalised torque.
            target_range: targets are uniform in [-target_range, target_range] rad per joint.
            distractor_dims: number of task-irrelevant signals appended to the observation.
            distractor_type: `"noise"` (i.i.d. normal) or `"drift"` (slow random walk).
            reset_noise_scale: half-width of the uniform noise on the initial angles and velocities (0: the same start for every seed).
            render_mode: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` or None.
            width: image width (default 64 for pixel observations, else 480).
            height: image height (default 64 for pixel observations, else 480).
            default_camera_config: free-camera settings for `render()`.
        """
        if not (isinstance(distractor_dims, (int, np.integer)) and distractor_dims >= 0):
            raise ValueError(f"distractor_dims must be an integer >= 0, got {distractor_dims!r}")
        if distractor_type not in ("noise", "drift"):
            raise ValueError(f"distractor_type={distractor_type!r} is not accepted; accepted values: ('noise', 'drift')")
        if not target_range > 0:
            raise ValueError(f"target_range must be > 0, got {target_range!r}")
        self.reward_dist_weight = float(reward_dist_weight)
        self.reward_vel_weight = float(reward_vel_weight)
        self.reward_ctrl_weight = float(reward_ctrl_weight)
        self.target_range = float(target_range)
        self.distractor_dims = int(distractor_dims)
        self.distractor_type = distractor_type
        self.observation_structure = {"qpos": 3, "qvel": 3, "target": 3, "distractors": self.distractor_dims}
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
            episode_steps=episode_steps, reward_dist_weight=reward_dist_weight,
            reward_vel_weight=reward_vel_weight, reward_ctrl_weight=reward_ctrl_weight,
            target_range=target_range, distractor_dims=distractor_dims, distractor_type=distractor_type,
            reset_noise_scale=reset_noise_scale, render_mode=render_mode, width=width, height=height,
            default_camera_config=default_camera_config, **kwargs,
        )

    # ---- task hooks -----------------------------------------------------------------------
    def _setup_task(self) -> None:
        self._joint_qpos = np.array([self.model.joint(name).qposadr[0] for name in JOINTS])
        self._joint_dof = np.array([self.model.joint(name).dofadr[0] for name in JOINTS])
        if not (np.all(np.diff(self._joint_qpos) == 1) and np.all(np.diff(self._joint_dof) == 1)):
            raise KeyError("the joints shoulder, elbow, wrist in this order, one after another")
        self._qpos_slice = slice(self._joint_qpos[0], self._joint_qpos[0] + 3)
        self._qvel_slice = slice(self._joint_dof[0], self._joint_dof[0] + 3)
        self._lock_ids = np.array([self.model.equality(f"lock_{name}").id for name in JOINTS])
        self._payload_body = self.model.body("payload").id
        self._payload_geom = self.model.geom("payload").id
        self._target_mocap = self.model.body_mocapid[self.model.body("target_marker").id]
        for name in JOINTS:
            self.model.actuator(name)
        if self.model.nu != 3:
            raise KeyError(f"exactly 3 actuators (found {self.model.nu})")
        self._target = np.zeros(3)
        self._distractors = np.zeros(self.distractor_dims)

    def reset_model(self) -> None:
        noise = self._reset_noise_scale
        qpos = self.init_qpos + self.np_random.uniform(-noise, noise, size=self.model.nq)
        qvel = self.init_qvel + self.np_random.uniform(-noise, noise, size=self.model.nv)
        self.set_state(qpos, qvel)
        self._set_target(self.np_random.uniform(-self.target_range, self.target_range, size=3))
        if self.distractor_type == "noise":
            self._distractors = self.np_random.standard_normal(self.distractor_dims)
        else:
            self._distractors = self.np_random.uniform(-1.0, 1.0, self.distractor_dims)

    def _apply_reset_option(self, name: str, value: Any) -> None:
        target = np.asarray(value, dtype=np.float64)
        if target.shape != (3,) or not np.isfinite(target).all():
            raise ValueError(f"reset option 'target' must be 3 finite joint angles (rad), got {value!r}")
        self._set_target(target.copy())

    def _set_target(self, target: np.ndarray) -> None:
        self._target = target
        self.data.mocap_pos[self._target_mocap] = fingertip_position(target)

    def _simulate(self, action: np.ndarray) -> None:
        self.do_simulation(action, self.frame_skip)

    def _after_simulation(self) -> None:
        if self.distractor_dims:
            eps = self.np_random.standard_normal(self.distractor_dims)
            self._distractors = eps if self.distractor_type == "noise" else 0.98 * self._distractors + 0.05 * eps

    def _state_obs(self) -> np.ndarray:
        qpos = self.data.qpos[self._qpos_slice]
        qvel = self.data.qvel[self._qvel_slice]
        return np.concatenate((qpos, qvel, self._target, self._distractors))

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        velocity = next_obs[..., 3:6]
        return {
            **self.goal_reward_terms(next_obs[..., 0:3], next_obs[..., 6:9]),
            "vel": -self.reward_vel_weight * (velocity**2).sum(-1),
            "ctrl": -self.reward_ctrl_weight * (action**2).sum(-1),
        }

    def goal_reward_terms(self, achieved_goal: Any, desired_goal: Any) -> dict[str, Any]:
        return {"dist": -self.reward_dist_weight * safe_norm(achieved_goal - desired_goal)}

    def task_cost_gradient(self, obs: Any, action: Any, next_obs: Any) -> tuple[np.ndarray, ...]:
        """`task_cost` in numpy with its gradients with respect to obs, action and next_obs, in closed form.

        The model-based contract's fast path: a planner needs the cost and its gradient about ten
        times a decision, and torch's autograd on these few small terms costs twenty times more.
        The values equal `task_cost`'s and the gradients its autograd ones (the conformance suite
        checks both): zero at the goal, and zero for an action element outside [-1, 1] (the clip).
        """
        obs, action, next_obs = (np.asarray(x, dtype=np.float64) for x in (obs, action, next_obs))
        clipped = action.clip(-1.0, 1.0)
        cost = -sum(self.dense_reward_terms(obs, clipped, next_obs).values())
        offset = next_obs[..., 0:3] - next_obs[..., 6:9]
        distance = safe_norm(offset)[..., None]
        toward = self.reward_dist_weight * offset / np.where(distance > 0.0, distance, 1.0)
        d_next_obs = np.zeros_like(next_obs)
        d_next_obs[..., 0:3], d_next_obs[..., 6:9] = toward, -toward
        d_next_obs[..., 3:6] = 2.0 * self.reward_vel_weight * next_obs[..., 3:6]
        d_action = 2.0 * self.reward_ctrl_weight * clipped * (np.abs(action) <= 1.0)
        return cost, np.zeros_like(obs), d_action, d_next_obs

    def _task_error(self, state: np.ndarray) -> float:
        offset = state[0:3] - state[6:9]
        return math.sqrt(offset @ offset)

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        velocity = state[3:6]
        return task_error < 0.05 and velocity @ velocity < 0.1**2

    def _task_state(self, state: np.ndarray) -> np.ndarray:
        return state[:9]

    @property
    def goal(self) -> np.ndarray:
        return self._target.copy()

    def _check_perturbation_value(self, name: str, value: Any) -> None:
        super()._check_perturbation_value(name, value)
        if name == "locked_joint" and value not in (0, 1, 2):
            raise ValueError(f"perturbation 'locked_joint' must be a joint index in (0, 1, 2), got {value!r}")

    def _apply_perturbation(self, name: str, value: float) -> None:
        model = self.model
        if name == "payload_mass":
            radius = model.geom_size[self._payload_geom, 0]
            model.body_mass[self._payload_body] = max(value, 1e-6)
            model.body_inertia[self._payload_body] = max(0.4 * value * radius**2, 1e-9)
            model.geom_rgba[self._payload_geom, 3] = 1.0 if value > 0 else 0.0
        elif name == "damping_scale":
            model.dof_damping[self._joint_dof] = self._nominal_model["dof_damping"][self._joint_dof] * value
        elif name == "motor_gain":
            model.actuator_gear[:, 0] = self._nominal_model["actuator_gear"][:, 0] * value
        elif name == "locked_joint":
            joint = int(value)
            equality = self._lock_ids[joint]
            model.eq_data[equality, 0] = self.data.qpos[self._joint_qpos[joint]] - model.qpos0[self._joint_qpos[joint]]
            self.data.eq_active[equality] = 1
