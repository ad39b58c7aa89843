"""The numbered examples run as written: they are the library's documentation."""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from pipeline import Workspace
from pipeline.export import validate_dataset

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(stem: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(stem, EXAMPLES / f"{stem}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_examples_are_numbered_and_documented() -> None:
    files = sorted(EXAMPLES.glob("*.py"))
    assert [f.name[:3] for f in files] == [f"{i:02d}_" for i in range(1, len(files) + 1)]
    for f in files:
        module = _example(f.stem)
        assert module.__doc__ and len(module.__doc__.split()) > 30, f.name
        assert callable(module.main), f.name


@pytest.mark.slow
def test_scan_to_dataset_writes_what_it_says(
    staged_toy: Path, copy_task: Callable[[Path], Path], tmp_path: Path, capsys
) -> None:
    ws = Workspace.open(copy_task(staged_toy))
    out = _example("02_scan_to_dataset").scan_to_dataset(
        ws, robot="panda", episodes=2, size=64, out=tmp_path / "exported"
    )
    printed = capsys.readouterr().out
    assert out is not None and validate_dataset(out).ok
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2
    assert "reconstruct: " in printed and "plan: " in printed and "export: 2 episode(s)" in printed
    task = ws.load()
    assert task.render.width == task.render.height == 64 and task.plan.robot.name == "panda"


@pytest.mark.slow
def test_review_marks_the_first_low_segment_bad_and_the_next_run_honours_it(
    staged_toy: Path, copy_task: Callable[[Path], Path]
) -> None:
    ws = Workspace.open(copy_task(staged_toy))
    before, after = _example("03_review_a_track").review(ws)
    assert before["low_confidence"], "the fixture toy has a low-confidence segment to mark"
    first = before["low_confidence"][0]
    (bad,) = ws.load().track.bad
    assert (bad.part, bad.frames.start, bad.frames.stop) == (
        first["part"],
        first["start"],
        first["stop"],
    )
    parts = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
    track = np.load(ws.track_dir / "track.npz")
    p = [{q["id"]: q["name"] for q in parts}[int(i)] for i in track["part_ids"]].index(
        first["part"]
    )
    frames = slice(first["start"], first["stop"])
    assert not track["valid"][frames, p].any()  # the marked frames are filled, not measured
    # Filled frames stay below the threshold, so the app keeps showing them for review.
    assert any(
        s["part"] == first["part"] and s["start"] <= first["start"] and first["stop"] <= s["stop"]
        for s in after["low_confidence"]
    )
