"""Texture baking, decimation and the OBJ + PNG that MuJoCo loads."""

# open3d stubs reject valid numpy arguments to Tensor.
# pyright: reportCallIssue=false, reportArgumentType=false

from __future__ import annotations

import numpy as np
import open3d as o3d
import trimesh

from pipeline.reconstruct.evaluate import psnr
from pipeline.reconstruct.meshes import (
    View,
    grasp_mesh,
    render_asset,
    render_views,
    write_render_mesh,
)


def _plane():
    m = o3d.geometry.TriangleMesh.create_box(0.2, 0.2, 0.02)
    m = m.subdivide_midpoint(3)
    m.translate([-0.1, -0.1, -0.02])
    return np.asarray(m.vertices, np.float64), np.asarray(m.triangles, np.int64)


def _camera(x: float):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    T[:3, 3] = -T[:3, :3] @ np.array([x, 0.0, 0.4])
    return T


def test_render_views_puts_pixel_centres_at_integer_coordinates():
    # A plane's edge that K projects to u = 80.25: OpenCV's pixel 80 (centre 80.0) is left of
    # it, pixel 81 right. Rendering with pixel centres at +0.5 would cover pixel 80 too.
    K = np.array([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]])
    x0 = 0.25 * 0.4 / 300.0
    v = np.array([[x0, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [x0, 0.1, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.zeros((4, 2))
    _, mask, _ = render_views(v, f, uv, np.zeros((4, 4, 3), np.uint8), K, _camera(0.0), 160, 120)
    assert not mask[60, 80] and mask[60, 81]


def test_baked_texture_reproduces_the_photos():
    v, f = _plane()
    K = np.array([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]])
    views = []
    for x in (-0.02, 0.0, 0.02):
        T = _camera(x)
        # Paint the world: stripes along x, seen through each camera.
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            o3d.core.Tensor(K), o3d.core.Tensor(T), 160, 120
        )
        d = rays.numpy()[..., 3:]
        o = rays.numpy()[..., :3]
        t = (0.0 - o[..., 2]) / d[..., 2]
        wx = o[..., 0] + t * d[..., 0]
        img = np.zeros((120, 160, 3), np.uint8)
        img[..., 0] = np.where(np.sin(wx * 120) > 0, 220, 30)
        img[..., 2] = np.where(np.sin(wx * 120) > 0, 40, 200)
        views.append(View(img, K, T))
    occ = o3d.t.geometry.RaycastingScene()
    occ.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    rv, rf, ruv, tex = render_asset(v, f, 2000, views, occ)
    assert len(rf) <= 2000 and ruv.shape == (len(rv), 2)
    img, mask, depth = render_views(rv, rf, ruv, tex, K, views[1].T_cam_world, 160, 120)
    assert np.allclose(depth[mask], 0.4, atol=0.01)  # the plane, 40 cm under the camera
    assert mask.mean() > 0.5
    assert psnr(img, views[1].image, mask) > 18.0


def test_obj_png_round_trip_and_grasp_mesh(tmp_path):
    v, f = _plane()
    uv = (v[:, :2] + 0.1) / 0.2
    tex = np.full((64, 64, 3), 128, np.uint8)
    write_render_mesh(tmp_path, v, f, uv, tex)
    assert {p.name for p in tmp_path.iterdir()} >= {"render.obj", "render.mtl", "texture.png"}
    m = trimesh.load(tmp_path / "render.obj", force="mesh", process=False)
    assert isinstance(m, trimesh.Trimesh) and len(m.faces) == len(f)
    g = grasp_mesh(v, f, 300)
    assert len(g.faces) <= 330 and g.is_winding_consistent


def _open_box(size=(0.06, 0.05, 0.12), drop=("bottom",)):
    """A scanned box's surface: a subdivided box without the faces in ``drop`` (never seen)."""
    box = trimesh.creation.box(extents=size).subdivide().subdivide()
    box.apply_translation([0.0, 0.0, size[2] / 2])  # resting on z = 0
    n = box.face_normals
    keep = np.ones(len(box.faces), bool)
    if "bottom" in drop:
        keep &= n[:, 2] > -0.9
    if "flank" in drop:
        keep &= n[:, 0] < 0.9
    return np.asarray(box.vertices), np.asarray(box.faces[keep])


def test_grasp_mesh_closes_a_surface_open_at_the_table():
    v, f = _open_box()
    g = grasp_mesh(v, f, 2000, floor_z=0.0)
    assert g.metadata["solid"] == "filled"
    assert g.is_watertight and g.volume > 0
    assert abs(g.volume - 0.06 * 0.05 * 0.12) < 0.15 * 0.06 * 0.05 * 0.12
    assert np.allclose(g.bounds, [[-0.03, -0.025, 0.0], [0.03, 0.025, 0.12]], atol=0.004)
    # Rays cast inward from the side hit the opposite side 6 cm away, as the sampler needs.
    hits, _, _ = g.ray.intersects_location([[-0.0305, 0.0, 0.06]], [[1.0, 0.0, 0.0]])
    assert np.isclose(hits[:, 0].max(), 0.03, atol=0.004)


def test_grasp_mesh_of_a_surface_with_a_missing_flank_is_its_hull_down_to_the_table():
    v, f = _open_box(drop=("bottom", "flank"))
    g = grasp_mesh(v, f, 2000, floor_z=0.0)
    assert g.metadata["solid"] == "hull"
    assert g.is_watertight and g.is_convex
    assert g.bounds[0][2] == 0.0 and abs(g.volume - 0.06 * 0.05 * 0.12) < 0.1 * 0.06 * 0.05 * 0.12


def test_grasp_mesh_of_a_floating_closed_part_is_filled_without_a_floor():
    v, f = _open_box(drop=())
    v = v + np.array([0.0, 0.0, 0.2])  # a handle high above the table
    g = grasp_mesh(v, f, 2000, floor_z=0.0)
    assert g.metadata["solid"] == "filled" and g.is_watertight
    assert g.bounds[0][2] > 0.19
