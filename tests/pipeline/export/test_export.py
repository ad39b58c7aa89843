"""r2r2r export (copy, subset, zip, physics filter) and the export/validate command lines."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from pipeline.cli import main
from pipeline.errors import R2R2RError
from pipeline.export import _sidecar as sidecar
from pipeline.export._lerobot import open_dataset
from pipeline.export.export import export_dataset, run_export
from pipeline.export.validate import validate_dataset
from pipeline.task import Workspace

from ._damage import edit_episode, set_vector
from ._episodes import cube_mesh
from .conftest import item, new_workspace

pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")


def _task_with(tmp_path: Path, dataset: Path) -> Workspace:
    """A task folder whose dataset/ is a copy of ``dataset`` and whose assets hold the cube mesh."""
    ws = new_workspace(tmp_path)
    shutil.rmtree(ws.dataset_dir)
    shutil.copytree(dataset, ws.dataset_dir)
    (ws.assets_dir / "parts" / "0").mkdir(parents=True)
    v, f = cube_mesh()
    trimesh.Trimesh(v, f).export(ws.assets_dir / "parts" / "0" / "grasp.obj")
    parts = {
        "parts": [{"id": 0, "name": "cube", "role": "part", "grasp_mesh": "parts/0/grasp.obj"}]
    }
    (ws.assets_dir / "parts.json").write_text(json.dumps(parts))
    return ws


def test_full_copy_is_a_clean_loadable_dataset(tmp_path: Path, dataset: Path) -> None:
    result = export_dataset(dataset, tmp_path / "out")
    assert result.episodes == 3 and not result.dropped and not result.zipped
    assert not (result.out / sidecar.CHECKPOINT_JSON).exists()
    assert not (result.out / sidecar.SNAPSHOTS_DIR).exists()
    assert validate_dataset(result.out, images=False).ok


def test_first_n_episodes(tmp_path: Path, dataset: Path) -> None:
    result = export_dataset(dataset, tmp_path / "two", first=2)
    assert result.episodes == 2 and result.dropped == (2,)
    src, out = open_dataset(dataset), open_dataset(result.out)
    assert out.meta.total_frames == 60
    np.testing.assert_array_equal(
        item(out, 45)["observation.state"].numpy(), item(src, 45)["observation.state"].numpy()
    )
    assert [r.index for r in sidecar.read_episode_records(result.out)] == [0, 1]
    assert validate_dataset(result.out).ok


def test_zip_of_a_subset(tmp_path: Path, dataset: Path) -> None:
    result = export_dataset(dataset, tmp_path / "small", first=1, zipped=True)
    assert result.zipped and result.out.name == "small.zip"
    with zipfile.ZipFile(result.out) as zf:
        zf.extractall(tmp_path / "unzipped")
    assert open_dataset(tmp_path / "unzipped" / "small").meta.total_episodes == 1


def test_unusable_outputs_are_refused_in_one_line(tmp_path: Path, dataset: Path) -> None:
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    with pytest.raises(R2R2RError, match="is a file"):
        export_dataset(dataset, a_file)
    with pytest.raises(R2R2RError, match="is a file, not a folder"):
        export_dataset(dataset, a_file / "sub")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(R2R2RError, match="not empty"):
        export_dataset(dataset, tmp_path / "full")
    with pytest.raises(R2R2RError, match="inside the dataset"):
        export_dataset(dataset, dataset / "meta" / "copy")
    with pytest.raises(R2R2RError, match="zip limit"):
        export_dataset(dataset, tmp_path / "big", zipped=True, zip_limit_mb=0.01)
    assert not (tmp_path / "big.zip").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "full"]


def test_physics_failures_are_dropped(tmp_path: Path, dataset: Path) -> None:
    ws = _task_with(tmp_path, dataset)
    # Episode 1 never closes its gripper: the cube stays on the table.
    edit_episode(
        ws.dataset_dir, 1, lambda df: set_vector(df, "r2r2r.gripper", slice(0, 30), 0, 0.0)
    )
    edit_episode(ws.dataset_dir, 1, lambda df: _open_fingers(df))
    result, physics = run_export(ws, tmp_path / "out", drop_physics_failures=True)
    assert [e for e, r in sorted(physics.items()) if not r.ok] == [1]
    assert result.dropped == (1,) and result.episodes == 2
    assert result.physics is not None and result.physics.rate == pytest.approx(2 / 3)
    assert [r.index for r in sidecar.read_episode_records(result.out)] == [0, 2]


def _open_fingers(df: pd.DataFrame) -> pd.DataFrame:
    for col in (7, 8):
        df = set_vector(df, "observation.state", slice(0, 30), col, 0.04)
    return df


def test_cli_export_and_validate(
    tmp_path: Path, dataset: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ws = _task_with(tmp_path, dataset)
    assert main(["export", str(ws.root), "--out", str(tmp_path / "cli"), "--episodes", "1"]) == 0
    assert "exported 1 episodes (30 frames" in capsys.readouterr().out
    assert main(["export", str(ws.root), "--out", str(tmp_path / "cli")]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert main(["validate", str(ws.root), "--no-images"]) == 0
    assert "3/3 episodes pass" in capsys.readouterr().out
    edit_episode(
        ws.dataset_dir, 2, lambda df: set_vector(df, "observation.state", slice(3, 4), 0, 9.0)
    )
    assert main(["validate", str(ws.dataset_dir), "--no-images"]) == 1
    out = capsys.readouterr().out
    assert "episode 2: joint joint1 beyond its limit" in out and "bad episodes: 2" in out
