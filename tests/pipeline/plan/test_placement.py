"""Placement sampling: ranges, determinism, the goal-bias heuristic, clearance."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from pipeline.geometry import pose, rotation_angle_deg
from pipeline.plan import PlacedObject, place, sample_offset, sample_scene
from pipeline.task.sections import Range
from pipeline.task.sections.plan import Placement


def _block(
    name: str, xyz: tuple[float, float, float], settings: Placement, **kw: object
) -> PlacedObject:
    pts = np.asarray(trimesh.creation.box((0.05, 0.05, 0.05)).sample(300, seed=0))
    return PlacedObject(name, name, pose(xyz=xyz), pts, settings, **kw)  # type: ignore[arg-type]


def test_offsets_stay_inside_the_ranges_and_follow_the_seed() -> None:
    s = Placement(
        x=Range(min=-0.02, max=0.05), y=Range(min=0.0, max=0.01), yaw_deg=Range(min=-5, max=20)
    )
    a = [sample_offset(np.random.default_rng(3), s) for _ in range(1)]
    b = [sample_offset(np.random.default_rng(3), s) for _ in range(1)]
    assert a == b
    rng = np.random.default_rng(0)
    for _ in range(300):
        dx, dy, yaw = sample_offset(rng, s, away=np.array([0.6, 0.8]))
        assert -0.02 <= dx <= 0.05 and 0.0 <= dy <= 0.01 and -5 <= yaw <= 20


def test_goal_bias_pushes_starts_away_from_the_goal() -> None:
    s = Placement(goal_bias=1.0)
    rng = np.random.default_rng(1)
    away = np.array([1.0, 0.0])
    along = np.array([sample_offset(rng, s, away)[0] for _ in range(400)])
    assert np.all(along >= 0.0)
    uniform = np.array([sample_offset(rng, Placement(goal_bias=0.0), away)[0] for _ in range(400)])
    assert (uniform < 0).mean() > 0.3  # no bias: both sides
    assert along.mean() > uniform.mean() + 0.015


def test_yaw_turns_about_the_objects_own_axis() -> None:
    T = pose(xyz=(0.3, -0.2, 0.04))
    out = place(T, 0.01, 0.02, 90.0)
    np.testing.assert_allclose(out[4:], [0.31, -0.18, 0.04])
    assert abs(rotation_angle_deg(out[:4], T[:4]) - 90.0) < 1e-9


def test_scenes_keep_the_clearance_and_are_deterministic() -> None:
    wide = Placement(x=Range(min=-0.1, max=0.1), y=Range(min=-0.1, max=0.1))
    objs = [_block("a", (0.0, 0.0, 0.025), wide), _block("b", (0.08, 0.0, 0.025), wide)]
    for seed in range(30):
        scene = sample_scene(np.random.default_rng(seed), objs, min_clearance=0.02)
        assert scene is not None
        again = sample_scene(np.random.default_rng(seed), objs, min_clearance=0.02)
        assert again is not None and scene.to_json() == again.to_json()
        pa, pb = scene.pose("a")[4:], scene.pose("b")[4:]
        # Two 5 cm cubes turned by at most 15 degrees: centres at least a side + clearance apart.
        assert np.max(np.abs(pa[:2] - pb[:2])) >= 0.05 + 0.02 - 0.015
        doc = json.loads(scene.to_json())
        assert {o["name"] for o in doc["objects"]} == {"a", "b"}


def test_impossible_clearance_gives_none() -> None:
    fixed = Placement(x=Range(min=0, max=0), y=Range(min=0, max=0), yaw_deg=Range(min=0, max=0))
    demo_gap_2cm = [_block("a", (0.0, 0.0, 0.025), fixed), _block("b", (0.07, 0.0, 0.025), fixed)]
    # The demo itself had only 2 cm between them: that much is always allowed.
    assert (
        sample_scene(np.random.default_rng(0), demo_gap_2cm, min_clearance=0.05, max_tries=5)
        is not None
    )
    onto_b = Placement(
        x=Range(min=0.15, max=0.15), y=Range(min=0, max=0), yaw_deg=Range(min=0, max=0)
    )
    touching = [_block("a", (0.0, 0.0, 0.025), onto_b), _block("b", (0.2, 0.0, 0.025), fixed)]
    assert sample_scene(np.random.default_rng(0), touching, min_clearance=0.02, max_tries=5) is None


def test_goals_move_with_their_anchor() -> None:
    """The carried object's goal sits on its anchor: moving the anchor past the mug flips the push."""
    s = Placement(goal_bias=1.0, x=Range(min=-0.05, max=0.05), y=Range(min=-0.05, max=0.05))
    to_x = Placement(x=Range(min=0.4, max=0.4), y=Range(min=0, max=0), yaw_deg=Range(min=0, max=0))
    anchor = _block("maker", (0.0, 0.0, 0.025), to_x)
    mug = _block("mug", (0.3, 0.0, 0.025), s, goal=np.array([0.0, 0.0, 0.1]), goal_anchor="maker")
    # The goal is now at x = 0.4, beyond the mug (x = 0.3): starts are pushed towards -x.
    for k in range(40):
        scene = sample_scene(np.random.default_rng(k), [mug, anchor], min_clearance=0.0)
        assert scene is not None
        assert scene.pose("maker")[4] == 0.4
        assert scene.pose("mug")[4] <= 0.3 + 1e-12
