"""Study ``policies``: the paper's GMM/GMR against ProMP, DMP, GP, MLP and the nearest
demonstration, on the same demonstrations and the same held-out postures.

* Demonstrations: the twin's expert at the paper's eight elbow angles (``--demos`` fewer, spread
  over the range), tight garment, both arms, nominal subject (:mod:`dresscapture.studies.demos`).
* Every policy of :mod:`dresscapture.studies.named_policies` is trained on all of them, and for
  the learning curve on 2 and 4 of them (spread over the range; the points of 2, 4, 8 that leave
  at least as many demonstrations out as they train on).
* ``held_out_rms_mm``: with all demonstrations, the leave-one-demonstration-out path error
  (every demonstration inside the others' elbow-angle range held out in turn); on a subset, the
  error on the demonstrations left out (:mod:`dresscapture.learning.alternatives.holdout`).
* ``effectiveness``: each trained policy replays on the twin, tight garment, both arms, at the
  same held-out postures (``--trials`` of them, default 6, uniform in 120–150 deg; the same
  posture and twin seed for every policy, so the comparison is paired).
* ``train_s`` and ``generate_ms``: wall-clock time of the training (all demonstrations) and of
  generating one posture's paths, where the task ran: measurements, not results — they differ
  between runs and machines.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dresscapture.sim.evaluation import TEST_PSI_DEG
from dresscapture.studies import demos as demo_plan
from dresscapture.studies.figures import policy_figures
from dresscapture.studies.named_policies import MIN_DEMONSTRATIONS, POLICY_NAMES
from dresscapture.studies.replays import replay_task, train_task
from dresscapture.studies.runner import Findings, StudyOptions
from dresscapture.studies.tasks import Task, TaskResult, derive_seed

#: Held-out postures per policy at full size.
FULL_TRIALS = 6
#: Learning-curve sizes (numbers of demonstrations).
CURVE = (2, 4, 8)


def curve_sizes(n_demos: int) -> tuple[int, ...]:
    """The learning curve's sizes for ``n_demos`` recorded: those of :data:`CURVE` that leave at
    least as many out as they train on, and all of them."""
    return tuple(sorted({n for n in CURVE if 2 * n <= n_demos} | {n_demos}))


def spread(count: int, total: int) -> list[int]:
    """``count`` indices of ``range(total)`` spread evenly, ends included."""
    if count >= total:
        return list(range(total))
    return sorted({round(i * (total - 1) / (count - 1)) for i in range(count)})


def test_postures(seed: int, count: int) -> list[tuple[float, int]]:
    """``(psi_deg, twin seed)`` of the held-out postures; the first k are the same for any
    count >= k."""
    out = []
    for j in range(count):
        rng = np.random.default_rng(derive_seed(seed, "posture", j))
        out.append((round(float(rng.uniform(*TEST_PSI_DEG)), 2), derive_seed(seed, "trial", j)))
    return out


class PoliciesStudy:
    name = "policies"
    title = "GMM/GMR against other dressing policies on the twin"

    def plan(self, options: StudyOptions) -> list[Task]:
        demos = demo_plan.demo_tasks(options.seed, options.demos)
        tasks = []
        for n in curve_sizes(len(demos)):
            subset = spread(n, len(demos))
            for policy in POLICY_NAMES:
                if n < MIN_DEMONSTRATIONS[policy]:
                    continue
                train = train_task(policy, demos, subset, options.seed, held_out=True)
                for psi, seed in test_postures(options.seed, options.trials or FULL_TRIALS):
                    tasks.append(
                        replay_task(
                            train,
                            f"{policy} ({n} demos) at psi {psi:.1f} deg",
                            psi_deg=psi,
                            garment="tight",
                            arms="dual",
                            seed=seed,
                            policy=policy,
                            n_demos=n,
                        )
                    )
        return tasks

    def summarise(
        self, options: StudyOptions, results: Mapping[str, TaskResult], tasks: list[Task]
    ) -> Findings:
        demo_results = [results[t.key] for t in demo_plan.demo_tasks(options.seed, options.demos)]
        rows = []
        for task in tasks:
            if task.fn.endswith(":replay"):
                training = results[task.needs[0].key].row
                trial = results[task.key].row
                rows.append({
                    "policy": task.params["policy"],
                    "n_demos": task.params["n_demos"],
                    "psi_deg": task.params["psi_deg"],
                    "held_out_rms_mm": training["held_out_rms_mm"],
                    "effectiveness": trial["effectiveness"],
                    "fell_off": trial["fell_off"],
                    "replay_end": trial["replay_end"],
                "sides": trial["sides"],
                    "train_s": training["train_s"],
                    "generate_ms": trial["generate_ms"],
                    "seed": task.params["seed"],
                })  # fmt: skip
        table, paragraph = _summary(rows, len(demo_results))
        return Findings(
            rows=rows,
            table=table,
            paragraph=paragraph,
            figures=lambda out: policy_figures(rows, out),
            meta={"demonstrations": demo_plan.describe(demo_results)},
        )


STUDY = PoliciesStudy()


# -- summary ----------------------------------------------------------------------------------
def _cells(rows: list[dict[str, Any]]) -> dict[tuple[str, int], list[dict[str, Any]]]:
    cells: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for row in rows:
        cells.setdefault((row["policy"], row["n_demos"]), []).append(row)
    return cells


def _mm(value: float | None) -> str:
    return "—" if value is None or not np.isfinite(value) else f"{value:.1f}"


def _summary(rows: list[dict[str, Any]], n_demos: int) -> tuple[str, str]:
    cells = _cells(rows)
    lines = [
        "| policy | demos | held-out error (mm) | effectiveness (%) mean ± sd | fell off | "
        "train (s) | generate (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (policy, n), cell in sorted(cells.items(), key=lambda kv: (-kv[0][1], kv[0][0])):
        eff = 100 * np.array([r["effectiveness"] for r in cell])
        lines.append(
            f"| {policy} | {n} | {_mm(cell[0]['held_out_rms_mm'])} | {eff.mean():.1f} ± "
            f"{eff.std():.1f} (n={eff.size}) | {sum(r['fell_off'] for r in cell)} | "
            f"{cell[0]['train_s']:.2f} | {np.median([r['generate_ms'] for r in cell]):.1f} |"
        )
    full = {p: c for (p, n), c in cells.items() if n == n_demos}
    if not full:
        return "\n".join(lines), "No trial finished."
    by_eff = sorted(full, key=lambda p: -np.mean([r["effectiveness"] for r in full[p]]))
    by_err = sorted(
        (p for p in full if np.isfinite(full[p][0]["held_out_rms_mm"])),
        key=lambda p: full[p][0]["held_out_rms_mm"],
    )
    mean = {p: 100 * np.mean([r["effectiveness"] for r in full[p]]) for p in full}
    err = {p: full[p][0]["held_out_rms_mm"] for p in full}
    rank = by_eff.index("gmr") + 1 if "gmr" in mean else "-"
    text = [
        f"Trained on all {n_demos} demonstrations and replayed at {len(full[by_eff[0]])} held-out "
        f"posture(s), the most effective policy was {by_eff[0]} ({mean[by_eff[0]]:.1f} %) and the "
        f"least {by_eff[-1]} ({mean[by_eff[-1]]:.1f} %); the paper's GMR reached "
        f"{mean.get('gmr', float('nan')):.1f} %, rank {rank} of {len(by_eff)}.",
    ]
    if by_err:
        text.append(
            f"The smallest leave-one-demonstration-out path error was {by_err[0]}'s "
            f"({err[by_err[0]]:.1f} mm), the largest {by_err[-1]}'s ({err[by_err[-1]]:.1f} mm)"
            + (f"; GMR's {err['gmr']:.1f} mm." if np.isfinite(err.get("gmr", np.nan)) else ".")
        )
    unmeasured = [p for p in full if not np.isfinite(err[p])]
    if unmeasured:
        text.append(
            f"No held-out error for {', '.join(unmeasured)}: leaving a demonstration out leaves "
            "too few to train on."
        )
    smaller = sorted({n for _, n in cells if n < n_demos})
    if smaller:
        curve = []
        for policy in POLICY_NAMES:
            points = [
                f"{n}: {cells[(policy, n)][0]['held_out_rms_mm']:.1f} mm"
                for n in [*smaller, n_demos]
                if (policy, n) in cells
            ]
            curve.append(f"{policy} ({', '.join(points)})")
        text.append(
            "Held-out error against the number of demonstrations: " + "; ".join(curve) + "."
        )
    else:
        text.append(
            f"With {n_demos} demonstrations there is no learning curve (it needs twice as many as "
            "its smallest point); run the full size for it."
        )
    return "\n".join(lines), " ".join(text)
