"""A small task workspace ready for ``r2r2r generate``: assets, a demo camera and plans.

The plans are real Panda motions: a joint trajectory from the home pose down to a cube,
a grasp, a lift and a release, with ``T_world_eef`` from MuJoCo forward kinematics of the
planner's own robot model and the cube riding rigidly in the hand while grasped.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np
import trimesh

from pipeline.geometry import poses
from pipeline.plan.robots import get_robot, kinematic_model
from pipeline.render import look_at
from pipeline.task import Task, Workspace, inputs_digest, write_manifest
from pipeline.task.sections import CameraSettings, GenerateSettings, RenderSettings

T_WORLD_BASE = np.array([1.0, 0.0, 0.0, 0.0, -0.5, 0.0, 0.0])
Q_GRASP = np.array([0.0, 0.55, 0.0, -2.2, 0.0, 2.75, 0.785])


def _part(folder: Path, size: float, colour: tuple[int, int, int]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    mesh = trimesh.creation.box((size, size, size)).subdivide().subdivide().unwrap()
    img = np.zeros((64, 64, 3), np.uint8)
    img[:] = colour
    img[:32, :32] = 255 - np.asarray(colour)
    cv2.imwrite(str(folder / "texture.png"), img[:, :, ::-1])
    mesh.export(folder / "render.obj")


def _episode(i: int, frames: int, rng: np.random.Generator) -> dict[str, Any]:
    robot = get_robot("panda")
    model = kinematic_model(robot, T_WORLD_BASE)
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.arms[0].tcp_site)
    home = np.asarray(robot.home)
    grasp = home.copy()
    grasp[:7] = Q_GRASP + rng.uniform(-0.05, 0.05, 7)
    lift = grasp.copy()
    lift[3] += 0.35
    n = frames
    k0, k1, k2, k3 = int(0.4 * n), int(0.5 * n), int(0.8 * n), int(0.9 * n)
    s = np.clip(np.arange(n) / max(k0 - 1, 1), 0, 1)
    q = home[None] + (grasp - home)[None] * s[:, None]
    up = np.clip((np.arange(n) - k1) / max(k2 - k1, 1), 0, 1)
    q = q + (lift - grasp)[None] * up[:, None]
    gripper = np.zeros(n)
    gripper[k0:k3] = 1.0
    q[:, 7:9] = 0.04 * (1 - gripper[:, None]) + 0.02 * gripper[:, None]
    phase = np.zeros(n, np.uint8)
    phase[k0:k1], phase[k1:k2], phase[k2:k3], phase[k3:] = 1, 2, 3, 4
    eef = np.zeros((n, 1, 7))
    for t in range(n):
        data.qpos[:] = q[t]
        mujoco.mj_kinematics(model, data)
        R = data.site_xmat[site].reshape(3, 3)
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, data.site_xpos[site]
        eef[t, 0] = poses.from_matrix(M)
    # The cube sits where the jaws close and then rides in the hand.
    T_eef_part = poses.pose(xyz=(0.0, 0.0, 0.0))
    rest = poses.compose(eef[k0, 0], T_eef_part)
    rest = poses.pose(rest[:4], rest[4:])
    parts = np.repeat(rest[None, None], n, axis=0)
    for t in range(k0, n):
        parts[t, 0] = (
            poses.compose(eef[min(t, k3 - 1), 0], T_eef_part) if t < k3 else parts[k3 - 1, 0]
        )
    pad = np.repeat(poses.pose(xyz=(0.1, 0.15, 0.01))[None, None], n, axis=0)
    return {
        "seed": np.array(1000 + i),
        "robot": np.array("panda"),
        "joint_names": np.array(robot.joint_names),
        "qpos": q,
        "gripper": gripper.astype(np.float32),
        "T_world_eef": eef,
        "part_ids": np.array(["cube", "pad"]),
        "T_world_part": np.concatenate([parts, pad], axis=1),
        "phase": phase,
        "placement_json": np.array(json.dumps({"cube": {"dx": 0.0, "episode": i}})),
        "fps": np.array(30.0),
        "T_world_base": T_WORLD_BASE,
    }


def make_workspace(
    root: Path,
    *,
    episodes: int = 3,
    frames: int = 12,
    size: int = 48,
    wrist: bool = False,
    rejected: tuple[int, ...] = (),
) -> Workspace:
    """A task folder with two parts, a demo camera and ``episodes`` plans (minus ``rejected``)."""
    cams = [CameraSettings(name="demo"), CameraSettings(name="side")]
    if wrist:
        cams.append(CameraSettings(name="wrist", wrist=True, fovy_deg=75.0))
    task = Task(
        name="fixture",
        instruction="put the cube on the pad",
        render=RenderSettings(cameras=cams, width=size, height=size),
        generate=GenerateSettings(episodes=episodes, workers=1, seed=7),
    )
    ws = Workspace.create(root, task)
    _part(ws.assets_dir / "parts" / "cube", 0.05, (200, 40, 40))
    _part(ws.assets_dir / "parts" / "pad", 0.08, (40, 40, 200))
    parts = [
        {"id": pid, "name": pid, "role": "part", "parent": None, "render_mesh": f"parts/{pid}/render.obj",
         "texture": f"parts/{pid}/texture.png"}
        for pid in ("cube", "pad")
    ]  # fmt: skip
    (ws.assets_dir / "parts.json").write_text(json.dumps({"parts": parts}))
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    np.savez(
        ws.track_dir / "track.npz",
        K=K,
        T_world_cam=look_at((0.55, -0.55, 0.45), (0.0, 0.0, 0.05)),
        fps=30.0,
    )
    rng = np.random.default_rng(0)
    valid = []
    for i in range(episodes):
        ep = _episode(i, frames, rng)
        if i in rejected:
            continue
        np.savez(ws.plans_dir / f"episode_{i:06d}.npz", **ep)
        valid.append(i)
    write_manifest(ws, "plan", inputs_digest(ws, "plan"), valid=valid, robot="panda")
    return ws
