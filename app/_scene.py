"""Small geometry helpers for display: part meshes, outlines in the demo image, gizmo shapes."""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import trimesh

from pipeline.geometry.poses import as_matrix, compose, invert

from .artifacts import PartInfo

F64 = npt.NDArray[np.float64]

# MediaPipe's 21-landmark hand skeleton.
HAND_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (3, 4),
    (0, 5), (5, 6), (6, 7), (7, 8),
    (5, 9), (9, 10), (10, 11), (11, 12),
    (9, 13), (13, 14), (14, 15), (15, 16),
    (13, 17), (0, 17), (17, 18), (18, 19), (19, 20),
)  # fmt: skip


@functools.lru_cache(maxsize=64)
def _load_mesh(path: Path, mtime_ns: int) -> trimesh.Trimesh | None:
    del mtime_ns  # cache key only: a re-run replaces the file
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception:
        return None
    return mesh if isinstance(mesh, trimesh.Trimesh) and len(mesh.faces) else None


def part_mesh(part: PartInfo) -> trimesh.Trimesh:
    """The part's render mesh (part frame, metres), or a box of its extent when it has none."""
    if part.render_mesh is not None:
        mesh = _load_mesh(part.render_mesh, part.render_mesh.stat().st_mtime_ns)
        if mesh is not None:
            return mesh
    return trimesh.creation.box(extents=np.maximum(part.extent, 1e-3))


def outline_points(mesh: trimesh.Trimesh, n: int = 400) -> F64:
    """A few hundred vertices of a mesh (for projecting its silhouette), part frame."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if len(v) > n:
        v = v[np.linspace(0, len(v) - 1, n).astype(int)]
    # The box corners keep thin meshes' outlines closed.
    return np.concatenate([v, np.asarray(trimesh.bounds.corners(mesh.bounds), dtype=np.float64)])


def project(K: F64, T_cam_world: F64, p_world: F64) -> tuple[F64, npt.NDArray[np.bool_]]:
    """Pixel coordinates of world points in an OpenCV camera, and which lie in front of it."""
    M = as_matrix(T_cam_world)
    p = p_world @ M[:3, :3].T + M[:3, 3]
    front = p[:, 2] > 1e-4
    z = np.where(front, p[:, 2], 1.0)
    uv = (p[:, :2] / z[:, None]) @ K[:2, :2].T + K[:2, 2]
    return uv, front


def draw_outline(
    image: npt.NDArray[np.uint8],
    K: F64,
    T_world_cam: F64,
    T_world_part: F64,
    points_part: F64,
    colour: tuple[int, int, int],
    *,
    scale: float = 1.0,
    thickness: int = 2,
) -> None:
    """Draw the convex silhouette of a part on ``image`` (in place), given its pose."""
    T_cam_part = compose(invert(T_world_cam), T_world_part)
    uv, front = project(K, T_cam_part, points_part)
    uv = uv[front] * scale
    if len(uv) < 3 or not np.all(np.isfinite(uv)):
        return
    hull = cv2.convexHull(np.round(uv).astype(np.int32).reshape(-1, 1, 2))
    cv2.polylines(
        image, [hull], isClosed=True, color=colour, thickness=thickness, lineType=cv2.LINE_AA
    )


def draw_hand(
    image: npt.NDArray[np.uint8], uv: F64, colour: tuple[int, int, int], *, scale: float = 1.0
) -> None:
    """Draw one hand's 21 keypoints (pixels, NaN where unseen) and skeleton on ``image``."""
    uv = uv * scale
    ok = np.all(np.isfinite(uv), axis=-1)
    for a, b in HAND_EDGES:
        if ok[a] and ok[b]:
            cv2.line(
                image,
                tuple(np.round(uv[a]).astype(int)),
                tuple(np.round(uv[b]).astype(int)),
                colour,
                1,
                cv2.LINE_AA,
            )
    for i in np.flatnonzero(ok):
        cv2.circle(image, tuple(np.round(uv[i]).astype(int)), 2, colour, -1, cv2.LINE_AA)


def hand_segments(k3: F64) -> F64:
    """(S, 2, 3) line segments of the hand skeletons with both ends known; k3 is (H, 21, 3)."""
    segs = [
        (hand[a], hand[b])
        for hand in k3
        for a, b in HAND_EDGES
        if np.all(np.isfinite(hand[a])) and np.all(np.isfinite(hand[b]))
    ]
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 3)


def wedge(
    radius: float, yaw_min_deg: float, yaw_max_deg: float, *, segments: int = 24
) -> tuple[F64, npt.NDArray[np.int32]]:
    """A flat fan in the xy plane from yaw_min to yaw_max (degrees): vertices and faces."""
    a = np.deg2rad(np.linspace(yaw_min_deg, yaw_max_deg, max(2, segments)))
    rim = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], axis=1)
    vertices = np.concatenate([np.zeros((1, 3)), rim])
    faces = np.array([[0, i, i + 1] for i in range(1, len(rim))], dtype=np.int32)
    return vertices, faces


def gripper_mesh(width_m: float = 0.08, finger_len: float = 0.05) -> trimesh.Trimesh:
    """A parallel-jaw gripper drawn in its grasp frame: fingers along +z closing along y, palm at -z."""
    w = max(width_m, 0.01)
    finger = trimesh.creation.box(extents=(0.01, 0.008, finger_len))
    left = finger.copy()
    left.apply_translation((0.0, w / 2 + 0.004, -finger_len / 2 + 0.005))
    right = finger.copy()
    right.apply_translation((0.0, -w / 2 - 0.004, -finger_len / 2 + 0.005))
    palm = trimesh.creation.box(extents=(0.012, w + 0.016, 0.012))
    palm.apply_translation((0.0, 0.0, -finger_len + 0.0))
    stem = trimesh.creation.box(extents=(0.01, 0.01, 0.04))
    stem.apply_translation((0.0, 0.0, -finger_len - 0.02))
    out = trimesh.util.concatenate([left, right, palm, stem])
    assert isinstance(out, trimesh.Trimesh)
    return out


def nearest_point_on_ray(
    points: F64, origin: F64, direction: F64, *, max_dist: float = 0.01
) -> int | None:
    """Index of the point closest to the camera among those within ``max_dist`` of a click ray."""
    d = direction / max(np.linalg.norm(direction), 1e-12)
    rel = points - origin
    t = rel @ d
    perp = np.linalg.norm(rel - t[:, None] * d, axis=1)
    ok = (t > 0) & (perp <= np.maximum(max_dist, 0.004 * t))
    if not np.any(ok):
        return None
    idx = np.flatnonzero(ok)
    return int(idx[np.argmin(t[idx] + 5.0 * perp[idx])])
