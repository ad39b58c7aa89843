"""Accuracy against ground truth, for tests and benchmarks (never read by a stage).

Cameras are compared after a similarity alignment of their centres (Umeyama,
open3d's point-to-point estimator with scaling); surfaces by the one-sided
Chamfer distance from the reconstruction to the true mesh.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import open3d as o3d

F64 = npt.NDArray[np.float64]


def similarity(src: F64, dst: F64) -> F64:
    """``(4, 4)`` similarity ``s R x + t`` taking ``(N, 3)`` ``src`` points onto ``dst`` (least squares)."""
    a = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(src, np.float64)))
    b = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(dst, np.float64)))
    corres = o3d.utility.Vector2iVector(
        np.c_[np.arange(len(src)), np.arange(len(src))].astype(np.int32)
    )
    est = o3d.pipelines.registration.TransformationEstimationPointToPoint(with_scaling=True)
    return np.asarray(est.compute_transformation(a, b, corres), np.float64)


def camera_rotation_errors_deg(T_world_cam_est: F64, T_world_cam_gt: F64) -> tuple[F64, F64]:
    """Per-camera rotation error (degrees) after aligning the estimated centres to the true ones.

    Args:
        T_world_cam_est: ``(I, 4, 4)`` estimated camera-to-world.
        T_world_cam_gt: ``(I, 4, 4)`` true camera-to-world.

    Returns:
        ``(errors (I,), S (4, 4))`` where ``S`` maps the estimate onto the truth.
    """
    S = similarity(T_world_cam_est[:, :3, 3], T_world_cam_gt[:, :3, 3])
    R_align = S[:3, :3] / np.cbrt(np.linalg.det(S[:3, :3]))
    errs = []
    for Te, Tg in zip(T_world_cam_est, T_world_cam_gt, strict=True):
        dR = (R_align @ Te[:3, :3]).T @ Tg[:3, :3]
        errs.append(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))))
    return np.asarray(errs), S


def chamfer_to_mesh(points: F64, meshes: list[o3d.geometry.TriangleMesh]) -> F64:
    """Distance from each ``(N, 3)`` point to the nearest surface of ``meshes``."""
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
            o3d.core.Tensor(np.asarray(m.triangles, np.uint32)),
        )
    d = scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32)))
    return np.asarray(d.numpy(), np.float64)


def psnr(a: npt.NDArray[np.uint8], b: npt.NDArray[np.uint8], mask: npt.NDArray[np.bool_]) -> float:
    """PSNR (dB) of two images over the ``mask`` pixels."""
    if not np.any(mask):
        return float("nan")
    diff = a[mask].astype(np.float64) - b[mask].astype(np.float64)
    mse = float(np.mean(diff**2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def exposure_matched_psnr(
    render: npt.NDArray[np.uint8], photo: npt.NDArray[np.uint8], mask: npt.NDArray[np.bool_]
) -> float:
    """PSNR (dB) over ``mask`` after scaling each colour channel of ``render`` onto ``photo``.

    A held-out photo has its own exposure and white balance, which no texture can know;
    the three least-squares gains take that out (the colour-corrected PSNR of view-synthesis
    papers), leaving what the texture and the geometry get wrong.
    """
    if not np.any(mask):
        return float("nan")
    a = render[mask].astype(np.float64)
    b = photo[mask].astype(np.float64)
    gain = (a * b).sum(axis=0) / np.maximum((a * a).sum(axis=0), 1e-12)
    mse = float(np.mean((a * gain - b) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def load_gt_meshes(ground_truth: Path) -> dict[str, o3d.geometry.TriangleMesh]:
    """The true part meshes posed in the world at scan time, by part name."""
    import json

    from ..geometry.poses import as_matrix

    scene = json.loads((ground_truth / "scene.json").read_text())
    out = {}
    for p in scene["parts"]:
        m = o3d.io.read_triangle_mesh(str(ground_truth / p["mesh"]))
        m.transform(as_matrix(np.asarray(p["T_world_part_scan"], np.float64)))
        out[p["name"]] = m
    return out
