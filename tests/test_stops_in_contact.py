"""Getting out of contact: a PTP under position control into the table, then a retreat home.

A PTP to 100 mm below the table top (z = 0) ends one of two ways, depending on the speed
at impact: the impact trips the safety supervision and the arm is braked (−13), or the PTP runs to
its end pressing with the motors' full torque on A2 (≈ 600 N at the flange). Either way the first
retreat must work. What the arm holds meanwhile:
* after a safety stop, the pose where it came to rest (the brakes of a real iiwa hold the joints
  where they stopped): nothing presses further than the stop found it;
* after a motion blocked to its end, its set-point inside the table, with up to full torque (a
  stiff position controller does that); the next motion starts from where the arm actually is.

The manual clock makes each case repeat exactly; several speeds are run because which way the
impact goes depends on it, and the test checks that both ways occurred.
"""

from __future__ import annotations

import numpy as np
import pytest

from cabinet_emulator.arm import BLOCKED_DEVIATION
from cabinet_emulator.emulator import Emulator
from libiiwa import Error, ExecutionType

pytestmark = pytest.mark.timeout(120)

# (joint velocity fraction, TCP target [m] 100 mm below the table top): the impact goes either way.
CASES = [(0.5, [0.6, 0.0, -0.1]), (0.8, [0.6, 0.0, -0.1]), (1.0, [0.6, 0.0, -0.1]),
         (0.84, [0.5, 0.1, -0.1]), (0.9, [0.5, 0.1, -0.1])]


def test_a_retreat_from_a_stop_in_contact_works_on_the_first_try():
    outcomes = set()
    for speed, target in CASES:
        with Emulator(scene="table") as emulator:
            iiwa = emulator.client(timeout=60.0, strict=False)
            home = np.array(iiwa.state().joint_position)
            assert iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
            assert iiwa.set_desired_joint_velocity_rel(speed)
            completed = iiwa.command_cartesian_pose(target)
            emulator.advance(0.5)
            state = iiwa.state()
            arm, world, model = emulator.arm, emulator.world, emulator.model
            deviation = np.abs(arm.reference.q - world.q).max()
            if completed:
                outcomes.add("pressing")
                assert state.last_error == Error.NO_ERROR
                assert np.linalg.norm(state.flange_force) > 300.0        # pressed into the table
                assert deviation > BLOCKED_DEVIATION                      # its set-point is inside it
                assert np.abs(world.applied_torque[1]) == pytest.approx(model.tau_max[1])   # A2 at full torque
            else:
                outcomes.add("safety stop")
                assert state.last_error == Error.SYNCHRONOUS_MOTION_ERROR
                assert "safety stop" in emulator.cabinet.last_refusal
                assert deviation < BLOCKED_DEVIATION                      # holds where it stopped
                assert (np.abs(world.applied_torque) < model.tau_max).all()
            error_before = state.last_error
            assert iiwa.command_joint_position(home), (speed, emulator.cabinet.last_refusal)   # first try
            state = iiwa.state()
            assert state.last_error == error_before                       # nothing new went wrong
            assert np.abs(state.joint_position - home).max() < 1e-3
            assert np.linalg.norm(state.flange_force) < 1.0                # out of contact
    assert outcomes == {"pressing", "safety stop"}, outcomes
