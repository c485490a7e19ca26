"""Contact scenes beyond the table: the slotted base with a peg held by the flange.

The peg-in-slot task of the overlay study: a fixed base with a slot along the robot's Y axis and a
peg that fits it with a small clearance, held rigidly by the flange through a stem that passes a
slit in the slot's top (a T-slot, so the peg cannot leave the slot sideways or upwards, only along
Y). At the home pose the peg sits inside the slot, near its closed-off start, with 0.30 m of slot
ahead of it along +Y.

Tight clearances need stiff contacts: world.apply_contact_settings gives solref (0.002, 1), margin
0 and elliptic cones, so a 0.25 mm gap stays a 0.25 mm gap (penetration of a few µm at rest).
The peg is massless, as a payload whose load data the controller knows.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from .model import HOME, RobotModel
from .world import apply_contact_settings, register_scene, static_box, _scene_table

__all__ = ["SLOT_DEFAULTS", "CONTACT_MODELS", "peg_tool", "slot_geometry"]

SLOT_DEFAULTS = dict(
    gap=0.25e-3,                    # total clearance per axis (m): 0.125 mm each side when centred
    friction=0.6,                   # sliding friction coefficient (plastic/aluminium, dry)
    peg_size=(0.020, 0.100, 0.010),  # slot cross-section (x, z) = peg + gap; peg length along y (m)
    stem_length=0.050,              # flange face to the peg's top face (m)
    slot_length=0.40,               # along y (m)
    wall=0.010,                     # wall thickness (m)
    slit=0.008,                     # width of the top slit the stem passes (m)
    # Contact models beyond rigid Coulomb contact (None/0.002: off). See contact_model_notes.
    grip_stiffness=None,            # 6 values: kx, ky, kz [N/m], krx, kry, krz [Nm/rad] (flange frame; inf = rigid)
    grip_damping=None,              # 6 values [N·s/m, Nm·s/rad]; None: 10 % of critical
    grip_mass=0.1,                  # moving mass of part and fingers on the grip spring (kg)
    static_friction=None,           # μ_s ≥ friction (μ_k); None: no stick-slip
    stribeck_velocity=1e-3,         # sliding speed over which μ falls from μ_s to μ_k (m/s)
    part_time_constant=0.002,       # contact time constant of slot and peg (s); 0.002: rigid
    # How the part sits in the grip (unknown to the controller, whose tool stays nominal): its
    # centre's offset from the nominal TCP along the base's x and z (m), and its tilt about the
    # base's z (yaw, in the XY plane) and x (pitch, in the YZ plane) (rad). It starts in the slot,
    # so offset and tilt must leave the part inside the clearance (checked).
    seat_offset=(0.0, 0.0),
    seat_tilt=(0.0, 0.0),
)


# A 3D-printed (PLA, E ≈ 3.5 GPa, G ≈ 1.3 GPa) part on a 50 mm stem 6 mm thick (x) and 100 mm long
# (y), clamped at the flange: as a cantilever its tip yields along x with 3EI/L³ ≈ 1.5e5 N/m,
# tilts about y with EI/L ≈ 126 Nm/rad and twists about z with GJ/L ≈ 187 Nm/rad; the other axes
# are 100× stiffer and taken as rigid. 30 N of side load then moves the peg 0.2 mm, the scale of
# the slot's 0.125 mm clearance a side: this is what can let a compliant part align itself.
STEM_GRIP = (1.5e5, math.inf, math.inf, math.inf, 126.0, 187.0)

#: Named contact models of the slot, each a set of scene options with its physical reason:
#:   rigid     rigid peg, rigid slot, one Coulomb coefficient μ = 0.6 (dry PLA on PLA/aluminium)
#:   grip      the peg on the compliant stem above (moving mass 60 g: peg and stem)
#:   friction  static μ_s = 0.6 above kinetic μ_k = 0.4 (dry PLA), blended over 1 mm/s (Stribeck)
#:   part      a softer contact: time constant 10 ms, 1.1 MN/m measured (30 N press → 28 µm), the
#:             surface compliance of FDM-printed walls; the rigid setting is 27 MN/m (1.1 µm)
CONTACT_MODELS = {
    "rigid": {},
    "grip": {"grip_stiffness": STEM_GRIP, "grip_mass": 0.06},
    "friction": {"friction": 0.4, "static_friction": 0.6},
    "part": {"part_time_constant": 0.01},
}
CONTACT_MODELS["grip+friction"] = {**CONTACT_MODELS["grip"], **CONTACT_MODELS["friction"]}
CONTACT_MODELS["all"] = {**CONTACT_MODELS["grip+friction"], **CONTACT_MODELS["part"]}


@functools.lru_cache(maxsize=None)
def _home_flange(robot: str = "iiwa14"):
    return RobotModel(robot).flange_pose(HOME)


def slot_geometry(**options) -> dict:
    """The slot scene's dimensions and where the peg starts (world frame), from the options."""
    g = {**SLOT_DEFAULTS, **options}
    px, py, pz = g["peg_size"]
    g["peg_half"] = np.array([px - g["gap"], py, pz - g["gap"]]) / 2.0
    g["peg_offset"] = g["stem_length"] + g["peg_half"][2]    # flange origin → peg centre, along flange z
    if "center" not in g:
        position, rotation = _home_flange()
        g["center"] = position + rotation[:, 2] * g["peg_offset"]
    g["center"] = np.asarray(g["center"], dtype=np.float64)
    # The part's ends reach |offset| + half-length·|tilt| (small angles) off the slot's axis.
    for axis, offset, tilt in zip("xz", g["seat_offset"], g["seat_tilt"]):
        reach = abs(offset) + g["peg_half"][1] * abs(math.sin(tilt))
        if not reach < g["gap"] / 2:
            raise ValueError(f"a part offset {offset * 1e3:g} mm and tilted {tilt * 1e3:g} mrad along {axis} reaches "
                             f"{reach * 1e3:.3f} mm off the slot's axis: more than the {g['gap'] * 5e2:g} mm a side "
                             "the clearance leaves")
    return g


def _seat(g):
    """The part's pose in the carrier's frame (the flange's at the start): (position, quaternion wxyz)."""
    _, rotation = _home_flange()
    dx, dz = (float(v) for v in g["seat_offset"])
    yaw, pitch = (float(v) for v in g["seat_tilt"])
    cz, sz, cx, sx = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    tilt = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx],
                                                                                 [0.0, sx, cx]])
    position = np.array([0.0, 0.0, g["peg_offset"]]) + rotation.T @ np.array([dx, 0.0, dz])
    quaternion = np.zeros(4)
    mujoco.mju_mat2Quat(quaternion, (rotation.T @ tilt @ rotation).ravel())
    return position, quaternion


def peg_tool(**options) -> np.ndarray:
    """The flange → peg-centre transform, to use as the cabinet's tool (TCP at the peg's centre)."""
    transform = np.eye(4)
    transform[2, 3] = slot_geometry(**options)["peg_offset"]
    return transform


@register_scene("slot")
def _scene_slot(spec: mujoco.MjSpec, **options) -> None:
    table_options = {k: options.pop(k) for k in ("table_half_size", "table_thickness") if k in options}
    _scene_table(spec, **table_options)
    g = slot_geometry(**options)
    cx, cy, cz = g["center"]
    half_x = g["peg_size"][0] / 2.0          # cavity half-width (peg + gap)
    half_z = g["peg_size"][2] / 2.0
    wall, length = g["wall"], g["slot_length"]
    # The slot starts 0.05 m behind the peg's rear face and runs along +y.
    y0 = cy - g["peg_half"][1] - 0.05
    ym = y0 + length / 2.0
    rgba = (0.35, 0.4, 0.5, 1.0)
    boxes = {
        "slot_floor": ((cx, ym, cz - half_z - wall / 2), (half_x + wall, length / 2, wall / 2)),
        "slot_left": ((cx - half_x - wall / 2, ym, cz), (wall / 2, length / 2, half_z)),
        "slot_right": ((cx + half_x + wall / 2, ym, cz), (wall / 2, length / 2, half_z)),
        "slot_back": ((cx, y0 - wall / 2, cz), (half_x + wall, wall / 2, half_z + wall)),
    }
    lip = (half_x + wall - g["slit"] / 2) / 2     # each top lip spans from the slit to the outer wall
    for side, sign in (("left", -1), ("right", 1)):
        boxes[f"slot_lip_{side}"] = ((cx + sign * (g["slit"] / 2 + lip), ym, cz + half_z + wall / 2),
                                     (lip, length / 2, wall / 2))
    solref = [float(g["part_time_constant"]), 1.0]
    for name, (center, half) in boxes.items():
        geom = static_box(spec, name, center, half, rgba=rgba)
        geom.friction = [g["friction"], 0.005, 0.0001]
        geom.solref = solref
    carrier = _grip(spec, g)
    position, quaternion = _seat(g)
    peg = carrier.add_geom(name="peg", type=mujoco.mjtGeom.mjGEOM_BOX, pos=position.tolist(), quat=quaternion.tolist(),
                           size=[float(v) for v in g["peg_half"]], rgba=[0.8, 0.5, 0.2, 1.0], mass=0.0)
    apply_contact_settings(peg)
    peg.friction = [g["friction"], 0.005, 0.0001]
    peg.solref = solref
    # The stem only carries the peg: narrower than the slit by a millimetre a side, it never
    # touches the lips within the slot's clearance, so it takes no part in contact.
    stem = carrier.add_geom(name="peg_stem", type=mujoco.mjtGeom.mjGEOM_BOX,
                            pos=[0.0, 0.0, float(g["stem_length"]) / 2], mass=0.0,
                            size=[g["slit"] / 2 - 0.001, float(g["peg_half"][1]), float(g["stem_length"]) / 2])
    stem.contype = stem.conaffinity = 0
    if g["static_friction"] is not None:
        return functools.partial(_stick_slip, friction=float(g["friction"]),
                                 static_friction=float(g["static_friction"]),
                                 stribeck_velocity=float(g["stribeck_velocity"]))
    return None


def _grip(spec, g):
    """The body that carries the peg: the flange itself (a rigid grip) or a body hung from it on a
    6-DOF spring-damper at the flange origin (a compliant grip: gripper fingers and the part's stem)."""
    flange = spec.body("flange")
    if g["grip_stiffness"] is None:
        return flange
    stiffness = np.asarray(g["grip_stiffness"], dtype=np.float64).reshape(6)
    mass = float(g["grip_mass"])
    holder = flange.add_body(name="peg_holder", pos=[0.0, 0.0, 0.0], mass=mass,
                             ipos=[0.0, 0.0, float(g["peg_offset"])],
                             inertia=[mass * 1e-3] * 3, gravcomp=1.0)   # a payload the controller knows
    # Inertia each grip DOF moves: the mass for the slides, about the grip point for the hinges.
    lever = float(g["peg_offset"])
    inertia = np.array([mass] * 3 + [mass * (lever ** 2 + 1e-3)] * 2 + [mass * 1e-3])
    # A joint spring is integrated explicitly, stable only while ω·dt is well below 2. Where the
    # part alone is too light for that, a numerical mass (armature) brings ω·dt down to 0.5: the
    # grip's resonance moves down (still far above the 15 Hz overlays), while its static
    # compliance, which is what lets the peg align in the slot, is unchanged.
    rigid = ~np.isfinite(stiffness)
    spring = np.where(rigid, 0.0, stiffness)
    armature = np.maximum(0.0, 4.0 * spring * float(spec.option.timestep) ** 2 - inertia)
    damping = g["grip_damping"]
    damping = (0.2 * np.sqrt(spring * (inertia + armature)) if damping is None     # 10 % of critical
               else np.asarray(damping, dtype=np.float64).reshape(6))
    slide, hinge = mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE
    for i, name in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        if rigid[i]:
            continue      # an infinitely stiff axis is rigid: no joint (and no stiff spring to integrate)
        holder.add_joint(name=f"grip_{name}", type=slide if i < 3 else hinge, axis=np.eye(3)[i % 3].tolist(),
                         stiffness=float(spring[i]), damping=float(damping[i]), springref=0.0,
                         armature=float(armature[i]))
    return holder


def _stick_slip(world, friction: float, static_friction: float, stribeck_velocity: float):
    """Per-step friction of the peg: μ(v) = μ_k + (μ_s − μ_k)·exp(−(v/v_s)²), v its sliding speed.

    MuJoCo's Coulomb contact has one coefficient; the slot's walls carry μ_k and the peg the
    speed-dependent value, which the contact takes (a pair uses the larger coefficient)."""
    m, d = world.mj_model, world.mj_data
    peg = m.geom("peg").id
    velocity = np.zeros(6)

    def hook() -> None:
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, peg, velocity, 0)
        speed = float(np.linalg.norm(velocity[3:]))
        m.geom_friction[peg, 0] = friction + (static_friction - friction) * np.exp(-(speed / stribeck_velocity) ** 2)

    return hook
