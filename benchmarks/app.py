"""Benchmark of the authoring app: scrubbing latency, server side.

Builds a 300-frame track with 3 parts (and a 640x480 demo video) in the
``docs/formats.md`` layout, starts the app on it with a headless Chromium
connected (so every message is really serialised and sent), then moves the
timeline slider the way a browser does: a ``GuiUpdateMessage`` handed to
viser's own handler on its event loop, which dispatches our callback to its
thread pool. Measured: from that message to the updated part poses flushed
to the socket (target <= 50 ms), and, for information, to the demo-video
frame with outlines being sent (done off the GUI threads).

With ``--load``: three browser clients (contexts of one headless Chromium)
scrub and edit one task at once for ``--seconds`` (60) while a generation
runs through the Generate button (``tests/app/_load.py``, also run by
``tests/app/test_load.py``): scrub latency per client (server side, against
the same 50 ms bound, and in the page: input to the frame's image shown),
edits made against edits found saved in task.json, exceptions in the
server log.

Run: .venv/bin/python benchmarks/app.py [--load [--seconds 60]]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

from viser import _messages

from app.server import App
from tests.app._browser import ARGS as CHROMIUM_ARGS
from tests.app._browser import CHROMIUM
from tests.app._fixture import build_task
from tests.app.conftest import app_config

FRAMES, PARTS, MOVES = 300, 3, 150
TARGET_MS = 50.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Benchmark of the authoring app.")
    parser.add_argument(
        "--load", action="store_true", help="three browsers scrubbing and editing at once"
    )
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the load run")
    args = parser.parse_args(argv)
    return load(args.seconds) if args.load else scrubbing()


def load(seconds: float) -> int:
    """Three browser clients on one task while a generation runs; prints the load figures."""
    from tests.app._load import run_load

    tmp = Path(tempfile.mkdtemp(prefix="r2r2r-bench-app-load-"))
    try:
        result = run_load(tmp, seconds=seconds)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(result.summary())
    return 0 if not result.failures() else 1


def scrubbing() -> int:
    """One browser connected; the slider moved through viser's own handler; prints the latencies."""
    tmp = Path(tempfile.mkdtemp(prefix="r2r2r-bench-app-"))
    try:
        t0 = time.perf_counter()
        ws = build_task(
            tmp / "bench", name="bench", frames=FRAMES, parts=PARTS, width=640, height=480
        )
        print(
            f"fixture: {FRAMES} frames, {PARTS} parts, 640x480 video in {time.perf_counter() - t0:.1f} s"
        )
        app = App(app_config(tmp), task=ws.root)
        browser = None
        try:
            browser = _connect_browser(app.url)
            panel: Any = app.panels["track"]
            assert panel.video is not None
            deadline = time.monotonic() + 120
            while len(panel.video._frames) < FRAMES and time.monotonic() < deadline:
                time.sleep(
                    0.2
                )  # let the background decode fill the cache, as it would while a user reads the page
            clients = app.server.get_clients()
            client_id: Any = next(iter(clients)) if clients else 0
            scene_done: dict[int, float] = {}
            image_done: dict[int, float] = {}
            show_frame, draw_image = panel.show_frame, panel._draw_image

            def timed_show(frame: int) -> None:
                show_frame(frame)
                scene_done[frame] = time.perf_counter()

            def timed_image(frame: int) -> None:
                draw_image(frame)
                image_done[frame] = time.perf_counter()

            panel.show_frame, panel._draw_image = timed_show, timed_image
            loop = app.server.get_event_loop()
            rng = np.random.default_rng(0)
            frames = rng.permutation(np.arange(1, FRAMES))[:MOVES]
            scene_ms, image_ms = [], []
            for f in frames:
                f = int(f)
                msg = _messages.GuiUpdateMessage(panel.slider._impl.uuid, {"value": f})
                start = time.perf_counter()
                asyncio.run_coroutine_threadsafe(
                    app.server.gui._handle_gui_updates(client_id, msg), loop
                ).result()
                while f not in image_done and time.perf_counter() - start < 5.0:
                    time.sleep(0.0005)
                if f in scene_done:
                    scene_ms.append(1000 * (scene_done[f] - start))
                if f in image_done:
                    image_ms.append(1000 * (image_done[f] - start))
                time.sleep(0.02)  # a user drags at ~50 Hz at most
        finally:
            if browser is not None:
                browser()
            app.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def stats(xs: list[float]) -> str:
        a = np.asarray(xs)
        return f"median {statistics.median(xs):.1f} ms, p95 {np.percentile(a, 95):.1f} ms, max {a.max():.1f} ms (n={len(xs)})"

    p95 = float(np.percentile(scene_ms, 95))
    print("== app: scrubbing, server side (2 shared CPU cores; timings are contended) ==")
    print(
        f"slider move -> part poses flushed:  {stats(scene_ms)}   target <= {TARGET_MS:.0f} ms (p95)  {'OK' if p95 <= TARGET_MS else 'MISSED'}"
    )
    print(
        f"slider move -> video frame + outlines sent: {stats(image_ms)}   (no target; drawn off the GUI threads)"
    )
    return 0 if p95 <= TARGET_MS else 1


def _connect_browser(url: str):
    """A headless Chromium on the app, so messages really go out; returns a closer (or None)."""
    if not CHROMIUM.exists():
        print(f"(no {CHROMIUM}: measuring without a connected browser)")
        return None
    from playwright.sync_api import sync_playwright

    ready = threading.Event()
    stop = threading.Event()

    def run() -> None:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
            )
            page = browser.new_page(viewport={"width": 1000, "height": 680})
            page.goto(url)
            page.get_by_text("Open: bench").wait_for(timeout=120_000)
            ready.set()
            stop.wait()
            browser.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    ready.wait(150)

    def close() -> None:
        stop.set()
        thread.join(30)

    return close


if __name__ == "__main__":
    sys.exit(main())
