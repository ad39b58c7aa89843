"""Loading what ``r2r2r reconstruct`` wrote, in the shapes tracking wants.

Feature points move into each part's own frame (the scan-time ``T_world_part``
of ``parts.json``), so a part's model is independent of where it stood during
the scan; table/background points stay in the world frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ..errors import R2R2RError
from ..geometry import as_matrix, invert, transform_points

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


@dataclass(frozen=True)
class PartModel:
    """One trackable part.

    Attributes:
        index: Position in the track arrays (0..P-1).
        id: ``parts.json`` id.
        name: Part name.
        parent: ``index`` of the parent part (None for a free object).
        T_world_part_scan: ``(4, 4)`` pose at scan time.
        extent: ``(3,)`` bounding-box size in metres.
        points: ``(M, 3)`` feature points in the part frame, metres.
        descriptors: ``(M, 128)`` SIFT descriptors of ``points``.
        mesh_path: The closed grasp mesh (part frame; else the render mesh), or None.
        render_path: The textured render mesh (part frame), or None.
    """

    index: int
    id: int
    name: str
    parent: int | None
    T_world_part_scan: F64
    extent: F64
    points: F32
    descriptors: F32
    mesh_path: Path | None
    render_path: Path | None = None

    @property
    def size(self) -> float:
        """A length scale of the part: its bounding-box diagonal in metres."""
        return float(np.linalg.norm(self.extent))


@dataclass(frozen=True)
class SceneModel:
    """The reconstructed scene as tracking sees it.

    Attributes:
        parts: The trackable parts (role ``part``), in ``parts.json`` order.
        table_points: ``(N, 3)`` world points of the table/background.
        table_descriptors: ``(N, 128)`` their descriptors.
        K_scan: ``(3, 3)`` median scan intrinsics, or None when ``cameras.json`` lacks them.
        scan_size: ``(width, height)`` of the scan images, or None.
    """

    parts: tuple[PartModel, ...]
    table_points: F32
    table_descriptors: F32
    K_scan: F64 | None
    scan_size: tuple[int, int] | None

    def root(self, index: int) -> int:
        """The index of part ``index``'s topmost ancestor (itself when it has no parent)."""
        while (parent := self.parts[index].parent) is not None:
            index = parent
        return index


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise R2R2RError(f"{path} is missing; run 'r2r2r reconstruct' again") from None
    except (json.JSONDecodeError, OSError) as exc:
        raise R2R2RError(f"{path} is unreadable ({exc}); run 'r2r2r reconstruct' again") from None


def load_scene(assets: Path) -> SceneModel:
    """Read ``parts.json``, ``features.npz`` and ``cameras.json`` from ``assets/``.

    Raises:
        R2R2RError: when a file is missing or malformed, or no part has features.
    """
    parts_doc = _read_json(assets / "parts.json").get("parts", [])
    try:
        with np.load(assets / "features.npz") as f:
            xyz = np.asarray(f["xyz"], dtype=np.float64)
            desc = np.asarray(f["descriptors"], dtype=np.float32)
            label = np.asarray(f["part"], dtype=np.int64)
    except FileNotFoundError:
        raise R2R2RError(
            f"{assets / 'features.npz'} is missing; run 'r2r2r reconstruct' again"
        ) from None
    except (KeyError, ValueError, OSError) as exc:
        raise R2R2RError(
            f"{assets / 'features.npz'} is malformed ({exc}); run 'r2r2r reconstruct' again"
        ) from None
    if not (len(xyz) == len(desc) == len(label)) or desc.shape[1:] != (128,):
        raise R2R2RError(
            f"{assets / 'features.npz'} has mismatched arrays; run 'r2r2r reconstruct' again"
        )

    trackable = [p for p in parts_doc if p.get("role", "part") == "part"]
    if not trackable:
        raise R2R2RError(f"{assets / 'parts.json'} lists no parts; run 'r2r2r reconstruct' again")
    index_of = {int(p["id"]): i for i, p in enumerate(trackable)}
    parts: list[PartModel] = []
    for i, p in enumerate(trackable):
        T = as_matrix(np.asarray(p["T_world_part"], dtype=np.float64))
        sel = label == int(p["id"])
        pts = transform_points(invert(np.asarray(p["T_world_part"], dtype=np.float64)), xyz[sel])
        # The grasp mesh is closed (reconstruct fills the scan's holes); rays cast onto the
        # open render surface would anchor points on the far wall where the near one is missing.
        mesh = p.get("grasp_mesh") or p.get("render_mesh")
        mesh_path = (assets / mesh) if mesh else None
        render = assets / str(p.get("render_mesh", ""))
        parent = p.get("parent")
        parts.append(
            PartModel(
                index=i,
                id=int(p["id"]),
                name=str(p["name"]),
                parent=index_of.get(int(parent)) if parent is not None else None,
                T_world_part_scan=T,
                extent=np.asarray(p.get("extent", (0.1, 0.1, 0.1)), dtype=np.float64),
                points=pts.astype(np.float32),
                descriptors=desc[sel],
                mesh_path=mesh_path if mesh_path is not None and mesh_path.is_file() else None,
                render_path=render if p.get("render_mesh") and render.is_file() else None,
            )
        )
    if all(len(p.points) == 0 for p in parts):
        raise R2R2RError(
            "no part has feature points in assets/features.npz; run 'r2r2r reconstruct' again"
        )
    known = set(index_of)
    table = ~np.isin(label, list(known))

    K_scan: F64 | None = None
    size: tuple[int, int] | None = None
    cams_path = assets / "cameras.json"
    if cams_path.is_file():
        cams = _read_json(cams_path)
        Ks = [
            np.asarray(im["K"], dtype=np.float64)
            for im in cams.get("images", [])
            if im.get("K") is not None
        ]
        if Ks:
            K_scan = np.median(np.stack(Ks), axis=0)
            size = (int(cams["width"]), int(cams["height"]))
    return SceneModel(
        parts=tuple(parts),
        table_points=xyz[table].astype(np.float32),
        table_descriptors=desc[table],
        K_scan=K_scan,
        scan_size=size,
    )


def demo_intrinsics(scene: SceneModel, width: int, height: int, focal_px: float | None) -> F64:
    """The demo camera's ``K``: the scan phone's, rescaled to the demo frame size.

    The demo is assumed to be filmed with the scan's phone (same lens); ``focal_px``
    (``task.track.focal_px``) overrides the focal length when it is not.
    """
    if scene.K_scan is not None and scene.scan_size is not None:
        sw, sh = scene.scan_size
        K = scene.K_scan.copy()
        if (sw >= sh and width >= height) or (sw < sh and width < height):
            s = width / sw
        else:  # the demo is rotated relative to the scan: swap the axes.
            K = np.array([[K[1, 1], 0, K[1, 2]], [0, K[0, 0], K[0, 2]], [0, 0, 1.0]])
            s = width / sh
        K[:2] *= s
    else:
        f = 0.9 * max(width, height)
        K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
    if focal_px is not None:
        K[0, 0] = K[1, 1] = focal_px
    K[0, 2] = K[0, 2] if 0 < K[0, 2] < width else width / 2
    K[1, 2] = K[1, 2] if 0 < K[1, 2] < height else height / 2
    return K
