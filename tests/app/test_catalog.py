"""The task picker's sources: example folders and the recent list."""

from __future__ import annotations

from pathlib import Path

from app.catalog import RecentTasks, find_examples
from pipeline.task import Task, Workspace


def test_examples_are_folders_with_a_task_json(tmp_path: Path) -> None:
    Workspace.create(tmp_path / "ex" / "pick_toy", Task(name="pick_toy"))
    Workspace.create(tmp_path / "cache" / "mug" / "small", Task(name="mug"))
    (tmp_path / "ex" / "not_a_task").mkdir(parents=True)
    found = find_examples((tmp_path / "ex", tmp_path / "cache", tmp_path / "missing"))
    assert [e.label for e in found] == ["example: pick_toy", "example: mug (small)"]


def test_recent_tasks_newest_first_and_pruned(tmp_path: Path) -> None:
    recent = RecentTasks(tmp_path / "state")
    a = Workspace.create(tmp_path / "a", Task(name="a")).root
    b = Workspace.create(tmp_path / "b", Task(name="b")).root
    recent.add(a)
    recent.add(b)
    recent.add(a)
    assert recent.load() == [a, b]
    (b / "task.json").unlink()
    assert recent.load() == [a]
    (tmp_path / "state" / "recent.json").write_text("garbage")
    assert recent.load() == []
