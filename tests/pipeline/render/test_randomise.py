"""Per-episode randomisation: seeded, bounded, recorded, and each part switchable."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.geometry import poses
from pipeline.render import TABLE_TEXTURES, episode_seed, noise_weights, sample_randomisation
from pipeline.task.sections import Randomisation, Range

CAMS = ("demo", "side")
JOINTS = tuple(f"joint{i}" for i in range(1, 8))


def _sample(settings_: Randomisation, seed: int):
    return sample_randomisation(
        settings_,
        seed=seed,
        centre=(0.0, 0.0, 0.05),
        max_lights=4,
        cameras=CAMS,
        noisy_joints=JOINTS,
    )


@given(st.integers(-(2**40), 2**40), st.integers(0, 10**6))
def test_episode_seed_is_a_pure_function_of_task_seed_and_index(task_seed: int, index: int) -> None:
    s = episode_seed(task_seed, index)
    assert s == episode_seed(task_seed, index)
    assert 0 <= s < 2**63
    assert s != episode_seed(task_seed, index + 1)
    assert s != episode_seed(task_seed + 1, index)


@settings(deadline=None)
@given(st.integers(0, 2**62))
def test_samples_stay_within_the_configured_bounds(seed: int) -> None:
    cfg = Randomisation(light_count=Range(min=1, max=3), light_intensity=Range(min=0.4, max=1.0))
    r = _sample(cfg, seed)
    assert r == _sample(cfg, seed)
    assert 1 <= len(r.lights) <= 3
    for light in r.lights:
        assert 0.4 <= light.intensity <= 1.0
        assert max(light.rgb) == 1.0 and min(light.rgb) > 0.5
        assert light.pos[2] > 0.05  # above the table, shining down at the work area
        to_centre = np.subtract((0.0, 0.0, 0.05), light.pos)
        assert np.dot(to_centre / np.linalg.norm(to_centre), light.dir) > 0.999
    for jitter in r.cameras:
        assert np.linalg.norm(jitter.translation_m) <= 0.02 + 1e-12
        assert jitter.rotation_deg <= 5.0 + 1e-9
    assert all(abs(v) <= 0.02 for _, v in r.joint_noise)
    json.dumps(r.to_json())


def test_each_switch_turns_its_part_off_and_leaves_the_others_alone() -> None:
    on = Randomisation()
    ref = _sample(on, 123)
    off_cam = _sample(on.model_copy(update={"camera": False}), 123)
    assert all(
        c.translation_m == (0.0, 0.0, 0.0) and c.rotation_deg == 0.0 for c in off_cam.cameras
    )
    assert off_cam.lights == ref.lights and off_cam.joint_noise == ref.joint_noise
    off_lights = _sample(on.model_copy(update={"lights": False}), 123)
    assert len({li.pos for li in off_lights.lights}) == len(off_lights.lights) == 2
    assert all(li.rgb == (1.0, 1.0, 1.0) for li in off_lights.lights)
    assert off_lights.lights == _sample(on.model_copy(update={"lights": False}), 999).lights
    assert off_lights.cameras == ref.cameras
    off_tex = _sample(
        on.model_copy(update={"table_texture": False, "background_texture": False}), 123
    )
    assert off_tex.table_texture == 0 and off_tex.background_texture == 0
    off_joints = _sample(on.model_copy(update={"robot_joints": False}), 123)
    assert all(v == 0.0 for _, v in off_joints.joint_noise)
    assert off_joints.table_texture == ref.table_texture


def test_looks_vary_over_episodes_but_only_among_the_built_in_set() -> None:
    picks = {_sample(Randomisation(), episode_seed(0, i)).table_texture for i in range(60)}
    assert len(picks) >= 4 and picks <= set(range(len(TABLE_TEXTURES)))


def test_camera_jitter_moves_the_camera_centre_and_turns_it_about_itself() -> None:
    r = _sample(Randomisation(), 5)
    T = poses.pose((0.9, 0.1, -0.2, 0.3), (0.5, -0.4, 0.6))
    for jitter in r.cameras:
        moved = jitter.apply(T)
        assert np.allclose(moved[4:] - T[4:], jitter.translation_m)
        assert abs(poses.rotation_angle_deg(moved[:4], T[:4]) - jitter.rotation_deg) < 1e-6


@given(st.integers(0, 40), st.integers(1, 40))
def test_noise_fades_out_over_the_approach_and_is_zero_after(n0: int, rest: int) -> None:
    phase = np.concatenate([np.zeros(n0, np.uint8), np.full(rest, 2, np.uint8)])
    w = noise_weights(phase)
    assert np.all(w[n0:] == 0.0)
    if n0 >= 2:
        assert w[0] == 1.0 and w[n0 - 1] < 1e-12
        assert np.all(np.diff(w[:n0]) <= 1e-12)
    else:
        assert np.all(w == 0.0)
