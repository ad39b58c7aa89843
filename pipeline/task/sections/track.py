"""``task.json`` section read by ``r2r2r track``: the user's corrections."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from ._base import FrameRange, Pose, Positive, StrictModel


class PoseFix(StrictModel):
    """A pose the user set by hand for one part at one frame (``T_world_part``)."""

    part: str
    frame: Annotated[int, Field(ge=0)]
    T_world_part: Pose


class BadRange(StrictModel):
    """Frames of one part the user marked as wrong; they are re-filled from the neighbours."""

    part: str
    frames: FrameRange


class TrackSettings(StrictModel):
    """Human corrections to the automatic track."""

    fixes: list[PoseFix] = Field(default_factory=list)
    bad: list[BadRange] = Field(default_factory=list)
    min_confidence: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    # The demo camera's focal length in pixels at the demo's resolution; None: the scan phone's.
    focal_px: Positive | None = None
    # Run hand detection on every n-th frame (keypoints are interpolated in between).
    hands_every: Annotated[int, Field(ge=1, le=10)] = 2
