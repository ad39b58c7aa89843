"""Scan input: a folder of photos or one video, checked and brought to working size.

Photos are read, checked (count, readability, exact duplicates) and written
downscaled (long side at most ``max_px``) into a working folder, which every
later step reads. A video is sampled by motion and sharpness: its frames are
cut into equal stretches of accumulated image motion and the sharpest frame of
each stretch is kept; frames much blurrier than the rest are dropped.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from ..errors import R2R2RError

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm")
MIN_IMAGES = 15
MAX_IMAGES = 300
VIDEO_TARGET_FRAMES = 60
_EXIF_IFD = 0x8769
_FOCAL_35MM = 0xA405


@dataclass(frozen=True)
class ScanImages:
    """The working copy of the scan.

    Attributes:
        folder: Where the working images are (long side at most ``max_px``).
        names: Image file names in capture order (sorted names for photos).
        width: Working width in pixels (every image has the same size).
        height: Working height in pixels.
        focal_px: Focal length in working pixels from EXIF, or None.
        video: Whether the images were sampled from a video (sequential capture).
        dropped: Names (or ``frame <i>``) dropped as blurry.
    """

    folder: Path
    names: tuple[str, ...]
    width: int
    height: int
    focal_px: float | None
    video: bool
    dropped: tuple[str, ...] = ()


def exif_focal_px(path: Path, long_side_px: int) -> float | None:
    """Focal length in pixels of an image ``long_side_px`` wide from its EXIF 35 mm equivalent.

    The 35 mm equivalent maps a 36 mm film width to the image's long side.
    """
    from PIL import Image

    try:
        with Image.open(path) as im:
            exif = im.getexif()
            f35 = exif.get_ifd(_EXIF_IFD).get(_FOCAL_35MM) or exif.get(_FOCAL_35MM)
    except (OSError, ValueError):
        return None
    try:
        f35 = float(f35) if f35 else 0.0
    except (TypeError, ValueError):
        return None
    return f35 / 36.0 * long_side_px if f35 > 0 else None


def _resize(image: npt.NDArray[np.uint8], max_px: int) -> npt.NDArray[np.uint8]:
    h, w = image.shape[:2]
    s = max_px / max(h, w)
    if s >= 1.0:
        return image
    size = (max(1, round(w * s)), max(1, round(h * s)))
    return np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)


def _check_count(n: int, what: str) -> None:
    if n < MIN_IMAGES:
        raise R2R2RError(
            f"the scan has {n} {what}; take at least {MIN_IMAGES} photos all around the objects"
        )
    if n > MAX_IMAGES:
        raise R2R2RError(
            f"the scan has {n} {what}, more than {MAX_IMAGES}; keep every second or third one"
        )


def load_photos(folder: Path, out: Path, max_px: int) -> ScanImages:
    """Check the photos in ``folder`` and write working copies to ``out``.

    Raises:
        R2R2RError: too few or too many photos, an unreadable file, exact
            duplicates, or photos of different sizes.
    """
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES)
    _check_count(len(files), "photos (JPEG/PNG)")
    seen: dict[str, str] = {}
    for f in files:
        digest = hashlib.sha256(f.read_bytes()).hexdigest()
        if digest in seen:
            raise R2R2RError(
                f"scan photos {seen[digest]} and {f.name} are the same file; delete one and retry"
            )
        seen[digest] = f.name
    out.mkdir(parents=True, exist_ok=True)
    size: tuple[int, int] | None = None
    first_size: tuple[int, int] = (0, 0)
    focal: float | None = None
    names: list[str] = []
    for f in files:
        image = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if image is None:
            raise R2R2RError(f"scan photo {f.name} cannot be read; remove it or re-export it")
        if size is None:
            first_size = (image.shape[1], image.shape[0])
        elif (image.shape[1], image.shape[0]) != first_size:
            raise R2R2RError(
                f"scan photo {f.name} is {image.shape[1]}x{image.shape[0]}, the others "
                f"{first_size[0]}x{first_size[1]}; use photos from one camera setting"
            )
        small = _resize(image, max_px)
        size = (small.shape[1], small.shape[0])
        if focal is None:
            focal = exif_focal_px(f, max(size))
        name = f.stem + ".png" if f.suffix.lower() == ".png" else f.stem + ".jpg"
        params = [cv2.IMWRITE_JPEG_QUALITY, 95] if name.endswith(".jpg") else []
        cv2.imwrite(str(out / name), small, params)
        names.append(name)
    if len(set(names)) != len(names):
        raise R2R2RError("two scan photos differ only in their extension; rename one and retry")
    assert size is not None
    return ScanImages(out, tuple(names), size[0], size[1], focal, video=False)


def sharpness(gray: npt.NDArray[np.uint8]) -> float:
    """Variance of the Laplacian: high for sharp images, low for blurry ones."""
    return float(cv2.Laplacian(gray, cv2.CV_64F).var())


def select_frames(
    motion: npt.NDArray[np.float64], sharp: npt.NDArray[np.float64], target: int
) -> npt.NDArray[np.int64]:
    """Indices of the frames to keep from a video.

    Args:
        motion: ``(F,)`` image motion between frame ``i-1`` and ``i`` (``motion[0]`` ignored).
        sharp: ``(F,)`` sharpness per frame.
        target: How many frames to aim for.

    Returns:
        Sorted frame indices: the sharpest frame of each of ``target`` stretches
        of equal accumulated motion, without frames far blurrier than the median.
    """
    n = len(sharp)
    if n == 0:
        return np.zeros(0, np.int64)
    m = np.asarray(motion, np.float64).copy()
    m[0] = 0.0
    cum = np.cumsum(np.maximum(m, 0.0))
    total = cum[-1] if cum[-1] > 0 else float(n)
    if cum[-1] <= 0:
        cum = np.arange(n, dtype=np.float64)
    stretch = np.minimum((cum / total * target).astype(np.int64), target - 1)
    blurry = sharp < 0.35 * np.median(sharp)
    keep = []
    for s in np.unique(stretch):
        idx = np.flatnonzero((stretch == s) & ~blurry)
        if len(idx):
            keep.append(int(idx[np.argmax(sharp[idx])]))
    return np.array(sorted(set(keep)), np.int64)


def load_video(
    video: Path, out: Path, max_px: int, target: int = VIDEO_TARGET_FRAMES
) -> ScanImages:
    """Sample a scan video into working frames.

    Raises:
        R2R2RError: when the video cannot be decoded or too few sharp frames remain.
    """
    import av

    thumbs: list[npt.NDArray[np.uint8]] = []
    sharp: list[float] = []
    try:
        with av.open(str(video)) as container:
            for frame in container.decode(video=0):
                gray = frame.to_ndarray(format="gray")
                small = _resize(np.asarray(gray, np.uint8), 320)
                thumbs.append(small)
                sharp.append(sharpness(small))
    except (av.error.FFmpegError, OSError, ValueError) as exc:  # type: ignore[attr-defined]
        raise R2R2RError(
            f"scan video {video.name} cannot be decoded ({exc}); re-export it as MP4"
        ) from None
    if not thumbs:
        raise R2R2RError(f"scan video {video.name} has no frames; record the scan again")
    motion = np.zeros(len(thumbs))
    for i in range(1, len(thumbs)):
        motion[i] = float(np.mean(cv2.absdiff(thumbs[i], thumbs[i - 1])))
    sharp_a = np.asarray(sharp)
    keep = select_frames(motion, sharp_a, target)
    blurry = int(np.sum(sharp_a < 0.35 * np.median(sharp_a)))
    _check_count(len(keep), "sharp, distinct video frames")
    out.mkdir(parents=True, exist_ok=True)
    wanted = set(keep.tolist())
    names: list[str] = []
    size = (0, 0)
    with av.open(str(video)) as container:
        for i, frame in enumerate(container.decode(video=0)):
            if i not in wanted:
                continue
            image = _resize(np.asarray(frame.to_ndarray(format="bgr24"), np.uint8), max_px)
            size = (image.shape[1], image.shape[0])
            name = f"frame_{i:05d}.jpg"
            cv2.imwrite(str(out / name), image, [cv2.IMWRITE_JPEG_QUALITY, 95])
            names.append(name)
    dropped = (f"{blurry} blurry frames",) if blurry else ()
    return ScanImages(out, tuple(names), size[0], size[1], None, video=True, dropped=dropped)


def load_scan(scan: Path, out: Path, max_px: int) -> ScanImages:
    """A folder of photos, or a video (a video file, or a folder holding exactly one video).

    Raises:
        R2R2RError: when the scan is missing or unusable (see :func:`load_photos`).
    """
    if scan.is_file():
        if scan.suffix.lower() not in VIDEO_SUFFIXES:
            raise R2R2RError(
                f"scan {scan.name} is neither a photo folder nor a video; use MP4 or photos"
            )
        return load_video(scan, out, max_px)
    if not scan.is_dir():
        raise R2R2RError(
            f"scan {scan} not found; put the photos in inputs/scan/ or the video at inputs/scan.mp4"
        )
    photos = [p for p in scan.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES]
    videos = [p for p in scan.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES]
    if not photos and len(videos) == 1:
        return load_video(videos[0], out, max_px)
    return load_photos(scan, out, max_px)
