"""``run_plan`` and ``r2r2r plan`` end to end.

The inputs come from TEST FIXTURES, not from the reconstruct and track stages:
``simple_task.make_task`` (closed-form geometry and motion) for the fast tests
and ``gt_inputs.write_plan_inputs`` (a synthetic example's exact ground truth)
for the slow ones.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import R2R2RError
from pipeline.geometry import compose, invert, rotation_angle_deg
from pipeline.plan import get_robot, robot_mjspec, run_plan
from pipeline.plan.episode import APPROACH, CLOSE, OPEN, RETREAT, TRANSPORT
from pipeline.plan.grasps import pregrasp_width
from pipeline.task import Workspace, stage_status
from pipeline.task.sections.plan import GraspChoice

from .simple_task import make_task

KEYS = {
    "seed",
    "robot",
    "joint_names",
    "qpos",
    "gripper",
    "T_world_eef",
    "part_ids",
    "T_world_part",
    "phase",
    "placement_json",
    "fps",
}


def _plan(root: Path, kind: str, episodes: int, robot: str | None = None) -> Workspace:
    ws = make_task(root, kind)
    task = ws.load()
    task.plan.episodes = episodes
    if robot is not None:
        task.plan.robot.name = robot
    ws.save(task)
    run_plan(ws)
    return ws


def _episodes(ws: Workspace) -> list[dict[str, np.ndarray]]:
    out = []
    for f in sorted(ws.plans_dir.glob("episode_*.npz")):
        with np.load(f, allow_pickle=False) as z:
            out.append({k: z[k] for k in z.files})
    return out


@pytest.fixture(scope="module")
def pick(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    return _plan(tmp_path_factory.mktemp("pick") / "task", "pick", 6)


def _table_contacts(robot_name: str, ep: dict[str, np.ndarray]) -> int:
    """Steps at which robot geometry penetrates the table, checked on a fresh MuJoCo model."""
    robot = get_robot(robot_name)
    spec = robot_mjspec(robot, T_world_base=ep["T_world_base"], visual=False)
    spec.worldbody.add_geom(
        name="t", type=mujoco.mjtGeom.mjGEOM_BOX, size=[3, 3, 0.05], pos=[0, 0, -0.05]
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    table = model.geom("t").id
    bad = 0
    for q in ep["qpos"]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        hit = any(table in (c.geom1, c.geom2) and c.dist < -1e-3 for c in data.contact[: data.ncon])
        bad += bool(hit)
    return bad


def test_files_follow_the_format(pick: Workspace) -> None:
    manifest = json.loads((pick.plans_dir / "manifest.json").read_text())
    rejected = json.loads((pick.plans_dir / "rejected.json").read_text())
    eps = _episodes(pick)
    assert manifest["stage"] == "plan" and manifest["robot"] == "panda"
    assert len(manifest["valid"]) == len(eps) and len(eps) + len(rejected) == 6
    assert len(eps) >= 5
    for i, ep in zip(manifest["valid"], eps, strict=True):
        assert set(ep) >= KEYS
        T, J = ep["qpos"].shape
        assert list(ep["joint_names"]) == list(get_robot("panda").joint_names) and J == 9
        assert ep["gripper"].shape == (T,) and ep["gripper"].dtype == np.float32
        assert ep["gripper"].min() >= 0.0 and ep["gripper"].max() <= 1.0
        assert ep["T_world_eef"].shape == (T, 1, 7)
        assert ep["T_world_part"].shape == (T, 2, 7) and list(ep["part_ids"]) == ["block", "other"]
        assert set(np.unique(ep["phase"])) == {0, 1, 2, 3, 4}
        assert np.all(np.diff(ep["phase"].astype(int)) >= 0)
        placement = json.loads(str(ep["placement_json"]))
        assert {o["name"] for o in placement["objects"]} == {"block", "other"}
        assert float(ep["fps"]) == 30.0
        assert (pick.plans_dir / f"episode_{i:06d}.npz").is_file()
    assert stage_status(pick, "plan") == "fresh"


def test_valid_episodes_respect_limits_and_the_table(pick: Workspace) -> None:
    robot = get_robot("panda")
    lo, hi = np.array(robot.joint_limits).T
    for ep in _episodes(pick):
        assert np.all(ep["qpos"] >= lo - 1e-6) and np.all(ep["qpos"] <= hi + 1e-6)
        assert _table_contacts("panda", ep) == 0


def test_the_hand_follows_the_part_during_transport(pick: Workspace) -> None:
    errs_mm, errs_deg = [], []
    for ep in _episodes(pick):
        grasp = json.loads(str(ep["grasps_json"]))[0]
        T_part_tcp = np.asarray(grasp["T_part_tcp"])
        held = (ep["phase"] == TRANSPORT) | (ep["phase"] == CLOSE)
        want = compose(ep["T_world_part"][held, 0], T_part_tcp[None])
        got = ep["T_world_eef"][held, 0]
        errs_mm.extend(1000 * np.linalg.norm(got[:, 4:] - want[:, 4:], axis=1))
        errs_deg.extend(rotation_angle_deg(got[:, :4], want[:, :4]))
        # The obstacle never moves; the block ends where it is released.
        np.testing.assert_allclose(
            ep["T_world_part"][:, 1], ep["T_world_part"][:1, 1].repeat(len(ep["qpos"]), 0)
        )
    assert np.median(errs_mm) <= 2.0 and max(errs_mm) <= 5.0
    assert np.median(errs_deg) <= 1.0 and max(errs_deg) <= 3.0


def test_the_jaws_open_for_the_grasp_before_it_and_after_the_release(pick: Workspace) -> None:
    """Approach and retreat with the jaws at the grasp width plus the clearance, as checked."""
    arm = get_robot("panda").arms[0]
    cols = get_robot("panda").joint_index(arm.gripper_joints)
    for ep in _episodes(pick):
        width = json.loads(str(ep["grasps_json"]))[0]["width_m"]
        opening = arm.gripper_qpos(pregrasp_width(width, arm.width_open))
        assert np.all(opening < np.asarray(arm.gripper_open))  # not the full stroke
        fingers = ep["qpos"][:, cols]
        for phase in (APPROACH, RETREAT):
            np.testing.assert_allclose(
                fingers[ep["phase"] == phase],
                opening[None].repeat(int(np.sum(ep["phase"] == phase)), 0),
                atol=1e-9,
            )
        np.testing.assert_allclose(
            fingers[ep["phase"] == TRANSPORT],
            arm.gripper_qpos(width)[None].repeat(int(np.sum(ep["phase"] == TRANSPORT)), 0),
            atol=1e-9,
        )
        assert np.all(fingers[ep["phase"] == OPEN] <= opening + 1e-9)


def test_grasp_candidates_are_kept_and_a_pinned_grasp_wins(pick: Workspace, tmp_path: Path) -> None:
    task = pick.load()
    sampled = [g for g in task.plan.grasps if not g.pinned]
    assert 1 <= len(sampled) <= task.plan.grasp_candidates
    # Kept best first: the first valid episode holds the first candidate (or its jaw-swapped twin).
    first = np.asarray(json.loads(str(_episodes(pick)[0]["grasps_json"]))[0]["T_part_tcp"])
    np.testing.assert_allclose(first[4:], sampled[0].T_part_grasp.xyz, atol=1e-9)
    ws = Workspace(tmp_path / "copy")
    shutil.copytree(pick.root, ws.root)
    task = ws.load()
    chosen = sampled[min(2, len(sampled) - 1)]  # even places follow the ranking: near-best
    task.plan.grasps = [GraspChoice(**{**chosen.model_dump(), "pinned": True})]
    task.plan.episodes = 2
    ws.save(task)
    result = run_plan(ws)
    assert result.valid
    for ep in _episodes(ws):
        used = np.asarray(json.loads(str(ep["grasps_json"]))[0]["T_part_tcp"])
        pinned = np.concatenate([chosen.T_part_grasp.wxyz, chosen.T_part_grasp.xyz])
        assert np.allclose(used[4:], pinned[4:], atol=1e-9)
    assert [g.pinned for g in ws.load().plan.grasps] == [True]


def test_runs_are_deterministic_and_rerun_is_fresh(pick: Workspace, tmp_path: Path) -> None:
    ws = Workspace(tmp_path / "again")
    shutil.copytree(pick.root, ws.root)
    shutil.rmtree(ws.plans_dir)
    run_plan(ws)
    a, b = _episodes(pick), _episodes(ws)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x["qpos"], y["qpos"])
        np.testing.assert_array_equal(x["T_world_part"], y["T_world_part"])
    assert stage_status(ws, "plan") == "fresh"


def test_replay_without_interpolation(tmp_path: Path) -> None:
    ws = make_task(tmp_path / "t", "pick")
    task = ws.load()
    task.plan.episodes = 2
    task.plan.interpolate = False
    ws.save(task)
    run_plan(ws)
    with np.load(ws.track_dir / "track.npz") as z:
        demo = z["T_world_part"][:, 0]
    for ep in _episodes(ws):
        moving = ep["T_world_part"][ep["phase"] == TRANSPORT, 0]
        first = ep["T_world_part"][ep["phase"] == CLOSE, 0][0]
        # Replay: the whole motion relative to its start is the demo's (end displacement unchanged).
        rel_demo = compose(invert(demo[10]), demo[50])
        rel_plan = compose(invert(first), moving[-1])
        np.testing.assert_allclose(rel_plan[4:], rel_demo[4:], atol=1e-6)


def test_articulated_part_moves_along_its_joint(tmp_path: Path) -> None:
    ws = _plan(tmp_path / "t", "slide", 3)
    eps = _episodes(ws)
    assert len(eps) >= 2
    for ep in eps:
        cab, dr = ep["T_world_part"][:, 0], ep["T_world_part"][:, 1]
        rel = compose(invert(cab), dr)
        axis_motion = rel[:, 4:] - rel[0, 4:]
        np.testing.assert_allclose(
            axis_motion[:, 1:], 0.0, atol=1e-9
        )  # only along the joint axis (x)
        assert axis_motion[-1, 0] == pytest.approx(0.10, abs=1e-6)
        np.testing.assert_allclose(rotation_angle_deg(rel[:, :4], rel[:1, :4]), 0.0, atol=1e-6)


def test_bimanual_task_on_aloha(tmp_path: Path) -> None:
    ws = _plan(tmp_path / "t", "lift2", 3, robot="aloha")
    eps = _episodes(ws)
    assert len(eps) >= 2
    for ep in eps:
        assert ep["T_world_eef"].shape[1] == 2
        grasps = json.loads(str(ep["grasps_json"]))
        assert sorted(g["arm"] for g in grasps) == ["left", "right"]
        held = ep["phase"] == TRANSPORT
        for g in grasps:
            e = ["left", "right"].index(g["arm"])
            want = compose(ep["T_world_part"][held, 0], np.asarray(g["T_part_tcp"])[None])
            assert (
                np.max(np.linalg.norm(ep["T_world_eef"][held, e, 4:] - want[:, 4:], axis=1)) < 0.005
            )
        assert _table_contacts("aloha", ep) == 0


def test_one_arm_cannot_do_a_bimanual_task(tmp_path: Path) -> None:
    ws = make_task(tmp_path / "t", "lift2")
    with pytest.raises(R2R2RError, match="two-arm robot"):
        run_plan(ws)


def test_a_failed_run_leaves_the_previous_plans(pick: Workspace, tmp_path: Path) -> None:
    ws = Workspace(tmp_path / "broken")
    shutil.copytree(pick.root, ws.root)
    before = sorted(p.name for p in ws.plans_dir.iterdir())
    (ws.track_dir / "events.json").write_text('{"hands": []}')
    with pytest.raises(R2R2RError, match="no grasp"):
        run_plan(ws)
    assert sorted(p.name for p in ws.plans_dir.iterdir()) == before
    assert not list(ws.root.glob(".plans.tmp-*"))


def test_plan_needs_its_upstream_stages(tmp_path: Path) -> None:
    from pipeline.task import Task

    ws = Workspace.create(tmp_path / "empty", Task(name="empty"))
    with pytest.raises(R2R2RError, match="needs 'reconstruct' first"):
        run_plan(ws)


def test_cli_prints_valid_counts_and_reasons(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ws = make_task(tmp_path / "t", "pick")
    assert main(["plan", str(ws.root), "--episodes", "2", "--robot", "panda"]) == 0
    out = capsys.readouterr().out
    assert "episodes valid for panda" in out
    assert ws.load().plan.episodes == 2
    assert main(["plan", str(ws.root), "--robot", "ur5"]) == 2
    assert "unknown robot 'ur5'" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("example", "robot"),
    [("pick_toy", "panda"), ("mug_coffee_maker", "panda"), ("lift_box_bimanual", "aloha")],
)
def test_synthetic_examples_plan(example: str, robot: str, tmp_path: Path) -> None:
    from pipeline.synthetic import build_example

    from .gt_inputs import write_plan_inputs

    src = build_example(example, size="small")
    ws = Workspace(tmp_path / example)
    shutil.copytree(
        src.root, ws.root, ignore=shutil.ignore_patterns("inputs", "assets", "track", "plans")
    )
    write_plan_inputs(ws)
    task = ws.load()
    task.plan.episodes = 4
    task.plan.robot.name = robot
    ws.save(task)
    result = run_plan(ws)
    assert len(result.valid) >= 3, result.rejected
    for ep in _episodes(ws):
        assert _table_contacts(robot, ep) == 0


def test_cancel_stops_and_keeps_the_previous_plans(pick: Workspace, tmp_path: Path) -> None:
    import threading

    ws = Workspace(tmp_path / "cancel")
    shutil.copytree(pick.root, ws.root)
    before = (ws.plans_dir / "manifest.json").read_text()
    stop = threading.Event()
    stop.set()
    with pytest.raises(R2R2RError, match="cancelled"):
        run_plan(ws, cancel=stop)
    assert (ws.plans_dir / "manifest.json").read_text() == before
    assert not list(ws.root.glob(".plans.tmp-*"))


def test_so101_plans_where_its_reach_allows(tmp_path: Path) -> None:
    """The 5-DoF SO-101 reaches a low pick (a 3 cm lift) from above; its wrist cannot lift higher."""
    ws = make_task(tmp_path / "t", "pick", lift=0.03)
    task = ws.load()
    task.plan.episodes = 4
    task.plan.robot.name = "so101"
    ws.save(task)
    result = run_plan(ws)
    assert len(result.valid) >= 2, result.rejected
    for ep in _episodes(ws):
        assert _table_contacts("so101", ep) == 0
