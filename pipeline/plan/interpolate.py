"""New object trajectories from the demonstrated one (the paper's spatial normalisation + Slerp).

All trajectories are ``(T, 7)`` arrays of ``T_world_part`` poses (wxyz, xyz; metres).

* :func:`interpolate_trajectory` maps the demo's endpoints onto new ones. On each
  translation axis the motion is rescaled by the affine map that sends the old
  start/end coordinates to the new ones, so a lift arc or a sideways swing keeps
  its shape. An axis along which the demo barely moved (or which would be
  stretched more than ``max_scale`` times) is not rescaled: it is shifted by a
  blend of the start and end offsets instead, so nothing divides by ~0.
  Orientations keep the demo's own rotation and are corrected by a world-frame
  rotation Slerped from the start correction to the end correction.
* :func:`replay_trajectory` is the ablation without interpolation: the demo motion
  moved rigidly to the new start.
* :func:`joint_trajectory` moves an articulated part along its estimated joint.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation, Slerp

from ..geometry import compose, invert, normalize_quat, pose, slerp

FloatArray = npt.NDArray[np.float64]
ROTATION_LENGTH_M = 0.1  # metres of path per radian of rotation, for the progress measure


def _rot(q: npt.ArrayLike) -> Rotation:
    return Rotation.from_quat(np.asarray(q, np.float64), scalar_first=True)


def _quat(r: Rotation) -> FloatArray:
    return normalize_quat(r.as_quat(scalar_first=True))


def path_progress(tau: npt.ArrayLike) -> FloatArray:
    """Normalised path length along ``tau`` (``(T,)``, 0 at the start, 1 at the end).

    Translation and rotation both count (``ROTATION_LENGTH_M`` per radian); a
    trajectory that does not move at all progresses linearly in time.
    """
    tau = np.asarray(tau, np.float64)
    n = len(tau)
    if n == 1:
        return np.zeros(1)
    step = np.linalg.norm(np.diff(tau[:, 4:], axis=0), axis=1)
    dot = np.abs(np.sum(normalize_quat(tau[1:, :4]) * normalize_quat(tau[:-1, :4]), axis=1))
    step = step + ROTATION_LENGTH_M * 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    total = float(step.sum())
    if not np.isfinite(total) or total < 1e-9:
        return np.linspace(0.0, 1.0, n, dtype=np.float64)
    s = np.concatenate([[0.0], np.cumsum(step) / total])
    s[-1] = 1.0
    return s


def interpolate_trajectory(
    tau: npt.ArrayLike,
    T_start: npt.ArrayLike,
    T_end: npt.ArrayLike,
    *,
    min_span: float = 0.01,
    max_scale: float = 3.0,
) -> FloatArray:
    """Adapt a demonstrated trajectory to a new start and end pose.

    Args:
        tau: ``(T, 7)`` demonstrated ``T_world_part``.
        T_start: ``(7,)`` new first pose.
        T_end: ``(7,)`` new last pose.
        min_span: Axes along which the demo moved less than this (m) are shifted, not scaled.
        max_scale: Axes that would be stretched more than this are shifted, not scaled.

    Returns:
        ``(T, 7)`` trajectory whose first and last poses are exactly ``T_start`` and ``T_end``.
    """
    tau = np.asarray(tau, np.float64)
    start = pose(np.asarray(T_start, np.float64)[:4], np.asarray(T_start, np.float64)[4:])
    end = pose(np.asarray(T_end, np.float64)[:4], np.asarray(T_end, np.float64)[4:])
    if len(tau) == 1:
        return start[None].copy()
    alpha = path_progress(tau)
    p = tau[:, 4:]
    s, e = p[0], p[-1]
    out = p + (1.0 - alpha)[:, None] * (start[4:] - s) + alpha[:, None] * (end[4:] - e)
    span, new_span = e - s, end[4:] - start[4:]
    for k in range(3):
        if abs(span[k]) >= min_span and abs(new_span[k]) <= max_scale * abs(span[k]):
            out[:, k] = start[4 + k] + (p[:, k] - s[k]) * (new_span[k] / span[k])

    q = _rot(tau[:, :4])
    fix_start = _rot(start[:4]) * q[0].inv()
    fix_end = _rot(end[:4]) * q[-1].inv()
    fix = slerp(_quat(fix_start), _quat(fix_end), alpha)
    quats = _quat(_rot(fix) * q)
    result = np.concatenate([quats, out], axis=1)
    result[0], result[-1] = start, end
    return result


def replay_trajectory(tau: npt.ArrayLike, T_start: npt.ArrayLike) -> FloatArray:
    """The demo motion moved rigidly so that it starts at ``T_start`` (no interpolation)."""
    tau = np.asarray(tau, np.float64)
    delta = compose(T_start, invert(tau[0]))
    out = compose(delta[None], tau)
    out[0] = pose(np.asarray(T_start)[:4], np.asarray(T_start)[4:])
    return out


def resample_trajectory(tau: npt.ArrayLike, fps: float, hz: float) -> FloatArray:
    """Resample ``(T, 7)`` poses taken at ``fps`` to ``hz``, keeping both endpoints.

    Translations are interpolated linearly, rotations with Slerp.
    """
    tau = np.asarray(tau, np.float64)
    if len(tau) == 1:
        return tau.copy()
    t_in = np.arange(len(tau)) / fps
    n = max(2, round(t_in[-1] * hz) + 1)
    t_out = np.linspace(0.0, t_in[-1], n)
    xyz = np.stack([np.interp(t_out, t_in, tau[:, 4 + k]) for k in range(3)], axis=1)
    quats = _quat(Slerp(t_in, _rot(tau[:, :4]))(t_out))
    out = np.concatenate([quats, xyz], axis=1)
    out[0], out[-1] = tau[0], tau[-1]
    return out


def _joint_motion(
    kind: Literal["revolute", "prismatic"], axis: FloatArray, origin: FloatArray, q: FloatArray
) -> FloatArray:
    """``(T, 7)`` rigid motions of a joint at values ``q``, in the frame axis/origin are given in."""
    q = np.asarray(q, np.float64)
    if kind == "prismatic":
        return pose(np.broadcast_to([1.0, 0.0, 0.0, 0.0], (len(q), 4)), q[:, None] * axis)
    R = Rotation.from_rotvec(q[:, None] * axis)
    t = origin - R.apply(origin)
    return np.concatenate([_quat(R), t], axis=1)


def joint_values(
    kind: Literal["revolute", "prismatic"],
    axis_parent: npt.ArrayLike,
    origin_parent: npt.ArrayLike,
    T_parent_child: npt.ArrayLike,
) -> FloatArray:
    """Joint value per frame (rad or m), relative to the first frame, from tracked relative poses.

    Args:
        kind: ``"revolute"`` or ``"prismatic"``.
        axis_parent: ``(3,)`` unit joint axis in the parent frame.
        origin_parent: ``(3,)`` a point on the axis, parent frame.
        T_parent_child: ``(T, 7)`` tracked child poses in the parent frame.
    """
    axis = np.asarray(axis_parent, np.float64)
    axis = axis / np.linalg.norm(axis)
    T = np.asarray(T_parent_child, np.float64)
    delta = compose(T, invert(T[0])[None])  # child motion, expressed in the parent frame
    if kind == "prismatic":
        return delta[:, 4:] @ axis
    return _rot(delta[:, :4]).as_rotvec() @ axis


def joint_trajectory(
    kind: Literal["revolute", "prismatic"],
    axis_parent: npt.ArrayLike,
    origin_parent: npt.ArrayLike,
    T_parent_child0: npt.ArrayLike,
    q: npt.ArrayLike,
) -> FloatArray:
    """``(T, 7)`` child poses in the parent frame: the first-frame pose moved along the joint by ``q``."""
    axis = np.asarray(axis_parent, np.float64)
    axis = axis / np.linalg.norm(axis)
    motion = _joint_motion(
        kind, axis, np.asarray(origin_parent, np.float64), np.asarray(q, np.float64)
    )
    return compose(motion, np.asarray(T_parent_child0, np.float64)[None])
