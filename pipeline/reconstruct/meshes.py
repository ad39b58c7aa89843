"""Per-part assets: a textured render mesh and a coarse grasp mesh.

The render mesh is the part's piece of the fused surface, decimated to the
triangle budget (fast-simplification), unwrapped with xatlas and textured by
baking the scan photos: each texel's surface point is looked up in every
photo that sees it unoccluded (open3d ray casting), weighted by how squarely
the photo faces it. The grasp mesh is the closed solid that surface encloses
(voxel fill and marching cubes, or the convex hull where the scan left it
open), decimated and smoothed, with outward winding. Both are written in the
part frame (origin at the part's centroid, world axes), OBJ + MTL + PNG, which
MuJoCo loads directly.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import fast_simplification
import numpy as np
import numpy.typing as npt
import open3d as o3d
import trimesh
import xatlas
from PIL import Image
from scipy import ndimage
from skimage import measure

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
FACING_POWER = 2.0
"""How sharply a texel prefers the photos that face it (weight ``cos(angle)^FACING_POWER``).

Measured on the five small examples against photos held out of the textures: 2 gave
18.6-19.9 dB, 4 gave 18.2-19.5 and 16 gave 17.1-18.5. Sharper choices leave the views'
remaining misregistration (mm-scale surface error) as edges the photos do not have."""
GRASP_VOXELS = 64  # voxels along a part's longest side for its grasp solid
FLOOR_BAND_M = 0.015  # a part whose surface ends this close to the table rests on it
MIN_FILL = 0.5  # a filled solid under this share of its convex hull means the surface was open


@dataclass(frozen=True)
class View:
    """One undistorted scan photo.

    Attributes:
        image: ``(H, W, 3)`` RGB uint8, undistorted.
        K: ``(3, 3)`` pinhole intrinsics.
        T_cam_world: ``(4, 4)`` world-to-camera (OpenCV), metres.
    """

    image: npt.NDArray[np.uint8]
    K: F64
    T_cam_world: F64


def decimate(vertices: F64, faces: I64, triangles: int) -> tuple[F64, I64]:
    """At most ``triangles`` triangles (quadric decimation by fast-simplification)."""
    if len(faces) <= triangles:
        return vertices, faces
    v, f = fast_simplification.simplify(
        np.asarray(vertices, np.float32),
        np.asarray(faces, np.int32),
        target_reduction=1.0 - triangles / len(faces),
    )
    return np.asarray(v, np.float64), np.asarray(f, np.int64)


def submesh(mesh: o3d.geometry.TriangleMesh, vertex_label: I64, label: int) -> tuple[F64, I64]:
    """The triangles whose vertices are mostly ``label``, with their own vertices."""
    tri = np.asarray(mesh.triangles)
    votes = (vertex_label[tri] == label).sum(1)
    faces = tri[votes >= 2]
    used, inverse = np.unique(faces, return_inverse=True)
    return np.asarray(mesh.vertices)[used], inverse.reshape(-1, 3).astype(np.int64)


def sample(image: npt.NDArray[np.uint8], x: F64, y: F64) -> F64:
    """Bilinear colours of ``image`` at pixel coordinates ``(x, y)`` (``(N,)`` each); ``(N, C)``."""
    n = len(x)
    cols = 1024
    rows = max(1, -(-n // cols))
    pad = rows * cols - n
    mx = np.r_[x, np.zeros(pad)].astype(np.float32).reshape(rows, cols)
    my = np.r_[y, np.zeros(pad)].astype(np.float32).reshape(rows, cols)
    out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.asarray(out, np.float64).reshape(rows * cols, -1)[:n]


def _texel_surface(uv: F64, faces: I64, size: int) -> tuple[I64, I64, F64]:
    """Which triangle and barycentric coordinates cover each texel (rays cast onto the flat UV mesh)."""
    flat = np.c_[uv * size, np.zeros(len(uv))].astype(np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(flat), o3d.core.Tensor(faces.astype(np.uint32)))
    ys, xs = np.mgrid[0:size, 0:size]
    origins = np.c_[xs.ravel() + 0.5, ys.ravel() + 0.5, np.ones(size * size)]
    rays = np.c_[origins, np.zeros((size * size, 2)), -np.ones(size * size)].astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    prim = hit["primitive_ids"].numpy().astype(np.int64)
    bary = hit["primitive_uvs"].numpy().astype(np.float64)
    ok = np.isfinite(hit["t_hit"].numpy())
    texel = np.flatnonzero(ok)
    return texel, prim[ok], bary[ok]


def pixels(view: View, points: F64) -> tuple[F64, F64, F64]:
    """Where world ``points (N, 3)`` land in ``view``: ``(u, v, depth)``, each ``(N,)``."""
    R, t = view.T_cam_world[:3, :3], view.T_cam_world[:3, 3]
    pc = points @ R.T + t
    z = pc[:, 2]
    u = view.K[0, 0] * pc[:, 0] / np.maximum(z, 1e-9) + view.K[0, 2]
    v = view.K[1, 1] * pc[:, 1] / np.maximum(z, 1e-9) + view.K[1, 2]
    return u, v, z


def observe(
    view: View, points: F64, normals: F64, occluders: o3d.t.geometry.RaycastingScene
) -> tuple[I64, F64, F64]:
    """Which of ``points (N, 3)`` (world, with unit ``normals``) ``view`` sees unoccluded.

    Returns:
        Their indices ``(k,)``, their bilinear colours in the photo ``(k, 3)`` and the
        cosine between their normal and the ray to the camera ``(k,)``.
    """
    R, t = view.T_cam_world[:3, :3], view.T_cam_world[:3, 3]
    centre = -R.T @ t
    to_cam = centre - points
    dist = np.linalg.norm(to_cam, axis=1)
    cos = np.abs(np.sum(normals * to_cam, axis=1)) / np.maximum(dist, 1e-12)
    u, v, z = pixels(view, points)
    h, w = view.image.shape[:2]
    cand = np.flatnonzero((z > 0) & (cos > 0.15) & (u >= 0) & (u < w - 1) & (v >= 0) & (v < h - 1))
    if len(cand):
        d = to_cam[cand] / dist[cand, None]
        rays = np.c_[np.broadcast_to(centre, (len(cand), 3)), -d].astype(np.float32)
        t_hit = occluders.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        cand = cand[t_hit >= dist[cand] - 0.004 - 0.01 * dist[cand]]
    return cand, sample(view.image, u[cand], v[cand]), cos[cand]


def bake_texture(
    vertices: F64,
    faces: I64,
    uv: F64,
    views: list[View],
    occluders: o3d.t.geometry.RaycastingScene,
    size: int,
) -> npt.NDArray[np.uint8]:
    """A ``(size, size, 3)`` RGB texture for a mesh with per-vertex ``uv`` in [0, 1].

    Texel colour = mean of the photos that see its surface point unoccluded,
    weighted by ``cos(angle)^FACING_POWER``; texels outside the charts take
    the nearest chart colour (no dark seams when mip-mapped).
    """
    texel, prim, bary = _texel_surface(uv, faces, size)
    tri = faces[prim]
    w0 = 1.0 - bary[:, 0] - bary[:, 1]
    p = (
        w0[:, None] * vertices[tri[:, 0]]
        + bary[:, :1] * vertices[tri[:, 1]]
        + bary[:, 1:] * vertices[tri[:, 2]]
    )
    e1 = vertices[tri[:, 1]] - vertices[tri[:, 0]]
    e2 = vertices[tri[:, 2]] - vertices[tri[:, 0]]
    n = np.cross(e1, e2)
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    acc = np.zeros((len(p), 3))
    wsum = np.zeros(len(p))
    for view in views:
        seen, colour, cos = observe(view, p, n, occluders)
        wt = cos**FACING_POWER
        acc[seen] += wt[:, None] * colour
        wsum[seen] += wt
    tex = np.zeros((size * size, 3), np.float64)
    filled = np.zeros(size * size, bool)
    good = wsum > 0
    tex[texel[good]] = acc[good] / wsum[good, None]
    filled[texel[good]] = True
    tex = tex.reshape(size, size, 3)
    if filled.any():
        _, (iy, ix) = ndimage.distance_transform_edt(
            ~filled.reshape(size, size), return_indices=True
        )
        tex = tex[iy, ix]
    return np.clip(np.round(tex), 0, 255).astype(np.uint8)


def texture_size(triangles: int) -> int:
    """Texture side in pixels: more triangles, more texels (256 to 1024)."""
    return int(np.clip(2 ** np.ceil(np.log2(np.sqrt(triangles) * 4)), 256, 1024))


def write_render_mesh(
    folder: Path, vertices: F64, faces: I64, uv: F64, texture: npt.NDArray[np.uint8]
) -> None:
    """``render.obj`` + ``render.mtl`` + ``texture.png`` (vertices in the part frame)."""
    folder.mkdir(parents=True, exist_ok=True)
    material = trimesh.visual.material.SimpleMaterial(
        image=Image.fromarray(texture),
        name="texture",
        diffuse=[255, 255, 255, 255],
        ambient=[255, 255, 255, 255],
    )
    # OBJ's v axis points up; image rows point down.
    uv_obj = np.c_[uv[:, 0], 1.0 - uv[:, 1]]
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv_obj, material=material)
    out = trimesh.exchange.obj.export_obj(
        mesh,
        include_texture=True,
        return_texture=True,
        mtl_name="render.mtl",
        include_normals=False,
    )
    text, files = out  # type: ignore[misc]
    (folder / "render.obj").write_text(text)
    for name, data in files.items():
        (folder / name).write_bytes(data)


def render_asset(
    vertices: F64,
    faces: I64,
    triangles: int,
    views: list[View],
    occluders: o3d.t.geometry.RaycastingScene,
) -> tuple[F64, I64, F64, npt.NDArray[np.uint8]]:
    """Decimate, unwrap and bake one part: ``(vertices, faces, uv, texture)`` in the world frame."""
    v, f = decimate(vertices, faces, triangles)
    vmap, idx, uv = xatlas.parametrize(v.astype(np.float32), f.astype(np.uint32))
    v2 = v[np.asarray(vmap, np.int64)]
    f2 = np.asarray(idx, np.int64)
    uv2 = np.asarray(uv, np.float64)
    size = texture_size(len(f2))
    tex = bake_texture(v2, f2, uv2, views, occluders, size)
    return v2, f2, uv2, tex


def grasp_mesh(
    vertices: F64, faces: I64, triangles: int, floor_z: float | None = None
) -> trimesh.Trimesh:
    """A closed, coarse solid of the part for grasp sampling and collision checks.

    The fused surface of a part is open where the scan never looked (its
    underside on the table, often a flank) and carries loose fragments, so rays
    cast inward and point-inside tests on it are unreliable. The surface is
    voxelised (:data:`GRASP_VOXELS` along its longest side); a part that rests
    on the table (``floor_z``, same frame as ``vertices``) is closed by its
    footprint; the enclosed volume is filled and marching cubes (scikit-image)
    gives a watertight surface, decimated to ``triangles`` and smoothed. Where
    the holes are too large to fill, the solid is the convex hull (down to the
    table for a resting part). ``metadata["solid"]`` says which: ``"filled"`` or
    ``"hull"``.
    """
    surface = _main_pieces(trimesh.Trimesh(vertices, faces, process=False))
    resting = floor_z is not None and surface.bounds[0][2] - floor_z < FLOOR_BAND_M
    floor = float(floor_z) if resting and floor_z is not None else None
    filled = _filled(surface, floor)
    if filled is None:
        pts = np.asarray(surface.vertices)
        if floor is not None:
            low = pts[pts[:, 2] < pts[:, 2].min() + FLOOR_BAND_M]
            pts = np.concatenate([pts, np.column_stack([low[:, :2], np.full(len(low), floor)])])
        out = trimesh.convex.convex_hull(pts)
        out.metadata["solid"] = "hull"
        return out
    solid, origin, pitch = filled
    # A slightly blurred occupancy puts the level set between voxel centres, not on a staircase.
    field = ndimage.gaussian_filter(np.pad(solid, 2).astype(np.float32), sigma=0.7)
    v, f, _, _ = measure.marching_cubes(field, level=0.5)
    v = (np.asarray(v, np.float64) - 2 + 0.5) * pitch + origin  # index -> voxel centre (m)
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(np.asarray(f, np.int32))
    )
    # open3d's quadric decimation keeps the surface closed (fast-simplification's can pinch it).
    m = m.simplify_quadric_decimation(triangles).filter_smooth_taubin(number_of_iterations=5)
    m.remove_degenerate_triangles()
    m.remove_unreferenced_vertices()
    out = trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.triangles), process=True)
    trimesh.repair.fix_normals(out, multibody=True)
    out.metadata["solid"] = "filled"
    return out


def _main_pieces(surface: trimesh.Trimesh) -> trimesh.Trimesh:
    """The surface without its loose fragments (pieces under 2% of the area)."""
    pieces = surface.split(only_watertight=False)
    if len(pieces) < 2:
        return surface
    areas = np.array([p.area for p in pieces])
    return trimesh.util.concatenate(
        [p for p, a in zip(pieces, areas, strict=True) if a >= 0.02 * areas.sum()]
    )


def _filled(
    surface: trimesh.Trimesh, floor_z: float | None
) -> tuple[npt.NDArray[np.bool_], F64, float] | None:
    """Occupancy ``(X, Y, Z)`` of the volume the surface encloses, its grid origin and pitch (m).

    None when the surface is too open for the fill to hold at least
    :data:`MIN_FILL` of its convex hull.
    """
    lo, hi = surface.bounds
    pitch = float(np.clip((hi - lo).max() / GRASP_VOXELS, 1e-3, 5e-3))
    count = int(min(4 * surface.area / (0.5 * pitch) ** 2, 400_000))
    pts = np.concatenate([surface.sample(max(count, 1)), surface.vertices])
    origin = lo - 2 * pitch
    if floor_z is not None:
        origin[2] = min(floor_z, lo[2]) - pitch
    idx = np.floor((pts - origin) / pitch).astype(np.int64)
    occ = np.zeros(tuple(idx.max(0) + 3), bool)
    occ[tuple(idx.T)] = True
    occ = np.asarray(ndimage.binary_dilation(occ), bool)  # seal gaps between samples and pinholes
    if floor_z is not None:
        k0 = int((floor_z - origin[2]) / pitch)  # the table's layer
        band = k0 + int(np.ceil((lo[2] - floor_z + FLOOR_BAND_M) / pitch))
        footprint = np.asarray(ndimage.binary_fill_holes(occ[:, :, k0:band].any(axis=2)), bool)
        occ[:, :, k0:band] |= footprint[:, :, None]
    solid = np.asarray(ndimage.binary_fill_holes(occ), bool)
    thinner = np.asarray(ndimage.binary_erosion(solid), bool)  # undo the dilation if solid remains
    if thinner.sum() >= 0.5 * solid.sum():
        solid = thinner
    labels, n = ndimage.label(solid)
    if n > 1:
        sizes = np.bincount(labels.ravel())[1:]
        solid = np.isin(labels, 1 + np.flatnonzero(sizes >= 0.1 * sizes.max()))
    hull = trimesh.convex.convex_hull(pts)
    if solid.sum() * pitch**3 < MIN_FILL * hull.volume:
        return None
    return solid, origin, pitch


def render_views(
    mesh_v: F64,
    mesh_f: I64,
    uv: F64,
    texture: npt.NDArray[np.uint8],
    K: F64,
    T_cam_world: F64,
    width: int,
    height: int,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.bool_], F64]:
    """Ray-cast render of a textured mesh from one camera (for evaluation).

    Returns:
        ``(image RGB, mask, depth)``: depth is each pixel's ray length to the mesh (metres,
        inf off it), for compositing several meshes pixel by pixel.
    """
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh_v.astype(np.float32)), o3d.core.Tensor(mesh_f.astype(np.uint32))
    )
    # Open3D casts pixel (i, j) through (i + 0.5, j + 0.5); K has OpenCV's integer centres.
    K_o3d = K + np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        o3d.core.Tensor(K_o3d), o3d.core.Tensor(T_cam_world), width, height
    )
    hit = scene.cast_rays(rays)
    ok = np.isfinite(hit["t_hit"].numpy())
    prim = hit["primitive_ids"].numpy().astype(np.int64)
    bary = hit["primitive_uvs"].numpy().astype(np.float64)
    out = np.zeros((height, width, 3), np.uint8)
    tri = mesh_f[prim[ok]]
    b = bary[ok]
    w0 = 1.0 - b[:, 0] - b[:, 1]
    t = w0[:, None] * uv[tri[:, 0]] + b[:, :1] * uv[tri[:, 1]] + b[:, 1:] * uv[tri[:, 2]]
    s = texture.shape[0]
    out[ok] = np.clip(
        np.round(sample(texture, t[:, 0] * s - 0.5, t[:, 1] * s - 0.5)), 0, 255
    ).astype(np.uint8)
    return out, ok, np.where(ok, hit["t_hit"].numpy().astype(np.float64), np.inf)
