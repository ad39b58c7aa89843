"""Which tasks the picker offers: the examples shipped or built, and the recently opened ones."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from pipeline.task._atomic import write_text_atomic

REPO_ROOT = Path(__file__).resolve().parent.parent
RECENT_LIMIT = 12


@dataclass(frozen=True)
class TaskEntry:
    """One task the picker can open.

    Attributes:
        label: What the dropdown shows (``"example: pick_toy"``).
        path: The task folder (holds ``task.json``).
    """

    label: str
    path: Path


def example_dirs(repo_root: Path = REPO_ROOT) -> tuple[Path, ...]:
    """Folders whose sub-folders may be example tasks."""
    return (repo_root / "examples" / "tasks", repo_root / ".cache" / "examples")


def find_examples(roots: tuple[Path, ...] | None = None) -> list[TaskEntry]:
    """Every ``<root>/<name>/task.json`` (one level deep), sorted by name."""
    found: dict[Path, TaskEntry] = {}
    for root in roots if roots is not None else example_dirs():
        if not root.is_dir():
            continue
        for child in sorted(root.iterdir()):
            if (child / "task.json").is_file():
                path = child.resolve()
                found.setdefault(path, TaskEntry(f"example: {child.name}", path))
            elif child.is_dir():
                # `.cache/examples/<name>/<size>/task.json` layouts.
                for sub in sorted(child.iterdir()):
                    if (sub / "task.json").is_file():
                        path = sub.resolve()
                        found.setdefault(
                            path, TaskEntry(f"example: {child.name} ({sub.name})", path)
                        )
    return list(found.values())


def default_state_dir() -> Path:
    """Where the app keeps its own small state (the recent list)."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "r2r2r"


@dataclass(frozen=True)
class RecentTasks:
    """The most recently opened task folders, newest first, kept in ``<state_dir>/recent.json``."""

    state_dir: Path

    @property
    def path(self) -> Path:
        return self.state_dir / "recent.json"

    def load(self) -> list[Path]:
        """Recent folders that still hold a ``task.json``."""
        try:
            raw = json.loads(self.path.read_text())
        except (FileNotFoundError, json.JSONDecodeError, OSError):
            return []
        if not isinstance(raw, list):
            return []
        return [Path(p) for p in raw if isinstance(p, str) and (Path(p) / "task.json").is_file()]

    def add(self, folder: Path) -> None:
        """Put ``folder`` first (atomically rewrites the list)."""
        folder = Path(folder).resolve()
        items = [folder, *(p for p in self.load() if p != folder)][:RECENT_LIMIT]
        try:
            self.state_dir.mkdir(parents=True, exist_ok=True)
            write_text_atomic(self.path, json.dumps([str(p) for p in items], indent=1) + "\n")
        except OSError:
            pass  # a read-only home must not stop the app

    def entries(self) -> list[TaskEntry]:
        return [TaskEntry(f"recent: {p.name}", p) for p in self.load()]
