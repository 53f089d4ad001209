"""The controller's own command limits: what it publishes, a robot can carry out.

A robot that trusts its command topic gets exactly what the controller sends, so the limits of
the drive and the tilt joint are applied here, in the controller, to every command whatever the
mode (the law, the fallback, the stop ramp, the search): a switch between modes goes through the
acceleration limit too. The simulated robot applies its own limits again
(`tiltrack.actuation`), which may differ from the controller's belief (`[nominal]`).

The tests' numpy oracle of the compiled `tiltrack.control.actuators` (design notes, sec. 5).
"""

import numpy as np
from numpy.typing import NDArray

from tests.oracle.actuation import limit_wheel_speeds
from tiltrack.model.kinematics import unicycle_from_wheels, wheels_from_unicycle

__all__ = ["limit_command"]

Array = NDArray[np.float64]


def limit_command(command: Array, previous: Array, tilt: Array, wheel_base: Array,
                  max_wheel_speed: Array, max_wheel_accel: Array, max_tilt_rate: Array,
                  tilt_min: Array, tilt_max: Array, dt: float,
                  stopping: NDArray[np.bool_] | bool = False) -> Array:
    """The command within the robot's limits, over a leading trial axis.

    The wheel speeds that (v, w) implies through the wheel base D are scaled together to
    `max_wheel_speed` (the curvature is kept) and moved from the previous command's by at most
    `max_wheel_accel` dt (`tiltrack.actuation.limit_wheel_speeds`): each wheel on its own, or
    the forward speed first where `stopping`. The tilt rate w_t keeps
    phi inside its end stops over the period, then is clipped to `max_tilt_rate`. A trial that
    no wheel limit touches gets its (v, w) back bit for bit.

    Parameters
    ----------
    command : ndarray, shape (n, 3)
        (v [m/s], w [rad/s], w_t [rad/s]) wanted.
    previous : ndarray, shape (n, 3)
        The command given in the previous period: its wheel speeds are where the acceleration
        limit starts from.
    tilt : ndarray, shape (n,)
        phi now [rad].
    wheel_base : ndarray, shape (n,)
        D [m], the controller's nominal value.
    max_wheel_speed, max_wheel_accel, max_tilt_rate : ndarray, shape (n,)
        Limits [m/s, m/s^2, rad/s]; inf means none.
    tilt_min, tilt_max : ndarray, shape (n,)
        The tilt joint's end stops [rad].
    dt : float
        Control period [s].
    stopping : ndarray of bool, shape (n,), or bool
        The trials that stop or search: the forward speed is served first.

    Returns
    -------
    ndarray, shape (n, 3)
        The limited command; finite where `command` and `previous` are.
    """
    v, w, w_t = command[:, 0], command[:, 1], command[:, 2]
    right, left = wheels_from_unicycle(v, w, wheel_base)
    prev_right, prev_left = wheels_from_unicycle(previous[:, 0], previous[:, 1], wheel_base)
    new_right, new_left = limit_wheel_speeds(right, left, prev_right, prev_left,
                                             max_wheel_speed, max_wheel_accel, dt, stopping)
    step = max_wheel_accel * dt
    touched = ((np.maximum(np.abs(right), np.abs(left)) > max_wheel_speed)
               | (np.abs(right - prev_right) > step) | (np.abs(left - prev_left) > step))
    v_lim, w_lim = unicycle_from_wheels(new_right, new_left, wheel_base)
    # End stops over the period first, then the rate (which may stop short of an end stop).
    rate = np.clip(w_t, (tilt_min - tilt) / dt, (tilt_max - tilt) / dt)
    rate = np.clip(rate, -max_tilt_rate, max_tilt_rate)
    return np.stack([np.where(touched, v_lim, v), np.where(touched, w_lim, w), rate], axis=1)
