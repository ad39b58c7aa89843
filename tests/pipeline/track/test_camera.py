"""The demo camera in the world: table first, agreeing static parts fused, fallbacks said."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.track.camera import estimate_camera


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
