"""``r2r2r track``: the demo video to part tracks, hands, grasp events and joints.

Reads ``inputs/demo.mp4``, ``assets/`` (``parts.json``, ``features.npz``,
``cameras.json``, the part meshes) and ``task.track``; writes ``track/``
(``docs/formats.md`` "track/"). The raw per-frame pass is cached in
``cache/track_raw.npz`` so that re-runs after user corrections only redo the
temporal processing.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from itertools import islice
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ..errors import R2R2RError
from ..geometry import as_matrix, from_matrix
from ..progress import ProgressFn, report
from ..task import Task, Workspace, inputs_digest, read_manifest, require_upstream, write_manifest
from ._assets import PartModel, SceneModel, demo_intrinsics, load_scene
from ._parallel import frame_pool, ordered_map
from ._raw import RawTrack, raw_key, raw_pass
from .appearance import (
    Texture,
    drifted,
    hand_mask,
    load_texture,
    pose_scores,
    still_scene,
    usable_pixels,
)
from .articulation import (
    SNAP_DEG,
    Joint,
    box_axes,
    constrain,
    fit_joint,
    joint_values,
    off_hints_deg,
    revolute_about,
)
from .camera import CameraEstimate, estimate_camera
from .carry import carry_losses
from .follow import TrackerSettings
from .hands import (
    INDEX_TIP,
    THUMB_TIP,
    GraspEvent,
    assign_hands,
    course_onset_and_stop,
    lift_hands,
    nearest_part,
    onset_and_stop,
    surface_depth,
)
from .joint_track import JointTrack, most_explaining, track_on_joint
from .motion_split import MovingPiece, NothingMovesError, find_moving_pieces
from .rest import SINK_MAX_M, depth_under_table, hull_points, level_at_rest, settle_on_table
from .smooth import (
    SmoothedTrack,
    confidence,
    low_confidence_segments,
    smooth_track,
)
from .video import VideoInfo, iter_frames, probe_video

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]
STAGE = "track"
MIN_HAND_FRAMES = 0.05  # a hand seen in fewer frames than this fraction counts as never seen
STATIC_DEG = 2.0
STATIC_FRAC = 0.03
JOINT_FIT_FRAC = 0.08  # a joint whose misfit is under this fraction of the child's size drives it
DOUBTFUL_SHARE = 0.25  # a part under the confidence threshold in more frames than this is warned of
CARRIED_CONFIDENCE = 0.45  # posed from the carrying hand: over a gap fill, under the default cut
# At most this where a child is posed off its scan configuration on an axis askew from every
# hint (SNAP_DEG): a small faucet's handle ran 26 deg median off once turned, at 0.6.
ASKEW_CONFIDENCE = 0.3
CONTACT_SHARE = 0.05  # the child's vertices nearest its parent, where a hinge likely is


class TrackWarning(UserWarning):
    """Something the user should know about the track (a fallback was used)."""


@dataclass(frozen=True)
class TrackResult:
    """Summary of one ``track`` run.

    Attributes:
        frames: Frames in the demo.
        parts: Part names, in track order.
        seconds: Wall time of the run.
        fps: Frames per second of the raw pass (0 when it came from the cache).
        missing: Per part, the fraction of frames without a pose (neither measured nor
            carried by the hand).
        carried: Per part, the fraction of frames posed from the hand carrying it.
        mean_confidence: Per part, the mean confidence.
        camera_source: Where ``T_world_cam`` came from (``table``, ``static_parts``, ``first_frame``).
        hand_source: ``hands`` (MediaPipe) or ``motion`` (fallback) per hand.
        low_confidence: Number of low-confidence segments.
        warnings: Sentences for the user.
        cached: Whether the raw pass came from the cache.
        moving_pieces: Pieces of parts that the demo moves on their own (see
            :mod:`.motion_split`); empty when every part moves as one.
        riders: ``(parent, child)`` part names of the ``fixed`` joints: children the demo
            moves only with their parent (see :mod:`.motion_split`).
    """

    frames: int
    parts: tuple[str, ...]
    seconds: float
    fps: float
    missing: dict[str, float]
    mean_confidence: dict[str, float]
    camera_source: str
    hand_source: dict[str, str]
    low_confidence: int
    warnings: tuple[str, ...]
    cached: bool
    moving_pieces: tuple[MovingPiece, ...] = ()
    carried: dict[str, float] = field(default_factory=dict)
    riders: tuple[tuple[str, str], ...] = ()


def _meshes(scene: SceneModel) -> list[tuple[F64, npt.NDArray[np.int64]] | None]:
    import trimesh

    out: list[tuple[F64, npt.NDArray[np.int64]] | None] = []
    for p in scene.parts:
        if p.mesh_path is None:
            out.append(None)
            continue
        try:
            m = trimesh.load(p.mesh_path, force="mesh", process=False)
            out.append((np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)))  # pyright: ignore
        except (ValueError, OSError):
            out.append(None)
    return out


def _drift(
    info: VideoInfo,
    scene: SceneModel,
    raw: RawTrack,
    K: F64,
    kp2d: F64,
    still: npt.NDArray[np.uint8] | None,
) -> dict[int, B]:
    """Per free part, ``(F,)`` measured frames whose pose fails the render-and-compare check
    (``still``: :func:`.appearance.still_scene`).

    A part on a parent is left out: moving out of its parent (a drawer opening) it shows
    surfaces the scan never saw, whose texture is no reference, and its joint holds it.
    """
    textures = {
        p.index: load_texture(p.render_path)
        for p in scene.parts
        if p.render_path is not None and p.parent is None
    }
    textures = {i: t for i, t in textures.items() if t is not None}
    if not textures:
        return {}
    F = raw.frames
    scores = {i: np.full(F, np.nan) for i in textures}
    samples = {i: np.zeros(F, np.int64) for i in textures}
    checked = list(textures)

    def check(item: tuple[int, npt.NDArray[np.uint8]]) -> tuple[int, dict[int, tuple[float, int]]]:
        f, bgr = item
        hand = hand_mask((bgr.shape[0], bgr.shape[1]), kp2d[f]) if kp2d.size else None
        usable = usable_pixels(bgr, hand, still)
        out: dict[int, tuple[float, int]] = {}
        for i in checked:
            if raw.measured[f, i]:
                s, n = pose_scores(bgr, usable, raw.T_cam_part[f, i][None], textures[i], K)
                out[i] = (float(s[0]), int(n[0]))
        return f, out

    todo = (
        (f, bgr)
        for f, bgr in islice(enumerate(iter_frames(info)), F)
        if raw.measured[f, checked].any()
    )
    with frame_pool() as pool:
        for f, found in ordered_map(pool, check, todo):
            for i, (s, n) in found.items():
                scores[i][f], samples[i][f] = s, n
    out = {i: drifted(s, samples[i], raw.measured[:, i]) for i, s in scores.items()}
    return {i: m for i, m in out.items() if m.any()}


def _hulls(meshes: list[tuple[F64, npt.NDArray[np.int64]] | None]) -> list[F64]:
    """Per part, :func:`.rest.hull_points` of its mesh (``(0, 3)`` without one)."""
    return [hull_points(m[0]) if m is not None else np.zeros((0, 3)) for m in meshes]


def _sunk(raw: RawTrack, scene: SceneModel, hulls: list[F64]) -> dict[int, B]:
    """Per free part, ``(F,)`` measured frames whose pose sinks it over SINK_MAX_M into the
    table the calibration placed (none without a table fit).

    A part on a parent is left out, as in :func:`_drift`: its joint holds it, and the mesh of
    a piece carved off its parent is rough underneath (the drawer's dipped 12 mm under the
    table in a track 0.5% of its size off the truth).
    """
    if not len(raw.table):
        return {}
    T_world_cam = np.linalg.inv(raw.table[0])
    out: dict[int, B] = {}
    for p in scene.parts:
        if not len(hulls[p.index]) or p.parent is not None:
            continue
        depth = depth_under_table(T_world_cam @ raw.T_cam_part[:, p.index], hulls[p.index])
        sunk = raw.measured[:, p.index] & (depth > SINK_MAX_M)
        if sunk.any():
            out[p.index] = sunk
    return out


def _joint_follower(
    info: VideoInfo,
    scene: SceneModel,
    T_cam: F64,
    smoothed: list[SmoothedTrack],
    child: PartModel,
    T_pc_scan: F64,
    K: F64,
    kp2d: F64,
    still: npt.NDArray[np.uint8] | None,
    bad: B | None,
) -> Callable[[Joint], JointTrack | None]:
    """A function tracking the child along a revolute joint by its texture, or giving None
    (see :mod:`.joint_track`); frames marked ``bad`` are no evidence. Its texture and its
    contact with the parent are read once, for every joint it is tried on."""
    texture = load_texture(child.render_path) if child.render_path is not None else None
    if texture is None or child.parent is None:
        return lambda joint: None
    parent = scene.parts[child.parent]
    contact = _contact(parent, child, T_pc_scan, texture)
    return lambda joint: track_on_joint(
        lambda: iter_frames(info), T_cam[:, parent.index], smoothed[parent.index].valid, joint,
        T_pc_scan, texture, K, kp2d, child.size, contact, bad, T_cam[:, child.index], still,
    )  # fmt: skip


def _contact(parent: PartModel, child: PartModel, T_pc_scan: F64, texture: Texture) -> F64 | None:
    """``(3,)`` where the child touches the parent (parent frame): the centroid of the child's
    render vertices nearest the parent's (the closest CONTACT_SHARE of them)."""
    from scipy.spatial import KDTree

    other = load_texture(parent.render_path) if parent.render_path is not None else None
    if other is None:
        return None
    pts = texture.vertices @ T_pc_scan[:3, :3].T + T_pc_scan[:3, 3]
    d, _ = KDTree(other.vertices).query(pts)
    near = d <= np.quantile(d, CONTACT_SHARE)
    return pts[near].mean(axis=0)


def _settle(
    scene: SceneModel,
    T_cam: F64,
    T_world_cam: F64,
    hulls: list[F64],
    pins: dict[int, dict[int, F64]],
    parts: set[int],
) -> tuple[dict[int, F64], dict[int, F64]]:
    """Level each free part's rest poses to its scan tilt and slide them onto the table (:mod:`.rest`).

    ``T_cam`` ``(F, P, 4, 4)`` is updated in place; the parts that hang from one move with
    it, and a part that has some keeps its tracked tilt. A part rests outside its motion's
    onset and stop; frames the user pinned are kept as they are.

    Returns:
        Per part settled, the ``(F,)`` slides in metres, and per part levelled, the ``(F,)``
        tilts taken out in degrees (0 where left alone).
    """
    F = len(T_cam)
    T_world = T_world_cam[None, None] @ T_cam
    T_cam_world = np.linalg.inv(T_world_cam)
    out: dict[int, F64] = {}
    levelled: dict[int, F64] = {}
    for p in scene.parts:
        if p.parent is not None or p.index not in parts:
            continue
        rest = np.ones(F, bool)
        motion = onset_and_stop(T_world[:, p.index], p.size)
        if motion is not None:
            rest[motion[0] : motion[1] + 1] = False
        rest[list(pins.get(p.index, {}))] = False
        others = [
            (T_world[:, o.index], hulls[o.index])
            for o in scene.parts
            if o.index != p.index and not _rides_on(scene, o, p.index)
        ]
        # Parts that hang from it (a drawer, a handle) move with it; it keeps its tracked tilt.
        riders = [p.index] + [o.index for o in scene.parts if _rides_on(scene, o, p.index)]
        T_level = T_world[:, p.index]
        if len(riders) == 1:
            T_level, tilt = level_at_rest(
                T_level, p.T_world_part_scan[:3, :3], rest, T_world_cam[:3, 3]
            )
            levelled[p.index] = tilt
        T_new, shift = settle_on_table(
            T_level, T_world_cam[:3, 3], hulls[p.index], p.size, rest, others
        )
        moved = T_new @ np.linalg.inv(T_world[:, p.index])  # (F, 4, 4), world frame
        T_cam[:, riders] = T_cam_world[None, None] @ (moved[:, None] @ T_world[:, riders])
        out[p.index] = shift
    return out, levelled


def _rides_on(scene: SceneModel, part: PartModel, ancestor: int) -> bool:
    """Whether ``part`` hangs (through its parents) from part ``ancestor``."""
    while part.parent is not None:
        if part.parent == ancestor:
            return True
        part = scene.parts[part.parent]
    return False


def _tip_depth(
    kp2d: F64, T_cam: F64, meshes: list[tuple[F64, npt.NDArray[np.int64]] | None], K: F64
) -> F64:
    """``(F, H)`` depth of the part surface under each hand's thumb and index tips (NaN: none)."""
    F, H = kp2d.shape[:2]
    if not kp2d.size:
        return np.full((F, H), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a hand unseen in a frame: NaN
        tips_px = np.nanmean(kp2d[:, :, [THUMB_TIP, INDEX_TIP]], axis=2)
    return surface_depth(tips_px.reshape(-1, 2), T_cam, meshes, K).reshape(F, H)


def _weights(raw: RawTrack, p: int) -> F64:
    n = raw.inliers[:, p]
    return np.where(raw.measured[:, p], 1.0 - np.exp(-n / 25.0), 0.0)


def _is_static(T: F64, size: float) -> bool:
    rel = np.linalg.inv(T[0])[None] @ T
    cos = np.clip((np.trace(rel[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)
    return bool(
        np.degrees(np.arccos(cos)).max() < STATIC_DEG
        and np.linalg.norm(T[:, :3, 3] - T[0, :3, 3], axis=1).max() < STATIC_FRAC * max(size, 0.05)
    )


def _smooth_all(
    raw: RawTrack,
    parts: tuple[PartModel, ...],
    pins: dict[int, dict[int, F64]],
    bad: dict[int, npt.NDArray[np.bool_]],
) -> list[SmoothedTrack]:
    return [
        smooth_track(
            raw.T_cam_part[:, p.index],
            _weights(raw, p.index),
            p.size,
            pins=pins.get(p.index),
            bad=bad.get(p.index),
        )
        for p in parts
    ]


def _user_edits(
    task: Task, scene: SceneModel, F: int, T_cam_world: F64
) -> tuple[dict[int, dict[int, F64]], dict[int, npt.NDArray[np.bool_]]]:
    by_name = {p.name: p.index for p in scene.parts}
    pins: dict[int, dict[int, F64]] = {}
    bad: dict[int, npt.NDArray[np.bool_]] = {}
    for fix in task.track.fixes:
        if fix.part not in by_name:
            raise R2R2RError(
                f"task.track.fixes names part '{fix.part}', which assets/parts.json lacks; one of {', '.join(by_name)}"
            )
        if fix.frame >= F:
            raise R2R2RError(
                f"task.track.fixes: frame {fix.frame} of '{fix.part}' is past the demo's last frame {F - 1}"
            )
        T_wp = as_matrix(np.r_[fix.T_world_part.wxyz, fix.T_world_part.xyz])
        pins.setdefault(by_name[fix.part], {})[fix.frame] = T_cam_world @ T_wp
    for rng in task.track.bad:
        if rng.part not in by_name:
            raise R2R2RError(
                f"task.track.bad names part '{rng.part}', which assets/parts.json lacks; one of {', '.join(by_name)}"
            )
        m = bad.setdefault(by_name[rng.part], np.zeros(F, bool))
        m[rng.frames.start : min(rng.frames.stop, F)] = True
    return pins, bad


def _hand_names(task: Task) -> list[str]:
    """``["left", "right"]`` for a bimanual task; a one-handed demo is the ``right`` hand."""
    return ["left", "right"] if task.bimanual else ["right"]


def _fallback_parts(
    scene: SceneModel, T_world: F64, T_cam: F64, K: F64, names: list[str]
) -> dict[str, int]:
    """Grasped part per hand from motion alone: the part(s) that move most."""
    spans = []
    for p in scene.parts:
        m = onset_and_stop(T_world[:, p.index], p.size)
        if m is not None:
            d = np.linalg.norm(
                T_world[:, p.index, :3, 3] - T_world[0, p.index, :3, 3], axis=1
            ).max()
            spans.append((float(d) + 1e-3, p.index))
    spans.sort(reverse=True)
    if not spans:
        return {}
    if len(names) == 1 or len(spans) == 1:
        return {n: spans[0][1] for n in names}
    # Two hands on two moving parts: the one further left in the image goes to the left
    # hand (a camera that looks the way the person does).
    two = [i for _, i in spans[:2]]
    u = [(K @ T_cam[0, i, :3, 3])[0] / T_cam[0, i, 2, 3] for i in two]
    left = two[int(np.argmin(u))]
    return {"left": left, "right": two[1] if left == two[0] else two[0]}


def _events_for_hand(
    hand: str,
    part: int,
    source: str,
    T_world: F64,
    size: float,
    near: npt.NDArray[np.bool_] | None,
    course: F64 | None = None,
) -> GraspEvent:
    """The hand's grasp event on ``part``: its motion onset and stop, from ``course`` (its
    joint values, see :func:`.hands.course_onset_and_stop`) where it has one that runs from
    rest to rest; without motion, the frames the hand is ``near`` it."""
    F = len(T_world)
    motion = onset_and_stop(T_world, size)
    if motion is not None and course is not None:
        motion = course_onset_and_stop(course) or motion
    if motion is not None:
        g, r = motion
        return GraspEvent(hand, part, g, r, source)
    if near is not None and near.any():
        idx = np.flatnonzero(near)
        return GraspEvent(hand, part, int(idx[0]), int(idx[-1]), source)
    return GraspEvent(hand, part, 0, F - 1, source)


def run_track(
    ws: Workspace,
    *,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    tracker: TrackerSettings | None = None,
    use_cache: bool = True,
) -> TrackResult:
    """Track every part, the hands and the grasps of the demo video; write ``track/``.

    Args:
        ws: The task workspace.
        progress: Progress callback.
        cancel: Set it to stop early (raises R2R2RError; earlier outputs stay).
        tracker: Tracker knobs (tests and benchmarks).
        use_cache: Reuse ``cache/track_raw.npz`` when the video and assets are unchanged.

    Raises:
        R2R2RError: for a missing/unreadable/empty video, assets of another scene (no part
            found), a part never found, or a demo in which nothing moves.
    """
    t_start = time.perf_counter()
    require_upstream(ws, STAGE)
    task = ws.load()
    digest = inputs_digest(ws, STAGE, task)
    info = probe_video(ws.demo_path(task))
    scene = load_scene(ws.assets_dir)
    K = demo_intrinsics(scene, info.width, info.height, task.track.focal_px)
    messages: list[str] = []

    # 1. The raw pass (or its cache).
    max_hands = 2 if task.bimanual else 1
    assets_manifest = read_manifest(ws, "reconstruct") or {}
    key = raw_key(
        info.path, str(assets_manifest.get("digest", "")), K, task.track.hands_every, max_hands
    )
    cache = ws.cache_dir / "track_raw.npz"
    raw = RawTrack.load(cache, key) if use_cache else None
    cached = raw is not None
    if raw is None:
        report(progress, STAGE, 0, max(info.frames, 1), "tracking parts and hands")
        raw = raw_pass(
            info, scene, K, hands_every=task.track.hands_every, max_hands=max_hands,
            fit_focal=task.track.focal_px is None, settings=tracker, progress=progress, cancel=cancel,
        )  # fmt: skip
        raw.save(cache, key)
    K = raw.K
    if raw.calibration_warning:
        messages.append(raw.calibration_warning)
    F = raw.frames
    names = [p.name for p in scene.parts]
    found = np.asarray(raw.measured.any(axis=0), dtype=bool)
    if not found.any():
        raise R2R2RError(
            "none of the reconstructed parts was found in the demo video; is it a video of the scanned scene? "
            "(check inputs/demo.mp4, or re-run reconstruct on the right scan)"
        )
    unfound = [p.index for p in scene.parts if not bool(found[p.index])]
    if unfound:
        messages.append(
            f"part(s) {', '.join(names[i] for i in unfound)} never found in the demo video; they ride on "
            "their parent as in the scan (or stay where the scan saw them) with confidence 0 (film them "
            "in view, or merge/remove them in the reconstruct part edits)"
        )
    report(progress, STAGE, F, F, "smoothing")

    # 2. Temporal processing in the camera frame, the camera in the world, user edits;
    # poses whose texture does not match the frame (drifted onto the hand), or that sink
    # the part into the table, are dropped.
    hand_names = _hand_names(task)
    kp2d, metric, score = assign_hands(raw.detections(), hand_names, raw.hands_every, F)
    meshes = _meshes(scene)
    hulls = _hulls(meshes)
    backdrop = still_scene(iter_frames(info))
    drift = _drift(info, scene, raw, K, kp2d, backdrop)
    sunk = _sunk(raw, scene, hulls)
    dropped: dict[int, B] = {}
    for masks in (drift, sunk):
        for i, m in masks.items():
            dropped[i] = dropped[i] | m if i in dropped else m
    smoothed = _smooth_all(raw, scene.parts, {}, dropped)
    T_cam = np.stack([s.T for s in smoothed], axis=1)
    weight = raw.inliers.mean(axis=0)
    static = {
        p.name: (T_cam[0, p.index], p.T_world_part_scan, float(weight[p.index]))
        for p in scene.parts
        if p.index not in unfound and _is_static(T_cam[:, p.index], p.size)
    }
    first = {
        p.name: (T_cam[0, p.index], p.T_world_part_scan, float(weight[p.index]))
        for p in scene.parts
        if p.index not in unfound
    }
    cam: CameraEstimate = estimate_camera(
        raw.table[0] if len(raw.table) else None,
        float(raw.table_inliers[0]) if len(raw.table_inliers) else 0.0,
        static,
        first,
    )
    if cam.warning:
        messages.append(cam.warning)
    T_cam_world = np.asarray(np.linalg.inv(cam.T_world_cam), dtype=np.float64)
    pins, bad = _user_edits(task, scene, F, T_cam_world)
    if pins or bad:
        for i, m in dropped.items():
            bad[i] = bad[i] | m if i in bad else m
        smoothed = _smooth_all(raw, scene.parts, pins, bad)
        T_cam = np.stack([s.T for s in smoothed], axis=1)
    # A part never found rides on its parent as in the scan (a piece the cut split off a
    # body, a handle too small to find); one without a tracked parent stays where the scan
    # saw it. Either way it has no valid frame and confidence 0.
    tracked = {p.index for p in scene.parts if p.index not in unfound}
    T_rigid = T_cam.copy()  # the same, NaN for the parts with no track at all
    for i in unfound:
        par = scene.parts[i].parent
        if par is not None and par not in unfound:
            T_pc = (
                np.linalg.inv(scene.parts[par].T_world_part_scan) @ scene.parts[i].T_world_part_scan
            )
            T_cam[:, i] = T_rigid[:, i] = T_cam[:, par] @ T_pc
            tracked.add(i)
        else:
            T_cam[:, i] = T_cam_world @ scene.parts[i].T_world_part_scan
            T_rigid[:, i] = np.nan

    # 2a. A part lost under the hand that carries it follows the hand's motion.
    carried = np.zeros((F, len(scene.parts)), bool)
    for p, s in zip(scene.parts, smoothed, strict=True):
        if p.index not in tracked or p.index in unfound:
            continue
        error = raw.error_px[:, p.index].copy()
        inliers = raw.inliers[:, p.index].copy()
        error[list(pins.get(p.index, {}))] = np.inf  # a user's fix is never carried over
        inliers[list(pins.get(p.index, {}))] = np.inf
        T_p, found = carry_losses(
            T_cam[:, p.index], s.valid, p.size, kp2d, K, p.index, up=T_cam_world[:3, 2],
            error_px=error, inliers=inliers,
        )  # fmt: skip
        T_cam[:, p.index] = T_rigid[:, p.index] = T_p
        for span in found:
            carried[span.start : span.stop, p.index] = True

    # 2b. A free part at rest stands on the table: its depth along the camera ray from contact.
    T_unsettled = T_cam.copy()
    settled, levelled = _settle(scene, T_cam, cam.T_world_cam, hulls, pins, tracked - set(unfound))
    # Per part, the camera-frame move that takes its (and its root's) settled pose back: the
    # confidence compares measurements with the track the measurements made, not with the
    # table's correction of their depth and tilt.
    unsettle = {
        p.index: T_unsettled[:, r] @ np.linalg.inv(T_cam[:, r])
        for p in scene.parts
        for r in [scene.root(p.index)]
    }
    T_rigid[:, sorted(tracked)] = T_cam[:, sorted(tracked)]

    # 2c. Pieces the demo moves on their own.
    still = [i for i in sorted(tracked) if _is_static(T_rigid[:, i], scene.parts[i].size)]
    pieces = find_moving_pieces(
        ws.assets_dir, task.reconstruct.cut_scale, task.reconstruct.part_edits, scene, T_rigid,
        info, K, list(zip(raw.hand_frames.tolist(), raw.hand_xy, strict=True)), raw.hands_every,
        still,
    )  # fmt: skip
    if pieces:
        messages.append(
            f"the demo moves {_pieces_text(pieces)} on its own; run 'r2r2r track --split-by-motion' "
            "to make each a part (a 'carve' part edit), or tick 'Split parts by motion' in the app's "
            "track panel"
        )

    # 3. Articulation: a child moving on its parent gets a joint and follows it exactly.
    T_free = T_cam.copy()  # before: what the confidence compares measurements with
    joints: list[tuple[PartModel, PartModel, Joint]] = []
    on_joint: dict[int, JointTrack] = {}  # children tracked along their joint by texture
    rides: dict[int, int] = {}  # children fixed to their parent -> the parent
    askew: dict[int, B] = {}  # children posed on an askew axis -> the frames it decides
    for child in scene.parts:
        if child.parent is None:
            continue
        parent = scene.parts[child.parent]
        T_pc_scan = np.linalg.inv(parent.T_world_part_scan) @ child.T_world_part_scan
        w = np.minimum(_weights(raw, child.index), _weights(raw, parent.index))
        hints = _axis_hints(parent)
        joint = fit_joint(T_cam[:, parent.index], T_cam[:, child.index], T_pc_scan, w, hints)
        along = None
        if joint.type == "revolute" and child.index not in pins:
            follow = _joint_follower(
                info, scene, T_cam, smoothed, child, T_pc_scan, K, kp2d, backdrop,
                bad.get(child.index),
            )  # fmt: skip
            along = follow(joint)
            if hints is not None and off_hints_deg(joint.axis, hints) > SNAP_DEG:
                # Rotations measured under the hand can tilt the fitted axis past every hint:
                # the turns about the hints are tracked too, and the one the texture explains
                # best wins (two of six small faucet scans: the fit 39 and 63 deg off). Each
                # hint is followed both ways: the tilted rotations' share about a hint can turn
                # against the true turn (a small faucet's about the vertical: 20 deg one way
                # where the handle turned 57 the other; followed both ways, 71 -> 2.4 deg p95,
                # for 55% more time on the two scans of eleven that come this way).
                tracks = [along]
                for h in hints:
                    about = revolute_about(
                        T_cam[:, parent.index], T_cam[:, child.index], T_pc_scan, h, w
                    )
                    tracks += [follow(about), follow(replace(about, values=-about.values))]
                along = most_explaining(tracks)
        if along is not None:
            joint = along.joint
            on_joint[child.index] = along
        joints.append((parent, child, joint))
        off_deg = (
            off_hints_deg(joint.axis, hints) if joint.type != "fixed" and hints is not None else 0.0
        )
        if off_deg > SNAP_DEG:
            messages.append(
                f"'{child.name}' {'turns' if joint.type == 'revolute' else 'slides'} on "
                f"'{parent.name}' {'about' if joint.type == 'revolute' else 'along'} an axis "
                f"{off_deg:.0f} deg from the table's normal and the parent's edges, as few joints "
                "do (the hand may have tilted its measured motion): check its track in the "
                "app's Track tab"
            )
        if child.index in pins:
            continue
        if joint.type == "fixed":
            # A piece of its parent (the cut split it off by colour): the parent's track,
            # measured on more of the object, is the better one for both.
            if child.index not in unfound and parent.index not in unfound:
                T_cam[:, child.index] = constrain(T_cam[:, parent.index], joint, T_pc_scan)
                rides[child.index] = parent.index
        elif along is not None or joint.residual < JOINT_FIT_FRAC * child.size:
            T_cam[:, child.index] = constrain(T_cam[:, parent.index], joint, T_pc_scan)
            if off_deg > SNAP_DEG:
                askew[child.index] = joint.moved(child.size)

    riders = [(parent, child) for parent, child, j in joints if j.type == "fixed"]
    if riders:
        messages.append(
            "the demo moves "
            + " and ".join(f"'{c.name}' only with '{p.name}'" for p, c in riders)
            + "; run 'r2r2r track --split-by-motion' to merge each into its parent (a 'merge' "
            "part edit), or tick 'Split parts by motion' in the app's track panel"
        )

    # 4. Confidence against the final track, and the low-confidence segments.
    conf = np.zeros((F, len(scene.parts)), np.float32)
    valid = np.zeros((F, len(scene.parts)), bool)
    low: list[dict[str, object]] = []
    for p, s in zip(scene.parts, smoothed, strict=True):
        # Nor with the joint's correction: a drawer's raw poses sat 4 mm off the slide its
        # track follows, at 1.6 px, and half its frames, all right, read low.
        ref = unsettle[p.index] @ T_free[:, p.index]
        final = SmoothedTrack(
            T=T_cam[:, p.index], valid=s.valid & ~carried[:, p.index], outlier=s.outlier,
            rot_dev_deg=_rot_dev(raw.T_cam_part[:, p.index], ref, raw.measured[:, p.index]),
            trans_dev=_trans_dev(raw.T_cam_part[:, p.index], ref, raw.measured[:, p.index], p.size),
            gap=s.gap,
        )  # fmt: skip
        pinned = np.zeros(F, bool)
        for f in pins.get(p.index, {}):
            pinned[f] = True
        if bad.get(p.index) is not None:
            final = SmoothedTrack(
                final.T,
                final.valid & ~bad[p.index],
                final.outlier,
                final.rot_dev_deg,
                final.trans_dev,
                final.gap,
            )
        conf[:, p.index] = confidence(
            final, raw.inliers[:, p.index], raw.error_px[:, p.index], p.size, pinned
        )
        conf[:, p.index] = np.where(
            carried[:, p.index] & ~final.valid, CARRIED_CONFIDENCE, conf[:, p.index]
        )
        valid[:, p.index] = final.valid | pinned
        if p.index in on_joint:
            along = on_joint[p.index]
            conf[:, p.index], valid[:, p.index] = along.confidence(), along.seen
            if bad.get(p.index) is not None:
                valid[:, p.index] &= ~bad[p.index]
    for c, decides in askew.items():
        conf[decides, c] = np.minimum(conf[decides, c], ASKEW_CONFIDENCE)
    for c, par in rides.items():  # posed wherever, and as surely as, the parent is
        conf[:, c], valid[:, c], carried[:, c] = conf[:, par], valid[:, par], carried[:, par]
        if bad.get(c) is not None:
            valid[:, c] &= ~bad[c]
    for p in scene.parts:
        for a, b in low_confidence_segments(conf[:, p.index], task.track.min_confidence):
            low.append({"part": p.name, "start": a, "stop": b})
        doubtful = float(np.mean(conf[:, p.index] < task.track.min_confidence))
        if doubtful > DOUBTFUL_SHARE:
            messages.append(
                f"part '{p.name}' is tracked with low confidence in {doubtful:.0%} of the frames; "
                "review them in the app's Track tab ('Fix a frame', 'Mark bad frames')"
            )
    T_world = cam.T_world_cam[None, None] @ T_cam

    if all(onset_and_stop(T_world[:, p.index], p.size) is None for p in scene.parts):
        if pieces:
            raise NothingMovesError(
                f"no part moves in the demo video, but it moves {_pieces_text(pieces)} on its own; "
                "run 'r2r2r track --split-by-motion' to make that a part, then it is tracked",
                pieces,
            )
        raise NothingMovesError(
            "no part moves in the demo video; record a demonstration in which the object is moved "
            "(if only a piece of an object moves, a drawer or a handle, cut the parts finer: "
            "task.reconstruct.cut_scale or the app's scale slider, then reconstruct again)",
            (),
        )

    # 5. Hands: keypoints, 3D, grasped part and grasp/release frames.
    with np.errstate(all="ignore"):
        z = _tip_depth(kp2d, T_cam, meshes, K)
    kp3d_cam = lift_hands(kp2d, metric, K, z)
    kp3d = np.einsum("ij,fhkj->fhki", cam.T_world_cam[:3, :3], kp3d_cam) + cam.T_world_cam[:3, 3]
    centroids = T_world[:, :, :3, 3]
    fallback = _fallback_parts(scene, T_world, T_cam, K, hand_names)
    course = {  # each moving child's joint values, whose course gives its grasp events
        c.index: joint_values(
            T_cam[:, p.index],
            T_cam[:, c.index],
            np.linalg.inv(p.T_world_part_scan) @ c.T_world_part_scan,
            j,
        )
        for p, c, j in joints
        if j.type != "fixed"
    }
    events: list[GraspEvent] = []
    hand_source: dict[str, str] = {}
    for h, hand in enumerate(hand_names):
        tips = kp3d[:, h, [THUMB_TIP, INDEX_TIP]]
        seen = np.all(np.isfinite(tips), axis=(1, 2))
        choice = nearest_part(tips, centroids) if seen.mean() >= MIN_HAND_FRAMES else None
        if choice is not None:
            part = choice[0]
            d = np.linalg.norm(tips - centroids[:, None, part], axis=-1).mean(axis=1)
            near = seen & (d < 0.5 * scene.parts[part].size + 0.03)
            events.append(
                _events_for_hand(
                    hand,
                    part,
                    "hands",
                    T_world[:, part],
                    scene.parts[part].size,
                    near,
                    course.get(part),
                )
            )
            hand_source[hand] = "hands"
        elif hand in fallback:
            part = fallback[hand]
            messages.append(
                f"the {hand} hand was not detected in the video; taking the moving part "
                f"'{scene.parts[part].name}' as grasped and its motion onset/stop as grasp/release"
            )
            events.append(
                _events_for_hand(
                    hand,
                    part,
                    "motion",
                    T_world[:, part],
                    scene.parts[part].size,
                    None,
                    course.get(part),
                )
            )
            hand_source[hand] = "motion"
    for m in messages:
        warnings.warn(m, TrackWarning, stacklevel=2)

    # 6. Write track/ into a temp folder next to it, swap it in, manifest last.
    carried &= ~valid
    missing = {
        p.name: float(np.mean(~valid[:, p.index] & ~carried[:, p.index])) for p in scene.parts
    }
    carried_share = {p.name: float(carried[:, p.index].mean()) for p in scene.parts}
    mean_conf = {p.name: float(conf[:, p.index].mean()) for p in scene.parts}
    fps = F / raw.seconds if not cached and raw.seconds > 0 else 0.0
    report_doc = {
        "frames": F,
        "seconds": time.perf_counter() - t_start,
        "raw_pass_seconds": raw.seconds,
        "hand_seconds": raw.hand_seconds,
        "frames_tracked_back": raw.back_frames,
        "cpu_seconds": raw.cpu_seconds,
        "fps": fps,
        "cached_raw_pass": cached,
        "frames_without_pose": {
            p.name: int((~valid[:, p.index] & ~carried[:, p.index]).sum()) for p in scene.parts
        },
        "frames_carried": {p.name: int(carried[:, p.index].sum()) for p in scene.parts},
        "frames_settled": {
            scene.parts[i].name: int(np.count_nonzero(d)) for i, d in sorted(settled.items())
        },
        "settle_median_mm": {
            scene.parts[i].name: float(np.median(np.abs(d[d != 0])) * 1000) if d.any() else 0.0
            for i, d in sorted(settled.items())
        },
        "frames_levelled": {
            scene.parts[i].name: int(np.count_nonzero(d)) for i, d in sorted(levelled.items())
        },
        "level_median_deg": {
            scene.parts[i].name: float(np.median(d[d != 0])) if d.any() else 0.0
            for i, d in sorted(levelled.items())
        },
        "frames_drifted": {
            p.name: int(drift[p.index].sum()) if p.index in drift else 0 for p in scene.parts
        },
        "frames_sunk": {
            p.name: int(sunk[p.index].sum()) if p.index in sunk else 0 for p in scene.parts
        },
        "mean_confidence": mean_conf,
        "camera_source": cam.source,
        "hand_source": hand_source,
        "K": K.tolist(),
        "K_source": raw.K_source,
        "warnings": messages,
        "moving_pieces": [
            {
                "parts": list(m.parts),
                "fraction": m.fraction,
                "score": m.score,
                "points": len(m.points),
            }
            for m in pieces
        ],
    }
    events_doc = {
        "hands": [
            {
                "hand": e.hand,
                "part": names[e.part],
                "grasp_frame": e.grasp_frame,
                "release_frame": e.release_frame,
                "source": e.source,
            }
            for e in events
        ],
        "low_confidence": low,
        "joints": [
            _joint_doc(parent, child, j, T_world[0, parent.index]) for parent, child, j in joints
        ],
    }
    _write_outputs(
        ws,
        {
            "part_ids": np.array([p.id for p in scene.parts], dtype=np.int64),
            "fps": np.float64(info.fps),
            "K": K,
            "T_world_cam": from_matrix(cam.T_world_cam),
            "T_world_part": from_matrix(T_world),
            "T_cam_part": from_matrix(T_cam),
            "confidence": conf,
            "valid": valid,
            "carried": carried,
        },
        {
            "hand_names": np.array(hand_names),
            "keypoints_2d": kp2d.astype(np.float32),
            "keypoints_3d": kp3d.astype(np.float32),
            "score": score.astype(np.float32),
        },
        events_doc,
        report_doc,
    )
    write_manifest(ws, STAGE, digest, frames=F, parts=names, camera_source=cam.source)
    report(progress, STAGE, F, F, "done")
    return TrackResult(
        frames=F,
        parts=tuple(names),
        seconds=time.perf_counter() - t_start,
        fps=fps,
        missing=missing,
        carried=carried_share,
        mean_confidence=mean_conf,
        camera_source=cam.source,
        hand_source=hand_source,
        low_confidence=len(low),
        warnings=tuple(messages),
        cached=cached,
        moving_pieces=tuple(pieces),
        riders=tuple((p.name, c.name) for p, c in riders),
    )


def _pieces_text(pieces: list[MovingPiece]) -> str:
    return " and ".join(
        f"a piece of {'+'.join(m.parts) or 'the scan'} ({m.fraction:.0%} of its object)"
        for m in pieces
    )


def _rot_dev(T_raw: F64, T: F64, measured: npt.NDArray[np.bool_]) -> F64:
    rel = np.swapaxes(T[:, :3, :3], 1, 2) @ T_raw[:, :3, :3]
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return np.where(measured, np.degrees(np.arccos(cos)), np.nan)


def _trans_dev(T_raw: F64, T: F64, measured: npt.NDArray[np.bool_], size: float) -> F64:
    """``(F,)`` metres between the measured and final positions, as far as the image shows them.

    Across the camera ray a move shifts the part's image by its full length; along the ray
    it only scales the image, moving the outline by ``radius / depth`` of it. A monocular
    measurement is weakest there (a model scaled a little off puts the part as much off in
    depth, with no reprojection error), so that share counts scaled.
    """
    d = T_raw[:, :3, 3] - T[:, :3, 3]
    depth = np.maximum(np.linalg.norm(T[:, :3, 3], axis=1), 1e-6)
    along = np.einsum("fi,fi->f", d, T[:, :3, 3]) / depth
    across = np.linalg.norm(d - along[:, None] * T[:, :3, 3] / depth[:, None], axis=1)
    return np.where(measured, np.hypot(across, along * 0.5 * size / depth), np.nan)


def _axis_hints(part: PartModel) -> F64 | None:
    """Likely joint axes of a child of ``part`` (its footprint's edges, the table normal)."""
    if part.mesh_path is None:
        return None
    import trimesh

    mesh = trimesh.load(part.mesh_path, force="mesh", process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) < 3:
        return None
    return box_axes(np.asarray(mesh.vertices), part.T_world_part_scan[:3, :3])


def _joint_doc(
    parent: PartModel, child: PartModel, j: Joint, T_world_parent: F64
) -> dict[str, object]:
    lo, hi = j.range
    return {
        "parent": parent.name,
        "child": child.name,
        "type": j.type,
        "axis_world": (T_world_parent[:3, :3] @ j.axis).tolist(),
        "origin_world": (T_world_parent[:3, :3] @ j.origin + T_world_parent[:3, 3]).tolist(),
        "range": [lo, hi],
        "residual_m": j.residual,
        "axis_source": j.axis_source,
        "values_source": j.values_source,
    }


def _write_outputs(ws: Workspace, track: dict, hands: dict, events: dict, report_doc: dict) -> None:
    final = ws.track_dir
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".track-", dir=final.parent))
    try:
        np.savez_compressed(tmp / "track.npz", **track)
        np.savez_compressed(tmp / "hands.npz", **hands)
        (tmp / "events.json").write_text(json.dumps(events, indent=2, allow_nan=False) + "\n")
        (tmp / "report.json").write_text(json.dumps(report_doc, indent=2, allow_nan=False) + "\n")
        old = final.with_name(f".track-old-{time.time_ns()}")
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
