"""Actuators: wheel-speed saturation and quantization, tilt joint limits (design notes, sec. 4).

The command (v, w, w_t) becomes wheel rim speeds through the controller's nominal wheel base;
the plant turns the applied wheel speeds back into (v, w) through the true one. The functions
are scalar, compiled into the loop (`tiltrack.sim.loop`) and the controller's limits
(`tiltrack.control.actuators`); their numpy versions over batches are the tests' oracle
(`tests/oracle/actuation.py`).

Quantization. A wheel-speed command is applied as a multiple of the resolution q. Rounding each
command on its own ('plain') leaves a persistent error of up to q/2 that the law of eq. 12 can
only undo through a finite image error, and the loop then hunts between two levels (a limit
cycle). Our robust design ('error_feedback') carries each period's rounding error into the next
command (first-order noise shaping): the applied speeds average to the command, and the position
error they cause stays below q dt / 2 per wheel, so the image error no longer needs to grow to
move the command across a level.
"""

import numpy as np
from numba.extending import register_jitable

__all__ = ["limit_wheels", "quantize_speed", "scale_wheels", "tilt_after"]


@register_jitable
def scale_wheels(right: float, left: float, max_speed: float) -> tuple[float, float]:
    """Both wheels by one factor so that neither exceeds max_speed (exact where none does).

    Parameters
    ----------
    right, left : float
        Rim speeds [m/s].
    max_speed : float
        Limit [m/s]; inf means none.

    Returns
    -------
    right, left : float
    """
    peak = max(abs(right), abs(left))
    scale = max_speed / peak if peak > max_speed else 1.0
    return right * scale, left * scale


@register_jitable
def limit_wheels(right: float, left: float, previous_right: float, previous_left: float,
                 max_speed: float, max_accel: float, dt: float, forward_first: bool
                 ) -> tuple[float, float]:
    """Saturate a pair of wheel speeds: both scaled together to the speed limit (the curvature is
    kept), then moved toward their command by at most max_accel dt each from the previous
    applied speeds; a previous speed above the limit (a limit lowered meanwhile) never keeps a
    wheel above it.

    Each wheel on its own is clipped to its step, unless `forward_first`: then the forward speed
    v = (right + left) / 2 moves toward its command first, by up to the whole step, and the
    turn d = (right - left) / 2 takes what is left (a wheel moves by |dv| + |dd|). Clipping each
    wheel keeps the forward speed where it was while both wheels are held to their steps in
    opposite directions (a spin that starts or swings), so a robot coming to a stop would creep
    on; forward first, the stop comes within v / max_accel whatever the turn.

    Parameters
    ----------
    right, left : float
        Commanded rim speeds [m/s].
    previous_right, previous_left : float
        Speeds applied in the previous period [m/s].
    max_speed, max_accel : float
        Limits [m/s, m/s^2]; inf means none.
    dt : float
        Control period [s].
    forward_first : bool
        Serve the forward speed before the turn (the controller, while it stops and searches).

    Returns
    -------
    right, left : float
    """
    right, left = scale_wheels(right, left, max_speed)
    step = max_accel * dt
    if forward_first:
        v_prev = 0.5 * (previous_right + previous_left)
        d_prev = 0.5 * (previous_right - previous_left)
        dv = min(max(0.5 * (right + left) - v_prev, -step), step)
        room = step - abs(dv)
        dd = min(max(0.5 * (right - left) - d_prev, -room), room)
        right, left = (v_prev + dv) + (d_prev + dd), (v_prev + dv) - (d_prev + dd)
    else:
        right = previous_right + min(max(right - previous_right, -step), step)
        left = previous_left + min(max(left - previous_left, -step), step)
    return scale_wheels(right, left, max_speed)


@register_jitable
def quantize_speed(value: float, quantum: float, residual: float, error_feedback: bool,
                   max_speed: float) -> tuple[float, float]:
    """One wheel speed applied as a multiple of the resolution q, never beyond the speed limit;
    with error feedback, the rounding error is carried into the next period's command.

    The levels are the multiples of q within the limit: rounding to the nearest one would step
    past a limit that is not itself a level, so a speed beyond the top level takes the top level,
    and the carried error is kept within q/2 (it would otherwise grow while the wheel is held at
    the top).

    Parameters
    ----------
    value : float
        The speed to apply [m/s], within the limit.
    quantum : float
        The resolution q [m/s]; 0 leaves the value as it is.
    residual : float
        The rounding error carried from the previous period [m/s].
    error_feedback : bool
        Carry the rounding error.
    max_speed : float
        The wheel's speed limit [m/s], >= q; inf means none.

    Returns
    -------
    applied, residual : float
    """
    wanted = value + residual if error_feedback else value
    if quantum > 0:
        top = np.floor(max_speed / quantum) * quantum if max_speed < np.inf else np.inf
        applied = min(max(np.round(wanted / quantum) * quantum, -top), top)
        if not error_feedback:
            return applied, 0.0
        return applied, min(max(wanted - applied, -0.5 * quantum), 0.5 * quantum)
    return value, 0.0


@register_jitable
def tilt_after(tilt: float, tilt_rate: float, max_rate: float, tilt_min: float, tilt_max: float,
               dt: float) -> float:
    """The tilt joint after one period: the commanded rate clipped to the rate limit, phi to its
    end stops.

    Parameters
    ----------
    tilt : float
        phi at the start of the period [rad].
    tilt_rate : float
        Commanded w_t [rad/s].
    max_rate : float
        Rate limit [rad/s].
    tilt_min, tilt_max : float
        Joint limits [rad].
    dt : float
        Period [s].

    Returns
    -------
    float
        phi at the end of the period [rad].
    """
    rate = min(max(tilt_rate, -max_rate), max_rate)
    return min(max(tilt + rate * dt, tilt_min), tilt_max)
