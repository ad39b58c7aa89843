"""Temporal processing of one part's raw track: outliers, lag-free smoothing, gaps, confidence.

The smoother is a local quadratic regression (a weighted Savitzky-Golay filter)
in the tangent space of SO(3) x R^3 around every frame. It is centred, so a
motion onset is not delayed, and it fits quadratics exactly, so smooth motion
is not flattened. Frames whose measurement disagrees with the fit are dropped
(re-fitted without them), short losses are bridged by the same fit, longer
ones by slerp/lerp between the nearest good frames, eased by how the part moved
at the loss's ends: still at one end and moving at the other, it started (or
stopped) out of sight, so it is held, then accelerated to the speed it is seen
with again; slow at both, the whole move was out of sight and follows a
minimum-jerk profile. User fixes pin a pose
(huge weight, kept as measured), user "bad" ranges drop the measurements.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation, Slerp

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]

PIN_WEIGHT = 1e4
SPEED_FRAMES = 2  # fitted frames a gap end's speed is measured over
STILL_SPEED = 0.0005  # metres a frame (rotation x half size included) below which a part is still
STILL_RATIO = 0.25  # ... or this share of the speed at the gap's other end
SLOWER = 0.9  # ends both under this share of a gap's mean speed: the move was inside the gap


@dataclass(frozen=True)
class SmoothSettings:
    """Knobs of :func:`smooth_track`.

    Attributes:
        half_window: Frames either side of the centre of the local fit.
        outlier_deg: Rotation disagreement (degrees) above which a frame is an outlier.
        outlier_frac: Translation disagreement above which a frame is an outlier, as a fraction
            of the part size.
        passes: Outlier-rejection passes.
    """

    half_window: int = 4
    outlier_deg: float = 3.0
    outlier_frac: float = 0.03
    passes: int = 3


@dataclass(frozen=True)
class SmoothedTrack:
    """One part's processed track.

    Attributes:
        T: ``(F, 4, 4)`` smoothed and gap-filled poses.
        valid: ``(F,)`` frames backed by a kept measurement (or a fix).
        outlier: ``(F,)`` frames whose measurement was rejected.
        rot_dev_deg: ``(F,)`` rotation between measurement and smoothed pose (NaN without one).
        trans_dev: ``(F,)`` translation between them in metres (NaN without one).
        gap: ``(F,)`` frames to the nearest valid frame (0 on valid frames).
    """

    T: F64
    valid: B
    outlier: B
    rot_dev_deg: F64
    trans_dev: F64
    gap: npt.NDArray[np.int64]


def _local_fit(rotvec_rel: F64, trans: F64, d: F64, w: F64) -> tuple[F64, F64] | None:
    """Weighted quadratic (or lower, with little support) fit evaluated at ``d = 0``."""
    n = int((w > 0).sum())
    if n == 0:
        return None
    degree = 2 if n >= 5 else (1 if n >= 3 else 0)
    A = np.vander(d, degree + 1, increasing=True) * np.sqrt(w)[:, None]
    Y = np.concatenate([rotvec_rel, trans], axis=1) * np.sqrt(w)[:, None]
    coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
    return np.asarray(coef[0, :3], np.float64), np.asarray(coef[0, 3:], np.float64)


def _fit_all(R: Rotation, t: F64, w: F64, h: int) -> tuple[F64, F64, B]:
    """Smoothed rotations ``(F, 4)`` xyzw, translations ``(F, 3)`` and where a fit existed."""
    F = len(t)
    q = np.zeros((F, 4))
    q[:, 3] = 1.0
    out_t = np.zeros((F, 3))
    ok = np.zeros(F, bool)
    good = np.flatnonzero(w > 0)
    if len(good) == 0:
        return q, out_t, ok
    kernel = (1 - (np.abs(np.arange(-h, h + 1)) / (h + 1)) ** 3) ** 3  # tricube
    for f in range(F):
        lo, hi = max(0, f - h), min(F, f + h + 1)
        ww = w[lo:hi] * kernel[lo - f + h : hi - f + h]
        if not np.any(ww > 0):
            continue
        nearest = good[np.argmin(np.abs(good - f))]
        ref = R[int(nearest)]
        rv = (ref.inv() * R[lo:hi]).as_rotvec()
        fit = _local_fit(rv, t[lo:hi], np.arange(lo, hi, dtype=np.float64) - f, ww)
        if fit is None:
            continue
        q[f] = (ref * Rotation.from_rotvec(fit[0])).as_quat()
        out_t[f] = fit[1]
        ok[f] = True
    return q, out_t, ok


def _motion(q0: F64, t0: F64, q1: F64, t1: F64, size: float) -> float:
    """How far apart two poses are: translation + rotation angle x half the part size, metres."""
    angle = (Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)).magnitude()
    return float(np.linalg.norm(t1 - t0) + angle * size / 2)


def _speed(q: F64, t: F64, have: B, f: int, step: int, size: float) -> float | None:
    """Motion per frame over the :data:`SPEED_FRAMES` fitted frames beyond ``f`` (``step`` -1 or 1)."""
    g = f + step * SPEED_FRAMES
    if not 0 <= g < len(t) or not have[min(f, g) : max(f, g) + 1].all():
        return None
    return _motion(q[f], t[f], q[g], t[g], size) / SPEED_FRAMES


def _gap_profile(q: F64, t: F64, have: B, a: int, b: int, size: float) -> F64:
    """Interpolation weights in [0, 1] for the frames ``a + 1 .. b - 1`` of a gap.

    By how the part moves at the gap's ends (still: under :data:`STILL_SPEED`, or under
    :data:`STILL_RATIO` of the other end's speed, which a jittery track needs): moving at
    both, linear; still at one and moving at the other, it started (stopped) out of sight,
    so it is held until it must have been taken and then sped up with constant acceleration
    to the speed it is seen with again (mirrored for a stop); still at both, or both slower
    than the gap's mean speed (:data:`SLOWER`; it moved faster out of sight), the whole move
    happened out of sight and follows a minimum-jerk profile (the smooth start and stop of a
    human reach), which puts its onset into the gap rather than at the loss.
    """
    frames = np.arange(a + 1, b, dtype=np.float64)
    linear = (frames - a) / (b - a)
    va, vb = _speed(q, t, have, a, -1, size), _speed(q, t, have, b, 1, size)
    if va is None or vb is None:
        return linear
    d = _motion(q[a], t[a], q[b], t[b], size)
    if d < 1e-9:
        return linear
    # Both ends slower than the gap's mean speed: the part was faster in between.
    slow = max(va, vb) < SLOWER * d / (b - a)
    still_a = va < STILL_SPEED or va < STILL_RATIO * vb or slow
    still_b = vb < STILL_SPEED or vb < STILL_RATIO * va or slow
    if still_a and still_b:
        return linear**3 * (10.0 - 15.0 * linear + 6.0 * linear**2)
    if still_a:
        start = max(float(a), b - 2.0 * d / vb)
        return np.clip((frames - start) / (b - start), 0.0, 1.0) ** 2
    if still_b:
        end = min(float(b), a + 2.0 * d / va)
        return 1.0 - np.clip(1.0 - (frames - a) / (end - a), 0.0, 1.0) ** 2
    return linear


def _bridge(q: F64, t: F64, have: B, size: float) -> tuple[F64, F64]:
    """Fill frames without a fit between the nearest fitted frames (:func:`_gap_profile`), hold at the ends."""
    idx = np.flatnonzero(have)
    F = len(t)
    if len(idx) == 0 or len(idx) == F:
        return q, t
    q, t = q.copy(), t.copy()
    t[: idx[0]] = t[idx[0]]
    t[idx[-1] + 1 :] = t[idx[-1]]
    q[: idx[0]] = q[idx[0]]
    q[idx[-1] + 1 :] = q[idx[-1]]
    for a, b in itertools.pairwise(idx):
        if b - a < 2:
            continue
        u = _gap_profile(q, t, have, int(a), int(b), size)
        t[a + 1 : b] = t[a] + u[:, None] * (t[b] - t[a])
        q[a + 1 : b] = Slerp([0.0, 1.0], Rotation.from_quat(q[[a, b]]))(u).as_quat()
    return q, t


def smooth_track(
    T_raw: F64,
    weight: F64,
    size: float,
    *,
    pins: dict[int, F64] | None = None,
    bad: B | None = None,
    settings: SmoothSettings | None = None,
) -> SmoothedTrack:
    """Reject outliers, smooth and fill one part's track.

    Args:
        T_raw: ``(F, 4, 4)`` measured ``T_cam_part`` (any value where ``weight`` is 0).
        weight: ``(F,)`` measurement weights; 0 = no measurement.
        size: Part size in metres (scales the translation outlier threshold).
        pins: User fixes, frame -> ``(4, 4)`` pose, kept exactly.
        bad: ``(F,)`` frames the user marked wrong (their measurements are dropped).
        settings: Knobs.
    """
    s = settings or SmoothSettings()
    F = len(T_raw)
    T_raw = np.array(T_raw, dtype=np.float64, copy=True)
    w = np.where(np.isfinite(weight), weight, 0.0).astype(np.float64)
    if bad is not None:
        w[bad] = 0.0
    pinned = np.zeros(F, bool)
    for f, T in (pins or {}).items():
        if 0 <= f < F:
            T_raw[f] = T
            w[f] = PIN_WEIGHT
            pinned[f] = True
    measured = w > 0
    safe = np.where(measured[:, None, None], T_raw, np.eye(4))
    R = Rotation.from_matrix(safe[:, :3, :3])
    t = safe[:, :3, 3]
    keep = measured.copy()
    q = np.zeros((F, 4))
    q[:, 3] = 1
    ts = np.zeros((F, 3))
    have = np.zeros(F, bool)
    rot_dev = np.full(F, np.nan)
    trans_dev = np.full(F, np.nan)
    for _ in range(max(1, s.passes)):
        q, ts, have = _fit_all(R, t, np.where(keep, w, 0.0), s.half_window)
        Rs = Rotation.from_quat(q)
        rot_dev = np.where(measured, np.degrees((Rs.inv() * R).magnitude()), np.nan)
        trans_dev = np.where(measured, np.linalg.norm(ts - t, axis=1), np.nan)
        # Robust thresholds: the fixed floor, or 4x the typical disagreement if it is larger.
        kr = max(s.outlier_deg, 4.0 * float(np.nanmedian(rot_dev[keep])) if keep.any() else 0.0)
        kt = max(
            s.outlier_frac * size, 4.0 * float(np.nanmedian(trans_dev[keep])) if keep.any() else 0.0
        )
        new_keep = measured & (((rot_dev <= kr) & (trans_dev <= kt)) | pinned)
        new_keep &= ~np.isnan(rot_dev) | pinned
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    q, ts, have = _fit_all(R, t, np.where(keep, w, 0.0), s.half_window)
    # Pinned frames are exact; the fit around them already bends towards them.
    for f in np.flatnonzero(pinned):
        q[f] = R[int(f)].as_quat()
        ts[f] = t[f]
    # Only frames near kept measurements may use the fit; the rest are bridged.
    dist = frames_to_nearest(keep)
    have &= dist <= max(1, s.half_window // 2)
    q, ts = _bridge(q, ts, have, size)
    out = np.tile(np.eye(4), (F, 1, 1))
    out[:, :3, :3] = Rotation.from_quat(q).as_matrix()
    out[:, :3, 3] = ts
    Rs = Rotation.from_quat(q)
    rot_dev = np.where(measured, np.degrees((Rs.inv() * R).magnitude()), np.nan)
    trans_dev = np.where(measured, np.linalg.norm(ts - t, axis=1), np.nan)
    return SmoothedTrack(
        T=out,
        valid=keep,
        outlier=measured & ~keep,
        rot_dev_deg=rot_dev,
        trans_dev=trans_dev,
        gap=dist,
    )


def quadratic_filter(x: npt.ArrayLike, window: int) -> F64:
    """``(n, ...)`` samples through a centred quadratic (Savitzky-Golay) filter along axis 0.

    Jitter comes off, and a motion a quadratic follows over ``window`` frames stays as it is,
    without the lag of an average. The window shrinks to the samples there are (an odd
    number); under 3 samples they are returned as they are.
    """
    a = np.asarray(x, np.float64)
    n = len(a)
    w = min(window, n if n % 2 else n - 1)
    return np.asarray(savgol_filter(a, w, 2, axis=0), np.float64) if w >= 3 else a


def frames_to_nearest(mask: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """``(F,)`` frames from each frame to the nearest True one (0 on True; F when none is)."""
    m = np.asarray(mask, bool)
    if not m.any():
        return np.full(len(m), len(m), dtype=np.int64)
    dist = np.asarray(ndimage.distance_transform_edt(~m), np.float64)
    return np.rint(dist).astype(np.int64)


def gap_confidence(gap: npt.ArrayLike) -> F64:
    """Confidence of a frame ``gap`` frames from the nearest measurement: 0.4, decaying."""
    return 0.4 * np.exp(-np.asarray(gap, np.float64) / 10.0)


def confidence(
    track: SmoothedTrack,
    inliers: npt.ArrayLike,
    error_px: npt.ArrayLike,
    size: float,
    pinned: B | None = None,
) -> npt.NDArray[np.float32]:
    """Per-frame confidence in [0, 1] from inliers, reprojection error and agreement with the smoothed track.

    Gap-filled frames decay from 0.4 with their distance to the nearest measurement, so
    every gap is below the default 0.5 threshold; a user fix is 1.
    """
    n = np.nan_to_num(np.asarray(inliers, dtype=np.float64), nan=0.0)
    e = np.nan_to_num(np.asarray(error_px, dtype=np.float64), nan=np.inf, posinf=np.inf)
    c_inl = 1.0 - np.exp(-n / 25.0)
    c_err = 1.0 / (1.0 + (e / 1.5) ** 2)
    dr = np.nan_to_num(track.rot_dev_deg, nan=0.0)
    dt = np.nan_to_num(track.trans_dev, nan=0.0) / max(0.01 * size, 1e-4)
    c_agree = np.exp(-0.5 * ((dr / 2.0) ** 2 + dt**2))
    c = np.where(track.valid, c_inl * c_err * c_agree, gap_confidence(track.gap))
    if pinned is not None:
        c = np.where(pinned, 1.0, c)
    return np.clip(c, 0.0, 1.0).astype(np.float32)


def true_runs(mask: npt.ArrayLike) -> list[tuple[int, int]]:
    """``[start, stop)`` runs of True in a ``(F,)`` mask."""
    edges = np.diff(np.r_[0, np.asarray(mask, bool).astype(np.int8), 0])
    return list(
        zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True)
    )


def low_confidence_segments(
    conf: npt.ArrayLike, threshold: float, *, merge: int = 2
) -> list[tuple[int, int]]:
    """Runs ``[start, stop)`` of frames below ``threshold``; runs closer than ``merge`` frames join."""
    runs: list[tuple[int, int]] = []
    for a, b in true_runs(np.asarray(conf) < threshold):
        if runs and a - runs[-1][1] <= merge:
            runs[-1] = (runs[-1][0], b)
        else:
            runs.append((a, b))
    return runs
