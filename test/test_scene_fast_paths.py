"""The scene pipeline's fast paths compute exactly what the plain numpy they replaced computes (to the bit)."""
import numpy as np
import pytest

from noise_shadow_ros.core.scene.background import median_rows
from noise_shadow_ros.core.scene.scene_noise import _binned_median


@pytest.mark.parametrize("n", [1, 2, 3, 600, 7777, 7778])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_median_rows_is_np_median_to_the_bit(n, dtype):
    rng = np.random.default_rng(n)
    a = rng.uniform(0.5, 1.5, (3, n)).astype(dtype)
    a[:, : n // 3] = a[:, n // 3 : 2 * (n // 3)]          # ties
    got = median_rows(a)
    want = np.median(a, axis=1)
    assert got.dtype == want.dtype
    assert np.array_equal(got, want)


def test_median_rows_with_nan_follows_np_median():
    a = np.array([[1.0, np.nan, 3.0, 2.0], [4.0, 1.0, 2.0, 3.0]], np.float32)
    assert np.array_equal(median_rows(a), np.median(a, axis=1), equal_nan=True)
    assert np.isnan(median_rows(a)[0]) and median_rows(a)[1] == np.float32(2.5)


def test_binned_median_matches_a_lexsort_reference():
    rng = np.random.default_rng(3)
    bins = 64
    index = rng.integers(0, bins - 5, 20000).astype(np.int64)   # some bins empty
    values = rng.gamma(2.0, 3.0, 20000).astype(np.float32)
    values[:3000] = values[3000:6000]
    order = np.lexsort((values, index))
    i, v = index[order], values[order]
    counts = np.bincount(i, minlength=bins)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    want = np.full(bins, np.nan)
    ok = counts > 0
    want[ok] = 0.5 * (v[starts[ok] + (counts[ok] - 1) // 2] + v[starts[ok] + counts[ok] // 2])
    assert np.array_equal(_binned_median(index, values, bins), want, equal_nan=True)
    assert np.isnan(_binned_median(index, values, bins)[-1])
