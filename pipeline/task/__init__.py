"""The task workspace and its ``task.json``."""

from .freshness import (
    STAGES,
    StageSpec,
    Status,
    hash_path,
    inputs_digest,
    read_manifest,
    require_upstream,
    stage_status,
    write_manifest,
)
from .model import SCHEMA_VERSION, Inputs, Task, dump_task, load_task, parse_task, save_task
from .workspace import Workspace, valid_task_name

__all__ = [
    "SCHEMA_VERSION",
    "STAGES",
    "Inputs",
    "StageSpec",
    "Status",
    "Task",
    "Workspace",
    "dump_task",
    "hash_path",
    "inputs_digest",
    "load_task",
    "parse_task",
    "read_manifest",
    "require_upstream",
    "save_task",
    "stage_status",
    "valid_task_name",
    "write_manifest",
]
