"""RobotModel against the published iiwa tables (reference B.1, B.2) and against itself."""

import numpy as np
import pinocchio as pin
import pytest

from cabinet_emulator.model import RobotModel
from cabinet_emulator.model import chain

# Table B.2: standard DH, theta_i = q_i, a_i = 0.
DH_ALPHA = np.array([-1, 1, 1, -1, -1, 1, 0]) * np.pi / 2
DH_D = {
    "iiwa14": np.array([0.36, 0, 0.42, 0, 0.40, 0, 0.126]),
    "iiwa7": np.array([0.34, 0, 0.40, 0, 0.40, 0, 0.126]),
}
FLANGE_HEIGHT = {"iiwa14": 1.306, "iiwa7": 1.266}
ROBOTS = ["iiwa14", "iiwa7"]


def dh_flange(q, d):
    T = np.eye(4)
    for theta, di, alpha in zip(q, d, DH_ALPHA):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        T = T @ np.array([[ct, -st * ca, st * sa, 0.0],
                          [st, ct * ca, -ct * sa, 0.0],
                          [0.0, sa, ca, di],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return RobotModel(request.param)


def random_q(robot, rng, n, shrink=1.0):
    return rng.uniform(shrink * robot.q_min, shrink * robot.q_max, size=(n, 7))


def test_flange_at_zero_is_on_the_base_axis_with_identity_rotation(robot):
    p, R = robot.flange_pose(np.zeros(7))
    np.testing.assert_allclose(p, [0, 0, FLANGE_HEIGHT[robot.name]], atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)


def test_limits_match_table_b1():
    deg = np.deg2rad
    m14, m7 = RobotModel("iiwa14"), RobotModel("iiwa7")
    for m in (m14, m7):
        assert m.joint_names == tuple(f"iiwa_joint_{i}" for i in range(1, 8))
        np.testing.assert_allclose(m.q_max, deg([170, 120, 170, 120, 170, 120, 175]), rtol=1e-12)
        np.testing.assert_allclose(m.q_min, -m.q_max)
        for a in (m.q_min, m.q_max, m.v_max, m.tau_max, m.a_max, m.j_max):
            assert a.shape == (7,) and a.dtype == np.float64
        assert np.all(m.j_max > m.a_max)
    np.testing.assert_allclose(m14.v_max, deg([85, 85, 100, 75, 130, 135, 135]), rtol=1e-12)
    np.testing.assert_allclose(m7.v_max, deg([98, 98, 100, 130, 140, 180, 180]), rtol=1e-12)
    np.testing.assert_allclose(m14.tau_max, [320, 320, 176, 176, 110, 40, 40])
    np.testing.assert_allclose(m7.tau_max, [176, 176, 110, 110, 110, 40, 40])
    np.testing.assert_allclose(m14.a_max, [8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72])


def test_total_mass_matches_the_chosen_tables():
    # iiwa14: drake variant incl. its 5 kg base; iiwa7: lbr_stack, normalised to 23.9 kg.
    for name, mass in (("iiwa14", 30.61), ("iiwa7", 23.9)):
        model = RobotModel(name).pin_model
        assert sum(inertia.mass for inertia in model.inertias) == pytest.approx(mass, abs=1e-5)


def test_fk_matches_published_dh_table(robot):
    rng = np.random.default_rng(1)
    for q in random_q(robot, rng, 200):
        p, R = robot.flange_pose(q)
        T = dh_flange(q, DH_D[robot.name])
        np.testing.assert_allclose(p, T[:3, 3], atol=1e-9)
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-9)


def make_tool():
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(0.3, -0.2, 0.5)
    T[:3, 3] = [0.02, -0.03, 0.15]
    return T


def test_tool_offset_composes_with_the_flange():
    m = RobotModel()
    T = make_tool()
    m.set_tool(T)
    q = np.array([0.4, -0.7, 0.3, 1.1, -0.5, 0.8, 1.9])
    pf, Rf = m.flange_pose(q)
    p, R = m.tcp_pose(q)
    np.testing.assert_allclose(p, pf + Rf @ T[:3, 3], atol=1e-14)
    np.testing.assert_allclose(R, Rf @ T[:3, :3], atol=1e-14)
    np.testing.assert_array_equal(m.T_flange_tcp, T)
    m.set_tool(None)
    np.testing.assert_allclose(m.tcp_pose(q)[0], pf, atol=1e-15)
    with pytest.raises(ValueError):
        m.set_tool(np.eye(3))
    with pytest.raises(ValueError):
        m.set_tool(np.diag([1.0, 1.0, -1.0, 1.0]))


def test_jacobian_matches_finite_differences():
    m = RobotModel()
    m.set_tool(make_tool())
    rng = np.random.default_rng(2)
    h = 1e-6  # central differences: truncation ~h^2, rounding ~1e-16/h, both far below 1e-7
    for q in random_q(m, rng, 20):
        J = m.jacobian(q)
        assert J.shape == (6, 7)
        p0, R0 = m.tcp_pose(q)
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            (pp, Rp), (pm, Rm) = m.tcp_pose(q + dq), m.tcp_pose(q - dq)
            np.testing.assert_allclose(J[:3, i], (pp - pm) / (2 * h), atol=1e-7)
            omega = (pin.log3(Rp @ R0.T) - pin.log3(Rm @ R0.T)) / (2 * h)
            np.testing.assert_allclose(J[3:, i], omega, atol=1e-7)


def test_dynamics_are_mutually_consistent():
    m = RobotModel()
    rng = np.random.default_rng(3)
    for q in random_q(m, rng, 20):
        v, a = rng.normal(size=7), rng.normal(size=7)
        M = m.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        assert np.all(np.diag(M) >= m.armature)
        np.testing.assert_allclose(m.rnea(q, np.zeros(7), np.zeros(7)), m.gravity(q), atol=1e-12)
        np.testing.assert_allclose(m.rnea(q, v, a), M @ a + m.nonlinear_effects(q, v), atol=1e-10)


@pytest.mark.parametrize("robot", ["iiwa14", "iiwa7"])
def test_the_compiled_chain_agrees_with_pinocchio(robot):
    # The torque laws and IK run on model/chain.py's compiled kinematics and dynamics, built from
    # the Pinocchio model: they must be the same model to rounding (the iiwa 7's URDF turns
    # joints about y and −y, which the chain re-expresses as z axes).
    m = RobotModel(robot)
    m.set_tool(make_tool())
    rng = np.random.default_rng(5)
    for q in random_q(m, rng, 20):
        v, a = rng.normal(size=7), rng.normal(size=7)
        local, rotations, origins = np.empty((7, 3, 3)), np.empty((8, 3, 3)), np.empty((8, 3))
        chain.local_rotations(m.chain, q, local)
        chain.forward(m.chain, m.tool, local, rotations, origins)
        p, R = m.tcp_pose(q)
        np.testing.assert_allclose(origins[-1], p, atol=1e-14)
        np.testing.assert_allclose(rotations[-1], R, atol=1e-14)
        J = np.empty((6, 7))
        chain.jacobian(rotations, origins, J)
        np.testing.assert_allclose(J, m.jacobian(q), atol=1e-14)
        # Torques of up to ~300 Nm: 1e-10 Nm is rounding.
        tau = np.empty(7)
        chain.rnea(m.chain, local, v, a, tau, np.empty((7, 6)))
        np.testing.assert_allclose(tau, m.rnea(q, v, a), atol=1e-10)
        M, inverse = np.empty((7, 7)), np.empty((7, 7))
        chain.mass_matrix(m.chain, rotations, origins, M, np.empty((3, 7)))
        np.testing.assert_array_equal(M, M.T)
        np.testing.assert_allclose(M, m.mass_matrix(q), atol=1e-12)
        chain.spd_inverse(M, inverse, np.empty((2, 7, 7)))
        np.testing.assert_array_equal(inverse, inverse.T)
        np.testing.assert_allclose(inverse @ M, np.eye(7), atol=1e-9)
        np.testing.assert_allclose(chain.spd_solve(M, a), np.linalg.solve(M, a), atol=1e-9)
        motion = pin.SE3(pin.exp3(rng.normal(size=3) * rng.choice([1e-6, 1e-3, 1.0, 3.0])), rng.normal(size=3))
        np.testing.assert_allclose(chain.log6(motion.rotation, motion.translation), pin.log6(motion).vector,
                                   atol=1e-12)


def test_log3_is_exact_near_the_half_turn_and_the_identity():
    rng = np.random.default_rng(6)
    for angle in (0.0, 1e-12, 1e-6, 1.0, np.pi - 1e-6, np.pi - 1e-12, np.pi):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        out = np.array(chain.log3(pin.exp3(angle * axis)))
        # The half turn has two rotation vectors, ±π·axis.
        assert min(np.abs(out - angle * axis).max(), np.abs(out + angle * axis).max()) <= 1e-9


def test_hot_calls_return_independent_arrays():
    m = RobotModel()
    g1 = m.gravity(np.zeros(7))
    m.gravity(np.full(7, 0.5))
    np.testing.assert_allclose(g1, m.gravity(np.zeros(7)))


def test_the_servo_ik_jacobian_is_pinocchios_to_the_bit():
    """The Cartesian servo's posture IK computes q̇ = J⁺·twist in compiled code with the TCP
    Jacobian of ``forward_as_pinocchio``, which follows Pinocchio's order of operations so that
    the runs stay what they were when Pinocchio computed it: every frame and the Jacobian equal
    to the last bit (the iiwa 14, with and without a tool, over the whole joint range)."""
    m = RobotModel("iiwa14")
    data = m.pin_model.createData()
    rotations, origins, J = np.empty((8, 3, 3)), np.empty((8, 3)), np.empty((6, 7))
    rng = np.random.default_rng(11)
    for tool in (None, make_tool()):
        m.set_tool(tool)
        for q in random_q(m, rng, 3000):
            chain.forward_as_pinocchio(m.chain, m.tool, q, rotations, origins)
            chain.jacobian(rotations, origins, J)
            pin.forwardKinematics(m.pin_model, data, q)
            for i in range(7):
                assert np.array_equal(rotations[i], data.oMi[i + 1].rotation), (q, i)
                assert np.array_equal(origins[i], data.oMi[i + 1].translation), (q, i)
            p, R = m.tcp_pose(q)
            assert np.array_equal(origins[7], p) and np.array_equal(rotations[7], R), q
            assert np.array_equal(J, m.jacobian(q)), q
    # The laws' own order differs in the last bits (the same frames to rounding, as tested above):
    # what this test pins down is not true of any order.
    local, other = np.empty((7, 3, 3)), np.empty((8, 3, 3))
    differ = 0
    for q in random_q(m, rng, 200):
        chain.forward_as_pinocchio(m.chain, m.tool, q, rotations, origins)
        chain.local_rotations(m.chain, q, local)
        chain.forward(m.chain, m.tool, local, other, np.empty((8, 3)))
        differ += not np.array_equal(rotations, other)
    assert differ > 100


def test_ik_round_trips_reachable_poses():
    m = RobotModel()
    m.set_tool(make_tool())
    rng = np.random.default_rng(4)
    for q in random_q(m, rng, 100, shrink=0.9):
        p, R = m.tcp_pose(q)
        seed = q + rng.normal(0.0, 0.1, 7)
        sol = m.ik(p, R, seed)
        assert sol is not None
        assert m.within_limits(sol)
        p2, R2 = m.tcp_pose(sol)
        assert np.linalg.norm(p2 - p) <= 1e-6
        assert np.linalg.norm(pin.log3(R2 @ R.T)) <= 1e-6


def test_ik_from_the_previous_tick_takes_one_or_two_iterations():
    # A Cartesian path at 1 m/s moves the target 1 mm per 1 ms tick.
    m = RobotModel()
    q = np.array([0.1, 0.6, -0.1, -1.2, 0.2, 1.0, 0.3])
    p, R = m.tcp_pose(q)
    for k in range(1, 200):
        q = m.ik(p + [0.0, 1e-3 * k, -0.5e-3 * k], R, q, position_tolerance=1e-7)
        assert q is not None and m.last_ik_iterations <= 2


def _a_line():
    """(model with a tool, start joints, the TCP pose there, a direction to follow from it)."""
    m = RobotModel()
    m.set_tool(make_tool())
    q0 = np.array([0.1, 0.6, -0.1, -1.2, 0.2, 1.0, 0.3])
    p, R = m.tcp_pose(q0)
    return m, q0, p, R, np.array([0.0, 0.6, -0.8])


def test_ik_along_a_line_follows_it_to_its_end_or_says_where_it_stops():
    m, q0, p, R, direction = _a_line()
    q, reached, margin = m.ik_along_line(p, direction, 0.1, R, q0, step=0.002)
    assert reached == 0.1
    p_end, R_end = m.tcp_pose(q)
    assert np.linalg.norm(p_end - (p + 0.1 * direction)) <= 1e-8
    assert np.linalg.norm(pin.log3(R_end @ R.T)) <= 1e-8
    # The margin is the closest any joint comes to a limit over the steps, as stepping it here says.
    previous, current, closest = q0, q0, np.inf
    for k in range(1, 51):
        previous, current = current, m.ik(p + 0.1 * k / 50 * direction, R, 2 * current - previous,
                                          position_tolerance=1e-8, rotation_tolerance=1e-8)
        closest = min(closest, (current - m.q_min).min(), (m.q_max - current).min())
    assert 0.0 < margin == pytest.approx(closest, abs=1e-6)
    # Straight away from the base, 2 m: it stops short, near the stretched arm (A4 within a few
    # degrees of straight; here 0.14 m on, 0.92 m from the base origin), at a pose on the line.
    out = p / np.linalg.norm(p)
    q, reached, _ = m.ik_along_line(p, out, 2.0, R, q0, step=0.002)
    assert 0.05 < reached < 0.5
    assert abs(q[3]) < np.radians(15.0)
    assert np.linalg.norm(m.tcp_pose(q)[0] - (p + reached * out)) <= 1e-8


def test_ik_along_a_line_gives_up_once_its_margin_is_no_better_than_asked():
    m, q0, p, R, direction = _a_line()
    q_full, reached, margin = m.ik_along_line(p, direction, 0.1, R, q0, step=0.002)
    same = m.ik_along_line(p, direction, 0.1, R, q0, step=0.002, give_up=margin - 1e-9)
    assert same[1] == reached and same[2] == margin and same[0].tobytes() == q_full.tobytes()
    # Asked for more than the whole line keeps, it stops at the first step whose margin is no better.
    q, stopped, low = m.ik_along_line(p, direction, 0.1, R, q0, step=0.002, give_up=margin + 0.05)
    assert 0 < stopped < reached and low <= margin + 0.05
    steps = round(stopped / 0.002)
    q_part, _, low_part = m.ik_along_line(p, direction, stopped, R, q0, step=0.002)
    # the same steps (their targets rounded differently: s·k/K instead of 0.1·k/50)
    np.testing.assert_allclose(q, q_part, atol=1e-9)
    assert low == pytest.approx(low_part, abs=1e-9)
    if steps > 1:
        assert m.ik_along_line(p, direction, stopped - 0.002, R, q0, step=0.002)[2] > margin + 0.05


def test_ik_reports_unreachable_poses():
    m = RobotModel()
    assert m.ik(np.array([2.0, 0.0, 0.5]), np.eye(3), np.zeros(7), max_iterations=50) is None


def test_within_limits():
    m = RobotModel()
    assert m.within_limits(np.zeros(7))
    assert m.within_limits(m.q_max)
    q = np.zeros(7)
    q[3] = m.q_max[3] + 1e-6
    assert not m.within_limits(q)
    q[3] = np.nan
    assert not m.within_limits(q)
    assert not m.within_limits(np.zeros(6))   # a wrong length is not "within"


def test_unknown_robot_is_refused():
    with pytest.raises(ValueError):
        RobotModel("iiwa99")
