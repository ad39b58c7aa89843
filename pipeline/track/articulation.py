"""Joint estimation for a part that moves relative to its parent (a screw-axis fit).

The child's motion in the parent frame, relative to the scan configuration,
``M(t) = T_parent_child(t) @ inv(T_parent_child_scan)``, is a rotation about one
fixed axis for a revolute joint (``M = [R(theta), (I - R) q]``) and a translation
along one direction for a prismatic joint. The fit takes the dominant rotation
axis of all ``M(t)`` (SVD of their rotation vectors) and the axis point ``q`` by
least squares; the direction of a prismatic joint is the dominant direction of
the translations. :func:`constrain` then replaces the child's relative poses by
their projection onto the fitted one-dof joint, which is how the parent
constrains the child.

A monocular track's depth is its weak direction, so a fitted axis can tilt by
tens of degrees towards the camera (a drawer that seems to rise as it opens).
Drawers, doors and handles move along or about their parent's edges, so the fit
takes ``axis_hints`` (from :func:`box_axes`: the table normal and the parent's
footprint edges) and uses the nearest hint instead when it lies within
``SNAP_DEG`` of the fitted axis and explains the motion about as well. A child
that turns also gets turns about every hint among the candidates the type is
chosen from: rotations measured under the hand can tilt the fitted axis
further than the snap reaches.

A parent the demo carries moves its children with it, and a child's own track
in the carrying hand drifts from its parent's: the toy's head, cut from its body
by colour, turned 66 deg on it over the carry. So when the parent moves, the
child's motion on it counts only where the parent is at rest, away from the
hand's arrival and departure (:data:`CARRY_MARGIN` frames either side of the
parent's motion); a child that moves only while its parent does is fixed to it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from .hands import onset_and_stop

F64 = npt.NDArray[np.float64]
JointType = Literal["revolute", "prismatic", "fixed"]

MIN_REVOLUTE_DEG = 5.0
MIN_PRISMATIC_M = 0.01
SNAP_DEG = 35.0
"""A fitted axis within this of an axis hint may be replaced by it."""
SNAP_COST = 1.5
"""... when the hint's median misfit is at most this times the fit's, plus 2 mm ..."""
SNAP_TILT_DEG = 3.0
"""... plus what an axis this far off (the issue's joint-axis target) misses on the typical
frame (the child's median displacement): a long slide measured a few degrees tilted misfits
its true axis by more than 2 mm."""
OFF_SCAN_DEG = 3.0
"""A child turned further than this off its scan configuration ..."""
OFF_SCAN_FRAC = 0.03
"""... or slid further than this share of its size has a pose its axis decides."""
CARRY_MARGIN = 30
"""Frames (a second at 30 fps) either side of a carried parent's motion where the hand
that arrives or leaves may drag the child's track."""


@dataclass(frozen=True)
class Joint:
    """A fitted joint, in the parent frame.

    Attributes:
        type: ``revolute``, ``prismatic`` or ``fixed``.
        axis: ``(3,)`` unit axis in the parent frame.
        origin: ``(3,)`` a point on the axis (revolute) or the child's scan centroid (prismatic), parent frame.
        values: ``(F,)`` joint value per frame (rad or m), 0 at the scan configuration.
        residual: RMS distance (m) between the measured child centroid motion and the fitted
            joint's, across the camera's rays (along them a monocular track is weak).
        axis_source: ``fit`` (from the motion alone) or ``hint`` (an axis hint, see the module).
        values_source: ``flow`` (the origin and values come from the tracked motion) or
            ``texture`` (from the child's look along the joint, :mod:`.joint_track`).
    """

    type: JointType
    axis: F64
    origin: F64
    values: F64
    residual: float
    axis_source: Literal["fit", "hint"] = "fit"
    values_source: Literal["flow", "texture"] = "flow"

    @property
    def range(self) -> tuple[float, float]:
        return float(self.values.min()), float(self.values.max())

    def moved(self, size: float) -> npt.NDArray[np.bool_]:
        """``(F,)`` frames whose child pose the axis decides: turned more than ``OFF_SCAN_DEG``
        (slid more than ``OFF_SCAN_FRAC`` of the child's ``size``, m) off the scan configuration.

        An axis ``SNAP_DEG`` off moves such a pose by 0.6 of the turn (slide) or more: about
        2 deg (2% of the size) here, the issue's rotation and translation targets.
        """
        if self.type == "revolute":
            return np.abs(self.values) > np.radians(OFF_SCAN_DEG)
        if self.type == "prismatic":
            return np.abs(self.values) > OFF_SCAN_FRAC * size
        return np.zeros(len(self.values), bool)

    def motion(self, value: npt.ArrayLike) -> F64:
        """``(N, 4, 4)`` parent-frame motions ``M`` for joint values."""
        v = np.atleast_1d(np.asarray(value, dtype=np.float64))
        M = np.tile(np.eye(4), (len(v), 1, 1))
        if self.type == "revolute":
            R = Rotation.from_rotvec(v[:, None] * self.axis).as_matrix()
            M[:, :3, :3] = R
            M[:, :3, 3] = self.origin - R @ self.origin
        elif self.type == "prismatic":
            M[:, :3, 3] = v[:, None] * self.axis
        return M


def _relative(T_cam_parent: F64, T_cam_child: F64, T_parent_child_scan: F64) -> F64:
    return np.linalg.inv(T_cam_parent) @ T_cam_child @ np.linalg.inv(T_parent_child_scan)


def fit_joint(
    T_cam_parent: F64,
    T_cam_child: F64,
    T_parent_child_scan: F64,
    weight: npt.ArrayLike | None = None,
    axis_hints: npt.ArrayLike | None = None,
) -> Joint:
    """Fit the joint between a parent and a child from their tracks.

    Args:
        T_cam_parent: ``(F, 4, 4)`` parent poses.
        T_cam_child: ``(F, 4, 4)`` child poses.
        T_parent_child_scan: ``(4, 4)`` the child in the parent frame at scan time (joint value 0).
        weight: ``(F,)`` frame weights (confidence); default all 1.
        axis_hints: ``(K, 3)`` likely axis directions in the parent frame (see :func:`box_axes`).
    """
    M, w, rv, c, rays = _relative_motion(T_cam_parent, T_cam_child, T_parent_child_scan, weight)
    F = len(M)
    angles = np.linalg.norm(rv, axis=1)
    moved = M[:, :3, :3] @ c + M[:, :3, 3]
    disp = np.linalg.norm(moved - c, axis=1)
    good = w > 0.3 * w.max()
    scale = max(float(np.linalg.norm(c)), 0.05)
    if _moves_only_with_parent(T_cam_parent, M, c, good, scale) or (
        float(np.degrees(np.percentile(angles[good], 90))) < MIN_REVOLUTE_DEG
        and float(np.percentile(disp[good], 90)) < MIN_PRISMATIC_M
    ):
        return Joint(
            "fixed",
            np.array([0.0, 0.0, 1.0]),
            c.copy(),
            np.zeros(F),
            float(np.sqrt(np.mean(disp**2))),
        )
    # A revolute joint must rotate the child on the frames where it has moved; a far-away
    # hinge would otherwise mimic a slide.
    moving = good & ((disp > 0.2 * disp[good].max()) | (angles > 0.2 * angles[good].max()))
    turns = float(np.degrees(np.median(angles[moving]))) >= MIN_REVOLUTE_DEG
    candidates = ([_revolute(M, rv, c, w)] if turns else []) + [_prismatic(M, c, w)]
    if turns and axis_hints is not None:
        # Rotations measured under the hand can tilt the fitted axis far from the true one,
        # and a slide then fits better than it: turns about the hints compete too (a faucet
        # handle typed prismatic at 0.087 m misfit turned about the table normal at 0.073).
        unit = np.asarray(axis_hints, np.float64)
        unit = unit / np.linalg.norm(unit, axis=1, keepdims=True)
        candidates += [replace(_revolute(M, rv, c, w, h), axis_source="hint") for h in unit]
    # Model choice on the typical moving frame (so a few bad frames cannot flip the type; the
    # frames before and after the motion fit any joint), across the camera's rays (along them
    # a track under the hand runs off).
    costs = [_median_cost(j, M, c, moving, scale, rays) for j in candidates]
    best = int(np.argmin(costs))
    joint = candidates[best]
    if axis_hints is not None:
        hints = np.asarray(axis_hints, dtype=np.float64)
        joint = _snapped(joint, M, rv, c, w, good, scale, hints, rays)
    return _finished(joint, M, c, w, rays)


def revolute_about(
    T_cam_parent: F64,
    T_cam_child: F64,
    T_parent_child_scan: F64,
    axis: npt.ArrayLike,
    weight: npt.ArrayLike | None = None,
) -> Joint:
    """The revolute joint about ``axis`` (parent frame) that best explains the tracks: its
    hinge point and values as :func:`fit_joint` finds them for a fitted axis.

    For a turn whose measured rotations came out tilted (see the module), an axis hint
    gives the joint the texture can then follow (:mod:`.joint_track`).
    """
    M, w, rv, c, rays = _relative_motion(T_cam_parent, T_cam_child, T_parent_child_scan, weight)
    unit = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    joint = replace(_revolute(M, rv, c, w, unit), axis_source="hint")
    return _finished(joint, M, c, w, rays)


def _relative_motion(
    T_cam_parent: F64, T_cam_child: F64, T_parent_child_scan: F64, weight: npt.ArrayLike | None
) -> tuple[F64, F64, F64, F64, F64]:
    """What a joint is fitted to: the child's ``(F, 4, 4)`` parent-frame motions ``M`` from
    the scan configuration, the ``(F,)`` frame weights (all 1 without any), the ``(F, 3)``
    rotation vectors of ``M``, the child centroid ``c`` (part origin) in the parent frame at
    value 0, and the ``(F, 3)`` unit rays from the camera to the child in the parent frame
    (a monocular track's depth errors lie along them)."""
    M = _relative(T_cam_parent, T_cam_child, T_parent_child_scan)
    w = np.ones(len(M))
    if weight is not None:
        w = np.clip(np.asarray(weight, dtype=np.float64), 0, None)
        if w.sum() <= 0:
            w = np.ones(len(M))
    rv = Rotation.from_matrix(M[:, :3, :3]).as_rotvec()
    rays = np.einsum("fji,fj->fi", T_cam_parent[:, :3, :3], T_cam_child[:, :3, 3])
    rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-9)
    return M, w, rv, T_parent_child_scan[:3, 3], rays


def _finished(joint: Joint, M: F64, c: F64, w: F64, rays: F64) -> Joint:
    """``joint`` oriented so the demo's motion runs towards positive values, with its
    residual: the child centroid's misfit across the camera's ``rays``."""
    if abs(joint.values.min()) > abs(joint.values.max()):
        joint = replace(joint, axis=-joint.axis, values=-joint.values)
    moved = M[:, :3, :3] @ c + M[:, :3, 3]
    fitted = joint.motion(joint.values)
    gap = (fitted[:, :3, :3] @ c + fitted[:, :3, 3]) - moved
    gap -= np.sum(gap * rays, axis=1, keepdims=True) * rays
    residual = float(np.sqrt(np.average(np.sum(gap**2, axis=1), weights=w)))
    return replace(joint, residual=residual)


def _moves_only_with_parent(
    T_cam_parent: F64, M: F64, c: F64, good: npt.NDArray[np.bool_], scale: float
) -> bool:
    """Whether a carried parent's child moves on it only while the parent itself moves.

    Args:
        T_cam_parent: ``(F, 4, 4)`` parent poses (a static camera's frame).
        M: ``(F, 4, 4)`` the child's motions in the parent frame (see the module).
        c: ``(3,)`` the child's scan centroid, parent frame.
        good: ``(F,)`` frames whose measurements count.
        scale: Metres a radian of the child's turn weighs (its distance from the parent's origin).
    """
    span = onset_and_stop(T_cam_parent, 2 * scale)
    if span is None:
        return False  # the parent stays put: all of the child's motion is its own
    onset, stop = span
    F = len(M)
    for frames, ref in (
        (np.arange(0, max(0, onset - CARRY_MARGIN)), 0),
        (np.arange(min(F, stop + CARRY_MARGIN + 1), F), -1),
    ):
        frames = frames[good[frames]]
        if len(frames) < 2:
            continue
        M0 = M[frames[ref]]
        rel = np.linalg.inv(M0)[None] @ M[frames]
        turn = np.degrees(np.linalg.norm(Rotation.from_matrix(rel[:, :3, :3]).as_rotvec(), axis=1))
        shift = np.linalg.norm(
            (M[frames, :3, :3] - M0[:3, :3]) @ c + M[frames, :3, 3] - M0[:3, 3], axis=1
        )
        if (
            float(np.percentile(turn, 90)) >= MIN_REVOLUTE_DEG
            or float(np.percentile(shift, 90)) >= MIN_PRISMATIC_M
        ):
            return False
    return True


def box_axes(vertices: npt.ArrayLike, R_world_part: npt.ArrayLike) -> F64:
    """``(3, 3)`` axis hints for a child of this part: rows in the part frame.

    The table normal (world z) and the two edges of the part's footprint on the table (the
    minimum-area rectangle around its vertices seen from above).

    Args:
        vertices: ``(N, 3)`` the part's mesh vertices, part frame (metres).
        R_world_part: ``(3, 3)`` the part's orientation in the world (table) frame.
    """
    import trimesh

    R = np.asarray(R_world_part, dtype=np.float64)
    xy = (np.asarray(vertices, dtype=np.float64) @ R.T)[:, :2]
    to_box, _ = trimesh.bounds.oriented_bounds_2D(xy)
    edges = np.zeros((3, 3))
    edges[0, :2] = to_box[0, :2]  # the rectangle's axes are the rows of its rotation
    edges[1, :2] = to_box[1, :2]
    edges[2, 2] = 1.0
    return edges @ R  # world directions -> part frame (rows)


def off_hints_deg(axis: npt.ArrayLike, axis_hints: npt.ArrayLike) -> float:
    """Degrees between a joint axis and the nearest of ``axis_hints`` (either sense).

    A fitted axis far from every hint turns or slides the child askew to its parent's edges
    and to the table, as few real joints do: more often, rotations measured under the hand
    tilted it (a small faucet's handle, 63 deg off the true axis, and tracked on it).
    """
    a = np.asarray(axis, np.float64)
    h = np.asarray(axis_hints, np.float64).reshape(-1, 3)
    if len(h) == 0:
        return 0.0
    cos = np.abs(h @ a) / (np.linalg.norm(h, axis=1) * np.linalg.norm(a))
    return float(np.degrees(np.arccos(min(1.0, float(cos.max())))))


def _snapped(
    joint: Joint,
    M: F64,
    rv: F64,
    c: F64,
    w: F64,
    good: npt.NDArray[np.bool_],
    scale: float,
    hints: F64,
    rays: F64,
) -> Joint:
    """``joint`` with its axis replaced by the nearest hint, when that explains the motion.

    Both are judged on the motion across the camera's rays (``rays``: ``(F, 3)`` unit, parent
    frame), which a monocular track measures well; along the rays it may be biased.
    """
    if joint.type == "fixed" or len(hints) == 0:
        return joint
    unit = hints / np.linalg.norm(hints, axis=1, keepdims=True)
    cos = unit @ joint.axis
    k = int(np.argmax(np.abs(cos)))
    if np.degrees(np.arccos(min(1.0, abs(float(cos[k]))))) > SNAP_DEG:
        return joint
    axis = unit[k] * np.sign(cos[k])
    if joint.type == "revolute":
        hinted = _revolute(M, rv, c, w, axis)
    else:
        hinted = _prismatic(M, c, w, axis, rays)
    cost = _median_cost(joint, M, c, good, scale, rays)
    # A small scan's drawer, slid 15 cm, measured 7 deg tilted down as it opened: the edge
    # missed by 4.9 mm, the tilted fit by 1.8 (8.7 deg off the true axis).
    moved = np.linalg.norm(M[good, :3, :3] @ c + M[good, :3, 3] - c, axis=1)
    slack = 2e-3 + np.sin(np.radians(SNAP_TILT_DEG)) * float(np.median(moved))
    if _median_cost(hinted, M, c, good, scale, rays) > SNAP_COST * cost + slack:
        return joint
    return replace(hinted, axis_source="hint")


def _revolute(M: F64, rv: F64, c: F64, w: F64, hint: F64 | None = None) -> Joint:
    F = len(M)
    if hint is None:
        _, _, vt = np.linalg.svd(rv * np.sqrt(w)[:, None], full_matrices=False)
        axis: F64 = vt[0] / np.linalg.norm(vt[0])
    else:
        axis = hint
    # (I - R_t) q = t_t for all t; q is defined up to a shift along the axis: take the
    # point nearest the child centroid.
    A = np.concatenate([(np.eye(3) - M[k, :3, :3]) * np.sqrt(w[k]) for k in range(F)])
    b = np.concatenate([M[k, :3, 3] * np.sqrt(w[k]) for k in range(F)])
    A = np.concatenate([A, 1e-3 * np.outer(axis, axis)])
    b = np.concatenate([b, 1e-3 * axis * (axis @ c)])
    q, *_ = np.linalg.lstsq(A, b, rcond=None)
    q = q - axis * (axis @ (q - c))
    return Joint("revolute", axis, q, rv @ axis, 0.0)


def _prismatic(M: F64, c: F64, w: F64, hint: F64 | None = None, rays: F64 | None = None) -> Joint:
    d = M[:, :3, 3]
    if hint is not None:
        values = d @ hint
        if rays is not None:
            # The slide that best explains each frame across the camera's ray.
            across = hint - (rays @ hint)[:, None] * rays
            d_across = d - np.sum(d * rays, axis=1, keepdims=True) * rays
            norm2 = np.sum(across**2, axis=1)
            ok = norm2 > 0.05  # the axis is not (nearly) along the ray
            values = np.where(
                ok, np.sum(d_across * across, axis=1) / np.maximum(norm2, 1e-9), values
            )
        return Joint("prismatic", hint, c.copy(), values, 0.0)
    w = w.copy()
    axis = np.array([1.0, 0.0, 0.0])
    for _ in range(3):  # reweighted: frames far off the line stop steering it
        _, _, vt = np.linalg.svd(d * np.sqrt(w)[:, None], full_matrices=False)
        axis = vt[0] / np.linalg.norm(vt[0])
        off = np.linalg.norm(d - np.outer(d @ axis, axis), axis=1)
        typical = float(np.median(off[w > 0])) if np.any(w > 0) else 0.0
        w = np.where(off > 3 * typical + 2e-3, 0.0, w)
        if not np.any(w > 0):
            break
    return Joint("prismatic", axis, c.copy(), d @ axis, 0.0)


def _median_cost(
    j: Joint,
    M: F64,
    c: F64,
    good: npt.NDArray[np.bool_],
    scale: float,
    rays: F64 | None = None,
) -> float:
    """Median over good frames of the pose misfit: centroid distance + rotation x ``scale``.

    With ``rays`` (``(F, 3)`` unit), the centroid distance across them only.
    """
    fitted = j.motion(j.values)
    gap = (M[:, :3, :3] @ c + M[:, :3, 3]) - (fitted[:, :3, :3] @ c + fitted[:, :3, 3])
    if rays is not None:
        gap = gap - np.sum(gap * rays, axis=1, keepdims=True) * rays
    dp = np.linalg.norm(gap, axis=1)
    rel = np.swapaxes(fitted[:, :3, :3], 1, 2) @ M[:, :3, :3]
    ang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return float(np.median((dp + ang * scale)[good]))


def constrain(T_cam_parent: F64, joint: Joint, T_parent_child_scan: F64) -> F64:
    """``(F, 4, 4)`` child poses that follow the fitted joint exactly."""
    return T_cam_parent @ joint.motion(joint.values) @ T_parent_child_scan


def joint_values(
    T_cam_parent: F64, T_cam_child: F64, T_parent_child_scan: F64, joint: Joint
) -> F64:
    """``(F,)`` the child's value along ``joint`` in each pair of poses: its parent-frame
    rotation about a revolute axis (rad) or slide along a prismatic one (m), 0 at the scan
    configuration; what :func:`constrain` turns back into the poses."""
    M = _relative(T_cam_parent, T_cam_child, T_parent_child_scan)
    if joint.type == "revolute":
        return Rotation.from_matrix(M[:, :3, :3]).as_rotvec() @ joint.axis
    if joint.type == "prismatic":
        return M[:, :3, 3] @ joint.axis
    return np.zeros(len(M))
