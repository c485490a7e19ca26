"""Performance of the client and the emulator, each figure beside a baseline measured in the same run.

    python benchmarks/run.py            # everything, a table at the end
    python benchmarks/run.py --quick    # shorter runs

1. Poll round trip: LibIiwa → daemon (another process, realtime physics running), beside a bare
   loopback echo of the same frame sizes in another process (the floor, benchmarks/echo.py), in
   alternating blocks; in the default placement (nothing pinned, as a user runs them), pinned with
   the peers on another core, and all on one core.
2. Servo streaming: a 1 kHz loop of joint targets in the servo interface against the daemon.
3. Simulation speed (manual clock): a control tick's cost ÷ a bare mj_step of the same model from
   the same states (benchmarks/scenarios.py's PhysicsBaseline), beside the absolute real-time
   factor: free-space PTP in position control (2.5 s segments, and back to back) and the Cartesian
   impedance servo with the peg in the slot; five rounds each, median and range.
4. Start-up and footprint: client import time, daemon ready-to-accept time, daemon RSS.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import re
import socket
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from libiiwa import ControlInterface, LibIiwa  # noqa: E402
from libiiwa.link import read_exactly  # noqa: E402


def percentiles(samples):
    a = np.asarray(samples) * 1e6
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def _pinned(cpus):
    """A preexec_fn that confines a child process (and every thread it starts) to ``cpus``; None
    leaves it to the scheduler."""
    return None if cpus is None else (lambda: os.sched_setaffinity(0, cpus))


@contextmanager
def daemon(*extra, cpus=None):
    process = subprocess.Popen([sys.executable, "-m", "cabinet_emulator", "--port", "0", "--log-level", "WARNING",
                                *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                               preexec_fn=_pinned(cpus))
    started = time.perf_counter()
    try:
        line = process.stdout.readline()
        ready = time.perf_counter() - started
        match = re.search(r"listening on ([\d.]+):(\d+)", line)
        if not match:
            raise RuntimeError(f"daemon did not start: {line!r}")
        yield process, match.group(1), int(match.group(2)), ready
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()


class EchoFloor:
    """A bare loopback echo of the same frame sizes (benchmarks/echo.py), a process of its own like
    the daemon, on the given ``cpus``."""

    def __init__(self, cpus=None, command_size: int = 32, state_size: int = 152) -> None:
        self.command_size, self.state_size = command_size, state_size
        self._process = subprocess.Popen(
            [sys.executable, os.path.join(ROOT, "benchmarks", "echo.py"), str(command_size), str(state_size)],
            stdout=subprocess.PIPE, text=True, preexec_fn=_pinned(cpus))
        host, port = re.search(r"listening on ([\d.]+):(\d+)", self._process.stdout.readline()).groups()
        self._client = socket.create_connection((host, int(port)))
        self._client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def round_trips(self, count: int) -> list:
        return raw_round_trips(self._client, count, self.command_size, self.state_size)

    def close(self) -> None:
        self._client.close()
        self._process.wait(timeout=10)


def placements():
    """Where the poll benchmark puts its processes: (name, this process's CPU, the peers' CPU),
    None for "wherever the scheduler puts them".

    The default placement pins nothing: what a user running a client and the daemon gets. Pinned,
    the benchmark's process is on one CPU and the daemon and the echo together on another (or all
    on one CPU): placement decides the floor (waking a process on the other vCPU of this VM costs
    ~25 µs each way, as the guest halts idle vCPUs at once; on the same one it costs a context
    switch), and pinned, poll and floor are sure to share one."""
    cpus = sorted(os.sched_getaffinity(0))
    one = [("one core", cpus[0], cpus[0])]
    return [("default placement", None, None)] + \
        ([("separate cores", cpus[0], cpus[1])] if len(cpus) > 1 else []) + one


def raw_round_trips(sock: socket.socket, count: int, command_size: int = 32, state_size: int = 152) -> list:
    """``count`` round trips of an all-zero frame (a poll, command 0) on a bare socket."""
    request, times = bytes(command_size), []
    for _ in range(count):
        start = time.perf_counter()
        sock.sendall(request)
        read_exactly(sock, state_size)
        times.append(time.perf_counter() - start)
    return times


def bench_poll(count: int, client_cpu=None, peer_cpu=None, block: int = 500):
    """Polls and floor round trips in alternating blocks, so both see the same machine (a shared
    VM's speed drifts by tens of percent within a minute). A CPU of None pins nothing.

    Each round: a block of LibIiwa polls, a block of bare polls (the same frame from a bare
    socket: the daemon's share without the client library's), a block of echo round trips. The
    daemon serves one peer at a time, so the two kinds of poll take turns on fresh connections."""
    affinity = os.sched_getaffinity(0)
    if client_cpu is not None:
        os.sched_setaffinity(0, {client_cpu})
    peers = None if peer_cpu is None else {peer_cpu}
    floor = EchoFloor(cpus=peers)
    times, raw_times, floor_times, polling = [], [], [], 0.0
    warm = 50
    try:
        with daemon("--clock", "realtime", cpus=peers) as (_, host, port, _ready):
            floor.round_trips(200)
            while len(times) < count:
                with LibIiwa.connect(host, port, timeout=5) as iiwa:
                    for _ in range(warm):
                        iiwa.state()
                    begin = time.perf_counter()
                    for _ in range(block):
                        start = time.perf_counter()
                        iiwa.state()
                        times.append(time.perf_counter() - start)
                    polling += time.perf_counter() - begin
                with socket.create_connection((host, port), timeout=5) as raw:
                    raw.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    raw.settimeout(None)
                    raw_times += raw_round_trips(raw, warm + block)[warm:]
                floor_times += floor.round_trips(block)
    finally:
        floor.close()
        os.sched_setaffinity(0, affinity)
    return percentiles(times), len(times) / polling, percentiles(floor_times), percentiles(raw_times)


def bench_servo(seconds: float):
    with daemon("--clock", "realtime") as (_, host, port, _ready):
        with LibIiwa.connect(host, port, timeout=5) as iiwa:
            iiwa.set_control_interface(ControlInterface.SERVO)
            q0 = iiwa.state().joint_position.copy()
            period = 1e-3
            cycles = int(seconds / period)
            late = 0
            start = time.perf_counter()
            next_due = start
            for k in range(cycles):
                target = q0.copy()
                target[0] += 0.2 * math.sin(2 * math.pi * 0.5 * k * period)
                iiwa.command_joint_position(target)
                now = time.perf_counter()
                if now - next_due > 2e-3:
                    late += 1
                next_due += period
                pause = next_due - time.perf_counter()
                if pause > 0:
                    time.sleep(pause)
            elapsed = time.perf_counter() - start
    return cycles / elapsed, late / cycles


def _ptps(seconds: float, back_to_back: bool):
    """Two PTPs in turn, each given 2.5 s (0.74 s of motion, then holding still) or, back to back,
    commanded when the last one ends (every tick in motion)."""
    from scenarios import PhysicsBaseline, ptp_cabinet, ptp_segment

    cabinet = ptp_cabinet()
    baseline = PhysicsBaseline(cabinet)
    baseline.reserve(seconds + 2.5)
    start, simulated, index = time.perf_counter(), 0.0, 0
    while simulated < seconds:
        simulated += ptp_segment(cabinet, index, None if back_to_back else 2.5, advance=baseline.advance)
        index += 1
    return simulated, time.perf_counter() - start, baseline


def _slot_servo(seconds: float):
    from scenarios import PhysicsBaseline, slot_cabinet, slot_step

    cabinet, rng = slot_cabinet(), np.random.default_rng(0)
    baseline = PhysicsBaseline(cabinet)
    baseline.reserve(seconds + 1.0)
    start, simulated = time.perf_counter(), 0.0
    while simulated < seconds:
        simulated += slot_step(cabinet, rng, advance=baseline.advance)
    return simulated, time.perf_counter() - start, baseline


SIMULATIONS = {"ptp_position": lambda seconds: _ptps(seconds, back_to_back=False),
               "ptp_position_moving": lambda seconds: _ptps(seconds, back_to_back=True),
               "slot_cartesian_impedance": _slot_servo}


def bench_simulation(seconds: float, repeats: int = 5):
    """Per scenario, each measured `repeats` times round-robin, (median, lowest, highest) of the
    real-time factor and of the tick's cost ÷ a bare mj_step of the same model from the same states
    (timed right after each round, so both see the same machine)."""
    factors = {name: [] for name in SIMULATIONS}
    ratios = {name: [] for name in SIMULATIONS}
    bare_factors = {name: [] for name in SIMULATIONS}
    for _ in range(repeats):
        for name, simulate in SIMULATIONS.items():
            simulated, elapsed, baseline = simulate(seconds / repeats)
            tick = elapsed / round(simulated / baseline.model.opt.timestep)
            bare = baseline.seconds_per_step()
            factors[name].append(simulated / elapsed)
            ratios[name].append(tick / bare)
            bare_factors[name].append(baseline.model.opt.timestep / bare)

    def summary(values):
        return float(np.median(values)), min(values), max(values)
    return {name: (summary(factors[name]), summary(ratios[name]), summary(bare_factors[name])) for name in SIMULATIONS}


def bench_startup():
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import libiiwa"], check=True, cwd=ROOT)
    import_with_python = time.perf_counter() - start
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    bare_python = time.perf_counter() - start
    with daemon("--clock", "realtime") as (process, _host, _port, ready):
        time.sleep(0.5)
        with open(f"/proc/{process.pid}/status") as status:
            rss = next(int(line.split()[1]) for line in status if line.startswith("VmRSS")) / 1024
    return import_with_python - bare_python, bare_python, ready, rss


PARTS = ("poll", "servo", "simulation", "startup")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", action="append", choices=PARTS, metavar="PART",
                        help=f"run only this part, one of {', '.join(PARTS)} (repeatable)")
    args = parser.parse_args()
    parts = args.only or PARTS
    polls = 3000 if args.quick else 20000
    rows = []
    for place, client_cpu, peer_cpu in (placements() if "poll" in parts else ()):
        poll, rate, floor, bare = bench_poll(polls, client_cpu, peer_cpu)
        # The targets are for a client and a daemon as a user runs them (default placement) and
        # for the daemon on a core of its own; all on one core the client, the daemon and the
        # echo take turns on one vCPU (reported, not a target).
        shared = client_cpu is not None and client_cpu == peer_cpu
        where = f"poll, {place}" + ("" if client_cpu is None else f" (CPU {client_cpu} → {peer_cpu})")
        rows.append((f"{where} p50", f"{poll['p50']:.0f} µs", f"echo floor p50 {floor['p50']:.0f} µs",
                     f"{poll['p50'] / floor['p50']:.2f}× floor" + ("" if shared else " (target ≤ 2.0×)")))
        rows.append((f"{where} p99", f"{poll['p99']:.0f} µs", f"echo floor p99 {floor['p99']:.0f} µs",
                     "" if shared else "target ≤ 250 µs"))
        rows.append((f"{where} max", f"{poll['max']:.0f} µs", f"echo floor max {floor['max']:.0f} µs", ""))
        rows.append((f"{where}, bare socket p50", f"{bare['p50']:.0f} µs", f"echo floor p50 {floor['p50']:.0f} µs",
                     f"{bare['p50'] / floor['p50']:.2f}× floor (the daemon's share)"))
        rows.append((f"{where}, bare socket p99", f"{bare['p99']:.0f} µs", f"echo floor p99 {floor['p99']:.0f} µs", ""))
        rows.append((f"{where}, polls/s", f"{rate:.0f}", f"echo {1e6 / floor['p50']:.0f} (from p50)", ""))
    if "servo" in parts:
        servo_rate, late = bench_servo(2.0 if args.quick else 10.0)
        rows.append(("servo streaming rate", f"{servo_rate:.0f} Hz", "loop target 1000 Hz", "target ≥ 990 Hz"))
        rows.append(("servo cycles later than 2 ms", f"{100 * late:.2f} %", "", "target < 0.1 %"))
    if "simulation" in parts:
        sim = bench_simulation(5.0 if args.quick else 20.0)

        def factor(values, digits=0):
            median, low, high = values
            return f"{median:.{max(digits, 1)}f}× ({low:.{digits}f}–{high:.{digits}f}×)"
        for name, title, target in (("ptp_position", "PTP, position", "≤ 2.0×"),
                                    ("ptp_position_moving", "PTP back to back", "every tick in motion"),
                                    ("slot_cartesian_impedance", "slot, Cartesian imp. servo", "≤ 2.2×")):
            real_time, ratio, bare = sim[name]
            rows.append((f"tick ÷ bare mj_step, {title}", factor(ratio, 2),
                         f"bare mj_step {factor(bare)} real time", f"target {target}" if target[0] == "≤" else target))
            rows.append((f"  real-time factor, {title}", factor(real_time), "wall clock = 1×", ""))
    if "startup" in parts:
        import_time, bare, ready, rss = bench_startup()
        rows.append(("client import time", f"{import_time * 1e3:.0f} ms", f"bare python start {bare * 1e3:.0f} ms", ""))
        rows.append(("daemon ready to accept", f"{ready * 1e3:.0f} ms", f"bare python start {bare * 1e3:.0f} ms",
                     "target ≤ 1.5 s (warm numba cache)"))
        rows.append(("daemon RSS", f"{rss:.0f} MiB", "", ""))
    print(f"\nmachine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}\n")
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for row in rows:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths)))


if __name__ == "__main__":
    main()
