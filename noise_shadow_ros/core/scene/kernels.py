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

* :func:`base_variance` -- the change test's noise from the reference (:func:`~.pipeline.comparison_base`:
  its temporal noise from the noise table times ``1 + 1/N``, the shake term from its gradient at the pixel's
  neighbours) for a band of rows (the pipeline refreshes one band per frame);
* :func:`change_statistic` -- the change test of :func:`~.pipeline.classify_scene` (figure 5.11c) in one pass:
  the frame linearised and gain-compensated from its 8-bit codes by a per-frame table
  (:meth:`~.pipeline.VideoPipeline.process`), the comparison's noise (that base plus the background's own
  variance), ``D^2`` and the test: no full-frame noise, gradient or linear temporaries, no gathers;
* :func:`background_update` -- :meth:`~.background.SelfUpdatingBackground.update`'s blend: the drift applied to
  the kept pixels and the running average in one pass, with the per-pixel variance of the background (leaves
  in wind) updated in it;
* :func:`tabulated_sigma` -- the noise sigma of the tested pixels and of the evidence step's box from the
  noise table, in one pass;
* :func:`gain_rows`, :func:`drift_rows` -- the ratios frame / reference on the fixed sub-grid that the global
  gain (:meth:`~.pipeline.VideoPipeline.estimate_gain`) and the background's drift
  (:meth:`~.background.SelfUpdatingBackground._drift_factor`) take their medians of, gathered in one pass
  (no strided grid copies, masks and temporaries);
* :func:`size_filter` -- :func:`~.pipeline.size_filter` (thesis 5.7 and the enclosed-hole fill): components
  from the rows' runs by union-find, areas and border contact per component, no label image;
* :func:`offset_sums` -- :func:`~.geometry.shadow_offsets`' per-region counts and row/column sums (the
  learned shadow direction), from the same row-run components, in OpenCV's label order;
* :func:`shadow_side_split` -- :func:`~.geometry.shadow_side_split`: the two column walks of the rotated masks,
  all columns together row by row, on the box around candidates and change;
* :func:`window_moments`, :func:`window_rejects`, :func:`window_sums`, :func:`binned_median` -- the scene noise
  windows' per-pixel statistics, static test and per-bin sums of the static pixels
  (:class:`~.scene_noise.SceneNoiseEstimator`) in one pass each, and the per-bin medians of the first estimate
  by a counting sort and selection;
* :func:`bilinear_lookup` -- :meth:`~.scene_shadow.SceneShadowModel._lookup` (the learned shadow ratios at the
  tested pixels' colours) in one pass over the rows (float64; numba's ``log`` is numpy's there).

``cache=True`` (the detect kernels' rule: next to this module, else numba's user cache directory);
:func:`warm_up` compiles (or loads) them once per process.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from noise_shadow_ros.core.detect.kernels import AVAILABLE, _components, _find, _jit, resolve_backend

from .geometry import _QUARTER_TURNS

try:
    from numba import njit as _njit
except ImportError:  # pragma: no cover
    _njit = None


def _inline(function):
    """A helper compiled into its callers (numba IR inlining): called per pixel and channel, an out-of-line
    call (the table passed as an array struct) costs more than the look-up itself."""
    if _njit is None:  # pragma: no cover
        return function
    return _njit(inline="always", nogil=True, error_model="numpy")(function)

__all__ = ["AVAILABLE", "resolve_backend", "base_variance", "change_statistic", "background_update",
           "shadow_side_split", "size_filter", "offset_sums", "bilinear_lookup", "window_moments", "window_rejects",
           "binned_median", "gain_rows", "drift_rows", "tabulated_sigma", "window_sums", "grid_copy", "channel_binned_median", "warm_up"]

LABEL_UNCHANGED, LABEL_SHADOW, LABEL_UNKNOWN, LABEL_CHANGE = 0, 50, 170, 255


# ------------------------------------------------------------------------------------------ change test
@_inline
def _reflect(i, n):
    """OpenCV's BORDER_REFLECT (numpy's ``symmetric`` pad): -1 -> 0, -2 -> 1, n -> n - 1, n + 1 -> n - 2."""
    if i < 0:
        i = -i - 1
    elif i >= n:
        i = 2 * n - i - 1
    if i < 0:
        i = 0
    if i > n - 1:
        i = n - 1
    return i


@_jit
def _base_variance_kernel(reference, table, scale, ref_factor, jitter2, has_jitter, c1, c2, r0, r1, out, camera):
    """Rows ``r0:r1`` of the change test's noise from the reference (:func:`~.pipeline.comparison_base`) and of
    the reference's camera noise variance (``camera``): its temporal noise from the table times ``1 + 1/N``,
    plus the shake term ``jitter^2 |grad B|^2`` from its
    gradient (:func:`~.pipeline.gradient`) at the pixel's neighbours, the border reflected."""
    h, w = reference.shape[0], reference.shape[1]
    zero = np.float32(0.0)
    half = np.float32(0.5)
    top = np.float32(table.shape[1] - 1)
    for y in range(r0, r1):
        y1, y_1, y2, y_2 = _reflect(y + 1, h), _reflect(y - 1, h), _reflect(y + 2, h), _reflect(y - 2, h)
        for x in range(w):
            x1, x_1, x2, x_2 = _reflect(x + 1, w), _reflect(x - 1, w), _reflect(x + 2, w), _reflect(x - 2, w)
            for c in range(3):
                k = reference[y, x, c] * scale   # TabulatedNoise.sigma_temporal's index, written out
                k += half
                if k < zero:
                    k = zero
                if k > top:
                    k = top
                sb = table[c, int(k)]
                camera[y, x, c] = sb * sb
                var = (sb * sb) * ref_factor
                if has_jitter:
                    gx = ((reference[y, x1, c] - reference[y, x_1, c]) * c1
                          - (reference[y, x2, c] - reference[y, x_2, c]) * c2)
                    gy = ((reference[y1, x, c] - reference[y_1, x, c]) * c1
                          - (reference[y2, x, c] - reference[y_2, x, c]) * c2)
                    var = var + jitter2 * (gx * gx + gy * gy)
                out[y, x, c] = var


def base_variance(reference, noise, reference_frames, jitter2, rows, out, camera):
    """:func:`_base_variance_kernel` into ``out`` and ``camera`` (H, W, 3) float32 at the rows ``rows`` (a
    slice)."""
    c1, c2 = _GRADIENT
    r0, r1, _ = rows.indices(reference.shape[0])
    _base_variance_kernel(np.ascontiguousarray(reference, np.float32), noise.table, np.float32(noise._scale),
                          np.float32(1.0 + 1.0 / float(reference_frames)), np.float32(jitter2), jitter2 > 0, c1, c2,
                          r0, r1, out, camera)


@_jit
def _change_kernel(encoded, lut, use_lut, image, reference, base, extra, has_extra, eps, bound, linear_out,
                   changed, d2_out, keep_d2):
    """The change test of every pixel in one pass: the frame's linear value (``use_lut``: ``lut[c, code]`` of
    the encoded frame, written to ``linear_out``; else ``image``), its difference from the reference, the noise
    of the comparison (``base`` plus the background's own variance ``extra``), ``D^2`` and the test."""
    h, w = reference.shape[0], reference.shape[1]
    zero = np.float32(0.0)
    for y in range(h):
        for x in range(w):
            d2 = zero
            for c in range(3):
                if use_lut:
                    i = lut[c, encoded[y, x, c]]
                    linear_out[y, x, c] = i
                else:
                    i = image[y, x, c]
                var = base[y, x, c]
                if has_extra:
                    var = var + extra[y, x, c]
                diff = i - reference[y, x, c]
                if var < eps:
                    var = eps
                d2 = d2 + diff * diff / var     # 0 + q0 = q0 exactly: the reference's q0 + q1 + q2
            if keep_d2:
                d2_out[y, x] = d2
            changed[y, x] = d2 > bound


def change_statistic(image, reference, base, reference_variance, bound, encoded=None, lut=None, keep_d2=True):
    """``(d2, changed, linear)`` of :func:`~.pipeline.classify_scene`'s change test in one pass: float32 (H, W, 3)
    ``image`` (or, with ``encoded`` uint8 and ``lut`` (3, codes) float32, the image ``lut[c, encoded]``, returned
    as ``linear``), the ``reference``, ``base`` the comparison's noise from the reference
    (:func:`~.pipeline.comparison_base`), ``reference_variance`` the background's own variance or None;
    ``bound`` the chi-square(3) point. ``d2`` is None unless ``keep_d2``."""
    h, w = reference.shape[:2]
    changed = np.empty((h, w), np.bool_)
    d2 = np.empty((h, w) if keep_d2 else (1, 1), np.float32)
    empty = np.zeros((1, 1, 3), np.float32)
    extra = empty if reference_variance is None else np.ascontiguousarray(reference_variance, np.float32)
    use_lut = encoded is not None
    linear = np.empty((h, w, 3), np.float32) if use_lut else empty
    _change_kernel(encoded if use_lut else np.zeros((1, 1, 3), np.uint8),
                   np.ascontiguousarray(lut, np.float32) if use_lut else np.zeros((3, 256), np.float32), use_lut,
                   empty if use_lut else np.ascontiguousarray(image, np.float32),
                   np.ascontiguousarray(reference, np.float32), np.ascontiguousarray(base, np.float32), extra,
                   reference_variance is not None, np.float32(1e-6), np.float32(bound), linear, changed, d2, keep_d2)
    return (d2 if keep_d2 else None), changed, (linear if use_lut else image)


#: The five-point derivative's weights (8/12, 1/12) as float32 (:func:`~.pipeline.gradient`).
_GRADIENT = (np.float32(8.0 / 12.0), np.float32(1.0 / 12.0))


# ------------------------------------------------------------------------------------------ background
@_jit
def _blend_kernel(frame, background, labels, factor, apply_drift, rate, change_rate, camera, pixel_variance,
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
                    excess = d * d - camera[y, x, c]
                    if excess < zero:     # max(excess, 0); NaN never arises from finite frames
                        excess = zero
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
                      camera_variance=None, variance_rate=0.0):
    """The blend pass (in place on ``background`` and ``pixel_variance``); ``factor`` (3,) float32 the drift
    factor ``1 + rate (drift - 1)`` or None (no drift applied); ``camera_variance`` (H, W, 3) float32 the camera
    noise variance at the background that the variance update subtracts."""
    has_variance = pixel_variance is not None
    empty = np.zeros((1, 1, 3), np.float32)
    _blend_kernel(frame, background, labels, empty[0, 0] if factor is None else factor, factor is not None,
                  np.float32(rate), np.float32(change_rate), camera_variance if has_variance else empty,
                  pixel_variance if has_variance else empty, has_variance, np.float32(variance_rate))


@_jit
def _tabulated_sigma_kernel(values, table, scale, out):
    """``out[k, c]``: the table's sigma at ``values[k, c]`` (:meth:`~.transfer.TabulatedNoise.sigma_temporal`'s
    index, written out as in :func:`_base_variance_kernel`)."""
    zero = np.float32(0.0)
    half = np.float32(0.5)
    top = np.float32(table.shape[1] - 1)
    for k in range(values.shape[0]):
        for c in range(3):
            i = values[k, c] * scale
            i += half
            if i < zero:
                i = zero
            if i > top:
                i = top
            out[k, c] = table[c, int(i)]


def tabulated_sigma(image, noise):
    """The temporal noise sigma (..., 3) float32 of every pixel and channel of ``image`` (..., 3) float32 from a
    :class:`~.transfer.TabulatedNoise` in one pass (the pipeline's ``_noise_sigma``: the same values)."""
    rows = np.ascontiguousarray(image, np.float32).reshape(-1, 3)
    out = np.empty(rows.shape, np.float32)
    _tabulated_sigma_kernel(rows, noise.table, np.float32(noise._scale), out)
    return out.reshape(image.shape)


# ------------------------------------------------------------------------------------------ gain and drift grids
@_jit
def _gain_rows_kernel(encoded, lut, use_lut, image, reference, step, low, high, roi, has_roi, out):
    """The well-exposed pixels of the sub-grid ``[::step, ::step]`` (every channel of the reference above
    ``low`` and below ``high``, inside ``roi``), their ratios frame / reference per channel written as rows
    ``out[c, k]`` in the grid's row-major order; returns their count."""
    h, w = reference.shape[0], reference.shape[1]
    k = 0
    for y in range(0, h, step):
        for x in range(0, w, step):
            r0, r1, r2 = reference[y, x, 0], reference[y, x, 1], reference[y, x, 2]
            if not (r0 > low and r0 < high and r1 > low and r1 < high and r2 > low and r2 < high):
                continue
            if has_roi and not roi[y, x]:
                continue
            for c in range(3):
                i = lut[encoded[y, x, c]] if use_lut else image[y, x, c]
                out[c, k] = i / reference[y, x, c]
            k += 1
    return k


def gain_rows(reference, step, max_value, encoded=None, lut=None, image=None, roi=None):
    """:meth:`~.pipeline.VideoPipeline.estimate_gain`'s ratios ``I / B`` (3, K) float32 of the well-exposed
    pixels of the grid ``[::step, ::step]`` (``reference > 2`` and ``< 0.95 max_value`` in every channel, inside
    ``roi`` if given), in one pass without grid copies: the same values and order as ``channel_rows(linear_grid
    / reference_grid, ok)``. The frame: ``lut[encoded]`` (uint8 codes, a 1-D table) or ``image`` float32."""
    reference = np.ascontiguousarray(reference, np.float32)
    h, w = reference.shape[:2]
    out = np.empty((3, len(range(0, h, step)) * len(range(0, w, step))), np.float32)
    use_lut = encoded is not None
    empty = np.zeros((1, 1, 3), np.float32)
    count = _gain_rows_kernel(np.ascontiguousarray(encoded) if use_lut else np.zeros((1, 1, 3), np.uint8),
                              np.ascontiguousarray(lut, np.float32) if use_lut else np.zeros(256, np.float32),
                              use_lut, empty if use_lut else np.ascontiguousarray(image, np.float32), reference,
                              int(step), np.float32(2.0), np.float32(0.95 * max_value),
                              np.zeros((1, 1), np.bool_) if roi is None else np.ascontiguousarray(roi, np.bool_),
                              roi is not None, out)
    return out[:, :count]


@_jit
def _drift_rows_kernel(frame, background, labels, step, floor, out):
    """The unchanged pixels of the sub-grid ``[::step, ::step]``: their ratios ``frame / max(background,
    floor)`` as rows ``out[c, k]`` in the grid's row-major order; returns their count."""
    h, w = labels.shape
    k = 0
    for y in range(0, h, step):
        for x in range(0, w, step):
            if labels[y, x] != 0:
                continue
            for c in range(3):
                b = background[y, x, c]
                if b < floor:      # np.maximum(b, floor) (a NaN stays NaN, as there)
                    b = floor
                out[c, k] = frame[y, x, c] / b
            k += 1
    return k


def drift_rows(frame, background, labels, step):
    """:meth:`~.background.SelfUpdatingBackground._drift_factor`'s ratios (3, K) float32 of the unchanged pixels
    of the grid ``[::step, ::step]`` (labels 0), in one pass: the same values and order as ``channel_rows(
    frame_grid / np.maximum(background_grid, 1e-3), unchanged_grid)``."""
    h, w = labels.shape
    out = np.empty((3, len(range(0, h, step)) * len(range(0, w, step))), np.float32)
    count = _drift_rows_kernel(np.ascontiguousarray(frame, np.float32), np.ascontiguousarray(background, np.float32),
                               np.ascontiguousarray(labels, np.uint8), int(step), np.float32(1e-3), out)
    return out[:, :count]


# ------------------------------------------------------------------------------------------ size filter
def size_filter(change, blob_area: int = 9, hole_area: int = 9, enclosed_fraction: float = 0.0):
    """:func:`~.pipeline.size_filter`, compiled: the same mask. The small blobs go first, by union-find over the
    changed pixels' sorted indices alone (:func:`~noise_shadow_ros.core.detect.kernels.small_blob_keep`); the
    holes are then filled on the box around what is left, widened by two pixels of background (every hole lies
    inside it; the background around it is one component touching the box's border, of at least 16 px, as the
    scene beyond it touches the image's border), by components of the rows' runs (no label image)."""
    from noise_shadow_ros.core.detect.kernels import small_blob_keep

    change = np.asarray(change, bool)
    h, w = change.shape
    if enclosed_fraction > 0:
        hole_area = max(hole_area, int(enclosed_fraction * change.size))
    index = np.flatnonzero(change.ravel())
    if blob_area > 0 and index.size:
        index = index[small_blob_keep(index, w, int(blob_area), 8)]
    out = np.zeros((h, w), bool)
    if index.size == 0:
        if 0 < h * w < min(hole_area, 9):    # the whole (tiny) image: one border hole of fewer than 9 px
            out[:] = True
        return out
    rows, cols = index // w, index % w
    y0, y1 = max(0, int(rows.min()) - 2), min(h, int(rows.max()) + 3)
    x0, x1 = max(0, int(cols.min()) - 2), min(w, int(cols.max()) + 3)
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    mask.ravel()[(rows - y0) * (x1 - x0) + (cols - x0)] = 1
    if hole_area > 0:
        ch, cw = mask.shape
        runs = ch * ((cw + 2) // 2)
        ry, rs, re, parent = (np.empty(runs, np.int32) for _ in range(4))
        area = np.empty(runs, np.int64)
        border = np.empty(runs, np.bool_)
        _hole_fill_kernel(mask, int(hole_area), ry, rs, re, parent, np.empty(ch + 1, np.int64), area, border)
    out[y0:y1, x0:x1] = mask.astype(bool)
    return out


@_jit
def _hole_fill_kernel(mask, hole_area, ry, rs, re, parent, row_start, area, border):
    """The hole pass of the size filter (thesis 5.7's holes, the enclosed holes) on a box of the image: a
    4-connected component of the
    background touches the border when it reaches any side of the box (the box's sides are the image's border
    or lie in the background around the mask, which reaches it); holes of fewer than ``hole_area`` px that do
    not touch it, and of fewer than 9 that do, are filled."""
    h, w = mask.shape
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


# ------------------------------------------------------------------------------------------ shadow offsets
@_jit
def _region_slots(parent, ry, rs, n, w):
    """The regions of ``n`` union-found runs (row ``ry``, first column ``rs``) in OpenCV's label order (by their
    first 2x2 block in block raster order): (regions, each root run's slot)."""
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
    return m, slot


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
    m, slot = _region_slots(parent, ry, rs, n, w)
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
    ``u`` to the previous non-candidate at or above (the border is a stop just outside). The columns are walked
    together, row by row (the arrays are row-major), each column's walk state in a row of its own."""
    h, w = c.shape
    t = np.empty((h, w), np.int32)
    nxt = np.full(w, h, np.int64)
    for y in range(h - 1, -1, -1):
        for x in range(w):
            if not c[y, x] and not ch[y, x]:
                nxt[x] = y
            t[y, x] = nxt[x] - y
    prv = np.full(w, -1, np.int64)
    for y in range(h):
        for x in range(w):
            if not c[y, x]:
                prv[x] = y
            u = y - prv[x]
            first = prv[x]                  # y - u
            hit = first >= 0 and ch[first, x]
            out[y, x] = c[y, x] and hit and t[y, x] < u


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


# ------------------------------------------------------------------------------------------ scene noise windows
@_jit
def _window_moments_kernel(stack, t, tt, max_value, bins, mean, var, slope, drift, bin_index, top, r0, r1):
    """Rows ``r0:r1`` of :func:`window_moments`."""
    n = stack.shape[0]
    half = n // 2
    w, nc = stack.shape[2], stack.shape[3]
    fn, fn1, fh = np.float32(n), np.float32(n - 1), np.float32(half)
    scale = np.float32(bins) / np.float32(max_value)
    for y in range(r0, r1):
        for x in range(w):
            for c in range(nc):
                s = np.float32(0.0)
                a = np.float32(0.0)
                b = np.float32(0.0)
                sl = np.float32(0.0)
                mx = np.float32(stack[0, y, x, c])
                for k in range(n):
                    v = np.float32(stack[k, y, x, c])
                    s += v
                    sl += t[k] * v
                    if k < half:
                        a += v
                    if k >= n - half:
                        b += v
                    if v > mx:
                        mx = v
                m = s / fn
                q = np.float32(0.0)
                for k in range(n):
                    d = np.float32(stack[k, y, x, c]) - m
                    q += d * d
                mean[y, x, c] = m
                var[y, x, c] = q / fn1
                slope[y, x, c] = abs(sl) / tt
                drift[y, x, c] = abs(a / fh - b / fh)
                i = int(m * scale)
                if i < 0:
                    i = 0
                if i > bins - 1:
                    i = bins - 1
                bin_index[y, x, c] = i
                top[y, x, c] = mx


def window_moments(stack, t, max_value, bins, parts: int = 1):
    """:class:`~.scene_noise.SceneNoiseEstimator`'s per-pixel window statistics in one pass over a window
    ``(n, H, W, C)`` (8/16-bit or float32): mean, variance (ddof 1), the least-squares slope ``|sum t x| /
    sum t^2`` (``t`` centred frame times), the drift between the two halves' means, the value bin of the mean and
    the largest value, each summed frame by frame in float32.

    ``parts > 1``: a generator that computes the rows in that many bands, yielding after each but the last,
    and returns the arrays (``StopIteration.value``; ``yield from`` gives them): the amortised estimator
    spreads the pass over that many frames (each pixel's arithmetic is the same)."""
    steps = _window_moments_steps(stack, t, max_value, bins, parts)
    if parts > 1:
        return steps
    try:
        while True:
            next(steps)
    except StopIteration as done:
        return done.value


def _window_moments_steps(stack, t, max_value, bins, parts):
    stack = np.ascontiguousarray(stack)
    shape = stack.shape[1:]
    out = [np.empty(shape, np.float32) for _ in range(4)]
    bin_index = np.empty(shape, np.int64)
    top = np.empty(shape, np.float32)
    t = np.ascontiguousarray(t, np.float32)
    h = shape[0]
    band = -(-h // max(1, int(parts)))
    for r0 in range(0, h, band):
        if r0:
            yield
        _window_moments_kernel(stack, t, np.float32(np.sum(t * t)), float(max_value), int(bins), *out, bin_index,
                               top, r0, min(h, r0 + band))
    return (*out, bin_index, top)


@_jit
def _window_rejects_kernel(mean, var, slope, drift, bin_index, top, first, reject, half, tt, max_value, bad):
    h, w, nc = mean.shape
    for y in range(h):
        for x in range(w):
            any_bad = False
            for c in range(nc):
                e = max(first[c, bin_index[y, x, c]], 1e-6)
                if (var[y, x, c] > reject * e or drift[y, x, c] > 3.3 * np.sqrt(e * (2.0 / half))
                        or slope[y, x, c] > 3.3 * np.sqrt(e / tt) or mean[y, x, c] < 0.5
                        or top[y, x, c] >= max_value):
                    any_bad = True
            bad[y, x] = 1 if any_bad else 0


def window_rejects(mean, var, slope, drift, bin_index, top, first, reject, half, tt, max_value):
    """The window's non-static pixels (H, W) uint8 before the dilation: in any channel the variance above the
    rejection point of the first noise estimate ``first`` (C, bins) at its bin, the drift or the slope beyond
    3.3 standard errors, black or saturated."""
    bad = np.empty(mean.shape[:2], np.uint8)
    _window_rejects_kernel(mean, var, slope, drift, bin_index, top, np.ascontiguousarray(first, np.float64),
                           float(reject), int(half), float(tt), float(max_value), bad)
    return bad


@_jit
def _grid_copy_kernel(frame, step, out):
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            for c in range(out.shape[2]):
                out[y, x, c] = frame[y * step, x * step, c]


def grid_copy(frame, step):
    """``frame[::step, ::step].copy()`` (H, W, C) of an 8/16-bit frame in one compiled pass (numpy copies the
    strided view element by element with its generic strided loop, several times slower)."""
    h, w = frame.shape[:2]
    out = np.empty((len(range(0, h, step)), len(range(0, w, step))) + frame.shape[2:], frame.dtype)
    _grid_copy_kernel(frame, int(step), out)
    return out


@_jit
def _window_sums_kernel(bin_index, var, mean, static, w, s, m):
    h, wd, nc = bin_index.shape
    for y in range(h):
        for x in range(wd):
            if not static[y, x]:
                continue
            for c in range(nc):
                b = bin_index[y, x, c]
                w[c, b] += 1.0
                s[c, b] += np.float64(var[y, x, c])
                m[c, b] += np.float64(mean[y, x, c])


def window_sums(bin_index, var, mean, static, bins):
    """Per channel and value bin (C, bins) float64: the number of ``static`` pixels, and the sums of their
    variances and means (:class:`~.scene_noise.SceneNoiseEstimator`'s per-window accumulation), in one pass
    over the pixels in row-major order: the same values as ``np.bincount`` of the static pixels (which sums in
    float64 in that order)."""
    nc = bin_index.shape[2]
    w, s, m = (np.zeros((nc, int(bins)), np.float64) for _ in range(3))
    _window_sums_kernel(np.ascontiguousarray(bin_index, np.int64), np.ascontiguousarray(var, np.float32),
                        np.ascontiguousarray(mean, np.float32), np.ascontiguousarray(static, np.bool_), w, s, m)
    return w, s, m


@_jit
def _binned_median_kernel(index, values, bins, out, counts):
    """Per bin, the median of its values (NaN for an empty bin): the values grouped by bin (a counting sort),
    the mean of each group's two middle values, found by selection (one partition at the upper middle, the
    lower middle as the largest value below it: the same order statistics as a sort gives, in linear instead
    of ``n log n`` time; a third of the sort's time on a 320x240 window)."""
    counts[:] = 0
    for k in range(index.shape[0]):
        counts[index[k]] += 1
    starts = np.zeros(bins + 1, np.int64)
    for b in range(bins):
        starts[b + 1] = starts[b] + counts[b]
    fill = starts[:bins].copy()
    grouped = np.empty(values.shape[0], values.dtype)
    for k in range(index.shape[0]):
        b = index[k]
        grouped[fill[b]] = values[k]
        fill[b] += 1
    half = values.dtype.type(0.5)
    for b in range(bins):
        n = counts[b]
        if n == 0:
            out[b] = np.nan
            continue
        upper = n // 2
        part = np.partition(grouped[starts[b]:starts[b + 1]], upper)
        lower = part[upper]
        if n % 2 == 0:       # the lower middle: the largest of the values partitioned below the upper one
            lower = part[0]
            for j in range(1, upper):
                if part[j] > lower:
                    lower = part[j]
        out[b] = half * (lower + part[upper])


def binned_median(index, values, bins):
    """:func:`~.scene_noise._binned_median` compiled: the same medians (float64 (bins,))."""
    out = np.empty(int(bins), np.float64)
    _binned_median_kernel(np.ascontiguousarray(index, np.int64), np.ascontiguousarray(values), int(bins), out,
                          np.empty(int(bins), np.int64))
    return out


@_jit
def _channel_median_kernel(bin_index, values, c, bins, out, counts):
    h, w = bin_index.shape[0], bin_index.shape[1]
    index = np.empty(h * w, np.int64)
    flat = np.empty(h * w, values.dtype)
    k = 0
    for y in range(h):
        for x in range(w):
            index[k] = bin_index[y, x, c]
            flat[k] = values[y, x, c]
            k += 1
    _binned_median_kernel(index, flat, bins, out, counts)


def channel_binned_median(bin_index, values, c, bins):
    """``(medians, counts)`` per bin of channel ``c`` of (H, W, C) arrays: :func:`binned_median` of
    ``bin_index[..., c].ravel()``, ``values[..., c].ravel()`` and their ``np.bincount``, without the strided
    copies (the scene noise window's first estimate, one channel a step)."""
    out = np.empty(int(bins), np.float64)
    counts = np.empty(int(bins), np.int64)
    _channel_median_kernel(np.ascontiguousarray(bin_index, np.int64), np.ascontiguousarray(values), int(c),
                           int(bins), out, counts)
    return out, counts


# ------------------------------------------------------------------------------------------ shadow model
@_jit
def _bilinear_kernel(lit, table, grid, extent, eps, out):
    """:meth:`~.scene_shadow.SceneShadowModel._lookup` per row, with its float64 operations in its order."""
    span = 2 * extent
    top = grid - 1
    for k in range(lit.shape[0]):
        g = max(lit[k, 1], eps)
        u = np.log(max(lit[k, 0], eps) / g)
        v = np.log(max(lit[k, 2], eps) / g)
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
        for c in range(table.shape[1]):
            out[k, c] = (w00 * table[u0 * grid + v0, c] + w10 * table[u1 * grid + v0, c]
                         + w01 * table[u0 * grid + v1, c] + w11 * table[u1 * grid + v1, c])


def bilinear_lookup(lit_rgb, table, grid, extent, eps):
    """:meth:`~.scene_shadow.SceneShadowModel._lookup` (bilinear interpolation of a per-bin table (nb, C) at the
    colours ``lit_rgb`` (..., 3)), compiled: one pass over the rows, the same float64 values."""
    lit = np.ascontiguousarray(lit_rgb, np.float64)
    shape = lit.shape
    flat = lit.reshape(-1, 3)
    table = np.ascontiguousarray(table, np.float64)
    out = np.empty((flat.shape[0], table.shape[1]), np.float64)
    _bilinear_kernel(flat, table, int(grid), float(extent), float(eps), out)
    return out.reshape(shape[:-1] + (table.shape[1],))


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
        codes = np.zeros((4, 5, 3), np.uint8)
        lut = np.ones((3, 256), np.float32)
        base = np.empty_like(image)
        for extra, jitter in ((image.copy(), 0.0), (None, 1.0)):
            base_variance(image, noise, 1.0, jitter, slice(0, 4), base, np.empty_like(image))
            change_statistic(image, image.copy(), base, extra, 1.0)
            change_statistic(None, image.copy(), base, extra, 1.0, codes, lut, keep_d2=False)
        background_update(image, image.copy(), labels, np.ones(3, np.float32), 0.1, 0.0, image.copy(), image.copy(),
                          0.1)
        background_update(image, image.copy(), labels, None, 0.1, 0.0)
        gain_rows(image, 1, 255.0, encoded=codes, lut=np.ones(256, np.float32))
        gain_rows(image, 2, 255.0, image=image, roi=labels == 0)
        drift_rows(image, image, labels, 1)
        tabulated_sigma(image, noise)
        shadow_side_split(labels == 0, labels != 0, (1, 0))
        size_filter(labels == 0, 9, 9, 0.05)
        size_filter(labels != 0, 9, 9, 0.05)
        offset_sums(labels == 0, labels != 0)
        bilinear_lookup(np.ones((2, 3)), np.ones((4, 3)), 2, 1.2, 1e-6)
        for dtype in (np.uint8, np.uint16, np.float32):
            moments = window_moments(np.ones((4, 2, 2, 3), dtype), np.arange(4, dtype=np.float32) - 1.5, 255.0, 8)
            window_rejects(*moments, np.ones((3, 8)), 2.0, 2, 5.0, 255.0)
            window_sums(moments[4], moments[1], moments[0], np.ones((2, 2), bool), 8)
            if dtype != np.float32:
                grid_copy(np.ones((4, 5, 3), dtype), 2)
        binned_median(np.zeros(3, np.int64), np.ones(3, np.float32), 2)
        channel_binned_median(np.zeros((2, 2, 3), np.int64), np.ones((2, 2, 3), np.float32), 1, 2)
        _WARM["done"] = True
        _WARM["seconds"] = time.perf_counter() - t0
        return _WARM["seconds"]
