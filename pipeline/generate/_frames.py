"""Rendered frames from a local worker to the writer through shared memory, not the pipe.

A 150-frame episode of two 224x224 cameras is about 45 MB of uint8 frames. Returned
through ``ProcessPoolExecutor``'s pipe, the writer process spent about 195 ms of CPU
receiving each such episode (64 KB reads, then unpickling into new arrays), a fifth of
its time. Here the worker copies the frames into one ``SharedMemory`` segment per
episode and returns only its name; the writer reads them in place, as read-only views
(copying them out, about 45 MB into new pages, cost it another 7% of its time), and
removes the segment once the episode is written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import weakref
from collections.abc import Iterator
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


@contextlib.contextmanager
def taken(ep: RenderedEpisode, frames: SharedFrames | None) -> Iterator[RenderedEpisode]:
    """``ep`` with its frames as read-only views into their segment, whose name goes on exit.

    The segment stays mapped while any of the views lives, and is unmapped with the last.
    """
    if frames is None:
        yield ep
        return
    shm = shared_memory.SharedMemory(name=frames.name)
    try:
        yield dataclasses.replace(ep, images=_views(shm, frames))
    finally:
        shm.unlink()


def _views(shm: shared_memory.SharedMemory, frames: SharedFrames) -> dict[str, np.ndarray]:
    # NumPy keeps a reference to the buffer's owner, not an export of it, so closing the
    # segment under a live view would leave it pointing at unmapped memory. Every view is
    # a slice of ``whole``, and the segment is closed only once ``whole`` is collected.
    whole = np.ndarray((shm.size,), np.uint8, buffer=shm.buf)
    whole.flags.writeable = False
    weakref.finalize(whole, shm.close)
    return {
        cam: whole[start : start + math.prod(shape)].reshape(shape)
        for cam, shape, start in frames.cameras
    }


def discard(frames: SharedFrames | None) -> None:
    """Remove a segment whose episode will not be written (a cancelled or failed run)."""
    if frames is None:
        return
    with contextlib.suppress(FileNotFoundError):
        shm = shared_memory.SharedMemory(name=frames.name)
        shm.close()
        shm.unlink()
