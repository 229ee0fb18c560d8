"""Static figures of a trained policy (matplotlib, Agg; no Qt, no pyplot state).

The headless pipeline writes these as PNG; the app draws the same quantities live with
pyqtgraph. Each ``plot_*`` helper draws into the axes it is given, so a caller (or a test) can
place it anywhere; :func:`training_figure` lays them out as one overview.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dresscapture.learning.demonstration import Demonstration, prepare
from dresscapture.learning.report import TrainingReport
from dresscapture.policy import GeneratedPath

_RAW_POINTS = 400  # raw samples drawn per demonstration and panel


def _colours(demos: Sequence[Demonstration]) -> list[Any]:
    from matplotlib import colormaps

    psis = np.array([d.psi for d in demos])
    span = max(float(np.ptp(psis)), 1e-9)
    return [colormaps["viridis"]((p - psis.min()) / span) for p in psis]


def plot_phi_over_time(ax: Any, demos: Sequence[Demonstration]) -> None:
    """Arm 1's azimuth over time for each demonstration (the paper's Fig. 7, top)."""
    for demo, colour in zip(demos, _colours(demos), strict=True):
        phi = np.rad2deg(demo.frame.to_spherical(demo.arm1)[:, 2])
        t = demo.times if demo.times is not None else np.arange(phi.size, dtype=float)
        ax.plot(t, phi, color=colour, lw=0.8, label=f"{np.rad2deg(demo.psi):.1f}°")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("φ1 [deg]")
    ax.set_title("demonstrations: φ1 over time")
    ax.legend(title="ψ", fontsize=6, title_fontsize=7, ncol=2, loc="upper right")


def plot_curve(
    ax: Any,
    demos: Sequence[Demonstration],
    path: GeneratedPath | None,
    *,
    arm: int,
    x: str,
    y: str,
) -> None:
    """One spherical coordinate against an azimuth: demonstrations and the GMR mean ± 2σ.

    Parameters
    ----------
    arm : 1 or 2
        Which arm's demonstrations to draw.
    x, y : ``"phi1"``, ``"phi2"``, ``"r"``, ``"theta"``
        The abscissa (an azimuth) and the ordinate; ``y="phi2"`` draws GMR3 as ``phi2 - phi1``
        against ``phi1`` (the two azimuths are nearly equal; their difference is what GMR3 adds).
    """
    lead = y == "phi2"  # draw phi2 - phi1
    column = {"r": 0, "theta": 1, "phi1": 2, "phi2": 2}
    scale = {"r": 1000.0, "theta": 180 / np.pi, "phi1": 180 / np.pi, "phi2": 180 / np.pi}
    unit = {"r": "mm", "theta": "deg", "phi1": "deg", "phi2": "deg"}
    for demo, colour in zip(demos, _colours(demos), strict=True):
        sph1, sph2 = demo.spherical()
        xs = (sph1 if x == "phi1" else sph2)[:, 2]
        ys = (sph2 if lead or arm == 2 else sph1)[:, column[y]] - (xs if lead else 0.0)
        step = max(1, xs.size // _RAW_POINTS)
        ax.plot(xs[::step] * scale[x], ys[::step] * scale[y], ".", color=colour, ms=1.0, alpha=0.4)
        rows = prepare(demo)
        if lead:
            curve = np.column_stack([rows.gmm3[:, 1], rows.gmm3[:, 2] - rows.gmm3[:, 1]])
        else:
            table = rows.gmm1 if arm == 1 else rows.gmm2
            curve = table[:, [1, 2 + column[y]]]
        ax.plot(curve[:, 0] * scale[x], curve[:, 1] * scale[y], color=colour, lw=0.8)
    if path is not None and (arm == 1 or not path.single_arm):
        a = 0 if arm == 1 and y != "phi2" else 1
        xs = path.phi1 if x == "phi1" else path.spherical[1, :, 2]
        j = column[y]
        mean = path.spherical[a, :, j] - (xs if lead else 0.0)
        std = np.sqrt(np.maximum(path.spherical_covariances[a, :, j, j], 0.0))
        ax.fill_between(
            xs * scale[x],
            (mean - 2 * std) * scale[y],
            (mean + 2 * std) * scale[y],
            color="0.5",
            alpha=0.35,
            lw=0,
            label="GMR ±2σ",
        )
        label = f"GMR mean, ψ = {np.rad2deg(path.psi):.1f}°"
        ax.plot(xs * scale[x], mean * scale[y], color="crimson", lw=1.6, label=label)
        ax.legend(fontsize=6, loc="best")
    names = {"phi1": "φ1", "phi2": "φ2 − φ1" if lead else "φ2", "r": f"r{arm}", "theta": f"θ{arm}"}
    ax.set_xlabel(f"{'φ1' if x == 'phi1' else 'φ2'} [{unit[x]}]")
    ax.set_ylabel(f"{names[y]} [{unit[y]}]")
    ax.invert_xaxis()  # the path runs from the wrist (+90°) to the shoulder (-90°)


def plot_bic(ax: Any, report: TrainingReport) -> None:
    """BIC per K of each GMM, relative to its minimum; the chosen K marked."""
    for model in report.models:
        ks = np.array(list(model.bic))
        values = np.array(list(model.bic.values()))
        (line,) = ax.plot(ks, values - values.min(), "o-", ms=3, label=model.description)
        ax.plot([model.chosen_k], [model.bic[model.chosen_k] - values.min()], "*",
                color=line.get_color(), ms=11)  # fmt: skip
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set_xlabel("K (components)")
    ax.set_ylabel("BIC − min BIC")
    ax.set_title("BIC per K (★ chosen)")
    ax.legend(fontsize=6)


def plot_held_out(ax: Any, report: TrainingReport) -> None:
    """Leave-one-demonstration-out RMS error per K of each GMM (mm)."""
    drawn = False
    for model in report.models:
        if model.held_out is None:
            continue
        ks = np.array(list(model.held_out))
        values = 1000.0 * np.array(list(model.held_out.values()))
        (line,) = ax.plot(ks, values, "o-", ms=3, label=model.description)
        ax.plot([model.chosen_k], [1000.0 * model.held_out[model.chosen_k]], "*",
                color=line.get_color(), ms=11)  # fmt: skip
        drawn = True
    ax.set_xlabel("K (components)")
    ax.set_ylabel("held-out RMS error [mm]")
    ax.set_title("leave-one-demonstration-out error")
    if drawn:
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=6)
    else:
        ax.text(0.5, 0.5, "not computed", ha="center", va="center", transform=ax.transAxes)


def training_figure(
    demos: Sequence[Demonstration], report: TrainingReport, path: GeneratedPath | None
) -> Any:
    """Overview figure: φ/r/θ curves of the demonstrations with the GMR ±2σ of ``path``,
    beside the BIC curves and the held-out error per K. Returns a matplotlib ``Figure``."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(18, 8.5), layout="constrained")
    axes: NDArray[Any] = figure.subplots(2, 4)
    plot_phi_over_time(axes[0, 0], demos)
    plot_curve(axes[0, 1], demos, path, arm=1, x="phi1", y="r")
    plot_curve(axes[0, 2], demos, path, arm=1, x="phi1", y="theta")
    plot_curve(axes[1, 0], demos, path, arm=2, x="phi1", y="phi2")
    plot_curve(axes[1, 1], demos, path, arm=2, x="phi2", y="r")
    plot_curve(axes[1, 2], demos, path, arm=2, x="phi2", y="theta")
    axes[0, 1].set_title("GMR1: r1(ψ, φ1)")
    axes[0, 2].set_title("GMR1: θ1(ψ, φ1)")
    axes[1, 0].set_title("GMR3: φ2(ψ, φ1), drawn as φ2 − φ1")
    axes[1, 1].set_title("GMR2: r2(ψ, φ2)")
    axes[1, 2].set_title("GMR2: θ2(ψ, φ2)")
    plot_bic(axes[0, 3], report)
    plot_held_out(axes[1, 3], report)
    figure.suptitle(
        f"dresscapture — {len(demos)} demonstrations, ψ "
        f"{np.rad2deg(min(d.psi for d in demos)):.1f}–{np.rad2deg(max(d.psi for d in demos)):.1f}°"
    )
    return figure


def save_png(figure: Any, path: str | os.PathLike[str], *, dpi: int = 110) -> Path:
    """Render ``figure`` with the Agg backend to a PNG file; returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    target = Path(path)
    FigureCanvasAgg(figure)
    figure.savefig(target, dpi=dpi)
    return target
