"""The render scene: a MuJoCo model built in code (``mujoco.MjSpec``) from the task.

It holds the robot (its MJCF, visual geoms only, placed at ``T_world_base``), a table, a
"lightbox" background, every object part as a textured mesh on a mocap (kinematic)
body, lights and cameras. Nothing collides and nothing is simulated: per frame the
renderer sets joint positions and mocap poses and runs forward kinematics only.

:class:`SceneConfig` is a small picklable value (paths and numbers) so each worker
process can build its own copy; :func:`build_scene` compiles it into a :class:`Scene`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from ..geometry import poses
from ._preset import PRESETS, Preset
from ._textures import BACKGROUND_TEXTURES, TABLE_TEXTURES, add_texture_material

ROBOT_PREFIX = "robot/"
PART_PREFIX = "part/"
MAX_LIGHTS = 8
"""Lights the model holds; OpenGL's fixed pipeline lights at most eight at once."""

FLOOR_Z = -0.76
"""The lightbox floor: a table top is about 0.76 m above the floor."""

Pose7 = tuple[float, float, float, float, float, float, float]

# OpenCV camera (x right, y down, z forward) -> MuJoCo camera (x right, y up, looks along -z).
_CV_TO_MJ = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class PartVisual:
    """One object part: a textured mesh in the part frame (metres).

    Attributes:
        id: Part id (``assets/parts.json``); the mocap body is ``part/<id>``.
        mesh: OBJ file to draw (a decimated copy when the preset asks for one).
        texture: PNG texture, or None for a plain grey part.
    """

    id: str
    mesh: str
    texture: str | None = None


@dataclass(frozen=True)
class CameraSpec:
    """One rendered camera.

    Attributes:
        name: Camera name (the dataset's ``observation.images.<name>``).
        T_cam: Pose of the camera, OpenCV convention: ``T_world_cam`` for an exterior
            camera, ``T_body_cam`` (relative to the first end-effector body) for a wrist one.
        fovy_deg: Vertical field of view in degrees.
        wrist: Mounted on the robot's end-effector body instead of the world.
    """

    name: str
    T_cam: Pose7
    fovy_deg: float = 55.0
    wrist: bool = False


@dataclass(frozen=True)
class SceneConfig:
    """Everything needed to build the scene, as plain values (picklable, hashable).

    Attributes:
        robot_mjcf: The robot's MJCF file.
        T_world_base: Robot base pose on the table, wxyz_xyz.
        ee_bodies: Robot bodies carrying each end-effector (unprefixed names).
        robot_meshes: ``(mesh name, file)`` replacements for robot visual meshes (LOD copies).
        parts: The object parts.
        cameras: Rendered cameras, in dataset order.
        width: Image width in pixels.
        height: Image height in pixels.
        centre: ``(3,)`` the middle of the work area (lights aim at it), world frame.
        table_min: ``(x, y)`` table corner with the smallest coordinates.
        table_max: ``(x, y)`` the opposite corner.
        n_lights: Lights in the model (randomisation switches them on and off).
        preset: Render quality preset.
    """

    robot_mjcf: str
    T_world_base: Pose7
    ee_bodies: tuple[str, ...]
    robot_meshes: tuple[tuple[str, str], ...]
    parts: tuple[PartVisual, ...]
    cameras: tuple[CameraSpec, ...]
    width: int = 224
    height: int = 224
    centre: tuple[float, float, float] = (0.0, 0.0, 0.05)
    table_min: tuple[float, float] = (-0.9, -0.6)
    table_max: tuple[float, float] = (0.6, 0.6)
    n_lights: int = 3
    preset: Preset = PRESETS["default"]


def opencv_to_mujoco(T_cam: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """An OpenCV camera pose as MuJoCo camera ``(pos (3,), quat wxyz (4,))``."""
    M = poses.as_matrix(T_cam)
    M[:3, :3] = M[:3, :3] @ _CV_TO_MJ
    T = poses.from_matrix(M)
    return T[4:], T[:4]


def mujoco_to_opencv(pos: npt.ArrayLike, quat: npt.ArrayLike) -> np.ndarray:
    """A MuJoCo camera ``(pos, quat)`` as an OpenCV pose (inverse of :func:`opencv_to_mujoco`)."""
    M = poses.as_matrix(poses.pose(quat, pos))
    M[:3, :3] = M[:3, :3] @ _CV_TO_MJ
    return poses.from_matrix(M)


class Scene:
    """A compiled scene and the indices the renderer writes into every frame.

    Attributes:
        config: What it was built from.
        model: The compiled ``MjModel`` (randomisation edits lights, cameras, materials).
        data: Its ``MjData``.
        joint_qpos: Robot joint name (unprefixed) -> ``qpos`` address.
        joint_range: Robot joint name -> ``(lo, hi)``.
        hinge_joints: Robot joints that are hinges (arm joints; slides are fingers).
        mocap: Part id -> mocap index.
        camera_ids: Camera name -> camera id, in dataset order.
        exterior: Names of the world-fixed cameras.
        light_ids: The model's lights.
        table_geom: The table top's geom id.
        background_geoms: The lightbox's geom ids.
        table_materials: Material id per entry of ``TABLE_TEXTURES``.
        background_materials: Material id per entry of ``BACKGROUND_TEXTURES``.
        ee_body_ids: Body id per end-effector.
    """

    def __init__(self, config: SceneConfig, model: mujoco.MjModel) -> None:
        self.config = config
        self.model = model
        self.data = mujoco.MjData(model)
        m = model

        def oid(kind: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise KeyError(f"{name} not in the scene")
            return i

        self.joint_qpos: dict[str, int] = {}
        self.joint_range: dict[str, tuple[float, float]] = {}
        self.hinge_joints: set[str] = set()
        for j in range(m.njnt):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
            if not name.startswith(ROBOT_PREFIX):
                continue
            short = name[len(ROBOT_PREFIX) :]
            self.joint_qpos[short] = int(m.jnt_qposadr[j])
            lo, hi = m.jnt_range[j]
            self.joint_range[short] = (
                (float(lo), float(hi)) if m.jnt_limited[j] else (-np.inf, np.inf)
            )
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                self.hinge_joints.add(short)
        self.mocap = {
            p.id: int(m.body_mocapid[oid(mujoco.mjtObj.mjOBJ_BODY, PART_PREFIX + p.id)])
            for p in config.parts
        }
        self.camera_ids = {
            c.name: oid(
                mujoco.mjtObj.mjOBJ_CAMERA, (ROBOT_PREFIX if c.wrist else "") + f"cam/{c.name}"
            )
            for c in config.cameras
        }
        self.exterior = tuple(c.name for c in config.cameras if not c.wrist)
        self.light_ids = tuple(
            oid(mujoco.mjtObj.mjOBJ_LIGHT, f"light{i}") for i in range(config.n_lights)
        )
        self.table_geom = oid(mujoco.mjtObj.mjOBJ_GEOM, "table")
        self.background_geoms = tuple(
            oid(mujoco.mjtObj.mjOBJ_GEOM, f"lightbox/{w}")
            for w in ("floor", "north", "south", "east", "west")
        )
        self.table_materials = tuple(
            oid(mujoco.mjtObj.mjOBJ_MATERIAL, t.name) for t in TABLE_TEXTURES
        )
        self.background_materials = tuple(
            oid(mujoco.mjtObj.mjOBJ_MATERIAL, t.name) for t in BACKGROUND_TEXTURES
        )
        self.ee_body_ids = tuple(
            oid(mujoco.mjtObj.mjOBJ_BODY, ROBOT_PREFIX + b) for b in config.ee_bodies
        )
        # The robot's root bodies relative to its base, so an episode may move the base.
        self._roots = [
            b for b in range(1, m.nbody)
            if m.body_parentid[b] == 0 and (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(ROBOT_PREFIX)
        ]  # fmt: skip
        T_base_world = poses.invert(config.T_world_base)
        self._T_base_root = [
            poses.compose(T_base_world, np.concatenate([m.body_quat[b], m.body_pos[b]]))
            for b in self._roots
        ]
        self.T_world_base = np.asarray(config.T_world_base, np.float64)

    def set_base(self, T_world_base: npt.ArrayLike) -> None:
        """Place the robot's base (``(7,)`` wxyz_xyz) for the frames that follow."""
        T = np.asarray(T_world_base, np.float64)
        for b, T_base_root in zip(self._roots, self._T_base_root, strict=True):
            T_world_root = poses.compose(T, T_base_root)
            self.model.body_quat[b] = T_world_root[:4]
            self.model.body_pos[b] = T_world_root[4:]
        self.T_world_base = T

    def qpos_addresses(self, joint_names: tuple[str, ...]) -> np.ndarray:
        """``qpos`` address of each named robot joint.

        Raises:
            KeyError: naming a joint the robot model does not have.
        """
        missing = [n for n in joint_names if n not in self.joint_qpos]
        if missing:
            raise KeyError(f"robot model has no joint(s) {missing}")
        return np.array([self.joint_qpos[n] for n in joint_names], dtype=np.int64)

    def set_frame(
        self,
        qpos_adr: np.ndarray,
        qpos: np.ndarray,
        T_world_part: np.ndarray,
        part_ids: tuple[str, ...],
    ) -> None:
        """Pose the robot and the parts, then run forward kinematics (no dynamics).

        Args:
            qpos_adr: ``(J,)`` from :meth:`qpos_addresses`.
            qpos: ``(J,)`` joint positions.
            T_world_part: ``(P, 7)`` part poses, wxyz_xyz.
            part_ids: The parts, in ``T_world_part`` order.
        """
        d = self.data
        d.qpos[qpos_adr] = qpos
        for k, pid in enumerate(part_ids):
            i = self.mocap.get(pid)
            if i is not None:
                d.mocap_quat[i] = T_world_part[k, :4]
                d.mocap_pos[i] = T_world_part[k, 4:]
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)

    def body_pose(self, body_id: int) -> np.ndarray:
        """``(7,)`` world pose of a body after :meth:`set_frame`."""
        return np.concatenate([self.data.xquat[body_id], self.data.xpos[body_id]])


def _absolute(path: str, base: Path) -> str:
    p = Path(path)
    return str(p if p.is_absolute() else (base / p).resolve())


def _robot_spec(config: SceneConfig) -> mujoco.MjSpec:
    """The robot's MJCF with only what is drawn: visual geoms and their meshes."""
    robot = mujoco.MjSpec.from_file(config.robot_mjcf)
    base = Path(robot.modelfiledir)
    meshdir = base / (robot.meshdir or "")
    texdir = base / (robot.texturedir or "")
    for geom in list(robot.geoms):
        if geom.contype != 0 or geom.conaffinity != 0 or geom.group == 3:
            robot.delete(geom)
    used = {g.meshname for g in robot.geoms}
    for mesh in list(robot.meshes):
        if mesh.name not in used:
            robot.delete(mesh)
    robot.option.integrator = mujoco.MjSpec().option.integrator  # nothing is simulated
    for light in list(robot.lights):
        robot.delete(light)
    for key in list(robot.keys):
        robot.delete(key)
    # Absolute paths so the meshes resolve once attached into a spec with another folder.
    replace = dict(config.robot_meshes)
    for mesh in robot.meshes:
        mesh.file = replace.get(mesh.name, _absolute(mesh.file, meshdir))
    for tex in robot.textures:
        if tex.file:
            tex.file = _absolute(tex.file, texdir)
    for cam in config.cameras:
        if cam.wrist:
            body = robot.body(config.ee_bodies[0])
            pos, quat = opencv_to_mujoco(cam.T_cam)
            body.add_camera(
                name=f"cam/{cam.name}", pos=pos.tolist(), quat=quat.tolist(), fovy=cam.fovy_deg
            )
    return robot


def build_spec(config: SceneConfig) -> mujoco.MjSpec:
    """The whole scene as an uncompiled ``MjSpec`` (inspect it or save it with ``to_xml``)."""
    spec = mujoco.MjSpec()
    spec.modelname = "r2r2r_render"
    vis = spec.visual
    vis.global_.offwidth = max(config.width, 32)
    vis.global_.offheight = max(config.height, 32)
    vis.quality.offsamples = config.preset.msaa_samples
    vis.quality.shadowsize = config.preset.shadow_size
    vis.headlight.ambient = [0.25, 0.25, 0.25]
    vis.headlight.diffuse = [0.2, 0.2, 0.2]
    vis.headlight.specular = [0.0, 0.0, 0.0]
    vis.map.znear = 0.005
    vis.map.zfar = 50.0
    spec.stat.extent = 2.0
    spec.stat.center = list(config.centre)

    reflect = 0.08 if config.preset.reflections else 0.0
    for tex in TABLE_TEXTURES:
        add_texture_material(spec, tex, reflectance=reflect)
    for tex in BACKGROUND_TEXTURES:
        add_texture_material(spec, tex)
    world = spec.worldbody
    box = mujoco.mjtGeom.mjGEOM_BOX

    # The table: a block from the floor up to z = 0, the world's table surface.
    (x0, y0), (x1, y1) = config.table_min, config.table_max
    half_h = -FLOOR_Z / 2
    world.add_geom(
        name="table", type=box, size=[(x1 - x0) / 2, (y1 - y0) / 2, half_h],
        pos=[(x0 + x1) / 2, (y0 + y1) / 2, -half_h], material=TABLE_TEXTURES[0].name,
        contype=0, conaffinity=0, group=0,
    )  # fmt: skip
    # The lightbox: floor and four walls around the work area.
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half, height, t = 2.5, 3.0, 0.02
    walls = {
        "floor": ([half, half, t], [cx, cy, FLOOR_Z - t]),
        "north": ([half, t, height / 2], [cx, cy + half, FLOOR_Z + height / 2]),
        "south": ([half, t, height / 2], [cx, cy - half, FLOOR_Z + height / 2]),
        "east": ([t, half, height / 2], [cx + half, cy, FLOOR_Z + height / 2]),
        "west": ([t, half, height / 2], [cx - half, cy, FLOOR_Z + height / 2]),
    }
    for name, (size, pos) in walls.items():
        world.add_geom(
            name=f"lightbox/{name}", type=box, size=size, pos=pos, material=BACKGROUND_TEXTURES[0].name,
            contype=0, conaffinity=0, group=0,
        )  # fmt: skip

    for i in range(config.n_lights):
        light = world.add_light(name=f"light{i}", pos=[0.0, 0.0, 2.0], dir=[0.0, 0.0, -1.0])
        light.type = mujoco.mjtLightType.mjLIGHT_SPOT
        light.cutoff = 80.0
        light.exponent = 1.0
        light.castshadow = bool(config.preset.shadows and i == 0)
        light.active = i < 2

    for cam in config.cameras:
        if not cam.wrist:
            pos, quat = opencv_to_mujoco(cam.T_cam)
            world.add_camera(
                name=f"cam/{cam.name}", pos=pos.tolist(), quat=quat.tolist(), fovy=cam.fovy_deg
            )

    for part in config.parts:
        name = PART_PREFIX + part.id
        # Shell inertia: a scanned part may be an open or flat surface; nothing is simulated.
        spec.add_mesh(
            name=name,
            file=str(Path(part.mesh).resolve()),
            inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,
        )
        mat = spec.add_material(name=name, specular=0.2, shininess=0.2)
        if part.texture:
            spec.add_texture(
                name=name,
                type=mujoco.mjtTexture.mjTEXTURE_2D,
                file=str(Path(part.texture).resolve()),
            )
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
        else:
            mat.rgba = [0.6, 0.6, 0.6, 1.0]
        body = world.add_body(name=name, mocap=True)
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, material=name, contype=0, conaffinity=0, group=1,
        )  # fmt: skip

    T = np.asarray(config.T_world_base, np.float64)
    frame = world.add_frame(pos=T[4:].tolist(), quat=T[:4].tolist())
    spec.attach(_robot_spec(config), prefix=ROBOT_PREFIX, frame=frame)
    return spec


def build_scene(config: SceneConfig) -> Scene:
    """Compile :func:`build_spec` into a :class:`Scene`."""
    return Scene(config, build_spec(config).compile())
