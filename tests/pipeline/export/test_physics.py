"""The optional physics check: a real grasp carries the cube; an open gripper leaves it behind."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.export import DatasetSpec, RenderedEpisode
from pipeline.export.physics import check_dataset, check_rendered_episode, summarise

from ._episodes import cube_mesh

pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")
MESHES = {"cube": cube_mesh()}


def test_grasped_cube_ends_where_the_kinematic_episode_put_it(
    spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    result = check_rendered_episode(episodes[0], spec, MESHES)
    assert result.ok, result.message
    assert result.final_error_m < 0.01 and result.max_error_m < 0.02


def test_open_gripper_fails_the_check(spec: DatasetSpec, episodes: list[RenderedEpisode]) -> None:
    ep = episodes[1]
    qpos = ep.qpos.copy()
    qpos[:, 7:9] = 0.04  # fingers stay open: nothing holds the cube
    result = check_rendered_episode(
        replace(ep, qpos=qpos, gripper=np.zeros_like(ep.gripper)), spec, MESHES
    )
    assert not result.ok
    travel = np.linalg.norm(ep.T_world_part[-1, 0, 4:] - ep.T_world_part[0, 0, 4:])
    assert result.final_error_m == pytest.approx(travel, abs=0.01)  # the cube never left the start


def test_check_dataset_flags_every_episode(dataset: Path) -> None:
    results = check_dataset(dataset, MESHES)
    assert sorted(results) == [0, 1, 2]
    summary = summarise(list(results.values()))
    assert summary.rate == 1.0, [r.message for r in results.values()]
