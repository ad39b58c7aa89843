"""``task.json`` section read by ``r2r2r plan``: robot, placements, grasps."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ._base import Pose, Positive, Range, StrictModel


class Placement(StrictModel):
    """Where one object may start, in the table frame (metres, degrees).

    ``x``/``y``/``yaw_deg`` are offsets from the demo's start pose. ``goal_bias``
    in [0, 1] pushes sampled starts along the goal-to-start direction (the
    paper's heuristic); 0 samples uniformly.
    """

    x: Range = Range(min=-0.05, max=0.05)
    y: Range = Range(min=-0.05, max=0.05)
    yaw_deg: Range = Range(min=-15.0, max=15.0)
    goal_bias: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5


class GraspChoice(StrictModel):
    """A grasp the user picked or edited: ``T_part_grasp``; pinned grasps are never replaced."""

    part: str
    hand: Literal["left", "right"] = "right"
    T_part_grasp: Pose
    width_m: Positive = 0.04
    pinned: bool = True


class RobotSettings(StrictModel):
    """Which robot and where its base sits on the table (``T_world_base``)."""

    name: str = "panda"
    mjcf: str | None = None
    T_world_base: Pose | None = None


class PlanSettings(StrictModel):
    """How one demo becomes many."""

    robot: RobotSettings = RobotSettings()
    placements: dict[str, Placement] = Field(default_factory=dict)
    min_clearance_m: Annotated[float, Field(ge=0.0)] = 0.02
    interpolate: bool = True
    grasps: list[GraspChoice] = Field(default_factory=list)
    grasp_candidates: Annotated[int, Field(ge=1, le=256)] = 16
    control_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 30.0
    seed: int = 0
