"""Chart-free detection over a video: linearise, learn noise and shadow lines from the scene, keep the
reference current, classify each frame.

:class:`VideoPipeline` wires :mod:`.transfer`, :mod:`.scene_noise`, :mod:`.scene_shadow` and :mod:`.background`
together. Classification uses the project's :class:`noise_shadow_ros.core.detect.Detector` when it is available
and ``detector="auto"`` / ``"detector"``; otherwise (or with ``detector="scene"``) it uses :func:`classify_scene`,
the noise-limited test written directly against a continuous shadow-line model:

- **change test** (thesis figure 5.11c, on three channels): ``D^2 = sum_c (I_c - B_c)^2 / s_c^2`` with ``s_c^2`` the
  temporal noise variance of both the comparison pixel and the reference (1 + 1/N for a reference averaged over N
  frames), changed when ``D^2`` exceeds the chi-square(3) point of a ``change_confidence``-sigma interval;
- **shadow test** (the dual-illumination line (4.13) with the noise region of (5.1)-(5.2), in RGB): the shadow line
  of the reference colour ``B`` is ``P(n) = B (r + n (1 - r))``, ``r`` from the model; ``n`` is fitted by weighted
  least squares and clipped to [0, 1]; the residual is weighed by the noise at the *shadowed* value plus the line
  model's own error ``(B r e)^2`` (SPEC section 4), and the pixel is shadow when the chi-square(2) statistic is
  inside the ``confidence``-sigma bound (two degrees of freedom: three channels less the fitted ``n``);
- optional post-filter (thesis 5.7): change blobs of at most ``blob_area`` px are removed and holes of less than
  ``hole_area`` px filled; ours on top: holes enclosed by change are filled, and shadow pixels inside the convex
  hull of a change blob become change (an object's own dark parts lie within its outline; its cast shadow falls
  beside it); the shadow-test pixels those fills sweep into change are then decided by evidence, whether they
  still show the reference's texture (:mod:`.attached`, issue #17).

The pipeline also divides out a global per-channel gain per frame (camera auto-exposure), keeps the reference
current (:class:`~.background.SelfUpdatingBackground`) and each pixel's own extra variance (leaves in wind), and
refreshes the scene noise model every ``refresh_windows`` windows. The noise windows are processed over the seven
frames after each (``SceneNoiseEstimator(amortise=True)``); the window a refresh reads, and the refresh, run in a
worker thread beside the frame path, and the refreshed model applies from the ``noise_window``-th frame after the
one that started it (waited for there if not yet done: a fixed frame, so every run gives the same labels).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import cv2
import numpy as np

from noise_shadow_ros.core.detect.common import chi_square_bound
from noise_shadow_ros.core.detect.postfilter import remove_small_blobs
from noise_shadow_ros.core.detect.steps import between_fill, fill_enclosed_holes, hull_fill, shadow_line_test

from .attached import SweptShare, attached_shadow_step
from .background import SelfUpdatingBackground, channel_rows, lit_gain, median_rows, sample_step
from .geometry import ShadowDirection, shadow_side_split
from .scene_noise import SceneNoise, SceneNoiseEstimator
from .scene_shadow import SceneShadowModel
from .transfer import LinearisedNoise, TabulatedNoise, Transfer, transfer_from_name

__all__ = ["classify_scene", "VideoPipeline", "size_filter", "hull_fill", "chi_square_bound"]

LABEL_UNCHANGED, LABEL_SHADOW, LABEL_UNKNOWN, LABEL_CHANGE = 0, 50, 170, 255

#: The scene noise learns from a fixed sub-grid of at most this many pixels per frame (``max_pixels`` of
#: :class:`~.scene_noise.SceneNoiseEstimator`), so that a window costs a bounded amount whatever the frame size.
#: 80000 keeps every pixel at 320x240 and every second one at 640x480 (the estimator's 200000 did the same
#: there); 20000 moved CDnet highway's shadow share reported as change from 11.5 % to 17.1 % (first 400
#: labelled frames), the noise curves being estimated from a sparser grid.
NOISE_PIXELS = 80000


def _noise_sigma(noise, image: np.ndarray, backend: str = "numpy") -> np.ndarray:
    """The temporal noise sigma of every pixel and channel (H, W, 3) float32 (``backend="numba"``, a
    :class:`~.transfer.TabulatedNoise`: :func:`~.kernels.tabulated_sigma`, the same values in one pass)."""
    if backend == "numba" and isinstance(noise, TabulatedNoise) and image.dtype == np.float32 and image.shape[-1] == 3:
        from .kernels import tabulated_sigma

        return tabulated_sigma(image, noise)
    out = np.empty(image.shape, np.float32)
    for c in range(image.shape[2]):
        out[..., c] = np.asarray(noise.sigma_temporal(c, image[..., c]), dtype=np.float32)
    return out


def _noise_sigma_rows(noise, rows: np.ndarray, backend: str = "numpy") -> np.ndarray:
    """:func:`_noise_sigma` of pixels given as rows (K, 3) float32: the same values."""
    if backend == "numba":
        return _noise_sigma(noise, rows, backend)
    out = np.empty(rows.shape, np.float32)
    for c in range(3):
        out[:, c] = np.asarray(noise.sigma_temporal(c, rows[:, c]), dtype=np.float32)
    return out


def _rows(image: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The pixels ``index`` (flat) of an (H, W, 3) image as rows (K, 3): ``image.reshape(-1, 3)[index]`` by
    ``np.take`` (the same values, about 3.5x faster than fancy indexing at 50k rows)."""
    return np.take(image.reshape(-1, 3), index, axis=0)


def _noise_variance(noise, image: np.ndarray, sigma: np.ndarray | None = None) -> np.ndarray:
    """The temporal noise variance (H, W, 3) float32, from ``sigma`` (:func:`_noise_sigma`) when given."""
    sigma = _noise_sigma(noise, image) if sigma is None else sigma
    return sigma**2


def size_filter(change: np.ndarray, blob_area: int = 9, hole_area: int = 9, enclosed_fraction: float = 0.0,
                backend: str = "numpy") -> np.ndarray:
    """The thesis's size filter (5.7: blobs of at most ``blob_area`` px removed, holes of fewer than ``hole_area``
    px filled; :func:`~noise_shadow_ros.core.detect.postfilter.remove_small_blobs`) with, for
    ``enclosed_fraction > 0``, the ``enclosed_holes`` step (:func:`~noise_shadow_ros.core.detect.steps.
    fill_enclosed_holes`): every hole that does not touch the image border, up to that share of the image.
    ``backend="numba"``: :func:`~.kernels.size_filter` (the same mask)."""
    if backend == "numba":
        from .kernels import size_filter as compiled

        return compiled(change, blob_area, hole_area, enclosed_fraction)
    mask = remove_small_blobs(change, blob_area)
    if enclosed_fraction > 0:
        hole_area = max(hole_area, int(enclosed_fraction * mask.size))
    return fill_enclosed_holes(mask, hole_area)


def bounding_box(mask: np.ndarray, margin: int = 0) -> tuple[slice, slice] | None:
    """The rows and columns ``(slice, slice)`` of the smallest box holding every true pixel of ``mask``, widened
    by ``margin`` px on each side (clipped to the image); None when ``mask`` is empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask[rows[0]:rows[-1] + 1].any(axis=0))
    h, w = mask.shape
    return (slice(max(0, int(rows[0]) - margin), min(h, int(rows[-1]) + 1 + margin)),
            slice(max(0, int(cols[0]) - margin), min(w, int(cols[-1]) + 1 + margin)))


def _attached_in_box(change, shadow, image, reference, image_sigma, noise, details, mode, radius, share,
                     backend="numpy", sure=None, min_contact=0.5, edge_aware=False):
    """:func:`~.attached.attached_shadow_step` on the box around the swept pixels (shadow-like pixels made
    change), widened by the evidence window's half-width plus one: every swept pixel's window lies inside it
    (or meets the image border where the full frame's does), so the decisions are the full frame's, at the
    cost of the box (a few per cent of the frame) instead of the frame."""
    box = bounding_box(shadow & change, margin=int(radius) + 1)
    if box is None:   # nothing swept: the step changes nothing (and learns nothing)
        return change
    sub_details = {} if details is not None else None
    sigma = _noise_sigma(noise, image[box], backend) if image_sigma is None else image_sigma[box]
    sub = attached_shadow_step(change[box], shadow[box], image[box], reference[box], sigma**2,
                               details=sub_details, mode=mode, radius=radius, share=share,
                               sure=None if sure is None else sure[box], min_contact=min_contact,
                               edge_aware=edge_aware)
    change = change.copy()
    change[box] = sub
    if details is not None:
        for name, value in sub_details.items():
            full = np.zeros(change.shape, value.dtype)
            full[box] = value
            details[name] = full
    return change


def gradient(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(dI/dx, dI/dy)`` per channel (DN per px, up to sign), five-point central differences (exact to 4th
    order, so a blurred edge's slope is not underestimated as a 3-point difference would):
    ``(I[x+1] - I[x-1]) 8/12 - (I[x+2] - I[x-2]) 1/12`` in float32, the border reflected (OpenCV's
    BORDER_REFLECT); :func:`~.kernels.change_statistic` takes the same differences at each pixel's
    neighbours."""
    image = np.asarray(image, dtype=np.float32)
    h, w = image.shape[:2]
    pad = ((2, 2), (2, 2)) + ((0, 0),) * (image.ndim - 2)
    p = np.pad(image, pad, mode="symmetric")
    c1, c2 = np.float32(8.0 / 12.0), np.float32(1.0 / 12.0)
    gx = (p[2:h + 2, 3:w + 3] - p[2:h + 2, 1:w + 1]) * c1 - (p[2:h + 2, 4:w + 4] - p[2:h + 2, 0:w]) * c2
    gy = (p[3:h + 3, 2:w + 2] - p[1:h + 1, 2:w + 2]) * c1 - (p[4:h + 4, 2:w + 2] - p[0:h, 2:w + 2]) * c2
    return gx, gy


def gradient_squared(image: np.ndarray) -> np.ndarray:
    """``|grad I|^2`` per channel (DN^2 per px^2) of :func:`gradient`."""
    gx, gy = gradient(image)
    return gx * gx + gy * gy


def comparison_base(reference: np.ndarray, noise, reference_frames: float = 1.0, jitter_px: float = 0.0,
                    rows: slice | None = None, out: np.ndarray | None = None, camera: np.ndarray | None = None,
                    backend: str = "numpy") -> np.ndarray:
    """The change test's noise from the reference alone (H, W, 3) float32: its temporal noise variance times
    ``1 + 1/N`` (the comparison pixel's noise and the reference's own, averaged over ``N`` frames), plus the
    variance a camera shake of ``jitter_px`` causes at its edges, ``jitter^2 |grad B|^2`` (:func:`gradient`);
    ``camera`` (H, W, 3), if given, receives the temporal noise variance itself (what the per-pixel variance
    update subtracts). ``rows``: only those rows are (re)computed into ``out`` and ``camera`` (the pipeline
    refreshes one band per frame; the gradient is the whole image's there). ``backend="numba"``:
    :func:`~.kernels.base_variance` (the same values) for a :class:`~.transfer.TabulatedNoise`."""
    reference = np.asarray(reference, np.float32)
    out = np.empty(reference.shape, np.float32) if out is None else out
    camera = np.empty(reference.shape, np.float32) if camera is None else camera
    rows = slice(0, reference.shape[0]) if rows is None else rows
    jitter2 = jitter_px**2 if jitter_px > 0 else 0.0
    if backend == "numba" and isinstance(noise, TabulatedNoise):
        from .kernels import base_variance

        base_variance(reference, noise, reference_frames, jitter2, rows, out, camera)
        return out
    camera[rows] = _noise_sigma(noise, reference[rows]) ** 2
    var = camera[rows] * (1.0 + 1.0 / float(reference_frames))
    if jitter2 > 0:
        gx, gy = gradient(reference)
        var = var + np.float32(jitter2) * (gx[rows] * gx[rows] + gy[rows] * gy[rows])
    out[rows] = var
    return out


def estimate_jitter(frames: Sequence[np.ndarray], reference: np.ndarray, noise, quantile: float = 0.9) -> float:
    """The camera's shake (px) from frames of a static scene: at the reference's strongest edges (top 5 % of
    ``|grad B|^2``), per pixel the ``quantile`` over frames of ``(d^2 - sigma^2) / |grad B|^2`` (``d``: the frame's
    difference from the reference, ``sigma``: the camera noise), then the median over edge pixels (moving objects
    cross a minority of them). That is the shake along the edge normal exceeded in ``1 - quantile`` of the frames:
    for a Gaussian shake of rms ``s`` per axis, ``1.645 s`` at the default 0.9. Returns 0 when nothing beyond noise
    is seen."""
    grad2 = gradient_squared(reference).sum(axis=2)
    edges = grad2 >= np.quantile(grad2, 0.95)
    if np.count_nonzero(edges) < 20:
        return 0.0
    camera = _noise_variance(noise, reference).sum(axis=2)[edges]
    g = grad2[edges]
    ratios = []
    for f in frames[: min(len(frames), 64)]:
        d2 = ((np.asarray(f, np.float32) - reference) ** 2).sum(axis=2)[edges]
        ratios.append((d2 - camera) / np.maximum(g, 1e-6))
    # the per-pixel 90th percentile over time catches an intermittent shake; the median over edge pixels
    # rejects the pixels that moving objects crossed
    per_pixel = np.quantile(np.stack(ratios), quantile, axis=0)
    value = float(np.median(per_pixel))
    return float(np.sqrt(value)) if value > 0 else 0.0


def classify_scene(
    image: np.ndarray,
    reference: np.ndarray,
    noise,
    model,
    confidence: float = 2.0,
    change_confidence: float | None = 4.0,
    reference_frames: float = 1.0,
    reference_variance: np.ndarray | None = None,
    postfilter: bool = True,
    max_value: float = 255.0,
    enclosed_fraction: float = 0.0,
    hull: bool = False,
    jitter_px: float = 0.0,
    details: dict | None = None,
    occlusion: bool | str = False,
    shadow_axis: tuple[int, int] | None = None,
    hull_min_area: int = 30,
    reference_sigma: np.ndarray | None = None,
    image_sigma: np.ndarray | None = None,
    attached: bool | str = False,
    attached_radius: int = 3,
    attached_share: SweptShare | None = None,
    attached_contact: float = 0.5,
    attached_edge_aware: bool = False,
    side_band: int = 0,
    backend: str = "numpy",
    changed: np.ndarray | None = None,
    base: np.ndarray | None = None,
) -> np.ndarray:
    """Labels (H, W) uint8 — 0 unchanged, 50 shadow, 170 unknown (saturated or black reference), 255 change — of
    a linear image against a linear shadow-free reference, from a ``TemporalNoise`` and a ``ShadowLineModel``.

    ``reference_variance`` (H, W, 3), if given, is added to the noise variance of the change test (e.g. the
    per-pixel variance the background itself shows, such as leaves in wind); ``jitter_px`` adds the variance a
    camera shake of that many pixels causes at the reference's edges, ``jitter^2 |grad B|^2`` (the slight
    misalignment the thesis's 6.2.2 asks to tolerate).

    ``occlusion`` adds the below-umbra test: a changed pixel darker than its umbra (``n`` clipped at 0) is shadow
    when it is the umbra's colour at a lower level, ``I = a B r`` with ``a`` in (0, 1] fitted and the residual
    inside the same chi-square(2) bound -- the dual-illumination model (4.12) with part of the ambient light
    blocked too, as under a car (a contact shadow). ``occlusion="outline"``: those pixels still delimit the
    object's outline for the hull fill (of change blobs of at least ``hull_min_area`` px). ``shadow_axis`` (an image axis ``(dy, dx)``, from
    :class:`~.geometry.ShadowDirection`): shadow-like pixels the hull swept in that lie at the far end of their
    run along it (:func:`~.geometry.shadow_side_split`) stay shadow.

    ``details``, if a dict, receives the intermediate decisions (for analysis): ``d2`` (the change statistic),
    ``changed`` (the change test), ``shadow_test`` (the shadow test, where the change test fired), ``n`` and
    ``shadow_chi2`` (the fitted share of direct light and the residual statistic, NaN where not tested),
    ``change_test`` (changed and not shadow), ``change_size`` (after the size filter) and ``change`` (final).

    ``attached`` ("object", "cast" or False; with ``hull``): the shadow-test pixels that the hole and hull fills made
    change are decided by evidence, whether they still show the reference's texture
    (:func:`~.attached.attached_shadow_step`), not by the outline.

    ``reference_sigma``, ``image_sigma`` (H, W, 3): the noise sigma of the reference and the image if already
    computed (``noise.sigma_temporal`` per channel), so a caller that needs them too computes them once.
    ``backend``: "numba" runs the change test as one compiled pass (:func:`~.kernels.change_statistic`: the
    same decisions) for a :class:`~.transfer.TabulatedNoise`, and the mask steps on compiled components.
    ``changed``: the change test's result if the caller already made it (the pipeline's fused pass); everything
    after it works on the changed pixels (rows), so its cost follows what changed, not the frame. ``base``: the
    comparison's noise from the reference (:func:`comparison_base`) if the caller keeps it (the pipeline
    refreshes it a band of rows per frame); the change test's variance is ``base + reference_variance``.
    """
    image = np.asarray(image, dtype=np.float32)
    reference = np.asarray(reference, dtype=np.float32)
    if image.shape != reference.shape or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image {image.shape} and reference {reference.shape} must both be (H, W, 3)")
    change_confidence = confidence if change_confidence is None else change_confidence
    bound3 = chi_square_bound(change_confidence, 3)
    d2 = None
    if changed is not None:
        changed = np.asarray(changed, bool)
    else:
        compiled = backend == "numba" and isinstance(noise, TabulatedNoise)
        if base is None:
            base = comparison_base(reference, noise, reference_frames, jitter_px,
                                   backend="numba" if compiled else "numpy")
        if compiled:
            from . import kernels

            d2, changed, _ = kernels.change_statistic(image, reference, base, reference_variance, bound3)
        else:
            diff = image - reference
            var_change = base if reference_variance is None else base + reference_variance
            q = diff * diff / np.maximum(var_change, 1e-6)
            d2 = q[..., 0] + q[..., 1] + q[..., 2]      # np.sum's order over three channels, no strided reduce
            changed = d2 > bound3
    labels = np.zeros(image.shape[:2], np.uint8)
    # shadow test only where the change test fired
    idx = np.flatnonzero(changed.ravel())
    shadow = np.zeros(image.shape[:2], bool)
    if idx.size:
        b32, i32 = _rows(reference, idx), _rows(image, idx)
        # the noise at the tested pixels only (looked up there, or read from the caller's: the same float32
        # values), squared there
        sb = (_noise_sigma_rows(noise, b32, backend) if reference_sigma is None
              else _rows(reference_sigma, idx))
        si = _noise_sigma_rows(noise, i32, backend) if image_sigma is None else _rows(image_sigma, idx)
        b, i = b32.astype(np.float64), i32.astype(np.float64)
        vi = (si**2).astype(np.float64)
        vb = (sb**2).astype(np.float64) / float(reference_frames)
        if hasattr(model, "shadow_ratio_and_error"):    # the scene shadow model: both in one look-up
            r, e = (np.asarray(v, dtype=np.float64) for v in model.shadow_ratio_and_error(b))
        else:
            r = np.asarray(model.shadow_ratio(b), dtype=np.float64)
            e = np.asarray(model.shadow_ratio_error(b), dtype=np.float64)
        # the shadow line (4.13) fitted and tested at the changed pixels (and, with ``occlusion``, the
        # below-umbra step): core/detect/steps.py
        is_shadow, occluded, n, chi2 = shadow_line_test(i, b, r, e, vi, vb, chi_square_bound(confidence, 2),
                                                        occlusion=bool(occlusion), backend=backend)
        shadow.ravel()[idx[is_shadow]] = True
    change = changed & ~shadow
    occluded_map = np.zeros(image.shape[:2], bool)
    if idx.size and occlusion:
        occluded_map.ravel()[idx[occluded]] = True
    if details is not None:
        details.update(d2=d2, changed=changed, shadow_test=shadow.copy(), change_test=change.copy())
        n_map = np.full(image.shape[:2], np.nan, np.float32)
        chi_map = np.full(image.shape[:2], np.nan, np.float32)
        if idx.size:
            n_map.ravel()[idx] = n
            chi_map.ravel()[idx] = chi2
        details.update(n=n_map, shadow_chi2=chi_map, occluded=occluded_map)
    if postfilter:
        change = size_filter(change, enclosed_fraction=enclosed_fraction, backend=backend)
        if details is not None:
            details["change_size"] = change.copy()
        if hull:
            sure = change
            if hull == "between":
                # evidence of the object's outline along rows and columns, not its convex hull: a shadow-like
                # pixel bounded on both sides by the same blob is the object's (steps.between_fill)
                change = between_fill(change, shadow, hull_min_area)
            elif occlusion == "outline":
                # pixels below the umbra still delimit the object's outline (its own darkest parts and the
                # contact shadow both lie at its edge); inside that hull, any shadow-like pixel is the object's
                outline = size_filter(change | occluded_map, enclosed_fraction=enclosed_fraction, backend=backend)
                change = change | (hull_fill(outline, shadow, hull_min_area, backend=backend) & shadow)
            else:
                change = hull_fill(change, shadow, hull_min_area, backend=backend)
            if shadow_axis is not None:
                # the hull swept in shadow-like pixels; those nearer the background beyond the object (along
                # the learned shadow direction) than the object's sure change behind them are its cast shadow
                cast = shadow_side_split(shadow, sure, shadow_axis, backend=backend, band=side_band)
                change = change & ~(cast & ~sure)
                if details is not None:
                    details["cast"] = cast
            if attached:
                change = _attached_in_box(change, shadow, image, reference, image_sigma, noise, details,
                                          attached if isinstance(attached, str) else "object", attached_radius,
                                          attached_share, backend, sure=sure, min_contact=attached_contact,
                                          edge_aware=attached_edge_aware)
        shadow &= ~change
    labels[shadow] = LABEL_SHADOW
    labels[change] = LABEL_CHANGE
    # a saturated or black reference decides nothing: tested at the labelled pixels only
    at = np.flatnonzero((shadow | change).ravel())    # the labelled pixels (a bool mask's indices: 4x faster)
    if at.size:
        rows = _rows(reference, at)
        high = rows >= 0.98 * max_value
        low = rows <= 0.5
        invalid = (high[:, 0] | high[:, 1] | high[:, 2]) | (low[:, 0] & low[:, 1] & low[:, 2])
        labels.ravel()[at[invalid]] = LABEL_UNKNOWN
    if details is not None:
        details.setdefault("change_size", change)
        details["change"] = change
    return labels


_WORKER: dict = {}


def _refresh_worker():
    """One worker thread per process for the pipelines' noise refreshes (created on first use)."""
    if "pool" not in _WORKER:
        from concurrent.futures import ThreadPoolExecutor

        _WORKER["pool"] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scene-noise-refresh")
    return _WORKER["pool"]


@dataclass
class PipelineStats:
    frames: int = 0
    calibration_frames: int = 0
    seconds_calibration: float = 0.0
    seconds_detection: float = 0.0
    shadow_candidates: int = 0
    detector: str = ""
    extra: dict = field(default_factory=dict)


class VideoPipeline:
    """Chart-free calibration and detection over a frame sequence.

    Parameters
    ----------
    transfer : camera response of the *input* frames ("srgb" for ordinary video).
    max_value : full scale of the input (255 for 8-bit).
    confidence : the shadow test's confidence level (sigma) — the method's parameter (thesis 5.3).
    change_confidence : the change test's own, stricter level (SPEC section 4); None: ``confidence``.
    noise_window : frames per window of the scene noise estimator (also the shortest calibration).
    prefilter_sigma : Gaussian pre-filter (px) of the encoded frames before anything else (0: none); the noise is
        estimated after it, so the noise model matches what detection sees.
    background_rate : running-average weight of unchanged pixels in the self-updating background (0: fixed;
        1/rate frames of memory). 0.01 (was 0.02): re-chosen on the FIRST half of CDnet highway's labelled frames
        only (``bench/bench_cdnet.py --sensitivity``: of 0.01, 0.02, 0.04 the smallest shadow share with F above
        all three peers there); the second half is reported, never used to choose.
    learn_shadows : keep learning shadow ratios while detecting (dynamic calibration).
    dynamic_variance : also track each pixel's own variance in the background (waving trees) and add it to the
        change test's noise.
    postfilter : the size filter (thesis 5.7) and the two below.
    gain_compensation : divide out a global per-channel gain per frame (auto-exposure; :meth:`compensate_gain`).
    gain_estimate : how that gain is estimated: "lit_mode" (:func:`~.background.lit_gain`, robust to a large cast
        shadow) or "median" (the median ratio, biased low by the shadowed share).
    enclosed_fraction : fill holes of the change mask enclosed by change up to this share of the image.
    hull : shadow pixels inside the convex hull of a change blob become change (:func:`hull_fill`); "between":
        only those bounded on both sides by the blob along their row or column
        (:func:`~noise_shadow_ros.core.detect.steps.between_fill`, a candidate not chosen).
    hull_min_area : the smallest change blob (px) whose hull is filled.
    misalignment : estimate the camera's shake from the calibration frames (:func:`estimate_jitter`) and add its
        variance at edges to the change test.
    occlusion : the below-umbra shadow test of :func:`classify_scene` (False, True, or "outline": its pixels also
        delimit the object's outline for the hull fill).
    shadow_side : learn the direction from objects to their cast shadows (:class:`~.geometry.ShadowDirection`)
        and give the far end of each shadow-like run swept in by the hull to the cast shadow
        (:func:`~.geometry.shadow_side_split`); ``side_band`` (16 px): the object's sure change behind a pixel
        is looked for within that many px across the axis (a dark car's columns of shadow-like pixels only;
        chosen on CDnet highway's first half, ``bench_generalise`` round 3).
    attached_evidence : the evidence step on the shadow-like pixels the hull sweeps in (:mod:`.attached`):
        "object" (only those that do not show the reference's texture stay change), "cast" (those that do are
        shadow again), "scene" (textured pixels by their evidence, flat ones as the scene's textured ones mostly
        are: :class:`~.attached.SweptShare`), "region" (per connected swept region: its pooled texture
        evidence, else its contact with the scene beyond the object, ``attached_contact``), False (the hull alone
        decides); ``attached_radius``: its window's half-width (px); ``attached_edge_aware`` (default): each
        window over the shadow-like pixels only, so that beside the object's boundary it does not straddle it.
    detector : "auto" (the project's Detector if importable, else :func:`classify_scene`), "detector" or "scene".
    method : the Detector's method when it is used.
    backend : "numba" (the compiled per-frame passes of :mod:`.kernels`), "numpy" (the reference
        implementation: the same labels, masks, background and learned state), "auto": numba when installed.
    """

    def __init__(
        self,
        transfer: str | Transfer = "srgb",
        max_value: float = 255.0,
        confidence: float = 2.0,
        change_confidence: float | None = 4.0,
        noise_window: int = 8,
        prefilter_sigma: float = 0.0,
        background_rate: float = 0.01,
        learn_shadows: bool = True,
        dynamic_variance: bool = True,
        postfilter: bool = True,
        gain_compensation: bool = True,
        gain_estimate: str = "lit_mode",
        enclosed_fraction: float = 0.05,
        hull: bool = True,
        hull_min_area: int = 30,
        misalignment: bool = True,
        occlusion: bool | str = "outline",
        shadow_side: bool = True,
        attached_evidence: bool | str = "scene",
        attached_radius: int = 3,
        attached_contact: float = 0.5,
        attached_edge_aware: bool = True,
        side_band: int = 16,
        detector: str = "scene",
        method: str = "noise_limited",
        shadow_options: dict | None = None,
        noise_options: dict | None = None,
        backend: str = "auto",
    ):
        if detector not in ("auto", "detector", "scene"):
            raise ValueError(f"detector must be 'auto', 'detector' or 'scene', got {detector!r}")
        self.transfer = transfer_from_name(transfer)
        self.max_value = float(max_value)
        self.confidence = float(confidence)
        self.change_confidence = change_confidence
        self.prefilter_sigma = float(prefilter_sigma)
        self.background_rate = float(background_rate)
        self.learn_shadows = bool(learn_shadows)
        self.dynamic_variance = bool(dynamic_variance)
        self.postfilter = bool(postfilter)
        self.gain_compensation = bool(gain_compensation)
        if gain_estimate not in ("lit_mode", "median"):
            raise ValueError(f"gain_estimate must be 'lit_mode' or 'median', got {gain_estimate!r}")
        self.gain_estimate = gain_estimate
        self.enclosed_fraction = float(enclosed_fraction)
        if hull not in (True, False, "between"):
            raise ValueError(f"hull must be True, False or 'between', got {hull!r}")
        self.hull = hull
        self.hull_min_area = int(hull_min_area)
        self.misalignment = bool(misalignment)
        self.occlusion = occlusion
        self.shadow_side = bool(shadow_side)
        if attached_evidence not in (False, "object", "cast", "scene", "region"):
            raise ValueError(f"attached_evidence must be 'object', 'cast', 'scene', 'region' or False, "
                             f"got {attached_evidence!r}")
        self.attached_share = SweptShare()
        self.attached_evidence = attached_evidence
        self.attached_radius = int(attached_radius)
        self.attached_contact = float(attached_contact)
        self.attached_edge_aware = bool(attached_edge_aware)
        self.side_band = int(side_band)
        self.shadow_direction = ShadowDirection()
        self.jitter_px = 0.0
        self.last_gain = np.ones(3)
        self.detector_choice = detector
        self.method = method
        from . import kernels

        self.backend = kernels.resolve_backend(backend)
        if self.backend == "numba":
            kernels.warm_up()
        self.shadow_direction.backend = self.backend
        self.noise_estimator = SceneNoiseEstimator(max_value=self.max_value, window=noise_window,
                                                   **{"amortise": True, "max_pixels": NOISE_PIXELS,
                                                      **(noise_options or {})})
        self.shadow = SceneShadowModel(max_value=self.max_value, **(shadow_options or {}))
        self.shadow.backend = self.backend   # "numba": its compiled learning and estimate (.shadow_kernels)
        if self.backend == "numba":
            from . import shadow_kernels

            shadow_kernels.warm_up()
        self.background = SelfUpdatingBackground(rate=max(self.background_rate, 1e-9), initial_frames=1,
                                                 backend=self.backend)
        self._noise: TabulatedNoise | None = None
        self._encoded_noise: SceneNoise | None = None
        self._refresh_job = None     # a noise refresh running beside the frame path (concurrent.futures.Future)
        self._refresh_ready = None   # its models, once finished, until they are due
        self._refresh_due = None     # the frame (stats.frames) from which they apply
        self.reference_frames = 1.0
        self.pixel_variance: np.ndarray | None = None
        self._detector = None
        self.refresh_windows = 8
        # the noise refresh runs on a worker thread beside the frame path (True) or on the frame that starts it
        # (False: that frame waits for it; the same models on the same frames either way). Known defect: with
        # backend "numba" and the worker thread, a run's labels can differ from the synchronous run's at a
        # borderline pixel (about 1 run in 4 of a 300-frame 64x48 video; the noise estimator's state stays
        # identical; the numpy backend does not show it); cause not yet found
        self.refresh_beside = True
        self.base_bands = 8           # the change test's noise from the reference: one band of rows per frame
        self._base = self._base_of = self._base_key = self._camera_variance = None
        self._base_band = 0
        self.stats = PipelineStats()
        self.keep_details = False   # True: process() keeps classify_scene's intermediate decisions in last_details
        self.keep_shadow_reference = False  # True: process() keeps the reference at its shadow pixels
        self.last_shadow_reference = None
        self.last_details: dict | None = None
        self.roi: np.ndarray | None = None

    def set_roi(self, roi: np.ndarray | None) -> None:
        """Watch only where ``roi`` (H, W) is true (a CDnet ``ROI.bmp``: non-zero = watched); None: everywhere.

        Pixels outside are labelled unchanged, never enter learning (the scene noise sees them as saturated, which
        it rejects; the shadow model and the gain estimate do not see them; the background and its per-pixel
        variance keep their values there) and so never decide anything inside."""
        self.roi = None if roi is None else np.asarray(roi).astype(bool)

    def _roi_for(self, shape) -> np.ndarray | None:
        if self.roi is None:
            return None
        if self.roi.shape != tuple(shape[:2]):
            raise ValueError(f"roi_mask is {self.roi.shape[1]}x{self.roi.shape[0]}, frames are {shape[1]}x{shape[0]}")
        return self.roi

    def _noise_input(self, encoded: np.ndarray, roi: np.ndarray | None) -> np.ndarray:
        """The frame the scene noise estimator learns from: outside the ROI at full scale (rejected as saturated)."""
        if roi is None:
            return encoded
        out = np.array(encoded, copy=True)
        out[~roi] = self.max_value
        return out

    # -- input ---------------------------------------------------------------------------------------------------
    def encoded(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frames must be (H, W, 3) RGB, got shape {frame.shape}")
        if self.prefilter_sigma > 0:
            return cv2.GaussianBlur(frame.astype(np.float32), (0, 0), self.prefilter_sigma)
        return frame

    def linear(self, encoded: np.ndarray) -> np.ndarray:
        if np.issubdtype(np.asarray(encoded).dtype, np.integer):
            return self.transfer.linearise(encoded, self.max_value)
        return self.transfer.linearise(np.asarray(encoded, dtype=np.float64), self.max_value)

    # -- calibration ---------------------------------------------------------------------------------------------
    def calibrate(self, frames: Sequence[np.ndarray], reference: np.ndarray | None = None,
                  reference_frames: int | None = None, shadow_passes: int = 1) -> None:
        """Chart-free calibration from ``frames`` (encoded RGB): the scene noise (static pixels), the reference
        (``reference`` or the temporal median of ``frames``), and the shadow ratios learned from the frames'
        shadows against it."""
        t0 = time.perf_counter()
        frames = list(frames)
        if not frames:
            raise ValueError("calibrate: no frames")
        encoded = [self.encoded(f) for f in frames]
        roi = self._roi_for(encoded[0].shape)
        for f in encoded:
            self.noise_estimator.update(self._noise_input(f, roi))
        self.noise_estimator.flush()
        if self.noise_estimator.windows == 0:
            raise ValueError(f"calibrate: need at least {self.noise_estimator.window} frames for the noise estimate")
        self.encoded_noise, self.noise = self._noise_models()
        linear = [self.linear(f) for f in encoded]
        if reference is None:
            self.background.initialise(linear)
            self.reference_frames = float(max(1, len(linear) // 4))  # a median of many frames: far less noisy
        else:
            self.background.initialise([self.linear(self.encoded(reference))])
            self.reference_frames = float(reference_frames or 1)
        if self.dynamic_variance:
            stack = np.stack(linear[: min(len(linear), 64)], axis=0)
            # robust per-pixel spread (MAD) of the calibration frames around the reference, minus the camera noise
            mad = np.median(np.abs(stack - self.background.background[None]), axis=0) * 1.4826
            camera = _noise_variance(self.noise, self.background.background)
            self.pixel_variance = np.maximum(mad**2 - camera, 0.0).astype(np.float32)
        if self.misalignment:
            self.jitter_px = estimate_jitter(linear, self.background.background, self.noise)
        for _ in range(max(1, shadow_passes)):
            for lin in linear:
                self.stats.shadow_candidates += self.shadow.update(lin, self.background.background, self.noise,
                                                                   mask=roi)
        self.stats.calibration_frames = len(frames)
        self.stats.seconds_calibration += time.perf_counter() - t0

    @property
    def calibrated(self) -> bool:
        return self.noise is not None and self.background.ready

    def _make_detector(self):
        if self.detector_choice == "scene":
            return None
        try:
            from noise_shadow_ros.core.detect import Detector  # type: ignore[attr-defined]
        except ImportError:
            if self.detector_choice == "detector":
                raise ValueError("detector='detector' but noise_shadow_ros.core.detect.Detector is not available")
            return None
        return Detector(self.noise, self.shadow, method=self.method, confidence=self.confidence,
                        change_confidence=self.change_confidence, postfilter=self.postfilter,
                        reference_frames=int(max(1, round(self.reference_frames))))

    # -- detection -----------------------------------------------------------------------------------------------
    def process(self, frame: np.ndarray) -> np.ndarray:
        """Labels of one encoded frame (and the background, noise and shadow models updated from it)."""
        if not self.calibrated:
            raise ValueError("process: calibrate() first")
        t0 = time.perf_counter()
        self.last_details = {} if self.keep_details else None
        encoded = self.encoded(frame)
        roi = self._roi_for(encoded.shape)
        reference = self.background.background
        self._finish_refresh()   # a refresh started ``window`` frames ago: its model from this frame on
        if self._detector is None and self.detector_choice != "scene":
            self._detector = self._make_detector()
        sigma_ref = sigma_img = None
        base = self._comparison_base(reference)
        fused = self._fused_input(encoded)
        if fused is not None:
            linear = None
        else:
            linear = self.linear(encoded)
            if self.gain_compensation:
                linear = self.compensate_gain(linear, reference, roi)
        if self._detector is not None:
            if linear is None:
                linear = self._apply_gain(fused.take(encoded), reference, roi)
            self._detector.set_reference(reference)
            labels = np.array(self._detector.process(linear).labels, dtype=np.uint8)
            if roi is not None:
                labels[~roi] = LABEL_UNCHANGED
            self.stats.detector = f"Detector({self.method})"
        else:
            changed = None
            if linear is None:
                # one compiled pass: the 8-bit codes linearised and gain-compensated by a per-frame table, and
                # the change test (kernels.change_statistic); the rest works on the changed pixels
                from . import kernels

                table = self._gain_table(fused, encoded, reference, roi)
                _, changed, linear = kernels.change_statistic(
                    None, reference, base, self.pixel_variance,
                    chi_square_bound(self.confidence if self.change_confidence is None else self.change_confidence,
                                     3), encoded, table, keep_d2=False)
            elif self.backend != "numba" or not isinstance(self.noise, TabulatedNoise):
                # the reference implementation: the noise of both images, shared by the tests, the learning and
                # the variance
                sigma_ref, sigma_img = _noise_sigma(self.noise, reference), _noise_sigma(self.noise, linear)
            labels = classify_scene(linear, reference, self.noise, self.shadow, self.confidence,
                                    self.change_confidence, self.reference_frames, self.pixel_variance,
                                    self.postfilter, self.max_value, self.enclosed_fraction, self.hull,
                                    self.jitter_px, details=self.last_details, occlusion=self.occlusion,
                                    shadow_axis=self.shadow_direction.axis if self.shadow_side else None,
                                    hull_min_area=self.hull_min_area, reference_sigma=sigma_ref,
                                    image_sigma=sigma_img, attached=self.attached_evidence,
                                    attached_radius=self.attached_radius, attached_share=self.attached_share,
                                    attached_contact=self.attached_contact,
                                    attached_edge_aware=self.attached_edge_aware, side_band=self.side_band,
                                    backend=self.backend, changed=changed, base=base)
            if roi is not None:
                labels[~roi] = LABEL_UNCHANGED                 # outside: never change or shadow
            if self.shadow_side:
                self.shadow_direction.update_labels(labels, LABEL_CHANGE, LABEL_SHADOW)
            self.stats.detector = "classify_scene"
            if self.last_details is not None:
                self.last_details.update(linear=linear, reference=reference.copy())
        # the reference at the shadow pixels before this frame's update, for a shadow-free image (4.20): a copy of
        # those pixels only (``keep_shadow_reference``; the detection session sets it), not of the whole background
        self.last_shadow_reference = (_rows(reference, np.flatnonzero(labels == LABEL_SHADOW))
                                      if self.keep_shadow_reference else None)   # = reference[labels == 50]
        learning_labels = labels
        if roi is not None:  # outside: never learned from (the background keeps its value there)
            learning_labels = labels.copy()
            learning_labels[~roi] = LABEL_UNKNOWN
        if self.learn_shadows:
            mask = labels != LABEL_UNCHANGED          # outside the ROI labels are unchanged: not candidates
            self.stats.shadow_candidates += self.shadow.update(linear, reference, self.noise, mask=mask,
                                                               sigmas=(sigma_ref, sigma_img))
        if self.background_rate > 0:
            variance = None
            if self.dynamic_variance and self.pixel_variance is not None:
                variance = (self.pixel_variance, self._camera_variance, self.background_rate)
            self.background.update(linear, learning_labels, variance=variance)
        # the windows a refresh reads are processed at their last frame, beside the frame path (not amortised)
        self.noise_estimator.sync_every = self.refresh_windows
        self.noise_estimator.hold_sync = self.noise_estimator.amortise
        updated = self.noise_estimator.update(self._noise_input(encoded, roi))
        if self.noise_estimator.held is not None:
            # the window a refresh reads is processed beside the frame path; its model applies from the
            # ``window``-th frame after this one (waited for there if not done: a fixed frame, so the same
            # models on the same frames in every run)
            if self.refresh_beside:
                self._refresh_job = _refresh_worker().submit(self._refresh_noise)
            else:                     # on this frame, applied from the same frame as one run beside it
                self._refresh_ready = self._refresh_noise()
            self._refresh_due = self.stats.frames + self.noise_estimator.window
        elif updated and self.noise_estimator.windows % self.refresh_windows == 0:
            # keep the noise model current (thesis 6.2.1): refreshed here, applied from the same frame as a
            # refresh run beside the frame path
            self._refresh_ready = self._noise_models()
            self._refresh_due = self.stats.frames + self.noise_estimator.window
        self.stats.frames += 1
        self.stats.seconds_detection += time.perf_counter() - t0
        return labels

    # -- the noise model and its refresh --------------------------------------------------------------------
    def _noise_models(self) -> tuple[SceneNoise, TabulatedNoise]:
        encoded = self.noise_estimator.model()
        return encoded, TabulatedNoise(LinearisedNoise(encoded, self.transfer), self.max_value)

    def _refresh_noise(self) -> tuple[SceneNoise, TabulatedNoise]:
        self.noise_estimator.process_held()
        return self._noise_models()

    def _join_refresh(self) -> None:
        """Wait for a noise refresh running beside the frame path to finish (its model is kept, not applied:
        it applies at its due frame)."""
        job, self._refresh_job = self._refresh_job, None
        if job is not None:
            self._refresh_ready = job.result()

    def _finish_refresh(self) -> None:
        """Apply a noise refresh once it is due: ``window`` frames after the frame that started it (the worker
        has those frames' intervals to finish; the frames between only buffer frames for the next window, so
        nothing else touches the estimator meanwhile). The frame it applies from is fixed, so every run of the
        same frames uses the same models on the same frames, whatever the worker's timing."""
        if self._refresh_job is None and self._refresh_ready is None:
            return
        if self._refresh_due is not None and self.stats.frames < self._refresh_due:
            return
        self._join_refresh()
        self._encoded_noise, self._noise = self._refresh_ready
        self._refresh_ready = self._refresh_due = None
        self._detector = None

    @property
    def noise(self) -> TabulatedNoise | None:
        """The linear-domain noise model detection uses now (a refresh running beside the frame path applies
        from its due frame)."""
        return self._noise

    @noise.setter
    def noise(self, value) -> None:
        self._join_refresh()           # a model set from outside replaces a pending refresh
        self._refresh_ready = self._refresh_due = None
        self._noise = value

    @property
    def encoded_noise(self) -> SceneNoise | None:
        """The scene noise model on encoded values now (as :attr:`noise`)."""
        return self._encoded_noise

    @encoded_noise.setter
    def encoded_noise(self, value) -> None:
        self._join_refresh()
        self._refresh_ready = self._refresh_due = None
        self._encoded_noise = value

    def __getstate__(self) -> dict:   # copy / pickle: a running refresh is waited for, its model kept pending
        self._join_refresh()
        return self.__dict__.copy()

    def _comparison_base(self, reference: np.ndarray) -> np.ndarray:
        """The change test's noise from the reference (:func:`comparison_base`; with the camera noise variance
        at the reference that the per-pixel variance update subtracts, ``_camera_variance``), kept between frames
        and refreshed one band of ``1 / base_bands`` of the rows per frame (the reference moves at
        ``background_rate`` per frame and the noise model at a refresh: a full recomputation per frame would
        follow changes that take hundreds of frames, and a refresh all at once would stall a frame); computed
        whole after a calibration, a restored state, or a change of ``jitter_px`` or ``reference_frames``."""
        key = (float(self.jitter_px), float(self.reference_frames))
        compiled = "numba" if self.backend == "numba" else "numpy"
        h = reference.shape[0]
        if self._base is None or self._base_of is not reference or self._base_key != key:
            self._camera_variance = np.empty(reference.shape, np.float32)
            self._base = comparison_base(reference, self.noise, self.reference_frames, self.jitter_px,
                                         camera=self._camera_variance, backend=compiled)
            self._base_of, self._base_key, self._base_band = reference, key, 0
            return self._base
        band = -(-h // self.base_bands)
        start = (self._base_band % self.base_bands) * band
        comparison_base(reference, self.noise, self.reference_frames, self.jitter_px,
                        rows=slice(start, min(h, start + band)), out=self._base, camera=self._camera_variance,
                        backend=compiled)
        self._base_band += 1
        return self._base

    def comparison_state(self) -> dict:
        """The change test's noise from the reference as kept between frames (:meth:`_comparison_base`), for a
        saved state (:func:`~.state.save_scene_state`): a pipeline resumed from it labels the next frames as this
        one does (recomputed whole instead, the bands not yet refreshed would differ)."""
        if self._base is None or self._base_of is not self.background.background:
            return {}
        return {"comparison_base": self._base, "camera_variance": self._camera_variance,
                "comparison_band": np.array(self._base_band), "comparison_key": np.array(self._base_key)}

    def restore_comparison_state(self, state) -> None:
        """Put back :meth:`comparison_state` (``state`` a mapping of arrays; without its keys nothing is done and
        the comparison noise is computed whole at the next frame)."""
        self._base = self._base_of = self._base_key = self._camera_variance = None
        self._base_band = 0
        if "comparison_base" not in state or self.background.background is None:
            return
        base = np.asarray(state["comparison_base"], np.float32)
        if base.shape != self.background.background.shape:
            return
        self._base = base.copy()
        self._camera_variance = np.asarray(state["camera_variance"], np.float32).copy()
        self._base_band = int(state["comparison_band"])
        self._base_key = tuple(float(v) for v in np.asarray(state["comparison_key"]))
        self._base_of = self.background.background

    def _fused_input(self, encoded: np.ndarray) -> np.ndarray | None:
        """The transfer's table of linear values per 8-bit code when this frame can take the fused compiled pass
        (numba, 8-bit input, a tabulated noise model, no analysis details kept), else None."""
        if (self.backend != "numba" or encoded.dtype != np.uint8 or self.last_details is not None
                or not isinstance(self.noise, TabulatedNoise) or not self.transfer._integer_lookup(encoded,
                                                                                                self.max_value)
                or self.max_value < 255):
            return None
        return self.transfer._lut("linear", self.max_value)

    def _gain_table(self, lut: np.ndarray, encoded: np.ndarray, reference: np.ndarray,
                    roi: np.ndarray | None) -> np.ndarray:
        """(3, codes) float32: the linear value of each code divided by this frame's gain per channel
        (:meth:`estimate_gain`): the same values as dividing the linearised frame by the gain."""
        gain = None
        if self.gain_compensation:
            step = self._gain_step(reference.shape)
            if self.backend == "numba":     # the grid's ratios in one compiled pass (the same values)
                from . import kernels

                gain = self._gain_of(kernels.gain_rows(reference, step, self.max_value, encoded=encoded, lut=lut,
                                                       roi=roi))
            else:
                gain = self.estimate_gain(lut.take(encoded[::step, ::step]), reference, roi)
        if gain is None:
            return np.repeat(lut[None, :], 3, axis=0)
        return (lut[None, :] / gain.astype(np.float32)[:, None]).astype(np.float32)

    @staticmethod
    def _gain_step(shape) -> int:
        return sample_step(shape)

    def estimate_gain(self, linear_grid: np.ndarray, reference: np.ndarray,
                      roi: np.ndarray | None = None) -> np.ndarray | None:
        """The global per-channel gain (3,) (camera auto-exposure, a cloud over the sun) from ``I / B`` over the
        well-exposed pixels of a fixed sub-grid of about 20000 pixels (``linear_grid`` the frame's linear
        values there; inside ``roi`` if given), most of which show the static scene: their lit mode
        (:func:`~.background.lit_gain`) or their median (``gain_estimate``). None (no compensation) when fewer than
        100 grid pixels are well exposed or the gain is not finite and positive; else also kept in
        ``last_gain``."""
        step = self._gain_step(reference.shape)
        ref = reference[::step, ::step]
        well = (ref > 2.0) & (ref < 0.95 * self.max_value)
        ok = well[..., 0] & well[..., 1] & well[..., 2]
        if roi is not None:
            ok &= roi[::step, ::step]
        if np.count_nonzero(ok) < 100:
            return None
        with np.errstate(divide="ignore", invalid="ignore"):   # outside ``ok``: not used
            ratio = channel_rows(linear_grid / ref, ok)  # the well-exposed pixels' ratios
        return self._gain_of(ratio)

    def _gain_of(self, ratio: np.ndarray) -> np.ndarray | None:
        """:meth:`estimate_gain` from the well-exposed grid pixels' ratios ``I / B`` (3, K)."""
        if ratio.shape[1] < 100:
            return None
        gain = lit_gain(ratio) if self.gain_estimate == "lit_mode" else median_rows(ratio)
        if not np.all(np.isfinite(gain)) or np.any(gain <= 0):
            return None
        self.last_gain = gain
        return gain

    def _apply_gain(self, linear: np.ndarray, reference: np.ndarray, roi: np.ndarray | None) -> np.ndarray:
        return self.compensate_gain(linear, reference, roi) if self.gain_compensation else linear

    def compensate_gain(self, linear: np.ndarray, reference: np.ndarray, roi: np.ndarray | None = None) -> np.ndarray:
        """``linear`` with the global per-channel gain (:meth:`estimate_gain`) divided out (float32)."""
        step = self._gain_step(reference.shape)
        if self.backend == "numba" and linear.dtype == np.float32 and linear.ndim == 3 and linear.shape[2] == 3:
            from . import kernels

            gain = self._gain_of(kernels.gain_rows(reference, step, self.max_value, image=linear, roi=roi))
        else:
            gain = self.estimate_gain(linear[::step, ::step], reference, roi)
        if gain is None:
            return linear
        return (linear / gain.astype(np.float32)).astype(np.float32)

    def run(self, frames: Iterable[np.ndarray]) -> Iterable[np.ndarray]:
        for frame in frames:
            yield self.process(frame)
