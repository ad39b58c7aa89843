"""Session fixtures: a few rendered Panda episodes and the dataset the writer makes of them."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pytest

from pipeline.export import DatasetSpec, DatasetWriter, RenderedEpisode
from pipeline.task import Task, Workspace

from ._episodes import make_episode, make_spec

INSTRUCTION = "put the cube on the right"


@pytest.fixture(scope="session")
def spec() -> DatasetSpec:
    return make_spec()


@pytest.fixture(scope="session")
def episodes(spec: DatasetSpec) -> list[RenderedEpisode]:
    """Three pick-and-place episodes (30 frames, one 48x48 camera), plan indices 0, 1, 2."""
    return [make_episode(i, spec, task=INSTRUCTION) for i in range(3)]


def item(ds: Any, i: int) -> dict[str, Any]:
    """Frame ``i`` of a LeRobotDataset (its ``__getitem__`` is typed for slices too)."""
    return ds[i]


def new_workspace(root: Path, name: str = "pick") -> Workspace:
    return Workspace.create(root / name, Task(name=name, instruction=INSTRUCTION))


@pytest.fixture(scope="session")
def dataset(
    tmp_path_factory: pytest.TempPathFactory, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> Path:
    """A complete dataset of the three episodes (two LeRobot sessions: checkpoint after two)."""
    ws = new_workspace(tmp_path_factory.mktemp("dataset"))
    with DatasetWriter.open(ws, spec, resume=False, checkpoint_every=2) as writer:
        for ep in episodes:
            writer.write_episode(ep)
    return ws.dataset_dir


@pytest.fixture
def dataset_copy(tmp_path: Path, dataset: Path) -> Path:
    """A private copy of :func:`dataset` a test may damage."""
    dst = tmp_path / "copy"
    shutil.copytree(dataset, dst)
    return dst
