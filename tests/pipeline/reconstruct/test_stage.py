"""The stage fails cleanly on bad input and leaves earlier assets untouched."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import R2R2RError
from pipeline.reconstruct import run_reconstruct
from pipeline.task import Task, Workspace, stage_status


def test_bad_scan_leaves_previous_assets(tmp_path):
    import cv2

    ws = Workspace.create(tmp_path / "t", Task(name="t"))
    scan = ws.root / "inputs" / "scan"
    scan.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(8):
        cv2.imwrite(str(scan / f"s{i}.jpg"), rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    good = ws.assets_dir / "parts.json"
    good.write_text('{"parts": []}')
    with pytest.raises(R2R2RError, match="at least 15"):
        run_reconstruct(ws)
    assert good.read_text() == '{"parts": []}'
    assert stage_status(ws, "reconstruct") == "missing"
    assert not [p for p in ws.root.iterdir() if p.name.startswith(".assets")]


def test_unrelated_photos_fail_at_sfm(tmp_path):
    import cv2

    ws = Workspace.create(tmp_path / "t", Task(name="t"))
    scan = ws.root / "inputs" / "scan"
    scan.mkdir(parents=True)
    rng = np.random.default_rng(1)
    for i in range(15):
        cv2.imwrite(
            str(scan / f"s{i:02d}.png"), rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
        )
    with pytest.raises(R2R2RError, match=r"registered|overlap"):
        run_reconstruct(ws)
