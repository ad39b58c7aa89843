"""The MuJoCo scene of a synthetic task and an offscreen renderer for it.

A textured table (its top is the world's z = 0 plane), a floor and four
textured walls; every part is a mocap body holding one textured mesh geom
(the same OBJ bytes that go into ``ground_truth/meshes``); every hand is a
mocap body of skin-coloured primitives whose local poses are rewritten per
frame. Cameras are given as OpenCV ``T_world_cam`` + ``K`` and converted to
MuJoCo's camera (x right, y up, looking down -z).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ._hand import PALM_HALF, SKIN, SLEEVE, HandPose, capsule_pose, hand_capsules
from ._meshes import PartMesh
from ._textures import Image

HAND_LABEL = 255
_CV_TO_MJ = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Environment:
    """Textures of the room around the objects (RGB uint8)."""

    table: Image
    wall: Image
    floor: Image


@dataclass(frozen=True)
class HandSpec:
    """A hand in the scene: ``name`` ("left"/"right") and how far its fingers curl when closed."""

    name: str
    curl: float = 1.0


def _png(image: Image) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def _rgba(c: Sequence[float]) -> str:
    return " ".join(f"{v:.3f}" for v in c)


def scene_xml(parts: Sequence[PartMesh], hands: Sequence[HandSpec], width: int, height: int) -> str:
    """MJCF text of the scene; assets are referenced by file name (see :func:`scene_assets`)."""
    assets = [
        '<texture name="t_table" type="2d" file="env_table.png"/>',
        '<texture name="t_wall" type="2d" file="env_wall.png"/>',
        '<texture name="t_floor" type="2d" file="env_floor.png"/>',
        '<material name="m_table" texture="t_table" texrepeat="1 1" specular="0.15" shininess="0.2"/>',
        '<material name="m_wall" texture="t_wall" texrepeat="1 1" specular="0"/>',
        '<material name="m_floor" texture="t_floor" texrepeat="6 6" texuniform="true" specular="0"/>',
    ]
    bodies = []
    for p in parts:
        assets.append(f'<texture name="t_{p.name}" type="2d" file="{p.name}.png"/>')
        assets.append(
            f'<material name="m_{p.name}" texture="t_{p.name}" specular="0.2" shininess="0.3"/>'
        )
        assets.append(f'<mesh name="{p.name}" file="{p.name}.obj" inertia="shell"/>')
        bodies.append(
            f'<body name="part_{p.name}" mocap="true">'
            f'<geom name="g_{p.name}" type="mesh" mesh="{p.name}" material="m_{p.name}" contype="0" conaffinity="0"/>'
            "</body>"
        )
    for h in hands:
        skin = f'rgba="{_rgba(SKIN)}" contype="0" conaffinity="0"'
        px, py, pz = PALM_HALF
        geoms = [
            f'<geom name="h_{h.name}_palm" type="box" size="{px - 0.006} {py} {pz}" {skin}/>',
            f'<geom name="h_{h.name}_knuckles" type="capsule" size="{pz + 0.001} {py - 0.004}" '
            f'pos="{px - 0.006} 0 0" euler="1.5708 0 0" {skin}/>',
            f'<geom name="h_{h.name}_heel" type="capsule" size="{pz + 0.002} {py - 0.008}" '
            f'pos="{-px + 0.004} 0 -0.001" euler="1.5708 0 0" {skin}/>',
        ]
        caps, _ = hand_capsules(0.0)
        for i, _cap in enumerate(caps):
            colour = SLEEVE if i == len(caps) - 1 else SKIN
            geoms.append(
                f'<geom name="h_{h.name}_{i}" type="capsule" size="0.01 0.01" rgba="{_rgba(colour)}" '
                'contype="0" conaffinity="0"/>'
            )
        bodies.append(
            f'<body name="hand_{h.name}" mocap="true" pos="0 0 -5">{"".join(geoms)}</body>'
        )
    return f"""<mujoco model="r2r2r_synthetic">
  <compiler angle="radian"/>
  <statistic extent="2" center="0 0 0.2"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
    <quality shadowsize="0" offsamples="4"/>
    <headlight ambient="0.42 0.42 0.42" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
    <map znear="0.004" zfar="4"/>
  </visual>
  <asset>{"".join(assets)}</asset>
  <worldbody>
    <light directional="true" dir="0.3 0.5 -1" diffuse="0.35 0.35 0.33" castshadow="false"/>
    <light directional="true" dir="-0.5 -0.2 -0.6" diffuse="0.15 0.15 0.17" castshadow="false"/>
    <geom name="table" type="box" size="0.75 0.55 0.02" pos="0 0 -0.02" material="m_table" contype="0" conaffinity="0"/>
    <geom name="floor" type="plane" size="4 4 0.1" pos="0 0 -0.74" material="m_floor" contype="0" conaffinity="0"/>
    <geom name="wall_n" type="box" size="1.8 0.02 1.3" pos="0 1.8 0.5" material="m_wall" contype="0" conaffinity="0"/>
    <geom name="wall_s" type="box" size="1.8 0.02 1.3" pos="0 -1.8 0.5" euler="0 0 3.14159" material="m_wall" contype="0" conaffinity="0"/>
    <geom name="wall_e" type="box" size="0.02 1.8 1.3" pos="1.8 0 0.5" material="m_wall" contype="0" conaffinity="0"/>
    <geom name="wall_w" type="box" size="0.02 1.8 1.3" pos="-1.8 0 0.5" euler="0 0 3.14159" material="m_wall" contype="0" conaffinity="0"/>
    {"".join(bodies)}
    <camera name="cam" pos="0 -1 1" fovy="45"/>
  </worldbody>
</mujoco>"""


def scene_assets(parts: Sequence[PartMesh], env: Environment) -> dict[str, bytes]:
    """The in-memory files :func:`scene_xml` refers to."""
    files = {
        "env_table.png": _png(env.table),
        "env_wall.png": _png(env.wall),
        "env_floor.png": _png(env.floor),
    }
    for p in parts:
        files.update({k: v for k, v in p.obj_files().items() if not k.endswith(".mtl")})
    return files


class SceneRenderer:
    """Renders RGB images and part-label masks of one scene at one resolution."""

    def __init__(
        self,
        parts: Sequence[PartMesh],
        hands: Sequence[HandSpec],
        env: Environment,
        width: int,
        height: int,
    ) -> None:
        self.parts = list(parts)
        self.hands = list(hands)
        self.width, self.height = width, height
        self.model = mujoco.MjModel.from_xml_string(
            scene_xml(parts, hands, width, height), scene_assets(parts, env)
        )
        self.data = mujoco.MjData(self.model)
        # Two GL contexts: anti-aliased colour, and single-sample ids (a multisample
        # resolve would blend neighbouring ids into wrong ones at edges).
        self._renderer = mujoco.Renderer(self.model, height, width)
        self.model.vis.quality.offsamples = 0
        self._seg_renderer = mujoco.Renderer(self.model, height, width)
        self._seg_renderer.enable_segmentation_rendering()
        self._cam = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "cam")
        m = self.model
        self._part_mocap = [
            int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"part_{p.name}")])
            for p in parts
        ]
        self._hand_mocap = [
            int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"hand_{h.name}")])
            for h in hands
        ]
        self._hand_geoms = [
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"h_{h.name}_{i}")
                for i in range(len(hand_capsules(0.0)[0]))
            ]
            for h in hands
        ]
        for gids in self._hand_geoms:
            # Geom poses are rewritten per frame; MuJoCo must not treat them as fused with the body.
            m.geom_sameframe[gids] = 0
        labels = np.zeros(m.ngeom + 1, np.uint8)  # last entry: background (-1)
        for i, p in enumerate(parts):
            labels[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"g_{p.name}")] = i + 1
        for h in hands:
            for g in range(m.ngeom):
                if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith(
                    f"h_{h.name}_"
                ):
                    labels[g] = HAND_LABEL
        self._labels = labels

    def close(self) -> None:
        self._renderer.close()
        self._seg_renderer.close()

    def set_state(
        self, T_world_part: npt.NDArray[np.float64], hands: Sequence[HandPose | None] = ()
    ) -> None:
        """Place every part (``(P, 7)`` poses) and hand (None or invisible: hidden under the floor)."""
        d, m = self.data, self.model
        for i, mid in enumerate(self._part_mocap):
            d.mocap_quat[mid] = T_world_part[i, :4]
            d.mocap_pos[mid] = T_world_part[i, 4:]
        for k, spec in enumerate(self.hands):
            pose = hands[k] if k < len(hands) else None
            mid = self._hand_mocap[k]
            if pose is None or not pose.visible:
                d.mocap_pos[mid] = (0.0, 0.0, -5.0)
                continue
            d.mocap_quat[mid] = pose.T_world_hand[:4]
            d.mocap_pos[mid] = pose.T_world_hand[4:]
            caps, _ = hand_capsules(pose.closure, spec.curl, left=spec.name == "left")
            for gid, cap in zip(self._hand_geoms[k], caps, strict=True):
                pos, quat, half = capsule_pose(cap)
                m.geom_pos[gid] = pos
                m.geom_quat[gid] = quat
                m.geom_size[gid, 0] = cap.radius
                m.geom_size[gid, 1] = half
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)

    def set_camera(self, T_world_cam: npt.NDArray[np.float64], K: npt.NDArray[np.float64]) -> None:
        """Use an OpenCV camera (``T_world_cam`` (7,), ``K`` with fx == fy, centred principal point)."""
        m = self.model
        R = Rotation.from_quat(T_world_cam[:4], scalar_first=True).as_matrix() @ _CV_TO_MJ
        m.cam_pos[self._cam] = T_world_cam[4:]
        m.cam_quat[self._cam] = Rotation.from_matrix(R).as_quat(scalar_first=True)
        m.cam_fovy[self._cam] = float(np.degrees(2 * np.arctan(self.height / (2 * K[1, 1]))))
        mujoco.mj_kinematics(m, self.data)
        mujoco.mj_camlight(m, self.data)

    def rgb(self) -> Image:
        """``(H, W, 3) uint8`` image from the current camera."""
        self._renderer.update_scene(self.data, camera=self._cam)
        return self._renderer.render().copy()

    def labels(self) -> npt.NDArray[np.uint8]:
        """``(H, W) uint8`` per-pixel part index + 1, 255 for a hand, 0 for anything else."""
        self._seg_renderer.update_scene(self.data, camera=self._cam)
        seg = self._seg_renderer.render()
        ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return self._labels[ids]


def intrinsics(width: int, height: int, fovy_deg: float) -> npt.NDArray[np.float64]:
    """The pinhole ``K`` MuJoCo renders with: square pixels, principal point at the image centre.

    OpenCV's pixel centres sit at integer coordinates, so the centre is ``(W - 1) / 2``.
    """
    f = height / (2 * np.tan(np.radians(fovy_deg) / 2))
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
