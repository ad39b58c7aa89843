"""Long work off the GUI threads: one background thread per job, progress and cancel.

Stage packages are written independently of the app, so they are imported
lazily: a stage that has not landed yet is reported as "not available yet"
instead of breaking the app.
"""

from __future__ import annotations

import importlib
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from pipeline.errors import R2R2RError
from pipeline.progress import ProgressEvent, ProgressFn

JobState = Literal["idle", "running", "done", "failed", "cancelled"]


@dataclass(frozen=True)
class Available:
    """Whether a lazily imported pipeline function can be called.

    Attributes:
        fn: The function, or None.
        reason: Why not (empty when ``fn`` is set).
    """

    fn: Callable[..., Any] | None
    reason: str = ""


def pipeline_function(module: str, name: str) -> Available:
    """``pipeline.<module>.<name>`` if that package has landed and exports it."""
    full = f"pipeline.{module}"
    try:
        mod = importlib.import_module(full)
    except ModuleNotFoundError as exc:
        if exc.name is not None and full.startswith(exc.name):
            return Available(None, f"{full} is not available yet")
        return Available(None, f"{full} cannot be imported: {exc}")
    except Exception as exc:  # a half-written package must not break the app
        return Available(None, f"{full} cannot be imported: {type(exc).__name__}: {exc}")
    fn = getattr(mod, name, None)
    if not callable(fn):
        return Available(None, f"{full}.{name} is not available yet")
    return Available(fn)


def stage_function(stage: str) -> Available:
    """``pipeline.<stage>.run_<stage>``."""
    return pipeline_function(stage, f"run_{stage}")


@dataclass
class JobStatus:
    """A snapshot of one job, for the GUI.

    Attributes:
        state: idle / running / done / failed / cancelled.
        fraction: Progress in [0, 1].
        done: Units done (as the stage reports them).
        total: Units in all (0 unknown).
        message: Last progress message, or the error.
        started: ``time.monotonic()`` at start.
        elapsed_s: Seconds since start (or until the end).
        result: What the function returned.
    """

    state: JobState = "idle"
    fraction: float = 0.0
    done: float = 0.0
    total: float = 0.0
    message: str = ""
    started: float = 0.0
    elapsed_s: float = 0.0
    result: Any = None

    @property
    def rate_per_min(self) -> float:
        """Units per minute so far (0 before the first unit)."""
        return 0.0 if self.elapsed_s <= 0 or self.done <= 0 else 60.0 * self.done / self.elapsed_s

    @property
    def eta_s(self) -> float | None:
        """Seconds left at the current rate, or None when unknown."""
        if self.total <= 0 or self.done <= 0 or self.elapsed_s <= 0:
            return None
        return max(0.0, (self.total - self.done) * self.elapsed_s / self.done)


Work = Callable[[ProgressFn, threading.Event], Any]
Listener = Callable[[JobStatus], None]


@dataclass
class Job:
    """One named piece of background work (a stage run, an export...).

    ``listener`` is called from the worker thread on every progress event
    (throttled to ``min_interval_s``) and once at the end.
    """

    name: str
    listener: Listener | None = None
    min_interval_s: float = 0.1
    status: JobStatus = field(default_factory=JobStatus)
    cancel: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _last_emit: float = 0.0

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, work: Work) -> bool:
        """Run ``work(progress, cancel)`` in a new thread; False if one is already running."""
        with self._lock:
            if self.running:
                return False
            self.cancel = threading.Event()
            self.status = JobStatus(state="running", started=time.monotonic(), message="starting")
            self._thread = threading.Thread(
                target=self._run, args=(work,), name=f"r2r2r-app-{self.name}", daemon=True
            )
            self._thread.start()
        self._emit(force=True)
        return True

    def request_cancel(self) -> None:
        """Ask the work to stop at its next check of the cancel event."""
        self.cancel.set()

    def join(self, timeout: float | None = None) -> None:
        thread = self._thread
        if thread is not None:
            thread.join(timeout)

    def _progress(self, event: ProgressEvent) -> None:
        s = self.status
        s.done, s.total = float(event.done), float(event.total)
        s.fraction = event.fraction
        if event.message:
            s.message = event.message
        s.elapsed_s = time.monotonic() - s.started
        self._emit()

    def _emit(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_emit < self.min_interval_s:
            return
        self._last_emit = now
        if self.listener is not None:
            try:
                self.listener(self.status)
            except Exception:
                traceback.print_exc()

    def _run(self, work: Work) -> None:
        s = self.status
        try:
            s.result = work(self._progress, self.cancel)
        except R2R2RError as exc:
            s.state, s.message = ("cancelled" if self.cancel.is_set() else "failed"), str(exc)
        except Exception as exc:  # a stage bug: show it, keep the app alive
            traceback.print_exc()
            s.state, s.message = "failed", f"{type(exc).__name__}: {exc}"
        else:
            if self.cancel.is_set():
                s.state, s.message = "cancelled", "cancelled"
            else:
                s.state, s.fraction = "done", 1.0
                if not s.message or s.message == "starting":
                    s.message = "done"
        s.elapsed_s = time.monotonic() - s.started
        self._emit(force=True)
