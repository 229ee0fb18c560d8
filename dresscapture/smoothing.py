"""LOWESS smoothing of recorded series (statsmodels).

The paper smooths the raw demonstrations with LOWESS before training. Here a series ``y`` is
smoothed as a function of ``x`` — in the policy, each GMM's outputs as a function of its input
azimuth (``r1, theta1`` over ``phi1``, ``phi2`` over ``phi1``, ``r2, theta2`` over ``phi2``).

Two things matter in practice:

* **Order.** ``statsmodels``' ``lowess(..., is_sorted=True)`` trusts the caller; given an ``x``
  that *falls* — as ``phi`` does along every dressing demonstration — it silently returns
  garbage. :func:`lowess_smooth` always sorts ``x`` itself (stable) and returns the fit in the
  input's order, so ascending, descending and unordered input give the same answer.
* **Cost.** A recording at 1 kHz gives ten thousand samples per trial, far more than the model
  needs, and LOWESS time grows with the sample count. :func:`bin_means` first averages the
  samples in a few hundred equal bins of ``x`` (which also stops a pause, many samples at one
  ``x``, from outweighing the motion); ``delta`` (default 1 % of the ``x`` range) then makes
  LOWESS fit locally only every ``delta`` and interpolate between — both change the result far
  below the sensor noise and cut the time by an order of magnitude.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import LearningError

FloatArray = NDArray[np.float64]

#: Default fraction of the samples used for each local regression.
DEFAULT_FRAC = 0.05

#: Default ``delta`` as a fraction of the ``x`` range.
DEFAULT_DELTA_FRACTION = 0.01

#: Default number of robustifying iterations. None: the policy smooths bin means of positions
#: computed from joint encoders, which have no outliers to down-weight, and each iteration
#: costs as much as the fit itself. Raise it for data with glitches.
DEFAULT_ITERATIONS = 0


def bin_means(x: ArrayLike, y: ArrayLike, n_bins: int) -> tuple[FloatArray, FloatArray]:
    """Average samples in ``n_bins`` equal-width bins of ``x``.

    Parameters
    ----------
    x : array-like, shape (N,)
    y : array-like, shape (N,) or (N, M)
        Finite samples.
    n_bins : int
        Bins over ``[min(x), max(x)]``; empty bins are dropped.

    Returns
    -------
    x_mean : ndarray, shape (B,)
        Mean ``x`` of each non-empty bin, increasing.
    y_mean : ndarray, shape (B,) or (B, M)
        Mean ``y`` of the same samples.
    """
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    columns = ys.reshape(xs.shape[0], -1) if ys.ndim > 1 else ys[:, None]
    if xs.ndim != 1 or columns.shape[0] != xs.shape[0] or n_bins < 1:
        raise LearningError(
            f"bin_means needs x (N,) and y (N,) or (N, M), got {xs.shape}, {ys.shape}"
        )
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(columns))):
        raise LearningError("bin_means input contains NaN or inf")
    lo, hi = float(xs.min()), float(xs.max())
    width = (hi - lo) / n_bins if hi > lo else 1.0
    index = np.minimum(((xs - lo) / width).astype(np.int64), n_bins - 1)
    counts = np.bincount(index, minlength=n_bins)
    keep = counts > 0
    x_mean = np.bincount(index, weights=xs, minlength=n_bins)[keep] / counts[keep]
    y_mean = (
        np.column_stack(
            [np.bincount(index, weights=col, minlength=n_bins)[keep] for col in columns.T]
        )
        / counts[keep, None]
    )
    return x_mean, (y_mean if ys.ndim > 1 else y_mean[:, 0])


def lowess_smooth(
    x: ArrayLike,
    y: ArrayLike,
    *,
    frac: float = DEFAULT_FRAC,
    delta_fraction: float = DEFAULT_DELTA_FRACTION,
    iterations: int = DEFAULT_ITERATIONS,
) -> FloatArray:
    """LOWESS fit of ``y`` against ``x``, returned in the order of the input.

    Parameters
    ----------
    x, y : array-like, shape (N,)
        Finite samples, ``x`` in any order (it is sorted internally).
    frac : float
        Fraction of the samples in each local regression, in (0, 1].
    delta_fraction : float
        ``delta`` of statsmodels as a fraction of ``max(x) - min(x)``; 0 fits at every sample.
    iterations : int
        Robustifying iterations (statsmodels' ``it``).

    Returns
    -------
    ndarray, shape (N,)
        Smoothed ``y`` at each input ``x``.
    """
    from statsmodels.nonparametric.smoothers_lowess import lowess

    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    if xs.ndim != 1 or xs.shape != ys.shape or xs.size < 3:
        raise LearningError(
            f"LOWESS needs two 1-D series of the same length >= 3, got {xs.shape} and {ys.shape}"
        )
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
        raise LearningError("LOWESS input contains NaN or inf")
    if not 0.0 < frac <= 1.0:
        raise LearningError(f"LOWESS frac must be in (0, 1], got {frac}")
    order = np.argsort(xs, kind="stable")
    delta = delta_fraction * float(xs[order[-1]] - xs[order[0]])
    # Samples at one x (a pause) make statsmodels divide 0 by 0 internally on its way to a valid
    # fit; silence that, and check the result instead.
    with np.errstate(divide="ignore", invalid="ignore"):
        fitted_sorted = lowess(
            ys[order],
            xs[order],
            frac=frac,
            it=iterations,
            delta=delta,
            is_sorted=True,
            missing="none",
            return_sorted=False,
        )
    if not np.all(np.isfinite(fitted_sorted)):
        raise LearningError(
            f"LOWESS gave non-finite values on {xs.size} samples; is frac={frac} too small "
            "for this series?"
        )
    fitted = np.empty_like(ys)
    fitted[order] = fitted_sorted
    return fitted


def lowess_on_grid(
    x: ArrayLike,
    y: ArrayLike,
    grid: ArrayLike,
    *,
    frac: float = DEFAULT_FRAC,
    delta_fraction: float = DEFAULT_DELTA_FRACTION,
    iterations: int = DEFAULT_ITERATIONS,
) -> FloatArray:
    """LOWESS fit of ``y`` against ``x`` evaluated at ``grid`` (any order, inside ``x``'s range).

    The fit at the samples (:func:`lowess_smooth`) is interpolated linearly onto the grid; with
    a grid much coarser than the samples this is the resampling step before GMM fitting.
    Returns shape ``grid.shape``.
    """
    xs = np.asarray(x, dtype=np.float64)
    fitted = lowess_smooth(xs, y, frac=frac, delta_fraction=delta_fraction, iterations=iterations)
    g = np.asarray(grid, dtype=np.float64)
    order = np.argsort(xs, kind="stable")
    sorted_x, sorted_fit = xs[order], fitted[order]
    # Repeated x (a hold at the start of a demonstration) gives repeated fits; np.interp needs
    # increasing abscissae, so average the duplicates.
    unique_x, first = np.unique(sorted_x, return_index=True)
    if unique_x.size != sorted_x.size:
        sums = np.add.reduceat(sorted_fit, first)
        counts = np.diff(np.append(first, sorted_x.size))
        sorted_fit = sums / counts
    else:
        sorted_fit = sorted_fit[first]
    if g.size and (g.min() < unique_x[0] - 1e-12 or g.max() > unique_x[-1] + 1e-12):
        raise LearningError(
            f"grid [{g.min():.4g}, {g.max():.4g}] leaves the data range "
            f"[{unique_x[0]:.4g}, {unique_x[-1]:.4g}]; LOWESS does not extrapolate"
        )
    return np.interp(g, unique_x, sorted_fit)
