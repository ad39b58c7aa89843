"""A part at rest stands on the table: its depth along the camera ray from contact."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.geometry import as_matrix
from pipeline.task import Workspace
from pipeline.track._assets import load_scene
from pipeline.track.rest import (
    LEVEL_MAX_DEG,
    MIN_DESCENT,
    SETTLE_MAX_M,
    depth_under_table,
    hull_points,
    level_at_rest,
    settle_on_table,
)

BOX = hull_points(trimesh.creation.box((0.08, 0.06, 0.10)).vertices)  # centred on its origin


def _at(x: float, y: float, z: float, F: int = 5) -> np.ndarray:
    T = np.tile(np.eye(4), (F, 1, 1))
    T[:, :3, 3] = [x, y, z]
    return T


@settings(max_examples=50, deadline=None)
@given(
    float_mm=st.floats(-12.0, 12.0),
    cam=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.8, -0.3), st.floats(0.3, 0.8)),
    xy=st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)),
)
def test_a_floating_part_is_slid_along_its_ray_onto_the_table(
    float_mm: float, cam: tuple[float, float, float], xy: tuple[float, float]
) -> None:
    centre = np.array(cam)
    T = _at(*xy, 0.05 + float_mm / 1000)  # its lowest point float_mm above the table
    ray = T[0, :3, 3] - centre
    ray /= np.linalg.norm(ray)
    out, shift = settle_on_table(T, centre, BOX, 0.15, np.ones(5, bool))
    if ray[2] >= -0.25:  # a ray nearly along the table: the height says little
        assert np.allclose(out, T) and not shift.any()
        return
    low = np.einsum("fij,hj->fhi", out[:, :3, :3], BOX)[..., 2].min(axis=1) + out[:, 2, 3]
    assert np.allclose(low, 0.0, atol=1e-9)
    moved = out[0, :3, 3] - centre
    assert np.allclose(moved / np.linalg.norm(moved), ray, atol=1e-9)  # the same image point
    assert np.sign(shift[0]) == np.sign(float_mm) or abs(float_mm) < 1e-9  # away when floating
    assert np.allclose(out[:, :3, :3], T[:, :3, :3])


@settings(max_examples=50, deadline=None)
@given(
    rotvec=st.tuples(*(st.floats(-3.0, 3.0),) * 3),
    xy=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
    sink_mm=st.floats(-30.0, 30.0),
)
def test_depth_under_table_is_how_far_the_lowest_corner_is_below_it(
    rotvec: tuple[float, float, float], xy: tuple[float, float], sink_mm: float
) -> None:
    R = Rotation.from_rotvec(rotvec).as_matrix()
    corners = np.array(trimesh.creation.box((0.08, 0.06, 0.10)).vertices) @ R.T
    T = _at(*xy, float(-corners[:, 2].min()) - sink_mm / 1000, F=2)  # lowest corner sink_mm down
    T[:, :3, :3] = R
    T[1, 2, 3] += 0.2  # lifted 20 cm
    depth = depth_under_table(T, BOX)
    assert np.allclose(depth, [sink_mm / 1000, sink_mm / 1000 - 0.2], atol=1e-9)
    assert np.isneginf(depth_under_table(T, np.zeros((0, 3)))).all()  # no mesh: never under


def test_moving_frames_far_floats_and_parts_on_others_are_left() -> None:
    centre = np.array([0.0, -0.5, 0.5])
    T = _at(0.0, 0.0, 0.055)
    rest = np.array([True, True, False, True, True])
    out, shift = settle_on_table(T, centre, BOX, 0.15, rest)
    assert shift[2] == 0.0 and np.all(shift[rest] > 0)
    assert np.allclose(out[2], T[2])
    # 3 cm up: it stands on something else.
    high = _at(0.0, 0.0, 0.05 + SETTLE_MAX_M + 0.015)
    assert not settle_on_table(high, centre, BOX, 0.15, np.ones(5, bool))[1].any()
    # Over another part's footprint: that part may carry it.
    under = (_at(0.01, 0.0, -0.02), hull_points(trimesh.creation.box((0.2, 0.2, 0.04)).vertices))
    assert not settle_on_table(T, centre, BOX, 0.15, np.ones(5, bool), [under])[1].any()
    # Beside it, it is no support.
    beside = (_at(0.5, 0.0, 0.02), under[1])
    assert settle_on_table(T, centre, BOX, 0.15, np.ones(5, bool), [beside])[1].all()


def _turned(rotvec_deg: np.ndarray, R: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix() @ R


def _yaw_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))


@settings(max_examples=50, deadline=None)
@given(
    heading=st.floats(-180.0, 180.0),
    off_deg=st.floats(0.2, 4.0),
    cam=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.8, -0.3), st.floats(0.3, 0.8)),
)
@example(heading=0.0, off_deg=1.0, cam=(-0.59375, -0.796875, 0.30078125))  # a ray 14 deg from level
def test_a_rest_pose_off_across_its_ray_is_levelled_with_its_true_heading(
    heading: float, off_deg: float, cam: tuple[float, float, float]
) -> None:
    centre = np.array(cam)
    T = _at(0.02, -0.03, 0.05, F=1)
    true_R = Rotation.from_euler("z", heading, degrees=True).as_matrix()
    ray = T[0, :3, 3] - centre
    ray /= np.linalg.norm(ray)
    across = np.cross(ray, [1.0, 0.0, 0.0])  # an axis across the camera's ray
    across /= np.linalg.norm(across)
    T[0, :3, :3] = _turned(off_deg * across, true_R)  # what a monocular pose gets wrong
    out, tilt = level_at_rest(T, np.eye(3), np.ones(1, bool), centre)
    kept, _ = level_at_rest(T, np.eye(3), np.ones(1, bool))
    assert abs(out[0, 2, 2] - 1.0) < 1e-12  # up is up again
    if -ray[2] >= MIN_DESCENT:
        # First order in the error: a small residue of its square is left.
        assert abs(_yaw_deg(out[0, :3, :3] @ true_R.T)) < 0.02 * off_deg**2 + 1e-6
    else:  # a ray near level says little of the heading: it stays as tracked
        np.testing.assert_allclose(out, kept, atol=1e-12)
    np.testing.assert_allclose(out[0, :3, 3], T[0, :3, 3])  # turned about its origin
    assert 0.0 < tilt[0] <= off_deg + 1e-9
    # Without the camera its heading is the tracked one: the swing off it is all that goes.
    twist = Rotation.from_matrix(kept[0, :3, :3] @ T[0, :3, :3].T).as_rotvec()
    assert abs(twist[2]) < 1e-12


def test_levelling_leaves_a_turned_over_part_held_frames_and_the_scan_tilt() -> None:
    scan_R = Rotation.from_euler("x", 30.0, degrees=True).as_matrix()  # it stood tilted in the scan
    T = _at(0.0, 0.0, 0.05, F=3)
    T[0, :3, :3] = _turned(np.array([2.0, -1.0, 0.0]), scan_R)  # at rest, 2.2 deg off its stance
    T[1, :3, :3] = _turned(np.array([LEVEL_MAX_DEG + 20.0, 0.0, 0.0]), scan_R)  # turned over
    T[2, :3, :3] = _turned(np.array([2.0, 0.0, 0.0]), scan_R)  # held in the hand
    out, tilt = level_at_rest(T, scan_R, np.array([True, True, False]))
    up = scan_R.T @ [0.0, 0.0, 1.0]  # the part's up, part frame
    np.testing.assert_allclose(out[0, :3, :3] @ up, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(out[1:], T[1:])
    assert tilt[0] > 2.0 and not tilt[1:].any()


def test_the_toy_at_rest_stands_on_the_table(staged_toy: Path) -> None:
    ws = Workspace.open(staged_toy)
    scene = load_scene(ws.assets_dir)
    tr = np.load(ws.track_dir / "track.npz")
    report = json.loads((ws.track_dir / "report.json").read_text())
    (event,) = json.loads((ws.track_dir / "events.json").read_text())["hands"]
    part = next(p for p in scene.parts if p.name == event["part"])  # the toy (its scan may split)
    assert part.mesh_path is not None
    mesh = trimesh.load(part.mesh_path, force="mesh")
    hull = hull_points(np.asarray(mesh.vertices))  # pyright: ignore[reportAttributeAccessIssue]
    k = [int(i) for i in tr["part_ids"]].index(part.id)
    T = as_matrix(tr["T_world_part"])[:, k]
    low = np.einsum("fij,hj->fhi", T[:, :3, :3], hull)[..., 2].min(axis=1) + T[:, 2, 3]
    before = np.arange(len(T)) < event["grasp_frame"]
    # On the table before the pick (a frame over another piece of a split scan is left).
    assert report["frames_settled"][part.name] > 0.5 * before.sum()
    assert np.median(np.abs(low[before])) < 1e-6
    assert 0.0 < report["settle_median_mm"][part.name] < 20.0
    # ... and upright as it stood in the scan (its frame has the scan's world axes).
    assert report["frames_levelled"][part.name] > 0.5 * before.sum()
    assert np.median(T[before, 2, 2]) > np.cos(np.radians(1e-6))
    # Standing it on the table moved its depth and tilt off the measurements' (a scan scaled
    # a little off puts it as much off in depth); the confidence does not take that as doubt.
    threshold = ws.load().track.min_confidence
    assert np.median(tr["confidence"][before, k]) >= threshold
