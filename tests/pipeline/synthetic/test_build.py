"""The synthetic example builds: files in place, decodable inputs, ground truth consistent with the renders."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import av
import cv2
import numpy as np
import pytest
import trimesh

from pipeline.geometry.poses import as_matrix, compose, invert
from pipeline.synthetic import EXAMPLES, SIZES, build_example
from pipeline.task import Workspace

SMALL = SIZES["small"]


@pytest.fixture(scope="module")
def mug() -> Workspace:
    return build_example("mug_coffee_maker", size="small")


def _silhouette(mesh: trimesh.Trimesh, T_cam_part: np.ndarray, K: np.ndarray, w: int, h: int) -> np.ndarray:
    """Rasterise the mesh's triangles (OpenCV pixel centres) into a boolean mask."""
    M = as_matrix(T_cam_part)
    p = np.asarray(mesh.vertices) @ M[:3, :3].T + M[:3, 3]
    assert (p[:, 2] > 0.01).all()
    uv = p[:, :2] / p[:, 2:3] * np.diag(K)[:2] + K[:2, 2]
    mask = np.zeros((h, w), np.uint8)
    shift = 4
    tris = np.round(uv[np.asarray(mesh.faces)] * (1 << shift)).astype(np.int32)
    for tri in tris:  # one by one: fillPoly's even-odd rule would cancel overlapping triangles
        cv2.fillConvexPoly(mask, tri, 1, lineType=cv2.LINE_8, shift=shift)
    return mask.astype(bool)


def _iou_visible(pred: np.ndarray, labels: np.ndarray, label: int) -> float:
    """IoU of a part's projected silhouette against its rendered pixels, ignoring pixels of anything in front."""
    considered = (labels == 0) | (labels == label)
    a, b = pred & considered, labels == label
    return float((a & b).sum() / max((a | b).sum(), 1))


def _meshes(ws: Workspace) -> dict[str, trimesh.Trimesh]:
    scene = json.loads((ws.ground_truth_dir / "scene.json").read_text())
    return {
        p["name"]: trimesh.load(ws.ground_truth_dir / p["mesh"], process=False, force="mesh") for p in scene["parts"]
    }


def test_layout_and_task(mug: Workspace) -> None:
    task = mug.load()
    assert task.name == "mug_coffee_maker" and not task.bimanual
    assert "mug" in task.instruction and "mug" in task.plan.placements
    gt = mug.ground_truth_dir
    for f in ("scene.json", "scan_cameras.json", "demo.npz", "demo_masks.npz", "meshes/mug.obj", "meshes/mug.png"):
        assert (gt / f).is_file(), f
    scene = json.loads((gt / "scene.json").read_text())
    assert [p["name"] for p in scene["parts"]] == ["mug", "coffee_maker"]
    assert scene["grasped"] == {"right": "mug"}
    assert 0 < scene["grasp_frame"]["right"] < scene["release_frame"]["right"]


def test_scan_images(mug: Workspace) -> None:
    cams = json.loads((mug.ground_truth_dir / "scan_cameras.json").read_text())
    files = sorted(p.name for p in mug.scan_path().glob("*.jpg"))
    assert len(files) == SMALL.scan_photos == len(cams["images"])
    assert [c["file"] for c in cams["images"]] == files
    for f in files[:3]:
        img = cv2.imread(str(mug.scan_path() / f))
        assert img is not None and img.shape == (SMALL.scan_height, SMALL.scan_width, 3)
        assert img.std() > 20  # textured, not blank


def test_video_decodes(mug: Workspace) -> None:
    expected = round(SMALL.demo_seconds * SMALL.fps)
    cap = cv2.VideoCapture(str(mug.demo_path()))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(SMALL.fps)
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == expected
    with av.open(str(mug.demo_path())) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(stream)]
    assert len(frames) == expected and frames[0].shape == (SMALL.demo_height, SMALL.demo_width, 3)
    demo = np.load(mug.ground_truth_dir / "demo.npz")
    assert demo["T_world_part"].shape == (expected, 2, 7)


def test_demo_poses_project_onto_rendered_masks(mug: Workspace) -> None:
    demo = np.load(mug.ground_truth_dir / "demo.npz")
    masks = np.load(mug.ground_truth_dir / "demo_masks.npz")
    meshes = _meshes(mug)
    names = [str(n) for n in demo["part_names"]]
    T_cw = invert(demo["T_world_cam"])
    np.testing.assert_allclose(compose(T_cw[None, None], demo["T_world_part"]), demo["T_cam_part"], atol=1e-9)
    ious = []
    for frame, labels in zip(masks["frames"], masks["masks"], strict=True):
        for p, name in enumerate(names):
            if (labels == p + 1).sum() < 200:
                continue
            sil = _silhouette(meshes[name], demo["T_cam_part"][frame, p], demo["K"], int(demo["width"]), int(demo["height"]))
            ious.append(_iou_visible(sil, labels, p + 1))
    assert len(ious) >= 10
    assert min(ious) >= 0.95, ious


def test_scan_poses_project_onto_rendered_masks(mug: Workspace) -> None:
    gt = mug.ground_truth_dir
    cams = json.loads((gt / "scan_cameras.json").read_text())
    scene = json.loads((gt / "scene.json").read_text())
    masks = np.load(gt / "scan_masks.npz")
    meshes = _meshes(mug)
    by_file = {c["file"]: np.asarray(c["T_world_cam"]) for c in cams["images"]}
    K = np.asarray(cams["K"])
    ious = []
    for f, labels in zip(masks["files"], masks["masks"], strict=True):
        T_cw = invert(by_file[str(f)])
        for p, part in enumerate(scene["parts"]):
            if (labels == p + 1).sum() < 200:
                continue
            T_cp = compose(T_cw, np.asarray(part["T_world_part_scan"]))
            sil = _silhouette(meshes[part["name"]], T_cp, K, cams["width"], cams["height"])
            ious.append(_iou_visible(sil, labels, p + 1))
    assert len(ious) >= 5
    assert min(ious) >= 0.95, ious


def test_examples_are_named() -> None:
    assert EXAMPLES == ("pick_toy", "mug_coffee_maker", "open_drawer", "turn_faucet", "lift_box_bimanual")
