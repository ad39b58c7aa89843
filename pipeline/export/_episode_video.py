"""LeRobot's streaming video encoder, doing each camera's whole episode at once.

LeRobot's ``StreamingVideoEncoder`` starts a thread per camera and episode; every frame
is copied, queued, wrapped in a PIL image, encoded, and fed to the image statistics on
its own. In the generate run's writer process (whose cores the render workers fill)
that came to about 2.5 ms of CPU a 224x224 camera-frame, about a third of the run, for
0.4 ms of actual encoding.

:class:`EpisodeVideoEncoder` keeps LeRobot's interface (``start_episode``, ``feed_frame``,
``finish_episode``, ``cancel_episode``; ``save_episode`` calls them) and what it hands
back: an MP4 per camera in a temporary folder of the dataset, encoded with the same
codec options, pixel format and timestamps, which ``save_episode`` appends to the
dataset's video files with LeRobot's own code, and LeRobot's per-channel image
statistics. The work is done at ``finish_episode`` instead: the frames are kept as the
caller's arrays (the writer never changes them, so they are not copied) and encoded in
one loop, and the statistics come from one pass over the frames LeRobot's own
``compute_episode_stats`` samples for image features (exact 256-level counts, ``_image_stats``).
Depth streams are not produced by r2r2r and are refused.
"""

from __future__ import annotations

import shutil
import tempfile
from fractions import Fraction
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np


def encode_frames(
    frames: list[np.ndarray], path: Path, fps: int, encoder: Any, threads: int | None
) -> None:
    """Write ``frames`` (each ``(H, W, 3) uint8`` RGB) to the MP4 ``path``.

    ``encoder`` is LeRobot's ``RGBEncoderConfig``; its options are turned into codec
    options by LeRobot itself, as its encoder thread does.
    """
    import av

    height, width = frames[0].shape[:2]
    with av.open(str(path), "w") as container:
        stream = container.add_stream(
            encoder.vcodec, fps, options=encoder.get_codec_options(threads, as_strings=True)
        )
        stream.pix_fmt = encoder.pix_fmt
        stream.width = width
        stream.height = height
        stream.time_base = Fraction(1, fps)
        # One RGB frame, refilled for every image: the encoder converts it to its pixel
        # format (a new frame) before encoding, so nothing holds on to it.
        rgb = av.VideoFrame(width, height, "rgb24")
        rows = np.frombuffer(rgb.planes[0], np.uint8).reshape(height, -1)[:, : width * 3]
        for i, image in enumerate(frames):
            if image.shape != (height, width, 3):
                raise ValueError(f"frame {i} is {image.shape}, not {(height, width, 3)}")
            rows[...] = image.reshape(height, width * 3)
            rgb.pts = i
            rgb.time_base = Fraction(1, fps)
            container.mux(stream.encode(rgb))
        container.mux(stream.encode())


def frame_stats(frames: list[np.ndarray]) -> dict[str, np.ndarray]:
    """LeRobot's per-channel statistics of an episode's ``frames`` (uint8, ``(H, W, C)`` each).

    As LeRobot's ``compute_episode_stats`` does for image features: the frames its
    ``sample_indices`` picks (100 of an episode of up to about 500), downsampled by its
    ``auto_downsample_height_width``, in one update (exact level counts, ``_image_stats``).
    """
    from lerobot.datasets.compute_stats import auto_downsample_height_width, sample_indices

    from ._image_stats import counted_stats_class, level_counts

    small = [
        auto_downsample_height_width(frames[i].transpose(2, 0, 1)).transpose(1, 2, 0)
        for i in sample_indices(len(frames))
    ]
    stats = counted_stats_class()()
    stats.update_counts(level_counts(small))
    return stats.get_statistics()


@cache
def episode_encoder_class() -> type[Any]:
    """:class:`EpisodeVideoEncoder`, built on first use (it subclasses LeRobot's encoder)."""
    from lerobot.datasets.video_utils import StreamingVideoEncoder

    class EpisodeVideoEncoder(StreamingVideoEncoder):  # type: ignore[misc]
        """LeRobot's streaming encoder that encodes each camera's episode at its end."""

        def start_episode(
            self, video_keys: list[str], temp_dir: Path, depth_video_keys: list[str] | None = None
        ) -> None:
            if depth_video_keys:
                raise ValueError("r2r2r's episode encoder writes RGB videos only")
            self.cancel_episode()
            self._temp_dir = Path(temp_dir)
            self._frames: dict[str, list[np.ndarray]] = {k: [] for k in video_keys}
            self._episode_active = True

        def feed_frame(self, video_key: str, image: np.ndarray) -> None:
            if not self._episode_active:
                raise RuntimeError("No active episode. Call start_episode() first.")
            if image.dtype != np.uint8 or image.ndim != 3 or image.shape[-1] != 3:
                raise ValueError(f"{video_key}: expected (H, W, 3) uint8 frames, got {image.shape}")
            self._frames[video_key].append(image)

        def finish_episode(self) -> dict[str, tuple[Path, dict[str, np.ndarray] | None]]:
            if not self._episode_active:
                raise RuntimeError("No active episode to finish.")
            results: dict[str, tuple[Path, dict[str, np.ndarray] | None]] = {}
            try:
                for key, frames in self._frames.items():
                    folder = Path(tempfile.mkdtemp(dir=self._temp_dir))
                    path = folder / f"{key.replace('/', '_')}_streaming.mp4"
                    results[key] = (path, None)
                    encode_frames(frames, path, self.fps, self._rgb_encoder, self._encoder_threads)
                    results[key] = (path, frame_stats(frames) if len(frames) >= 2 else None)
            except BaseException:
                for path, _ in results.values():
                    shutil.rmtree(path.parent, ignore_errors=True)
                self._frames = {}
                self._episode_active = False
                raise
            self._frames = {}
            self._episode_active = False
            return results

        def cancel_episode(self) -> None:
            self._frames = {}
            self._episode_active = False

        def close(self) -> None:
            self.cancel_episode()
            self._closed = True

    return EpisodeVideoEncoder
