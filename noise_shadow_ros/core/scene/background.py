"""A shadow-free reference that maintains itself: the intrinsic image of the thesis's 6.1.2 and 6.2.2.

"The scene-change detection method [...] could be used to dynamically update a background image over the course of
a day [...] a background image that is free from any cast shadow" (thesis 6.2.2). Each frame's labels decide
per pixel:

- unchanged (0): running average ``B <- (1 - rate) B + rate I`` — slow changes of light are absorbed;
- shadow (50): the background keeps its value (it *is* the shadow-free value, the thesis's shadow-free image 4.3.1.3);
- shadow and change pixels follow the global drift of the unchanged pixels (``follow_global``: the median
  ratio frame / background there, on a fixed sub-grid of about 20000 pixels, per channel, at the same rate), so that a slow ramp of the light does not leave
  them behind;
- change (255) and unknown (170): otherwise kept, or absorbed at ``change_rate`` (0 by default) so that an object that stops
  for good can become background.

The background starts as the per-pixel temporal median of the first ``initial_frames`` frames.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

__all__ = ["SelfUpdatingBackground", "channel_rows", "lit_gain", "median_rows", "sample_step", "DRIFT_SAMPLES"]

LABEL_UNCHANGED, LABEL_SHADOW, LABEL_UNKNOWN, LABEL_CHANGE = 0, 50, 170, 255


def median_rows(a: np.ndarray) -> np.ndarray:
    """``np.median(a, axis=1)`` of a 2-D float array, to the bit, about ten times faster: one partition at the
    upper middle, the lower middle as the maximum below it (np.median partitions at both and at the end, for
    its NaN check). Input with NaN (or not 2-D float) goes to ``np.median`` itself."""
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[1] == 0 or not np.issubdtype(a.dtype, np.floating) or np.isnan(a).any():
        return np.median(a, axis=1)
    n = a.shape[1]
    half = n // 2
    part = np.partition(a, half, axis=1)
    if n % 2:
        return part[:, half].copy()
    return np.add(part[:, :half].max(axis=1), part[:, half]) / 2   # np.median's mean of the two, same dtype


def channel_rows(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The ``mask`` pixels of an (H, W, 3) image as one contiguous row per channel, (3, K): the same values as
    ``image[mask].T``, in the layout :func:`median_rows` partitions fastest."""
    return np.compress(np.asarray(mask).ravel(), image.transpose(2, 0, 1).reshape(3, -1), axis=1)


def lit_gain(ratio: np.ndarray, width: float = 0.1, bin_width: float = 0.01) -> np.ndarray:
    """Global per-channel gain (3,) from the ratios ``I / B`` (3, K) of well-exposed pixels, robust to a large
    cast shadow: a shadow only darkens, so the static lit population is the mode of the green log ratio at or
    above its median (a ``bin_width`` histogram over +-1 around the median, 5-bin smoothed). The gain is, per
    channel, the median ratio of the pixels whose green log ratio lies within ``width`` of that mode.

    The plain median (``median_rows``) is pulled down by the shadowed share: on ISTD's 114-5 pair, 38 % in
    shadow, it is 10-15 % low, this estimate 4 % (``bench/bench_istd.py``). With no shadow the two agree (the mode
    is then next to the median). Falls back to the median when fewer than 50 pixels are near the mode."""
    ratio = np.asarray(ratio)
    if ratio.ndim != 2 or ratio.shape[0] != 3:
        raise ValueError(f"lit_gain: ratio must be (3, K), got shape {ratio.shape}")
    if ratio.shape[1] == 0:
        raise ValueError("lit_gain: no pixels")
    if not np.issubdtype(ratio.dtype, np.floating):
        ratio = ratio.astype(np.float64)
    g = np.log(np.maximum(ratio[1], ratio.dtype.type(1e-6)))
    start = float(median_rows(g[None, :])[0])
    bins = int(round(2.0 / bin_width))
    code = ((g - ratio.dtype.type(start - 1.0)) * ratio.dtype.type(1.0 / bin_width)).astype(np.int64)
    code = code[(code >= 0) & (code < bins)]  # astype truncates towards 0: -0.5 -> 0 joins bin 0 (harmless)
    hist = np.bincount(code, minlength=bins).astype(np.float64)
    smooth = np.convolve(hist, np.ones(5) / 5.0, mode="same")
    first = bins // 2  # the median's bin
    mode_bin = first + int(np.argmax(smooth[first:]))
    mode = start - 1.0 + (mode_bin + 0.5) * bin_width
    near = np.abs(g - ratio.dtype.type(mode)) <= ratio.dtype.type(width)
    if np.count_nonzero(near) < 50:
        return median_rows(ratio)
    return median_rows(np.compress(near, ratio, axis=1))


#: The drift of the unchanged pixels is measured on a sub-grid of about this many pixels (:func:`sample_step`).
DRIFT_SAMPLES = 20000


def sample_step(shape, samples: int = DRIFT_SAMPLES) -> int:
    """The stride of a fixed sub-grid ``[::step, ::step]`` of an image of ``shape`` with at most about
    ``samples`` pixels (1 for images up to that size)."""
    return max(1, int(np.ceil(np.sqrt(shape[0] * shape[1] / float(samples)))))


class SelfUpdatingBackground:
    """A shadow-free background updated from the detector's labels.

    Parameters
    ----------
    rate : weight of the new frame at unchanged pixels (exponential forgetting; 1/rate frames of memory).
    change_rate : weight at changed/unknown pixels (0: never; e.g. 1e-3 absorbs an object parked for ~1000 frames).
    initial_frames : frames collected before the background exists (temporal median).

    Examples
    --------
    >>> bg = SelfUpdatingBackground(rate=0.5, initial_frames=1)
    >>> bg.add(np.full((1, 2, 3), 100.0))
    True
    >>> bg.update(np.full((1, 2, 3), 50.0), np.array([[0, 50]], np.uint8)); bg.background[0, :, 0].tolist()
    [75.0, 100.0]
    """

    def __init__(self, rate: float = 0.05, change_rate: float = 0.0, initial_frames: int = 10,
                 follow_global: bool = True, backend: str = "numpy"):
        if not 0.0 < rate <= 1.0:
            raise ValueError(f"rate must be in (0, 1], got {rate!r}")
        if not 0.0 <= change_rate <= 1.0:
            raise ValueError(f"change_rate must be in [0, 1], got {change_rate!r}")
        if int(initial_frames) < 1:
            raise ValueError(f"initial_frames must be >= 1, got {initial_frames!r}")
        self.rate = float(rate)
        self.change_rate = float(change_rate)
        self.initial_frames = int(initial_frames)
        self.follow_global = bool(follow_global)
        from . import kernels

        self.backend = kernels.resolve_backend(backend)   # "numba": the compiled pass (same result)
        self._pending: list[np.ndarray] = []
        self.background: np.ndarray | None = None
        self.updates = 0

    @property
    def ready(self) -> bool:
        return self.background is not None

    def initialise(self, frames: Sequence[np.ndarray] | Iterable[np.ndarray]) -> np.ndarray:
        """Set the background to the per-pixel temporal median of ``frames``."""
        stack = np.stack([np.asarray(f, dtype=np.float32) for f in frames], axis=0)
        if stack.shape[0] == 0:
            raise ValueError("initialise: no frames")
        self.background = np.median(stack, axis=0).astype(np.float32)
        self._pending = []
        return self.background

    def add(self, frame: np.ndarray) -> bool:
        """Collect a frame for the initial median; True once the background exists."""
        if self.ready:
            return True
        self._pending.append(np.asarray(frame, dtype=np.float32))
        if len(self._pending) >= self.initial_frames:
            self.initialise(self._pending)
        return self.ready

    def update(self, frame: np.ndarray, labels: np.ndarray, variance: tuple | None = None) -> np.ndarray:
        """Blend ``frame`` into the background where ``labels`` say unchanged (and at ``change_rate`` where
        change/unknown); shadow pixels keep the background. Returns the background (float32).

        ``variance``: ``(pixel_variance, camera_variance, rate)`` -- each pixel's own variance beyond the camera
        noise (H, W, 3) float32, updated in place first at the unchanged pixels as a running average (``rate``)
        of ``max(d^2 - camera_variance, 0)``, ``d`` the frame's difference from the background before this
        update and ``camera_variance`` (H, W, 3) the camera's temporal noise variance at the background (leaves
        in wind: :class:`~.pipeline.VideoPipeline`'s ``dynamic_variance``)."""
        if not self.ready:
            raise ValueError("update: the background is not initialised yet (add() or initialise() first)")
        frame = np.asarray(frame, dtype=np.float32)
        labels = np.asarray(labels)
        if frame.shape != self.background.shape:
            raise ValueError(f"frame shape {frame.shape} != background shape {self.background.shape}")
        if labels.shape != frame.shape[:2]:
            raise ValueError(f"labels shape {labels.shape} != image shape {frame.shape[:2]}")
        if self.backend == "numba" and frame.ndim == 3 and frame.shape[2] == 3 and self._update_compiled(
                frame, labels, variance):
            self.updates += 1
            return self.background
        unchanged = labels == LABEL_UNCHANGED
        if variance is not None:
            pixel_variance, camera, rate = variance
            d = frame - self.background
            excess = np.maximum(d * d - camera, 0.0)
            # the running average at unchanged pixels only (same arithmetic as indexing them, whole-image)
            step = rate * (excess - pixel_variance)
            np.add(pixel_variance, step, out=pixel_variance, where=unchanged[..., None])
        factor = self._drift_factor(frame, unchanged) if self.follow_global and frame.ndim == 3 else None
        if factor is not None:
            kept = ~unchanged
            np.multiply(self.background, factor, out=self.background, where=kept[..., None])
        weight = np.zeros(labels.shape, np.float32)
        weight[unchanged] = self.rate
        if self.change_rate > 0:
            weight[(labels == LABEL_CHANGE) | (labels == LABEL_UNKNOWN)] = self.change_rate
        w = weight[..., None] if frame.ndim == 3 else weight
        self.background += w * (frame - self.background)
        self.updates += 1
        return self.background

    def _drift_factor(self, frame: np.ndarray, unchanged: np.ndarray | None,
                      labels: np.ndarray | None = None) -> np.ndarray | None:
        """The scene's global drift (light, exposure) seen at unchanged pixels, applied to the pixels that keep
        their value (shadow, change) so that they do not fall behind a slow ramp: the per-channel median ratio
        ``frame / background`` over the unchanged pixels of a fixed sub-grid (:func:`sample_step`, at most
        about :data:`DRIFT_SAMPLES` pixels: a global median needs no more), as the factor
        ``1 + rate (drift - 1)`` (float32 (3,)); None when fewer than 50 grid pixels are unchanged or the
        median is not finite. ``labels`` (uint8, instead of ``unchanged``): the same by the compiled
        :func:`~.kernels.drift_rows`."""
        step = sample_step(frame.shape)
        if labels is not None:     # the compiled path: the unchanged grid pixels' ratios in one pass
            from . import kernels

            ratio = kernels.drift_rows(frame, self.background, labels, step)
            if ratio.shape[1] < 50:
                return None
        else:
            grid = unchanged[::step, ::step]
            if np.count_nonzero(grid) < 50:
                return None
        with np.errstate(divide="ignore", invalid="ignore"):
            if labels is None:
                ratio = frame[::step, ::step] / np.maximum(self.background[::step, ::step], 1e-3)
                ratio = channel_rows(ratio, grid)  # the unchanged pixels' ratios
            if ratio.shape[1] >= 600 and not np.isnan(ratio).any():
                drift = median_rows(ratio)                # what nanmedian computes when nothing is NaN
            else:
                drift = np.nanmedian(ratio, axis=1)
        if not np.all(np.isfinite(drift)):
            return None
        return (1.0 + self.rate * (drift - 1.0)).astype(np.float32)

    def _update_compiled(self, frame: np.ndarray, labels: np.ndarray, variance) -> bool:
        """:meth:`update` by :mod:`.kernels` (False, nothing done, where the reference code must run: a NaN
        ratio, fewer than 600 unchanged pixels for the drift)."""
        from . import kernels

        if self.background.dtype != np.float32 or not self.background.flags.c_contiguous:
            return False
        frame = np.ascontiguousarray(frame, np.float32)
        labels = np.ascontiguousarray(labels, np.uint8)
        factor = self._drift_factor(frame, None, labels) if self.follow_global else None
        if variance is not None:
            pixel_variance, camera, rate = variance
            if pixel_variance.dtype != np.float32 or not pixel_variance.flags.c_contiguous:
                return False
            kernels.background_update(frame, self.background, labels, factor, self.rate, self.change_rate,
                                      pixel_variance, np.ascontiguousarray(camera, np.float32), rate)
        else:
            kernels.background_update(frame, self.background, labels, factor, self.rate, self.change_rate)
        return True
