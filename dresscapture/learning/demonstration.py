"""Bimanual demonstrations and their preparation for training.

A :class:`Demonstration` is one recorded dressing trial: the arm's keypoints and both grippers'
world positions over time. :func:`prepare` turns it into the samples the three GMMs learn from:
spherical coordinates in the trial's own dressing frame, LOWESS-smoothed as functions of the
azimuth, and resampled evenly in azimuth, so a slow or fast operator, a pause, or a 1 kHz
recording all weigh the same in the model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import GeometryError, LearningError
from dresscapture.geometry import DressingFrame
from dresscapture.smoothing import DEFAULT_FRAC, bin_means, lowess_on_grid

FloatArray = NDArray[np.float64]

#: Fewest samples a demonstration may have.
MIN_SAMPLES = 20

#: How far from +-pi/2 (radians) a demonstration's azimuth may start and end. The paper's
#: demonstrations run from about +pi/2 at the wrist to about -pi/2 at the shoulder.
SWEEP_TOLERANCE = np.pi / 4

#: Azimuth bins per resampled row: the recording is first averaged in ``BINS_PER_ROW * n`` bins
#: of azimuth, then LOWESS-smoothed (see :mod:`dresscapture.smoothing`).
BINS_PER_ROW = 4

#: Fraction of the samples at each end used to judge where the azimuth starts and ends.
_END_FRACTION = 0.05


def _read_only(array: FloatArray) -> FloatArray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One bimanual dressing demonstration in world coordinates.

    Parameters
    ----------
    wrist, elbow, shoulder : array-like, shape (3,)
        The person's arm keypoints, metres.
    arm1, arm2 : array-like, shape (T, 3)
        End-effector positions of robot arm 1 and arm 2 at the same T instants, metres.
    times : array-like, shape (T,), optional
        Sample times in seconds, strictly increasing.
    name : str
        What identifies the trial — the session id for a recorded session. Policy files record
        it as provenance, and errors about this demonstration quote it.

    Raises
    ------
    LearningError
        On wrong shapes, fewer than :data:`MIN_SAMPLES` samples, NaN/inf samples, times that do
        not increase, or keypoints that define no dressing frame (coincident, collinear, NaN).
    """

    wrist: FloatArray
    elbow: FloatArray
    shoulder: FloatArray
    arm1: FloatArray
    arm2: FloatArray
    times: FloatArray | None = None
    name: str = "demonstration"
    frame: DressingFrame = field(init=False, repr=False)

    def __post_init__(self) -> None:
        label = f"demonstration {self.name!r}"
        arms = {}
        for arm_name in ("arm1", "arm2"):
            samples = np.array(getattr(self, arm_name), dtype=np.float64)
            if samples.ndim != 2 or samples.shape[1] != 3:
                raise LearningError(
                    f"{label}: {arm_name} must have shape (T, 3), got {samples.shape}"
                )
            if samples.shape[0] < MIN_SAMPLES:
                raise LearningError(
                    f"{label}: {arm_name} has {samples.shape[0]} samples, at least {MIN_SAMPLES} "
                    "are needed — was the recording stopped right after it started?"
                )
            bad = np.flatnonzero(~np.all(np.isfinite(samples), axis=1))
            if bad.size:
                raise LearningError(
                    f"{label}: {arm_name} has {bad.size} NaN/inf samples (first at index "
                    f"{int(bad[0])}); drop those samples or record the trial again"
                )
            arms[arm_name] = _read_only(samples)
        if arms["arm1"].shape != arms["arm2"].shape:
            raise LearningError(
                f"{label}: arm1 and arm2 must be sampled at the same instants, got "
                f"{arms['arm1'].shape[0]} and {arms['arm2'].shape[0]} samples"
            )
        if self.times is not None:
            times = np.array(self.times, dtype=np.float64)
            if times.shape != (arms["arm1"].shape[0],):
                raise LearningError(
                    f"{label}: times must have shape ({arms['arm1'].shape[0]},), got {times.shape}"
                )
            if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
                raise LearningError(f"{label}: times must be finite and strictly increasing")
            object.__setattr__(self, "times", _read_only(times))
        try:
            frame = DressingFrame.from_keypoints(self.wrist, self.elbow, self.shoulder)
        except GeometryError as error:
            raise LearningError(f"{label}: {error}") from error
        object.__setattr__(self, "wrist", frame.wrist)
        object.__setattr__(self, "elbow", frame.elbow)
        object.__setattr__(self, "shoulder", frame.shoulder)
        object.__setattr__(self, "arm1", arms["arm1"])
        object.__setattr__(self, "arm2", arms["arm2"])
        object.__setattr__(self, "frame", frame)

    @property
    def psi(self) -> float:
        """Elbow angle of the demonstrated posture, radians."""
        return self.frame.psi

    @property
    def n_samples(self) -> int:
        """Number of recorded instants T."""
        return int(self.arm1.shape[0])

    def spherical(self) -> tuple[FloatArray, FloatArray]:
        """Both arms in the demonstration's dressing frame: two (T, 3) arrays ``r, theta, phi``."""
        return self.frame.to_spherical(self.arm1), self.frame.to_spherical(self.arm2)


@dataclass(frozen=True, eq=False)
class PreparedDemonstration:
    """A demonstration smoothed and resampled for the three GMMs.

    ``gmm1`` rows are ``(psi, phi1, r1, theta1)``, ``gmm2`` rows ``(psi, phi2, r2, theta2)``,
    ``gmm3`` rows ``(psi, phi1, phi2)``; each has ``n`` rows evenly spaced in its azimuth, from
    the largest to the smallest azimuth the demonstration reached. Radians and metres.
    """

    name: str
    psi: float
    frame: DressingFrame
    n_samples: int
    gmm1: FloatArray
    gmm2: FloatArray
    gmm3: FloatArray


def _check_sweep(phi: FloatArray, label: str, arm_name: str) -> None:
    m = max(1, round(_END_FRACTION * phi.size))
    start, end = float(np.median(phi[:m])), float(np.median(phi[-m:]))
    if start < np.pi / 2 - SWEEP_TOLERANCE or end > -np.pi / 2 + SWEEP_TOLERANCE:
        raise LearningError(
            f"{label}: the azimuth phi of {arm_name} runs from {np.rad2deg(start):.0f} deg to "
            f"{np.rad2deg(end):.0f} deg, but a dressing demonstration sweeps the arm from about "
            f"+90 deg (wrist) to about -90 deg (shoulder), within "
            f"{np.rad2deg(SWEEP_TOLERANCE):.0f} deg at each end — was the trial cut short, or "
            "were the wrist/elbow/shoulder keypoints captured on another arm or swapped?"
        )


def prepare(
    demo: Demonstration, *, n: int = 100, frac: float = DEFAULT_FRAC
) -> PreparedDemonstration:
    """Check the azimuth sweep, average in azimuth bins, LOWESS-smooth and resample.

    Parameters
    ----------
    demo : Demonstration
    n : int
        Samples per GMM after resampling (evenly spaced in the input azimuth).
    frac : float
        LOWESS fraction (see :mod:`dresscapture.smoothing`).

    Raises
    ------
    LearningError
        If either arm's azimuth does not sweep from about +pi/2 to about -pi/2.
    """
    label = f"demonstration {demo.name!r}"
    sph1, sph2 = demo.spherical()
    r1, theta1, phi1 = sph1.T
    r2, theta2, phi2 = sph2.T
    _check_sweep(phi1, label, "arm 1")
    _check_sweep(phi2, label, "arm 2")
    psi = np.full(n, demo.psi)

    def smoothed(x: FloatArray, *series: FloatArray) -> FloatArray:
        """(n, 1 + len(series)): an even grid over ``x`` and each series' LOWESS fit on it."""
        x_bins, y_bins = bin_means(x, np.column_stack(series), BINS_PER_ROW * n)
        grid = np.linspace(x_bins[-1], x_bins[0], n)  # falling, as phi along the demonstration
        fits = [lowess_on_grid(x_bins, y_bins[:, j], grid, frac=frac) for j in range(len(series))]
        return np.column_stack([grid, *fits])

    by_phi1 = smoothed(phi1, r1, theta1, phi2)
    gmm1 = np.column_stack([psi, by_phi1[:, :3]])
    gmm3 = np.column_stack([psi, by_phi1[:, 0], by_phi1[:, 3]])
    gmm2 = np.column_stack([psi, smoothed(phi2, r2, theta2)])
    for array in (gmm1, gmm2, gmm3):
        array.setflags(write=False)
    return PreparedDemonstration(
        name=demo.name,
        psi=demo.psi,
        frame=demo.frame,
        n_samples=demo.n_samples,
        gmm1=gmm1,
        gmm2=gmm2,
        gmm3=gmm3,
    )
