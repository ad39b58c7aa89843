"""``run_track`` end to end on a synthetic example, with assets from the ground-truth fixture.

The assets come from :mod:`tests.pipeline.track.gt_assets` (a perfect reconstruction built
from the ground truth) until ``pipeline.reconstruct`` lands. Bounds are looser than the
benchmark's targets (``benchmarks/track.py``).
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import av
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import R2R2RError
from pipeline.geometry import as_matrix, from_matrix
from pipeline.synthetic import build_example
from pipeline.task import Workspace, stage_status
from pipeline.task.sections._base import FrameRange, Pose
from pipeline.task.sections.track import BadRange, PoseFix
from pipeline.track import TrackWarning, run_track

from .gt_assets import build_gt_assets

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    src = build_example("pick_toy", size="small")
    root = tmp_path_factory.mktemp("track") / "pick_toy"
    shutil.copytree(src.root, root)
    ws = Workspace.open(root)
    build_gt_assets(ws)
    return ws


def _copy(ws: Workspace, tmp_path: Path) -> Workspace:
    dst = tmp_path / ws.root.name
    shutil.copytree(ws.root, dst)
    return Workspace.open(dst)


def _rot_err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = (
        np.trace(np.swapaxes(a[..., :3, :3], -1, -2) @ b[..., :3, :3], axis1=-2, axis2=-1) - 1
    ) / 2
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def test_tracks_the_toy_and_writes_the_format(toy: Workspace) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackWarning)
        result = run_track(toy, use_cache=False)
    assert stage_status(toy, "track") == "fresh"
    tr = np.load(toy.track_dir / "track.npz")
    demo = np.load(toy.ground_truth_dir / "demo.npz")
    F = len(demo["T_world_part"])
    assert result.frames == F and result.parts == ("toy",)
    assert tr["T_world_part"].shape == (F, 1, 7) and tr["T_cam_part"].shape == (F, 1, 7)
    assert (
        tr["confidence"].dtype == np.float32
        and tr["valid"].dtype == bool
        and tr["K"].shape == (3, 3)
    )
    assert ((tr["confidence"] >= 0) & (tr["confidence"] <= 1)).all()
    # Pose error in the camera frame (world alignment is exact with the fixture).
    parts = json.loads((toy.assets_dir / "parts.json").read_text())["parts"]
    scene = json.loads((toy.ground_truth_dir / "scene.json").read_text())
    offset = np.linalg.inv(
        as_matrix(np.asarray(scene["parts"][0]["T_world_part_scan"]))
    ) @ as_matrix(np.asarray(parts[0]["T_world_part"]))
    truth = as_matrix(demo["T_cam_part"][:, 0]) @ offset
    est = as_matrix(tr["T_cam_part"][:, 0])
    rot = _rot_err(est, truth)
    trans = np.linalg.norm(est[:, :3, 3] - truth[:, :3, 3], axis=1) / np.linalg.norm(
        parts[0]["extent"]
    )
    assert np.median(rot) < 5.0 and np.median(trans) < 0.06
    # While the hand sets the toy down the track drifts into the table, and coming out of
    # the hand it is measured on few points: those frames (about a third) are posed from the
    # hand that carries it, not valid, so the valid ones stay the accurate ones, and few
    # frames have no pose at all.
    valid = tr["valid"][:, 0]
    posed = valid | tr["carried"][:, 0]
    assert (~posed).mean() < 0.1 and (~valid).mean() < 0.45
    assert np.percentile(trans[valid], 95) < 0.5 and np.percentile(rot[valid], 95) < 8.0
    assert np.percentile(rot[posed], 95) < 8.0
    # Where a measured pose is right, the confidence says so (the app flags the rest).
    right = valid & (rot < 1.0) & (trans < 0.01)
    sure = tr["confidence"][:, 0] >= toy.load().track.min_confidence
    assert (sure & right).sum() > 0.75 * right.sum(), (right.sum(), (sure & right).sum())
    hands = np.load(toy.track_dir / "hands.npz")
    assert hands["keypoints_2d"].shape == (F, 1, 21, 2) and hands["keypoints_3d"].shape == (
        F,
        1,
        21,
        3,
    )
    events = json.loads((toy.track_dir / "events.json").read_text())
    (hand,) = events["hands"]
    assert hand["hand"] == "right" and hand["part"] == "toy"
    assert abs(hand["grasp_frame"] - scene["grasp_frame"]["right"]) <= 6
    assert hand["source"] in ("hands", "motion")
    assert all(s["stop"] > s["start"] for s in events["low_confidence"])
    report = json.loads((toy.track_dir / "report.json").read_text())
    assert report["frames"] == F and "toy" in report["frames_without_pose"]


def test_rerun_honours_fixes_and_bad_ranges_from_the_cache(toy: Workspace, tmp_path: Path) -> None:
    ws = _copy(toy, tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackWarning)
        run_track(ws)  # fills the raw cache (or reuses the copied one)
        task = ws.load()
        before = np.load(ws.track_dir / "track.npz")["T_world_part"]
        pinned = before[60, 0].copy()
        pinned[4:] += [0.01, 0.0, 0.0]
        task.track.fixes = [
            PoseFix(
                part="toy",
                frame=60,
                T_world_part=Pose(
                    wxyz=(pinned[0], pinned[1], pinned[2], pinned[3]),
                    xyz=(pinned[4], pinned[5], pinned[6]),
                ),
            )
        ]
        task.track.bad = [BadRange(part="toy", frames=FrameRange(start=10, stop=15))]
        ws.save(task)
        assert stage_status(ws, "track") == "stale"
        result = run_track(ws)
    assert result.cached
    tr = np.load(ws.track_dir / "track.npz")
    np.testing.assert_allclose(tr["T_world_part"][60, 0], from_matrix(as_matrix(pinned)), atol=1e-6)
    assert tr["confidence"][60, 0] == 1.0 and tr["valid"][60, 0]
    assert not tr["valid"][10:15, 0].any()
    # Re-smoothed around the fix: the neighbours move towards it.
    assert tr["T_world_part"][59, 0, 4] > before[59, 0, 4]
    with pytest.raises(R2R2RError, match="nope"):
        task.track.fixes = [PoseFix(part="nope", frame=1, T_world_part=Pose())]
        ws.save(task)
        run_track(ws)


def test_a_measured_pose_sinking_a_part_into_the_table_is_dropped(
    toy: Workspace, tmp_path: Path
) -> None:
    from pipeline.track._raw import RawTrack

    ws = _copy(toy, tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackWarning)
        run_track(ws)
        before = np.load(ws.track_dir / "track.npz")["T_world_part"][:, 0]
        # The hand closing on the toy takes its flow points down with it: 3 frames sink 12-20
        # mm before the pick, 3 more 15-40 mm before it is lost in the hand.
        sunk = json.loads((ws.track_dir / "report.json").read_text())["frames_sunk"]["toy"]
        assert sunk > 0
        cache = ws.cache_dir / "track_raw.npz"
        key = str(np.load(cache)["key"])
        raw = RawTrack.load(cache, key)
        assert raw is not None and len(raw.table) and raw.measured[20:23, 0].all()
        # Frames 20-22, the toy at rest before its pick, 3 cm down into the table.
        down = np.linalg.inv(raw.table[0]) @ raw.T_cam_part[20:23, 0]
        down[:, 2, 3] -= 0.03
        raw.T_cam_part[20:23, 0] = raw.table[0] @ down
        raw.save(cache, key)
        result = run_track(ws)
    assert result.cached
    report = json.loads((ws.track_dir / "report.json").read_text())
    assert report["frames_sunk"]["toy"] == sunk + 3
    after = np.load(ws.track_dir / "track.npz")
    assert not after["valid"][20:23, 0].any()
    # Filled from its neighbours, where it stood: not 3 cm down.
    assert np.abs(after["T_world_part"][20:23, 0, 6] - before[20:23, 6]).max() < 0.003


def test_a_part_mostly_of_low_confidence_is_warned_of(toy: Workspace, tmp_path: Path) -> None:
    ws = _copy(toy, tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrackWarning)
        run_track(ws)  # the raw cache
    task = ws.load()
    task.track.bad = [BadRange(part="toy", frames=FrameRange(start=20, stop=70))]
    ws.save(task)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        result = run_track(ws)
    doubt = [str(w.message) for w in seen if "low confidence" in str(w.message)]
    assert len(doubt) == 1 and "'toy'" in doubt[0] and "Track tab" in doubt[0]
    assert doubt[0] in result.warnings


def _still_video(src: Path, dst: Path, frames: int) -> None:
    """``src``'s first frame repeated ``frames`` times: a demo in which nothing moves."""
    with av.open(str(src)) as c:
        first = np.asarray(next(c.decode(video=0)).to_ndarray(format="rgb24"), dtype=np.uint8)
    h, w = first.shape[:2]
    with av.open(str(dst), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        for _ in range(frames):
            for p in s.encode(av.VideoFrame.from_ndarray(first, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def test_bad_inputs_are_clear_errors(toy: Workspace, tmp_path: Path) -> None:
    ws = _copy(toy, tmp_path)
    demo = ws.demo_path()
    good = demo.read_bytes()
    # No motion at all.
    _still_video(toy.demo_path(), demo, 30)
    with pytest.raises(R2R2RError, match="no part moves"):
        run_track(ws, use_cache=False)
    # A video of another scene (a textured wall, no scanned part in it): nothing is found.
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8).repeat(8, axis=0).repeat(8, axis=1)
    with av.open(str(demo), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = 640, 480, "yuv420p"
        for k in range(12):
            frame = np.roll(noise, 4 * k, axis=1)
            for p in s.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    with pytest.raises(R2R2RError, match="found"):
        run_track(ws, use_cache=False)
    # Empty and missing videos.
    demo.write_bytes(b"")
    with pytest.raises(R2R2RError, match="empty"):
        run_track(ws, use_cache=False)
    demo.unlink()
    with pytest.raises(R2R2RError, match="not found"):
        run_track(ws, use_cache=False)
    # The earlier good track/ is untouched by the failures.
    assert (ws.track_dir / "track.npz").is_file() and good


def test_a_part_never_found_is_searched_for_on_a_back_off(toy: Workspace) -> None:
    """A phantom part (a scan piece that is not in the video) costs few full-frame searches."""
    import dataclasses

    import cv2

    from pipeline.track._assets import demo_intrinsics, load_scene
    from pipeline.track.follow import NEVER_FOUND_MAX_EVERY, Tracker
    from pipeline.track.video import iter_frames, probe_video

    scene = load_scene(toy.assets_dir)
    rng = np.random.default_rng(0)
    real = scene.parts[0]
    phantom = dataclasses.replace(
        real,
        index=len(scene.parts),
        id=999,
        name="phantom",
        points=rng.uniform(-0.03, 0.03, (200, 3)).astype(np.float32),
        descriptors=rng.uniform(0, 255, (200, 128)).astype(np.float32),
        mesh_path=None,
    )
    scene = dataclasses.replace(scene, parts=(*scene.parts, phantom))
    info = probe_video(toy.demo_path(toy.load()))
    tracker = Tracker(scene, demo_intrinsics(scene, info.width, info.height, None))
    searches, found = 0, 0
    last = tracker.tracks[phantom.index].searched
    for bgr in iter_frames(info):
        gray = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        obs = tracker.step(gray, bgr)
        found += obs[real.index].T_cam_part is not None
        assert obs[phantom.index].T_cam_part is None
        if tracker.tracks[phantom.index].searched != last:
            searches += 1
            last = tracker.tracks[phantom.index].searched
    frames = tracker.frame + 1
    # Back-off: every 2, 4, 8, 16 frames over the first 40, then every NEVER_FOUND_MAX_EVERY.
    assert searches <= 5 + 3 + 2 + 1 + frames // NEVER_FOUND_MAX_EVERY + 1
    assert found > 0.5 * frames  # the real part is tracked all the same


def test_a_part_lost_after_it_was_found_is_searched_for_on_a_back_off(toy: Workspace) -> None:
    """A part that leaves the view (here: the video goes blank) is searched for on a doubling
    back-off, not on every periodic re-anchor (which had searched for the carried mug every
    5 frames, a full-frame SIFT each)."""
    import cv2

    from pipeline.track._assets import demo_intrinsics, load_scene
    from pipeline.track.follow import Tracker
    from pipeline.track.video import iter_frames, probe_video

    scene = load_scene(toy.assets_dir)
    info = probe_video(toy.demo_path(toy.load()))
    tracker = Tracker(scene, demo_intrinsics(scene, info.width, info.height, None))
    bgr = next(iter(iter_frames(info)))
    gray = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    assert tracker.step(gray, bgr)[0].T_cam_part is not None
    blank, blank_bgr = np.full_like(gray, 128), np.full_like(bgr, 128)
    lost, searches, last = 120, 0, tracker.tracks[0].searched
    for _ in range(lost):
        assert tracker.step(blank, blank_bgr)[0].T_cam_part is None
        if tracker.tracks[0].searched != last:
            searches, last = searches + 1, tracker.tracks[0].searched
    # Every 2, 4 and 8 frames over the first 30, then every 16: about 16 (a re-anchor's
    # search every 5 frames alone would be 24).
    assert 8 <= searches <= 18, searches


def test_a_lost_part_small_in_the_image_is_searched_for_on_an_upscaled_frame(
    toy: Workspace,
) -> None:
    """The full-frame search for a lost part its last pose put under ``ROI_PX`` across runs
    on the frame upscaled (as an ROI's crop is): the toy seen again at half its size is found
    on more of its points than at the frame's own scale."""
    import cv2

    from pipeline.track._assets import demo_intrinsics, load_scene
    from pipeline.track.follow import ROI_PX, SEARCH_UPSCALE_MAX, Tracker
    from pipeline.track.initialise import detect_features, initialise_parts
    from pipeline.track.video import iter_frames, probe_video

    scene = load_scene(toy.assets_dir)
    info = probe_video(toy.demo_path(toy.load()))
    K = demo_intrinsics(scene, info.width, info.height, None)
    tracker = Tracker(scene, K)
    bgr = next(iter(iter_frames(info)))
    gray = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    T = tracker.step(gray, bgr)[0].T_cam_part
    assert T is not None
    side = tracker._side_px(tracker._hull[0], T)
    assert side is not None and side < ROI_PX / SEARCH_UPSCALE_MAX  # small: upscaled 1.5 times
    # The same view from twice as far: the frame shrunk by half about its centre.
    h, w = gray.shape
    far = np.full_like(gray, int(np.median(gray)))
    far[h // 4 : h // 4 + h // 2, w // 4 : w // 4 + w // 2] = cv2.resize(gray, (w // 2, h // 2))
    plain = initialise_parts(detect_features(far, tracker.sift), tracker.matcher, K, [0])
    upscaled = initialise_parts(tracker._search_features(far, [0]), tracker.matcher, K, [0])
    assert 0 in upscaled
    assert upscaled[0].inliers > (plain[0].inliers if 0 in plain else 0) * 1.2


def test_a_part_tracked_back_from_a_later_pose_agrees_with_the_forward_track(
    toy: Workspace,
) -> None:
    """``track_back`` from frame 50 retraces, frame by frame, what the forward pass measured."""
    import cv2

    from pipeline.track._assets import demo_intrinsics, load_scene
    from pipeline.track.follow import Tracker, track_back
    from pipeline.track.video import iter_frames, probe_video

    scene = load_scene(toy.assets_dir)
    info = probe_video(toy.demo_path(toy.load()))
    K = demo_intrinsics(scene, info.width, info.height, None)
    part = scene.parts[0].index
    tracker = Tracker(scene, K)
    frames, forward = [], []
    for f, bgr in enumerate(iter_frames(info)):
        if f > 50:
            break
        gray = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        frames.append((gray, bgr))
        forward.append(tracker.step(gray, bgr)[part].T_cam_part)
    fwd_poses = [T for T in forward[20:] if T is not None]
    assert len(fwd_poses) == 31
    back = track_back(scene, K, part, fwd_poses[-1], frames[50:19:-1])
    assert len(back) == 30  # frames 49 down to 20, none lost
    est = np.stack([o.T_cam_part for o in back if o.T_cam_part is not None])
    fwd = np.stack(fwd_poses[-2::-1])
    assert np.median(_rot_err(est, fwd)) < 1.0
    assert np.median(np.linalg.norm(est[:, :3, 3] - fwd[:, :3, 3], axis=1)) < 0.005


def test_a_skin_coloured_part_keeps_its_corners(toy: Workspace) -> None:
    """The colour test that keeps flow corners off the hand is skipped for a part that is
    itself skin-coloured; the judgement is made once and kept."""
    import cv2

    from pipeline.track._assets import demo_intrinsics, load_scene
    from pipeline.track.follow import SKIN_HI, SKIN_LO, Tracker
    from pipeline.track.video import iter_frames, probe_video

    scene = load_scene(toy.assets_dir)
    info = probe_video(toy.demo_path(toy.load()))
    K = demo_intrinsics(scene, info.width, info.height, None)
    part = scene.parts[0].index
    bgr = next(iter(iter_frames(info)))
    gray = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    first = Tracker(scene, K)
    T = first.step(gray, bgr)[part].T_cam_part
    assert T is not None and first.tracks[part].skin_like is False  # the toy is not
    # The same frame with every pixel skin-coloured (the corners come from the grey image).
    skin = ((SKIN_LO.astype(int) + SKIN_HI) // 2).astype(np.uint8)
    tint = np.asarray(cv2.cvtColor(np.full_like(bgr, skin), cv2.COLOR_YCrCb2BGR), np.uint8)
    counts = {}
    for judged in (None, False):
        tracker = Tracker(scene, K)
        tracker.tracks[part].skin_like = judged
        assert tracker.start(part, T, gray, tint) or judged is False
        counts[judged] = len(tracker.tracks[part].points)
        assert tracker.tracks[part].skin_like is (judged is None)
    # Both anchor the scan's matched features; only the first adds its outline's corners.
    assert counts[None] >= counts[False] + 30


def _cut_off_the_head(ws: Workspace, z_cut: float = 0.085) -> None:
    """Split the fixture's toy into its body and, above ``z_cut`` (world, m), its head: a
    child part, as a colour cut of a real scan gives it."""
    import trimesh

    assets = ws.assets_dir
    doc = json.loads((assets / "parts.json").read_text())
    body = doc["parts"][0]
    T_wb = as_matrix(np.asarray(body["T_world_part"]))
    mesh = trimesh.load(assets / body["render_mesh"], force="mesh", process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    mesh.apply_transform(T_wb)
    up = mesh.triangles_center[:, 2] > z_cut
    pieces = []
    for keep in (~up, up):
        piece = mesh.submesh([np.flatnonzero(keep)], append=True)
        assert isinstance(piece, trimesh.Trimesh)
        lo, hi = piece.bounds
        piece.apply_translation(-(lo + hi) / 2)
        pieces.append((piece, (lo + hi) / 2, hi - lo))
    for i, (piece, centre, extent) in enumerate(pieces):
        folder = assets / "parts" / str(i)
        folder.mkdir(parents=True, exist_ok=True)
        for name in ("render.obj", "grasp.obj"):
            piece.export(folder / name)
        T = np.eye(4)
        T[:3, 3] = centre
        entry = dict(body, id=i, name=("body", "head")[i], parent=(None, 0)[i], groups=[i])
        entry.update(
            T_world_part=from_matrix(T).tolist(),
            extent=extent.tolist(),
            render_mesh=f"parts/{i}/render.obj",
            grasp_mesh=f"parts/{i}/grasp.obj",
        )
        doc["parts"][i : i + 1] = [entry]
    (assets / "parts.json").write_text(json.dumps(doc, indent=2))
    for name, key in (("features.npz", "part"), ("points.npz", "group")):
        with np.load(assets / name) as z:
            arrays = {k: z[k] for k in z.files}
        arrays[key] = np.where((arrays[key] == 0) & (arrays["xyz"][:, 2] > z_cut), 1, arrays[key])
        np.savez(assets / name, **arrays)


def test_a_piece_cut_from_a_carried_part_rides_on_it(toy: Workspace, tmp_path: Path) -> None:
    """The toy's head, cut off its body as a child part, moves only with the body: its joint
    is fixed and it follows the body's track, posed where and as surely as the body is."""
    ws = _copy(toy, tmp_path)
    _cut_off_the_head(ws)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TrackWarning)
        result = run_track(ws, use_cache=False)
    assert result.parts == ("body", "head")
    assert any("'head' only with 'body'" in str(w.message) for w in caught)
    assert result.riders == (("body", "head"),)
    events = json.loads((ws.track_dir / "events.json").read_text())
    (joint,) = events["joints"]
    assert (joint["parent"], joint["child"], joint["type"]) == ("body", "head", "fixed")
    tr = np.load(ws.track_dir / "track.npz")
    parts = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
    T_body, T_head = (as_matrix(np.asarray(p["T_world_part"])) for p in parts)
    T = as_matrix(tr["T_world_part"])
    assert np.allclose(T[:, 1], T[:, 0] @ np.linalg.inv(T_body) @ T_head, atol=1e-6)
    assert (tr["valid"][:, 1] == tr["valid"][:, 0]).all()
    assert np.allclose(tr["confidence"][:, 1], tr["confidence"][:, 0])
    # Either part may be the one the hand is nearest; the toy's motion gives the grasp.
    scene = json.loads((ws.ground_truth_dir / "scene.json").read_text())
    (hand,) = events["hands"]
    assert abs(hand["grasp_frame"] - scene["grasp_frame"]["right"]) <= 6


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(*(st.floats(-0.3, 0.3),) * 2, st.floats(0.3, 1.5)),
    st.floats(-0.05, 0.05),
    st.floats(-0.05, 0.05),
    st.floats(0.02, 0.4),
)
def test_the_confidence_counts_a_move_along_the_camera_ray_by_what_the_image_shows(
    centre: tuple[float, float, float], along: float, across: float, size: float
) -> None:
    """Along the ray a move scales the part's image (radius / depth of it); across, it shifts it."""
    from pipeline.track.stage import _trans_dev

    c = np.asarray(centre)
    depth = float(np.linalg.norm(c))
    ray = c / depth
    side = np.cross(ray, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, 3] = c
    T_raw = T.copy()
    T_raw[0, :3, 3] += along * ray
    T_raw[1, :3, 3] += across * side
    dev = _trans_dev(T_raw, T, np.array([True, True]), size)
    assert dev[0] == pytest.approx(abs(along) * 0.5 * size / depth, abs=1e-9)
    assert dev[1] == pytest.approx(abs(across), abs=1e-9)
    assert np.isnan(_trans_dev(T_raw, T, np.array([False, True]), size)[0])
