"""Compiled kernels (numba) for the per-frame path of chart-free detection (:class:`~.pipeline.VideoPipeline`):
one fused pass each over the frame, single-threaded.

The numpy code in :mod:`.pipeline`, :mod:`.background` and :mod:`.geometry` is the reference implementation;
every kernel here makes the SAME decisions and leaves the SAME state bit for bit
(``test/test_scene_kernels.py``, over a few hundred frames of a simulated scene: labels, masks, shadow-free
background, learned noise, shadow and variance state). As in :mod:`noise_shadow_ros.core.detect.kernels`, each
float32 quantity is computed with the numpy code's operations in its order (numpy's float32 arithmetic is
elementwise IEEE; a python float meeting a float32 array is a float32: NEP 50), no ``fastmath``. The kernels
gain the memory traffic: the reference makes a full-frame temporary per operation, a kernel touches each pixel
once.

* :func:`noise_sigmas` -- both noise look-ups of :class:`~.transfer.TabulatedNoise` (reference and frame) in
  one pass;
* :func:`change_statistic` -- the change test of :func:`~.pipeline.classify_scene` (figure 5.11c): the noise
  of the comparison (``1 + 1/N``, the background's own variance, the shake term), ``D^2`` and the test;
* :func:`background_update` -- :meth:`~.background.SelfUpdatingBackground.update`: the drift of the unchanged
  pixels (their per-channel median ratio, found exactly by a two-level radix selection on the float32 bit
  patterns instead of a partition: one pass over the frame, one over those pixels' bit patterns), then the
  drift applied to the kept pixels and the running average in one pass, with the per-pixel variance of the
  background (leaves in wind) updated in it;
* :func:`gain_samples`, :func:`divide_gain` -- :meth:`~.pipeline.VideoPipeline.compensate_gain`'s
  well-exposed pixels and their ratios on the sub-grid in one pass, and the division by the gain;
* :func:`size_filter` -- :func:`~.pipeline.size_filter` (thesis 5.7 and the enclosed-hole fill): components
  from the rows' runs by union-find, areas and border contact per component, no label image;
* :func:`offset_sums` -- :func:`~.geometry.shadow_offsets`' per-region counts and row/column sums (the
  learned shadow direction), from the same row-run components, in OpenCV's label order;
* :func:`shadow_side_split` -- :func:`~.geometry.shadow_side_split`: the two column walks per pixel of the
  rotated masks in one pass per column.

``cache=True`` (the detect kernels' rule: next to this module, else numba's user cache directory);
:func:`warm_up` compiles (or loads) them once per process.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from noise_shadow_ros.core.detect.kernels import AVAILABLE, _components, _find, _jit, resolve_backend

from .geometry import _QUARTER_TURNS

__all__ = ["AVAILABLE", "resolve_backend", "noise_sigmas", "change_statistic", "background_update",
           "shadow_side_split", "median_of_unchanged", "gain_samples", "divide_gain", "size_filter", "offset_sums",
           "warm_up"]

LABEL_UNCHANGED, LABEL_SHADOW, LABEL_UNKNOWN, LABEL_CHANGE = 0, 50, 170, 255


# ------------------------------------------------------------------------------------------ change test
@_jit
def _sigma_kernel(table, scale, first, second, out_first, out_second):
    """:meth:`~.transfer.TabulatedNoise.sigma_temporal` of every channel of two images: index = value * scale
    + 0.5, clipped to the table, truncated."""
    h, w = first.shape[0], first.shape[1]
    top = np.float32(table.shape[1] - 1)
    half = np.float32(0.5)
    zero = np.float32(0.0)
    for y in range(h):
        for x in range(w):
            for c in range(3):
                k = first[y, x, c] * scale
                k += half
                out_first[y, x, c] = table[c, np.int32(min(max(k, zero), top))]
                k = second[y, x, c] * scale
                k += half
                out_second[y, x, c] = table[c, np.int32(min(max(k, zero), top))]


def noise_sigmas(noise, reference, image):
    """``(sigma_ref, sigma_img)`` (H, W, 3) float32 of a :class:`~.transfer.TabulatedNoise` at two float32
    images: :func:`~.pipeline._noise_sigma` of each, in one pass."""
    sigma_ref = np.empty(reference.shape, np.float32)
    sigma_img = np.empty(image.shape, np.float32)
    _sigma_kernel(noise.table, np.float32(noise._scale), np.ascontiguousarray(reference, np.float32),
                  np.ascontiguousarray(image, np.float32), sigma_ref, sigma_img)
    return sigma_ref, sigma_img


@_jit
def _change_kernel(image, reference, sigma_ref, ref_factor, extra, has_extra, jitter2, gx, gy, has_jitter, eps,
                   bound, d2_out, changed):
    h, w = image.shape[0], image.shape[1]
    zero = np.float32(0.0)
    for y in range(h):
        for x in range(w):
            d2 = zero
            for c in range(3):
                sb = sigma_ref[y, x, c]
                var = (sb * sb) * ref_factor
                if has_extra:
                    var = var + extra[y, x, c]
                if has_jitter:   # jitter^2 |grad B|^2
                    g = gx[y, x, c] * gx[y, x, c] + gy[y, x, c] * gy[y, x, c]
                    var = var + jitter2 * g
                diff = image[y, x, c] - reference[y, x, c]
                q = diff * diff / max(var, eps)
                if c == 0:
                    d2 = q
                else:
                    d2 = d2 + q
            d2_out[y, x] = d2
            changed[y, x] = d2 > bound


def change_statistic(image, reference, sigma_ref, reference_frames, reference_variance, jitter, bound):
    """``(d2, changed)`` of :func:`~.pipeline.classify_scene`'s change test in one pass (float32 (H, W, 3)
    ``image``, ``reference`` and its noise ``sigma_ref``); ``reference_variance`` the background's own variance
    or None; ``jitter`` ``(jitter_px^2, dB/dx, dB/dy)`` (:func:`~.pipeline.gradient` of the reference) for the
    shake term ``jitter^2 |grad B|^2``, or None; ``bound`` the chi-square(3) point."""
    h, w = image.shape[:2]
    d2 = np.empty((h, w), np.float32)
    changed = np.empty((h, w), np.bool_)
    empty = np.zeros((1, 1, 3), np.float32)
    extra = empty if reference_variance is None else np.ascontiguousarray(reference_variance, np.float32)
    jitter2, gx, gy = (0.0, empty, empty) if jitter is None else jitter
    _change_kernel(np.ascontiguousarray(image, np.float32), np.ascontiguousarray(reference, np.float32),
                   np.ascontiguousarray(sigma_ref, np.float32), np.float32(1.0 + 1.0 / float(reference_frames)),
                   extra, reference_variance is not None, np.float32(jitter2), np.ascontiguousarray(gx, np.float32),
                   np.ascontiguousarray(gy, np.float32), jitter is not None, np.float32(1e-6), np.float32(bound),
                   d2, changed)
    return d2, changed


# ------------------------------------------------------------------------------------------ background
@_jit
def _ratio_histogram(frame, background, labels, eps, shift, hist, bits_out):
    """Pass 1: the float32 ratio ``frame / max(background, eps)`` at the unchanged pixels, its bit pattern
    kept in ``bits_out`` (3, K) (non-negative floats order as their bit patterns) and the histogram of its
    top bits per channel; returns (K, any NaN or negative)."""
    h, w = labels.shape
    value = np.empty(1, np.float32)
    bits = value.view(np.uint32)
    k = 0
    bad = False
    for y in range(h):
        for x in range(w):
            if labels[y, x] != 0:
                continue
            for c in range(3):
                value[0] = frame[y, x, c] / max(background[y, x, c], eps)
                if not value[0] >= 0:       # NaN or negative: not a bit-ordered value
                    bad = True
                b = bits[0]
                bits_out[c, k] = b
                hist[c, b >> shift] += 1
            k += 1
    return k, bad


@_jit
def _rank_bucket(hist, rank):
    """The bucket holding the ``rank``-th smallest value (0-based) and the number of values before it."""
    below = 0
    for b in range(hist.shape[0]):
        if below + hist[b] > rank:
            return b, below
        below += hist[b]
    return hist.shape[0] - 1, below


@_jit
def _select_one(bits_in, count, hist, rank, low):
    """The ``rank``-th smallest of ``bits_in[:count]`` (uint32 patterns): the top 16 bits from ``hist``, then
    bits 8-15 and bits 0-7 each from a 256-bin histogram (in L1) of the values that share the bits found so far."""
    bucket, below = _rank_bucket(hist, rank)
    prefix = np.uint32(bucket)
    for level in range(2):            # bits 8-15, then bits 0-7
        shift = np.uint32(8 - 8 * level)
        known = np.uint32(16 + 8 * level)  # the top bits already found
        for i in range(256):
            low[i] = 0
        for i in range(count):
            b = bits_in[i]
            if (b >> (np.uint32(32) - known)) == prefix:
                low[(b >> shift) & np.uint32(255)] += 1
        k, before = _rank_bucket(low, rank - below)
        below += before
        prefix = (prefix << np.uint32(8)) | np.uint32(k)
    return prefix


@_jit
def _select(bits_in, count, first, second, hist, low):
    """The ``first``-th and ``second``-th smallest of ``bits_in[:count]`` (``first <= second``)."""
    a = _select_one(bits_in, count, hist, first, low)
    if second == first:
        return a, a
    return a, _select_one(bits_in, count, hist, second, low)


_SHIFT = 16   # two levels of 65536 buckets: the top and the low 16 bits of the float32 bit pattern


def median_of_unchanged(frame, background, labels):
    """Per channel, the median of ``frame / max(background, 1e-3)`` at ``labels == 0`` (float32 (3,)), exactly
    :func:`~.background.median_rows` of :func:`~.background.channel_rows` of that ratio (an order statistic is
    one value however it is found: here the rank's top 16 bits from one histogram of the frame, then its next 8
    and last 8 bits from small histograms of the values sharing the bits found); and the number of unchanged
    pixels. The median is None when a ratio is NaN
    (the caller then uses the reference code, which takes ``nanmedian``)."""
    eps = np.float32(1e-3)
    size = 1 << _SHIFT
    hist = np.zeros((3, size), np.int64)
    bits = np.empty((3, labels.size), np.uint32)
    count, bad = _ratio_histogram(frame, background, labels, eps, _SHIFT, hist, bits)
    if bad or count == 0:
        return None, int(count)
    half = count // 2
    first = half - 1 if count % 2 == 0 else half   # the lower and upper middle (the same rank when odd)
    low = np.empty(256, np.int64)
    middle = np.array([_select(bits[c], count, first, half, hist[c], low) for c in range(3)],
                      np.uint32).view(np.float32)
    if count % 2:
        return middle[:, 1].copy(), int(count)
    return np.add(middle[:, 0], middle[:, 1]) / np.float32(2), int(count)   # median_rows' mean of the two


@_jit
def _blend_kernel(frame, background, labels, factor, apply_drift, rate, change_rate, sigma_ref, pixel_variance,
                  has_variance, variance_rate):
    """Pass 2 of :meth:`~.background.SelfUpdatingBackground.update` (and the pipeline's per-pixel variance
    update, which reads each pixel's background before it is updated): drift at the kept pixels, then the
    running average."""
    h, w = labels.shape
    zero = np.float32(0.0)
    for y in range(h):
        for x in range(w):
            label = labels[y, x]
            still = label == 0
            if has_variance and still:
                for c in range(3):
                    d = frame[y, x, c] - background[y, x, c]
                    s = sigma_ref[y, x, c]
                    excess = max(d * d - s * s, zero)
                    v = pixel_variance[y, x, c]
                    pixel_variance[y, x, c] = v + variance_rate * (excess - v)
            if still:
                weight = rate
            elif change_rate > 0 and (label == 255 or label == 170):
                weight = change_rate
            else:
                weight = zero
            for c in range(3):
                b = background[y, x, c]
                if apply_drift and not still:
                    b = b * factor[c]
                background[y, x, c] = b + weight * (frame[y, x, c] - b)


def background_update(frame, background, labels, factor, rate, change_rate, pixel_variance=None,
                      sigma_ref=None, variance_rate=0.0):
    """The blend pass (in place on ``background`` and ``pixel_variance``); ``factor`` (3,) float32 the drift
    factor ``1 + rate (drift - 1)`` or None (no drift applied)."""
    has_variance = pixel_variance is not None
    empty = np.zeros((1, 1, 3), np.float32)
    _blend_kernel(frame, background, labels, empty[0, 0] if factor is None else factor, factor is not None,
                  np.float32(rate), np.float32(change_rate), sigma_ref if has_variance else empty,
                  pixel_variance if has_variance else empty, has_variance, np.float32(variance_rate))


# ------------------------------------------------------------------------------------------ gain
@_jit
def _gain_kernel(linear, reference, low, high, step, out):
    """The well-exposed pixels (every channel of the reference in ``(low, high)``): their number over the
    frame, and ``linear / reference`` at those of the ``step`` sub-grid, row-major, into ``out`` (3, K)."""
    h, w = reference.shape[0], reference.shape[1]
    count = 0
    k = 0
    for y in range(h):
        on_grid_row = y % step == 0
        for x in range(w):
            ok = True
            for c in range(3):
                b = reference[y, x, c]
                if not (b > low and b < high):
                    ok = False
            if ok:
                count += 1
                if on_grid_row and x % step == 0:
                    for c in range(3):
                        out[c, k] = linear[y, x, c] / reference[y, x, c]
                    k += 1
    return count, k


def gain_samples(linear, reference, low, high, step):
    """``(count, ratio)`` of :meth:`~.pipeline.VideoPipeline.compensate_gain`: the number of well-exposed
    pixels and their ratios ``I / B`` on the ``step`` sub-grid as (3, K) rows (:func:`~.background.channel_rows`
    of them)."""
    h, w = reference.shape[:2]
    out = np.empty((3, ((h + step - 1) // step) * ((w + step - 1) // step)), np.float32)
    count, k = _gain_kernel(np.ascontiguousarray(linear, np.float32), np.ascontiguousarray(reference, np.float32),
                            np.float32(low), np.float32(high), int(step), out)
    return int(count), out[:, :k]


@_jit
def _divide_kernel(linear, gain, out):
    h, w = linear.shape[0], linear.shape[1]
    for y in range(h):
        for x in range(w):
            for c in range(3):
                out[y, x, c] = linear[y, x, c] / gain[c]


def divide_gain(linear, gain):
    """``linear / gain`` per channel (float32), as a new image."""
    out = np.empty(linear.shape, np.float32)
    _divide_kernel(np.ascontiguousarray(linear, np.float32), np.asarray(gain, np.float32), out)
    return out


# ------------------------------------------------------------------------------------------ size filter
@_jit
def _size_filter_kernel(mask, blob_area, hole_area, ry, rs, re, parent, row_start, area, border):
    h, w = mask.shape
    if blob_area > 0:
        n = _components(mask, False, True, ry, rs, re, parent, row_start)
        for k in range(n):
            area[k] = 0
        for k in range(n):
            area[_find(parent, k)] += re[k] - rs[k] + 1
        for k in range(n):
            if area[_find(parent, k)] <= blob_area:
                for x in range(rs[k], re[k] + 1):
                    mask[ry[k], x] = 0
    if hole_area > 0:
        n = _components(mask, True, False, ry, rs, re, parent, row_start)
        for k in range(n):
            area[k] = 0
            border[k] = False
        for k in range(n):
            root = _find(parent, k)
            area[root] += re[k] - rs[k] + 1
            if rs[k] == 0 or re[k] == w - 1 or ry[k] == 0 or ry[k] == h - 1:
                border[root] = True
        for k in range(n):
            root = _find(parent, k)
            if area[root] < hole_area and (not border[root] or area[root] < 9):
                for x in range(rs[k], re[k] + 1):
                    mask[ry[k], x] = 1


def size_filter(change, blob_area: int = 9, hole_area: int = 9, enclosed_fraction: float = 0.0):
    """:func:`~.pipeline.size_filter`, compiled: the same mask. Components are found from the rows' runs
    (union-find over runs, not pixels), so neither a label image nor a gather over it is made."""
    mask = np.ascontiguousarray(change, dtype=np.uint8).copy()
    if enclosed_fraction > 0:
        hole_area = max(hole_area, int(enclosed_fraction * mask.size))
    h, w = mask.shape
    runs = h * ((w + 2) // 2)
    ry, rs, re, parent = (np.empty(runs, np.int32) for _ in range(4))
    area = np.empty(runs, np.int64)
    border = np.empty(runs, np.bool_)
    _size_filter_kernel(mask, int(blob_area), int(hole_area), ry, rs, re, parent, np.empty(h + 1, np.int64), area,
                        border)
    return mask.astype(bool)


# ------------------------------------------------------------------------------------------ shadow offsets
@_jit
def _offset_sums(change, shadow, ry, rs, re, parent, row_start):
    """Per 8-connected region of ``change | shadow`` (uint8 masks, ``shadow`` already without ``change``):
    the change and shadow pixel counts and their summed rows and columns, accumulated pixel by pixel in raster
    order (np.bincount's order), the regions ordered as OpenCV labels them (by their first 2x2 block in block
    raster order); returns (count, sums (regions, 6))."""
    h, w = change.shape
    both = np.empty((h, w), np.uint8)
    for y in range(h):
        for x in range(w):
            both[y, x] = change[y, x] | shadow[y, x]
    n = _components(both, False, True, ry, rs, re, parent, row_start)
    key = np.full(n, np.iinfo(np.int64).max, np.int64)
    blocks_w = (w + 1) // 2
    for k in range(n):
        root = _find(parent, k)
        first = (ry[k] // 2) * blocks_w + rs[k] // 2
        if first < key[root]:
            key[root] = first
    roots = np.empty(n, np.int64)
    m = 0
    for k in range(n):
        if parent[k] == k:
            roots[m] = k
            m += 1
    order = np.argsort(key[roots[:m]])
    slot = np.empty(n, np.int64)
    for i in range(m):
        slot[roots[order[i]]] = i
    sums = np.zeros((m, 6), np.float64)
    for k in range(n):
        j = slot[_find(parent, k)]
        y = ry[k]
        for x in range(rs[k], re[k] + 1):
            if change[y, x]:
                sums[j, 0] += 1.0
                sums[j, 1] += y
                sums[j, 2] += x
            elif shadow[y, x]:
                sums[j, 3] += 1.0
                sums[j, 4] += y
                sums[j, 5] += x
    return m, sums


def offset_sums(change, shadow):
    """:func:`~.geometry.shadow_offsets`'s per-region sums (regions in OpenCV's label order, the background
    left out): (regions, 6) float64 ``(n_change, sum y, sum x, n_shadow, sum y, sum x)``."""
    change = np.ascontiguousarray(change, np.uint8)
    shadow = np.ascontiguousarray(shadow, np.uint8)
    h, w = change.shape
    runs = h * ((w + 2) // 2)
    ry, rs, re, parent = (np.empty(runs, np.int32) for _ in range(4))
    m, sums = _offset_sums(change, shadow, ry, rs, re, parent, np.empty(h + 1, np.int64))
    return sums[:m]


# ------------------------------------------------------------------------------------------ geometry
@_jit
def _side_split_down(c, ch, out):
    """:func:`~.geometry.shadow_side_split` with the axis pointing down (+y): ``c`` candidates, ``ch`` the
    change that is not candidate; per column the distance ``t`` to the next background pixel at or below and
    ``u`` to the previous non-candidate at or above (the border is a stop just outside)."""
    h, w = c.shape
    t = np.empty(h, np.int32)
    for x in range(w):
        nxt = h
        for y in range(h - 1, -1, -1):
            if not c[y, x] and not ch[y, x]:
                nxt = y
            t[y] = nxt - y
        prv = -1
        for y in range(h):
            if not c[y, x]:
                prv = y
            u = y - prv
            first = y - u
            hit = first >= 0 and ch[min(max(first, 0), h - 1), x]
            out[y, x] = c[y, x] and hit and t[y] < u


def shadow_side_split(candidates, change, axis):
    """:func:`~.geometry.shadow_side_split`, compiled: the same cast-shadow mask."""
    candidates = np.asarray(candidates, bool)
    change = np.asarray(change, bool) & ~candidates
    result = np.zeros(candidates.shape, bool)
    if axis is None or not candidates.any():
        return result
    # only the box around candidates and change (and one pixel of background beyond, or the image border)
    # holds walks that are not background: the same stops, the same distances
    from .pipeline import bounding_box

    box = bounding_box(candidates | change, margin=1)
    turns = _QUARTER_TURNS[axis]
    c = np.ascontiguousarray(np.rot90(candidates[box], turns))
    ch = np.ascontiguousarray(np.rot90(change[box], turns))
    out = np.empty(c.shape, np.bool_)
    _side_split_down(c, ch, out)
    result[box] = np.rot90(out, -turns)
    return result


# ------------------------------------------------------------------------------------------ warm-up
_WARM_LOCK = threading.Lock()
_WARM = {"done": False, "seconds": None}


def warm_up() -> float | None:
    """Compile (first run) or load from the cache (later runs) every kernel once per process, on tiny arrays;
    the seconds it took (None when done before or numba is missing)."""
    if not AVAILABLE:
        return None
    with _WARM_LOCK:
        if _WARM["done"]:
            return None
        t0 = time.perf_counter()
        image = np.full((4, 5, 3), 10.0, np.float32)
        labels = np.zeros((4, 5), np.uint8)
        table = np.ones((3, 16), np.float32)

        class _Table:
            pass

        noise = _Table()
        noise.table, noise._scale = table, 1.0
        noise_sigmas(noise, image, image)
        change_statistic(image, image.copy(), image, 1.0, image.copy(), None, 1.0)
        change_statistic(image, image.copy(), image, 1.0, None, (1.0, image, image), 1.0)
        median_of_unchanged(image, image.copy(), labels)
        gain_samples(image, image, 2.0, 200.0, 2)
        divide_gain(image, np.ones(3, np.float32))
        background_update(image, image.copy(), labels, np.ones(3, np.float32), 0.1, 0.0, image.copy(), image.copy(),
                          0.1)
        background_update(image, image.copy(), labels, None, 0.1, 0.0)
        shadow_side_split(labels == 0, labels != 0, (1, 0))
        size_filter(labels == 0, 9, 9, 0.05)
        offset_sums(labels == 0, labels != 0)
        _WARM["done"] = True
        _WARM["seconds"] = time.perf_counter() - t0
        return _WARM["seconds"]
