"""Render quality presets (re-exported by :mod:`pipeline.render.renderer`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Preset:
    """How expensive a frame may be.

    On a CPU (Mesa llvmpipe) shadows multiply the cost of a frame (~185 ms with 4096
    shadow maps against ~7 ms without) and MSAA and reflections add whole passes, so the
    default preset turns them off and draws decimated meshes.

    Attributes:
        name: ``"default"`` or ``"high"``.
        shadows: Shadow mapping (the first light casts).
        shadow_size: Shadow map size in texels.
        reflections: Planar reflections of reflective materials (the table).
        msaa_samples: Multisample anti-aliasing samples of the offscreen buffer (0 = off).
        robot_triangles: Triangle budget over all robot visual meshes; None draws them as shipped.
        part_triangles: Triangle budget per object part; None draws them as reconstructed.
    """

    name: str
    shadows: bool
    shadow_size: int
    reflections: bool
    msaa_samples: int
    robot_triangles: int | None
    part_triangles: int | None


PRESETS: dict[str, Preset] = {
    "default": Preset("default", False, 1024, False, 0, 24_000, 20_000),
    "high": Preset("high", True, 4096, True, 4, None, None),
}
