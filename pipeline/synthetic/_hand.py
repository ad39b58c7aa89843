"""A hand-like occluder: skin-coloured palm, five three-segment capsule fingers and a forearm.

Hand frame: origin at the palm centre, +x towards the fingertips, +z out of
the palm (the side that touches the object), y = z x x. A right hand has its
thumb on -y, a left hand on +y (mirror images, as real hands are).
Flexion curls every finger towards +z. The geometry is recomputed per frame
and written into the MuJoCo model's geom poses of the hand's mocap body.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

SKIN = (0.86, 0.66, 0.54, 1.0)
SLEEVE = (0.18, 0.26, 0.45, 1.0)
PALM_HALF = (0.044, 0.040, 0.012)

# name, base (x, y, z) in the palm frame, segment lengths, radius, splay (rad about z).
_FINGERS: tuple[
    tuple[str, tuple[float, float, float], tuple[float, float, float], float, float], ...
] = (
    ("index", (0.043, 0.028, 0.0), (0.040, 0.025, 0.020), 0.0090, 0.06),
    ("middle", (0.045, 0.009, 0.0), (0.045, 0.028, 0.021), 0.0093, 0.0),
    ("ring", (0.043, -0.010, 0.0), (0.042, 0.026, 0.020), 0.0088, -0.06),
    ("little", (0.038, -0.028, 0.0), (0.033, 0.021, 0.018), 0.0078, -0.14),
)
_THUMB_BASE = (-0.015, 0.036, 0.004)
_THUMB_LENGTHS = (0.040, 0.032, 0.026)
_THUMB_RADIUS = 0.0105
# Segment names, in the order geoms are created: palm, 4x3 fingers, 3 thumb, wrist, forearm.
SEGMENTS = 1 + 4 * 3 + 3 + 2


@dataclass(frozen=True)
class Capsule:
    """One capsule ``from_xyz`` -> ``to_xyz`` of ``radius`` in the hand frame."""

    from_xyz: npt.NDArray[np.float64]
    to_xyz: npt.NDArray[np.float64]
    radius: float


@dataclass(frozen=True)
class HandPose:
    """The hand's palm pose ``T_world_hand`` (7,) and how closed it is, 0 = open, 1 = grasping."""

    T_world_hand: npt.NDArray[np.float64]
    closure: float
    visible: bool = True


def _chain(base: np.ndarray, d0: np.ndarray, axis: np.ndarray, lengths, flex) -> list[np.ndarray]:
    pts = [base]
    angle = 0.0
    for length, f in zip(lengths, flex, strict=True):
        angle += f
        d = Rotation.from_rotvec(axis * angle).apply(d0)
        pts.append(pts[-1] + length * d)
    return pts


def hand_capsules(
    closure: float, curl: float = 1.0, left: bool = False
) -> tuple[list[Capsule], dict[str, np.ndarray]]:
    """The finger capsules (hand frame) and fingertip points ``{"thumb", ...}`` for a closure.

    ``curl`` scales the closed flexion (per task: small for a flat-hand hold,
    1 for a power grasp). Built as a left hand and mirrored in y for the right.
    """
    c = float(np.clip(closure, 0.0, 1.0))
    caps: list[Capsule] = []
    tips: dict[str, np.ndarray] = {}
    open_flex = np.array([0.12, 0.15, 0.10])
    closed_flex = np.array([0.55, 0.75, 0.55]) * curl
    flex = open_flex + c * (closed_flex - open_flex)
    for name, base, lengths, radius, splay in _FINGERS:
        d0 = np.array([np.cos(splay), np.sin(splay), 0.0])
        axis = np.cross(d0, [0.0, 0.0, 1.0])  # rotating d0 about it curls towards +z
        axis = axis / np.linalg.norm(axis)
        pts = _chain(np.asarray(base, float), d0, axis, lengths, flex)
        for a, b in itertools.pairwise(pts):
            caps.append(Capsule(a, b, radius))
        tip_dir = pts[-1] - pts[-2]
        tips[name] = pts[-1] + radius * tip_dir / np.linalg.norm(tip_dir)
    # Thumb: out of the palm's radial edge, opposing the fingers, curling towards them.
    d0 = np.array([0.55, 0.72, 0.35])
    d0 /= np.linalg.norm(d0)
    target = np.array([0.35, -0.55, 0.75])
    axis = np.cross(d0, target)
    axis /= np.linalg.norm(axis)
    thumb_flex = np.array([0.15, 0.2, 0.2]) + c * (
        np.array([0.35, 0.45, 0.4]) * curl - np.array([0.15, 0.2, 0.2])
    )
    pts = _chain(np.asarray(_THUMB_BASE, float), d0, axis, _THUMB_LENGTHS, thumb_flex)
    for a, b in itertools.pairwise(pts):
        caps.append(Capsule(a, b, _THUMB_RADIUS))
    tip_dir = pts[-1] - pts[-2]
    tips["thumb"] = pts[-1] + _THUMB_RADIUS * tip_dir / np.linalg.norm(tip_dir)
    # Wrist and forearm (a sleeve) going back along -x.
    caps.append(Capsule(np.array([-0.045, 0.0, -0.004]), np.array([-0.075, 0.0, -0.008]), 0.024))
    caps.append(Capsule(np.array([-0.09, 0.0, -0.01]), np.array([-0.33, 0.0, -0.05]), 0.034))
    if not left:
        flip = np.array([1.0, -1.0, 1.0])
        caps = [Capsule(k.from_xyz * flip, k.to_xyz * flip, k.radius) for k in caps]
        tips = {k: v * flip for k, v in tips.items()}
    return caps, tips


def capsule_pose(cap: Capsule) -> tuple[np.ndarray, np.ndarray, float]:
    """MuJoCo geom ``pos``, ``quat`` (wxyz, local z along the capsule) and half-length."""
    d = cap.to_xyz - cap.from_xyz
    length = float(np.linalg.norm(d))
    d = d / length
    # Shortest-arc rotation taking +z to d (half-turn about x when d is -z).
    q = (
        np.array([1.0 + d[2], -d[1], d[0], 0.0])
        if d[2] > -1 + 1e-9
        else np.array([0.0, 1.0, 0.0, 0.0])
    )
    return (cap.from_xyz + cap.to_xyz) / 2, q / np.linalg.norm(q), length / 2
