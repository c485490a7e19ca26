"""Instructions per control tick (and per poll), counted by callgrind: figures the VM's timing noise
does not move.

    python benchmarks/instructions.py            # the three ticks, a poll and the bare-physics baselines (needs valgrind)
    python benchmarks/instructions.py ptp        # any of: ptp, slot, study, poll, ptp-bare, slot-bare

Wall-clock figures on a shared machine drift by tens of percent within minutes (benchmarks/README.md),
which hides a 10 % change of the tick. Valgrind's callgrind counts the instructions a program
executes, which repeats to within ≈ 10 % for the same code and inputs (the rest: memory
layout and the garbage collector's timing). Each scenario runs twice under it, for
one and for two simulated seconds after the same set-up; the difference over 1000 ticks is the cost
of a tick, set-up and imports cancelled out. The counts include MuJoCo, Pinocchio and Ruckig.
The poll scenario does the same with 1000 and 2000 polls (LibIiwa → emulator over loopback, both
in this process, manual clock): both ends' Python per round trip, without the kernel's share.
``ptp-bare`` and ``slot-bare`` are the baseline of ``ptp`` and ``slot``: bare ``mj_step`` of the
same model from the states of the scenario's second second, the one its count measures (every 50
ticks, stepped 50 ticks under the torques last applied), counted for one and for two passes over
copies made beforehand; tick ÷ bare is then a ratio the VM's noise does not move.
Numba's cache is warmed by one run outside callgrind first, compiled for a generic x86-64
(NUMBA_CPU_NAME=generic) so that the runs under callgrind find it.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TICKS_PER_SECOND = 1000


def scenario(name: str, seconds: int) -> float:
    """Run scenario ``name`` for ``seconds`` simulated seconds after its set-up (in this process);
    returns the simulated time it reached."""
    import numpy as np
    from scenarios import ptp_cabinet, ptp_segment, slot_cabinet, slot_step

    if name == "ptp":       # PTPs in position control, each followed by holding still
        cabinet = ptp_cabinet()
        for i in range(seconds):
            ptp_segment(cabinet, i, duration=1.0)
        return cabinet.world.time
    if name == "slot":      # Cartesian impedance servo pulling the peg along the slot at 15 Hz
        cabinet, rng = slot_cabinet(), np.random.default_rng(0)
        for _ in range(seconds * 15):
            slot_step(cabinet, rng)
        return cabinet.world.time
    if name == "study":   # one overlay-study run: rigid contact, Lissajous XZ, 10 ms force filter
        from examples.overlay_study.parameters import RunSpec
        from examples.overlay_study.run import Setup, run_one
        record = run_one(RunSpec("lissajous", "XZ", 7.5, 3.0, 1),
                         Setup(contact="rigid", sensor_filter=0.01, max_time=seconds))
        return record["metrics"]["sim_s"]
    if name.endswith("-bare"):   # bare mj_step from the states of the scenario's second second
        from scenarios import PhysicsBaseline
        base = name[:-len("-bare")]
        cabinet = ptp_cabinet() if base == "ptp" else slot_cabinet()
        baseline, rng = PhysicsBaseline(cabinet), np.random.default_rng(0)
        baseline.reserve(4.0)
        for i in range(2 if base == "ptp" else 30):
            if i == (1 if base == "ptp" else 15):
                baseline.log.clear()   # the ticks the scenario's count measures: its second second
            if base == "ptp":
                ptp_segment(cabinet, i, duration=1.0, advance=baseline.advance)
            else:
                slot_step(cabinet, rng, advance=baseline.advance)
        # Both counted runs record alike; the second steps the states twice, the first once, so
        # the difference is stepping alone (and setting a state, a few hundred values, per 50 steps).
        for _ in range(seconds):
            _, stepped = baseline.log.bare_seconds()
        return seconds * stepped * cabinet.world.mj_model.opt.timestep
    if name == "poll":      # round trips of command 0, a thousand per "second"
        from cabinet_emulator import Emulator
        with Emulator() as emulator:
            iiwa = emulator.client(timeout=5.0)
            iiwa.state()
            answered = sum(iiwa.state().is_ready_to_move for _ in range(seconds * TICKS_PER_SECOND))
        return answered / TICKS_PER_SECOND
    raise ValueError(f"unknown scenario {name!r}")


SCENARIOS = ("ptp", "slot", "study", "poll", "ptp-bare", "slot-bare")


# Numba's cache is keyed on the CPU it compiled for, and valgrind presents a CPU of its own: without
# a fixed target every counted run would compile everything afresh (for minutes, under callgrind).
_ENVIRONMENT = {**os.environ, "PYTHONHASHSEED": "0",   # string hashing changes dict work per run
                "NUMBA_CPU_NAME": "generic"}


def _count(name: str, seconds: int, folder: str) -> int:
    out = os.path.join(folder, f"callgrind.{name}.{seconds}")
    result = subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, __file__,
         "--run", name, str(seconds)], capture_output=True, text=True, cwd=ROOT, env=_ENVIRONMENT)
    match = re.search(r"Collected : (\d+)", result.stderr)
    illegal = re.search(r"Illegal opcode at address \S+\s+==\d+==\s+at \S+: (\S+) \(in (\S+)\)", result.stderr)
    if illegal:     # valgrind 3.19 (Debian bookworm) does not know an instruction mujoco 4.2's build uses
        sys.exit(f"{_valgrind_version()} stops at an instruction it does not know, in {illegal.group(1)} "
                 f"of {os.path.basename(illegal.group(2))} (scenario {name}): a newer valgrind is needed")
    if result.returncode != 0 or not match:
        raise RuntimeError(f"callgrind failed for {name}: {result.stderr[-2000:]}")
    return int(match.group(1))


def _valgrind_version() -> str:
    return subprocess.run(["valgrind", "--version"], capture_output=True, text=True).stdout.strip()


def _warm(name: str) -> None:
    """One run outside callgrind first, so that numba's on-disk cache holds every compiled function
    the scenario calls: otherwise the first counted run would compile and the second load."""
    subprocess.run([sys.executable, __file__, "--run", name, "2"], check=True, cwd=ROOT, env=_ENVIRONMENT)


def instructions_per_tick(name: str) -> int:
    _warm(name)
    with tempfile.TemporaryDirectory() as folder:
        return (_count(name, 2, folder) - _count(name, 1, folder)) // TICKS_PER_SECOND


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", metavar="SCENARIO", help=f"any of {', '.join(SCENARIOS)} (default: all)")
    parser.add_argument("--run", nargs=2, metavar=("SCENARIO", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.run:
        scenario(args.run[0], int(args.run[1]))
        return
    unknown = [name for name in args.scenarios if name not in SCENARIOS]
    if unknown:
        parser.error(f"unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed (apt-get install valgrind)")
    for name in args.scenarios or SCENARIOS:
        unit = "poll" if name == "poll" else "bare mj_step" if name.endswith("-bare") else "tick"
        print(f"{name:6s} {instructions_per_tick(name) / 1000:8.1f} k instructions per {unit}", flush=True)


if __name__ == "__main__":
    main()
