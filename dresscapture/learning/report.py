"""What a training run chose and why: the report the app and the CLI show, and its provenance.

The same record goes into the policy file's metadata, so a policy always says which
demonstrations trained it, at which elbow angles, with which settings and software.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dresscapture.errors import ModelFileError

#: What each of the policy's GMMs maps, for people.
GMM_DESCRIPTIONS = {
    "gmm1": "(psi, phi1) -> (r1, theta1)",
    "gmm2": "(psi, phi2) -> (r2, theta2)",
    "gmm3": "(psi, phi1) -> phi2",
}


@dataclass(frozen=True)
class DemonstrationRecord:
    """Provenance of one training demonstration."""

    name: str
    psi: float  # elbow angle, radians
    n_samples: int  # recorded instants
    n_resampled: int  # rows per GMM after resampling


@dataclass(frozen=True)
class GMMReport:
    """BIC sweep and held-out error of one GMM.

    ``bic`` maps each K tried to its BIC (data units); ``held_out`` each K to the
    leave-one-demonstration-out RMS error in metres (see
    :mod:`dresscapture.learning.evaluation`), or is None when it was not computed.
    """

    name: str
    chosen_k: int
    bic: dict[int, float]
    held_out: dict[int, float] | None = None

    @property
    def description(self) -> str:
        """What the GMM maps, e.g. ``'(psi, phi1) -> (r1, theta1)'``."""
        return GMM_DESCRIPTIONS.get(self.name, self.name)

    @property
    def bic_k(self) -> int:
        """The K with the lowest BIC."""
        return min(self.bic, key=lambda k: (self.bic[k], k))


@dataclass(frozen=True)
class TrainingReport:
    """Everything a training run decided, with its inputs' provenance."""

    models: tuple[GMMReport, ...]
    demonstrations: tuple[DemonstrationRecord, ...]
    k_range: tuple[int, ...]
    seed: int
    selection: str
    settings: dict[str, Any]
    software_version: str
    trained_at: str  # ISO 8601, UTC

    def model(self, name: str) -> GMMReport:
        """The report of GMM ``name`` (``'gmm1'``, ``'gmm2'`` or ``'gmm3'``)."""
        for model in self.models:
            if model.name == name:
                return model
        raise KeyError(name)

    def summary(self) -> str:
        """A few lines for people: chosen K, BIC and held-out error per K for each GMM."""
        psis = ", ".join(f"{np.rad2deg(d.psi):.2f}" for d in self.demonstrations)
        lines = [f"trained on {len(self.demonstrations)} demonstrations, psi = {psis} deg"]
        for model in self.models:
            lines.append(
                f"{model.name} {model.description}: K = {model.chosen_k} "
                f"(lowest BIC at K = {model.bic_k}, selection: {self.selection})"
            )
            for k, value in model.bic.items():
                held = ""
                if model.held_out is not None and k in model.held_out:
                    held = f"   held-out {1000.0 * model.held_out[k]:7.2f} mm"
                marker = " *" if k == model.chosen_k else ""
                lines.append(f"    K={k:2d}  BIC {value:12.1f}{held}{marker}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict (inverse of :meth:`from_json`)."""
        return {
            "models": [
                {
                    "name": m.name,
                    "description": m.description,
                    "chosen_k": m.chosen_k,
                    "bic": {str(k): v for k, v in m.bic.items()},
                    "held_out_rms_m": None
                    if m.held_out is None
                    else {str(k): v for k, v in m.held_out.items()},
                }
                for m in self.models
            ],
            "demonstrations": [
                {
                    "name": d.name,
                    "psi_rad": d.psi,
                    "psi_deg": float(np.rad2deg(d.psi)),
                    "n_samples": d.n_samples,
                    "n_resampled": d.n_resampled,
                }
                for d in self.demonstrations
            ],
            "k_range": list(self.k_range),
            "seed": self.seed,
            "selection": self.selection,
            "settings": self.settings,
            "software_version": self.software_version,
            "trained_at_utc": self.trained_at,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainingReport:
        """Rebuild a report from :meth:`to_json` output; :class:`ModelFileError` if malformed."""
        try:
            models = tuple(
                GMMReport(
                    name=str(m["name"]),
                    chosen_k=int(m["chosen_k"]),
                    bic={int(k): float(v) for k, v in m["bic"].items()},
                    held_out=None
                    if m["held_out_rms_m"] is None
                    else {int(k): float(v) for k, v in m["held_out_rms_m"].items()},
                )
                for m in data["models"]
            )
            demos = tuple(
                DemonstrationRecord(
                    name=str(d["name"]),
                    psi=float(d["psi_rad"]),
                    n_samples=int(d["n_samples"]),
                    n_resampled=int(d["n_resampled"]),
                )
                for d in data["demonstrations"]
            )
            return cls(
                models=models,
                demonstrations=demos,
                k_range=tuple(int(k) for k in data["k_range"]),
                seed=int(data["seed"]),
                selection=str(data["selection"]),
                settings=dict(data["settings"]),
                software_version=str(data["software_version"]),
                trained_at=str(data["trained_at_utc"]),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise ModelFileError(
                f"the policy file's training record is malformed ({type(error).__name__}: "
                f"{error}); retrain the policy"
            ) from error
