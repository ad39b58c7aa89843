"""Real Panda pick-and-place episodes for the export tests, made with MuJoCo and mink directly.

Until the plan and generate stages land, this builds what they will hand the
writer: a mink IK trajectory of the menagerie Panda picking a 4 cm cube off the
table and placing it elsewhere, the cube carried rigidly by the TCP during
transport, rendered small with MuJoCo (coarse collision meshes keep llvmpipe
fast). Everything is exact and self-consistent: ``T_world_eef`` is the forward
kinematics of ``qpos``, the cube follows the TCP while the gripper is closed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cache

import mink
import mujoco
import numpy as np

from pipeline.export import DatasetSpec, RenderedEpisode, RobotKinematics, portable_mjcf
from pipeline.geometry import compose, from_matrix, invert

os.environ.setdefault("MENAGERIE_ROOT", "/work/shared/menagerie")
os.environ.setdefault("MUJOCO_GL", "egl")

JOINTS = (*(f"joint{i}" for i in range(1, 8)), "finger_joint1", "finger_joint2")
HOME = np.array([0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853, 0.04, 0.04])
T_HAND_TCP = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1034)
CUBE_HALF = 0.02
FPS = 10


def panda_mjcf() -> str:
    import mujoco_menagerie

    root = os.environ.get("MENAGERIE_ROOT")
    base = (
        os.path.join(root, "franka_emika_panda")
        if root
        else str(mujoco_menagerie.get("franka_emika_panda").path())
    )
    return os.path.join(base, "panda.xml")


def panda_kinematics() -> RobotKinematics:
    return RobotKinematics(
        mjcf=portable_mjcf(panda_mjcf()), eef_frames=("hand",), T_frame_eef=(T_HAND_TCP,)
    )


def make_spec(
    *, cameras: tuple[str, ...] = ("front",), size: int = 48, action: str = "joint", rate: int = 1
) -> DatasetSpec:
    """The spec of :func:`make_episode` episodes; ``rate`` multiplies the 10 Hz control rate."""
    return DatasetSpec(
        fps=FPS * rate,
        cameras=cameras,
        height=size,
        width=size,
        joint_names=JOINTS,
        n_eef=1,
        action=action,  # type: ignore[arg-type]
        robot="panda",
        kinematics=panda_kinematics(),
        gripper_joints=("finger_joint1", "finger_joint2"),
        part_ids=("cube",),
    )


@cache
def _robot_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(panda_mjcf())


def _scene_model() -> mujoco.MjModel:
    """Table, lights, cameras, a free cube and the Panda at the table origin."""
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 640
    tex = spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.55, 0.45, 0.35],
        rgb2=[0.35, 0.3, 0.25],
        width=64,
        height=64,
    )
    mat = spec.add_material(name="table", texrepeat=[6, 6])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    wb = spec.worldbody
    wb.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.8, 0.8, 0.01],
        pos=[0.3, 0, -0.01],
        material="table",
    )
    wb.add_light(pos=[0.4, -0.4, 1.5], dir=[0, 0.3, -1], diffuse=[0.8, 0.8, 0.8], castshadow=False)
    wb.add_light(
        pos=[0.0, 0.6, 1.2], dir=[0.2, -0.5, -1], diffuse=[0.4, 0.4, 0.4], castshadow=False
    )
    wb.add_camera(name="front", pos=[1.3, 0.0, 0.7], xyaxes=[0, 1, 0, -0.45, 0, 0.9])
    wb.add_camera(name="side", pos=[0.45, -1.0, 0.6], xyaxes=[1, 0, 0, 0, 0.5, 0.87])
    cube = wb.add_body(name="cube", pos=[0.5, 0, CUBE_HALF])
    cube.add_freejoint(name="cube")
    cube.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[CUBE_HALF] * 3, rgba=[0.1, 0.3, 0.9, 1], mass=0.05
    )
    robot = mujoco.MjSpec.from_file(panda_mjcf())
    robot.option.integrator = spec.option.integrator
    frame = wb.add_frame()
    spec.attach(robot, prefix="panda/", frame=frame)
    return spec.compile()


@dataclass(frozen=True)
class _Waypoint:
    tcp: np.ndarray  # (3,) TCP position, table frame
    frames: int
    gripper: float
    phase: int


def _ik_trajectory(
    waypoints: list[_Waypoint], wxyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint positions along straight TCP segments between waypoints (mink IK, warm-started)."""
    model = _robot_model()
    cfg = mink.Configuration(model, HOME.copy())
    task = mink.FrameTask("hand", "body", position_cost=1.0, orientation_cost=1.0)
    limits = [mink.ConfigurationLimit(model)]
    T_tcp_hand = invert(np.asarray(T_HAND_TCP))
    start = from_matrix(cfg.get_transform_frame_to_world("hand", "body").as_matrix())
    prev = compose(start, np.asarray(T_HAND_TCP))[4:]
    qs, grips, phases = [], [], []
    grip_prev = 0.0
    for wp in waypoints:
        for k in range(1, wp.frames + 1):
            s = k / wp.frames
            tcp = prev + s * (wp.tcp - prev)
            T_world_hand = compose(np.concatenate([wxyz, tcp]), T_tcp_hand)
            task.set_target(mink.SE3(T_world_hand))
            for _ in range(30):
                vel = mink.solve_ik(cfg, [task], 0.05, "daqp", damping=1e-3, limits=limits)
                cfg.integrate_inplace(vel, 0.05)
                err = task.compute_error(cfg)
                if np.linalg.norm(err[:3]) < 2e-4 and np.linalg.norm(err[3:]) < 2e-3:
                    break
            g = grip_prev + s * (wp.gripper - grip_prev)
            q = cfg.q.copy()
            q[7:9] = 0.04 - g * (0.04 - CUBE_HALF)
            cfg.update(q)
            qs.append(q)
            grips.append(g)
            phases.append(wp.phase)
        prev, grip_prev = wp.tcp, wp.gripper
    return np.asarray(qs), np.asarray(grips, dtype=np.float32), np.asarray(phases, dtype=np.uint8)


def _fk_tcp(qpos: np.ndarray) -> np.ndarray:
    model = _robot_model()
    data = mujoco.MjData(model)
    out = np.empty((len(qpos), 7))
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand")
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        M = np.eye(4)
        M[:3, :3] = data.xmat[bid].reshape(3, 3)
        M[:3, 3] = data.xpos[bid]
        out[t] = compose(from_matrix(M), np.asarray(T_HAND_TCP))
    return out


def episode_arrays(seed: int, rate: int = 1) -> dict[str, np.ndarray]:
    """Kinematic arrays of one pick-and-place (no images): ``30 * rate`` frames at ``10 * rate`` Hz."""
    rng = np.random.default_rng(seed)
    start = np.array([0.5 + rng.uniform(-0.04, 0.04), rng.uniform(-0.1, 0.0), CUBE_HALF])
    goal = np.array([0.45 + rng.uniform(-0.04, 0.04), 0.18 + rng.uniform(-0.03, 0.03), CUBE_HALF])
    up = np.array([0.0, 0.0, 0.12])
    wps = [
        _Waypoint(start + up, 5 * rate, 0.0, 0),
        _Waypoint(start, 4 * rate, 0.0, 0),
        _Waypoint(start, 3 * rate, 1.0, 1),
        _Waypoint(start + up, 4 * rate, 1.0, 2),
        _Waypoint(goal + up, 5 * rate, 1.0, 2),
        _Waypoint(goal, 4 * rate, 1.0, 2),
        _Waypoint(goal, 2 * rate, 0.0, 3),
        _Waypoint(goal + up, 3 * rate, 0.0, 4),
    ]
    down = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z pointing into the table
    qpos, gripper, phase = _ik_trajectory(wps, down)
    tcp = _fk_tcp(qpos)
    t_grasp = int(np.argmax(phase == 2)) - 1  # last frame of the close: TCP still at the cube
    t_release = len(phase) - int(np.argmax((phase == 2)[::-1]))  # first frame after transport
    cube0 = np.concatenate([[1.0, 0.0, 0.0, 0.0], start])
    T_tcp_cube = compose(invert(tcp[t_grasp]), cube0)
    part = np.repeat(cube0[None], len(qpos), axis=0)
    part[t_grasp + 1 : t_release] = compose(tcp[t_grasp + 1 : t_release], T_tcp_cube[None])
    part[t_release:] = part[t_release - 1]
    return {
        "qpos": qpos.astype(np.float32),
        "gripper": gripper,
        "phase": phase,
        "T_world_eef": tcp[:, None].astype(np.float32),
        "T_world_part": part[:, None].astype(np.float32),
        "start": start,
        "goal": goal,
    }


def render(
    arrays: dict[str, np.ndarray], cameras: tuple[str, ...], size: int, *, visual: bool = False
) -> dict[str, np.ndarray]:
    """``(T, size, size, 3) uint8`` frames per camera of the scene in each frame's state.

    ``visual`` draws the Panda's detailed visual meshes (slow on llvmpipe) instead of its
    coarse collision meshes.
    """
    model = _scene_model()
    data = mujoco.MjData(model)
    jadr = [
        model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"panda/{n}")]
        for n in JOINTS
    ]
    cube_adr = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "cube")]
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = [1, 0, 1, 0, 0, 0] if visual else [1, 0, 0, 1, 0, 0]
    renderer = mujoco.Renderer(model, size, size)
    out = {c: np.empty((len(arrays["qpos"]), size, size, 3), np.uint8) for c in cameras}
    try:
        for t in range(len(arrays["qpos"])):
            data.qpos[jadr] = arrays["qpos"][t]
            p = arrays["T_world_part"][t, 0]
            data.qpos[cube_adr : cube_adr + 3] = p[4:]
            data.qpos[cube_adr + 3 : cube_adr + 7] = p[:4]
            mujoco.mj_forward(model, data)  # cameras and lights need more than kinematics
            for c in cameras:
                renderer.update_scene(data, camera=c, scene_option=opt)
                out[c][t] = renderer.render()
    finally:
        renderer.close()
    return out


def make_episode(
    index: int,
    spec: DatasetSpec,
    *,
    seed: int | None = None,
    task: str = "put the cube on the right",
    visual: bool = False,
) -> RenderedEpisode:
    seed = index + 1000 if seed is None else seed
    a = episode_arrays(seed, round(spec.fps / FPS))
    return RenderedEpisode(
        index=index,
        seed=seed,
        images=render(a, spec.cameras, spec.height, visual=visual),
        joint_names=JOINTS,
        qpos=a["qpos"],
        gripper=a["gripper"],
        T_world_eef=a["T_world_eef"],
        T_world_part=a["T_world_part"],
        part_ids=("cube",),
        randomisation={"cube_start": a["start"].tolist(), "cube_goal": a["goal"].tolist()},
        fps=spec.fps,
        task=task,
        phase=a["phase"],
        grasped=("cube",),
        source_demo="synthetic",
    )


def cube_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and triangles (12, 3) of the cube in its part frame."""
    v = (
        np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        * CUBE_HALF
    )
    f = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ],
        dtype=np.int64,
    )
    return v, f
