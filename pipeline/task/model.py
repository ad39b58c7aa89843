"""``task.json``: the single editable source of truth shared by the CLI and the app."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, field_validator

from ..errors import R2R2RError
from ._atomic import write_text_atomic
from .sections import (
    GenerateSettings,
    PlanSettings,
    ReconstructSettings,
    RenderSettings,
    StrictModel,
    TrackSettings,
)

SCHEMA_VERSION = 1
TASK_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")


class Inputs(StrictModel):
    """The captures, as paths relative to the task folder.

    ``scan`` is a folder of photos or one video; ``demo`` is one video.
    """

    scan: str = "inputs/scan"
    demo: str = "inputs/demo.mp4"

    @field_validator("scan", "demo")
    @classmethod
    def _relative(cls, v: str) -> str:
        p = Path(v)
        if p.is_absolute() or ".." in p.parts:
            raise ValueError("must be a path inside the task folder (relative, no '..')")
        return v


class Task(StrictModel):
    """Every human decision about one task. Stages read it; only people (CLI flags, the app) write it."""

    schema_version: Literal[1] = SCHEMA_VERSION
    name: Annotated[str, Field(min_length=1, max_length=64)]
    instruction: str = ""
    inputs: Inputs = Inputs()
    bimanual: bool = False
    reconstruct: ReconstructSettings = ReconstructSettings()
    track: TrackSettings = TrackSettings()
    plan: PlanSettings = PlanSettings()
    render: RenderSettings = RenderSettings()
    generate: GenerateSettings = GenerateSettings()

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not TASK_NAME.match(v):
            raise ValueError(
                "use lower-case letters, digits, '-' and '_' (at most 64, starting alphanumeric)"
            )
        return v

    def section_json(self, section: str) -> str:
        """One section as canonical JSON (sorted keys), for freshness digests."""
        value = getattr(self, section)
        dumped = value.model_dump(mode="json") if isinstance(value, StrictModel) else value
        return json.dumps(dumped, sort_keys=True, separators=(",", ":"))


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not allowed in task.json; use a finite number")


def _describe(err: ValidationError, source: str) -> str:
    first = err.errors()[0]
    loc = ".".join(str(p) for p in first["loc"]) or "(top level)"
    more = err.error_count() - 1
    tail = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    if first["type"] == "extra_forbidden":
        what = f"unknown field '{loc}'"
    else:
        what = f"field '{loc}': {first['msg']}"
    return f"{source}: {what}{tail}; fix it and retry"


def parse_task(text: str, source: str = "task.json") -> Task:
    """Parse and validate task JSON text.

    Raises:
        R2R2RError: naming the first offending field.
    """
    try:
        raw: Any = json.loads(text, parse_constant=_reject_constant)
    except ValueError as exc:
        raise R2R2RError(
            f"{source} is not valid JSON ({exc}); fix it or delete it to start over"
        ) from None
    if not isinstance(raw, dict):
        raise R2R2RError(f"{source} must hold a JSON object")
    version = raw.get("schema_version")
    if isinstance(version, int) and not isinstance(version, bool) and version > SCHEMA_VERSION:
        raise R2R2RError(
            f"{source} has schema_version {version}, newer than this r2r2r supports ({SCHEMA_VERSION}); upgrade r2r2r"
        )
    try:
        return Task.model_validate(raw)
    except ValidationError as err:
        raise R2R2RError(_describe(err, source)) from None


def load_task(path: Path) -> Task:
    """Read ``task.json`` from disk.

    Raises:
        R2R2RError: when the file is missing, unreadable or invalid.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise R2R2RError(
            f"{path} not found; create the task first (r2r2r demo, or the app's 'new task')"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise R2R2RError(f"cannot read {path}: {exc}") from None
    return parse_task(text, source=str(path))


def dump_task(task: Task) -> str:
    """Canonical, human-diffable JSON text of a task."""
    data = task.model_dump(mode="json")
    _check_finite(data)
    return json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n"


def save_task(task: Task, path: Path) -> None:
    """Write ``task.json`` atomically: a crash leaves the previous file intact."""
    text = dump_task(Task.model_validate(task.model_dump()))
    try:
        write_text_atomic(Path(path), text)
    except OSError as exc:
        raise R2R2RError(
            f"cannot save {path}: {exc.strerror or exc}; free space or fix permissions"
        ) from None


def _check_finite(value: Any) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise R2R2RError("task has a non-finite number; fix it before saving")
    if isinstance(value, dict):
        for v in value.values():
            _check_finite(v)
    elif isinstance(value, list):
        for v in value:
            _check_finite(v)
