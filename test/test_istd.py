"""ISTD triplet 114-5 (real data) through the chart-free machinery: a smoke test, not a score.

One outdoor photograph pair with one cast shadow says whether the pipeline does something sensible on real sRGB
data (gain without the truth mask, shadow labels, shadow removal), not how good it is; the figures and their
caveats are printed by ``python bench/bench_istd.py``. The margins below are about the measured values
(recorded next to each assertion). The data tests skip when ``../shared/data/istd`` is absent; the gain and relighting
checks on synthetic pixels always run.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_data_path

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_istd", ROOT / "bench" / "bench_istd.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bench = _bench()


@pytest.fixture(scope="module")
def result():
    folder = shared_data_path("istd")
    paths = bench.find_triplet(folder)
    if paths is None:
        pytest.skip(f"real data not available: the ISTD {bench.NAME} triplet is not in {folder} nor {folder / bench.NAME}")
    return bench.run_istd(paths)


# -- synthetic, known truth ----------------------------------------------------------------------------------------
def test_lit_mode_gain_ignores_a_large_shadow():
    """45 % of the pixels in shadow (ratio 0.3 of the lit gain, 5 % spread): the plain median of I/B is pulled down,
    the lit mode recovers the lit gain (2.0, 1.8, 1.6) within 1 %."""
    rng = np.random.default_rng(1)
    reference = rng.uniform(20, 110, (200, 200, 3)).astype(np.float32)
    gain = np.array([2.0, 1.8, 1.6], np.float32)
    image = reference * gain * rng.normal(1.0, 0.05, reference.shape).astype(np.float32)
    image[:90] *= 0.3
    plain = np.median(image / reference, axis=(0, 1))
    assert np.all(plain < 0.95 * gain)  # the bias the lit mode removes (about -6 %)
    estimate, selected = bench.estimate_gain_lit_mode(image, reference)
    np.testing.assert_allclose(estimate, gain, rtol=0.01)
    assert not selected[:90].any()


def test_relight_inverts_the_fitted_line():
    """A pixel on the shadow line I = B (r + n (1 - r)) relit with its own n gives back B exactly."""
    from noise_shadow_ros.core.scene.pipeline import LABEL_SHADOW
    from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel

    model = SceneShadowModel()
    reference = np.array([[[120.0, 100.0, 80.0], [60.0, 70.0, 90.0]]], np.float32)
    r = model.shadow_ratio(reference.reshape(-1, 3)).reshape(reference.shape)
    n = np.array([[0.25, 0.0]], np.float32)
    image = (reference * (r + n[..., None] * (1 - r))).astype(np.float32)
    labels = np.full((1, 2), LABEL_SHADOW, np.uint8)
    out = bench.relight(image, reference, labels, {"n": n, "occluded": np.zeros((1, 2), bool)}, model)
    np.testing.assert_allclose(out, reference, rtol=1e-4)
    labels[0, 1] = 0  # not shadow: untouched
    out = bench.relight(image, reference, labels, {"n": n}, model)
    np.testing.assert_array_equal(out[0, 1], image[0, 1])


# -- the real triplet (smoke test) -------------------------------------------------------------------------------
def test_gain_without_mask_is_near_the_mask_measured_one(result):
    """Upper mode: -4.3 / -4.0 / -5.3 % off the mask-measured gain (the pipeline's median: -15 / -11 / -10 %)."""
    gain = result["gain"]
    upper = np.abs(gain["lit_mode_error"])
    assert np.all(upper < 0.08), gain
    assert np.all(upper < np.abs(gain["median_error"])), gain
    assert gain["lit_mode_selected_in_truth_shadow"] < 0.1, gain  # measured 2.7 %


def test_most_true_shadow_is_not_reported_as_change(result):
    """Pair noise (the pair's own spread, no mask): 24.6 % of true shadow reported as change, shadow recall 0.67,
    precision 0.89, IoU 0.61 (with the former sun/sky prior and 5 % quantile umbra: 7.0 %, 0.84, 0.89, 0.76 --
    the scene model's umbra is the histogram's peak, the shadow's typical depth; this pair's shadow spreads
    deeper, those pixels delimit the hull's outline and the hull of the lit background's change sweeps the
    shadow in: bench_generalise.py's finding 8, not fixed); the Cucchiara HSV test with its defaults: IoU 0.16."""
    ours = result["methods"]["ours (learned, pair noise)"]
    assert ours["shadow_as_change"] < 0.3, ours
    assert ours["recall"] > 0.55 and ours["precision"] > 0.8, ours
    assert ours["iou"] > result["methods"]["Cucchiara"]["iou"] + 0.3, result["methods"]["Cucchiara"]
    prior = result["methods"]["ours (prior)"]  # what it labels shadow is mostly shadow (measured 0.85; 0.98 before
    assert prior["precision"] > 0.8, prior    # the attached-evidence step gave textured hull pixels back to it)


def test_shadow_free_output_is_closer_to_the_original_than_the_shadow_image(result):
    """Inside the true shadow, median |output - original x gain|: 3.7-4.9 DN against 63.8 DN for the shadow
    image itself (encoded 8-bit)."""
    for name in ("ours (prior)", "ours (learned)", "ours (learned, pair noise)"):
        s = result["methods"][name]
        assert s["mae_output"] < 0.2 * s["mae_input"], (name, s)
        assert s["mae_relit"] < 8.0, (name, s)


def test_the_pair_is_not_one_global_gain_apart(result):
    """Why much of the lit background is reported as change (41-63 %, bench_istd's table): this pair is not sRGB +
    one global gain -- on the truth's lit pixels (a diagnostic only) the apparent green gain falls from about 3.9
    at dark references to 1.5 at bright ones. A property of the data, asserted so the explanation stays true."""
    levels = [g for *_, g in result["diagnostic_green_gain_by_level"]]
    assert levels[0] > 1.5 * levels[-1]
