"""Build a synthetic example task: scan photos, demo video and exact ground truth.

``build_example`` writes a complete task workspace (``task.json``,
``inputs/scan/*.jpg``, ``inputs/demo.mp4``, ``ground_truth/``) rendered with
MuJoCo offscreen. It is deterministic from the seed and cached: a folder that
already holds a finished build with the same name, size, seed and code
version is returned at once.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import R2R2RError
from ..geometry.poses import compose, invert, look_at, transform_points
from ..progress import ProgressFn, report
from ..task import Task, Workspace
from ..task.sections.reconstruct import ReconstructSettings, ScaleHint
from ._hand import HandPose, hand_capsules
from ._io import save_jpeg, save_json, save_npz, write_video
from ._scene import Environment, SceneRenderer, intrinsics
from ._tasks import BUILDERS, T_CARRY, T_OPEN, TaskScene
from ._textures import fabric_texture, wall_texture, wood_texture

Size = Literal["small", "full"]
EXAMPLES: tuple[str, ...] = tuple(BUILDERS)
REPO_ROOT = Path(__file__).resolve().parents[2]
MARKER = "build.json"


@dataclass(frozen=True)
class SizeSpec:
    """How big a build is: scan photos and resolution, demo length and resolution, texture sizes."""

    scan_photos: int
    scan_width: int
    scan_height: int
    demo_seconds: float
    demo_width: int
    demo_height: int
    fps: int
    texture: int
    env_texture: int
    mask_every: int


SIZES: dict[str, SizeSpec] = {
    "full": SizeSpec(60, 1280, 960, 8.0, 640, 480, 30, 1024, 2048, 10),
    "small": SizeSpec(24, 640, 480, 4.0, 640, 480, 30, 512, 2048, 10),
}
SCAN_FOVY_DEG = 52.0
DEMO_FOVY_DEG = 50.0
SCAN_MASKS = 4


def default_root(name: str, size: Size) -> Path:
    """``examples/tasks/<name>`` for the full build, ``.cache/examples/<name>-small`` for small."""
    if size == "full":
        return REPO_ROOT / "examples" / "tasks" / name
    return REPO_ROOT / ".cache" / "examples" / f"{name}-{size}"


def code_version() -> str:
    """sha256 of this package's rendering code: a change invalidates every cached build."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for f in sorted(here.glob("*.py")):
        if f.name not in ("command.py", "__init__.py"):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def build_example(
    name: str,
    root: Path | str | None = None,
    *,
    size: Size = "small",
    seed: int = 0,
    progress: ProgressFn | None = None,
) -> Workspace:
    """Build (or return the cached) example task ``name`` and open it as a workspace.

    Args:
        name: One of :data:`EXAMPLES`.
        root: Task folder; defaults to :func:`default_root`.
        size: ``"small"`` (fast, for tests) or ``"full"``.
        seed: Everything random (textures, cameras, blur) follows it.
        progress: Optional progress callback (stage ``"demo"``).

    A folder built with other parameters or an older code version is rebuilt
    from scratch and swapped in whole (stage outputs in it go too: they were
    made from inputs that no longer exist).

    Raises:
        R2R2RError: for an unknown name or size, or a root that holds something else.
    """
    if name not in BUILDERS:
        raise R2R2RError(f"unknown example '{name}'; choose one of {', '.join(EXAMPLES)}")
    if size not in SIZES:
        raise R2R2RError(f"unknown size '{size}'; use 'small' or 'full'")
    path = Path(root).expanduser().resolve() if root is not None else default_root(name, size)
    params = {"task": name, "size": size, "seed": int(seed), "code": code_version()}
    path.parent.mkdir(parents=True, exist_ok=True)
    with _locked(path.parent / f".{path.name}.lock"):
        if _marker(path) == params:
            return Workspace.open(path)
        if path.exists() and _marker(path) is None and any(path.iterdir()):
            raise R2R2RError(
                f"{path} exists and is not a synthetic example; pass another root or remove it"
            )
        # Under the lock no one else builds here: leftovers of killed builds can go.
        for stale in [
            *path.parent.glob(f".{path.name}.build-*"),
            *path.parent.glob(f".{path.name}.old-*"),
        ]:
            shutil.rmtree(stale, ignore_errors=True)
        tmp = path.parent / f".{path.name}.build-{os.getpid()}"
        try:
            _build(name, tmp, SIZES[size], int(seed), params, progress)
            old = path.parent / f".{path.name}.old-{os.getpid()}"
            if path.exists():
                path.rename(old)
            tmp.rename(path)
            shutil.rmtree(old, ignore_errors=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return Workspace.open(path)


@contextlib.contextmanager
def _locked(lock: Path) -> Iterator[None]:
    with lock.open("a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _marker(path: Path) -> dict | None:
    try:
        return json.loads((path / "ground_truth" / MARKER).read_text())
    except (OSError, ValueError):
        return None


def _environment(rng: np.random.Generator, size: SizeSpec) -> Environment:
    return Environment(
        table=wood_texture(rng, size.env_texture),
        wall=wall_texture(rng, size.env_texture),
        floor=fabric_texture(rng, 512),
    )


def scan_cameras(scene: TaskScene, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """A handheld orbit: one turn and a bit around the objects, heights and distances varying."""
    target = np.asarray(scene.target)
    cams = []
    for i in range(n):
        az = 2 * np.pi * (i / n) * 1.08 + rng.normal(0, 0.04) - np.pi / 2
        elev = np.radians(32 + 16 * np.sin(3 * az + 0.5) + rng.normal(0, 3))
        dist = scene.scan_distance * (1 + 0.14 * np.cos(2 * az) + rng.normal(0, 0.05))
        eye = target + dist * np.array(
            [np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)]
        )
        aim = target + rng.normal(0, 0.025, 3) * np.array([1, 1, 0.6])
        cams.append(look_at(eye, aim, roll_deg=float(rng.normal(0, 4))))
    return cams


def demo_camera(scene: TaskScene, rng: np.random.Generator) -> np.ndarray:
    """A static camera in front of the table, 0.55-0.8 m away, looking down at ~42-50 degrees."""
    az = np.radians(-90 + rng.uniform(-12, 12))
    elev = np.radians(scene.demo_elevation_deg + rng.uniform(-4, 4))
    dist = scene.demo_distance
    target = np.asarray(scene.target) + np.array([0.0, 0.0, -0.02])
    eye = target + dist * np.array(
        [np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)]
    )
    return look_at(eye, target)


def _photo(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Phone-like capture: exposure and gamma jitter, occasional slight blur, sensor noise."""
    import cv2

    img = rgb.astype(np.float32) / 255
    img = np.clip(img * rng.uniform(0.85, 1.15), 0, 1) ** rng.uniform(0.9, 1.1)
    if rng.random() < 0.4:
        img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.4, 1.2)))
    img = img + rng.normal(0, 0.008, img.shape).astype(np.float32)
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def _fingertips(
    scene: TaskScene, hands: list[HandPose], K: np.ndarray, T_cam_world: np.ndarray, w: int, h: int
) -> np.ndarray:
    """``(H, 2, 3)`` thumb and index tips in the world; NaN where both are outside the image."""
    out = np.full((len(scene.grasps), 2, 3), np.nan)
    for k, (spec, hp) in enumerate(zip(scene.hands, hands, strict=True)):
        _, tips = hand_capsules(hp.closure, spec.curl, left=spec.name == "left")
        world = transform_points(hp.T_world_hand, np.stack([tips["thumb"], tips["index"]]))
        cam = transform_points(T_cam_world, world)
        uv = cam[:, :2] / cam[:, 2:3] * np.array([K[0, 0], K[1, 1]]) + K[:2, 2]
        inside = (
            (cam[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        )
        if inside.any():
            out[k] = world
    return out


def _build(
    name: str, root: Path, size: SizeSpec, seed: int, params: dict, progress: ProgressFn | None
) -> None:
    started, cpu_started = time.perf_counter(), time.process_time()
    rng = np.random.default_rng([seed, EXAMPLES.index(name)])
    scene = BUILDERS[name](rng, size.texture)
    env = _environment(rng, size)
    # What a person would type in before reconstruction: the instruction, bimanual and a
    # ruler-measured scale hint. Placements are keyed by part names, which exist only once
    # reconstruct has found the parts, so the defaults apply until someone names them.
    task = Task(
        name=name,
        instruction=scene.instruction,
        bimanual=scene.bimanual,
        reconstruct=ReconstructSettings(
            scale=ScaleHint(kind="object_extent", distance_m=round(scene.largest_extent(), 3))
        ),
    )
    ws = Workspace.create(root, task)
    gt = ws.ground_truth_dir
    (gt / "meshes").mkdir(parents=True)
    scan_dir = ws.scan_path(task)
    scan_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    # Meshes.
    for part in scene.parts:
        for fname, data in part.obj_files().items():
            (gt / "meshes" / fname).write_bytes(data)
    T_scan = np.stack([scene.T_world_part_scan[p] for p in scene.part_names])

    # Scan photos.
    total = size.scan_photos + int(size.demo_seconds * size.fps)
    t0 = time.perf_counter()
    K_scan = intrinsics(size.scan_width, size.scan_height, SCAN_FOVY_DEG)
    renderer = SceneRenderer(scene.parts, scene.hands, env, size.scan_width, size.scan_height)
    cams = scan_cameras(scene, rng, size.scan_photos)
    mask_idx = set(np.linspace(0, size.scan_photos - 1, SCAN_MASKS).round().astype(int).tolist())
    images, scan_masks, mask_files = [], [], []
    renderer.set_state(T_scan)
    for i, T_wc in enumerate(cams):
        renderer.set_camera(T_wc, K_scan)
        fname = f"scan_{i:03d}.jpg"
        save_jpeg(scan_dir / fname, _photo(renderer.rgb(), rng))
        if i in mask_idx:
            scan_masks.append(renderer.labels())
            mask_files.append(fname)
        images.append({"file": fname, "T_world_cam": [float(v) for v in T_wc]})
        report(progress, "demo", i + 1, total, f"{name}: scan photo {i + 1}/{size.scan_photos}")
    renderer.close()
    timings["scan_s"] = time.perf_counter() - t0

    # Demo video.
    t0 = time.perf_counter()
    F = round(size.demo_seconds * size.fps)
    K = intrinsics(size.demo_width, size.demo_height, DEMO_FOVY_DEG)
    T_wc = demo_camera(scene, rng)
    T_cw = invert(T_wc)
    renderer = SceneRenderer(scene.parts, scene.hands, env, size.demo_width, size.demo_height)
    renderer.set_camera(T_wc, K)
    times = np.arange(F) / (F - 1)
    T_world_part = np.stack([scene.part_poses(float(t)) for t in times])
    hands = [scene.hand_poses(float(t)) for t in times]
    T_world_hand = np.stack([np.stack([h.T_world_hand for h in hs]) for hs in hands])
    closure = np.array([[h.closure for h in hs] for hs in hands])
    tips = np.stack(
        [_fingertips(scene, hs, K, T_cw, size.demo_width, size.demo_height) for hs in hands]
    )
    mask_frames = np.arange(0, F, size.mask_every)
    demo_masks: list[np.ndarray] = []

    def frames() -> Iterator[np.ndarray]:
        for f in range(F):
            renderer.set_state(T_world_part[f], hands[f])
            if f in mask_frames:
                demo_masks.append(renderer.labels())
            report(
                progress, "demo", size.scan_photos + f + 1, total, f"{name}: demo frame {f + 1}/{F}"
            )
            yield renderer.rgb()

    write_video(ws.demo_path(task), frames(), size.fps, size.demo_width, size.demo_height)
    renderer.close()
    timings["demo_s"] = time.perf_counter() - t0

    # Ground truth.
    grasp_frame = int(np.searchsorted(times, T_CARRY[0]))
    release_frame = int(np.searchsorted(times, T_OPEN[0]))
    scene_json = {
        "task": name,
        "seed": seed,
        "parts": [
            {
                "name": p,
                "mesh": f"meshes/{p}.obj",
                "texture": f"meshes/{p}.png",
                "parent": scene.parents[p],
                "T_world_part_scan": [float(v) for v in scene.T_world_part_scan[p]],
            }
            for p in scene.part_names
        ],
        "joints": [
            {
                "parent": j.parent,
                "child": j.child,
                "type": j.type,
                "axis_world": list(j.axis_world),
                "origin_world": list(j.origin_world),
                "range": list(j.range),
            }
            for j in scene.joints
        ],
        "joint_values": list(scene.joint_values) if scene.joint_values else None,
        "hands": [g.hand for g in scene.grasps],
        "grasped": {g.hand: g.part for g in scene.grasps},
        "grasp_frame": {g.hand: grasp_frame for g in scene.grasps},
        "release_frame": {g.hand: release_frame for g in scene.grasps},
        "instruction": scene.instruction,
    }
    save_json(gt / "scene.json", scene_json)
    save_json(
        gt / "scan_cameras.json",
        {
            "width": size.scan_width,
            "height": size.scan_height,
            "K": K_scan.tolist(),
            "images": images,
        },
    )
    T_cam_part = compose(T_cw[None, None], T_world_part)
    save_npz(
        gt / "demo.npz",
        {
            "K": K,
            "width": np.int64(size.demo_width),
            "height": np.int64(size.demo_height),
            "fps": np.float64(size.fps),
            "T_world_cam": T_wc,
            "part_names": np.array(scene.part_names),
            "T_world_part": T_world_part,
            "T_cam_part": T_cam_part,
            "fingertips_world": tips,
            "hand_names": np.array([g.hand for g in scene.grasps]),
            "T_world_hand": T_world_hand,
            "closure": closure,
        },
    )
    save_npz(
        gt / "demo_masks.npz", {"frames": mask_frames, "masks": np.stack(demo_masks)}, compress=True
    )
    save_npz(
        gt / "scan_masks.npz",
        {"files": np.array(mask_files), "masks": np.stack(scan_masks)},
        compress=True,
    )
    timings["total_s"] = time.perf_counter() - started
    timings["cpu_s"] = time.process_time() - cpu_started  # all threads, llvmpipe's included
    # Timings vary run to run; keep them out of the byte-identical ground truth.
    save_json(root / "cache" / "synthetic_timings.json", timings)
    save_json(gt / MARKER, params)
