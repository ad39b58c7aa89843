"""``task.json`` section read by ``r2r2r generate`` and ``r2r2r export``."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ._base import StrictModel


class GenerateSettings(StrictModel):
    """How many episodes, on what, written how."""

    episodes: Annotated[int, Field(ge=1, le=1_000_000)] = 100
    workers: Annotated[int, Field(ge=1, le=1024)] = 2
    seed: int = 0
    action: Literal["joint", "eef_absolute", "eef_delta"] = "joint"
    physics_check: bool = False
