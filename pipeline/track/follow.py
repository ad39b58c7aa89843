"""Frame-to-frame tracking of every part with a static camera.

Each part carries 2D points with fixed 3D anchors on its model (part frame).
Every frame the points move by pyramidal Lucas-Kanade flow (forward-backward
checked) and the pose is re-solved by PnP with the constant-velocity
prediction as prior, so points the hand covers or drags along fall out as
outliers. Every few frames, and whenever a part is lost or thin on points,
SIFT features are re-matched to the scan's 3D points (:mod:`.initialise`):
that re-anchors the track (no drift) and re-detects lost parts. When the
table is known, a pose that sinks a part into it is physically impossible: the
part is re-matched around that pose lifted onto the table (it is most often
being set down), and counts as lost when that fails, so a drifting track ends
instead of going on under the table.

A part that the scan's features barely find (a small handle seen at a slant)
is found again from its own video: while it is tracked well, SIFT features
inside its outline are kept every few frames with their 3D points on its mesh
(the same camera and light, so they match where the scan's do not). A child
never found starts where its parent holds it in the scan.

A part found again after a loss is tracked back from there (:func:`track_back`)
through the frames it was lost in, while enough of its points hold: a part the
hand covers is most often partly in view through much of the loss.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from ._assets import SceneModel
from ._model import PartSurface
from .initialise import (
    DUPLICATE_M,
    Features,
    Matcher,
    PoseFit,
    detect_features,
    initialise_parts,
    reprojection_errors,
    solve_pose,
)
from .rest import depth_under_table

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

LK_WINDOW = (21, 21)
LK_LEVELS = 3
FB_MAX_PX = 1.0
ROI_PX = 240
SEARCH_UPSCALE_MAX = 1.5  # a full-frame search for a lost part small in the image, upscaled
FLOW_KEEP_PX = 1.5
JUMP_DEG = 8.0
JUMP_FRAC = 0.15
JUMP_MIN_INLIERS = 20
SKIP_SKIN = True
SKIN_LO = np.array([0, 140, 90], np.uint8)  # YCrCb
SKIN_HI = np.array([255, 175, 125], np.uint8)
SKIN_LIKE_SHARE = 0.5  # a part this much skin-coloured at its first pose gets no colour test
SIFT_CONTRAST = 0.02
NEVER_FOUND_MAX_EVERY = 32  # frames between full-frame searches for a part never found yet
LOST_MAX_BACKOFF = 8  # a lost part's searches back off to every this many redetect_every
BELOW_TABLE_M = 0.03  # a pose sinking a part deeper (or 25% of its size) into the table is false
SEAT_PX = 2.5  # median error of a child's first matches under its scan seat that takes the seat
KEY_EVERY = 10  # frames between captures of a well-tracked part's own-video features
KEY_MAX = 600  # own-video features kept per part (the newest)
KEY_MIN = 20  # inliers of a pose whose features are kept; features needed to find a part by them
KEY_RATIO = 0.8
BACK_ERROR_GROWTH = 1.5  # a backward track ends where its error grows past this times its median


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
    found: bool = False
    searched: int = -(10**9)
    seeded: bool = False
    key_points: F32 = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    key_desc: F32 = field(default_factory=lambda: np.zeros((0, 128), np.float32))
    key_last: int = -(10**9)
    T_rel_parent: F64 | None = None
    skin_like: bool | None = None


@dataclass(frozen=True)
class TrackerSettings:
    """Knobs of :class:`Tracker`.

    Attributes:
        reanchor_every: Frames between SIFT re-matches while every part is tracked.
        redetect_every: Frames between SIFT attempts while some part is lost.
        min_points: Re-anchor a part when fewer flow points than this survive.
        sift_features: Cap on SIFT features per frame.
        max_points: Flow points per part, topped up with mesh-anchored corners at re-anchoring.
    """

    reanchor_every: int = 5
    redetect_every: int = 2
    min_points: int = 40
    sift_features: int = 2000
    max_points: int = 250


def load_surfaces(
    scene: SceneModel, parts: Sequence[int] | None = None
) -> dict[int, PartSurface | None]:
    """The meshes :class:`Tracker` casts flow points onto, per part index (None: no mesh)."""
    return {
        p.index: PartSurface.load(p.mesh_path)
        for p in scene.parts
        if parts is None or p.index in parts
    }


class Tracker:
    """Tracks every part of a scene through the frames of one static-camera video."""

    def __init__(
        self,
        scene: SceneModel,
        K: F64,
        settings: TrackerSettings | None = None,
        T_cam_world: F64 | None = None,
        parts: list[int] | None = None,
        surfaces: Mapping[int, PartSurface | None] | None = None,
    ) -> None:
        """Set up matchers and per-part state.

        Args:
            scene: The parts to track.
            K: ``(3, 3)`` demo camera intrinsics.
            settings: Tracker knobs.
            T_cam_world: ``(4, 4)`` the table (world) frame in the camera, when known: poses
                below the table are then re-matched or rejected.
            parts: Indices of the parts to track (default: all of them).
            surfaces: The parts' meshes from :func:`load_surfaces`, when already loaded
                (default: loaded here).
        """
        chosen = [p for p in scene.parts if parts is None or p.index in parts]
        self.scene = scene
        self.K = K
        self.T_world_cam = None if T_cam_world is None else np.linalg.inv(T_cam_world)
        self.settings = settings or TrackerSettings()
        self.matcher = Matcher(scene, [p.index for p in chosen], table=False)
        self.part_matchers = {p.index: Matcher(scene, [p.index], table=False) for p in chosen}
        self.sift = cv2.SIFT.create(
            nfeatures=self.settings.sift_features, contrastThreshold=SIFT_CONTRAST
        )
        self.sift_search = cv2.SIFT.create(
            nfeatures=int(self.settings.sift_features * SEARCH_UPSCALE_MAX**2),
            contrastThreshold=SIFT_CONTRAST,
        )
        self.sift_roi = cv2.SIFT.create(nfeatures=800, contrastThreshold=SIFT_CONTRAST)
        self.tracks = {p.index: _Track() for p in chosen}
        self._T_parent_child = {
            p.index: np.linalg.inv(scene.parts[p.parent].T_world_part_scan) @ p.T_world_part_scan
            for p in chosen
            if p.parent is not None
        }
        loaded = load_surfaces(scene, [p.index for p in chosen]) if surfaces is None else surfaces
        self.surfaces = {p.index: loaded.get(p.index) for p in chosen}
        self._hull = {
            p.index: (
                s.vertices[:: max(1, len(s.vertices) // 500)]
                if (s := self.surfaces[p.index]) is not None
                else p.points.astype(np.float64)
            )
            for p in chosen
        }
        self._gray: npt.NDArray[np.uint8] | None = None
        self._bgr: npt.NDArray[np.uint8] | None = None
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
        lk = cv2.calcOpticalFlowPyrLK
        xy1, st1, _ = lk(self._prev_gray, gray, xy0, None, **kw)  # pyright: ignore[reportCallIssue, reportArgumentType]
        back, st2, _ = lk(gray, self._prev_gray, xy1, None, **kw)  # pyright: ignore[reportCallIssue, reportArgumentType]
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
                t.points, t.xy = pts, np.asarray(xy, np.float32)
                out[i] = Observation(None, 0, len(pts), float("inf"), "none")
                continue
            t.points, t.xy = fit.points, fit.xy
            out[i] = Observation(fit.T_cam_part, fit.inliers, len(pts), fit.error_px, "flow")
        return out

    def _anchor_roi(self, gray: npt.NDArray[np.uint8], i: int, T: F64) -> PoseFit | None:
        """Re-match one part's SIFT features inside its predicted image region, upscaled if small."""
        part = self.scene.parts[i]
        if len(part.points) < 6:
            return None
        roi = self._roi(gray, part.points.astype(np.float64), T, 0.2, min_front=6)
        if roi is None:
            return None
        crop, origin, scale, side = roi
        feats = detect_features(crop, self.sift_roi)
        feats = Features(feats.xy / scale + origin, feats.descriptors)
        matcher = self.part_matchers[i]
        qi, ti = matcher.match(feats)
        if len(qi) < 6:
            return None
        # Guided: keep matches that land near where the prior pose puts their model point.
        cam = matcher.points[ti].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        ok = cam[:, 2] > 1e-3
        err = np.full(len(qi), np.inf)
        err[ok] = np.linalg.norm(
            (cam[ok] @ self.K.T)[:, :2] / cam[ok, 2:3] - feats.xy[qi[ok]], axis=1
        )
        keep = err < max(20.0, 0.25 * side)
        return solve_pose(
            matcher.points[ti[keep]], feats.xy[qi[keep]], self.K, guess=T, iterations=200
        )

    def _anchor(
        self, gray: npt.NDArray[np.uint8], obs: dict[int, Observation], parts: list[int]
    ) -> None:
        missing: list[int] = []
        for i in parts:
            t = self.tracks[i]
            prev = obs.get(i)
            guess = prev.T_cam_part if prev is not None else None
            if guess is None and t.T is not None and t.lost < 5:
                guess = self._predict(t)
            fit = self._anchor_roi(gray, i, guess) if guess is not None else None
            if fit is None:
                if prev is None or prev.T_cam_part is None:
                    missing.append(i)
                elif t.seeded:
                    self._replenish(i, prev.T_cam_part)  # flow is all a seeded part has
                continue
            self._adopt(i, fit, obs)
        missing = [i for i in missing if self._search_due(i)]
        if missing:
            feats = self._search_features(gray, missing)
            for i in missing:
                self.tracks[i].searched = self.frame
            found = initialise_parts(feats, self.matcher, self.K, missing)
            # Parents first: a child's seat on its parent needs the parent's pose.
            for i in sorted(found, key=lambda k: self.scene.parts[k].parent is not None):
                self._adopt(i, self._prefer_seat(i, found[i], obs), obs)
        for i in missing:
            if i not in obs or obs[i].T_cam_part is None:
                fit = self._find_by_keys(gray, i, obs)
                if fit is not None:
                    self._adopt(i, fit, obs)
                else:
                    self._seed_from_parent(gray, i, obs)

    def _search_features(self, gray: npt.NDArray[np.uint8], parts: list[int]) -> Features:
        """The frame's SIFT features for a full-frame search for ``parts``.

        Upscaled, as an ROI is, when a part's last pose put it under ``ROI_PX`` across (at most
        ``SEARCH_UPSCALE_MAX``: SIFT's time grows with the square): a small toy set down turned
        by 60 deg gave 12 inliers at the frame's scale, the least a pose takes, and no search
        of the 50 frames to the video's end found it; at 1.5 times it gave 20, and was found
        again as the hand left it.
        """
        up = 1.0
        for i in parts:
            t = self.tracks[i]
            side = self._side_px(self._hull[i], t.T) if t.T is not None else None
            if side:
                up = max(up, min(SEARCH_UPSCALE_MAX, ROI_PX / side))
        if up == 1.0:
            return detect_features(gray, self.sift)
        big = np.asarray(
            cv2.resize(gray, None, fx=up, fy=up, interpolation=cv2.INTER_CUBIC), np.uint8
        )
        feats = detect_features(big, self.sift_search)
        return Features(feats.xy / np.float32(up), feats.descriptors)

    def _side_px(self, points: F64, T: F64) -> float | None:
        """The larger side in pixels of ``(M, 3)`` part points' image box at ``T``, or None
        when fewer than three are in front of the camera."""
        box = self._image_box(points, T, 3)
        return None if box is None else float(max(box[1] - box[0]))

    def _image_box(self, points: F64, T: F64, min_front: int) -> tuple[F64, F64] | None:
        """The ``(2,)`` pixel corners ``(lo, hi)`` of ``(M, 3)`` part points' image at ``T``,
        or None when fewer than ``min_front`` are in front of the camera."""
        p = points @ T[:3, :3].T + T[:3, 3]
        front = p[:, 2] > 1e-3
        if front.sum() < min_front:
            return None
        uv = (p[front] @ self.K.T)[:, :2] / p[front, 2:3]
        return uv.min(axis=0), uv.max(axis=0)

    def _roi(
        self, gray: npt.NDArray[np.uint8], points: F64, T: F64, grow: float, min_front: int = 3
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], float, float] | None:
        """The crop around ``(M, 3)`` part points at ``T`` (``grow`` times their size added),
        upscaled if small.

        Returns:
            The crop, its ``(x0, y0)`` origin, its scale and the points' size in pixels, or
            None when out of view.
        """
        box = self._image_box(points, T, min_front)
        if box is None:
            return None
        h, w = gray.shape
        lo, hi = box
        side = float(max(hi - lo))
        margin = grow * side + 12
        x0, y0 = np.maximum(lo - margin, 0).astype(int)
        x1, y1 = np.minimum(hi + margin, [w, h]).astype(int)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return None
        crop = gray[y0:y1, x0:x1]
        scale = float(np.clip(ROI_PX / max(x1 - x0, y1 - y0), 1.0, 3.0))
        if scale > 1.0:
            crop = np.asarray(
                cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC), np.uint8
            )
        return crop, np.array([x0, y0], np.float32), scale, side

    def _keep_keys(self, i: int, T: F64) -> None:
        """Add the SIFT features inside part ``i``'s outline at ``T`` to its own-video model."""
        t = self.tracks[i]
        surface = self.surfaces.get(i)
        gray = self._gray
        if surface is None or gray is None or self.frame - t.key_last < KEY_EVERY:
            return
        t.key_last = self.frame
        roi = self._roi(gray, self._hull[i], T, 0.0)
        if roi is None:
            return
        crop, origin, scale, _ = roi
        feats = detect_features(crop, self.sift_roi)
        if len(feats.xy) == 0:
            return
        xy = feats.xy.astype(np.float64) / scale + origin
        pts, ok = surface.backproject(T, self.K, xy)
        if not ok.any():
            return
        t.key_points = np.concatenate([t.key_points, pts[ok]])[-KEY_MAX:].astype(np.float32)
        t.key_desc = np.concatenate([t.key_desc, feats.descriptors[ok]])[-KEY_MAX:].astype(
            np.float32
        )

    def _find_by_keys(
        self, gray: npt.NDArray[np.uint8], i: int, obs: dict[int, Observation]
    ) -> PoseFit | None:
        """Find lost part ``i`` by its own-video features, near where its parent (or it) last was."""
        t = self.tracks[i]
        if len(t.key_points) < KEY_MIN or t.T is None:
            return None
        par = self.scene.parts[i].parent
        po = obs.get(par) if par is not None else None
        T = t.T
        if po is not None and po.T_cam_part is not None and t.T_rel_parent is not None:
            T = po.T_cam_part @ t.T_rel_parent
        roi = self._roi(gray, self._hull[i], T, 0.6)
        if roi is None:
            return None
        crop, origin, scale, _ = roi
        feats = detect_features(crop, self.sift_roi)
        if len(feats.xy) < 6:
            return None
        knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(feats.descriptors, t.key_desc, k=4)
        pairs = []
        for m in knn:
            if not m:
                continue
            # The same spot is kept from several frames: the ratio test's rival is the
            # nearest feature of another spot.
            p0 = t.key_points[m[0].trainIdx]
            rival = next(
                (o for o in m[1:] if np.sum((t.key_points[o.trainIdx] - p0) ** 2) > DUPLICATE_M**2),
                None,
            )
            if rival is None or m[0].distance < KEY_RATIO * rival.distance:
                pairs.append((m[0].queryIdx, m[0].trainIdx))
        if len(pairs) < 6:
            return None
        q, k = np.asarray(pairs, np.intp).T
        xy = feats.xy[q] / scale + origin
        return solve_pose(t.key_points[k], xy, self.K, guess=None, iterations=500)

    def _prefer_seat(self, i: int, fit: PoseFit, obs: dict[int, Observation]) -> PoseFit:
        """A child found for the first time: its scan seat on the parent, if that explains the fit.

        A few matches on a small part leave its pose loose (the faucet handle came out
        14 deg off from 13 inliers); when the pose the parent gives it in the scan puts
        those matches where they are seen, that pose is the likelier one.
        """
        t = self.tracks[i]
        par = self.scene.parts[i].parent
        if t.found or par is None:
            return fit
        po = obs.get(par)
        if po is None or po.T_cam_part is None:
            return fit
        seat = po.T_cam_part @ self._T_parent_child[i]
        err = reprojection_errors(seat, fit.points, fit.xy, self.K)
        if not np.median(err) < SEAT_PX:
            return fit
        return PoseFit(
            seat, fit.points, fit.xy, float(np.mean(np.minimum(err, 1e3))), fit.candidates
        )

    def _seed_from_parent(
        self, gray: npt.NDArray[np.uint8], i: int, obs: dict[int, Observation]
    ) -> None:
        """Start a child part that its own features cannot find where its parent holds it.

        A drawer front or a tap handle seen at a slant has too few matching features,
        but before the demo moves it, it sits on its parent as in the scan. Flow points
        anchored on its mesh at that pose carry it from there; a pose from them is a
        measurement, the seed is not. Tried once per part.
        """
        t = self.tracks[i]
        par = self.scene.parts[i].parent
        if t.found or t.seeded or par is None:
            return
        po = obs.get(par)
        if po is None or po.T_cam_part is None:
            return
        t.seeded = True
        T = po.T_cam_part @ self._T_parent_child[i]
        fit = self._anchor_roi(gray, i, T)
        if fit is not None:
            self._adopt(i, self._prefer_seat(i, fit, obs), obs)
            return
        t.points, t.xy = t.points[:0], t.xy[:0]
        self._replenish(i, T)
        if len(t.points) < self.settings.min_points // 2:
            t.points, t.xy = t.points[:0], t.xy[:0]
            return
        t.T, t.T_prev, t.lost = T, None, 0

    def _adopt(self, i: int, fit: PoseFit, obs: dict[int, Observation]) -> None:
        """Take a re-matched fit; flow points it agrees with (within ``FLOW_KEEP_PX``) stay.

        The re-matched pose leads: flow points that drifted or slid onto the hand are
        dropped here instead of pulling the pose with them.
        """
        t = self.tracks[i]
        prev = obs.get(i)
        if prev is not None and prev.T_cam_part is not None:
            jump = np.linalg.inv(prev.T_cam_part) @ fit.T_cam_part
            ang = np.degrees(np.arccos(np.clip((np.trace(jump[:3, :3]) - 1) / 2, -1, 1)))
            far = (
                ang > JUMP_DEG or np.linalg.norm(jump[:3, 3]) > JUMP_FRAC * self.scene.parts[i].size
            )
            if far and fit.inliers < max(JUMP_MIN_INLIERS, 0.5 * prev.inliers):
                return  # a re-match far from a well-tracked pose is more likely a false one
        if len(t.points):
            err = reprojection_errors(fit.T_cam_part, t.points, t.xy, self.K)
            keep = err < FLOW_KEEP_PX
            pts = np.concatenate([fit.points, t.points[keep]])
            xy = np.concatenate([fit.xy, t.xy[keep]])
            joint = solve_pose(pts, xy, self.K, guess=fit.T_cam_part, iterations=50)
            if joint is not None and joint.inliers >= fit.inliers:
                fit = joint
        t.points, t.xy = _dedupe(fit.points, fit.xy)
        self._replenish(i, fit.T_cam_part)
        t.anchored = len(t.points)
        obs[i] = Observation(fit.T_cam_part, fit.inliers, fit.candidates, fit.error_px, "features")

    def _replenish(self, i: int, T: F64) -> None:
        """Add corners inside the part's outline, anchored on its mesh, up to ``max_points``."""
        t = self.tracks[i]
        surface = self.surfaces.get(i)
        gray = self._gray
        room = self.settings.max_points - len(t.points)
        if surface is None or gray is None or room < 20:
            return
        mask = surface.outline_mask(T, self.K, (gray.shape[0], gray.shape[1]))
        if mask is None:
            return
        ys, xs = np.nonzero(mask)
        if len(xs) < 50:
            return
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        roi = mask[y0:y1, x0:x1]
        for x, y in np.round(t.xy).astype(int):
            cv2.circle(roi, (int(x - x0), int(y - y0)), 4, 0, -1)
        if self._bgr is not None and SKIP_SKIN:
            # Corners on skin would anchor the hand to the part: leave them out, unless the
            # part itself is skin-coloured (red, orange, wood), judged once at its first pose
            # before a hand is on it: the test would leave such a part without corners.
            ycc = cv2.cvtColor(self._bgr[y0:y1, x0:x1], cv2.COLOR_BGR2YCrCb)
            skin = cv2.inRange(ycc, SKIN_LO, SKIN_HI)
            if t.skin_like is None:
                t.skin_like = bool(np.mean(skin[roi > 0] > 0) > SKIN_LIKE_SHARE)
            if not t.skin_like:
                roi[cv2.dilate(skin, np.ones((7, 7), np.uint8)) > 0] = 0
        corners = cv2.goodFeaturesToTrack(gray[y0:y1, x0:x1], room, 0.01, 4, mask=roi, blockSize=5)
        if corners is None:
            return
        corners = corners + np.array([x0, y0], np.float32)
        xy = corners.reshape(-1, 2).astype(np.float64)
        pts, ok = surface.backproject(T, self.K, xy)
        t.points = np.concatenate([t.points, pts[ok]]).astype(np.float32)
        t.xy = np.concatenate([t.xy, xy[ok]]).astype(np.float32)

    def _search_due(self, i: int) -> bool:
        """Whether part ``i`` gets a full-frame search now.

        Searches back off over a loss, doubling every 10 frames: a part found before up to
        every ``LOST_MAX_BACKOFF * redetect_every`` frames (a carried mug hidden in the hand
        was searched for on every re-anchor, a fifth of the demo's frames, each a full-frame
        SIFT; the frames a late find misses are tracked back from it), one never found yet (a
        spurious part of the scan, or one out of view) up to every
        ``NEVER_FOUND_MAX_EVERY`` frames: its hopeless RANSAC over the whole frame's
        matches was most of the time of a scene with such parts.
        """
        t = self.tracks[i]
        most = LOST_MAX_BACKOFF * self.settings.redetect_every if t.found else NEVER_FOUND_MAX_EVERY
        return self.frame - t.searched >= self._back_off(t.lost, most)

    def _back_off(self, lost: int, max_every: int) -> int:
        """``redetect_every`` frames, doubling every 10 frames of a loss, at most ``max_every``."""
        return min(max_every, self.settings.redetect_every * 2 ** max(0, lost // 10))

    def _redetect_interval(self, lost: list[int]) -> int:
        """Frames between full-frame searches: ``redetect_every``, doubling over a long loss
        (to at most ``LOST_MAX_BACKOFF`` times it)."""
        longest = min(self.tracks[i].lost for i in lost) if lost else 0
        return self._back_off(longest, LOST_MAX_BACKOFF * self.settings.redetect_every)

    def _sink(self, i: int, T_cam_part: F64) -> float:
        """How deep (m, > 0) ``T_cam_part`` puts part ``i``'s lowest point under the table."""
        assert self.T_world_cam is not None
        return float(depth_under_table((self.T_world_cam @ T_cam_part)[None], self._hull[i])[0])

    def _reanchor_on_table(
        self, gray: npt.NDArray[np.uint8], i: int, T_cam_part: F64, obs: dict[int, Observation]
    ) -> Observation | None:
        """Re-match part ``i`` around its pose lifted onto the table (a part sinking is being set
        down, most often); the re-matched pose if it stands on the table, else None (a loss)."""
        assert self.T_world_cam is not None
        lift = np.eye(4)
        lift[2, 3] = self._sink(i, T_cam_part)
        prior = np.linalg.inv(self.T_world_cam) @ lift @ self.T_world_cam @ T_cam_part
        fit = self._anchor_roi(gray, i, prior)
        if fit is None or self._below_table(i, fit.T_cam_part):
            return None
        obs.pop(i, None)  # the sunk pose is no reference for the jump test
        self._adopt(i, fit, obs)
        return obs.get(i)

    def _below_table(self, i: int, T_cam_part: F64) -> bool:
        """Whether ``T_cam_part`` sinks part ``i`` into the table (never when the table is unknown)."""
        if self.T_world_cam is None or len(self._hull[i]) == 0:
            return False
        return self._sink(i, T_cam_part) > max(BELOW_TABLE_M, 0.25 * self.scene.parts[i].size)

    def start(
        self,
        i: int,
        T_cam_part: F64,
        gray: npt.NDArray[np.uint8],
        bgr: npt.NDArray[np.uint8] | None = None,
    ) -> bool:
        """Take part ``i`` as at ``T_cam_part`` in this frame (a pose measured elsewhere).

        Its scan features matched around that pose, and corners on its outline, become the
        flow points the next :meth:`step` tracks. Returns False when too few were found.
        """
        self.frame += 1
        self._gray, self._bgr = gray, bgr
        t = self.tracks[i]
        t.points, t.xy = t.points[:0], t.xy[:0]
        fit = self._anchor_roi(gray, i, T_cam_part)
        if fit is not None:
            t.points, t.xy = _dedupe(fit.points, fit.xy)
        self._replenish(i, T_cam_part)
        if len(t.points) < 6:
            return False
        t.T, t.T_prev, t.lost, t.found = T_cam_part, None, 0, True
        self._prev_gray = gray
        return True

    def step(
        self, gray: npt.NDArray[np.uint8], bgr: npt.NDArray[np.uint8] | None = None
    ) -> dict[int, Observation]:
        """Track one frame (``(H, W)`` uint8 grey, optionally the colour frame for the skin mask).

        Returns:
            An observation for every part index.
        """
        self.frame += 1
        self._gray, self._bgr = gray, bgr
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
        elif (thin and self._since_detect >= s.redetect_every) or (
            lost and self._since_detect >= self._redetect_interval(lost)
        ):
            want = sorted(set(lost) | set(thin))
        if want:
            self._anchor(gray, obs, want)
            self._since_detect = 0
            if len(want) == len(self.tracks):
                self._since_anchor = 0
        for i, t in self.tracks.items():
            o = obs.get(i)
            if o is not None and o.T_cam_part is not None and self._below_table(i, o.T_cam_part):
                o = self._reanchor_on_table(gray, i, o.T_cam_part, obs)
            if o is not None and o.T_cam_part is not None:
                t.T_prev, t.T, t.lost, t.found = t.T, o.T_cam_part, 0, True
                if o.inliers >= KEY_MIN:
                    self._keep_keys(i, o.T_cam_part)
            else:
                t.lost += 1
                if t.lost > 1:
                    t.T_prev = None
                if t.lost > 2:  # its flow points are stale now; re-detection starts afresh.
                    t.points, t.xy = t.points[:0], t.xy[:0]
                obs[i] = Observation(
                    None, 0, 0 if o is None else o.candidates, float("inf"), "none"
                )
        for i, t in self.tracks.items():
            par = self.scene.parts[i].parent
            T_child = obs[i].T_cam_part
            tp = self.tracks.get(par) if par is not None else None
            T_par = tp.T if tp is not None and not tp.lost else None
            if T_child is not None and T_par is not None:
                t.T_rel_parent = np.linalg.inv(T_par) @ T_child
        self._prev_gray = gray
        return obs


def track_back(
    scene: SceneModel,
    K: F64,
    i: int,
    T_cam_part: F64,
    frames: Sequence[tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8] | None]],
    settings: TrackerSettings | None = None,
    T_cam_world: F64 | None = None,
    skin_like: bool | None = None,
    surfaces: Mapping[int, PartSurface | None] | None = None,
) -> list[Observation]:
    """Part ``i`` tracked backwards from a pose found after a loss.

    A part re-found after the hand covered it was most often visible, if only in part,
    through much of the loss: the forward track lost it and re-detection needs many
    features, but flow started from the re-found pose carries it back through frames where
    too little of it shows for a fresh search.

    Args:
        scene: The scene model.
        K: ``(3, 3)`` demo camera intrinsics.
        i: The part.
        T_cam_part: ``(4, 4)`` its pose in the first of ``frames``.
        frames: ``(grey, colour or None)`` frames, newest first: the re-found frame, then
            the lost frames before it.
        settings: Tracker knobs.
        T_cam_world: ``(4, 4)`` the table frame in the camera, when known.
        skin_like: Whether the part is skin-coloured, as the forward track judged it at the
            part's first pose. It is not judged here, where a hand may be on the part: None
            keeps the colour test.
        surfaces: The parts' meshes (:func:`load_surfaces`), when already loaded.

    Returns:
        One observation per frame after the first, newest first, up to the first frame
        with fewer than ``KEY_MIN`` inliers or a reprojection error ``BACK_ERROR_GROWTH``
        times the median before it.
    """
    if not frames:
        return []
    tracker = Tracker(scene, K, settings, T_cam_world=T_cam_world, parts=[i], surfaces=surfaces)
    tracker.tracks[i].skin_like = bool(skin_like)
    if not tracker.start(i, T_cam_part, *frames[0]):
        return []
    out: list[Observation] = []
    for gray, bgr in frames[1:]:
        o = tracker.step(gray, bgr)[i]
        if o.T_cam_part is None or o.inliers < KEY_MIN:
            break  # fewer points than this slide with the hand over them: no measurement
        if out and o.error_px > BACK_ERROR_GROWTH * float(np.median([b.error_px for b in out])):
            break  # the points start to slide (onto the hand closing over the part)
        out.append(o)
    return out


def _dedupe(points: F32, xy: F32, min_px: float = 1.5) -> tuple[F32, F32]:
    """Drop points closer than ``min_px`` to an earlier one (re-matched duplicates of flow points)."""
    if len(xy) < 2:
        return points, xy
    cells = np.floor(xy / min_px).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    keep = np.sort(first)
    return points[keep], xy[keep]
