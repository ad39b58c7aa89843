"""The generation engine: episodes split into shards, rendered by workers, written in order.

Workers are local processes (``multiprocessing`` spawn context, one renderer each) or Ray
tasks (``ray="auto"`` or a cluster address); either way a worker keeps its renderer
between shards, and returns rendered episodes (uint8 frames) to this process, which
writes them through the sink in episode order. An episode's content depends only on
its seed, so it is the same whichever worker renders it and however many there are.

Progress (episodes done, demos per minute, ETA) goes to a :data:`ProgressFn`; a
``threading.Event`` cancels cleanly: workers stop at the next frame, nothing half-done is
written, and every episode already written stays.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import hashlib
import math
import multiprocessing as mp
import os
import pickle
import resource
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..errors import R2R2RError
from ..export import DatasetSpec, RenderedEpisode
from ..export.physics import PhysicsResult, check_rendered_episode
from ..progress import ProgressFn, report
from ..render import EpisodeRenderer, RenderCancelled, RendererConfig, load_plan
from ._frames import SharedFrames, discard, share, taken
from ._pool import close_pool

STAGE = "generate"
MAX_WORKER_CRASHES = 2
"""Pools restarted after a worker died before the run gives up."""
SHUTDOWN_GRACE_S = 60.0
"""Seconds a local worker gets to exit at the end of a run before it is killed (a worker
stops at its next frame once the run ends; building a renderer on a slow host takes a few)."""


class EpisodeSink(Protocol):
    """Where finished episodes go (``pipeline.export.DatasetWriter`` is one).

    With a physics check, ``write_episode`` is also given ``physics=<PhysicsResult>``.
    """

    def done_episodes(self) -> set[int]: ...

    def write_episode(self, ep: RenderedEpisode) -> None: ...


@dataclass(frozen=True, eq=False)
class PhysicsCheck:
    """The optional physics replay, run by the workers on each episode they render.

    Attributes:
        spec: The dataset schema (its ``kinematics`` gives the robot model).
        meshes: Part id -> ``(vertices, faces)`` grasp mesh in the part frame.
    """

    spec: DatasetSpec
    meshes: dict[str, tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to render: the plan's index, its seed and its plan file."""

    index: int
    seed: int
    plan: str


@dataclass(frozen=True)
class ShardResult:
    """What a worker sends back for one shard.

    Attributes:
        episodes: The rendered episodes, in shard order.
        physics: The physics check of each episode (None when not asked for).
        render_seconds: Wall time the worker spent on the shard (loading plans, rendering).
        setup_seconds: Time spent building the scene and renderer (0 when reused).
        render_cpu_seconds: The worker's CPU time over the same span as ``render_seconds``
            (set-up, process start and imports excluded).
        peak_rss_bytes: The worker process's peak resident memory so far.
        pid: The worker's process id.
        frames: From a local worker, where each episode's frames wait in shared memory
            (its ``images`` are then empty); empty from a Ray task, whose results carry them.
    """

    episodes: tuple[RenderedEpisode, ...]
    physics: tuple[PhysicsResult | None, ...]
    render_seconds: float
    setup_seconds: float
    peak_rss_bytes: int
    pid: int
    frames: tuple[SharedFrames | None, ...] = ()
    render_cpu_seconds: float = 0.0

    def shared(self) -> tuple[SharedFrames | None, ...]:
        """``frames``, or None per episode when the frames travel in ``episodes``."""
        return self.frames or tuple(None for _ in self.episodes)

    def discard(self) -> None:
        """Remove the shared frames of episodes that will not be written."""
        for frames in self.frames:
            discard(frames)


@dataclass(frozen=True)
class EngineResult:
    """Summary of one engine run.

    Attributes:
        written: Episode indices written in this run, in order.
        skipped: Indices the sink already had (kept from an earlier run).
        cancelled: True when the cancel event stopped the run early.
        seconds: Wall time of the run.
        render_seconds: Worker time summed over shards (excluding scene set-up).
        render_cpu_seconds: Worker CPU time summed over shards (the same span).
        setup_seconds: Worker scene set-up time summed over workers.
        write_seconds: Time this process spent inside ``sink.write_episode``.
        frames: Frames written.
        peak_rss_bytes: Highest peak resident memory of any worker.
        workers: Worker processes that rendered at least one shard.
        physics_passed: Episodes that passed the physics check (None when not run).
        restarts: Worker pools restarted after a worker died.
    """

    written: tuple[int, ...]
    skipped: tuple[int, ...]
    cancelled: bool
    seconds: float
    render_seconds: float
    setup_seconds: float
    write_seconds: float
    frames: int
    peak_rss_bytes: int
    workers: int
    physics_passed: int | None = None
    restarts: int = 0
    render_cpu_seconds: float = 0.0

    @property
    def demos_per_minute(self) -> float:
        """Episodes written per minute of wall time."""
        return 60.0 * len(self.written) / self.seconds if self.seconds > 0 else 0.0


# --------------------------------------------------------------------------- worker side


@dataclass(frozen=True)
class _SharedFlag:
    """Reads a ``RawValue`` byte set by the parent: True once the run is to stop."""

    raw: Any

    def __call__(self) -> bool:
        return bool(self.raw.value)


_RENDERER: tuple[str, EpisodeRenderer] | None = None
_CANCEL: _SharedFlag | None = None
_SHARE_FRAMES = False
"""True in a local pool's workers: frames go back through shared memory (:mod:`._frames`)."""


def _config_key(config: RendererConfig) -> str:
    return hashlib.sha256(pickle.dumps(config)).hexdigest()


def _init_worker(cancel_flag: Any, lp_threads: int | None) -> None:
    """Process-pool initializer: the shared cancel flag and the rasteriser's thread count.

    The flag is a lock-free shared byte (``RawValue``), not a ``multiprocessing.Event``: a
    worker killed while it held an Event's lock (it checks the flag every frame) would leave
    every other reader, the parent's ``set`` included, blocked on that lock for good.
    """
    global _CANCEL, _SHARE_FRAMES
    _CANCEL = _SharedFlag(cancel_flag)
    _SHARE_FRAMES = True
    os.environ.setdefault("MUJOCO_GL", "egl")
    if lp_threads is not None:
        os.environ.setdefault("LP_NUM_THREADS", str(lp_threads))


def _renderer_for(config: RendererConfig) -> tuple[EpisodeRenderer, float]:
    global _RENDERER
    key = _config_key(config)
    if _RENDERER is not None and _RENDERER[0] == key:
        return _RENDERER[1], 0.0
    start = time.perf_counter()
    if _RENDERER is not None:
        _RENDERER[1].close()
        _RENDERER = None
    renderer = EpisodeRenderer(config)
    _RENDERER = (key, renderer)
    return renderer, time.perf_counter() - start


def render_shard(
    config: RendererConfig,
    jobs: Sequence[EpisodeJob],
    cancel: Callable[[], bool] | None = None,
    physics: PhysicsCheck | None = None,
) -> ShardResult:
    """Render a shard of episodes in this process (the worker's entry point).

    Raises:
        RenderCancelled: when ``cancel`` (or the pool's shared cancel flag) says stop.
    """
    if cancel is None and _CANCEL is not None:
        cancel = _CANCEL
    renderer, setup = _renderer_for(config)
    start, cpu = time.perf_counter(), time.process_time()
    episodes = tuple(
        renderer.render(load_plan(Path(job.plan)), seed=job.seed, cancel=cancel) for job in jobs
    )
    checks: tuple[PhysicsResult | None, ...] = tuple(None for _ in episodes)
    if physics is not None:
        checks = tuple(check_rendered_episode(ep, physics.spec, physics.meshes) for ep in episodes)
    frames: tuple[SharedFrames | None, ...] = ()
    if _SHARE_FRAMES and episodes:
        moved = [share(ep) for ep in episodes]
        episodes = tuple(ep for ep, _ in moved)
        frames = tuple(f for _, f in moved)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return ShardResult(
        episodes, checks, time.perf_counter() - start, setup, int(peak), os.getpid(), frames,
        time.process_time() - cpu,
    )  # fmt: skip


def _ray_render_shard(
    config: RendererConfig, jobs: Sequence[EpisodeJob], physics: PhysicsCheck | None
) -> ShardResult:
    os.environ.setdefault("MUJOCO_GL", "egl")
    # A task holds one CPU: rasterise in the task's own thread (llvmpipe would take them all).
    os.environ.setdefault("LP_NUM_THREADS", "0")
    return render_shard(config, jobs, physics=physics)


# --------------------------------------------------------------------------- parent side


def shard_jobs(
    jobs: Sequence[EpisodeJob], workers: int, shard_size: int | None = None
) -> list[list[EpisodeJob]]:
    """Split jobs into contiguous shards: small enough to balance the load and keep memory low."""
    if shard_size is None:
        shard_size = max(1, min(4, math.ceil(len(jobs) / max(1, 8 * workers))))
    return [list(jobs[i : i + shard_size]) for i in range(0, len(jobs), shard_size)]


def _format_eta(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    m, s = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class _Collector:
    """Reorders finished shards and writes episodes to the sink in job order."""

    def __init__(
        self,
        jobs: Sequence[EpisodeJob],
        sink: EpisodeSink,
        progress: ProgressFn | None,
        already: int,
        total: int,
    ) -> None:
        self.order = [j.index for j in jobs]
        self.pos = 0
        self.ready: dict[
            int, tuple[RenderedEpisode, PhysicsResult | None, SharedFrames | None]
        ] = {}
        self.physics_passed = 0
        self.sink = sink
        self.progress = progress
        self.already = already
        self.total = total
        self.written: list[int] = []
        self.write_seconds = 0.0
        self.frames = 0
        self.start = time.perf_counter()

    def add(self, result: ShardResult) -> None:
        for ep, check, frames in zip(result.episodes, result.physics, result.shared(), strict=True):
            self.ready[ep.index] = (ep, check, frames)
        while self.pos < len(self.order) and self.order[self.pos] in self.ready:
            ep, check, frames = self.ready.pop(self.order[self.pos])
            t0 = time.perf_counter()
            with taken(ep, frames) as full:
                if check is None:
                    self.sink.write_episode(full)
                else:
                    self.sink.write_episode(full, physics=check)  # type: ignore[call-arg]
                    self.physics_passed += int(check.ok)
            self.write_seconds += time.perf_counter() - t0
            self.frames += ep.length
            self.written.append(ep.index)
            self.pos += 1
            self.report()

    def discard(self) -> None:
        """Remove the shared frames of episodes still waiting for an earlier one."""
        for _, _, frames in self.ready.values():
            discard(frames)
        self.ready.clear()

    def report(self, message: str | None = None) -> None:
        elapsed = time.perf_counter() - self.start
        n = len(self.written)
        rate = 60.0 * n / elapsed if elapsed > 0 and n else 0.0
        left = len(self.order) - n
        eta = 60.0 * left / rate if rate > 0 else math.inf
        text = message or f"{rate:.1f} demos/min, ETA {_format_eta(eta)}"
        report(self.progress, STAGE, self.already + n, self.total, text)


@dataclass
class _Stats:
    render: float = 0.0
    render_cpu: float = 0.0
    setup: float = 0.0
    peak: int = 0
    restarts: int = 0

    def add(self, r: ShardResult, pids: set[int]) -> None:
        self.render += r.render_seconds
        self.render_cpu += r.render_cpu_seconds
        self.setup += r.setup_seconds
        self.peak = max(self.peak, r.peak_rss_bytes)
        pids.add(r.pid)


def run_episodes(
    config: RendererConfig,
    jobs: Sequence[EpisodeJob],
    sink: EpisodeSink,
    *,
    workers: int = 1,
    ray: str | None = None,
    shard_size: int | None = None,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    physics: PhysicsCheck | None = None,
) -> EngineResult:
    """Render ``jobs`` and write them to ``sink`` in order, skipping those it already has.

    Args:
        config: The renderer every worker builds (once).
        jobs: Episodes in the order they are to be written.
        sink: Receives each finished episode (``done_episodes`` says what to skip).
        workers: Local worker processes (ignored with ``ray``: Ray schedules the tasks).
        ray: None for local processes; ``"auto"`` joins a running Ray cluster or starts a
            local one; else a cluster address.
        shard_size: Episodes per shard (default: a few per worker, at most 4).
        progress: Receives ``generate`` progress events (episodes done of all episodes).
        cancel: Set it to stop; episodes written so far stay, nothing partial is written.
        physics: Replay each episode with contacts in the workers (``generate.physics_check``).
    """
    start = time.perf_counter()
    done = sink.done_episodes()
    skipped = tuple(j.index for j in jobs if j.index in done)
    todo = [j for j in jobs if j.index not in done]
    collector = _Collector(todo, sink, progress, len(skipped), len(jobs))
    collector.report("starting workers" if todo else "nothing to do")
    stats, pids = _Stats(), set[int]()
    cancelled = False
    if todo:
        shards = shard_jobs(todo, workers, shard_size)
        run = _run_ray if ray is not None else _run_local
        cancelled = run(
            config, shards, collector, stats, pids,
            workers=workers, address=ray, cancel=cancel, physics=physics,
        )  # fmt: skip
    return EngineResult(
        written=tuple(collector.written),
        skipped=skipped,
        cancelled=cancelled,
        seconds=time.perf_counter() - start,
        render_seconds=stats.render,
        setup_seconds=stats.setup,
        write_seconds=collector.write_seconds,
        frames=collector.frames,
        peak_rss_bytes=stats.peak,
        workers=len(pids),
        physics_passed=collector.physics_passed if physics is not None else None,
        restarts=stats.restarts,
        render_cpu_seconds=stats.render_cpu,
    )


def _lp_threads(workers: int) -> int:
    """llvmpipe's rasteriser threads per worker: the worker's share of the cores.

    0 (a worker per core or more) rasterises in the worker's own thread: measured about 7%
    faster at 224x224 than one extra rasteriser thread, which only hands the work over.
    """
    share = (os.cpu_count() or 1) // max(1, workers)
    return share if share > 1 else 0


def _discard_finished(futures: dict[cf.Future[ShardResult], int]) -> None:
    """Free the shared frames of shards that finished but will not be written."""
    for fut in futures:
        if fut.done() and not fut.cancelled() and fut.exception() is None:
            fut.result().discard()


def _run_local(
    config: RendererConfig,
    shards: list[list[EpisodeJob]],
    collector: _Collector,
    stats: _Stats,
    pids: set[int],
    *,
    workers: int,
    address: str | None,
    cancel: threading.Event | None,
    physics: PhysicsCheck | None,
) -> bool:
    """Local worker processes; returns True when cancelled.

    A worker that dies (killed, out of memory, a driver fault) takes its pool with it; the
    shards it was rendering are rendered again by a new pool (episodes are deterministic),
    up to :data:`MAX_WORKER_CRASHES` times.
    """
    del address
    os.environ.setdefault("MUJOCO_GL", "egl")
    ctx = mp.get_context("spawn")
    stop = ctx.RawValue(ctypes.c_bool, False)
    workers = max(1, min(workers, len(shards)))

    def start() -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_init_worker, initargs=(stop, _lp_threads(workers))
        )

    pool = start()
    todo = deque(range(len(shards)))
    pending: dict[cf.Future[ShardResult], int] = {}
    finished: dict[int, ShardResult] = {}
    next_done = crashes = 0
    cancelled = False
    try:
        while next_done < len(shards):
            if cancel is not None and cancel.is_set():
                cancelled = True
                break
            broken = False
            while todo and len(pending) < 2 * workers:
                try:
                    fut = pool.submit(render_shard, config, shards[todo[0]], None, physics)
                except cf.process.BrokenProcessPool:  # a worker died while it had no shard
                    broken = True
                    break
                pending[fut] = todo.popleft()
            ready, _ = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            for fut in ready:
                if isinstance(fut.exception(), cf.process.BrokenProcessPool):
                    broken = True
                    continue
                k = pending.pop(fut)
                result = fut.result()  # a worker's own error (bad plan file...) ends the run
                stats.add(result, pids)
                finished[k] = result
            if broken:
                crashes += 1
                if crashes > MAX_WORKER_CRASHES:
                    raise R2R2RError(
                        f"render workers died {crashes} times (out of memory or a graphics driver fault); "
                        "lower generate.workers and run again (finished episodes are kept)"
                    )
                stats.restarts += 1
                lost = sorted(pending.values())
                _discard_finished(pending)  # finished just now, but rendered again with the rest
                pending.clear()
                close_pool(pool, 0.0)  # the survivors' shards are rendered again too
                pool = start()
                todo = deque(lost + list(todo))
            while next_done in finished:
                collector.add(finished.pop(next_done))
                next_done += 1
    except RenderCancelled:
        cancelled = True
    finally:
        stop.value = True
        close_pool(pool, SHUTDOWN_GRACE_S)
        # Episodes rendered but not written (cancelled, or an error): free their frames.
        _discard_finished(pending)
        for result in finished.values():
            result.discard()
        collector.discard()
    if cancelled:
        collector.report("cancelled")
    return cancelled


def _ray_init(address: str, workers: int) -> None:
    import ray

    if ray.is_initialized():
        return
    env = {"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}}
    for key in ("MENAGERIE_ROOT", "LP_NUM_THREADS"):
        if key in os.environ:
            env["env_vars"][key] = os.environ[key]
    try:
        if address == "auto":
            try:
                ray.init(address="auto", runtime_env=env, log_to_driver=False)
            except ConnectionError:
                ray.init(num_cpus=max(1, workers), runtime_env=env, log_to_driver=False)
        else:
            ray.init(address=address, runtime_env=env, log_to_driver=False)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise R2R2RError(
            f"cannot reach Ray at '{address}' ({exc}); start the cluster or use --ray auto"
        ) from None


def _run_ray(
    config: RendererConfig,
    shards: list[list[EpisodeJob]],
    collector: _Collector,
    stats: _Stats,
    pids: set[int],
    *,
    workers: int,
    address: str | None,
    cancel: threading.Event | None,
    physics: PhysicsCheck | None,
) -> bool:
    """Ray tasks (one CPU each); returns True when cancelled."""
    import ray

    _ray_init(address or "auto", workers)
    task = ray.remote(num_cpus=1, max_retries=2)(_ray_render_shard)
    in_flight = max(2, 2 * int(ray.cluster_resources().get("CPU", workers)))
    config_ref = ray.put(config)
    physics_ref = ray.put(physics)
    pending: dict[Any, int] = {}
    finished: dict[int, ShardResult] = {}
    next_shard = next_done = 0
    cancelled = False
    try:
        while next_done < len(shards):
            if cancel is not None and cancel.is_set():
                cancelled = True
                break
            while next_shard < len(shards) and len(pending) < in_flight:
                pending[task.remote(config_ref, shards[next_shard], physics_ref)] = next_shard
                next_shard += 1
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
            for ref in ready:
                k = pending.pop(ref)
                result: ShardResult = ray.get(ref)
                stats.add(result, pids)
                finished[k] = result
            while next_done in finished:
                collector.add(finished.pop(next_done))
                next_done += 1
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
    if cancelled:
        collector.report("cancelled")
    return cancelled
