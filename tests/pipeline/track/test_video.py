"""Reading the demo: every unreadable input is one clear R2R2RError."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest

from pipeline.errors import R2R2RError
from pipeline.track.video import iter_frames, probe_video


def _write(path: Path, frames: int, w: int = 64, h: int = 48) -> None:
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        for i in range(frames):
            img = np.full((h, w, 3), (i * 20) % 255, np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def test_probe_and_decode(tmp_path: Path) -> None:
    _write(tmp_path / "demo.mp4", 5)
    info = probe_video(tmp_path / "demo.mp4")
    assert (info.width, info.height, info.fps) == (64, 48, 30.0)
    frames = list(iter_frames(info))
    assert len(frames) == 5 and frames[0].shape == (48, 64, 3) and frames[0].dtype == np.uint8


@pytest.mark.parametrize("content", [None, b"", b"this is not a video at all" * 10])
def test_missing_empty_or_garbage(tmp_path: Path, content: bytes | None) -> None:
    path = tmp_path / "demo.mp4"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(R2R2RError) as err:
        list(iter_frames(probe_video(path)))
    assert "demo video" in str(err.value) and "\n" not in str(err.value)


def test_single_frame_is_not_a_demo(tmp_path: Path) -> None:
    _write(tmp_path / "demo.mp4", 1)
    with pytest.raises(R2R2RError, match="frame"):
        list(iter_frames(probe_video(tmp_path / "demo.mp4")))
