"""The controller's own command limits, compiled: what it publishes, a robot can carry out.

One command of one trial at a time (numba), with a `LIMIT_PARAMS` record. The limits of the
drive and the tilt joint are applied in the controller to every command whatever the mode (the
law, the fallback, the stop ramp, the search), so a switch between modes goes through the
acceleration limit too. The simulated robot applies its own limits again (`tiltrack.actuation`),
which may differ from the controller's belief (`[nominal]`). `tests/oracle/limits.py` is the
numpy version, the tests' oracle.
"""

from typing import Any

import numpy as np
from numba.extending import register_jitable

from tiltrack._jit import Record, Vector
from tiltrack.actuation import limit_wheels
from tiltrack.model.kinematics import unicycle_from_wheels, wheels_from_unicycle

__all__ = ["LIMIT_PARAMS", "limit_command"]

LIMIT_PARAMS = np.dtype([(name, "f8") for name in (
    "wheel_base",       # D [m], the controller's nominal value
    "max_wheel_speed",  # [m/s]; inf: none
    "max_wheel_accel",  # [m/s^2]
    "max_tilt_rate",    # [rad/s]
    "tilt_min",         # the tilt joint's end stops [rad]
    "tilt_max",
)])
"""The controller's command limits (`Nominal.resolve_limits`), one record per trial."""


@register_jitable
def limit_command(u: Vector, previous: Vector, tilt: float, lim: Record, dt: float,
                  stopping: bool) -> Any:
    """Bound the command `u` (v, w, w_t) in place; `previous` is the last command given.

    The wheel speeds that (v, w) implies through the wheel base are scaled together to
    `max_wheel_speed` (the curvature is kept) and moved from the previous command's by at most
    `max_wheel_accel` dt (`tiltrack.actuation.limit_wheels`), each wheel on its own, or, while
    the robot stops and searches, the forward speed first: the search's spin never holds the
    stop back. w_t keeps phi inside its end stops over the period, then is clipped to
    `max_tilt_rate`. A command that no wheel limit touches keeps its (v, w) bit for bit.

    Parameters
    ----------
    u : ndarray, shape (3,)
        (v [m/s], w [rad/s], w_t [rad/s]) wanted; limited in place.
    previous : ndarray, shape (3,)
        The command given in the previous period.
    tilt : float
        phi now [rad].
    lim : LIMIT_PARAMS record
        The limits.
    dt : float
        Control period [s].
    stopping : bool
        The mode is lost or searching: the forward speed is served first.
    """
    right, left = wheels_from_unicycle(u[0], u[1], lim.wheel_base)
    prev_right, prev_left = wheels_from_unicycle(previous[0], previous[1], lim.wheel_base)
    step = lim.max_wheel_accel * dt
    if (max(abs(right), abs(left)) > lim.max_wheel_speed or abs(right - prev_right) > step
            or abs(left - prev_left) > step):
        new_right, new_left = limit_wheels(right, left, prev_right, prev_left,
                                           lim.max_wheel_speed, lim.max_wheel_accel, dt,
                                           stopping)
        u[0], u[1] = unicycle_from_wheels(new_right, new_left, lim.wheel_base)
    # End stops over the period first, then the rate (which may stop short of an end stop).
    rate = min(max(u[2], (lim.tilt_min - tilt) / dt), (lim.tilt_max - tilt) / dt)
    u[2] = min(max(rate, -lim.max_tilt_rate), lim.max_tilt_rate)
