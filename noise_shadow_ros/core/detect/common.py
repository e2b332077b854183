"""Shared pieces of detection: label values, confidence levels, noise tables, input validation.

Label values follow CDnet (changedetection.net) so that any CDnet tool reads our label images:
0 unchanged, 50 shadow, 170 unknown (no decision possible), 255 scene change.
"""
from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

LABEL_UNCHANGED = 0
LABEL_SHADOW = 50
LABEL_OUTSIDE_ROI = 85  # CDnet ground truth only; never produced by the detector
LABEL_UNKNOWN = 170
LABEL_CHANGE = 255

__all__ = [
    "LABEL_UNCHANGED",
    "LABEL_SHADOW",
    "LABEL_OUTSIDE_ROI",
    "LABEL_UNKNOWN",
    "LABEL_CHANGE",
    "confidence_probability",
    "chi_square_bound",
    "confidence_for_false_alarms",
    "NoiseTable",
    "as_rgb_float",
    "select_lines",
    "offset_pattern_sigma",
    "temporal_variance_scale",
    "aligned_empty",
]


def aligned_empty(shape: tuple[int, ...], dtype: Any, align: int = 64) -> np.ndarray:
    """``np.empty(shape, dtype)`` whose data starts on an ``align``-byte boundary (a cache line by default).

    numpy aligns its buffers to 16 bytes only, so a 64-byte per-pixel row of a gathered table straddles two
    cache lines three times in four; aligned, each gathered pixel costs one line."""
    dtype = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    raw = np.empty(count * dtype.itemsize + align, dtype=np.uint8)
    start = (-raw.ctypes.data) % align
    return raw[start:start + count * dtype.itemsize].view(dtype).reshape(shape)


def confidence_probability(confidence: float) -> float:
    """Two-sided probability of a ``confidence``-sigma interval of a normal variable: ``erf(k / sqrt 2)``.

    >>> round(confidence_probability(2.0), 4)
    0.9545
    """
    confidence = float(confidence)
    if not np.isfinite(confidence) or confidence <= 0:
        raise ValueError(f"confidence must be a positive number of standard deviations, got {confidence!r}")
    return math.erf(confidence / math.sqrt(2.0))


@functools.lru_cache(maxsize=256)
def chi_square_bound(confidence: float, dof: int) -> float:
    """The chi-square quantile with ``dof`` degrees of freedom at the probability of a ``confidence``-sigma
    interval, so that a ``dof``-dimensional Mahalanobis test keeps the same coverage as the one-channel
    ``k``-sigma test: for ``k = 2`` and one degree of freedom it is exactly ``k**2 = 4``. Cached: the
    detectors ask for it on every frame.

    >>> round(chi_square_bound(2.0, 1), 6), round(chi_square_bound(2.0, 3), 3)
    (4.0, 8.025)
    """
    return _chi_square_bound(float(confidence), int(dof))


@functools.lru_cache(maxsize=256)
def _chi_square_bound(confidence: float, dof: int) -> float:
    from scipy.stats import chi2

    confidence_probability(confidence)  # validates
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof!r}")
    if dof == 1:
        return float(confidence) ** 2
    # isf of the tail keeps precision at high confidence (1 - p underflows slowly)
    return float(chi2.isf(math.erfc(float(confidence) / math.sqrt(2.0)), dof))


@functools.lru_cache(maxsize=256)
def confidence_for_false_alarms(false_alarms_per_frame: float, pixels: int) -> float:
    """The confidence level (in sigma) whose per-pixel false-alarm probability is
    ``false_alarms_per_frame / pixels``: a per-frame false-alarm budget for a test done on every pixel
    (SPEC section 4). One expected false pixel in a 640x480 frame gives about 4.65 sigma.

    >>> round(confidence_for_false_alarms(1.0, 640 * 480), 2)
    4.65
    """
    from scipy.stats import norm

    if not false_alarms_per_frame > 0:
        raise ValueError(f"false_alarms_per_frame must be > 0, got {false_alarms_per_frame!r}")
    if pixels < 1:
        raise ValueError(f"pixels must be >= 1, got {pixels!r}")
    alpha = min(float(false_alarms_per_frame) / float(pixels), 0.999)
    return float(norm.isf(alpha / 2.0))


class NoiseTable:
    """Temporal noise variance per channel on every integer DN, from any :class:`TemporalNoise`.

    ``variance[c, v]`` is ``sigma_temporal(c, v + offset_c) ** 2`` for ``v = 0 .. max_value`` (float32), ``v``
    a value above the black level ``offset`` (DN, per channel; 0 by default); values are looked up at the
    nearest DN, clipped to the range. Built once per noise model (three vectorised calls of the model).
    """

    def __init__(self, noise: Any, offset: Any = 0.0, variance_scale: Any = None):
        for name in ("sigma_temporal", "max_value"):
            if not hasattr(noise, name):
                raise ValueError(f"noise model {type(noise).__name__} has no '{name}' (see core/protocols.py)")
        self.max_value = float(noise.max_value)
        if not np.isfinite(self.max_value) or self.max_value < 1:
            raise ValueError(f"noise model max_value must be >= 1, got {noise.max_value!r}")
        channels = list(getattr(noise, "channels", ("R", "G", "B")))
        if len(channels) not in (1, 3):
            raise ValueError(f"noise model must have 1 or 3 channels, got {channels!r}")
        offset = np.broadcast_to(np.asarray(offset, dtype=np.float64), (3,))
        if not np.all(np.isfinite(offset)) or np.any(offset < 0) or np.any(offset >= self.max_value):
            raise ValueError(f"black level must be in [0, max_value), got {offset.tolist()}")
        self.offset = offset.copy()
        scale = temporal_variance_scale(noise) if variance_scale is None else variance_scale
        self.variance_scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
        self.size = int(round(self.max_value)) + 1
        values = np.arange(self.size, dtype=np.float64)
        rows = []
        for c in range(3):
            index = c if len(channels) == 3 else 0
            # the noise of a black-subtracted value v is the camera's at v + black level
            raw = np.minimum(values + offset[c], self.max_value)
            sigma = np.broadcast_to(np.asarray(noise.sigma_temporal(index, raw), dtype=np.float64), values.shape)
            if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
                bad = values[~(np.isfinite(sigma) & (sigma > 0))][:3]
                raise ValueError(
                    f"noise model sigma_temporal(channel {channels[index]!r}) must be finite and > 0, "
                    f"fails at DN {bad.tolist()}"
                )
            rows.append(sigma ** 2 * self.variance_scale[c])
        self.variance = np.ascontiguousarray(np.stack(rows), dtype=np.float32)
        self._flat = self.variance.ravel()

    def index(self, values: np.ndarray) -> np.ndarray:
        """Nearest-DN index of ``values``, clipped to ``0 .. max_value`` (int32)."""
        return np.clip(np.rint(values), 0, self.size - 1).astype(np.int32)

    def lookup(self, values: np.ndarray) -> np.ndarray:
        """Variance of each value of ``values`` (..., 3), per channel in the last axis."""
        index = self.index(values)
        index += (np.arange(3, dtype=np.int32) * self.size)
        return self._flat[index]

    def lookup_channel(self, channel: int, values: np.ndarray) -> np.ndarray:
        """Variance of channel ``channel`` at ``values`` (any shape)."""
        return self.variance[channel][self.index(values)]


def as_rgb_float(image: Any, what: str) -> np.ndarray:
    """Validate an ``(H, W, 3)`` image (any real dtype) and return it as C-contiguous float32."""
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"{what} must be an (H, W, 3) RGB image, got shape {array.shape}")
    if array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{what} is empty: shape {array.shape}")
    if not (np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
        raise ValueError(f"{what} must have a numeric dtype, got {array.dtype}")
    out = np.ascontiguousarray(array, dtype=np.float32)
    if np.issubdtype(array.dtype, np.floating) and not np.all(np.isfinite(out)):
        raise ValueError(f"{what} contains NaN or infinite values")
    return out


def select_lines(illuminant: Any, lines: Any) -> Any:
    """The set of calibration lines to use: ``"interpolated"`` (131, 5.6), ``"chart"`` (19, 4.3.1.2), or a
    :class:`ShadowLines`-like object itself. Validates ``ambient``/``lit`` shapes and positive green."""
    if isinstance(lines, str):
        if lines == "interpolated":
            chosen = getattr(illuminant, "interpolated", None)
        elif lines == "chart":
            chosen = getattr(illuminant, "lines", None)
        else:
            raise ValueError(f"lines must be 'interpolated' or 'chart' (or a ShadowLines), got {lines!r}")
        if chosen is None:
            raise ValueError(f"illuminant profile has no {lines!r} shadow lines")
    else:
        chosen = lines
    ambient = np.asarray(getattr(chosen, "ambient", None), dtype=np.float64)
    lit = np.asarray(getattr(chosen, "lit", None), dtype=np.float64)
    if ambient.ndim != 2 or ambient.shape[1:] != (3,) or lit.shape != ambient.shape or len(lit) < 1:
        raise ValueError(
            f"shadow lines need ambient and lit arrays of shape (N, 3), got {ambient.shape} and {lit.shape}"
        )
    if np.any(ambient[:, 1] <= 0) or np.any(lit[:, 1] <= 0):
        raise ValueError("shadow lines must have green > 0 at both ends (band ratios divide by green, 4.14)")
    if np.any(ambient <= 0) or np.any(lit <= 0):
        raise ValueError("shadow lines must have all channels > 0 at both ends (log band ratios, 4.17)")
    return chosen


def _per_channel(value: Any) -> np.ndarray | None:
    if value is None:
        return None
    if isinstance(value, dict):
        value = [value.get(ch) for ch in ("R", "G", "B")]
        if any(v is None for v in value):
            return None
    try:
        out = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()
    except (TypeError, ValueError):
        return None
    return out if np.all(np.isfinite(out)) and np.all(out >= 0) else None


def offset_pattern_sigma(noise: Any) -> np.ndarray:
    """Standard deviation (DN, per channel) of the camera's *offset* fixed pattern: DSNU and column offsets
    (3.3), ``sqrt(dsnu^2 + column_offset^2)``, from ``noise.emva1288`` / ``noise.components`` (a measured
    NoiseProfile) or ``noise.truth()`` (the simulator's CameraModel); zeros when the model does not say.

    A pixel's fixed offset ``o`` is the same in both images, so it cancels in the change test, but not in a
    shadow's prediction: ``C = r (ref - o) + o`` differs from ``r ref`` by ``(1 - r) o``.
    """
    source = dict(getattr(noise, "emva1288", None) or {})
    components = getattr(noise, "components", None) or {}
    if not source and hasattr(noise, "truth"):
        try:
            source = dict(noise.truth())
        except Exception:  # pragma: no cover - a model without truth
            source = {}
    dsnu = _per_channel(source.get("dsnu_dn"))
    if dsnu is None and isinstance(components, dict):
        dsnu = _per_channel(components.get("dsnu"))
    column = _per_channel(source.get("column_offset_dn"))
    if column is None and isinstance(components, dict):  # a measured profile: NoiseComponents (3.3.5)
        column = _per_channel(components.get("column_offset_fpn"))
    total = np.zeros(3)
    if dsnu is not None:
        total += dsnu ** 2
    if column is not None:
        total += column ** 2
    return np.sqrt(total)


#: Variance / (mean of per-pixel std)^2 after a bilinear demosaic (NOISE_NOTES, thesis 3.21-3.25): the thesis's
#: temporal measure (3.37) is the mean of per-pixel standard deviations, factors 0.75 (G) / 0.73 (R, B) of the
#: raw noise; the root-mean-square (what a variance needs) has 0.79 / 0.75.
BILINEAR_STD_TO_VARIANCE = np.array([(0.75 / 0.73) ** 2, (0.79 / 0.75) ** 2, (0.75 / 0.73) ** 2])


def temporal_variance_scale(noise: Any) -> np.ndarray:
    """Factor (per channel) from ``sigma_temporal(...)**2`` to the per-pixel temporal *variance* that the
    change test and the shadow likelihood need.

    A noise model whose ``sigma_temporal`` is the thesis's measure -- the mean over pixels of per-pixel
    standard deviations (3.37): the simulator's ``CameraModel`` and profiles with ``estimator`` ``"truth"``
    or ``"thesis"`` -- under-states the variance of a demosaiced camera by 5-11 %
    (:data:`BILINEAR_STD_TO_VARIANCE`); the ``CameraModel`` says so itself (``demosaic_factor``). Profiles
    measured in the variance domain (``estimator="unbiased"``) need no factor.
    """
    if hasattr(noise, "demosaic_factor") and hasattr(noise, "temporal_noise"):
        try:
            std = np.asarray(noise.demosaic_factor("std"), dtype=np.float64)
            var = np.asarray(noise.demosaic_factor("variance"), dtype=np.float64)
            return np.broadcast_to((var / std) ** 2, (3,)).copy()
        except (TypeError, ValueError):  # pragma: no cover - another model
            return np.ones(3)
    estimator = getattr(noise, "estimator", None)
    camera = getattr(noise, "camera", None) or {}
    demosaic = camera.get("demosaic") if isinstance(camera, dict) else None
    if estimator in ("truth", "thesis") and demosaic not in (None, "none", "", False):
        return BILINEAR_STD_TO_VARIANCE.copy()
    return np.ones(3)
