"""``task.json`` section read by ``r2r2r reconstruct``: scale, parts, mesh budget."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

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
    """One user edit of the part hierarchy, re-applied on every re-run, in order.

    ``rename``/``merge``/``split``/``assign`` name hierarchy groups (``g<k>`` ids).
    ``carve`` names places instead: the object surface at ``points`` (world
    frame at scan time, metres) becomes a part of its own, taken out of whatever
    parts held it. ``merge`` may name places too: the parts holding the surface
    at ``points``. Group ids change when the scan is reconstructed again; places
    do not, so the split and the merges that ``r2r2r track --split-by-motion``
    finds survive re-runs.
    """

    op: Literal["rename", "merge", "split", "assign", "carve"]
    groups: list[str] = Field(default_factory=list)
    points: list[Xyz] = Field(default_factory=list)
    name: str | None = None
    role: Literal["part", "table", "background"] | None = None

    @model_validator(mode="after")
    def _names_what_it_edits(self) -> PartEdit:
        if self.op == "carve" and not self.points:
            raise ValueError("a 'carve' part edit needs points")
        if self.op == "merge" and not (self.groups or self.points):
            raise ValueError("a 'merge' part edit needs groups or points")
        if self.op not in ("carve", "merge") and not self.groups:
            raise ValueError(f"a '{self.op}' part edit needs at least one group")
        return self


class ReconstructSettings(StrictModel):
    """What reconstruction may not guess."""

    scale: ScaleHint | None = None
    cut_scale: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    part_edits: list[PartEdit] = Field(default_factory=list)
    max_image_px: Annotated[int, Field(ge=320, le=8192)] = 1280
    render_triangles: Annotated[int, Field(ge=500, le=500_000)] = 20_000
    grasp_triangles: Annotated[int, Field(ge=200, le=50_000)] = 3_000
