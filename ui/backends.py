"""Which backend the app runs on, and what the core offers for it.

Thin: every function here constructs or asks a core object (the MuJoCo twin, the real FR3 pair,
the synthetic backend, their scripted demonstrators and renderers) — the app holds no robot
logic of its own.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from dresscapture.capture import Recorder
from dresscapture.errors import BackendError
from dresscapture.robots.base import Backend, Mode, grasp_garment
from dresscapture.sim.render import OrbitCamera
from ui.workers.recording import Procedure
from ui.workers.render_worker import RendererFactory

BackendKind = Literal["sim", "real", "synthetic"]
#: Hears the step a scripted demonstration begins (a sentence, e.g. "dressing").
PhaseReport = Callable[[str], None]


@dataclass(frozen=True)
class BackendChoice:
    """What to connect to.

    Attributes
    ----------
    kind : ``"sim"`` (the MuJoCo twin), ``"real"`` (two FR3 arms) or ``"synthetic"``
    garment : ``"tight"`` or ``"loose"`` (the twin's garment)
    psi_deg : float
        The twin subject's elbow angle, degrees.
    seed : int
    """

    kind: BackendKind = "sim"
    garment: str = "tight"
    psi_deg: float = 135.0
    seed: int = 0
    realtime: bool = True
    """The twin paces its physics at wall-clock time (False: as fast as it is read); the real
    pair requires a realtime kernel (False: simulated servers only)."""
    robot_file: Path | None = None
    """The real pair's robot file (hosts, calibration; ``dresscapture robot init`` writes one)."""

    def __post_init__(self) -> None:
        if self.kind not in ("sim", "real", "synthetic"):
            raise BackendError(f"unknown backend {self.kind!r}; use sim, real or synthetic")


def make_backend(choice: BackendChoice) -> Backend:
    """The (not yet connected) backend of ``choice``."""
    if choice.kind == "synthetic":
        from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig

        return SyntheticBackend(SyntheticConfig(seed=choice.seed))
    if choice.kind == "sim":
        from dresscapture.sim.backend import SimBackend, SimConfig

        config = SimConfig.posture(
            choice.psi_deg, choice.garment, realtime=choice.realtime, seed=choice.seed
        )
        return SimBackend(config)
    from dresscapture.cli.robot import open_pair

    if choice.robot_file is None:
        raise BackendError(
            "the real arms need a robot file: start with --robots FILE "
            "(`dresscapture robot init FILE` writes one to fill in)"
        )
    namespace = argparse.Namespace(robots=choice.robot_file, no_realtime=not choice.realtime)
    backend, _ = open_pair(namespace)  # the same call as `dresscapture replay` and `robot check`
    return backend


def has_expert(backend: Backend) -> bool:
    """Whether a scripted demonstrator exists for ``backend``."""
    return backend.info.kind in ("synthetic", "sim")


def expert_procedure(
    backend: Backend, seed: int, touch: bool = True, on_phase: PhaseReport | None = None
) -> Procedure:
    """The scripted demonstration of ``backend``, run on a started recorder — the same
    function ``dresscapture record`` runs. The twin's expert touches the keypoints (unless
    ``touch`` is False and the recording reuses keypoints measured before), grasps the garment
    and dresses, then the twin measures the dressing effectiveness into the trial's annotation;
    ``on_phase`` hears each step as it begins. Returns a line for the operator."""
    if backend.info.kind == "synthetic":
        from dresscapture.robots.synthetic_driver import SyntheticDresser

        def dress(recorder: Recorder) -> str:
            recorder.set_driver(SyntheticDresser.for_seed(seed))
            recorder.wait()
            return "the scripted demonstration finished"

        return dress
    if backend.info.kind == "sim":
        from dresscapture.capture.twin import record_twin_demonstration

        def demonstrate(recorder: Recorder) -> str:
            measured = record_twin_demonstration(
                backend,  # type: ignore[arg-type]
                recorder,
                seed=seed,
                touch=touch,
                on_phase=None if on_phase is None else (lambda phase: on_phase(phase.value)),
            )
            return "stopped before the demonstration ended" if measured is None else str(measured)

        return demonstrate
    raise BackendError(f"there is no scripted expert for the {backend.info.kind} backend")


def prepare_demonstration(backend: Backend) -> None:
    """Get the arms ready to be guided, as ``dresscapture record`` does: grippers on the garment
    (except on the twin, whose expert and teleoperator grasp it at its grasp points), guiding
    mode. Raises :class:`BackendError` naming each arm whose hand closed on nothing."""
    if backend.info.kind != "sim":
        grasp_garment(backend)  # refuses to go on when a hand closed on nothing
    backend.set_mode(Mode.GUIDING)


class _TwinFrames:
    """The twin's renderer drawing the backend's newest snapshot (made in the render thread)."""

    def __init__(self, backend: Backend, width: int, height: int) -> None:
        from dresscapture.sim.render import Renderer

        self._backend = backend
        self._renderer = Renderer(backend.scene.model, width=width, height=height)  # type: ignore[attr-defined]

    def render(self, camera: OrbitCamera) -> NDArray[np.uint8]:
        self._renderer.camera = camera
        return self._renderer.render(self._backend.snapshot())  # type: ignore[attr-defined]

    def close(self) -> None:
        self._renderer.close()


def renderer_for(backend: Backend) -> RendererFactory | None:
    """A factory of the backend's offscreen renderer (the twin), or ``None`` if it has none."""
    if backend.info.kind != "sim":
        return None
    return lambda width, height: _TwinFrames(backend, width, height)


def no_view_reason(backend: Backend | None) -> str:
    """What the 3-D view says when ``backend`` has no renderer."""
    if backend is None:
        return "no backend connected"
    if backend.info.kind == "real":
        return "the real arms have no 3-D view here: watch the arms themselves"
    return f"the {backend.info.kind} backend has no 3-D scene (the MuJoCo twin has one)"
