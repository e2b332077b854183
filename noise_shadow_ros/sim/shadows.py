"""The ``shadows`` scene: a textured floor, objects entering and moving, soft cast shadows from an area light.

Geometry (seen straight down by an orthographic camera, 1 pixel = 1 floor unit):

- The floor is a Voronoi tiling of several surfaces (chart colours, a chart neutral and surfaces that are
  not on the chart) with one horizontal "rug" of a single surface across it.
- Objects are flat cards at height ``h`` above the floor, always fully lit (n = 1 on an object).
- The direct light is a disk of angular radius ``alpha`` at zenith angle ``theta`` and azimuth ``phi``.  A
  floor point sees the part of the disk not hidden by the card; seen from the floor, the disk maps to an
  ellipse at the card's height with semi-axes ``h alpha / cos^2 theta`` (radial) and ``h alpha / cos theta``
  (tangential), centred ``h tan theta`` towards the light.  The occluded share of the light is the card's
  silhouette correlated with that (uniform) ellipse, so ``n = 1 - occluded`` (4.12) has an umbra, a
  penumbra and a soft edge.  Several objects combine as a product of their transmittances (exact when
  their shadows do not overlap).
- One object is a metamer of the rug *in shadow*: lit, it has the camera colour of the rug at n = 0 (with a
  different spectrum), and it travels along the rug -- the hard case for any shadow detector.

Per frame, rendering is labels -> per-surface electrons (cached spectral integrals) -> per-pixel
``E(n)`` mix -> camera capture, all vectorised.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from noise_shadow_ros.core.noise.model import CameraModel, camera_preset
from noise_shadow_ros.sim.flat import parse_size
from noise_shadow_ros.sim.spectra import (
    IlluminationPair,
    SurfaceRGB,
    colorchecker_reflectances,
    exposure_for_level,
    illumination_pair,
    metamer,
    random_reflectances,
    render_surfaces,
)

__all__ = ["ShadowsFrame", "ShadowsScene", "ShadowObject", "shadows_scene",
           "LABEL_BACKGROUND", "LABEL_SHADOW", "LABEL_UNKNOWN", "LABEL_OBJECT"]

#: CDnet ground-truth values.
LABEL_BACKGROUND, LABEL_SHADOW, LABEL_UNKNOWN, LABEL_OBJECT = 0, 50, 170, 255

_COLOURED_CHART = ["moderate red", "foliage", "orange yellow", "blue", "yellow green", "cyan", "purplish blue",
                   "orange", "green", "magenta", "blue sky", "red"]


@dataclass
class ShadowsFrame:
    """One frame and its ground truth.

    ``image`` ``(H, W, 3)`` (or ``(H, W)`` raw) DN; ``object_mask`` / ``shadow_mask`` bool ``(H, W)``
    (shadow: ``n < 1`` and no object); ``n_map`` float32 ``(H, W)`` in [0, 1] (1 on objects);
    ``noise_free`` / ``shadow_free`` float32 DN: the expected camera output with and without the cast shadows
    (objects present in both); ``labels`` uint8 CDnet values (0 background, 50 shadow, 170 unknown: the
    faint penumbra tail ``n >= penumbra_unknown`` and a 1-pixel ring around objects, 255 object);
    ``surface_labels`` int16 index into ``ShadowsScene.surface_names`` of what each pixel shows.
    """

    index: int
    image: np.ndarray
    object_mask: np.ndarray
    shadow_mask: np.ndarray
    n_map: np.ndarray
    noise_free: np.ndarray | None
    shadow_free: np.ndarray | None
    labels: np.ndarray
    surface_labels: np.ndarray


@dataclass
class ShadowObject:
    """A flat card at ``height`` above the floor: its silhouette, surface and straight-line path."""

    name: str
    surface: int
    height: float
    mask: np.ndarray  # (h, w) bool silhouette
    occlusion: np.ndarray  # (h + 2m, w + 2m) float32 occluded share of the light, in the card's frame
    margin: int
    start: tuple[float, float]  # (x, y) of the silhouette's top-left at frame `enter`
    end: tuple[float, float]
    enter: int
    leave: int

    def top_left(self, k: int) -> tuple[int, int] | None:
        """Integer (x, y) of the silhouette's top-left corner at frame ``k``, or None when not in the scene."""
        if k < self.enter or k > self.leave:
            return None
        u = 0.0 if self.leave == self.enter else (k - self.enter) / (self.leave - self.enter)
        return (int(round(self.start[0] + u * (self.end[0] - self.start[0]))),
                int(round(self.start[1] + u * (self.end[1] - self.start[1]))))


def _paste_slices(dst_shape, top_left, patch_shape):
    """Slices of the destination and the patch where a patch placed at ``top_left`` overlaps the image."""
    x, y = top_left
    ph, pw = patch_shape
    h, w = dst_shape
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + pw, w), min(y + ph, h)
    if x0 >= x1 or y0 >= y1:
        return None
    return (slice(y0, y1), slice(x0, x1)), (slice(y0 - y, y1 - y), slice(x0 - x, x1 - x))


@dataclass
class ShadowsScene:
    """A seeded ``shadows`` scene; :meth:`frames` renders it frame by frame (each frame from its own seed,
    so frame ``k`` is the same bytes however it is reached)."""

    camera: CameraModel
    pair: IlluminationPair
    size: tuple[int, int]
    n_frames: int
    seed: int
    exposure_s: float
    surface_names: list[str]
    surfaces: SurfaceRGB
    reflectances: np.ndarray
    floor_labels: np.ndarray
    objects: list[ShadowObject]
    light: dict
    penumbra_unknown: float
    truth: dict = field(default_factory=dict)

    def __post_init__(self):
        from noise_shadow_ros.core.noise.model import _cfa_index, mosaic

        lab = self.floor_labels
        ambient = self.surfaces.ambient_electrons.astype(np.float32)[lab]
        direct = (self.surfaces.lit_electrons - self.surfaces.ambient_electrons).astype(np.float32)[lab]
        lit = self.surfaces.lit_electrons.astype(np.float32)[lab]
        cfa = self.camera.cfa
        # a Bayer camera sees one channel per pixel: render straight into its CFA map (a third of the work)
        self._cfa_index = None if cfa is None else _cfa_index(cfa, self.shape)
        if cfa is not None:
            ambient, direct, lit = mosaic(ambient, cfa), mosaic(direct, cfa), mosaic(lit, cfa)
        self._floor_ambient, self._floor_direct, self._floor_lit = ambient, direct, lit
        self._object_lit = self.surfaces.lit_electrons.astype(np.float32)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.size[1], self.size[0])

    def background(self, k: int) -> np.ndarray:
        """``(k, H, W, 3)`` DN frames of the empty scene (no objects, no shadows), e.g. to average into a
        reference image."""
        k = int(k)
        if k < 1:
            raise ValueError(f"background: k must be >= 1, got {k}")
        return self.camera.capture(self._floor_lit, exposure_s=self.exposure_s,
                                   rng=np.random.default_rng([self.seed, 1]), frames=k)

    def background_noise_free(self) -> np.ndarray:
        """The expected output of the empty scene (float32 DN, read-only, cached)."""
        if getattr(self, "_background_nf", None) is None:
            self._background_nf = self.camera.noise_free(self._floor_lit, exposure_s=self.exposure_s)
            self._background_nf.setflags(write=False)
        return self._background_nf

    def render(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free geometry of frame ``k``: ``(electrons, n_map, object_mask, surface_labels)``; the expected
        photo-electrons are ``(H, W, 3)``, or the ``(H, W)`` CFA map for a Bayer camera."""
        return self._render(k)[:4]

    def _render(self, k: int):
        h, w = self.shape
        object_boxes, shadow_boxes = [], []
        n = np.ones((h, w), np.float32)
        placed = []
        for obj in self.objects:
            tl = obj.top_left(k)
            if tl is None:
                continue
            placed.append((obj, tl))
            shadow_tl = (tl[0] - obj.margin, tl[1] - obj.margin)
            sl = _paste_slices((h, w), shadow_tl, obj.occlusion.shape)
            if sl is not None:
                n[sl[0]] *= 1.0 - obj.occlusion[sl[1]]
                shadow_boxes.append((sl[0][1].start, sl[0][0].start, sl[0][1].stop, sl[0][0].stop))
        electrons = self._floor_direct * (n if self._cfa_index is not None else n[..., None])
        electrons += self._floor_ambient
        object_mask = np.zeros((h, w), bool)
        surface_labels = self.floor_labels.copy()
        for obj, tl in sorted(placed, key=lambda p: p[0].height):
            sl = _paste_slices((h, w), tl, obj.mask.shape)
            if sl is None:
                continue
            m = obj.mask[sl[1]]
            object_mask[sl[0]] |= m
            object_boxes.append((sl[0][1].start, sl[0][0].start, sl[0][1].stop, sl[0][0].stop))
            if self._cfa_index is None:
                electrons[sl[0]][m] = self._object_lit[obj.surface]
            else:
                electrons[sl[0]][m] = self._object_lit[obj.surface][self._cfa_index[sl[0]][m]]
            surface_labels[sl[0]][m] = obj.surface
        n[object_mask] = 1.0
        return electrons, n, object_mask, surface_labels, object_boxes, shadow_boxes

    def _local_noise_free(self, electrons: np.ndarray, boxes) -> np.ndarray:
        """The expected output of ``electrons``, which equal the empty lit floor outside ``boxes``: the cached
        empty-scene expectation with the demosaic redone only in (even-aligned, 2 px larger) crops."""
        out = self.background_noise_free().copy()
        h, w = self.shape
        for x0, y0, x1, y1 in boxes:
            cx0, cy0 = max(0, (x0 - 2) // 2 * 2), max(0, (y0 - 2) // 2 * 2)
            cx1, cy1 = min(w, x1 + 2), min(h, y1 + 2)
            crop = self.camera.noise_free(electrons[cy0:cy1, cx0:cx1], exposure_s=self.exposure_s)
            # a crop's own border rows/columns are only right where they are the image's border
            ix0 = 0 if cx0 == 0 else 1
            iy0 = 0 if cy0 == 0 else 1
            ix1 = crop.shape[1] if cx1 == w else crop.shape[1] - 1
            iy1 = crop.shape[0] if cy1 == h else crop.shape[0] - 1
            out[cy0 + iy0:cy0 + iy1, cx0 + ix0:cx0 + ix1] = crop[iy0:iy1, ix0:ix1]
        return out

    def frame(self, k: int, *, with_truth: bool = True) -> ShadowsFrame:
        """Frame ``k`` (0-based) and its ground truth (``noise_free`` / ``shadow_free`` are None without
        ``with_truth``, which saves two demosaics)."""
        k = int(k)
        if not 0 <= k < self.n_frames:
            raise ValueError(f"frame index must be in [0, {self.n_frames}), got {k}")
        electrons, n, object_mask, surface_labels, object_boxes, shadow_boxes = self._render(k)
        image = self.camera.capture(electrons, exposure_s=self.exposure_s,
                                    rng=np.random.default_rng([self.seed, 2, k]))[0]
        noise_free = shadow_free = None
        if with_truth:
            noise_free = self._local_noise_free(electrons, object_boxes + shadow_boxes)
            free_e = self._floor_lit.copy()
            free_e[object_mask] = electrons[object_mask]
            shadow_free = self._local_noise_free(free_e, object_boxes)
        shadow_mask = (n < 1.0) & ~object_mask
        labels = np.zeros(n.shape, np.uint8)
        labels[shadow_mask] = LABEL_SHADOW
        labels[shadow_mask & (n >= self.penumbra_unknown)] = LABEL_UNKNOWN
        if object_mask.any():
            import cv2

            ring = cv2.dilate(object_mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~object_mask
            labels[ring] = LABEL_UNKNOWN
        labels[object_mask] = LABEL_OBJECT
        return ShadowsFrame(k, image, object_mask, shadow_mask, n, noise_free, shadow_free, labels, surface_labels)

    def frames(self, *, with_truth: bool = True, start: int = 0) -> Iterator[ShadowsFrame]:
        """Iterate over the frames ``start .. n_frames - 1``."""
        for k in range(int(start), self.n_frames):
            yield self.frame(k, with_truth=with_truth)


# ---------------------------------------------------------------------------------------------- building
def _light_kernel(height: float, zenith: float, azimuth: float, radius: float, supersample: int = 4):
    """The light disk as seen from the floor, mapped to the card's plane: a uniform ellipse (normalised
    weights) with semi-axes ``h alpha / cos^2 theta`` along the azimuth and ``h alpha / cos theta`` across."""
    a = max(height * math.tan(radius) / math.cos(zenith) ** 2, 0.05)
    b = max(height * math.tan(radius) / math.cos(zenith), 0.05)
    half = int(math.ceil(max(a, b))) + 1
    s = supersample
    grid = (np.arange((2 * half + 1) * s) + 0.5) / s - (half + 0.5)
    yy, xx = np.meshgrid(grid, grid, indexing="ij")
    u = xx * math.cos(azimuth) + yy * math.sin(azimuth)
    v = -xx * math.sin(azimuth) + yy * math.cos(azimuth)
    inside = ((u / a) ** 2 + (v / b) ** 2 <= 1.0).astype(np.float64)
    kernel = inside.reshape(2 * half + 1, s, 2 * half + 1, s).sum(axis=(1, 3))
    if kernel.sum() == 0:
        kernel[half, half] = 1.0
    return (kernel / kernel.sum()).astype(np.float32), a, b


def _silhouette(shape: str, width: int, height: int, angle_deg: float) -> np.ndarray:
    import cv2

    size = int(math.ceil(math.hypot(width, height))) + 2
    canvas = np.zeros((size, size), np.uint8)
    centre = (size / 2 - 0.5, size / 2 - 0.5)
    if shape == "ellipse":
        cv2.ellipse(canvas, (int(round(centre[0] * 16)), int(round(centre[1] * 16))),
                    (int(round(width / 2 * 16)), int(round(height / 2 * 16))), angle_deg, 0, 360, 1, -1,
                    lineType=cv2.LINE_8, shift=4)
    else:
        box = cv2.boxPoints((centre, (float(width), float(height)), float(angle_deg)))
        cv2.fillPoly(canvas, [np.round(box * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    ys, xs = np.nonzero(canvas)
    return canvas[ys.min():ys.max() + 1, xs.min():xs.max() + 1].astype(bool)


def _occlusion(mask: np.ndarray, height: float, zenith: float, azimuth: float, radius: float):
    """Occluded share of the light on the floor around a card, in a patch with a margin, and the margin."""
    import cv2

    kernel, a, b = _light_kernel(height, zenith, azimuth, radius)
    shift = height * math.tan(zenith)
    dx, dy = -shift * math.cos(azimuth), -shift * math.sin(azimuth)  # shadow falls away from the light
    margin = int(math.ceil(shift + max(a, b))) + 2
    padded = np.zeros((mask.shape[0] + 2 * margin, mask.shape[1] + 2 * margin), np.float32)
    # floor point p is occluded for offset k if p + (shift towards light) + k is on the card; i.e. the card
    # silhouette moved by (dx, dy), correlated with the light kernel
    ix, iy = int(round(dx)), int(round(dy))
    padded[margin + iy:margin + iy + mask.shape[0], margin + ix:margin + ix + mask.shape[1]] = mask
    occ = cv2.filter2D(padded, -1, kernel, borderType=cv2.BORDER_CONSTANT)  # correlation (kernel symmetric)
    occ = np.clip(occ, 0.0, 1.0)
    occ[occ < 1e-3] = 0.0  # below a thousandth of the direct light: not a shadow
    occ[occ > 1 - 1e-4] = 1.0
    return occ.astype(np.float32), margin, (a, b), (float(ix), float(iy))


def _voronoi_floor(w: int, h: int, n_cells: int, n_surfaces: int, rng) -> np.ndarray:
    gx = int(math.ceil(math.sqrt(n_cells * w / h)))
    gy = int(math.ceil(n_cells / gx))
    cx = (np.arange(gx) + 0.5) / gx * w
    cy = (np.arange(gy) + 0.5) / gy * h
    pts = np.stack(np.meshgrid(cx, cy), axis=-1).reshape(-1, 2)
    pts += rng.uniform(-0.35, 0.35, pts.shape) * [w / gx, h / gy]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    pts = pts.astype(np.float32)
    cell = np.zeros((h, w), np.int64)
    best = np.full((h, w), np.inf, np.float32)
    for i, (px, py) in enumerate(pts):
        d = (xx - px) ** 2 + (yy - py) ** 2
        closer = d < best
        best[closer] = d[closer]
        cell[closer] = i
    assign = np.concatenate([np.arange(n_surfaces), rng.integers(0, n_surfaces, max(0, len(pts) - n_surfaces))])
    rng.shuffle(assign)
    return assign[cell].astype(np.int16)


def shadows_scene(camera="i400_ccd", illumination="indoor", *, frames: int = 30, size=(320, 240), seed: int = 0,
                  level: float = 0.8, direct_to_ambient: float | None = None, light_radius_deg: float = 5.0,
                  light_zenith_deg: float = 35.0, penumbra_unknown: float = 0.9, floor: str = "mixed") -> ShadowsScene:
    """A textured floor; objects enter, move and cast soft shadows from a disk light (4.12); exact truth.

    Parameters
    ----------
    camera, illumination
        A camera preset name or :class:`CameraModel`; an illumination pair name or :class:`IlluminationPair`.
    frames
        Number of frames; objects enter and leave within them.
    size
        ``(W, H)`` or ``"WxH"``.
    seed
        Seeds the layout, the surfaces, the light direction and the temporal noise.
    level
        Exposure: a perfect white at n = 1 reaches this fraction of full scale.
    direct_to_ambient
        Override the pair's direct / ambient illuminance ratio.
    light_radius_deg, light_zenith_deg
        Angular radius and zenith angle of the direct light (the azimuth is drawn from the seed).
    penumbra_unknown
        Shadow pixels with ``n`` at or above this are labelled 170 (unknown) rather than 50 (shadow).
    floor
        ``"mixed"``: five chart colours (the rug one of them) and three surfaces that are not on the chart;
        ``"off_chart"``: eight surfaces none of which is on the chart, like the thesis's test backgrounds
        (photographs and cloth, 5.5), where the shadow line must come from the nearest calibration line (5.6).
        The layout, the light and the objects are the same for both.
    """
    camera = camera_preset(camera)
    pair = illumination_pair(illumination, direct_to_ambient=direct_to_ambient)
    w, h = parse_size(size)
    frames = int(frames)
    if frames < 1:
        raise ValueError(f"shadows_scene: frames must be >= 1, got {frames}")
    if not 0 <= light_radius_deg < 30 or not 0 <= light_zenith_deg < 75:
        raise ValueError(f"shadows_scene: light_radius_deg must be in [0, 30) and light_zenith_deg in [0, 75), "
                         f"got {light_radius_deg!r}, {light_zenith_deg!r}")
    if not 0 < penumbra_unknown <= 1:
        raise ValueError(f"shadows_scene: penumbra_unknown must be in (0, 1], got {penumbra_unknown!r}")
    if floor not in ("mixed", "off_chart"):
        raise ValueError(f"shadows_scene: floor must be 'mixed' or 'off_chart', got {floor!r}")
    floor_kind = str(floor)  # ``floor`` is the surface map below
    rng = np.random.default_rng([int(seed), 3])
    scale = min(w, h) / 240.0

    # ---- surfaces: chart colours, a chart neutral, off-chart surfaces, the rug, and the objects'
    chart_names, chart_refl = colorchecker_reflectances()
    coloured = list(rng.choice(_COLOURED_CHART, size=4, replace=False))
    neutral = str(rng.choice(["neutral 6.5 (.44 D)", "neutral 5 (.70 D)", "neutral 8 (.23 D)"]))
    others = random_reflectances(4, seed=int(seed) * 7 + 1)
    names, refl, kinds = [], [], []
    if floor_kind == "off_chart":  # the same draws as "mixed" (same layout), other surfaces
        replacements = random_reflectances(len(coloured) + 1, seed=int(seed) * 7 + 3)
        for i, r in enumerate(replacements):
            names.append(f"floor:off_chart_{len(others) - 1 + i}")
            refl.append(r)
            kinds.append("off_chart")
    else:
        for n_ in coloured + [neutral]:
            names.append(f"chart:{n_}")
            refl.append(chart_refl[chart_names.index(n_)])
            kinds.append("chart")
    for i, r in enumerate(others[:3]):
        names.append(f"floor:off_chart_{i}")
        refl.append(r)
        kinds.append("off_chart")
    n_floor = len(names)
    rug_index = int(rng.integers(0, len(coloured)))  # the rug: one of the coloured chart surfaces (or their stand-ins)
    # objects' surfaces
    object_refl = [
        ("object:box", random_reflectances(1, seed=int(seed) * 7 + 2)[0], "off_chart"),
        ("object:ball", chart_refl[chart_names.index(str(rng.choice(["orange", "yellow", "red", "green"])))],
         "chart"),
        ("object:metamer_of_shadowed_rug", metamer(refl[rug_index], pair, camera.spectral_sensitivity,
                                                   seed=int(seed)), "metamer"),
        ("object:pole", others[3], "off_chart"),
    ]
    for n_, r, kind in object_refl:
        names.append(n_)
        refl.append(r)
        kinds.append(kind)
    refl = np.stack(refl)
    t = exposure_for_level(pair, camera, level)
    surfaces = render_surfaces(refl, pair, camera, exposure_s=t)

    # ---- floor: Voronoi cells of the floor surfaces (the rug excluded) and a horizontal rug band
    others_idx = [i for i in range(n_floor) if i != rug_index]
    floor = np.asarray(others_idx, np.int16)[_voronoi_floor(w, h, 14, len(others_idx), rng)]
    rug_y0, rug_y1 = int(round(0.58 * h)), int(round(0.86 * h))
    floor[rug_y0:rug_y1] = rug_index

    # ---- light: a disk at zenith theta; shadows fall down-right-ish (azimuth towards the light up-left)
    zenith = math.radians(light_zenith_deg)
    azimuth = math.radians(180.0 + 20.0 + rng.uniform(-15.0, 15.0))  # direction from the floor to the light
    radius = math.radians(light_radius_deg)

    # ---- objects: silhouettes, heights, paths (enter / leave within the sequence)
    first = n_floor
    specs = [
        # name index, shape, (width, height) px at 240 lines, angle, card height, path
        (first + 0, "rect", (50, 34), 20.0, 45.0, ((-0.25, 0.12), (1.05, 0.20))),
        (first + 1, "ellipse", (36, 36), 0.0, 20.0, ((0.55, -0.2), (0.62, 1.05))),
        (first + 2, "ellipse", (46, 28), 0.0, 12.0, ((1.05, 0.66), (-0.25, 0.64))),
        (first + 3, "rect", (14, 60), -10.0, 70.0, ((-0.1, 0.30), (0.9, 0.45))),
    ]
    windows = [(0.05, 0.75), (0.15, 0.85), (0.10, 0.95), (0.30, 1.00)]
    objects, objects_truth = [], []
    for (surf, shape, (ow, oh), angle, height, (p0, p1)), (e0, e1) in zip(specs, windows):
        mask = _silhouette(shape, max(3, int(round(ow * scale))), max(3, int(round(oh * scale))), angle)
        hh = height * scale
        occ, margin, axes, offset = _occlusion(mask, hh, zenith, azimuth, radius)
        start = (p0[0] * w, p0[1] * h)
        end = (p1[0] * w - mask.shape[1] * (p1[0] < 0), p1[1] * h - mask.shape[0] * (p1[1] < 0))
        start = (start[0] - mask.shape[1] * (p0[0] < 0), start[1] - mask.shape[0] * (p0[1] < 0))
        enter = min(frames - 1, int(round(e0 * (frames - 1))))
        leave = max(enter, int(round(e1 * (frames - 1))))
        objects.append(ShadowObject(names[surf], surf, hh, mask, occ, margin, start, end, enter, leave))
        objects_truth.append({
            "name": names[surf], "surface": surf, "shape": shape, "size_px": [int(mask.shape[1]), int(mask.shape[0])],
            "angle_deg": angle, "height_px": hh, "enter_frame": enter, "leave_frame": leave,
            "start_xy": list(start), "end_xy": list(end),
            "shadow_offset_px": [float(offset[0]), float(offset[1])],
            "penumbra_semi_axes_px": [float(axes[0]), float(axes[1])],
        })

    light = {"zenith_deg": light_zenith_deg, "azimuth_deg": math.degrees(azimuth) % 360.0,
             "angular_radius_deg": light_radius_deg, "shape": "disk",
             "azimuth_convention": "image x towards +y, direction from the floor towards the light"}
    surfaces_truth = {}
    for i, name in enumerate(names):
        surfaces_truth[name] = {
            "index": i,
            "kind": kinds[i],
            "role": "object" if i >= n_floor else ("rug" if i == rug_index else "floor"),
            "shadow_ratio": surfaces.shadow_ratio[i].tolist(),
            "lit_rgb": (surfaces.lit[i] + surfaces.offset_dn).tolist(),
            "ambient_rgb": (surfaces.ambient[i] + surfaces.offset_dn).tolist(),
        }
    truth = {
        "scene": "shadows",
        "seed": int(seed),
        "size": [w, h],
        "frames": frames,
        "level": float(level),
        "exposure_s": t,
        "camera": camera.truth(),
        "illumination": pair.truth(),
        "light": light,
        "surfaces": surfaces_truth,
        "surface_names": names,
        "floor": floor_kind,
        "rug": {"surface": names[rug_index], "rows": [rug_y0, rug_y1]},
        "objects": objects_truth,
        "metamer": {"object": "object:metamer_of_shadowed_rug", "matches": names[rug_index],
                    "lit_rgb": surfaces_truth["object:metamer_of_shadowed_rug"]["lit_rgb"],
                    "rug_shadowed_rgb": surfaces_truth[names[rug_index]]["ambient_rgb"]},
        "labels": {"background": LABEL_BACKGROUND, "shadow": LABEL_SHADOW, "unknown": LABEL_UNKNOWN,
                   "object": LABEL_OBJECT, "penumbra_unknown_n": penumbra_unknown},
        "offset_dn": surfaces.offset_dn.tolist(),
        "notes": "noise_free/shadow_free are the expected camera output (demosaic of the expected mosaic, "
                 "offset included, no fixed patterns); shadow_ratio = P(0)/P(1) without the offset (4.13).",
    }
    return ShadowsScene(camera, pair, (w, h), frames, int(seed), t, names, surfaces, refl, floor, objects, light,
                        float(penumbra_unknown), truth)
