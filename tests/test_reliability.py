"""Bad input gets one clear line, a non-zero exit, no traceback, and leaves the workspace untouched.

One table of cases (see ``docs/reliability.md``). Each case damages a copy of a
real task workspace, runs the CLI on it as a user would, and checks:

* the exit code is non-zero (or zero for the few cases documented as a warning
  with a defined fallback);
* stderr holds exactly one ``r2r2r <command>: error: ...`` line matching the
  case's pattern, and no traceback;
* every file of the workspace is byte-for-byte what it was before the run
  (hashes before and after), so no earlier artifact or ``task.json`` is harmed.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import stat
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

Damage = Callable[[Path, Path], list[str]]
"""(task folder, scratch folder) -> CLI arguments after ``r2r2r``."""


@dataclass(frozen=True)
class Case:
    """One bad input and the line the user must see."""

    id: str
    base: str  # "inputs": the example's inputs only; "staged": reconstruct and track done;
    # "planned": and plan; "generated": and generate too
    damage: Damage
    pattern: str
    exit_zero: bool = False
    env: dict[str, str] = field(default_factory=dict)
    known_miss: str = ""  # an open bug: the case runs as xfail with this reason
    non_root: bool = False  # root ignores permission bits, so the case cannot be set up as root


def _edit_task(ws: Path, edit: Callable[[dict], None]) -> None:
    data = json.loads((ws / "task.json").read_text())
    edit(data)
    (ws / "task.json").write_text(json.dumps(data))


def _raw_task(ws: Path, text: str) -> None:
    (ws / "task.json").write_text(text)


def _scan(ws: Path) -> list[Path]:
    return sorted((ws / "inputs" / "scan").iterdir())


# --- scan (r2r2r reconstruct) ---------------------------------------------------------------
def zero_byte_jpeg(ws: Path, _: Path) -> list[str]:
    _scan(ws)[3].write_bytes(b"")
    return ["reconstruct", str(ws)]


def truncated_jpeg(ws: Path, _: Path) -> list[str]:
    f = _scan(ws)[4]
    f.write_bytes(f.read_bytes()[:300])
    return ["reconstruct", str(ws)]


def truncated_png(ws: Path, _: Path) -> list[str]:
    import cv2

    f = _scan(ws)[5]
    png = f.with_suffix(".png")
    image = cv2.imread(str(f))
    assert image is not None
    ok, buf = cv2.imencode(".png", image)
    assert ok
    png.write_bytes(buf.tobytes()[:500])
    f.unlink()
    return ["reconstruct", str(ws)]


def text_named_jpg(ws: Path, _: Path) -> list[str]:
    _scan(ws)[2].write_text("this is not a photo\n" * 50)
    return ["reconstruct", str(ws)]


def two_images(ws: Path, _: Path) -> list[str]:
    for f in _scan(ws)[2:]:
        f.unlink()
    return ["reconstruct", str(ws)]


def empty_scan_folder(ws: Path, _: Path) -> list[str]:
    for f in _scan(ws):
        f.unlink()
    return ["reconstruct", str(ws)]


def duplicate_images(ws: Path, _: Path) -> list[str]:
    files = _scan(ws)
    shutil.copy(files[0], files[0].with_name("copy_of_first.jpg"))
    return ["reconstruct", str(ws)]


def all_black_images(ws: Path, _: Path) -> list[str]:
    import cv2

    black = np.zeros((480, 640, 3), np.uint8)
    for f in _scan(ws):
        noise = np.random.default_rng(len(f.name) + f.stat().st_size).integers(0, 3, black.shape)
        cv2.imwrite(str(f), (black + noise).astype(np.uint8))
    return ["reconstruct", str(ws)]


def different_scenes(ws: Path, _: Path) -> list[str]:
    import cv2

    for i, f in enumerate(_scan(ws)):
        rng = np.random.default_rng(1000 + i)
        img = cv2.resize(
            rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
            (640, 480),
            interpolation=cv2.INTER_CUBIC,
        )
        cv2.imwrite(str(f), img)
    return ["reconstruct", str(ws)]


def missing_scan(ws: Path, _: Path) -> list[str]:
    shutil.rmtree(ws / "inputs" / "scan")
    return ["reconstruct", str(ws)]


# --- task.json --------------------------------------------------------------------------------
def unknown_field(ws: Path, _: Path) -> list[str]:
    _edit_task(ws, lambda d: d["plan"].update(colour="red"))
    return ["plan", str(ws)]


def wrong_type(ws: Path, _: Path) -> list[str]:
    _edit_task(ws, lambda d: d["generate"].update(episodes="many"))
    return ["plan", str(ws)]


def nan_value(ws: Path, _: Path) -> list[str]:
    text = (ws / "task.json").read_text()
    _raw_task(ws, re.sub(r'"min_clearance_m": [0-9.e-]+', '"min_clearance_m": NaN', text))
    return ["plan", str(ws)]


def negative_range(ws: Path, _: Path) -> list[str]:
    _edit_task(ws, lambda d: d["plan"].update(min_clearance_m=-0.5))
    return ["plan", str(ws)]


def min_above_max(ws: Path, _: Path) -> list[str]:
    _edit_task(
        ws, lambda d: d["plan"]["placements"].update(part_0={"x": {"min": 0.2, "max": -0.2}})
    )
    return ["plan", str(ws)]


def future_schema(ws: Path, _: Path) -> list[str]:
    _edit_task(ws, lambda d: d.update(schema_version=7))
    return ["plan", str(ws)]


def not_json(ws: Path, _: Path) -> list[str]:
    _raw_task(ws, '{"name": "pick_toy", ')
    return ["plan", str(ws)]


def missing_task_json(ws: Path, _: Path) -> list[str]:
    (ws / "task.json").unlink()
    return ["plan", str(ws)]


def missing_task_folder(ws: Path, scratch: Path) -> list[str]:
    return ["track", str(scratch / "no_such_task")]


def missing_demo_file(ws: Path, _: Path) -> list[str]:
    _edit_task(ws, lambda d: d["inputs"].update(demo="inputs/nowhere.mp4"))
    return ["track", str(ws)]


def unknown_robot(ws: Path, _: Path) -> list[str]:
    _edit_task(ws, lambda d: d["plan"]["robot"].update(name="wall-e"))
    return ["plan", str(ws)]


def out_of_reach(ws: Path, _: Path) -> list[str]:
    far = {"x": {"min": 3.0, "max": 3.2}, "y": {"min": 3.0, "max": 3.2}}
    _edit_task(ws, lambda d: d["plan"]["placements"].update(part_0=far))
    return ["plan", str(ws)]


def zero_episodes(ws: Path, _: Path) -> list[str]:
    return ["plan", str(ws), "--episodes", "0"]


# --- demo video (r2r2r track) -------------------------------------------------------------
def video_no_frames(ws: Path, _: Path) -> list[str]:
    (ws / "inputs" / "demo.mp4").write_bytes(b"")
    return ["track", str(ws)]


def truncated_mp4(ws: Path, _: Path) -> list[str]:
    f = ws / "inputs" / "demo.mp4"
    f.write_bytes(f.read_bytes()[:2000])
    return ["track", str(ws)]


def text_named_mp4(ws: Path, _: Path) -> list[str]:
    (ws / "inputs" / "demo.mp4").write_text("not a video")
    return ["track", str(ws)]


def _write_video(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> None:
    import av

    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=int(fps))
        stream.width, stream.height = frames[0].shape[1], frames[0].shape[0]
        stream.pix_fmt = "yuv420p"
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def video_of_other_scene(ws: Path, _: Path) -> list[str]:
    rng = np.random.default_rng(3)
    base = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    frames = [np.roll(base, 2 * i, axis=1) for i in range(45)]
    _write_video(ws / "inputs" / "demo.mp4", frames)
    return ["track", str(ws)]


def video_no_motion(ws: Path, _: Path) -> list[str]:
    import av

    with av.open(str(ws / "inputs" / "demo.mp4")) as src:
        first = next(src.decode(video=0)).to_ndarray(format="rgb24")
    _write_video(ws / "inputs" / "demo.mp4", [first] * 60)
    return ["track", str(ws)]


def stage_out_of_order(ws: Path, _: Path) -> list[str]:
    return ["track", str(ws)]


# --- outputs (r2r2r export) ------------------------------------------------------------------
def output_is_a_file(ws: Path, scratch: Path) -> list[str]:
    target = scratch / "a_file"
    target.write_text("x")
    return ["export", str(ws), "--out", str(target)]


def output_read_only(ws: Path, scratch: Path) -> list[str]:
    target = scratch / "locked"
    target.mkdir()
    target.chmod(stat.S_IRUSR | stat.S_IXUSR)
    return ["export", str(ws), "--out", str(target / "dataset")]


def export_before_generate(ws: Path, scratch: Path) -> list[str]:
    return ["export", str(ws), "--out", str(scratch / "out")]


def validate_not_a_dataset(ws: Path, scratch: Path) -> list[str]:
    (scratch / "junk").mkdir()
    return ["validate", str(scratch / "junk")]


def disk_full_save(ws: Path, _: Path) -> list[str]:
    # --episodes saves task.json; the shim makes every write to a task.json temp file fail with ENOSPC.
    return ["plan", str(ws), "--episodes", "3"]


CASES: list[Case] = [
    Case("zero-byte jpeg", "inputs", zero_byte_jpeg, r"cannot be read|empty|0 bytes"),
    Case("truncated jpeg", "inputs", truncated_jpeg, r"cannot be read|truncated|corrupt"),
    Case("truncated png", "inputs", truncated_png, r"cannot be read|truncated|corrupt"),
    Case("text file named .jpg", "inputs", text_named_jpg, r"cannot be read|not an image"),
    Case("scan of 2 images", "inputs", two_images, r"2 photos|at least"),
    Case("empty scan folder", "inputs", empty_scan_folder, r"0 photos|no photos|at least"),
    Case("duplicate images", "inputs", duplicate_images, r"same file|duplicate"),
    Case("all-black images", "inputs", all_black_images, r"featur|textur|dark|register|black"),
    Case("images of different scenes", "inputs", different_scenes, r"register|overlap|match"),
    Case("scan missing", "inputs", missing_scan, r"not found"),
    Case("task.json unknown field", "staged", unknown_field, r"unknown field 'plan\.colour'"),
    Case("task.json wrong type", "staged", wrong_type, r"generate\.episodes"),
    Case("task.json NaN", "staged", nan_value, r"NaN"),
    Case("task.json negative value", "staged", negative_range, r"plan\.min_clearance_m"),
    Case(
        "task.json min > max",
        "staged",
        min_above_max,
        r"plan\.placements\.part_0\.x.*must not exceed",
    ),
    Case("task.json future schema_version", "staged", future_schema, r"schema_version 7.*upgrade"),
    Case("task.json not JSON", "staged", not_json, r"not valid JSON"),
    Case("task.json missing", "staged", missing_task_json, r"no task\.json"),
    Case("task folder missing", "staged", missing_task_folder, r"does not exist"),
    Case("missing referenced demo file", "staged", missing_demo_file, r"nowhere\.mp4.*not found"),
    Case("unknown robot name", "staged", unknown_robot, r"wall-e.*(panda|known|one of)"),
    Case("placement out of reach", "planned", out_of_reach, r"reach|no valid|0/"),
    Case("zero episodes requested", "staged", zero_episodes, r"episodes|at least 1|positive"),
    Case("video with no frames", "staged", video_no_frames, r"empty|no frames"),
    Case("truncated mp4", "staged", truncated_mp4, r"cannot read|no video|re-export|no frames"),
    Case("text file named .mp4", "staged", text_named_mp4, r"cannot read|no video|re-export"),
    Case(
        "video of a different scene",
        "staged",
        video_of_other_scene,
        r"not found|never found|scanned scene",
    ),
    Case(
        "video with no motion",
        "staged",
        video_no_motion,
        r"no part moves|no motion",
    ),
    Case("stage run out of order", "inputs", stage_out_of_order, r"needs 'reconstruct' first"),
    Case("export output is a file", "generated", output_is_a_file, r"file|not a folder|exists"),
    Case(
        "export output read-only",
        "generated",
        output_read_only,
        r"writ|permission|read-only",
        non_root=True,
    ),
    Case("export before generate", "staged", export_before_generate, r"generate"),
    Case("validate a non-dataset", "staged", validate_not_a_dataset, r"not a LeRobot dataset"),
    Case(
        "disk full while saving task.json",
        "staged",
        disk_full_save,
        r"(space|ENOSPC|No space)",
        env={"R2R2R_TEST_ENOSPC": "task.json"},
    ),
]

_SHIM = """
import errno, os, sys
target = os.environ.get("R2R2R_TEST_ENOSPC")
if target:
    _real_open = os.fdopen
    import tempfile
    _mkstemp = tempfile.mkstemp
    def _full(*a, **k):
        fd, path = _mkstemp(*a, **k)
        if os.path.basename(path).startswith("." + target):
            os.close(fd)
            os.unlink(path)
            raise OSError(errno.ENOSPC, "No space left on device")
        return fd, path
    tempfile.mkstemp = _full
from pipeline.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _digest(root: Path) -> dict[str, str]:
    """sha256 of every artifact; ``cache/`` is derived and disposable by contract (docs/formats.md)."""
    out: dict[str, str] = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink() and p.relative_to(root).parts[0] != "cache":
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def inputs_task(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small pick_toy example with its inputs only (no stage run yet)."""
    from pipeline.synthetic import build_example

    return build_example("pick_toy", size="small").root


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    [
        pytest.param(c, marks=pytest.mark.xfail(reason=c.known_miss)) if c.known_miss else c
        for c in CASES
    ],
    ids=[c.id for c in CASES],
)
def test_bad_input_gives_one_clear_line(
    case: Case, inputs_task: Path, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    if case.non_root and os.geteuid() == 0:
        pytest.skip(
            "running as root: permission bits do not stop root, so a read-only folder cannot be made"
        )
    base = inputs_task if case.base == "inputs" else request.getfixturevalue(f"{case.base}_toy")
    ws = tmp_path / "task"
    shutil.copytree(base, ws, ignore=shutil.ignore_patterns("dataset.partial"))
    if case.base == "inputs":
        for sub in ("assets", "track", "plans", "dataset"):
            shutil.rmtree(ws / sub, ignore_errors=True)
            (ws / sub).mkdir()
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    args = case.damage(ws, scratch)
    before = _digest(ws)
    env = {**os.environ, **case.env, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-c", _SHIM, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        cwd=ROOT,
    )
    for p in scratch.rglob("*"):
        p.chmod(stat.S_IRWXU)  # let pytest clean up the read-only folder
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if re.match(r"^r2r2r \w+: error: ", line)]
    if case.exit_zero:
        assert proc.returncode == 0, proc.stderr[-2000:]
    else:
        assert proc.returncode != 0, (proc.stdout[-2000:], proc.stderr[-2000:])
        assert len(errors) == 1, proc.stderr[-2000:]
        assert re.search(case.pattern, errors[0], re.IGNORECASE), errors[0]
    after = _digest(ws)
    assert after == before, sorted(set(after.items()) ^ set(before.items()))[:10]


def test_the_table_has_thirty_cases() -> None:
    assert len(CASES) >= 30
    assert len({c.id for c in CASES}) == len(CASES)
