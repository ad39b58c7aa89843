"""Robot descriptions: one frozen :class:`RobotSpec` per robot, whatever its MJCF.

A robot is an MJCF file plus the few facts the planner cannot read from it:
which joints form each arm, which frame is the tool centre point (TCP), which
joints drive each gripper and their open/closed values, a home pose and where
the base stands relative to the workspace. Joint names, order and limits are
read from the model itself. Built-ins come from MuJoCo Menagerie
(``mujoco_menagerie.get(name).path()``, which honours ``MENAGERIE_ROOT``):

=========  ====================  ==========  ======
name       menagerie model       file        arms
=========  ====================  ==========  ======
panda      franka_emika_panda    panda.xml   1
aloha      aloha                 aloha.xml   2 (left, right)
so101      robotstudio_so101     so101.xml   1 (5-DoF arm)
=========  ====================  ==========  ======

Any other MJCF robot is used by giving the same fields in
``task.plan.robot`` (``mjcf`` + ``arms``), see :func:`robot_from_settings`.

API used by the generate stage (kept stable)::

    robot = get_robot("panda")                      # or robot_from_settings(task.plan.robot, ws.root)
    spec = robot_mjspec(robot, T_world_base=T, visual=True)   # mujoco.MjSpec, TCP sites added
    robot.joint_names        # qpos order of the plans' ``qpos (T, J)`` columns
    robot.arms[i].tcp_site   # the site whose pose is ``T_world_eef[:, i]``

``T_world_base`` of an episode is stored in its plan file; attach ``spec`` to
a render scene (``MjSpec.attach``) or compile it as is.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
import numpy.typing as npt

from ..errors import R2R2RError
from ..geometry import as_matrix, from_matrix, pose
from ..task.sections import RobotSettings

Pose7 = tuple[float, float, float, float, float, float, float]
IDENTITY: Pose7 = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
TCP_PREFIX = "r2r2r_tcp_"


@dataclass(frozen=True)
class ArmSpec:
    """One arm and its parallel-jaw gripper.

    Attributes:
        name: ``"arm"`` for single-arm robots, ``"left"``/``"right"`` for bimanual ones.
        joints: Arm joint names (hinge or slide), base to wrist.
        eef_frame: An MJCF site or body next to the gripper.
        eef_frame_type: ``"site"`` or ``"body"``.
        T_frame_tcp: Pose of the TCP in ``eef_frame``. The TCP follows the grasp
            convention of ``docs/frames.md``: origin between the finger pads, z along
            the approach direction, y along the jaw-closing axis.
        gripper_joints: Joints that open and close the jaws (may be empty).
        gripper_open: Their values with the jaws open.
        gripper_closed: Their values with the jaws closed.
        width_open: Jaw opening (m) at ``gripper_open``: the widest graspable part.
        width_closed: Jaw opening (m) at ``gripper_closed``; the joints are linear in between.
        jaw_offset: Where the TCP sits across the jaws, as a fraction of the grasp width
            from the contacts' midpoint towards the -y jaw: 0 when both jaws move
            (symmetric), 0.5 when the -y jaw is fixed and the TCP is on its face.
    """

    name: str
    joints: tuple[str, ...]
    eef_frame: str
    eef_frame_type: Literal["site", "body"] = "site"
    T_frame_tcp: Pose7 = IDENTITY
    gripper_joints: tuple[str, ...] = ()
    gripper_open: tuple[float, ...] = ()
    gripper_closed: tuple[float, ...] = ()
    width_open: float = 0.08
    width_closed: float = 0.0
    jaw_offset: float = 0.0

    @property
    def tcp_site(self) -> str:
        """Name of the TCP site :func:`robot_mjspec` adds to the model."""
        return f"{TCP_PREFIX}{self.name}"

    def gripper_qpos(self, width: float) -> npt.NDArray[np.float64]:
        """Gripper joint values that open the jaws to ``width`` metres (clipped to the stroke)."""
        span = self.width_open - self.width_closed
        s = (
            1.0
            if abs(span) < 1e-9
            else float(np.clip((width - self.width_closed) / span, 0.0, 1.0))
        )
        closed = np.asarray(self.gripper_closed, np.float64)
        return closed + s * (np.asarray(self.gripper_open, np.float64) - closed)


@dataclass(frozen=True)
class RobotSpec:
    """Everything the planner and the renderer need to know about one robot.

    Attributes:
        name: Registry name (``panda``) or the user's label for a custom robot.
        mjcf: The robot's MJCF file (robot only: no floor, no table).
        arms: One entry per arm; bimanual robots have two.
        joint_names: Every hinge/slide joint of the model in qpos order (gripper joints included).
        joint_limits: ``(J, 2)`` lower/upper limits from the model (``-inf, inf`` when unlimited).
        home: ``(J,)`` home configuration, in ``joint_names`` order.
        T_center_base: Default base pose relative to the *workspace centre*: a frame on the
            table under the middle of the demo's motion whose -x axis points to where the
            person stood. ``task.plan.robot.T_world_base`` overrides it.
        max_joint_velocity: Joint speed limit (rad/s or m/s) used by the IK.
        approach_tilt: Grasps are preferred that approach straight down, tilted this much
            (tan of the angle) away from the arm's base: 0 for arms that reach well from
            above, more for small 5-DoF arms whose wrist cannot point down far out.
        tcp_mounts: Per arm, the body that carries its TCP site and ``T_body_tcp``
            (read from the compiled model, so any orientation syntax of the MJCF works).
    """

    name: str
    mjcf: Path
    arms: tuple[ArmSpec, ...]
    joint_names: tuple[str, ...]
    joint_limits: tuple[tuple[float, float], ...]
    home: tuple[float, ...]
    T_center_base: Pose7 = IDENTITY
    max_joint_velocity: float = 2.0
    approach_tilt: float = 0.0
    tcp_mounts: tuple[tuple[str, Pose7], ...] = ()

    @property
    def bimanual(self) -> bool:
        return len(self.arms) > 1

    def joint_index(self, names: Sequence[str]) -> npt.NDArray[np.int64]:
        """Column indices of ``names`` in :attr:`joint_names`."""
        lookup = {n: i for i, n in enumerate(self.joint_names)}
        return np.array([lookup[n] for n in names], dtype=np.int64)


@dataclass(frozen=True)
class _Builtin:
    menagerie: str
    file: str
    arms: tuple[ArmSpec, ...]
    home_key: str | None
    home: tuple[float, ...] | None
    T_center_base: Pose7
    max_joint_velocity: float
    approach_tilt: float = 0.0


def _rot_pose(axis: Sequence[float], deg: float, xyz: Sequence[float] = (0.0, 0.0, 0.0)) -> Pose7:
    half = np.radians(deg) / 2
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    q = np.concatenate([[np.cos(half)], np.sin(half) * a])
    return tuple(float(v) for v in pose(q, xyz))  # type: ignore[return-value]


def _matrix_pose(R: Sequence[Sequence[float]], xyz: Sequence[float] = (0.0, 0.0, 0.0)) -> Pose7:
    M = np.eye(4)
    M[:3, :3] = np.asarray(R, np.float64)
    M[:3, 3] = xyz
    return tuple(float(v) for v in from_matrix(M))  # type: ignore[return-value]


def _aloha_arm(side: str) -> ArmSpec:
    # The menagerie site "<side>/gripper" has x along the fingers and y along their travel;
    # the pads sit 13 mm beyond it. Pads touch at finger q = 7.7 mm; width = 2 (q - 7.7 mm).
    return ArmSpec(
        name=side,
        joints=tuple(
            f"{side}/{j}"
            for j in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
        ),
        eef_frame=f"{side}/gripper",
        eef_frame_type="site",
        T_frame_tcp=_matrix_pose([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], (0.013, 0.0, 0.0)),
        gripper_joints=(f"{side}/left_finger", f"{side}/right_finger"),
        gripper_open=(0.037, 0.037),
        gripper_closed=(0.0077, 0.0077),
        width_open=0.0586,
        width_closed=0.0,
    )


BUILTIN: dict[str, _Builtin] = {
    "panda": _Builtin(
        menagerie="franka_emika_panda",
        file="panda.xml",
        arms=(
            ArmSpec(
                name="arm",
                joints=tuple(f"joint{i}" for i in range(1, 8)),
                eef_frame="hand",
                eef_frame_type="body",
                T_frame_tcp=(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1034),
                gripper_joints=("finger_joint1", "finger_joint2"),
                gripper_open=(0.04, 0.04),
                gripper_closed=(0.0, 0.0),
                width_open=0.08,
                width_closed=0.0,
            ),
        ),
        home_key="home",
        home=None,
        T_center_base=(1.0, 0.0, 0.0, 0.0, -0.55, 0.0, 0.0),
        max_joint_velocity=2.0,
    ),
    "aloha": _Builtin(
        menagerie="aloha",
        file="aloha.xml",
        arms=(_aloha_arm("left"), _aloha_arm("right")),
        home_key="neutral_pose",
        home=None,
        # ALOHA's own frame has the operator at -y; turn it so they stand at -x.
        T_center_base=_rot_pose((0, 0, 1), -90.0, (0.05, 0.0, 0.0)),
        max_joint_velocity=2.0,
    ),
    "so101": _Builtin(
        menagerie="robotstudio_so101",
        file="so101.xml",
        arms=(
            ArmSpec(
                name="arm",
                joints=("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"),
                # "gripperframe": x along the jaws, z across them. Only one jaw moves, so the
                # TCP is on the fixed jaw's inner face (jaw_offset 0.5).
                eef_frame="gripperframe",
                eef_frame_type="site",
                T_frame_tcp=_matrix_pose([[0, 0, 1], [1, 0, 0], [0, 1, 0]], (-0.01, 0.0, -0.019)),
                gripper_joints=("gripper",),
                gripper_open=(0.6,),
                gripper_closed=(-0.17,),
                width_open=0.062,
                width_closed=0.003,
                jaw_offset=0.5,
            ),
        ),
        home_key=None,
        home=(0.0, -1.2, 1.0, 1.3, 0.0, 0.0),
        T_center_base=(1.0, 0.0, 0.0, 0.0, -0.2, 0.0, 0.0),
        max_joint_velocity=3.0,
    ),
}
ALIASES = {b.menagerie: name for name, b in BUILTIN.items()}


def robot_names() -> list[str]:
    """Names :func:`get_robot` knows."""
    return sorted(BUILTIN)


def _menagerie_path(model: str) -> Path:
    import mujoco_menagerie

    try:
        return Path(mujoco_menagerie.get(model).path())
    except mujoco_menagerie.MenagerieError as exc:
        raise R2R2RError(
            f"cannot get robot model '{model}' from mujoco-menagerie ({exc}); "
            "set MENAGERIE_ROOT to a local menagerie copy or go online once"
        ) from None


def get_robot(name: str) -> RobotSpec:
    """A built-in robot by name (``panda``, ``aloha``, ``so101``; menagerie names also work).

    Raises:
        R2R2RError: for an unknown name (listing the known ones) or a model that cannot be had.
    """
    key = ALIASES.get(name, name)
    if key not in BUILTIN:
        raise R2R2RError(
            f"unknown robot '{name}'; known: {', '.join(robot_names())} "
            "(or describe any MJCF robot in task.plan.robot: mjcf + arms)"
        )
    return _builtin(key)


@functools.cache
def _builtin(key: str) -> RobotSpec:
    b = BUILTIN[key]
    mjcf = _menagerie_path(b.menagerie) / b.file
    return _describe(
        key,
        mjcf,
        b.arms,
        b.home_key,
        b.home,
        b.T_center_base,
        b.max_joint_velocity,
        b.approach_tilt,
    )


def robot_from_settings(settings: RobotSettings, root: Path | None = None) -> RobotSpec:
    """The robot ``task.plan.robot`` names: a built-in, or a custom MJCF with its arms.

    Args:
        settings: ``task.plan.robot``.
        root: The task folder, against which a relative ``mjcf`` path is resolved.

    Raises:
        R2R2RError: for an unknown name, a missing MJCF, or arms that do not match the model.
    """
    if settings.mjcf is None:
        return get_robot(settings.name)
    path = Path(settings.mjcf).expanduser()
    if not path.is_absolute() and root is not None:
        path = root / path
    if not path.is_file():
        raise R2R2RError(
            f"task.plan.robot.mjcf: {path} not found; give the path of the robot's MJCF file"
        )
    if not settings.arms:
        raise R2R2RError(
            "task.plan.robot.arms is empty; a custom MJCF robot needs at least one arm description"
        )
    arms = tuple(
        ArmSpec(
            name=a.name,
            joints=tuple(a.joints),
            eef_frame=a.eef_frame,
            eef_frame_type=a.eef_frame_type,
            T_frame_tcp=tuple(a.T_frame_tcp.wxyz) + tuple(a.T_frame_tcp.xyz),  # type: ignore[arg-type]
            gripper_joints=tuple(a.gripper_joints),
            gripper_open=tuple(a.gripper_open),
            gripper_closed=tuple(a.gripper_closed),
            width_open=a.width_open_m,
            width_closed=a.width_closed_m,
            jaw_offset=a.jaw_offset,
        )
        for a in settings.arms
    )
    home = tuple(settings.home) if settings.home is not None else None
    base = tuple(settings.T_center_base.wxyz) + tuple(settings.T_center_base.xyz)
    return _describe(
        settings.name,
        path.resolve(),
        arms,
        settings.home_key,
        home,
        base,  # type: ignore[arg-type]
        settings.max_joint_velocity,
        settings.approach_tilt,
    )


def _describe(
    name: str,
    mjcf: Path,
    arms: tuple[ArmSpec, ...],
    home_key: str | None,
    home: tuple[float, ...] | None,
    T_center_base: Pose7,
    max_joint_velocity: float,
    approach_tilt: float = 0.0,
) -> RobotSpec:
    """Read joint names, limits and the home pose from the model and check the arm fields."""
    try:
        spec = mujoco.MjSpec.from_file(str(mjcf))
    except Exception as exc:  # MuJoCo raises ValueError with the parser's message
        raise R2R2RError(f"cannot load robot MJCF {mjcf}: {' '.join(str(exc).split())}") from None
    key_qpos = None
    if home_key is not None:
        key = next((k for k in spec.keys if k.name == home_key), None)
        if key is None:
            raise R2R2RError(f"robot '{name}': the MJCF has no keyframe '{home_key}'")
        key_qpos = np.array(key.qpos, np.float64)
    model = _compile(_kinematic(spec), name)
    kinds = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if (
        any(int(model.jnt_type[j]) not in kinds for j in range(model.njnt))
        or model.nq != model.njnt
    ):
        raise R2R2RError(
            f"robot '{name}': only hinge and slide joints are supported (no free or ball joints)"
        )
    joint_names = tuple(model.joint(j).name for j in range(model.njnt))
    limits = tuple(
        (float(model.jnt_range[j, 0]), float(model.jnt_range[j, 1]))
        if model.jnt_limited[j]
        else (-np.inf, np.inf)
        for j in range(model.njnt)
    )
    if home is not None:
        q = np.asarray(home, np.float64)
    elif key_qpos is not None and key_qpos.size == model.nq:
        q = key_qpos
    else:
        q = np.asarray(model.qpos0, np.float64)
    if q.shape != (model.nq,):
        raise R2R2RError(
            f"robot '{name}': home has {q.size} values, the model has {model.nq} joints"
        )
    names = set(joint_names)
    for arm in arms:
        missing = [j for j in (*arm.joints, *arm.gripper_joints) if j not in names]
        if missing:
            raise R2R2RError(
                f"robot '{name}': arm '{arm.name}' names joints the MJCF lacks: {', '.join(missing)}"
            )
        if not (len(arm.gripper_joints) == len(arm.gripper_open) == len(arm.gripper_closed)):
            raise R2R2RError(
                f"robot '{name}': arm '{arm.name}' needs one open and one closed value per gripper joint"
            )
        kind = (
            mujoco.mjtObj.mjOBJ_SITE if arm.eef_frame_type == "site" else mujoco.mjtObj.mjOBJ_BODY
        )
        if mujoco.mj_name2id(model, kind, arm.eef_frame) < 0:
            raise R2R2RError(
                f"robot '{name}': arm '{arm.name}': no {arm.eef_frame_type} '{arm.eef_frame}' in the MJCF"
            )
    if len({a.name for a in arms}) != len(arms):
        raise R2R2RError(f"robot '{name}': arm names must be unique")
    mounts = []
    for arm in arms:
        if arm.eef_frame_type == "body":
            body = arm.eef_frame
            T_body_frame = np.array(IDENTITY)
        else:
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, arm.eef_frame)
            body = model.body(int(model.site_bodyid[sid])).name
            T_body_frame = np.concatenate([model.site_quat[sid], model.site_pos[sid]])
        T_body_tcp = from_matrix(as_matrix(T_body_frame) @ as_matrix(arm.T_frame_tcp))
        mounts.append((body, tuple(float(v) for v in T_body_tcp)))
    return RobotSpec(
        name=name,
        mjcf=mjcf,
        arms=arms,
        joint_names=joint_names,
        joint_limits=limits,
        home=tuple(float(v) for v in q),
        T_center_base=T_center_base,
        max_joint_velocity=max_joint_velocity,
        approach_tilt=approach_tilt,
        tcp_mounts=tuple(mounts),  # type: ignore[arg-type]
    )


def _kinematic(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Strip what kinematics does not need: visual geoms, actuators, keyframes, constraints."""
    spec.compiler.discardvisual = True
    for items in (spec.keys, spec.actuators, spec.sensors, spec.equalities, spec.tendons):
        for item in list(items):
            spec.delete(item)
    return spec


def _compile(spec: mujoco.MjSpec, name: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        raise R2R2RError(
            f"robot '{name}': the MJCF does not compile: {' '.join(str(exc).split())}"
        ) from None


def robot_mjspec(
    robot: RobotSpec,
    *,
    T_world_base: npt.ArrayLike | None = None,
    visual: bool = True,
) -> mujoco.MjSpec:
    """The robot's MJCF as an editable :class:`mujoco.MjSpec`, ready to compile or attach.

    Adds one TCP site per arm (``arm.tcp_site``) and puts the whole robot under a
    frame at ``T_world_base``. With ``visual=False`` it is the minimal kinematic
    model the IK uses: collision geoms only, no actuators, keyframes, tendons or
    equality constraints.
    """
    spec = mujoco.MjSpec.from_file(str(robot.mjcf))
    if not visual:
        spec = _kinematic(spec)
    for arm, (body, T_body_tcp) in zip(robot.arms, robot.tcp_mounts, strict=True):
        spec.body(body).add_site(
            name=arm.tcp_site, pos=T_body_tcp[4:], quat=T_body_tcp[:4], group=5
        )
    if T_world_base is not None:
        T = np.asarray(T_world_base, np.float64)
        frame = spec.worldbody.add_frame(name="r2r2r_base", pos=T[4:], quat=T[:4])
        for body in list(spec.worldbody.bodies):
            body.set_frame(frame)
    return spec


def kinematic_model(robot: RobotSpec, T_world_base: npt.ArrayLike | None = None) -> mujoco.MjModel:
    """Compile :func:`robot_mjspec` with ``visual=False`` (the IK's model, robot alone)."""
    return _compile(robot_mjspec(robot, T_world_base=T_world_base, visual=False), robot.name)
