"""Simulated FR3 servers for the real-arm tests: franky-sim processes on loopback addresses.

``franky-sim -s mujoco --hostname 127.X.Y.Z`` serves the libfranka protocol (robot on port 1337,
hand on 1338) for one simulated FR3. Each server process is started with a timeout on its
readiness and killed by its process id. The ports are fixed per address, so every process picks
loopback addresses nothing else listens on (:func:`free_hosts`): test runs in other worktrees
or pytest workers on the same machine do not collide.
Run as a script (``python tests/franka_servers.py HOST...``) it is the server process itself.

:class:`IncompatibleServer` answers libfranka's connect request with "incompatible library
version", as a robot running an older or newer system version does.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

import numpy as np

#: Ports libfranka uses on every robot host (robot, hand).
PORTS = (1337, 1338)
#: Where the simulated arms' bases stand in franky-sim's scene (apart, so they never touch).
BASE_POSITIONS = ((0.0, -0.6, 0.0), (0.0, 0.6, 0.0))
#: Their calibration: base poses in the world of the synthetic seated person
#: (``dresscapture.synthetic.seated_arm``), one arm on each side of the person's arm, facing it.
WORLD_BASES = ((0.45, 0.7, 0.45, -np.pi / 2), (0.45, -0.55, 0.45, np.pi / 2))
READY_LINE = "franky-sim ready"
#: Nice level of the simulated robots' processes (the most urgent normal priority, where
#: permitted). Not realtime: one franky-sim process stepping two arms takes about 95 % of a core
#: on a busy machine, and at a realtime priority that tripped the kernel's realtime throttling
#: (sched_rt_runtime_us, 95 % per CPU), which then held every realtime thread on that CPU — the
#: state readers and franky's control loops — for tens of milliseconds. A starved simulated
#: robot's clock just runs slower, which the tests measure (:func:`robot_rate`).
SERVER_NICE = -20
#: Wall-clock length of one simulated 1 ms control cycle, in cycles. Slightly slower than real
#: time, the simulation loop sleeps a little every cycle instead of spinning to catch up, so on a
#: quiet machine it does not take a whole core from the test (and from others on the machine).
#: The robot clock still advances 1 ms per cycle; libfranka follows the robot's packets.
SLOWDOWN = 1.25


class SimProcess:
    """One franky-sim process serving one simulated FR3 per host.

    With several hosts the arms share one MuJoCo scene stepped by one loop, so their robot
    clocks run in lockstep as two real robots' clocks do; with one host per process each arm
    has its own simulation (and a process to kill on its own).
    """

    def __init__(
        self, hosts: tuple[str, ...] | None = None, *, count: int = 2, start_timeout: float = 60.0
    ) -> None:
        self.fixed = hosts
        self.count = len(hosts) if hosts else count
        self.hosts: tuple[str, ...] = hosts or ()
        self.start_timeout = start_timeout
        self.process: subprocess.Popen[bytes] | None = None
        fd, name = tempfile.mkstemp(prefix="franky-sim-", suffix=".log")
        os.close(fd)
        self._log = Path(name)

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def start(self) -> None:
        """Start the servers and wait until they listen; raise RuntimeError on timeout.

        Without fixed hosts, free loopback addresses are picked (other test runs on the same
        machine may hold some), and picked again if another process took them meanwhile.
        """
        for attempt in range(5):
            self.hosts = self.fixed or free_hosts(self.count, skip=attempt * 50)
            try:
                self._start()
                return
            except RuntimeError:
                if self.fixed or attempt == 4:
                    raise

    #: The server script (this module; a subclass may serve from another).
    script = Path(__file__).resolve()

    def _start(self) -> None:
        with self._log.open("wb") as out:
            self.process = subprocess.Popen(
                [sys.executable, "-u", str(self.script), *self.hosts],
                stdout=out,
                stderr=subprocess.STDOUT,
                env={**os.environ, PARENT_ENV: str(os.getpid())},
            )
        deadline = time.monotonic() + self.start_timeout
        while time.monotonic() < deadline:
            if READY_LINE in self._log.read_text(errors="replace"):
                return
            if self.process.poll() is not None:
                break
            time.sleep(0.1)
        output = self._log.read_text(errors="replace")
        self.kill()
        raise RuntimeError(f"franky-sim on {self.hosts} did not start:\n{output}")

    def kill(self) -> None:
        """Kill the process by its pid (SIGKILL) and reap it."""
        if self.process is None:
            return
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGKILL)
        self.process.wait(timeout=10)
        self.process = None

    def ensure_running(self) -> None:
        if not self.alive:
            self.start()


class Request:
    """A short text the test process and a server process share in a file, read and changed
    only under an exclusive ``flock``.

    ``Path.write_text`` truncates the file before it writes: the other process, reading in
    between, would see an empty request, and a read-change-write in one process could undo a
    write of the other that came between its read and its write.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)

    @contextlib.contextmanager
    def _locked(self) -> Iterator[IO[str]]:
        with self.path.open("r+") as file:
            fcntl.flock(file, fcntl.LOCK_EX)  # released when the file closes
            yield file

    def read(self) -> str:
        with self._locked() as file:
            return file.read()

    def update(self, change: Callable[[str], str | None]) -> str:
        """Replace the text with ``change(text)`` (unless that is None) in one locked step;
        the text before."""
        with self._locked() as file:
            text = file.read()
            new = change(text)
            if new is not None:
                file.seek(0)
                file.truncate()
                file.write(new)
            return text

    def write(self, text: str) -> None:
        self.update(lambda _: text)


class RequestSim(SimProcess):
    """:class:`SimProcess` whose server script (:attr:`script`) reads requests the test writes
    (a :class:`Request`): the file's path in the environment variable :attr:`request_env`, the
    text starting as ``initial``."""

    request_env = ""
    initial = ""

    def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kwargs)
        path = Path(f"{self._log}.{self.request_env.lower()}")
        path.write_text(self.initial)  # before any server process reads it
        self.request = Request(path)

    def _start(self) -> None:
        os.environ[self.request_env] = str(self.request.path)
        try:
            super()._start()
        finally:
            del os.environ[self.request_env]


class IncompatibleServer:
    """A protocol-level server that rejects every libfranka client's version.

    It answers the Connect request (header ``<III`` command, id, size; payload ``<HH`` version,
    UDP port) with status ``kIncompatibleLibraryVersion`` and ``server_version``. With
    ``answer=False`` it reads the request and never answers, holding the connection open until
    closed, as a robot whose one client slot is taken does.
    """

    def __init__(
        self, host: str | None = None, server_version: int = 3, *, answer: bool = True
    ) -> None:
        self.host = host or free_hosts(1, skip=3000)[0]
        host = self.host
        self.server_version = server_version
        self.answer = answer
        self.requests: list[int] = []
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, 1337))
        self._sock.listen(1)
        self._sock.settimeout(0.2)
        self._running = True
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while self._running:
            try:
                client, _ = self._sock.accept()
            except (TimeoutError, OSError):
                continue
            with client:
                client.settimeout(2.0)
                with contextlib.suppress(OSError, struct.error):
                    command, command_id, size = struct.unpack("<III", _recv(client, 12))
                    version, _udp_port = struct.unpack("<HH", _recv(client, size - 12)[:4])
                    self.requests.append(version)
                    while not self.answer and self._running:
                        time.sleep(0.05)
                    reply = struct.pack("<HH4x", 1, self.server_version)  # incompatible
                    client.sendall(
                        struct.pack("<III", command, command_id, 12 + len(reply)) + reply
                    )
                    time.sleep(0.1)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self._sock.close()


def _recv(sock: socket.socket, size: int) -> bytes:
    data = b""
    while len(data) < size:
        chunk = sock.recv(size - len(data))
        if not chunk:
            raise OSError("client closed the connection")
        data += chunk
    return data


def free_hosts(count: int, skip: int = 0) -> tuple[str, ...]:
    """``count`` loopback addresses on which nothing listens on libfranka's ports."""
    found: list[str] = []
    block = 20 + os.getpid() % 200  # spread concurrent test runs over different blocks
    for n in range(skip, skip + 4000):
        host = f"127.{block}.{n // 250}.{n % 250 + 2}"
        if all(_bindable(host, port) for port in PORTS):
            found.append(host)
            if len(found) == count:
                return tuple(found)
    raise RuntimeError("no free loopback address for a simulated robot")


def _bindable(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((host, port))
        except OSError:
            return False
    return True


#: ``FrankaConfig.stall_timeout`` for the simulated servers, s: libfranka's own UDP receive
#: timeout (``udp_timeout``, 1 s, libfranka's network.h), after which libfranka itself reports the
#: connection lost. The product's default, 0.1 s, is for a real FR3, whose control box is
#: dedicated hardware sending a state every millisecond. A franky-sim server is a process on
#: the test's own machine with no real-time guarantee: without realtime priority (no
#: CAP_SYS_NICE, as in containers) beside a busy process, a live server's robot clock stood still
#: for 105-206 ms in this machine's test runs (load 3-8), and a replay was ended as the loss of
#: the arm that was still there. Tests of the lost-arm path kill a server and assert that the
#: killed arm is named and the other stopped within their own wall-clock bound.
STALL_TIMEOUT = 1.0

#: pytest-timeout's limit for a franky_sim test, s: a hang guard only. Every wait in these tests
#: is on the robot clock, with its own stall detection (:data:`NO_PROGRESS`) and robot-time
#: limits, so a test's wall time follows the simulated servers' rate, which varied 2.5-3.4x
#: between fresh-clone runs on the same 2-core machine (the CLI test: 87 s, and over 180 s).
HANG_GUARD = 600.0

#: How long a wait on the robot's clock may see that clock stand still before it gives up, s
#: (wall clock): a server that delivers nothing for this long is gone, not slow.
NO_PROGRESS = 5.0


#: What a state stream delivers where the state readers could not get realtime priority (no
#: CAP_SYS_NICE or rtprio limit, as in some containers and CI machines): the share of control
#: cycles handed on, and the largest gap in cycles. Realtime readers keep each test's own, much
#: tighter bound (99.9-100 % of cycles measured here beside busy processes). Without realtime
#: priority franky's C++ control loop still answered 99.3-100 % of the states, but the Python
#: readers, scheduled like every other thread, handed on 95-97 % with two busy processes on
#: this 2-core machine and 92-93 % with three (largest gap 7-9 cycles); a CI machine gave
#: 92.9 %. The product says so: ``robot check`` warns, and every session records
#: ``extra_arm<i>.reader_realtime``. These floors catch a reader that stalls or drops states
#: wholesale, not a busy scheduler.
UNPRIVILEGED_COVERAGE = 0.85
UNPRIVILEGED_GAP = 25


def realtime_readers(backend) -> bool:
    """Whether every arm's state reader runs at realtime priority (``BackendInfo.extra``)."""
    flags = [v for k, v in backend.info.extra.items() if k.endswith("reader_realtime")]
    return bool(flags) and all(v == "yes" for v in flags)


def stream_bounds(backend, coverage: float, gap: int) -> tuple[float, int]:
    """The share of control cycles and largest gap a test may demand of ``backend``'s state
    stream: its own ``coverage`` and ``gap`` with realtime readers, else the floors above."""
    if realtime_readers(backend):
        return coverage, gap
    return min(coverage, UNPRIVILEGED_COVERAGE), max(gap, UNPRIVILEGED_GAP)


def robot_rate(backend, seconds: float = 0.5) -> float:
    """How fast the robot clock runs against the wall clock (1.0 = real time), measured now.

    The simulated servers run slower than real time (:data:`SLOWDOWN`) and slower still on a
    loaded machine; tests derive their wall-clock timeouts from this measurement.
    """
    first, start = backend.read_state().time, time.monotonic()
    time.sleep(seconds)
    last, end = backend.read_state().time, time.monotonic()
    rate = (last - first) / (end - start)
    if rate <= 0:
        raise RuntimeError(f"the simulated robots' clock did not advance in {seconds} s")
    return rate


def steady_rate(backend, *, window: float = 0.25, agree: float = 0.2, limit: float = 20.0) -> float:
    """Wait until the simulated robots' clock runs at a steady rate, and return that rate.

    A franky-sim process just started runs its first second or so far slower than later (27 %
    of real time measured beside two busy processes, then 60-80 %), and libfranka's state
    stream with it. Measures :func:`robot_rate` over ``window`` s until two measurements in a
    row agree within ``agree`` (relative), for at most ``limit`` s.
    """
    deadline = time.monotonic() + limit
    previous = robot_rate(backend, window)
    while time.monotonic() < deadline:
        rate = robot_rate(backend, window)
        if abs(rate - previous) <= agree * max(rate, previous):
            return rate
        previous = rate
    raise RuntimeError(f"the simulated robots' clock did not settle to a steady rate in {limit} s")


def wall_timeout(backend, robot_seconds: float, *, margin: float = 2.0) -> float:
    """A wall-clock timeout for ``robot_seconds`` of robot time at the measured rate:
    ``margin`` times what the robot needs at the rate it runs now, plus a few seconds."""
    return margin * robot_seconds / robot_rate(backend) + NO_PROGRESS


def wait_robot_time(backend, seconds: float) -> None:
    """Sleep until the robot clock advanced by ``seconds`` (not the wall clock)."""
    until = backend.read_state().time + seconds
    _wait_on_robot_clock(backend, lambda state: state.time >= until, f"{seconds} s passed")


def _wait_on_robot_clock(backend, done, what: str, robot_timeout: float = math.inf):
    """Poll the newest state until ``done(state)``; raise when the robot clock passed
    ``robot_timeout`` s, or stood still for :data:`NO_PROGRESS` s of wall clock."""
    state = backend.read_state()
    begin, last_time, last_wall = state.time, state.time, time.monotonic()
    while not done(state):
        time.sleep(0.005)
        state = backend.read_state()
        now = time.monotonic()
        if state.time > last_time:
            last_time, last_wall = state.time, now
        elif now - last_wall > NO_PROGRESS:
            raise RuntimeError(f"the robot clock stood still for {NO_PROGRESS} s before {what}")
        if state.time - begin > robot_timeout:
            raise RuntimeError(f"{robot_timeout} s of robot time passed before {what}")
    return state


def wait_arms_at_rest(backend) -> None:
    """Wait until neither arm runs a motion of ours, within each halt's stop motion's and
    robot.stop()'s timeouts."""
    from dresscapture.robots.franka.arm import STOP_TIMEOUT

    deadline = time.monotonic() + 2 * STOP_TIMEOUT + NO_PROGRESS
    while any(arm.in_motion.is_set() or arm.robot.is_in_control for arm in backend._arms):
        assert time.monotonic() < deadline, "an arm still runs its motion"
        time.sleep(0.01)


def wait_still(backend, arm: int, *, target=None, tolerance: float = 0.001) -> np.ndarray:
    """Wait until ``arm``'s end effector is at rest (and within ``tolerance`` m of ``target``).

    Rest as keypoint capture judges it (:class:`dresscapture.stillness.Stillness`), on
    the robot clock, from the newest states only — no state is drained, so a recorder may be
    running. Returns the resting position; raises if that takes more than 10 s of robot time.
    """
    from dresscapture.stillness import Stillness, StillnessTracker

    tracker = StillnessTracker(Stillness())

    def settled(state) -> bool:
        position = state.arms[arm].ee_position
        tracker.add(state.time, position)
        near = target is None or np.linalg.norm(position - np.asarray(target)) < tolerance
        return bool(near and tracker.settled())

    where = "" if target is None else f" at {np.round(target, 4).tolist()}"
    state = _wait_on_robot_clock(backend, settled, f"arm {arm} came to rest{where}", 10.0)
    return state.arms[arm].ee_position


#: How the operator's hand moves an arm in the tests (:func:`move_arm`): speed cap (m/s, the
#: hard maximum), acceleration (m/s^2) and jerk (m/s^3), brisker than a replay's defaults
#: (0.1 m/s, 0.25 m/s^2, 1 m/s^3). The simulated robots run slower than real time, several
#: times slower on a busy machine, so every robot second a test spends costs it more.
OPERATOR_HAND = {"speed_cap": 0.25, "acceleration": 1.0, "jerk": 4.0}


def move_arm(backend, arm: int, target: np.ndarray) -> None:
    """What an operator's hand does in the tests: bring ``arm``'s end effector to ``target``.

    A straight, planned motion through ``backend.follow`` (under the default speed cap); then
    waits until the arm rests on the target, judged on the robot's clock, as the operator waits
    before pressing Enter. No state is drained, so a recorder may be running.
    """
    from dresscapture.replay import SafetyLimits, plan_replay
    from dresscapture.robots.base import Mode

    backend.set_mode(Mode.HOLD)
    wait_still(backend, arm)  # the hold settles
    state = backend.read_state()
    start = state.arms[arm].ee_position
    steps = np.linspace(0.0, 1.0, 60)[:, None]
    plan = plan_replay(
        (start + steps * (np.asarray(target) - start))[None], state, backend.info.arms,
        SafetyLimits(**OPERATOR_HAND), arms=(arm,),
    )  # fmt: skip
    backend.follow(plan.path)
    _wait_on_robot_clock(
        backend, lambda _: backend.motion_finished(), f"arm {arm}'s motion finished",
        plan.path.duration + 10.0,
    )  # fmt: skip
    wait_still(backend, arm, target=target)


class KillMidPath:
    """A replay's ``on_states`` hook that kills ``server`` once arm 0 is ``at`` s into its path.

    Progress is judged by where arm 0 is, not by how many states came or how much time passed:
    a busy machine delays the motions' start (``follow()``) and makes the readers miss cycles,
    so a count of states would fire before the path began or never. The arm has run ``at`` s of
    its path once it is nearer to the planned position at ``at`` than the straight line from the
    start is long (the test paths move monotonically away from their start).
    """

    def __init__(self, server: SimProcess, path, at: float = 0.8, then=None) -> None:
        self.server = server
        self.start = path.positions[0, 0]
        k = int(np.searchsorted(path.times, at))
        self.distance = float(np.linalg.norm(path.positions[0, k] - self.start))
        self.then = then
        self.killed_at: float | None = None
        """Monotonic wall time of the kill, None until then."""

    def __call__(self, states) -> None:
        if self.then is not None:
            self.then(states)
        if self.killed_at is not None or not states:
            return
        travelled = np.linalg.norm(states[-1].arms[0].ee_position - self.start)
        if travelled >= self.distance:
            self.server.kill()
            self.killed_at = time.monotonic()


def base_pose(index: int) -> np.ndarray:
    """``T_world_base`` of simulated arm ``index``: :data:`WORLD_BASES` (x, y, z, yaw)."""
    x, y, z, yaw = WORLD_BASES[index]
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    pose[:3, 3] = (x, y, z)
    return pose


#: Environment variable with the process id of the test run that started a server.
PARENT_ENV = "FRANKY_SIM_PARENT"


def _die_with_parent() -> None:
    """Have the kernel kill this server when the test run that started it ends, however it
    ends: pytest-timeout's thread method and the hang guard exit the run with ``os._exit``,
    which runs no fixture's teardown, and a server left behind would keep a core busy
    (``PR_SET_PDEATHSIG``, Linux; elsewhere nothing changes)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0) != 0:
        return
    if os.getppid() != int(os.environ.get(PARENT_ENV, os.getppid())):
        os._exit(0)  # the run ended before the signal was asked for


def _serve(hosts: list[str]) -> None:
    """Run franky-sim's MuJoCo simulation with one FR3 per host until killed."""
    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    _die_with_parent()
    # A real control box is dedicated hardware; a simulated one sharing two cores with the test
    # runs at the most urgent normal priority where permitted (before it starts its threads,
    # which inherit it), so the test's load slows it less (see SERVER_NICE).
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, SERVER_NICE)

    with MujocoSimulator(enable_visualization=False) as sim:
        for i in range(len(hosts)):
            sim.add_robot(position=BASE_POSITIONS[i % len(BASE_POSITIONS)])
        with SimulationServer(sim, hostname_candidates=hosts) as server:
            print(READY_LINE, [r.hostname for r in server.robot_servers], flush=True)
            server.run_forever(realtime=SLOWDOWN)


if __name__ == "__main__":
    _serve(sys.argv[1:])
