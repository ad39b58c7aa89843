"""``run_generate``: a real LeRobot dataset, freshness, cancel and resume, a killed run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pipeline.errors import R2R2RError
from pipeline.export import _sidecar as sidecar
from pipeline.export._lerobot import open_dataset
from pipeline.generate import GenerateResult, run_generate
from pipeline.progress import ProgressEvent
from pipeline.render import episode_seed
from pipeline.task import Workspace, stage_status
from pipeline.task.freshness import MANIFEST

from ..render._fixture import make_workspace

ROOT = Path(__file__).resolve().parents[3]


def _task(root: Path) -> Workspace:
    # Four requested, episode 2 rejected by the "planner": three to render.
    return make_workspace(root, episodes=4, frames=8, size=32, rejected=(2,))


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[Workspace, GenerateResult]:
    ws = _task(tmp_path_factory.mktemp("stage") / "task")
    result = run_generate(ws, workers=2)
    return ws, result


def _records(dataset: Path) -> list[sidecar.EpisodeRecord]:
    return sidecar.read_episode_records(dataset)


@pytest.mark.slow
def test_generate_writes_every_valid_episode_into_a_lerobot_dataset(
    finished: tuple[Workspace, GenerateResult],
) -> None:
    ws, result = finished
    assert result.written == 3 and result.episodes == 3 and result.missing == 1
    assert (ws.dataset_dir / MANIFEST).is_file() and stage_status(ws, "generate") == "fresh"
    ds = open_dataset(ws.dataset_dir)
    assert ds.meta.total_episodes == 3 and ds.meta.total_frames == 3 * 8
    assert {"observation.images.demo", "observation.images.side"} <= set(ds.meta.features)
    first: Any = ds[0]
    assert first["task"] == "put the cube on the pad"
    records = _records(ws.dataset_dir)
    assert [r.index for r in records] == [0, 1, 3]
    assert [r.seed for r in records] == [episode_seed(7, i) for i in (0, 1, 3)]
    assert all(r.grasped == ["cube"] for r in records)
    assert records[0].randomisation["cameras"]["demo"]["rotation_deg"] <= 5.0
    manifest = json.loads((ws.dataset_dir / MANIFEST).read_text())
    assert manifest["episodes"] == 3 and manifest["cameras"] == ["demo", "side"]


@pytest.mark.slow
def test_a_fresh_dataset_is_not_rendered_again(finished: tuple[Workspace, GenerateResult]) -> None:
    ws, _ = finished
    events: list[ProgressEvent] = []
    again = run_generate(ws, progress=events.append)
    assert again.up_to_date and again.written == 0 and again.episodes == 3
    assert events[-1].message == "up to date"


@pytest.mark.slow
def test_cancel_then_resume_keeps_what_was_written_and_matches_an_uninterrupted_run(
    tmp_path: Path, finished: tuple[Workspace, GenerateResult]
) -> None:
    ws = _task(tmp_path / "task")
    cancel = threading.Event()

    def on_event(event: ProgressEvent) -> None:
        if event.done >= 1:
            cancel.set()

    first = run_generate(ws, progress=on_event, cancel=cancel, workers=1)
    assert first.cancelled and 1 <= first.episodes < 3
    assert not (ws.dataset_dir / MANIFEST).exists()
    second = run_generate(ws, workers=1)
    assert not second.cancelled and second.resumed == first.episodes
    assert second.resumed + second.written == 3 == second.episodes
    reference = _records(finished[0].dataset_dir)
    got = _records(ws.dataset_dir)
    assert [(r.index, r.seed, r.randomisation) for r in got] == [
        (r.index, r.seed, r.randomisation) for r in reference
    ]


@pytest.mark.slow
def test_a_killed_run_resumed_keeps_finished_episodes_and_no_partial_one(tmp_path: Path) -> None:
    ws = _task(tmp_path / "task")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [
        sys.executable,
        "-m",
        "pipeline.cli",
        "generate",
        str(ws.root),
        "--workers",
        "1",
        "--shard-size",
        "1",
    ]
    proc = subprocess.Popen(
        cmd,
        env=env,
        cwd=ROOT,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    partial = ws.root / "dataset.partial"
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            checkpoint = sidecar.read_checkpoint(partial) if partial.is_dir() else None
            if checkpoint is not None and checkpoint.episodes >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be killed"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    result = run_generate(ws, workers=1)
    assert result.resumed >= 1 and result.resumed + result.written == 3 == result.episodes
    records = _records(ws.dataset_dir)
    assert [r.index for r in records] == [0, 1, 3]
    ds = open_dataset(ws.dataset_dir)
    assert ds.meta.total_frames == 3 * 8
    lengths = np.bincount(np.asarray(ds.hf_dataset["episode_index"]))
    assert lengths.tolist() == [8, 8, 8]


def test_generate_needs_plans_first(tmp_path: Path) -> None:
    ws = _task(tmp_path / "task")
    (ws.plans_dir / MANIFEST).unlink()
    with pytest.raises(R2R2RError, match="r2r2r plan"):
        run_generate(ws)


def test_no_valid_plan_is_a_user_error(tmp_path: Path) -> None:
    ws = make_workspace(tmp_path / "task", episodes=2, frames=8, size=32, rejected=(0, 1))
    with pytest.raises(R2R2RError, match="no valid plans"):
        run_generate(ws)


@pytest.mark.slow
def test_physics_check_is_recorded_with_each_episode(tmp_path: Path) -> None:
    ws = make_workspace(tmp_path / "task", episodes=1, frames=8, size=32)
    task = ws.load()
    task.generate.physics_check = True
    ws.save(task)
    result = run_generate(ws, workers=1)
    assert result.engine is not None and result.engine.physics_passed is not None
    records = _records(ws.dataset_dir)
    assert len(records) == 1 and records[0].physics is not None
    assert set(records[0].physics) >= {"ok", "final_error_m"}
