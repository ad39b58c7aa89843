"""The one place that imports lerobot: local-only, quiet.

``HF_HUB_OFFLINE`` is set before lerobot (and so huggingface_hub) is imported,
so a dataset that is not on disk fails at once instead of being fetched.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import warnings
from functools import cache
from typing import TYPE_CHECKING, Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# SVT-AV1 (LeRobot's default codec) prints its configuration to stderr at level 3.
os.environ.setdefault("SVT_LOG", "1")
# One "Map" bar per saved episode otherwise (lerobot re-enables bars after its own calls).
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
warnings.filterwarnings("ignore", message="Cannot (enable|disable) progress bars")

if TYPE_CHECKING:
    from collections.abc import Callable

    from datasets import Dataset
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset


@cache
def lerobot_dataset_class() -> type[LeRobotDataset]:
    """``LeRobotDataset`` with r2r2r's episode video encoder, imported on first use.

    The subclass changes only which streaming encoder ``create`` and ``resume`` build
    (:mod:`._episode_video`); lerobot pulls in torch, so this is imported when needed.
    """
    import av
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from . import _image_stats
    from ._episode_video import episode_encoder_class

    _image_stats.install()  # about 10x cheaper image statistics, the same values
    _install_embed_guard()
    av.logging.set_libav_level(av.logging.ERROR)  # lerobot restores the printing callback
    logging.getLogger("libav").setLevel(logging.ERROR)
    encoder_cls = episode_encoder_class()

    class R2R2RDataset(LeRobotDataset):  # type: ignore[misc]
        """LeRobot's dataset, its camera videos encoded an episode at a time."""

        @staticmethod
        def _build_streaming_encoder(
            fps: int,
            rgb_encoder: RGBEncoderConfig | None,
            depth_encoder: Any,
            encoder_queue_maxsize: int,
            encoder_threads: int | None,
        ) -> Any:
            return encoder_cls(
                fps=fps,
                rgb_encoder=rgb_encoder,
                depth_encoder=depth_encoder,
                queue_maxsize=encoder_queue_maxsize,
                encoder_threads=encoder_threads,
            )

    return R2R2RDataset


def embed_if_needed(embed: Callable[[Dataset], Dataset]) -> Callable[[Dataset], Dataset]:
    """LeRobot's ``embed_images`` that returns a dataset with nothing to embed as it is.

    ``save_episode`` embeds image bytes into every episode's table by mapping
    ``embed_table_storage`` over it row by row; without image columns (camera streams stored
    as videos) that returns the same table, at about 150 ms an episode of 150 frames, a
    quarter of the writer's time.
    """
    from datasets.features.features import require_storage_embed

    def embed_images(dataset: Dataset) -> Dataset:
        if not any(require_storage_embed(f) for f in dataset.features.values()):
            return dataset
        return embed(dataset)

    embed_images.__wrapped__ = embed  # type: ignore[attr-defined]
    return embed_images


def _install_embed_guard() -> None:
    from lerobot.datasets import dataset_writer

    if not hasattr(dataset_writer.embed_images, "__wrapped__"):
        dataset_writer.embed_images = embed_if_needed(dataset_writer.embed_images)


def rgb_encoder(codec: str) -> RGBEncoderConfig:
    """LeRobot's encoder settings for the dataset's camera videos.

    ``"h264"`` is libx264 ``ultrafast`` at CRF 23: at 224x224 on a CPU it encodes a frame
    in about 0.3 ms against 0.7 ms for ``veryfast`` (and several times faster than SVT-AV1),
    at the same fidelity (about 37 dB PSNR on rendered frames) in files about 1.8x larger;
    generation on a laptop is bound by the CPU. ``"av1"`` is LeRobot's own default
    (smallest files). Both keep LeRobot's 2-frame GOP for random access.
    """
    from lerobot.configs.video import RGBEncoderConfig

    if codec == "h264":
        return RGBEncoderConfig(vcodec="h264", preset="ultrafast", crf=23, g=2)
    if codec == "av1":
        return RGBEncoderConfig()
    raise ValueError(f"unknown video codec {codec!r}; use 'h264' or 'av1'")


def encoder_settings(codec: str) -> dict[str, Any]:
    """The encoder settings of ``codec`` as JSON values (a resumed dataset must match them).

    Videos of one camera are concatenated into shared files, so every episode in them must
    come from the same encoder settings.
    """
    return {
        k: v for k, v in dataclasses.asdict(rgb_encoder(codec)).items() if not k.startswith("_")
    }


def repo_id_for(name: str) -> str:
    """The LeRobot ``repo_id`` label of a task's dataset (nothing is pushed anywhere)."""
    return f"r2r2r/{name}"


def open_dataset(root: os.PathLike[str] | str, **kwargs: object) -> LeRobotDataset:
    """Load a local LeRobot dataset read-only (``repo_id`` taken from the folder name)."""
    cls = lerobot_dataset_class()
    from pathlib import Path

    path = Path(root)
    return cls(repo_id_for(path.name), root=path, **kwargs)  # type: ignore[arg-type]
