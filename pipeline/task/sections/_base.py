"""Shared building blocks of every ``task.json`` section."""

from __future__ import annotations

from typing import Annotated, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator


class StrictModel(BaseModel):
    """A ``task.json`` model: unknown fields and NaN/inf are rejected."""

    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        validate_assignment=True,
        validate_default=True,
    )


class Range(StrictModel):
    """A closed interval ``[min, max]``; ``min <= max`` is enforced."""

    min: float
    max: float

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if self.min > self.max:
            raise ValueError(f"min ({self.min}) must not exceed max ({self.max})")
        return self


class FrameRange(StrictModel):
    """Demo frames ``[start, stop)``."""

    start: Annotated[int, Field(ge=0)]
    stop: Annotated[int, Field(ge=0)]

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if self.stop <= self.start:
            raise ValueError(f"stop ({self.stop}) must be greater than start ({self.start})")
        return self


Wxyz = tuple[float, float, float, float]
Xyz = tuple[float, float, float]
NonNegative = Annotated[float, Field(ge=0.0)]
Positive = Annotated[float, Field(gt=0.0)]


class Pose(StrictModel):
    """A rigid pose: unit wxyz quaternion and translation in metres."""

    wxyz: Wxyz = (1.0, 0.0, 0.0, 0.0)
    xyz: Xyz = (0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _unit(self) -> Self:
        n = sum(c * c for c in self.wxyz) ** 0.5
        if n < 1e-9:
            raise ValueError("wxyz must be a non-zero quaternion")
        return self
