"""The compiled arithmetic of the control tick (cabinet_emulator/jit.py): the same emulator with
numba switched off, and where its cache goes."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A short deterministic run through every compiled law: a PTP in position control, the peg
# pulled along the slot by the Cartesian impedance servo (contact), a moment of joint impedance.
_RUN = r"""
import json, math, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[1] + "/benchmarks")
from scenarios import slot_cabinet
from cabinet_emulator.cabinet import Cabinet
from libiiwa.protocol import Command, ControlMode, command_frame

result = {}
cabinet = Cabinet(clock="manual")
cabinet.handle(command_frame(Command.JOINT_POSITION, *np.radians([10, 40, -10, -80, 10, 50, 10])))
cabinet.advance(0.15)
result["ptp"] = cabinet.world.q.tolist() + cabinet.world.qd.tolist()
cabinet.handle(command_frame(Command.SET_CONTROL_MODE, ControlMode.JOINT_IMPEDANCE))
cabinet.advance(0.05)
result["joint impedance"] = cabinet.world.q.tolist() + cabinet.world.qd.tolist()

cabinet = slot_cabinet()      # the peg in the slot, Cartesian impedance servo (benchmarks/scenarios.py)
for step in range(3):
    tcp = cabinet.handle(command_frame(Command.EMPTY))[22:25]
    cabinet.handle(command_frame(Command.CARTESIAN_POSE, tcp[0] + 3.0, tcp[1] + 10.0, tcp[2] - 3.0,
                                 math.nan, math.nan, math.nan))
    cabinet.advance(1 / 15)
result["slot"] = cabinet.world.q.tolist() + cabinet.world.qd.tolist()
result["slot force"] = cabinet.arm.controller.last_force.tolist()
print(json.dumps(result))
"""


def _run(**environment) -> dict:
    completed = subprocess.run([sys.executable, "-c", _RUN, ROOT], capture_output=True, text=True, timeout=600,
                               env={**os.environ, **environment})
    assert completed.returncode == 0, completed.stderr[-3000:]
    return json.loads(completed.stdout.splitlines()[-1])


def test_the_emulator_runs_the_same_with_numba_disabled():
    # NUMBA_DISABLE_JIT=1 runs the kernels as the Python they are written in, for debugging.
    # Compiled code and CPython round the same IEEE operations alike, but their sin, cos and
    # sqrt may come from different libraries and differ in the last bit; through a stable closed
    # loop over ~400 ticks (with contact in the slot) such a difference stays far below 1e-9 rad
    # and 1e-9 rad/s (and 1e-6 N on forces of tens of newtons), while any real difference of a
    # law shows at 1e-4 or more. (On our machines the two runs agree to the last digit.)
    compiled = _run()
    plain = _run(NUMBA_DISABLE_JIT="1")
    assert compiled.keys() == plain.keys()
    for key in compiled:
        tolerance = 1e-6 if key.endswith("force") else 1e-9
        np.testing.assert_allclose(plain[key], compiled[key], rtol=0, atol=tolerance, err_msg=key)
    # The runs did something: the arm moved, and the slot pushed back on the servo.
    assert np.abs(np.array(compiled["ptp"][7:])).max() > 0.1
    assert np.abs(np.array(compiled["slot force"])).max() > 1.0


def test_the_cache_falls_back_to_the_temporary_folder(monkeypatch, tmp_path):
    # A read-only installation with no writable home: numba would refuse to cache (an error on
    # import); the cache goes to the temporary folder instead.
    import numba
    from cabinet_emulator import jit

    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setattr(jit, "_numba_finds_a_place", lambda: False)
    monkeypatch.setattr(jit.tempfile, "gettempdir", lambda: str(tmp_path))
    jit._choose_cache_dir()
    assert numba.config.CACHE_DIR.startswith(str(tmp_path))
    # A directory the user chose is kept.
    monkeypatch.setattr(numba.config, "CACHE_DIR", "/somewhere/chosen")
    jit._choose_cache_dir()
    assert numba.config.CACHE_DIR == "/somewhere/chosen"


def test_numba_finds_a_place_for_this_checkout():
    from cabinet_emulator import jit

    assert jit._numba_finds_a_place()


def _servo_tick_run(fast: bool):
    """A hash of the slot's extraction (benchmarks/scenarios.py) and of an extraction episode with
    the Lissajous overlay and the force filter (iiwa_envs), with Arm's servo tick taken or not;
    and how many ticks took it."""
    import hashlib
    import sys
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import gymnasium
    import iiwa_envs  # noqa: F401  (registers the environments)
    from iiwa_envs.baseline import full_length_step
    from scenarios import slot_cabinet, slot_step

    digest, taken = hashlib.sha256(), [0]

    def choosing(arm):
        servo_tick = arm._following_servo_tick

        def choose() -> bool:
            done = fast and servo_tick()
            taken[0] += done
            return done
        arm._following_servo_tick = choose

    cabinet, rng = slot_cabinet(), np.random.default_rng(3)
    choosing(cabinet.arm)
    for _ in range(20):
        slot_step(cabinet, rng)
        digest.update(cabinet.world.q.tobytes() + cabinet.world.qd.tobytes() + cabinet.world.external_torque().tobytes())
    env = gymnasium.make("libiiwa/Extraction-v0", max_episode_steps=12)
    env.reset(seed=5, options=dict(gap=0.25e-3, friction=0.5, polar=60.0, azimuth=30.0))
    clock = env.unwrapped.cell.emulator.cabinet.clock
    choosing(env.unwrapped.cell.emulator.arm)
    before = clock.ticks
    for _ in range(12):
        observation, *_ = env.step(full_length_step(env.unwrapped.frame.opening_direction))
        digest.update(observation.tobytes())
    ticks = cabinet.clock.ticks + clock.ticks - before
    env.close()
    return digest.hexdigest(), taken[0], ticks


def test_the_servo_tick_is_the_general_tick_to_the_last_bit():
    """Arm's one-call tick of a moving Cartesian servo (learning and the overlay study take it at
    most ticks) gives the general tick's run exactly."""
    general, fast = _servo_tick_run(False), _servo_tick_run(True)
    assert general[1] == 0 and fast[1] > 0.5 * fast[2], f"the servo tick took {fast[1]} of {fast[2]} ticks"
    assert fast[0] == general[0]
