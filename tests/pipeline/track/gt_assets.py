"""TEST FIXTURE: ``assets/`` built from a synthetic task's ``ground_truth/``, not by reconstruct.

Until ``pipeline.reconstruct`` lands, the track tests and the benchmark need
the files reconstruct will write (``features.npz``, ``parts.json``,
``cameras.json``, part meshes). This builds them from the exact synthetic
ground truth the way reconstruct would from a perfect reconstruction: SIFT on
the scan photos, each keypoint back-projected (open3d ray casting) onto the GT
meshes posed at scan time or onto the table top, so the 3D points, the
descriptors and the part labels are what a flawless SfM would give. The part
frames follow ``docs/formats.md`` (origin at the part's centroid, world axes),
not the ground truth's (origin at the bottom), as reconstruct's will.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import trimesh

from pipeline.geometry import as_matrix, pose
from pipeline.task import Workspace, inputs_digest, write_manifest
from pipeline.track.initialise import root_sift

TABLE_HALF = (0.75, 0.55)  # the synthetic table top (pipeline.synthetic._scene), z = 0


def _posed_mesh(gt: Path, part: dict) -> trimesh.Trimesh:
    mesh = trimesh.load(gt / part["mesh"], force="mesh", process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    mesh = mesh.copy()
    mesh.apply_transform(as_matrix(np.asarray(part["T_world_part_scan"], dtype=np.float64)))
    return mesh


def build_gt_assets(ws: Workspace, *, sift_features: int = 2500) -> None:
    """Write ``assets/`` for ``ws`` from its ``ground_truth/`` (see the module docstring)."""
    gt = ws.ground_truth_dir
    scene = json.loads((gt / "scene.json").read_text())
    cams = json.loads((gt / "scan_cameras.json").read_text())
    assets = ws.assets_dir
    assets.mkdir(parents=True, exist_ok=True)
    names = [p["name"] for p in scene["parts"]]
    K = np.asarray(cams["K"], dtype=np.float64)

    rc = o3d.t.geometry.RaycastingScene()
    geometry_part: dict[int, int] = {}
    parts_doc = []
    for i, p in enumerate(scene["parts"]):
        mesh = _posed_mesh(gt, p)
        lo, hi = mesh.bounds
        centre = (lo + hi) / 2
        gid = rc.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),  # pyright: ignore[reportCallIssue]
            o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),  # pyright: ignore[reportCallIssue]
        )
        geometry_part[int(gid)] = i
        local = mesh.copy()
        local.apply_translation(-centre)
        folder = assets / "parts" / str(i)
        folder.mkdir(parents=True, exist_ok=True)
        trimesh.Trimesh(local.vertices, local.faces, process=False).export(folder / "render.obj")
        trimesh.Trimesh(local.vertices, local.faces, process=False).export(folder / "grasp.obj")
        parent = p.get("parent")
        parts_doc.append(
            {
                "id": i,
                "name": p["name"],
                "role": "part",
                "parent": names.index(parent) if parent else None,
                "groups": [i],
                "T_world_part": pose(xyz=centre).tolist(),
                "extent": (hi - lo).tolist(),
                "render_mesh": f"parts/{i}/render.obj",
                "texture": None,
                "grasp_mesh": f"parts/{i}/grasp.obj",
            }
        )
    hx, hy = TABLE_HALF
    table_v = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], np.float32)
    table_id = rc.add_triangles(
        o3d.core.Tensor(table_v),  # pyright: ignore[reportCallIssue]
        o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)),  # pyright: ignore[reportCallIssue]
    )
    geometry_part[int(table_id)] = -1

    sift = cv2.SIFT.create(nfeatures=sift_features, contrastThreshold=0.02)
    xyz, desc, label, images = [], [], [], []
    Kinv = np.linalg.inv(K)
    scan_dir = ws.scan_path()
    for im in cams["images"]:
        gray = cv2.imread(str(scan_dir / im["file"]), cv2.IMREAD_GRAYSCALE)
        assert gray is not None, im["file"]
        kps, d = sift.detectAndCompute(gray, None)
        if d is None:
            continue
        uv = np.array([k.pt for k in kps], np.float64)
        T_wc = as_matrix(np.asarray(im["T_world_cam"], dtype=np.float64))
        dirs = (np.c_[uv, np.ones(len(uv))] @ Kinv.T) @ T_wc[:3, :3].T
        rays = np.c_[np.broadcast_to(T_wc[:3, 3], dirs.shape), dirs].astype(np.float32)
        hit = rc.cast_rays(o3d.core.Tensor(rays))  # pyright: ignore[reportCallIssue]
        t = hit["t_hit"].numpy()
        gid = hit["geometry_ids"].numpy().astype(np.int64)
        ok = np.isfinite(t)
        xyz.append(T_wc[:3, 3] + dirs[ok] * t[ok, None])
        desc.append(root_sift(d[ok]).astype(np.uint8))  # stored as pycolmap stores them
        label.append(np.array([geometry_part[int(g)] for g in gid[ok]], np.int32))
        images.append(
            {
                "file": im["file"],
                "registered": True,
                "K": K.tolist(),
                "T_world_cam": im["T_world_cam"],
            }
        )

    np.savez(
        assets / "features.npz",
        xyz=np.concatenate(xyz).astype(np.float32),
        descriptors=np.concatenate(desc),
        part=np.concatenate(label),
    )
    pts = np.concatenate(xyz).astype(np.float32)
    np.savez(
        assets / "points.npz",
        xyz=pts,
        rgb=np.zeros((len(pts), 3), np.uint8),
        group=np.concatenate(label),
        normal=np.zeros_like(pts),
    )
    (assets / "parts.json").write_text(json.dumps({"parts": parts_doc}, indent=2))
    (assets / "cameras.json").write_text(
        json.dumps({"width": cams["width"], "height": cams["height"], "images": images}, indent=2)
    )
    (assets / "table.json").write_text(
        json.dumps(
            {
                "T_world_sfm": pose().tolist(),
                "scale": 1.0,
                "plane_sfm": [0, 0, 1, 0],
                "scale_source": "default",
            }
        )
    )
    (assets / "report.json").write_text(
        json.dumps({"fixture": "tests.pipeline.track.gt_assets", "warnings": []})
    )
    write_manifest(ws, "reconstruct", inputs_digest(ws, "reconstruct"), fixture="ground_truth")
