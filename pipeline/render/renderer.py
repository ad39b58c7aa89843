"""Offscreen rendering of planned episodes, one :class:`EpisodeRenderer` per process.

MuJoCo renders through EGL (``MUJOCO_GL=egl``): on a machine with a GPU its EGL device
is used automatically, elsewhere Mesa's llvmpipe rasterises on the CPU. The preset
decides what a frame costs (see :class:`Preset`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from ..errors import R2R2RError
from ..export import RenderedEpisode
from ..geometry import poses
from ..task.sections import Randomisation
from ._preset import PRESETS, Preset
from .randomise import (
    EpisodeRandomisation,
    apply_randomisation,
    noise_weights,
    placement_record,
    sample_randomisation,
)
from .scene import CameraSpec, SceneConfig, build_scene
from .trajectory import Trajectory

__all__ = [
    "PRESETS",
    "EpisodeRenderer",
    "Preset",
    "RenderCancelled",
    "RendererConfig",
    "grasped_parts",
]


class RenderCancelled(Exception):
    """Raised inside :meth:`EpisodeRenderer.render` when its cancel check says stop."""


@dataclass(frozen=True)
class RendererConfig:
    """What a worker needs to render episodes (picklable).

    Attributes:
        scene: The scene to build.
        randomisation: ``task.json`` ``render.randomisation``.
        instruction: The task's language instruction, stored with every episode.
    """

    scene: SceneConfig
    randomisation: Randomisation = field(default_factory=Randomisation)
    instruction: str = ""


class EpisodeRenderer:
    """A built scene and an offscreen renderer; renders whole episodes.

    Not thread-safe (one OpenGL context); make one per process.
    """

    def __init__(self, config: RendererConfig) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        self.config = config
        self.scene = build_scene(config.scene)
        sc = config.scene
        self._gl = mujoco.Renderer(self.scene.model, sc.height, sc.width)
        flags = self._gl.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = sc.preset.shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = sc.preset.reflections
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        flags[mujoco.mjtRndFlag.mjRND_FOG] = False
        flags[mujoco.mjtRndFlag.mjRND_HAZE] = False
        self._cameras = tuple(self.scene.camera_ids.items())

    @property
    def gl_renderer(self) -> str:
        """The OpenGL renderer drawing the frames (a GPU's name, or ``llvmpipe`` on a CPU)."""
        from OpenGL import GL

        self._gl._gl_context.make_current()  # type: ignore[union-attr]
        name = GL.glGetString(GL.GL_RENDERER)
        return name.decode() if isinstance(name, bytes) else str(name)

    @property
    def camera_names(self) -> tuple[str, ...]:
        """Rendered cameras, in dataset order."""
        return tuple(n for n, _ in self._cameras)

    def close(self) -> None:
        """Free the OpenGL context."""
        self._gl.close()

    def __enter__(self) -> EpisodeRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def sample(self, traj: Trajectory, seed: int) -> EpisodeRandomisation:
        """The randomisation episode ``seed`` gets (without rendering it)."""
        noisy = tuple(n for n in traj.joint_names if n in self.scene.hinge_joints)
        return sample_randomisation(
            self.config.randomisation,
            seed=seed,
            centre=self.config.scene.centre,
            max_lights=len(self.scene.light_ids),
            cameras=self.scene.exterior,
            noisy_joints=noisy,
        )

    def render_frames(
        self,
        traj: Trajectory,
        qpos: np.ndarray | None = None,
        *,
        cancel: Callable[[], bool] | None = None,
        eef_out: np.ndarray | None = None,
        T_body_eef: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Render every frame of ``traj`` from every camera, as the model stands now.

        Args:
            traj: The episode.
            qpos: ``(T, J)`` joint positions to draw instead of ``traj.qpos``.
            cancel: Polled every frame; when it returns True, :class:`RenderCancelled`.
            eef_out: Optional ``(T, E, 7)`` filled with the end-effector poses drawn
                (needs ``T_body_eef``).
            T_body_eef: ``(E, 7)`` each end-effector in its body's frame.

        Returns:
            Camera name -> ``(T, H, W, 3) uint8``.
        """
        sc = self.scene
        q = traj.qpos if qpos is None else qpos
        adr = self._addresses(traj)
        h, w = self.config.scene.height, self.config.scene.width
        images = {name: np.empty((traj.length, h, w, 3), np.uint8) for name, _ in self._cameras}
        for t in range(traj.length):
            if cancel is not None and cancel():
                raise RenderCancelled(f"episode {traj.index} cancelled at frame {t}")
            sc.set_frame(adr, q[t], traj.T_world_part[t], traj.part_ids)
            if eef_out is not None and T_body_eef is not None:
                for e, body in enumerate(sc.ee_body_ids):
                    eef_out[t, e] = poses.compose(sc.body_pose(body), T_body_eef[e])
            for name, cid in self._cameras:
                self._gl.update_scene(sc.data, cid)
                self._gl.render(out=images[name][t])
        return images

    def render(
        self, traj: Trajectory, *, seed: int, cancel: Callable[[], bool] | None = None
    ) -> RenderedEpisode:
        """Randomise, pose and render one episode.

        Args:
            traj: The planned episode.
            seed: Its episode seed (``episode_seed(task seed, index)``); the same seed gives
                the same episode on any worker.
            cancel: Polled every frame (see :meth:`render_frames`).

        Returns:
            The episode with its images, the joint positions and end-effector poses drawn
            (the plan's, plus the initial joint noise), the part poses and the record of
            what was randomised.
        """
        sc = self.scene
        rnd = self.sample(traj, seed)
        apply_randomisation(sc, rnd)
        sc.set_base(
            self.config.scene.T_world_base if traj.T_world_base is None else traj.T_world_base
        )

        qpos = traj.qpos.copy()
        eef = traj.T_world_eef.copy()
        noisy = [(traj.joint_names.index(n), v) for n, v in rnd.joint_noise if v != 0.0]
        weights = noise_weights(traj.phase)
        T_body_eef = None
        if noisy and weights.any():
            cols = np.array([c for c, _ in noisy])
            offsets = np.array([v for _, v in noisy])
            qpos[:, cols] += weights[:, None] * offsets[None, :]
            lo = np.array([sc.joint_range[traj.joint_names[c]][0] for c in cols])
            hi = np.array([sc.joint_range[traj.joint_names[c]][1] for c in cols])
            qpos[:, cols] = np.clip(qpos[:, cols], lo, hi)
            if eef.shape[1] == len(sc.ee_body_ids):
                T_body_eef = self._eef_offsets(traj)
        drawn_eef = np.empty_like(eef) if T_body_eef is not None else None
        images = self.render_frames(
            traj, qpos, cancel=cancel, eef_out=drawn_eef, T_body_eef=T_body_eef
        )
        if drawn_eef is not None:
            moved = weights > 0
            eef[moved] = drawn_eef[moved]

        record = rnd.to_json()
        record["cameras"] = _camera_record(sc.config.cameras, rnd, record["cameras"])
        record["placement"] = placement_record(traj.placement_json)
        record["plan_seed"] = traj.plan_seed
        record["preset"] = self.config.scene.preset.name
        return RenderedEpisode(
            index=traj.index,
            seed=int(seed),
            images=images,
            joint_names=traj.joint_names,
            qpos=qpos.astype(np.float32),
            gripper=traj.gripper.astype(np.float32),
            T_world_eef=eef.astype(np.float32),
            T_world_part=traj.T_world_part.astype(np.float32),
            part_ids=traj.part_ids,
            randomisation=record,
            fps=traj.fps,
            task=self.config.instruction,
            phase=traj.phase.astype(np.uint8),
            grasped=grasped_parts(traj),
        )

    def _addresses(self, traj: Trajectory) -> np.ndarray:
        """``qpos`` addresses of the plan's joints; a plan for another robot or scene is refused."""
        sc = self.scene
        unknown = [p for p in traj.part_ids if p not in sc.mocap]
        if unknown:
            raise R2R2RError(
                f"plan {traj.index} moves parts {unknown} the scene lacks; run 'r2r2r plan' again"
            )
        try:
            return sc.qpos_addresses(traj.joint_names)
        except KeyError as exc:
            raise R2R2RError(
                f"plan {traj.index} does not fit the robot model ({exc.args[0]}); run 'r2r2r plan' again"
            ) from None

    def _eef_offsets(self, traj: Trajectory) -> np.ndarray:
        """``(E, 7)`` ``T_body_eef``: the planned EE at frame 0 relative to its body there."""
        sc = self.scene
        sc.set_frame(self._addresses(traj), traj.qpos[0], traj.T_world_part[0], traj.part_ids)
        return np.stack(
            [
                poses.compose(poses.invert(sc.body_pose(body)), traj.T_world_eef[0, e])
                for e, body in enumerate(sc.ee_body_ids)
            ]
        )


def grasped_parts(
    traj: Trajectory, *, tol_m: float = 2e-3, min_motion_m: float = 0.01
) -> tuple[str | None, ...]:
    """The part each end-effector carries during transport (phase 2), or None.

    A carried part keeps its pose relative to the end-effector (within ``tol_m``) while
    it moves by at least ``min_motion_m`` in the world.
    """
    moving = traj.phase == 2
    if moving.sum() < 2 or not traj.part_ids:
        return tuple(None for _ in range(traj.T_world_eef.shape[1]))
    out: list[str | None] = []
    for e in range(traj.T_world_eef.shape[1]):
        best, best_err = None, tol_m
        for k, pid in enumerate(traj.part_ids):
            path = traj.T_world_part[moving, k]
            if np.linalg.norm(path[-1, 4:] - path[0, 4:]) < min_motion_m:
                continue
            rel = poses.compose(poses.invert(traj.T_world_eef[moving, e]), path)[:, 4:]
            err = float(np.linalg.norm(rel - rel[0], axis=1).max())
            if err < best_err:
                best, best_err = pid, err
        out.append(best)
    return tuple(out)


def _camera_record(
    cameras: Sequence[CameraSpec], rnd: EpisodeRandomisation, jitters: dict[str, Any]
) -> dict[str, Any]:
    """Each exterior camera's jitter plus the pose it rendered from.

    ``T_world_cam`` (wxyz_xyz, OpenCV axes: x right, y down, z forward) and ``fovy_deg``
    let a reader of the dataset project the scene into the images (``r2r2r validate``
    judges frozen images only while the robot moves in view).
    """
    jitter = {c.name: c for c in rnd.cameras}
    out = {name: dict(v) for name, v in jitters.items()}
    for cam in cameras:
        if cam.wrist:
            continue
        T = jitter[cam.name].apply(cam.T_cam) if cam.name in jitter else np.asarray(cam.T_cam)
        out.setdefault(cam.name, {}).update(
            T_world_cam=[float(v) for v in T], fovy_deg=float(cam.fovy_deg)
        )
    return out
