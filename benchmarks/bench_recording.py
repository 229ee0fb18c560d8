"""Recording benchmark: two arms at 1 kHz into a session file, in real time.

Records ``--seconds`` (default 600, the issue's 10 minutes) from the synthetic 1 kHz backend,
driven by the synthetic dresser, through the real :class:`~dresscapture.capture.Recorder`, and
prints the dropped cycles, the largest gap and the writer thread's CPU as a share of one core
(the budget is 5 %). As a reference it first writes the same number of robot-state messages
with the plain ``mcap_protobuf`` writer in a tight loop in this process, and prints the
recorder's CPU per cycle as a ratio of that.

    $ .venv/bin/python benchmarks/bench_recording.py --seconds 600
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

from mcap_protobuf.writer import Writer as ProtobufWriter

from dresscapture.capture import Recorder, prepare_recording_process
from dresscapture.robots.base import Gripper, Mode
from dresscapture.robots.synthetic import SyntheticBackend
from dresscapture.robots.synthetic_driver import SyntheticDresser
from dresscapture.session import schemas as sc
from dresscapture.session.records import Garment, TrialInfo
from dresscapture.session.store import SessionStore

WRITER_BUDGET = 0.05  # of one core


def reference_cost_per_cycle(states: list) -> float:
    """CPU seconds per cycle of the plain mcap-protobuf writer (hot loop, in memory)."""
    writer = ProtobufWriter(io.BytesIO())
    start = time.thread_time()
    for state in states:
        message = sc.RobotStateMsg(seq=state.seq, time=state.time)
        for i, arm in enumerate(state.arms):
            message.arms.add(
                arm=i,
                q=arm.q.tolist(),
                dq=arm.dq.tolist(),
                tau=arm.tau.tolist(),
                ee_pose=arm.ee_pose.T.ravel().tolist(),
                gripper_width=arm.gripper_width,
            )
        t = round(state.time * 1e9)
        writer.write_message(sc.ROBOT_STATE, message, log_time=t, publish_time=t)
    writer.finish()
    return (time.thread_time() - start) / len(states)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--store", type=Path, help="where to write (default: a temporary folder)")
    args = parser.parse_args()
    store_dir = args.store or Path(tempfile.mkdtemp(prefix="dresscapture-bench-"))
    boosted = prepare_recording_process()  # as `dresscapture record` does

    with SyntheticBackend() as robot:
        time.sleep(1.0)
        sample = robot.drain()
    reference = reference_cost_per_cycle(sample * 10)

    trial = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.3), operator="bench")
    dresser = SyntheticDresser.for_seed(0, demo_duration=max(1.0, args.seconds))
    priority = "raised priority" if boosted else "normal priority"
    print(
        f"recording {args.seconds:.0f} s of 2 arms at 1 kHz into {store_dir} ({priority}) ...",
        flush=True,
    )
    with SyntheticBackend() as robot:
        for arm in range(2):
            robot.gripper(arm, Gripper.GRASP)
        robot.set_mode(Mode.GUIDING)
        recorder = Recorder(robot, SessionStore(store_dir), trial=trial, driver=dresser)
        with recorder:
            recorder.wait(timeout=args.seconds)
    result = recorder.result
    stats = result.stats
    load = stats.writer_cpu / stats.duration
    per_cycle = stats.writer_cpu / max(stats.samples, 1)
    size = result.path.stat().st_size
    print(result.summary_line())
    print(f"samples            {stats.samples} over {stats.duration:.1f} s")
    print(
        f"dropped            {stats.dropped} (queue {stats.dropped_queue}, "
        f"missing {stats.missing_cycles})"
    )
    print(f"max gap            {stats.max_gap * 1e3:.2f} ms")
    print(
        f"writer CPU         {stats.writer_cpu:.2f} s = {100 * load:.2f} % of one core "
        f"(budget {100 * WRITER_BUDGET:.0f} %)"
    )
    print(
        f"writer per cycle   {per_cycle * 1e6:.1f} us; reference mcap-protobuf hot loop "
        f"{reference * 1e6:.1f} us; ratio {per_cycle / reference:.2f}"
    )
    print(f"file               {size / 1e6:.1f} MB ({size / 1e6 / stats.duration * 60:.1f} MB/min)")
    ok = stats.dropped == 0 and load < WRITER_BUDGET
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
