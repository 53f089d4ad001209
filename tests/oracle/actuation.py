"""The actuators over batches (numpy): the oracle of `tiltrack.actuation`'s compiled scalar
functions (wheel-speed saturation and quantization, the tilt joint's limits)."""

import numpy as np
from numpy.typing import NDArray

__all__ = ["integrate_tilt", "limit_wheel_speeds", "quantize"]


def limit_wheel_speeds(
    right: NDArray[np.float64],
    left: NDArray[np.float64],
    previous_right: NDArray[np.float64],
    previous_left: NDArray[np.float64],
    max_speed: NDArray[np.float64],
    max_accel: NDArray[np.float64],
    dt: float,
    forward_first: NDArray[np.bool_] | bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Saturate wheel speeds: both scaled together to the speed limit (the curvature is kept),
    then each moved toward it by at most max_accel dt from the previous applied speed; a
    previous speed above the limit (a limit lowered meanwhile) never keeps a wheel above it.
    Where `forward_first`, the step goes to the forward speed (r + l) / 2 first and the turn
    (r - l) / 2 takes the rest: |dv| + |dd| <= max_accel dt.

    Parameters
    ----------
    right, left : ndarray
        Commanded rim speeds [m/s].
    previous_right, previous_left : ndarray
        Speeds applied in the previous period [m/s].
    max_speed, max_accel : ndarray
        Limits [m/s, m/s^2]; inf means none.
    dt : float
        Control period [s].
    forward_first : ndarray of bool or bool
        Serve the forward speed before the turn.

    Returns
    -------
    right, left : ndarray
        [m/s].
    """
    right, left = _scale_to(right, left, max_speed)
    step = max_accel * dt
    each_r = previous_right + np.clip(right - previous_right, -step, step)
    each_l = previous_left + np.clip(left - previous_left, -step, step)
    v_prev, d_prev = (previous_right + previous_left) / 2, (previous_right - previous_left) / 2
    dv = np.clip((right + left) / 2 - v_prev, -step, step)
    room = step - np.abs(dv)
    dd = np.clip((right - left) / 2 - d_prev, -room, room)
    right = np.where(forward_first, (v_prev + dv) + (d_prev + dd), each_r)
    left = np.where(forward_first, (v_prev + dv) - (d_prev + dd), each_l)
    return _scale_to(right, left, max_speed)


def _scale_to(right: NDArray[np.float64], left: NDArray[np.float64],
              max_speed: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Both wheels scaled by one factor so that neither exceeds max_speed (exact where none
    does)."""
    peak = np.maximum(np.abs(right), np.abs(left))
    over = peak > max_speed
    scale = np.where(over, max_speed / np.where(over, peak, 1.0), 1.0)  # divide only where over
    return right * scale, left * scale


def quantize(
    value: NDArray[np.float64],
    quantum: NDArray[np.float64],
    residual: NDArray[np.float64],
    error_feedback: NDArray[np.bool_],
    max_speed: NDArray[np.float64] | float = np.inf,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Round to a multiple of `quantum` within +-`max_speed`, optionally with error feedback.

    Parameters
    ----------
    value : ndarray
        The speed to apply [m/s].
    quantum : ndarray
        The resolution q [m/s]; 0 leaves the value as it is.
    residual : ndarray
        The rounding error carried from the previous period (error feedback) [m/s].
    error_feedback : ndarray of bool
        Carry the rounding error (True) or round each value on its own (False).
    max_speed : ndarray or float
        The speed limit [m/s]: the levels are the multiples of q within it.

    Returns
    -------
    applied : ndarray
        The quantized speed [m/s].
    residual : ndarray
        The error to carry into the next period; |residual| <= q / 2.
    """
    wanted = np.where(error_feedback, value + residual, value)
    safe_q = np.where(quantum > 0, quantum, 1.0)
    top = np.floor(np.asarray(max_speed) / safe_q) * safe_q  # the highest level within the limit
    applied = np.where(quantum > 0, np.clip(np.round(wanted / safe_q) * safe_q, -top, top), value)
    new_residual = np.where(error_feedback & (quantum > 0),
                            np.clip(wanted - applied, -0.5 * quantum, 0.5 * quantum), 0.0)
    return applied, new_residual


def integrate_tilt(
    tilt: NDArray[np.float64],
    tilt_rate: NDArray[np.float64],
    max_rate: NDArray[np.float64],
    tilt_min: NDArray[np.float64],
    tilt_max: NDArray[np.float64],
    dt: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The tilt joint over one period: rate limit, then the joint's end stops.

    Parameters
    ----------
    tilt : ndarray
        phi at the start of the period [rad].
    tilt_rate : ndarray
        Commanded w_t [rad/s].
    max_rate : ndarray
        Rate limit [rad/s].
    tilt_min, tilt_max : ndarray
        Joint limits [rad].
    dt : float
        Period [s].

    Returns
    -------
    tilt : ndarray
        phi at the end of the period [rad].
    applied_rate : ndarray
        The mean rate actually achieved [rad/s].
    """
    rate = np.clip(tilt_rate, -max_rate, max_rate)
    new_tilt = np.clip(tilt + rate * dt, tilt_min, tilt_max)
    return new_tilt, (new_tilt - tilt) / dt


# One wheel, one trial: the same rules for compiled code (the loop and the controller's limits).
