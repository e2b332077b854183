"""Named decision steps beyond the thesis's, usable whichever calibration source gave the noise and the lines.

The chart-free path (:func:`noise_shadow_ros.core.scene.pipeline.classify_scene`) earned these on real traffic
video (CDnet highway, ``bench/bench_cdnet.py``); each is a function of masks (or of the fitted shadow line) alone,
so :class:`~noise_shadow_ros.core.detect.Detector` can run the mask steps too (``steps=("hull",)``; the node's
and replay's ``decision_steps: hull`` in the lab calibration):

``enclosed_holes`` (:func:`fill_enclosed_holes`)
    holes of the change mask that do not reach the image border, up to a share of the image, are filled: an
    object's own pixels that look like a shadow of the background are enclosed by the object; a cast shadow reaches
    the unchanged scene around it.
``hull`` (:func:`hull_fill`)
    shadow pixels inside the convex hull of a change blob become change: an object's own dark parts (windows,
    tyres, a dark panel) lie within its outline, its cast shadow beside it.
``shadow_line`` (:func:`shadow_line_test`)
    the chart-free path's shadow test on the changed pixels' rows: the share of direct light ``n`` on the
    reference colour's shadow line (4.13) fitted by weighted least squares, its residual tested against the noise
    at the shadowed value, the reference's and the line model's error (chi-square, 2 dof); compiled
    (:func:`~.kernels.shadow_line_rows`) for either calibration source's noise and lines.
``below_umbra`` (:func:`below_umbra`)
    a changed pixel darker than its umbra (the fitted share of direct light ``n`` clipped at 0) is shadow when it is
    the umbra's colour at a lower level, ``I = a B r`` with ``a`` in (0, 1] -- the dual-illumination model (4.12)
    with part of the ambient light blocked too (a contact shadow under a car); it needs the line fit, so only the
    scene classifier runs it.
``shadow_side``
    of the shadow-like pixels the hull swept in, those at the far end of their run along the learned shadow
    direction stay shadow (:class:`~noise_shadow_ros.core.scene.geometry.ShadowDirection`,
    :func:`~noise_shadow_ros.core.scene.geometry.shadow_side_split`; the scene classifier).

>>> sorted(MASK_STEPS)
['enclosed_holes', 'hull']
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

__all__ = ["DECISION_STEPS", "MASK_STEPS", "fill_enclosed_holes", "hull_fill", "between_fill", "shadow_line_test",
           "below_umbra", "apply_mask_steps"]

#: Every named step and what it does (see the module docstring).
DECISION_STEPS = {
    "enclosed_holes": "holes of the change mask not touching the border, up to a share of the image, filled",
    "hull": "shadow pixels inside the convex hull of a change blob become change",
    "shadow_line": "a changed pixel on its reference colour's shadow line within the noise is shadow (4.13)",
    "below_umbra": "a pixel darker than its umbra with the umbra's colour is shadow (contact shadow)",
    "shadow_side": "the far end of a swept-in shadow-like run along the learned shadow direction stays shadow",
}
#: The steps that need masks only (the Detector's ``steps``).
MASK_STEPS = ("enclosed_holes", "hull")


def fill_enclosed_holes(mask: np.ndarray, max_area: int, small_area: int = 9) -> np.ndarray:
    """``mask`` with its holes (4-connected components of ``~mask``) of fewer than ``max_area`` px filled when they
    do not touch the image border, and any hole of fewer than ``small_area`` px filled (the thesis's 5.7 rule)."""
    mask = np.asarray(mask, dtype=bool)
    if max_area < 2:
        return mask.copy()
    inverse = (~mask).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(inverse, connectivity=4)
    area = stats[:, cv2.CC_STAT_AREA]
    x, y, w, h = (stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP], stats[:, cv2.CC_STAT_WIDTH],
                  stats[:, cv2.CC_STAT_HEIGHT])
    border = (x == 0) | (y == 0) | (x + w == mask.shape[1]) | (y + h == mask.shape[0])
    holes = np.flatnonzero((area < max_area) & (~border | (area < small_area)))
    holes = holes[holes > 0]
    if not holes.size:
        return mask.copy()
    fill = np.zeros(n, bool)
    fill[holes] = True
    return mask | fill[labels]


def hull_fill(change: np.ndarray, shadow: np.ndarray, min_area: int = 30, backend: str = "numpy") -> np.ndarray:
    """Shadow pixels inside the convex hull of a change blob (of at least ``min_area`` px) become change: an
    object's own dark parts (windows, tyres, a dark body panel) lie within its outline, while the shadow it casts
    falls on the scene beside it. Returns the new change mask. ``backend="numba"``: the blobs' pixels from the
    rows' runs (:func:`~.kernels.blob_points`, no label image; the same points, so the same hulls)."""
    hulls = np.zeros(change.shape, np.uint8)
    if backend == "numba":
        from .kernels import blob_points

        points, offsets = blob_points(change, min_area)
        for j in range(offsets.size - 1):
            cv2.fillConvexPoly(hulls, cv2.convexHull(points[offsets[j]:offsets[j + 1]]), 1)
        return change | (shadow & hulls.astype(bool))
    n, lab, st, _ = cv2.connectedComponentsWithStats(change.astype(np.uint8), connectivity=8)
    for k in np.flatnonzero(st[:, cv2.CC_STAT_AREA] >= min_area):  # per blob, not per pixel
        if k == 0:
            continue
        x, y, w, h = st[k, :4]
        ys, xs = np.nonzero(lab[y:y + h, x:x + w] == k)
        points = np.stack([xs + x, ys + y], axis=1).astype(np.int32)
        cv2.fillConvexPoly(hulls, cv2.convexHull(points), 1)
    return change | (shadow & hulls.astype(bool))


def _nearest_stop_label(stop: np.ndarray, labels: np.ndarray, axis: int, forward: bool) -> np.ndarray:
    """Per pixel, the blob label (``labels``; 0 none) of the nearest ``stop`` pixel at or before it along
    ``axis`` (``forward``) or at or after it (not ``forward``); 0 where the image border comes first."""
    if not forward:
        return np.flip(_nearest_stop_label(np.flip(stop, axis), np.flip(labels, axis), axis, True), axis)
    n = stop.shape[axis]
    shape = [1, 1]
    shape[axis] = n
    index = np.arange(n, dtype=np.int32).reshape(shape)
    position = np.maximum.accumulate(np.where(stop, index, -1), axis=axis)
    found = np.take_along_axis(labels, np.maximum(position, 0), axis=axis)
    return np.where(position >= 0, found, 0)


def between_fill(change: np.ndarray, shadow: np.ndarray, min_area: int = 30) -> np.ndarray:
    """Shadow pixels that lie *between* two parts of one change blob (of at least ``min_area`` px) become change:
    along the pixel's row or its column, the run of shadow pixels it is in ends, on both sides, on pixels of the
    same blob. An object's own dark part (dark trousers between a light shirt and shoes, a car's window inside
    its frame, the shade under a car between its wheels) is bounded by the object; a shadow cast beside it, or at
    a person's feet, reaches the unchanged scene in every row and column it spans -- where the convex hull
    (:func:`hull_fill`) takes everything inside the outline, the attached shadow beside the feet included.
    Vectorised over the box of the change blobs (cumulative maxima along rows and columns). Returns the new
    change mask."""
    change = np.asarray(change, bool)
    shadow = np.asarray(shadow, bool) & ~change
    rows = np.flatnonzero(change.any(axis=1))
    if rows.size == 0 or not shadow.any():
        return change.copy()
    cols = np.flatnonzero(change.any(axis=0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    ch, sh = change[box], shadow[box]
    n, labels, stats, _ = cv2.connectedComponentsWithStats(ch.astype(np.uint8), connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= min_area
    big[0] = False
    labels = np.where(big[labels], labels, 0).astype(np.int32)
    stop = ~sh                       # a run of shadow pixels ends on any other pixel (blob, or the scene)
    inside = np.zeros(sh.shape, bool)
    for axis in (0, 1):
        before = _nearest_stop_label(stop, labels, axis, True)
        after = _nearest_stop_label(stop, labels, axis, False)
        inside |= (before == after) & (before > 0)
    out = change.copy()
    out[box] |= sh & inside
    return out


def _sum3(x: np.ndarray) -> np.ndarray:
    """The sum over the three channels of rows (K, 3), in a fixed order ``(x0 + x1) + x2`` (np.sum's order over
    a short axis depends on its iterator; the compiled kernels add the same way)."""
    return x[:, 0] + x[:, 1] + x[:, 2]


def shadow_line_test(image: np.ndarray, reference: np.ndarray, ratio: np.ndarray, ratio_error: np.ndarray,
                     image_variance: np.ndarray, reference_variance: np.ndarray, bound: float,
                     occlusion: bool = False, backend: str = "numpy"):
    """The shadow test on the dual-illumination line (4.13) with the noise region of (5.1)-(5.2), in RGB, for
    changed pixels given as rows (K, 3) float64: the shadow line of the reference colour ``B`` is
    ``P(n) = B (r + n (1 - r))`` (``ratio`` r and its relative error ``ratio_error`` from the shadow-line model);
    ``n`` is fitted by weighted least squares and clipped to [0, 1]; the residual is weighed by the noise at the
    shadowed value (``image_variance``), the reference's noise carried along the line (``reference_variance``,
    already divided by its frame count, times ``r^2``) and the line model's own error ``(B r e)^2`` (SPEC section
    4); the pixel is shadow when the chi-square(2) statistic is within ``bound`` and it is darker in green.
    ``occlusion``: the :func:`below_umbra` step for the pixels that fail with ``n`` clipped at 0.

    Returns ``(is_shadow, occluded, n, chi2)`` (occluded: accepted by the below-umbra step). ``backend="numba"``:
    :func:`~.kernels.shadow_line_rows` (the same float64 operations in the same order: the same decisions)."""
    if backend == "numba":
        from .kernels import shadow_line_rows

        return shadow_line_rows(image, reference, ratio, ratio_error, image_variance, reference_variance, bound,
                                bool(occlusion))
    i, b, r, e, vi, vb = image, reference, ratio, ratio_error, image_variance, reference_variance
    base = b * r
    slope = b * (1.0 - r)
    # variance of I - P(n): comparison noise + reference noise carried along the line + line-model error
    var = vi + vb * r * r + (base * e) ** 2
    w = 1.0 / np.maximum(var, 1e-9)
    n = _sum3(w * (i - base) * slope) / np.maximum(_sum3(w * slope * slope), 1e-12)
    n = np.clip(n, 0.0, 1.0)
    resid = i - base - n[:, None] * slope
    chi2 = _sum3(resid * resid * w)
    is_shadow = (chi2 <= bound) & (i[:, 1] < b[:, 1])
    occluded = np.zeros(i.shape[0], bool)
    if occlusion:
        # below the umbra (n clipped at 0): the pixel also lost part of the ambient light (a contact shadow under
        # an object blocks part of the sky too): I = a B r with a in (0, 1], the umbra's colour at a lower level;
        # fitted and tested like the line, same confidence and dof
        deep = ~is_shadow & (n <= 0.0)
        if np.any(deep):
            accepted = below_umbra(i[deep], base[deep], r[deep], e[deep], vi[deep], vb[deep], bound)
            occluded[np.flatnonzero(deep)[accepted]] = True
        is_shadow = is_shadow | occluded
    return is_shadow, occluded, n, chi2


def below_umbra(image: np.ndarray, base: np.ndarray, ratio: np.ndarray, ratio_error: np.ndarray,
                image_variance: np.ndarray, reference_variance: np.ndarray, bound: float) -> np.ndarray:
    """Which of the given pixels are the umbra's colour at a lower level (rows of (N, 3) arrays).

    ``base = B r`` is the umbra (the shadow line's n = 0 point, 4.13) of the reference ``B``, ``ratio`` its shadow
    ratio ``r`` and ``ratio_error`` the line model's relative error; ``image_variance`` and ``reference_variance``
    the noise variances of the pixel and of the reference (already divided by its frame count). The level ``a`` in
    [0, 1] is fitted by weighted least squares, and the pixel is accepted when the residual's chi-square is within
    ``bound`` (:func:`~noise_shadow_ros.core.detect.common.chi_square_bound`, the shadow test's)."""
    w = 1.0 / np.maximum(image_variance + reference_variance * ratio * ratio + (base * ratio_error) ** 2, 1e-9)
    a = _sum3(w * image * base) / np.maximum(_sum3(w * base * base), 1e-12)
    a = np.clip(a, 0.0, 1.0)
    residual = image - a[:, None] * base
    # the line-model error scales with the fitted level
    variance = image_variance + reference_variance * (a[:, None] * ratio) ** 2 + (a[:, None] * base * ratio_error) ** 2
    chi = _sum3(residual * residual / np.maximum(variance, 1e-9))
    return chi <= bound


def apply_mask_steps(steps: Sequence[str], change: np.ndarray, shadow: np.ndarray, *, enclosed_fraction: float = 0.05,
                     hull_min_area: int = 30) -> np.ndarray:
    """The change mask after the mask steps ``steps`` (in :data:`MASK_STEPS` order), given the shadow-like changed
    pixels ``shadow``: ``enclosed_holes`` up to ``enclosed_fraction`` of the image, ``hull`` of blobs of at least
    ``hull_min_area`` px."""
    unknown = sorted(set(steps) - set(MASK_STEPS))
    if unknown:
        raise ValueError(f"steps: {', '.join(unknown)} need the scene classifier's line fit; the mask steps are "
                         f"{', '.join(MASK_STEPS)}")
    if "enclosed_holes" in steps:
        change = fill_enclosed_holes(change, max(9, int(enclosed_fraction * change.size)))
    if "hull" in steps:
        change = hull_fill(change, shadow & ~change, hull_min_area)
    return change
