"""Part groups, GARField-like: one hierarchy over the object points, cut by one scale.

Points are pooled into supervoxels (the leaves). Supervoxels that touch form
objects: objects join only at scale 1. Inside an object, neighbouring
supervoxels are linked by a dissimilarity ``w`` (colour difference in CIELAB
and surface creases, concave ones weighing more), and adjacent regions are
merged weakest boundary first, a boundary's ``w`` being the mean over the
supervoxel edges across it (average linkage on the adjacency graph): two
regions join at scale ``w / (1 + w)``. ``cut_scale`` 0.5 splits where ``w`` is about 1:
a CIELAB difference of :data:`COLOUR_UNIT` or a concave crease of
:data:`CREASE_UNIT_DEG`. :func:`cut` is pure and takes milliseconds, so the
app's slider can call it live; :func:`apply_edits` re-applies the user's
merge/split/rename/assign edits on top of a cut.
"""

# open3d, cv2 and fast-simplification stubs reject valid numpy arguments.
# pyright: reportCallIssue=false, reportArgumentType=false, reportReturnType=false, reportAssignmentType=false, reportGeneralTypeIssues=false

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import R2R2RError
from ..task.sections.reconstruct import PartEdit

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
SUPERVOXELS_PER_DIAGONAL = 40
COLOUR_UNIT = 45.0
CREASE_UNIT_DEG = 75.0
MIN_PART_FRACTION = 0.03
CARVE_REACH = 0.5
"""A carve's points sample the carved surface every half supervoxel
(:func:`carve_points`); a leaf is carved when most of its points lie within this
many supervoxel sizes of them."""


@dataclass(frozen=True)
class Hierarchy:
    """A binary merge tree over supervoxel leaves.

    Node ``k < leaves`` is a leaf; node ``leaves + m`` is merge ``m`` of
    ``children[m]`` at ``scale[leaves + m]`` (non-decreasing in ``m``).

    Attributes:
        leaves: Number of supervoxels.
        point_leaf: ``(N,)`` leaf of each point.
        leaf_object: ``(leaves,)`` object (connected component) of each leaf.
        children: ``(M, 2)`` the two nodes each merge joins.
        scale: ``(leaves + M,)`` scale of each node (0 for leaves).
        size: ``(leaves + M,)`` points under each node.
        xyz: ``(N, 3)`` the points, world frame, metres.
    """

    leaves: int
    point_leaf: I64
    leaf_object: I64
    children: I64
    scale: F64
    size: I64
    xyz: F64

    @property
    def centre(self) -> F64:
        """``(leaves, 3)`` mean point of each leaf, world frame, metres."""
        out = np.zeros((self.leaves, 3))
        np.add.at(out, self.point_leaf, self.xyz)
        return out / np.maximum(np.bincount(self.point_leaf, minlength=self.leaves), 1)[:, None]

    @property
    def nodes(self) -> int:
        return self.leaves + len(self.children)

    def parent(self) -> I64:
        """``(nodes,)`` parent node of each node (-1 for roots)."""
        par = np.full(self.nodes, -1, np.int64)
        for m, (a, b) in enumerate(self.children):
            par[a] = par[b] = self.leaves + m
        return par

    def leaves_under(self, node: int) -> I64:
        """Leaves below ``node``."""
        stack, out = [node], []
        while stack:
            k = stack.pop()
            if k < self.leaves:
                out.append(k)
            else:
                stack.extend(self.children[k - self.leaves].tolist())
        return np.array(sorted(out), np.int64)


def _lab(rgb: npt.ArrayLike) -> F64:
    lab = (
        cv2.cvtColor(np.asarray(rgb, np.uint8).reshape(-1, 1, 3), cv2.COLOR_RGB2LAB)
        .reshape(-1, 3)
        .astype(np.float64)
    )
    return lab * np.array([100.0 / 255.0, 1.0, 1.0]) - np.array([0.0, 128.0, 128.0])


def _merge_by_boundary(
    n: int,
    a: I64,
    b: I64,
    w: F64,
    children: list[tuple[int, int]],
    scales: list[float],
    sizes: list[int],
) -> list[int]:
    """Agglomerate adjacent regions, weakest boundary first; returns the roots left.

    A boundary's strength is the mean weight of the supervoxel edges across it
    (average linkage on the adjacency graph), so a few weak edges cannot leak
    two distinct parts together the way single linkage would.
    """
    import heapq

    nbr: list[dict[int, list[float]]] = [{} for _ in range(n)]
    for i, j, x in zip(a.tolist(), b.tolist(), w.tolist(), strict=True):
        for u, v in ((i, j), (j, i)):
            acc = nbr[u].setdefault(v, [0.0, 0.0])
            acc[0] += x
            acc[1] += 1.0
    heap = [(acc[0] / acc[1], u, v) for u in range(n) for v, acc in nbr[u].items() if u < v]
    heapq.heapify(heap)
    alive = set(range(n))
    while heap:
        mean, u, v = heapq.heappop(heap)
        if u not in alive or v not in alive:
            continue
        acc = nbr[u].get(v)
        if acc is None or abs(acc[0] / acc[1] - mean) > 1e-12:
            continue
        k = len(nbr)
        children.append((u, v))
        scales.append(max(mean / (1.0 + mean), scales[u], scales[v]))
        sizes.append(sizes[u] + sizes[v])
        merged: dict[int, list[float]] = {}
        for src in (u, v):
            for t, (sw, sc) in nbr[src].items():
                if t in (u, v):
                    continue
                m = merged.setdefault(t, [0.0, 0.0])
                m[0] += sw
                m[1] += sc
                del nbr[t][src]
        nbr.append(merged)
        nbr[u] = {}
        nbr[v] = {}
        alive -= {u, v}
        alive.add(k)
        for t, m in merged.items():
            nbr[t][k] = m
            heapq.heappush(heap, (m[0] / m[1], t, k))
    return sorted(alive)


def build_hierarchy(xyz: npt.ArrayLike, rgb: npt.ArrayLike, normal: npt.ArrayLike) -> Hierarchy:
    """The group tree of ``(N, 3)`` object points (table and background removed), metres.

    Raises:
        R2R2RError: when there are no points.
    """
    if len(xyz) == 0:
        raise R2R2RError(
            "no object points to group (step: part groups); scan the objects from closer"
        )
    xyz = np.asarray(xyz, np.float64)
    diag = float(np.linalg.norm(xyz.max(0) - xyz.min(0))) or 1.0
    sv = diag / SUPERVOXELS_PER_DIAGONAL
    keys = np.floor((xyz - xyz.min(0)) / sv).astype(np.int64)
    _, point_leaf, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    point_leaf = point_leaf.reshape(-1)
    n = len(counts)
    centre = np.zeros((n, 3))
    np.add.at(centre, point_leaf, xyz)
    centre /= counts[:, None]
    lab = np.zeros((n, 3))
    np.add.at(lab, point_leaf, _lab(rgb))
    lab /= counts[:, None]
    nrm = np.zeros((n, 3))
    np.add.at(nrm, point_leaf, np.asarray(normal, np.float64))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12

    pairs = cKDTree(centre).query_pairs(1.9 * sv, output_type="ndarray")
    a, b = (
        (pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    )
    n_obj, leaf_object = connected_components(
        coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)), directed=False
    )
    colour = np.linalg.norm(lab[a] - lab[b], axis=1) / COLOUR_UNIT
    angle = np.degrees(np.arccos(np.clip(np.sum(nrm[a] * nrm[b], axis=1), -1.0, 1.0)))
    # Concave where the normals turn towards each other along the edge (LCCP's test).
    concave = np.sum((nrm[a] - nrm[b]) * (centre[a] - centre[b]), axis=1) < 0
    crease = angle / CREASE_UNIT_DEG * np.where(concave, 1.0, 0.35)
    w = np.maximum(colour, crease) + 1e-9
    children: list[tuple[int, int]] = []
    scales = [0.0] * n
    sizes = counts.astype(np.int64).tolist()
    roots_alive = _merge_by_boundary(n, a, b, w, children, scales, sizes)
    # Objects join last, at scale 1 (a cut below 1 never joins separate objects).
    roots = sorted(roots_alive, key=lambda k: -sizes[k])
    while len(roots) > 1:
        x, y = roots.pop(0), roots.pop(0)
        children.append((x, y))
        scales.append(1.0)
        sizes.append(sizes[x] + sizes[y])
        roots.insert(0, n + len(children) - 1)
    del n_obj
    return Hierarchy(
        leaves=n,
        point_leaf=point_leaf.astype(np.int64),
        leaf_object=np.asarray(leaf_object, np.int64),
        children=np.asarray(children, np.int64).reshape(-1, 2),
        scale=np.asarray(scales, np.float64),
        size=np.asarray(sizes, np.int64),
        xyz=xyz,
    )


def cut(h: Hierarchy, scale: float) -> I64:
    """The groups at ``scale``: the nodes that are roots once merges above ``scale`` are undone.

    Returns:
        ``(G,)`` node ids, largest first. A scale of 1 gives whole objects
        (and below 1 never joins two objects); 0 gives the supervoxels.
    """
    s = min(float(scale), 1.0 - 1e-9)
    keep = np.ones(h.nodes, bool)
    for m, (a, b) in enumerate(h.children):
        if h.scale[h.leaves + m] <= s:
            keep[a] = keep[b] = False
        else:
            keep[h.leaves + m] = False
    groups = np.flatnonzero(keep)
    return groups[np.argsort(-h.size[groups], kind="stable")]


@dataclass
class PartDraft:
    """A part being assembled from groups (mutable while edits are applied)."""

    name: str
    role: str
    nodes: list[int]
    leaves: set[int] = field(default_factory=set)


def _node(token: str, h: Hierarchy) -> int:
    try:
        k = int(token.removeprefix("g"))
    except ValueError:
        k = -1
    if not 0 <= k < h.nodes:
        raise R2R2RError(
            f"task.reconstruct.part_edits names group '{token}', which the hierarchy lacks; use ids from assets/hierarchy.json"
        )
    return k


def group_id(node: int) -> str:
    """The id a node has in ``hierarchy.json`` and ``parts.json``."""
    return f"g{node}"


def parts_at(h: Hierarchy, scale: float) -> list[PartDraft]:
    """One draft per group of the cut.

    A group under :data:`MIN_PART_FRACTION` of its object is a fragment, not a
    part: it joins the kept group it is merged with first, going up the tree.
    """
    groups = cut(h, scale)
    obj_points = np.zeros(int(h.leaf_object.max()) + 1, np.int64)
    np.add.at(obj_points, h.leaf_object, h.size[: h.leaves])
    par = h.parent()
    drafts: list[PartDraft] = []
    owner: dict[int, PartDraft] = {}
    fragments: list[int] = []
    for g in groups:
        leaves = h.leaves_under(int(g))
        obj = int(h.leaf_object[leaves[0]])
        if int(h.size[g]) < MIN_PART_FRACTION * obj_points[obj]:
            fragments.append(int(g))
            continue
        d = PartDraft(name="", role="part", nodes=[int(g)], leaves=set(leaves.tolist()))
        drafts.append(d)
        owner[int(g)] = d
    if not drafts:
        # Every group is a fragment: the largest becomes a part all the same.
        g = fragments.pop(0)
        d = PartDraft(name="", role="part", nodes=[g], leaves=set(h.leaves_under(g).tolist()))
        drafts.append(d)
        owner[g] = d
    # The kept group under each node, for fragments to find their nearest part.
    below: dict[int, PartDraft] = {}
    for g, d in owner.items():
        k = g
        while k >= 0 and k not in below:
            below[k] = d
            k = int(par[k])
    for g in fragments:
        k = g
        while k >= 0 and k not in below:
            k = int(par[k])
        target = below.get(k, drafts[0])
        target.leaves.update(h.leaves_under(g).tolist())
    for i, d in enumerate(drafts):
        d.name = f"part_{i}"
    return drafts


def apply_edits(
    h: Hierarchy, drafts: list[PartDraft], edits: Sequence[PartEdit]
) -> list[PartDraft]:
    """Re-apply the user's edits, in order, to the parts of a cut.

    ``merge``: the parts holding the named groups (or the surface at its points, within
    a supervoxel of them) become one. ``split``: the
    part holding the group is split at that group (a part's own root group
    splits into its two children). ``rename``: sets the name. ``assign``:
    sets the role (``table``/``background`` parts get no meshes). ``carve``:
    the leaves most of whose points lie within :data:`CARVE_REACH` supervoxels
    of the edit's points become a new part, taken out of the parts that held them.

    Raises:
        R2R2RError: for an unknown group id or an edit missing its name/role.
    """
    parts = [PartDraft(d.name, d.role, list(d.nodes), set(d.leaves)) for d in drafts]

    def holder(node: int) -> PartDraft:
        leaves = set(h.leaves_under(node).tolist())
        best = max(parts, key=lambda p: len(p.leaves & leaves))
        if not best.leaves & leaves:
            raise R2R2RError(
                f"group '{group_id(node)}' is in no part at this cut scale; edit another group"
            )
        return best

    for e in edits:
        if e.op == "carve":
            inside = carved_leaves(h, np.asarray(e.points, np.float64))
            if not inside:
                continue
            for p in parts:
                p.leaves -= inside
            parts = [p for p in parts if p.leaves]
            parts.append(PartDraft(e.name or "carved", "part", _cover(h, inside), inside))
            continue
        nodes = [_node(t, h) for t in e.groups]
        if e.op == "merge":
            targets: list[PartDraft] = []
            for k in nodes:
                p = holder(k)
                if p not in targets:
                    targets.append(p)
            for leaf in _leaves_at(h, np.asarray(e.points, np.float64)):
                p = next((q for q in parts if leaf in q.leaves), None)
                if p is not None and p not in targets:
                    targets.append(p)
            if not targets:
                continue
            first = targets[0]
            for p in targets[1:]:
                first.leaves |= p.leaves
                first.nodes += p.nodes
                parts.remove(p)
            if e.name:
                first.name = e.name
        elif e.op == "split":
            k = nodes[0]
            p = holder(k)
            inside = set(h.leaves_under(k).tolist()) & p.leaves
            if inside == p.leaves and k >= h.leaves:
                a, _b = (int(c) for c in h.children[k - h.leaves])
                inside = set(h.leaves_under(a).tolist()) & p.leaves
                k = a
            rest = p.leaves - inside
            if not rest or not inside:
                continue
            p.leaves = rest
            parts.insert(
                parts.index(p) + 1, PartDraft(e.name or f"{p.name}_split", p.role, [k], inside)
            )
        elif e.op == "rename":
            if not e.name:
                raise R2R2RError("a 'rename' part edit needs a name; add one")
            holder(nodes[0]).name = e.name
        else:
            if e.role is None:
                raise R2R2RError(
                    "an 'assign' part edit needs a role (part, table or background); add one"
                )
            for k in nodes:
                holder(k).role = e.role
    return parts


def _leaves_at(h: Hierarchy, points: F64) -> list[int]:
    """The leaf of the surface point nearest each of ``(K, 3)`` points, where within a supervoxel."""
    if len(points) == 0 or h.leaves == 0:
        return []
    d, i = cKDTree(h.xyz).query(points.reshape(-1, 3))
    reach = leaf_spacing(h)
    return [int(h.point_leaf[k]) for k, dk in zip(i, d, strict=True) if dk <= reach]


def place_points(h: Hierarchy, leaves: Collection[int], count: int = 3) -> F64:
    """``(<=count, 3)`` surface points, world, metres, that name a part by places: the point
    nearest the centre of each of its ``count`` largest leaves (inside it, away from its edges)."""
    chosen = sorted(leaves, key=lambda k: -int(h.size[k]))[:count]
    centre = h.centre
    out = []
    for k in chosen:
        pts = h.xyz[h.point_leaf == k]
        if len(pts):
            out.append(pts[np.argmin(np.linalg.norm(pts - centre[k], axis=1))])
    return np.asarray(out, np.float64).reshape(-1, 3)


def _cover(h: Hierarchy, leaves: set[int]) -> list[int]:
    """The highest nodes whose leaves all lie in ``leaves`` (their union is ``leaves``)."""
    full = np.zeros(h.nodes, bool)
    full[list(leaves)] = True
    for m, (a, b) in enumerate(h.children):
        full[h.leaves + m] = full[a] and full[b]
    par = h.parent()
    top = full & ~np.where(par >= 0, full[np.maximum(par, 0)], False)
    return np.flatnonzero(top).tolist()


def leaf_spacing(h: Hierarchy) -> float:
    """The supervoxel size, metres: the median distance from a leaf's centre to its nearest."""
    if h.leaves < 2:
        return 0.0
    d, _ = cKDTree(h.centre).query(h.centre, k=2)
    return float(np.median(d[:, 1]))


def carve_points(h: Hierarchy, leaves: Collection[int]) -> F64:
    """``(K, 3)`` points that sample the surface of ``leaves`` every half supervoxel, world, metres."""
    pts = h.xyz[np.isin(h.point_leaf, list(leaves))]
    if len(pts) == 0:
        return np.zeros((0, 3))
    cell = max(leaf_spacing(h) / 2, 1e-6)
    _, first = np.unique(np.floor(pts / cell).astype(np.int64), axis=0, return_index=True)
    return pts[np.sort(first)]


def carved_leaves(h: Hierarchy, points: F64) -> set[int]:
    """The leaves most of whose points lie within :data:`CARVE_REACH` supervoxels of ``(K, 3)`` points."""
    if len(points) == 0 or h.leaves == 0:
        return set()
    d, _ = cKDTree(np.asarray(points, np.float64).reshape(-1, 3)).query(h.xyz)
    near = np.bincount(h.point_leaf, weights=d <= CARVE_REACH * leaf_spacing(h), minlength=h.leaves)
    return set(np.flatnonzero(near > 0.5 * np.bincount(h.point_leaf, minlength=h.leaves)).tolist())


def part_labels(h: Hierarchy, parts: Sequence[PartDraft]) -> I64:
    """``(N,)`` index into ``parts`` of each point (-1 where its part is table/background)."""
    leaf_part = np.full(h.leaves, -1, np.int64)
    for i, p in enumerate(parts):
        if p.role == "part":
            leaf_part[list(p.leaves)] = i
    return leaf_part[h.point_leaf]


def hierarchy_json(h: Hierarchy, cut_scale: float) -> dict[str, object]:
    """The ``hierarchy.json`` document (see docs/formats.md)."""
    par = h.parent()
    groups = []
    for k in range(h.nodes):
        kids = [] if k < h.leaves else [group_id(int(c)) for c in h.children[k - h.leaves]]
        groups.append(
            {
                "id": group_id(k),
                "parent": group_id(int(par[k])) if par[k] >= 0 else None,
                "scale": round(float(h.scale[k]), 6),
                "points": int(h.size[k]),
                "children": kids,
            }
        )
    return {"groups": groups, "cut_scale": cut_scale}


def load_hierarchy(assets: Path) -> Hierarchy:
    """Rebuild the :class:`Hierarchy` from ``hierarchy.json`` and ``points.npz`` (for the app's live cut).

    Raises:
        R2R2RError: when the files are missing or do not describe a merge tree.
    """
    import json

    try:
        doc = json.loads((assets / "hierarchy.json").read_text())
        with np.load(assets / "points.npz") as f:
            group = np.asarray(f["group"], np.int64)
            xyz = np.asarray(f["xyz"], np.float64)
    except (OSError, KeyError, ValueError) as exc:
        raise R2R2RError(
            f"cannot read the part hierarchy in {assets} ({exc}); run 'r2r2r reconstruct' again"
        ) from None
    nodes = doc["groups"]
    index = {g["id"]: k for k, g in enumerate(nodes)}
    leaves = sum(1 for g in nodes if not g["children"])
    if any(bool(g["children"]) != (k >= leaves) for k, g in enumerate(nodes)):
        raise R2R2RError(
            f"{assets / 'hierarchy.json'} is not a merge tree; run 'r2r2r reconstruct' again"
        )
    children = np.array(
        [[index[c] for c in g["children"]] for g in nodes[leaves:]], np.int64
    ).reshape(-1, 2)
    scale = np.array([g["scale"] for g in nodes], np.float64)
    size = np.array([g["points"] for g in nodes], np.int64)
    # A leaf's object: its highest ancestor below scale 1.
    obj_root = np.arange(len(nodes))
    for m, (a, b) in enumerate(children):
        k = leaves + m
        if scale[k] < 1.0:
            obj_root[a] = obj_root[b] = k
    for k in range(len(nodes) - 1, -1, -1):
        obj_root[k] = obj_root[obj_root[k]] if obj_root[k] != k else k
    _, leaf_object = np.unique(obj_root[:leaves], return_inverse=True)
    return Hierarchy(
        leaves=leaves,
        point_leaf=group[group >= 0],
        leaf_object=leaf_object.reshape(-1).astype(np.int64),
        children=children,
        scale=scale,
        size=size,
        xyz=xyz[group >= 0],
    )
