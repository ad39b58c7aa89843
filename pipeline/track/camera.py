"""The demo camera's pose in the world (table) frame.

The camera is static, so one ``T_world_cam`` serves the whole video. Best
source: the table/background's own feature points (they are in the world
frame already, so PnP on them gives ``T_cam_world`` directly). Without a
matchable table, parts that never move are taken to stand where the scan saw
them (``T_world_part`` of ``parts.json``), and with no static part at all the
first frame's poses are; both come with a warning saying so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

F64 = npt.NDArray[np.float64]

MIN_TABLE_INLIERS = 30


@dataclass(frozen=True)
class CameraEstimate:
    """``T_world_cam (4, 4)`` and where it came from.

    Attributes:
        T_world_cam: The demo camera in the world frame.
        source: ``"table"``, ``"static_parts"`` or ``"first_frame"``.
        parts: Names of the parts it rests on (empty for ``"table"``).
        warning: A sentence for the user when the source is a fallback, else "".
    """

    T_world_cam: F64
    source: str
    parts: tuple[str, ...]
    warning: str


def _robust_mean(
    Ts: Sequence[F64], weights: Sequence[float], deg: float = 2.0, frac_m: float = 0.01
) -> F64:
    """Weighted mean of poses that agree with the best-weighted one (rotation mean, translation mean)."""
    Ts_a = np.stack(Ts)
    w = np.asarray(weights, dtype=np.float64)
    ref = Ts_a[int(np.argmax(w))]
    R = Rotation.from_matrix(Ts_a[:, :3, :3])
    ang = np.degrees((Rotation.from_matrix(ref[:3, :3]).inv() * R).magnitude())
    scale = max(float(np.linalg.norm(ref[:3, 3])), 0.1)
    near = (ang < deg) & (np.linalg.norm(Ts_a[:, :3, 3] - ref[:3, 3], axis=1) < frac_m * scale * 3)
    out = np.eye(4)
    out[:3, :3] = R[near].mean(weights=w[near]).as_matrix()
    out[:3, 3] = np.average(Ts_a[near, :3, 3], axis=0, weights=w[near])
    return out


def estimate_camera(
    table: F64,
    table_inliers: npt.ArrayLike,
    static: dict[str, tuple[F64, F64]],
    first_frame: dict[str, tuple[F64, F64]],
) -> CameraEstimate:
    """Place the demo camera in the world.

    Args:
        table: ``(T, 4, 4)`` PnP fits of the table/background points (``T_cam_world`` each).
        table_inliers: ``(T,)`` their inlier counts.
        static: Parts that never move: name -> (``T_cam_part``, scan ``T_world_part``).
        first_frame: Every found part: name -> (first ``T_cam_part``, scan ``T_world_part``).
    """
    n = np.asarray(table_inliers, dtype=np.float64)
    good = np.flatnonzero(n >= MIN_TABLE_INLIERS)
    if len(good):
        T_cam_world = _robust_mean(list(table[good]), list(n[good]))
        return CameraEstimate(np.linalg.inv(T_cam_world), "table", (), "")
    for source, group in (("static_parts", static), ("first_frame", first_frame)):
        if not group:
            continue
        names = tuple(sorted(group))
        cands = [T_cp @ np.linalg.inv(T_wp) for T_cp, T_wp in (group[n] for n in names)]
        T_cam_world = _robust_mean(cands, [1.0] * len(cands))
        if source == "static_parts":
            why = f"the table was not recognised; the camera is placed from the static part(s) {', '.join(names)}, assuming they stand where the scan saw them"
        else:
            why = "neither the table nor a static part was recognised; the camera is placed assuming the parts start where the scan saw them"
        return CameraEstimate(np.linalg.inv(T_cam_world), source, names, why)
    return CameraEstimate(
        np.eye(4), "first_frame", (), "no pose to place the camera from; using the identity"
    )
