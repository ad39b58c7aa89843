"""The accuracy measures the benchmarks report."""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.evaluate import exposure_matched_psnr, psnr


def test_exposure_matched_psnr_forgives_a_photo_s_exposure_and_nothing_else():
    rng = np.random.default_rng(0)
    render = rng.integers(40, 200, (32, 32, 3)).astype(np.uint8)
    mask = np.ones((32, 32), bool)
    darker = np.round(render * np.array([0.85, 0.9, 0.8])).astype(np.uint8)
    assert psnr(render, darker, mask) < 25.0
    assert exposure_matched_psnr(render, darker, mask) > 45.0
    noisy = np.clip(render + rng.normal(0, 10, render.shape), 0, 255).astype(np.uint8)
    assert abs(exposure_matched_psnr(render, noisy, mask) - psnr(render, noisy, mask)) < 0.3
    assert np.isnan(exposure_matched_psnr(render, darker, np.zeros_like(mask)))
