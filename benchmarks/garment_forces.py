"""Where a gripper's pull on the garment goes: the force balance of the armscye on the twin.

Run: ``.venv/bin/python -m benchmarks.garment_forces [--garment tight] [--arms 0] [--psi 131.87]``

Runs the scripted expert's pull (true keypoints, no replay guard) on the twin core with the
given grippers, printing every half second of simulated time each side's progress (as the
effectiveness is measured), the armscye's mean hoop tension and strain, the grippers' pull on
the cloth and the total normal force of the cloth's contacts. At the end, with the arms
holding, it splits the balance along the upper arm's axis: the grippers' pull on the cloth,
and what the subject's surfaces push back with — by surface, above and below the elbow, the
part carried by the contacts' normal forces (a surface facing the pull: geometry) and the part
carried by friction. Springs and points inside the cloth cancel out of this sum; what is left
over is the cloth's weight and inertia. Last, the pull along that axis of the springs joining
each side of the armscye to the next ring (the sleeve holding a side back).

This is a diagnostic of the twin's mechanism (docs/twin.md, the paper's Table I), not a
timed benchmark.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import mujoco
import numpy as np

from benchmarks.bench_sim import grasped_twin
from dresscapture.metrics import dressing_effectiveness
from dresscapture.sim.backend import SimConfig
from dresscapture.sim.expert import DressingExpert, ExpertStyle
from dresscapture.sim.garment import GarmentSpec
from dresscapture.sim.scene import TIMESTEP
from dresscapture.sim.subject import SubjectArm
from dresscapture.sim.twin import Twin

#: Simulated seconds between two printed lines.
PRINT_PERIOD = 0.5
#: Simulated seconds of holding after the pull, before the balance.
SETTLE = 0.5


def spring_tensions(twin: Twin, springs: np.ndarray | slice) -> np.ndarray:
    """Tension of the garment's springs ``springs`` (indices from its first spring), N: they act
    in tension only. The armscye's hoop edges come first, then the other rings' hoops, then
    the links between rings, the armscye's first."""
    model, data = twin.model, twin.data
    first = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "garment_spring0")
    ids = np.arange(model.ntendon)[first:][springs]
    stretch = data.ten_length[ids] - model.tendon_lengthspring[ids, 1]
    return np.asarray(model.tendon_stiffness[ids] * np.maximum(stretch, 0.0))


def hoop_tensions(twin: Twin, spec: GarmentSpec) -> np.ndarray:
    """Tension of each armscye hoop edge, N."""
    return spring_tensions(twin, slice(0, spec.ring_points))


def side_links(twin: Twin, spec: GarmentSpec, side: np.ndarray, axis: np.ndarray) -> float:
    """The pull along ``axis`` of the springs joining the armscye points ``side`` to the next
    ring (the sleeve or the vest's body), N (negative: holding them back from the shoulder)."""
    n = spec.ring_points
    tension = spring_tensions(twin, spec.rings * n + side)
    points = twin.cloth_points()
    towards = points[side + n] - points[side]
    towards /= np.linalg.norm(towards, axis=1, keepdims=True)
    return float(tension @ (towards @ axis))


def grip_force(twin: Twin, arms: tuple[int, ...]) -> np.ndarray:
    """The grippers' summed force on the cloth, world frame, N (their hold constraints)."""
    data = twin.data
    total = np.zeros(3)
    for arm in arms:
        rows = np.flatnonzero(
            (data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
            & (data.efc_id == twin.scene.hold[arm])
        )
        # A connect constraint's three rows: its force in world axes, here on the cloth point
        # (the balance below closes to the cloth's weight with this sign).
        total += data.efc_force[rows]
    return total


def contact_balance(twin: Twin, elbow: np.ndarray, axis: np.ndarray) -> dict:
    """Per (surface, above/below the elbow): the subject's push on the cloth along ``axis``
    through normal forces and through friction, the normal force, and the contacts' count."""
    model, data = twin.model, twin.data
    parts: dict[tuple[str, str], np.ndarray] = defaultdict(lambda: np.zeros(4))
    wrench = np.zeros(6)
    for i in range(data.ncon):
        contact = data.contact[i]
        mujoco.mj_contactForce(model, data, i, wrench)
        frame = contact.frame.reshape(3, 3)  # rows: normal (geom 0 -> geom 1), two tangents
        geom = contact.geom[0] if contact.geom[0] >= 0 else contact.geom[1]
        surface = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom) or str(geom)
        where = "above" if (contact.pos - elbow) @ axis > 0 else "below"
        part = parts[(surface, where)]
        # mj_contactForce gives the force geom 0 (the subject: the cloth's flex is geom -1,
        # listed second) exerts on geom 1, in the contact frame.
        part[0] += wrench[0] * (frame[0] @ axis)
        part[1] += (wrench[1:3] @ frame[1:3]) @ axis
        part[2] += wrench[0]
        part[3] += 1
    return dict(parts)


def run(garment: str, arms: tuple[int, ...], psi_deg: float) -> None:
    spec = GarmentSpec.named(garment)
    config = SimConfig(subject=SubjectArm(psi=float(np.deg2rad(psi_deg))), garment=spec)
    twin = grasped_twin(config, arms)
    wrist, elbow, shoulder = (np.asarray(p) for p in config.subject.keypoints())
    axis = shoulder - elbow
    axis /= np.linalg.norm(axis)
    sides = [spec.side(k) for k in (0, 1)]
    rest = float(spec.armscye_circumference)

    def report(time: float) -> None:
        armscye = twin.armscye()
        progress = [dressing_effectiveness(armscye[s], elbow, shoulder) for s in sides]
        tension = hoop_tensions(twin, spec)
        circumference = float(np.sum(np.linalg.norm(armscye - np.roll(armscye, -1, 0), axis=1)))
        pull = grip_force(twin, arms)
        normal = sum(v[2] for v in contact_balance(twin, elbow, axis).values())
        print(
            f"t {time:5.1f} s  sides {100 * progress[0]:6.1f} / {100 * progress[1]:6.1f} %  "
            f"hoop tension {tension.mean():5.1f} N (strain {100 * (circumference / rest - 1):5.1f} "
            f"%)  grip pull {np.linalg.norm(pull):5.1f} N  contacts' normal {normal:6.1f} N"
        )

    expert = DressingExpert((wrist, elbow, shoulder), ExpertStyle(), arms=arms)
    state = twin.step()
    next_print = state.time
    while (targets := expert.step(state)) is not None:
        for arm, target in targets.items():
            twin.set_target(arm, target)
        state = twin.step()
        if state.time >= next_print:
            report(state.time)
            next_print += PRINT_PERIOD
    for arm in arms:
        twin.hold_pose(arm)
    for _ in range(round(SETTLE / TIMESTEP)):
        state = twin.step()
    report(state.time)

    pull = grip_force(twin, arms) @ axis
    parts = contact_balance(twin, elbow, axis)
    print("\nalong the upper arm's axis, with the arms holding (+: towards the shoulder):")
    print(f"  grippers' pull on the cloth               {pull:7.1f} N")
    total = pull
    for (surface, where), (normal, friction, pressed, count) in sorted(parts.items()):
        total += normal + friction
        print(
            f"  {surface:10s} {where} the elbow: normal {normal:7.1f} N, friction {friction:7.1f} "
            f"N  ({count:.0f} contacts, {pressed:.1f} N pressed)"
        )
    print(f"  left over (the cloth's weight and inertia) {total:7.1f} N")
    if spec.rings > 1:
        pulls = [side_links(twin, spec, s, axis) for s in sides]
        print(
            f"inside the cloth, the next ring's pull on arm 1's side {pulls[0]:.1f} N, on arm 2's "
            f"side {pulls[1]:.1f} N"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--garment", choices=("tight", "loose"), default="tight")
    parser.add_argument("--arms", default="0", help="the grippers that pull: 0, 1 or 01")
    parser.add_argument("--psi", type=float, default=131.87, help="elbow angle, degrees")
    args = parser.parse_args()
    arms = tuple(sorted({int(a) for a in args.arms}))
    print(f"{args.garment} garment, arms {arms}, psi {args.psi} deg, the expert's pull")
    run(args.garment, arms, args.psi)


if __name__ == "__main__":
    main()
