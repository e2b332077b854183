"""Shadow lines learned from the scene: the dynamic calibration the thesis's section 6.2.2 asks for.

The thesis calibrates its shadow lines from a colour chart under ambient light and ambient + direct light
(4.3.1.2). A camera over a road has no chart, but the road has shadows: every cast shadow is a chart panel
imaged under both lights, its background pixel ``B`` (= P(1)) and its shadowed pixel ``I`` (= P(n), n small).
This model learns, per colour of the lit surface, the per-channel shadow ratio ``r_c = P_c(0) / P_c(1)`` (4.13)
from those pairs, robustly, because most pixels that change are not shadows.

How
---
1. **Prior.** By default a *neutral* one (:func:`neutral_prior_surfaces`): every colour darkens by the same
   factor ``r0`` (0.5) in every channel, ``P(0) = r0 P(1)`` -- no light is assumed that the scene has not shown;
   everything else is learned from the scene's own darkenings, and the neutral prior only fills bins that have
   seen none (with ``prior_error``). ``prior="outdoor"`` is a sun/sky pair rendered on reflectance spectra
   (CIE daylight on the ColorChecker with colour-science, :func:`outdoor_prior_surfaces`); any other starting
   prior is *handed* to the model as rendered ``(ambient, lit)`` surfaces (the simulator's light pairs:
   ``noise_shadow_ros.sim.prior_surfaces``; the core never imports the simulator). Either way surfaces' ``P(0)``, ``P(1)`` give a 3x3 least-squares map
   ``P(0) = M P(1)`` (a finite-dimensional reflectance model, as in :mod:`noise_shadow_ros.core.illuminant.model`),
   the prior ratio ``r0(lit)`` of any colour.
2. **Candidates.** A pixel is a shadow candidate when it is darker than the shadow-free background in every
   channel, by more than ``margin_sigma`` noise standard deviations (if a noise model is given) and by at least
   ``min_depth``, and the colour of its darkening agrees with the current illuminant model within
   ``chroma_tolerance`` in log ratio once its depth is accounted for along the line (a penumbra pixel at share
   ``n`` has ratio ``r_c + n (1 - r_c)``): objects of another colour are rejected, and the depth is left free so
   that a change of the light is tracked.
3. **Robust estimate.** Candidates are binned by the background's log band ratios ``(log R/G, log B/G)`` (4.17).
   Per bin, an exponentially forgotten histogram of the green log ratio; its *mode* is the umbra (``umbra="mode"``,
   the default: the peak of the histogram smoothed by a Gaussian of ``mode_smoothing`` log units -- penumbra
   pixels spread towards 1, dark objects' own dark parts spread below, both thinly, while an umbra is many pixels
   of one ratio), and the colour of the darkening ``k_c = log r_c / log r_G`` is the median over the candidates
   within ``mode_window`` of the current umbra (so that the dark parts of objects, of another colour, do not vote).
   ``umbra="quantile"`` is the former estimate: the ``depth_quantile`` of the green log ratio, ``k`` from every
   candidate deeper than ``deep``. How much the scene must show (``bench/bench_generalise.py --convergence``, to
   within 10 % in every channel from the neutral prior): 5-7 frames of a 400 px shadow, about 22 of a 100 px one
   under sun and sky or tungsten light, more than 60 for a small strongly coloured (sodium-lit) one. Bins with few samples borrow from the pooled estimate of all bins, which itself
   falls back to the prior; the result is the prior's colour dependence plus the learned offset.
   The umbra's histogram counts only values inside its range (counted into its end bins, the many dark object
   pixels below it made a spurious peak: CDnet highway's grey cars, ``bench_generalise`` finding 5).
   **The line's error** (``learned_error``, default): the relative error of a learned ratio is the floor, the
   prior's share while few samples have voted, and -- added in quadrature -- the spread the scene's own umbra
   shows: the RMS distance of the candidates below the umbra's peak within ``mode_window`` (log green ratio)
   and the colour's spread times ``|log r_G|``. A scene whose shadows are not one ratio (a response curve other
   than the assumed one makes the ratio depend on the surface's level; compression) widens the shadow test by
   what it shows, a uniform umbra leaves it at the floor.
4. **Tracking.** Counts decay by ``forgetting`` per update, so the ratios follow the illuminant through the day.

It implements :class:`~noise_shadow_ros.core.protocols.ShadowLineModel` (``shadow_ratio``, ``shadow_ratio_error``)
and provides ``.lines`` (the populated bins) and ``.interpolated`` (every bin of the grid) as shadow lines, and
``.model`` (itself), so any detector method can use it as the ``illuminant``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SceneShadowModel", "GridShadowLines", "outdoor_prior_surfaces", "neutral_prior_surfaces",
           "LinearRatioPrior"]

_EPS = 1e-6


@dataclass
class GridShadowLines:
    """Shadow lines at the centres of the model's chromaticity grid (implements ``ShadowLines``)."""

    names: list
    ambient: np.ndarray
    lit: np.ndarray

    def __len__(self) -> int:
        return len(self.names)


class LinearRatioPrior:
    """``P(0) = M P(1)``: the prior shadow ratio of any lit colour from rendered surfaces (least squares on
    relative error), and its leave-nothing-out RMS relative error per channel."""

    def __init__(self, ambient: np.ndarray, lit: np.ndarray):
        ambient = np.asarray(ambient, dtype=float).reshape(-1, 3)
        lit = np.asarray(lit, dtype=float).reshape(-1, 3)
        if ambient.shape != lit.shape or ambient.shape[0] < 3:
            raise ValueError(f"prior needs >= 3 surfaces with ambient and lit RGB, got {ambient.shape}, {lit.shape}")
        if np.any(lit <= 0) or np.any(ambient <= 0):
            raise ValueError("prior surfaces must have positive RGB under both lights")
        self.ambient, self.lit = ambient, lit
        m = np.zeros((3, 3))
        for c in range(3):
            a = lit / ambient[:, c : c + 1]
            m[c], *_ = np.linalg.lstsq(a, np.ones(len(a)), rcond=None)
        self.matrix = m
        residual = self.ratio(lit) / (ambient / lit) - 1.0
        self.error = np.sqrt(np.mean(residual**2, axis=0))

    def ratio(self, lit_rgb: np.ndarray) -> np.ndarray:
        """``clip(M P(1) / P(1), 0.01, 1)`` per channel. ``M P(1)`` is written out column by column (not a BLAS
        product, whose fused multiply-adds give a colour a value that depends on the CPU's kernel): the compiled
        look-up (:mod:`.shadow_kernels`) makes the same operations in the same order."""
        lit_rgb = np.asarray(lit_rgb, dtype=float)
        m = self.matrix
        ambient = lit_rgb[..., 0:1] * m[:, 0] + lit_rgb[..., 1:2] * m[:, 1] + lit_rgb[..., 2:3] * m[:, 2]
        return np.clip(ambient / np.maximum(lit_rgb, _EPS), 0.01, 1.0)


def outdoor_prior_surfaces(max_value: float = 255.0) -> tuple[np.ndarray, np.ndarray, str]:
    """Ambient (sky) and lit (sun + sky) camera RGB of reflectance spectra: a physical outdoor prior.

    Renders the ColorChecker (N Ohta) with colour-science through the Nikon 5100 sensitivities under a CIE
    daylight sky at 12000 K (ambient) plus a 5700 K black-body sun, the sky giving 30 % of the green signal in
    full light. Returns ``(ambient, lit, description)``. (Any other prior -- e.g. the simulator's light pairs,
    ``noise_shadow_ros.sim.prior_surfaces`` -- is handed to :class:`SceneShadowModel` as ``(ambient, lit)``
    arrays: the core never imports the simulator.)
    """
    import colour

    shape = colour.SpectralShape(400, 700, 10)
    cam = colour.MSDS_CAMERA_SENSITIVITIES["Nikon 5100 (NPL)"].copy().align(shape)
    sens = np.asarray(cam.values)  # (wavelengths, 3)
    sky = colour.sd_CIE_illuminant_D_series(colour.temperature.CCT_to_xy_CIE_D(12000 * 1.4388 / 1.4380))
    sky = np.asarray(sky.copy().align(shape).values)
    sun = np.asarray(colour.sd_blackbody(5700, shape).values)
    refl = np.stack(
        [np.asarray(sd.copy().align(shape).values) for sd in colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"].values()]
    )
    sky_rgb = (refl * sky) @ sens
    sun_rgb = (refl * sun) @ sens
    grey = 21  # "neutral 5"
    k = 0.3 / 0.7 * sun_rgb[grey, 1] / sky_rgb[grey, 1]
    ambient = k * sky_rgb
    lit = ambient + sun_rgb
    scale = 0.8 * max_value / lit.max()
    return ambient * scale, lit * scale, "colour-science: ColorChecker N Ohta, Nikon 5100, D12000 sky + 5700 K sun"


def neutral_prior_surfaces(max_value: float = 255.0, ratio: float = 0.5) -> tuple[np.ndarray, np.ndarray, str]:
    """The weakest prior: surfaces of many colours whose shadow is the same ``ratio`` of their lit value in every
    channel (``P(0) = ratio P(1)``, a grey darkening); it assumes no light. Returns ``(ambient, lit, description)``."""
    if not 0.0 < ratio < 1.0:
        raise ValueError(f"neutral prior ratio must be in (0, 1), got {ratio!r}")
    u = np.linspace(0.15, 0.9, 4) * max_value
    lit = np.stack(np.meshgrid(u, u, u, indexing="ij"), axis=-1).reshape(-1, 3)
    return ratio * lit, lit, f"neutral: every channel x {ratio:g}"


class SceneShadowModel:
    """Per-colour shadow ratios learned from the scene's own shadows (implements ``ShadowLineModel``).

    The umbra ratio of a colour is written ``r_G`` (green) and ``r_c = r_G ** k_c`` for c = R, B: ``k_c`` is the
    colour of the darkening per unit of (log) depth, which a penumbra pixel shares approximately, so shadow pixels
    of any depth vote for it. Per chromaticity bin the model keeps forgotten histograms of the offsets of
    ``log r_G`` and of ``k_R``, ``k_B`` from the prior's values; the learned umbra depth is a low quantile
    (``depth_quantile``) of the candidates' green log ratio, the ``k`` are medians over the deeper candidates.

    Parameters
    ----------
    prior : ``(ambient, lit)`` arrays of rendered surfaces; None or ``"neutral"`` for
        :func:`neutral_prior_surfaces` (the default: no light assumed); ``"outdoor"`` for
        :func:`outdoor_prior_surfaces` (a sun/sky pair, the former default).
    umbra : ``"mode"`` (default) or ``"quantile"``: how the umbra is read from the histograms (step 3).
    mode_smoothing, mode_window : the Gaussian (log units) smoothing the histograms before their peak is taken, and
        the half-width (log units) around the umbra within which candidates vote for the colour ``k``.
    max_value : full scale (DN) of the linear images it will see.
    grid : chromaticity bins per axis over ``[-extent, extent]`` in log band ratio.
    forgetting : weight lost per update by older observations (exponential forgetting).
    borrow : pseudo-count with which a bin's estimate is shrunk towards the pooled one (and the pooled one towards
        the prior).
    chroma_tolerance, chroma_tolerance_depth : a candidate's R and B log ratios must agree with ``k_c log(I_G/B_G)``
        of the current model within ``chroma_tolerance + chroma_tolerance_depth * |log(I_G/B_G)|``, widened by
        ``chroma_tolerance_unlearned * borrow / (borrow + N_k)`` while few candidates (``N_k``, forgetting-weighted,
        all bins) have voted for the colour: a model that has not yet seen the scene's shadows must not reject
        them for not having the colour it starts from (the neutral prior's grey).
    darkest, lightest : a candidate's green ratio ``I_G / B_G`` must lie in ``[darkest, lightest]``.
    deep : candidates with green ratio below this vote for ``k``.
    depth_quantile : the quantile of candidates' green log ratio taken as the umbra.
    margin_sigma : a candidate is darker than the background by this many noise sigmas in every channel.
    min_ratio : a floor under the learned umbra's green ratio (None: none). A daylight shadow keeps the sky's share
        of the light, at least a few per cent of sun + sky; darker pixels (contact shadows under an object, where
        both lights are blocked, and dark objects) are not explained by the dual-illumination model (4.12).
        The floor sets where the pipeline's below-umbra test and outline hull take over, so it trades dark cars
        reported as shadow against contact shadows reported as change. The default 0.03 was chosen on the
        FIRST half of CDnet highway's labelled frames only (``bench/bench_cdnet.py --choose``: the smallest
        shadow share with F above all three peers there); the second half is reported, never used to choose.
    learned_error : add the spread of the scene's own umbra to the line's error (step 3).
    error_floor : smallest 1-sigma relative error of a learned ratio (compression, metamerism within a bin).
    prior_error : 1-sigma relative error of the prior alone (the sun/sky pair is a guess about this scene).

    ``backend`` (attribute, ``"numpy"`` by default; :class:`~.pipeline.VideoPipeline` sets its own): ``"numba"``
    runs the learning (:meth:`update`, with a tabulated noise model or none), the estimate's statistics and
    :meth:`shadow_ratio` by :mod:`.shadow_kernels`, which give the numpy code's values bit for bit (the numpy code
    is the reference implementation). Per frame the estimate is made once: its umbra part (what the colour's
    votes of the same update need, :meth:`_estimate_umbra`) is kept until the umbra's histogram changes, the rest
    at the first look-up after an update. Nothing else is kept between frames but the histograms (the state).
    """

    def __init__(
        self,
        prior: tuple[np.ndarray, np.ndarray] | str | None = None,
        max_value: float = 255.0,
        grid: int = 12,
        extent: float = 1.2,
        histogram_bins: int = 96,
        forgetting: float = 0.01,
        borrow: float = 300.0,
        chroma_tolerance: float = 0.12,
        chroma_tolerance_depth: float = 0.25,
        chroma_tolerance_unlearned: float = 0.5,
        darkest: float = 0.01,
        lightest: float = 0.92,
        deep: float = 0.7,
        depth_quantile: float = 0.05,
        margin_sigma: float = 3.0,
        error_floor: float = 0.05,
        prior_error: float = 0.15,
        min_ratio: float | None = 0.03,
        max_samples: int = 20000,
        seed: int = 0,
        umbra: str = "mode",
        mode_smoothing: float = 0.08,
        mode_window: float = 0.3,
        learned_error: bool = True,
    ):
        if int(grid) < 1:
            raise ValueError(f"grid must be >= 1, got {grid!r}")
        if not 0.0 <= forgetting < 1.0:
            raise ValueError(f"forgetting must be in [0, 1), got {forgetting!r}")
        if not 0.0 < darkest < deep <= lightest < 1.0:
            raise ValueError(f"need 0 < darkest < deep <= lightest < 1, got {darkest}, {deep}, {lightest}")
        if not 0.0 < depth_quantile < 1.0:
            raise ValueError(f"depth_quantile must be in (0, 1), got {depth_quantile!r}")
        if umbra not in ("mode", "quantile"):
            raise ValueError(f"umbra must be 'mode' or 'quantile', got {umbra!r}")
        self.umbra = umbra
        self.learned_error = bool(learned_error)
        self.mode_smoothing = float(mode_smoothing)
        self.mode_window = float(mode_window)
        self.max_value = float(max_value)
        if prior is None or (isinstance(prior, str) and prior == "neutral"):
            ambient, lit, self.prior_source = neutral_prior_surfaces(self.max_value)
        elif isinstance(prior, str) and prior == "outdoor":
            ambient, lit, self.prior_source = outdoor_prior_surfaces(self.max_value)
        elif isinstance(prior, str):
            raise ValueError(f"prior must be 'neutral', 'outdoor' or (ambient, lit) arrays, got {prior!r}")
        else:
            ambient, lit = prior
            self.prior_source = "given"
        self.prior = LinearRatioPrior(ambient, lit)
        self.grid = int(grid)
        self.extent = float(extent)
        self.forgetting = float(forgetting)
        self.borrow = float(borrow)
        self.chroma_tolerance = float(chroma_tolerance)
        self.chroma_tolerance_depth = float(chroma_tolerance_depth)
        self.chroma_tolerance_unlearned = float(chroma_tolerance_unlearned)
        self.darkest, self.lightest, self.deep = float(darkest), float(lightest), float(deep)
        self.depth_quantile = float(depth_quantile)
        self.margin_sigma = float(margin_sigma)
        self.error_floor = float(error_floor)
        self.prior_error = float(prior_error)
        self.min_ratio = None if min_ratio is None else float(min_ratio)
        self.max_samples = int(max_samples)
        self._rng = np.random.default_rng(seed)
        nb = self.grid * self.grid
        nh = int(histogram_bins)
        # offsets from the prior: green log ratio in [-3, 3], k in [-1.5, 1.5]
        self._g_edges = np.linspace(-3.0, 3.0, nh + 1)
        self._k_edges = np.linspace(-1.5, 1.5, nh + 1)
        self._hist_g = np.zeros((nb, nh))
        self._hist_kr = np.zeros((nb, nh))
        self._hist_kb = np.zeros((nb, nh))
        centres = (np.arange(self.grid) + 0.5) / self.grid * 2 * self.extent - self.extent
        u, v = np.meshgrid(centres, centres, indexing="ij")
        rgb = np.stack([np.exp(u.ravel()), np.ones(nb), np.exp(v.ravel())], axis=1)
        self._centre_rgb = rgb / rgb.max(axis=1, keepdims=True) * 0.8 * self.max_value
        self._prior_log = np.log(self.prior.ratio(self._centre_rgb))  # (nb, 3)
        self._prior_k = self._prior_log[:, [0, 2]] / np.minimum(self._prior_log[:, 1:2], -1e-3)
        self.updates = 0
        self.last_candidates = 0
        self._cache = None       # the estimate (_estimate), while no histogram has changed
        self._g_cache = None     # its umbra part (_estimate_umbra), while the umbra's histogram has not changed
        self.backend = "numpy"   # "numba": the compiled learning, estimate and look-up of .shadow_kernels

    # -- binning -----------------------------------------------------------------------------------------------
    def _bin_of(self, lit_rgb: np.ndarray) -> np.ndarray:
        g = np.maximum(lit_rgb[..., 1], _EPS)
        u = np.log(np.maximum(lit_rgb[..., 0], _EPS) / g)
        v = np.log(np.maximum(lit_rgb[..., 2], _EPS) / g)
        iu = np.clip(((u + self.extent) / (2 * self.extent) * self.grid).astype(np.int64), 0, self.grid - 1)
        iv = np.clip(((v + self.extent) / (2 * self.extent) * self.grid).astype(np.int64), 0, self.grid - 1)
        return iu * self.grid + iv

    # -- learning ----------------------------------------------------------------------------------------------
    def candidates(self, image: np.ndarray, background: np.ndarray, noise=None, mask: np.ndarray | None = None,
                   sigmas: tuple | None = None):
        """Boolean mask of shadow candidates (step 2), and the log ratios ``log(I/B)`` (H, W, 3; with a ``mask``, at
        its pixels only, 0 elsewhere).

        ``sigmas``: ``(background, image)`` noise sigmas (H, W, 3), ``noise.sigma_temporal`` per channel, if the
        caller already has them (either may be None: computed here)."""
        image = np.asarray(image, dtype=np.float32)
        background = np.asarray(background, dtype=np.float32)
        if image.shape != background.shape or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image {image.shape} and background {background.shape} must both be (H, W, 3)")
        if mask is not None:
            # the tests are elementwise: made at the mask's pixels only (the log ratio is left 0 elsewhere)
            ok = np.array(mask, dtype=bool)
            at = np.flatnonzero(ok.ravel())
            log_ratio = np.zeros(image.shape, np.float32)
            b_at = background.reshape(-1, 3)[at]
            lr_at = np.log(np.maximum(image.reshape(-1, 3)[at], 1e-3) / np.maximum(b_at, 1e-3))
            log_ratio.reshape(-1, 3)[at] = lr_at
            inside = (b_at > 1.0) & (b_at < self.max_value * 0.98)
            green = lr_at[:, 1]
            good = (inside[:, 0] & inside[:, 1] & inside[:, 2] & (green >= np.log(self.darkest))
                    & (green <= np.log(self.lightest)))
            ok.ravel()[at[~good]] = False
        else:
            log_ratio = np.log(np.maximum(image, 1e-3) / np.maximum(background, 1e-3))
            inside = (background > 1.0) & (background < self.max_value * 0.98)
            ok = inside[..., 0] & inside[..., 1] & inside[..., 2]
            green = log_ratio[..., 1]
            ok &= (green >= np.log(self.darkest)) & (green <= np.log(self.lightest))
        if noise is not None:
            # darker than the background by the noise margin, tested at the pixels the others leave only
            # (elementwise: the same as on the whole image); sigmas the caller has are not computed again
            s_bg, s_img = sigmas if sigmas is not None else (None, None)
            flat = ok.ravel()
            sub = np.flatnonzero(flat)
            b, i = background.reshape(-1, 3)[sub], image.reshape(-1, 3)[sub]
            keep = np.ones(sub.size, bool)
            for c in range(3):
                sb = noise.sigma_temporal(c, b[:, c]) if s_bg is None else np.reshape(s_bg, (-1, 3))[sub, c]
                si = noise.sigma_temporal(c, i[:, c]) if s_img is None else np.reshape(s_img, (-1, 3))[sub, c]
                keep &= b[:, c] - i[:, c] > self.margin_sigma * np.hypot(sb, si)
            flat[sub[~keep]] = False
        else:
            darker = image < background
            ok &= darker[..., 0] & darker[..., 1] & darker[..., 2]
        index = np.flatnonzero(ok.ravel())
        if index.size:
            r_now = np.log(self.shadow_ratio(background.reshape(-1, 3)[index]))
            k = r_now[:, [0, 2]] / np.minimum(r_now[:, 1:2], -1e-3)
            g = log_ratio.reshape(-1, 3)[index, 1]      # = green.ravel()[index], without copying the plane
            votes = float(self._hist_kr.sum())
            tol = (self.chroma_tolerance + self.chroma_tolerance_unlearned * self.borrow / (self.borrow + votes)
                   + self.chroma_tolerance_depth * np.abs(g))
            lr = log_ratio.reshape(-1, 3)[index]
            good = (np.abs(lr[:, 0] - k[:, 0] * g) <= tol) & (np.abs(lr[:, 2] - k[:, 1] * g) <= tol)
            ok.ravel()[index[~good]] = False
        return ok, log_ratio

    def state_arrays(self) -> dict[str, np.ndarray]:
        """What the model has learned (its histograms and update count), as plain arrays for a saved scene state."""
        return {"shadow_hist_g": self._hist_g, "shadow_hist_kr": self._hist_kr, "shadow_hist_kb": self._hist_kb,
                "shadow_updates": np.array(self.updates)}

    def restore_state(self, state, source: str = "state") -> None:
        """Put back :meth:`state_arrays`; ``ValueError`` naming ``source`` when its grid is not this model's."""
        for name, hist in (("shadow_hist_g", self._hist_g), ("shadow_hist_kr", self._hist_kr),
                           ("shadow_hist_kb", self._hist_kb)):
            if np.shape(state.get(name)) != hist.shape:
                raise ValueError(f"calibration state {source!r}: the shadow model's grid differs from this one's "
                                 f"({name} {np.shape(state.get(name))}, here {hist.shape})")
        self._hist_g[...] = state["shadow_hist_g"]
        self._hist_kr[...] = state["shadow_hist_kr"]
        self._hist_kb[...] = state["shadow_hist_kb"]
        self.updates = int(state["shadow_updates"])
        self._cache = self._g_cache = None

    def update(self, image: np.ndarray, background: np.ndarray, noise=None, mask: np.ndarray | None = None,
               sigmas: tuple | None = None) -> int:
        """Learn from one frame against the shadow-free ``background`` (both linear RGB). Returns the number of
        candidates used. ``sigmas``: as for :meth:`candidates`. With ``backend="numba"`` (and a tabulated noise
        model or none, its sigmas not given) the compiled learning of :mod:`.shadow_kernels`: the same state."""
        if self._compiled_update(noise, sigmas):
            return self._update_compiled(image, background, noise, mask)
        ok, log_ratio = self.candidates(image, background, noise, mask, sigmas)
        keep = 1.0 - self.forgetting
        for h in (self._hist_g, self._hist_kr, self._hist_kb):
            h *= keep
        self._cache = self._g_cache = None
        index = np.flatnonzero(ok.ravel())
        if index.size > self.max_samples:
            index = self._rng.choice(index, self.max_samples, replace=False)
        self.last_candidates = int(index.size)
        self.updates += 1
        if index.size == 0:
            return 0
        bg = np.asarray(background, dtype=np.float32).reshape(-1, 3)[index]
        lr = log_ratio.reshape(-1, 3)[index].astype(np.float64)
        b = self._bin_of(bg)
        nh = self._hist_g.shape[1]
        size = self._hist_g.size

        def add(hist, edges, bins, values, inside_only=False):
            k = np.searchsorted(edges, values, side="right") - 1
            if inside_only:   # values beyond the histogram's range are not counted
                keep = (k >= 0) & (k < nh)
                bins, k = bins[keep], k[keep]
            k = np.clip(k, 0, nh - 1)
            hist += np.bincount(bins * nh + k, minlength=size).reshape(hist.shape)

        # the umbra's histogram counts only what lies in its range: clipped into its end bins, every candidate
        # darker than the range (CDnet highway's grey cars, ratio 0.01-0.025 with the neutral prior) piled up
        # in the first bin, the highest peak, and became the umbra
        add(self._hist_g, self._g_edges, b, lr[:, 1] - self._prior_log[b, 1], inside_only=self.umbra == "mode")
        if self.umbra == "mode":
            # the colour is voted for by the candidates near the umbra of their bin, this frame included (the
            # first frame with a shadow already finds its peak; the prior's guess never attracts the votes):
            # the umbra part of the estimate only, kept for the whole estimate (the colour's votes leave it)
            umbra_log = self._estimate_umbra()[2][b]
            deep = np.abs(lr[:, 1] - umbra_log) <= self.mode_window
        else:
            deep = lr[:, 1] <= np.log(self.deep)
        if np.any(deep):
            g = lr[deep, 1]
            bd = b[deep]
            add(self._hist_kr, self._k_edges, bd, lr[deep, 0] / g - self._prior_k[bd, 0])
            add(self._hist_kb, self._k_edges, bd, lr[deep, 2] / g - self._prior_k[bd, 1])
        self._cache = None
        return int(index.size)

    def _compiled_update(self, noise, sigmas) -> bool:
        if self.backend != "numba":
            return False
        if sigmas is not None and any(s is not None for s in sigmas):
            return False
        return noise is None or (hasattr(noise, "table") and hasattr(noise, "_scale"))

    def _update_compiled(self, image, background, noise, mask) -> int:
        """:meth:`update` by :mod:`.shadow_kernels`: the candidates' elementwise tests and the quotients gathered
        in one pass over the mask, their float32 logs by numpy (its values), the chroma test and the counts
        compiled; nothing full-frame is allocated."""
        from . import shadow_kernels as sk

        image = np.asarray(image, dtype=np.float32)
        background = np.asarray(background, dtype=np.float32)
        if image.shape != background.shape or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image {image.shape} and background {background.shape} must both be (H, W, 3)")
        if mask is not None and np.shape(mask) != image.shape[:2]:
            raise ValueError(f"mask {np.shape(mask)} must be the image's {image.shape[:2]}")
        index, quotient = sk.gather_rows(image, background, mask, self.max_value, noise, self.margin_sigma, _EPS)
        logs = np.log(quotient)                    # numpy's float32 log, as the reference's
        bg_rows = background.reshape(-1, 3)[index]
        if index.size:
            log_ratio, _, _ = self._estimate()
            votes = float(self._hist_kr.sum())
            tolerance = self.chroma_tolerance + self.chroma_tolerance_unlearned * self.borrow / (self.borrow + votes)
            good = sk.select_candidates(logs, bg_rows, np.log(self.darkest), np.log(self.lightest),
                                        self.prior.matrix, log_ratio - self._prior_log, self.grid, self.extent,
                                        _EPS, tolerance, self.chroma_tolerance_depth)
            index, logs = index[good], logs[good]
        if index.size > self.max_samples:
            chosen = self._rng.choice(index, self.max_samples, replace=False)
            at = np.searchsorted(index, chosen)    # ``index`` ascending: the chosen rows, in the chosen order
            index, logs = chosen, logs[at]
        self.last_candidates = int(index.size)
        self.updates += 1
        scratch = self._scratch()
        keep = 1.0 - self.forgetting
        bins = sk.accumulate_umbra(self, keep, logs[:, :3], logs[:, 3:], scratch)
        self._cache = self._g_cache = None
        if index.size == 0:
            return 0
        umbra_log = self._estimate_umbra()[2] if self.umbra == "mode" else None
        sk.accumulate_colour(self, logs[:, :3], bins, umbra_log, scratch)
        self._cache = None
        return int(index.size)

    def _scratch(self):
        """Per-cell counts (zero between updates) and the list of touched cells, for the compiled counts."""
        size = self._hist_g.size
        if getattr(self, "_counts", None) is None or self._counts[0].size != size:
            self._counts = (np.zeros(size, np.int64), np.empty(size, np.int64))
        return self._counts

    # -- the estimate ------------------------------------------------------------------------------------------
    @staticmethod
    def _quantile(hist: np.ndarray, edges: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
        """Per row: the ``q`` quantile of a histogram (linear within a bin) and the row's total."""
        total = hist.sum(axis=-1)
        cum = np.cumsum(hist, axis=-1)
        target = q * total
        k = np.minimum((cum < target[:, None]).sum(axis=-1), hist.shape[-1] - 1)
        rows = np.arange(hist.shape[0])
        before = np.where(k > 0, cum[rows, np.maximum(k - 1, 0)], 0.0)
        frac = np.clip((target - before) / np.maximum(hist[rows, k], _EPS), 0.0, 1.0)
        value = edges[k] + frac * (edges[k + 1] - edges[k])
        return np.where(total > 0, value, 0.0), total

    def _mode(self, hist: np.ndarray, edges: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
        """Per row: the peak of the histogram smoothed by a Gaussian of ``mode_smoothing`` (in the edges' units)
        less the histogram smoothed by four times that (a difference of Gaussians, a peak detector), refined by a
        parabola through the peak and its neighbours; and the row's total."""
        width = edges[1] - edges[0]
        from scipy.ndimage import gaussian_filter1d

        sigma = max(self.mode_smoothing / width, 0.5)
        hist = np.asarray(hist, float)
        upper = self._mode_upper(hist.shape[0])
        centres = 0.5 * (edges[:-1] + edges[1:])
        if self.backend == "numba":
            from .shadow_kernels import mode_rows

            return mode_rows(hist, *self._dog_weights(sigma, hist.shape[1]), centres, upper, edges[0], width)
        # a difference of Gaussians: the umbra is a narrow peak; a penumbra's ramp (uniform in n, so a density
        # growing towards 1 in log ratio) and the broad spread of dark objects are taken off by the wider one
        smooth = (gaussian_filter1d(hist, sigma, axis=1, mode="constant")
                  - gaussian_filter1d(hist, 4.0 * sigma, axis=1, mode="constant"))
        inside = centres[None, :] <= upper[:, None]
        smooth = np.where(inside, smooth, -np.inf)
        k = np.argmax(smooth, axis=1)
        rows = np.arange(hist.shape[0])
        left = smooth[rows, np.maximum(k - 1, 0)]
        right = smooth[rows, np.minimum(k + 1, hist.shape[1] - 1)]
        mid = smooth[rows, k]
        left = np.where(np.isfinite(left), left, mid)
        right = np.where(np.isfinite(right), right, mid)
        denom = left - 2 * mid + right
        delta = np.where(np.abs(denom) > 1e-12, 0.5 * (left - right) / np.where(denom == 0, 1, denom), 0.0)
        value = edges[0] + (k + 0.5 + np.clip(delta, -0.5, 0.5)) * width
        total = hist.sum(axis=1)
        return np.where(total > 0, value, 0.0), total

    def _mode_upper(self, rows: int) -> np.ndarray:
        """The mode's cut per row (the bins' rows, or 1 for the pooled row, at the prior's mean): not within three
        smoothing widths of the ``lightest`` cut, where the noise of unchanged pixels, cut off by the window, makes
        a cliff (a peak of the difference) that is no umbra."""
        prior_g = self._prior_log[:, 1] if rows == self._prior_log.shape[0] else \
            np.full(rows, float(np.mean(self._prior_log[:, 1])))
        return np.log(self.lightest) - prior_g - 3.0 * self.mode_smoothing

    def _quantile_rows(self, hist: np.ndarray, edges: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
        if self.backend == "numba":
            from .shadow_kernels import quantile_rows

            return quantile_rows(hist, edges, q, _EPS)
        return self._quantile(hist, edges, q)

    def _dog_weights(self, sigma: float, bins: int):
        """The compiled mode's two Gaussians' weights (scipy's), kept per smoothing."""
        key = (sigma, bins)
        if getattr(self, "_dog", (None,))[0] != key:
            from .shadow_kernels import gaussian_weights

            self._dog = (key, gaussian_weights(sigma), gaussian_weights(4.0 * sigma))
        return self._dog[1], self._dog[2]

    def _shrunk(self, hist: np.ndarray, edges: np.ndarray, q: float,
                mode: bool = False) -> tuple[np.ndarray, np.ndarray]:
        if self.backend == "numba":
            from . import shadow_kernels as sk

            if not mode:
                return sk.shrunk_quantile(hist, edges, q, _EPS, self.borrow)
            width = edges[1] - edges[0]
            sigma = max(self.mode_smoothing / width, 0.5)
            narrow, wide = self._dog_weights(sigma, hist.shape[1])
            return sk.shrunk_mode(hist, narrow, wide, 0.5 * (edges[:-1] + edges[1:]), self._mode_upper(hist.shape[0]),
                                  self._mode_upper(1)[0], edges[0], width, self.borrow)
        stat = self._mode if mode else self._quantile_rows
        local, w = stat(hist, edges, q)
        pooled, wp = stat(hist.sum(axis=0, keepdims=True), edges, q)
        pooled = pooled[0] * wp[0] / (wp[0] + self.borrow)
        shrink = w / (w + self.borrow)
        return shrink * local + (1.0 - shrink) * pooled, w + self.borrow * wp[0] / (wp[0] + self.borrow)

    def _spread(self, hist: np.ndarray, edges: np.ndarray, centre: np.ndarray, dark_side: bool = False):
        """Per bin: the RMS distance from ``centre`` of the histogram's mass within ``mode_window`` of it (below
        it only, with ``dark_side``), shrunk towards the pooled value as the estimates are (``borrow``)."""
        centres = 0.5 * (edges[:-1] + edges[1:])
        if self.backend == "numba":
            from .shadow_kernels import spread

            return spread(hist, centres, centre, self.mode_window, dark_side, _EPS, self.borrow)

        def rms(h, c):
            d = centres[None, :] - c[:, None]
            near = (np.abs(d) <= self.mode_window) & ((d <= 0) if dark_side else True)
            w = np.where(near, h, 0.0)
            total = w.sum(axis=1)
            return np.sqrt((w * d * d).sum(axis=1) / np.maximum(total, _EPS)), total

        local, w = rms(hist, centre)
        pooled_hist = hist.sum(axis=0, keepdims=True)
        pooled_centre = np.array([float(np.sum(centre * hist.sum(axis=1)) / max(float(hist.sum()), _EPS))])
        pooled, wp = rms(pooled_hist, pooled_centre)
        shrink = w / (w + self.borrow)
        return shrink * local + (1.0 - shrink) * pooled[0] * wp[0] / (wp[0] + self.borrow)

    def _estimate_umbra(self):
        """The umbra part of the estimate, ``(dg, n_g, log_g)``: the learned offset of the green log ratio per bin,
        its weight and the umbra's green log ratio (clipped to ``[log min_ratio, log lightest]``); kept until the
        umbra's histogram changes (the colour's votes in :meth:`update` need it, and leave it as it is)."""
        if self._g_cache is None:
            dg, n_g = self._shrunk(self._hist_g, self._g_edges, self.depth_quantile, mode=self.umbra == "mode")
            log_g = np.minimum(self._prior_log[:, 1] + dg, np.log(self.lightest))
            if self.min_ratio is not None:
                log_g = np.maximum(log_g, np.log(self.min_ratio))
            self._g_cache = (dg, n_g, log_g)
        return self._g_cache

    def _estimate(self):
        if self._cache is not None:
            return self._cache
        dg, n_g, log_g = self._estimate_umbra()
        dkr, n_r = self._shrunk(self._hist_kr, self._k_edges, 0.5)
        dkb, n_b = self._shrunk(self._hist_kb, self._k_edges, 0.5)
        k_r = np.maximum(self._prior_k[:, 0] + dkr, 0.05)
        k_b = np.maximum(self._prior_k[:, 1] + dkb, 0.05)
        log_ratio = np.stack([k_r * log_g, log_g, k_b * log_g], axis=1)
        n_eff = np.minimum(n_g, np.minimum(n_r, n_b))
        error = np.sqrt(self.error_floor**2 + self.prior_error**2 * self.borrow / (self.borrow + n_eff))
        error = np.repeat(error[:, None], 3, axis=1)
        if self.learned_error:
            # the spread the scene's own umbra shows (a response curve other than the assumed one, a grain the
            # shadow scales unevenly, compression): the RMS distance of the candidates on the umbra's dark side
            # within ``mode_window`` of it, in log green ratio (~ relative), shrunk to the pooled one like the
            # umbra; the colour's spread adds ``|log r_G|`` times the spread of ``k``
            s_g = self._spread(self._hist_g, self._g_edges, dg, dark_side=True)
            s_r = self._spread(self._hist_kr, self._k_edges, dkr)
            s_b = self._spread(self._hist_kb, self._k_edges, dkb)
            spread = np.stack([np.hypot(k_r * s_g, log_g * s_r), s_g, np.hypot(k_b * s_g, log_g * s_b)], axis=1)
            error = np.sqrt(error**2 + spread**2)
        self._cache = (log_ratio, error, self._hist_g.sum(axis=1))
        return self._cache

    def _lookup(self, lit_rgb: np.ndarray, table: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of a per-bin table (nb, 3) at the colours ``lit_rgb`` (..., 3) (compiled when
        numba is there: :func:`~.kernels.bilinear_lookup`, the same values)."""
        lit_rgb = np.asarray(lit_rgb, dtype=np.float64)
        from . import kernels

        if kernels.AVAILABLE and lit_rgb.ndim >= 1 and lit_rgb.shape[-1] == 3:
            return kernels.bilinear_lookup(lit_rgb, table, self.grid, self.extent, _EPS)
        g = np.maximum(lit_rgb[..., 1], _EPS)
        u = np.log(np.maximum(lit_rgb[..., 0], _EPS) / g)
        v = np.log(np.maximum(lit_rgb[..., 2], _EPS) / g)
        fu = np.clip((u + self.extent) / (2 * self.extent) * self.grid - 0.5, 0, self.grid - 1)
        fv = np.clip((v + self.extent) / (2 * self.extent) * self.grid - 0.5, 0, self.grid - 1)
        u0, v0 = np.floor(fu).astype(np.int64), np.floor(fv).astype(np.int64)
        u1, v1 = np.minimum(u0 + 1, self.grid - 1), np.minimum(v0 + 1, self.grid - 1)
        a, b = (fu - u0)[..., None], (fv - v0)[..., None]
        t = table.reshape(self.grid, self.grid, -1)
        return ((1 - a) * (1 - b) * t[u0, v0] + a * (1 - b) * t[u1, v0] + (1 - a) * b * t[u0, v1]
                + a * b * t[u1, v1])

    def shadow_ratio(self, lit_rgb: np.ndarray) -> np.ndarray:
        """Per-channel shadow ratio ``P(0)/P(1)`` for fully lit colours ``lit_rgb`` (..., 3): the prior's colour
        dependence (evaluated at the colour itself) plus the learned offset of its chromaticity bin."""
        lit_rgb = np.asarray(lit_rgb, dtype=np.float64)
        log_ratio, _, _ = self._estimate()
        if self.backend == "numba" and lit_rgb.ndim >= 1 and lit_rgb.shape[-1] == 3:
            from .shadow_kernels import shadow_ratio_rows

            return shadow_ratio_rows(lit_rgb, self.prior.matrix, log_ratio - self._prior_log, self.grid,
                                     self.extent, _EPS)
        offset = self._lookup(lit_rgb, log_ratio - self._prior_log)
        return np.clip(self.prior.ratio(lit_rgb) * np.exp(offset), 0.01, 1.0)

    def shadow_ratio_error(self, lit_rgb: np.ndarray) -> np.ndarray:
        """1-sigma relative error of :meth:`shadow_ratio` (..., 3): ``error_floor`` combined with the prior's
        error, shrinking as the colour's bin (or the pooled estimate) gathers samples."""
        _, error, _ = self._estimate()
        return self._lookup(lit_rgb, error)

    def shadow_ratio_and_error(self, lit_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(shadow_ratio(lit_rgb), shadow_ratio_error(lit_rgb))``; compiled (``backend="numba"``) in one pass,
        the bilinear weights of a colour made once for both."""
        lit_rgb = np.asarray(lit_rgb, dtype=np.float64)
        if self.backend == "numba" and lit_rgb.ndim >= 1 and lit_rgb.shape[-1] == 3:
            from .shadow_kernels import shadow_ratio_rows

            log_ratio, error, _ = self._estimate()
            return shadow_ratio_rows(lit_rgb, self.prior.matrix, log_ratio - self._prior_log, self.grid,
                                     self.extent, _EPS, error=error)
        return self.shadow_ratio(lit_rgb), self.shadow_ratio_error(lit_rgb)

    def samples(self, lit_rgb: np.ndarray) -> np.ndarray:
        """The (forgetting-weighted) number of umbra samples behind the bin of each colour."""
        _, _, w = self._estimate()
        return w[self._bin_of(np.asarray(lit_rgb, dtype=np.float64))]

    # -- the ShadowLines / illuminant interface ----------------------------------------------------------------
    def _grid_lines(self, which: np.ndarray) -> GridShadowLines:
        lit = self._centre_rgb[which]
        ambient = lit * self.shadow_ratio(lit)
        names = [f"scene-{i // self.grid}-{i % self.grid}" for i in np.flatnonzero(which)]
        return GridShadowLines(names, ambient, lit)

    @property
    def lines(self) -> GridShadowLines:
        """Lines of the bins that have learned from shadows (all bins while none has)."""
        _, _, w = self._estimate()
        populated = w >= 0.1 * self.borrow
        return self._grid_lines(populated if np.any(populated) else np.ones_like(populated))

    @property
    def interpolated(self) -> GridShadowLines:
        """A line at the centre of every chromaticity bin."""
        return self._grid_lines(np.ones(self._hist_g.shape[0], dtype=bool))

    @property
    def model(self) -> "SceneShadowModel":
        return self

    def summary(self) -> dict:
        """What has been learned: pooled umbra ratio for a neutral colour, samples, populated bins."""
        _, _, w = self._estimate()
        grey = np.full(3, 0.5 * self.max_value)
        return {
            "prior_source": self.prior_source,
            "prior_ratio_grey": self.prior.ratio(grey).round(4).tolist(),
            "ratio_grey": self.shadow_ratio(grey).round(4).tolist(),
            "error_grey": self.shadow_ratio_error(grey).round(4).tolist(),
            "updates": self.updates,
            "umbra_samples": float(w.sum()),
            "populated_bins": int(np.count_nonzero(w >= 0.1 * self.borrow)),
        }
