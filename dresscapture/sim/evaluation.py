"""The paper's Table I on the twin: train on expert demonstrations, replay, measure.

:func:`run_evaluation` records expert demonstrations on the tight garment at the paper's eight
elbow angles, trains :class:`dresscapture.policy.BimanualPolicy` on them, and runs the four
conditions of Table I on new postures drawn uniformly in 120°–150°: tight dual (12 trials), tight
single (12), loose dual (8), loose single (8) — or at the paper's own postures
(``paper_postures``). "Single" executes only arm 1's generated path
(arm 0 here) and arm 2 never holds the garment. :func:`write_outputs` writes
``evaluation.json``, ``evaluation.png`` and the printed table.

The garment model and the trial runner know nothing of the condition beyond which grippers
grasp: whatever difference shows comes from the physics.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import multiprocessing
import tempfile
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import DresscaptureError
from dresscapture.geometry import DressingFrame
from dresscapture.policy import BimanualPolicy, Demonstration, PostureOutOfRangeWarning
from dresscapture.sim.backend import SimConfig
from dresscapture.sim.control import ImpedanceGains
from dresscapture.sim.paper import (
    CONDITIONS,
    PAPER_DEMO_PSI_DEG,
    PAPER_MEANS,
    PAPER_STDS,
    PAPER_TABLE,
)
from dresscapture.sim.physical import ARM_FORCE_LIMIT
from dresscapture.sim.trial import (
    ExpertDemo,
    Generator,
    Keypoints,
    record_expert_demo,
    run_path_trial,
)

FloatArray = NDArray[np.float64]
T = TypeVar("T")

_log = logging.getLogger(__name__)

#: Force bounds ``--force-limit`` accepts, N (a tenth of the twin's to twice ISO/TS 15066's).
FORCE_LIMIT_RANGE = (10.0, 300.0)
#: Range of the test postures, degrees.
TEST_PSI_DEG = (120.0, 150.0)

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class TrialRecord:
    """One row of the table (the keys independent checks read are the first four)."""

    garment: str
    arms: str
    psi_deg: float
    effectiveness: float
    fell_off: bool
    replay_end: str
    seed: int
    sides: tuple[float, float] = (0.0, 0.0)
    """Progress of the armscye on arm 1's side and on arm 2's side (fractions, as the
    effectiveness; see :attr:`dresscapture.sim.trial.Outcome.sides`)."""
    force_limit_n: float = ARM_FORCE_LIMIT
    """The arms' force bound in this run, N."""


@dataclass(frozen=True)
class ConditionSummary:
    garment: str
    arms: str
    n: int
    mean: float
    std: float
    minimum: float
    maximum: float


@dataclass(frozen=True)
class Evaluation:
    """Demonstrations, trials and the policy's training facts of one evaluation run."""

    demos: tuple[ExpertDemo, ...]
    trials: tuple[TrialRecord, ...]
    seed: int
    sweep: tuple[float, float] = (np.pi / 2, -np.pi / 2)
    """The azimuth range of arm 1 the paths were generated over, rad."""
    paper_postures: bool = False
    """True when the trials ran at the paper's own elbow angles, in its order."""
    force_limit_n: float = ARM_FORCE_LIMIT
    """The arms' force bound in this run, N."""

    def summary(self) -> list[ConditionSummary]:
        """Mean, spread and range of effectiveness per condition, in Table I's order."""
        out = []
        for garment, arms, _ in CONDITIONS:
            values = np.array(
                [t.effectiveness for t in self.trials if (t.garment, t.arms) == (garment, arms)]
            )
            if values.size:
                out.append(
                    ConditionSummary(
                        garment, arms, int(values.size), float(values.mean()),
                        float(values.std(ddof=1)) if values.size > 1 else 0.0,
                        float(values.min()), float(values.max()),
                    )
                )  # fmt: skip
        return out


def demonstrated_sweep(demos: Sequence[ExpertDemo]) -> tuple[float, float]:
    """Median azimuth of arm 1 at the start and at the end of the demonstrations, rad.

    The paper sweeps ``phi1`` from "about" +pi/2 to "about" -pi/2; generating over the sweep the
    demonstrations actually covered reproduces where they ended (the expert pulls the armscye
    slightly past the shoulder joint, to about -1.60 rad) instead of stopping a few centimetres
    short of it.
    """
    starts, ends = [], []
    for d in demos:
        frame = DressingFrame.from_keypoints(*d.keypoints.as_tuple())
        phi = frame.to_spherical(d.arm1[[0, -1]])[:, 2]
        starts.append(phi[0])
        ends.append(phi[1])
    return float(np.median(starts)), float(np.median(ends))


def _generate_with(policy: BimanualPolicy, single: bool, sweep: tuple[float, float]) -> Generator:
    def generate(keypoints: Keypoints) -> tuple[FloatArray, FloatArray | None]:
        with warnings.catch_warnings():  # a posture outside the trained range is still run
            warnings.simplefilter("ignore", PostureOutOfRangeWarning)
            path = policy.generate(
                *keypoints.as_tuple(), n=200, single_arm=single, phi_start=sweep[0],
                phi_end=sweep[1],
            )  # fmt: skip
        return np.asarray(path.positions), np.asarray(path.position_covariances)

    return generate


def train_policy(demos: Sequence[ExpertDemo], *, seed: int) -> BimanualPolicy:
    """Train the bimanual policy on expert demonstrations."""
    return BimanualPolicy.train(
        [
            Demonstration(
                wrist=d.keypoints.wrist, elbow=d.keypoints.elbow, shoulder=d.keypoints.shoulder,
                arm1=d.arm1, arm2=d.arm2, times=d.times, name=d.name,
            )
            for d in demos
        ],
        seed=seed,
    )  # fmt: skip


# -- jobs (top-level so worker processes can run them) ---------------------------------------
def _config(psi_deg: float, garment: str, seed: int, force_limit: float) -> SimConfig:
    config = SimConfig.posture(psi_deg, garment, realtime=False, seed=seed)
    return dataclasses.replace(config, gains=ImpedanceGains(force_limit=force_limit))


def _demo_job(psi_deg: float, seed: int, name: str, force_limit: float) -> ExpertDemo:
    return record_expert_demo(_config(psi_deg, "tight", seed, force_limit), seed=seed, name=name)


@functools.cache
def _load_policy(path: str) -> BimanualPolicy:
    return BimanualPolicy.load(Path(path))


def _trial_job(
    policy_file: str,
    sweep: tuple[float, float],
    force_limit: float,
    garment: str,
    arms: str,
    psi_deg: float,
    seed: int,
) -> TrialRecord:
    single = arms == "single"
    config = _config(psi_deg, garment, seed, force_limit)
    result = run_path_trial(
        config, _generate_with(_load_policy(policy_file), single, sweep),
        arms=(0,) if single else (0, 1), seed=seed,
    )  # fmt: skip
    return TrialRecord(
        garment=garment, arms=arms, psi_deg=psi_deg,
        effectiveness=float(result.outcome.effectiveness), fell_off=result.outcome.fell_off,
        replay_end=result.replay.reason.value, seed=seed,
        sides=(float(result.outcome.sides[0]), float(result.outcome.sides[1])),
        force_limit_n=float(force_limit),
    )  # fmt: skip


def _run_jobs(
    jobs: Sequence[tuple[Callable[..., T], tuple[object, ...]]],
    workers: int,
    on_done: Callable[[T], None],
) -> list[T]:
    """Run ``fn(*args)`` for each job, in ``workers`` processes (1: in this process); results in
    job order, ``on_done`` called as each finishes."""
    if workers <= 1:
        out = []
        for fn, args in jobs:
            out.append(fn(*args))
            on_done(out[-1])
        return out
    results: dict[int, T] = {}
    context = multiprocessing.get_context("spawn")  # no fork of a process holding GL/threads
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(fn, *args): i for i, (fn, args) in enumerate(jobs)}
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            on_done(results[futures[future]])
    return [results[i] for i in range(len(jobs))]


def run_evaluation(
    *,
    trials: int | None = None,
    seed: int = 0,
    demo_psi_deg: Sequence[float] = PAPER_DEMO_PSI_DEG,
    workers: int = 1,
    progress: Progress | None = None,
    paper_postures: bool = False,
    force_limit: float = ARM_FORCE_LIMIT,
) -> Evaluation:
    """Run the whole experiment; ``trials`` per condition (default: the paper's 12/12/8/8).

    ``paper_postures`` runs each condition at the paper's own elbow angles (Table I's, in its
    order) instead of angles drawn in 120°–150° (``trials`` must then be None).
    ``force_limit`` (N) bounds every arm's force in the whole run, demonstrations included.
    ``workers`` processes run demonstrations and trials side by side; every run is seeded on
    its own, so the results do not depend on ``workers``.
    """
    if trials is not None and trials < 1:
        raise DresscaptureError("--trials must be at least 1")
    if trials is not None and paper_postures:
        raise DresscaptureError("--trials and --paper-postures exclude each other")
    if workers < 1:
        raise DresscaptureError("workers must be at least 1")
    if not (
        np.isfinite(force_limit) and FORCE_LIMIT_RANGE[0] <= force_limit <= FORCE_LIMIT_RANGE[1]
    ):
        raise DresscaptureError(
            f"--force-limit {force_limit} N is outside {FORCE_LIMIT_RANGE[0]:.0f}–"
            f"{FORCE_LIMIT_RANGE[1]:.0f} N (ISO/TS 15066 allows 150 N on the upper arm)"
        )
    rng = np.random.default_rng(seed)
    demo_jobs: list[tuple[Callable[..., ExpertDemo], tuple[object, ...]]] = [
        (
            _demo_job,
            (float(psi), int(rng.integers(1, 2**31)), f"expert-{i + 1}-psi{psi:.2f}", force_limit),
        )
        for i, psi in enumerate(demo_psi_deg)
    ]
    trial_args = []
    for garment, arms, n in CONDITIONS:
        if paper_postures:
            psis = [psi for psi, _ in PAPER_TABLE[(garment, arms)]]
        else:
            psis = [round(float(p), 2) for p in rng.uniform(*TEST_PSI_DEG, size=trials or n)]
        for psi in psis:
            trial_args.append((garment, arms, psi, int(rng.integers(1, 2**31))))
    total = len(demo_jobs) + len(trial_args) + 1
    done = 0

    def report(message: str) -> None:
        nonlocal done
        done += 1
        _log.info("%s", message)
        if progress is not None:
            progress(message, done / total)

    demos = _run_jobs(
        demo_jobs,
        workers,
        lambda d: report(f"demonstration {d.name}: {100 * d.outcome.effectiveness:.0f} %"),
    )
    policy = train_policy(demos, seed=seed)
    sweep = demonstrated_sweep(demos)
    report(f"policy trained; phi1 swept {sweep[0]:.3f} -> {sweep[1]:.3f} rad")
    with tempfile.TemporaryDirectory(prefix="dresscapture-eval-") as tmp:
        policy_file = str(policy.save(Path(tmp) / "policy.npz"))
        trial_jobs: list[tuple[Callable[..., TrialRecord], tuple[object, ...]]] = [
            (_trial_job, (policy_file, sweep, force_limit, *args)) for args in trial_args
        ]
        records = _run_jobs(
            trial_jobs,
            workers,
            lambda t: report(
                f"{t.garment} {t.arms} psi {t.psi_deg:.1f} deg: {100 * t.effectiveness:.0f} %"
                + (" (fell off)" if t.fell_off else "")
            ),
        )
    return Evaluation(
        demos=tuple(demos),
        trials=tuple(records),
        seed=seed,
        sweep=sweep,
        paper_postures=paper_postures,
        force_limit_n=force_limit,
    )


def format_table(evaluation: Evaluation) -> str:
    """Table I as text: every trial with each side's progress (beside the paper's trial at the
    same place when the run used the paper's postures), then mean ± sd and range per condition
    beside the paper's."""
    lines = [
        f"force bound {evaluation.force_limit_n:.0f} N per arm; "
        + ("the paper's postures" if evaluation.paper_postures else "postures drawn in 120–150°"),
        "garment  arms    psi(deg)  effectiveness  arm 1's side  arm 2's side  paper  note",
    ]
    seen: dict[tuple[str, str], int] = {}
    for t in evaluation.trials:
        key = (t.garment, t.arms)
        index = seen.get(key, 0)
        seen[key] = index + 1
        paper = ""
        if evaluation.paper_postures and index < len(PAPER_TABLE[key]):
            paper = f"{PAPER_TABLE[key][index][1]:.0f} %"
        note = "fell off" if t.fell_off else ("" if t.replay_end == "completed" else t.replay_end)
        lines.append(
            f"{t.garment:<8} {t.arms:<7} {t.psi_deg:8.1f}  {100 * t.effectiveness:11.1f} %  "
            f"{100 * t.sides[0]:10.1f} %  {100 * t.sides[1]:10.1f} %  {paper:>5}  {note}"
        )
    lines.append("")
    lines.append("condition       n   mean ± sd        range            paper mean ± sd")
    for s in evaluation.summary():
        key = (s.garment, s.arms)
        lines.append(
            f"{s.garment} {s.arms:<7} {s.n:3d}  {100 * s.mean:5.1f} ± {100 * s.std:4.1f} %  "
            f"{100 * s.minimum:6.1f}–{100 * s.maximum:5.1f} %   "
            f"{100 * PAPER_MEANS[key]:.1f} ± {100 * PAPER_STDS[key]:.1f} %"
        )
    lines.append(
        "(sd with ddof 1, as the paper's; a side: the armscye's quarter around its grasp point)"
    )
    demos = ", ".join(f"{100 * d.outcome.effectiveness:.0f}" for d in evaluation.demos)
    lines.append(f"expert demonstrations (tight, dual): {demos} %")
    lines.append(
        f"paths generated for phi1 from {evaluation.sweep[0]:.3f} to {evaluation.sweep[1]:.3f} rad"
    )
    return "\n".join(lines)


def write_outputs(evaluation: Evaluation, out_dir: Path) -> dict[str, Path]:
    """Write ``evaluation.json`` (a list of trials), ``evaluation.png`` and ``table.txt``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "json": out_dir / "evaluation.json",
        "figure": out_dir / "evaluation.png",
        "table": out_dir / "table.txt",
    }
    rows = [asdict(t) for t in evaluation.trials]
    tmp = paths["json"].with_suffix(".json.tmp")
    tmp.write_text(json.dumps(rows, indent=2) + "\n")
    tmp.replace(paths["json"])
    paths["table"].write_text(format_table(evaluation) + "\n")
    from dresscapture.sim.figure import plot_evaluation

    plot_evaluation(
        paths["figure"],
        evaluation.trials,
        demos=[d.outcome.effectiveness for d in evaluation.demos],
        seed=evaluation.seed,
        force_limit_n=evaluation.force_limit_n,
    )
    return paths
