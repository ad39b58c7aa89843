"""The whole path on a real (synthetic) capture: scan + demo -> assets -> track -> plans -> dataset."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from pipeline.export.validate import validate_dataset
from pipeline.generate import run_generate
from pipeline.task import STAGES, Workspace, stage_status


@pytest.mark.slow
def test_scan_and_demo_become_a_valid_lerobot_dataset(
    generated_toy: Path, copy_task: Callable[[Path], Path]
) -> None:
    ws = Workspace.open(copy_task(generated_toy))
    for stage in ("reconstruct", "track", "plan", "generate"):
        assert stage_status(ws, stage) == "fresh", stage

    parts = (ws.assets_dir / "parts.json").read_text()
    assert json.loads(parts)["parts"]
    track = np.load(ws.track_dir / "track.npz")
    assert track["T_world_part"].ndim == 3
    assert np.isfinite(track["T_world_part"]).all()
    plans = sorted(ws.plans_dir.glob("episode_*.npz"))
    assert plans, (ws.plans_dir / "rejected.json").read_text()

    result = run_generate(ws, workers=1)  # fresh: nothing is redone
    assert result.up_to_date
    assert result.episodes == min(2, len(plans))
    report = validate_dataset(ws.dataset_dir)
    assert report.ok, report.table()
    assert set(STAGES) == {"reconstruct", "track", "plan", "generate"}
