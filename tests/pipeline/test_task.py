"""task.json: validation errors name the field, saves are atomic, stages know freshness."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import R2R2RError
from pipeline.task import (
    Task,
    Workspace,
    dump_task,
    inputs_digest,
    load_task,
    parse_task,
    require_upstream,
    save_task,
    stage_status,
    write_manifest,
)
from pipeline.task.sections import Placement, Range


def _error(text: str) -> str:
    with pytest.raises(R2R2RError) as info:
        parse_task(text)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_unknown_field_is_named() -> None:
    assert "unknown field 'plan.colour'" in _error('{"name": "t", "plan": {"colour": 1}}')


def test_nan_and_infinity_are_rejected() -> None:
    assert "NaN" in _error('{"name": "t", "plan": {"min_clearance_m": NaN}}')
    assert "Infinity" in _error('{"name": "t", "plan": {"min_clearance_m": Infinity}}')


def test_wrong_type_is_named() -> None:
    assert "generate.episodes" in _error('{"name": "t", "generate": {"episodes": "many"}}')


def test_min_above_max_and_negative_values() -> None:
    bad_range = '{"name": "t", "plan": {"placements": {"mug": {"x": {"min": 0.2, "max": 0.1}}}}}'
    assert "plan.placements.mug.x" in _error(bad_range)
    assert "min_clearance_m" in _error('{"name": "t", "plan": {"min_clearance_m": -1}}')


def test_future_schema_version_asks_to_upgrade() -> None:
    assert "upgrade r2r2r" in _error('{"name": "t", "schema_version": 99}')


def test_bad_name_and_escaping_inputs() -> None:
    assert "name" in _error('{"name": "../etc"}')
    assert "inputs.scan" in _error('{"name": "t", "inputs": {"scan": "/etc/passwd"}}')


def test_round_trip_through_disk(tmp_path: Path) -> None:
    task = Task(name="mug", instruction="put the mug on the coffee maker")
    task.plan.placements["mug"] = Placement(x=Range(min=-0.1, max=0.1))
    save_task(task, tmp_path / "task.json")
    assert load_task(tmp_path / "task.json") == task
    assert not list(tmp_path.glob(".task.json.*"))  # no temp file left behind


finite = st.floats(min_value=-10, max_value=10, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(
    lo=finite,
    width=st.floats(min_value=0, max_value=5),
    seed=st.integers(-(2**31), 2**31),
    episodes=st.integers(1, 10_000),
)
def test_dump_parse_round_trip(lo: float, width: float, seed: int, episodes: int) -> None:
    task = Task(name="prop")
    task.plan.placements["obj"] = Placement(yaw_deg=Range(min=lo, max=lo + width))
    task.plan.seed = seed
    task.generate.episodes = episodes
    assert parse_task(dump_task(task)) == task


_WRITER = """
import sys
from pipeline.task import Task, save_task
path = sys.argv[1]
i = 0
while True:
    t = Task(name="kill", instruction="x" * 200_000 + str(i))
    save_task(t, path)
    i += 1
"""


@pytest.mark.slow
def test_kill_during_save_leaves_previous_file_intact(tmp_path: Path) -> None:
    path = tmp_path / "task.json"
    save_task(Task(name="kill", instruction="first"), path)
    for delay in (0.35, 0.5, 0.65, 0.8, 0.95):
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)])
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        task = load_task(path)  # never half-written
        assert task.name == "kill"
        json.loads(path.read_text())


def test_stage_freshness_follows_inputs(tmp_path: Path) -> None:
    ws = Workspace.create(tmp_path / "t", Task(name="t"))
    (ws.root / "inputs" / "scan").mkdir(parents=True)
    (ws.root / "inputs" / "scan" / "a.jpg").write_bytes(b"one")
    assert stage_status(ws, "reconstruct") == "missing"
    with pytest.raises(R2R2RError, match=r"run: r2r2r reconstruct"):
        require_upstream(ws, "track")
    write_manifest(ws, "reconstruct", inputs_digest(ws, "reconstruct"))
    assert stage_status(ws, "reconstruct") == "fresh"
    (ws.root / "inputs" / "scan" / "a.jpg").write_bytes(b"two")
    assert stage_status(ws, "reconstruct") == "stale"
    write_manifest(ws, "reconstruct", inputs_digest(ws, "reconstruct"))
    task = ws.load()
    task.reconstruct.cut_scale = 0.9
    ws.save(task)
    assert stage_status(ws, "reconstruct") == "stale"
    # A change to a section the stage does not read leaves it fresh.
    write_manifest(ws, "reconstruct", inputs_digest(ws, "reconstruct"))
    task.generate.episodes = 7
    ws.save(task)
    assert stage_status(ws, "reconstruct") == "fresh"


def test_workspace_paths_stay_inside(tmp_path: Path) -> None:
    ws = Workspace.create(tmp_path / "t", Task(name="t"))
    assert ws.inside("assets/parts") == ws.root / "assets" / "parts"
    with pytest.raises(R2R2RError):
        ws.inside("../elsewhere")
    with pytest.raises(R2R2RError):
        ws.inside("/etc/passwd")
    with pytest.raises(R2R2RError, match=r"no task\.json"):
        Workspace.open(tmp_path)
