"""Rotations of the paper's frames (eq. 2-3).

World frame: x to the left, y up, z forward (right-handed). The heading theta turns from +z toward
+x; the tilt phi > 0 raises the optical axis toward +y. Camera frame: x_c left, y_c up, z_c along
the optical axis.
"""

import numpy as np
from numpy.typing import ArrayLike, NDArray


def rotation_world_to_camera(tilt: ArrayLike, heading: ArrayLike) -> NDArray[np.float64]:
    """R(phi, theta) of eq. 2, mapping world-frame vectors [x, y, z] to the camera frame.

    Parameters
    ----------
    tilt : array_like
        Tilt angle phi [rad], any shape (batch axes).
    heading : array_like
        Robot heading theta [rad], broadcastable with `tilt`.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        The rotation matrices.
    """
    phi, theta = np.broadcast_arrays(np.asarray(tilt, float), np.asarray(heading, float))
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    zero = np.zeros_like(phi)
    rows = [
        [ct, zero, -st],
        [-sp * st, cp, -sp * ct],
        [cp * st, sp, cp * ct],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)
