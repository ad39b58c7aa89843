"""Procedural textures: multi-scale noise, blotches, stripes, wood, plaster.

Every texture is an ``(H, W, 3) uint8`` RGB image drawn from a numpy
``Generator``, so the same seed gives the same bytes. They are busy enough for
SIFT to match (features at several scales, no exact repeats) without being a
checkerboard that makes matching trivial.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

Image = npt.NDArray[np.uint8]
Colour = tuple[float, float, float]


def value_noise(
    rng: np.random.Generator, size: int, octaves: int = 6, persistence: float = 0.55
) -> np.ndarray:
    """``(size, size) float32`` fractal noise in [0, 1]: random grids upsampled and summed."""
    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = 2 ** (o + 2)
        grid = rng.random((cells, cells), dtype=np.float32)
        out += amp * cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= persistence
    out /= total
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) / max(hi - lo, 1e-6)


def _palette_map(field: np.ndarray, palette: Sequence[Colour]) -> np.ndarray:
    """Map a [0, 1] field through a piecewise-linear colour ramp; ``(H, W, 3) float32`` 0..1."""
    stops = np.linspace(0.0, 1.0, len(palette))
    cols = np.asarray(palette, np.float32)
    levels = np.linspace(0.0, 1.0, 1024)
    lut = np.stack([np.interp(levels, stops, cols[:, c]) for c in range(3)], axis=-1).astype(
        np.float32
    )
    return lut[np.clip(field * 1023 + 0.5, 0, 1023).astype(np.int32)]


def _blotches(
    rng: np.random.Generator, img: np.ndarray, palette: Sequence[Colour], count: int
) -> None:
    """Soft-edged ellipses of palette colours, each blended in its own small window."""
    size = img.shape[0]
    for _ in range(count):
        major = float(rng.uniform(size / 70, size / 18))
        axes = (int(major) + 1, int(major * rng.uniform(0.2, 1.0)) + 1)
        sigma = float(rng.uniform(0.5, 2.5))
        r = max(axes) + int(3 * sigma) + 2
        cx, cy = int(rng.integers(r, size - r)), int(rng.integers(r, size - r))
        layer = np.zeros((2 * r + 1, 2 * r + 1), np.float32)
        cv2.ellipse(layer, (r, r), axes, float(rng.uniform(0, 180)), 0, 360, 1.0, -1)
        layer = cv2.GaussianBlur(layer, (0, 0), sigma)[..., None]
        colour = np.asarray(palette[int(rng.integers(len(palette)))], np.float32)
        win = img[cy - r : cy + r + 1, cx - r : cx + r + 1]
        win[:] = win * (1 - layer) + colour * layer


def _specks(
    rng: np.random.Generator,
    img: np.ndarray,
    count: int,
    max_radius: float,
    strength: float,
    along_x: bool = False,
) -> None:
    """Many tiny hard-edged flecks, lighter or darker than what is under them: fine-scale SIFT features.

    ``along_x`` makes them thin streaks along the image rows (wood pores along the grain).
    """
    size = img.shape[0]
    factor = np.ones(img.shape[:2], np.float32)
    centres = rng.integers(0, size, (count, 2))
    major = rng.uniform(1, max_radius, count)
    minor = major * (rng.uniform(0.1, 0.3, count) if along_x else rng.uniform(0.3, 0.8, count))
    shades = 1.0 + strength * rng.choice([-1.0, 1.0], count) * rng.uniform(0.5, 1.0, count)
    angles = rng.normal(0, 4, count) if along_x else rng.uniform(0, 180, count)
    for (cx, cy), a, b, shade, ang in zip(centres, major, minor, shades, angles, strict=True):
        cv2.ellipse(
            factor, (int(cx), int(cy)), (int(a), int(b) + 1), float(ang), 0, 360, float(shade), -1
        )
    img *= factor[..., None]


def object_texture(rng: np.random.Generator, palette: Sequence[Colour], size: int = 512) -> Image:
    """A colourful object surface: noise ramp, warped stripes, blotches and speckle."""
    base = _palette_map(value_noise(rng, size), palette)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    warp = value_noise(rng, size, octaves=4)
    angle = rng.uniform(0, np.pi)
    stripes = np.sin(
        2 * np.pi * (rng.uniform(6, 14) * (np.cos(angle) * xx + np.sin(angle) * yy) + 2.5 * warp)
    )
    band = (stripes > 0.55).astype(np.float32)[..., None]
    stripe_colour = np.asarray(palette[int(rng.integers(len(palette)))], np.float32) * 0.6
    img = base * (1 - 0.55 * band) + stripe_colour * 0.55 * band
    _blotches(rng, img, [*palette, (0.95, 0.95, 0.9), (0.1, 0.1, 0.12)], count=max(30, size // 5))
    _specks(rng, img, count=size * 3, max_radius=max(2.0, size / 160), strength=0.45)
    speckle = (value_noise(rng, size, octaves=8, persistence=0.8) - 0.5)[..., None] * 0.25
    img = np.clip(img + speckle, 0, 1)
    return (img * 255).astype(np.uint8)


def wood_texture(rng: np.random.Generator, size: int = 1024) -> Image:
    """Oak-like planks: long streaky grain along x, gently warped rings, seams and a few knots."""
    yy = np.mgrid[0:size, 0:size][0].astype(np.float32) / size
    warp = value_noise(rng, size, octaves=4)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (22 * yy + 1.2 * warp))
    streaks = cv2.resize(
        rng.random((size // 2, 12), dtype=np.float32), (size, size), interpolation=cv2.INTER_CUBIC
    )
    fine = cv2.resize(
        rng.random((size, 48), dtype=np.float32), (size, size), interpolation=cv2.INTER_LINEAR
    )
    grain = value_noise(rng, size, octaves=8, persistence=0.7)
    field = np.clip(0.35 * rings + 0.3 * streaks + 0.15 * fine + 0.2 * grain, 0, 1)
    img = _palette_map(field, [(0.42, 0.27, 0.15), (0.60, 0.43, 0.26), (0.76, 0.60, 0.40)])
    planks = int(rng.integers(4, 7))
    for k in range(planks):
        lo, hi = int(k * size / planks), int((k + 1) * size / planks)
        img[lo:hi] *= float(rng.uniform(0.85, 1.1))
        img[max(lo - 2, 0) : lo + 2] *= 0.5
    knots = np.zeros((size, size), np.float32)
    for _ in range(8):
        c = (int(rng.integers(0, size)), int(rng.integers(0, size)))
        cv2.ellipse(
            knots, c, (int(rng.integers(10, 28)), int(rng.integers(4, 10))), 0, 0, 360, 1.0, -1
        )
    knots = cv2.GaussianBlur(knots, (0, 0), 3.0)[..., None]
    img = img * (1 - 0.45 * knots)
    _specks(rng, img, count=size * 3, max_radius=max(4.0, size / 160), strength=0.25, along_x=True)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def wall_texture(rng: np.random.Generator, size: int = 1024) -> Image:
    """Painted plaster with a few framed posters: features for SfM far from the table."""
    img = _palette_map(
        value_noise(rng, size, octaves=7),
        [(0.70, 0.72, 0.68), (0.80, 0.80, 0.76), (0.74, 0.70, 0.66)],
    )
    for _ in range(int(rng.integers(3, 6))):
        w, h = int(rng.integers(size // 10, size // 4)), int(rng.integers(size // 10, size // 4))
        x0, y0 = int(rng.integers(0, size - w)), int(rng.integers(0, size - h))
        palette: list[Colour] = [
            (float(r), float(g), float(b)) for r, g, b in rng.uniform(0.05, 0.95, (3, 3))
        ]
        poster = object_texture(rng, palette, size=max(w, h)).astype(np.float32)[:h, :w] / 255
        img[y0 : y0 + h, x0 : x0 + w] = poster
        cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), (0.15, 0.12, 0.1), 4)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def fabric_texture(rng: np.random.Generator, size: int = 512) -> Image:
    """A woven rug/floor: fine cross weave over a mottled colour field."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    weave = 0.5 + 0.25 * (np.sin(xx * 0.9) + np.sin(yy * 0.9))
    field = 0.6 * value_noise(rng, size, octaves=6) + 0.4 * weave
    img = _palette_map(
        np.clip(field, 0, 1), [(0.22, 0.24, 0.30), (0.35, 0.33, 0.40), (0.50, 0.45, 0.42)]
    )
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)
