"""Per-episode domain randomisation: seeded, recorded, each part switchable.

What varies (the paper's "moderate" default): lights (count, positions on a sphere above
the work area, colour tint, intensity), exterior camera extrinsics (uniform up to 2 cm
and 5 degrees), the robot's initial joint configuration (noise that fades out over the
approach phase so the grasp itself is untouched), and the table and background looks
(drawn from the small built-in sets in ``_textures``). Object placement is the planner's
and is recorded here only.

Everything is drawn from one episode seed, :func:`episode_seed` (task seed, episode
index), with an independent stream per aspect, so turning one aspect off does not change
what the others draw, and an episode is the same whichever worker renders it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ..geometry import poses
from ..task.sections import Randomisation
from ._textures import BACKGROUND_TEXTURES, TABLE_TEXTURES
from .scene import Scene, opencv_to_mujoco

_WARM = np.array([1.0, 0.83, 0.66])
_COOL = np.array([0.80, 0.89, 1.0])


def episode_seed(task_seed: int, index: int) -> int:
    """The seed of episode ``index``: a fixed function of the task seed and the index alone.

    Returns:
        A non-negative int below 2**63 (JSON- and int64-safe).
    """
    ss = np.random.SeedSequence([int(task_seed) % (1 << 64), int(index)])
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class LightSample:
    """One light: world position, unit direction, colour (max channel 1) and intensity."""

    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    rgb: tuple[float, float, float]
    intensity: float


@dataclass(frozen=True)
class CameraJitter:
    """A perturbation of one exterior camera.

    Attributes:
        name: Camera name.
        translation_m: ``(3,)`` shift of the camera centre, world frame.
        rotation_wxyz: Extra rotation applied in the camera's own frame.
    """

    name: str
    translation_m: tuple[float, float, float]
    rotation_wxyz: tuple[float, float, float, float]

    @property
    def rotation_deg(self) -> float:
        """Angle of the extra rotation in degrees."""
        return float(poses.rotation_angle_deg(self.rotation_wxyz, (1.0, 0.0, 0.0, 0.0)))

    def apply(self, T_world_cam: npt.ArrayLike) -> np.ndarray:
        """The perturbed ``T_world_cam``: rotated about its own centre, then shifted."""
        T = poses.compose(T_world_cam, poses.pose(self.rotation_wxyz))
        T[4:] += np.asarray(self.translation_m)
        return T


@dataclass(frozen=True)
class EpisodeRandomisation:
    """Everything randomised in one episode.

    Attributes:
        seed: The episode seed it was drawn from.
        lights: The lights switched on.
        cameras: One jitter per exterior camera (identity when camera randomisation is off).
        table_texture: Index into ``TABLE_TEXTURES``.
        background_texture: Index into ``BACKGROUND_TEXTURES``.
        joint_noise: ``(joint name, offset rad)`` added to the initial configuration.
    """

    seed: int
    lights: tuple[LightSample, ...]
    cameras: tuple[CameraJitter, ...]
    table_texture: int
    background_texture: int
    joint_noise: tuple[tuple[str, float], ...]

    def to_json(self) -> dict[str, Any]:
        """A JSON-able record (stored with the episode)."""
        return {
            "seed": self.seed,
            "lights": [
                {
                    "pos": list(li.pos),
                    "dir": list(li.dir),
                    "rgb": list(li.rgb),
                    "intensity": li.intensity,
                }
                for li in self.lights
            ],
            "cameras": {
                c.name: {
                    "translation_m": list(c.translation_m),
                    "rotation_wxyz": list(c.rotation_wxyz),
                    "rotation_deg": c.rotation_deg,
                }
                for c in self.cameras
            },
            "table_texture": TABLE_TEXTURES[self.table_texture].name,
            "background_texture": BACKGROUND_TEXTURES[self.background_texture].name,
            "robot_joint_noise": dict(self.joint_noise),
        }


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / max(np.linalg.norm(v), 1e-12)


def _light_at(
    centre: np.ndarray, azimuth: float, elevation: float, distance: float
) -> tuple[np.ndarray, np.ndarray]:
    offset = distance * np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    return centre + offset, -offset / distance


def _triple(v: npt.ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(v, np.float64)
    return (float(a[0]), float(a[1]), float(a[2]))


def sample_randomisation(
    settings: Randomisation,
    *,
    seed: int,
    centre: npt.ArrayLike,
    max_lights: int,
    cameras: tuple[str, ...],
    noisy_joints: tuple[str, ...],
) -> EpisodeRandomisation:
    """Draw one episode's randomisation.

    Args:
        settings: ``task.json`` ``render.randomisation``.
        seed: The episode seed (:func:`episode_seed`).
        centre: ``(3,)`` middle of the work area; lights aim at it.
        max_lights: Lights the scene holds.
        cameras: Exterior cameras to jitter.
        noisy_joints: Joints that get initial-configuration noise (the arm's hinges).
    """
    s_lights, s_cams, s_table, s_bg, s_joints = np.random.SeedSequence(seed).spawn(5)
    c = np.asarray(centre, np.float64)

    rng = np.random.default_rng(s_lights)
    lights: list[LightSample] = []
    lo_n = max(1, int(np.ceil(settings.light_count.min)))
    hi_n = max(lo_n, min(max_lights, int(np.floor(settings.light_count.max))))
    if settings.lights:
        for _ in range(int(rng.integers(lo_n, hi_n + 1))):
            pos, direction = _light_at(
                c,
                rng.uniform(0, 2 * np.pi),
                np.radians(rng.uniform(35.0, 80.0)),
                rng.uniform(1.2, 2.2),
            )
            rgb = _WARM + rng.uniform() * (_COOL - _WARM)
            rgb /= rgb.max()
            intensity = rng.uniform(settings.light_intensity.min, settings.light_intensity.max)
            lights.append(
                LightSample(_triple(pos), _triple(direction), _triple(rgb), float(intensity))
            )
    else:
        mean = 0.5 * (settings.light_intensity.min + settings.light_intensity.max)
        for az in (np.radians(45.0), np.radians(225.0))[: max(1, min(2, max_lights))]:
            pos, direction = _light_at(c, az, np.radians(60.0), 1.6)
            lights.append(
                LightSample(_triple(pos), _triple(direction), (1.0, 1.0, 1.0), float(mean))
            )

    rng = np.random.default_rng(s_cams)
    jitters: list[CameraJitter] = []
    for name in cameras:
        t = _unit(rng) * rng.uniform(0.0, settings.camera_translation_m)
        angle = np.radians(rng.uniform(0.0, settings.camera_rotation_deg))
        axis = _unit(rng)
        q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
        if not settings.camera:
            t, q = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        qn = poses.normalize_quat(q)
        jitters.append(
            CameraJitter(name, _triple(t), (float(qn[0]), float(qn[1]), float(qn[2]), float(qn[3])))
        )

    table = (
        int(np.random.default_rng(s_table).integers(len(TABLE_TEXTURES)))
        if settings.table_texture
        else 0
    )
    bg = (
        int(np.random.default_rng(s_bg).integers(len(BACKGROUND_TEXTURES)))
        if settings.background_texture
        else 0
    )

    rng = np.random.default_rng(s_joints)
    sigma = settings.robot_joint_noise_rad if settings.robot_joints else 0.0
    noise = rng.uniform(-1.0, 1.0, size=len(noisy_joints)) * sigma
    return EpisodeRandomisation(
        seed=int(seed),
        lights=tuple(lights),
        cameras=tuple(jitters),
        table_texture=table,
        background_texture=bg,
        joint_noise=tuple((n, float(v)) for n, v in zip(noisy_joints, noise, strict=True)),
    )


def apply_randomisation(scene: Scene, r: EpisodeRandomisation) -> None:
    """Write an episode's lights, camera poses and looks into the scene's model.

    Every field is set from the nominal scene, so the result never depends on earlier
    episodes rendered by the same worker.
    """
    m = scene.model
    for i, lid in enumerate(scene.light_ids):
        on = i < len(r.lights)
        m.light_active[lid] = on
        if on:
            li = r.lights[i]
            rgb = np.asarray(li.rgb) * li.intensity
            m.light_pos[lid] = li.pos
            m.light_dir[lid] = li.dir
            m.light_diffuse[lid] = rgb
            m.light_specular[lid] = 0.3 * rgb
            m.light_ambient[lid] = 0.0
    nominal = {c.name: c.T_cam for c in scene.config.cameras if not c.wrist}
    for jitter in r.cameras:
        cid = scene.camera_ids[jitter.name]
        pos, quat = opencv_to_mujoco(jitter.apply(nominal[jitter.name]))
        m.cam_pos[cid] = pos
        m.cam_quat[cid] = quat
    m.geom_matid[scene.table_geom] = scene.table_materials[r.table_texture]
    for g in scene.background_geoms:
        m.geom_matid[g] = scene.background_materials[r.background_texture]


def noise_weights(phase: npt.ArrayLike) -> np.ndarray:
    """``(T,)`` how much of the initial joint noise each frame carries.

    1 at the first frame, fading (cosine) to 0 at the end of the leading approach phase
    (phase 0), 0 from then on, so the closing, transport and release frames are exactly as
    planned. No approach phase, no noise.
    """
    ph = np.asarray(phase)
    w = np.zeros(len(ph))
    n0 = int(np.argmax(ph != 0)) if np.any(ph != 0) else len(ph)
    if n0 >= 2:
        w[:n0] = 0.5 * (1.0 + np.cos(np.pi * np.arange(n0) / (n0 - 1)))
    return w


def placement_record(placement_json: str) -> Any:
    """The plan's placement as a JSON value (text kept as is when it is not JSON)."""
    try:
        return json.loads(placement_json)
    except ValueError:
        return placement_json
