"""The episode encoder gives what LeRobot's own streaming encoder gives, at its end."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest

from pipeline.export._episode_video import encode_frames, episode_encoder_class, frame_stats
from pipeline.export._lerobot import lerobot_dataset_class, rgb_encoder

from ._episodes import make_episode, make_spec

video_utils = pytest.importorskip("lerobot.datasets.video_utils")
compute_stats = pytest.importorskip("lerobot.datasets.compute_stats")
FPS = 30


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    spec = make_spec(cameras=("front",), size=64, rate=3)
    return list(make_episode(0, spec, visual=True).images["front"])


def _lerobot_stats_class() -> type:
    """LeRobot's ``RunningQuantileStats`` itself, even after r2r2r installed its own."""
    cls: type = compute_stats.RunningQuantileStats
    while getattr(cls, "_r2r2r_counted", False):
        cls = cls.__mro__[1]
    return cls


def _decode(path: Path) -> tuple[np.ndarray, list[bool]]:
    with av.open(str(path)) as c:
        keys = [p.is_keyframe for p in c.demux(video=0) if p.size]
    with av.open(str(path)) as c:
        images = np.stack([f.to_ndarray(format="rgb24") for f in c.decode(video=0)])
    return images, keys


def _through(encoder: object, frames: list[np.ndarray], tmp: Path) -> tuple[Path, dict]:
    encoder.start_episode(video_keys=["observation.images.front"], temp_dir=tmp)  # type: ignore[attr-defined]
    for f in frames:
        encoder.feed_frame("observation.images.front", f)  # type: ignore[attr-defined]
    return encoder.finish_episode()["observation.images.front"]  # type: ignore[attr-defined]


def test_the_video_decodes_to_lerobots_own_encoding(
    frames: list[np.ndarray], tmp_path: Path
) -> None:
    lerobot_dataset_class()  # r2r2r's statistics installed, as in the writer
    config = rgb_encoder("h264")
    ours = episode_encoder_class()(fps=FPS, rgb_encoder=config, encoder_threads=1)
    theirs = video_utils.StreamingVideoEncoder(fps=FPS, rgb_encoder=config, encoder_threads=1)
    (a, _), (b, _) = _through(ours, frames, tmp_path), _through(theirs, frames, tmp_path)
    got, keys = _decode(a)
    want, _ = _decode(b)
    assert got.shape == (len(frames), 64, 64, 3)
    np.testing.assert_array_equal(got, want)  # the same encoder input and settings
    assert keys == [i % 2 == 0 for i in range(len(frames))]  # LeRobot's 2-frame GOP
    mse = np.mean((got.astype(float) - np.stack(frames)) ** 2)
    assert 10 * np.log10(255**2 / mse) > 30


def test_statistics_are_lerobots_over_the_frames_it_samples(frames: list[np.ndarray]) -> None:
    lerobot_dataset_class()
    picked = np.stack([frames[i] for i in compute_stats.sample_indices(len(frames))])
    ref = _lerobot_stats_class()()
    ref.update(picked.reshape(-1, 3))
    want = ref.get_statistics()
    got = frame_stats(frames)
    assert got.keys() == want.keys()
    for key in ("min", "max", "count", "q01", "q10", "q50", "q90", "q99"):
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    exact = picked.reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(got["mean"], exact.mean(0), rtol=1e-6)
    np.testing.assert_allclose(got["std"], exact.std(0), rtol=1e-5)  # exact, not float32 sums


def test_a_failed_encoding_leaves_no_temporary_video(
    frames: list[np.ndarray], tmp_path: Path
) -> None:
    lerobot_dataset_class()
    enc = episode_encoder_class()(fps=FPS, rgb_encoder=rgb_encoder("h264"), encoder_threads=1)
    enc.start_episode(video_keys=["a", "b"], temp_dir=tmp_path)
    enc.feed_frame("a", frames[0])
    enc.feed_frame("a", frames[1])
    enc.feed_frame("b", frames[0])
    enc.feed_frame("b", frames[1][:32])  # a frame of another size: the encoder refuses it
    with pytest.raises(ValueError, match="frame 1"):
        enc.finish_episode()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="RGB"):
        enc.start_episode(video_keys=["d"], temp_dir=tmp_path, depth_video_keys=["d"])


def test_encode_frames_writes_every_frame(frames: list[np.ndarray], tmp_path: Path) -> None:
    lerobot_dataset_class()
    path = tmp_path / "v.mp4"
    encode_frames(frames[:5], path, FPS, rgb_encoder("av1"), 1)
    got, keys = _decode(path)
    assert len(got) == 5 and keys[0]
