"""The policies the ``policies`` study compares with the paper's GMM/GMR, by name.

The registry sits above both the paper's policy (:mod:`dresscapture.policy`) and the others
(:mod:`dresscapture.learning.alternatives`), which know nothing of each other.

Every policy trains from :class:`~dresscapture.learning.demonstration.Demonstration` s
(``train(demos, seed=...)``), generates both arms' paths for a posture as a
:class:`~dresscapture.learning.paths.GeneratedPath` (``generate(wrist, elbow, shoulder, ...)``)
and saves to / loads from an ``.npz`` model file with JSON metadata, never pickle
(``save(path)``, ``load(path)``; :func:`load_policy` reads any of them by its format):

* ``gmr``: the paper's three-GMM GMR (:class:`~dresscapture.policy.BimanualPolicy`);
* ``promp``: ProMPs conditioned on the elbow angle
  (:mod:`~dresscapture.learning.alternatives.promp`);
* ``dmp``: a DMP per arm, start and goal adapted to the posture
  (:mod:`~dresscapture.learning.alternatives.dmp`);
* ``gp``: Gaussian-process regression with the GMMs' inputs and outputs
  (:mod:`~dresscapture.learning.alternatives.regressions`);
* ``mlp``: a small neural network with the same inputs and outputs (the same module);
* ``nearest``: the demonstration nearest in elbow angle, replayed
  (:mod:`~dresscapture.learning.alternatives.promp`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from dresscapture.errors import LearningError, ModelFileError
from dresscapture.learning.alternatives import (
    DMPPolicy,
    GPPolicy,
    MLPPolicy,
    NearestPolicy,
    PathPolicy,
    ProMPPolicy,
    file_format,
)
from dresscapture.learning.demonstration import Demonstration
from dresscapture.policy import POLICY_FORMAT, BimanualPolicy

__all__ = ["MIN_DEMONSTRATIONS", "POLICY_NAMES", "PathPolicy", "load_policy", "train_policy"]

_CLASSES: dict[str, Any] = {
    "gmr": BimanualPolicy,
    "promp": ProMPPolicy,
    "dmp": DMPPolicy,
    "gp": GPPolicy,
    "mlp": MLPPolicy,
    "nearest": NearestPolicy,
}
POLICY_NAMES = tuple(_CLASSES)
#: Fewest demonstrations each policy trains from (the GMMs' BIC sweep needs three elbow angles).
MIN_DEMONSTRATIONS = {name: 3 if name == "gmr" else 2 for name in POLICY_NAMES}
_FORMATS: dict[str, Any] = {POLICY_FORMAT: BimanualPolicy, DMPPolicy.FORMAT: DMPPolicy} | {
    cls.format_name(): cls for cls in (ProMPPolicy, GPPolicy, MLPPolicy, NearestPolicy)
}


def train_policy(
    name: str, demos: Sequence[Demonstration], *, seed: int = 0, **settings: Any
) -> PathPolicy:
    """Train the policy called ``name`` (one of :data:`POLICY_NAMES`); ``settings`` go to its
    ``train`` (e.g. ``k_range`` of the GMR's BIC sweep)."""
    if name not in _CLASSES:
        raise LearningError(f"unknown policy {name!r}; choose one of {', '.join(POLICY_NAMES)}")
    if len(demos) < MIN_DEMONSTRATIONS[name]:
        raise LearningError(
            f"the {name} policy needs at least {MIN_DEMONSTRATIONS[name]} demonstrations, "
            f"got {len(demos)}"
        )
    policy: PathPolicy = _CLASSES[name].train(demos, seed=seed, **settings)
    return policy


def load_policy(path: str | os.PathLike[str]) -> PathPolicy:
    """Load a model file written by any of the policies' ``save``."""
    found = file_format(path)
    if found not in _FORMATS:
        raise ModelFileError(f"{path} is a {found!r} file, not a dressing policy")
    policy: PathPolicy = _FORMATS[found].load(path)
    return policy
