"""r2r2r's own files inside a LeRobot dataset's ``meta/`` folder, and crash recovery.

LeRobot (v3.0) keeps no per-episode user metadata, so r2r2r adds:

- ``meta/r2r2r.json``: the :class:`DatasetRecord` (schema, joint limits, robot model).
- ``meta/r2r2r_episodes.jsonl``: one :class:`EpisodeRecord` per LeRobot episode, in
  ``episode_index`` order.
- ``meta/r2r2r_checkpoint.json``: the last consistent state (:class:`Checkpoint`):
  how many episodes, every data/video/episode-metadata file and its size, and a
  snapshot of the files LeRobot rewrites in place (``info.json``, ``stats.json``,
  ``tasks.parquet``) under ``meta/r2r2r_snapshots/<n>/``.

A LeRobot writer appends episodes to files it keeps open and only closes in
``finalize()``; a killed process leaves parquet files without a footer, half
concatenated videos and ``info.json`` counters ahead of the episode metadata.
:func:`restore_checkpoint` rolls such a folder back to its checkpoint.
"""

from __future__ import annotations

import contextlib
import json
import shutil
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from ..task._atomic import write_bytes_atomic, write_text_atomic
from .episode import VideoCodec

META_JSON = "meta/r2r2r.json"
EPISODES_JSONL = "meta/r2r2r_episodes.jsonl"
CHECKPOINT_JSON = "meta/r2r2r_checkpoint.json"
SNAPSHOTS_DIR = "meta/r2r2r_snapshots"
FORMAT_VERSION = 1

# Files LeRobot rewrites in place (snapshotted), and folders it only ever adds files to.
MUTABLE = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")
APPEND_ONLY = ("data", "videos", "meta/episodes")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class EpisodeRecord(_Model):
    """What r2r2r knows about one LeRobot episode beyond its frames."""

    episode_index: int
    index: int
    seed: int
    length: int
    task: str
    source_demo: str = ""
    grasped: list[str | None] = []
    randomisation: dict[str, Any] = {}
    phase_source: Literal["plan", "gripper"] = "plan"
    physics: dict[str, Any] | None = None


class DatasetRecord(_Model):
    """The dataset-level facts ``r2r2r validate`` and ``r2r2r export`` need."""

    format_version: int = FORMAT_VERSION
    robot: str
    fps: int
    cameras: list[str]
    height: int
    width: int
    joint_names: list[str]
    joint_limits: list[tuple[float | None, float | None] | None] | None
    gripper_joints: list[str]
    n_eef: int
    part_ids: list[str]
    action: Literal["joint", "eef_absolute", "eef_delta"]
    action_names: list[str]
    kinematics: dict[str, Any] | None = None
    video_codec: VideoCodec = "av1"  # datasets written before the option had AV1
    video_encoder: dict[str, Any] | None = None  # LeRobot's RGBEncoderConfig fields


class Checkpoint(_Model):
    """A consistent state of the dataset folder."""

    episodes: int
    files: dict[str, int]
    snapshot: str
    closed: bool = False


def read_dataset_record(root: Path) -> DatasetRecord | None:
    try:
        return DatasetRecord.model_validate_json((root / META_JSON).read_text())
    except FileNotFoundError:
        return None


def write_dataset_record(root: Path, record: DatasetRecord) -> None:
    (root / "meta").mkdir(parents=True, exist_ok=True)
    write_text_atomic(root / META_JSON, record.model_dump_json(indent=2) + "\n")


def read_episode_records(root: Path) -> list[EpisodeRecord]:
    try:
        text = (root / EPISODES_JSONL).read_text()
    except FileNotFoundError:
        return []
    return [EpisodeRecord.model_validate_json(line) for line in text.splitlines() if line.strip()]


def write_episode_records(root: Path, records: list[EpisodeRecord]) -> None:
    (root / "meta").mkdir(parents=True, exist_ok=True)
    text = "".join(r.model_dump_json() + "\n" for r in records)
    write_text_atomic(root / EPISODES_JSONL, text)


def read_checkpoint(root: Path) -> Checkpoint | None:
    try:
        return Checkpoint.model_validate_json((root / CHECKPOINT_JSON).read_text())
    except FileNotFoundError:
        return None


def _append_only_files(root: Path) -> dict[str, int]:
    files: dict[str, int] = {}
    for top in APPEND_ONLY:
        base = root / top
        if base.is_dir():
            for f in sorted(base.rglob("*")):
                if f.is_file():
                    files[f.relative_to(root).as_posix()] = f.stat().st_size
    return files


def write_checkpoint(
    root: Path, episodes: list[EpisodeRecord], *, closed: bool = False
) -> Checkpoint:
    """Commit the folder's current (finalized) state; call only between LeRobot sessions.

    Order matters: episode records, then the snapshot, then the checkpoint file
    (the commit point), then older snapshots are dropped.
    """
    write_episode_records(root, episodes)
    name = f"{len(episodes):08d}"
    snap = root / SNAPSHOTS_DIR / name
    if snap.exists():
        shutil.rmtree(snap)
    snap.mkdir(parents=True)
    for rel in MUTABLE:
        src = root / rel
        if src.is_file():
            write_bytes_atomic(snap / Path(rel).name, src.read_bytes())
    ckpt = Checkpoint(
        episodes=len(episodes),
        files=_append_only_files(root),
        snapshot=f"{SNAPSHOTS_DIR}/{name}",
        closed=closed,
    )
    write_text_atomic(root / CHECKPOINT_JSON, ckpt.model_dump_json(indent=1) + "\n")
    for old in (root / SNAPSHOTS_DIR).iterdir():
        if old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return ckpt


class DamagedDataset(Exception):
    """The folder cannot be rolled back to its checkpoint."""


def restore_checkpoint(root: Path) -> tuple[Checkpoint, list[EpisodeRecord]] | None:
    """Roll ``root`` back to its last checkpoint; None when it has none.

    Deletes every data/video/episode-metadata file the checkpoint does not list
    (what an interrupted session wrote), LeRobot's staging folders (``images/``,
    ``tmp*``), restores the in-place files from the snapshot and truncates the
    episode records.

    Raises:
        DamagedDataset: when a file the checkpoint lists is missing or changed size.
    """
    ckpt = read_checkpoint(root)
    if ckpt is None:
        return None
    for rel, size in ckpt.files.items():
        f = root / rel
        if not f.is_file() or f.stat().st_size != size:
            raise DamagedDataset(f"{rel} is missing or changed since the last checkpoint")
    for rel in _append_only_files(root):
        if rel not in ckpt.files:
            (root / rel).unlink()
    for top in APPEND_ONLY:
        base = root / top
        if base.is_dir():
            for d in sorted((p for p in base.rglob("*") if p.is_dir()), reverse=True):
                with contextlib.suppress(OSError):
                    d.rmdir()
    for child in root.iterdir():
        if child.is_dir() and (child.name == "images" or child.name.startswith("tmp")):
            shutil.rmtree(child, ignore_errors=True)
    snap = root / ckpt.snapshot
    if not snap.is_dir():
        raise DamagedDataset(f"checkpoint snapshot {ckpt.snapshot} is missing")
    for rel in MUTABLE:
        saved = snap / Path(rel).name
        if saved.is_file():
            write_bytes_atomic(root / rel, saved.read_bytes())
        else:
            (root / rel).unlink(missing_ok=True)
    records = read_episode_records(root)
    if len(records) < ckpt.episodes:
        raise DamagedDataset("the episode records are shorter than the checkpoint")
    records = records[: ckpt.episodes]
    write_episode_records(root, records)
    return ckpt, records


def dump_json(obj: Any) -> str:
    return json.dumps(obj, allow_nan=False, sort_keys=True)
