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
part, which may carry it.

Its orientation is left as tracked. Snapping a rest pose near the scan's tilt to
it (the face it stood on in the scan) took the toy from 2.1 to 1.3 deg median
and the faucet's body from 0.18 to 0.07, but the faucet handle, tracked along
its joint from the body, then settled 1.1 deg off its seat (0.7 before).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull, QhullError

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]

SETTLE_MAX_M = 0.015  # the largest float (or sink) mended, in metres ...
SETTLE_SIZE_SHARE = 0.1  # ... and as a share of the part's size
MIN_DESCENT = 0.25  # a ray this close to level (|z| of its direction) says little about height


def hull_points(vertices: F64) -> F64:
    """``(H, 3)`` the convex hull's vertices (a pose's lowest point is one of them)."""
    v = np.asarray(vertices, np.float64)
    try:
        return v[ConvexHull(v).vertices]
    except (QhullError, ValueError):
        return v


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
