"""Tasks: pick an example or a recent task, build a synthetic example, or make a new task from uploads."""

from __future__ import annotations

import html
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import viser

from pipeline.errors import R2R2RError

from ..catalog import RecentTasks, TaskEntry, find_examples
from ..help import add_help
from ..jobs import Job, JobStatus, pipeline_function
from ..uploads import ScanUpload, UploadLimits, check_scan, check_video, create_task_from_uploads
from ._base import guarded

if TYPE_CHECKING:
    from ..server import App

NONE = "(choose a task)"


@dataclass
class _Pending:
    """Uploads held in memory until 'Create task'."""

    scan: ScanUpload | None = None
    scan_name: str = ""
    demo: bytes = b""
    demo_name: str = ""


class TaskPicker:
    """The first tab: which task is open, and ways to open or make one.

    Args:
        app: The app (opens tasks, knows folders and limits).
        tab: The tab to fill.
    """

    def __init__(self, app: App, tab: viser.GuiTabHandle) -> None:
        self.app = app
        gui = app.server.gui
        self.recent = RecentTasks(app.config.state_dir)
        self.limits: UploadLimits = app.config.limits
        self.pending = _Pending()
        self._lock = threading.Lock()
        self.entries: dict[str, TaskEntry] = {}
        with tab:
            self.help = add_help(gui, "tasks", "Tasks")
            self.current = gui.add_markdown("No task open.")
            self.instruction = gui.add_text(
                "Instruction", "", disabled=True, hint="What the robot should do"
            )
            options: list[str] = [NONE]
            self.dropdown = gui.add_dropdown("Task", options, initial_value=NONE)
            with gui.add_folder(None):
                self.open_button = gui.add_button("Open", icon=viser.Icon.FOLDER_OPEN)
                self.refresh_button = gui.add_button("Refresh list", icon=viser.Icon.REFRESH)
            self.status = gui.add_markdown("")
            with gui.add_folder("Build a synthetic example", expand_by_default=False):
                synthetic = pipeline_function("synthetic", "build_example")
                names = self._example_names()
                self.example = gui.add_dropdown("Example", names or ["(none)"], disabled=not names)
                self.build_button = gui.add_button(
                    "Build small example",
                    disabled=synthetic.fn is None or not names,
                    icon=viser.Icon.HAMMER,
                )
                self.build_progress = gui.add_progress_bar(0.0, visible=False, animated=True)
                self.build_log = gui.add_markdown(
                    "" if synthetic.fn else html.escape(synthetic.reason)
                )
            with gui.add_folder("New task from captures", expand_by_default=False):
                self.new_name = gui.add_text("Name", "", hint="lower-case letters, digits, - and _")
                self.new_instruction = gui.add_text("Instruction", "")
                mb = self.limits.max_upload_bytes / 1e6
                self.scan_upload = gui.add_upload_button(
                    "Upload scan (zip of photos or video)",
                    icon=viser.Icon.UPLOAD,
                    hint=f"at most {mb:.0f} MB",
                )
                self.demo_upload = gui.add_upload_button(
                    "Upload demo video", icon=viser.Icon.UPLOAD, hint=f"at most {mb:.0f} MB"
                )
                self.pending_info = gui.add_markdown("Nothing uploaded yet.")
                self.create_button = gui.add_button("Create task", icon=viser.Icon.PLUS)
        self.build_job = Job("build_example", listener=self._on_build)
        self.open_button.on_click(self._guard(lambda e: self.open_selected()))
        self.refresh_button.on_click(self._guard(lambda e: self.refresh()))
        self.build_button.on_click(self._guard(lambda e: self.build_example()))
        self.scan_upload.on_upload(self._guard(self._on_scan))
        self.demo_upload.on_upload(self._guard(self._on_demo))
        self.create_button.on_click(self._guard(lambda e: self.create()))
        self.instruction.on_update(self._guard(self._on_instruction))
        self.refresh()

    # Plumbing.
    def _guard(self, fn: Callable[[Any], object]) -> Callable[[Any], None]:
        """Panel-style guard; runs with no task open too (this tab opens one)."""

        def skip() -> bool:
            state = self.app.state
            return state is not None and state.is_programmatic()

        return guarded(fn, skip=skip, say=self.say)

    def say(self, text: str, *, error: bool = False) -> None:
        line = html.escape(" ".join(text.split()))
        self.status.content = f"**⚠ {line}**" if error else line

    @staticmethod
    def _example_names() -> list[str]:
        try:
            from pipeline.synthetic import EXAMPLES
        except Exception:
            return []
        return list(EXAMPLES)

    # The list.
    def refresh(self) -> None:
        """Re-scan example folders and the recent list."""
        entries = [*self.recent.entries(), *find_examples(self.app.config.example_roots)]
        seen: set[Path] = set()
        self.entries = {}
        for e in entries:
            if e.path in seen:
                continue
            seen.add(e.path)
            self.entries[e.label] = e
        options = [NONE, *self.entries]
        self.dropdown.options = options
        open_path = self.app.state.ws.root if self.app.state is not None else None
        for label, e in self.entries.items():
            if e.path == open_path:
                self.dropdown.value = label
                break

    def open_selected(self) -> None:
        entry = self.entries.get(str(self.dropdown.value))
        if entry is None:
            self.say("choose a task first")
            return
        self.app.open_task(entry.path)

    def on_opened(self, root: Path) -> None:
        """Called by the app after a task opened."""
        self.recent.add(root)
        state = self.app.state
        assert state is not None
        task = state.task
        self.current.content = f"**Open: {html.escape(task.name)}** · `{html.escape(str(root))}`"
        with state.programmatic():
            self.instruction.disabled = False
            self.instruction.value = task.instruction
        self.refresh()
        self.say(f"opened {task.name}")

    def on_task_change(self, from_disk: bool) -> None:
        state = self.app.state
        if state is not None and from_disk:
            with state.programmatic():
                self.instruction.value = state.task.instruction

    def _on_instruction(self, _: Any) -> None:
        state = self.app.state
        if state is None:
            return

        def change(task: Any) -> None:
            # Read under the task lock: a value read before it could be an older prefix
            # of what the user typed, saved after a newer one.
            task.instruction = str(self.instruction.value)

        state.edit(change, source="tasks")

    # Synthetic examples.
    def build_example(self) -> None:
        found = pipeline_function("synthetic", "build_example")
        if found.fn is None:
            self.build_log.content = html.escape(found.reason)
            return
        name = str(self.example.value)
        fn = found.fn

        def work(progress: Any, cancel: threading.Event) -> Path:
            del cancel
            ws = fn(name, size="small", progress=progress)
            return Path(ws.root)

        if not self.build_job.start(work):
            self.build_log.content = "a build is already running"

    def _on_build(self, s: JobStatus) -> None:
        self.build_progress.visible = s.state == "running"
        self.build_progress.value = round(100 * s.fraction, 1)
        self.build_button.disabled = s.state == "running"
        if s.state == "done" and isinstance(s.result, Path):
            self.build_log.content = f"built in {s.elapsed_s:.0f} s"
            self.app.open_task(s.result)
        elif s.state == "failed":
            self.build_log.content = f"**⚠ {html.escape(s.message)}**"
        else:
            self.build_log.content = html.escape(s.message)

    # New task.
    def _on_scan(self, event: Any) -> None:
        upload = event.target.value
        self.pending.scan = None
        self.pending_info.content = "checking the scan…"
        scan = check_scan(upload.content, self.limits)
        with self._lock:
            self.pending.scan, self.pending.scan_name = scan, upload.name
        self._show_pending()

    def _on_demo(self, event: Any) -> None:
        upload = event.target.value
        check_video(upload.content, self.limits)
        with self._lock:
            self.pending.demo, self.pending.demo_name = upload.content, upload.name
        self._show_pending()

    def _show_pending(self) -> None:
        p = self.pending
        scan = "no scan"
        if p.scan is not None:
            scan = (
                f"scan: {len(p.scan.images)} photos"
                + (f" ({p.scan.ignored} other files ignored)" if p.scan.ignored else "")
                if p.scan.kind == "zip"
                else f"scan: {p.scan.kind} video, {len(p.scan.video) / 1e6:.1f} MB"
            )
        demo = f"demo: {len(p.demo) / 1e6:.1f} MB video" if p.demo else "no demo video"
        self.pending_info.content = html.escape(f"{scan} · {demo}")

    def create(self) -> None:
        with self._lock:
            scan, demo = self.pending.scan, self.pending.demo
        if scan is None or not demo:
            raise R2R2RError("upload both a scan and a demo video first")
        ws = create_task_from_uploads(
            self.app.config.tasks_dir,
            str(self.new_name.value).strip(),
            scan,
            demo,
            instruction=str(self.new_instruction.value),
            limits=self.limits,
        )
        with self._lock:
            self.pending = _Pending()
        self.pending_info.content = "Nothing uploaded yet."
        self.app.open_task(ws.root)
