"""Benchmark of ``r2r2r reconstruct``: registration, camera and surface accuracy, texture PSNR, time.

Usage: ``python benchmarks/reconstruct.py [--size small|full] [--tasks a,b] [--no-co3d]``.

Synthetic tasks (``pipeline.synthetic``): registered fraction, median camera
rotation error after a similarity alignment to the true cameras, Chamfer
distance from the reconstructed object surface to the true meshes (share of
the objects' bounding-box diagonal) and PSNR of the textured meshes rendered
from every third scan view (object pixels), views held out of the textures (they
still count for the cameras and the geometry); the figure is the plain PSNR, and
beside it the exposure-matched PSNR (each held-out photo's own exposure, which the
examples jitter by up to 15%, fitted out by three gains) says how much of the miss
is the photo's exposure rather than the texture, and the PSNR of the same bake on
the exact meshes seen by the true cameras says what an exact surface would reach
(the examples' headlight shades a surface by how squarely each photo faces it, which
no single texture can follow). Real capture
(``../shared/data/co3d_apple``): registered images and rotation error.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
# Building a full-size example renders its photos offscreen (as `make benchmarks` sets).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))
sys.path.insert(0, str(ROOT))

from pipeline.geometry.poses import as_matrix  # noqa: E402
from pipeline.reconstruct import run_reconstruct  # noqa: E402
from pipeline.reconstruct.evaluate import (  # noqa: E402
    camera_rotation_errors_deg,
    chamfer_to_mesh,
    exposure_matched_psnr,
    load_gt_meshes,
    psnr,
)
from pipeline.reconstruct.exposure import normalised, view_gains  # noqa: E402
from pipeline.reconstruct.meshes import (  # noqa: E402
    View,
    bake_texture,
    render_views,
    texture_size,
)
from pipeline.task import Task, Workspace  # noqa: E402

CO3D = ROOT.parent / "shared" / "data" / "co3d_apple"


def _cams(assets: Path) -> tuple[list[str], dict[str, np.ndarray], dict[str, np.ndarray]]:
    doc = json.loads((assets / "cameras.json").read_text())
    T = {
        im["file"]: as_matrix(np.asarray(im["T_world_cam"]))
        for im in doc["images"]
        if im["registered"]
    }
    K = {im["file"]: np.asarray(im["K"]) for im in doc["images"] if im["registered"]}
    return [im["file"] for im in doc["images"]], T, K


def _true_parts(ws: Workspace) -> list[tuple[trimesh.Trimesh, np.ndarray]]:
    """Each true part mesh (its own frame, with its texture) and its ``(4, 4) T_world_part`` in the scan."""
    scene = json.loads((ws.ground_truth_dir / "scene.json").read_text())
    out = []
    for p in scene["parts"]:
        m = trimesh.load(ws.ground_truth_dir / p["mesh"], force="mesh", process=False)
        assert isinstance(m, trimesh.Trimesh)
        out.append((m, as_matrix(np.asarray(p["T_world_part_scan"]))))
    return out


def _exact_bake(
    ws: Workspace, views: list[View]
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The exact meshes (true world frame) with textures baked the stage's way from ``views``.

    ``views`` carry the true cameras. Rendered from the held-out photos, these give the
    PSNR the stage would reach were its surface and cameras exact: what is left of the
    miss then is the examples' view-dependent shading and each photo's own exposure.
    """
    import open3d as o3d
    import xatlas

    parts = []
    for m, Tp in _true_parts(ws):
        v = np.asarray(m.vertices) @ Tp[:3, :3].T + Tp[:3, 3]
        vmap, idx, uv = xatlas.parametrize(v.astype(np.float32), np.asarray(m.faces, np.uint32))
        parts.append((v[np.asarray(vmap, np.int64)], np.asarray(idx, np.int64), np.asarray(uv)))
    # Every camera and every surface point stand above the table, so the meshes alone occlude.
    offsets = np.cumsum([0] + [len(v) for v, _, _ in parts])
    whole = trimesh.Trimesh(
        np.concatenate([v for v, _, _ in parts]),
        np.concatenate([f + o for (_, f, _), o in zip(parts, offsets[:-1], strict=True)]),
        process=False,
    )
    occluders = o3d.t.geometry.RaycastingScene()
    occluders.add_triangles(
        o3d.core.Tensor(np.asarray(whole.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(whole.faces, np.uint32)),
    )
    gains = view_gains(
        np.asarray(whole.vertices), np.asarray(whole.vertex_normals), views, occluders
    )
    views = normalised(views, gains)
    # The texture side the stage gives a part at the task's triangle budget.
    size = texture_size(ws.load().reconstruct.render_triangles)
    return [(v, f, uv, bake_texture(v, f, uv, views, occluders, size)) for v, f, uv in parts]


def synthetic(name: str, size: str) -> dict[str, float]:
    from pipeline.synthetic import build_example

    src = build_example(name, size=size)  # type: ignore[arg-type]
    tmp = Path(tempfile.mkdtemp(prefix=f"bench-{name}-"))
    try:
        shutil.copytree(
            src.root,
            tmp / "t",
            # The example's own geometry cache (left by `make demo`) would skip SfM and the stereo.
            ignore=shutil.ignore_patterns(
                "assets", "dataset", "plans", "track", "reconstruct_geometry.npz"
            ),
        )
        ws = Workspace.open(tmp / "t")
        # Every third photo is held out of the textures and is where they are judged.
        held = sorted(p.name for p in ws.scan_path().iterdir() if p.is_file())[::3]
        t0 = time.perf_counter()
        res = run_reconstruct(ws, texture_held_out=held)
        seconds = time.perf_counter() - t0
        gt = json.loads((ws.ground_truth_dir / "scan_cameras.json").read_text())
        gtT = {im["file"]: as_matrix(np.asarray(im["T_world_cam"])) for im in gt["images"]}
        names, T, K = _cams(ws.assets_dir)
        reg = [n for n in names if n in T]
        errs, S = camera_rotation_errors_deg(
            np.stack([T[n] for n in reg]), np.stack([gtT[n] for n in reg])
        )
        meshes = load_gt_meshes(ws.ground_truth_dir)
        allv = np.concatenate([np.asarray(m.vertices) for m in meshes.values()])
        diag = float(np.linalg.norm(allv.max(0) - allv.min(0)))
        parts = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
        samples, world_meshes = [], []
        for p in parts:
            if p["role"] != "part":
                continue
            m = trimesh.load(ws.assets_dir / p["render_mesh"], force="mesh", process=False)
            assert isinstance(m, trimesh.Trimesh)
            off = np.asarray(p["T_world_part"][4:])
            samples.append(m.sample(4000) + off)
            tex = np.asarray(m.visual.material.image.convert("RGB"))  # type: ignore[union-attr]
            uv = np.asarray(m.visual.uv)  # type: ignore[union-attr]
            world_meshes.append(
                (
                    np.asarray(m.vertices) + off,
                    np.asarray(m.faces),
                    np.c_[uv[:, 0], 1 - uv[:, 1]],
                    tex,
                )
            )
        pts = np.concatenate(samples) @ S[:3, :3].T + S[:3, 3]
        chamfer = float(np.mean(chamfer_to_mesh(pts, list(meshes.values())))) / diag
        import cv2

        # Reference: the exact meshes with their exact albedo textures, seen by the true cameras.
        # The renders are lit (shading, highlights), so even this stays far from the photos.
        gt_meshes = []
        for m, Tp in _true_parts(ws):
            guv = np.asarray(m.visual.uv)  # type: ignore[union-attr]
            gtex = np.asarray(m.visual.material.image.convert("RGB"))  # type: ignore[union-attr]
            gv = np.asarray(m.vertices) @ Tp[:3, :3].T + Tp[:3, 3]
            gt_meshes.append((gv, np.asarray(m.faces), np.c_[guv[:, 0], 1 - guv[:, 1]], gtex))
        Kgt = np.asarray(gt["K"])

        def composite(meshes_, K_, T_cw, shape):
            out = np.zeros(shape, np.uint8)
            depth = np.full(shape[:2], np.inf)
            seen = np.zeros(shape[:2], bool)
            for v, f, uv, tex in meshes_:
                img, mask, z = render_views(v, f, uv, tex, K_, T_cw, shape[1], shape[0])
                closer = mask & (z < depth)  # pixel by pixel: parts overlap in the image
                out[closer] = img[closer]
                depth[closer] = z[closer]
                seen |= mask
            return out, seen

        def photo_of(n: str) -> np.ndarray:
            return cv2.cvtColor(cv2.imread(str(ws.scan_path() / n)), cv2.COLOR_BGR2RGB)

        exact = _exact_bake(
            ws,
            [
                View(image=photo_of(n), K=Kgt, T_cam_world=np.linalg.inv(gtT[n]))
                for n in sorted(gtT)
                if n not in held
            ],
        )
        scores, matched, gt_scores, exact_scores = [], [], [], []
        for n in [n for n in reg if n in held]:
            photo = photo_of(n)
            img, mask = composite(world_meshes, K[n], np.linalg.inv(T[n]), photo.shape)
            scores.append(psnr(img, photo, mask))
            matched.append(exposure_matched_psnr(img, photo, mask))
            img, mask = composite(gt_meshes, Kgt, np.linalg.inv(gtT[n]), photo.shape)
            gt_scores.append(psnr(img, photo, mask))
            img, mask = composite(exact, Kgt, np.linalg.inv(gtT[n]), photo.shape)
            exact_scores.append(psnr(img, photo, mask))
        return {
            "registered": len(reg) / len(names),
            "rot_med_deg": float(np.median(errs)),
            "chamfer_rel": chamfer,
            "psnr_db": float(np.nanmedian(scores)),
            "psnr_matched_db": float(np.nanmedian(matched)),
            "gt_psnr_db": float(np.nanmedian(gt_scores)),
            "exact_bake_psnr_db": float(np.nanmedian(exact_scores)),
            "parts": float(len(res.parts)),
            "gt_parts": float(len(meshes)),
            "seconds": seconds,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def co3d() -> dict[str, float]:
    tmp = Path(tempfile.mkdtemp(prefix="bench-co3d-"))
    try:
        ws = Workspace.create(tmp / "apple", Task(name="apple"))
        shutil.copytree(CO3D, ws.root / "inputs" / "scan", ignore=shutil.ignore_patterns("*.npz"))
        t0 = time.perf_counter()
        run_reconstruct(ws)
        seconds = time.perf_counter() - t0
        names, T, _ = _cams(ws.assets_dir)
        gt = np.load(CO3D / "gt_cameras.npz")
        F = np.diag([-1.0, -1.0, 1.0])
        order = sorted(p.name for p in CO3D.glob("*.jpg"))
        gtT = {}
        for i, n in enumerate(order):
            M = np.eye(4)
            M[:3, :3] = F @ gt["gtR"][i].T
            M[:3, 3] = F @ gt["gtT"][i]
            gtT[n] = np.linalg.inv(M)
        reg = [n for n in names if n in T]
        errs, _ = camera_rotation_errors_deg(
            np.stack([T[n] for n in reg]), np.stack([gtT[n] for n in reg])
        )
        return {
            "registered": float(len(reg)),
            "images": float(len(names)),
            "rot_med_deg": float(np.median(errs)),
            "seconds": seconds,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="small", choices=["small", "full"])
    ap.add_argument(
        "--tasks", default="pick_toy,mug_coffee_maker,open_drawer,turn_faucet,lift_box_bimanual"
    )
    ap.add_argument("--no-co3d", action="store_true")
    args = ap.parse_args()
    print("reconstruct benchmark (machine shared with other jobs: times are contended)")
    for name in [t for t in args.tasks.split(",") if t]:
        r = synthetic(name, args.size)
        print(
            f"{name:18s} registered {r['registered']:.0%} (>=95%)  rot median {r['rot_med_deg']:.2f} deg (<=1)  "
            f"chamfer {r['chamfer_rel']:.2%} of diag (<=2%)  PSNR {r['psnr_db']:.1f} dB (>=22; exact mesh+albedo "
            f"{r['gt_psnr_db']:.1f}; exact mesh+same bake {r['exact_bake_psnr_db']:.1f}; "
            f"exposure-matched {r['psnr_matched_db']:.1f})  "
            f"parts {r['parts']:.0f} (gt {r['gt_parts']:.0f})  {r['seconds']:.0f}s"
        )
    if not args.no_co3d and CO3D.is_dir():
        r = co3d()
        print(
            f"co3d_apple         registered {r['registered']:.0f}/{r['images']:.0f} (>=18/20)  "
            f"rot median {r['rot_med_deg']:.2f} deg (<=2)  {r['seconds']:.0f}s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
