"""The video pipeline's global gain (auto-exposure) estimate against a known gain, with and without a large cast
shadow and objects in the frame."""
import numpy as np
import pytest

from noise_shadow_ros.core.scene.background import lit_gain, median_rows
from noise_shadow_ros.core.scene.pipeline import VideoPipeline

GAIN = np.array([1.30, 1.20, 1.10])


def _ratios(rng, k, shadow_share, object_share, noise=0.03):
    """I / B of well-exposed pixels: lit (GAIN x noise), cast shadow (GAIN x a darkening 0.3-0.6 per pixel,
    colour-shifted), objects (anything)."""
    ratio = GAIN[:, None] * np.exp(rng.normal(0.0, noise, (3, k)))
    n_shadow, n_object = int(shadow_share * k), int(object_share * k)
    depth = rng.uniform(0.3, 0.6, n_shadow)
    ratio[:, :n_shadow] *= depth * np.array([0.9, 1.0, 1.15])[:, None]
    ratio[:, n_shadow:n_shadow + n_object] = rng.uniform(0.2, 3.0, (3, n_object))
    return ratio


@pytest.mark.parametrize("shadow_share", [0.0, 0.2, 0.4])
def test_lit_gain_finds_the_lit_population_where_the_median_is_pulled_down(shadow_share):
    rng = np.random.default_rng(int(100 * shadow_share))
    ratio = _ratios(rng, 20000, shadow_share, 0.08, noise=0.05)
    got = lit_gain(ratio)
    np.testing.assert_allclose(got, GAIN, rtol=0.01)
    median = median_rows(ratio)
    if shadow_share >= 0.4:  # the median sits at the lit population's 11th percentile: biased low
        assert np.all(median < GAIN * 0.96), median
    elif shadow_share == 0.0:
        np.testing.assert_allclose(median, GAIN, rtol=0.01)


def test_lit_gain_input_errors_and_fallback():
    with pytest.raises(ValueError, match=r"\(3, K\)"):
        lit_gain(np.ones((2, 10)))
    with pytest.raises(ValueError, match="no pixels"):
        lit_gain(np.ones((3, 0)))
    few = np.array([[1.0, 2.0, 3.0]] * 3)  # under 50 pixels near any mode: the median
    np.testing.assert_array_equal(lit_gain(few), median_rows(few))


def test_pipeline_compensates_a_gain_change_under_a_large_shadow():
    rng = np.random.default_rng(5)
    reference = rng.uniform(40.0, 200.0, (120, 160, 3)).astype(np.float32)
    frame = reference * GAIN.astype(np.float32)
    frame[:, :72] *= np.float32(0.45)  # a cast shadow over 45 % of the frame
    frame = (frame * np.exp(rng.normal(0, 0.04, frame.shape))).astype(np.float32)
    lit = VideoPipeline(transfer="linear", gain_estimate="lit_mode")
    out = lit.compensate_gain(frame, reference)
    np.testing.assert_allclose(lit.last_gain, GAIN, rtol=0.01)
    np.testing.assert_allclose(np.median(out[:, 72:] / reference[:, 72:], axis=(0, 1)), 1.0, atol=0.01)
    median = VideoPipeline(transfer="linear", gain_estimate="median")
    median.compensate_gain(frame, reference)
    assert np.all(median.last_gain < GAIN * 0.97), median.last_gain
    with pytest.raises(ValueError, match="gain_estimate"):
        VideoPipeline(transfer="linear", gain_estimate="mean")
