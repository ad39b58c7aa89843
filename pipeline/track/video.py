"""Reading the demo video: metadata first, then frames one at a time.

PyAV decodes (it is what the rest of the project writes videos with); every
problem a user can fix (missing, unreadable, empty) becomes one
:class:`R2R2RError` line instead of a codec traceback.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import numpy.typing as npt

from ..errors import R2R2RError

MIN_FRAMES = 2


@dataclass(frozen=True)
class VideoInfo:
    """What the demo video is, read from its container.

    Attributes:
        path: The video file.
        width: Frame width in pixels.
        height: Frame height in pixels.
        fps: Frames per second (30 when the container does not say).
        frames: Frame count from the container (0 when unknown; decoding is the truth).
    """

    path: Path
    width: int
    height: int
    fps: float
    frames: int


def probe_video(path: Path) -> VideoInfo:
    """Open the demo and read its size and rate.

    Raises:
        R2R2RError: when the file is missing, is not a video, or has no video stream.
    """
    path = Path(path)
    if not path.is_file():
        raise R2R2RError(f"demo video {path} not found; put the demonstration at inputs/demo.mp4")
    if path.stat().st_size == 0:
        raise R2R2RError(
            f"demo video {path} is empty (0 bytes); record or copy the demonstration again"
        )
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise R2R2RError(
                    f"{path} has no video stream; use an mp4/mov video of the demonstration"
                )
            stream = container.streams.video[0]
            width = int(stream.codec_context.width or 0)
            height = int(stream.codec_context.height or 0)
            rate = stream.average_rate or stream.base_rate
            fps = float(rate) if rate else 30.0
            frames = int(stream.frames or 0)
    except R2R2RError:
        raise
    except (av.FFmpegError, OSError, ValueError) as exc:
        raise R2R2RError(
            f"cannot read demo video {path} ({exc}); re-export it as H.264 mp4"
        ) from None
    if width <= 0 or height <= 0:
        raise R2R2RError(f"demo video {path} has no frame size; re-export it as H.264 mp4")
    return VideoInfo(path, width, height, fps if np.isfinite(fps) and fps > 0 else 30.0, frames)


def iter_frames(info: VideoInfo) -> Iterator[npt.NDArray[np.uint8]]:
    """Decode the frames in order as ``(H, W, 3)`` BGR uint8 arrays (OpenCV's layout).

    Raises:
        R2R2RError: when decoding fails before any frame came out, or the video holds
            fewer than two frames.
    """
    count = 0
    try:
        with av.open(str(info.path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in container.decode(stream):
                image = np.asarray(frame.to_ndarray(format="bgr24"), dtype=np.uint8)
                if image.shape[0] != info.height or image.shape[1] != info.width:
                    raise R2R2RError(
                        f"demo video {info.path} changes frame size mid-stream; re-export it at one size"
                    )
                count += 1
                yield image
    except R2R2RError:
        raise
    except (av.FFmpegError, OSError, ValueError) as exc:
        if count == 0:
            raise R2R2RError(
                f"cannot decode demo video {info.path} ({exc}); re-export it as H.264 mp4"
            ) from None
        # A damaged tail: keep what decoded; the caller sees the shorter length.
        return
    if count < MIN_FRAMES:
        raise R2R2RError(
            f"demo video {info.path} has {count} frame(s); a demonstration needs a moving video"
        )
