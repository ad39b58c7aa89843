"""The r2r2r console script: subcommands listed, user errors as one line without a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def _r2r2r(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_help_lists_the_stages() -> None:
    out = _r2r2r("--help")
    assert out.returncode == 0
    assert "COMMAND" in out.stdout


def test_no_command_prints_help_and_fails() -> None:
    out = _r2r2r()
    assert out.returncode == 2
    assert "usage: r2r2r" in out.stdout
