"""The robot registry and descriptions: built-ins from menagerie, custom MJCF robots, the generate-stage API."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from pipeline.errors import R2R2RError
from pipeline.geometry import pose
from pipeline.plan import get_robot, kinematic_model, robot_from_settings, robot_mjspec, robot_names
from pipeline.task.sections.plan import ArmSettings, RobotSettings


@pytest.mark.parametrize(
    ("name", "arms", "joints"), [("panda", 1, 9), ("aloha", 2, 16), ("so101", 1, 6)]
)
def test_builtins_read_joints_and_limits_from_the_model(name: str, arms: int, joints: int) -> None:
    robot = get_robot(name)
    assert len(robot.arms) == arms and len(robot.joint_names) == joints
    model = kinematic_model(robot)
    for j, (lo, hi) in zip(robot.joint_names, robot.joint_limits, strict=True):
        jid = model.joint(j).id
        assert (lo, hi) == tuple(model.jnt_range[jid]) or not model.jnt_limited[jid]
    home = np.asarray(robot.home)
    lo, hi = np.array(robot.joint_limits).T
    assert np.all(home >= lo - 1e-9) and np.all(home <= hi + 1e-9)


def test_menagerie_names_and_aliases_resolve() -> None:
    from pipeline.plan.command import ROBOTS

    assert get_robot("franka_emika_panda") == get_robot("panda")
    assert robot_names() == ["aloha", "panda", "so101"] == list(ROBOTS)


def test_unknown_robot_names_the_known_ones() -> None:
    with pytest.raises(R2R2RError, match=r"unknown robot 'ur5'.*aloha, panda, so101"):
        get_robot("ur5")


def test_tcp_site_follows_the_grasp_convention() -> None:
    """At home the Panda points down: its TCP z (approach) is world -z, between the finger pads."""
    robot = get_robot("panda")
    model = kinematic_model(robot)
    data = mujoco.MjData(model)
    data.qpos[:] = robot.home
    mujoco.mj_kinematics(model, data)
    site = model.site(robot.arms[0].tcp_site).id
    R = data.site_xmat[site].reshape(3, 3)
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-3)
    pads = [
        data.geom_xpos[g]
        for g in range(model.ngeom)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    ]
    centre = np.mean(pads, axis=0)
    assert np.linalg.norm(centre - data.site_xpos[site]) < 0.006


def test_generate_stage_api_places_the_base_and_keeps_visuals() -> None:
    robot = get_robot("aloha")
    T = pose(xyz=(0.3, -0.2, 0.0))
    model = robot_mjspec(robot, T_world_base=T, visual=True).compile()
    assert model.ngeom > kinematic_model(robot).ngeom  # the visual geoms are there
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for arm in robot.arms:
        assert model.site(arm.tcp_site).id >= 0
    np.testing.assert_allclose(
        data.xpos[model.body("left/base_link").id], [0.3 - 0.469, -0.2 - 0.019, 0.02], atol=1e-9
    )
    assert [model.joint(j).name for j in range(model.njnt)] == list(robot.joint_names)


def test_any_mjcf_robot_from_task_settings(tmp_path: Path) -> None:
    panda = get_robot("panda")
    settings = RobotSettings(
        name="my_arm",
        mjcf=str(panda.mjcf),
        arms=[
            ArmSettings(
                name="arm",
                joints=[f"joint{i}" for i in range(1, 8)],
                eef_frame="hand",
                eef_frame_type="body",
                T_frame_tcp={"xyz": (0, 0, 0.1034)},  # type: ignore[arg-type]
                gripper_joints=["finger_joint1", "finger_joint2"],
                gripper_open=[0.04, 0.04],
                gripper_closed=[0.0, 0.0],
            )
        ],
    )
    robot = robot_from_settings(settings, tmp_path)
    assert robot.name == "my_arm" and robot.joint_names == panda.joint_names
    assert robot.tcp_mounts == panda.tcp_mounts
    np.testing.assert_allclose(robot.arms[0].gripper_qpos(0.04), [0.02, 0.02])


def test_custom_robot_errors_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(R2R2RError, match="not found"):
        robot_from_settings(RobotSettings(mjcf="nope.xml"), tmp_path)
    panda = get_robot("panda")
    with pytest.raises(R2R2RError, match="arms is empty"):
        robot_from_settings(RobotSettings(mjcf=str(panda.mjcf)), tmp_path)
    bad = ArmSettings(joints=["joint1", "elbow"], eef_frame="hand", eef_frame_type="body")
    with pytest.raises(R2R2RError, match="lacks: elbow"):
        robot_from_settings(RobotSettings(mjcf=str(panda.mjcf), arms=[bad]), tmp_path)
