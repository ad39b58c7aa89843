"""TEST FIXTURE: the plan stage's inputs written from a synthetic task's ``ground_truth/``.

Until ``r2r2r reconstruct`` and ``r2r2r track`` run end to end on the examples,
the plan tests and ``benchmarks/plan.py`` need the files those stages write:
``assets/parts.json`` + ``parts/<id>/grasp.obj`` and ``track/track.npz``,
``hands.npz``, ``events.json`` (docs/formats.md). This writes them from the
exact ground truth, as perfect upstream stages would: part frames re-based to
formats.md's convention (origin at the part's bounding-box centre at scan time,
world axes), buried faces of the overlapping primitives dropped (a reconstructed
grasp mesh is one outer surface), the ground-truth part poses as the track, the rendered hand's
thumb and index tips as keypoints 4 and 8 and a wrist (keypoint 0) 8 cm back
along the palm's finger axis, and the true grasp/release frames and joints.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from pipeline.geometry import as_matrix, compose, invert, pose
from pipeline.task import Workspace, write_manifest

WRIST_BACK_M = 0.08


def outer_surface(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The ground truth's union of primitives without the faces buried inside other primitives.

    A reconstructed grasp mesh is one outer surface; the synthetic meshes overlap
    primitives, whose hidden faces would give the antipodal sampler contacts inside the part.
    """
    pieces = mesh.split(only_watertight=False)
    closed = [p for p in pieces if p.is_watertight]
    kept = []
    for piece in pieces:
        centres = piece.triangles_center
        buried = np.zeros(len(centres), bool)
        for other in closed:
            if other is not piece:
                buried |= other.contains(centres)
        if (~buried).any():
            kept.append(piece.submesh([np.flatnonzero(~buried)], append=True))
    out = trimesh.util.concatenate(kept)
    assert isinstance(out, trimesh.Trimesh)
    return out


def write_plan_inputs(ws: Workspace) -> None:
    """Write ``assets/`` and ``track/`` for ``ws`` from its ``ground_truth/`` (see the module docstring)."""
    gt = ws.ground_truth_dir
    scene = json.loads((gt / "scene.json").read_text())
    with np.load(gt / "demo.npz") as z:
        demo = {k: z[k] for k in z.files}
    names = [str(n) for n in demo["part_names"]]
    assets = ws.assets_dir
    parts_doc = []
    rebase = []
    for p in scene["parts"]:
        textured = trimesh.load(gt / p["mesh"], force="mesh")
        assert isinstance(textured, trimesh.Trimesh)
        mesh = trimesh.Trimesh(
            textured.vertices, textured.faces, process=True
        )  # geometry only: welds UV seams
        T_scan = np.asarray(p["T_world_part_scan"], np.float64)
        posed = mesh.copy()
        posed.apply_transform(as_matrix(T_scan))
        centre = posed.bounds.mean(axis=0)
        T_world_new = pose(xyz=centre)
        T_gt_new = compose(invert(T_scan), T_world_new)
        rebase.append(T_gt_new)
        local = outer_surface(posed)
        local.apply_translation(-centre)
        folder = assets / "parts" / p["name"]
        folder.mkdir(parents=True, exist_ok=True)
        local.export(folder / "grasp.obj")
        parts_doc.append(
            {
                "id": p["name"],
                "name": p["name"],
                "role": "part",
                "parent": p["parent"],
                "groups": [],
                "T_world_part": [float(v) for v in T_world_new],
                "extent": [float(v) for v in local.extents],
                "render_mesh": f"parts/{p['name']}/grasp.obj",
                "texture": None,
                "grasp_mesh": f"parts/{p['name']}/grasp.obj",
            }
        )
    (assets / "parts.json").write_text(json.dumps({"parts": parts_doc}, indent=1))
    write_manifest(ws, "reconstruct", "ground-truth-fixture")

    T = np.asarray(demo["T_world_part"], np.float64)
    order = [names.index(p["name"]) for p in scene["parts"]]
    T = np.stack([compose(T[:, i], rebase[k][None]) for k, i in enumerate(order)], axis=1)
    F = T.shape[0]
    track = ws.track_dir
    track.mkdir(parents=True, exist_ok=True)
    np.savez(
        track / "track.npz",
        part_ids=np.array([p["name"] for p in scene["parts"]]),
        fps=np.float64(demo["fps"]),
        K=demo["K"],
        T_world_cam=demo["T_world_cam"],
        T_world_part=T,
        T_cam_part=compose(invert(demo["T_world_cam"])[None, None], T),
        confidence=np.ones(T.shape[:2], np.float32),
        valid=np.ones(T.shape[:2], bool),
    )
    hand_names = [str(h) for h in demo["hand_names"]]
    H = len(hand_names)
    kp = np.full((F, H, 21, 3), np.nan)
    tips = np.asarray(demo["fingertips_world"], np.float64)
    kp[:, :, 4] = tips[:, :, 0]
    kp[:, :, 8] = tips[:, :, 1]
    T_hand = np.asarray(demo["T_world_hand"], np.float64)
    fingers = Rotation.from_quat(T_hand[..., :4].reshape(-1, 4), scalar_first=True).apply(
        [1.0, 0.0, 0.0]
    )
    kp[:, :, 0] = T_hand[..., 4:] - WRIST_BACK_M * fingers.reshape(F, H, 3)
    kp[:, :, 0][np.isnan(tips[:, :, 0, 0])] = np.nan
    np.savez(
        track / "hands.npz",
        hand_names=np.array(hand_names),
        keypoints_2d=np.full((F, H, 21, 2), np.nan),
        keypoints_3d=kp,
        score=np.where(np.isnan(tips[:, :, 0, 0]), 0.0, 1.0).astype(np.float32),
    )
    events = {
        "hands": [
            {
                "hand": h,
                "part": scene["grasped"][h],
                "grasp_frame": int(scene["grasp_frame"][h]),
                "release_frame": int(scene["release_frame"][h]),
            }
            for h in scene["hands"]
        ],
        "low_confidence": [],
        "joints": scene["joints"],
    }
    (track / "events.json").write_text(json.dumps(events, indent=1))
    write_manifest(ws, "track", "ground-truth-fixture")


def ground_truth_task(root: Path, name: str, *, textured: bool = False) -> Workspace:
    """A fresh copy of example ``name`` (small) at ``root`` with assets/ and track/ from its ground truth.

    ``textured`` gives each part its textured ground-truth mesh as ``render.obj`` +
    ``texture.png`` (what a perfect reconstruct would render), for generation.
    """
    from pipeline.synthetic import build_example

    source = build_example(name, size="small")
    if root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    for sub in ("task.json", "ground_truth"):
        src = source.root / sub
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, root / sub)
    ws = Workspace.open(root)
    for sub in ("assets", "track", "plans", "cache"):
        (root / sub).mkdir(exist_ok=True)
    write_plan_inputs(ws)
    if textured:
        _textured_render_meshes(ws)
    return ws


def _textured_render_meshes(ws: Workspace) -> None:
    """Give each part its textured ground-truth mesh as ``render.obj`` + ``texture.png``."""
    gt = ws.ground_truth_dir
    scene = json.loads((gt / "scene.json").read_text())
    doc = json.loads((ws.assets_dir / "parts.json").read_text())
    by_id = {p["id"]: p for p in doc["parts"]}
    for p in scene["parts"]:
        mesh = trimesh.load(gt / p["mesh"], force="mesh", process=False)
        assert isinstance(mesh, trimesh.Trimesh)
        mesh.apply_transform(as_matrix(np.asarray(p["T_world_part_scan"], np.float64)))
        mesh.apply_translation(-np.asarray(by_id[p["name"]]["T_world_part"][4:]))
        folder = ws.assets_dir / "parts" / p["name"]
        mesh.export(folder / "render.obj")
        shutil.copy2(gt / p["texture"], folder / "texture.png")
        by_id[p["name"]]["render_mesh"] = f"parts/{p['name']}/render.obj"
        by_id[p["name"]]["texture"] = f"parts/{p['name']}/texture.png"
    (ws.assets_dir / "parts.json").write_text(json.dumps(doc, indent=1))
