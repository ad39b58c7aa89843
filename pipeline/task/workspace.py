"""The task workspace: one folder per task, with fixed places for every artifact.

Layout (see ``docs/formats.md``)::

    <task>/
      task.json            every human decision (pydantic :class:`Task`)
      inputs/scan/         photos (or inputs/scan.mp4)
      inputs/demo.mp4      the human demonstration
      ground_truth/        synthetic examples only
      assets/              r2r2r reconstruct
      track/               r2r2r track
      plans/               r2r2r plan
      dataset/             r2r2r generate (a LeRobot dataset)
      cache/               derived, disposable (LOD meshes, ...)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import R2R2RError
from .model import TASK_NAME, Task, load_task, save_task


@dataclass(frozen=True)
class Workspace:
    """Paths of one task folder. Cheap to build; touches the disk only when asked."""

    root: Path

    @staticmethod
    def open(root: Path | str) -> Workspace:
        """An existing task folder (one that holds ``task.json``).

        Raises:
            R2R2RError: when the folder or its ``task.json`` is missing.
        """
        path = Path(root).expanduser().resolve()
        if not path.is_dir():
            raise R2R2RError(
                f"task folder {path} does not exist; create it with 'r2r2r demo' or the app"
            )
        if not (path / "task.json").is_file():
            raise R2R2RError(f"{path} has no task.json; is it a task folder?")
        return Workspace(path)

    @staticmethod
    def create(root: Path | str, task: Task, *, exist_ok: bool = False) -> Workspace:
        """Make a task folder and write its first ``task.json``."""
        path = Path(root).expanduser().resolve()
        if path.exists() and not path.is_dir():
            raise R2R2RError(f"{path} exists and is not a folder; choose another task path")
        if (path / "task.json").exists() and not exist_ok:
            raise R2R2RError(f"{path} already holds a task; open it instead")
        for sub in ("inputs", "assets", "track", "plans", "dataset", "cache"):
            (path / sub).mkdir(parents=True, exist_ok=True)
        ws = Workspace(path)
        ws.save(task)
        return ws

    # The task document.
    @property
    def task_path(self) -> Path:
        return self.root / "task.json"

    def load(self) -> Task:
        """Read and validate ``task.json``."""
        return load_task(self.task_path)

    def save(self, task: Task) -> None:
        """Write ``task.json`` atomically."""
        save_task(task, self.task_path)

    # Inputs.
    def scan_path(self, task: Task | None = None) -> Path:
        return self.root / (task or self.load()).inputs.scan

    def demo_path(self, task: Task | None = None) -> Path:
        return self.root / (task or self.load()).inputs.demo

    # Stage folders.
    @property
    def ground_truth_dir(self) -> Path:
        return self.root / "ground_truth"

    @property
    def assets_dir(self) -> Path:
        return self.root / "assets"

    @property
    def track_dir(self) -> Path:
        return self.root / "track"

    @property
    def plans_dir(self) -> Path:
        return self.root / "plans"

    @property
    def dataset_dir(self) -> Path:
        return self.root / "dataset"

    @property
    def cache_dir(self) -> Path:
        return self.root / "cache"

    def stage_dir(self, stage: str) -> Path:
        """The folder a stage writes (``reconstruct`` -> ``assets/``, ...)."""
        from .freshness import STAGES

        if stage not in STAGES:
            raise R2R2RError(f"unknown stage '{stage}'; one of {', '.join(STAGES)}")
        return self.root / STAGES[stage].folder

    def inside(self, relative: str | Path) -> Path:
        """Resolve a path that must stay inside the task folder.

        Raises:
            R2R2RError: when it would escape (absolute, ``..``, a symlink out).
        """
        candidate = (self.root / relative).resolve()
        if candidate != self.root and self.root not in candidate.parents:
            raise R2R2RError(f"path '{relative}' leaves the task folder; use a path inside it")
        return candidate


def valid_task_name(name: str) -> bool:
    """Whether ``name`` may name a task folder (no separators, no dots, short)."""
    return bool(TASK_NAME.match(name))
