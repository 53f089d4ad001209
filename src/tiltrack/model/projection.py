"""Camera-frame coordinates of the target (eq. 2) and the image features X_i = (x_i, y_i, d_x).

All functions are pure and branch-free: they take scalars or arrays with any leading batch axes
(broadcast together) and are compiled into the closed-loop kernels (see `tiltrack._jit`).
The robot's head centre is the world's height origin (y_f^m = 0, eq. 1).
"""

import numpy as np

from tiltrack._jit import Real, kernel_math

__all__ = [
    "camera_coordinates",
    "camera_from_features",
    "features_from_camera",
    "pixel_from_features",
]


@kernel_math
def camera_coordinates(
    robot_z: Real,
    robot_x: Real,
    heading: Real,
    tilt: Real,
    target_x: Real,
    target_y: Real,
    target_z: Real,
    dy: Real,
) -> tuple[Real, Real, Real]:
    """Target position in the camera frame, X_c = R(phi, theta)(X_t - X_m) - [0, dy, 0]^T (eq. 2).

    Parameters
    ----------
    robot_z, robot_x : float or ndarray
        Robot head-centre position on the ground plane [m].
    heading : float or ndarray
        Robot heading theta [rad].
    tilt : float or ndarray
        Camera tilt phi [rad].
    target_x, target_y, target_z : float or ndarray
        Target centre in the world frame [m]; `target_y` is its height above the head centre.
    dy : float or ndarray
        Distance from the head centre to the camera along the camera's y axis [m] (delta y).

    Returns
    -------
    x_c, y_c, z_c : ndarray
        Camera-frame coordinates [m]; z_c is the depth along the optical axis.
    """
    rel_x = target_x - robot_x
    rel_y = target_y
    rel_z = target_z - robot_z
    st, ct = np.sin(heading), np.cos(heading)
    sp, cp = np.sin(tilt), np.cos(tilt)
    x_c = ct * rel_x - st * rel_z
    y_c = -sp * st * rel_x + cp * rel_y - sp * ct * rel_z - dy
    z_c = cp * st * rel_x + sp * rel_y + cp * ct * rel_z
    return x_c, y_c, z_c


@kernel_math
def features_from_camera(
    x_c: Real, y_c: Real, z_c: Real, fx: Real, fy: Real, width: Real
) -> tuple[Real, Real, Real]:
    """The diffeomorphism X_i = [-k_x x_c, k_y y_c, k_x W], k_x = f_x/z_c, k_y = f_y/z_c (sec. II).

    Parameters
    ----------
    x_c, y_c, z_c : float or ndarray
        Target centre in the camera frame [m], z_c > 0.
    fx, fy : float or ndarray
        Focal lengths [px].
    width : float or ndarray
        Target width W [m].

    Returns
    -------
    x_i, y_i, d_x : ndarray
        Centroid offset from the principal point (x_i to the image's right, y_i up) and apparent
        width [px].
    """
    k_x = fx / z_c
    k_y = fy / z_c
    return -k_x * x_c, k_y * y_c, k_x * width


def camera_from_features(
    x_i: Real, y_i: Real, d_x: Real, fx: Real, fy: Real, width: Real
) -> tuple[Real, Real, Real]:
    """Inverse of the diffeomorphism: z_c = f_x W / d_x, x_c = -x_i W / d_x, y_c = y_i z_c / f_y.

    Parameters
    ----------
    x_i, y_i, d_x : float or ndarray
        Image features [px], d_x > 0.
    fx, fy : float or ndarray
        Focal lengths [px].
    width : float or ndarray
        Target width W [m].

    Returns
    -------
    x_c, y_c, z_c : ndarray
        Target centre in the camera frame [m].
    """
    z_c = fx * width / d_x
    return -x_i * width / d_x, y_i * z_c / fy, z_c


def pixel_from_features(
    x_i: Real, y_i: Real, cx: Real, cy: Real
) -> tuple[Real, Real]:
    """Pixel coordinates of the centroid: u = c_x + x_i, v = c_y - y_i (image rows grow down).

    Parameters
    ----------
    x_i, y_i : float or ndarray
        Features [px].
    cx, cy : float or ndarray
        Principal point [px].

    Returns
    -------
    u, v : ndarray
        Column and row [px].
    """
    return cx + x_i, cy - y_i


