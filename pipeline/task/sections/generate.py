"""``task.json`` section read by ``r2r2r generate`` and ``r2r2r export``."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ._base import StrictModel


class GenerateSettings(StrictModel):
    """How many episodes, on what, written how.

    ``checkpoint_every``: episodes between crash-safe commits of the dataset. 1 (the
    default) means a killed run loses no finished episode; larger values write faster
    and a killed run redoes at most that many minus one.

    ``video_codec``: the camera videos' codec: ``"h264"`` (the default: libx264
    ``ultrafast``, several times faster to encode on a CPU) or ``"av1"`` (LeRobot's
    default, smaller files).
    """

    episodes: Annotated[int, Field(ge=1, le=1_000_000)] = 100
    workers: Annotated[int, Field(ge=1, le=1024)] = 2
    seed: int = 0
    action: Literal["joint", "eef_absolute", "eef_delta"] = "joint"
    physics_check: bool = False
    checkpoint_every: Annotated[int, Field(ge=1, le=10_000)] = 1
    video_codec: Literal["h264", "av1"] = "h264"
