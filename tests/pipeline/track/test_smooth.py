"""Temporal processing: zero-lag smoothing, outliers, gaps, pins, confidence."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.track.hands import onset_and_stop
from pipeline.track.joint_track import SMOOTH_FRAMES
from pipeline.track.smooth import (
    confidence,
    frames_to_nearest,
    low_confidence_segments,
    quadratic_filter,
    smooth_track,
    true_runs,
)


def _poses(rotvecs: np.ndarray, trans: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(trans), 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(rotvecs).as_matrix()
    T[:, :3, 3] = trans
    return T


def _rot_err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(
        (Rotation.from_matrix(a[:, :3, :3]).inv() * Rotation.from_matrix(b[:, :3, :3])).magnitude()
    )


@settings(max_examples=25, deadline=None)
@given(
    w=st.floats(-0.05, 0.05),
    v=st.tuples(st.floats(-0.01, 0.01), st.floats(-0.01, 0.01), st.floats(-0.01, 0.01)),
    acc=st.floats(-2e-4, 2e-4),
)
def test_quadratic_motion_passes_through_without_lag(
    w: float, v: tuple[float, float, float], acc: float
) -> None:
    F = 40
    f = np.arange(F, dtype=float)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    T = _poses(
        np.outer(w * f, axis), np.outer(f, v) + np.outer(acc * f**2, [1, 0, 0]) + [0, 0, 0.6]
    )
    out = smooth_track(T, np.ones(F), 0.1)
    assert out.valid.all()
    assert _rot_err(out.T, T).max() < 1e-6
    assert np.abs(out.T[:, :3, 3] - T[:, :3, 3]).max() < 1e-9


def test_noise_is_reduced_and_outliers_rejected() -> None:
    rng = np.random.default_rng(0)
    F = 80
    f = np.arange(F, dtype=float)
    truth = _poses(np.outer(0.01 * f, [0, 0, 1]), np.c_[0.002 * f, np.zeros(F), np.full(F, 0.5)])
    noisy = truth.copy()
    noisy[:, :3, 3] += rng.normal(0, 0.001, (F, 3))
    noisy[:, :3, :3] = (
        Rotation.from_rotvec(rng.normal(0, np.radians(0.3), (F, 3))).as_matrix() @ noisy[:, :3, :3]
    )
    bad = [10, 40, 41]
    noisy[bad, :3, 3] += 0.05  # far off: must be rejected
    out = smooth_track(noisy, np.ones(F), 0.1)
    assert set(np.flatnonzero(out.outlier)) == set(bad)
    assert not out.valid[bad].any()
    good = np.setdiff1d(np.arange(F), bad)
    raw_err = np.linalg.norm(noisy[good, :3, 3] - truth[good, :3, 3], axis=1).mean()
    smooth_err = np.linalg.norm(out.T[good, :3, 3] - truth[good, :3, 3], axis=1).mean()
    assert smooth_err < 0.7 * raw_err
    assert np.linalg.norm(out.T[bad, :3, 3] - truth[bad, :3, 3], axis=1).max() < 0.005


def test_gaps_are_bridged_and_ends_held() -> None:
    F = 60
    f = np.arange(F, dtype=float)
    truth = _poses(np.outer(0.02 * f, [1, 0, 0]), np.c_[0.001 * f, np.zeros(F), np.full(F, 0.5)])
    w = np.ones(F)
    w[20:35] = 0.0  # a loss
    w[:8] = 0.0  # not found at the start
    out = smooth_track(truth, w, 0.1)
    assert not out.valid[20:35].any() and out.valid[35:].all()
    assert out.gap[27] > 5
    # Linear motion: the bridge is exact.
    assert np.abs(out.T[20:35, :3, 3] - truth[20:35, :3, 3]).max() < 1e-6
    assert _rot_err(out.T[20:35], truth[20:35]).max() < 1e-4
    np.testing.assert_allclose(out.T[0], out.T[5], atol=1e-9)  # held before the first fit


def test_a_part_picked_up_out_of_sight_is_held_until_it_moves() -> None:
    # Still until frame 30, then constant acceleration; lost from frame 22 to 39.
    F = 70
    f = np.arange(F, dtype=float)
    x = np.where(f < 30, 0.0, 0.5 * 0.0004 * (f - 30) ** 2)
    truth = _poses(np.zeros((F, 3)), np.c_[x, np.zeros(F), np.full(F, 0.5)])
    w = np.ones(F)
    w[22:40] = 0.0
    out = smooth_track(truth, w, 0.1)
    err = np.linalg.norm(out.T[22:40, :3, 3] - truth[22:40, :3, 3], axis=1)
    linear = np.interp(f[22:40], [21, 40], [x[21], x[40]])
    assert err.max() < 0.3 * np.abs(linear - x[22:40]).max()
    onset, seen = onset_and_stop(out.T, 0.1), onset_and_stop(truth, 0.1)
    assert onset is not None and seen is not None and abs(onset[0] - seen[0]) <= 2


def test_a_move_wholly_out_of_sight_starts_and_stops_smoothly() -> None:
    # Still, then a 20 cm move from frame 30 to 50 (minimum jerk), then still; lost 20-59.
    F = 80
    f = np.arange(F, dtype=float)
    u = np.clip((f - 30) / 20, 0, 1)
    x = 0.2 * u**3 * (10 - 15 * u + 6 * u**2)
    truth = _poses(np.zeros((F, 3)), np.c_[x, np.zeros(F), np.full(F, 0.5)])
    w = np.ones(F)
    w[20:60] = 0.0
    out = smooth_track(truth, w, 0.1)
    # A linear fill would jump to its full speed at the loss's edges; this one starts and
    # ends at rest.
    speed = np.abs(np.diff(out.T[:, 0, 3]))
    linear_speed = 0.2 / 41
    assert speed[19:23].max() < 0.25 * linear_speed and speed[56:60].max() < 0.25 * linear_speed
    linear = np.interp(f[20:60], [19, 60], [0.0, 0.2])
    err = np.abs(out.T[20:60, 0, 3] - x[20:60])
    assert err.mean() < np.abs(linear - x[20:60]).mean()


def test_pins_are_exact_and_bad_ranges_dropped() -> None:
    F = 30
    T = _poses(np.zeros((F, 3)), np.c_[np.zeros((F, 2)), np.full(F, 0.5)])
    fix = np.eye(4)
    fix[:3, 3] = [0.01, 0.0, 0.5]
    bad = np.zeros(F, bool)
    bad[5:9] = True
    out = smooth_track(T, np.ones(F), 0.1, pins={15: fix}, bad=bad)
    np.testing.assert_allclose(out.T[15], fix, atol=1e-12)
    assert out.valid[15] and not out.valid[5:9].any()
    # The neighbours bend towards the fix.
    assert 0 < out.T[14, 0, 3] < 0.01


def test_confidence_and_segments() -> None:
    F = 20
    T = _poses(np.zeros((F, 3)), np.c_[np.zeros((F, 2)), np.full(F, 0.5)])
    w = np.ones(F)
    w[8:12] = 0
    out = smooth_track(T, w, 0.1)
    inl = np.full(F, 100.0)
    err = np.full(F, 0.3)
    c = confidence(out, inl, err, 0.1)
    assert c.dtype == np.float32 and (c >= 0).all() and (c <= 1).all()
    assert c[0] > 0.8 and (c[8:12] < 0.5).all()
    assert low_confidence_segments(c, 0.5) == [(8, 12)]
    assert low_confidence_segments(np.array([0.9, 0.1, 0.9, 0.9, 0.1, 0.1, 0.9]), 0.5, merge=2) == [
        (1, 6)
    ]
    assert low_confidence_segments(np.ones(5), 0.5) == []


@settings(max_examples=50, deadline=None)
@given(st.lists(st.booleans(), max_size=40))
def test_true_runs_cover_the_mask_exactly(bits: list[bool]) -> None:
    mask = np.array(bits, bool)
    runs = true_runs(mask)
    rebuilt = np.zeros(len(mask), bool)
    for a, b in runs:
        assert a < b and not rebuilt[a:b].any()
        rebuilt[a:b] = True
    assert np.array_equal(rebuilt, mask)
    # Runs are maximal: the frames either side of each are False.
    assert all((a == 0 or not mask[a - 1]) and (b == len(mask) or not mask[b]) for a, b in runs)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=40))
def test_frames_to_nearest_is_the_distance_to_the_closest_true_frame(bits: list[bool]) -> None:
    mask = np.array(bits, bool)
    dist = frames_to_nearest(mask)
    for f in range(len(mask)):
        near = [abs(f - g) for g in np.flatnonzero(mask)]
        assert dist[f] == (min(near) if near else len(mask))


def test_the_quadratic_filter_takes_jitter_off_a_turn_without_lag() -> None:
    """A minimum-jerk turn of 60 deg over 40 frames with +-3 deg of frame-to-frame jitter (what
    the faucet handle's angle path gave under the hand), through the joint track's window: the
    filter takes out about half the error and leaves a still joint and a steady turn as they
    were."""
    s = np.clip((np.arange(100) - 30) / 40, 0, 1)
    truth = np.radians(60) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    jitter = np.radians(np.random.default_rng(0).uniform(-3, 3, len(s)))
    after = quadratic_filter(truth + jitter, SMOOTH_FRAMES) - truth
    assert np.sqrt(np.mean(after**2)) < 0.6 * np.sqrt(np.mean(jitter**2))
    ramp = np.linspace(0.0, 1.0, 50, dtype=np.float64)
    np.testing.assert_allclose(quadratic_filter(ramp, SMOOTH_FRAMES), ramp, atol=1e-12)
    np.testing.assert_allclose(quadratic_filter(np.full(20, 0.3), SMOOTH_FRAMES), 0.3, atol=1e-12)
    # Too short to filter: as they were.
    np.testing.assert_allclose(quadratic_filter([0.1, 0.2], SMOOTH_FRAMES), [0.1, 0.2])
