"""Which stage outputs are fresh, stale or missing.

A stage folder is complete only once its ``manifest.json`` is written (last,
atomically). The manifest records a digest of everything the stage read: its
input files, the ``task.json`` sections it uses and its upstream manifests.
If that digest no longer matches, the outputs are stale.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from ..errors import R2R2RError
from ._atomic import write_text_atomic
from .model import Task
from .workspace import Workspace

Status = Literal["fresh", "stale", "missing"]
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class StageSpec:
    """What one stage reads and where it writes.

    Attributes:
        folder: Output folder, relative to the task root.
        inputs: ``Inputs`` fields (``scan``, ``demo``) whose files it reads.
        sections: ``task.json`` sections it reads.
        upstream: Stages whose outputs it reads.
    """

    folder: str
    inputs: tuple[str, ...] = ()
    sections: tuple[str, ...] = ()
    upstream: tuple[str, ...] = ()


STAGES: dict[str, StageSpec] = {
    "reconstruct": StageSpec("assets", inputs=("scan",), sections=("reconstruct",)),
    "track": StageSpec("track", inputs=("demo",), sections=("track",), upstream=("reconstruct",)),
    "plan": StageSpec("plans", sections=("plan", "bimanual"), upstream=("reconstruct", "track")),
    "generate": StageSpec("dataset", sections=("render", "generate"), upstream=("plan",)),
}


def hash_path(h: Any, path: Path, root: Path) -> None:
    """Feed the files at ``path`` (a file or a folder), names relative to ``root``, into ``h``."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        h.update(str(f.relative_to(root)).encode())
        with f.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)


def inputs_digest(ws: Workspace, stage: str, task: Task | None = None) -> str:
    """sha256 of everything ``stage`` reads, as it is now."""
    spec = STAGES[stage]
    task = task or ws.load()
    h = hashlib.sha256(stage.encode())
    for name in spec.inputs:
        path = ws.root / getattr(task.inputs, name)
        if path.exists():
            hash_path(h, path, ws.root)
        else:
            h.update(f"missing:{name}".encode())
    for section in spec.sections:
        h.update(section.encode())
        h.update(task.section_json(section).encode())
    for up in spec.upstream:
        manifest = read_manifest(ws, up)
        h.update(f"{up}:{manifest['digest'] if manifest else 'missing'}".encode())
    return h.hexdigest()


def read_manifest(ws: Workspace, stage: str) -> dict[str, Any] | None:
    """The stage's manifest, or None when the stage has not completed."""
    path = ws.root / STAGES[stage].folder / MANIFEST
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def write_manifest(ws: Workspace, stage: str, digest: str, **extra: Any) -> None:
    """Mark a stage complete; call it last, after every output file is in place."""
    folder = ws.root / STAGES[stage].folder
    folder.mkdir(parents=True, exist_ok=True)
    body = {"stage": stage, "digest": digest, "finished_unix": time.time(), **extra}
    write_text_atomic(folder / MANIFEST, json.dumps(body, indent=2, allow_nan=False) + "\n")


def stage_status(ws: Workspace, stage: str, task: Task | None = None) -> Status:
    """``fresh``: outputs match the inputs; ``stale``: an input changed; ``missing``: never completed."""
    manifest = read_manifest(ws, stage)
    if manifest is None:
        return "missing"
    return "fresh" if manifest.get("digest") == inputs_digest(ws, stage, task) else "stale"


def require_upstream(ws: Workspace, stage: str) -> None:
    """Raise a clear error when a stage is run before the stages it reads.

    Raises:
        R2R2RError: naming the stage to run first.
    """
    for up in STAGES[stage].upstream:
        if read_manifest(ws, up) is None:
            raise R2R2RError(f"'{stage}' needs '{up}' first; run: r2r2r {up} {ws.root}")
