"""The app's policies: the store's newest is active (:mod:`dresscapture.session.policies`).

Retraining never overwrites: each run writes a new file (saved by the core with its provenance)
and the previous ones stay. Reading and writing the files is the core's
(:meth:`BimanualPolicy.save` / :meth:`BimanualPolicy.load`, ``dresscapture train``'s function).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from dresscapture.policy import BimanualPolicy
from dresscapture.session.policies import latest_policy, new_policy_path
from dresscapture.session.store import SessionStore
from ui.pages.training.training_panel import TrainFunction, TrainingOutcome
from ui.workers.training_process import TrainingProcess, demonstrations_of, train_store


def load_active(store: SessionStore) -> TrainingOutcome | None:
    """The active policy with its demonstrations, or ``None`` if the store has none yet."""
    path = latest_policy(store)
    if path is None:
        return None
    policy = BimanualPolicy.load(path)
    names = [d.name for d in policy.report.demonstrations]
    return TrainingOutcome(policy, demonstrations_of(store, names), path)


def trainer(store: SessionStore, process: TrainingProcess, seed: int = 0) -> TrainFunction:
    """The training panel's function: ``dresscapture train`` on the store, into a new file,
    run in the app's training ``process`` (not in a thread of the window: the fits and the
    held-out evaluation hold the interpreter lock for long stretches)."""

    def train(
        progress: Callable[[str, float], None],
        cancel: threading.Event,
        held_out: bool,
        garment: str,
    ) -> TrainingOutcome:
        output = new_policy_path(store)
        output.parent.mkdir(parents=True, exist_ok=True)
        saved, _, demos = process.run(
            train_store,
            str(store.root),
            str(output),
            seed,
            held_out,
            garment,
            progress=progress,
            cancel=cancel,
        )
        return TrainingOutcome(BimanualPolicy.load(saved), demos, Path(saved))

    return train
