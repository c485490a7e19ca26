"""The learned extraction task's scene: a fixed slotted base and a cube held 20 cm from the flange.

The set-up of the thesis' chapter 6 (rl-extraction-task.md): a 2 × 2 cm cube, fixed to the flange by
a 20 cm holder along the flange's Z axis (a tool whose TCP is the cube's centre), sits in a square
slot of a fixed base; the slot's cross-section is the cube's plus a small gap. The base can face any
way: its slot opens along the *opening direction*, and pulling the cube out along it is the task.

Frames. The base frame has its origin at the centre of the slot's floor and its z axis along the
slot, out of the mouth (the opening direction). At the seat, the cube's centre is ``lift`` above the
floor and the TCP frame is the base frame turned half a turn about x: the TCP's z axis points into
the slot, as the holder does. The seat pose (TCP position and rotation in the robot's base frame)
is what a user gives for a real set-up, as its task frame.

Changing in place. Every wall is a static body of its own with a single box geom, so the base's
pose and gap change by moving bodies (``SlottedBase.place``), and friction by rewriting
``geom_friction`` — no model rebuild, and the bounding volumes MuJoCo computed for each body's own
geom stay valid. Walls are sized once for ``max_gap``, so any gap up to it needs no new geometry.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .world import apply_contact_settings, register_scene, _scene_table

__all__ = ["EXTRACTION_DEFAULTS", "WALLS", "SlottedBase", "cube_tool", "extraction_geometry",
           "opening_direction", "seat_rotation", "base_rotation", "seat_pose"]

EXTRACTION_DEFAULTS = dict(
    cube_size=0.020,          # edge of the cube's square cross-section (m)
    cube_length=0.020,        # the cube's length along the slot (m)
    holder_length=0.200,      # flange origin → cube centre, along the flange's z axis (m)
    slot_length=0.100,        # slot depth, floor to mouth (m)
    gap=0.25e-3,              # total clearance per axis: slot cross-section − cube edge (m)
    max_gap=5e-3,             # the largest gap the walls are sized for (m)
    wall=0.010,               # wall and floor thickness (m)
    lift=0.5e-3,              # the seated cube's clearance above the floor (m)
    friction=0.5,             # Coulomb coefficient of cube and slot (static = dynamic)
    seat=(0.65, 0.0, 0.55),   # the seated cube's centre in the robot's base frame (m); see iiwa_envs/README.md
    polar=45.0,               # opening direction, degrees (see opening_direction): up and towards the robot
    azimuth=0.0,
    roll=0.0,                 # turn of the base (and the cube) about the opening direction, degrees
)

#: The base's bodies: (name, which side of the cavity it bounds).
WALLS = ("base_floor", "base_wall_x+", "base_wall_x-", "base_wall_y+", "base_wall_y-")


def extraction_geometry(**options) -> dict:
    """The scene's options with their defaults, checked."""
    unknown = set(options) - set(EXTRACTION_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown extraction scene option(s) {sorted(unknown)}; known: {sorted(EXTRACTION_DEFAULTS)}")
    g = {**EXTRACTION_DEFAULTS, **options}
    positive = ("cube_size", "cube_length", "holder_length", "slot_length", "wall")
    for name in positive:
        if not (math.isfinite(g[name]) and g[name] > 0):
            raise ValueError(f"{name} must be a length > 0 m, got {g[name]!r}")
    if not 0 <= g["gap"] <= g["max_gap"]:
        raise ValueError(f"gap must be in [0, max_gap = {g['max_gap']}] m, got {g['gap']!r}")
    if not 0 <= g["lift"] < g["slot_length"]:
        raise ValueError(f"lift must be in [0, slot_length) m, got {g['lift']!r}")
    if g["holder_length"] <= g["cube_length"] / 2:
        raise ValueError("holder_length must reach beyond the cube's near face")
    g["seat"] = np.asarray(g["seat"], dtype=np.float64).reshape(3)
    return g


def opening_direction(polar_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector the slot opens along, in the robot's base frame.

    Polar angle from +z (0°: the slot opens upwards, 180°: downwards); azimuth about z, measured
    from −x, the direction from the base back towards the robot (0° at polar 90°: the slot opens
    towards the robot; ±90°: sideways along ±y). The thesis' range, polar 0–180° × azimuth −90–90°,
    is then the hemisphere facing the robot, the one it can reach into from the front."""
    theta, phi = math.radians(polar_deg), math.radians(azimuth_deg)
    return np.array([-math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def seat_rotation(direction, roll_deg: float = 0.0) -> np.ndarray:
    """The TCP's rotation at the seat: z into the slot (−direction), x turned by ``roll`` about it.

    The roll is measured from the x axis closest to the base frame's −z (for a horizontal slot: the
    TCP's x axis points down), or to +x when the slot is vertical; the cube and the square slot look
    the same every 90°, so rolls 0–90° give every distinct set-up."""
    z = -np.asarray(direction, dtype=np.float64)
    z = z / np.linalg.norm(z)
    reference = np.array([0.0, 0.0, -1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = reference - reference.dot(z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    x, y = c * x + s * y, c * y - s * x
    return np.column_stack([x, y, z])


def base_rotation(seat_tcp_rotation) -> np.ndarray:
    """The base frame's rotation from the TCP's at the seat (half a turn about the TCP's x)."""
    return np.asarray(seat_tcp_rotation, dtype=np.float64) @ np.diag([1.0, -1.0, -1.0])


def cube_tool(**options) -> np.ndarray:
    """The flange → cube-centre transform, to use as the cabinet's tool (TCP at the cube)."""
    transform = np.eye(4)
    transform[2, 3] = extraction_geometry(**options)["holder_length"]
    return transform


def seat_pose(**options):
    """(position [m], rotation) of the seated cube's TCP for the scene's options: a real cell's task frame."""
    g = extraction_geometry(**options)
    return g["seat"].copy(), seat_rotation(opening_direction(g["polar"], g["azimuth"]), g["roll"])


def _body_poses(g: dict, seat_position, seat_tcp_rotation, gap: float):
    """(position, quaternion) of each base body, in the robot's base frame."""
    rotation = base_rotation(seat_tcp_rotation)
    direction = rotation[:, 2]
    floor = np.asarray(seat_position, dtype=np.float64) - (g["lift"] + g["cube_length"] / 2) * direction
    quaternion = np.zeros(4)
    mujoco.mju_mat2Quat(quaternion, rotation.reshape(-1))
    return [(floor + rotation @ np.asarray(centre), quaternion) for _, centre, _ in _wall_layout(g, gap)]


def _wall_layout(g: dict, gap: float):
    """(name, centre in the base frame, half size) of each base body for a given gap."""
    a = (g["cube_size"] + gap) / 2.0                 # cavity half-width at this gap
    outer = (g["cube_size"] + g["max_gap"]) / 2.0 + g["wall"]   # half-width the walls are sized for
    w, depth = g["wall"], g["slot_length"]
    return (
        ("base_floor", (0.0, 0.0, -w / 2), (outer, outer, w / 2)),
        ("base_wall_x+", (a + w / 2, 0.0, depth / 2), (w / 2, outer, depth / 2)),
        ("base_wall_x-", (-a - w / 2, 0.0, depth / 2), (w / 2, outer, depth / 2)),
        ("base_wall_y+", (0.0, a + w / 2, depth / 2), (outer, w / 2, depth / 2)),
        ("base_wall_y-", (0.0, -a - w / 2, depth / 2), (outer, w / 2, depth / 2)),
    )


def _condim(friction: float) -> int:
    # A frictionless contact is a normal force only: MuJoCo's friction cone with μ = 0 is
    # degenerate (contact-physics-findings.md).
    return 1 if friction == 0 else 3


def _slot_contact(geom, friction: float) -> None:
    apply_contact_settings(geom)
    geom.friction = [float(friction), 0.005, 0.0001]
    geom.condim = _condim(friction)


@register_scene("extraction")
def _scene_extraction(spec: mujoco.MjSpec, **options) -> None:
    table_options = {k: options.pop(k) for k in ("table_half_size", "table_thickness") if k in options}
    _scene_table(spec, **table_options)
    g = extraction_geometry(**options)
    rgba = [0.35, 0.45, 0.6, 0.45]         # see-through, so that a picture shows the cube in its slot
    poses = _body_poses(g, *seat_pose(**options), g["gap"])
    for (name, _, half), (position, quaternion) in zip(_wall_layout(g, g["gap"]), poses):
        body = spec.worldbody.add_body(name=name, pos=position.tolist(), quat=quaternion.tolist())
        geom = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(map(float, half)), rgba=rgba)
        _slot_contact(geom, g["friction"])
    flange = spec.body("flange")
    cube = flange.add_geom(name="cube", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.0, 0.0, float(g["holder_length"])],
                           size=[g["cube_size"] / 2, g["cube_size"] / 2, g["cube_length"] / 2],
                           rgba=[0.8, 0.5, 0.2, 1.0], mass=0.0)    # a payload whose load data the controller knows
    _slot_contact(cube, g["friction"])
    # The holder only carries the cube; thinner than the cube by half a centimetre a side, it
    # reaches walls only once the cube is tilted far beyond any jam, so it takes no part in contact.
    reach = float(g["holder_length"] - g["cube_length"] / 2)
    holder = flange.add_geom(name="cube_holder", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.0, 0.0, reach / 2],
                             size=[g["cube_size"] / 4, g["cube_size"] / 4, reach / 2], mass=0.0,
                             rgba=[0.6, 0.6, 0.6, 1.0])
    holder.contype = holder.conaffinity = 0
    spec.compiler.discardvisual = False     # the holder is a visual geom only: keep it for pictures
    spec.worldbody.add_light(name="overhead", pos=[0.3, 0.0, 2.5], dir=[0.0, 0.0, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             diffuse=[0.6, 0.6, 0.6], specular=[0.2, 0.2, 0.2])
    return None


class SlottedBase:
    """The base of an ``extraction`` world, placed and tuned in place (between simulation steps,
    under the cabinet's lock). ``place`` changes the model only: the next step or ``mj_forward``
    makes the data follow."""

    def __init__(self, world) -> None:
        if world.scene != "extraction":
            raise ValueError(f"a slotted base needs the 'extraction' scene, this world has {world.scene!r}")
        self.world = world
        self.geometry = extraction_geometry(**world.scene_options)
        m = world.mj_model
        self._bodies = [m.body(name).id for name in WALLS]
        self._geoms = [m.geom(name).id for name in WALLS] + [m.geom("cube").id]
        self.place(*seat_pose(**world.scene_options), self.geometry["gap"], self.geometry["friction"])

    @property
    def opening_direction(self) -> np.ndarray:
        return -self.seat_rotation[:, 2]

    @property
    def travel(self) -> float:
        """How far the cube's centre moves from the seat until the cube is clear of the slot (m)."""
        g = self.geometry
        return g["slot_length"] - g["lift"]

    def place(self, seat_position, seat_tcp_rotation, gap: float, friction: float) -> None:
        """Put the base where a cube with its TCP at (seat_position, seat_tcp_rotation) sits seated,
        with ``gap`` [m] of total clearance per axis and Coulomb ``friction`` on every contact of
        the cube and the slot."""
        g = self.geometry
        if not 0 <= gap <= g["max_gap"]:
            raise ValueError(f"gap must be in [0, {g['max_gap']}] m (the walls' sizing), got {gap!r}")
        if not (math.isfinite(friction) and friction >= 0):
            raise ValueError(f"friction must be a coefficient ≥ 0, got {friction!r}")
        m = self.world.mj_model
        for body, (position, quaternion) in zip(self._bodies, _body_poses(g, seat_position, seat_tcp_rotation, gap)):
            m.body_pos[body] = position
            m.body_quat[body] = quaternion
        for geom in self._geoms:
            m.geom_friction[geom, 0] = friction
            m.geom_condim[geom] = _condim(friction)
        self.gap, self.friction = float(gap), float(friction)
        self.seat_position = np.asarray(seat_position, dtype=np.float64).copy()
        self.seat_rotation = np.asarray(seat_tcp_rotation, dtype=np.float64).copy()
