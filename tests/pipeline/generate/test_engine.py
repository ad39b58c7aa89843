"""The engine: order, determinism across worker counts, skipping, progress, cancel, Ray."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from pipeline.export import RenderedEpisode
from pipeline.generate import EpisodeJob, run_episodes, shard_jobs
from pipeline.progress import ProgressEvent
from pipeline.render import RendererConfig, episode_seed, load_plan, plan_files, scene_config
from pipeline.task import Workspace

from ..render._fixture import make_workspace


def _segments() -> set[str]:
    """The shared-memory segments on this machine (``multiprocessing`` names them psm_*)."""
    from pathlib import Path

    return {p.name for p in Path("/dev/shm").glob("psm_*")}


class MemorySink:
    """Keeps episodes in memory, in the order they were written."""

    def __init__(self, done: set[int] | None = None) -> None:
        self.episodes: list[RenderedEpisode] = []
        self._done = set(done or ())

    def done_episodes(self) -> set[int]:
        return set(self._done)

    def write_episode(self, ep: RenderedEpisode) -> None:
        assert ep.index not in self._done
        self.episodes.append(ep)
        self._done.add(ep.index)


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return make_workspace(
        tmp_path_factory.mktemp("engine") / "task", episodes=5, frames=8, size=32, rejected=(2,)
    )


@pytest.fixture(scope="module")
def config(ws: Workspace) -> RendererConfig:
    task = ws.load()
    first = load_plan(next(iter(plan_files(ws.plans_dir).values())))
    return RendererConfig(
        scene_config(ws, task, first), task.render.randomisation, task.instruction
    )


@pytest.fixture(scope="module")
def jobs(ws: Workspace) -> list[EpisodeJob]:
    return [EpisodeJob(i, episode_seed(7, i), str(p)) for i, p in plan_files(ws.plans_dir).items()]


@pytest.fixture(scope="module")
def one_worker(config: RendererConfig, jobs: list[EpisodeJob]) -> MemorySink:
    sink = MemorySink()
    run_episodes(config, jobs, sink, workers=1, shard_size=1)
    return sink


def test_shards_cover_every_job_once_in_order(jobs: list[EpisodeJob]) -> None:
    for workers in (1, 2, 8):
        for size in (None, 1, 3):
            shards = shard_jobs(jobs, workers, size)
            assert [j for s in shards for j in s] == jobs
            assert all(1 <= len(s) <= 4 for s in shards)


@pytest.mark.slow
def test_episodes_are_written_in_order_and_identical_for_any_worker_count(
    config: RendererConfig, jobs: list[EpisodeJob], one_worker: MemorySink
) -> None:
    events: list[ProgressEvent] = []
    two = MemorySink()
    result = run_episodes(config, jobs, two, workers=2, shard_size=1, progress=events.append)
    assert [e.index for e in two.episodes] == [0, 1, 3, 4] == list(result.written)
    assert result.workers == 2 and result.frames == 4 * 8 and not result.cancelled
    assert result.peak_rss_bytes > 0 and result.write_seconds >= 0
    for a, b in zip(one_worker.episodes, two.episodes, strict=True):
        assert a.index == b.index and a.seed == b.seed
        assert a.randomisation == b.randomisation
        for cam in a.images:
            assert np.array_equal(a.images[cam], b.images[cam])
        assert np.array_equal(a.qpos, b.qpos)
    done = [e.done for e in events]
    assert done == sorted(done) and done[-1] == 4 and events[-1].total == 4
    assert "demos/min" in events[-1].message and "ETA" in events[-1].message


def test_episodes_already_in_the_sink_are_skipped(
    config: RendererConfig, jobs: list[EpisodeJob], one_worker: MemorySink
) -> None:
    sink = MemorySink(done={0, 1})
    result = run_episodes(config, jobs, sink, workers=1)
    assert result.skipped == (0, 1) and result.written == (3, 4)
    assert np.array_equal(sink.episodes[0].images["demo"], one_worker.episodes[2].images["demo"])


def test_cancel_stops_cleanly_with_whole_episodes_only(
    config: RendererConfig, jobs: list[EpisodeJob]
) -> None:
    cancel = threading.Event()
    sink = MemorySink()

    def on_event(event: ProgressEvent) -> None:
        if event.done >= 1:
            cancel.set()

    before = _segments()
    result = run_episodes(
        config, jobs, sink, workers=1, shard_size=1, progress=on_event, cancel=cancel
    )
    assert result.cancelled
    # Episodes rendered after the cancel leave no shared-memory frames behind.
    assert _segments() - before == set()
    assert 1 <= len(sink.episodes) < len(jobs)
    assert [e.index for e in sink.episodes] == [j.index for j in jobs[: len(sink.episodes)]]
    assert all(e.images["demo"].shape[0] == 8 for e in sink.episodes)


@pytest.mark.slow
def test_a_worker_killed_mid_run_is_replaced_and_its_episodes_rendered_again(
    config: RendererConfig, jobs: list[EpisodeJob], one_worker: MemorySink
) -> None:
    import contextlib
    import os
    import signal

    import psutil

    def _workers() -> list[psutil.Process]:
        out = []
        for p in psutil.Process().children(recursive=True):
            with contextlib.suppress(psutil.Error):  # gone (or a zombie) since the listing
                if p.status() != psutil.STATUS_ZOMBIE and "spawn_main" in " ".join(p.cmdline()):
                    out.append(p)
        return out

    killed: list[int] = []

    def on_event(event: ProgressEvent) -> None:
        if event.done >= 1 and not killed:
            # A worker of this run (not a leftover of an earlier test) dies as if out of memory.
            victim = next(p for p in _workers() if p.pid not in earlier)
            killed.append(victim.pid)
            os.kill(victim.pid, signal.SIGKILL)

    sink = MemorySink()
    earlier = {p.pid for p in _workers()}
    # One worker: at the first written episode two shards are still to be submitted, so the
    # kill always costs work, whether it lands mid-shard or while the worker waits for one.
    result = run_episodes(config, jobs, sink, workers=1, shard_size=1, progress=on_event)
    assert killed and not result.cancelled and result.restarts == 1
    assert [p.pid for p in _workers() if p.pid not in earlier] == []  # every pool is closed
    assert [e.index for e in sink.episodes] == [0, 1, 3, 4]
    for a, b in zip(one_worker.episodes, sink.episodes, strict=True):
        assert np.array_equal(a.images["demo"], b.images["demo"])


def test_nothing_to_do_starts_no_worker(config: RendererConfig, jobs: list[EpisodeJob]) -> None:
    result = run_episodes(config, jobs, MemorySink(done={j.index for j in jobs}), workers=2)
    assert result.written == () and result.workers == 0


@pytest.mark.slow
def test_ray_tasks_render_the_same_episodes(
    config: RendererConfig, jobs: list[EpisodeJob], one_worker: MemorySink
) -> None:
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        sink = MemorySink()
        result = run_episodes(config, jobs, sink, ray="auto", shard_size=2)
    finally:
        ray.shutdown()
    assert [e.index for e in sink.episodes] == [0, 1, 3, 4] and not result.cancelled
    for a, b in zip(one_worker.episodes, sink.episodes, strict=True):
        for cam in a.images:
            assert np.array_equal(a.images[cam], b.images[cam])
