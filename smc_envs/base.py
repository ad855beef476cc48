"""The shared MuJoCo base every SMC task is built on.

`SMCMujocoEnv` follows Gymnasium's v5 MuJoCo conventions (it *is* a `MujocoEnv` and an
`EzPickle`) and adds, once for every task, what tasks.md asks of all of them:

- observation modes (`"state"`, `"pixels"`, `"features"` where the task defines them,
  `"dict"` combining them, `"goal"` for goal-reaching tasks: a gymnasium-robotics
  `GoalEnv`-style dict with `compute_reward`) and reward modes (`"dense"`, `"terminal"`,
  `"qualitative"`), the last step of an episode known however its length is set;
- the `info` contract: `reward_<term>` entries that sum exactly to the reward,
  `is_success`, `task_error`, `qualitative_reward`, `task_state`, `sim_unstable`;
- action checking (wrong shape or non-finite values raise, out-of-range values are clipped);
- perturbations through `reset(options=...)`, each optionally from a given step;
- instability detection: an unstable simulation ends the episode, never returns NaN;
- the model-based contract: a batched, differentiable `task_cost` that equals minus
  the dense reward, and the current `goal`.

A task subclass supplies the physics-specific pieces (see the "task hooks" section).

Importing this module routes MuJoCo's warnings to Python's `warnings` (category
`MujocoWarning`) instead of the file `MUJOCO_LOG.TXT` in the working directory.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
import os
import sys
import warnings
from typing import TYPE_CHECKING, Any, Callable, ClassVar

import mujoco
import numpy as np
import gymnasium as gym
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.utils import EzPickle

from smc_envs.vision import CameraRenderer, check_camera_name, metric_depth

if TYPE_CHECKING:  # torch is imported when task_cost is first called, not with the package
    import torch

ASSETS_DIR = os.path.join(os.path.dirname(__file__), "assets")

OBS_MODES_ALL = ("state", "features", "pixels", "dict", "goal")
REWARD_MODES = ("dense", "terminal", "qualitative")
QUALITATIVE_LABELS = ("bad", "fair", "good", "excellent")
# Warnings MuJoCo counts when the integration blows up (it then resets mjData itself).
_BADQACC, _BADQPOS, _BADQVEL = (int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL))

# Rendering arguments passed through to Gymnasium's MujocoEnv.
RENDER_KWARGS = ("camera_id", "camera_name", "default_camera_config", "max_geom", "visual_options")


class MujocoWarning(UserWarning):
    """A warning MuJoCo raised (e.g. an unstable simulation); by default MuJoCo writes these to MUJOCO_LOG.TXT."""


def _warn_from_mujoco(message: str) -> None:
    warnings.warn(f"MuJoCo: {message}", MujocoWarning, stacklevel=2)


# Once per process, when the first SMC task module loads: MuJoCo's own handler would print the
# message and append it to MUJOCO_LOG.TXT in the user's working directory. mjData's warning
# counters (which the instability check reads) are updated by MuJoCo before it calls the handler.
mujoco.set_mju_user_warning(_warn_from_mujoco)


def human_render_unavailable() -> str | None:
    """Why `render_mode="human"` cannot open a window here, or None when it may (checked before GLFW is touched)."""
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if backend in ("egl", "osmesa"):
        return f"MUJOCO_GL={backend} selects headless (offscreen) rendering"
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "there is no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def safe_norm(vector: Any) -> Any:
    """Euclidean norm over the last axis, for numpy and torch, with a zero (not NaN) gradient at 0.

    Equal, bit for bit, to `((vector**2).sum(-1)) ** 0.5` wherever the norm is not 0.
    """
    squared = (vector**2).sum(-1)
    return (squared + (squared == 0)) ** 0.5 * (squared != 0)


def resolve_asset_path(xml_file: str) -> str:
    """Return the path of an MJCF file: absolute/relative paths as given, bare names from assets/."""
    if not isinstance(xml_file, str) or not xml_file:
        raise ValueError(f"xml_file must be a non-empty path string, got {xml_file!r}")
    if xml_file.startswith(("/", ".", "~")):
        path = os.path.expanduser(xml_file)
    else:
        path = os.path.join(ASSETS_DIR, xml_file)
    if not os.path.exists(path):
        raise ValueError(f"xml_file {xml_file!r} does not exist (looked for {path})")
    return os.path.abspath(path)


def qualitative_category(task_error: float, thresholds: tuple[float, float, float]) -> int:
    """Map a task error to the thesis's categories: 3 excellent, 2 good, 1 fair, 0 bad.

    `thresholds` are the upper error bounds of excellent, good and fair, increasing.
    """
    excellent, good, fair = thresholds
    return 3 if task_error <= excellent else 2 if task_error <= good else 1 if task_error <= fair else 0


@dataclass(frozen=True)
class Limits:
    """The accepted values of a perturbation (or other number): `low` and `high` bounds (None: none), `low` excluded if `low_open`."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    unit: str = ""

    def check(self, what: str, value: float) -> None:
        """Raise a ValueError naming `what` and the accepted values when `value` is outside."""
        low_ok = self.low is None or (value > self.low if self.low_open else value >= self.low)
        if low_ok and (self.high is None or value <= self.high):
            return
        unit = f" {self.unit}" if self.unit else ""
        if self.high is None:
            accepted = f"{'>' if self.low_open else '>='} {self.low:g}{unit}"
        else:
            accepted = f"in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}]{unit}"
        raise ValueError(f"{what} must be {accepted}, got {value!r}")


POSITIVE = Limits(0.0, low_open=True)  # a factor (motor gain, mass scale, ...)
CAMERA_ROLL = Limits(-30.0, 30.0, unit="degrees")  # the camera_offset perturbation


class SMCMujocoEnv(MujocoEnv, EzPickle):
    """Base class of every SMC task (one subclass per task module)."""

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"],
    }

    # ---- what a task declares -------------------------------------------------------
    obs_modes: ClassVar[tuple[str, ...]] = ("state", "pixels", "dict")
    perturbations: ClassVar[dict[str, str]] = {}  # name -> what it does (documented)
    perturbation_limits: ClassVar[dict[str, Limits]] = {}  # name -> its accepted values (checked at reset)
    extra_reset_options: ClassVar[dict[str, str]] = {}  # other accepted reset options
    qualitative_thresholds: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.0)
    success_hold_steps: ClassVar[int] = 1
    observation_camera: ClassVar[str] = "observer"
    observation_geom_groups: ClassVar[tuple[int, ...]] = ()  # geom groups drawn in pixel observations only (beyond 0-2)
    perturbed_model_fields: ClassVar[tuple[str, ...]] = ()  # model arrays restored on reset
    task_error_unit: ClassVar[str] = ""
    default_episode_steps: ClassVar[int] = 1  # the length registered as max_episode_steps
    image_size_default: ClassVar[int | None] = None  # camera tasks: the image size in every obs mode (features are its pixels)
    bandit_horizon: ClassVar[int | None] = None  # the bandit's trajectory length, where not the episode's (one saccade)
    # For obs_mode="goal": the observation_structure parts that are the achieved and the desired goal.
    goal_parts: ClassVar[tuple[str, str] | None] = None
    # Parts that carry the desired goal in another form (the target's world position beside its
    # pixel): left out of the goal observation's "observation", so that a relabelled goal is not
    # contradicted by what the policy sees.
    goal_hidden_parts: ClassVar[tuple[str, ...]] = ()
    # Labeled images for auxiliary vision losses (smc_envs.datasets.labeled_images): the object
    # classes, and whether objects of class 0 are the red target (kept red under randomisation).
    label_classes: ClassVar[tuple[str, ...]] = ()
    label_target_red: ClassVar[bool] = False
    # The observation_structure parts that are the poses of the task-relevant objects: the true task
    # state z a variational policy conditions on in training (thesis 4.4; smc_agents.EMGuidedRL).
    object_state_parts: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        *,
        xml_file: str,
        frame_skip: int,
        obs_mode: str,
        reward_mode: str,
        episode_steps: int | None,
        reset_noise_scale: float,
        render_mode: str | None,
        width: int | None,
        height: int | None,
        render_kwargs: dict[str, Any],
    ) -> None:
        if obs_mode not in self.obs_modes:
            raise ValueError(f"obs_mode={obs_mode!r} is not supported by {type(self).__name__}; accepted values: {self.obs_modes}")
        if reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode={reward_mode!r} is not accepted; accepted values: {REWARD_MODES}")
        unknown = sorted(set(render_kwargs) - set(RENDER_KWARGS))
        if unknown:
            accepted = sorted(set(inspect.signature(type(self).__init__).parameters) - {"self", "kwargs"} | set(RENDER_KWARGS))
            raise TypeError(f"{type(self).__name__} got unknown keyword argument(s) {unknown}; accepted: {accepted}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not accepted; accepted values: {self.metadata['render_modes']} or None")
        if obs_mode == "goal" and reward_mode != "dense":
            raise ValueError(f"obs_mode='goal' needs reward_mode='dense' (its reward is the dense reward's goal terms), "
                             f"got reward_mode={reward_mode!r}; accepted values: ('dense',)")
        if render_mode == "human":
            reason = human_render_unavailable()
            if reason is not None:
                raise RuntimeError(f"render_mode='human' opens a window, which cannot work here: {reason}. "
                                   "Use render_mode='rgb_array' (e.g. with gymnasium.wrappers.RecordVideo), "
                                   "or run with a display and MUJOCO_GL unset or 'glfw'.")
        if not (isinstance(frame_skip, (int, np.integer)) and frame_skip >= 1):
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        if episode_steps is not None and not (isinstance(episode_steps, (int, np.integer)) and episode_steps >= 1):
            raise ValueError(f"episode_steps must be an integer >= 1 or None, got {episode_steps!r}")
        if not reset_noise_scale >= 0:
            raise ValueError(f"reset_noise_scale must be >= 0, got {reset_noise_scale!r}")
        uses_pixels = obs_mode in ("pixels", "dict")
        default_size = self.image_size_default or (64 if uses_pixels else 480)
        width = default_size if width is None else int(width)
        height = default_size if height is None else int(height)
        if width < 1 or height < 1:
            raise ValueError(f"width and height must be positive, got {width}x{height}")

        self.obs_mode = obs_mode
        self.reward_mode = reward_mode
        self._episode_steps_arg = None if episode_steps is None else int(episode_steps)
        self._time_limit: int | None = None  # the TimeLimit's max_episode_steps, told by EpisodeLengthFromTimeLimit
        self.state_dim = sum(self.observation_structure.values())
        self._reset_noise_scale = float(reset_noise_scale)
        self._obs_renderer: CameraRenderer | None = None

        path = resolve_asset_path(xml_file)
        try:
            MujocoEnv.__init__(
                self,
                path,
                int(frame_skip),
                observation_space=None,
                render_mode=render_mode,
                width=width,
                height=height,
                **render_kwargs,
            )
        except ValueError as error:  # MuJoCo's XML parser and compiler errors
            raise ValueError(f"xml_file {xml_file!r} could not be loaded by MuJoCo: {error}") from error
        self.metadata = {**self.metadata, "render_fps": int(np.round(1.0 / self.dt))}
        if render_kwargs.get("camera_name") is not None:
            check_camera_name(self.model, render_kwargs["camera_name"])
        camera_id = render_kwargs.get("camera_id")
        if camera_id is not None and not (isinstance(camera_id, (int, np.integer)) and -1 <= camera_id < self.model.ncam):
            raise ValueError(f"camera_id={camera_id!r} is not a camera of this model; accepted values: -1 (the free camera) "
                             f"to {self.model.ncam - 1}")
        self.xml_file = xml_file

        try:
            self._setup_task()
        except KeyError as error:
            raise ValueError(f"xml_file {xml_file!r} lacks an element {type(self).__name__} needs: {error}") from error

        self._nominal_model = {name: getattr(self.model, name).copy() for name in self.perturbed_model_fields}
        self._warning_counts = self.data.warning.number  # a view of mjData's counters (read every step)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.action_dim,), dtype=np.float32)
        self.observation_space = self._build_observation_space()
        self._step_count = 0
        self._final_step = self.episode_steps
        self._success_streak = 0
        self._schedule: list[tuple[int, str, float]] = []
        self._perturbation_active = False
        self._last_state = np.zeros(self.state_dim)
        self._last_obs: Any = None
        # Set by BanditEnv during a rollout: step returns None for the observation (images
        # are rendered only once, after the rollout's last step); see `observe`.
        self._defer_observation = False
        self._stable_data: mujoco.MjData | None = None  # mjData before a deferred step (made at the first)

    # ---- task hooks (override in a task) -----------------------------------------------
    action_dim: int = 0
    # Gymnasium v5's meaning: part name -> number of elements of the state observation, in
    # order (set by the task before SMCMujocoEnv.__init__; state_dim is their sum).
    observation_structure: dict[str, int]

    def _setup_task(self) -> None:
        """Look up model ids, read nominal parameters. KeyErrors become a clear xml_file error."""

    def reset_model(self) -> None:
        """Set the task's initial state (qpos/qvel, goal, partner), using self.np_random."""
        raise NotImplementedError

    def _simulate(self, action: np.ndarray) -> None:
        """Apply the (clipped) action and advance the physics by one control step."""
        raise NotImplementedError

    def _after_simulation(self) -> None:
        """Advance task-level state after the physics step (goals, partner, distractors)."""

    def _state_obs(self) -> np.ndarray:
        """The state observation vector (float64, shape (state_dim,))."""
        raise NotImplementedError

    def _features_obs(self) -> np.ndarray:
        """The feature observation, for tasks that list "features" in obs_modes."""
        raise NotImplementedError

    def dense_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        """Weighted, signed dense reward terms from state observations.

        Written with arithmetic operators, `abs`, `.sum(-1)`, `.clip` and `safe_norm` only, so
        one function serves numpy (one transition, in `step`) and torch (batched, in `task_cost`).
        """
        raise NotImplementedError

    def goal_reward_terms(self, achieved_goal: Any, desired_goal: Any) -> dict[str, Any]:
        """The dense reward terms that depend on the goal, from batched goals (tasks with goal_parts).

        With obs_mode="goal" they are the whole reward (and `compute_reward`); `dense_reward_terms`
        uses them too, so the goal terms are written once.
        """
        raise NotImplementedError

    def _task_error(self, state: np.ndarray) -> float:
        """The task error in physical units (task_error_unit), from the state observation."""
        raise NotImplementedError

    def _success_condition(self, state: np.ndarray, task_error: float) -> bool:
        """Whether the task is solved at this instant (is_success needs it held)."""
        raise NotImplementedError

    def _terminated(self, state: np.ndarray) -> bool:
        """Task failure that ends the episode (ball off the plank, ...)."""
        return False

    def _qualitative(self, state: np.ndarray, task_error: float) -> int:
        """The qualitative category (3 excellent .. 0 bad): by default the task error against `qualitative_thresholds`."""
        return qualitative_category(task_error, self.qualitative_thresholds)

    def _terminal_reward(self, task_error: float) -> float:
        """The reward of reward_mode="terminal", given on the last step: minus the task error."""
        return -task_error

    def _task_state(self, state: np.ndarray) -> np.ndarray:
        """The full low-dimensional task state z."""
        return state

    def _extra_info(self, state: np.ndarray) -> dict[str, Any]:
        """Task-specific entries of info."""
        return {}

    def _apply_perturbation(self, name: str, value: float) -> None:
        """Change the model or the task for perturbation `name`."""
        raise NotImplementedError

    def _apply_reset_option(self, name: str, value: Any) -> None:
        """Handle one of extra_reset_options (after reset_model)."""
        raise NotImplementedError

    def labeled_objects(self) -> list[tuple[int, int, np.ndarray]]:
        """Tasks with `label_classes`: (class index, body id, centre in the world) of each object labeled in this scene."""
        raise NotImplementedError(f"{type(self).__name__} labels no objects (its label_classes is empty)")

    def labeled_geoms(self, body: int) -> np.ndarray:
        """The geoms that make labeled object `body` in the images (recoloured and segmented): by default all the body's."""
        return np.flatnonzero(self.model.geom_bodyid == body)

    def _finish_reset(self) -> None:
        """Last changes to the initial state, after the reset options and the perturbations due at step 0."""

    @property
    def goal(self) -> np.ndarray:
        """The current goal (target configuration, set-point) the task error is measured against."""
        raise NotImplementedError

    def do_simulation(self, ctrl: np.ndarray, n_frames: int) -> None:
        """Set the controls and advance `n_frames` MuJoCo steps.

        Unlike Gymnasium's MujocoEnv this skips the extra `mj_rnePostConstraint` after the step:
        no SMC observation reads `cacc`/`cfrc_*`, and force sensors are computed inside `mj_step`.
        """
        if np.shape(ctrl) != (self.model.nu,):
            raise ValueError(f"ctrl has shape {np.shape(ctrl)}; expected ({self.model.nu},)")
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=n_frames)

    # ---- observation ---------------------------------------------------------------------
    @property
    def observation_slices(self) -> dict[str, slice]:
        """Where each part of `observation_structure` lies in the state observation."""
        slices, start = {}, 0
        for name, size in self.observation_structure.items():
            slices[name] = slice(start, start + size)
            start += size
        return slices

    def _build_observation_space(self) -> spaces.Space:
        state_space = spaces.Box(-np.inf, np.inf, shape=(self.state_dim,), dtype=np.float64)
        pixel_space = spaces.Box(0, 255, shape=(self.height, self.width, 3), dtype=np.uint8)
        if self.obs_mode == "state":
            return state_space
        if self.obs_mode == "pixels":
            return pixel_space
        if self.obs_mode == "features":
            return spaces.Box(-np.inf, np.inf, shape=self._features_obs_shape(), dtype=np.float64)
        if self.obs_mode == "goal":
            sample = self._goal_obs(np.zeros(self.state_dim))
            return spaces.Dict({key: spaces.Box(-np.inf, np.inf, shape=part.shape, dtype=np.float64) for key, part in sample.items()})
        parts = {"state": state_space, "pixels": pixel_space}
        if "features" in self.obs_modes:
            parts["features"] = spaces.Box(-np.inf, np.inf, shape=self._features_obs_shape(), dtype=np.float64)
        return spaces.Dict(parts)

    def _features_obs_shape(self) -> tuple[int, ...]:
        raise NotImplementedError

    def _goal_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The GoalEnv observation: the state without the desired goal (and `goal_hidden_parts`), the achieved and the desired goal."""
        slices = self.observation_slices
        achieved, desired = (slices[name] for name in self.goal_parts)
        rest = np.ones(self.state_dim, dtype=bool)
        for name in (self.goal_parts[1], *self.goal_hidden_parts):
            rest[slices[name]] = False
        return {"observation": state[rest], "achieved_goal": state[achieved].copy(), "desired_goal": state[desired].copy()}

    @property
    def observation_renderer(self) -> CameraRenderer:
        """The renderer of `observation_camera` at the observation size (made on first use, closed with the env)."""
        if self._obs_renderer is None:
            self._obs_renderer = CameraRenderer(self.model, self.height, self.width, self.observation_camera, self.observation_geom_groups)
        return self._obs_renderer

    def _pixels(self) -> np.ndarray:
        """A camera image from `observation_camera`, rendered with a lean scene."""
        renderer = self.observation_renderer
        renderer.update(self.data)
        return renderer.rgb()

    def _get_obs(self, state: np.ndarray) -> Any:
        if self.obs_mode == "state":
            return state
        if self.obs_mode == "pixels":
            return self._pixels()
        if self.obs_mode == "features":
            return self._features_obs()
        if self.obs_mode == "goal":
            return self._goal_obs(state)
        obs = {"state": state, "pixels": self._pixels()}
        if "features" in self.obs_modes:
            obs["features"] = self._features_obs()
        return obs

    def observe(self) -> Any:
        """The observation of the current state, as `step` returns it, made now (it becomes the last observation)."""
        self._last_obs = self._get_obs(self._last_state)
        return self._last_obs

    # ---- the Gymnasium API ---------------------------------------------------------------
    def _check_action(self, action: Any) -> np.ndarray:
        """Reject wrong shapes and non-finite values; clip to the action space."""
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"action must be numeric with shape {self.action_space.shape}, got {action!r}") from error
        if action.shape != self.action_space.shape:
            raise ValueError(f"Action dimension mismatch. Expected {self.action_space.shape}, found {action.shape}: "
                             f"{type(self).__name__} takes one action of shape {self.action_space.shape} per step, in [-1, 1]")
        if not math.isfinite(action @ action) and not np.isfinite(action.ravel()).all():  # the dot product is the fast check
            raise ValueError(f"action contains NaN or infinite values: {action}; expected finite values in [-1, 1]")
        return np.minimum(np.maximum(action, -1.0), 1.0)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = self._check_action(action)
        if self._schedule:
            self._apply_due_perturbations()
        if self._defer_observation:  # the image of the state before this step is not made yet: keep it, in case this step blows up
            if self._stable_data is None:
                self._stable_data = mujoco.MjData(self.model)
            mujoco.mj_copyData(self._stable_data, self.model, self.data)  # all of it: the image reads mj_step's kinematics
        self._simulate(action)
        self._step_count += 1

        # MuJoCo resets mjData itself when the integration blows up (bad qacc/qpos/qvel) and
        # counts a warning; mj_resetData clears the counters, so any count means this episode.
        counts = self._warning_counts
        unstable = bool(counts[_BADQACC] or counts[_BADQPOS] or counts[_BADQVEL])
        if unstable:
            state = self._last_state.copy()
            if self._defer_observation:  # the last stable step's observation was deferred: make it from its state
                mujoco.mj_copyData(self.data, self.model, self._stable_data)
                self._last_obs = self._get_obs(state)
            obs = {k: v.copy() for k, v in self._last_obs.items()} if isinstance(self._last_obs, dict) else self._last_obs.copy()
        else:
            self._after_simulation()
            state = self._state_obs()
            obs = None if self._defer_observation else self._get_obs(state)

        error = float(self._task_error(state))
        terminated = unstable or self._terminated(state)
        final = terminated or self._step_count == self._final_step
        if self.obs_mode == "goal":  # a function of the goals alone, so that HER can recompute it
            terms = self.goal_reward_terms(obs["achieved_goal"], obs["desired_goal"])
        elif self.reward_mode == "dense":
            terms = self.dense_reward_terms(self._last_state, action, state)
        elif self.reward_mode == "terminal":
            terms = {"terminal": self._terminal_reward(error) if final else 0.0}
        else:
            terms = {"qualitative": float(self._qualitative(state, error)) if final else 0.0}
        info = {"reward_" + name: float(value) for name, value in terms.items()}
        reward = sum(info.values())

        solved = not unstable and self._success_condition(state, error)
        self._success_streak = self._success_streak + 1 if solved else 0
        info.update(self._common_info(state, error, unstable))
        self._last_state = state
        if obs is not None:
            self._last_obs = obs
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(terminated), False, info

    # ---- the episode's length --------------------------------------------------------------
    @property
    def episode_steps(self) -> int:
        """Control steps per episode: the terminal reward comes on this step.

        The `episode_steps` argument when given; else the `max_episode_steps` of the TimeLimit
        that `gymnasium.make` put around the task (it tells the task through
        `set_time_limit` at every reset); else the task's own `default_episode_steps`.
        """
        if self._episode_steps_arg is not None:
            return self._episode_steps_arg
        return self._time_limit if self._time_limit is not None else self.default_episode_steps

    def set_time_limit(self, max_episode_steps: int | None) -> None:
        """Record the episode length a TimeLimit wrapper enforces (None: no TimeLimit).

        Raises a ValueError if an explicit `episode_steps` disagrees with it: the terminal
        reward would otherwise come on a step that is not the episode's last.
        """
        explicit = self._episode_steps_arg
        if max_episode_steps is not None and explicit is not None and explicit != max_episode_steps:
            raise ValueError(
                f"episode_steps={explicit} but the TimeLimit ends episodes after max_episode_steps={max_episode_steps}: "
                "the terminal reward would not come on the last step. Give only max_episode_steps "
                "(episode_steps=None follows it) or the same value to both."
            )
        self._time_limit = None if max_episode_steps is None else int(max_episode_steps)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        schedule, extra = self._parse_reset_options(options)
        gym.Env.reset(self, seed=seed)  # seeds self.np_random
        self._step_count = 0
        self._final_step = self.episode_steps  # read once per episode: the TimeLimit's length is set before reset
        self.reset_model_parameters()
        mujoco.mj_resetData(self.model, self.data)
        self.reset_model()
        self._success_streak = 0
        self._schedule = schedule
        for name, value in extra.items():
            self._apply_reset_option(name, value)
        self._apply_due_perturbations()
        self._finish_reset()
        mujoco.mj_forward(self.model, self.data)  # sensors included: the first observation is physical
        self._last_state = self._state_obs()
        self._last_obs = self._get_obs(self._last_state)
        return self._last_obs, self._get_reset_info()

    def _get_reset_info(self) -> dict[str, Any]:
        return self._common_info(self._last_state, float(self._task_error(self._last_state)), False)

    def _common_info(self, state: np.ndarray, error: float, unstable: bool) -> dict[str, Any]:
        info = {
            "is_success": self._success_streak >= self.success_hold_steps,
            "task_error": error,
            "qualitative_reward": self._qualitative(state, error),
            "task_state": self._task_state(state),
            "sim_unstable": bool(unstable),
            "perturbation_active": self._perturbation_active,
        }
        info.update(self._extra_info(state))
        return info

    def render(self) -> Any:
        """Gymnasium's `render`, with depth images (`"depth_array"`, `"rgbd_tuple"`) in metres along the optical axis.

        Gymnasium's own MuJoCo envs return MuJoCo's raw (reverse-Z) depth buffer there.
        """
        frame = super().render()
        if self.render_mode == "depth_array":
            return metric_depth(frame, self.model)
        if self.render_mode == "rgbd_tuple":
            return frame[0], metric_depth(frame[1], self.model)
        return frame

    def close(self) -> None:
        if self._obs_renderer is not None:
            self._obs_renderer.close()
            self._obs_renderer = None
        super().close()

    # ---- perturbations -------------------------------------------------------------------
    def _parse_reset_options(self, options: dict[str, Any] | None) -> tuple[list[tuple[int, str, float]], dict[str, Any]]:
        """Split reset options into a perturbation schedule and the task's other options.

        A perturbation is given as a number (in effect from the start) or as
        `{"value": number, "start_step": k}` (in effect from the k-th step on, 0-based).
        """
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        accepted = sorted(set(self.perturbations) | set(self.extra_reset_options))
        schedule, extra = [], {}
        for name, spec in options.items():
            if name in self.extra_reset_options:
                extra[name] = spec
                continue
            if name not in self.perturbations:
                raise ValueError(f"unknown reset option {name!r} for {type(self).__name__}; accepted: {accepted}")
            if isinstance(spec, dict):
                bad = sorted(set(spec) - {"value", "start_step"})
                if bad or "value" not in spec:
                    raise ValueError(f"perturbation {name!r} must be a number or a dict with 'value' and optional 'start_step', got {spec!r}")
                value, start = spec["value"], spec.get("start_step", 0)
            else:
                value, start = spec, 0
            if not (isinstance(start, (int, np.integer)) and start >= 0):
                raise ValueError(f"start_step of perturbation {name!r} must be an integer >= 0, got {start!r}")
            self._check_perturbation_value(name, value)
            schedule.append((int(start), name, value))
        return sorted(schedule, key=lambda item: item[0]), extra

    def _check_perturbation_value(self, name: str, value: Any) -> None:
        """A finite number within the task's `perturbation_limits` (tasks add checks that limits cannot say)."""
        if not (isinstance(value, (int, float, np.integer, np.floating)) and np.isfinite(value)):
            raise ValueError(f"perturbation {name!r} needs a finite number, got {value!r}")
        if name in self.perturbation_limits:
            self.perturbation_limits[name].check(f"perturbation {name!r}", value)

    def _apply_due_perturbations(self) -> None:
        while self._schedule and self._schedule[0][0] <= self._step_count:
            _, name, value = self._schedule.pop(0)
            self._apply_perturbation(name, value)
            self._perturbation_active = True

    def reset_model_parameters(self) -> None:
        """Restore every model array a perturbation may have changed."""
        for name, nominal in self._nominal_model.items():
            np.copyto(getattr(self.model, name), nominal)
        self._perturbation_active = False

    # ---- the goal-conditioned interface (gymnasium-robotics GoalEnv) ---------------------------
    # compute_reward / compute_terminated / compute_truncated exist only with obs_mode="goal":
    # SB3 and gymnasium-robotics tools take any env that has compute_reward for a goal env.
    def _goal_method(self, name: str) -> Callable[..., Any]:
        if self.obs_mode != "goal":
            raise AttributeError(f"{name} exists only with obs_mode='goal' (this env has obs_mode={self.obs_mode!r})")
        return getattr(self, f"_{name}")

    @property
    def compute_reward(self) -> Callable[[Any, Any, Any], Any]:
        """`compute_reward(achieved_goal, desired_goal, info)`, with obs_mode="goal" only (see `_compute_reward`)."""
        return self._goal_method("compute_reward")

    @property
    def compute_terminated(self) -> Callable[[Any, Any, Any], Any]:
        """`compute_terminated(achieved_goal, desired_goal, info)`, with obs_mode="goal" only."""
        return self._goal_method("compute_terminated")

    @property
    def compute_truncated(self) -> Callable[[Any, Any, Any], Any]:
        """`compute_truncated(achieved_goal, desired_goal, info)`, with obs_mode="goal" only."""
        return self._goal_method("compute_truncated")

    def _compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """The obs_mode="goal" reward for (possibly relabelled) goals: the goal terms of the dense reward.

        A function of the goals alone (`info` is not read): SB3's HerReplayBuffer passes empty
        infos unless `copy_info_dict=True`. Vectorised: goals of shape (..., goal_dim) give
        rewards of shape (...); with the step's own goals it equals the step's reward exactly.
        """
        terms = self.goal_reward_terms(np.asarray(achieved_goal, dtype=np.float64), np.asarray(desired_goal, dtype=np.float64))
        total = sum(terms.values())
        return float(total) if np.ndim(total) == 0 else total

    def _compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Termination for given goals: neither goal ends an episode; an unstable simulation does (`info["sim_unstable"]`)."""
        if isinstance(info, dict):
            return bool(info.get("sim_unstable", False))
        return np.array([bool(entry.get("sim_unstable", False)) for entry in np.ravel(np.asarray(info, dtype=object))]).reshape(np.shape(info))

    def _compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Truncation for given goals: never from the goals (the TimeLimit truncates)."""
        if isinstance(info, dict):
            return False
        return np.zeros(np.shape(np.asarray(info, dtype=object)), dtype=bool)

    # ---- model-based contract --------------------------------------------------------------
    def task_cost(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """Batched, differentiable cost of transitions: minus the dense reward.

        Takes state observations (the `"state"` part in dict mode) of shape (..., state_dim)
        and actions of shape (..., action_dim); returns shape (...). Actions are clipped
        to [-1, 1] as `step` does. The gradient is finite everywhere (the goal included).
        With `obs_mode="features"`, a task whose features carry everything its reward reads
        (`features_reward_terms`, HandEyeReach) takes feature observations instead, so a
        model-based agent can learn and plan on the features alone. A task may add
        `task_cost_gradient(obs, action, next_obs)`: the same cost in numpy with its gradients
        with respect to the three, in closed form (ArmDynamics and BallBalance have it); planners
        use it when it is there and torch's autograd on `task_cost` when it is not.
        """
        import torch  # here, not at module level: `import smc_envs` stays light

        if self.obs_mode == "features" and not self.has_features_cost:
            raise ValueError(f"task_cost takes state observations, and {type(self).__name__}'s features do not carry its reward; "
                             "make the env with obs_mode='state' or 'dict' to plan on its state")
        obs, action, next_obs = (torch.as_tensor(x, dtype=torch.float64) for x in (obs, action, next_obs))
        reward_terms = self.features_reward_terms if self.obs_mode == "features" else self.dense_reward_terms
        terms = reward_terms(obs, action.clip(-1.0, 1.0), next_obs)
        return -sum(terms.values())

    @property
    def has_features_cost(self) -> bool:
        """Whether `task_cost` can take feature observations (the task defines `features_reward_terms`)."""
        return type(self).features_reward_terms is not SMCMujocoEnv.features_reward_terms

    def features_reward_terms(self, obs: Any, action: Any, next_obs: Any) -> dict[str, Any]:
        """The dense reward terms from feature observations, for tasks whose features carry what the reward reads."""
        raise NotImplementedError
