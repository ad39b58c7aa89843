"""The stage fails cleanly on bad input and leaves earlier assets untouched."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import R2R2RError
from pipeline.reconstruct import run_reconstruct
from pipeline.task import Task, Workspace, stage_status


def test_bad_scan_leaves_previous_assets(tmp_path):
    import cv2

    ws = Workspace.create(tmp_path / "t", Task(name="t"))
    scan = ws.root / "inputs" / "scan"
    scan.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(8):
        cv2.imwrite(str(scan / f"s{i}.jpg"), rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    good = ws.assets_dir / "parts.json"
    good.write_text('{"parts": []}')
    with pytest.raises(R2R2RError, match="at least 15"):
        run_reconstruct(ws)
    assert good.read_text() == '{"parts": []}'
    assert stage_status(ws, "reconstruct") == "missing"
    assert not [p for p in ws.root.iterdir() if p.name.startswith(".assets")]


def test_unrelated_photos_fail_at_sfm(tmp_path):
    import cv2

    ws = Workspace.create(tmp_path / "t", Task(name="t"))
    scan = ws.root / "inputs" / "scan"
    scan.mkdir(parents=True)
    rng = np.random.default_rng(1)
    for i in range(15):
        cv2.imwrite(
            str(scan / f"s{i:02d}.png"), rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
        )
    with pytest.raises(R2R2RError, match=r"registered|overlap"):
        run_reconstruct(ws)


@pytest.fixture(scope="module")
def reconstructed_mug(tmp_path_factory: pytest.TempPathFactory):
    """The small ``mug_coffee_maker`` example after the real reconstruct stage (once per module)."""
    import shutil

    from pipeline.synthetic import build_example

    example = build_example("mug_coffee_maker", size="small")
    root = tmp_path_factory.mktemp("reconstruct") / "mug_coffee_maker"
    shutil.copytree(
        example.root, root, ignore=shutil.ignore_patterns("assets", "track", "plans", "dataset")
    )
    ws = Workspace.open(root)
    run_reconstruct(ws)
    return root


@pytest.mark.slow
def test_mug_example_assets_are_accurate_and_loadable(reconstructed_mug):
    import json

    import mujoco
    import trimesh

    from pipeline.geometry.poses import as_matrix
    from pipeline.reconstruct.evaluate import (
        camera_rotation_errors_deg,
        chamfer_to_mesh,
        load_gt_meshes,
    )

    ws = Workspace.open(reconstructed_mug)
    assert stage_status(ws, "reconstruct") == "fresh"
    assets = ws.assets_dir
    report = json.loads((assets / "report.json").read_text())
    assert report["registered"] >= 0.95 * report["images"]
    assert set(report["seconds"]) >= {"sfm", "dense", "meshes"}

    cams = json.loads((assets / "cameras.json").read_text())
    gt = json.loads((ws.ground_truth_dir / "scan_cameras.json").read_text())
    gtT = {im["file"]: as_matrix(np.asarray(im["T_world_cam"])) for im in gt["images"]}
    reg = [im for im in cams["images"] if im["registered"]]
    errs, S = camera_rotation_errors_deg(
        np.stack([as_matrix(np.asarray(im["T_world_cam"])) for im in reg]),
        np.stack([gtT[im["file"]] for im in reg]),
    )
    assert np.median(errs) < 1.5
    # Intrinsics in OpenCV's pixel convention (centres at integers), as the true ones: COLMAP
    # keeps the principal point at the image centre in its own (+0.5) convention.
    K_true = np.asarray(gt["K"])
    for im in reg:
        assert np.allclose(np.asarray(im["K"])[:2, 2], K_true[:2, 2], atol=1e-6)
    # The scale hint (largest object's extent) makes the frame metric: the similarity is ~1.
    assert abs(np.cbrt(np.linalg.det(S[:3, :3])) - 1.0) < 0.15

    parts = json.loads((assets / "parts.json").read_text())["parts"]
    real = [p for p in parts if p["role"] == "part"]
    assert [p["id"] for p in real] == list(range(len(real)))
    meshes = load_gt_meshes(ws.ground_truth_dir)
    allv = np.concatenate([np.asarray(m.vertices) for m in meshes.values()])
    diag = float(np.linalg.norm(allv.max(0) - allv.min(0)))
    spec = mujoco.MjSpec()
    samples = []
    for p in real:
        folder = assets / "parts" / str(p["id"])
        m = trimesh.load(folder / "render.obj", force="mesh", process=False)
        assert isinstance(m, trimesh.Trimesh) and len(m.faces) <= 20_000
        samples.append(m.sample(2000) + np.asarray(p["T_world_part"][4:]))
        g = trimesh.load(folder / "grasp.obj", force="mesh")
        assert isinstance(g, trimesh.Trimesh) and len(g.faces) <= 3_000 * 1.05
        spec.add_texture(
            name=f"t{p['id']}",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            file=str(folder / "texture.png"),
        )
        spec.add_material(name=f"m{p['id']}").textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = (
            f"t{p['id']}"
        )
        spec.add_mesh(name=f"mesh{p['id']}", file=str(folder / "render.obj"))
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"mesh{p['id']}", material=f"m{p['id']}"
        )
    model = spec.compile()
    assert model.nmesh == len(real) and model.ntex == len(real)
    pts = np.concatenate(samples) @ S[:3, :3].T + S[:3, 3]
    assert np.mean(chamfer_to_mesh(pts, list(meshes.values()))) < 0.03 * diag

    feats = np.load(assets / "features.npz")
    assert feats["descriptors"].shape == (len(feats["xyz"]), 128)
    assert set(np.unique(feats["part"])) <= {-1, *range(len(real))}
    assert np.sum(feats["part"] >= 0) > 50


@pytest.mark.slow
def test_a_part_edit_reuses_the_scan_geometry(reconstructed_mug, tmp_path):
    """A new cut re-runs only the part steps: the same world frame and group ids, in seconds."""
    import json
    import shutil

    root = tmp_path / "mug"
    shutil.copytree(reconstructed_mug, root)
    ws = Workspace.open(root)
    before = {f: (ws.assets_dir / f).read_text() for f in ("cameras.json", "hierarchy.json")}
    task = ws.load()
    task.reconstruct.cut_scale = 0.3
    ws.save(task)
    result = run_reconstruct(ws)
    report = json.loads((ws.assets_dir / "report.json").read_text())
    assert report["geometry_from_cache"] is True
    assert result.seconds["sfm"] < 1.0 and result.seconds["dense"] < 1.0
    assert (ws.assets_dir / "cameras.json").read_text() == before["cameras.json"]
    hierarchy = json.loads((ws.assets_dir / "hierarchy.json").read_text())
    assert hierarchy["cut_scale"] == 0.3
    assert hierarchy["groups"] == json.loads(before["hierarchy.json"])["groups"]
    # Other photos are another scan: the geometry is made again.
    photo = sorted((root / "inputs" / "scan").iterdir())[0]
    photo.unlink()
    run_reconstruct(ws)
    assert json.loads((ws.assets_dir / "report.json").read_text())["geometry_from_cache"] is False


@pytest.mark.slow
def test_photos_held_out_of_the_textures_still_count_for_the_geometry(reconstructed_mug, tmp_path):
    """With every photo held out, the cameras stay the same and no texel gets a colour."""
    import json
    import shutil

    from PIL import Image

    root = tmp_path / "mug"
    shutil.copytree(reconstructed_mug, root)
    ws = Workspace.open(root)
    cameras = (ws.assets_dir / "cameras.json").read_text()
    photos = [p.name for p in (root / "inputs" / "scan").iterdir()]
    run_reconstruct(ws, texture_held_out=photos)
    assert (ws.assets_dir / "cameras.json").read_text() == cameras
    parts = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
    textures = [np.asarray(Image.open(ws.assets_dir / p["texture"])) for p in parts if p["texture"]]
    assert textures and all(not t.any() for t in textures)
