"""Exposure of the scan photos: one gain per photo and colour channel, divided out before baking.

A phone sets exposure and white balance shot by shot, so one surface point comes out
brighter in one photo than in the next; a texture averaged over such photos blends the
differences into blotches and seams. With ``colour = gain[photo] * albedo[point]``, the
gains are solved from surface points several photos see (alternating robust estimates in
log space: each point's colour is the weighted mean of its photos' colours over their
gains, each gain the median ratio of its photo's colours to those), and normalised to a
geometric mean of 1, so the textures keep the scan's average exposure.
"""

# open3d and cv2 stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import open3d as o3d

from .meshes import FACING_POWER, View, observe

F64 = npt.NDArray[np.float64]
SAMPLES = 20_000  # surface points the gains are solved from
MIN_SEEN = 100  # a photo seeing fewer usable points keeps gain 1
DARK = 8.0  # colours at or below this (of 255) carry no ratio: noise and clipping
ITERATIONS = 5


def view_gains(
    points: F64,
    normals: F64,
    views: list[View],
    occluders: o3d.t.geometry.RaycastingScene,
    *,
    seed: int = 0,
) -> F64:
    """Per-photo, per-channel gains ``(V, 3)`` from the surface ``points`` / ``normals (N, 3)``."""
    rng = np.random.default_rng(seed)
    if len(points) > SAMPLES:
        pick = rng.choice(len(points), SAMPLES, replace=False)
        points, normals = points[pick], normals[pick]
    normals = normals / (np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12)
    seen = [observe(v, points, normals, occluders) for v in views]
    count = np.zeros(len(points), np.int64)
    for idx, _, _ in seen:
        count[idx] += 1
    log_gain = np.zeros((len(views), 3))
    for _ in range(ITERATIONS):
        acc = np.zeros((len(points), 3))
        wsum = np.zeros(len(points))
        for (idx, colour, cos), lg in zip(seen, log_gain, strict=True):
            w = cos**FACING_POWER
            acc[idx] += w[:, None] * colour / np.exp(lg)
            wsum[idx] += w
        albedo = acc / np.maximum(wsum, 1e-12)[:, None]
        for k, (idx, colour, _) in enumerate(seen):
            ok = (count[idx] >= 2) & (colour > DARK).all(1) & (albedo[idx] > DARK).all(1)
            if ok.sum() < MIN_SEEN:
                log_gain[k] = 0.0
                continue
            log_gain[k] = np.median(np.log(colour[ok] / albedo[idx][ok]), axis=0)
        log_gain -= log_gain.mean(axis=0)
    return np.exp(log_gain)


def normalised(views: list[View], gains: F64) -> list[View]:
    """``views`` with each photo divided by its ``gains`` row (``(V, 3)``), rounded to uint8."""
    out = []
    for v, g in zip(views, gains, strict=True):
        image = np.clip(np.round(v.image.astype(np.float64) / g), 0, 255).astype(np.uint8)
        out.append(View(image=image, K=v.K, T_cam_world=v.T_cam_world))
    return out
