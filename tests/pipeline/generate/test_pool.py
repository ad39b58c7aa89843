"""Closing a process pool: a worker that will not exit is killed, never waited on forever."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import signal
import time

import psutil

from pipeline.generate._pool import close_pool


def _pool() -> tuple[cf.ProcessPoolExecutor, int]:
    pool = cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"))
    return pool, pool.submit(os.getpid).result()


def _gone(pid: int) -> bool:
    return not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


def test_idle_workers_exit_on_their_own_and_none_is_killed() -> None:
    pool, pid = _pool()
    start = time.monotonic()
    assert close_pool(pool, grace_s=30.0) == []
    assert time.monotonic() - start < 10.0 and _gone(pid)


def test_a_worker_that_will_not_exit_is_killed_after_the_grace_period() -> None:
    pool, pid = _pool()
    stuck = pool.submit(time.sleep, 600)
    while not stuck.running():  # handed to the worker: shutdown can no longer cancel it
        time.sleep(0.01)
    start = time.monotonic()
    assert close_pool(pool, grace_s=1.0) == [pid]
    took = time.monotonic() - start
    assert 1.0 <= took < 10.0 and _gone(pid)
    assert isinstance(stuck.exception(timeout=10), cf.process.BrokenProcessPool)


def test_when_an_idle_worker_is_killed_the_others_are_not_waited_on() -> None:
    # Killed while waiting for work, a worker can die holding the call queue's lock, so
    # the survivor would never read its stop message: the grace period must not apply.
    pool = cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn"))
    cf.wait([pool.submit(time.sleep, 0.3) for _ in range(2)])  # both workers started
    pids = set(pool._processes)
    victim = min(pids)
    os.kill(victim, signal.SIGKILL)
    start = time.monotonic()
    killed = close_pool(pool, grace_s=60.0)
    assert time.monotonic() - start < 10.0
    assert set(killed) <= pids - {victim} and all(_gone(p) for p in pids)
