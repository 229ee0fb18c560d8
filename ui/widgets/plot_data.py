"""What the result plots show, computed from the core's objects: a policy's BIC sweeps, GMR
mean ±2σ and r / θ surfaces (training page), a generated path over the demonstrations (replay
page). Pure functions of arrays in display units (cm, degrees); no widget here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dresscapture.policy import BimanualPolicy, Demonstration, GeneratedPath
from ui.widgets.band_plots import CurvePanel, demo_series
from ui.widgets.training_plots import BicSweep, HeatMap

DEG = 180.0 / np.pi

GMM_TITLES = {
    "gmm1": "GMM1 (ψ, φ1) → (r1, θ1)",
    "gmm2": "GMM2 (ψ, φ2) → (r2, θ2)",
    "gmm3": "GMM3 (ψ, φ1) → φ2",
}


#: Plots of :func:`mean_band_panels` (r1, θ1, φ2, r2, θ2) and of :func:`heat_maps` (r, θ per arm).
MEAN_BAND_PANELS = 5
HEAT_MAPS = 4


def bic_sweeps(policy: BimanualPolicy) -> list[BicSweep]:
    """The policy's training report as one :class:`BicSweep` per GMM (held-out error in mm)."""
    sweeps = []
    for model in policy.report.models:
        held = None if model.held_out is None else {k: 1e3 * v for k, v in model.held_out.items()}
        sweeps.append(
            BicSweep(GMM_TITLES.get(model.name, model.name), model.bic, model.chosen_k, held)
        )
    return sweeps


def mean_band_panels(
    policy: BimanualPolicy, demos: Sequence[Demonstration], psi: float, n: int = 181
) -> list[CurvePanel]:
    """Mean ±2σ of the three GMRs at elbow angle ``psi`` (rad), with every demonstration."""
    series = [demo_series(d) for d in demos]
    phi = np.linspace(np.pi / 2, -np.pi / 2, n)
    query = np.column_stack([np.full(n, psi), phi])
    gmrs = policy.gmrs
    m1, c1 = gmrs["gmm1"].predict(query)
    m2, c2 = gmrs["gmm2"].predict(query)
    m3, c3 = gmrs["gmm3"].predict(query)
    s1, s2, s3 = (np.sqrt(np.diagonal(c, axis1=1, axis2=2)) for c in (c1, c2, c3))
    x = phi * DEG
    panels = []
    for arm, mean, std in ((0, m1, s1), (1, m2, s2)):
        i = arm + 1
        demo_r = [(s[arm, :, 2] * DEG, s[arm, :, 0] * 100) for s in series]
        demo_t = [(s[arm, :, 2] * DEG, s[arm, :, 1] * DEG) for s in series]
        panels.append(
            CurvePanel(
                f"r{i} over φ{i}",
                f"φ{i} (deg)",
                f"r{i} (cm)",
                demo_r,
                x,
                mean[:, 0] * 100,
                std[:, 0] * 100,
                arm,
            )
        )
        panels.append(
            CurvePanel(
                f"θ{i} over φ{i}",
                f"φ{i} (deg)",
                f"θ{i} (deg)",
                demo_t,
                x,
                mean[:, 1] * DEG,
                std[:, 1] * DEG,
                arm,
            )
        )
    demo_p = [(s[0, :, 2] * DEG, s[1, :, 2] * DEG) for s in series]
    panels.insert(
        2,
        CurvePanel(
            "φ2 over φ1 (arm coupling)",
            "φ1 (deg)",
            "φ2 (deg)",
            demo_p,
            x,
            m3[:, 0] * DEG,
            s3[:, 0] * DEG,
            1,
        ),
    )
    return panels


def heat_maps(policy: BimanualPolicy, n_phi: int = 91, n_psi: int = 41) -> list[HeatMap]:
    """r and θ of both arms over a (φ, ψ) grid covering the trained ψ range ±5°."""
    lo, hi = policy.psi_range
    margin = np.deg2rad(5.0)
    psi = np.linspace(lo - margin, hi + margin, n_psi)
    phi = np.linspace(-np.pi / 2, np.pi / 2, n_phi)
    grid_psi, grid_phi = np.meshgrid(psi, phi, indexing="ij")
    query = np.column_stack([grid_psi.ravel(), grid_phi.ravel()])
    maps = []
    trained = (lo * DEG, hi * DEG)
    for i, name in ((1, "gmm1"), (2, "gmm2")):
        mean, _ = policy.gmrs[name].predict(query)
        r = mean[:, 0].reshape(n_psi, n_phi) * 100
        theta = mean[:, 1].reshape(n_psi, n_phi) * DEG
        axis = f"φ{i} (deg)"
        for title, unit, values in ((f"r{i}", "cm", r), (f"θ{i}", "deg", theta)):
            maps.append(
                HeatMap(
                    f"{title}(φ{i}, ψ) — dashed: trained ψ range",
                    unit,
                    phi * DEG,
                    psi * DEG,
                    values,
                    trained,
                    axis,
                )
            )
    return maps


def preview_panels(
    path: GeneratedPath, demos: list[Demonstration], measured: np.ndarray | None = None
) -> list[CurvePanel]:
    """r / θ over φ of each arm and the φ coupling: the generated path (±2σ) over the demos.

    ``measured`` is the executed path in the posture's frame, shape (A, K, 3) (r, θ, φ).
    """
    series = [demo_series(d) for d in demos]
    panels = []
    std = np.sqrt(np.diagonal(path.spherical_covariances, axis1=2, axis2=3))  # (A, n, 3)
    for arm in range(path.n_arms):
        i = arm + 1
        phi = path.spherical[arm, :, 2] * DEG
        for column, name, unit, scale in ((0, "r", "cm", 100.0), (1, "θ", "deg", DEG)):
            demo = [(s[arm, :, 2] * DEG, s[arm, :, column] * scale) for s in series]
            shown = None
            if measured is not None and arm < measured.shape[0]:
                shown = (measured[arm, :, 2] * DEG, measured[arm, :, column] * scale)
            panels.append(
                CurvePanel(
                    f"{name}{i} over φ{i}",
                    f"φ{i} (deg)",
                    f"{name}{i} ({unit})",
                    demo,
                    phi,
                    path.spherical[arm, :, column] * scale,
                    std[arm, :, column] * scale,
                    arm,
                    shown,
                    "generated ±2σ",
                )
            )
    if path.n_arms == 2:
        demo = [(s[0, :, 2] * DEG, s[1, :, 2] * DEG) for s in series]
        shown = None
        if measured is not None and measured.shape[0] == 2:
            shown = (measured[0, :, 2] * DEG, measured[1, :, 2] * DEG)
        panels.insert(
            2,
            CurvePanel(
                "φ2 over φ1 (arm coupling)",
                "φ1 (deg)",
                "φ2 (deg)",
                demo,
                path.spherical[0, :, 2] * DEG,
                path.spherical[1, :, 2] * DEG,
                std[1, :, 2] * DEG,
                1,
                shown,
                "generated ±2σ",
            ),
        )
    return panels
