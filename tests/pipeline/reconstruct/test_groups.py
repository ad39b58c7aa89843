"""The part hierarchy: objects split by gaps, parts by colour, edits re-applied."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import R2R2RError
from pipeline.reconstruct.groups import (
    apply_edits,
    build_hierarchy,
    carve_points,
    cut,
    group_id,
    part_labels,
    parts_at,
    place_points,
)
from pipeline.task.sections.reconstruct import PartEdit


def _box(centre, size, n, rgb, seed=0):
    rng = np.random.default_rng(seed)
    face = rng.integers(0, 6, n)
    p = rng.uniform(-0.5, 0.5, (n, 3))
    axis, sign = face // 2, np.where(face % 2, 0.5, -0.5)
    p[np.arange(n), axis] = sign
    normal = np.zeros((n, 3))
    normal[np.arange(n), axis] = np.sign(sign)
    return p * size + centre, np.tile(np.asarray(rgb, np.uint8), (n, 1)), normal


def _scene():
    a = _box([0, 0, 0.05], 0.1, 6000, [200, 40, 40])
    b = _box([0.3, 0, 0.05], 0.1, 6000, [40, 40, 200], seed=1)
    return tuple(np.concatenate(x) for x in zip(a, b, strict=True))


def test_separate_objects_split_only_by_gaps():
    xyz, rgb, n = _scene()
    h = build_hierarchy(xyz, rgb, n)
    assert len(cut(h, 1.0)) == 2
    labels = part_labels(h, parts_at(h, 1.0))
    left = xyz[:, 0] < 0.15
    assert len(set(labels[left])) == 1 and len(set(labels[~left])) == 1
    assert labels[left][0] != labels[~left][0]


def test_colour_boundary_is_a_part_at_mid_scale_not_at_high_scale():
    xyz, rgb, n = _box([0, 0, 0.05], 0.1, 8000, [200, 200, 200])
    top = xyz[:, 2] > 0.07
    rgb[top] = [30, 90, 30]
    h = build_hierarchy(xyz, rgb, n)
    parts = parts_at(h, 0.5)
    assert len(parts) == 2
    labels = part_labels(h, parts)
    # Supervoxels straddling the colour edge go to one side: allow that sliver.
    top_label = np.bincount(labels[top]).argmax()
    assert np.mean(labels[top] == top_label) > 0.9 and np.mean(labels[~top] != top_label) > 0.9
    assert len(parts_at(h, 0.99)) == 1


@functools.cache
def _small_hierarchy():
    xyz, rgb, n = _scene()
    return build_hierarchy(xyz[::6], rgb[::6], n[::6])


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=6))
def test_coarser_scale_never_gives_more_groups(scales):
    h = _small_hierarchy()
    counts = [len(cut(h, s)) for s in sorted(scales)]
    assert counts == sorted(counts, reverse=True)


def test_edits_merge_rename_assign_split():
    xyz, rgb, n = _scene()
    h = build_hierarchy(xyz, rgb, n)
    parts = parts_at(h, 1.0)
    a, b = (group_id(p.nodes[0]) for p in parts)
    merged = apply_edits(h, parts, [PartEdit(op="merge", groups=[a, b], name="both")])
    assert [p.name for p in merged] == ["both"]
    split = apply_edits(h, merged, [PartEdit(op="split", groups=[b])])
    assert len(split) == 2
    renamed = apply_edits(h, parts, [PartEdit(op="rename", groups=[b], name="blue")])
    assert "blue" in [p.name for p in renamed]
    assigned = apply_edits(h, parts, [PartEdit(op="assign", groups=[a], role="background")])
    assert sum(p.role == "part" for p in assigned) == 1
    assert (part_labels(h, assigned) == -1).sum() > 0
    with pytest.raises(R2R2RError, match="g999999"):
        apply_edits(h, parts, [PartEdit(op="rename", groups=["g999999"], name="x")])


def test_hierarchy_round_trips_through_its_files(tmp_path):
    import json

    from pipeline.reconstruct.groups import hierarchy_json, load_hierarchy

    xyz, rgb, n = _scene()
    h = build_hierarchy(xyz, rgb, n)
    (tmp_path / "hierarchy.json").write_text(json.dumps(hierarchy_json(h, 0.5)))
    np.savez(
        tmp_path / "points.npz",
        group=np.r_[h.point_leaf, [-1, -1]].astype(np.int32),
        xyz=np.r_[xyz, [[9.0, 9.0, 9.0], [9.0, 9.0, 9.0]]].astype(np.float32),
    )
    back = load_hierarchy(tmp_path)
    assert np.allclose(back.centre, h.centre, atol=1e-6)
    assert np.array_equal(back.point_leaf, h.point_leaf)
    for s in (0.2, 0.5, 1.0):
        assert np.array_equal(cut(back, s), cut(h, s))
    assert [sorted(p.leaves) for p in parts_at(back, 1.0)] == [
        sorted(p.leaves) for p in parts_at(h, 1.0)
    ]


def test_carve_takes_a_place_out_of_its_part_and_survives_a_new_hierarchy():
    """A carve names places, not group ids: a re-run of reconstruct (other points, other ids)
    carves the same surface."""
    xyz, rgb, n = _box([0, 0, 0.05], 0.1, 40000, [200, 200, 200])
    h = build_hierarchy(xyz, rgb, n)
    front = np.flatnonzero(h.centre[:, 0] > 0.045)  # the +x face, one colour with the rest
    points = carve_points(h, front)
    edit = PartEdit(op="carve", points=[tuple(c) for c in points], name="door")
    parts = apply_edits(h, parts_at(h, 0.5), [edit])
    assert [p.name for p in parts][-1] == "door" and len(parts) == 2
    labels = part_labels(h, parts)
    on_face = xyz[:, 0] > 0.049
    assert np.mean(labels[on_face] == 1) > 0.95 and np.mean(labels[xyz[:, 0] < 0.03] == 0) > 0.99
    door = parts[-1]
    assert set().union(*(h.leaves_under(k).tolist() for k in door.nodes)) == door.leaves

    # Another scan of the same box: resampled points, the world a fifth of a supervoxel off
    # (a re-run's table frame), a shifted supervoxel grid, new ids.
    xyz2, rgb2, n2 = _box([0.0006, -0.0006, 0.05], 0.1, 36000, [200, 200, 200], seed=5)
    h2 = build_hierarchy(xyz2, rgb2, n2)
    labels2 = part_labels(h2, apply_edits(h2, parts_at(h2, 0.5), [edit]))
    assert np.mean(labels2[xyz2[:, 0] > 0.0505] == 1) > 0.9
    assert np.mean(labels2[xyz2[:, 0] < 0.03] == 0) > 0.99


def test_an_edit_without_what_it_edits_is_refused():
    with pytest.raises(ValueError, match="needs points"):
        PartEdit(op="carve")
    with pytest.raises(ValueError, match="needs groups or points"):
        PartEdit(op="merge", name="x")
    with pytest.raises(ValueError, match="at least one group"):
        PartEdit(op="rename", name="x")


def _two_tone_box(n: int, seed: int, shift: float = 0.0):
    xyz, rgb, normal = _box([shift, -shift, 0.05], 0.1, n, [200, 200, 200], seed=seed)
    rgb[xyz[:, 2] > 0.07] = [30, 90, 30]
    return build_hierarchy(xyz, rgb, normal)


def test_a_merge_by_places_joins_the_parts_there_and_survives_a_new_hierarchy():
    """The merge ``split_by_motion`` writes names places: the parts holding them become one,
    in this scan and in another one of the same object (other points, other ids)."""
    h = _two_tone_box(8000, 0)
    parts = parts_at(h, 0.5)
    assert len(parts) == 2
    points = np.concatenate([place_points(h, p.leaves) for p in parts])
    assert len(points) == 6
    edit = PartEdit(op="merge", points=[(float(x), float(y), float(z)) for x, y, z in points])
    (merged,) = apply_edits(h, parts, [edit])
    assert merged.leaves == parts[0].leaves | parts[1].leaves
    h2 = _two_tone_box(7000, 4, shift=0.0006)
    assert len(parts_at(h2, 0.5)) == 2
    assert len(apply_edits(h2, parts_at(h2, 0.5), [edit])) == 1
    # Places off every surface name nothing, and the parts stay as they were.
    far = PartEdit(op="merge", points=[(1.0, 1.0, 1.0)])
    assert len(apply_edits(h, parts, [far])) == 2
