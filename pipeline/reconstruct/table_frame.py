"""The world frame: the table plane gives z up and the origin; the user's hint gives metres.

The table is the largest RANSAC plane (open3d ``segment_plane``) whose normal
is within 35 degrees of the scan's "up" (photos are held roughly upright, so the
mean of the cameras' -y axes points up) with the cameras above it. The origin is
where the cameras' optical axes pass closest to each other (the object the
scan circles), dropped onto the plane.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import open3d as o3d

from ..errors import R2R2RError
from ..task.sections.reconstruct import ScaleHint

F64 = npt.NDArray[np.float64]
ScaleSource = Literal["two_points", "object_extent", "default"]
DEFAULT_CAMERA_DISTANCE_M = 0.4
MAX_TILT_DEG = 35.0


@dataclass(frozen=True)
class TableFrame:
    """The table plane and the rigid part of the world frame, in SfM units.

    Attributes:
        plane_sfm: ``(4,)`` plane ``a x + b y + c z + d = 0``, unit normal pointing up.
        R_world_sfm: ``(3, 3)`` rotation SfM -> world (world z = plane normal).
        origin_sfm: ``(3,)`` world origin in SfM coordinates (on the plane).
        inliers: Number of sparse points on the plane.
    """

    plane_sfm: F64
    R_world_sfm: F64
    origin_sfm: F64
    inliers: int

    def to_world(self, p_sfm: npt.ArrayLike, scale: float) -> F64:
        """Map ``(N, 3)`` SfM points to metric world points."""
        p = np.asarray(p_sfm, np.float64)
        return scale * (p - self.origin_sfm) @ self.R_world_sfm.T

    def T_world_sfm(self, scale: float) -> F64:
        """``(4, 4)`` similarity SfM -> world (rotation times ``scale``, translation)."""
        T = np.eye(4)
        T[:3, :3] = scale * self.R_world_sfm
        T[:3, 3] = -scale * self.R_world_sfm @ self.origin_sfm
        return T


def camera_centres(T_cam_sfm: F64) -> F64:
    """``(I, 3)`` camera centres from ``(I, 4, 4)`` world-to-camera matrices."""
    R = T_cam_sfm[:, :3, :3]
    t = T_cam_sfm[:, :3, 3]
    return -np.einsum("nji,nj->ni", R, t)


def axes_focus(centres: F64, forward: F64) -> F64:
    """The point closest (least squares) to every camera's optical axis."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in zip(centres, forward, strict=True):
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    return np.linalg.lstsq(A, b, rcond=None)[0]


def find_table(xyz: F64, T_cam_sfm: F64) -> TableFrame:
    """Fit the table plane and build the world axes.

    Args:
        xyz: ``(N, 3)`` sparse points in SfM units.
        T_cam_sfm: ``(I, 4, 4)`` registered cameras (world-to-camera, OpenCV).

    Raises:
        R2R2RError: when no plane roughly under the cameras holds enough points.
    """
    centres = camera_centres(T_cam_sfm)
    up = -T_cam_sfm[:, 1, :3].mean(0)
    up /= np.linalg.norm(up)
    forward = T_cam_sfm[:, 2, :3]
    focus = axes_focus(centres, forward)
    size = float(np.median(np.linalg.norm(centres - focus, axis=1)))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    rest = np.arange(len(xyz))
    best: tuple[int, F64] | None = None
    o3d.utility.random.seed(0)  # the same points give the same table
    for _ in range(4):
        if len(rest) < 30:
            break
        sub = pcd.select_by_index(rest.tolist())
        plane, inl = sub.segment_plane(0.01 * size, 3, 1000, probability=0.9999)
        plane = np.asarray(plane, np.float64)
        plane /= np.linalg.norm(plane[:3])
        if plane[:3] @ up < 0:
            plane = -plane
        cams_above = np.mean(centres @ plane[:3] + plane[3] > 0)
        tilt = np.degrees(np.arccos(np.clip(plane[:3] @ up, -1, 1)))
        if (
            tilt < MAX_TILT_DEG
            and cams_above > 0.9
            and len(inl) >= 30
            and (best is None or len(inl) > best[0])
        ):
            best = (len(inl), plane)
        rest = np.delete(rest, np.asarray(inl, np.int64))
    if best is None:
        raise R2R2RError(
            "no table plane found under the scanned objects (step: table frame); "
            "scan the objects standing on a flat, textured table with some table around them"
        )
    inliers, plane = best
    z = plane[:3]
    origin = focus - (focus @ z + plane[3]) * z
    x = (origin - centres[0]) - ((origin - centres[0]) @ z) * z
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return TableFrame(plane, np.stack([x, y, z]), origin, int(inliers))


def metric_scale(
    hint: ScaleHint | None, frame: TableFrame, T_cam_sfm: F64
) -> tuple[float, ScaleSource]:
    """Metres per SfM unit from a ``two_points`` hint, else from a typical scan distance.

    ``two_points``: the hint's points are in SfM units (``table.json`` gives the map).
    Otherwise the cameras are taken to be :data:`DEFAULT_CAMERA_DISTANCE_M` from
    the origin (median); an ``object_extent`` hint then corrects this once the
    objects are reconstructed (:func:`largest_object_extent`).

    Raises:
        R2R2RError: for a degenerate hint (missing or equal points).
    """
    if hint is not None and hint.kind == "two_points":
        if hint.point_a is None or hint.point_b is None:
            raise R2R2RError(
                "task.reconstruct.scale is 'two_points' but point_a or point_b is missing; set both"
            )
        d = float(np.linalg.norm(np.subtract(hint.point_a, hint.point_b)))
        if d <= 1e-9:
            raise R2R2RError(
                "task.reconstruct.scale: point_a and point_b are the same point; pick two distinct points"
            )
        return hint.distance_m / d, "two_points"
    centres = frame.to_world(camera_centres(T_cam_sfm), 1.0)
    return DEFAULT_CAMERA_DISTANCE_M / float(np.median(np.linalg.norm(centres, axis=1))), "default"


def largest_object_extent(xyz: F64, component: npt.NDArray[np.int64]) -> float:
    """Bounding-box diagonal of the largest object in its own axes (yaw about z), world units.

    Args:
        xyz: ``(N, 3)`` object surface points, world frame (table at z = 0).
        component: ``(N,)`` object index of each point.
    """
    import cv2

    best = 0.0
    for c in np.unique(component):
        p = xyz[component == c]
        if len(p) < 10:
            continue
        (_, _), (w, d), _ = cv2.minAreaRect(p[:, :2].astype(np.float32))
        best = max(best, float(np.sqrt(w * w + d * d + float(p[:, 2].max()) ** 2)))
    return best
