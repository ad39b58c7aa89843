"""The app in a real Chromium on a real small example: the stages' own outputs, not a fixture.

``planned_toy`` (``tests/conftest.py``) is the small ``pick_toy`` example after the real
reconstruct, track and plan stages. The test opens it through the picker and walks it:
the parts the scan became, a scrub of the demo track, sampled placements and grasps, the
robot playing planned episode 0 with its cameras rendered, 2 episodes generated from the
Generate panel, a LeRobot dataset that validates, and an export to a folder. The edits
(a fixed frame, two tabs, a pinned grasp, a rejected episode) are covered on the fixture
task by ``test_browser.py``.
"""

from __future__ import annotations

import json
import re
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ._browser import (
    ARGS,
    CHROMIUM,
    VIEWPORT,
    choose,
    control,
    set_number,
    set_slider,
    shoot,
    steady_camera,
    sync_playwright_or_skip,
    wait_for,
)
from .conftest import free_port

pytestmark = [pytest.mark.browser, pytest.mark.slow]

sync_api = sync_playwright_or_skip()

FLOW_BOUND_S = 180.0
"""The issue's bound on a browser flow on 2 cores."""


@pytest.fixture(scope="module")
def example_app(
    planned_toy: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[Any, Path, Path]]:
    from app.server import App, AppConfig

    tmp = tmp_path_factory.mktemp("browser_example")
    root = tmp / "examples" / "pick_toy"
    shutil.copytree(planned_toy, root)
    app = App(
        AppConfig(
            port=free_port(),
            tasks_dir=tmp / "tasks",
            state_dir=tmp / "state",
            example_roots=(tmp / "examples",),
            poll_s=0.2,
        )
    )
    yield app, root, tmp
    app.close()


def test_a_reconstructed_example_from_parts_to_an_exported_dataset(
    example_app: tuple[Any, Path, Path],
) -> None:
    from pipeline.export.validate import validate_dataset

    app, root, tmp = example_app
    parts_json = json.loads((root / "assets" / "parts.json").read_text())
    n_parts = len(parts_json["parts"])
    started = time.monotonic()
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(app.url)
            page.get_by_text("No task open.").wait_for(timeout=60_000)
            choose(page, "Task", "example: pick_toy")
            page.get_by_role("button", name="Open").click()
            page.get_by_text("Open: pick_toy").wait_for(timeout=60_000)
            assert app.state is not None and app.state.ws.root == root

            # Parts: the reconstruction's points and parts, and its stage fresh.
            page.get_by_role("tab", name="Parts").click()
            page.get_by_text(re.compile(r"reconstruct\W+fresh")).wait_for(timeout=30_000)
            page.get_by_role("button", name="Show scan in 3D").click()
            page.get_by_text(
                re.compile(rf"\d+ points · {n_parts} part\(s\) · \d+ groups")
            ).wait_for(timeout=30_000)

            # Track: scrub to the middle frame; the part in the 3D view is where the track says.
            page.get_by_role("tab", name="Track").click()
            page.get_by_text(re.compile(r"track\W+fresh")).wait_for(timeout=30_000)
            page.get_by_role("button", name="Show track in 3D").click()
            track: Any = app.panels["track"]
            data = wait_for(lambda: track.data, what="the track loaded")
            frames = data.T_world_part.shape[0]
            page.get_by_text(re.compile(rf"{frames} frames at [0-9.]+ fps")).wait_for(
                timeout=30_000
            )
            mid = frames // 2
            set_slider(page, "Frame", mid)
            wait_for(lambda: int(track.slider.value) == mid, what="the slider at the middle frame")
            wait_for(
                lambda: np.allclose(
                    track.frame_handles[0].position, data.T_world_part[mid, 0, 4:], atol=1e-6
                ),
                what="part 0 at the middle frame",
            )

            # Placement and grasps, sampled by the planner's own functions on the real meshes.
            page.get_by_role("tab", name="Placement").click()
            page.get_by_role("button", name="Show placement in 3D").click()
            page.get_by_role("button", name="Sample placements").click()
            page.get_by_text(re.compile("sampled placement")).wait_for(timeout=60_000)
            page.get_by_role("tab", name="Grasps").click()
            page.get_by_role("button", name="Show grasps in 3D").click()
            page.get_by_role("button", name="Sample antipodal grasps").click()
            found = page.get_by_text(re.compile(r"(\d+) grasp\(s\) sampled"))
            found.wait_for(timeout=90_000)
            sampled = re.search(r"(\d+) grasp\(s\) sampled", found.inner_text())
            assert sampled is not None and int(sampled.group(1)) > 0

            # Robot: the Panda plays planned episode 0; its cameras are rendered.
            page.get_by_role("tab", name="Robot").click()
            page.get_by_text(re.compile(r"plan\W+fresh")).wait_for(timeout=30_000)
            page.get_by_role("button", name="Show robot in 3D").click()
            page.get_by_text(re.compile(r"panda: 1 arm\(s\)")).wait_for(timeout=90_000)
            steps = page.get_by_text(re.compile(r"(\d+) steps at \d+ Hz"))
            steps.wait_for(timeout=30_000)
            match = re.search(r"(\d+) steps at", steps.inner_text())
            assert match is not None
            last = int(match.group(1)) - 1
            set_slider(page, "Step", last)
            robot: Any = app.panels["robot"]
            wait_for(lambda: int(robot.step.value) == last, what="the last step")
            page.get_by_role("button", name="Render cameras").click()
            page.get_by_text(re.compile(r"rendered \d+ camera\(s\)")).wait_for(timeout=90_000)
            client = next(iter(app.server.get_clients().values()))
            c = np.asarray(data.T_world_part[0, 0, 4:], float)
            eye = c + np.array([0.9, -1.1, 0.8])
            steady_camera(client, (eye[0], eye[1], eye[2]), (c[0], c[1], c[2]))
            shoot(page, "example_robot")

            # Generate 2 episodes from the panel, then export them to a folder.
            page.get_by_role("tab", name="Generate").click()
            set_number(page, "Episodes", 2)
            set_number(page, "Workers", 1)
            wait_for(
                lambda: json.loads((root / "task.json").read_text())["generate"]["episodes"] == 2,
                what="the settings saved",
            )
            page.get_by_role("button", name="Generate").click()
            page.get_by_text(re.compile(r"2 episode\(s\) in the dataset")).wait_for(timeout=150_000)
            report = validate_dataset(root / "dataset")
            assert report.ok and len(report.episodes) == 2, report.table()
            out = tmp / "exported"
            control(page, "Folder").fill(str(out))
            control(page, "Folder").press("Tab")
            page.get_by_role("button", name="Export LeRobot dataset").click()
            page.get_by_text(re.compile("exported to")).wait_for(timeout=60_000)
            info = json.loads((out / "meta" / "info.json").read_text())
            assert info["total_episodes"] == 2
        finally:
            browser.close()
    elapsed = time.monotonic() - started
    print(f"browser flow on the reconstructed small pick_toy: {elapsed:.0f} s")
    assert elapsed < FLOW_BOUND_S, f"the flow took {elapsed:.0f} s (bound {FLOW_BOUND_S:.0f} s)"
