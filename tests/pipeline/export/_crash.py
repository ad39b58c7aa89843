"""Crash injection for the writer tests: run the writer in a forked child that SIGKILLs itself.

Each kill point wraps one function (LeRobot's or ours) so that the process dies
at that exact moment, as a power cut or ``kill -9`` would leave it.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.export import DatasetSpec, DatasetWriter, RenderedEpisode
from pipeline.export import _sidecar as sidecar
from pipeline.export import writer as writer_module
from pipeline.task import Workspace


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _kill_on_call(owner: Any, name: str, n: int, *, after: bool = False) -> None:
    """Make ``owner.name`` SIGKILL the process on its ``n``-th call (before or after it runs)."""
    original: Callable[..., Any] = getattr(owner, name)
    calls = [0]

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        if calls[0] == n and not after:
            _die()
        out = original(*args, **kwargs)
        if calls[0] == n and after:
            _die()
        return out

    setattr(owner, name, wrapper)


def _install(point: str, frames: int) -> None:
    from lerobot.datasets import dataset_writer
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from pipeline.export import _episode_video

    if point == "add_frame":  # mid-episode 2, while its frames are handed over
        _kill_on_call(LeRobotDataset, "add_frame", 2 * frames + 10)
    elif point == "encode_frames":  # inside save_episode, encoding episode 2's one camera
        _kill_on_call(_episode_video, "encode_frames", 3, after=True)
    elif point == "encode":  # inside save_episode, moving episode 2's video into place
        _kill_on_call(dataset_writer.DatasetWriter, "_save_episode_video", 3)
    elif point == "metadata":  # inside save_episode: data and video written, episode row not yet
        _kill_on_call(LeRobotDatasetMetadata, "save_episode", 3)
    elif point == "after_write":  # episode 2 saved but not yet committed
        _kill_on_call(DatasetWriter, "write_episode", 3, after=True)
    elif point == "finalize":  # inside the close's finalize, closing the episode metadata
        _kill_on_call(LeRobotDatasetMetadata, "_close_writer", 2)
    elif point == "commit":  # the close's snapshot written, its checkpoint file not yet
        _kill_on_call(sidecar, "_append_only_files", 2)
    elif point == "publish":  # dataset/ moved aside, dataset.partial not yet moved in
        replace = os.replace

        def replace_then_die(src: Any, dst: Any) -> None:
            if str(src).endswith(writer_module.PARTIAL):
                _die()
            replace(src, dst)

        writer_module.os.replace = replace_then_die  # type: ignore[assignment]
    else:
        raise ValueError(f"unknown kill point {point}")


def run_until_killed(
    task_dir: Path, spec: DatasetSpec, episodes: list[RenderedEpisode], point: str
) -> int:
    """Fork; the child writes ``episodes`` (checkpoint every 2) and dies at ``point``.

    Returns the child's wait status signal (9 when it was killed as planned).
    """
    pid = os.fork()
    if pid == 0:  # the child never returns into pytest
        try:
            _install(point, episodes[0].length)
            writer = DatasetWriter.open(
                Workspace.open(task_dir), spec, resume=False, checkpoint_every=2
            )
            for ep in episodes:
                writer.write_episode(ep)
            writer.close()
        finally:
            os._exit(3)
    _, status = os.waitpid(pid, 0)
    return os.WTERMSIG(status) if os.WIFSIGNALED(status) else -os.WEXITSTATUS(status)
