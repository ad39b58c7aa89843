"""Byte-stable writers: npz without timestamps, sorted JSON, JPEG, and H.264 video via PyAV."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from ..task._atomic import write_bytes_atomic


def save_npz(path: Path, arrays: dict[str, Any], *, compress: bool = False) -> None:
    """Like ``np.savez`` but with a fixed zip timestamp, so equal arrays give equal bytes.

    ``np.savez`` stamps every member with the current time; ground truth must
    be byte-identical across builds with the same seed.
    """
    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for key, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = method
            zf.writestr(info, member.getvalue())
    write_bytes_atomic(path, buf.getvalue())


def save_json(path: Path, data: Any) -> None:
    """Indented JSON, finite numbers only."""
    write_bytes_atomic(path, (json.dumps(data, indent=2, allow_nan=False) + "\n").encode())


def save_jpeg(path: Path, rgb: np.ndarray, quality: int = 92) -> None:
    """An RGB ``(H, W, 3) uint8`` image as a JPEG file."""
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for {path}")
    path.write_bytes(buf.tobytes())


def write_video(
    path: Path, frames: Iterable[np.ndarray], fps: int, width: int, height: int, crf: int = 18
) -> int:
    """Encode RGB frames as H.264 (yuv420p) MP4 with PyAV; returns the frame count."""
    count = 0
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height = width, height
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": str(crf), "preset": "fast", "threads": "1"}
        for rgb in frames:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
            count += 1
        for packet in stream.encode():
            container.mux(packet)
    return count
