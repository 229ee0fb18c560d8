"""GMR speed: dresscapture's GMR against the ``gmr`` library, measured side by side.

Two cases, both on the policy's own three mixtures fitted with K = 10 to synthetic
demonstrations:

* a full bimanual path — 200 points through GMR1 (psi, phi1) -> (r1, theta1), GMR3
  (psi, phi1) -> phi2 and GMR2 (psi, phi2) -> (r2, theta2), chained as in generation; ours
  with the full predictive covariances, ``gmr``'s batch ``predict`` means only;
* one online update — a single query through the same three GMRs.

Targets (issue 2): path >= 20x faster and < 0.5 ms; single query >= 50x faster and < 50 us.
Times are the best of interleaved repetitions (the cost without other processes' interference;
medians are printed too); the ratio is what carries across machines. Both sides run with one
BLAS thread: on these small arrays more threads only add overhead, and the timing of the
reference becomes erratic on a busy machine.

    $ python benchmarks/bench_gmr.py
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from dresscapture.geometry import DressingFrame
from dresscapture.policy import BimanualPolicy
from dresscapture.synthetic import seated_arm, synthetic_demonstrations


def trained_policy(k: int = 10) -> BimanualPolicy:
    """The policy trained on the paper's eight synthetic postures with K fixed for all GMMs."""
    return BimanualPolicy.train(synthetic_demonstrations(seed=0), k_range=[k], seed=0)


def best_times(
    cases: dict[str, Callable[[], object]], repeats: int, inner: int
) -> dict[str, tuple[float, float]]:
    """(best, median) seconds per call of each case, interleaving the cases repeat by repeat."""
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for case in cases.values():
        case()  # warm-up
    for _ in range(repeats):
        for name, case in cases.items():
            start = time.perf_counter()
            for _ in range(inner):
                case()
            samples[name].append((time.perf_counter() - start) / inner)
    return {name: (min(v), statistics.median(v)) for name, v in samples.items()}


def main() -> None:
    import gmr as gmr_lib

    policy = trained_policy()
    ours = policy.gmrs
    models = {name: gmr.mixture for name, gmr in ours.items()}
    theirs = {
        name: gmr_lib.GMM(
            n_components=m.n_components, priors=m.weights, means=m.means, covariances=m.covariances
        )
        for name, m in models.items()
    }
    keypoints = seated_arm(np.deg2rad(134.0))
    psi = DressingFrame.from_keypoints(*keypoints).psi

    def path_ours(x: np.ndarray) -> tuple[np.ndarray, ...]:
        m1, c1 = ours["gmm1"].predict(x)
        m3, c3 = ours["gmm3"].predict(x)
        m2, c2 = ours["gmm2"].predict(np.column_stack([x[:, 0], m3[:, 0]]))
        return m1, c1, m3, c3, m2, c2

    def path_theirs(x: np.ndarray) -> tuple[np.ndarray, ...]:
        m1 = theirs["gmm1"].predict(np.array([0, 1]), x)
        m3 = theirs["gmm3"].predict(np.array([0, 1]), x)
        m2 = theirs["gmm2"].predict(np.array([0, 1]), np.column_stack([x[:, 0], m3[:, 0]]))
        return m1, m3, m2

    batch = np.column_stack([np.full(200, psi), np.linspace(np.pi / 2, -np.pi / 2, 200)])
    single = batch[57:58].copy()
    for x in (batch, single):  # same answers before timing anything
        a, b = path_ours(x), path_theirs(x)
        for mine, ref in zip((a[0], a[2], a[4]), b, strict=True):
            assert np.allclose(mine, ref, rtol=0, atol=1e-9), np.abs(mine - ref).max()

    path = best_times(
        {"ours": lambda: path_ours(batch), "gmr": lambda: path_theirs(batch)}, repeats=30, inner=5
    )
    step = policy.query(psi, float(single[0, 1]))
    assert np.allclose(step.arm2[:2], path_ours(single)[4][0], rtol=0, atol=1e-12)
    one = best_times(
        {
            "ours": lambda: path_ours(single),
            "query": lambda: policy.query(psi, -0.3),
            "gmr": lambda: path_theirs(single),
        },
        repeats=30,
        inner=40,
    )
    generate = best_times({"generate": lambda: policy.generate(*keypoints)}, repeats=9, inner=3)
    k = {name: m.n_components for name, m in models.items()}
    print(f"mixtures: K = {k}; times: best (median) of interleaved repeats")
    print(
        f"full bimanual path, 200 points, 3 chained GMRs: ours {path['ours'][0] * 1e3:.3f} ms "
        f"({path['ours'][1] * 1e3:.3f}) with covariances, gmr {path['gmr'][0] * 1e3:.2f} ms "
        f"({path['gmr'][1] * 1e3:.2f}) means only -> {path['gmr'][0] / path['ours'][0]:.0f}x "
        f"({path['gmr'][1] / path['ours'][1]:.0f}x)  [target >= 20x and < 0.5 ms]"
    )
    print(
        f"single query through the 3 GMRs: BimanualPolicy.query {one['query'][0] * 1e6:.1f} us "
        f"({one['query'][1] * 1e6:.1f}), GMR.predict x3 {one['ours'][0] * 1e6:.1f} us "
        f"({one['ours'][1] * 1e6:.1f}), gmr {one['gmr'][0] * 1e6:.0f} us "
        f"({one['gmr'][1] * 1e6:.0f}) -> {one['gmr'][0] / one['query'][0]:.0f}x / "
        f"{one['gmr'][0] / one['ours'][0]:.0f}x  [target >= 50x and < 50 us]"
    )
    print(
        "(whole BimanualPolicy.generate, 200 points, both arms, world positions and "
        f"covariances: {generate['generate'][0] * 1e3:.2f} ms)"
    )


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        main()
