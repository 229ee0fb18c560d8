"""How the twin's finding depends on the garment's parameters (a parameter study, not a timing).

Run: ``MUJOCO_GL=osmesa .venv/bin/python benchmarks/garment_sensitivity.py [--quick]``

For each setting, the scripted expert's pull (true keypoints, the default style) is run with two
grippers and with one, on the tight and the loose garment, at two elbow angles; the table gives
the dressing effectiveness of each. The README's sensitivity table comes from this script.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from dresscapture.robots.base import Mode
from dresscapture.robots.sim import SimBackend, SimConfig
from dresscapture.sim.expert import DressingExpert, ExpertStyle, run_driver
from dresscapture.sim.garment import GarmentSpec
from dresscapture.sim.subject import SubjectArm
from dresscapture.sim.trial import Keypoints, grasp_garment, outcome

CONDITIONS = (("tight", (0, 1)), ("tight", (0,)), ("loose", (0, 1)), ("loose", (0,)))


def pull(garment: GarmentSpec, psi_deg: float, arms: tuple[int, ...]) -> float:
    """Effectiveness of one expert pull with ``arms`` holding ``garment``."""
    config = SimConfig(
        subject=SubjectArm(psi=float(np.deg2rad(psi_deg))),
        garment=garment,
        realtime=False,
    )
    with SimBackend(config) as robot:
        grasp_garment(robot, arms)
        run_driver(robot, DressingExpert(robot.subject_keypoints(), ExpertStyle(), arms=arms))
        robot.set_mode(Mode.HOLD)
        robot.run_for(0.5)
        return outcome(robot, Keypoints(*robot.subject_keypoints())).effectiveness


def _job(name: str, change: dict[str, float], psi: float, arms: tuple[int, ...]) -> float:
    return pull(dataclasses.replace(GarmentSpec.named(name), **change), psi, arms)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one elbow angle only")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    psis = (131.87,) if args.quick else (125.0, 145.0)
    settings: list[tuple[str, dict[str, float]]] = [("default", {})]
    settings += [(f"friction {mu}", {"friction": mu}) for mu in (0.3, 0.6)]
    settings += [(f"sleeve {length} m", {"sleeve_length": length}) for length in (0.1, 0.3)]
    jobs = [
        (label, change, psi, name, arms)
        for label, change in settings
        for psi in psis
        for name, arms in CONDITIONS
    ]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=context) as pool:
        futures = [
            pool.submit(_job, name, change, psi, arms) for _, change, psi, name, arms in jobs
        ]
        values = [f.result() for f in futures]
    print(f"{'setting':<18} {'psi':>6}  tight dual  tight single  loose dual  loose single")
    for i in range(0, len(jobs), len(CONDITIONS)):
        label, _, psi, _, _ = jobs[i]
        row = "  ".join(f"{100 * v:9.0f} %" for v in values[i : i + len(CONDITIONS)])
        print(f"{label:<18} {psi:6.1f}  {row}")


if __name__ == "__main__":
    main()
