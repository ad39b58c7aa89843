"""Render-time level of detail: decimated copies of meshes, cached on disk.

Rasterising on a CPU (Mesa llvmpipe) costs roughly in proportion to the triangles drawn:
the Panda as shipped has 137k triangles (~32 ms a frame at 224x224), decimated to ~23k it
takes ~7 ms. The renderer therefore draws decimated copies. Originals are never touched: a
copy lives under a cache folder, named by the sha256 of the source file's bytes and the
target, so a changed source or budget makes a new copy and a stale one is never reused.

Decimation is fast-simplification's quadric collapse. Textured meshes keep their texture:
UV seams (vertices split by texture coordinate) are open borders that are preserved, and
every kept vertex gets the UV of the closest point on the original faces that collapsed
into it (those faces all lie in one UV chart).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import fast_simplification
import numpy as np
import numpy.typing as npt
import trimesh

LOD_VERSION = 1
"""Bump to invalidate every cached copy when the decimation itself changes."""

MIN_FACES = 64
"""Meshes at or below this many triangles are used as they are."""


def allocate_budget(
    face_counts: Sequence[int], budget: int, *, min_faces: int = MIN_FACES
) -> list[int]:
    """Split a triangle budget over meshes in proportion to their size.

    Args:
        face_counts: Triangles of each mesh.
        budget: Triangles wanted in all.
        min_faces: No mesh is cut below this (nor grown: small meshes stay whole).

    Returns:
        Target triangles per mesh, each ``<=`` its count; the count itself means "keep".
    """
    counts = np.asarray(face_counts, dtype=np.int64)
    total = int(counts.sum())
    if total <= budget or total == 0:
        return [int(c) for c in counts]
    scale = budget / total
    return [int(min(c, max(min_faces, round(c * scale)))) for c in counts]


def decimate(
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    target_faces: int,
    *,
    uv: npt.ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Quadric-decimate a triangle mesh to about ``target_faces`` triangles.

    Args:
        vertices: ``(N, 3)`` positions.
        faces: ``(F, 3)`` vertex indices.
        target_faces: Triangles wanted; a mesh already at or below it is returned as is.
        uv: Optional ``(N, 2)`` texture coordinates (vertices split along UV seams).

    Returns:
        ``(vertices (N', 3) float64, faces (F', 3) int64, uv (N', 2) float64 or None)``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tex = None if uv is None else np.asarray(uv, dtype=np.float64)
    if len(f) <= max(target_faces, 4):
        return v, f, tex
    f32 = f.astype(np.int32)
    if tex is None:
        res = fast_simplification.simplify(v, f32, target_count=int(target_faces))
        return np.asarray(res[0], np.float64), np.asarray(res[1], np.int64), None
    res = fast_simplification.simplify(
        v, f32, target_count=int(target_faces), return_collapses=True, preserve_border=True
    )
    collapses = np.asarray(res[-1])  # with return_collapses: (points, faces, collapses)
    out_v, out_f, mapping = fast_simplification.replay_simplification(
        v.astype(np.float32), f32, collapses
    )
    out_v = np.asarray(out_v, np.float64)
    return out_v, np.asarray(out_f, np.int64), _transfer_uv(v, f, tex, out_v, np.asarray(mapping))


def _transfer_uv(
    v: np.ndarray, f: np.ndarray, uv: np.ndarray, out_v: np.ndarray, mapping: np.ndarray
) -> np.ndarray:
    """UV of each kept vertex: closest point on the original faces of its collapsed cluster."""
    face_cluster = mapping[f]  # (F, 3): the kept vertex each corner went to
    pair_out = face_cluster.ravel()
    pair_face = np.repeat(np.arange(len(f)), 3)
    keep = pair_out >= 0
    pairs = np.unique(np.stack([pair_out[keep], pair_face[keep]], axis=1), axis=0)
    tris = v[f[pairs[:, 1]]]
    points = out_v[pairs[:, 0]]
    closest = trimesh.triangles.closest_point(tris, points)
    dist = np.linalg.norm(closest - points, axis=1)
    order = np.lexsort((dist, pairs[:, 0]))
    first = order[np.r_[True, pairs[order[1:], 0] != pairs[order[:-1], 0]]]
    bary = trimesh.triangles.points_to_barycentric(tris[first], closest[first])
    out_uv = np.zeros((len(out_v), 2))
    out_uv[pairs[first, 0]] = np.einsum("nk,nkd->nd", bary, uv[f[pairs[first, 1]]])
    return out_uv


def _load(source: Path) -> trimesh.Trimesh:
    loaded = trimesh.load(source, force="mesh", process=False)
    assert isinstance(loaded, trimesh.Trimesh)
    return loaded


def _uv_of(mesh: trimesh.Trimesh) -> np.ndarray | None:
    visual = mesh.visual
    uv = getattr(visual, "uv", None) if isinstance(visual, trimesh.visual.TextureVisuals) else None
    return None if uv is None or len(uv) != len(mesh.vertices) else np.asarray(uv, np.float64)


def face_count(source: Path) -> int:
    """Triangles in a mesh file."""
    return len(_load(Path(source)).faces)


def _cache_name(source: Path, target_faces: int) -> str:
    h = hashlib.sha256(f"lod{LOD_VERSION}:{target_faces}:".encode())
    h.update(Path(source).read_bytes())
    return f"{Path(source).stem}-{h.hexdigest()[:16]}.obj"


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def lod_mesh(source: Path, target_faces: int, cache_dir: Path) -> Path:
    """A decimated copy of a mesh file, made once and cached.

    Args:
        source: An OBJ or STL file (left untouched).
        target_faces: Triangles wanted.
        cache_dir: Folder for the copies (created when missing).

    Returns:
        Path of an OBJ with about ``target_faces`` triangles (texture coordinates kept, no
        material library), or ``source`` itself when it is already small enough.
    """
    source = Path(source)
    mesh = _load(source)
    if len(mesh.faces) <= target_faces:
        return source
    cache_dir = Path(cache_dir)
    out = cache_dir / _cache_name(source, target_faces)
    if out.is_file():
        return out
    uv = _uv_of(mesh)
    if uv is None:
        # No texture: vertices split only for per-face normals are one vertex.
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
    else:
        mesh.merge_vertices(merge_norm=True)
        uv = _uv_of(mesh)
    v, f, new_uv = decimate(mesh.vertices, mesh.faces, target_faces, uv=uv)
    cache_dir.mkdir(parents=True, exist_ok=True)
    _write_atomic(out, _obj_text(v, f, new_uv))
    return out


def _obj_text(v: np.ndarray, f: np.ndarray, uv: np.ndarray | None) -> str:
    visual = None
    if uv is not None:
        visual = trimesh.visual.TextureVisuals(uv=uv)
    mesh = trimesh.Trimesh(v, f, visual=visual, process=False)
    text = trimesh.exchange.obj.export_obj(
        mesh,
        include_normals=False,
        include_color=False,
        include_texture=uv is not None,
        write_texture=False,
    )
    # The copy carries no material library: MuJoCo takes materials from the model.
    return "\n".join(
        line for line in str(text).splitlines() if not line.startswith(("mtllib", "usemtl"))
    )


def user_cache_dir() -> Path:
    """Where robot LOD copies live, shared by every task: ``$R2R2R_CACHE_DIR`` or ``~/.cache/r2r2r``.

    A robot's meshes are the same in every task, so their copies are made once per machine;
    a part's copies live in its task's ``cache/lod/``.
    """
    env = os.environ.get("R2R2R_CACHE_DIR")
    base = (
        Path(env)
        if env
        else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "r2r2r"
    )
    return base / "lod"


def _visual_meshes(mjcf: Path) -> dict[str, Path]:
    """Mesh name -> file of every mesh a visual (non-colliding) geom of the MJCF draws."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(mjcf))
    meshdir = Path(spec.modelfiledir) / (spec.meshdir or "")
    drawn = {
        g.meshname
        for g in spec.geoms
        if g.type == mujoco.mjtGeom.mjGEOM_MESH
        and g.contype == 0
        and g.conaffinity == 0
        and g.group != 3
    }
    return {m.name: (meshdir / m.file).resolve() for m in spec.meshes if m.name in drawn and m.file}


def robot_lod(mjcf: Path, budget: int, cache_dir: Path) -> tuple[tuple[str, str], ...]:
    """Decimated copies of a robot's visual meshes, ``budget`` triangles over all of them.

    Args:
        mjcf: The robot's MJCF (left untouched).
        budget: Triangles wanted over all visual meshes.
        cache_dir: Folder for the copies.

    Returns:
        ``(mesh name, file)`` for every visual mesh, the file a cached copy (or the
        original where the mesh is already small).
    """
    mjcf = Path(mjcf).resolve()
    meshes = _visual_meshes(mjcf)
    h = hashlib.sha256(f"robot-lod{LOD_VERSION}:{budget}:".encode())
    h.update(mjcf.read_bytes())
    for name, path in sorted(meshes.items()):
        st = path.stat()
        h.update(f"{name}:{path}:{st.st_size}:{st.st_mtime_ns}".encode())
    index = Path(cache_dir) / f"robot-{mjcf.stem}-{h.hexdigest()[:16]}.json"
    if index.is_file():
        table = {str(k): str(v) for k, v in json.loads(index.read_text()).items()}
        if all(Path(p).is_file() for p in table.values()):
            return tuple(sorted(table.items()))
    names = sorted(meshes)
    targets = allocate_budget([face_count(meshes[n]) for n in names], budget)
    table = {n: str(lod_mesh(meshes[n], t, cache_dir)) for n, t in zip(names, targets, strict=True)}
    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    _write_atomic(index, json.dumps(table, indent=1, sort_keys=True))
    return tuple(sorted(table.items()))
