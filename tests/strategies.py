"""Hypothesis strategies for random states of the robot, the camera and the target."""

import math

from hypothesis import strategies as st

finite = {"allow_nan": False, "allow_infinity": False}


def reals(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, **finite)


# A state: robot (z, x, theta), tilt, target (x, y, z), all in a range where the target is in
# front of the camera. Built from a relative position in the camera's neighbourhood.
states = st.fixed_dictionaries({
    "robot_z": reals(-3, 3), "robot_x": reals(-3, 3), "heading": reals(-math.pi, math.pi),
    "tilt": reals(-1.2, 1.2),
    "forward": reals(0.3, 4.0), "left": reals(-1.0, 1.0), "up": reals(-1.0, 1.0),
})
velocities = st.tuples(reals(-1, 1), reals(-1, 1), reals(-1, 1))
commands = st.tuples(reals(-1, 1), reals(-1.5, 1.5), reals(-1.5, 1.5))
cameras = st.fixed_dictionaries({
    "fx": reals(100, 1000), "fy": reals(100, 1000), "width": reals(0.05, 0.5), "dy": reals(-0.2, 0.2),
})


def target_from(state: dict[str, float]) -> tuple[float, float, float]:
    """World position of a target placed ahead of the camera (forward, left, up in its frame)."""
    th, phi = state["heading"], state["tilt"]
    f, lat, u = state["forward"], state["left"], state["up"]
    # Camera axes in the world [x, y, z]: rows of R(phi, theta) (eq. 2).
    left = (math.cos(th), 0.0, -math.sin(th))
    up = (-math.sin(phi) * math.sin(th), math.cos(phi), -math.sin(phi) * math.cos(th))
    axis = (math.cos(phi) * math.sin(th), math.sin(phi), math.cos(phi) * math.cos(th))
    x = state["robot_x"] + f * axis[0] + lat * left[0] + u * up[0]
    y = f * axis[1] + lat * left[1] + u * up[1]
    z = state["robot_z"] + f * axis[2] + lat * left[2] + u * up[2]
    return x, y, z
