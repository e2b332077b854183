"""The change test (thesis figure 5.11c): has a pixel changed by more than its noise explains?

Under "no change" the comparison pixel ``C`` and the reference pixel ``R`` (the mean of ``N`` frames)
see the same true value ``mu``, so per channel ``C - R ~ Normal(0, sigma_c(mu)^2 (1 + 1/N))``, with
``sigma_c`` the camera's temporal noise (evaluated at ``R``, the best estimate of ``mu``). Both images'
noise is combined; the thesis bounded the difference by the reference pixel's noise alone.

Two statistics, registered in :data:`CHANGE_TESTS`:

``"chi_square"`` (default)
    ``D^2 = sum_c (C_c - R_c)^2 / (sigma_c^2 (1 + 1/N))``, changed when ``D^2 > chi2_3(p)`` with
    ``p = erf(k / sqrt 2)`` the coverage of a ``k``-sigma interval. For Gaussian noise an unchanged pixel
    is flagged with probability exactly ``1 - p``: 4.55 % at ``k = 2``, on three channels together.
``"any_channel"``
    Changed when any channel differs by more than ``k`` standard deviations (the thesis's reading of
    figure 5.11c, per channel). With independent channels an unchanged pixel is flagged with
    probability ``1 - p^3``: 13.0 % at ``k = 2``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from .common import NoiseTable, chi_square_bound

__all__ = ["ChangeReference", "prepare_change_reference", "change_test", "changed_indices", "CHANGE_TESTS",
           "false_alarm_rate"]


@dataclass
class ChangeReference:
    """Per-reference state of the change test: the reference (float32) and ``1 / sigma`` per channel of
    the difference ``C - R`` under no change (float32, (H, W, 3)); integer bounds of the "surely unchanged"
    cube per confidence level and dtype are cached on first use (:func:`changed_indices`)."""

    reference: np.ndarray
    inverse_sigma: np.ndarray
    #: ``1 / sigma`` on every DN per channel (3, size) float32 and each reference pixel's noise index (P, 3)
    #: uint8 or uint16 (:meth:`~.common.NoiseTable.index`): ``inverse_sigma[p, c] ==
    #: inverse_sigma_table[c, level[p, c]]`` exactly, so the compiled full-frame test reads 3 or 6 bytes a
    #: pixel for ``1 / sigma`` instead of 12 (None: not available)
    inverse_sigma_table: np.ndarray | None = None
    level: np.ndarray | None = None
    _cubes: dict = field(default_factory=dict, repr=False)
    _rows: np.ndarray | None = field(default=None, repr=False)

    def cube(self, half_width: float, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel and channel the integer range ``[ceil(R - t sigma), floor(R + t sigma)]`` (in ``dtype``):
        an integer comparison value inside it differs from ``R`` by at most ``t`` sigma."""
        key = (round(float(half_width), 9), np.dtype(dtype).str)
        if key not in self._cubes:
            info = np.iinfo(dtype)
            reach = np.float32(half_width) / self.inverse_sigma
            low = np.clip(np.ceil(self.reference - reach), info.min, info.max).astype(dtype)
            high = np.clip(np.floor(self.reference + reach), info.min, info.max).astype(dtype)
            if len(self._cubes) > 8:
                self._cubes.clear()
            self._cubes[key] = (low, high)
        return self._cubes[key]

    def rows(self) -> np.ndarray:
        """Pixel-major (H*W, 6) float32: reference (3), 1 / sigma (3)."""
        if self._rows is None:
            self._rows = np.concatenate([self.reference.reshape(-1, 3), self.inverse_sigma.reshape(-1, 3)], axis=1)
        return self._rows


def prepare_change_reference(reference: np.ndarray, noise: NoiseTable, reference_frames: int = 1,
                             raw_reference: np.ndarray | None = None) -> ChangeReference:
    """Precompute the change test's per-pixel bounds for one reference image (float32 (H, W, 3), black level
    subtracted, as ``noise`` is indexed). The comparison is later subtracted from ``raw_reference`` (the
    reference before black-level subtraction, default ``reference``) so that raw images need no conversion.
    The per-DN table of ``1 / sigma`` and each pixel's index into it are kept for the compiled test."""
    if reference_frames < 1:
        raise ValueError(f"reference_frames must be >= 1, got {reference_frames!r}")
    # 1 / sigma on every DN, then each pixel's entry at its noise index (NoiseTable.lookup's nearest DN)
    table = np.ascontiguousarray((1.0 / np.sqrt(noise.variance * np.float32(1.0 + 1.0 / reference_frames)))
                                 .astype(np.float32))
    level = noise.index(reference)
    inverse_sigma = table[np.arange(3), level]
    raw = reference if raw_reference is None else raw_reference
    level = np.ascontiguousarray(level.reshape(-1, 3), dtype=np.uint8 if noise.size <= 256 else np.uint16)
    return ChangeReference(reference=np.ascontiguousarray(raw, dtype=np.float32), inverse_sigma=inverse_sigma,
                           inverse_sigma_table=table, level=level)


def _normalised_difference(state: ChangeReference, comparison: np.ndarray) -> np.ndarray:
    if comparison.dtype not in (np.uint8, np.uint16, np.float32):
        comparison = comparison.astype(np.float32)
    difference = cv2.subtract(comparison, state.reference, dtype=cv2.CV_32F)
    return cv2.multiply(difference, state.inverse_sigma)


_TILE_ROWS = 32  # rows per tile: the working arrays of a tile stay in cache (measured 1.7x at 640x480)
_ONES = np.ones((1, 3), dtype=np.float32)


def _chi_square(state: ChangeReference, comparison: np.ndarray, confidence: float) -> np.ndarray:
    if comparison.dtype not in (np.uint8, np.uint16, np.float32):
        comparison = comparison.astype(np.float32)
    h, w = comparison.shape[:2]
    d2 = np.empty((h, w), dtype=np.float32)
    for y in range(0, h, _TILE_ROWS):
        rows = slice(y, min(y + _TILE_ROWS, h))
        z = cv2.subtract(comparison[rows], state.reference[rows], dtype=cv2.CV_32F)
        cv2.multiply(z, state.inverse_sigma[rows], dst=z)
        cv2.multiply(z, z, dst=z)
        d2[rows] = cv2.transform(z, _ONES).reshape(-1, w)
    return d2 > np.float32(chi_square_bound(confidence, 3))


def _any_channel(state: ChangeReference, comparison: np.ndarray, confidence: float) -> np.ndarray:
    z = np.abs(_normalised_difference(state, comparison))
    return z.max(axis=2) > np.float32(confidence)


CHANGE_TESTS = {
    "chi_square": _chi_square,
    "any_channel": _any_channel,
}


def false_alarm_rate(statistic: str, confidence: float) -> float:
    """The share of unchanged pixels (Gaussian noise, correct noise model) that ``statistic`` flags.

    >>> round(false_alarm_rate("chi_square", 2.0), 4), round(false_alarm_rate("any_channel", 2.0), 4)
    (0.0455, 0.1304)
    """
    from .common import confidence_probability

    p = confidence_probability(confidence)
    if statistic == "chi_square":
        return 1.0 - p
    if statistic == "any_channel":
        return 1.0 - p ** 3
    raise ValueError(f"change test must be one of {sorted(CHANGE_TESTS)}, got {statistic!r}")


def change_test(state: ChangeReference, comparison: np.ndarray, confidence: float, statistic: str = "chi_square") -> np.ndarray:
    """Boolean (H, W) mask of pixels that differ from the reference by more than the ``confidence``-sigma
    bound of their noise (figure 5.11c); see the module docstring for the two statistics."""
    try:
        test = CHANGE_TESTS[statistic]
    except KeyError:
        raise ValueError(f"change test must be one of {sorted(CHANGE_TESTS)}, got {statistic!r}") from None
    if comparison.shape != state.reference.shape:
        raise ValueError(
            f"comparison image shape {comparison.shape} differs from the reference's {state.reference.shape}"
        )
    return test(state, comparison, confidence)


def changed_indices(state: ChangeReference, comparison: np.ndarray, confidence: float,
                    statistic: str = "chi_square", *, max_candidates: float = 0.2, valid: np.ndarray | None = None,
                    backend: str = "numpy") -> np.ndarray:
    """Flat indices (ascending, int64) of the changed pixels: the same decision as :func:`change_test`,
    faster on integer images.

    For ``uint8``/``uint16`` comparisons one ``cv2.inRange`` against per-pixel integer bounds settles most
    pixels: ``"any_channel"`` exactly (outside the ``k``-sigma cube = changed); ``"chi_square"`` for the pixels
    inside the cube of half-width ``sqrt(q / 3)`` sigma (surely ``D^2 <= q``), and ``D^2`` is computed only for
    the others -- unless they exceed ``max_candidates`` of the frame (low confidence), when the whole frame is
    computed instead. ``valid`` (bool (H, W), optional) keeps only decidable pixels. ``backend="numba"``
    makes the same decisions in one compiled pass (:func:`.kernels.changed_outside`); ``"numpy"`` is the
    reference implementation.
    """
    if statistic not in CHANGE_TESTS:
        raise ValueError(f"change test must be one of {sorted(CHANGE_TESTS)}, got {statistic!r}")
    if backend == "numba" and state.inverse_sigma_table is not None:  # else (a hand-made state): numpy
        return _changed_indices_numba(state, comparison, confidence, statistic, max_candidates, valid)
    if backend not in ("numba", "numpy"):
        raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
    index = _changed_indices_numpy(state, comparison, confidence, statistic, max_candidates)
    if valid is not None:
        index = index[np.asarray(valid, dtype=bool).reshape(-1)[index]]
    return index


def _inner_cube(confidence, max_candidates):
    """The half-width (sigma) of the integer cube inside which ``D^2 <= q`` surely holds, ``sqrt(q / 3)``; None
    when the share of unchanged pixels expected outside it exceeds ``max_candidates`` (low confidence: then
    the full computation is cheaper)."""
    half_width = np.sqrt(chi_square_bound(confidence, 3) / 3.0)
    expected = 1.0 - math.erf(half_width / math.sqrt(2.0)) ** 3
    return half_width if expected <= max_candidates else None


def _changed_indices_numpy(state, comparison, confidence, statistic, max_candidates):
    if comparison.dtype in (np.uint8, np.uint16) and comparison.shape == state.reference.shape:
        if statistic == "any_channel":
            low, high = state.cube(confidence, comparison.dtype)
            return np.flatnonzero(cv2.inRange(comparison, low, high) == 0)
        bound = chi_square_bound(confidence, 3)
        half_width = _inner_cube(confidence, max_candidates)
        candidates = None
        if half_width is not None:
            low, high = state.cube(half_width, comparison.dtype)
            candidates = np.flatnonzero(cv2.inRange(comparison, low, high) == 0)
        if candidates is not None and candidates.size <= max_candidates * comparison.shape[0] * comparison.shape[1]:
            if candidates.size == 0:
                return candidates
            rows = np.take(state.rows(), candidates, axis=0)
            c = np.take(comparison.reshape(-1, 3), candidates, axis=0).astype(np.float32)
            z = (c - rows[:, 0:3]) * rows[:, 3:6]
            z *= z
            d2 = z[:, 0] + z[:, 1] + z[:, 2]
            return candidates[d2 > np.float32(bound)]
    return np.flatnonzero(change_test(state, comparison, confidence, statistic))


def _changed_indices_numba(state, comparison, confidence, statistic, max_candidates, valid):
    from . import kernels

    if comparison.shape != state.reference.shape:
        raise ValueError(
            f"comparison image shape {comparison.shape} differs from the reference's {state.reference.shape}"
        )
    pixels = comparison.shape[0] * comparison.shape[1]
    if comparison.dtype not in (np.uint8, np.uint16, np.float32):
        comparison = comparison.astype(np.float32)  # as the reference code computes it
    flat = np.ascontiguousarray(comparison).reshape(-1, 3)
    reference = state.reference.reshape(-1, 3)
    valid_flat = _NO_MASK if valid is None else np.ascontiguousarray(valid, dtype=bool).reshape(-1)
    out = np.empty(pixels, dtype=np.int64)
    chi_square = statistic == "chi_square"
    bound = np.float32(chi_square_bound(confidence, 3) if chi_square else confidence)
    if comparison.dtype != np.float32:
        if not chi_square:
            low, high = state.cube(confidence, comparison.dtype)
            inside = cv2.inRange(comparison, low, high).reshape(-1)
            count, _ = kernels.changed_outside(inside, flat, state.rows(), bound, False, valid_flat, out)
            return out[:count]
        half_width = _inner_cube(confidence, max_candidates)
        if half_width is not None:
            low, high = state.cube(half_width, comparison.dtype)
            inside = cv2.inRange(comparison, low, high).reshape(-1)
            count, outside = kernels.changed_outside(inside, flat, state.rows(), bound, True, valid_flat, out)
            if outside <= max_candidates * pixels:
                return out[:count]
    count = kernels.changed_full(flat, reference, state.level, state.inverse_sigma_table, bound, chi_square,
                                 valid_flat, out)
    return out[:count]


_NO_MASK = np.zeros(0, dtype=bool)
