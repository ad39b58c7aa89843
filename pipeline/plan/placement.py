"""Sample where the objects start, in the table frame, deterministically from a seed.

Each root object (a part without a parent; its child parts move with it) gets an
offset ``(dx, dy)`` and a yaw about its own vertical axis from its
``task.plan.placements`` ranges (defaults otherwise), plus optional Gaussian yaw
jitter. An object with a goal (where the demo carried it) is pushed away from
that goal, the paper's heuristic: the offset's component along the
goal-to-start direction is made positive with probability ``(1 + goal_bias) / 2``
and its lateral spread shrunk by ``1 - goal_bias / 2``, so new starts rarely sit
behind the goal. A scene is accepted only when every pair of objects keeps
``min_clearance_m`` (or the demo's own gap, when that was smaller) between their
surfaces.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..geometry import compose, invert, pose, transform_points
from ..task.sections.plan import Placement

FloatArray = npt.NDArray[np.float64]
MAX_TRIES = 100


@dataclass(frozen=True, eq=False)
class PlacedObject:
    """An object to place.

    Attributes:
        id: Its root part id.
        name: Its name (the key of ``task.plan.placements``).
        T_world_start: ``(7,)`` the root part's pose at the start of the demo.
        points: ``(N, 3)`` surface samples of all its parts, in the root part frame.
        settings: Its placement ranges.
        goal: ``(3,)`` where the demo took it (world), or None when it is not carried.
        goal_anchor: The object id the goal moves with (None: the goal is fixed on the table).
    """

    id: str
    name: str
    T_world_start: FloatArray
    points: FloatArray
    settings: Placement
    goal: FloatArray | None = None
    goal_anchor: str | None = None


@dataclass(frozen=True)
class ObjectPlacement:
    """One sampled start: offset (m), yaw (deg) and the resulting root pose ``T_world_object``."""

    id: str
    name: str
    dx: float
    dy: float
    yaw_deg: float
    T_world_object: tuple[float, ...]


@dataclass(frozen=True)
class ScenePlacement:
    """The sampled starts of every object of one episode."""

    objects: tuple[ObjectPlacement, ...]
    tries: int = 1

    def pose(self, object_id: str) -> FloatArray:
        """``(7,)`` new start pose of an object's root part."""
        return np.asarray(next(o for o in self.objects if o.id == object_id).T_world_object)

    def to_json(self) -> str:
        """JSON text stored in the episode file (``placement_json``)."""
        return json.dumps(
            {
                "objects": [
                    {
                        "id": o.id,
                        "name": o.name,
                        "dx": o.dx,
                        "dy": o.dy,
                        "yaw_deg": o.yaw_deg,
                        "T_world_object": list(o.T_world_object),
                    }
                    for o in self.objects
                ],
                "tries": self.tries,
            },
            allow_nan=False,
        )


def place(T_world_start: npt.ArrayLike, dx: float, dy: float, yaw_deg: float) -> FloatArray:
    """Move a pose by ``(dx, dy)`` on the table and turn it by ``yaw_deg`` about its own vertical axis."""
    T = np.asarray(T_world_start, np.float64)
    R = Rotation.from_rotvec([0.0, 0.0, np.radians(yaw_deg)]) * Rotation.from_quat(
        T[:4], scalar_first=True
    )
    return pose(R.as_quat(scalar_first=True), T[4:] + np.array([dx, dy, 0.0]))


def sample_offset(
    rng: np.random.Generator,
    settings: Placement,
    away: npt.ArrayLike | None = None,
) -> tuple[float, float, float]:
    """One ``(dx, dy, yaw_deg)`` from the ranges, pushed along ``away`` (a unit xy direction) if given."""
    lo = np.array([settings.x.min, settings.y.min])
    hi = np.array([settings.x.max, settings.y.max])
    offset = rng.uniform(lo, hi)
    if away is not None:
        push = rng.uniform() < 0.5 * (1.0 + settings.goal_bias)
        d = np.asarray(away, np.float64)
        side = np.array([-d[1], d[0]])
        along, lateral = float(offset @ d), float(offset @ side)
        along = abs(along) if push else -abs(along)
        lateral *= 1.0 - 0.5 * settings.goal_bias
        offset = np.clip(along * d + lateral * side, lo, hi)
    yaw = rng.uniform(settings.yaw_deg.min, settings.yaw_deg.max)
    noise = rng.normal(0.0, settings.yaw_noise_deg) if settings.yaw_noise_deg > 0 else 0.0
    return float(offset[0]), float(offset[1]), float(yaw + noise)


def _gap(a: FloatArray, b: FloatArray) -> float:
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    d, _ = cKDTree(a).query(b, k=1)
    return float(np.min(d))


def _order(objects: Sequence[PlacedObject]) -> list[PlacedObject]:
    """Anchors before the objects whose goals move with them."""
    done: list[PlacedObject] = []
    pending = list(objects)
    while pending:
        ready = [
            o for o in pending if o.goal_anchor is None or o.goal_anchor in {d.id for d in done}
        ]
        if not ready:  # a cycle of anchors: place the rest in the given order
            ready = pending[:1]
        done.append(ready[0])
        pending.remove(ready[0])
    return done


def sample_scene(
    rng: np.random.Generator,
    objects: Sequence[PlacedObject],
    *,
    min_clearance: float,
    max_tries: int = MAX_TRIES,
) -> ScenePlacement | None:
    """Sample every object's start; None when no try keeps the objects apart.

    Args:
        rng: The episode's random generator (the only source of randomness).
        objects: The objects to place.
        min_clearance: Minimum surface gap (m) between two objects.
        max_tries: Whole-scene resamples before giving up.
    """
    ordered = _order(objects)
    demo_world = {o.id: transform_points(o.T_world_start, o.points) for o in ordered}
    need = {}
    for i, a in enumerate(ordered):
        for b in ordered[i + 1 :]:
            demo_gap = _gap(demo_world[a.id], demo_world[b.id])
            need[a.id, b.id] = min(min_clearance, max(0.0, demo_gap - 1e-3))
    for attempt in range(1, max_tries + 1):
        new: dict[str, FloatArray] = {}
        placed: list[ObjectPlacement] = []
        for o in ordered:
            away = None
            if o.goal is not None:
                goal = np.asarray(o.goal, np.float64)
                if o.goal_anchor is not None and o.goal_anchor in new:
                    anchor = next(a for a in ordered if a.id == o.goal_anchor)
                    move = compose(new[o.goal_anchor], invert(anchor.T_world_start))
                    goal = transform_points(move, goal[None])[0]
                d = o.T_world_start[4:6] - goal[:2]
                if np.linalg.norm(d) > 0.01:
                    away = d / np.linalg.norm(d)
            dx, dy, yaw = sample_offset(rng, o.settings, away)
            T = place(o.T_world_start, dx, dy, yaw)
            new[o.id] = T
            placed.append(ObjectPlacement(o.id, o.name, dx, dy, yaw, tuple(float(v) for v in T)))
        world = {o.id: transform_points(new[o.id], o.points) for o in ordered}
        if all(_gap(world[a], world[b]) >= gap for (a, b), gap in need.items()):
            by_id = {p.id: p for p in placed}
            return ScenePlacement(tuple(by_id[o.id] for o in objects), tries=attempt)
    return None
