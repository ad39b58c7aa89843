"""The synthetic example builds: files in place, decodable inputs, ground truth consistent with the renders."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import av
import cv2
import numpy as np
import open3d as o3d
import pytest
import trimesh

from pipeline.geometry.poses import as_matrix, compose, invert
from pipeline.synthetic import EXAMPLES, SIZES, build_example
from pipeline.task import Workspace

HAND_LABEL = 255

SMALL = SIZES["small"]


@pytest.fixture(scope="module")
def mug() -> Workspace:
    return build_example("mug_coffee_maker", size="small")


def _raycast_labels(
    meshes: list[trimesh.Trimesh], T_cam_parts: np.ndarray, K: np.ndarray, w: int, h: int
) -> np.ndarray:
    """Part index + 1 seen through every pixel centre (OpenCV convention), 0 where no part: exact visibility."""
    scene = o3d.t.geometry.RaycastingScene()
    for mesh, T in zip(meshes, T_cam_parts, strict=True):
        M = as_matrix(T)
        v = (np.asarray(mesh.vertices) @ M[:3, :3].T + M[:3, 3]).astype(np.float32)
        scene.add_triangles(
            o3d.core.Tensor.from_numpy(v),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(mesh.faces, np.uint32)),
        )
    u, vv = np.meshgrid(np.arange(w), np.arange(h))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    rays = np.concatenate([np.zeros_like(d), d], -1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
    ids = hit["geometry_ids"].numpy().astype(np.int64)
    return np.where(np.isfinite(hit["t_hit"].numpy()), ids + 1, 0).astype(np.uint8)


def _ious(pred: np.ndarray, rendered: np.ndarray, parts: int, min_pixels: int = 300) -> list[float]:
    """Per-part IoU of ray-cast against rendered labels, over pixels no hand covers."""
    free = rendered != HAND_LABEL
    out = []
    for p in range(1, parts + 1):
        a, b = (pred == p) & free, (rendered == p) & free
        if b.sum() >= min_pixels:
            out.append(float((a & b).sum() / (a | b).sum()))
    return out


def _meshes(ws: Workspace) -> dict[str, trimesh.Trimesh]:
    scene = json.loads((ws.ground_truth_dir / "scene.json").read_text())
    out: dict[str, trimesh.Trimesh] = {}
    for p in scene["parts"]:
        mesh = trimesh.load(ws.ground_truth_dir / p["mesh"], process=False, force="mesh")
        assert isinstance(mesh, trimesh.Trimesh)
        out[p["name"]] = mesh
    return out


def test_layout_and_task(mug: Workspace) -> None:
    task = mug.load()
    assert task.name == "mug_coffee_maker" and not task.bimanual
    assert "mug" in task.instruction and task.plan.placements == {}
    # The ruler-measured hint a person would give: the coffee maker's bounding-box diagonal.
    assert task.reconstruct.scale is not None
    assert task.reconstruct.scale.distance_m == pytest.approx(
        np.linalg.norm([0.245, 0.20, 0.30]), abs=0.01
    )
    gt = mug.ground_truth_dir
    for f in (
        "scene.json",
        "scan_cameras.json",
        "demo.npz",
        "demo_masks.npz",
        "meshes/mug.obj",
        "meshes/mug.png",
    ):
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
    np.testing.assert_allclose(
        compose(T_cw[None, None], demo["T_world_part"]), demo["T_cam_part"], atol=1e-9
    )
    ious = []
    for frame, rendered in zip(masks["frames"], masks["masks"], strict=True):
        pred = _raycast_labels(
            [meshes[n] for n in names],
            demo["T_cam_part"][frame],
            demo["K"],
            int(demo["width"]),
            int(demo["height"]),
        )
        ious += _ious(pred, rendered, len(names))
    assert len(ious) >= 10
    assert min(ious) >= 0.95, ious


def test_scan_poses_project_onto_rendered_masks(mug: Workspace) -> None:
    gt = mug.ground_truth_dir
    cams = json.loads((gt / "scan_cameras.json").read_text())
    scene = json.loads((gt / "scene.json").read_text())
    masks = np.load(gt / "scan_masks.npz")
    meshes = _meshes(mug)
    by_file = {c["file"]: np.asarray(c["T_world_cam"]) for c in cams["images"]}
    ious = []
    for f, rendered in zip(masks["files"], masks["masks"], strict=True):
        T_cw = invert(by_file[str(f)])
        T_cp = np.stack([compose(T_cw, np.asarray(p["T_world_part_scan"])) for p in scene["parts"]])
        pred = _raycast_labels(
            [meshes[p["name"]] for p in scene["parts"]],
            T_cp,
            np.asarray(cams["K"]),
            cams["width"],
            cams["height"],
        )
        ious += _ious(pred, rendered, len(scene["parts"]))
    assert len(ious) >= 5
    assert min(ious) >= 0.95, ious


def test_examples_are_named() -> None:
    assert EXAMPLES == (
        "pick_toy",
        "mug_coffee_maker",
        "open_drawer",
        "turn_faucet",
        "lift_box_bimanual",
    )


def test_cached_build_returns_at_once(mug: Workspace) -> None:
    import time

    t0 = time.perf_counter()
    again = build_example("mug_coffee_maker", size="small")
    assert again.root == mug.root
    assert time.perf_counter() - t0 < 2.0


def test_refuses_a_folder_that_is_not_an_example(tmp_path) -> None:
    from pipeline.errors import R2R2RError

    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(R2R2RError, match="not a synthetic example"):
        build_example("pick_toy", tmp_path / "mine")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    with pytest.raises(R2R2RError, match="unknown example"):
        build_example("juggle")


@pytest.mark.slow
def test_same_seed_same_ground_truth_bytes(mug: Workspace, tmp_path) -> None:
    again = build_example("mug_coffee_maker", tmp_path / "mug", size="small", seed=0)
    files = sorted(p.relative_to(mug.root) for p in mug.ground_truth_dir.rglob("*") if p.is_file())
    assert len(files) >= 10
    for rel in files:
        assert (again.root / rel).read_bytes() == (mug.root / rel).read_bytes(), rel
    for rel in sorted(p.relative_to(mug.root) for p in mug.scan_path().glob("*.jpg")):
        assert (again.root / rel).read_bytes() == (mug.root / rel).read_bytes(), rel


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in EXAMPLES if n != "mug_coffee_maker"])
def test_every_example_is_self_consistent(name: str) -> None:
    ws = build_example(name, size="small")
    scene = json.loads((ws.ground_truth_dir / "scene.json").read_text())
    demo = np.load(ws.ground_truth_dir / "demo.npz")
    masks = np.load(ws.ground_truth_dir / "demo_masks.npz")
    meshes = _meshes(ws)
    names = [str(n) for n in demo["part_names"]]
    assert ws.load().bimanual == (name == "lift_box_bimanual") == (len(demo["hand_names"]) == 2)
    ious = []
    for frame, rendered in zip(masks["frames"], masks["masks"], strict=True):
        pred = _raycast_labels(
            [meshes[n] for n in names],
            demo["T_cam_part"][frame],
            demo["K"],
            int(demo["width"]),
            int(demo["height"]),
        )
        ious += _ious(pred, rendered, len(names))
    assert min(ious) >= 0.95, ious
    # The grasped part moves between grasp and release and nowhere else.
    for hand, part in scene["grasped"].items():
        p = names.index(part)
        g, r = scene["grasp_frame"][hand], scene["release_frame"][hand]
        track = demo["T_world_part"][:, p, 4:]
        assert np.allclose(track[: g - 1], track[0]) and np.allclose(track[r + 1 :], track[-1])
        assert np.linalg.norm(track[-1] - track[0]) > 0.03 or scene["joints"]
    for j in scene["joints"]:
        assert (
            j["type"] in ("prismatic", "revolute")
            and abs(np.linalg.norm(j["axis_world"]) - 1) < 1e-9
        )
