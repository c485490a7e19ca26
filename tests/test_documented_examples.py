"""The original API's documented examples against the physics of the arm (examples/README.md).

Each example runs on an in-process emulator (manual clock, table scene, home pose). What the
Cartesian impedance law asks of the arm is computed from the model, linearised at home
(``predicted_response``) or as a second-order system per DOF: where that needs more than the
rated axis speed, the safety supervision must stop the arm, on the joint the law names; where it
does not, the example must run without a stop, with the amplitude the law predicts. An amplitude
near the resonance (∝ 1/ζ there) checks the damping: 3 %, for a linearisation exact to ~0.1 % at
these amplitudes (measured) and a residual start-up transient after 3 s of < 0.1 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cabinet_emulator.emulator import Emulator
from compliance_fixtures import fit_sine, predicted_motion, predicted_response, tcp_inertia
from libiiwa import CartesianDOF, CartesianPlane, ControlMode, Error, ExecutionType

pytestmark = pytest.mark.timeout(120)

SOFT = 500.0                                   # N/m, the examples' stiffness
SAFE = 0.97                                    # of the rated speed: where the supervision stops
DEFAULT = np.array([2000.0] * 3 + [200.0] * 3)


class Run:
    """One example: the emulator, a client and, every tick, the peak |q̇| / v_max per joint and the
    time of the first safety stop (s after the mode was selected)."""

    def __init__(self) -> None:
        self.emulator = Emulator(scene="table").start()
        self.iiwa = self.emulator.client(timeout=60.0, strict=False)
        self.model = self.emulator.model
        self.peak = np.zeros(7)
        self.stopped_at = None
        self._start = 0.0

    def select(self, mode=ControlMode.CARTESIAN_SINE_IMPEDANCE) -> None:
        assert self.iiwa.set_control_mode(mode)
        self._start = self.emulator.world.time

    def advance(self, seconds: float) -> None:
        for _ in range(int(round(seconds / 1e-3))):
            self.emulator.advance(1e-3)
            self.peak = np.maximum(self.peak, np.abs(self.emulator.world.qd) / self.model.v_max)
            if self.stopped_at is None and self.emulator.cabinet.settings.last_error == Error.ASYNCHRONOUS_MOTION_ERROR:
                self.stopped_at = self.emulator.world.time - self._start

    @property
    def stopped_joint(self) -> int:
        """Index of the joint the safety stop named."""
        return int(self.emulator.cabinet.last_refusal.split("joint A")[1].split()[0]) - 1

    def close(self) -> None:
        self.emulator.close()


@pytest.fixture
def run():
    runs = []

    def make() -> Run:
        runs.append(Run())
        return runs[-1]

    yield make
    for r in runs:
        r.close()


def joint_speeds(model, q, stiffness, force, frequency) -> np.ndarray:
    """Steady-state |q̇| / v_max per joint the law asks for under a sinusoidal TCP force (ζ = 0.7)."""
    _, dq = predicted_motion(model, q, stiffness, np.full(6, 0.7), force, frequency)
    return np.abs(2.0 * math.pi * frequency * dq) / model.v_max


def _sine_on_x(r, frequency, force):
    """A sine overlay on X at 500 N/m, 3 s to settle, 2 s measured: (the X amplitude, the law's) [m]."""
    expected = abs(predicted_response(r.model, r.emulator.world.q, _stiffness(), np.full(6, 0.7),
                                      [force, 0, 0, 0, 0, 0], frequency)[0])
    assert r.iiwa.overlay_sine_pattern(CartesianDOF.X, frequency, force, SOFT)
    r.select()
    r.advance(3.0)
    emulator, trace, times = r.emulator, [], []
    for _ in range(1000):
        r.advance(0.002)
        times.append(emulator.world.time)
        trace.append(emulator.arm.controller.last_deviation[0])
    return fit_sine(np.array(times), np.array(trace), frequency)[0], expected


def _stiffness(x=SOFT, y=DEFAULT[1]):
    k = DEFAULT.copy()
    k[0], k[1] = x, y
    return k


# ----------------------------------------------------------------------- sine: 50 N on 500 N/m

def test_the_documented_sine_runs_within_the_rated_speeds_with_the_predicted_amplitude(run):
    """overlay_sine_pattern(X, 2 Hz, 50 N, 500 N/m): 20.9 mm, A4 at 0.72 × rated."""
    r = run()
    assert joint_speeds(r.model, r.emulator.world.q, _stiffness(), [50.0, 0, 0, 0, 0, 0], 2.0).max() < 0.8
    amplitude, expected = _sine_on_x(r, 2.0, 50.0)
    print(f"\n[measured] documented sine: {amplitude * 1e3:.2f} mm (law {expected * 1e3:.2f}), peak A4 "
          f"{r.peak[3]:.3f} × rated")
    assert r.stopped_at is None, r.emulator.cabinet.last_refusal
    assert abs(amplitude / expected - 1.0) < 0.03
    assert r.peak.max() < SAFE


def test_the_sine_at_the_resonance_needs_more_than_the_rated_speed_and_is_stopped(run):
    """1 Hz is X's resonance at 500 N/m (f_n = √(K/Λ_xx)/2π ≈ 1.02 Hz at home): 50 N would need
    A4 beyond its rated speed, so the supervision stops it on A4 while the motion builds up."""
    r = run()
    q = r.emulator.world.q
    natural = math.sqrt(SOFT / tcp_inertia(r.model, q)[0, 0]) / (2 * math.pi)
    assert abs(natural - 1.0) < 0.05
    need = joint_speeds(r.model, q, _stiffness(), [50.0, 0, 0, 0, 0, 0], 1.0)
    assert need.argmax() == 3 and need[3] > 1.0                    # the law: A4, beyond rated
    assert r.iiwa.overlay_sine_pattern(CartesianDOF.X, 1.0, 50.0, SOFT)
    r.select()
    r.advance(3.0)
    print(f"\n[measured] sine at the resonance: A4 needs {need[3]:.2f} × rated; stopped after {r.stopped_at} s")
    assert r.stopped_at is not None and r.stopped_joint == 3
    assert r.stopped_at < 1.0                                      # the resonance builds up in ~1/(ζω_n) = 0.22 s


def test_at_the_resonance_the_amplitude_is_the_one_the_damping_ratio_gives(run):
    """20 N at 1 Hz: within the rated speeds; at the resonance the amplitude is ≈ F/(K·2ζ), so a
    wrong damping shows up one to one."""
    r = run()
    amplitude, expected = _sine_on_x(r, 1.0, 20.0)
    print(f"\n[measured] sine at the resonance, 20 N: {amplitude * 1e3:.2f} mm (law {expected * 1e3:.2f}; "
          f"F/K/(2ζ) = {20 / SOFT / 1.4 * 1e3:.1f})")
    assert r.stopped_at is None
    assert abs(amplitude / expected - 1.0) < 0.03


# ----------------------------------------------------------------------- spiral: 100 N on 500 N/m

def test_the_documented_spiral_is_stopped_on_a4_as_its_force_passes_what_the_rated_speed_allows(run):
    """overlay_spiral_pattern(XY, 1 Hz, 100 N, 500 N/m, 10 s): the force rises at 20 N/s; by the
    law, A4 reaches 97 % of its rated speed at 43 N (2.2 s). The response lags the rising force
    (by its group delay, ≈ 1/(ζω_n) = 0.22 s, and more as the 100-mm circle changes the arm's
    inertia): the stop comes after that, and long before the 100 N peak (which would need 2.3 ×)."""
    r = run()
    per_newton = joint_speeds(r.model, r.emulator.world.q, _stiffness(y=SOFT), [1.0, 1.0j, 0, 0, 0, 0], 1.0)
    assert per_newton.argmax() == 3
    reached_at = SAFE / per_newton[3] / 20.0                       # s into the 20 N/s rise
    assert r.iiwa.overlay_spiral_pattern(CartesianPlane.XY, 1.0, 100.0, SOFT, 10.0)
    r.select()
    r.advance(4.0)
    print(f"\n[measured] documented spiral: the law reaches {SAFE} × A4's rated speed at {reached_at:.2f} s; "
          f"stopped at {r.stopped_at} s")
    assert r.stopped_at is not None and r.stopped_joint == 3
    assert reached_at < r.stopped_at < reached_at + 0.7


def test_a_spiral_within_the_rated_speeds_runs_to_its_end(run):
    r = run()
    need = 40.0 * joint_speeds(r.model, r.emulator.world.q, _stiffness(y=SOFT), [1.0, 1.0j, 0, 0, 0, 0], 1.0)
    assert need.max() < SAFE
    assert r.iiwa.overlay_spiral_pattern(CartesianPlane.XY, 1.0, 40.0, SOFT, 10.0)
    r.select()
    r.advance(10.5)
    assert r.stopped_at is None, r.emulator.cabinet.last_refusal
    assert r.peak.max() < SAFE


# ----------------------------------------------------------------------- additional control force

DOCUMENTED_STIFFNESS = np.array([2000.0, 3000.0, 4000.0, 50.0, 100.0, 150.0])
DOCUMENTED_DAMPING = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
DOCUMENTED_FORCE = np.array([-10.0, -20.0, -30.0, 10.0, 20.0, 30.0])


def _additional_force(r, scale):
    k, z, f = DOCUMENTED_STIFFNESS, DOCUMENTED_DAMPING, DOCUMENTED_FORCE * scale
    assert r.iiwa.set_cartesian_stiffness(k[:3], k[3:], 100.0)
    assert r.iiwa.set_cartesian_damping(z[:3], z[3:], 0.5)
    assert r.iiwa.set_cartesian_additional_control_force(f[:3], f[3:])
    r.select(ControlMode.CARTESIAN_IMPEDANCE)                      # the force is a step, now


def test_the_documented_additional_force_steps_the_wrist_beyond_a7s_rated_speed(run):
    """10 Nm about the TCP z axis on 50 Nm/rad is a 0.2 rad step of A7 (the TCP is on its axis):
    its peak rate, 0.2 · ω_n · exp(−ζ·acos ζ/√(1−ζ²)) with ω_n = √(K/Λ_AA), exceeds A7's rated
    speed by itself; the steps about B and C add to the wrist's other joints."""
    r = run()
    inertia = tcp_inertia(r.model, r.emulator.world.q)[3, 3]
    zeta = DOCUMENTED_DAMPING[3]
    natural = math.sqrt(DOCUMENTED_STIFFNESS[3] / inertia)
    peak_rate = 0.2 * natural * math.exp(-zeta * math.acos(zeta) / math.sqrt(1 - zeta * zeta))
    assert peak_rate > r.model.v_max[6]
    _additional_force(r, 1.0)
    r.advance(1.0)
    print(f"\n[measured] documented additional force: A alone would peak at {peak_rate:.2f} rad/s "
          f"(A7 rated {r.model.v_max[6]:.3f}); stopped after {r.stopped_at} s on A{r.stopped_joint + 1}")
    assert r.stopped_at is not None and r.stopped_at < 0.1 and r.stopped_joint >= 4    # a wrist joint, at once
    assert r.iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    target = np.array(r.iiwa.state().joint_position) + np.radians([10.0, 0, 0, 0, 0, 0, 0])
    assert not r.iiwa.command_joint_position(target)                # the PTP re-applies the step
    assert r.iiwa.state().last_error == Error.SYNCHRONOUS_MOTION_ERROR


def test_half_the_documented_additional_force_settles_at_f_over_k_and_a_ptp_completes(run):
    r = run()
    _additional_force(r, 0.5)
    r.advance(2.0)
    deviation = r.emulator.arm.controller.last_deviation
    expected = 0.5 * DOCUMENTED_FORCE / DOCUMENTED_STIFFNESS
    print(f"\n[measured] half the additional force: peak {r.peak.max():.3f} × rated; deflection / (F/K) "
          f"{np.round(deviation / expected, 4).tolist()}")
    assert r.stopped_at is None and r.peak.max() < SAFE
    np.testing.assert_allclose(deviation, expected, rtol=0.03)      # 0.1 rad turns: the spring is linear in rad
    assert r.iiwa.set_execution_type(ExecutionType.SYNCHRONOUS)
    target = np.array(r.iiwa.state().joint_position) + np.radians([10.0, 0, 0, 0, 0, 0, 0])
    assert r.iiwa.command_joint_position(target), r.emulator.cabinet.last_refusal
    assert r.iiwa.state().last_error == Error.NO_ERROR
