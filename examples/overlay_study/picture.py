"""A picture of the study's set-up: the arm at its start pose with the peg in the T-slot.

    python -m examples.overlay_study.picture [FILE]       # default examples/overlay_study_results/slot_scene.png

The slot is drawn see-through (for the picture only) so that the peg inside it shows; rendering
needs an offscreen GL (see iiwa_envs/rendering.py).
"""

from __future__ import annotations

import sys

import iiwa_envs  # noqa: F401  (first: sets MUJOCO_GL before MuJoCo is imported)
import numpy as np

from cabinet_emulator.model import HOME, RobotModel
from cabinet_emulator.scenes import slot_geometry
from cabinet_emulator.world import World
from iiwa_envs.rendering import render_world

DEFAULT = "examples/overlay_study_results/slot_scene.png"


def main(argv=None) -> int:
    path = (argv if argv is not None else sys.argv[1:]) or [DEFAULT]
    world = World(RobotModel(), scene="slot")
    world.reset(HOME)
    m = world.mj_model
    for geom in range(m.ngeom):
        if (m.geom(geom).name or "").startswith("slot_"):
            m.geom_rgba[geom] = [0.35, 0.45, 0.6, 0.4]
    look_at = slot_geometry()["center"] + np.array([0.0, 0.1, 0.1])
    renderer, image = render_world(world, None, 800, 450, look_at, view=(0.8, 200.0, -30.0))
    renderer.close()
    from matplotlib.image import imsave

    imsave(path[0], image)
    print(f"wrote {path[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
