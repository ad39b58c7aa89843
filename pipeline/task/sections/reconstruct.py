"""``task.json`` section read by ``r2r2r reconstruct``: scale, parts, mesh budget."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ._base import Positive, StrictModel, Xyz


class ScaleHint(StrictModel):
    """Metric scale from the user.

    Either two points picked in the reconstruction (``point_a``, ``point_b``,
    in reconstruction units) and their real distance, or the real extent of
    the largest object (its bounding-box diagonal), in metres.
    """

    kind: Literal["two_points", "object_extent"] = "object_extent"
    point_a: Xyz | None = None
    point_b: Xyz | None = None
    distance_m: Positive = 0.25


class PartEdit(StrictModel):
    """One user edit of the part hierarchy, re-applied on every re-run, in order."""

    op: Literal["rename", "merge", "split", "assign"]
    groups: list[str] = Field(min_length=1)
    name: str | None = None
    role: Literal["part", "table", "background"] | None = None


class ReconstructSettings(StrictModel):
    """What reconstruction may not guess."""

    scale: ScaleHint | None = None
    cut_scale: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    part_edits: list[PartEdit] = Field(default_factory=list)
    max_image_px: Annotated[int, Field(ge=320, le=8192)] = 1280
    render_triangles: Annotated[int, Field(ge=500, le=500_000)] = 20_000
    grasp_triangles: Annotated[int, Field(ge=200, le=50_000)] = 3_000
