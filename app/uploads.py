"""Turning uploaded bytes into a new task workspace, safely.

Everything a browser sends is untrusted: the type is sniffed from magic bytes
(never the file name), sizes are capped, a zip is checked member by member
(no absolute paths, no ``..``, no symlinks, no zip bombs) before anything is
written, and every file lands inside the new task folder
(:meth:`Workspace.inside`). The task name is validated with
:func:`pipeline.task.valid_task_name` before it is joined to any path.
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import stat
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

from pipeline.errors import R2R2RError
from pipeline.task import Inputs, Task, Workspace, valid_task_name
from pipeline.task._atomic import write_bytes_atomic

Kind = Literal["zip", "jpeg", "png", "mp4", "mkv", "avi", "unknown"]
VIDEO_KINDS: tuple[Kind, ...] = ("mp4", "mkv", "avi")
IMAGE_KINDS: tuple[Kind, ...] = ("jpeg", "png")


@dataclass(frozen=True)
class UploadLimits:
    """Caps on what a browser may send and what a zip may expand to.

    Attributes:
        max_upload_bytes: Largest single upload (the scan zip or a video).
        max_unzipped_bytes: Sum of the sizes of the extracted members.
        max_member_bytes: Largest single extracted member.
        max_members: Most entries a zip may hold.
        max_ratio: Largest uncompressed/compressed ratio of a member (photos
            compress ~1:1; a bomb compresses 1000:1).
        min_images: Fewest photos a scan needs.
    """

    max_upload_bytes: int = 2 * 1024**3
    max_unzipped_bytes: int = 4 * 1024**3
    max_member_bytes: int = 128 * 1024**2
    max_members: int = 5000
    max_ratio: float = 50.0
    min_images: int = 3


def sniff(head: bytes) -> Kind:
    """The file type from its first bytes (magic numbers), whatever its name says."""
    if head.startswith(b"PK\x03\x04") or head.startswith(b"PK\x05\x06"):
        return "zip"
    if head.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if len(head) >= 12 and head[4:8] == b"ftyp":
        return "mp4"  # ISO base media: mp4, mov, m4v
    if head.startswith(b"\x1a\x45\xdf\xa3"):
        return "mkv"  # EBML: Matroska, WebM
    if head.startswith(b"RIFF") and head[8:12] == b"AVI ":
        return "avi"
    return "unknown"


def check_size(content: bytes, limits: UploadLimits, what: str) -> None:
    """Raise when an upload is empty or over the cap."""
    if not content:
        raise R2R2RError(f"the {what} upload is empty; choose the file again")
    if len(content) > limits.max_upload_bytes:
        raise R2R2RError(
            f"the {what} is {len(content) / 1e6:.0f} MB, over the {limits.max_upload_bytes / 1e6:.0f} MB limit; "
            "trim it or copy it into the task folder by hand"
        )


def check_video(content: bytes, limits: UploadLimits, what: str = "demo video") -> Kind:
    """Sniff and size-check a video upload; returns its container kind."""
    check_size(content, limits, what)
    kind = sniff(content[:16])
    if kind not in VIDEO_KINDS:
        raise R2R2RError(
            f"the {what} is not a video (found {kind} data); upload an MP4, MOV, MKV, WebM or AVI"
        )
    return kind


@dataclass(frozen=True)
class ScanUpload:
    """A checked scan: a zip of photos or one video.

    Attributes:
        kind: ``"zip"`` or a video kind.
        images: For a zip: ``(safe file name, bytes)`` of every photo, in archive order.
        video: For a video: its bytes.
        ignored: Members skipped (folders, non-images, macOS metadata).
    """

    kind: Kind
    images: tuple[tuple[str, bytes], ...] = ()
    video: bytes = b""
    ignored: int = 0


_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def _safe_member_name(name: str, kind: Kind, taken: set[str]) -> str:
    stem = _SAFE.sub("_", PurePosixPath(name).stem).strip("._") or "image"
    ext = ".jpg" if kind == "jpeg" else ".png"
    candidate, n = f"{stem[:80]}{ext}", 1
    while candidate.lower() in taken:
        n += 1
        candidate = f"{stem[:80]}_{n}{ext}"
    taken.add(candidate.lower())
    return candidate


def _check_member(info: zipfile.ZipInfo, limits: UploadLimits) -> None:
    name = info.filename
    path = PurePosixPath(name.replace("\\", "/"))
    if name.startswith(("/", "\\")) or path.is_absolute() or re.match(r"^[A-Za-z]:", name):
        raise R2R2RError(
            f"the scan zip holds an absolute path '{name}'; re-create the zip from the photo folder"
        )
    if ".." in path.parts:
        raise R2R2RError(
            f"the scan zip holds a path with '..' ('{name}'); re-create the zip from the photo folder"
        )
    mode = info.external_attr >> 16
    if stat.S_ISLNK(mode):
        raise R2R2RError(f"the scan zip holds a symlink '{name}'; zip the photos themselves")
    if info.flag_bits & 0x1:
        raise R2R2RError("the scan zip is encrypted; zip the photos without a password")
    if info.file_size > limits.max_member_bytes:
        raise R2R2RError(
            f"'{name}' in the scan zip is {info.file_size / 1e6:.0f} MB, over the "
            f"{limits.max_member_bytes / 1e6:.0f} MB per-photo limit"
        )
    if info.file_size > max(info.compress_size, 1) * limits.max_ratio and info.file_size > 1 << 20:
        raise R2R2RError(
            f"'{name}' in the scan zip expands {info.file_size / max(info.compress_size, 1):.0f}x; refusing a zip bomb"
        )


def _read_capped(zf: zipfile.ZipFile, info: zipfile.ZipInfo, cap: int) -> bytes:
    # The sizes in a zip's headers can lie; count what decompression actually yields.
    out = io.BytesIO()
    with zf.open(info) as fh:
        while chunk := fh.read(1 << 20):
            out.write(chunk)
            if out.tell() > cap:
                raise R2R2RError(
                    f"'{info.filename}' in the scan zip expands past its declared size; refusing it"
                )
    return out.getvalue()


def check_scan(content: bytes, limits: UploadLimits) -> ScanUpload:
    """Validate a scan upload (a zip of photos or a video) without writing anything.

    Raises:
        R2R2RError: naming the first problem.
    """
    check_size(content, limits, "scan")
    kind = sniff(content[:16])
    if kind in VIDEO_KINDS:
        return ScanUpload(kind=kind, video=content)
    if kind != "zip":
        raise R2R2RError(f"the scan is neither a zip of photos nor a video (found {kind} data)")
    try:
        zf = zipfile.ZipFile(io.BytesIO(content))
    except zipfile.BadZipFile as exc:
        raise R2R2RError(f"the scan zip is damaged ({exc}); re-create it") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > limits.max_members:
            raise R2R2RError(
                f"the scan zip has {len(infos)} entries, over the {limits.max_members} limit"
            )
        for info in infos:
            _check_member(info, limits)
        declared = sum(i.file_size for i in infos)
        if declared > limits.max_unzipped_bytes:
            raise R2R2RError(
                f"the scan zip expands to {declared / 1e9:.1f} GB, over the {limits.max_unzipped_bytes / 1e9:.1f} GB limit"
            )
        images: list[tuple[str, bytes]] = []
        taken: set[str] = set()
        ignored, total = 0, 0
        for info in infos:
            parts = PurePosixPath(info.filename).parts
            if info.is_dir() or any(p.startswith(("__MACOSX", "._")) for p in parts):
                ignored += 0 if info.is_dir() else 1
                continue
            try:
                data = _read_capped(zf, info, info.file_size)
            except (zipfile.BadZipFile, OSError, EOFError) as exc:
                raise R2R2RError(
                    f"'{info.filename}' in the scan zip is damaged ({exc}); re-create the zip"
                ) from None
            total += len(data)
            if total > limits.max_unzipped_bytes:
                raise R2R2RError("the scan zip expands past its size limit; refusing it")
            member_kind = sniff(data[:16])
            if member_kind not in IMAGE_KINDS:
                ignored += 1
                continue
            images.append((_safe_member_name(info.filename, member_kind, taken), data))
    if len(images) < limits.min_images:
        raise R2R2RError(
            f"the scan zip holds {len(images)} photo(s) (JPEG/PNG); a scan needs at least {limits.min_images}"
        )
    return ScanUpload(kind="zip", images=tuple(images), ignored=ignored)


_VIDEO_EXT = {"mp4": ".mp4", "mkv": ".mkv", "avi": ".avi"}


def create_task_from_uploads(
    tasks_dir: Path,
    name: str,
    scan: ScanUpload,
    demo: bytes,
    *,
    instruction: str = "",
    limits: UploadLimits | None = None,
) -> Workspace:
    """Make ``tasks_dir/<name>`` with the scan and demo in their places and a fresh ``task.json``.

    The folder is assembled under a temporary name beside it and renamed into
    place at the end, so a failure leaves nothing half-made.

    Raises:
        R2R2RError: bad name, an existing task, or an invalid upload.
    """
    limits = limits or UploadLimits()
    if not valid_task_name(name):
        raise R2R2RError(
            f"'{name}' is not a valid task name; use lower-case letters, digits, '-' and '_' (starting alphanumeric)"
        )
    demo_kind = check_video(demo, limits)
    tasks_dir = Path(tasks_dir).expanduser().resolve()
    tasks_dir.mkdir(parents=True, exist_ok=True)
    final = tasks_dir / name
    if final.exists():
        raise R2R2RError(
            f"a task named '{name}' already exists in {tasks_dir}; pick another name or open it"
        )
    scan_rel = "inputs/scan" if scan.kind == "zip" else f"inputs/scan{_VIDEO_EXT[scan.kind]}"
    demo_rel = f"inputs/demo{_VIDEO_EXT[demo_kind]}"
    staging = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".new", dir=tasks_dir))
    try:
        task = Task(name=name, instruction=instruction, inputs=Inputs(scan=scan_rel, demo=demo_rel))
        ws = Workspace.create(staging, task, exist_ok=True)
        if scan.kind == "zip":
            folder = ws.inside(scan_rel)
            folder.mkdir(parents=True, exist_ok=True)
            for file_name, data in scan.images:
                write_bytes_atomic(ws.inside(f"{scan_rel}/{file_name}"), data)
        else:
            write_bytes_atomic(ws.inside(scan_rel), scan.video)
        write_bytes_atomic(ws.inside(demo_rel), demo)
        staging.rename(final)
    except BaseException:
        with contextlib.suppress(OSError):
            shutil.rmtree(staging)
        raise
    return Workspace.open(final)
