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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

F64 = npt.NDArray[np.float64]
JointType = Literal["revolute", "prismatic", "fixed"]

MIN_REVOLUTE_DEG = 5.0
MIN_PRISMATIC_M = 0.01


@dataclass(frozen=True)
class Joint:
    """A fitted joint, in the parent frame.

    Attributes:
        type: ``revolute``, ``prismatic`` or ``fixed``.
        axis: ``(3,)`` unit axis in the parent frame.
        origin: ``(3,)`` a point on the axis (revolute) or the child's scan centroid (prismatic), parent frame.
        values: ``(F,)`` joint value per frame (rad or m), 0 at the scan configuration.
        residual: RMS distance (m) between the measured child centroid motion and the fitted joint's.
    """

    type: JointType
    axis: F64
    origin: F64
    values: F64
    residual: float

    @property
    def range(self) -> tuple[float, float]:
        return float(self.values.min()), float(self.values.max())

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
) -> Joint:
    """Fit the joint between a parent and a child from their tracks.

    Args:
        T_cam_parent: ``(F, 4, 4)`` parent poses.
        T_cam_child: ``(F, 4, 4)`` child poses.
        T_parent_child_scan: ``(4, 4)`` the child in the parent frame at scan time (joint value 0).
        weight: ``(F,)`` frame weights (confidence); default all 1.
    """
    M = _relative(T_cam_parent, T_cam_child, T_parent_child_scan)
    F = len(M)
    w = np.ones(F) if weight is None else np.clip(np.asarray(weight, dtype=np.float64), 0, None)
    if w.sum() <= 0:
        w = np.ones(F)
    rv = Rotation.from_matrix(M[:, :3, :3]).as_rotvec()
    angles = np.linalg.norm(rv, axis=1)
    c = T_parent_child_scan[:3, 3]  # child centroid (part origin) in the parent frame at value 0
    moved = M[:, :3, :3] @ c + M[:, :3, 3]
    disp = np.linalg.norm(moved - c, axis=1)
    good = w > 0.3 * w.max()
    if (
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
    scale = max(float(np.linalg.norm(c)), 0.05)
    # A revolute joint must rotate the child on the frames where it has moved; a far-away
    # hinge would otherwise mimic a slide.
    moving = good & ((disp > 0.2 * disp[good].max()) | (angles > 0.2 * angles[good].max()))
    turns = float(np.degrees(np.median(angles[moving]))) >= MIN_REVOLUTE_DEG
    candidates = ([_revolute(M, rv, c, w)] if turns else []) + [_prismatic(M, c, w)]
    # Model choice on the typical frame, so a few bad frames cannot flip the type.
    costs = [_median_cost(j, M, c, good, scale) for j in candidates]
    joint = candidates[int(np.argmin(costs))]
    # Orient the axis so the demo's motion runs towards positive values.
    if abs(joint.values.min()) > abs(joint.values.max()):
        joint = Joint(joint.type, -joint.axis, joint.origin, -joint.values, 0.0)
    fitted = joint.motion(joint.values)
    pred = fitted[:, :3, :3] @ c + fitted[:, :3, 3]
    residual = float(np.sqrt(np.average(np.sum((pred - moved) ** 2, axis=1), weights=w)))
    return Joint(joint.type, joint.axis, joint.origin, joint.values, residual)


def _revolute(M: F64, rv: F64, c: F64, w: F64) -> Joint:
    F = len(M)
    _, _, vt = np.linalg.svd(rv * np.sqrt(w)[:, None], full_matrices=False)
    axis = vt[0] / np.linalg.norm(vt[0])
    # (I - R_t) q = t_t for all t; q is defined up to a shift along the axis: take the
    # point nearest the child centroid.
    A = np.concatenate([(np.eye(3) - M[k, :3, :3]) * np.sqrt(w[k]) for k in range(F)])
    b = np.concatenate([M[k, :3, 3] * np.sqrt(w[k]) for k in range(F)])
    A = np.concatenate([A, 1e-3 * np.outer(axis, axis)])
    b = np.concatenate([b, 1e-3 * axis * (axis @ c)])
    q, *_ = np.linalg.lstsq(A, b, rcond=None)
    q = q - axis * (axis @ (q - c))
    return Joint("revolute", axis, q, rv @ axis, 0.0)


def _prismatic(M: F64, c: F64, w: F64) -> Joint:
    d = M[:, :3, 3]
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


def _median_cost(j: Joint, M: F64, c: F64, good: npt.NDArray[np.bool_], scale: float) -> float:
    """Median over good frames of the pose misfit: centroid distance + rotation x ``scale``."""
    fitted = j.motion(j.values)
    dp = np.linalg.norm(
        (M[:, :3, :3] @ c + M[:, :3, 3]) - (fitted[:, :3, :3] @ c + fitted[:, :3, 3]), axis=1
    )
    rel = np.swapaxes(fitted[:, :3, :3], 1, 2) @ M[:, :3, :3]
    ang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return float(np.median((dp + ang * scale)[good]))


def constrain(T_cam_parent: F64, joint: Joint, T_parent_child_scan: F64) -> F64:
    """``(F, 4, 4)`` child poses that follow the fitted joint exactly."""
    return T_cam_parent @ joint.motion(joint.values) @ T_parent_child_scan
