"""A part lost under the hand that carries it follows the hand's palm."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.track.carry import PALM, CarrySpan, carry_losses

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
Z = 0.6  # metres: the part's depth, kept constant so only the image path is tested
F, LOST, FOUND = 60, 15, 45  # frames LOST .. FOUND - 1 are lost
PICK, DROP = 20, 40
SIZE = 0.1
OFFSET = np.array([-20.0, -30.0])  # palm centre minus the part centre, px, while carried


def _ease(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _part_uv() -> np.ndarray:
    """``(F, 2)`` still, carried along an arc (lifted in the image) from PICK to DROP, still."""
    s = _ease((np.arange(F) - PICK) / (DROP - PICK))
    uv0, uv1 = np.array([300.0, 300.0]), np.array([420.0, 200.0])
    uv = uv0 + s[:, None] * (uv1 - uv0)
    uv[:, 1] -= 40.0 * np.sin(np.pi * s)
    return uv


def _poses(uv: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(uv), 1, 1))
    T[:, :3, 3] = Z * (np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(K).T)
    return T


def _hand(palm: np.ndarray, tips: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(F, 1, 21, 2)`` keypoints: the palm's around ``palm``, the fingertips at ``tips``."""
    kp = np.repeat(palm[:, None, :], 21, axis=1) + rng.normal(0.0, 0.5, (F, 21, 2))
    pattern = np.array([[0, 25], [-12, 18], [-10, -5], [0, -8], [8, -6], [15, -2]], float)
    kp[:, list(PALM)] += pattern[None]
    kp[:, [4, 8]] = tips[:, None, :] + rng.normal(0.0, 0.5, (F, 2, 2))
    return kp[:, None]


def _pick_and_place(
    rng: np.random.Generator, gain: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth, the linear gap fill and the hand of a pick-and-place lost under the hand.

    The palm's image moves ``gain`` times the part's while it carries it (1: rigidly)."""
    uv = _part_uv()
    palm = uv[PICK] + gain * (uv - uv[PICK]) + OFFSET
    approach = _ease((np.arange(F) - 5) / (PICK - 2 - 5))  # arrives, pauses, then picks
    palm[:PICK] = (1 - approach[:PICK, None]) * np.array([150.0, 150.0]) + approach[:PICK, None] * (
        uv[PICK] + OFFSET
    )
    leave = _ease((np.arange(F) - (DROP + 2)) / 13.0)  # pauses, then withdraws
    palm[DROP:] = (1 - leave[DROP:, None]) * palm[DROP] + leave[DROP:, None] * np.array(
        [550.0, 100.0]
    )
    tips = np.where((np.arange(F) < PICK)[:, None], palm - OFFSET, uv)
    tips[DROP:] = uv[DROP] + palm[DROP:] - palm[DROP]
    return _poses(uv), _poses(_lerp_fill(uv, LOST, FOUND)), _hand(palm, tips, rng)


def _lerp_fill(x: np.ndarray, a: int, b: int) -> np.ndarray:
    """``x`` with frames ``[a, b)`` filled linearly between ``x[a - 1]`` and ``x[b]``, as the
    smoother's gap fill does."""
    out = np.array(x, copy=True)
    s = ((np.arange(a, b) - (a - 1)) / (b - a + 1))[:, None]
    out[a:b] = (1 - s) * x[a - 1] + s * x[b]
    return out


def _uv(T: np.ndarray) -> np.ndarray:
    c = T[:, :3, 3]
    return (c @ K.T)[:, :2] / c[:, 2:3]


def _valid() -> np.ndarray:
    valid = np.ones(F, bool)
    valid[LOST:FOUND] = False
    return valid


def test_a_carried_part_follows_the_palm_across_the_loss() -> None:
    truth, fill, kp = _pick_and_place(np.random.default_rng(0))
    out, spans = carry_losses(fill, _valid(), SIZE, kp, K, part=3)
    assert spans == [CarrySpan(part=3, hand=0, start=LOST, stop=FOUND)]
    err = np.linalg.norm(_uv(out) - _uv(truth), axis=1)
    err_fill = np.linalg.norm(_uv(fill) - _uv(truth), axis=1)
    assert err[LOST:FOUND].max() < 4.0, err[LOST:FOUND].max()
    assert err_fill[LOST:FOUND].max() > 25.0  # the arc the linear fill cuts across
    # Still until the pick and after the drop, as the truth is.
    assert np.allclose(out[LOST : PICK - 2, :3, 3], truth[LOST - 1, :3, 3], atol=1e-3)
    # Measured frames are left alone.
    assert np.array_equal(out[:LOST], fill[:LOST]) and np.array_equal(out[FOUND:], fill[FOUND:])


def test_a_grip_that_slides_is_still_carried_from_its_pauses() -> None:
    """The palm slides 35 px along the part over the carry, so the pair of frames whose palm
    displacement matches the part's best lies mid-motion, where the palm is too fast for a
    drop; the pick and drop at the palm's pauses still pass, and are chosen."""
    rng = np.random.default_rng(5)
    truth, fill, kp = _pick_and_place(rng)
    slide = np.clip((np.arange(F) - PICK) / (DROP - PICK), 0.0, 1.0)[:, None] * [35.0, 0.0]
    kp[:, 0] += slide[:, None, :]
    kp[:, 0, [4, 8]] -= slide[:, None, :]  # the fingertips stay on the part
    out, spans = carry_losses(fill, _valid(), SIZE, kp, K)
    assert spans == [CarrySpan(part=0, hand=0, start=LOST, stop=FOUND)]
    err = np.linalg.norm(_uv(out) - _uv(truth), axis=1)[LOST:FOUND]
    err_fill = np.linalg.norm(_uv(fill) - _uv(truth), axis=1)[LOST:FOUND]
    assert err.max() < 0.5 * err_fill.max(), (err.max(), err_fill.max())


def test_a_still_part_under_a_passing_hand_stays_still() -> None:
    rng = np.random.default_rng(1)
    uv = np.tile([300.0, 300.0], (F, 1))
    T = _poses(uv)
    palm = np.linspace([100.0, 280.0], [520.0, 280.0], F)  # sweeps across the part
    out, spans = carry_losses(T, _valid(), SIZE, _hand(palm, palm - OFFSET, rng), K)
    assert spans == [] and np.array_equal(out, T)


def test_a_hand_that_does_not_explain_the_motion_is_not_followed() -> None:
    _, fill, kp = _pick_and_place(np.random.default_rng(2))
    # The same hand, but its palm goes the other way during the loss.
    kp_wrong = kp.copy()
    mid = np.arange(LOST, FOUND)
    centre = kp[LOST - 1, 0, list(PALM)].mean(0)
    kp_wrong[mid, 0] = (
        2 * centre - kp[mid, 0] + (kp[mid, 0] - kp[mid, 0].mean(1, keepdims=True)) * 2
    )
    out, spans = carry_losses(fill, _valid(), SIZE, kp_wrong, K)
    assert spans == [] and np.array_equal(out, fill)


def test_no_hand_in_the_loss_means_no_carry() -> None:
    _, fill, kp = _pick_and_place(np.random.default_rng(3))
    kp[LOST:FOUND] = np.nan
    out, spans = carry_losses(fill, _valid(), SIZE, kp, K)
    assert spans == [] and np.array_equal(out, fill)


@pytest.mark.parametrize(
    ("seed", "gain"),
    [
        (4, 1.0),
        # The full-size toy's image moved 0.55-0.7 times its palm's when its measurements
        # began to drift in the hand: that is still moving with the palm (at the carry's
        # scale), so the loss needs no pick at a pause.
        (7, 1.8),
    ],
)
def test_a_part_lost_while_already_in_the_hand_is_carried_from_the_loss(
    seed: int, gain: float
) -> None:
    truth, _, kp = _pick_and_place(np.random.default_rng(seed), gain=gain)
    lost = PICK + 5  # the hand has the part, and it moves with the palm, when it is lost
    valid = np.ones(F, bool)
    valid[lost:FOUND] = False
    fill = truth.copy()
    uv = _uv(truth)
    fill[lost:FOUND] = _poses(_lerp_fill(uv, lost, FOUND)[lost:FOUND])
    out, spans = carry_losses(fill, valid, SIZE, kp, K)
    assert spans == [CarrySpan(part=0, hand=0, start=lost, stop=FOUND)]
    err = np.linalg.norm(_uv(out) - uv, axis=1)[lost:FOUND]
    assert err.max() < 4.0, err.max()


def test_a_lifted_part_keeps_its_depth_on_the_plane_of_its_pick_and_drop() -> None:
    """A camera looking 50 deg down at the table; the part is lifted 6 cm on its way, which
    moves it along the rays as much as across them: the lerp of the end depths misses the
    lift, the vertical plane through the pick and the drop (with the image) does not."""
    tilt = np.radians(50.0)
    up = np.array([0.0, -np.sin(tilt), -np.cos(tilt)])  # the world's up, camera frame
    s = _ease((np.arange(F) - PICK) / (DROP - PICK))
    a, b = np.array([-0.06, 0.04, 0.62]), np.array([0.08, -0.02, 0.55])
    p = a + s[:, None] * (b - a) + (0.06 * np.sin(np.pi * s))[:, None] * up
    truth = np.tile(np.eye(4), (F, 1, 1))
    truth[:, :3, 3] = p
    uv = _uv(truth)
    palm = uv + OFFSET
    palm[:PICK] = uv[PICK] + OFFSET  # on the part from before the loss: it pauses, then picks
    palm[DROP:] = uv[DROP] + OFFSET
    kp = _hand(palm, palm - OFFSET, np.random.default_rng(2))
    fill = truth.copy()
    fill[LOST:FOUND, :3, 3] = _lerp_fill(p, LOST, FOUND)[LOST:FOUND]
    lerp, _ = carry_losses(fill, _valid(), SIZE, kp, K)
    plane, spans = carry_losses(fill, _valid(), SIZE, kp, K, up=up)
    assert len(spans) == 1
    err = np.linalg.norm(plane[LOST:FOUND, :3, 3] - p[LOST:FOUND], axis=1)
    err_lerp = np.linalg.norm(lerp[LOST:FOUND, :3, 3] - p[LOST:FOUND], axis=1)
    assert err_lerp.max() > 0.03 and err.max() < 0.25 * err_lerp.max(), (err.max(), err_lerp.max())
    assert np.allclose(_uv(plane)[LOST:FOUND], _uv(lerp)[LOST:FOUND])  # the same image path


def _drifting_into_the_loss(
    truth: np.ndarray, lost: int, drifted: int, px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validity, true image path and measured track of a part lost from ``lost`` to FOUND,
    whose last ``drifted`` poses before the loss drift ``px`` more each frame (the gap filled
    linearly from the last of them)."""
    valid = np.ones(F, bool)
    valid[lost:FOUND] = False
    uv = _uv(truth)
    seen_uv = uv.copy()
    seen_uv[lost - drifted : lost] += np.outer(np.arange(1, drifted + 1), [px, 0.0])
    return valid, uv, _poses(_lerp_fill(seen_uv, lost, FOUND))


def test_the_drifting_poses_before_a_loss_into_the_hand_are_carried_with_it() -> None:
    """The part goes into the hand: its last four poses before the loss drift 8-32 px off as
    the patch it is measured on shrinks, their reprojection error rising to 3x the median.
    Those join the loss and are carried with it; without the errors they stay as measured,
    and the carry (from the drifted pose, which does not move with the palm) is not made."""
    truth, _, kp = _pick_and_place(np.random.default_rng(4))
    lost, drifted = PICK + 5, 4
    valid, uv, measured = _drifting_into_the_loss(truth, lost, drifted, 8.0)
    error_px = np.full(F, 0.4)
    error_px[lost - drifted : lost] = np.linspace(0.9, 1.3, drifted)
    before, spans_before = carry_losses(measured, valid, SIZE, kp, K)
    out, spans = carry_losses(measured, valid, SIZE, kp, K, error_px=error_px)
    assert spans_before == []
    assert spans == [CarrySpan(part=0, hand=0, start=lost - drifted, stop=FOUND)]
    err = np.linalg.norm(_uv(out) - uv, axis=1)[lost - drifted : FOUND]
    err_before = np.linalg.norm(_uv(before) - uv, axis=1)[lost - drifted : FOUND]
    assert err.max() < 4.0 and err_before.max() > 25.0, (err.max(), err_before.max())
    # A frame with no measured error (a user's fix) next to the loss is never taken in.
    fixed = error_px.copy()
    fixed[lost - 1] = np.inf
    _, spans_fixed = carry_losses(measured, valid, SIZE, kp, K, error_px=fixed)
    assert all(s.start >= lost for s in spans_fixed)
    # A loss the hand does not carry keeps its neighbours as they were.
    kp[lost - drifted : FOUND] = np.nan
    same, none = carry_losses(measured, valid, SIZE, kp, K, error_px=error_px)
    assert none == [] and np.array_equal(same, measured)


def test_a_part_whose_image_moves_less_than_the_palm_is_carried_at_that_scale() -> None:
    """A hand nearer the camera than the part (or turning it as it carries it) moves its
    palm 1.6 times as far in the image as the part: the palm's path is followed, scaled."""
    truth, fill, kp = _pick_and_place(np.random.default_rng(6), gain=1.6)
    out, spans = carry_losses(fill, _valid(), SIZE, kp, K)
    assert spans == [CarrySpan(part=0, hand=0, start=LOST, stop=FOUND)]
    err = np.linalg.norm(_uv(out) - _uv(truth), axis=1)[LOST:FOUND]
    err_fill = np.linalg.norm(_uv(fill) - _uv(truth), axis=1)[LOST:FOUND]
    assert err.max() < 4.0 and err_fill.max() > 25.0, (err.max(), err_fill.max())
    # A palm moving 3 times as far is past what a scale explains: no carry.
    _, fill, kp = _pick_and_place(np.random.default_rng(6), gain=3.0)
    out, spans = carry_losses(fill, _valid(), SIZE, kp, K)
    assert spans == [] and np.array_equal(out, fill)


def test_a_drift_is_carried_from_where_its_error_began_to_rise() -> None:
    """The last eight poses before the loss drift, 6 px more each frame; their error rises
    from the median, and only the last four are over twice it. All eight join the loss."""
    truth, _, kp = _pick_and_place(np.random.default_rng(7))
    lost, drifted = PICK + 10, 8
    valid, uv, measured = _drifting_into_the_loss(truth, lost, drifted, 6.0)
    error_px = 0.4 + np.random.default_rng(8).uniform(-0.02, 0.02, F)
    error_px[lost - drifted : lost] = np.linspace(0.5, 1.2, drifted)
    out, spans = carry_losses(measured, valid, SIZE, kp, K, error_px=error_px)
    assert spans == [CarrySpan(part=0, hand=0, start=lost - drifted, stop=FOUND)]
    err = np.linalg.norm(_uv(out) - uv, axis=1)[lost - drifted : FOUND]
    assert err.max() < 4.0, err.max()


def test_a_pick_is_where_the_palm_pauses_not_where_it_moves_at_its_carrying_speed() -> None:
    """A long, slow carry, its palm rising 20 px as it lifts while the part's image moves
    straight across: the palm's path from its pause misses the part's by the rise, while
    from mid-carry, scaled up, it matches it. The palm there moves at its top speed, well
    under 5% of the travel a frame: no pause, so no pick (it was one, 10 frames late)."""
    lost, found, pick = 10, 50, 18
    t = np.arange(F)
    uv = np.array([250.0, 300.0]) + np.clip((t - pick) / (F - pick), 0, 1)[:, None] * [210.0, 0.0]
    rise = np.clip((t - pick) / 8, 0, 1)[:, None] * [0.0, -20.0]
    palm = uv[pick] + 1.43 * (uv - uv[pick]) + rise + OFFSET
    approach = _ease((t - 2) / (pick - 6))[:pick, None]
    palm[:pick] = (1 - approach) * np.array([120.0, 150.0]) + approach * (uv[pick] + OFFSET)
    tips = np.where((t < pick)[:, None], palm - OFFSET, uv)
    valid = np.ones(F, bool)
    valid[lost:found] = False
    fill = _poses(uv)
    fill[lost:found] = _poses(_lerp_fill(uv, lost, found)[lost:found])
    out, spans = carry_losses(fill, valid, SIZE, _hand(palm, tips, np.random.default_rng(9)), K)
    assert spans == [CarrySpan(part=0, hand=0, start=lost, stop=found)]
    moved = np.linalg.norm(_uv(out) - uv[lost - 1], axis=1)
    assert abs(int(np.flatnonzero(moved > 1.0)[0]) - pick) <= 1
    assert np.linalg.norm(_uv(out) - uv, axis=1)[lost:found].max() < 12.0  # the rise's, at most


def test_two_losses_a_misfit_re_find_apart_are_carried_as_one() -> None:
    """Mid-carry, the part is found again for six frames on points that slid with the
    fingers: 5-30 px off, at three times the median error. The losses either side of them
    are one loss; carried whole, the re-find's frames follow the palm too."""
    truth, _, kp = _pick_and_place(np.random.default_rng(10))
    uv = _uv(truth)
    refind = np.arange(PICK + 5, PICK + 11)
    valid = _valid()
    valid[refind] = True
    seen_uv = uv.copy()
    seen_uv[refind] += np.outer(np.linspace(5.0, 30.0, len(refind)), [1.0, 0.0])
    for a, b in ((LOST, refind[0]), (refind[-1] + 1, FOUND)):  # each loss filled linearly
        seen_uv = _lerp_fill(seen_uv, a, b)
    error_px = np.full(F, 0.4)
    error_px[refind] = 1.2
    out, spans = carry_losses(_poses(seen_uv), valid, SIZE, kp, K, error_px=error_px)
    assert spans == [CarrySpan(part=0, hand=0, start=LOST, stop=FOUND)]
    err = np.linalg.norm(_uv(out) - uv, axis=1)[LOST:FOUND]
    assert err.max() < 4.0, err.max()
    # Without the errors, the re-find is a measurement: each loss is carried on its own.
    _, apart = carry_losses(_poses(seen_uv), valid, SIZE, kp, K)
    assert all(s.stop <= refind[0] or s.start > refind[-1] for s in apart)


def test_the_weak_measurements_after_a_drop_are_carried_to_the_first_firm_one() -> None:
    """Put down and still under the withdrawing hand, the part is first measured on the few
    points the hand leaves (a quarter of its usual inliers) and those poses are off, 12 px
    falling to 0 (the full-size mug's, 8.5 deg), with a frame lost among them. The carry
    runs on to the first firm measurement, though the hand is out of view by then, and holds
    the part where that puts it; without the inliers it ends on the first weak one, and
    carries the part to it."""
    truth, fill, kp = _pick_and_place(np.random.default_rng(11))
    uv = _uv(truth)
    weak = np.arange(FOUND, FOUND + 13)
    seen_uv = _uv(fill)
    seen_uv[weak] += np.outer(np.linspace(12.0, 0.0, len(weak)), [1.0, 0.5])
    gap = FOUND + 11  # one frame lost among them, too far on for the losses to be one
    valid = _valid()
    valid[gap] = False
    seen_uv = _lerp_fill(seen_uv, gap, gap + 1)
    kp[FOUND + 3 :] = np.nan  # the hand has left the view
    inliers = np.full(F, 120.0)
    inliers[weak] = 30.0
    measured = _poses(seen_uv)
    out, spans = carry_losses(measured, valid, SIZE, kp, K, inliers=inliers)
    firm = int(weak[-1]) + 1
    assert spans == [CarrySpan(part=0, hand=0, start=LOST, stop=firm)]
    err = np.linalg.norm(_uv(out) - uv, axis=1)[LOST:firm]
    assert err.max() < 4.0, err.max()
    _, weak_end = carry_losses(measured, valid, SIZE, kp, K)
    assert weak_end == [CarrySpan(part=0, hand=0, start=LOST, stop=FOUND)]
