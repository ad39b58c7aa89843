"""Differential IK with mink on a minimal MuJoCo model, and the collision queries on it.

:class:`IkScene` compiles, once per stage run, the robot's kinematic model
(collision geoms only; no actuators, tendons or equality constraints) placed at
``T_world_base``, a table box whose top is the world's z = 0 plane, and every
part that no hand grasps as a mocap body. Concave parts are split into convex
pieces (connected components, or greedy boxes over a voxelisation) because
MuJoCo collides meshes as their convex hulls. Collision bits: each arm collides
with the table, the obstacles and the other arm, never with itself or the base.

:class:`ArmTracker` follows one TCP target per arm with mink: a frame task per
arm, a low-weight posture task towards home, configuration and velocity limits,
solved with daqp in a few sub-steps per control step. Gripper joints are set
directly, not solved for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np
import numpy.typing as npt
import trimesh
from mink import get_subtree_geom_ids
from scipy.spatial.transform import Rotation

from ..geometry import from_matrix
from .robots import RobotSpec, robot_mjspec

FloatArray = npt.NDArray[np.float64]
SOLVER = "daqp"
SUBSTEPS = 4
POS_TOL_M, ROT_TOL_RAD = 2e-4, np.radians(0.1)
PENETRATION_M = 1e-3  # contacts shallower than this are grazing, not hits
TABLE = "r2r2r_table"


@dataclass(frozen=True)
class Box:
    """A box in a part frame: ``centre``, ``half`` sizes (m) and orientation ``quat`` (wxyz)."""

    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class Hull:
    """A convex piece given by its vertices ``(V, 3)`` in a part frame."""

    vertices: FloatArray


def _voxel_boxes(mesh: trimesh.Trimesh) -> list[Box]:
    """Greedy boxes covering a voxelisation of ``mesh`` (filled when it is closed)."""
    pitch = float(np.clip(mesh.extents.max() / 16, 0.005, 0.02))
    vox = mesh.voxelized(pitch)
    if vox is None:
        return []
    if mesh.is_watertight:
        vox = vox.fill()
    todo = np.array(vox.matrix, bool)
    origin = np.asarray(vox.transform, np.float64)[:3, 3]
    scale = np.diag(np.asarray(vox.transform, np.float64))[:3]
    boxes = []
    nx, ny, nz = todo.shape
    for i, j, k in np.argwhere(todo):
        if not todo[i, j, k]:
            continue
        i2 = i
        while i2 + 1 < nx and todo[i2 + 1, j, k]:
            i2 += 1
        j2 = j
        while j2 + 1 < ny and todo[i : i2 + 1, j2 + 1, k].all():
            j2 += 1
        k2 = k
        while k2 + 1 < nz and todo[i : i2 + 1, j : j2 + 1, k2 + 1].all():
            k2 += 1
        todo[i : i2 + 1, j : j2 + 1, k : k2 + 1] = False
        lo, hi = np.array([i, j, k]), np.array([i2, j2, k2])
        centre = origin + scale * (lo + hi) / 2
        half = scale * (hi - lo + 1) / 2
        boxes.append(Box(_xyz(centre), _xyz(half)))
    return boxes


def convex_pieces(
    mesh: trimesh.Trimesh, *, concavity: float = 0.75, max_components: int = 32
) -> list[Box | Hull]:
    """Split a part's mesh into convex pieces for MuJoCo's collision.

    A connected component whose volume fills at least ``concavity`` of its hull is
    kept as its hull; a more concave one (or a mesh of too many fragments) is
    covered by voxel boxes.
    """
    parts = mesh.split(only_watertight=False) if len(mesh.faces) else []
    if len(parts) > max_components:
        return list(_voxel_boxes(mesh))
    out: list[Box | Hull] = []
    for comp in parts:
        if len(comp.vertices) < 3:
            continue
        hull = comp.convex_hull
        if hull.volume < 1e-9 or comp.extents.min() < 0.002:  # flat: a thin oriented box
            out.append(_thin_box(comp))
        elif comp.is_volume and abs(comp.volume) < concavity * hull.volume:
            out.extend(_voxel_boxes(comp))
        else:
            out.append(Hull(np.asarray(hull.vertices, np.float64)))
    return out


def _thin_box(mesh: trimesh.Trimesh) -> Box:
    obb = mesh.bounding_box_oriented
    T = np.asarray(obb.primitive.transform, np.float64)
    half = np.maximum(np.asarray(obb.primitive.extents, np.float64) / 2, 0.001)
    q = from_matrix(T)
    return Box(_xyz(T[:3, 3]), _xyz(half), (float(q[0]), float(q[1]), float(q[2]), float(q[3])))


def _xyz(v: npt.ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(v, np.float64)
    return float(a[0]), float(a[1]), float(a[2])


@dataclass(frozen=True)
class Hit:
    """A collision: the robot body that hit and what it hit (``"table"``, a part id, or another arm)."""

    robot_body: str
    other: str

    def __str__(self) -> str:
        return f"{self.robot_body} hits {self.other}"


class IkScene:
    """The IK's MuJoCo model: robot (collision geoms), table, obstacle parts as mocap bodies.

    Args:
        robot: The robot.
        T_world_base: ``(7,)`` where its base stands.
        obstacles: ``{part id: convex pieces in the part frame}`` (see :func:`convex_pieces`).
    """

    def __init__(
        self,
        robot: RobotSpec,
        T_world_base: npt.ArrayLike,
        obstacles: Mapping[str, Sequence[Box | Hull]],
    ) -> None:
        self.robot = robot
        spec = robot_mjspec(robot, T_world_base=T_world_base, visual=False)
        spec.worldbody.add_geom(
            name=TABLE, type=mujoco.mjtGeom.mjGEOM_BOX, size=[3.0, 3.0, 0.05], pos=[0.0, 0.0, -0.05]
        )
        self.obstacle_ids = list(obstacles)
        for n, (pid, pieces) in enumerate(obstacles.items()):
            body = spec.worldbody.add_body(name=f"r2r2r_part_{n}", mocap=True)
            for k, piece in enumerate(pieces):
                if isinstance(piece, Box):
                    body.add_geom(
                        type=mujoco.mjtGeom.mjGEOM_BOX,
                        size=piece.half,
                        pos=piece.centre,
                        quat=piece.quat,
                    )
                else:
                    mesh = spec.add_mesh(
                        name=f"r2r2r_part_{n}_{k}",
                        uservert=piece.vertices.astype(np.float32).ravel().tolist(),
                    )
                    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name)
            del pid
        self.model = spec.compile()
        m = self.model
        self.joint_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in robot.joint_names])
        self.joint_dof = np.array([m.jnt_dofadr[m.joint(n).id] for n in robot.joint_names])
        self._mocap = [
            int(m.body_mocapid[m.body(f"r2r2r_part_{n}").id]) for n in range(len(self.obstacle_ids))
        ]
        self._geom_owner: dict[int, str] = {}
        self._arm_bits(robot)

    def _arm_bits(self, robot: RobotSpec) -> None:
        m = self.model
        robot_bits = 0
        arm_geoms: list[set[int]] = []
        for i, arm in enumerate(robot.arms):
            first = m.joint(arm.joints[0]).id
            arm_geoms.append(set(get_subtree_geom_ids(m, int(m.jnt_bodyid[first]))))
            robot_bits |= 1 << i
        base_bit = 1 << len(robot.arms)
        table = m.geom(TABLE).id
        part_bodies = {m.body(f"r2r2r_part_{n}").id: pid for n, pid in enumerate(self.obstacle_ids)}
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            if g == table or body in part_bodies:
                m.geom_contype[g], m.geom_conaffinity[g] = 0, robot_bits
                m.geom_margin[g] = 0.0
                self._geom_owner[g] = "table" if g == table else part_bodies[body]
                continue
            owner = next((i for i, s in enumerate(arm_geoms) if g in s), None)
            if owner is None:
                m.geom_contype[g], m.geom_conaffinity[g] = base_bit, 0
                self._geom_owner[g] = "robot base"
            else:
                m.geom_contype[g] = 1 << owner
                m.geom_conaffinity[g] = robot_bits & ~(1 << owner)
                self._geom_owner[g] = f"arm {robot.arms[owner].name}"
            m.geom_margin[g] = 0.0

    def set_parts(self, data: mujoco.MjData, poses: Mapping[str, npt.ArrayLike]) -> None:
        """Put the obstacle parts at ``{part id: (7,) T_world_part}``."""
        for pid, mid in zip(self.obstacle_ids, self._mocap, strict=True):
            T = np.asarray(poses[pid], np.float64)
            data.mocap_quat[mid] = T[:4]
            data.mocap_pos[mid] = T[4:]

    def hits(self, data: mujoco.MjData) -> list[Hit]:
        """Robot geometry penetrating the table, an obstacle part or the other arm (kinematics must be current)."""
        mujoco.mj_collision(self.model, data)
        n = data.ncon
        if n == 0 or np.all(data.contact.dist[:n] > -PENETRATION_M):
            return []
        out = []
        m = self.model
        for c in data.contact[:n]:
            if c.dist > -PENETRATION_M:
                continue
            a, b = int(c.geom1), int(c.geom2)
            oa, ob = self._geom_owner.get(a, ""), self._geom_owner.get(b, "")
            robot, other = (a, ob) if oa.startswith(("arm", "robot")) else (b, oa)
            out.append(Hit(m.body(int(m.geom_bodyid[robot])).name, other))
        return out


class ArmTracker:
    """mink differential IK for every arm of a robot, on an :class:`IkScene`.

    Args:
        scene: The compiled scene.
        dt: Control period (s).
        posture_cost: Weight of the pull towards home.
    """

    def __init__(self, scene: IkScene, dt: float, *, posture_cost: float = 1e-4) -> None:
        self.scene = scene
        self.dt = dt
        robot = scene.robot
        m = scene.model
        self.config = mink.Configuration(m)
        self.tasks = [
            mink.FrameTask(
                arm.tcp_site, "site", position_cost=1.0, orientation_cost=0.5, lm_damping=1e-6
            )
            for arm in robot.arms
        ]
        self.posture = mink.PostureTask(m, cost=posture_cost)
        home = self.home_qpos()
        self.posture.set_target(home)
        arm_joints = [j for arm in robot.arms for j in arm.joints]
        self.limits = [
            mink.ConfigurationLimit(m),
            mink.VelocityLimit(m, {j: robot.max_joint_velocity for j in arm_joints}),
        ]
        self.arm_dofs = np.array([m.jnt_dofadr[m.joint(j).id] for j in arm_joints])
        self._frozen = np.setdiff1d(np.arange(m.nv), self.arm_dofs)
        self._grip = [
            (
                np.array(
                    [m.jnt_qposadr[m.joint(j).id] for j in arm.gripper_joints], dtype=np.int64
                ),
                arm,
            )
            for arm in robot.arms
        ]
        self._sites = [m.site(arm.tcp_site).id for arm in robot.arms]
        self._step: tuple[float, mink.VelocityLimit] | None = None

    def home_qpos(self) -> FloatArray:
        """Full qpos of the scene model with the robot at home."""
        q = np.array(self.scene.model.qpos0, np.float64)
        q[self.scene.joint_qpos] = self.scene.robot.home
        return q

    @property
    def data(self) -> mujoco.MjData:
        return self.config.data

    def reset(self, q: npt.ArrayLike | None = None) -> None:
        """Start from ``q`` (full scene qpos; home when None)."""
        self.config.update(self.home_qpos() if q is None else np.asarray(q, np.float64))

    def set_gripper(self, widths: Sequence[float]) -> None:
        """Open each arm's jaws to ``widths[i]`` metres (no IK: joints are set)."""
        q = self.config.q.copy()
        for (adr, arm), w in zip(self._grip, widths, strict=True):
            if len(adr):
                q[adr] = arm.gripper_qpos(w)
        self.config.update(q)

    def tcp(self) -> FloatArray:
        """``(E, 7)`` current TCP poses in the world."""
        d = self.data
        out = np.zeros((len(self._sites), 7))
        for i, s in enumerate(self._sites):
            mujoco.mju_mat2Quat(out[i, :4], d.site_xmat[s])
            out[i, 4:] = d.site_xpos[s]
        out[:, :4] *= np.where(out[:, :1] < 0, -1.0, 1.0)
        return out

    def errors(
        self, targets: FloatArray, R_targets: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Per arm TCP position error (m) and rotation error (deg) against ``targets (E, 7)``.

        ``R_targets (E, 3, 3)``, the targets' rotation matrices, may be passed to save the conversion.
        """
        d = self.data
        R_t = (
            Rotation.from_quat(targets[:, :4], scalar_first=True).as_matrix()
            if R_targets is None
            else R_targets
        )
        pos = np.linalg.norm(d.site_xpos[self._sites] - targets[:, 4:], axis=1)
        R_now = d.site_xmat[self._sites].reshape(-1, 3, 3)
        cos = (np.sum(R_now * R_t, axis=(1, 2)) - 1.0) / 2.0
        return pos, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))

    def step(self, targets: FloatArray, active: npt.ArrayLike | None = None) -> None:
        """Advance one control period towards ``targets (E, 7)`` (TCP poses).

        Arms with ``active[i]`` False hold their posture instead of tracking.
        """
        tasks: list[mink.Task] = [self.posture]
        mask = np.ones(len(self.tasks), bool) if active is None else np.asarray(active, bool)
        for i, task in enumerate(self.tasks):
            if mask[i]:
                task.set_target(mink.SE3(np.asarray(targets[i], np.float64)))
                tasks.append(task)
        sub = self.dt / SUBSTEPS
        R_targets = Rotation.from_quat(targets[:, :4], scalar_first=True).as_matrix()
        for _ in range(SUBSTEPS):
            v = mink.solve_ik(self.config, tasks, sub, SOLVER, damping=1e-5, limits=self.limits)
            v[self._frozen] = 0.0
            self.config.integrate_inplace(v, sub)
            pos, rot = self.errors(targets, R_targets)
            if np.all(pos[mask] < POS_TOL_M) and np.all(np.radians(rot[mask]) < ROT_TOL_RAD):
                break

    def solve(
        self,
        targets: FloatArray,
        active: npt.ArrayLike | None = None,
        *,
        iterations: int = 150,
        max_step: float = 0.2,
    ) -> bool:
        """Converge (from the current configuration) onto ``targets (E, 7)``; True when reached.

        Gauss-Newton-like iterations of the same QP, each joint moving at most
        ``max_step`` per iteration, within the configuration limits. Used for the
        lift-over waypoint of the approach and for grasp reachability checks.
        """
        tasks: list[mink.Task] = [self.posture]
        mask = np.ones(len(self.tasks), bool) if active is None else np.asarray(active, bool)
        for i, task in enumerate(self.tasks):
            if mask[i]:
                task.set_target(mink.SE3(np.asarray(targets[i], np.float64)))
                tasks.append(task)
        limits = [self.limits[0], self._step_limit(max_step)]
        for _ in range(iterations):
            v = mink.solve_ik(self.config, tasks, 1.0, SOLVER, damping=1e-4, limits=limits)
            v[self._frozen] = 0.0
            self.config.integrate_inplace(v, 1.0)
            pos, rot = self.errors(targets)
            if np.all(pos[mask] < POS_TOL_M) and np.all(np.radians(rot[mask]) < ROT_TOL_RAD):
                return True
        return False

    def _step_limit(self, max_step: float) -> mink.VelocityLimit:
        if self._step is None or self._step[0] != max_step:
            joints = [j for arm in self.scene.robot.arms for j in arm.joints]
            self._step = (
                max_step,
                mink.VelocityLimit(self.scene.model, {j: max_step for j in joints}),
            )
        return self._step[1]

    def set_robot_qpos(self, q: npt.ArrayLike) -> None:
        """Set the robot's joints (``robot.joint_names`` order) and update the kinematics."""
        full = self.config.q.copy()
        full[self.scene.joint_qpos] = np.asarray(q, np.float64)
        self.config.update(full)

    def robot_qpos(self) -> FloatArray:
        """``(J,)`` the robot's joints in ``robot.joint_names`` order."""
        return self.config.q[self.scene.joint_qpos].copy()
