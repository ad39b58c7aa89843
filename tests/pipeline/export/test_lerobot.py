"""The lerobot glue: the embedding shortcut changes nothing LeRobot would write."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pipeline.export._lerobot import embed_if_needed

datasets = pytest.importorskip("datasets")
io_utils = pytest.importorskip("lerobot.datasets.io_utils")


def test_a_table_without_images_is_returned_as_it_is() -> None:
    ds = datasets.Dataset.from_dict(
        {"x": np.arange(6, dtype=np.float32), "task": ["pick"] * 6},
    )
    assert embed_if_needed(io_utils.embed_images)(ds) is ds
    assert io_utils.embed_images(ds).to_dict() == ds.to_dict()  # what LeRobot's would give


def test_a_table_with_images_is_embedded_by_lerobot(tmp_path: Path) -> None:
    paths = []
    for i in range(3):
        p = tmp_path / f"{i}.png"
        Image.fromarray(np.full((4, 4, 3), 40 * i, np.uint8)).save(p)
        paths.append(str(p))
    features = datasets.Features({"image": datasets.Image(), "x": datasets.Value("int64")})
    ds = datasets.Dataset.from_dict({"image": paths, "x": [0, 1, 2]}, features=features)
    ours = embed_if_needed(io_utils.embed_images)(ds).with_format("arrow")[:]
    theirs = io_utils.embed_images(ds).with_format("arrow")[:]
    assert ours.equals(theirs)
    assert ours.column("image")[0]["bytes"].as_py() == Path(paths[0]).read_bytes()
