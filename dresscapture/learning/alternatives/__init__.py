"""Policies other than the paper's GMM/GMR, behind the interface of :class:`.base.PathPolicy`.

Every policy trains from :class:`~dresscapture.learning.demonstration.Demonstration` s
(``train(demos, seed=...)``), generates both arms' paths for a posture as a
:class:`~dresscapture.learning.paths.GeneratedPath` (``generate(wrist, elbow, shoulder, ...)``)
and saves to / loads from an ``.npz`` model file with JSON metadata, never pickle:

* :class:`ProMPPolicy`: ProMPs conditioned on the elbow angle (:mod:`.promp`);
* :class:`DMPPolicy`: a DMP per arm, start and goal adapted to the posture (:mod:`.dmp`);
* :class:`GPPolicy`: Gaussian-process regression with the GMMs' inputs and outputs
  (:mod:`.regressions`);
* :class:`MLPPolicy`: a small neural network with the same inputs and outputs
  (:mod:`.regressions`);
* :class:`NearestPolicy`: the demonstration nearest in elbow angle, replayed (:mod:`.promp`).

:mod:`dresscapture.studies.named_policies` names them, with the paper's, for the studies.
"""

from __future__ import annotations

from dresscapture.learning.alternatives.base import PathPolicy, file_format
from dresscapture.learning.alternatives.dmp import DMPPolicy
from dresscapture.learning.alternatives.promp import NearestPolicy, ProMPPolicy
from dresscapture.learning.alternatives.regressions import GPPolicy, MLPPolicy

__all__ = [
    "DMPPolicy",
    "GPPolicy",
    "MLPPolicy",
    "NearestPolicy",
    "PathPolicy",
    "ProMPPolicy",
    "file_format",
]
