"""Running many GMM fits — BIC sweeps and cross-validation folds — in parallel.

scikit-learn's EM on a few thousand rows spends its time in Python, under the GIL, so threads do
not help; fits run in worker processes instead: joblib's reusable ``loky`` executor (joblib comes
with scikit-learn). Its workers are fresh interpreters — nothing is forked from a process that
has GUI threads running, and the caller's ``__main__`` is not re-run — and they stay alive
between calls, so only the first training of a session pays for starting them and importing
scikit-learn (:func:`warm_up` lets an app pay that at start-up). ``workers=1`` runs everything
in the calling process.

Jobs are submitted in a fixed order (increasing K, the datasets interleaved) with only a few in
flight, so a sweep that stops early (:func:`dresscapture.learning.fitting.stop_index`) never
starts most of the fits it does not need. Stopping is decided on the results in K order only, so
the outcome does not depend on which worker finishes first.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from numpy.typing import ArrayLike

from dresscapture.errors import LearningError
from dresscapture.learning.fitting import (
    DEFAULT_PATIENCE,
    FloatArray,
    ProgressCallback,
    Scaled,
    candidate_ks,
    check_cancel,
    fit_one,
    scale_data,
    single_threaded,
    stop_index,
)
from dresscapture.learning.mixture import Mixture

log = logging.getLogger(__name__)


def default_workers() -> int:
    """Worker processes for parallel fits: one per CPU, at most 3 (one per GMM of the policy)."""
    return max(1, min(3, os.cpu_count() or 1))


@dataclass(frozen=True)
class Job:
    """One fit: ``K`` components on the scaled data of dataset ``key``."""

    key: str
    k: int
    tag: int = 0  # distinguishes cross-validation folds of the same key


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Outcome of one BIC sweep; mixtures and BIC in the data's units."""

    mixture: Mixture
    chosen_k: int
    bic: dict[int, float]
    mixtures: dict[int, Mixture]


def _executor(workers: int) -> Executor:
    from joblib.externals.loky import get_reusable_executor

    executor: Executor = get_reusable_executor(max_workers=workers, timeout=600)
    return executor


_WORKER_STATE: dict[str, Any] = {}


def _in_worker(z: FloatArray, k: int, seed: int) -> tuple[Mixture, float]:
    """:func:`fit_one` in a worker process, whose BLAS is limited to one thread on first use."""
    if "limits" not in _WORKER_STATE:  # a worker process only ever runs these fits
        _WORKER_STATE["limits"] = single_threaded()
    return fit_one(z, k, seed)


def _ready() -> bool:
    import sklearn.mixture  # noqa: F401

    return True


def warm_up(workers: int | None = None) -> None:
    """Start the worker processes and import scikit-learn in them now (blocks until done)."""
    n = default_workers() if workers is None else workers
    if n > 1:
        executor = _executor(n)
        for future in [executor.submit(_ready) for _ in range(n)]:
            future.result()


def run_jobs(
    jobs: Sequence[Job],
    data: Mapping[tuple[str, int], FloatArray],
    seed: int,
    on_done: Callable[[Job, Mixture, float], None],
    *,
    skip: Callable[[Job], bool] = lambda job: False,
    workers: int = 1,
    cancel: threading.Event | None = None,
) -> None:
    """Fit every job not skipped, calling ``on_done(job, mixture, bic)`` as results arrive.

    ``data[(job.key, job.tag)]`` is the scaled (N, D) array of the job. ``skip`` is asked just
    before a job would start. Raises :class:`TrainingCancelled` when ``cancel`` gets set.
    """
    if workers <= 1:
        with single_threaded():
            for job in jobs:
                check_cancel(cancel)
                if not skip(job):
                    on_done(job, *fit_one(data[(job.key, job.tag)], job.k, seed))
        return
    pending = iter(jobs)
    in_flight: dict[Future[tuple[Mixture, float]], Job] = {}
    pool = _executor(workers)
    try:

        def fill() -> None:
            while len(in_flight) < 2 * workers:
                job = next(pending, None)
                if job is None:
                    return
                if not skip(job):
                    future = pool.submit(_in_worker, data[(job.key, job.tag)], job.k, seed)
                    in_flight[future] = job

        fill()
        while in_flight:
            done, _ = wait(in_flight, timeout=0.1, return_when=FIRST_COMPLETED)
            check_cancel(cancel)
            for future in done:
                job = in_flight.pop(future)
                on_done(job, *future.result())
            fill()
    except BrokenProcessPool as error:
        raise LearningError(
            f"a training worker process died ({error}); retry, or train with workers=1"
        ) from error
    finally:
        for future in in_flight:  # after an error or a cancel: drop what has not started
            future.cancel()


def sweep_gmms(
    datasets: Mapping[str, ArrayLike],
    k_range: Iterable[int],
    seed: int,
    *,
    min_std: Mapping[str, Sequence[float | None] | None] | None = None,
    patience: int | None = DEFAULT_PATIENCE,
    workers: int = 1,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
) -> dict[str, SweepResult]:
    """BIC sweeps for several datasets at once (see :func:`dresscapture.learning.fit_gmm`).

    Returns, per dataset key, the BIC-best mixture, its K, the BIC of every K tried and the
    mixture of every K tried (all in the data's units).
    """
    ks = candidate_ks(k_range)
    if patience is not None and patience < 1:
        raise LearningError(f"patience must be a positive integer or None, got {patience}")
    floors = min_std or {}
    scaled: dict[str, Scaled] = {key: scale_data(x, floors.get(key)) for key, x in datasets.items()}
    jobs = [Job(key, k) for k in ks for key in datasets]
    results: dict[str, dict[int, tuple[Mixture, float]]] = {key: {} for key in datasets}
    stops: dict[str, int] = {}  # key -> last K of its sweep, once decided
    finished = [0]

    def decide(key: str) -> None:
        bics = []
        for k in ks:
            if k not in results[key]:
                return
            bics.append(results[key][k][1])
            index = stop_index(bics, patience)
            if index is not None:
                stops[key] = ks[index]
                return

    def on_done(job: Job, mixture: Mixture, bic_z: float) -> None:
        results[job.key][job.k] = (mixture, bic_z + scaled[job.key].log_jacobian)
        if job.key not in stops:
            decide(job.key)
        finished[0] += 1
        if progress is not None:
            todo = sum(1 for j in jobs if j.k <= stops.get(j.key, ks[-1]))
            progress(f"{job.key} K={job.k}", min(1.0, finished[0] / todo))

    def skip(job: Job) -> bool:
        return job.k > stops.get(job.key, ks[-1])

    data = {(key, 0): s.z for key, s in scaled.items()}
    run_jobs(jobs, data, seed, on_done, skip=skip, workers=workers, cancel=cancel)
    out = {}
    for key in datasets:
        last = stops.get(key, ks[-1])
        tried = {k: v for k, v in sorted(results[key].items()) if k <= last}
        bic = {k: value for k, (_, value) in tried.items()}
        mixtures = {k: scaled[key].to_data_units(m) for k, (m, _) in tried.items()}
        chosen = min(bic, key=lambda k: (bic[k], k))
        out[key] = SweepResult(mixtures[chosen], chosen, bic, mixtures)
    if progress is not None:
        progress("BIC sweeps done", 1.0)
    return out


def fit_gmm(
    data: ArrayLike,
    k_range: Iterable[int] = range(1, 13),
    seed: int = 0,
    *,
    min_std: Sequence[float | None] | None = None,
    patience: int | None = DEFAULT_PATIENCE,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
) -> tuple[Mixture, dict[int, float]]:
    """Fit GMMs for each K in ``k_range`` and return the one with the lowest BIC.

    Parameters
    ----------
    data : array-like, shape (N, D)
        Samples, any units; must be finite and no column constant.
    k_range : iterable of int
        Candidate numbers of components, tried in increasing order.
    seed : int
        ``random_state`` of every fit; identical data and seed give identical results.
    min_std : sequence of float or None, length D, optional
        Per-column floor on the components' standard deviations (see the module docstring).
    patience : int or None
        Stop after this many consecutive K without a BIC improvement; ``None`` tries every K.
    progress : callable ``(message, fraction)``, optional
        Called after each K with the fraction of ``k_range`` done.
    cancel : threading.Event, optional
        Checked before each K; when set, :class:`TrainingCancelled` is raised.

    Returns
    -------
    mixture : Mixture
        The BIC-best model, in the units of ``data``.
    bic : dict[int, float]
        BIC of every K tried (in the units of ``data``), in increasing K.
    """
    result = sweep_gmms(
        {"gmm": data},
        k_range,
        seed,
        min_std={"gmm": min_std},
        patience=patience,
        workers=1,
        progress=progress,
        cancel=cancel,
    )["gmm"]
    return result.mixture, result.bic
