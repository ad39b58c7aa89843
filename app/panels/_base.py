"""What every panel shares: the app context, mount/unmount, guarded callbacks, stage controls."""

from __future__ import annotations

import contextlib
import html
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

import viser

from pipeline.errors import R2R2RError
from pipeline.task import stage_status

from ..help import add_help
from ..jobs import Available, Job, JobStatus, Work
from ..state import ArtifactChange, TaskChange, TaskState

T = TypeVar("T")

STATUS_BADGE = {
    "fresh": "fresh (outputs match the inputs)",
    "stale": "stale (an input changed since the last run)",
    "missing": "missing (not run yet)",
}


def guarded(
    fn: Callable[[Any], object],
    *,
    skip: Callable[[], bool],
    say: Callable[..., None],
) -> Callable[[Any], None]:
    """Wrap a widget callback so that a failure shows in the GUI instead of vanishing.

    Args:
        fn: The callback (takes viser's event).
        skip: True when the call must be ignored (a programmatic update, no task open).
        say: Shows a one-line message, ``say(text, error=True)``.

    An :class:`R2R2RError` shows its one line; any other error also prints its traceback.
    """

    def wrapped(event: Any) -> None:
        if skip():
            return
        try:
            fn(event)
        except R2R2RError as exc:
            say(str(exc), error=True)
        except Exception as exc:
            traceback.print_exc()
            say(f"{type(exc).__name__}: {exc}", error=True)

    return wrapped


class Views:
    """Which panel's 3D content is shown: one scene root per panel, one dropdown to pick."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self._roots: dict[str, viser.FrameHandle] = {}
        self._current = "scan"
        self._lock = threading.RLock()
        self.dropdown: viser.GuiDropdownHandle[str] | None = None

    def root(self, view: str) -> str:
        """Scene path of the view's root frame (created on first use)."""
        with self._lock:
            if view not in self._roots or self._roots[view]._impl.removed:
                self._roots[view] = self.server.scene.add_frame(
                    f"/{view}", show_axes=False, visible=view == self._current
                )
            return f"/{view}"

    def clear(self, view: str) -> None:
        """Remove everything under the view's root."""
        with self._lock:
            handle = self._roots.pop(view, None)
            if handle is not None and not handle._impl.removed:
                handle.remove()

    def clear_prefix(self, view: str, sub: str) -> str:
        """Empty ``/<view>/<sub>`` (and re-create it as an empty frame); returns its path."""
        path = f"{self.root(view)}/{sub}"
        self.server.scene.remove_by_name(path)
        self.server.scene.add_frame(path, show_axes=False)
        return path

    @property
    def current(self) -> str:
        return self._current

    def show(self, view: str) -> None:
        """Make ``view`` the visible one (and reflect it in the dropdown)."""
        with self._lock:
            self._current = view
            for name, handle in self._roots.items():
                if not handle._impl.removed:
                    handle.visible = name == view
        if (
            self.dropdown is not None
            and self.dropdown.value != view
            and view in self.dropdown.options
        ):
            self.dropdown.value = view


@dataclass
class Context:
    """What panels need from the app.

    Attributes:
        server: The viser server (shared GUI and scene: every tab sees the same state).
        state: The open task.
        views: The 3D view switch.
        build_lock: Held while GUI structure is added or removed (viser's
            container contexts are per thread and may not be entered concurrently).
        background: A single worker for slow reads (stage status digests).
    """

    server: viser.ViserServer
    state: TaskState
    views: Views
    build_lock: threading.RLock = field(default_factory=threading.RLock)
    background: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(max_workers=1)
    )
    panels: dict[str, Panel] = field(default_factory=dict)

    @property
    def ws(self):
        return self.state.ws

    def notify(self, title: str, body: str, *, color: str = "blue", seconds: float = 6.0) -> None:
        """A toast in every open tab."""
        for client in self.server.get_clients().values():
            with contextlib.suppress(Exception):
                client.add_notification(title, body, auto_close_seconds=seconds, color=color)  # type: ignore[arg-type]


class Panel:
    """One stage's tab. Subclasses implement :meth:`build` (widgets + scene) and react to changes.

    A panel is created once per app with its tab; :meth:`mount` fills it for
    a task and :meth:`unmount` empties it when another task is opened.
    """

    name: ClassVar[str] = ""
    label: ClassVar[str] = ""
    view: ClassVar[str | None] = None

    def __init__(self, server: viser.ViserServer, tab: viser.GuiTabHandle) -> None:
        self.server = server
        self.tab = tab
        self._ctx: Context | None = None
        self._container: viser.GuiFolderHandle | None = None
        self._unsubscribe: list[Callable[[], None]] = []
        self.message: viser.GuiMarkdownHandle | None = None
        with tab:
            self.help = add_help(server.gui, self.name, self.label)

    @property
    def ctx(self) -> Context:
        assert self._ctx is not None, "panel used before mount()"
        return self._ctx

    @property
    def mounted(self) -> bool:
        return self._ctx is not None

    @property
    def state(self) -> TaskState:
        return self.ctx.state

    @property
    def gui(self) -> viser.GuiApi:
        return self.server.gui

    @property
    def scene(self) -> viser.SceneApi:
        return self.server.scene

    def scene_root(self) -> str:
        assert self.view is not None
        return self.ctx.views.root(self.view)

    # Lifecycle.
    def mount(self, ctx: Context) -> None:
        with ctx.build_lock:
            self._ctx = ctx
            with self.tab:
                self._container = self.gui.add_folder(None)
                with self._container:
                    if self.view is not None:
                        show = self.gui.add_button(
                            f"Show {self.view} in 3D", icon=viser.Icon.EYE, color="gray"
                        )
                        show.on_click(lambda _: ctx.views.show(str(self.view)))
                    self.build()
                    self.message = self.gui.add_markdown("", order=10_000)
        self._unsubscribe.append(ctx.state.subscribe(self._on_change))
        self._unsubscribe.append(ctx.state.subscribe_artifacts(self._on_artifacts))

    def unmount(self) -> None:
        if self._ctx is None:
            return
        with self._ctx.build_lock:
            for unsubscribe in self._unsubscribe:
                unsubscribe()
            self._unsubscribe.clear()
            self.teardown()
            if self._container is not None:
                self._container.remove()
                self._container = None
            if self.view is not None:
                self._ctx.views.clear(self.view)
            self._ctx = None

    def build(self) -> None:
        """Add widgets (inside the panel's container) and scene nodes."""

    def teardown(self) -> None:
        """Stop anything the panel started (threads, timers)."""

    def on_task_change(self, change: TaskChange) -> None:
        """The task changed (``change.from_disk``: someone else wrote it; refresh widgets)."""

    def on_artifacts(self, change: ArtifactChange) -> None:
        """A stage's outputs changed on disk."""

    def _on_change(self, change: TaskChange) -> None:
        if self._ctx is None:
            return
        try:
            with self.state.programmatic():
                self.on_task_change(change)
        except Exception as exc:
            traceback.print_exc()
            self.say(f"refresh failed: {exc}", error=True)

    def _on_artifacts(self, change: ArtifactChange) -> None:
        if self._ctx is None:
            return
        try:
            with self.state.programmatic():
                self.on_artifacts(change)
        except Exception as exc:
            traceback.print_exc()
            self.say(f"reload failed: {exc}", error=True)

    # Helpers.
    def say(self, text: str, *, error: bool = False) -> None:
        """Show a one-line message at the bottom of the panel."""
        if self.message is None:
            return
        line = html.escape(" ".join(text.split()))
        self.message.content = f"**⚠ {line}**" if error else line

    def user(self, fn: Callable[[Any], object]) -> Callable[[Any], None]:
        """Wrap a widget callback: skip programmatic updates, show errors in the panel."""
        return guarded(
            fn, skip=lambda: self._ctx is None or self.state.is_programmatic(), say=self.say
        )

    def changed(self, key: str, value: Any) -> bool:
        """Whether ``value`` differs from the one last seen under ``key`` (and remember it)."""
        seen: dict[str, Any] = self.__dict__.setdefault("_seen", {})
        if key in seen and seen[key] == value:
            return False
        seen[key] = value
        return True

    def set_quietly(self, handle: Any, value: Any) -> None:
        """Assign a widget value without triggering a save."""
        with self.state.programmatic():
            handle.value = value

    def edit(self, change: Callable[[Any], None]) -> None:
        """Edit the task (saved atomically); errors surface in the panel."""
        self.state.edit(change, source=self.name)


class StageControls:
    """Status badge, run and cancel buttons, progress bar and log line for one stage.

    Args:
        panel: The owning panel (its context supplies the task).
        stage: Pipeline stage name (``track``...).
        runner: Returns the work to run, or an :class:`Available` without a function.
        run_label: Button text.
        on_done: Called (from the worker) after a successful run.
    """

    def __init__(
        self,
        panel: Panel,
        stage: str,
        runner: Callable[[], tuple[Work | None, str]],
        *,
        run_label: str | None = None,
        on_done: Callable[[JobStatus], None] | None = None,
        status_stage: str | None = None,
    ) -> None:
        self.panel = panel
        self.stage = stage
        self.status_stage = status_stage if status_stage is not None else stage
        self.runner = runner
        self.on_done = on_done
        gui = panel.gui
        self.badge = gui.add_markdown(f"**{stage}**: …")
        with gui.add_folder(None):
            self.run_button = gui.add_button(
                run_label or f"Run {stage}", icon=viser.Icon.PLAYER_PLAY
            )
            self.cancel_button = gui.add_button(
                "Cancel", color="red", visible=False, icon=viser.Icon.X
            )
        self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.log = gui.add_markdown("")
        self.job = Job(stage, listener=self._on_job, min_interval_s=0.15)
        self.run_button.on_click(panel.user(lambda _: self.start()))
        self.cancel_button.on_click(panel.user(lambda _: self._cancel()))
        self._status_pending = threading.Event()
        self.refresh_status()

    def available(self) -> bool:
        work, reason = self.runner()
        if work is None:
            self.log.content = html.escape(reason)
            self.run_button.disabled = True
        return work is not None

    def start(self) -> bool:
        """Start the stage in the background; False if unavailable or already running."""
        work, reason = self.runner()
        if work is None:
            self.log.content = html.escape(reason)
            return False
        return self.job.start(work)

    def _cancel(self) -> None:
        self.job.request_cancel()

    def _on_job(self, s: JobStatus) -> None:
        if not self.panel.mounted:
            return
        running = s.state == "running"
        self.run_button.disabled = running
        self.cancel_button.visible = running
        self.progress.visible = running
        self.progress.value = round(100.0 * s.fraction, 1)
        text = html.escape(" ".join(s.message.split()))[:300]
        if s.state == "failed":
            self.log.content = f"**⚠ failed:** {text}"
        elif s.state == "done":
            self.log.content = f"✔ done in {s.elapsed_s:.1f} s. {text if text != 'done' else ''}"
        elif s.state == "cancelled":
            self.log.content = "cancelled"
        else:
            self.log.content = f"{100.0 * s.fraction:.0f}% · {text}"
        if s.state != "running":
            for controls in _all_controls(self.panel):
                controls.refresh_status()
            if s.state == "done" and self.on_done is not None:
                self.on_done(s)

    def refresh_status(self) -> None:
        """Recompute fresh/stale/missing off the GUI thread (hashing inputs can take a moment)."""
        if not self.panel.mounted or self._status_pending.is_set():
            return
        self._status_pending.set()
        ctx = self.panel.ctx

        def compute() -> None:
            time.sleep(0.05)  # coalesce bursts of edits
            self._status_pending.clear()
            if not self.panel.mounted:
                return
            try:
                status = stage_status(ctx.ws, self.status_stage, ctx.state.task)
                text = STATUS_BADGE[status]
            except Exception as exc:
                text = f"status unknown ({exc})"
            self.badge.content = f"**{self.status_stage}**: {text}"

        ctx.background.submit(compute)


def _all_controls(panel: Panel) -> list[StageControls]:
    out: list[StageControls] = []
    for p in panel.ctx.panels.values():
        for value in vars(p).values():
            if isinstance(value, StageControls):
                out.append(value)
    return out


def stage_runner(
    panel: Panel, stage: str, available: Callable[[], Available]
) -> Callable[[], tuple[Work | None, str]]:
    """A :class:`StageControls` runner for ``pipeline.<stage>.run_<stage>(ws, progress=, cancel=)``."""

    def runner() -> tuple[Work | None, str]:
        found = available()
        if found.fn is None:
            return None, found.reason
        fn = found.fn
        ws = panel.ctx.ws

        def work(progress: Any, cancel: threading.Event) -> Any:
            return fn(ws, progress=progress, cancel=cancel)

        return work, ""

    return runner
