"""Frames through shared memory: what goes in comes out, and no segment outlives its episode."""

from __future__ import annotations

import dataclasses
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np
import pytest

from pipeline.generate._frames import discard, share, taken

from ..export._episodes import make_episode, make_spec


def test_frames_come_back_equal_and_the_segment_is_gone() -> None:
    spec = make_spec(cameras=("front", "side"), size=24)
    ep = make_episode(0, spec)
    ep = dataclasses.replace(
        ep,
        images={
            cam: np.random.default_rng(i).integers(0, 256, frames.shape, dtype=np.uint8)
            for i, (cam, frames) in enumerate(ep.images.items())
        },
    )
    light, frames = share(ep)
    assert frames is not None and light.images == {}
    with taken(light, frames) as back:
        assert back.images.keys() == ep.images.keys()
        for cam in ep.images:
            assert np.array_equal(back.images[cam], ep.images[cam])
            assert not back.images[cam].flags.writeable  # views into the segment, read-only
        np.testing.assert_array_equal(back.qpos, ep.qpos)
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=frames.name)


def test_a_view_kept_past_the_block_keeps_its_frames_but_not_the_segment() -> None:
    ep = make_episode(3, make_spec(size=16))
    light, frames = share(ep)
    assert frames is not None
    with taken(light, frames) as back:
        kept = back.images["front"]
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=frames.name)
    assert np.array_equal(kept, ep.images["front"])  # still mapped: no crash, the same frames
    assert _mapped(frames.name)
    del back, kept
    assert not _mapped(frames.name)  # unmapped with the last view


def _mapped(name: str) -> bool:
    maps = Path("/proc/self/maps")
    if not maps.exists():
        pytest.skip("needs /proc/self/maps")
    return name.lstrip("/") in maps.read_text()


def test_discard_removes_a_segment_once_and_then_does_nothing() -> None:
    ep = make_episode(1, make_spec(size=16))
    _, frames = share(ep)
    assert frames is not None
    discard(frames)
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=frames.name)
    discard(frames)
    discard(None)


def test_an_episode_without_uint8_frames_travels_as_it_is() -> None:
    ep = make_episode(2, make_spec(size=16))
    empty = dataclasses.replace(ep, images={})
    assert share(empty) == (empty, None)
    floats = dataclasses.replace(ep, images={k: v.astype(np.float32) for k, v in ep.images.items()})
    out, frames = share(floats)
    assert frames is None and out is floats
    with taken(out, None) as same:
        assert same is out
