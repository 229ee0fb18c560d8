"""``dresscapture evaluate``: the paper's Table I experiment on the MuJoCo twin.

Records expert demonstrations on the tight garment at the paper's eight elbow angles, trains the
bimanual policy, replays it under the four conditions (tight/loose garment × dual/single arm) on
new postures (or the paper's own, ``--paper-postures``) and measures the dressing effectiveness
and each side's progress. Runs headless, faster than real time.

Example::

    $ dresscapture evaluate --out out/evaluation              # 12/12/8/8 trials, ~15–30 min
    $ dresscapture evaluate --out out/paper --paper-postures  # Table I's own elbow angles
    $ dresscapture evaluate --out out/paper150 --paper-postures --force-limit 150
    $ dresscapture evaluate --out out/quick --trials 2 --seed 3

Writes ``DIR/evaluation.json`` (a list of trials: ``garment``, ``arms``, ``psi_deg``,
``effectiveness`` and ``sides`` — arm 1's side, arm 2's side — as fractions, ``force_limit_n``,
...), ``DIR/evaluation.png`` and ``DIR/table.txt`` (each cell beside the paper's).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``evaluate`` command."""
    parser = subparsers.add_parser(
        "evaluate",
        help="run the paper's Table I on the MuJoCo twin",
        description=__doc__.split("\n\n")[1],
    )
    parser.add_argument("--out", type=Path, required=True, help="directory for the results")
    parser.add_argument(
        "--trials", type=int, default=None, help="trials per condition (default: 12/12/8/8)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the whole experiment")
    parser.add_argument(
        "--demos",
        type=int,
        default=None,
        help="use only the first N of the paper's eight demonstration postures",
    )
    parser.add_argument(
        "--paper-postures",
        action="store_true",
        help="run each condition at the paper's own elbow angles (Table I), not drawn ones",
    )
    parser.add_argument(
        "--force-limit",
        type=float,
        default=None,
        metavar="NEWTONS",
        help="the arms' force bound for the whole run (default: 75 N, half ISO/TS 15066's "
        "150 N for the upper arm)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="simulations run side by side (default: 2, or 1 on a single core)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the evaluation, print the table, write the files."""
    from tqdm import tqdm

    from dresscapture.errors import DresscaptureError
    from dresscapture.sim.evaluation import format_table, run_evaluation, write_outputs
    from dresscapture.sim.paper import PAPER_DEMO_PSI_DEG
    from dresscapture.sim.physical import ARM_FORCE_LIMIT

    demos: tuple[float, ...] = PAPER_DEMO_PSI_DEG
    if args.demos is not None:
        if not 3 <= args.demos <= len(PAPER_DEMO_PSI_DEG):
            raise DresscaptureError(f"--demos must lie in 3..{len(PAPER_DEMO_PSI_DEG)}")
        # Spread the subset over the paper's range rather than taking the lowest angles.
        index = sorted({round(i * 7 / (args.demos - 1)) for i in range(args.demos)})
        demos = tuple(PAPER_DEMO_PSI_DEG[i] for i in index)
    with tqdm(total=100, unit="%", bar_format="{l_bar}{bar}| {elapsed}", leave=False) as bar:

        def progress(message: str, fraction: float) -> None:
            bar.set_description(message[:60])
            bar.n = round(100 * fraction)
            bar.refresh()

        evaluation = run_evaluation(
            trials=args.trials,
            seed=args.seed,
            demo_psi_deg=demos,
            workers=args.workers,
            progress=progress,
            paper_postures=args.paper_postures,
            force_limit=ARM_FORCE_LIMIT if args.force_limit is None else args.force_limit,
        )
    paths = write_outputs(evaluation, args.out)
    print(format_table(evaluation))
    print(f"\nwrote {paths['json']}, {paths['figure']} and {paths['table']}")
    return 0
