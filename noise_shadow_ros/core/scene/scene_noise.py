"""Temporal noise estimated from the scene itself: no flats, no chart, the camera keeps watching its scene.

The thesis measures temporal noise on the grey panels of a chart over ``n`` frames (3.6, (3.37)): the spread of
one pixel over time at a given mean value. A fixed camera sees a mostly static scene, so the same measurement
can be taken on every pixel that stays static over a short window of frames:

1. per window of ``window`` frames, each pixel's temporal mean and variance (ddof = 1) per channel;
2. a first, robust per-bin (by mean value) noise variance: the **median** of the per-pixel variances divided by
   the median of ``chi2(n-1)/(n-1)`` — moving pixels are outliers and the median ignores them;
3. a pixel is *static* when, in every channel, its variance is below the 99.9 % point of
   ``sigma^2 chi2(n-1)/(n-1)`` and its first-half and second-half means and its least-squares slope are within 3.3
   standard errors of no change (no drift); the rejection mask is dilated by one pixel (partly covered edges of moving objects);
4. per bin, the mean variance of static pixels, corrected for the truncation at the 99.9 % point, is the
   temporal noise variance at the bin's mean value.

Bins accumulate over windows with exponential forgetting (``forgetting`` per window), so the curves follow slow
changes of scene and sensor temperature (thesis 3.7 and 6.2.1: "dynamically update its noise model").

The result (:class:`SceneNoise`) implements :class:`~noise_shadow_ros.core.protocols.TemporalNoise`, marked
``source = "scene-estimated"``; between populated bins it interpolates, outside them it follows a fitted
``sigma^2 = a + b * mean`` (read plus shot noise, (3.32)).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Sequence

import cv2
import numpy as np
from scipy import stats

__all__ = ["SceneNoise", "SceneNoiseEstimator", "estimate_scene_noise", "SCENE_NOISE_SCHEMA"]

SCENE_NOISE_SCHEMA = "noise_shadow_ros/scene_noise"


def _channel_index(channels: Sequence[str], channel) -> int:
    if isinstance(channel, str):
        try:
            return list(channels).index(channel)
        except ValueError:
            raise ValueError(f"unknown channel {channel!r}; this noise model has {list(channels)}") from None
    index = int(channel)
    if not 0 <= index < len(channels):
        raise ValueError(f"channel index {index} out of range for {len(channels)} channels")
    return index


@dataclass
class SceneNoise:
    """Temporal noise curves estimated from a scene (implements ``TemporalNoise``).

    ``centres[c]``, ``variance[c]``, ``counts[c]``: per populated bin of channel ``c``, the mean pixel value (DN),
    the temporal noise variance (DN^2) and the (forgetting-weighted) number of static pixel-windows behind it.
    """

    channels: Sequence[str]
    max_value: float
    centres: list
    variance: list
    counts: list
    window: int
    source: str = "scene-estimated"
    fit: list = field(default_factory=list)

    def __post_init__(self):
        if not self.fit:
            self.fit = [self._fit(c) for c in range(len(self.channels))]
        self.smooth = [self._smooth(c) for c in range(len(self.channels))]

    def _smooth(self, c: int) -> np.ndarray | None:
        """A quadratic in value fitted to the bins' variances (weights sqrt(count) / variance, bins more than a
        factor 1.5 off the fit dropped, twice): the curve that :meth:`sigma_temporal` returns in the populated
        range. Camera noise is smooth in value; single bins are not (few pixels, leftovers of motion)."""
        x, v, w = np.asarray(self.centres[c]), np.asarray(self.variance[c]), np.asarray(self.counts[c])
        if x.size < 4:
            return None
        use = np.ones(x.size, bool)
        coeff = None
        for _ in range(3):
            coeff = np.polyfit(x[use], v[use], 2, w=np.sqrt(w[use]) / np.maximum(v[use], 1e-9))
            fit = np.polyval(coeff, x)
            ratio = v / np.maximum(fit, 1e-9)
            new = (ratio < 1.5) & (ratio > 1 / 1.5)
            if np.count_nonzero(new) < 4 or np.array_equal(new, use):
                break
            use = new
        if np.any(np.polyval(coeff, np.linspace(x[0], x[-1], 32)) <= 0):
            return None
        return coeff

    def _fit(self, c: int) -> tuple[float, float]:
        x, v, w = np.asarray(self.centres[c]), np.asarray(self.variance[c]), np.asarray(self.counts[c])
        if x.size == 0:
            return (float("nan"), 0.0)
        if x.size == 1 or np.ptp(x) <= 0:
            return (float(v.mean()), 0.0)
        # weighted least squares of variance = a + b * mean, weights ~ count / variance^2 (equal relative error)
        weight = w / np.maximum(v, 1e-12) ** 2
        design = np.stack([np.ones_like(x), x], axis=1) * np.sqrt(weight)[:, None]
        (a, b), *_ = np.linalg.lstsq(design, v * np.sqrt(weight), rcond=None)
        return (float(a), float(b))

    def populated_range(self, channel) -> tuple[float, float]:
        c = _channel_index(self.channels, channel)
        x = np.asarray(self.centres[c])
        return (float(x.min()), float(x.max())) if x.size else (float("nan"), float("nan"))

    def sigma_temporal(self, channel, value) -> np.ndarray:
        """Temporal noise standard deviation (DN) at mean pixel value ``value`` for ``channel`` (vectorised)."""
        c = _channel_index(self.channels, channel)
        value = np.asarray(value, dtype=np.float64)
        x, v = np.asarray(self.centres[c]), np.asarray(self.variance[c])
        if x.size == 0:
            raise ValueError(f"scene noise: channel {self.channels[c]} has no populated bins yet")
        coeff = self.smooth[c] if hasattr(self, "smooth") else None
        if coeff is None:
            sigma = np.sqrt(np.interp(value, x, v))
        else:
            sigma = np.sqrt(np.maximum(np.polyval(coeff, np.clip(value, x[0], x[-1])), 1e-9))
            v = np.array([np.polyval(coeff, x[0])] + [0.0] * (x.size - 2) + [np.polyval(coeff, x[-1])])
        a, b = self.fit[c]
        if x.size > 1 and np.isfinite(a):
            model = lambda m: np.maximum(a + b * m, 1e-6)  # noqa: E731
            low, high = value < x[0], value > x[-1]
            if np.any(low):
                sigma = np.where(low, np.sqrt(v[0]) * np.sqrt(model(value) / model(x[0])), sigma)
            if np.any(high):
                sigma = np.where(high, np.sqrt(v[-1]) * np.sqrt(model(value) / model(x[-1])), sigma)
        return sigma

    def to_document(self, camera: dict | None = None, inputs: Iterable = ()) -> dict:
        """A versioned YAML document (``source: scene-estimated``) for :func:`profile_io.save_yaml`."""
        from noise_shadow_ros.core.profile_io import camera_identity, provenance

        return {
            "schema": SCENE_NOISE_SCHEMA,
            "schema_version": 1,
            "source": self.source,
            "camera": camera if camera is not None else camera_identity("unknown"),
            "max_value": float(self.max_value),
            "window_frames": int(self.window),
            "channels": {
                name: {
                    "value": np.round(np.asarray(self.centres[c]), 4).tolist(),
                    "sigma_temporal": np.round(np.sqrt(np.asarray(self.variance[c])), 5).tolist(),
                    "count": np.round(np.asarray(self.counts[c]), 1).tolist(),
                    "fit_variance": {"read": self.fit[c][0], "shot": self.fit[c][1]},
                }
                for c, name in enumerate(self.channels)
            },
            "provenance": provenance(inputs, method="static pixels over a window, robust per-bin variance"),
        }

    @classmethod
    def from_document(cls, document: dict, source=None) -> "SceneNoise":
        from noise_shadow_ros.core.profile_io import ProfileError, check_schema, field as get

        check_schema(document, SCENE_NOISE_SCHEMA, [1], source=source)
        channels = get(document, "channels", dict, source=source)
        centres, variance, counts = [], [], []
        for name in channels:
            x = np.asarray(get(document, f"channels.{name}.value", list, source=source), dtype=float)
            s = np.asarray(get(document, f"channels.{name}.sigma_temporal", list, source=source), dtype=float)
            n = np.asarray(get(document, f"channels.{name}.count", list, source=source), dtype=float)
            if not (x.size == s.size == n.size):
                raise ProfileError("value, sigma_temporal and count differ in length", source=source,
                                   field_path=f"channels.{name}")
            if np.any(np.diff(x) <= 0):
                raise ProfileError("must be strictly increasing", source=source, field_path=f"channels.{name}.value")
            centres.append(x), variance.append(s**2), counts.append(n)
        return cls(
            channels=tuple(channels),
            max_value=get(document, "max_value", float, source=source, minimum=1.0),
            centres=centres,
            variance=variance,
            counts=counts,
            window=get(document, "window_frames", int, source=source, minimum=2),
            source=get(document, "source", str, source=source),
        )

    def to_noise_profile(self, camera: dict | None = None, samples: int = 64):
        """A :class:`~noise_shadow_ros.core.noise.profile.NoiseProfile` of these curves (estimator ``"external"``,
        ``provenance["source"] == "scene-estimated"``), sampled at ``samples`` values over each channel's populated range; the document
        (:meth:`to_document`) where that module is absent."""
        try:
            from noise_shadow_ros.core.noise.profile import NoiseProfile
        except ImportError:
            return self.to_document(camera)
        from noise_shadow_ros.core.profile_io import camera_identity, provenance

        values, sigmas = [], []
        for c in range(len(self.channels)):
            lo, hi = self.populated_range(c)
            x = np.linspace(lo, hi, samples)
            values.append(x)
            sigmas.append(self.sigma_temporal(c, x))
        return NoiseProfile.from_curves(
            camera if camera is not None else camera_identity("unknown"),
            np.asarray(values),
            np.asarray(sigmas),
            channels=tuple(self.channels),
            max_value=self.max_value,
            estimator="external",  # the profile schema's word for "not measured from flats here"
            provenance=provenance(method="static pixels over a window, robust per-bin variance",
                                  source=self.source),
        )


class SceneNoiseEstimator:
    """Accumulates temporal-noise curves from a live stream (or a bag), window by window.

    Parameters
    ----------
    channels : channel names.
    max_value : full scale (DN).
    window : frames per window (>= 4); shorter windows reject moving pixels better, longer ones give each pixel's
        variance more degrees of freedom.
    bins : value bins over ``0..max_value``.
    forgetting : weight lost per window by older windows (exponential forgetting; 0 keeps everything).
    min_count : a bin is *populated* once this many static pixel-windows (forgetting-weighted) fell into it.
    max_pixels : spatial subsampling so that at most this many pixels per frame are used.
    quantile : the variance rejection point (chi-square quantile).
    amortise : spread each window's processing over the frames that follow it (one of its seven steps per
        :meth:`update`, the same arithmetic), so that no frame carries the whole window: the window's statistics
        then count from the update that finishes them, a few frames after its last frame. :meth:`flush`
        finishes a pending window at once (e.g. at the end of a calibration).
    sync_every : with ``amortise``, every ``sync_every``-th window is still processed at once when its last
        frame arrives (the windows a caller reads the model after: :class:`~.pipeline.VideoPipeline` refreshes
        its noise model every ``refresh_windows`` windows, and reads it at the same frame as without
        ``amortise``); None: none.
    hold_sync : with ``sync_every``, such a window is not processed by :meth:`update` but held
        (:attr:`held`) for the caller to process with :meth:`process_held`, e.g. beside the frame path; until
        that is done, :meth:`update` may only buffer frames (fewer than ``window`` more: the next window must
        not complete).
    """

    def __init__(
        self,
        channels: Sequence[str] = ("R", "G", "B"),
        max_value: float = 255.0,
        window: int = 8,
        bins: int = 64,
        forgetting: float = 0.05,
        min_count: float = 200.0,
        max_pixels: int = 200_000,
        quantile: float = 0.999,
        amortise: bool = False,
        sync_every: int | None = None,
        hold_sync: bool = False,
    ):
        if int(window) < 4:
            raise ValueError(f"window must be >= 4 frames, got {window!r}")
        if int(bins) < 2:
            raise ValueError(f"bins must be >= 2, got {bins!r}")
        if not 0.0 <= forgetting < 1.0:
            raise ValueError(f"forgetting must be in [0, 1), got {forgetting!r}")
        if not 0.5 < quantile < 1.0:
            raise ValueError(f"quantile must be in (0.5, 1), got {quantile!r}")
        self.channels = tuple(channels)
        self.max_value = float(max_value)
        self.window = int(window)
        self.bins = int(bins)
        self.forgetting = float(forgetting)
        self.min_count = float(min_count)
        self.max_pixels = int(max_pixels)
        dof = self.window - 1
        self._median_factor = stats.chi2.ppf(0.5, dof) / dof
        self._reject_factor = stats.chi2.ppf(quantile, dof) / dof
        # E[X | X < q] / E[X] for X ~ chi2(k): F_{k+2}(q) / F_k(q)
        q = stats.chi2.ppf(quantile, dof)
        self._truncation = stats.chi2.cdf(q, dof + 2) / stats.chi2.cdf(q, dof)
        nc = len(self.channels)
        self._w = np.zeros((nc, self.bins))
        self._s = np.zeros((nc, self.bins))
        self._m = np.zeros((nc, self.bins))
        self._buffer: list[np.ndarray] = []
        self._frame_shape: tuple | None = None   # the full-size shape of the window's frames (before subsampling)
        self.windows = 0
        self.last_static_fraction = float("nan")
        self.amortise = bool(amortise)
        self.sync_every = None if sync_every is None else int(sync_every)
        self.hold_sync = bool(hold_sync)
        self.held: np.ndarray | None = None   # a sync window held for process_held (hold_sync)
        self._pending = None    # the steps of a window not yet processed (amortise)

    # -- streaming ---------------------------------------------------------------------------------------------
    def update(self, frame: np.ndarray) -> bool:
        """Add one frame; processes a window when ``window`` frames have arrived (with ``amortise``: advances the
        pending window by one step). True when a window's statistics were added by this call."""
        frame = np.asarray(frame)
        if frame.ndim == 2:
            frame = frame[..., None]
        if frame.shape[-1] != len(self.channels):
            raise ValueError(f"frame has {frame.shape[-1]} channels, the estimator {len(self.channels)}")
        if self._buffer and frame.shape != self._frame_shape:
            raise ValueError(f"frame shape {frame.shape} != earlier frames' {self._frame_shape}")
        self._frame_shape = frame.shape
        step = max(1, int(np.ceil(np.sqrt(frame.shape[0] * frame.shape[1] / self.max_pixels))))
        sub = frame[::step, ::step]
        # 8/16-bit frames are kept as they are (a quarter / half of float32's memory; the same values once the
        # window converts them)
        if sub.dtype in (np.uint8, np.uint16):
            compiled = _compiled() if frame.ndim == 3 and step > 1 else None
            self._buffer.append(sub.copy() if compiled is None else compiled.grid_copy(frame, step))
        else:
            self._buffer.append(np.asarray(sub, dtype=np.float32))
        done = self._advance() if self.amortise else False
        if len(self._buffer) < self.window:
            return done
        stack = np.stack(self._buffer, axis=0)
        self._buffer = []
        if not self.amortise:
            self.update_window(stack)
            return True
        done |= self.flush()          # a window shorter than its steps: the earlier one is finished first
        if self.sync_every and (self.windows + 1) % self.sync_every == 0:
            if self.hold_sync:
                self.held = stack
                return done
            self.update_window(stack)
            return True
        self._pending = self._window_steps(stack)
        return done

    def _advance(self) -> bool:
        """One step of the pending window; True when that finished it."""
        if self._pending is None:
            return False
        try:
            next(self._pending)
            return False
        except StopIteration:
            self._pending = None
            return True

    def process_held(self) -> bool:
        """Process the held sync window (``hold_sync``); True when there was one."""
        if self.held is None:
            return False
        stack, self.held = self.held, None
        self.update_window(stack)
        return True

    def flush(self) -> bool:
        """Finish the pending window (amortise) and a held one (hold_sync) now; True when there was one."""
        if self._pending is None:
            return self.process_held()
        for _ in self._pending:
            pass
        self._pending = None
        self.process_held()
        return True

    def update_window(self, stack: np.ndarray) -> None:
        """Process one window ``(n, H, W, C)`` of frames."""
        for _ in self._window_steps(stack):
            pass

    def _window_steps(self, stack: np.ndarray):
        """:meth:`update_window` as a generator: it yields between its steps (the amortised updates run one
        step each)."""
        compiled = _compiled()
        stack = np.asarray(stack)
        if compiled is None or stack.dtype not in (np.uint8, np.uint16, np.float32):
            stack = np.asarray(stack, dtype=np.float32)
        if stack.ndim == 3:
            stack = stack[..., None]
        n = stack.shape[0]
        if n != self.window:
            raise ValueError(f"window has {n} frames, expected {self.window}")
        nc = len(self.channels)
        half = n // 2
        t = np.arange(n, dtype=np.float32) - (n - 1) / 2.0
        if compiled is not None:
            # the per-pixel statistics in one compiled pass over the window (the same quantities, summed frame
            # by frame), in two bands of rows, one step each (the costliest step; halved, no frame carries it whole)
            mean, var, slope, drift, bin_index, top = yield from compiled.window_moments(stack, t, self.max_value,
                                                                                         self.bins, parts=2)
        else:
            mean = stack.mean(axis=0)                       # (H, W, C)
            var = stack.var(axis=0, ddof=1)
            yield
            # least-squares slope over the window (a moving penumbra or a slow ramp), in DN per frame
            slope = np.abs(np.tensordot(t, stack, axes=(0, 0))) / float(np.sum(t * t))
            drift = np.abs(stack[:half].mean(axis=0) - stack[n - half:].mean(axis=0))
            bin_index = np.clip((mean / self.max_value * self.bins).astype(np.int64), 0, self.bins - 1)
            top = stack.max(axis=0)
        yield
        # robust first estimate per channel and bin: median of per-pixel variances / median of chi2(n-1)/(n-1)
        first = np.empty((nc, self.bins))
        for c in range(nc):  # loop over channels only; the work inside is vectorised
            if compiled is not None and var.dtype == np.float32:   # the same medians and counts, in one pass
                median, count = compiled.channel_binned_median(bin_index, var, c, self.bins)
                median = median / self._median_factor
            else:
                median = _binned_median(bin_index[..., c].ravel(), var[..., c].ravel(), self.bins) / self._median_factor
                count = np.bincount(bin_index[..., c].ravel(), minlength=self.bins)
            first[c] = _smooth_noise_curve(median, count, self.bins)
            yield
        if compiled is not None:
            bad_pixel = compiled.window_rejects(mean, var, slope, drift, bin_index, top, first, self._reject_factor,
                                                half, float(np.sum(t * t)), self.max_value)
        else:
            expected = np.stack([first[c][bin_index[..., c]] for c in range(nc)], axis=-1)
            expected = np.maximum(expected, 1e-6)
            bad = var > self._reject_factor * expected
            bad |= drift > 3.3 * np.sqrt(expected * (2.0 / half))
            bad |= slope > 3.3 * np.sqrt(expected / float(np.sum(t * t)))
            bad |= (mean < 0.5) | (top >= self.max_value)    # clipped at black or saturated
            bad_pixel = np.any(bad, axis=-1).astype(np.uint8)
        bad_pixel = cv2.dilate(bad_pixel, np.ones((3, 3), np.uint8)).astype(bool)
        static = ~bad_pixel
        yield
        self.last_static_fraction = float(static.mean())
        keep = 1.0 - self.forgetting
        self._w *= keep
        self._s *= keep
        self._m *= keep
        if compiled is not None:
            # the static pixels' counts and sums per channel and bin in one pass (np.bincount's float64 sums in
            # the same pixel order: the same values)
            w, sv, sm = compiled.window_sums(bin_index, var, mean, static, self.bins)
            self._w += w
            self._s += sv
            self._m += sm
        else:
            for c in range(nc):
                idx = bin_index[..., c][static]
                self._w[c] += np.bincount(idx, minlength=self.bins)
                self._s[c] += np.bincount(idx, weights=var[..., c][static], minlength=self.bins)
                self._m[c] += np.bincount(idx, weights=mean[..., c][static], minlength=self.bins)
        self.windows += 1

    # -- the model ---------------------------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self.windows > 0 and bool(np.all((self._w >= self.min_count).sum(axis=1) >= 1))

    def model(self) -> SceneNoise:
        """A snapshot of the current noise curves (raises if a channel has no populated bin)."""
        centres, variance, counts = [], [], []
        for c, name in enumerate(self.channels):
            ok = self._w[c] >= self.min_count
            if not np.any(ok):
                raise ValueError(
                    f"scene noise: channel {name} has no bin with >= {self.min_count:g} static pixel-windows yet "
                    f"({self.windows} windows processed; last static fraction {self.last_static_fraction:.2f})"
                )
            w = self._w[c][ok]
            centres.append(self._m[c][ok] / w)
            variance.append(self._s[c][ok] / w / self._truncation)
            counts.append(w)
        return SceneNoise(self.channels, self.max_value, centres, variance, counts, self.window)

    def sigma_temporal(self, channel, value):
        return self.model().sigma_temporal(channel, value)


def _compiled():
    """The compiled window statistics (:mod:`.kernels`), or None without numba (the numpy code then runs)."""
    from . import kernels

    return kernels if kernels.AVAILABLE else None


def _binned_median(index: np.ndarray, values: np.ndarray, bins: int) -> np.ndarray:
    """Median of ``values`` per integer bin ``index`` (NaN for empty bins), vectorised with one sort (compiled,
    a counting sort by bin: :func:`~.kernels.binned_median`, the same medians)."""
    compiled = _compiled()
    if compiled is not None and values.dtype in (np.float32, np.float64):
        return compiled.binned_median(index, values, bins)
    # values sorted within bins: sort by value, then a stable sort by bin (int16: a radix sort); the same
    # sorted values per bin as a lexsort on (index, value), three times faster
    order = np.argsort(values)
    key = index[order]
    order = order[np.argsort(key.astype(np.int16) if bins < 32768 else key, kind="stable")]
    index, values = index[order], values[order]
    counts = np.bincount(index, minlength=bins)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.full(bins, np.nan)
    ok = counts > 0
    lo = starts[ok] + (counts[ok] - 1) // 2
    hi = starts[ok] + counts[ok] // 2
    out[ok] = 0.5 * (values[lo] + values[hi])
    return out


def _smooth_noise_curve(median: np.ndarray, count: np.ndarray, bins: int) -> np.ndarray:
    """A smooth first noise curve over the bins: a quadratic in the bin index fitted to the per-bin medians by
    iteratively reweighted least squares (weights = pixel counts; bins more than twice above the fit — where most
    pixels of that value belong to moving objects — are dropped), never above the bin's own median."""
    x = np.arange(bins, dtype=np.float64)
    ok = np.isfinite(median) & (count > 0)
    if np.count_nonzero(ok) < 3:
        return _fill_bins(median[None, :])[0]
    use = ok.copy()
    fit = None
    for _ in range(4):
        w = np.sqrt(count[use].astype(np.float64))
        coeff = np.polyfit(x[use], median[use], 2, w=w)
        fit = np.maximum(np.polyval(coeff, x), 0.05 * np.nanmedian(median[ok]))
        new = ok & (median <= 2.0 * fit)
        if np.count_nonzero(new) < 3 or np.array_equal(new, use):
            break
        use = new
    return np.where(ok, np.minimum(median, fit), fit)


def _fill_bins(values: np.ndarray) -> np.ndarray:
    """Fill NaN bins by linear interpolation along the last axis (constant beyond the ends)."""
    out = values.copy()
    x = np.arange(values.shape[-1])
    for row in out.reshape(-1, values.shape[-1]):
        ok = np.isfinite(row)
        row[:] = np.interp(x, x[ok], row[ok]) if np.any(ok) else 1.0
    return out


def estimate_scene_noise(frames: Iterable[np.ndarray], **options) -> SceneNoise:
    """Scene-estimated temporal noise from a sequence of frames (see :class:`SceneNoiseEstimator`)."""
    estimator = SceneNoiseEstimator(**options)
    for frame in frames:
        estimator.update(frame)
    if estimator.windows == 0:
        raise ValueError(f"estimate_scene_noise: fewer frames than one window ({estimator.window})")
    return estimator.model()
