"""Hands: slot assignment, 3D lifting, the grasped-part rule, motion onset/stop, MediaPipe itself."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.geometry import min_jerk
from pipeline.track.hands import (
    HandDetection,
    HandDetector,
    assign_hands,
    course_onset_and_stop,
    lift_hands,
    motion_onset,
    nearest_part,
    onset_and_stop,
    surface_depth,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _det(hand: str, x: float, score: float = 0.9) -> HandDetection:
    xy = np.c_[np.full(21, x), np.linspace(200, 260, 21)]
    metric = np.c_[np.zeros(21), np.linspace(0, 0.06, 21), np.linspace(0, 0.01, 21)]
    return HandDetection(hand, score, xy, metric)


def test_assign_by_position_and_interpolate() -> None:
    dets = [[_det("right", 100), _det("right", 500)], [], [_det("left", 510)], [_det("right", 120)]]
    kp, met, score = assign_hands(dets, ["left", "right"], every=2, frames=8)
    assert kp.shape == (8, 2, 21, 2) and met.shape == (8, 2, 21, 3) and score.shape == (8, 2)
    assert kp[0, 0, 0, 0] == 100 and kp[0, 1, 0, 0] == 500  # image-left is the left hand
    assert kp[4, 1, 0, 0] == 510  # one hand: the slot whose last wrist was nearest
    assert kp[6, 0, 0, 0] == 120
    assert np.isnan(kp[2]).all()  # frame 2 saw nothing; neighbours do not bridge across it
    assert score[7].sum() == 0  # past the last detection step
    kp1, _, _ = assign_hands(
        [[_det("left", 300, 0.5), _det("right", 200, 0.8)]], ["right"], every=1, frames=1
    )
    assert kp1[0, 0, 0, 0] == 200  # one named hand: the best-scoring detection


def test_lift_with_part_depth_and_metric_fallback() -> None:
    F = 2
    rng = np.random.default_rng(0)
    hand = rng.uniform(-0.05, 0.05, (21, 3))  # metric landmarks, hand-centred
    cam = hand + np.array([0.02, 0.01, 0.55])
    metric = np.repeat(hand[None, None], F, axis=0)
    kp = np.repeat(((cam @ K.T)[:, :2] / cam[:, 2:3])[None, None], F, axis=0)
    depth = np.array([[0.6], [np.nan]])
    out = lift_hands(kp, metric, K, depth)
    tips = out[0, 0, [4, 8], 2].mean()
    assert abs(tips - 0.6) < 1e-9  # fingertips at the part surface
    # No part near: MediaPipe's metric hand placed by PnP recovers the true depth.
    np.testing.assert_allclose(out[1, 0], cam, atol=1e-4)
    uv = (out[0, 0] @ K.T)[:, :2] / out[0, 0, :, 2:3]
    np.testing.assert_allclose(uv, kp[0, 0], atol=1e-6)


def test_surface_depth_ray_casts_the_posed_mesh() -> None:
    import trimesh

    box = trimesh.creation.box((0.1, 0.1, 0.1))
    T = np.eye(4)
    T[:3, 3] = [0, 0, 0.5]
    tips = np.array([[320.0, 240.0], [10.0, 10.0], [np.nan, np.nan]])
    z = surface_depth(tips, np.repeat(T[None, None], 3, axis=0), [(box.vertices, box.faces)], K)
    assert abs(z[0] - 0.45) < 1e-4 and np.isnan(z[1]) and np.isnan(z[2])


def test_nearest_part_is_the_papers_rule() -> None:
    F = 10
    centroids = np.zeros((F, 2, 3))
    centroids[:, 1] = [0.3, 0, 0]
    tips = np.zeros((F, 2, 3)) + np.array([0.25, 0, 0.02])
    tips[:3] = np.nan
    found = nearest_part(tips, centroids)
    assert found is not None
    part, agg = found
    assert part == 1 and agg.shape == (2,)
    assert nearest_part(np.full((F, 2, 3), np.nan), centroids) is None


def test_onset_and_stop() -> None:
    F = 120
    s = np.clip((np.arange(F) - 45) / 40.0, 0, 1)
    s = s**3 * (10 - 15 * s + 6 * s**2)
    T = np.tile(np.eye(4), (F, 1, 1))
    T[:, :3, 3] = np.outer(s, [0.2, 0.05, 0])
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(s, [0, 0, 1.0])).as_matrix()
    rng = np.random.default_rng(0)
    T[:, :3, 3] += rng.normal(0, 3e-4, (F, 3))
    found = onset_and_stop(T, 0.1)
    assert found is not None
    a, b = found
    assert abs(a - 45) <= 3 and abs(b - 85) <= 3
    still = np.tile(np.eye(4), (F, 1, 1))
    still[:, :3, 3] += rng.normal(0, 3e-4, (F, 3))
    assert onset_and_stop(still, 0.1) is None


@settings(max_examples=40, deadline=None)
@given(
    onset=st.floats(25.0, 60.0),
    duration=st.floats(12.0, 60.0),
    reach=st.floats(0.05, 0.4),
    bias=st.floats(0.0, 0.04),
    seed=st.integers(0, 10_000),
)
def test_the_onset_of_a_smooth_move_is_found_within_3_frames(
    onset: float, duration: float, reach: float, bias: float, seed: int
) -> None:
    # A minimum-jerk move from rest, with 1 mm of jitter and, from 10 frames before the
    # onset, a bias of up to 4% of the reach (a track under the arriving hand; the faucet's
    # was 4%). A bias past 10% of the reach is a move of its own.
    f = np.arange(140, dtype=np.float64)
    d = reach * min_jerk((f - onset) / duration)
    d += np.where(f > onset - 10, bias * reach, 0.0) + np.abs(
        np.random.default_rng(seed).normal(0, 1e-3, len(f))
    )
    assert abs(motion_onset(d) - onset) <= 3


def test_a_late_threshold_is_not_the_onset() -> None:
    # The rise is slow at first: 10% of the reach comes 8 frames after the onset.
    f = np.arange(120, dtype=np.float64)
    d = 0.2 * min_jerk((f - 40) / 40)
    assert int(np.argmax(d > 0.02)) >= 47
    assert abs(motion_onset(d) - 40) <= 1


@settings(max_examples=40, deadline=None)
@given(
    onset=st.floats(30.0, 110.0),
    duration=st.floats(40.0, 100.0),
    turn=st.floats(0.5, 1.5),
    lag=st.integers(0, 6),
    early=st.integers(0, 20),
    seed=st.integers(0, 10_000),
)
def test_a_joints_course_gives_its_onset_and_stop_within_4_frames(
    onset: float, duration: float, turn: float, lag: int, early: int, seed: int
) -> None:
    # A minimum-jerk turn from rest to rest with 0.5 deg of jitter and the errors a texture
    # track makes under the hand: it holds the rest angle for ``lag`` frames past the onset,
    # and in the turn's last ``early`` frames it jumps to the end angle once past 85% of it.
    # (Over 800 such draws the worst frame was 3.2 off, the 95th percentile 1.6.)
    f = np.arange(240, dtype=np.float64)
    q = turn * min_jerk((f - onset) / duration)
    q[(f >= onset) & (f < onset + lag)] = 0.0
    q[(q > 0.85 * turn) & (f > onset + duration - early)] = turn
    q += np.random.default_rng(seed).normal(0, np.radians(0.5), len(f))
    found = course_onset_and_stop(q)
    assert found is not None
    assert abs(found[0] - onset) <= 4 and abs(found[1] - (onset + duration)) <= 4


def test_a_course_that_returns_to_rest_has_no_onset_of_its_own() -> None:
    # A drawer opened and shut again: its ends agree; the motion profile decides.
    f = np.arange(200, dtype=np.float64)
    q = 0.2 * (min_jerk((f - 40) / 40) - min_jerk((f - 120) / 40))
    assert course_onset_and_stop(q) is None
    assert course_onset_and_stop(np.zeros(200)) is None


def test_mediapipe_runs_offline_and_sees_no_hand_in_a_blank_frame() -> None:
    det = HandDetector(max_hands=2)
    try:
        assert det.detect(np.full((480, 640, 3), 127, np.uint8)) == []
    finally:
        det.close()
