"""Per-frame work spread over the CPU's cores in threads.

The render-and-compare scores are numpy array work that releases the GIL, so
threads scale on them, as long as each thread's BLAS stays single-threaded:
on 2 cores, two frames scored at once with OpenBLAS's own threads took as long
as one after the other.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

WORKERS = max(1, min(4, os.cpu_count() or 1))


@contextmanager
def frame_pool() -> Iterator[ThreadPoolExecutor]:
    """A pool of WORKERS threads, with BLAS held to one thread while it is open."""
    with (
        ThreadPoolExecutor(WORKERS, thread_name_prefix="r2r2r-frames") as pool,
        threadpool_limits(1, user_api="blas"),
    ):
        yield pool


def ordered_map[T, R](
    pool: ThreadPoolExecutor, fn: Callable[[T], R], items: Iterable[T], ahead: int = 2 * WORKERS
) -> Iterator[R]:
    """``fn`` over ``items`` on ``pool``, results in order, at most ``ahead`` items in flight.

    ``items`` is consumed lazily, so a stream of video frames holds only ``ahead`` of them.
    """
    pending: deque[Future[R]] = deque()
    try:
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= ahead:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        for job in pending:
            job.cancel()
