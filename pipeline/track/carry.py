"""Poses of a hand-held part from the hand that carries it.

A grasped part is often hidden by the hand that carries it (a mug held by its
handle, a toy in a closed fist) while the hand itself stays in view. Across
such a loss the part is still until the hand picks it up (unless it was lost
in the hand already), moves with the hand, and is still again once put down.
Its image then follows the palm's 2D keypoints, whose MediaPipe estimates are
steady, rather than MediaPipe's 3D hand, whose depth and rotation are not
(measured on the mug: tens of degrees and centimetres of drift over a carry).
Rotation goes from the part's pose before the loss to the one after it; so does
depth, unless the table's normal is known: then each carried image point is put
on the vertical plane through the pick and the drop, where a lifted part is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation, Slerp

from .hands import INDEX_TIP, THUMB_TIP
from .smooth import quadratic_filter, true_runs

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]

PALM = (0, 1, 5, 9, 13, 17)  # wrist, thumb CMC and the four MCPs: rigid while the fingers close
TIPS = (THUMB_TIP, INDEX_TIP)
MIN_GAP = 5  # frames; shorter losses are the smoother's
MIN_SEEN = 0.6  # share of a loss's frames the hand must be seen in
END_REACH = 3  # frames from a loss's end within which the hand must be seen on the part
NEAR = 1.5  # fingertips within this many part radii (in the image) of the part's centre
MOVED_DEG = 5.0  # a loss the part crosses with less rotation and ...
MOVED_FRAC = 0.1  # ... less travel (share of its size) than this was no carry
PAUSE_FRAMES = 2.0  # px of displacement misfit one px/frame of palm speed at pick or drop costs
MISS_SHARE = 0.25  # the palm's displacement may miss the part's by this share of it (+5 px) ...
PAUSE_SHARE = 0.05  # ... and the palm may move this share of it a frame at the pick and the drop,
PAUSE_PEAK = 0.35  # ... and this share of its top speed between them
WITH_PALM = 0.4  # a part moving with the palm: its velocity is the palm's, scaled, to this share
SMOOTH_FRAMES = 7  # window of the quadratic filter over the hand's motion
MISFIT = 2.0  # a measurement next to a loss with over this times the part's median error ...
MAX_TRIM = 25  # ... joins the loss, up to this many frames each side
RISE_STEP = 0.05  # ... with the frames its error rose over, by this share of the median a frame
WEAK_SHARE = 0.5  # ... and so does one on under this share of its median inliers
MAX_BRIDGE = 10  # two losses at most this many misfit frames apart are one
MAX_SCALE = 2.0  # the part's image moves up to this many times the palm's, or this share of it


@dataclass(frozen=True)
class CarrySpan:
    """Frames ``[start, stop)`` of one part posed from one hand.

    Attributes:
        part: Part index.
        hand: Hand index (into the hands' arrays).
        start: First carried frame (the part was last seen at ``start - 1``).
        stop: One past the last carried frame (the part is seen again at ``stop``).
    """

    part: int
    hand: int
    start: int
    stop: int


def _on_part(tips_xy: F64, T_cam_part: F64, size: float, K: F64) -> bool:
    """Whether the fingertips' pixel lies on the part's image (a disc of the part's radius)."""
    c = T_cam_part[:3, 3]
    if not np.all(np.isfinite(tips_xy)) or c[2] <= 0:
        return False
    uv = (K @ c)[:2] / c[2]
    radius = K[0, 0] * 0.5 * size / c[2]
    return bool(np.linalg.norm(tips_xy.mean(0) - uv) <= NEAR * radius + 5.0)


def _hand_at_end(
    end: int, step: int, limit: int, seen: B, kp2d: F64, T: F64, size: float, K: F64
) -> int | None:
    """The frame within END_REACH of ``end`` (going ``step`` into the loss) where the hand is on the part."""
    for j in range(END_REACH + 1):
        f = end + step * j
        if not 0 <= f < limit or not seen[f]:
            continue
        if _on_part(kp2d[f, list(TIPS)], T[end], size, K):
            return f
    return None


def _moved(T_a: F64, T_b: F64, size: float) -> bool:
    """Whether a part was moved across a loss (a still part under a passing hand was not)."""
    ang = np.degrees(Rotation.from_matrix(T_b[:3, :3] @ T_a[:3, :3].T).magnitude())
    return bool(ang > MOVED_DEG or np.linalg.norm(T_b[:3, 3] - T_a[:3, 3]) > MOVED_FRAC * size)


def _with_palm(T: F64, end: int, beside: int, K: F64, kp2d: F64) -> bool:
    """Whether the part's image moves with the palm's between frames ``beside`` and ``end``.

    With it means as the carry moves it (:func:`_carry_one`): the palm's velocity scaled by
    ``1 / MAX_SCALE .. MAX_SCALE``. Unscaled, the full-size toy, moving 0.54 times its palm
    as its measurements began to drift in the hand, was taken for a part at rest: its carry
    needed a pick at a pause that never came, and its 39 frames (up to 20% of its size off in
    depth, sunk under the table) were gap-filled 4.6-7.6 deg off.
    """
    if not 0 <= beside < len(T):
        return False
    palm = kp2d[[beside, end]][:, list(PALM)].mean(axis=1)  # (2, 2) px
    if not np.all(np.isfinite(palm)):
        return False
    c = T[[beside, end], :3, 3]
    uv = (c @ K.T)[:, :2] / c[:, 2:3]
    vp, vu = palm[1] - palm[0], uv[1] - uv[0]
    v_palm = float(np.linalg.norm(vp))
    if v_palm <= 1.0:
        return False
    scale = float(vu @ vp) / v_palm**2
    if not 1 / MAX_SCALE <= scale <= MAX_SCALE:
        return False
    return float(np.linalg.norm(vu - scale * vp)) < WITH_PALM * scale * v_palm


def carry_losses(
    T_cam_part: F64,
    valid: B,
    size: float,
    kp2d: F64,
    K: F64,
    part: int = 0,
    up: F64 | None = None,
    error_px: F64 | None = None,
    inliers: F64 | None = None,
) -> tuple[F64, list[CarrySpan]]:
    """Fill the losses of one part that a hand on it spans with the hand's motion.

    A loss is carried when it is at least ``MIN_GAP`` frames long, the part is seen on both
    sides of it and moved across it, one hand is seen in most of its frames with its
    fingertips on the part at both ends, and the hand's motion explains the part's (see
    :func:`_carry_one`). Other losses keep the gap fill of :mod:`.smooth`.

    A part going into the hand (or coming out of it) is measured on a shrinking patch, and
    its last poses before the loss drift while they still count as seen: the small toy's
    last four ran to 6.9 deg off, their reprojection error rising to four times the part's
    median. So the frames next to a loss whose error is over ``MISFIT`` times the median
    (``error_px``) join it, with those over which it rose to that, frame over frame (the
    full-size toy's drift began 5 frames before its error crossed the line), at most
    ``MAX_TRIM`` each side. They are carried with the loss when it is carried (and left as
    they were when it is not). Two losses with only such frames between are carried as one
    when they can be: a re-find in the hand on points that slid with the fingers (a toy's,
    nine frames 9-27 deg off) is no measurement to carry from. So are the frames next to a
    loss measured on under ``WEAK_SHARE`` of the part's median ``inliers``: the few points a
    hand leaves uncovered as it lets go (the full-size mug's 21, tracked back from where it
    was found again, drifted to 8.5 deg off on 36 points against its 146, their error still
    low; a carry ending on them put the release 27 frames late, and 9 carried on past them).

    Args:
        T_cam_part: ``(F, 4, 4)`` the part's smoothed, gap-filled track (camera frame).
        valid: ``(F,)`` frames backed by a measurement of the part.
        size: The part's size (bounding-box diagonal), metres.
        kp2d: ``(F, H, 21, 2)`` hand keypoints in pixels (MediaPipe order), NaN where unseen.
        K: ``(3, 3)`` intrinsics.
        part: The part's index, recorded in the spans.
        up: ``(3,)`` the world's up in the camera frame (the table's normal), or None; with
            it a carried part's depth comes from its image on the vertical plane of its pick
            and drop (:func:`_in_lift_plane`).
        error_px: ``(F,)`` the measurements' mean reprojection error (inf where none: such a
            valid frame, a user's fix, is never taken in), or None to take the valid frames
            as they are.
        inliers: ``(F,)`` the measurements' inlier counts (inf where a valid frame is a
            user's fix), or None to take no frame as weak.

    Returns:
        ``(F, 4, 4)`` the track with the carried losses replaced, and the spans carried
        (which may take in valid frames next to a loss, see above).
    """
    out = np.array(T_cam_part, copy=True)
    spans: list[CarrySpan] = []
    seen = np.all(np.isfinite(kp2d), axis=(2, 3))  # (F, H)
    misfit = _misfits(valid, error_px) | _weak(valid, inliers)
    passable = _passable(valid, misfit)
    floor = 0  # one past the frame after the last span carried: spans never share a frame

    def carried(loss: tuple[int, int]) -> bool:
        nonlocal floor
        if loss[0] < floor:
            return False
        wide = _widen(*loss, valid, misfit, passable)
        for a, b in dict.fromkeys([(max(wide[0], floor), wide[1]), loss]):  # widened first
            carry = _carry_loss(out, a, b, size, seen, kp2d, K, up, loss)
            if carry is not None:
                out[a:b] = carry[1]
                spans.append(CarrySpan(part, carry[0], a, b))
                floor = b + 1
                return True
        return False

    for group in _bridged(true_runs(~valid), misfit):
        # Losses only misfits apart are one loss (a re-find in the hand that slid off), else
        # each on its own.
        if len(group) == 1 or not carried((group[0][0], group[-1][1])):
            for loss in group:
                carried(loss)
    return out, spans


def _bridged(losses: list[tuple[int, int]], misfit: B) -> list[list[tuple[int, int]]]:
    """``losses`` in groups of those with only misfit frames (at most ``MAX_BRIDGE``) between.

    A longer re-find is more often right: the small toy's 14 frames between two losses, at
    4-6 times the median error, were mostly within 3 deg, and carried across (a slerp where
    the true turn leaves the geodesic by 9 deg) its p95 went from 5.3 to 8.9 deg. Bridged,
    a finely cut toy's 9 frames, 9-27 deg off, went 22.3 -> 9.5 deg p95, and a full-size
    toy's 7 went 5.6 -> 2.7.
    """
    groups: list[list[tuple[int, int]]] = []
    for a, b in losses:
        if groups and a - groups[-1][-1][1] <= MAX_BRIDGE and misfit[groups[-1][-1][1] : a].all():
            groups[-1].append((a, b))
        else:
            groups.append([(a, b)])
    return groups


def _carry_loss(
    T: F64,
    a: int,
    b: int,
    size: float,
    seen: B,
    kp2d: F64,
    K: F64,
    up: F64 | None,
    loss: tuple[int, int] | None = None,
) -> tuple[int, F64] | None:
    """The carrying hand and the poses of frames ``[a, b)``, or None when no hand carries it.

    ``loss`` is the loss that ``[a, b)`` widens: the hand must be on the part at each end of
    either (a hand that let go of a part may be gone by the first firm measurement of it).
    """
    F, H = kp2d.shape[:2]
    if a == 0 or b == F or b - a < MIN_GAP or not _moved(T[a - 1], T[b], size):
        return None
    best: tuple[int, int] | None = None  # (hand, the frame it is first seen on the part)
    for h in range(H):
        if seen[a:b, h].mean() < MIN_SEEN:
            continue
        hand = (seen[:, h], kp2d[:, h])
        ends = list(dict.fromkeys([(a, b), loss or (a, b)]))
        fa = _first([_hand_at_end(e - 1, 1, F, *hand, T, size, K) for e, _ in ends])
        fb = _first([_hand_at_end(e, -1, F, *hand, T, size, K) for _, e in ends])
        if fa is not None and fb is not None and (best is None or fa < best[1]):
            best = (h, fa)
    if best is None:
        return None
    poses = _carry_one(T, a - 1, b, seen[:, best[0]], kp2d[:, best[0]], K, up)
    return None if poses is None else (best[0], poses)


def _first(frames: list[int | None]) -> int | None:
    """The first of ``frames`` that is not None, or None."""
    return next((f for f in frames if f is not None), None)


def _misfits(valid: B, error_px: F64 | None) -> B:
    """``(F,)`` valid frames whose reprojection error is over ``MISFIT`` times the median,
    with the frames over which it rose to that (or fell from it)."""
    if error_px is None or not valid.any():
        return np.zeros(len(valid), bool)
    e = np.asarray(error_px, np.float64)
    measured = valid & np.isfinite(e)
    if not measured.any():
        return np.zeros(len(valid), bool)
    median = float(np.median(e[measured]))
    out = measured & (e > MISFIT * median)
    step = RISE_STEP * median
    # A drift begins where the error began to rise: flow points that slide keep fitting
    # one another, so the error climbs frame over frame from the last re-anchor (and falls
    # so after a loss, as the part comes out of the hand).
    for a, b in true_runs(out):
        while a >= 2 and measured[a - 2 : a].all() and e[a - 1] > e[a - 2] + step:
            a -= 1
        while b + 1 < len(e) and measured[b : b + 2].all() and e[b] > e[b + 1] + step:
            b += 1
        out[a:b] = True
    return out


def _weak(valid: B, inliers: F64 | None) -> B:
    """``(F,)`` valid frames measured on under ``WEAK_SHARE`` of the part's median inliers."""
    if inliers is None or not valid.any():
        return np.zeros(len(valid), bool)
    n = np.asarray(inliers, np.float64)
    measured = valid & np.isfinite(n)  # inf: a user's fix, never taken in
    if not measured.any():
        return np.zeros(len(valid), bool)
    return measured & (n < WEAK_SHARE * float(np.median(n[measured])))


def _passable(valid: B, misfit: B) -> B:
    """``(F,)`` the frames a widened loss may cross: misfits and losses under ``MIN_GAP``."""
    passable = misfit.copy()
    for x, y in true_runs(~valid):
        passable[x:y] |= y - x < MIN_GAP
    return passable


def _widen(a: int, b: int, valid: B, misfit: B, passable: B) -> tuple[int, int]:
    """The loss ``[a, b)`` with the ``passable`` frames next to it, on a side where a valid
    frame that fits (the carry's end) lies within ``MAX_TRIM`` frames; else that side as is."""
    F = len(valid)
    start = a
    while start > 0 and a - start < MAX_TRIM and passable[start - 1]:
        start -= 1
    if start == 0 or not valid[start - 1] or misfit[start - 1]:
        start = a
    stop = b
    while stop < F and stop - b < MAX_TRIM and passable[stop]:
        stop += 1
    if stop == F or not valid[stop] or misfit[stop]:
        stop = b
    return start, stop


def _carry_one(
    T: F64, last: int, nxt: int, seen: B, kp2d: F64, K: F64, up: F64 | None = None
) -> F64 | None:
    """Poses for frames ``last + 1 .. nxt - 1``: still, then carried by the hand, then still.

    ``last`` and ``nxt`` are the frames the part is seen in either side of the loss. The
    hand picks the part up at frame ``g`` and puts it down at ``r``: of the pairs that pass
    both gates, the one whose palm displacement in the image best matches the part's, at
    frames the palm is slow, both against the part's travel and against the palm's top speed
    between them (a hand pauses to close and to open; an end where the part is seen moving
    with the palm needs no pause: the part is in the hand there).

    In between, the part's image moves as the palm's does, scaled: a palm nearer the camera
    than the part moves further in the image, and a hand turning as it carries moves a part
    held away from the palm by less or more than the palm (the full-size toy's image moved
    0.55-0.7 times its palm's). The scale is the one that best maps the palm's displacement
    from ``g`` to ``r`` onto the part's, within ``1 / MAX_SCALE .. MAX_SCALE``; what it
    leaves at ``r`` is spread over the carry. Depth and rotation go from those at ``last``
    to those at ``nxt`` as the palm covers its path. None when the hand's motion does not
    explain the part's (no pick and drop at pauses that match its displacement): the gap
    fill stands.
    """
    frames = np.arange(last, nxt + 1)
    n = len(frames)
    idx = frames[seen[last : nxt + 1]]
    palm = np.nanmean(kp2d[idx][:, list(PALM)], axis=1)  # (m, 2) px
    clamp = np.clip(frames, idx[0], idx[-1])
    P = quadratic_filter(
        np.stack([np.interp(clamp, idx, palm[:, k]) for k in range(2)], axis=1), SMOOTH_FRAMES
    )
    c = T[[last, nxt], :3, 3]
    uv = (c @ K.T)[:, :2] / c[:, 2:3]
    d = uv[1] - uv[0]
    speed = np.linalg.norm(np.gradient(P, axis=0), axis=1)  # px a frame
    # Where the part is seen moving with the palm, it is in the hand already: the pick (the
    # drop) may be that end itself, with no pause.
    pause_g, pause_r = speed.copy(), speed.copy()
    if _with_palm(T, last, last - 1, K, kp2d):
        pause_g[0] = 0.0
    if _with_palm(T, nxt, nxt + 1, K, kp2d):
        pause_r[-1] = 0.0
    D = P[None, :] - P[:, None]  # [g, r] the palm's image displacement from g to r
    scale = np.clip((D @ d) / np.maximum((D * D).sum(axis=2), 1e-9), 1 / MAX_SCALE, MAX_SCALE)
    miss = np.linalg.norm(scale[..., None] * D - d, axis=2)  # [g, r]
    travel = float(np.linalg.norm(d))
    # A pause is slow against the carry it starts or ends, too: on a long carry, 5% of the
    # travel let a pick pass where the palm moved at its top speed (a full-size toy's, 18
    # frames late, where a free scale matched the rest of the palm's path to the part's).
    peak = np.maximum.accumulate(np.triu(np.broadcast_to(speed, (n, n))), axis=1)  # [g, r]
    pause_gate = np.minimum(PAUSE_SHARE * travel, PAUSE_PEAK * peak)
    cost = miss + PAUSE_FRAMES * (pause_g[:, None] + pause_r[None, :])
    cost[np.tril_indices(n)] = np.inf  # g < r
    # The best pair among those that pass both gates (else the best pair, which fails them).
    fits = (miss <= MISS_SHARE * travel + 5.0) & (
        np.maximum(pause_g[:, None], pause_r[None, :]) <= pause_gate
    )
    if np.isfinite(cost[fits]).any():
        cost = np.where(fits, cost, np.inf)
    g, r = (int(i) for i in np.unravel_index(int(np.argmin(cost)), cost.shape))
    if miss[g, r] > MISS_SHARE * travel + 5.0 or max(pause_g[g], pause_r[r]) > pause_gate[g, r]:
        return None
    path = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    u = np.clip((path - path[g]) / max(path[r] - path[g], 1e-9), 0.0, 1.0)  # carry progress
    s = np.clip((np.arange(n) - g) / max(r - g, 1), 0.0, 1.0)[:, None]
    carried = uv[0] + scale[g, r] * (P - P[g]) + s * (d - scale[g, r] * (P[r] - P[g]))
    k = np.arange(n)[:, None]
    uv_part = np.where(k < g, uv[0], np.where(k > r, uv[1], carried))
    z = (1 - u) * c[0, 2] + u * c[1, 2]
    rays = np.c_[uv_part, np.ones(n)] @ np.linalg.inv(K).T  # z = 1
    if up is not None:
        z = _in_lift_plane(rays, c[0], c[1], up, z, (k[:, 0] > g) & (k[:, 0] < r))
    out = np.repeat(np.eye(4)[None], n, axis=0)
    out[:, :3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix(T[[last, nxt], :3, :3]))(u).as_matrix()
    out[:, :3, 3] = rays * z[:, None]
    return out[1:-1]


def _in_lift_plane(rays: F64, a: F64, b: F64, up: F64, z: F64, carried: B) -> F64:
    """``(n,)`` depths putting each carried ray's point on the vertical plane through ``a`` and ``b``.

    A hand carries a part from its pick ``a`` to its drop ``b`` (camera frame) lifting it on
    the way: ``a + u (b - a) + h up`` for a progress ``u`` and a lift ``h``, which the ray
    ``t rays[k]`` through its image fixes (three equations, three unknowns). A lerp of the
    depths misses the lift, which in a camera looking down runs along the rays: the mug's
    depth was 7 cm off mid-carry. Frames where the plane is seen edge-on (the ray nearly in
    it) or the solution leaves the carry (``u`` outside [-0.25, 1.25]) keep ``z``.
    """
    out = np.array(z, copy=True)
    ab = b - a
    for k in np.flatnonzero(carried):
        M = np.c_[ab, up, -rays[k]]
        if abs(np.linalg.det(M)) < 1e-3 * np.linalg.norm(ab) * np.linalg.norm(rays[k]):
            continue
        u, _, t = np.linalg.solve(M, -a)
        if -0.25 <= u <= 1.25 and t > 0:
            out[k] = t * rays[k, 2]
    return out
