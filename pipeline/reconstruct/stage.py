"""``run_reconstruct``: scan -> ``assets/`` (cameras, table frame, points, groups, part meshes).

Everything is built in a temporary folder beside ``assets/`` and swapped in
at the end, so a failure leaves the previous good assets untouched.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import open3d as o3d

from ..errors import R2R2RError
from ..geometry.poses import from_matrix, pose
from ..progress import ProgressFn, report
from ..task import Workspace, inputs_digest, require_upstream, write_manifest
from ..task.sections.reconstruct import ReconstructSettings
from ._geometry import Geometry, geometry_key, load_geometry, save_geometry
from .dense import fuse
from .exposure import normalised, view_gains
from .groups import apply_edits, build_hierarchy, group_id, hierarchy_json, part_labels, parts_at
from .images import ScanImages, load_scan
from .meshes import View, decimate, grasp_mesh, render_asset, submesh, write_render_mesh
from .refine import refine_surface, search_range
from .sfm import run_sfm
from .table_frame import camera_centres, find_table, largest_object_extent, metric_scale

STAGE = "reconstruct"
F64 = npt.NDArray[np.float64]
STEPS = ("images", "sfm", "table", "dense", "groups", "meshes", "write")


@dataclass(frozen=True)
class ReconstructResult:
    """What the stage made (also in ``assets/report.json``)."""

    registered: int
    images: int
    mean_reprojection_px: float
    sparse_points: int
    dense_points: int
    parts: tuple[str, ...]
    scale_source: str
    seconds: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def _json(path: Path, doc: Any) -> None:
    path.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")


def object_box(xyz: F64, centres: F64) -> tuple[F64, F64, npt.NDArray[np.bool_]]:
    """World box around the scanned objects and which ``(N, 3)`` points are in it.

    Object points stand above the table, nearer the origin than the cameras
    (horizontally) and lower than the median camera.
    """
    radius = 0.7 * float(np.min(np.linalg.norm(centres[:, :2], axis=1)))
    top = float(np.median(centres[:, 2]))
    sel = (xyz[:, 2] > 0.01) & (np.linalg.norm(xyz[:, :2], axis=1) < radius) & (xyz[:, 2] < top)
    if sel.sum() < 20:
        raise R2R2RError(
            "found almost nothing standing on the table (step: object box); keep the objects in the middle of every photo"
        )
    lo, hi = np.percentile(xyz[sel], [1, 99], axis=0)
    margin = 0.1 * (hi - lo) + 0.01
    lo, hi = lo - margin, hi + margin
    lo[2] = 0.0
    inside = np.all((xyz >= lo) & (xyz <= hi), axis=1) & (xyz[:, 2] > 0.006)
    return lo, hi, inside


def run_reconstruct(
    ws: Workspace,
    *,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    texture_held_out: Collection[str] = (),
) -> ReconstructResult:
    """Reconstruct the scan into part assets under ``assets/``.

    Args:
        ws: The task.
        progress: Called as the steps finish.
        cancel: Set to stop at the next step.
        texture_held_out: Scan image names used for the geometry but not for the textures,
            so that renders of the textures can be judged on photos they were not made from
            (``benchmarks/reconstruct.py``); empty for real use.

    Raises:
        R2R2RError: for an unusable scan (names the images or the step).
    """
    require_upstream(ws, STAGE)
    task = ws.load()
    digest = inputs_digest(ws, STAGE, task)
    settings = task.reconstruct
    tmp = ws.root / f".assets.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        result = _build(ws, tmp, settings, progress, cancel, frozenset(texture_held_out))
        old = ws.root / f".assets.old-{os.getpid()}"
        shutil.rmtree(tmp / "work", ignore_errors=True)
        if ws.assets_dir.exists():
            ws.assets_dir.rename(old)
        tmp.rename(ws.assets_dir)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    write_manifest(ws, STAGE, digest, parts=list(result.parts), registered=result.registered)
    return result


def _build(
    ws: Workspace,
    out: Path,
    settings: Any,
    progress: ProgressFn | None,
    cancel: threading.Event | None,
    held_out: frozenset[str],
) -> ReconstructResult:
    seconds: dict[str, float] = {}
    warnings: list[str] = []
    clock = [time.perf_counter()]

    def step(name: str) -> None:
        now = time.perf_counter()
        seconds[name] = round(now - clock[0], 3)
        clock[0] = now
        report(progress, STAGE, STEPS.index(name) + 1, len(STEPS), name)
        if cancel is not None and cancel.is_set():
            raise R2R2RError("reconstruction cancelled")

    work = out / "work"
    scan = load_scan(ws.scan_path(), work / "images", settings.max_image_px)
    warnings += [f"dropped {d}" for d in scan.dropped]
    step("images")
    key = geometry_key(ws, settings)
    cached = ws.cache_dir / "reconstruct_geometry.npz"
    geo = load_geometry(cached, key)
    from_cache = geo is not None and geo.names == scan.names
    if geo is None or not from_cache:
        geo = _scan_geometry(scan, work, settings, cancel, step)
        save_geometry(cached, key, geo)
    else:
        for name in ("sfm", "table", "dense"):
            step(name)  # progress and per-step seconds as in a full run (about 0 s each)
    warnings += list(geo.warnings)
    reg = geo.registered
    names = [n for n, r in zip(geo.names, reg, strict=True) if r]
    T_cw, xyz, inside, voxel = geo.T_cam_world, geo.xyz, geo.inside, geo.voxel
    scale, source, frame = geo.scale, geo.scale_source, geo.frame
    mesh = geo.mesh()

    pts = np.asarray(mesh.vertices)
    rgb = np.clip(np.asarray(mesh.vertex_colors) * 255, 0, 255).astype(np.uint8)
    nrm = np.asarray(mesh.vertex_normals)
    h = build_hierarchy(pts, rgb, nrm)
    drafts = apply_edits(h, parts_at(h, settings.cut_scale), settings.part_edits)
    label = part_labels(h, drafts)
    step("groups")

    views = [
        View(
            image=cv2.cvtColor(
                cv2.undistort(cv2.imread(str(scan.folder / n)), K, np.array([k1, 0, 0, 0])),
                cv2.COLOR_BGR2RGB,
            ),
            K=K,
            T_cam_world=T,
        )
        for n, K, k1, T in zip(names, geo.K[reg], geo.dist_k1[reg], T_cw, strict=True)
        if n not in held_out
    ]
    occluders = o3d.t.geometry.RaycastingScene()
    occluders.add_triangles(
        o3d.core.Tensor(pts.astype(np.float32)),
        o3d.core.Tensor(np.asarray(mesh.triangles).astype(np.uint32)),
    )
    gains = view_gains(pts, nrm, views, occluders) if views else np.ones((0, 3))
    views = normalised(views, gains)
    parts_doc: list[dict[str, Any]] = []
    part_index: dict[int, int] = {}
    for i, d in enumerate(drafts):
        if d.role != "part":
            continue
        v, f = submesh(mesh, label, i)
        if len(f) < 20:
            warnings.append(
                f"part {d.name} has too little surface for a mesh; merged into the background"
            )
            label[label == i] = -1
            continue
        pid = len(parts_doc)
        part_index[i] = pid
        centre = v.mean(0)
        dv, df = decimate(v, f, settings.render_triangles)
        dv, df = refine_surface(dv, df, views, occluders, search_range(voxel))
        rv, rf, ruv, tex = render_asset(dv, df, settings.render_triangles, views, occluders)
        folder = out / "parts" / str(pid)
        write_render_mesh(folder, rv - centre, rf, ruv, tex)
        g = grasp_mesh(v - centre, f, settings.grasp_triangles, floor_z=-float(centre[2]))
        g.export(folder / "grasp.obj")
        parts_doc.append(
            {
                "id": pid,
                "name": d.name,
                "role": "part",
                "parent": None,
                "groups": [group_id(k) for k in d.nodes],
                "T_world_part": pose(xyz=centre).tolist(),
                "extent": (v.max(0) - v.min(0)).tolist(),
                "render_mesh": f"parts/{pid}/render.obj",
                "texture": f"parts/{pid}/texture.png",
                "grasp_mesh": f"parts/{pid}/grasp.obj",
                "grasp_solid": str(g.metadata.get("solid", "filled")),
                "_object": int(np.bincount(h.leaf_object[list(d.leaves)]).argmax()),
                "_size": len(d.leaves),
            }
        )
    if not parts_doc:
        raise R2R2RError(
            "no part is left after the edits (step: part groups); undo an 'assign' edit"
        )
    # The largest part of each object is its body; the others hang from it (drawer -> cabinet).
    for p in parts_doc:
        same = [q for q in parts_doc if q["_object"] == p["_object"]]
        body = max(same, key=lambda q: q["_size"])
        p["parent"] = None if body is p else body["id"]
    for p in parts_doc:
        del p["_object"], p["_size"]
    for d in drafts:
        if d.role != "part":
            parts_doc.append(
                {
                    "id": len(parts_doc),
                    "name": d.name,
                    "role": d.role,
                    "parent": None,
                    "groups": [group_id(k) for k in d.nodes],
                    "T_world_part": pose().tolist(),
                    "extent": [0.0, 0.0, 0.0],
                    "render_mesh": None,
                    "texture": None,
                    "grasp_mesh": None,
                }
            )
    point_part = np.array([part_index.get(int(k), -1) for k in label], np.int32)
    step("meshes")

    # Sparse features: part of the nearest dense point (if close), for tracking initialisation.
    tree = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)))
    feat_part = np.full(len(xyz), -1, np.int32)
    for j in np.flatnonzero(inside):
        _, idx, d2 = tree.search_knn_vector_3d(xyz[j], 1)
        if len(idx) and d2[0] < (3 * voxel) ** 2:
            feat_part[j] = point_part[idx[0]]
    np.savez(
        out / "features.npz",
        xyz=xyz.astype(np.float32),
        descriptors=geo.descriptors,
        part=feat_part,
    )
    leaf = h.point_leaf.astype(np.int32)
    bg = ~inside
    np.savez(
        out / "points.npz",
        xyz=np.r_[pts, xyz[bg]].astype(np.float32),
        rgb=np.r_[rgb, geo.rgb[bg]].astype(np.uint8),
        group=np.r_[leaf, np.full(int(bg.sum()), -1, np.int32)],
        normal=np.r_[nrm, np.zeros((int(bg.sum()), 3))].astype(np.float32),
    )
    _json(out / "hierarchy.json", hierarchy_json(h, settings.cut_scale))
    _json(out / "parts.json", {"parts": parts_doc})
    T_world_sfm = frame.T_world_sfm(scale)
    _json(
        out / "table.json",
        {
            "T_world_sfm": from_matrix(
                np.c_[np.r_[frame.R_world_sfm, np.zeros((1, 3))], T_world_sfm[:, 3]]
            ).tolist(),
            "scale": scale,
            "plane_sfm": frame.plane_sfm.tolist(),
            "scale_source": source,
        },
    )
    images = []
    k = 0
    for n, r in zip(geo.names, reg, strict=True):
        if r:
            images.append(
                {
                    "file": n,
                    "registered": True,
                    "K": geo.K[reg][k].tolist(),
                    "T_world_cam": from_matrix(np.linalg.inv(T_cw[k])).tolist(),
                }
            )
            k += 1
        else:
            images.append({"file": n, "registered": False, "K": None, "T_world_cam": None})
    _json(out / "cameras.json", {"width": scan.width, "height": scan.height, "images": images})
    step("write")
    names_out = tuple(p["name"] for p in parts_doc if p["role"] == "part")
    result = ReconstructResult(
        registered=int(reg.sum()),
        images=len(reg),
        mean_reprojection_px=geo.mean_reprojection_px,
        sparse_points=len(xyz),
        dense_points=len(pts),
        parts=names_out,
        scale_source=source,
        seconds=seconds,
        warnings=tuple(warnings),
    )
    _json(
        out / "report.json",
        {
            "seconds": seconds,
            "seconds_total": round(sum(seconds.values()), 3),
            "registered": result.registered,
            "images": result.images,
            "mean_reprojection_px": round(result.mean_reprojection_px, 4),
            "sparse_points": result.sparse_points,
            "dense_points": result.dense_points,
            "stereo_pairs": geo.stereo_pairs,
            "sfm_models": geo.sfm_models,
            "features_per_image": geo.features_per_image,
            "geometry_from_cache": from_cache,
            "parts_found": len(names_out),
            "parts": list(names_out),
            "scale_source": source,
            "exposure_gains": [round(float(gains.min()), 4), round(float(gains.max()), 4)]
            if len(gains)
            else None,
            "warnings": list(warnings),
        },
    )
    return result


def _scan_geometry(
    scan: ScanImages,
    work: Path,
    settings: ReconstructSettings,
    cancel: threading.Event | None,
    step: Callable[[str], None],
) -> Geometry:
    """SfM, the table frame and metric scale, the object box and the dense surface."""
    warnings: list[str] = []
    t0 = time.perf_counter()
    sfm = run_sfm(scan, work / "sfm", cancel=cancel)
    reg = sfm.registered
    missing = [n for n, r in zip(sfm.names, reg, strict=True) if not r]
    if missing:
        warnings.append(f"{len(missing)} images not registered: {', '.join(missing[:8])}")
    if sfm.mirrored:
        warnings.append(
            f"left out {', '.join(sfm.mirrored)}: registered as if seen from the far side of "
            "the scene (a near-symmetric object); photos closer together there would place them"
        )
    step("sfm")

    T_sfm = sfm.T_cam_sfm[reg]
    frame = find_table(sfm.xyz, T_sfm)
    hint = settings.scale
    scale, source = metric_scale(hint, frame, T_sfm)
    if hint is None:
        warnings.append(
            "no scale hint in task.reconstruct.scale: assumed the camera was 0.4 m from the objects; "
            "set two points and their distance, or the objects' extent, for true metres"
        )
    T_cw = _cams_world(T_sfm, frame, scale)
    xyz = frame.to_world(sfm.xyz, scale)
    lo, hi, inside = object_box(xyz, camera_centres(T_cw))
    step("table")

    names = [n for n, r in zip(sfm.names, reg, strict=True) if r]
    dense = fuse(scan.folder, names, sfm.K[reg], sfm.dist_k1[reg], T_cw, (lo, hi), cancel=cancel)
    mesh = dense.mesh
    voxel = dense.voxel
    if hint is not None and hint.kind == "object_extent":
        labels, _, _ = mesh.cluster_connected_triangles()
        tri = np.asarray(mesh.triangles)
        comp = np.zeros(len(mesh.vertices), np.int64)
        comp[tri.reshape(-1)] = np.repeat(np.asarray(labels, np.int64), 3)
        extent = largest_object_extent(np.asarray(mesh.vertices), comp)
        if extent <= 0:
            raise R2R2RError(
                "task.reconstruct.scale is 'object_extent' but no object was found; use 'two_points'"
            )
        factor = hint.distance_m / extent
        scale, source = scale * factor, "object_extent"
        T_cw[:, :3, 3] *= factor
        xyz = xyz * factor
        mesh.scale(factor, center=np.zeros(3))
        voxel *= factor
    step("dense")
    return Geometry(
        names=tuple(sfm.names),
        registered=reg,
        K=sfm.K,
        dist_k1=sfm.dist_k1,
        T_cam_world=T_cw,
        plane_sfm=frame.plane_sfm,
        R_world_sfm=frame.R_world_sfm,
        origin_sfm=frame.origin_sfm,
        table_inliers=frame.inliers,
        scale=float(scale),
        scale_source=source,
        xyz=xyz,
        rgb=sfm.rgb,
        descriptors=sfm.descriptors,
        inside=inside,
        mean_reprojection_px=sfm.mean_reprojection_px,
        vertices=np.asarray(mesh.vertices),
        triangles=np.asarray(mesh.triangles, np.int64),
        colours=np.asarray(mesh.vertex_colors),
        normals=np.asarray(mesh.vertex_normals),
        voxel=float(voxel),
        stereo_pairs=dense.pairs,
        sfm_models=sfm.models,
        features_per_image=sfm.features_per_image,
        warnings=tuple(warnings),
        seconds={"geometry": round(time.perf_counter() - t0, 3)},
    )


def _cams_world(T_cam_sfm: F64, frame: Any, scale: float) -> F64:
    """World-to-camera matrices in metres: ``R = R_c R_ws^T``, ``t = s (R_c o + t_c)``."""
    out = np.tile(np.eye(4), (len(T_cam_sfm), 1, 1))
    for k, T in enumerate(T_cam_sfm):
        out[k, :3, :3] = T[:3, :3] @ frame.R_world_sfm.T
        out[k, :3, 3] = scale * (T[:3, :3] @ frame.origin_sfm + T[:3, 3])
    return out
