"""Chart-free calibration pieces: transfer functions, scene noise, scene shadow ratios, self-updating background,
the Cucchiara HSV baseline and the CDnet scoring convention (known truth: formulas, simulator, hand cases)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from noise_shadow_ros.core.scene.background import SelfUpdatingBackground
from noise_shadow_ros.core.scene.baselines import CucchiaraHSV
from noise_shadow_ros.core.scene.cdnet import count_change
from noise_shadow_ros.core.scene.pipeline import classify_scene, estimate_jitter, hull_fill, size_filter
from noise_shadow_ros.core.scene.scene_noise import SceneNoise, SceneNoiseEstimator, estimate_scene_noise
from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel
from noise_shadow_ros.core.scene.transfer import (
    LinearisedNoise,
    LutTransfer,
    linear_sigma,
    linearise,
    transfer_from_name,
)


# ---------------------------------------------------------------- transfer
def test_srgb_matches_the_standard_and_inverts():
    e = np.array([0.0, 10.0, 128.0, 255.0])
    expected = np.where(e / 255 <= 0.04045, e / 255 / 12.92, ((e / 255 + 0.055) / 1.055) ** 2.4) * 255
    np.testing.assert_allclose(linearise(e, "srgb"), expected, rtol=1e-6)
    t = transfer_from_name("srgb")
    np.testing.assert_allclose(t.encode(t.linearise(e)), e, atol=1e-3)
    # the integer LUT path agrees with the float path
    codes = np.arange(256, dtype=np.uint8).repeat(2)
    np.testing.assert_allclose(t.linearise(codes), t.linearise(codes.astype(float)), rtol=1e-6)


@pytest.mark.parametrize("name", ["linear", "srgb", "gamma:2.2", "gamma:0.8"])
def test_derivative_matches_finite_difference(name):
    t = transfer_from_name(name)
    e = np.linspace(20.0, 240.0, 12)
    h = 1e-3
    numeric = (t.linearise(e + h).astype(float) - t.linearise(e - h).astype(float)) / (2 * h)
    np.testing.assert_allclose(t.derivative(e), numeric, rtol=2e-2)
    np.testing.assert_allclose(linear_sigma(2.0, e, t), 2.0 * np.abs(t.derivative(e)))


def test_noise_carried_through_the_transfer_matches_monte_carlo():
    rng = np.random.default_rng(0)
    t = transfer_from_name("gamma:2.2")

    class Flat:
        channels = ("R", "G", "B")
        max_value = 255.0

        def sigma_temporal(self, channel, value):
            return np.full(np.shape(value), 1.5)

    carried = LinearisedNoise(Flat(), t)
    for e0 in (60.0, 180.0):
        samples = t.linearise(e0 + rng.normal(0, 1.5, 200000)).astype(float)
        assert carried.sigma_temporal(1, np.array([t.linearise(np.array([e0]))[0]]))[0] == pytest.approx(
            samples.std(), rel=0.02)


def test_lut_file_and_unknown_names(tmp_path):
    path = tmp_path / "curve.csv"
    codes = np.arange(256)
    np.savetxt(path, np.c_[codes, 255 * (codes / 255) ** 2.0], delimiter=",")
    lut = transfer_from_name(f"lut:{path}")
    assert isinstance(lut, LutTransfer)
    np.testing.assert_allclose(lut.linearise(np.array([128.0])), 255 * (128 / 255) ** 2, rtol=1e-3)
    with pytest.raises(ValueError, match="unknown transfer 'rec709'"):
        transfer_from_name("rec709")
    with pytest.raises(ValueError, match="gamma needs a number"):
        transfer_from_name("gamma:abc")
    bad = tmp_path / "bad.csv"
    np.savetxt(bad, np.c_[codes, 255 - codes], delimiter=",")
    with pytest.raises(ValueError, match="non-decreasing"):
        transfer_from_name(str(bad))


# ---------------------------------------------------------------- scene noise
def test_scene_noise_matches_simulator_truth_with_moving_objects():
    import noise_shadow_ros.sim as sim
    camera = sim.camera_preset("i400_ccd", black_level_dn=8)  # an offset: dark frames are not clipped at 0
    scene = sim.shadows_scene(camera, "outdoor", frames=48, size=(160, 120), seed=5)
    model = estimate_scene_noise((f.image for f in scene.frames()), max_value=255, window=8, min_count=100)
    assert model.source == "scene-estimated"
    errors = []
    for c in range(3):
        lo, hi = model.populated_range(c)
        assert hi - lo > 30, f"channel {c}: populated range {lo:.1f}..{hi:.1f} too narrow"
        x = np.linspace(lo, hi, 40)
        true = scene.camera.temporal_noise(np.stack([x] * 3, axis=-1), measure="variance")[:, c]
        errors.append(np.abs(model.sigma_temporal(c, x) / true - 1))
    errors = np.concatenate(errors)
    assert np.median(errors) < 0.07
    assert errors.max() < 0.12
    # and against the profile measured from flats of the same simulated camera (the chart-based route, 3.6)
    from noise_shadow_ros.core.noise.calibrate import Level, calibrate_noise
    from noise_shadow_ros.core.profile_io import camera_identity

    flats = sim.flat_scene(scene.camera, levels=5, frames=16, size=(120, 80), seed=2)
    measured = calibrate_noise([Level(lv.frames, lv.exposure_s, f"lit {i}") for i, lv in enumerate(flats.levels)],
                               [Level(lv.frames, lv.exposure_s, "dark") for lv in flats.dark[-1:]],
                               camera=camera_identity("i400sim", bit_depth=8), max_value=255,
                               regions=[(10, 10, 60, 60), (60, 10, 110, 60)], hot_confidence=None).profile
    profile = model.to_noise_profile(camera_identity("i400sim", bit_depth=8))
    assert profile.provenance["source"] == "scene-estimated"
    for c, name in enumerate("RGB"):
        lo, hi = model.populated_range(c)
        x = np.linspace(max(lo, 10.0), hi, 20)
        np.testing.assert_allclose(profile.sigma_temporal(name, x), measured.sigma_temporal(name, x), rtol=0.12)


def test_scene_noise_rejects_moving_pixels_and_forgets():
    rng = np.random.default_rng(1)
    est = SceneNoiseEstimator(window=8, bins=16, forgetting=0.5, min_count=50)
    base = rng.uniform(20, 230, (60, 80, 3)).astype(np.float32)
    for k in range(8 * 6):
        frame = base + rng.normal(0, 2.0, base.shape)
        x0 = k % 70
        frame[:, x0:x0 + 10] = rng.uniform(0, 255, (60, 10, 3))  # a moving object
        est.update(np.clip(frame, 0, 255))
    sigma = est.model().sigma_temporal(1, np.array([60.0, 120.0, 200.0]))
    np.testing.assert_allclose(sigma, 2.0, rtol=0.08)
    # the noise doubles (warmer sensor): with forgetting 0.5 per window the estimate follows within a few windows
    for k in range(8 * 6):
        est.update(np.clip(base + rng.normal(0, 4.0, base.shape), 0, 255))
    np.testing.assert_allclose(est.model().sigma_temporal(1, np.array([120.0])), 4.0, rtol=0.1)


def test_scene_noise_subsamples_large_frames_and_still_checks_their_shape():
    # frames above max_pixels are subsampled into the window buffer; the next frame of the same size is accepted
    # (it was compared with the subsampled buffer and refused: no frame above max_pixels could be processed)
    rng = np.random.default_rng(2)
    est = SceneNoiseEstimator(window=4, bins=16, min_count=20, max_pixels=1000)
    base = rng.uniform(40, 200, (60, 80, 3)).astype(np.float32)
    for _ in range(8):
        est.update(np.clip(base + rng.normal(0, 2.0, base.shape), 0, 255))
    assert est.windows == 2
    np.testing.assert_allclose(est.model().sigma_temporal(1, np.array([120.0])), 2.0, rtol=0.15)
    est.update(base)
    with pytest.raises(ValueError, match="frame shape"):
        est.update(base[:50])


def test_amortised_noise_windows_give_the_same_curves_one_step_per_frame():
    """amortise=True: each window is processed over the seven updates after it (one step each) and leaves the
    same sums as processing it at once; flush() finishes a pending window."""
    rng = np.random.default_rng(3)
    base = rng.uniform(20, 230, (40, 50, 3)).astype(np.float32)
    frames = [np.clip(base + rng.normal(0, 2.0, base.shape), 0, 255) for _ in range(8 * 5)]
    at_once, spread = SceneNoiseEstimator(window=8, bins=16), SceneNoiseEstimator(window=8, bins=16, amortise=True)
    done = []
    for k, f in enumerate(frames):
        assert at_once.update(f) == (k % 8 == 7)
        done.append(spread.update(f))
    # window w (frames 8w..8w+7) is finished by the update of frame 8w+14: seven steps after it
    assert [k for k, d in enumerate(done) if d] == [14, 22, 30, 38]
    assert spread.windows == 4 and spread.flush() and spread.windows == 5 and not spread.flush()
    for name in ("_w", "_s", "_m"):
        np.testing.assert_array_equal(getattr(spread, name), getattr(at_once, name))
    # a window shorter than the seven steps: the pending one is finished when the next is complete
    short = SceneNoiseEstimator(window=4, bins=16, amortise=True)
    for f in frames[:12]:
        short.update(f)
    assert short.windows == 2 and short.flush() and short.windows == 3
    # sync_every: every 3rd window at once (the ones a caller reads the model after), the others amortised
    synced = SceneNoiseEstimator(window=8, bins=16, amortise=True, sync_every=3)
    done = [k for k, f in enumerate(frames) if synced.update(f)]
    assert done == [14, 22, 23, 38] and synced.windows == 4   # window 2 at its last frame (23), window 4 pending
    synced.flush()
    np.testing.assert_array_equal(synced._s, at_once._s)
    # hold_sync: that window is held for the caller (e.g. a worker thread) instead of processed in update()
    held = SceneNoiseEstimator(window=8, bins=16, amortise=True, sync_every=3, hold_sync=True)
    for k, f in enumerate(frames[:24]):
        assert not held.update(f) or k in (14, 22)
    assert held.held is not None and held.windows == 2
    assert held.process_held() and held.held is None and held.windows == 3 and not held.process_held()
    first_three = SceneNoiseEstimator(window=8, bins=16)
    for f in frames[:24]:
        first_three.update(f)
    np.testing.assert_array_equal(held._s, first_three._s)


def test_scene_noise_document_round_trip(tmp_path):
    from noise_shadow_ros.core.profile_io import ProfileError, load_yaml, save_yaml

    model = SceneNoise(("R", "G", "B"), 255.0, [np.array([10.0, 50.0, 90.0, 130.0])] * 3,
                       [np.array([1.0, 2.0, 3.0, 4.0])] * 3, [np.array([500.0] * 4)] * 3, 8)
    save_yaml(tmp_path / "n.yaml", model.to_document())
    back = SceneNoise.from_document(load_yaml(tmp_path / "n.yaml"), source="n.yaml")
    np.testing.assert_allclose(back.sigma_temporal("G", [50.0, 90.0]), model.sigma_temporal("G", [50.0, 90.0]),
                               rtol=1e-3)
    doc = model.to_document()
    doc["channels"]["G"]["value"] = [10.0, 5.0, 90.0, 130.0]
    with pytest.raises(ProfileError, match="channels.G.value"):
        SceneNoise.from_document(doc)


# ---------------------------------------------------------------- scene shadows
def test_shadow_ratios_are_learned_despite_objects():
    rng = np.random.default_rng(2)
    truth = np.array([0.22, 0.28, 0.40])
    model = SceneShadowModel()
    prior = model.shadow_ratio(np.array([120.0, 120.0, 120.0]))
    for _ in range(20):
        bg = np.clip(rng.normal([110, 120, 125], 20, (80, 100, 3)), 5, 240).astype(np.float32)
        img = bg.copy()
        n = np.clip(rng.uniform(-0.3, 0.3, (30, 60)), 0, 1)[..., None]
        img[10:40, 20:80] = bg[10:40, 20:80] * (truth + n * (1 - truth))            # shadow with penumbra
        img[45:75, 10:90] = rng.uniform(5, 200, (30, 80, 3))                          # objects, bigger
        model.update(img + rng.normal(0, 1.0, img.shape), bg)
    learned = model.shadow_ratio(np.array([110.0, 120.0, 125.0]))
    np.testing.assert_allclose(learned, truth, rtol=0.1)
    assert np.max(np.abs(learned / truth - 1)) < np.max(np.abs(prior / truth - 1))  # better than the prior
    assert model.shadow_ratio_error(np.array([110.0, 120.0, 125.0]))[1] < 0.1
    assert len(model.interpolated.names) == model.grid**2
    assert model.interpolated.ambient.shape == model.interpolated.lit.shape


def test_shadow_ratios_approach_simulator_truth():
    import noise_shadow_ros.sim as sim
    from noise_shadow_ros.core.scene.scene_shadow import outdoor_prior_surfaces

    scene = sim.shadows_scene("i400_ccd", "outdoor", frames=24, size=(160, 120), seed=4)
    # start from a prior that is not the scene's light: CIE daylight on another camera's sensitivities
    ambient, lit_prior, _ = outdoor_prior_surfaces(255.0)
    model = SceneShadowModel(prior=(ambient, lit_prior), max_value=255.0)
    prior_only = SceneShadowModel(prior=(ambient, lit_prior), max_value=255.0)
    for f in scene.frames():
        model.update(f.image.astype(np.float32), f.shadow_free.astype(np.float32))
    lit, ratio = np.asarray(scene.surfaces.lit), np.asarray(scene.surfaces.shadow_ratio)
    err_learned = np.median(np.abs(model.shadow_ratio(lit) / ratio - 1))
    err_prior = np.median(np.abs(prior_only.shadow_ratio(lit) / ratio - 1))
    assert err_prior > 0.15
    assert err_learned < 0.1 and err_learned < 0.5 * err_prior


# ---------------------------------------------------------------- background
def test_background_absorbs_a_slow_ramp_and_never_a_passing_shadow():
    rng = np.random.default_rng(3)
    base = rng.uniform(60, 200, (40, 60, 3)).astype(np.float32)

    class Noise:
        channels, max_value = ("R", "G", "B"), 255.0

        def sigma_temporal(self, c, v):
            return np.full(np.shape(v), 1.0)

    model = SceneShadowModel(prior=(np.array([[30, 40, 50], [60, 50, 40], [40, 40, 40.]]),
                                    np.array([[100, 100, 100], [200, 150, 100], [120, 100, 90.]])))
    bg = SelfUpdatingBackground(rate=0.2, initial_frames=5)
    for _ in range(5):
        bg.add(base + rng.normal(0, 1, base.shape))
    gain, false_change = 1.0, []
    for k in range(150):
        gain *= 1.002                                                    # +35 % over the run, slowly
        frame = base * gain + rng.normal(0, 1, base.shape)
        if 40 <= k < 80:                                                 # a shadow passes over columns 10..30
            ratio = model.shadow_ratio(base)
            frame[:, 10 + (k - 40) // 4: 30 + (k - 40) // 4] *= ratio[:, 10 + (k - 40) // 4: 30 + (k - 40) // 4]
        labels = classify_scene(frame, bg.background, Noise(), model, confidence=3.0, change_confidence=5.0,
                                reference_frames=10)
        bg.update(frame, labels)
        if k > 100:
            false_change.append(np.mean(labels == 255))
    assert max(false_change) < 0.01                                      # the ramp was absorbed
    np.testing.assert_allclose(bg.background, base * gain, rtol=0.03)   # the shadow never entered it


# ---------------------------------------------------------------- baseline, scores, post-filter
def test_cucchiara_hand_cases():
    b = np.full((1, 4, 3), 200, np.uint8)
    i = b.copy()
    i[0, 0] = 120            # V ratio 0.6, same hue and saturation: shadow
    i[0, 1] = (200, 40, 40)  # a red object: change
    i[0, 2] = 40             # V ratio 0.2 < alpha: change
    i[0, 3] = 195            # below the change threshold: unchanged
    assert CucchiaraHSV().classify(i, b).tolist() == [[50, 255, 255, 0]]
    with pytest.raises(ValueError, match="alpha"):
        CucchiaraHSV(alpha=0.95, beta=0.9)


def test_cdnet_counts_follow_the_convention():
    gt = np.array([[0, 50, 85, 170, 255, 255]], np.uint8)
    change = np.array([[1, 1, 1, 1, 1, 0]], bool)
    c = count_change(change, gt)
    assert (c.tp, c.fp, c.fn, c.tn) == (1, 2, 1, 0)
    assert c.shadow_error == 1.0 and c.precision == pytest.approx(1 / 3) and c.recall == 0.5


def test_size_filter_fills_enclosed_holes_only():
    m = np.zeros((40, 40), bool)
    m[5:25, 5:25] = True
    m[10:20, 10:20] = False          # a 100 px hole inside an object
    m[30:32, 30:32] = True           # a 4 px blob
    out = size_filter(m, enclosed_fraction=0.1)
    assert out[15, 15] and not out[31, 31] and not out[0, 0]
    assert not size_filter(m)[15, 15]  # the thesis's filter fills only holes < 9 px


def test_jitter_estimate_recovers_a_known_shake():
    rng = np.random.default_rng(4)
    h, w = 96, 128
    base = np.zeros((h, w, 3), np.float32)
    for k in range(12):  # bars and blocks: strong edges in both directions
        y, x = rng.integers(0, h - 20), rng.integers(0, w - 20)
        base[y:y + rng.integers(5, 20), x:x + rng.integers(5, 20)] = rng.uniform(40, 220, 3)
    base = cv2.GaussianBlur(base + 20, (0, 0), 1.2)

    class Noise:
        channels, max_value = ("R", "G", "B"), 255.0

        def sigma_temporal(self, c, v):
            return np.full(np.shape(v), 0.5)

    s = 0.3
    frames = []
    for _ in range(48):
        dx, dy = rng.normal(0, s, 2)
        m = np.float32([[1, 0, dx], [0, 1, dy]])
        frames.append(cv2.warpAffine(base, m, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
                      + rng.normal(0, 0.5, base.shape).astype(np.float32))
    assert estimate_jitter(frames, base, Noise()) == pytest.approx(1.645 * s, rel=0.2)
    still = [base + rng.normal(0, 0.5, base.shape).astype(np.float32) for _ in range(24)]
    assert estimate_jitter(still, base, Noise()) < 0.1


def test_hull_fill_turns_an_objects_dark_parts_into_change_not_its_cast_shadow():
    change = np.zeros((40, 40), bool)
    change[5:25, 5:8] = change[5:25, 22:25] = change[5:8, 5:25] = change[22:25, 5:25] = True  # a ring: the car
    shadow = np.zeros_like(change)
    shadow[10:20, 10:20] = True     # its dark windows, inside its outline
    shadow[26:32, 5:25] = True      # the shadow it casts, beside it
    out = hull_fill(change, shadow)
    assert out[15, 15] and not out[28, 15]


def test_shadow_model_tracks_a_change_of_illuminant():
    """Dynamic calibration (thesis 6.2.2): the sky's share of the light changes (late afternoon); with forgetting
    the learned ratios follow."""
    rng = np.random.default_rng(5)
    model = SceneShadowModel(forgetting=0.1)
    grey = np.array([[120.0, 120.0, 120.0]])

    def frames(truth, count):
        for _ in range(count):
            bg = np.clip(rng.normal([110, 120, 125], 15, (60, 80, 3)), 5, 240).astype(np.float32)
            img = bg.copy()
            img[10:40, 10:70] = bg[10:40, 10:70] * truth
            model.update(img + rng.normal(0, 1.0, img.shape), bg)

    morning, evening = np.array([0.22, 0.28, 0.40]), np.array([0.40, 0.45, 0.60])
    frames(morning, 20)
    np.testing.assert_allclose(model.shadow_ratio(grey)[0], morning, rtol=0.08)
    frames(evening, 40)
    np.testing.assert_allclose(model.shadow_ratio(grey)[0], evening, rtol=0.08)
