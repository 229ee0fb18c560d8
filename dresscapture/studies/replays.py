"""The tasks the studies share: train a policy on recorded demonstrations, replay it on the twin.

* :func:`train`: one policy of :mod:`dresscapture.studies.named_policies` trained on a subset of
  the demonstrations (its inputs), optionally with its held-out path error; the policy file is
  the task's blob, so a replay on any machine (a Ray node) needs nothing but its inputs.
* :func:`replay`: a fresh twin for one subject, posture and garment; arm 0 touches the
  keypoints, the policy generates the paths, the replay runs under its guards, and the
  effectiveness is measured (:func:`dresscapture.sim.trial.run_path_trial`).
"""

from __future__ import annotations

import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from dresscapture.learning.alternatives.holdout import rms, squared_path_errors
from dresscapture.learning.evaluation import interior_folds
from dresscapture.studies import demos as demo_plan
from dresscapture.studies.named_policies import MIN_DEMONSTRATIONS, load_policy
from dresscapture.studies.named_policies import train_policy as train_named
from dresscapture.studies.tasks import Task, TaskResult

#: Points generated per arm (as the Table I experiment generates them).
PATH_POINTS = 200


def train_task(
    policy: str, demos: list[Task], train_on: list[int], seed: int, *, held_out: bool
) -> Task:
    """The task that trains ``policy`` on ``demos[train_on]``."""
    return Task(
        "dresscapture.studies.replays:train",
        {"policy": policy, "train_on": train_on, "seed": seed, "held_out": held_out},
        needs=tuple(demos),
        label=f"train {policy} on {len(train_on)} demonstrations",
    )


def replay_task(training: Task, label: str, **params: Any) -> Task:
    """The task that replays ``training``'s policy; ``params``: ``psi_deg``, ``garment``,
    ``arms`` (``"dual"``/``"single"``), ``seed``, optionally ``subject`` (fields of
    :func:`dresscapture.studies.demos.subject_fields`; default the nominal subject)."""
    return Task("dresscapture.studies.replays:replay", params, needs=(training,), label=label)


def train(params: dict[str, Any], inputs: list[TaskResult]) -> tuple[dict[str, Any], bytes]:
    """Task: train one policy on a subset of the demonstrations, with its held-out error.

    The held-out error (``held_out``): with every demonstration, leave one out over those inside
    the others' elbow-angle range; on a subset, the error on the demonstrations left out.
    """
    demos = demo_plan.demonstrations(inputs)
    subset = [demos[i] for i in params["train_on"]]
    sweep = demo_plan.demonstrated_sweep(subset)
    start = time.perf_counter()
    policy = train_named(params["policy"], subset, seed=params["seed"])
    train_s = time.perf_counter() - start
    squared = []
    if params["held_out"] and len(subset) == len(demos):
        for fold in interior_folds([d.psi for d in demos]):
            others = [d for j, d in enumerate(demos) if j != fold]
            if len(others) < MIN_DEMONSTRATIONS[params["policy"]]:
                continue
            refit = train_named(params["policy"], others, seed=params["seed"])
            squared.append(squared_path_errors(refit, demos[fold], sweep))
    elif params["held_out"]:
        for j, demo in enumerate(demos):
            if j not in params["train_on"]:
                squared.append(squared_path_errors(policy, demo, sweep))
    with tempfile.TemporaryDirectory(prefix="dresscapture-study-") as tmp:
        blob = policy.save(Path(tmp) / "policy.npz").read_bytes()
    row = {
        "policy": params["policy"],
        "n_demos": len(subset),
        "held_out_rms_mm": 1e3 * rms(squared) if params["held_out"] else None,
        "train_s": train_s,
        "sweep": list(sweep),
    }
    return row, blob


def replay(params: dict[str, Any], inputs: list[TaskResult]) -> tuple[dict[str, Any], bytes]:
    """Task: replay the trained policy of ``inputs[0]`` on a fresh twin, and measure."""
    from dresscapture.learning.paths import PolicyWarning
    from dresscapture.sim.backend import SimConfig
    from dresscapture.sim.garment import GarmentSpec
    from dresscapture.sim.subject import SubjectArm
    from dresscapture.sim.trial import Keypoints, run_path_trial

    training = inputs[0]
    with tempfile.TemporaryDirectory(prefix="dresscapture-study-") as tmp:
        file = Path(tmp) / "policy.npz"
        file.write_bytes(training.blob)
        policy = load_policy(file)
    sweep = tuple(training.row["sweep"])
    single = params["arms"] == "single"
    timing: list[float] = []

    def generate(keypoints: Keypoints) -> tuple[np.ndarray, np.ndarray]:
        with warnings.catch_warnings():  # a posture outside the trained range is still run
            warnings.simplefilter("ignore", PolicyWarning)
            start = time.perf_counter()
            path = policy.generate(
                *keypoints.as_tuple(), n=PATH_POINTS, single_arm=single, phi_start=sweep[0],
                phi_end=sweep[1],
            )  # fmt: skip
            timing.append(time.perf_counter() - start)
        return np.asarray(path.positions), np.asarray(path.position_covariances)

    if "subject" in params:
        subject = demo_plan.make_subject(params["psi_deg"], params["subject"])
    else:
        subject = SubjectArm(psi=float(np.deg2rad(params["psi_deg"])))
    config = SimConfig(
        subject=subject, garment=GarmentSpec.named(params["garment"]), realtime=False,
        seed=params["seed"],
    )  # fmt: skip
    result = run_path_trial(config, generate, arms=(0,) if single else (0, 1), seed=params["seed"])
    row = {
        "effectiveness": float(result.outcome.effectiveness),
        "fell_off": bool(result.outcome.fell_off),
        "replay_end": result.replay.reason.value,
        "sides": [float(v) for v in result.outcome.sides],
        "generate_ms": 1e3 * timing[0],
    }
    return row, b""
