"""Load: three browser clients scrub and edit one task at once while a generation runs (issue #9, item 5).

The browser run is in ``_load.py`` (shared with ``benchmarks/app.py --load``):
no exception in the server log, no lost edit in ``task.json``, scrubbing within
the app's bound. Two smaller tests pin down what that run found: two settings
of one panel saved at the same moment (an app race, fixed), and two edits in
one browser within 50 ms (viser's page drops one; a known failure).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

from app.server import App

from ._browser import ARGS, CHROMIUM, VIEWPORT, control, wait_for
from ._load import BOUND_MS, TYPE_JS, run_load

LOAD_SECONDS = 45.0
TEST_BOUND_MS = 5 * BOUND_MS
"""The test's scrub bound, looser than the app's figure (``benchmarks/app.py --load`` judges
that): the run shares 2 cores with three software-WebGL browsers and a generation, and a host
slower than usual does not show in the CPU accounting (measured p95 52-65 ms here; CI's host
runs the suite about 2.4x slower). It catches a stalled server, not a slow one."""
QUICK_EDITS_JS = f"""
(start) => {{
  const type = {TYPE_JS.strip()};
  type(start, '3');
  type(document.querySelector('[data-r2-stop]'), '9');
  [...document.querySelectorAll('button')]
    .find((b) => b.textContent.includes('Mark range bad')).click();
}}
"""


# (panel, widget browser 1 edits and its value, widget browser 2 edits and its value, the save, what task.json must hold)
RACES = {
    "generate": (
        "generate",
        ("seed", 4242),
        ("resolution", (96, 224)),
        "save",
        lambda t: (t.generate.seed, t.render.width),
        (4242, 96),
    ),
    "placement": (
        "placement",
        ("goal_bias", 0.85),
        ("x", (-0.1, 0.2)),
        "save_sliders",
        lambda t: (t.plan.placements["box0"].goal_bias, t.plan.placements["box0"].x.max),
        (0.85, 0.2),
    ),
}


@pytest.mark.parametrize("case", list(RACES))
def test_two_settings_saved_at_once_both_stay(running_app: App, case: str) -> None:
    """Two browsers change two settings of one panel at once: task.json keeps both.

    Each change saves all the panel's settings from their widgets, in a viser pool
    thread. Here browser 1's save starts while the app is busy (the test holds the
    task lock), browser 2's change lands meanwhile and its save gets the lock first
    (the lock is re-entrant, so the test runs it itself); browser 1's save, running
    last, must not put back the value it would have read before browser 2's change.
    """
    name, (first_widget, first_value), (second_widget, second_value), save, read, want = RACES[case]
    panel: Any = running_app.panels[name]
    state = running_app.state
    assert state is not None
    with state.lock:
        with state.programmatic():  # the widget has browser 1's value, its callback not run yet
            getattr(panel, first_widget).value = first_value
        first = threading.Thread(target=getattr(panel, save))
        first.start()
        time.sleep(0.3)
        assert first.is_alive(), "browser 1's save did not wait for the lock"
        with state.programmatic():
            getattr(panel, second_widget).value = second_value
        getattr(panel, save)()  # browser 2's
    first.join(10)
    assert read(state.ws.load()) == pytest.approx(want)


def test_a_bad_range_ending_before_it_starts_is_a_one_line_error(
    running_app: App, capfd: pytest.CaptureFixture[str]
) -> None:
    """Found by the quick-edits test below: Stop at or before Start printed a traceback."""
    track: Any = running_app.panels["track"]
    state = running_app.state
    assert state is not None
    before = list(state.task.track.bad)
    track.bad_start.value, track.bad_stop.value = 7, 3
    track.bad_button.value = True  # a click
    assert "invalid edit" in track.message.content and "stop (3)" in track.message.content
    assert state.task.track.bad == before
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not at /usr/bin/chromium")
def test_three_clients_scrub_and_edit_while_generating(tmp_path: Path) -> None:
    pytest.importorskip("playwright.async_api", reason="playwright is not installed")
    result = run_load(tmp_path, seconds=LOAD_SECONDS)
    print(result.summary())
    failures = result.failures(bound_ms=TEST_BOUND_MS)
    assert not failures, "\n".join([*failures, result.summary()])


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not at /usr/bin/chromium")
@pytest.mark.xfail(
    strict=True,
    reason="viser 1.1's page sends GUI updates through one throttled sender for all widgets "
    "(GuiComponentContextProvider, 50 ms) that keeps only the latest message of each window: an "
    "edit followed within 50 ms by another widget's never reaches the server. The load test "
    "waits for each input to arrive; people typing fast or a busy page can lose one.",
)
def test_two_quick_edits_in_one_browser_both_reach_the_server(running_app: App) -> None:
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    track: Any = running_app.panels["track"]
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)  # type: ignore[arg-type]
            page.goto(running_app.url)
            page.get_by_text("Open: fixture").wait_for(timeout=60_000)
            page.get_by_role("tab", name="Track").click()
            start, stop = control(page, "Start"), control(page, "Stop (excl.)")
            stop.evaluate("el => el.setAttribute('data-r2-stop', '')")
            start.evaluate(QUICK_EDITS_JS)  # Start, Stop, then Mark, a few ms apart
            wait_for(
                lambda: int(track.bad_start.value) == 3, timeout=20, what="Start on the server"
            )
            assert stop.input_value() == "9"  # the page shows it...
            time.sleep(1.0)
            assert int(track.bad_stop.value) == 9  # ...the server never hears of it
        finally:
            browser.close()
