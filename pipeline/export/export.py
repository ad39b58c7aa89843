"""``r2r2r export``: copy a task's dataset out of the workspace, whole, subset, or zipped.

The output is a self-contained LeRobot v3.0 dataset (r2r2r's per-episode
records included, its internal checkpoint files left out). A subset (the first
N episodes, or without the episodes that failed the physics check) is cut with
LeRobot's own ``delete_episodes``. Everything is built in a temporary folder
next to the output and renamed into place at the end.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import R2R2RError
from ..progress import ProgressFn, report
from ..task import Workspace
from . import _sidecar as sc
from ._lerobot import open_dataset, repo_id_for
from .physics import PhysicsResult, PhysicsSummary, check_dataset, load_part_meshes, summarise

INTERNAL = (sc.CHECKPOINT_JSON, sc.SNAPSHOTS_DIR)
DEFAULT_ZIP_LIMIT_MB = 2048.0


@dataclass(frozen=True)
class ExportResult:
    """What was written.

    Attributes:
        out: The dataset folder or the ``.zip`` file.
        episodes: Episodes exported.
        frames: Frames exported.
        bytes: Size of the output on disk.
        zipped: Whether ``out`` is a zip archive.
        dropped: LeRobot episode indices of the source that were left out.
        physics: Pass rate of the physics check, when it ran.
    """

    out: Path
    episodes: int
    frames: int
    bytes: int
    zipped: bool
    dropped: tuple[int, ...]
    physics: PhysicsSummary | None = None


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists():
        p = p.parent
    return p


def check_output(out: Path, *, zipped: bool, src: Path) -> Path:
    """The final output path (``.zip`` added when zipping); refuse unusable ones.

    Raises:
        R2R2RError: when the output is a file, not empty, inside the dataset, or not writable.
    """
    out = Path(out).expanduser().resolve()
    if zipped and out.suffix != ".zip":
        out = out.with_name(out.name + ".zip")
    if out == src or src in out.parents:
        raise R2R2RError(
            f"--out {out} is inside the dataset it would copy; choose a folder outside it"
        )
    if zipped:
        if out.exists():
            raise R2R2RError(f"--out {out} already exists; choose a new file name")
    elif out.is_file():
        raise R2R2RError(f"--out {out} is a file; give a folder (new or empty)")
    elif out.is_dir() and any(out.iterdir()):
        raise R2R2RError(f"--out {out} is not empty; give a new or empty folder")
    base = _nearest_existing(out.parent if not out.exists() else out)
    if not base.is_dir():
        raise R2R2RError(f"--out {out}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise R2R2RError(f"--out {out}: cannot write in {base}; choose a writable place")
    return out


def _size(root: Path) -> int:
    return sum(f.stat().st_size for f in root.rglob("*") if f.is_file())


def _copy_public(src: Path, dst: Path) -> None:
    """Copy the dataset without r2r2r's checkpoint files."""

    def ignore(folder: str, names: list[str]) -> list[str]:
        rel = Path(folder).relative_to(src)
        return [n for n in names if (rel / n).as_posix() in INTERNAL]

    dst.mkdir(parents=True)
    for top in ("meta", "data", "videos"):
        if (src / top).is_dir():
            shutil.copytree(src / top, dst / top, ignore=ignore)


def _subset(src: Path, dst: Path, drop: list[int]) -> None:
    """LeRobot's ``delete_episodes`` into ``dst`` (must not exist), plus r2r2r's records."""
    from lerobot.datasets.dataset_tools import delete_episodes

    delete_episodes(
        open_dataset(src), episode_indices=drop, output_dir=dst, repo_id=repo_id_for(dst.name)
    )
    record = sc.read_dataset_record(src)
    if record is not None:
        sc.write_dataset_record(dst, record)
        gone = set(drop)
        kept = [r for r in sc.read_episode_records(src) if r.episode_index not in gone]
        sc.write_episode_records(
            dst, [r.model_copy(update={"episode_index": i}) for i, r in enumerate(kept)]
        )


def export_dataset(
    src: Path,
    out: Path,
    *,
    first: int | None = None,
    drop: Sequence[int] = (),
    zipped: bool = False,
    zip_limit_mb: float = DEFAULT_ZIP_LIMIT_MB,
    progress: ProgressFn | None = None,
) -> ExportResult:
    """Copy the dataset at ``src`` to ``out``, keeping the first ``first`` episodes not in ``drop``.

    Raises:
        R2R2RError: for an unusable output, an empty selection or a zip over the limit.
    """
    src = Path(src).resolve()
    if not (src / "meta" / "info.json").is_file():
        raise R2R2RError(f"{src} holds no dataset; run: r2r2r generate <task> first")
    out = check_output(out, zipped=zipped, src=src)
    total = int(open_dataset(src).meta.total_episodes)
    keep = [e for e in range(total) if e not in set(drop)]
    if first is not None:
        if first < 1:
            raise R2R2RError("--episodes must be at least 1")
        keep = keep[:first]
    if not keep:
        raise R2R2RError("no episode is left to export; export fewer filters")
    removed = [e for e in range(total) if e not in set(keep)]
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp_parent = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        work = tmp_parent / (out.stem if zipped else out.name)
        report(progress, "export", 0, 3, "copying" if not removed else "cutting the subset")
        if removed:
            _subset(src, work, removed)
        else:
            _copy_public(src, work)
        report(progress, "export", 1, 3, "checking")
        ds = open_dataset(work)
        episodes, frames = int(ds.meta.total_episodes), int(ds.meta.total_frames)
        if episodes != len(keep):
            raise R2R2RError(
                f"the export holds {episodes} episodes instead of {len(keep)}; please report this"
            )
        size = _size(work)
        if zipped:
            if size > zip_limit_mb * 1024 * 1024:
                raise R2R2RError(
                    f"the dataset is {size / 2**20:.0f} MB, over the {zip_limit_mb:.0f} MB zip limit; "
                    "export a folder instead, or fewer episodes with --episodes"
                )
            report(progress, "export", 2, 3, "zipping")
            archive = shutil.make_archive(
                str(tmp_parent / "archive"), "zip", root_dir=tmp_parent, base_dir=work.name
            )
            os.replace(archive, out)
        elif out.is_dir():
            out.rmdir()  # empty, checked above
            os.replace(work, out)
        else:
            os.replace(work, out)
        report(progress, "export", 3, 3, "done")
        return ExportResult(
            out=out,
            episodes=episodes,
            frames=frames,
            bytes=out.stat().st_size if zipped else _size(out),
            zipped=zipped,
            dropped=tuple(removed),
        )
    finally:
        shutil.rmtree(tmp_parent, ignore_errors=True)


def run_export(
    ws: Workspace,
    out: Path,
    *,
    first: int | None = None,
    zipped: bool = False,
    physics_check: bool = False,
    drop_physics_failures: bool = False,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
) -> tuple[ExportResult, dict[int, PhysicsResult]]:
    """``r2r2r export``: the task's dataset to ``out``, optionally physics-checked and filtered.

    Returns the export summary and the physics results (empty when not run).

    Raises:
        R2R2RError: when the task has no dataset, or for an unusable output.
    """
    src = ws.dataset_dir
    if not (src / "meta" / "info.json").is_file():
        raise R2R2RError(f"{ws.root} has no dataset yet; run: r2r2r generate {ws.root}")
    check_output(out, zipped=zipped, src=src.resolve())
    physics: dict[int, PhysicsResult] = {}
    if physics_check or drop_physics_failures:
        if not (ws.assets_dir / "parts.json").is_file():
            raise R2R2RError(
                f"the physics check needs the part meshes; run: r2r2r reconstruct {ws.root}"
            )
        meshes = load_part_meshes(ws.assets_dir)

        def on_episode(done: int, total: int) -> None:
            if cancel is not None and cancel.is_set():
                raise R2R2RError("export cancelled")
            report(progress, "export", done, total, "physics check")

        physics = check_dataset(src, meshes, progress=on_episode)
    drop = [e for e, r in physics.items() if not r.ok] if drop_physics_failures else []
    result = export_dataset(src, out, first=first, drop=drop, zipped=zipped, progress=progress)
    if physics:
        result = replace(result, physics=summarise(list(physics.values())))
    return result, physics
