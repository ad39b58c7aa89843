"""Rendered frames from a local worker to the writer through shared memory, not the pipe.

A 150-frame episode of two 224x224 cameras is about 45 MB of uint8 frames. Returned
through ``ProcessPoolExecutor``'s pipe, the writer process spent about 195 ms of CPU
receiving each such episode (64 KB reads, then unpickling into new arrays), a fifth of
its time. Here the worker copies the frames into one ``SharedMemory`` segment per
episode and returns only its name; the writer copies them out (a memcpy, about 10 ms)
and unlinks the segment at once, so no array ever points into unmapped memory.
"""

from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from ..export import RenderedEpisode


@dataclass(frozen=True)
class SharedFrames:
    """Where an episode's frames wait: a segment name and each camera's ``(shape, offset)``."""

    name: str
    cameras: tuple[tuple[str, tuple[int, ...], int], ...]


def share(ep: RenderedEpisode) -> tuple[RenderedEpisode, SharedFrames | None]:
    """Move ``ep``'s frames into a new segment; the episode comes back without them.

    Episodes without frames (or with non-uint8 ones) are returned unchanged, with None.
    """
    images = ep.images
    if not images or any(a.dtype != np.uint8 for a in images.values()):
        return ep, None
    layout: list[tuple[str, tuple[int, ...], int]] = []
    offset = 0
    for cam, frames in images.items():
        layout.append((cam, tuple(frames.shape), offset))
        offset += frames.nbytes
    shm = shared_memory.SharedMemory(create=True, size=max(offset, 1))
    try:
        for (_, shape, start), frames in zip(layout, images.values(), strict=True):
            np.ndarray(shape, np.uint8, buffer=shm.buf, offset=start)[...] = frames
    except BaseException:
        shm.close()
        shm.unlink()
        raise
    name = shm.name
    shm.close()
    return dataclasses.replace(ep, images={}), SharedFrames(name, tuple(layout))


def take(ep: RenderedEpisode, frames: SharedFrames | None) -> RenderedEpisode:
    """``ep`` with its frames copied back out of their segment, which is then removed."""
    if frames is None:
        return ep
    shm = shared_memory.SharedMemory(name=frames.name)
    try:
        images = {
            cam: np.ndarray(shape, np.uint8, buffer=shm.buf, offset=start).copy()
            for cam, shape, start in frames.cameras
        }
    finally:
        shm.close()
        shm.unlink()
    return dataclasses.replace(ep, images=images)


def discard(frames: SharedFrames | None) -> None:
    """Remove a segment whose episode will not be written (a cancelled or failed run)."""
    if frames is None:
        return
    with contextlib.suppress(FileNotFoundError):
        shm = shared_memory.SharedMemory(name=frames.name)
        shm.close()
        shm.unlink()
