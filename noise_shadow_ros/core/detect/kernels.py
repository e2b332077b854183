"""Compiled kernels (numba) for the per-frame hot paths of detection: one fused pass each, single-threaded.

The numpy/OpenCV code in :mod:`.change`, :mod:`.classifiers` and :mod:`.postfilter` is the reference
implementation; every kernel here makes the SAME decisions bit for bit (``test/test_detect_kernels.py``):
each float32 quantity is computed with the same operations in the same order as the numpy code (numpy's
float32 arithmetic is elementwise IEEE, so a scalar loop that repeats its order reproduces it exactly; no
``fastmath``, no reassociation). What the kernels gain is the memory traffic: the reference code makes a
full-size temporary per operation, the kernels touch each pixel once.

* :func:`changed_outside` -- the change test (figure 5.11c) on an integer image: after ``cv2.inRange``
  against the integer "surely unchanged" cube (SIMD, 1.5 ms at 1080p), one branch-free pass collects the
  pixels outside it and ``D^2`` is computed for those only; undecidable pixels are dropped; the changed
  flat indices go into a preallocated buffer.
* :func:`changed_full` -- the same test on a float image (``D^2`` or the largest ``|z|`` on every pixel),
  ``1 / sigma`` read from the per-DN table at each reference pixel's noise index.
* :func:`small_blob_keep` -- which changed pixels survive the 9 px blob rule: connected components by
  union-find over the sorted changed indices alone (no frame-size label image).
* :func:`shadow_likelihood_classify` -- :class:`~.classifiers.ShadowLikelihood`: the darker test, then,
  for the darker pixels only, the one-parameter fit of :func:`~.classifiers.shadow_fit` and the
  demosaic-mixing retest of :meth:`~.classifiers.ShadowLikelihood._mixing_retest`, with the 3x3 share range
  read from two code images.
* :func:`noise_limited_classify` -- :class:`~.classifiers.NoiseLimited`: the look-up of figure 5.3 and the
  darker test, in one pass over the changed pixels.
* :func:`scatter_outputs` -- labels, masks and the shadow-free image (4.20) from the indices.

``cache=True``: compiled code is cached next to this module (``__pycache__``), or, where that directory is
not writable, in numba's user cache directory (``NUMBA_CACHE_DIR`` overrides both). :func:`warm_up` compiles
(or loads) every kernel for ``uint8``, ``uint16`` and ``float32`` images once per process.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from .common import LABEL_CHANGE, LABEL_SHADOW, LABEL_UNKNOWN

try:
    from llvmlite import ir
    from numba import njit, types
    from numba.core import cgutils
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover - numba is an install requirement; the numpy path still works without it
    njit = None

__all__ = ["AVAILABLE", "BACKENDS", "resolve_backend", "changed_outside", "changed_full", "small_blob_keep",
           "shadow_likelihood_classify", "noise_limited_classify", "scatter_outputs", "blob_points",
           "shadow_line_rows", "warm_up"]

AVAILABLE = njit is not None
BACKENDS = ("numba", "numpy")


def resolve_backend(backend: str | None) -> str:
    """``"numba"`` (compiled kernels) or ``"numpy"`` (the reference implementation); ``None`` or ``"auto"``:
    numba when it is installed."""
    if backend is None or backend == "auto":
        return "numba" if AVAILABLE else "numpy"
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)} or 'auto', got {backend!r}")
    if backend == "numba" and not AVAILABLE:
        raise ValueError("backend 'numba' requested but numba is not installed (pip install numba)")
    return backend


def _jit(function):
    if njit is None:  # pragma: no cover
        return function
    # error_model="numpy": x / 0 is inf or nan, as in numpy, not ZeroDivisionError
    return njit(cache=True, nogil=True, error_model="numpy")(function)


if njit is not None:
    @intrinsic
    def _prefetch_row(typingctx, array, row):
        """Software prefetch (``llvm.prefetch``, read, keep in all levels) of row ``row`` of a 2-D array: the
        gathers below are latency-bound, and a loop body of 16 loads keeps too few misses in flight alone."""

        def codegen(context, builder, signature, args):
            array_type = signature.args[0]
            view = context.make_array(array_type)(context, builder, args[0])
            stride = cgutils.unpack_tuple(builder, view.strides)[0]
            address = builder.add(builder.ptrtoint(view.data, ir.IntType(64)), builder.mul(args[1], stride))
            pointer = builder.inttoptr(address, ir.IntType(8).as_pointer())
            i32 = ir.IntType(32)
            function = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), [ir.IntType(8).as_pointer(), i32, i32, i32]),
                "llvm.prefetch.p0")
            builder.call(function, [pointer, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
            return context.get_dummy_value()

        return types.void(array, types.intp), codegen

_AHEAD = 16  # pixels prefetched ahead of the gather (measured: 2.8 -> 1.2 ms for 70k rows at 720p)
_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F255 = np.float32(255.0)
_INV255 = np.float32(1.0 / 255.0)
_EPS_SLOPE = np.float32(1e-6)
_EPS_WEIGHT = np.float32(1e-20)
_EPS_INFO = np.float32(1e-12)
_GATHER = 1024  # pixels gathered per block before they are computed (the block stays in L1/L2)


# ------------------------------------------------------------------------------------------ change test
@_jit
def changed_outside(inside, comparison, rows, bound, chi_square, valid, out):
    """Change test of an integer image given ``inside`` (P,) uint8, non-zero where the comparison lies in
    its integer "surely unchanged" cube (``cv2.inRange`` against :meth:`.ChangeReference.cube`);
    ``comparison`` pixel-major ``(P, 3)``, ``rows`` (P, 6) float32 the reference and ``1 / sigma``
    (:meth:`.ChangeReference.rows`), ``valid`` bool (P,) or empty for "all decidable".

    ``chi_square``: outside the cube ``D^2 = sum_c ((C_c - R_c) / sigma_c)^2`` (float32, channel order as
    :func:`.change.changed_indices`) is compared with ``bound``; else (``"any_channel"``, cube at ``k``)
    outside the cube is changed. Writes the changed, decidable flat indices (ascending) into ``out``;
    returns ``(count, outside)``, ``outside`` the number of pixels outside the cube (all of them, decidable
    or not: the reference code's rule for falling back to the full computation)."""
    # pass 1, branch-free: the pixels outside the cube (8 pixels at a time skipped while all inside)
    n = 0
    pixels = inside.shape[0]
    words = pixels // 8
    for w in range(words):
        base = w * 8
        if (inside[base] & inside[base + 1] & inside[base + 2] & inside[base + 3] & inside[base + 4]
                & inside[base + 5] & inside[base + 6] & inside[base + 7]) == 255:
            continue
        for p in range(base, base + 8):
            out[n] = p
            n += inside[p] == 0
    for p in range(words * 8, pixels):
        out[n] = p
        n += inside[p] == 0
    outside = n
    if not chi_square and valid.shape[0] == 0:
        return n, outside
    # pass 2: decidable, and D^2 above the bound; the flags first (independent iterations: the cache
    # misses of many candidates overlap), then the compaction
    keep = np.empty(n, dtype=np.bool_)
    check_valid = valid.shape[0] > 0
    for i in range(n):
        if i + _AHEAD < n:
            _prefetch_row(rows, out[i + _AHEAD])
        p = out[i]
        flag = True
        if chi_square:
            z0 = (np.float32(comparison[p, 0]) - rows[p, 0]) * rows[p, 3]
            z1 = (np.float32(comparison[p, 1]) - rows[p, 1]) * rows[p, 4]
            z2 = (np.float32(comparison[p, 2]) - rows[p, 2]) * rows[p, 5]
            flag = z0 * z0 + z1 * z1 + z2 * z2 > bound
        if check_valid:
            flag = flag & valid[p]
        keep[i] = flag
    count = 0
    for i in range(n):
        out[count] = out[i]
        count += keep[i]
    return count, outside


@_jit
def changed_full(comparison, reference, level, table, bound, chi_square, valid, out):
    """Change test computed on every pixel (float images, or integer ones when most pixels lie outside the
    cube): ``D^2 > bound`` (``chi_square``) or ``max_c |z_c| > bound`` (``"any_channel"``, ``bound = k``),
    ``z_c = (C_c - R_c) / sigma_c`` in float32, with ``1 / sigma`` read from the per-DN ``table`` (3, size)
    at ``level`` (P, 3), the reference's noise index (:attr:`.change.ChangeReference.level`, uint8 or uint16):
    the same values as the per-pixel array with a third of its memory traffic. Writes the changed, decidable
    flat indices into ``out`` and returns their count."""
    count = 0
    check_valid = valid.shape[0] > 0
    for p in range(comparison.shape[0]):
        if check_valid and not valid[p]:
            continue
        z0 = (np.float32(comparison[p, 0]) - reference[p, 0]) * table[0, level[p, 0]]
        z1 = (np.float32(comparison[p, 1]) - reference[p, 1]) * table[1, level[p, 1]]
        z2 = (np.float32(comparison[p, 2]) - reference[p, 2]) * table[2, level[p, 2]]
        if chi_square:
            changed = z0 * z0 + z1 * z1 + z2 * z2 > bound
        else:
            changed = (abs(z0) > bound) | (abs(z1) > bound) | (abs(z2) > bound)
        out[count] = p
        count += changed
    return count


# ------------------------------------------------------------------------------------------ blob rule
@_jit
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@_jit
def small_blob_keep(index, width, max_area, connectivity):
    """For the ascending flat ``index`` of a mask of ``width`` columns: True where the pixel's connected
    component (``connectivity`` 8 or 4) has more than ``max_area`` pixels. Union-find over the mask's
    horizontal runs, each row's runs merged with the row above's by two pointers (the indices are sorted)."""
    m = index.shape[0]
    run_of = np.empty(m, dtype=np.int64)
    start = np.empty(m, dtype=np.int64)  # column of each run's first pixel
    stop = np.empty(m, dtype=np.int64)  # column of its last pixel
    row = np.empty(m, dtype=np.int64)
    runs = 0
    for i in range(m):
        p = index[i]
        y = p // width
        x = p - y * width
        if runs > 0 and row[runs - 1] == y and stop[runs - 1] == x - 1:
            stop[runs - 1] = x
        else:
            start[runs] = x
            stop[runs] = x
            row[runs] = y
            runs += 1
        run_of[i] = runs - 1
    parent = np.arange(runs)
    reach = 1 if connectivity == 8 else 0
    above = 0  # first run of the row above that may still touch the current row's runs
    for r in range(runs):
        y = row[r]
        while above < r and row[above] < y - 1:
            above += 1
        while above < r and row[above] == y - 1 and stop[above] < start[r] - reach:
            above += 1
        j = above
        while j < r and row[j] == y - 1 and start[j] <= stop[r] + reach:
            a = _root(parent, r)
            b = _root(parent, j)
            if a != b:
                parent[max(a, b)] = min(a, b)
            j += 1
    size = np.zeros(runs, dtype=np.int64)
    for r in range(runs):
        root = _root(parent, r)
        parent[r] = root
        size[root] += stop[r] - start[r] + 1
    keep = np.empty(m, dtype=np.bool_)
    for i in range(m):
        keep[i] = size[parent[run_of[i]]] > max_area
    return keep


@_jit
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@_jit
def _components(mask, invert, eight, ry, rs, re, parent, row_start):
    """Connected components of ``mask != 0`` (``invert``: of ``mask == 0``) by runs: each row's runs
    ``[rs, re]`` (inclusive), runs of adjacent rows joined when they touch (``eight``: diagonally too) by
    union-find. Returns the number of runs; ``parent`` leads each run to its component's root run."""
    h, w = mask.shape
    n = 0
    for y in range(h):
        row_start[y] = n
        x = 0
        while x < w:
            if (mask[y, x] != 0) != invert:
                start = x
                while x < w and (mask[y, x] != 0) != invert:
                    x += 1
                ry[n] = y
                rs[n] = start
                re[n] = x - 1
                parent[n] = n
                n += 1
            else:
                x += 1
    row_start[h] = n
    ext = 1 if eight else 0
    for y in range(1, h):
        i, i_end = row_start[y - 1], row_start[y]
        j, j_end = row_start[y], row_start[y + 1]
        while i < i_end and j < j_end:
            if rs[i] <= re[j] + ext and rs[j] <= re[i] + ext:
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
    return n


@_jit
def _blob_points(mask, min_area, ry, rs, re, parent, row_start, area, slot):
    """The pixels ``(x, y)`` of every 8-connected component of ``mask`` with at least ``min_area`` px, grouped by
    component (components in the order of their first pixel in raster order, pixels in raster order within
    one): returns (points (P, 2) int32, offsets (m + 1,))."""
    n = _components(mask, False, True, ry, rs, re, parent, row_start)
    for k in range(n):
        area[k] = 0
    for k in range(n):
        area[_find(parent, k)] += re[k] - rs[k] + 1
    m = 0
    total = 0
    for k in range(n):
        slot[k] = -1
        if parent[k] == k and area[k] >= min_area:    # a root is its component's first run
            slot[k] = m
            m += 1
            total += area[k]
    offsets = np.zeros(m + 1, np.int64)
    for k in range(n):
        if parent[k] == k and slot[k] >= 0:
            offsets[slot[k] + 1] = area[k]
    for j in range(m):
        offsets[j + 1] += offsets[j]
    fill = offsets[:m].copy()
    points = np.empty((total, 2), np.int32)
    for k in range(n):
        j = slot[_find(parent, k)]
        if j < 0:
            continue
        for x in range(rs[k], re[k] + 1):
            points[fill[j], 0] = x
            points[fill[j], 1] = ry[k]
            fill[j] += 1
    return points, offsets


def blob_points(mask, min_area):
    """:func:`_blob_points` of a (H, W) mask: the pixels of its components of at least ``min_area`` px, as
    ``cv2.connectedComponentsWithStats`` (8-connected) and a raster-order ``np.nonzero`` per component give them,
    found from the rows' runs (no label image)."""
    mask = np.ascontiguousarray(mask, np.uint8)
    h, w = mask.shape
    runs = h * ((w + 2) // 2)
    ry, rs, re, parent = (np.empty(runs, np.int32) for _ in range(4))
    return _blob_points(mask, int(min_area), ry, rs, re, parent, np.empty(h + 1, np.int64), np.empty(runs, np.int64),
                        np.empty(runs, np.int64))


# ------------------------------------------------------------------------------------------ shadow line (rows)
@_jit
def _shadow_line_kernel(i, b, r, e, vi, vb, bound, occlusion, is_shadow, occluded, n_out, chi_out):
    """:func:`~.steps.shadow_line_test` (and :func:`~.steps.below_umbra`) per row, with their float64
    operations in their order."""
    for k in range(i.shape[0]):
        num = 0.0
        den = 0.0
        for c in range(3):
            base = b[k, c] * r[k, c]
            slope = b[k, c] * (1.0 - r[k, c])
            be = base * e[k, c]
            var = vi[k, c] + vb[k, c] * r[k, c] * r[k, c] + be * be
            w = 1.0 / max(var, 1e-9)
            if c == 0:
                num = w * (i[k, c] - base) * slope
                den = w * slope * slope
            else:
                num = num + w * (i[k, c] - base) * slope
                den = den + w * slope * slope
        n = num / max(den, 1e-12)
        n = min(max(n, 0.0), 1.0)
        chi = 0.0
        for c in range(3):
            base = b[k, c] * r[k, c]
            slope = b[k, c] * (1.0 - r[k, c])
            be = base * e[k, c]
            w = 1.0 / max(vi[k, c] + vb[k, c] * r[k, c] * r[k, c] + be * be, 1e-9)
            resid = i[k, c] - base - n * slope
            q = resid * resid * w
            chi = q if c == 0 else chi + q
        n_out[k] = n
        chi_out[k] = chi
        shadow = chi <= bound and i[k, 1] < b[k, 1]
        deep = False
        if occlusion and not shadow and n <= 0.0:
            num = 0.0
            den = 0.0
            for c in range(3):
                base = b[k, c] * r[k, c]
                be = base * e[k, c]
                w = 1.0 / max(vi[k, c] + vb[k, c] * r[k, c] * r[k, c] + be * be, 1e-9)
                if c == 0:
                    num = w * i[k, c] * base
                    den = w * base * base
                else:
                    num = num + w * i[k, c] * base
                    den = den + w * base * base
            a = num / max(den, 1e-12)
            a = min(max(a, 0.0), 1.0)
            chi_a = 0.0
            for c in range(3):
                base = b[k, c] * r[k, c]
                resid = i[k, c] - a * base
                ar = a * r[k, c]
                abe = a * base * e[k, c]
                variance = vi[k, c] + vb[k, c] * (ar * ar) + abe * abe
                q = resid * resid / max(variance, 1e-9)
                chi_a = q if c == 0 else chi_a + q
            deep = chi_a <= bound
        occluded[k] = deep
        is_shadow[k] = shadow or deep


def shadow_line_rows(image, reference, ratio, ratio_error, image_variance, reference_variance, bound, occlusion):
    """:func:`~.steps.shadow_line_test` compiled: ``(is_shadow, occluded, n, chi2)`` of rows (K, 3) float64."""
    k = image.shape[0]
    is_shadow, occluded = np.empty(k, np.bool_), np.empty(k, np.bool_)
    n, chi2 = np.empty(k, np.float64), np.empty(k, np.float64)
    args = [np.ascontiguousarray(a, np.float64) for a in (image, reference, ratio, ratio_error, image_variance,
                                                          reference_variance)]
    _shadow_line_kernel(*args, float(bound), bool(occlusion), is_shadow, occluded, n, chi2)
    return is_shadow, occluded, n, chi2


# ------------------------------------------------------------------------------------------ shadow_likelihood
@_jit
def _clip01(n):
    # np.clip(n, 0, 1), branch-free (vectorises); NaN stays NaN as in numpy
    clipped = min(max(n, _F0), _F1)
    return n if n != n else clipped


@_jit
def _shadow_fit_block(block, raw, offset, iterations, size, ca, fit, d2):
    """:func:`~.classifiers.shadow_fit` on a gathered block (columns = pixels, rows = the pack's quantities):
    straight-line float32 code in the reference's operation order, which LLVM turns into SIMD (8 pixels an
    instruction)."""
    for q in range(size):
        ca0 = (raw[0, q] - offset[0]) - block[0, q]
        ca1 = (raw[1, q] - offset[1]) - block[1, q]
        ca2 = (raw[2, q] - offset[2]) - block[2, q]
        ca[0, q] = ca0
        ca[1, q] = ca1
        ca[2, q] = ca2
        b0 = block[3, q]
        b1 = block[4, q]
        b2 = block[5, q]
        fit[q] = _clip01((ca0 + ca1 + ca2) / max(b0 + b1 + b2, _EPS_SLOPE))
    for _ in range(iterations):  # IRLS steps
        for q in range(size):
            n = fit[q]
            b0 = block[3, q]
            b1 = block[4, q]
            b2 = block[5, q]
            wb0 = (_F1 / (block[6, q] + n * (block[9, q] + n * block[12, q]))) * b0
            wb1 = (_F1 / (block[7, q] + n * (block[10, q] + n * block[13, q]))) * b1
            wb2 = (_F1 / (block[8, q] + n * (block[11, q] + n * block[14, q]))) * b2
            fit[q] = _clip01((wb0 * ca[0, q] + wb1 * ca[1, q] + wb2 * ca[2, q])
                             / max(wb0 * b0 + wb1 * b1 + wb2 * b2, _EPS_WEIGHT))
    for q in range(size):
        n = fit[q]
        e0 = ca[0, q] - n * block[3, q]
        e1 = ca[1, q] - n * block[4, q]
        e2 = ca[2, q] - n * block[5, q]
        d2[q] = (e0 * e0 / (block[6, q] + n * (block[9, q] + n * block[12, q]))
                 + e1 * e1 / (block[7, q] + n * (block[10, q] + n * block[13, q]))
                 + e2 * e2 / (block[8, q] + n * (block[11, q] + n * block[14, q])))


@_jit
def _mixing_block(keep, low_around, high_around, confidence, bound, count, passed):
    """The mixing retest (:meth:`~.classifiers.ShadowLikelihood._mixing_retest`, :func:`~.classifiers.mixing_fit`)
    of ``count`` rejected darker pixels (columns of ``keep``) given their neighbourhood's share codes:
    straight-line float32 code in the reference's order (SIMD); a pixel whose allowed range is its own
    fit fails, as its first test did."""
    for r in range(count):
        own = keep[15, r]
        b0 = keep[3, r]
        b1 = keep[4, r]
        b2 = keep[5, r]
        info = (b0 * b0 / (keep[6, r] + own * (keep[9, r] + own * keep[12, r]))
                + b1 * b1 / (keep[7, r] + own * (keep[10, r] + own * keep[13, r]))
                + b2 * b2 / (keep[8, r] + own * (keep[11, r] + own * keep[14, r])))
        margin = confidence * (_F1 / np.sqrt(max(info, _EPS_INFO)))
        low = _clip01(min(own, low_around[r] * _INV255 + margin))
        high = _clip01(max(own, high_around[r] * _INV255 - margin))
        opened = (low < own) | (high > own)  # else the second test is the first
        # mixing_fit: each channel's own share, clipped to [low, high]
        ca0 = keep[0, r]
        ca1 = keep[1, r]
        ca2 = keep[2, r]
        n0 = min(max(ca0 / max(b0, _EPS_SLOPE), low), high)
        n1 = min(max(ca1 / max(b1, _EPS_SLOPE), low), high)
        n2 = min(max(ca2 / max(b2, _EPS_SLOPE), low), high)
        e0 = ca0 - n0 * b0
        e1 = ca1 - n1 * b1
        e2 = ca2 - n2 * b2
        d2 = (e0 * e0 / (keep[6, r] + n0 * (keep[9, r] + n0 * keep[12, r]))
              + e1 * e1 / (keep[7, r] + n1 * (keep[10, r] + n1 * keep[13, r]))
              + e2 * e2 / (keep[8, r] + n2 * (keep[11, r] + n2 * keep[14, r])))
        passed[r] = opened & (d2 <= bound)


@_jit
def shadow_likelihood_classify(flat, index, pack, intensity, offset, bound, iterations, mixing, confidence, width,
                               height, out):
    """:meth:`.ShadowLikelihood.classify` for the changed flat pixels ``index`` (ascending) of the raw
    comparison ``flat`` (P, 3), any dtype: ``pack`` (P, 16) float32 of :meth:`.ShadowLikelihood.prepare`
    (one cache line a pixel), ``intensity`` (P,) float32 its ``"intensity"`` (the reference's R + G + B, black
    level added), ``offset`` (3,) float32 the black level. Writes True into ``out`` (M,) where the change is a
    shadow; returns the number of mixing retests.

    Per block of changed pixels: the darker test first, from the comparison and the compact ``intensity``
    alone (a pixel that is not darker is scene change whatever its fit); then the pack rows of the darker
    pixels only are gathered (a loop that only loads: many cache misses in flight) and fitted with SIMD
    (:func:`_shadow_fit_block`); the quantities the mixing retest needs are kept, for the rejected ones, in
    a compact buffer (no second fetch)."""
    m = index.shape[0]
    share = np.empty(m, dtype=np.float32)
    keep = np.empty((16, m + 16), dtype=np.float32)  # retest columns: ca (3), B (3), v0 v1 v2 (3 each), n
    keep_at = np.empty(m, dtype=np.int64)
    retries = 0
    # one row per quantity (the fit below vectorises); rows padded off a multiple of 4 KB apart, so that the
    # 16 stores of one gathered pixel do not all fall in one L1 cache set
    block = np.empty((16, _GATHER + 16), dtype=np.float32)
    raw = np.empty((3, _GATHER + 16), dtype=np.float32)
    ca = np.empty((3, _GATHER + 16), dtype=np.float32)
    fit = np.empty(_GATHER, dtype=np.float32)
    d2 = np.empty(_GATHER, dtype=np.float32)
    chosen = np.empty(_GATHER, dtype=np.int64)  # positions in ``index`` of the block's darker pixels
    for begin in range(0, m, _GATHER):
        end = min(m, begin + _GATHER)
        # the darker test (as the reference code: raw R + G + B against the intensity), compacting branch-free
        size = 0
        for i in range(begin, end):
            p = index[i]
            r0 = np.float32(flat[p, 0])
            r1 = np.float32(flat[p, 1])
            r2 = np.float32(flat[p, 2])
            out[i] = False
            chosen[size] = i
            size += r0 + r1 + r2 < intensity[p]
        # gather the darker ones' rows, in a loop that does nothing else, transposed
        for q in range(size):
            if q + _AHEAD < size:
                _prefetch_row(pack, index[chosen[q + _AHEAD]])
            p = index[chosen[q]]
            for k in range(16):
                block[k, q] = pack[p, k]
            for k in range(3):
                raw[k, q] = np.float32(flat[p, k])
        _shadow_fit_block(block, raw, offset, iterations, size, ca, fit, d2)
        for q in range(size):
            i = chosen[q]
            accepted = d2[q] <= bound
            out[i] = accepted
            share[i] = fit[q]
            if mixing and not accepted:  # kept for the retest: no second fetch
                for k in range(3):
                    keep[k, retries] = ca[k, q]
                for k in range(3, 15):
                    keep[k, retries] = block[k, q]
                keep[15, retries] = fit[q]
                keep_at[retries] = i
                retries += 1
    if not mixing or retries == 0:
        return 0
    # each changed pixel's say on its neighbours' share range, in 1/255 steps rounded towards them, written
    # into two frame-size code images (absent pixels are unchanged: 255 / 255); a retest then reads its 3x3
    # neighbourhood directly (measured at 720p, 16k retests: 1.1 -> 0.4 ms against walking the sorted indices)
    low_image = np.full(width * height, 255, dtype=np.uint8)
    high_image = np.full(width * height, 255, dtype=np.uint8)
    for i in range(m):
        p = index[i]
        if out[i]:
            scaled = share[i] * _F255
            low_image[p] = np.uint8(np.ceil(scaled))
            high_image[p] = np.uint8(np.floor(scaled))
        else:
            low_image[p] = np.uint8(255)
            high_image[p] = np.uint8(0)
    # the retest: the ranges come from the first pass only (a retest's result does not feed another)
    low_around = np.empty(retries, dtype=np.float32)
    high_around = np.empty(retries, dtype=np.float32)
    for r in range(retries):
        p = index[keep_at[r]]
        y = p // width
        x = p - y * width
        x0 = x - 1 if x > 0 else x
        x1 = x + 1 if x < width - 1 else x
        y0 = y - 1 if y > 0 else y
        y1 = y + 1 if y < height - 1 else y
        lo = np.uint8(255)
        hi = np.uint8(0)
        for yy in range(y0, y1 + 1):
            base = yy * width
            for xx in range(x0, x1 + 1):
                lo = min(lo, low_image[base + xx])
                hi = max(hi, high_image[base + xx])
        low_around[r] = np.float32(lo)
        high_around[r] = np.float32(hi)
    passed = np.empty(retries, dtype=np.bool_)
    _mixing_block(keep, low_around, high_around, confidence, bound, retries, passed)
    for r in range(retries):
        out[keep_at[r]] = passed[r]
    return retries


# ------------------------------------------------------------------------------------------ outputs
@_jit
def noise_limited_classify(flat, index, pack, offset, table, grid, out):
    """:meth:`~.classifiers.NoiseLimited.classify` over the changed pixels ``index``: the region look-up of
    figure 5.3 (the comparison's ``x = R/G``, ``y = B/G`` in the table of the reference pixel's line and
    P_G level) and the darker test, with the operations of ``NoiseLimited._classify_part`` in its order.

    ``flat`` (H*W, 3) image, ``pack`` the per-pixel (H*W, 8) float32 pack (scale x, offset x, scale y,
    offset y, table slot, level index, reference intensity), ``offset`` (3,) float32 black level,
    ``table`` the padded tables as an (N, 1) uint8 column, ``grid`` the padded grid size
    ``g = regions.grid + 1``; ``out`` (M,) bool is set True where the pixel is shadow. The table cells of a
    block of pixels are computed and prefetched before they are read (the tables are larger than the cache)."""
    side = grid + 1
    size = side * side
    top = np.float32(grid)
    m = index.size
    cells = np.empty(_GATHER, dtype=np.int64)
    levels = np.empty(_GATHER, dtype=np.float32)
    darker = np.empty(_GATHER, dtype=np.bool_)
    for start in range(0, m, _GATHER):
        stop = min(start + _GATHER, m)
        for k in range(start, stop):
            i = index[k]
            if k + _AHEAD < m:
                _prefetch_row(pack, index[k + _AHEAD])
            red = np.float32(flat[i, 0]) - offset[0]
            green = np.float32(flat[i, 1]) - offset[1]
            blue = np.float32(flat[i, 2]) - offset[2]
            inv = _F1 / max(green, np.float32(0.25))
            u = red * inv * pack[i, 0] - pack[i, 1]
            v = blue * inv * pack[i, 2] - pack[i, 3]
            col = np.int64(min(max(u, _F0), top))
            row = np.int64(min(max(v, _F0), top))
            cell = np.int64(pack[i, 4]) * size + row * side + col
            cells[k - start] = cell
            levels[k - start] = pack[i, 5]
            darker[k - start] = (red + green + blue) < pack[i, 6]
            _prefetch_row(table, cell)
        for k in range(start, stop):
            j = k - start
            out[k] = darker[j] and np.float32(table[cells[j], 0]) >= levels[j]


@_jit
def scatter_outputs(index, shadow, invalid, reference, labels, change_mask, shadow_mask, shadow_free):
    """Labels (0 / 50 / 170 / 255), masks and the shadow-free image (4.20) from the changed flat ``index``,
    its ``shadow`` flags and the ``invalid`` flat indices; ``labels`` and the masks arrive zeroed, and
    ``shadow_free`` (P, 3) a copy of the comparison; ``reference`` (P, 3) in the comparison's dtype."""
    for i in range(index.shape[0]):
        p = index[i]
        if shadow[i]:
            labels[p] = LABEL_SHADOW
            shadow_mask[p] = True
            shadow_free[p, 0] = reference[p, 0]
            shadow_free[p, 1] = reference[p, 1]
            shadow_free[p, 2] = reference[p, 2]
        else:
            labels[p] = LABEL_CHANGE
            change_mask[p] = True
    for i in range(invalid.shape[0]):
        labels[invalid[i]] = LABEL_UNKNOWN


# ------------------------------------------------------------------------------------------ warm-up
_WARM = {"done": False, "seconds": None}
_WARM_LOCK = threading.Lock()


_KERNELS = ("changed_outside", "changed_full", "small_blob_keep", "shadow_likelihood_classify",
            "noise_limited_classify", "scatter_outputs")


def cache_location() -> tuple[bool | None, str]:
    """``(cached, folder)``: whether every kernel already has an entry in numba's on-disk cache (so
    :func:`warm_up` loads rather than compiles: about 0.4 s instead of about 15 s), and the cache folder.
    ``cached`` is None when it cannot be told (numba missing, or its cache internals changed); an entry made
    from older source is recompiled by numba, so True is a strong hint rather than a promise."""
    if not AVAILABLE:
        return None, ""
    try:
        import os

        files = [globals()[name]._cache._cache_file._index_path for name in _KERNELS]
        return all(os.path.exists(f) for f in files), os.path.dirname(files[0])
    except Exception:  # numba's private cache layout: only a hint
        return None, ""


def warm_up() -> float | None:
    """Compile (first run) or load from the cache (later runs) every kernel for ``uint8``, ``uint16`` and
    ``float32`` images, on tiny arrays, once per process; returns the seconds it took (``None`` when done
    before or numba is missing)."""
    if not AVAILABLE:
        return None
    with _WARM_LOCK:
        if _WARM["done"]:
            return None
        t0 = time.perf_counter()
        p = 6
        reference = np.full((p, 3), 10.0, dtype=np.float32)
        valid = np.ones(p, dtype=np.bool_)
        out = np.empty(p, dtype=np.int64)
        pack = np.ones((p, 16), dtype=np.float32)
        offset = np.zeros(3, dtype=np.float32)
        index = np.arange(p, dtype=np.int64)
        for dtype in (np.uint8, np.uint16, np.float32):
            image = np.zeros((p, 3), dtype=dtype)
            if dtype is not np.float32:
                changed_outside(np.zeros(p, np.uint8), image, np.ones((p, 6), np.float32), np.float32(1.0), True, valid,
                                out)
            for level_type in (np.uint8, np.uint16):
                changed_full(image, reference, np.zeros((p, 3), level_type), np.ones((3, 4), np.float32),
                             np.float32(1.0), True, valid, out)
            shadow_likelihood_classify(image, index, pack, np.zeros(p, np.float32), offset, np.float32(1.0), 1, True,
                                       np.float32(2.0), 3, 2, np.zeros(p, dtype=np.bool_))
            noise_limited_classify(image, index, np.zeros((p, 8), np.float32), offset, np.zeros((4, 1), np.uint8), 1,
                                   np.zeros(p, dtype=np.bool_))
            scatter_outputs(index, np.zeros(p, dtype=np.bool_), index[:0], image, np.zeros(p, np.uint8),
                            np.zeros(p, np.bool_), np.zeros(p, np.bool_), image.copy())
        small_blob_keep(index, 3, 1, 8)
        blob_points(np.ones((3, 4), np.uint8), 2)
        shadow_line_rows(*(np.ones((2, 3)) * v for v in (0.2, 1.0, 0.5, 0.1, 1.0, 1.0)), 5.0, True)
        _WARM["done"] = True
        _WARM["seconds"] = time.perf_counter() - t0
        return _WARM["seconds"]
