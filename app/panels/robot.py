"""Robot and cameras: choose the robot, place its base and the render cameras, preview a planned episode.

The robot is drawn from its MuJoCo model (``pipeline.plan.robots``); cameras
are frustums moved with gizmos (``task.render.cameras``, OpenCV convention);
the preview plays ``plans/episode_*.npz`` and shows what ``pipeline.render``
renders for its frames, or why planning rejected the episode.
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from pipeline.errors import R2R2RError
from pipeline.geometry.poses import compose, pose
from pipeline.task.sections import CameraSettings

from .._plan import default_base
from .._scene import part_mesh
from ..artifacts import (
    Episode,
    colour,
    list_episodes,
    load_episode,
    load_parts,
    load_rejected,
    load_track,
)
from ..jobs import Job, JobStatus, pipeline_function, stage_function
from ..robot_view import RobotView
from ..state import ArtifactChange, TaskChange
from ._base import Panel, StageControls, stage_runner
from .track import pose_model

CUSTOM = "custom MJCF"
BUILTIN_FALLBACK = ("aloha", "panda", "so101")


def robot_choices() -> list[str]:
    found = pipeline_function("plan.robots", "robot_names")
    names = list(found.fn()) if found.fn is not None else list(BUILTIN_FALLBACK)
    return [*names, CUSTOM]


@dataclass(frozen=True)
class LoadedRobot:
    """A robot ready to draw.

    Attributes:
        model: Compiled MuJoCo model with its visual geoms.
        joint_names: qpos order of the plans' columns.
        home: (J,) the pose shown when no episode plays.
        T_center_base: The planner's base pose relative to the workspace centre.
        planner_base: The planner's ``T_world_base`` for this task, when it can tell.
        summary: One line for the panel.
        problem: Why the planner cannot use this robot as configured ("" if it can).
    """

    model: Any
    joint_names: tuple[str, ...]
    home: np.ndarray
    T_center_base: np.ndarray
    planner_base: np.ndarray | None
    summary: str
    problem: str = ""


def load_robot_model(settings: Any, root: Path, planner_base: Any) -> LoadedRobot:
    """The robot ``task.plan.robot`` names, via ``pipeline.plan.robots``.

    A custom MJCF the planner cannot use yet (no ``arms`` described) is still
    drawn straight from the file, with the planner's complaint alongside.
    """
    import mujoco

    from pipeline.plan.robots import robot_from_settings, robot_mjspec

    from ..robot_view import body_meshes

    try:
        spec = robot_from_settings(settings, root)
    except R2R2RError as exc:
        if settings.mjcf is None:
            raise
        path = Path(settings.mjcf).expanduser()
        path = path if path.is_absolute() else root / path
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as load_exc:
            raise R2R2RError(f"cannot load {path}: {' '.join(str(load_exc).split())}") from None
        names = tuple(model.joint(j).name for j in range(model.njnt) if model.jnt_type[j] in (2, 3))
        body_meshes(model)
        return LoadedRobot(
            model,
            names,
            np.asarray(
                [
                    model.qpos0[
                        model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
                    ]
                    for n in names
                ]
            ),
            np.asarray(settings.T_center_base.wxyz + settings.T_center_base.xyz, np.float64),
            None,
            f"{path.name}: {len(names)} joints (drawn from the MJCF)",
            str(exc),
        )
    model = robot_mjspec(spec, visual=True).compile()
    body_meshes(model)  # warm: the view builds the same meshes
    return LoadedRobot(
        model,
        tuple(spec.joint_names),
        np.asarray(spec.home, np.float64),
        np.asarray(spec.T_center_base, np.float64),
        planner_base(),
        f"{spec.name}: {len(spec.arms)} arm(s), {len(spec.joint_names)} joints · {spec.mjcf.name}",
    )


class RobotPanel(Panel):
    name = "robot"
    label = "Robot"
    view = "robot"

    def build(self) -> None:
        gui = self.gui
        task = self.state.task
        self.robot_view: RobotView | None = None
        self.robot_joint_names: tuple[str, ...] = ()
        self.home: np.ndarray | None = None
        self.base_frame: viser.FrameHandle | None = None
        self.base_gizmo: viser.TransformControlsHandle | None = None
        self.cam_gizmo: viser.TransformControlsHandle | None = None
        self.episode: Episode | None = None
        self.rendered: dict[str, np.ndarray] = {}
        self.images: dict[str, viser.GuiImageHandle] = {}
        self.part_frames: dict[str, viser.FrameHandle] = {}
        self._play = threading.Event()
        self._loading = Job("robot-model", listener=self._on_model_job)
        self._render_job = Job("preview-render", listener=self._on_render_job)

        with gui.add_folder("Robot"):
            choices = robot_choices()
            current = CUSTOM if task.plan.robot.mjcf else task.plan.robot.name
            self.robot = gui.add_dropdown(
                "Robot", choices, initial_value=current if current in choices else choices[0]
            )
            self.mjcf = gui.add_text(
                "MJCF path", task.plan.robot.mjcf or "", visible=current == CUSTOM
            )
            self.robot_info = gui.add_markdown("")
            self.move_base = gui.add_checkbox("Move base with gizmo", False)
            self.reset_base = gui.add_button("Default base pose", color="gray")
        with gui.add_folder("Cameras"):
            self.camera = gui.add_dropdown("Camera", self._camera_names() or ["(none)"])
            self.fovy = gui.add_slider("Vertical FOV (deg)", 10.0, 120.0, 1.0, 55.0)
            self.edit_camera = gui.add_checkbox("Move camera with gizmo", False)
            with gui.add_folder(None):
                self.add_camera = gui.add_button("Add camera", icon=viser.Icon.CAMERA_PLUS)
                self.remove_camera = gui.add_button("Remove camera", color="red")
            self.camera_info = gui.add_markdown("")
        with gui.add_folder("Plan & preview"):
            self.controls = StageControls(
                self, "plan", stage_runner(self, "plan", lambda: stage_function("plan"))
            )
            self.episodes = gui.add_dropdown("Episode", ["(none)"])
            self.episode_info = gui.add_markdown("")
            self.step = gui.add_slider("Step", 0, 1, 1, 0, disabled=True)
            with gui.add_folder(None):
                self.play_button = gui.add_button(
                    "Play", icon=viser.Icon.PLAYER_PLAY, disabled=True
                )
                self.render_button = gui.add_button(
                    "Render cameras", icon=viser.Icon.PHOTO, disabled=True
                )
            self.render_progress = gui.add_progress_bar(0.0, visible=False, animated=True)
            self.render_info = gui.add_markdown("")
            self.image_folder = gui.add_folder("Rendered", expand_by_default=True)

        self.robot.on_update(self.user(lambda _: self.save_robot()))
        self.mjcf.on_update(self.user(lambda _: self.save_robot()))
        self.move_base.on_update(self.user(lambda _: self._toggle_base_gizmo()))
        self.reset_base.on_click(self.user(lambda _: self._reset_base()))
        self.camera.on_update(self.user(lambda _: self._select_camera()))
        self.fovy.on_update(self.user(lambda _: self._save_fovy()))
        self.edit_camera.on_update(self.user(lambda _: self._toggle_camera_gizmo()))
        self.add_camera.on_click(self.user(lambda _: self._add_camera()))
        self.remove_camera.on_click(self.user(lambda _: self._remove_camera()))
        self.episodes.on_update(self.user(lambda _: self.load_episode()))
        self.step.on_update(self._on_step)
        self.play_button.on_click(self.user(lambda _: self._toggle_play()))
        self.render_button.on_click(self.user(lambda _: self.render_preview()))
        self.load_robot()
        self.draw_cameras()
        self._select_camera()
        self.list_episodes()

    def teardown(self) -> None:
        self._play.clear()
        self._render_job.request_cancel()

    # The robot.
    def save_robot(self) -> None:
        choice = str(self.robot.value)
        self.mjcf.visible = choice == CUSTOM
        mjcf = str(self.mjcf.value).strip() or None
        if choice == CUSTOM and mjcf is None:
            self.robot_info.content = "Type the path of the robot's MJCF file."
            return

        def change(task: Any) -> None:
            if choice == CUSTOM:
                task.plan.robot.mjcf = mjcf
                task.plan.robot.name = "custom"
            else:
                task.plan.robot.name = choice
                task.plan.robot.mjcf = None

        self.edit(change)
        self.load_robot()

    def load_robot(self) -> None:
        """Build the robot model in the background (menagerie meshes take a moment)."""
        task, ws = self.state.task, self.ctx.ws
        settings, root = task.plan.robot, ws.root

        def work(progress: Any, cancel: threading.Event) -> LoadedRobot:
            return load_robot_model(settings, root, lambda: default_base(ws, task))

        self.robot_info.content = "loading the robot model…"
        if not self._loading.start(work):
            self._reload = True  # picked up when the running load finishes

    def _on_model_job(self, s: JobStatus) -> None:
        if not self.mounted or s.state == "running":
            return
        if getattr(self, "_reload", False):
            self._reload = False

            def again() -> None:  # the settings changed meanwhile: load once this worker has ended
                self._loading.join(10)
                if self.mounted:
                    self.load_robot()

            threading.Thread(target=again, daemon=True).start()
            return
        if s.state == "failed":
            self.robot_info.content = f"**⚠ {html.escape(s.message)}**"
            return
        if s.state != "done":
            return
        robot: LoadedRobot = s.result
        self._planner_base = robot.planner_base
        # One model's view is built and posed at a time: two loads finishing together (a
        # setting changed while one ran) must not pose a view the other just removed.
        ctx = self._ctx
        if ctx is None:
            return
        with ctx.build_lock:
            if not self.mounted:  # unmounted (its scene nodes cleared) while this load ran
                return
            self.scene.remove_by_name(f"{self.scene_root()}/base")
            self.base_frame = self.scene.add_frame(
                f"{self.scene_root()}/base", show_axes=True, axes_length=0.1, axes_radius=0.004
            )
            self.robot_view = RobotView(
                self.server, robot.model, f"{self.scene_root()}/base/robot", robot.joint_names
            )
            self.robot_joint_names = robot.joint_names
            self.home = robot.home
            self._T_center_base = robot.T_center_base
            self.robot_view.set_qpos(self.home)
            self._place_base()
        text = html.escape(robot.summary)
        self.robot_info.content = (
            text if not robot.problem else f"{text}  \n**⚠ {html.escape(robot.problem)}**"
        )
        if self.episode is not None:
            self.show_step(int(self.step.value))

    def base_pose(self) -> np.ndarray:
        """T_world_base: the episode's, task.json's, the planner's default, or T_center_base under the objects."""
        if self.episode is not None and self.episode.T_world_base is not None:
            return self.episode.T_world_base
        saved = self.state.task.plan.robot.T_world_base
        if saved is not None:
            return pose(saved.wxyz, saved.xyz)
        planner = getattr(self, "_planner_base", None)
        if planner is not None:
            return planner
        centre = np.zeros(3)
        track = load_track(self.ctx.ws)
        parts = load_parts(self.ctx.ws) or []
        if track is not None and track.T_world_part.shape[1]:
            centre = track.T_world_part[0, :, 4:].mean(axis=0)
        elif parts:
            centre = np.mean(
                [p.T_world_part[4:] for p in parts if p.role == "part"] or [np.zeros(3)], axis=0
            )
        T_center = getattr(self, "_T_center_base", pose(xyz=(-0.5, 0.0, 0.0)))
        return compose(pose(xyz=(centre[0], centre[1], 0.0)), T_center)

    def _place_base(self) -> None:
        if self.base_frame is None:
            return
        T = self.base_pose()
        self.base_frame.wxyz = T[:4]
        self.base_frame.position = T[4:]
        if self.base_gizmo is not None:
            self.base_gizmo.wxyz = T[:4]
            self.base_gizmo.position = T[4:]

    def _toggle_base_gizmo(self) -> None:
        if self.base_gizmo is not None:
            self.base_gizmo.remove()
            self.base_gizmo = None
        if not self.move_base.value:
            return

        def save(T_world_base: np.ndarray) -> None:
            value = pose_model(T_world_base[:4], T_world_base[4:])

            def change(task: Any) -> None:
                task.plan.robot.T_world_base = value

            self.edit(change)

        self.base_gizmo = self._add_gizmo(
            "base_gizmo", 0.25, self.base_pose(), follower=lambda: self.base_frame, on_end=save
        )

    def _add_gizmo(
        self,
        name: str,
        scale: float,
        T: np.ndarray,
        *,
        follower: Callable[[], Any],
        on_end: Callable[[np.ndarray], None],
    ) -> viser.TransformControlsHandle:
        """A move gizmo at ``T`` (wxyz_xyz, world) in the robot view, shown at once.

        While dragged it moves ``follower()`` (a scene handle, or None) along; on
        release it calls ``on_end`` with the new wxyz_xyz pose.
        """
        gizmo = self.scene.add_transform_controls(
            f"{self.scene_root()}/{name}",
            scale=scale,
            wxyz=T[:4],
            position=T[4:],
            depth_test=False,
        )
        self.ctx.views.show("robot")

        @gizmo.on_update
        def _(event: viser.TransformControlsEvent) -> None:
            handle = follower()
            if handle is not None:
                handle.wxyz = event.target.wxyz
                handle.position = event.target.position
            if event.phase == "end":
                on_end(np.concatenate([event.target.wxyz, event.target.position]))

        return gizmo

    def _reset_base(self) -> None:
        def change(task: Any) -> None:
            task.plan.robot.T_world_base = None

        self.edit(change)
        self._place_base()

    # Cameras.
    def _camera_names(self) -> list[str]:
        return [c.name for c in self.state.task.render.cameras]

    def camera_pose(self, i: int) -> np.ndarray | None:
        """T_world_cam (OpenCV) of camera ``i``: where ``pipeline.render`` puts it.

        Uses the track's demo camera and first frame (the render uses a plan's, which
        starts from a randomised placement of the same work area).
        """
        cams = self.state.task.render.cameras
        if i >= len(cams):
            return None
        cam = cams[i]
        if cam.T_world_cam is not None:
            return pose(cam.T_world_cam.wxyz, cam.T_world_cam.xyz)
        track = load_track(self.ctx.ws)
        if track is None:
            return None
        from pipeline.render import camera_poses, work_centre

        return camera_poses(cams, track.T_world_cam, work_centre(track.T_world_part))[i]

    def draw_cameras(self) -> None:
        root = f"{self.scene_root()}/cameras"
        self.scene.remove_by_name(root)
        self.scene.add_frame(root, show_axes=False)
        task = self.state.task
        aspect = task.render.width / task.render.height
        for i, cam in enumerate(task.render.cameras):
            T = self.camera_pose(i)
            if T is None or cam.wrist:
                continue
            self.scene.add_camera_frustum(
                f"{root}/{i}",
                fov=float(np.deg2rad(cam.fovy_deg)),
                aspect=aspect,
                scale=0.08,
                thickness=2.0,
                thickness_units="screen",
                color=(220, 80, 40) if str(self.camera.value) == cam.name else (60, 60, 60),
                wxyz=T[:4],
                position=T[4:],
            )
            self.scene.add_label(f"{root}/{i}/label", cam.name, position=(0.0, 0.0, 0.0))

    def _selected_camera(self) -> int | None:
        names = self._camera_names()
        name = str(self.camera.value)
        return names.index(name) if name in names else None

    def _select_camera(self) -> None:
        i = self._selected_camera()
        cams = self.state.task.render.cameras
        if i is None:
            self.camera_info.content = "No cameras."
            return
        cam = cams[i]
        with self.state.programmatic():
            self.fovy.value = float(cam.fovy_deg)
        where = (
            "saved pose"
            if cam.T_world_cam is not None
            else ("demo camera" if i == 0 else "default orbit")
        )
        self.camera_info.content = html.escape(
            f"{cam.name}: {where}" + (" (wrist, follows the gripper)" if cam.wrist else "")
        )
        self.draw_cameras()
        if self.edit_camera.value:
            self._toggle_camera_gizmo()

    def _save_fovy(self) -> None:
        i = self._selected_camera()
        if i is None:
            return
        value = float(self.fovy.value)

        def change(task: Any) -> None:
            task.render.cameras[i].fovy_deg = value

        self.edit(change)
        self.draw_cameras()

    def _toggle_camera_gizmo(self) -> None:
        if self.cam_gizmo is not None:
            self.cam_gizmo.remove()
            self.cam_gizmo = None
        i = self._selected_camera()
        if not self.edit_camera.value or i is None:
            return
        T = self.camera_pose(i)
        if T is None:
            self.say("this camera has no pose to move yet (run track first)")
            return
        self.cam_gizmo = self._add_gizmo(
            "camera_gizmo",
            0.12,
            T,
            follower=lambda: self.scene.get_handle_by_name(f"{self.scene_root()}/cameras/{i}"),
            on_end=lambda T_new: self.save_camera_pose(i, T_new),
        )

    def save_camera_pose(self, i: int, T_world_cam: np.ndarray) -> None:
        value = pose_model(T_world_cam[:4], T_world_cam[4:])

        def change(task: Any) -> None:
            task.render.cameras[i].T_world_cam = value

        self.edit(change)
        self._select_camera()

    def _add_camera(self) -> None:
        names = set(self._camera_names())
        n = 1
        while f"camera{n}" in names:
            n += 1
        name = f"camera{n}"
        T = self.camera_pose(0)
        new = CameraSettings(
            name=name,
            T_world_cam=None if T is None else pose_model(T[:4], T[4:] + np.array([0.0, 0.0, 0.1])),
        )

        def change(task: Any) -> None:
            task.render.cameras = [*task.render.cameras, new]

        self.edit(change)
        self.camera.options = self._camera_names()
        self.camera.value = name

    def _remove_camera(self) -> None:
        i = self._selected_camera()
        if i is None:
            return
        if len(self.state.task.render.cameras) <= 1:
            self.say("keep at least one camera", error=True)
            return

        def change(task: Any) -> None:
            task.render.cameras = [c for j, c in enumerate(task.render.cameras) if j != i]

        self.edit(change)
        self.camera.options = self._camera_names()
        self._select_camera()

    # Preview.
    def list_episodes(self) -> None:
        ws = self.ctx.ws
        valid = list_episodes(ws)
        rejected = load_rejected(ws)
        options = [f"episode {i}" for i in valid] + [
            f"episode {i} (rejected)" for i in sorted(rejected) if i not in valid
        ]
        self.episodes.options = options or ["(none)"]
        if self.episodes.value not in self.episodes.options:
            self.episodes.value = self.episodes.options[0]
        self.load_episode()

    def load_episode(self) -> None:
        self._play.clear()
        self.rendered = {}
        text = str(self.episodes.value)
        self.render_info.content = ""
        if not text.startswith("episode "):
            self.episode = None
            self.episode_info.content = "No plans yet: run plan."
            self.step.disabled = self.play_button.disabled = self.render_button.disabled = True
            return
        index = int(text.split()[1])
        if "rejected" in text:
            self.episode = None
            reason = load_rejected(self.ctx.ws).get(index, "")
            self.episode_info.content = (
                f"**Rejected by planning:** {html.escape(reason) or 'no reason recorded'}"
            )
            self.step.disabled = self.play_button.disabled = self.render_button.disabled = True
            return
        ep = load_episode(self.ctx.ws, index)
        self.episode = ep
        if ep is None:
            return
        self.episode_info.content = html.escape(
            f"{ep.steps} steps at {ep.fps:g} Hz · robot {ep.robot}"
        )
        with self.state.programmatic():
            self.step.max = max(ep.steps - 1, 1)
            self.step.value = 0
        self.step.disabled = ep.steps < 2
        self.play_button.disabled = False
        self.render_button.disabled = False
        self._make_parts(ep)
        self._place_base()
        self.show_step(0)
        self.ctx.views.show("robot")

    def _make_parts(self, ep: Episode) -> None:
        root = f"{self.scene_root()}/parts"
        self.scene.remove_by_name(root)
        self.scene.add_frame(root, show_axes=False)
        by_id = {p.id: p for p in load_parts(self.ctx.ws) or []}
        self.part_frames = {}
        for j, pid in enumerate(ep.part_ids):
            part = by_id.get(pid)
            frame = self.scene.add_frame(f"{root}/{j}", show_axes=False)
            if part is not None:
                mesh = part_mesh(part)
                self.scene.add_mesh_simple(
                    f"{root}/{j}/mesh",
                    np.asarray(mesh.vertices, np.float32),
                    np.asarray(mesh.faces, np.uint32),
                    color=colour(part.index),
                )
            self.part_frames[pid] = frame

    def _on_step(self, _: Any) -> None:
        if self.mounted:
            self.show_step(int(self.step.value))

    def show_step(self, t: int) -> None:
        ep = self.episode
        if ep is None:
            return
        t = int(np.clip(t, 0, ep.steps - 1))
        with self.ctx.build_lock:  # not while a new model's view replaces this one
            view, names = self.robot_view, self.robot_joint_names
            if view is not None:
                home = self.home if self.home is not None else np.zeros(len(names))
                q = np.array(home, np.float64)
                idx = {n: i for i, n in enumerate(ep.joint_names)}
                for k, n in enumerate(names):
                    if n in idx:
                        q[k] = ep.qpos[t, idx[n]]
                view.set_qpos(q)
        with self.server.atomic():
            for j, pid in enumerate(ep.part_ids):
                frame = self.part_frames.get(pid)
                if frame is not None and j < ep.T_world_part.shape[1]:
                    frame.wxyz = ep.T_world_part[t, j, :4]
                    frame.position = ep.T_world_part[t, j, 4:]
        for name, frames in self.rendered.items():
            handle = self.images.get(name)
            if handle is not None and t < len(frames):
                handle.image = frames[t]

    def _toggle_play(self) -> None:
        if self._play.is_set():
            self._play.clear()
            return
        ep = self.episode
        if ep is None:
            return
        self._play.set()

        def loop() -> None:
            period = 1.0 / min(max(ep.fps, 1.0), 15.0)
            step = max(1, round(ep.fps * period))
            while self._play.is_set() and self.mounted and self.episode is ep:
                with self.state.programmatic():
                    self.step.value = (int(self.step.value) + step) % ep.steps
                time.sleep(period)

        threading.Thread(target=loop, name="r2r2r-app-preview", daemon=True).start()

    def render_preview(self) -> None:
        """Render every frame of the episode from every camera with ``pipeline.render`` (in the background)."""
        ep = self.episode
        if ep is None:
            return
        renderer = pipeline_function("render", "EpisodeRenderer")
        if renderer.fn is None:
            self.render_info.content = html.escape(renderer.reason)
            return
        ws, task = self.ctx.ws, self.state.task

        def work(progress: Any, cancel: threading.Event) -> dict[str, np.ndarray]:
            from pipeline.render import EpisodeRenderer, RendererConfig, load_plan, scene_config

            traj = load_plan(ws.plans_dir / f"episode_{ep.index:06d}.npz")
            config = RendererConfig(
                scene=scene_config(ws, task, traj),
                randomisation=task.render.randomisation,
                instruction=task.instruction,
            )
            done = [0]

            def poll() -> bool:
                done[0] += 1
                progress_event = min(done[0], traj.length)
                from pipeline.progress import report

                report(
                    progress,
                    "preview",
                    progress_event,
                    traj.length,
                    f"frame {progress_event}/{traj.length}",
                )
                return cancel.is_set()

            with EpisodeRenderer(config) as r:
                return r.render_frames(traj, cancel=poll)

        self._render_job.start(work)

    def _on_render_job(self, s: JobStatus) -> None:
        if not self.mounted:
            return
        self.render_progress.visible = s.state == "running"
        self.render_progress.value = round(100 * s.fraction, 1)
        self.render_button.disabled = s.state == "running"
        if s.state == "running":
            self.render_info.content = html.escape(s.message)
            return
        if s.state != "done":
            self.render_info.content = f"**⚠ render {s.state}: {html.escape(s.message)}**"
            return
        self.rendered = dict(s.result)
        with self.ctx.build_lock:
            for handle in self.images.values():
                handle.remove()
            self.images = {}
            with self.image_folder:
                for name, frames in self.rendered.items():
                    self.images[name] = self.gui.add_image(
                        frames[0], label=name, format="jpeg", jpeg_quality=80
                    )
        self.render_info.content = f"rendered {len(self.rendered)} camera(s) in {s.elapsed_s:.1f} s"
        self.show_step(int(self.step.value))

    # Reactions.
    def on_task_change(self, change: TaskChange) -> None:
        if change.from_disk:
            task = self.state.task
            current = CUSTOM if task.plan.robot.mjcf else task.plan.robot.name
            if current in self.robot.options and current != self.robot.value:
                self.robot.value = current
                self.load_robot()
            self.camera.options = self._camera_names() or ["(none)"]
            self._select_camera()
            self._place_base()
        self.controls.refresh_status()

    def on_artifacts(self, change: ArtifactChange) -> None:
        if change.stage == "plan":
            self.list_episodes()
        if change.stage == "track":
            self.draw_cameras()
            self._place_base()
        self.controls.refresh_status()
