"""Poses and rotations: wxyz quaternions, ``T_a_b`` maps b-coordinates into a."""

from .poses import (
    as_matrix,
    compose,
    from_matrix,
    invert,
    look_at,
    normalize_quat,
    pose,
    rotation_angle_deg,
    slerp,
    transform_points,
)
from .profiles import min_jerk

__all__ = [
    "as_matrix",
    "compose",
    "from_matrix",
    "invert",
    "look_at",
    "min_jerk",
    "normalize_quat",
    "pose",
    "rotation_angle_deg",
    "slerp",
    "transform_points",
]
