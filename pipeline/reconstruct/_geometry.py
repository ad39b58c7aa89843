"""The scan's geometry before any part decision, kept in ``cache/`` between runs.

SfM, the table frame and the dense surface depend only on the photos and two
settings (the scale hint, the working image size). A re-run after a part edit
or a new cut reuses them, so it takes seconds instead of minutes, and, since
SfM is not deterministic, it keeps the world frame and the group ids that
the edits were made in.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import numpy.typing as npt
import open3d as o3d

from ..task import Workspace, hash_path
from ..task.sections.reconstruct import ReconstructSettings
from .table_frame import TableFrame

F64 = npt.NDArray[np.float64]
VERSION = "reconstruct-geometry-3"  # 2: K in OpenCV pixel coordinates; 3: mirrored runs out


@dataclass(frozen=True)
class Geometry:
    """Cameras, world frame, sparse points and dense surface of one scan, metres.

    Attributes:
        names: Every scan image, in the scan's order.
        registered: ``(I,)`` whether each image got a pose.
        K: ``(I, 3, 3)`` intrinsics in working pixels (NaN when unregistered).
        dist_k1: ``(I,)`` radial distortion.
        T_cam_world: ``(R, 4, 4)`` the registered cameras, world-to-camera.
        plane_sfm, R_world_sfm, origin_sfm, table_inliers: the :class:`TableFrame`.
        scale: SfM units to metres; ``scale_source`` where it came from.
        xyz: ``(N, 3)`` sparse points, world; ``rgb`` their colours; ``descriptors`` their SIFT.
        inside: ``(N,)`` whether each sparse point is in the object box.
        mean_reprojection_px: SfM's mean reprojection error.
        vertices, triangles, colours, normals: the dense surface (colours in [0, 1]).
        voxel: The dense fusion's voxel size, metres.
        stereo_pairs, sfm_models, features_per_image: for the report.
        warnings: What the geometry steps had to say (unregistered images, no scale hint).
        seconds: Wall time of each geometry step when it ran.
    """

    names: tuple[str, ...]
    registered: npt.NDArray[np.bool_]
    K: F64
    dist_k1: F64
    T_cam_world: F64
    plane_sfm: F64
    R_world_sfm: F64
    origin_sfm: F64
    table_inliers: int
    scale: float
    scale_source: str
    xyz: F64
    rgb: npt.NDArray[np.uint8]
    descriptors: npt.NDArray[np.uint8]
    inside: npt.NDArray[np.bool_]
    mean_reprojection_px: float
    vertices: F64
    triangles: npt.NDArray[np.int64]
    colours: F64
    normals: F64
    voxel: float
    stereo_pairs: int
    sfm_models: int
    features_per_image: int
    warnings: tuple[str, ...]
    seconds: dict[str, float]

    @property
    def frame(self) -> TableFrame:
        return TableFrame(self.plane_sfm, self.R_world_sfm, self.origin_sfm, self.table_inliers)

    def mesh(self) -> o3d.geometry.TriangleMesh:
        """The dense surface as an Open3D mesh."""
        m = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(self.vertices), o3d.utility.Vector3iVector(self.triangles)
        )
        m.vertex_colors = o3d.utility.Vector3dVector(self.colours)
        m.vertex_normals = o3d.utility.Vector3dVector(self.normals)
        return m


def geometry_key(ws: Workspace, settings: ReconstructSettings) -> str:
    """sha256 of what the geometry depends on: the scan's files and the two settings."""
    h = hashlib.sha256(VERSION.encode())
    hash_path(h, ws.scan_path(), ws.root)
    h.update(json.dumps(settings.scale.model_dump() if settings.scale else None).encode())
    h.update(str(settings.max_image_px).encode())
    return h.hexdigest()


def save_geometry(path: Path, key: str, g: Geometry) -> None:
    """Write ``g`` to ``path`` (``.npz``, no pickles) under ``key``; atomically."""
    arrays: dict[str, object] = {}
    for f in fields(g):
        v = getattr(g, f.name)
        arrays[f.name] = (
            np.array(json.dumps(v)) if f.name in ("warnings", "seconds") else np.asarray(v)
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, key=np.array(key), **arrays)  # pyright: ignore[reportArgumentType]
    tmp.replace(path)


def load_geometry(path: Path, key: str) -> Geometry | None:
    """The geometry saved under ``key``, or None (missing, another key, unreadable)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            if str(f["key"]) != key:
                return None
            raw = {k: f[k] for k in f.files if k != "key"}
    except (OSError, KeyError, ValueError):
        return None
    try:
        return Geometry(
            names=tuple(str(n) for n in raw["names"]),
            registered=raw["registered"].astype(bool),
            K=raw["K"].astype(np.float64),
            dist_k1=raw["dist_k1"].astype(np.float64),
            T_cam_world=raw["T_cam_world"].astype(np.float64),
            plane_sfm=raw["plane_sfm"].astype(np.float64),
            R_world_sfm=raw["R_world_sfm"].astype(np.float64),
            origin_sfm=raw["origin_sfm"].astype(np.float64),
            table_inliers=int(raw["table_inliers"]),
            scale=float(raw["scale"]),
            scale_source=str(raw["scale_source"]),
            xyz=raw["xyz"].astype(np.float64),
            rgb=raw["rgb"].astype(np.uint8),
            descriptors=raw["descriptors"].astype(np.uint8),
            inside=raw["inside"].astype(bool),
            mean_reprojection_px=float(raw["mean_reprojection_px"]),
            vertices=raw["vertices"].astype(np.float64),
            triangles=raw["triangles"].astype(np.int64),
            colours=raw["colours"].astype(np.float64),
            normals=raw["normals"].astype(np.float64),
            voxel=float(raw["voxel"]),
            stereo_pairs=int(raw["stereo_pairs"]),
            sfm_models=int(raw["sfm_models"]),
            features_per_image=int(raw["features_per_image"]),
            warnings=tuple(json.loads(str(raw["warnings"]))),
            seconds=dict(json.loads(str(raw["seconds"]))),
        )
    except (KeyError, ValueError, TypeError):
        return None
