"""The thesis's noise-limited method (5.1-5.6) against hand-computed truth: the look-up tables equal the union
of k-sigma ellipses (noise at the reference's P_G) for dark references too, and the 131 lines are made in
x/y space."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from noise_shadow_ros.core.detect import LABEL_CHANGE, LABEL_SHADOW, Detector, NoiseTable, build_noise_limited_regions
from noise_shadow_ros.core.detect.classifiers import noise_limited_lines
from noise_shadow_ros.core.detect.regions import green_levels

from detect_helpers import AffineNoise
from detect_helpers import TrueShadowLines as Lines

RATIO = np.array([0.55, 0.6, 0.68])


def ellipses(noise, lit, ambient, green, samples=801):
    """Centres (offsets from the n = 1 point) and sigma_x, sigma_y (5.1)-(5.2) along the line, with P_G the
    reference's green all along it and P_R = x P_G, P_B = y P_G."""
    n = np.linspace(0.0, 1.0, samples)
    rgb = ambient + n[:, None] * (lit - ambient)
    x, y = rgb[:, 0] / rgb[:, 1], rgb[:, 2] / rgb[:, 1]
    green = np.asarray(green, dtype=float)[..., None]
    sg2 = noise.sigma_temporal(1, green) ** 2 / green ** 2
    sx = x * np.sqrt(noise.sigma_temporal(0, x * green) ** 2 / (x * green) ** 2 + sg2)
    sy = y * np.sqrt(noise.sigma_temporal(2, y * green) ** 2 / (y * green) ** 2 + sg2)
    return x - x[-1], y - y[-1], sx, sy


def union_of_ellipses(noise, lit, ambient, green, dx, dy, k=2.0):
    """(5.1)-(5.2) by brute force: is offset (dx, dy) within k sigma of some point of the line?"""
    cx, cy, sx, sy = ellipses(noise, lit, ambient, green)
    d2 = ((np.asarray(dx)[..., None] - cx) / (k * sx)) ** 2 + ((np.asarray(dy)[..., None] - cy) / (k * sy)) ** 2
    return d2.min(axis=-1) <= 1.0


@pytest.mark.parametrize("max_value, greens", [(255, (0.8, 3.0, 8.0, 60.0)), (4095, (12.0, 60.0, 150.0, 900.0))])
def test_tables_hold_the_region_of_dark_references_too(max_value, greens):
    # figure 5.3 holds a region for every P_G; references darker than tier 0's extent (10 DN at 8 bits,
    # 164 DN at 12) used to be clipped to tier 0's grid and lost most of their region
    noise = AffineNoise(read=1.5 if max_value == 255 else 4.0, gain=0.05 if max_value == 255 else 0.4,
                        max_value=max_value)
    table = NoiseTable(noise)
    lines = Lines([[180.0, 150.0, 90.0], [60.0, 90.0, 150.0]], RATIO)
    regions = build_noise_limited_regions(lines, table, 2.0)
    clipped = build_noise_limited_regions(lines, table, 2.0, max_tiers=1)
    assert regions.info["tiers"] >= 2 and regions.table.shape[0] == regions.info["tiers"] * 2
    rng = np.random.default_rng(4)
    for line in range(2):
        lit, amb = lines.lit[line], lines.ambient[line]
        for green in greens:
            level = regions.levels[np.searchsorted(regions.levels, green)]  # the level the table rounds up to
            cx, cy, sx, sy = ellipses(noise, lit, amb, level)
            dx = rng.uniform(np.min(cx - 3 * sx), np.max(cx + 3 * sx), 3000)
            dy = rng.uniform(np.min(cy - 3 * sy), np.max(cy + 3 * sy), 3000)
            inside = union_of_ellipses(noise, lit, amb, level, dx, dy)
            assert 0.05 < inside.mean() < 0.95  # the sample sees both the region and its outside
            got = regions.contains(np.full(dx.shape, line), dx, dy, np.full(dx.shape, green))
            assert np.mean(got == inside) > 0.97, (line, green, np.mean(got == inside))
            if green < 0.04 * max_value / 3:  # the old single grid misses most of a dark region
                old = clipped.contains(np.full(dx.shape, line), dx, dy, np.full(dx.shape, green))
                assert old.sum() < 0.7 * inside.sum(), (line, green)


def test_green_levels_are_relative_steps_not_whole_dn():
    # rounding a 2.03 DN reference up to 3 DN would shrink its region by a third
    for max_value in (255, 4095):
        levels = green_levels(max_value)
        assert levels[0] == pytest.approx(0.5) and levels[-1] == pytest.approx(max_value)
        assert np.all(levels[1:] / levels[:-1] < 1.04)
        assert len(levels) < 255  # uint8 tables
    with pytest.raises(ValueError, match="green levels"):
        green_levels(0.25)


def _exact_shadow_share(noise, ref, comp, lit, amb, k=2.0):
    g = np.maximum(ref[:, 1], 0.5)
    dx = comp[:, 0] / np.maximum(comp[:, 1], 0.25) - ref[:, 0] / g
    dy = comp[:, 2] / np.maximum(comp[:, 1], 0.25) - ref[:, 2] / g
    levels = green_levels(noise.max_value)
    level = levels[np.minimum(np.searchsorted(levels, g), len(levels) - 1)]
    return union_of_ellipses(noise, lit, amb, level, dx, dy, k) & (comp.sum(axis=1) < ref.sum(axis=1))


def test_dark_surface_shadows_are_kept_at_the_rate_of_the_exact_region():
    # a dark grey (5 DN) in a light shadow: the detector keeps as shadow exactly the changed pixels that fall
    # in the union of ellipses of 5.1-5.2 (before the fix: 0 %, every dark reference's region was clipped)
    rng = np.random.default_rng(7)
    noise = AffineNoise(read=1.0, gain=0.05)
    grey = np.array([5.0, 5.0, 5.0])
    lines = Lines([[100.0, 100.0, 100.0], [160.0, 100.0, 60.0], [60.0, 100.0, 160.0]], RATIO)
    illuminant = SimpleNamespace(lines=lines, interpolated=lines)
    shape = (80, 80, 3)
    sigma = noise.sigma_temporal(0, grey)
    ref = grey + rng.normal(size=shape) * sigma / 4.0  # mean of 16 frames
    shadow = grey * RATIO
    comp = shadow + rng.normal(size=shape) * noise.sigma_temporal(0, shadow)
    det = Detector(noise, illuminant, method="noise_limited", lines="chart", reference_frames=16)
    det.set_reference(ref)
    labels = det.process(comp).labels.reshape(-1)
    changed = (labels == LABEL_SHADOW) | (labels == LABEL_CHANGE)
    assert changed.mean() > 0.3
    expected = _exact_shadow_share(noise, ref.reshape(-1, 3)[changed], comp.reshape(-1, 3)[changed],
                                   lines.lit[0], lines.ambient[0])
    got = labels[changed] == LABEL_SHADOW
    assert expected.mean() > 0.3
    assert abs(got.mean() - expected.mean()) < 0.03, (got.mean(), expected.mean())
    assert np.mean(got == expected) > 0.95


def test_131_lines_are_interpolated_in_xy_space():
    # 5.6: the new line sits at the centroid of the Delaunay triangle of the n = 1 points in x/y space (figure
    # 5.1), with the mean angle and length of its vertices' lines there
    lit = np.array([[100.0, 100.0, 40.0], [200.0, 100.0, 100.0], [50.0, 100.0, 220.0]])
    lines = Lines(lit, RATIO)
    profile = SimpleNamespace(lines=lines, interpolated=lines, interpolation={"levels": 1, "space": "lbr"})
    chosen = noise_limited_lines(profile, "interpolated")
    assert len(chosen.lit) == 4
    xy1 = lit[:, [0, 2]] / lit[:, [1]]
    new_lit = np.asarray(chosen.lit)[3]
    np.testing.assert_allclose(new_lit[[0, 2]] / new_lit[1], xy1.mean(axis=0), rtol=1e-9)
    amb = lines.ambient
    chord = amb[:, [0, 2]] / amb[:, [1]] - xy1
    angle = np.arctan2(chord[:, 1], chord[:, 0])
    mean_dir = np.array([np.cos(angle).mean(), np.sin(angle).mean()])
    end = xy1.mean(axis=0) + np.hypot(*chord.T).mean() * mean_dir / np.hypot(*mean_dir)
    new_amb = np.asarray(chosen.ambient)[3]
    np.testing.assert_allclose(new_amb[[0, 2]] / new_amb[1], end, rtol=1e-9)
    # the LBR centroid is elsewhere: the test tells the two spaces apart
    lbr_centroid = np.exp(np.log(xy1).mean(axis=0))
    assert np.max(np.abs(lbr_centroid - xy1.mean(axis=0))) > 0.05
    # a profile interpolated in x/y already, and the chart lines, are used as they are
    assert noise_limited_lines(SimpleNamespace(lines=lines, interpolated=lines, interpolation={"space": "xy"}),
                               "interpolated") is lines
    assert noise_limited_lines(profile, "chart") is lines
