"""The LeRobot writer: what it stores, resuming, and surviving SIGKILL anywhere."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import R2R2RError
from pipeline.export import DatasetSpec, DatasetWriter, RenderedEpisode, compute_actions
from pipeline.export import _sidecar as sidecar
from pipeline.export._lerobot import open_dataset
from pipeline.export.validate import validate_dataset
from pipeline.task import Workspace

from ._crash import run_until_killed
from .conftest import INSTRUCTION, item, new_workspace

pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")


def _by_index(root: Path) -> dict[int, dict[str, np.ndarray]]:
    """Per r2r2r episode index, the stored per-frame columns."""
    ds = open_dataset(root)
    hf = ds.hf_dataset.with_format("numpy")[:]
    records = sidecar.read_episode_records(root)
    out = {}
    for r in records:
        rows = hf["episode_index"] == r.episode_index
        out[r.index] = {k: np.asarray(v)[rows] for k, v in hf.items()}
    return out


def _dataset_of(tmp_path: Path, spec: DatasetSpec, *episodes: RenderedEpisode) -> Workspace:
    """A new task whose complete dataset holds ``episodes``."""
    ws = new_workspace(tmp_path)
    with DatasetWriter.open(ws, spec, resume=False) as w:
        for ep in episodes:
            w.write_episode(ep)
    return ws


def test_dataset_holds_what_was_written(
    dataset: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ds = open_dataset(dataset)
    assert ds.meta.total_episodes == 3 and ds.fps == 10
    assert ds.meta.robot_type == "panda"
    feats = ds.meta.features
    assert feats["observation.state"]["names"] == list(spec.joint_names)
    assert feats["action"]["names"][-1] == "gripper" and len(feats["action"]["names"]) == 8
    assert feats["observation.images.front"]["dtype"] == "video"
    assert item(ds, 0)["task"] == INSTRUCTION
    stored = _by_index(dataset)
    for ep in episodes:
        got = stored[ep.index]
        np.testing.assert_array_equal(got["observation.state"], ep.qpos)
        np.testing.assert_allclose(got["action"], compute_actions(spec, ep), atol=1e-6)
        np.testing.assert_allclose(
            got["observation.eef_pose"], ep.T_world_eef.reshape(ep.length, -1)
        )
        np.testing.assert_array_equal(got["r2r2r.phase"], ep.phase)
        np.testing.assert_array_equal(got["frame_index"], np.arange(ep.length))
    records = sidecar.read_episode_records(dataset)
    assert [(r.index, r.seed, r.grasped) for r in records] == [
        (e.index, e.seed, ["cube"]) for e in episodes
    ]
    assert records[0].randomisation == episodes[0].randomisation
    meta = sidecar.read_dataset_record(dataset)
    assert meta is not None and meta.joint_limits is not None
    assert meta.joint_limits[3] == pytest.approx((-3.0718, -0.0698))
    image = item(ds, 5)["observation.images.front"]
    assert tuple(image.shape) == (3, spec.height, spec.width)
    decoded = image.numpy().transpose(1, 2, 0) * 255.0
    assert np.abs(decoded - episodes[0].images["front"][5]).mean() < 6.0  # AV1 at CRF 30


def test_resume_appends_to_a_complete_dataset_without_duplicates(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ws = _dataset_of(tmp_path, spec, episodes[0])
    first = sorted(p.name for p in (ws.dataset_dir / "data").rglob("*.parquet"))
    w = DatasetWriter.open(ws, spec, resume=True)
    assert w.done_episodes() == {0}
    with pytest.raises(ValueError, match="already in the dataset"):
        w.write_episode(episodes[0])
    w.write_episode(episodes[2])
    assert w.done_episodes() == {0, 2}
    w.close()
    assert sorted(_by_index(ws.dataset_dir)) == [0, 2]
    assert set(first) < {p.name for p in (ws.dataset_dir / "data").rglob("*.parquet")}
    assert not (ws.root / "dataset.partial").exists()


def test_a_new_run_leaves_the_old_dataset_until_it_closes(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ws = _dataset_of(tmp_path, spec, episodes[0])
    before = {p: p.read_bytes() for p in ws.dataset_dir.rglob("*") if p.is_file()}
    with pytest.raises(RuntimeError), DatasetWriter.open(ws, spec, resume=False) as w:
        w.write_episode(episodes[1])
        raise RuntimeError("rendering failed")
    assert {p: p.read_bytes() for p in ws.dataset_dir.rglob("*") if p.is_file()} == before
    # The interrupted run was committed, so resuming continues it.
    w = DatasetWriter.open(ws, spec, resume=True)
    assert w.done_episodes() == {1}
    w.close()
    assert sorted(_by_index(ws.dataset_dir)) == [1]


def test_bad_episodes_are_refused(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ws = new_workspace(tmp_path)
    w = DatasetWriter.open(ws, spec, resume=False)
    ep = episodes[0]
    with pytest.raises(ValueError, match="T_world_eef has shape"):
        w.write_episode(replace(ep, T_world_eef=ep.T_world_eef[:-1]))
    with pytest.raises(ValueError, match="no images for camera"):
        w.write_episode(replace(ep, images={}))
    with pytest.raises(ValueError, match="fps"):
        w.write_episode(replace(ep, fps=30.0))
    assert w.done_episodes() == set()
    assert w.close() is None  # nothing written: dataset/ untouched


def test_resume_with_another_schema_is_a_user_error(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ws = _dataset_of(tmp_path, spec, episodes[0])
    with pytest.raises(R2R2RError, match="other settings"):
        DatasetWriter.open(ws, replace(spec, action="eef_delta"), resume=True)


def test_checkpoints_leave_nothing_in_the_global_datasets_cache(
    tmp_path: Path,
    spec: DatasetSpec,
    episodes: list[RenderedEpisode],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Every checkpoint resumes LeRobot, which reloads metadata through ``datasets``' cache."""
    import datasets.config

    global_cache = tmp_path / "hf-cache"
    monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", global_cache)
    ws = new_workspace(tmp_path)
    with DatasetWriter.open(ws, spec, resume=False, checkpoint_every=1) as w:
        for ep in episodes:
            w.write_episode(ep)
    assert not global_cache.exists() or not any(global_cache.iterdir())
    assert not (ws.cache_dir / "hf-datasets").exists()
    assert global_cache == datasets.config.HF_DATASETS_CACHE
    assert sorted(_by_index(ws.dataset_dir)) == [0, 1, 2]  # (reading uses the global cache)


def test_by_default_commits_wait_while_they_would_cost_over_a_tenth_of_the_time(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    """The first episode is committed at once; then a commit (a resume reloading metadata,
    new files) waits until it is cheap next to the writing done since."""
    ws = new_workspace(tmp_path)
    w = DatasetWriter.open(ws, spec, resume=False)
    w.write_episode(episodes[0])
    first = sidecar.read_checkpoint(w.root)
    assert first is not None and first.episodes == 1
    many = [replace(episodes[i % 3], index=10 + i) for i in range(8)]
    for ep in many:
        w.write_episode(ep)
    sessions = len(list((w.root / "data").rglob("*.parquet")))
    w.close()
    assert sorted(_by_index(ws.dataset_dir)) == [0] + [ep.index for ep in many]
    # One session per commit: far fewer than one per episode when the episodes come quickly.
    assert sessions < len(many)


def test_resume_with_other_encoder_settings_is_a_user_error(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    """One camera's episodes share video files, so they must share the encoder's settings."""
    ws = _dataset_of(tmp_path, spec, episodes[0])
    record = sidecar.read_dataset_record(ws.dataset_dir)
    assert record is not None and record.video_encoder is not None
    record.video_encoder = {**record.video_encoder, "preset": "veryfast"}
    sidecar.write_dataset_record(ws.dataset_dir, record)
    with pytest.raises(R2R2RError, match="video_encoder"):
        DatasetWriter.open(ws, spec, resume=True)


@pytest.mark.parametrize(("codec", "stored"), [("h264", "h264"), ("av1", "av1")])
def test_camera_videos_use_the_chosen_codec_and_decode(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode], codec: str, stored: str
) -> None:
    ws = new_workspace(tmp_path)
    with DatasetWriter.open(ws, replace(spec, video_codec=codec), resume=False) as w:  # type: ignore[arg-type]
        w.write_episode(episodes[0])
    ds = open_dataset(ws.dataset_dir)
    key = f"observation.images.{spec.cameras[0]}"
    assert ds.meta.features[key]["info"]["video.codec"] == stored
    frame = np.asarray(item(ds, 5)[key]).transpose(1, 2, 0) * 255.0
    assert np.abs(frame - episodes[0].images[spec.cameras[0]][5]).mean() < 6.0  # lossy, close
    with pytest.raises(R2R2RError, match="video_codec"):
        other = "av1" if codec == "h264" else "h264"
        DatasetWriter.open(ws, replace(spec, video_codec=other), resume=True)  # type: ignore[arg-type]


def test_episodes_across_several_video_files_decode(
    tmp_path: Path,
    spec: DatasetSpec,
    episodes: list[RenderedEpisode],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from pipeline.export import writer

    monkeypatch.setattr(writer, "VIDEO_FILE_MB", 1e-4)  # every episode starts a new file
    ws = new_workspace(tmp_path)
    with DatasetWriter.open(ws, replace(spec, video_codec="h264"), resume=False) as w:
        for ep in episodes:
            w.write_episode(ep)
    cam = spec.cameras[0]
    key = f"observation.images.{cam}"
    files = sorted((ws.dataset_dir / "videos" / key).rglob("*.mp4"))
    assert len(files) == len(episodes)
    ds = open_dataset(ws.dataset_dir)
    meta = ds.meta.episodes
    assert meta is not None
    for k, ep in enumerate(episodes):
        start = int(meta[k]["dataset_from_index"])
        for t in (0, ep.length - 1):
            frame = np.asarray(item(ds, start + t)[key]).transpose(1, 2, 0) * 255.0
            errors = [np.abs(frame - other.images[cam][t]).mean() for other in episodes]
            assert errors[k] < 4.0 and int(np.argmin(errors)) == k  # this episode's own frame


def test_eef_action_dataset(
    tmp_path: Path, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ws = new_workspace(tmp_path)
    eef = replace(spec, action="eef_absolute")
    with DatasetWriter.open(ws, eef, resume=False) as w:
        w.write_episode(episodes[1])
    ds = open_dataset(ws.dataset_dir)
    assert ds.meta.features["action"]["names"][:4] == ["x", "y", "z", "rot6d_0"]
    got = _by_index(ws.dataset_dir)[1]["action"]
    np.testing.assert_allclose(got[:-1, :3], episodes[1].T_world_eef[1:, 0, 4:], atol=1e-6)


KILL_POINTS = {
    "add_frame": {0, 1},
    "encode_frames": {0, 1},
    "encode": {0, 1},
    "metadata": {0, 1},
    "after_write": {0, 1},
    "finalize": {0, 1},
    "commit": {0, 1},
    "publish": {0, 1, 2},
}


@pytest.mark.slow
@pytest.mark.parametrize("point", sorted(KILL_POINTS))
def test_sigkill_anywhere_then_resume_gives_exactly_the_episodes(
    tmp_path: Path, point: str, spec: DatasetSpec, episodes: list[RenderedEpisode]
) -> None:
    ws = new_workspace(tmp_path)
    assert run_until_killed(ws.root, spec, episodes, point) == 9

    writer = DatasetWriter.open(Workspace.open(ws.root), spec, resume=True, checkpoint_every=2)
    assert writer.done_episodes() == KILL_POINTS[point]
    for ep in episodes:
        if ep.index not in writer.done_episodes():
            writer.write_episode(ep)
    writer.close()

    stored = _by_index(ws.dataset_dir)
    assert sorted(stored) == [0, 1, 2]
    ds = open_dataset(ws.dataset_dir)
    assert ds.meta.total_episodes == 3 and len(ds) == sum(e.length for e in episodes)
    for ep in episodes:
        np.testing.assert_array_equal(stored[ep.index]["observation.state"], ep.qpos)
    report = validate_dataset(ws.dataset_dir)
    assert report.ok, report.table()
    leftovers = [
        p.name for p in ws.dataset_dir.iterdir() if p.name not in ("data", "meta", "videos")
    ]
    assert leftovers == []
    assert not (ws.root / "dataset.partial").exists() and not (ws.root / "dataset.old").exists()


def test_an_error_inside_lerobot_drops_only_that_episode(
    tmp_path: Path,
    spec: DatasetSpec,
    episodes: list[RenderedEpisode],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    original = LeRobotDatasetMetadata.save_episode
    calls = [0]

    def flaky(self: LeRobotDatasetMetadata, *args: object, **kwargs: object) -> None:
        calls[0] += 1
        if calls[0] == 3:  # the third episode fails after its data and video were written
            raise OSError("disk hiccup")
        original(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(LeRobotDatasetMetadata, "save_episode", flaky)
    ws = new_workspace(tmp_path)
    w = DatasetWriter.open(ws, spec, resume=False, checkpoint_every=2)
    w.write_episode(episodes[0])
    w.write_episode(episodes[1])  # committed here
    with pytest.raises(OSError, match="disk hiccup"):
        w.write_episode(episodes[2])
    assert w.done_episodes() == {0, 1}
    w.write_episode(episodes[2])  # retried in a fresh LeRobot session
    w.close()
    assert sorted(_by_index(ws.dataset_dir)) == [0, 1, 2]
    assert validate_dataset(ws.dataset_dir, images=False).ok
