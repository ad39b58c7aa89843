"""Read what ``r2r2r plan`` needs from ``assets/`` and ``track/`` (docs/formats.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh

from ..errors import R2R2RError
from ..task import Workspace

FloatArray = npt.NDArray[np.float64]
THUMB_TIP, INDEX_TIP, WRIST = 4, 8, 0


@dataclass(frozen=True, eq=False)
class Part:
    """One tracked part: ``mesh`` is its coarse grasp mesh in the part frame (metres)."""

    id: str
    name: str
    parent: str | None
    mesh: trimesh.Trimesh


@dataclass(frozen=True)
class HandEvent:
    """One hand's grasp: which part, from which demo frame to which."""

    hand: str
    part: str
    grasp_frame: int
    release_frame: int


@dataclass(frozen=True, eq=False)
class Joint:
    """An estimated articulation between two parts, in the world frame at demo time."""

    parent: str
    child: str
    type: str
    axis_world: FloatArray
    origin_world: FloatArray
    range: tuple[float, float]


@dataclass(frozen=True, eq=False)
class Demo:
    """The demonstration as the plan stage sees it.

    Attributes:
        parts: Tracked parts, in ``track.npz`` ``part_ids`` order.
        fps: Demo frame rate.
        T_world_part: ``(F, P, 7)`` part poses per demo frame.
        fingertips: ``(F, H, 2, 3)`` thumb and index tips per hand, world, NaN where unknown.
        wrists: ``(F, H, 3)`` wrist keypoints, world, NaN where unknown.
        hand_names: ``(H,)`` names of the hands in ``fingertips``.
        events: One entry per grasping hand.
        joints: Articulations (``fixed`` ones dropped).
    """

    parts: tuple[Part, ...]
    fps: float
    T_world_part: FloatArray
    fingertips: FloatArray
    wrists: FloatArray
    hand_names: tuple[str, ...]
    events: tuple[HandEvent, ...]
    joints: tuple[Joint, ...]

    @property
    def part_ids(self) -> tuple[str, ...]:
        return tuple(p.id for p in self.parts)

    def index(self, part_id: str) -> int:
        """Position of a part in :attr:`parts`."""
        return self.part_ids.index(part_id)

    def part(self, part_id: str) -> Part:
        return self.parts[self.index(part_id)]

    def joint_of(self, child: str) -> Joint | None:
        """The joint that moves ``child`` relative to its parent, if any."""
        return next((j for j in self.joints if j.child == child), None)


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise R2R2RError(f"{path} not found; run the {what} stage first") from None
    except (OSError, ValueError) as exc:
        raise R2R2RError(f"cannot read {path} ({exc}); re-run the {what} stage") from None


def _read_npz(path: Path, what: str, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise R2R2RError(f"{path} lacks {', '.join(missing)}; re-run the {what} stage")
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise R2R2RError(f"{path} not found; run the {what} stage first") from None
    except (OSError, ValueError) as exc:
        raise R2R2RError(f"cannot read {path} ({exc}); re-run the {what} stage") from None


def _load_mesh(path: Path) -> trimesh.Trimesh:
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for bad files
        raise R2R2RError(
            f"cannot read grasp mesh {path} ({exc}); re-run the reconstruct stage"
        ) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise R2R2RError(
            f"grasp mesh {path} is empty; re-run the reconstruct stage or fix the part"
        )
    # Geometry only: texture seams would keep coincident vertices apart.
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)


def load_demo(ws: Workspace) -> Demo:
    """Read parts, grasp meshes, the track, hands and events.

    Raises:
        R2R2RError: when a file is missing or inconsistent.
    """
    parts_doc = _read_json(ws.assets_dir / "parts.json", "reconstruct")
    by_id = {str(p["id"]): p for p in parts_doc.get("parts", [])}
    track = _read_npz(ws.track_dir / "track.npz", "track", ("part_ids", "fps", "T_world_part"))
    hands = _read_npz(ws.track_dir / "hands.npz", "track", ("hand_names", "keypoints_3d"))
    events_doc = _read_json(ws.track_dir / "events.json", "track")

    part_ids = [str(p) for p in track["part_ids"].tolist()]
    parts = []
    for pid in part_ids:
        entry = by_id.get(pid)
        if entry is None:
            raise R2R2RError(
                f"track.npz names part '{pid}' that assets/parts.json lacks; re-run the track stage"
            )
        rel = entry.get("grasp_mesh") or f"parts/{pid}/grasp.obj"
        mesh = _load_mesh(ws.assets_dir / rel)
        parent = entry.get("parent")
        parts.append(
            Part(pid, str(entry.get("name", pid)), None if parent is None else str(parent), mesh)
        )

    T = np.asarray(track["T_world_part"], np.float64)
    if T.ndim != 3 or T.shape[1:] != (len(parts), 7) or T.shape[0] < 2:
        raise R2R2RError(
            f"track.npz T_world_part has shape {T.shape}, expected (F, {len(parts)}, 7); re-run track"
        )
    if not np.all(np.isfinite(T)):
        raise R2R2RError("track.npz T_world_part has non-finite values; re-run the track stage")
    F = T.shape[0]

    kp = np.asarray(hands["keypoints_3d"], np.float64)
    hand_names = tuple(str(h) for h in hands["hand_names"].tolist())
    if kp.ndim != 4 or kp.shape[1:] != (len(hand_names), 21, 3):
        raise R2R2RError(
            f"hands.npz keypoints_3d has shape {kp.shape}, expected (F, H, 21, 3); re-run track"
        )
    full = np.full((F, len(hand_names), 21, 3), np.nan)
    n = min(F, kp.shape[0])
    full[:n] = kp[:n]
    fingertips = full[:, :, [THUMB_TIP, INDEX_TIP], :]
    wrists = full[:, :, WRIST, :]

    # events.json names parts (docs/formats.md); ids are accepted too.
    to_id = {p.name: p.id for p in parts} | {p.id: p.id for p in parts}
    events = []
    for h in events_doc.get("hands", []):
        part = to_id.get(str(h["part"]), str(h["part"]))
        if part not in part_ids:
            raise R2R2RError(
                f"events.json: hand '{h['hand']}' grasps unknown part '{part}'; re-run the track stage"
            )
        g, r = int(h["grasp_frame"]), int(h["release_frame"])
        if not 0 <= g < r < F:
            raise R2R2RError(
                f"events.json: hand '{h['hand']}' grasp/release frames {g}/{r} are not inside 0..{F - 1}"
            )
        events.append(HandEvent(str(h["hand"]), part, g, r))
    if not events:
        raise R2R2RError(
            "events.json has no grasp; fix the grasp events in the app or re-run the track stage"
        )
    joints = []
    for j in events_doc.get("joints", []):
        if j.get("type") == "fixed":
            continue
        if j.get("type") not in ("revolute", "prismatic"):
            raise R2R2RError(
                f"events.json: joint type '{j.get('type')}' is not revolute, prismatic or fixed"
            )
        axis = np.asarray(j["axis_world"], np.float64)
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise R2R2RError(f"events.json: joint {j['parent']}->{j['child']} has a zero axis")
        lo, hi = (float(v) for v in j.get("range", (-np.inf, np.inf)))
        joints.append(
            Joint(
                to_id.get(str(j["parent"]), str(j["parent"])),
                to_id.get(str(j["child"]), str(j["child"])),
                str(j["type"]),
                axis / norm,
                np.asarray(j["origin_world"], np.float64),
                (lo, hi),
            )
        )
    return Demo(
        parts=tuple(parts),
        fps=float(track["fps"]),
        T_world_part=T,
        fingertips=fingertips,
        wrists=wrists,
        hand_names=hand_names,
        events=tuple(events),
        joints=tuple(joints),
    )
