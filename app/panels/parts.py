"""Scan and parts: the reconstruction, its part groups, the part edits and the metric scale.

Shows ``assets/points.npz`` (coloured by group or by photo colour), the part
meshes, the scan cameras and the table frame. Clicking a point picks its
group (shift-click adds to the selection); the buttons turn the selection
into ``task.reconstruct.part_edits``. Two picked points and a typed distance
set ``task.reconstruct.scale``.
"""

from __future__ import annotations

import html
from typing import Any, Literal

import numpy as np
import viser

from pipeline.geometry.poses import invert, transform_points
from pipeline.task.sections import PartEdit, ScaleHint

from .._scene import nearest_point_on_ray, part_mesh
from ..artifacts import (
    PartInfo,
    Points,
    colour,
    load_cameras,
    load_parts,
    load_points,
    load_table,
)
from ..jobs import pipeline_function, stage_function
from ..state import ArtifactChange, TaskChange
from ._base import Panel, StageControls, stage_runner

PickMode = Literal["group", "a", "b"]


def group_colours(group: np.ndarray, parts: list[PartInfo]) -> np.ndarray:
    """(N, 3) uint8: each point in the colour of the part owning its group (grey: table/background)."""
    owner: dict[int, int] = {}
    for part in parts:
        for g in part.groups:
            try:
                owner[int(g)] = part.index if part.role == "part" else -1
            except ValueError:
                continue
    lut_keys = np.array(sorted(owner), dtype=np.int64)
    out = np.empty((len(group), 3), np.uint8)
    out[:] = colour(-1)
    if len(lut_keys):
        pos = np.searchsorted(lut_keys, group)
        pos = np.clip(pos, 0, len(lut_keys) - 1)
        hit = lut_keys[pos] == group
        idx = np.array([owner[int(k)] for k in lut_keys])[pos]
        for i in np.unique(idx[hit]):
            out[hit & (idx == i)] = colour(int(i))
    else:
        for g in np.unique(group):
            out[group == g] = colour(int(g))
    return out


class Groups:
    """Point groups at a cut of ``pipeline.reconstruct``'s hierarchy (leaf groups when it cannot be loaded).

    ``points.npz`` gives each point its leaf group; the hierarchy says which
    group holds that leaf at a given cut scale, which is what a click picks
    and what part edits name (``g<node>``, as in ``hierarchy.json``).
    """

    def __init__(self, ws: Any, points: Points) -> None:
        self.points = points
        self.h: Any = None
        found = pipeline_function("reconstruct", "load_hierarchy")
        if found.fn is not None:
            try:
                self.h = found.fn(ws.assets_dir)
            except Exception:  # an older or foreign hierarchy.json: fall back to leaf groups
                self.h = None

    def node_at(self, leaf: int, scale: float) -> int:
        """The group holding ``leaf`` at ``scale``."""
        if self.h is None or leaf < 0:
            return leaf
        from pipeline.reconstruct import cut

        for node in cut(self.h, scale):
            if leaf in set(self.h.leaves_under(int(node)).tolist()):
                return int(node)
        return leaf

    def mask(self, nodes: list[int]) -> np.ndarray:
        """Which points lie under the given groups."""
        if self.h is None:
            return np.isin(self.points.group, nodes)
        leaves = np.concatenate(
            [self.h.leaves_under(n) for n in nodes if n >= 0] or [np.zeros(0, np.int64)]
        )
        return np.isin(self.points.group, leaves)

    def labels(self, scale: float, edits: list[PartEdit]) -> np.ndarray | None:
        """Part index per point at ``scale`` with the edits applied (-1: table/background), or None."""
        if self.h is None:
            return None
        from pipeline.reconstruct import apply_edits, part_labels, parts_at

        drafts = apply_edits(self.h, parts_at(self.h, scale), edits)
        labels = np.asarray(part_labels(self.h, drafts), np.int64)
        group = self.points.group
        if len(labels) == len(group):
            return labels
        # The hierarchy covers the object points only (group >= 0); the rest is table/background.
        inside = group >= 0
        if int(inside.sum()) != len(labels):
            return None
        out = np.full(len(group), -1, np.int64)
        out[inside] = labels
        return out


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def world_to_sfm(p_world: np.ndarray, table: dict[str, Any] | None) -> np.ndarray:
    """A world point back in reconstruction (SfM) units.

    ``table.json`` stores the similarity as a rotation-and-translation pose plus
    ``scale``: ``p_world = scale * R p_sfm + t``, so ``p_sfm = R^T (p_world - t) / scale``.
    """
    if not table:
        return p_world
    T = np.asarray(table.get("T_world_sfm", [1, 0, 0, 0, 0, 0, 0]), dtype=np.float64)
    scale = float(table.get("scale", 1.0)) or 1.0
    return transform_points(invert(T), p_world[None])[0] / scale


class PartsPanel(Panel):
    name = "parts"
    label = "Parts"
    view = "scan"

    def build(self) -> None:
        gui = self.gui
        self.controls = StageControls(
            self,
            "reconstruct",
            stage_runner(self, "reconstruct", lambda: stage_function("reconstruct")),
        )
        self.points: Points | None = None
        self.parts: list[PartInfo] = []
        self.selected: list[int] = []
        self.mode: PickMode = "group"
        self.point_a: np.ndarray | None = None
        self.point_b: np.ndarray | None = None
        self.cloud: viser.PointCloudHandle | None = None
        self.info = gui.add_markdown("")
        with gui.add_folder("Display"):
            self.colour_by = gui.add_dropdown("Colour", ("parts", "photo"), initial_value="parts")
            self.show_meshes = gui.add_checkbox("Part meshes", True)
            self.show_cameras = gui.add_checkbox("Scan cameras", True)
            self.point_size = gui.add_slider("Point size (mm)", 1.0, 10.0, 0.5, 3.0)
        with gui.add_folder("Hierarchy"):
            task = self.state.task
            self.cut = gui.add_slider(
                "Cut scale", 0.0, 1.0, 0.01, float(task.reconstruct.cut_scale)
            )
            self.cut_info = gui.add_markdown("")
        with gui.add_folder("Edit parts"):
            self.selection = gui.add_markdown("Click a point to pick its group (shift-click: add).")
            self.new_name = gui.add_text("Name", "")
            with gui.add_folder(None):
                self.rename_button = gui.add_button("Rename")
                self.merge_button = gui.add_button("Merge")
                self.split_button = gui.add_button("Split")
            with gui.add_folder(None):
                self.table_button = gui.add_button("Mark as table", color="gray")
                self.background_button = gui.add_button("Mark as background", color="gray")
                self.part_button = gui.add_button("Mark as part", color="gray")
            with gui.add_folder(None):
                self.clear_selection = gui.add_button("Clear selection", color="gray")
                self.undo_button = gui.add_button("Undo last edit", color="gray")
            self.edits = gui.add_markdown("")
        with gui.add_folder("Metric scale"):
            self.scale_info = gui.add_markdown("")
            with gui.add_folder(None):
                self.pick_a = gui.add_button("Pick point A", icon=viser.Icon.POINTER)
                self.pick_b = gui.add_button("Pick point B", icon=viser.Icon.POINTER)
            self.distance = gui.add_number(
                "Distance A-B (m)", 0.10, min=0.001, max=10.0, step=0.001
            )
            self.set_scale = gui.add_button("Set scale from A-B")
            self.extent = gui.add_number(
                "Largest object extent (m)", 0.25, min=0.001, max=10.0, step=0.001
            )
            self.set_extent = gui.add_button("Set scale from extent")

        for handle in (self.colour_by, self.point_size):
            handle.on_update(self.user(lambda _: self._draw_points()))
        self.show_meshes.on_update(self.user(lambda _: self._draw_meshes()))
        self.show_cameras.on_update(self.user(lambda _: self._draw_cameras()))
        self.cut.on_update(self.user(lambda _: self.recut()))
        self.rename_button.on_click(self.user(lambda _: self.add_edit("rename")))
        self.merge_button.on_click(self.user(lambda _: self.add_edit("merge")))
        self.split_button.on_click(self.user(lambda _: self.add_edit("split")))
        self.table_button.on_click(self.user(lambda _: self.add_edit("assign", role="table")))
        self.background_button.on_click(
            self.user(lambda _: self.add_edit("assign", role="background"))
        )
        self.part_button.on_click(self.user(lambda _: self.add_edit("assign", role="part")))
        self.clear_selection.on_click(self.user(lambda _: self.select([])))
        self.undo_button.on_click(self.user(lambda _: self.undo()))
        self.pick_a.on_click(self.user(lambda _: self._set_mode("a")))
        self.pick_b.on_click(self.user(lambda _: self._set_mode("b")))
        self.set_scale.on_click(self.user(lambda _: self.save_two_point_scale()))
        self.set_extent.on_click(self.user(lambda _: self.save_extent_scale()))
        self._click_cb = self.scene.on_click()(self._on_click)
        self._shift_cb = self.scene.on_click(modifier="shift")(self._on_shift_click)
        self.load()

    def teardown(self) -> None:
        self.scene.remove_click_callback(self._click_cb)
        self.scene.remove_click_callback(self._shift_cb)

    # Data and drawing.
    def load(self) -> None:
        ws = self.ctx.ws
        self.points = load_points(ws)
        self.parts = load_parts(ws) or []
        self.groups = Groups(ws, self.points) if self.points is not None else None
        self.ctx.views.clear("scan")
        self.scene_root()
        self.cloud = None
        self._draw_points()
        self._draw_meshes()
        self._draw_cameras()
        self.scene.add_frame(f"{self.scene_root()}/table", axes_length=0.1, axes_radius=0.003)
        if self.points is None:
            self.info.content = "No reconstruction yet: run reconstruct."
        else:
            n_parts = sum(1 for p in self.parts if p.role == "part")
            self.info.content = f"{len(self.points.xyz)} points · {n_parts} part(s) · {len(np.unique(self.points.group))} groups"
        self._show_edits()
        self._show_scale()
        self.select([])

    def _draw_points(self, labels: np.ndarray | None = None) -> None:
        if self.points is None:
            return
        pts = self.points
        if self.colour_by.value == "photo":
            rgb = pts.rgb
        else:
            if labels is None and self.groups is not None:
                task = self.state.task
                labels = self.groups.labels(task.reconstruct.cut_scale, task.reconstruct.part_edits)
            if labels is not None:
                lut = np.array(
                    [colour(i - 1) for i in range(int(labels.max(initial=0)) + 2)], np.uint8
                )
                rgb = lut[labels + 1]
            else:
                rgb = group_colours(pts.group, self.parts)
        self.cloud = self.scene.add_point_cloud(
            f"{self.scene_root()}/points",
            pts.xyz,
            rgb,
            point_size=float(self.point_size.value) / 1000.0,
            point_shape="circle",
        )

    def _draw_meshes(self) -> None:
        root = f"{self.scene_root()}/meshes"
        self.scene.remove_by_name(root)
        if not self.show_meshes.value:
            return
        self.scene.add_frame(root, show_axes=False)
        for part in self.parts:
            if part.role != "part":
                continue
            mesh = part_mesh(part)
            T = part.T_world_part
            if part.render_mesh is not None:
                self.scene.add_mesh_trimesh(
                    f"{root}/{part.index}", mesh, wxyz=T[:4], position=T[4:]
                )
            else:
                self.scene.add_mesh_simple(
                    f"{root}/{part.index}",
                    np.asarray(mesh.vertices, np.float32),
                    np.asarray(mesh.faces, np.uint32),
                    color=colour(part.index),
                    opacity=0.5,
                    wxyz=T[:4],
                    position=T[4:],
                )

    def _draw_cameras(self) -> None:
        root = f"{self.scene_root()}/cameras"
        self.scene.remove_by_name(root)
        cams = load_cameras(self.ctx.ws) if self.show_cameras.value else None
        if cams is None:
            return
        self.scene.add_frame(root, show_axes=False)
        for i, cam in enumerate(cams.cameras):
            fy, cy = cam.K[1, 1], cam.K[1, 2]
            self.scene.add_camera_frustum(
                f"{root}/{i}",
                fov=float(2 * np.arctan2(cams.height / 2, fy)) if fy > 0 else 1.0,
                aspect=cams.width / max(cams.height, 1),
                scale=0.03,
                thickness=1.5,
                thickness_units="screen",
                color=(90, 90, 220),
                wxyz=cam.T_world_cam[:4],
                position=cam.T_world_cam[4:],
            )
            del cy

    # Picking.
    def _set_mode(self, mode: PickMode) -> None:
        self.mode = mode
        self.ctx.views.show("scan")
        self.say(f"click the scan to place point {mode.upper()}")

    def _pick(self, event: Any) -> int | None:
        if self.points is None or self.ctx.views.current != "scan":
            return None
        return nearest_point_on_ray(
            self.points.xyz.astype(np.float64),
            np.asarray(event.ray_origin, np.float64),
            np.asarray(event.ray_direction, np.float64),
        )

    def _on_click(self, event: Any) -> None:
        self.user(lambda e: self._handle_click(e, add=False))(event)

    def _on_shift_click(self, event: Any) -> None:
        self.user(lambda e: self._handle_click(e, add=True))(event)

    def _handle_click(self, event: Any, *, add: bool) -> None:
        i = self._pick(event)
        if i is None:
            return
        assert self.points is not None
        if self.mode in ("a", "b"):
            p = self.points.xyz[i].astype(np.float64)
            if self.mode == "a":
                self.point_a = p
            else:
                self.point_b = p
            self.mode = "group"
            self._show_scale()
            return
        self.pick_point(i, add=add)

    def pick_point(self, index: int, *, add: bool = False) -> None:
        """Select the group of point ``index`` (add to the selection with ``add``)."""
        assert self.points is not None
        leaf = int(self.points.group[index])
        if leaf < 0:
            self.say("that point is table/background, not a part group")
            return
        assert self.groups is not None
        g = self.groups.node_at(leaf, float(self.cut.value))
        if add:
            chosen = (
                [s for s in self.selected if s != g] if g in self.selected else [*self.selected, g]
            )
        else:
            chosen = [g]
        self.select(chosen)

    def select(self, groups: list[int]) -> None:
        self.selected = groups
        root = f"{self.scene_root()}/selection"
        self.scene.remove_by_name(root)
        if not groups or self.points is None:
            self.selection.content = "Click a point to pick its group (shift-click: add)."
            return
        assert self.groups is not None
        mask = self.groups.mask(groups)
        self.scene.add_point_cloud(
            root,
            self.points.xyz[mask],
            (255, 255, 0),
            point_size=float(self.point_size.value) / 1000.0 * 1.6,
            point_shape="circle",
        )
        owners = [
            p.name
            for p in self.parts
            if any(f"g{g}" in p.groups or str(g) in p.groups for g in groups)
        ]
        self.selection.content = html.escape(
            f"selected group(s) {', '.join(f'g{g}' for g in groups)} ({int(mask.sum())} points)"
            + (f", in {', '.join(owners)}" if owners else "")
        )

    # Edits.
    def add_edit(
        self, op: Literal["rename", "merge", "split", "assign"], role: str | None = None
    ) -> None:
        if not self.selected:
            self.say("pick a group first (click a point)", error=True)
            return
        name = str(self.new_name.value).strip() or None
        if op == "rename" and not name:
            self.say("type the new name first", error=True)
            return
        if op == "merge" and len(self.selected) < 2:
            self.say("shift-click at least two groups to merge", error=True)
            return
        edit = PartEdit(op=op, groups=[f"g{g}" for g in self.selected], name=name, role=role)  # type: ignore[arg-type]

        def change(task: Any) -> None:
            task.reconstruct.part_edits = [*task.reconstruct.part_edits, edit]

        self.edit(change)
        self._show_edits()
        self._draw_points()
        self.say(f"{op} saved; re-run reconstruct to apply it")

    def undo(self) -> None:
        def change(task: Any) -> None:
            task.reconstruct.part_edits = task.reconstruct.part_edits[:-1]

        self.edit(change)
        self._show_edits()

    def _show_edits(self) -> None:
        edits = self.state.task.reconstruct.part_edits
        lines = [
            f"{i + 1}. {e.op} {', '.join(e.groups) or f'{len(e.points)} places'}"
            + (f" → {e.name}" if e.name else "")
            + (f" as {e.role}" if e.role else "")
            for i, e in enumerate(edits)
        ]
        self.edits.content = (
            html.escape("\n".join(lines)).replace("\n", "  \n") if lines else "No part edits."
        )

    # Hierarchy cut.
    def recut(self) -> None:
        """Save the cut scale and re-colour the parts live with the reconstruct package's cut."""

        def change(task: Any) -> None:
            # Read under the task lock: a dragged slider's callbacks overlap, and the
            # one that saves last must save the slider's last value.
            task.reconstruct.cut_scale = float(self.cut.value)

        self.edit(change)
        value = float(self.state.task.reconstruct.cut_scale)
        labels = (
            self.groups.labels(value, self.state.task.reconstruct.part_edits)
            if self.groups is not None
            else None
        )
        if labels is None:
            self.cut_info.content = (
                "Saved; re-run reconstruct to re-cut (no hierarchy to cut live)."
            )
            return
        self._draw_points(labels)
        self.select([])
        n = len(np.unique(labels[labels >= 0]))
        self.cut_info.content = (
            f"{n} part(s) at this scale; re-run reconstruct to make their meshes"
        )

    # Scale.
    def _show_scale(self) -> None:
        hint = self.state.task.reconstruct.scale
        saved = (
            "no scale hint (reconstruct guesses)"
            if hint is None
            else f"saved: {hint.kind.replace('_', ' ')}, {hint.distance_m:g} m"
        )
        a = "—" if self.point_a is None else np.array2string(self.point_a, precision=3)
        b = "—" if self.point_b is None else np.array2string(self.point_b, precision=3)
        current = ""
        if self.point_a is not None and self.point_b is not None:
            current = f" · |AB| now {np.linalg.norm(self.point_a - self.point_b):.4f} m"
        self.scale_info.content = html.escape(f"{saved} · A {a} · B {b}{current}")
        root = f"{self.scene_root()}/scale"
        self.scene.remove_by_name(root)
        pts = [p for p in (self.point_a, self.point_b) if p is not None]
        if pts:
            self.scene.add_point_cloud(
                root,
                np.asarray(pts, np.float32),
                (255, 0, 255),
                point_size=0.01,
                point_shape="circle",
            )

    def save_two_point_scale(self) -> None:
        if self.point_a is None or self.point_b is None:
            self.say("pick points A and B first", error=True)
            return
        table = load_table(self.ctx.ws)
        a, b = world_to_sfm(self.point_a, table), world_to_sfm(self.point_b, table)
        hint = ScaleHint(
            kind="two_points",
            point_a=_xyz(a),
            point_b=_xyz(b),
            distance_m=float(self.distance.value),
        )

        def change(task: Any) -> None:
            task.reconstruct.scale = hint

        self.edit(change)
        self._show_scale()
        self.say("scale saved; re-run reconstruct to apply it")

    def save_extent_scale(self) -> None:
        hint = ScaleHint(kind="object_extent", distance_m=float(self.extent.value))

        def change(task: Any) -> None:
            task.reconstruct.scale = hint

        self.edit(change)
        self._show_scale()

    # Reactions.
    def on_task_change(self, change: TaskChange) -> None:
        if change.from_disk:
            self.set_quietly(self.cut, float(self.state.task.reconstruct.cut_scale))
            self._show_edits()
            self._show_scale()
        self.controls.refresh_status()

    def on_artifacts(self, change: ArtifactChange) -> None:
        if change.stage == "reconstruct":
            self.load()
        self.controls.refresh_status()
