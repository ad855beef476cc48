"""Scripted experts for the manipulation tasks: open-loop trajectories that succeed given the true task state.

They make the data the deep agents' behaviour super-layer is trained on (thesis chapter 4:
several thousand valid 20 x 7 trajectories), so each draws its free parameters at random and
returns them with the trajectory.

`ThrowExpert` throws underarm: it turns the arm toward the red bin over the first two steps,
then swings the shoulder up at a constant commanded speed so that the commanded shoulder
angle passes a random release angle exactly at the release instant. The landing distance of
each (release angle, speed) pair is calibrated once, in simulation, from the ball's state at
the release and the drag-free projectile formula (tests/test_physics.py checks that the
simulated flight obeys it); the expert interpolates the speed that lands the ball on the
bin's centre.

`PourExpert` pours with the arm's inverse kinematics (`SevenJointArm.solve_pose`): it plans the
bottle's mouth and tilt at every step (carry the upright bottle to above the mug while turning
it to near horizontal, lower the mouth to a pouring height above the rim, then tilt on to a
final angle and hold, the mouth kept over the mug's centre), solves the joint angles of each
waypoint (the hand's x axis along a heading, its z axis along the bottle's planned axis), and
turns them into joint increments, retimed so that no joint moves more than `max_step` a step.

`HandEyeReachExpert` reaches the red target of `SMC/HandEyeReach-v0` with the shared position
inverse kinematics (`smc_envs.kinematics.solve_ik`): it solves the 4 joint angles that put the
yellow marker's centre on the target's centre (from the start pose; other starts if that search
stalls), checks the solution's image-plane error with the head camera's projection (refining it
along the camera's ray through the target when the 3-D point is out of reach), and moves the servo
targets there in equal parts, arriving at a random step, then holds.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from smc_envs.kinematics import solve_ik

THROW_RELEASE_ANGLES = np.linspace(0.55, 0.95, 5)  # rad below horizontal: the shoulder angle at the release, drawn from this range
THROW_SPEEDS = np.linspace(1.5, 7.5, 25)  # rad/s: the shoulder swing speeds the calibration tries
THROW_START_STEP = 3  # the swing starts no earlier: the pan has turned by then


def landing_distance(position: np.ndarray, velocity: np.ndarray, radius: float, gravity: float = 9.81) -> float:
    """Horizontal distance from the origin at which a ball released at `position` with `velocity` reaches the floor."""
    height = position[2] - radius
    time = (velocity[2] + math.sqrt(max(velocity[2] ** 2 + 2 * gravity * height, 0.0))) / gravity
    return float(np.hypot(*(position[:2] + velocity[:2] * time)))


class ThrowExpert:
    """Underarm throws into the red bin of `SMC/Throw-v0` (see the module docstring).

    Args:
        env: an unwrapped `ThrowEnv` with `obs_mode="state"` (`gymnasium.make("SMC/Throw-v0", obs_mode="state").unwrapped`); its release
            step, step length and joint speed limit shape the throws. It is reset for the
            calibration, so pass one that is not in use.
    """

    def __init__(self, env: Any) -> None:
        from smc_envs.throw import BALL_RADIUS

        if env.release != "step":
            raise ValueError(f"ThrowExpert needs release='step' (it times the swing to the release step), got {env.release!r}")
        if env.obs_mode != "state":
            raise ValueError(f"ThrowExpert calibrates on the state observation: pass an env made with obs_mode='state', got {env.obs_mode!r}")
        self.release_step, self.dt, self.max_step = env.release_step, env.dt, env.max_step
        self.steps = env.episode_steps
        if self.release_step <= THROW_START_STEP:
            raise ValueError(f"ThrowExpert needs release_step > {THROW_START_STEP}, got {self.release_step}")
        self.table = np.full((len(THROW_RELEASE_ANGLES), len(THROW_SPEEDS)), np.nan)  # landing distance (m)
        for i, angle in enumerate(THROW_RELEASE_ANGLES):
            for j, speed in enumerate(THROW_SPEEDS):
                actions = self._swing(0.0, angle, speed)
                if actions is None:
                    continue
                env.reset(seed=0, options={"target": [2.0, 1.5]})
                state = None
                for action in actions[: self.release_step]:
                    state = env.step(action)[0]
                    if state[24]:
                        break
                self.table[i, j] = landing_distance(state[14:17], state[17:20], BALL_RADIUS)

    def _swing(self, pan: float, release_angle: float, speed: float) -> np.ndarray | None:
        """The (steps, 7) actions of one throw, or None if the swing cannot start late enough or is too fast."""
        from smc_envs.throw import START_POSE

        release_time = self.release_step * self.dt
        start_time = release_time - (START_POSE[1] - release_angle) / speed
        if start_time < THROW_START_STEP * self.dt or speed * self.dt > self.max_step:
            return None
        actions = np.zeros((self.steps, 7))
        for step in range(2):  # the pan in two equal parts (at most 2 * max_step)
            actions[step, 0] = pan / 2.0 / self.max_step
        times = np.arange(self.steps + 1) * self.dt
        commanded = START_POSE[1] - speed * np.clip(times - start_time, 0.0, None)  # the shoulder's commanded angle
        commanded = np.maximum(commanded, -1.6)
        actions[:, 1] = np.diff(commanded) / self.max_step
        return np.clip(actions, -1.0, 1.0)

    def _distances(self, angle: float) -> np.ndarray:
        """Calibrated landing distances (m) of every speed for release angle `angle`, interpolated between the table's rows."""
        position = np.interp(angle, THROW_RELEASE_ANGLES, np.arange(len(THROW_RELEASE_ANGLES)))
        low = int(min(math.floor(position), len(THROW_RELEASE_ANGLES) - 2))
        weight = position - low
        return (1 - weight) * self.table[low] + weight * self.table[low + 1]

    def trajectory(self, task_state: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, float]]:
        """A throw at the red bin of `task_state` (`info["task_state"]`): the (steps, 7) actions and its parameters.

        The release angle is drawn uniformly from the calibrated range; the speed is the one
        the calibration says lands the ball at the bin's distance (linear interpolation in both).
        """
        target = np.asarray(task_state[20:22], dtype=np.float64)
        distance, pan = float(np.hypot(*target)), float(math.atan2(target[1], target[0]))
        for _ in range(50):  # a release angle whose calibrated throws reach the distance (low angles cannot reach far)
            angle = rng.uniform(THROW_RELEASE_ANGLES[0], THROW_RELEASE_ANGLES[-1])
            distances = self._distances(angle)
            valid = np.isfinite(distances)
            if distances[valid].min() <= distance <= distances[valid].max():
                break
        else:
            raise ValueError(f"no calibrated throw reaches {distance:.2f} m")
        speeds, distances = THROW_SPEEDS[valid], distances[valid]
        order = np.argsort(distances)
        speed = float(np.interp(distance, distances[order], speeds[order]))
        actions = self._swing(pan, angle, speed)
        if actions is None:
            raise ValueError(f"no throw reaches {distance:.2f} m with a release at {angle:.2f} rad")
        return actions, {"release_angle": angle, "speed": speed, "pan": pan, "distance": distance}


def joint_path(start: np.ndarray, waypoints: list[tuple[np.ndarray, int]], max_step: float, steps: int) -> np.ndarray:
    """The (steps, joints) increments (action units) that move the servo targets from `start` through `waypoints`.

    Each waypoint is (angles, control steps to reach it from the one before, in equal parts);
    after the last the targets stay. Increments beyond `max_step` a step are clipped (action 1).
    """
    targets, current = [], np.asarray(start, dtype=np.float64)
    for angles, count in waypoints:
        for k in range(1, count + 1):
            targets.append(current + (angles - current) * k / count)
        current = np.asarray(angles, dtype=np.float64)
    targets = np.array((targets + [current] * steps)[:steps])
    return np.clip(np.diff(np.vstack((start, targets)), axis=0) / max_step, -1.0, 1.0)


class ScrewExpert:
    """Fastens the cap of `SMC/Screw-v0`: over the cap pointing down, down onto it, then turns it (inverse kinematics).

    The approach goes to a point a random height above the cap in a random number of steps
    (the joint targets in equal parts), with the wrist roll wound back as far as the turning
    will need; then two steps down to the grasp point (the fingers close by themselves there),
    a step's pause, and the wrist roll turns at a random speed until the needed turns and a
    random margin are made (the fingers slip a little).

    Args:
        env: an unwrapped `ScrewEnv` (`gymnasium.make("SMC/Screw-v0").unwrapped`): its model's
            kinematics, step length and joint speed limit shape the trajectory.
    """

    def __init__(self, env: Any) -> None:
        self.model, self.arm, self.max_step, self.steps = env.model, env._arm, env.max_step, env.episode_steps

    def trajectory(self, task_state: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, float]]:
        """The (steps, 7) actions that seat the cap of `task_state` (`info["task_state"]`), and the drawn parameters."""
        from smc_envs.screw import START_POSE

        start = np.asarray(task_state[0:7], dtype=np.float64)
        grasp_point = np.asarray(task_state[14:17], dtype=np.float64)
        turns_left = float(task_state[21])
        height, approach = rng.uniform(0.04, 0.08), int(rng.integers(8, 12))
        speed, margin = rng.uniform(0.75, 1.0), rng.uniform(0.15, 0.3)
        down = {0: np.array([0.0, 0.0, -1.0])}
        above, _ = self.arm.solve_pose(self.model, grasp_point + (0.0, 0.0, height), down, start=START_POSE)
        grasp, _ = self.arm.solve_pose(self.model, grasp_point, down, start=above)
        turn = 2 * math.pi * turns_left * (1.0 + margin)
        roll = min(self.arm.high[6] - 0.05 - turn, 0.0)  # wound back only as far as the turn needs
        above[6] = grasp[6] = max(roll, self.arm.low[6] + 0.05)
        turn_steps = int(math.ceil(turn / (speed * self.max_step)))
        turned = grasp.copy()
        turned[6] = min(grasp[6] + turn, self.arm.high[6])
        actions = joint_path(start, [(above, approach), (grasp, 2), (grasp, 1), (turned, turn_steps)], self.max_step, self.steps)
        return actions, {"height": height, "approach_steps": float(approach), "turn_speed": speed, "turn_margin": margin}


POUR_TILT_TURN, POUR_TILT_START = 1.45, 1.75  # rad: the tilt carried to above the mug (near horizontal: nothing flows yet), then at the pouring height
POUR_LOWER_STEPS = 5  # steps from above the mug down to the pouring height


def _smoothstep(x: float) -> float:
    return x * x * (3.0 - 2.0 * x)


class PourExpert:
    """Pours the bottle of `SMC/Pour-v0` into the mug (see the module docstring), planned from the true task state.

    Args:
        env: an unwrapped `PourEnv` (`gymnasium.make("SMC/Pour-v0", obs_mode="state").unwrapped`); its model (kinematics only,
            on a scratch copy), step length and episode length shape the pours. Nothing is simulated: it needs no calibration.

    The random parameters of each pour: the hand's heading (about the direction of the mug), the tilt side (left or
    right), the approach's length in steps, the height of the turn above the mug, the mouth's pouring height above the
    rim, the final tilt and the tilt speed.
    """

    def __init__(self, env: Any) -> None:
        from smc_envs.pour import PourEnv

        if not isinstance(env, PourEnv):
            raise ValueError(f"PourExpert needs an unwrapped PourEnv, got {type(env).__name__}")
        self.arm, self.model = env._arm, env.model
        self.max_step, self.steps = env.max_step, env.episode_steps

    def _waypoints(self, task_state: np.ndarray, parameters: dict[str, float]) -> list[tuple[np.ndarray, float]]:
        """The planned (mouth position, tilt) of every step."""
        from smc_envs.pour import BOTTLE_MOUTH, START_GRIP, TABLE_TOP

        mug, height = np.asarray(task_state[21:23], dtype=np.float64), float(task_state[26])
        pour = np.array([mug[0], mug[1], TABLE_TOP + height + parameters["clearance"]])
        above = pour + (0.0, 0.0, parameters["lift"])
        start = START_GRIP + (0.0, 0.0, BOTTLE_MOUTH)
        approach = int(parameters["approach_steps"])
        points = [(start + _smoothstep(k / approach) * (above - start), _smoothstep(k / approach) * POUR_TILT_TURN)
                  for k in range(1, approach + 1)]
        points += [(above + _smoothstep(k / POUR_LOWER_STEPS) * (pour - above),
                    POUR_TILT_TURN + _smoothstep(k / POUR_LOWER_STEPS) * (POUR_TILT_START - POUR_TILT_TURN)) for k in range(1, POUR_LOWER_STEPS + 1)]
        tilt = POUR_TILT_START
        while tilt < parameters["tilt"]:
            tilt = min(tilt + parameters["tilt_speed"], parameters["tilt"])
            points.append((pour, tilt))
        return points

    def trajectory(self, task_state: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, float]]:
        """A pour into the mug of `task_state` (`info["task_state"]`): the (steps, 7) actions and its parameters."""
        from smc_envs.pour import BOTTLE_MOUTH

        state = np.asarray(task_state, dtype=np.float64)
        mug = state[21:23]
        parameters = {
            "heading": float(math.atan2(mug[1], mug[0]) + rng.uniform(-0.15, 0.15)),
            "side": float(rng.choice([-1.0, 1.0])),
            "approach_steps": float(rng.integers(12, 17)),
            "lift": float(rng.uniform(0.13, 0.17)),
            "clearance": float(rng.uniform(0.05, 0.07)),
            "tilt": float(rng.uniform(2.5, 2.9)),
            "tilt_speed": float(rng.uniform(0.08, 0.13)),
        }
        heading = parameters["heading"]
        along = np.array([math.cos(heading), math.sin(heading), 0.0])
        lateral = np.array([-math.sin(heading), math.cos(heading), 0.0])
        angles = [state[0:7].copy()]
        for mouth, tilt in self._waypoints(state, parameters):
            axis = math.cos(tilt) * np.array([0.0, 0.0, 1.0]) - parameters["side"] * math.sin(tilt) * lateral
            solution, _ = self.arm.solve_pose(self.model, mouth - BOTTLE_MOUTH * axis, {0: along, 2: axis}, start=angles[-1], iterations=100)
            shift = solution - angles[-1]
            parts = max(1, math.ceil(np.abs(shift).max() / (0.95 * self.max_step)))  # retimed: no joint faster than max_step
            angles += [angles[-1] + shift * (k / parts) for k in range(1, parts + 1)]
        angles = np.array(angles[: self.steps + 1])
        actions = np.zeros((self.steps, 7))
        actions[: len(angles) - 1] = np.diff(angles, axis=0) / self.max_step
        return np.clip(actions, -1.0, 1.0), parameters


HAND_EYE_ARRIVAL = (15, 35)  # the step the marker arrives on the target is drawn from these (inclusive)
HAND_EYE_IMAGE_TOLERANCE = 0.5  # pixels: a solution whose predicted image error is larger is refined along the camera's ray


class HandEyeReachExpert:
    """Brings the marker of `SMC/HandEyeReach-v0` onto the target (see the module docstring), planned from the true task state.

    Args:
        env: an unwrapped `HandEyeReachEnv` (`gymnasium.make("SMC/HandEyeReach-v0", obs_mode="state").unwrapped`):
            its model (kinematics only, on a scratch copy), joint ranges, step length, episode length and head
            camera (at the env's image size, the one its pixel errors are measured in). Nothing is simulated.

    The random parameter of each reach: the step the marker arrives on (`arrival_step`, uniform in
    `HAND_EYE_ARRIVAL`; later if the joints need more steps at `max_step` a step). `trajectory` also
    returns the solution's predicted image error (`image_error`, pixels) and 3-D error (`ik_error`, m).
    """

    def __init__(self, env: Any) -> None:
        from smc_envs.hand_eye import ARM_JOINTS, HandEyeReachEnv

        if not isinstance(env, HandEyeReachEnv):
            raise ValueError(f"HandEyeReachExpert needs an unwrapped HandEyeReachEnv, got {type(env).__name__}")
        if env.head_control:
            raise ValueError("HandEyeReachExpert plans the arm only: pass an env made with head_control=False")
        self.model, self.camera = env.model, env.eye_camera
        self.joints = np.array([env.model.joint(name).id for name in ARM_JOINTS])
        self.arm_qpos, self.head_qpos = env._arm_qpos, env._head.qpos
        self.low, self.high = env._arm_low, env._arm_high
        self.marker = env._marker_geom
        self.max_step, self.steps = env.max_step, env.episode_steps
        self._scratch = mujoco.MjData(env.model)

    def _solve(self, start: np.ndarray, head: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, float]:
        """Joint angles that put the marker at `point`, from `start` or, if that stalls, the best of a few other starts."""
        from smc_envs.hand_eye import TARGET_JOINT_RANGES

        qpos0 = self.model.qpos0.copy()
        qpos0[self.head_qpos] = head
        best: tuple[np.ndarray, float] | None = None
        middle = np.array([np.mean(bounds) for bounds in TARGET_JOINT_RANGES])
        for first in (start, middle, middle * (1.0, 1.0, -1.0, 1.0), middle * (-1.0, 1.0, 1.0, 1.0)):
            qpos0[self.arm_qpos] = first
            angles, error = solve_ik(self.model, qpos0, ("geom", self.marker), self.joints, point,
                                     bounds=(self.low, self.high), data=self._scratch)
            if best is None or error < best[1] - 1e-6:
                best = (angles, error)
            if error < 1e-4:
                break
        return best

    def _image_error(self, angles: np.ndarray, head: np.ndarray, target: np.ndarray) -> float:
        """Pixels between the marker's and the target's projections in the head camera with the arm at `angles`."""
        scratch = self._scratch
        scratch.qpos[:] = self.model.qpos0
        scratch.qpos[self.arm_qpos], scratch.qpos[self.head_qpos] = angles, head
        mujoco.mj_kinematics(self.model, scratch)
        mujoco.mj_camlight(self.model, scratch)
        uv, _ = self.camera.project(np.stack((scratch.geom_xpos[self.marker], target)), self.camera.pose(scratch))
        error = float(np.linalg.norm(uv[0] - uv[1]))
        return error if math.isfinite(error) else math.inf  # a point behind the camera: no image error to speak of

    def solution(self, task_state: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The arm angles that put the marker on the target of `task_state`, their 3-D error (m) and predicted image error (pixels).

        When the target's centre is out of reach (the image error above HAND_EYE_IMAGE_TOLERANCE), the search
        goes on from there with the marker free along the camera's ray through the target: any point of the ray
        covers the target in the image. The 3-D error is then the distance from the ray (m).
        """
        state = np.asarray(task_state, dtype=np.float64)
        start, head, target = state[0:4], state[4:6], state[9:12]
        angles, error = self._solve(start, head, target)
        image_error = self._image_error(angles, head, target)
        if image_error > HAND_EYE_IMAGE_TOLERANCE:
            scratch = self._scratch  # _image_error left the camera placed for this head pose
            qpos0 = self.model.qpos0.copy()
            qpos0[self.arm_qpos], qpos0[self.head_qpos] = angles, head
            ray = target - scratch.cam_xpos[self.camera.id]
            candidate, candidate_error = solve_ik(self.model, qpos0, ("geom", self.marker), self.joints, target,
                                                  bounds=(self.low, self.high), free_direction=ray, data=scratch)
            candidate_image = self._image_error(candidate, head, target)
            if candidate_image < image_error:
                angles, error, image_error = candidate, candidate_error, candidate_image
        return angles, error, image_error

    def trajectory(self, task_state: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, float]]:
        """A reach to the target of `task_state` (`info["task_state"]`): the (steps, 4) actions and its parameters."""
        start = np.asarray(task_state[0:4], dtype=np.float64)
        angles, error, image_error = self.solution(task_state)
        arrival = int(rng.integers(HAND_EYE_ARRIVAL[0], HAND_EYE_ARRIVAL[1] + 1))
        needed = int(math.ceil(np.abs(angles - start).max() / (0.95 * self.max_step)))  # no joint faster than max_step
        count = max(arrival, needed, 1)
        actions = joint_path(start, [(angles, count)], self.max_step, self.steps)
        return actions, {"arrival_step": float(count), "ik_error": error, "image_error": image_error}


# The tasks that have a scripted expert: env id -> expert class (each takes an unwrapped env of that id).
EXPERTS = {"SMC/Throw-v0": ThrowExpert, "SMC/Screw-v0": ScrewExpert, "SMC/Pour-v0": PourExpert,
           "SMC/HandEyeReach-v0": HandEyeReachExpert}
