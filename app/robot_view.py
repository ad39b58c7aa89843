"""A MuJoCo robot drawn in viser: one frame per body, its visual geoms as meshes, poses from ``mj_kinematics``.

The model comes from ``pipeline.plan.robots`` (menagerie built-ins or a custom
MJCF); this module only turns MuJoCo's compiled geometry into scene nodes and
moves them when the joint values change.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh
import viser

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class _BodyMesh:
    body: int
    vertices: npt.NDArray[np.float32]
    faces: npt.NDArray[np.uint32]
    rgb: tuple[int, int, int]
    opacity: float


def _geom_mesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    kind = int(model.geom_type[g])
    size = model.geom_size[g]
    T = mujoco.mjtGeom
    if kind == T.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        mesh = trimesh.Trimesh(
            model.mesh_vert[v0 : v0 + nv].copy(),
            model.mesh_face[f0 : f0 + nf].copy(),
            process=False,
        )
    elif kind == T.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size)
    elif kind == T.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif kind == T.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=(12, 12))
    elif kind == T.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=16)
    elif kind == T.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
    else:
        return None  # planes, heightfields, SDFs: not part of a robot's look
    M = np.eye(4)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    M[:3, :3] = rot.reshape(3, 3)
    M[:3, 3] = model.geom_pos[g]
    mesh.apply_transform(M)
    return mesh


def visual_geoms(model: mujoco.MjModel) -> list[int]:
    """The geoms that show the robot: menagerie's visual class (group 2) if any, else non-colliding ones, else all."""
    n = model.ngeom
    groups = model.geom_group[:n]
    drawable = [g for g in range(n) if int(model.geom_type[g]) != mujoco.mjtGeom.mjGEOM_PLANE]
    visual = [g for g in drawable if groups[g] == 2]
    if visual:
        return visual
    noncolliding = [
        g for g in drawable if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
    ]
    return noncolliding or drawable


def body_meshes(model: mujoco.MjModel, budget: int = 150_000) -> list[_BodyMesh]:
    """Visual geometry merged per (body, colour), in body frames, decimated to about ``budget`` triangles.

    Menagerie robots carry 100k-400k triangles; a browser (often software
    WebGL) scrubs far better with a fraction of that, and the look is the same.
    """
    merged: dict[tuple[int, tuple[int, int, int], float], list[trimesh.Trimesh]] = {}
    for g in visual_geoms(model):
        mesh = _geom_mesh(model, g)
        if mesh is None:
            continue
        mat = int(model.geom_matid[g])
        rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
        rgb = tuple(round(255 * float(c)) for c in rgba[:3])
        key = (int(model.geom_bodyid[g]), rgb, round(float(rgba[3]), 2))
        merged.setdefault(key, []).append(mesh)  # type: ignore[arg-type]
    out = []
    total = sum(len(m.faces) for ms in merged.values() for m in ms)
    keep = min(1.0, budget / max(total, 1))
    for (body, rgb, alpha), meshes in merged.items():
        mesh = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
        assert isinstance(mesh, trimesh.Trimesh)
        v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32)
        if keep < 1.0 and len(f) > 200:
            import fast_simplification

            v, f = fast_simplification.simplify(v, f, target_reduction=1.0 - keep)[:2]
        out.append(_BodyMesh(body, np.asarray(v, np.float32), np.asarray(f, np.uint32), rgb, alpha))  # type: ignore[arg-type]
    return out


class RobotView:
    """A robot in the scene under ``root``; call :meth:`set_qpos` to move it.

    Args:
        server: The viser server.
        model: Compiled robot model (visual geoms included).
        root: Scene path to put it under.
        joint_names: Column order of the qpos vectors given to :meth:`set_qpos`
            (default: the model's joints in qpos order).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        root: str,
        joint_names: Sequence[str] | None = None,
    ) -> None:
        self.server = server
        self.model = model
        self.data = mujoco.MjData(model)
        self.root = root
        names = (
            list(joint_names)
            if joint_names is not None
            else [model.joint(j).name for j in range(model.njnt)]
        )
        self.qpos_adr = np.array(
            [
                int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)])
                for n in names
            ],
            dtype=np.int64,
        )
        self.frames: dict[int, viser.FrameHandle] = {}
        meshes = body_meshes(model)
        for i, bm in enumerate(meshes):
            if bm.body not in self.frames:
                self.frames[bm.body] = server.scene.add_frame(
                    f"{root}/body_{bm.body}", show_axes=False
                )
            server.scene.add_mesh_simple(
                f"{root}/body_{bm.body}/geom_{i}",
                bm.vertices,
                bm.faces,
                color=bm.rgb,
                opacity=None if bm.opacity >= 0.99 else bm.opacity,
                cast_shadow=False,
                receive_shadow=False,
            )
        self.set_qpos(None)

    def set_qpos(self, q: F64 | None) -> None:
        """Joint values in ``joint_names`` order (None: the model's default pose), then move every body."""
        if q is None:
            self.data.qpos[:] = self.model.qpos0
        else:
            self.data.qpos[self.qpos_adr] = np.asarray(q, np.float64)[: len(self.qpos_adr)]
        mujoco.mj_kinematics(self.model, self.data)
        with self.server.atomic():
            for body, frame in self.frames.items():
                frame.position = self.data.xpos[body]
                frame.wxyz = self.data.xquat[body]

    def body_pose(self, name: str) -> F64:
        """(7,) world pose of a body after the last :meth:`set_qpos`."""
        b = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        return np.concatenate([self.data.xquat[b], self.data.xpos[b]])
