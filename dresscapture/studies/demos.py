"""The studies' demonstrations: the twin's expert, tight garment, both arms, as in the paper.

:func:`demo_tasks` plans one recording per elbow angle (the paper's eight, or an evenly spread
subset of them) on a given subject; :func:`record` is the task that records one
(:func:`dresscapture.sim.trial.record_expert_demo`) and :func:`demonstrations` turns the
results back into :class:`~dresscapture.learning.demonstration.Demonstration` s. The seed of each
recording depends on the study seed and the elbow angle only, so every study recorded with the
same seed and subject shares the same demonstrations (and the same cache entries).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from dresscapture.geometry import DressingFrame
from dresscapture.learning.demonstration import Demonstration
from dresscapture.sim.paper import PAPER_DEMO_PSI_DEG
from dresscapture.sim.subject import SubjectArm
from dresscapture.studies.tasks import Task, TaskResult, derive_seed

#: The garment the demonstrations are recorded on (the paper's: its tight shirt).
DEMO_GARMENT = "tight"


def demo_angles(count: int | None) -> tuple[float, ...]:
    """The paper's demonstration elbow angles, or ``count`` of them spread over its range."""
    if count is None or count >= len(PAPER_DEMO_PSI_DEG):
        return PAPER_DEMO_PSI_DEG
    index = sorted({round(i * 7 / (count - 1)) for i in range(count)})
    return tuple(PAPER_DEMO_PSI_DEG[i] for i in index)


def subject_fields(subject: SubjectArm) -> dict[str, Any]:
    """A subject's dimensions and shoulder pose as JSON (its elbow angle left out)."""
    fields = asdict(subject)
    fields.pop("psi")
    fields["shoulder"] = list(fields["shoulder"])
    return fields


def make_subject(psi_deg: float, fields: dict[str, Any]) -> SubjectArm:
    """The subject of :func:`subject_fields` at an elbow angle."""
    values = dict(fields)
    values["shoulder"] = tuple(values["shoulder"])
    return SubjectArm(psi=float(np.deg2rad(psi_deg)), **values)


def demo_tasks(seed: int, count: int | None, subject: SubjectArm | None = None) -> list[Task]:
    """One expert recording per elbow angle on ``subject`` (default: the twin's nominal one)."""
    fields = subject_fields(subject or SubjectArm(psi=float(np.deg2rad(135.0))))
    return [
        Task(
            "dresscapture.studies.demos:record",
            {
                "psi_deg": psi,
                "garment": DEMO_GARMENT,
                "subject": fields,
                "seed": derive_seed(seed, "demonstration", psi),
            },
            label=f"demonstration psi {psi:.1f} deg",
        )
        for psi in demo_angles(count)
    ]


def record(params: dict[str, Any], inputs: list[TaskResult]) -> tuple[dict[str, Any], bytes]:
    """Task: record one expert demonstration on a fresh twin."""
    from dresscapture.sim.backend import SimConfig
    from dresscapture.sim.garment import GarmentSpec
    from dresscapture.sim.trial import record_expert_demo

    subject = make_subject(params["psi_deg"], params["subject"])
    config = SimConfig(
        subject=subject, garment=GarmentSpec.named(params["garment"]), realtime=False,
        seed=params["seed"],
    )  # fmt: skip
    demo = record_expert_demo(
        config, seed=params["seed"], name=f"expert-psi{params['psi_deg']:.2f}"
    )
    buffer = io.BytesIO()
    np.savez(
        buffer, wrist=demo.keypoints.wrist, elbow=demo.keypoints.elbow,
        shoulder=demo.keypoints.shoulder, times=demo.times, arm1=demo.arm1, arm2=demo.arm2,
    )  # fmt: skip
    row = {
        "name": demo.name,
        "psi_deg": params["psi_deg"],
        "effectiveness": float(demo.outcome.effectiveness),
        "fell_off": bool(demo.outcome.fell_off),
    }
    return row, buffer.getvalue()


def demonstration(result: TaskResult) -> Demonstration:
    """A recorded demonstration back from its task result."""
    with np.load(io.BytesIO(result.blob), allow_pickle=False) as data:
        return Demonstration(
            wrist=data["wrist"], elbow=data["elbow"], shoulder=data["shoulder"],
            arm1=data["arm1"], arm2=data["arm2"], times=data["times"], name=result.row["name"],
        )  # fmt: skip


def demonstrations(results: Sequence[TaskResult]) -> list[Demonstration]:
    return [demonstration(r) for r in results]


def demonstrated_sweep(demos: Sequence[Demonstration]) -> tuple[float, float]:
    """Median azimuth of arm 1 at the start and at the end of the demonstrations, rad (as
    :func:`dresscapture.sim.evaluation.demonstrated_sweep` for the Table I experiment)."""
    starts, ends = [], []
    for d in demos:
        phi = DressingFrame.from_keypoints(d.wrist, d.elbow, d.shoulder).to_spherical(
            d.arm1[[0, -1]]
        )[:, 2]
        starts.append(phi[0])
        ends.append(phi[1])
    return float(np.median(starts)), float(np.median(ends))


def describe(results: Sequence[TaskResult], subject: SubjectArm | None = None) -> dict[str, Any]:
    """The demonstrations' facts for ``study.json`` and the report."""
    s = subject or SubjectArm(psi=float(np.deg2rad(135.0)))
    psis = [r.row["psi_deg"] for r in results]
    values = [r.row["effectiveness"] for r in results]
    return {
        "garment": DEMO_GARMENT,
        "arms": "dual",
        "source": "the twin's scripted expert",
        "subject": subject_fields(s),
        "psi_deg": psis,
        "effectiveness": values,
        "description": (
            f"{len(results)} expert demonstrations on the twin ({DEMO_GARMENT} garment, both "
            f"arms) at elbow angles {', '.join(f'{p:.1f}' for p in psis)} deg, on the nominal "
            f"subject (upper arm {s.upper_arm_length:.2f} m, forearm {s.forearm_length:.2f} m, "
            f"arm circumference {s.arm_circumference:.2f} m); their effectiveness "
            f"{', '.join(f'{100 * v:.0f}' for v in values)} %."
        ),
    }
