"""Gaussian mixture regression (GMR), vectorised over queries and components.

For a mixture over ``xi = [xi_I, xi_O]`` and a query ``x`` of the input dimensions:

* per component ``k``: ``mu_k(x) = mu_k^O + S_k^OI (S_k^I)^-1 (x - mu_k^I)`` and
  ``Sigma_k = S_k^O - S_k^OI (S_k^I)^-1 S_k^IO``;
* responsibilities ``beta_k(x) = pi_k N(x | mu_k^I, S_k^I) / sum_j pi_j N(x | mu_j^I, S_j^I)``,
  computed in log space, so a query far from every component still gets finite weights;
* output mean ``mu(x) = sum_k beta_k mu_k(x)`` and the covariance of the whole conditional
  mixture by the law of total variance
  ``Sigma(x) = sum_k beta_k (Sigma_k + (mu_k(x) - mu(x)) (mu_k(x) - mu(x))^T)``.

Everything that does not depend on the query — the regression matrices, the conditional
covariances, the inverse Cholesky factors of ``S_k^I`` and the log normalisers — is computed once
in the constructor and stacked, so a batch of queries costs one matrix product for all
components' Mahalanobis terms and conditional means together, plus a few reductions. A single
query (the re-planning case) takes a lean 1-D path with the same precomputed arrays.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_triangular

from dresscapture.errors import LearningError
from dresscapture.learning.mixture import Mixture

FloatArray = NDArray[np.float64]


class GMR:
    """Conditional distribution of ``output_dims`` given ``input_dims`` of a :class:`Mixture`.

    Parameters
    ----------
    mixture : Mixture
        Joint model over ``D`` dimensions.
    input_dims, output_dims : sequence of int
        Disjoint dimension indices, ``I`` and ``O`` of them. Outputs are returned in the order
        given.
    """

    def __init__(
        self, mixture: Mixture, input_dims: Sequence[int], output_dims: Sequence[int]
    ) -> None:
        inputs = [int(i) for i in input_dims]
        outputs = [int(o) for o in output_dims]
        d = mixture.n_dims
        if not inputs or not outputs:
            raise LearningError("GMR needs at least one input and one output dimension")
        if len(set(inputs + outputs)) != len(inputs) + len(outputs):
            raise LearningError(f"input dims {inputs} and output dims {outputs} overlap or repeat")
        if min(inputs + outputs) < 0 or max(inputs + outputs) >= d:
            raise LearningError(f"dims {inputs + outputs} out of range for a {d}-D mixture")
        self.mixture = mixture
        self.input_dims = tuple(inputs)
        self.output_dims = tuple(outputs)
        k, n_in, n_out = mixture.n_components, len(inputs), len(outputs)
        mu_i = mixture.means[:, inputs]  # (K, I)
        mu_o = mixture.means[:, outputs]  # (K, O)
        cov = mixture.covariances
        s_ii = cov[:, inputs][:, :, inputs]  # (K, I, I)
        s_oi = cov[:, outputs][:, :, inputs]  # (K, O, I)
        s_oo = cov[:, outputs][:, :, outputs]  # (K, O, O)

        regression = np.empty((k, n_out, n_in))  # S_OI S_II^-1
        inv_chol = np.empty((k, n_in, n_in))  # L^-1 with L L^T = S_II
        log_norm = np.empty(k)
        for index in range(k):
            chol = np.linalg.cholesky(s_ii[index])
            inv_chol[index] = solve_triangular(chol, np.eye(n_in), lower=True)
            regression[index] = np.linalg.solve(s_ii[index], s_oi[index].T).T
            log_norm[index] = (
                np.log(mixture.weights[index])
                - 0.5 * n_in * np.log(2.0 * np.pi)
                - np.log(np.diag(chol)).sum()
            )
        cond_cov = s_oo - regression @ s_oi.transpose(0, 2, 1)  # (K, O, O)
        cond_cov = 0.5 * (cond_cov + cond_cov.transpose(0, 2, 1))

        #: Conditional covariance of each component, shape (K, O, O).
        self.component_covariances = cond_cov
        #: Regression matrices ``S_OI S_II^-1``, shape (K, O, I).
        self.regression = regression
        # One product weights @ x^T + bias gives, for all components at once, the whitened input
        # L_k^-1 (x - mu_k^I) (first K*I rows) followed by the conditional means (K*O rows).
        # Component-major layout keeps every reduction over K a sum of contiguous rows.
        self._weights = np.ascontiguousarray(np.concatenate(
            [inv_chol.reshape(k * n_in, n_in), regression.reshape(k * n_out, n_in)]
        ))  # fmt: skip
        self._bias = np.concatenate(
            [-np.einsum("kij,kj->ki", inv_chol, mu_i).ravel(),
             (mu_o - np.einsum("koi,ki->ko", regression, mu_i)).ravel()]
        )[:, None]  # fmt: skip
        # The same with the bias as a last column, for queries given a row of ones: one product.
        self._weights_bias = np.ascontiguousarray(np.column_stack([self._weights, self._bias]))
        self._log_norm = log_norm[:, None]
        self._cov_flat = np.ascontiguousarray(cond_cov.reshape(k, n_out * n_out).T)  # (O*O, K)
        self._split = k * n_in
        # -0.5 * (sum of the I squared whitened coordinates of each component) as one (K, K*I)
        # product; the biases also as flat vectors for the single-query path.
        self._half_sum = np.kron(np.eye(k), np.full((1, n_in), -0.5))
        self._bias_flat = self._bias[:, 0].copy()
        self._log_norm_flat = log_norm.copy()
        for array in (
            self.component_covariances, self.regression, self._weights, self._bias,
            self._weights_bias,
            self._log_norm, self._cov_flat, self._half_sum, self._bias_flat, self._log_norm_flat,
        ):  # fmt: skip
            array.setflags(write=False)

    @property
    def n_inputs(self) -> int:
        """Number of input dimensions ``I``."""
        return len(self.input_dims)

    @property
    def n_outputs(self) -> int:
        """Number of output dimensions ``O``."""
        return len(self.output_dims)

    def _check(self, x: ArrayLike) -> FloatArray:
        query = np.asarray(x, dtype=np.float64)
        if query.ndim == 1 and query.shape[0] == self.n_inputs:
            query = query[None, :]
        if query.ndim != 2 or query.shape[1] != self.n_inputs:
            raise LearningError(
                f"GMR queries must have shape (N, {self.n_inputs}), got {np.shape(x)}"
            )
        if not np.isfinite(query).all():
            raise LearningError("GMR queries must be finite (no NaN or inf)")
        return query

    def _weights_of(self, query: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Responsibilities (K, N) and conditional means (K, O, N) for checked queries (N, I)."""
        n, k = query.shape[0], self.mixture.n_components
        augmented = np.empty((self.n_inputs + 1, n))
        augmented[:-1] = query.T
        augmented[-1] = 1.0
        projected = self._weights_bias @ augmented  # (K*I + K*O, N)
        whitened = projected[: self._split]
        log_p = self._half_sum @ (whitened * whitened)  # -0.5 * Mahalanobis^2, (K, N)
        log_p += self._log_norm
        log_p -= log_p.max(axis=0)
        beta = np.exp(log_p, out=log_p)
        beta *= 1.0 / beta.sum(axis=0)
        return beta, projected[self._split :].reshape(k, self.n_outputs, n)

    def responsibilities(self, x: ArrayLike) -> FloatArray:
        """Posterior component weights ``beta_k(x)``, shape (N, K); rows sum to 1."""
        beta, _ = self._weights_of(self._check(x))
        return np.ascontiguousarray(beta.T)

    def predict(self, x: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Conditional mean and covariance of the outputs.

        Parameters
        ----------
        x : array-like, shape (N, I) (or (I,) for one query)
            Values of the input dimensions, in the mixture's units.

        Returns
        -------
        mean : ndarray, shape (N, O)
        cov : ndarray, shape (N, O, O)
            Covariance of the full conditional mixture (law of total variance).

        Finite for every finite query whose Mahalanobis distance to the components fits in a
        float (``|x|`` below about 1e150): far from the data the responsibilities are computed
        relative to the nearest component instead of underflowing to 0/0.
        """
        query = self._check(x)
        if query.shape[0] == 1:
            mean, cov = self._predict_one(query[0])
            return mean[None, :], cov[None, :, :]
        n, n_out = query.shape[0], self.n_outputs
        beta, means = self._weights_of(query)
        mean = np.einsum("kn,kon->on", beta, means)  # (O, N)
        spread = means - mean  # (K, O, N)
        cov = np.einsum("kin,kjn->nij", spread * beta[:, None, :], spread)  # (N, O, O)
        cov += (self._cov_flat @ beta).T.reshape(n, n_out, n_out)
        return mean.T, cov

    def predict_one(self, x: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """One query ``x`` (I,) → mean (O,), cov (O, O); the lean path of :meth:`predict`."""
        query = np.asarray(x, dtype=np.float64)
        if query.shape != (self.n_inputs,) or not np.isfinite(query).all():
            raise LearningError(
                f"a GMR query must be a finite array of shape ({self.n_inputs},), got {query!r}"
            )
        return self._predict_one(query)

    def _predict_one(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One query, shape (I,) → mean (O,), cov (O, O): same maths, fewer array calls."""
        n_out = self.n_outputs
        projected = self._weights @ x + self._bias_flat
        whitened = projected[: self._split]
        log_p = self._half_sum @ (whitened * whitened) + self._log_norm_flat
        beta = np.exp(log_p - log_p.max())
        beta /= beta.sum()
        means = projected[self._split :].reshape(-1, n_out)  # (K, O)
        mean = beta @ means
        spread = means - mean
        cov = (self._cov_flat @ beta).reshape(n_out, n_out) + (spread.T * beta) @ spread
        return mean, cov
