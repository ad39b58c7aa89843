"""The raw pass over the video: per-frame measurements before any temporal processing.

Kept apart from :mod:`.stage` so it can be cached in ``cache/track_raw.npz``:
re-running ``track`` after the user only edited ``task.track`` (fixes, bad
ranges, threshold) re-smooths without decoding the video again.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from ..errors import R2R2RError
from ..progress import ProgressFn, report
from ._assets import SceneModel
from .camera import calibrate
from .follow import KEY_MIN, Tracker, TrackerSettings, load_surfaces, track_back
from .hands import HandDetection, HandDetector
from .video import VideoInfo, iter_frames

F64 = npt.NDArray[np.float64]
RAW_VERSION = "track-raw-12"  # 12: a small lost part is searched for on an upscaled frame
CALIBRATION_FRAMES = 8
BACK_MAX_MB = 200
"""Memory for the frames kept to track a part back from where it is found again (a longer
loss is tracked back over its last ones): 170 frames at 640x480, 25 at 1920x1080."""


HANDS_AHEAD = 4
"""Frames queued for hand detection at most (each holds its colour frame)."""

RNG_SEED = 0
"""Seed of OpenCV's RNG for a raw pass (RANSAC samples), so that a track is reproducible."""


def _sample_frames(info: VideoInfo, n: int) -> list[npt.NDArray[np.uint8]]:
    """``n`` grey frames spread evenly over the video (one decoding pass)."""
    grays = (
        [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in iter_frames(info)] if info.frames <= 0 else []
    )
    if grays:
        idx = np.linspace(0, len(grays) - 1, min(n, len(grays))).round().astype(int)
        return [grays[i] for i in idx]
    want = set(np.linspace(0, info.frames - 1, min(n, info.frames)).round().astype(int).tolist())
    out = []
    for f, bgr in enumerate(iter_frames(info)):
        if f in want:
            out.append(np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8))
    return out


@dataclass(frozen=True)
class RawTrack:
    """Measurements of every frame.

    Attributes:
        T_cam_part: ``(F, P, 4, 4)`` measured poses (identity where none).
        measured: ``(F, P)`` where a pose was measured.
        inliers: ``(F, P)`` PnP inliers.
        error_px: ``(F, P)`` mean reprojection error (inf where none).
        K: ``(3, 3)`` the intrinsics tracking used (see :func:`.camera.calibrate`), ``K_source``.
        table: ``(T, 4, 4)`` with T = 0 or 1: the table's ``T_cam_world``, ``table_inliers (T,)``.
        hand_frames: ``(D,)`` frame of each hand detection, ``hand_right (D,)`` its side,
            ``hand_score (D,)``, ``hand_xy (D, 21, 2)``, ``hand_metric (D, 21, 3)``.
        hands_every: Hand detection ran on every n-th frame.
        back_frames: Measurements made by tracking a part back from where it was found again.
        seconds: Wall time of the pass; ``hand_seconds`` of it spent in MediaPipe;
            ``cpu_seconds`` the process CPU time it used (all threads).
    """

    K: F64
    K_source: str
    calibration_warning: str
    T_cam_part: F64
    measured: npt.NDArray[np.bool_]
    inliers: F64
    error_px: F64
    table: F64
    table_inliers: F64
    hand_frames: npt.NDArray[np.int64]
    hand_right: npt.NDArray[np.bool_]
    hand_score: F64
    hand_xy: F64
    hand_metric: F64
    hands_every: int
    back_frames: int
    seconds: float
    hand_seconds: float
    cpu_seconds: float

    @property
    def frames(self) -> int:
        return len(self.T_cam_part)

    def detections(self) -> list[list[HandDetection]]:
        """Hand detections grouped per detection step (frame ``k * hands_every``)."""
        steps = (self.frames - 1) // self.hands_every + 1
        out: list[list[HandDetection]] = [[] for _ in range(steps)]
        for f, r, s, xy, m in zip(
            self.hand_frames,
            self.hand_right,
            self.hand_score,
            self.hand_xy,
            self.hand_metric,
            strict=True,
        ):
            out[int(f) // self.hands_every].append(
                HandDetection("right" if r else "left", float(s), xy, m)
            )
        return out

    def save(self, path: Path, key: str) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        arrays = {k: np.asarray(v) for k, v in self.__dict__.items()}
        np.savez_compressed(tmp, key=np.array(key), **arrays)  # pyright: ignore[reportArgumentType]
        tmp.replace(path)

    @staticmethod
    def load(path: Path, key: str) -> RawTrack | None:
        try:
            with np.load(path) as f:
                if str(f["key"]) != key:
                    return None
                fields = {k: f[k] for k in RawTrack.__dataclass_fields__}
        except (FileNotFoundError, KeyError, ValueError, OSError):
            return None
        fields["hands_every"] = int(fields["hands_every"])
        fields["back_frames"] = int(fields["back_frames"])
        fields["K_source"] = str(fields["K_source"])
        fields["calibration_warning"] = str(fields["calibration_warning"])
        fields["seconds"] = float(fields["seconds"])
        fields["hand_seconds"] = float(fields["hand_seconds"])
        fields["cpu_seconds"] = float(fields["cpu_seconds"])
        return RawTrack(**fields)


def raw_key(video: Path, assets_digest: str, K: F64, hands_every: int, max_hands: int) -> str:
    """Cache key: the video bytes, the assets, the intrinsics and the pass's own knobs."""
    h = hashlib.sha256(RAW_VERSION.encode())
    with video.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    h.update(assets_digest.encode())
    h.update(np.round(K, 6).tobytes())
    h.update(f"{hands_every}:{max_hands}".encode())
    return h.hexdigest()


def raw_pass(
    info: VideoInfo,
    scene: SceneModel,
    K: F64,
    *,
    hands_every: int,
    max_hands: int,
    fit_focal: bool = True,
    settings: TrackerSettings | None = None,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
) -> RawTrack:
    """Decode the video once, tracking every part and detecting hands.

    Raises:
        R2R2RError: on a bad video or when cancelled.
    """
    t0 = time.perf_counter()
    c0 = time.process_time()
    # OpenCV's RANSAC draws from this thread's global RNG: seeded here, the same video gives
    # the same track whatever ran in the process before (it did not: a benchmark's result
    # for one task depended on which tasks it had tracked first).
    cv2.setRNGSeed(RNG_SEED)
    report(progress, "track", 0, max(info.frames, 1), "fitting the demo camera")
    samples = _sample_frames(info, CALIBRATION_FRAMES)
    cal = calibrate(samples, scene, K, fit_focal=fit_focal)
    K = cal.K
    surfaces = load_surfaces(scene)  # shared with the tracks back from a re-find
    tracker = Tracker(scene, K, settings, T_cam_world=cal.table, surfaces=surfaces)
    detector = HandDetector(max_hands=max_hands)
    # MediaPipe runs in its own thread, beside the tracking (its graph releases the GIL):
    # one frame's hands are found while the next frames' parts are tracked.
    hand_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="r2r2r-hands")
    pending: deque[tuple[int, Future[tuple[list[HandDetection], float]]]] = deque()

    def hands_of(bgr: npt.NDArray[np.uint8]) -> tuple[list[HandDetection], float]:
        th = time.perf_counter()
        return detector.detect(bgr), time.perf_counter() - th

    P = len(scene.parts)
    Ts: list[F64] = []
    measured: list[list[bool]] = []
    inl: list[list[float]] = []
    err: list[list[float]] = []
    hand_rows: list[tuple[int, HandDetection]] = []
    hand_s = 0.0

    def collect(ahead: int) -> None:
        """Take the finished hand detections in order, waiting while more than ``ahead`` are queued."""
        nonlocal hand_s
        while pending and (pending[0][1].done() or len(pending) > ahead):
            fh, job = pending.popleft()
            found, dt = job.result()
            hand_rows.extend((fh, d) for d in found)
            hand_s += dt

    total = max(info.frames, 1)
    f = -1
    kept: deque[tuple[int, npt.NDArray[np.uint8], npt.NDArray[np.uint8]]] | None = None
    lost_since: dict[int, int] = {}
    back_frames = 0
    try:
        for f, bgr in enumerate(iter_frames(info)):
            if cancel is not None and cancel.is_set():
                raise R2R2RError("track cancelled; earlier track/ outputs are untouched")
            gray = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
            obs = tracker.step(gray, bgr)
            row = np.tile(np.eye(4), (P, 1, 1))
            for i, o in obs.items():
                if o.T_cam_part is not None:
                    row[i] = o.T_cam_part
            Ts.append(row)
            measured.append([obs[i].T_cam_part is not None for i in range(P)])
            inl.append([float(obs[i].inliers) for i in range(P)])
            err.append([obs[i].error_px for i in range(P)])
            if kept is None:
                kept = deque(maxlen=max(1, (BACK_MAX_MB << 20) // (gray.nbytes + bgr.nbytes)))
            for i in range(P):
                o = obs[i]
                if o.T_cam_part is None:
                    lost_since.setdefault(i, f)
                    continue
                if i not in lost_since or o.inliers < KEY_MIN:
                    continue  # a weak re-find keeps the loss open: a firm one is tracked back
                # Found again: carry it back through the frames it was lost (or weak) in.
                start = lost_since.pop(i)
                frames = [(gray, bgr)] + [(g, b) for k, g, b in reversed(kept) if k >= start]
                back = track_back(
                    scene, K, i, o.T_cam_part, frames, settings, cal.table,
                    skin_like=tracker.tracks[i].skin_like, surfaces=surfaces,
                )  # fmt: skip
                for k, ob in zip(range(f - 1, -1, -1), back, strict=False):
                    assert ob.T_cam_part is not None
                    if measured[k][i] and inl[k][i] >= ob.inliers:
                        continue
                    Ts[k][i] = ob.T_cam_part
                    measured[k][i] = True
                    inl[k][i] = float(ob.inliers)
                    err[k][i] = ob.error_px
                    back_frames += 1
            if lost_since:
                kept.append((f, gray, bgr))
            else:
                kept.clear()
            if f % hands_every == 0:
                pending.append((f, hand_pool.submit(hands_of, bgr)))
            collect(HANDS_AHEAD)
            if f % 10 == 0:
                report(progress, "track", f + 1, total, "tracking parts and hands")
        collect(0)
    finally:
        for _, job in pending:
            job.cancel()
        hand_pool.shutdown(wait=True)
        detector.close()
    F = f + 1
    # Hand detection steps must cover the last frame for interpolation bookkeeping.
    last_step = ((F - 1) // hands_every) * hands_every
    hand_rows = [(fr, d) for fr, d in hand_rows if fr <= last_step]
    return RawTrack(
        K=K,
        K_source=cal.source,
        calibration_warning=cal.warning,
        T_cam_part=np.stack(Ts),
        measured=np.array(measured, dtype=bool),
        inliers=np.array(inl),
        error_px=np.array(err),
        table=cal.table[None] if cal.table is not None else np.zeros((0, 4, 4)),
        table_inliers=np.array(
            [cal.table_inliers] if cal.table is not None else [], dtype=np.float64
        ),
        hand_frames=np.array([fr for fr, _ in hand_rows], dtype=np.int64),
        hand_right=np.array([d.hand == "right" for _, d in hand_rows], dtype=bool),
        hand_score=np.array([d.score for _, d in hand_rows], dtype=np.float64),
        hand_xy=np.array([d.xy for _, d in hand_rows]).reshape(-1, 21, 2),
        hand_metric=np.array([d.metric for _, d in hand_rows]).reshape(-1, 21, 3),
        hands_every=hands_every,
        back_frames=back_frames,
        seconds=time.perf_counter() - t0,
        hand_seconds=hand_s,
        cpu_seconds=time.process_time() - c0,
    )
