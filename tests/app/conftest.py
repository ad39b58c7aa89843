"""Fixtures for the app tests: a free port, a fixture task, one running app per module."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def app_config(root: Path, **overrides: Any) -> Any:
    """An ``AppConfig`` on a free port with its tasks and state under ``root``, no examples."""
    from app.server import AppConfig

    return AppConfig(
        port=free_port(),
        tasks_dir=root / "tasks",
        state_dir=root / "state",
        example_roots=(),
        **overrides,
    )


@pytest.fixture(scope="module")
def app_dirs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("app")


@pytest.fixture(scope="module")
def running_app(app_dirs: Path) -> Iterator[object]:
    from app.server import App

    from ._fixture import build_task

    ws = build_task(app_dirs / "fixture", frames=40)
    app = App(app_config(app_dirs, poll_s=0.1), task=ws.root)
    yield app
    app.close()
