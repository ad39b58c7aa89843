"""Render-time LOD: budgets, decimation that keeps textures, and the on-disk cache."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.render import allocate_budget, decimate, lod_mesh, robot_lod
from pipeline.render._robot import robot_visual
from pipeline.render.lod import MIN_FACES, face_count
from pipeline.task.sections import RobotSettings


def _bumpy_grid(n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    z = 0.05 * np.sin(6 * x) * np.cos(5 * y)
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = (
        idx[:-1, :-1].ravel(),
        idx[:-1, 1:].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
    )
    return v, np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


@given(st.lists(st.integers(0, 50_000), min_size=1, max_size=40), st.integers(100, 200_000))
def test_budget_never_grows_a_mesh_and_meets_the_budget(counts: list[int], budget: int) -> None:
    out = allocate_budget(counts, budget)
    assert len(out) == len(counts)
    assert all(o <= c for o, c in zip(out, counts, strict=True))
    if sum(counts) <= budget:
        assert out == counts
    else:
        # Only the floor of MIN_FACES per mesh (and rounding) may push it over.
        assert sum(out) <= budget + len(counts) * (MIN_FACES + 1)
        assert all(o >= min(c, MIN_FACES) for o, c in zip(out, counts, strict=True))


@settings(deadline=None, max_examples=10)
@given(st.integers(600, 3000))
def test_decimate_reaches_target_and_keeps_uv_on_the_surface(target: int) -> None:
    v, f = _bumpy_grid()
    out_v, out_f, out_uv = decimate(v, f, target, uv=v[:, :2])
    assert out_uv is not None
    assert len(out_f) <= target
    assert len(out_f) >= 0.8 * target
    assert out_f.max() < len(out_v)
    # UVs were x, y of the original surface: a kept vertex gets the UV of the surface point
    # nearest to it, off by no more than it moved off the surface (a few grid cells at most).
    err = np.abs(out_uv - out_v[:, :2])
    assert err.max() < 0.05 and err.mean() < 0.01


def test_decimate_leaves_small_meshes_alone() -> None:
    v, f = _bumpy_grid(8)
    out_v, out_f, uv = decimate(v, f, 10_000)
    assert out_f is f or np.array_equal(out_f, f)
    assert np.array_equal(out_v, v) and uv is None


def test_lod_mesh_is_cached_and_the_original_untouched(tmp_path: Path) -> None:
    v, f = _bumpy_grid()
    src = tmp_path / "grid.obj"
    trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=v[:, :2])).export(src)
    before = hashlib.sha256(src.read_bytes()).hexdigest()
    out = lod_mesh(src, 1000, tmp_path / "cache")
    assert out != src and out.parent == tmp_path / "cache"
    assert face_count(out) <= 1000
    loaded = trimesh.load(out, force="mesh", process=False)
    assert isinstance(loaded.visual, trimesh.visual.TextureVisuals) and loaded.visual.uv is not None
    stamp = out.stat().st_mtime_ns
    assert lod_mesh(src, 1000, tmp_path / "cache") == out
    assert out.stat().st_mtime_ns == stamp
    assert hashlib.sha256(src.read_bytes()).hexdigest() == before
    # Another budget is another copy; a small enough mesh is used as it is.
    assert lod_mesh(src, 2000, tmp_path / "cache") != out
    assert lod_mesh(src, 10**6, tmp_path / "cache") == src


def test_robot_lod_cuts_the_panda_to_its_budget(tmp_path: Path) -> None:
    robot = robot_visual(RobotSettings(name="panda"))
    table = robot_lod(robot.mjcf, 24_000, tmp_path)
    assert len(table) > 50
    total = sum(face_count(Path(p)) for _, p in table)
    assert 15_000 < total < 30_000
    assert all(Path(p).is_file() for _, p in table)
    assert robot_lod(robot.mjcf, 24_000, tmp_path) == table
