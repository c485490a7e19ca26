"""The emulator's physical plant: the iiwa in MuJoCo, on a scene, under joint torques and pushes.

World loads the same URDF file as `RobotModel` (so the controller's model and the plant agree to
rounding), adds what URDF cannot say (armature, actuators, contact settings, the scene) and
integrates one step per call. It knows nothing about control, trajectories or the protocol.

Timing: after `step`, `q`/`qd`/`time` are the integrated state, while `qdd`,
`external_torque()` and the flange wrench describe the step just taken, i.e. the forces and the
configuration at its start (one step, 1 ms, earlier). That is what a 1 kHz torque-sensing
controller has at hand too.

Sign conventions: forces and torques are the ones the environment exerts *on the robot*.
`external_torque()[i] > 0` means the environment pushes joint i in its positive direction.
"""

from __future__ import annotations

from typing import Callable

import logging

import mujoco
import numpy as np

from cabinet_emulator.model import RobotModel

from . import native
from .native import mj_step
from .jit import jit
from .model.chain import spd_solve

__all__ = ["World", "register_scene", "SCENES", "static_box", "apply_contact_settings", "step_and_sense"]

_log = logging.getLogger("cabinet_emulator.world")

# Contact settings from contact-physics-findings.md: the stiffest time constant that is stable at
# a 1 ms step (0.002 s, critically damped) keeps penetration to ~10 um, and margin 0 because
# margins add up and squeeze tight clearances.
CONTACT_SOLREF = (0.002, 1.0)
CONTACT_MARGIN = 0.0
CONTACT_CONDIM = 3
CONTACT_FRICTION = (0.6, 0.005, 0.0001)  # sliding mu of metal/plastic on a work surface

# Damped pseudo-inverse of the flange Jacobian transpose (m^2 / rad^2 scale of J Jᵀ, whose
# eigenvalues are 0.01 to 10 away from singularities): exact to ~1e-7 relative there, bounded
# near singularities, where a joint-torque-based estimate is poor on a real robot as well.
_WRENCH_DAMPING = 1e-8

# The real wrist cannot strike link_5 with its flange anywhere in A6's ±120°, but the simple
# cylinders of link_5 and link_7 overlap beyond |q6| ≈ 100° (14 % of random configurations).
# Sampling 3000 random configurations shows no other spurious self-contact, so every other
# self-contact is a real collision and is kept.
_SELF_EXCLUDES = [(5, 7)]

_NO_SPEED_LIMIT = np.full(7, np.inf)



def apply_contact_settings(geom) -> None:
    geom.solref = CONTACT_SOLREF
    geom.margin = CONTACT_MARGIN
    geom.condim = CONTACT_CONDIM
    geom.friction = CONTACT_FRICTION


def static_box(spec: mujoco.MjSpec, name: str, center, half_size, rgba=(0.6, 0.6, 0.6, 1.0)):
    """A rigid box fixed to the world, with the standard contact settings."""
    geom = spec.worldbody.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(map(float, center)),
        size=list(map(float, half_size)), rgba=list(rgba),
    )
    apply_contact_settings(geom)
    return geom


# ------------------------------------------------------------------------------------ scenes
SCENES: dict[str, Callable[..., None]] = {}


def register_scene(name: str):
    """Register `builder(spec, **options)` that adds a scene's geometry to an MjSpec."""
    def decorate(builder):
        SCENES[name] = builder
        return builder
    return decorate


@register_scene("none")
def _scene_none(spec: mujoco.MjSpec) -> None:
    pass


@register_scene("table")
def _scene_table(spec: mujoco.MjSpec, *, table_half_size=(0.8, 0.8), table_thickness=0.05) -> None:
    """A table top whose upper surface is the plane z = 0 the base stands on."""
    hx, hy = table_half_size
    static_box(spec, "table", (0.0, 0.0, -table_thickness / 2), (hx, hy, table_thickness / 2),
               rgba=(0.55, 0.45, 0.35, 1.0))
    spec.add_exclude(bodyname1="world", bodyname2="iiwa_link_0")


@register_scene("wall")
def _scene_wall(spec: mujoco.MjSpec, *, wall_center=(0.8, 0.0, 0.4), wall_half_size=(0.05, 0.6, 0.4),
                **table_options) -> None:
    """The table plus a rigid block to press on; by default its face is the plane x = 0.75 m."""
    _scene_table(spec, **table_options)
    static_box(spec, "wall", wall_center, wall_half_size, rgba=(0.5, 0.55, 0.6, 1.0))


def _carried_by(m, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = m.body_parentid[body]
    return False


def _log_mujoco_warning(text: str) -> None:
    _log.warning("MuJoCo: %s", text.strip())


# MuJoCo appends its warnings to MUJOCO_LOG.TXT in the working directory by default; route them to
# logging instead, so that nothing a peer makes the simulation do writes a file.
mujoco.set_mju_user_warning(_log_mujoco_warning)


# ------------------------------------------------------------------------------------- world
@jit
def _flange_wrench(jacobian, start, torque, damping, flange_rotation, out):
    """w = (J·Jᵀ + λ·I)⁻¹·J·τ with J the flange's (6, nv) Jacobian from column ``start`` on (the
    arm's joints), turned into the flange frame (``flange_rotation``: MuJoCo's xmat row), into ``out``."""
    n = torque.shape[0]
    A = np.empty((6, 6))
    b = np.empty(6)
    for r in range(6):
        total = 0.0
        for k in range(n):
            total += jacobian[r, start + k] * torque[k]
        b[r] = total
        for c in range(6):
            total = damping if r == c else 0.0
            for k in range(n):
                total += jacobian[r, start + k] * jacobian[c, start + k]
            A[r, c] = total
    w = spd_solve(A, b)
    R = flange_rotation    # row-major 3×3
    for r in range(3):
        out[r] = R[r] * w[0] + R[3 + r] * w[1] + R[6 + r] * w[2]
        out[3 + r] = R[r] * w[3] + R[3 + r] * w[4] + R[6 + r] * w[5]


@jit
def _saturate(velocity, limit):
    """Clip each joint's speed to its limit, in place."""
    for i in range(velocity.shape[0]):
        velocity[i] = min(max(velocity[i], -limit[i]), limit[i])


@jit
def _sense(contact, push, pushed, start, estimate, gain, may_be_quiet, velocity, speed_limit):
    """After a step: the external torque estimate of the arm's joints (from ``start`` in MuJoCo's
    dofs), contact forces plus pushes, through a first-order low-pass of ``gain`` per step (1: the
    raw value); then the motors' speed saturation (``_saturate``). One compiled call per tick for
    both. A filtered estimate decays forever; below 1e-12 Nm it is zero, and with nothing
    touching the arm (``may_be_quiet``) the world stops updating it: returns whether that is the
    case now."""
    quiet = may_be_quiet
    for i in range(estimate.shape[0]):
        raw = contact[start + i] + push[start + i] if pushed else contact[start + i]
        if gain == 1.0:
            estimate[i] = raw
        else:
            estimate[i] += (raw - estimate[i]) * gain
        quiet = quiet and abs(estimate[i]) <= 1e-12
    if quiet:
        estimate[:] = 0.0
    _saturate(velocity, speed_limit)
    return quiet


@jit
def _sense_contacts(ncon, other_rows, qfrc_constraint, qfrc_contact, qfrc_push, pushed, pushes, start, estimate,
                    gain, velocity, speed_limit, quiet):
    """``_sense`` after a step with ``ncon`` contacts and ``other_rows`` constraint rows that are
    not contacts (equality, friction loss, limits), when the contacts' torque is at hand: none
    (``qfrc_contact`` is zeroed) or all of ``qfrc_constraint`` (Jᵀ·efc_force, every row a contact).
    Nothing touching the arm (no contact, no ``pushes``) and an estimate already decayed to zero
    (``quiet``): only the saturation. Returns (sensed, quiet); not sensed when other rows are
    there, and the caller separates the contacts' share (``World._after_step``)."""
    if ncon == 0:
        if quiet and not pushes:
            _saturate(velocity, speed_limit)
            return True, quiet
        qfrc_contact[:] = 0.0
        return True, _sense(qfrc_contact, qfrc_push, pushed, start, estimate, gain, not pushes, velocity, speed_limit)
    if other_rows == 0:
        return True, _sense(qfrc_constraint, qfrc_push, pushed, start, estimate, gain, False, velocity, speed_limit)
    return False, quiet


@jit
def step_and_sense(step, model, data, counts, qfrc_constraint, qfrc_contact, qfrc_push, start, estimate, gain,
                   velocity, speed_limit, quiet):
    """``World.step_commanded`` from compiled code, for a world without hooks or pushes (the
    arguments: ``World.compiled_stepping()``, then the world's quiet flag): ``native.mj_step``, then
    ``_sense_contacts`` on the counts mjData holds. Returns (sensed, quiet); not sensed when
    constraint rows other than contacts need the Python path (``World.finish_step``)."""
    mj_step(step, model, data)
    return _sense_contacts(counts[0], counts[1] + counts[2] + counts[3], qfrc_constraint, qfrc_contact, qfrc_push,
                           False, False, start, estimate, gain, velocity, speed_limit, quiet)


def _block(indices) -> slice:
    """The robot's contiguous rows of a MuJoCo array (the URDF is loaded first, so it owns the
    leading ones); a slice gives views that need no copy per access."""
    indices = [int(i) for i in indices]
    if indices != list(range(indices[0], indices[0] + len(indices))):
        raise RuntimeError(f"the robot's rows {indices} are not contiguous in the MuJoCo model")
    return slice(indices[0], indices[0] + len(indices))


class World:
    """MuJoCo plant of one arm on a scene. Not thread-safe: one thread owns it.

    `timestep` above 1 ms makes MuJoCo soften the contacts (solref must be >= 2 timesteps).
    `scene_options` go to the scene's builder (see SCENES).
    """

    def __init__(self, model: RobotModel, scene: str = "table", timestep: float = 1e-3,
                 sensor_filter: float = 0.0, **scene_options):
        if scene not in SCENES:
            raise ValueError(f"unknown scene {scene!r}; known: {sorted(SCENES)}")
        self.robot = model
        self.scene = scene
        self.scene_options = dict(scene_options)
        spec = mujoco.MjSpec.from_file(str(model.urdf_path))
        spec.compiler.fusestatic = False  # keep link_0 and the flange as bodies
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        spec.compiler.balanceinertia = False
        spec.option.timestep = timestep
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC

        for geom in spec.geoms:
            apply_contact_settings(geom)
        for joint, armature in zip(model.joint_names, model.armature):
            spec.joint(joint).armature = float(armature)
            # A stiff joint-limit constraint: the published range is where the axis stops, not a
            # soft zone the arm may sink into when something drives it there.
            spec.joint(joint).solref_limit = list(CONTACT_SOLREF)
        for joint, tau in zip(model.joint_names, model.tau_max):
            actuator = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            actuator.set_to_motor()
            actuator.ctrllimited = actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            actuator.ctrlrange = actuator.forcerange = [-float(tau), float(tau)]
        # link_0 is welded to the world, which disables MuJoCo's parent-child contact filter.
        spec.add_exclude(bodyname1="iiwa_link_0", bodyname2="iiwa_link_1")
        for i, j in _SELF_EXCLUDES:
            spec.add_exclude(bodyname1=f"iiwa_link_{i}", bodyname2=f"iiwa_link_{j}")
        # A builder may return a factory of a per-step hook (for contact effects that depend on
        # the state, such as static vs kinetic friction): factory(world) -> hook().
        hook_factory = SCENES[scene](spec, **scene_options)

        self.spec = spec
        self.mj_model = m = spec.compile()
        self.mj_data = mujoco.MjData(m)
        self._scratch = mujoco.MjData(m)  # for kinematics off the simulated state

        joints = [m.joint(name).id for name in model.joint_names]
        self._qadr = _block(m.jnt_qposadr[joints])
        self._dof = _block(m.jnt_dofadr[joints])
        self._act = _block([m.actuator(name).id for name in model.joint_names])
        self._flange = m.body("flange").id
        # Bodies carried by the last joint: where a tool and its sensor would sit.
        link_7 = m.body("iiwa_link_7").id
        self._tool_side = {b for b in range(m.nbody) if _carried_by(m, b, link_7)}
        self._tau_max = model.tau_max.copy()
        self._v_max = model.v_max.copy()
        self._bind_views()

        self._pushes: list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]] = []
        self._pushes_applied = True   # qfrc_applied may hold forces: clear it on the first step
        self._qfrc_push = np.zeros(m.nv)
        self._qfrc_contact = np.zeros(m.nv)
        self._jac = np.zeros((6, m.nv))
        self._contact_force = np.zeros(6)
        # First-order low-pass on the external torque estimate, as a torque-sensing arm's estimate
        # is filtered (0: the raw value of each step).
        if not (np.isfinite(sensor_filter) and sensor_filter >= 0):
            raise ValueError(f"sensor_filter must be a time constant ≥ 0 s, got {sensor_filter!r}")
        self._filter_gain = 1.0 if sensor_filter == 0 else 1.0 - np.exp(-timestep / sensor_filter)
        self._tau_ext = np.zeros(len(joints))
        self._quiet = False
        self._hooks = [hook_factory(self)] if callable(hook_factory) else []
        self._counters = native.counters(m, self.mj_data)
        self.reset(np.zeros(len(joints)))

    def _bind_views(self) -> None:
        # The robot's rows of MuJoCo's state arrays, bound once: MjData keeps its buffers for its
        # lifetime, and a bound view saves the per-tick indexing (the tick is Python, where every
        # numpy call costs a few tenths of a microsecond at these sizes).
        d = self.mj_data
        self._qpos_view = d.qpos[self._qadr]
        self._qvel_view = d.qvel[self._dof]     # writable: the speed saturation clips it
        self._qfrc_constraint = d.qfrc_constraint
        self._xmat = d.xmat
        self.command = d.ctrl[self._act]
        self.position = d.qpos[self._qadr]
        self.velocity = d.qvel[self._dof]
        self.acceleration = d.qacc[self._dof]
        for view in (self.position, self.velocity, self.acceleration):
            view.flags.writeable = False

    # --------------------------------------------------------------------------- state
    #: Live read-only views of q, qd and qdd, for use within a tick (they change with every step).
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    @property
    def time(self) -> float:
        return float(self.mj_data.time)

    @property
    def q(self) -> np.ndarray:
        return self._qpos_view.copy()

    @property
    def qd(self) -> np.ndarray:
        return self.velocity.copy()

    @property
    def qdd(self) -> np.ndarray:
        """Joint acceleration of the last step (rad/s²)."""
        return self.acceleration.copy()

    @property
    def applied_torque(self) -> np.ndarray:
        """Motor torque actually applied in the last step, after clipping (Nm)."""
        return self.mj_data.actuator_force[self._act].copy()

    def reset(self, q, qd=None) -> None:
        """Restart at time 0 in (q, qd) with no motor torque. Pushes are kept."""
        m, d = self.mj_model, self.mj_data
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = q
        d.qvel[self._dof] = 0.0 if qd is None else qd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        self._apply_pushes()
        mujoco.mj_forward(m, d)
        self._after_step(_NO_SPEED_LIMIT)   # a reset sets the velocity it is given
        self._tau_ext = (self._qfrc_contact + self._qfrc_push)[self._dof]   # no filter history

    # --------------------------------------------------------------------------- stepping
    def step(self, tau) -> None:
        """Advance one timestep under joint torques `tau` (Nm), clipped to ±tau_max."""
        self.command[:] = tau     # the actuators' ctrlrange and forcerange clamp it to ±tau_max
        self.step_commanded()

    #: The motors' torque command (Nm, a live view of MuJoCo's controls): a compiled law may write
    #: it directly, then step_commanded() advances under it.
    command: np.ndarray

    def step_commanded(self) -> None:
        """Advance one timestep under the torques in ``command``."""
        m, d = self.mj_model, self.mj_data
        for hook in self._hooks:
            hook()
        if self._pushes or self._pushes_applied:
            # Split step so pushes are mapped with this step's kinematics, not the previous one's.
            mujoco.mj_step1(m, d)
            self._apply_pushes()
            mujoco.mj_step2(m, d)
        else:
            mujoco.mj_step(m, d)    # the same arithmetic as step1 + step2 (bit for bit), one call
        # Then the motors' speed saturation: they cannot drive a joint past its rated speed (the
        # cabinet's safety supervision stops the arm before this last resort is reached).
        self._after_step(self._v_max)

    def _apply_pushes(self) -> None:
        d = self.mj_data
        d.qfrc_applied[:] = 0.0
        for body, force, torque, local_point in self._pushes:
            point = d.xpos[body] if local_point is None else d.xpos[body] + d.xmat[body].reshape(3, 3) @ local_point
            mujoco.mj_applyFT(self.mj_model, d, force, torque, point, body, d.qfrc_applied)
        self._qfrc_push[:] = d.qfrc_applied
        self._pushes_applied = bool(self._pushes)   # once cleared and zeroed, there is nothing to redo

    def _after_step(self, speed_limit: np.ndarray) -> None:
        """Record the external torque estimate, then saturate the joint speeds at ``speed_limit``.
        Only contact rows of the constraint force count: joint-limit (and any friction-loss) rows
        are the robot's own mechanics, not the environment."""
        m, d = self.mj_model, self.mj_data
        ncon, others = d.ncon, d.ne + d.nf + d.nl
        sensed, self._quiet = _sense_contacts(ncon, others, self._qfrc_constraint, self._qfrc_contact, self._qfrc_push,
                                              self._pushes_applied, bool(self._pushes), self._dof.start, self._tau_ext,
                                              self._filter_gain, self._qvel_view, speed_limit, self._quiet)
        if not sensed:
            # Constraint rows come ordered equality, friction loss, limits, contacts.
            force = d.efc_force.copy()
            force[:others] = 0.0
            mujoco.mj_mulJacTVec(m, d, self._qfrc_contact, force)
            self._quiet = _sense(self._qfrc_contact, self._qfrc_push, self._pushes_applied, self._dof.start,
                                 self._tau_ext, self._filter_gain, False, self._qvel_view, speed_limit)

    def compiled_stepping(self):
        """What a compiled loop needs to step this world and sense as ``step_commanded()`` does
        (``step_and_sense``), while it may: no per-step hook and no push to map, and MuJoCo callable
        from compiled code. A tuple (mj_step, the structs, the counts' and the time's views, then
        ``step_and_sense``'s arrays and values), or None."""
        counters = self._counters
        if counters is None or self._hooks or self._pushes or self._pushes_applied:
            return None
        m, d = self.mj_model, self.mj_data
        return (native.step_function(), m._address, d._address, counters.counts, counters.time,
                self._qfrc_constraint, self._qfrc_contact, self._qfrc_push, self._dof.start, self._tau_ext,
                self._filter_gain, self._qvel_view, self._v_max)

    @property
    def quiet(self) -> bool:
        """Nothing touches the arm and its torque estimate has decayed to zero (then a step does
        not update the estimate); a compiled loop that stepped the world sets it as it left it."""
        return self._quiet

    @quiet.setter
    def quiet(self, value: bool) -> None:
        self._quiet = bool(value)

    def finish_step(self) -> None:
        """The sensing and speed saturation that end ``step_commanded()``, for a compiled loop that
        stepped the world but left these to Python (constraint rows other than contacts)."""
        self._after_step(self._v_max)

    # --------------------------------------------------------------------------- pushes
    def push(self, body: str, wrench, point=None) -> None:
        """Apply a persistent wrench (force N, torque Nm; world frame) to a body until cleared.

        `point` is a world point at the time of the call (default: the body's frame origin); it
        is then carried with the body, while the wrench keeps its world direction.
        """
        m = self.mj_model
        body_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if body_id < 0:
            raise KeyError(f"no body named {body!r}")
        wrench = np.array(wrench, dtype=float).reshape(6)
        local = None
        if point is not None:
            s = self._scratch
            s.qpos[:] = self.mj_data.qpos
            mujoco.mj_kinematics(m, s)
            local = s.xmat[body_id].reshape(3, 3).T @ (np.asarray(point, dtype=float) - s.xpos[body_id])
        self._pushes.append((body_id, wrench[:3].copy(), wrench[3:].copy(), local))

    def clear_pushes(self) -> None:
        self._pushes.clear()

    # --------------------------------------------------------------------------- sensing
    def external_torque(self) -> np.ndarray:
        """Joint torques (Nm) exerted on the arm by contacts and pushes in the last step (low-pass
        filtered when the world has a sensor_filter).

        What KUKA's getExternalTorque estimates (measured minus model): joint-limit forces,
        damping and the motor torque are excluded. Positive = pushes the joint positively.
        """
        return self._tau_ext.copy()

    def _to_flange_frame(self, wrench_world: np.ndarray) -> np.ndarray:
        R = self.mj_data.xmat[self._flange].reshape(3, 3)
        return np.concatenate((R.T @ wrench_world[:3], R.T @ wrench_world[3:]))

    def flange_wrench(self) -> np.ndarray:
        """Force (N) and torque (Nm) of the environment on the robot at the flange origin, in
        the flange frame, as a joint-torque-sensing arm estimates it: the wrench w at the flange
        that best explains external_torque() = Jᵀ w (damped least squares)."""
        mujoco.mj_jacBody(self.mj_model, self.mj_data, self._jac[:3], self._jac[3:], self._flange)
        wrench = np.empty(6)
        _flange_wrench(self._jac, self._dof.start, self._tau_ext, _WRENCH_DAMPING, self._xmat[self._flange], wrench)
        return wrench

    def flange_wrench_true(self) -> np.ndarray:
        """The actual resultant of contact and push forces on the tool side (link_7, flange),
        about the flange origin, in the flange frame. Equal to flange_wrench() when every
        external force acts there; forces on other links appear only in the estimate."""
        m, d = self.mj_model, self.mj_data
        origin = d.xpos[self._flange]
        total = np.zeros(6)
        for i in range(d.ncon):
            contact = d.contact[i]
            b1, b2 = m.geom_bodyid[contact.geom[0]], m.geom_bodyid[contact.geom[1]]
            # mj_contactForce gives the force of geom1 on geom2, in the contact frame.
            sign = 1.0 if b2 in self._tool_side else (-1.0 if b1 in self._tool_side else 0.0)
            if sign == 0.0 or (b1 in self._tool_side and b2 in self._tool_side):
                continue
            mujoco.mj_contactForce(m, d, i, self._contact_force)
            frame = contact.frame.reshape(3, 3)
            force = sign * frame.T @ self._contact_force[:3]
            torque = sign * frame.T @ self._contact_force[3:]
            total[:3] += force
            total[3:] += np.cross(contact.pos - origin, force) + torque
        for body, force, torque, local_point in self._pushes:
            if body not in self._tool_side:
                continue
            point = d.xpos[body] if local_point is None else d.xpos[body] + d.xmat[body].reshape(3, 3) @ local_point
            total[:3] += force
            total[3:] += np.cross(point - origin, force) + torque
        return self._to_flange_frame(total)


# The contact scenes that build on the table (the overlay study's slot, the extraction task's
# slotted base) register themselves on import.
from . import scenes as _scenes, slotted_base as _slotted_base  # noqa: E402,F401
