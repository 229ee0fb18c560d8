"""Stop latency of the real-arm backend: both arms' stops together, against one after the other.

Against two simulated FR3 arms (franky-sim, one process, loopback), each round starts the
zero-torque controller on both arms and stops them:

* ``FrankaBackend.stop()`` — one waiting realtime thread starts both arms' stop motions (an
  asynchronous hand-over each), then waits until both are at rest (``robot.stop()`` as the
  fallback; ``FrankaBackend._halt_all``);
* the reference — each arm's ``halt`` (start, then wait until at rest) one after the other in
  this thread.

For each, the time from the request until the *second* arm's stop went out ("sent") and until
both were at rest, their stop motions ended ("at rest"). Target (issue 5): the stop reaches
both arms within one control cycle (1 ms). Run from the repository root:

    $ python benchmarks/bench_stop.py [--rounds 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dresscapture.robots.base import Mode
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from tests.franka_servers import SimProcess, base_pose


def _ms(values: list[float]) -> str:
    ordered = sorted(values)
    p90 = ordered[int(0.9 * (len(ordered) - 1))]
    return (
        f"median {statistics.median(values) * 1e3:6.3f} ms, 90 % {p90 * 1e3:6.3f} ms, "
        f"max {max(values) * 1e3:6.3f} ms"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30)
    args = parser.parse_args()
    server = SimProcess(count=2)
    server.start()
    arms = tuple(
        FrankaArmConfig(name=name, host=host, base_pose=base_pose(i), gripper=False)
        for i, (name, host) in enumerate(zip(("left", "right"), server.hosts, strict=True))
    )
    try:
        with FrankaBackend(FrankaConfig(arms=arms, realtime=False)) as robot:
            parallel_send, parallel_ack, serial_send, serial_ack = [], [], [], []
            for _ in range(args.rounds):
                robot.set_mode(Mode.GUIDING)
                time.sleep(0.05)
                robot.stop()
                report = robot.last_stop
                assert report is not None
                parallel_send.append(report.send_spread)
                parallel_ack.append(report.latency)

                robot.set_mode(Mode.GUIDING)
                time.sleep(0.05)
                first, second = robot._arms  # the reference: one after the other
                start = time.monotonic()
                first.halt()
                sent = time.monotonic()
                second.halt()
                done = time.monotonic()
                serial_send.append(sent - start)
                serial_ack.append(done - start)
    finally:
        server.kill()
    print(f"together (stop()), second arm sent: {_ms(parallel_send)}")
    print(f"together (stop()), both at rest: {_ms(parallel_ack)}")
    print(f"one after the other, second arm sent: {_ms(serial_send)}")
    print(f"one after the other, both at rest: {_ms(serial_ack)}")
    ratio = statistics.median(serial_send) / statistics.median(parallel_send)
    within = sum(v < 0.001 for v in parallel_send) / len(parallel_send)
    print(f"second arm's stop goes out {ratio:.1f}x sooner with stop() (median)")
    print(f"stop(): {within * 100:.0f} % of stops reached both arms within one cycle (1 ms)")


if __name__ == "__main__":
    main()
