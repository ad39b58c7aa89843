"""The app in a real (headless) Chromium: open, parts, scrub, fix a frame, placement, grasp, preview, generate, export.

Driven with Playwright against Debian's ``/usr/bin/chromium``. The flow runs
on a task whose stage outputs follow ``docs/formats.md`` (``_fixture.py``),
and, when ``pipeline.synthetic`` is there, first opens a real small example
through the picker. Every step asserts on what the page shows *and* on what
lands in ``task.json`` / on disk. Screenshots go to ``docs/screenshots/``.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import viser.transforms as vtf

from app.catalog import example_dirs
from app.jobs import pipeline_function

from ._browser import (
    ARGS,
    CHROMIUM,
    VIEWPORT,
    choose,
    control,
    set_number,
    set_slider,
    shoot,
    slider_thumb,
    steady_camera,
    sync_playwright_or_skip,
    task_json,
    wait_for,
)
from ._fixture import build_task
from .conftest import free_port

pytestmark = [pytest.mark.browser, pytest.mark.slow]

sync_api = sync_playwright_or_skip()


def screen_of(client: Any, p_world: np.ndarray) -> tuple[float, float]:
    """Where a world point appears in the browser's canvas (viser cameras are OpenCV-like)."""
    cam = client.camera
    R = vtf.SO3(np.asarray(cam.wxyz)).as_matrix()
    pc = R.T @ (np.asarray(p_world, np.float64) - np.asarray(cam.position))
    fy = (cam.image_height / 2) / np.tan(cam.fov / 2)
    return float(cam.image_width / 2 + fy * pc[0] / pc[2]), float(
        cam.image_height / 2 + fy * pc[1] / pc[2]
    )


def drawn_near(page: Any, x: float, y: float, radius: int = 10) -> tuple[float, float] | None:
    """The bluest pixel (the gizmo's z arrow) within ``radius`` px of (x, y), once it is drawn."""
    import cv2

    x0, y0 = max(0, int(x) - radius), max(0, int(y) - radius)
    png = page.screenshot(
        clip={"x": x0, "y": y0, "width": 2 * radius + 1, "height": 2 * radius + 1}
    )
    decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None
    bgr = decoded.astype(np.int32)
    blueness = bgr[..., 0] - np.maximum(bgr[..., 1], bgr[..., 2])
    iy, ix = np.unravel_index(int(np.argmax(blueness)), blueness.shape)
    return (float(x0 + ix), float(y0 + iy)) if blueness[iy, ix] > 80 else None


def photo_zip(tmp: Path) -> Path:
    """A scan as a phone would share it: three JPEGs in a folder, plus a stray text file."""
    import zipfile

    import cv2

    path = tmp / "scan.zip"
    with zipfile.ZipFile(path, "w") as zf:
        for i in range(3):
            ok, jpg = cv2.imencode(".jpg", np.full((32, 32, 3), 60 * i, np.uint8))
            assert ok
            zf.writestr(f"DCIM/img_{i}.jpg", jpg.tobytes())
        zf.writestr("DCIM/readme.txt", "not a photo")
    return path


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, Path, Path]]:
    from app.server import App, AppConfig

    tmp = tmp_path_factory.mktemp("browser")
    ws = build_task(tmp / "examples" / "fixture", frames=40, plans=3, plan_steps=10)
    if pipeline_function("synthetic", "build_example").fn is not None:
        from pipeline.synthetic import build_example

        build_example("pick_toy", size="small")
    app = App(
        AppConfig(
            port=free_port(),
            tasks_dir=tmp / "tasks",
            state_dir=tmp / "state",
            example_roots=(*example_dirs(), tmp / "examples"),
            poll_s=0.2,
        )
    )
    yield app, ws.root, tmp
    app.close()


def test_the_authoring_flow(setup: tuple[Any, Path, Path]) -> None:
    app, root, tmp = setup
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT, accept_downloads=True)
            page.goto(app.url)
            page.get_by_text("No task open.").wait_for(timeout=60_000)

            # Open: a real synthetic example when it exists, then the fixture.
            if pipeline_function("synthetic", "build_example").fn is not None:
                choose(page, "Task", "example: pick_toy-small")
                page.get_by_role("button", name="Open").click()
                page.get_by_text("Open: pick_toy").wait_for(timeout=60_000)
                page.get_by_role("tab", name="Parts").click()
                if pipeline_function("reconstruct", "run_reconstruct").fn is None:
                    page.get_by_text("No reconstruction yet").wait_for(timeout=20_000)
                page.get_by_text(re.compile(r"reconstruct\W+missing")).wait_for(timeout=20_000)
                page.get_by_role("tab", name="Tasks").click()
            # New task from uploads: a zip of photos and a video, sniffed and unpacked inside the task.
            page.get_by_text("New task from captures").click()
            control(page, "Name").fill("uploaded")
            control(page, "Name").press("Tab")
            uploads = page.locator("input[type=file]")
            uploads.nth(0).set_input_files(str(photo_zip(tmp)))
            page.get_by_text(re.compile(r"scan: 3 photos")).wait_for(timeout=30_000)
            uploads.nth(1).set_input_files(str(root / "inputs" / "demo.mp4"))
            page.get_by_text(re.compile(r"demo: [0-9.]+ MB video")).wait_for(timeout=30_000)
            page.get_by_role("button", name="Create task").click()
            page.get_by_text("Open: uploaded").wait_for(timeout=60_000)
            made = tmp / "tasks" / "uploaded"
            assert sorted(p.name for p in (made / "inputs" / "scan").iterdir()) == [
                "img_0.jpg",
                "img_1.jpg",
                "img_2.jpg",
            ]
            assert (made / "inputs" / "demo.mp4").read_bytes() == (
                root / "inputs" / "demo.mp4"
            ).read_bytes()

            choose(page, "Task", "example: fixture")
            page.get_by_role("button", name="Open").click()
            page.get_by_text("Open: fixture").wait_for(timeout=60_000)
            assert app.state is not None and app.state.ws.root == root

            # Parts: click a point of box0 in the 3D view; its group is selected.
            page.get_by_role("tab", name="Parts").click()
            page.get_by_role("button", name="Show scan in 3D").click()
            client = wait_for(
                lambda: next(iter(app.server.get_clients().values()), None), what="a client"
            )
            parts: Any = app.panels["parts"]
            target = parts.points.xyz[parts.points.group == 0].mean(axis=0) + np.array(
                [0.0, 0.0, 0.04]
            )
            page.get_by_text("Click a point to pick its group").wait_for()
            page.mouse.click(*screen_of(client, target))
            page.get_by_text(re.compile(r"selected group\(s\) g0 ")).wait_for(timeout=20_000)
            shoot(page, "parts")

            # Track: its "How to" opens in a modal and closes; scrub, jump to the bad segment.
            page.get_by_role("tab", name="Track").click()
            page.locator("button:visible", has_text="How to").click()
            dialog = page.get_by_role("dialog")
            dialog.get_by_text("How to: Track").wait_for(timeout=20_000)
            dialog.get_by_text("Mark bad frames").wait_for()
            dialog.get_by_role("button", name="Close", exact=True).click()
            dialog.wait_for(state="detached", timeout=20_000)
            page.get_by_role("button", name="Show track in 3D").click()
            thumb = slider_thumb(page, "Frame")
            set_slider(page, "Frame", 5)
            track: Any = app.panels["track"]
            wait_for(lambda: int(track.slider.value) == 5, what="the slider at frame 5")
            data = track.data
            wait_for(
                lambda: np.allclose(track.frame_handles[0].position, data.T_world_part[5, 0, 4:]),
                what="part 0 at frame 5",
            )
            page.get_by_role("button", name="Next bad segment").click()
            wait_for(
                lambda: thumb.get_attribute("aria-valuenow") == str(40 // 3), what="the bad segment"
            )
            shoot(page, "track")

            # Fix a frame: drag the gizmo's x arrow with the mouse.
            page.get_by_role("button", name="Drag part at this frame").click()
            gizmo = wait_for(lambda: track.gizmo, what="the gizmo")
            start = np.asarray(gizmo.position).copy()

            axis = vtf.SO3(np.asarray(gizmo.wxyz)).as_matrix()[
                :, 2
            ]  # the gizmo's z arrow (blue, up)
            steady_camera(client, (0.55, -0.75, 0.55), (0.0, 0.0, 0.05))

            def moved() -> bool:
                fixes = task_json(root)["track"]["fixes"]
                return (
                    bool(fixes)
                    and float((np.asarray(fixes[0]["T_world_part"]["xyz"]) - start) @ axis) > 0.005
                )

            for along in (0.8, 0.65, 0.9):  # grab the arrow somewhere along its length
                x0, y0 = screen_of(client, start + track.gizmo_scale * along * axis)
                x1, y1 = screen_of(client, start + track.gizmo_scale * (along + 0.3) * axis)
                d = np.array([x1 - x0, y1 - y0]) / max(float(np.hypot(x1 - x0, y1 - y0)), 1e-6)
                # Software WebGL draws slowly: wait until the arrow is on screen, and press on it.
                x0, y0 = wait_for(
                    lambda x0=x0, y0=y0: drawn_near(page, x0, y0),
                    timeout=20.0,
                    what="the gizmo drawn",
                )
                page.mouse.move(x0, y0)
                page.mouse.down()
                for k in range(1, 11):
                    page.mouse.move(x0 + 5 * k * d[0], y0 + 5 * k * d[1])
                    time.sleep(0.05)
                page.mouse.up()
                try:
                    wait_for(moved, timeout=5.0, what="a saved fix")
                    break
                except AssertionError:
                    continue
            assert moved(), "dragging the gizmo saved no fix"
            fixes = task_json(root)["track"]["fixes"]
            assert [(f["part"], f["frame"]) for f in fixes] == [("box0", 40 // 3)]
            page.get_by_text(re.compile(r"1 fix\(es\) for box0")).wait_for(timeout=20_000)

            # Reload: the session is restored from the server and task.json.
            page.reload()
            page.get_by_text("Open: fixture").wait_for(timeout=60_000)
            page.get_by_role("tab", name="Track").click()
            page.get_by_text(re.compile(r"1 fix\(es\) for box0")).wait_for(timeout=20_000)

            # Two tabs and an outside writer: edits show up in the other tab.
            other = browser.new_page(viewport=VIEWPORT)
            other.goto(app.url)
            other.get_by_text("Open: fixture").wait_for(timeout=60_000)
            page.get_by_role("tab", name="Tasks").click()
            control(page, "Instruction").fill("put box0 on the left")
            control(page, "Instruction").press("Tab")
            wait_for(
                lambda: task_json(root)["instruction"] == "put box0 on the left",
                what="the instruction saved",
            )
            wait_for(
                lambda: control(other, "Instruction").input_value() == "put box0 on the left",
                what="tab 2 updated",
            )
            on_disk = task_json(root)
            on_disk["instruction"] = "edited outside"
            (root / "task.json").write_text(json.dumps(on_disk))
            wait_for(
                lambda: control(other, "Instruction").input_value() == "edited outside",
                what="the outside edit",
            )
            other.close()

            # Placement: change the range with the keyboard, then drag the range gizmo.
            page.get_by_role("tab", name="Placement").click()
            page.get_by_role("button", name="Show placement in 3D").click()
            set_slider(page, "Goal bias", 0.55)
            wait_for(
                lambda: "box0" in task_json(root)["plan"]["placements"], what="a saved placement"
            )
            assert task_json(root)["plan"]["placements"]["box0"]["goal_bias"] == pytest.approx(0.55)
            if pipeline_function("plan", "sample_scene").fn is not None:
                page.get_by_role("button", name="Sample placements").click()
                page.get_by_text(re.compile("sampled placement")).wait_for(timeout=30_000)
            shoot(page, "placement")

            # Grasps: sample with the planner's antipodal sampler, pin the best.
            page.get_by_role("tab", name="Grasps").click()
            page.get_by_role("button", name="Show grasps in 3D").click()
            if pipeline_function("plan.grasps", "sample_grasps").fn is not None:
                page.get_by_role("button", name="Sample antipodal grasps").click()
                page.get_by_text(re.compile(r"grasp\(s\) sampled")).wait_for(timeout=60_000)
                page.get_by_role("button", name="Pin").click()
                grasps = wait_for(lambda: task_json(root)["plan"]["grasps"], what="a pinned grasp")
                assert grasps[0]["pinned"] is True and grasps[0]["part"] == "box0"
                shoot(page, "grasps")

            # Robot and preview: the Panda from its MJCF, one planned episode, rendered cameras, a rejection.
            page.get_by_role("tab", name="Robot").click()
            page.get_by_role("button", name="Show robot in 3D").click()
            page.get_by_text(re.compile(r"panda: 1 arm\(s\)")).wait_for(timeout=90_000)
            page.get_by_text(re.compile(r"10 steps at 10 Hz")).wait_for(timeout=20_000)
            set_slider(page, "Step", 9)
            robot: Any = app.panels["robot"]
            wait_for(lambda: int(robot.step.value) == 9, what="the last step")
            if pipeline_function("render", "EpisodeRenderer").fn is not None:
                page.get_by_role("button", name="Render cameras").click()
                page.get_by_text(re.compile(r"rendered 2 camera\(s\)")).wait_for(timeout=90_000)
            shoot(page, "robot")
            choose(page, "Episode", "episode 2 (rejected)")
            page.get_by_text(re.compile("Rejected by planning: IK failed")).wait_for(timeout=20_000)

            # Generate 2 episodes and export them.
            page.get_by_role("tab", name="Generate").click()
            if pipeline_function("generate", "run_generate").fn is not None:
                set_number(page, "Episodes", 2)
                set_number(page, "Workers", 1)
                wait_for(
                    lambda: task_json(root)["generate"]["workers"] == 1, what="the settings saved"
                )
                page.get_by_role("button", name="Generate").click()
                page.get_by_text(re.compile(r"2 episode\(s\) in the dataset")).wait_for(
                    timeout=150_000
                )
                assert (root / "dataset" / "meta" / "info.json").is_file()
                page.get_by_text("sample 1").wait_for(timeout=20_000)
                out = tmp / "exported"
                control(page, "Folder").fill(str(out))
                control(page, "Folder").press("Tab")
                page.get_by_role("button", name="Export LeRobot dataset").click()
                page.get_by_text(re.compile("exported to")).wait_for(timeout=60_000)
                assert (out / "meta" / "info.json").is_file()
                with page.expect_download(timeout=60_000) as download:
                    page.get_by_role("button", name="Download as zip").click()
                assert download.value.suggested_filename == "fixture-lerobot.zip"
                shoot(page, "generate")
        finally:
            browser.close()
