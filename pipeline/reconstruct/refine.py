"""Photo-consistent refinement of a render mesh before its texture is baked.

The fused stereo surface is about a voxel off the true one (mm-scale), so the
photos that see one surface point disagree on its colour, and the baked texture
blends them into blur that held-out views do not match. Each vertex searches
along its normal for the offset where the photos agree best (the least
weighted colour variance of a small tangent patch across the photos that see
it, as in plane-sweep stereo), the offsets are smoothed over the mesh, and the
search repeats at half the range around the result.

Measured against photos held out of the textures: on the full-size examples
(60 photos at 1280 px) PSNR rose from 19.6/19.2/21.8/19.9/21.2 dB to
20.0/21.0/23.8/21.1/23.0 dB (toy/mug/drawer/faucet/box), for about 6 s a part
(11k vertices, 40 photos, 2 cores).
"""

# open3d stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import open3d as o3d
import scipy.sparse as sp
import trimesh

from .meshes import FACING_POWER, View, observe, pixels, sample

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
STEPS = 17  # offsets tried per pass, the current surface in the middle
PASSES = 2  # each pass searches half the range of the one before
PATCH_M = 0.0015  # half-width of the tangent patch whose colours are compared (metres)
MIN_VIEWS = 3  # a vertex fewer photos see keeps its place
MIN_GAIN = 0.1  # ... and so does one whose best offset lowers the variance by less than this share
SMOOTHING = 10  # rounds of averaging the offsets with the neighbours'


def search_range(voxel: float) -> float:
    """Half-range (metres) of the first pass: two TSDF voxels, 3 to 8 mm."""
    return float(np.clip(2.0 * voxel, 0.003, 0.008))


def refine_surface(
    vertices: F64,
    faces: I64,
    views: list[View],
    occluders: o3d.t.geometry.RaycastingScene,
    search_m: float,
) -> tuple[F64, I64]:
    """Move each vertex along its normal to where the photos agree.

    Args:
        vertices: ``(N, 3)`` world points (metres).
        faces: ``(F, 3)`` triangles.
        views: The photos the texture will be baked from (exposure-normalised).
        occluders: The whole fused surface, for visibility.
        search_m: Half-range of the first pass's search along the normals (metres).

    Returns:
        ``(vertices, faces)`` of the refined mesh (duplicate vertices merged).
    """
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    faces = np.asarray(mesh.faces, np.int64)
    v = np.asarray(mesh.vertices, np.float64)
    if len(v) == 0 or len(views) < MIN_VIEWS:
        return v, faces
    adjacency = sp.coo_matrix(
        (
            np.ones(2 * len(mesh.edges_unique)),
            tuple(np.r_[mesh.edges_unique, mesh.edges_unique[:, ::-1]].T),
        ),
        shape=(len(v), len(v)),
    ).tocsr()
    degree = np.maximum(np.asarray(adjacency.sum(axis=1)).ravel(), 1.0)
    for k in range(PASSES):
        n = np.asarray(trimesh.Trimesh(v, faces, process=False).vertex_normals, np.float64)
        offsets = np.linspace(-1.0, 1.0, STEPS) * search_m / 2**k
        cost, seen_by = _costs(v, n, views, occluders, offsets)
        best = _minimum(cost, offsets)
        centre = cost[STEPS // 2]
        best[(seen_by < MIN_VIEWS) | (centre - cost.min(axis=0) < MIN_GAIN * centre)] = 0.0
        for _ in range(SMOOTHING):
            best = 0.5 * best + 0.5 * (adjacency @ best) / degree
        v = v + best[:, None] * n
    return v, faces


def _tangents(n: F64) -> tuple[F64, F64]:
    """Two unit tangents ``(N, 3)`` perpendicular to the unit normals ``n`` and to each other."""
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True) + 1e-12
    return t1, np.cross(n, t1)


def _costs(
    v: F64, n: F64, views: list[View], occluders: o3d.t.geometry.RaycastingScene, offsets: F64
) -> tuple[F64, npt.NDArray[np.int64]]:
    """Patch colour variance across the photos ``(len(offsets), N)`` and each vertex's photo count."""
    t1, t2 = _tangents(n)
    patch = [np.zeros_like(v), PATCH_M * t1, -PATCH_M * t1, PATCH_M * t2, -PATCH_M * t2]
    visible = [observe(view, v, n, occluders) for view in views]
    weights = [cos**FACING_POWER for _, _, cos in visible]
    seen_by = np.zeros(len(v), np.int64)
    for idx, _, _ in visible:
        seen_by[idx] += 1
    cost = np.zeros((len(offsets), len(v)))
    for k, o in enumerate(offsets):
        for dp in patch:
            s1 = np.zeros((len(v), 3))
            s2 = np.zeros(len(v))
            wsum = np.zeros(len(v))
            for view, (idx, _, _), wt in zip(views, visible, weights, strict=True):
                u, w, _ = pixels(view, v[idx] + o * n[idx] + dp[idx])
                c = sample(view.image, u, w)
                s1[idx] += wt[:, None] * c
                s2[idx] += wt * (c**2).sum(axis=1)
                wsum[idx] += wt
            wsum = np.maximum(wsum, 1e-12)
            cost[k] += s2 / wsum - ((s1 / wsum[:, None]) ** 2).sum(axis=1)
    return cost, seen_by


def _minimum(cost: F64, offsets: F64) -> F64:
    """Each column's minimising offset, refined by a parabola through its neighbours."""
    cols = np.arange(cost.shape[1])
    kb = np.clip(np.argmin(cost, axis=0), 1, len(offsets) - 2)
    c0, c1, c2 = cost[kb - 1, cols], cost[kb, cols], cost[kb + 1, cols]
    curvature = c0 - 2.0 * c1 + c2
    shift = np.where(curvature > 1e-9, 0.5 * (c0 - c2) / np.maximum(curvature, 1e-9), 0.0)
    return offsets[kb] + np.clip(shift, -0.5, 0.5) * (offsets[1] - offsets[0])
