"""Which backend the app runs on, and what the core offers for it.

Thin: every function here constructs or asks a core object (the MuJoCo twin, the real FR3 pair,
the synthetic backend, their scripted demonstrators and renderers) — the app holds no robot
logic of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dresscapture.errors import BackendError
from dresscapture.robots.base import Backend, Driver, Gripper, Mode
from ui.scene_view import RendererFactory

BackendKind = Literal["sim", "real", "synthetic"]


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

    def __post_init__(self) -> None:
        if self.kind not in ("sim", "real", "synthetic"):
            raise BackendError(f"unknown backend {self.kind!r}; use sim, real or synthetic")


def make_backend(choice: BackendChoice) -> Backend:
    """The (not yet connected) backend of ``choice``."""
    if choice.kind == "synthetic":
        from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig

        return SyntheticBackend(SyntheticConfig(seed=choice.seed))
    raise BackendError(
        f"the {choice.kind} backend is not available in this build yet; "
        "start the app with --backend synthetic"
    )


def has_expert(backend: Backend) -> bool:
    """Whether a scripted demonstrator exists for ``backend``."""
    return backend.info.kind in ("synthetic",)


def expert_for(backend: Backend, seed: int) -> Driver:
    """The scripted demonstrator of ``backend`` (touches the keypoints, then dresses)."""
    if backend.info.kind == "synthetic":
        from dresscapture.robots.synthetic_driver import SyntheticDresser

        return SyntheticDresser.for_seed(seed)
    raise BackendError(f"there is no scripted expert for the {backend.info.kind} backend")


def prepare_demonstration(backend: Backend) -> None:
    """Get the arms ready to be guided (grippers on the garment, guiding mode), as
    ``dresscapture record`` does."""
    for arm in range(len(backend.info.arms)):
        backend.gripper(arm, Gripper.GRASP)
    backend.set_mode(Mode.GUIDING)


def renderer_for(backend: Backend) -> RendererFactory | None:
    """A factory of the backend's offscreen renderer (the twin), or ``None`` if it has none."""
    return None
