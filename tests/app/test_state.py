"""The task.json state flow: validated atomic edits, the thread-local guard, and the disk watch."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from app.state import ArtifactChange, TaskChange, TaskState
from pipeline.errors import R2R2RError
from pipeline.task import Task, Workspace, write_manifest


@pytest.fixture
def state(tmp_path: Path):
    ws = Workspace.create(tmp_path / "t", Task(name="t"))
    s = TaskState(ws, poll_s=0.05)
    yield s
    s.close()


def test_edit_saves_and_notifies(state: TaskState) -> None:
    seen: list[TaskChange] = []
    state.subscribe(seen.append)

    def change(task: Task) -> None:
        task.track.min_confidence = 0.7

    state.edit(change, source="test")
    assert state.task.track.min_confidence == 0.7
    assert json.loads(state.ws.task_path.read_text())["track"]["min_confidence"] == 0.7
    assert [(c.source, c.from_disk) for c in seen] == [("test", False)]


def test_invalid_edit_changes_nothing(state: TaskState) -> None:
    before = state.ws.task_path.read_bytes()

    def change(task: Task) -> None:
        task.track.min_confidence = 3.0  # out of [0, 1]

    with pytest.raises(R2R2RError, match="min_confidence"):
        state.edit(change, source="test")
    assert state.task.track.min_confidence == 0.5
    assert state.ws.task_path.read_bytes() == before


def test_programmatic_guard_is_per_thread(state: TaskState) -> None:
    other: list[bool] = []
    with state.programmatic():
        assert state.is_programmatic()
        t = threading.Thread(target=lambda: other.append(state.is_programmatic()))
        t.start()
        t.join()
        with state.programmatic():
            assert state.is_programmatic()
        assert state.is_programmatic()
    assert not state.is_programmatic()
    assert other == [False]


def test_outside_write_is_reloaded_and_own_writes_are_not(state: TaskState) -> None:
    seen: list[TaskChange] = []
    state.subscribe(seen.append)
    state.edit(lambda t: setattr(t, "instruction", "ours"), source="test")
    assert not state.check_disk()  # our own save is not an outside change
    other = Workspace.open(state.ws.root)
    task = other.load()
    task.instruction = "theirs"
    other.save(task)
    assert state.check_disk()
    assert state.task.instruction == "theirs"
    assert seen[-1].from_disk and seen[-1].source == "disk"


def test_an_edit_keeps_an_outside_write_made_since_the_last_poll(state: TaskState) -> None:
    other = Workspace.open(state.ws.root)
    task = other.load()
    task.instruction = "theirs"
    other.save(task)
    state.edit(lambda t: setattr(t.generate, "episodes", 3), source="test")
    saved = state.ws.load()
    assert (saved.instruction, saved.generate.episodes) == ("theirs", 3)


def test_broken_outside_write_keeps_the_last_good_task(state: TaskState) -> None:
    state.ws.task_path.write_text("{ not json")
    assert not state.check_disk()
    assert state.task.name == "t"


def test_watcher_thread_sees_outside_edits_and_manifests(state: TaskState) -> None:
    changes: list[TaskChange] = []
    artifacts: list[ArtifactChange] = []
    got = threading.Event()

    def on_change(c: TaskChange) -> None:
        changes.append(c)
        got.set()

    state.subscribe(on_change)
    state.subscribe_artifacts(artifacts.append)
    state.start_watching()
    other = Workspace.open(state.ws.root)
    task = other.load()
    task.generate.episodes = 7
    other.save(task)
    assert got.wait(5.0)
    assert state.task.generate.episodes == 7
    write_manifest(state.ws, "reconstruct", "abc")
    for _ in range(100):
        if artifacts:
            break
        threading.Event().wait(0.05)
    assert [a.stage for a in artifacts] == ["reconstruct"]
