"""The shadows scene: ground truth consistent with the physics (4.12, 4.13) and with itself."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from noise_shadow_ros.sim import camera_preset, render_surfaces, shadows_scene
from noise_shadow_ros.sim.shadows import LABEL_OBJECT, LABEL_SHADOW, LABEL_UNKNOWN

SIZE = (160, 120)
FRAMES = 12


@pytest.fixture(scope="module")
def scene():
    return shadows_scene("i400_ccd", "indoor", frames=FRAMES, size=SIZE, seed=5)


@pytest.fixture(scope="module")
def frames(scene):
    return list(scene.frames())


def test_masks_labels_and_n_map_are_consistent(scene, frames):
    assert len(frames) == FRAMES
    assert frames[0].object_mask.sum() == 0  # objects enter later
    assert max(f.object_mask.sum() for f in frames) > 200
    umbra = penumbra = 0
    for f in frames:
        assert f.image.shape == (120, 160, 3) and f.image.dtype == np.uint8
        assert f.n_map.shape == (120, 160) and f.n_map.min() >= 0 and f.n_map.max() <= 1
        assert not np.any(f.shadow_mask & f.object_mask)
        assert np.all(f.n_map[f.shadow_mask] < 1)
        assert np.all(f.n_map[~f.shadow_mask] == 1)  # n < 1 only in shadows (objects are lit)
        np.testing.assert_array_equal(f.labels == LABEL_OBJECT, f.object_mask)
        shadow_label = f.labels == LABEL_SHADOW
        assert np.all(f.shadow_mask[shadow_label]) and np.all(f.n_map[shadow_label] < scene.penumbra_unknown)
        assert set(np.unique(f.labels)) <= {0, LABEL_SHADOW, LABEL_UNKNOWN, LABEL_OBJECT}
        assert np.all(f.labels[~f.shadow_mask & ~ndimage.binary_dilation(f.object_mask, np.ones((3, 3)))] == 0)
        umbra += int(np.sum(f.shadow_mask & (f.n_map == 0)))
        penumbra += int(np.sum(f.shadow_mask & (f.n_map > 0.1) & (f.n_map < 0.9)))
    assert umbra > 100 and penumbra > 100  # an area light: umbra and a soft penumbra


def test_noise_free_follows_the_dual_illumination_model(scene, frames):
    """Away from edges the expected output is offset + P(0) + n (P(1) - P(0)) of the pixel's surface (4.13)."""
    offset = scene.camera.offset_dn(scene.exposure_s)
    p0, p1 = scene.surfaces.ambient, scene.surfaces.lit
    checked_umbra = checked_lit = 0
    for f in frames:
        same = ndimage.minimum_filter(f.surface_labels, 5) == ndimage.maximum_filter(f.surface_labels, 5)
        flat_n = ndimage.minimum_filter(f.n_map, 5) == ndimage.maximum_filter(f.n_map, 5)
        interior = same & flat_n
        interior[:2] = interior[-2:] = False
        interior[:, :2] = interior[:, -2:] = False
        sel = interior & f.shadow_mask
        if sel.any():
            expected = offset + p0[f.surface_labels[sel]] + f.n_map[sel][:, None] * (
                p1[f.surface_labels[sel]] - p0[f.surface_labels[sel]])
            np.testing.assert_allclose(f.noise_free[sel], expected, rtol=1e-5, atol=1e-3)
            checked_umbra += int(sel.sum())
        lit = interior & ~f.shadow_mask
        np.testing.assert_allclose(f.noise_free[lit], offset + p1[f.surface_labels[lit]], rtol=1e-5, atol=1e-3)
        checked_lit += int(lit.sum())
        # the shadow-free image is the empty floor wherever there is no object (nor its 1-px ring)
        away = ~ndimage.binary_dilation(f.object_mask, iterations=2)
        away[[0, -1]] = False  # the demosaic's border rows / columns copy their inner neighbours
        away[:, [0, -1]] = False
        np.testing.assert_allclose(f.shadow_free[away], scene.background_noise_free()[away], atol=1e-3)
        # the camera's noise is centred on the noise-free image
        resid = f.image.astype(np.float64) - f.noise_free
        assert abs(resid[lit].mean()) < 0.3
    assert checked_umbra > 100 and checked_lit > 10000


def test_shadows_fall_on_coloured_surfaces_and_change_their_chromaticity(scene, frames):
    truth = scene.truth["surfaces"]
    floor = [name for name, s in truth.items() if s["role"] in ("floor", "rug")]
    shadowed = set()
    for f in frames:
        shadowed |= set(np.unique(f.surface_labels[f.shadow_mask & (f.n_map < 0.5)]).tolist())
    names = [scene.surface_names[i] for i in shadowed]
    assert len([n for n in names if n.startswith("chart:") and "neutral" not in n]) >= 1
    assert len(names) >= 2
    ratios = np.array([truth[n]["shadow_ratio"] for n in floor])
    band = ratios[:, 0] / ratios[:, 1]  # how the R/G band ratio scales into shadow
    assert np.ptp(band) > 0.03  # differs between surfaces: shadows change chromaticity surface by surface


def test_metamer_object_matches_the_shadowed_rug(scene, frames):
    met = scene.truth["metamer"]
    np.testing.assert_allclose(met["lit_rgb"], met["rug_shadowed_rgb"], rtol=1e-6)
    index = scene.surface_names.index(met["object"])
    rug = scene.surface_names.index(met["matches"])
    on_rug = 0
    for f in frames:
        obj = f.surface_labels == index
        if obj.any():
            ring = ndimage.binary_dilation(obj, iterations=3) & ~obj
            on_rug += int(np.sum(f.surface_labels[ring] == rug))
    assert on_rug > 50  # it travels over the rug it imitates


def test_truth_ratios_match_render_surfaces(scene):
    again = render_surfaces(scene.reflectances, scene.pair, scene.camera, exposure_s=scene.exposure_s)
    for name, s in scene.truth["surfaces"].items():
        np.testing.assert_allclose(s["shadow_ratio"], again.shadow_ratio[s["index"]], rtol=1e-9)


def test_determinism_and_background(scene, frames):
    again = shadows_scene("i400_ccd", "indoor", frames=FRAMES, size=SIZE, seed=5)
    assert again.frame(7).image.tobytes() == frames[7].image.tobytes()
    assert again.frame(7).labels.tobytes() == frames[7].labels.tobytes()
    other = shadows_scene("i400_ccd", "indoor", frames=FRAMES, size=SIZE, seed=6)
    assert other.frame(7).image.tobytes() != frames[7].image.tobytes()
    bg = scene.background(6)
    assert bg.shape == (6, 120, 160, 3)
    np.testing.assert_allclose(bg.astype(np.float64).mean(axis=0)[2:-2, 2:-2].mean(axis=(0, 1)),
                               scene.background_noise_free()[2:-2, 2:-2].mean(axis=(0, 1)), atol=0.3)
    with pytest.raises(ValueError, match="frame index"):
        scene.frame(FRAMES)


def test_raw_and_outdoor_variants():
    raw = shadows_scene(camera_preset("cmos", output="bayer"), "outdoor", frames=4, size=(96, 64), seed=1)
    f = raw.frame(3)
    assert f.image.shape == (64, 96) and f.image.dtype == np.uint16 and f.noise_free.shape == (64, 96)
    three = shadows_scene("ideal", "outdoor", frames=4, size=(96, 64), seed=1)
    g = three.frame(3, with_truth=False)
    assert g.image.shape == (64, 96, 3) and g.noise_free is None


def test_off_chart_floor_keeps_the_layout_and_has_no_chart_surface(scene, frames):
    off = shadows_scene("i400_ccd", "indoor", frames=FRAMES, size=SIZE, seed=5, floor="off_chart")
    assert off.truth["floor"] == "off_chart" and scene.truth["floor"] == "mixed"
    floor_kinds = [s["kind"] for s in off.truth["surfaces"].values() if s["role"] != "object"]
    assert len(floor_kinds) == 8 and set(floor_kinds) == {"off_chart"}
    assert len(set(off.surface_names)) == len(off.surface_names)
    # same layout, light and objects: the surface index map and the n map are the mixed floor's
    f = off.frame(7)
    np.testing.assert_array_equal(f.surface_labels, frames[7].surface_labels)
    np.testing.assert_array_equal(f.n_map, frames[7].n_map)
    assert not np.array_equal(f.noise_free, frames[7].noise_free)  # other colours
    met = off.truth["metamer"]  # the metamer still imitates the (now off-chart) rug in shadow
    assert met["matches"].startswith("floor:off_chart")
    np.testing.assert_allclose(met["lit_rgb"], met["rug_shadowed_rgb"], rtol=1e-6)
    with pytest.raises(ValueError, match="floor"):
        shadows_scene("i400_ccd", "indoor", frames=2, size=SIZE, seed=5, floor="chart")
