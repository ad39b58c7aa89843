"""Frame-parallel maps: results in order, the input read only a few items ahead."""

from __future__ import annotations

import threading
import time

import pytest

from pipeline.track._parallel import frame_pool, ordered_map


def test_results_come_in_order_whatever_finishes_first() -> None:
    def slow_first(k: int) -> int:
        time.sleep(0.02 if k % 3 == 0 else 0.0)
        return k * k

    with frame_pool() as pool:
        assert list(ordered_map(pool, slow_first, range(20))) == [k * k for k in range(20)]


def test_the_input_is_read_at_most_ahead_items_before_its_result() -> None:
    read: list[int] = []
    lag: list[int] = []

    def frames():
        for k in range(30):
            read.append(k)
            yield k

    with frame_pool() as pool:
        for k in ordered_map(pool, lambda k: k, frames(), ahead=3):
            lag.append(len(read) - k)
    assert max(lag) <= 3 and read == list(range(30))


def test_an_error_in_a_worker_reaches_the_caller() -> None:
    def fails_on_five(k: int) -> int:
        if k == 5:
            raise ValueError("frame 5")
        return k

    with frame_pool() as pool, pytest.raises(ValueError, match="frame 5"):
        list(ordered_map(pool, fails_on_five, range(10)))


def test_work_runs_on_the_pool_threads() -> None:
    with frame_pool() as pool:
        names = set(ordered_map(pool, lambda _: threading.current_thread().name, range(8)))
    assert all(n.startswith("r2r2r-frames") for n in names)
