"""The sections of ``task.json``, one module per stage that reads them."""

from ._base import FrameRange, Pose, Range, StrictModel
from .generate import GenerateSettings
from .plan import GraspChoice, Placement, PlanSettings, RobotSettings
from .reconstruct import PartEdit, ReconstructSettings, ScaleHint
from .render import CameraSettings, Randomisation, RenderSettings
from .track import BadRange, PoseFix, TrackSettings

__all__ = [
    "BadRange",
    "CameraSettings",
    "FrameRange",
    "GenerateSettings",
    "GraspChoice",
    "PartEdit",
    "Placement",
    "PlanSettings",
    "Pose",
    "PoseFix",
    "Randomisation",
    "Range",
    "ReconstructSettings",
    "RenderSettings",
    "RobotSettings",
    "ScaleHint",
    "StrictModel",
    "TrackSettings",
]
