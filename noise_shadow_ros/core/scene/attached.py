"""Attached shadows told apart from their objects by evidence: does the pixel still show the background's texture?

A cast shadow attached to its object (a person's shadow starting at the feet, a car's beside its wheels) is one
connected region with the object in the change mask. The pixel test (4.13 with the noise region of 5.1-5.2) says
which changed pixels *darkened like a shadow*; some of the object's own pixels do too (dark trousers on light
pavement, a car's windows), so the pipeline's outline step (:func:`~.pipeline.hull_fill`) turns every shadow-like
pixel inside an object's convex hull into change -- and with it the attached shadow inside that hull.

The evidence used here is the dual-illumination model itself (4.12-4.13): in a cast shadow the surface is still
the background's, only less lit, so over a small window ``I(x) = a(x) B(x)`` with ``a`` (the attenuation
``r + n (1 - r)``) nearly constant: the image is the reference's texture, scaled. An object in front of the
background shows its own surface, which has nothing to do with the texture behind it. Per pixel, over a
``(2 radius + 1)^2`` window and the three channels pooled (each channel's mean removed):

    rho = sum (I - mean I)(B - mean B) / sqrt(sum (I - mean I)^2 sum (B - mean B)^2)     (normalised correlation)

is near 1 in a shadow and near 0 on an object -- *if* the window has texture that the image's noise does not
drown. The texture's signal-to-noise ratio in the image is

    snr^2 = a^2 var_w(B) / sigma_I^2,     a = mean_w(I) / mean_w(B),

(``var_w`` the window's variance of the reference, ``sigma_I^2`` the camera's temporal noise variance of the
image, the same noise model as the change test). For a pure shadow the expected ``rho`` is
``snr / sqrt(1 + snr^2)`` (texture plus independent noise), for an object about 0. Evidence is given only where
``snr >= min_snr`` (default 2: ``rho`` about 0.9 in a shadow); there

- ``rho >= cast_correlation`` -> **cast**: the background's texture, scaled: a shadow on the background;
- ``rho < object_correlation`` -> **object**: not the background's texture;
- otherwise, and where the window is flat, **no evidence**: the caller's geometric rule stands.

:func:`attached_shadow_step` applies it to the pixels the outline (hull) step swept from shadow into change: by
default (``mode="object"``) only those with *object* evidence stay change, every other is shadow again -- the
pixel test said shadow and nothing contradicts it, so the outline alone no longer decides; ``mode="cast"`` gives
back only the pixels with *cast* evidence (on flat ground the outline then stands).

**Edge-aware windows** (``edge_aware=True``, the pipeline's default since ``bench_generalise`` round 3): beside
the object's boundary a 7x7 window holds the object's own pixels too, and a shadow pixel there reads as
"object" (finding 10 of ``bench_generalise``). Each window then pools only the shadow-like pixels (those that
passed the shadow test, swept or not): the side of the boundary the pixel is on, and one attenuation ``a``
(the unchanged scene beyond the shadow's edge is left out as well). The window's means are the masked sums
over the masked count (``(2 radius + 1)`` pixels at least, else no evidence).

**Regions** (``mode="region"``, a candidate not chosen): per connected region of swept pixels, its textured
pixels' evidence pooled (cast when more of them are cast than object, if at least ``min_textured`` of the region
is textured), else its contact with the scene (:func:`swept_regions`: the share of its outer ring that is not
the object's sure change) against ``min_contact``.

Cost: the windows are computed only around the swept pixels (:func:`texture_correlation_at`: the boxes of their
groups of 16-px tiles, each box-filtered on its own crop), to the same values as over the whole frame
(:func:`texture_correlation`, kept as the reference): under 1 ms a frame at 640x480 on CDnet highway, where the
whole-frame windows took about 50 ms.
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["texture_correlation", "texture_correlation_at", "texture_evidence", "attached_shadow_step", "SweptShare",
           "swept_regions"]

EVIDENCE_NONE, EVIDENCE_CAST, EVIDENCE_OBJECT = 0, 1, 2


def _window_means(image: np.ndarray, reference: np.ndarray, k: int, mask: np.ndarray | None) -> np.ndarray:
    """The five window means (..., 15) of the three channels -- E[I], E[B], E[IB], E[I^2], E[B^2] -- over
    ``k x k`` windows (mirrored at the border), in one box filter (each channel filtered on its own: the same
    values as five separate calls). With ``mask`` (H, W) bool: over the window's pixels inside the mask only
    (edge-aware: a window beside an object's boundary sees only its own side), NaN where it holds fewer than
    ``k`` of them."""
    if mask is None:
        stack = np.concatenate([image, reference, image * reference, image * image, reference * reference], axis=2)
        return cv2.boxFilter(stack, cv2.CV_32F, (k, k), normalize=True, borderType=cv2.BORDER_REFLECT)
    sums, count = _masked_window_sums(image, reference, k, mask)
    return _masked_means(sums, count, k)


def _masked_window_sums(image, reference, k: int, mask) -> tuple[np.ndarray, np.ndarray]:
    """The window sums (..., 15) over the masked pixels and their count (...)."""
    m = np.asarray(mask, np.float32)
    # the mask is 0/1: masking the two images first masks every product too
    image, reference = image * m[..., None], reference * m[..., None]
    stack = np.concatenate([image, reference, image * reference, image * image, reference * reference], axis=2)
    sums = cv2.boxFilter(stack, cv2.CV_32F, (k, k), normalize=False, borderType=cv2.BORDER_REFLECT)
    return sums, cv2.boxFilter(m, cv2.CV_32F, (k, k), normalize=False, borderType=cv2.BORDER_REFLECT)


def _masked_means(sums: np.ndarray, count: np.ndarray, k: int) -> np.ndarray:
    count = np.where(count >= k, count, np.float32(np.nan))
    return sums / count[..., None]


def texture_correlation(image: np.ndarray, reference: np.ndarray, image_variance: np.ndarray,
                        radius: int = 3, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, over a ``(2 radius + 1)^2`` window and the three channels pooled: the normalised correlation
    ``rho`` of the image with the reference, and the texture's ``snr^2`` in the image (module docstring).
    ``image``, ``reference`` linear (H, W, 3); ``image_variance`` the image's temporal noise variance (H, W, 3).
    Windows at the image's border are mirrored (``BORDER_REFLECT``). ``mask``: the windows' pixels inside it
    only (:func:`_window_means`; a window with too few of them has ``snr^2`` 0: no evidence)."""
    image = np.asarray(image, np.float32)
    reference = np.asarray(reference, np.float32)
    means = _window_means(image, reference, 2 * int(radius) + 1, mask)
    return _correlation_from_means(means, np.asarray(image_variance, np.float32))


def _correlation_from_means(means: np.ndarray, image_variance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``rho`` and ``snr^2`` from the window means (..., 15): E[I], E[B], E[IB], E[I^2], E[B^2] per channel."""
    mi, mb = means[..., 0:3], means[..., 3:6]
    cov = means[..., 6:9] - mi * mb
    vi = np.maximum(means[..., 9:12] - mi * mi, 0.0)
    vb = np.maximum(means[..., 12:15] - mb * mb, 0.0)
    cov_s, vi_s, vb_s = cov.sum(axis=-1), vi.sum(axis=-1), vb.sum(axis=-1)
    rho = cov_s / np.sqrt(np.maximum(vi_s * vb_s, 1e-12))
    a = mi.sum(axis=-1) / np.maximum(mb.sum(axis=-1), 1e-6)
    noise = image_variance.sum(axis=-1)
    snr2 = a * a * vb_s / np.maximum(noise, 1e-9)
    snr2 = np.where(np.isfinite(snr2), snr2, 0.0)    # a masked window with too few pixels: no evidence
    return np.nan_to_num(rho).astype(np.float32), snr2.astype(np.float32)


_TILE = 16


def _regions(flat: np.ndarray, shape: tuple[int, int], radius: int):
    """Boxes covering the pixels ``flat`` (flat indices into an image of ``shape``): the connected groups
    (8-connected) of the ``_TILE``-px tiles that hold any of them; per group its tiles' bounding box
    ``(y, x, h, w)`` and its crop ``(y0, y1, x0, x1)``: the box grown by ``radius`` and clipped at the image's
    border. Found from the indices and a tile grid, not a full-frame labelling."""
    h, w = shape
    ty, tx = (h + _TILE - 1) // _TILE, (w + _TILE - 1) // _TILE
    tiles = np.zeros(ty * tx, np.uint8)
    tiles[(flat // w) // _TILE * tx + (flat % w) // _TILE] = 1
    n, _, stats, _ = cv2.connectedComponentsWithStats(tiles.reshape(ty, tx), connectivity=8)
    for label in range(1, n):
        gx, gy, gw, gh = (int(v) for v in stats[label, :4])
        y, x = gy * _TILE, gx * _TILE
        bh, bw = min(h, (gy + gh) * _TILE) - y, min(w, (gx + gw) * _TILE) - x
        yield (y, x, bh, bw), (max(0, y - radius), min(h, y + bh + radius), max(0, x - radius),
                               min(w, x + bw + radius))


def texture_correlation_at(image: np.ndarray, reference: np.ndarray, image_variance: np.ndarray,
                           flat: np.ndarray, radius: int = 3,
                           mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`texture_correlation` at the pixels ``flat`` (flat indices, e.g. ``np.flatnonzero(mask)``) only:
    ``rho`` and ``snr^2`` there, in ``flat``'s order -- the same values, at a cost that grows with the area of
    the boxes around the pixels' groups, not with the frame's.

    Each group's bounding box, grown by the window's half-width (clipped at the image's border, where the
    mirrored border is then the image's own), is box-filtered on its own: every window of a pixel inside the
    box lies inside its crop, so no crop border enters a value used. (Boxes of two groups may overlap: a pixel
    in both is computed twice, to the same value.)"""
    image, reference, image_variance = (np.asarray(a, np.float32) for a in (image, reference, image_variance))
    flat = np.asarray(flat, np.int64)
    h, w = image.shape[:2]
    k = 2 * int(radius) + 1
    rho_map = np.empty(h * w, np.float32)   # only ``flat``'s entries are written and read
    snr_map = np.empty(h * w, np.float32)
    if flat.size == 0:
        return rho_map[:0], snr_map[:0]
    fy, fx = flat // w, flat % w
    for (y, x, bh, bw), (y0, y1, x0, x1) in _regions(flat, (h, w), int(radius)):
        im, rf = image[y0:y1, x0:x1], reference[y0:y1, x0:x1]
        # the pixels of ``flat`` in this box
        inside = (fy >= y) & (fy < y + bh) & (fx >= x) & (fx < x + bw)
        iy, ix = fy[inside], fx[inside]
        if mask is None:
            means = _window_means(im, rf, k, None)[iy - y0, ix - x0]
        else:   # the sums over the crop, the means at its pixels of ``flat`` only
            sums, count = _masked_window_sums(im, rf, k, mask[y0:y1, x0:x1])
            means = _masked_means(sums[iy - y0, ix - x0], count[iy - y0, ix - x0], k)
        rho, snr2 = _correlation_from_means(means, image_variance[iy, ix])
        rho_map[flat[inside]] = rho
        snr_map[flat[inside]] = snr2
    return rho_map[flat], snr_map[flat]


def _evidence_of(rho: np.ndarray, snr2: np.ndarray, min_snr: float, cast_correlation: float,
                 object_correlation: float) -> np.ndarray:
    textured = snr2 >= float(min_snr) ** 2
    out = np.zeros(rho.shape, np.uint8)
    out[textured & (rho >= cast_correlation)] = EVIDENCE_CAST
    out[textured & (rho < object_correlation)] = EVIDENCE_OBJECT
    return out


def texture_evidence(image, reference, image_variance, radius: int = 3, min_snr: float = 2.0,
                     cast_correlation: float = 0.6, object_correlation: float = 0.3,
                     where: np.ndarray | None = None) -> np.ndarray:
    """Evidence per pixel (uint8): 0 none (flat window or in between), 1 cast (the reference's texture, scaled),
    2 object (not the reference's texture). ``where`` (H, W) bool: only there (0 elsewhere), computed only
    around those pixels (:func:`texture_correlation_at`)."""
    if where is None:
        rho, snr2 = texture_correlation(image, reference, image_variance, radius)
        return _evidence_of(rho, snr2, min_snr, cast_correlation, object_correlation)
    flat = np.flatnonzero(where)
    out = np.zeros(np.shape(where), np.uint8)
    rho, snr2 = texture_correlation_at(image, reference, image_variance, flat, radius)
    out.ravel()[flat] = _evidence_of(rho, snr2, min_snr, cast_correlation, object_correlation)
    return out


class SweptShare:
    """Where the window is flat the pixel has no evidence; the scene has, from its textured pixels: of the swept
    pixels with evidence, the share that showed the reference's texture (cast), forgotten exponentially,

        p_cast = sum_t w^(T-t) cast_t / sum_t w^(T-t) (cast_t + object_t),     w = 1 - forgetting,

    says what a swept pixel in this scene usually is -- an attached cast shadow (people's, cars' beside them) or
    the object's own dark part (dark cars on a grey road). Flat swept pixels go with the majority: shadow when
    ``p_cast > 0.5`` (``decide``), change otherwise; before ``min_evidence`` (weighted) pixels with evidence, change
    (the outline stands)."""

    def __init__(self, forgetting: float = 0.01, min_evidence: float = 200.0):
        self.forgetting, self.min_evidence = float(forgetting), float(min_evidence)
        self.cast = 0.0
        self.object = 0.0

    def update(self, cast: int, obj: int) -> None:
        keep = 1.0 - self.forgetting
        self.cast = keep * self.cast + float(cast)
        self.object = keep * self.object + float(obj)

    @property
    def p_cast(self) -> float:
        total = self.cast + self.object
        return self.cast / total if total > 0 else float("nan")

    def flat_is_shadow(self) -> bool:
        return self.cast + self.object >= self.min_evidence and self.p_cast > 0.5

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The running counts, as plain arrays for a saved scene state."""
        return {"attached_cast": np.array(self.cast), "attached_object": np.array(self.object)}

    def restore_state(self, state) -> None:
        """Put back :meth:`state_arrays`' counts; a state without them (older) leaves the counts as they are."""
        if "attached_cast" in state and "attached_object" in state:
            self.cast, self.object = float(state["attached_cast"]), float(state["attached_object"])


def swept_regions(swept: np.ndarray, sure: np.ndarray, change: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The connected regions (8-connected) of the ``swept`` pixels and, per region, the share of its outer ring
    (the pixels 8-adjacent to it, outside it) that is *not* the object's sure change: ``(labels, contact, n)``,
    ``labels`` (H, W) int32 (0 outside every region), ``contact`` (n,) float (index 0 unused). A ring pixel is
    sure change (``sure``: change before the outline steps) or not changed at all (``~change``: the unchanged
    scene, or shadow beyond the outline). A cast shadow attached to its object touches the object at one end and
    lies on the scene everywhere else (contact near 1); an object's own dark part lies inside its object
    (a car's window: contact near 0). Cost: one labelling and one 3x3 dilation of the caller's crop."""
    swept = np.asarray(swept, bool)
    n, labels = cv2.connectedComponents(swept.astype(np.uint8), connectivity=8)
    # each ring pixel takes the label of a region beside it (regions are not 8-adjacent, so at most two
    # labels meet only across a one-pixel gap: the larger is taken)
    grown = cv2.dilate(labels.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
    ring = (grown > 0) & ~swept
    owner = grown[ring]
    on_sure = np.asarray(sure, bool)[ring]
    off = ~np.asarray(change, bool)[ring]
    sure_count = np.bincount(owner[on_sure], minlength=n).astype(float)
    scene_count = np.bincount(owner[off & ~on_sure], minlength=n).astype(float)
    contact = scene_count / np.maximum(scene_count + sure_count, 1.0)
    return labels.astype(np.int32), contact, int(n)


def attached_shadow_step(change: np.ndarray, swept: np.ndarray, image, reference, image_variance,
                         radius: int = 3, min_snr: float = 2.0, cast_correlation: float = 0.6,
                         object_correlation: float = 0.3, mode: str = "object",
                         details: dict | None = None, share: SweptShare | None = None,
                         sure: np.ndarray | None = None, min_contact: float = 0.5,
                         min_textured: float = 0.25, edge_aware: bool = False) -> np.ndarray:
    """The change mask after the evidence on the ``swept`` pixels (shadow-like pixels the outline step made
    change): ``mode="object"`` (default) keeps as change those whose window has texture but not the reference's
    (``rho < cast_correlation``) and gives every other back to the shadow (the pixel test said shadow; nothing
    contradicts it); ``mode="cast"`` gives back only those with *cast* evidence (the outline stands where there is
    none); ``mode="scene"`` (with ``share``): textured pixels by their evidence (cast -> shadow, otherwise
    change), flat ones by the scene's majority (:class:`SweptShare`), which this frame's evidence then updates.
    Returns the new change mask (the caller labels the returned pixels shadow: they passed the shadow test)."""
    if mode not in ("object", "cast", "scene", "region"):
        raise ValueError(f"attached_shadow_step: mode must be 'object', 'cast', 'scene' or 'region', got {mode!r}")
    if mode == "scene" and share is None:
        raise ValueError("attached_shadow_step: mode 'scene' needs a SweptShare")
    if mode == "region" and sure is None:
        raise ValueError("attached_shadow_step: mode 'region' needs the sure change mask")
    change = np.asarray(change, bool)
    flat = np.flatnonzero(np.asarray(swept, bool) & change)
    if flat.size == 0:
        return change
    # evidence at the swept pixels only (texture_correlation_at); with mode "object" a textured window is the
    # object's unless it shows the reference's texture: the in-between band (chance correlations of a small
    # window) is not taken as a shadow
    # edge-aware: each window over the shadow-like pixels only (``swept``: the object's sure change and the
    # unchanged scene beyond the shadow's edge left out), so that a window beside the object's boundary or
    # across the penumbra sees only the one attenuation of the region it is in
    rho, snr2 = texture_correlation_at(image, reference, image_variance, flat, radius,
                                       mask=np.asarray(swept, bool) if edge_aware else None)
    evidence = _evidence_of(rho, snr2, min_snr, cast_correlation,
                            object_correlation if mode == "cast" else cast_correlation)
    if mode == "cast":
        cast = evidence == EVIDENCE_CAST
    elif mode == "object":
        cast = evidence != EVIDENCE_OBJECT
    elif mode == "region":
        labels, contact, n = swept_regions(np.asarray(swept, bool) & change, sure, change)
        owner = labels.ravel()[flat]
        n_cast = np.bincount(owner[evidence == EVIDENCE_CAST], minlength=n)
        n_object = np.bincount(owner[evidence == EVIDENCE_OBJECT], minlength=n)
        size = np.bincount(owner, minlength=n)
        textured = (n_cast + n_object) >= np.maximum(min_textured * size, 1)
        region_cast = np.where(textured, n_cast > n_object, contact >= min_contact)
        cast = region_cast[owner]
    else:
        flat_shadow = share.flat_is_shadow()
        cast = (evidence == EVIDENCE_CAST) | ((evidence == EVIDENCE_NONE) & flat_shadow)
        share.update(int(np.count_nonzero(evidence == EVIDENCE_CAST)),
                     int(np.count_nonzero(evidence == EVIDENCE_OBJECT)))
    out = change.copy()
    out.ravel()[flat[cast]] = False
    if details is not None:   # as maps: the evidence at the swept pixels (0 elsewhere), the pixels given back
        evidence_map = np.zeros(change.shape, np.uint8)
        evidence_map.ravel()[flat] = evidence
        cast_map = np.zeros(change.shape, bool)
        cast_map.ravel()[flat[cast]] = True
        details["attached_evidence"] = evidence_map
        details["attached_cast"] = cast_map
    return out
