"""Rigid poses as ``(..., 7)`` arrays ``[qw, qx, qy, qz, x, y, z]``.

This is the layout of ``viser.transforms.SE3.wxyz_xyz`` (and of jaxlie and
mink), so arrays move between the pipeline, the app and the IK without
reordering. ``T_a_b`` maps points in frame b to frame a: ``p_a = T_a_b * p_b``.
The heavy lifting is done by ``viser.transforms`` (batched Lie groups) and
scipy's Slerp; these helpers only fix the conventions in one place.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import viser.transforms as vtf
from scipy.spatial.transform import Rotation, Slerp

FloatArray = npt.NDArray[np.float64]


def normalize_quat(wxyz: npt.ArrayLike) -> FloatArray:
    """Unit wxyz quaternions with w >= 0 (one sign per rotation).

    Raises:
        ValueError: when a quaternion has (near) zero norm or is not finite.
    """
    q = np.asarray(wxyz, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norm < 1e-12):
        raise ValueError("quaternion must be finite and non-zero")
    q = q / norm
    return np.where(q[..., :1] < 0.0, -q, q)


def pose(
    wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0), xyz: npt.ArrayLike = (0.0, 0.0, 0.0)
) -> FloatArray:
    """Build a ``(..., 7)`` pose from a wxyz quaternion and a translation in metres."""
    q = normalize_quat(wxyz)
    t = np.asarray(xyz, dtype=np.float64)
    batch = np.broadcast_shapes(q.shape[:-1], t.shape[:-1])
    return np.concatenate(
        [np.broadcast_to(q, (*batch, 4)), np.broadcast_to(t, (*batch, 3))], axis=-1
    )


def _se3(T: npt.ArrayLike) -> vtf.SE3:
    return vtf.SE3(np.asarray(T, dtype=np.float64))


def as_matrix(T: npt.ArrayLike) -> FloatArray:
    """``(..., 7)`` poses to ``(..., 4, 4)`` homogeneous matrices."""
    return np.asarray(_se3(T).as_matrix(), dtype=np.float64)


def from_matrix(M: npt.ArrayLike) -> FloatArray:
    """``(..., 4, 4)`` homogeneous matrices (rotation orthonormal) to ``(..., 7)`` poses."""
    M = np.asarray(M, dtype=np.float64)
    q = Rotation.from_matrix(M[..., :3, :3].reshape(-1, 3, 3)).as_quat(scalar_first=True)
    q = q.reshape((*M.shape[:-2], 4))
    return np.concatenate([normalize_quat(q), M[..., :3, 3]], axis=-1)


def compose(T_a_b: npt.ArrayLike, T_b_c: npt.ArrayLike) -> FloatArray:
    """``T_a_c = T_a_b * T_b_c`` (broadcasts over leading axes)."""
    out = np.asarray((_se3(T_a_b) @ _se3(T_b_c)).wxyz_xyz, dtype=np.float64)
    return np.concatenate([normalize_quat(out[..., :4]), out[..., 4:]], axis=-1)


def invert(T_a_b: npt.ArrayLike) -> FloatArray:
    """``T_b_a``, the inverse pose."""
    out = np.asarray(_se3(T_a_b).inverse().wxyz_xyz, dtype=np.float64)
    return np.concatenate([normalize_quat(out[..., :4]), out[..., 4:]], axis=-1)


def transform_points(T_a_b: npt.ArrayLike, p_b: npt.ArrayLike) -> FloatArray:
    """Map ``(N, 3)`` points from frame b to frame a."""
    M = as_matrix(T_a_b)
    p = np.asarray(p_b, dtype=np.float64)
    return p @ M[:3, :3].T + M[:3, 3]


def rotation_angle_deg(wxyz_a: npt.ArrayLike, wxyz_b: npt.ArrayLike) -> FloatArray:
    """Geodesic angle between two (batches of) rotations, in degrees, in [0, 180]."""
    qa = vtf.SO3(normalize_quat(wxyz_a))
    qb = vtf.SO3(normalize_quat(wxyz_b))
    rel = np.asarray((qa.inverse() @ qb).wxyz)
    # atan2 keeps precision near 0 where arccos of the dot product does not.
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0])))


def slerp(wxyz_a: npt.ArrayLike, wxyz_b: npt.ArrayLike, s: npt.ArrayLike) -> FloatArray:
    """Spherical linear interpolation from ``a`` (s=0) to ``b`` (s=1) along the short arc.

    Args:
        wxyz_a: ``(4,)`` start rotation.
        wxyz_b: ``(4,)`` end rotation.
        s: ``(N,)`` interpolation parameters, clipped to [0, 1].

    Returns:
        ``(N, 4)`` unit wxyz quaternions; exactly ``a`` at 0 and ``b`` at 1.
    """
    qa = normalize_quat(wxyz_a)
    qb = normalize_quat(wxyz_b)
    s = np.clip(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0.0, 1.0)
    rots = Rotation.from_quat(np.stack([qa, qb]), scalar_first=True)
    out = Slerp([0.0, 1.0], rots)(s).as_quat(scalar_first=True)
    out = normalize_quat(out)
    out[s == 0.0] = qa
    out[s == 1.0] = qb
    return out


def look_at(
    eye: npt.ArrayLike,
    target: npt.ArrayLike,
    up: npt.ArrayLike = (0.0, 0.0, 1.0),
    roll_deg: float = 0.0,
) -> FloatArray:
    """``T_world_cam`` (7,) of an OpenCV camera (x right, y down, z forward) at ``eye`` facing ``target``.

    Args:
        eye: ``(3,)`` camera centre, metres.
        target: ``(3,)`` the point on the optical axis.
        up: ``(3,)`` the world direction that appears up in the image.
        roll_deg: Rotation of the camera about its optical axis, degrees.
    """
    eye = np.asarray(eye, np.float64)
    z = np.asarray(target, np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, np.float64))
    if np.linalg.norm(x) < 1e-9:  # looking along "up": any right vector will do
        x = np.cross(z, (1.0, 0.0, 0.0) if abs(z[0]) < 0.9 else (0.0, 1.0, 0.0))
    x /= np.linalg.norm(x)
    M = np.eye(4)
    M[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    if roll_deg:
        M[:3, :3] = M[:3, :3] @ Rotation.from_rotvec([0.0, 0.0, np.radians(roll_deg)]).as_matrix()
    M[:3, 3] = eye
    return from_matrix(M)
