"""The small built-in set of table and background appearances, made by MuJoCo itself.

MuJoCo's procedural textures (gradient, checker, flat with random marks) need no image
files. The set is deliberately small and "lightbox-like": the paper found aggressive
background randomisation hurt, so the default draws from a few plausible, calm looks.
Entry 0 of each set is the look used when its randomisation switch is off.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class ProceduralTexture:
    """One MuJoCo builtin texture and the material that shows it.

    Attributes:
        name: Unique name; becomes the texture's and the material's name.
        builtin: ``"gradient"``, ``"checker"`` or ``"flat"``.
        rgb1: First colour (linear RGB in [0, 1]).
        rgb2: Second colour.
        mark: ``"none"``, ``"edge"``, ``"cross"`` or ``"random"`` marks.
        markrgb: Colour of the marks.
        random: Fraction of pixels given ``markrgb`` when ``mark="random"`` (speckle).
        repeat: Texture repeats per metre (``texuniform``).
    """

    name: str
    builtin: str
    rgb1: RGB
    rgb2: RGB
    mark: str = "none"
    markrgb: RGB = (0.0, 0.0, 0.0)
    random: float = 0.0
    repeat: float = 2.0


def _speckled(
    name: str, rgb1: RGB, rgb2: RGB, markrgb: RGB, random: float, repeat: float = 2.0
) -> ProceduralTexture:
    """A flat colour with a fraction ``random`` of pixels speckled ``markrgb`` (wood, laminate)."""
    return ProceduralTexture(name, "flat", rgb1, rgb2, "random", markrgb, random, repeat)


def _lightbox(name: str, rgb1: RGB, rgb2: RGB) -> ProceduralTexture:
    """A soft two-colour gradient, as a photo lightbox's backdrop."""
    return ProceduralTexture(name, "gradient", rgb1, rgb2, repeat=0.5)


TABLE_TEXTURES: tuple[ProceduralTexture, ...] = (
    _speckled("table_wood_light", (0.62, 0.48, 0.33), (0.55, 0.41, 0.27), (0.50, 0.37, 0.24), 0.25),
    _speckled("table_wood_dark", (0.36, 0.24, 0.15), (0.30, 0.20, 0.12), (0.27, 0.17, 0.10), 0.25),
    _speckled("table_grey", (0.55, 0.55, 0.56), (0.5, 0.5, 0.5), (0.48, 0.48, 0.49), 0.15),
    _speckled("table_white", (0.85, 0.85, 0.83), (0.8, 0.8, 0.8), (0.78, 0.78, 0.76), 0.1),
    ProceduralTexture(
        "table_checker", "checker", (0.50, 0.50, 0.52), (0.42, 0.42, 0.44), repeat=4.0
    ),
    _speckled("table_black", (0.12, 0.12, 0.13), (0.1, 0.1, 0.1), (0.18, 0.18, 0.19), 0.1),
)

BACKGROUND_TEXTURES: tuple[ProceduralTexture, ...] = (
    _lightbox("bg_lightbox_white", (0.92, 0.92, 0.92), (0.72, 0.72, 0.74)),
    _lightbox("bg_lightbox_warm", (0.93, 0.89, 0.82), (0.70, 0.66, 0.60)),
    _lightbox("bg_lightbox_cool", (0.84, 0.89, 0.94), (0.60, 0.65, 0.72)),
    _speckled("bg_grey", (0.55, 0.56, 0.57), (0.5, 0.5, 0.5), (0.5, 0.5, 0.52), 0.05, 1.0),
    _lightbox("bg_studio_dark", (0.35, 0.35, 0.37), (0.18, 0.18, 0.20)),
)

_BUILTIN = {
    "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
    "checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
    "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT,
}
_MARK = {
    "none": mujoco.mjtMark.mjMARK_NONE,
    "edge": mujoco.mjtMark.mjMARK_EDGE,
    "cross": mujoco.mjtMark.mjMARK_CROSS,
    "random": mujoco.mjtMark.mjMARK_RANDOM,
}


def add_texture_material(
    spec: mujoco.MjSpec, tex: ProceduralTexture, *, reflectance: float = 0.0
) -> None:
    """Add ``tex`` and a material of the same name to ``spec``."""
    spec.add_texture(
        name=tex.name,
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=_BUILTIN[tex.builtin],
        width=256,
        height=256,
        rgb1=list(tex.rgb1),
        rgb2=list(tex.rgb2),
        mark=_MARK[tex.mark],
        markrgb=list(tex.markrgb),
        random=tex.random,
    )
    mat = spec.add_material(name=tex.name, texrepeat=[tex.repeat, tex.repeat], texuniform=True)
    mat.reflectance = reflectance
    mat.specular = 0.1
    mat.shininess = 0.1
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
