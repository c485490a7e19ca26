"""The slot scene: a flange-held peg in a T-slot along Y (0.25 mm total clearance by default).

The peg is the attached tool (TCP at its centre). Pushes act at the flange under Cartesian
impedance with a low translational stiffness (500 N/m: 30 N would move the TCP 60 mm in free
space), so that the slot's walls, not the controller, are what stop the peg. Penetration is read
from MuJoCo's contact distances (negative = overlap); the contact settings (solref 0.002 s) keep
it to µm at rest, and the transient of the impact stays well below the clearance.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cabinet_emulator.scenes import peg_tool, slot_geometry
from compliance_fixtures import make_sim, peg_contacts, report  # noqa: F401  (make_sim is a fixture)
from libiiwa import ControlMode, MotionType

SOFT = 500.0      # N/m
WALLS = ("slot_left", "slot_right", "slot_floor", "slot_lip_left", "slot_lip_right", "slot_back")


def _slot(make_sim, stiffness=SOFT, **options):
    sim = make_sim(scene="slot", scene_options=options, tools=[("peg", peg_tool(**options))])
    iiwa = sim.iiwa
    iiwa.set_tool(0)
    iiwa.set_cartesian_stiffness((stiffness,) * 3)
    iiwa.set_control_mode(ControlMode.CARTESIAN_IMPEDANCE)
    return sim, iiwa, slot_geometry(**options)


def _wall_distances(world):
    m, d = world.mj_model, world.mj_data
    peg = m.geom("peg").id
    fromto = np.zeros(6)
    return {name: mujoco.mj_geomDistance(m, d, peg, m.geom(name).id, 0.05, fromto) for name in WALLS}


def _push_and_watch(sim, wrench, seconds=1.0):
    """Push the flange (world frame) and step; (TCP displacement [m], deepest penetration [m, ≥ 0])."""
    p0 = np.array(sim.tcp()[0])
    sim.push("flange", wrench)
    deepest = 0.0
    for _ in range(int(round(seconds / 0.001))):
        sim.advance(0.001)
        contacts = peg_contacts(sim.world)
        if contacts:
            deepest = max(deepest, -min(dist for _, dist in contacts))
    return np.array(sim.tcp()[0]) - p0, deepest


def test_at_home_the_peg_sits_in_the_slot_without_contact(make_sim):
    sim, iiwa, g = _slot(make_sim)
    sim.advance(0.5)
    distances = _wall_distances(sim.world)
    report("peg at home: clearance to each wall", {k: round(v * 1e3, 4) for k, v in distances.items()})
    assert peg_contacts(sim.world) == []
    assert np.allclose(np.array(iiwa.state().tcp_position), g["center"], atol=1e-6)
    for name in ("slot_left", "slot_right", "slot_floor", "slot_lip_left", "slot_lip_right"):
        assert distances[name] == pytest.approx(g["gap"] / 2, abs=2e-6)


@pytest.mark.parametrize("axis, sign", [(0, 1), (0, -1), (2, 1), (2, -1)])
def test_a_lateral_push_is_stopped_within_the_gap(make_sim, axis, sign):
    sim, iiwa, g = _slot(make_sim)
    wrench = np.zeros(6)
    wrench[axis] = 30.0 * sign
    moved, deepest = _push_and_watch(sim, wrench)
    at_rest = -min(dist for _, dist in peg_contacts(sim.world))
    lateral = abs(moved[axis])
    report(f"peg pushed {'+-'[sign < 0]}{'XYZ'[axis]} 30 N", f"lateral {lateral * 1e3:.4f} mm (gap/2 = 0.125), "
                                                             f"penetration peak {deepest * 1e6:.2f} µm, at rest {at_rest * 1e6:.2f} µm")
    assert moved[axis] * sign > 0                           # it did move towards the wall
    assert lateral <= g["gap"] / 2 + deepest
    assert deepest < 0.5 * g["gap"] and at_rest < 0.05 * g["gap"]


@pytest.mark.parametrize("axis, sign", [(0, 1), (0, -1), (2, 1), (2, -1)])
def test_no_tunnelling_under_a_large_push(make_sim, axis, sign):
    sim, iiwa, g = _slot(make_sim)
    wrench = np.zeros(6)
    wrench[axis] = 200.0 * sign
    moved, deepest = _push_and_watch(sim, wrench)
    distances = _wall_distances(sim.world)
    report(f"peg pushed {'+-'[sign < 0]}{'XYZ'[axis]} 200 N", f"lateral {abs(moved[axis]) * 1e3:.4f} mm, "
                                                              f"penetration peak {deepest * 1e6:.2f} µm, "
                                                              f"closest wall {min(distances.values()) * 1e6:.2f} µm")
    assert abs(moved[axis]) <= g["gap"] / 2 + deepest
    assert deepest < 0.5 * g["gap"]
    assert min(distances.values()) > -0.5 * g["gap"]        # still inside the cavity, nowhere through a wall
    centre = np.array(sim.tcp()[0])
    assert abs(centre[0] - g["center"][0]) < g["peg_size"][0] / 2 and abs(centre[2] - g["center"][2]) < g["peg_size"][2] / 2


def test_a_larger_gap_allows_a_larger_lateral_displacement(make_sim):
    lateral = {}
    for gap in (0.25e-3, 1.0e-3):
        sim, iiwa, g = _slot(make_sim, gap=gap)
        moved, deepest = _push_and_watch(sim, [30.0, 0, 0, 0, 0, 0])
        lateral[gap] = abs(moved[0])
        assert lateral[gap] <= gap / 2 + deepest
        sim.close()
    report("lateral displacement under 30 N by gap", {f"{k * 1e3:.2f} mm": f"{v * 1e3:.4f} mm" for k, v in lateral.items()})
    assert lateral[1.0e-3] > 3.0 * lateral[0.25e-3]


def test_pulling_along_the_slot_moves_the_peg_along_it(make_sim):
    sim, iiwa, g = _slot(make_sim, stiffness=2000.0, friction=0.6)
    iiwa.set_motion_type(MotionType.LIN)
    iiwa.set_desired_cartesian_velocity(0.05)
    p0 = np.array(iiwa.state().tcp_position)
    iiwa.command_cartesian_pose(p0 + [0.0, 0.15, 0.0])
    worst = 0.0
    while iiwa.state().has_active_motion:
        sim.advance(0.01)
        offset = np.array(sim.tcp()[0]) - p0
        worst = max(worst, abs(offset[0]), abs(offset[2]))
    sim.advance(0.5)
    moved = np.array(iiwa.state().tcp_position) - p0
    report("peg pulled 150 mm along +Y (LIN, K = 2000)", f"moved {moved[1] * 1e3:.3f} mm, worst lateral {worst * 1e3:.4f} mm")
    assert abs(moved[1] - 0.15) < 1e-3
    assert worst <= g["gap"] / 2 + 2e-5


@pytest.mark.parametrize("friction", [0.0, 0.6])
def test_a_push_along_the_slot_moves_the_peg_by_f_over_k_without_friction(make_sim, friction):
    sim, iiwa, g = _slot(make_sim, friction=friction)
    moved, _ = _push_and_watch(sim, [0.0, 10.0, 0.0, 0, 0, 0], seconds=1.5)
    report(f"10 N along the slot, friction {friction}", f"moved {moved[1] * 1e3:.3f} mm (F/K = 20 mm)")
    if friction == 0.0:
        assert abs(moved[1] / (10.0 / SOFT) - 1.0) < 0.03
    else:
        assert 0.0 < moved[1] < 10.0 / SOFT


def test_friction_decides_the_force_needed_to_slide(make_sim):
    """Pressed on the floor with 30 N, a 10 N push along the slot slides the frictionless peg by
    F/K; with μ = 0.6 (18 N of static friction) it barely moves."""
    moved = {}
    for friction in (0.0, 0.6):
        sim, iiwa, g = _slot(make_sim, friction=friction)
        sim.push("flange", [0.0, 0.0, -30.0, 0, 0, 0])
        sim.advance(0.5)
        along, _ = _push_and_watch(sim, [0.0, 10.0, 0.0, 0, 0, 0], seconds=1.5)
        moved[friction] = along[1]
        sim.close()
    report("10 N along the slot while pressed with 30 N", {f"mu {k}": f"{v * 1e3:.3f} mm" for k, v in moved.items()})
    assert abs(moved[0.0] / (10.0 / SOFT) - 1.0) < 0.05
    assert abs(moved[0.6]) < 0.05 * moved[0.0]


@pytest.mark.parametrize("offset, tilt", [((0.05e-3, 0.0), (0.0, 0.0)), ((0.0, 0.0), (1e-3, 0.0)),
                                          ((0.0, -0.03e-3), (0.0, 0.5e-3)), ((-0.02e-3, 0.01e-3), (-0.6e-3, 0.4e-3))])
def test_the_parts_seat_in_the_grip_moves_and_tilts_it_within_the_clearance(make_sim, offset, tilt):
    # An offset δ along x brings the part δ nearer one side wall; a yaw θ brings both of its ends
    # (50 mm from the centre) 50 mm·sin θ nearer a side wall each, one end per wall. Pitch does the
    # same towards floor and lips. The controller's TCP stays the nominal one.
    sim, iiwa, g = _slot(make_sim, seat_offset=offset, seat_tilt=tilt)
    half_gap, reach = g["gap"] / 2, g["peg_half"][1]
    distances = _wall_distances(sim.world)
    (dx, dz), (yaw, pitch) = offset, tilt
    assert distances["slot_right"] == pytest.approx(half_gap - dx - reach * abs(np.sin(yaw)), abs=1e-7)
    assert distances["slot_left"] == pytest.approx(half_gap + dx - reach * abs(np.sin(yaw)), abs=1e-7)
    assert distances["slot_floor"] == pytest.approx(half_gap + dz - reach * abs(np.sin(pitch)), abs=1e-7)
    assert np.allclose(np.array(iiwa.state().tcp_position), g["center"], atol=1e-6)


def test_a_seat_that_leaves_the_clearance_is_refused():
    with pytest.raises(ValueError, match="clearance"):
        slot_geometry(seat_offset=(0.1e-3, 0.0), seat_tilt=(0.6e-3, 0.0))    # 0.1 + 0.03 mm > 0.125 mm
    with pytest.raises(ValueError, match="clearance"):
        slot_geometry(seat_offset=(0.0, 0.0), seat_tilt=(0.0, 2.6e-3))       # 0.13 mm at the ends
