"""Driving the app in Debian's Chromium with Playwright: the launch flags and the viser widget locators.

Shared by the browser flow test, the load test and the app benchmark. The
locator helpers only build Playwright locators, so they serve the sync and the
async API alike; the ones that act (``choose``, ``set_slider``...) are sync.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 1000, "height": 680}
SHOTS = Path(__file__).resolve().parents[2] / "docs" / "screenshots"
"""Where :func:`shoot` saves screenshots (the README shows them)."""


def sync_playwright_or_skip() -> Any:
    """Playwright's sync API; skips the calling test module when Chromium or Playwright is missing."""
    import pytest

    if not CHROMIUM.exists():
        pytest.skip(
            "Chromium is not installed at /usr/bin/chromium (apt install chromium)",
            allow_module_level=True,
        )
    return pytest.importorskip("playwright.sync_api", reason="playwright is not installed")


def wait_for(predicate: Callable[[], Any], timeout: float = 30.0, what: str = "condition") -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def row(page: Any, label: str) -> Any:
    """The visible viser row whose label is ``label`` (label and input sit side by side)."""
    lab = (
        page.locator("label")
        .filter(has_text=re.compile(rf"^{re.escape(label)}$"))
        .filter(visible=True)
        .first
    )
    return lab.locator("xpath=../../..")


def control(page: Any, label: str) -> Any:
    """The row's input (text, number, dropdown); sliders: see :func:`slider_thumb`."""
    return row(page, label).locator("input:not([type=hidden])").first


def slider_thumb(page: Any, label: str) -> Any:
    return row(page, label).locator("[role=slider]")


def choose(page: Any, label: str, option: str) -> None:
    """Pick ``option`` in a viser dropdown (a Mantine combobox)."""
    control(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()


def set_slider(page: Any, label: str, value: float) -> None:
    # Not the arrow keys: the 3D view also listens to them and would move the camera.
    box = control(page, label)  # the number box next to the slider
    box.fill(str(value))
    box.press("Enter")


def set_number(page: Any, label: str, value: float) -> None:
    box = control(page, label)
    box.fill(str(value))
    box.press("Tab")


def task_json(root: Path) -> dict[str, Any]:
    return json.loads((root / "task.json").read_text())


def dismiss_toasts(page: Any) -> None:
    """Close notifications (the "software WebGL" warning would cover the screenshots)."""
    close = page.locator(".mantine-Notification-closeButton")
    for i in reversed(range(close.count())):
        with contextlib.suppress(Exception):
            close.nth(i).click(timeout=2_000)


def shoot(page: Any, name: str) -> None:
    """Save the page as ``docs/screenshots/<name>.png``, notifications closed."""
    dismiss_toasts(page)
    time.sleep(0.6)  # let the toasts fade out
    SHOTS.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    # A 256-colour palette keeps the committed PNGs small (~50 KB) and readable.
    image = Image.open(io.BytesIO(page.screenshot())).convert("RGB")
    image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
        SHOTS / f"{name}.png", optimize=True
    )


def steady_camera(
    client: Any, position: tuple[float, float, float], look_at: tuple[float, float, float]
) -> None:
    """Put the browser's camera somewhere known (the server keeps what it sets; the browser follows)."""
    client.camera.look_at = look_at
    client.camera.position = position
    time.sleep(1.0)
