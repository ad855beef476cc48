"""Pour: a 7-joint arm pours 'liquid' (small spheres) from a bottle into a mug of one of several shapes (train/test splits)."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from smc_envs.arm7 import SevenJointArm, weld_at_current_pose
from smc_envs.base import CAMERA_ROLL, POSITIVE, SMCMujocoEnv
from smc_envs.vision import roll_camera

DEFAULT_CAMERA_CONFIG = {"distance": 1.5, "azimuth": 140.0, "elevation": -28.0, "lookat": np.array([0.5, 0.0, 0.85])}
TABLE_TOP = 0.7  # m: the table's top, as in pour.xml
# Where the bottle is gripped, and its inside (the bottle's frame: origin at the centre of its base, z along its axis), m.
BOTTLE_GRIP_HEIGHT = 0.07  # the grip point (between the fingertips) lies on the bottle's axis at this height
BOTTLE_FLOOR, BOTTLE_INNER_RADIUS, BOTTLE_SHOULDER = 0.008, 0.04, 0.112  # the floor's top; the body's inner apothem; where the shoulder's cone begins
BOTTLE_NECK, BOTTLE_NECK_RADIUS, BOTTLE_TOP = 0.128, 0.024, 0.16  # where the neck begins (the cone's top); its inner apothem; the mouth
BOTTLE_MOUTH = BOTTLE_TOP - BOTTLE_GRIP_HEIGHT  # m: the mouth's centre from the grip point, along the bottle's axis
PARTICLE_RADIUS = 0.008  # m
MAX_PARTICLES = 72  # six layers of twelve fit below the bottle's shoulder
PARTICLE_SPACING = 2 * PARTICLE_RADIUS + 0.001  # m: the grid the particles start on
OPEN_AROUND_BOTTLE = 0.04  # m per finger: the fingers stay open around the bottle (the weld holds it)
START_GRIP = np.array([0.55, 0.0, 1.0])  # m: where the arm's start pose holds the bottle (upright, the hand pointing along +x)
# The start pose (rad), found once by SevenJointArm.solve_pose for START_GRIP with the hand's x axis along +x and its z axis up.
START_POSE = np.array([0.0, -0.7411, 0.0, 2.2342, 0.0, -1.4931, 0.0])
MUG_AREA = ((0.45, 0.70), (-0.25, 0.25))  # m: the mug's centre (x, y) is drawn uniformly from this box
WALL = 0.006  # m: the mugs' wall thickness (their floors are 0.008 m thick)
RESET_SETTLE, SETTLE_LIMIT, SETTLED_SPEED = 0.2, 1.5, 0.05  # s, s, m/s
SPILLED_LOW = 0.02  # m: a spilled particle lower than this above the table's top is out of the game (see PourEnv._settle)
IN_MARGIN = 0.003  # m: a particle's centre may be this far beyond an inner face (soft contacts) and still count as inside
# The qualitative categories: (fraction in the mug at least, fraction spilled at most) of excellent, good, fair.
CATEGORIES = ((0.9, 0.05), (0.7, 0.15), (0.3, 1.0))


class MugShape(NamedTuple):
    """A mug: a regular polygon of `sides` wall segments, its inner apothem (m) at the base and at the rim, its height (m)."""

    name: str
    sides: int
    base: float
    rim: float
    height: float


MUGS = (
    MugShape("tall", 12, 0.042, 0.042, 0.12),
    MugShape("wide", 12, 0.062, 0.062, 0.07),
    MugShape("square", 4, 0.048, 0.048, 0.09),
    MugShape("hexagonal", 6, 0.05, 0.05, 0.10),
    MugShape("tapered", 12, 0.036, 0.058, 0.10),
    MugShape("bowl", 8, 0.04, 0.075, 0.06),
)
MUG_SPLITS = {"train": (0, 1, 2, 3), "test": (4, 5), "all": (0, 1, 2, 3, 4, 5)}
PARKED = np.array([0.0, 0.0, -1.0])  # m: where the inactive mugs wait, under the floor


def mug_parameters(index: int) -> np.ndarray:
    """The shape parameters of the state observation: sides, inner apothem at the base and at the rim, height (m)."""
    shape = MUGS[index]
    return np.array([shape.sides, shape.base, shape.rim, shape.height], dtype=np.float64)


class PourEnv(SMCMujocoEnv):
    """
    ## Description
    The PR2-like 7-joint arm of the manipulation tasks (`smc_envs/assets/arm7.xml`) stands on a
    pedestal beside a table (top 0.7 m high), its shoulder 0.35 m above the table top, holding
    a bottle filled with `n_particles` small spheres (radius 8 mm, 2 g each): the "liquid". A
    mug stands on the table at a random place, 0.45-0.7 m ahead of the shoulder and within
    0.25 m to either side. The policy must pour the liquid into the mug without spilling it.

    There are six mug shapes, each built from primitives (a floor and regular-polygon walls 6 mm
    thick) and described by four numbers: the number of wall segments, the inner apothem (m, the
    distance from the centre to the walls' inner faces) at the base and at the rim, and the
    height (m). `mugs="train"` (default) draws the mug of every reset from the four training
    shapes, `mugs="test"` from the two held-out ones, `mugs="all"` from all six, so
    generalisation to unseen mugs can be measured:

    | Index | Mug | Split | Segments | Apothem, base .. rim (m) | Height (m) |
    |-------|-----|-------|----------|--------------------------|------------|
    | 0 | tall | train | 12 | 0.042 | 0.12 |
    | 1 | wide | train | 12 | 0.062 | 0.07 |
    | 2 | square | train | 4 | 0.048 | 0.09 |
    | 3 | hexagonal | train | 6 | 0.05 | 0.10 |
    | 4 | tapered | test | 12 | 0.036 .. 0.058 | 0.10 |
    | 5 | bowl | test | 8 | 0.04 .. 0.075 | 0.06 |

    ![the mug shapes of each split](../images/pour_mugs.png)

    The bottle (0.16 m tall) is hollow and built from primitives: a floor, 8 wall segments
    (inner apothem 0.04 m), a shoulder sloping in at 45 degrees from 0.112 m and a narrow neck
    (inner apothem 0.024 m), so the particles flow out a few at a time once it is tilted past
    horizontal, and all of them beyond 135 degrees. It is held by a
    weld to the hand, set at every reset (the fingers stay open around it, touching nothing).
    The particles are frictionless against each other and the bottle, with friction on the
    table and the mugs, and a little damping on their free joints (a viscous drag), so
    spilled particles come to rest. They collide with each other, the bottle, the table, the
    mugs and the floor, not with the arm; the bottle collides with the particles only (a
    welded bottle pressed into the table by the stiff servos would make the simulation
    unstable; it passes through the table and the mug instead, the arm's links do not).
    The task builds the model from `pour.xml` with `mujoco.MjSpec`, adding the mugs (all six
    are in the model, the inactive ones parked under the floor) and exactly `n_particles`
    particle bodies (1 to 72: six layers of twelve fit below the bottle's shoulder).

    Every particle is counted at every step, by its centre: **in the bottle** (inside the
    bottle's body or neck, in the bottle's frame), **in the mug** (inside the active mug's
    walls, above its floor and below its rim), or **spilled** (anywhere else: on the table, the
    floor, the mug's rim, or in flight). The three counts always sum to `n_particles`; the
    state observation holds them as fractions.

    A planned expert, `smc_envs.experts.PourExpert`, pours from the true task state
    (`info["task_state"]`): it keeps the bottle's mouth over the mug while tilting it, by the
    arm's inverse kinematics, with random approach, pouring height, tilt side, final tilt and
    tilt speed. `benchmarks/experts.py` measures its success (docs/benchmarks.md).

    ## Action Space
    `Box(-1, 1, (7,), float32)`: joint position increments, in units of `max_step` (0.15 rad)
    a step (3 rad/s at 20 Hz), for shoulder pan, shoulder lift, upper-arm roll, elbow flex,
    forearm roll, wrist flex and wrist roll, in that order; stiff position servos follow the
    commanded angles, clipped to the joint ranges. The hand's roll (wrist roll) turns about the
    axis through the grip point, so it tilts the bottle sideways in place. For
    `SMC/PourBandit-v0` the action is the whole `(50, 7)` trajectory.

    | Num | Action | Joint | Range (rad) |
    |-----|--------|-------|-------------|
    | 0 | shoulder pan increment | shoulder_pan | -1.7 .. 1.7 |
    | 1 | shoulder lift increment (positive: down) | shoulder_lift | -1.6 .. 1.4 |
    | 2 | upper-arm roll increment | upper_arm_roll | -1.6 .. 1.6 |
    | 3 | elbow flex increment (positive: down) | elbow_flex | -0.2 .. 2.4 |
    | 4 | forearm roll increment | forearm_roll | -3.14 .. 3.14 |
    | 5 | wrist flex increment | wrist_flex | -2.0 .. 2.0 |
    | 6 | wrist roll increment (tilts the bottle) | wrist_roll | -6.28 .. 6.28 |

    ## Observation Space
    `obs_mode="pixels"` (default): the `observer` camera's image of the table (in front of the
    robot, to its right, looking down at the mug and the bottle), `Box(0, 255, (height, width, 3),
    uint8)`, 64x64 by default. `obs_mode="state"`: `Box(-inf, inf, (30,), float64)`, below.
    `obs_mode="dict"`: both.

    | Num | State observation | Unit |
    |-----|-------------------|------|
    | 0-6 | arm joint angles | rad |
    | 7-13 | arm joint velocities | rad/s |
    | 14-16 | bottle position (the centre of its base, world) | m |
    | 17-20 | bottle orientation (quaternion w, x, y, z; its z axis is the bottle's axis) | |
    | 21-22 | mug centre (x, y) on the table | m |
    | 23-26 | mug shape: wall segments, inner apothem at the base, at the rim, height | -, m, m, m |
    | 27 | fraction of the particles in the bottle | |
    | 28 | fraction of the particles in the mug | |
    | 29 | fraction of the particles spilled | |

    `env.unwrapped.observation_structure` is
    `{"arm_qpos": 7, "arm_qvel": 7, "bottle_pos": 3, "bottle_quat": 4, "mug_pos": 2, "mug_shape": 4, "fractions": 3}`.
    `info["task_state"]` is the state observation and the mug's index (0-5): the true object
    poses a policy conditions on (mug position and shape, bottle pose). `info` also has
    `particles_in_bottle`, `particles_in_mug` and `particles_spilled` (counts).

    ## Rewards
    With `f_mug` and `f_spill` the fractions of the particles in the mug and spilled, and
    `w_spill = spill_weight` (1.0), `task_error = 1 - f_mug + w_spill * f_spill` (0 exactly when
    every particle is in the mug). With `reward_mode="dense"` (default):

    `reward = w_mug * (f_mug - f_mug_before) - w_spill * (f_spill - f_spill_before) - w_ctrl * ||action||^2`

    the changes over the step, with `w_mug = reward_mug_weight` (1.0) and `w_ctrl =
    reward_ctrl_weight` (0.001): over an episode the pour is counted once, the sum of the first
    two terms being `w_mug * f_mug - w_spill * f_spill` of the settled end state (a particle in
    flight counts as spilled until it lands in the mug). `reward_mode="terminal"` gives
    `-task_error = f_mug - w_spill * f_spill - 1` on the last step (like every task's terminal
    reward, minus the task error); `reward_mode="qualitative"` gives the category on the last
    step:

    | Category | Reward | Fraction in the mug | Fraction spilled |
    |----------|--------|---------------------|------------------|
    | excellent | 3 | >= 0.9 | <= 0.05 |
    | good | 2 | >= 0.7 | <= 0.15 |
    | fair | 1 | >= 0.3 | any |
    | bad | 0 | otherwise | |

    `is_success` is true exactly when the pour is good or excellent (from the counts of the
    step; on the last step, the settled counts). On the episode's last step (its length:
    `max_episode_steps` of `gymnasium.make`, `episode_steps`, or the registered 50) the
    simulation goes on, the arm holding its last command, until the particles settle (every
    particle slower than 0.05 m/s, checked every 0.05 s, at most 1.5 s; particles spilled on
    the table's top or below it do not count, as they can no longer reach the mug); the last
    step's counts, observation and reward are the settled ones.

    ## Starting State
    The arm starts at rest holding the bottle upright, gripped at (0.55, 0, 1.0) m, the hand
    pointing along +x (shoulder lift -0.74, elbow flex 2.23, wrist flex -1.49 rad, the other joints 0),
    each joint uniform in +-`reset_noise_scale` (0.01 rad) around it. The particles start on a
    grid in the bottle (layers of twelve, 17 mm apart), each jittered uniformly by up to
    `0.1 * reset_noise_scale` m sideways, and settle for 0.2 s before the first observation,
    so the first step does not start with particles falling (`reset_noise_scale=0`: the same
    start for every seed, apart from the mug). The mug's shape (from the `mugs` split) and
    place are drawn at every reset. `options={"mug": index}` (0-5, any split) and
    `options={"mug_position": [x, y]}` (m, within 0.3-0.85 m ahead and 0.4 m to either side)
    choose them instead. `dt = frame_skip * timestep = 25 * 0.002 s`.

    Perturbations (`reset(options={...})`; each a number, in effect from the start, or
    `{"value": v, "start_step": k}`, in effect from the k-th step on):

    | Option | Effect |
    |--------|--------|
    | `motor_gain` | multiply every joint increment by this factor (a weak motor < 1) |
    | `particle_mass` | multiply every particle's mass (and inertia) by this factor |
    | `particle_friction` | multiply the sliding friction of the particles, the table, the floor and the mugs by this factor |
    | `camera_offset` | roll the observer camera by this many degrees about its optical axis |

    ## Episode End
    ### Termination
    Only if the simulation becomes unstable (`info["sim_unstable"]`).
    ### Truncation
    After 50 steps (2.5 s), by the `TimeLimit` wrapper that `gymnasium.make` adds; the
    particles settle within the last step.

    ## Arguments
    ## Version History
    - v0: first version.
    """

    obs_modes = ("pixels", "state", "dict")
    default_episode_steps = 50
    success_hold_steps = 1
    perturbations = {
        "motor_gain": "factor on every joint increment",
        "particle_mass": "factor on every particle's mass and inertia",
        "particle_friction": "factor on the sliding friction of the particles and of the surfaces they land on",
        "camera_offset": "roll (degrees) of the observer camera about its optical axis",
    }
    perturbation_limits = {"motor_gain": POSITIVE, "particle_mass": POSITIVE, "particle_friction": POSITIVE, "camera_offset": CAMERA_ROLL}
    extra_reset_options = {"mug": "the mug's index (0-5), instead of a random one from the split",
                           "mug_position": "the mug's centre (x, y) in m, instead of a random place"}
    perturbed_model_fields = ("body_mass", "body_inertia", "geom_friction", "cam_quat")
    observation_camera = "observer"
    task_error_unit = ""
    mug_splits = tuple(MUG_SPLITS)
    label_classes = ("mug", "bottle")  # labeled images (smc_envs.datasets)
    object_state_parts = ("mug_pos", "mug_shape")

    def __init__(
        self,
        xml_file: str = "pour.xml",
        frame_skip: int = 25,
        obs_mode: str = "pixels",
        reward_mode: str = "dense",
        episode_steps: int | None = None,
        mugs: str = "train",
        n_particles: int = 40,
        max_step: float = 0.15,
        spill_weight: float = 1.0,
        reward_mug_weight: float = 1.0,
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
            xml_file: MJCF model of the scene (table, arm, bottle, camera); a bare name is looked up in `smc_envs/assets/`.
                The task adds the mugs and the particles to it (mujoco.MjSpec).
            frame_skip: MuJoCo steps (0.002 s each) per control step.
            obs_mode: `"pixels"`, `"state"` or `"dict"`.
            reward_mode: `"dense"`, `"terminal"` or `"qualitative"`.
            episode_steps: control steps per episode, where the terminal reward comes (None: the `max_episode_steps` of the
                `TimeLimit` from `gymnasium.make`, else 50; an explicit value must equal that `max_episode_steps`).
            mugs: the split the mug of every reset is drawn from: `"train"` (shapes 0-3), `"test"` (4-5) or `"all"`.
            n_particles: the number of particles ("liquid") in the bottle, 1 to 72.
            max_step: the largest joint increment per step, rad (action 1).
            spill_weight: weight of the fraction spilled, in the task error and the rewards.
            reward_mug_weight: weight of the fraction in the mug in the dense reward.
            reward_ctrl_weight: weight of the squared action.
            reset_noise_scale: half-width (rad) of the uniform noise on the initial joint angles (the particles' jitter is a
                tenth of it, in m).
            render_mode: `"human"`, `"rgb_array"`, `"depth_array"`, `"rgbd_tuple"` or None.
            width: width of the camera image and of `render()` (64 by default with pixel observations, else 480).
            height: height of the camera image and of `render()`.
            default_camera_config: free-camera settings for `render()`.
        """
        if mugs not in MUG_SPLITS:
            raise ValueError(f"mugs={mugs!r} is not accepted; accepted values: {tuple(MUG_SPLITS)}")
        if not (isinstance(n_particles, (int, np.integer)) and not isinstance(n_particles, bool) and 1 <= n_particles <= MAX_PARTICLES):
            raise ValueError(f"n_particles must be an integer from 1 to {MAX_PARTICLES} (what fits in the bottle), got {n_particles!r}")
        if not 0 < max_step <= 0.5:
            raise ValueError(f"max_step must be in (0, 0.5] rad, got {max_step!r}")
        if not spill_weight >= 0:
            raise ValueError(f"spill_weight must be >= 0, got {spill_weight!r}")
        if not 0 <= reset_noise_scale <= 0.2:
            raise ValueError(f"reset_noise_scale must be in [0, 0.2] rad, got {reset_noise_scale!r}")
        self.mugs = mugs
        self.n_particles = int(n_particles)
        self.max_step = float(max_step)
        self.spill_weight = float(spill_weight)
        self.reward_mug_weight = float(reward_mug_weight)
        self.reward_ctrl_weight = float(reward_ctrl_weight)
        self.action_dim = 7
        self.observation_structure = {"arm_qpos": 7, "arm_qvel": 7, "bottle_pos": 3, "bottle_quat": 4, "mug_pos": 2, "mug_shape": 4,
                                      "fractions": 3}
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
            xml_file=xml_file, frame_skip=frame_skip, obs_mode=obs_mode, reward_mode=reward_mode, episode_steps=episode_steps,
            mugs=mugs, n_particles=n_particles, max_step=max_step, spill_weight=spill_weight, reward_mug_weight=reward_mug_weight,
            reward_ctrl_weight=reward_ctrl_weight, reset_noise_scale=reset_noise_scale, render_mode=render_mode, width=width,
            height=height, default_camera_config=default_camera_config, **kwargs,
        )

    # ---- the model: the scene's XML, plus the mugs and the particles --------------------------
    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """Gymnasium's MujocoEnv hook: build the model from the XML with mujoco.MjSpec, adding the mugs and `n_particles` particles."""
        try:
            spec = mujoco.MjSpec.from_file(self.fullpath)
            add_mugs(spec)
            add_particles(spec, self.n_particles)
            model = spec.compile()
        except (ValueError, KeyError) as error:
            raise ValueError(f"the scene could not be built: {error}") from error
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    # ---- task hooks -----------------------------------------------------------------------
    def _setup_task(self) -> None:
        model = self.model
        self._arm = SevenJointArm(model, self.max_step)
        self._bottle = model.body("bottle").id
        joint = model.joint("bottle")
        self._bottle_qpos, self._bottle_dof = joint.qposadr[0], joint.dofadr[0]
        self._hold = model.equality("hold").id
        self._mugs = np.array([model.body(f"mug{index}").id for index in range(len(MUGS))])
        self._particles = np.array([model.body(f"particle{index}").id for index in range(self.n_particles)])
        first = model.joint("particle0")
        self._particle_qpos, self._particle_dof = first.qposadr[0], first.dofadr[0]
        if not all(model.joint(f"particle{i}").qposadr[0] == self._particle_qpos + 7 * i for i in range(self.n_particles)):
            raise KeyError("the particles' free joints, one after another")
        self._camera = model.camera(self.observation_camera).id
        particle_geoms = np.flatnonzero(np.isin(model.geom_bodyid, self._particles))
        surfaces = np.flatnonzero(np.isin(model.geom_bodyid, [*self._mugs, model.body("table").id]))
        self._friction_geoms = np.concatenate((particle_geoms, surfaces, [model.geom("ground").id]))
        # The normals of each mug's walls (sides, 2), in the mug's frame: a point's apothem is its largest projection on them.
        self._mug_normals = [np.array([(math.cos(a), math.sin(a)) for a in 2 * math.pi * np.arange(shape.sides) / shape.sides])
                             for shape in MUGS]
        self._motor_gain = 1.0
        self._mug_index = 0
        self._mug_position = np.array([0.55, 0.0])
        self._counts = np.array([self.n_particles, 0, 0])
        self._settled = False

    def reset_model(self) -> None:
        rng = self.np_random
        self._motor_gain = 1.0
        self._settled = False
        noise = self._reset_noise_scale
        split = MUG_SPLITS[self.mugs]
        self._place_mug(int(split[rng.integers(len(split))]), np.array([rng.uniform(*MUG_AREA[0]), rng.uniform(*MUG_AREA[1])]))
        self._arm.place(self.data, START_POSE + rng.uniform(-noise, noise, size=7), OPEN_AROUND_BOTTLE)
        mujoco.mj_kinematics(self.model, self.data)
        axes = self._arm.hand_axes(self.data)
        qpos = self.data.qpos
        qpos[self._bottle_qpos:self._bottle_qpos + 3] = self._arm.grip_position(self.data) - BOTTLE_GRIP_HEIGHT * axes[:, 2]
        qpos[self._bottle_qpos + 3:self._bottle_qpos + 7] = self.data.xquat[self._arm.hand_body]
        mujoco.mj_kinematics(self.model, self.data)
        local = particle_grid(self.n_particles) + np.c_[rng.uniform(-0.1 * noise, 0.1 * noise, size=(self.n_particles, 2)),
                                                          np.zeros(self.n_particles)]
        positions = self.data.xpos[self._bottle] + local @ self.data.xmat[self._bottle].reshape(3, 3).T
        particles = qpos[self._particle_qpos:self._particle_qpos + 7 * self.n_particles].reshape(-1, 7)
        particles[:, 0:3] = positions
        particles[:, 3:7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        weld_at_current_pose(self.model, self.data, self._hold)
        mujoco.mj_step(self.model, self.data, nstep=int(round(RESET_SETTLE / self.model.opt.timestep)))  # the particles settle
        self._counts = self._count()

    def _place_mug(self, index: int, position: np.ndarray) -> None:
        """Make mug `index` the active one, standing on the table at `position` (x, y); park the others."""
        self.model.body_pos[self._mugs] = PARKED
        self.model.body_pos[self._mugs[index]] = (position[0], position[1], TABLE_TOP)
        self._mug_index, self._mug_position = int(index), np.asarray(position, dtype=np.float64).copy()

    def _apply_reset_option(self, name: str, value: Any) -> None:
        if name == "mug":
            if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= value < len(MUGS)):
                raise ValueError(f"reset option 'mug' must be a mug index from 0 to {len(MUGS) - 1} "
                                 f"({', '.join(f'{i}: {shape.name}' for i, shape in enumerate(MUGS))}), got {value!r}")
            self._place_mug(int(value), self._mug_position)
        else:
            position = np.asarray(value, dtype=np.float64)
            if position.shape != (2,) or not np.isfinite(position).all() or not (0.3 <= position[0] <= 0.85 and abs(position[1]) <= 0.4):
                raise ValueError(f"reset option 'mug_position' must be a finite (x, y) in m with x in [0.3, 0.85] and |y| <= 0.4 "
                                 f"(on the table), got {value!r}")
            self._place_mug(self._mug_index, position)
        mujoco.mj_forward(self.model, self.data)
        self._counts = self._count()

    def _simulate(self, action: np.ndarray) -> None:
        self._arm.shift(self.data, action, self._motor_gain)
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        if self._step_count + 1 >= self._final_step:  # the episode's last step: the particles settle before they are counted
            self._settle()
        mujoco.mj_kinematics(self.model, self.data)  # the bodies' poses of the final state, for the images
        self._counts = self._count()

    def _settle(self) -> None:
        """Simulate on, the arm holding its command, until the particles settle (checked every control step, at most SETTLE_LIMIT).

        Settled: every particle slower than SETTLED_SPEED, except those spilled on (or below) the table's top outside the
        mug, which can no longer get into the mug or the bottle (the mugs' walls stand at least 0.06 m high).
        """
        velocities = self.data.qvel[self._particle_dof:self._particle_dof + 6 * self.n_particles].reshape(-1, 6)[:, 0:3]
        for _ in range(int(round(SETTLE_LIMIT / self.dt))):
            final = (self.classify() == 2) & (self.particle_positions()[:, 2] < TABLE_TOP + SPILLED_LOW)
            if ((velocities * velocities).sum(axis=1)[~final] < SETTLED_SPEED**2).all():
                break
            mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        self._settled = True

    def particle_positions(self) -> np.ndarray:
        """The particles' centres (n_particles, 3), world, m."""
        return self.data.qpos[self._particle_qpos:self._particle_qpos + 7 * self.n_particles].reshape(-1, 7)[:, 0:3].copy()

    def classify(self) -> np.ndarray:
        """Each particle's place now: 0 in the bottle, 1 in the mug, 2 spilled (n_particles,)."""
        positions = self.particle_positions()
        qpos = self.data.qpos
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, qpos[self._bottle_qpos + 3:self._bottle_qpos + 7])
        local = (positions - qpos[self._bottle_qpos:self._bottle_qpos + 3]) @ rotation.reshape(3, 3)  # in the bottle's frame
        axial, radial = local[:, 2], np.hypot(local[:, 0], local[:, 1])
        inner = np.interp(axial, (BOTTLE_SHOULDER, BOTTLE_NECK), (BOTTLE_INNER_RADIUS, BOTTLE_NECK_RADIUS))
        in_bottle = (axial >= 0.0) & (axial <= BOTTLE_TOP) & (radial <= inner + IN_MARGIN)
        shape = MUGS[self._mug_index]
        height = positions[:, 2] - TABLE_TOP
        apothem = (positions[:, 0:2] - self._mug_position) @ self._mug_normals[self._mug_index].T
        inner = shape.base + (shape.rim - shape.base) * np.clip(height / shape.height, 0.0, 1.0)
        in_mug = (height > 0.0) & (height < shape.height) & (apothem.max(axis=1) <= inner + IN_MARGIN) & ~in_bottle
        return np.where(in_bottle, 0, np.where(in_mug, 1, 2))

    def _count(self) -> np.ndarray:
        """Particles in the bottle, in the mug, spilled: they sum to n_particles."""
        return np.bincount(self.classify(), minlength=3)

    def _state_obs(self) -> np.ndarray:
        data = self.data
        bottle = data.qpos[self._bottle_qpos:self._bottle_qpos + 7]
        return np.concatenate((*self._arm.joint_views(data), bottle, self._mug_position,
                               mug_parameters(self._mug_index), self._counts / self.n_particles))

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        return {
            "mug": self.reward_mug_weight * (next_obs[..., 28] - obs[..., 28]),
            "spill": -self.spill_weight * (next_obs[..., 29] - obs[..., 29]),
            "ctrl": -self.reward_ctrl_weight * (action**2).sum(-1),
        }

    def _task_error(self, state: np.ndarray) -> float:
        """1 - the fraction in the mug + spill_weight * the fraction spilled (0: all in the mug)."""
        return float(1.0 - state[28] + self.spill_weight * state[29])

    def _qualitative(self, state: np.ndarray, task_error: float) -> int:
        """3 excellent, 2 good, 1 fair, 0 bad, from the fractions in the mug and spilled (CATEGORIES)."""
        for category, (least_in, most_spilled) in zip((3, 2, 1), CATEGORIES):
            if state[28] >= least_in - 1e-9 and state[29] <= most_spilled + 1e-9:
                return category
        return 0

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        """The pour is good or excellent."""
        return self._qualitative(state, task_error) >= 2

    def _task_state(self, state: np.ndarray) -> np.ndarray:
        return np.concatenate((state, [float(self._mug_index)]))

    def _extra_info(self, state: np.ndarray) -> dict[str, Any]:
        bottle, mug, spilled = (int(count) for count in self._counts)
        return {"particles_in_bottle": bottle, "particles_in_mug": mug, "particles_spilled": spilled}

    def labeled_objects(self) -> list[tuple[int, int, np.ndarray]]:
        """(class, body, centre in the world) of each labeled object: the mug, the bottle."""
        data = self.data
        mug = self._mugs[self._mug_index]
        axis = data.xmat[self._bottle].reshape(3, 3)[:, 2]
        return [(0, int(mug), data.xpos[mug] + (0.0, 0.0, MUGS[self._mug_index].height / 2)),
                (1, int(self._bottle), data.xpos[self._bottle] + BOTTLE_TOP / 2 * axis)]

    @property
    def goal(self) -> np.ndarray:
        """The mug's centre (x, y) in m: where the liquid should go."""
        return self._mug_position.copy()

    @property
    def mug_index(self) -> int:
        """The active mug's index in MUGS."""
        return self._mug_index

    def _apply_perturbation(self, name: str, value: float) -> None:
        model, nominal = self.model, self._nominal_model
        if name == "motor_gain":
            self._motor_gain = float(value)
        elif name == "particle_mass":
            model.body_mass[self._particles] = nominal["body_mass"][self._particles] * value
            model.body_inertia[self._particles] = nominal["body_inertia"][self._particles] * value
        elif name == "particle_friction":
            model.geom_friction[self._friction_geoms, 0] = nominal["geom_friction"][self._friction_geoms, 0] * value
        elif name == "camera_offset":
            roll_camera(model, self._camera, nominal["cam_quat"][self._camera], value)


def particle_grid(n: int) -> np.ndarray:
    """The particles' start positions in the bottle's frame (n, 3): layers of twelve (a 4x4 grid without its corners)."""
    offsets = (np.arange(4) - 1.5) * PARTICLE_SPACING
    layer = np.array([(x, y) for x in offsets for y in offsets if abs(x) + abs(y) < 2.9 * PARTICLE_SPACING])
    heights = BOTTLE_FLOOR + PARTICLE_RADIUS + 0.001 + PARTICLE_SPACING * np.arange(math.ceil(n / len(layer)))
    grid = np.array([(x, y, z) for z in heights for x, y in layer])
    return grid[:n]


def add_mugs(spec: mujoco.MjSpec) -> None:
    """Add the mug shapes of MUGS to `spec` as static bodies `mug<i>` (geoms of default class "mug"), parked under the floor."""
    default = spec.find_default("mug")
    if default is None:
        raise ValueError("the model has no default class 'mug'")
    for index, shape in enumerate(MUGS):
        body = spec.worldbody.add_body(name=f"mug{index}", pos=PARKED.tolist())
        half_angle = math.pi / shape.sides
        floor_radius = (shape.base + WALL) / math.cos(half_angle)
        if shape.sides == 4:  # a square floor under square walls
            body.add_geom(default=default, name=f"mug{index}_floor", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=[shape.base + WALL, shape.base + WALL, 0.004], pos=[0, 0, 0.004])
        else:
            body.add_geom(default=default, name=f"mug{index}_floor", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                          size=[floor_radius, 0.004, 0], pos=[0, 0, 0.004])
        lean = math.atan2(shape.rim - shape.base, shape.height)  # the walls lean outward by this angle
        length = math.hypot(shape.rim - shape.base, shape.height)
        half_width = (shape.rim + WALL) * math.tan(half_angle) + 0.001
        centre = (shape.base + shape.rim) / 2 + WALL / 2 * math.cos(lean)
        for side in range(shape.sides):
            angle = 2 * half_angle * side
            body.add_geom(default=default, name=f"mug{index}_wall{side}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=[WALL / 2, half_width, length / 2],
                          pos=[centre * math.cos(angle), centre * math.sin(angle), shape.height / 2 - WALL / 2 * math.sin(lean)],
                          quat=wall_quaternion(angle, lean).tolist())


def wall_quaternion(angle: float, lean: float) -> np.ndarray:
    """A wall segment's orientation: turned by `angle` about z, then leaning outward by `lean` about its own y axis."""
    turn, tilt, quat = np.empty(4), np.empty(4), np.empty(4)
    mujoco.mju_axisAngle2Quat(turn, np.array([0.0, 0.0, 1.0]), angle)
    mujoco.mju_axisAngle2Quat(tilt, np.array([0.0, 1.0, 0.0]), lean)
    mujoco.mju_mulQuat(quat, turn, tilt)
    return quat


def add_particles(spec: mujoco.MjSpec, n: int) -> None:
    """Add `n` particle bodies `particle<i>` (free joint and sphere of default class "particle") to `spec`."""
    default = spec.find_default("particle")
    if default is None:
        raise ValueError("the model has no default class 'particle'")
    for index in range(n):
        body = spec.worldbody.add_body(name=f"particle{index}", pos=[0.0, 0.0, 0.1 + 0.02 * index])
        body.add_joint(default=default, name=f"particle{index}", type=mujoco.mjtJoint.mjJNT_FREE)
        body.add_geom(default=default, name=f"particle{index}", type=mujoco.mjtGeom.mjGEOM_SPHERE)


def render_mug_splits(path: str, width: int = 640, height: int = 300) -> None:
    """Save a picture of the mug shapes of each split (docs): the training mugs in the front row, the held-out ones behind."""
    from PIL import Image, ImageDraw

    env = PourEnv(obs_mode="state", render_mode="rgb_array", width=width, height=height,
                  default_camera_config={"distance": 0.95, "azimuth": 180.0, "elevation": -32.0, "lookat": np.array([0.62, 0.0, 0.74])})
    env.reset(seed=0)
    model = env.model
    rows = {"train": 0.75, "test": 0.5}
    for split, x in rows.items():
        indices = MUG_SPLITS[split]
        for k, index in enumerate(indices):
            y = (k - (len(indices) - 1) / 2) * 0.19
            model.body_pos[env._mugs[index]] = (x, y, TABLE_TOP)
    arm = model.body_rootid[model.geom_bodyid] == model.body("arm_mount").id
    hidden = arm | np.isin(model.geom_bodyid, [env._bottle, *env._particles]) | (np.arange(model.ngeom) == model.geom("pedestal").id)
    model.geom_rgba[hidden, 3] = 0.0  # the arm, the bottle and the particles out of the picture
    mujoco.mj_forward(model, env.data)
    image = Image.fromarray(np.asarray(env.render()))
    draw = ImageDraw.Draw(image)
    draw.text((10, 10), "front: train (tall, wide, square, hexagonal, from the left)", fill=(255, 255, 255))
    draw.text((10, 24), "back: test (tapered, bowl)", fill=(255, 255, 255))
    image.save(path)
    env.close()
