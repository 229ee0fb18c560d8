"""``dresscapture demo-synthetic``: the method on synthetic demonstrations, headless.

Generates the paper's eight bimanual demonstrations (elbow angles 120.94 ... 147.80 deg) with
the synthetic operator, trains the three-GMM policy (BIC sweep and held-out error per K),
generates both arms' paths for a new posture, and writes the policy file and an overview PNG.

Example::

    $ dresscapture demo-synthetic --out out/synthetic
    $ dresscapture demo-synthetic --out /tmp/demo --seed 3 --psi 141 --k-max 8
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``demo-synthetic`` command."""
    parser = subparsers.add_parser(
        "demo-synthetic",
        help="train and run the policy on synthetic demonstrations (headless)",
        description=__doc__.split("\n\n")[1],
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--seed", type=int, default=0, help="seed of demonstrations and fits")
    parser.add_argument(
        "--psi", type=float, default=134.0, help="elbow angle of the new posture, degrees"
    )
    parser.add_argument("--k-max", type=int, default=12, help="largest K of the BIC sweep")
    parser.add_argument(
        "--no-held-out",
        action="store_true",
        help="skip the leave-one-demonstration-out error per K (faster)",
    )
    parser.add_argument("--workers", type=int, default=1, help="worker processes for the GMM fits")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the pipeline; returns the exit status."""
    from tqdm import tqdm

    from dresscapture.errors import DresscaptureError
    from dresscapture.plotting import save_png, training_figure
    from dresscapture.policy import BimanualPolicy, PolicyWarning
    from dresscapture.synthetic import PAPER_ELBOW_ANGLES_DEG, seated_arm, synthetic_demonstrations

    if args.k_max < 1:
        raise DresscaptureError(f"--k-max must be at least 1, got {args.k_max}")
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DresscaptureError(f"cannot create the output directory {out}: {error}") from error
    demos = synthetic_demonstrations(PAPER_ELBOW_ANGLES_DEG, seed=args.seed)
    samples = sum(d.n_samples for d in demos)
    print(f"generated {len(demos)} synthetic demonstrations ({samples} samples)")

    start = time.perf_counter()
    with tqdm(total=1000, desc="training", unit="‰", file=sys.stderr, leave=False) as bar:

        def progress(message: str, fraction: float) -> None:
            bar.set_postfix_str(message, refresh=False)
            bar.update(max(0, round(1000 * fraction) - bar.n))

        policy = BimanualPolicy.train(
            demos,
            k_range=range(1, args.k_max + 1),
            seed=args.seed,
            held_out=not args.no_held_out,
            workers=args.workers,
            progress=progress,
        )
    elapsed = time.perf_counter() - start
    print(f"trained in {elapsed:.1f} s")
    print(policy.report.summary())

    keypoints = seated_arm(np.deg2rad(args.psi), rng=np.random.default_rng(args.seed + 1000))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PolicyWarning)  # printed below, once
        path = policy.generate(*keypoints, n=200)
    for warning in path.warnings:
        print(f"warning: {warning}")
    spread = np.sqrt(np.trace(path.position_covariances, axis1=2, axis2=3))
    print(
        f"generated both arms' paths for psi = {np.rad2deg(path.psi):.1f} deg: "
        f"{path.positions.shape[1]} points each, median position sigma "
        f"{1000 * np.median(spread[0]):.1f} mm (arm 1) / {1000 * np.median(spread[1]):.1f} mm "
        "(arm 2)"
    )
    policy_file = policy.save(out / "policy.npz")
    np.savez(
        out / "path.npz",
        positions=path.positions,
        position_covariances=path.position_covariances,
        spherical=path.spherical,
        phi1=path.phi1,
        keypoints=np.stack(keypoints),
    )
    figure_file = save_png(training_figure(demos, policy.report, path), out / "synthetic.png")
    print(f"policy: {policy_file}")
    print(f"path:   {out / 'path.npz'}")
    print(f"figure: {figure_file}")
    return 0
