"""``dresscapture record``: record trials from a backend into the session store.

One MCAP file per trial. The synthetic backend is guided by the synthetic dresser (it touches
the keypoints, then dresses); the twin by its scripted expert; the real FR3 pair by the operator,
as in the app: the hands grasp the garment, both arms go into guiding mode, the operator touches
the person's wrist, elbow and shoulder with one arm's tool tip (Enter at each), then demonstrates
the dressing with both arms and presses Enter. A recording ends when the driver finishes (the
operator's Enter on the real pair), after ``--duration`` seconds, or on Ctrl-C (recorded as a
stop-button event).

Example::

    $ dresscapture record --backend synthetic --store sessions --duration 20 --trials 3
    $ dresscapture record --backend sim --store sessions --garment loose
    $ dresscapture record --backend sim --live          # watch it in Foxglove: ws://localhost:8765
    $ dresscapture record --backend real --robots robots.json --subject S07 --operator ab
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import queue
import sys
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
from tqdm import tqdm

from dresscapture.capture import Recorder, RecordingResult, prepare_recording_process
from dresscapture.cli.robot import add_robot_file_argument, arm_number
from dresscapture.errors import BackendError, GeometryError, SessionError
from dresscapture.geometry import KEYPOINT_NAMES
from dresscapture.robots.base import Backend, Mode, arm_label, grasp_garment
from dresscapture.session.live import CaptureState, LiveUpdate
from dresscapture.session.live_server import DEFAULT_PORT, LiveServer
from dresscapture.session.records import (
    PAPER_ARMSCYE,
    EndReason,
    EventKind,
    Garment,
    Subject,
    TrialInfo,
)
from dresscapture.session.store import SessionStore, resolve_store
from dresscapture.stillness import NotSettledError
from dresscapture.stopsignals import describe_stop, held

_log = logging.getLogger(__name__)

#: Runs one trial's procedure on a started recorder; returns a note for the operator.
_Procedure = Callable[[Recorder], str]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``record`` command."""
    parser = subparsers.add_parser(
        "record",
        help="record trials into the session store (one MCAP file per trial)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--backend",
        choices=("sim", "synthetic", "real"),
        required=True,
        help="sim: the MuJoCo twin and its expert; synthetic: a generated dresser; real: the "
        "FR3 pair named by --robots, guided by the operator",
    )
    parser.add_argument(
        "--store", help="session store folder (default $DRESSCAPTURE_STORE or sessions/)"
    )
    parser.add_argument("--duration", type=float, help="longest recording per trial, seconds")
    parser.add_argument("--trials", type=int, default=1, help="number of trials to record")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first trial's posture")
    parser.add_argument(
        "--psi",
        type=float,
        nargs="+",
        metavar="DEG",
        help="twin: the subject's elbow angle of each trial, degrees (one trial per angle; "
        "default one drawn from the seed in 121–148°)",
    )
    parser.add_argument(
        "--free-running",
        action="store_true",
        help="twin: simulate as fast as the machine allows, not at wall-clock pace "
        "(headless runs; every control cycle is still recorded)",
    )
    parser.add_argument("--garment", choices=("tight", "loose"), default="tight")
    parser.add_argument(
        "--armscye-circumference",
        type=float,
        help="metres (synthetic: default 0.30; real: default the paper's garment, 0.45 tight, "
        "0.55 loose; the twin's garment has its own)",
    )
    parser.add_argument(
        "--keypoint-arm",
        type=arm_number,
        default=0,
        metavar="{1,2}",
        help="real: the arm whose tool tip touches the person's keypoints (default 1)",
    )
    parser.add_argument(
        "--guide",
        type=arm_number,
        metavar="{1,2}",
        help="real: demonstrate with this arm alone; the other holds its pose (where the "
        "operator puts it after the keypoints) through the demonstration (default: both arms)",
    )
    add_robot_file_argument(parser)
    parser.add_argument("--operator", default="", help="who recorded")
    parser.add_argument("--subject", default="", help="pseudonymous subject id")
    parser.add_argument("--notes", default="")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--live",
        type=int,
        nargs="?",
        const=DEFAULT_PORT,
        metavar="PORT",
        help="serve the recording live to Foxglove (its WebSocket protocol) on localhost, port "
        f"{DEFAULT_PORT} unless given; open ws://localhost:PORT in Foxglove",
    )
    parser.set_defaults(func=run)


class Prompts(Protocol):
    """Where the operator of the real pair confirms each step (the terminal; a test's script)."""

    def ask(self, backend: Backend, step: str, text: str) -> None:
        """Return once the operator did ``step`` (``"garment"`` or a keypoint's name)."""

    def until_done(self, backend: Backend, text: str, done: Callable[[float], bool]) -> None:
        """Return once the operator says the demonstration is over, or ``done(wait)`` (which
        waits up to ``wait`` s for the recording to end) is True: the recording ended or ran out
        of time."""


class TerminalPrompts:
    """The operator answers at the terminal: Enter confirms a step and ends a demonstration.

    One thread reads the lines, so an Enter that arrives while the recording already ended by
    itself is not left to answer the next question unasked.
    """

    def __init__(self) -> None:
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._reader: threading.Thread | None = None

    def _next_line(self, timeout: float | None) -> bool:
        """True when a line came within ``timeout``; raises if the terminal is closed."""
        if self._reader is None:
            self._reader = threading.Thread(target=self._read, name="record-terminal", daemon=True)
            self._reader.start()
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            return False
        if line is None:
            self._lines.put(None)  # closed stays closed for every later question
            raise BackendError(
                "the terminal closed (no input): `record --backend real` asks the operator at "
                "each step; run it in a terminal, or record in the app (`dresscapture gui "
                "--backend real`)"
            )
        return True

    def _read(self) -> None:
        for line in sys.stdin:
            self._lines.put(line)
        self._lines.put(None)

    def ask(self, backend: Backend, step: str, text: str) -> None:
        while self._next_line(0.0):  # answers typed before the question do not count
            pass
        tqdm.write(f"{text}, then press Enter", file=sys.stdout)
        self._next_line(None)

    def until_done(self, backend: Backend, text: str, done: Callable[[float], bool]) -> None:
        tqdm.write(f"{text}; press Enter when done", file=sys.stdout)
        while not done(0.0):
            if self._next_line(0.1):
                return


def _real(
    args: argparse.Namespace, seed: int, prompts: Prompts
) -> tuple[Backend, TrialInfo, _Procedure]:
    from dresscapture.cli.robot import open_pair

    backend, robot_file = open_pair(args)
    circumference = args.armscye_circumference or PAPER_ARMSCYE[args.garment]
    trial = _trial(args, Garment(kind=args.garment, armscye_circumference=circumference))
    arm = args.keypoint_arm
    arm_name = f"{arm_label(arm)} {robot_file.config.arms[arm].name!r}"

    def procedure(recorder: Recorder) -> str:
        deadline = None if args.duration is None else time.monotonic() + args.duration
        pending = list(KEYPOINT_NAMES)
        while pending and not recorder.ended:
            keypoint = pending[0]
            text = f"hold the tool tip of {arm_name} on the person's {keypoint}"
            prompts.ask(backend, keypoint, text)
            try:
                # At the robot file's tool offset (the backend's), as the app takes them.
                taken = recorder.capture_keypoint(keypoint, arm=arm)
            except NotSettledError as error:  # the same point again, held still
                tqdm.write(f"  {error}", file=sys.stdout)
                continue
            except GeometryError as error:  # wrist, elbow and shoulder do not make a frame
                tqdm.write(f"  {error}: touch all three again", file=sys.stdout)
                pending = list(KEYPOINT_NAMES)
                continue
            except SessionError:
                if recorder.ended:  # a fault ended it: the recording's end says which
                    return ""
                raise
            pending.pop(0)
            position = np.round(taken.position, 4).tolist()
            tqdm.write(f"  {keypoint}: {position} m (world)", file=sys.stdout)

        def done(wait: float) -> bool:
            if deadline is not None and time.monotonic() >= deadline:
                return True
            return recorder.wait(wait) or recorder.ended

        if recorder.ended:
            return ""
        guided = "both arms"
        if args.guide is not None:
            other = 1 - args.guide
            prompts.ask(
                backend, "hold", f"put {arm_label(other)} where it holds the garment; it then "
                "holds its pose through the demonstration",
            )  # fmt: skip
            backend.set_mode(Mode.HOLD, arms=[other])
            guided = f"{arm_label(args.guide)} ({arm_label(other)} holds its pose)"
        recorder.mark(EventKind.DEMONSTRATION_START, f"operator guides {guided}")
        prompts.until_done(backend, f"demonstrate the dressing with {guided}", done)
        if recorder.ended:  # a fault or a lost arm ended it: the recording's end says which
            return ""
        recorder.mark(EventKind.DEMONSTRATION_END, "")
        if deadline is not None and time.monotonic() >= deadline:
            return f"stopped by --duration after {args.duration:g} s"
        return ""

    return backend, trial, procedure


def _prepare_real(backend: Backend, prompts: Prompts) -> None:
    """The garment into the hands that the robot file gives a gripper, then guiding mode."""
    hands = backend.hands
    if hands:
        labels = " and ".join(arm_label(arm) for arm in hands)
        prompts.ask(backend, "garment", f"put the garment's edge between the fingers of {labels}")
        grasp_garment(backend, hands)  # refuses to go on when a hand closed on nothing


def _synthetic(args: argparse.Namespace, seed: int) -> tuple[Backend, TrialInfo, _Procedure]:
    from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig
    from dresscapture.robots.synthetic_driver import SyntheticDresser

    circumference = args.armscye_circumference or 0.30
    trial = _trial(args, Garment(kind=args.garment, armscye_circumference=circumference))
    backend = SyntheticBackend(SyntheticConfig(seed=seed))

    def procedure(recorder: Recorder) -> str:
        recorder.set_driver(SyntheticDresser.for_seed(seed))
        recorder.wait(timeout=args.duration)
        return ""

    return backend, trial, procedure


def _twin(args: argparse.Namespace, seed: int) -> tuple[Backend, TrialInfo, _Procedure]:
    try:
        from dresscapture.capture.twin import record_twin_demonstration
        from dresscapture.sim.backend import SimBackend, SimConfig
        from dresscapture.sim.trial import twin_trial
    except ImportError as error:
        raise BackendError(
            f"the MuJoCo twin cannot be loaded ({error}); check the MuJoCo installation "
            "(scripts/setup) or record with --backend synthetic"
        ) from error
    psi_deg = (
        args.psi[seed - args.seed]
        if args.psi
        else float(np.random.default_rng(seed).uniform(121.0, 148.0))  # the paper's range
    )
    config = SimConfig.posture(psi_deg, args.garment, realtime=not args.free_running, seed=seed)
    trial = twin_trial(
        config, operator=args.operator, subject_id=args.subject or "twin", notes=args.notes
    )
    backend = SimBackend(config)

    def procedure(recorder: Recorder) -> str:
        measured = record_twin_demonstration(backend, recorder, seed=seed, timeout=args.duration)
        if measured is None:
            return "stopped by --duration before the demonstration ended"
        state = "the garment fell off" if measured.fell_off else "dressed"
        return f"{state}: effectiveness {100 * measured.effectiveness:.1f} % (measured)"

    return backend, trial, procedure


def _trial(args: argparse.Namespace, garment: Garment, subject: Subject | None = None) -> TrialInfo:
    return TrialInfo(
        garment=garment,
        subject=subject or Subject(id=args.subject),
        operator=args.operator,
        notes=args.notes,
    )


def _record_trial(
    args: argparse.Namespace,
    store: SessionStore,
    seed: int,
    number: int,
    live: LiveServer | None,
    prompts: Prompts,
) -> RecordingResult:
    """Record trial ``number`` (1-based) of ``args.trials``, served on ``live`` if given."""
    if args.backend == "real":
        backend, trial, procedure = _real(args, seed, prompts)
    else:
        backend, trial, procedure = (_twin if args.backend == "sim" else _synthetic)(args, seed)
    with backend:
        if args.backend == "synthetic":  # the twin's expert grasps the garment itself
            grasp_garment(backend)  # refuses to go on when a hand closed on nothing
        elif args.backend == "real":
            _prepare_real(backend, prompts)
        backend.set_mode(Mode.GUIDING)
        recorder = Recorder(backend, store, trial=trial, live=live)
        # The trial out of the total, seconds recorded (of --duration when given), and the
        # counters as plain integers (tqdm would print 12345 as 1.23e+04).
        of_total = "" if args.duration is None else f" of {args.duration:g}"
        bar = tqdm(
            total=args.duration,
            desc=f"trial {number}/{args.trials} {recorder.session_id}",
            disable=args.no_progress,
            bar_format="{desc}: {n:.1f}" + of_total + " s{postfix}",
        )

        last_shown = [0.0]

        def show(update: LiveUpdate) -> None:  # on the recorder's live thread, ~4 Hz
            now = time.monotonic()
            if now - last_shown[0] < 0.25 and update.status.state is CaptureState.RECORDING:
                return
            last_shown[0] = now
            status = update.status
            bar.n = round(status.elapsed, 1)
            bar.set_postfix_str(
                f"{status.samples} samples, {status.dropped} dropped, "
                f"largest gap {status.max_gap * 1e3:.1f} ms",
                refresh=False,
            )
            bar.refresh()

        recorder.add_observer(show)
        reason, note = EndReason.COMPLETED, ""
        stop: KeyboardInterrupt | None = None
        started = False
        try:
            with held():  # a stop signal while the file is created lands once it can be closed
                recorder.start()
                started = True
            note = procedure(recorder)
        except KeyboardInterrupt as interrupt:  # Ctrl-C, SIGTERM or SIGHUP
            if not started:
                raise
            stop = interrupt
            recorder.mark(EventKind.STOP_BUTTON, describe_stop(interrupt))
            reason, note = EndReason.STOPPED, f"stopped by {describe_stop(interrupt)}"
        except BackendError as error:  # e.g. a missed grasp: keep the recording, say why
            if not started:
                raise
            recorder.mark(EventKind.NOTE, str(error))
            reason, note = EndReason.STOPPED, str(error)
        finally:
            bar.close()
            if started:
                result = recorder.stop(reason, note)
            if args.backend == "real":  # the released arms hold where the demonstration ended
                with contextlib.suppress(BackendError):  # a fault: the arms refuse until recovered
                    backend.set_mode(Mode.HOLD)
    if note:
        print(f"{result.session_id}: {note}")
    if stop is not None:  # the file is closed and indexed; the command still ends as stopped
        print(result.summary_line())
        raise stop
    return result


def run(args: argparse.Namespace, prompts: Prompts | None = None) -> int:
    # The live server's threads start first, at normal priority: the recording's threads,
    # started after prepare_recording_process, always come before them.
    live = LiveServer(args.live) if args.live is not None else None
    try:
        prepare_recording_process()
        if live is not None:
            print(f"live view: open {live.url} in Foxglove (Open connection → Foxglove WebSocket)")
        return _record_all(args, live, prompts or TerminalPrompts())
    finally:
        if live is not None:
            live.stop()


def _record_all(args: argparse.Namespace, live: LiveServer | None, prompts: Prompts) -> int:
    if args.trials < 1:
        raise BackendError(f"--trials must be at least 1, got {args.trials}")
    if args.psi:
        if args.backend != "sim":
            raise BackendError("--psi sets the twin's subject; use it with --backend sim")
        args.trials = len(args.psi)
    if args.duration is not None and not args.duration > 0:
        raise BackendError(f"--duration must be positive, got {args.duration}")
    if args.guide is not None and args.backend != "real":
        raise BackendError(
            "--guide chooses the arm the operator demonstrates with; use it with --backend real "
            "(the twin's expert and the synthetic dresser move both arms)"
        )
    store = SessionStore(resolve_store(args.store))
    for k in range(args.trials):
        result = _record_trial(args, store, args.seed + k, k + 1, live, prompts)
        print(result.summary_line())
        if result.stats.ended.abnormal:
            print(f"dresscapture record: {result.stats.message}", file=sys.stderr)
            return 1
    return 0
