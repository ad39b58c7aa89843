"""A part's render mesh as tracking uses it: its image region and ray casting onto it.

Flow points found on the part's image (corners inside its projected outline)
are given 3D anchors on the model by casting their camera rays onto the mesh
at the current pose (open3d's ray caster). That keeps many points on a part
even when the few SIFT matches are covered by a hand.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


class PartSurface:
    """The mesh of one part (part frame, metres), ready for projection and ray casting."""

    def __init__(self, vertices: F64, faces: npt.NDArray[np.int64]) -> None:
        import open3d as o3d

        self.vertices = np.asarray(vertices, dtype=np.float64)
        step = max(1, len(self.vertices) // 3000)
        self._outline = self.vertices[::step]
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(self.vertices.astype(np.float32)),  # pyright: ignore[reportCallIssue]
            o3d.core.Tensor(np.asarray(faces, dtype=np.uint32)),  # pyright: ignore[reportCallIssue]
        )

    @staticmethod
    def load(path: Path | None) -> PartSurface | None:
        """The mesh at ``path``, or None when there is none or it cannot be read."""
        if path is None:
            return None
        import trimesh

        try:
            mesh = trimesh.load(path, force="mesh", process=False)
        except (ValueError, OSError):
            return None
        v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
        f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
        return PartSurface(v, f) if len(v) and len(f) else None

    def outline_mask(
        self, T_cam_part: F64, K: F64, shape: tuple[int, int]
    ) -> npt.NDArray[np.uint8] | None:
        """Filled convex outline of the part in the image (255 inside), or None when behind the camera."""
        p = self._outline @ T_cam_part[:3, :3].T + T_cam_part[:3, 3]
        p = p[p[:, 2] > 1e-3]
        if len(p) < 3:
            return None
        uv = (p @ K.T)[:, :2] / p[:, 2:3]
        hull = cv2.convexHull(np.round(uv).astype(np.int32))
        mask = np.zeros(shape, np.uint8)
        cv2.fillConvexPoly(mask, hull, 255)
        return mask

    def backproject(self, T_cam_part: F64, K: F64, xy: F64) -> tuple[F32, npt.NDArray[np.bool_]]:
        """Model points (part frame) under pixels ``xy (N, 2)``, and which rays hit a front face."""
        import open3d as o3d

        d_cam = np.c_[xy, np.ones(len(xy))] @ np.linalg.inv(K).T
        R, t = T_cam_part[:3, :3], T_cam_part[:3, 3]
        origin = -R.T @ t
        d = d_cam @ R  # R^T d for each row
        rays = np.c_[np.broadcast_to(origin, d.shape), d].astype(np.float32)
        hit = self._scene.cast_rays(o3d.core.Tensor(rays))  # pyright: ignore[reportCallIssue]
        t_hit = hit["t_hit"].numpy()
        normal = hit["primitive_normals"].numpy()
        ok = np.isfinite(t_hit)
        ok &= np.einsum("ij,ij->i", normal, d) < 0  # facing the camera
        pts = origin + d * np.where(ok, t_hit, 0.0)[:, None]
        return pts.astype(np.float32), ok
