"""The supervisor's decisions: the singularity switch (eq. 10-11), target loss, stop and search.

Pure functions over arrays with a leading trial axis; the loop (`tiltrack.sim.loop`) holds
the state between steps. Mode codes are those of `tiltrack.control.modes`.

The tests' numpy oracle of the compiled `tiltrack.control.supervision` (design notes, sec. 5).
"""

import numpy as np
from numpy.typing import NDArray

from tiltrack.control.modes import MODE_FALLBACK, MODE_TRACKING
from tiltrack.control.supervision import SEARCH_GAIN

__all__ = ["loss_detected", "search_command", "singularity_switch", "stop_ramp"]


def singularity_switch(
    mode: NDArray[np.int64],
    signed_si: NDArray[np.float64],
    have_features: NDArray[np.bool_],
    enabled: NDArray[np.bool_],
    si_enter: NDArray[np.float64],
    si_leave: NDArray[np.float64],
) -> tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Hand over to the fallback below `si_enter`, back to the law above `si_leave` (hysteresis).

    The switch uses eq. 11 before its absolute value (`signed_singularity_index`), so a robot
    that has overshot under the target, where eq. 11's SI is large again, is still counted as
    near the singular set. Modes other than tracking and fallback are left alone, as is every
    trial without features this step.

    Parameters
    ----------
    mode : ndarray of int, shape (n,)
        Current modes.
    signed_si : ndarray, shape (n,)
        f_y - (y_i + S d_x) tan(phi) from the features [px].
    have_features : ndarray of bool, shape (n,)
        Whether the controller has features this step.
    enabled : ndarray of bool, shape (n,)
        Supervisor on; when off, the law is never handed over.
    si_enter, si_leave : ndarray, shape (n,)
        Thresholds [px], si_leave >= si_enter.

    Returns
    -------
    mode : ndarray of int
        The new modes.
    to_fallback, to_law : ndarray of bool
        Where the switch happened this step.
    """
    to_fallback = enabled & have_features & (mode == MODE_TRACKING) & (signed_si < si_enter)
    to_law = have_features & (mode == MODE_FALLBACK) & (signed_si > si_leave)
    new_mode = np.where(to_fallback, MODE_FALLBACK, np.where(to_law, MODE_TRACKING, mode))
    return new_mode.astype(np.int64), to_fallback, to_law


def loss_detected(
    tracking: NDArray[np.bool_],
    t: float,
    last_accepted: NDArray[np.float64],
    timeout: NDArray[np.float64],
    rejections: NDArray[np.float64],
    reject_limit: NDArray[np.float64],
    predicted_outside: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """The target is lost: no detection accepted for `timeout`, `reject_limit` rejections in a
    row, or its predicted box outside the image.

    Parameters
    ----------
    tracking : ndarray of bool, shape (n,)
        Trials in the tracking or fallback mode (only those can lose the target).
    t : float
        Now [s].
    last_accepted : ndarray, shape (n,)
        Capture time of the last accepted detection [s].
    timeout : ndarray, shape (n,)
        [s].
    rejections : ndarray, shape (n,)
        Consecutive rejections by the estimator.
    reject_limit : ndarray, shape (n,)
        Rejections that count as a loss.
    predicted_outside : ndarray of bool, shape (n,)
        No detection accepted this step and the predicted box's centre is outside the image.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    return np.asarray(tracking & ((t - last_accepted > timeout) | (rejections >= reject_limit)
                                  | predicted_outside))


def stop_ramp(t: float, t_lost: NDArray[np.float64], stop_time: NDArray[np.float64]
              ) -> NDArray[np.float64]:
    """Factor on the last command while lost: from 1 at the loss down to 0 after `stop_time`.

    Parameters
    ----------
    t : float
        Now [s].
    t_lost : ndarray, shape (n,)
        When the target was lost [s].
    stop_time : ndarray, shape (n,)
        Ramp time [s]; 0 stops at once.

    Returns
    -------
    ndarray, shape (n,)
        In [0, 1].
    """
    safe = np.where(stop_time > 0, stop_time, 1.0)
    ramp = np.clip(1.0 - (t - t_lost) / safe, 0.0, 1.0)
    return np.asarray(np.where(stop_time > 0, ramp, 0.0), dtype=np.float64)


def search_command(
    aim: NDArray[np.float64],
    robot_z: NDArray[np.float64],
    robot_x: NDArray[np.float64],
    heading: NDArray[np.float64],
    tilt: NDArray[np.float64],
    sweeping: NDArray[np.bool_],
    side: NDArray[np.float64],
    max_turn_rate: NDArray[np.float64],
    max_tilt_rate: NDArray[np.float64],
    tilt_min: NDArray[np.float64],
    tilt_max: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The search: turn on the spot and tilt toward a point, or sweep to one side.

    Parameters
    ----------
    aim : ndarray, shape (n, 3)
        World point (x, y, z) to face [m].
    robot_z, robot_x, heading, tilt : ndarray, shape (n,)
        The robot's odometry pose and tilt.
    sweeping : ndarray of bool, shape (n,)
        Sweep at the largest turn rate toward `side` instead of servoing on the aim's bearing.
    side : ndarray, shape (n,)
        +1: turn left (w > 0), -1: right.
    max_turn_rate, max_tilt_rate : ndarray, shape (n,)
        Rate limits [rad/s].
    tilt_min, tilt_max : ndarray, shape (n,)
        Tilt joint limits [rad].

    Returns
    -------
    command : ndarray, shape (n, 3)
        (v = 0, w, w_t).
    turn_error : ndarray, shape (n,)
        Bearing of the aim relative to the heading, in (-pi, pi] [rad].
    """
    dx, dz = aim[:, 0] - robot_x, aim[:, 2] - robot_z
    turn_error = np.angle(np.exp(1j * (np.arctan2(dx, dz) - heading)))
    elevation = np.clip(np.arctan2(aim[:, 1], np.hypot(dx, dz)), tilt_min, tilt_max)
    turn = np.where(sweeping, side * max_turn_rate,
                    np.clip(SEARCH_GAIN * turn_error, -max_turn_rate, max_turn_rate))
    tilt_rate = np.clip(SEARCH_GAIN * (elevation - tilt), -max_tilt_rate, max_tilt_rate)
    command = np.stack([np.zeros_like(turn), turn, tilt_rate], axis=1)
    return command, np.asarray(turn_error, dtype=np.float64)
