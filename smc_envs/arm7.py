"""The PR2-like 7-joint arm the manipulation tasks share (assets/arm7.xml), written once.

`SevenJointArm` finds the arm in a task's model and turns the tasks' actions into servo
targets: an action in [-1, 1]^7 moves each joint's target by at most `max_step` radians a
control step (a position-increment command; at 20 Hz, 0.4 rad a step is 8 rad/s), clipped to
the joint's range. The servos (assets/arm7_actuators.xml) are stiff position servos under
gravity compensation, so the joints follow their targets closely. The two fingers take one
opening (metres per finger, 0 closed to 0.05 open).
"""

from __future__ import annotations

import mujoco
import numpy as np

from smc_envs.kinematics import solve_ik

ARM7_JOINTS = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "forearm_roll", "wrist_flex", "wrist_roll")
FINGERS = ("finger_left", "finger_right")
MAX_OPENING = 0.05  # m per finger


def as_slice(indices: np.ndarray) -> slice | np.ndarray:
    """`indices` as a slice when they are consecutive (the same elements, faster to index), else unchanged."""
    first = int(indices[0])
    return slice(first, first + len(indices)) if np.array_equal(indices, np.arange(first, first + len(indices))) else indices


class SevenJointArm:
    """The 7-joint arm and its gripper in a task's model: joint addresses, servos, commands.

    Args:
        model: a model that includes assets/arm7.xml and assets/arm7_actuators.xml.
        max_step: the largest change of a joint's target per control step, rad (action 1).
    """

    def __init__(self, model: mujoco.MjModel, max_step: float) -> None:
        self.joints = np.array([model.joint(name).id for name in ARM7_JOINTS])
        self.qpos = np.array([model.joint(name).qposadr[0] for name in ARM7_JOINTS])
        self.dof = np.array([model.joint(name).dofadr[0] for name in ARM7_JOINTS])
        self.actuators = np.array([model.actuator(name).id for name in ARM7_JOINTS])
        self.low, self.high = model.actuator_ctrlrange[self.actuators].T.copy()
        self.finger_qpos = np.array([model.joint(name).qposadr[0] for name in FINGERS])
        self.finger_actuators = np.array([model.actuator(name).id for name in FINGERS])
        self.hand_body = model.body("wrist_roll_link").id
        self.grip_site = model.site("grip").id
        self.max_step = float(max_step)
        self._scratch: _Scratch | None = None
        # The same addresses as slices where they are contiguous (the tasks' models: all three), which numpy indexes faster.
        self._qpos_index, self._dof_index, self._actuator_index = (as_slice(indices) for indices in (self.qpos, self.dof, self.actuators))

    def place(self, data: mujoco.MjData, angles: np.ndarray, opening: float = MAX_OPENING) -> None:
        """Put the arm at rest at `angles` (clipped to the ranges) with its servos holding there, the gripper at `opening`."""
        angles = np.clip(np.asarray(angles, dtype=np.float64), self.low, self.high)
        data.qpos[self.qpos] = angles
        data.qvel[self.dof] = 0.0
        data.ctrl[self.actuators] = angles
        data.qpos[self.finger_qpos] = opening
        data.ctrl[self.finger_actuators] = opening

    def shift(self, data: mujoco.MjData, action: np.ndarray, gain: float = 1.0) -> None:
        """Move the servo targets by `gain * max_step * action` (action in [-1, 1]^7), within the joint ranges."""
        index = self._actuator_index
        targets = data.ctrl[index] + gain * self.max_step * np.asarray(action, dtype=np.float64)
        data.ctrl[index] = np.minimum(np.maximum(targets, self.low), self.high)

    def set_opening(self, data: mujoco.MjData, opening: float) -> None:
        """Command both fingers to `opening` (m, 0 closed .. MAX_OPENING open)."""
        data.ctrl[self.finger_actuators] = min(max(float(opening), 0.0), MAX_OPENING)

    def joint_views(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """The joint angles and velocities as views of `data` (for an observation that copies them: no copy made twice)."""
        return data.qpos[self._qpos_index], data.qvel[self._dof_index]

    def grip_position(self, data: mujoco.MjData) -> np.ndarray:
        """The point between the fingertips (world, m)."""
        return data.site_xpos[self.grip_site].copy()

    def hand_axes(self, data: mujoco.MjData) -> np.ndarray:
        """The hand's axes in the world, as columns: x points from the wrist to the fingertips, y from finger to finger."""
        return data.xmat[self.hand_body].reshape(3, 3).copy()

    def solve_pose(
        self,
        model: mujoco.MjModel,
        position: np.ndarray,
        axes: dict[int, np.ndarray] | None = None,
        start: np.ndarray | None = None,
        iterations: int = 300,
        damping: float = 0.05,
    ) -> tuple[np.ndarray, float]:
        """Joint angles that put the grip site at `position` (world, m), by damped least squares.

        `axes` maps a hand axis (0: x, toward the fingertips; 1: y; 2: z) to the world direction
        it should point along; axes left out are free (the hand's roll about a pointing axis,
        say). The search starts at `start` (default: all zeros), stays within the joint ranges,
        and runs on a scratch copy of the kinematics, so no simulation state changes. Returns
        the angles and the remaining error: the position error (m) plus the axes' angle errors (rad).
        """
        if self._scratch is None or self._scratch.model is not model:
            self._scratch = _Scratch(model)
        qpos0 = model.qpos0.copy()
        qpos0[self.qpos] = np.zeros(7) if start is None else start
        return solve_ik(model, qpos0, ("site", self.grip_site), self.joints, position, axes=axes, axes_body=self.hand_body,
                        bounds=(self.low, self.high), iterations=iterations, damping=damping, data=self._scratch.data)


class _Scratch:
    """A spare MjData of a model, for kinematics that must not touch the simulation's."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model, self.data = model, mujoco.MjData(model)


def weld_at_current_pose(model: mujoco.MjModel, data: mujoco.MjData, weld: int) -> None:
    """Switch weld equality `weld` on, holding its two bodies at their current relative pose.

    A weld's default target is the bodies' relative pose in the model's reference
    configuration; switching it on elsewhere would yank them there. This writes the current
    pose into `model.eq_data` first (anchor at body 2's origin, relative quaternion body1 -> body2).
    `data` must be forward-computed (body poses current).
    """
    body1, body2 = model.eq_obj1id[weld], model.eq_obj2id[weld]
    rotation1 = data.xmat[body1].reshape(3, 3)
    inverse, relative = np.zeros(4), np.zeros(4)
    mujoco.mju_negQuat(inverse, data.xquat[body1])
    mujoco.mju_mulQuat(relative, inverse, data.xquat[body2])
    model.eq_data[weld, 0:3] = 0.0
    model.eq_data[weld, 3:6] = rotation1.T @ (data.xpos[body2] - data.xpos[body1])
    model.eq_data[weld, 6:10] = relative
    data.eq_active[weld] = 1
