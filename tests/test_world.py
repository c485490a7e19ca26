"""The MuJoCo plant against the Pinocchio model, and its contact/push sensing."""

import mujoco
import numpy as np
import pytest

from cabinet_emulator import world as world_module
from cabinet_emulator.model import RobotModel
from cabinet_emulator.world import World, register_scene, static_box

Q_BENT = np.array([0.3, 0.5, -0.2, -1.2, 0.4, 1.0, 0.2])
R_FLANGE_DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def robot():
    return RobotModel()


@pytest.fixture(scope="module")
def bare(robot):
    return World(robot, scene="none")


@pytest.fixture(scope="module")
def table(robot):
    return World(robot)


@pytest.mark.parametrize("name", ["iiwa14", "iiwa7"])
def test_pinocchio_and_mujoco_agree_on_kinematics_and_dynamics(name):
    robot = RobotModel(name)
    world = World(robot, scene="none")
    m = world.mj_model
    d = mujoco.MjData(m)
    flange = m.body("flange").id
    M = np.zeros((m.nv, m.nv))
    rng = np.random.default_rng(10)
    worst = np.zeros(5)
    for _ in range(200):
        q, v = rng.uniform(robot.q_min, robot.q_max), rng.normal(size=7)
        d.qpos[:], d.qvel[:] = q, 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        p, R = robot.flange_pose(q)
        worst = np.maximum(worst, [
            np.abs(d.xpos[flange] - p).max(),
            np.abs(d.xmat[flange].reshape(3, 3) - R).max(),
            np.abs(M - robot.mass_matrix(q)).max(),
            np.abs(d.qfrc_bias - robot.gravity(q)).max(),
            0.0,
        ])
        d.qvel[:] = v
        mujoco.mj_forward(m, d)
        worst[4] = max(worst[4], np.abs(d.qfrc_bias - robot.nonlinear_effects(q, v)).max())
    assert np.all(worst < 1e-9), worst


def test_plant_settings(robot, table):
    m = table.mj_model
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.timestep == 1e-3
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], robot.tau_max)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 0], -robot.tau_max)
    np.testing.assert_allclose(m.dof_armature, robot.armature)
    np.testing.assert_allclose(m.geom_solref, np.tile([0.002, 1.0], (m.ngeom, 1)))
    np.testing.assert_array_equal(m.geom_margin, 0.0)
    assert 0 < m.dof_damping.max() <= 0.5


def test_table_top_is_the_base_plane(table):
    m, d = table.mj_model, table.mj_data
    top = m.geom("table").pos[2] + m.geom("table").size[2]
    assert top == pytest.approx(0.0, abs=1e-15)
    table.reset(np.zeros(7))
    np.testing.assert_array_equal(d.xpos[m.body("iiwa_link_0").id], 0.0)
    assert d.ncon == 0  # base-on-table and base-link_1 contacts are excluded, not touching


def test_table_catches_an_unpowered_arm(robot, table):
    table.reset(np.array([0.0, 1.0, 0.0, 0.3, 0.0, 0.0, 0.0]))
    for _ in range(1500):
        table.step(np.zeros(7))
    d = table.mj_data
    assert d.ncon > 0
    # It lies on the table instead of sinking through it (the cylinders may still roll).
    assert d.contact.dist.min() > -1e-3
    assert d.xpos[2:, 2].min() > 0.0  # every moving link stays above the top


def test_gravity_compensated_robot_stays_put(robot, bare):
    bare.clear_pushes()
    bare.reset(Q_BENT)
    for _ in range(1000):
        bare.step(robot.gravity(bare.q))
    assert bare.time == pytest.approx(1.0)
    np.testing.assert_allclose(bare.q, Q_BENT, atol=1e-9)
    np.testing.assert_allclose(bare.qd, 0.0, atol=1e-9)
    np.testing.assert_array_equal(bare.external_torque(), 0.0)
    np.testing.assert_array_equal(bare.flange_wrench(), 0.0)


def test_push_at_flange_is_seen_as_jacobian_transpose_torque(robot, bare):
    bare.clear_pushes()
    bare.reset(Q_BENT)
    F = np.array([3.0, -5.0, 7.0, 0.5, -0.2, 0.1])
    bare.push("flange", F)
    q_start = bare.q
    bare.step(robot.gravity(q_start))
    np.testing.assert_allclose(bare.external_torque(), robot.jacobian(q_start).T @ F, atol=1e-6)
    R = robot.flange_pose(q_start)[1]
    in_flange = np.concatenate((R.T @ F[:3], R.T @ F[3:]))
    np.testing.assert_allclose(bare.flange_wrench_true(), in_flange, atol=1e-9)
    # damped pseudo-inverse: relative error ~ damping / smallest eigenvalue of J Jᵀ
    np.testing.assert_allclose(bare.flange_wrench(), in_flange, atol=1e-4)
    assert np.linalg.norm(bare.qdd) > 0  # the push accelerates the arm
    bare.clear_pushes()
    bare.step(robot.gravity(bare.q))
    np.testing.assert_array_equal(bare.external_torque(), 0.0)


def test_push_at_a_point_acts_there(robot, bare):
    bare.clear_pushes()
    bare.reset(Q_BENT)
    offset = np.eye(4)
    offset[:3, 3] = [0.0, 0.05, 0.1]
    tool = RobotModel()
    tool.set_tool(offset)
    point = tool.tcp_pose(Q_BENT)[0]
    F = np.array([0.0, 4.0, 10.0, 0.0, 0.0, 0.0])
    bare.push("flange", F, point=point)
    bare.step(robot.gravity(Q_BENT))
    np.testing.assert_allclose(bare.external_torque(), tool.jacobian(Q_BENT).T @ F, atol=1e-6)
    bare.clear_pushes()


def test_push_on_the_elbow_is_not_felt_by_distal_joints(robot, bare):
    bare.clear_pushes()
    bare.reset(Q_BENT)
    bare.push("iiwa_link_4", [10.0, -20.0, 5.0, 0.0, 0.0, 0.0])
    bare.step(robot.gravity(Q_BENT))
    tau = bare.external_torque()
    assert np.abs(tau[:4]).max() > 1.0
    np.testing.assert_allclose(tau[4:], 0.0, atol=1e-12)
    np.testing.assert_array_equal(bare.flange_wrench_true(), 0.0)
    bare.clear_pushes()
    with pytest.raises(KeyError):
        bare.push("no_such_link", np.zeros(6))


def test_joint_limit_forces_are_not_external(robot, bare):
    bare.clear_pushes()
    q = np.zeros(7)
    q[3] = robot.q_max[3] - 1e-3
    bare.reset(q)
    for _ in range(100):
        bare.step(robot.gravity(bare.q) + np.array([0, 0, 0, 20.0, 0, 0, 0]))
    d = bare.mj_data
    assert np.any(d.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)
    assert np.abs(d.qfrc_constraint[3]) > 10.0
    np.testing.assert_array_equal(bare.external_torque(), 0.0)


def test_torques_are_clipped_to_the_joint_maxima(robot, bare):
    bare.reset(np.zeros(7))
    bare.step(np.full(7, 1e4))
    np.testing.assert_allclose(bare.applied_torque, robot.tau_max)
    bare.reset(np.zeros(7))
    bare.step(np.full(7, -1e4))
    np.testing.assert_allclose(bare.applied_torque, -robot.tau_max)


def press(robot, world, q_contact, force, steps=800):
    """Hold q_contact with a stiff joint PD and add Jᵀ·force at the flange."""
    for _ in range(steps):
        q, qd = world.q, world.qd
        world.step(robot.gravity(q) + robot.jacobian(q).T @ force + 400.0 * (q_contact - q) - 40.0 * qd)


def test_tool_pressing_on_the_table_feels_an_upward_force(robot, table):
    q_contact = robot.ik(np.array([0.55, 0.0, 0.0]), R_FLANGE_DOWN, np.array([0, 0.6, 0, -1.3, 0, 1.2, 0]))
    assert q_contact is not None
    table.reset(q_contact)
    press(robot, table, q_contact, np.array([0, 0, -20.0, 0, 0, 0]))
    R = robot.flange_pose(table.q)[1]
    est, true = table.flange_wrench(), table.flange_wrench_true()
    # Static equilibrium: the table returns the commanded 20 N; the PD and friction take <1 %.
    assert R @ est[:3] == pytest.approx([0, 0, 20.0], abs=0.2)
    np.testing.assert_allclose(est, true, atol=1e-4)  # all contact is on the flange face
    assert robot.flange_pose(table.q)[0][2] > -1e-4  # and it barely penetrates


def test_wall_scene_pushes_back(robot):
    world = World(robot, scene="wall", wall_center=(0.75, 0.0, 0.4), wall_half_size=(0.05, 0.5, 0.4))
    assert world.mj_model.geom("wall").pos[0] == pytest.approx(0.75)
    R_forward = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # flange z along +x
    q_contact = robot.ik(np.array([0.7, 0.0, 0.5]), R_forward, np.array([0, 0.8, 0, -1.0, 0, -0.3, 0]))
    assert q_contact is not None
    world.reset(q_contact)
    press(robot, world, q_contact, np.array([15.0, 0, 0, 0, 0, 0]))
    R = robot.flange_pose(world.q)[1]
    assert R @ world.flange_wrench()[:3] == pytest.approx([-15.0, 0, 0], abs=0.2)


def test_scenes_can_be_added_by_name(robot):
    @register_scene("test_pillar")
    def pillar(spec, *, height=0.3):
        static_box(spec, "pillar", (0.5, 0.0, height / 2), (0.05, 0.05, height / 2))

    try:
        world = World(robot, scene="test_pillar", height=0.4)
        assert world.mj_model.geom("pillar").size[2] == pytest.approx(0.2)
    finally:
        del world_module.SCENES["test_pillar"]
    with pytest.raises(ValueError):
        World(robot, scene="test_pillar")


def test_reset_sets_state_and_time(robot, bare):
    bare.step(np.zeros(7))
    qd = np.linspace(-0.1, 0.1, 7)
    bare.reset(Q_BENT, qd)
    assert bare.time == 0.0
    np.testing.assert_array_equal(bare.q, Q_BENT)
    np.testing.assert_array_equal(bare.qd, qd)
    q = bare.q
    q[0] = 99.0
    assert bare.q[0] == Q_BENT[0]  # properties are copies
