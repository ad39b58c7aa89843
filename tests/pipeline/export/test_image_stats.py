"""The counted image statistics equal LeRobot's own, frame by frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.export._image_stats import _counted_class

from ._episodes import make_episode, make_spec

compute_stats = pytest.importorskip("lerobot.datasets.compute_stats")
LeRobotStats = compute_stats.RunningQuantileStats
Counted = _counted_class()


def _feed(cls: type, frames: list[np.ndarray]) -> dict[str, np.ndarray]:
    stats = cls()
    for frame in frames:
        stats.update(frame.reshape(-1, frame.shape[-1]))
    out = stats.get_statistics()
    out["histograms"] = np.stack(stats._histograms)
    return out


def _assert_same(ours: dict[str, np.ndarray], theirs: dict[str, np.ndarray]) -> None:
    assert ours.keys() == theirs.keys()
    np.testing.assert_array_equal(ours["histograms"], theirs["histograms"])
    for key in ("min", "max", "count", "q01", "q10", "q50", "q90", "q99"):
        np.testing.assert_array_equal(ours[key], theirs[key], err_msg=key)
    for key in ("mean", "std"):
        np.testing.assert_allclose(ours[key], theirs[key], rtol=1e-5, atol=1e-3, err_msg=key)


def test_rendered_frames_give_lerobots_statistics() -> None:
    spec = make_spec(cameras=("front",), size=48)
    frames = list(make_episode(0, spec).images["front"])
    _assert_same(_feed(Counted, frames), _feed(LeRobotStats, frames))


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_frames=st.integers(2, 5),
    lo=st.integers(0, 120),
    span=st.integers(1, 135),
)
def test_growing_ranges_give_lerobots_statistics(
    seed: int, n_frames: int, lo: int, span: int
) -> None:
    """Frames whose value range widens over time (LeRobot re-bins its histogram then)."""
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(n_frames):
        width = max(1, span * (k + 1) // n_frames)
        frames.append(rng.integers(lo, lo + width + 1, size=(16, 12, 3), dtype=np.uint8))
    _assert_same(_feed(Counted, frames), _feed(LeRobotStats, frames))


def test_float_input_is_lerobots_code() -> None:
    rng = np.random.default_rng(1)
    batch = rng.normal(size=(200, 4)).astype(np.float32)
    ours, theirs = Counted(), LeRobotStats()
    ours.update(batch)
    theirs.update(batch)
    for key, value in theirs.get_statistics().items():
        np.testing.assert_array_equal(ours.get_statistics()[key], value)
