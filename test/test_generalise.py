"""Issue #17: the street scene's truth, the light pairs, the neutral scene-learned shadow model and the attached-
shadow evidence step, each against known truth (small images, few frames)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from noise_shadow_ros.core.scene.attached import (EVIDENCE_CAST, EVIDENCE_OBJECT, attached_shadow_step,
                                                  texture_evidence)
from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel


# ---------------------------------------------------------------- the simulator
def test_light_pairs_have_the_stated_ratio_and_the_sun_warms_towards_the_horizon():
    from noise_shadow_ros.sim.spectra import LIGHT_KINDS, light_pair, luminance

    for kind in LIGHT_KINDS:
        pair = light_pair(kind, ratio=2.0)
        assert pair.ratio == 2.0
        assert luminance(pair.ambient_values) == pytest.approx(1.0, rel=1e-6)
        assert luminance(pair.direct_values) == pytest.approx(2.0, rel=1e-6)
    low, high = light_pair("sun_sky", elevation_deg=5), light_pair("sun_sky", elevation_deg=60)
    w = np.arange(360, 781)
    blue_red = lambda v: v[(w >= 420) & (w < 480)].sum() / v[(w >= 620) & (w < 680)].sum()  # noqa: E731
    assert blue_red(low.direct_values) < blue_red(high.direct_values)       # a low sun is redder
    assert low.ratio < high.ratio                                           # and weaker against the sky
    with pytest.raises(ValueError, match="unknown light kind"):
        light_pair("moonlight")


@pytest.mark.parametrize("kind", ["people", "cars"])
def test_street_truth_people_touch_their_shadows_cars_cast_beside(kind):
    from noise_shadow_ros.sim.street import street_scene

    scene = street_scene(pair="outdoor", size=(96, 72), frames=40, seed=3, objects=kind, n_objects=1, speed=2.0,
                         shadow_azimuth_deg=0.0, shadow_length=0.8, penumbra_px=1.0, jpeg_quality=None,
                         first_enter=0)
    obj = scene.objects[0]
    k = obj.enter + int(40 / abs(obj.velocity[0])) // 2     # about mid-image
    k = min(k, 39)
    electrons, n, objects = scene.render(k)
    image, labels = scene.frame(k)
    assert objects.any() and (labels == 50).any()
    np.testing.assert_array_equal(labels == 255, objects)
    assert np.all(n[objects] == 1.0) and np.all(n[labels == 50] < scene.penumbra_unknown)
    # shadows fall towards +x (azimuth 0): their centroid lies right of the object's
    ys, xs = np.nonzero(labels == 50)
    oy, ox = np.nonzero(objects)
    assert xs.mean() > ox.mean()
    touching = ndimage.binary_dilation(objects, np.ones((3, 3)), iterations=2) & (n < 0.5)
    assert touching.any()       # a person stands on the shadow; a car's shadow starts under it
    # the shadow is the same surface, less lit: I/B follows the pair's ratio in the umbra
    lit = scene.floor_ambient + scene.floor_direct
    umbra = (n == 0) & ~objects
    if umbra.any():
        np.testing.assert_allclose(electrons[umbra], scene.floor_ambient[umbra], rtol=1e-5)
    assert image.dtype == np.uint8 and image.shape == (72, 96, 3)
    assert np.all(lit > 0)


def test_street_response_jpeg_and_exposure_steps_act_and_are_reproducible():
    from noise_shadow_ros.sim.street import apply_response, random_street, street_scene

    x = np.linspace(0, 1, 11)
    for r in ("srgb", "gamma:2.2", "filmic"):
        y = apply_response(x, r)
        assert y[0] == pytest.approx(0) and y[-1] == pytest.approx(1) and np.all(np.diff(y) > 0)
    with pytest.raises(ValueError, match="unknown response"):
        apply_response(x, "log")
    a = street_scene(size=(64, 48), frames=10, seed=1, jpeg_quality=None, exposure_steps=[(5, 0.7)])
    f4, f5 = a.frame(4)[0].astype(float), a.frame(5)[0].astype(float)
    assert f5.mean() < 0.95 * f4.mean()                  # the exposure step darkens everything
    b = street_scene(size=(64, 48), frames=10, seed=1, jpeg_quality=60, exposure_steps=[(5, 0.7)])
    assert not np.array_equal(b.frame(4)[0], a.frame(4)[0])
    np.testing.assert_array_equal(b.frame(4)[0], b.frame(4)[0])
    s1, settings = random_street(7, size=(64, 48), frames=20)
    s2, _ = random_street(7, size=(64, 48), frames=20)
    np.testing.assert_array_equal(s1.frame(3)[0], s2.frame(3)[0])
    assert settings["light"]["kind"] in ("sun_sky", "overcast", "led_sodium", "fluorescent_tungsten", "led",
                                         "sodium", "tungsten_fluorescent")


# ---------------------------------------------------------------- the shadow model
def test_the_core_never_imports_the_simulator_and_is_handed_its_prior():
    """The scene path (pipeline, shadow model with either built-in prior) loads no ``noise_shadow_ros.sim``; a
    prior rendered by the simulator is handed in as (ambient, lit) and reproduces the light's ratios."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from noise_shadow_ros.core.scene.pipeline import VideoPipeline\n"
            "from noise_shadow_ros.core.scene.scene_shadow import SceneShadowModel\n"
            "VideoPipeline(); SceneShadowModel(prior='outdoor'); SceneShadowModel()\n"
            "print(sorted(m for m in sys.modules if m.startswith('noise_shadow_ros.sim')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
    from noise_shadow_ros.sim import prior_surfaces

    ambient, lit, description = prior_surfaces("outdoor")
    model = SceneShadowModel(prior=(ambient, lit))
    assert model.prior_source == "given" and "outdoor" in description
    ratio = model.shadow_ratio(lit)
    np.testing.assert_allclose(np.median(ratio / (ambient / lit), axis=0), 1.0, atol=0.05)


def test_neutral_model_learns_a_coloured_shadow_it_was_not_told_about():
    """A sodium-lit shadow (deep, strongly coloured) among darker objects: the neutral prior knows nothing of it;
    the umbra (mode) and its colour are learned within the tolerance, where the former outdoor prior is off."""
    rng = np.random.default_rng(0)
    truth = np.array([0.12, 0.25, 0.55])
    model = SceneShadowModel()
    assert model.prior_source.startswith("neutral")
    np.testing.assert_allclose(model.shadow_ratio(np.array([110.0, 120.0, 125.0])), 0.5, rtol=1e-6)
    for _ in range(20):
        bg = np.clip(rng.normal([110, 120, 125], 15, (80, 100, 3)), 20, 240).astype(np.float32)
        img = bg.copy()
        n = np.clip(rng.uniform(-0.6, 0.3, (30, 60)), 0, 1)[..., None]
        img[10:40, 20:80] = bg[10:40, 20:80] * (truth + n * (1 - truth))
        img[45:75, 10:90] = bg[45:75, 10:90] * rng.uniform(0.02, 0.6, (30, 80, 1))  # dark objects, grey
        model.update(img + rng.normal(0, 1.0, img.shape), bg)
    learned = model.shadow_ratio(np.array([110.0, 120.0, 125.0]))
    np.testing.assert_allclose(learned, truth, rtol=0.15)
    with pytest.raises(ValueError, match="prior"):
        SceneShadowModel(prior="sunset")
    with pytest.raises(ValueError, match="umbra"):
        SceneShadowModel(umbra="median")


def test_candidates_darker_than_the_histogram_s_range_do_not_become_the_umbra():
    """CDnet highway's case: many dark grey object pixels (ratio 0.012-0.024, below the umbra histogram's range
    with the neutral prior) and a smaller real shadow (ratio 0.35). They used to pile up in the first bin and
    be taken for the umbra (clamped at min_ratio 0.03); they are not counted now, and the shadow is learned."""
    rng = np.random.default_rng(4)
    model = SceneShadowModel()
    for _ in range(15):
        bg = np.clip(rng.normal([120, 120, 120], 10, (80, 100, 3)), 40, 240).astype(np.float32)
        img = bg.copy()
        img[5:25, 10:40] = bg[5:25, 10:40] * 0.35                                     # 600 px of shadow
        img[30:75, 5:95] = bg[30:75, 5:95] * rng.uniform(0.012, 0.024, (45, 90, 1))  # 4050 px of dark car
        model.update((img + rng.normal(0, 0.3, img.shape)).astype(np.float32), bg)
    np.testing.assert_allclose(model.shadow_ratio(np.array([120.0, 120.0, 120.0])), 0.35, rtol=0.1)


def _spread_scene(model, spread, frames=12, seed=0):
    """A 0.3 umbra (every channel) whose depth varies from pixel to pixel by ``spread`` (log, 1 sigma), as a
    response curve other than the assumed one makes it vary with the surface, beside darker grey objects."""
    rng = np.random.default_rng(seed)
    for _ in range(frames):
        bg = np.clip(rng.normal([110, 120, 125], 15, (80, 100, 3)), 20, 240).astype(np.float32)
        img = bg.copy()
        depth = 0.3 * np.exp(rng.normal(0.0, spread, (30, 60, 1)))
        img[10:40, 20:80] = bg[10:40, 20:80] * depth
        img[45:75, 10:90] = bg[45:75, 10:90] * rng.uniform(0.02, 0.2, (30, 80, 1))
        model.update((img + rng.normal(0, 0.5, img.shape)).astype(np.float32), bg)
    return model


def test_learned_error_is_the_spread_the_scene_s_umbra_shows():
    """learned_error (the default): the line's relative error grows with the spread of the umbra's depth the scene shows
    (one-sided RMS below the peak: for a Gaussian spread about 0.6-1 sigma once the window cuts it), and stays
    at the default where the umbra is uniform; the umbra itself is unchanged."""
    colour = np.array([110.0, 120.0, 125.0])
    plain = _spread_scene(SceneShadowModel(learned_error=False), 0.15)
    spread = _spread_scene(SceneShadowModel(), 0.15)
    uniform = _spread_scene(SceneShadowModel(), 0.0)
    np.testing.assert_allclose(spread.shadow_ratio(colour), plain.shadow_ratio(colour), rtol=1e-9)
    np.testing.assert_allclose(plain.shadow_ratio(colour)[1], 0.3, rtol=0.15)
    e_plain, e_spread, e_uniform = (m.shadow_ratio_error(colour)[1] for m in (plain, spread, uniform))
    assert e_plain < 0.08                                   # the floor and the prior's share only
    assert 0.08 < e_spread < 0.2, e_spread                  # about the 0.15 spread, added in quadrature
    assert e_uniform < e_plain + 0.03, (e_uniform, e_plain)  # a uniform umbra adds (almost) nothing


# ---------------------------------------------------------------- attached-shadow evidence
def _textured(rng, shape=(40, 60)):
    from scipy.ndimage import gaussian_filter

    tex = gaussian_filter(rng.standard_normal(shape), 1.0)
    tex = 1.0 + 0.25 * tex / tex.std()
    return (np.array([120.0, 110.0, 90.0]) * tex[..., None]).astype(np.float32)


def test_texture_evidence_says_cast_for_a_scaled_background_and_object_for_another_surface():
    rng = np.random.default_rng(1)
    ref = _textured(rng)
    img = ref.copy()
    img[:, :30] *= np.float32(0.4)                                            # a cast shadow: texture scaled
    img[:, 30:] = _textured(np.random.default_rng(9))[:, 30:] * 0.5           # an object: its own surface
    img += rng.normal(0, 1.0, img.shape).astype(np.float32)
    var = np.ones_like(img)
    ev = texture_evidence(img, ref, var)
    assert np.mean(ev[5:-5, 5:25] == EVIDENCE_CAST) > 0.95
    assert np.mean(ev[5:-5, 35:-5] == EVIDENCE_OBJECT) > 0.85   # chance correlation of 49 px: sd about 0.15
    flat = np.full_like(ref, 100.0)                                           # no texture: no evidence
    assert np.all(texture_evidence(flat * 0.4 + rng.normal(0, 1, flat.shape).astype(np.float32), flat, var) == 0)


def test_attached_step_gives_swept_shadow_back_unless_it_shows_an_object():
    rng = np.random.default_rng(2)
    ref = _textured(rng)
    img = ref.copy()
    img[:, :30] *= np.float32(0.4)
    img[:, 30:] = _textured(np.random.default_rng(9))[:, 30:] * 0.5
    change = np.ones(ref.shape[:2], bool)                 # the hull took everything
    swept = np.ones_like(change)                          # and all of it passed the shadow test
    out = attached_shadow_step(change, swept, img, ref, np.ones_like(img))
    assert np.mean(out[5:-5, 5:25]) < 0.05                # the cast shadow is shadow again
    assert np.mean(out[5:-5, 35:-5]) > 0.9                # the object stays change
    cast_only = attached_shadow_step(change, swept, img, ref, np.ones_like(img), mode="cast")
    assert np.mean(cast_only[5:-5, 35:-5]) > 0.97       # only chance correlations of the object are given back
    with pytest.raises(ValueError, match="mode"):
        attached_shadow_step(change, swept, img, ref, np.ones_like(img), mode="hull")


def _attached_step_full_frame(change, swept, image, reference, variance, radius, mode, share):
    """The evidence step as first written: the evidence over the whole frame, then the swept pixels' decisions."""
    swept = swept & change
    ev = texture_evidence(image, reference, variance, radius, 2.0, 0.6, 0.3 if mode == "cast" else 0.6)
    if mode == "cast":
        cast = swept & (ev == EVIDENCE_CAST)
    elif mode == "object":
        cast = swept & (ev != EVIDENCE_OBJECT)
    else:
        cast = swept & ((ev == EVIDENCE_CAST) | ((ev == 0) & share.flat_is_shadow()))
        share.update(int(np.count_nonzero(swept & (ev == EVIDENCE_CAST))),
                     int(np.count_nonzero(swept & (ev == EVIDENCE_OBJECT))))
    return change & ~cast


def test_attached_step_at_the_swept_pixels_equals_the_full_frame_evidence_on_street_frames():
    """The step computes its windows only around the swept pixels (texture_correlation_at): on frames of a
    simulated street through the default pipeline, the same values, masks and scene share as the evidence
    computed over the whole frame, for every mode."""
    from noise_shadow_ros.core.scene.attached import SweptShare, texture_correlation, texture_correlation_at
    from noise_shadow_ros.core.scene.pipeline import VideoPipeline, _noise_sigma
    from noise_shadow_ros.sim.street import street_scene

    scene = street_scene(size=(96, 72), frames=40, seed=5, objects="people", n_objects=2, speed=2.0,
                         jpeg_quality=85, first_enter=0)
    pipe = VideoPipeline(transfer="srgb")
    pipe.calibrate([scene.frame(k)[0] for k in range(16)])
    pipe.keep_details = True
    checked = 0
    shares = {m: (SweptShare(min_evidence=20), SweptShare(min_evidence=20)) for m in ("object", "cast", "scene")}
    for k in range(16, 40):
        pipe.process(scene.frame(k)[0])
        d = pipe.last_details
        image, reference = d["linear"], d["reference"]
        variance = _noise_sigma(pipe.noise, image) ** 2
        # the mask the step saw: the final change and the pixels it gave back to the shadow
        change, swept = d["change"] | d.get("attached_cast", False), d["shadow_test"]
        if not (swept & change).any():
            continue
        checked += 1
        flat = np.flatnonzero(swept & change)
        rho, snr2 = texture_correlation(image, reference, variance, 3)
        rho_at, snr2_at = texture_correlation_at(image, reference, variance, flat, 3)
        np.testing.assert_array_equal(rho_at, rho.ravel()[flat])
        np.testing.assert_array_equal(snr2_at, snr2.ravel()[flat])
        for mode, (fast_share, full_share) in shares.items():
            fast = attached_shadow_step(change, swept, image, reference, variance, mode=mode, share=fast_share)
            full = _attached_step_full_frame(change, swept, image, reference, variance, 3, mode, full_share)
            np.testing.assert_array_equal(fast, full)
            assert (fast_share.cast, fast_share.object) == (full_share.cast, full_share.object)
    assert checked >= 3
    # any pixels: isolated ones at the corners of 16-px tiles apart from each other (each its own box, whose
    # crop must reach beyond it), at the image's corners, and scattered ones
    where = np.zeros(image.shape[:2], bool)
    where[[16, 31, 48, 63, 0, 71, 0, 71], [16, 63, 31, 48, 0, 0, 95, 95]] = True
    where_scattered = np.random.default_rng(0).random(image.shape[:2]) < 0.03
    for radius in (1, 3, 5):
        rho, snr2 = texture_correlation(image, reference, variance, radius)
        for mask in (where, where_scattered):
            rho_at, snr2_at = texture_correlation_at(image, reference, variance, np.flatnonzero(mask), radius)
            np.testing.assert_array_equal(rho_at, rho[mask])
            np.testing.assert_array_equal(snr2_at, snr2[mask])


# ---------------------------------------------------------------- round 3: edge-aware windows, side band, regions
def test_edge_aware_windows_see_only_the_shadow_side_of_an_object_boundary():
    """Beside an object's boundary a 7x7 window straddles object and shadow, and the shadow's pixels there read as
    'object'; with the windows over the shadow-like pixels only, they read as cast. The masked window statistics
    equal a direct computation over the window's masked pixels."""
    from noise_shadow_ros.core.scene.attached import texture_correlation, texture_correlation_at

    rng = np.random.default_rng(3)
    ref = _textured(rng)
    img = ref.copy()
    img[:, 30:] *= np.float32(0.4)                                        # the cast shadow, right of column 30
    img[:, :30] = _textured(np.random.default_rng(9))[:, :30] * 0.5      # the object, left of it
    img += rng.normal(0, 1.0, img.shape).astype(np.float32)
    var = np.ones_like(img)
    shadow_like = np.zeros(ref.shape[:2], bool)
    shadow_like[:, 30:] = True
    change = np.ones(ref.shape[:2], bool)
    near = np.zeros_like(shadow_like)
    near[5:-5, 30:33] = True                                              # shadow pixels within 2 px of the object
    plain = attached_shadow_step(change, shadow_like, img, ref, var, mode="cast")
    aware = attached_shadow_step(change, shadow_like, img, ref, var, mode="cast", edge_aware=True)
    assert np.mean(~plain[near]) < 0.5                                    # straddling windows: few given back
    assert np.mean(~aware[near]) > 0.95                                   # edge-aware: the shadow is shadow
    # the masked statistics against the direct sums at one pixel (y 20, x 31: its window has 5 of 7 columns in)
    rho, snr2 = texture_correlation(img, ref, var, 3, mask=shadow_like)
    y, x = 20, 31
    win = (slice(y - 3, y + 4), slice(x - 3, x + 4))
    m = shadow_like[win]
    i, b = img[win][m].astype(float), ref[win][m].astype(float)           # (35, 3)
    di, db = i - i.mean(axis=0), b - b.mean(axis=0)
    expected = (di * db).sum() / np.sqrt((di**2).sum() * (db**2).sum())
    assert rho[y, x] == pytest.approx(expected, abs=1e-4)
    a = i.sum() / b.sum()
    assert snr2[y, x] == pytest.approx(a * a * (db**2).mean(axis=0).sum() / 3.0, rel=1e-3)
    flat = np.flatnonzero(near)
    rho_at, snr2_at = texture_correlation_at(img, ref, var, flat, 3, mask=shadow_like)
    np.testing.assert_allclose(rho_at, rho.ravel()[flat], atol=1e-6)
    np.testing.assert_allclose(snr2_at, snr2.ravel()[flat], rtol=1e-5)


def test_side_band_finds_the_cast_shadow_below_a_dark_object_whose_columns_have_no_sure_pixel():
    """A dark car: every pixel of its lower body is shadow-like, sure change only in alternate columns of its
    upper body; its cast shadow lies below it (axis down). Without the band the all-shadow-like columns' walk
    back meets no change, and their shadow stays with the car; with it, the far end of every column is cast."""
    from noise_shadow_ros.core.scene.geometry import shadow_side_split

    sure = np.zeros((40, 30), bool)
    sure[5:10, 5:25:3] = True                     # sure pixels in columns 5, 8, ..., 23 only
    candidates = np.zeros_like(sure)
    candidates[5:30, 5:25] = True                 # the dark body (rows 5-22) and its shadow (rows 23-29)
    candidates &= ~sure
    plain = shadow_side_split(candidates, sure, (1, 0))
    banded = shadow_side_split(candidates, sure, (1, 0), band=2)
    no_sure_columns = [c for c in range(5, 25) if c not in range(5, 25, 3)]
    assert not plain[:, no_sure_columns].any()
    assert banded[27:30, 5:25].all()              # the far end of every column: cast
    assert not banded[5:16, 5:25].any()           # the body near its sure pixels: not
    np.testing.assert_array_equal(shadow_side_split(candidates, sure, (1, 0), backend="numba", band=2), banded)
    assert not shadow_side_split(candidates, sure, None, band=2).any()


def test_between_fill_takes_what_the_object_bounds_and_leaves_what_reaches_the_scene():
    from noise_shadow_ros.core.detect.steps import between_fill

    change = np.zeros((20, 20), bool)
    change[2:6, 5:15] = True
    change[12:14, 5:15] = True
    change[6:12, 5] = True                        # a "C": top, bottom and the left side
    shadow = np.zeros_like(change)
    shadow[6:12, 6:10] = True                     # inside the C: bounded by the blob above and below
    shadow[14:18, 5:15] = True                    # below the C, reaching the scene: a cast shadow
    shadow[6:9, 14:18] = True                     # right of the C's opening, reaching the scene
    out = between_fill(change, shadow, 10)
    assert out[6:12, 6:10].all() and not out[14:18].any() and not out[6:9, 14:18].any()
    assert not between_fill(change, shadow, 1000)[6:12, 6:10].any()     # blobs below min_area bound nothing


def test_swept_regions_contact_is_the_share_of_the_ring_on_the_scene():
    from noise_shadow_ros.core.scene.attached import swept_regions

    sure = np.zeros((20, 20), bool)
    sure[2:10, 2:10] = True
    swept = np.zeros_like(sure)
    swept[4:6, 4:6] = True                        # inside the object: its ring is all sure change
    swept[10:13, 2:10] = True                     # below it: ring = the object's bottom row + the scene
    change = sure | swept
    labels, contact, n = swept_regions(swept, sure, change)
    assert n == 3
    inner, below = labels[4, 4], labels[11, 5]
    assert contact[inner] == 0.0
    ring = ndimage.binary_dilation(swept & (labels == below), np.ones((3, 3))) & ~swept
    assert contact[below] == pytest.approx(np.count_nonzero(ring & ~change) / np.count_nonzero(ring))
    assert 0.5 < contact[below] < 1.0


def test_pipeline_options_of_round_3_are_checked():
    from noise_shadow_ros.core.scene.pipeline import VideoPipeline

    pipe = VideoPipeline(transfer="srgb")
    assert pipe.attached_edge_aware is True and pipe.side_band == 16 and pipe.hull is True     # the defaults
    assert VideoPipeline(transfer="srgb", hull="between").hull == "between"
    with pytest.raises(ValueError, match="hull"):
        VideoPipeline(transfer="srgb", hull="convex")
    with pytest.raises(ValueError, match="attached_evidence"):
        VideoPipeline(transfer="srgb", attached_evidence="texture")
    change = np.ones((8, 8), bool)
    img = np.ones((8, 8, 3), np.float32)
    with pytest.raises(ValueError, match="sure change"):
        attached_shadow_step(change, change, img, img, img, mode="region")


def test_region_mode_gives_back_a_flat_swept_region_on_the_scene_and_keeps_one_inside_the_object():
    """On flat ground (no texture evidence) the region test decides by contact: a swept strip below the object,
    on the scene, is shadow again; a swept patch enclosed by the object's sure change stays change."""
    sure = np.zeros((30, 30), bool)
    sure[2:14, 5:25] = True
    swept = np.zeros_like(sure)
    swept[6:9, 10:15] = True                     # inside the object
    swept[14:18, 5:25] = True                    # below it, on the scene
    sure &= ~swept
    change = sure | swept
    flat = np.full((30, 30, 3), 100.0, np.float32)
    out = attached_shadow_step(change, swept, flat * 0.5, flat, np.ones_like(flat), mode="region", sure=sure)
    assert out[6:9, 10:15].all()
    assert not out[14:18, 5:25].any()
    assert np.array_equal(out & ~swept, sure)
