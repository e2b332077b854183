"""Compiled kernels (numba) for the scene shadow model (:class:`~.scene_shadow.SceneShadowModel`): its learning
from a frame's darkenings, its histogram estimates and its look-up, single-threaded.

The numpy code of :mod:`.scene_shadow` is the reference implementation; every kernel here makes the SAME
decisions and leaves the SAME state bit for bit (``test/test_shadow_kernels.py``: histograms, estimates, learned
state and labels over a few hundred frames of a simulated video), by the rules of :mod:`.kernels`: each quantity
is computed with the numpy code's operations in its order, no ``fastmath``. Where numpy's result depends on how
it computes rather than on IEEE arithmetic, the kernel follows it:

* numpy sums a contiguous row pairwise (blocks of eight partial sums, halves above 128 values): :func:`_pairwise`
  is that summation (``np.sum`` of a row, the histograms' totals);
* scipy's ``gaussian_filter1d`` (``mode="constant"``) correlates with symmetric weights as
  ``x[i] w[0] + sum_j (x[i-j] + x[i+j]) w[j]``, outermost pair first: :func:`_correlate`, with the weights taken
  from scipy itself (a unit impulse filtered once);
* numpy's float32 ``log`` is a SIMD approximation that numba's (libm's) does not reproduce to the last bit:
  the float32 logs (of ``I / B``, the learning's log ratios, and of the background's band ratios, its bin) are
  taken by numpy on the few rows a kernel gathers, between two kernels. float64 ``log``/``exp``/``hypot`` are
  libm's in both.

Kernels:

* :func:`gather_rows` -- the candidate test's elementwise part at the mask's pixels (the background inside the
  sensor's range, darker than it by ``margin_sigma`` noise sigmas from the noise table, or darker without a noise
  model): their flat indices and the float32 quotients whose logs the learning needs (one pass, no full-frame
  temporaries, no log-ratio image);
* :func:`select_candidates` -- the green ratio's range and the chroma test against the current estimate
  (the shadow ratio at the background's colour, :func:`shadow_ratio_rows`);
* :func:`accumulate_umbra`, :func:`accumulate_colour` -- the decay and the histogram counts (binning, the
  ``searchsorted`` of the offsets, counted per bin and added once, as ``np.bincount`` adds them);
* :func:`mode_rows`, :func:`quantile_rows`, :func:`rms_rows` -- the per-row statistics of the estimate (the
  difference-of-Gaussians peak with its parabola, the linear-within-bin quantile, the RMS spread near a centre),
  and :func:`shrunk_mode`, :func:`shrunk_quantile`, :func:`spread` -- each with its pooled row and the shrinking
  towards it, one call per histogram (the estimate's combination of them stays numpy's, shared);
* :func:`shadow_ratio_rows` -- :meth:`~.scene_shadow.SceneShadowModel.shadow_ratio`: the prior's ratio (its map
  written out per column), times ``exp`` of the bilinearly interpolated learned offset, clipped;
* :func:`label_offset_sums` -- :class:`~.geometry.ShadowDirection`'s region sums (:func:`~.kernels.offset_sums`)
  from the label image, skipping its empty 8-pixel words.

``cache=True`` as in :mod:`.kernels`; :func:`warm_up` compiles (or loads) them once per process.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from noise_shadow_ros.core.detect.kernels import AVAILABLE, _find, _jit

from .kernels import _region_slots

__all__ = ["AVAILABLE", "gather_rows", "select_candidates", "accumulate_umbra", "accumulate_colour", "mode_rows",
           "quantile_rows", "rms_rows", "shrunk_quantile", "shrunk_mode", "spread", "shadow_ratio_rows",
           "gaussian_weights", "pairwise_sum", "label_offset_sums", "warm_up"]


# ------------------------------------------------------------------------------------------ numpy's arithmetic
@_jit
def _block(a, lo, n):
    """numpy's pairwise summation of ``a[lo:lo + n]`` for ``n <= 128``: eight partial sums."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    last = n - (n % 8)
    while i < last:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_jit
def _pairwise(a, lo, n):
    """numpy's pairwise summation of ``a[lo:lo + n]`` (contiguous), starting from 0.0: above 128 values the sum of
    the two halves' sums (the first half a multiple of 8), evaluated here without recursion (a compiled
    recursive function does not load reliably from numba's cache) by an explicit post-order walk."""
    if n <= 128:
        return _block(a, lo, n)
    seg_lo = np.empty(64, np.int64)
    seg_n = np.empty(64, np.int64)
    stage = np.empty(64, np.int64)         # 1: its left half is being summed, 2: its right half
    left = np.empty(64)
    top = 0
    seg_lo[0], seg_n[0], stage[0] = lo, n, 0
    value = 0.0
    returning = False
    while True:
        if returning:                      # ``value``: the sum of the segment just finished
            if top < 0:
                return value
            if stage[top] == 1:
                left[top] = value
                stage[top] = 2
                half = seg_n[top] // 2
                half -= half % 8
                seg_lo[top + 1], seg_n[top + 1], stage[top + 1] = seg_lo[top] + half, seg_n[top] - half, 0
                top += 1
                returning = False
            else:
                value = left[top] + value
                top -= 1
            continue
        m = seg_n[top]
        if m <= 128:
            value = _block(a, seg_lo[top], m)
            top -= 1
            returning = True
            continue
        half = m // 2
        half -= half % 8
        stage[top] = 1
        seg_lo[top + 1], seg_n[top + 1], stage[top + 1] = seg_lo[top], half, 0
        top += 1


@_jit
def pairwise_sum(a):
    """``np.sum`` of a contiguous 1-D float64 array, bit for bit."""
    return _pairwise(a, 0, a.shape[0])


@_jit
def _empty(h):
    """Whether a histogram row holds no mass (every cell 0: its numpy statistics are those of zeros)."""
    for j in range(h.shape[0]):
        if h[j] != 0.0:
            return False
    return True


@_jit
def _correlate(h, fw, r, ll):
    """scipy.ndimage.correlate1d of a row ``h`` with symmetric weights ``fw`` (centre ``r``) at ``ll``, the row
    extended by zeros (``mode="constant"``)."""
    n = h.shape[0]
    acc = h[ll] * fw[r]
    for jj in range(-r, 0):
        a = ll + jj
        b = ll - jj
        va = h[a] if a >= 0 else 0.0
        vb = h[b] if b < n else 0.0
        acc += (va + vb) * fw[r + jj]
    return acc


def gaussian_weights(sigma: float) -> np.ndarray:
    """The weights ``scipy.ndimage.gaussian_filter1d(..., sigma)`` correlates with (its default truncation), read
    from scipy itself: a unit impulse filtered once."""
    from scipy.ndimage import gaussian_filter1d

    radius = int(4.0 * float(sigma) + 0.5)
    impulse = np.zeros(2 * radius + 1)
    impulse[radius] = 1.0
    return np.ascontiguousarray(gaussian_filter1d(impulse, sigma, mode="constant"))


# ------------------------------------------------------------------------------------------ the estimate
@_jit
def _mode_kernel(hist, narrow, wide, centres, upper, edge0, width, value, total):
    nb, nh = hist.shape
    rn = (narrow.shape[0] - 1) // 2
    rw = (wide.shape[0] - 1) // 2
    smooth = np.empty(nh)
    for row in range(nb):
        h = hist[row]
        if _empty(h):
            # no mass: the reference's smoothed row is 0.0 below the cut, its peak the first bin and its total
            # 0, so its value is 0.0 (as given by ``total > 0``)
            total[row] = 0.0
            value[row] = 0.0
            continue
        first = 0
        while h[first] == 0.0:
            first += 1
        last = nh - 1
        while h[last] == 0.0:
            last -= 1
        for ll in range(nh):
            # beyond the cut the value is -inf whatever the smoothing (not computed); a window holding only zeros
            # correlates to +0.0 exactly (0 * w, plus (0 + 0) * w), so it is not computed either
            if centres[ll] > upper[row]:
                smooth[ll] = -np.inf
                continue
            a = _correlate(h, narrow, rn, ll) if ll + rn >= first and ll - rn <= last else 0.0
            b = _correlate(h, wide, rw, ll) if ll + rw >= first and ll - rw <= last else 0.0
            smooth[ll] = a - b
        k = 0
        best = smooth[0]
        for ll in range(1, nh):
            if smooth[ll] > best:
                best = smooth[ll]
                k = ll
        mid = smooth[k]
        left = smooth[max(k - 1, 0)]
        right = smooth[min(k + 1, nh - 1)]
        if not np.isfinite(left):
            left = mid
        if not np.isfinite(right):
            right = mid
        denom = left - 2 * mid + right
        delta = 0.5 * (left - right) / denom if np.abs(denom) > 1e-12 else 0.0
        delta = min(max(delta, -0.5), 0.5)
        t = _pairwise(h, 0, nh)
        total[row] = t
        value[row] = edge0 + (k + 0.5 + delta) * width if t > 0 else 0.0


def mode_rows(hist, narrow, wide, centres, upper, edge0, width):
    """:meth:`~.scene_shadow.SceneShadowModel._mode` per row of ``hist`` (rows, bins) float64: the peak of the
    histogram smoothed by the ``narrow`` Gaussian less the ``wide`` one (:func:`gaussian_weights`), at bin
    ``centres`` not above the row's ``upper``, refined by a parabola; and the row's total. ``(value, total)``."""
    hist = np.ascontiguousarray(hist, np.float64)
    value, total = np.empty(hist.shape[0]), np.empty(hist.shape[0])
    _mode_kernel(hist, narrow, wide, np.ascontiguousarray(centres, np.float64),
                 np.ascontiguousarray(upper, np.float64), float(edge0), float(width), value, total)
    return value, total


@_jit
def _quantile_kernel(hist, edges, q, eps, value, total):
    nb, nh = hist.shape
    cum = np.empty(nh)
    for row in range(nb):
        h = hist[row]
        if _empty(h):
            total[row] = 0.0
            value[row] = 0.0
            continue
        t = _pairwise(h, 0, nh)
        target = q * t
        c = 0.0
        count = 0
        for j in range(nh):
            c += h[j]
            cum[j] = c
            if c < target:
                count += 1
        k = min(count, nh - 1)
        before = cum[k - 1] if k > 0 else 0.0
        frac = (target - before) / max(h[k], eps)
        frac = min(max(frac, 0.0), 1.0)
        total[row] = t
        value[row] = edges[k] + frac * (edges[k + 1] - edges[k]) if t > 0 else 0.0


def quantile_rows(hist, edges, q, eps):
    """:meth:`~.scene_shadow.SceneShadowModel._quantile` per row: ``(value, total)``."""
    hist = np.ascontiguousarray(hist, np.float64)
    value, total = np.empty(hist.shape[0]), np.empty(hist.shape[0])
    _quantile_kernel(hist, np.ascontiguousarray(edges, np.float64), float(q), float(eps), value, total)
    return value, total


@_jit
def _rms_kernel(hist, centres, centre, window, dark_side, eps, out, total):
    nb, nh = hist.shape
    w = np.empty(nh)
    wdd = np.empty(nh)
    for row in range(nb):
        if _empty(hist[row]):
            total[row] = 0.0
            out[row] = 0.0     # sqrt(0 / eps)
            continue
        c = centre[row]
        for j in range(nh):
            d = centres[j] - c
            near = np.abs(d) <= window and (d <= 0 or not dark_side)
            x = hist[row, j] if near else 0.0
            w[j] = x
            wdd[j] = x * d * d
        t = _pairwise(w, 0, nh)
        total[row] = t
        out[row] = np.sqrt(_pairwise(wdd, 0, nh) / max(t, eps))


def rms_rows(hist, centres, centre, window, dark_side, eps):
    """The RMS distance from ``centre`` (rows,) of each row's mass within ``window`` of it (below it only with
    ``dark_side``) and that mass: :meth:`~.scene_shadow.SceneShadowModel._spread`'s ``rms``."""
    hist = np.ascontiguousarray(hist, np.float64)
    out, total = np.empty(hist.shape[0]), np.empty(hist.shape[0])
    _rms_kernel(hist, np.ascontiguousarray(centres, np.float64), np.ascontiguousarray(centre, np.float64),
                float(window), bool(dark_side), float(eps), out, total)
    return out, total


@_jit
def _column_sums(hist):
    """``hist.sum(axis=0, keepdims=True)``: numpy adds the rows in order."""
    out = np.zeros((1, hist.shape[1]))
    for i in range(hist.shape[0]):
        for j in range(hist.shape[1]):
            out[0, j] += hist[i, j]
    return out


@_jit
def _shrink(local, w, pooled, wp, borrow, value, weight):
    """:meth:`~.scene_shadow.SceneShadowModel._shrunk`'s combination: each row shrunk towards the pooled value
    (itself shrunk towards 0, the prior) by ``w / (w + borrow)``, and the weight behind it."""
    p = pooled * wp / (wp + borrow)
    extra = borrow * wp / (wp + borrow)
    for i in range(local.shape[0]):
        shrink = w[i] / (w[i] + borrow)
        value[i] = shrink * local[i] + (1.0 - shrink) * p
        weight[i] = w[i] + extra


@_jit
def _shrunk_quantile_kernel(hist, edges, q, eps, borrow, value, weight):
    nb = hist.shape[0]
    local, w = np.empty(nb), np.empty(nb)
    _quantile_kernel(hist, edges, q, eps, local, w)
    pooled, wp = np.empty(1), np.empty(1)
    _quantile_kernel(_column_sums(hist), edges, q, eps, pooled, wp)
    _shrink(local, w, pooled[0], wp[0], borrow, value, weight)


@_jit
def _shrunk_mode_kernel(hist, narrow, wide, centres, upper, upper_pooled, edge0, width, borrow, value, weight):
    nb = hist.shape[0]
    local, w = np.empty(nb), np.empty(nb)
    _mode_kernel(hist, narrow, wide, centres, upper, edge0, width, local, w)
    pooled, wp = np.empty(1), np.empty(1)
    _mode_kernel(_column_sums(hist), narrow, wide, centres, upper_pooled, edge0, width, pooled, wp)
    _shrink(local, w, pooled[0], wp[0], borrow, value, weight)


def shrunk_quantile(hist, edges, q, eps, borrow):
    """:meth:`~.scene_shadow.SceneShadowModel._shrunk` with the quantile: ``(value, weight)`` per row."""
    hist = np.ascontiguousarray(hist, np.float64)
    value, weight = np.empty(hist.shape[0]), np.empty(hist.shape[0])
    _shrunk_quantile_kernel(hist, np.ascontiguousarray(edges, np.float64), float(q), float(eps), float(borrow),
                            value, weight)
    return value, weight


def shrunk_mode(hist, narrow, wide, centres, upper, upper_pooled, edge0, width, borrow):
    """:meth:`~.scene_shadow.SceneShadowModel._shrunk` with the mode (``upper`` per row, ``upper_pooled`` the
    pooled row's cut): ``(value, weight)`` per row."""
    hist = np.ascontiguousarray(hist, np.float64)
    value, weight = np.empty(hist.shape[0]), np.empty(hist.shape[0])
    _shrunk_mode_kernel(hist, narrow, wide, np.ascontiguousarray(centres, np.float64),
                        np.ascontiguousarray(upper, np.float64), np.full(1, float(upper_pooled)), float(edge0),
                        float(width), float(borrow), value, weight)
    return value, weight


@_jit
def _spread_kernel(hist, centres, centre, window, dark_side, eps, borrow, out):
    nb, nh = hist.shape
    local, w = np.empty(nb), np.empty(nb)
    _rms_kernel(hist, centres, centre, window, dark_side, eps, local, w)
    rows = np.empty(nb)
    for i in range(nb):
        rows[i] = _pairwise(hist[i], 0, nh) * centre[i]          # centre * hist.sum(axis=1)
    flat = hist.reshape(-1)
    pooled_centre = np.empty(1)
    pooled_centre[0] = _pairwise(rows, 0, nb) / max(_pairwise(flat, 0, flat.shape[0]), eps)
    pooled, wp = np.empty(1), np.empty(1)
    _rms_kernel(_column_sums(hist), centres, pooled_centre, window, dark_side, eps, pooled, wp)
    p, q = pooled[0], wp[0]
    for i in range(nb):
        shrink = w[i] / (w[i] + borrow)
        out[i] = shrink * local[i] + (1.0 - shrink) * p * q / (q + borrow)


def spread(hist, centres, centre, window, dark_side, eps, borrow):
    """:meth:`~.scene_shadow.SceneShadowModel._spread`: each row's RMS spread near ``centre``, shrunk towards the
    pooled row's (near the weighted mean centre) as the estimates are."""
    hist = np.ascontiguousarray(hist, np.float64)
    out = np.empty(hist.shape[0])
    _spread_kernel(hist, np.ascontiguousarray(centres, np.float64), np.ascontiguousarray(centre, np.float64),
                   float(window), bool(dark_side), float(eps), float(borrow), out)
    return out


# ------------------------------------------------------------------------------------------ the look-up
@_jit
def _ratio_row(l0, l1, l2, matrix, offset, grid, extent, eps, out, k, error, with_error, error_out):
    """The shadow ratio of one lit colour into ``out[k]``: ``clip(prior * exp(bilinear offset), 0.01, 1)``;
    ``with_error``: also the bilinear ``error`` table's value into ``error_out[k]`` (the same weights:
    :func:`~.kernels.bilinear_lookup`'s values)."""
    # the prior (LinearRatioPrior.ratio): M P(1) column by column, over max(P(1), eps), clipped
    d0, d1, d2 = max(l0, eps), max(l1, eps), max(l2, eps)
    # the learned offset (SceneShadowModel._lookup, as kernels.bilinear_lookup)
    span = 2 * extent
    top = grid - 1
    u = np.log(d0 / d1)
    v = np.log(d2 / d1)
    fu = (u + extent) / span * grid - 0.5
    fv = (v + extent) / span * grid - 0.5
    fu = min(max(fu, 0.0), float(top))
    fv = min(max(fv, 0.0), float(top))
    u0 = int(np.floor(fu))
    v0 = int(np.floor(fv))
    u1 = min(u0 + 1, top)
    v1 = min(v0 + 1, top)
    a = fu - u0
    b = fv - v0
    w00 = (1 - a) * (1 - b)
    w10 = a * (1 - b)
    w01 = (1 - a) * b
    w11 = a * b
    for c in range(3):
        ambient = l0 * matrix[c, 0] + l1 * matrix[c, 1] + l2 * matrix[c, 2]
        d = d0 if c == 0 else (d1 if c == 1 else d2)
        prior = min(max(ambient / d, 0.01), 1.0)
        off = (w00 * offset[u0 * grid + v0, c] + w10 * offset[u1 * grid + v0, c]
               + w01 * offset[u0 * grid + v1, c] + w11 * offset[u1 * grid + v1, c])
        out[k, c] = min(max(prior * np.exp(off), 0.01), 1.0)
        if with_error:
            error_out[k, c] = (w00 * error[u0 * grid + v0, c] + w10 * error[u1 * grid + v0, c]
                               + w01 * error[u0 * grid + v1, c] + w11 * error[u1 * grid + v1, c])


@_jit
def _ratio_kernel(lit, matrix, offset, grid, extent, eps, out, error, with_error, error_out):
    for k in range(lit.shape[0]):
        _ratio_row(lit[k, 0], lit[k, 1], lit[k, 2], matrix, offset, grid, extent, eps, out, k, error, with_error,
                   error_out)


def shadow_ratio_rows(lit_rgb, matrix, offset, grid, extent, eps, error=None):
    """:meth:`~.scene_shadow.SceneShadowModel.shadow_ratio` of colours ``lit_rgb`` (..., 3): one pass, the same
    float64 values (``offset`` the per-bin learned log offset (bins, 3), ``matrix`` the prior's map). With an
    ``error`` table (bins, 3): ``(ratio, error)``, its :meth:`~.scene_shadow.SceneShadowModel.shadow_ratio_error`
    in the same pass."""
    lit = np.ascontiguousarray(lit_rgb, np.float64)
    shape = lit.shape
    flat = lit.reshape(-1, 3)
    out = np.empty(flat.shape, np.float64)
    with_error = error is not None
    error_out = np.empty(flat.shape if with_error else (1, 3), np.float64)
    _ratio_kernel(flat, np.ascontiguousarray(matrix, np.float64), np.ascontiguousarray(offset, np.float64),
                  int(grid), float(extent), float(eps), out,
                  np.ascontiguousarray(error, np.float64) if with_error else np.zeros((1, 3)), with_error, error_out)
    if with_error:
        return out.reshape(shape), error_out.reshape(shape)
    return out.reshape(shape)


# ------------------------------------------------------------------------------------------ learning
@_jit
def _gather_pixel(p, image, background, low, high, floor, eps, table, scale, has_noise, margin, index, quotient,
                  count):
    """The candidate tests of pixel ``p`` (flat); when it passes, its row at ``count``. Returns the new count."""
    half = np.float32(0.5)
    zero = np.float32(0.0)
    top = np.float32(table.shape[1] - 1)
    b0, b1, b2 = background[p, 0], background[p, 1], background[p, 2]
    if not (b0 > low and b0 < high and b1 > low and b1 < high and b2 > low and b2 < high):
        return count
    i0, i1, i2 = image[p, 0], image[p, 1], image[p, 2]
    if has_noise:
        # B - I > margin * hypot(...) >= 0 implies I < B (float32): a brighter pixel fails before its noise is read
        if margin >= zero and not (i0 < b0 and i1 < b1 and i2 < b2):
            return count
        for c in range(3):
            bc = background[p, c]
            ic = image[p, c]
            kb = bc * scale
            kb += half
            kb = min(max(kb, zero), top)
            ki = ic * scale
            ki += half
            ki = min(max(ki, zero), top)
            sb = table[c, int(kb)]
            si = table[c, int(ki)]
            if not (bc - ic > margin * np.hypot(sb, si)):
                return count
    elif not (i0 < b0 and i1 < b1 and i2 < b2):
        return count
    index[count] = p
    quotient[count, 0] = max(i0, floor) / max(b0, floor)
    quotient[count, 1] = max(i1, floor) / max(b1, floor)
    quotient[count, 2] = max(i2, floor) / max(b2, floor)
    g = max(b1, eps)
    quotient[count, 3] = max(b0, eps) / g
    quotient[count, 4] = max(b2, eps) / g
    return count + 1


@_jit
def _gather_kernel(mask, words, has_mask, image, background, low, high, floor, eps, table, scale, has_noise, margin,
                   index, quotient):
    n = image.shape[0]
    count = 0
    if not has_mask:
        for p in range(n):
            count = _gather_pixel(p, image, background, low, high, floor, eps, table, scale, has_noise, margin,
                                  index, quotient, count)
        return count
    # the mask read eight pixels at a time (a mask is mostly empty), then pixel by pixel in ascending order
    for w in range(words.shape[0]):
        if words[w] == 0:
            continue
        for p in range(8 * w, 8 * w + 8):
            if mask[p]:
                count = _gather_pixel(p, image, background, low, high, floor, eps, table, scale, has_noise,
                                      margin, index, quotient, count)
    for p in range(8 * words.shape[0], n):
        if mask[p]:
            count = _gather_pixel(p, image, background, low, high, floor, eps, table, scale, has_noise, margin,
                                  index, quotient, count)
    return count


def gather_rows(image, background, mask, max_value, noise, margin_sigma, eps):
    """The mask's pixels (all pixels without a ``mask``) whose background lies inside ``(1, 0.98 max_value)`` in
    every channel and that are darker than it by ``margin_sigma`` noise sigmas (``noise`` a tabulated model, its
    ``table`` and ``_scale``; without one: darker in every channel): their ascending flat indices and, per row,
    the float32 quotients ``max(I, 1e-3) / max(B, 1e-3)`` (3) and ``max(B_R, eps) / max(B_G, eps)``,
    ``max(B_B, eps) / max(B_G, eps)`` -- the arguments of the reference's float32 logs. ``(index, quotient)``."""
    img = np.ascontiguousarray(image, np.float32).reshape(-1, 3)
    bg = np.ascontiguousarray(background, np.float32).reshape(-1, 3)
    has_mask = mask is not None
    m = np.ascontiguousarray(mask, bool).reshape(-1) if has_mask else np.zeros(8, bool)
    words = m[: m.size - m.size % 8].view(np.uint64) if has_mask else m.view(np.uint64)
    has_noise = noise is not None
    table = np.ascontiguousarray(noise.table, np.float32) if has_noise else np.zeros((3, 1), np.float32)
    scale = np.float32(noise._scale) if has_noise else np.float32(1.0)
    n = img.shape[0] if not has_mask else int(np.count_nonzero(m))
    index = np.empty(n, np.int64)
    quotient = np.empty((n, 5), np.float32)
    count = _gather_kernel(m, words, has_mask, img, bg, np.float32(1.0), np.float32(max_value * 0.98), np.float32(1e-3),
                           np.float32(eps), table, scale, has_noise, np.float32(margin_sigma), index, quotient)
    return index[:count], quotient[:count]


@_jit
def _select_kernel(logs, rows, lo, hi, matrix, offset, grid, extent, eps, tol0, tol_depth, ratio, keep):
    count = 0
    for k in range(logs.shape[0]):
        g = logs[k, 1]
        keep[k] = False
        gd = np.float64(g)
        if not (gd >= lo and gd <= hi):
            continue
        _ratio_row(np.float64(rows[k, 0]), np.float64(rows[k, 1]), np.float64(rows[k, 2]), matrix, offset, grid,
                   extent, eps, ratio, k, offset, False, ratio)
        r0 = np.log(ratio[k, 0])
        r1 = np.log(ratio[k, 1])
        r2 = np.log(ratio[k, 2])
        den = min(r1, -1e-3)
        k0 = r0 / den
        k2 = r2 / den
        tol = tol0 + tol_depth * np.abs(g)      # float32, as the reference's
        if np.abs(np.float64(logs[k, 0]) - k0 * gd) <= tol and np.abs(np.float64(logs[k, 2]) - k2 * gd) <= tol:
            keep[k] = True
            count += 1
    return count


def select_candidates(logs, background_rows, log_darkest, log_lightest, matrix, offset, grid, extent, eps,
                      tolerance, tolerance_depth):
    """Which gathered rows are candidates: the green log ratio (``logs[:, 1]``, float32) within
    ``[log_darkest, log_lightest]`` and the chroma test (:meth:`~.scene_shadow.SceneShadowModel.candidates`)
    against the shadow ratio at the background's colour (``background_rows`` float32); ``tolerance`` the float32
    scalar part of the tolerance. A bool (rows,)."""
    logs = np.ascontiguousarray(logs, np.float32)
    rows = np.ascontiguousarray(background_rows, np.float32)
    keep = np.empty(logs.shape[0], bool)
    ratio = np.empty((logs.shape[0], 3), np.float64)
    _select_kernel(logs, rows, float(log_darkest), float(log_lightest), np.ascontiguousarray(matrix, np.float64),
                   np.ascontiguousarray(offset, np.float64), int(grid), float(extent), float(eps),
                   np.float32(tolerance), np.float32(tolerance_depth), ratio, keep)
    return keep


@_jit
def _bin_kernel(band_logs, extent, span, grid, bins):
    top = grid - 1
    for k in range(band_logs.shape[0]):
        iu = int((band_logs[k, 0] + extent) / span * grid)
        iv = int((band_logs[k, 1] + extent) / span * grid)
        iu = min(max(iu, 0), top)
        iv = min(max(iv, 0), top)
        bins[k] = iu * grid + iv


@_jit
def _edge_index(edges, value):
    """``np.searchsorted(edges, value, side="right") - 1``."""
    lo = 0
    hi = edges.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if edges[mid] <= value:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


@_jit
def _decay(hist, keep):
    flat = hist.reshape(-1)
    for i in range(flat.shape[0]):
        flat[i] *= keep


@_jit
def _add_counts(hist, counts, touched, n_touched):
    """``hist += counts`` at the touched cells (elsewhere the count is 0: ``h + 0.0`` is ``h``), counts reset."""
    flat = hist.reshape(-1)
    for t in range(n_touched):
        i = touched[t]
        flat[i] += np.float64(counts[i])
        counts[i] = 0


@_jit
def _umbra_kernel(hist_g, hist_kr, hist_kb, keep, logs, band_logs, extent, span, grid, prior_g, edges,
                  inside_only, counts, touched, bins, values):
    _decay(hist_g, keep)
    _decay(hist_kr, keep)
    _decay(hist_kb, keep)
    _bin_kernel(band_logs, extent, span, grid, bins)
    nh = hist_g.shape[1]
    n_touched = 0
    for k in range(logs.shape[0]):
        b = bins[k]
        v = np.float64(logs[k, 1]) - prior_g[b]
        values[k] = v
        j = _edge_index(edges, v)
        if inside_only and (j < 0 or j >= nh):
            continue
        j = min(max(j, 0), nh - 1)
        cell = b * nh + j
        if counts[cell] == 0:
            touched[n_touched] = cell
            n_touched += 1
        counts[cell] += 1
    _add_counts(hist_g, counts, touched, n_touched)


def accumulate_umbra(model, keep, logs, band_logs, scratch):
    """The decay of the three histograms and the umbra's counts (:meth:`~.scene_shadow.SceneShadowModel.update`):
    the rows' bins from the background's float32 band log ratios ``band_logs`` (rows, 2), the green log ratio's
    offset from the prior counted (inside the range only with the mode estimate). Returns the bins (rows,)."""
    counts, touched = scratch
    n = logs.shape[0]
    bins = np.empty(n, np.int64)
    values = np.empty(n, np.float64)
    _umbra_kernel(model._hist_g, model._hist_kr, model._hist_kb, float(keep), logs,
                  np.ascontiguousarray(band_logs, np.float32), np.float32(model.extent),
                  np.float32(2 * model.extent), np.float32(model.grid), np.ascontiguousarray(model._prior_log[:, 1]),
                  model._g_edges, model.umbra == "mode", counts, touched, bins, values)
    return bins


@_jit
def _colour_counts(hist, logs, bins, channel, prior_k, umbra_log, use_mode, window, log_deep, edges, counts,
                   touched):
    """One colour histogram's counts (``channel``'s log ratio over green's, offset from the prior column
    ``prior_k``) of the rows near their bin's umbra, added to ``hist``."""
    nh = hist.shape[1]
    n = 0
    for k in range(logs.shape[0]):
        g = np.float64(logs[k, 1])
        b = bins[k]
        deep = np.abs(g - umbra_log[b]) <= window if use_mode else g <= log_deep
        if not deep:
            continue
        j = _edge_index(edges, np.float64(logs[k, channel]) / g - prior_k[b])
        cell = b * nh + min(max(j, 0), nh - 1)
        if counts[cell] == 0:
            touched[n] = cell
            n += 1
        counts[cell] += 1
    _add_counts(hist, counts, touched, n)


@_jit
def _colour_kernel(hist_kr, hist_kb, logs, bins, umbra_log, use_mode, window, log_deep, prior_k, edges, counts,
                   touched):
    _colour_counts(hist_kr, logs, bins, 0, prior_k[:, 0], umbra_log, use_mode, window, log_deep, edges, counts,
                   touched)
    _colour_counts(hist_kb, logs, bins, 2, prior_k[:, 1], umbra_log, use_mode, window, log_deep, edges, counts,
                   touched)


def accumulate_colour(model, logs, bins, umbra_log, scratch):
    """The colour's counts (``k_R``, ``k_B`` offsets from the prior) of the rows near their bin's umbra
    (``umbra_log`` per bin; with the quantile estimate: below ``log(deep)``)."""
    counts, touched = scratch
    _colour_kernel(model._hist_kr, model._hist_kb, logs, bins,
                   np.ascontiguousarray(umbra_log if umbra_log is not None else np.zeros(1), np.float64),
                   umbra_log is not None, float(model.mode_window), float(np.log(model.deep)),
                   np.ascontiguousarray(model._prior_k), model._k_edges, counts, touched)


# ------------------------------------------------------------------------------------------ shadow direction
@_jit
def _label_region_sums(labels, both, words, change_value, shadow_value, ry, rs, re, parent, row_start):
    """:func:`~.kernels.offset_sums` from a label image: the runs of ``both`` (non-zero where the label is change
    or shadow; rows padded with zeros to whole 8-pixel ``words``, the same memory) found by skipping empty words,
    joined 8-connected by union-find, the regions ordered by their first 2x2 block (OpenCV's label order), and
    per region the change and shadow counts and row/column sums (integers: exact in float64, in any order)."""
    h, w = labels.shape
    n = 0
    for y in range(h):
        row_start[y] = n
        x = 0
        while x < w:
            if x % 8 == 0 and words[y, x // 8] == 0:
                x += 8
                continue
            if both[y, x] != 0:
                start = x
                while x < w and both[y, x] != 0:
                    x += 1
                ry[n] = y
                rs[n] = start
                re[n] = x - 1
                parent[n] = n
                n += 1
            else:
                x += 1
    row_start[h] = n
    for y in range(1, h):
        i, i_end = row_start[y - 1], row_start[y]
        j, j_end = row_start[y], row_start[y + 1]
        while i < i_end and j < j_end:
            if rs[i] <= re[j] + 1 and rs[j] <= re[i] + 1:       # touching, diagonally included
                a, b = _find(parent, i), _find(parent, j)
                if a != b:
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
            if re[i] < re[j]:
                i += 1
            else:
                j += 1
    m, slot = _region_slots(parent, ry, rs, n, w)
    sums = np.zeros((m, 6), np.float64)
    for k in range(n):
        j = slot[_find(parent, k)]
        y = ry[k]
        for x in range(rs[k], re[k] + 1):
            v = labels[y, x]
            if v == change_value:
                sums[j, 0] += 1.0
                sums[j, 1] += y
                sums[j, 2] += x
            elif v == shadow_value:
                sums[j, 3] += 1.0
                sums[j, 4] += y
                sums[j, 5] += x
    return sums


def label_offset_sums(labels, change_value: int, shadow_value: int) -> np.ndarray:
    """:func:`~.kernels.offset_sums` of ``labels == change_value`` and ``labels == shadow_value`` (exclusive
    labels), from the label image: its empty 8-pixel words skipped (a frame's labels are mostly unchanged), the
    same regions in the same order and the same sums. (regions, 6) float64."""
    labels = np.ascontiguousarray(labels, np.uint8)
    h, w = labels.shape
    padded = -(-w // 8) * 8
    both = np.zeros((h, padded), np.uint8)
    np.logical_or(labels == change_value, labels == shadow_value, out=both.view(bool)[:, :w])
    runs = h * ((w + 2) // 2)
    ry, rs, re, parent = (np.empty(runs, np.int64) for _ in range(4))
    return _label_region_sums(labels, both, both.view(np.uint64), np.uint8(change_value), np.uint8(shadow_value),
                              ry, rs, re, parent, np.empty(h + 1, np.int64))


# ------------------------------------------------------------------------------------------ warm-up
_WARM_LOCK = threading.Lock()
_WARM = {"done": False, "seconds": None}


def warm_up() -> float | None:
    """Compile (first run) or load from the cache (later runs) every kernel once per process, on a tiny model's
    update, estimate and look-up; the seconds it took (None when done before or numba is missing)."""
    if not AVAILABLE:
        return None
    with _WARM_LOCK:
        if _WARM["done"]:
            return None
        t0 = time.perf_counter()
        from .scene_shadow import SceneShadowModel

        class _Table:
            table = np.ones((3, 16), np.float32)
            _scale = 15.0 / 255.0

        image = np.full((3, 4, 3), 60.0, np.float32)
        background = np.full((3, 4, 3), 120.0, np.float32)
        for umbra in ("mode", "quantile"):
            model = SceneShadowModel(grid=2, histogram_bins=8, umbra=umbra)
            model.backend = "numba"
            for noise, mask in ((None, None), (_Table(), np.ones((3, 4), bool))):
                model.update(image, background, noise, mask=mask)
            model.shadow_ratio(np.ones((2, 3)))
            model.shadow_ratio_error(np.ones((2, 3)))
            model.shadow_ratio_and_error(np.ones((2, 3)))
        pairwise_sum(np.ones(3))
        label_offset_sums(np.array([[0, 50, 0], [255, 255, 170]], np.uint8), 255, 50)
        _WARM["done"] = True
        _WARM["seconds"] = time.perf_counter() - t0
        return _WARM["seconds"]
