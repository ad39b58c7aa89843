"""``r2r2r demo``: builds the example and walks the stages it is asked for."""

from __future__ import annotations

import pytest

from pipeline.cli import main


def test_demo_builds_the_example_and_runs_no_stage_when_told(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["demo", "--size", "small", "--stages", "", "--no-app"]) == 0
    out = capsys.readouterr().out
    assert "example task 'pick_toy' (small) ready" in out
    assert "ran no stages" in out


def test_demo_rejects_an_unknown_stage(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--size", "small", "--stages", "reconstruct,juggle", "--no-app"]) == 2
    assert "unknown stage(s) juggle" in capsys.readouterr().err
