"""Antipodal grasp sampling on meshes, with the robot's real gripper geometry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.geometry import pose
from pipeline.plan import antipodal_pairs, get_robot, gripper_geometry, sample_grasps, tcp_pose
from pipeline.plan.grasps import (
    JAW_CLEARANCE_M,
    OPENING_STEP_M,
    SPREAD_DEG,
    Grasp,
    Surroundings,
    aligned_frames,
    gripper_hits,
    pregrasp_width,
    spread_approaches,
)

from .gt_inputs import outer_surface


def _points(sampled: object) -> np.ndarray:
    return np.asarray(sampled, dtype=np.float64)


@pytest.fixture(scope="module")
def panda_gripper():
    robot = get_robot("panda")
    return gripper_geometry(robot, robot.arms[0])


def test_antipodal_pairs_on_a_box_span_its_sides() -> None:
    box = trimesh.creation.box((0.03, 0.05, 0.2))
    contacts, normals = antipodal_pairs(box, np.random.default_rng(0), samples=400, max_width=0.06)
    assert len(contacts) > 50
    width = np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=1)
    # Only the 3 cm and 5 cm sides fit in 6 cm; both normals lie in the friction cone.
    assert np.all((np.abs(width - 0.03) < 1e-6) | (np.abs(width - 0.05) < 1e-6))
    u = (contacts[:, 1] - contacts[:, 0]) / width[:, None]
    cone = np.cos(np.arctan(0.5))
    assert np.all(np.sum(-normals[:, 0] * u, axis=1) >= cone - 1e-9)
    assert np.all(np.sum(normals[:, 1] * u, axis=1) >= cone - 1e-9)


def _grasp_along(approach: tuple[float, float, float], score: float) -> Grasp:
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    q = Rotation.from_matrix(R).as_quat(scalar_first=True)
    return Grasp("p", (*q, 0.0, 0.0, 0.0), 0.03, score)


def test_spread_alternates_the_best_remaining_and_the_best_of_another_direction() -> None:
    down = [_grasp_along((0.05 * i, 0.0, -1.0), 0.1 + 0.01 * i) for i in range(5)]
    side = _grasp_along((1.0, 0.0, 0.0), 0.5)
    tilted = _grasp_along((1.0, 0.0, -1.0), 0.4)
    ranked = [*down, tilted, side]
    got = spread_approaches(ranked, 5)
    assert got == [down[0], tilted, down[1], side, down[2]]  # tilted and side 45 deg apart
    assert spread_approaches(ranked, 0) == []
    assert spread_approaches(ranked, 10) == [down[0], tilted, down[1], side, *down[2:]]


def test_a_grasp_hitting_the_object_the_part_is_set_down_on_is_ruled_out(panda_gripper) -> None:
    box = trimesh.creation.box((0.03, 0.05, 0.10))
    T_world = pose(xyz=(0.0, 0.0, 0.05))
    shelf = _points(trimesh.creation.box((0.3, 0.3, 0.01)).sample(3000, seed=2)) + np.array(
        [0, 0, 0.16]
    )
    common = {"k": 8, "preferred_approach": [0, 0, -1]}
    demoted = sample_grasps(
        "box", box, panda_gripper, np.random.default_rng(0),
        around=[Surroundings(T_world, shelf)], **common,
    )  # fmt: skip
    ruled_out = sample_grasps(
        "box", box, panda_gripper, np.random.default_rng(0),
        around=[Surroundings(T_world, shelf, set_down=True)], **common,
    )  # fmt: skip
    # A shelf 6 cm above the box: top-down grasps put the hand into it.
    assert len(ruled_out) < len(demoted)
    for g in ruled_out:
        approach = Rotation.from_quat(g.T_part_grasp[:4], scalar_first=True).apply([0, 0, 1])
        assert approach[2] > -0.9


def test_too_wide_parts_have_no_pairs() -> None:
    ball = trimesh.creation.icosphere(radius=0.06)
    contacts, _ = antipodal_pairs(ball, np.random.default_rng(0), samples=300, max_width=0.076)
    assert len(contacts) == 0


def test_grasps_are_collision_free_and_ranked_by_the_fingertips(panda_gripper) -> None:
    box = trimesh.creation.box((0.03, 0.05, 0.10))
    tips = np.array([[-0.015, 0.0, 0.03], [0.015, 0.0, 0.03]])  # pinching the 3 cm sides, high up
    T_world = pose(xyz=(0.0, 0.0, 0.05))
    grasps = sample_grasps(
        "box",
        box,
        panda_gripper,
        np.random.default_rng(0),
        k=8,
        tips=tips,
        preferred_approach=[0, 0, -1],
        around=[Surroundings(T_world)],
    )
    assert len(grasps) == 8
    assert grasps[0].score == min(g.score for g in grasps)
    z = [Rotation.from_quat(g.T_part_grasp[:4], scalar_first=True).apply([0, 0, 1]) for g in grasps]
    assert (
        np.degrees(np.arccos(np.clip(z[0] @ z[1], -1, 1))) >= SPREAD_DEG
    )  # the 2nd: another way in
    best = grasps[0]
    R = Rotation.from_quat(best.T_part_grasp[:4], scalar_first=True).as_matrix()
    assert abs(abs(R[0, 1]) - 1.0) < 0.05  # closing axis (y) along the box's x: the 3 cm pinch
    assert best.width == pytest.approx(0.03, abs=1e-6)
    assert np.linalg.norm(np.asarray(best.T_part_grasp[4:]) - tips.mean(axis=0)) < 0.02
    pts = _points(box.sample(2000, seed=1))
    for g in grasps:
        assert g.width <= panda_gripper.width_open
        assert (
            gripper_hits(
                panda_gripper, tcp_pose(g.T_part_grasp, g.width, 0.0), pts, [Surroundings(T_world)]
            )
            is None
        )


def test_the_table_and_other_objects_reject_grasps(panda_gripper) -> None:
    flat = trimesh.creation.box((0.03, 0.2, 0.02))
    on_table = pose(xyz=(0.0, 0.0, 0.01))
    side = pose(
        Rotation.from_euler("x", 90, degrees=True).as_quat(scalar_first=True), (0.0, 0.1, 0.0)
    )
    pts = _points(flat.sample(1000, seed=0))
    # A horizontal approach at 1 cm height puts the hand into the table.
    assert gripper_hits(panda_gripper, side, pts, [Surroundings(on_table)]) == "table"
    down_across_x = np.array(
        [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    )  # columns x, y, z
    top = pose(Rotation.from_matrix(down_across_x).as_quat(scalar_first=True), (0.0, 0.0, 0.005))
    assert gripper_hits(panda_gripper, top, pts, [Surroundings(on_table)]) is None
    wall = _points(trimesh.creation.box((0.01, 0.2, 0.05)).sample(4000, seed=0)) + np.array(
        [0.045, 0.0, 0.025]
    )
    assert gripper_hits(panda_gripper, top, pts, [Surroundings(on_table, wall)]) == "object"
    # While the part is held (jaws closed on it) only the fixed geoms count.
    assert (
        gripper_hits(panda_gripper, top, pts, [Surroundings(on_table, wall, open_jaws=False)])
        is None
    )


def test_flipped_grasp_swaps_the_jaws() -> None:
    from pipeline.plan import Grasp

    g = Grasp("p", tuple(pose(xyz=(0.01, 0.02, 0.03))), 0.02)
    f = g.flipped()
    R = Rotation.from_quat(f.T_part_grasp[:4], scalar_first=True).as_matrix()
    np.testing.assert_allclose(R[:, 1], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(f.T_part_grasp[4:], g.T_part_grasp[4:])


def test_one_sided_jaw_moves_the_tcp() -> None:
    T = tcp_pose(pose(xyz=(0.0, 0.0, 0.0)), 0.04, 0.5)
    np.testing.assert_allclose(T[4:], [0.0, -0.02, 0.0], atol=1e-12)


def test_aligned_frames_approach_as_near_the_wanted_direction_as_each_closing_axis_allows() -> None:
    rng = np.random.default_rng(3)
    c1 = rng.normal(size=(200, 3)) * 0.02
    axis = rng.normal(size=(200, 3))
    axis[:50, 2] = 0.0  # horizontal closing axes: straight down is exact
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    contacts = np.stack([c1, c1 + 0.03 * axis], axis=1)
    frames, pair = aligned_frames(contacts, [0.0, 0.0, -2.0], 15.0)
    R = Rotation.from_quat(frames[:, :4], scalar_first=True).as_matrix()
    y, z = R[:, :, 1], R[:, :, 2]
    np.testing.assert_allclose(np.abs(np.sum(y * axis[pair], axis=1)), 1.0, atol=1e-9)
    assert np.all(np.degrees(np.arccos(np.clip(-z[:, 2], -1, 1))) <= 15.0 + 1e-9)
    assert set(range(50)) <= set(pair.tolist())
    np.testing.assert_allclose(z[pair < 50], np.tile([0.0, 0.0, -1.0], (50, 1)), atol=1e-9)
    steep = np.abs(axis[:, 2]) > np.sin(np.radians(15.0)) + 1e-6  # down is > 15 deg off
    assert not set(np.flatnonzero(steep).tolist()) & set(pair.tolist())


@given(st.floats(0.0, 0.08), st.floats(0.03, 0.2))
def test_pregrasp_width_leaves_the_clearance_within_the_stroke(width: float, stroke: float) -> None:
    w = pregrasp_width(width, stroke)
    assert w <= stroke
    assert w == stroke or w >= width + 2 * JAW_CLEARANCE_M - 1e-9
    assert w == stroke or w < width + 2 * JAW_CLEARANCE_M + OPENING_STEP_M
    assert pregrasp_width(width + 0.001, stroke) >= w  # wider parts, wider openings


def test_the_jaws_are_posed_at_the_pregrasp_opening(panda_gripper) -> None:
    """The fingers' pads stand half the opening either side of the TCP (Panda: both jaws move)."""
    robot = get_robot("panda")
    half = gripper_geometry(robot, robot.arms[0], 0.035)
    assert half.opening == pytest.approx(0.035) and panda_gripper.opening == pytest.approx(0.08)
    for geo in (half, panda_gripper):
        jaw = np.concatenate([p for p, j in zip(geo.points, geo.jaws, strict=True) if j])
        assert np.min(np.abs(jaw[:, 1])) == pytest.approx(geo.opening / 2, abs=1e-3)
        fixed = [p for p, j in zip(geo.points, geo.jaws, strict=True) if not j]
        assert len(fixed) == 2  # link 7 and the hand do not move with the jaws
    np.testing.assert_allclose(
        panda_gripper.for_grasp(0.015).points[-1], half.points[-1]
    )  # 15 mm + 2 x 10 mm


def test_a_set_down_hit_rules_a_grasp_out_after_an_earlier_object_hit(panda_gripper) -> None:
    flat = trimesh.creation.box((0.03, 0.2, 0.02))
    pts = _points(flat.sample(1000, seed=0))
    down_across_x = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    top = pose(Rotation.from_matrix(down_across_x).as_quat(scalar_first=True), (0.0, 0.0, 0.005))
    on_table = pose(xyz=(0.0, 0.0, 0.01))
    wall = _points(trimesh.creation.box((0.01, 0.2, 0.05)).sample(4000, seed=0)) + np.array(
        [0.045, 0.0, 0.025]
    )  # the open jaws hit it
    shelf = _points(trimesh.creation.box((0.3, 0.3, 0.01)).sample(3000, seed=2)) + np.array(
        [0.0, 0.0, 0.09]
    )  # the hand hits it
    on_the_way = Surroundings(on_table, wall)
    release = Surroundings(on_table, shelf, set_down=True)
    assert gripper_hits(panda_gripper, top, pts, [on_the_way]) == "object"
    assert gripper_hits(panda_gripper, top, pts, [on_the_way, release]) == "set_down"
    assert gripper_hits(panda_gripper, top, pts, [release, on_the_way]) == "set_down"


def _mug() -> trimesh.Trimesh:
    """An 80 mm solid mug (as wide as the Panda's stroke) with a 16 mm handle tube at +y."""
    body = trimesh.creation.cylinder(radius=0.04, height=0.095)
    handle = trimesh.creation.torus(
        major_radius=0.027, minor_radius=0.008, major_sections=24, minor_sections=10
    )
    handle.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], [1, 0, 0]))
    handle.apply_translation([0.0, 0.047, 0.0025])
    both = trimesh.util.concatenate([body, handle])
    assert isinstance(both, trimesh.Trimesh)
    return outer_surface(both)


def test_a_finger_fits_into_a_handle_only_with_the_jaws_opened_for_it(panda_gripper) -> None:
    """Pinching the handle's tube across its loop puts one finger between the tube and the
    body (26 mm): fully open jaws (80 mm) put that finger into the body, jaws opened 20 mm
    wider than the tube do not."""
    mug = _mug()
    around = [Surroundings(pose(xyz=(0.0, 0.0, 0.0475)))]  # standing on the table
    common = {"k": 24, "around": around, "samples": 3000}
    full_open = dataclasses.replace(panda_gripper, source=None)  # jaws kept at the full stroke

    def across_the_loop(grasps: list[Grasp]) -> list[Grasp]:
        # The loop lies in the mug's y-z plane: closing along y pinches the tube's inner and outer side.
        return [
            g
            for g in grasps
            if abs(Rotation.from_quat(g.T_part_grasp[:4], scalar_first=True).apply([0, 1, 0])[1])
            > 0.9
        ]

    opened = sample_grasps("mug", mug, panda_gripper, np.random.default_rng(0), **common)
    assert all(g.width < 0.02 for g in opened)  # the handle's tube: the body is too wide
    assert across_the_loop(opened)
    assert not across_the_loop(
        sample_grasps("mug", mug, full_open, np.random.default_rng(0), **common)
    )
    pts = _points(mug.sample(4000, seed=3))
    for g in across_the_loop(opened):
        T = tcp_pose(g.T_part_grasp, g.width, 0.0)
        assert gripper_hits(panda_gripper.for_grasp(g.width), T, pts, around) is None
        assert gripper_hits(panda_gripper, T, pts) == "part"
