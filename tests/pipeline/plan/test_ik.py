"""The IK scene (minimal MuJoCo model, collision queries) and the mink tracker."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.geometry import compose, pose
from pipeline.plan import ArmTracker, IkScene, convex_pieces, get_robot
from pipeline.plan.ik import Box, Hull


def test_convex_parts_stay_hulls_and_concave_ones_become_boxes() -> None:
    cube = trimesh.creation.box((0.1, 0.1, 0.1))
    assert [type(p) for p in convex_pieces(cube)] == [Hull]
    # An L made of one closed surface: its hull would fill the notch.
    L = (
        trimesh.creation.box((0.2, 0.05, 0.2)).union(
            trimesh.creation.box(
                (0.2, 0.2, 0.05),
                transform=trimesh.transformations.translation_matrix((0, 0.075, -0.075)),
            ),
            engine="manifold",
        )
        if _has_manifold()
        else _voxel_l()
    )
    pieces = convex_pieces(L)
    assert pieces and all(isinstance(p, Box) for p in pieces)

    # The notch (high up, at +y) is free; the material is covered.
    def covered(point: np.ndarray) -> bool:
        return any(
            np.all(np.abs(point - np.asarray(b.centre)) <= np.asarray(b.half) + 1e-9)
            for b in pieces
        )  # type: ignore[union-attr]

    assert not covered(np.array([0.0, 0.12, 0.05]))
    assert covered(np.array([0.0, 0.0, 0.05])) and covered(np.array([0.0, 0.12, -0.08]))


def _has_manifold() -> bool:
    try:
        import manifold3d  # noqa: F401
    except ImportError:
        return False
    return True


def _voxel_l() -> trimesh.Trimesh:
    """An L-shaped closed surface built from a voxel grid (no boolean engine needed)."""
    grid = np.zeros((8, 10, 8), bool)
    grid[:, :2, :] = True  # upright slab
    grid[:, :, :2] = True  # foot
    vox = trimesh.voxel.VoxelGrid(
        grid,
        transform=trimesh.transformations.scale_and_translate(0.025, (-0.0875, -0.0125, -0.0875)),
    )
    mesh = vox.as_boxes()
    mesh.merge_vertices()
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    return mesh


@pytest.fixture(scope="module")
def panda_scene() -> IkScene:
    block = [Hull(np.asarray(trimesh.creation.box((0.1, 0.1, 0.2)).vertices))]
    return IkScene(get_robot("panda"), pose(xyz=(-0.5, 0.0, 0.0)), {"block": block})


def test_tracker_follows_a_smooth_path(panda_scene: IkScene) -> None:
    tracker = ArmTracker(panda_scene, 1 / 30)
    tracker.reset()
    panda_scene.set_parts(tracker.data, {"block": pose(xyz=(0.5, 0.5, 0.1))})
    start = tracker.tcp()[0]
    errs = []
    for k in range(90):
        s = k / 89
        target = compose(pose(xyz=(0.15 * np.sin(np.pi * s), 0.1 * s, -0.2 * s)), start)
        tracker.step(target[None])
        errs.append(tracker.errors(target[None])[0][0])
        assert not panda_scene.hits(tracker.data)
    assert np.median(errs) < 0.001 and max(errs) < 0.005


def test_collisions_with_table_and_parts_are_found(panda_scene: IkScene) -> None:
    tracker = ArmTracker(panda_scene, 1 / 30)
    tracker.reset()
    home = tracker.tcp()[0]
    panda_scene.set_parts(tracker.data, {"block": pose(xyz=(home[4], home[5], 0.1))})
    below = home.copy()
    below[6] = 0.15  # the TCP would be inside the block (top at 0.2)
    assert tracker.solve(below[None])
    assert any(h.other == "block" for h in panda_scene.hits(tracker.data))
    panda_scene.set_parts(tracker.data, {"block": pose(xyz=(2.0, 2.0, 0.1))})
    under = home.copy()
    under[6] = -0.03
    tracker.solve(under[None])
    assert any(h.other == "table" for h in panda_scene.hits(tracker.data))


def test_aloha_arms_hit_each_other() -> None:
    robot = get_robot("aloha")
    scene = IkScene(robot, pose(), {})
    tracker = ArmTracker(scene, 1 / 30)
    tracker.reset()
    tcp = tracker.tcp()
    meet = tcp.copy()
    meet[:, 4:] = [0.0, -0.02, 0.25]  # both TCPs at one point
    tracker.solve(meet)
    assert any(h.other.startswith("arm") for h in scene.hits(tracker.data))
