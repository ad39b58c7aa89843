"""r2r2r validate on a good dataset and on deliberately damaged copies."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.errors import R2R2RError
from pipeline.export import DatasetSpec, DatasetWriter, RenderedEpisode
from pipeline.export.validate import validate_dataset

from ._damage import edit_episode, set_vector
from .conftest import new_workspace

pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")


def test_good_dataset_passes(dataset: Path) -> None:
    report = validate_dataset(dataset)
    assert report.ok, report.table()
    assert [e.index for e in report.episodes] == [0, 1, 2]
    for e in report.episodes:
        assert e.metrics["follow_m"] < 1e-4
        assert e.metrics["fk_m"] < 1e-4
        assert e.metrics["table_m"] > 0.0
        assert e.metrics["image_std"] > 10.0
    assert "3/3 episodes pass" in report.table()


def test_each_damaged_episode_is_named(dataset_copy: Path) -> None:
    # Episode 0: joint4 past its upper limit (-0.0698 rad) for three frames.
    edit_episode(
        dataset_copy, 0, lambda df: set_vector(df, "observation.state", slice(5, 8), 3, 0.3)
    )
    # Episode 1: one frame dropped mid-episode.
    edit_episode(dataset_copy, 1, lambda df: df.iloc[[i for i in range(len(df)) if i != 15]])
    # Episode 2: the gripper released in the middle of transport (frames 14..24 carry the cube).
    edit_episode(dataset_copy, 2, lambda df: set_vector(df, "r2r2r.gripper", slice(16, 19), 0, 0.0))

    report = validate_dataset(dataset_copy)
    assert not report.ok
    assert report.bad_episodes == [0, 1, 2]
    by_ep = {e.episode_index: " | ".join(e.problems) for e in report.episodes}
    assert "joint joint4 beyond its limit" in by_ep[0] and "frames 5-7" in by_ep[0]
    assert "29 data rows" in by_ep[1] and "frame_index not continuous (missing 15)" in by_ep[1]
    assert "gripper open during transport at frames 16-18" in by_ep[2]
    table = report.table()
    assert "bad episodes: 0, 1, 2" in table


def test_part_slipping_in_the_grasp_is_caught(dataset_copy: Path) -> None:
    def slip(df: pd.DataFrame) -> pd.DataFrame:
        vals = np.stack(list(df["r2r2r.part_poses"])).astype(np.float32)
        vals[18:22, 6] -= 0.02  # the cube drops 2 cm below the fingers mid-transport
        df["r2r2r.part_poses"] = list(vals)
        return df

    edit_episode(dataset_copy, 1, slip)
    report = validate_dataset(dataset_copy)
    assert report.bad_episodes == [1]
    assert "drifts 20.0 mm" in report.episodes[1].problems[0]


def test_table_penetration_is_caught(dataset_copy: Path) -> None:
    # Shoulder pitched far forward: the arm sweeps through the table top.
    edit_episode(
        dataset_copy, 2, lambda df: set_vector(df, "observation.state", slice(2, 4), 1, 1.7)
    )
    report = validate_dataset(dataset_copy)
    assert report.bad_episodes == [2]
    assert any("inside the table at frames 2-3" in p for p in report.episodes[2].problems)


def test_blank_and_frozen_images_are_caught(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ep = episodes[0]
    frozen = np.repeat(ep.images["front"][:1], ep.length, axis=0)
    blank = ep.images["front"].copy()
    blank[10:13] = 0
    ws = new_workspace(tmp_path)
    with DatasetWriter.open(ws, spec, resume=False) as writer:
        writer.write_episode(ep)
        writer.write_episode(replace(ep, index=1, images={"front": frozen}))
        writer.write_episode(replace(ep, index=2, images={"front": blank}))
    report = validate_dataset(ws.dataset_dir)
    assert report.bad_episodes == [1, 2], report.table()
    assert any("images frozen" in p for p in report.episodes[1].problems)
    assert any("blank frames 10-12" in p for p in report.episodes[2].problems)


def test_frozen_counts_only_while_the_robot_moves_in_the_cameras_view(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    from pipeline.geometry import look_at

    ep = episodes[0]
    frozen = {"front": np.repeat(ep.images["front"][:1], ep.length, axis=0)}

    def seen_from(eye: tuple[float, float, float], target: tuple[float, float, float]) -> dict:
        pose = [float(v) for v in look_at(eye, target)]
        return {**ep.randomisation, "cameras": {"front": {"T_world_cam": pose, "fovy_deg": 55.0}}}

    facing = seen_from((1.6, 0.0, 0.6), (0.3, 0.0, 0.3))  # the arm in front of it
    away = seen_from((1.6, 0.0, 0.6), (3.0, 0.0, 0.6))  # the arm behind it
    ws = new_workspace(tmp_path)
    with DatasetWriter.open(ws, spec, resume=False) as writer:
        writer.write_episode(replace(ep, images=frozen, randomisation=facing))
        writer.write_episode(replace(ep, index=1, images=frozen, randomisation=away))
    report = validate_dataset(ws.dataset_dir)
    assert report.bad_episodes == [0], report.table()
    assert any("images frozen" in p for p in report.episodes[0].problems)


def test_not_a_dataset_is_a_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(R2R2RError, match="not a LeRobot dataset"):
        validate_dataset(tmp_path)
