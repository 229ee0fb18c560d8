"""fit_gmm: scikit-learn EM with BIC selection, returned in the data's units, reproducibly."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from sklearn.mixture import GaussianMixture

from dresscapture.errors import LearningError
from dresscapture.learning import TrainingCancelled, fit_gmm
from dresscapture.learning.fitting import stop_index
from dresscapture.learning.sweep import sweep_gmms


def blobs(seed: int = 0, n: int = 300) -> np.ndarray:
    """Three well separated clusters in units as different as the policy's (rad, m)."""
    rng = np.random.default_rng(seed)
    centres = np.array([[2.1, 0.05], [2.4, 0.15], [2.6, 0.10]])
    spread = np.array([0.02, 0.004])
    return np.vstack([c + spread * rng.normal(size=(n, 2)) for c in centres])


def sklearn_bic(mixture, data) -> float:
    """BIC of the given parameters on ``data`` as scikit-learn computes it."""
    model = GaussianMixture(mixture.n_components, covariance_type="full")
    model.weights_ = mixture.weights
    model.means_ = mixture.means
    model.covariances_ = mixture.covariances
    model.precisions_cholesky_ = np.linalg.cholesky(np.linalg.inv(mixture.covariances))
    return float(model.bic(data))


def test_bic_picks_the_true_number_of_clusters_in_data_units():
    data = blobs()
    mixture, bic = fit_gmm(data, k_range=range(1, 7), seed=0)
    assert mixture.n_components == 3
    assert min(bic, key=bic.get) == 3
    # Means and BIC are in the data's own units, not the standardised ones used for EM.
    order = np.argsort(mixture.means[:, 0])
    np.testing.assert_allclose(
        mixture.means[order], [[2.1, 0.05], [2.4, 0.15], [2.6, 0.10]], atol=0.01
    )
    assert bic[3] == pytest.approx(sklearn_bic(mixture, data), rel=1e-9)


def test_one_component_is_the_sample_mean_and_covariance():
    data = blobs(n=100)
    mixture, _ = fit_gmm(data, k_range=[1])
    np.testing.assert_allclose(mixture.means[0], data.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(
        mixture.covariances[0],
        np.cov(data.T, bias=True),
        rtol=2e-3,  # plus reg_covar
    )


def test_same_seed_same_model_and_parallel_equals_serial():
    data = blobs(seed=4)
    a, bic_a = fit_gmm(data, k_range=range(1, 6), seed=3, patience=None)
    b, bic_b = fit_gmm(data, k_range=range(1, 6), seed=3, patience=None)
    np.testing.assert_array_equal(a.means, b.means)
    assert bic_a == bic_b
    parallel = sweep_gmms({"x": data}, range(1, 6), 3, patience=None, workers=2)["x"]
    assert parallel.bic == bic_a
    np.testing.assert_array_equal(parallel.mixture.means, a.means)


def test_early_stop_rule_waits_for_a_clear_turn():
    assert stop_index([10, 8, 6, 7, 5, 4], patience=2) is None  # one bump does not stop
    assert stop_index([10, 8, 6, 7, 8, 9], patience=2) == 4
    assert stop_index([10, 8, 6, 7, 8, 9], patience=3) == 5
    assert stop_index([10, 8, 6, 7, 8, 9], patience=None) is None
    data = blobs()
    _, bic = fit_gmm(data, k_range=range(1, 13), patience=2)
    assert list(bic) == [1, 2, 3, 4, 5]  # stopped two K after the minimum at 3


def test_min_std_floors_component_spread():
    data = blobs()
    mixture, _ = fit_gmm(data, k_range=range(1, 7), min_std=[0.05, None])
    assert np.sqrt(mixture.covariances[:, 0, 0]).min() >= 0.05 * (1 - 1e-9)


def test_progress_and_cancel():
    data = blobs(n=50)
    seen = []
    fit_gmm(data, k_range=range(1, 4), patience=None, progress=lambda m, f: seen.append(f))
    assert seen == sorted(seen) and seen[-1] == 1.0
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(TrainingCancelled, match="cancelled"):
        fit_gmm(data, k_range=range(1, 4), cancel=cancel)


@pytest.mark.parametrize(
    ("data", "k_range", "message"),
    [
        (np.array([[0.0, 1.0], [np.nan, 2.0], [1.0, 3.0]]), [1], "row 1 is not finite"),
        (np.column_stack([np.ones(20), np.arange(20.0)]), [1], "column 0 is constant"),
        (np.zeros(5), [1], "shape"),
        (np.random.default_rng(0).normal(size=(5, 2)), [8], "at least 8 samples"),
        (np.random.default_rng(0).normal(size=(5, 2)), [0, 1], "positive integers"),
    ],
)
def test_bad_input_gives_a_learning_error(data, k_range, message):
    with pytest.raises(LearningError, match=message):
        fit_gmm(data, k_range=k_range)
