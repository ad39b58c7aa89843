"""Joint fits from relative motion: revolute, prismatic, fixed; the constrained child."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.track.articulation import (
    OFF_SCAN_DEG,
    OFF_SCAN_FRAC,
    SNAP_DEG,
    Joint,
    box_axes,
    constrain,
    fit_joint,
    joint_values,
    off_hints_deg,
)

AXES = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda a: np.linalg.norm(a) > 0.3
)  # axis directions, not too short to normalise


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
    axis=AXES,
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


@settings(max_examples=30, deadline=None)
@given(
    axis=AXES,
    kind=st.sampled_from(["revolute", "prismatic"]),
    seed=st.integers(0, 1000),
)
def test_joint_values_read_back_what_constrain_poses(
    axis: tuple[float, float, float], kind: str, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    T_cp, T_pc_scan = _setup(rng)
    a = np.asarray(axis) / np.linalg.norm(axis)
    reach = 3.0 if kind == "revolute" else 0.3  # rad (under pi) or m
    values = rng.uniform(-reach, reach, 25)
    joint = Joint(kind, a, np.array([0.1, 0.0, 0.25]), values, 0.0)  # pyright: ignore[reportArgumentType]
    parents = np.repeat(T_cp[None], 25, axis=0)
    back = joint_values(parents, constrain(parents, joint, T_pc_scan), T_pc_scan, joint)
    assert np.allclose(back, values, atol=1e-9)


def test_no_relative_motion_is_fixed() -> None:
    rng = np.random.default_rng(2)
    T_cp, T_pc_scan = _setup(rng)
    parents = np.repeat(T_cp[None], 20, axis=0)
    joint = fit_joint(parents, parents @ T_pc_scan, T_pc_scan)
    assert joint.type == "fixed"
    assert joint.range == (0.0, 0.0)


def _box(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of a 0.4 x 0.3 x 0.5 m box yawed by ``yaw`` (part frame = world axes), its edges."""
    corners = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (-0.15, 0.15) for z in (0, 0.5)])
    R = Rotation.from_euler("z", yaw).as_matrix()
    return corners @ R.T, R.T  # rows of R.T: the box's x, y, z edges in the part frame


@settings(max_examples=20, deadline=None)
@given(yaw=st.floats(-np.pi, np.pi))
def test_box_axes_are_the_footprint_edges_and_the_table_normal(yaw: float) -> None:
    vertices, edges = _box(yaw)
    hints = box_axes(vertices, np.eye(3))
    for edge in edges:
        assert np.abs(hints @ edge).max() > np.cos(np.radians(0.5))


def _slide_seen_with_depth_bias(
    axis: np.ndarray, bias: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A drawer sliding along ``axis`` whose track drifts along the camera's ray (parent frame)."""
    rng = np.random.default_rng(seed)
    T_cp, T_pc_scan = _setup(rng)
    values = np.linspace(0.0, 0.2, 40)
    T_cam_child = T_cp[None] @ np.stack([_T(np.eye(3), v * axis) for v in values]) @ T_pc_scan
    rays = T_cam_child[:, :3, 3] / np.linalg.norm(T_cam_child[:, :3, 3], axis=1, keepdims=True)
    T_cam_child[:, :3, 3] += (bias * values / 0.2)[:, None] * rays  # depth error grows with motion
    T_cam_child[:, :3, 3] += rng.normal(0, 3e-4, (40, 3))
    return np.repeat(T_cp[None], 40, axis=0), T_cam_child, T_pc_scan


@settings(max_examples=20, deadline=None)
@given(yaw=st.floats(-np.pi, np.pi), seed=st.integers(0, 1000))
def test_a_depth_biased_slide_snaps_to_the_parents_edge(yaw: float, seed: int) -> None:
    vertices, edges = _box(yaw)
    parents, children, T_pc_scan = _slide_seen_with_depth_bias(edges[0], 0.04, seed)
    free = fit_joint(parents, children, T_pc_scan)
    hinted = fit_joint(parents, children, T_pc_scan, axis_hints=box_axes(vertices, np.eye(3)))
    assert free.axis_source == "fit" and hinted.axis_source == "hint"
    assert hinted.type == "prismatic"
    assert np.degrees(np.arccos(min(1.0, abs(hinted.axis @ edges[0])))) < 0.5
    # The depth drift runs along the camera's rays; its share along the slide stays in the range.
    rays = children[:, :3, 3] / np.linalg.norm(children[:, :3, 3], axis=1, keepdims=True)
    along = abs(rays.mean(axis=0) @ (parents[0, :3, :3] @ edges[0]))
    assert abs(hinted.range[1] - 0.2) < 0.01 + 0.04 * along
    assert hinted.residual < 0.003  # across the camera's rays the slide is explained


@pytest.mark.parametrize(("tilt_deg", "snapped"), [(3.0, True), (10.0, False)])
def test_a_long_slide_a_few_degrees_off_an_edge_snaps_to_it(tilt_deg: float, snapped: bool) -> None:
    """A drawer slid 15 cm whose track slides a few degrees off the cabinet's edge, across the
    camera's rays (it looks down the parent's z): within SNAP_TILT_DEG or so the edge wins, its
    misfit under what such a tilt misses; 10 deg off it is a different axis and is kept."""
    vertices, edges = _box(0.5)
    rng = np.random.default_rng(7)
    T_cp = _T(np.eye(3), np.array([0.05, -0.02, 0.7]))
    T_pc_scan = _T(np.eye(3), np.array([0.1, 0.02, 0.2]))
    t = np.radians(tilt_deg)
    slide = np.cos(t) * edges[0] + np.sin(t) * edges[1]
    values = np.r_[np.zeros(20), np.linspace(0.0, 0.15, 40), np.full(20, 0.15)]
    children = T_cp[None] @ np.stack([_T(np.eye(3), v * slide) for v in values]) @ T_pc_scan
    children[:, :3, 3] += rng.normal(0, 3e-4, (len(values), 3))
    parents = np.repeat(T_cp[None], len(values), axis=0)
    joint = fit_joint(parents, children, T_pc_scan, axis_hints=box_axes(vertices, np.eye(3)))
    assert joint.type == "prismatic"
    assert (joint.axis_source == "hint") == snapped
    target = edges[0] if snapped else slide
    assert np.degrees(np.arccos(min(1.0, abs(joint.axis @ target)))) < 0.5


def test_an_axis_far_from_every_hint_is_kept() -> None:
    vertices, edges = _box(0.0)
    diagonal = (edges[0] + edges[1] + edges[2]) / np.sqrt(3)  # 55 deg from each edge
    parents, children, T_pc_scan = _slide_seen_with_depth_bias(diagonal, 0.0, 3)
    joint = fit_joint(parents, children, T_pc_scan, axis_hints=box_axes(vertices, np.eye(3)))
    assert joint.axis_source == "fit"
    assert np.degrees(np.arccos(min(1.0, abs(joint.axis @ diagonal)))) < 1.0


def test_a_turn_whose_track_runs_off_in_depth_is_still_revolute() -> None:
    """The faucet handle: still for most of the demo, then turned 60 deg under the hand while
    its tracked position runs off along the camera's ray (25 cm by the end)."""
    rng = np.random.default_rng(4)
    T_cp, T_pc_scan = _setup(rng)
    a = np.array([0.0, 0.0, 1.0])
    q = T_pc_scan[:3, 3] + np.array([0.05, 0.0, 0.0])
    values = np.r_[np.zeros(70), np.linspace(0.0, 1.05, 30), np.full(20, 1.05)]
    M = np.stack([_T(R, q - R @ q) for R in Rotation.from_rotvec(np.outer(values, a)).as_matrix()])
    T_cam_child = T_cp[None] @ M @ T_pc_scan
    rays = T_cam_child[:, :3, 3] / np.linalg.norm(T_cam_child[:, :3, 3], axis=1, keepdims=True)
    run = np.r_[np.zeros(70), np.linspace(0.0, 0.25, 30), np.full(20, 0.25)]
    T_cam_child[:, :3, 3] += run[:, None] * rays
    T_cam_child[:, :3, 3] += rng.normal(0, 3e-4, (120, 3))
    joint = fit_joint(np.repeat(T_cp[None], 120, axis=0), T_cam_child, T_pc_scan)
    assert joint.type == "revolute"
    assert np.degrees(np.arccos(min(1.0, abs(joint.axis @ a)))) < 2.0
    assert abs(joint.range[1] - 1.05) < 0.05


def test_a_turn_measured_about_a_tilted_axis_competes_on_the_hints() -> None:
    """The faucet handle of one real reconstruction of the example (its smoothed tracks as the
    stage fits them, ``data/faucet_handle_tracks.npz``): under the hand its rotations came out
    about an axis 40 deg off the table normal, too far to snap, and a slide fitted them better
    than that turn (0.087 against 0.096 m of median misfit). Turned about the table normal, a
    hint, they fit best (0.073): the handle is revolute about it, 44 deg of its 57 deg turn."""
    d = np.load(Path(__file__).parent / "data" / "faucet_handle_tracks.npz")
    args = (
        d["T_cam_parent"].astype(np.float64),
        d["T_cam_child"].astype(np.float64),
        d["T_parent_child_scan"],
        d["weight"].astype(np.float64),
    )
    assert fit_joint(*args).type == "prismatic"  # without the hints
    joint = fit_joint(*args, d["axis_hints"])
    assert joint.type == "revolute" and joint.axis_source == "hint"
    normal = d["axis_hints"][2]  # the table normal, in the parent frame
    assert np.degrees(np.arccos(min(1.0, abs(float(joint.axis @ normal))))) < 1e-6
    assert 0.6 < joint.range[1] < 1.1


def test_a_piece_of_a_carried_toy_is_fixed_to_it() -> None:
    """The head of one real reconstruction of the toy example, which the part cut split from
    its body by colour (``data/toy_head_tracks.npz``, the smoothed tracks as the stage fits
    them). Carried in the hand that holds it, the head's track turned 27 deg where the body
    turned 60: 46 deg on its parent at the end, and it had drifted 11 deg as the hand
    arrived. At rest away from the hand it never moved on the body: it is fixed to it."""
    d = np.load(Path(__file__).parent / "data" / "toy_head_tracks.npz")
    T_cp, T_cc = d["T_cam_parent"].astype(np.float64), d["T_cam_child"].astype(np.float64)
    S = d["T_parent_child_scan"]
    M = np.linalg.inv(T_cp) @ T_cc @ np.linalg.inv(S)
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(M[-1, :3, :3]).as_rotvec())) > 40
    joint = fit_joint(T_cp, T_cc, S, d["weight"].astype(np.float64), d["axis_hints"])
    assert joint.type == "fixed"
    assert joint.range == (0.0, 0.0)


def _carried_lid(opens: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box carried over frames 60-120 (20 cm, 50 deg), its lid's track drifting 15 deg on it
    over the carry and staying so; with ``opens``, the lid then turns 40 deg about its hinge
    over frames 170-200, the box at rest."""
    rng = np.random.default_rng(3)
    T_cp0, T_pc_scan = _setup(rng)
    F = 240
    f = np.arange(F)
    carry = np.clip((f - 60) / 60, 0, 1)
    lid = np.clip((f - 170) / 30, 0, 1) if opens else np.zeros(F)
    hinge = np.array([0.1, -0.05, 0.2])
    parents, children = np.empty((F, 4, 4)), np.empty((F, 4, 4))
    for k in range(F):
        moved = _T(
            Rotation.from_euler("z", 50 * carry[k], degrees=True).as_matrix(),
            np.array([0.2 * carry[k], 0.0, 0.0]),
        )
        R = Rotation.from_euler("y", 40 * lid[k], degrees=True).as_matrix()
        turn = _T(R, hinge - R @ hinge)
        drift = _T(Rotation.from_euler("x", 15 * carry[k], degrees=True).as_matrix(), np.zeros(3))
        noise = _T(
            Rotation.from_rotvec(rng.normal(0, 0.003, 3)).as_matrix(), rng.normal(0, 5e-4, 3)
        )
        parents[k] = T_cp0 @ moved
        children[k] = parents[k] @ turn @ drift @ noise @ T_pc_scan
    return parents, children, T_pc_scan


def test_a_lid_opened_on_a_box_put_down_is_revolute_and_its_carry_drift_is_not() -> None:
    joint = fit_joint(*_carried_lid(opens=True))
    assert joint.type == "revolute"
    assert joint.range[1] > np.radians(30)
    assert fit_joint(*_carried_lid(opens=False)).type == "fixed"


@settings(max_examples=30, deadline=None)
@given(tilt=st.floats(0.0, 90.0), spin=st.floats(-180.0, 180.0), flip=st.booleans())
def test_an_axis_is_as_far_off_the_hints_as_it_is_tilted(
    tilt: float, spin: float, flip: bool
) -> None:
    """Hints: the table normal and two edges. An axis tilted ``tilt`` deg from the normal
    towards an edge is that far from the normal and ``90 - tilt`` from the edge, in either
    sense; turned about the normal too, it is no nearer the hints than the normal allows."""
    hints = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]])  # any length
    t = np.radians(tilt)
    axis = np.array([np.sin(t), 0.0, np.cos(t)]) * (-1.0 if flip else 1.0)
    assert abs(off_hints_deg(axis, hints) - min(tilt, 90.0 - tilt)) < 1e-6
    s = np.radians(spin)
    turned = np.array([np.sin(t) * np.cos(s), np.sin(t) * np.sin(s), np.cos(t)])
    assert off_hints_deg(turned, hints) <= tilt + 1e-6
    assert off_hints_deg(axis, np.zeros((0, 3))) == 0.0


@settings(max_examples=30, deadline=None)
@given(
    kind=st.sampled_from(["revolute", "prismatic"]),
    seed=st.integers(0, 10_000),
    size=st.floats(0.05, 0.5),
)
def test_poses_an_askew_axis_moves_past_the_targets_are_the_moved_ones(
    kind: str, seed: int, size: float
) -> None:
    """An axis SNAP_DEG off the true one moves the child by at most 2 deg (2% of its size)
    on frames ``moved`` leaves out, and by more on the others past twice the threshold."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    tilt_about = np.cross(axis, rng.normal(size=3))
    tilt_about /= np.linalg.norm(tilt_about)
    askew = Rotation.from_rotvec(np.radians(SNAP_DEG) * tilt_about).apply(axis)
    reach = np.radians(60.0) if kind == "revolute" else 0.3 * size
    values = rng.uniform(-reach, reach, 200)
    true = Joint(kind, axis, np.zeros(3), values, 0.0)  # type: ignore[arg-type]
    off = Joint(kind, askew, np.zeros(3), values, 0.0)  # type: ignore[arg-type]
    A, B = true.motion(values), off.motion(values)
    if kind == "revolute":
        R = np.einsum("nji,njk->nik", A[:, :3, :3], B[:, :3, :3])
        moved_by = np.degrees(Rotation.from_matrix(R).magnitude())
        target, far = 2.0, np.abs(values) > 2 * np.radians(OFF_SCAN_DEG)
    else:
        moved_by = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1) / size * 100
        target, far = 2.0, np.abs(values) > 2 * OFF_SCAN_FRAC * size
    moved = true.moved(size)
    assert np.all(moved_by[~moved] <= target + 1e-9)
    assert np.all(moved_by[far] > target)
    assert not Joint("fixed", axis, np.zeros(3), values, 0.0).moved(size).any()
