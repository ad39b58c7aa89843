"""Read-only views of the files the stages write (``docs/formats.md``), for display.

Each loader returns None when its file is absent (the stage has not run) and
raises :class:`R2R2RError` when it is there but unreadable.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from pipeline.errors import R2R2RError
from pipeline.task import Workspace

F64 = npt.NDArray[np.float64]

# Colour per part index: distinct, readable on white and on the scan.
PALETTE: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75),
    (60, 180, 75),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (0, 128, 128),
    (170, 110, 40),
)


def colour(i: int) -> tuple[int, int, int]:
    """A stable colour for part/group index ``i`` (grey for -1: table/background)."""
    return (160, 160, 160) if i < 0 else PALETTE[i % len(PALETTE)]


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, json.JSONDecodeError) as exc:
        raise R2R2RError(f"cannot read {path}: {exc}; re-run the stage that writes it") from None


def _read_npz(path: Path) -> dict[str, np.ndarray] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise R2R2RError(f"cannot read {path}: {exc}; re-run the stage that writes it") from None


@dataclass(frozen=True)
class PartInfo:
    """One entry of ``assets/parts.json``.

    Attributes:
        id: Part id as written (stringified).
        name: Human name.
        role: ``part`` / ``table`` / ``background``.
        parent: Parent part id or None (a top-level object).
        groups: Leaf-group ids of the part.
        T_world_part: (7,) pose at scan time.
        extent: (3,) bounding-box size, metres.
        render_mesh: Absolute path of the render mesh, if any.
        grasp_mesh: Absolute path of the grasp mesh, if any.
        index: Position in parts.json (colour index).
    """

    id: str
    name: str
    role: str
    parent: str | None
    groups: tuple[str, ...]
    T_world_part: F64
    extent: F64
    render_mesh: Path | None
    grasp_mesh: Path | None
    index: int


def load_parts(ws: Workspace) -> list[PartInfo] | None:
    """``assets/parts.json``."""
    raw = _read_json(ws.assets_dir / "parts.json")
    if raw is None:
        return None
    out = []
    try:
        for i, p in enumerate(raw["parts"]):

            def asset(key: str, p: dict[str, Any] = p) -> Path | None:
                rel = p.get(key)
                if not rel:
                    return None
                path = (ws.assets_dir / rel).resolve()
                return path if path.is_file() else None

            out.append(
                PartInfo(
                    id=str(p["id"]),
                    name=str(p.get("name", p["id"])),
                    role=str(p.get("role", "part")),
                    parent=None if p.get("parent") is None else str(p["parent"]),
                    groups=tuple(str(g) for g in p.get("groups", ())),
                    T_world_part=np.asarray(
                        p.get("T_world_part", [1, 0, 0, 0, 0, 0, 0]), dtype=np.float64
                    ),
                    extent=np.asarray(p.get("extent", [0.05, 0.05, 0.05]), dtype=np.float64),
                    render_mesh=asset("render_mesh"),
                    grasp_mesh=asset("grasp_mesh"),
                    index=i,
                )
            )
    except (KeyError, TypeError, ValueError) as exc:
        raise R2R2RError(
            f"assets/parts.json is malformed ({exc}); re-run r2r2r reconstruct"
        ) from None
    return out


@dataclass(frozen=True)
class Points:
    """``assets/points.npz``: world points, colours, leaf group per point (-1 table/background)."""

    xyz: npt.NDArray[np.float32]
    rgb: npt.NDArray[np.uint8]
    group: npt.NDArray[np.int32]


def load_points(ws: Workspace) -> Points | None:
    z = _read_npz(ws.assets_dir / "points.npz")
    if z is None:
        return None
    xyz = np.asarray(z["xyz"], dtype=np.float32).reshape(-1, 3)
    rgb = np.asarray(z.get("rgb", np.full_like(xyz, 200)), dtype=np.uint8).reshape(-1, 3)
    group = np.asarray(z.get("group", np.zeros(len(xyz))), dtype=np.int32).reshape(-1)
    return Points(xyz, rgb, group)


@dataclass(frozen=True)
class ScanCamera:
    file: str
    K: F64
    T_world_cam: F64


@dataclass(frozen=True)
class ScanCameras:
    width: int
    height: int
    cameras: tuple[ScanCamera, ...]


def load_cameras(ws: Workspace) -> ScanCameras | None:
    """``assets/cameras.json`` (registered images only)."""
    raw = _read_json(ws.assets_dir / "cameras.json")
    if raw is None:
        return None
    cams = []
    for im in raw.get("images", []):
        if im.get("T_world_cam") is None or not im.get("registered", True):
            continue
        cams.append(
            ScanCamera(
                str(im.get("file", "")),
                np.asarray(im["K"], dtype=np.float64).reshape(3, 3),
                np.asarray(im["T_world_cam"], dtype=np.float64),
            )
        )
    return ScanCameras(int(raw.get("width", 640)), int(raw.get("height", 480)), tuple(cams))


def load_hierarchy(ws: Workspace) -> dict[str, Any] | None:
    """``assets/hierarchy.json`` as parsed JSON."""
    return _read_json(ws.assets_dir / "hierarchy.json")


def load_table(ws: Workspace) -> dict[str, Any] | None:
    """``assets/table.json`` as parsed JSON."""
    return _read_json(ws.assets_dir / "table.json")


@dataclass(frozen=True)
class Track:
    """``track/track.npz``.

    Attributes:
        part_ids: (P,) part ids (stringified), matching parts.json.
        fps: Demo frame rate.
        K: (3, 3) demo camera intrinsics.
        T_world_cam: (7,) demo camera pose.
        T_world_part: (F, P, 7).
        confidence: (F, P) in [0, 1].
        valid: (F, P) bool.
    """

    part_ids: tuple[str, ...]
    fps: float
    K: F64
    T_world_cam: F64
    T_world_part: F64
    confidence: npt.NDArray[np.float32]
    valid: npt.NDArray[np.bool_]

    @property
    def frames(self) -> int:
        return int(self.T_world_part.shape[0])


def load_track(ws: Workspace) -> Track | None:
    z = _read_npz(ws.track_dir / "track.npz")
    if z is None:
        return None
    try:
        T = np.asarray(z["T_world_part"], dtype=np.float64)
        F, P = T.shape[:2]
        return Track(
            part_ids=tuple(str(p) for p in np.asarray(z["part_ids"]).reshape(-1)),
            fps=float(z.get("fps", 30.0)),
            K=np.asarray(z["K"], dtype=np.float64).reshape(3, 3),
            T_world_cam=np.asarray(z["T_world_cam"], dtype=np.float64).reshape(7),
            T_world_part=T,
            confidence=np.asarray(z.get("confidence", np.ones((F, P))), dtype=np.float32),
            valid=np.asarray(z.get("valid", np.ones((F, P), bool)), dtype=bool),
        )
    except (KeyError, ValueError) as exc:
        raise R2R2RError(f"track/track.npz is malformed ({exc}); re-run r2r2r track") from None


@dataclass(frozen=True)
class Hands:
    """``track/hands.npz``: (F, H, 21, 2) pixels and (F, H, 21, 3) world keypoints (NaN unseen)."""

    hand_names: tuple[str, ...]
    keypoints_2d: npt.NDArray[np.float64]
    keypoints_3d: npt.NDArray[np.float64]


def load_hands(ws: Workspace) -> Hands | None:
    z = _read_npz(ws.track_dir / "hands.npz")
    if z is None:
        return None
    names = tuple(str(h) for h in np.asarray(z.get("hand_names", np.array(["right"]))).reshape(-1))
    k2 = np.asarray(z.get("keypoints_2d", np.zeros((0, len(names), 21, 2))), dtype=np.float64)
    k3 = np.asarray(z.get("keypoints_3d", np.full((*k2.shape[:-1], 3), np.nan)), dtype=np.float64)
    return Hands(names, k2, k3)


def load_events(ws: Workspace) -> dict[str, Any] | None:
    """``track/events.json`` as parsed JSON."""
    return _read_json(ws.track_dir / "events.json")


def list_episodes(ws: Workspace) -> list[int]:
    """Indices of the planned episodes (``plans/episode_<i>.npz``), sorted."""
    out = []
    for path in ws.plans_dir.glob("episode_*.npz"):
        try:
            out.append(int(path.stem.split("_", 1)[1]))
        except ValueError:
            continue
    return sorted(out)


@dataclass(frozen=True)
class Episode:
    """One ``plans/episode_<i>.npz``."""

    index: int
    robot: str
    joint_names: tuple[str, ...]
    qpos: F64
    gripper: npt.NDArray[np.float32]
    part_ids: tuple[str, ...]
    T_world_part: F64
    phase: npt.NDArray[np.uint8]
    fps: float
    placement_json: str
    T_world_base: F64 | None = None

    @property
    def steps(self) -> int:
        return int(self.qpos.shape[0])


def load_episode(ws: Workspace, index: int) -> Episode | None:
    z = _read_npz(ws.plans_dir / f"episode_{index:06d}.npz")
    if z is None:
        return None
    try:
        return Episode(
            index=index,
            robot=str(z.get("robot", "")),
            joint_names=tuple(str(j) for j in np.asarray(z["joint_names"]).reshape(-1)),
            qpos=np.asarray(z["qpos"], dtype=np.float64),
            gripper=np.asarray(z.get("gripper", np.zeros(len(z["qpos"]))), dtype=np.float32),
            part_ids=tuple(str(p) for p in np.asarray(z.get("part_ids", np.array([]))).reshape(-1)),
            T_world_part=np.asarray(
                z.get("T_world_part", np.zeros((len(z["qpos"]), 0, 7))), dtype=np.float64
            ),
            phase=np.asarray(z.get("phase", np.zeros(len(z["qpos"]))), dtype=np.uint8),
            fps=float(z.get("fps", 30.0)),
            placement_json=str(z.get("placement_json", "")),
            T_world_base=np.asarray(z["T_world_base"], np.float64).reshape(7)
            if "T_world_base" in z
            else None,
        )
    except (KeyError, ValueError) as exc:
        raise R2R2RError(
            f"plans/episode_{index:06d}.npz is malformed ({exc}); re-run r2r2r plan"
        ) from None


def load_rejected(ws: Workspace) -> dict[int, str]:
    """``plans/rejected.json`` as ``{episode: reason}``."""
    raw = _read_json(ws.plans_dir / "rejected.json")
    if not isinstance(raw, list):
        return {}
    return {
        int(r["episode"]): str(r.get("reason", ""))
        for r in raw
        if isinstance(r, dict) and "episode" in r
    }
