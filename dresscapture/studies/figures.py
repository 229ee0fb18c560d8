"""The studies' figures, drawn from their rows only (matplotlib's Agg canvas, no display)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

_POLICY_COLOURS = {
    "gmr": "#1f5fa8",
    "promp": "#b8522a",
    "dmp": "#4c9a2a",
    "gp": "#8a4fb0",
    "mlp": "#c9a227",
    "nearest": "#6b6b6b",
}


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(figure)
    return figure


def _finite(values: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def policy_figures(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """``policies.png``: held-out error and effectiveness per policy (all demonstrations), and
    both against the number of demonstrations."""
    figure = _figure(12, 8)
    (err_ax, eff_ax), (curve_err, curve_eff) = figure.subplots(2, 2)
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    sizes = sorted({r["n_demos"] for r in rows})
    full = max(sizes) if sizes else 0
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    for i, policy in enumerate(policies):
        colour = _POLICY_COLOURS.get(policy, "k")
        mine = [r for r in rows if r["policy"] == policy and r["n_demos"] == full]
        if mine:
            error = _finite([mine[0]["held_out_rms_mm"]])[0]
            err_ax.bar(i, 0.0 if np.isnan(error) else error, color=colour)
            if np.isnan(error):
                err_ax.text(i, 0.5, "too few\nto leave\none out", ha="center", fontsize=7)
            values = 100 * _finite([r["effectiveness"] for r in mine])
            eff_ax.scatter(i + rng.uniform(-0.15, 0.15, values.size), values, color=colour,
                           edgecolor="k", linewidth=0.5, zorder=3)  # fmt: skip
            eff_ax.hlines(np.nanmean(values), i - 0.3, i + 0.3, color="k", linewidth=2, zorder=4)
        ns, errs, effs = [], [], []
        for n in sizes:
            cell = [r for r in rows if r["policy"] == policy and r["n_demos"] == n]
            if cell:
                ns.append(n)
                errs.append(_finite([cell[0]["held_out_rms_mm"]])[0])
                effs.append(100 * np.nanmean(_finite([r["effectiveness"] for r in cell])))
        curve_err.plot(ns, errs, "o-", color=colour, label=policy)
        curve_eff.plot(ns, effs, "o-", color=colour, label=policy)
    for axis in (err_ax, eff_ax):
        axis.set_xticks(range(len(policies)), policies)
    err_ax.set_ylabel("held-out path error (mm, RMS)")
    err_ax.set_title(f"Leave-one-demonstration-out error ({full} demonstrations)")
    eff_ax.set_ylabel("dressing effectiveness (%)")
    eff_ax.set_title("Twin, tight garment, both arms (bar: mean)")
    eff_ax.axhline(100, color="0.8", linewidth=0.8, zorder=0)
    for axis in (curve_err, curve_eff):
        axis.set_xlabel("demonstrations trained on")
        axis.set_xticks(sizes)
        axis.legend(fontsize=8)
    curve_err.set_ylabel("path error on demonstrations left out (mm)")
    curve_err.set_title("Learning curve: path error")
    curve_eff.set_ylabel("mean effectiveness (%)")
    curve_eff.set_title("Learning curve: effectiveness on the twin")
    for axis in (err_ax, eff_ax, curve_err, curve_eff):
        axis.grid(alpha=0.3)
    figure.tight_layout()
    path = out / "policies.png"
    figure.savefig(str(path))
    return [path]


def arm_size_figures(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """``arm_sizes.png``: effectiveness over forearm × upper-arm length, one column per
    circumference, both arms above arm 1 alone (nominal shoulder); ``shoulders.png``: the
    shoulder configurations at the middle size."""
    from dresscapture.studies.armsizes import CIRCUMFERENCE_M, FOREARM_M, SHOULDERS, UPPER_ARM_M

    figure = _figure(13, 7.5)
    axes = figure.subplots(2, len(CIRCUMFERENCE_M), squeeze=False)
    image = None
    for i, arms in enumerate(("dual", "single")):
        for j, circumference in enumerate(CIRCUMFERENCE_M):
            grid = np.full((len(UPPER_ARM_M), len(FOREARM_M)), np.nan)
            for r in rows:
                if (
                    r["arms"] == arms
                    and r["shoulder"] == "nominal"
                    and np.isclose(r["circumference_m"], circumference)
                ):
                    a = int(np.argmin(np.abs(np.array(UPPER_ARM_M) - r["upper_arm_m"])))
                    b = int(np.argmin(np.abs(np.array(FOREARM_M) - r["forearm_m"])))
                    grid[a, b] = 100 * r["effectiveness"]
            axis = axes[i][j]
            image = axis.imshow(grid, origin="lower", vmin=0, vmax=110, cmap="viridis")
            for (a, b), value in np.ndenumerate(grid):
                text = "—" if np.isnan(value) else f"{value:.0f}"
                axis.text(b, a, text, ha="center", va="center",
                          color="w" if np.isnan(value) or value < 60 else "k")  # fmt: skip
            axis.set_xticks(range(len(FOREARM_M)), [f"{100 * v:.1f}" for v in FOREARM_M])
            axis.set_yticks(range(len(UPPER_ARM_M)), [f"{100 * v:.1f}" for v in UPPER_ARM_M])
            axis.set_xlabel("forearm (cm)")
            if j == 0:  # the rows share their upper-arm lengths
                axis.set_ylabel("upper arm (cm)")
            who = "both arms" if arms == "dual" else "arm 1 alone"
            axis.set_title(f"{who}, circumference {100 * circumference:.1f} cm", fontsize=9)
    if image is not None:
        figure.colorbar(image, ax=axes, label="dressing effectiveness (%)", shrink=0.8)
    figure.suptitle("Effectiveness over the ANSUR II 5th–95th percentile grid (— not run)",
                    fontsize=10)  # fmt: skip
    heat = out / "arm_sizes.png"
    figure.savefig(str(heat))

    figure = _figure(7, 4)
    axis = figure.subplots()
    names = list(SHOULDERS)
    for k, arms in enumerate(("dual", "single")):
        values = []
        for name in names:
            mine = [r["effectiveness"] for r in rows if r["arms"] == arms and r["shoulder"] == name
                    and np.isclose(r["forearm_m"], FOREARM_M[1])
                    and np.isclose(r["upper_arm_m"], UPPER_ARM_M[1])
                    and np.isclose(r["circumference_m"], CIRCUMFERENCE_M[1])]  # fmt: skip
            values.append(100 * np.mean(mine) if mine else np.nan)
        axis.bar(np.arange(len(names)) + (k - 0.5) * 0.38, values, width=0.38,
                 label="both arms" if arms == "dual" else "arm 1 alone")  # fmt: skip
    axis.set_xticks(range(len(names)), names)
    axis.set_ylabel("dressing effectiveness (%)")
    axis.set_title("Shoulder configurations at the middle arm size")
    axis.axhline(100, color="0.8", linewidth=0.8)
    axis.legend(fontsize=8)
    axis.grid(alpha=0.3)
    figure.tight_layout()
    shoulders = out / "shoulders.png"
    figure.savefig(str(shoulders))
    return [heat, shoulders]


_STRATEGY_COLOURS = {"static": "#b8522a", "replan": "#1f5fa8", "replan-10hz": "#4c9a2a"}


def motion_figures(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """``motion.png``: effectiveness against the elbow drift, the shoulder shift and the tremor
    per strategy, and re-planning against tracking latency."""
    figure = _figure(13, 8)
    (drift, shift), (tremor, latency) = figure.subplots(2, 2)

    def series(motion: str, strategy: str, lat: float = 0.0) -> tuple[list[float], list[float]]:
        amplitudes = sorted({r["amplitude"] for r in rows if r["motion"] == motion})
        xs, ys = [], []
        for a in amplitudes:
            values = [r["effectiveness"] for r in rows if r["motion"] == motion
                      and r["amplitude"] == a and r["strategy"] == strategy
                      and r["latency_s"] == lat]  # fmt: skip
            if values:
                xs.append(a)
                ys.append(100 * float(np.mean(values)))
        return xs, ys

    for strategy, colour in _STRATEGY_COLOURS.items():
        for axis, motion, scale in ((drift, "drift", 1.0), (shift, "shift", 100.0),
                                    (tremor, "tremor", 1000.0)):  # fmt: skip
            xs, ys = series(motion, strategy)
            still = [r["effectiveness"] for r in rows if r["motion"] == "none"
                     and r["strategy"] == strategy]  # fmt: skip
            if still:  # no motion: amplitude 0
                xs, ys = [0.0, *xs], [100 * float(np.mean(still)), *ys]
                order = np.argsort(xs)
                xs, ys = list(np.array(xs)[order]), list(np.array(ys)[order])
            axis.plot(np.array(xs) * scale, ys, "o-", color=colour, label=strategy)
    lats = sorted({r["latency_s"] for r in rows if r["motion"] == "drift" and r["amplitude"] == 10})
    for strategy in ("replan", "replan-10hz"):
        ys = []
        for lat in lats:
            values = [r["effectiveness"] for r in rows if r["motion"] == "drift"
                      and r["amplitude"] == 10 and r["strategy"] == strategy
                      and r["latency_s"] == lat]  # fmt: skip
            ys.append(100 * float(np.mean(values)) if values else np.nan)
        latency.plot(lats, ys, "o-", color=_STRATEGY_COLOURS[strategy], label=strategy)
    static = [r["effectiveness"] for r in rows if r["motion"] == "drift" and r["amplitude"] == 10
              and r["strategy"] == "static"]  # fmt: skip
    if static:
        latency.axhline(100 * float(np.mean(static)), color=_STRATEGY_COLOURS["static"],
                        linestyle="--", label="static")  # fmt: skip
    drift.set_xlabel("elbow drift over the sweep (deg)")
    shift.set_xlabel("shoulder shift (cm)")
    tremor.set_xlabel("tremor amplitude (mm; 4, 5, 6 Hz)")
    latency.set_xlabel("tracking latency (s), +10° drift")
    for axis in (drift, shift, tremor, latency):
        axis.set_ylabel("dressing effectiveness (%)")
        axis.axhline(90, color="0.6", linewidth=0.8, linestyle=":")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    figure.suptitle("Tight garment, both arms, GMR policy; the subject moves during the sweep",
                    fontsize=10)  # fmt: skip
    figure.tight_layout()
    path = out / "motion.png"
    figure.savefig(str(path))
    return [path]
