"""``task.json`` section read by ``r2r2r generate`` and ``r2r2r export``."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ._base import StrictModel


class GenerateSettings(StrictModel):
    """How many episodes, on what, written how.

    ``checkpoint_every``: episodes between crash-safe commits of the dataset. None (the
    default) commits after every episode while commits are cheap and less often as the
    dataset grows (commits take at most 10% of the time, at least one a minute), so a
    killed run redoes at most the last minute's episodes; 1 commits after every episode
    whatever it costs (a killed run redoes none, but each commit costs more as the dataset
    grows and starts new files).

    ``video_codec``: the camera videos' codec: ``"h264"`` (the default: libx264
    ``ultrafast``, several times faster to encode on a CPU) or ``"av1"`` (LeRobot's
    default, smaller files).
    """

    episodes: Annotated[int, Field(ge=1, le=1_000_000)] = 100
    workers: Annotated[int, Field(ge=1, le=1024)] = 2
    seed: int = 0
    action: Literal["joint", "eef_absolute", "eef_delta"] = "joint"
    physics_check: bool = False
    checkpoint_every: Annotated[int, Field(ge=1, le=10_000)] | None = None
    video_codec: Literal["h264", "av1"] = "h264"
