"""Spectral light, surfaces and camera response (thesis 4.1, 4.12, 4.13), from colour-science's data.

A surface of reflectance ``S`` under illuminant ``E`` gives the camera response
``P_l = integral E(lambda) S(lambda) C_l(lambda) d lambda`` (4.1) for the camera's sensitivities ``C_l``.
Under dual illumination ``E(n) = E_a + n E_d`` (4.12) the response is linear in ``n`` (4.13), so two
integrals per surface (ambient, direct) are all a scene needs: rendering an image is then
labels -> per-surface response -> per-pixel ``P(0) + n (P(1) - P(0))`` -> camera capture.

Everything is sampled on colour's default shape (360-780 nm, 1 nm): :data:`WAVELENGTHS`.  Illuminants and
camera sensitivities are interpolated linearly (no overshoot on fluorescent lines) and are zero outside
their measured range.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "SPECTRAL_SHAPE",
    "WAVELENGTHS",
    "IlluminationPair",
    "ILLUMINATION_PAIRS",
    "illumination_pair",
    "make_illumination_pair",
    "LIGHT_KINDS",
    "light_pair",
    "random_light_pair",
    "SurfaceRGB",
    "render_surfaces",
    "camera_sensitivities",
    "colorchecker_reflectances",
    "random_reflectances",
    "reflectance_array",
    "metamer",
    "luminance",
]


def _colour():
    import colour

    return colour


SPECTRAL_SHAPE = _colour().SPECTRAL_SHAPE_DEFAULT
#: The wavelengths (nm) every spectrum here is sampled at: colour's default shape, 360-780 nm by 1 nm.
WAVELENGTHS = np.asarray(SPECTRAL_SHAPE.wavelengths, float)
_DLAMBDA = float(SPECTRAL_SHAPE.interval)


def _values(sd, *, zero_outside: bool, clip: tuple[float, float] | None = (0.0, None)) -> np.ndarray:
    """Samples of a SpectralDistribution on :data:`SPECTRAL_SHAPE` (linear interpolation)."""
    colour = _colour()
    from colour.algebra import Extrapolator, LinearInterpolator

    sd = sd.copy()
    sd.interpolator = LinearInterpolator
    if zero_outside:
        sd.extrapolator = Extrapolator
        sd.extrapolator_kwargs = {"method": "Constant", "left": 0.0, "right": 0.0}
    values = np.asarray(sd[WAVELENGTHS], float)
    if clip is not None:
        values = np.clip(values, clip[0], clip[1])
    del colour
    return values


@functools.lru_cache(maxsize=8)
def _cmfs_y() -> np.ndarray:
    colour = _colour()
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    return _values(colour.SpectralDistribution(cmfs.values[:, 1], cmfs.wavelengths), zero_outside=True)


def luminance(values: np.ndarray) -> float:
    """CIE 1931 Y integral (unnormalised) of a spectrum sampled at :data:`WAVELENGTHS`."""
    return float(np.sum(np.asarray(values, float) * _cmfs_y()) * _DLAMBDA)


@functools.lru_cache(maxsize=8)
def camera_sensitivities(name: str = "Nikon 5100 (NPL)") -> np.ndarray:
    """A camera's R, G, B spectral sensitivities from ``colour.MSDS_CAMERA_SENSITIVITIES``, ``(n_wavelengths,
    3)`` on :data:`WAVELENGTHS`, zero outside the measured range, read-only."""
    colour = _colour()
    if name not in colour.MSDS_CAMERA_SENSITIVITIES:
        raise ValueError(f"unknown camera spectral sensitivity {name!r}; "
                         f"known: {sorted(colour.MSDS_CAMERA_SENSITIVITIES)}")
    msds = colour.MSDS_CAMERA_SENSITIVITIES[name]
    out = np.stack([_values(colour.SpectralDistribution(msds.values[:, i], msds.wavelengths), zero_outside=True)
                    for i in range(3)], axis=1)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class IlluminationPair:
    """Ambient light ``E_a`` (reaches everything) and direct light ``E_d`` (only what sees it), 4.12.

    ``ambient`` and ``direct`` are colour SpectralDistributions on :data:`SPECTRAL_SHAPE`, scaled so the
    ambient illuminance (CIE Y) is 1 and the direct one is ``ratio``: ``ratio`` = direct / ambient
    illuminance, so a grey surface in full shadow receives ``1 / (1 + ratio)`` of the full light's Y.
    ``electron_rate`` sets the absolute level: photo-electrons per second that a perfect white collects
    in the green channel (before the camera's ``sensitivity_scale``) under the ambient light alone, so
    changing ``ratio`` changes only the direct light.
    """

    name: str
    ambient: object
    direct: object
    ratio: float
    ambient_name: str = ""
    direct_name: str = ""
    electron_rate: float = 3.0e4

    @property
    def ambient_values(self) -> np.ndarray:
        return np.asarray(self.ambient.values, float)

    @property
    def direct_values(self) -> np.ndarray:
        return np.asarray(self.direct.values, float)

    def spectrum(self, n: float) -> np.ndarray:
        """``E(n) = E_a + n E_d`` (4.12) sampled at :data:`WAVELENGTHS`."""
        return self.ambient_values + float(n) * self.direct_values

    def truth(self) -> dict:
        return {
            "name": self.name,
            "ambient": self.ambient_name,
            "direct": self.direct_name,
            "direct_to_ambient": float(self.ratio),
            "ambient_share_of_full_light": 1.0 / (1.0 + float(self.ratio)),
            "electron_rate": float(self.electron_rate),
            "wavelengths_nm": [float(WAVELENGTHS[0]), float(WAVELENGTHS[-1]), _DLAMBDA],
        }


def make_illumination_pair(name: str, ambient, direct, ratio: float, *, ambient_name: str = "",
                           direct_name: str = "", electron_rate: float = 3.0e4) -> IlluminationPair:
    """Build an :class:`IlluminationPair` from any two SpectralDistributions (or arrays on
    :data:`WAVELENGTHS`): resampled, zero outside their range, scaled to ambient Y = 1, direct Y = ratio."""
    colour = _colour()
    if not (np.isfinite(ratio) and ratio > 0):
        raise ValueError(f"illumination pair {name!r}: direct_to_ambient must be > 0, got {ratio!r}")
    if not (np.isfinite(electron_rate) and electron_rate > 0):
        raise ValueError(f"illumination pair {name!r}: electron_rate must be > 0, got {electron_rate!r}")
    spectra = []
    for label, sd in (("ambient", ambient), ("direct", direct)):
        if isinstance(sd, colour.SpectralDistribution):
            values = _values(sd, zero_outside=True)
        else:
            values = np.asarray(sd, float)
            if values.shape != WAVELENGTHS.shape:
                raise ValueError(f"illumination pair {name!r}: {label} array must have {WAVELENGTHS.size} "
                                 f"samples ({WAVELENGTHS[0]:.0f}-{WAVELENGTHS[-1]:.0f} nm), got {values.shape}")
        y = luminance(values)
        if not y > 0:
            raise ValueError(f"illumination pair {name!r}: {label} has no luminance")
        spectra.append(values / y)
    ambient_sd = colour.SpectralDistribution(spectra[0], WAVELENGTHS, name=ambient_name or "ambient")
    direct_sd = colour.SpectralDistribution(spectra[1] * float(ratio), WAVELENGTHS, name=direct_name or "direct")
    return IlluminationPair(name, ambient_sd, direct_sd, float(ratio), ambient_name, direct_name,
                            float(electron_rate))


def _daylight(cct: float):
    colour = _colour()
    xy = colour.temperature.CCT_to_xy_CIE_D(cct)
    return colour.sd_CIE_illuminant_D_series(xy)


def _builtin(name: str, ratio: float | None, electron_rate: float | None) -> IlluminationPair:
    colour = _colour()
    # name: (ambient sd, ambient label, direct sd, direct label, default ratio, default electron rate)
    recipes = {
        # the thesis's experiments: fluorescent room light + an incandescent (halogen) lamp (3.3.2, 4.3)
        "indoor": (lambda: colour.SDS_ILLUMINANTS["FL2"], "CIE FL2 (cool white fluorescent)",
                   lambda: colour.SDS_ILLUMINANTS["A"], "CIE A (incandescent / halogen, 2856 K)", 2.0, 3.0e4),
        "indoor_fl11": (lambda: colour.SDS_ILLUMINANTS["FL11"], "CIE FL11 (tri-band fluorescent)",
                        lambda: colour.SDS_ILLUMINANTS["A"], "CIE A (incandescent / halogen, 2856 K)", 2.0, 3.0e4),
        # skylight (blue, ~15000 K) in the shadow, sunlight (~5500 K) in the open
        "outdoor": (lambda: _daylight(15000.0), "CIE D series at 15000 K (skylight)",
                    lambda: _daylight(5500.0), "CIE D series at 5500 K (sunlight)", 4.0, 2.0e5),
        "led": (lambda: colour.SDS_ILLUMINANTS["LED-B5"], "CIE LED-B5 (cool white LED)",
                lambda: colour.SDS_ILLUMINANTS["LED-B1"], "CIE LED-B1 (warm white LED)", 2.0, 3.0e4),
    }
    if name not in recipes:
        raise ValueError(f"unknown illumination pair {name!r}; known: {sorted(recipes)}")
    amb, amb_name, direct, direct_name, default_ratio, default_rate = recipes[name]
    return make_illumination_pair(
        name, amb(), direct(), default_ratio if ratio is None else float(ratio),
        ambient_name=amb_name, direct_name=direct_name,
        electron_rate=default_rate if electron_rate is None else float(electron_rate))


_PAIR_NAMES = ("indoor", "indoor_fl11", "outdoor", "led")


@functools.lru_cache(maxsize=64)
def _pair_cached(name: str, ratio: float | None, electron_rate: float | None) -> IlluminationPair:
    return _builtin(name, ratio, electron_rate)


def illumination_pair(name: str | IlluminationPair = "indoor", *, direct_to_ambient: float | None = None,
                      electron_rate: float | None = None) -> IlluminationPair:
    """A named ambient + direct illumination pair (4.12), optionally with another strength ratio.

    ``indoor``: CIE FL2 fluorescent ambient + CIE A halogen direct (the thesis's lighting), direct/ambient
    illuminance 2.  ``indoor_fl11``: the same with tri-band FL11.  ``outdoor``: 15000 K skylight ambient +
    5500 K sunlight direct, ratio 4.  ``led``: cool LED ambient + warm LED direct.
    """
    if isinstance(name, IlluminationPair):
        if direct_to_ambient is None and electron_rate is None:
            return name
        return make_illumination_pair(
            name.name, name.ambient_values, name.direct_values / name.ratio,
            name.ratio if direct_to_ambient is None else direct_to_ambient,
            ambient_name=name.ambient_name, direct_name=name.direct_name,
            electron_rate=name.electron_rate if electron_rate is None else electron_rate)
    if name not in _PAIR_NAMES:
        raise ValueError(f"unknown illumination pair {name!r}; known: {sorted(_PAIR_NAMES)}")
    return _pair_cached(name, None if direct_to_ambient is None else float(direct_to_ambient),
                        None if electron_rate is None else float(electron_rate))


#: The named pairs at their default strengths.
ILLUMINATION_PAIRS: dict[str, IlluminationPair] = {n: illumination_pair(n) for n in _PAIR_NAMES}


# ---------------------------------------------------------------------------------------------- more light pairs
#: Kinds of :func:`light_pair` (ambient + direct light of one scene), beyond the named pairs above.
LIGHT_KINDS = ("sun_sky", "overcast", "led_sodium", "fluorescent_tungsten", "led", "sodium", "tungsten_fluorescent")


def _sun_sky(elevation_deg: float, turbidity: float):
    """A clear-sky pair for a sun ``elevation_deg`` above the horizon and an atmosphere of ``turbidity`` (2 clear
    .. 6 hazy): the sun a black body whose temperature falls towards the horizon (more air mass, more scattering of
    the blue: about 2000 K at the horizon, 5800 K high up, lower when hazy), the sky a CIE daylight whose
    temperature falls with turbidity (about 20000 K at 2, 9000 K at 6); the sun's share of the light grows with
    the elevation and falls with turbidity (a direct / ambient illuminance of about 0.6 at 5 degrees to 7 at 60
    degrees in a clear sky). An approximation of the sky models' trends, not a sky model."""
    colour = _colour()
    e = math.radians(max(1.0, min(89.0, float(elevation_deg))))
    air_mass = 1.0 / (math.sin(e) + 0.15 * (math.degrees(e) + 3.885) ** -1.253)
    sun_cct = 5800.0 - 380.0 * (air_mass - 1.0) - 150.0 * (turbidity - 2.0)
    sun_cct = max(2000.0, min(5800.0, sun_cct))
    sky_cct = max(7000.0, 20000.0 - 2750.0 * (turbidity - 2.0))
    ratio = max(0.4, 9.0 * math.sin(e) * math.exp(-0.18 * (turbidity - 2.0)) * math.exp(-0.04 * air_mass))
    sun = colour.sd_blackbody(sun_cct, colour.SpectralShape(360, 780, 1))
    return _daylight(sky_cct), f"CIE daylight {sky_cct:.0f} K (sky)", sun, f"black body {sun_cct:.0f} K (sun)", ratio


def light_pair(kind: str, *, ratio: float | None = None, elevation_deg: float = 40.0, turbidity: float = 3.0,
               variant: int = 0, electron_rate: float | None = None) -> IlluminationPair:
    """An ambient + direct pair of kind ``kind`` (:data:`LIGHT_KINDS`), for scenes outside the chart's lights:

    - ``sun_sky``: clear sky + sun at ``elevation_deg`` and ``turbidity`` (:func:`_sun_sky`);
    - ``overcast``: a diffuse D65-like sky of 6500 K both ways with a weak direct share (``ratio`` default 0.5):
      near-neutral, shallow shadows;
    - ``led_sodium``: a cool white LED ambient + a high-pressure sodium lamp (CIE HP1 / HP2) direct (a street at
      night);
    - ``fluorescent_tungsten``: a fluorescent (CIE FL1-FL12 by ``variant``) ambient + a tungsten lamp (black body
      2700-3200 K);
    - ``led``: two LEDs (CIE LED-B1..B5, LED-BH1, LED-RGB1, LED-V1 by ``variant``);
    - ``sodium``: sodium ambient (HP1) + a metal-halide lamp (HP3-HP5) direct;
    - ``tungsten_fluorescent``: the reverse of the thesis's lighting (tungsten ambient, fluorescent direct).

    ``ratio``: direct / ambient illuminance (default per kind). Existing named pairs are unchanged."""
    colour = _colour()
    ill = colour.SDS_ILLUMINANTS
    v = int(variant)
    shape = colour.SpectralShape(360, 780, 1)
    if kind == "sun_sky":
        amb, an, direct, dn, default = _sun_sky(elevation_deg, turbidity)
    elif kind == "overcast":
        amb, an = _daylight(6500.0 + 300.0 * (v % 5)), "CIE daylight ~6500 K (overcast sky)"
        direct, dn, default = _daylight(6000.0 + 200.0 * (v % 5)), "CIE daylight ~6000 K (thinned sun)", 0.5
    elif kind == "led_sodium":
        amb, an = ill[("LED-B4", "LED-B5", "LED-B3")[v % 3]], "CIE LED (cool white)"
        direct, dn, default = ill[("HP1", "HP2")[v % 2]], "CIE HP1/HP2 (high-pressure sodium)", 2.5
    elif kind == "fluorescent_tungsten":
        fl = f"FL{1 + v % 12}"
        amb, an = ill[fl], f"CIE {fl} (fluorescent)"
        t = 2700.0 + 100.0 * (v % 6)
        direct, dn, default = colour.sd_blackbody(t, shape), f"black body {t:.0f} K (tungsten)", 2.0
    elif kind == "led":
        names = ("LED-B1", "LED-B2", "LED-B3", "LED-B4", "LED-B5", "LED-BH1", "LED-RGB1", "LED-V1")
        a_, d_ = names[v % len(names)], names[(v * 3 + 1) % len(names)]
        amb, an, direct, dn, default = ill[a_], f"CIE {a_}", ill[d_], f"CIE {d_}", 2.0
    elif kind == "sodium":
        d_ = ("HP3", "HP4", "HP5")[v % 3]
        amb, an, direct, dn, default = ill["HP1"], "CIE HP1 (sodium)", ill[d_], f"CIE {d_} (metal halide)", 2.0
    elif kind == "tungsten_fluorescent":
        fl = ("FL2", "FL7", "FL11")[v % 3]
        amb, an = colour.sd_blackbody(3000.0, shape), "black body 3000 K (tungsten)"
        direct, dn, default = ill[fl], f"CIE {fl} (fluorescent)", 2.0
    else:
        raise ValueError(f"unknown light kind {kind!r}; known: {list(LIGHT_KINDS)}")
    return make_illumination_pair(kind, amb, direct, default if ratio is None else float(ratio),
                                  ambient_name=an, direct_name=dn,
                                  electron_rate=3.0e4 if electron_rate is None else float(electron_rate))


def random_light_pair(rng: np.random.Generator, kind: str | None = None) -> tuple[IlluminationPair, dict]:
    """A randomised pair (``kind`` drawn from :data:`LIGHT_KINDS` when None) with its parameters: sun elevations
    5-70 degrees and turbidities 2-6 for ``sun_sky``, direct / ambient 0.3-0.9 for ``overcast`` and 1-5 for the
    lamps. Returns ``(pair, parameters)``."""
    kind = str(rng.choice(LIGHT_KINDS)) if kind is None else kind
    params = {"kind": kind, "variant": int(rng.integers(0, 12))}
    if kind == "sun_sky":
        params.update(elevation_deg=float(rng.uniform(5.0, 70.0)), turbidity=float(rng.uniform(2.0, 6.0)))
    elif kind == "overcast":
        params["ratio"] = float(rng.uniform(0.3, 0.9))
    else:
        params["ratio"] = float(rng.uniform(1.0, 5.0))
    pair = light_pair(kind, **{k: v for k, v in params.items() if k != "kind"})
    params["direct_to_ambient"] = float(pair.ratio)
    return pair, params


# ---------------------------------------------------------------------------------------------- surfaces
def reflectance_array(reflectances) -> np.ndarray:
    """``(N, n_wavelengths)`` reflectances in [0, 1] from an array on :data:`WAVELENGTHS`, one
    SpectralDistribution, or a list of them; a clear ValueError otherwise."""
    colour = _colour()
    if isinstance(reflectances, colour.SpectralDistribution):
        reflectances = [reflectances]
    if isinstance(reflectances, (list, tuple)) and reflectances and all(
            isinstance(r, colour.SpectralDistribution) for r in reflectances):
        return np.stack([_values(r, zero_outside=False, clip=(0.0, 1.0)) for r in reflectances])
    array = np.asarray(reflectances, float)
    if array.ndim == 1:
        array = array[None]
    if array.ndim != 2 or array.shape[1] != WAVELENGTHS.size:
        raise ValueError(f"reflectances must be (N, {WAVELENGTHS.size}) on {WAVELENGTHS[0]:.0f}-"
                         f"{WAVELENGTHS[-1]:.0f} nm by {_DLAMBDA:g} nm, or SpectralDistributions; got shape "
                         f"{array.shape}")
    if not np.all(np.isfinite(array)) or array.min() < 0 or array.max() > 1:
        raise ValueError(f"reflectances must be finite and within [0, 1], got range "
                         f"[{np.nanmin(array):.3g}, {np.nanmax(array):.3g}]")
    return array


@functools.lru_cache(maxsize=2)
def _chart(dataset: str) -> tuple[tuple[str, ...], np.ndarray]:
    colour = _colour()
    sds = colour.SDS_COLOURCHECKERS[dataset]
    names = tuple(sds)
    values = np.stack([_values(sds[n], zero_outside=False, clip=(0.0, 1.0)) for n in names])
    values.setflags(write=False)
    return names, values


def colorchecker_reflectances(dataset: str = "ColorChecker N Ohta") -> tuple[list[str], np.ndarray]:
    """The 24 ColorChecker patches' names (row by row, "dark skin" ... "black 2 (1.5 D)") and reflectances
    ``(24, n_wavelengths)`` from ``colour.SDS_COLOURCHECKERS``."""
    names, values = _chart(dataset)
    return list(names), values.copy()


@functools.lru_cache(maxsize=1)
def _other_surfaces() -> np.ndarray:
    """Real reflectances that are not on the chart: CIE 1995 test colour samples and NIST CQS samples."""
    from colour.quality.datasets import SDS_TCS, SDS_VS

    out = [_values(sd, zero_outside=False, clip=(0.0, 1.0)) for sd in SDS_TCS["CIE 1995"].values()]
    out += [_values(sd, zero_outside=False, clip=(0.0, 1.0)) for sd in SDS_VS["NIST CQS 9.0"].values()]
    array = np.stack(out)
    array.setflags(write=False)
    return array


def _smooth_random(rng: np.random.Generator, n: int) -> np.ndarray:
    """Smooth random reflectances: a logistic of a few Gaussian bumps (always within (0, 1))."""
    lam = (WAVELENGTHS - 570.0) / 210.0
    out = np.empty((n, WAVELENGTHS.size))
    for i in range(n):
        k = rng.integers(1, 4)
        centres = rng.uniform(-1.1, 1.1, k)
        widths = rng.uniform(0.15, 0.6, k)
        heights = rng.normal(0.0, 2.5, k)
        logit = rng.normal(-1.0, 1.2) + np.sum(
            heights[:, None] * np.exp(-0.5 * ((lam[None] - centres[:, None]) / widths[:, None]) ** 2), axis=0)
        out[i] = 1.0 / (1.0 + np.exp(-logit))
    return out


def random_reflectances(n: int, *, seed: int, exclude_chart: bool = True) -> np.ndarray:
    """``n`` reflectances ``(n, n_wavelengths)`` for textures and benchmarks.

    A third are random convex mixtures of two or three real non-chart surfaces (CIE 1995 test colour
    samples, NIST CQS samples), a third smooth random spectra, a third a mixture of both.  With
    ``exclude_chart`` (default) a candidate within 0.02 RMS of a ColorChecker patch is redrawn, so the
    surfaces are off the chart; ``exclude_chart=False`` also mixes in the chart's own patches.
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"random_reflectances: n must be >= 0, got {n}")
    rng = np.random.default_rng([int(seed), 4242])
    bases = _other_surfaces()
    chart = _chart("ColorChecker N Ohta")[1]
    if not exclude_chart:
        bases = np.concatenate([bases, chart])
    out = np.empty((n, WAVELENGTHS.size))
    i = 0
    while i < n:
        kind = i % 3
        if kind == 0 or kind == 2:
            k = rng.integers(2, 4)
            pick = rng.choice(len(bases), size=k, replace=False)
            weights = rng.dirichlet(np.ones(k))
            candidate = weights @ bases[pick]
            if kind == 2:
                w = rng.uniform(0.3, 0.7)
                candidate = w * candidate + (1 - w) * _smooth_random(rng, 1)[0]
        else:
            candidate = _smooth_random(rng, 1)[0]
        candidate = np.clip(candidate, 0.005, 0.98)
        if exclude_chart and np.min(np.sqrt(np.mean((chart - candidate) ** 2, axis=1))) < 0.02:
            continue
        out[i] = candidate
        i += 1
    return out


def metamer(target_rgb_source: np.ndarray, pair: IlluminationPair, sensitivity: str = "Nikon 5100 (NPL)", *,
            source_n: float = 0.0, target_n: float = 1.0, seed: int = 0, strength: float = 0.5) -> np.ndarray:
    """A reflectance that under ``E(target_n)`` gives the same camera response as ``target_rgb_source``
    (a reflectance) gives under ``E(source_n)``, but a different spectrum.

    Starts from ``base = S * E(source_n) / E(target_n)`` (same colour signal) and multiplies it by
    ``1 + t g`` with ``g`` smooth and ``base * g`` in the null space of the camera-under-``E(target_n)``
    response (a metameric black); ``t <= strength`` keeps the result within [0, 1].  Used for objects whose colour equals the shadowed
    background's (the hard case of 4.3).
    """
    source = reflectance_array(target_rgb_source)[0]
    e_src, e_tgt = pair.spectrum(source_n), pair.spectrum(target_n)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(e_tgt > 0, e_src / e_tgt, 0.0)
    base = np.clip(source * scale, 0.0, 1.0)
    a = e_tgt[:, None] * camera_sensitivities(sensitivity)  # response = reflectance @ a
    rng = np.random.default_rng([int(seed), 77])
    # a relative perturbation base * (1 + t g), with g smooth and base * g in the null space of the response
    g = 2.0 * (_smooth_random(rng, 1)[0] - 0.5)
    weighted = base[:, None] * a  # W; the response of base * g is W^T g
    g -= weighted @ np.linalg.lstsq(weighted, g, rcond=None)[0]  # g <- g - W (W^T W)^-1 W^T g
    peak = float(np.max(np.abs(g)))
    if peak == 0 or not np.isfinite(peak):
        return base
    g /= peak
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where((g > 0) & (base > 0), (1.0 / base - 1.0) / g, np.inf)
    t = min(float(strength), float(np.min(up)))
    return np.clip(base * (1.0 + t * g), 0.0, 1.0)


# ---------------------------------------------------------------------------------------------- rendering
@dataclass(frozen=True, eq=False)
class SurfaceRGB:
    """Noise-free camera response of surfaces under the pair, in DN (without the camera's offset).

    ``ambient`` (N, 3) = P(0), ``lit`` (N, 3) = P(1) (4.13), ``shadow_ratio`` = P(0) / P(1) per channel.
    The expected output value of a flat patch is ``offset_dn + P``.  ``ambient_electrons`` /
    ``lit_electrons`` are what the camera's :meth:`~CameraModel.capture` takes; ``exposure_s`` is the
    exposure used.
    """

    ambient: np.ndarray
    lit: np.ndarray
    shadow_ratio: np.ndarray
    ambient_electrons: np.ndarray
    lit_electrons: np.ndarray
    exposure_s: float
    offset_dn: np.ndarray

    def at(self, n) -> np.ndarray:
        """P(n) = P(0) + n (P(1) - P(0)) (4.13), DN; ``n`` broadcasts against the surfaces."""
        n = np.asarray(n, float)[..., None]
        return self.ambient + n * (self.lit - self.ambient)

    def electrons_at(self, n) -> np.ndarray:
        n = np.asarray(n, float)[..., None]
        return self.ambient_electrons + n * (self.lit_electrons - self.ambient_electrons)


def _rates(reflectances: np.ndarray, pair: IlluminationPair, camera) -> tuple[np.ndarray, np.ndarray]:
    """Photo-electrons per second (N, 3) under ambient and under direct light (4.1), scaled by
    ``pair.electron_rate`` (a perfect white's green channel under the ambient light, before the camera's
    ``sensitivity_scale``)."""
    c = camera_sensitivities(camera.spectral_sensitivity)
    amb = (pair.ambient_values[:, None] * c) * _DLAMBDA
    direct = (pair.direct_values[:, None] * c) * _DLAMBDA
    white_green = float(amb[:, 1].sum())
    scale = pair.electron_rate / white_green * np.asarray(camera.sensitivity_scale, float)
    return reflectances @ amb * scale, reflectances @ direct * scale


def exposure_for_level(pair: IlluminationPair, camera, level: float = 0.8) -> float:
    """The exposure (s) at which a perfect white under the full light (n = 1) reaches ``level`` of the
    camera's full scale in its brightest channel."""
    from noise_shadow_ros.core.noise.model import camera_preset

    camera = camera_preset(camera)
    if not 0 < level <= 1:
        raise ValueError(f"level must be in (0, 1], got {level!r}")
    amb, direct = _rates(np.ones((1, WAVELENGTHS.size)), pair, camera)
    dn_per_s = (amb[0] + direct[0]) * camera.per_channel("system_gain") * camera.per_channel("white_balance")
    return float((level * camera.max_value - camera.black_level_dn) / dn_per_s.max())


def render_surfaces(reflectances, pair="indoor", camera="i400_ccd", *, exposure_s: float | None = None,
                    level: float = 0.8) -> SurfaceRGB:
    """Noise-free camera RGB of surfaces under ambient (n = 0) and ambient + direct light (n = 1).

    ``P_l(n) = integral (E_a + n E_d) S C_l d lambda`` (4.1, 4.13), converted to photo-electrons by the
    pair's ``electron_rate`` and the exposure, and to DN by the camera's gain and white balance.

    Parameters
    ----------
    reflectances
        ``(N, n_wavelengths)`` on :data:`WAVELENGTHS`, or (a list of) colour SpectralDistributions.
    pair
        An :class:`IlluminationPair` or its name.
    camera
        A :class:`~noise_shadow_ros.core.noise.model.CameraModel` or a preset name.
    exposure_s
        Exposure time; by default :func:`exposure_for_level` (a perfect white at n = 1 reaches ``level``
        of full scale).
    level
        See ``exposure_s``.
    """
    from noise_shadow_ros.core.noise.model import camera_preset

    camera = camera_preset(camera)
    pair = illumination_pair(pair)
    refl = reflectance_array(reflectances)
    t = exposure_for_level(pair, camera, level) if exposure_s is None else float(exposure_s)
    if not (np.isfinite(t) and t > 0):
        raise ValueError(f"render_surfaces: exposure_s must be > 0, got {exposure_s!r}")
    amb_rate, direct_rate = _rates(refl, pair, camera)
    amb_e = amb_rate * t
    lit_e = (amb_rate + direct_rate) * t
    gain = camera.per_channel("system_gain") * camera.per_channel("white_balance")
    ambient, lit = amb_e * gain, lit_e * gain
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(lit > 0, ambient / lit, np.nan)
    return SurfaceRGB(ambient, lit, ratio, amb_e, lit_e, t, camera.offset_dn(t))


def prior_surfaces(pair="outdoor", camera="i400_ccd", max_value: float = 255.0,
                   dataset: str = "ColorChecker N Ohta") -> tuple[np.ndarray, np.ndarray, str]:
    """A starting prior for the scene shadow model rendered by the simulator: the ``dataset`` chart's surfaces
    under ``pair``'s ambient light and under ambient + direct light (:func:`render_surfaces`), scaled so that
    the brightest lit value is 0.8 of ``max_value``. Returns ``(ambient, lit, description)``; hand
    ``(ambient, lit)`` to ``SceneShadowModel(prior=...)`` (the core never imports the simulator)."""
    _, reflectances = colorchecker_reflectances(dataset)
    rendered = render_surfaces(reflectances, pair=illumination_pair(pair), camera=camera)
    ambient, lit = np.asarray(rendered.ambient, float), np.asarray(rendered.lit, float)
    scale = 0.8 * float(max_value) / max(float(np.max(lit)), 1e-6)
    name = pair if isinstance(pair, str) else getattr(pair, "name", "given")
    return ambient * scale, lit * scale, f"noise_shadow_ros.sim illumination_pair({name!r})"
