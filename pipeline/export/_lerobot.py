"""The one place that imports lerobot: local-only, quiet.

``HF_HUB_OFFLINE`` is set before lerobot (and so huggingface_hub) is imported,
so a dataset that is not on disk fails at once instead of being fetched.
"""

from __future__ import annotations

import logging
import os
import warnings
from typing import TYPE_CHECKING

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# SVT-AV1 (LeRobot's default codec) prints its configuration to stderr at level 3.
os.environ.setdefault("SVT_LOG", "1")
# One "Map" bar per saved episode otherwise (lerobot re-enables bars after its own calls).
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
warnings.filterwarnings("ignore", message="Cannot (enable|disable) progress bars")

if TYPE_CHECKING:
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset


def lerobot_dataset_class() -> type[LeRobotDataset]:
    """``LeRobotDataset``, imported on first use (lerobot pulls in torch)."""
    import av
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    av.logging.set_libav_level(av.logging.ERROR)  # lerobot restores the printing callback
    logging.getLogger("libav").setLevel(logging.ERROR)
    return LeRobotDataset


def rgb_encoder(codec: str) -> RGBEncoderConfig:
    """LeRobot's encoder settings for the dataset's camera videos.

    ``"h264"`` (libx264, ``veryfast``, CRF 23) encodes about 2x faster than SVT-AV1 at
    224x224 on a CPU (the writer's time per episode halves), which is what generation on a
    laptop is bound by; ``"av1"`` is
    LeRobot's own default (smaller files). Both keep LeRobot's 2-frame GOP for random access.
    """
    from lerobot.configs.video import RGBEncoderConfig

    if codec == "h264":
        return RGBEncoderConfig(vcodec="h264", preset="veryfast", crf=23, g=2)
    if codec == "av1":
        return RGBEncoderConfig()
    raise ValueError(f"unknown video codec {codec!r}; use 'h264' or 'av1'")


def repo_id_for(name: str) -> str:
    """The LeRobot ``repo_id`` label of a task's dataset (nothing is pushed anywhere)."""
    return f"r2r2r/{name}"


def open_dataset(root: os.PathLike[str] | str, **kwargs: object) -> LeRobotDataset:
    """Load a local LeRobot dataset read-only (``repo_id`` taken from the folder name)."""
    cls = lerobot_dataset_class()
    from pathlib import Path

    path = Path(root)
    return cls(repo_id_for(path.name), root=path, **kwargs)  # type: ignore[arg-type]
