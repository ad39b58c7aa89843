"""Render-and-compare tracking of a child part along its revolute joint.

A handle turned by the hand is mostly hidden under the fingers, and the flow
points left on it ride them: PnP then runs off in depth. On the faucet example
the handle's pose ended 25 cm deeper and 20 deg tilted, while its turn about
the hinge stayed within a few degrees. On its joint the handle has one degree
of freedom, and its own texture fixes it: the :mod:`.appearance` score over
the joint angle peaks within a grid step of the true angle in every frame,
under the hand too.

So the axis comes from the joint fit (:mod:`.articulation`), which the
rotations alone give well. The hinge point, which the drifting translations
cannot give, comes from the texture: a grid around the child and a finer one
around its contact with the parent are scored on a few turned frames (the best
angle within 40 deg of the fit's, which the flow under-reads), the best and the
priors (the fit's hinge, the contact)
refined by a pattern search; the candidates are then compared on frames spread
over the whole video, where the true hinge stood out on four scans of the faucet
when the few frames alone did not. The angle per frame comes from the score over
an angle grid, chosen jointly over the video by dynamic programming with a cost
on turning, so a frame that shows little of the part follows its neighbours; the
grid spans the fit's range and grows where the chosen path meets its edge. Until
the flow's turn begins the path keeps to the flow's angle, which the still child
in plain view gives well and a poorly matching texture need not.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from itertools import islice

import numpy as np
import numpy.typing as npt

from ._parallel import frame_pool, ordered_map
from .appearance import DRIFT_SHARE, MIN_SAMPLES, Texture, hand_mask, pose_scores, usable_pixels
from .articulation import Joint
from .smooth import frames_to_nearest, gap_confidence, quadratic_filter

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]

MAX_VERTICES = 2000  # texture points a score uses (every k-th vertex) ...
RANK_VERTICES = 1000  # ... and the first ranking of the hinge grid, whose ...
RANK_KEPT = 10  # ... best this many are scored again on MAX_VERTICES
SEARCH_FRAMES = 6  # turned frames the hinge search runs on: the clearest of as many spans
CHECK_FRAMES = 30  # frames (evenly spread) on which the hinge candidates are compared ...
CHECK_STEP_DEG = 3.0  # ... over an angle grid this fine
HINGE_GRID = 19  # hinge points per side of the first grid around the child (1 cm apart) ...
HINGE_REACH = 0.5  # ... which spans this share of the child's size either way, ...
HINGE_OFF_CHILD = 0.1  # ... at most this share of it from the child, seen along the axis
HINGE_STARTS = 3  # the best candidates refined by a pattern search ...
HINGE_TOL_M = 0.002  # ... down to this step
SEARCH_SPAN_DEG = 40.0  # in the hinge search, angles this far either side of the fit's
SEARCH_STEP_DEG = 4.0
MARGIN_DEG = 15.0  # the angle grid reaches this far beyond the fit's range
STEP_DEG = 1.5
GROW_DEG = 30.0  # a path at the angle grid's edge grows it this far on that side ...
GROW_TIMES = 3  # ... at most this many times
TURN_COST = 0.02  # score per degree of turn between frames (0.01 let a leaving hand pull a handle 20 deg back)
SEEN_QUANTILE = 75  # a frame showing the child on fewer samples than this percentile ...
SEEN_POWER = 2.0  # ... weighs in the final path by their share of it, to this power
SMOOTH_FRAMES = 9  # window of the quadratic filter over the angles the path picked
MIN_TURN_DEG = 5.0  # a track turning less than this is no turn (see most_explaining)
REST_MARGIN = 5  # frames before the flow's turn begins that may be moving already
REST_TOL_DEG = 5.0  # before that, the angle stays this close to the flow's


@dataclass(frozen=True)
class JointTrack:
    """A child tracked along its joint by its texture.

    Attributes:
        joint: The joint, with the hinge point (``origin``) and the per-frame ``values``
            found from the images; the axis is the fit's.
        score: ``(F,)`` the texture score at the chosen angle, NaN without a verdict.
        samples: ``(F,)`` the texture samples each score used.
        seen: ``(F,)`` frames whose chosen pose scores a clear verdict (at least
            DRIFT_SHARE of the median score).
    """

    joint: Joint
    score: F64
    samples: npt.NDArray[np.int64]
    seen: B

    def explained(self) -> float:
        """The score at the chosen angles averaged over all frames, 0 without a verdict: how
        well the joint explains the video, to compare joints of one child by."""
        return float(np.mean(np.nan_to_num(self.score, nan=0.0)))

    def confidence(self) -> npt.NDArray[np.float32]:
        """``(F,)`` in [0, 1]: the score's share of its median where the verdict is clear, times
        the square root of the samples' share of theirs (at most 1); decaying from 0.4 away
        from such frames, as over a gap.

        A frame that shows little of the child is less sure: a full-size faucet's handle ran
        13 deg off for 30 frames on the sliver a holding hand left, at 0.8 of its median
        score; of its frames over 3 deg off, 80% read low now, against 6% (right frames
        reading low went from 1-4% to 1-12% on seven scans).
        """
        seen = self.seen
        if not seen.any():
            return gap_confidence(frames_to_nearest(seen)).astype(np.float32)
        ref = float(np.nanmedian(self.score[seen]))
        share = np.clip(np.nan_to_num(self.score, nan=0.0) / max(ref, 1e-6), 0.0, 1.0)
        usual = float(np.median(self.samples[seen]))
        shown = np.sqrt(np.clip(self.samples / max(usual, 1.0), 0.0, 1.0))
        conf = np.where(seen, share * shown, gap_confidence(frames_to_nearest(seen)))
        return conf.astype(np.float32)


def most_explaining(tracks: Iterable[JointTrack | None]) -> JointTrack | None:
    """Of one child's tracks on different joints, the one that explains the video best
    (:meth:`JointTrack.explained`) among those that turn at least ``MIN_TURN_DEG``; the
    first track when none does.

    A track that does not turn holds a pose swung out from under the hand, which can
    score well on the few pixels it shows (one about a box edge of a faucet's body did,
    better than the true turn).
    """
    tracks = list(tracks)
    turning = [
        t for t in tracks if t is not None and np.ptp(t.joint.values) >= np.radians(MIN_TURN_DEG)
    ]
    return max(turning, key=JointTrack.explained) if turning else tracks[0] if tracks else None


def _subsampled(texture: Texture, most: int = MAX_VERTICES) -> Texture:
    step = max(1, len(texture.vertices) // most)
    return Texture(texture.vertices[::step], texture.normals[::step], texture.colours[::step])


def _basis(axis: F64) -> tuple[F64, F64]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.asarray(np.cross(axis, helper), np.float64)
    e1 /= np.linalg.norm(e1)
    return e1, np.asarray(np.cross(axis, e1), np.float64)


def _poses(
    T_cam_parent: F64, joint: Joint, origin: F64, angles: F64, T_parent_child_scan: F64
) -> F64:
    """``(N, 4, 4)`` child poses in the camera for joint angles (rad) about ``origin``."""
    return T_cam_parent @ replace(joint, origin=origin).motion(angles) @ T_parent_child_scan


def _clear_share(usable: B, T_cam_child0: F64, K: F64, size: float) -> float:
    """The share of usable pixels (no hand, no skin) in the square the child may swing over."""
    x, y, z = K @ T_cam_child0[:3, 3]
    if z <= 1e-3:
        return 0.0
    r = K[0, 0] * size / z
    h, w = usable.shape
    x0, x1 = int(max(0, x / z - r)), int(min(w, x / z + r))
    y0, y1 = int(max(0, y / z - r)), int(min(h, y / z + r))
    return float(usable[y0:y1, x0:x1].mean()) if x1 > x0 and y1 > y0 else 0.0


def _point_key(q: F64) -> tuple[int, ...]:
    """``q`` (m) to the micrometre, as a key for points scored once."""
    return tuple(np.round(np.asarray(q) / 1e-6).astype(int).tolist())


def _pattern_search(
    total: Callable[[F64], float], start: F64, value: float, e1: F64, e2: F64, step: float
) -> tuple[float, F64]:
    """Hill-climb ``total`` from ``start`` (scoring ``value``) in the plane of ``e1``, ``e2``."""
    best, q = value, start
    while step >= HINGE_TOL_M:
        for d in (e1, -e1, e2, -e2):
            t = total(q + step * d)
            if t > best:
                best, q = t, q + step * d
                break
        else:
            step /= 2
    return best, q


def _best_path(S: F64, step_deg: float) -> npt.NDArray[np.int64]:
    """Per frame the grid index maximising the summed score minus TURN_COST per degree turned.

    ``S``: ``(F, N)`` scores, NaN without a verdict (no evidence either way).
    """
    F, N = S.shape
    gain = np.nan_to_num(S, nan=0.0)
    idx = np.arange(N)
    turn = TURN_COST * step_deg * np.abs(idx[:, None] - idx[None, :])  # (from, to)
    total = gain[0].copy()
    back = np.zeros((F, N), np.int64)
    for f in range(1, F):
        cand = total[:, None] - turn
        back[f] = np.argmax(cand, axis=0)
        total = cand[back[f], idx] + gain[f]
    path = np.zeros(F, np.int64)
    path[-1] = int(np.argmax(total))
    for f in range(F - 1, 0, -1):
        path[f - 1] = back[f, path[f]]
    return path


def _at_rest(seed: F64, ok: B) -> tuple[B, float]:
    """``(F,)`` the frames before the flow's turn begins (``REST_MARGIN`` before its values
    first leave their start, the median of its first ``REST_MARGIN`` posed frames, by
    ``REST_TOL_DEG``), and the flow's angle there (rad, their median).

    There the child is still and in plain view, and the flow measures it well (0.2 deg off
    on the faucet scans); the texture need not: a small scan's handle, at rest in the scan
    configuration, scored 0.56 there and 0.61 turned 40 deg about a hinge 2 cm off, and the
    angle path held that all video long.
    """
    F = len(seed)
    posed = np.flatnonzero(ok)
    if not len(posed):
        return np.zeros(F, bool), 0.0
    start = float(np.median(seed[posed[:REST_MARGIN]]))
    turning = np.flatnonzero(ok & (np.abs(seed - start) > np.radians(REST_TOL_DEG)))
    stop = (int(turning[0]) if len(turning) else 0) - REST_MARGIN
    rest = ok & (np.arange(F) < stop)
    return rest, float(np.median(seed[rest])) if rest.any() else 0.0


def _pinned(S: F64, angles: F64, rest: B, angle: float) -> F64:
    """``S`` (``(F, N)`` over ``angles``, rad) with the angles over ``REST_TOL_DEG`` from
    ``angle`` ruled out on the ``rest`` frames, for :func:`_best_path`."""
    out = np.array(S, copy=True)
    far = np.abs(angles - angle) > np.radians(REST_TOL_DEG)
    out[np.ix_(rest, far)] = -10.0  # under any path's worst score (NCC >= -1 a frame)
    return out


def _seen_weights(S: F64, n: npt.NDArray[np.int64]) -> F64:
    """``(F,)`` how much each frame's scores weigh against the cost of turning, by how much of
    the child it shows (the median samples over its angles, against the frames' SEEN_QUANTILE).

    The weight is per frame, not per angle: a weight per angle favours the angles that swing
    the child out from under the hand.
    """
    counts = np.where(np.isfinite(S), n, np.nan)
    seen = np.isfinite(counts).any(axis=1)
    if not seen.any():
        return np.ones(len(S))
    shown = np.zeros(len(S))
    shown[seen] = np.nanmedian(counts[seen], axis=1)
    ref = float(np.percentile(shown[seen], SEEN_QUANTILE))
    return np.minimum(1.0, shown / max(ref, 1.0)) ** SEEN_POWER


def _subgrid(S: F64, path: npt.NDArray[np.int64]) -> F64:
    """``(F,)`` offsets in grid steps (within ±0.5) of the parabola's peak around each pick."""
    F, N = S.shape
    out = np.zeros(F)
    for f, i in enumerate(path):
        if 0 < i < N - 1 and np.all(np.isfinite(S[f, i - 1 : i + 2])):
            a, b, c = S[f, i - 1], S[f, i], S[f, i + 1]
            den = a - 2 * b + c
            if den < 0:
                out[f] = float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    return out


def track_on_joint(
    frames: Callable[[], Iterable[npt.NDArray[np.uint8]]],
    T_cam_parent: F64,
    parent_valid: B,
    joint: Joint,
    T_parent_child_scan: F64,
    texture: Texture,
    K: F64,
    hands_xy: F64,
    size: float,
    contact: npt.ArrayLike | None = None,
    ignore: B | None = None,
    T_cam_child: F64 | None = None,
    still: npt.NDArray[np.uint8] | None = None,
) -> JointTrack | None:
    """Track a child along its revolute joint by its texture.

    Args:
        frames: Called (twice) for the video's frames in order, ``(H, W, 3)`` BGR.
        T_cam_parent: ``(F, 4, 4)`` the parent's poses.
        parent_valid: ``(F,)`` frames with a parent pose.
        joint: The fitted revolute joint (parent frame): its axis is kept, its values
            seed the hinge search.
        T_parent_child_scan: ``(4, 4)`` the child in the parent frame at joint value 0.
        texture: The child's coloured render-mesh vertices (part frame).
        K: ``(3, 3)`` intrinsics.
        hands_xy: ``(F, Hh, 21, 2)`` hand keypoints in pixels (NaN unseen); their pixels
            are left out of the scores.
        size: The child's size (m), which scales the hinge grid.
        contact: ``(3,)`` where the child touches the parent (parent frame), a likely hinge
            point, or None.
        ignore: ``(F,)`` frames whose image is no evidence (marked bad by the user): their
            angles follow their neighbours'.
        T_cam_child: ``(F, 4, 4)`` the child's own (flow) track, or None.
        still: :func:`.appearance.still_scene` of the video, or None (skin colour is then
            left out of the scores everywhere).

    Returns:
        The track, or None when the joint is not revolute or the texture gives no verdict.
        When its angles fit the frames no better than the flow's joint does, the flow's
        joint (``values_source`` ``"flow"``) if its poses fit them better than the child's
        own track, else None.
    """
    if joint.type != "revolute":
        return None
    F = len(T_cam_parent)
    tex, rank_tex = _subsampled(texture), _subsampled(texture, RANK_VERTICES)
    min_samples = max(20, round(MIN_SAMPLES * len(tex.vertices) / len(texture.vertices)))
    rank_samples = max(20, round(MIN_SAMPLES * len(rank_tex.vertices) / len(texture.vertices)))
    c = T_parent_child_scan[:3, 3]
    e1, e2 = _basis(joint.axis)
    seed = joint.values
    ok = np.asarray(parent_valid, bool)
    if ignore is not None:
        ok = ok & ~np.asarray(ignore, bool)
    if not ok.any():
        return None

    with frame_pool() as pool:

        def view(f: int, bgr: npt.NDArray[np.uint8]) -> B:
            hand = hand_mask((bgr.shape[0], bgr.shape[1]), hands_xy[f]) if hands_xy.size else None
            return usable_pixels(bgr, hand, still)

        def scores(
            f: int,
            bgr: npt.NDArray[np.uint8],
            usable: B,
            origin: F64,
            angles: F64,
            few: bool = False,
        ) -> tuple[F64, npt.NDArray[np.int64]]:
            T = _poses(T_cam_parent[f], joint, origin, angles, T_parent_child_scan)
            if few:
                return pose_scores(bgr, usable, T, rank_tex, K, rank_samples)
            return pose_scores(bgr, usable, T, tex, K, min_samples)

        def viewed(
            item: tuple[int, npt.NDArray[np.uint8]],
        ) -> tuple[int, npt.NDArray[np.uint8], B | None]:
            f, bgr = item
            return f, bgr, (view(f, bgr) if f < F and ok[f] else None)

        # 1. The hinge point. Candidates come from a grid, refined by a pattern search on a few
        # turned frames (the clearest of SEARCH_FRAMES spans); the one that explains the whole
        # video best (the angle path's summed score on CHECK_FRAMES frames) wins.
        reach = float(np.abs(seed[ok]).max())
        turned = ok & (np.abs(seed) > 0.3 * reach) if reach > 0 else np.zeros(F, bool)
        rest, rest_angle = _at_rest(seed, ok)
        spans = np.array_split(np.flatnonzero(turned), SEARCH_FRAMES) if turned.any() else []
        span_of = {int(f): k for k, span in enumerate(spans) for f in span}
        posed = np.flatnonzero(ok)
        check = set(
            posed[
                np.linspace(0, len(posed) - 1, min(CHECK_FRAMES, len(posed))).astype(int)
            ].tolist()
        )
        T_cam_child0 = T_cam_parent @ T_parent_child_scan
        held: dict[int, tuple[float, int, npt.NDArray[np.uint8], B]] = {}  # span -> clearest frame
        checked: dict[int, tuple[npt.NDArray[np.uint8], B]] = {}
        last = max([*span_of, *check]) if span_of else -1
        wanted = islice(enumerate(frames() if span_of else ()), last + 1)
        for f, bgr, usable in ordered_map(pool, viewed, wanted):
            if usable is None:
                continue
            if f in check:
                checked[f] = (bgr, usable)
            k = span_of.get(f)
            if k is not None:
                clear = _clear_share(usable, T_cam_child0[f], K, size)
                if k not in held or clear > held[k][0]:
                    held[k] = (clear, f, bgr, usable)
        offsets = np.radians(np.arange(-SEARCH_SPAN_DEG, SEARCH_SPAN_DEG + 1e-9, SEARCH_STEP_DEG))

        # Hinges are compared by the texture score alone, with no discount for samples the
        # hand hides: under the hand the true pose shows a quarter of the child, and a
        # discount had a hinge 8-9 cm off win on two faucet scans, whose poses swing the
        # child out from under the hand onto pixels that match it worse.
        # The pattern searches come back to points scored before (the one each step left,
        # the ones a search from a nearby start passed): each hinge is scored once.
        totals: dict[tuple[bool, tuple[int, ...]], float] = {}

        def total(origin: F64, few: bool = False) -> float:
            def best(k: int) -> float:
                _, f, bgr, usable = held[k]
                s = scores(f, bgr, usable, origin, seed[f] + offsets, few)[0]
                return float(np.nanmax(s)) if np.isfinite(s).any() else 0.0

            key = (few, _point_key(origin))
            if key not in totals:
                totals[key] = sum(pool.map(best, sorted(held)))
            return totals[key]

        lo = float(seed[ok].min()) - np.radians(MARGIN_DEG)
        hi = float(seed[ok].max()) + np.radians(MARGIN_DEG)
        coarse_step = np.radians(CHECK_STEP_DEG)
        coarse = np.arange(np.floor(lo / coarse_step), np.ceil(hi / coarse_step) + 1) * coarse_step

        def explained(origin: F64) -> float:
            S = np.stack(
                list(pool.map(lambda f: scores(f, *checked[f], origin, coarse)[0], sorted(checked)))
            )
            path = _best_path(_pinned(S, coarse, rest[sorted(checked)], rest_angle), CHECK_STEP_DEG)
            turn = TURN_COST * CHECK_STEP_DEG * float(np.abs(np.diff(path)).sum())
            return float(np.nansum(S[np.arange(len(S)), path])) - turn

        def level(q: F64) -> F64:
            return c + e1 * (e1 @ (q - c)) + e2 * (e2 @ (q - c))

        # Priors: the fit's hinge point and the contact with the parent, moved along the axis to
        # the child's level.
        priors = [level(joint.origin)] + (
            [level(np.asarray(contact))] if contact is not None else []
        )
        origin = priors[-1]
        if held:
            spacing = 2 * HINGE_REACH * size / (HINGE_GRID - 1)
            ticks = (np.arange(HINGE_GRID) - (HINGE_GRID - 1) / 2) * spacing
            fine = (np.arange(5) - 2) * spacing / 3  # and a finer one around the contact
            near = (
                [priors[-1] + u * e1 + v * e2 for u in fine for v in fine]
                if contact is not None
                else []
            )
            # A hinge lies on the child or at its edge: seen along the axis, nodes further
            # from the child's points than HINGE_OFF_CHILD of its size are left out. A third
            # of the faucet handle's nodes are kept; its stage ran 15-30% faster on eleven
            # scans, with the same figures.
            from scipy.spatial import KDTree

            pts = rank_tex.vertices @ T_parent_child_scan[:3, :3].T + T_parent_child_scan[:3, 3]
            flat = np.c_[(pts - c) @ e1, (pts - c) @ e2]
            uv = np.array([(u, v) for u in ticks for v in ticks])
            close = KDTree(flat).query(uv)[0] <= HINGE_OFF_CHILD * size
            hinges = priors + [c + u * e1 + v * e2 for u, v in uv[close]] + near
            # Ranked on half the texture points first, the best RANK_KEPT again on all of them:
            # the joint track took 20-30% less time (back to back on one scan; 27% over nine
            # faucet scans), with the same figures on eight (the ninth's hinge 2 mm further
            # off, its p95 4.7 -> 4.5 deg). Ranked on a quarter of the points, two of the nine
            # hinges came out 3-4 cm off; with the best 10 scored again, one of them 11 cm.
            first = sorted(((total(q, True), i) for i, q in enumerate(hinges)), reverse=True)
            ranked = sorted(((total(hinges[i]), i) for _, i in first[:RANK_KEPT]), reverse=True)
            # The best few, and the priors: the score peaks sharply at the hinge (1.6 cm off
            # put a full-size faucet handle turned 57 deg on the wrong pixels; 1 cm off halves
            # it). With nodes 3 cm apart, two of five faucet scans missed the hinge by 3.6 and
            # 11.6 cm; at 1 cm apart none did (the true hinge, scored, had won on both).
            starts = {i for _, i in ranked[:HINGE_STARTS]} | set(range(len(priors)))
            scored = {i: t for t, i in ranked}
            value = {i: scored[i] if i in scored else total(hinges[i]) for i in starts}
            found = [
                _pattern_search(total, hinges[i], value[i], e1, e2, spacing / 2)[1] for i in starts
            ]
            unique = {_point_key(q): q for q in [*found, *priors]}  # searches that met
            origin = max(unique.values(), key=explained)

        # 2. The angle per frame, over a grid spanning the fit's range, by dynamic programming.
        # The grid holds 0 (the scan's configuration) exactly.
        step = np.radians(STEP_DEG)
        grid = np.arange(np.floor(lo / step), np.ceil(hi / step) + 1) * step
        fit_score = np.full(F, np.nan)
        fitted = T_cam_parent @ joint.motion(seed) @ T_parent_child_scan
        fit_samples = np.zeros(F, np.int64)
        own_score = np.full(F, np.nan)  # the child's own track's
        own = fitted if T_cam_child is None else np.asarray(T_cam_child, np.float64)

        def grid_scores(angles: F64, first: bool) -> tuple[F64, npt.NDArray[np.int64]]:
            """``(F, len(angles))`` scores and samples of the posed frames at ``angles``; the
            first pass also scores the fit's and the child's own poses."""
            S = np.full((F, len(angles)), np.nan)
            n = np.zeros((F, len(angles)), np.int64)

            def scored(
                item: tuple[int, npt.NDArray[np.uint8]],
            ) -> tuple[int, F64, npt.NDArray[np.int64], tuple[F64, npt.NDArray[np.int64]] | None]:
                f, bgr = item
                usable = view(f, bgr)
                s, k = scores(f, bgr, usable, origin, angles)
                if not first:
                    return f, s, k, None
                poses = np.stack([fitted[f], own[f]])
                return f, s, k, pose_scores(bgr, usable, poses, tex, K, min_samples)

            posed_frames = ((f, bgr) for f, bgr in islice(enumerate(frames()), F) if ok[f])
            for f, s, k, fit in ordered_map(pool, scored, posed_frames):
                S[f], n[f] = s, k
                if fit is not None:
                    fit_score[f], own_score[f], fit_samples[f] = fit[0][0], fit[0][1], fit[1][0]
            return S, n

        S, n = grid_scores(grid, True)
        if not np.isfinite(S).any():
            return None
        path = _best_path(_pinned(S, grid, rest, rest_angle), STEP_DEG)
        rows = np.arange(F)
        # A path that reaches the grid's edge may go on past it: the flow's joint had seen 27
        # deg of one small faucet's 57 deg turn. The grid grows on that side and the path is
        # found again.
        grow = np.arange(1, round(GROW_DEG / STEP_DEG) + 1) * step
        for _ in range(GROW_TIMES):
            edge = np.isfinite(S[rows, path])
            below = grid[0] - grow[::-1] if (edge & (path == 0)).any() else grid[:0]
            above = grid[-1] + grow if (edge & (path == len(grid) - 1)).any() else grid[:0]
            if not len(below) and not len(above):
                break
            S_new, n_new = grid_scores(np.r_[below, above], False)
            grid = np.r_[below, grid, above]
            S = np.c_[S_new[:, : len(below)], S, S_new[:, len(below) :]]
            n = np.c_[n_new[:, : len(below)], n, n_new[:, len(below) :]]
            path = _best_path(_pinned(S, grid, rest, rest_angle), STEP_DEG)
        # The grid grows on the path of the unweighted scores: weighed down under the hand,
        # the turn stops short of the grid's edge (one small faucet's at 43.5 of 57 deg). On
        # the grid, frames that show little of the child then follow their neighbours more:
        # the few samples beside a hand holding the handle at the end of its turn matched an
        # angle 13 deg back best for 30 frames. The full-size faucets' handles went 6.2 -> 2.7
        # and 3.9 -> 3.2 deg p95 (that one 13.2 -> 12.6: not enough there).
        path = _best_path(
            _pinned(S * _seen_weights(S, n)[:, None], grid, rest, rest_angle), STEP_DEG
        )
        values = grid[path] + _subgrid(S, path) * np.radians(STEP_DEG)
        score, samples = S[rows, path], n[rows, path]
        finite = np.isfinite(score)
        if finite.any() and not finite.all():  # frames without a verdict: between their neighbours
            known = np.flatnonzero(finite)
            values = np.interp(rows, known, values[known])
        # The path jitters by a grid step or two under the hand (+-3 deg on the faucet); a
        # hand turns a handle smoothly: the faucet handle's p95 went from 3.1 to 2.1 deg.
        values = quadratic_filter(values, SMOOTH_FRAMES)
        ref = float(np.median(score[finite])) if finite.any() else np.nan
        # The images' angles must fit the frames better than the flow's, or the flow's stay.
        baseline = float(np.nanmedian(fit_score)) if np.isfinite(fit_score).any() else 0.0
        if not ref > baseline:
            # The flow's joint then, if it explains the frames better than the child's own
            # track, which runs off in depth under the hand (the full-size faucet's handle: 8
            # cm off and 128 deg p95 on its own track, 18.9 deg p95 on the flow's joint).
            own_ref = float(np.nanmedian(own_score)) if np.isfinite(own_score).any() else 0.0
            if T_cam_child is None or not baseline > own_ref:
                return None
            finite = np.isfinite(fit_score)
            seen = finite & (np.nan_to_num(fit_score, nan=-np.inf) >= DRIFT_SHARE * baseline)
            return JointTrack(joint, fit_score, fit_samples, seen)
        seen = finite & (np.nan_to_num(score, nan=-np.inf) >= DRIFT_SHARE * ref)
        refined = replace(joint, origin=origin, values=values, values_source="texture")
        if abs(values.min()) > abs(values.max()):
            refined = replace(refined, axis=-refined.axis, values=-values)
        return JointTrack(refined, score, samples, seen)
