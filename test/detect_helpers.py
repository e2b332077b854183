"""Hand-built inputs shared by the detection tests: a noise model and calibration lines of known truth."""
from __future__ import annotations

import numpy as np


class AffineNoise:
    """Read + shot noise: sigma^2 = read^2 + gain * value (DN), the same for every channel."""

    channels = ("R", "G", "B")

    def __init__(self, read=1.0, gain=0.05, max_value=255):
        self.read, self.gain, self.max_value = read, gain, max_value

    def sigma_temporal(self, channel, value):
        return np.sqrt(self.read ** 2 + self.gain * np.maximum(np.asarray(value, dtype=float), 0.0))


class TrueShadowLines:
    """Calibration lines of known colours under one known per-channel shadow ratio."""

    def __init__(self, lit, ratio):
        self.lit = np.asarray(lit, dtype=float)
        self.ambient = self.lit * np.asarray(ratio, dtype=float)
        self.names = [f"line{i}" for i in range(len(self.lit))]
