"""Parts from the demo's motion, on real reconstructions of the synthetic examples.

At the default cut the ``open_drawer`` drawer is one part with its cabinet (its front is
flush with the cabinet and has no colour edge the groups can cut); the demo shows it moving.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.geometry import as_matrix
from pipeline.reconstruct import run_reconstruct
from pipeline.synthetic import build_example
from pipeline.task import Workspace
from pipeline.track.motion_split import hand_masks, split_by_motion

pytestmark = pytest.mark.slow


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(cos, 1.0))))


def _example(name: str, tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """A fresh copy of the small example ``name``, for a test module to change."""
    root = tmp_path_factory.mktemp("motion") / name
    shutil.copytree(build_example(name, size="small").root, root)
    return Workspace.open(root)


@pytest.fixture(scope="module")
def drawer(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    ws = _example("open_drawer", tmp_path_factory)
    run_reconstruct(ws)
    return ws


def test_the_drawer_is_carved_off_its_cabinet_by_the_demo_motion_and_tracked(
    drawer: Workspace,
) -> None:
    before = json.loads((drawer.assets_dir / "parts.json").read_text())["parts"]
    assert [p["name"] for p in before if p["role"] == "part"] == ["part_0"]

    _, added, merged = split_by_motion(drawer, use_cache=False)

    assert added == ["moving"] and merged == []
    (edit,) = drawer.load().reconstruct.part_edits
    assert edit.op == "carve" and edit.name == "moving" and len(edit.points) > 100
    parts = {
        p["name"]: p for p in json.loads((drawer.assets_dir / "parts.json").read_text())["parts"]
    }
    assert set(parts) == {"part_0", "moving"} and parts["moving"]["parent"] == parts["part_0"]["id"]

    tr = np.load(drawer.track_dir / "track.npz")
    gt = np.load(drawer.ground_truth_dir / "demo.npz")
    scene = json.loads((drawer.ground_truth_dir / "scene.json").read_text())
    names = [str(n) for n in gt["part_names"]]
    order = [parts[n]["id"] for n in ("part_0", "moving")]
    ids = [int(i) for i in tr["part_ids"]]
    cab, mov = (ids.index(i) for i in order)
    T = as_matrix(tr["T_cam_part"])
    T_gt = as_matrix(gt["T_cam_part"])
    # In the camera frame (the same camera in both): the drawer slides out as in the truth,
    # the cabinet stays.
    move = T[-1, mov, :3, 3] - T[0, mov, :3, 3]
    move_gt = T_gt[-1, names.index("drawer"), :3, 3] - T_gt[0, names.index("drawer"), :3, 3]
    assert _angle_deg(move, move_gt) < 5.0
    assert abs(np.linalg.norm(move) / np.linalg.norm(move_gt) - 1.0) < 0.15
    assert np.linalg.norm(T[-1, cab, :3, 3] - T[0, cab, :3, 3]) < 0.01
    assert tr["valid"][:, mov].mean() > 0.95
    # Its track is right, and reads so: its measurements are compared with their own
    # smoothing, not with the slide its track follows (4 mm off it, half its frames read low).
    # The share varies with the scan: 0.63 on one of a clean-clone CI run's (the same before
    # the carry and calibration changes of 2026-12-24), over 2/3 on the others seen.
    assert (tr["confidence"][:, mov] >= drawer.load().track.min_confidence).mean() > 0.6

    events = json.loads((drawer.track_dir / "events.json").read_text())
    (joint,) = events["joints"]
    assert joint["type"] == "prismatic" and joint["child"] == "moving"
    R_cam_world = np.linalg.inv(as_matrix(tr["T_world_cam"]))[:3, :3]
    R_cam_world_gt = np.linalg.inv(as_matrix(gt["T_world_cam"]))[:3, :3]
    axis_gt = R_cam_world_gt @ np.asarray(scene["joints"][0]["axis_world"])
    assert _angle_deg(R_cam_world @ np.asarray(joint["axis_world"]), axis_gt) < 5.0
    assert [h["part"] for h in events["hands"]] == ["moving"]
    # Split once: the carved part moves as one, so the second track finds no new piece.
    report = json.loads((drawer.track_dir / "report.json").read_text())
    assert report["moving_pieces"] == []


def test_a_rigid_object_moved_whole_has_no_moving_piece(staged_toy: Path) -> None:
    report = json.loads((staged_toy / "track" / "report.json").read_text())
    assert report["moving_pieces"] == []


def test_a_hand_seen_in_several_nearby_frames_is_masked_as_once() -> None:
    angles = np.linspace(0.0, 2 * np.pi, 21, endpoint=False)
    xy = np.c_[100 + 30 * np.cos(angles), 100 + 30 * np.sin(angles)]  # 60 px across
    once = hand_masks([(10, xy)], [10], (240, 320), reach=2)[10]
    thrice = hand_masks([(8, xy), (10, xy), (12, xy)], [10], (240, 320), reach=2)[10]
    assert np.array_equal(once, thrice)
    xs = np.nonzero(once)[1]
    # Grown by a third of the keypoints' box diagonal (half on each side): one growth only.
    assert once[100, 100] == 255 and xs.max() - xs.min() <= 60 + 60 * np.sqrt(2) / 3 + 2
    assert not hand_masks([(20, xy)], [10], (240, 320), reach=2)[10].any()


@pytest.fixture(scope="module")
def finely_cut_toy(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """The toy cut at part scale 0.3: its body and pieces of it, cut apart by colour."""
    ws = _example("pick_toy", tmp_path_factory)
    task = ws.load()
    task.reconstruct.cut_scale = 0.3
    ws.save(task)
    run_reconstruct(ws)
    return ws


def test_pieces_the_demo_moves_only_with_their_parent_are_merged_into_it(
    finely_cut_toy: Workspace,
) -> None:
    ws = finely_cut_toy
    before = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
    children = [p["name"] for p in before if p["parent"] is not None]
    assert len(before) >= 2 and children

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result, added, merged = split_by_motion(ws, use_cache=False)

    # Every merged part was a child, and each got its own merge by places. A child whose
    # track drifted on its parent's drifting track kept its joint on the first pass (two of
    # five on one scan), and rides on the body tracked on the merged pieces in the next: the
    # merges go on until the last track asks for none.
    assert added == [] and merged and set(merged) <= set(children)
    assert result.riders == () and result.moving_pieces == ()
    edits = ws.load().reconstruct.part_edits
    assert [e.op for e in edits] == ["merge"] * len(merged)
    assert all(e.points and not e.groups for e in edits)  # places, which re-runs keep
    after = json.loads((ws.assets_dir / "parts.json").read_text())["parts"]
    assert len(after) == len(before) - len(merged)
    (root,) = [p for p in after if p["parent"] is None]
    # The body, tracked on the merged pieces' features too.
    tr = np.load(ws.track_dir / "track.npz")
    gt = np.load(ws.ground_truth_dir / "demo.npz")
    k = [int(i) for i in tr["part_ids"]].index(int(root["id"]))
    T, T_gt = as_matrix(tr["T_cam_part"][:, k]), as_matrix(gt["T_cam_part"][:, 0])
    # The part frame differs from the truth's by a fixed offset: compare the motions from
    # frame 0 in the camera frame (the same camera in both), which do not see it.
    rel = T @ np.linalg.inv(T[0])
    rel_gt = T_gt @ np.linalg.inv(T_gt[0])
    cos = (
        np.trace(np.swapaxes(rel[:, :3, :3], 1, 2) @ rel_gt[:, :3, :3], axis1=1, axis2=2) - 1
    ) / 2
    # The rest poses before the pick and after the drop differ by the heading the scan's own
    # points give, which varies from one reconstruction to the next: on 14 of them (13 run
    # by hand, one in CI) this median ran 0.3-3.1 deg, and the 3.1 failed CI at a bound of
    # 3. The bound sits over that scatter; the track's accuracy is the benchmark's to measure.
    # (Another CI run's 14 deg was the body never found again once set down, turned 60 deg,
    # on the frame's own scale: the search for a small lost part is upscaled since.)
    assert np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < 5.0
