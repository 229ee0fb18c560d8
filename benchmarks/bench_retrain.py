"""Retrain speed: LOWESS plus the three BIC sweeps (K = 1..12) on the paper's 8 demonstrations.

Measured side by side in one run:

* ``dresscapture``: :meth:`BimanualPolicy.train` end to end — checks, LOWESS with ``delta`` and
  resampling to 100 rows per demonstration evenly in azimuth, three early-stopping BIC sweeps
  with one BLAS thread — in the calling process, and with 2 worker processes (started before
  timing, as the app does at start-up);
* the plain approach the issue measured: every series LOWESS-smoothed with statsmodels'
  defaults on the demonstrations subsampled to 400 samples each, and three full scikit-learn
  sweeps K = 1..12 with default settings on all those rows (3200 x 4, 3200 x 4, 3200 x 3).

Target (issue 2): under 1 s end to end. Demonstration synthesis and imports are not timed. The
in-process retrain's CPU time is printed too: on a machine shared with other jobs it is what the
wall time would be without them.

    $ python benchmarks/bench_retrain.py
"""

from __future__ import annotations

import statistics
import time
import warnings

import numpy as np

from dresscapture.learning.sweep import warm_up
from dresscapture.policy import BimanualPolicy
from dresscapture.synthetic import synthetic_demonstrations


def plain_retrain(demos: list) -> None:
    """The straightforward pipeline: LOWESS everything, full sklearn sweeps on every sample."""
    from sklearn.mixture import GaussianMixture
    from statsmodels.nonparametric.smoothers_lowess import lowess

    tables: dict[str, list[np.ndarray]] = {"gmm1": [], "gmm2": [], "gmm3": []}
    for demo in demos:
        step = max(1, demo.n_samples // 400)
        sph1, sph2 = (s[::step][:400] for s in demo.spherical())
        psi = np.full(len(sph1), demo.psi)

        def smooth(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return np.asarray(lowess(y, x, frac=0.1, return_sorted=False))

        r1, t1 = smooth(sph1[:, 2], sph1[:, 0]), smooth(sph1[:, 2], sph1[:, 1])
        r2, t2 = smooth(sph2[:, 2], sph2[:, 0]), smooth(sph2[:, 2], sph2[:, 1])
        p2 = smooth(sph1[:, 2], sph2[:, 2])
        tables["gmm1"].append(np.column_stack([psi, sph1[:, 2], r1, t1]))
        tables["gmm2"].append(np.column_stack([psi, sph2[:, 2], r2, t2]))
        tables["gmm3"].append(np.column_stack([psi, sph1[:, 2], p2]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for rows in tables.values():
            data = np.vstack(rows)
            bics = [
                GaussianMixture(k, covariance_type="full", random_state=0).fit(data).bic(data)
                for k in range(1, 13)
            ]
            int(np.argmin(bics))


def timed(function, repeats: int, clock=time.perf_counter) -> list[float]:
    out = []
    for _ in range(repeats):
        start = clock()
        function()
        out.append(clock() - start)
    return out


def main() -> None:
    demos = synthetic_demonstrations(seed=0)
    start = time.perf_counter()
    warm_up(2)
    startup = time.perf_counter() - start
    BimanualPolicy.train(demos)  # imports and first-call costs out of the way

    serial = timed(lambda: BimanualPolicy.train(demos), repeats=7)
    # CPU time of this process: what the wall time is on an otherwise idle machine.
    cpu = timed(lambda: BimanualPolicy.train(demos), repeats=5, clock=time.process_time)
    parallel = timed(lambda: BimanualPolicy.train(demos, workers=2), repeats=7)
    plain = timed(lambda: plain_retrain(demos), repeats=2)
    held = timed(lambda: BimanualPolicy.train(demos, held_out=True, workers=2), repeats=1)

    policy = BimanualPolicy.train(demos)
    ks = {m.name: (m.chosen_k, len(m.bic)) for m in policy.report.models}
    med = {name: statistics.median(v) for name, v in
           (("serial", serial), ("parallel", parallel), ("plain", plain))}  # fmt: skip
    print(f"chosen K (and K tried before the BIC sweep stopped): {ks}")
    print(
        f"retrain, in-process: median {med['serial'] * 1e3:.0f} ms "
        f"(min {min(serial) * 1e3:.0f}, max {max(serial) * 1e3:.0f}); CPU time median "
        f"{statistics.median(cpu) * 1e3:.0f} ms  [target < 1 s]"
    )
    print(
        f"retrain, 2 worker processes: median {med['parallel'] * 1e3:.0f} ms "
        f"(min {min(parallel) * 1e3:.0f}, max {max(parallel) * 1e3:.0f}); "
        f"starting the workers once: {startup:.1f} s"
    )
    print(
        f"plain approach (statsmodels defaults, full sklearn sweeps on 3200 rows): "
        f"median {med['plain']:.2f} s -> {med['plain'] / med['serial']:.1f}x slower "
        f"than in-process, {med['plain'] / med['parallel']:.1f}x slower than 2 workers"
    )
    print(f"(with the leave-one-out error per K for the report, 2 workers: {held[0]:.1f} s)")


if __name__ == "__main__":
    main()
