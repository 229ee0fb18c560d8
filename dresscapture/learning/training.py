"""Training the policy's three GMMs from demonstrations, end to end.

1. Check the set (at least :data:`MIN_DEMONSTRATIONS`, at more than one elbow angle).
2. Per demonstration (:func:`dresscapture.learning.demonstration.prepare`): both arms to the
   trial's dressing frame, the azimuth sweep checked, LOWESS-smoothed, resampled evenly in azimuth.
3. Three BIC sweeps, in parallel worker processes (:mod:`dresscapture.learning.sweep`).
4. Optionally the leave-one-demonstration-out error per K (:mod:`dresscapture.learning.evaluation`)
   and, with ``selection="held-out"``, the smallest K whose held-out error is within
   :data:`HELD_OUT_TOLERANCE` of the best.

Progress goes to an optional ``progress(message, fraction)`` callback; an optional
``threading.Event`` cancels between fits with :class:`TrainingCancelled`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from dresscapture import __version__
from dresscapture.errors import LearningError
from dresscapture.learning.demonstration import Demonstration, PreparedDemonstration, prepare
from dresscapture.learning.evaluation import held_out_errors
from dresscapture.learning.fitting import (
    DEFAULT_PATIENCE,
    EM_SETTINGS,
    ProgressCallback,
    candidate_ks,
    check_cancel,
)
from dresscapture.learning.mixture import Mixture
from dresscapture.learning.report import DemonstrationRecord, GMMReport, TrainingReport
from dresscapture.learning.sweep import sweep_gmms
from dresscapture.smoothing import DEFAULT_DELTA_FRACTION, DEFAULT_FRAC, DEFAULT_ITERATIONS

log = logging.getLogger(__name__)

#: Fewest demonstrations a policy is trained from.
MIN_DEMONSTRATIONS = 3

#: Smallest spread of elbow angles over the demonstrations, radians.
MIN_PSI_SPREAD = np.deg2rad(1.0)

#: Floor on every component's spread in the elbow angle, radians (see
#: :mod:`dresscapture.learning.fitting`): about the accuracy of an elbow angle measured from three
#: touched keypoints, and what keeps a component from collapsing onto one demonstration.
PSI_RESOLUTION = float(np.deg2rad(2.0))

#: ``selection="held-out"`` picks the smallest K within this fraction of the best held-out error.
HELD_OUT_TOLERANCE = 0.05

SELECTIONS = ("bic", "held-out")
GMM_NAMES = ("gmm1", "gmm2", "gmm3")


@dataclass(frozen=True, eq=False)
class TrainedModels:
    """What :func:`train_models` returns: one mixture per GMM, the report, the psi range."""

    mixtures: dict[str, Mixture]
    report: TrainingReport
    psi_range: tuple[float, float]


def _check_set(demos: Sequence[Demonstration]) -> list[Demonstration]:
    items = list(demos)
    for index, demo in enumerate(items):
        if not isinstance(demo, Demonstration):
            raise LearningError(
                f"item {index} of the training set is a {type(demo).__name__}, not a Demonstration"
            )
    names = ", ".join(repr(d.name) for d in items) or "none"
    if len(items) < MIN_DEMONSTRATIONS:
        raise LearningError(
            f"training needs at least {MIN_DEMONSTRATIONS} demonstrations at different elbow "
            f"angles, got {len(items)} ({names}) — record more trials"
        )
    psis = np.array([d.psi for d in items])
    if np.ptp(psis) < MIN_PSI_SPREAD:
        raise LearningError(
            f"all demonstrations ({names}) were recorded at elbow angles within "
            f"{np.rad2deg(np.ptp(psis)):.2f} deg of each other; the policy needs postures at "
            "different elbow angles — record trials with the arm bent differently"
        )
    seen: set[str] = set()
    for demo in items:
        if demo.name in seen:
            log.warning("two training demonstrations are both named %r", demo.name)
        seen.add(demo.name)
    return items


def _select(
    selection: str, bic: dict[int, float], held_out: dict[int, float] | None, bic_k: int
) -> int:
    if selection == "bic" or held_out is None:
        return bic_k
    best = min(held_out.values())
    return min(k for k, value in held_out.items() if value <= (1.0 + HELD_OUT_TOLERANCE) * best)


def train_models(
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
) -> TrainedModels:
    """Train GMM1, GMM2 and GMM3 (see :meth:`dresscapture.policy.BimanualPolicy.train`)."""
    items = _check_set(demos)
    ks = candidate_ks(k_range)
    if selection not in SELECTIONS:
        raise LearningError(f"selection must be one of {SELECTIONS}, got {selection!r}")
    if selection == "held-out" and not held_out:
        raise LearningError('selection="held-out" needs held_out=True')
    if n_resample < 10:
        raise LearningError(f"n_resample must be at least 10, got {n_resample}")
    n_workers = 1 if workers is None else max(1, int(workers))
    sweep_share = 0.45 if held_out else 0.9

    def report(start: float, share: float) -> ProgressCallback | None:
        if progress is None:
            return None
        callback = progress
        return lambda message, fraction: callback(message, start + share * fraction)

    prepared: list[PreparedDemonstration] = []
    for index, demo in enumerate(items):
        check_cancel(cancel)
        if progress is not None:
            progress(f"smoothing {demo.name}", 0.1 * index / len(items))
        prepared.append(prepare(demo, n=n_resample, frac=lowess_frac))
    floors = {name: [PSI_RESOLUTION] + [None] * (3 if name != "gmm3" else 2) for name in GMM_NAMES}
    datasets = {name: np.vstack([getattr(p, name) for p in prepared]) for name in GMM_NAMES}
    sweeps = sweep_gmms(
        datasets,
        ks,
        seed,
        min_std=floors,
        patience=patience,
        workers=n_workers,
        progress=report(0.1, sweep_share),
        cancel=cancel,
    )
    errors = None
    if held_out:
        errors = held_out_errors(
            prepared,
            {name: list(sweeps[name].bic) for name in GMM_NAMES},
            seed,
            min_std=floors,
            workers=n_workers,
            progress=report(0.1 + sweep_share, 0.9 - sweep_share),
            cancel=cancel,
        )
        if errors is None:
            log.warning(
                "no demonstration lies inside the others' elbow-angle range: no held-out error"
            )
    check_cancel(cancel)
    models, mixtures = [], {}
    for name in GMM_NAMES:
        sweep = sweeps[name]
        held = None if errors is None else errors[name]
        chosen = _select(selection, sweep.bic, held, sweep.chosen_k)
        mixtures[name] = sweep.mixtures[chosen]
        models.append(GMMReport(name=name, chosen_k=chosen, bic=sweep.bic, held_out=held))
    psis = [p.psi for p in prepared]
    training_report = TrainingReport(
        models=tuple(models),
        demonstrations=tuple(
            DemonstrationRecord(p.name, p.psi, p.n_samples, n_resample) for p in prepared
        ),
        k_range=tuple(ks),
        seed=int(seed),
        selection=selection,
        settings={
            "n_resample": n_resample,
            "lowess_frac": lowess_frac,
            "lowess_delta_fraction": DEFAULT_DELTA_FRACTION,
            "lowess_iterations": DEFAULT_ITERATIONS,
            "patience": patience,
            "psi_resolution_rad": PSI_RESOLUTION,
            "held_out_tolerance": HELD_OUT_TOLERANCE,
            "em": dict(EM_SETTINGS),
        },
        software_version=__version__,
        trained_at=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    if progress is not None:
        progress("trained", 1.0)
    return TrainedModels(mixtures, training_report, (float(min(psis)), float(max(psis))))
