"""A part at rest stands on the table.

A monocular track is weakest along the camera's rays: its depth rests on the
spread of a few dozen features. On the toy example the part at rest came out
4 mm (before its pick) and 10 mm (after its drop) too close to the camera,
almost wholly along the ray through it, which left it floating 2.5 and 6.5 mm
above the table. The table is measured far better (its plane from hundreds of
points), so a free part at rest near the table is slid along the camera ray
through it until its lowest point touches the table (``z = 0`` in the world
frame): its image barely moves, and the depth PnP left loose is fixed by
contact. A part further above (or into) the table than SETTLE_MAX_M, or than
SETTLE_SIZE_SHARE of its size, is left alone: it stands on something else, or
its track is wrong in a way contact does not mend; so is one above another
part, which may carry it. A measured pose sinking a part more than SINK_MAX_M
into the table is no evidence at all (:func:`depth_under_table`): on the full
mug example the hand's fingers took the flow points with them as they closed
over the mug at rest, and its pose sank 2.3 cm in two frames before it was lost.

A free part at rest stands on the face it stood on in the scan unless it was
turned over, so a rest pose within LEVEL_MAX_DEG of the scan's tilt is levelled
to it (:func:`level_at_rest`): its tilt, which a few dozen features on a small
part leave a degree or two loose, comes from the scan, and its heading about the
table's normal is corrected by the share of that loose turn the camera sees (the
toy went from 2.09 to 1.15 deg median, 1.29 from the tilt alone). A part with
parts hanging from it keeps its tracked orientation: levelling the faucet's body
took it from 0.18 to 0.07 deg, but its handle, tracked along its joint from the
body, then sat 1.1 deg off its seat (0.7 before).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]

SETTLE_MAX_M = 0.015  # the largest float (or sink) mended, in metres ...
SETTLE_SIZE_SHARE = 0.1  # ... and as a share of the part's size
MIN_DESCENT = 0.25  # a ray this close to level (|z| of its direction) says little about height
SINK_MAX_M = 0.01  # a measured pose putting a part deeper under the table is false (drifted)
LEVEL_MAX_DEG = 5.0  # a rest pose tilted further than this from the scan's was turned over
# (or stands on a slope); the examples' rest tilts are 0.02-0.9 deg (median per part)


def hull_points(vertices: F64) -> F64:
    """``(H, 3)`` the convex hull's vertices (a pose's lowest point is one of them)."""
    v = np.asarray(vertices, np.float64)
    try:
        return v[ConvexHull(v).vertices]
    except (QhullError, ValueError):
        return v


def level_at_rest(
    T_world_part: F64,
    R_world_part_scan: F64,
    rest: B,
    cam_centre: F64 | None = None,
    max_deg: float = LEVEL_MAX_DEG,
) -> tuple[F64, F64]:
    """The part's rest poses turned, about its origin, to the scan's tilt.

    The turn is the shortest one taking the part's up (the world's ``z`` at scan time,
    in the part frame) back to the world's ``z``. What a monocular pose gets wrong is a
    turn about an axis across the camera's ray (it moves the part's points along the ray);
    its turn about the ray itself is seen. So the heading is corrected by the part of the
    removed tilt that lay along the ray: with ``e`` that tilt's rotation vector and ``d``
    the ray, the pose was off by ``w + a z`` for some ``w`` across ``d``, and
    ``a = (e . d) / (z . d)``: at most ``|e| / MIN_DESCENT``, which ``max_deg`` bounds.

    Args:
        T_world_part: ``(F, 4, 4)`` the part's track, world frame (z up).
        R_world_part_scan: ``(3, 3)`` the part's orientation at scan time.
        rest: ``(F,)`` frames where it is at rest (not held, not pinned by the user).
        cam_centre: ``(3,)`` the camera's centre, world frame; None keeps the heading as tracked.
        max_deg: Rest poses tilted further than this from the scan's are left alone.

    Returns:
        The poses, and the ``(F,)`` tilt taken out (deg; 0 where left alone).
    """
    T = np.array(T_world_part, dtype=np.float64, copy=True)
    up_part = np.asarray(R_world_part_scan, np.float64).T @ np.array([0.0, 0.0, 1.0])
    up = np.einsum("fij,j->fi", T[:, :3, :3], up_part)  # (F, 3) the part's up, world frame
    tilt = np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))
    ok = np.asarray(rest, bool) & (tilt <= max_deg) & np.isfinite(tilt)
    axis = np.cross(up, [0.0, 0.0, 1.0])  # |axis| = sin(tilt)
    n = np.linalg.norm(axis, axis=1)
    ok &= n > 1e-12
    if ok.any():
        rotvec = axis[ok] / n[ok, None] * np.radians(tilt[ok, None])
        T[ok, :3, :3] = Rotation.from_rotvec(rotvec).as_matrix() @ T[ok, :3, :3]
        if cam_centre is not None:
            ray = T[ok, :3, 3] - cam_centre
            ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
            down = np.where(ray[:, 2] < -MIN_DESCENT, ray[:, 2], np.inf)  # z . d, seen from above
            yaw = -(rotvec * ray).sum(axis=1) / down  # the removed turn was -rotvec
            T[ok, :3, :3] = (
                Rotation.from_rotvec(yaw[:, None] * [0.0, 0.0, 1.0]).as_matrix() @ T[ok, :3, :3]
            )
    return T, np.where(ok, tilt, 0.0)


def depth_under_table(T_world_part: F64, hull: F64) -> F64:
    """``(F,)`` how deep (m) each pose puts the part's lowest point under the table (< 0: above).

    Args:
        T_world_part: ``(F, 4, 4)`` poses, world frame (z up, the table at 0).
        hull: ``(H, 3)`` points of the part's mesh, part frame (its :func:`hull_points` suffice).
    """
    T = np.asarray(T_world_part, np.float64)
    if not len(hull):
        return np.full(len(T), -np.inf)
    z = np.asarray(hull, np.float64) @ T[:, 2, :3].T + T[:, 2, 3]  # (H, F)
    return -z.min(axis=0)


def settle_on_table(
    T_world_part: F64,
    cam_centre: F64,
    hull: F64,
    size: float,
    rest: B,
    others: list[tuple[F64, F64]] | None = None,
) -> tuple[F64, F64]:
    """The part's rest poses slid along the camera ray until it touches the table.

    Args:
        T_world_part: ``(F, 4, 4)`` the part's track, world frame (z up, the table at 0).
        cam_centre: ``(3,)`` the camera's centre, world frame.
        hull: ``(H, 3)`` :func:`hull_points` of the part's mesh, part frame.
        size: The part's size (m).
        rest: ``(F,)`` frames where it is at rest (not held, not pinned by the user).
        others: ``(F, 4, 4)`` track and ``(H', 3)`` hull of each part it might stand on.

    Returns:
        The poses, and the ``(F,)`` slide along the ray (m, positive away from the camera;
        0 where left alone).
    """
    T = np.array(T_world_part, dtype=np.float64, copy=True)
    F = len(T)
    shift = np.zeros(F)
    if not len(hull):
        return T, shift
    rest = np.asarray(rest, bool)
    pts = np.einsum("fij,hj->fhi", T[:, :3, :3], hull) + T[:, None, :3, 3]  # (F, H, 3)
    low = np.argmin(pts[..., 2], axis=1)
    lowest = pts[np.arange(F), low]  # (F, 3)
    height = lowest[:, 2]
    ray = T[:, :3, 3] - cam_centre
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
    ok = rest & (np.abs(height) <= min(SETTLE_MAX_M, SETTLE_SIZE_SHARE * size))
    ok &= ray[:, 2] < -MIN_DESCENT
    for T_o, hull_o in others or []:
        ok &= ~_above(lowest, T_o, hull_o)
    shift[ok] = -height[ok] / ray[ok, 2]
    T[:, :3, 3] += shift[:, None] * ray
    return T, shift


def _above(point: F64, T_world_other: F64, hull: F64) -> B:
    """``(F,)`` frames where ``point (F, 3)`` lies over the other part's footprint (xy box)."""
    if not len(hull):
        return np.zeros(len(point), bool)
    pts = np.einsum("fij,hj->fhi", T_world_other[:, :3, :3], hull) + T_world_other[:, None, :3, 3]
    lo, hi = pts[..., :2].min(axis=1), pts[..., :2].max(axis=1)
    inside = np.all((point[:, :2] >= lo) & (point[:, :2] <= hi), axis=1)
    return inside & np.isfinite(pts).all(axis=(1, 2))
