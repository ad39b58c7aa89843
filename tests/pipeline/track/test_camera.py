"""The demo camera: its focal length fitted on the views, then its pose (table first, agreeing static parts fused, fallbacks said)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.track.camera import MAX_FOCAL_STD, _fit_focal, estimate_camera


def _T(rv: list[float], t: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    T[:3, 3] = t
    return T


T_CAM_WORLD = _T([2.2, 0.1, -0.1], [0.02, 0.1, 0.8])
T_WORLD_MAKER = _T([0, 0, 0.3], [-0.1, 0.06, 0.15])


def test_table_and_an_agreeing_static_part_are_fused() -> None:
    static = {"maker": (T_CAM_WORLD @ T_WORLD_MAKER, T_WORLD_MAKER, 100.0)}
    table = T_CAM_WORLD @ _T([0.005, 0, 0], [0.002, 0, 0])  # slightly off
    cam = estimate_camera(table, 100.0, static, static)
    assert cam.source == "table+static_parts" and cam.parts == ("maker",) and cam.warning == ""
    err_fused = np.linalg.norm(cam.T_world_cam[:3, 3] - np.linalg.inv(T_CAM_WORLD)[:3, 3])
    err_table = np.linalg.norm(np.linalg.inv(table)[:3, 3] - np.linalg.inv(T_CAM_WORLD)[:3, 3])
    assert err_fused < 0.75 * err_table


def test_a_moved_static_part_is_left_out() -> None:
    moved = _T([0, 0, 0.3], [0.1, 0.2, 0.15])  # it no longer stands where the scan saw it
    static = {"maker": (T_CAM_WORLD @ moved, T_WORLD_MAKER, 100.0)}
    cam = estimate_camera(T_CAM_WORLD, 80.0, static, static)
    assert cam.source == "table" and cam.parts == ()
    np.testing.assert_allclose(cam.T_world_cam, np.linalg.inv(T_CAM_WORLD), atol=1e-9)


def test_fallbacks_come_with_a_warning() -> None:
    static = {"maker": (T_CAM_WORLD @ T_WORLD_MAKER, T_WORLD_MAKER, 50.0)}
    cam = estimate_camera(None, 0.0, static, static)
    assert cam.source == "static_parts" and "maker" in cam.warning
    np.testing.assert_allclose(cam.T_world_cam, np.linalg.inv(T_CAM_WORLD), atol=1e-9)
    first = {"toy": (T_CAM_WORLD @ T_WORLD_MAKER, T_WORLD_MAKER, 50.0)}
    cam = estimate_camera(None, 0.0, {}, first)
    assert cam.source == "first_frame" and "scan" in cam.warning


def _views(
    K: np.ndarray, rng: np.random.Generator, specs: list[tuple[float, float, int]]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Views of random point clouds: ``(radius m, depth m, points)`` each, 0.5 px of noise."""
    obj, img = [], []
    for radius, depth, n in specs:
        pts = rng.uniform(-radius, radius, (n, 3))
        R = Rotation.from_rotvec(rng.normal(0.0, 0.4, 3)).as_matrix()
        cam = pts @ R.T + [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), depth]
        uv = cam @ K.T
        uv = uv[:, :2] / uv[:, 2:3] + rng.normal(0.0, 0.5, (n, 2))
        obj.append(pts.astype(np.float32))
        img.append(uv.astype(np.float32))
    return obj, img


def test_the_focal_length_is_fitted_from_a_far_start_and_its_spread_is_honest() -> None:
    rng = np.random.default_rng(0)
    K = np.array([[515.0, 0.0, 320.0], [0.0, 515.0, 240.0], [0.0, 0.0, 1.0]])
    start = K.copy()
    start[0, 0] = start[1, 1] = 480.0  # the scan phone's, 7% off
    # A large, deep view (the table) and two small ones (a toy), as on the toy's demo.
    obj, img = _views(K, rng, [(0.3, 0.9, 1600), (0.04, 0.5, 31), (0.04, 0.5, 31)])
    fitted = _fit_focal(obj, img, start)
    assert fitted is not None
    rms, K_fit, spread = fitted
    assert abs(K_fit[0, 0] / 515.0 - 1) < 0.005 and rms < 1.0 and spread < MAX_FOCAL_STD
    # The table alone does too (a toy cut finely has no piece found on 25 points in a frame).
    obj, img = _views(K, rng, [(0.3, 0.9, 1600)])
    fitted = _fit_focal(obj, img, start)
    assert fitted is not None
    assert abs(fitted[1][0, 0] / 515.0 - 1) < 0.005 and fitted[2] < MAX_FOCAL_STD
    # Two small, far views cannot tell focal length from depth.
    obj, img = _views(K, rng, [(0.02, 1.5, 30), (0.02, 1.5, 30)])
    fitted = _fit_focal(obj, img, start)
    assert fitted is None or fitted[2] > MAX_FOCAL_STD
