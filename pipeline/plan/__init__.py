"""The plan stage: one demonstration becomes many robot episodes.

Placement sampling (:mod:`.placement`), trajectory interpolation
(:mod:`.interpolate`), antipodal grasps (:mod:`.grasps`), robot descriptions
(:mod:`.robots`), mink differential IK (:mod:`.ik`), the episode phases and
checks (:mod:`.episode`), the per-task problem (:mod:`.problem`) and the stage
(:func:`run_plan`).

Names are imported on first use, so ``r2r2r --help`` does not load mink.

For the generate stage (stable API)::

    from pipeline.plan import RobotSpec, get_robot, robot_from_settings, robot_mjspec

    robot = robot_from_settings(task.plan.robot, ws.root)  # built-in or custom MJCF
    spec = robot_mjspec(robot, T_world_base=npz["T_world_base"], visual=True)
    # npz["qpos"] columns follow npz["joint_names"] == robot.joint_names;
    # npz["T_world_eef"][:, i] is the pose of site robot.arms[i].tcp_site.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ._inputs import load_demo
    from .episode import ArmGoal, EpisodePlan, Rejection, plan_episode
    from .grasps import (
        Grasp,
        GripperGeometry,
        antipodal_pairs,
        gripper_geometry,
        pregrasp_width,
        sample_grasps,
        tcp_pose,
    )
    from .ik import ArmTracker, IkScene, convex_pieces
    from .interpolate import (
        interpolate_trajectory,
        joint_trajectory,
        joint_values,
        path_progress,
        replay_trajectory,
        resample_trajectory,
    )
    from .placement import (
        ObjectPlacement,
        PlacedObject,
        ScenePlacement,
        place,
        sample_offset,
        sample_scene,
    )
    from .problem import Outcome, PlanProblem
    from .robots import (
        ArmSpec,
        RobotSpec,
        get_robot,
        kinematic_model,
        robot_from_settings,
        robot_mjspec,
        robot_names,
    )
    from .stage import PlanResult, run_plan

_WHERE = {
    "ArmGoal": "episode",
    "ArmSpec": "robots",
    "ArmTracker": "ik",
    "EpisodePlan": "episode",
    "Grasp": "grasps",
    "GripperGeometry": "grasps",
    "IkScene": "ik",
    "ObjectPlacement": "placement",
    "Outcome": "problem",
    "PlacedObject": "placement",
    "PlanProblem": "problem",
    "PlanResult": "stage",
    "Rejection": "episode",
    "RobotSpec": "robots",
    "ScenePlacement": "placement",
    "antipodal_pairs": "grasps",
    "convex_pieces": "ik",
    "get_robot": "robots",
    "gripper_geometry": "grasps",
    "interpolate_trajectory": "interpolate",
    "joint_trajectory": "interpolate",
    "joint_values": "interpolate",
    "kinematic_model": "robots",
    "load_demo": "_inputs",
    "path_progress": "interpolate",
    "place": "placement",
    "plan_episode": "episode",
    "pregrasp_width": "grasps",
    "replay_trajectory": "interpolate",
    "resample_trajectory": "interpolate",
    "robot_from_settings": "robots",
    "robot_mjspec": "robots",
    "robot_names": "robots",
    "run_plan": "stage",
    "sample_grasps": "grasps",
    "sample_offset": "placement",
    "sample_scene": "placement",
    "tcp_pose": "grasps",
}

__all__ = [
    "ArmGoal",
    "ArmSpec",
    "ArmTracker",
    "EpisodePlan",
    "Grasp",
    "GripperGeometry",
    "IkScene",
    "ObjectPlacement",
    "Outcome",
    "PlacedObject",
    "PlanProblem",
    "PlanResult",
    "Rejection",
    "RobotSpec",
    "ScenePlacement",
    "antipodal_pairs",
    "convex_pieces",
    "get_robot",
    "gripper_geometry",
    "interpolate_trajectory",
    "joint_trajectory",
    "joint_values",
    "kinematic_model",
    "load_demo",
    "path_progress",
    "place",
    "plan_episode",
    "pregrasp_width",
    "replay_trajectory",
    "resample_trajectory",
    "robot_from_settings",
    "robot_mjspec",
    "robot_names",
    "run_plan",
    "sample_grasps",
    "sample_offset",
    "sample_scene",
    "tcp_pose",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'pipeline.plan' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
