"""Global initialisation: robust PnP, descriptor matching with near-duplicate scan points."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.track._assets import PartModel, SceneModel
from pipeline.track.initialise import (
    Features,
    Matcher,
    initialise_parts,
    reprojection_errors,
    solve_pose,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _pose(rv: list[float], t: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    T[:3, 3] = t
    return T


def _project(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = pts @ T[:3, :3].T + T[:3, 3]
    return (p @ K.T)[:, :2] / p[:, 2:3]


def test_solve_pose_with_noise_and_outliers() -> None:
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.05, 0.05, (120, 3))
    T = _pose([0.3, -0.2, 0.5], [0.02, -0.01, 0.6])
    xy = _project(T, pts) + rng.normal(0, 0.5, (120, 2))
    xy[:30] = rng.uniform(0, 640, (30, 2))  # 25% outliers
    fit = solve_pose(pts, xy, K)
    assert fit is not None
    assert 85 <= fit.inliers <= 95
    ang = np.degrees(Rotation.from_matrix(fit.T_cam_part[:3, :3].T @ T[:3, :3]).magnitude())
    assert ang < 1.0 and np.linalg.norm(fit.T_cam_part[:3, 3] - T[:3, 3]) < 0.005
    assert fit.error_px < 1.0
    # A good prior is kept (and refined), a hopeless input gives None.
    again = solve_pose(pts, xy, K, guess=fit.T_cam_part)
    assert again is not None and again.inliers >= fit.inliers - 2
    assert solve_pose(pts[:5], xy[:5], K) is None
    assert np.isinf(reprojection_errors(_pose([0, 0, 0], [0, 0, -1]), pts[:3], xy[:3], K)).all()


def test_matching_survives_duplicate_scan_points_and_finds_the_part() -> None:
    rng = np.random.default_rng(1)
    n = 80
    pts = rng.uniform(-0.05, 0.05, (n, 3)).astype(np.float32)
    desc = rng.integers(0, 120, (n, 128)).astype(np.float32)
    # Every point seen twice in the scan with nearly the same descriptor: one 3D spot, two entries.
    pts2 = np.concatenate([pts, pts + 1e-4]).astype(np.float32)
    desc2 = np.concatenate([desc, desc + rng.normal(0, 1, desc.shape)]).astype(np.float32)
    part = PartModel(0, 0, "box", None, np.eye(4), np.full(3, 0.1), pts2, desc2, None)
    table_desc = rng.integers(0, 120, (50, 128)).astype(np.float32)
    scene = SceneModel(
        (part,), rng.uniform(-0.3, 0.3, (50, 3)).astype(np.float32), table_desc, None, None
    )
    T = _pose([0.1, 0.4, -0.2], [0.0, 0.02, 0.5])
    frame = Features(
        _project(T, pts).astype(np.float32),
        (desc + rng.normal(0, 2, desc.shape)).astype(np.float32),
    )
    matcher = Matcher(scene)
    qi, _ = matcher.match(frame)
    assert len(qi) > 0.9 * n  # a plain ratio test would reject nearly all of them
    fits = initialise_parts(frame, matcher, K, [0, -1])
    assert 0 in fits and -1 not in fits
    assert np.linalg.norm(fits[0].T_cam_part[:3, 3] - T[:3, 3]) < 1e-3
