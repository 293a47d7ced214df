"""The robust scale's median: numpy's value, bit for bit."""

from __future__ import annotations

import math

import numpy as np

from gaitfit.estimation.robust import median


def test_the_median_is_numpys_bit_for_bit():
    rng = np.random.default_rng(7)
    for trial in range(3000):
        n = int(rng.integers(1, 80)) if trial % 10 else int(rng.integers(500, 1500))
        scale = float(rng.choice([1.0, 1e-3, 7.3e5]))
        # ties (small integers), negatives, zeros and values that round when two are averaged
        a = rng.integers(-4, 5, size=n) * scale if trial % 2 else rng.normal(size=n) * scale + 0.1
        a = a.astype(float)
        assert median(a) == float(np.median(a)), (n, a)
    assert median(np.array([1.0, 2.0])) == 1.5 and median(np.array([3.0])) == 3.0


def test_the_median_of_nothing_or_with_a_nan_is_nan():
    assert math.isnan(median(np.array([])))
    assert math.isnan(median(np.array([1.0, np.nan, 3.0])))


def test_the_median_leaves_its_argument_as_it_was():
    a = np.array([5.0, 1.0, 4.0, 2.0])
    median(a)
    assert a.tolist() == [5.0, 1.0, 4.0, 2.0]
