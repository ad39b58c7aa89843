"""Shared test set-up: offline robot models, offscreen rendering, cached example tasks."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"

os.environ.setdefault("MENAGERIE_ROOT", str(SHARED / "menagerie"))
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


import shutil  # noqa: E402
import threading  # noqa: E402
from collections.abc import Callable  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def staged_toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small ``pick_toy`` example after the real reconstruct, track and plan stages.

    Built once per test session in a temporary folder (never from a cache of an
    older code version). Tests that change it must copy it first (``copy_task``).
    """
    from pipeline.plan import run_plan
    from pipeline.reconstruct import run_reconstruct
    from pipeline.synthetic import build_example
    from pipeline.task import Workspace
    from pipeline.track import run_track

    example = build_example("pick_toy", size="small")
    root = tmp_path_factory.mktemp("staged") / "pick_toy"
    shutil.copytree(example.root, root)
    ws = Workspace.open(root)
    task = ws.load()
    task.plan.episodes = 4
    task.generate.episodes = 2
    task.generate.workers = 1
    task.render.width = task.render.height = 96
    ws.save(task)
    run_reconstruct(ws)
    run_track(ws, use_cache=False)
    run_plan(ws)
    return root


@pytest.fixture(scope="session")
def planned_toy(staged_toy: Path) -> Path:
    """``staged_toy`` (its plans included), named for the tests that read the plans."""
    return staged_toy


@pytest.fixture(scope="session")
def generated_toy(planned_toy: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``staged_toy`` after the real generate stage too (2 episodes at 96x96)."""
    from pipeline.generate import run_generate
    from pipeline.task import Workspace

    root = tmp_path_factory.mktemp("generated") / "pick_toy"
    shutil.copytree(planned_toy, root)
    run_generate(Workspace.open(root), workers=1)
    return root


@pytest.fixture
def copy_task(tmp_path: Path) -> Callable[[Path], Path]:
    """Copy a task folder into this test's tmp dir, so the test may damage it."""

    def copy(src: Path) -> Path:
        dst = tmp_path / src.name
        shutil.copytree(src, dst, symlinks=True)
        return dst

    return copy


EXIT_GRACE_S = 120.0
"""Seconds the test process may take to exit after the session before it is ended."""
_EXIT_STATUS = pytest.StashKey[int]()


def pytest_unconfigure(config: pytest.Config) -> None:
    """End the process if it has not exited ``EXIT_GRACE_S`` after the session.

    pytest-timeout fails a hung test but cannot end the thread that hung, and the
    interpreter's exit joins some threads (a process pool's manager thread) with no limit:
    one hang would then hold CI until its own limit instead of failing in minutes. The
    status is non-zero even after a passing session: a hang at exit is a bug.
    """
    status = config.stash.get(_EXIT_STATUS, 1)

    def _end() -> None:
        print(
            f"\nconftest: the test process had not exited {EXIT_GRACE_S:.0f} s after the session; ending it"
        )
        os._exit(status or 1)

    watchdog = threading.Timer(EXIT_GRACE_S, _end)
    watchdog.daemon = True
    watchdog.start()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config.stash[_EXIT_STATUS] = int(exitstatus)
