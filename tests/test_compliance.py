"""Compliance physics, end to end: impedance deflections, motion-aborting limits, safety property.

All through the client over loopback with the manual clock. Tolerances and their reasons:

* Static deflections are compared after the transient has decayed. The controllers compensate
  gravity with the same model the plant is built from, so at rest the spring balances the
  external load exactly; what remains is the residual ring-down (ζ = 0.7 at ≥ 1.4 Hz leaves
  < 0.5 % after 1.5 s), the change of the Jacobian over the deflection (a few mm on a 0.6 m arm:
  < 1 %) and float32 state frames (0.03 µm at 0.5 m). 10 % (overlays, as the brief asks) and 3 %
  (pushes) are therefore loose bounds; the measured errors are printed.
* The "home" pose points the flange down: the TCP frame's x and z are the base's −x and −z.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from compliance_fixtures import (  # noqa: F401  (make_sim is a fixture)
    make_sim, report, rotation_vector, sample, state_pose, tcp_frame_offset, tcp_inertia,
)
from cabinet_emulator.emulator import Emulator
from libiiwa import CartesianDOF, CommandRejected, ControlMode, Error, ExecutionType, MotionType

SETTLE = 1.5   # s: > 8 time constants of the slowest mode used (K = 1000 N/m on ~12 kg, ζ = 0.7)



# ------------------------------------------------------------------- constant-force overlay (240)

@pytest.mark.parametrize("dof, force, stiffness", [
    (CartesianDOF.X, 10.0, 1000.0),
    (CartesianDOF.X, -25.0, 4000.0),
    (CartesianDOF.Z, 10.0, 1000.0),
    (CartesianDOF.Z, 5.0, 4000.0),       # the libiiwa documentation's example
    (CartesianDOF.A, 2.0, 50.0),         # A: about the TCP z axis
    (CartesianDOF.C, -1.5, 100.0),       # C: about the TCP x axis
])
def test_desired_force_overlay_deflects_the_tcp_by_force_over_stiffness(make_sim, dof, force, stiffness):
    sim = make_sim()
    iiwa = sim.iiwa
    p0, r0 = state_pose(iiwa.state())
    iiwa.overlay_desired_force(dof, force, stiffness)
    iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)
    sim.advance(SETTLE)
    p, r = state_pose(iiwa.state())
    translation = tcp_frame_offset(p, p0, r0)
    rotation = rotation_vector(r, r0)
    expected = force / stiffness
    if dof <= CartesianDOF.Z:
        measured, others = translation[dof], np.delete(translation, dof)
        quiet = np.abs(others).max() < 0.01 * abs(expected) and np.abs(rotation).max() < 1e-3
    else:
        axis = {CartesianDOF.A: 2, CartesianDOF.B: 1, CartesianDOF.C: 0}[dof]
        measured, others = rotation[axis], np.delete(rotation, axis)
        quiet = np.abs(others).max() < 0.01 * abs(expected) and np.abs(translation).max() < 1e-4
    error = measured / expected - 1.0
    report(f"desired force {dof.name} {force} / {stiffness}: deflection {measured:.6g} "
           f"(expected {expected:.6g})", f"relative error {error:+.2e}")
    assert abs(error) < 0.10
    assert quiet, (translation, rotation)


# ------------------------------------------------------------------- Cartesian impedance (43)

@pytest.mark.parametrize("stiffness, force_tcp", [
    ((500.0, 1000.0, 2000.0), (10.0, -8.0, 15.0)),
    ((2000.0, 2000.0, 2000.0), (20.0, 20.0, -20.0)),
    ((5000.0, 3000.0, 1500.0), (-30.0, 15.0, 10.0)),
])
def test_cartesian_impedance_yields_force_over_stiffness_per_axis(make_sim, stiffness, force_tcp):
    sim = make_sim()
    iiwa = sim.iiwa
    iiwa.set_cartesian_stiffness(stiffness, (200.0,) * 3)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0, r0 = state_pose(iiwa.state())
    sim.push("flange", np.concatenate([r0 @ np.array(force_tcp), np.zeros(3)]))
    sim.advance(SETTLE)
    p, _ = state_pose(iiwa.state())
    measured = tcp_frame_offset(p, p0, r0)
    expected = np.array(force_tcp) / np.array(stiffness)
    error = measured / expected - 1.0
    report(f"Cartesian K={stiffness} F={force_tcp}", f"relative errors {np.round(error, 5).tolist()}")
    assert np.abs(error).max() < 0.03


def test_cartesian_rotational_stiffness_follows_the_dof_order_a_b_c(make_sim):
    """A, B, C are rotations about the TCP z, y, x axes (KUKA's order): a pure torque about each TCP
    axis turns the TCP by torque / K of that DOF."""
    sim = make_sim()
    iiwa = sim.iiwa
    k_abc = np.array([40.0, 100.0, 160.0])
    iiwa.set_cartesian_stiffness((3000.0,) * 3, k_abc)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0, r0 = state_pose(iiwa.state())
    torque_xyz = np.array([0.8, -0.5, 0.4])   # about TCP x (C), y (B), z (A)
    sim.push("flange", np.concatenate([np.zeros(3), r0 @ torque_xyz]))
    sim.advance(SETTLE)
    _, r = state_pose(iiwa.state())
    measured = rotation_vector(r, r0)
    expected = torque_xyz / k_abc[::-1]
    error = measured / expected - 1.0
    report("Cartesian rotational K_ABC=(40,100,160)", f"relative errors (x,y,z) {np.round(error, 5).tolist()}")
    assert np.abs(error).max() < 0.03


# At home the TCP rotation is diag(−1, 1, −1), its own transpose and inverse: a law that changed
# frames with Rᵀ instead of R, or mixed up the axes, would pass there. These poses tilt the TCP so
# that no axis is aligned with the base's.
TILTED = {"tilted": np.radians([20.0, 50.0, -30.0, -70.0, 40.0, 80.0, 30.0]),
          "tilted-2": np.radians([-40.0, 40.0, 45.0, -75.0, -35.0, 55.0, 70.0])}


def _assert_tilted(rotation):
    assert np.abs(rotation - rotation.T).max() > 0.5                 # R ≠ Rᵀ: the frame matters
    assert np.abs(rotation).max() < 0.95                              # no TCP axis along a base axis


@pytest.mark.parametrize("pose", list(TILTED))
def test_translational_stiffness_acts_along_the_tcp_axes_at_tilted_poses(make_sim, pose):
    sim = make_sim(home=TILTED[pose])
    iiwa = sim.iiwa
    stiffness = np.array([500.0, 1000.0, 2000.0])
    iiwa.set_cartesian_stiffness(stiffness, (200.0,) * 3)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0, r0 = state_pose(iiwa.state())
    _assert_tilted(r0)
    force_tcp = np.array([6.0, -8.0, 10.0])
    sim.push("flange", np.concatenate([r0 @ force_tcp, np.zeros(3)]))
    sim.advance(SETTLE)
    p, r = state_pose(iiwa.state())
    measured = tcp_frame_offset(p, p0, r0)
    error = measured / (force_tcp / stiffness) - 1.0
    report(f"Cartesian K=(500,1000,2000) at {pose}", f"relative errors {np.round(error, 5).tolist()}")
    assert np.abs(error).max() < 0.03
    assert np.abs(rotation_vector(r, r0)).max() < 2e-3                 # a force turns it hardly at all


@pytest.mark.parametrize("pose", list(TILTED))
def test_rotational_stiffness_acts_about_the_tcp_axes_at_tilted_poses(make_sim, pose):
    sim = make_sim(home=TILTED[pose])
    iiwa = sim.iiwa
    k_abc = np.array([40.0, 100.0, 160.0])                              # about TCP z, y, x
    iiwa.set_cartesian_stiffness((3000.0,) * 3, k_abc)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0, r0 = state_pose(iiwa.state())
    _assert_tilted(r0)
    torque_xyz = np.array([0.8, -0.5, 0.4])                             # about TCP x (C), y (B), z (A)
    sim.push("flange", np.concatenate([np.zeros(3), r0 @ torque_xyz]))
    sim.advance(SETTLE)
    _, r = state_pose(iiwa.state())
    measured = rotation_vector(r, r0)
    error = measured / (torque_xyz / k_abc[::-1]) - 1.0
    report(f"Cartesian rotational K_ABC=(40,100,160) at {pose}", f"relative errors (x,y,z) {np.round(error, 5).tolist()}")
    assert np.abs(error).max() < 0.03


# A step of force on one soft DOF while the other five are stiff and critically damped: that DOF
# then moves as one second-order system, mass Λ_ii (the operational-space inertia, TCP frame),
# stiffness K, damping ratio ζ, so its overshoot is exp(−πζ/√(1−ζ²)) and its first peak comes at
# π/(ω_n·√(1−ζ²)), ω_n = √(K/Λ_ii). The stiff DOFs are ≥ 3× faster (K ratio ≥ 10); their residual
# coupling, the null space and the joints' friction add a little damping: measured ζ within
# +0.05 of the set one and peak times within 7 % at these poses (at ζ = 0.3, where a factor of
# √2 in the damping changes the overshoot from 37 % to 23 % or 53 %).
STEP_POSES = {"home": None, "tilted": TILTED["tilted"]}


@pytest.mark.parametrize("pose", list(STEP_POSES))
@pytest.mark.parametrize("dof", list(CartesianDOF))
def test_cartesian_damping_ratio_from_a_step_response(make_sim, dof, pose):
    zeta = 0.3
    sim = make_sim(home=STEP_POSES[pose])
    iiwa = sim.iiwa
    stiffness = np.array([5000.0] * 3 + [300.0] * 3)
    damping = np.ones(6)
    stiffness[dof] = 500.0 if dof <= CartesianDOF.Z else 20.0
    damping[dof] = zeta
    iiwa.set_cartesian_stiffness(stiffness[:3], stiffness[3:], 100.0)
    iiwa.set_cartesian_damping(damping[:3], damping[3:], 0.7)
    step = np.zeros(6)
    step[dof] = 5.0 if dof <= CartesianDOF.Z else 0.5                   # N or Nm
    iiwa.set_cartesian_additional_control_force(step[:3], step[3:])
    inertia = tcp_inertia(sim.model, sim.world.q)[dof, dof]
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)              # the step starts now
    start = sim.world.time
    trace = sample(sim, 3.0, 0.001, probe=lambda s: s.controller.last_deviation[dof])
    x = trace.extra[:, 0] / (step[dof] / stiffness[dof])                 # 1 = the static deflection
    peak = int(np.argmax(x))
    overshoot, peak_time = x[peak] - 1.0, trace.time[peak] - start
    measured_zeta = -math.log(overshoot) / math.hypot(math.pi, math.log(overshoot))
    natural = math.sqrt(stiffness[dof] / inertia)
    expected_peak_time = math.pi / (natural * math.sqrt(1.0 - zeta * zeta))
    report(f"step on {dof.name} at {pose}: Λ_ii {inertia:.4f}", f"overshoot {overshoot * 100:.1f} % → ζ {measured_zeta:.3f} "
           f"(set {zeta}), first peak {peak_time * 1e3:.0f} ms (second-order {expected_peak_time * 1e3:.0f} ms)")
    assert abs(x[-100:].mean() - 1.0) < 0.01                            # it settles at F/K (3 s: < 0.2 % left)
    assert zeta - 0.01 < measured_zeta < zeta + 0.06
    assert abs(peak_time / expected_peak_time - 1.0) < 0.08


# ------------------------------------------------------------------- joint impedance (42)

@pytest.mark.parametrize("stiffness, damping", [
    ((2000.0,) * 7, (0.7,) * 7),
    ((500.0, 800.0, 1000.0, 600.0, 300.0, 200.0, 100.0), (0.7,) * 7),
    ((5000.0, 3000.0, 2000.0, 1500.0, 1000.0, 500.0, 300.0), (1.0,) * 7),
    ((1000.0, 400.0, 1000.0, 400.0, 200.0, 200.0, 200.0), (0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)),
])
def test_joint_impedance_deflects_each_joint_by_external_torque_over_stiffness(make_sim, stiffness, damping):
    sim = make_sim()
    iiwa = sim.iiwa
    iiwa.set_joint_stiffness(stiffness)
    iiwa.set_joint_damping(damping)
    iiwa.set_control_mode(ControlMode.JOINT_IMPEDANCE)
    q0 = np.array(iiwa.state().joint_position)
    sim.push("flange", [15.0, -20.0, 10.0, 0.5, 0.3, -0.4])
    sim.advance(2.5)   # slowest joint: K = 100 on the wrist, ζ = 0.4 on A1 (> 6 time constants)
    state = iiwa.state()
    measured = np.array(state.joint_position) - q0
    expected = np.array(state.external_torque) / np.array(stiffness)
    # Absolute floor: float32 joint positions (1e-7 rad) and a residual ring-down of ~1e-5 rad.
    bound = 0.02 * np.abs(expected) + 2e-5
    report(f"joint K={stiffness[:3]}… ζ={damping[:2]}…", f"Δq−τ/K {np.round(measured - expected, 7).tolist()} rad")
    assert (np.abs(measured - expected) <= bound).all(), (measured, expected)
    assert np.abs(expected).max() > 5e-3   # the test pushes hard enough to mean something


def test_joint_damping_shapes_the_transient(make_sim):
    """Under a step push the under-damped joint overshoots its static deflection, the critically
    damped one does not (ζ = 0.2: 53 % overshoot for a single mode; ζ = 1: none)."""
    overshoot = {}
    for zeta in (0.2, 1.0):
        sim = make_sim()
        iiwa = sim.iiwa
        iiwa.set_joint_stiffness((1000.0,) * 7)
        iiwa.set_joint_damping((zeta,) * 7)
        iiwa.set_control_mode(ControlMode.JOINT_IMPEDANCE)
        q0 = np.array(iiwa.state().joint_position)
        sim.push("flange", [0.0, 30.0, 0.0, 0, 0, 0])    # sideways: turns A1 mostly
        trace = sample(sim, 2.0, 0.002)
        static = np.array(iiwa.state().external_torque)[0] / 1000.0
        a1 = trace.q[:, 0] - q0[0]
        overshoot[zeta] = float(a1.max() / static - 1.0) if static > 0 else float(a1.min() / static - 1.0)
        sim.close()
    report("joint damping overshoot of A1", overshoot)
    assert overshoot[0.2] > 0.25
    assert overshoot[1.0] < 0.05


# ------------------------------------------------------------------- motion-aborting limits

def _lin_setup(sim, velocity=0.02):
    iiwa = sim.iiwa
    iiwa.set_motion_type(MotionType.LIN)
    iiwa.set_desired_cartesian_velocity(velocity)
    return iiwa


def test_max_path_deviation_aborts_an_asynchronous_motion_with_14(make_sim):
    sim = make_sim()
    iiwa = _lin_setup(sim)
    iiwa.set_cartesian_max_path_deviation((5.0,) * 3, (1.0,) * 3, millimeters=True)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0 = np.array(iiwa.state().tcp_position)
    iiwa.command_cartesian_pose(p0 + [0.0, 0.08, 0.0])     # 4 s at 20 mm/s
    sim.advance(0.5)
    assert iiwa.state().has_active_motion
    sim.push("flange", [30.0, 0, 0, 0, 0, 0])             # 15 mm at K = 2000 N/m: past 5 mm
    sim.advance(0.5)
    state = iiwa.state()
    assert not state.has_active_motion
    assert state.last_error == Error.ASYNCHRONOUS_MOTION_ERROR
    assert "path deviation" in sim.cabinet.last_refusal
    travelled = (np.array(state.tcp_position) - p0)[1]
    report("path deviation abort: travelled along +y before the abort", f"{travelled * 1e3:.2f} mm of 80")
    assert travelled < 0.04


def test_within_max_path_deviation_the_motion_completes(make_sim):
    sim = make_sim()
    iiwa = _lin_setup(sim, 0.1)
    iiwa.set_cartesian_max_path_deviation((5.0,) * 3, (1.0,) * 3, millimeters=True)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0 = np.array(iiwa.state().tcp_position)
    sim.push("flange", [6.0, 0, 0, 0, 0, 0])              # 3 mm at K = 2000 N/m
    iiwa.command_cartesian_pose(p0 + [0.0, 0.05, 0.0])
    sim.run_until_idle()
    state = iiwa.state()
    assert state.last_error == Error.NO_ERROR
    assert abs((np.array(state.tcp_position) - p0)[1] - 0.05) < 1e-3


def test_max_path_deviation_aborts_a_synchronous_motion_with_13(make_sim):
    sim = make_sim()
    iiwa = _lin_setup(sim)
    iiwa.set_cartesian_max_path_deviation((5.0,) * 3, (1.0,) * 3, millimeters=True)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    p0 = np.array(iiwa.state().tcp_position)
    sim.push("flange", [30.0, 0, 0, 0, 0, 0])
    with pytest.raises(CommandRejected) as refused:
        iiwa.command_cartesian_pose(p0 + [0.0, 0.08, 0.0])
    assert refused.value.error == Error.SYNCHRONOUS_MOTION_ERROR
    state = iiwa.state()
    assert not state.command_status and state.last_error == Error.SYNCHRONOUS_MOTION_ERROR
    assert not state.has_active_motion


def test_max_control_force_with_stop_condition_aborts_the_motion(make_sim):
    sim = make_sim()
    iiwa = _lin_setup(sim)
    iiwa.set_cartesian_max_control_force((10.0,) * 3, (1e6,) * 3, add_stop_condition=True)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0 = np.array(iiwa.state().tcp_position)
    iiwa.command_cartesian_pose(p0 + [0.0, 0.08, 0.0])
    sim.advance(0.5)
    assert iiwa.state().has_active_motion      # a slow LIN stays well below 10 N of control force
    sim.push("flange", [25.0, 0, 0, 0, 0, 0])
    for _ in range(300):
        sim.advance(0.001)
        if not iiwa.state().has_active_motion:
            break
    state = iiwa.state()
    assert not state.has_active_motion and state.last_error == Error.ASYNCHRONOUS_MOTION_ERROR
    assert "control force" in sim.cabinet.last_refusal
    # Observed: the hold after the abort keeps the clamped controller, so a push above the cap
    # goes on carrying the arm off (until the safety supervision stops it); release it here.
    sim.clear_pushes()


def test_max_control_force_without_stop_condition_clamps_and_the_arm_yields(make_sim):
    """Without the stop flag the controller's force is clamped: below the cap a push deflects by
    F/K as usual; above it the spring cannot balance the push any more, so the arm gives way
    (farther than cap/K, and still moving) while the motion goes on."""
    sim = make_sim()
    iiwa = _lin_setup(sim)
    cap, k = 10.0, 2000.0
    iiwa.set_cartesian_max_control_force((cap,) * 3, (1e6,) * 3, add_stop_condition=False)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0, r0 = state_pose(iiwa.state())
    sim.push("flange", [-8.0, 0, 0, 0, 0, 0])             # TCP x = base −x: +8 N along TCP x
    sim.advance(SETTLE)
    below = tcp_frame_offset(state_pose(iiwa.state())[0], p0, r0)[0]
    assert abs(below / (8.0 / k) - 1.0) < 0.03
    iiwa.command_cartesian_pose(p0 + [0.0, 0.08, 0.0])
    sim.clear_pushes()
    sim.push("flange", [-14.0, 0, 0, 0, 0, 0])            # 4 N more than the cap can hold
    forces = sample(sim, 0.4, 0.002, probe=lambda s: s.controller.last_force.copy()).extra
    state = iiwa.state()
    above = tcp_frame_offset(state_pose(state)[0], p0, r0)[0]
    report("max control force 10 N, push 14 N: TCP-x deflection after 0.4 s", f"{above * 1e3:.2f} mm (cap/K = 5 mm)")
    assert np.abs(forces).max() <= cap + 1e-9
    assert above > 1.5 * cap / k
    assert state.has_active_motion and state.last_error == Error.NO_ERROR


def test_max_cartesian_velocity_aborts_a_too_fast_motion(make_sim):
    sim = make_sim()
    iiwa = _lin_setup(sim, 0.2)
    iiwa.set_cartesian_max_velocity((0.05,) * 3, (1e6,) * 3)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    p0 = np.array(iiwa.state().tcp_position)
    iiwa.command_cartesian_pose(p0 + [0.0, 0.1, 0.0])
    sim.advance(1.0)
    state = iiwa.state()
    assert not state.has_active_motion and state.last_error == Error.ASYNCHRONOUS_MOTION_ERROR
    assert "velocity" in sim.cabinet.last_refusal
    # slower than the limit: completes
    iiwa.set_desired_cartesian_velocity(0.03)
    iiwa.command_cartesian_pose(p0 + [0.0, 0.05, 0.0])
    sim.run_until_idle()
    state = iiwa.state()
    assert abs((np.array(state.tcp_position) - p0)[1] - 0.05) < 1e-3
    assert "velocity" in sim.cabinet.last_refusal and state.last_error == Error.ASYNCHRONOUS_MOTION_ERROR  # sticky


# ------------------------------------------------------------------- safety property

# Fixed seed (derandomize) and a bounded number of short simulations: a property, not a fuzzer.
_MODES = st.sampled_from([ControlMode.POSITION, ControlMode.JOINT_IMPEDANCE,
                          ControlMode.CARTESIAN_IMPEDANCE, ControlMode.CARTESIAN_SINE_IMPEDANCE])


@st.composite
def _scenarios(draw):
    mode = draw(_MODES)
    scenario = {
        "mode": mode,
        "k_trans": draw(st.lists(st.floats(0.0, 5000.0), min_size=3, max_size=3)),
        "k_rot": draw(st.lists(st.floats(0.0, 300.0), min_size=3, max_size=3)),
        "k_null": draw(st.floats(0.0, 200.0)),
        "zeta": draw(st.floats(0.1, 1.0)),
        "k_joint": draw(st.lists(st.floats(0.0, 5000.0), min_size=7, max_size=7)),
        "zeta_joint": draw(st.floats(0.0, 1.0)),
        "overlay": None,
        "move": draw(st.sampled_from(["ptp", "lin", "hold"])),
        "fraction": draw(st.lists(st.floats(-0.9, 0.9), min_size=7, max_size=7)),
        "offset": draw(st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3)),
        "speed": draw(st.floats(0.1, 1.0)),
    }
    if mode == ControlMode.CARTESIAN_SINE_IMPEDANCE:
        scenario["overlay"] = (draw(st.sampled_from(["sine", "lissajous", "spiral", "force"])),
                               draw(st.integers(0, 5)), draw(st.floats(0.0, 15.0)),
                               draw(st.floats(0.0, 30.0)), draw(st.floats(0.0, 5000.0)))
    return scenario


def _configure(iiwa, s):
    kind = None
    if s["overlay"] is not None:
        kind, index, frequency, amplitude, k = s["overlay"]
        if kind == "sine":
            dof = CartesianDOF(index)
            iiwa.overlay_sine_pattern(dof, frequency, amplitude if dof <= 2 else amplitude / 10.0,
                                      k if dof <= 2 else k * 0.06)
        elif kind == "force":
            dof = CartesianDOF(index)
            iiwa.overlay_desired_force(dof, amplitude if dof <= 2 else amplitude / 10.0,
                                       k if dof <= 2 else k * 0.06)
        elif kind == "lissajous":
            iiwa.overlay_lissajous_pattern(index % 3, frequency, amplitude, k)
        else:
            iiwa.overlay_spiral_pattern(index % 3, frequency, amplitude, k, 0.6)
    if kind not in ("sine", "force", "lissajous", "spiral"):
        # Stiffness after the factory would replace the factory's per-DOF value; without an
        # overlay the random stiffness applies to modes 43 and 44 alike.
        iiwa.set_cartesian_stiffness(s["k_trans"], s["k_rot"], s["k_null"])
        iiwa.set_cartesian_damping((s["zeta"],) * 3, (s["zeta"],) * 3, max(0.3, s["zeta"]))
    iiwa.set_joint_stiffness(s["k_joint"])
    iiwa.set_joint_damping((s["zeta_joint"],) * 7)
    iiwa.set_control_mode(s["mode"])


_VIOLATIONS = []   # (scenario, worst) of every example that broke a limit
_WORST = []


@settings(max_examples=20, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(_scenarios())
def test_no_parameter_set_drives_the_arm_past_its_limits(s):
    emulator = Emulator(scene="none").start()      # a fresh emulator per example (~5 ms)
    world, model, cabinet = emulator.world, emulator.model, emulator.cabinet
    iiwa = emulator.client(timeout=60.0)
    try:
        _configure(iiwa, s)
        iiwa.set_desired_joint_velocity_rel(s["speed"])
        if s["move"] == "ptp":
            span = np.where(np.array(s["fraction"]) >= 0, model.q_max - cabinet.home, cabinet.home - model.q_min)
            iiwa.command_joint_position(cabinet.home + np.abs(s["fraction"]) * span * np.sign(s["fraction"]))
        elif s["move"] == "lin":
            iiwa.set_motion_type(MotionType.LIN)
            iiwa.set_desired_cartesian_velocity(0.05 + 0.45 * s["speed"])
            iiwa.command_cartesian_pose(np.array(iiwa.state().tcp_position) + s["offset"])
        worst = {"torque": 0.0, "velocity": 0.0, "position": -np.inf}
        for _ in range(160):                  # 0.8 s in 5 ms steps, checked every tick
            for _ in range(5):
                emulator.advance(0.001)
                q, qd, tau = world.q, world.qd, world.applied_torque
                assert np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(tau).all(), s
                worst["torque"] = max(worst["torque"], float((np.abs(tau) / model.tau_max).max()))
                worst["velocity"] = max(worst["velocity"], float((np.abs(qd) / model.v_max).max()))
                worst["position"] = max(worst["position"], float(np.maximum(q - model.q_max, model.q_min - q).max()))
        state = iiwa.state()
        assert np.isfinite(np.array(state.joint_position)).all()
    finally:
        emulator.close()
    _WORST.append(worst)
    if len(_WORST) % 20 == 0:
        report("property: worst so far (fraction of tau_max, v_max; metres past a joint limit)",
               {k: round(max(w[k] for w in _WORST), 4) for k in worst} | {"examples": len(_WORST)})
    if worst["torque"] >= 1.0 or worst["velocity"] > 1.005 or worst["position"] > 0.0:
        _VIOLATIONS.append((s, worst))
        report("LIMIT VIOLATION", {"scenario": s, "worst": worst})
    # The torque is clipped at tau_max by the plant: reaching it means the controller asked for
    # more than the motors have. Velocity: a full-speed PTP cruises at exactly v_max, and a joint
    # loop of finite bandwidth overshoots its reference by ~jerk/ω² (measured: 1.00000 × v_max in
    # mode 41, 1.00012 × in mode 42), hence 0.5 % for the joint-space modes; none for the others.
    margin = 1.005 if s["mode"] in (ControlMode.POSITION, ControlMode.JOINT_IMPEDANCE) else 1.0
    assert worst["torque"] < 1.0, (s, worst)
    assert worst["velocity"] <= margin, (s, worst)
    assert worst["position"] <= 0.0, (s, worst)



# ------------------------------------------------------------------- runaway cases
# Found by the property above with more examples (150, 2 s each; before the safety supervision
# landed they broke v_max by up to 13× and the joint range by up to 0.18 rad) and reduced to one
# command each. They now stay within the limits: the supervision stops a runaway, the Cartesian
# controller's feedforward keeps a planned PTP on its reference.

_HOME = np.radians([0.0, 30.0, 0.0, -90.0, 0.0, 60.0, 0.0])
_FAR = _HOME + np.radians([90.0, 20.0, 60.0, 30.0, 60.0, -30.0, 90.0])


def _peaks(sim, seconds):
    world, model = sim.world, sim.model
    torque = velocity = beyond = 0.0
    for _ in range(int(round(seconds / 0.001))):
        sim.advance(0.001)
        torque = max(torque, float((np.abs(world.applied_torque) / model.tau_max).max()))
        velocity = max(velocity, float((np.abs(world.qd) / model.v_max).max()))
        beyond = max(beyond, float(np.maximum(world.q - model.q_max, model.q_min - world.q).max()))
    return torque, velocity, beyond


def _assert_within(sim, name, seconds):
    torque, velocity, beyond = _peaks(sim, seconds)
    state = sim.iiwa.state()
    report(f"runaway case {name}", f"peak |tau|/tau_max {torque:.4f}, |qd|/v_max {velocity:.5f}, "
                                   f"past a joint limit {beyond * 1e3:+.1f} mrad, error {state.last_error}, "
                                   f"{sim.cabinet.last_refusal[:70]!r}")
    assert torque < 1.0 and velocity <= 1.0 and beyond <= 0.0
    return state


def test_zero_rotational_stiffness_during_a_full_speed_ptp_stays_within_limits(make_sim):
    sim = make_sim()
    sim.iiwa.set_cartesian_stiffness((2000.0,) * 3, (0.0,) * 3)
    sim.iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    sim.iiwa.command_joint_position(_FAR)
    _assert_within(sim, "43 K_rot = 0, full-speed PTP", 1.5)


def test_overlay_force_on_a_zero_stiffness_dof_is_stopped_by_the_safety(make_sim):
    sim = make_sim()
    sim.iiwa.overlay_desired_force(CartesianDOF.Z, 20.0, 0.0)
    sim.iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)
    state = _assert_within(sim, "44 desired force Z 20 N, K = 0, holding", 1.5)
    assert state.last_error == Error.ASYNCHRONOUS_MOTION_ERROR and "safety" in sim.cabinet.last_refusal
    assert np.abs(np.array(state.joint_velocity)).max() < 1e-3      # braked to rest


def test_cartesian_impedance_full_speed_ptp_completes_within_limits(make_sim):
    sim = make_sim()
    sim.iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    sim.iiwa.command_joint_position(_FAR)
    state = _assert_within(sim, "43 default, full-speed PTP", 3.0)
    assert state.last_error == Error.NO_ERROR
    assert np.abs(np.array(state.joint_position) - _FAR).max() < 1e-3
