"""TEST FIXTURE: small plan-stage inputs built from simple geometry (no reconstruct, no track).

``make_task`` writes a task folder with ``assets/parts.json`` + ``grasp.obj``
meshes and ``track/track.npz``, ``hands.npz``, ``events.json`` exactly as
docs/formats.md describes them, for a motion given in closed form:

* ``"pick"``: a 4 x 4 x 8 cm block lifted ``lift`` (12 cm) on an arc and put down
  14 cm away, turning 30 degrees; a second block stands nearby as an obstacle.
* ``"slide"``: a drawer-like part on a prismatic joint pulled 10 cm out of a
  fixed cabinet-like box.
* ``"lift2"``: a 30 cm bar with two 3 cm handles lifted by two hands.

Fingertips straddle the grasped part where a person would pinch it; the
wrist is behind them, on the side the person stands (+x).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from pipeline.geometry import compose, invert, pose
from pipeline.task import Task, Workspace, write_manifest

FPS = 30.0
FRAMES = 60
GRASP, RELEASE = 10, 50


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _write_part(assets: Path, pid: str, mesh: object, T: np.ndarray, parent: str | None) -> dict:
    assert isinstance(mesh, trimesh.Trimesh)
    folder = assets / "parts" / pid
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "grasp.obj")
    return {
        "id": pid,
        "name": pid,
        "role": "part",
        "parent": parent,
        "groups": [],
        "T_world_part": [float(v) for v in T],
        "extent": [float(v) for v in mesh.extents],
        "render_mesh": f"parts/{pid}/grasp.obj",
        "texture": None,
        "grasp_mesh": f"parts/{pid}/grasp.obj",
    }


def make_task(
    root: Path, kind: str = "pick", *, task: Task | None = None, lift: float = 0.12
) -> Workspace:
    """A task folder with the plan stage's inputs for ``kind`` (see the module docstring)."""
    bimanual = kind == "lift2"
    ws = Workspace.create(root, task or Task(name=f"simple-{kind}", bimanual=bimanual))
    assets, track = ws.assets_dir, ws.track_dir
    s = _min_jerk((np.arange(FRAMES) - GRASP) / (RELEASE - GRASP))
    bump = np.sin(np.pi * s)
    parts, poses, hands, events, joints = [], [], [], [], []
    if kind == "pick":
        block = trimesh.creation.box((0.04, 0.04, 0.08))
        T0 = pose(xyz=(0.0, -0.05, 0.04))
        xyz = np.stack([0.10 * s, -0.05 + 0.10 * s, 0.04 + lift * bump], axis=1)
        q = Rotation.from_rotvec(np.outer(np.radians(30.0) * s, [0, 0, 1])).as_quat(
            scalar_first=True
        )
        parts.append(_write_part(assets, "block", block, T0, None))
        poses.append(np.concatenate([q, xyz], axis=1))
        other = trimesh.creation.box((0.05, 0.05, 0.10))
        T_other = pose(xyz=(-0.12, 0.08, 0.05))
        parts.append(_write_part(assets, "other", other, T_other, None))
        poses.append(np.repeat(T_other[None], FRAMES, 0))
        hands.append(("right", 0, np.array([[0.0, -0.02, 0.02], [0.0, 0.02, 0.02]])))
        events.append(
            {"hand": "right", "part": "block", "grasp_frame": GRASP, "release_frame": RELEASE}
        )
    elif kind == "slide":
        cabinet = trimesh.creation.box((0.24, 0.30, 0.16))
        T_cab = pose(xyz=(-0.10, 0.0, 0.08))
        drawer = trimesh.util.concatenate(
            [
                trimesh.creation.box((0.02, 0.26, 0.12)),
                trimesh.creation.box(
                    (0.012, 0.10, 0.012),
                    transform=trimesh.transformations.translation_matrix((0.035, 0, 0.02)),
                ),
                trimesh.creation.box(
                    (0.03, 0.012, 0.012),
                    transform=trimesh.transformations.translation_matrix((0.02, 0.045, 0.02)),
                ),
                trimesh.creation.box(
                    (0.03, 0.012, 0.012),
                    transform=trimesh.transformations.translation_matrix((0.02, -0.045, 0.02)),
                ),
            ]
        )
        T_dr = pose(xyz=(0.03, 0.0, 0.08))
        parts.append(_write_part(assets, "cabinet", cabinet, T_cab, None))
        parts.append(_write_part(assets, "drawer", drawer, T_dr, "cabinet"))
        poses.append(np.repeat(T_cab[None], FRAMES, 0))
        poses.append(np.stack([pose(xyz=(0.03 + 0.10 * v, 0.0, 0.08)) for v in s]))
        hands.append(("right", 1, np.array([[0.041, 0.0, 0.027], [0.029, 0.0, 0.013]])))
        events.append(
            {"hand": "right", "part": "drawer", "grasp_frame": GRASP, "release_frame": RELEASE}
        )
        joints.append(
            {
                "parent": "cabinet",
                "child": "drawer",
                "type": "prismatic",
                "axis_world": [1.0, 0.0, 0.0],
                "origin_world": [0.03, 0.0, 0.08],
                "range": [0.0, 0.2],
            }
        )
    elif kind == "lift2":
        bar = trimesh.util.concatenate(
            [
                trimesh.creation.box((0.30, 0.06, 0.04)),
                trimesh.creation.box(
                    (0.03, 0.03, 0.05),
                    transform=trimesh.transformations.translation_matrix((0.13, 0.0, 0.045)),
                ),
                trimesh.creation.box(
                    (0.03, 0.03, 0.05),
                    transform=trimesh.transformations.translation_matrix((-0.13, 0.0, 0.045)),
                ),
            ]
        )
        T0 = pose(xyz=(0.0, 0.0, 0.02))
        xyz = np.stack([np.zeros(FRAMES), 0.04 * s, 0.02 + 0.10 * bump + 0.02 * s], axis=1)
        parts.append(_write_part(assets, "bar", bar, T0, None))
        poses.append(np.concatenate([np.repeat([[1.0, 0, 0, 0]], FRAMES, 0), xyz], axis=1))
        hands.append(("left", 0, np.array([[0.13, -0.015, 0.05], [0.13, 0.015, 0.05]])))
        hands.append(("right", 0, np.array([[-0.13, -0.015, 0.05], [-0.13, 0.015, 0.05]])))
        events.append(
            {"hand": "left", "part": "bar", "grasp_frame": GRASP, "release_frame": RELEASE}
        )
        events.append(
            {"hand": "right", "part": "bar", "grasp_frame": GRASP, "release_frame": RELEASE}
        )
    else:
        raise ValueError(kind)
    (assets / "parts.json").write_text(json.dumps({"parts": parts}))
    write_manifest(ws, "reconstruct", "simple-fixture")

    T = np.stack(poses, axis=1)
    np.savez(
        track / "track.npz",
        part_ids=np.array([p["id"] for p in parts]),
        fps=np.float64(FPS),
        K=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
        T_world_cam=pose(xyz=(0.0, -0.6, 0.5)),
        T_world_part=T,
        T_cam_part=T,
        confidence=np.ones(T.shape[:2], np.float32),
        valid=np.ones(T.shape[:2], bool),
    )
    kp = np.full((FRAMES, len(hands), 21, 3), np.nan)
    for h, (_, p, tips_part) in enumerate(hands):
        for f in range(FRAMES):
            world = (Rotation.from_quat(T[f, p, :4], scalar_first=True).apply(tips_part)) + T[
                f, p, 4:
            ]
            kp[f, h, 4], kp[f, h, 8] = world[0], world[1]
            kp[f, h, 0] = world.mean(axis=0) + np.array([0.12, 0.0, 0.06])
    np.savez(
        track / "hands.npz",
        hand_names=np.array([h[0] for h in hands]),
        keypoints_2d=np.full((FRAMES, len(hands), 21, 2), np.nan),
        keypoints_3d=kp,
        score=np.ones((FRAMES, len(hands)), np.float32),
    )
    (track / "events.json").write_text(
        json.dumps({"hands": events, "low_confidence": [], "joints": joints})
    )
    write_manifest(ws, "track", "simple-fixture")
    return ws


def relative(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """``T_a^-1 * T_b`` (test helper)."""
    return compose(invert(T_a), T_b)
