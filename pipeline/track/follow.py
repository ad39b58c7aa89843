"""Frame-to-frame tracking of every part with a static camera.

Each part carries 2D points with fixed 3D anchors on its model (part frame).
Every frame the points move by pyramidal Lucas-Kanade flow (forward-backward
checked) and the pose is re-solved by PnP with the constant-velocity
prediction as prior, so points the hand covers or drags along fall out as
outliers. Every few frames, and whenever a part is lost or thin on points,
SIFT features are re-matched to the scan's 3D points (:mod:`.initialise`):
that re-anchors the track (no drift) and re-detects lost parts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from ._assets import SceneModel
from .initialise import Features, Matcher, PoseFit, detect_features, initialise_parts, solve_pose

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

LK_WINDOW = (21, 21)
LK_LEVELS = 3
FB_MAX_PX = 1.0
TABLE = -1


@dataclass(frozen=True)
class Observation:
    """What the tracker measured for one part in one frame.

    Attributes:
        T_cam_part: ``(4, 4)`` measured pose, or None when the part was not found.
        inliers: PnP inliers.
        candidates: Correspondences PnP started from.
        error_px: Mean inlier reprojection error (inf without a pose).
        source: ``"flow"`` (tracked points), ``"features"`` (SIFT re-match) or ``"none"``.
    """

    T_cam_part: F64 | None
    inliers: int
    candidates: int
    error_px: float
    source: str


@dataclass
class _Track:
    """Mutable per-part state between frames."""

    T: F64 | None = None
    T_prev: F64 | None = None
    points: F32 = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    xy: F32 = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    anchored: int = 0
    lost: int = 0


@dataclass(frozen=True)
class TrackerSettings:
    """Knobs of :class:`Tracker`.

    Attributes:
        reanchor_every: Frames between SIFT re-matches while every part is tracked.
        redetect_every: Frames between SIFT attempts while some part is lost.
        min_points: Re-anchor a part when fewer flow points than this survive.
        sift_features: Cap on SIFT features per frame.
    """

    reanchor_every: int = 10
    redetect_every: int = 2
    min_points: int = 40
    sift_features: int = 2000


class Tracker:
    """Tracks every part of a scene through the frames of one static-camera video."""

    def __init__(self, scene: SceneModel, K: F64, settings: TrackerSettings | None = None) -> None:
        self.scene = scene
        self.K = K
        self.settings = settings or TrackerSettings()
        self.matcher = Matcher(scene)
        self.sift = cv2.SIFT_create(nfeatures=self.settings.sift_features)
        self.tracks = {p.index: _Track() for p in scene.parts}
        self.table: list[PoseFit] = []
        self._prev_gray: npt.NDArray[np.uint8] | None = None
        self._since_anchor = 0
        self._since_detect = 0
        self.frame = -1

    # The steps of one frame.
    def _predict(self, t: _Track) -> F64 | None:
        if t.T is None:
            return None
        if t.T_prev is None or t.lost:
            return t.T
        # Constant velocity in the camera frame, damped to half a step to stay safe.
        step = t.T @ np.linalg.inv(t.T_prev)
        rv = cv2.Rodrigues(step[:3, :3])[0] * 0.5
        half = np.eye(4)
        half[:3, :3] = cv2.Rodrigues(rv)[0]
        half[:3, 3] = step[:3, 3] * 0.5
        return half @ t.T

    def _flow(self, gray: npt.NDArray[np.uint8]) -> dict[int, Observation]:
        out: dict[int, Observation] = {}
        live = [i for i, t in self.tracks.items() if t.T is not None and len(t.xy) > 0]
        if self._prev_gray is None or not live:
            return out
        xy0 = np.concatenate([self.tracks[i].xy for i in live]).reshape(-1, 1, 2)
        kw = {"winSize": LK_WINDOW, "maxLevel": LK_LEVELS}
        xy1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev_gray, gray, xy0, None, **kw)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self._prev_gray, xy1, None, **kw)
        good = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1)
        good &= np.linalg.norm((back - xy0).reshape(-1, 2), axis=1) < FB_MAX_PX
        xy1 = xy1.reshape(-1, 2)
        start = 0
        for i in live:
            t = self.tracks[i]
            n = len(t.xy)
            g = good[start : start + n]
            pts, xy = t.points[g], xy1[start : start + n][g]
            start += n
            fit = solve_pose(pts, xy, self.K, guess=self._predict(t), iterations=100)
            if fit is None:
                t.points, t.xy = pts, xy
                out[i] = Observation(None, 0, len(pts), float("inf"), "none")
                continue
            t.points, t.xy = fit.points, fit.xy
            out[i] = Observation(fit.T_cam_part, fit.inliers, len(pts), fit.error_px, "flow")
        return out

    def _anchor(
        self, gray: npt.NDArray[np.uint8], obs: dict[int, Observation], parts: list[int]
    ) -> None:
        feats: Features = detect_features(gray, self.sift)
        guesses = {i: o.T_cam_part for i, o in obs.items() if o.T_cam_part is not None}
        for i in parts:
            if i not in guesses and self.tracks[i].T is not None and self.tracks[i].lost < 3:
                pred = self._predict(self.tracks[i])
                if pred is not None:
                    guesses[i] = pred
        fits = initialise_parts(feats, self.matcher, self.K, [*parts, TABLE], guesses)
        if TABLE in fits:
            self.table.append(fits[TABLE])
        for i in parts:
            fit = fits.get(i)
            if fit is None:
                continue
            t = self.tracks[i]
            prev = obs.get(i)
            if prev is not None and prev.T_cam_part is not None and len(t.points):
                # Joint refinement over the re-matched and the flow points.
                pts = np.concatenate([fit.points, t.points])
                xy = np.concatenate([fit.xy, t.xy])
                joint = solve_pose(pts, xy, self.K, guess=fit.T_cam_part, iterations=100)
                fit = joint if joint is not None and joint.inliers >= fit.inliers else fit
            t.points, t.xy = _dedupe(fit.points, fit.xy)
            t.anchored = len(t.points)
            obs[i] = Observation(
                fit.T_cam_part, fit.inliers, fit.candidates, fit.error_px, "features"
            )

    def step(self, gray: npt.NDArray[np.uint8]) -> dict[int, Observation]:
        """Track one frame (``(H, W)`` uint8 grey); returns an observation for every part index."""
        self.frame += 1
        obs = self._flow(gray)
        s = self.settings
        lost = [
            i for i, t in self.tracks.items() if obs.get(i) is None or obs[i].T_cam_part is None
        ]
        thin = [i for i, o in obs.items() if o.T_cam_part is not None and o.inliers < s.min_points]
        self._since_anchor += 1
        self._since_detect += 1
        want: list[int] = []
        if self.frame == 0 or self._since_anchor >= s.reanchor_every:
            want = list(self.tracks)
        elif thin or (lost and self._since_detect >= s.redetect_every):
            want = sorted(set(lost) | set(thin))
        if want:
            self._anchor(gray, obs, want)
            self._since_detect = 0
            if len(want) == len(self.tracks):
                self._since_anchor = 0
        for i, t in self.tracks.items():
            o = obs.get(i)
            if o is not None and o.T_cam_part is not None:
                t.T_prev, t.T, t.lost = t.T, o.T_cam_part, 0
            else:
                t.lost += 1
                if t.lost > 1:
                    t.T_prev = None
                if t.lost > 2:  # its flow points are stale now; re-detection starts afresh.
                    t.points, t.xy = t.points[:0], t.xy[:0]
                obs[i] = Observation(
                    None, 0, 0 if o is None else o.candidates, float("inf"), "none"
                )
        self._prev_gray = gray
        return obs


def _dedupe(points: F32, xy: F32, min_px: float = 1.5) -> tuple[F32, F32]:
    """Drop points closer than ``min_px`` to an earlier one (re-matched duplicates of flow points)."""
    if len(xy) < 2:
        return points, xy
    cells = np.floor(xy / min_px).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    keep = np.sort(first)
    return points[keep], xy[keep]
