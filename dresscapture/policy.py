"""The paper's three-GMM bimanual dressing policy: train from demonstrations, generate paths.

* GMM1 ``(psi, phi1) -> (r1, theta1)``, GMM2 ``(psi, phi2) -> (r2, theta2)``,
  GMM3 ``(psi, phi1) -> phi2``, trained by :meth:`BimanualPolicy.train`
  (:mod:`dresscapture.learning.training`).
* Generation for a posture (:meth:`BimanualPolicy.generate`): ``psi`` from the keypoints;
  ``phi1`` swept from ``+pi/2`` to ``-pi/2``; GMR1 gives ``(r1, theta1)``, GMR3 ``phi2``, GMR2
  ``(r2, theta2)`` at that ``phi2``; spherical to world in the posture's dressing frame. Every
  point carries its GMR covariance, in spherical coordinates and propagated to world positions
  through the Jacobian of the spherical-to-world map (arm 2 including the uncertainty of
  ``phi2``), which the replay safety guard uses as its band.
* Policy files (:meth:`BimanualPolicy.save` / :meth:`BimanualPolicy.load`): the mixtures as
  ``.npz`` arrays plus JSON metadata with a format version and the training record.
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture import __version__
from dresscapture.errors import LearningError, ModelFileError
from dresscapture.geometry import DressingFrame
from dresscapture.learning.demonstration import Demonstration
from dresscapture.learning.fitting import DEFAULT_PATIENCE, ProgressCallback, TrainingCancelled
from dresscapture.learning.gmr import GMR
from dresscapture.learning.mixture import Mixture
from dresscapture.learning.modelfile import read_model_file, write_model_file
from dresscapture.learning.report import TrainingReport
from dresscapture.learning.training import GMM_NAMES, train_models
from dresscapture.smoothing import DEFAULT_FRAC

__all__ = [
    "BimanualPolicy",
    "Demonstration",
    "GeneratedPath",
    "PolicyWarning",
    "PostureOutOfRangeWarning",
    "TrainingCancelled",
]

FloatArray = NDArray[np.float64]

POLICY_FORMAT = "dresscapture-policy"
POLICY_FORMAT_VERSION = 1

#: Input and output columns of each GMM and their dimension.
_LAYOUT: dict[str, dict[str, list[Any]]] = {
    "gmm1": {"columns": ["psi", "phi1", "r1", "theta1"], "inputs": [0, 1], "outputs": [2, 3]},
    "gmm2": {"columns": ["psi", "phi2", "r2", "theta2"], "inputs": [0, 1], "outputs": [2, 3]},
    "gmm3": {"columns": ["psi", "phi1", "phi2"], "inputs": [0, 1], "outputs": [2]},
}

_PHI_STEP = 1e-5  # radians, central difference of GMR2's mean in phi2


class PolicyWarning(UserWarning):
    """Base of the warnings the policy issues about a generated path."""


class PostureOutOfRangeWarning(PolicyWarning):
    """The posture's elbow angle lies outside the range the policy was trained on."""


@dataclass(frozen=True, eq=False)
class GeneratedPath:
    """Paths generated for one posture, A = 2 arms (or 1 in single-arm mode), n points each.

    Attributes
    ----------
    positions : ndarray, shape (A, n, 3)
        End-effector positions in world, metres. ``np.asarray(path)`` gives this array.
    position_covariances : ndarray, shape (A, n, 3, 3)
        Covariance of each position, m^2.
    spherical : ndarray, shape (A, n, 3)
        The same points as ``r`` (m), ``theta``, ``phi`` (rad) in the posture's dressing frame.
    spherical_covariances : ndarray, shape (A, n, 3, 3)
        GMR covariance of ``(r, theta, phi)``. For arm 1 ``phi`` is the swept input (zero
        variance); for arm 2 it comes from GMR3 and is propagated through GMR2.
    psi : float
        Elbow angle of the posture, radians.
    phi1 : ndarray, shape (n,)
        The swept azimuth of arm 1.
    frame : DressingFrame
        The posture's dressing frame.
    warnings : tuple of str
        Everything the caller should show before using the path (extrapolation, clipping).
    """

    positions: FloatArray
    position_covariances: FloatArray
    spherical: FloatArray
    spherical_covariances: FloatArray
    psi: float
    phi1: FloatArray
    frame: DressingFrame = field(repr=False)
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        a, n = self.positions.shape[:2]
        if self.positions.shape != (a, n, 3) or a not in (1, 2):
            raise LearningError(
                f"positions must have shape (1 or 2, n, 3), got {self.positions.shape}"
            )
        for name in ("position_covariances", "spherical_covariances"):
            if getattr(self, name).shape != (a, n, 3, 3):
                raise LearningError(f"{name} must have shape ({a}, {n}, 3, 3)")
        if self.spherical.shape != (a, n, 3) or self.phi1.shape != (n,):
            raise LearningError("spherical must have shape (A, n, 3) and phi1 shape (n,)")
        for array in (self.positions, self.position_covariances, self.spherical,
                      self.spherical_covariances, self.phi1):  # fmt: skip
            if not np.all(np.isfinite(array)):
                raise LearningError("a generated path must be finite")
            array.setflags(write=False)

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> FloatArray:
        return np.array(self.positions, dtype=dtype, copy=True if copy is None else copy)

    @property
    def n_arms(self) -> int:
        """1 in single-arm mode, else 2."""
        return int(self.positions.shape[0])

    @property
    def single_arm(self) -> bool:
        """Whether only arm 1's path was generated (the paper's single-arm baseline)."""
        return self.n_arms == 1


def _world_jacobian(frame: DressingFrame, rtp: FloatArray) -> FloatArray:
    """d(world position)/d(r, theta, phi) at each row of ``rtp`` (n, 3); shape (n, 3, 3)."""
    r, theta, phi = rtp.T
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    local = np.empty((rtp.shape[0], 3, 3))
    local[:, :, 0] = np.column_stack([st * cp, st * sp, ct])
    local[:, :, 1] = np.column_stack([r * ct * cp, r * ct * sp, -r * st])
    local[:, :, 2] = np.column_stack([-r * st * sp, r * st * cp, np.zeros_like(r)])
    return np.asarray(frame.rotation @ local)


@dataclass(frozen=True, eq=False)
class BimanualPolicy:
    """The three GMMs of the bimanual policy, their training record and trained psi range.

    Build one with :meth:`train` or :meth:`load`.
    """

    gmm1: Mixture
    gmm2: Mixture
    gmm3: Mixture
    report: TrainingReport
    psi_range: tuple[float, float]
    _gmrs: dict[str, GMR] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        gmrs = {}
        for name in GMM_NAMES:
            mixture, layout = getattr(self, name), _LAYOUT[name]
            if mixture.n_dims != len(layout["columns"]):
                raise LearningError(
                    f"{name} must model {len(layout['columns'])} dimensions "
                    f"{layout['columns']}, got {mixture.n_dims}"
                )
            gmrs[name] = GMR(mixture, layout["inputs"], layout["outputs"])
        lo, hi = self.psi_range
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise LearningError(f"psi_range must be finite and ordered, got {self.psi_range}")
        object.__setattr__(self, "_gmrs", gmrs)

    @property
    def gmrs(self) -> dict[str, GMR]:
        """The GMR of each GMM: ``'gmm1'``, ``'gmm2'``, ``'gmm3'``."""
        return dict(self._gmrs)

    @classmethod
    def train(
        cls,
        demos: Sequence[Demonstration],
        *,
        k_range: Sequence[int] = range(1, 13),
        seed: int = 0,
        n_resample: int = 100,
        lowess_frac: float = DEFAULT_FRAC,
        patience: int | None = DEFAULT_PATIENCE,
        held_out: bool = False,
        selection: str = "bic",
        workers: int | None = None,
        progress: ProgressCallback | None = None,
        cancel: threading.Event | None = None,
    ) -> BimanualPolicy:
        """Train the policy from demonstrations.

        Parameters
        ----------
        demos : sequence of Demonstration
            At least three, at more than one elbow angle, each sweeping ``phi`` from about
            ``+pi/2`` to about ``-pi/2`` with both arms.
        k_range : sequence of int
            Candidate numbers of components of every GMM (BIC sweep, early stop after
            ``patience`` non-improving K; see :mod:`dresscapture.learning.fitting`).
        seed : int
            ``random_state`` of every fit: same demonstrations and seed, same policy.
        n_resample : int
            Rows per demonstration and GMM after LOWESS, evenly spaced in azimuth (100: one
            every 1.8 deg; 200 changed the held-out error by a fraction of a millimetre here).
        lowess_frac : float
            LOWESS fraction.
        held_out : bool
            Also compute the leave-one-demonstration-out error per K for the report (several
            times slower than training itself).
        selection : ``"bic"`` or ``"held-out"``
            Pick K by lowest BIC (the paper), or the smallest K within 5 % of the best held-out
            error (needs ``held_out=True``).
        workers : int, optional
            Worker processes for the fits; default 1, in the calling process. More run the fits
            in parallel (:mod:`dresscapture.learning.sweep`; call its ``warm_up`` once at
            start-up so the first training does not pay for starting them). Results do not
            depend on it.
        progress : callable ``(message, fraction)``, optional
            Progress reports, fraction from 0 to 1.
        cancel : threading.Event, optional
            Set it to stop; :class:`TrainingCancelled` is raised at the next fit boundary.

        Raises
        ------
        LearningError
            Naming the demonstration: too few, one elbow angle only, NaN samples, degenerate
            keypoints, or a ``phi`` that does not sweep the arm.
        TrainingCancelled
            If ``cancel`` was set.
        """
        trained = train_models(
            demos,
            k_range=k_range,
            seed=seed,
            n_resample=n_resample,
            lowess_frac=lowess_frac,
            patience=patience,
            held_out=held_out,
            selection=selection,
            workers=workers,
            progress=progress,
            cancel=cancel,
        )
        m = trained.mixtures
        return cls(m["gmm1"], m["gmm2"], m["gmm3"], trained.report, trained.psi_range)

    def generate(
        self,
        wrist: ArrayLike,
        elbow: ArrayLike,
        shoulder: ArrayLike,
        n: int = 200,
        *,
        single_arm: bool = False,
        phi_start: float = np.pi / 2,
        phi_end: float = -np.pi / 2,
    ) -> GeneratedPath:
        """Generate the dressing path(s) for a posture (see the module docstring).

        Parameters
        ----------
        wrist, elbow, shoulder : array-like, shape (3,)
            The person's keypoints in world, metres.
        n : int
            Points per arm.
        single_arm : bool
            Only arm 1's path (the paper's single-arm baseline).
        phi_start, phi_end : float
            The sweep of ``phi1``, radians.

        A posture outside the trained elbow-angle range still gives a finite path; the
        :class:`PostureOutOfRangeWarning` is both issued and listed in ``warnings``.

        Raises
        ------
        GeometryError
            On degenerate keypoints.
        """
        frame = DressingFrame.from_keypoints(wrist, elbow, shoulder)
        if n < 2:
            raise LearningError(f"a path needs at least 2 points, got n={n}")
        notes: list[tuple[str, type[Warning]]] = []
        lo, hi = self.psi_range
        if not lo <= frame.psi <= hi:
            notes.append((
                f"elbow angle {np.rad2deg(frame.psi):.1f} deg is outside the trained range "
                f"{np.rad2deg(lo):.1f}-{np.rad2deg(hi):.1f} deg: the path is extrapolated — "
                "check it on the twin, or record a demonstration near this posture",
                PostureOutOfRangeWarning,
            ))  # fmt: skip
        phi1 = np.linspace(phi_start, phi_end, n)
        psi = np.full(n, frame.psi)
        inputs1 = np.column_stack([psi, phi1])
        mean1, cov1 = self._gmrs["gmm1"].predict(inputs1)
        spherical = [np.column_stack([mean1, phi1])]
        spherical_cov = [np.zeros((n, 3, 3))]
        spherical_cov[0][:, :2, :2] = cov1
        if not single_arm:
            mean3, var3 = self._gmrs["gmm3"].predict(inputs1)
            phi2, var_phi2 = mean3[:, 0], var3[:, 0, 0]
            shifted = np.concatenate([phi2, phi2 - _PHI_STEP, phi2 + _PHI_STEP])
            mean2, cov2 = self._gmrs["gmm2"].predict(np.column_stack([np.tile(psi, 3), shifted]))
            slope = (mean2[2 * n :] - mean2[n : 2 * n]) / (2 * _PHI_STEP)  # d(r2, theta2)/d phi2
            cov_arm2 = np.zeros((n, 3, 3))
            cov_arm2[:, :2, :2] = (
                cov2[:n] + slope[:, :, None] * slope[:, None, :] * var_phi2[:, None, None]
            )
            cov_arm2[:, :2, 2] = cov_arm2[:, 2, :2] = slope * var_phi2[:, None]
            cov_arm2[:, 2, 2] = var_phi2
            spherical.append(np.column_stack([mean2[:n], phi2]))
            spherical_cov.append(cov_arm2)
        sph = np.stack(spherical)
        clipped = (
            (sph[:, :, 0] < 0).any() or (sph[:, :, 1] < 0).any() or (sph[:, :, 1] > np.pi).any()
        )
        if clipped:
            sph[:, :, 0] = np.maximum(sph[:, :, 0], 0.0)
            sph[:, :, 1] = np.clip(sph[:, :, 1], 0.0, np.pi)
            notes.append((
                "the regression left the valid range (r < 0 or theta outside [0, pi]) and was "
                "clipped: this posture is far from every demonstration",
                PolicyWarning,
            ))  # fmt: skip
        positions = np.stack([frame.from_spherical(arm) for arm in sph])
        jacobians = [_world_jacobian(frame, arm) for arm in sph]
        world_cov = np.stack(
            [j @ c @ j.transpose(0, 2, 1) for j, c in zip(jacobians, spherical_cov, strict=True)]
        )
        for message, category in notes:
            warnings.warn(message, category, stacklevel=2)
        return GeneratedPath(
            positions=positions,
            position_covariances=world_cov,
            spherical=sph,
            spherical_covariances=np.stack(spherical_cov),
            psi=frame.psi,
            phi1=phi1,
            frame=frame,
            warnings=tuple(message for message, _ in notes),
        )

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the policy to ``path`` (``.npz`` with JSON metadata, never pickle); atomic."""
        arrays = {}
        for name in GMM_NAMES:
            mixture = getattr(self, name)
            arrays[f"{name}_weights"] = mixture.weights
            arrays[f"{name}_means"] = mixture.means
            arrays[f"{name}_covariances"] = mixture.covariances
        metadata = {
            "format": POLICY_FORMAT,
            "format_version": POLICY_FORMAT_VERSION,
            "software_version": __version__,
            "saved_at_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "psi_range_rad": list(self.psi_range),
            "layout": _LAYOUT,
            "training": self.report.to_json(),
        }
        return write_model_file(path, arrays, metadata)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> BimanualPolicy:
        """Read a policy written by :meth:`save`.

        Raises
        ------
        ModelFileError
            If the file is missing, corrupt, truncated, of another format or format version,
            or holds arrays that are not a valid policy.
        """
        arrays, metadata = read_model_file(
            path, expected_format=POLICY_FORMAT, version=POLICY_FORMAT_VERSION
        )
        try:
            mixtures = {
                name: Mixture(
                    arrays[f"{name}_weights"],
                    arrays[f"{name}_means"],
                    arrays[f"{name}_covariances"],
                )
                for name in GMM_NAMES
            }
            lo, hi = (float(v) for v in metadata["psi_range_rad"])
            report = TrainingReport.from_json(metadata["training"])
            return cls(mixtures["gmm1"], mixtures["gmm2"], mixtures["gmm3"], report, (lo, hi))
        except KeyError as error:
            raise ModelFileError(f"{path} lacks {error}; the policy file is incomplete") from error
        except (LearningError, TypeError, ValueError) as error:
            raise ModelFileError(f"{path} does not hold a valid policy: {error}") from error
