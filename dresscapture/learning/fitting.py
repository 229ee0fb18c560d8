"""Fitting Gaussian mixtures with scikit-learn and choosing K by BIC.

One fit of scikit-learn's ``GaussianMixture`` (full covariances, k-means initialisation, EM)
per K, and the rule for stopping a sweep over K; :func:`dresscapture.learning.sweep.fit_gmm`
runs it for each K of a range and keeps the model with the lowest Bayesian
information criterion, as the paper does. Three choices are made for the data's sake:

* **Standardisation.** The columns live on very different scales (the elbow angle spans half a
  radian over all demonstrations, an azimuth three radians, a radius a few centimetres), and both
  the k-means initialisation (Euclidean distances) and scikit-learn's ``reg_covar`` (added to
  every variance) depend on units. Fitting on scaled columns makes both scale-free; the fitted
  mixture is mapped back, so the returned :class:`Mixture` and the BIC values are in the data's
  own units (``BIC_x = BIC_z + 2 N sum(log scale_j)``).
* **A floor on component spread** (``min_std``). ``reg_covar`` is a variance floor in the scaled
  space, so scaling column ``j`` by ``min_std_j / sqrt(reg_covar)`` instead of by its standard
  deviation floors every component's standard deviation in that column at ``min_std_j``. The
  policy uses it for the elbow angle: the demonstrations sit at a handful of discrete angles, and
  without a floor BIC rewards giving one demonstration a component of its own with a vanishing
  spread in psi — a near-singular density that regresses that posture with one straight line.
* **Early stop.** K is tried in increasing order and the sweep stops once BIC has *clearly
  turned*: ``patience`` consecutive values of K (default 3) all failed to improve on the best
  BIC so far. One bump from a poor local optimum does not end the sweep, a real minimum does.
  Every fit uses ``random_state=seed`` and the rule only looks at BIC in K order, so the sweep,
  its stopping point and the chosen K are identical for identical data and seed — also when the
  fits run in parallel (:mod:`dresscapture.learning.sweep`).
"""

from __future__ import annotations

import logging
import threading
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import DresscaptureError, LearningError
from dresscapture.learning.mixture import Mixture

FloatArray = NDArray[np.float64]
ProgressCallback = Callable[[str, float], None]

log = logging.getLogger(__name__)

#: Default number of consecutive non-improving K after which a BIC sweep stops.
DEFAULT_PATIENCE = 3

#: EM settings passed to scikit-learn. ``reg_covar`` is in the scaled space: a standard deviation
#: floor of 3 % of each column's spread unless ``min_std`` asks for more. ``tol`` (change of the
#: mean log-likelihood per sample at which EM stops) is 3e-3 rather than scikit-learn's 1e-3: on
#: the policy's data that changed neither the chosen K nor the held-out error, at 0.6x the time.
EM_SETTINGS: dict[str, float | int] = {"max_iter": 100, "tol": 3e-3, "reg_covar": 1e-3}


class TrainingCancelled(DresscaptureError):
    """Training was cancelled by the caller (its cancel event was set); nothing was changed."""


def check_cancel(cancel: threading.Event | None) -> None:
    """Raise :class:`TrainingCancelled` if ``cancel`` is set."""
    if cancel is not None and cancel.is_set():
        raise TrainingCancelled("training cancelled; the previous policy is unchanged")


def as_data(data: ArrayLike) -> FloatArray:
    """``data`` as a finite float (N, D) array, N >= 2; :class:`LearningError` otherwise."""
    x = np.ascontiguousarray(data, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 1:
        raise LearningError(f"GMM data must have shape (N, D) with N >= 2, got {x.shape}")
    if not np.all(np.isfinite(x)):
        row = int(np.flatnonzero(~np.all(np.isfinite(x), axis=1))[0])
        raise LearningError(f"GMM data row {row} is not finite: {x[row].tolist()}")
    return x


@dataclass(frozen=True, eq=False)
class Scaled:
    """Data mapped to the space the EM runs in: ``z = (x - offset) / scale``.

    ``log_jacobian = 2 N sum(log scale)`` converts a BIC computed on ``z`` to ``x``'s units.
    """

    z: FloatArray
    offset: FloatArray
    scale: FloatArray
    log_jacobian: float

    def to_data_units(self, mixture: Mixture) -> Mixture:
        """A mixture fitted on ``z`` expressed in the units of the original data."""
        return mixture.affine(self.scale, self.offset)


def scale_data(data: ArrayLike, min_std: Sequence[float | None] | None = None) -> Scaled:
    """Centre and scale ``data`` (N, D) for fitting (see the module docstring).

    Parameters
    ----------
    min_std : sequence of float or None, length D, optional
        Floor on every component's standard deviation per column, in data units; ``None``
        entries keep the default floor ``sqrt(reg_covar) * std``.

    Raises
    ------
    LearningError
        If a column is constant: a mixture cannot model a dimension without spread.
    """
    x = as_data(data)
    offset = x.mean(axis=0)
    std = x.std(axis=0)
    flat = np.flatnonzero(std <= 1e-12 * np.maximum(1.0, np.abs(offset)))
    if flat.size:
        raise LearningError(
            f"GMM data column {int(flat[0])} is constant ({offset[flat[0]]:.6g}); a mixture over "
            "it is degenerate — vary that quantity across the demonstrations"
        )
    scale = std.copy()
    if min_std is not None:
        if len(min_std) != x.shape[1]:
            raise LearningError(f"min_std needs {x.shape[1]} entries, got {len(min_std)}")
        root_reg = float(np.sqrt(EM_SETTINGS["reg_covar"]))
        for j, floor in enumerate(min_std):
            if floor is not None:
                if not (np.isfinite(floor) and floor > 0):
                    raise LearningError(f"min_std[{j}] must be positive, got {floor}")
                scale[j] = max(scale[j], float(floor) / root_reg)
    z = np.ascontiguousarray((x - offset) / scale)
    return Scaled(z, offset, scale, 2.0 * x.shape[0] * float(np.log(scale).sum()))


def fit_one(z: FloatArray, k: int, seed: int) -> tuple[Mixture, float]:
    """Fit K components to scaled data ``z`` (N, D); returns the mixture (scaled units) and BIC.

    Uses ``sklearn.mixture.GaussianMixture`` with full covariances, k-means initialisation and
    :data:`EM_SETTINGS`; ``random_state=seed``. Run it inside :func:`single_threaded`.
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    if z.shape[0] < k:
        raise LearningError(f"a {k}-component GMM needs at least {k} samples, got {z.shape[0]}")
    model = GaussianMixture(
        n_components=k,
        covariance_type="full",
        init_params="kmeans",
        random_state=seed,
        max_iter=int(EM_SETTINGS["max_iter"]),
        tol=float(EM_SETTINGS["tol"]),
        reg_covar=float(EM_SETTINGS["reg_covar"]),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        try:
            model.fit(z)
        except ValueError as error:  # scikit-learn's own complaint, e.g. a degenerate fit
            raise LearningError(
                f"scikit-learn could not fit a {k}-component GMM: {error}"
            ) from None
        bic = float(model.bic(z))
    if not model.converged_:
        log.info("EM for K=%d did not converge in %d iterations", k, model.max_iter)
    return Mixture(model.weights_, model.means_, model.covariances_), bic


def single_threaded() -> Any:
    """Context limiting BLAS/OpenMP to one thread: on a few thousand rows they only add overhead
    (measured: EM twice as fast). Enter it once around a batch of fits, not per fit."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1)


def stop_index(bics: Sequence[float], patience: int | None) -> int | None:
    """Index in ``bics`` (BIC for increasing K) at which the sweep stops, or None to go on.

    The sweep stops at the ``patience``-th consecutive value that does not improve on the best.
    """
    if patience is None:
        return None
    best, since = np.inf, 0
    for index, value in enumerate(bics):
        if value < best:
            best, since = value, 0
        else:
            since += 1
            if since >= patience:
                return index
    return None


def candidate_ks(k_range: Iterable[int]) -> list[int]:
    """Sorted distinct K of ``k_range``; :class:`LearningError` unless all are positive."""
    ks = sorted({int(k) for k in k_range})
    if not ks or ks[0] < 1:
        raise LearningError(f"k_range must contain positive integers, got {ks}")
    return ks
