"""Kinematics of eq. 1: the unicycle robot with its tilt joint, and the target's motions.

Robot: dz/dt = v cos theta, dx/dt = v sin theta, dtheta/dt = w, dphi/dt = w_t; w > 0 turns left
(counter-clockwise seen from above), from +z toward +x. A differential drive with wheel speeds
(v_r, v_l) and wheel base D has v = (v_r + v_l) / 2 and w = (v_r - v_l) / D.

Target motions are closed-form functions of time, so the plant is integrated exactly.
"""

import math
import sys
from typing import Any

import numpy as np
from numba.extending import register_jitable
from numpy.typing import NDArray

from tiltrack._jit import Real, compiled_kernel, kernel_math

__all__ = [
    "MOTION_CODES",
    "arc_turn",
    "diff_drive_motion",
    "half_turn",
    "target_state",
    "target_states",
    "unicycle_arc",
    "unicycle_arc_turned",
    "unicycle_from_wheels",
    "wheels_from_unicycle",
]

MOTION_CODES = {"static": 0, "constant_velocity": 1, "diff_drive": 2, "waypoints": 3}
"""Integer codes of the target motions used inside compiled kernels."""


@kernel_math
def unicycle_arc(z: Real, x: Real, heading: Real, v: Real, w: Real, dt: Real) -> tuple[Real, Real, Real]:
    """Exact pose after `dt` at constant (v, w): a circular arc, or a segment when w = 0 (eq. 1).

    Parameters
    ----------
    z, x : float or ndarray
        Position on the ground plane [m].
    heading : float or ndarray
        theta [rad].
    v, w : float or ndarray
        Linear [m/s] and angular [rad/s] velocity, held over `dt`.
    dt : float or ndarray
        Duration [s].

    Returns
    -------
    z, x, heading : float or ndarray
        The new pose.
    """
    half_turn = 0.5 * w * dt
    # Chord of the arc: length v dt sinc(w dt / 2), along the mid-arc heading; exact for w -> 0 too.
    chord = v * dt * np.sinc(half_turn / np.pi)
    mid = heading + half_turn
    return z + chord * np.cos(mid), x + chord * np.sin(mid), heading + w * dt




@kernel_math
def unicycle_from_wheels(v_right: Real, v_left: Real, wheel_base: Real) -> tuple[Real, Real]:
    """(v, w) = ((v_r + v_l) / 2, (v_r - v_l) / D) for a differential drive.

    Parameters
    ----------
    v_right, v_left : float or ndarray
        Wheel rim speeds [m/s].
    wheel_base : float or ndarray
        Distance D between the drive wheels [m].

    Returns
    -------
    v, w : float or ndarray
        Linear [m/s] and angular [rad/s] velocity.
    """
    return 0.5 * (v_right + v_left), (v_right - v_left) / wheel_base


SERIES_BELOW = 0.1
"""Below this half turn |w dt / 2| [rad], its functions come from their Taylor series: the sine
and cosine of `unicycle_arc_turned` (exact to rounding there: the first terms left out are
below 1e-18 of the value) and the turn-rate filter's derivative of sin h / h (whose closed form
cancels)."""


@register_jitable
def half_turn(h: float) -> Any:
    """(sin h, cos h, sin h / h) of a half turn: by their Taylor series while |h| <
    `SERIES_BELOW` (no trigonometric call on a usual control period), else from libm.

    Parameters
    ----------
    h : float
        The half turn w dt / 2 [rad].

    Returns
    -------
    sin_h, cos_h, sinc_h : float
    """
    if abs(h) < SERIES_BELOW:
        h2 = h * h
        sin_h = h * (1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0))))
        cos_h = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0 * (
            1.0 - h2 / 90.0))))
        return sin_h, cos_h, (sin_h / h if h != 0.0 else 1.0)
    sin_h = math.sin(h)
    return sin_h, math.cos(h), sin_h / h


@register_jitable
def arc_turn(sin_heading: float, cos_heading: float, w: float, dt: float) -> Any:
    """The turn of the unicycle arc over dt (eq. 1) from a heading's sine and cosine.

    The arc's chord is v dt sin h / h long, along the mid-arc heading: the heading turned by the
    half turn h = w dt / 2 (angle addition, so no trigonometric call on a usual period).

    Parameters
    ----------
    sin_heading, cos_heading : float
        The heading's sine and cosine at the start.
    w : float
        Angular velocity [rad/s], held over `dt`.
    dt : float
        Duration [s].

    Returns
    -------
    sin_h, cos_h, sinc_h, sin_mid, cos_mid : float
        `half_turn(h)` and the mid-arc heading's sine and cosine.
    """
    sin_h, cos_h, sinc = half_turn(0.5 * w * dt)
    return (sin_h, cos_h, sinc, sin_heading * cos_h + cos_heading * sin_h,
            cos_heading * cos_h - sin_heading * sin_h)


@register_jitable
def unicycle_arc_turned(z: float, x: float, heading: float, sin_heading: float,
                        cos_heading: float, v: float, w: float, dt: float) -> Any:
    """`unicycle_arc` (eq. 1) for one pose whose heading's sine and cosine are known.

    The mid-arc direction is the heading turned by the half turn h = w dt / 2 (angle addition),
    so a loop that holds the heading's sine and cosine (the plant's, from the camera's
    rotation) needs only h's, from a short series while |h| < `SERIES_BELOW`: no
    trigonometric call at all on the usual period.

    Parameters
    ----------
    z, x : float
        Position on the ground plane [m].
    heading : float
        theta [rad].
    sin_heading, cos_heading : float
        Its sine and cosine.
    v, w : float
        Linear [m/s] and angular [rad/s] velocity, held over `dt`.
    dt : float
        Duration [s].

    Returns
    -------
    z, x, heading : float
        The new pose.
    """
    _, _, sinc, sin_mid, cos_mid = arc_turn(sin_heading, cos_heading, w, dt)
    chord = v * dt * sinc
    return z + chord * cos_mid, x + chord * sin_mid, heading + w * dt


@kernel_math
def wheels_from_unicycle(v: Real, w: Real, wheel_base: Real) -> tuple[Real, Real]:
    """Wheel speeds (v_r, v_l) = (v + w D / 2, v - w D / 2), the inverse of `unicycle_from_wheels`.

    Parameters
    ----------
    v, w : float or ndarray
        Linear [m/s] and angular [rad/s] velocity.
    wheel_base : float or ndarray
        Distance D between the drive wheels [m].

    Returns
    -------
    v_right, v_left : float or ndarray
        Wheel rim speeds [m/s].
    """
    return v + 0.5 * w * wheel_base, v - 0.5 * w * wheel_base


def diff_drive_motion(v: float, w: float, heading: float) -> NDArray[np.float64]:
    """The motion parameters `target_state` takes for a differential-drive target.

    Parameters
    ----------
    v, w : float
        Its linear [m/s] and angular [rad/s] velocity.
    heading : float
        Its heading at the start [rad].

    Returns
    -------
    ndarray, shape (5,)
        (v, w, sin heading, cos heading, 0): the start's sine and cosine once, not per call.
    """
    return np.array([v, w, math.sin(heading), math.cos(heading), 0.0])


@kernel_math
def target_state(
    t: float,
    motion: int,
    start: NDArray[np.float64],
    motion_params: NDArray[np.float64],
    waypoints: NDArray[np.float64],
) -> tuple[float, float, float, float, float, float]:
    """Target position and velocity at time t (eq. 1, holonomic target), in closed form.

    Parameters
    ----------
    t : float
        Time [s].
    motion : int
        A value of `MOTION_CODES`.
    start : ndarray, shape (4,)
        Initial (x, y, z, heading) [m, m, m, rad].
    motion_params : ndarray, shape (5,)
        constant_velocity: (v_x, v_y, v_z, -, -); diff_drive: (v, w, sin heading, cos heading,
        -) from `diff_drive_motion`; waypoints: (speed, loop, -, -, -). Unused for static.
    waypoints : ndarray, shape (m, 4)
        Rows (z, x, y, cumulative path length) of the path, its first row at the start; a
        looping path ends with the start again.

    Returns
    -------
    x, y, z, v_x, v_y, v_z : float
        Position [m] and velocity [m/s] in the world frame.
    """
    x0, y0, z0, heading0 = start[0], start[1], start[2], start[3]
    if motion == 1:
        vx, vy, vz = motion_params[0], motion_params[1], motion_params[2]
        return x0 + vx * t, y0 + vy * t, z0 + vz * t, vx, vy, vz
    if motion == 2:
        v, w = motion_params[0], motion_params[1]
        heading = heading0 + w * t
        sh, ch = np.sin(heading), np.cos(heading)
        if abs(w) * t < 1e-3 or abs(v) > 1e6 * abs(w):
            # Short arcs and near-straight paths: the chord form, exact for w -> 0.
            z, x, _ = unicycle_arc(z0, x0, heading0, v, w, t)
        else:
            # The circle about its centre, 'radius' to the left of the start: one sin/cos pair.
            radius = v / w
            z = z0 + radius * (sh - motion_params[2])
            x = x0 - radius * (ch - motion_params[3])
        return x, y0, z, v * sh, 0.0, v * ch
    if motion == 3:
        speed, loop = motion_params[0], motion_params[1]
        m = waypoints.shape[0]
        total = waypoints[m - 1, 3]
        s = speed * t
        if loop > 0.5 and total > 0.0:
            s = s % total
        if m < 2 or s >= total:
            return waypoints[m - 1, 1], waypoints[m - 1, 2], waypoints[m - 1, 0], 0.0, 0.0, 0.0
        j = 0
        while waypoints[j + 1, 3] <= s:
            j += 1
        length = waypoints[j + 1, 3] - waypoints[j, 3]
        dz = (waypoints[j + 1, 0] - waypoints[j, 0]) / length
        dx = (waypoints[j + 1, 1] - waypoints[j, 1]) / length
        dh = (waypoints[j + 1, 2] - waypoints[j, 2]) / length
        along = s - waypoints[j, 3]
        return (waypoints[j, 1] + along * dx, waypoints[j, 2] + along * dh,
                waypoints[j, 0] + along * dz, speed * dx, speed * dh, speed * dz)
    return x0, y0, z0, 0.0, 0.0, 0.0


@compiled_kernel(sys.modules[__name__])
def _target_states_loop(times: NDArray[np.float64], motion: int, start: NDArray[np.float64],
                        motion_params: NDArray[np.float64],
                        waypoints: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.empty((times.shape[0], 6))
    for k in range(times.shape[0]):
        out[k, :] = target_state(times[k], motion, start, motion_params, waypoints)
    return out


def target_states(
    times: NDArray[np.float64],
    motion: int,
    start: NDArray[np.float64],
    motion_params: NDArray[np.float64],
    waypoints: NDArray[np.float64],
) -> NDArray[np.float64]:
    """`target_state` at many times.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Times [s].
    motion, start, motion_params, waypoints : int, ndarray, ndarray, ndarray
        As for `target_state`.

    Returns
    -------
    ndarray, shape (n, 6)
        Rows (x, y, z, v_x, v_y, v_z).
    """
    return _target_states_loop(np.ascontiguousarray(times, float), motion, start, motion_params,
                               waypoints)
