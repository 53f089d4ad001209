"""A turn-rate (coordinated-turn) extended Kalman filter for targets that drive like robots.

A constant-velocity model lags a target on a circle: its velocity turns at the target's turn
rate, and the filter sees that as an unmodelled acceleration. This filter's state is

    (x, y, z, v_y, psi, s, omega)

position [m], vertical speed [m/s], ground heading psi (from +z toward +x, like the robots'
theta) [rad], ground speed s [m/s] and turn rate omega [rad/s]; on the ground plane it moves on
the unicycle arc of eq. 1 (`unicycle_arc`), so a target on the paper's circle has no model error.
Noise enters as piecewise-constant accelerations along the path and of the turn rate. It is
started from a converged constant-velocity filter (`turn_rate_from_constant_velocity`), since
the heading is undefined until the target has been seen moving. The measurement is the
reconstructed position, the update `kalman_update`. All functions take a leading batch axis.

The tests' numpy oracle of the compiled `tiltrack.estimation.tracker` (design notes, sec. 5).
"""

import numpy as np
from numpy.typing import NDArray

from tiltrack.model.kinematics import SERIES_BELOW, unicycle_arc

__all__ = ["turn_rate_from_constant_velocity", "turn_rate_jacobian", "turn_rate_predict",
           "turn_rate_propagate", "turn_rate_velocity"]



def turn_rate_propagate(state: NDArray[np.float64], dt: NDArray[np.float64]
                        ) -> NDArray[np.float64]:
    """The state after dt without noise: the unicycle arc on the ground, constant v_y.

    Parameters
    ----------
    state : ndarray, shape (..., 7)
    dt : ndarray, shape (...)
        [s].

    Returns
    -------
    ndarray, shape (..., 7)
    """
    x, y, z, vy, psi, s, w = (state[..., i] for i in range(7))
    z1, x1, psi1 = unicycle_arc(z, x, psi, s, w, dt)
    return np.stack(np.broadcast_arrays(x1, y + vy * dt, z1, vy, psi1, s, w), axis=-1)


def turn_rate_jacobian(state: NDArray[np.float64], dt: NDArray[np.float64]
                       ) -> NDArray[np.float64]:
    """d turn_rate_propagate(state, dt) / d state, in closed form.

    The arc's chord is c = s dt sin(h) / h, h = omega dt / 2, along the mid-arc heading psi + h;
    d(sin h / h)/dh = (h cos h - sin h) / h^2 is taken from its series -h/3 + h^3/30 - h^5/840
    + h^7/45360 where |h| < 0.1: the closed form cancels toward its removable 0/0 at h = 0, and
    the series' next term is below 1e-14 of the sum there.

    Parameters
    ----------
    state : ndarray, shape (..., 7)
        (x, y, z, v_y, psi, s, omega).
    dt : ndarray, shape (...)
        [s].

    Returns
    -------
    ndarray, shape (..., 7, 7)
    """
    dt = np.asarray(dt, float)
    psi, s, w = state[..., 4], state[..., 5], state[..., 6]
    h = 0.5 * w * dt
    small = np.abs(h) < SERIES_BELOW
    safe = np.where(small, 1.0, h)
    sinc = np.sinc(h / np.pi)
    h2 = h * h
    dsinc = np.where(small, h * (-1.0 / 3.0 + h2 * (1.0 / 30.0 + h2 * (-1.0 / 840.0 + h2 / 45360.0))),
                     (safe * np.cos(safe) - np.sin(safe)) / safe**2)
    chord = s * dt * sinc
    d_chord_ds = dt * sinc
    d_chord_dw = s * dt * dsinc * 0.5 * dt
    mid = psi + h
    sm, cm = np.sin(mid), np.cos(mid)
    jac = np.zeros((*np.shape(h), 7, 7))
    for i in range(7):
        jac[..., i, i] = 1.0
    jac[..., 1, 3] = dt                                      # y + v_y dt
    jac[..., 0, 4], jac[..., 2, 4] = chord * cm, -chord * sm  # x, z by psi
    jac[..., 0, 5], jac[..., 2, 5] = d_chord_ds * sm, d_chord_ds * cm
    jac[..., 0, 6] = d_chord_dw * sm + chord * cm * 0.5 * dt
    jac[..., 2, 6] = d_chord_dw * cm - chord * sm * 0.5 * dt
    jac[..., 4, 6] = dt                                      # psi + omega dt
    return jac


def turn_rate_velocity(state: NDArray[np.float64]) -> NDArray[np.float64]:
    """(v_x, v_y, v_z) [m/s] of a turn-rate state.

    Parameters
    ----------
    state : ndarray, shape (..., 7)
        (x, y, z, v_y, psi, s, omega).

    Returns
    -------
    ndarray, shape (..., 3)
    """
    psi, s = state[..., 4], state[..., 5]
    return np.stack([s * np.sin(psi), state[..., 3], s * np.cos(psi)], axis=-1)


def turn_rate_predict(
    state: NDArray[np.float64],
    covariance: NDArray[np.float64],
    dt: NDArray[np.float64],
    accel_std: NDArray[np.float64],
    turn_accel_std: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """EKF prediction over dt: the state on the arc, the covariance through its Jacobian.

    Parameters
    ----------
    state : ndarray, shape (..., 7)
    covariance : ndarray, shape (..., 7, 7)
    dt : ndarray, shape (...)
        [s], >= 0.
    accel_std : ndarray, shape (...)
        Along-path and vertical acceleration noise [m/s^2].
    turn_accel_std : ndarray, shape (...)
        Turn-rate acceleration noise [rad/s^2].

    Returns
    -------
    state, covariance : ndarray
    """
    dt = np.asarray(dt, float)
    new_state = turn_rate_propagate(state, dt)
    jac = turn_rate_jacobian(state, dt)
    psi = state[..., 4]
    half = 0.5 * dt**2
    zero = np.zeros_like(dt)
    # Noise inputs: along-path acceleration, turn acceleration, vertical acceleration.
    gamma = np.stack([
        np.stack([half * np.sin(psi), zero, zero], axis=-1),
        np.stack([zero, zero, half], axis=-1),
        np.stack([half * np.cos(psi), zero, zero], axis=-1),
        np.stack([zero, zero, dt], axis=-1),
        np.stack([zero, half, zero], axis=-1),
        np.stack([dt, zero, zero], axis=-1),
        np.stack([zero, dt, zero], axis=-1),
    ], axis=-2)
    a2, t2 = np.asarray(accel_std, float) ** 2, np.asarray(turn_accel_std, float) ** 2
    noise_var = np.stack(np.broadcast_arrays(a2, t2, a2), axis=-1)
    q = np.einsum("...ik,...k,...jk->...ij", gamma, noise_var, gamma)
    new_cov = np.einsum("...ij,...jk,...lk->...il", jac, covariance, jac) + q
    return new_state, new_cov


def turn_rate_from_constant_velocity(
    state: NDArray[np.float64],
    covariance: NDArray[np.float64],
    turn_rate_std: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Start a turn-rate filter from a constant-velocity one (omega = 0, its own variance).

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        (x, y, z, v_x, v_y, v_z) of the constant-velocity filter.
    covariance : ndarray, shape (..., 6, 6)
    turn_rate_std : ndarray, shape (...)
        Prior standard deviation of omega [rad/s].

    Returns
    -------
    state, covariance : ndarray, shapes (..., 7) and (..., 7, 7)
    """
    vx, vz = state[..., 3], state[..., 5]
    s = np.hypot(vx, vz)
    safe = np.where(s > 0, s, 1.0)
    psi = np.arctan2(vx, vz)
    new_state = np.stack([state[..., 0], state[..., 1], state[..., 2], state[..., 4], psi, s,
                          np.zeros_like(s)], axis=-1)
    # d(new)/d(old) for the carried entries; omega is new and independent.
    jac = np.zeros((*state.shape[:-1], 7, 6))
    jac[..., 0, 0] = jac[..., 1, 1] = jac[..., 2, 2] = jac[..., 3, 4] = 1.0
    jac[..., 4, 3], jac[..., 4, 5] = vz / safe**2, -vx / safe**2
    jac[..., 5, 3], jac[..., 5, 5] = vx / safe, vz / safe
    new_cov = np.einsum("...ij,...jk,...lk->...il", jac, covariance, jac)
    new_cov[..., 6, 6] = np.asarray(turn_rate_std, float) ** 2
    return new_state, new_cov
