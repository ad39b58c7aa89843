"""Tracking a child along its revolute joint by its texture: the hinge point and the angles."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.track.appearance import (
    Texture,
    pose_scores,
    still_scene,
    texture_score,
    usable_pixels,
)
from pipeline.track.articulation import Joint
from pipeline.track.joint_track import JointTrack, most_explaining, track_on_joint

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
SKIN_BGR = (130, 160, 220)  # inside the tracker's skin range, like a hand
WOOD_BGR = (40, 70, 110)  # a brown table, inside the skin range too


def _lever(rng: np.random.Generator) -> Texture:
    """A 12 x 3 cm plate facing the camera, painted with smooth random colours; its frame sits
    at the plate's centre."""
    nx, ny = 240, 60
    paint = cv2.GaussianBlur(rng.uniform(0, 255, (ny, nx, 3)).astype(np.float32), (0, 0), 3.0)
    paint = np.clip((paint - paint.mean()) * 4 + 128, 0, 255)
    x, y = np.meshgrid(np.linspace(-0.06, 0.06, nx), np.linspace(-0.015, 0.015, ny))
    vertices = np.c_[x.ravel(), y.ravel(), np.zeros(nx * ny)]
    normals = np.tile([0.0, 0.0, -1.0], (nx * ny, 1))
    return Texture(vertices, normals, paint.reshape(-1, 3).astype(np.float64))


def _T(yaw: float, xyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))[0]
    T[:3, 3] = xyz
    return T


def _scene(seed: int, wood: bool = False) -> dict:
    """A lever turned 50 deg about a hinge at its left end (the parent frame's z, the optical
    axis), its far end under a skin-coloured "hand" while it turns, on a grey table (noisy
    from frame to frame) or a brown one (``wood``: skin-coloured, the same in every frame)."""
    rng = np.random.default_rng(seed)
    tex = _lever(rng)
    T_cam_parent = _T(0.0, np.array([0.0, 0.0, 0.5]))
    T_pc_scan = _T(0.0, np.array([0.06, 0.0, 0.0]))  # the lever's centre; the hinge at x = 0
    hinge = np.zeros(3)
    joint = Joint("revolute", np.array([0.0, 0.0, 1.0]), hinge, np.zeros(1), 0.0)
    angles = np.r_[np.zeros(12), np.linspace(0.0, np.radians(50), 24), np.full(14, np.radians(50))]
    F = len(angles)
    if wood:
        wooden = np.clip(rng.normal(WOOD_BGR, 10, (480, 640, 3)), 0, 255).astype(np.uint8)
        table = np.broadcast_to(wooden, (F, *wooden.shape))
    else:
        table = np.clip(rng.normal([90, 110, 120], 10, (F, 480, 640, 3)), 0, 255).astype(np.uint8)
    truth = T_cam_parent[None] @ replace(joint, values=angles).motion(angles) @ T_pc_scan
    frames, hands = [], np.full((F, 1, 21, 2), np.nan)
    for f in range(F):
        img = table[f].copy()
        P = tex.vertices @ truth[f, :3, :3].T + truth[f, :3, 3]
        uv = np.round((P @ K.T)[:, :2] / P[:, 2:3]).astype(int)
        img[uv[:, 1], uv[:, 0]] = tex.colours[:, ::-1].astype(np.uint8)
        if 12 <= f < 36:  # the hand holds the lever's far end while it turns
            tip = (K @ (truth[f] @ [0.05, 0.0, 0.0, 1.0])[:3])[:2] / 0.5
            cv2.circle(img, tuple(int(v) for v in tip), 22, SKIN_BGR, -1)
            ring = np.linspace(0, 2 * np.pi, 21, endpoint=False)
            hands[f, 0] = tip + 22 * np.c_[np.cos(ring), np.sin(ring)]
        frames.append(img)
    return dict(
        tex=tex, frames=frames, hands=hands, T_cam_parent=np.repeat(T_cam_parent[None], F, 0),
        T_pc_scan=T_pc_scan, angles=angles, truth=truth, hinge=hinge, joint=joint, rng=rng,
    )  # fmt: skip


def _on_joint(
    s: dict, fitted: Joint, contact: np.ndarray | None = None, still: np.ndarray | None = None
) -> JointTrack | None:
    """:func:`track_on_joint` on scene ``s`` (its frames, lever and hand) from the flow's
    joint ``fitted``."""
    F = len(s["angles"])
    return track_on_joint(
        lambda: s["frames"], s["T_cam_parent"], np.ones(F, bool), fitted, s["T_pc_scan"],
        s["tex"], K, s["hands"], 0.124, contact, still=still,
    )  # fmt: skip


def test_the_hinge_and_the_angles_come_from_the_texture() -> None:
    s = _scene(0)
    F = len(s["angles"])
    # The flow's joint: the right axis, a hinge 4 cm off and angles a few degrees off.
    seed = s["angles"] + np.radians(s["rng"].normal(0, 3, F))
    fitted = replace(s["joint"], origin=np.array([0.03, 0.03, 0.0]), values=seed)
    out = _on_joint(s, fitted)
    assert out is not None
    assert np.linalg.norm(out.joint.origin[:2] - s["hinge"][:2]) < 0.004
    err = np.degrees(np.abs(out.joint.values - s["angles"]))
    assert np.median(err) < 0.5 and err.max() < 2.0, err.round(2)
    assert out.seen.mean() > 0.9
    # Poses from the texture beat the flow's joint in every turned frame.
    T = s["T_cam_parent"] @ out.joint.motion(out.joint.values) @ s["T_pc_scan"]
    flow = s["T_cam_parent"] @ fitted.motion(seed) @ s["T_pc_scan"]
    here = np.linalg.norm(T[:, :3, 3] - s["truth"][:, :3, 3], axis=1)
    there = np.linalg.norm(flow[:, :3, 3] - s["truth"][:, :3, 3], axis=1)
    assert here.max() < 0.004 and np.all(here[20:] < there[20:])


def test_on_a_wooden_table_the_still_scene_keeps_the_table_in_the_scores() -> None:
    """Skin colour alone takes a brown table out of the scores: a lever turned short of its
    true angle then scores on the samples near its hinge, which lie on the lever at any
    angle, alone. The table, the same before the hand comes and after it goes, counts."""
    s = _scene(5, wood=True)
    F = len(s["angles"])
    still = still_scene(iter(s["frames"]))
    assert still is not None
    # At rest after the turn, the lever 20 deg short of its angle: skin colour leaves it the
    # 40% of its samples that lie on the lever; the still scene all of them, on the table too.
    f = F - 1
    poses = s["T_cam_parent"][f] @ s["joint"].motion(s["angles"][f] - np.radians([0.0, 20.0]))
    poses = poses @ s["T_pc_scan"]
    frame = s["frames"][f]
    (true_skin, short_skin), n_skin = pose_scores(frame, usable_pixels(frame), poses, s["tex"], K)
    (true_still, short_still), n_still = pose_scores(
        frame, usable_pixels(frame, None, still), poses, s["tex"], K
    )
    assert n_still[1] > 1.3 * n_skin[1]  # the short lever's samples on the table count
    assert short_still < 0.7 * short_skin and true_still > 0.9 and true_skin > 0.9
    # And the angles come out right.
    seed = s["angles"] + np.radians(s["rng"].normal(0, 3, F))
    fitted = replace(s["joint"], origin=s["hinge"].copy(), values=seed)
    out = _on_joint(s, fitted, s["hinge"], still)
    assert out is not None
    err = np.degrees(np.abs(out.joint.values - s["angles"]))
    assert np.median(err) < 1.0 and err.max() < 2.0, err.round(2)  # the hinge 2 mm off


def test_a_turn_the_flow_under_reads_is_followed_past_the_fits_range() -> None:
    """The flow's joint saw half of the 50 deg turn: the angle grid, its range and 15 deg
    more, ends at 40 deg; the path meets that edge, the grid grows and the angles come out
    whole."""
    s = _scene(3)
    F = len(s["angles"])
    seed = 0.5 * s["angles"] + np.radians(s["rng"].normal(0, 2, F))
    fitted = replace(s["joint"], origin=s["hinge"].copy(), values=seed)
    out = _on_joint(s, fitted, s["hinge"])
    assert out is not None and out.joint.values_source == "texture"
    assert np.degrees(out.joint.values.max()) > np.degrees(seed.max()) + 15.0  # past the grid
    err = np.degrees(np.abs(out.joint.values - s["angles"]))
    assert np.median(err) < 0.5 and err.max() < 2.0, err.round(2)


def test_frames_marked_bad_are_no_evidence() -> None:
    """Frames 18-25 show the lever 25 deg off (a bad stretch of video); marked bad, their
    angles come from their neighbours."""
    s = _scene(2)
    F = len(s["angles"])
    wrong = s["angles"] + np.radians(25.0)
    T_wrong = s["T_cam_parent"] @ s["joint"].motion(wrong) @ s["T_pc_scan"]
    frames = list(s["frames"])
    for f in range(18, 26):
        img = np.clip(s["rng"].normal([90, 110, 120], 10, (480, 640, 3)), 0, 255).astype(np.uint8)
        P = s["tex"].vertices @ T_wrong[f, :3, :3].T + T_wrong[f, :3, 3]
        uv = np.round((P @ K.T)[:, :2] / P[:, 2:3]).astype(int)
        img[uv[:, 1], uv[:, 0]] = s["tex"].colours[:, ::-1].astype(np.uint8)
        frames[f] = img
    seed = s["angles"] + np.radians(s["rng"].normal(0, 3, F))
    fitted = replace(s["joint"], origin=s["hinge"].copy(), values=seed)
    bad = np.zeros(F, bool)
    bad[18:26] = True
    args = (s["T_cam_parent"], np.ones(F, bool), fitted, s["T_pc_scan"], s["tex"], K)
    trusted = track_on_joint(lambda: frames, *args, s["hands"], 0.124, s["hinge"])
    marked = track_on_joint(lambda: frames, *args, s["hands"], 0.124, s["hinge"], bad)
    assert trusted is not None and marked is not None
    off_trusted = np.degrees(np.abs(trusted.joint.values - s["angles"]))[18:26]
    off_marked = np.degrees(np.abs(marked.joint.values - s["angles"]))[18:26]
    assert off_trusted.max() > 10.0  # the bad frames pull the angle off
    assert off_marked.max() < 1.0, off_marked.round(2)
    assert not marked.seen[18:26].any()


def test_no_verdict_without_the_part_in_view() -> None:
    s = _scene(1)
    F = len(s["angles"])
    away = s["T_cam_parent"].copy()
    away[:, 0, 3] = 5.0  # the parent (and so the child) far out of the frame
    fitted = replace(s["joint"], values=s["angles"])
    out = track_on_joint(
        lambda: s["frames"], away, np.ones(F, bool), fitted, s["T_pc_scan"], s["tex"], K,
        s["hands"], 0.124,
    )  # fmt: skip
    assert out is None
    prismatic = replace(fitted, type="prismatic")
    on_a_slide = track_on_joint(
        lambda: s["frames"], s["T_cam_parent"], np.ones(F, bool), prismatic, s["T_pc_scan"],
        s["tex"], K, s["hands"], 0.124,
    )  # fmt: skip
    assert on_a_slide is None


@settings(max_examples=15, deadline=None)
@given(
    yaw=st.floats(-3.0, 3.0),
    x=st.floats(-0.1, 0.1),
    z=st.floats(0.3, 0.9),
    seed=st.integers(0, 100),
)
def test_batched_scores_match_one_at_a_time(yaw: float, x: float, z: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    tex = _lever(rng)
    frame = np.clip(rng.normal(100, 40, (480, 640, 3)), 0, 255).astype(np.uint8)
    poses = np.stack([_T(yaw + d, np.array([x, 0.01, z])) for d in (-0.2, 0.0, 0.3)])
    batch, n = pose_scores(frame, usable_pixels(frame), poses, tex, K)
    for T, b, m in zip(poses, batch, n, strict=True):
        one, k = texture_score(frame, T, tex, K)
        assert k == m
        assert (np.isnan(one) and np.isnan(b)) or abs(one - b) < 1e-9


def test_the_flows_joint_stands_when_the_texture_cannot_beat_it() -> None:
    """The flow's joint exact (the true hinge and angles): the texture's angles fit no better.
    The child's own track run 3 cm deep (as under a hand) fits worse still, so the flow's
    joint is returned to drive the child; without that track there is nothing to beat."""
    s = _scene(3)
    F = len(s["angles"])
    exact = replace(s["joint"], origin=s["hinge"].copy(), values=s["angles"].copy())
    own = s["truth"].copy()
    own[:, 2, 3] += 0.03
    args = (s["T_cam_parent"], np.ones(F, bool), exact, s["T_pc_scan"], s["tex"], K, s["hands"])
    out = track_on_joint(lambda: s["frames"], *args, 0.124, None, None, own)
    assert out is not None and out.joint.values_source == "flow"
    np.testing.assert_allclose(out.joint.values, s["angles"])
    assert out.seen.mean() > 0.9
    assert track_on_joint(lambda: s["frames"], *args, 0.124) is None


def test_frames_that_show_little_of_the_child_follow_their_neighbours() -> None:
    """Turned, the lever is held still at 50 deg; in frames 38-45 a hand over the hinge hides
    all but its far sixth at every angle, and what is left shows it 13 deg back (as the few
    samples beside a hand holding a faucet's handle matched an angle 13 deg back best). The
    well-seen frames either side outweigh those slivers: the angles hold."""
    s = _scene(4)
    F = len(s["angles"])
    wrong = s["angles"] - np.radians(13.0)
    T_wrong = s["T_cam_parent"] @ s["joint"].motion(wrong) @ s["T_pc_scan"]
    frames, hands = list(s["frames"]), s["hands"].copy()
    centre = (K @ s["T_cam_parent"][0, :3, 3])[:2] / 0.5  # the hinge's pixel
    ring = np.linspace(0, 2 * np.pi, 21, endpoint=False)
    for f in range(38, 46):
        img = np.clip(s["rng"].normal([90, 110, 120], 10, (480, 640, 3)), 0, 255).astype(np.uint8)
        P = s["tex"].vertices @ T_wrong[f, :3, :3].T + T_wrong[f, :3, 3]
        uv = np.round((P @ K.T)[:, :2] / P[:, 2:3]).astype(int)
        img[uv[:, 1], uv[:, 0]] = s["tex"].colours[:, ::-1].astype(np.uint8)
        cv2.circle(img, tuple(int(v) for v in centre), 92, SKIN_BGR, -1)
        frames[f] = img
        hands[f, 0] = centre + 92 * np.c_[np.cos(ring), np.sin(ring)]
    seed = s["angles"] + np.radians(s["rng"].normal(0, 2, F))
    fitted = replace(s["joint"], origin=s["hinge"].copy(), values=seed)
    out = track_on_joint(
        lambda: frames, s["T_cam_parent"], np.ones(F, bool), fitted, s["T_pc_scan"], s["tex"],
        K, hands, 0.124, s["hinge"],
    )  # fmt: skip
    assert out is not None and out.joint.values_source == "texture"
    off = np.degrees(np.abs(out.joint.values - s["angles"]))
    assert off[38:46].max() < 2.0, off[36:48].round(2)
    assert np.median(off) < 0.5


def test_a_frame_showing_little_of_the_child_is_less_sure() -> None:
    """Equal scores, but frames 10-19 show a quarter of the child's usual samples: they read
    half as sure; frames with no verdict decay from 0.4 with their distance from one."""
    F = 40
    joint = Joint("revolute", np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(F), 0.0)
    score, samples = np.full(F, 0.6), np.full(F, 400)
    samples[10:20] = 100
    seen = np.ones(F, bool)
    seen[30:] = False
    score[30:] = np.nan
    conf = JointTrack(joint, score, samples, seen).confidence()
    assert conf.dtype == np.float32 and np.allclose(conf[:10], 1.0)
    assert np.allclose(conf[10:20], 0.5)
    assert conf[30] < 0.4 and np.all(np.diff(conf[30:]) < 0)
    # More samples than usual add nothing: the share is capped at 1.
    samples[20:30] = 4000
    assert np.allclose(JointTrack(joint, score, samples, seen).confidence()[20:30], 1.0)


def test_of_joints_on_three_axes_the_true_one_explains_the_video_best() -> None:
    """The flow's axis tilted 40 deg off the lever's (as rotations measured under a hand
    came out on two faucet scans), the lever's own and one in its plane: the track on the
    true axis explains the frames best and is the one kept, its angles right."""
    s = _scene(1)
    F = len(s["angles"])
    tilt = np.radians(40.0)
    axes = {
        "tilted": np.array([0.0, -np.sin(tilt), np.cos(tilt)]),
        "true": np.array([0.0, 0.0, 1.0]),
        "in plane": np.array([1.0, 0.0, 0.0]),
    }
    tracks = {}
    for name, axis in axes.items():
        fitted = replace(
            s["joint"], axis=axis, origin=np.array([0.01, 0.01, 0.0]), values=s["angles"]
        )
        tracks[name] = _on_joint(s, fitted)
    best = most_explaining(tracks.values())
    assert best is not None and best is tracks["true"]
    err = np.degrees(np.abs(best.joint.values - s["angles"]))
    assert np.median(err) < 0.5 and err.max() < 2.0, err.round(2)
    # Held still, a track is no turn, whatever it scores.
    still = replace(best, joint=replace(best.joint, values=np.zeros(F)))
    assert most_explaining([still, tracks["tilted"]]) is tracks["tilted"]
    assert most_explaining([still]) is still


def test_a_hint_seeded_the_wrong_way_is_followed_the_right_way_from_its_mirror() -> None:
    """The share of tilted rotations about a hint can turn against the true turn (a small
    faucet's: 20 deg one way about the vertical, the handle 57 deg the other). Seeded so, the
    track misses the turn; seeded with the values negated, as the track stage also seeds
    each hint, it follows it, and it explains the video best."""
    s = _scene(2)
    F = len(s["angles"])
    wrong = -0.8 * s["angles"] + np.radians(s["rng"].normal(0, 2, F))
    fitted = replace(s["joint"], origin=np.array([0.01, 0.01, 0.0]), values=wrong)
    ahead, mirrored = _on_joint(s, fitted), _on_joint(s, replace(fitted, values=-wrong))
    assert mirrored is not None and most_explaining([ahead, mirrored]) is mirrored

    def err(t: JointTrack) -> np.ndarray:
        values = t.joint.values * np.sign(t.joint.axis @ s["joint"].axis)
        return np.degrees(np.abs(values - s["angles"]))

    assert np.median(err(mirrored)) < 0.5 and err(mirrored).max() < 2.0, err(mirrored).round(2)
    assert ahead is None or np.median(err(ahead)) > 5.0


def test_the_angle_holds_the_flows_while_the_child_is_still_at_the_start() -> None:
    """Before the turn the lever shows with its colours washed out (the scan's texture
    matching it poorly, as on a small faucet scan), and a copy of it turned 40 deg about
    the hinge shows clean beside it: the texture alone would hold 40 deg there. The flow
    measures the still lever well, and the angles keep to it until it starts to turn."""
    s = _scene(2)
    F = len(s["angles"])
    ghost = s["T_cam_parent"][0] @ s["joint"].motion(np.radians(40.0))[0] @ s["T_pc_scan"]
    rng = np.random.default_rng(7)
    for f in range(12):  # the still frames
        img = s["frames"][f]
        for T, colours in (
            (ghost, s["tex"].colours),
            (
                s["truth"][f],
                0.4 * s["tex"].colours + 0.6 * rng.uniform(0, 255, s["tex"].colours.shape),
            ),
        ):
            P = s["tex"].vertices @ T[:3, :3].T + T[:3, 3]
            uv = np.round((P @ K.T)[:, :2] / P[:, 2:3]).astype(int)
            img[uv[:, 1], uv[:, 0]] = colours[:, ::-1].astype(np.uint8)
    seed = s["angles"] + np.radians(s["rng"].normal(0, 0.5, F))  # the still lever's within 1 deg
    fitted = replace(s["joint"], origin=s["hinge"].copy(), values=seed)
    out = _on_joint(s, fitted, s["hinge"])
    assert out is not None and out.joint.values_source == "texture"
    err = np.degrees(np.abs(out.joint.values - s["angles"]))
    assert err[:8].max() < 2.0 and np.median(err[12:]) < 1.0, err.round(2)
