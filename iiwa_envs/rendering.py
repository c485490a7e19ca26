"""Pictures of a simulated cell with MuJoCo's offscreen renderer.

Headless machines need a GL that works without a display: MuJoCo picks it from ``MUJOCO_GL`` when it
is first imported, so ``iiwa_envs`` and ``cabinet_emulator`` set ``MUJOCO_GL=egl`` (unless it is set
already, or a display is there) before they import MuJoCo. EGL comes from Debian's ``libegl1`` and
``libegl-mesa0`` (software rendering with llvmpipe, no GPU needed); ``MUJOCO_GL=osmesa`` with
``libosmesa6`` works too.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["render_world"]

# The camera looks at the base across its slot, from a little above and from the side away from
# the robot (so that the arm does not hide the slot), with the wrist and the cube's way out in view.
_DISTANCE, _ELEVATION = 0.9, -25.0     # m, degrees
_ROBOT_RGBA = (0.88, 0.88, 0.9, 1.0)      # the iiwa's white


def render_world(world, renderer, width: int, height: int, look_at, across=None, view=None) -> tuple:
    """(renderer, RGB image of shape (height, width, 3)) of the world's current state, looking at
    ``look_at`` across the direction ``across`` (the slot's axis), or from ``view`` = (distance m,
    azimuth, elevation degrees); pass the returned renderer back in to reuse it (creating one
    allocates GL buffers)."""
    m = world.mj_model
    if renderer is None or (renderer.width, renderer.height) != (width, height):
        if renderer is not None:
            renderer.close()
        _dress(m)
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, int(width))
        m.vis.global_.offheight = max(m.vis.global_.offheight, int(height))
        try:
            renderer = mujoco.Renderer(m, height=int(height), width=int(width))
        except Exception as error:
            raise RuntimeError(
                f"MuJoCo cannot render offscreen here ({error}). On a headless Linux machine install "
                "Debian's libegl1 and libegl-mesa0 and set MUJOCO_GL=egl before MuJoCo is first "
                "imported (iiwa_envs does this when it is imported first)") from error
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    look_at = np.asarray(look_at, dtype=np.float64)
    camera.lookat[:] = look_at
    if view is not None:
        camera.distance, camera.azimuth, camera.elevation = view
    else:
        camera.distance, camera.elevation = _DISTANCE, _ELEVATION
        camera.azimuth = _azimuth_across(look_at, np.array([1.0, 0.0, 0.0]) if across is None else np.asarray(across))
    renderer.update_scene(world.mj_data, camera=camera)
    return renderer, renderer.render().copy()


def _azimuth_across(look_at, axis) -> float:
    """The camera's azimuth (degrees) for a horizontal view perpendicular to ``axis``, taken from
    the side farther from the robot's base."""
    view = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(view) < 1e-6:          # a vertical axis: any horizontal view is across it
        view = np.array([0.0, 1.0, 0.0])
    view /= np.linalg.norm(view)
    camera_side = max((view, -view), key=lambda v: float(np.linalg.norm((look_at - _DISTANCE * v)[:2])))
    return float(np.degrees(np.arctan2(camera_side[1], camera_side[0])))


def _dress(m) -> None:
    """Colours and light for pictures only (no geom's contact or mass depends on them)."""
    for geom in range(m.ngeom):
        if m.body(m.geom_bodyid[geom]).name.startswith("iiwa_link_"):
            m.geom_rgba[geom] = _ROBOT_RGBA
    m.vis.headlight.ambient[:] = 0.35
    m.vis.headlight.diffuse[:] = 0.5
