"""The compiled per-frame path of chart-free detection (noise_shadow_ros.core.scene.kernels) against the numpy
reference implementation: over a few hundred frames of a simulated outdoor scene (moving objects, cast shadows,
a slow change of exposure), the two backends of VideoPipeline give the same labels, masks and shadow-free images
and leave the same learned state (noise windows, shadow histograms, shadow direction, per-pixel variance, gain),
bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from noise_shadow_ros.core.scene import kernels
from noise_shadow_ros.core.scene.geometry import shadow_side_split
from noise_shadow_ros.core.scene.pipeline import LABEL_CHANGE, LABEL_SHADOW, VideoPipeline

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed (an install requirement)")


def _state(pipe: VideoPipeline) -> dict:
    pipe._join_refresh()              # first: a noise refresh running beside the frame path finishes
    table = pipe.noise.table
    est, shadow, direction = pipe.noise_estimator, pipe.shadow, pipe.shadow_direction
    return {
        "background": pipe.background.background, "pixel_variance": pipe.pixel_variance, "gain": pipe.last_gain,
        "noise_w": est._w, "noise_s": est._s, "noise_m": est._m, "windows": np.array(est.windows),
        "noise_table": table, "hist_g": shadow._hist_g, "hist_kr": shadow._hist_kr,
        "hist_kb": shadow._hist_kb, "direction": np.r_[direction._sum, direction._sum2, direction._weight],
        "candidates": np.array(pipe.stats.shadow_candidates),
    }


def test_numba_and_numpy_pipelines_agree_bit_for_bit_over_a_few_hundred_frames():
    import noise_shadow_ros.sim as sim
    scene = sim.shadows_scene("i400_ccd", "outdoor", frames=100, size=(64, 48), seed=3)
    empty = list(scene.background(16))
    frames = [f.image for f in scene.frames()]
    frames = frames + frames[::-1] + frames           # objects come, go and come back: 300 frames
    pipes = {b: VideoPipeline(transfer="linear", max_value=float(scene.camera.max_value), backend=b)
             for b in ("numpy", "numba")}
    for pipe in pipes.values():
        pipe.calibrate(empty)
        pipe.jitter_px = 0.5          # the shake term of the change test on (a static simulated camera has none)
        pipe.refresh_beside = False   # the kernels' identity, without the known worker-thread defect (pipeline.py)
    assert pipes["numba"].backend == "numba" and pipes["numpy"].backend == "numpy"
    seen = {LABEL_CHANGE: 0, LABEL_SHADOW: 0}
    for k, frame in enumerate(frames):
        gain = 1.0 + 0.1 * np.sin(k / 40.0)           # auto-exposure: the gain compensation and the drift act
        frame = np.clip(np.round(frame * gain), 0, scene.camera.max_value).astype(frame.dtype)
        labels = {b: pipe.process(frame) for b, pipe in pipes.items()}
        np.testing.assert_array_equal(labels["numba"], labels["numpy"], err_msg=f"labels of frame {k}")
        for v in seen:
            seen[v] += int(np.count_nonzero(labels["numpy"] == v))
        if k % 25 == 0 or k == len(frames) - 1:
            a, b = _state(pipes["numpy"]), _state(pipes["numba"])
            for name in a:
                np.testing.assert_array_equal(b[name], a[name], err_msg=f"{name} after frame {k}")
    # the run exercised what it compares: change, shadow, refreshed noise models, a learned direction
    assert seen[LABEL_CHANGE] > 1000 and seen[LABEL_SHADOW] > 1000
    assert pipes["numpy"].noise_estimator.windows >= 3 * pipes["numpy"].refresh_windows
    assert pipes["numpy"].shadow_direction.axis is not None


@pytest.mark.parametrize("shape", [(1, 1), (2, 3), (5, 4), (37, 51)])
def test_the_fused_change_pass_is_the_reference_change_test(shape):
    """The compiled passes (the comparison's noise from the reference: the noise table and the shake term from
    its gradient at the neighbours, borders reflected, whole or a band of rows; then 8-bit codes through a
    per-frame table and the test) give the reference's noise, D^2 and decisions, and the table's linear image."""
    from noise_shadow_ros.core.scene.pipeline import _noise_sigma, gradient_squared
    from noise_shadow_ros.core.scene.transfer import TabulatedNoise

    class Noise:
        def sigma_temporal(self, c, v):
            return np.sqrt(0.5 + (0.05 + 0.01 * c) * np.asarray(v, float))

    noise = TabulatedNoise(Noise(), 255.0)
    rng = np.random.default_rng(shape[0])
    codes = rng.integers(0, 256, shape + (3,), dtype=np.uint8)
    lut = np.stack([np.linspace(0, 255, 256) ** 1.1 / 255 ** 0.1 / g for g in (1.0, 1.1, 0.9)]).astype(np.float32)
    reference = rng.uniform(0, 255, shape + (3,)).astype(np.float32)
    extra = rng.uniform(0, 5, shape + (3,)).astype(np.float32)
    image = np.stack([lut[c].take(codes[..., c]) for c in range(3)], axis=-1)
    from noise_shadow_ros.core.scene.pipeline import comparison_base

    for jitter in (0.0, 0.4):
        base = comparison_base(reference, noise, 16.0, jitter)
        compiled = comparison_base(reference, noise, 16.0, jitter, backend="numba")
        np.testing.assert_array_equal(compiled, base)
        var = _noise_sigma(noise, reference) ** 2 * (1.0 + 1.0 / 16.0)
        if jitter > 0:
            var = var + jitter**2 * gradient_squared(reference)
        np.testing.assert_array_equal(base, var)
        band = comparison_base(reference, noise, 16.0, jitter, rows=slice(1, 3), out=np.zeros_like(base),
                               backend="numba")
        np.testing.assert_array_equal(band[1:3], base[1:3])
        assert not band[3:].any() and not band[:1].any()
        for variance in (None, extra):
            v = base if variance is None else base + variance
            q = (image - reference) ** 2 / np.maximum(v, 1e-6)
            d2 = q[..., 0] + q[..., 1] + q[..., 2]
            got, changed, linear = kernels.change_statistic(None, reference, base, variance, 7.8, codes, lut)
            np.testing.assert_array_equal(linear, image)
            np.testing.assert_array_equal(got, d2)
            np.testing.assert_array_equal(changed, d2 > 7.8)
            got, changed, same = kernels.change_statistic(image, reference, base, variance, 7.8)
            np.testing.assert_array_equal(got, d2)


def test_the_gradient_is_the_five_point_derivative_with_reflected_borders():
    import cv2

    from noise_shadow_ros.core.scene.pipeline import gradient

    rng = np.random.default_rng(2)
    image = rng.uniform(0, 255, (9, 11, 3)).astype(np.float32)
    gx, gy = gradient(image)
    k = np.array([[-1.0, 8.0, 0.0, -8.0, 1.0]], np.float32) / 12.0      # -d/dx, as correlation
    np.testing.assert_allclose(gx, -cv2.filter2D(image, cv2.CV_32F, k, borderType=cv2.BORDER_REFLECT), atol=1e-3)
    np.testing.assert_allclose(gy, -cv2.filter2D(image, cv2.CV_32F, k.T, borderType=cv2.BORDER_REFLECT), atol=1e-3)
    ramp = np.tile(np.arange(11, dtype=np.float32) * 3.0, (9, 1))[..., None]
    assert np.allclose(gradient(ramp)[0][:, 2:-2], 3.0) and np.allclose(gradient(ramp)[1], 0.0)


@pytest.mark.parametrize("seed", range(6))
def test_hull_fill_compiled_is_the_reference(seed):
    import cv2

    from noise_shadow_ros.core.detect.steps import hull_fill

    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(5, 90)), int(rng.integers(5, 90)))
    change = cv2.dilate((rng.random(shape) < rng.uniform(0.005, 0.1)).astype(np.uint8),
                        np.ones((3, 3), np.uint8)).astype(bool)
    shadow = rng.random(shape) < 0.5
    for area in (1, 5, 30):
        np.testing.assert_array_equal(hull_fill(change, shadow, area, backend="numba"),
                                      hull_fill(change, shadow, area), err_msg=f"min_area {area}")


@pytest.mark.parametrize("axis", [(1, 0), (-1, 0), (0, 1), (0, -1)])
def test_shadow_side_split_compiled_is_the_reference(axis):
    rng = np.random.default_rng(1)
    candidates = rng.random((31, 23)) < 0.4
    change = rng.random((31, 23)) < 0.3
    np.testing.assert_array_equal(shadow_side_split(candidates, change, axis, backend="numba"),
                                  shadow_side_split(candidates, change, axis))


@pytest.mark.parametrize("seed", range(6))
def test_size_filter_compiled_is_the_reference(seed):
    from noise_shadow_ros.core.scene.pipeline import size_filter

    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(20, 70)), int(rng.integers(20, 70)))
    # blobs of every size, holes inside them and at the border, diagonal contacts
    change = rng.random(shape) < (0.1 + 0.1 * seed)
    change = change | np.roll(change, 1, axis=0) if seed % 2 else change
    for blob, hole, enclosed in ((9, 9, 0.0), (9, 9, 0.05), (0, 9, 0.0), (9, 0, 0.0), (3, 40, 0.2)):
        np.testing.assert_array_equal(size_filter(change, blob, hole, enclosed, backend="numba"),
                                      size_filter(change, blob, hole, enclosed), err_msg=f"{blob} {hole} {enclosed}")
    assert size_filter(np.ones(shape, bool), backend="numba").all()
    assert not size_filter(np.zeros(shape, bool), backend="numba").any()


@pytest.mark.parametrize("seed", range(8))
def test_shadow_offsets_compiled_is_the_reference(seed):
    import cv2

    from noise_shadow_ros.core.scene.geometry import shadow_offsets

    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(5, 120)), int(rng.integers(5, 160)))
    # blobs (dilated seeds) touching diagonally and at the border, shadow beside and inside them
    change = cv2.dilate((rng.random(shape) < rng.uniform(0.002, 0.1)).astype(np.uint8), np.ones((3, 3), np.uint8))
    shadow = rng.random(shape) < rng.uniform(0.05, 0.4)
    # the per-region sums, in OpenCV's label order, as np.bincount accumulates them
    n, lab = cv2.connectedComponents((change.astype(bool) | (shadow & ~change.astype(bool))).astype(np.uint8),
                                     connectivity=8)
    ys, xs = np.indices(shape)
    columns = []
    for m in (change.astype(bool), shadow & ~change.astype(bool)):
        lm = lab[m]
        columns += [np.bincount(lm, minlength=n).astype(float), np.bincount(lm, weights=ys[m], minlength=n),
                    np.bincount(lm, weights=xs[m], minlength=n)]
    np.testing.assert_array_equal(kernels.offset_sums(change.astype(bool), shadow & ~change.astype(bool)),
                                  np.stack(columns, axis=1)[1:])
    for min_area in (1, 5, 30):
        got, weight = shadow_offsets(change, shadow, min_area, backend="numba")
        want, want_weight = shadow_offsets(change, shadow, min_area)
        np.testing.assert_array_equal(got, want)
        assert weight == want_weight


def test_the_compiled_shadow_ratio_lookup_is_the_numpy_one():
    from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel

    model = SceneShadowModel()
    rng = np.random.default_rng(4)
    lit = rng.uniform(0, 300, (2000, 3))
    lit[:5] = 0.0                                  # the floor of every channel
    lit[5:10, 1] = 0.0
    for table in (rng.random((model.grid**2, 3)), -3.0 * rng.random((model.grid**2, 3))):
        g = np.maximum(lit[:, 1], 1e-6)
        u = np.log(np.maximum(lit[:, 0], 1e-6) / g)
        v = np.log(np.maximum(lit[:, 2], 1e-6) / g)
        fu = np.clip((u + model.extent) / (2 * model.extent) * model.grid - 0.5, 0, model.grid - 1)
        fv = np.clip((v + model.extent) / (2 * model.extent) * model.grid - 0.5, 0, model.grid - 1)
        u0, v0 = np.floor(fu).astype(np.int64), np.floor(fv).astype(np.int64)
        u1, v1 = np.minimum(u0 + 1, model.grid - 1), np.minimum(v0 + 1, model.grid - 1)
        a, b = (fu - u0)[:, None], (fv - v0)[:, None]
        t = table.reshape(model.grid, model.grid, -1)
        expected = ((1 - a) * (1 - b) * t[u0, v0] + a * (1 - b) * t[u1, v0] + (1 - a) * b * t[u0, v1]
                    + a * b * t[u1, v1])
        np.testing.assert_array_equal(kernels.bilinear_lookup(lit, table, model.grid, model.extent, 1e-6), expected)
        np.testing.assert_array_equal(model._lookup(lit.reshape(40, 50, 3), table), expected.reshape(40, 50, 3))


@pytest.mark.parametrize("occlusion", [False, True])
def test_the_compiled_shadow_line_test_is_the_reference(occlusion):
    from noise_shadow_ros.core.detect.steps import shadow_line_test

    rng = np.random.default_rng(5)
    k = 5000
    b = rng.uniform(1, 250, (k, 3))
    r = rng.uniform(0.02, 0.9, (k, 3))
    n = rng.uniform(-0.3, 1.2, (k, 1))
    i = b * (r + n * (1 - r)) * rng.normal(1.0, 0.05, (k, 3))       # on the line, below it, off it
    e = rng.uniform(0.05, 0.2, (k, 3))
    vi, vb = rng.uniform(0.1, 20, (k, 3)), rng.uniform(0.01, 2, (k, 3))
    expected = shadow_line_test(i, b, r, e, vi, vb, 6.18, occlusion)
    got = shadow_line_test(i, b, r, e, vi, vb, 6.18, occlusion, backend="numba")
    for name, a, g in zip(("is_shadow", "occluded", "n", "chi2"), expected, got):
        np.testing.assert_array_equal(g, a, err_msg=name)
    assert 0.1 < expected[0].mean() < 0.9 and (expected[1].any() == occlusion)


@pytest.mark.parametrize("seed", range(6))
def test_size_filter_compiled_on_sparse_masks_is_the_reference(seed):
    """Objects with holes (some at the border) and isolated false alarms in a mostly empty frame: the compiled
    filter works on the box around what survives the blob rule; the reference on the whole frame."""
    import cv2

    from noise_shadow_ros.core.scene.pipeline import size_filter

    rng = np.random.default_rng(100 + seed)
    shape = (int(rng.integers(30, 90)), int(rng.integers(30, 90)))
    change = rng.random(shape) < 0.002                          # false alarms
    for _ in range(int(rng.integers(0, 4))):                    # rings (holes inside), anywhere, some cut by the border
        y, x, r = int(rng.integers(0, shape[0])), int(rng.integers(0, shape[1])), int(rng.integers(2, 9))
        ring = np.zeros(shape, np.uint8)
        cv2.circle(ring, (x, y), r, 1, thickness=int(rng.integers(1, 3)))
        change |= ring.astype(bool)
    for blob, hole, enclosed in ((9, 9, 0.0), (9, 9, 0.05), (0, 9, 0.05), (9, 0, 0.0), (3, 40, 0.2)):
        np.testing.assert_array_equal(size_filter(change, blob, hole, enclosed, backend="numba"),
                                      size_filter(change, blob, hole, enclosed), err_msg=f"{blob} {hole} {enclosed}")
    tiny = np.zeros((2, 3), bool)
    np.testing.assert_array_equal(size_filter(tiny, backend="numba"), size_filter(tiny))


def test_the_compiled_noise_window_statistics_are_the_numpy_ones(monkeypatch):
    """One window of 8-bit frames (static pixels of several levels, a moving object, a drifting patch, a
    saturated one): the compiled per-pixel statistics and static test give the numpy code's noise sums."""
    import noise_shadow_ros.core.scene.scene_noise as scene_noise

    rng = np.random.default_rng(6)
    level = rng.uniform(0.2, 2.4, (1, 60, 80, 1))
    stack = (rng.normal(100, 2, (8, 60, 80, 3)) * level).clip(0, 255).astype(np.uint8)
    stack[4:, :10] = 200                                               # an object arrives
    stack[:, 20:30, :10] += np.arange(8, dtype=np.uint8)[:, None, None, None] * 3   # a slow ramp
    stack[:, 40:45, 40:45] = 255                                       # saturated
    states = {}
    for name in ("compiled", "numpy"):
        if name == "numpy":
            monkeypatch.setattr(scene_noise, "_compiled", lambda: None)
        est = scene_noise.SceneNoiseEstimator(window=8)
        est.update_window(stack)
        states[name] = (est._w, est._s, est._m, est.last_static_fraction)
    for a, b in zip(states["compiled"], states["numpy"]):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    assert 0.3 < states["numpy"][3] < 0.95


def test_binned_median_by_selection_is_each_bins_np_median():
    # bins of one, two, three and four values (odd and even middles), ties, an empty bin; float32 and float64
    rng = np.random.default_rng(5)
    for dtype in (np.float32, np.float64):
        index = np.array([0, 1, 1, 2, 2, 2, 3, 3, 3, 3, 5, 5] + list(rng.integers(6, 9, 301)), np.int64)
        values = rng.integers(0, 7, index.size).astype(dtype)    # many ties
        got = kernels.binned_median(index, values, 10)
        for b in range(10):
            at = values[index == b]
            want = np.median(at).astype(dtype) if at.size else np.nan
            assert np.array_equal(got[b], want, equal_nan=True), (dtype, b, got[b], want)


def test_gain_and_drift_grid_rows_are_the_numpy_grid_ratios():
    from noise_shadow_ros.core.scene.background import channel_rows

    rng = np.random.default_rng(11)
    h, w, step = 37, 51, 3
    reference = rng.uniform(0.0, 255.0, (h, w, 3)).astype(np.float32)      # some below 2, some above 0.95 * 255
    reference[::7, ::5] = 0.0                                                # the drift's 1e-3 floor
    codes = rng.integers(0, 256, (h, w, 3)).astype(np.uint8)
    lut = (np.arange(256, dtype=np.float32) ** 1.1).astype(np.float32)
    roi = rng.random((h, w)) < 0.7
    labels = np.where(rng.random((h, w)) < 0.6, 0, 255).astype(np.uint8)
    ref = reference[::step, ::step]
    ok = ((ref > 2.0) & (ref < 0.95 * 255.0)).all(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        for grid_roi in (None, roi):
            want_ok = ok if grid_roi is None else ok & grid_roi[::step, ::step]
            want = channel_rows(lut.take(codes[::step, ::step]) / ref, want_ok)
            got = kernels.gain_rows(reference, step, 255.0, encoded=codes, lut=lut, roi=grid_roi)
            np.testing.assert_array_equal(got, want)
            image = lut.take(codes)
            np.testing.assert_array_equal(kernels.gain_rows(reference, step, 255.0, image=image, roi=grid_roi),
                                          channel_rows(image[::step, ::step] / ref, want_ok))
        assert 0 < want.shape[1] < ok.size
        want = channel_rows(image[::step, ::step] / np.maximum(ref, 1e-3), labels[::step, ::step] == 0)
        np.testing.assert_array_equal(kernels.drift_rows(image, reference, labels, step), want)


def test_tabulated_sigma_is_the_tables_sigma_temporal_per_channel():
    from noise_shadow_ros.core.scene.pipeline import _noise_sigma
    from noise_shadow_ros.core.scene.transfer import TabulatedNoise

    class Curve:        # sigma^2 = a + b v per channel, a different curve for each
        channels = ("R", "G", "B")
        max_value = 255.0

        def sigma_temporal(self, c, v):
            return np.sqrt(0.5 + (0.1 + 0.05 * c) * np.maximum(np.asarray(v, float), 0.0))

    noise = TabulatedNoise(Curve(), 255.0, samples=64)
    rng = np.random.default_rng(2)
    image = rng.uniform(-20.0, 280.0, (9, 13, 3)).astype(np.float32)     # below 0 and above full scale: clipped
    want = np.stack([noise.sigma_temporal(c, image[..., c]) for c in range(3)], axis=-1)
    got = _noise_sigma(noise, image, backend="numba")
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.float32 and len(np.unique(got)) > 20


def test_grid_copy_is_the_strided_view_copied():
    rng = np.random.default_rng(4)
    for dtype, top in ((np.uint8, 256), (np.uint16, 4096)):
        frame = rng.integers(0, top, (23, 37, 3)).astype(dtype)
        for step in (2, 3, 5):
            got = kernels.grid_copy(frame, step)
            np.testing.assert_array_equal(got, frame[::step, ::step])
            assert got.dtype == dtype and got.flags.c_contiguous


def test_channel_binned_median_is_the_channels_binned_median_and_bincount():
    rng = np.random.default_rng(8)
    bin_index = rng.integers(0, 12, (9, 11, 3)).astype(np.int64)
    values = rng.integers(0, 9, (9, 11, 3)).astype(np.float32)         # ties
    for c in range(3):
        median, count = kernels.channel_binned_median(bin_index, values, c, 14)   # bins 12, 13 empty
        np.testing.assert_array_equal(median, kernels.binned_median(bin_index[..., c].ravel(),
                                                                    values[..., c].ravel(), 14))
        np.testing.assert_array_equal(count, np.bincount(bin_index[..., c].ravel(), minlength=14))
        assert np.isnan(median[-1]) and count.dtype == np.int64
