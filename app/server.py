"""The app: one viser server, a tab per stage, one open task at a time.

All GUI and scene state lives on the server (``server.gui`` / ``server.scene``),
so every browser tab shows the same task and sees the others' edits live; a
page reload gets the current state replayed. What must survive a restart is in
``task.json`` (every edit) and the recent list (which task was open).
"""

from __future__ import annotations

import contextlib
import ipaddress
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

# pandas is imported lazily by plotly (the track's plot, in a GUI callback's thread) and by
# lerobot (in a generation's thread). Two threads importing it at once can meet it half
# initialised ("partially initialized module 'pandas'", seen in the load test), so it is
# imported here, before the app starts any thread.
import pandas  # noqa: F401
import viser
import viser._messages as viser_messages

from pipeline.errors import R2R2RError
from pipeline.task import Workspace

from .catalog import RecentTasks, default_state_dir
from .panels._base import Context, Panel, Views
from .panels.generate import GeneratePanel
from .panels.grasps import GraspsPanel
from .panels.parts import PartsPanel
from .panels.placement import PlacementPanel
from .panels.robot import RobotPanel
from .panels.tasks import TaskPicker
from .panels.track import TrackPanel
from .state import TaskChange, TaskState
from .uploads import UploadLimits

PANELS: tuple[type[Panel], ...] = (
    PartsPanel,
    TrackPanel,
    PlacementPanel,
    GraspsPanel,
    RobotPanel,
    GeneratePanel,
)
VIEWS = ("scan", "track", "placement", "grasps", "robot")


@dataclass(frozen=True)
class AppConfig:
    """How the app is served and where it keeps things.

    Attributes:
        host: Interface to bind; loopback unless asked otherwise.
        port: TCP port.
        tasks_dir: Where "new task" creates task folders.
        state_dir: Where the recent-task list lives.
        example_roots: Folders searched for example tasks (None: the repo's).
        limits: Upload caps.
        poll_s: How often task.json is checked for outside edits.
    """

    host: str = "127.0.0.1"
    port: int = 8080
    tasks_dir: Path = field(default_factory=lambda: Path("tasks").resolve())
    state_dir: Path = field(default_factory=default_state_dir)
    example_roots: tuple[Path, ...] | None = None
    limits: UploadLimits = field(default_factory=UploadLimits)
    poll_s: float = 0.5


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class App:
    """The r2r2r authoring app.

    Args:
        config: Where and how to serve.
        task: A task folder to open at once; None reopens the most recent one.
    """

    def __init__(self, config: AppConfig | None = None, task: Path | str | None = None) -> None:
        self.config = config or AppConfig()
        if not is_loopback(self.config.host):
            print(
                f"r2r2r app: WARNING: listening on {self.config.host}, reachable from other machines; "
                "anyone who can connect can edit tasks and upload files. Use --host 127.0.0.1 to keep it local.",
                file=sys.stderr,
            )
        self.server = viser.ViserServer(
            host=self.config.host, port=self.config.port, label="r2r2r", verbose=False
        )
        self._disable_share_link()
        self.server.gui.configure_theme(
            show_share_button=False, control_width="large", show_logo=False
        )
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = (0.55, -0.75, 0.55)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.05)
        self.server.scene.add_grid(
            "/grid", width=1.0, height=1.0, cell_size=0.05, section_size=0.25, plane="xy"
        )
        self.state: TaskState | None = None
        self.ctx: Context | None = None
        self._lock = threading.RLock()
        self.views = Views(self.server)
        gui = self.server.gui
        if not is_loopback(self.config.host):
            gui.add_markdown(f"**⚠ Served on {self.config.host}: reachable from other machines.**")
        self.views.dropdown = gui.add_dropdown(
            "3D view", list(VIEWS), initial_value=self.views.current
        )

        @self.views.dropdown.on_update
        def _(_: object) -> None:
            assert self.views.dropdown is not None
            self.views.show(str(self.views.dropdown.value))

        self.tabs = gui.add_tab_group()
        self.picker = TaskPicker(self, self.tabs.add_tab("Tasks", viser.Icon.LIST))
        self.panels: dict[str, Panel] = {}
        for cls in PANELS:
            self.panels[cls.name] = cls(self.server, self.tabs.add_tab(cls.label))
        self._limit_uploads()
        start = (
            Path(task)
            if task is not None
            else next(iter(RecentTasks(self.config.state_dir).load()), None)
        )
        if start is not None:
            try:
                self.open_task(start)
            except R2R2RError as exc:
                if task is not None:
                    self.close()
                    raise
                self.picker.say(f"could not reopen {start}: {exc}", error=True)

    # Serving.
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.config.host if self.config.host not in ("0.0.0.0", "::") else "127.0.0.1"
        return f"http://{host}:{self.port}"

    def _disable_share_link(self) -> None:
        # The share link tunnels the app to a public URL; an authoring tool that
        # writes files must never do that, so the request handler is removed.
        ws = self.server._websock_server
        for message in (viser_messages.ShareUrlRequest,):
            with contextlib.suppress(AssertionError, KeyError):
                ws.unregister_handler(message)
        self.server.request_share_url = lambda verbose=True: None  # type: ignore[method-assign]

    def _limit_uploads(self) -> None:
        # Refuse an upload at its first message when it declares more than the cap,
        # before any part is buffered in memory.
        limit = self.config.limits.max_upload_bytes
        gui = self.server.gui

        def check(client_id: int, message: viser_messages.FileTransferStartUpload) -> None:
            if message.size_bytes > limit:
                gui._current_file_upload_states.pop(message.transfer_uuid, None)
                self.picker.say(
                    f"'{message.filename}' is {message.size_bytes / 1e6:.0f} MB, over the {limit / 1e6:.0f} MB upload limit",
                    error=True,
                )

        self.server._websock_server.register_handler(viser_messages.FileTransferStartUpload, check)  # type: ignore[arg-type]

    # Tasks.
    def open_task(self, root: Path | str) -> TaskState:
        """Open a task folder: close the current one, load ``task.json``, fill every panel."""
        ws = Workspace.open(root)
        with self._lock:
            self._close_task()
            state = TaskState(ws, poll_s=self.config.poll_s)
            self.state = state
            ctx = Context(self.server, state, self.views)
            ctx.panels.update(self.panels)
            self.ctx = ctx
            state.subscribe(self._on_change)
            for panel in self.panels.values():
                try:
                    panel.mount(ctx)
                except Exception as exc:  # one broken panel must not take the app down
                    import traceback

                    traceback.print_exc()
                    self.picker.say(f"{panel.label} panel failed: {exc}", error=True)
            state.start_watching()
            self.views.show("track" if (ws.track_dir / "manifest.json").is_file() else "scan")
        self.picker.on_opened(ws.root)
        return state

    def _on_change(self, change: TaskChange) -> None:
        self.picker.on_task_change(change.from_disk)
        if change.from_disk and self.ctx is not None:
            self.ctx.notify(
                "task.json changed on disk", "Reloaded: the last write wins.", color="yellow"
            )

    def _close_task(self) -> None:
        for panel in self.panels.values():
            try:
                panel.unmount()
            except Exception:
                import traceback

                traceback.print_exc()
        if self.state is not None:
            self.state.close()
        if self.ctx is not None:
            self.ctx.background.shutdown(wait=False, cancel_futures=True)
        self.state, self.ctx = None, None

    def close(self) -> None:
        """Stop everything: panels, watcher, server."""
        with self._lock:
            self._close_task()
        self.server.stop()

    def wait(self) -> None:
        """Block until interrupted (Ctrl-C)."""
        self.server.sleep_forever()
