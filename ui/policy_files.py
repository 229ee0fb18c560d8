"""The app's policies: the store's newest is active (:mod:`dresscapture.session.policies`).

Retraining never overwrites: each run writes a new file (saved by the core with its provenance)
and the previous ones stay. Reading and writing the files is the core's
(:meth:`BimanualPolicy.save` / :meth:`BimanualPolicy.load`, ``dresscapture train``'s function).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

from dresscapture.errors import SessionError
from dresscapture.learning.sweep import default_workers, warm_up
from dresscapture.policy import BimanualPolicy, Demonstration
from dresscapture.session.policies import latest_policy, new_policy_path
from dresscapture.session.reader import read_session
from dresscapture.session.store import SessionStore
from dresscapture.session.training import demonstration_from_session, train_from_store
from ui.training_panel import TrainingOutcome


def demonstrations_of(store: SessionStore, session_ids: Sequence[str]) -> list[Demonstration]:
    """The demonstrations of the named sessions that are still in the store (for plots)."""
    demos = []
    for session_id in session_ids:
        try:
            demos.append(demonstration_from_session(read_session(store.path_of(session_id))))
        except SessionError:
            continue  # moved out or broken since: the plots show the others
    return demos


def load_active(store: SessionStore) -> TrainingOutcome | None:
    """The active policy with its demonstrations, or ``None`` if the store has none yet."""
    path = latest_policy(store)
    if path is None:
        return None
    policy = BimanualPolicy.load(path)
    names = [d.name for d in policy.report.demonstrations]
    return TrainingOutcome(policy, demonstrations_of(store, names), path)


def prepare_training() -> None:
    """Everything the first retrain would otherwise do first, now (the window runs it in the
    background at start-up): load the smoothing library and start the fit workers. Loading
    extension modules holds the interpreter lock, which would stall the window mid-training."""
    import statsmodels.nonparametric.smoothers_lowess  # noqa: F401 - loaded for its side effect

    warm_up(default_workers())


def trainer(
    store: SessionStore, seed: int = 0
) -> Callable[[Callable[[str, float], None], threading.Event, bool], TrainingOutcome]:
    """The training panel's function: ``dresscapture train`` on the store, into a new file.

    The GMM fits run in the sweep's worker processes (the window starts them at start-up), not
    in the app's process: a fit holds the interpreter lock for tens of milliseconds at a time,
    which would stall the window."""

    def train(
        progress: Callable[[str, float], None], cancel: threading.Event, held_out: bool
    ) -> TrainingOutcome:
        output = new_policy_path(store)
        output.parent.mkdir(parents=True, exist_ok=True)
        run = train_from_store(
            store,
            output,
            seed=seed,
            on_session=lambda session_id: progress(f"read {session_id}", 0.0),
            progress=progress,
            cancel=cancel,
            held_out=held_out,
            workers=default_workers(),  # the fits in worker processes, started at app start
        )
        policy: BimanualPolicy = run.policy
        return TrainingOutcome(policy, demonstrations_of(store, run.sessions), run.output)

    return train
