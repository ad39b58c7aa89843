"""Render-and-compare of a tracked pose: does the part's texture at the pose match the frame?

Flow points on a part that the hand closes over ride the fingers, and PnP then
follows them into a pose tens of degrees and centimetres off that still has
inliers and a small reprojection error. The part's own look tells such a pose
apart: the textured render mesh's visible vertices, projected at the pose,
land on the part's colours in the frame when the pose is right and on the
table or the hand when it is not. The score is the zero-mean normalised cross
correlation of the vertex colours with the frame's colours under them, left
out the hand's pixels (inside its MediaPipe keypoints' hull, or skin-coloured
where the frame differs from the still scene, :func:`still_scene`); a pose
scoring well under the part's usual score is a drift.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import islice
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from .follow import SKIN_HI, SKIN_LO

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]

MIN_SAMPLES = 200  # visible vertices off the hand a score needs
DRIFT_SHARE = 0.5  # a pose scoring under this share of the part's median score drifted
RECOVER_SHARE = 0.75  # after a drift, a pose is right again at this share of the median score ...
RECOVER_SAMPLES = 0.25  # ... on at least this share of the part's median samples
HAND_MARGIN_PX = 8  # the hand's hull is grown by this much
STILL_FRAMES = 5  # frames at each end of the demo whose median is the scene without the hand
MOVED_DIFF = 30  # a pixel this far (0-255, in any channel) from both is not the still scene ...
MOVED_GROW_PX = 2  # ... nor are this many pixels around it (a hand's blended edge)


@dataclass(frozen=True)
class Texture:
    """A part's render mesh as coloured points (part frame).

    Attributes:
        vertices: ``(V, 3)`` metres.
        normals: ``(V, 3)`` unit vertex normals.
        colours: ``(V, 3)`` RGB in [0, 255], sampled from the baked texture.
    """

    vertices: F64
    normals: F64
    colours: F64


def load_texture(render_mesh: Path) -> Texture | None:
    """The render mesh's vertices with their texture colours, or None without a textured mesh."""
    import trimesh

    try:
        mesh = trimesh.load(render_mesh, force="mesh")
        colours = np.asarray(mesh.visual.to_color().vertex_colors, np.float64)[:, :3]  # pyright: ignore[reportAttributeAccessIssue]
    except (ValueError, OSError, AttributeError):
        return None
    vertices = np.asarray(mesh.vertices, np.float64)  # pyright: ignore[reportAttributeAccessIssue]
    if len(colours) != len(vertices) or len(vertices) == 0:
        return None
    normals = np.asarray(mesh.vertex_normals, np.float64)  # pyright: ignore[reportAttributeAccessIssue]
    return Texture(vertices, normals, colours)


def hand_mask(shape: tuple[int, int], hands_xy: F64) -> npt.NDArray[np.uint8]:
    """``(H, W)`` 255 inside each seen hand's keypoint hull (grown by HAND_MARGIN_PX), else 0.

    Args:
        shape: ``(H, W)`` of the frame.
        hands_xy: ``(Hh, 21, 2)`` keypoints in pixels, NaN for a hand not seen.
    """
    mask = np.zeros(shape, np.uint8)
    for xy in hands_xy:
        if np.all(np.isfinite(xy)):
            cv2.fillConvexPoly(mask, cv2.convexHull(xy.astype(np.int32)), 255)  # pyright: ignore[reportCallIssue, reportArgumentType]
    if mask.any():
        grow = np.ones((2 * HAND_MARGIN_PX + 1,) * 2, np.uint8)
        mask = np.asarray(cv2.dilate(mask, grow), dtype=np.uint8)
    return mask


def still_scene(frames: Iterable[npt.NDArray[np.uint8]]) -> npt.NDArray[np.uint8] | None:
    """``(2, H, W, 3)`` the scene before the hand comes in and after it leaves: the per-pixel
    medians of the first and of the last STILL_FRAMES frames (the demo camera is static), or
    None for a video too short to have both. A pixel that matches either shows the still scene:
    where a part stood at one end, the other shows the table.

    Skin colour alone takes in a wooden table too: every table pixel was left out of the
    scores, and a pose that put a faucet handle partly over the table scored on the rest of
    it alone. One small scan's handle, at rest after the hand let go, matched 0.57 on 381
    samples 18 deg short of its true angle, against 0.54 on the 826 the true one showed.
    """
    it = iter(frames)
    first = list(islice(it, STILL_FRAMES))
    last = deque(it, maxlen=STILL_FRAMES)
    if len(first) < STILL_FRAMES or len(last) < STILL_FRAMES:
        return None
    return np.stack([np.median(np.stack(e), axis=0) for e in (first, last)]).astype(np.uint8)


def usable_pixels(
    bgr: npt.NDArray[np.uint8],
    hand: npt.NDArray[np.uint8] | None = None,
    still: npt.NDArray[np.uint8] | None = None,
) -> B:
    """``(H, W)`` pixels a score may use: not inside ``hand``, nor skin-coloured where the
    frame differs from both ``still`` scenes (:func:`still_scene`; None: skin-coloured
    anywhere)."""
    skin = cv2.inRange(cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb), SKIN_LO, SKIN_HI)
    if still is not None:
        lo, hi = np.zeros(3, np.uint8), np.full(3, MOVED_DIFF, np.uint8)
        kept = [cv2.inRange(cv2.absdiff(bgr, scene), lo, hi) for scene in still]
        grow = np.ones((2 * MOVED_GROW_PX + 1,) * 2, np.uint8)
        moved = cv2.dilate(cv2.bitwise_not(cv2.bitwise_or(kept[0], kept[1])), grow)
        skin = cv2.bitwise_and(skin, moved)
    if hand is not None:
        skin = cv2.bitwise_or(skin, hand)
    return skin == 0


def pose_scores(
    bgr: npt.NDArray[np.uint8],
    usable: B,
    T_cam_part: F64,
    texture: Texture,
    K: F64,
    min_samples: int = MIN_SAMPLES,
) -> tuple[F64, npt.NDArray[np.int64]]:
    """:func:`texture_score` of many poses of one part in one frame at once.

    Args:
        bgr: ``(H, W, 3)`` the frame.
        usable: ``(H, W)`` :func:`usable_pixels` of the frame.
        T_cam_part: ``(N, 4, 4)`` the poses.
        texture: The part's coloured vertices.
        K: ``(3, 3)`` intrinsics.
        min_samples: The samples a verdict needs (fewer for a subsampled texture).

    Returns:
        ``(N,)`` scores (NaN with fewer than ``min_samples`` samples) and ``(N,)`` sample counts.
    """
    N = len(T_cam_part)
    R, t = T_cam_part[:, :3, :3], T_cam_part[:, :3, 3]
    # Homogeneous pixel coordinates of every vertex in every pose, one (V, N) plane each, in
    # float32 (a thousandth of a pixel; half the memory traffic of these (V, 3N) planes).
    A = (
        (np.swapaxes(R, 1, 2) @ K.T).transpose(1, 2, 0).reshape(3, 3 * N)
    )  # v @ A + K t = K (R v + t)
    uvw = texture.vertices.astype(np.float32) @ A.astype(np.float32)
    uvw += (t @ K.T).T.reshape(-1).astype(np.float32)
    # A vertex faces the camera when n.(v + R^T t) < 0, in the part frame.
    facing = texture.normals.astype(np.float32) @ np.einsum("nji,nj->in", R, t).astype(np.float32)
    facing += (texture.normals * texture.vertices).sum(axis=1).astype(np.float32)[:, None]
    depth = uvw[:, 2 * N :]
    vi, ni = np.nonzero((facing < 0) & (depth > 1e-3))  # (vertex, pose) pairs in front
    z = depth[vi, ni]
    x = np.rint(uvw[vi, ni] / z).astype(np.int32)
    y = np.rint(uvw[vi, ni + N] / z).astype(np.int32)
    h, w = bgr.shape[:2]
    inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    vi, ni, pix = vi[inside], ni[inside], y[inside] * w + x[inside]
    n_inside = np.bincount(ni, minlength=N)
    keep = usable.reshape(-1)[pix]
    vi, ni, pix = vi[keep], ni[keep], pix[keep]
    # Zero-mean NCC over RGB from per-pose sums of the kept samples.
    n = np.bincount(ni, minlength=N).astype(np.float64)
    a = bgr.reshape(-1, 3)[pix][:, ::-1].astype(np.float64)  # frame RGB
    b = texture.colours[vi]

    def sums(x: F64) -> F64:
        return np.asarray(np.bincount(ni, x, N), np.float64)

    sa = np.stack([sums(a[:, c]) for c in range(3)])
    sb = np.stack([sums(b[:, c]) for c in range(3)])
    m = np.maximum(n, 1.0)
    cov = sums((a * b).sum(axis=1)) - (sa * sb).sum(axis=0) / m
    var_a = sums((a * a).sum(axis=1)) - (sa * sa).sum(axis=0) / m
    var_b = sums((b * b).sum(axis=1)) - (sb * sb).sum(axis=0) / m
    den = np.sqrt(np.clip(var_a, 0, None) * np.clip(var_b, 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        score = np.where(den > 0, cov / den, np.nan)
    enough = (n_inside >= min_samples) & (n >= min_samples)
    samples = np.where(n_inside < min_samples, n_inside, n).astype(np.int64)
    return np.where(enough, score, np.nan), samples


def texture_score(
    bgr: npt.NDArray[np.uint8],
    T_cam_part: F64,
    texture: Texture,
    K: F64,
    hand: npt.NDArray[np.uint8] | None = None,
) -> tuple[float, int]:
    """How well the part's texture at ``T_cam_part`` matches the frame, and the samples it used.

    Args:
        bgr: ``(H, W, 3)`` the frame.
        T_cam_part: ``(4, 4)`` the pose to check.
        texture: The part's coloured vertices.
        K: ``(3, 3)`` intrinsics.
        hand: ``(H, W)`` nonzero where the hand is (:func:`hand_mask`), or None.

    Returns:
        The zero-mean NCC over RGB in [-1, 1] (NaN with fewer than MIN_SAMPLES samples) and
        the number of samples.
    """
    score, n = pose_scores(bgr, usable_pixels(bgr, hand), T_cam_part[None], texture, K)
    return float(score[0]), int(n[0])


def drifted(
    scores: F64, samples: npt.NDArray[np.int64] | None = None, measured: B | None = None
) -> B:
    """``(F,)`` frames whose pose drifted: a score under DRIFT_SHARE of the part's median.

    A drifted pose is carried on by the flow, so the frames after one stay drifted until
    one is seen to be right: a score of at least RECOVER_SHARE of the median on at least
    RECOVER_SAMPLES of the part's median sample count (a verdict on a sliver of the part
    beside the hand is too weak to clear it), or the part is lost (``measured`` false: it
    is found afresh after).

    Args:
        scores: ``(F,)`` :func:`texture_score` per frame, NaN without a verdict.
        samples: ``(F,)`` the samples each score used (None: every verdict counts in full).
        measured: ``(F,)`` frames with a measured pose (None: all).
    """
    F = len(scores)
    ok = np.isfinite(scores)
    out = np.zeros(F, bool)
    if ok.sum() < 3:
        return out
    ref = float(np.median(scores[ok]))
    if ref <= 0:
        return out
    n = np.full(F, np.inf) if samples is None else np.asarray(samples, np.float64)
    n_ref = float(np.median(n[ok]))
    low = ok & (np.nan_to_num(scores, nan=np.inf) < DRIFT_SHARE * ref)
    clear = ok & (np.nan_to_num(scores, nan=-np.inf) >= RECOVER_SHARE * ref)
    clear &= n >= RECOVER_SAMPLES * n_ref
    suspect = False
    for f in range(F):
        if low[f]:
            suspect = True
        elif clear[f] or (measured is not None and not measured[f]):
            suspect = False
        out[f] = suspect
    return out
