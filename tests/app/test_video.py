"""Demo-video frames for scrubbing: cached, downscaled, in order, whatever the codec."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np
import pytest

from app.video import FrameCache


def _write(path: Path, codec: str, frames: int = 12) -> None:
    with av.open(str(path), "w") as out:
        stream: Any = out.add_stream(codec, rate=10)
        stream.width, stream.height, stream.pix_fmt = 320, 240, "yuv420p"
        for i in range(frames):
            img = np.zeros((240, 320, 3), np.uint8)
            img[:, : 20 * (i + 1)] = 255  # frame i: a white band 20*(i+1) px wide
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def _band(frame: np.ndarray) -> int:
    return round(float((frame[frame.shape[0] // 2, :, 0] > 128).sum()) / frame.shape[1] * 320 / 20)


@pytest.mark.parametrize("codec", ["mpeg4", "libsvtav1"])
def test_frames_come_back_in_order_and_downscaled(tmp_path: Path, codec: str) -> None:
    path = tmp_path / f"v_{codec}.mp4"
    try:
        _write(path, codec)
    except (av.FFmpegError, ValueError) as exc:
        pytest.skip(f"this FFmpeg cannot encode {codec}: {exc}")
    cache = FrameCache(path, max_width=160)
    try:
        assert cache.size == (160, 120)
        for i in (5, 0, 11, 6):
            frame = cache.frame(i)
            assert frame is not None and frame.shape == (120, 160, 3)
            assert _band(frame) == i + 1
        assert cache.frame(50) is None
        deadline = time.monotonic() + 10
        while len(cache._frames) < 12 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(cache._frames) == 12  # the background decode filled the cache
    finally:
        cache.close()
    if codec == "libsvtav1":
        ok = cv2.VideoCapture(str(path)).read()[0]
        assert cache.use_av or ok


def test_unreadable_video_is_an_oserror(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(100))
    with pytest.raises(OSError):
        FrameCache(bad)
