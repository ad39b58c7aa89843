"""The robot's kinematics as the dataset records it, and MuJoCo forward kinematics over it.

A dataset keeps a :class:`RobotKinematics` (in ``meta/r2r2r.json``) so that
``r2r2r validate`` and the physics check can recompute end-effector poses and
robot-table distances from the stored joints without the planning code:
``T_world_eef = T_world_base * T_base_frame(q) * T_frame_eef`` where
``T_base_frame`` is MuJoCo's pose of ``eef_frames[e]`` (a site or a body) in
the robot model's own world frame. The world is the table frame (z up, table
surface at z = 0).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from ..geometry import as_matrix, compose, from_matrix

Pose7 = tuple[float, float, float, float, float, float, float]
IDENTITY: Pose7 = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
MENAGERIE_PREFIX = "menagerie:"


def _menagerie_root() -> Path | None:
    root = os.environ.get("MENAGERIE_ROOT")
    return Path(root).resolve() if root else None


def portable_mjcf(path: str | Path) -> str:
    """``menagerie:<robot>/<file>`` for a model inside the menagerie, else the absolute path.

    The menagerie form survives moving the dataset to another machine.
    """
    p = Path(path).expanduser().resolve()
    root = _menagerie_root()
    if root is not None and root in p.parents:
        return MENAGERIE_PREFIX + p.relative_to(root).as_posix()
    return str(p)


def resolve_mjcf(ref: str) -> Path:
    """The model file a :func:`portable_mjcf` string names (``MENAGERIE_ROOT`` or mujoco_menagerie)."""
    if not ref.startswith(MENAGERIE_PREFIX):
        return Path(ref)
    rel = Path(ref[len(MENAGERIE_PREFIX) :])
    root = _menagerie_root()
    if root is not None:
        return root / rel
    import mujoco_menagerie

    return Path(mujoco_menagerie.get(rel.parts[0]).path()) / Path(*rel.parts[1:])


@dataclass(frozen=True)
class RobotKinematics:
    """Enough of the robot to recompute its poses from joint positions.

    Attributes:
        mjcf: The robot's MJCF, as :func:`portable_mjcf` writes it.
        eef_frames: Per end-effector, the MuJoCo site (or, failing that, body) name.
        T_frame_eef: Per end-effector, the fixed pose of the end-effector in that frame
            (wxyz_xyz); identity when empty.
        T_world_base: Pose of the robot model's world frame in the table frame (wxyz_xyz).
        base_bodies: Bodies allowed to touch the table (the mounting base); by default the
            first body under the model's world.
    """

    mjcf: str
    eef_frames: tuple[str, ...]
    T_frame_eef: tuple[Pose7, ...] = ()
    T_world_base: Pose7 = IDENTITY
    base_bodies: tuple[str, ...] = field(default=())

    def to_json(self) -> dict[str, object]:
        return {
            "mjcf": self.mjcf,
            "eef_frames": list(self.eef_frames),
            "T_frame_eef": [list(p) for p in self.T_frame_eef],
            "T_world_base": list(self.T_world_base),
            "base_bodies": list(self.base_bodies),
        }

    @staticmethod
    def from_json(d: dict[str, object]) -> RobotKinematics:
        def pose7(v: object) -> Pose7:
            t = tuple(float(x) for x in v)  # type: ignore[union-attr]
            if len(t) != 7:
                raise ValueError("a pose has 7 numbers")
            return t  # type: ignore[return-value]

        return RobotKinematics(
            mjcf=str(d["mjcf"]),
            eef_frames=tuple(str(x) for x in d["eef_frames"]),  # type: ignore[union-attr]
            T_frame_eef=tuple(pose7(p) for p in d.get("T_frame_eef", ())),  # type: ignore[union-attr]
            T_world_base=pose7(d.get("T_world_base", IDENTITY)),
            base_bodies=tuple(str(x) for x in d.get("base_bodies", ())),  # type: ignore[union-attr]
        )


def joint_limits_from_mjcf(
    ref: str, joint_names: tuple[str, ...]
) -> list[tuple[float, float] | None] | None:
    """``(lo, hi)`` per joint (rad or m) read from the MJCF without compiling it; None per
    unlimited joint, None overall when the file is missing."""
    path = resolve_mjcf(ref)
    if not path.is_file():
        return None
    spec = mujoco.MjSpec.from_file(str(path))
    joints = {j.name: j for j in spec.joints}
    out: list[tuple[float, float] | None] = []
    for name in joint_names:
        j = joints.get(name)
        if j is None:
            out.append(None)
            continue
        lo, hi = float(j.range[0]), float(j.range[1])
        limited = j.limited == mujoco.mjtLimited.mjLIMITED_TRUE or (
            j.limited == mujoco.mjtLimited.mjLIMITED_AUTO and spec.compiler.autolimits and lo < hi
        )
        if not limited:
            out.append(None)
            continue
        if spec.compiler.degree and j.type == mujoco.mjtJoint.mjJNT_HINGE:
            lo, hi = np.deg2rad(lo), np.deg2rad(hi)
        out.append((float(lo), float(hi)))
    return out


class ForwardKinematics:
    """MuJoCo forward kinematics and table clearance for one :class:`RobotKinematics`.

    The robot is loaded as is, in its own world frame; poses are then mapped into
    the table frame with ``T_world_base``, and the table is the plane z = 0.
    """

    def __init__(self, kin: RobotKinematics, joint_names: tuple[str, ...]) -> None:
        path = resolve_mjcf(kin.mjcf)
        if not path.is_file():
            raise FileNotFoundError(f"robot model {path} not found")
        self.kin = kin
        self.model = mujoco.MjModel.from_xml_path(str(path))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.empty(len(joint_names), dtype=np.int64)
        for i, name in enumerate(joint_names):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ValueError(f"joint '{name}' is not in robot model {path.name}")
            self._qadr[i] = m.jnt_qposadr[jid]
        self._frames: list[tuple[str, int]] = []
        for name in kin.eef_frames:
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
            if sid >= 0:
                self._frames.append(("site", sid))
                continue
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid < 0:
                raise ValueError(
                    f"end-effector frame '{name}' is neither a site nor a body of {path.name}"
                )
            self._frames.append(("body", bid))
        offsets = kin.T_frame_eef or tuple(IDENTITY for _ in kin.eef_frames)
        if len(offsets) != len(kin.eef_frames):
            raise ValueError("T_frame_eef needs one pose per end-effector frame")
        self._T_frame_eef = np.asarray(offsets, dtype=np.float64)
        self._M_world_base = as_matrix(np.asarray(kin.T_world_base, dtype=np.float64))

    @cached_property
    def _collision_geoms(self) -> np.ndarray:
        """Robot geoms that collide (contype/conaffinity set), except those of the base bodies."""
        m = self.model
        base = set(self.kin.base_bodies)
        if not base:
            roots = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
            base = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, roots[0])} if roots else set()
        base_ids = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in base}
        keep = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] != 0
            and m.geom_bodyid[g] not in base_ids
            and (m.geom_contype[g] or m.geom_conaffinity[g])
        ]
        return np.asarray(keep, dtype=np.int64)

    def _set(self, q: npt.ArrayLike) -> None:
        self.data.qpos[self._qadr] = np.asarray(q, dtype=np.float64)
        mujoco.mj_kinematics(self.model, self.data)

    def eef_poses(self, qpos: npt.ArrayLike) -> np.ndarray:
        """``(T, E, 7)`` end-effector poses in the table frame for ``(T, J)`` joint positions."""
        q = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
        out = np.empty((q.shape[0], len(self._frames), 7))
        M = np.eye(4)
        for t in range(q.shape[0]):
            self._set(q[t])
            for e, (kind, idx) in enumerate(self._frames):
                if kind == "site":
                    M[:3, :3] = self.data.site_xmat[idx].reshape(3, 3)
                    M[:3, 3] = self.data.site_xpos[idx]
                else:
                    M[:3, :3] = self.data.xmat[idx].reshape(3, 3)
                    M[:3, 3] = self.data.xpos[idx]
                out[t, e] = from_matrix(self._M_world_base @ M)
        return compose(out, self._T_frame_eef[None])

    def body_positions(self, qpos: npt.ArrayLike) -> np.ndarray:
        """``(T, B, 3)`` the origins of every robot body (world body excluded), table frame, m."""
        q = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
        R, t = self._M_world_base[:3, :3], self._M_world_base[:3, 3]
        out = np.empty((q.shape[0], self.model.nbody - 1, 3))
        for i in range(q.shape[0]):
            self._set(q[i])
            out[i] = self.data.xpos[1:] @ R.T + t
        return out

    def table_clearance(self, qpos: npt.ArrayLike) -> np.ndarray:
        """``(T,)`` lowest signed height (m) of any robot collision geom above the table plane.

        Negative means the robot is inside the table. Uses the geom's support point
        along -z (exact for boxes, spheres, capsules, cylinders and convex meshes).
        """
        q = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
        m, d = self.model, self.data
        geoms = self._collision_geoms
        out = np.full(q.shape[0], np.inf)
        if len(geoms) == 0:
            return out
        R_wb = self._M_world_base[:3, :3]
        t_wb = self._M_world_base[:3, 3]
        down_model = R_wb.T @ np.array([0.0, 0.0, -1.0])
        for t in range(q.shape[0]):
            self._set(q[t])
            lowest = np.inf
            for g in geoms:
                R = d.geom_xmat[g].reshape(3, 3)
                p = _support(m, int(g), R.T @ down_model)
                z = float((R_wb @ (d.geom_xpos[g] + R @ p) + t_wb)[2])
                lowest = min(lowest, z)
            out[t] = lowest
        return out


def _support(m: mujoco.MjModel, g: int, direction: np.ndarray) -> np.ndarray:
    """Point of geom ``g`` (in its own frame) furthest along ``direction`` (geom frame)."""
    size = m.geom_size[g]
    kind = m.geom_type[g]
    n = direction / max(np.linalg.norm(direction), 1e-12)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return n * size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return np.array([0.0, 0.0, np.sign(n[2]) * size[1]]) + n * size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        radial = np.array([n[0], n[1], 0.0])
        r = np.linalg.norm(radial)
        radial = radial / r * size[0] if r > 1e-12 else radial
        return radial + np.array([0.0, 0.0, np.sign(n[2]) * size[1]])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return np.sign(n) * size[:3]
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        s = size[:3]
        v = s * s * n
        return v / max(np.sqrt(np.sum(s * s * n * n)), 1e-12)
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mid = m.geom_dataid[g]
        start, count = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        verts = m.mesh_vert[start : start + count]
        return verts[int(np.argmax(verts @ n))].astype(np.float64)
    return np.zeros(3)
