"""The extraction task's scene (cabinet_emulator.slotted_base), the seating of the cube
(cabinet_emulator.seating), placing the arm, and the daemon's extraction scene."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cabinet_emulator import Emulator
from cabinet_emulator.model import HOME, RobotModel
from cabinet_emulator.motion import Brake, JointLimits, JointReference
from cabinet_emulator.seating import SWIVELS, Seating, Unreachable
from cabinet_emulator.slotted_base import (
    EXTRACTION_DEFAULTS, WALLS, SlottedBase, cube_tool, opening_direction, seat_pose, seat_rotation,
)
from cabinet_emulator.world import World
from libiiwa import LibIiwa

from test_daemon import daemon  # noqa: F401  (the fixture)

pytestmark = pytest.mark.timeout(120)

SIDE_WALLS = WALLS[1:]


@pytest.fixture(scope="module")
def scene():
    world = World(RobotModel(), scene="extraction")
    model = RobotModel()
    model.set_tool(cube_tool())
    base = SlottedBase(world)
    return world, base, Seating(model, base)


def distance(world, a: str, b: str) -> float:
    m, d = world.mj_model, world.mj_data
    mujoco.mj_forward(m, d)
    return mujoco.mj_geomDistance(m, d, m.geom(a).id, m.geom(b).id, 0.05, None)


@pytest.mark.parametrize("gap", [0.10e-3, 0.50e-3, 1.00e-3, 5.0e-3])
def test_a_seated_cube_is_centred_in_its_slot_with_the_gap_shared_out(scene, gap):
    world, base, seating = scene
    seat = seating.solve(60.0, 30.0, None, gap, 0.5)
    world.reset(seat.q)
    for wall in SIDE_WALLS:
        assert distance(world, "cube", wall) == pytest.approx(gap / 2, abs=2e-6)
    assert distance(world, "cube", "base_floor") == pytest.approx(EXTRACTION_DEFAULTS["lift"], abs=2e-6)


def test_moving_the_base_in_place_matches_a_base_built_there():
    options = dict(polar=120.0, azimuth=-40.0, roll=30.0, gap=0.8e-3, friction=0.2)
    built = World(RobotModel(), scene="extraction", **options)
    moved = World(RobotModel(), scene="extraction")
    SlottedBase(moved).place(*seat_pose(**options), options["gap"], options["friction"])
    for name in WALLS:
        for field in ("body_pos", "body_quat"):
            np.testing.assert_allclose(getattr(moved.mj_model, field)[moved.mj_model.body(name).id],
                                       getattr(built.mj_model, field)[built.mj_model.body(name).id], atol=1e-12)
    m = moved.mj_model
    for name in (*WALLS, "cube"):
        assert m.geom_friction[m.geom(name).id, 0] == 0.2 and m.geom_condim[m.geom(name).id] == 3
    SlottedBase(moved).place(*seat_pose(**options), 0.0, 0.0)
    assert all(m.geom_condim[m.geom(name).id] == 1 for name in (*WALLS, "cube"))   # frictionless: normal only


def test_a_seat_holds_the_cube_at_its_pose_within_limits_free_and_away_from_singularities(scene):
    world, base, seating = scene
    model = seating.model
    for polar, azimuth in [(30, 30), (60, -80), (100, 70), (150, 0), (180, 45)]:
        seat = seating.solve(polar, azimuth, None, 0.25e-3, 0.5)
        position, rotation = model.tcp_pose(seat.q)
        np.testing.assert_allclose(position, EXTRACTION_DEFAULTS["seat"], atol=1e-6)
        np.testing.assert_allclose(-rotation[:, 2], opening_direction(polar, azimuth), atol=1e-6)
        assert model.within_limits(seat.q)
        assert min(abs(math.sin(seat.q[1])), abs(math.sin(seat.q[5]))) >= math.sin(math.radians(10))
        assert seating._collision(seat.q) is None


def test_the_wrist_reach_check_only_rejects_what_no_ik_reaches(scene):
    """Where the cheap check says the wrist cannot get there, IK from 40 random seeds (at every
    elbow swivel too) finds no seat within the joint limits either: it never hides a reachable one."""
    world, base, seating = scene
    model, rng = seating.model, np.random.default_rng(0)
    rejected = [(polar, azimuth) for polar in (0, 10, 80, 90, 110) for azimuth in (-60, 0, 60)
                if seating._arm.check(EXTRACTION_DEFAULTS["seat"], opening_direction(polar, azimuth), 0.0)]
    assert len(rejected) >= 5
    for polar, azimuth in rejected:
        rotation = seat_rotation(opening_direction(polar, azimuth), 0.0)
        wrist = np.asarray(EXTRACTION_DEFAULTS["seat"]) + seating._arm.offset * opening_direction(polar, azimuth)
        seeds = [rng.uniform(model.q_min, model.q_max) for _ in range(40)]
        seeds += [seating._arm.elbow_seed(wrist, swivel) for swivel in SWIVELS]
        for seed in seeds:
            q = model.ik(EXTRACTION_DEFAULTS["seat"], rotation, seed, max_iterations=60)
            assert q is None or not model.within_limits(q), (polar, azimuth)


def test_unreachable_set_ups_say_why(scene):
    _, _, seating = scene
    with pytest.raises(Unreachable, match="A4's limit"):          # opening straight at the robot
        seating.solve(90.0, 0.0, None, 0.25e-3, 0.5)
    with pytest.raises(Unreachable, match="the arm reaches"):     # opening up: the wrist too high
        seating.solve(0.0, 0.0, None, 0.25e-3, 0.5)


def test_every_orientation_of_the_thesis_grid_that_passes_the_wrist_check_is_seated(scene):
    """At the default seat (0.55 m high) the grid's unreachable orientations are exactly those the
    wrist cannot reach: opening (nearly) upwards, or sideways straight at the robot. 488 of 703."""
    _, _, seating = scene
    seated = 0
    for polar in range(0, 181, 10):
        for azimuth in range(-90, 91, 5):
            direction = opening_direction(polar, azimuth)
            out_of_reach = seating._arm.check(EXTRACTION_DEFAULTS["seat"], direction, seating.base.travel + 0.02)
            try:
                seating.solve(polar, azimuth, None, 0.25e-3, 0.5)
                seated += 1
                assert out_of_reach is None
            except Unreachable as reason:
                assert out_of_reach == str(reason), (polar, azimuth, str(reason))
    assert seated == 488


def test_seats_do_not_depend_on_the_set_ups_solved_before(scene):
    _, _, seating = scene
    first = seating.solve(70.0, 50.0, None, 0.25e-3, 0.5).q
    seating.solve(140.0, -60.0, None, 0.25e-3, 0.5)
    np.testing.assert_array_equal(seating.solve(70.0, 50.0, None, 0.25e-3, 0.5).q, first)


def _every_candidate_checked(seating, polar, azimuth, roll, gap, friction):
    """The seat search as first written: every check of every candidate, in the order of the
    candidates (the seat or Unreachable's message)."""
    import cabinet_emulator.seating as module

    direction = opening_direction(polar, azimuth)
    seat, travel = seating.base.geometry["seat"], seating.base.travel + module._PATH_BEYOND
    reason = seating._arm.check(seat, direction, travel)
    if reason:
        return reason
    wrist = seat + seating._arm.offset * direction
    seeds = [seating._arm.elbow_seed(wrist, swivel) for swivel in SWIVELS]
    reason, best = None, None
    for base_roll in module.ROLLS if roll is None else (roll,):
        for turn in (0.0, 90.0, 180.0, 270.0):
            rotation = seat_rotation(direction, base_roll + turn)
            seating.base.place(seat, rotation, gap, friction)
            for seed in seeds:
                q = seating.model.ik(seat, rotation, seed, locked=(0, 1))
                if q is None:
                    continue
                reason = seating._blocked(q, seat, rotation, direction, travel)
                if reason is not None:
                    continue
                margin = seating._path_blocked_in_steps(q, seat, rotation, direction, travel)[1]
                if margin >= module._PATH_MARGIN:
                    return module.Seat(q, rotation, base_roll % 90.0)
                if best is None or margin > best[0]:
                    best = (margin, module.Seat(q, rotation, base_roll % 90.0))
    if best is not None:
        seating.base.place(seat, best[1].rotation, gap, friction)
        return best[1]
    return reason or "no joint solution"


@pytest.mark.parametrize("seat, set_ups", [
    # default seat: quick set-ups, ones where no seat keeps the preferred margin (all 96 candidates
    # tried), a fixed roll
    ((0.65, 0.0, 0.55), [(70, 50, None), (180, 0, None), (20, -30, None), (170, 0, None), (70, 0, None),
                         (175, 40, None), (120, -60, 10.0), (150, 30, 33.0)]),
    # a seat near the table: set-ups that no candidate seats, and why
    ((0.65, 0.0, 0.15), [(120, -60, None), (120, 0, None), (60, 30, None), (100, 90, 0.0)]),
])
def test_the_seat_search_takes_what_checking_every_candidate_takes(seat, set_ups):
    """The search skips the costly checks of candidates that cannot be taken; the seat, the base's
    placement and an unreachable set-up's reason are those of checking everything, to the bit."""
    world = World(RobotModel(), scene="extraction", seat=seat)
    model = RobotModel()
    model.set_tool(cube_tool())
    seating = Seating(model, SlottedBase(world))
    m = world.mj_model
    placed = lambda: [a.copy() for a in (m.body_pos, m.body_quat, m.geom_pos, m.geom_size, m.geom_friction)]
    unreachable = 0
    for polar, azimuth, roll in set_ups:
        expected = _every_candidate_checked(seating, polar, azimuth, roll, 0.25e-3, 0.5)
        expected_placement = placed()
        try:
            got = seating.solve(polar, azimuth, roll, 0.25e-3, 0.5)
        except Unreachable as reason:
            got = str(reason)
            unreachable += 1
        if isinstance(expected, str):
            assert got == expected, (polar, azimuth, roll)
        else:
            assert not isinstance(got, str), (polar, azimuth, roll, got)
            assert got.q.tobytes() == expected.q.tobytes() and got.roll == expected.roll
            np.testing.assert_array_equal(got.rotation, expected.rotation)
        for a, b in zip(placed(), expected_placement):
            np.testing.assert_array_equal(a, b)
    assert unreachable >= (3 if seat[2] < 0.2 else 0)


def test_bad_scene_options_are_refused():
    with pytest.raises(ValueError, match="unknown extraction scene option"):
        World(RobotModel(), scene="extraction", slot_depth=0.1)
    with pytest.raises(ValueError, match="gap"):
        World(RobotModel(), scene="extraction", gap=0.01)
    with pytest.raises(ValueError, match="slot_length"):
        World(RobotModel(), scene="extraction", slot_length=-0.1)


# ------------------------------------------------------------------------------ placing the arm

def test_place_arm_stands_the_arm_still_with_time_at_zero_and_a_fresh_session():
    with Emulator(scene="extraction", tools=[("cube", cube_tool())]) as emulator:
        iiwa = emulator.client(timeout=20.0)
        iiwa.set_tool(0)
        emulator.advance(0.3)
        q = np.radians([10.0, 40.0, -20.0, -80.0, 15.0, 50.0, -30.0])
        emulator.place_arm(q)
        assert emulator.world.time == 0.0
        state = iiwa.state()
        np.testing.assert_allclose(state.joint_position, q, atol=1e-6)     # float32 on the wire
        np.testing.assert_array_equal(state.joint_velocity, 0.0)
        assert not state.has_active_motion
        # a fresh session: no tool any more, so the TCP is the flange
        np.testing.assert_allclose(state.tcp_position, emulator.model.flange_pose(q)[0], atol=1e-5)
        with pytest.raises(ValueError, match="outside the joint limits"):
            emulator.place_arm([0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        with pytest.raises(ValueError, match="7 finite"):
            emulator.place_arm([0.0] * 6)


# ------------------------------------------------------------------------------ braking

def test_a_brake_from_an_acceleration_beyond_the_axes_limits_stops_from_the_velocity():
    """A Cartesian servo's joint posture is differentiated, and its acceleration can exceed what
    any axis does (50 rad/s² against A3's 8.7). The brake then starts from the velocity alone:
    it takes what braking that velocity takes, not seconds of first ramping the acceleration down."""
    limits = JointLimits.from_model(RobotModel())
    qd = np.array([-0.085, 0.046, 0.153, 0.026, -0.041, 0.101, 0.02])
    wild = Brake(JointReference(HOME, qd, np.array([28.3, -14.3, -52.1, -8.7, 13.4, -33.6, -8.2])), limits)
    calm = Brake(JointReference(HOME, qd, np.zeros(7)), limits)
    assert wild.duration == pytest.approx(calm.duration) and wild.duration < 0.15
    np.testing.assert_allclose(wild.sample(wild.duration).q, calm.sample(calm.duration).q)
    assert np.abs(wild.sample(wild.duration).q - HOME).max() < math.radians(1.0)
    # within the limits, the brake still starts from the reference's own acceleration
    feasible = Brake(JointReference(HOME, qd, 0.5 * limits.a_max), limits)
    assert feasible.sample(0.0).qdd == pytest.approx(0.5 * limits.a_max)


# ------------------------------------------------------------------------------ the daemon

def test_the_daemon_starts_the_extraction_scene_with_the_cube_seated(daemon):
    d = daemon("--port", "0", "--scene", "extraction", "--scene-option", "polar=120",
               "--scene-option", "azimuth=-50", "--scene-option", "gap=0.0005")
    assert "the cube is seated; task frame" in d.log()
    with LibIiwa.connect("127.0.0.1", d.port, timeout=10.0) as iiwa:
        iiwa.set_tool(0)                       # the cube is tool 0 without any --tool
        state = iiwa.state()
    position, rotation = seat_pose(polar=120.0, azimuth=-50.0, gap=0.0005)
    np.testing.assert_allclose(state.tcp_position, position, atol=1e-4)


@pytest.mark.parametrize("option, message", [
    ("slot_depth=0.1", "unknown extraction scene option"),
    ("gap=wide", "KEY=NUMBER"),
    ("polar=90", "cannot seat the cube"),              # with azimuth 0: straight at the robot
])
def test_the_daemon_refuses_bad_scene_options(daemon, option, message):
    d = daemon("--port", "0", "--scene", "extraction", "--scene-option", option, start=False)
    assert d.wait(20.0) == 2
    assert message in d.log()


# ------------------------------------------------------------------------------ the in-process link

def test_an_inline_client_is_a_session_like_a_tcp_peer():
    """Frames served in the caller's thread: the same answers, one peer at a time, and closing it
    ends the session (the arm stops)."""
    from libiiwa import CommandRejected, ControlInterface, LinkClosed

    with Emulator() as emulator:
        iiwa = emulator.client(inline=True)
        assert emulator.server.sessions == 1
        assert iiwa.set_control_interface(ControlInterface.SERVO)
        with pytest.raises(CommandRejected) as refusal:
            iiwa.set_tool(3)                             # as over TCP: no tools configured
        assert refusal.value.error == -11 or int(refusal.value.error) < 0
        with pytest.raises(LinkClosed):                   # a TCP peer meanwhile is refused
            other = LibIiwa.connect(*emulator.address, timeout=5.0, connect_timeout=2.0)
            other.state()
        iiwa.command_joint_position(np.radians([20.0, 30.0, 0.0, -90.0, 0.0, 60.0, 0.0]))
        emulator.advance(0.2)
        assert emulator.arm.servo_active
        iiwa.shutdown()
        assert not emulator.arm.servo_active           # the session's end stops the arm
        with pytest.raises(LinkClosed):
            iiwa.state()
        with LibIiwa.connect(*emulator.address, timeout=5.0) as tcp:   # and the next peer is served
            assert tcp.state().is_ready_to_move
