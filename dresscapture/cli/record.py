"""``dresscapture record``: record trials from a backend into the session store.

One MCAP file per trial. The synthetic backend is guided by the synthetic dresser (it touches
the keypoints, then dresses); the twin by its scripted expert. A recording ends when the driver
finishes, after ``--duration`` seconds, or on Ctrl-C (recorded as a stop-button event).

Example::

    $ dresscapture record --backend synthetic --store sessions --duration 20 --trials 3
    $ dresscapture record --backend sim --store sessions --garment loose
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from tqdm import tqdm

from dresscapture.capture import Recorder, RecordingResult, prepare_recording_process
from dresscapture.errors import BackendError
from dresscapture.robots.base import Backend, Driver, Gripper, Mode
from dresscapture.session.live import CaptureState, LiveUpdate
from dresscapture.session.records import EndReason, EventKind, Garment, Subject, TrialInfo
from dresscapture.session.store import SessionStore, resolve_store

_log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``record`` command."""
    parser = subparsers.add_parser(
        "record",
        help="record trials into the session store (one MCAP file per trial)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--backend", choices=("sim", "synthetic"), required=True)
    parser.add_argument(
        "--store", help="session store folder (default $DRESSCAPTURE_STORE or sessions/)"
    )
    parser.add_argument("--duration", type=float, help="longest recording per trial, seconds")
    parser.add_argument("--trials", type=int, default=1, help="number of trials to record")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first trial's posture")
    parser.add_argument("--garment", choices=("tight", "loose"), default="tight")
    parser.add_argument(
        "--armscye-circumference", type=float, default=0.30, help="metres (default 0.30)"
    )
    parser.add_argument("--operator", default="", help="who recorded")
    parser.add_argument("--subject", default="", help="pseudonymous subject id")
    parser.add_argument("--notes", default="")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _backend_and_driver(kind: str, seed: int, duration: float | None) -> tuple[Backend, Driver]:
    if kind == "synthetic":
        from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig
        from dresscapture.robots.synthetic_driver import SyntheticDresser

        backend = SyntheticBackend(SyntheticConfig(seed=seed))
        return backend, SyntheticDresser.for_seed(seed)
    try:
        import dresscapture.robots.sim  # noqa: F401
    except ImportError as error:
        raise BackendError(
            "the MuJoCo twin backend (dresscapture.robots.sim) is not available in this "
            f"installation ({error}); record with --backend synthetic meanwhile"
        ) from error
    raise BackendError(
        "recording from the MuJoCo twin is not wired up yet; record with --backend synthetic"
    )


def _record_trial(args: argparse.Namespace, store: SessionStore, seed: int) -> RecordingResult:
    trial = TrialInfo(
        garment=Garment(kind=args.garment, armscye_circumference=args.armscye_circumference),
        subject=Subject(id=args.subject),
        operator=args.operator,
        notes=args.notes,
    )
    backend, driver = _backend_and_driver(args.backend, seed, args.duration)
    with backend:
        for arm in range(len(backend.info.arms)):
            backend.gripper(arm, Gripper.GRASP)
        backend.set_mode(Mode.GUIDING)
        recorder = Recorder(backend, store, trial=trial, driver=driver)
        bar = tqdm(
            total=args.duration,
            unit="s",
            desc=recorder.session_id,
            disable=args.no_progress,
            bar_format="{desc}: {n:.1f}{unit} {postfix}" if args.duration is None else None,
        )

        last_shown = [0.0]

        def show(update: LiveUpdate) -> None:  # on the recorder's live thread, ~4 Hz
            now = time.monotonic()
            if now - last_shown[0] < 0.25 and update.status.state is CaptureState.RECORDING:
                return
            last_shown[0] = now
            status = update.status
            bar.n = round(status.elapsed, 1)
            bar.set_postfix(
                samples=status.samples,
                dropped=status.dropped,
                gap_ms=f"{status.max_gap * 1e3:.1f}",
                refresh=False,
            )
            bar.refresh()

        recorder.add_observer(show)
        reason = EndReason.COMPLETED
        recorder.start()
        try:
            recorder.wait(timeout=args.duration)
        except KeyboardInterrupt:
            recorder.mark(EventKind.STOP_BUTTON, "Ctrl-C")
            reason = EndReason.STOPPED
        finally:
            result = recorder.stop(reason)
            bar.close()
    return result


def run(args: argparse.Namespace) -> int:
    prepare_recording_process()
    if args.trials < 1:
        raise BackendError(f"--trials must be at least 1, got {args.trials}")
    if args.duration is not None and not args.duration > 0:
        raise BackendError(f"--duration must be positive, got {args.duration}")
    store = SessionStore(resolve_store(args.store))
    for k in range(args.trials):
        result = _record_trial(args, store, args.seed + k)
        print(result.summary_line())
        if result.stats.ended.abnormal:
            print(f"dresscapture record: {result.stats.message}", file=sys.stderr)
            return 1
    return 0
