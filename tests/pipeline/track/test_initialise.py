"""Global initialisation: robust PnP, descriptor matching with near-duplicate scan points."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.track._assets import PartModel, SceneModel
from pipeline.track.initialise import (
    RANSAC_PX,
    RANSAC_SAMPLE,
    Features,
    Matcher,
    _enough_iterations,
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


@given(st.integers(12, 2000), st.integers(6, 60), st.integers(1, 2000))
def test_ransac_iterations_find_an_acceptable_pose_at_the_confidence(
    n: int, min_inliers: int, cap: int
) -> None:
    k = _enough_iterations(n, min_inliers, cap)
    assert 1 <= k <= cap
    w = min(1.0, min_inliers / n) ** RANSAC_SAMPLE
    if k < cap and w < 1.0:
        # All k samples miss a clean one at most 0.1% of the time, for the worst pose kept.
        assert (1.0 - w) ** k <= 1e-3 + 1e-12


def test_a_few_correspondences_of_a_part_that_is_not_there_fail_fast() -> None:
    import time

    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.05, 0.05, (21, 3))
    xy = rng.uniform(0, 640, (21, 2))  # no pose explains 12 of these
    t = time.perf_counter()
    assert solve_pose(pts, xy, K, iterations=1000) is None
    capped = time.perf_counter() - t
    assert _enough_iterations(21, 12, 1000) < 150
    # Against OpenCV's own 1000 iterations on the same machine (no wall-time constant).
    t = time.perf_counter()
    cv2.solvePnPRansac(
        pts, xy, K, None, iterationsCount=1000, reprojectionError=RANSAC_PX, confidence=0.999,
        flags=cv2.SOLVEPNP_SQPNP,
    )  # fmt: skip
    assert capped < 0.5 * (time.perf_counter() - t)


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


def _correct_matches(query_xy, query_desc, train_xy, train_desc) -> int:
    """Ratio-test matches (0.8) that land within 1.5 px of the query keypoint."""
    import cv2

    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(
        np.asarray(query_desc, np.float32), np.asarray(train_desc, np.float32), k=2
    )
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    return sum(int(np.linalg.norm(query_xy[m.queryIdx] - train_xy[m.trainIdx]) < 1.5) for m in good)


def test_frame_descriptors_match_the_scans_colmap_descriptors() -> None:
    """OpenCV SIFT of a scan photo, as root_sift gives it, matches pycolmap's SIFT of it."""
    import cv2
    import pycolmap

    from pipeline.synthetic import build_example
    from pipeline.track.initialise import root_sift

    photo = sorted((build_example("pick_toy", size="small").root / "inputs" / "scan").iterdir())[0]
    gray = np.asarray(cv2.imread(str(photo), cv2.IMREAD_GRAYSCALE), np.uint8)
    kp, desc = pycolmap.Sift(device=pycolmap.Device.cpu).extract(gray.astype(np.float32) / 255.0)
    colmap_xy = np.asarray(kp)[:, :2] - 0.5  # COLMAP's pixel centres are at +0.5
    colmap_desc = np.minimum(np.round(512.0 * np.asarray(desc)), 255.0)  # as stored (uint8)
    kps, cv_desc = cv2.SIFT.create(nfeatures=2000).detectAndCompute(gray, None)
    cv_xy = np.array([k.pt for k in kps], np.float32)
    plain = _correct_matches(cv_xy, cv_desc, colmap_xy, colmap_desc)
    rooted = _correct_matches(cv_xy, root_sift(cv_desc), colmap_xy, colmap_desc)
    # On this photo: 326 of 364 OpenCV keypoints matched right against 269 without root_sift.
    assert rooted > 1.1 * plain and rooted > 0.8 * len(cv_xy)
    assert np.allclose(np.linalg.norm(root_sift(cv_desc[:50]) / 512.0, axis=1), 1.0, atol=0.05)


def test_an_object_cut_into_pieces_too_poor_to_find_alone_is_found_whole() -> None:
    """Three pieces of one object, 8 matches each (under MIN_INLIERS): none is found alone;
    together, as the scan holds them, the object is, and its root first. A piece of an object
    another piece of which is found alone is left to the tracker (it may have moved on it)."""
    rng = np.random.default_rng(2)
    T_scan = [
        _pose([0, 0, 0], [0, 0, 0]),
        _pose([0, 0, 0.3], [0.04, 0, 0]),
        _pose([0.2, 0, 0], [0, 0.04, 0.02]),
    ]
    parts, frame_xy, frame_desc = [], [], []
    T = _pose([0.1, 0.4, -0.2], [0.0, 0.02, 0.5])  # the root's pose in the frame
    for i, Ts in enumerate(T_scan):
        world = rng.uniform(-0.03, 0.03, (8, 3)) + Ts[:3, 3]
        local = (world - Ts[:3, 3]) @ Ts[:3, :3]  # the piece's own frame
        desc = rng.integers(0, 120, (8, 128)).astype(np.float32)
        parts.append(
            PartModel(i, i, f"piece{i}", None if i == 0 else 0, Ts, np.full(3, 0.06),
                      local.astype(np.float32), desc, None)
        )  # fmt: skip
        frame_xy.append(_project(T, world))
        frame_desc.append(desc + rng.normal(0, 2, desc.shape))
    table_desc = rng.integers(0, 120, (50, 128)).astype(np.float32)
    scene = SceneModel(
        tuple(parts), rng.uniform(-0.3, 0.3, (50, 3)).astype(np.float32), table_desc, None, None
    )
    frame = Features(
        np.concatenate(frame_xy).astype(np.float32), np.concatenate(frame_desc).astype(np.float32)
    )
    matcher = Matcher(scene)
    fits = initialise_parts(frame, matcher, K, [2, 1, 0])
    assert list(fits) == [0]  # the root, found whole; its pieces are then seated on it
    assert np.linalg.norm(fits[0].T_cam_part[:3, 3] - T[:3, 3]) < 1e-3
    assert fits[0].inliers >= 20
    # Alone, each piece is too poor to be found.
    assert initialise_parts(frame, Matcher(scene, parts=[1]), K, [1]) == {}
    # Looked for while the rest of its object is tracked (a drawer lost on its cabinet), a
    # piece is not put back where the scan had it.
    assert initialise_parts(frame, matcher, K, [1, 2]) == {}


def test_a_parts_root_is_its_topmost_ancestor() -> None:
    """A grandchild's root is the free object it hangs from; a free part is its own root."""
    z = np.zeros((0, 3), np.float32)
    parts = tuple(
        PartModel(i, i, f"p{i}", parent, np.eye(4), np.ones(3), z, np.zeros((0, 128), np.float32), None)
        for i, parent in enumerate([None, 0, 1, None])
    )  # fmt: skip
    scene = SceneModel(parts, z, np.zeros((0, 128), np.float32), None, None)
    assert [scene.root(i) for i in range(4)] == [0, 0, 0, 3]
