"""Camera-frame coordinates of the target (eq. 2) and the image features X_i = (x_i, y_i, d_x).

All functions are pure and branch-free: they take scalars or arrays with any leading batch axes
(broadcast together) and are compiled into the closed-loop kernels (see `tiltrack._jit`).
The robot's head centre is the world's height origin (y_f^m = 0, eq. 1).
"""

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiltrack._jit import Real, kernel_math

__all__ = [
    "MIN_DEPTH",
    "box_from_features",
    "camera_coordinates",
    "camera_coordinates_rotated",
    "camera_from_features",
    "features_from_box",
    "features_from_box_edges",
    "features_from_camera",
    "features_in_image",
    "pixel_from_features",
]

MIN_DEPTH = 0.05
"""[m]: a target closer to the camera than this gives no detection and no prediction."""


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
    return camera_coordinates_rotated(robot_z, robot_x, np.sin(heading), np.cos(heading),
                                      np.sin(tilt), np.cos(tilt), target_x, target_y, target_z,
                                      dy)


@kernel_math
def camera_coordinates_rotated(
    robot_z: Real,
    robot_x: Real,
    sin_heading: Real,
    cos_heading: Real,
    sin_tilt: Real,
    cos_tilt: Real,
    target_x: Real,
    target_y: Real,
    target_z: Real,
    dy: Real,
) -> tuple[Real, Real, Real]:
    """`camera_coordinates` (eq. 2) from the sines and cosines of theta and phi, for a caller
    that holds them already (the loop's plant reuses its heading's for the arc).

    Parameters
    ----------
    robot_z, robot_x : float or ndarray
        Robot head-centre position on the ground plane [m].
    sin_heading, cos_heading : float or ndarray
        sin theta and cos theta.
    sin_tilt, cos_tilt : float or ndarray
        sin phi and cos phi.
    target_x, target_y, target_z : float or ndarray
        Target centre in the world frame [m].
    dy : float or ndarray
        Head-centre-to-camera distance delta y [m].

    Returns
    -------
    x_c, y_c, z_c : ndarray
        Camera-frame coordinates [m].
    """
    rel_x = target_x - robot_x
    rel_y = target_y
    rel_z = target_z - robot_z
    st, ct, sp, cp = sin_heading, cos_heading, sin_tilt, cos_tilt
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


def features_in_image(features: NDArray[np.float64], cx: ArrayLike, cy: ArrayLike,
                      width: ArrayLike, height: ArrayLike) -> NDArray[np.bool_]:
    """Whether the centroid of each feature vector lies inside the image, with d_x > 0.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px]; NaN compares as outside.
    cx, cy : array_like
        Principal point [px].
    width, height : array_like
        Image size [px].

    Returns
    -------
    ndarray of bool, shape (...)
    """
    u = np.asarray(cx, float) + features[..., 0]
    v = np.asarray(cy, float) - features[..., 1]
    return np.asarray((u >= 0) & (u <= np.asarray(width, float)) & (v >= 0)
                      & (v <= np.asarray(height, float)) & (features[..., 2] > 0))


def box_from_features(features: NDArray[np.float64], cx: ArrayLike, cy: ArrayLike, fx: ArrayLike,
                      fy: ArrayLike) -> NDArray[np.float64]:
    """The target's bounding box (left, top, width, height) in pixels from its features.

    The box is centred on (u, v) = (c_x + x_i, c_y - y_i), d_x wide and d_x f_y / f_x high: a
    target as tall as it is wide, seen through pixels that may not be square.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    cx, cy, fx, fy : array_like
        Principal point and focal lengths [px].

    Returns
    -------
    ndarray, shape (..., 4)
    """
    f = np.asarray(features, float)
    cx_, cy_ = np.asarray(cx, float), np.asarray(cy, float)
    height = f[..., 2] * np.asarray(fy, float) / np.asarray(fx, float)
    left = cx_ + f[..., 0] - 0.5 * f[..., 2]
    top = cy_ - f[..., 1] - 0.5 * height
    return np.stack([left, top, f[..., 2], height], axis=-1)


@kernel_math
def features_from_box_edges(left: Real, top: Real, width: Real, height: Real, cx: Real,
                            cy: Real) -> tuple[Real, Real, Real]:
    """(x_i, y_i, d_x) of a bounding box given by its edges: its centre in the paper's
    convention (x right, y up from the principal point) and its width.

    Parameters
    ----------
    left, top, width, height : float or ndarray
        The box [px].
    cx, cy : float or ndarray
        Principal point [px].

    Returns
    -------
    x_i, y_i, d_x : float or ndarray
    """
    return left + 0.5 * width - cx, cy - (top + 0.5 * height), width


def features_from_box(box: NDArray[np.float64], cx: ArrayLike, cy: ArrayLike
                      ) -> NDArray[np.float64]:
    """(x_i, y_i, d_x) of a bounding box: its centre in the paper's convention and its width.

    Parameters
    ----------
    box : ndarray, shape (..., 4)
        (left, top, width, height) [px].
    cx, cy : array_like
        Principal point [px].

    Returns
    -------
    ndarray, shape (..., 3)
    """
    b = np.asarray(box, float)
    cx_, cy_ = np.asarray(cx, float), np.asarray(cy, float)
    return np.stack(np.broadcast_arrays(*features_from_box_edges(
        b[..., 0], b[..., 1], b[..., 2], b[..., 3], cx_, cy_)), axis=-1)
