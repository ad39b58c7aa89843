"""One task's planning problem, set up once; episodes are then sampled from it by index.

:class:`PlanProblem` reads the demo once and decides everything that does not
change between episodes: which arm takes which hand's grasp, where the robot
base stands, the grasp candidates, which parts are carried (rigidly, or along
an articulation joint) and which stay put as obstacles, which object each
carried part's end pose is kept relative to, and the compiled IK scene.
:meth:`PlanProblem.plan` then samples episode ``i`` deterministically from
``(task.plan.seed, i)``: a placement, the adapted part trajectories, and the
IK rollout (trying the next-best grasp when one fails).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import permutations

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..errors import R2R2RError
from ..geometry import compose, invert, pose, rotation_angle_deg, transform_points
from ..task.sections import Pose
from ..task.sections.plan import GraspChoice, Placement, PlanSettings
from ._inputs import Demo, Joint
from .episode import ArmGoal, EpisodePlan, Rejection, place_obstacles, plan_episode
from .grasps import (
    Grasp,
    GripperGeometry,
    Surroundings,
    gripper_geometry,
    pregrasp_width,
    sample_grasps,
    tcp_pose,
)
from .ik import ArmTracker, IkScene, convex_pieces
from .interpolate import (
    interpolate_trajectory,
    joint_trajectory,
    joint_values,
    replay_trajectory,
    resample_trajectory,
)
from .placement import PlacedObject, ScenePlacement, sample_scene
from .robots import RobotSpec, kinematic_model

FloatArray = npt.NDArray[np.float64]
TARGET_RADIUS_M = 0.03
# Demo motion faster than this is slowed down uniformly (robots move slower than people).
MAX_PART_SPEED = 0.3  # m/s
MAX_PART_TURN = np.radians(60.0)  # rad/s
SHORT_ARM_CONE_DEG = 15.0  # grasps of a < 6-joint arm approach at most this far off straight down
GRASP_TRIES = 6  # grasps (spread over approaches) tried per episode before it is rejected
POINT_SPACING_M = 0.008
MAX_POINTS = 4000
AROUND_FRAMES = 6  # demo frames of the transport at which a grasp must be collision-free
BIMANUAL_MIN_GAP_M = 0.05  # between the two arms' grasp centres
PAIR_CHECKS = 2000
GRIPPER_GAP_M = 0.015  # free space kept between the two grippers of a bimanual grasp
BIMANUAL_POOL = 96  # grasps sampled per hand before pairing
NEAR_M = 0.15  # objects this close (horizontally) to a grasp set the lift-over height


@dataclass(frozen=True)
class HandTask:
    """One demo hand mapped to one robot arm."""

    hand: str
    part: str
    arm: int
    grasps: tuple[Grasp, ...]


@dataclass(frozen=True, eq=False)
class Outcome:
    """The result of planning one episode index.

    Attributes:
        episode: The index; ``seed`` the seed drawn from it.
        placement: The sampled placement (None when none kept the clearance).
        plan: The episode, when valid; otherwise ``reason`` says why not.
        grasps: Per active arm ``(arm index, part id, T_part_tcp, width)``.
        attempts: Grasps (or grasp pairs) tried.
    """

    episode: int
    seed: int
    placement: ScenePlacement | None
    plan: EpisodePlan | None
    reason: str | None
    grasps: tuple[tuple[int, str, tuple[float, ...], float], ...] = ()
    attempts: int = 0

    @property
    def valid(self) -> bool:
        return self.plan is not None


def _unit(v: npt.ArrayLike) -> FloatArray | None:
    v = np.asarray(v, np.float64)
    n = float(np.linalg.norm(v))
    return None if n < 1e-9 or not np.isfinite(n) else v / n


def _surface_points(mesh: trimesh.Trimesh) -> FloatArray:
    """Surface samples about ``POINT_SPACING_M`` apart (at most ``MAX_POINTS``), plus the vertices."""
    n = int(np.clip(mesh.area / POINT_SPACING_M**2, 200, MAX_POINTS))
    pts = np.asarray(trimesh.sample.sample_surface(mesh, n, seed=0)[0], np.float64)
    return np.concatenate([pts, np.asarray(mesh.vertices, np.float64)])


def _nearest_valid(a: FloatArray, frame: int, radius: int = 10) -> FloatArray | None:
    """The value of ``a[f]`` (any trailing shape) at the finite frame nearest ``frame``."""
    for d in range(radius + 1):
        for f in (frame - d, frame + d):
            if 0 <= f < len(a) and np.all(np.isfinite(a[f])):
                return a[f]
    return None


class PlanProblem:
    """Everything the episodes of one task share.

    Args:
        demo: The demo read from ``assets/`` and ``track/``.
        settings: ``task.plan``.
        robot: The robot.

    Raises:
        R2R2RError: when the task cannot be planned at all (too few arms, no grasp,
            a placement names an unknown object, ...).
    """

    def __init__(self, demo: Demo, settings: PlanSettings, robot: RobotSpec) -> None:
        self.demo, self.settings, self.robot = demo, settings, robot
        self.hz = settings.control_hz
        self.parent = {p.id: (p.parent if p.parent in demo.part_ids else None) for p in demo.parts}
        self.names = {p.id: p.name for p in demo.parts}
        self.g0 = min(e.grasp_frame for e in demo.events)
        self.r0 = max(e.release_frame for e in demo.events)
        self.T_start = demo.T_world_part[self.g0].copy()
        self.points = {p.id: _surface_points(p.mesh) for p in demo.parts}
        if len(demo.events) > len(robot.arms):
            raise R2R2RError(
                f"the demo uses {len(demo.events)} hands but robot '{robot.name}' has {len(robot.arms)} arm; "
                "choose a two-arm robot (--robot aloha)"
            )
        moving = {self._carried_root(e.part) for e in demo.events}
        moving_parts = {q for m in moving for q in self._subtree(m)}
        self.obstacle_ids = [p for p in demo.part_ids if p not in moving_parts]

        centre, toward = self._workspace()
        if settings.robot.T_world_base is not None:
            b = settings.robot.T_world_base
            self.T_world_base = pose(b.wxyz, b.xyz)
        else:
            yaw = float(np.arctan2(-toward[1], -toward[0]))
            T_world_centre = pose(
                Rotation.from_rotvec([0, 0, yaw]).as_quat(scalar_first=True),
                [centre[0], centre[1], 0.0],
            )
            self.T_world_base = compose(T_world_centre, np.asarray(robot.T_center_base))
        self.arm_bases, self.home_tcp = self._home()
        self.hands = self._assign_arms()
        self.objects = self._placed_objects()
        scene = IkScene(
            robot,
            self.T_world_base,
            {p: convex_pieces(demo.part(p).mesh) for p in self.obstacle_ids},
        )
        self.tracker = ArmTracker(scene, 1.0 / self.hz)
        self.slow = self._slow_down()
        self.hands = [self._reachable_first(h) for h in self.hands]

    # ------------------------------------------------------------------ structure
    def _subtree(self, root: str) -> list[str]:
        out, todo = [], [root]
        while todo:
            p = todo.pop()
            out.append(p)
            todo.extend(c for c, par in self.parent.items() if par == p)
        return out

    def _root(self, part: str) -> str:
        while self.parent[part] is not None:
            part = self.parent[part]  # type: ignore[assignment]
        return part

    def _joint(self, part: str) -> Joint | None:
        j = self.demo.joint_of(part)
        return j if j is not None and self.parent.get(part) == j.parent else None

    def _carried_root(self, part: str) -> str:
        """The part whose subtree moves when ``part`` is carried: itself if jointed, else its object."""
        return part if self._joint(part) is not None else self._root(part)

    def _workspace(self) -> tuple[FloatArray, FloatArray]:
        """Centre of the demo's motion on the table, and the unit direction towards the person."""
        T = self.demo.T_world_part
        ends = [
            T[f, self.demo.index(e.part), 4:6] for e in self.demo.events for f in (self.g0, self.r0)
        ]
        centre = np.mean(ends, axis=0)
        total = np.zeros(2)
        for e in self.demo.events:
            h = self.demo.hand_names.index(e.hand) if e.hand in self.demo.hand_names else None
            if h is None:
                continue
            wrist = _nearest_valid(self.demo.wrists[:, h], e.grasp_frame)
            tips = _nearest_valid(self.demo.fingertips[:, h], e.grasp_frame)
            if wrist is None or tips is None:
                continue
            d = _unit((wrist - tips.mean(axis=0))[:2])
            if d is not None:
                total += d
        toward = _unit(total) if np.linalg.norm(total) > 0.3 else None
        return centre, (toward if toward is not None else np.array([-1.0, 0.0]))

    def _home(self) -> tuple[FloatArray, FloatArray]:
        """Per arm, where its first joint sits and its TCP pose, with the robot at home."""
        model = kinematic_model(self.robot, self.T_world_base)
        data = mujoco.MjData(model)
        data.qpos[:] = self.robot.home
        mujoco.mj_kinematics(model, data)
        arms = self.robot.arms
        bases = np.array([data.xpos[model.jnt_bodyid[model.joint(a.joints[0]).id]] for a in arms])
        tcp = np.zeros((len(arms), 7))
        for i, a in enumerate(arms):
            s = model.site(a.tcp_site).id
            mujoco.mju_mat2Quat(tcp[i, :4], data.site_xmat[s])
            tcp[i, 4:] = data.site_xpos[s]
        return bases, tcp

    def _assign_arms(self) -> list[HandTask]:
        events = list(self.demo.events)
        where = []
        for e in events:
            tips = None
            if e.hand in self.demo.hand_names:
                tips = _nearest_valid(
                    self.demo.fingertips[:, self.demo.hand_names.index(e.hand)], e.grasp_frame
                )
            where.append(
                tips.mean(axis=0) if tips is not None else self.T_start[self.demo.index(e.part), 4:]
            )
        arms = list(range(len(self.robot.arms)))
        best: tuple[float, tuple[int, ...]] | None = None
        for perm in permutations(arms, len(events)):
            cost = sum(
                float(np.linalg.norm(where[i][:2] - self.arm_bases[a][:2]))
                for i, a in enumerate(perm)
            )
            if best is None or cost < best[0]:
                best = (cost, perm)
        assert best is not None
        k = self.settings.grasp_candidates
        pools = [
            self._grasps_for(
                e.hand,
                e.part,
                e.grasp_frame,
                e.release_frame,
                arm,
                BIMANUAL_POOL if len(events) > 1 else k,
            )
            for e, arm in zip(events, best[1], strict=True)
        ]
        if len(events) == 2 and not any(g.pinned for pool in pools for g in pool):
            pools = self._pair_up(events, best[1], pools, k)
        return [
            HandTask(e.hand, e.part, arm, tuple(p))
            for e, arm, p in zip(events, best[1], pools, strict=True)
        ]

    def _pair_up(
        self, events: list, arms: Sequence[int], pools: list[list[Grasp]], k: int
    ) -> list[list[Grasp]]:
        """Best ``k`` grasp pairs of a bimanual task whose open grippers do not overlap.

        Checked at the demo's grasp and release; both lists come back aligned
        (attempt ``t`` uses pair ``t``).
        """
        geometry = [gripper_geometry(self.robot, self.robot.arms[a]) for a in arms]
        centres = [
            np.array(
                [
                    compose(self.T_start[self.demo.index(e.part)], np.asarray(g.T_part_grasp))[4:]
                    for g in pool
                ]
            )
            for e, pool in zip(events, pools, strict=True)
        ]
        gap = np.linalg.norm(centres[0][:, None] - centres[1][None], axis=2)
        cost = (
            np.array([g.score for g in pools[0]])[:, None]
            + np.array([g.score for g in pools[1]])[None]
        )
        cost = np.where(gap >= BIMANUAL_MIN_GAP_M, cost, np.inf)
        order: list[tuple[int, int]] = []
        for flat in np.argsort(cost, axis=None)[:PAIR_CHECKS]:
            i, j = (int(v) for v in np.unravel_index(flat, cost.shape))
            if len(order) >= k or not np.isfinite(cost[i, j]):
                break
            pair = (pools[0][i], pools[1][j])
            if not any(
                self._grippers_overlap(events, arms, geometry, pair, f) for f in (self.g0, self.r0)
            ):
                order.append((i, j))
        if not order:
            raise R2R2RError(
                "no two grasps of the bimanual task keep the grippers apart; "
                "pin one grasp per hand in the app (task.plan.grasps)"
            )
        return [[pools[0][i] for i, _ in order], [pools[1][j] for _, j in order]]

    def _grippers_overlap(
        self,
        events: list,
        arms: Sequence[int],
        geometry: Sequence[GripperGeometry],
        pair: tuple[Grasp, Grasp],
        frame: int,
    ) -> bool:
        d = self.demo
        T = []
        for e, a, g in zip(events, arms, pair, strict=True):
            T_world_part = d.T_world_part[frame, d.index(e.part)]
            T.append(compose(T_world_part, self._best_flip(g, a, T_world_part)))
        opened = [geo.for_grasp(g.width) for geo, g in zip(geometry, pair, strict=True)]
        for me, other in ((0, 1), (1, 0)):
            local = transform_points(compose(invert(T[me]), T[other]), opened[other].surface)
            if opened[me].contains(local, margin=-GRIPPER_GAP_M).any():
                return True
        return False

    def _grasps_for(self, hand: str, part: str, g: int, r: int, arm: int, k: int) -> list[Grasp]:
        name = self.names[part]
        pinned = [
            c
            for c in self.settings.grasps
            if c.pinned and c.part in (part, name) and c.hand == hand
        ]
        if pinned:
            return [
                Grasp(
                    part,
                    tuple(c.T_part_grasp.wxyz) + tuple(c.T_part_grasp.xyz),
                    c.width_m,
                    c.score_m,
                    True,
                )
                for c in pinned
            ]
        d = self.demo
        p = d.index(part)
        T_start = d.T_world_part[g, p]
        tips = None
        if hand in d.hand_names:
            world = _nearest_valid(d.fingertips[:, d.hand_names.index(hand)], g)
            if world is not None:
                tips = transform_points(invert(d.T_world_part[g, p]), world)
        toward = _unit(T_start[4:6] - self.arm_bases[arm][:2])
        # An arm with fewer than six joints reaches a straight-down approach in any arm plane
        # (its wrist roll turns the jaws) but a tilted one only in its own plane: straight down.
        short = len(self.robot.arms[arm].joints) < 6
        pref_world = np.array([0.0, 0.0, -1.0]) + (
            self.robot.approach_tilt * np.append(toward, 0.0)
            if toward is not None and not short
            else 0.0
        )
        pref = Rotation.from_quat(T_start[:4], scalar_first=True).inv().apply(pref_world)
        rng = np.random.default_rng([self.settings.seed, 7919, arm])
        geometry = gripper_geometry(self.robot, self.robot.arms[arm])
        root = self._carried_root(part)
        carried = set(self._subtree(root))
        others = [q for q in d.part_ids if q not in carried]
        set_down = self._joint(part) is None and self._find_anchor(part, root) is not None

        def around(f: int) -> Surroundings:
            pts = [transform_points(d.T_world_part[f, d.index(q)], self.points[q]) for q in others]
            world = np.concatenate(pts) if pts else np.zeros((0, 3))
            return Surroundings(
                d.T_world_part[f, p], world, open_jaws=f in (g, r), set_down=set_down and f == r
            )

        found = sample_grasps(
            part,
            d.part(part).mesh,
            geometry,
            rng,
            k=k,
            tips=tips,
            preferred_approach=pref,
            approach_cone_deg=SHORT_ARM_CONE_DEG if short else None,
            around=[
                around(f) for f in np.unique(np.linspace(g, r, AROUND_FRAMES).round().astype(int))
            ],
        )
        if not found:
            raise R2R2RError(
                f"no collision-free antipodal grasp of part '{name}' fits the {self.robot.name} gripper "
                f"({1000 * self.robot.arms[arm].width_open:.0f} mm); pin one in the app (task.plan.grasps)"
            )
        return found

    def _reachable_first(self, hand: HandTask) -> HandTask:
        """Reorder a hand's sampled grasps: those the arm reaches at the demo's grasp and release first."""
        if any(g.pinned for g in hand.grasps):
            return hand
        d = self.demo
        i = d.index(hand.part)
        active = [e == hand.arm for e in range(len(self.robot.arms))]
        place_obstacles(self.tracker, {p: self.T_start[d.index(p)] for p in self.obstacle_ids})
        ok = []
        for g in hand.grasps:
            reached = True
            widths = [a.width_open for a in self.robot.arms]
            widths[hand.arm] = pregrasp_width(g.width, widths[hand.arm])
            for f in (self.g0, self.r0):
                targets = self.home_tcp.copy()
                targets[hand.arm] = compose(
                    d.T_world_part[f, i], self._best_flip(g, hand.arm, d.T_world_part[f, i])
                )
                self.tracker.reset()
                self.tracker.set_gripper(widths)
                if not self.tracker.solve(targets, active) or self.tracker.scene.hits(
                    self.tracker.data
                ):
                    reached = False
                    break
            ok.append(reached)
        order = sorted(range(len(hand.grasps)), key=lambda k: (not ok[k], k))
        return HandTask(hand.hand, hand.part, hand.arm, tuple(hand.grasps[k] for k in order))

    def _best_flip(self, g: Grasp, arm_index: int, T_world_part: FloatArray) -> FloatArray:
        """``T_part_tcp`` of ``g`` or of its jaw-swapped twin, whichever turns the wrist less from home."""
        arm = self.robot.arms[arm_index]
        tcps = [tcp_pose(o.T_part_grasp, o.width, arm.jaw_offset) for o in (g, g.flipped())]
        R_home = Rotation.from_quat(self.home_tcp[arm_index, :4], scalar_first=True)
        R_part = Rotation.from_quat(T_world_part[:4], scalar_first=True)
        turn = [
            (R_home.inv() * R_part * Rotation.from_quat(t[:4], scalar_first=True)).magnitude()
            for t in tcps
        ]
        return tcps[int(np.argmin(turn))]

    def grasp_choices(self) -> list[GraspChoice]:
        """``task.plan.grasps`` after this run: the user's pinned ones, then the sampled candidates."""
        out = [c for c in self.settings.grasps if c.pinned]
        for h in self.hands:
            seen: set[tuple[float, ...]] = set()
            for g in h.grasps:
                if not g.pinned and g.T_part_grasp not in seen:
                    seen.add(g.T_part_grasp)
                    out.append(
                        GraspChoice(
                            part=self.names[h.part],
                            hand=h.hand if h.hand in ("left", "right") else "right",  # type: ignore[arg-type]
                            T_part_grasp=Pose.model_validate(
                                {"wxyz": g.T_part_grasp[:4], "xyz": g.T_part_grasp[4:]}
                            ),
                            width_m=max(g.width, 1e-4),
                            pinned=False,
                            score_m=round(g.score, 6),
                        )
                    )
        return out

    def _placed_objects(self) -> list[PlacedObject]:
        roots = [p for p in self.demo.part_ids if self.parent[p] is None]
        by_name = {self.names[r]: r for r in roots}
        for key in self.settings.placements:
            if key not in by_name and key not in roots:
                raise R2R2RError(
                    f"task.plan.placements names '{key}', which is no object; objects: {', '.join(sorted(by_name))}"
                )
        for key in self.settings.end_relative_to:
            if key not in {self.names[e.part] for e in self.demo.events} and key not in {
                e.part for e in self.demo.events
            }:
                raise R2R2RError(f"task.plan.end_relative_to names '{key}', which no hand carries")
        self.anchor: dict[str, str | None] = {}
        out = []
        for r in roots:
            T_r = self.T_start[self.demo.index(r)]
            pts = np.concatenate(
                [
                    transform_points(
                        compose(invert(T_r), self.T_start[self.demo.index(q)]), self.points[q]
                    )
                    for q in self._subtree(r)
                ]
            )
            settings = (
                self.settings.placements.get(self.names[r])
                or self.settings.placements.get(r)
                or Placement()
            )
            goal, anchor = None, None
            rigid = [e.part for e in self.demo.events if self._carried_root(e.part) == r]
            if rigid:
                carried = rigid[0]
                anchor = self._find_anchor(carried, r)
                self.anchor[carried] = anchor
                end = self.demo.T_world_part[self.r0, self.demo.index(carried)]
                T_root_end = compose(
                    end, compose(invert(self.T_start[self.demo.index(carried)]), T_r)
                )
                goal = T_root_end[4:]
            out.append(PlacedObject(r, self.names[r], T_r, pts, settings, goal, anchor))
        return out

    def _find_anchor(self, carried: str, root: str) -> str | None:
        """The object a carried part's end pose is kept relative to (None: the table)."""
        name = self.names[carried]
        forced = self.settings.end_relative_to.get(name, self.settings.end_relative_to.get(carried))
        roots = {
            self.names[p]: p for p in self.demo.part_ids if self.parent[p] is None and p != root
        }
        if forced is not None:
            if forced == "":
                return None
            if forced not in roots and forced not in roots.values():
                raise R2R2RError(
                    f"task.plan.end_relative_to: '{forced}' is no other object; objects: {', '.join(sorted(roots))}"
                )
            return roots.get(forced, forced)
        end = self.demo.T_world_part[self.r0, self.demo.index(carried)]
        here = transform_points(end, self.points[carried])
        best, best_d = None, TARGET_RADIUS_M
        for other in roots.values():
            pts = np.concatenate(
                [
                    transform_points(self.T_start[self.demo.index(q)], self.points[q])
                    for q in self._subtree(other)
                ]
            )
            d = float(np.min(cKDTree(pts).query(here, k=1)[0]))
            if d < best_d:
                best, best_d = other, d
        return best

    def _slow_down(self) -> float:
        """Factor (>= 1) by which the demo's transport is slowed so no carried part moves too fast."""
        factor = 1.0
        for e in self.demo.events:
            tau = self.demo.T_world_part[self.g0 : self.r0 + 1, self.demo.index(e.part)]
            if len(tau) < 2:
                continue
            v = np.linalg.norm(np.diff(tau[:, 4:], axis=0), axis=1) * self.demo.fps
            w = np.radians(rotation_angle_deg(tau[1:, :4], tau[:-1, :4])) * self.demo.fps
            factor = max(
                factor, float(np.max(v)) / MAX_PART_SPEED, float(np.max(w)) / MAX_PART_TURN
            )
        return factor

    # ------------------------------------------------------------------ episodes
    def trajectories(self, scene: ScenePlacement) -> FloatArray:
        """``(N, P, 7)`` every part's pose over the transport, at the control rate, for one placement."""
        d = self.demo
        moved = {
            r: compose(scene.pose(r), invert(self.T_start[d.index(r)]))
            for r in (o.id for o in self.objects)
        }
        static = np.stack(
            [compose(moved[self._root(p)], self.T_start[d.index(p)]) for p in d.part_ids]
        )
        driven: dict[str, FloatArray] = {}
        window = slice(self.g0, self.r0 + 1)
        for e in d.events:
            top = self._carried_root(e.part)
            if top in driven:
                continue
            i = d.index(e.part)
            joint = self._joint(e.part)
            if joint is not None:
                traj = self._along_joint(e.part, joint, static[d.index(joint.parent)])
            else:
                tau = d.T_world_part[window, i]
                start = static[i]
                anchor = self.anchor.get(e.part)
                end = compose(moved[anchor], tau[-1]) if anchor is not None else tau[-1]
                traj = (
                    interpolate_trajectory(tau, start, end)
                    if self.settings.interpolate
                    else replay_trajectory(tau, start)
                )
            traj = resample_trajectory(traj, d.fps / self.slow, self.hz)
            # The carried subtree follows the grasped part rigidly.
            T_part_top = compose(invert(self.T_start[i]), self.T_start[d.index(top)])
            driven[top] = compose(traj, T_part_top[None])
        n = len(next(iter(driven.values())))
        out = np.repeat(static[None], n, axis=0)
        for top, traj in driven.items():
            T_top0 = self.T_start[d.index(top)]
            for q in self._subtree(top):
                out[:, d.index(q)] = compose(
                    traj, compose(invert(T_top0), self.T_start[d.index(q)])[None]
                )
        return out

    def _along_joint(self, child: str, joint: Joint, T_world_parent_new: FloatArray) -> FloatArray:
        d = self.demo
        c, p = d.index(child), d.index(joint.parent)
        T_wp0 = self.T_start[p]
        R0 = Rotation.from_quat(T_wp0[:4], scalar_first=True)
        axis_p = R0.inv().apply(joint.axis_world)
        origin_p = transform_points(invert(T_wp0), joint.origin_world[None])[0]
        window = slice(self.g0, self.r0 + 1)
        T_pc = compose(invert(d.T_world_part[window, p]), d.T_world_part[window, c])
        kind = "revolute" if joint.type == "revolute" else "prismatic"
        q = joint_values(kind, axis_p, origin_p, T_pc)
        return compose(
            T_world_parent_new[None], joint_trajectory(kind, axis_p, origin_p, T_pc[0], q)
        )

    def _goals(self, traj: FloatArray, attempt: int, obstacles: FloatArray) -> list[ArmGoal]:
        d = self.demo
        goals = []
        for h in self.hands:
            g = h.grasps[min(attempt, len(h.grasps) - 1)]
            i = d.index(h.part)
            T_tcp = self._best_flip(g, h.arm, traj[0, i])
            top = float(np.max(transform_points(traj[0, i], self.points[h.part])[:, 2]))
            at = compose(traj[0, i], T_tcp)[4:6]
            near = (
                obstacles[np.linalg.norm(obstacles[:, :2] - at, axis=1) < NEAR_M]
                if len(obstacles)
                else obstacles
            )
            if len(near):
                top = max(top, float(np.max(near[:, 2])))
            opening = pregrasp_width(g.width, self.robot.arms[h.arm].width_open)
            goals.append(ArmGoal(h.arm, h.part, T_tcp, g.width, top, opening))
        return goals

    def plan(self, episode: int) -> Outcome:
        """Plan episode ``episode`` (deterministic in ``(task.plan.seed, episode)``)."""
        seed = int(np.random.SeedSequence([self.settings.seed, episode]).generate_state(1)[0])
        rng = np.random.default_rng(seed)
        scene = sample_scene(rng, self.objects, min_clearance=self.settings.min_clearance_m)
        if scene is None:
            return Outcome(
                episode,
                seed,
                None,
                None,
                f"placement: no scene keeps {self.settings.min_clearance_m * 1000:.0f} mm between objects",
            )
        traj = self.trajectories(scene)
        d = self.demo
        place_obstacles(self.tracker, {p: traj[0, d.index(p)] for p in self.obstacle_ids})
        pts = [transform_points(traj[0, d.index(p)], self.points[p]) for p in self.obstacle_ids]
        obstacles = np.concatenate(pts) if pts else np.zeros((0, 3))
        safe_z = float(np.max(obstacles[:, 2])) + 0.05 if len(obstacles) else None
        tries = max(1, min(GRASP_TRIES, max(len(h.grasps) for h in self.hands)))
        first: str | None = None
        for attempt in range(tries):
            goals = self._goals(traj, attempt, obstacles)
            result = plan_episode(self.tracker, goals, d.part_ids, traj, self.hz, safe_z=safe_z)
            if isinstance(result, EpisodePlan):
                used = tuple(
                    (g.arm, g.part, tuple(float(v) for v in g.T_part_tcp), g.width) for g in goals
                )
                return Outcome(episode, seed, scene, result, None, used, attempt + 1)
            assert isinstance(result, Rejection)
            first = first or result.reason
        reason = f"{first} ({tries} grasp{'s' if tries > 1 else ''} tried)"
        return Outcome(episode, seed, scene, None, reason, attempts=tries)
