"""``task.json`` section read by ``r2r2r generate``: cameras, randomisation, presets."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ._base import NonNegative, Pose, Range, StrictModel


class CameraSettings(StrictModel):
    """One rendered camera. ``T_world_cam`` uses the OpenCV convention (x right, y down, z forward).

    ``T_world_cam`` None on the first camera means "where the demo camera was".
    """

    name: str
    T_world_cam: Pose | None = None
    fovy_deg: Annotated[float, Field(gt=1.0, lt=170.0)] = 55.0
    wrist: bool = False


class Randomisation(StrictModel):
    """Per-episode domain randomisation; each switch turns one off (for ablations)."""

    lights: bool = True
    light_count: Range = Range(min=1, max=3)
    light_intensity: Range = Range(min=0.4, max=1.0)
    camera: bool = True
    camera_translation_m: NonNegative = 0.02
    camera_rotation_deg: NonNegative = 5.0
    placement: bool = True
    robot_joints: bool = True
    robot_joint_noise_rad: NonNegative = 0.02
    table_texture: bool = True
    background_texture: bool = True


class RenderSettings(StrictModel):
    """How frames are rendered."""

    cameras: list[CameraSettings] = Field(
        default_factory=lambda: [CameraSettings(name="demo"), CameraSettings(name="side")]
    )
    width: Annotated[int, Field(ge=32, le=2048)] = 224
    height: Annotated[int, Field(ge=32, le=2048)] = 224
    quality: Literal["default", "high"] = "default"
    depth: bool = False
    segmentation: bool = False
    randomisation: Randomisation = Randomisation()
