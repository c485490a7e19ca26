"""Helpers for the physics tests of the compliance features (import them explicitly).

Every test drives a real `Emulator` over loopback TCP with the manual clock: simulated time moves
only when a test calls ``advance``, so every number below is the same on every machine. Wall-clock
time appears only as the bound of one exchange (``WAIT``), so that a bug fails instead of hanging.

* fixture ``make_sim(**emulator_options)`` → ``Sim``: the emulator, a strict client and helpers;
* ``Sim.raw(code, *args)`` sends a frame the client would refuse to build (invalid arguments);
* ``sample`` steps the simulation and records the TCP (base frame) every few ticks, read directly
  from the plant; ``tcp_frame_offset`` / ``rotation_vector`` express a pose relative to another in
  that pose's TCP frame, where the impedance controllers define their DOFs;
* ``spectrum_peak`` / ``fit_sine`` analyse a sampled signal;
* ``tcp_inertia`` / ``predicted_response`` / ``predicted_motion``: what protocol.md's Cartesian
  impedance law predicts (the operational-space inertia, the steady-state TCP and joint motion
  under a sinusoidal force);
* ``report`` prints a measured number (run pytest with ``-s`` to see them) and keeps it in REPORT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional

import numpy as np
import pinocchio as pin
import pytest

from cabinet_emulator.emulator import Emulator
from emulator_fixtures import RawPeer
from libiiwa.state import RobotState
from libiiwa.transforms import abc_to_matrix

__all__ = ["WAIT", "DT", "Sim", "make_sim", "Samples", "sample", "tcp_frame_offset", "rotation_vector",
           "spectrum_peak", "fit_sine", "report", "REPORT", "state_pose", "peg_contacts", "dof_frame",
           "tcp_inertia", "predicted_response", "predicted_motion"]

#: Wall-clock bound of one exchange (s): only there so that a bug fails instead of hanging.
WAIT = 30.0
#: The emulator's control tick (s).
DT = 1e-3

#: Every number ``report`` printed, by name (for the written summary of a run).
REPORT: Dict[str, object] = {}


def report(name: str, value) -> None:
    REPORT[name] = value
    print(f"[measured] {name}: {value}")


# ------------------------------------------------------------------------------------ the rig

@dataclass
class Sim:
    """One emulator with one connected client. ``iiwa`` is strict (a refusal raises), unless the
    ``raw`` peer is used instead; the two are never used in the same test (one peer per session)."""

    emulator: Emulator
    _iiwa: Optional[object] = None
    _wire: Optional[RawPeer] = None

    @property
    def iiwa(self):
        if self._iiwa is None:
            assert self._wire is None, "one peer per session"
            self._iiwa = self.emulator.client(timeout=WAIT)
        return self._iiwa

    def raw(self, code, *args) -> RobotState:
        if self._wire is None:
            assert self._iiwa is None, "one peer per session"
            self._wire = RawPeer(self.emulator.address, self.emulator.double_precision)
        return self._wire.send(code, *args)

    # shortcuts
    @property
    def world(self):
        return self.emulator.world

    @property
    def arm(self):
        return self.emulator.arm

    @property
    def model(self):
        return self.emulator.model

    @property
    def cabinet(self):
        return self.emulator.cabinet

    @property
    def controller(self):
        return self.emulator.arm.controller

    def advance(self, seconds: float) -> None:
        self.emulator.advance(seconds)

    def push(self, body: str, wrench, point=None) -> None:
        self.emulator.push(body, wrench, point)

    def clear_pushes(self) -> None:
        self.emulator.clear_pushes()

    def tcp(self):
        """(position [m], rotation) of the TCP in the base frame, read from the plant."""
        with self.cabinet.lock:
            return self.arm.tcp_pose()

    def reference_tcp(self):
        with self.cabinet.lock:
            return self.arm.reference_tcp_pose()

    def run_until_idle(self, step: float = 0.01, limit: float = 20.0) -> float:
        """Advance until the cabinet reports no active motion (asked over TCP); simulated seconds."""
        start = self.world.time
        while self.iiwa.state().has_active_motion:
            if self.world.time - start > limit:
                raise AssertionError(f"motion still active after {limit} s of simulated time")
            self.advance(step)
        return self.world.time - start

    def close(self) -> None:
        if self._wire is not None:
            self._wire.close()
        self.emulator.close()


@pytest.fixture
def make_sim():
    """``make_sim(**emulator_options)`` → a started `Sim` (manual clock; scene "none" unless given)."""
    made: List[Sim] = []

    def make(**options) -> Sim:
        options.setdefault("scene", "none")
        sim = Sim(Emulator(**options).start())
        made.append(sim)
        return sim

    yield make
    for sim in made:
        sim.close()


# ----------------------------------------------------------------------------------- geometry

def tcp_frame_offset(position, origin, origin_rotation) -> np.ndarray:
    """``position − origin`` expressed in the frame ``origin_rotation`` (a TCP frame)."""
    return np.asarray(origin_rotation).T @ (np.asarray(position) - np.asarray(origin))


def rotation_vector(rotation, origin_rotation) -> np.ndarray:
    """Rotation from ``origin_rotation`` to ``rotation`` as a vector in the origin's own frame
    (x, y, z components: about the TCP x, y, z axes; KUKA's C, B, A)."""
    return pin.log3(np.asarray(origin_rotation).T @ np.asarray(rotation))


def state_pose(state: RobotState):
    """TCP (position [m], rotation) from a state frame, as the client reports it."""
    return np.array(state.tcp_position), abc_to_matrix(state.tcp_orientation)


# ------------------------------------------------------------------- the documented law, linearised

def dof_frame(rotation) -> np.ndarray:
    """(6, 6): column i is DOF i (X, Y, Z, then A, B, C: about the TCP z, y, x) in the base frame."""
    frame = np.zeros((6, 6))
    frame[:3, :3] = rotation
    frame[3:, 3:] = np.asarray(rotation)[:, ::-1]
    return frame


def tcp_inertia(model, q) -> np.ndarray:
    """Operational-space inertia Λ = (J M⁻¹ Jᵀ)⁻¹ at the TCP, in the TCP frame's DOF order."""
    rotation, jacobian = model.tcp_pose(q)[1], model.jacobian(q)
    frame = dof_frame(rotation)
    lam = np.linalg.inv(jacobian @ np.linalg.solve(model.mass_matrix(q), jacobian.T))
    return frame.T @ lam @ frame


def predicted_response(model, q, stiffness, damping, force, frequency, null_stiffness=100.0,
                       null_damping=0.7) -> np.ndarray:
    """Steady-state TCP motion [m, rad; complex, TCP-frame DOF order] under a sinusoidal TCP-frame
    force (complex amplitudes, N and Nm) at ``frequency`` [Hz], from protocol.md §4.5's Cartesian
    impedance law linearised at q (see predicted_motion)."""
    return predicted_motion(model, q, stiffness, damping, force, frequency, null_stiffness, null_damping)[0]


def predicted_motion(model, q, stiffness, damping, force, frequency, null_stiffness=100.0,
                     null_damping=0.7):
    """(TCP motion as predicted_response, joint motion [rad; complex]) under a sinusoidal force,
    from the documented law linearised at q: the spring K and the damping 2ζ√(K·Λ_ii) per DOF, the
    null space K_n, 2ζ_n√(K_n·M_ii) through the projector I − JᵀΛJM⁻¹, and the joints' own damping.
    Written from the documented law, not from the controller's code, and exact for small motions."""
    mass = model.mass_matrix(q)
    rotation, jacobian = model.tcp_pose(q)[1], model.jacobian(q)
    tcp_jacobian = dof_frame(rotation).T @ jacobian
    lam_base = np.linalg.inv(jacobian @ np.linalg.solve(mass, jacobian.T))
    projector = np.eye(7) - jacobian.T @ lam_base @ jacobian @ np.linalg.inv(mass)
    k = np.asarray(stiffness, dtype=float)
    d = 2.0 * np.asarray(damping, dtype=float) * np.sqrt(k * np.diag(tcp_inertia(model, q)))
    null_d = 2.0 * null_damping * np.sqrt(null_stiffness * np.diag(mass))
    k_joint = tcp_jacobian.T @ np.diag(k) @ tcp_jacobian + null_stiffness * projector
    d_joint = (tcp_jacobian.T @ np.diag(d) @ tcp_jacobian + projector @ np.diag(null_d)
               + np.diag(model.pin_model.damping))
    w = 2.0 * math.pi * frequency
    dq = np.linalg.solve(-w * w * mass + 1j * w * d_joint + k_joint, tcp_jacobian.T @ np.asarray(force))
    return tcp_jacobian @ dq, dq


# ----------------------------------------------------------------------------------- sampling

@dataclass
class Samples:
    time: np.ndarray          # (n,) s
    position: np.ndarray      # (n, 3) TCP position, base frame [m]
    rotation: np.ndarray      # (n, 3, 3)
    ref_position: np.ndarray  # (n, 3) TCP of the reference the controller follows
    ref_rotation: np.ndarray  # (n, 3, 3)
    q: np.ndarray             # (n, 7)
    qd: np.ndarray            # (n, 7)
    extra: np.ndarray         # (n, k) whatever ``probe`` returned, or (n, 0)

    def deflection(self) -> np.ndarray:
        """TCP offset from the reference's TCP, in the reference TCP frame (n, 3) [m]."""
        return np.einsum("nji,nj->ni", self.ref_rotation, self.position - self.ref_position)

    def offset_from(self, origin, origin_rotation) -> np.ndarray:
        return (self.position - origin) @ np.asarray(origin_rotation)


def sample(sim: Sim, seconds: float, every: float = 0.002,
           probe: Optional[Callable[[Sim], np.ndarray]] = None) -> Samples:
    """Advance ``seconds`` in steps of ``every`` and record the plant after each step."""
    steps = int(round(seconds / every))
    rows = {k: [] for k in ("t", "p", "R", "rp", "rR", "q", "qd", "x")}
    model, arm, world, lock = sim.model, sim.arm, sim.world, sim.cabinet.lock
    for _ in range(steps):
        sim.advance(every)
        with lock:
            q = world.q
            p, r = model.tcp_pose(q)
            rp, rr = arm.reference_tcp_pose()
            rows["t"].append(world.time)
            rows["p"].append(p)
            rows["R"].append(r)
            rows["rp"].append(rp)
            rows["rR"].append(rr)
            rows["q"].append(q)
            rows["qd"].append(world.qd)
            rows["x"].append(np.atleast_1d(probe(sim)) if probe is not None else np.zeros(0))
    return Samples(np.array(rows["t"]), np.array(rows["p"]), np.array(rows["R"]), np.array(rows["rp"]),
                   np.array(rows["rR"]), np.array(rows["q"]), np.array(rows["qd"]), np.array(rows["x"]))


# ----------------------------------------------------------------------------------- signals

def spectrum_peak(t: np.ndarray, x: np.ndarray):
    """(peak frequency [Hz], resolution [Hz], amplitude spectrum, frequencies) of a uniformly
    sampled signal, mean removed, Hann-windowed."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    dt = float(np.mean(np.diff(t)))
    window = np.hanning(len(x))
    amplitude = np.abs(np.fft.rfft(x * window))
    frequencies = np.fft.rfftfreq(len(x), dt)
    amplitude[0] = 0.0
    return float(frequencies[int(np.argmax(amplitude))]), 1.0 / (len(x) * dt), amplitude, frequencies


def fit_sine(t: np.ndarray, x: np.ndarray, frequency: float):
    """Least-squares x ≈ c + a·sin(2πft + φ): returns (a, φ [rad], c)."""
    w = 2.0 * math.pi * frequency
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (s, c, offset), *_ = np.linalg.lstsq(basis, x, rcond=None)
    return float(math.hypot(s, c)), float(math.atan2(c, s)), float(offset)


# ------------------------------------------------------------------------------------ contacts

def peg_contacts(world):
    """(geom names, dist [m]) of every contact that involves the peg (dist < 0: penetration)."""
    m, d = world.mj_model, world.mj_data
    peg = m.geom("peg").id
    found = []
    for i in range(d.ncon):
        c = d.contact[i]
        if peg in (c.geom[0], c.geom[1]):
            other = c.geom[1] if c.geom[0] == peg else c.geom[0]
            found.append((m.geom(other).name, float(c.dist)))
    return found
