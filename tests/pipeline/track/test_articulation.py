"""Joint fits from relative motion: revolute, prismatic, fixed; the constrained child."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.track.articulation import constrain, fit_joint


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _setup(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    T_cam_parent = _T(
        Rotation.from_rotvec(rng.normal(0, 0.5, 3)).as_matrix(), np.array([0.05, -0.02, 0.7])
    )
    T_pc_scan = _T(np.eye(3), np.array([0.1, 0.02, 0.2]))
    return T_cam_parent, T_pc_scan


@settings(max_examples=20, deadline=None)
@given(
    axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
        lambda a: np.linalg.norm(a) > 0.3
    ),
    sweep=st.floats(0.3, 1.5),
    seed=st.integers(0, 1000),
)
def test_revolute_axis_origin_and_range(
    axis: tuple[float, float, float], sweep: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    T_cp, T_pc_scan = _setup(rng)
    a = np.asarray(axis) / np.linalg.norm(axis)
    q = np.array([0.1, 0.0, 0.25])  # a point on the hinge, parent frame
    values = np.linspace(0.0, sweep, 40)
    M = np.stack([_T(R, q - R @ q) for R in Rotation.from_rotvec(np.outer(values, a)).as_matrix()])
    T_cam_child = T_cp[None] @ M @ T_pc_scan
    T_cam_child[:, :3, 3] += rng.normal(0, 2e-4, (40, 3))
    joint = fit_joint(np.repeat(T_cp[None], 40, axis=0), T_cam_child, T_pc_scan)
    assert joint.type == "revolute"
    assert np.degrees(np.arccos(min(1.0, abs(joint.axis @ a)))) < 1.0
    # The fitted origin lies on the true hinge line.
    off = joint.origin - q
    assert np.linalg.norm(off - (off @ a) * a) < 0.01
    lo, hi = joint.range
    assert abs(lo) < 0.02 and abs(hi - sweep) < 0.02
    assert joint.residual < 0.002


def test_prismatic_and_constrain() -> None:
    rng = np.random.default_rng(1)
    T_cp, T_pc_scan = _setup(rng)
    a = np.array([1.0, 0.2, 0.0]) / np.linalg.norm([1.0, 0.2, 0.0])
    values = np.linspace(0.0, 0.16, 30)
    M = np.stack([_T(np.eye(3), v * a) for v in values])
    T_cam_child = T_cp[None] @ M @ T_pc_scan
    noisy = T_cam_child.copy()
    noisy[:, :3, 3] += rng.normal(0, 5e-4, (30, 3))
    parents = np.repeat(T_cp[None], 30, axis=0)
    joint = fit_joint(parents, noisy, T_pc_scan)
    assert joint.type == "prismatic"
    assert np.degrees(np.arccos(min(1.0, abs(joint.axis @ a)))) < 1.0
    assert abs(joint.range[1] - 0.16) < 0.003
    fixed = constrain(parents, joint, T_pc_scan)
    assert (
        np.abs(fixed[:, :3, 3] - T_cam_child[:, :3, 3]).max()
        < np.abs(noisy[:, :3, 3] - T_cam_child[:, :3, 3]).max()
    )


def test_no_relative_motion_is_fixed() -> None:
    rng = np.random.default_rng(2)
    T_cp, T_pc_scan = _setup(rng)
    parents = np.repeat(T_cp[None], 20, axis=0)
    joint = fit_joint(parents, parents @ T_pc_scan, T_pc_scan)
    assert joint.type == "fixed"
    assert joint.range == (0.0, 0.0)
