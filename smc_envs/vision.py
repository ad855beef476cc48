"""Camera and vision pieces shared by every camera task: written once, used by each.

- `CameraRenderer`: one offscreen renderer per env for its observation camera, with the
  scene kept lean (no shadows, reflections or skybox: they dominate software-rendering
  time), giving colour, metric depth and segmentation images of the same scene update.
- `PinholeCamera`: a named MuJoCo camera's intrinsics and pose; projects world points to
  pixels and back-projects pixels with their depth; `observe_point` adds whether a point is
  in view and not occluded (the `features` observations).
- `CameraHead`: the shared pan-tilt head (`assets/camera_head.xml`): its joints and servos.
- `LogPolarRetina`: the retinal (log-polar) mapping with OpenCV's `warpPolar`, its
  inverse, and the same mapping for pixel coordinates both ways.
- `camera_flow`: the ground-truth pixel displacement a camera move causes in a static
  scene, from metric depth and the two camera poses, in plain or retinal coordinates.
- `metric_depth`: an OpenGL depth buffer (Gymnasium's raw `depth_array`) in metres along the optical axis.
- `match_flow_samples`: forward-model samples `(pixel position, command) -> displacement`
  from OpenCV feature matches between two images.

Image coordinates follow OpenCV: `u` is the column, `v` the row (downwards), pixel centres
at integers, so the principal point of a `W x H` image is `((W - 1) / 2, (H - 1) / 2)`.
A MuJoCo camera looks along its local -z axis with +y up.

OpenCV is imported when a retina or a feature match is first used, not with this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

LEAN_FLAGS = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX)
DETECTORS = ("orb", "sift")


def camera_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """Every named camera of a model, in id order."""
    return tuple(model.camera(i).name for i in range(model.ncam))


def check_camera_name(model: mujoco.MjModel, name: str, argument: str = "camera_name") -> int:
    """The id of camera `name`; a ValueError naming `argument` and the model's cameras if there is none."""
    names = camera_names(model)
    if name not in names:
        raise ValueError(f"{argument}={name!r} is not a camera of this model; accepted values: {names}")
    return names.index(name)


class CameraRenderer:
    """Offscreen colour, depth and segmentation images of one camera, shadows, reflections and skybox off.

    `update(data)` builds the scene once; `rgb()`, `depth()` and `segmentation()` then render
    it in each mode. Geom groups 0-2 are drawn (MuJoCo's default) plus `extra_geom_groups`.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, camera: str | int, extra_geom_groups: tuple[int, ...] = ()) -> None:
        self.model, self.camera = model, camera
        self._renderer = mujoco.Renderer(model, height, width)
        for flag in LEAN_FLAGS:
            self._renderer.scene.flags[flag] = 0
        self._option = mujoco.MjvOption()
        for group in extra_geom_groups:
            self._option.geomgroup[group] = 1

    def update(self, data: mujoco.MjData) -> None:
        self._renderer.update_scene(data, camera=self.camera, scene_option=self._option)

    def rgb(self) -> np.ndarray:
        """uint8 (H, W, 3) image of the last `update`."""
        return self._renderer.render()

    def depth(self) -> np.ndarray:
        """float32 (H, W) metric depth along the optical axis (m) of the last `update`."""
        self._renderer.enable_depth_rendering()
        try:
            return self._renderer.render()
        finally:
            self._renderer.disable_depth_rendering()

    def segmentation(self) -> np.ndarray:
        """int32 (H, W) geom id of each pixel of the last `update` (-1 where no geom is seen)."""
        self._renderer.enable_segmentation_rendering()
        try:
            ids = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        return np.where(ids[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), ids[..., 0], -1).astype(np.int32)

    def close(self) -> None:
        self._renderer.close()


def metric_depth(depth_buffer: np.ndarray, model: mujoco.MjModel) -> np.ndarray:
    """A perspective camera's OpenGL depth buffer (0 at the near plane, 1 at the far) in metres along the optical axis.

    That buffer is what Gymnasium's `render_mode="depth_array"` reads raw; the clipping planes
    are `model.vis.map.znear` and `zfar` times `model.stat.extent`, as MuJoCo renders with them.
    Precision falls with distance (the buffer is float32 and hyperbolic in depth).
    """
    extent = model.stat.extent
    near, far = model.vis.map.znear * extent, model.vis.map.zfar * extent
    buffer = np.asarray(depth_buffer, dtype=np.float64)
    return (near * far / (far - buffer * (far - near))).astype(np.float32)


@dataclass(frozen=True)
class CameraPose:
    """Where a camera is: its position and its world-from-camera rotation (columns: camera axes in world)."""

    position: np.ndarray
    rotation: np.ndarray


class PinholeCamera:
    """Intrinsics of a named MuJoCo camera at a given image size, and projection with its pose."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int) -> None:
        self.id = check_camera_name(model, camera) if isinstance(camera, str) else int(camera)
        self.model, self.width, self.height = model, int(width), int(height)
        self.cx, self.cy = (self.width - 1) / 2.0, (self.height - 1) / 2.0

    @property
    def focal(self) -> float:
        """Focal length in pixels (square pixels; MuJoCo's fovy is the vertical field of view), read now: fovy may be perturbed."""
        return 0.5 * self.height / math.tan(math.radians(float(self.model.cam_fovy[self.id])) / 2.0)

    def pose(self, data: mujoco.MjData) -> CameraPose:
        return CameraPose(data.cam_xpos[self.id].copy(), data.cam_xmat[self.id].reshape(3, 3).copy())

    def to_camera(self, points: np.ndarray, pose: CameraPose) -> np.ndarray:
        """World points (..., 3) in the camera frame (x right, y up, looking along -z)."""
        return (np.asarray(points, dtype=np.float64) - pose.position) @ pose.rotation

    def project(self, points: np.ndarray, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (..., 2) of world points (..., 3), and their depth along the optical axis (m; <= 0: behind)."""
        local = self.to_camera(points, pose)
        f = self.focal
        if local.ndim == 1:  # one point (every step's features): scalar arithmetic, the same bits as the array path
            depth = -local[2]
            safe = depth if depth > 1e-9 else np.nan
            return np.array((self.cx + f * local[0] / safe, self.cy - f * local[1] / safe)), depth
        depth = -local[..., 2]
        safe = np.where(depth > 1e-9, depth, np.nan)
        uv = np.stack((self.cx + f * local[..., 0] / safe, self.cy - f * local[..., 1] / safe), axis=-1)
        return uv, depth

    def backproject(self, uv: np.ndarray, depth: np.ndarray, pose: CameraPose) -> np.ndarray:
        """World points (..., 3) seen at pixels `uv` (..., 2) at metric depth `depth` (...)."""
        f = self.focal
        depth = np.asarray(depth, dtype=np.float64)
        local = np.stack(((uv[..., 0] - self.cx) * depth / f, -(uv[..., 1] - self.cy) * depth / f, -depth), axis=-1)
        return local @ pose.rotation.T + pose.position

    def in_view(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Whether projected points lie in front of the camera and inside the image (pixel centres -0.5 .. W-0.5)."""
        if np.ndim(depth) == 0:  # one point: plain comparisons (False for NaN coordinates, as in the array path)
            u, v = float(uv[0]), float(uv[1])
            return bool(depth > 0 and -0.5 <= u <= self.width - 0.5 and -0.5 <= v <= self.height - 0.5)
        with np.errstate(invalid="ignore"):
            return (depth > 0) & (uv[..., 0] >= -0.5) & (uv[..., 0] <= self.width - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] <= self.height - 0.5)

    def pixel_grid(self) -> np.ndarray:
        """(H, W, 2) pixel coordinates (u, v) of every pixel centre."""
        v, u = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
        return np.stack((u, v), axis=-1)


def occluded(model: mujoco.MjModel, data: mujoco.MjData, origin: np.ndarray, point: np.ndarray, own_geom: int) -> bool:
    """Whether the straight line from `origin` to `point` first hits a geom other than `own_geom` (the point's own)."""
    offset = np.asarray(point, dtype=np.float64) - origin
    distance = math.sqrt(offset @ offset)  # what np.linalg.norm computes for a vector, without its checks
    if distance == 0.0:
        return False
    hit = np.array([-1], dtype=np.int32)
    travelled = mujoco.mj_ray(model, data, np.asarray(origin, dtype=np.float64), offset / distance, None, 1, -1, hit)
    return bool(hit[0] >= 0 and hit[0] != own_geom and travelled < distance)


def roll_camera(model: mujoco.MjModel, camera: int, nominal_quat: np.ndarray, degrees: float) -> None:
    """Turn camera `camera` by `degrees` about its own optical axis, from its nominal orientation (a camera-offset perturbation)."""
    turn, rolled = np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(turn, np.array([0.0, 0.0, 1.0]), math.radians(degrees))
    mujoco.mju_mulQuat(rolled, np.asarray(nominal_quat, dtype=np.float64), turn)
    model.cam_quat[camera] = rolled


def observe_point(camera: PinholeCamera, model: mujoco.MjModel, data: mujoco.MjData, point: np.ndarray, own_geom: int,
                  retina: LogPolarRetina | None = None) -> tuple[np.ndarray, bool]:
    """A world point's image coordinates (retinal with `retina`) and whether the camera sees it (in view, not occluded).

    A point behind the camera has no image: its coordinates are (0, 0), not seen.
    """
    pose = camera.pose(data)
    uv, depth = camera.project(point, pose)
    if not depth > 0:
        return np.zeros(2), False
    seen = bool(camera.in_view(uv, depth)) and not occluded(model, data, pose.position, point, own_geom)
    return (retina.to_retina(uv) if retina is not None else uv), seen


class CameraHead:
    """The pan-tilt camera head of `assets/camera_head.xml` in a task's model: joints, servos, commands.

    The servos hold `command` (pan, tilt in rad); `shift` moves it by a clipped increment.
    """

    JOINTS = ("pan", "tilt")

    def __init__(self, model: mujoco.MjModel) -> None:
        self.qpos = np.array([model.joint(name).qposadr[0] for name in self.JOINTS])
        self.actuators = np.array([model.actuator(name).id for name in self.JOINTS])
        self.low, self.high = model.actuator_ctrlrange[self.actuators].T.copy()
        self.command = np.zeros(2)

    def angles(self, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.qpos].copy()

    def place(self, data: mujoco.MjData, angles: np.ndarray) -> None:
        """Put the head at rest at `angles` (qpos, the servo command; velocities are left to the caller's reset)."""
        data.qpos[self.qpos] = angles
        self.command = np.asarray(angles, dtype=np.float64).copy()
        data.ctrl[self.actuators] = self.command

    def shift(self, data: mujoco.MjData, increment: np.ndarray) -> None:
        """Move the servo command by `increment` (rad), clipped to the joint limits."""
        self.command = np.clip(self.command + increment, self.low, self.high)
        data.ctrl[self.actuators] = self.command


class LogPolarRetina:
    """The retinal mapping: OpenCV's log-polar `warpPolar` about the image centre, and its inverse.

    A retinal image has the plain image's size. Column `rho` is log-radius, row `phi` is the
    angle (OpenCV's convention: `rho = width * ln(1 + r) / ln(max_radius)`, `phi = height * angle / 2 pi`,
    with `r` the distance from the centre in pixels and the angle measured from the +u axis
    towards +v; the tests check these formulas against `warpPolar` itself). `max_radius` defaults to half the image diagonal, so the corners
    are kept. The fovea (the centre) gets most of the retinal pixels, the periphery few.
    """

    def __init__(self, width: int, height: int, max_radius: float | None = None) -> None:
        self.width, self.height = int(width), int(height)
        self.center = ((self.width - 1) / 2.0, (self.height - 1) / 2.0)
        self.max_radius = float(max_radius) if max_radius is not None else 0.5 * math.hypot(self.width, self.height)
        if not self.max_radius > 1.0:
            raise ValueError(f"max_radius must be > 1 pixel, got {self.max_radius!r}")
        self._k_rho = self.width / math.log(self.max_radius)
        self._k_phi = self.height / (2.0 * math.pi)
        self._maps: tuple[np.ndarray, np.ndarray] | None = None

    def _flags(self, nearest: bool, inverse: bool = False) -> int:
        import cv2

        flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) + cv2.WARP_POLAR_LOG + cv2.WARP_FILL_OUTLIERS
        return flags + (cv2.WARP_INVERSE_MAP if inverse else 0)

    def warp(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        """The retinal image of a plain image (bilinear, or nearest for labels and depth)."""
        import cv2

        return cv2.warpPolar(image, (self.width, self.height), self.center, self.max_radius, self._flags(nearest))

    def unwarp(self, retinal: np.ndarray, nearest: bool = False) -> np.ndarray:
        """The plain image back from a retinal one (the periphery blurred: it had few retinal pixels)."""
        import cv2

        return cv2.warpPolar(retinal, (self.width, self.height), self.center, self.max_radius, self._flags(nearest, inverse=True))

    def to_retina(self, uv: np.ndarray) -> np.ndarray:
        """Retinal coordinates (rho, phi) (..., 2) of plain pixel coordinates (u, v) (..., 2)."""
        uv = np.asarray(uv, dtype=np.float64)
        du, dv = uv[..., 0] - self.center[0], uv[..., 1] - self.center[1]
        angle = np.mod(np.arctan2(dv, du), 2.0 * np.pi)
        return np.stack((self._k_rho * np.log1p(np.hypot(du, dv)), self._k_phi * angle), axis=-1)

    def from_retina(self, rho_phi: np.ndarray) -> np.ndarray:
        """Plain pixel coordinates (u, v) (..., 2) of retinal coordinates (rho, phi) (..., 2)."""
        rho_phi = np.asarray(rho_phi, dtype=np.float64)
        radius = np.expm1(rho_phi[..., 0] / self._k_rho)
        angle = rho_phi[..., 1] / self._k_phi
        return np.stack((self.center[0] + radius * np.cos(angle), self.center[1] + radius * np.sin(angle)), axis=-1)

    def pixel_sources(self) -> np.ndarray:
        """(H, W, 2) plain coordinates that each retinal pixel samples."""
        phi, rho = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
        return self.from_retina(np.stack((rho, phi), axis=-1))

    def wrap_angle(self, displacement: np.ndarray) -> np.ndarray:
        """Retinal displacements with the angular (row) part taken the short way round, in [-H/2, H/2)."""
        wrapped = np.array(displacement, dtype=np.float64, copy=True)
        wrapped[..., 1] = np.mod(wrapped[..., 1] + self.height / 2.0, self.height) - self.height / 2.0
        return wrapped


def camera_flow(depth: np.ndarray, camera: PinholeCamera, before: CameraPose, after: CameraPose,
                retina: LogPolarRetina | None = None) -> np.ndarray:
    """Where each pixel of the `before` image moves when the camera goes from pose `before` to `after`.

    `depth` is the metric depth (H, W) of the `before` image. Returns float32 (H, W, 2): the
    displacement (du, dv) in pixels of the point each pixel sees, as if the scene were
    static (objects that move on their own are not followed: see `external_motion_mask`).
    With `retina`, pixels and displacements are retinal (d rho, d phi), the angle taken the
    short way round; each retinal pixel's depth is the plain depth at its source pixel (nearest),
    and a retinal pixel whose source lies outside the plain image (black in the retinal image)
    gets displacement 0.
    """
    if retina is None:
        uv = camera.pixel_grid()
        point_depth = np.asarray(depth, dtype=np.float64)
    else:
        uv = retina.pixel_sources()
        point_depth = retina.warp(np.asarray(depth, dtype=np.float32), nearest=True).astype(np.float64)
    moved, _ = camera.project(camera.backproject(uv, point_depth, before), after)
    if retina is None:
        return (moved - uv).astype(np.float32)
    grid = np.stack(np.meshgrid(np.arange(retina.width, dtype=np.float64), np.arange(retina.height, dtype=np.float64)), axis=-1)
    flow = retina.wrap_angle(retina.to_retina(moved) - grid)
    flow[~(point_depth > 0)] = 0.0  # retinal pixels that sample outside the plain image (black in the retinal image): no flow
    return flow.astype(np.float32)


def flow_sources(flow: np.ndarray, iterations: int = 3, angle_period: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel q of the next image, where it came from in the image the flow field belongs to.

    Solves `s + flow(s) = q` by fixed-point steps `s <- q - flow(s)`, the flow read bilinearly at
    `s` (OpenCV's remap), from `s = q - flow(q)`: exact to well under a pixel for the smooth flow
    of a camera turn. Returns float32 maps (u, v), as `cv2.remap` takes them. With
    `angle_period` (a retinal image's height) the row coordinate wraps round.
    """
    import cv2

    height, width = flow.shape[:2]
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    flow = np.ascontiguousarray(flow, dtype=np.float32)
    source_u, source_v = u - flow[..., 0], v - flow[..., 1]
    for _ in range(iterations):
        if angle_period is not None:
            source_v = np.mod(source_v, angle_period).astype(np.float32)
        at_source = cv2.remap(flow, source_u, source_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        source_u, source_v = u - at_source[..., 0], v - at_source[..., 1]
    if angle_period is not None:
        source_v = np.mod(source_v, angle_period).astype(np.float32)
    return source_u, source_v


def transport_mask(mask: np.ndarray, flow: np.ndarray, angle_period: int | None = None) -> np.ndarray:
    """A boolean mask of one image carried into the next by that image's flow field (nearest source pixel)."""
    height, width = mask.shape
    source_u, source_v = flow_sources(flow, angle_period=angle_period)
    column, row = np.rint(source_u).astype(np.int64), np.rint(source_v).astype(np.int64)
    inside = (column >= 0) & (column < width) & (row >= 0) & (row < height)
    carried = np.zeros_like(mask, dtype=bool)
    carried[inside] = mask[row[inside], column[inside]]
    return carried


@dataclass(frozen=True)
class FlowSamples:
    """Feature matches between two images as forward-model samples.

    `points` (N, 2): pixel positions in the first image; `displacements` (N, 2): where they
    moved in the second, minus `points`; `inputs` (N, 2 + k): `points` with the motor command
    (k values) appended, the forward model's input; `candidates`: matches that passed the ratio
    test, before the geometric filter.
    """

    points: np.ndarray
    displacements: np.ndarray
    inputs: np.ndarray
    candidates: int


def match_flow_samples(image_a: np.ndarray, image_b: np.ndarray, command: Any = (), detector: str = "orb",
                       ratio: float = 0.8, ransac_threshold: float = 1.5, upscale: int = 4,
                       retina: LogPolarRetina | None = None) -> FlowSamples:
    """Forward-model samples `(pixel position, command) -> displacement` from OpenCV feature matches.

    Keypoints of `detector` (`"orb"` or `"sift"`) are found in both images, upscaled `upscale`
    times first (small images such as 64x64 have too few keypoints at their own size); each
    keypoint of `image_a` is matched to its two nearest descriptors in `image_b` and kept when
    the nearest is closer than `ratio` times the second (Lowe's ratio test); the survivors are
    filtered by RANSAC on a homography (`ransac_threshold` pixels at the images' own size),
    which a camera that turns about (nearly) its optical centre obeys. Positions and
    displacements are in the images' own pixel coordinates. For retinal images pass their
    `retina`: the matches are mapped back to plain coordinates for the homography test (a turn
    is no homography in log-polar coordinates), and the displacements' angular part is taken
    the short way round. How many samples are off the true flow, per detector and image kind:
    `python benchmarks/visual_forward_model.py --matches` (docs/benchmarks.md).
    """
    import cv2

    if detector not in DETECTORS:
        raise ValueError(f"detector={detector!r} is not accepted; accepted values: {DETECTORS}")
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"ratio must be in (0, 1], got {ratio!r}")
    if not (isinstance(upscale, (int, np.integer)) and upscale >= 1):
        raise ValueError(f"upscale must be an integer >= 1, got {upscale!r}")
    image_a, image_b = (np.asarray(image, dtype=np.uint8) for image in (image_a, image_b))
    if image_a.shape != image_b.shape or image_a.ndim not in (2, 3):
        raise ValueError(f"image_a and image_b must be images of the same shape, got {image_a.shape} and {image_b.shape}")
    command = np.atleast_1d(np.asarray(command, dtype=np.float64))

    def prepare(image: np.ndarray) -> np.ndarray:
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
        return cv2.resize(gray, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_CUBIC) if upscale > 1 else gray

    if detector == "orb":
        finder, norm = cv2.ORB_create(nfeatures=500, edgeThreshold=15, patchSize=15, fastThreshold=10), cv2.NORM_HAMMING
    else:
        finder, norm = cv2.SIFT_create(), cv2.NORM_L2
    keys_a, descriptors_a = finder.detectAndCompute(prepare(image_a), None)
    keys_b, descriptors_b = finder.detectAndCompute(prepare(image_b), None)
    empty = FlowSamples(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2 + command.size)), 0)
    if descriptors_a is None or descriptors_b is None or len(keys_b) < 2:
        return empty
    pairs = cv2.BFMatcher(norm).knnMatch(descriptors_a, descriptors_b, k=2)
    good = [pair[0] for pair in pairs if len(pair) == 2 and pair[0].distance < ratio * pair[1].distance]
    if not good:
        return empty
    # Pixel centres at integers at both scales: a point x upscaled sits at upscale * x + (upscale - 1) / 2.
    offset = (upscale - 1) / 2.0
    start = (np.array([keys_a[m.queryIdx].pt for m in good]) - offset) / upscale
    end = (np.array([keys_b[m.trainIdx].pt for m in good]) - offset) / upscale
    if len(good) >= 4:
        plain_start, plain_end = (start, end) if retina is None else (retina.from_retina(start), retina.from_retina(end))
        _, inliers = cv2.findHomography(plain_start, plain_end, cv2.RANSAC, ransac_threshold)
        keep = inliers.ravel().astype(bool) if inliers is not None else np.zeros(len(good), dtype=bool)
        start, end = start[keep], end[keep]
    displacements = end - start if retina is None else retina.wrap_angle(end - start)
    inputs = np.concatenate((start, np.broadcast_to(command, (len(start), command.size))), axis=1)
    return FlowSamples(start, displacements, inputs, len(good))
