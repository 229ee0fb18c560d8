"""Synthetic bimanual dressing demonstrations that follow the paper's shape.

Used by the tests and the headless pipeline where no recorded sessions exist. Each demonstration
is built from a plain physical picture, not from the model it will train:

* a seated person's arm in a plausible world pose (world z up, the person facing the robots
  along -x): forearm 0.26 m, upper arm 0.30 m, the elbow bent to the requested angle, the upper
  arm reaching forward and down, the arm plane rolled a little — all jittered per trial;
* the garment's armscye is a ring of a tight shirt's size (45 cm circumference, radius
  ``0.45 / 2 pi``) whose centre travels along the arm's axis: a little beyond the wrist, along
  the forearm, round the elbow (the corner rounded, the sleeve bulging out over the point of the
  elbow), along the upper arm to just short of the shoulder;
* the two grippers hold the ring at two opposite points, one on each side of the arm plane. The
  ring is tilted, so the leading gripper (arm 1) is a couple of centimetres ahead of the other
  one — more at the elbow, where the sleeve drags. Hence ``phi2`` follows ``phi1`` closely but
  not exactly;
* human variability per trial (tilt, ring size, bulge, start and end points, speed, pauses at
  both ends, a slow-down at the elbow, slow hand wobble) and white sensor noise per sample, at a
  recording rate of a few hundred Hz.

Along every demonstration ``phi`` falls monotonically from about ``+pi/2`` to about ``-pi/2``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from dresscapture.learning.demonstration import Demonstration

FloatArray = NDArray[np.float64]

#: Elbow angles of the paper's eight demonstrations, degrees.
PAPER_ELBOW_ANGLES_DEG = (120.94, 128.80, 129.60, 131.87, 136.36, 138.63, 143.17, 147.80)

FOREARM_LENGTH = 0.26  # m
UPPER_ARM_LENGTH = 0.30  # m
#: Armscye circumference of the paper's tight long-sleeve shirt, m.
TIGHT_ARMSCYE_CIRCUMFERENCE = 0.45
RING_RADIUS = TIGHT_ARMSCYE_CIRCUMFERENCE / (2.0 * np.pi)

_ELBOW_CORNER = 0.05  # half-length of the rounded corner of the ring's path at the elbow, m
_GRID = 1500  # resolution of the path along the arm before sampling in time


def _unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _rotate(v: FloatArray, axis: FloatArray, angle: float) -> FloatArray:
    """Rodrigues rotation of vector ``v`` about unit ``axis`` by ``angle`` radians."""
    return np.asarray(
        v * np.cos(angle)
        + np.cross(axis, v) * np.sin(angle)
        + axis * np.dot(axis, v) * (1.0 - np.cos(angle))
    )


def seated_arm(
    psi: float, *, rng: np.random.Generator | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Keypoints ``(wrist, elbow, shoulder)`` (each (3,), world, m) of a seated person's arm.

    The elbow angle is exactly ``psi`` (radians); ``rng`` jitters the pose (shoulder position by
    about 2 cm, upper-arm direction by about 5 deg, arm-plane roll by about 8 deg). Without
    ``rng`` the nominal pose is returned.
    """
    jitter = rng if rng is not None else None

    def j(scale: float, size: int | None = None) -> FloatArray:
        return np.asarray(jitter.normal(0.0, scale, size) if jitter is not None else 0.0 * scale)

    shoulder = np.array([0.70, 0.05, 0.95]) + j(0.02, 3)
    pitch = np.deg2rad(35.0) + j(np.deg2rad(5.0))  # upper arm below horizontal
    yaw = j(np.deg2rad(5.0))
    roll = np.deg2rad(15.0) + j(np.deg2rad(8.0))  # arm plane rolled from vertical
    down = np.array([-np.cos(pitch) * np.cos(yaw), -np.cos(pitch) * np.sin(yaw), -np.sin(pitch)])
    elbow = shoulder + UPPER_ARM_LENGTH * down
    horizontal = _unit(np.cross(down, np.array([0.0, 0.0, 1.0])))
    normal = _rotate(horizontal, down, float(roll))  # arm-plane normal
    # Forearm: rotate the elbow->shoulder direction by psi inside the arm plane; pick the sense
    # that lifts the hand (a person holding the arm out to be dressed).
    candidates = [_rotate(-down, normal, sign * psi) for sign in (1.0, -1.0)]
    forearm = max(candidates, key=lambda v: float(v[2]))
    wrist = elbow + FOREARM_LENGTH * forearm
    return wrist, elbow, shoulder


def _ring_centre(
    s: FloatArray, wrist: FloatArray, elbow: FloatArray, shoulder: FloatArray
) -> FloatArray:
    """Centre of the armscye at arc length ``s`` (m from the wrist) along the arm; (N, 3)."""
    fore = np.linalg.norm(wrist - elbow)
    d_fore = (elbow - wrist) / fore
    d_upper = _unit(shoulder - elbow)
    c = _ELBOW_CORNER
    before = wrist + np.minimum(s, fore - c)[:, None] * d_fore
    after = elbow + np.maximum(s - fore, c)[:, None] * d_upper
    # Quadratic Bezier through the corner: tangent-continuous at both ends.
    u = np.clip((s - (fore - c)) / (2.0 * c), 0.0, 1.0)[:, None]
    p0, p2 = elbow - c * d_fore, elbow + c * d_upper
    corner = (1 - u) ** 2 * p0 + 2 * u * (1 - u) * elbow + u**2 * p2
    return np.where(
        (s < fore - c)[:, None], before, np.where((s > fore + c)[:, None], after, corner)
    )


def synthetic_demonstration(
    psi: float,
    *,
    rng: np.random.Generator,
    name: str,
    rate_hz: float = 250.0,
    noise: float = 3e-4,
    variability: float = 1.0,
) -> Demonstration:
    """One synthetic demonstration at elbow angle ``psi`` (radians).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of all variability (pose, motion, noise).
    name : str
        The demonstration's name.
    rate_hz : float
        Sampling rate of the "recording".
    noise : float
        Standard deviation of the white sensor noise per axis, metres.
    variability : float
        Scale of the trial-to-trial human variability of the path (tilts, ring size, bulge,
        start and end points, wobble); 0 gives the nominal path of the posture. The arm's world
        pose, the timing and the sensor noise are not affected.
    """
    v = float(variability)

    def uniform(lo: float, hi: float) -> float:
        return 0.5 * (lo + hi) + v * (float(rng.uniform(lo, hi)) - 0.5 * (lo + hi))

    def normal(std: float) -> float:
        return v * float(rng.normal(0.0, std))

    wrist, elbow, shoulder = seated_arm(psi, rng=rng)
    fore, upper = FOREARM_LENGTH, UPPER_ARM_LENGTH
    s_start = uniform(-0.03, 0.005)  # start a little beyond (or at) the wrist
    s_end = fore + upper - uniform(0.005, 0.035)  # stop just short of the shoulder
    s = np.linspace(s_start, s_end, _GRID)
    centre = _ring_centre(s, wrist, elbow, shoulder)

    z_axis = _unit(np.cross(wrist - elbow, shoulder - elbow))  # arm-plane normal
    tangent = _unit(np.gradient(centre, s, axis=0))
    outward = _unit(np.cross(tangent, z_axis))  # in the arm plane, perpendicular to the path
    # Orient "outward" away from the inside of the elbow (towards the point of the elbow).
    inside = 0.5 * (wrist + shoulder) - elbow
    outward *= -np.sign(np.einsum("ij,j->i", outward, inside))[:, None]

    at_elbow = np.exp(-(((s - fore) / 0.06) ** 2))
    centre = centre + uniform(0.010, 0.015) * at_elbow[:, None] * outward  # sleeve bulge

    def wobble(amplitude: float) -> FloatArray:
        """Slow hand wobble along the path: a few random sinusoids in s, shape (_GRID,)."""
        total = np.zeros_like(s)
        for wavelength in rng.uniform(0.08, 0.30, size=3):
            total += np.sin(2 * np.pi * s / wavelength + rng.uniform(0, 2 * np.pi))
        return v * amplitude * total / 3.0

    centre = centre + (wobble(0.0015)[:, None] * z_axis + wobble(0.0015)[:, None] * outward)
    radius = RING_RADIUS * (1.0 + normal(0.02))
    tilt_along = np.deg2rad(uniform(4.0, 9.0) + uniform(2.0, 6.0) * at_elbow)
    tilt_out = np.deg2rad(normal(2.0))

    def grip(sign: float, extra_tilt: FloatArray, extra_out: float) -> FloatArray:
        along = tilt_along + extra_tilt
        out = tilt_out + extra_out
        direction = (
            np.cos(along)[:, None] * (np.cos(out) * z_axis + np.sin(out) * outward)
            + np.sin(along)[:, None] * tangent
        )
        return np.asarray(centre + sign * radius * direction)

    # Arm 1 holds the ring above the arm plane and leads; arm 2 holds the opposite point.
    arm1 = grip(1.0, np.deg2rad(wobble(1.5)), 0.0)
    arm2 = grip(-1.0, np.deg2rad(wobble(1.5)), float(np.deg2rad(normal(2.0))))
    for arm in (arm1, arm2):
        arm += wobble(0.001)[:, None] * outward

    # Time law: pauses at both ends, minimum-jerk progress, slower round the elbow.
    speed = 1.0 - 0.5 * at_elbow
    warped = np.concatenate([[0.0], np.cumsum(0.5 * (1 / speed[1:] + 1 / speed[:-1]) * np.diff(s))])
    warped /= warped[-1]
    duration = (s_end - s_start) / rng.uniform(0.05, 0.08)
    hold_start, hold_end = rng.uniform(0.3, 0.8, size=2)
    times = np.arange(0.0, hold_start + duration + hold_end, 1.0 / rate_hz)
    tau = np.clip((times - hold_start) / duration, 0.0, 1.0)
    progress = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)  # minimum jerk, 0 -> 1
    s_of_t = np.interp(progress, warped, s)

    def sample(path: FloatArray) -> FloatArray:
        clean = np.column_stack([np.interp(s_of_t, s, path[:, axis]) for axis in range(3)])
        return np.asarray(clean + rng.normal(0.0, noise, clean.shape))

    return Demonstration(
        wrist=wrist,
        elbow=elbow,
        shoulder=shoulder,
        arm1=sample(arm1),
        arm2=sample(arm2),
        times=times,
        name=name,
    )


def synthetic_demonstrations(
    psi_deg: Sequence[float] = PAPER_ELBOW_ANGLES_DEG,
    *,
    seed: int = 0,
    rate_hz: float = 250.0,
    noise: float = 3e-4,
    variability: float = 1.0,
) -> list[Demonstration]:
    """Synthetic demonstrations at the given elbow angles (degrees), reproducible for ``seed``.

    Each demonstration draws from its own child of ``SeedSequence(seed)``, so demonstration ``i``
    is the same whatever the other angles are. Names are ``synthetic-<i>-psi<angle>``.
    """
    children = np.random.SeedSequence(seed).spawn(len(psi_deg))
    return [
        synthetic_demonstration(
            float(np.deg2rad(angle)),
            rng=np.random.default_rng(child),
            name=f"synthetic-{index:02d}-psi{angle:.2f}",
            rate_hz=rate_hz,
            noise=noise,
            variability=variability,
        )
        for index, (angle, child) in enumerate(zip(psi_deg, children, strict=True))
    ]
