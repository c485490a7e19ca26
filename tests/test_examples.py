"""Every script in examples/ runs against one emulator daemon (realtime clock) and exits 0.

One daemon serves the whole module, as a user's would: each script is a new session (fresh
settings) but the arm stays where the previous script left it, so each example must bring the arm
to a known pose itself. Studies and benchmarks (examples/overlay_study*) are not run here.
"""

from __future__ import annotations

import glob
import os
import subprocess
import sys
import time

import pytest

from test_daemon import Daemon

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "examples")
SCRIPT_TIMEOUT = 30.0   # s per script; each measures under ~6 s with the realtime clock

#: words each script's output must contain (beyond exiting 0)
EXPECTED = {
    "read_state.py": ["joints", "quaternion", "wrench", "round trip", "last_error=NO_ERROR"],
    "asynchronous_motion.py": ["progress to A", "replacing", "to B: done = True", "stopped on the way"],
    "move_until_contact.py": ["has_fired_condition = True", "retracted"],
    "impedance.py": ["deflection along TCP Z", "F/K"],
    "force_overlay.py": ["peak-to-peak", "2A/K"],
    "servo_streaming.py": ["targets in", "Hz", "tracking error", "late"],
    "error_handling.py": ["InvalidArgument, nothing sent", "is_new=True", "is_new=False", "sticky",
                          "returned False"],
    "demo.py": ["PTP to a joint target", "CIRC", "refused as expected", "last round trip"],
}


def scripts():
    found = sorted(os.path.basename(p) for p in glob.glob(os.path.join(EXAMPLES, "*.py")))
    return [name for name in found if not name.startswith("overlay_study")]


@pytest.fixture(scope="module")
def emulator():
    daemon = Daemon("--port", "0", "--clock", "realtime", "--log-level", "WARNING")
    try:
        yield daemon.start()
    finally:
        daemon.kill()


def test_every_example_is_covered():
    assert set(scripts()) <= set(EXPECTED), f"add expected words for {set(scripts()) - set(EXPECTED)}"


@pytest.mark.timeout(SCRIPT_TIMEOUT + 15)
@pytest.mark.parametrize("name", scripts())
def test_example_runs(emulator, name):
    began = time.monotonic()
    try:
        run = subprocess.run([sys.executable, os.path.join(EXAMPLES, name), "--port", str(emulator.port)],
                             cwd=ROOT, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                             timeout=SCRIPT_TIMEOUT)
    except subprocess.TimeoutExpired as expired:
        pytest.fail(f"{name} did not finish within {SCRIPT_TIMEOUT} s; output so far:\n{expired.stdout}\n"
                    f"daemon log:\n{emulator.log()}")
    elapsed = time.monotonic() - began
    assert run.returncode == 0, f"{name} exited {run.returncode} after {elapsed:.1f} s:\n{run.stdout}\n{run.stderr}"
    for word in EXPECTED[name]:
        assert word in run.stdout, f"{name}: {word!r} missing from its output:\n{run.stdout}"
    assert emulator.process.poll() is None, f"the daemon died during {name}:\n{emulator.log()}"


@pytest.mark.parametrize("module", ["cabinet_emulator", "examples.overlay_study", "iiwa_envs.train",
                                    "iiwa_envs.evaluate", "iiwa_envs.rollout"])
def test_every_command_explains_itself(module):
    """``--help`` of each command-line program prints its options (argparse formats help texts with
    %, so a description with a bare "±15 %" in it broke the overlay study's)."""
    done = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": ROOT}, timeout=120)
    assert done.returncode == 0, done.stderr[-1500:]
    assert "usage:" in done.stdout and "--" in done.stdout
