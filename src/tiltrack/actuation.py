"""Actuators: wheel-speed saturation and quantization, tilt joint limits (design notes, sec. 4).

The command (v, w, w_t) becomes wheel rim speeds through the controller's nominal wheel base;
the plant turns the applied wheel speeds back into (v, w) through the true one. All functions
take a leading batch axis.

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
from numpy.typing import NDArray

__all__ = ["integrate_tilt", "limit_wheel_speeds", "limit_wheels", "quantize", "quantize_speed",
           "scale_wheels", "tilt_after"]


def limit_wheel_speeds(
    right: NDArray[np.float64],
    left: NDArray[np.float64],
    previous_right: NDArray[np.float64],
    previous_left: NDArray[np.float64],
    max_speed: NDArray[np.float64],
    max_accel: NDArray[np.float64],
    dt: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Saturate wheel speeds: both scaled together to the speed limit (the curvature is kept),
    then each moved toward it by at most max_accel dt from the previous applied speed; a
    previous speed above the limit (a limit lowered meanwhile) never keeps a wheel above it.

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

    Returns
    -------
    right, left : ndarray
        [m/s].
    """
    right, left = _scale_to(right, left, max_speed)
    step = max_accel * dt
    right = previous_right + np.clip(right - previous_right, -step, step)
    left = previous_left + np.clip(left - previous_left, -step, step)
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
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Round to a multiple of `quantum`, optionally with error feedback.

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

    Returns
    -------
    applied : ndarray
        The quantized speed [m/s].
    residual : ndarray
        The error to carry into the next period; |residual| <= q / 2.
    """
    wanted = np.where(error_feedback, value + residual, value)
    safe_q = np.where(quantum > 0, quantum, 1.0)
    applied = np.where(quantum > 0, np.round(wanted / safe_q) * safe_q, value)
    new_residual = np.where(error_feedback & (quantum > 0), wanted - applied, 0.0)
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
                 max_speed: float, max_accel: float, dt: float) -> tuple[float, float]:
    """`limit_wheel_speeds` for one pair of wheels.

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

    Returns
    -------
    right, left : float
    """
    right, left = scale_wheels(right, left, max_speed)
    step = max_accel * dt
    right = previous_right + min(max(right - previous_right, -step), step)
    left = previous_left + min(max(left - previous_left, -step), step)
    return scale_wheels(right, left, max_speed)


@register_jitable
def quantize_speed(value: float, quantum: float, residual: float, error_feedback: bool
                   ) -> tuple[float, float]:
    """`quantize` for one speed.

    Parameters
    ----------
    value : float
        The speed to apply [m/s].
    quantum : float
        The resolution q [m/s]; 0 leaves the value as it is.
    residual : float
        The rounding error carried from the previous period [m/s].
    error_feedback : bool
        Carry the rounding error.

    Returns
    -------
    applied, residual : float
    """
    wanted = value + residual if error_feedback else value
    if quantum > 0:
        applied = np.round(wanted / quantum) * quantum
        return applied, (wanted - applied) if error_feedback else 0.0
    return value, 0.0


@register_jitable
def tilt_after(tilt: float, tilt_rate: float, max_rate: float, tilt_min: float, tilt_max: float,
               dt: float) -> float:
    """`integrate_tilt` for one joint: phi after the period.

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
