"""Property tests of the trajectory interpolation (spatial normalisation + Slerp) and joint motion."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.geometry import compose, pose, rotation_angle_deg
from pipeline.plan import (
    interpolate_trajectory,
    joint_trajectory,
    joint_values,
    path_progress,
    replay_trajectory,
    resample_trajectory,
)

quats = arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.2)
vecs = arrays(np.float64, 3, elements=st.floats(-0.5, 0.5))
poses = st.builds(pose, quats, vecs)


@st.composite
def trajectories(draw: st.DrawFn) -> np.ndarray:
    """Smooth demo-like trajectories, including degenerate ones (no motion on some or all axes)."""
    n = draw(st.integers(2, 40))
    start, end = draw(poses), draw(poses)
    s = np.linspace(0.0, 1.0, n)
    frozen = draw(st.lists(st.booleans(), min_size=3, max_size=3))
    xyz = start[4:] + s[:, None] * (end[4:] - start[4:])
    xyz[:, 2] += draw(st.floats(0.0, 0.2)) * np.sin(np.pi * s)
    for k in range(3):
        if frozen[k]:
            xyz[:, k] = start[4 + k]
    if draw(st.booleans()):
        quat = np.repeat(start[None, :4], n, axis=0)
    else:
        from pipeline.geometry import slerp

        quat = slerp(start[:4], end[:4], s)
    return np.concatenate([quat, xyz], axis=1)


def _same_pose(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(np.allclose(a[4:], b[4:], atol=tol) and rotation_angle_deg(a[:4], b[:4]) < 1e-5)


@settings(max_examples=80, deadline=None)
@given(trajectories(), poses, poses)
def test_endpoints_are_hit_exactly(tau: np.ndarray, start: np.ndarray, end: np.ndarray) -> None:
    out = interpolate_trajectory(tau, start, end)
    assert out.shape == tau.shape
    np.testing.assert_array_equal(out[0], pose(start[:4], start[4:]))
    np.testing.assert_array_equal(out[-1], pose(end[:4], end[4:]))


@settings(max_examples=80, deadline=None)
@given(trajectories(), poses, poses)
def test_no_nan_and_unit_quaternions(tau: np.ndarray, start: np.ndarray, end: np.ndarray) -> None:
    out = interpolate_trajectory(tau, start, end)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(np.linalg.norm(out[:, :4], axis=1), 1.0, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(trajectories())
def test_identity_when_the_endpoints_do_not_change(tau: np.ndarray) -> None:
    out = interpolate_trajectory(tau, tau[0], tau[-1])
    for a, b in zip(out, tau, strict=True):
        assert _same_pose(a, b, 1e-9)


@settings(max_examples=60, deadline=None)
@given(trajectories(), poses)
def test_replay_moves_the_demo_rigidly(tau: np.ndarray, start: np.ndarray) -> None:
    out = replay_trajectory(tau, start)
    np.testing.assert_array_equal(out[0], pose(start[:4], start[4:]))
    # The motion relative to the first pose is the demo's own.
    for k in range(len(tau)):
        assert _same_pose(
            compose(pose(start[:4], start[4:]), compose(np.asarray(_inv(tau[0])), tau[k])),
            out[k],
            1e-7,
        )


def _inv(T: np.ndarray) -> np.ndarray:
    from pipeline.geometry import invert

    return invert(T)


def test_no_motion_at_all_gives_a_straight_blend() -> None:
    """A part that never moves: nothing to scale, the start and end offsets are blended in time."""
    tau = np.repeat(pose(xyz=(0.1, 0.2, 0.3))[None], 11, axis=0)
    out = interpolate_trajectory(tau, pose(xyz=(0.0, 0.0, 0.0)), pose(xyz=(1.0, 0.0, 0.0)))
    np.testing.assert_allclose(out[:, 4], np.linspace(0.0, 1.0, 11), atol=1e-12)
    np.testing.assert_allclose(out[:, 5:], 0.0, atol=1e-12)
    np.testing.assert_allclose(path_progress(tau), np.linspace(0.0, 1.0, 11))


def test_the_lift_arc_keeps_its_shape() -> None:
    """Rescaling x and y must not flatten or stretch the demo's vertical arc."""
    s = np.linspace(0.0, 1.0, 31)
    tau = np.stack([pose(xyz=(0.2 * v, 0.1 * v, 0.05 + 0.15 * np.sin(np.pi * v))) for v in s])
    out = interpolate_trajectory(tau, pose(xyz=(-0.05, 0.02, 0.05)), pose(xyz=(0.25, 0.05, 0.05)))
    np.testing.assert_allclose(out[:, 6], tau[:, 6], atol=1e-12)
    # x is mapped affinely: 0 -> -0.05, 0.2 -> 0.25.
    np.testing.assert_allclose(out[:, 4], -0.05 + tau[:, 4] * 1.5, atol=1e-12)


def test_tiny_axis_is_shifted_not_amplified() -> None:
    """A 1 mm wobble along y must stay 1 mm when the new end moves 10 cm in y (no divide by ~0)."""
    s = np.linspace(0.0, 1.0, 21)
    tau = np.stack([pose(xyz=(0.3 * v, 0.001 * np.sin(2 * np.pi * v), 0.0)) for v in s])
    out = interpolate_trajectory(tau, tau[0], pose(xyz=(0.3, 0.1, 0.0)))
    wobble = out[:, 5] - 0.1 * path_progress(tau)
    np.testing.assert_allclose(wobble, tau[:, 5], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(trajectories(), st.floats(5.0, 60.0), st.floats(5.0, 60.0))
def test_resampling_keeps_the_endpoints(tau: np.ndarray, fps: float, hz: float) -> None:
    out = resample_trajectory(tau, fps, hz)
    np.testing.assert_array_equal(out[0], tau[0])
    np.testing.assert_array_equal(out[-1], tau[-1])
    assert np.all(np.isfinite(out))


@settings(max_examples=80, deadline=None)
@given(
    st.sampled_from(["revolute", "prismatic"]),
    arrays(np.float64, 3, elements=st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 0.2),
    vecs,
    poses,
    arrays(np.float64, 8, elements=st.floats(-1.2, 1.2)),
)
def test_joint_values_round_trip(
    kind: str, axis: np.ndarray, origin: np.ndarray, T0: np.ndarray, q: np.ndarray
) -> None:
    q = np.concatenate([[0.0], q])
    traj = joint_trajectory(kind, axis, origin, T0, q)  # type: ignore[arg-type]
    np.testing.assert_allclose(joint_values(kind, axis, origin, traj), q, atol=1e-9)  # type: ignore[arg-type]
