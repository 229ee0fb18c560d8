"""GMR against a plain per-point implementation of the paper's equations, and its edge cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from dresscapture.errors import LearningError
from dresscapture.learning import GMR, Mixture


def random_mixture(rng: np.random.Generator, k: int = 5, d: int = 4) -> Mixture:
    factors = rng.normal(size=(k, d, d))
    covariances = factors @ factors.transpose(0, 2, 1) + 0.2 * np.eye(d)
    weights = rng.uniform(0.2, 1.0, size=k)
    return Mixture(weights / weights.sum(), rng.normal(scale=2.0, size=(k, d)), covariances)


def reference_gmr(mixture: Mixture, inputs, outputs, x):
    """The paper's GMR equations, one query and one component at a time, with explicit inverses.

    Covariance of the conditional mixture in the textbook second-moment form
    sum_k beta_k (Sigma_k + mu_k mu_k^T) - mu mu^T.
    """
    means, covs = [], []
    for query in x:
        beta = np.array(
            [
                w * multivariate_normal(m[inputs], c[np.ix_(inputs, inputs)]).pdf(query)
                for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True)
            ]
        )
        beta /= beta.sum()
        mu_k, sigma_k = [], []
        for m, c in zip(mixture.means, mixture.covariances, strict=True):
            s_ii_inv = np.linalg.inv(c[np.ix_(inputs, inputs)])
            s_oi = c[np.ix_(outputs, inputs)]
            mu_k.append(m[outputs] + s_oi @ s_ii_inv @ (query - m[inputs]))
            sigma_k.append(c[np.ix_(outputs, outputs)] - s_oi @ s_ii_inv @ s_oi.T)
        mean = sum(b * mu for b, mu in zip(beta, mu_k, strict=True))
        second = sum(
            b * (s + np.outer(mu, mu)) for b, s, mu in zip(beta, sigma_k, mu_k, strict=True)
        )
        means.append(mean)
        covs.append(second - np.outer(mean, mean))
    return np.array(means), np.array(covs)


@pytest.mark.parametrize(("inputs", "outputs"), [([0, 1], [2, 3]), ([0, 1], [2]), ([3, 0], [1])])
def test_gmr_equals_the_per_point_equations(inputs, outputs):
    rng = np.random.default_rng(7)
    mixture = random_mixture(rng)
    x = rng.normal(scale=2.0, size=(40, len(inputs)))
    mean, cov = GMR(mixture, inputs, outputs).predict(x)
    ref_mean, ref_cov = reference_gmr(mixture, inputs, outputs, x)
    assert mean.shape == (40, len(outputs)) and cov.shape == (40, len(outputs), len(outputs))
    np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cov, ref_cov, rtol=0, atol=1e-9)
    # The total covariance is more than the mean per-component term wherever components disagree.
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_single_query_path_equals_the_batch_path():
    rng = np.random.default_rng(3)
    gmr = GMR(random_mixture(rng, k=10), [0, 1], [2, 3])
    x = rng.normal(size=(25, 2))
    batch_mean, batch_cov = gmr.predict(x)
    for i, query in enumerate(x):
        mean, cov = gmr.predict(query[None, :])
        np.testing.assert_allclose(mean[0], batch_mean[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cov[0], batch_cov[i], rtol=0, atol=1e-12)
    one_d_mean, _ = gmr.predict(x[0])  # a (I,) query is one query
    np.testing.assert_allclose(one_d_mean[0], batch_mean[0], atol=1e-12)


def test_gmr_matches_the_gmr_library_means():
    gmr_lib = pytest.importorskip("gmr")
    rng = np.random.default_rng(11)
    mixture = random_mixture(rng, k=6)
    x = rng.normal(scale=2.0, size=(30, 2))
    theirs = gmr_lib.GMM(
        n_components=6, priors=mixture.weights, means=mixture.means, covariances=mixture.covariances
    ).predict(np.array([0, 1]), x)
    mean, _ = GMR(mixture, [0, 1], [2, 3]).predict(x)
    np.testing.assert_allclose(mean, theirs, rtol=0, atol=1e-9)


@pytest.mark.parametrize("distance", [1e2, 1e4, 1e8, 1e12])
def test_far_queries_are_finite_and_follow_the_nearest_component(distance):
    rng = np.random.default_rng(5)
    mixture = random_mixture(rng, k=4)
    gmr = GMR(mixture, [0, 1], [2, 3])
    x = np.array([[distance, -distance], [distance, 0.0], [0.0, -distance]])
    mean, cov = gmr.predict(x)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    beta = gmr.responsibilities(x)
    assert np.all(np.isfinite(beta))
    np.testing.assert_allclose(beta.sum(axis=1), 1.0)
    # Underflow-free responsibilities: the winner is the component with the largest log density.
    log_dens = np.array(
        [
            np.log(w) + multivariate_normal(m[:2], c[:2, :2]).logpdf(x)
            for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True)
        ]
    ).T
    np.testing.assert_array_equal(beta.argmax(axis=1), log_dens.argmax(axis=1))


def test_responsibilities_sum_to_one_and_match_bayes_rule():
    rng = np.random.default_rng(2)
    mixture = random_mixture(rng, k=3)
    x = rng.normal(size=(10, 2))
    beta = GMR(mixture, [0, 1], [2, 3]).responsibilities(x)
    dens = np.array(
        [
            w * multivariate_normal(m[:2], c[:2, :2]).pdf(x)
            for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True)
        ]
    ).T
    np.testing.assert_allclose(beta, dens / dens.sum(axis=1, keepdims=True), rtol=1e-10)


def test_gmr_rejects_bad_dims_and_queries():
    mixture = random_mixture(np.random.default_rng(0))
    with pytest.raises(LearningError, match="overlap"):
        GMR(mixture, [0, 1], [1, 2])
    with pytest.raises(LearningError, match="out of range"):
        GMR(mixture, [0, 4], [2])
    gmr = GMR(mixture, [0, 1], [2, 3])
    with pytest.raises(LearningError, match=r"shape \(N, 2\)"):
        gmr.predict(np.zeros((3, 3)))
    with pytest.raises(LearningError, match="finite"):
        gmr.predict(np.array([[0.0, np.nan]]))
