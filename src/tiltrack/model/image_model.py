"""The image-space LTV model dX_i/dt = A_i X_i + B_i u + C_i (eq. 5), its error form (eq. 7),
det B_i and the singularity index (eq. 10-11).

Everything is computed from the features, the tilt, the heading and the target velocity: with
z_c = f_x W / d_x, k_x = d_x / W and k_y = f_y d_x / (f_x W) (design notes, sec. 1). The entry
functions are pure and branch-free (scalars or arrays with batch axes); `image_model_matrices`
assembles them into arrays with a leading batch axis.
"""

import numpy as np
from numpy.typing import NDArray

from tiltrack._jit import Real, kernel_math

__all__ = [
    "det_b",
    "error_rate",
    "image_model_entries",
    "image_model_entries_rotated",
    "image_model_matrices",
    "signed_singularity_index",
    "signed_singularity_index_rotated",
    "singularity_index",
]

ModelEntries = tuple[Real, Real, Real, Real, Real, Real, Real, Real, Real, Real, Real, Real, Real, Real]


@kernel_math
def image_model_entries(
    x_i: Real,
    y_i: Real,
    d_x: Real,
    tilt: Real,
    heading: Real,
    target_vx: Real,
    target_vy: Real,
    target_vz: Real,
    fx: Real,
    fy: Real,
    width: Real,
    dy: Real,
) -> ModelEntries:
    """Entries of A_i = diag(A1, A2, A1), B_i and C_i of eq. 5, written as printed in the paper.

    Parameters
    ----------
    x_i, y_i, d_x : float or ndarray
        Features [px].
    tilt, heading : float or ndarray
        phi and theta [rad].
    target_vx, target_vy, target_vz : float or ndarray
        Target velocity V_f^t in the world frame [m/s].
    fx, fy : float or ndarray
        Focal lengths [px].
    width : float or ndarray
        Target width W [m].
    dy : float or ndarray
        Head-centre-to-camera distance delta y [m].

    Returns
    -------
    tuple
        (A1, A2, B11, B12, B13, B21, B22, B23, B31, B32, B33, C1, C2, C3); B columns act on
        u = (v, w, w_t). Units: A [1/s]; B [px/m], [px/rad], [px/rad]; C [px/s].
    """
    return image_model_entries_rotated(x_i, y_i, d_x, np.sin(tilt), np.cos(tilt), np.sin(heading),
                                       np.cos(heading), target_vx, target_vy, target_vz, fx, fy,
                                       width, dy)


@kernel_math
def image_model_entries_rotated(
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
    fx: Real,
    fy: Real,
    width: Real,
    dy: Real,
) -> ModelEntries:
    """`image_model_entries` (eq. 5) from the sines and cosines of phi and theta, for a caller
    that holds them (the controller step computes each once for all its equations).

    Parameters
    ----------
    x_i, y_i, d_x : float or ndarray
        Features [px].
    sin_tilt, cos_tilt, sin_heading, cos_heading : float or ndarray
        sin phi, cos phi, sin theta, cos theta.
    target_vx, target_vy, target_vz : float or ndarray
        Target velocity V_f^t in the world frame [m/s].
    fx, fy, width, dy : float or ndarray
        Camera and target parameters.

    Returns
    -------
    tuple
        As `image_model_entries`.
    """
    k_x = d_x / width
    k_y = fy * d_x / (fx * width)
    sp, cp, st, ct = sin_tilt, cos_tilt, sin_heading, cos_heading
    # Target velocity along the optical axis (third row of R(phi, theta)).
    axial = target_vx * cp * st + target_vy * sp + target_vz * cp * ct
    a1 = -k_x / fx * axial
    a2 = -k_y / fy * axial
    head_y = k_y * dy + y_i  # image height of the head centre's level, k_y dy + y_i
    b11 = k_x / fx * x_i * cp
    b12 = (x_i**2 + fx**2) / fx * cp - fx / fy * head_y * sp
    b13 = -x_i * head_y / fy
    b21 = k_y * (sp + y_i / fy * cp)
    b22 = fy / fx * x_i * (sp + y_i / fy * cp)
    b23 = -(y_i**2 + fy**2 + k_y * y_i * dy) / fy
    b31 = k_x / fx * d_x * cp
    b32 = x_i * d_x / fx * cp
    b33 = -d_x * head_y / fy
    c1 = k_x * (target_vz * st - target_vx * ct)
    c2 = k_y * (target_vy * cp - target_vx * sp * st - target_vz * sp * ct)
    c3 = 0.0 * d_x
    return a1, a2, b11, b12, b13, b21, b22, b23, b31, b32, b33, c1, c2, c3


def det_b(x_i: Real, y_i: Real, d_x: Real, tilt: Real, fx: Real, fy: Real, width: Real, dy: Real) -> Real:
    """det B_i in closed form: -(f_y d_x^2 / W) (cos phi - (y_i + S d_x) sin phi / f_y)^2.

    A perfect square, so it never changes sign; it vanishes exactly on the set of eq. 10
    (design notes, sec. 1). S = f_y dy / (f_x W).

    Parameters
    ----------
    x_i, y_i, d_x : float or ndarray
        Features [px]; det B_i does not depend on x_i.
    tilt : float or ndarray
        phi [rad].
    fx, fy, width, dy : float or ndarray
        Camera and target parameters.

    Returns
    -------
    float or ndarray
        det B_i.
    """
    s = fy * dy / (fx * width)
    return -(fy * d_x**2 / width) * (np.cos(tilt) - (y_i + s * d_x) * np.sin(tilt) / fy) ** 2


@kernel_math
def signed_singularity_index(y_i: Real, d_x: Real, tilt: Real, fx: Real, fy: Real, width: Real,
                             dy: Real) -> Real:
    """f_y - (y_i + S d_x) tan phi: eq. 11 before its absolute value [px].

    It equals f_y l / (z_c cos phi), l the target's forward distance from the head centre
    along the heading, so it is negative once the robot has passed under the target: the
    supervisor uses it to tell "near the singular set" from "beyond it" (where eq. 11's SI is
    large again).

    Parameters
    ----------
    y_i, d_x : float or ndarray
        Features [px].
    tilt : float or ndarray
        phi [rad].
    fx, fy, width, dy : float or ndarray
        Camera and target parameters.

    Returns
    -------
    float or ndarray
        [px].
    """
    return signed_singularity_index_rotated(y_i, d_x, np.sin(tilt), np.cos(tilt), fx, fy, width,
                                            dy)


@kernel_math
def signed_singularity_index_rotated(y_i: Real, d_x: Real, sin_tilt: Real, cos_tilt: Real,
                                     fx: Real, fy: Real, width: Real, dy: Real) -> Real:
    """`signed_singularity_index` (eq. 11 before its absolute value) from phi's sine and cosine.

    Parameters
    ----------
    y_i, d_x : float or ndarray
        Features [px].
    sin_tilt, cos_tilt : float or ndarray
        sin phi and cos phi.
    fx, fy, width, dy : float or ndarray
        Camera and target parameters.

    Returns
    -------
    float or ndarray
        [px].
    """
    s = fy * dy / (fx * width)
    # tan phi as sin / cos: the callers already hold both, so no third trigonometric call.
    return fy - (y_i + s * d_x) * sin_tilt / cos_tilt


@kernel_math
def singularity_index(y_i: Real, d_x: Real, tilt: Real, fx: Real, fy: Real, width: Real, dy: Real) -> Real:
    """Singularity index SI = |f_y - (y_i + S d_x) tan phi| of eq. 11 [px].

    SI = 0 exactly where det B_i = 0 (eq. 10), for |phi| < pi/2.

    Parameters
    ----------
    y_i, d_x : float or ndarray
        Features [px].
    tilt : float or ndarray
        phi [rad].
    fx, fy, width, dy : float or ndarray
        Camera and target parameters.

    Returns
    -------
    float or ndarray
        SI [px].
    """
    return np.abs(signed_singularity_index(y_i, d_x, tilt, fx, fy, width, dy))


def image_model_matrices(
    features: NDArray[np.float64],
    tilt: Real,
    heading: Real,
    target_velocity: NDArray[np.float64],
    fx: Real,
    fy: Real,
    width: Real,
    dy: Real,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A_i, B_i and C_i of eq. 5 as arrays.

    Parameters
    ----------
    features : ndarray, shape (..., 3)
        (x_i, y_i, d_x) [px].
    tilt, heading : float or ndarray, shape (...)
        phi and theta [rad].
    target_velocity : ndarray, shape (..., 3)
        (v_x, v_y, v_z) [m/s].
    fx, fy, width, dy : float or ndarray
        Camera and target parameters.

    Returns
    -------
    A : ndarray, shape (..., 3)
        Diagonal of A_i, (A1, A2, A1).
    B : ndarray, shape (..., 3, 3)
        B_i.
    C : ndarray, shape (..., 3)
        C_i.
    """
    f = np.asarray(features, float)
    vel = np.asarray(target_velocity, float)
    entries = image_model_entries(f[..., 0], f[..., 1], f[..., 2], tilt, heading,
                                  vel[..., 0], vel[..., 1], vel[..., 2], fx, fy, width, dy)
    e = np.broadcast_arrays(*[np.asarray(v, float) for v in entries])
    a = np.stack([e[0], e[1], e[0]], axis=-1)
    b = np.stack(e[2:11], axis=-1).reshape(*e[2].shape, 3, 3)
    c = np.stack(e[11:14], axis=-1)
    return a, b, c


def error_rate(
    errors: NDArray[np.float64],
    desired: NDArray[np.float64],
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    c: NDArray[np.float64],
    command: NDArray[np.float64],
) -> NDArray[np.float64]:
    """dX_e/dt = A_i X_e - B_i u - (A_i X_f + C_i) of eq. 7, with X_e = X_f - X_i (eq. 6).

    Parameters
    ----------
    errors : ndarray, shape (..., 3)
        X_e [px].
    desired : ndarray, shape (..., 3)
        X_f [px].
    a, b, c : ndarray
        A_i diagonal (..., 3), B_i (..., 3, 3), C_i (..., 3) from `image_model_matrices`.
    command : ndarray, shape (..., 3)
        u = (v, w, w_t).

    Returns
    -------
    ndarray, shape (..., 3)
        dX_e/dt [px/s].
    """
    bu = np.einsum("...ij,...j->...i", b, command)
    return np.asarray(a * errors - bu - (a * desired + c), dtype=np.float64)


