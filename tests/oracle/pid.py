"""The PID fallback used near the singular set (eq. 10), where B_i loses rank.

det B_i = 0 where the target is level with the head centre along the heading (design notes,
sec. 1): directly above it, the range and the bearing no longer respond to v and w, and only
the tilt still moves the target in the image. So near the singular set the fallback gives up the
range and regulates, instead, the singularity margin. Eq. 11 before its absolute value is

    f_y - (y_i + S d_x) tan(phi) = f_y l / (z_c cos(phi)),

l the target's forward distance from the head centre along the heading. The v channel drives
this signed SI toward the supervisor's hand-back threshold SI*, through the error
(SI - SI*) z_c / f_y [m] (the margin as a distance at the target's range): v = kp (SI - SI*)
z_c / f_y backs the robot away from under the target until the law can take over again. The bearing and the
height stay on PI loops, x_e on the turn rate w (B_i[0,1] ~ f_x) and y_e on the tilt rate w_t
(B_i[1,2] ~ -f_y), normalised by those entries so each error decays at about kp where its
channel is well conditioned. Integrators start at zero (the loop blends the commands for a
bumpless switch) and are held (anti-windup) while an output saturates or pushes a joint into
its end stop. All functions take a leading batch axis; channels are in the order
of the inputs they drive: (l, x_e, y_e) -> (v, w, w_t).

The tests' numpy oracle of the compiled `tiltrack.control.laws` (design notes, sec. 5).
"""

import numpy as np
from numpy.typing import NDArray

from tiltrack.model.image_model import signed_singularity_index

__all__ = ["fallback_errors", "pid_command"]


def fallback_errors(
    features: NDArray[np.float64],
    tilt: NDArray[np.float64],
    desired: NDArray[np.float64],
    si_goal: NDArray[np.float64],
    fx: NDArray[np.float64],
    fy: NDArray[np.float64],
    width: NDArray[np.float64],
    dy: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The fallback's channel errors and the factors that turn them into inputs.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    tilt : ndarray, shape (...)
        phi [rad].
    desired : ndarray, shape (..., 3)
        X_f [px].
    si_goal : ndarray, shape (...)
        SI [px] whose forward distance the v channel regulates to.
    fx, fy, width, dy : ndarray, shape (...)
        Nominal camera and target parameters.

    Returns
    -------
    errors : ndarray, shape (..., 3)
        ((SI - SI*) z_c / f_y [m], x_e [px], y_e [px]).
    scale : ndarray, shape (..., 3)
        Input per unit of kp * error: (1, 1 / f_x, -1 / f_y).
    """
    f = np.asarray(features, float)
    z_c = fx * width / f[..., 2]
    signed_si = signed_singularity_index(f[..., 1], f[..., 2], tilt, fx, fy, width, dy)
    margin = (signed_si - si_goal) * z_c / fy
    e = np.asarray(desired, float) - f
    errors = np.stack(np.broadcast_arrays(margin, e[..., 0], e[..., 1]), axis=-1)
    one = np.ones_like(np.asarray(margin))
    scale = np.stack(np.broadcast_arrays(one, 1.0 / fx * one, -1.0 / fy * one), axis=-1)
    return errors, scale


def pid_command(
    errors: NDArray[np.float64],
    integrator: NDArray[np.float64],
    scale: NDArray[np.float64],
    kp: NDArray[np.float64],
    ki: NDArray[np.float64],
    limits: NDArray[np.float64],
    dt: float,
    blocked: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One step of the fallback: u = scale (kp e + ki I), saturated, with anti-windup.

    Parameters
    ----------
    errors : ndarray, shape (..., 3)
        Channel errors from `fallback_errors`.
    integrator : ndarray, shape (..., 3)
        Their integrals.
    scale : ndarray, shape (..., 3)
        From `fallback_errors`.
    kp, ki : ndarray, shape (..., 3)
        Gains per channel [1/s, 1/s^2].
    limits : ndarray, shape (..., 3)
        |v|, |w|, |w_t| limits.
    dt : float
        Period [s].
    blocked : ndarray, shape (..., 3), optional
        +1 where an input cannot go further up (a joint at its upper end stop), -1 where it
        cannot go further down, 0 elsewhere: an output pushing into a stop holds its integrator.

    Returns
    -------
    command : ndarray, shape (..., 3)
        (v, w, w_t).
    integrator : ndarray, shape (..., 3)
        Updated; held where the output saturates in the direction of the error.
    """
    raw = scale * (kp * errors + ki * integrator)
    command = np.clip(raw, -limits, limits)
    saturated = (np.abs(raw) > limits) & (np.sign(scale * errors) == np.sign(raw))
    if blocked is not None:
        saturated = saturated | ((blocked != 0) & (np.sign(raw) == blocked))
    integrator = np.where(saturated, integrator, integrator + errors * dt)
    return command, integrator

