"""Scan input checks and video frame selection."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import R2R2RError
from pipeline.reconstruct.images import load_photos, select_frames


def _photos(folder: Path, n: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        cv2.imwrite(
            str(folder / f"p{i:03d}.jpg"), rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
        )


def test_good_photos_are_downscaled(tmp_path):
    _photos(tmp_path / "scan", 16)
    scan = load_photos(tmp_path / "scan", tmp_path / "work", 40)
    assert len(scan.names) == 16 and (scan.width, scan.height) == (40, 30)
    assert all((tmp_path / "work" / n).is_file() for n in scan.names)


def test_too_few_photos(tmp_path):
    _photos(tmp_path / "scan", 5)
    with pytest.raises(R2R2RError, match="at least 15"):
        load_photos(tmp_path / "scan", tmp_path / "work", 640)


def test_duplicate_and_unreadable_photos_are_named(tmp_path):
    _photos(tmp_path / "scan", 16)
    shutil.copy(tmp_path / "scan" / "p003.jpg", tmp_path / "scan" / "p099.jpg")
    with pytest.raises(R2R2RError, match=r"p003\.jpg and p099\.jpg"):
        load_photos(tmp_path / "scan", tmp_path / "work", 640)
    (tmp_path / "scan" / "p099.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(R2R2RError, match=r"p099\.jpg cannot be read"):
        load_photos(tmp_path / "scan", tmp_path / "work", 640)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(0.0, 50.0), min_size=1, max_size=300),
    st.integers(1, 80),
    st.integers(0, 2**31 - 1),
)
def test_frame_selection_is_sorted_unique_and_sharp(motion, target, seed):
    rng = np.random.default_rng(seed)
    sharp = rng.uniform(1.0, 100.0, len(motion))
    keep = select_frames(np.asarray(motion), sharp, target)
    assert len(keep) <= target
    assert np.all(np.diff(keep) > 0)
    assert np.all(sharp[keep] >= 0.35 * np.median(sharp))


def test_blurry_frames_are_dropped():
    sharp = np.array([100.0, 100.0, 5.0, 100.0, 100.0, 5.0])
    keep = select_frames(np.ones(6), sharp, 6)
    assert 2 not in keep and 5 not in keep


def test_video_is_sampled_by_motion_and_blurry_frames_dropped(tmp_path):
    import av

    from pipeline.reconstruct.images import load_video

    rng = np.random.default_rng(3)
    scene = rng.integers(0, 255, (120, 400, 3), dtype=np.uint8)
    scene = cv2.resize(cv2.resize(scene, (100, 30)), (400, 120), interpolation=cv2.INTER_NEAREST)
    path = tmp_path / "scan.mp4"
    blurry = set(range(5, 60, 7))
    with av.open(str(path), "w") as out:
        stream = out.add_stream("mpeg4", rate=30)
        stream.width, stream.height = 160, 120  # type: ignore[attr-defined]
        stream.pix_fmt = "yuv420p"  # type: ignore[attr-defined]
        for i in range(60):
            frame = scene[:, i * 4 : i * 4 + 160].copy()
            if i in blurry:
                frame = cv2.GaussianBlur(frame, (0, 0), 6)
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):  # type: ignore[attr-defined]
                out.mux(packet)
        for packet in stream.encode():  # type: ignore[attr-defined]
            out.mux(packet)
    scan = load_video(path, tmp_path / "work", 640, target=30)
    kept = [int(n[6:11]) for n in scan.names]
    assert scan.video and len(kept) >= 15
    assert not blurry & set(kept)
    assert (scan.width, scan.height) == (160, 120)
