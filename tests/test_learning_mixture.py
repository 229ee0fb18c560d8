"""The Mixture value type: validation, immutability, change of units."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from dresscapture.errors import LearningError
from dresscapture.learning import Mixture


def two_component() -> Mixture:
    return Mixture(
        [0.3, 0.7],
        [[0.0, 0.0], [1.0, 2.0]],
        [[[1.0, 0.2], [0.2, 0.5]], [[0.3, 0.0], [0.0, 0.4]]],
    )


def test_mixture_is_frozen_and_read_only():
    mixture = two_component()
    assert mixture.n_components == 2 and mixture.n_dims == 2
    with pytest.raises(ValueError, match="read-only"):
        mixture.means[0, 0] = 5.0
    with pytest.raises(AttributeError):
        mixture.weights = np.array([0.5, 0.5])  # type: ignore[misc]


@pytest.mark.parametrize(
    ("weights", "means", "covariances", "message"),
    [
        ([0.5, 0.6], [[0.0], [1.0]], [[[1.0]], [[1.0]]], "sum to 1"),
        ([1.5, -0.5], [[0.0], [1.0]], [[[1.0]], [[1.0]]], "positive"),
        ([1.0], [[0.0, 0.0]], [[[1.0, 0.5], [0.0, 1.0]]], "not symmetric"),
        ([1.0], [[0.0, 0.0]], [[[1.0, 2.0], [2.0, 1.0]]], "not positive definite"),
        ([1.0], [[0.0, np.nan]], [np.eye(2)], "NaN"),
        ([1.0], [[0.0, 0.0]], [np.eye(3)], "shape"),
        ([], np.zeros((0, 2)), np.zeros((0, 2, 2)), "K >= 1"),
    ],
)
def test_mixture_rejects_invalid_parameters(weights, means, covariances, message):
    with pytest.raises(LearningError, match=message):
        Mixture(weights, means, covariances)


def test_affine_change_of_units_transforms_the_density():
    mixture = two_component()
    scale, offset = np.array([2.0, 0.1]), np.array([-1.0, 3.0])
    moved = mixture.affine(scale, offset)
    x = np.random.default_rng(0).normal(size=(20, 2))
    y = x * scale + offset
    # p_y(y) = p_x(x) / |det(diag(scale))|
    np.testing.assert_allclose(
        moved.log_pdf(y), mixture.log_pdf(x) - np.log(np.prod(scale)), rtol=1e-12
    )


def test_log_pdf_matches_scipy():
    mixture = two_component()
    x = np.random.default_rng(1).normal(size=(15, 2))
    expected = np.log(
        sum(
            w * multivariate_normal(m, c).pdf(x)
            for w, m, c in zip(mixture.weights, mixture.means, mixture.covariances, strict=True)
        )
    )
    np.testing.assert_allclose(mixture.log_pdf(x), expected, rtol=1e-12)
