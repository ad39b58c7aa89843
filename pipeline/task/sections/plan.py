"""``task.json`` section read by ``r2r2r plan``: robot, placements, grasps."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ._base import NonNegative, Pose, Positive, Range, StrictModel


class Placement(StrictModel):
    """Where one object may start, in the table frame (metres, degrees).

    ``x``/``y``/``yaw_deg`` are offsets from the demo's start pose. ``goal_bias``
    in [0, 1] pushes sampled starts along the goal-to-start direction (the
    paper's heuristic); 0 samples uniformly. ``yaw_noise_deg`` adds a small
    Gaussian yaw jitter (standard deviation) on top of the sampled yaw.
    """

    x: Range = Range(min=-0.05, max=0.05)
    y: Range = Range(min=-0.05, max=0.05)
    yaw_deg: Range = Range(min=-15.0, max=15.0)
    goal_bias: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    yaw_noise_deg: NonNegative = 0.0


class GraspChoice(StrictModel):
    """A grasp: ``T_part_grasp`` (docs/frames.md "grasp"); pinned grasps are never replaced.

    ``r2r2r plan`` keeps its best sampled candidates here with ``pinned: false``
    (best first, ``score_m`` = distance to the demo's fingertips); a person pins
    one (or edits it) to make it win.
    """

    part: str
    hand: Literal["left", "right"] = "right"
    T_part_grasp: Pose
    width_m: Positive = 0.04
    pinned: bool = True
    score_m: NonNegative = 0.0


class ArmSettings(StrictModel):
    """One arm of a custom MJCF robot (see ``pipeline.plan.robots.ArmSpec``)."""

    name: str = "arm"
    joints: list[str]
    eef_frame: str
    eef_frame_type: Literal["site", "body"] = "site"
    T_frame_tcp: Pose = Pose()
    gripper_joints: list[str] = Field(default_factory=list)
    gripper_open: list[float] = Field(default_factory=list)
    gripper_closed: list[float] = Field(default_factory=list)
    width_open_m: Positive = 0.08
    width_closed_m: NonNegative = 0.0
    jaw_offset: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0


class RobotSettings(StrictModel):
    """Which robot and where its base sits on the table (``T_world_base``).

    ``name`` is a built-in (``panda``, ``aloha``, ``so101``) unless ``mjcf`` is
    given: then any MJCF robot is used, described by ``arms`` (and optionally
    ``home``/``home_key``, ``T_center_base``, ``max_joint_velocity``, ``approach_tilt``).
    ``T_world_base`` pins the base; otherwise it is placed at ``T_center_base``
    from the workspace centre, on the side the person stood.
    """

    name: str = "panda"
    mjcf: str | None = None
    T_world_base: Pose | None = None
    arms: list[ArmSettings] = Field(default_factory=list)
    home: list[float] | None = None
    home_key: str | None = None
    T_center_base: Pose = Pose(xyz=(-0.5, 0.0, 0.0))
    max_joint_velocity: Positive = 2.0
    approach_tilt: NonNegative = 0.0


class PlanSettings(StrictModel):
    """How one demo becomes many.

    ``end_relative_to`` maps a grasped part's name to the object its end pose
    is kept relative to ("" = the table); parts not listed use the object
    nearest to where the demo put them down, if within 3 cm.
    """

    robot: RobotSettings = RobotSettings()
    episodes: Annotated[int, Field(ge=1, le=1_000_000)] = 100
    placements: dict[str, Placement] = Field(default_factory=dict)
    min_clearance_m: Annotated[float, Field(ge=0.0)] = 0.02
    interpolate: bool = True
    end_relative_to: dict[str, str] = Field(default_factory=dict)
    grasps: list[GraspChoice] = Field(default_factory=list)
    grasp_candidates: Annotated[int, Field(ge=1, le=256)] = 16
    control_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 30.0
    seed: int = 0
