"""Hands: MediaPipe 2D keypoints, lifted to 3D with the tracked parts' depth, and grasp events.

MediaPipe Hands (the model ships inside the wheel, so it runs offline) gives 21
keypoints per hand. A hand is put in 3D by the depth of the part surface under
its fingertips (the posed part mesh, ray-cast at the fingertip pixel) when a
part is that close in the image, else by PnP of MediaPipe's metric hand
landmarks; the other keypoints keep MediaPipe's relative depths. The grasped
part per hand is the paper's rule: the smallest aggregate distance from the
index and thumb tips (keypoints 8 and 4) to the part centroids over the demo.
Grasp and release are the grasped part's motion onset and stop (of its joint
value's course, for a part on a joint). Without any hand detection the moving
part is taken as grasped and its motion gives the frames; the result says which.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage

from ..geometry import min_jerk

F64 = npt.NDArray[np.float64]

THUMB_TIP = 4
INDEX_TIP = 8
TIPS = (THUMB_TIP, INDEX_TIP)
STILL_WINDOW = 9  # frames of the median filter that tells jitter from motion
ONSET_PRE = 20  # frames before the 10% crossing a motion onset is looked for in
COURSE_REST = 0.05  # share of the frames at each end of a joint's course taken as at rest


@dataclass(frozen=True)
class HandDetection:
    """One hand in one frame.

    Attributes:
        hand: ``"left"`` or ``"right"`` (the person's, for an unmirrored camera).
        score: Handedness score in [0, 1].
        xy: ``(21, 2)`` keypoints in pixels.
        metric: ``(21, 3)`` MediaPipe world landmarks, metres, hand-centred.
    """

    hand: str
    score: float
    xy: F64
    metric: F64


class HandDetector:
    """MediaPipe Hands in video mode; call :meth:`detect` on frames in order, then :meth:`close`."""

    def __init__(self, max_hands: int = 2, max_width: int = 640) -> None:
        import mediapipe as mp

        self._hands = mp.solutions.hands.Hands(  # pyright: ignore[reportAttributeAccessIssue]
            static_image_mode=False,
            max_num_hands=max_hands,
            model_complexity=0,
            min_detection_confidence=0.5,
            min_tracking_confidence=0.5,
        )
        self.max_width = max_width

    def detect(self, bgr: npt.NDArray[np.uint8]) -> list[HandDetection]:
        """Hands in one ``(H, W, 3)`` BGR frame."""
        h, w = bgr.shape[:2]
        if w > self.max_width:
            bgr = cv2.resize(  # pyright: ignore[reportAssignmentType]
                bgr, (self.max_width, round(h * self.max_width / w)), interpolation=cv2.INTER_AREA
            )
        res = self._hands.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        out: list[HandDetection] = []
        if not res.multi_hand_landmarks:  # pyright: ignore[reportAttributeAccessIssue]
            return out
        worlds = res.multi_hand_world_landmarks or []  # pyright: ignore[reportAttributeAccessIssue]
        for k, lm in enumerate(res.multi_hand_landmarks):  # pyright: ignore[reportAttributeAccessIssue]
            cls = res.multi_handedness[k].classification[0]  # pyright: ignore[reportAttributeAccessIssue]
            # The label is taken as the person's hand for an unmirrored camera (what this
            # MediaPipe build reports on rear-camera video); two hands in one frame are
            # ordered by image position instead (see :func:`assign_hands`).
            hand = "right" if cls.label == "Right" else "left"
            xy = np.array([[p.x * w, p.y * h] for p in lm.landmark], dtype=np.float64)
            metric = (
                np.array([[p.x, p.y, p.z] for p in worlds[k].landmark], dtype=np.float64)
                if k < len(worlds)
                else np.full((21, 3), np.nan)
            )
            out.append(HandDetection(hand, float(cls.score), xy, metric))
        return out

    def close(self) -> None:
        self._hands.close()


def assign_hands(
    detections: list[list[HandDetection]], hand_names: list[str], every: int, frames: int
) -> tuple[F64, F64, F64]:
    """Per-frame keypoint arrays for the named hands.

    ``detections[k]`` belongs to frame ``k * every``; frames in between get linear
    interpolation where both neighbours saw the hand. With one hand name, the best-scoring
    detection of a frame fills it whatever its label.

    Returns:
        ``keypoints_2d (F, H, 21, 2)``, ``metric (F, H, 21, 3)`` and ``score (F, H)``, NaN/0 where unseen.
    """
    n = len(detections)
    F = frames
    H = len(hand_names)
    kp = np.full((F, H, 21, 2), np.nan)
    met = np.full((F, H, 21, 3), np.nan)
    score = np.zeros((F, H))
    last: dict[int, F64] = {}
    for k, dets in enumerate(detections):
        f = k * every
        if f >= F:
            break
        if H == 1:
            pairs = [(0, d) for d in sorted(dets, key=lambda d: -d.score)[:1]]
        elif len(dets) >= 2:
            # Two hands: the one further left in the image is the left hand (a camera that
            # looks the way the person does), which is steadier than per-hand labels.
            two = sorted(sorted(dets, key=lambda d: -d.score)[:2], key=lambda d: d.xy[0, 0])
            pairs = [(hand_names.index("left"), two[0]), (hand_names.index("right"), two[1])]
        elif len(dets) == 1:
            d = dets[0]
            if last:
                h = min(last, key=lambda j: float(np.linalg.norm(last[j] - d.xy[0])))
            else:
                h = hand_names.index(d.hand) if d.hand in hand_names else 0
            pairs = [(h, d)]
        else:
            pairs = []
        for h, d in pairs:
            kp[f, h], met[f, h], score[f, h] = d.xy, d.metric, d.score
            last[h] = d.xy[0]
    if every > 1:
        for k in range(n - 1):
            a, b = k * every, (k + 1) * every
            if b >= F:
                break
            for h in range(H):
                if score[a, h] > 0 and score[b, h] > 0:
                    for j in range(1, every):
                        s = j / every
                        kp[a + j, h] = (1 - s) * kp[a, h] + s * kp[b, h]
                        met[a + j, h] = (1 - s) * met[a, h] + s * met[b, h]
                        score[a + j, h] = min(score[a, h], score[b, h])
    return kp, met, score


def _metric_points(xy: F64, metric: F64, K: F64) -> F64 | None:
    """Camera-frame ``(21, 3)`` keypoints by PnP of MediaPipe's metric landmarks, or None.

    The points are at MediaPipe's idea of the hand's size, so their depth is right only up
    to the ratio of the real hand's size to it.

    Args:
        xy: ``(21, 2)`` keypoints in pixels.
        metric: ``(21, 3)`` MediaPipe world landmarks, metres, hand-centred.
        K: ``(3, 3)`` intrinsics.
    """
    if not np.all(np.isfinite(metric)) or not np.all(np.isfinite(xy)):
        return None
    try:
        ok, rvec, tvec = cv2.solvePnP(metric, xy, K, None, flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error:
        return None
    if not ok or float(tvec[2, 0]) <= 0:
        return None
    R = cv2.Rodrigues(rvec)[0]
    return metric @ R.T + tvec.reshape(3)


def lift_hands(
    keypoints_2d: F64,
    metric: F64,
    K: F64,
    surface_depth: F64,
) -> F64:
    """Camera-frame 3D keypoints ``(F, H, 21, 3)``.

    Args:
        keypoints_2d: ``(F, H, 21, 2)`` pixels (NaN where unseen).
        metric: ``(F, H, 21, 3)`` MediaPipe metric landmarks.
        K: ``(3, 3)`` intrinsics.
        surface_depth: ``(F, H)`` depth of the part surface under the fingertips (NaN when no
            part is under them), from the tracked parts.
    """
    F, H = keypoints_2d.shape[:2]
    out = np.full((F, H, 21, 3), np.nan)
    Kinv = np.linalg.inv(K)
    for f in range(F):
        for h in range(H):
            xy = keypoints_2d[f, h]
            if not np.all(np.isfinite(xy)):
                continue
            rays = np.c_[xy, np.ones(21)] @ Kinv.T  # z = 1
            pnp = _metric_points(xy, metric[f, h], K)
            z_tip = surface_depth[f, h]
            if np.isfinite(z_tip):
                rel = (
                    metric[f, h, :, 2] - metric[f, h, list(TIPS), 2].mean()
                    if np.all(np.isfinite(metric[f, h]))
                    else 0.0
                )
                out[f, h] = rays * (z_tip + rel)[:, None] if np.ndim(rel) else rays * z_tip
            elif pnp is not None:
                out[f, h] = rays * pnp[:, 2:3]
    return out


@dataclass(frozen=True)
class GraspEvent:
    """One hand's interaction with one part.

    Attributes:
        hand: ``"left"`` or ``"right"``.
        part: Part index.
        grasp_frame: First frame of the grasp.
        release_frame: Frame of the release.
        source: ``"hands"`` (MediaPipe fingertips chose the part) or ``"motion"`` (fallback).
    """

    hand: str
    part: int
    grasp_frame: int
    release_frame: int
    source: str


def motion_profile(T_world_part: F64, size: float) -> F64:
    """``(F,)`` how far each frame's pose is from the first: centroid shift + rotation x half size, metres."""
    T0 = T_world_part[0]
    rel = np.linalg.inv(T0)[None] @ T_world_part
    cos = np.clip((np.trace(rel[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)
    return np.linalg.norm(T_world_part[:, :3, 3] - T0[:3, 3], axis=1) + np.arccos(cos) * size / 2


def onset_and_stop(T_world_part: F64, size: float) -> tuple[int, int] | None:
    """Frames where the part starts moving and where it comes to rest, or None when it never moves.

    It moves at all when its excursion, median-filtered over :data:`STILL_WINDOW` frames
    (tracking jitter on a still part flickers from frame to frame, motion persists), exceeds
    the larger of 1.5 cm and 8% of its size. The onset is :func:`motion_onset` of the
    excursion from the first pose; the stop is the same from the final pose, backwards.
    """
    start = motion_profile(T_world_part, size)
    window = min(STILL_WINDOW, len(start) // 2 * 2 + 1)
    span = float(ndimage.median_filter(start, size=window, mode="nearest").max())
    if span < max(0.015, 0.08 * size):
        return None
    end = motion_profile(T_world_part[::-1], size)
    return motion_onset(start), len(end) - 1 - motion_onset(end)


def motion_onset(d: F64) -> int:
    """The frame a motion from rest starts, from a minimum-jerk fit of its rise.

    A hand moves an object from rest as a near minimum-jerk reach (Flash and Hogan, 1985):
    its distance grows as the cube of the time at first, so a threshold on it fires late.
    A threshold walked back to where the distance stopped shrinking by a step a frame was 2
    to 11 frames late on the examples: a frame or two of plateau in a track under the hand
    ended the walk. So ``base + M min_jerk((f - f0) / D)`` is fitted by least squares to the
    frames from ONSET_PRE frames before the 10% crossing up to the half-way crossing
    (``base`` the median there before the rise, ``M`` the rest of the excursion), over a
    grid of onsets ``f0`` (a quarter frame apart) and durations ``D``.

    Args:
        d: ``(F,)`` :func:`motion_profile`, metres; it moves.
    """
    top = float(d.max())
    a10 = int(np.argmax(d > 0.1 * top))
    lo = max(0, a10 - ONSET_PRE)
    base = float(np.median(d[lo : max(lo + 1, a10 - 3)]))
    rise = top - base
    if rise <= 0:
        return a10
    up = max(a10, int(np.argmax(d > base + 0.5 * rise)))
    f = np.arange(lo, up + 1, dtype=np.float64)
    f0 = np.arange(lo, up, 0.25)[:, None, None]
    if len(f0) == 0:
        return a10
    # A minimum-jerk rise is half-way at half its duration: D spans a factor of 2 either
    # side of twice the time from f0 to the half-way crossing.
    D = np.maximum(2.0, 2.0 * (up - f0) * np.geomspace(0.5, 2.0, 25)[None, :, None])
    r = d[lo : up + 1] - (base + rise * min_jerk((f - f0) / D))
    cost = np.einsum("abf,abf->ab", r, r)
    i, _ = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return round(float(f0[i, 0, 0]))


def course_onset_and_stop(values: F64) -> tuple[int, int] | None:
    """Frames where a joint's motion starts and stops, from a minimum-jerk fit of its course.

    A joint's value is one number a hand takes from one rest to another, so its whole
    course fits ``lo + (hi - lo) min_jerk((f - f0) / D)``, ``lo`` and ``hi`` the medians of
    the first and last COURSE_REST of the frames, over a grid of onsets ``f0`` and durations
    ``D`` (a frame and 5% apart, then a quarter frame apart around the best), by least
    absolute deviations: the texture's angle path lags the first degrees of a turn under the
    arriving hand and can reach the end angle early, spells a squared fit bends towards.
    Fitted on the rise alone (:func:`motion_onset` of the motion profile), three full-size
    faucets' grasps came out 4, 11 and 7 frames late; on the course, 4, 1 and 3.

    Args:
        values: ``(F,)`` the joint's value per frame (rad or m).

    Returns:
        ``(onset, stop)``, or None when the course does not go from one rest to another (its
        ends differ by less than half its span: a drawer opened and shut again).
    """
    q = np.asarray(values, np.float64)
    F = len(q)
    k = max(3, round(COURSE_REST * F))
    if 2 * k > F:
        return None
    lo, hi = float(np.median(q[:k])), float(np.median(q[-k:]))
    if not abs(hi - lo) >= 0.5 * float(np.ptp(q)) > 0:
        return None
    f = np.arange(F, dtype=np.float64)

    def fit(
        durations: npt.ArrayLike, onsets: Callable[[float], npt.ArrayLike]
    ) -> tuple[float, float]:
        best = (np.inf, 0.0, 0.0)
        for D in np.asarray(durations, np.float64):
            f0 = np.asarray(onsets(float(D)), np.float64)
            cost = np.abs(q - lo - (hi - lo) * min_jerk((f - f0[:, None]) / D)).sum(axis=1)
            i = int(np.argmin(cost))
            if cost[i] < best[0]:
                best = (float(cost[i]), float(f0[i]), float(D))
        return best[1], best[2]

    ratio = 1.05
    f0, D = fit(np.geomspace(2.0, F, int(np.log(F / 2.0) / np.log(ratio)) + 2),
                lambda D: np.arange(-D / 2, F - D / 2, 1.0))  # fmt: skip
    f0, D = fit(np.arange(D / ratio, D * ratio, 0.25), lambda _: np.arange(f0 - 2, f0 + 2, 0.25))
    onset = int(np.clip(round(f0), 0, F - 1))
    return onset, int(np.clip(round(f0 + D), onset, F - 1))


def nearest_part(tips_world: F64, centroids_world: F64) -> tuple[int, F64] | None:
    """The paper's rule: the part with the smallest mean fingertip-centroid distance over the demo.

    Args:
        tips_world: ``(F, 2, 3)`` thumb and index tips of one hand (NaN where unseen).
        centroids_world: ``(F, P, 3)`` part centroids.

    Returns:
        ``(part index, (P,) mean distances)``, or None when the hand is never seen.
    """
    d = np.linalg.norm(tips_world[:, :, None, :] - centroids_world[:, None, :, :], axis=-1).mean(
        axis=1
    )  # (F, P)
    seen = np.all(np.isfinite(d), axis=1)
    if not seen.any():
        return None
    agg = d[seen].mean(axis=0)
    return int(np.argmin(agg)), agg


def surface_depth(
    tip_xy: F64,
    T_cam_part: F64,
    meshes: list[tuple[F64, npt.NDArray[np.int64]] | None],
    K: F64,
    radius_px: float = 12.0,
) -> F64:
    """Depth (camera z, metres) of the nearest part surface around each fingertip pixel.

    Rays through the pixel and a ring of ``radius_px`` around it are cast against every
    part mesh at its tracked pose (open3d's ray caster); the front-most hit wins.

    Args:
        tip_xy: ``(N, 2)`` pixels (NaN rows are skipped), with ``N = F * H`` frame-major.
        T_cam_part: ``(F, P, 4, 4)`` part poses; row ``n`` uses frame ``n // H``.
        meshes: Per part ``(vertices (V, 3), faces (T, 3))`` in the part frame, or None.
        K: ``(3, 3)`` intrinsics.

    Returns:
        ``(N,)`` depths, NaN where no part lies under the fingertip.
    """
    import open3d as o3d

    N = len(tip_xy)
    F, _P = T_cam_part.shape[:2]
    H = max(1, N // max(F, 1))
    out = np.full(N, np.inf)
    ok = np.all(np.isfinite(tip_xy), axis=1)
    if not ok.any():
        return np.full(N, np.nan)
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    offsets = np.concatenate([[[0.0, 0.0]], radius_px * np.c_[np.cos(ang), np.sin(ang)]])
    rows = np.flatnonzero(ok)
    px = tip_xy[rows][:, None, :] + offsets[None]  # (n, 9, 2)
    d_cam = np.concatenate([px, np.ones((*px.shape[:2], 1))], axis=2) @ np.linalg.inv(K).T  # z = 1
    frames = rows // H
    for p, mesh in enumerate(meshes):
        if mesh is None:
            continue
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(mesh[0].astype(np.float32)),  # pyright: ignore[reportCallIssue]
            o3d.core.Tensor(mesh[1].astype(np.uint32)),  # pyright: ignore[reportCallIssue]
        )
        T_part_cam = np.linalg.inv(T_cam_part[frames, p])  # (n, 4, 4)
        o = np.broadcast_to(T_part_cam[:, None, :3, 3], d_cam.shape)
        d = np.einsum("nij,nkj->nki", T_part_cam[:, :3, :3], d_cam)
        rays = np.concatenate([o, d], axis=2).reshape(-1, 6).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(len(rows), -1)  # pyright: ignore[reportCallIssue]
        out[rows] = np.minimum(out[rows], t.min(axis=1))
    return np.where(np.isfinite(out), out, np.nan)
