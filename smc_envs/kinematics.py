"""Inverse kinematics shared by the arms: damped least squares on a scratch MjData, written once.

`solve_ik` moves a point of the model (a site, a body's origin or a geom's centre) to a world
position, optionally turning axes of a body's frame along world directions, by changing the
angles of some hinge or slide joints within their ranges. It never touches a simulation's
data: it works on a scratch `MjData` (its own, or one the caller keeps for speed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

POINT_KINDS = ("site", "body", "geom")


def _resolve(model: mujoco.MjModel, point: tuple[str, int | str]) -> tuple[str, int]:
    """(kind, id) of `point` = (kind, id or name), kind one of POINT_KINDS."""
    kind, which = point
    if kind not in POINT_KINDS:
        raise ValueError(f"point kind must be one of {POINT_KINDS}, got {kind!r}")
    index = getattr(model, kind)(which).id if isinstance(which, str) else int(which)
    return kind, index


def point_position(model: mujoco.MjModel, data: mujoco.MjData, point: tuple[str, int | str]) -> np.ndarray:
    """The world position of `point` (a ("site" | "body" | "geom", id or name) pair) in forward-computed `data`."""
    kind, index = _resolve(model, point)
    table = {"site": data.site_xpos, "body": data.xpos, "geom": data.geom_xpos}[kind]
    return table[index].copy()


def solve_ik(
    model: mujoco.MjModel,
    qpos0: np.ndarray,
    point: tuple[str, int | str],
    joint_ids: Sequence[int],
    target_position: np.ndarray,
    axes: Mapping[int, np.ndarray] | None = None,
    axes_body: int | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    free_direction: np.ndarray | None = None,
    iterations: int = 300,
    damping: float = 0.05,
    tolerance: float = 1e-5,
    data: mujoco.MjData | None = None,
) -> tuple[np.ndarray, float]:
    """Angles of joints `joint_ids` that put `point` at `target_position` (world, m), by damped least squares.

    Args:
        model: the model (only its kinematics are used).
        qpos0: the full configuration (model.nq) the search starts from; the joints not in
            `joint_ids` stay at its values.
        point: the point to move: ("site" | "body" | "geom", id or name); a body's point is its origin.
        joint_ids: the joints that move (hinge or slide: one coordinate each), in the order of the returned angles.
        target_position: where the point should go (world, m).
        axes: optional {axis of `axes_body`'s frame (0: x, 1: y, 2: z): world direction it should point along};
            axes left out are free.
        axes_body: the body whose frame `axes` refers to (needed with `axes`).
        bounds: (low, high) of the joints' angles (default: the joints' ranges; unlimited joints are free).
        free_direction: a world direction along which the point may end anywhere: the position error is then
            measured across it, so the point goes onto the line through `target_position` along it (a camera's
            ray through a target: the point then covers the target in the image, at whatever depth).
        iterations: the most Gauss-Newton steps.
        damping: the damping of the least-squares steps.
        tolerance: stop once the error is below this.
        data: a scratch MjData of `model` to work on (default: a new one); its qpos is overwritten.

    Returns:
        The angles (clipped to `bounds` at every step) and the remaining error: the position error (m;
        across `free_direction` where given) plus the axes' angle errors (rad).
    """
    joints = np.asarray(joint_ids, dtype=np.int64)
    if not np.isin(model.jnt_type[joints], (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))).all():
        raise ValueError("solve_ik moves hinge and slide joints only")
    qpos_adr, dof_adr = model.jnt_qposadr[joints], model.jnt_dofadr[joints]
    if bounds is None:
        limited = model.jnt_limited[joints].astype(bool)
        low = np.where(limited, model.jnt_range[joints, 0], -np.inf)
        high = np.where(limited, model.jnt_range[joints, 1], np.inf)
    else:
        low, high = (np.asarray(bound, dtype=np.float64) for bound in bounds)
    directions = {} if axes is None else {int(k): np.asarray(v, dtype=np.float64) / np.linalg.norm(v) for k, v in axes.items()}
    if directions and axes_body is None:
        raise ValueError("axes need axes_body: the body whose frame they refer to")
    kind, index = _resolve(model, point)
    scratch = mujoco.MjData(model) if data is None else data
    scratch.qpos[:] = qpos0
    angles = np.clip(np.asarray(qpos0, dtype=np.float64)[qpos_adr], low, high)
    target = np.asarray(target_position, dtype=np.float64)
    positions = {"site": scratch.site_xpos, "body": scratch.xpos, "geom": scratch.geom_xpos}[kind]
    jacobian_of = {"site": mujoco.mj_jacSite, "body": mujoco.mj_jacBody, "geom": mujoco.mj_jacGeom}[kind]
    across = None
    if free_direction is not None:
        along = np.asarray(free_direction, dtype=np.float64) / np.linalg.norm(free_direction)
        across = np.eye(3) - np.outer(along, along)  # projects out the free direction
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    error = np.inf
    for _ in range(iterations):
        scratch.qpos[qpos_adr] = angles
        mujoco.mj_kinematics(model, scratch)
        mujoco.mj_comPos(model, scratch)
        residuals = [target - positions[index]]
        jacobian_of(model, scratch, jacp, jacr, index)
        rows = [jacp[:, dof_adr]]
        if across is not None:
            residuals[0], rows[0] = across @ residuals[0], across @ rows[0]
        frame = scratch.xmat[axes_body].reshape(3, 3) if directions else None
        for axis, direction in directions.items():
            residuals.append(np.cross(frame[:, axis], direction))  # the small rotation that turns the axis onto the direction
            rows.append(jacr[:, dof_adr])
        residual, jacobian = np.concatenate(residuals), np.vstack(rows)
        error = float(np.linalg.norm(residuals[0]) + sum(
            math.acos(min(max(frame[:, axis] @ direction, -1.0), 1.0)) for axis, direction in directions.items()))
        if error < tolerance:
            break
        step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping**2 * np.eye(len(residual)), residual)
        angles = np.clip(angles + step, low, high)
    return angles, error
