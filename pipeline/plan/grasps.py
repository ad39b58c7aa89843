"""Antipodal parallel-jaw grasps on a part's coarse grasp mesh (after Dex-Net's analytic sampler).

1. Sample surface points; from each, cast a ray along the inward normal
   (trimesh) to the opposite side. The pair is antipodal when both normals lie
   inside the friction cone around the line joining them and the gap fits the
   gripper's stroke.
2. Each pair gives a closing axis; approach directions are spread around it.
   The grasp frame follows docs/frames.md: origin between the contacts, y along
   the closing axis, z along the approach.
3. Candidates are ranked by the distance from their contacts to the demo's
   thumb and index tips (plus a small preference for a given approach
   direction), then checked in that order against the gripper's real collision
   geometry (convex hulls of the robot model's geoms with the jaws open): any
   part surface point inside the gripper, or any gripper point below the table,
   rejects it, and so does one that hits the object the part is set down on at
   the release (whatever else it hits first along the way); one that would hit
   another object along the demo's path is only kept as a fallback, after every
   clear one. Near-duplicates are suppressed so the top K differ.
   The jaws are checked as they stand when the hand comes in: opened to the
   grasp width plus :data:`JAW_CLEARANCE_M` a side (:func:`pregrasp_width`), not
   to the full stroke, as a parallel-jaw gripper is commanded before a grasp. A
   fully open Panda hand (80 mm) puts a finger into the body of a mug as wide as
   its stroke whenever it pinches the handle; opened 20 mm wider than the
   handle it fits.
4. The K kept are spread over approach directions: alternately the best-ranked
   remaining one and the best-ranked one whose approach is at least
   :data:`SPREAD_DEG` from every one kept so far, so a scene where every top-down
   grasp fails (a mug set under a spout) still offers side grasps to the
   planner's retries, while near-best ones stay among the first tried.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh
from mink import get_subtree_geom_ids
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from ..geometry import as_matrix, from_matrix, rotation_angle_deg
from .robots import ArmSpec, RobotSpec, kinematic_model

FloatArray = npt.NDArray[np.float64]
FRICTION = 0.5  # friction coefficient of the cone test
MIN_WIDTH_M = 0.004
APPROACH_WEIGHT_M = 0.1  # metres of fingertip distance one unit of approach misalignment is worth
ROLLS = 12  # approach directions tried around each closing axis
HULL_VERTICES = 48  # per gripper geom; a hull of a subset lies inside the true one
SPREAD_DEG = 40.0  # approach directions the kept grasps are spread over
POOL = 3  # collision-free candidates collected per grasp kept, to spread them from
# Free space a side between each jaw and the part as the hand comes in and leaves: twice the
# 5 mm the TCP may miss its target by while it touches the part.
JAW_CLEARANCE_M = 0.01
OPENING_STEP_M = 0.001  # pre-grasp openings are rounded up to this (one gripper geometry per step)


def pregrasp_width(width: float, width_open: float) -> float:
    """Jaw opening (m) for approaching and releasing a grasp of ``width``: the width plus
    :data:`JAW_CLEARANCE_M` a side, rounded up to :data:`OPENING_STEP_M`, at most the stroke."""
    steps = np.ceil((width + 2 * JAW_CLEARANCE_M) / OPENING_STEP_M - 1e-6)
    return float(min(width_open, steps * OPENING_STEP_M))


@dataclass(frozen=True, eq=False)
class GripperGeometry:
    """A gripper's collision geometry with the jaws open, in its TCP frame.

    Attributes:
        points: Per collision geom, ``(V, 3)`` hull vertices.
        planes: Per collision geom, ``(H, 4)`` hull faces ``n . p + d <= 0`` inside.
        width_open: Jaw opening (m) of the full stroke; wider parts cannot be grasped.
        jaw_offset: ``ArmSpec.jaw_offset`` (0 for grippers whose jaws close symmetrically).
        jaws: Per geom, whether the gripper joints move it (a jaw or finger).
        opening: Jaw opening (m) the geoms stand at (0: unknown, taken as ``width_open``).
        source: The robot and arm it was built from (:func:`gripper_geometry`), which
            :meth:`for_grasp` re-poses the jaws of; None for a hand-made geometry.
    """

    points: tuple[FloatArray, ...]
    planes: tuple[FloatArray, ...]
    width_open: float
    jaw_offset: float = 0.0
    jaws: tuple[bool, ...] = ()
    opening: float = 0.0
    source: tuple[RobotSpec, ArmSpec] | None = None

    def __post_init__(self) -> None:
        lo = [p.min(axis=0) for p in self.points]
        hi = [p.max(axis=0) for p in self.points]
        object.__setattr__(
            self, "_boxes", (np.array(lo).reshape(-1, 3), np.array(hi).reshape(-1, 3))
        )

    def for_grasp(self, width: float) -> GripperGeometry:
        """The same gripper with the jaws at :func:`pregrasp_width` for a grasp of ``width``
        (itself when it has no ``source`` to re-pose the jaws from)."""
        if self.source is None:
            return self
        return gripper_geometry(*self.source, pregrasp_width(width, self.width_open))

    @property
    def all_points(self) -> FloatArray:
        return np.concatenate(self.points, axis=0)

    @functools.cached_property
    def surface(self) -> FloatArray:
        """``(N, 3)`` points on the geoms' hull surfaces (for gripper-gripper tests)."""
        out = []
        for pts in self.points:
            hull = trimesh.convex.convex_hull(pts)
            out.append(np.asarray(trimesh.sample.sample_surface(hull, 80, seed=0)[0], np.float64))
        return np.concatenate([*out, self.all_points])

    def contains(
        self, p: FloatArray, margin: float = 0.001, *, jaws: bool = True
    ) -> npt.NDArray[np.bool_]:
        """Which ``(N, 3)`` TCP-frame points lie deeper than ``margin`` inside any geom (``jaws=False``: the fixed ones)."""
        inside = np.zeros(len(p), bool)
        lo, hi = self._boxes  # type: ignore[attr-defined]
        # One pass against the box around every geom first: most points are far from the hand.
        candidates = np.flatnonzero(
            np.all((p > lo.min(axis=0) + margin) & (p < hi.max(axis=0) - margin), axis=1)
        )
        if len(candidates) == 0:
            return inside
        sub = p[candidates]
        moving = self.jaws or (False,) * len(self.planes)
        for planes, a, b, jaw in zip(self.planes, lo, hi, moving, strict=True):
            if jaw and not jaws:
                continue
            near = np.flatnonzero(np.all((sub > a + margin) & (sub < b - margin), axis=1))
            if len(near):
                q = sub[near]
                hit = near[np.all(q @ planes[:, :3].T + planes[:, 3] < -margin, axis=1)]
                inside[candidates[hit]] = True
        return inside


@dataclass(frozen=True)
class Grasp:
    """One grasp of one part.

    Attributes:
        part: Part id.
        T_part_grasp: ``(7,)`` grasp (= TCP when grasping) pose in the part frame.
        width: Gap between the two contacts (m).
        score: Ranking cost (m): distance to the demo fingertips plus the approach term.
        pinned: The user chose it (``task.plan.grasps``).
    """

    part: str
    T_part_grasp: tuple[float, ...]
    width: float
    score: float = 0.0
    pinned: bool = False

    def flipped(self) -> Grasp:
        """The same grasp with the jaws swapped (turned 180 deg about the approach axis)."""
        flip = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        T = from_matrix(as_matrix(self.T_part_grasp) @ as_matrix(flip))
        return Grasp(self.part, tuple(float(v) for v in T), self.width, self.score, self.pinned)


def tcp_pose(T_part_grasp: npt.ArrayLike, width: float, jaw_offset: float) -> FloatArray:
    """``T_part_tcp``: where the robot's TCP goes for a grasp (its origin shifted for one-sided jaws)."""
    shift = np.array([1.0, 0.0, 0.0, 0.0, 0.0, -jaw_offset * width, 0.0])
    return (
        from_matrix(as_matrix(T_part_grasp) @ as_matrix(shift))
        if jaw_offset
        else np.asarray(T_part_grasp, np.float64)
    )


def _geom_points(model: mujoco.MjModel, g: int) -> FloatArray:
    """Vertices (geom frame) spanning the convex shape of one geom."""
    t, size = int(model.geom_type[g]), model.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        a, n = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        return np.asarray(model.mesh_vert[a : a + n], dtype=np.float64)
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
        return np.asarray(signs * size, dtype=np.float64)
    sphere = np.asarray(trimesh.creation.icosphere(subdivisions=1).vertices, np.float64)
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return np.asarray(sphere * size[0], dtype=np.float64)
    if t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return np.asarray(sphere * size[:3], dtype=np.float64)
    if t in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        r, h = size[0], size[1]
        if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            pts = sphere * r
            up = np.array([0.0, 0.0, h])
            return np.concatenate([pts + up, pts - up]).astype(np.float64)
        ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], axis=1)
        up = np.array([0.0, 0.0, h])
        return np.concatenate([ring + up, ring - up]).astype(np.float64)
    return np.zeros((0, 3))


def gripper_geometry(
    robot: RobotSpec, arm: ArmSpec, opening: float | None = None
) -> GripperGeometry:
    """The hand's collision geoms, jaws at ``opening`` (m; None: fully open), as convex
    hulls in the TCP frame.

    "The hand" is everything the last arm joint moves (for the Panda: link 7,
    the hand and the fingers), so a grasp that would put the wrist into the
    part or the table is rejected too.
    """
    width = float(
        arm.width_open if opening is None else np.clip(opening, arm.width_closed, arm.width_open)
    )
    return _gripper_geometry(robot, arm, round(width, 6))


@functools.lru_cache(maxsize=256)
def _gripper_geometry(robot: RobotSpec, arm: ArmSpec, opening: float) -> GripperGeometry:
    model = kinematic_model(robot)
    data = mujoco.MjData(model)
    data.qpos[:] = robot.home
    if arm.gripper_joints:
        data.qpos[robot.joint_index(arm.gripper_joints)] = arm.gripper_qpos(opening)
    mujoco.mj_kinematics(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, arm.tcp_site)
    x_tcp, R_tcp = data.site_xpos[site], data.site_xmat[site].reshape(3, 3)
    points, planes, jaws = [], [], []
    jaw_bodies = {
        int(model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)])
        for j in arm.gripper_joints
    }
    wrist = int(
        model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, arm.joints[-1])]
    )
    for g in get_subtree_geom_ids(model, wrist):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        local = _geom_points(model, g)
        if len(local) < 4:
            continue
        world = local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        tcp = (world - x_tcp) @ R_tcp
        try:
            hull = ConvexHull(_farthest(tcp[ConvexHull(tcp).vertices], HULL_VERTICES))
        except Exception:  # flat or degenerate geom: no volume to collide with
            continue
        points.append(hull.points[hull.vertices])
        planes.append(np.unique(np.round(hull.equations, 9), axis=0))
        jaws.append(_moved_by(model, int(model.geom_bodyid[g]), jaw_bodies))
    return GripperGeometry(
        tuple(points),
        tuple(planes),
        float(arm.width_open),
        float(arm.jaw_offset),
        tuple(jaws),
        opening,
        (robot, arm),
    )


def _moved_by(model: mujoco.MjModel, body: int, movers: set[int]) -> bool:
    """Whether ``body`` is one of ``movers`` or below one in the kinematic tree."""
    while body > 0:
        if body in movers:
            return True
        body = int(model.body_parentid[body])
    return False


def _farthest(points: FloatArray, n: int) -> FloatArray:
    """At most ``n`` of ``points`` spread by farthest-point sampling (keeps hulls small)."""
    if len(points) <= n:
        return points
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(n - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return points[chosen]


def _outward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    if mesh.is_volume and mesh.volume < 0:
        mesh = mesh.copy()
        mesh.invert()
    return mesh


def antipodal_pairs(
    mesh: trimesh.Trimesh,
    rng: np.random.Generator,
    *,
    samples: int = 600,
    max_width: float,
    min_width: float = MIN_WIDTH_M,
    friction: float = FRICTION,
) -> tuple[FloatArray, FloatArray]:
    """Antipodal contact pairs on ``mesh``.

    Returns:
        ``contacts (M, 2, 3)`` and outward ``normals (M, 2, 3)`` in the mesh frame.
    """
    mesh = _outward(mesh)
    seed = int(rng.integers(0, 2**31 - 1))
    sampled = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    p1, faces = sampled[0], sampled[1]
    n1 = np.asarray(mesh.face_normals[faces], np.float64)
    p1 = np.asarray(p1, np.float64)
    origins = p1 - 1e-5 * n1
    hits, ray, tri = mesh.ray.intersects_location(origins, -n1, multiple_hits=False)
    if len(hits) == 0:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3))
    c1, c2 = p1[ray], np.asarray(hits, np.float64)
    m1, m2 = n1[ray], np.asarray(mesh.face_normals[tri], np.float64)
    gap = c2 - c1
    width = np.linalg.norm(gap, axis=1)
    u = gap / np.maximum(width, 1e-12)[:, None]
    cos_cone = np.cos(np.arctan(friction))
    ok = (
        (width >= min_width)
        & (width <= max_width)
        & (np.sum(-m1 * u, axis=1) >= cos_cone)
        & (np.sum(m2 * u, axis=1) >= cos_cone)
    )
    return np.stack([c1[ok], c2[ok]], axis=1), np.stack([m1[ok], m2[ok]], axis=1)


def grasp_frames(contacts: FloatArray, rolls: int = 12) -> FloatArray:
    """``(M * rolls, 7)`` grasp poses around each contact pair's closing axis."""
    c1, c2 = contacts[:, 0], contacts[:, 1]
    y = c2 - c1
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    ref = np.where(np.abs(y[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(y, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(y, e1)
    out = []
    for k in range(rolls):
        a = 2 * np.pi * k / rolls
        z = np.cos(a) * e1 + np.sin(a) * e2
        x = np.cross(y, z)
        R = np.stack([x, y, z], axis=2)
        q = Rotation.from_matrix(R).as_quat(scalar_first=True)
        out.append(np.concatenate([q, (c1 + c2) / 2], axis=1))
    return np.stack(out, axis=1).reshape(-1, 7)


def aligned_frames(
    contacts: FloatArray, approach: npt.ArrayLike, cone_deg: float
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """One grasp pose per contact pair, approaching along ``approach`` as nearly as the pair's
    closing axis allows; pairs whose best approach is over ``cone_deg`` off are dropped.

    Returns:
        ``(M', 7)`` grasp poses and ``(M',)`` the index of each one's contact pair.

    For arms with fewer than six joints (SO-101): a straight-down approach is reachable
    in every arm plane, with the wrist roll turning the jaws, so those arms grasp so.
    """
    c1, c2 = contacts[:, 0], contacts[:, 1]
    y = c2 - c1
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    a = np.asarray(approach, np.float64) / np.linalg.norm(approach)
    z = a[None] - (y @ a)[:, None] * y  # the approach projected off the closing axis
    norm = np.linalg.norm(z, axis=1)
    ok = norm >= np.cos(np.radians(cone_deg))  # |z| = cos(angle between approach and z)
    z = z[ok] / norm[ok, None]
    y = y[ok]
    x = np.cross(y, z)
    q = Rotation.from_matrix(np.stack([x, y, z], axis=2)).as_quat(scalar_first=True)
    return np.concatenate([q, ((c1 + c2) / 2)[ok]], axis=1), np.flatnonzero(ok)


def fingertip_distance(contacts: FloatArray, tips: FloatArray | None) -> FloatArray:
    """Mean contact-to-fingertip distance (m) per pair, the better of the two jaw assignments.

    Args:
        contacts: ``(M, 2, 3)`` part frame.
        tips: ``(2, 3)`` thumb and index tips in the part frame, or None (all zero).
    """
    if tips is None or not np.all(np.isfinite(tips)):
        return np.zeros(len(contacts))
    a = np.linalg.norm(contacts[:, 0] - tips[0], axis=1) + np.linalg.norm(
        contacts[:, 1] - tips[1], axis=1
    )
    b = np.linalg.norm(contacts[:, 0] - tips[1], axis=1) + np.linalg.norm(
        contacts[:, 1] - tips[0], axis=1
    )
    return np.minimum(a, b) / 2


@dataclass(frozen=True, eq=False)
class Surroundings:
    """A pose of the part at which a grasp must be clear of the table and of other objects.

    Attributes:
        T_world_part: ``(7,)`` the part's pose.
        obstacles: ``(N, 3)`` surface points of the other objects there (world).
        open_jaws: Whether the jaws are open there (at the grasp and the release); while
            the part is held only the fixed geoms are checked, the jaws being closed on it.
        set_down: The part is set down on these objects here (the demo's release onto
            another object): every generated episode repeats this relative pose, so a
            collision with them here rules the grasp out instead of demoting it.
    """

    T_world_part: FloatArray
    obstacles: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    open_jaws: bool = True
    set_down: bool = False


def gripper_hits(
    gripper: GripperGeometry,
    T_part_tcp: npt.ArrayLike,
    part_points: FloatArray,
    around: Sequence[Surroundings] = (),
) -> str | None:
    """Why an open gripper at ``T_part_tcp`` collides, or None.

    Reasons: ``"part"``, ``"table"``, ``"object"`` (another object somewhere along the demo's
    path, which other placements may avoid) or ``"set_down"`` (the object the part is set
    down on, at the release: no placement avoids it). A grasp that hits both another
    object on the way and the set-down object at the release is ``"set_down"``.

    Args:
        gripper: The open gripper.
        T_part_tcp: ``(7,)`` its TCP in the part frame (:func:`tcp_pose`).
        part_points: ``(N, 3)`` surface samples of the part, part frame.
        around: Part poses at which the gripper must stay above the table (z >= 0)
            and clear of the other objects' points.
    """
    M_part_tcp = as_matrix(T_part_tcp)
    if gripper.contains(_to_local(M_part_tcp, part_points)).any():
        return "part"
    tcp_points = gripper.all_points
    hit_object = False
    # The set-down poses first: a hit there rules the grasp out, one elsewhere only demotes it.
    for where in sorted(around, key=lambda w: not w.set_down):
        M = as_matrix(where.T_world_part) @ M_part_tcp
        if np.min(tcp_points @ M[2, :3] + M[2, 3]) < 0.0:
            return "table"
        if hit_object and not where.set_down:
            continue
        if (
            len(where.obstacles)
            and gripper.contains(_to_local(M, where.obstacles), jaws=where.open_jaws).any()
        ):
            if where.set_down:
                return "set_down"
            hit_object = True
    return "object" if hit_object else None


def _to_local(M_a_b: FloatArray, p_a: FloatArray) -> FloatArray:
    """``(N, 3)`` points from frame a into frame b, given the ``(4, 4)`` matrix ``T_a_b``."""
    return (p_a - M_a_b[:3, 3]) @ M_a_b[:3, :3]


def sample_grasps(
    part: str,
    mesh: trimesh.Trimesh,
    gripper: GripperGeometry,
    rng: np.random.Generator,
    *,
    k: int,
    tips: FloatArray | None = None,
    preferred_approach: npt.ArrayLike | None = None,
    approach_cone_deg: float | None = None,
    around: Sequence[Surroundings] = (),
    samples: int = 1000,
    max_checks: int = 2500,
) -> list[Grasp]:
    """The ``k`` best collision-free antipodal grasps of one part, best first.

    Args:
        part: Part id.
        mesh: Its coarse grasp mesh (part frame).
        gripper: The gripper that will hold it; each candidate is checked with the jaws
            at its :func:`pregrasp_width` (:meth:`GripperGeometry.for_grasp`).
        rng: Random generator (deterministic per task seed).
        k: How many to keep.
        tips: ``(2, 3)`` demo thumb and index tips in the part frame at the grasp, if known.
        preferred_approach: ``(3,)`` unit approach direction (part frame) to favour, if any.
        approach_cone_deg: With ``preferred_approach``: only grasps approaching along it as
            nearly as each closing axis allows, at most this far off (:func:`aligned_frames`).
        around: Part poses at which the gripper must clear the table and the other objects.

        samples: Surface points tried.
        max_checks: Collision checks before giving up on finding ``k``.
    """
    contacts, _ = antipodal_pairs(mesh, rng, samples=samples, max_width=gripper.width_open - 0.004)
    if len(contacts) == 0:
        return []
    if approach_cone_deg is not None and preferred_approach is not None:
        frames, pair = aligned_frames(contacts, preferred_approach, approach_cone_deg)
    else:
        frames = grasp_frames(contacts, ROLLS)
        pair = np.repeat(np.arange(len(contacts)), ROLLS)
    score = fingertip_distance(contacts, tips)[pair]
    approach = Rotation.from_quat(frames[:, :4], scalar_first=True).apply([0.0, 0.0, 1.0])
    if preferred_approach is not None:
        pref = np.asarray(preferred_approach, np.float64)
        pref = pref / np.linalg.norm(pref)
        score = score + APPROACH_WEIGHT_M * (1.0 - approach @ pref)
    points = np.asarray(
        trimesh.sample.sample_surface(mesh, 1500, seed=int(rng.integers(0, 2**31 - 1)))[0]
    )
    points = np.concatenate([points, np.asarray(mesh.vertices)])
    widths = np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=1)[pair]

    kept: list[Grasp] = []
    backup: list[Grasp] = []  # clear of the part and the table, not of the other objects
    cos_spread = np.cos(np.radians(SPREAD_DEG))
    per_direction = max(2, k // 4)  # kept near one approach before other approaches are sought
    kept_dirs: list[FloatArray] = []
    deferred: list[int] = []  # candidates whose approach the kept ones already cover
    checks = 0

    def check(i: int) -> None:
        nonlocal checks
        T = frames[i]
        if any(
            np.linalg.norm(T[4:] - np.asarray(g.T_part_grasp[4:])) < 0.01
            and rotation_angle_deg(T[:4], g.T_part_grasp[:4]) < 25.0
            for g in (*kept, *backup)
        ):
            return
        checks += 1
        why = gripper_hits(
            gripper.for_grasp(float(widths[i])),
            tcp_pose(T, widths[i], gripper.jaw_offset),
            points,
            around,
        )
        grasp = Grasp(part, tuple(float(v) for v in T), float(widths[i]), float(score[i]))
        if why is None:
            kept.append(grasp)
            kept_dirs.append(approach[i])
        elif why == "object" and len(backup) < POOL * k:
            backup.append(grasp)

    for i in np.argsort(score, kind="stable"):
        if len(kept) >= POOL * k or checks >= max_checks:
            break
        covered = np.sum(np.array(kept_dirs).reshape(-1, 3) @ approach[i] > cos_spread)
        if covered >= per_direction:
            deferred.append(int(i))  # look for other approaches first
            continue
        check(int(i))
    for i in deferred:  # too few found elsewhere: the covered approaches after all
        if len(kept) >= k or checks >= max_checks:
            break
        check(i)
    # The other objects are checked along the demo's path only; the IK checks the real one.
    chosen = spread_approaches(sorted(kept, key=lambda g: g.score), k)
    return chosen + spread_approaches(sorted(backup, key=lambda g: g.score), k - len(chosen))


def spread_approaches(ranked: Sequence[Grasp], k: int, min_deg: float = SPREAD_DEG) -> list[Grasp]:
    """``k`` of ``ranked`` (best first), alternately the best remaining one and the best
    remaining one whose approach is at least ``min_deg`` from every one chosen so far
    (the best remaining when none is), so retries mix near-best and other approaches."""
    if k <= 0:
        return []
    z = np.array(
        [
            Rotation.from_quat(g.T_part_grasp[:4], scalar_first=True).apply([0.0, 0.0, 1.0])
            for g in ranked
        ]
    ).reshape(-1, 3)
    cos_min = np.cos(np.radians(min_deg))
    left = list(range(len(ranked)))
    out: list[int] = []
    while left and len(out) < k:
        far = [i for i in left if all(z[i] @ z[j] <= cos_min for j in out)]
        pick = far[0] if far and len(out) % 2 == 1 else left[0]
        out.append(pick)
        left.remove(pick)
    return [ranked[i] for i in out]
