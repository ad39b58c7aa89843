"""``r2r2r reconstruct``: scan photos or video -> metric, table-aligned part assets."""

from .groups import (
    Hierarchy,
    PartDraft,
    apply_edits,
    build_hierarchy,
    carve_points,
    carved_leaves,
    cut,
    leaf_spacing,
    load_hierarchy,
    part_labels,
    parts_at,
    place_points,
)
from .stage import ReconstructResult, run_reconstruct

__all__ = [
    "Hierarchy",
    "PartDraft",
    "ReconstructResult",
    "apply_edits",
    "build_hierarchy",
    "carve_points",
    "carved_leaves",
    "cut",
    "leaf_spacing",
    "load_hierarchy",
    "part_labels",
    "parts_at",
    "place_points",
    "run_reconstruct",
]
