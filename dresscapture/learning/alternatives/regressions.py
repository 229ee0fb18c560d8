"""Gaussian-process and neural-network regressions for the policy chain (scikit-learn).

Both learn the same inputs and outputs as the GMMs (:data:`~.base.CHAIN`), on standardised
columns:

* :class:`GPPolicy`: ``GaussianProcessRegressor``, hyper-parameters by maximum likelihood
  (``random_state`` seeded), with a kernel of three terms (:func:`_kernel`): the mapping all
  demonstrations share (constant × anisotropic RBF over ψ and the azimuth), each
  demonstration's own smooth deviation from it (constant × RBF over the azimuth, between
  samples of the same demonstration only), and white noise. The predictive standard deviation
  of each output is the path's uncertainty (diagonal covariance). A saved policy keeps the
  training samples and the fitted kernel's hyper-parameters; loading refits the GP with the
  optimiser off, which rebuilds exactly the same predictor.
* :class:`MLPPolicy`: ``MLPRegressor`` (two tanh layers, L-BFGS, seeded). It has no predictive
  uncertainty; the covariance it reports is the training residuals' (the same at every input).
  A saved policy keeps the weights and biases; prediction is the network's forward pass.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dresscapture.learning.alternatives.base import ChainPolicy, FloatArray, Standardiser
from dresscapture.learning.demonstration import PreparedDemonstration

#: Training samples kept per demonstration for the GP: every other one of the resampled rows
#: (50 per demonstration, one per 3.6 deg of azimuth) — the paths are smooth at that spacing,
#: and the GP's cost grows with the cube of the samples.
GP_STRIDE = 2
#: Bounds of the RBF length scales, in standard deviations of each input. Below 0.1 the
#: likelihood has a degenerate optimum on few elbow angles: a kernel that only interpolates the
#: training samples and predicts the mean elsewhere (found on three demonstrations).
LENGTH_SCALE_BOUNDS = (0.1, 100.0)
#: Length scale over ψ (first input) of the per-demonstration term, in standard deviations,
#: fixed: it correlates the samples of one demonstration (one elbow angle) and nothing else.
#: Elbow angles a tenth of a degree apart (ψ's spread is about 9 degrees) lie ten of these
#: scales apart, where the term is below 1e-21. Two demonstrations at exactly the same angle
#: would share one deviation.
SAME_DEMONSTRATION_SCALE = 1e-3
#: Hidden layers of the network.
MLP_LAYERS = (32, 32)


def _diagonal(std: FloatArray) -> FloatArray:
    """(N, d) standard deviations -> (N, d, d) diagonal covariances."""
    cov = np.zeros((*std.shape, std.shape[1]))
    idx = np.arange(std.shape[1])
    cov[:, idx, idx] = std**2
    return cov


class GaussianProcessRegression:
    """One GP ``inputs (N, 2) -> outputs (N, d)`` with its standardisation."""

    def __init__(self, x: FloatArray, y: FloatArray, theta: FloatArray, dims: int) -> None:
        from sklearn.gaussian_process import GaussianProcessRegressor

        self.x, self.y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        self.theta = np.asarray(theta, dtype=np.float64)
        self.scale_x = Standardiser.fit(self.x)
        kernel = _kernel(dims).clone_with_theta(self.theta)
        self._gp = GaussianProcessRegressor(kernel, optimizer=None, normalize_y=True)
        self._gp.fit(self.scale_x.forward(self.x), self.y)

    @classmethod
    def fit(cls, x: FloatArray, y: FloatArray, seed: int) -> GaussianProcessRegression:
        from sklearn.gaussian_process import GaussianProcessRegressor

        scale_x = Standardiser.fit(x)
        gp = GaussianProcessRegressor(
            _kernel(x.shape[1]), normalize_y=True, n_restarts_optimizer=1, random_state=seed
        )
        with warnings.catch_warnings():  # a bound reached is not an error here
            warnings.simplefilter("ignore")
            gp.fit(scale_x.forward(x), y)
        return cls(x, y, gp.kernel_.theta, x.shape[1])

    def predict(self, x: Any) -> tuple[FloatArray, FloatArray]:
        mean, std = self._gp.predict(self.scale_x.forward(x), return_std=True)
        mean = np.asarray(mean, dtype=np.float64).reshape(len(mean), -1)
        std = np.asarray(std, dtype=np.float64).reshape(mean.shape)
        return mean, _diagonal(std)


def _kernel(dims: int) -> Any:
    """The shared mapping, each demonstration's own deviation, white noise (inputs: ψ first).

    Without the middle term, the fifty samples of each demonstration count as fifty independent
    observations of the shared mapping, and the likelihood explains one demonstration's
    deviation from its neighbours (the expert varies from one recording to the next) with a ψ
    length scale at the lower bound: between the elbow angles it was trained on the GP then
    predicts the mean (on eight demonstrations, a 63 mm leave-one-out error where four gave
    12 mm). With it, that deviation is the demonstration's own and the shared mapping stays
    smooth in ψ; a new posture's prediction comes from the shared term alone.
    """
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    same = SAME_DEMONSTRATION_SCALE
    own_scales = np.r_[same, np.ones(dims - 1)]
    own_bounds = np.array([(same, same * (1 + 1e-9))] + [LENGTH_SCALE_BOUNDS] * (dims - 1))
    shared = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(dims), LENGTH_SCALE_BOUNDS)
    # The outputs are normalised (variance 1): a demonstration's own deviation is at most that.
    # Unbounded, the likelihood has the opposite degenerate optimum, on one of six folds: no
    # shared mapping at all, every demonstration its own, and the mean predicted everywhere.
    own = ConstantKernel(0.1, (1e-5, 1.0)) * RBF(own_scales, own_bounds)
    return shared + own + WhiteKernel(1e-3, (1e-8, 1.0))


class GPPolicy(ChainPolicy):
    """The chain over three Gaussian-process regressions."""

    NAME = "gp"
    FORMAT_VERSION = 2  # 2: the kernel with each demonstration's own term (1: without it)

    @classmethod
    def fit_regression(
        cls, name: str, inputs: FloatArray, outputs: FloatArray, demos: list[PreparedDemonstration],
        seed: int,
    ) -> GaussianProcessRegression:  # fmt: skip
        return GaussianProcessRegression.fit(inputs[::GP_STRIDE], outputs[::GP_STRIDE], seed)

    def regression_arrays(self, name: str) -> dict[str, NDArray[Any]]:
        gp = self.regressions[name]
        assert isinstance(gp, GaussianProcessRegression)
        return {"x": gp.x, "y": gp.y, "theta": gp.theta}

    @classmethod
    def regression_from_arrays(
        cls, arrays: Mapping[str, NDArray[Any]]
    ) -> GaussianProcessRegression:
        x = np.asarray(arrays["x"], dtype=np.float64)
        return GaussianProcessRegression(x, arrays["y"], arrays["theta"], x.shape[1])


class NetworkRegression:
    """A trained tanh network ``inputs (N, 2) -> outputs (N, d)``: weights, biases, scalings."""

    def __init__(
        self, weights: list[FloatArray], biases: list[FloatArray], scale_x: Standardiser,
        scale_y: Standardiser, residual_std: FloatArray,
    ) -> None:  # fmt: skip
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        self.scale_x, self.scale_y = scale_x, scale_y
        self.residual_std = np.asarray(residual_std, dtype=np.float64)

    @classmethod
    def fit(cls, x: FloatArray, y: FloatArray, seed: int) -> NetworkRegression:
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor

        scale_x, scale_y = Standardiser.fit(x), Standardiser.fit(y)
        net = MLPRegressor(
            hidden_layer_sizes=MLP_LAYERS, activation="tanh", solver="lbfgs", alpha=1e-4,
            max_iter=3000, random_state=seed,
        )  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            z = scale_y.forward(y)
            net.fit(scale_x.forward(x), z[:, 0] if z.shape[1] == 1 else z)
        out = cls(net.coefs_, net.intercepts_, scale_x, scale_y, np.zeros(y.shape[1]))
        residual = out.predict(x)[0] - y
        out.residual_std = np.sqrt(np.mean(residual**2, axis=0))
        return out

    def predict(self, x: Any) -> tuple[FloatArray, FloatArray]:
        h = self.scale_x.forward(np.atleast_2d(x))
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < len(self.weights) - 1:
                h = np.tanh(h)
        mean = self.scale_y.inverse(h)
        return mean, _diagonal(np.broadcast_to(self.residual_std, mean.shape))


class MLPPolicy(ChainPolicy):
    """The chain over three small neural networks."""

    NAME = "mlp"

    @classmethod
    def fit_regression(
        cls, name: str, inputs: FloatArray, outputs: FloatArray, demos: list[PreparedDemonstration],
        seed: int,
    ) -> NetworkRegression:  # fmt: skip
        return NetworkRegression.fit(inputs, outputs, seed)

    def regression_arrays(self, name: str) -> dict[str, NDArray[Any]]:
        net = self.regressions[name]
        assert isinstance(net, NetworkRegression)
        arrays: dict[str, NDArray[Any]] = {
            "x_mean": net.scale_x.mean, "x_scale": net.scale_x.scale,
            "y_mean": net.scale_y.mean, "y_scale": net.scale_y.scale,
            "residual_std": net.residual_std,
        }  # fmt: skip
        for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
            arrays[f"w{i}"], arrays[f"b{i}"] = w, b
        return arrays

    @classmethod
    def regression_from_arrays(cls, arrays: Mapping[str, NDArray[Any]]) -> NetworkRegression:
        layers = sum(1 for k in arrays if k.startswith("w"))
        return NetworkRegression(
            [arrays[f"w{i}"] for i in range(layers)], [arrays[f"b{i}"] for i in range(layers)],
            Standardiser(arrays["x_mean"], arrays["x_scale"]),
            Standardiser(arrays["y_mean"], arrays["y_scale"]), arrays["residual_std"],
        )  # fmt: skip
