"""Smooth, human-like motion: minimum-jerk timing and pose blends with a lift arc."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ..geometry.poses import pose, slerp
from ..geometry.profiles import min_jerk

FloatArray = npt.NDArray[np.float64]


def phase(t: float, start: float, stop: float) -> float:
    """Where ``t`` lies in ``[start, stop]``, as a minimum-jerk fraction in [0, 1]."""
    return float(min_jerk((t - start) / max(stop - start, 1e-9)))


def blend(
    T_a: FloatArray,
    T_b: FloatArray,
    s: float,
    *,
    lift: float = 0.0,
    tilt_axis: FloatArray | None = None,
    tilt_deg: float = 0.0,
) -> FloatArray:
    """Pose between ``T_a`` (s=0) and ``T_b`` (s=1): straight line plus ``lift * sin(pi s)`` in z.

    An optional extra rotation of ``tilt_deg * sin(pi s)`` about the world
    ``tilt_axis`` makes the carried object wobble like a hand-held one while
    keeping both end poses exact.
    """
    q = slerp(T_a[:4], T_b[:4], [s])[0]
    bump = float(np.sin(np.pi * s))
    if tilt_axis is not None and tilt_deg:
        q = (
            Rotation.from_rotvec(np.radians(tilt_deg * bump) * np.asarray(tilt_axis))
            * Rotation.from_quat(q, scalar_first=True)
        ).as_quat(scalar_first=True)
    xyz = (1 - s) * T_a[4:] + s * T_b[4:] + np.array([0.0, 0.0, lift * bump])
    return pose(q, xyz)


def rot_z(deg: float) -> FloatArray:
    """wxyz quaternion of a rotation by ``deg`` about world z."""
    return Rotation.from_rotvec([0.0, 0.0, np.radians(deg)]).as_quat(scalar_first=True)


def quat_from_axes(x: npt.ArrayLike, z: npt.ArrayLike) -> FloatArray:
    """wxyz quaternion of the frame with given x and (approximately) z axes, re-orthonormalised."""
    xa = np.asarray(x, np.float64)
    xa = xa / np.linalg.norm(xa)
    za = np.asarray(z, np.float64)
    za = za - np.dot(za, xa) * xa
    za = za / np.linalg.norm(za)
    return Rotation.from_matrix(np.stack([xa, np.cross(za, xa), za], axis=1)).as_quat(
        scalar_first=True
    )
