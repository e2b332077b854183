"""Shadow classifiers: for a changed pixel, is the change a cast shadow (same surface, less direct light)?

Registered in :data:`SHADOW_CLASSIFIERS`:

``"fixed_threshold"``  thesis 4.3.1.3-4.3.1.4, (4.18)-(4.20): log band-ratio space, the nearest of a set of
                       calibration lines, a fixed distance ``t = 0.05``, with the thesis's filters.
``"noise_limited"``    thesis 5.3-5.4, 5.6: band-ratio space, the union of ``k``-sigma noise ellipses along the
                       nearest calibration line, from look-up tables (figure 5.3).
``"shadow_likelihood"``ours: a maximum-likelihood fit of the shadow share ``n`` in RGB with every noise term
                       the thesis left out, and the demosaic's mixing at sharp shadow edges (see
                       :class:`ShadowLikelihood`).

Each classifier is built once for a noise model and an illuminant profile, prepares per-reference state
once (:meth:`prepare`), and classifies only the pixels the change test flagged (:meth:`classify`, given their
flat indices), so the cost per frame follows the changed area.
"""
from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from .common import NoiseTable, aligned_empty, select_lines
from .postfilter import fixed_threshold_filter
from .regions import NoiseLimitedRegions, build_noise_limited_regions

__all__ = [
    "ShadowClassifier",
    "FixedThreshold",
    "NoiseLimited",
    "ShadowLikelihood",
    "SHADOW_CLASSIFIERS",
    "shadow_fit",
    "shadow_bound",
    "shadow_variance_coefficients",
]

_EPS = np.float32(0.5)  # DN floor under band ratios and logs (a pixel at 0 DN carries no colour)
_CHUNK = 8192  # changed pixels classified per block (the block's arrays stay in cache)
_SUM_CHANNELS = np.ones((1, 3), dtype=np.float32)


def gather_rows(image: np.ndarray, index: np.ndarray, black: np.ndarray | None = None) -> np.ndarray:
    """Pixels ``index`` of an (H, W, 3) image of any dtype as float32 (M, 3), black level subtracted."""
    rows = np.take(image.reshape(-1, 3), index, axis=0).astype(np.float32, copy=False)
    if black is not None and np.any(black):
        rows = rows - black.astype(np.float32)
    return rows


def gather_planar(pack: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Rows ``index`` of a pixel-major (P, Q) float32 pack, as a planar (Q, M) array (one contiguous row per
    quantity): one cache line per pixel to fetch, then contiguous arithmetic."""
    return cv2.transpose(np.take(pack, index, axis=0))


def _nearest(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Index of the nearest of ``points`` (N, 2) for each of ``queries`` (M, 2), Euclidean."""
    from scipy.spatial import cKDTree

    if len(points) == 1:
        return np.zeros(len(queries), dtype=np.int32)
    _, index = cKDTree(points).query(queries, k=1)
    return index.astype(np.int32)


class ShadowClassifier:
    """Base class. ``prepare(reference, valid)`` returns per-reference state; ``classify(state, comparison,
    index, confidence)`` returns, for the flat pixel indices ``index`` (changed, decidable pixels), a bool
    array: True where the change is a shadow. ``reference`` is black-level subtracted (float32);
    ``comparison`` is the raw input image (any dtype): classifiers subtract ``noise.offset`` (the black
    level) from the pixels they gather. ``refine_change(mask)`` is a method's own post-processing of the
    scene-change mask (identity unless the method prescribes one)."""

    name = "base"

    def __init__(self, noise: NoiseTable, illuminant: Any, lines: Any = "interpolated", reference_frames: int = 1):
        self.noise = noise
        self.illuminant = illuminant
        self.reference_frames = int(reference_frames)

    def prepare(self, reference: np.ndarray, valid: np.ndarray) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def classify(self, state: Any, comparison: np.ndarray, index: np.ndarray, confidence: float) -> np.ndarray:
        raise NotImplementedError  # pragma: no cover - abstract

    def refine_change(self, change_mask: np.ndarray) -> np.ndarray:
        return change_mask


# --------------------------------------------------------------------------------------------------- 4.18-4.20
class FixedThreshold(ShadowClassifier):
    """The thesis's fixed-threshold shadow classifier (4.3.1.3-4.3.1.4, equations 4.18-4.20).

    Both images are smoothed with a 9x9 Gaussian of sigma 2. A reference pixel's log band-ratio (LBR) point
    ``L_ref(1) = (log R/G, log B/G)`` (4.17) picks the calibration line whose ``n = 1`` point is nearest in LBR
    space; the line is shifted by ``d = L_ref(1) - L_cal(1)`` (4.18-4.19). A changed comparison pixel is shadow
    when its LBR point lies within ``t`` (0.05) of the shifted line (the line convolved with a disc, 4.20) and
    it is darker than the reference (``R + G + B`` smaller). Afterwards isolated change areas under 0.25 % of
    the image are removed and the change mask is opened with a 3x3 element (4.3.1.4).
    """

    name = "fixed_threshold"

    def __init__(self, noise, illuminant, lines="interpolated", reference_frames=1, *, threshold: float = 0.05,
                 samples: int = 17, min_area_fraction: float = 0.0025):
        super().__init__(noise, illuminant, lines, reference_frames)
        chosen = select_lines(illuminant, lines)
        if not threshold > 0:
            raise ValueError(f"fixed_threshold distance t must be > 0, got {threshold!r}")
        self.threshold = float(threshold)
        self.min_area_fraction = float(min_area_fraction)
        ambient = np.asarray(chosen.ambient, dtype=np.float64)
        lit = np.asarray(chosen.lit, dtype=np.float64)
        n = np.linspace(1.0, 0.0, samples)
        rgb = ambient[:, None, :] + n[None, :, None] * (lit - ambient)[:, None, :]  # (N, S, 3)
        lbr = np.stack([np.log(rgb[..., 0] / rgb[..., 1]), np.log(rgb[..., 2] / rgb[..., 1])], axis=-1)
        self.lit_lbr = lbr[:, 0, :]  # L_cal(1)
        self.offsets = (lbr - lbr[:, :1, :]).astype(np.float32)  # L_cal(n) - L_cal(1), (N, S, 2)

    @staticmethod
    def _blur(image: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(image, (9, 9), 2.0, borderType=cv2.BORDER_REFLECT)

    @staticmethod
    def _lbr(rgb: np.ndarray) -> np.ndarray:
        rgb = np.maximum(rgb, _EPS)
        return np.stack([np.log(rgb[..., 0] / rgb[..., 1]), np.log(rgb[..., 2] / rgb[..., 1])], axis=-1)

    def prepare(self, reference, valid):
        blurred = self._blur(reference).reshape(-1, 3)
        lbr = self._lbr(blurred).astype(np.float32)
        line = _nearest(self.lit_lbr, lbr)
        return {"lbr": lbr, "line": line, "intensity": blurred.sum(axis=1)}

    def classify(self, state, comparison, index, confidence):
        if index.size == 0:
            return np.zeros(0, dtype=bool)
        blurred = gather_rows(self._blur(comparison.astype(np.float32, copy=False)), index, self.noise.offset)
        q = self._lbr(blurred) - state["lbr"][index]  # comparison relative to the shifted n = 1 point
        curve = self.offsets[state["line"][index]]  # (M, S, 2)
        p0, p1 = curve[:, :-1, :], curve[:, 1:, :]
        seg = p1 - p0
        length2 = np.maximum(np.sum(seg * seg, axis=-1), 1e-12)
        s = np.clip(np.sum((q[:, None, :] - p0) * seg, axis=-1) / length2, 0.0, 1.0)
        nearest = p0 + s[..., None] * seg
        distance2 = np.min(np.sum((q[:, None, :] - nearest) ** 2, axis=-1), axis=1)
        darker = blurred.sum(axis=1) < state["intensity"][index]
        return (distance2 <= self.threshold ** 2) & darker

    def refine_change(self, change_mask):
        return fixed_threshold_filter(change_mask, self.min_area_fraction)


# ----------------------------------------------------------------------------------------------------- 5.1-5.6
def noise_limited_lines(illuminant: Any, lines: Any = "interpolated") -> Any:
    """The calibration lines of the noise-limited method (5.5-5.6).

    ``"chart"``: the profile's chart lines (19). ``"interpolated"``: the chart lines plus the profile's
    number of Delaunay rounds (``illuminant.interpolation["levels"]``, default 2: 19 -> 131 lines) made in
    x/y band-ratio space, as the thesis did (5.6); the profile's own ``interpolated`` set when it says it
    was made in x/y, or when the profile has no chart lines. A ShadowLines-like object is used as it is.
    """
    if isinstance(lines, str) and lines == "interpolated":
        interpolation = getattr(illuminant, "interpolation", None) or {}
        chart = getattr(illuminant, "lines", None)
        if chart is not None and interpolation.get("space", "lbr") != "xy":
            from noise_shadow_ros.core.illuminant.interpolate import interpolate_lines
            from noise_shadow_ros.core.illuminant.lines import CalibrationLines

            chart = select_lines(illuminant, "chart")
            lit = np.asarray(chart.lit, dtype=np.float64)
            if len(lit) >= 3:  # fewer cannot be triangulated: the profile's set is then the chart's
                names = list(getattr(chart, "names", None) or [f"line{i}" for i in range(len(lit))])
                chart = CalibrationLines(names, np.asarray(chart.ambient, dtype=np.float64), lit)
                levels = int(interpolation.get("levels", 2))
                return select_lines(None, interpolate_lines(chart, levels=levels, space="xy"))
    return select_lines(illuminant, lines)


class NoiseLimited(ShadowClassifier):
    """The thesis's noise-limited shadow classifier (5.3-5.4 with the lines of 5.6).

    In band-ratio space ``x = R/G, y = B/G`` (5.3) a reference pixel picks the calibration line whose ``n = 1``
    point is nearest (Euclidean), shifted so that its ``n = 1`` point lies on the reference pixel. A changed
    comparison pixel is shadow when its ``(x, y)`` lies in the union of the ``k``-sigma ellipses (5.1-5.2) along
    that line, taken at the reference pixel's ``P_G``, and it is darker than the reference. The regions of
    all lines are look-up tables (:mod:`.regions`, figure 5.3), built once per confidence level and cached.
    ``lines="chart"`` gives the 19-line variant (5.5), ``"interpolated"`` the 131-line one (5.6).

    The 131 lines are the thesis's: two rounds of Delaunay interpolation of the chart lines' ``n = 1``
    points *in x/y space* (5.6 triangulates the points of figure 5.1 and averages angles and lengths there),
    made here from the profile's chart lines (:func:`noise_limited_lines`). A profile's own
    ``interpolated`` set is used as it is only when it was made in x/y space; its default, LBR space, suits
    the fixed-threshold method's LBR distance (4.18), and missed off-chart surfaces' lines by up to 4x more
    in x/y (measured on the ``shadows`` scenes: 1.01 sigma against 0.27 sigma at the umbra end).
    """

    name = "noise_limited"

    def __init__(self, noise, illuminant, lines="interpolated", reference_frames=1, *, backend: str = "numpy",
                 **region_options):
        super().__init__(noise, illuminant, lines, reference_frames)
        self.backend = backend  # "numpy" (this class's code, the reference) or "numba" (kernels.noise_limited_classify)
        self.lines = noise_limited_lines(illuminant, lines)
        self.region_options = region_options
        self._regions: dict[float, NoiseLimitedRegions] = {}

    def regions(self, confidence: float) -> NoiseLimitedRegions:
        """The look-up tables at ``confidence`` (built on first use, then cached)."""
        key = round(float(confidence), 9)
        if key not in self._regions:
            self._regions[key] = build_noise_limited_regions(self.lines, self.noise, key, **self.region_options)
        return self._regions[key]

    def prepare(self, reference, valid):
        rgb = reference.reshape(-1, 3)
        green = np.maximum(rgb[:, 1], _EPS)
        xy = np.stack([rgb[:, 0] / green, rgb[:, 2] / green], axis=1).astype(np.float32)
        any_regions = next(iter(self._regions.values()), None)
        lit_ratio = any_regions.lit_ratio if any_regions is not None else (
            np.asarray(self.lines.lit)[:, [0, 2]] / np.asarray(self.lines.lit)[:, [1]]
        )
        line = _nearest(lit_ratio, xy)
        return {"xy": xy, "line": line, "green": rgb[:, 1].copy(), "intensity": rgb.sum(axis=1), "packed": {}}

    def _padded(self, regions: NoiseLimitedRegions) -> np.ndarray:
        # the tables with a one-cell border of zeros: out-of-grid offsets clip onto it (outside every region)
        if getattr(regions, "_padded", None) is None:
            regions._padded = np.pad(regions.table, ((0, 0), (1, 1), (1, 1))).reshape(-1)
        return regions._padded

    def _packed(self, state, regions: NoiseLimitedRegions) -> np.ndarray:
        key = regions.confidence
        if key not in state["packed"]:
            slot = regions.slot(state["line"], state["green"])  # the line's table in the reference's tier
            sx = regions.scale[slot, 0]
            sy = regions.scale[slot, 1]
            pack = np.zeros((len(slot), 8), dtype=np.float64)  # pixel-major, 32 bytes a pixel
            pack[:, 0] = sx
            pack[:, 1] = (state["xy"][:, 0] + regions.low[slot, 0]) * sx - 1.5  # floor(u + .5) + 1 (border)
            pack[:, 2] = sy
            pack[:, 3] = (state["xy"][:, 1] + regions.low[slot, 1]) * sy - 1.5
            pack[:, 4] = slot  # table slot (an exact float32 integer; times the table size when used)
            pack[:, 5] = regions.level_index(state["green"])
            pack[:, 6] = state["intensity"]
            packed = aligned_empty(pack.shape, np.float32)  # 32-byte rows that never straddle a cache line
            packed[...] = pack
            state["packed"] = {key: packed}  # one confidence at a time
        return state["packed"][key]

    def classify(self, state, comparison, index, confidence):
        out = np.zeros(index.size, dtype=bool)
        if index.size == 0:
            return out
        regions = self.regions(confidence)
        table = self._padded(regions)
        packed = self._packed(state, regions)
        if self.backend == "numba":
            from .kernels import noise_limited_classify

            offset = np.broadcast_to(np.asarray(self.noise.offset, dtype=np.float32), (3,)).copy()
            noise_limited_classify(comparison.reshape(-1, 3), np.ascontiguousarray(index, dtype=np.int64), packed,
                                   offset, table.reshape(-1, 1), int(regions.grid + 1), out)
            return out
        if self.backend != "numpy":
            raise ValueError(f"backend must be 'numba' or 'numpy', got {self.backend!r}")
        for start in range(0, index.size, _CHUNK):  # chunks keep the working arrays in cache
            part = index[start:start + _CHUNK]
            out[start:start + part.size] = self._classify_part(regions, table, packed, comparison, part)
        return out

    def _classify_part(self, regions, table, packed, comparison, index):
        p = gather_planar(packed, index)
        c = cv2.transpose(gather_rows(comparison, index, self.noise.offset))
        red, green, blue = c[0], c[1], c[2]
        inv = 1.0 / np.maximum(green, np.float32(0.25))  # green 0: ratios far outside any region
        g = regions.grid + 1
        col = np.clip(red * inv * p[0] - p[1], 0, g).astype(np.int32)
        row = np.clip(blue * inv * p[2] - p[3], 0, g).astype(np.int32)
        flat = p[4].astype(np.int32) * np.int32((g + 1) * (g + 1)) + row * (g + 1) + col
        inside = np.take(table, flat) >= p[5]
        darker = (red + green + blue) < p[6]
        return inside & darker


# ------------------------------------------------------------------------------------------------------- ours
def shadow_bound(confidence: float) -> float:
    """Acceptance bound of the shadow-likelihood statistic at ``confidence`` (in sigma).

    ``D^2 = min over n in [0, 1]`` of the Mahalanobis distance is chi-square with 2 degrees of freedom when
    the true share ``n`` lies inside (0, 1) (three channels, one fitted parameter), and, when the truth sits
    on the boundary ``n = 0`` (an umbra: no direct light at all, the commonest shadow), the 50:50 mixture of
    chi-square with 2 and 3 degrees of freedom (the chi-bar-square law of a likelihood ratio at a boundary,
    Self & Liang 1987). The bound keeps the mixture's tail at ``1 - p``, ``p = erf(k / sqrt 2)``; inside
    (0, 1) the test is then slightly conservative towards shadow. 7.25 at 2 sigma.

    >>> round(shadow_bound(2.0), 2)
    7.25
    """
    import math

    from scipy.optimize import brentq
    from scipy.stats import chi2

    from .common import confidence_probability

    confidence_probability(confidence)
    alpha = math.erfc(float(confidence) / math.sqrt(2.0))
    low, high = chi2.isf(alpha, 2), chi2.isf(alpha, 3)
    return float(brentq(lambda q: 0.5 * chi2.sf(q, 2) + 0.5 * chi2.sf(q, 3) - alpha, low, high, xtol=1e-10))


def shadow_variance_coefficients(reference: np.ndarray, ratio: np.ndarray, error: np.ndarray, noise: NoiseTable,
                                 reference_frames: int = 1, offset_sigma: Any = 0.0) -> np.ndarray:
    """The coefficients ``(v0, v1, v2)`` of ``V(n) = v0 + v1 n + v2 n^2``, per pixel and channel: the
    variance of ``C - mu(n)`` for a shadow of share ``n`` (see :func:`shadow_fit`); shape (3, ..., 3), the
    first axis the power of ``n``.

    * comparison noise at the predicted intensity ``sigma^2(mu(n))``, ``mu(n) = ref (r + n (1 - r))``, as the
      quadratic through its values at n = 0, 1/2, 1 (exact for the affine read + shot noise law);
    * the reference's noise carried through the prediction, ``m(n)^2 sigma^2(ref) / N``,
      ``m(n) = r + n (1 - r)``;
    * the line model's error, ``((1 - n) r e ref)^2``, ``e`` the relative 1-sigma error of ``r``;
    * the offset fixed pattern ``o`` (DSNU, column offsets; sigma ``offset_sigma``), which a shadow does not
      scale: ``((1 - n) (1 - r) sigma_o)^2``.
    """
    ref = np.asarray(reference, dtype=np.float32)
    r = np.asarray(ratio, dtype=np.float32)
    s = np.float32(1.0) - r
    f0 = noise.lookup(ref * r)
    fh = noise.lookup(ref * (r + np.float32(0.5) * s))
    f1 = noise.lookup(ref)
    # quadratic through (0, f0), (1/2, fh), (1, f1)
    q1 = -3.0 * f0 + 4.0 * fh - f1
    q2 = 2.0 * f0 - 4.0 * fh + 2.0 * f1
    vr = f1 / np.float32(reference_frames)
    vm = (ref * r * np.asarray(error, dtype=np.float32)) ** 2
    vm = vm + (s * np.broadcast_to(np.asarray(offset_sigma, dtype=np.float32), (3,))) ** 2  # same (1 - n)^2 law
    out = np.empty((3,) + ref.shape, dtype=np.float32)
    out[0] = f0 + r * r * vr + vm
    out[1] = q1 + 2.0 * r * s * vr - 2.0 * vm
    out[2] = q2 + s * s * vr + vm
    return out


def _channel_sum(a: np.ndarray) -> np.ndarray:
    return a[0] + a[1] + a[2]


def shadow_fit(comparison, ambient_prediction, slope, v0, v1, v2, iterations: int = 1):
    """Best shadow share ``n`` in [0, 1] and its Mahalanobis distance, per pixel (columns of (3, M) arrays,
    one row per channel: the layout keeps every operation on contiguous memory).

    The prediction for share ``n`` is ``mu(n) = A + n B`` with ``A = r ref`` (n = 0, ambient only) and
    ``B = (1 - r) ref``; its variance per channel is ``V(n) = v0 + v1 n + v2 n^2``
    (:func:`shadow_variance_coefficients`): the comparison's noise at the *predicted, shadowed* intensity,
    the reference's noise carried through the prediction and the shadow line's own error. ``n`` starts at
    the intensity ratio ``(sum C - sum A) / sum B`` and is refined by iteratively re-weighted least squares
    (the weighted least-squares ``n`` for ``V`` fixed at the current ``n``, clipped to [0, 1]); ``V`` changes
    slowly with ``n``, so one step lands within 2 % of the exact minimum of ``D^2`` (against a search over
    2001 values of ``n``: no decision changed in 2000 random cases; more steps change nothing measurable).

    Returns ``(n, d2)``, ``d2 = sum_c (C_c - mu_c(n))^2 / V_c(n)``.
    """
    c = comparison
    a = ambient_prediction
    b = slope
    ca = c - a
    n = _channel_sum(ca) / np.maximum(_channel_sum(b), np.float32(1e-6))
    np.clip(n, 0.0, 1.0, out=n)
    for _ in range(max(0, iterations)):
        w = 1.0 / (v0 + n * (v1 + n * v2))
        wb = w * b
        n = _channel_sum(wb * ca) / np.maximum(_channel_sum(wb * b), np.float32(1e-20))
        np.clip(n, 0.0, 1.0, out=n)
    residual = ca - n * b
    variance = v0 + n * (v1 + n * v2)
    d2 = _channel_sum(residual * residual / variance)
    return n, d2


def mixing_fit(comparison, ambient_prediction, slope, v0, v1, v2, low, high):
    """Mahalanobis distance of a shadow whose share ``n_c`` may differ per channel within ``[low, high]``
    (per pixel): ``D^2 = sum_c min over n_c of (C_c - A_c - n_c B_c)^2 / V_c(n_c)`` (arrays as in
    :func:`shadow_fit`, ``low``/``high`` (M,)).

    A bilinear demosaic makes each channel of a pixel a convex combination of raw samples of its 3x3
    neighbourhood (3.21-3.25), so where the shadow share varies within that neighbourhood (an umbra's edge,
    a narrow penumbra) each channel sees its own local mean of ``n``, and all of them lie within the
    range of ``n`` over the neighbourhood: the pixel's colour leaves the shadow line although the surface
    is the same. Each channel's best ``n_c`` is its own ratio clipped to the range.
    """
    b = np.maximum(slope, np.float32(1e-6))
    ca = comparison - ambient_prediction
    n = np.clip(ca / b, low, high)
    residual = ca - n * slope
    return _channel_sum(residual * residual / (v0 + n * (v1 + n * v2)))


class ShadowLikelihood(ShadowClassifier):
    """Our shadow classifier: a likelihood test of "same surface, less direct light" in RGB.

    It removes the thesis's approximations (SPEC section 4):

    * the shadow line of each reference colour comes from the continuous line model
      (``illuminant.model.shadow_ratio(ref)``, ``r = P(0) / P(1)`` per channel), not from the nearest of
      19 or 131 lines shifted onto it;
    * the noise is evaluated at the *shadowed* intensity along the line, not at the reference's ``P_G``;
    * both images' noise is combined (the reference's, divided by ``reference_frames``, is carried through
      the prediction);
    * the shadow line's own uncertainty (``illuminant.model.shadow_ratio_error(ref)``, 1-sigma relative) is
      part of the covariance, so bright pixels -- whose noise is smaller than the line's error, the cause of
      the thesis's figure 5.8 failures -- are judged against the line's real accuracy;
    * the test uses all three channels, intensity included, in one statistic;
    * the camera's offset fixed pattern (DSNU, column offsets), which a shadow does not scale, is part of
      the prediction's variance (``offset_sigma``; the Detector takes it from the noise profile);
    * the demosaic (``demosaic_mixing``, default on): a Bayer camera interpolates each channel of a pixel
      from raw samples around it, so at a shadow's sharp edge the channels see different shares ``n`` and
      the colour leaves the shadow line by far more than the noise (on the 12-bit CMOS preset, whose noise
      is small, a third of such pixels were rejected: the "CMOS shadow loss"). Rejected, darker pixels get
      a second test (:func:`mixing_fit`) with one share per channel within the range that the
      neighbourhood's shares surely span (:meth:`_mixing_retest`); where that range is a point (flat
      shadows, objects) it is the first test.

    Statistics. Under H0 (shadow) the comparison pixel is ``C = mu(n) + eps`` with ``mu(n) = ref (r + n (1 -
    r))`` for an unknown share ``n in [0, 1]`` of direct light (4.12-4.13) and ``eps ~ Normal(0, diag V(n))``
    (:func:`shadow_fit`). The profile statistic ``D^2 = min_n sum_c (C_c - mu_c(n))^2 / V_c(n)`` is
    chi-square with 2 degrees of freedom for ``n`` inside (0, 1) and chi-bar-square (2 and 3) at the umbra
    ``n = 0`` (:func:`shadow_bound`). A changed pixel is shadow when ``D^2`` is within the bound of the
    method's confidence ``k`` (7.25 at 2 sigma) and it is darker than the reference (``sum C < sum ref``).
    A true shadow is thus rejected with probability at most ``1 - erf(k / sqrt 2)`` (4.55 % at 2 sigma),
    whatever its colour or brightness; the only parameter is ``k``.
    """

    name = "shadow_likelihood"

    def __init__(self, noise, illuminant, lines="interpolated", reference_frames=1, *, iterations: int = 1,
                 offset_sigma: Any = None, demosaic_mixing: bool = True, backend: str = "numpy"):
        super().__init__(noise, illuminant, lines, reference_frames)
        self.demosaic_mixing = bool(demosaic_mixing)
        self.backend = backend
        self.offset_sigma = np.zeros(3) if offset_sigma is None else np.broadcast_to(
            np.asarray(offset_sigma, dtype=np.float64), (3,)).copy()
        model = getattr(illuminant, "model", None)
        if model is None and hasattr(illuminant, "shadow_ratio"):
            model = illuminant
        if model is None or not hasattr(model, "shadow_ratio"):
            raise ValueError("shadow_likelihood needs illuminant.model with shadow_ratio(lit_rgb) (ShadowLineModel)")
        self.model = model
        self.iterations = int(iterations)
        self._bounds: dict[float, float] = {}
        self._fields: tuple | None = None  # the mixing test's per-frame-size scratch fields

    def bound(self, confidence: float) -> float:
        key = round(float(confidence), 9)
        if key not in self._bounds:
            self._bounds[key] = shadow_bound(key)
        return self._bounds[key]

    def prepare(self, reference, valid):
        rgb = reference.reshape(-1, 3)
        flat_valid = valid.reshape(-1)
        ratio = np.ones_like(rgb)
        error = np.zeros_like(rgb)
        if flat_valid.any():
            lit = rgb[flat_valid].astype(np.float64)
            ratio_valid = np.asarray(self.model.shadow_ratio(lit), dtype=np.float64)
            if ratio_valid.shape != lit.shape:
                raise ValueError(f"illuminant model shadow_ratio returned shape {ratio_valid.shape}, expected {lit.shape}")
            err = np.zeros_like(lit)
            if hasattr(self.model, "shadow_ratio_error"):
                err = np.array(np.broadcast_to(self.model.shadow_ratio_error(lit), lit.shape), dtype=np.float64)
            # where the model has no answer (e.g. a colour it cannot extrapolate to) there is no shadow line:
            # ratio 1 predicts "no darkening", so any change there is scene change
            undefined = ~(np.all(np.isfinite(ratio_valid), axis=1) & np.all(np.isfinite(err), axis=1))
            ratio_valid[undefined] = 1.0
            err[undefined] = 0.0
            ratio[flat_valid] = np.clip(ratio_valid, 1e-3, 1.0)
            error[flat_valid] = np.maximum(err, 0.0)
        # pixel-major (H*W, 16), one 64-byte cache line a pixel (aligned: a gather touches one line): A (3),
        # B (3), v0, v1, v2 (3 each), sum of ref
        pack = aligned_empty((len(rgb), 16), np.float32)
        pack[:, 0:3] = rgb * ratio  # A = mu(0)
        pack[:, 3:6] = rgb * (1.0 - ratio)  # B = d mu / d n
        v = shadow_variance_coefficients(rgb, ratio, error, self.noise, self.reference_frames, self.offset_sigma)
        pack[:, 6:9], pack[:, 9:12], pack[:, 12:15] = v[0], v[1], v[2]
        pack[:, 15] = rgb.sum(axis=1)
        # the reference's R + G + B, the comparison's black level added: "darker" without the pack's rows
        intensity = pack[:, 15] + np.float32(np.sum(self.noise.offset))
        return {"pack": pack, "ratio": ratio, "error": error, "intensity": intensity}

    def statistic(self, state, comparison, index):
        """``(n, d2)`` of :func:`shadow_fit` for the flat pixel indices ``index``."""
        p = gather_planar(state["pack"], index)
        c = cv2.transpose(gather_rows(comparison, index, self.noise.offset))
        n, d2 = shadow_fit(c, p[0:3], p[3:6], p[6:9], p[9:12], p[12:15], self.iterations)
        return n, d2, _channel_sum(c) < p[15]

    def classify(self, state, comparison, index, confidence):
        """Shadow where ``D^2`` is within the bound and the pixel is darker than the reference; the fit is
        made for the darker pixels only (the others are scene change whatever their ``D^2``); then the
        mixing test (:meth:`_mixing_retest`) for the darker, rejected ones."""
        out = np.zeros(index.size, dtype=bool)
        if index.size == 0:
            return out
        bound = np.float32(self.bound(confidence))
        mixing = self.demosaic_mixing
        intensity = state.get("intensity")
        if intensity is None:  # a state prepared before "intensity" existed
            intensity = state["intensity"] = state["pack"][:, 15] + np.float32(np.sum(self.noise.offset))
        if self.backend == "numba":
            return self._classify_numba(state, comparison, index, bound, confidence)
        if self.backend != "numpy":
            raise ValueError(f"backend must be 'numba' or 'numpy', got {self.backend!r}")
        share = np.zeros(index.size, dtype=np.float32) if mixing else None
        darker_all = np.zeros(index.size, dtype=bool) if mixing else None
        flat = comparison.reshape(-1, 3)
        for start in range(0, index.size, _CHUNK):  # chunks keep the working arrays in cache
            part = index[start:start + _CHUNK]
            raw = np.take(flat, part, axis=0).astype(np.float32, copy=False)
            # R + G + B of the raw comparison (black level included on both sides) below the reference's
            total = cv2.transform(raw.reshape(-1, 1, 3), _SUM_CHANNELS).reshape(-1)
            darker = np.flatnonzero(total < np.take(intensity, part))
            if darker.size == 0:
                continue
            chosen = part[darker]
            p = gather_planar(state["pack"], chosen)
            rows = np.take(raw, darker, axis=0)
            if np.any(self.noise.offset):
                rows = rows - self.noise.offset.astype(np.float32)
            c = cv2.transpose(rows)
            n, d2 = shadow_fit(c, p[0:3], p[3:6], p[6:9], p[9:12], p[12:15], self.iterations)
            where = start + darker
            out[where] = d2 <= bound
            if mixing:
                share[where] = n
                darker_all[where] = True
        if mixing:
            retry = np.flatnonzero(~out & darker_all)
            if retry.size:
                out[retry] = self._mixing_retest(state, comparison, index, share, out, retry, bound, confidence)
        return out

    def _classify_numba(self, state, comparison, index, bound, confidence):
        """:meth:`classify` in one compiled pass (:func:`.kernels.shadow_likelihood_classify`): the same
        decisions, float32 operations in the reference code's order."""
        from .kernels import shadow_likelihood_classify

        if comparison.dtype not in (np.uint8, np.uint16, np.float32):
            comparison = comparison.astype(np.float32)  # what the reference code's gather does
        h, w = comparison.shape[:2]
        out = np.empty(index.size, dtype=bool)
        shadow_likelihood_classify(np.ascontiguousarray(comparison).reshape(-1, 3),
                                   np.ascontiguousarray(index, dtype=np.int64), state["pack"], state["intensity"],
                                   self.noise.offset.astype(np.float32), bound, max(0, self.iterations),
                                   self.demosaic_mixing, np.float32(confidence), w, h, out)
        return out

    def _mixing_retest(self, state, comparison, index, share, accepted, retry, bound, confidence):
        """Second look at rejected, darker pixels under the demosaic's mixing (:func:`mixing_fit`).

        Each channel of a bilinearly demosaiced pixel is a convex combination of raw samples of its 3x3
        neighbourhood (3.21-3.25), so the share ``n_c`` it sees lies within the range of the true share over
        that neighbourhood. Only the part of the range the data make sure of is allowed: the neighbours
        explained as shadow (fitted shares ``n_q``) and the unchanged ones (``n = 1``) span at least
        ``[min_q n_q + k e, max_q n_q - k e]``, with ``e`` the standard error of a fitted share,
        ``1 / sqrt(sum_c B_c^2 / V_c(n))``, taken at the pixel itself; rejected neighbours (an object's) say
        nothing; the pixel's own fit is always inside. In a flat shadow, and on an object, the range
        collapses onto the pixel's own fit and the second test is the first one; it opens only where the
        share around the pixel surely varies (an umbra's edge, a penumbra). The neighbours' shares are kept
        in 1/255 steps rounded towards the pixel's side (the range only shrinks), which makes the 3x3
        minimum and maximum two 8-bit morphology passes.
        """
        h, w = comparison.shape[:2]
        k = np.float32(confidence)
        centre = index[retry]
        own = share[retry]
        low_map, high_map = self._scratch_maps(h, w)  # 255 (unchanged: n = 1) everywhere between uses
        scaled = share * np.float32(255.0)
        try:
            # rounded up for the lower end, down for the upper one; rejected: 255 / 0 (no say)
            low_map[index] = np.where(accepted, np.ceil(scaled), np.float32(255.0)).astype(np.uint8)
            high_map[index] = np.where(accepted, np.floor(scaled), np.float32(0.0)).astype(np.uint8)
            # 3x3 minimum / maximum (the frame's border says nothing: OpenCV's default morphology border)
            kernel = np.ones((3, 3), np.uint8)
            low_around = np.take(cv2.erode(low_map.reshape(h, w), kernel).reshape(-1), centre)
            high_around = np.take(cv2.dilate(high_map.reshape(h, w), kernel).reshape(-1), centre)
        finally:  # back to "unchanged" for the next frame: only the pixels written
            low_map[index] = 255
            high_map[index] = 255
        p = gather_planar(state["pack"], centre)
        b = p[3:6]
        error = 1.0 / np.sqrt(np.maximum(_channel_sum(b * b / (p[6:9] + own * (p[9:12] + own * p[12:15]))),
                                         np.float32(1e-12)))
        margin = k * error
        inverse = np.float32(1.0 / 255.0)
        low = np.minimum(own, low_around * inverse + margin)
        high = np.maximum(own, high_around * inverse - margin)
        np.clip(low, 0.0, 1.0, out=low)
        np.clip(high, 0.0, 1.0, out=high)
        out = np.zeros(retry.size, dtype=bool)
        opened = np.flatnonzero((low < own) | (high > own))  # elsewhere the second test is the first
        if opened.size:
            part = centre[opened]
            q = p[:, opened]
            c = cv2.transpose(gather_rows(comparison, part, self.noise.offset))
            d2 = mixing_fit(c, q[0:3], q[3:6], q[6:9], q[9:12], q[12:15], low[opened], high[opened])
            out[opened] = d2 <= bound
        return out

    def _scratch_maps(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        """Two flat uint8 maps of the frame, 255 (the "unchanged" share, 1) everywhere between uses; kept
        between frames and restored after each use."""
        if self._fields is None or self._fields[0] != (h, w):
            self._fields = ((h, w), np.full(h * w, 255, dtype=np.uint8), np.full(h * w, 255, dtype=np.uint8))
        return self._fields[1], self._fields[2]


SHADOW_CLASSIFIERS = {
    FixedThreshold.name: FixedThreshold,
    NoiseLimited.name: NoiseLimited,
    ShadowLikelihood.name: ShadowLikelihood,
}
