"""Per-photo exposure gains, solved from the surface points several photos see."""

# open3d stubs reject valid numpy arguments to Tensor.
# pyright: reportCallIssue=false, reportArgumentType=false

from __future__ import annotations

import numpy as np
import open3d as o3d

from pipeline.reconstruct.exposure import normalised, view_gains
from pipeline.reconstruct.meshes import View


def _scene():
    m = o3d.geometry.TriangleMesh.create_box(0.2, 0.2, 0.02)
    m.translate([-0.1, -0.1, -0.02])
    m.compute_vertex_normals()
    occ = o3d.t.geometry.RaycastingScene()
    occ.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    # Points on the top face (z = 0), normals up.
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-0.08, 0.08, (3000, 2)), np.zeros(3000)]
    return occ, pts, np.tile([0.0, 0.0, 1.0], (3000, 1))


def _view(x: float, gain: np.ndarray) -> View:
    K = np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    T[:3, 3] = -T[:3, :3] @ np.array([x, 0.0, 0.4])
    # The same albedo under each camera: a smooth colour ramp across the plane.
    uu, vv = np.meshgrid(np.arange(160), np.arange(120))
    wx = (uu - K[0, 2]) / K[0, 0] * 0.4 + x
    wy = -(vv - K[1, 2]) / K[1, 1] * 0.4
    albedo = np.stack([120 + 300 * wx, 110 + 250 * wy, 90 + 200 * (wx + wy)], axis=-1)
    image = np.clip(np.round(albedo * gain), 0, 255).astype(np.uint8)
    return View(image, K, T)


def test_gains_of_photos_at_other_exposures_are_recovered():
    occ, pts, nrm = _scene()
    true = np.array([[0.8, 0.8, 0.8], [1.0, 1.0, 1.0], [1.2, 1.1, 1.25]])
    views = [_view(x, g) for x, g in zip((-0.02, 0.0, 0.02), true, strict=True)]
    gains = view_gains(pts, nrm, views, occ)
    expected = true / np.exp(np.log(true).mean(axis=0))  # geometric mean 1 per channel
    assert np.allclose(gains, expected, rtol=0.02)
    # Divided by them, the photos agree where they overlap.
    flat = normalised(views, gains)
    a, b = flat[0].image.astype(float), flat[2].image.astype(float)
    shift = round(0.04 / 0.4 * 300)  # the two cameras are 4 cm apart
    assert np.abs(a[:, shift:] - b[:, :-shift]).mean() < 2.0
    assert np.abs(views[0].image[:, shift:].astype(float) - views[2].image[:, :-shift]).mean() > 20
