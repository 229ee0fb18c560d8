"""Leave-one-demonstration-out error of the three GMRs, per K.

BIC is not the whole story: on demonstrations that sit at a handful of elbow angles it keeps
rewarding more components long after the regression stops improving. The held-out error says
what an operator cares about — how far from a demonstration the generated path would be had that
demonstration not been recorded — so the training report shows it beside BIC for every K.

For each demonstration whose elbow angle lies strictly inside the range of the others (the
generator only promises to interpolate; postures outside the range get a warning), every GMM is
refitted without it for each K, and its GMR predicts the held-out samples from their own inputs.
Errors are end-effector distances in metres, in the held-out demonstration's dressing frame:

* GMM1 ``(psi, phi1) -> (r1, theta1)``: distance between the predicted and demonstrated arm-1
  point at the demonstrated ``phi1``;
* GMM2 ``(psi, phi2) -> (r2, theta2)``: the same for arm 2 at the demonstrated ``phi2``;
* GMM3 ``(psi, phi1) -> phi2``: the arc the azimuth error moves arm 2 by,
  ``2 r2 sin(theta2) |sin(dphi2 / 2)|``, with ``r2, theta2`` from the demonstration.

The value per K is the root mean square over all held-out samples of all folds.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence

import numpy as np

from dresscapture.geometry import DressingFrame
from dresscapture.learning.demonstration import PreparedDemonstration
from dresscapture.learning.fitting import FloatArray, ProgressCallback, Scaled, scale_data
from dresscapture.learning.gmr import GMR
from dresscapture.learning.mixture import Mixture
from dresscapture.learning.sweep import Job, run_jobs

#: Inputs and outputs of each of the policy's GMMs, as columns of its training rows.
GMM_LAYOUT: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "gmm1": ((0, 1), (2, 3)),
    "gmm2": ((0, 1), (2, 3)),
    "gmm3": ((0, 1), (2,)),
}


def interior_folds(psis: Sequence[float]) -> list[int]:
    """Indices of the demonstrations whose elbow angle is strictly inside the others' range."""
    out = []
    for i, psi in enumerate(psis):
        others = [p for j, p in enumerate(psis) if j != i]
        if others and min(others) < psi < max(others):
            out.append(i)
    return out


def _position_error(frame: DressingFrame, rows: FloatArray, predicted: FloatArray) -> FloatArray:
    """Squared distances (M,) between demonstrated and predicted points; rows (psi, phi, r, t)."""
    phi = rows[:, 1]
    truth = frame.from_spherical(np.column_stack([rows[:, 2], rows[:, 3], phi]))
    guess = np.column_stack(
        [np.maximum(predicted[:, 0], 0.0), np.clip(predicted[:, 1], 0.0, np.pi), phi]
    )
    return np.asarray(np.sum((frame.from_spherical(guess) - truth) ** 2, axis=1))


def _azimuth_error(demo: PreparedDemonstration, predicted_phi2: FloatArray) -> FloatArray:
    """Squared arcs (M,) by which a phi2 error moves arm 2, on the GMM3 rows of ``demo``."""
    phi2 = demo.gmm3[:, 2]
    grid = demo.gmm2[::-1]  # ascending phi2 for interpolation
    r2 = np.interp(phi2, grid[:, 1], grid[:, 2])
    theta2 = np.interp(phi2, grid[:, 1], grid[:, 3])
    arc = 2.0 * r2 * np.sin(theta2) * np.abs(np.sin(0.5 * (predicted_phi2 - phi2)))
    return np.asarray(arc**2)


def held_out_errors(
    demos: Sequence[PreparedDemonstration],
    ks: Mapping[str, Sequence[int]],
    seed: int,
    *,
    min_std: Mapping[str, Sequence[float | None] | None] | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
) -> dict[str, dict[int, float]] | None:
    """Leave-one-demonstration-out RMS error (metres) per GMM and K.

    Parameters
    ----------
    demos : sequence of PreparedDemonstration
    ks : mapping ``gmm name -> K values`` to evaluate (normally those of its BIC sweep).
    seed : int
        ``random_state`` of every refit, as in training.
    min_std, workers, progress, cancel
        As for :func:`dresscapture.learning.sweep.sweep_gmms`.

    Returns
    -------
    dict or None
        ``{gmm name: {K: rms metres}}``, or None when no demonstration is inside the others'
        elbow-angle range (fewer than three distinct angles).
    """
    folds = interior_folds([d.psi for d in demos])
    if not folds:
        return None
    floors = min_std or {}
    scaled: dict[tuple[str, int], Scaled] = {}
    for fold in folds:
        for key in ks:
            rows = np.vstack([getattr(d, key) for j, d in enumerate(demos) if j != fold])
            scaled[(key, fold)] = scale_data(rows, floors.get(key))
    jobs = [Job(key, k, fold) for key in ks for k in ks[key] for fold in folds]
    squared: dict[tuple[str, int], list[FloatArray]] = {(j.key, j.k): [] for j in jobs}
    done = [0]

    def on_done(job: Job, mixture_z: Mixture, _bic: float) -> None:
        demo = demos[job.tag]
        rows = getattr(demo, job.key)
        inputs, outputs = GMM_LAYOUT[job.key]
        mixture = scaled[(job.key, job.tag)].to_data_units(mixture_z)
        predicted, _ = GMR(mixture, inputs, outputs).predict(rows[:, list(inputs)])
        if job.key == "gmm3":
            error = _azimuth_error(demo, predicted[:, 0])
        else:
            error = _position_error(demo.frame, rows, predicted)
        squared[(job.key, job.k)].append(error)
        done[0] += 1
        if progress is not None:
            progress(f"held-out {job.key} K={job.k}", done[0] / len(jobs))

    data = {pair: s.z for pair, s in scaled.items()}
    run_jobs(jobs, data, seed, on_done, workers=workers, cancel=cancel)
    return {
        key: {int(k): float(np.sqrt(np.mean(np.concatenate(squared[(key, k)])))) for k in ks[key]}
        for key in ks
    }
