"""Force overlays of the Cartesian sine impedance mode (229–243), end to end through the client.

The TCP is sampled every 2 ms straight from the plant (the client's float32 state would add only
quantisation). Spectra come from 4 s windows (resolution 0.25 Hz) taken after 1 s of settling:
at K = 1000 N/m and ζ = 0.7 the slowest free mode (1.4 Hz on the TCP x axis at home) has decayed
to < 0.2 % by then, so the window holds the forced response only. Frequencies are chosen on the
0.25 Hz grid so a peak cannot fall between two bins.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from compliance_fixtures import (  # noqa: F401  (make_sim is a fixture)
    fit_sine, make_sim, predicted_response, report, sample, spectrum_peak, state_pose, tcp_frame_offset,
)
from libiiwa import CartesianDOF, CartesianPlane, ControlInterface, ControlMode, MotionType
from cabinet_emulator.parameters import PLANE_AXES

K = 1000.0
SETTLE = 1.0
WINDOW = 4.0
# Measured amplitudes against what protocol.md's law predicts for the arm (linearised at the pose
# the overlay starts from): the linearisation is exact to < 0.1 % at mm amplitudes; motions during
# the overlay (≤ 12° on A1, 0.1 m of LIN) change the arm's inertia at the TCP by ≲ 1 %.
AMPLITUDE_TOLERANCE = 0.03


def _start(sim, configure):
    iiwa = sim.iiwa
    configure(iiwa)
    iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)
    return iiwa


def _predicted(sim, dof, frequency, amplitude, stiffness=K):
    """|TCP motion| per translational axis [m] of a sine of ``amplitude`` on ``dof`` at its
    stiffness, the other DOFs at the factory's defaults (2000 N/m, 200 Nm/rad, ζ = 0.7)."""
    k = np.array([2000.0] * 3 + [200.0] * 3)
    k[dof] = stiffness
    force = np.zeros(6)
    force[dof] = amplitude
    return np.abs(predicted_response(sim.model, sim.world.q, k, np.full(6, 0.7), force, frequency))[:3]


def _overlay_force(sim):
    c = sim.controller
    return np.array(c.overlay_force(c.last_deviation), dtype=float)


# ------------------------------------------------------------------------------ spectra

@pytest.mark.parametrize("frequency", [0.75, 3.0, 6.0])
def test_sine_overlay_moves_the_tcp_at_its_frequency(make_sim, frequency):
    sim = make_sim()
    expected = _predicted(sim, CartesianDOF.X, frequency, 10.0)
    _start(sim, lambda i: i.overlay_sine_pattern(CartesianDOF.X, frequency, 10.0, K))
    sim.advance(SETTLE)
    trace = sample(sim, WINDOW)
    x = trace.deflection()
    peak, resolution, _, _ = spectrum_peak(trace.time, x[:, 0])
    amplitude, _, _ = fit_sine(trace.time, x[:, 0], frequency)
    others = [fit_sine(trace.time, x[:, axis], frequency)[0] for axis in (1, 2)]
    report(f"sine X {frequency} Hz", f"peak {peak:.3f} Hz (res {resolution:.3f}), amplitude {amplitude * 1e3:.3f} mm "
                                     f"(law {expected[0] * 1e3:.3f}), y/z at f {np.round(np.array(others) * 1e3, 3).tolist()} "
                                     f"mm (law {np.round(expected[1:] * 1e3, 3).tolist()})")
    assert abs(peak - frequency) <= resolution
    assert abs(amplitude / expected[0] - 1.0) < AMPLITUDE_TOLERANCE
    # The stiffness is diagonal in the TCP frame but the arm's inertia is not, and the controller
    # does not decouple it: above the natural frequency (inertia-dominated) a force on X also moves
    # Z (35 % at 3 Hz at home), as the law predicts. 1 µm: the residual transient after 1 s.
    assert np.all(np.abs(np.array(others) - expected[1:]) < AMPLITUDE_TOLERANCE * expected[1:] + 1e-6)


@pytest.mark.parametrize("plane", list(CartesianPlane))
def test_lissajous_overlay_drives_the_plane_axes_at_f_and_0_4_f(make_sim, plane):
    frequency = 2.5
    sim = make_sim()
    _start(sim, lambda i: i.overlay_lissajous_pattern(plane, frequency, 10.0, K))
    sim.advance(SETTLE)
    trace = sample(sim, WINDOW)
    x = trace.deflection()
    first, second = PLANE_AXES[plane]
    peak1, resolution, _, _ = spectrum_peak(trace.time, x[:, first])
    peak2, _, _, _ = spectrum_peak(trace.time, x[:, second])
    report(f"Lissajous {plane.name}", f"axis {'XYZ'[first]} peak {peak1:.3f} Hz, axis {'XYZ'[second]} peak {peak2:.3f} Hz")
    assert abs(peak1 - frequency) <= resolution
    assert abs(peak2 - 0.4 * frequency) <= resolution


def test_spiral_envelope_rises_and_falls_within_the_total_time(make_sim):
    total, amplitude = 2.0, 10.0
    sim = make_sim()
    _start(sim, lambda i: i.overlay_spiral_pattern(CartesianPlane.XY, 2.0, amplitude, K, total))
    start = sim.world.time
    trace = sample(sim, total + 1.5, probe=_overlay_force)
    t = trace.time - start
    magnitude = np.linalg.norm(trace.extra[:, :2], axis=1)     # the two axes are 90° apart: |F| = a(t)
    # The probe evaluates the pattern at the last tick's start, one tick (1 ms) before trace.time.
    envelope = amplitude * np.clip(1.0 - np.abs((t - 1e-3) - total / 2) / (total / 2), 0.0, 1.0)
    envelope[t - 1e-3 >= total] = 0.0
    radius = np.linalg.norm(trace.deflection()[:, :2], axis=1)
    quarter, middle = radius[t < total / 4].max(), radius[(t > 0.4 * total) & (t < 0.6 * total)].max()
    report("spiral envelope", f"max |F − A·e(t)| {np.abs(magnitude - envelope).max():.4f} N, peak |F| "
                              f"{magnitude.max():.3f} N at t = {t[np.argmax(magnitude)]:.3f} s; radius first quarter "
                              f"{quarter * 1e3:.3f} mm, middle {middle * 1e3:.3f} mm, 1 s after the end {radius[-1] * 1e6:.2f} µm")
    assert np.abs(magnitude - envelope).max() < 0.02 * amplitude    # one 2 ms sample of the 10 N/s ramp
    assert magnitude.max() > 0.98 * amplitude
    assert (magnitude[t - 1e-3 >= total] == 0.0).all()
    assert middle > 2.0 * quarter
    assert radius[-1] < 1e-5                                         # back at the set-point
    assert np.abs(trace.extra[:, 2:]).max() == 0.0


# ------------------------------------------------------------------------------ shaping the signal

def test_force_limit_clamps_the_constant_force(make_sim):
    sim = make_sim()
    iiwa = sim.iiwa
    p0, r0 = state_pose(iiwa.state())

    def configure(i):
        i.overlay_desired_force(CartesianDOF.X, 20.0, K)
        i.set_cartesian_force_limit((5.0, 1e6, 1e6), (1e6,) * 3)

    _start(sim, configure)
    sim.advance(1.5)
    deflection = tcp_frame_offset(state_pose(iiwa.state())[0], p0, r0)[0]
    report("force limit 5 N on a 20 N overlay", f"deflection {deflection * 1e3:.4f} mm (5 N / K = 5 mm)")
    assert abs(deflection / (5.0 / K) - 1.0) < 0.01


def test_force_limit_clamps_the_sine(make_sim):
    sim = make_sim()

    def configure(i):
        i.overlay_sine_pattern(CartesianDOF.Z, 3.0, 20.0, K)
        i.set_cartesian_force_limit((1e6, 1e6, 6.0), (1e6,) * 3)

    _start(sim, configure)
    force = sample(sim, 1.0, probe=_overlay_force).extra[:, 2]
    report("force limit 6 N on a 20 N sine", f"overlay force range [{force.min():.3f}, {force.max():.3f}] N")
    assert force.max() == pytest.approx(6.0) and force.min() == pytest.approx(-6.0)


def test_phase_shifts_the_oscillation(make_sim):
    frequency, phases = 3.0, {}
    for degrees in (0.0, 90.0):
        sim = make_sim()

        def configure(i, degrees=degrees):
            i.overlay_sine_pattern(CartesianDOF.Y, frequency, 10.0, K)
            i.set_cartesian_phase((0.0, degrees, 0.0), (0.0,) * 3, degrees=True)

        _start(sim, configure)
        start = sim.world.time
        sim.advance(SETTLE + 0.5)
        trace = sample(sim, 2.0)
        _, phase, _ = fit_sine(trace.time - start, trace.deflection()[:, 1], frequency)
        phases[degrees] = phase
        sim.close()
    shift = math.degrees((phases[90.0] - phases[0.0]) % (2 * math.pi))
    report("phase 90° vs 0° (sine Y, 3 Hz)", f"measured shift {shift:.3f}°")
    assert abs(shift - 90.0) < 2.0       # residual transient (< 0.2 %) shifts a fit by < 0.2°


def test_bias_offsets_the_oscillation(make_sim):
    frequency, results = 3.0, {}
    for bias in (0.0, 8.0):
        sim = make_sim()

        def configure(i, bias=bias):
            i.overlay_sine_pattern(CartesianDOF.Z, frequency, 10.0, K)
            i.set_cartesian_bias((0.0, 0.0, bias), (0.0,) * 3)

        _start(sim, configure)
        sim.advance(SETTLE + 0.5)
        trace = sample(sim, 2.0)
        results[bias] = fit_sine(trace.time, trace.deflection()[:, 2], frequency)
        sim.close()
    (a0, _, c0), (a8, _, c8) = results[0.0], results[8.0]
    report("bias 8 N on a 10 N sine (Z, K = 1000)", f"offset {c8 * 1e3:.4f} mm (expected 8), without {c0 * 1e3:.4f} mm; "
                                                    f"amplitude {a8 * 1e3:.4f} vs {a0 * 1e3:.4f} mm")
    assert abs(c8 / (8.0 / K) - 1.0) < 0.02
    assert abs(c0) < 1e-5
    assert abs(a8 / a0 - 1.0) < 0.03     # the 8 mm offset changes the arm's inertia at the TCP a little


def test_the_bias_is_not_enveloped_while_the_amplitude_rises_and_falls(make_sim):
    """F = bias + e(t)·A·sin(2πft) (protocol.md §4.5): the bias acts in full from the start,
    through the rise and the fall and on after the fall until the total time; only the
    oscillation follows the envelope e(t)."""
    frequency, amplitude, bias = 3.0, 10.0, 8.0
    rise, hold, fall, total = 1.0, 1.0, 1.0, 4.0
    sim = make_sim()

    def configure(i):
        i.overlay_sine_pattern(CartesianDOF.Z, frequency, amplitude, K)
        i.set_cartesian_bias((0.0, 0.0, bias), (0.0,) * 3)
        i.set_cartesian_rise_time(rise)
        i.set_cartesian_hold_time(hold)
        i.set_cartesian_fall_time(fall)
        i.set_cartesian_total_time(total)

    _start(sim, configure)
    start = sim.world.time
    trace = sample(sim, total + 0.5, probe=_overlay_force)
    t = trace.time - start - 1e-3        # the probe sees the pattern at the last tick's start
    force, z = trace.extra[:, 2], trace.deflection()[:, 2]
    envelope = np.clip(np.minimum(t / rise, (rise + hold + fall - t) / fall), 0.0, 1.0)
    oscillation = envelope * amplitude * np.sin(2 * math.pi * frequency * t)
    running = t < total
    report("bias 8 N under a 10 N sine rising 1 s, holding 1 s, falling 1 s, total 4 s",
           f"max |F − bias − e·A·sin| {np.abs(force - bias - oscillation)[running].max():.2e} N")
    np.testing.assert_allclose(force[running], bias + oscillation[running], atol=1e-9)
    assert (force[~running] == 0.0).all()
    # The arm feels it: through the fall the TCP oscillates about bias/K, not e(t)·bias/K (half of
    # it mid-fall); a ramp of the 3 Hz motion shifts a mean by < 2 %.
    falling = (t > rise + hold + 1 / frequency) & (t < rise + hold + fall - 1 / frequency)
    after_fall = (t > rise + hold + fall + 0.5) & running            # bias alone, settled
    report("deflection about bias/K = 8 mm", f"through the fall {z[falling].mean() * 1e3:.3f} mm, "
                                              f"after it {z[after_fall].mean() * 1e3:.4f} mm")
    assert abs(z[falling].mean() / (bias / K) - 1.0) < 0.05
    assert abs(z[after_fall].mean() / (bias / K) - 1.0) < 0.01


def test_position_limit_bounds_the_deflection(make_sim):
    limit_mm, force = 5.0, 20.0
    sim = make_sim()

    def configure(i):
        i.overlay_desired_force(CartesianDOF.X, force, K)
        i.set_cartesian_position_limit((limit_mm, 1e3, 1e3), (1e3,) * 3, millimeters=True)

    _start(sim, configure)
    trace = sample(sim, 2.0)
    x = trace.deflection()[:, 0]
    report("position limit 5 mm on a 20 N / 1000 N/m overlay (20 mm free)",
           f"peak {x.max() * 1e3:.3f} mm, final {x[-1] * 1e3:.3f} mm")
    # Past the limit the overlay stops pushing outward, but the arm arrives with the kinetic energy
    # the overlay gave it, at most E = F·L − K·L²/2 (no damping losses), which the spring alone then
    # absorbs: x_max ≤ √(L² + 2E/K). Once at rest it dwells at the limit.
    limit = limit_mm * 1e-3
    energy = force * limit - 0.5 * K * limit ** 2
    assert limit < x.max() < math.sqrt(limit ** 2 + 2.0 * energy / K)
    assert abs(x[-250:].mean() / limit - 1.0) < 0.01


# ------------------------------------------------------------------------------ factories

def test_a_factory_starts_from_fresh_settings(make_sim):
    sim = make_sim()
    iiwa = sim.iiwa
    p0, r0 = state_pose(iiwa.state())
    iiwa.set_cartesian_stiffness((2000.0, 200.0, 2000.0), (200.0,) * 3)      # soft Y: discarded
    iiwa.set_cartesian_bias((0.0, 0.0, 15.0), (0.0,) * 3)                      # discarded
    iiwa.set_cartesian_amplitude((0.0, 20.0, 0.0), (0.0,) * 3)
    iiwa.set_cartesian_frequency((0.0, 2.0, 0.0), (0.0,) * 3)
    iiwa.set_cartesian_force_limit((1.0,) * 3, (1.0,) * 3)
    iiwa.set_cartesian_total_time(0.1)
    iiwa.overlay_desired_force(CartesianDOF.X, 10.0, K)
    iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)
    sim.push("flange", [0.0, 10.0, 0.0, 0, 0, 0])                              # TCP y = base y
    sim.advance(1.5)
    d = tcp_frame_offset(state_pose(iiwa.state())[0], p0, r0)
    report("factory after 221/229–235", f"deflection (x, y, z) {np.round(d * 1e3, 4).tolist()} mm "
                                        "(expected 10, 5 [default 2000 N/m], 0)")
    assert abs(d[0] / 0.010 - 1.0) < 0.02           # neither the 1 N force limit nor the 0.1 s total time
    assert abs(d[1] / (10.0 / 2000.0) - 1.0) < 0.03  # the default stiffness, not the 200 N/m set before
    assert abs(d[2]) < 1e-5                           # the 15 N bias on Z is gone


def test_settings_after_a_factory_take_effect(make_sim):
    sim = make_sim()
    iiwa = sim.iiwa
    p0, r0 = state_pose(iiwa.state())
    iiwa.overlay_desired_force(CartesianDOF.X, 10.0, K)
    iiwa.set_cartesian_bias((10.0, 0.0, 5.0), (0.0,) * 3)       # every DOF is written: keep X's 10 N
    iiwa.set_cartesian_amplitude((0.0, 4.0, 0.0), (0.0,) * 3)
    iiwa.set_cartesian_frequency((0.0, 3.0, 0.0), (0.0,) * 3)
    iiwa.set_cartesian_total_time(3.0)
    iiwa.set_control_mode(ControlMode.CARTESIAN_SINE_IMPEDANCE)
    sim.advance(1.0)
    trace = sample(sim, 2.0)
    d = trace.offset_from(p0, r0)
    peak, resolution, _, _ = spectrum_peak(trace.time, d[:, 1])
    report("229/230/232/235 after a factory", f"x {d[:, 0].mean() * 1e3:.4f} mm (10), z {d[:, 2].mean() * 1e3:.4f} mm "
                                              f"(2.5 at 2000 N/m), y peak {peak:.3f} Hz (3)")
    assert abs(d[:, 0].mean() / 0.010 - 1.0) < 0.02
    assert abs(d[:, 2].mean() / (5.0 / 2000.0) - 1.0) < 0.03
    assert abs(peak - 3.0) <= resolution
    sim.advance(1.5)                                              # 1.5 s past the 3 s total time
    trace = sample(sim, 0.5)
    d = trace.offset_from(p0, r0)
    report("1.5 s after the total time", f"max offset {np.abs(d).max() * 1e6:.2f} µm")
    assert np.abs(d).max() < 2e-5     # everything (the bias too) has stopped; only ring-down is left


# ------------------------------------------------------------------------------ when overlays run

def _oscillation_at(trace, frequency, axis=0):
    x = trace.deflection()[:, axis]
    peak, resolution, _, _ = spectrum_peak(trace.time, x)
    amplitude, _, _ = fit_sine(trace.time, x, frequency)
    return peak, resolution, amplitude


def _assert_oscillates(name, trace, frequency, expected, axis=0):
    """At ``frequency`` on ``axis``, with the amplitude the law predicts (``expected``, per axis)."""
    peak, resolution, amplitude = _oscillation_at(trace, frequency, axis)
    report(name, f"peak {peak:.3f} Hz, amplitude {amplitude * 1e3:.3f} mm (law {expected[axis] * 1e3:.3f})")
    assert abs(peak - frequency) <= resolution
    assert abs(amplitude / expected[axis] - 1.0) < AMPLITUDE_TOLERANCE


def test_overlay_runs_while_holding_after_selecting_the_mode(make_sim):
    sim = make_sim()
    expected = _predicted(sim, CartesianDOF.X, 3.0, 10.0)
    _start(sim, lambda i: i.overlay_sine_pattern(CartesianDOF.X, 3.0, 10.0, K))
    sim.advance(5.0)                                   # no motion ever started: the hold carries it
    _assert_oscillates("overlay while holding (5 s after 304→44)", sample(sim, 2.0), 3.0, expected)


@pytest.mark.parametrize("motion", ["ptp", "lin"])
def test_overlay_runs_during_a_motion_and_stops_at_its_end(make_sim, motion):
    sim = make_sim()
    expected = _predicted(sim, CartesianDOF.X, 4.0, 10.0)
    iiwa = _start(sim, lambda i: i.overlay_sine_pattern(CartesianDOF.X, 4.0, 10.0, K))
    if motion == "ptp":
        iiwa.set_desired_joint_velocity_rel(0.05)
        iiwa.command_joint_position(np.array(iiwa.state().joint_position) + np.radians([12.0, 0, 0, 0, 0, 0, 0]))
    else:
        iiwa.set_motion_type(MotionType.LIN)
        iiwa.set_desired_cartesian_velocity(0.03)
        iiwa.command_cartesian_pose(np.array(iiwa.state().tcp_position) + [0.0, 0.1, 0.0])
    sim.advance(0.5)
    during = sample(sim, 2.0)
    assert iiwa.state().has_active_motion
    _assert_oscillates(f"overlay during a {motion}", during, 4.0, expected)
    sim.run_until_idle()
    sim.advance(1.5)
    after = np.abs(sample(sim, 0.5).deflection()).max()
    report(f"overlay after a {motion}", f"1.5 s after the end {after * 1e6:.2f} µm")
    assert after < 1e-5


def test_stay_active_keeps_the_overlay_after_the_motion(make_sim):
    sim = make_sim()

    def configure(i):
        i.overlay_sine_pattern(CartesianDOF.X, 4.0, 10.0, K)
        i.set_cartesian_stay_active_until_pattern_finished(True)

    expected = _predicted(sim, CartesianDOF.X, 4.0, 10.0)
    iiwa = _start(sim, configure)
    iiwa.set_desired_joint_velocity_rel(0.2)
    iiwa.command_joint_position(np.array(iiwa.state().joint_position) + np.radians([5.0, 0, 0, 0, 0, 0, 0]))
    sim.run_until_idle()
    sim.advance(1.0)
    _assert_oscillates("overlay after the motion with 239", sample(sim, 2.0), 4.0, expected)


def test_overlay_runs_in_the_servo_interface_across_targets(make_sim):
    sim = make_sim()
    iiwa = sim.iiwa
    iiwa.set_control_interface(ControlInterface.SERVO)
    expected = _predicted(sim, CartesianDOF.Z, 4.0, 10.0)
    _start(sim, lambda i: i.overlay_sine_pattern(CartesianDOF.Z, 4.0, 10.0, K))
    q = np.array(iiwa.state().joint_position)
    iiwa.command_joint_position(q + np.radians([3.0, 0, 0, 0, 0, 0, 0]))
    sim.advance(0.5)
    iiwa.command_joint_position(q - np.radians([3.0, 0, 0, 0, 0, 0, 0]))      # re-target: same motion
    sim.advance(0.5)
    trace = sample(sim, 2.0)
    assert iiwa.state().has_active_motion
    _assert_oscillates("overlay in the servo interface", trace, 4.0, expected, axis=2)
