"""r2r2r: Real2Render2Real as a library. Every stage is importable without the app."""

from .errors import R2R2RError
from .progress import ProgressEvent, ProgressFn
from .task import STAGES, Task, Workspace, load_task, save_task, stage_status

__all__ = [
    "STAGES",
    "ProgressEvent",
    "ProgressFn",
    "R2R2RError",
    "Task",
    "Workspace",
    "load_task",
    "save_task",
    "stage_status",
]
