"""Parts from the demo's motion: find the pieces of the scan that the video moves on their own.

The part groups of ``reconstruct`` come from colour and shape, so a drawer
front flush with its cabinet, or a handle the colour of its tap, can stay one
part with its body. The demo shows what the groups cannot: which surface moves.
Every leaf of the part hierarchy on a part that stays put is carried through
the video on that part's track, and the video is compared with the first frame
where the leaf lands: a leaf that stays with its part looks the same, one that
moves on its own does not. Pixels near a detected hand, and surface hidden in
the first frame or behind another part, are left out; moving leaves near each
other form a piece, grown a little into surface the first frame did not see.

A piece becomes a part by a ``carve`` edit (``task.reconstruct.part_edits``),
which names places rather than group ids. :func:`split_by_motion` is the whole
loop: track, carve, reconstruct (which reuses the scan's geometry, so the world
frame the places are in stays), track again.

The demo also shows the opposite: a child part that moves only with its parent
(its joint came out ``fixed``: a toy's head the cut split from its body by
colour) is one rigid thing with it, tracked better as one part, on all of its
features, than as two. :func:`split_by_motion` merges it into its parent by a
``merge`` edit that names both by places, as a carve does.
"""

# cv2 stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false

from __future__ import annotations

import threading
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import R2R2RError
from ..progress import ProgressFn
from ..task import Workspace
from ..task.sections.reconstruct import PartEdit
from ._assets import SceneModel
from .video import VideoInfo, iter_frames

if TYPE_CHECKING:
    from .stage import TrackResult

F64 = npt.NDArray[np.float64]
SAMPLE_FRAMES = 12
CELL_PX = 3  # z-buffer cell of the first-frame visibility test
MOVED_GREY = 15.0  # median grey difference (0-255) of a leaf that moved from where its part has it
MOVED_OVER_NOISE = 5.0  # ... and at least this many times the median leaf's difference
FRAME_QUANTILE = 70.0  # a leaf's score: this percentile over the sampled frames
LINK_GAP = 4.0  # moving leaves this many supervoxels apart are one piece (across a hand's shadow)
GROW_STEPS = 2  # supervoxel rings a piece grows into surface the first frame did not see
MIN_PIECE_FRACTION = 0.05  # of its object's points: smaller ones are mostly mis-fused edges
MAX_PIECE_FRACTION = 0.9  # a piece this large is the whole object moving: no split
SAME_PART_IOU = 0.8  # a piece that already is a part needs no carve
SPLIT_ROUNDS = 3  # rounds of edits split_by_motion makes at most


class NothingMovesError(R2R2RError):
    """No part moves in the demo; ``pieces`` are what it moves of parts that stay (maybe none)."""

    def __init__(self, message: str, pieces: Sequence[MovingPiece]) -> None:
        super().__init__(message)
        self.pieces = tuple(pieces)


@dataclass(frozen=True)
class MovingPiece:
    """A piece of the scan that the demo moves apart from the part(s) holding it.

    Attributes:
        parts: The parts it is carved from, by name.
        fraction: Its share of its object's points.
        score: Its median grey difference from where its parts have it (0-255).
        points: ``(K, 3)`` points sampling its surface, world frame at scan time, metres.
    """

    parts: tuple[str, ...]
    fraction: float
    score: float
    points: F64

    def edit(self, name: str) -> PartEdit:
        """The ``carve`` edit that makes this piece a part called ``name``."""
        return PartEdit(
            op="carve",
            name=name,
            points=[
                (round(float(x), 5), round(float(y), 5), round(float(z), 5))
                for x, y, z in self.points
            ],
        )


def _frames(info: VideoInfo, wanted: set[int]) -> dict[int, npt.NDArray[np.uint8]]:
    return {f: bgr for f, bgr in enumerate(iter_frames(info)) if f in wanted}


def _sample(image: npt.NDArray[np.float32], uv: F64) -> npt.NDArray[np.float32]:
    """Bilinear samples of ``image`` at ``(N, 2)`` pixels (NaN outside)."""
    n = len(uv)
    rows = -(-n // 1024) or 1  # remap's maps must stay under 32767 on a side
    m = np.full((rows * 1024, 2), -1e6, np.float32)
    m[:n] = uv
    m = m.reshape(rows, 1024, 2)
    out = cv2.remap(image, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderValue=np.nan)
    return np.asarray(out, np.float32).reshape(-1)[:n]


def hand_masks(
    hands: Sequence[tuple[int, F64]], frames: Sequence[int], size: tuple[int, int], reach: int
) -> dict[int, npt.NDArray[np.float32]]:
    """Per frame, 255 where a hand may be: the hull of its keypoints, grown by a third of its size.

    Args:
        hands: ``(frame, (21, 2) keypoints in pixels)`` of every hand detection.
        frames: The frames wanted.
        size: ``(height, width)``.
        reach: Detections up to this many frames away count (hands run on every n-th frame).
    """
    out = {}
    for f in frames:
        m = np.zeros(size, np.uint8)
        for g, xy in hands:
            if abs(g - f) > reach or not np.isfinite(xy).all():
                continue
            hull = np.zeros(size, np.uint8)
            cv2.fillConvexPoly(
                hull, cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2).astype(np.int32), 255
            )
            grow = int(np.linalg.norm(xy.max(0) - xy.min(0)) / 3) | 1
            m = np.maximum(m, cv2.dilate(hull, np.ones((grow, grow), np.uint8)))  # grown once each
        out[f] = m.astype(np.float32)
    return out


def leaf_motion(
    h_xyz: F64,
    point_leaf: npt.NDArray[np.int64],
    leaves: int,
    point_part: npt.NDArray[np.int64],
    T_scan_inv: F64,
    T_cam_part: F64,
    frames: dict[int, npt.NDArray[np.uint8]],
    hands: dict[int, npt.NDArray[np.float32]],
    K: F64,
    depth_tol: float,
) -> F64:
    """``(leaves,)`` each leaf's grey difference from where its part's track puts it (NaN: unseen).

    Args:
        h_xyz: ``(N, 3)`` the hierarchy's points, world frame at scan time.
        point_leaf: ``(N,)`` leaf of each point.
        leaves: Number of leaves.
        point_part: ``(N,)`` track index of each point's part (-1: none).
        T_scan_inv: ``(P, 4, 4)`` each part's ``T_part_world`` at scan time.
        T_cam_part: ``(F, P, 4, 4)`` the tracked poses.
        frames: BGR frames by index; the first is the reference.
        hands: Per frame of ``frames``, 255 where a hand may be (:func:`hand_masks`).
        K: ``(3, 3)`` demo intrinsics.
        depth_tol: Metres behind the nearest surface point of a cell that still count as seen.
    """
    keep = point_part >= 0
    xyz, leaf, part = h_xyz[keep], point_leaf[keep], point_part[keep]
    X = np.c_[xyz, np.ones(len(xyz))]
    local = np.einsum("nij,nj->ni", T_scan_inv[part], X)  # points in their part's frame

    def project(f: int) -> tuple[F64, F64]:
        cam = np.einsum("nij,nj->ni", T_cam_part[f, part], local)[:, :3]
        z = cam[:, 2]
        with np.errstate(all="ignore"):
            uv = (cam @ K.T)[:, :2] / z[:, None]
        uv[~(z > 1e-3)] = -1e6
        return uv, z

    order = sorted(frames)
    ref_f = order[0]
    ref = frames[ref_f]
    H, W = ref.shape[:2]
    cw, ch = W // CELL_PX + 1, H // CELL_PX + 1

    def seen(uv: F64, z: F64) -> npt.NDArray[np.bool_]:
        """The points nearest the camera in their z-buffer cell (within ``depth_tol``)."""
        cell = np.floor(uv / CELL_PX).astype(np.int64)
        inside = (cell[:, 0] >= 0) & (cell[:, 1] >= 0) & (cell[:, 0] < cw) & (cell[:, 1] < ch)
        key = np.where(inside, cell[:, 1] * cw + cell[:, 0], 0)
        zmin = np.full(cw * ch, np.inf)
        np.minimum.at(zmin, key[inside], z[inside])
        return inside & (z <= zmin[key] + depth_tol)

    uv0, z0 = project(ref_f)
    visible = seen(uv0, z0)
    grey0 = cv2.cvtColor(ref, cv2.COLOR_BGR2GRAY).astype(np.float32)
    visible &= _sample(hands[ref_f], uv0) < 0.5
    ref_grey = _sample(grey0, uv0[visible])
    vl = leaf[visible]

    per_frame = []
    for f in order[1:]:
        uv, z = project(f)
        hidden = ~seen(uv, z)[visible]  # behind another part's surface now (an opened drawer)
        uv = uv[visible]
        g = _sample(cv2.cvtColor(frames[f], cv2.COLOR_BGR2GRAY).astype(np.float32), uv)
        d = np.abs(g - ref_grey)
        d[hidden | (_sample(hands[f], uv) >= 0.5)] = np.nan
        ok = np.isfinite(d)
        med = np.full(leaves, np.nan)
        if ok.any():
            # Median per leaf: sort by (leaf, value) and pick each run's middle.
            lv, dv = vl[ok], d[ok]
            o = np.lexsort((dv, lv))
            lv, dv = lv[o], dv[o]
            starts = np.flatnonzero(np.r_[True, lv[1:] != lv[:-1]])
            counts = np.diff(np.r_[starts, len(lv)])
            good = counts >= 3
            med[lv[starts[good]]] = dv[starts[good] + counts[good] // 2]
        per_frame.append(med)
    if not per_frame:
        return np.full(leaves, np.nan)
    stack = np.array(per_frame)
    scored = np.isfinite(stack).any(axis=0)
    out = np.full(leaves, np.nan)
    with np.errstate(all="ignore"):
        out[scored] = np.nanpercentile(stack[:, scored], FRAME_QUANTILE, axis=0)
    return out


def find_moving_pieces(
    assets: Path,
    cut_scale: float,
    edits: Sequence[PartEdit],
    scene: SceneModel,
    T_cam_part: F64,
    info: VideoInfo,
    K: F64,
    hands: Sequence[tuple[int, F64]],
    hands_every: int,
    still: Sequence[int],
) -> list[MovingPiece]:
    """The pieces of the scan that the demo moves apart from the parts holding them.

    Args:
        assets: ``assets/`` (``hierarchy.json``, ``points.npz``).
        cut_scale: ``task.reconstruct.cut_scale`` the assets were cut at.
        edits: ``task.reconstruct.part_edits`` they were cut with.
        scene: The tracked parts.
        T_cam_part: ``(F, P, 4, 4)`` the smoothed track, every frame filled (NaN for a part
            with no track: its points are left out).
        info: The demo video.
        K: ``(3, 3)`` demo intrinsics.
        hands: ``(frame, (21, 2) keypoints in pixels)`` of every hand detection.
        hands_every: Hands were detected on every n-th frame.
        still: The parts (indices) that stay put in the demo, tracked or riding on a tracked
            parent. Only their pieces are looked for: a part that moves is tracked less
            surely (a carried mug is lost under the hand), and its misfit is no sign of a
            piece; every part with a track still hides what is behind it.

    Returns:
        The pieces, largest first; empty when every part moves as one.
    """
    from ..reconstruct.groups import (
        apply_edits,
        carve_points,
        leaf_spacing,
        load_hierarchy,
        parts_at,
    )

    if not (assets / "hierarchy.json").is_file():
        return []  # assets without a part hierarchy (made by hand or by a test fixture)
    h = load_hierarchy(assets)
    drafts = apply_edits(h, parts_at(h, cut_scale), edits)
    index = {p.name: p.index for p in scene.parts}
    leaf_part = np.full(h.leaves, -1, np.int64)
    part_leaves: dict[int, set[int]] = {}
    for d in drafts:
        if d.role == "part" and d.name in index:
            leaf_part[list(d.leaves)] = index[d.name]
            part_leaves[index[d.name]] = d.leaves
    F = len(T_cam_part)
    wanted = set(np.linspace(0, F - 1, SAMPLE_FRAMES + 1).round().astype(int).tolist())
    frames = _frames(info, wanted)
    if len(frames) < 2:
        return []
    spacing = leaf_spacing(h)
    T_scan_inv = np.stack([np.linalg.inv(p.T_world_part_scan) for p in scene.parts])
    masks = hand_masks(hands, sorted(frames), (info.height, info.width), hands_every)
    score = leaf_motion(
        h.xyz, h.point_leaf, h.leaves, leaf_part[h.point_leaf], T_scan_inv, T_cam_part, frames,
        masks, K, depth_tol=spacing,
    )  # fmt: skip
    held = np.isin(leaf_part, np.asarray(still, np.int64))
    score[~held] = np.nan
    seen = np.isfinite(score)
    if not seen.any():
        return []
    tau = max(MOVED_GREY, MOVED_OVER_NOISE * float(np.median(score[seen])))
    moving = seen & (score > tau)
    static = (seen & ~moving) | (~held & (leaf_part >= 0))  # moving parts bound the growth
    pairs = cKDTree(h.centre).query_pairs(1.9 * spacing, output_type="ndarray")
    a, b = (pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, np.int64),) * 2
    same_obj = h.leaf_object[a] == h.leaf_object[b]
    a, b = a[same_obj], b[same_obj]
    for _ in range(GROW_STEPS):
        votes_m = np.bincount(a, moving[b], h.leaves) + np.bincount(b, moving[a], h.leaves)
        votes_s = np.bincount(a, static[b], h.leaves) + np.bincount(b, static[a], h.leaves)
        moving = moving | (~seen & held & (votes_m > votes_s))
    idx = np.flatnonzero(moving)
    near = cKDTree(h.centre[idx]).query_pairs(LINK_GAP * spacing, output_type="ndarray")
    near = (
        near[h.leaf_object[idx[near[:, 0]]] == h.leaf_object[idx[near[:, 1]]]]
        if len(near)
        else near
    )
    ia, ib = (idx[near[:, 0]], idx[near[:, 1]]) if len(near) else (np.zeros(0, np.int64),) * 2
    n, comp = connected_components(
        coo_matrix((np.ones(len(ia)), (ia, ib)), shape=(h.leaves, h.leaves)), directed=False
    )
    size = h.size[: h.leaves]
    obj_points = np.bincount(h.leaf_object, size, int(h.leaf_object.max()) + 1)
    pieces: list[tuple[int, MovingPiece]] = []
    for c in range(n):
        leaves = np.flatnonzero((comp == c) & moving)
        if len(leaves) == 0:
            continue
        pts = int(size[leaves].sum())
        frac = pts / float(obj_points[np.bincount(h.leaf_object[leaves]).argmax()])
        if not MIN_PIECE_FRACTION <= frac <= MAX_PIECE_FRACTION:
            continue
        mine = set(leaves.tolist())
        holders = sorted({int(leaf_part[k]) for k in leaves if leaf_part[k] >= 0})
        if any(
            len(mine & part_leaves[p]) / len(mine | part_leaves[p]) >= SAME_PART_IOU
            for p in holders
        ):
            continue
        piece = MovingPiece(
            parts=tuple(scene.parts[p].name for p in holders),
            fraction=frac,
            score=float(np.nanmedian(score[leaves])),
            points=carve_points(h, mine),
        )
        pieces.append((pts, piece))
    return [p for _, p in sorted(pieces, key=lambda t: -t[0])]


def _merge_edits(ws: Workspace, pairs: Sequence[tuple[str, str]]) -> dict[str, PartEdit]:
    """Per child, the edit that merges it into its parent, naming both by places."""
    from ..reconstruct.groups import apply_edits, load_hierarchy, parts_at, place_points

    if not pairs or not (ws.assets_dir / "hierarchy.json").is_file():
        return {}
    task = ws.load()
    h = load_hierarchy(ws.assets_dir)
    drafts = apply_edits(h, parts_at(h, task.reconstruct.cut_scale), task.reconstruct.part_edits)
    leaves = {d.name: d.leaves for d in drafts if d.role == "part"}
    out: dict[str, PartEdit] = {}
    for parent, child in pairs:
        if leaves.get(parent) and leaves.get(child):
            points = np.concatenate(
                [place_points(h, leaves[parent]), place_points(h, leaves[child])]
            )
            out[child] = PartEdit(
                op="merge",
                points=[
                    (round(float(x), 5), round(float(y), 5), round(float(z), 5))
                    for x, y, z in points
                ],
            )
    return out


def split_by_motion(
    ws: Workspace,
    *,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    use_cache: bool = True,
) -> tuple[TrackResult, list[str], list[str]]:
    """Track; carve every piece the demo moves on its own into a part, merge every child
    that moves only with its parent into it; reconstruct; track again, until nothing changes.

    What a user does by hand in the parts panel, in one call: the carve and merge edits
    are appended to ``task.reconstruct.part_edits`` (so they are kept and re-applied),
    ``reconstruct`` runs again, then ``track``. The new track can show more: a child whose
    joint its parent's drifting track hid on the first pass rides on the body tracked on
    the merged pieces' features. So the loop goes on while a track asks for edits, for at
    most ``SPLIT_ROUNDS`` rounds of edits.

    Returns:
        The last track's result, the names of the new parts and those of the parts merged
        into their parents (both empty when nothing was changed).

    Raises:
        R2R2RError: as ``run_reconstruct`` and ``run_track`` do.
    """
    from ..reconstruct import run_reconstruct
    from .stage import run_track

    added: list[str] = []
    merged: list[str] = []
    for round_ in range(SPLIT_ROUNDS + 1):
        # A pass's warnings speak of parts that the split replaces: kept back, and given
        # out only from the pass that changes nothing (or the last one).
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            try:
                result = run_track(
                    ws, progress=progress, cancel=cancel, use_cache=use_cache or round_ > 0
                )
            except NothingMovesError as exc:
                if not exc.pieces or round_ == SPLIT_ROUNDS:
                    raise
                pieces, merges = exc.pieces, {}
            else:
                pieces, merges = result.moving_pieces, _merge_edits(ws, result.riders)
        if round_ == SPLIT_ROUNDS or not (pieces or merges):
            for w in seen:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            return result, added, merged
        added += _apply_edits(ws, pieces, merges)
        merged += list(merges)
        run_reconstruct(ws, progress=progress, cancel=cancel)
    raise AssertionError("unreachable: the last round returns")


def _apply_edits(
    ws: Workspace, pieces: Sequence[MovingPiece], merges: dict[str, PartEdit]
) -> list[str]:
    """Append a carve per piece and the merges to the task's part edits; the new parts' names."""
    from ._assets import load_scene

    task = ws.load()
    taken = {p.name for p in load_scene(ws.assets_dir).parts}
    taken |= {e.name for e in task.reconstruct.part_edits if e.name}
    names = (f"moving_{k}" if k else "moving" for k in range(len(taken) + len(pieces) + 1))
    added = [n for n in names if n not in taken][: len(pieces)]
    task.reconstruct.part_edits += [p.edit(n) for p, n in zip(pieces, added, strict=True)]
    task.reconstruct.part_edits += list(merges.values())
    ws.save(task)
    return added
