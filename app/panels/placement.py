"""Placement: where each object may start, as a translucent box (x/y range) and a yaw wedge.

Edited with sliders or by dragging a gizmo; stored in ``task.plan.placements``
(offsets from the object's pose at the first demo frame). "Sample" draws N
placements from ``pipeline.plan``'s sampler as ghost copies.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from pipeline.task.sections import Placement, Range

from .._plan import sample_placements
from .._scene import part_mesh, wedge
from ..artifacts import PartInfo, colour, load_parts, load_track
from ..jobs import Job, JobStatus
from ..state import ArtifactChange, TaskChange
from ._base import Panel

XY_LIMIT = 0.4
NO_OBJECT = "(no objects yet)"


def yaw_of(wxyz: np.ndarray) -> float:
    """Rotation about world z (degrees) of a wxyz quaternion."""
    R = vtf.SO3(np.asarray(wxyz, dtype=np.float64)).as_matrix()
    return math.degrees(math.atan2(R[1, 0], R[0, 0]))


class PlacementPanel(Panel):
    name = "placement"
    label = "Placement"
    view = "placement"

    def build(self) -> None:
        gui = self.gui
        self.objects: dict[str, PartInfo] = {}
        self.start_pose: dict[str, np.ndarray] = {}
        self.gizmo: viser.TransformControlsHandle | None = None
        self._gizmo_origin = np.zeros(3)
        self._gizmo_yaw0 = 0.0
        self._sampler = Job("placement-sampler", listener=self._on_sampled)
        self.info = gui.add_markdown("")
        no_objects: list[str] = [NO_OBJECT]
        self.object = gui.add_dropdown("Object", no_objects, initial_value=NO_OBJECT)
        self.x = gui.add_multi_slider(
            "x offset (m)", -XY_LIMIT, XY_LIMIT, 0.005, (-0.05, 0.05), min_range=0.0
        )
        self.y = gui.add_multi_slider(
            "y offset (m)", -XY_LIMIT, XY_LIMIT, 0.005, (-0.05, 0.05), min_range=0.0
        )
        self.yaw = gui.add_multi_slider(
            "yaw offset (deg)", -180.0, 180.0, 1.0, (-15.0, 15.0), min_range=0.0
        )
        self.goal_bias = gui.add_slider("Goal bias", 0.0, 1.0, 0.05, 0.5)
        self.drag = gui.add_checkbox("Drag range with gizmo", False)
        with gui.add_folder("Sample"):
            self.count = gui.add_number("Placements", 8, min=1, max=64, step=1)
            self.sample_button = gui.add_button("Sample placements", icon=viser.Icon.DICE)
            self.clear_button = gui.add_button("Clear ghosts")
        for handle in (self.x, self.y, self.yaw, self.goal_bias):
            handle.on_update(self.user(lambda _: self.save_sliders()))
        self.object.on_update(self.user(lambda _: self.select(str(self.object.value))))
        self.drag.on_update(self.user(lambda _: self._toggle_gizmo()))
        self.sample_button.on_click(self.user(lambda _: self.sample()))
        self.clear_button.on_click(self.user(lambda _: self._clear_ghosts()))
        self.load()

    # Data.
    def load(self) -> None:
        ws = self.ctx.ws
        parts = load_parts(ws) or []
        track = load_track(ws)
        objects = [p for p in parts if p.role == "part" and p.parent is None]
        self.objects = {p.name: p for p in objects}
        self.start_pose = {}
        for p in objects:
            pose = p.T_world_part
            if track is not None and p.id in track.part_ids:
                pose = track.T_world_part[0, track.part_ids.index(p.id)]
            self.start_pose[p.name] = np.asarray(pose, dtype=np.float64)
        self.ctx.views.clear("placement")
        root = self.scene_root()
        for name, part in self.objects.items():
            mesh = part_mesh(part)
            T = self.start_pose[name]
            self.scene.add_mesh_simple(
                f"{root}/{_node(name)}/object",
                np.asarray(mesh.vertices, np.float32),
                np.asarray(mesh.faces, np.uint32),
                color=colour(part.index),
                wxyz=T[:4],
                position=T[4:],
            )
        names = list(self.objects) or [NO_OBJECT]
        self.object.options = names
        if self.object.value not in names:
            self.object.value = names[0]
        self.info.content = (
            f"{len(self.objects)} object(s); ranges are offsets from the pose at the first demo frame"
            + ("" if track is not None else " (no track yet: the scan pose is used)")
            if self.objects
            else "No objects yet: run reconstruct first."
        )
        for name in self.objects:
            self.draw(name)
        self.select(str(self.object.value))

    def placement(self, name: str) -> Placement:
        return self.state.task.plan.placements.get(name) or Placement()

    # Drawing.
    def draw(self, name: str, placement: Placement | None = None) -> None:
        """The range box and yaw wedge of one object (``placement`` overrides the saved one)."""
        if name not in self.objects:
            return
        pl = placement or self.placement(name)
        part = self.objects[name]
        T = self.start_pose[name]
        root = f"{self.scene_root()}/{_node(name)}"
        cx = T[4] + 0.5 * (pl.x.min + pl.x.max)
        cy = T[5] + 0.5 * (pl.y.min + pl.y.max)
        height = float(max(part.extent[2], 0.01))
        r, g, b = colour(part.index)
        self.scene.add_box(
            f"{root}/range",
            color=(r, g, b),
            dimensions=(max(pl.x.max - pl.x.min, 1e-3), max(pl.y.max - pl.y.min, 1e-3), height),
            opacity=0.25,
            position=(cx, cy, T[6]),
            cast_shadow=False,
            receive_shadow=False,
        )
        radius = float(max(np.linalg.norm(part.extent[:2]), 0.05))
        yaw0 = yaw_of(T[:4])
        v, f = wedge(radius, yaw0 + pl.yaw_deg.min, yaw0 + pl.yaw_deg.max)
        self.scene.add_mesh_simple(
            f"{root}/yaw",
            v.astype(np.float32),
            f.astype(np.uint32),
            color=(255, 200, 40),
            opacity=0.45,
            side="double",
            position=(cx, cy, T[6] - 0.5 * height + 0.002),
            cast_shadow=False,
            receive_shadow=False,
        )

    def select(self, name: str) -> None:
        """Show the chosen object's range in the sliders."""
        pl = self.placement(name)
        with self.state.programmatic():
            self.x.value = (pl.x.min, pl.x.max)
            self.y.value = (pl.y.min, pl.y.max)
            self.yaw.value = (pl.yaw_deg.min, pl.yaw_deg.max)
            self.goal_bias.value = pl.goal_bias
        for handle in (self.x, self.y, self.yaw, self.goal_bias, self.drag, self.sample_button):
            handle.disabled = name not in self.objects
        if self.gizmo is not None:
            self._place_gizmo()

    # Editing.
    def _from_sliders(self) -> Placement:
        x, y, yaw = self.x.value, self.y.value, self.yaw.value
        return Placement(
            x=Range(min=float(min(x)), max=float(max(x))),
            y=Range(min=float(min(y)), max=float(max(y))),
            yaw_deg=Range(min=float(min(yaw)), max=float(max(yaw))),
            goal_bias=float(self.goal_bias.value),
        )

    def save_sliders(self) -> None:
        name = str(self.object.value)
        if name not in self.objects:
            return
        self.save(name)

    def save(self, name: str, placement: Placement | None = None) -> None:
        """Store ``name``'s range: ``placement``, or what the sliders show.

        The sliders are read inside the edit, under the task lock: when two browsers move
        two sliders at once, the save that runs last must see both.
        """

        def change(task: Any) -> None:
            chosen = placement if placement is not None else self._from_sliders()
            task.plan.placements = {**task.plan.placements, name: chosen}

        self.edit(change)
        self.draw(name)
        self.ctx.views.show("placement")

    def _toggle_gizmo(self) -> None:
        if self.drag.value:
            self._place_gizmo()
            self.ctx.views.show("placement")
        elif self.gizmo is not None:
            self.gizmo.remove()
            self.gizmo = None

    def _place_gizmo(self) -> None:
        name = str(self.object.value)
        if name not in self.objects:
            return
        pl = self.placement(name)
        T = self.start_pose[name]
        origin = np.array(
            [T[4] + 0.5 * (pl.x.min + pl.x.max), T[5] + 0.5 * (pl.y.min + pl.y.max), T[6]]
        )
        self._gizmo_origin = origin
        self._gizmo_yaw0 = 0.0
        if self.gizmo is not None:
            self.gizmo.remove()
        z = float(origin[2])
        self.gizmo = self.scene.add_transform_controls(
            f"{self.scene_root()}/gizmo",
            scale=0.15,
            position=origin,
            translation_limits=((-1000.0, 1000.0), (-1000.0, 1000.0), (z, z)),
            depth_test=False,
        )

        @self.gizmo.on_update
        def _(event: viser.TransformControlsEvent) -> None:
            if not self.mounted:
                return
            moved = self._moved(name, event.target)
            self.draw(name, moved)
            if event.phase == "end":
                self.save(name, moved)
                with self.state.programmatic():
                    self.select(name)

    def _moved(self, name: str, gizmo: viser.TransformControlsHandle) -> Placement:
        pl = self.placement(name)
        d = np.asarray(gizmo.position) - self._gizmo_origin
        dyaw = yaw_of(np.asarray(gizmo.wxyz))

        def shift(r: Range, by: float, lo: float, hi: float) -> Range:
            by = float(np.clip(by, lo - r.min, hi - r.max))
            return Range(min=r.min + by, max=r.max + by)

        return Placement(
            x=shift(pl.x, float(d[0]), -XY_LIMIT, XY_LIMIT),
            y=shift(pl.y, float(d[1]), -XY_LIMIT, XY_LIMIT),
            yaw_deg=shift(pl.yaw_deg, dyaw, -180.0, 180.0),
            goal_bias=pl.goal_bias,
        )

    # Sampling.
    def sample(self) -> None:
        """Draw the planner's placements for the first N episodes (in the background) and show them as ghosts."""
        ws, task, n = self.ctx.ws, self.state.task, int(self.count.value)

        def work(progress: Any, cancel: threading.Event) -> dict[str, np.ndarray]:
            return sample_placements(ws, task, n)

        if not self._sampler.start(work):
            self.say("still sampling…")

    def _on_sampled(self, s: JobStatus) -> None:
        if not self.mounted or s.state == "running":
            return
        if s.state == "failed":
            self.say(f"sampling failed: {s.message}", error=True)
        elif s.state == "done":
            self.show_ghosts(s.result)

    def show_ghosts(self, samples: Any) -> None:
        """Ghost copies of each object at sampled starts: ``{object name: (N, 7) T_world_part}``."""
        root = self.ctx.views.clear_prefix("placement", "ghosts")
        shown = 0
        for name, poses in dict(samples).items():
            part = self.objects.get(str(name))
            poses = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
            if part is None or not len(poses):
                continue
            mesh = part_mesh(part)
            self.scene.add_batched_meshes_simple(
                f"{root}/{_node(str(name))}",
                np.asarray(mesh.vertices, np.float32),
                np.asarray(mesh.faces, np.uint32),
                batched_wxyzs=poses[:, :4],
                batched_positions=poses[:, 4:],
                batched_colors=colour(part.index),
                opacity=0.35,
                cast_shadow=False,
                receive_shadow=False,
            )
            shown = max(shown, len(poses))
        self.ctx.views.show("placement")
        self.say(f"showing {shown} sampled placement(s)")

    def _clear_ghosts(self) -> None:
        self.ctx.views.clear_prefix("placement", "ghosts")

    # Reactions.
    def on_task_change(self, change: TaskChange) -> None:
        if change.from_disk:
            for name in self.objects:
                self.draw(name)
            self.select(str(self.object.value))

    def on_artifacts(self, change: ArtifactChange) -> None:
        if change.stage in ("reconstruct", "track"):
            self.load()


def _node(name: str) -> str:
    """A scene-node-safe version of a part name."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "part"
