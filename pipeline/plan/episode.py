"""One planned episode: phases, TCP targets, the IK rollout and its validity checks.

Phases (``phase`` codes of docs/formats.md "plans/"):

0. approach: a joint-space swing from home to a lift-over pose above the part
   (solved by IK, so the hand never sweeps through it), down to a pre-grasp pose
   ``PREGRASP_M`` back along the approach axis, then straight in to the grasp;
   minimum-jerk timing throughout. The jaws stand at the grasp's pre-grasp
   opening (``ArmGoal.open_width``: the grasp width plus a clearance a side, the
   opening its collision check used), arms that hold nothing fully open.
1. close: the jaws close on the part (``width`` of the grasp).
2. transport: ``T_world_tcp(t) = T_world_part(t) * T_part_tcp``.
3. open: back to the pre-grasp opening.
4. retreat: back along the approach axis, then up.

Every arm of a bimanual robot runs the same timeline, so their grasps and
releases are synchronised. An episode is rejected, with its reason, when the
TCP misses its target by more than ``MAX_POS_ERR_M`` or ``MAX_ROT_ERR_DEG``
while it touches the part (end of approach, close, transport, open), when a
joint leaves its limits, or when robot geometry hits the table, a part no hand
holds, or the other arm (MuJoCo collision on the robot's collision geoms).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import mujoco
import numpy as np
import numpy.typing as npt

from ..geometry import compose, pose, profiles, rotation_angle_deg, slerp
from .ik import ArmTracker

FloatArray = npt.NDArray[np.float64]
APPROACH, CLOSE, TRANSPORT, OPEN, RETREAT = range(5)
PHASE_NAMES = ("approach", "close", "transport", "open", "retreat")
PREGRASP_M = 0.08
LIFT_CLEARANCE_M = 0.04
RETREAT_LIFT_M = 0.05
LINEAR_SPEED = 0.3  # m/s, free-space moves
ANGULAR_SPEED = np.radians(120.0)  # rad/s
MIN_SEGMENT_S = 0.4
GRIP_S = 0.5
MAX_POS_ERR_M = 0.005
MAX_ROT_ERR_DEG = 3.0
LIMIT_TOL = 1e-6
JOINT_SPEED_FRACTION = (
    0.4  # of the joint speed limit, for the joint-space swing to the lift-over pose
)


@dataclass(frozen=True, eq=False)
class ArmGoal:
    """What one arm does in an episode.

    Attributes:
        arm: Index into ``robot.arms``.
        part: Id of the part it holds.
        T_part_tcp: ``(7,)`` TCP pose in the part frame while holding it.
        width: Jaw opening while holding (m).
        clear_z: Height (m) of the part and the objects next to it: the lift-over pose
            is ``LIFT_CLEARANCE_M`` above it.
        open_width: Jaw opening (m) before the grasp and after the release
            (``grasps.pregrasp_width``); None: the full stroke.
    """

    arm: int
    part: str
    T_part_tcp: FloatArray
    width: float
    clear_z: float
    open_width: float | None = None


@dataclass(frozen=True, eq=False)
class EpisodePlan:
    """A valid episode; arrays per control step ``T``.

    ``qpos (T, J)`` robot joints, ``gripper (T,)`` command in [0, 1],
    ``T_world_eef (T, E, 7)`` actual TCP poses, ``T_world_part (T, P, 7)``,
    ``phase (T,)``, ``ee_error_m``/``ee_error_deg (T, E)`` TCP tracking error
    (NaN for arms that track nothing at that step).
    """

    qpos: FloatArray
    gripper: npt.NDArray[np.float32]
    T_world_eef: FloatArray
    T_world_part: FloatArray
    phase: npt.NDArray[np.uint8]
    ee_error_m: FloatArray
    ee_error_deg: FloatArray


@dataclass(frozen=True)
class Rejection:
    """Why an episode was rejected (one line), and in which phase (None: before the rollout)."""

    reason: str
    phase: int | None = None


def min_jerk(n: int) -> FloatArray:
    """``n`` samples of the minimum-jerk profile from 0 (excluded) to 1 (included)."""
    return profiles.min_jerk(np.arange(1, n + 1) / n)


def _segment_steps(a: FloatArray, b: FloatArray, hz: float) -> int:
    dist = float(np.linalg.norm(b[4:] - a[4:]))
    ang = float(np.radians(rotation_angle_deg(a[:4], b[:4])))
    return max(1, round(max(MIN_SEGMENT_S, dist / LINEAR_SPEED, ang / ANGULAR_SPEED) * hz))


def _move(a: FloatArray, b: FloatArray, n: int) -> FloatArray:
    """``(n, 7)`` poses from ``a`` (excluded) to ``b`` (included), minimum-jerk in time."""
    s = min_jerk(n)
    xyz = a[4:] + s[:, None] * (b[4:] - a[4:])
    return np.concatenate([slerp(a[:4], b[:4], s), xyz], axis=1)


def _along_z(T: FloatArray, d: float) -> FloatArray:
    """``T`` moved by ``d`` along its own z axis."""
    return compose(T, pose(xyz=(0.0, 0.0, d)))


def _path(waypoints: Sequence[FloatArray], hz: float) -> FloatArray:
    """Concatenated minimum-jerk moves through per-arm waypoints ``[(E, 7), ...]``; segments share their duration."""
    pieces = []
    for a, b in pairwise(waypoints):
        n = max(_segment_steps(a[e], b[e], hz) for e in range(len(a)))
        pieces.append(np.stack([_move(a[e], b[e], n) for e in range(len(a))], axis=1))
    return np.concatenate(pieces, axis=0)


def plan_episode(
    tracker: ArmTracker,
    goals: Sequence[ArmGoal],
    part_ids: Sequence[str],
    T_world_part: FloatArray,
    hz: float,
    *,
    safe_z: float | None = None,
) -> EpisodePlan | Rejection:
    """Roll the IK out along the phases and check every step.

    Args:
        tracker: IK for the robot, on a scene whose obstacle parts are already placed.
        goals: One per active arm.
        part_ids: ``(P,)`` ids of the columns of ``T_world_part``.
        T_world_part: ``(N, P, 7)`` every part's pose over the transport, at ``hz``;
            parts are still before (the first pose) and after (the last).
        hz: Control rate.
        safe_z: Height above every obstacle. When the swing to the lift-over pose
            hits something, it is tried once more with the lift-over at this height.
    """
    result = _rollout(tracker, goals, part_ids, T_world_part, hz, None)
    if isinstance(result, Rejection) and result.phase == APPROACH and safe_z is not None:
        retry = _rollout(tracker, goals, part_ids, T_world_part, hz, safe_z)
        if isinstance(retry, EpisodePlan):
            return retry
    return result


def _rollout(
    tracker: ArmTracker,
    goals: Sequence[ArmGoal],
    part_ids: Sequence[str],
    T_world_part: FloatArray,
    hz: float,
    floor_z: float | None,
) -> EpisodePlan | Rejection:
    robot = tracker.scene.robot
    E = len(robot.arms)
    index = {p: i for i, p in enumerate(part_ids)}
    active = np.zeros(E, bool)
    for g in goals:
        active[g.arm] = True
    tracker.reset()
    home = tracker.tcp()

    def tcp_targets(k: int) -> FloatArray:
        out = home.copy()
        for g in goals:
            out[g.arm] = compose(T_world_part[k, index[g.part]], g.T_part_tcp)
        return out

    grasp, release = tcp_targets(0), tcp_targets(len(T_world_part) - 1)
    pre = grasp.copy()
    hover = grasp.copy()
    post = release.copy()
    lift = release.copy()
    for g in goals:
        pre[g.arm] = _along_z(grasp[g.arm], -PREGRASP_M)
        hover[g.arm] = pre[g.arm].copy()
        hover[g.arm, 6] = max(pre[g.arm, 6], g.clear_z + LIFT_CLEARANCE_M, floor_z or -np.inf)
        post[g.arm] = _along_z(release[g.arm], -PREGRASP_M)
        lift[g.arm] = post[g.arm].copy()
        lift[g.arm, 6] += RETREAT_LIFT_M

    open_widths = [a.width_open for a in robot.arms]
    for g in goals:
        if g.open_width is not None:
            open_widths[g.arm] = g.open_width
    tracker.set_gripper(open_widths)
    q_home = tracker.robot_qpos()
    if not tracker.solve(hover, active):
        # No lift-over pose (a short arm reaching far): swing straight to a pre-grasp pose,
        # backing off less along the approach axis if need be.
        for back in (PREGRASP_M, PREGRASP_M / 2, PREGRASP_M / 4):
            for g in goals:
                pre[g.arm] = _along_z(grasp[g.arm], -back)
            hover = pre.copy()
            tracker.reset()
            tracker.set_gripper(open_widths)
            if tracker.solve(hover, active):
                break
        else:
            return Rejection("unreachable: no IK solution for a pre-grasp pose", APPROACH)
    q_hover = tracker.robot_qpos()
    tracker.set_robot_qpos(q_home)
    arm_cols = robot.joint_index([j for arm in robot.arms for j in arm.joints])
    swing = float(np.max(np.abs(q_hover[arm_cols] - q_home[arm_cols])))
    n_swing = max(
        max(_segment_steps(home[e], hover[e], hz) for e in range(E)),
        round(swing / (JOINT_SPEED_FRACTION * robot.max_joint_velocity) * hz),
    )
    joint_moves = q_home + min_jerk(n_swing)[:, None] * (q_hover - q_home)

    descend = _path([hover, pre, grasp], hz)
    n_grip = max(1, round(GRIP_S * hz))
    transport = np.stack([tcp_targets(k) for k in range(len(T_world_part))])
    retreat = _path([release, post, lift], hz)
    targets = np.concatenate(
        [
            np.repeat(hover[None], n_swing, 0),
            descend,
            np.repeat(grasp[None], n_grip, 0),
            transport[1:],
            np.repeat(release[None], n_grip, 0),
            retreat,
        ]
    )
    n_approach = n_swing + len(descend)
    phase = np.concatenate(
        [
            np.full(n_approach, APPROACH),
            np.full(n_grip, CLOSE),
            np.full(len(transport) - 1, TRANSPORT),
            np.full(n_grip, OPEN),
            np.full(len(retreat), RETREAT),
        ]
    ).astype(np.uint8)
    ramp = min_jerk(n_grip)
    command = np.concatenate(
        [
            np.zeros(n_approach),
            ramp,
            np.ones(len(transport) - 1),
            1.0 - ramp,
            np.zeros(len(retreat)),
        ]
    )
    part_k = np.concatenate(
        [
            np.zeros(n_approach + n_grip, np.int64),
            np.arange(1, len(transport)),
            np.full(n_grip + len(retreat), len(transport) - 1),
        ]
    )
    strict = (phase != APPROACH) & (phase != RETREAT)
    strict[n_approach - 1] = True

    T = len(targets)
    J = len(robot.joint_names)
    qpos = np.zeros((T, J))
    eef = np.zeros((T, E, 7))
    err_m = np.full((T, E), np.nan)
    err_deg = np.full((T, E), np.nan)
    lo = np.array([lim[0] for lim in robot.joint_limits]) - LIMIT_TOL
    hi = np.array([lim[1] for lim in robot.joint_limits]) + LIMIT_TOL
    held = {g.arm: g.width for g in goals}
    for k in range(T):
        c = command[k]
        if k < n_swing:
            tracker.set_robot_qpos(joint_moves[k])
        tracker.set_gripper(
            [w + c * (held[e] - w) if e in held else w for e, w in enumerate(open_widths)]
        )
        if k >= n_swing:
            tracker.step(targets[k], active)
        q = tracker.robot_qpos()
        qpos[k] = q
        eef[k] = tracker.tcp()
        where = f"step {k} ({PHASE_NAMES[phase[k]]})"
        bad = np.flatnonzero((q < lo) | (q > hi))
        if len(bad):
            j = int(bad[0])
            limits = tuple(round(v, 4) for v in robot.joint_limits[j])
            return Rejection(
                f"joint_limit: {robot.joint_names[j]} = {q[j]:.3f} outside {limits} at {where}",
                int(phase[k]),
            )
        hits = tracker.scene.hits(tracker.data)
        if hits:
            return Rejection(f"collision: {hits[0]} at {where}", int(phase[k]))
        if k < n_swing:
            continue
        pos, rot = tracker.errors(targets[k])
        err_m[k, active], err_deg[k, active] = pos[active], rot[active]
        if strict[k]:
            e_pos, e_rot = float(np.max(pos[active])), float(np.max(rot[active]))
            if e_pos > MAX_POS_ERR_M or e_rot > MAX_ROT_ERR_DEG:
                return Rejection(
                    f"ee_error: {1000 * e_pos:.1f} mm / {e_rot:.1f} deg at {where}", int(phase[k])
                )
    return EpisodePlan(
        qpos=qpos,
        gripper=command.astype(np.float32),
        T_world_eef=eef,
        T_world_part=T_world_part[part_k],
        phase=phase,
        ee_error_m=err_m,
        ee_error_deg=err_deg,
    )


def place_obstacles(tracker: ArmTracker, poses: dict[str, FloatArray]) -> None:
    """Put the scene's obstacle parts at their episode poses and refresh the kinematics."""
    tracker.scene.set_parts(tracker.data, poses)
    mujoco.mj_kinematics(tracker.scene.model, tracker.data)
