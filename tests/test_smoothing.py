"""LOWESS of recorded series, including the descending-x trap of statsmodels."""

from __future__ import annotations

import numpy as np
import pytest
from statsmodels.nonparametric.smoothers_lowess import lowess

from dresscapture.errors import LearningError
from dresscapture.smoothing import bin_means, lowess_on_grid, lowess_smooth


def falling_series(n: int = 600, seed: int = 0):
    """phi falling from +pi/2 to -pi/2 as along a demonstration, r(phi) with sensor noise."""
    rng = np.random.default_rng(seed)
    phi = np.linspace(np.pi / 2, -np.pi / 2, n)
    truth = 0.12 + 0.1 * phi**2
    return phi, truth, truth + rng.normal(0.0, 0.002, n)


def test_descending_input_gives_the_same_fit_as_ascending():
    phi, _, r = falling_series()
    down = lowess_smooth(phi, r)
    up = lowess_smooth(phi[::-1], r[::-1])[::-1]
    np.testing.assert_allclose(down, up, rtol=0, atol=1e-12)
    shuffled = np.random.default_rng(1).permutation(phi.size)
    np.testing.assert_allclose(
        lowess_smooth(phi[shuffled], r[shuffled]), down[shuffled], atol=1e-12
    )


def test_the_statsmodels_trap_is_real_and_avoided():
    phi, truth, r = falling_series()
    with np.errstate(divide="ignore", invalid="ignore"):
        trap = lowess(r, phi, frac=0.05, is_sorted=True, return_sorted=False)
    ours = lowess_smooth(phi, r)
    trap_error = np.sqrt(np.mean((trap - truth) ** 2))
    our_error = np.sqrt(np.mean((ours - truth) ** 2))
    assert our_error < 0.001  # well below the 2 mm noise
    assert trap_error > 20 * our_error  # statsmodels trusted is_sorted and returned garbage


def test_lowess_reduces_noise_and_delta_barely_changes_it():
    phi, truth, r = falling_series(n=2000)
    exact = lowess_smooth(phi, r, delta_fraction=0.0)
    fast = lowess_smooth(phi, r, delta_fraction=0.01)
    assert np.sqrt(np.mean((fast - truth) ** 2)) < 0.3 * 0.002
    assert np.abs(fast - exact).max() < 2e-4


def test_lowess_on_grid_resamples_inside_the_range():
    phi, _, r = falling_series()
    # A hold: many samples at the very same phi at the start of the series.
    phi = np.concatenate([np.full(50, phi[0]), phi])
    r = np.concatenate([np.full(50, r[0]), r])
    grid = np.linspace(phi.max(), phi.min(), 100)
    values = lowess_on_grid(phi, r, grid)
    assert values.shape == (100,)
    error = values - (0.12 + 0.1 * grid**2)
    # The fit of each point averages ~30 samples of 2 mm noise: about 0.4 mm of error.
    assert np.sqrt(np.mean(error**2)) < 0.6e-3
    assert np.abs(error).max() < 2e-3
    with pytest.raises(LearningError, match="does not extrapolate"):
        lowess_on_grid(phi, r, [2.0])


def test_lowess_rejects_bad_series():
    with pytest.raises(LearningError, match="NaN"):
        lowess_smooth([0.0, 1.0, np.nan, 3.0], [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(LearningError, match="same length"):
        lowess_smooth([0.0, 1.0, 2.0], [1.0, 2.0])


def test_bin_means_average_each_bin_and_make_density_irrelevant():
    rng = np.random.default_rng(3)
    x = np.concatenate([np.full(500, 1.5), rng.uniform(-1.5, 1.5, 3000)])  # a long pause
    y = np.column_stack([x**2, np.sin(x)]) + rng.normal(0.0, 0.01, (x.size, 2))
    xb, yb = bin_means(x, y, 60)
    assert xb.shape == (60,) and yb.shape == (60, 2)
    assert np.all(np.diff(xb) > 0)
    # The 500 paused samples land in one bin and weigh like any other bin.
    assert 1.49 < xb[-1] <= 1.5
    np.testing.assert_allclose(yb[:, 1], np.sin(xb), atol=0.01)
    one_d_x, one_d_y = bin_means(x, y[:, 0], 60)
    np.testing.assert_array_equal(one_d_y, yb[:, 0])
    np.testing.assert_array_equal(one_d_x, xb)
