"""The PID fallback used near the singular set (eq. 10), where B_i is ill-conditioned.

Each image error drives the one input that moves it most where eq. 12 cannot be trusted:
x_e the turn rate w (B_i[0,1] ~ f_x), y_e the tilt rate w_t (B_i[1,2] ~ -f_y) and d_e the
speed v (B_i[2,0] = d_x^2 cos(phi) / (f_x W)). The outputs are normalised by those entries
(without the cos(phi) that vanishes at the singularity), so each error decays at about kp
where its channel is well conditioned. Integrators are reset for a bumpless entry, and
clamped (anti-windup) while an output saturates. All functions take a leading batch axis.
"""

import numpy as np
from numpy.typing import NDArray

__all__ = ["channel_scale", "pid_bumpless_integrator", "pid_command"]


def channel_scale(features: NDArray[np.float64], fx: NDArray[np.float64],
                  fy: NDArray[np.float64], width: NDArray[np.float64]) -> NDArray[np.float64]:
    """Input per unit of (kp * error) on each channel: (v/d_e, w/x_e, w_t/y_e) order (v, w, w_t).

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    fx, fy, width : ndarray
        Nominal camera and target parameters.

    Returns
    -------
    ndarray, shape (..., 3)
        Factors for (v from d_e, w from x_e, w_t from y_e).
    """
    d = np.asarray(features, float)[..., 2]
    return np.stack(np.broadcast_arrays(fx * width / d**2, 1.0 / fx, -1.0 / fy), axis=-1)


def _channel_errors(errors: NDArray[np.float64]) -> NDArray[np.float64]:
    """(d_e, x_e, y_e): the errors in the order of the inputs (v, w, w_t) they drive."""
    return np.asarray(errors, float)[..., [2, 0, 1]]


def pid_command(
    errors: NDArray[np.float64],
    integrator: NDArray[np.float64],
    scale: NDArray[np.float64],
    kp: NDArray[np.float64],
    ki: NDArray[np.float64],
    limits: NDArray[np.float64],
    dt: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One step of the fallback: u = scale (kp e + ki I), saturated, with anti-windup.

    Parameters
    ----------
    errors : ndarray, shape (..., 3)
        X_e = (x_e, y_e, d_e) [px].
    integrator : ndarray, shape (..., 3)
        Integral of the channel errors (d_e, x_e, y_e) [px s].
    scale : ndarray, shape (..., 3)
        From `channel_scale`.
    kp, ki : ndarray, shape (..., 3)
        Gains on (x_e, y_e, d_e) [1/s, 1/s^2].
    limits : ndarray, shape (..., 3)
        |v|, |w|, |w_t| limits.
    dt : float
        Period [s].

    Returns
    -------
    command : ndarray, shape (..., 3)
        (v, w, w_t).
    integrator : ndarray, shape (..., 3)
        Updated; held where the output saturates in the direction of the error.
    """
    e = _channel_errors(errors)
    p, i = _channel_errors(kp), _channel_errors(ki)
    raw = scale * (p * e + i * integrator)
    command = np.clip(raw, -limits, limits)
    saturated = (np.abs(raw) > limits) & (np.sign(scale * e) == np.sign(raw))
    integrator = np.where(saturated, integrator, integrator + e * dt)
    return command, integrator


def pid_bumpless_integrator(
    command: NDArray[np.float64],
    errors: NDArray[np.float64],
    scale: NDArray[np.float64],
    kp: NDArray[np.float64],
    ki: NDArray[np.float64],
    limits: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The integrator that makes the fallback's first output equal `command` (bumpless entry).

    Solves scale (kp e + ki I) = clip(command, limits) for I; channels without integral
    action start at zero.

    Parameters
    ----------
    command : ndarray, shape (..., 3)
        The command applied just before the switch (v, w, w_t).
    errors : ndarray, shape (..., 3)
        X_e at the switch [px].
    scale, kp, ki, limits : ndarray, shape (..., 3)
        As for `pid_command`.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    e = _channel_errors(errors)
    p, i = _channel_errors(kp), _channel_errors(ki)
    target = np.clip(command, -limits, limits) / scale
    safe_i = np.where(i > 0, i, 1.0)
    return np.where(i > 0, (target - p * e) / safe_i, 0.0)
