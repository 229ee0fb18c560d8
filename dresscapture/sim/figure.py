"""The evaluation's figure: effectiveness per condition and against the elbow angle."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dresscapture.sim.evaluation import Evaluation

_COLOURS = {
    ("tight", "dual"): "#1f5fa8",
    ("tight", "single"): "#8fb4e3",
    ("loose", "dual"): "#b8522a",
    ("loose", "single"): "#f0a982",
}


def plot_evaluation(evaluation: Evaluation, path: Path) -> None:
    """Write a two-panel PNG: strip plot per condition with the paper's means, and
    effectiveness against psi. Uses matplotlib's non-interactive Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from dresscapture.sim.evaluation import CONDITIONS, PAPER_MEANS

    figure = Figure(figsize=(11, 4.4), dpi=110)
    FigureCanvasAgg(figure)
    left, right = figure.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.0]})
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    labels = []
    for i, (garment, arms, _) in enumerate(CONDITIONS):
        key = (garment, arms)
        trials = [t for t in evaluation.trials if (t.garment, t.arms) == key]
        labels.append(f"{garment}\n{arms}")
        if not trials:
            continue
        values = 100 * np.array([t.effectiveness for t in trials])
        x = i + rng.uniform(-0.12, 0.12, size=values.size)
        left.scatter(x, values, color=_COLOURS[key], edgecolor="k", linewidth=0.5, zorder=3)
        left.hlines(values.mean(), i - 0.3, i + 0.3, color="k", linewidth=2, zorder=4)
        left.scatter([i + 0.36], [100 * PAPER_MEANS[key]], marker="D", color="w", edgecolor="k",
                     zorder=4, label="paper's mean" if i == 0 else None)  # fmt: skip
        right.scatter([t.psi_deg for t in trials], values, color=_COLOURS[key], edgecolor="k",
                      linewidth=0.5, label=f"{garment} {arms}")  # fmt: skip
    left.set_xticks(range(len(CONDITIONS)), labels)
    left.set_ylabel("dressing effectiveness (%)")
    left.set_title("Table I on the twin (bar: mean)")
    left.axhline(100, color="0.8", linewidth=0.8, zorder=0)
    left.legend(loc="lower left", fontsize=8)
    right.set_xlabel("elbow angle ψ (deg)")
    right.set_ylabel("dressing effectiveness (%)")
    right.set_title("Effectiveness against posture")
    right.axhline(100, color="0.8", linewidth=0.8, zorder=0)
    right.legend(fontsize=8)
    everything = [100 * t.effectiveness for t in evaluation.trials] or [0.0]
    low = min(-5.0, min(everything) - 5.0)  # unclipped metric: still on the forearm is negative
    for axis in (left, right):
        axis.set_ylim(low, max(115.0, max(everything) + 5.0))
        axis.grid(alpha=0.3)
    demos = ", ".join(f"{100 * d.outcome.effectiveness:.0f}" for d in evaluation.demos)
    figure.suptitle(f"MuJoCo twin, seed {evaluation.seed}; expert demonstrations: {demos} %",
                    fontsize=9)  # fmt: skip
    figure.tight_layout()
    figure.savefig(str(path))
