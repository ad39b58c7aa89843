"""Grasps: candidate grasps drawn as grippers on the part, ranked; select, edit with a gizmo, pin or delete.

Candidates are ``task.plan.grasps`` (``r2r2r plan`` keeps its best ones there
unpinned, best first) plus any sampled here with ``pipeline.plan.grasps``.
Pinning or editing one stores it pinned in ``task.plan.grasps``; deleting
removes it.
"""

from __future__ import annotations

import html
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from pipeline.geometry.poses import compose, invert, pose
from pipeline.task.sections import GraspChoice

from .._scene import gripper_mesh, part_mesh
from ..artifacts import PartInfo, colour, load_parts, load_track
from ..jobs import Job, JobStatus, pipeline_function
from ..state import ArtifactChange, TaskChange
from ._base import Panel
from .track import pose_model

NO_PART = "(no parts yet)"


@dataclass(frozen=True)
class Candidate:
    """One grasp on show: saved in task.json (``index`` into ``task.plan.grasps``) or freshly sampled."""

    T_part_grasp: np.ndarray
    width_m: float
    score_m: float
    pinned: bool
    hand: str
    index: int | None = None

    def label(self, rank: int) -> str:
        state = "pinned" if self.pinned else ("saved" if self.index is not None else "sampled")
        return f"#{rank + 1} {state} · {self.score_m * 1000:.0f} mm · width {self.width_m * 1000:.0f} mm"


class GraspsPanel(Panel):
    name = "grasps"
    label = "Grasps"
    view = "grasps"

    def build(self) -> None:
        gui = self.gui
        self.parts: dict[str, PartInfo] = {}
        self.part_pose: dict[str, np.ndarray] = {}
        self.sampled: dict[str, list[Candidate]] = {}
        self.candidates: list[Candidate] = []
        self.gizmo: viser.TransformControlsHandle | None = None
        self._sampler = Job("grasp-sampler", listener=self._on_sampled)
        self.info = gui.add_markdown("")
        no_parts: list[str] = [NO_PART]
        self.part = gui.add_dropdown("Part", no_parts, initial_value=NO_PART)
        self.hand = gui.add_dropdown("Hand", ("right", "left"), initial_value="right")
        self.candidate = gui.add_dropdown("Candidate", ["(none)"])
        self.show_all = gui.add_checkbox("Show all candidates", True)
        with gui.add_folder(None):
            self.pin_button = gui.add_button("Pin", icon=viser.Icon.PIN)
            self.delete_button = gui.add_button("Delete", color="red", icon=viser.Icon.TRASH)
        self.edit_toggle = gui.add_checkbox("Edit with gizmo", False)
        with gui.add_folder("Sample candidates"):
            self.count = gui.add_number(
                "Candidates", int(self.state.task.plan.grasp_candidates), min=1, max=64, step=1
            )
            self.sample_button = gui.add_button(
                "Sample antipodal grasps", icon=viser.Icon.HAND_GRAB
            )
            self.sample_progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.part.on_update(self.user(lambda _: self.refresh()))
        self.hand.on_update(self.user(lambda _: self.refresh()))
        self.candidate.on_update(self.user(lambda _: self._select()))
        self.show_all.on_update(self.user(lambda _: self.draw()))
        self.pin_button.on_click(self.user(lambda _: self.pin()))
        self.delete_button.on_click(self.user(lambda _: self.delete()))
        self.edit_toggle.on_update(self.user(lambda _: self._toggle_gizmo()))
        self.sample_button.on_click(self.user(lambda _: self.sample()))
        self.load()

    # Data.
    def load(self) -> None:
        ws = self.ctx.ws
        parts = [p for p in load_parts(ws) or [] if p.role == "part"]
        track = load_track(ws)
        self.parts = {p.name: p for p in parts}
        self.part_pose = {}
        for p in parts:
            T = p.T_world_part
            if track is not None and p.id in track.part_ids:
                T = track.T_world_part[0, track.part_ids.index(p.id)]
            self.part_pose[p.name] = np.asarray(T, np.float64)
        names = list(self.parts) or [NO_PART]
        self.part.options = names
        if self.part.value not in names:
            self.part.value = names[0]
        self.info.content = (
            "Grasps are drawn on the part at its first demo pose; the gripper approaches along its +z."
            if self.parts
            else "No parts yet: run reconstruct."
        )
        self.refresh()

    def _matches(self, g: GraspChoice, name: str) -> bool:
        part = self.parts.get(name)
        return g.part == name or (part is not None and g.part == part.id)

    def refresh(self) -> None:
        """Rebuild the ranked list for the chosen part and hand, and redraw."""
        name, hand = str(self.part.value), str(self.hand.value)
        saved = [
            Candidate(
                pose(g.T_part_grasp.wxyz, g.T_part_grasp.xyz),
                g.width_m,
                g.score_m,
                g.pinned,
                g.hand,
                i,
            )
            for i, g in enumerate(self.state.task.plan.grasps)
            if self._matches(g, name) and g.hand == hand
        ]
        sampled = [c for c in self.sampled.get(name, []) if c.hand == hand]
        self.candidates = sorted(saved, key=lambda c: (not c.pinned, c.score_m)) + sorted(
            sampled, key=lambda c: c.score_m
        )
        labels = [c.label(i) for i, c in enumerate(self.candidates)] or ["(none)"]
        previous = str(self.candidate.value)
        with self.state.programmatic():
            self.candidate.options = labels
            self.candidate.value = previous if previous in labels else labels[0]
        has = bool(self.candidates)
        for h in (self.pin_button, self.delete_button, self.edit_toggle):
            h.disabled = not has
        self.sample_button.disabled = name not in self.parts
        self.draw()

    def selected(self) -> int | None:
        labels = [c.label(i) for i, c in enumerate(self.candidates)]
        value = str(self.candidate.value)
        return labels.index(value) if value in labels else None

    # Drawing.
    def draw(self) -> None:
        root = self.ctx.views.clear_prefix("grasps", "shown")
        name = str(self.part.value)
        part = self.parts.get(name)
        if part is None:
            return
        T_world_part = self.part_pose[name]
        mesh = part_mesh(part)
        self.scene.add_mesh_simple(
            f"{root}/part",
            np.asarray(mesh.vertices, np.float32),
            np.asarray(mesh.faces, np.uint32),
            color=colour(part.index),
            wxyz=T_world_part[:4],
            position=T_world_part[4:],
        )
        sel = self.selected()
        n = len(self.candidates)
        for i, c in enumerate(self.candidates):
            if not self.show_all.value and i != sel:
                continue
            g = gripper_mesh(c.width_m)
            T = compose(T_world_part, c.T_part_grasp)
            if i == sel:
                rgb, opacity = (255, 170, 0), 1.0
            else:
                q = i / max(n - 1, 1)
                rgb, opacity = (int(60 + 180 * q), int(200 - 140 * q), 80), 0.45
            self.scene.add_mesh_simple(
                f"{root}/grasp_{i}",
                np.asarray(g.vertices, np.float32),
                np.asarray(g.faces, np.uint32),
                color=(40, 110, 255) if c.pinned and i != sel else rgb,
                opacity=opacity,
                wxyz=T[:4],
                position=T[4:],
                cast_shadow=False,
            )

    def _select(self) -> None:
        self.draw()
        if self.edit_toggle.value:
            self._toggle_gizmo()

    # Edits.
    def _choice(
        self, c: Candidate, T_part_grasp: np.ndarray | None = None, *, pinned: bool = True
    ) -> GraspChoice:
        T = c.T_part_grasp if T_part_grasp is None else T_part_grasp
        return GraspChoice(
            part=str(self.part.value),
            hand=c.hand,  # type: ignore[arg-type]
            T_part_grasp=pose_model(T[:4], T[4:]),
            width_m=max(float(c.width_m), 1e-3),
            pinned=pinned,
            score_m=max(float(c.score_m), 0.0),
        )

    def pin(self, T_part_grasp: np.ndarray | None = None) -> None:
        """Pin the selected candidate (with an edited pose if given)."""
        i = self.selected()
        if i is None:
            return
        c = self.candidates[i]
        choice = self._choice(c, T_part_grasp)

        def change(task: Any) -> None:
            grasps = list(task.plan.grasps)
            if c.index is not None and c.index < len(grasps):
                grasps[c.index] = choice
            else:
                grasps.append(choice)
            task.plan.grasps = grasps

        self.edit(change)
        if c.index is None:
            name = str(self.part.value)
            self.sampled[name] = [s for s in self.sampled.get(name, []) if s is not c]
        self.refresh()
        self.say("grasp pinned")

    def delete(self) -> None:
        i = self.selected()
        if i is None:
            return
        c = self.candidates[i]
        if c.index is None:
            name = str(self.part.value)
            self.sampled[name] = [s for s in self.sampled.get(name, []) if s is not c]
        else:

            def change(task: Any) -> None:
                task.plan.grasps = [g for j, g in enumerate(task.plan.grasps) if j != c.index]

            self.edit(change)
        self._remove_gizmo()
        self.refresh()
        self.say("grasp deleted")

    def _remove_gizmo(self) -> None:
        if self.gizmo is not None:
            self.gizmo.remove()
            self.gizmo = None

    def _toggle_gizmo(self) -> None:
        self._remove_gizmo()
        i = self.selected()
        if not self.edit_toggle.value or i is None:
            return
        name = str(self.part.value)
        T_world_part = self.part_pose[name]
        T = compose(T_world_part, self.candidates[i].T_part_grasp)
        self.gizmo = self.scene.add_transform_controls(
            f"{self.scene_root()}/gizmo", scale=0.1, wxyz=T[:4], position=T[4:], depth_test=False
        )
        self.ctx.views.show("grasps")
        root = f"{self.scene_root()}/shown/grasp_{i}"

        @self.gizmo.on_update
        def _(event: viser.TransformControlsEvent) -> None:
            handle = self.scene.get_handle_by_name(root)
            if handle is not None:
                handle.wxyz = event.target.wxyz
                handle.position = event.target.position
            if event.phase == "end":
                T_world_grasp = np.concatenate([event.target.wxyz, event.target.position])
                self.pin(compose(invert(T_world_part), T_world_grasp))
                self._toggle_gizmo()

    # Sampling.
    def sample(self) -> None:
        """Sample antipodal grasps with the plan stage's sampler, in the background."""
        found = pipeline_function("plan.grasps", "sample_grasps")
        if found.fn is None:
            self.say(f"sampling: {found.reason}")
            return
        name = str(self.part.value)
        part = self.parts.get(name)
        if part is None or part.grasp_mesh is None:
            self.say("this part has no grasp mesh; re-run reconstruct", error=True)
            return
        task, ws, k, hand = (
            self.state.task,
            self.ctx.ws,
            int(self.count.value),
            str(self.hand.value),
        )

        def work(progress: Any, cancel: threading.Event) -> tuple[str, list[Candidate]]:
            import trimesh

            from pipeline.plan.grasps import gripper_geometry, sample_grasps
            from pipeline.plan.robots import robot_from_settings

            robot = robot_from_settings(task.plan.robot, ws.root)
            arm = robot.arms[0] if hand == "right" or len(robot.arms) == 1 else robot.arms[-1]
            mesh = trimesh.load(part.grasp_mesh, force="mesh", process=False)
            assert isinstance(mesh, trimesh.Trimesh)
            # Only the sampler's core arguments: the planner adds context (fingertips,
            # surroundings) that a quick look from the app does without.
            grasps = sample_grasps(
                part.id,
                mesh,
                gripper_geometry(robot, arm),
                np.random.default_rng(task.plan.seed),
                k=k,
            )
            return name, [
                Candidate(
                    np.asarray(g.T_part_grasp, np.float64),
                    float(g.width),
                    float(g.score),
                    False,
                    hand,
                )
                for g in grasps
            ]

        self._sampler.start(work)

    def _on_sampled(self, s: JobStatus) -> None:
        if not self.mounted:
            return
        self.sample_progress.visible = s.state == "running"
        self.sample_button.disabled = s.state == "running"
        if s.state == "failed":
            self.say(f"sampling failed: {s.message}", error=True)
        elif s.state == "done":
            name, found = s.result
            self.sampled[name] = found
            self.refresh()
            self.ctx.views.show("grasps")
            self.say(html.unescape(f"{len(found)} grasp(s) sampled in {s.elapsed_s:.1f} s"))

    # Reactions.
    def on_task_change(self, change: TaskChange) -> None:
        if self.changed("grasps", self.state.task.plan.grasps) and change.source != self.name:
            self.refresh()

    def on_artifacts(self, change: ArtifactChange) -> None:
        if change.stage in ("reconstruct", "track"):
            self.load()
        elif change.stage == "plan":
            self.refresh()
