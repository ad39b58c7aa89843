"""``r2r2r validate``: check every episode of a dataset, name the bad ones.

The dataset is loaded with ``LeRobotDataset`` (so what a policy would read is
what is checked). Per episode:

- lengths agree: parquet rows, ``frame_index``/``timestamp`` continuity, the
  episode metadata, r2r2r's record and every video's frame count;
- joint positions inside the limits stored at write time;
- the gripper command closed for the whole transport phase;
- the end-effector, recomputed by MuJoCo forward kinematics from the stored
  joints, holds the grasped part rigidly during transport (and matches the stored
  ``observation.eef_pose``);
- no robot geom below the table plane;
- images neither blank nor frozen while the robot moves (in the camera's view, when the
  episode records the camera's pose).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import R2R2RError
from ..geometry import compose, invert, rotation_angle_deg, transform_points
from . import _sidecar as sc
from ._lerobot import open_dataset
from .kinematics import ForwardKinematics, RobotKinematics

TRANSPORT = 2


@dataclass(frozen=True)
class Tolerances:
    """What counts as a failure.

    Attributes:
        joint_limit: Allowed excursion beyond a joint limit (rad or m).
        follow_m: Allowed drift of the grasped part relative to the end-effector (m).
        follow_deg: Same, rotation (degrees).
        fk_m: Allowed gap between the stored end-effector pose and forward kinematics (m).
        table_m: Allowed depth of a robot geom below the table plane (m).
        gripper_closed: Gripper command at or above which the gripper counts as closed.
        blank_std: A frame whose pixel standard deviation is below this is blank.
        frozen_diff: Mean absolute change (grey levels) from the frame ``frozen_lag_s``
            earlier below which a frame counts as unchanged. A lag, not the previous frame:
            a codec may repeat a frame when the change between neighbours is tiny (slow
            motion, small images), while a stuck renderer repeats it for good.
        frozen_lag_s: That lag (s).
        frozen_fraction: Images are frozen when more than this fraction of the frames in
            which the robot moves are unchanged (in view of the camera, when the episode
            records the camera's pose).
        moved_m: How far a robot body must move over ``frozen_lag_s`` to count as moving
            in view.
    """

    joint_limit: float = 1e-3
    follow_m: float = 0.005
    follow_deg: float = 3.0
    fk_m: float = 0.002
    table_m: float = 0.002
    gripper_closed: float = 0.5
    blank_std: float = 1.0
    frozen_diff: float = 0.2
    frozen_lag_s: float = 0.2
    frozen_fraction: float = 0.5
    moved_m: float = 0.002


@dataclass(frozen=True)
class EpisodeCheck:
    """The verdict on one episode.

    Attributes:
        episode_index: LeRobot episode index.
        index: r2r2r episode index (the plan's), -1 when unknown.
        length: Frames, as the episode metadata says.
        problems: One line per failed check; empty when the episode is good.
        metrics: Measured worst cases (mm, degrees, ...), for the table.
    """

    episode_index: int
    index: int
    length: int
    problems: tuple[str, ...]
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class ValidationReport:
    """All episodes' verdicts plus dataset-level problems and skipped checks."""

    root: Path
    episodes: tuple[EpisodeCheck, ...]
    problems: tuple[str, ...]
    skipped: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems and all(e.ok for e in self.episodes)

    @property
    def bad_episodes(self) -> list[int]:
        return [e.episode_index for e in self.episodes if not e.ok]

    def table(self) -> str:
        """A plain-text table: one row per episode, then the problems of the bad ones."""
        cols = [
            ("episode", lambda e: str(e.episode_index)),
            ("index", lambda e: str(e.index)),
            ("frames", lambda e: str(e.length)),
            ("limit_mrad", lambda e: _fmt(e.metrics.get("limit_excess", np.nan) * 1e3)),
            ("follow_mm", lambda e: _fmt(e.metrics.get("follow_m", np.nan) * 1e3)),
            ("follow_deg", lambda e: _fmt(e.metrics.get("follow_deg", np.nan))),
            ("table_mm", lambda e: _fmt(e.metrics.get("table_m", np.nan) * 1e3)),
            ("img_std", lambda e: _fmt(e.metrics.get("image_std", np.nan))),
            (
                "physics",
                lambda e: {1.0: "ok", 0.0: "fail"}.get(e.metrics.get("physics_ok", np.nan), "-"),
            ),
            ("result", lambda e: "ok" if e.ok else "FAIL"),
        ]
        rows = [[name for name, _ in cols]] + [[f(e) for _, f in cols] for e in self.episodes]
        widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
        lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
        for e in self.episodes:
            for p in e.problems:
                lines.append(f"episode {e.episode_index}: {p}")
        lines += [f"dataset: {p}" for p in self.problems]
        lines += [f"skipped: {s}" for s in self.skipped]
        bad = self.bad_episodes
        lines.append(
            f"{len(self.episodes) - len(bad)}/{len(self.episodes)} episodes pass"
            + (f"; bad episodes: {', '.join(map(str, bad))}" if bad else "")
        )
        return "\n".join(lines)


def _fmt(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.2f}"


def _runs(mask: np.ndarray) -> str:
    """``"3-5, 9"``: the frame ranges where ``mask`` holds."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return ""
    parts, start, prev = [], idx[0], idx[0]
    for i in idx[1:]:
        if i != prev + 1:
            parts.append(f"{start}-{prev}" if prev > start else f"{start}")
            start = i
        prev = i
    parts.append(f"{start}-{prev}" if prev > start else f"{start}")
    return ", ".join(parts)


def validate_dataset(
    root: Path | str,
    *,
    tolerances: Tolerances | None = None,
    images: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> ValidationReport:
    """Check every episode of the LeRobot dataset at ``root``.

    Raises:
        R2R2RError: when ``root`` is not a LeRobot dataset LeRobot can load.
    """
    tol = tolerances or Tolerances()
    root = Path(root).expanduser().resolve()
    if not (root / "meta" / "info.json").is_file():
        raise R2R2RError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    try:
        ds = open_dataset(root)
    except Exception as exc:
        raise R2R2RError(f"LeRobot cannot load {root}: {type(exc).__name__}: {exc}") from exc
    meta = ds.meta
    fps = float(meta.fps)
    record = sc.read_dataset_record(root)
    records = {r.episode_index: r for r in sc.read_episode_records(root)}
    problems: list[str] = []
    skipped: list[str] = []
    if record is None:
        skipped.append("no meta/r2r2r.json: joint limits, grasp and kinematics checks")

    cols = _columns(ds)
    fk = _forward_kinematics(record, skipped)
    eps_meta = meta.episodes
    n = int(meta.total_episodes)
    if eps_meta is None or len(eps_meta) != n:
        problems.append(
            f"info.json says {n} episodes, the episode metadata has {0 if eps_meta is None else len(eps_meta)}"
        )
    if record is not None and len(records) != n:
        problems.append(f"r2r2r_episodes.jsonl has {len(records)} records for {n} episodes")
    if len(cols["episode_index"]) != int(meta.total_frames):
        problems.append(
            f"info.json says {meta.total_frames} frames, the data has {len(cols['episode_index'])}"
        )

    checks = []
    ep_rows = eps_meta.to_list() if eps_meta is not None else []
    for i, em in enumerate(ep_rows):
        checks.append(
            _check_episode(
                ds, em, cols, record, records.get(int(em["episode_index"])), fk, fps, tol, images
            )
        )
        if progress is not None:
            progress(i + 1, len(ep_rows))
    return ValidationReport(root, tuple(checks), tuple(problems), tuple(skipped))


def _columns(ds: Any) -> dict[str, np.ndarray]:
    hf = ds.hf_dataset.with_format("numpy")
    wanted = [
        c
        for c in hf.column_names
        if c
        in (
            "episode_index",
            "frame_index",
            "timestamp",
            "index",
            "observation.state",
            "observation.eef_pose",
            "r2r2r.part_poses",
            "r2r2r.phase",
            "r2r2r.gripper",
        )
    ]
    table = hf.select_columns(wanted)[:]
    return {k: np.asarray(v) for k, v in table.items()}


def _forward_kinematics(
    record: sc.DatasetRecord | None, skipped: list[str]
) -> ForwardKinematics | None:
    if record is None:
        return None
    if record.kinematics is None:
        skipped.append("no robot model stored: forward-kinematics and table checks")
        return None
    try:
        return ForwardKinematics(
            RobotKinematics.from_json(record.kinematics), tuple(record.joint_names)
        )
    except (FileNotFoundError, ValueError) as exc:
        skipped.append(f"robot model unavailable ({exc}): forward-kinematics and table checks")
        return None


def _check_episode(
    ds: Any,
    em: dict[str, Any],
    cols: dict[str, np.ndarray],
    record: sc.DatasetRecord | None,
    er: sc.EpisodeRecord | None,
    fk: ForwardKinematics | None,
    fps: float,
    tol: Tolerances,
    images: bool,
) -> EpisodeCheck:
    e = int(em["episode_index"])
    length = int(em["length"])
    problems: list[str] = []
    metrics: dict[str, float] = {}
    rows = np.flatnonzero(cols["episode_index"] == e)
    order = np.argsort(cols["frame_index"][rows], kind="stable")
    rows = rows[order]
    fi = cols["frame_index"][rows]

    # Lengths agree.
    if len(rows) != length:
        problems.append(f"{len(rows)} data rows but the episode metadata says {length} frames")
    if len(fi) and not np.array_equal(fi, np.arange(len(fi))):
        missing = np.setdiff1d(np.arange(int(fi.max()) + 1), fi)
        problems.append(
            f"frame_index not continuous (missing {_runs(np.isin(np.arange(int(fi.max()) + 1), missing)) or 'none'})"
        )
    ts = cols["timestamp"][rows]
    if len(ts) and np.abs(ts - fi / fps).max() > 1e-3:
        problems.append("timestamps do not match frame_index / fps")
    span = int(em["dataset_to_index"]) - int(em["dataset_from_index"])
    if span != length:
        problems.append(f"the episode metadata spans {span} frames but its length is {length}")
    if er is not None and er.length != length:
        problems.append(f"r2r2r record says {er.length} frames, the dataset {length}")

    state = cols["observation.state"][rows].astype(np.float64)
    phase = cols["r2r2r.phase"][rows].reshape(-1) if "r2r2r.phase" in cols else None
    grip = cols["r2r2r.gripper"][rows].reshape(len(rows), -1) if "r2r2r.gripper" in cols else None
    transport = phase == TRANSPORT if phase is not None else np.zeros(len(rows), bool)

    # Joint limits.
    if record is not None and record.joint_limits is not None and len(rows):
        excess = np.zeros_like(state)
        for j, lim in enumerate(record.joint_limits):
            if lim is not None:
                lo = -np.inf if lim[0] is None else lim[0]
                hi = np.inf if lim[1] is None else lim[1]
                excess[:, j] = np.maximum(lo - state[:, j], state[:, j] - hi).clip(min=0.0)
        metrics["limit_excess"] = float(excess.max())
        for j in np.flatnonzero(excess.max(axis=0) > tol.joint_limit):
            frames = _runs(excess[:, j] > tol.joint_limit)
            problems.append(
                f"joint {record.joint_names[j]} beyond its limit by {excess[:, j].max():.4f} at frames {frames}"
            )

    # Gripper closed during transport.
    if grip is not None and transport.any():
        opened = transport & (grip.min(axis=1) < tol.gripper_closed)
        if opened.any():
            problems.append(f"gripper open during transport at frames {_runs(opened)}")

    # End-effector holds the grasped part; FK matches the stored pose; table clearance.
    if fk is not None and len(rows):
        eef_fk = fk.eef_poses(state)
        if "observation.eef_pose" in cols:
            stored = cols["observation.eef_pose"][rows].astype(np.float64).reshape(len(rows), -1, 7)
            gap = np.linalg.norm(stored[..., 4:] - eef_fk[..., 4:], axis=-1).max()
            metrics["fk_m"] = float(gap)
            if gap > tol.fk_m:
                problems.append(f"stored eef pose is {gap * 1e3:.1f} mm from forward kinematics")
        if transport.any() and "r2r2r.part_poses" in cols and record is not None:
            parts = cols["r2r2r.part_poses"][rows].astype(np.float64).reshape(len(rows), -1, 7)
            _check_follow(parts, eef_fk, transport, record, er, tol, problems, metrics)
        clearance = fk.table_clearance(state)
        metrics["table_m"] = float(clearance.min())
        below = clearance < -tol.table_m
        if below.any():
            problems.append(
                f"robot {-clearance.min() * 1e3:.1f} mm inside the table at frames {_runs(below)}"
            )

    # The optional physics check's verdict, when generate ran it (informative, not a failure).
    if er is not None and er.physics is not None:
        metrics["physics_ok"] = 1.0 if er.physics.get("ok") else 0.0

    # Images.
    if images and len(rows):
        views = {} if fk is None or er is None else _robot_in_view(fk, state, er, record, fps, tol)
        _check_images(ds, em, length, state, fps, tol, problems, metrics, views)
    return EpisodeCheck(e, -1 if er is None else er.index, length, tuple(problems), metrics)


def _check_follow(
    parts: np.ndarray,
    eef: np.ndarray,
    transport: np.ndarray,
    record: sc.DatasetRecord,
    er: sc.EpisodeRecord | None,
    tol: Tolerances,
    problems: list[str],
    metrics: dict[str, float],
) -> None:
    """The grasped part keeps its pose relative to the end-effector through transport."""
    idx = np.flatnonzero(transport)
    worst_m, worst_deg = 0.0, 0.0
    for e in range(eef.shape[1]):
        name = er.grasped[e] if er is not None and e < len(er.grasped) else None
        if name is None:
            # Not recorded: the part that moves most during transport.
            motion = np.linalg.norm(parts[idx[-1], :, 4:] - parts[idx[0], :, 4:], axis=-1)
            p = int(np.argmax(motion))
        elif name in record.part_ids:
            p = record.part_ids.index(name)
        else:
            continue
        rel = compose(invert(eef[idx, e]), parts[idx, p])
        d_m = np.linalg.norm(rel[:, 4:] - rel[0, 4:], axis=-1)
        d_deg = rotation_angle_deg(rel[:, :4], rel[0, :4])
        worst_m, worst_deg = max(worst_m, float(d_m.max())), max(worst_deg, float(d_deg.max()))
        slip = (d_m > tol.follow_m) | (d_deg > tol.follow_deg)
        if slip.any():
            problems.append(
                f"part {record.part_ids[p]} drifts {d_m.max() * 1e3:.1f} mm / {d_deg.max():.1f} deg from the "
                f"end-effector during transport (frames {_runs(np.isin(np.arange(len(transport)), idx[slip]))})"
            )
    metrics["follow_m"], metrics["follow_deg"] = worst_m, worst_deg


def _robot_in_view(
    fk: ForwardKinematics,
    state: np.ndarray,
    er: sc.EpisodeRecord,
    record: sc.DatasetRecord | None,
    fps: float,
    tol: Tolerances,
) -> dict[str, np.ndarray]:
    """Per exterior camera whose pose was recorded: ``(T,)`` frames where the robot visibly moves.

    A frame counts when a robot body origin that moved more than ``moved_m`` over the last
    ``frozen_lag_s`` projects inside the image, in front of the camera. A camera that does
    not see the arm (a cabinet between them) rightly shows no change while it moves.
    """
    cams = er.randomisation.get("cameras", {}) if isinstance(er.randomisation, dict) else {}
    if record is None or not cams:
        return {}
    lag = max(1, round(tol.frozen_lag_s * fps))
    xyz = fk.body_positions(state)  # (T, B, 3)
    moved = np.zeros(xyz.shape[:2], bool)
    moved[lag:] = np.linalg.norm(xyz[lag:] - xyz[:-lag], axis=-1) > tol.moved_m
    w, h = record.width, record.height
    out = {}
    for name, cam in cams.items():
        if "T_world_cam" not in cam or "fovy_deg" not in cam:
            continue
        T = np.asarray(cam["T_world_cam"], dtype=np.float64)
        p = transform_points(invert(T), xyz)  # camera frame, OpenCV axes
        f = 0.5 * h / np.tan(np.radians(cam["fovy_deg"]) / 2)
        with np.errstate(all="ignore"):
            u = f * p[..., 0] / p[..., 2] + 0.5 * w
            v = f * p[..., 1] / p[..., 2] + 0.5 * h
        inside = (p[..., 2] > 0.02) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        out[name] = (inside & moved).any(axis=1)
    return out


def _check_images(
    ds: Any,
    em: dict[str, Any],
    length: int,
    state: np.ndarray,
    fps: float,
    tol: Tolerances,
    problems: list[str],
    metrics: dict[str, float],
    views: dict[str, np.ndarray],
) -> None:
    """Blank and frozen frames; ``views`` (:func:`_robot_in_view`) narrows "the robot moves"."""
    from lerobot.datasets.video_utils import decode_video_frames, get_safe_default_video_backend

    meta = ds.meta
    moving = np.zeros(len(state), bool)
    if len(state) > 1:
        moving[1:] = np.abs(np.diff(state, axis=0)).max(axis=1) > 1e-3
    worst_std = np.inf
    for key in meta.camera_keys:
        cam = key.removeprefix("observation.images.")
        if key in meta.video_keys:
            path = ds.root / meta.get_video_file_path(int(em["episode_index"]), key)
            start = float(em[f"videos/{key}/from_timestamp"])
            stop = float(em[f"videos/{key}/to_timestamp"])
            n_video = round((stop - start) * fps)
            if n_video != length:
                problems.append(f"camera {cam}: video holds {n_video} frames for {length}")
            try:
                frames = decode_video_frames(
                    path,
                    [start + i / fps for i in range(min(length, n_video))],
                    ds.tolerance_s,
                    get_safe_default_video_backend(),
                    return_uint8=True,
                )
            except Exception as exc:
                problems.append(f"camera {cam}: frames cannot be decoded ({type(exc).__name__})")
                continue
            imgs = frames.numpy().astype(np.float32)  # (T, C, H, W)
        else:
            frm = int(em["dataset_from_index"])
            imgs = np.stack([np.asarray(ds[frm + i][key]) * 255.0 for i in range(length)]).astype(
                np.float32
            )
        std = imgs.reshape(len(imgs), -1).std(axis=1)
        worst_std = min(worst_std, float(std.min()))
        blank = std < tol.blank_std
        if blank.any():
            problems.append(f"camera {cam}: blank frames {_runs(blank)}")
        n = min(len(imgs), len(moving))
        lag = max(1, round(tol.frozen_lag_s * fps))
        if n > lag:
            diff = np.abs(imgs[lag:n] - imgs[: n - lag]).mean(axis=(1, 2, 3))
            still = np.zeros(n, bool)
            still[lag:] = diff < tol.frozen_diff
            mv = (moving & views[cam] if cam in views else moving)[:n]
            if mv.sum() >= 2 and (still & mv).sum() > tol.frozen_fraction * mv.sum():
                problems.append(
                    f"camera {cam}: images frozen while the robot moves (frames {_runs(still & mv)})"
                )
    metrics["image_std"] = worst_std
