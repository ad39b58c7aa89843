"""Optional physics check (beyond the paper): does the grasped object really go where the episode says?

R2R2R renders kinematically: the object is glued to the gripper during
transport. This check replays an episode's joint trajectory in MuJoCo with
contacts on: the arm follows the planned joints exactly (driven kinematically),
the gripper squeezes with a force-limited servo while its command is closed, the
grasped part is a free body (default mass and friction, collision shape =
MuJoCo's convex hull of its grasp mesh) resting on the table. The episode
passes when the simulated part ends within tolerance of where the kinematic
episode put it. Off by default (``task.json`` ``generate.physics_check``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import R2R2RError
from ..geometry import from_matrix, rotation_angle_deg
from . import _sidecar as sc
from .action import gripper_joint_names
from .episode import DatasetSpec, RenderedEpisode
from .kinematics import RobotKinematics, resolve_mjcf

Mesh = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class PhysicsSettings:
    """Simulation defaults and what counts as a pass.

    Attributes:
        mass_kg: Mass of the grasped part.
        friction: MuJoCo sliding, torsional and rolling friction of the part.
        timestep_s: Physics step.
        gripper_kp: Position gain of the gripper joints (their force squeezes the part).
        gripper_force: Force limit of each gripper joint (N).
        tolerance_m: Allowed distance between simulated and kinematic final part positions.
        tolerance_deg: Allowed rotation between them.
    """

    mass_kg: float = 0.1
    friction: tuple[float, float, float] = (1.0, 0.01, 0.0001)
    timestep_s: float = 0.002
    gripper_kp: float = 2000.0
    gripper_force: float = 60.0
    tolerance_m: float = 0.02
    tolerance_deg: float = 20.0


@dataclass(frozen=True)
class PhysicsResult:
    """The verdict of one replay.

    Attributes:
        ok: The part ended within tolerance of the kinematic episode.
        final_error_m: Distance between simulated and kinematic final positions.
        final_error_deg: Rotation between them.
        max_error_m: Worst distance over the whole episode.
        message: One line for reports.
    """

    ok: bool
    final_error_m: float
    final_error_deg: float
    max_error_m: float
    message: str

    def to_json(self) -> dict[str, object]:
        return {
            "ok": self.ok,
            "final_error_m": self.final_error_m,
            "final_error_deg": self.final_error_deg,
            "max_error_m": self.max_error_m,
            "message": self.message,
        }


@dataclass(frozen=True)
class PhysicsSummary:
    """Pass rate over many episodes."""

    passed: int
    total: int

    @property
    def rate(self) -> float:
        return self.passed / self.total if self.total else 0.0


def summarise(results: Sequence[PhysicsResult]) -> PhysicsSummary:
    return PhysicsSummary(sum(r.ok for r in results), len(results))


def _closing_targets(
    qpos: np.ndarray, closed: np.ndarray, grip_cols: np.ndarray, limits: np.ndarray
) -> np.ndarray:
    """Per gripper joint, the limit it moves towards when the gripper closes (the squeeze target)."""
    targets = np.empty(len(grip_cols))
    for k, j in enumerate(grip_cols):
        q_open = qpos[~closed, j].mean() if (~closed).any() else qpos[0, j]
        q_closed = qpos[closed, j].mean() if closed.any() else qpos[0, j]
        lo, hi = limits[k]
        targets[k] = lo if q_closed <= q_open else hi
    return targets


def _build_model(
    kin: RobotKinematics,
    joint_names: Sequence[str],
    grip_joints: Sequence[str],
    mesh: Mesh,
    T_world_part0: np.ndarray,
    static_parts: Sequence[tuple[Mesh, np.ndarray]],
    s: PhysicsSettings,
) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.option.timestep = s.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.noslip_iterations = 3
    wb = spec.worldbody
    wb.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[2.0, 2.0, 0.05], pos=[0, 0, -0.05]
    )
    robot = mujoco.MjSpec.from_file(str(resolve_mjcf(kin.mjcf)))
    robot.option.integrator = spec.option.integrator
    for key in list(robot.keys):
        robot.delete(key)
    for act in list(robot.actuators):
        robot.delete(act)
    for body in robot.bodies:
        body.gravcomp = 1.0
    base = np.asarray(kin.T_world_base, dtype=np.float64)
    frame = wb.add_frame(pos=base[4:], quat=base[:4])
    spec.attach(robot, prefix="robot/", frame=frame)
    for name in grip_joints:
        act = spec.add_actuator(name=f"servo/{name}", target=f"robot/{name}")
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=s.gripper_kp, kv=0.05 * s.gripper_kp)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-s.gripper_force, s.gripper_force]
    verts, faces = mesh
    spec.add_mesh(
        name="part",
        uservert=np.asarray(verts, np.float64).ravel(),
        userface=np.asarray(faces, np.int32).ravel(),
    )
    body = wb.add_body(name="part", pos=T_world_part0[4:], quat=T_world_part0[:4])
    body.add_freejoint(name="part")
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname="part",
        mass=s.mass_kg,
        friction=list(s.friction),
        condim=6,
        solref=[0.005, 1.0],
    )
    for k, (m, T) in enumerate(static_parts):
        spec.add_mesh(
            name=f"static{k}",
            uservert=np.asarray(m[0], np.float64).ravel(),
            userface=np.asarray(m[1], np.int32).ravel(),
        )
        wb.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"static{k}", pos=T[4:], quat=T[:4])
    return spec.compile()


def replay(
    *,
    qpos: np.ndarray,
    gripper: np.ndarray,
    T_world_part: np.ndarray,
    part_ids: Sequence[str],
    grasped: str,
    fps: float,
    kinematics: RobotKinematics,
    joint_names: Sequence[str],
    gripper_joints: Sequence[str],
    meshes: dict[str, Mesh],
    settings: PhysicsSettings | None = None,
) -> PhysicsResult:
    """Replay one episode with physics and compare the grasped part's path to the kinematic one.

    Args:
        qpos: ``(T, J)`` planned joint positions.
        gripper: ``(T,)`` or ``(T, E)`` gripper command, 0 open .. 1 closed.
        T_world_part: ``(T, P, 7)`` kinematic part poses (wxyz_xyz, table frame).
        part_ids: Part ids in ``T_world_part`` order.
        grasped: The part the gripper carries (simulated as a free body).
        meshes: Part id -> (vertices (N, 3), triangles (M, 3)) in the part frame;
            other parts with a mesh become fixed obstacles at their first pose.
    """
    s = settings or PhysicsSettings()
    if grasped not in meshes:
        raise ValueError(f"no mesh for the grasped part '{grasped}'")
    p = list(part_ids).index(grasped)
    qpos = np.asarray(qpos, dtype=np.float64)
    closed = np.asarray(gripper).reshape(len(qpos), -1).max(axis=1) >= 0.5
    statics = [
        (meshes[pid], np.asarray(T_world_part[0, k], np.float64))
        for k, pid in enumerate(part_ids)
        if pid != grasped and pid in meshes
    ]
    model = _build_model(
        kinematics,
        joint_names,
        gripper_joints,
        meshes[grasped],
        np.asarray(T_world_part[0, p], np.float64),
        statics,
        s,
    )
    data = mujoco.MjData(model)

    def joint(n: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"robot/{n}")

    grip = set(gripper_joints)
    arm_cols = np.array([i for i, n in enumerate(joint_names) if n not in grip], dtype=np.int64)
    grip_cols = np.array([i for i, n in enumerate(joint_names) if n in grip], dtype=np.int64)
    arm_q = np.array(
        [model.jnt_qposadr[joint(str(joint_names[int(i)]))] for i in arm_cols], dtype=np.int64
    )
    arm_v = np.array(
        [model.jnt_dofadr[joint(str(joint_names[int(i)]))] for i in arm_cols], dtype=np.int64
    )
    grip_q = np.array(
        [model.jnt_qposadr[joint(str(joint_names[int(i)]))] for i in grip_cols], dtype=np.int64
    )
    limits = np.array(
        [model.jnt_range[joint(str(joint_names[int(j)]))] for j in grip_cols]
    ).reshape(-1, 2)
    squeeze = _closing_targets(qpos, closed, grip_cols, limits)
    part_adr = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "part")]
    data.qpos[arm_q] = qpos[0, arm_cols]
    data.qpos[grip_q] = qpos[0, grip_cols]
    data.ctrl[:] = qpos[0, grip_cols]
    mujoco.mj_forward(model, data)
    # Let the part settle on the table before the robot moves.
    for _ in range(int(0.2 / s.timestep_s)):
        data.qpos[arm_q] = qpos[0, arm_cols]
        data.qvel[arm_v] = 0.0
        mujoco.mj_step(model, data)
    substeps = max(1, round(1.0 / (fps * s.timestep_s)))
    sim = np.empty((len(qpos), 7))
    sim[0] = _part_pose(data, part_adr)
    for t in range(1, len(qpos)):
        # The arm is driven kinematically along the planned joints (exact replay, velocity
        # from the plan so contacts see the motion); the gripper is a force-limited servo that
        # squeezes towards its closing limit while the command is closed.
        vel = (qpos[t, arm_cols] - qpos[t - 1, arm_cols]) * fps
        data.ctrl[:] = squeeze if closed[t] else qpos[t, grip_cols]
        for k in range(substeps):
            a = (k + 1) / substeps
            data.qpos[arm_q] = (1 - a) * qpos[t - 1, arm_cols] + a * qpos[t, arm_cols]
            data.qvel[arm_v] = vel
            mujoco.mj_step(model, data)
        sim[t] = _part_pose(data, part_adr)
    kin_path = np.asarray(T_world_part[:, p], np.float64)
    err = np.linalg.norm(sim[:, 4:] - kin_path[:, 4:], axis=1)
    final_deg = float(rotation_angle_deg(sim[-1, :4], kin_path[-1, :4]))
    ok = bool(err[-1] <= s.tolerance_m and final_deg <= s.tolerance_deg)
    msg = (
        f"part {grasped} ends {err[-1] * 1e3:.1f} mm / {final_deg:.1f} deg from the kinematic episode"
        + ("" if ok else f" (tolerance {s.tolerance_m * 1e3:.0f} mm / {s.tolerance_deg:.0f} deg)")
    )
    return PhysicsResult(ok, float(err[-1]), final_deg, float(err.max()), msg)


def _part_pose(data: mujoco.MjData, adr: int) -> np.ndarray:
    q = data.qpos[adr : adr + 7]
    M = np.eye(4)
    quat = q[3:7] / np.linalg.norm(q[3:7])
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    M[:3, :3] = mat.reshape(3, 3)
    M[:3, 3] = q[:3]
    return from_matrix(M)


def load_part_meshes(assets_dir: Path) -> dict[str, Mesh]:
    """Grasp meshes of every part in ``assets/parts.json``, keyed by id and by name."""
    import trimesh

    parts = json.loads((assets_dir / "parts.json").read_text())["parts"]
    out: dict[str, Mesh] = {}
    for part in parts:
        rel = part.get("grasp_mesh") or part.get("render_mesh")
        if not rel or part.get("role", "part") != "part":
            continue
        mesh = trimesh.load_mesh(assets_dir / rel, force="mesh")
        value = (np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64))
        out[str(part["id"])] = value
        if part.get("name"):
            out[str(part["name"])] = value
    return out


def _moving_part(T_world_part: np.ndarray) -> int:
    """The part that travels furthest over the episode (the grasped one when none is recorded)."""
    travel = np.linalg.norm(np.diff(np.asarray(T_world_part)[..., 4:], axis=0), axis=-1).sum(axis=0)
    return int(np.argmax(travel))


def check_rendered_episode(
    ep: RenderedEpisode,
    spec: DatasetSpec,
    meshes: dict[str, Mesh],
    settings: PhysicsSettings | None = None,
) -> PhysicsResult:
    """:func:`replay` for one episode about to be written (``spec.kinematics`` is required).

    Raises:
        ValueError: when the spec has no robot model or the grasped part has no mesh.
    """
    if spec.kinematics is None:
        raise ValueError("the physics check needs the robot model (DatasetSpec.kinematics)")
    grasped = next((g for g in ep.grasped if g), None) or ep.part_ids[_moving_part(ep.T_world_part)]
    return replay(
        qpos=ep.qpos,
        gripper=ep.gripper,
        T_world_part=ep.T_world_part,
        part_ids=ep.part_ids,
        grasped=grasped,
        fps=ep.fps,
        kinematics=spec.kinematics,
        joint_names=spec.joint_names,
        gripper_joints=gripper_joint_names(spec),
        meshes=meshes,
        settings=settings,
    )


def check_dataset(
    root: Path | str,
    meshes: dict[str, Mesh],
    *,
    settings: PhysicsSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[int, PhysicsResult]:
    """:func:`replay` for every episode of a dataset written by :class:`DatasetWriter`.

    Returns LeRobot episode index -> result.

    Raises:
        R2R2RError: when the dataset lacks what the replay needs (robot model, part poses).
    """
    from ._lerobot import open_dataset

    root = Path(root)
    record = sc.read_dataset_record(root)
    if record is None or record.kinematics is None:
        raise R2R2RError(
            f"{root} has no robot model in meta/r2r2r.json; the physics check cannot run"
        )
    kin = RobotKinematics.from_json(record.kinematics)
    ds = open_dataset(root)
    hf = ds.hf_dataset.with_format("numpy")
    if "r2r2r.part_poses" not in hf.column_names:
        raise R2R2RError(f"{root} stores no part poses; the physics check cannot run")
    cols = hf.select_columns(
        ["episode_index", "frame_index", "observation.state", "r2r2r.gripper", "r2r2r.part_poses"]
    )[:]
    records = {r.episode_index: r for r in sc.read_episode_records(root)}
    out: dict[int, PhysicsResult] = {}
    episodes = sorted(set(np.asarray(cols["episode_index"]).tolist()))
    for n, e in enumerate(episodes):
        rows = np.flatnonzero(np.asarray(cols["episode_index"]) == e)
        rows = rows[np.argsort(np.asarray(cols["frame_index"])[rows])]
        parts = np.asarray(cols["r2r2r.part_poses"])[rows].reshape(len(rows), -1, 7)
        er = records.get(e)
        grasped = next((g for g in (er.grasped if er else []) if g), None)
        grasped = grasped or record.part_ids[_moving_part(parts)]
        try:
            out[e] = replay(
                qpos=np.asarray(cols["observation.state"])[rows],
                gripper=np.asarray(cols["r2r2r.gripper"])[rows],
                T_world_part=parts,
                part_ids=record.part_ids,
                grasped=grasped,
                fps=float(record.fps),
                kinematics=kin,
                joint_names=record.joint_names,
                gripper_joints=record.gripper_joints,
                meshes=meshes,
                settings=settings,
            )
        except ValueError as exc:
            out[e] = PhysicsResult(
                False, float("nan"), float("nan"), float("nan"), f"not checked: {exc}"
            )
        if progress is not None:
            progress(n + 1, len(episodes))
    return out
