"""The demo camera's pose in the world (table) frame.

The camera is static, so one ``T_world_cam`` serves the whole video. Best
source: the table/background's own feature points (they are in the world
frame already, so PnP on them gives ``T_cam_world`` directly). Without a
matchable table, parts that never move are taken to stand where the scan saw
them (``T_world_part`` of ``parts.json``), and with no static part at all the
first frame's poses are; both come with a warning saying so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ._assets import SceneModel
from .initialise import Matcher, detect_features, solve_pose

F64 = npt.NDArray[np.float64]

MIN_TABLE_INLIERS = 30


@dataclass(frozen=True)
class CameraEstimate:
    """``T_world_cam (4, 4)`` and where it came from.

    Attributes:
        T_world_cam: The demo camera in the world frame.
        source: ``"table"``, ``"static_parts"`` or ``"first_frame"``.
        parts: Names of the parts it rests on (empty for ``"table"``).
        warning: A sentence for the user when the source is a fallback, else "".
    """

    T_world_cam: F64
    source: str
    parts: tuple[str, ...]
    warning: str


def _robust_mean(
    Ts: Sequence[F64], weights: Sequence[float], deg: float = 2.0, frac_m: float = 0.01
) -> F64:
    """Weighted mean of poses that agree with the best-weighted one (rotation mean, translation mean)."""
    Ts_a = np.stack(Ts)
    w = np.asarray(weights, dtype=np.float64)
    ref = Ts_a[int(np.argmax(w))]
    R = Rotation.from_matrix(Ts_a[:, :3, :3])
    ang = np.degrees((Rotation.from_matrix(ref[:3, :3]).inv() * R).magnitude())
    scale = max(float(np.linalg.norm(ref[:3, 3])), 0.1)
    near = (ang < deg) & (np.linalg.norm(Ts_a[:, :3, 3] - ref[:3, 3], axis=1) < frac_m * scale * 3)
    out = np.eye(4)
    out[:3, :3] = R[near].mean(weights=w[near]).as_matrix()
    out[:3, 3] = np.average(Ts_a[near, :3, 3], axis=0, weights=w[near])
    return out


def estimate_camera(
    table: F64 | None,
    table_inliers: float,
    static: dict[str, tuple[F64, F64, float]],
    first_frame: dict[str, tuple[F64, F64, float]],
) -> CameraEstimate:
    """Place the demo camera in the world.

    The table fit and every static part that agrees with it (within 2 degrees and 2 cm: it
    stands where the scan saw it) are averaged, weighted by their inliers; without a table
    fit the static parts alone are used, and without those the first frame's poses.

    Args:
        table: ``T_cam_world (4, 4)`` from the table/background points (:func:`calibrate`), or None.
        table_inliers: Its inlier count.
        static: Parts that never move: name -> (``T_cam_part``, scan ``T_world_part``, weight).
        first_frame: Every part: name -> (first ``T_cam_part``, scan ``T_world_part``, weight).
    """
    cands: list[F64] = []
    weights: list[float] = []
    names: list[str] = []
    if table is not None:
        cands.append(table)
        weights.append(float(table_inliers))
        names.append("")
    group = static if static else ({} if table is not None else first_frame)
    for name in sorted(group):
        T_cp, T_wp, w = group[name]
        cands.append(T_cp @ np.linalg.inv(T_wp))
        weights.append(float(w))
        names.append(name)
    if not cands:
        return CameraEstimate(
            np.eye(4), "first_frame", (), "no pose to place the camera from; using the identity"
        )
    ref = 0 if table is not None else int(np.argmax(weights))
    keep = [k for k in range(len(cands)) if _close(cands[k], cands[ref])]
    T_cam_world = _robust_mean([cands[k] for k in keep], [weights[k] for k in keep], deg=2.0)
    used = tuple(names[k] for k in keep if names[k])
    if table is not None:
        return CameraEstimate(
            _inv(T_cam_world), "table+static_parts" if used else "table", used, ""
        )
    if static:
        why = (
            f"the table was not recognised; the camera is placed from the static part(s) {', '.join(used)}, "
            "assuming they stand where the scan saw them"
        )
        return CameraEstimate(_inv(T_cam_world), "static_parts", used, why)
    why = "neither the table nor a static part was recognised; the camera is placed assuming the parts start where the scan saw them"
    return CameraEstimate(_inv(T_cam_world), "first_frame", used, why)


def _inv(T: F64) -> F64:
    return np.asarray(np.linalg.inv(T), dtype=np.float64)


def _close(a: F64, b: F64, deg: float = 2.0, metres: float = 0.02) -> bool:
    ang = np.degrees(
        (Rotation.from_matrix(a[:3, :3]).inv() * Rotation.from_matrix(b[:3, :3])).magnitude()
    )
    return bool(
        ang < deg and np.linalg.norm(np.linalg.inv(a)[:3, 3] - np.linalg.inv(b)[:3, 3]) < metres
    )


@dataclass(frozen=True)
class Calibration:
    """The demo camera's intrinsics and the table's pose, from a few sampled frames.

    Attributes:
        K: ``(3, 3)`` intrinsics used for tracking.
        source: ``"video"`` (focal length fitted on the demo), ``"scan"`` (the scan phone's)
            or ``"task"`` (``task.track.focal_px``).
        table: ``T_cam_world (4, 4)`` from the pooled table/background points, or None.
        table_inliers: Inliers of that fit.
        rms_px: RMS reprojection error of the focal fit (nan when not fitted).
        warning: A sentence for the user when the focal length could not be fitted.
    """

    K: F64
    source: str
    table: F64 | None
    table_inliers: int
    rms_px: float
    warning: str


MIN_VIEW_INLIERS = 25
MIN_CALIB_POINTS = 150
MAX_FOCAL_STD = 0.01  # relative standard deviation of the fitted focal length
COARSE_STEPS = 21  # focal lengths on the grid before the bounded search


def _view_errors(
    obj: list[npt.NDArray[np.float32]], img: list[npt.NDArray[np.float32]], K: F64
) -> F64:
    """``(V,)`` sum of squared reprojection errors (px^2) of each view, its pose re-fitted at ``K``.

    The pose comes from SQPnP, then Levenberg-Marquardt; a view PnP fails on costs inf.
    """
    out = np.full(len(obj), np.inf)
    for v, (o, i) in enumerate(zip(obj, img, strict=True)):
        try:
            ok, rvec, tvec = cv2.solvePnP(o, i, K, None, flags=cv2.SOLVEPNP_SQPNP)
            if not ok:
                continue
            rvec, tvec = cv2.solvePnPRefineLM(o, i, K, None, rvec, tvec)
        except cv2.error:
            continue
        proj = cv2.projectPoints(o, rvec, tvec, K, None)[0].reshape(-1, 2)
        out[v] = float(((proj - i.reshape(-1, 2)) ** 2).sum())
    return out


def _with_focal(K: F64, f: float) -> F64:
    out = K.copy()
    out[0, 0] = out[1, 1] = f
    return out


def _fit_focal(
    obj: list[npt.NDArray[np.float32]], img: list[npt.NDArray[np.float32]], K: F64
) -> tuple[float, F64, float] | None:
    """``(rms, K, relative std of f)`` of a focal-only fit; badly fitting views are dropped once.

    The focal length minimises the reprojection error with every view's pose re-fitted
    (a profile over f: a grid of x0.7 to x1.4 of ``K``'s, then a bounded scalar search), so
    no joint optimisation can run off to a far minimum (OpenCV's calibrateCamera went to
    x0.07 from the scan phone's focal length on the toy's few, small views). The spread
    comes from how much worse the fit gets with the focal length 3% off either way: views
    that cannot tell focal length from depth barely change.
    """
    from scipy.optimize import minimize_scalar

    f0 = float(K[0, 0])

    def cost(f: float) -> float:
        return float(_view_errors(obj, img, _with_focal(K, f)).sum())

    for _ in range(2):
        n = sum(len(o) for o in obj)
        grid = f0 * np.geomspace(0.7, 1.4, COARSE_STEPS)
        costs = [cost(f) for f in grid]
        k = int(np.argmin(costs))
        if not np.isfinite(costs[k]):
            return None
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        f = float(minimize_scalar(cost, bounds=(lo, hi), method="bounded").x)  # pyright: ignore[reportAttributeAccessIssue]
        per_view = _view_errors(obj, img, _with_focal(K, f))
        rms_view = np.sqrt(per_view / (2 * np.array([len(o) for o in obj])))
        bad = rms_view > 2.5
        if not bad.any() or bad.all() or len(obj) - int(bad.sum()) < 2:
            break
        obj = [o for o, b in zip(obj, bad, strict=True) if not b]
        img = [i for i, b in zip(img, bad, strict=True) if not b]
    err2 = float(per_view.sum()) / (2 * n)  # per-coordinate mean squared error
    worse = min(cost(f * 0.97), cost(f * 1.03)) / (2 * n)
    # Squared-error rise a 3% focal change causes, in units of the per-coordinate noise:
    # a chi-square, so the focal length's standard deviation is 3% / sqrt of it.
    rise = 2 * n * (worse - err2) / max(err2, 1e-12)
    return float(np.sqrt(err2)), _with_focal(K, f), 0.03 / np.sqrt(max(rise, 1e-12))


def calibrate(
    grays: Sequence[npt.NDArray[np.uint8]], scene: SceneModel, K0: F64, *, fit_focal: bool
) -> Calibration:
    """Fit the focal length on sampled demo frames and place the table.

    Every part found in a sampled frame is one calibration view (its own pose); the table's
    points, pooled over the frames (the camera is static), are one more. :func:`_fit_focal`
    then fits the focal length alone (principal point kept, square pixels, no
    distortion). The fit is kept only when it is well supported and explains the views.
    The table's view alone may do: a toy cut into three pieces had none found on 25 points
    in any frame, and the scan phone's focal length, 4.5% off, left its body without a pose
    in half the frames; its table's 1639 points fitted the demo's to 0.2%.
    """
    sift = cv2.SIFT.create(nfeatures=3000, contrastThreshold=0.02)
    matcher = Matcher(scene)
    indices = [p.index for p in scene.parts]
    K = K0.copy()
    source, rms, warning = ("task" if not fit_focal else "scan"), float("nan"), ""
    feats = [detect_features(g, sift) for g in grays]
    matches = [matcher.match(f) for f in feats]

    def table_pool() -> tuple[F64, F64]:
        pts, xy = [], []
        for f, (qi, ti) in zip(feats, matches, strict=True):
            sel = matcher.labels[ti] == -1
            pts.append(matcher.points[ti[sel]])
            xy.append(f.xy[qi[sel]])
        return np.concatenate(pts).astype(np.float64), np.concatenate(xy).astype(np.float64)

    if fit_focal:
        for _ in range(2):
            obj, img = [], []
            for f, (qi, ti) in zip(feats, matches, strict=True):
                for p in indices:
                    sel = matcher.labels[ti] == p
                    fit = solve_pose(
                        matcher.points[ti[sel]], f.xy[qi[sel]], K, iterations=500, threshold_px=6.0
                    )
                    if fit is not None and fit.inliers >= MIN_VIEW_INLIERS:
                        obj.append(fit.points.astype(np.float32))
                        img.append(fit.xy.astype(np.float32))
            tp, tx = table_pool()
            tfit = solve_pose(tp, tx, K, iterations=2000, threshold_px=6.0)
            if tfit is not None and tfit.inliers >= MIN_VIEW_INLIERS:
                obj.append(tfit.points.astype(np.float32))
                img.append(tfit.xy.astype(np.float32))
            n = sum(len(o) for o in obj)
            if not obj or n < MIN_CALIB_POINTS:
                warning = (
                    f"too little of the scene was recognised to fit the demo camera's focal length ({n} points); "
                    "using the scan phone's (set task.track.focal_px if the demo used another lens)"
                )
                break
            fitted = _fit_focal(obj, img, K)
            if fitted is None:
                warning = "the demo camera's focal length fit failed; using the scan phone's"
                break
            err, K1, spread = fitted
            ratio = K1[0, 0] / K0[0, 0]
            if spread > MAX_FOCAL_STD:
                warning = (
                    f"the demo frames do not pin down the camera's focal length (+-{100 * spread:.1f}%); using the scan phone's "
                    "(set task.track.focal_px if the demo used another lens)"
                )
                K = K0.copy()
                break
            if not (np.isfinite(err) and err < 2.0 and 0.6 < ratio < 1.6):
                warning = (
                    f"the demo camera's focal length fit was implausible (x{ratio:.2f}, rms {err:.1f} px); "
                    "using the scan phone's (set task.track.focal_px if the demo used another lens)"
                )
                K = K0.copy()
                break
            K, rms, source = K1, err, "video"
    tp, tx = table_pool()
    tfit = solve_pose(tp, tx, K, iterations=2000)
    if tfit is not None and tfit.inliers >= MIN_TABLE_INLIERS:
        return Calibration(K, source, tfit.T_cam_part, tfit.inliers, rms, warning)
    return Calibration(K, source, None, 0 if tfit is None else tfit.inliers, rms, warning)
