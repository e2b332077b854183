"""The compiled scene shadow model (noise_shadow_ros.core.scene.shadow_kernels) against its numpy reference
implementation (SceneShadowModel with backend "numpy"): the same histograms, estimates, learned state, look-ups
and pipeline labels, bit for bit, over a small simulated video; its state saves and restores."""
from __future__ import annotations

import numpy as np
import pytest

from noise_shadow_ros.core.scene import shadow_kernels
from noise_shadow_ros.core.scene.pipeline import LABEL_CHANGE, LABEL_SHADOW, VideoPipeline
from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel

pytestmark = pytest.mark.skipif(not shadow_kernels.AVAILABLE, reason="numba is not installed (an install requirement)")


def _model(backend: str, **options) -> SceneShadowModel:
    model = SceneShadowModel(**options)
    model.backend = backend
    return model


@pytest.fixture(scope="module")
def video():
    """A simulated outdoor scene (moving objects with cast shadows): linear frames, the calibrated background
    and the tabulated scene noise model of a pipeline calibrated on its empty frames."""
    import noise_shadow_ros.sim as sim

    scene = sim.shadows_scene("i400_ccd", "outdoor", frames=80, size=(64, 48), seed=3)
    pipe = VideoPipeline(transfer="linear", max_value=float(scene.camera.max_value), backend="numba")
    pipe.calibrate(list(scene.background(16)))
    frames = [pipe.linear(f.image).astype(np.float32) for f in scene.frames()]
    return frames, pipe.background.background, pipe.noise, float(scene.camera.max_value)


def _same_state(a: SceneShadowModel, b: SceneShadowModel, where: str) -> None:
    for name in ("_hist_g", "_hist_kr", "_hist_kb"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=f"{name} {where}")
    for k, (x, y) in enumerate(zip(a._estimate(), b._estimate())):
        np.testing.assert_array_equal(y, x, err_msg=f"estimate[{k}] {where}")
    assert (a.updates, a.last_candidates) == (b.updates, b.last_candidates), where


def test_pairwise_sum_is_numpys_sum():
    rng = np.random.default_rng(0)
    for n in list(range(0, 140)) + [255, 256, 1000, 4097, 13824]:
        a = rng.random(n) * 10.0 ** rng.uniform(-3, 3, n)
        assert shadow_kernels.pairwise_sum(a) == a.sum(), n


def test_the_compiled_row_statistics_are_the_reference():
    """Mode (difference of Gaussians, parabola), quantile and spread of sparse histograms: empty rows, one full
    bin, mass beyond the mode's upper cut, dense rows; and the pooled row."""
    rng = np.random.default_rng(1)
    models = {b: _model(b) for b in ("numpy", "numba")}
    nb, nh = models["numpy"]._hist_g.shape
    hist = rng.random((nb, nh)) * (rng.random((nb, nh)) < 0.2) * 50.0
    hist[::7] = 0.0                                   # empty bins
    hist[3] = 0.0
    hist[3, 40] = 9.0                                 # all of a bin's mass in one cell
    hist[5, -10:] = 100.0                             # above the mode's upper cut
    hist[6] = rng.random(nh) * 1e-300                 # nearly underflowed
    for b, m in models.items():
        m._hist_g[...] = hist
        m._hist_kr[...] = hist[::-1]
        m._hist_kb[...] = np.roll(hist, 3, axis=1)
    a, c = models["numpy"], models["numba"]
    for h, edges in ((hist, a._g_edges), (hist.sum(axis=0, keepdims=True), a._g_edges), (hist, a._k_edges)):
        for got, want in zip(c._mode(h, edges, 0.5), a._mode(h, edges, 0.5)):
            np.testing.assert_array_equal(got, want)
        for q in (0.05, 0.5):
            for got, want in zip(c._quantile_rows(h, edges, q), a._quantile(h, edges, q)):
                np.testing.assert_array_equal(got, want)
        centre = rng.uniform(-1, 1, h.shape[0])
        for dark in (False, True):
            np.testing.assert_array_equal(c._spread(h, edges, centre, dark), a._spread(h, edges, centre, dark))
    _same_state(a, c, "after setting the histograms")
    assert np.count_nonzero(a._estimate()[1] != a.error_floor) > 0      # the learned error is exercised


def test_the_compiled_shadow_ratio_is_the_reference():
    rng = np.random.default_rng(2)
    lit = rng.uniform(1, 250, (64, 3))
    ambient = lit * np.array([0.35, 0.45, 0.6]) * (1.0 + 0.2 * (lit[:, :1] / 250.0))   # coloured, level-dependent
    models = {b: _model(b, prior=(ambient, lit)) for b in ("numpy", "numba")}
    for m in models.values():
        m._hist_g[...] = np.arange(m._hist_g.size).reshape(m._hist_g.shape) % 7
        m._hist_kr[...] = np.arange(m._hist_kr.size).reshape(m._hist_kr.shape) % 5
        m._hist_kb[...] = np.arange(m._hist_kb.size).reshape(m._hist_kb.shape) % 3
    colours = rng.uniform(0, 300, (5000, 3))
    colours[:5] = 0.0
    colours[5:10, 1] = 0.0
    a, c = models["numpy"].shadow_ratio(colours), models["numba"].shadow_ratio(colours)
    np.testing.assert_array_equal(c, a)
    np.testing.assert_array_equal(models["numba"].shadow_ratio(colours.reshape(50, 100, 3)), a.reshape(50, 100, 3))
    ratio, error = models["numba"].shadow_ratio_and_error(colours.reshape(50, 100, 3))
    np.testing.assert_array_equal(ratio, a.reshape(50, 100, 3))
    np.testing.assert_array_equal(error, models["numpy"].shadow_ratio_error(colours).reshape(50, 100, 3))
    assert np.ptp(a[:, 0] / a[:, 2]) > 0.05          # the prior's colour dependence is exercised
    # the prior's map is written out per column: the same ratio as the product, to rounding
    prior = models["numpy"].prior
    np.testing.assert_allclose(prior.ratio(colours[10:]),
                               np.clip(colours[10:] @ prior.matrix.T / colours[10:], 0.01, 1.0), rtol=1e-12)


@pytest.mark.parametrize("umbra", ["mode", "quantile"])
@pytest.mark.parametrize("with_noise", [True, False])
@pytest.mark.parametrize("with_mask", [True, False])
def test_compiled_learning_leaves_the_reference_state_over_a_simulated_video(video, umbra, with_noise, with_mask):
    frames, background, noise, max_value = video
    models = {b: _model(b, max_value=max_value, umbra=umbra, max_samples=60) for b in ("numpy", "numba")}
    used, sampled = 0, 0
    for k, frame in enumerate(frames + frames[::-1]):
        mask = np.abs(frame - background).sum(axis=-1) > 20.0 if with_mask else None
        counts = {b: m.update(frame, background, noise if with_noise else None, mask=mask)
                  for b, m in models.items()}
        assert counts["numba"] == counts["numpy"], f"candidates of frame {k}"
        used += counts["numpy"] > 0
        sampled += counts["numpy"] == 60
        _same_state(models["numpy"], models["numba"], f"after frame {k}")
        rows = frame.reshape(-1, 3)[::7].astype(np.float64)
        np.testing.assert_array_equal(models["numba"].shadow_ratio(rows), models["numpy"].shadow_ratio(rows))
        np.testing.assert_array_equal(models["numba"].shadow_ratio_error(rows),
                                      models["numpy"].shadow_ratio_error(rows))
        for got, want in zip(models["numba"].shadow_ratio_and_error(rows),
                             models["numpy"].shadow_ratio_and_error(rows)):
            np.testing.assert_array_equal(got, want)
    assert used > 20 and sampled > 0                  # learned, and the subsampling above max_samples ran
    assert models["numpy"].summary()["populated_bins"] >= 1


def test_the_pipeline_labels_the_same_with_the_compiled_shadow_model():
    """Two compiled pipelines, one with the shadow model's numpy reference: the same labels on every frame and
    the same learned shadow state, over a few hundred frames (objects come, go and come back)."""
    import noise_shadow_ros.sim as sim

    scene = sim.shadows_scene("i400_ccd", "outdoor", frames=100, size=(64, 48), seed=5)
    frames = [f.image for f in scene.frames()]
    frames = frames + frames[::-1] + frames
    pipes = {}
    for b in ("numpy", "numba"):
        pipe = VideoPipeline(transfer="linear", max_value=float(scene.camera.max_value), backend="numba")
        pipe.shadow.backend = b
        pipe.calibrate(list(scene.background(16)))
        pipes[b] = pipe
    assert pipes["numba"].shadow.backend == "numba" and pipes["numpy"].shadow.backend == "numpy"
    shadow = change = 0
    for k, frame in enumerate(frames):
        labels = {b: p.process(frame) for b, p in pipes.items()}
        np.testing.assert_array_equal(labels["numba"], labels["numpy"], err_msg=f"labels of frame {k}")
        shadow += int(np.count_nonzero(labels["numpy"] == LABEL_SHADOW))
        change += int(np.count_nonzero(labels["numpy"] == LABEL_CHANGE))
        if k % 50 == 0:
            _same_state(pipes["numpy"].shadow, pipes["numba"].shadow, f"after frame {k}")
    assert shadow > 1000 and change > 1000            # the run exercised both labels
    assert pipes["numpy"].shadow.summary()["populated_bins"] >= 1


def test_a_restored_compiled_model_continues_as_the_uninterrupted_one(video):
    """state_arrays / restore_state carry what the compiled model learned (no other state: its caches and
    scratch counts are rebuilt), into a model of either backend, even one that had cached an estimate."""
    frames, background, noise, max_value = video
    run = _model("numba", max_value=max_value)
    for frame in frames[:40]:
        run.update(frame, background, noise)
    saved = {k: np.array(v, copy=True) for k, v in run.state_arrays().items()}
    assert set(saved) == {"shadow_hist_g", "shadow_hist_kr", "shadow_hist_kb", "shadow_updates"}
    resumed = {}
    for b in ("numba", "numpy"):
        m = _model(b, max_value=max_value)
        m.update(frames[5], background, noise)      # something learned and an estimate cached before the restore
        m._estimate()
        m.restore_state(saved)
        resumed[b] = m
    for frame in frames[40:]:
        for m in (run, *resumed.values()):
            m.update(frame, background, noise)
        _same_state(run, resumed["numba"], "resumed (compiled)")
        _same_state(run, resumed["numpy"], "resumed (numpy)")
    with pytest.raises(ValueError, match="grid differs"):
        _model("numba", grid=6).restore_state(saved)


@pytest.mark.parametrize("seed", range(6))
def test_the_direction_from_labels_is_the_reference(seed):
    """ShadowDirection.update_labels (compiled: the region sums from the label image, its empty 8-pixel words
    skipped; widths not a multiple of 8 too) gives kernels.offset_sums' regions and sums and adds what
    update(labels == change, labels == shadow) of the reference adds."""
    import cv2

    from noise_shadow_ros.core.scene import kernels
    from noise_shadow_ros.core.scene.geometry import ShadowDirection
    from noise_shadow_ros.core.scene.pipeline import LABEL_UNKNOWN

    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(8, 90)), int(rng.integers(8, 120)))
    directions = {b: ShadowDirection(backend=b) for b in ("numpy", "numba")}
    for frame in range(4):
        labels = np.zeros(shape, np.uint8)
        seeds = rng.random(shape) < rng.uniform(0.002, 0.05)
        change = cv2.dilate(seeds.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        shadow = np.roll(change, (int(rng.integers(1, 5)), int(rng.integers(-3, 3))), axis=(0, 1)) & ~change
        labels[shadow] = LABEL_SHADOW
        labels[change] = LABEL_CHANGE
        labels[rng.random(shape) < 0.01] = LABEL_UNKNOWN          # neither: left out of both masks
        if frame == 3:
            labels[:] = 0                                          # nothing labelled
        np.testing.assert_array_equal(shadow_kernels.label_offset_sums(labels, LABEL_CHANGE, LABEL_SHADOW),
                                      kernels.offset_sums(labels == LABEL_CHANGE, labels == LABEL_SHADOW))
        directions["numba"].update_labels(labels, LABEL_CHANGE, LABEL_SHADOW)
        directions["numpy"].update(labels == LABEL_CHANGE, labels == LABEL_SHADOW)
        a, b = directions["numpy"].state_arrays(), directions["numba"].state_arrays()
        for name in a:
            np.testing.assert_array_equal(b[name], a[name], err_msg=f"{name} after frame {frame}")
    assert directions["numpy"]._weight > 0                    # regions voted
