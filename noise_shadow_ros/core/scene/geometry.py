"""Where a cast shadow lies: the shadow side of an object, learned from the scene.

A cast shadow falls on the side of its object away from the direct light (the sun's azimuth projected into the
image), and it ends on the scene's unchanged background. Pixels whose colour fits the shadow line of their
background (4.13, within the noise region of 5.1-5.2) are either cast shadow or the object's own surfaces that
darken the same way -- a grey car's vertical faces, turned away from a high sun, are lit by the sky alone (an
attached shadow) and are metamers of the grey road's cast shadow. The pixel test cannot tell them apart; where they
lie can:

- :class:`ShadowDirection` learns the image direction from objects to their shadows: per connected region of
  change and shadow, the offset from its change pixels' centroid to its shadow pixels' centroid, summed over
  frames with exponential forgetting (the sun moves slowly). It is quantised to the nearest image axis.
- :func:`shadow_side_split`: walking from a shadow-like pixel along that direction, a cast shadow meets the
  unchanged background sooner than it meets the object going back against it; an object's own dark face is
  nearer its object. No length scale is chosen: each pixel is assigned to the nearer of the two ends of its run.
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["ShadowDirection", "shadow_offsets", "run_lengths", "shadow_side_split"]

_AXES = {(1, 0): "down", (-1, 0): "up", (0, 1): "right", (0, -1): "left"}


_MIN_AREA = 30   # the change pixels a region needs to vote for the direction


def shadow_offsets(change: np.ndarray, shadow: np.ndarray, min_area: int = _MIN_AREA,
                   backend: str = "numpy") -> tuple[np.ndarray, float]:
    """Sum over the regions of ``change | shadow`` (8-connected) that hold at least ``min_area`` change pixels
    and some shadow pixels of ``(centroid(shadow) - centroid(change)) * min(n_change, n_shadow)`` as
    ``(dy, dx)``, and the sum of the weights. ``backend="numba"``: the per-region sums by
    :func:`~.kernels.offset_sums` (the same sums, in the same region order)."""
    change = np.asarray(change, bool)
    shadow = np.asarray(shadow, bool) & ~change
    if backend == "numba":
        from .kernels import offset_sums

        return _offsets_of_sums(offset_sums(change, shadow), min_area)
    n, lab = cv2.connectedComponents((change | shadow).astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros(2), 0.0
    ys, xs = np.indices(change.shape)
    columns = []
    for m in (change, shadow):
        lm = lab[m]
        columns += [np.bincount(lm, minlength=n).astype(float), np.bincount(lm, weights=ys[m], minlength=n),
                    np.bincount(lm, weights=xs[m], minlength=n)]
    return _offsets_of_sums(np.stack(columns, axis=1)[1:], min_area)   # label 0: the background


def _offsets_of_sums(sums: np.ndarray, min_area: int) -> tuple[np.ndarray, float]:
    """:func:`shadow_offsets` from the per-region sums (regions, 6) ``(n_change, sum y, sum x, n_shadow, sum y,
    sum x)``, the background left out (:func:`~.kernels.offset_sums`' layout)."""
    if sums.shape[0] == 0:
        return np.zeros(2), 0.0
    cc, cy, cx, sc, sy, sx = sums.T
    ok = (cc >= min_area) & (sc > 0)
    if not np.any(ok):
        return np.zeros(2), 0.0
    w = np.minimum(cc[ok], sc[ok])
    dy = sy[ok] / sc[ok] - cy[ok] / cc[ok]
    dx = sx[ok] / sc[ok] - cx[ok] / cc[ok]
    return np.array([np.sum(w * dy), np.sum(w * dx)]), float(np.sum(w))


class ShadowDirection:
    """The image direction from objects to their cast shadows, learned from labelled frames.

    Parameters
    ----------
    forgetting : weight lost per update by older frames.
    confidence : the mean offset must exceed this many standard errors (of the per-frame offsets) before the
        direction is used (a confidence level, like the detector's).
    """

    def __init__(self, forgetting: float = 0.01, confidence: float = 3.0, backend: str = "numpy"):
        if not 0.0 <= forgetting < 1.0:
            raise ValueError(f"forgetting must be in [0, 1), got {forgetting!r}")
        self.forgetting = float(forgetting)
        self.confidence = float(confidence)
        self.backend = backend    # "numba": shadow_offsets' compiled region sums (the same offsets)
        self._sum = np.zeros(2)
        self._sum2 = np.zeros(2)
        self._weight = 0.0
        self._frames = 0.0

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The running sums, as plain arrays for a saved scene state."""
        return {"direction_sum": self._sum, "direction_sum2": self._sum2,
                "direction_weight": np.array(self._weight), "direction_frames": np.array(self._frames)}

    def restore_state(self, state) -> None:
        """Put back :meth:`state_arrays`' sums."""
        self._sum = np.asarray(state["direction_sum"], dtype=float).copy()
        self._sum2 = np.asarray(state["direction_sum2"], dtype=float).copy()
        self._weight = float(state["direction_weight"])
        self._frames = float(state["direction_frames"])

    def update_labels(self, labels: np.ndarray, change_value: int, shadow_value: int) -> None:
        """:meth:`update` with ``labels == change_value`` and ``labels == shadow_value``. With the numba backend the
        region sums come from the label image itself (:func:`~.shadow_kernels.label_offset_sums`, which skips its
        empty 8-pixel words: the same regions and sums as :func:`~.kernels.offset_sums`)."""
        if change_value == shadow_value:
            raise ValueError(f"change and shadow labels must differ, both are {change_value!r}")
        if self.backend != "numba":
            self.update(labels == change_value, labels == shadow_value)
            return
        from .shadow_kernels import label_offset_sums

        self._add(*_offsets_of_sums(label_offset_sums(labels, change_value, shadow_value), _MIN_AREA))

    def update(self, change: np.ndarray, shadow: np.ndarray) -> None:
        self._add(*shadow_offsets(change, shadow, backend=self.backend))

    def _add(self, offset: np.ndarray, weight: float) -> None:
        keep = 1.0 - self.forgetting
        self._sum *= keep
        self._sum2 *= keep
        self._weight *= keep
        self._frames *= keep
        if weight > 0:
            per_frame = offset / weight
            self._sum += offset
            self._sum2 += weight * per_frame**2
            self._weight += weight
            self._frames += 1.0

    @property
    def mean(self) -> np.ndarray:
        """The weighted mean offset ``(dy, dx)`` in px (zeros before any update)."""
        return self._sum / self._weight if self._weight > 0 else np.zeros(2)

    @property
    def axis(self) -> tuple[int, int] | None:
        """The image axis ``(dy, dx)`` nearest the mean offset, or None while it is not significant: the larger
        component's mean must exceed ``confidence`` standard errors over the frames seen."""
        if self._frames < 2 or self._weight <= 0:
            return None
        mean = self.mean
        var = np.maximum(self._sum2 / self._weight - mean**2, 0.0)
        k = int(np.argmax(np.abs(mean)))
        if abs(mean[k]) <= self.confidence * np.sqrt(var[k] / self._frames):
            return None
        step = [0, 0]
        step[k] = 1 if mean[k] > 0 else -1
        return (step[0], step[1])

    def summary(self) -> dict:
        axis = self.axis
        return {"mean_offset_dy_dx": self.mean.round(2).tolist(), "frames": round(self._frames, 1),
                "axis": None if axis is None else _AXES[axis]}


_QUARTER_TURNS = {(1, 0): 0, (0, 1): 3, (-1, 0): 2, (0, -1): 1}  # np.rot90 turns that make an axis point down


def _to_down(mask: np.ndarray, axis: tuple[int, int]) -> np.ndarray:
    # rotate so that ``axis`` points down (+y)
    return np.rot90(mask, _QUARTER_TURNS[axis])


def _from_down(mask: np.ndarray, axis: tuple[int, int]) -> np.ndarray:
    return np.rot90(mask, -_QUARTER_TURNS[axis])


def run_lengths(stop: np.ndarray, forward: bool = True) -> np.ndarray:
    """Per pixel, the distance (px, along +y if ``forward`` else -y) to the nearest ``stop`` pixel at or beyond it
    in its column; the image border counts as a stop just outside the image."""
    stop = np.asarray(stop, bool)
    h = stop.shape[0]
    rows = np.arange(h, dtype=np.int32)[:, None]   # int32: the same distances, half the memory traffic
    if forward:
        pos = np.where(stop, rows, h)
        nxt = np.minimum.accumulate(pos[::-1], axis=0)[::-1]
        return (nxt - rows).astype(np.int32)
    pos = np.where(stop, rows, -1)
    prv = np.maximum.accumulate(pos, axis=0)
    return (rows - prv).astype(np.int32)


def shadow_side_split(candidates: np.ndarray, change: np.ndarray, axis: tuple[int, int] | None,
                      backend: str = "numpy", band: int = 0) -> np.ndarray:
    """The ``candidates`` (shadow-like pixels, e.g. inside an object's hull) that belong to a cast shadow: walking
    along the shadow ``axis`` the run of candidates ends on a pixel that is neither candidate nor ``change``
    (the background) at distance ``t``; walking back it meets ``change`` (the object's sure pixels) at distance
    ``u`` with only candidates between. The pixel is cast shadow when ``t < u``. Without an ``axis``, or where
    no change lies behind the pixel, nothing is returned for it. ``backend="numba"``: the compiled column walk
    (:func:`~.kernels.shadow_side_split`, the same mask).

    ``band`` > 0: the object's change behind a pixel is looked for in a band of ``band`` px either side across
    the axis: the candidates within the band of a ``change`` pixel (a 1 x (2 band + 1) dilation across the axis)
    count as the object's (they are not returned, and they end the walk back as change does). A dark object's
    line along the axis made of shadow-like pixels only (a dark car's face, all of it on the road's shadow
    line: CDnet highway) then borrows its neighbours' sure pixels, and the far end of its run on the scene --
    the cast shadow below the car -- is found, where without the band the walk back met no change and nothing
    was returned (``bench_cdnet.py --analysis``, round 3)."""
    if band > 0 and axis is not None:
        candidates, change = np.asarray(candidates, bool), np.asarray(change, bool)
        rows = np.flatnonzero(candidates.any(axis=1))
        if rows.size:
            # dilated on the candidates' box only (grown by the band: change beyond it reaches no candidate)
            cols = np.flatnonzero(candidates[rows[0]:rows[-1] + 1].any(axis=0))
            b = int(band)
            gy, gx = (0, b) if axis[0] != 0 else (b, 0)
            h, w = candidates.shape
            y0, y1 = max(0, rows[0] - gy), min(h, rows[-1] + 1 + gy)
            x0, x1 = max(0, cols[0] - gx), min(w, cols[-1] + 1 + gx)
            across = (1, 2 * b + 1) if axis[0] != 0 else (2 * b + 1, 1)   # (rows, cols) of the kernel
            near = np.zeros_like(candidates)
            near[y0:y1, x0:x1] = cv2.dilate(change[y0:y1, x0:x1].astype(np.uint8),
                                            np.ones(across, np.uint8)).astype(bool) & candidates[y0:y1, x0:x1]
            candidates, change = candidates & ~near, change | near
    if backend == "numba":
        from .kernels import shadow_side_split as compiled

        return compiled(candidates, change, axis)
    candidates = np.asarray(candidates, bool)
    change = np.asarray(change, bool) & ~candidates
    if axis is None or not candidates.any():
        return np.zeros(candidates.shape, bool)
    c = _to_down(candidates, axis)
    ch = _to_down(change, axis)
    background = ~c & ~ch
    t = run_lengths(background, forward=True)
    # walking back: the first non-candidate pixel must be change
    u = run_lengths(~c, forward=False)
    rows = np.arange(c.shape[0])[:, None]
    first = np.clip(rows - u, 0, c.shape[0] - 1)
    hit_change = (rows - u >= 0) & np.take_along_axis(ch, first, axis=0)
    cast = c & hit_change & (t < u)
    return _from_down(cast, axis)
