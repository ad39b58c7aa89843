"""LeRobot's per-channel image statistics, computed from a 256-bin count per channel.

LeRobot's streaming encoder feeds every pixel of every frame through
``RunningQuantileStats.update``: float32 copies, means of squares and a 5000-bin
``np.histogram`` (a sorted search per pixel) per channel. At 224x224 that is about
4 ms a camera-frame on a laptop core, several times the cost of encoding the frame,
and the largest part of the writer's time.

A uint8 image has only 256 distinct values, so one 256-bin count per channel
(``cv2.calcHist``) gives everything the statistics need. :class:`CountedImageStats`
updates the same state from those counts: the histogram puts each of the 256 values,
weighted by its count, in the bin ``np.histogram`` would (the same bins, the same counts);
min and max are exact; mean and mean of squares are exact sums (LeRobot's float32 means
differ from them by float32 rounding). Inputs that are not uint8 go to LeRobot's code
unchanged. About 0.3 ms a 224x224 frame instead of 4.

:func:`install` puts the class in place of LeRobot's inside ``compute_stats``, where
LeRobot's encoder threads and ``compute_episode_stats`` look it up; r2r2r's episode
encoder (``_episode_video``) counts a whole episode with :func:`level_counts` and feeds
the counts to :meth:`CountedImageStats.update_counts` once.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import cv2
import numpy as np

_LEVELS = np.arange(256, dtype=np.float32)
_LEVELS_64 = _LEVELS.astype(np.float64)
_LEVELS_SQ = _LEVELS_64**2
_EXACT_COUNTS = 1 << 24
"""Pixels per batch below which ``cv2.calcHist``'s float32 counts are exact integers."""


def _weighted_histogram(counts: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``np.histogram(levels, bins=edges, weights=counts)[0]`` for the 256 uint8 levels.

    The same bins as numpy's: ``edges[k] <= v < edges[k + 1]``, the last bin closed,
    levels outside the edges dropped; one sorted search of 256 values.
    """
    bins = len(edges) - 1
    index = np.searchsorted(edges, _LEVELS, side="right") - 1
    index[edges[-1] == _LEVELS] = bins - 1
    keep = (index >= 0) & (index < bins) & (counts > 0)
    return np.bincount(index[keep], weights=counts[keep], minlength=bins)


def level_counts(images: list[np.ndarray]) -> np.ndarray:
    """``(C, 256)`` int64 counts of each uint8 level per channel over ``images`` (``(H, W, C)``).

    Exact: the float32 counts of ``cv2.calcHist`` are turned into integers every
    ``_EXACT_COUNTS`` pixels, below where they would round.
    """
    channels = images[0].shape[-1]
    total = np.zeros((channels, 256), np.int64)
    hist = [np.zeros((256, 1), np.float32) for _ in range(channels)]
    pending = 0
    for image in images:
        pixels = image.shape[0] * image.shape[1]
        if pending + pixels >= _EXACT_COUNTS:
            for i in range(channels):
                total[i] += hist[i].ravel().astype(np.int64)
                hist[i][:] = 0
            pending = 0
        for i in range(channels):
            cv2.calcHist([image], [i], None, [256], [0, 256], hist=hist[i], accumulate=True)
        pending += pixels
    for i in range(channels):
        total[i] += hist[i].ravel().astype(np.int64)
    return total


def _counted_class() -> type[Any]:
    from lerobot.datasets.compute_stats import RunningQuantileStats

    class CountedImageStats(RunningQuantileStats):  # type: ignore[misc]
        """``RunningQuantileStats`` with a counting fast path for uint8 batches."""

        def update(self, batch: np.ndarray) -> None:
            batch = batch.reshape(-1, batch.shape[-1])
            n, channels = batch.shape
            if batch.dtype != np.uint8 or n >= _EXACT_COUNTS:
                super().update(batch)
                return
            pixels = np.ascontiguousarray(batch).reshape(n, 1, channels)  # an n x 1 image
            self.update_counts(level_counts([pixels]))

        def update_counts(self, counts: np.ndarray) -> None:
            """Update from ``(C, 256)`` int64 pixel counts per channel and uint8 level."""
            channels = counts.shape[0]
            n = int(counts[0].sum())
            present = counts > 0
            lo = np.argmax(present, axis=1).astype(np.float32)
            hi = (255 - np.argmax(present[:, ::-1], axis=1)).astype(np.float32)
            mean = ((counts @ _LEVELS_64) / n).astype(np.float32)
            mean_sq = ((counts @ _LEVELS_SQ) / n).astype(np.float32)

            if self._count == 0:
                self._mean = mean
                self._mean_of_squares = mean_sq
                self._min = lo
                self._max = hi
                self._histograms = [np.zeros(self._num_quantile_bins) for _ in range(channels)]
                self._bin_edges = [
                    np.linspace(
                        self._min[i] - 1e-10, self._max[i] + 1e-10, self._num_quantile_bins + 1
                    )
                    for i in range(channels)
                ]
            else:
                if channels != self._mean.size:
                    raise ValueError(
                        "The length of new vectors does not match the initialized vector length."
                    )
                changed = np.any(hi > self._max) or np.any(lo < self._min)
                self._max = np.maximum(self._max, hi)
                self._min = np.minimum(self._min, lo)
                if changed:
                    self._adjust_histograms()

            self._count += n
            self._mean += (mean - self._mean) * (n / self._count)
            self._mean_of_squares += (mean_sq - self._mean_of_squares) * (n / self._count)
            for i in range(channels):
                self._histograms[i] += _weighted_histogram(counts[i], self._bin_edges[i])

        def _adjust_histograms(self) -> None:
            # LeRobot's re-binning (each old bin centre's count moves to the new bin that
            # holds it), one searchsorted per channel instead of one per occupied bin.
            bins = self._num_quantile_bins
            histograms: list[Any] = self._histograms
            for i in range(len(histograms)):
                old_edges = self._bin_edges[i]
                padding = (self._max[i] - self._min[i]) * 1e-10
                new_edges = np.linspace(self._min[i] - padding, self._max[i] + padding, bins + 1)
                centres = (old_edges[:-1] + old_edges[1:]) / 2
                index = np.clip(np.searchsorted(new_edges, centres) - 1, 0, bins - 1)
                histograms[i] = np.bincount(index, weights=histograms[i], minlength=bins)
                self._bin_edges[i] = new_edges

    return CountedImageStats


@cache
def counted_stats_class() -> type[Any]:
    """:class:`CountedImageStats`, built once (it subclasses LeRobot's class)."""
    cls = _counted_class()
    cls._r2r2r_counted = True
    return cls


def install() -> None:
    """Use :class:`CountedImageStats` for LeRobot's statistics (idempotent)."""
    from lerobot.datasets import compute_stats

    if getattr(compute_stats.RunningQuantileStats, "_r2r2r_counted", False):
        return
    compute_stats.RunningQuantileStats = counted_stats_class()
