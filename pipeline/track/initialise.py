"""Global pose of a part in one frame: SIFT matches to the scan's 3D points, PnP + RANSAC.

Used for the first frame, for re-detection after a loss, and for periodic
drift-free re-anchoring while tracking. The frame's SIFT features are matched
(ratio test) against every part's and the table's descriptors at once, so a
feature goes to the part it resembles most; each part then gets its own
``cv2.solvePnPRansac`` and a ``cv2.solvePnPRefineLM`` on the inliers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from ._assets import SceneModel

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

RATIO = 0.8
MIN_INLIERS = 12
RANSAC_PX = 4.0
RANSAC_SAMPLE = 5  # points per minimal sample in cv2.solvePnPRansac (non-P3P solvers)
KNN = 6
DUPLICATE_M = 0.01


@dataclass(frozen=True)
class Features:
    """SIFT features of one frame: ``xy (N, 2)`` pixels and ``descriptors (N, 128)``."""

    xy: F32
    descriptors: F32


@dataclass(frozen=True)
class PoseFit:
    """A PnP solution for one part.

    Attributes:
        T_cam_part: ``(4, 4)`` pose of the part in the camera frame.
        points: ``(n, 3)`` inlier model points (part frame).
        xy: ``(n, 2)`` their pixels.
        error_px: Mean reprojection error of the inliers.
        candidates: Correspondences RANSAC started from.
    """

    T_cam_part: F64
    points: F32
    xy: F32
    error_px: float
    candidates: int

    @property
    def inliers(self) -> int:
        return len(self.points)


def detect_features(
    gray: npt.NDArray[np.uint8], sift: cv2.SIFT, mask: npt.NDArray[np.uint8] | None = None
) -> Features:
    """SIFT keypoints and descriptors of a grey frame."""
    kps, desc = sift.detectAndCompute(gray, mask)
    if desc is None or not kps:
        return Features(np.zeros((0, 2), np.float32), np.zeros((0, 128), np.float32))
    xy = np.array([k.pt for k in kps], dtype=np.float32)
    return Features(xy, root_sift(desc))


def root_sift(descriptors: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """OpenCV SIFT descriptors ``(N, 128)`` in COLMAP's form: RootSIFT, scaled as its uint8.

    The scan's descriptors (``features.npz``) come from pycolmap, whose SIFT is L1-root
    normalised and stored as ``min(255, 512 d)``; matching OpenCV's L2-normalised ones
    against them compares two different spaces.
    """
    d = np.asarray(descriptors, np.float32)
    d = np.sqrt(d / np.maximum(d.sum(axis=1, keepdims=True), 1e-12))
    return np.minimum(np.round(512.0 * d), 255.0).astype(np.float32)


def to_matrix(rvec: npt.ArrayLike, tvec: npt.ArrayLike) -> F64:
    """``(4, 4)`` from an OpenCV Rodrigues vector and translation."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


def to_rvec_tvec(T: F64) -> tuple[F64, F64]:
    """OpenCV ``(rvec, tvec)`` column vectors of a ``(4, 4)`` pose."""
    rvec = np.asarray(cv2.Rodrigues(T[:3, :3])[0], dtype=np.float64).reshape(3, 1)
    return rvec, np.asarray(T[:3, 3], dtype=np.float64).reshape(3, 1).copy()


def reprojection_errors(T_cam_part: F64, points: npt.ArrayLike, xy: npt.ArrayLike, K: F64) -> F64:
    """Pixel distance between ``xy`` and the projection of ``points`` (part frame); inf behind the camera."""
    p = np.asarray(points, dtype=np.float64) @ T_cam_part[:3, :3].T + T_cam_part[:3, 3]
    z = p[:, 2]
    uv = (p @ K.T)[:, :2] / np.where(z > 1e-6, z, 1.0)[:, None]
    err = np.linalg.norm(uv - np.asarray(xy, dtype=np.float64), axis=1)
    return np.where(z > 1e-6, err, np.inf)


def solve_pose(
    points: npt.ArrayLike,
    xy: npt.ArrayLike,
    K: F64,
    *,
    guess: F64 | None = None,
    threshold_px: float = RANSAC_PX,
    iterations: int = 300,
    min_inliers: int = MIN_INLIERS,
) -> PoseFit | None:
    """Robust PnP: RANSAC on the correspondences, then Levenberg-Marquardt on the inliers.

    With a ``guess`` (the previous pose) the guess is kept when it already explains most
    correspondences, which makes frame-to-frame tracking cheap and stable.

    Returns:
        The fit, or None with fewer than ``min_inliers`` inliers or a pose behind the camera.
    """
    P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    X = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(P) < max(min_inliers, 6):
        return None
    inl: npt.NDArray[np.intp] | None = None
    T: F64 | None = None
    if guess is not None:
        err = reprojection_errors(guess, P, X, K)
        good = np.flatnonzero(err < threshold_px * 2.0)
        if len(good) >= max(min_inliers, 0.6 * len(P)):
            T, inl = guess, good
    if T is None:
        try:
            ok, rvec, tvec, found = cv2.solvePnPRansac(
                P, X, K, None,
                iterationsCount=_enough_iterations(len(P), min_inliers, iterations),
                reprojectionError=threshold_px,
                confidence=0.999,
                flags=cv2.SOLVEPNP_SQPNP,
            )  # fmt: skip
        except cv2.error:
            return None
        if not ok or found is None or len(found) < min_inliers:
            return None
        T, inl = to_matrix(rvec, tvec), np.asarray(found, dtype=np.intp).reshape(-1)
    assert inl is not None
    # Refine on the inliers, re-select with the refined pose, refine once more.
    for _ in range(2):
        rvec, tvec = to_rvec_tvec(T)
        rvec, tvec = cv2.solvePnPRefineLM(P[inl], X[inl], K, None, rvec, tvec)
        T = to_matrix(rvec, tvec)
        err = reprojection_errors(T, P, X, K)
        inl = np.flatnonzero(err < threshold_px)
        if len(inl) < min_inliers:
            return None
    if T[2, 3] <= 0:
        return None
    err = reprojection_errors(T, P[inl], X[inl], K)
    return PoseFit(
        T, P[inl].astype(np.float32), X[inl].astype(np.float32), float(err.mean()), len(P)
    )


def _enough_iterations(n: int, min_inliers: int, cap: int, confidence: float = 0.999) -> int:
    """RANSAC iterations that find a pose with ``min_inliers`` of ``n`` at ``confidence``.

    A fit with fewer inliers is rejected anyway, so the worst acceptable inlier ratio
    ``min_inliers / n`` bounds the iterations needed (OpenCV draws 5 points per sample).
    Few correspondences, most often a part that is not there, then cost a few dozen
    iterations instead of ``cap`` (OpenCV's loop runs ``cap`` when nothing fits).
    """
    w = min(1.0, min_inliers / max(n, 1)) ** RANSAC_SAMPLE
    if w >= 1.0:
        return 1
    return int(min(cap, max(1, math.ceil(math.log(1.0 - confidence) / math.log(1.0 - w)))))


class Matcher:
    """Descriptor matching of frame features against the scan's 3D points.

    One FLANN index over every part's and the table's descriptors; labels ``>= 0`` are part
    indices, ``-1`` the table/background.
    """

    def __init__(
        self, scene: SceneModel, parts: list[int] | None = None, table: bool = True
    ) -> None:
        chosen = [p for p in scene.parts if parts is None or p.index in parts]
        descs = [p.descriptors for p in chosen] + ([scene.table_descriptors] if table else [])
        self.labels = np.concatenate(
            [np.full(len(p.descriptors), p.index) for p in chosen]
            + ([np.full(len(scene.table_descriptors), -1)] if table else [])
        ).astype(np.int64)
        self.points = np.concatenate(
            [p.points for p in chosen] + ([scene.table_points] if table else [])
        ).astype(np.float32)
        self.descriptors = np.concatenate(descs).astype(np.float32)
        # Per part, the other parts of its object (same root) and, per pair, the scan-time
        # offset ``T_part_other``: an object the cut split into pieces has each piece's points
        # too few to find alone, but together, as the scan holds them, they are the object's.
        self.root = {p.index: scene.root(p.index) for p in chosen}
        root = self.root
        self.family = {
            p.index: [q.index for q in chosen if q.index != p.index and root[q.index] == root[p.index]]
            for p in chosen
        }  # fmt: skip
        self.offset = {
            (p.index, q): np.linalg.inv(p.T_world_part_scan) @ scene.parts[q].T_world_part_scan
            for p in chosen
            for q in self.family[p.index]
        }
        self._flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 48})
        if len(self.descriptors) >= 2:
            self._flann.add([self.descriptors])
            self._flann.train()

    def match(
        self, feats: Features, ratio: float = RATIO
    ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
        """Ratio-test matches: ``(frame_idx, model_idx)`` index arrays.

        The second neighbour of the ratio test is the nearest one that is another 3D point
        (more than ``DUPLICATE_M`` away, or another label): scans see a spot from many views,
        and its near-duplicate points must not veto each other.
        """
        if len(feats.descriptors) < 2 or len(self.descriptors) < 2:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        k = min(KNN, len(self.descriptors))
        knn = self._flann.knnMatch(feats.descriptors, k=k)
        qi, ti = [], []
        for m in knn:
            if len(m) < 2:
                continue
            best = m[0]
            p0, l0 = self.points[best.trainIdx], self.labels[best.trainIdx]
            rival = None
            for other in m[1:]:
                same = self.labels[other.trainIdx] == l0
                if not same or np.sum((self.points[other.trainIdx] - p0) ** 2) > DUPLICATE_M**2:
                    rival = other
                    break
            if rival is None or best.distance < ratio * rival.distance:
                qi.append(best.queryIdx)
                ti.append(best.trainIdx)
        return np.asarray(qi, np.intp), np.asarray(ti, np.intp)


def initialise_parts(
    feats: Features,
    matcher: Matcher,
    K: F64,
    parts: list[int],
    guesses: dict[int, F64] | None = None,
) -> dict[int, PoseFit]:
    """Poses of ``parts`` (indices) found in one frame from its SIFT features.

    Args:
        feats: The frame's SIFT features.
        matcher: Matcher over the scene.
        K: ``(3, 3)`` intrinsics.
        parts: Part indices to look for; ``-1`` asks for the table (pose ``T_cam_world``).
        guesses: Optional previous ``T_cam_part`` per part, to prefer a nearby solution.

    Returns:
        The parts that were found, with their fits.
    """
    qi, ti = matcher.match(feats)
    out: dict[int, PoseFit] = {}
    for p in parts:
        sel = matcher.labels[ti] == p
        fit = None
        if sel.sum() >= MIN_INLIERS:
            fit = solve_pose(
                matcher.points[ti[sel]],
                feats.xy[qi[sel]],
                K,
                guess=None if guesses is None else guesses.get(p),
                iterations=1000,
            )
        if fit is not None:
            out[p] = fit
    # An object none of whose parts is found alone (pieces the cut split it into, each too
    # poor in matches) is found whole, when it is looked for whole; where one piece is found
    # or tracked, the others are seated on it by the tracker, which knows their joints, and
    # must not be put back where the scan had them (an opened drawer).
    for p in sorted(parts, key=lambda i: matcher.root.get(i) != i):  # the object's root first
        family = matcher.family.get(p, [])
        whole = family and all(q in parts for q in family)
        if p not in out and whole and not any(q in out for q in family):
            fit = _with_family(p, qi, ti, feats, matcher, K, guesses)
            if fit is not None:
                out[p] = fit
    return out


def _with_family(
    p: int,
    qi: npt.NDArray[np.intp],
    ti: npt.NDArray[np.intp],
    feats: Features,
    matcher: Matcher,
    K: F64,
    guesses: dict[int, F64] | None,
) -> PoseFit | None:
    """Part ``p``'s pose from its own matches and its object's other parts', as in the scan.

    For a part too poor in matches to be found alone (a piece the cut split off by colour):
    the pose holds while the object is as it was scanned, as a demo starts, and tracking
    takes over from there.
    """
    labels = matcher.labels[ti]
    pts: list[F64] = [matcher.points[ti[labels == p]].astype(np.float64)]
    xy = [feats.xy[qi[labels == p]]]
    for q in matcher.family[p]:
        sel = labels == q
        if sel.any():
            T = matcher.offset[p, q]
            pts.append(matcher.points[ti[sel]].astype(np.float64) @ T[:3, :3].T + T[:3, 3])
            xy.append(feats.xy[qi[sel]])
    if sum(len(x) for x in pts) < MIN_INLIERS:
        return None
    return solve_pose(
        np.concatenate(pts).astype(np.float32),
        np.concatenate(xy),
        K,
        guess=None if guesses is None else guesses.get(p),
        iterations=1000,
    )
