"""Noise-limited shadow regions as look-up tables (thesis 5.1-5.4, figure 5.3).

For one calibration line in band-ratio space ``x = R/G, y = B/G`` (5.3) and one reference green value
``P_G``, the thesis's region is the union, along the line ``n in [0, 1]``, of the ``k``-sigma ellipses with
semi-axes ``k sigma_x``, ``k sigma_y`` from (5.1)-(5.2), ``P_R = x P_G`` and ``P_B = y P_G`` (the noise taken
at the reference pixel's ``P_G`` all along the line, as the thesis did). Temporal noise grows more slowly
than the signal, so the regions shrink as ``P_G`` grows: they are nested, and one grey-level image per line
encodes all of them (figure 5.3). Our table stores in each cell of a grid over the offset ``(dx, dy)`` from
the line's ``n = 1`` point the index of the *largest* green level whose region still contains the cell; a
comparison pixel is inside the region of a reference with green ``P_G`` exactly when the table's value is at
least the index of ``P_G``'s level (levels are rounded up, so the test errs towards "change").

The thesis's masks hold a region for every ``P_G`` (0-255, figure 5.3). One grid cannot: a dark reference's
region is tens of times larger than a bright one's. So the tables come in *tiers*: tier 0 spans the region
of the green level at ``extent_fraction`` of full scale and serves every brighter reference; each further
tier spans the region of a darker level (geometrically spaced, down to the darkest tabulated level, 1 DN) and
serves the references between its level and the previous tier's. Without them every reference darker than
``extent_fraction`` of full scale (10 DN at 8 bits, 164 DN at 12 bits) had its region clipped to the bright
grid, and its shadows were called change (measured on the ``shadows`` scenes: 0 % of such shadow pixels
kept against 29 % (8-bit) / 44-59 % (12-bit) by the exact union of ellipses).

Each region is drawn as the convex hull of the union of ellipses, from its support function
``h(u) = max_n [c(n).u + sqrt(a(n)^2 u_x^2 + b(n)^2 u_y^2)]`` sampled in ``directions`` directions (the union
itself is convex up to the change of the ellipses' aspect ratio along the line), and filled with
``cv2.fillConvexPoly`` level by level, largest region first. All 131 lines' tables build in well under a
second (the thesis needed about 20 hours of MATLAB).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from .common import NoiseTable

__all__ = ["NoiseLimitedRegions", "build_noise_limited_regions", "green_levels"]

_SHIFT = 4  # sub-pixel bits for cv2.fillConvexPoly


def green_levels(max_value: float, count: int = 254, lowest: float = 0.5) -> np.ndarray:
    """Reference green levels at which the regions are tabulated: geometrically spaced from ``lowest`` (the
    darkest decidable green, DN above black) to ``max_value``, 2.5 % apart at 8 bits, 3.6 % at 12 (254
    levels: the tables stay uint8).

    A reference's green is rounded *up* to a level, whose region is smaller. The steps are relative, not
    whole DN: rounding 2.03 DN up to 3 DN shrank a dark reference's region by a third (measured on the
    ``shadows`` scenes: 16 % of shadow pixels on references under 10 DN kept, against 29 % by the exact
    union of ellipses)."""
    if not max_value > lowest > 0 or int(count) < 2:
        raise ValueError(f"green levels need max_value > lowest > 0 and count >= 2, got {max_value!r}, "
                         f"{lowest!r}, {count!r}")
    return np.geomspace(float(lowest), float(max_value), int(count))


@dataclass
class NoiseLimitedRegions:
    """Look-up tables of the noise-limited regions of a set of lines at one confidence level.

    ``table[s, row, col]`` (uint8/uint16): 0 outside every tabulated region, else ``1 +`` the index in
    ``levels`` of the largest green level whose region contains the cell. Slot ``s = tier * lines + l``
    holds line ``l`` in tier ``tier`` (:meth:`slot`; tier 0 first, so slot ``l`` is line ``l`` for bright
    references). The cell of offset ``(dx, dy)`` from line ``l``'s ``n = 1`` point is
    ``col = rint((dx - low[s, 0]) * scale[s, 0])``, ``row = rint((dy - low[s, 1]) * scale[s, 1])``.
    ``tier_start[t]`` is the index in ``levels`` of the darkest level tier ``t`` serves (descending, the
    last is 0).
    """

    table: np.ndarray
    low: np.ndarray
    scale: np.ndarray
    levels: np.ndarray
    lit_ratio: np.ndarray  # (N, 2): each line's n = 1 point (x, y)
    ambient_ratio: np.ndarray  # (N, 2): each line's n = 0 point (x, y)
    confidence: float
    build_seconds: float = 0.0
    info: dict = field(default_factory=dict)
    tier_start: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))

    @property
    def grid(self) -> int:
        return int(self.table.shape[1])

    @property
    def lines(self) -> int:
        return int(len(self.lit_ratio))

    def level_index(self, green: np.ndarray) -> np.ndarray:
        """``1 +`` the index of the smallest tabulated level >= ``green`` (what a cell must hold)."""
        return (np.searchsorted(self.levels, green, side="left") + 1).astype(np.int32)

    def tier(self, green: np.ndarray) -> np.ndarray:
        """The tier whose tables serve a reference of green ``green``: the first whose darkest level is at
        or below the level ``green`` rounds up to."""
        index = np.searchsorted(self.levels, np.asarray(green), side="left")
        tier = np.sum(index[..., None] < self.tier_start, axis=-1)
        return np.minimum(tier, len(self.tier_start) - 1).astype(np.int32)  # darker than every tier: the last

    def slot(self, line: np.ndarray, green: np.ndarray) -> np.ndarray:
        """Index into ``table`` / ``low`` / ``scale`` of ``line``'s region for reference green ``green``."""
        return (self.tier(green) * self.lines + np.asarray(line)).astype(np.int32)

    def contains(self, line: np.ndarray, dx: np.ndarray, dy: np.ndarray, green: np.ndarray) -> np.ndarray:
        """Whether offsets ``(dx, dy)`` lie in the region of ``line`` for reference green ``green``."""
        slot = self.slot(line, green)
        g = self.grid
        col = np.rint((np.asarray(dx) - self.low[slot, 0]) * self.scale[slot, 0])
        row = np.rint((np.asarray(dy) - self.low[slot, 1]) * self.scale[slot, 1])
        ok = (col >= 0) & (col < g) & (row >= 0) & (row < g)
        flat = (slot.astype(np.int64) * g + np.where(ok, row, 0).astype(np.int64)) * g + np.where(ok, col, 0).astype(np.int64)
        return ok & (self.table.reshape(-1)[flat] >= self.level_index(green))

    def picture(self, line: int, gamma: float = 1.5) -> np.ndarray:
        """Figure 5.3 for one line: a grey-level image (uint8, y up) whose grey is the largest reference
        ``P_G`` whose region contains the cell (0 black = outside), gamma-encoded for visibility."""
        t = self.table[line].astype(np.float64)
        value = np.where(t > 0, self.levels[np.maximum(t.astype(int) - 1, 0)], 0.0) / self.levels[-1]
        return np.flipud(np.round(255.0 * value ** (1.0 / gamma))).astype(np.uint8)


def _ratio_sigma(ratio: np.ndarray, green: np.ndarray, variance_other: np.ndarray, variance_green: np.ndarray) -> np.ndarray:
    # (5.1)/(5.2): sigma_x = x sqrt((sigma_R / P_R)^2 + (sigma_G / P_G)^2), P_R = x P_G
    other = ratio * green
    return ratio * np.sqrt(variance_other / np.maximum(other, 1e-6) ** 2 + variance_green / green ** 2)


def build_noise_limited_regions(
    lines,
    noise: NoiseTable,
    confidence: float = 2.0,
    *,
    grid: int = 192,
    samples: int = 17,
    directions: int = 48,
    levels: np.ndarray | None = None,
    extent_fraction: float = 0.04,
    max_tiers: int = 4,
    tier_ratio: float = 8.0,
) -> NoiseLimitedRegions:
    """Build the look-up tables of :class:`NoiseLimitedRegions` for every line of ``lines``.

    Parameters
    ----------
    lines : ShadowLines
        Calibration lines (``ambient`` = P(0), ``lit`` = P(1), (N, 3) DN).
    noise : NoiseTable
        Temporal noise variance per channel and DN.
    confidence : float
        ``k``: the regions are unions of ``k``-sigma ellipses (5.1-5.2); 2 gives 95.45 %.
    grid : int
        Cells per axis of each line's table.
    samples, directions : int
        Points along the line (in n) and directions of the support function.
    levels : array, optional
        Reference green levels (DN); default :func:`green_levels`.
    extent_fraction : float
        Tier 0's tables cover the region of the green level at this fraction of ``max_value``.
    max_tiers, tier_ratio : int, float
        Darker references get tiers of their own, their levels about ``tier_ratio`` apart in green, down to
        ``levels[0]``; at most ``max_tiers`` tiers (then spaced geometrically). ``max_tiers=1`` clips every
        darker reference's region to tier 0's grid (beyond it a pixel counts as change).
    """
    t0 = time.perf_counter()
    k = float(confidence)
    if not k > 0:
        raise ValueError(f"confidence must be > 0, got {confidence!r}")
    ambient = np.asarray(lines.ambient, dtype=np.float64)
    lit = np.asarray(lines.lit, dtype=np.float64)
    levels = green_levels(noise.max_value) if levels is None else np.asarray(levels, dtype=np.float64)
    n_levels = len(levels)
    dtype = np.uint8 if n_levels < 255 else np.uint16
    count = len(lit)
    if int(max_tiers) < 1 or not tier_ratio > 1:
        raise ValueError(f"max_tiers must be >= 1 and tier_ratio > 1, got {max_tiers!r}, {tier_ratio!r}")
    extent_level = int(np.clip(np.searchsorted(levels, extent_fraction * noise.max_value), 0, n_levels - 1))
    tier_start = _tier_starts(levels, extent_level, int(max_tiers), float(tier_ratio))
    tiers = len(tier_start)
    table = np.zeros((tiers * count, grid, grid), dtype=dtype)
    low = np.zeros((tiers * count, 2))
    scale = np.zeros((tiers * count, 2))
    n = np.linspace(0.0, 1.0, samples)
    theta = np.linspace(0.0, 2.0 * np.pi, directions, endpoint=False)
    ux, uy = np.cos(theta), np.sin(theta)
    green = levels[:, None]  # (L, 1)
    var_green = noise.lookup_channel(1, green).astype(np.float64)
    lit_ratio = lit[:, [0, 2]] / lit[:, [1]]
    ambient_ratio = ambient[:, [0, 2]] / ambient[:, [1]]
    for index in range(count):
        rgb = ambient[index][None, :] + n[:, None] * (lit[index] - ambient[index])[None, :]  # (S, 3)
        x = rgb[:, 0] / rgb[:, 1]
        y = rgb[:, 2] / rgb[:, 1]
        cx = x - x[-1]
        cy = y - y[-1]
        a = k * _ratio_sigma(x[None, :], green, noise.lookup_channel(0, x[None, :] * green), var_green)  # (L, S)
        b = k * _ratio_sigma(y[None, :], green, noise.lookup_channel(2, y[None, :] * green), var_green)
        # support function of the union of ellipses, per level and direction: (L, S, D)
        a2 = (a * a)[:, :, None]
        b2 = (b * b)[:, :, None]
        radius = np.sqrt(a2 * ux ** 2 + b2 * uy ** 2)
        support = cx[None, :, None] * ux + cy[None, :, None] * uy + radius
        best = np.argmax(support, axis=1)  # (L, D)
        li = np.arange(n_levels)[:, None]
        di = np.arange(directions)[None, :]
        r = radius[li, best, di]
        px = cx[best] + a2[li, best, 0] * ux / r
        py = cy[best] + b2[li, best, 0] * uy / r
        end = n_levels
        for tier, start in enumerate(tier_start):  # tier t: levels start .. end - 1, grid over level start
            slot = tier * count + index
            lo = np.array([np.min(cx - a[start]), np.min(cy - b[start])])
            hi = np.array([np.max(cx + a[start]), np.max(cy + b[start])])
            sc = (grid - 1) / np.maximum(hi - lo, 1e-6)
            low[slot], scale[slot] = lo, sc
            # far-away vertices are clamped well outside the grid
            bound = 64 * grid
            points = np.empty((end - start, directions, 2), dtype=np.int32)
            points[:, :, 0] = np.rint(np.clip((px[start:end] - lo[0]) * sc[0], -bound, bound) * (1 << _SHIFT))
            points[:, :, 1] = np.rint(np.clip((py[start:end] - lo[1]) * sc[1], -bound, bound) * (1 << _SHIFT))
            lut = table[slot]
            for level in range(start, end):  # largest region (darkest level) first; brighter levels overwrite
                cv2.fillConvexPoly(lut, points[level - start], level + 1, cv2.LINE_8, _SHIFT)
            end = start
    return NoiseLimitedRegions(
        table=table,
        low=low,
        scale=scale,
        levels=levels,
        lit_ratio=lit_ratio,
        ambient_ratio=ambient_ratio,
        confidence=k,
        build_seconds=time.perf_counter() - t0,
        info={"grid": grid, "samples": samples, "directions": directions, "lines": count, "levels": n_levels,
              "tiers": tiers, "tier_green": levels[tier_start].tolist()},
        tier_start=tier_start,
    )


def _tier_starts(levels: np.ndarray, extent_level: int, max_tiers: int, ratio: float) -> np.ndarray:
    """Indices in ``levels`` of each tier's darkest level: ``extent_level``, then darker levels about
    ``ratio`` apart in green down to ``levels[0]`` (index 0), at most ``max_tiers`` of them."""
    top, bottom = float(levels[extent_level]), float(levels[0])
    if extent_level == 0 or max_tiers == 1:
        return np.array([extent_level], dtype=np.int64)
    tiers = min(max_tiers, 1 + int(np.ceil(np.log(top / bottom) / np.log(ratio) - 1e-9)))
    tiers = max(tiers, 2)
    step = (top / bottom) ** (1.0 / (tiers - 1))
    starts = [extent_level]
    for t in range(1, tiers - 1):
        starts.append(int(np.searchsorted(levels, top / step ** t)))
    starts.append(0)
    starts = np.array(sorted(set(starts), reverse=True), dtype=np.int64)
    return starts
