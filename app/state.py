"""The open task's state flow: one in-memory :class:`Task`, one lock, atomic saves, a disk watch.

Viser runs GUI callbacks on a thread pool, and assigning ``handle.value`` from
Python fires that handle's callbacks *synchronously, in the assigning thread*.
So the app follows three rules:

1. Every edit goes through :meth:`TaskState.edit`: under the lock it copies the
   task, applies the change, validates, saves ``task.json`` atomically and
   swaps the copy in. A failed validation leaves both memory and disk as they were.
2. Code that pushes state *into* widgets wraps the assignments in
   :meth:`TaskState.programmatic`; widget callbacks start with
   ``if state.is_programmatic(): return``. The flag is thread-local, so a
   refresh on one thread never swallows a real user edit arriving on another.
3. A watcher thread polls ``task.json`` (inode, size, mtime) and the stage
   manifests. A change made by someone else (another tab's server, the CLI, an
   editor) is loaded and announced with ``from_disk=True``: last write wins,
   and the GUI refreshes to show what won.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import R2R2RError
from pipeline.task import STAGES, Task, Workspace

_Stamp = tuple[int, int, int]  # (inode, size, mtime_ns)


@dataclass(frozen=True)
class TaskChange:
    """One change of the open task.

    Attributes:
        source: Who made it (a panel name, ``"disk"`` for an outside write).
        from_disk: True when it was loaded from a write by someone else.
        revision: Monotonic counter of the in-memory task.
    """

    source: str
    from_disk: bool
    revision: int


@dataclass(frozen=True)
class ArtifactChange:
    """A stage's output folder got a new (or lost its) ``manifest.json``."""

    stage: str


Listener = Callable[[TaskChange], None]
ArtifactListener = Callable[[ArtifactChange], None]


def _stamp(path: Path) -> _Stamp | None:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


class TaskState:
    """The task being edited in the app; safe to use from any thread.

    Args:
        ws: The task workspace (must hold a valid ``task.json``).
        poll_s: How often the watcher looks at the disk.
    """

    def __init__(self, ws: Workspace, *, poll_s: float = 0.5) -> None:
        self.ws = ws
        self.lock = threading.RLock()
        self._task = ws.load()
        self._stamp = _stamp(ws.task_path)
        self._revision = 0
        self._local = threading.local()
        self._listeners: list[Listener] = []
        self._artifact_listeners: list[ArtifactListener] = []
        self._manifests = {s: _stamp(self._manifest_path(s)) for s in STAGES}
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._watcher: threading.Thread | None = None

    # Reading.
    @property
    def task(self) -> Task:
        """The current task. Treat it as read-only; change it with :meth:`edit`."""
        with self.lock:
            return self._task

    @property
    def revision(self) -> int:
        with self.lock:
            return self._revision

    # Writing.
    def edit(self, change: Callable[[Task], None], *, source: str) -> Task:
        """Apply ``change`` to a copy of the task, validate it, save it atomically, swap it in.

        Args:
            change: Mutates the given copy in place (the models validate each assignment).
            source: Name of the editor, passed to listeners.

        Returns:
            The new task.

        Raises:
            R2R2RError: when the change is invalid or cannot be saved; nothing changes then.
        """
        # Take in an outside write first, so an edit here does not silently undo one made
        # elsewhere since the last poll (only a truly simultaneous write is lost: last wins).
        self.check_disk()
        with self.lock:
            draft = self._task.model_copy(deep=True)
            try:
                change(draft)
                checked = Task.model_validate(draft.model_dump())
            except ValueError as exc:  # pydantic.ValidationError is a ValueError
                raise R2R2RError(f"invalid edit: {_first_line(exc)}") from None
            self.ws.save(checked)
            self._task = checked
            self._stamp = _stamp(self.ws.task_path)
            self._revision += 1
            event = TaskChange(source=source, from_disk=False, revision=self._revision)
        self._emit(event)
        return checked

    # The programmatic-update guard.
    @contextlib.contextmanager
    def programmatic(self) -> Iterator[None]:
        """Mark widget assignments made in this block (this thread) as not-from-the-user."""
        depth = getattr(self._local, "depth", 0)
        self._local.depth = depth + 1
        try:
            yield
        finally:
            self._local.depth = depth

    def is_programmatic(self) -> bool:
        """True inside :meth:`programmatic` on the calling thread."""
        return getattr(self._local, "depth", 0) > 0

    # Listeners.
    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener`` after every change; returns an unsubscribe function."""
        with self.lock:
            self._listeners.append(listener)

        def unsubscribe() -> None:
            with self.lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return unsubscribe

    def subscribe_artifacts(self, listener: ArtifactListener) -> Callable[[], None]:
        """Call ``listener`` when a stage's manifest appears, changes or vanishes."""
        with self.lock:
            self._artifact_listeners.append(listener)

        def unsubscribe() -> None:
            with self.lock:
                if listener in self._artifact_listeners:
                    self._artifact_listeners.remove(listener)

        return unsubscribe

    def _emit(self, event: TaskChange) -> None:
        with self.lock:
            listeners = tuple(self._listeners)
        for listener in listeners:
            listener(event)

    # The disk watch.
    def _manifest_path(self, stage: str) -> Path:
        return self.ws.root / STAGES[stage].folder / "manifest.json"

    def check_disk(self) -> bool:
        """Reload ``task.json`` if someone else rewrote it; announce changed manifests.

        Returns:
            True when the task was reloaded.
        """
        reloaded: TaskChange | None = None
        with self.lock:
            stamp = _stamp(self.ws.task_path)
            if stamp is not None and stamp != self._stamp:
                try:
                    task = self.ws.load()
                except R2R2RError:
                    # Half-edited by hand or invalid: keep ours, look again next poll.
                    task = None
                self._stamp = stamp
                if task is not None and task != self._task:
                    self._task = task
                    self._revision += 1
                    reloaded = TaskChange(source="disk", from_disk=True, revision=self._revision)
            changed = []
            for stage in STAGES:
                s = _stamp(self._manifest_path(stage))
                if s != self._manifests[stage]:
                    self._manifests[stage] = s
                    changed.append(stage)
            artifact_listeners = tuple(self._artifact_listeners)
        if reloaded is not None:
            self._emit(reloaded)
        for stage in changed:
            for listener in artifact_listeners:
                listener(ArtifactChange(stage))
        return reloaded is not None

    def start_watching(self) -> None:
        """Poll the disk in a daemon thread until :meth:`close`."""
        if self._watcher is not None:
            return
        self._watcher = threading.Thread(target=self._watch, name="r2r2r-app-watch", daemon=True)
        self._watcher.start()

    def _watch(self) -> None:
        while not self._stop.wait(self._poll_s):
            try:
                self.check_disk()
            except Exception as exc:  # keep watching; a listener bug must not end the watch
                print(f"r2r2r app: watcher: {exc!r}")

    def close(self) -> None:
        """Stop the watcher and drop every listener."""
        self._stop.set()
        if self._watcher is not None and self._watcher is not threading.current_thread():
            self._watcher.join(timeout=2.0)
        with self.lock:
            self._listeners.clear()
            self._artifact_listeners.clear()


def _first_line(exc: BaseException) -> str:
    errors: Any = getattr(exc, "errors", None)
    if callable(errors):
        try:
            listed: Any = errors()
            first: Any = listed[0]
            loc = ".".join(str(p) for p in first.get("loc", ()))
            return f"{loc}: {first.get('msg', exc)}" if loc else str(first.get("msg", exc))
        except Exception:
            pass
    return " ".join(str(exc).split())[:200]
