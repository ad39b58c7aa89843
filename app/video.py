"""Demo video frames for scrubbing: decoded once in the background, downscaled, kept in memory.

Seeking an H.264 stream is slow (it decodes from the previous keyframe), so a
daemon thread decodes the video front to back into a byte-capped cache;
frames past the cap are decoded on demand by seeking. OpenCV reads the usual
phone codecs; a video it cannot decode (AV1 with OpenCV's FFmpeg build) is
read with PyAV instead.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

Image = npt.NDArray[np.uint8]


class FrameCache:
    """RGB frames of one video, at most ``max_width`` wide.

    Args:
        path: The video file.
        max_width: Frames wider than this are downscaled (keeps the GUI image small).
        budget_bytes: Memory cap of the cache.
        prefetch: Decode the whole video in a background thread right away.
    """

    def __init__(
        self,
        path: Path,
        *,
        max_width: int = 480,
        budget_bytes: int = 192 * 1024**2,
        prefetch: bool = True,
    ) -> None:
        self.path = Path(path)
        self.max_width = max_width
        self.budget = budget_bytes
        self._frames: OrderedDict[int, Image] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self._cap_lock = threading.Lock()
        self._cap: cv2.VideoCapture | None = None
        self._next = 0  # frame index the capture will return next
        self._stop = threading.Event()
        cap = cv2.VideoCapture(str(self.path))
        self.use_av = not cap.isOpened() or not cap.read()[0]
        if not self.use_av:
            self.count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            self.fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
            width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        cap.release()
        if self.use_av:
            import av

            try:
                with av.open(str(self.path)) as container:
                    stream = container.streams.video[0]
                    self.count = int(stream.frames or 0)
                    self.fps = float(stream.average_rate or 30.0)
                    width, height = (
                        int(stream.codec_context.width),
                        int(stream.codec_context.height),
                    )
            except (av.FFmpegError, IndexError) as exc:
                raise OSError(f"cannot open video {self.path}: {exc}") from None
        self.source_size = (width, height)
        self.scale = min(1.0, max_width / max(width, 1))
        self.size = (max(1, round(width * self.scale)), max(1, round(height * self.scale)))
        self._thread: threading.Thread | None = None
        if prefetch:
            self._thread = threading.Thread(
                target=self._prefetch, name="r2r2r-app-video", daemon=True
            )
            self._thread.start()

    def _resize(self, bgr: npt.NDArray[Any]) -> Image:
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        if self.scale < 1.0:
            rgb = cv2.resize(rgb, self.size, interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(rgb, dtype=np.uint8)

    def _store(self, index: int, frame: Image) -> None:
        with self._lock:
            if index in self._frames:
                return
            self._frames[index] = frame
            self._bytes += frame.nbytes
            while self._bytes > self.budget and len(self._frames) > 1:
                _, old = self._frames.popitem(last=False)
                self._bytes -= old.nbytes

    def _av_frames(self):
        import av

        with av.open(str(self.path)) as container:
            for frame in container.decode(container.streams.video[0]):
                yield frame.to_ndarray(format="bgr24")

    def _read(self, index: int) -> Image | None:
        if self.use_av:
            # No cheap seek: decode from the start, keeping what fits the cache.
            with self._cap_lock:
                for i, bgr in enumerate(self._av_frames()):
                    frame = self._resize(bgr)
                    if i == index:
                        return frame
                    self._store(i, frame)
            return None
        with self._cap_lock:
            if self._cap is None:
                self._cap = cv2.VideoCapture(str(self.path))
                self._next = 0
            if index != self._next:
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, index)
            ok, bgr = self._cap.read()
            self._next = index + 1 if ok else -1
        return self._resize(bgr) if ok else None

    def _prefetch(self) -> None:
        if self.use_av:
            index = 0
            for bgr in self._av_frames():
                if self._stop.is_set() or self._bytes >= self.budget:
                    break
                self._store(index, self._resize(bgr))
                index += 1
            if index and self.count <= 0:
                self.count = index
            return
        cap = cv2.VideoCapture(str(self.path))
        index = 0
        try:
            while not self._stop.is_set():
                ok, bgr = cap.read()
                if not ok:
                    break
                self._store(index, self._resize(bgr))
                index += 1
                if self._bytes >= self.budget:
                    break
        finally:
            cap.release()
            if index and self.count <= 0:
                self.count = index

    def frame(self, index: int) -> Image | None:
        """Frame ``index`` (RGB, downscaled), or None past the end."""
        with self._lock:
            frame = self._frames.get(index)
            if frame is not None:
                self._frames.move_to_end(index)
                return frame
        frame = self._read(index)
        if frame is not None:
            self._store(index, frame)
        return frame

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._cap_lock:
            if self._cap is not None:
                self._cap.release()
                self._cap = None
