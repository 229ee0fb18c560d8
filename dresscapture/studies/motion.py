"""Study ``motion``: the person's arm moves while being dressed; the static plan against online
re-planning.

Each trial dresses the tight garment with both arms on a twin whose subject moves once the
dressing starts (:mod:`dresscapture.studies.movement`): an elbow drift of ±5, ±10, ±15 deg over
the sweep, a shoulder shift of 2, 3.5 and 5 cm, a tremor of 4 Hz/2 mm, 5 Hz/3.5 mm and 6 Hz/5 mm,
or no motion. Three strategies follow the paper's GMR policy
(:class:`dresscapture.replanning.PlanFollower`, the same execution for all three):

* ``static``: the paper's plan, in the frame of the keypoints touched before the motion;
* ``replan``: the frame and ψ re-estimated from the tracked keypoints and the GMRs re-queried at
  every control cycle (2 ms);
* ``replan-10hz``: the same every 0.1 s.

Keypoints are tracked by :class:`dresscapture.replanning.TruePoseSource`: the subject's true
pose, with a latency and noise (none by default). Where re-planning breaks down: the same
±10 deg drift tracked with 0.1, 0.25, 0.5 and 1 s of latency; then, past those ranges, shifts
of 8 and 12 cm, a 10 mm tremor, the 5 mm tremor tracked 0.1 s late and the drift tracked 2 and
4 s late. Effectiveness is measured
against the subject's true pose at the end; ``max_tracking_error_mm`` is the largest distance of
either gripper from where the policy would put it in the subject's true frame at that instant.

``--trials N`` runs the first N cells (the +10 and -10 deg drifts first), each at
:data:`POSTURES_PER_CELL` posture (ψ drawn per cell in 125–145 deg, so a 15 deg drift stays in
the twin's 110–160 deg).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dresscapture.studies import demos as demo_plan
from dresscapture.studies.figures import motion_figures
from dresscapture.studies.replays import train_task
from dresscapture.studies.runner import Findings, StudyOptions
from dresscapture.studies.tasks import Task, TaskResult, derive_seed

STRATEGIES: dict[str, float | None] = {"static": None, "replan": 0.0, "replan-10hz": 0.1}
#: Cells ``(motion, amplitude, frequency_hz, latency_s)`` in run order.
CELLS: tuple[tuple[str, float, float, float], ...] = (
    ("drift", 10.0, 0.0, 0.0),
    ("drift", -10.0, 0.0, 0.0),
    ("none", 0.0, 0.0, 0.0),
    ("drift", 5.0, 0.0, 0.0),
    ("drift", -5.0, 0.0, 0.0),
    ("drift", 15.0, 0.0, 0.0),
    ("drift", -15.0, 0.0, 0.0),
    ("shift", 0.02, 0.0, 0.0),
    ("shift", 0.035, 0.0, 0.0),
    ("shift", 0.05, 0.0, 0.0),
    ("tremor", 0.002, 4.0, 0.0),
    ("tremor", 0.0035, 5.0, 0.0),
    ("tremor", 0.005, 6.0, 0.0),
    ("drift", 10.0, 0.0, 0.1),
    ("drift", 10.0, 0.0, 0.25),
    ("drift", 10.0, 0.0, 0.5),
    ("drift", 10.0, 0.0, 1.0),
    # Beyond the ranges above, to find where re-planning breaks down: larger shifts and
    # tremor, tremor tracked late (0.1 s is 0.6 of a 6 Hz period), longer latencies.
    ("shift", 0.08, 0.0, 0.0),
    ("shift", 0.12, 0.0, 0.0),
    ("tremor", 0.01, 6.0, 0.0),
    ("tremor", 0.005, 6.0, 0.1),
    ("drift", 10.0, 0.0, 2.0),
    ("drift", 10.0, 0.0, 4.0),
)
#: Postures per cell (the same for every strategy of the cell: the comparison is paired).
POSTURES_PER_CELL = 1
#: Base elbow angles, deg: a 15 deg drift stays inside the twin's range.
BASE_PSI_DEG = (125.0, 145.0)


class MotionStudy:
    name = "motion"
    title = "Dressing a moving arm: the static plan against online re-planning"

    def plan(self, options: StudyOptions) -> list[Task]:
        demos = demo_plan.demo_tasks(options.seed, options.demos)
        training = train_task("gmr", demos, list(range(len(demos))), options.seed, held_out=False)
        tasks = []
        for cell in CELLS[: options.trials] if options.trials else CELLS:
            motion, amplitude, frequency, latency = cell
            for j in range(POSTURES_PER_CELL):
                rng = np.random.default_rng(derive_seed(options.seed, "motion posture", cell, j))
                psi = round(float(rng.uniform(*BASE_PSI_DEG)), 2)
                seed = derive_seed(options.seed, "motion trial", cell, j)
                for strategy in STRATEGIES:
                    if latency > 0 and strategy == "static":
                        continue  # the static plan never reads the tracker
                    tasks.append(
                        Task(
                            "dresscapture.studies.motion:trial",
                            {
                                "motion": motion,
                                "amplitude": amplitude,
                                "frequency_hz": frequency,
                                "latency_s": latency,
                                "noise_m": 0.0,
                                "strategy": strategy,
                                "psi_deg": psi,
                                "seed": seed,
                            },
                            needs=(training,),
                            label=f"{motion} {amplitude:g} {strategy} latency {latency:g} s",
                        )
                    )
        return tasks

    def summarise(
        self, options: StudyOptions, results: Mapping[str, TaskResult], tasks: list[Task]
    ) -> Findings:
        demo_results = [results[t.key] for t in demo_plan.demo_tasks(options.seed, options.demos)]
        rows = []
        for task in tasks:
            if not task.fn.endswith(":trial"):
                continue
            p, row = task.params, results[task.key].row
            rows.append({
                "motion": p["motion"],
                "amplitude": p["amplitude"],
                "frequency_hz": p["frequency_hz"],
                "strategy": p["strategy"],
                "latency_s": p["latency_s"],
                "psi_deg": p["psi_deg"],
                "effectiveness": row["effectiveness"],
                "fell_off": row["fell_off"],
                "max_tracking_error_mm": row["max_tracking_error_mm"],
                "duration_s": row["duration_s"],
                "seed": p["seed"],
            })  # fmt: skip
        table, paragraph = _summary(rows)
        return Findings(
            rows=rows, table=table, paragraph=paragraph,
            figures=lambda out: motion_figures(rows, out),
            meta={"demonstrations": demo_plan.describe(demo_results),
                  "strategies": {k: v for k, v in STRATEGIES.items()}},
        )  # fmt: skip


STUDY = MotionStudy()


def trial(params: dict[str, Any], inputs: list[TaskResult]) -> tuple[dict[str, Any], bytes]:
    """Task: one dressing of a moving subject with one strategy (both arms, tight garment)."""
    import tempfile
    from pathlib import Path

    from dresscapture.policy import BimanualPolicy
    from dresscapture.replanning import TruePoseSource
    from dresscapture.sim.backend import SimBackend, SimConfig
    from dresscapture.sim.garment import GarmentSpec
    from dresscapture.sim.replanning import replan_on_twin
    from dresscapture.sim.scene import TIMESTEP
    from dresscapture.sim.subject import SubjectArm
    from dresscapture.sim.trial import measure_keypoints
    from dresscapture.studies.movement import ArmMotion

    training = inputs[0]
    with tempfile.TemporaryDirectory(prefix="dresscapture-study-") as tmp:
        file = Path(tmp) / "policy.npz"
        file.write_bytes(training.blob)
        policy = BimanualPolicy.load(file)
    sweep = (float(training.row["sweep"][0]), float(training.row["sweep"][1]))
    base = SubjectArm(psi=float(np.deg2rad(params["psi_deg"])))
    motion = ArmMotion(base, params["motion"], params["amplitude"], params["frequency_hz"])
    # One state per drain: the follower runs (and re-plans) at the 500 Hz control rate.
    config = SimConfig(
        subject=base, garment=GarmentSpec.tight(), realtime=False, seed=params["seed"],
        free_lead=TIMESTEP, subject_motion=motion,
    )  # fmt: skip

    def start(time: float, duration: float) -> None:
        motion.duration = duration
        motion.onset = time

    with SimBackend(config) as robot:
        keypoints = measure_keypoints(robot, seed=params["seed"])
        source = TruePoseSource(
            motion.keypoints, latency=params["latency_s"], noise=params["noise_m"],
            seed=params["seed"],
        )  # fmt: skip
        result = replan_on_twin(
            robot, policy, keypoints, sweep=sweep, update_period=STRATEGIES[params["strategy"]],
            source=source, on_start=start,
        )  # fmt: skip
    row = {
        "effectiveness": result.outcome.effectiveness,
        "fell_off": bool(result.outcome.fell_off),
        "max_tracking_error_mm": 1e3 * result.max_tracking_error,
        "duration_s": result.duration,
    }
    return row, b""


def _summary(rows: list[dict[str, Any]]) -> tuple[str, str]:
    cells: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        key = (r["motion"], r["amplitude"], r["frequency_hz"], r["latency_s"], r["strategy"])
        cells.setdefault(key, []).append(r)
    lines = [
        "| motion | amplitude | latency (s) | strategy | effectiveness (%) mean (min) | fell off "
        "| max tracking error (mm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (motion, amplitude, frequency, latency, strategy), cell in cells.items():
        eff = 100 * np.array([r["effectiveness"] for r in cell])
        unit = {"drift": " deg", "shift": " m", "tremor": f" m at {frequency:g} Hz"}.get(motion, "")
        lines.append(
            f"| {motion} | {amplitude:g}{unit} | {latency:g} | {strategy} | {eff.mean():.1f} "
            f"({eff.min():.1f}) | {sum(r['fell_off'] for r in cell)} | "
            f"{max(r['max_tracking_error_mm'] for r in cell):.1f} |"
        )
    text = []

    def mean(motion: str, amplitudes: tuple[float, ...], strategy: str, latency: float = 0.0):
        values = [r["effectiveness"] for r in rows if r["motion"] == motion
                  and r["amplitude"] in amplitudes and r["strategy"] == strategy
                  and r["latency_s"] == latency]  # fmt: skip
        return (100 * float(np.mean(values)), len(values)) if values else (float("nan"), 0)

    ten = (10.0, -10.0)
    for strategy in STRATEGIES:
        value, n = mean("drift", ten, strategy)
        if n:
            text.append(f"Under a ±10° elbow drift, {strategy} dressed to {value:.1f} % (n={n}).")
    replan, n = mean("drift", ten, "replan")
    if n:
        verdict = "holds" if replan >= 90.0 else "does not hold"
        text.append(
            f"The claim that re-planning keeps the tight dual effectiveness at or above 90 % "
            f"under a ±10° drift {verdict} here ({replan:.1f} %)."
        )
    late = sorted({r["latency_s"] for r in rows if r["latency_s"] > 0})
    if late:
        points = [f"{lat:g} s: {mean('drift', (10.0,), 'replan', lat)[0]:.1f} %" for lat in late]
        text.append("Re-planning at +10° drift with tracking latency: " + ", ".join(points) + ".")
    return "\n".join(lines), " ".join(text)
