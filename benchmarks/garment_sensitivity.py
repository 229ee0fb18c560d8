"""How the twin's Table I pattern depends on its physical constants (a parameter study, not a
timing).

Run: ``MUJOCO_GL=osmesa .venv/bin/python benchmarks/garment_sensitivity.py [--quick]``

For each setting — the defaults of :mod:`dresscapture.sim.physical`, then one constant at a time:
fabric-on-skin friction 0.3 and 0.6, the knit's stiffness ×0.5 and ×2, the arms' force bound
×0.5 and ×2 — the scripted expert's pull (true keypoints, the default style, no replay guard)
runs with two grippers and with one, on the tight shirt and on the loose vest, at three elbow
angles. The table gives each condition's mean effectiveness and, for one gripper, the mean
progress of the pulled side and of the far side. README's sensitivity table comes from here.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from dresscapture.robots.base import Mode
from dresscapture.sim import physical
from dresscapture.sim.backend import SimBackend, SimConfig
from dresscapture.sim.control import ImpedanceGains
from dresscapture.sim.expert import DressingExpert, ExpertStyle, run_driver
from dresscapture.sim.garment import GarmentSpec
from dresscapture.sim.subject import SubjectArm
from dresscapture.sim.trial import Keypoints, grasp_garment, outcome

CONDITIONS = (("tight", (0, 1)), ("tight", (0,)), ("loose", (0, 1)), ("loose", (0,)))


@dataclasses.dataclass(frozen=True)
class Setting:
    label: str
    friction: float = physical.FABRIC_SKIN_FRICTION
    stiffness_scale: float = 1.0
    force_limit: float = physical.ARM_FORCE_LIMIT


def pull(
    setting: Setting, garment: str, psi_deg: float, arms: tuple[int, ...]
) -> tuple[float, float, float]:
    """(effectiveness, arm 0's side, arm 1's side) of one expert pull."""
    spec = GarmentSpec.named(garment)
    fabric = dataclasses.replace(
        spec.fabric,
        friction=setting.friction,
        tensile_stiffness=setting.stiffness_scale * spec.fabric.tensile_stiffness,
    )
    config = SimConfig(
        subject=SubjectArm(psi=float(np.deg2rad(psi_deg))),
        garment=dataclasses.replace(spec, fabric=fabric),
        realtime=False,
        gains=ImpedanceGains(force_limit=setting.force_limit),
    )
    with SimBackend(config) as robot:
        grasp_garment(robot, arms)
        run_driver(robot, DressingExpert(robot.subject_keypoints(), ExpertStyle(), arms=arms))
        robot.set_mode(Mode.HOLD)
        robot.run_for(0.5)
        result = outcome(robot, Keypoints(*robot.subject_keypoints()))
    return result.effectiveness, result.sides[0], result.sides[1]


def settings() -> list[Setting]:
    """The defaults, then each constant at both ends of its range."""
    f = physical.ARM_FORCE_LIMIT
    return [
        Setting("default"),
        Setting("friction 0.3", friction=0.3),
        Setting("friction 0.6", friction=0.6),
        Setting("stiffness x0.5", stiffness_scale=0.5),
        Setting("stiffness x2", stiffness_scale=2.0),
        Setting(f"force {0.5 * f:.1f} N", force_limit=0.5 * f),
        Setting(f"force {2 * f:.0f} N", force_limit=2 * f),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one elbow angle only")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    psis = (131.87,) if args.quick else (125.0, 135.0, 145.0)
    jobs = [
        (setting, name, psi, arms)
        for setting in settings()
        for name, arms in CONDITIONS
        for psi in psis
    ]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=context) as pool:
        futures = [pool.submit(pull, *job) for job in jobs]
        values = [f.result() for f in futures]
    print(f"elbow angles {', '.join(f'{p:.1f}' for p in psis)} deg; mean effectiveness %, and "
          "for one gripper (pulled side / far side) %")  # fmt: skip
    print(f"{'setting':<16} {'tight dual':>11} {'tight single':>22} {'loose dual':>11} "
          f"{'loose single':>22}")  # fmt: skip
    per_setting = len(CONDITIONS) * len(psis)
    for i in range(0, len(jobs), per_setting):
        cells = []
        for c, (_, arms) in enumerate(CONDITIONS):
            rows = np.array(values[i + c * len(psis) : i + (c + 1) * len(psis)])
            mean = 100 * rows.mean(axis=0)
            if len(arms) == 2:
                cells.append(f"{mean[0]:11.1f}")
            else:
                cells.append(f"{mean[0]:6.1f} ({mean[1]:5.1f} / {mean[2]:5.1f})")
        print(f"{jobs[i][0].label:<16} " + " ".join(cells))


if __name__ == "__main__":
    main()
