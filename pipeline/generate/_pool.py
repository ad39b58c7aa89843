"""Closing a local process pool without waiting forever on a worker that will not exit.

``ProcessPoolExecutor.shutdown(wait=True)`` joins every worker with no timeout, and the
interpreter's exit joins the pool's manager thread the same way. A worker stuck in a
driver call or at its own exit would hang the run and then the program, so a worker still
alive after a grace period is killed (its episodes are either written already or are
rendered again: nothing half-done is ever written).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import threading
import time
from multiprocessing.connection import wait
from multiprocessing.process import BaseProcess
from typing import Any

_LOG = logging.getLogger(__name__)


def close_pool(pool: cf.ProcessPoolExecutor, grace_s: float) -> list[int]:
    """Shut ``pool`` down, killing workers still alive after ``grace_s`` seconds.

    Args:
        pool: The pool; futures not yet started are cancelled.
        grace_s: Seconds the workers get to exit on their own (0: kill them at once, for a
            broken pool whose survivors' shards are rendered again anyway).

    Returns:
        The pids of the workers that had to be killed.
    """
    # No public handle on the workers; ``_processes`` has been there since Python 3.2.
    processes: list[BaseProcess] = list((getattr(pool, "_processes", None) or {}).values())
    manager: threading.Thread | None = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + grace_s
    waiting: dict[Any, BaseProcess] = {p.sentinel: p for p in processes}
    died = False
    while waiting and not died and (left := deadline - time.monotonic()) > 0:
        for sentinel in wait(list(waiting), timeout=left):
            # A worker killed while it waited for work can die holding the call queue's
            # lock, and the others then wait on it for ever: none has work left to finish.
            died = died or _exit_code(waiting.pop(sentinel)) not in (None, 0)
    killed = []
    for p in waiting.values():
        if p.exitcode is None:
            p.kill()
            killed.append(p.pid)
    if killed and grace_s > 0 and not died:
        _LOG.warning(
            "render worker(s) %s had not exited %.0f s after the run; killed", killed, grace_s
        )
    if manager is not None:
        # With every worker gone the manager thread ends. It could only be left reading a
        # result a killed worker had half sent; the run goes on then (the interpreter's exit
        # still waits on that thread: a limit of concurrent.futures, named in the warning).
        manager.join(timeout=max(grace_s, 5.0))
        if manager.is_alive():
            _LOG.warning(
                "the render pool's manager thread did not end (a killed worker's half-sent "
                "result); if this program does not exit, stop it: finished episodes are kept"
            )
    return killed


def _exit_code(process: BaseProcess, timeout_s: float = 1.0) -> int | None:
    """The exit code of a process whose sentinel has fired.

    The sentinel fires before the exit status can be read, and the pool's manager thread
    may be the one that reaps it, so poll until either of us has.
    """
    end = time.monotonic() + timeout_s
    while (code := process.exitcode) is None and time.monotonic() < end:
        time.sleep(0.005)
    return code
