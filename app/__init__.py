"""The r2r2r browser authoring app (Viser). A front end over ``pipeline``; it computes nothing itself.

``r2r2r app [TASK]`` serves it on http://127.0.0.1:8080; :class:`App` is the
same thing from Python (tests, notebooks). Names are imported on first use so
that ``r2r2r --help`` (which imports ``app.command``) does not load viser.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .catalog import RecentTasks, TaskEntry, find_examples
    from .jobs import Job, JobStatus, pipeline_function, stage_function
    from .server import App, AppConfig, is_loopback
    from .state import ArtifactChange, TaskChange, TaskState
    from .uploads import (
        ScanUpload,
        UploadLimits,
        check_scan,
        check_video,
        create_task_from_uploads,
        sniff,
    )

_WHERE = {
    "App": "server",
    "AppConfig": "server",
    "is_loopback": "server",
    "ArtifactChange": "state",
    "TaskChange": "state",
    "TaskState": "state",
    "Job": "jobs",
    "JobStatus": "jobs",
    "pipeline_function": "jobs",
    "stage_function": "jobs",
    "RecentTasks": "catalog",
    "TaskEntry": "catalog",
    "find_examples": "catalog",
    "ScanUpload": "uploads",
    "UploadLimits": "uploads",
    "check_scan": "uploads",
    "check_video": "uploads",
    "create_task_from_uploads": "uploads",
    "sniff": "uploads",
}

__all__ = [
    "App",
    "AppConfig",
    "ArtifactChange",
    "Job",
    "JobStatus",
    "RecentTasks",
    "ScanUpload",
    "TaskChange",
    "TaskEntry",
    "TaskState",
    "UploadLimits",
    "check_scan",
    "check_video",
    "create_task_from_uploads",
    "find_examples",
    "is_loopback",
    "pipeline_function",
    "sniff",
    "stage_function",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'app' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
