"""The table frame: the plane under the cameras, z up, scale from the hint."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import R2R2RError
from pipeline.geometry import as_matrix, look_at
from pipeline.reconstruct.table_frame import camera_centres, find_table, metric_scale
from pipeline.task.sections.reconstruct import ScaleHint


def _scene(tilt_deg=20.0):
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-1, 1, (800, 2)), np.zeros(800)]
    obj = rng.uniform(-0.1, 0.1, (300, 3)) + np.array([0.0, 0.0, 0.15])
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    cams = np.stack(
        [np.linalg.inv(as_matrix(look_at([np.cos(a), np.sin(a), 0.6], np.zeros(3)))) for a in ang]
    )  # T_cam_world
    # An arbitrary SfM frame: rotate, scale and shift everything.
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [tilt_deg, 50, -30], degrees=True).as_matrix()
    s, t = 3.0, np.array([0.5, -2.0, 1.0])
    pts = s * np.r_[table, obj] @ R.T + t
    S = np.eye(4)
    S[:3, :3] = s * R
    S[:3, 3] = t
    cams_sfm = np.stack([T @ np.linalg.inv(S) for T in cams])
    cams_sfm[:, :3, :3] *= s  # keep rotations orthonormal; translation already scaled by 1/s
    cams_sfm[:, :3, 3] *= s
    return pts, cams_sfm, s, len(table)


def test_table_plane_gives_z_up_and_cameras_above():
    pts, cams, s, n_table = _scene()
    frame = find_table(pts, cams)
    world = frame.to_world(pts, 1.0 / s)
    assert np.allclose(world[:n_table, 2], 0.0, atol=0.02)
    assert np.all(world[n_table:, 2] > 0.0)
    assert np.all(frame.to_world(camera_centres(cams), 1.0 / s)[:, 2] > 0.5)
    assert np.linalg.norm(world[n_table:, :2].mean(0)) < 0.05


def test_scale_from_two_points_and_default():
    pts, cams, _s, _ = _scene()
    frame = find_table(pts, cams)
    hint = ScaleHint(
        kind="two_points", point_a=(0.0, 0.0, 0.0), point_b=(0.0, 0.0, 2.0), distance_m=0.5
    )
    assert metric_scale(hint, frame, cams) == (0.25, "two_points")
    scale, source = metric_scale(None, frame, cams)
    assert source == "default" and scale > 0


def test_no_table_is_a_clear_error():
    rng = np.random.default_rng(1)
    _, cams, _, _ = _scene()
    blob = rng.normal(size=(500, 3))
    with pytest.raises(R2R2RError, match="table"):
        find_table(blob, cams)


def test_largest_object_extent_ignores_yaw():
    from pipeline.reconstruct.table_frame import largest_object_extent

    rng = np.random.default_rng(2)
    box = rng.uniform([-0.1, -0.05, 0.0], [0.1, 0.05, 0.2], (2000, 3))
    c, s = np.cos(0.6), np.sin(0.6)
    yawed = box @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]).T
    small = rng.uniform(-0.02, 0.02, (500, 3)) + np.array([0.5, 0.0, 0.02])
    xyz = np.r_[yawed, small]
    comp = np.r_[np.zeros(2000, np.int64), np.ones(500, np.int64)]
    assert abs(largest_object_extent(xyz, comp) - np.sqrt(0.2**2 + 0.1**2 + 0.2**2)) < 0.01
