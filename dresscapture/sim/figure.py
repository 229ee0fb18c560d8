"""The evaluation's figure: effectiveness per condition, each side's progress per trial, and
effectiveness against the elbow angle.

It draws the results it is given (trial rows, as :mod:`dresscapture.sim.evaluation` keeps them
and ``evaluation.json`` stores them) beside the paper's means; it runs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from dresscapture.sim.paper import CONDITIONS, PAPER_MEANS


class TrialRow(Protocol):
    """What the figure reads of one trial."""

    @property
    def garment(self) -> str: ...
    @property
    def arms(self) -> str: ...
    @property
    def psi_deg(self) -> float: ...
    @property
    def effectiveness(self) -> float:
        """Fraction (1.0 = the shoulder)."""
        ...

    @property
    def sides(self) -> tuple[float, float]:
        """Progress of arm 1's side and arm 2's side, fractions."""
        ...


_COLOURS = {
    ("tight", "dual"): "#1f5fa8",
    ("tight", "single"): "#8fb4e3",
    ("loose", "dual"): "#b8522a",
    ("loose", "single"): "#f0a982",
}


def plot_evaluation(
    path: Path,
    trials: Sequence[TrialRow],
    *,
    demos: Sequence[float],
    seed: int,
    force_limit_n: float,
) -> None:
    """Write a three-panel PNG: strip plot per condition with the paper's means, each side's
    progress per trial (arm 1's side, arm 2's side), and effectiveness against psi. Uses
    matplotlib's non-interactive Agg canvas.

    Parameters
    ----------
    path : Path
        The PNG written.
    trials : sequence of TrialRow
        The trials, any order; conditions without trials are left empty.
    demos : sequence of float
        The expert demonstrations' effectiveness, fractions (named in the title).
    seed, force_limit_n : int, float
        The run's seed and the arms' force bound in N (named in the title).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(16, 4.6), dpi=110)
    FigureCanvasAgg(figure)
    left, middle, right = figure.subplots(1, 3, gridspec_kw={"width_ratios": [1.0, 1.3, 1.0]})
    x0 = 0
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    labels = []
    for i, (garment, arms, _) in enumerate(CONDITIONS):
        key = (garment, arms)
        rows = [t for t in trials if (t.garment, t.arms) == key]
        labels.append(f"{garment}\n{arms}")
        if not rows:
            continue
        values = 100 * np.array([t.effectiveness for t in rows])
        x = i + rng.uniform(-0.12, 0.12, size=values.size)
        left.scatter(x, values, color=_COLOURS[key], edgecolor="k", linewidth=0.5, zorder=3)
        left.hlines(values.mean(), i - 0.3, i + 0.3, color="k", linewidth=2, zorder=4)
        left.scatter([i + 0.36], [100 * PAPER_MEANS[key]], marker="D", color="w", edgecolor="k",
                     zorder=4, label="paper's mean" if i == 0 else None)  # fmt: skip
        right.scatter([t.psi_deg for t in rows], values, color=_COLOURS[key], edgecolor="k",
                      linewidth=0.5, label=f"{garment} {arms}")  # fmt: skip
        sides = 100 * np.array([t.sides for t in rows])
        xs = x0 + np.arange(len(rows))
        middle.vlines(xs, sides.min(axis=1), sides.max(axis=1), color=_COLOURS[key], linewidth=2)
        for side, marker in enumerate("^v"):
            middle.scatter(
                xs,
                sides[:, side],
                marker=marker,
                color=_COLOURS[key],
                edgecolor="k",
                linewidth=0.5,
                zorder=3,
                label=f"arm {side + 1}'s side" if i == 0 else None,
            )
        middle.text(x0 + (len(rows) - 1) / 2, 1.0, f"{garment} {arms}", ha="center",
                    va="bottom", fontsize=8, transform=middle.get_xaxis_transform())  # fmt: skip
        x0 += len(rows) + 1
    left.set_xticks(range(len(CONDITIONS)), labels)
    left.set_ylabel("dressing effectiveness (%)")
    left.set_title("Table I on the twin (bar: mean)")
    left.axhline(100, color="0.8", linewidth=0.8, zorder=0)
    left.legend(loc="lower left", fontsize=8)
    middle.set_xticks([])
    middle.set_xlabel("trial")
    middle.set_ylabel("progress of each side (%)")
    middle.set_title("Each side of the armscye per trial", pad=14)
    middle.axhline(100, color="0.8", linewidth=0.8, zorder=0)
    middle.legend(loc="lower left", fontsize=8)
    right.set_xlabel("elbow angle ψ (deg)")
    right.set_ylabel("dressing effectiveness (%)")
    right.set_title("Effectiveness against posture")
    right.axhline(100, color="0.8", linewidth=0.8, zorder=0)
    right.legend(fontsize=8)
    everything = [100 * t.effectiveness for t in trials] or [0.0]
    everything += [100 * v for t in trials for v in t.sides]
    low = min(-5.0, min(everything) - 5.0)  # unclipped metric: still on the forearm is negative
    for axis in (left, middle, right):
        axis.set_ylim(low, max(115.0, max(everything) + 5.0))
        axis.grid(alpha=0.3)
    named = ", ".join(f"{100 * d:.0f}" for d in demos)
    figure.suptitle(f"MuJoCo twin, seed {seed}, force bound "
                    f"{force_limit_n:.0f} N; expert demonstrations: {named} %",
                    fontsize=9)  # fmt: skip
    figure.tight_layout()
    figure.savefig(str(path))
