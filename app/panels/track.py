"""Track: scrub the demo, see parts move in 3D and their outlines on the video, fix what is wrong.

Edits land in ``task.track``: ``fixes`` (a pose set by dragging a part with the
gizmo at one frame) and ``bad`` (frame ranges marked wrong). Scrubbing itself
never writes ``task.json``. "Split parts by motion" runs the stage as
``r2r2r track --split-by-motion`` does: a piece the demo moves on its own (a
drawer, a handle) becomes a part (a ``carve`` part edit), a part it moves only with
its parent is merged into it (a ``merge`` edit), reconstruct runs again, then track,
repeated while that track asks for more edits.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import viser

from pipeline.task.sections import BadRange, FrameRange, Pose, PoseFix

from .._scene import draw_hand, draw_outline, hand_segments, outline_points, part_mesh
from ..artifacts import PartInfo, Track, colour, load_events, load_hands, load_parts, load_track
from ..jobs import Available, pipeline_function, stage_function
from ..state import ArtifactChange, TaskChange
from ..video import FrameCache
from ._base import Panel, StageControls, stage_runner


def pose_model(wxyz: np.ndarray, xyz: np.ndarray) -> Pose:
    """A task.json :class:`Pose` from arrays."""
    w, x, y, z = (float(v) for v in wxyz)
    return Pose(wxyz=(w, x, y, z), xyz=(float(xyz[0]), float(xyz[1]), float(xyz[2])))


def low_confidence_segments(confidence: np.ndarray, threshold: float) -> list[tuple[int, int, int]]:
    """``(part index, start, stop)`` runs of frames whose confidence is below ``threshold``."""
    out = []
    for p in range(confidence.shape[1]):
        low = np.concatenate([[False], confidence[:, p] < threshold, [False]])
        edges = np.flatnonzero(np.diff(low.astype(np.int8)))
        out.extend((p, int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True))
    return sorted(out, key=lambda s: (s[1], s[0]))


class TrackPanel(Panel):
    name = "track"
    label = "Track"
    view = "track"
    gizmo_scale = 0.15

    def build(self) -> None:
        gui = self.gui
        self.split = gui.add_checkbox(
            "Split parts by motion",
            False,
            hint="make each piece the demo moves on its own a part, merge each part it moves "
            "only with its parent into it, re-run reconstruct, track again",
        )
        self.controls = StageControls(self, "track", stage_runner(self, "track", self._function))
        self.data: Track | None = None
        self.parts: list[PartInfo | None] = []
        self.video: FrameCache | None = None
        self.frame_handles: list[viser.FrameHandle] = []
        self.outline_pts: list[np.ndarray] = []
        self.hands = None
        self.hand_lines: viser.LineSegmentsHandle | None = None
        self.gizmo: viser.TransformControlsHandle | None = None
        self._play = threading.Event()
        self._player: threading.Thread | None = None
        self._render_wanted: int | None = None
        self._render_cv = threading.Condition()
        self._render_stop = False
        self._renderer = threading.Thread(
            target=self._render_loop, name="r2r2r-app-track-image", daemon=True
        )
        self._renderer.start()
        self.last_scene_update_s = 0.0

        self.info = gui.add_markdown("")
        with gui.add_folder("Timeline"):
            self.slider = gui.add_slider("Frame", 0, 1, 1, 0, disabled=True)
            with gui.add_folder(None):
                self.play_button = gui.add_button(
                    "Play", icon=viser.Icon.PLAYER_PLAY, disabled=True
                )
                self.next_bad = gui.add_button(
                    "Next bad segment", icon=viser.Icon.PLAYER_TRACK_NEXT, disabled=True
                )
            self.image = gui.add_image(
                np.zeros((90, 160, 3), np.uint8), label="Demo video", format="jpeg", jpeg_quality=70
            )
        self.plot_folder = gui.add_folder("Confidence", expand_by_default=True)
        self.plot: viser.GuiPlotlyHandle | None = None
        with gui.add_folder("Fix a frame"):
            no_parts: list[str] = ["(none)"]
            self.part_dropdown = gui.add_dropdown("Part", no_parts, initial_value="(none)")
            self.fix_button = gui.add_button(
                "Drag part at this frame", icon=viser.Icon.ARROWS_MOVE, disabled=True
            )
            self.unfix_button = gui.add_button("Remove fix at this frame", disabled=True)
            self.fix_info = gui.add_markdown("")
        with gui.add_folder("Mark bad frames"):
            self.bad_start = gui.add_number("Start", 0, min=0, step=1)
            self.bad_stop = gui.add_number("Stop (excl.)", 1, min=1, step=1)
            self.bad_button = gui.add_button("Mark range bad for part", disabled=True)
            self.clear_bad = gui.add_button("Clear bad ranges of part", disabled=True)
            self.bad_info = gui.add_markdown("")
        self.threshold = gui.add_slider(
            "Min confidence", 0.0, 1.0, 0.05, float(self.state.task.track.min_confidence)
        )

        self.slider.on_update(self._on_slider)
        self.play_button.on_click(self.user(lambda _: self.toggle_play()))
        self.next_bad.on_click(self.user(lambda _: self.jump_to_next_bad()))
        self.fix_button.on_click(self.user(lambda _: self.start_fix()))
        self.unfix_button.on_click(self.user(lambda _: self.remove_fix()))
        self.bad_button.on_click(self.user(lambda _: self.mark_bad()))
        self.clear_bad.on_click(self.user(lambda _: self.clear_bad_ranges()))
        self.threshold.on_update(self.user(lambda _: self._save_threshold()))
        self.part_dropdown.on_update(self.user(lambda _: self._refresh_fix_info()))
        self.load()

    # Data.
    def _function(self) -> Available:
        if self.split.value:
            return pipeline_function("track.motion_split", "split_by_motion")
        return stage_function("track")

    def load(self) -> None:
        """(Re)read track outputs and the demo video; rebuild the 3D parts."""
        ws = self.ctx.ws
        self.stop_play()
        self._remove_gizmo()
        track = load_track(ws)
        parts_json = load_parts(ws) or []
        by_id = {p.id: p for p in parts_json}
        if self.video is not None:
            self.video.close()
            self.video = None
        self.ctx.views.clear("track")
        root = self.scene_root()
        self.frame_handles = []
        self.outline_pts = []
        self.data = track
        if track is None:
            self.info.content = "No track yet: run the track stage (needs reconstruct)."
            self.slider.disabled = True
            for b in (
                self.play_button,
                self.next_bad,
                self.fix_button,
                self.bad_button,
                self.clear_bad,
            ):
                b.disabled = True
            return
        self.parts = [by_id.get(pid) for pid in track.part_ids]
        names = [self.part_name(i) for i in range(len(track.part_ids))]
        self.part_dropdown.options = names
        self.part_dropdown.value = names[0]
        for i, part in enumerate(self.parts):
            mesh = part_mesh(part) if part is not None else None
            frame = self.scene.add_frame(
                f"{root}/part_{i}", show_axes=True, axes_length=0.03, axes_radius=0.002
            )
            if mesh is not None:
                self.scene.add_mesh_simple(
                    f"{root}/part_{i}/mesh",
                    np.asarray(mesh.vertices, np.float32),
                    np.asarray(mesh.faces, np.uint32),
                    color=colour(part.index if part is not None else i),
                    opacity=0.85,
                )
                self.outline_pts.append(outline_points(mesh))
            else:
                self.outline_pts.append(np.zeros((0, 3)))
            self.frame_handles.append(frame)
        K = track.K
        self.scene.add_camera_frustum(
            f"{root}/demo_camera",
            fov=float(2 * np.arctan2(K[1, 2], K[1, 1])),
            aspect=float(K[0, 2] / max(K[1, 2], 1e-6)),
            scale=0.08,
            thickness=2.0,
            thickness_units="screen",
            color=(40, 40, 40),
            wxyz=track.T_world_cam[:4],
            position=track.T_world_cam[4:],
        )
        self.hands = load_hands(ws)
        if self.hands is not None and self.hands.keypoints_3d.size:
            self.hand_lines = self.scene.add_line_segments(
                f"{root}/hands", np.zeros((1, 2, 3), np.float32), (255, 190, 120), thickness=0.004
            )
        else:
            self.hand_lines = None
        demo = ws.demo_path(self.state.task)
        if demo.is_file():
            try:
                self.video = FrameCache(demo)
            except OSError as exc:
                self.say(str(exc), error=True)
        F = track.frames
        with self.state.programmatic():
            self.slider.max = max(F - 1, 1)
            self.slider.disabled = F < 2
            if self.slider.value > F - 1:
                self.slider.value = 0
            self.bad_stop.max = F
            self.bad_start.max = F - 1
        for b in (
            self.play_button,
            self.next_bad,
            self.fix_button,
            self.bad_button,
            self.clear_bad,
        ):
            b.disabled = False
        self.info.content = (
            f"{F} frames at {track.fps:g} fps · {len(track.part_ids)} part(s) · "
            f"{'video' if self.video else 'no video'} · {'hands' if self.hands else 'no hands'}"
        )
        self._rebuild_plot()
        self._refresh_fix_info()
        self.show_frame(int(self.slider.value))

    def part_name(self, i: int) -> str:
        """How task.json refers to track part ``i`` (its parts.json name)."""
        assert self.data is not None
        part = self.parts[i] if i < len(self.parts) else None
        return part.name if part is not None else self.data.part_ids[i]

    def part_index(self, name: str) -> int | None:
        assert self.data is not None
        for i in range(len(self.data.part_ids)):
            if self.part_name(i) == name:
                return i
        return None

    # Frames.
    def pose_at(self, frame: int, p: int) -> np.ndarray:
        """T_world_part shown at ``frame``: a user fix if there is one, else the track."""
        assert self.data is not None
        name = self.part_name(p)
        for fix in self.state.task.track.fixes:
            if fix.part == name and fix.frame == frame:
                return np.array([*fix.T_world_part.wxyz, *fix.T_world_part.xyz])
        return self.data.T_world_part[frame, p]

    def _on_slider(self, _: Any) -> None:
        # Fired for user drags and programmatic moves (play) alike: scrubbing never saves.
        if self.mounted:
            self.show_frame(int(self.slider.value))

    def show_frame(self, frame: int) -> None:
        """Move the parts to ``frame`` now; draw the video frame in the background."""
        if self.data is None or not self.frame_handles:
            return
        t0 = time.perf_counter()
        frame = int(np.clip(frame, 0, self.data.frames - 1))
        with self.server.atomic():
            for p, handle in enumerate(self.frame_handles):
                if self.gizmo is not None and p == self._fix_part:
                    continue
                T = self.pose_at(frame, p)
                handle.wxyz = T[:4]
                handle.position = T[4:]
            if (
                self.hand_lines is not None
                and self.hands is not None
                and frame < len(self.hands.keypoints_3d)
            ):
                segs = hand_segments(self.hands.keypoints_3d[frame])
                self.hand_lines.visible = len(segs) > 0
                if len(segs):
                    self.hand_lines.points = segs.astype(np.float32)
        self.server.flush()
        self.last_scene_update_s = time.perf_counter() - t0
        with self._render_cv:
            self._render_wanted = frame
            self._render_cv.notify()

    def _render_loop(self) -> None:
        while True:
            with self._render_cv:
                while self._render_wanted is None and not self._render_stop:
                    self._render_cv.wait()
                if self._render_stop:
                    return
                frame: int = self._render_wanted  # type: ignore[assignment]
                self._render_wanted = None
            try:
                self._draw_image(frame)
            except Exception as exc:  # never kill the renderer thread
                print(f"r2r2r app: track image: {exc!r}")

    def _draw_image(self, frame: int) -> None:
        data, video = self.data, self.video
        if data is None or not self.mounted:
            return
        if video is not None:
            img = video.frame(frame)
            scale = video.scale
        else:
            img, scale = None, 1.0
        if img is None:
            w = round(2 * data.K[0, 2])
            h = round(2 * data.K[1, 2])
            scale = min(1.0, 480 / max(w, 1))
            img = np.full((max(1, int(h * scale)), max(1, int(w * scale)), 3), 40, np.uint8)
        img = img.copy()
        for p, pts in enumerate(self.outline_pts):
            if len(pts):
                part = self.parts[p] if p < len(self.parts) else None
                T = self.pose_at(frame, p)
                if self.gizmo is not None and p == self._fix_part:
                    T = np.concatenate([self.gizmo.wxyz, self.gizmo.position])
                draw_outline(
                    img,
                    data.K,
                    data.T_world_cam,
                    T,
                    pts,
                    colour(part.index if part else p),
                    scale=scale,
                )
        if self.hands is not None and frame < len(self.hands.keypoints_2d):
            for h in range(self.hands.keypoints_2d.shape[1]):
                draw_hand(img, self.hands.keypoints_2d[frame, h], (255, 200, 0), scale=scale)
        self.image.image = img

    # Play.
    def toggle_play(self) -> None:
        if self._play.is_set():
            self.stop_play()
        else:
            self.start_play()

    def start_play(self) -> None:
        if self.data is None or self._play.is_set():
            return
        self.ctx.views.show("track")
        self._play.set()
        self.play_button.label = "Pause"
        self.play_button.icon = viser.Icon.PLAYER_PAUSE
        self._player = threading.Thread(target=self._play_loop, name="r2r2r-app-play", daemon=True)
        self._player.start()

    def stop_play(self) -> None:
        self._play.clear()
        if self._player is not None and self._player is not threading.current_thread():
            self._player.join(timeout=1.0)
        self._player = None
        if self.mounted:
            self.play_button.label = "Play"
            self.play_button.icon = viser.Icon.PLAYER_PLAY

    def _play_loop(self) -> None:
        data = self.data
        if data is None:
            return
        period = 1.0 / min(max(data.fps, 1.0), 15.0)
        step = max(1, round(data.fps * period))
        next_t = time.monotonic()
        while self._play.is_set() and self.mounted:
            frame = (int(self.slider.value) + step) % data.frames
            with self.state.programmatic():
                self.slider.value = frame  # fires _on_slider synchronously
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    def jump_to_next_bad(self) -> None:
        """Move the timeline to the start of the next low-confidence or user-marked segment."""
        if self.data is None:
            return
        now = int(self.slider.value)
        starts = [s for _, s, _ in self.segments()]
        starts += [b.frames.start for b in self.state.task.track.bad]
        later = sorted(s for s in starts if s > now)
        target = later[0] if later else (sorted(starts)[0] if starts else None)
        if target is None:
            self.say("no low-confidence segment")
            return
        self.slider.value = target
        self.say(f"segment at frame {target}")

    def segments(self) -> list[tuple[int, int, int]]:
        """Low-confidence runs: ``events.json`` if the stage wrote them, else below the threshold."""
        assert self.data is not None
        events = load_events(self.ctx.ws)
        if events and events.get("low_confidence"):
            ids = list(self.data.part_ids)
            names = [self.part_name(i) for i in range(len(ids))]
            out = []
            for seg in events["low_confidence"]:
                key = str(seg.get("part"))
                p = ids.index(key) if key in ids else names.index(key) if key in names else 0
                out.append((p, int(seg["start"]), int(seg["stop"])))
            return sorted(out, key=lambda s: (s[1], s[0]))
        return low_confidence_segments(
            self.data.confidence, float(self.state.task.track.min_confidence)
        )

    # The plot.
    def _rebuild_plot(self) -> None:
        if self.data is None:
            return
        try:
            import plotly.graph_objects as go
        except ImportError:  # plotly arrives with open3d's dash today; say so rather than fail
            self.say("install plotly to see the confidence plot (pip install plotly)")
            return

        data = self.data
        fig = go.Figure()
        x = np.arange(data.frames)
        for p in range(len(data.part_ids)):
            part = self.parts[p]
            r, g, b = colour(part.index if part else p)
            fig.add_trace(
                go.Scatter(
                    x=x,
                    y=data.confidence[:, p],
                    mode="lines",
                    name=self.part_name(p),
                    line={"color": f"rgb({r},{g},{b})", "width": 1.5},
                )
            )
        for p, a, b_ in self.segments():
            part = self.parts[p]
            r, g, b = colour(part.index if part else p)
            fig.add_vrect(
                x0=a - 0.5, x1=b_ - 0.5, fillcolor=f"rgba({r},{g},{b},0.25)", line_width=0
            )
        for bad in self.state.task.track.bad:
            fig.add_vrect(
                x0=bad.frames.start - 0.5,
                x1=bad.frames.stop - 0.5,
                fillcolor="rgba(0,0,0,0.2)",
                line_width=0,
            )
        fixes = self.state.task.track.fixes
        if fixes:
            fig.add_trace(
                go.Scatter(
                    x=[f.frame for f in fixes],
                    y=[1.02] * len(fixes),
                    mode="markers",
                    name="fixes",
                    marker={"symbol": "triangle-down", "size": 8, "color": "black"},
                )
            )
        fig.add_hline(y=float(self.state.task.track.min_confidence), line_dash="dot", line_width=1)
        fig.update_layout(
            margin={"l": 30, "r": 5, "t": 5, "b": 25},
            height=180,
            showlegend=True,
            legend={"orientation": "h", "y": -0.25},
            yaxis={"range": [0, 1.05]},
            xaxis={"range": [0, max(data.frames - 1, 1)]},
        )
        with self.ctx.build_lock:
            if self.plot is None:
                with self.plot_folder:
                    self.plot = self.gui.add_plotly(fig, aspect=2.2)
            else:
                self.plot.figure = fig

    # Fixes.
    @property
    def _fix_part(self) -> int | None:
        return getattr(self, "_fix_part_index", None)

    def start_fix(self) -> None:
        """Put a gizmo on the chosen part at this frame; releasing it saves a fix."""
        if self.data is None:
            return
        p = self.part_index(str(self.part_dropdown.value))
        if p is None:
            return
        self.stop_play()
        self._remove_gizmo()
        frame = int(self.slider.value)
        T = self.pose_at(frame, p)
        self._fix_part_index = p
        self._fix_frame = frame
        self.gizmo = self.scene.add_transform_controls(
            f"{self.scene_root()}/fix_gizmo",
            scale=self.gizmo_scale,
            wxyz=T[:4],
            position=T[4:],
            depth_test=False,
        )
        self.ctx.views.show("track")

        @self.gizmo.on_update
        def _(event: viser.TransformControlsEvent) -> None:
            if p >= len(self.frame_handles) or self.gizmo is None:
                return
            handle = self.frame_handles[p]
            handle.wxyz = event.target.wxyz
            handle.position = event.target.position
            if event.phase == "end":
                self.save_fix(
                    p, self._fix_frame, np.concatenate([event.target.wxyz, event.target.position])
                )
            with self._render_cv:
                self._render_wanted = self._fix_frame
                self._render_cv.notify()

        self.fix_info.content = (
            f"Drag the gizmo to move **{self.part_name(p)}** at frame {frame}; release to save."
        )

    def save_fix(self, p: int, frame: int, T: np.ndarray) -> None:
        name = self.part_name(p)
        q = T[:4] / np.linalg.norm(T[:4])
        fix = PoseFix(
            part=name,
            frame=frame,
            T_world_part=pose_model(q, T[4:]),
        )  # type: ignore[arg-type]

        def change(task: Any) -> None:
            task.track.fixes = [
                f for f in task.track.fixes if not (f.part == name and f.frame == frame)
            ] + [fix]

        self.edit(change)
        self.say(f"saved fix: {name} at frame {frame}")

    def remove_fix(self) -> None:
        if self.data is None:
            return
        name, frame = str(self.part_dropdown.value), int(self.slider.value)
        before = len(self.state.task.track.fixes)

        def change(task: Any) -> None:
            task.track.fixes = [
                f for f in task.track.fixes if not (f.part == name and f.frame == frame)
            ]

        self.edit(change)
        self._remove_gizmo()
        self.say(
            "fix removed" if len(self.state.task.track.fixes) < before else "no fix at this frame"
        )
        self.show_frame(frame)

    def _remove_gizmo(self) -> None:
        if self.gizmo is not None:
            if not self.gizmo._impl.removed:
                self.gizmo.remove()
            self.gizmo = None
        self._fix_part_index = None

    def _refresh_fix_info(self) -> None:
        if self.data is None:
            return
        name = str(self.part_dropdown.value)
        fixes = [f.frame for f in self.state.task.track.fixes if f.part == name]
        bad = [(b.frames.start, b.frames.stop) for b in self.state.task.track.bad if b.part == name]
        self.fix_info.content = (
            f"{len(fixes)} fix(es) for {name}: {sorted(fixes)[:12]}"
            if fixes
            else f"no fixes for {name}"
        )
        self.bad_info.content = (
            f"bad ranges of {name}: {bad}" if bad else f"no bad ranges for {name}"
        )

    # Bad ranges.
    def mark_bad(self) -> None:
        if self.data is None:
            return
        name = str(self.part_dropdown.value)
        start, stop = int(self.bad_start.value), int(self.bad_stop.value)
        stop = min(stop, self.data.frames)

        def change(task: Any) -> None:
            # Built inside the edit, so a Stop not after Start is a one-line "invalid edit" in
            # the panel (TaskState.edit turns the ValueError into an R2R2RError), not a traceback.
            bad = BadRange(part=name, frames=FrameRange(start=start, stop=stop))
            task.track.bad = [*task.track.bad, bad]

        self.edit(change)
        self.say(f"marked frames {start}..{stop - 1} of {name} bad")

    def clear_bad_ranges(self) -> None:
        name = str(self.part_dropdown.value)

        def change(task: Any) -> None:
            task.track.bad = [b for b in task.track.bad if b.part != name]

        self.edit(change)

    def _save_threshold(self) -> None:
        def change(task: Any) -> None:
            # Read under the task lock, so the last of two quick moves is the one saved.
            task.track.min_confidence = float(self.threshold.value)

        self.edit(change)

    # Reactions.
    def on_task_change(self, change: TaskChange) -> None:
        if change.from_disk:
            self.set_quietly(self.threshold, float(self.state.task.track.min_confidence))
            self._remove_gizmo()
        if self.data is not None and self.changed("track", self.state.task.track):
            self._rebuild_plot()
            self._refresh_fix_info()
            self.show_frame(int(self.slider.value))
        self.controls.refresh_status()

    def on_artifacts(self, change: ArtifactChange) -> None:
        if change.stage in ("track", "reconstruct"):
            self.load()
        self.controls.refresh_status()

    def teardown(self) -> None:
        self.stop_play()
        with self._render_cv:
            self._render_stop = True
            self._render_cv.notify()
        if self.video is not None:
            self.video.close()
            self.video = None
