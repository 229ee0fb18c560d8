"""The paper's experiment as data: the postures of its eight demonstrations and its Table I.

Every trial of Table I is kept (elbow angle and effectiveness, in the paper's order), so a run
at the paper's own postures (``dresscapture evaluate --paper-postures``) sets each trial beside
the paper's, and the cells' means and standard deviations are computed here from the rows.
"""

from __future__ import annotations

import numpy as np

#: Elbow angles of the paper's eight demonstrations, degrees.
PAPER_DEMO_PSI_DEG = (120.94, 128.80, 129.60, 131.87, 136.36, 138.63, 143.17, 147.80)
#: Table I's conditions and trial counts: (garment, arms, trials).
CONDITIONS = (
    ("tight", "dual", 12),
    ("tight", "single", 12),
    ("loose", "dual", 8),
    ("loose", "single", 8),
)
#: The paper's Table I, per condition: (elbow angle psi in degrees, effectiveness in %) of each
#: trial, in the paper's order. The loose columns share their postures.
_LOOSE_PSI = (136.2, 129.5, 139.7, 130.4, 129.5, 142.6, 141.5, 132.2)
PAPER_TABLE: dict[tuple[str, str], tuple[tuple[float, float], ...]] = {
    ("tight", "dual"): tuple(zip(
        (125.7, 137.4, 132.5, 139.6, 138.9, 120.3, 147.3, 129.8, 144.9, 132.8, 134.1, 142.2),
        (89, 100, 90, 84, 95, 97, 96, 87, 96, 92, 93, 96), strict=True,
    )),
    ("tight", "single"): tuple(zip(
        (130.9, 132.8, 141.8, 141.9, 140.3, 139.8, 143.1, 125.6, 124.9, 127.0, 150.6, 137.3),
        (62, 61, 66, 59, 50, 0, 71, 53, 70, 68, 67, 80), strict=True,
    )),
    ("loose", "dual"): tuple(zip(_LOOSE_PSI, (94, 89, 92, 88, 92, 100, 100, 95), strict=True)),
    ("loose", "single"): tuple(zip(_LOOSE_PSI, (71, 58, 64, 52, 58, 72, 64, 72), strict=True)),
}  # fmt: skip
#: The paper's mean effectiveness per condition (Table I), fractions.
PAPER_MEANS = {
    key: float(np.mean([res for _, res in rows])) / 100.0 for key, rows in PAPER_TABLE.items()
}
#: ... and the sample standard deviation (ddof 1, as the twin's summary), fractions.
PAPER_STDS = {
    key: float(np.std([res for _, res in rows], ddof=1)) / 100.0
    for key, rows in PAPER_TABLE.items()
}
