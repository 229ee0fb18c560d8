"""Recording benchmark: two arms at 1 kHz into a session file, in real time, per MCAP writer.

Records ``--seconds`` (default 60) from the synthetic 1 kHz backend, driven by the synthetic
dresser, through the real :class:`~dresscapture.capture.Recorder` — once with foxglove-sdk's
Rust writer (the default) and once with the ``mcap`` package's Python writer and protobuf's
message classes (the previous writer's hot path, now with message indexes too) — optionally a
third time with a Foxglove client subscribed to the live view (``--live``). For each it prints
the dropped cycles, the largest gap and the CPU writing the file took as a share of one core
(budget 5 %): the writer thread's, and the capture thread's appends to the state journal
(:mod:`dresscapture.session.journal`), which let the writer wake only once per chunk interval.

The reference, measured in this process: the ``/robot/state`` messages the recording wrote,
already serialised, written again by a bare hot loop of the ``mcap`` package's writer (zstd,
1 MiB chunks, every index — its defaults) into memory. The ratio is the recorder's writing
CPU (both threads) per control cycle over that loop's CPU per message (target ≤ 1.0); the
reference is timed before and after each recording, and the better of the two is used. For the
Rust writer it also prints the same bare loop run in bursts as the writer thread runs (the
control cycles of one chunk interval, then a sleep of that interval), and the writer's cost
over that; and the floor under any writer woken that way: the Rust engine alone (the
recorder's, into a file, closing a chunk per burst), logging the same serialised messages with
nothing else to do. A floor above the tight loop means the ratio's target is out of reach with
chunks closed every interval, whatever the writer thread does besides.

    $ .venv/bin/python benchmarks/bench_recording.py --seconds 60 --live
"""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from dresscapture.capture import CaptureConfig, Recorder, prepare_recording_process
from dresscapture.robots.base import Gripper, Mode
from dresscapture.robots.synthetic import SyntheticBackend
from dresscapture.robots.synthetic_driver import SyntheticDresser
from dresscapture.session import schemas as sc
from dresscapture.session.engines import Engine, FoxgloveEngine
from dresscapture.session.live_server import LiveServer
from dresscapture.session.records import Garment, TrialInfo
from dresscapture.session.sink import FileSink
from dresscapture.session.store import SessionStore

WRITER_BUDGET = 0.05  # of one core
TARGET_RATIO = 1.0
#: Messages of the paced reference (its sleeps take a second per thousand).
PACED_MESSAGES = 3000


def config_interval() -> float:
    """Seconds between the recorder's writer wake-ups (its chunk interval)."""
    return CaptureConfig().writer.chunk_interval


CLIENT = Path(__file__).resolve().parents[1] / "tests" / "live_client.py"


def reference_cost_per_message(
    messages: list[tuple[int, bytes]], *, batch: int = 0, interval: float = 0.0
) -> float:
    """CPU seconds per message of a bare ``mcap`` writer loop over serialised messages.

    With ``batch``, the loop writes that many messages, sleeps ``interval`` and goes on, as the
    recorder's writer thread is woken (only the writing is timed): what the same loop costs
    when it runs in short bursts instead of one tight run.
    """
    writer = Writer(io.BytesIO(), compression=CompressionType.ZSTD)
    writer.start()
    name = sc.RobotStateMsg.DESCRIPTOR.full_name
    schema = writer.register_schema(name, SchemaEncoding.Protobuf, sc.schema_data(name))
    channel = writer.register_channel(sc.ROBOT_STATE, MessageEncoding.Protobuf, schema)
    add = writer.add_message
    cpu = _bursts(
        messages, lambda log_time, data: add(channel, log_time, data, log_time),
        batch=batch, interval=interval,
    )  # fmt: skip
    start = time.thread_time()
    writer.finish()
    return (cpu + time.thread_time() - start) / len(messages)


def _bursts(
    messages: list[tuple[int, bytes]],
    write: Callable[[int, bytes], object],
    *,
    batch: int,
    interval: float,
    end_burst: Callable[[], object] | None = None,
) -> float:
    """Thread CPU seconds of ``write`` over the messages, ``batch`` at a time (all at once when
    0) with ``end_burst`` after each burst and ``interval`` asleep between them (not timed)."""
    step = batch or len(messages)
    cpu = 0.0
    for first in range(0, len(messages), step):
        start = time.thread_time()
        for log_time, data in messages[first : first + step]:
            write(log_time, data)
        if end_burst is not None:
            end_burst()
        cpu += time.thread_time() - start
        if batch:
            time.sleep(interval)
    return cpu


def engine_floor_per_message(
    messages: list[tuple[int, bytes]], store: Path, *, batch: int, interval: float
) -> float:
    """CPU seconds per message of the recorder's Rust engine alone, woken as the writer is.

    ``batch`` messages logged, the chunk closed and written to a file, ``interval`` asleep, and
    on: the engine's cost and the bursts' without any of the writer's own work (serialising,
    the Foxglove view, the queue). Only the logging and the chunk closes are timed.
    """
    path = store / "engine-floor.mcap"
    sink = FileSink(path)
    try:
        engine = FoxgloveEngine(sink, sc.TOPICS.values())
        log = engine.loggers[sc.ROBOT_STATE]
        cpu = _bursts(
            messages, lambda log_time, data: log(data, log_time, None),
            batch=batch, interval=interval, end_burst=engine.flush,
        )  # fmt: skip
        engine.finish()
    finally:
        os.close(sink.fd)
        path.unlink()
    return cpu / len(messages)


def _recorded_states(path: Path) -> list[tuple[int, bytes]]:
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [(m.log_time, m.data) for _, _, m in reader.iter_messages(topics=[sc.ROBOT_STATE])]


def record(store: Path, seconds: float, engine: Engine, live: bool) -> tuple[object, list]:
    trial = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.3), operator="bench")
    dresser = SyntheticDresser.for_seed(0, demo_duration=max(1.0, seconds))
    base = CaptureConfig()
    config = replace(base, writer=replace(base.writer, engine=engine))
    server = LiveServer(port=0) if live else None
    client = None
    try:
        with SyntheticBackend() as robot:
            for arm in range(2):
                robot.gripper(arm, Gripper.GRASP)
            robot.set_mode(Mode.GUIDING)
            recorder = Recorder(
                robot, SessionStore(store), trial=trial, driver=dresser, config=config, live=server
            )
            with recorder:
                if server is not None:
                    client = subprocess.Popen(
                        [sys.executable, str(CLIENT), str(server.port), str(seconds + 5)],
                        stdout=subprocess.PIPE,
                        text=True,
                    )
                recorder.wait(timeout=seconds)
    finally:
        if server is not None:
            server.stop()
    received = []
    if client is not None:
        received = [client.communicate(timeout=60)[0].strip()]
    return recorder.result, received


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--store", type=Path, help="where to write (default: a temporary folder)")
    parser.add_argument("--live", action="store_true", help="also with a live client subscribed")
    args = parser.parse_args()
    store = args.store or Path(tempfile.mkdtemp(prefix="dresscapture-bench-"))
    boosted = prepare_recording_process()  # as `dresscapture record` does
    priority = "raised priority" if boosted else "normal priority"
    runs = [("foxglove-sdk (Rust)", Engine.FOXGLOVE, False), ("mcap (Python)", Engine.MCAP, False)]
    if args.live:
        runs.append(("foxglove-sdk + live client", Engine.FOXGLOVE, True))
    ok = True
    print(f"{args.seconds:.0f} s of 2 arms at 1 kHz per writer into {store} ({priority})")
    rows = []
    reference_messages: list[tuple[int, bytes]] | None = None
    for label, engine, live in runs:
        before = reference_cost_per_message(reference_messages) if reference_messages else None
        result, received = record(store, args.seconds, engine, live)
        stats = result.stats
        reference_messages = reference_messages or _recorded_states(result.path)
        after = reference_cost_per_message(reference_messages)
        reference = min(x for x in (before, after) if x is not None)
        per_cycle = stats.writer_cpu / max(stats.samples, 1)
        thread_cycle = (stats.writer_cpu - stats.journal_cpu) / max(stats.samples, 1)
        load = stats.writer_cpu / stats.duration
        size = result.path.stat().st_size
        print(f"\n{label}: {result.summary_line()}")
        print(
            f"  writer CPU       {stats.writer_cpu:.2f} s = {100 * load:.2f} % of one core "
            f"(writer thread {stats.writer_cpu - stats.journal_cpu:.2f} s, the capture thread's "
            f"journal appends and queueing {stats.journal_cpu:.2f} s)"
        )
        print(
            f"  per cycle        {per_cycle * 1e6:.1f} us; bare mcap loop {reference * 1e6:.1f} us "
            f"per message; ratio {per_cycle / reference:.2f} (the writer thread alone "
            f"{thread_cycle * 1e6:.1f} us, ratio {thread_cycle / reference:.2f})"
        )
        print(f"  file             {size / 1e6 / stats.duration * 60:.1f} MB/min")
        if engine is Engine.FOXGLOVE and not live:
            interval = config_interval()
            batch = round(interval * 1000)  # the 1 kHz cycles of one writer wake-up
            paced = reference_cost_per_message(
                reference_messages[:PACED_MESSAGES], batch=batch, interval=interval
            )
            print(
                f"  the same bare loop woken like the writer ({batch} messages every "
                f"{interval * 1e3:.0f} ms): {paced * 1e6:.1f} us per message; the writer / it "
                f"{per_cycle / paced:.2f}"
            )
            floor = engine_floor_per_message(
                reference_messages[:PACED_MESSAGES], store, batch=batch, interval=interval
            )
            print(
                f"  floor: the Rust engine alone, woken like the writer: {floor * 1e6:.1f} us "
                f"per message = {floor / reference:.2f} x the bare loop (a writer that did "
                "nothing else would reach this ratio)"
            )
        for line in received:
            print(f"  live client      {line}")
        rows.append((label, per_cycle / reference, stats.dropped))
        ok &= stats.dropped == 0 and load < WRITER_BUDGET
        if engine is Engine.FOXGLOVE and not live:
            ok &= per_cycle / reference <= TARGET_RATIO
    print("\nwriter           ratio to the bare mcap loop   dropped")
    for label, ratio, dropped in rows:
        print(f"{label:28s} {ratio:5.2f}              {dropped}")
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
