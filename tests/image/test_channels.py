"""Reductions over the channels equal numpy's own, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.image.channels import channel_max, channel_min, channel_sum


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(500, 3), (40, 60, 3), (30, 2), (25, 1)])
def test_channel_reductions_are_numpys(shape: tuple[int, ...], dtype: type) -> None:
    rng = np.random.default_rng(len(shape))
    big = (rng.normal(0.0, 100.0, (shape[0] * 2, *shape[1:])) ** 3).astype(dtype)
    a = big[::2]  # strided, as a sampled image grid
    for ours, theirs in ((channel_min, np.min), (channel_max, np.max), (channel_sum, np.sum)):
        got, want = ours(a), theirs(a, axis=-1)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want)
    got = channel_min(a)
    got[...] = 0  # a new array, never a view of the input
    assert np.array_equal(channel_max(a), np.max(a, axis=-1))


def test_no_channel_is_an_error() -> None:
    with pytest.raises(ValueError, match="at least one channel"):
        channel_sum(np.zeros((4, 0)))


def test_a_sum_numpy_would_compute_otherwise_is_refused() -> None:
    with pytest.raises(ValueError, match="at most 8 channels"):
        channel_sum(np.zeros((4, 9)))
    with pytest.raises(ValueError, match="float array"):
        channel_sum(np.zeros((4, 3), np.uint8))
