"""Fuzz soak of the emulator daemon: a long run of random frames and garbage, invariants checked.

    python benchmarks/soak.py                      # 1,000,000 frames, float32, fast clock
    python benchmarks/soak.py --minutes 10         # as many frames as fit in 10 minutes
    python benchmarks/soak.py --frames 200000 --double --clock realtime

Starts ``python -m cabinet_emulator --port 0`` in a subprocess and drives it with the frame
generator of tests/test_fuzz.py (real codes with near-home, boundary and absurd arguments; codes no
client sends), pipelined in batches over one connection, with random garbage between batches
(which shifts the frame boundary) and a new session every ``--session`` frames. Every reply is
checked (one state frame per complete frame, all 38 values finite, flags 0/1, last error −16…−10,
joints within their limits and speeds). At the end the daemon must still be alive and serve a
plain LibIiwa: a poll and a PTP that reaches its target. Prints frames/s as it goes.
This is not a test (see tests/test_fuzz.py for the bounded ones); exit status 1 on any violation.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

from cabinet_emulator.model import RobotModel  # noqa: E402
from libiiwa import LibIiwa  # noqa: E402
from test_fuzz import FrameGenerator, FuzzPeer, check_states  # noqa: E402

READY = re.compile(r"iiwa-emulator ready \(listening on (.+):(\d+)\)")


def start_daemon(args, log):
    argv = [sys.executable, "-m", "cabinet_emulator", "--port", "0", "--clock", args.clock,
            "--robot", args.robot, "--log-level", "ERROR"] + (["--double"] if args.double else [])
    process = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=log, text=True)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        match = READY.search(line)
        if match:
            return process, (match.group(1), int(match.group(2)))
    process.kill()
    raise SystemExit(f"the daemon did not start; log:\n{_log_text(log)}")


def _log_text(log) -> str:
    log.flush()
    log.seek(0)
    return log.read()[-4000:]


def final_check(address, double: bool, model) -> None:
    with LibIiwa.connect(*address, double_precision=double, timeout=60.0) as iiwa:
        state = iiwa.state()
        target = np.clip(state.joint_position, model.q_min + 0.3, model.q_max - 0.3) + 0.1
        assert iiwa.command_joint_position(target)
        assert iiwa.wait_motion_done(timeout=60.0), "the final PTP did not end"
        reached = np.abs(iiwa.state().joint_position - target).max()
        assert reached < 1e-3, f"the final PTP ended {reached:.2e} rad from its target"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=1_000_000, help="frames to send (default 1,000,000)")
    p.add_argument("--minutes", type=float, default=None, help="run this long instead of --frames")
    p.add_argument("--double", action="store_true", help="float64 frames")
    p.add_argument("--clock", choices=("fast", "realtime"), default="fast")
    p.add_argument("--robot", choices=("iiwa14", "iiwa7"), default="iiwa14")
    p.add_argument("--batch", type=int, default=50, help="frames pipelined per batch")
    p.add_argument("--session", type=int, default=20_000, help="frames per connection")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    model = RobotModel(args.robot)
    generator = FrameGenerator(args.seed)
    rng = np.random.default_rng(args.seed + 1)
    end_time = None if args.minutes is None else time.monotonic() + 60.0 * args.minutes
    log = tempfile.TemporaryFile(mode="w+")
    process, address = start_daemon(args, log)
    print(f"daemon pid {process.pid} on {address[0]}:{address[1]}, {'float64' if args.double else 'float32'}, "
          f"{args.clock} clock", flush=True)
    answered = sessions = garbage = 0
    began = last_report = time.monotonic()
    failure = None
    try:
        peer, in_session = FuzzPeer(address, args.double), 0
        sessions = 1
        while (answered < args.frames) if end_time is None else (time.monotonic() < end_time):
            states = peer.exchange(generator.frames(args.batch))
            check_states(states, model.q_min, model.q_max, model.v_max, f"after {answered} frames")
            answered += len(states)
            in_session += len(states)
            if rng.random() < 0.2:                              # garbage between frames
                peer.send_bytes(rng.bytes(int(rng.integers(1, 3 * peer.codec.command_size))))
                garbage += 1
                states = peer.read_due()
                check_states(states, model.q_min, model.q_max, model.v_max, f"garbage after {answered} frames")
                answered += len(states)
            if in_session >= args.session:
                peer.send_bytes(rng.bytes(int(rng.integers(0, peer.codec.command_size))))  # a frame cut short
                peer.close()
                time.sleep(0.05)                                # the session winds up
                peer, in_session = FuzzPeer(address, args.double), 0
                sessions += 1
            now = time.monotonic()
            if now - last_report >= 5.0:
                print(f"{answered:>10,} frames  {answered / (now - began):8,.0f} frames/s  "
                      f"{sessions} sessions  {garbage} garbage bursts", flush=True)
                last_report = now
        peer.close()
        if process.poll() is not None:
            raise AssertionError(f"the daemon exited with {process.returncode}")
        time.sleep(0.1)
        final_check(address, args.double, model)
    except (AssertionError, OSError) as error:
        failure = error
    finally:
        elapsed = time.monotonic() - began
        alive = process.poll() is None
        process.terminate()
        try:
            process.wait(10.0)
        except subprocess.TimeoutExpired:
            process.kill()
    print(f"\n{answered:,} frames in {elapsed:.1f} s: {answered / elapsed:,.0f} frames/s, {sessions} sessions, "
          f"{garbage} garbage bursts; daemon alive at the end: {alive}")
    if failure is not None:
        print(f"INVARIANT VIOLATED: {failure}\ndaemon log (tail):\n{_log_text(log)}")
        return 1
    print("all invariants held; the daemon served a normal client afterwards (poll + PTP to target)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
