"""Textured part meshes: trimesh primitives placed side by side, UV-mapped into a 6-tile atlas.

A part is a union (without booleans) of primitives, in the part frame in
metres. UVs come from a box projection: every face goes to the atlas tile of
its dominant normal direction (+x, -x, +y, -y, +z, -z), so every surface
direction samples its own texels and no pattern repeats across sides (which
would confuse SfM matching).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
import trimesh

from ._textures import Image

# Atlas tile (column, row) per dominant direction, 3 columns x 2 rows.
_TILES = {
    (0, 1): (0, 0),
    (0, -1): (1, 0),
    (1, 1): (2, 0),
    (1, -1): (0, 1),
    (2, 1): (1, 1),
    (2, -1): (2, 1),
}
_MARGIN = 0.02


@dataclass(frozen=True)
class PartMesh:
    """One part's geometry: ``vertices (V,3)`` metres in the part frame, ``faces (F,3)``, ``uv (V,2)``."""

    name: str
    vertices: npt.NDArray[np.float64]
    faces: npt.NDArray[np.int64]
    uv: npt.NDArray[np.float64]
    texture: Image

    def trimesh(self) -> trimesh.Trimesh:
        """The mesh as a textured :class:`trimesh.Trimesh` (vertices not merged)."""
        from PIL import Image as PILImage

        visual = trimesh.visual.TextureVisuals(uv=self.uv, image=PILImage.fromarray(self.texture))
        return trimesh.Trimesh(self.vertices, self.faces, visual=visual, process=False)

    def obj_files(self) -> dict[str, bytes]:
        """``<name>.obj``, ``<name>.mtl`` and ``<name>.png`` as bytes (the ground-truth files)."""
        png = _png(self.texture)
        out = io.StringIO()
        out.write(
            f"# r2r2r synthetic part '{self.name}', part frame, metres\nmtllib {self.name}.mtl\n"
        )
        out.write(f"o {self.name}\n")
        out.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in self.vertices)
        out.writelines(f"vt {u:.6f} {v:.6f}\n" for u, v in self.uv)
        out.write(f"usemtl {self.name}\n")
        out.writelines(f"f {a}/{a} {b}/{b} {c}/{c}\n" for a, b, c in self.faces + 1)
        mtl = f"newmtl {self.name}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd {self.name}.png\n"
        return {
            f"{self.name}.obj": out.getvalue().encode(),
            f"{self.name}.mtl": mtl.encode(),
            f"{self.name}.png": png,
        }


def _png(image: Image) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def compose(pieces: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate primitives into one mesh (overlaps are fine: only the surface is rendered)."""
    out = trimesh.util.concatenate(pieces)
    assert isinstance(out, trimesh.Trimesh)
    return out


def box(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> trimesh.Trimesh:
    """An axis-aligned box with ``extents`` (full sizes, m) centred at ``centre``."""
    return trimesh.creation.box(
        extents=extents, transform=trimesh.transformations.translation_matrix(centre)
    )


def cylinder(
    radius: float,
    height: float,
    centre: tuple[float, float, float],
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0),
    sections: int = 32,
) -> trimesh.Trimesh:
    """A capped cylinder of ``radius`` and ``height`` along ``axis`` centred at ``centre``."""
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    R = trimesh.geometry.align_vectors([0, 0, 1], np.asarray(axis, float))
    m.apply_transform(R)
    m.apply_translation(centre)
    return m


def torus(
    major: float, minor: float, centre: tuple[float, float, float], axis: tuple[float, float, float]
) -> trimesh.Trimesh:
    """A torus with its symmetry ``axis`` through ``centre``."""
    m = trimesh.creation.torus(
        major_radius=major, minor_radius=minor, major_sections=24, minor_sections=10
    )
    m.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], np.asarray(axis, float)))
    m.apply_translation(centre)
    return m


def sphere(
    radius: float, centre: tuple[float, float, float], scale: tuple[float, float, float] = (1, 1, 1)
) -> trimesh.Trimesh:
    """An (optionally ellipsoidal) icosphere."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    m.apply_scale(scale)
    m.apply_translation(centre)
    return m


def textured_part(name: str, mesh: trimesh.Trimesh, texture: Image) -> PartMesh:
    """Unmerge ``mesh`` per face and give it atlas UVs from a box projection."""
    verts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    normals = np.asarray(mesh.face_normals, np.float64)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    tri = verts[faces]  # (F, 3, 3)
    axis = np.argmax(np.abs(normals), axis=1)
    sign = np.where(normals[np.arange(len(faces)), axis] >= 0, 1, -1)
    uv = np.zeros((len(faces), 3, 2))
    for f in range(len(faces)):
        a, s = int(axis[f]), int(sign[f])
        ua, va = [(1, 2), (0, 2), (0, 1)][a]
        local = (tri[f] - lo) / span
        u, v = local[:, ua], local[:, va]
        if s < 0:
            u = 1 - u
        col, row = _TILES[(a, s)]
        uu = (col + _MARGIN + (1 - 2 * _MARGIN) * u) / 3
        vv = 1 - (row + _MARGIN + (1 - 2 * _MARGIN) * (1 - v)) / 2
        uv[f] = np.stack([uu, vv], axis=-1)
    return PartMesh(
        name=name,
        vertices=tri.reshape(-1, 3),
        faces=np.arange(3 * len(faces), dtype=np.int64).reshape(-1, 3),
        uv=uv.reshape(-1, 2),
        texture=texture,
    )
