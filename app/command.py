"""``r2r2r app [TASK]``: the browser authoring tool."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

HELP = "open the browser authoring app (http://127.0.0.1:8080) on a task, or pick one there"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "task", nargs="?", type=Path, help="task folder to open (default: the most recent one)"
    )
    parser.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to listen on (default 127.0.0.1, this machine only; anything else is reachable from the network)",
    )
    parser.add_argument(
        "--tasks-dir",
        type=Path,
        default=Path("tasks"),
        help="where 'new task' creates task folders (default ./tasks)",
    )
    parser.add_argument(
        "--state-dir", type=Path, default=None, help="where the recent-task list is kept"
    )


def run(args: argparse.Namespace) -> int:
    from .catalog import default_state_dir
    from .server import App, AppConfig

    config = AppConfig(
        host=args.host,
        port=args.port,
        tasks_dir=Path(args.tasks_dir).expanduser().resolve(),
        state_dir=Path(args.state_dir).expanduser() if args.state_dir else default_state_dir(),
    )
    app = App(config, task=args.task)

    def stop(signum: int, frame: object) -> None:
        raise SystemExit(0)

    # After the App is up: some stage libraries (pycolmap's glog) install their own
    # SIGTERM handler on import, which dumps a stack trace instead of shutting down.
    signal.signal(signal.SIGTERM, stop)
    print(f"r2r2r app: open {app.url} (Ctrl-C to stop)")
    try:
        app.wait()
    finally:
        app.close()
    return 0
