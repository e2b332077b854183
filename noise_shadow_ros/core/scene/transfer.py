"""Camera response: linearise encoded video before band ratios are formed, and carry noise through it.

The thesis switched gamma off (its 3.5, 4.3.1.3: "all digital effects such as gamma and colour balance were
disabled"), because the dual-illumination model (4.13) is linear in the share of direct light ``n`` only for a
linear response. Real video is gamma-encoded, so every pixel value ``E`` (encoded, DN) is first mapped to a linear
value ``L(E)`` on the same DN scale (``0..max_value``), and a noise level measured on encoded values becomes

    sigma_linear = sigma_encoded * |dL/dE|

(first-order propagation, the same rule the thesis uses for band ratios in (5.1)-(5.2)).

A transfer is named by a string: ``"linear"``, ``"srgb"`` (IEC 61966-2-1), ``"gamma:2.2"`` (``L = E**2.2`` on the
normalised scale) or ``"lut:PATH"`` / a path to a measured response curve: a text file with either one column
(the linear value for encoded values 0, 1, 2, ...) or two columns (encoded, linear), monotonic, on the DN scale
(or normalised to 0..1; then it is scaled by ``max_value``).

>>> t = transfer_from_name("srgb")
>>> round(float(t.linearise(np.array([128]), 255)[0]), 3)
55.044
>>> round(float(t.encode(t.linearise(np.array([128.0]), 255), 255)[0]), 3)
128.0
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "Transfer",
    "LinearTransfer",
    "SRGBTransfer",
    "GammaTransfer",
    "LutTransfer",
    "TRANSFER_FUNCTIONS",
    "transfer_from_name",
    "linearise",
    "encode",
    "transfer_derivative",
    "linear_sigma",
    "LinearisedNoise",
    "TabulatedNoise",
]


class Transfer:
    """A camera response ``L = f(E)`` on normalised values (0..1), applied on the DN scale ``0..max_value``.

    Subclasses implement ``_to_linear``, ``_to_encoded`` and ``_slope`` (``dL/dE``) on normalised floats.
    Integer input is mapped through a cached look-up table (one entry per code value).
    """

    name: str = "transfer"

    def _to_linear(self, e: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _to_encoded(self, l: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _slope(self, e: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __post_init__(self) -> None:
        self._luts: dict = {}

    def _lut(self, kind: str, max_value: float) -> np.ndarray:
        key = (kind, float(max_value))
        luts = self.__dict__.setdefault("_luts", {})
        if key not in luts:
            codes = np.arange(int(max_value) + 1, dtype=np.float64) / float(max_value)
            if kind == "linear":
                luts[key] = (self._to_linear(codes) * float(max_value)).astype(np.float32)
            else:
                luts[key] = self._slope(codes).astype(np.float32)
        return luts[key]

    @staticmethod
    def _check(image: np.ndarray, max_value: float) -> np.ndarray:
        if not (np.isfinite(max_value) and max_value > 0):
            raise ValueError(f"max_value must be a positive number, got {max_value!r}")
        return np.asarray(image)

    def _integer_lookup(self, image: np.ndarray, max_value: float) -> bool:
        return (
            np.issubdtype(image.dtype, np.integer)
            and float(max_value).is_integer()
            and max_value <= 65535
            and image.size > 64
        )

    def linearise(self, image: np.ndarray, max_value: float = 255.0) -> np.ndarray:
        """Linear DN-scale image (float32) from an encoded image (any dtype)."""
        image = self._check(image, max_value)
        if self._integer_lookup(image, max_value):
            if image.dtype == np.uint8 and int(max_value) >= 255:   # every code is in the table: no clip
                return self._lut("linear", max_value).take(image)
            return self._lut("linear", max_value)[np.clip(image, 0, int(max_value))]
        e = np.clip(image.astype(np.float64) / float(max_value), 0.0, 1.0)
        return (self._to_linear(e) * float(max_value)).astype(np.float32)

    def encode(self, linear: np.ndarray, max_value: float = 255.0) -> np.ndarray:
        """The inverse: encoded DN values (float) from linear DN values."""
        linear = self._check(linear, max_value)
        l = np.clip(np.asarray(linear, dtype=np.float64) / float(max_value), 0.0, 1.0)
        return self._to_encoded(l) * float(max_value)

    def derivative(self, image: np.ndarray, max_value: float = 255.0) -> np.ndarray:
        """``dL/dE`` at encoded values ``image`` (dimensionless: DN-scale linear per DN encoded)."""
        image = self._check(image, max_value)
        if self._integer_lookup(image, max_value):
            return self._lut("slope", max_value)[np.clip(image, 0, int(max_value))]
        e = np.clip(image.astype(np.float64) / float(max_value), 0.0, 1.0)
        return self._slope(e)

    def describe(self) -> str:
        return self.name


@dataclass
class LinearTransfer(Transfer):
    """Identity: the camera's output is already linear (the thesis's set-up)."""

    name: str = "linear"

    def _to_linear(self, e):
        return e

    def _to_encoded(self, l):
        return l

    def _slope(self, e):
        return np.ones_like(e)


@dataclass
class SRGBTransfer(Transfer):
    """The sRGB decoding function (IEC 61966-2-1:1999): linear toe below 0.04045, exponent 2.4 above."""

    name: str = "srgb"

    def _to_linear(self, e):
        return np.where(e <= 0.04045, e / 12.92, ((e + 0.055) / 1.055) ** 2.4)

    def _to_encoded(self, l):
        return np.where(l <= 0.0031308, l * 12.92, 1.055 * np.power(l, 1.0 / 2.4) - 0.055)

    def _slope(self, e):
        return np.where(e <= 0.04045, 1.0 / 12.92, (2.4 / 1.055) * ((e + 0.055) / 1.055) ** 1.4)


@dataclass
class GammaTransfer(Transfer):
    """A pure power law ``L = E**gamma`` on normalised values (``gamma`` is the *decoding* exponent, e.g. 2.2)."""

    gamma: float = 2.2
    name: str = ""

    def __post_init__(self):
        if not (np.isfinite(self.gamma) and 0.1 <= self.gamma <= 10.0):
            raise ValueError(f"gamma must be a number in [0.1, 10], got {self.gamma!r}")
        self.name = f"gamma:{self.gamma:g}"
        super().__post_init__()

    def _to_linear(self, e):
        return np.power(e, self.gamma)

    def _to_encoded(self, l):
        return np.power(l, 1.0 / self.gamma)

    def _slope(self, e):
        # d/dE E^g = g E^(g-1); at E = 0 with g > 1 this is 0, with g < 1 it is unbounded: clip to a finite value.
        with np.errstate(divide="ignore"):
            return np.minimum(self.gamma * np.power(np.maximum(e, 1e-6), self.gamma - 1.0), 1e6)


@dataclass
class LutTransfer(Transfer):
    """A measured response curve: monotonic samples ``(encoded, linear)`` on normalised values, interpolated
    piecewise linearly (and its slope piecewise constant between the samples, central differences at them)."""

    encoded: np.ndarray = field(default_factory=lambda: np.linspace(0, 1, 2))
    linear: np.ndarray = field(default_factory=lambda: np.linspace(0, 1, 2))
    name: str = "lut"

    def __post_init__(self):
        e = np.asarray(self.encoded, dtype=np.float64).ravel()
        l = np.asarray(self.linear, dtype=np.float64).ravel()
        if e.size != l.size or e.size < 2:
            raise ValueError(f"a response curve needs >= 2 (encoded, linear) pairs, got {e.size} and {l.size} values")
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(l))):
            raise ValueError("a response curve must contain finite numbers only")
        if np.any(np.diff(e) <= 0):
            raise ValueError("response curve: encoded values must be strictly increasing")
        if np.any(np.diff(l) < 0):
            raise ValueError("response curve: linear values must be non-decreasing (a camera response is monotonic)")
        self.encoded, self.linear = e, l
        self._slopes = np.gradient(l, e)
        super().__post_init__()

    def _to_linear(self, e):
        return np.interp(e, self.encoded, self.linear)

    def _to_encoded(self, l):
        # Flat stretches have no unique inverse: np.interp over a non-decreasing xp takes the first.
        return np.interp(l, self.linear, self.encoded)

    def _slope(self, e):
        return np.interp(e, self.encoded, self._slopes)

    @classmethod
    def from_file(cls, path: str | os.PathLike, max_value: float | None = None) -> "LutTransfer":
        """Load a response curve: one column (linear value per code 0..N-1) or two columns (encoded, linear).

        Values above 1 are taken as DN and normalised by ``max_value`` (default: the largest encoded value for two
        columns, N-1 for one column).
        """
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"response curve file '{path}' does not exist")
        try:
            if path.suffix == ".npy":
                table = np.load(path, allow_pickle=False)
            else:
                table = np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, comments="#", ndmin=2)
        except Exception as exc:
            raise ValueError(f"response curve file '{path}' cannot be read as numbers: {exc}") from None
        table = np.asarray(table, dtype=np.float64)
        if table.ndim == 1 or (table.ndim == 2 and 1 in table.shape):
            linear = table.ravel()
            encoded = np.arange(linear.size, dtype=np.float64)
        elif table.ndim == 2 and table.shape[1] == 2:
            encoded, linear = table[:, 0], table[:, 1]
        else:
            raise ValueError(f"response curve file '{path}': expected 1 or 2 columns, got shape {table.shape}")
        scale_e = max_value if max_value is not None else (encoded.max() if encoded.max() > 1 else 1.0)
        scale_l = max_value if max_value is not None else (linear.max() if linear.max() > 1 else 1.0)
        obj = cls(encoded=encoded / scale_e, linear=linear / scale_l)
        obj.name = f"lut:{path}"
        return obj


TRANSFER_FUNCTIONS: dict[str, Callable[..., Transfer]] = {
    "linear": LinearTransfer,
    "srgb": SRGBTransfer,
    "gamma": GammaTransfer,
    "lut": LutTransfer.from_file,
}


def transfer_from_name(name: "str | Transfer | None") -> Transfer:
    """A :class:`Transfer` from its name: ``linear``, ``srgb``, ``gamma:G``, ``lut:PATH`` or a path to a LUT file."""
    if name is None:
        return LinearTransfer()
    if isinstance(name, Transfer):
        return name
    if not isinstance(name, str):
        raise ValueError(f"transfer must be a name (str), got {type(name).__name__}")
    text = name.strip()
    kind, _, arg = text.partition(":")
    kind = kind.lower()
    if kind in ("linear", "srgb") and not arg:
        return TRANSFER_FUNCTIONS[kind]()
    if kind == "gamma":
        try:
            gamma = float(arg)
        except ValueError:
            raise ValueError(f"transfer '{name}': gamma needs a number, e.g. 'gamma:2.2'") from None
        return GammaTransfer(gamma=gamma)
    if kind == "lut" and arg:
        return LutTransfer.from_file(arg)
    if Path(text).suffix in (".csv", ".txt", ".lut", ".npy") and Path(text).is_file():
        return LutTransfer.from_file(text)
    raise ValueError(
        f"unknown transfer '{name}': expected one of 'linear', 'srgb', 'gamma:<exponent>', 'lut:<file>' "
        f"or a path to a response-curve file"
    )


def linearise(image: np.ndarray, transfer: "str | Transfer" = "linear", max_value: float = 255.0) -> np.ndarray:
    """Linear DN-scale float32 image from an encoded image (a LUT for integer input)."""
    return transfer_from_name(transfer).linearise(image, max_value)


def encode(linear: np.ndarray, transfer: "str | Transfer" = "linear", max_value: float = 255.0) -> np.ndarray:
    """Encoded DN values from linear DN values (the inverse of :func:`linearise`)."""
    return transfer_from_name(transfer).encode(linear, max_value)


def transfer_derivative(image: np.ndarray, transfer: "str | Transfer" = "linear", max_value: float = 255.0):
    """``dL/dE`` at encoded values ``image``."""
    return transfer_from_name(transfer).derivative(image, max_value)


def linear_sigma(sigma_encoded, encoded_value, transfer: "str | Transfer" = "linear", max_value: float = 255.0):
    """Noise carried through the transfer: ``sigma_linear = sigma_encoded * |dL/dE|`` at ``encoded_value``."""
    return np.asarray(sigma_encoded, dtype=np.float64) * np.abs(
        transfer_from_name(transfer).derivative(np.asarray(encoded_value, dtype=np.float64), max_value)
    )


class LinearisedNoise:
    """A :class:`~noise_shadow_ros.core.protocols.TemporalNoise` in the linear domain from one measured on encoded
    values: ``sigma_lin(L) = sigma_enc(E(L)) * |dL/dE|(E(L))``.

    Use it when the noise was measured on the camera's encoded output and detection runs on linearised images.
    """

    def __init__(self, noise, transfer: "str | Transfer"):
        self.noise = noise
        self.transfer = transfer_from_name(transfer)
        self.channels: Sequence[str] = tuple(getattr(noise, "channels", ("R", "G", "B")))
        self.max_value = float(getattr(noise, "max_value", 255.0))

    def sigma_temporal(self, channel, value):
        value = np.asarray(value, dtype=np.float64)
        encoded = self.transfer.encode(value, self.max_value)
        return linear_sigma(self.noise.sigma_temporal(channel, encoded), encoded, self.transfer, self.max_value)


class TabulatedNoise:
    """Any ``TemporalNoise`` tabulated once on a fine grid of values (``samples`` over ``0..max_value``) and
    looked up by the nearest grid value: the same curve, at the cost of an index per pixel."""

    def __init__(self, noise, max_value: float | None = None, samples: int = 4096):
        self.noise = noise
        self.channels: Sequence[str] = tuple(getattr(noise, "channels", ("R", "G", "B")))
        self.max_value = float(max_value if max_value is not None else getattr(noise, "max_value", 255.0))
        if int(samples) < 16:
            raise ValueError(f"samples must be >= 16, got {samples!r}")
        self.values = np.linspace(0.0, self.max_value, int(samples))
        self._scale = (int(samples) - 1) / self.max_value
        self.table = np.stack(
            [np.asarray(noise.sigma_temporal(c, self.values), dtype=np.float32) for c in range(len(self.channels))]
        )

    def sigma_temporal(self, channel, value):
        c = channel if not isinstance(channel, str) else list(self.channels).index(channel)
        index = np.asarray(value, dtype=np.float32) * np.float32(self._scale)
        index += np.float32(0.5)
        np.clip(index, 0, self.table.shape[1] - 1, out=index)
        return self.table[int(c)].take(index.astype(np.int32))
