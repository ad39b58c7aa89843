"""Render-and-compare: a part's texture at a pose against the frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.geometry import as_matrix
from pipeline.task import Workspace
from pipeline.track._assets import load_scene
from pipeline.track.appearance import (
    DRIFT_SHARE,
    Texture,
    drifted,
    hand_mask,
    load_texture,
    pose_scores,
    still_scene,
    texture_score,
    usable_pixels,
)
from pipeline.track.video import iter_frames, probe_video

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def _painted_square(rng: np.random.Generator) -> Texture:
    """A 10 cm square facing the camera, painted with smooth random colours."""
    n = 200
    paint = cv2.GaussianBlur(rng.uniform(0, 255, (n, n, 3)).astype(np.float32), (0, 0), 4.0)
    paint = (paint - paint.mean()) * 4 + 128
    g = np.linspace(-0.05, 0.05, n)
    x, y = np.meshgrid(g, g)
    vertices = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    normals = np.tile([0.0, 0.0, -1.0], (n * n, 1))
    return Texture(vertices, normals, np.clip(paint.reshape(-1, 3), 0, 255).astype(np.float64))


def _pose(x: float, y: float, z: float, yaw_deg: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.0, np.radians(yaw_deg)]))[0]
    T[:3, 3] = [x, y, z]
    return T


def _render(texture: Texture, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A BGR frame: the square's colours splatted at ``T`` over a brown, noisy table."""
    img = np.clip(rng.normal([40, 70, 110], 12, (480, 640, 3)), 0, 255).astype(np.uint8)
    P = texture.vertices @ T[:3, :3].T + T[:3, 3]
    uv = P @ K.T
    uv = np.round(uv[:, :2] / uv[:, 2:3]).astype(int)
    img[uv[:, 1], uv[:, 0]] = texture.colours[:, ::-1].astype(np.uint8)
    return img


def test_the_right_pose_scores_high_and_a_drifted_one_low() -> None:
    rng = np.random.default_rng(0)
    tex = _painted_square(rng)
    truth = _pose(0.0, 0.0, 0.5)
    frame = _render(tex, truth, rng)
    right, n = texture_score(frame, truth, tex, K)
    assert right > 0.8 and n > 10_000
    slid, _ = texture_score(frame, _pose(0.04, 0.02, 0.5), tex, K)  # 40% of its size off
    turned, _ = texture_score(frame, _pose(0.0, 0.0, 0.5, yaw_deg=40.0), tex, K)
    deeper, _ = texture_score(frame, _pose(0.0, 0.0, 0.75), tex, K)  # drifted away in depth
    assert max(slid, turned, deeper) < DRIFT_SHARE * right
    good = [right, 0.95 * right] * 4
    scores = np.array([np.nan, *good, slid, turned, deeper, np.nan, right])
    # A frame with no verdict after a drifted one is suspect, until one passes ...
    assert drifted(scores).tolist() == [False] * 9 + [True] * 4 + [False]
    # ... or the part is lost (it is found afresh after).
    measured = np.ones(len(scores), bool)
    measured[12] = False
    assert not drifted(scores, measured=measured)[12]
    # A fair score on a sliver of the part beside the hand does not clear a drift ...
    samples = np.full(len(scores), n)
    samples[-1] = n // 10
    assert drifted(scores, samples)[-1]
    # ... nor does a middling one on the whole part.
    scores[-1] = 0.6 * right
    assert drifted(scores)[-1]


def test_the_hand_is_left_out_and_a_hidden_part_gives_no_verdict() -> None:
    rng = np.random.default_rng(1)
    tex = _painted_square(rng)
    T = _pose(0.0, 0.0, 0.5)
    frame = _render(tex, T, rng)
    # A hand over the whole square: its hull covers every sample.
    corners = np.array([[200.0, 120.0], [440.0, 120.0], [440.0, 360.0], [200.0, 360.0]])
    hand = np.concatenate([corners, np.repeat(corners[:1], 17, axis=0)])[None]
    mask = hand_mask((480, 640), hand)
    assert mask[240, 320] == 255 and mask[10, 10] == 0
    s, n = texture_score(frame, T, tex, K, mask)
    assert np.isnan(s) and n == 0
    assert not drifted(np.array([0.9, np.nan, 0.85])).any()
    # A part out of view has no verdict either.
    s, n = texture_score(frame, _pose(2.0, 0.0, 0.5), tex, K)
    assert np.isnan(s) and n == 0
    # An unseen hand masks nothing.
    assert not hand_mask((480, 640), np.full((1, 21, 2), np.nan)).any()


def test_a_skin_coloured_table_stays_in_the_scores_and_a_skin_coloured_hand_does_not() -> None:
    rng = np.random.default_rng(2)
    tex = _painted_square(rng)
    table = np.clip(rng.normal([40, 70, 110], 12, (480, 640, 3)), 0, 255).astype(np.uint8)

    def frame(x: float, hand: bool) -> np.ndarray:
        img = _render(tex, _pose(x, 0.0, 0.5), rng)  # the brown table is skin-coloured
        img[table_rows, :] = table[table_rows, :]  # the same table in every frame, but noisy
        if hand:
            cv2.circle(img, (450, 240), 40, (120, 160, 225), -1)  # a skin-coloured blob
        return img

    table_rows = slice(400, 480)
    video = (
        [frame(0.0, False)] * 5 + [frame(0.03, True) for _ in range(10)] + [frame(0.08, False)] * 5
    )
    still = still_scene(iter(video))
    assert still is not None and still.shape == (2, 480, 640, 3)
    mid = video[7]
    without, with_still = usable_pixels(mid), usable_pixels(mid, None, still)
    assert without[table_rows].mean() < 0.2  # skin colour alone takes the table out ...
    assert with_still[table_rows].mean() > 0.95  # ... the still scene keeps it in
    blob = np.zeros((480, 640), np.uint8)
    cv2.circle(blob, (450, 240), 36, 255, -1)
    assert not with_still[blob > 0].any()  # the hand, which came and went, is left out
    # The square's own samples are usable either way.
    s, n = pose_scores(mid, with_still, _pose(0.03, 0.0, 0.5)[None], tex, K)
    assert s[0] > 0.9 and n[0] > 0.9 * len(tex.vertices)
    # Too short a video to have a scene before and after the hand: None.
    assert still_scene(iter(video[:8])) is None


def test_on_a_real_scan_the_tracked_pose_beats_a_slid_one(staged_toy: Path) -> None:
    ws = Workspace.open(staged_toy)
    scene = load_scene(ws.assets_dir)
    part = scene.parts[0]
    assert part.render_path is not None
    tex = load_texture(part.render_path)
    assert tex is not None and np.ptp(tex.colours) > 50  # the baked texture, not a flat colour
    tr = np.load(ws.track_dir / "track.npz")
    frame = next(iter(iter_frames(probe_video(ws.demo_path(ws.load())))))
    T = as_matrix(tr["T_cam_part"][0, 0])
    right, _ = texture_score(frame, T, tex, tr["K"])
    slid = T.copy()
    slid[:3, 3] += T[:3, :3] @ np.array([0.6 * part.size, 0.0, 0.0])
    wrong, _ = texture_score(frame, slid, tex, tr["K"])
    assert right > 0.2 and wrong < DRIFT_SHARE * right, (right, wrong)


def _ncc_by_definition(
    frame: np.ndarray, usable: np.ndarray, T: np.ndarray, tex: Texture
) -> tuple[float, int]:
    """The score spelled out for one pose: project, keep the facing, in-view, usable vertices,
    then the zero-mean NCC over RGB of their colours with the frame's under them."""
    cam = tex.vertices @ T[:3, :3].T + T[:3, 3]
    front = ((tex.normals @ T[:3, :3].T) * cam).sum(axis=1) < 0
    front &= cam[:, 2] > 1e-3
    uv = cam[front] @ K.T
    x = np.rint(uv[:, 0] / uv[:, 2]).astype(int)
    y = np.rint(uv[:, 1] / uv[:, 2]).astype(int)
    inside = (x >= 0) & (x < 640) & (y >= 0) & (y < 480)
    if inside.sum() < 200:
        return float("nan"), int(inside.sum())
    x, y = x[inside], y[inside]
    keep = usable[y, x]
    if keep.sum() < 200:
        return float("nan"), int(keep.sum())
    a = frame[y[keep], x[keep]][:, ::-1].astype(np.float64)
    b = tex.colours[front][inside][keep]
    a, b = (a - a.mean(axis=0)).ravel(), (b - b.mean(axis=0)).ravel()
    return float(a @ b / np.sqrt((a @ a) * (b @ b))), int(keep.sum())


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(-0.15, 0.15),
    z=st.floats(0.3, 1.0),
    yaw=st.floats(-180.0, 180.0),
    tilt=st.floats(-80.0, 80.0),
    seed=st.integers(0, 1000),
)
def test_batched_scores_are_the_ncc_by_definition(
    x: float, z: float, yaw: float, tilt: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    tex = _painted_square(rng)
    frame = _render(tex, _pose(0.0, 0.0, 0.5), rng)
    usable = usable_pixels(frame)
    usable[:, :200] = False  # a region the score must leave out
    poses = []
    for d in (0.0, 7.0, -20.0):
        T = _pose(x, 0.01, z, yaw + d)
        T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([np.radians(tilt), 0.0, 0.0]))[0]
        poses.append(T)
    scores, samples = pose_scores(frame, usable, np.stack(poses), tex, K)
    for T, s, n in zip(poses, scores, samples, strict=True):
        want, m = _ncc_by_definition(frame, usable, T, tex)
        # float32 projection: a vertex on a pixel boundary may round the other way.
        assert abs(int(n) - m) <= max(2, m // 500)
        assert (np.isnan(want) and np.isnan(s)) or abs(s - want) < 1e-3, (s, want)
