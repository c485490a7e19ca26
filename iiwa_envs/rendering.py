"""Pictures of a simulated cell with MuJoCo's offscreen renderer.

Headless machines need a GL that works without a display: MuJoCo picks it from ``MUJOCO_GL`` when it
is first imported, so ``iiwa_envs`` sets ``MUJOCO_GL=egl`` (unless it is set already, or a display
is there) before anything imports MuJoCo. EGL comes from Debian's ``libegl1`` and
``libegl-mesa0`` (software rendering with llvmpipe, no GPU needed); ``MUJOCO_GL=osmesa`` with
``libosmesa6`` works too.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["render_world"]

# A view from the front left of the robot, above the base, that keeps the arm and the slot in frame.
_CAMERA = dict(distance=1.9, azimuth=150.0, elevation=-22.0)


def render_world(world, renderer, width: int, height: int, look_at) -> tuple:
    """(renderer, RGB image of shape (height, width, 3)) of the world's current state; pass the
    returned renderer back in to reuse it (creating one allocates GL buffers)."""
    m = world.mj_model
    if renderer is None or (renderer.width, renderer.height) != (width, height):
        if renderer is not None:
            renderer.close()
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
    camera.lookat[:] = np.asarray(look_at, dtype=np.float64) + np.array([-0.25, 0.0, -0.1])
    camera.distance, camera.azimuth, camera.elevation = _CAMERA["distance"], _CAMERA["azimuth"], _CAMERA["elevation"]
    renderer.update_scene(world.mj_data, camera=camera)
    return renderer, renderer.render().copy()
