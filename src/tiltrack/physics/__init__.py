"""A physics world for the loop: the robot built from the scenario in MuJoCo (the `physics`
extra), with wheels and a body with mass, motors with a bandwidth and a torque limit, a floor
it can slip on and a tilt servo (`mjcf`), stepped between the loop's compiled phases through
`tiltrack.sim.world.World` (`world`), and its camera rendered offscreen (`camera`).

MuJoCo picks its OpenGL backend when it is first imported, from ``MUJOCO_GL``. Unless it is
set, this package sets it to ``egl`` first: offscreen rendering on Mesa, headless and without a
GPU (``osmesa`` and ``glfw``, for a window, are MuJoCo's others).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
