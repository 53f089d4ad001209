"""The analytic steady state of the loop, derived from the geometry (no simulation).

At the steady state the image errors are zero, so the target sits at the desired features:
X_c* = (x_c, y_c, z_c) from the inverse diffeomorphism, and the head-centre-relative vector is
p = X_c* + (0, dy, 0). Writing R(phi, theta)(X_t - X_m) = p with the target's height y, the
lateral offset is l = p_x and the horizontal distance along the heading is
h = sqrt(p_y^2 + p_z^2 - y^2); the tilt is phi = atan2(y, h) - atan2(p_y, p_z).

For a target on a circle (speed s, turn rate omega) the configuration turns rigidly, so
w = omega, w_t = 0, and the unicycle constraint V_t = (v - omega l) f + omega h f_perp gives
v = omega l + sqrt(s^2 - omega^2 h^2): the tracker runs a concentric circle of radius v / omega.
A straight target gives w = 0, v = s; a static one v = w = 0.
"""

import math

from tiltrack.model.kinematics import unicycle_from_wheels
from tiltrack.model.projection import camera_from_features
from tiltrack.params import Scenario

__all__ = ["steady_state"]


def steady_state(scenario: Scenario) -> dict[str, float] | None:
    """The steady-state command and tilt of a scenario, or None where there is none.

    Parameters
    ----------
    scenario : Scenario
        Static, straight-line (level) and circular (diff_drive) targets have a steady state;
        waypoint paths and climbing targets have none.

    Returns
    -------
    dict or None
        ``v`` [m/s], ``w`` [rad/s], ``w_t`` [rad/s], ``tilt`` [rad], ``distance`` (h) [m],
        ``lateral`` (l) [m] and, for a circle, ``radius`` of the tracker's circle [m].
    """
    cam, tgt, ctl = scenario.camera, scenario.target, scenario.controller
    x_c, y_c, z_c = camera_from_features(*ctl.desired, cam.fx, cam.fy, tgt.width)
    p_x, p_y, p_z = float(x_c) + 0.0, float(y_c) + cam.dy, float(z_c)  # + 0.0: no -0.0
    h2 = p_y**2 + p_z**2 - tgt.y**2
    if h2 <= 0:
        return None  # the target is too high to be seen at the desired features
    h = math.sqrt(h2)
    out = {"tilt": math.atan2(tgt.y, h) - math.atan2(p_y, p_z), "distance": h, "lateral": p_x,
           "w_t": 0.0}
    if tgt.motion == "static":
        return out | {"v": 0.0, "w": 0.0}
    if tgt.motion == "constant_velocity":
        vx, vy, vz = tgt.velocity
        if vy != 0.0:
            return None
        return out | {"v": math.hypot(vx, vz), "w": 0.0}
    if tgt.motion == "diff_drive":
        s, omega = unicycle_from_wheels(tgt.wheel_right, tgt.wheel_left, tgt.wheel_base)
        disc = s**2 - (omega * h) ** 2
        if disc < 0:
            return None  # the target turns too tightly to be followed at this distance
        v = omega * p_x + math.sqrt(disc)
        radius = abs(v / omega) if omega != 0 else math.inf
        return out | {"v": v, "w": omega, "radius": radius}
    return None
