"""Stream rendered episodes into a LeRobot v3.0 dataset with LeRobot's own writer.

The dataset is built in ``<task>/dataset.partial/`` and swapped into
``<task>/dataset/`` by :meth:`DatasetWriter.close`, so a failed or interrupted
run never damages an earlier complete dataset. At a checkpoint the LeRobot
session is finalized and the folder's state committed (see ``_sidecar``); a run
killed at any point and reopened with ``resume=True`` rolls back to the last
commit and continues, so it holds exactly the episodes it reports in
:meth:`DatasetWriter.done_episodes`.

How often: every ``checkpoint_every`` episodes when that is given; by default
after every episode while commits are cheap. A commit costs more as the dataset
grows (LeRobot's resume reloads the metadata of every session so far, and each
session starts new files: about 0.2 s at 10 sessions, 1.7 s at 200 here), so by
default a commit waits until the last one's cost is at most ``COMMIT_SHARE`` of
the time since it. Either way at most ``checkpoint_seconds`` of work is ever
uncommitted.

Features (``docs/formats.md`` "dataset/"): ``observation.state`` (joint
positions, gripper joints included), ``action`` (see :mod:`.action`),
``observation.eef_pose`` (wxyz_xyz per end-effector, table frame),
``observation.images.<camera>`` (video), and privileged per-frame values that
policies ignore: ``r2r2r.part_poses``, ``r2r2r.phase``, ``r2r2r.gripper``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from ..errors import R2R2RError
from ..task import Workspace
from . import _sidecar as sc
from ._lerobot import encoder_settings, lerobot_dataset_class, repo_id_for, rgb_encoder
from .action import (
    action_names,
    compute_actions,
    eef_pose_names,
    gripper_joint_names,
    gripper_matrix,
    gripper_names,
)
from .episode import DatasetSpec, RenderedEpisode
from .kinematics import joint_limits_from_mjcf
from .physics import PhysicsResult

if TYPE_CHECKING:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

COMMIT_SHARE = 0.02
"""By default, the most of the writing time that commits may take."""
VIDEO_FILE_MB = 2
"""Where a camera's video file ends and the next begins (LeRobot's default is 200 MB).

LeRobot appends each episode by rewriting the file it joins (a remux of every packet):
measured here at 224x224, 20 ms a camera at 3 MB, 50 ms at 9 MB, 110 ms at 22 MB, so with
large files appending would soon cost more than encoding. 2 MB is about 3.5 episodes of
180 frames a camera at 224x224; going from 4 MB to 2 MB cut the writer's CPU per episode in
``benchmarks/generate.py`` from 0.246-0.263 s to 0.232-0.235 s."""
PARTIAL = "dataset.partial"
OLD = "dataset.old"
POSE_NAMES = ("qw", "qx", "qy", "qz", "x", "y", "z")
TRANSPORT = 2


@dataclass(frozen=True)
class WriterStats:
    """Where the writer's time went in this session.

    Attributes:
        episodes: Episodes written in this session.
        frames: Frames written in this session.
        seconds: Wall time spent inside :meth:`DatasetWriter.write_episode` and
            :meth:`DatasetWriter.close` (frame hand-off, video encoding, parquet,
            metadata, checkpoints).
        cpu_seconds: CPU time of the calling thread in the same calls; the encoding runs
            in that thread, so this is all of the writer's work.
        import_seconds: Of ``cpu_seconds``, importing lerobot (and torch): once per
            process, 0 when it was already imported.
    """

    episodes: int
    frames: int
    seconds: float
    cpu_seconds: float = 0.0
    import_seconds: float = 0.0


def lerobot_features(spec: DatasetSpec) -> dict[str, dict[str, Any]]:
    """The LeRobot feature dict for ``spec`` (``spec.part_ids`` must be known)."""
    image = {
        "dtype": "video" if spec.use_videos else "image",
        "shape": (spec.height, spec.width, 3),
        "names": ["height", "width", "channels"],
    }
    feats: dict[str, dict[str, Any]] = {
        "observation.state": {
            "dtype": "float32",
            "shape": (len(spec.joint_names),),
            "names": list(spec.joint_names),
        },
        "action": {
            "dtype": "float32",
            "shape": (len(action_names(spec)),),
            "names": action_names(spec),
        },
        "observation.eef_pose": {
            "dtype": "float32",
            "shape": (7 * spec.n_eef,),
            "names": eef_pose_names(spec.n_eef),
        },
    }
    for cam in spec.cameras:
        feats[f"observation.images.{cam}"] = dict(image)
    if spec.part_ids:
        feats["r2r2r.part_poses"] = {
            "dtype": "float32",
            "shape": (7 * len(spec.part_ids),),
            "names": [f"{p}.{c}" for p in spec.part_ids for c in POSE_NAMES],
        }
    feats["r2r2r.phase"] = {"dtype": "int64", "shape": (1,), "names": ["phase"]}
    feats["r2r2r.gripper"] = {
        "dtype": "float32",
        "shape": (spec.n_eef,),
        "names": gripper_names(spec.n_eef),
    }
    return feats


def _bound(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _joint_limits(spec: DatasetSpec) -> list[tuple[float | None, float | None] | None] | None:
    """Per joint ``(lo, hi)``; an infinite bound is stored as None (JSON has no infinity)."""
    if spec.joint_limits is not None:
        out: list[tuple[float | None, float | None] | None] = []
        for lim in spec.joint_limits:
            pair = None if lim is None else (_bound(lim[0]), _bound(lim[1]))
            out.append(None if pair is None or pair == (None, None) else pair)
        return out
    if spec.kinematics is None:
        return None
    return list(joint_limits_from_mjcf(spec.kinematics.mjcf, spec.joint_names) or []) or None


def _record_for(spec: DatasetSpec) -> sc.DatasetRecord:
    return sc.DatasetRecord(
        robot=spec.robot,
        fps=round(spec.fps),
        cameras=list(spec.cameras),
        height=spec.height,
        width=spec.width,
        joint_names=list(spec.joint_names),
        joint_limits=_joint_limits(spec),
        gripper_joints=list(gripper_joint_names(spec)),
        n_eef=spec.n_eef,
        part_ids=list(spec.part_ids),
        action=spec.action,
        action_names=action_names(spec),
        kinematics=None if spec.kinematics is None else spec.kinematics.to_json(),
        video_codec=spec.video_codec,
        video_encoder=encoder_settings(spec.video_codec),
    )


_SCHEMA_FIELDS = (
    "robot",
    "fps",
    "cameras",
    "height",
    "width",
    "joint_names",
    "n_eef",
    "action",
    "action_names",
    "video_codec",
    "video_encoder",
)


def _check_compatible(stored: sc.DatasetRecord, spec: DatasetSpec) -> None:
    want = _record_for(replace(spec, kinematics=None, joint_limits=None))
    diffs = [f for f in _SCHEMA_FIELDS if getattr(stored, f) != getattr(want, f)]
    if spec.part_ids and stored.part_ids != list(spec.part_ids):
        diffs.append("part_ids")
    if diffs:
        raise R2R2RError(
            f"the dataset being resumed was written with other settings ({', '.join(diffs)}); "
            "run generate again without resuming to start over"
        )


def _copy_for_append(src: Path, dst: Path) -> None:
    """Copy a complete dataset to append to it: hard links for files LeRobot never rewrites."""
    dst.mkdir(parents=True)
    for top in sc.APPEND_ONLY:
        if (src / top).is_dir():
            shutil.copytree(src / top, dst / top, copy_function=_link_or_copy)
    for f in (src / "meta").iterdir():
        if f.is_file():
            shutil.copy2(f, dst / "meta" / f.name)
        elif f.name != "episodes":
            shutil.copytree(f, dst / "meta" / f.name)


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


class DatasetWriter:
    """Writes one task's dataset; open with :meth:`open`, finish with :meth:`close`.

    Not thread-safe: call it from one thread (the generate engine's collector).
    """

    def __init__(
        self,
        ws: Workspace,
        spec: DatasetSpec,
        records: list[sc.EpisodeRecord],
        *,
        created: bool,
        checkpoint_every: int | None,
        checkpoint_seconds: float,
    ) -> None:
        self.ws = ws
        self.spec = spec
        self.root = ws.root / PARTIAL
        self._records = records
        self._committed = len(records)
        self._done = {r.index for r in records}
        self._created = created
        self._ds: LeRobotDataset | None = None
        self._checkpoint_every = checkpoint_every
        self._checkpoint_seconds = checkpoint_seconds
        self._last_checkpoint = time.monotonic()
        self._commit_cost = 0.0  # the last commit: finalize + the next session's resume
        self._closed = False
        self._episodes = 0
        self._frames = 0
        self._seconds = 0.0
        self._cpu_seconds = 0.0
        self._import_seconds = 0.0
        self._cache = ws.cache_dir / "hf-datasets"
        shutil.rmtree(self._cache, ignore_errors=True)

    # ------------------------------------------------------------------ opening

    @classmethod
    def open(
        cls,
        ws: Workspace,
        spec: DatasetSpec,
        *,
        resume: bool,
        checkpoint_every: int | None = None,
        checkpoint_seconds: float = 60.0,
    ) -> DatasetWriter:
        """Start (or, with ``resume``, continue) the dataset of ``ws``.

        ``checkpoint_every`` commits every that many episodes (1: after each, whatever
        it costs); None commits as often as ``COMMIT_SHARE`` allows (see the module's
        docstring). ``checkpoint_seconds`` bounds the uncommitted work in both cases.

        ``resume`` continues an interrupted run in ``dataset.partial/`` (rolled back
        to its last checkpoint) or appends to the complete ``dataset/``; without it,
        any partial run is discarded and a new dataset is started (``dataset/`` stays
        untouched until :meth:`close`).

        Raises:
            R2R2RError: when the dataset to resume has another schema or is damaged.
        """
        partial, final = ws.root / PARTIAL, ws.dataset_dir
        shutil.rmtree(ws.root / OLD, ignore_errors=True)
        records: list[sc.EpisodeRecord] = []
        created = False
        if resume and not partial.is_dir() and sc.read_checkpoint(final) is not None:
            _copy_for_append(final, partial)
        if resume and partial.is_dir():
            try:
                restored = sc.restore_checkpoint(partial)
            except sc.DamagedDataset as exc:
                raise R2R2RError(
                    f"cannot resume {partial}: {exc}; run generate again without resuming"
                ) from exc
            stored = sc.read_dataset_record(partial)
            if restored is not None and restored[0].episodes > 0 and stored is not None:
                _check_compatible(stored, spec)
                if not spec.part_ids:
                    spec = replace(spec, part_ids=tuple(stored.part_ids))
                records, created = restored[1], True
        if not created:
            shutil.rmtree(partial, ignore_errors=True)
        return cls(
            ws,
            spec,
            records,
            created=created,
            checkpoint_every=None if checkpoint_every is None else max(1, checkpoint_every),
            checkpoint_seconds=checkpoint_seconds,
        )

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        elif not self._closed:
            # Keep what was written for a resumed run; leave dataset/ as it was.
            with contextlib.suppress(Exception):
                self.close(publish=False)

    # ------------------------------------------------------------------ queries

    def done_episodes(self) -> set[int]:
        """Episode indices (``RenderedEpisode.index``) already in the dataset.

        After :meth:`open` these are the committed ones; episodes written since are
        included too (they are committed at the next checkpoint or :meth:`close`).
        """
        return set(self._done)

    @property
    def stats(self) -> WriterStats:
        return WriterStats(
            self._episodes, self._frames, self._seconds, self._cpu_seconds, self._import_seconds
        )

    # ------------------------------------------------------------------ writing

    def _session(self, ep: RenderedEpisode) -> LeRobotDataset:
        if self._ds is not None:
            return self._ds
        cpu = time.thread_time()
        cls = lerobot_dataset_class()
        self._import_seconds += time.thread_time() - cpu
        kwargs: dict[str, Any] = {
            # Encoded an episode at a time by r2r2r's encoder (``_episode_video``).
            "streaming_encoding": True,
            # One codec thread: the render workers already fill the cores.
            "encoder_threads": 1,
            "rgb_encoder": rgb_encoder(self.spec.video_codec),
        }
        repo_id = repo_id_for(self.ws.root.name)
        if not self._created:
            self.root.parent.mkdir(parents=True, exist_ok=True)
            self._ds = cls.create(
                repo_id,
                fps=round(self.spec.fps),
                features=lerobot_features(self.spec),
                root=self.root,
                robot_type=self.spec.robot,
                use_videos=self.spec.use_videos,
                **kwargs,
            )
            self._ds.meta.update_chunk_settings(video_files_size_in_mb=VIDEO_FILE_MB)
            sc.write_dataset_record(self.root, _record_for(self.spec))
            self._created = True
        else:
            start = time.perf_counter()
            with _datasets_cache(self._cache):
                self._ds = cls.resume(repo_id, root=self.root, **kwargs)
            self._commit_cost += time.perf_counter() - start
        return self._ds

    def write_episode(self, ep: RenderedEpisode, *, physics: PhysicsResult | None = None) -> None:
        """Append one episode (all its frames) to the dataset.

        ``physics`` (from :func:`pipeline.export.physics.check_rendered_episode`) is kept in
        the episode's record.

        Raises:
            ValueError: when the episode does not fit the spec or is already written.
        """
        if self._closed:
            raise ValueError("the dataset writer is closed")
        if ep.index in self._done:
            raise ValueError(f"episode {ep.index} is already in the dataset")
        if not ep.task:
            raise ValueError(f"episode {ep.index} has no task instruction")
        start, cpu = time.perf_counter(), time.thread_time()
        if not self.spec.part_ids:
            self.spec = replace(self.spec, part_ids=tuple(ep.part_ids))
        ep.check(self.spec)
        frames = self._frames_of(ep)
        ds = self._session(ep)
        try:
            for frame in frames:
                ds.add_frame(frame)
            ds.save_episode()
        except BaseException:
            self._abandon_session()
            raise
        record = self._record_of(ep, len(self._records))
        if physics is not None:
            record.physics = physics.to_json()
        self._records.append(record)
        self._done.add(ep.index)
        self._episodes += 1
        self._frames += ep.length
        if self._commit_due():
            self.checkpoint()
        self._seconds += time.perf_counter() - start
        self._cpu_seconds += time.thread_time() - cpu

    def _commit_due(self) -> bool:
        pending = len(self._records) - self._committed
        since = time.monotonic() - self._last_checkpoint
        if pending == 0:
            return False
        if since >= self._checkpoint_seconds:
            return True
        if self._checkpoint_every is not None:
            return pending >= self._checkpoint_every
        return since * COMMIT_SHARE >= self._commit_cost

    def _frames_of(self, ep: RenderedEpisode) -> list[dict[str, Any]]:
        spec = self.spec
        t = ep.length
        actions = compute_actions(spec, ep)
        qpos = np.asarray(ep.qpos, dtype=np.float32)
        eef = np.asarray(ep.T_world_eef, dtype=np.float32).reshape(t, -1)
        parts = np.asarray(ep.T_world_part, dtype=np.float32).reshape(t, -1)
        grip = gripper_matrix(ep, spec.n_eef)
        phase = self._phase_of(ep)
        frames = []
        for i in range(t):
            frame: dict[str, Any] = {
                "observation.state": qpos[i],
                "action": actions[i],
                "observation.eef_pose": eef[i],
                "r2r2r.phase": phase[i : i + 1],
                "r2r2r.gripper": grip[i],
                "task": ep.task,
            }
            if spec.part_ids:
                frame["r2r2r.part_poses"] = parts[i]
            for cam in spec.cameras:
                frame[f"observation.images.{cam}"] = ep.images[cam][i]
            frames.append(frame)
        return frames

    @staticmethod
    def _phase_of(ep: RenderedEpisode) -> np.ndarray:
        if ep.phase is not None:
            return np.asarray(ep.phase, dtype=np.int64)
        closed = np.asarray(ep.gripper).reshape(ep.length, -1).max(axis=1) >= 0.5
        return np.where(closed, TRANSPORT, 0).astype(np.int64)

    def _record_of(self, ep: RenderedEpisode, episode_index: int) -> sc.EpisodeRecord:
        return sc.EpisodeRecord(
            episode_index=episode_index,
            index=ep.index,
            seed=ep.seed,
            length=ep.length,
            task=ep.task,
            source_demo=ep.source_demo,
            grasped=list(ep.grasped),
            randomisation=_jsonable(ep.randomisation),
            phase_source="plan" if ep.phase is not None else "gripper",
        )

    def _abandon_session(self) -> None:
        """Drop the open LeRobot session and everything it wrote since the last checkpoint."""
        ds, self._ds = self._ds, None
        if ds is not None and ds.writer is not None:
            with contextlib.suppress(Exception):
                ds.writer.cancel_pending_videos()
            # Stop LeRobot's __del__ safety net from flushing the abandoned session later.
            ds._is_finalized = True
            ds.writer._finalized = True
            ds.meta._finalized = True
            with contextlib.suppress(Exception):
                ds.writer.close_writer()
            writer = getattr(ds.meta, "_pq_writer", None)
            if writer is not None:
                with contextlib.suppress(Exception):
                    writer.close()
                ds.meta._pq_writer = None
            ds.meta._metadata_buffer = []
        del ds
        lost = self._records[self._committed :]
        self._records = self._records[: self._committed]
        self._done -= {r.index for r in lost}
        if sc.read_checkpoint(self.root) is not None:
            sc.restore_checkpoint(self.root)
        else:
            shutil.rmtree(self.root, ignore_errors=True)
            self._created = False

    # ------------------------------------------------------------------ committing

    def checkpoint(self, *, closed: bool = False) -> None:
        """Finalize the open LeRobot session and commit the folder's state (crash-safe point)."""
        start = time.perf_counter()
        if self._ds is not None:
            ds, self._ds = self._ds, None
            try:
                ds.finalize()
            except BaseException:
                self._ds = ds
                self._abandon_session()
                raise
        # The closed session's metadata cache is dead weight; the next resume builds its own.
        shutil.rmtree(self._cache, ignore_errors=True)
        if self._created:
            sc.write_checkpoint(self.root, self._records, closed=closed)
        self._committed = len(self._records)
        self._last_checkpoint = time.monotonic()
        self._commit_cost = time.perf_counter() - start

    def close(self, *, publish: bool = True) -> Path | None:
        """Finalize the dataset; with ``publish`` swap it into ``<task>/dataset/``.

        Returns the dataset folder (None when nothing was written). Write other
        files into ``dataset/`` (the stage manifest) only after this returns.
        """
        if self._closed:
            return None
        start, cpu = time.perf_counter(), time.thread_time()
        self.checkpoint(closed=True)
        self._closed = True
        if not publish:
            self._seconds += time.perf_counter() - start
            self._cpu_seconds += time.thread_time() - cpu
            return self.root if self._created else None
        if not self._records:
            shutil.rmtree(self.root, ignore_errors=True)
            return None
        final, old = self.ws.dataset_dir, self.ws.root / OLD
        if final.exists():
            shutil.rmtree(old, ignore_errors=True)
            os.replace(final, old)
        os.replace(self.root, final)
        shutil.rmtree(old, ignore_errors=True)
        self._seconds += time.perf_counter() - start
        self._cpu_seconds += time.thread_time() - cpu
        return final


@contextlib.contextmanager
def _datasets_cache(path: Path) -> Iterator[None]:
    """Point Hugging Face ``datasets``' cache at ``path`` while LeRobot reloads metadata.

    ``LeRobotDataset.resume`` (run at every checkpoint) loads ``meta/episodes`` through
    ``Dataset.from_parquet``, which leaves an Arrow copy of it in the global cache
    (``~/.cache/huggingface/datasets``) each time: one more, and larger, per checkpoint,
    never removed. Here they go to the task's ``cache/`` and are removed at the next
    checkpoint.
    """
    import datasets.config

    before = datasets.config.HF_DATASETS_CACHE
    datasets.config.HF_DATASETS_CACHE = path
    try:
        yield
    finally:
        datasets.config.HF_DATASETS_CACHE = before


def _jsonable(value: Any) -> Any:
    """Numpy scalars and arrays inside a randomisation dict as plain JSON values."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
