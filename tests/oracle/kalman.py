"""A constant-velocity Kalman filter on the target's position, reconstructed from the features.

The law of eq. 12 needs the target's velocity V_f^t (in C_i), which the paper takes as known.
Here the features are mapped back to a 3-D position through the inverse of the diffeomorphism
(sec. II) and the robot's odometry (eq. 2 inverted), and filtered by a linear Kalman filter with
a white-noise-acceleration model. Its measurement covariance is the pixel noise carried through
the reconstruction's Jacobian, so depth (from d_x) is trusted less than bearing. A measurement
whose innovation fails a chi-square gate is rejected as an outlier.

All functions take a leading batch axis (one filter per trial).

The tests' numpy oracle of the compiled `tiltrack.estimation.tracker` (design notes, sec. 5).
"""

import numpy as np
from numpy.typing import NDArray

from tiltrack.geometry import rotation_world_to_camera
from tiltrack.model.projection import camera_from_features

__all__ = ["kalman_predict", "kalman_update", "position_covariance",
           "target_position_from_features"]


def target_position_from_features(
    features: NDArray[np.float64],
    robot_z: NDArray[np.float64],
    robot_x: NDArray[np.float64],
    heading: NDArray[np.float64],
    tilt: NDArray[np.float64],
    fx: NDArray[np.float64],
    fy: NDArray[np.float64],
    width: NDArray[np.float64],
    dy: NDArray[np.float64],
) -> NDArray[np.float64]:
    """World position (x, y, z) of the target from its features: eq. 2 inverted.

    X_t = X_m + R(phi, theta)^T (X_c + [0, dy, 0]^T), X_c from the inverse diffeomorphism.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    robot_z, robot_x, heading, tilt : ndarray, shape (...)
        The robot's pose (odometry) and tilt when the image was taken [m, m, rad, rad].
    fx, fy, width, dy : ndarray, shape (...)
        The controller's camera and target parameters.

    Returns
    -------
    ndarray, shape (..., 3)
        (x, y, z) [m] in the world frame; y is the height above the head centre.
    """
    f = np.asarray(features, float)
    x_c, y_c, z_c = camera_from_features(f[..., 0], f[..., 1], f[..., 2], fx, fy, width)
    cam = np.stack(np.broadcast_arrays(x_c, y_c + dy, z_c), axis=-1)
    rot = rotation_world_to_camera(tilt, heading)
    rel = np.einsum("...ji,...j->...i", rot, cam)  # R^T X
    base = np.stack(np.broadcast_arrays(robot_x, np.zeros_like(robot_x), robot_z), axis=-1)
    return np.asarray(rel + base, dtype=np.float64)


def position_covariance(
    features: NDArray[np.float64],
    heading: NDArray[np.float64],
    tilt: NDArray[np.float64],
    fx: NDArray[np.float64],
    fy: NDArray[np.float64],
    width: NDArray[np.float64],
    noise_px: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Covariance of `target_position_from_features` under independent pixel noise.

    R = (R_wc^T J) diag(sigma^2) (R_wc^T J)^T, J the Jacobian of the inverse diffeomorphism.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    heading, tilt : ndarray, shape (...)
        theta and phi [rad].
    fx, fy, width : ndarray, shape (...)
        Camera and target parameters.
    noise_px : ndarray, shape (...)
        Standard deviation of each feature's noise [px].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        [m^2].
    """
    f = np.asarray(features, float)
    x_i, y_i, d = f[..., 0], f[..., 1], f[..., 2]
    zero = np.zeros_like(d)
    # d(x_c, y_c, z_c) / d(x_i, y_i, d_x), from z_c = fx W / d, x_c = -x_i W / d, y_c = y_i z_c / fy.
    rows = [
        [-width / d, zero, x_i * width / d**2],
        [zero, fx * width / (fy * d), -y_i * fx * width / (fy * d**2)],
        [zero, zero, -fx * width / d**2],
    ]
    jac = np.stack([np.stack(np.broadcast_arrays(*row), axis=-1) for row in rows], axis=-2)
    world_jac = np.einsum("...ji,...jk->...ik", rotation_world_to_camera(tilt, heading), jac)
    sigma2 = np.asarray(noise_px, float)[..., None, None] ** 2
    return np.asarray(sigma2 * np.einsum("...ik,...jk->...ij", world_jac, world_jac),
                      dtype=np.float64)


def kalman_predict(
    state: NDArray[np.float64],
    covariance: NDArray[np.float64],
    dt: NDArray[np.float64],
    accel_std: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Constant-velocity prediction over dt with white-noise acceleration.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        (x, y, z, v_x, v_y, v_z).
    covariance : ndarray, shape (..., 6, 6)
    dt : ndarray, shape (...)
        Prediction time [s], >= 0.
    accel_std : ndarray, shape (...)
        Acceleration noise density's standard deviation [m/s^2].

    Returns
    -------
    state, covariance : ndarray
    """
    dt = np.asarray(dt, float)
    q = np.asarray(accel_std, float) ** 2
    eye = np.eye(3)
    one = np.ones_like(dt)[..., None, None]
    f = np.block([[eye * one, eye * dt[..., None, None]], [0 * eye * one, eye * one]])
    q11 = (q * dt**3 / 3)[..., None, None] * eye
    q12 = (q * dt**2 / 2)[..., None, None] * eye
    q22 = (q * dt)[..., None, None] * eye
    noise = np.block([[q11, q12], [q12, q22]])
    new_state = np.einsum("...ij,...j->...i", f, state)
    new_cov = np.einsum("...ij,...jk,...lk->...il", f, covariance, f) + noise
    return new_state, new_cov


def kalman_update(
    state: NDArray[np.float64],
    covariance: NDArray[np.float64],
    position: NDArray[np.float64],
    measurement_cov: NDArray[np.float64],
    gate: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """Update with a measured position, unless its innovation fails the gate.

    The first three state entries are the position (x, y, z); the state may hold anything
    after them (this serves the constant-velocity and the turn-rate filters).

    Parameters
    ----------
    state : ndarray, shape (..., m)
    covariance : ndarray, shape (..., m, m)
    position : ndarray, shape (..., 3)
        Reconstructed position [m].
    measurement_cov : ndarray, shape (..., 3, 3)
        Its covariance [m^2].
    gate : ndarray, shape (...)
        Largest accepted squared Mahalanobis distance of the innovation.

    Returns
    -------
    state, covariance : ndarray
        Updated where accepted, unchanged elsewhere.
    accepted : ndarray of bool, shape (...)
    distance2 : ndarray, shape (...)
        Squared Mahalanobis distance of the innovation.
    """
    m = state.shape[-1]
    innovation = position - state[..., :3]
    s = covariance[..., :3, :3] + measurement_cov
    s_inv = np.linalg.inv(s)
    distance2 = np.einsum("...i,...ij,...j->...", innovation, s_inv, innovation)
    accepted = distance2 <= gate
    gain = np.einsum("...ij,...jk->...ik", covariance[..., :, :3], s_inv)  # P H^T S^-1
    new_state = state + np.einsum("...ij,...j->...i", gain, innovation)
    # Joseph form keeps P symmetric and positive definite in floating point.
    h = np.zeros((3, m))
    h[:, :3] = np.eye(3)
    i_kh = np.eye(m) - gain @ h
    new_cov = (np.einsum("...ij,...jk,...lk->...il", i_kh, covariance, i_kh)
               + np.einsum("...ij,...jk,...lk->...il", gain, measurement_cov, gain))
    keep = ~accepted
    new_state = np.where(keep[..., None], state, new_state)
    new_cov = np.where(keep[..., None, None], covariance, new_cov)
    return new_state, new_cov, accepted, distance2
