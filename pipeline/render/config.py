"""The render scene of a task workspace: robot, parts, cameras and preset from its files.

Reads ``task.json`` (``plan.robot``, ``render``), ``assets/parts.json`` and the part
meshes, ``track/track.npz`` (the demo camera) and one plan (which parts move, where the
robot base stands), and makes the render-time LOD copies: the parts' under the task's ``cache/lod/``, the
robot's (the same in every task) under :func:`~pipeline.render.lod.user_cache_dir`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import R2R2RError
from ..geometry import look_at, poses
from ..task import Task, Workspace
from ..task.sections import CameraSettings
from ._preset import PRESETS
from ._robot import RobotVisual, robot_visual
from .lod import lod_mesh, robot_lod, user_cache_dir
from .scene import MAX_LIGHTS, CameraSpec, PartVisual, Pose7, SceneConfig
from .trajectory import Trajectory

TABLE_MARGIN_M = 0.35
"""The table reaches this far past the robot base and every part position."""


def _pose7(a: np.ndarray) -> Pose7:
    return tuple(float(v) for v in np.asarray(a, np.float64).reshape(7))  # type: ignore[return-value]


def demo_camera(ws: Workspace) -> tuple[Pose7, float] | None:
    """``(T_world_cam (OpenCV), vertical fov in degrees)`` of the demo camera, from the track."""
    path = ws.track_dir / "track.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        T = poses.pose(z["T_world_cam"][:4], z["T_world_cam"][4:])
        K = np.asarray(z["K"], np.float64)
    # Keep the vertical field of view; a square render crops the sides of a wide video.
    fovy = math.degrees(2.0 * math.atan2(K[1, 2], K[1, 1]))
    return _pose7(T), float(fovy)


def orbit(T_world_cam: np.ndarray, centre: np.ndarray, yaw_deg: float) -> np.ndarray:
    """A camera pose turned by ``yaw_deg`` about the vertical axis through ``centre``."""
    half = math.radians(yaw_deg) / 2
    R = poses.pose((math.cos(half), 0.0, 0.0, math.sin(half)))
    T = poses.compose(R, T_world_cam)
    T[4:] = poses.transform_points(R, (np.asarray(T_world_cam)[4:] - centre)[None])[0] + centre
    return T


def _part_files(ws: Workspace, part_ids: tuple[str, ...]) -> dict[str, tuple[Path, Path | None]]:
    path = ws.assets_dir / "parts.json"
    try:
        entries = json.loads(path.read_text())["parts"]
    except (FileNotFoundError, KeyError, ValueError):
        raise R2R2RError(
            f"{path} is missing or malformed; run 'r2r2r reconstruct {ws.root}'"
        ) from None
    by_id = {str(e["id"]): e for e in entries}

    def resolve(rel: str | None, default: Path) -> Path | None:
        if not rel:
            return default if default.is_file() else None
        for base in (ws.assets_dir, ws.root):
            if (base / rel).is_file():
                return ws.inside(base / rel)
        return None

    out: dict[str, tuple[Path, Path | None]] = {}
    for pid in part_ids:
        entry = by_id.get(pid, {})
        folder = ws.assets_dir / "parts" / pid
        mesh = resolve(entry.get("render_mesh"), folder / "render.obj")
        if mesh is None:
            raise R2R2RError(
                f"part '{pid}' has no render mesh under {folder}; run 'r2r2r reconstruct {ws.root}'"
            )
        out[pid] = (mesh, resolve(entry.get("texture"), folder / "texture.png"))
    return out


def work_centre(T_world_part: np.ndarray) -> np.ndarray:
    """(3,) centre of the work area: the parts' mean first-frame position, at least 2 cm up.

    Args:
        T_world_part: (T, P, 7) wxyz_xyz part poses (a plan's or the track's).
    """
    T = np.asarray(T_world_part, np.float64)
    centre = T[0, :, 4:].mean(axis=0) if T.shape[1] else np.zeros(3)
    return np.array([centre[0], centre[1], max(float(centre[2]), 0.02)])


def camera_poses(
    settings: Sequence[CameraSettings], T_world_demo: np.ndarray, centre: np.ndarray
) -> list[np.ndarray | None]:
    """T_world_cam (OpenCV, wxyz_xyz) of each render camera; None for a wrist camera.

    A saved ``T_world_cam`` wins. Otherwise the first camera is the demo camera
    ``T_world_demo``, and every further one is another view of the same work area:
    the demo view turned about the vertical axis through ``centre`` by +60, -60,
    +120, -120... degrees.
    """
    out: list[np.ndarray | None] = []
    n_auto = 0
    for i, cam in enumerate(settings):
        if cam.wrist:
            out.append(None)
        elif cam.T_world_cam is not None:
            out.append(poses.pose(cam.T_world_cam.wxyz, cam.T_world_cam.xyz))
        elif i == 0:
            out.append(np.asarray(T_world_demo, np.float64))
        else:
            n_auto += 1
            yaw = 60.0 * ((n_auto + 1) // 2) * (1 if n_auto % 2 else -1)
            out.append(orbit(np.asarray(T_world_demo), centre, yaw))
    return out


def _cameras(
    settings: list[CameraSettings],
    demo: tuple[Pose7, float] | None,
    centre: np.ndarray,
    robot: RobotVisual,
) -> tuple[CameraSpec, ...]:
    if demo is None:
        eye = centre + np.array([0.9, 0.0, 0.6])
        demo = (_pose7(look_at(eye, centre)), 55.0)
    out: list[CameraSpec] = []
    world = camera_poses(settings, np.asarray(demo[0]), centre)
    for i, (cam, T) in enumerate(zip(settings, world, strict=True)):
        if T is None:
            out.append(CameraSpec(cam.name, robot.wrist_T_body_cam(), cam.fovy_deg, wrist=True))
        else:
            fovy = demo[1] if i == 0 and cam.T_world_cam is None else cam.fovy_deg
            out.append(CameraSpec(cam.name, _pose7(T), fovy))
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise R2R2RError(
            "render.cameras has two cameras with the same name; give each a unique name"
        )
    return tuple(out)


def scene_config(ws: Workspace, task: Task, sample: Trajectory) -> SceneConfig:
    """The scene for a task, its LOD copies made (once).

    Args:
        ws: The task workspace.
        task: Its ``task.json``.
        sample: One planned episode (gives the parts, the robot base and the work area).

    Raises:
        R2R2RError: when an asset is missing or the robot is unknown.
    """
    robot = robot_visual(task.plan.robot, ws.root)
    preset = PRESETS[task.render.quality]
    lod_dir = ws.cache_dir / "lod"

    centre = work_centre(sample.T_world_part)
    if sample.T_world_base is not None:
        base = sample.T_world_base
    elif task.plan.robot.T_world_base is not None:
        b = task.plan.robot.T_world_base
        base = poses.pose(b.wxyz, b.xyz)
    else:
        base = poses.compose(poses.pose(xyz=(centre[0], centre[1], 0.0)), robot.T_center_base)

    meshes = (
        robot_lod(robot.mjcf, preset.robot_triangles, user_cache_dir())
        if preset.robot_triangles
        else ()
    )
    parts = []
    for pid, (mesh, tex) in _part_files(ws, sample.part_ids).items():
        if preset.part_triangles:
            mesh = lod_mesh(mesh, preset.part_triangles, lod_dir)
        parts.append(PartVisual(pid, str(mesh), str(tex) if tex else None))

    xy = np.concatenate(
        [sample.T_world_part[:, :, 4:6].reshape(-1, 2), np.asarray(base)[None, 4:6]]
    )
    lo = xy.min(axis=0) - TABLE_MARGIN_M
    hi = xy.max(axis=0) + TABLE_MARGIN_M
    n_lights = min(MAX_LIGHTS, max(2, math.ceil(task.render.randomisation.light_count.max)))
    return SceneConfig(
        robot_mjcf=str(robot.mjcf),
        T_world_base=_pose7(base),
        ee_bodies=robot.ee_bodies,
        robot_meshes=meshes,
        parts=tuple(parts),
        cameras=_cameras(task.render.cameras, demo_camera(ws), centre, robot),
        width=task.render.width,
        height=task.render.height,
        centre=(float(centre[0]), float(centre[1]), float(centre[2])),
        table_min=(float(lo[0]), float(lo[1])),
        table_max=(float(hi[0]), float(hi[1])),
        n_lights=n_lights,
        preset=preset,
    )
