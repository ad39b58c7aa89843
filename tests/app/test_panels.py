"""Panel callbacks driven from Python (no browser): what a user edit does to the scene and to task.json.

Assigning a widget's value outside ``state.programmatic()`` is exactly what
viser does for a browser edit (callbacks run with the new value), so these
tests exercise the real callbacks on a real server.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
import pytest
import viser

from app.artifacts import load_track
from app.jobs import JobStatus
from app.server import App, is_loopback
from pipeline.task import Workspace
from pipeline.task.sections import Placement


def _task_json(app: App) -> dict[str, Any]:
    assert app.state is not None
    return json.loads(app.state.ws.task_path.read_text())


def _drag(
    gizmo: viser.TransformControlsHandle, position: np.ndarray, wxyz: np.ndarray | None = None
) -> None:
    """What viser does when a user drags a gizmo and lets go."""
    gizmo.position = position
    if wxyz is not None:
        gizmo.wxyz = wxyz
    for phase in ("start", "update", "end"):
        for cb in list(gizmo._impl_aux.update_cb):
            cb(viser.TransformControlsEvent(client=None, client_id=None, target=gizmo, phase=phase))  # type: ignore[arg-type]


def _wait(predicate, timeout: float = 120.0) -> None:
    """Poll ``predicate`` until it holds; the background jobs here (planning four placements,
    loading a robot) took 21-25 s on a slow 2-core machine, so the bound is generous."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError("timed out")


def test_binding_and_share_link(running_app: App) -> None:
    assert running_app.server.get_host() == "127.0.0.1"
    assert running_app.server.request_share_url() is None
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")


def test_scrubbing_moves_parts_without_saving(running_app: App) -> None:
    track_panel: Any = running_app.panels["track"]
    assert running_app.state is not None
    before = running_app.state.ws.task_path.stat().st_mtime_ns
    data = load_track(running_app.state.ws)
    assert data is not None
    track_panel.slider.value = 17
    for p, handle in enumerate(track_panel.frame_handles):
        np.testing.assert_allclose(handle.position, data.T_world_part[17, p, 4:], atol=1e-9)
    assert running_app.state.ws.task_path.stat().st_mtime_ns == before
    track_panel.jump_to_next_bad()
    assert int(track_panel.slider.value) == 40 // 3  # the fixture's low-confidence run of part 0


def test_fixing_a_frame_and_marking_bad(running_app: App) -> None:
    track_panel: Any = running_app.panels["track"]
    track_panel.slider.value = 5
    track_panel.part_dropdown.value = "box1"
    track_panel.fix_button.value = True  # click
    gizmo = track_panel.gizmo
    assert gizmo is not None
    target = np.array(gizmo.position) + np.array([0.0, 0.03, 0.0])
    _drag(gizmo, target)
    fixes = _task_json(running_app)["track"]["fixes"]
    assert [(f["part"], f["frame"]) for f in fixes] == [("box1", 5)]
    np.testing.assert_allclose(fixes[0]["T_world_part"]["xyz"], target, atol=1e-9)
    np.testing.assert_allclose(track_panel.frame_handles[1].position, target, atol=1e-9)
    track_panel.bad_start.value = 10
    track_panel.bad_stop.value = 14
    track_panel.bad_button.value = True
    assert _task_json(running_app)["track"]["bad"] == [
        {"part": "box1", "frames": {"start": 10, "stop": 14}}
    ]
    track_panel.threshold.value = 0.3
    assert _task_json(running_app)["track"]["min_confidence"] == 0.3


def test_placement_sliders_and_gizmo(running_app: App) -> None:
    panel: Any = running_app.panels["placement"]
    panel.object.value = "box0"
    panel.x.value = (-0.1, 0.02)
    saved = _task_json(running_app)["plan"]["placements"]["box0"]
    assert (saved["x"]["min"], saved["x"]["max"]) == (-0.1, 0.02)
    panel.drag.value = True
    gizmo = panel.gizmo
    assert gizmo is not None
    _drag(gizmo, np.array(gizmo.position) + np.array([0.05, -0.02, 0.0]))
    saved = _task_json(running_app)["plan"]["placements"]["box0"]
    np.testing.assert_allclose([saved["x"]["min"], saved["x"]["max"]], [-0.05, 0.07], atol=1e-9)
    np.testing.assert_allclose([saved["y"]["min"], saved["y"]["max"]], [-0.07, 0.03], atol=1e-9)
    assert panel.x.value == pytest.approx((-0.05, 0.07))  # the sliders follow the gizmo
    panel.drag.value = False


def test_outside_edit_refreshes_widgets(running_app: App) -> None:
    assert running_app.state is not None
    other = Workspace.open(running_app.state.ws.root)
    task = other.load()
    task.track.min_confidence = 0.85
    task.generate.episodes = 9
    other.save(task)
    track_panel: Any = running_app.panels["track"]
    generate_panel: Any = running_app.panels["generate"]
    _wait(lambda: track_panel.threshold.value == 0.85 and generate_panel.episodes.value == 9)
    assert running_app.state.task.generate.episodes == 9


def test_parts_picking_and_edits(running_app: App) -> None:
    panel: Any = running_app.panels["parts"]
    groups = panel.points.group
    first0 = int(np.flatnonzero(groups == 0)[0])
    first2 = int(np.flatnonzero(groups == 2)[0])
    panel.pick_point(first0)
    panel.pick_point(first2, add=True)
    assert panel.selected == [0, 2]
    panel.new_name.value = "both"
    panel.merge_button.value = True
    panel.pick_point(int(np.flatnonzero(groups == -1)[0]))  # table points are no group
    assert panel.selected == [0, 2]
    panel.pick_point(int(np.flatnonzero(groups == 1)[0]))
    panel.table_button.value = True
    edits = _task_json(running_app)["reconstruct"]["part_edits"]
    assert edits == [
        {"op": "merge", "groups": ["g0", "g2"], "points": [], "name": "both", "role": None},
        {"op": "assign", "groups": ["g1"], "points": [], "name": "both", "role": "table"},
    ]
    panel.undo_button.value = True
    assert len(_task_json(running_app)["reconstruct"]["part_edits"]) == 1
    panel.point_a = np.array([0.0, 0.0, 0.0])
    panel.point_b = np.array([0.1, 0.0, 0.0])
    panel.distance.value = 0.2
    panel.set_scale.value = True
    scale = _task_json(running_app)["reconstruct"]["scale"]
    assert scale["kind"] == "two_points" and scale["distance_m"] == 0.2
    np.testing.assert_allclose(scale["point_b"], [0.1, 0.0, 0.0])
    panel.cut.value = 0.3
    assert _task_json(running_app)["reconstruct"]["cut_scale"] == 0.3


def test_a_failing_stage_shows_its_error_and_the_app_lives(running_app: App) -> None:
    panel: Any = running_app.panels["track"]
    controls = panel.controls

    def broken(progress: Any, cancel: Any) -> None:
        raise ValueError("synthetic failure")

    original = controls.runner
    controls.runner = lambda: (broken, "")
    try:
        controls.run_button.value = True
        _wait(lambda: controls.job.status.state == "failed")
        _wait(lambda: "synthetic failure" in controls.log.content)
        assert "failed" in controls.log.content
    finally:
        controls.runner = original
    panel.slider.value = 3  # still responsive
    assert not controls.run_button.disabled


def test_split_by_motion_switches_the_track_stage_function(running_app: App) -> None:
    from pipeline.track import run_track
    from pipeline.track.motion_split import split_by_motion

    panel: Any = running_app.panels["track"]
    assert panel._function().fn is run_track
    panel.split.value = True
    try:
        assert panel._function().fn is split_by_motion
    finally:
        panel.split.value = False


def test_generate_settings_and_rate(running_app: App) -> None:
    panel: Any = running_app.panels["generate"]
    panel.episodes.value = 2
    panel.switches["lights"].value = False
    saved = _task_json(running_app)
    assert saved["generate"]["episodes"] == 2 and saved["plan"]["episodes"] == 2
    assert saved["render"]["randomisation"]["lights"] is False
    listener = panel.controls.job.listener
    listener(
        JobStatus(
            state="running", done=3, total=6, elapsed_s=30.0, fraction=0.5, message="rendering"
        )
    )
    assert "6.0 demos/min" in panel.rate.content and "ETA 0.5 min" in panel.rate.content


def test_grasp_pin_and_delete(running_app: App) -> None:
    from app.panels.grasps import Candidate

    panel: Any = running_app.panels["grasps"]
    panel.part.value = "box2"
    T = np.array([1.0, 0, 0, 0, 0.0, 0.0, 0.02])
    panel.sampled["box2"] = [Candidate(T, 0.04, 0.01, False, "right")]
    panel.refresh()
    panel.pin_button.value = True
    grasps = _task_json(running_app)["plan"]["grasps"]
    assert len(grasps) == 1 and grasps[0]["part"] == "box2" and grasps[0]["pinned"] is True
    panel.edit_toggle.value = True
    assert panel.gizmo is not None
    _drag(panel.gizmo, np.array(panel.gizmo.position) + np.array([0.0, 0.0, 0.01]))
    moved = _task_json(running_app)["plan"]["grasps"][0]["T_part_grasp"]["xyz"]
    np.testing.assert_allclose(moved, [0.0, 0.0, 0.03], atol=1e-9)
    panel.edit_toggle.value = False
    panel.delete_button.value = True
    assert _task_json(running_app)["plan"]["grasps"] == []


def test_cameras_are_edited_in_task_json(running_app: App) -> None:
    panel: Any = running_app.panels["robot"]
    panel.add_camera.value = True
    cams = _task_json(running_app)["render"]["cameras"]
    assert [c["name"] for c in cams] == ["demo", "side", "camera1"]
    panel.fovy.value = 40.0
    assert _task_json(running_app)["render"]["cameras"][2]["fovy_deg"] == 40.0
    panel.camera.value = "demo"
    panel.edit_camera.value = True
    assert panel.cam_gizmo is not None
    target = np.array(panel.cam_gizmo.position) + np.array([0.0, 0.0, 0.05])
    _drag(panel.cam_gizmo, target)
    np.testing.assert_allclose(
        _task_json(running_app)["render"]["cameras"][0]["T_world_cam"]["xyz"], target, atol=1e-9
    )
    panel.edit_camera.value = False
    panel.camera.value = "camera1"
    panel.remove_camera.value = True
    assert len(_task_json(running_app)["render"]["cameras"]) == 2


def test_sampled_placements_are_the_planners(running_app: App) -> None:
    from app._plan import plan_problem, sample_placements

    panel: Any = running_app.panels["placement"]
    assert running_app.state is not None
    panel.count.value = 4
    panel.sample_button.value = True
    _wait(lambda: panel._sampler.status.state in ("done", "failed"))
    assert panel._sampler.status.state == "done", panel._sampler.status.message
    expected = sample_placements(running_app.state.ws, running_app.state.task, 4)
    assert set(expected) == {"box0", "box1", "box2"} and expected["box0"].shape == (4, 7)
    ghosts = running_app.server.scene.get_handle_by_name("/placement/ghosts/box0")
    assert ghosts is not None
    np.testing.assert_allclose(ghosts.batched_positions, expected["box0"][:, 4:], atol=1e-5)  # type: ignore[attr-defined]
    # Within the x range (the one saved, else the planner's default) of the planner's start.
    problem = plan_problem(running_app.state.ws, running_app.state.task)
    start = next(o for o in problem.objects if o.name == "box0").T_world_start[4:]
    rng = running_app.state.task.plan.placements.get("box0") or Placement()
    dx = expected["box0"][:, 4] - start[0]
    assert np.all((dx >= rng.x.min - 1e-9) & (dx <= rng.x.max + 1e-9))


def test_restart_reopens_the_last_task(running_app: App, app_dirs: Any) -> None:
    from .conftest import app_config

    assert running_app.state is not None
    again = App(app_config(app_dirs))
    try:
        assert again.state is not None and again.state.ws.root == running_app.state.ws.root
        track_panel: Any = again.panels["track"]
        assert track_panel.threshold.value == running_app.state.task.track.min_confidence
    finally:
        again.close()


def test_a_custom_mjcf_is_drawn_even_before_its_arms_are_described(
    running_app: App, app_dirs: Any
) -> None:
    from app.panels.robot import CUSTOM

    mjcf = app_dirs / "arm.xml"
    mjcf.write_text(
        """<mujoco><worldbody><body name="link"><joint name="j1" type="hinge" axis="0 0 1"/>
        <geom type="capsule" size="0.02 0.1" pos="0 0 0.1"/></body></worldbody></mujoco>"""
    )
    panel: Any = running_app.panels["robot"]
    panel.robot.value = CUSTOM
    panel.mjcf.value = str(mjcf)
    _wait(
        lambda: (
            panel._loading.status.state in ("done", "failed")
            and "arm.xml" in panel.robot_info.content
        )
    )
    saved = _task_json(running_app)["plan"]["robot"]
    assert saved["mjcf"] == str(mjcf)
    assert "1 joints (drawn from the MJCF)" in panel.robot_info.content
    assert "arms" in panel.robot_info.content  # the planner's complaint is shown
    assert panel.robot_view is not None and panel.robot_joint_names == ("j1",)
    panel.robot.value = "panda"
    _wait(lambda: "panda: 1 arm(s)" in panel.robot_info.content)


def test_every_tab_has_a_how_to_from_static_that_opens_and_closes(running_app: App) -> None:
    from app.help import HELP_DIR, help_text

    buttons = {"tasks": running_app.picker.help} | {
        n: p.help for n, p in running_app.panels.items()
    }
    assert {p.stem for p in HELP_DIR.glob("*.md")} == set(buttons)  # no tab without, no orphan
    gui = running_app.server.gui
    for name, button in buttons.items():
        assert button.label == "How to"
        before = set(gui._modal_handle_from_uuid)
        for cb in list(button._impl.update_cb):  # a click with no client: the modal opens for all
            cb(viser.GuiEvent(client=None, client_id=None, target=button))  # type: ignore[arg-type]
        (uuid,) = set(gui._modal_handle_from_uuid) - before
        modal = gui._modal_handle_from_uuid[uuid]
        children = list(modal._children.values())
        texts = [c.content for c in children if isinstance(c, viser.GuiMarkdownHandle)]
        assert texts == [help_text(name)], name
        assert len(texts[0].split()) > 40, name  # prose, not a stub
        (close,) = [c for c in children if isinstance(c, viser.GuiButtonHandle)]
        for cb in list(close._impl.update_cb):
            cb(viser.GuiEvent(client=None, client_id=None, target=close))  # type: ignore[arg-type]
        assert modal.closed and uuid not in gui._modal_handle_from_uuid
