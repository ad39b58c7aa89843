"""Uploads: type sniffing by magic bytes, zip checks (paths, symlinks, bombs), task creation inside its folder."""

from __future__ import annotations

import io
import stat
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.uploads import UploadLimits, check_scan, check_video, create_task_from_uploads, sniff
from pipeline.errors import R2R2RError
from pipeline.task import Workspace

MP4 = b"\x00\x00\x00\x18ftypmp42" + bytes(64)


def _jpeg(value: int = 128) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((16, 16, 3), value, np.uint8))
    assert ok
    return buf.tobytes()


def _zip(members: dict[str, bytes], *, symlink: str | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        if symlink is not None:
            info = zipfile.ZipInfo(symlink)
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            zf.writestr(info, "/etc/passwd")
    return buf.getvalue()


def test_sniff_uses_magic_bytes_not_names() -> None:
    assert sniff(_jpeg()[:16]) == "jpeg"
    assert sniff(b"\x89PNG\r\n\x1a\n" + bytes(8)) == "png"
    assert sniff(MP4[:16]) == "mp4"
    assert sniff(b"\x1a\x45\xdf\xa3" + bytes(12)) == "mkv"
    assert sniff(b"RIFF\x00\x00\x00\x00AVI LIST") == "avi"
    assert sniff(_zip({"a.jpg": _jpeg()})[:16]) == "zip"
    assert sniff(b"#!/bin/sh\necho hi") == "unknown"


def test_a_good_scan_zip_keeps_only_photos() -> None:
    photos = {f"scan/IMG_{i}.JPG": _jpeg(i * 10) for i in range(4)}
    scan = check_scan(
        _zip({**photos, "notes.txt": b"hello", "__MACOSX/._IMG_0.JPG": b"junk"}), UploadLimits()
    )
    assert scan.kind == "zip"
    assert [n for n, _ in scan.images] == ["IMG_0.jpg", "IMG_1.jpg", "IMG_2.jpg", "IMG_3.jpg"]
    assert scan.ignored == 2


@pytest.mark.parametrize(
    ("name", "why"),
    [("../evil.jpg", r"'\.\.'"), ("/etc/evil.jpg", "absolute"), ("C:/evil.jpg", "absolute")],
)
def test_scan_zip_rejects_escaping_paths(name: str, why: str) -> None:
    with pytest.raises(R2R2RError, match=why):
        check_scan(_zip({"a.jpg": _jpeg(), "b.jpg": _jpeg(), name: _jpeg()}), UploadLimits())


def test_scan_zip_rejects_symlinks() -> None:
    with pytest.raises(R2R2RError, match="symlink"):
        check_scan(
            _zip({"a.jpg": _jpeg(), "b.jpg": _jpeg(), "c.jpg": _jpeg()}, symlink="link.jpg"),
            UploadLimits(),
        )


def test_scan_zip_rejects_bombs() -> None:
    bomb = _zip({"a.jpg": _jpeg(), "zeros.jpg": bytes(8 * 1024**2)})
    with pytest.raises(R2R2RError, match="zip bomb"):
        check_scan(bomb, UploadLimits())
    with pytest.raises(R2R2RError, match="limit"):
        check_scan(
            _zip({f"{i}.jpg": _jpeg() for i in range(5)}), UploadLimits(max_unzipped_bytes=1000)
        )
    with pytest.raises(R2R2RError, match="entries"):
        check_scan(_zip({f"{i}.jpg": _jpeg() for i in range(5)}), UploadLimits(max_members=3))


def test_uploads_are_size_capped_and_typed() -> None:
    with pytest.raises(R2R2RError, match="limit"):
        check_video(MP4, UploadLimits(max_upload_bytes=10))
    with pytest.raises(R2R2RError, match="not a video"):
        check_video(_jpeg(), UploadLimits())
    with pytest.raises(R2R2RError, match="empty"):
        check_video(b"", UploadLimits())
    with pytest.raises(R2R2RError, match="neither"):
        check_scan(b"plain text, named scan.zip", UploadLimits())
    with pytest.raises(R2R2RError, match="at least 3"):
        check_scan(_zip({"a.jpg": _jpeg(), "b.txt": b"x"}), UploadLimits())


def test_create_task_writes_inside_the_new_folder(tmp_path: Path) -> None:
    scan = check_scan(_zip({f"p/{i}.jpg": _jpeg() for i in range(3)}), UploadLimits())
    ws = create_task_from_uploads(tmp_path, "my-task", scan, MP4, instruction="pick it")
    assert ws.root == (tmp_path / "my-task").resolve()
    task = ws.load()
    assert (task.name, task.instruction, task.inputs.demo) == (
        "my-task",
        "pick it",
        "inputs/demo.mp4",
    )
    assert sorted(p.name for p in (ws.root / "inputs" / "scan").iterdir()) == [
        "0.jpg",
        "1.jpg",
        "2.jpg",
    ]
    assert (ws.root / "inputs" / "demo.mp4").read_bytes() == MP4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my-task"]  # no staging left behind


@pytest.mark.parametrize("name", ["../escape", "Bad Name", "", "a/b", ".hidden", "x" * 65])
def test_create_task_rejects_bad_names(tmp_path: Path, name: str) -> None:
    scan = check_scan(_zip({f"{i}.jpg": _jpeg() for i in range(3)}), UploadLimits())
    with pytest.raises(R2R2RError, match="not a valid task name"):
        create_task_from_uploads(tmp_path / "tasks", name, scan, MP4)
    assert not (tmp_path / "escape").exists()


def test_create_task_refuses_an_existing_task(tmp_path: Path) -> None:
    scan = check_scan(_zip({f"{i}.jpg": _jpeg() for i in range(3)}), UploadLimits())
    create_task_from_uploads(tmp_path, "t1", scan, MP4)
    with pytest.raises(R2R2RError, match="already exists"):
        create_task_from_uploads(tmp_path, "t1", scan, MP4)
    assert Workspace.open(tmp_path / "t1").load().name == "t1"


def test_a_video_scan_becomes_inputs_scan_video(tmp_path: Path) -> None:
    scan = check_scan(MP4, UploadLimits())
    ws = create_task_from_uploads(tmp_path, "vid", scan, MP4)
    assert ws.load().inputs.scan == "inputs/scan.mp4"
    assert (ws.root / "inputs" / "scan.mp4").is_file()
