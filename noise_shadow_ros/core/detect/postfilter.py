"""Post-filters on the scene-change mask: the thesis's size filter (5.7) and the fixed-threshold
method's filters (4.3.1.4). All vectorised through ``cv2.connectedComponentsWithStats``."""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["remove_small_blobs", "remove_small_blobs_indices", "fill_small_holes", "size_filter",
           "fixed_threshold_filter"]


def _component_sizes(mask: np.ndarray, connectivity: int) -> tuple[np.ndarray, np.ndarray]:
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=connectivity, ltype=cv2.CV_32S
    )
    return labels, stats[:, cv2.CC_STAT_AREA]


def remove_small_blobs(mask: np.ndarray, max_area: int, connectivity: int = 8) -> np.ndarray:
    """``mask`` without its connected components of at most ``max_area`` pixels (8-connected)."""
    mask = np.asarray(mask, dtype=bool)
    if max_area < 1 or not mask.any():
        return mask.copy()
    labels, areas = _component_sizes(mask, connectivity)
    small = areas <= max_area
    small[0] = False  # component 0 is the background
    return mask & ~small[labels]


_DENSE = 0.2  # above this share of the frame the full-frame labelling is faster than union-find (measured)


def remove_small_blobs_indices(index: np.ndarray, shape: tuple[int, int], max_area: int,
                               connectivity: int = 8, *, backend: str = "numpy") -> np.ndarray:
    """:func:`remove_small_blobs` for a mask given by its sorted flat ``index`` (what survives, as indices):
    the component labels are read at the mask's own pixels only, which is cheap for a sparse mask.
    ``backend="numba"``: the same components by union-find over the indices alone
    (:func:`.kernels.small_blob_keep`), no frame-size label image, for masks of up to 20 % of the frame
    (denser ones: OpenCV, faster there); ``"numpy"`` (OpenCV) is the reference."""
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity!r}")
    if max_area < 1 or index.size == 0:
        return index
    if backend == "numba" and index.size <= _DENSE * shape[0] * shape[1]:
        from .kernels import small_blob_keep

        return index[small_blob_keep(np.ascontiguousarray(index, dtype=np.int64), int(shape[1]), int(max_area),
                                     int(connectivity))]
    if backend not in ("numba", "numpy"):
        raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
    mask = np.zeros(shape[0] * shape[1], dtype=np.uint8)
    mask[index] = 1
    # labels only (the statistics pass costs 3-4x more); sizes by counting the mask's own pixels
    _, labels = cv2.connectedComponentsWithAlgorithm(mask.reshape(shape), connectivity, cv2.CV_32S, cv2.CCL_DEFAULT)
    component = np.take(labels.reshape(-1), index)
    return index[np.take(np.bincount(component), component) > max_area]


def fill_small_holes(mask: np.ndarray, max_area: int, connectivity: int = 4) -> np.ndarray:
    """``mask`` with its holes (connected components of ``~mask``, 4-connected) of fewer than
    ``max_area`` pixels filled."""
    mask = np.asarray(mask, dtype=bool)
    if max_area < 2 or mask.all():
        return mask.copy()
    labels, areas = _component_sizes(~mask, connectivity)
    small = areas < max_area
    small[0] = False
    return mask | small[labels]


def size_filter(change_mask: np.ndarray, blob_area: int = 9, hole_area: int = 9) -> np.ndarray:
    """The thesis's optional post-filter (5.7, tables 5.2-5.3 footnote): detected scene-change areas of at
    most ``blob_area`` pixels removed, holes of fewer than ``hole_area`` pixels in them filled."""
    return fill_small_holes(remove_small_blobs(change_mask, blob_area), hole_area)


def fixed_threshold_filter(change_mask: np.ndarray, min_area_fraction: float = 0.0025) -> np.ndarray:
    """The fixed-threshold method's filters (4.3.1.4): isolated change areas under ``min_area_fraction``
    of the image (0.25 %) removed, then a 3x3 morphological opening of what remains."""
    mask = np.asarray(change_mask, dtype=bool)
    min_area = int(np.ceil(min_area_fraction * mask.size))
    mask = remove_small_blobs(mask, min_area - 1)
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return opened.astype(bool)
