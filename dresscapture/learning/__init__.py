"""Learning from demonstration: Gaussian mixtures, BIC model selection, fast GMR, model files.

* :class:`Mixture` — validated, immutable GMM parameters.
* :func:`fit_gmm` — scikit-learn EM over a range of K, lowest BIC wins.
* :class:`GMR` — Gaussian mixture regression, vectorised, with the full predictive covariance.

The bimanual policy built from these lives in :mod:`dresscapture.policy`.
"""

from dresscapture.learning.fitting import TrainingCancelled
from dresscapture.learning.gmr import GMR
from dresscapture.learning.mixture import Mixture
from dresscapture.learning.sweep import fit_gmm

__all__ = ["GMR", "Mixture", "TrainingCancelled", "fit_gmm"]
