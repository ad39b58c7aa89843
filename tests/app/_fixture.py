"""A small task whose stage outputs follow ``docs/formats.md`` exactly, for app tests and the benchmark.

Until the stages land the app is exercised on these files; they are what a
stage would write (box-shaped parts moving on the table, a demo video of
coloured squares, a hand), with manifests so the statuses read "fresh".
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import trimesh

from pipeline.geometry.poses import compose, invert, look_at, pose
from pipeline.task import Task, Workspace, inputs_digest, write_manifest

EXTENTS = np.array([[0.06, 0.06, 0.08], [0.10, 0.05, 0.04], [0.04, 0.04, 0.12], [0.05, 0.08, 0.05]])


def build_task(
    root: Path,
    *,
    name: str = "fixture",
    frames: int = 60,
    parts: int = 3,
    video: bool = True,
    width: int = 320,
    height: int = 240,
    fps: float = 30.0,
    plans: int = 0,
    plan_steps: int = 12,
    frame_code: bool = False,
) -> Workspace:
    """Write a task with reconstruct and track outputs (and their manifests) into ``root``.

    With ``plans > 0`` it also writes that many Panda episodes (``plans/``, the
    last one rejected) so the preview, generate and export can run. With
    ``frame_code`` each video frame carries its index as black and white cells
    along the top (:func:`draw_frame_code`), so a browser can tell which frame it shows.
    """
    ws = Workspace.create(root, Task(name=name, instruction="move the boxes"), exist_ok=True)
    rng = np.random.default_rng(0)
    (ws.root / "inputs" / "scan").mkdir(parents=True, exist_ok=True)
    for i in range(3):
        img = np.full((48, 64, 3), 90 + 40 * i, np.uint8)
        cv2.imwrite(str(ws.root / "inputs" / "scan" / f"img_{i:03d}.jpg"), img)

    # reconstruct: parts.json, meshes, points, cameras, table, hierarchy.
    starts = []
    part_rows = []
    xyz, rgb, group = [], [], []
    for p in range(parts):
        ext = EXTENTS[p % len(EXTENTS)]
        start = pose((1, 0, 0, 0), (-0.15 + 0.15 * p, 0.05 * (p % 2), ext[2] / 2))
        starts.append(start)
        folder = ws.assets_dir / "parts" / str(p)
        folder.mkdir(parents=True, exist_ok=True)
        box = trimesh.creation.box(extents=ext)
        box.export(folder / "render.obj")
        box.export(folder / "grasp.obj")
        part_rows.append(
            {
                "id": p,
                "name": f"box{p}",
                "role": "part",
                "parent": None,
                "groups": [p],
                "T_world_part": start.tolist(),
                "extent": ext.tolist(),
                "render_mesh": f"parts/{p}/render.obj",
                "texture": None,
                "grasp_mesh": f"parts/{p}/grasp.obj",
            }
        )
        pts = trimesh.sample.sample_surface(box, 400, seed=p)[0]
        xyz.append(pts + start[4:])
        rgb.append(np.tile(np.array([[200, 60 + 60 * p, 60]], np.uint8), (len(pts), 1)))
        group.append(np.full(len(pts), p, np.int32))
    table = np.concatenate([rng.uniform(-0.3, 0.3, (600, 2)), np.zeros((600, 1))], axis=1)
    xyz.append(table)
    rgb.append(np.full((600, 3), 150, np.uint8))
    group.append(np.full(600, -1, np.int32))
    P = np.concatenate(xyz).astype(np.float32)
    np.savez(
        ws.assets_dir / "points.npz",
        xyz=P,
        rgb=np.concatenate(rgb),
        group=np.concatenate(group),
        normal=np.tile(np.array([[0, 0, 1]], np.float32), (len(P), 1)),
    )
    (ws.assets_dir / "parts.json").write_text(json.dumps({"parts": part_rows}, indent=1))
    K = np.array([[300.0, 0, width / 2], [0, 300.0, height / 2], [0, 0, 1]])
    cams = [
        {
            "file": f"img_{i:03d}.jpg",
            "registered": True,
            "K": K.tolist(),
            "T_world_cam": look_at(
                np.array([0.6 * np.cos(a), 0.6 * np.sin(a), 0.4]), np.zeros(3)
            ).tolist(),
        }
        for i, a in enumerate(np.linspace(0, 2 * np.pi, 8, endpoint=False))
    ]
    (ws.assets_dir / "cameras.json").write_text(
        json.dumps({"width": width, "height": height, "images": cams})
    )
    (ws.assets_dir / "table.json").write_text(
        json.dumps(
            {
                "T_world_sfm": [1, 0, 0, 0, 0, 0, 0],
                "scale": 1.0,
                "plane_sfm": [0, 0, 1, 0],
                "scale_source": "default",
            }
        )
    )
    groups = [
        {"id": -1, "parent": None, "scale": 1.0, "points": 600, "children": list(range(parts))}
    ]
    groups += [
        {"id": p, "parent": -1, "scale": 0.5, "points": 400, "children": []} for p in range(parts)
    ]
    (ws.assets_dir / "hierarchy.json").write_text(json.dumps({"groups": groups, "cut_scale": 0.5}))
    write_manifest(ws, "reconstruct", inputs_digest(ws, "reconstruct"))

    # track: parts slide and turn; confidence dips mid-way for part 0.
    T_world_cam = look_at(np.array([0.0, -0.7, 0.45]), np.array([0.0, 0.0, 0.03]))
    t = np.linspace(0.0, 1.0, frames)
    T = np.zeros((frames, parts, 7))
    for p in range(parts):
        yaw = 0.6 * t * (1 if p % 2 else -1)
        q = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
        xyz_t = starts[p][4:] + np.stack([0.1 * t, 0.05 * np.sin(2 * np.pi * t), 0 * t], axis=1)
        T[:, p] = np.concatenate([q, xyz_t], axis=1)
    T_cam_part = compose(invert(T_world_cam)[None, None], T)
    conf = np.full((frames, parts), 0.9, np.float32)
    conf[frames // 3 : frames // 3 + max(2, frames // 10), 0] = 0.2
    np.savez(
        ws.track_dir / "track.npz",
        part_ids=np.arange(parts),
        fps=fps,
        K=K,
        T_world_cam=T_world_cam,
        T_world_part=T,
        T_cam_part=T_cam_part,
        confidence=conf,
        valid=conf > 0.1,
    )
    k2 = np.full((frames, 1, 21, 2), np.nan)
    k3 = np.full((frames, 1, 21, 3), np.nan)
    fan = np.linspace(0, 1, 21)
    k2[:, 0, :, 0] = width * 0.5 + 40 * fan[None] + 30 * t[:, None]
    k2[:, 0, :, 1] = height * 0.3 + 20 * np.sin(6 * fan)[None]
    k3[:, 0] = (
        T[:, :1, 4:] + np.stack([0.05 * fan, 0.02 * np.sin(6 * fan), 0.1 + 0 * fan], axis=1)[None]
    )
    np.savez(
        ws.track_dir / "hands.npz",
        hand_names=np.array(["right"]),
        keypoints_2d=k2,
        keypoints_3d=k3,
        score=np.ones((frames, 1)),
    )
    (ws.track_dir / "events.json").write_text(
        json.dumps(
            {
                "hands": [
                    {"hand": "right", "part": 0, "grasp_frame": 5, "release_frame": frames - 5}
                ],
                "low_confidence": [],
                "joints": [],
            }
        )
    )
    if video:
        writer = cv2.VideoWriter(
            str(ws.root / "inputs" / "demo.mp4"),
            cv2.VideoWriter.fourcc(*"mp4v"),
            fps,
            (width, height),
        )
        for f in range(frames):
            img = np.full((height, width, 3), 30, np.uint8)
            cv2.rectangle(
                img, (10 + f % (width - 40), 60), (40 + f % (width - 40), 90), (0, 200, 255), -1
            )
            cv2.putText(img, str(f), (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
            if frame_code:
                draw_frame_code(img, f)
            writer.write(img)
        writer.release()
    write_manifest(ws, "track", inputs_digest(ws, "track"))
    if plans:
        write_plans(ws, plans, plan_steps, T[0])
    return ws


CODE_CELLS = 12
"""Cells of the frame code: white, black (sync), 9 bits of the index (MSB first), even parity."""


def draw_frame_code(img: np.ndarray, frame: int) -> None:
    """Paint ``frame`` (0..511) into the top tenth of ``img`` as :data:`CODE_CELLS` black/white cells.

    Big flat cells survive the mp4 and JPEG round trips; the sync pair and the
    parity bit let a reader reject anything else (another image, a half-drawn one).
    """
    assert 0 <= frame < 512
    bits = [(frame >> (8 - i)) & 1 for i in range(9)]
    cells = [1, 0, *bits, sum(bits) % 2]
    h, w = img.shape[:2]
    for i, bit in enumerate(cells):
        x0, x1 = i * w // CODE_CELLS, (i + 1) * w // CODE_CELLS
        img[: max(2, h // 10), x0:x1] = 255 if bit else 0


def write_plans(ws: Workspace, count: int, steps: int, T_world_part0: np.ndarray) -> None:
    """Panda episodes that carry part 0 a little, TCP poses from MuJoCo forward kinematics."""
    import mujoco

    from pipeline.plan.robots import get_robot, robot_mjspec

    robot = get_robot("panda")
    T_world_base = pose((1, 0, 0, 0), (-0.55, 0.0, 0.0))
    model = robot_mjspec(robot, T_world_base=T_world_base, visual=False).compile()
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.arms[0].tcp_site)
    home = np.asarray(robot.home, np.float64)
    P = T_world_part0.shape[0]
    valid = list(range(count - 1)) if count > 1 else [0]
    for e in valid:
        s = np.linspace(0.0, 1.0, steps)
        qpos = np.tile(home, (steps, 1))
        qpos[:, 0] += 0.3 * s + 0.05 * e
        qpos[:, 1] += 0.2 * np.sin(np.pi * s)
        eef = np.zeros((steps, 1, 7))
        for t in range(steps):
            data.qpos[:] = qpos[t]
            mujoco.mj_kinematics(model, data)
            R = data.site_xmat[site].reshape(3, 3)
            from pipeline.geometry.poses import from_matrix

            M = np.eye(4)
            M[:3, :3], M[:3, 3] = R, data.site_xpos[site]
            eef[t, 0] = from_matrix(M)
        parts_t = np.tile(T_world_part0[None], (steps, 1, 1))
        parts_t[:, 0, 4] += 0.1 * s
        np.savez(
            ws.plans_dir / f"episode_{e:06d}.npz",
            seed=np.int64(e),
            robot=np.array("panda"),
            joint_names=np.array(robot.joint_names),
            qpos=qpos,
            gripper=(s > 0.3).astype(np.float32),
            T_world_eef=eef,
            part_ids=np.array([str(p) for p in range(P)]),
            T_world_part=parts_t,
            phase=np.minimum((s * 5).astype(np.uint8), 4),
            placement_json=np.array("{}"),
            fps=np.float64(10.0),
            T_world_base=T_world_base,
        )
    rejected = (
        [{"episode": count - 1, "reason": "IK failed: target out of reach at step 3"}]
        if count > 1
        else []
    )
    (ws.plans_dir / "rejected.json").write_text(json.dumps(rejected))
    write_manifest(ws, "plan", inputs_digest(ws, "plan"), valid=valid, robot="panda")
