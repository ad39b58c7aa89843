"""Rendering for ``r2r2r generate``: the MuJoCo scene, LOD meshes, randomisation, presets."""

from ..geometry import look_at
from ._preset import PRESETS, Preset
from ._robot import RobotVisual, robot_visual
from ._textures import BACKGROUND_TEXTURES, TABLE_TEXTURES, ProceduralTexture
from .config import camera_poses, demo_camera, orbit, scene_config, work_centre
from .lod import allocate_budget, decimate, lod_mesh, robot_lod
from .randomise import (
    CameraJitter,
    EpisodeRandomisation,
    LightSample,
    apply_randomisation,
    episode_seed,
    noise_weights,
    sample_randomisation,
)
from .renderer import EpisodeRenderer, RenderCancelled, RendererConfig
from .scene import (
    CameraSpec,
    PartVisual,
    Scene,
    SceneConfig,
    build_scene,
    build_spec,
    mujoco_to_opencv,
    opencv_to_mujoco,
)
from .trajectory import Trajectory, load_plan, plan_files

__all__ = [
    "BACKGROUND_TEXTURES",
    "PRESETS",
    "TABLE_TEXTURES",
    "CameraJitter",
    "CameraSpec",
    "EpisodeRandomisation",
    "EpisodeRenderer",
    "LightSample",
    "PartVisual",
    "Preset",
    "ProceduralTexture",
    "RenderCancelled",
    "RendererConfig",
    "RobotVisual",
    "Scene",
    "SceneConfig",
    "Trajectory",
    "allocate_budget",
    "apply_randomisation",
    "build_scene",
    "build_spec",
    "camera_poses",
    "decimate",
    "demo_camera",
    "episode_seed",
    "load_plan",
    "lod_mesh",
    "look_at",
    "mujoco_to_opencv",
    "noise_weights",
    "opencv_to_mujoco",
    "orbit",
    "plan_files",
    "robot_lod",
    "robot_visual",
    "sample_randomisation",
    "scene_config",
    "work_centre",
]
