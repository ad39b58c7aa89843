"""Generate and export: how many episodes, how randomised; run in the background; export the dataset.

Settings land in ``task.generate`` / ``task.render`` (the episode count also
sets ``task.plan.episodes``, so planning makes as many as will be rendered).
The run reports demos/min and an ETA; when it is done a gallery shows frames
of the dataset's videos, and one click copies the LeRobot dataset to a folder
(and, when small, offers it as a zip download).
"""

from __future__ import annotations

import html
import io
import threading
import zipfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import viser

from pipeline.errors import R2R2RError

from ..jobs import Job, JobStatus, pipeline_function, stage_function
from ..state import ArtifactChange, TaskChange
from ._base import Panel, StageControls, stage_runner

ZIP_LIMIT_BYTES = 64 * 1024**2
SWITCHES = ("lights", "camera", "placement", "table_texture", "background_texture")


def dataset_videos(dataset: Path) -> list[Path]:
    """The dataset's mp4 files (LeRobot v3: ``videos/<camera>/chunk-*/file-*.mp4``), sorted."""
    return sorted((dataset / "videos").rglob("*.mp4")) if (dataset / "videos").is_dir() else []


def sample_frames(videos: list[Path], count: int = 6, *, width: int = 160) -> list[np.ndarray]:
    """``count`` RGB frames spread over the first videos, downscaled to ``width`` px.

    Decoded with PyAV: LeRobot writes AV1, which OpenCV's FFmpeg build cannot decode.
    """
    import av

    frames: list[np.ndarray] = []
    per_video = max(1, count // max(1, min(len(videos), 3)))
    for path in videos[:3]:
        try:
            with av.open(str(path)) as container:
                stream = container.streams.video[0]
                n = max(int(stream.frames or 0), 1)
                wanted = set(np.linspace(0, n - 1, per_video).astype(int).tolist())
                for i, frame in enumerate(container.decode(stream)):
                    if i in wanted:
                        rgb = frame.to_ndarray(format="rgb24")
                        h, w = rgb.shape[:2]
                        frames.append(
                            cv2.resize(
                                rgb,
                                (width, max(1, round(h * width / w))),
                                interpolation=cv2.INTER_AREA,
                            )
                        )
                    if i >= max(wanted):
                        break
        except (av.FFmpegError, OSError, IndexError):
            continue
        if len(frames) >= count:
            break
    return frames[:count]


def folder_bytes(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())


def zip_folder(folder: Path) -> bytes:
    """The folder as zip bytes (videos stored, the rest deflated), paths relative to its parent."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file() and not f.is_symlink():
                kind = (
                    zipfile.ZIP_STORED
                    if f.suffix in (".mp4", ".png", ".jpg")
                    else zipfile.ZIP_DEFLATED
                )
                zf.write(f, f.relative_to(folder.parent).as_posix(), compress_type=kind)
    return buf.getvalue()


class GeneratePanel(Panel):
    name = "generate"
    label = "Generate"
    view = None

    def build(self) -> None:
        gui = self.gui
        task = self.state.task
        with gui.add_folder("Settings"):
            self.episodes = gui.add_number(
                "Episodes", task.generate.episodes, min=1, max=1_000_000, step=1
            )
            self.workers = gui.add_number("Workers", task.generate.workers, min=1, max=1024, step=1)
            self.seed = gui.add_number("Seed", task.generate.seed, step=1)
            self.action = gui.add_dropdown(
                "Action space",
                ("joint", "eef_absolute", "eef_delta"),
                initial_value=task.generate.action,
            )
            self.quality = gui.add_dropdown(
                "Quality", ("default", "high"), initial_value=task.render.quality
            )
            self.resolution = gui.add_vector2(
                "Resolution (w, h)",
                (task.render.width, task.render.height),
                min=(32, 32),
                max=(2048, 2048),
                step=1,
            )
        with gui.add_folder("Randomisation"):
            r = task.render.randomisation
            self.switches = {
                name: gui.add_checkbox(name.replace("_", " "), bool(getattr(r, name)))
                for name in SWITCHES
            }
        self.controls = StageControls(
            self,
            "generate",
            stage_runner(self, "generate", lambda: stage_function("generate")),
            run_label="Generate",
        )
        self.rate = gui.add_markdown("")
        self.gallery_folder = gui.add_folder("Sample frames")
        self.gallery: list[viser.GuiImageHandle] = []
        with gui.add_folder("Export"):
            self.export_to = gui.add_text(
                "Folder", str(self.ctx.ws.root.parent / f"{task.name}-lerobot")
            )
            self.export_button = gui.add_button("Export LeRobot dataset", icon=viser.Icon.DOWNLOAD)
            self.download_button = gui.add_button("Download as zip", icon=viser.Icon.FILE_ZIP)
            self.export_info = gui.add_markdown("")
        self._export = Job("export", listener=self._on_export)
        self.controls.job.listener = self._with_rate(self.controls.job.listener)

        for handle in (
            self.episodes,
            self.workers,
            self.seed,
            self.action,
            self.quality,
            self.resolution,
        ):
            handle.on_update(self.user(lambda _: self.save()))
        for handle in self.switches.values():
            handle.on_update(self.user(lambda _: self.save()))
        self.export_button.on_click(self.user(lambda _: self.export()))
        self.download_button.on_click(self.user(self.download))
        self.show_gallery()

    # Settings.
    def save(self) -> None:
        # Every setting is saved from its widget, so the widgets are read inside the edit,
        # under the task lock: when two browsers change two settings at once, the save that
        # runs last must see both (read before the lock, it could put back an older value).
        def change(task: Any) -> None:
            episodes, workers, seed = (
                int(self.episodes.value),
                int(self.workers.value),
                int(self.seed.value),
            )
            action, quality = str(self.action.value), str(self.quality.value)
            w, h = (int(v) for v in self.resolution.value)
            switches = {name: bool(handle.value) for name, handle in self.switches.items()}
            task.generate.episodes = episodes
            task.plan.episodes = episodes
            task.generate.workers = workers
            task.generate.seed = seed
            task.generate.action = action
            task.render.quality = quality
            task.render.width, task.render.height = w, h
            for name, value in switches.items():
                setattr(task.render.randomisation, name, value)

        self.edit(change)
        self.controls.refresh_status()

    def _load_settings(self) -> None:
        task = self.state.task
        with self.state.programmatic():
            self.episodes.value = task.generate.episodes
            self.workers.value = task.generate.workers
            self.seed.value = task.generate.seed
            self.action.value = task.generate.action
            self.quality.value = task.render.quality
            self.resolution.value = (task.render.width, task.render.height)
            for name, handle in self.switches.items():
                handle.value = bool(getattr(task.render.randomisation, name))

    # Progress.
    def _with_rate(self, listener: Any) -> Any:
        def on_status(s: JobStatus) -> None:
            if listener is not None:
                listener(s)
            if not self.mounted:
                return
            if s.state == "running" and s.done > 0:
                eta = s.eta_s
                self.rate.content = (
                    f"{int(s.done)}/{int(s.total)} episodes · {s.rate_per_min:.1f} demos/min"
                    + (f" · ETA {eta / 60:.1f} min" if eta is not None else "")
                )
            elif s.state == "done":
                result = s.result
                per_min = getattr(result, "demos_per_minute", s.rate_per_min)
                count = getattr(result, "episodes", int(s.done))
                self.rate.content = f"{count} episode(s) in the dataset · {per_min:.1f} demos/min"
                self.show_gallery()

        return on_status

    def show_gallery(self) -> None:
        frames = sample_frames(dataset_videos(self.ctx.ws.dataset_dir))
        with self.ctx.build_lock:
            for handle in self.gallery:
                handle.remove()
            self.gallery = []
            with self.gallery_folder:
                for i, frame in enumerate(frames):
                    self.gallery.append(
                        self.gui.add_image(
                            frame, label=f"sample {i + 1}", format="jpeg", jpeg_quality=75
                        )
                    )
        if not frames:
            with self.ctx.build_lock, self.gallery_folder:
                self.gallery.append(
                    self.gui.add_image(np.full((8, 16, 3), 230, np.uint8), label="no dataset yet")
                )

    # Export.
    def _dataset(self) -> Path:
        ds = self.ctx.ws.dataset_dir
        if not (ds / "meta" / "info.json").is_file():
            raise R2R2RError("no dataset yet: run Generate first")
        return ds

    def export(self) -> None:
        """Copy the LeRobot dataset to the chosen folder (in the background)."""
        source = self._dataset()
        target = Path(str(self.export_to.value)).expanduser()
        if not target.is_absolute():
            target = self.ctx.ws.root.parent / target
        target = target.resolve()
        if target == source or source in target.parents:
            raise R2R2RError("export to a folder outside the task's dataset/")
        if target.exists() and any(target.iterdir()):
            raise R2R2RError(f"{target} exists and is not empty; choose a new folder")
        exporter = pipeline_function("export", "run_export")
        if exporter.fn is None:
            raise R2R2RError(exporter.reason)
        run_export = exporter.fn
        ws = self.ctx.ws

        def work(progress: Any, cancel: threading.Event) -> Path:
            result, _ = run_export(ws, target, progress=progress, cancel=cancel)
            return result.out

        if not self._export.start(work):
            self.export_info.content = "an export is already running"

    def _on_export(self, s: JobStatus) -> None:
        if not self.mounted:
            return
        self.export_button.disabled = s.state == "running"
        if s.state == "done":
            self.export_info.content = html.escape(f"exported to {s.result} in {s.elapsed_s:.1f} s")
        elif s.state == "failed":
            self.export_info.content = f"**⚠ export failed: {html.escape(s.message)}**"
        else:
            self.export_info.content = "exporting…"

    def download(self, event: Any) -> None:
        """Send the dataset to the browser that clicked, as a zip (small datasets only)."""
        source = self._dataset()
        size = folder_bytes(source)
        if size > ZIP_LIMIT_BYTES:
            raise R2R2RError(
                f"the dataset is {size / 1e6:.0f} MB, over the {ZIP_LIMIT_BYTES / 1e6:.0f} MB download limit; use Export"
            )
        data = zip_folder(source)
        name = f"{self.state.task.name}-lerobot.zip"
        client = getattr(event, "client", None)
        if client is not None:
            client.send_file_download(name, data, save_immediately=True)
        else:
            self.server.send_file_download(name, data, save_immediately=True)
        self.export_info.content = html.escape(f"sent {name} ({len(data) / 1e6:.1f} MB)")

    # Reactions.
    def on_task_change(self, change: TaskChange) -> None:
        if change.from_disk:
            self._load_settings()
        self.controls.refresh_status()

    def on_artifacts(self, change: ArtifactChange) -> None:
        if change.stage == "generate":
            self.show_gallery()
        self.controls.refresh_status()
