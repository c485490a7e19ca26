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


def _servo_tick_run(mode: str, step: float = 1.0):
    """A hash of the slot's extraction (benchmarks/scenarios.py) and of an extraction episode with
    the Lissajous overlay and the force filter (iiwa_envs), ticked by the general tick only
    (``mode`` "general"), also by Arm's one-call servo tick ("servo tick"), or also by its
    compiled loop over servo ticks ("loop", as the emulator runs); and how many ticks each of the
    last two took, and how many ran. The episode's actions are ``step`` of a full step along the
    slot (a short one reaches its target early in the step, and the servo rests there)."""
    import hashlib
    import sys
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import gymnasium
    import iiwa_envs  # noqa: F401  (registers the environments)
    from iiwa_envs.baseline import full_length_step
    from scenarios import slot_cabinet, slot_step

    digest, taken = hashlib.sha256(), {"servo tick": 0, "loop": 0}

    def choosing(arm):
        servo_tick, loop = arm._following_servo_tick, arm._loop_servo_ticks

        def choose_tick() -> bool:
            done = mode != "general" and servo_tick()
            taken["servo tick"] += done
            return done

        def choose_loop(count: int) -> int:
            done = loop(count) if mode == "loop" else 0
            taken["loop"] += done
            return done
        arm._following_servo_tick, arm._loop_servo_ticks = choose_tick, choose_loop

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
        observation, *_ = env.step(step * full_length_step(env.unwrapped.frame.opening_direction))
        digest.update(observation.tobytes())
    ticks = cabinet.clock.ticks + clock.ticks - before
    env.close()
    return digest.hexdigest(), taken, ticks


def test_the_servo_tick_and_the_compiled_loop_are_the_general_tick_to_the_last_bit():
    """Arm's one-call tick of a moving Cartesian servo and its compiled loop over such ticks
    (learning and the overlay study take them at most ticks) give the general tick's run exactly."""
    general, fast, loop = _servo_tick_run("general"), _servo_tick_run("servo tick"), _servo_tick_run("loop")
    assert general[1] == {"servo tick": 0, "loop": 0}
    assert fast[1]["servo tick"] > 0.5 * fast[2], f"the servo tick took {fast[1]} of {fast[2]} ticks"
    assert loop[1]["loop"] > 0.5 * loop[2], f"the loop took {loop[1]} of {loop[2]} ticks"
    assert fast[0] == general[0]
    assert loop[0] == general[0]


def test_the_compiled_loop_also_runs_a_servo_resting_at_its_target_as_the_general_tick():
    """Steps of a tenth of a full one: the servo reaches each target within a third of the step
    and rests there for the rest; the loop takes those ticks too (they were left to the general
    tick, 6 % of a learning run's ticks at ten times the cost), to the last bit."""
    general, loop = _servo_tick_run("general", step=0.1), _servo_tick_run("loop", step=0.1)
    assert loop[1]["loop"] > 0.95 * loop[2], f"the loop took {loop[1]} of {loop[2]} ticks"
    assert loop[0] == general[0]


def _slot_run(loop: bool, prepare, steps: int = 12, each_step=None):
    """The slot's extraction after ``prepare(cabinet)`` (and ``each_step(cabinet, step)`` before
    each step), with the compiled servo loop or without; a hash of the run, the statuses the loop
    ended with, and the arm's motion errors."""
    import hashlib
    import sys
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    from scenarios import slot_cabinet, slot_step

    cabinet, rng, digest = slot_cabinet(), np.random.default_rng(7), hashlib.sha256()
    prepare(cabinet)
    arm, statuses = cabinet.arm, []
    original = arm._loop_servo_ticks
    arm._loop_servo_ticks = original if loop else (lambda count: 0)
    from cabinet_emulator import arm as arm_module
    compiled = arm_module._servo_ticks

    def recorded(*args):
        done, status = compiled(*args)
        statuses.append(int(status))
        return done, status
    arm_module._servo_ticks = recorded
    errors, report = [], arm.on_motion_error

    def reported(message):
        errors.append(message)
        report(message)
    arm.on_motion_error = reported
    try:
        for step in range(steps):
            if each_step is not None:
                each_step(cabinet, step)
            slot_step(cabinet, rng)
            digest.update(cabinet.world.q.tobytes() + cabinet.world.qd.tobytes() +
                          cabinet.world.external_torque().tobytes() + cabinet.arm.controller.last_force.tobytes())
        digest.update(str(cabinet.settings.last_error).encode() + cabinet.last_refusal.encode())
    finally:
        arm_module._servo_ticks = compiled
    return digest.hexdigest(), statuses, " ".join(errors)


def _friction_loss(cabinet):
    # A friction-loss row on A1 in every step: constraint rows other than contacts, which the
    # loop leaves to Python's sensing.
    cabinet.world.mj_model.dof_frictionloss[cabinet.world._dof.start] = 0.05


def _supervised(cabinet):
    # Bounds of zero: the loop's supervision bound trips at every tick and Python looks closer
    # (with the real thresholds, so nothing stops).
    cabinet.arm._safe_speed_min = cabinet.arm._speed_reserve_min = 0.0


def _deviation_trips(cabinet):
    # A 1 mm path deviation limit: the pull along the slot trips it, the servo fails.
    from libiiwa.protocol import Command, command_frame
    cabinet.handle(command_frame(Command.SET_CARTESIAN_MAX_PATH_DEVIATION, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0))


def test_the_compiled_loop_hands_its_exceptions_to_python_and_the_run_stays_the_same():
    from cabinet_emulator.arm import _LOOP_EXCEEDED, _LOOP_SENSE, _LOOP_SUPERVISE

    for prepare, status in ((_friction_loss, _LOOP_SENSE), (_supervised, _LOOP_SUPERVISE),
                            (_deviation_trips, _LOOP_EXCEEDED)):
        with_loop, statuses, _ = _slot_run(True, prepare)
        without, none, _ = _slot_run(False, prepare)
        assert status in statuses and not none, (prepare.__name__, statuses)
        assert with_loop == without, prepare.__name__


def test_a_posture_ik_that_fails_ahead_of_the_loop_fails_its_tick_as_in_python():
    """The loop solves the posture IKs of its ticks before it runs them (``_servo_plan``); one
    that fails (planted: from the sixth step on no IK converges, its tolerance is zero) ends the
    plan there, and that tick fails the servo as the tick by tick run does, with the same run
    before and after."""
    from cabinet_emulator import arm as arm_module

    plans, plan = [], arm_module._servo_plan

    def recorded(ahead, n, *args):
        planned = plan(ahead, n, *args)
        plans.append((n, planned))
        return planned

    def planted(cabinet, step):
        if step == 5:
            cabinet.arm._tracker.ik_tolerance = 0.0
    arm_module._servo_plan = recorded
    try:
        with_loop, _, failed = _slot_run(True, lambda cabinet: None, each_step=planted)
    finally:
        arm_module._servo_plan = plan
    without, _, also_failed = _slot_run(False, lambda cabinet: None, each_step=planted)
    assert any(2 <= planned < n for n, planned in plans), plans      # cut short ahead of the loop
    assert failed and also_failed and "unreachable" in failed
    assert with_loop == without


def test_the_views_of_mjdata_read_what_the_bindings_read_and_a_wrong_layout_is_refused():
    """The compiled loop reads MuJoCo's contact and constraint-row counts and its time through
    views at offsets taken from MuJoCo's description of mjData; they are checked before use, and
    a layout that is not what the struct holds leaves the ticks to Python."""
    import mujoco
    from cabinet_emulator import native
    from cabinet_emulator.model import RobotModel
    from cabinet_emulator.world import World

    world = World(RobotModel(), scene="wall")
    m, d = world.mj_model, world.mj_data
    counters = native.counters(m, d)
    assert counters is not None and world.compiled_stepping() is not None
    # Beyond A4's limit: limit rows, read alike by both.
    d.qpos[world._qadr] = [0.0, 1.2, 0.0, -2.2, 0.0, 0.0, 0.0]
    d.qpos[world._qadr.start + 3] = world.robot.q_min[3] - 0.05
    for _ in range(3):
        mujoco.mj_step(m, d)
    assert counters.check() and d.nl > 0
    assert counters.counts.tolist() == [d.ncon, d.ne, d.nf, d.nl, d.nefc] and counters.time[0] == d.time
    # One int further on: the check refuses it, and the world steps in Python.
    shifted = {name: offset + 4 for name, offset in native._OFFSETS.items()}
    original = native._OFFSETS
    native._OFFSETS = shifted
    try:
        assert native.counters(m, d) is None
        assert World(RobotModel(), scene="wall").compiled_stepping() is None
    finally:
        native._OFFSETS = original


def _joint_run(loop: bool, prepare=lambda cabinet: None):
    """PTPs in free space and holds, a LIN down to the table and one pressing into it under a
    force condition, all under position control on the manual clock in chunks of ticks, with the
    compiled joint loop or without; a hash of the run, the statuses the loop ended with, and
    how many ticks it ran of how many."""
    import hashlib
    import math
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    from cabinet_emulator import arm as arm_module
    from cabinet_emulator.cabinet import Cabinet
    from libiiwa.protocol import Command, MotionType, command_frame
    from scenarios import ptp_segment

    cabinet, digest, statuses, looped = Cabinet(clock="manual", scene="table"), hashlib.sha256(), [], [0]
    prepare(cabinet)
    if not loop:
        cabinet.clock.run_ticks = None
    compiled, counted = arm_module._joint_ticks, cabinet.arm._loop_joint_ticks

    def recorded(*args):
        done, status = compiled(*args)
        statuses.append(int(status))
        return done, status

    def counting(count):
        done = counted(count)
        looped[0] += done
        return done
    arm_module._joint_ticks, cabinet.arm._loop_joint_ticks = recorded, counting

    def record():
        world = cabinet.world
        digest.update(world.q.tobytes() + world.qd.tobytes() + world.external_torque().tobytes())

    try:
        for index in range(3):
            ptp_segment(cabinet, index, duration=0.9, advance=lambda s: [cabinet.advance(0.05) or record()
                                                                           for _ in range(int(round(s / 0.05)))])
        cabinet.handle(command_frame(Command.SET_MOTION_TYPE, MotionType.LIN))
        tcp = cabinet.handle(command_frame(Command.EMPTY))[22:25]
        cabinet.handle(command_frame(Command.CARTESIAN_POSE, tcp[0], tcp[1], 3.0, math.nan, math.nan, math.nan))
        for _ in range(40):
            cabinet.advance(0.05)
            record()
        cabinet.handle(command_frame(Command.SET_FORCE_CONDITION, math.nan, math.nan, 15.0, 5.0, 5.0, 5.0))
        cabinet.handle(command_frame(Command.SET_DESIRED_CARTESIAN_VELOCITY, 5.0))
        cabinet.handle(command_frame(Command.CARTESIAN_POSE, tcp[0], tcp[1], -5.0, math.nan, math.nan, math.nan))
        for _ in range(40):
            cabinet.advance(0.05)
            record()
        digest.update(str(cabinet.arm.broken).encode())
    finally:
        arm_module._joint_ticks = compiled
    return digest.hexdigest(), statuses, looped[0], cabinet.clock.ticks, cabinet.arm.broken


def test_the_compiled_joint_loop_is_the_general_tick_to_the_last_bit():
    """Planned joint motions and holds under position control run in the compiled loop (not
    while a stop condition is set) and give the general tick's run exactly; the force condition
    still breaks the press into the table."""
    with_loop, statuses, looped, ticks, broken = _joint_run(True)
    without, none, _, _, _ = _joint_run(False)
    assert looped > 0.5 * ticks and not none, (looped, ticks)
    assert broken, "the force condition did not stop the press into the table"
    assert with_loop == without


def test_the_compiled_joint_loop_hands_its_exceptions_to_python_and_the_run_stays_the_same():
    from cabinet_emulator.arm import _LOOP_SENSE, _LOOP_SUPERVISE

    for prepare, status in ((_friction_loss, _LOOP_SENSE), (_supervised, _LOOP_SUPERVISE)):
        with_loop, statuses, *_ = _joint_run(True, prepare)
        without, *_ = _joint_run(False, prepare)
        assert status in statuses, (prepare.__name__, statuses)
        assert with_loop == without, prepare.__name__
