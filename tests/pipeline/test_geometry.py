"""Property tests of the pose maths everything rests on."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.geometry import (
    as_matrix,
    compose,
    from_matrix,
    invert,
    look_at,
    min_jerk,
    normalize_quat,
    pose,
    rotation_angle_deg,
    slerp,
    transform_points,
)

quats = arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.1)
vecs = arrays(np.float64, 3, elements=st.floats(-2, 2))
poses = st.builds(pose, quats, vecs)


def _close(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    """Poses equal up to the quaternion sign."""
    same = np.allclose(a, b, atol=tol)
    flipped = np.allclose(np.concatenate([-a[:4], a[4:]]), b, atol=tol)
    return bool(same or flipped)


@settings(max_examples=100, deadline=None)
@given(poses)
def test_inverse_composes_to_identity(T: np.ndarray) -> None:
    assert _close(compose(T, invert(T)), pose())
    assert _close(compose(invert(T), T), pose())


@settings(max_examples=100, deadline=None)
@given(poses, poses, poses)
def test_composition_is_associative_and_matches_matrices(
    A: np.ndarray, B: np.ndarray, C: np.ndarray
) -> None:
    assert _close(compose(compose(A, B), C), compose(A, compose(B, C)), 1e-8)
    assert np.allclose(as_matrix(compose(A, B)), as_matrix(A) @ as_matrix(B), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(poses, arrays(np.float64, (5, 3), elements=st.floats(-1, 1)))
def test_matrix_round_trip_and_point_transform(T: np.ndarray, p: np.ndarray) -> None:
    assert _close(from_matrix(as_matrix(T)), T, 1e-9)
    M = as_matrix(T)
    assert np.allclose(transform_points(T, p), p @ M[:3, :3].T + M[:3, 3])


@settings(max_examples=100, deadline=None)
@given(quats)
def test_normalised_quaternions_are_unit_and_canonical(q: np.ndarray) -> None:
    n = normalize_quat(q)
    assert np.isclose(np.linalg.norm(n), 1.0)
    assert n[0] >= 0.0
    assert rotation_angle_deg(n, q) < 1e-5


@settings(max_examples=100, deadline=None)
@given(quats, quats, st.floats(0, 1))
def test_slerp_hits_endpoints_and_stays_on_the_geodesic(
    a: np.ndarray, b: np.ndarray, s: float
) -> None:
    out = slerp(a, b, [0.0, s, 1.0])
    assert rotation_angle_deg(out[0], a) < 1e-6
    assert rotation_angle_deg(out[2], b) < 1e-6
    total = rotation_angle_deg(a, b)
    assert np.isclose(
        rotation_angle_deg(a, out[1]) + rotation_angle_deg(out[1], b), total, atol=1e-4
    )
    assert np.allclose(np.linalg.norm(out, axis=-1), 1.0)


def test_zero_quaternion_is_refused() -> None:
    try:
        normalize_quat([0.0, 0.0, 0.0, 0.0])
    except ValueError:
        return
    raise AssertionError("a zero quaternion must raise")


unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(deadline=None)
@given(st.tuples(unit, unit, unit), st.tuples(unit, unit, unit), st.floats(-30.0, 30.0))
def test_look_at_puts_the_target_on_the_optical_axis(
    eye: tuple[float, ...], target: tuple[float, ...], roll: float
) -> None:
    if np.linalg.norm(np.subtract(target, eye)) < 1e-3:
        return
    T = look_at(eye, target)
    p_cam = transform_points(invert(T), np.asarray(target)[None])[0]
    assert np.allclose(p_cam[:2], 0.0, atol=1e-9) and p_cam[2] > 0
    # y (image down) has no component along world up: the horizon is level.
    y = as_matrix(T)[:3, 1]
    assert y[2] <= 1e-9
    # A roll turns the image about the optical axis and nothing else.
    T_roll = look_at(eye, target, roll_deg=roll)
    p_roll = transform_points(invert(T_roll), np.asarray(target)[None])[0]
    assert np.allclose(p_roll[:2], 0.0, atol=1e-9)
    assert np.isclose(rotation_angle_deg(T[:4], T_roll[:4]), abs(roll), atol=1e-6)


def test_look_at_straight_down_still_gives_a_camera() -> None:
    T = as_matrix(look_at((0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.allclose(T[:3, 2], (0.0, 0.0, -1.0))


@given(st.floats(-1.0, 2.0), st.floats(0.0, 1.0))
def test_min_jerk_runs_from_rest_to_rest_symmetrically(s: float, t: float) -> None:
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0
    assert float(min_jerk(s)) == float(min_jerk(np.clip(s, 0.0, 1.0)))  # held outside [0, 1]
    assert abs(float(min_jerk(1.0 - t)) - (1.0 - float(min_jerk(t)))) < 1e-12
    # It starts at rest: the distance grows as the cube of the time.
    assert float(min_jerk(t / 100)) <= 10 * (t / 100) ** 3 + 1e-15
    grid = np.linspace(0.0, 1.0, 101)
    assert np.all(np.diff(min_jerk(grid)) >= 0)
