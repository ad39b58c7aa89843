"""Photo-consistent refinement moves a misplaced surface back onto the one the photos show."""

# open3d stubs reject valid numpy arguments to Tensor.
# pyright: reportCallIssue=false, reportArgumentType=false

from __future__ import annotations

import numpy as np
import open3d as o3d

from pipeline.geometry import look_at
from pipeline.geometry.poses import as_matrix
from pipeline.reconstruct.meshes import View
from pipeline.reconstruct.refine import refine_surface, search_range

K = np.array([[400.0, 0.0, 160.0], [0.0, 400.0, 120.0], [0.0, 0.0, 1.0]])


def _looking_at_origin(centre: np.ndarray) -> np.ndarray:
    """``T_cam_world`` of a camera at ``centre`` looking at the origin."""
    return np.linalg.inv(as_matrix(look_at(centre, np.zeros(3))))


def _photo(T_cam_world: np.ndarray) -> np.ndarray:
    """The table plane z = 0 painted with a smooth colour pattern, seen by one camera."""
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        o3d.core.Tensor(K + np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]])),
        o3d.core.Tensor(T_cam_world),
        320,
        240,
    ).numpy()
    o, d = rays[..., :3], rays[..., 3:]
    t = -o[..., 2] / d[..., 2]
    x, y = o[..., 0] + t * d[..., 0], o[..., 1] + t * d[..., 1]
    img = np.stack(
        [
            128 + 100 * np.sin(700 * x) * np.cos(500 * y),
            128 + 100 * np.sin(450 * y + 1.0),
            128 + 100 * np.cos(600 * (x + y)),
        ],
        axis=-1,
    )
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _grid(z: float) -> tuple[np.ndarray, np.ndarray]:
    """A 6 cm square of the plane at height ``z``, as a 21 x 21 vertex triangle grid."""
    s = np.linspace(-0.03, 0.03, 21)
    xx, yy = np.meshgrid(s, s)
    v = np.c_[xx.ravel(), yy.ravel(), np.full(xx.size, z)]
    i = np.arange(20 * 21).reshape(20, 21)[:, :20].ravel()
    f = np.r_[np.c_[i, i + 1, i + 22], np.c_[i, i + 22, i + 21]]
    return v, f.astype(np.int64)


def test_a_surface_2_7mm_off_is_moved_back_to_the_painted_plane():
    views = []
    for a in np.radians(np.arange(0, 360, 45)):
        T = _looking_at_origin(np.array([0.2 * np.cos(a), 0.2 * np.sin(a), 0.3]))
        views.append(View(_photo(T), K, T))
    v, f = _grid(0.0027)  # between the first pass's 0.5 mm steps
    occluders = o3d.t.geometry.RaycastingScene()
    occluders.add_triangles(
        o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32))
    )
    out, faces = refine_surface(v, f, views, occluders, search_range(0.002))
    assert faces.shape == f.shape
    assert np.allclose(out[:, :2], v[:, :2], atol=1e-6)  # moved along the normals only
    inner = np.abs(v[:, :2]).max(axis=1) < 0.025  # the rim averages with fewer neighbours
    assert np.median(np.abs(out[inner, 2])) < 0.0003
    assert np.abs(out[inner, 2]).max() < 0.001


def test_too_few_photos_leave_the_surface_alone():
    T = _looking_at_origin(np.array([0.0, 0.2, 0.3]))
    v, f = _grid(0.003)
    occluders = o3d.t.geometry.RaycastingScene()
    occluders.add_triangles(
        o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32))
    )
    out, _ = refine_surface(v, f, [View(_photo(T), K, T)] * 2, occluders, 0.004)
    assert np.allclose(out, v)
