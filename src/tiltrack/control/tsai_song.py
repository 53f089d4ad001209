"""The pole-placement tracking law of Theorem 1: u = B_i^-1 (K X_e - A_i X_f - C_i) (eq. 8/12).

K = diag(rho_1 beta_1 + A1, rho_2 beta_2 + A2, rho_3 beta_3 + A1), so that with an exact model the
image errors obey dX_e/dt = -diag(rho_i beta_i) X_e (eq. 9).
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tiltrack._jit import Real, kernel_math
from tiltrack.control.modes import STATUS_OK, STATUS_STOPPED
from tiltrack.model.image_model import (
    image_model_entries_rotated,
    signed_singularity_index_rotated,
)

__all__ = ["LawOutput", "law_accepted", "tsai_song_command", "tsai_song_law",
           "tsai_song_law_rotated"]



@kernel_math
def tsai_song_law(
    x_i: Real,
    y_i: Real,
    d_x: Real,
    tilt: Real,
    heading: Real,
    target_vx: Real,
    target_vy: Real,
    target_vz: Real,
    desired_x: Real,
    desired_y: Real,
    desired_d: Real,
    rate_x: Real,
    rate_y: Real,
    rate_d: Real,
    fx: Real,
    fy: Real,
    width: Real,
    dy: Real,
) -> tuple[Real, Real, Real, Real, Real]:
    """The raw law of eq. 12, solved by Cramer's rule (branch-free, any batch shape).

    Parameters
    ----------
    x_i, y_i, d_x : float or ndarray
        Measured features [px].
    tilt, heading : float or ndarray
        phi and theta [rad].
    target_vx, target_vy, target_vz : float or ndarray
        Target velocity (world frame) used as feed-forward [m/s].
    desired_x, desired_y, desired_d : float or ndarray
        Desired features X_f [px].
    rate_x, rate_y, rate_d : float or ndarray
        Closed-loop decay rates rho_i beta_i [1/s] (eq. 9).
    fx, fy, width, dy : float or ndarray
        The controller's camera and target parameters.

    Returns
    -------
    v, w, w_t : float or ndarray
        Linear [m/s], angular [rad/s] and tilt [rad/s] velocity. Not finite where det B_i = 0.
    det : float or ndarray
        det B_i, from the same entries the solve used.
    si : float or ndarray
        Singularity index [px] (eq. 11).
    """
    return tsai_song_law_rotated(x_i, y_i, d_x, np.sin(tilt), np.cos(tilt), np.sin(heading),
                                 np.cos(heading), target_vx, target_vy, target_vz, desired_x,
                                 desired_y, desired_d, rate_x, rate_y, rate_d, fx, fy, width, dy)


@kernel_math
def tsai_song_law_rotated(
    x_i: Real,
    y_i: Real,
    d_x: Real,
    sin_tilt: Real,
    cos_tilt: Real,
    sin_heading: Real,
    cos_heading: Real,
    target_vx: Real,
    target_vy: Real,
    target_vz: Real,
    desired_x: Real,
    desired_y: Real,
    desired_d: Real,
    rate_x: Real,
    rate_y: Real,
    rate_d: Real,
    fx: Real,
    fy: Real,
    width: Real,
    dy: Real,
) -> tuple[Real, Real, Real, Real, Real]:
    """`tsai_song_law` (eq. 12) from the sines and cosines of phi and theta (the controller
    step's, computed once for all its equations).

    Parameters
    ----------
    x_i, y_i, d_x : float or ndarray
        Measured features [px].
    sin_tilt, cos_tilt, sin_heading, cos_heading : float or ndarray
        sin phi, cos phi, sin theta, cos theta.
    target_vx, target_vy, target_vz : float or ndarray
        Target velocity (world frame) used as feed-forward [m/s].
    desired_x, desired_y, desired_d : float or ndarray
        Desired features X_f [px].
    rate_x, rate_y, rate_d : float or ndarray
        Closed-loop decay rates rho_i beta_i [1/s] (eq. 9).
    fx, fy, width, dy : float or ndarray
        The controller's camera and target parameters.

    Returns
    -------
    v, w, w_t, det, si : float or ndarray
        As `tsai_song_law`.
    """
    a1, a2, b11, b12, b13, b21, b22, b23, b31, b32, b33, c1, c2, c3 = image_model_entries_rotated(
        x_i, y_i, d_x, sin_tilt, cos_tilt, sin_heading, cos_heading, target_vx, target_vy,
        target_vz, fx, fy, width, dy)
    e_x, e_y, e_d = desired_x - x_i, desired_y - y_i, desired_d - d_x  # eq. 6
    r1 = (rate_x + a1) * e_x - a1 * desired_x - c1
    r2 = (rate_y + a2) * e_y - a2 * desired_y - c2
    r3 = (rate_d + a1) * e_d - a1 * desired_d - c3
    # Cofactors of B_i; det = b11 m11 + b12 m12 + b13 m13.
    m11 = b22 * b33 - b23 * b32
    m12 = b23 * b31 - b21 * b33
    m13 = b21 * b32 - b22 * b31
    det = b11 * m11 + b12 * m12 + b13 * m13
    v = (r1 * m11 + b12 * (b23 * r3 - r2 * b33) + b13 * (r2 * b32 - b22 * r3)) / det
    w = (b11 * (r2 * b33 - b23 * r3) + r1 * m12 + b13 * (b21 * r3 - r2 * b31)) / det
    w_t = (b11 * (b22 * r3 - r2 * b32) + b12 * (r2 * b31 - b21 * r3) + r1 * m13) / det
    si = np.abs(signed_singularity_index_rotated(y_i, d_x, sin_tilt, cos_tilt, fx, fy, width,
                                                 dy))
    return v, w, w_t, det, si




@kernel_math
def law_accepted(v: Real, w: Real, w_t: Real, si: Real, min_si: Real) -> Real:
    """The safe-stop rule: the law's command is used only where it is finite and SI >= min_si.

    Everywhere else the robot is stopped (`STATUS_STOPPED`): the one rule of the controller
    (`tiltrack.control.controller`), the ideal loop's continuous hold and `tsai_song_command`.

    Parameters
    ----------
    v, w, w_t : float or ndarray
        The law's command (eq. 12).
    si : float or ndarray
        SI of eq. 11 [px]; NaN (no features) refuses.
    min_si : float or ndarray
        The threshold [px].

    Returns
    -------
    bool or ndarray of bool
    """
    return np.isfinite(v) & np.isfinite(w) & np.isfinite(w_t) & (si >= min_si)


@dataclass(frozen=True)
class LawOutput:
    """Commands and diagnostics of `tsai_song_command`, each with the batch shape.

    Attributes
    ----------
    command : ndarray, shape (..., 3)
        (v, w, w_t) actually to apply; zero where `status` is STATUS_STOPPED.
    det_b : ndarray
        det B_i.
    si : ndarray
        Singularity index [px].
    status : ndarray of int
        STATUS_OK or STATUS_STOPPED.
    """

    command: NDArray[np.float64]
    det_b: NDArray[np.float64]
    si: NDArray[np.float64]
    status: NDArray[np.int64]


def tsai_song_command(
    features: NDArray[np.float64],
    tilt: Real,
    heading: Real,
    target_velocity: NDArray[np.float64],
    desired: NDArray[np.float64],
    rates: NDArray[np.float64],
    fx: Real,
    fy: Real,
    width: Real,
    dy: Real,
    min_si: float = 0.0,
) -> LawOutput:
    """Eq. 12 on arrays with a leading batch axis, with the safe stop.

    Where the law's command is not finite, or SI < `min_si`, the command is replaced by zero
    (the robot stops) and the status says so: the controller never emits NaN or inf.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    tilt, heading : float or ndarray, shape (...)
        phi and theta [rad].
    target_velocity : ndarray, shape (..., 3)
        Target velocity feed-forward [m/s].
    desired : ndarray, shape (3,) or (..., 3)
        X_f [px].
    rates : ndarray, shape (3,) or (..., 3)
        rho_i beta_i [1/s].
    fx, fy, width, dy : float or ndarray
        Controller parameters.
    min_si : float
        SI threshold [px] below which the robot stops.

    Returns
    -------
    LawOutput
    """
    f = np.asarray(features, float)
    vel = np.asarray(target_velocity, float)
    xf = np.asarray(desired, float)
    k = np.asarray(rates, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        v, w, w_t, det, si = tsai_song_law(
            f[..., 0], f[..., 1], f[..., 2], tilt, heading, vel[..., 0], vel[..., 1], vel[..., 2],
            xf[..., 0], xf[..., 1], xf[..., 2], k[..., 0], k[..., 1], k[..., 2], fx, fy, width, dy,
        )
    u = np.stack(np.broadcast_arrays(v, w, w_t), axis=-1)
    ok = np.broadcast_to(law_accepted(v, w, w_t, np.asarray(si), min_si), u.shape[:-1])
    u = np.where(ok[..., None], u, 0.0)
    status = np.where(ok, STATUS_OK, STATUS_STOPPED).astype(np.int64)
    return LawOutput(u, np.asarray(det, float), np.asarray(si, float), status)
