"""Rotations of the paper's frames (eq. 2-3).

World frame: x to the left, y up, z forward (right-handed). The heading theta turns from +z toward
+x; the tilt phi > 0 raises the optical axis toward +y. Camera frame: x_c left, y_c up, z_c along
the optical axis.

The conversions to ROS's REP 103 frames are here too (design notes, sec. 3): `ros_from_paper`,
`paper_from_ros` and their pose, quaternion and optical-frame companions; and a stamped pose
history read at any time (`interpolate_history`: a frame's capture between two odometry
messages).
"""

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "camera_from_optical",
    "interpolate_history",
    "optical_from_camera",
    "paper_from_ros",
    "paper_pose_from_ros",
    "quaternion_from_yaw",
    "ros_from_paper",
    "ros_pose_from_paper",
    "rotation_world_to_camera",
    "yaw_from_quaternion",
]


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


# REP 103 (design notes, sec. 3): x_ros = z, y_ros = x, z_ros = y and yaw = theta. Both frames
# are right-handed (e_z x e_x = e_y in the paper's), and theta, turning +z toward +x, turns
# x_ros toward y_ros as a ROS yaw does. The optical frame is x right, y down, z forward.


def ros_from_paper(vectors: ArrayLike) -> NDArray[np.float64]:
    """A paper-frame vector [x, y, z] (left, up, forward) in REP 103's [x, y, z] (forward, left, up).

    Parameters
    ----------
    vectors : array_like, shape (..., 3)
        Positions or velocities in the paper's world frame.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    v = np.asarray(vectors, float)
    return np.stack([v[..., 2], v[..., 0], v[..., 1]], axis=-1)


def paper_from_ros(vectors: ArrayLike) -> NDArray[np.float64]:
    """The inverse of `ros_from_paper`: REP 103 [x, y, z] to the paper's [x, y, z].

    Parameters
    ----------
    vectors : array_like, shape (..., 3)
        Positions or velocities in a REP 103 frame (odom, map).

    Returns
    -------
    ndarray, shape (..., 3)
    """
    v = np.asarray(vectors, float)
    return np.stack([v[..., 1], v[..., 2], v[..., 0]], axis=-1)


def ros_pose_from_paper(z: ArrayLike, x: ArrayLike, heading: ArrayLike
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The robot's planar pose (z, x, theta) of eq. 1 as REP 103's (x, y, yaw).

    Parameters
    ----------
    z, x : array_like
        Head-centre position [m] in the paper's frame.
    heading : array_like
        theta [rad].

    Returns
    -------
    x_ros, y_ros, yaw : ndarray
    """
    return np.asarray(z, float), np.asarray(x, float), np.asarray(heading, float)


def paper_pose_from_ros(x_ros: ArrayLike, y_ros: ArrayLike, yaw: ArrayLike
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The inverse of `ros_pose_from_paper`: (x, y, yaw) to (z, x, theta).

    Parameters
    ----------
    x_ros, y_ros : array_like
        Position [m] in a REP 103 frame.
    yaw : array_like
        [rad].

    Returns
    -------
    z, x, theta : ndarray
    """
    return np.asarray(x_ros, float), np.asarray(y_ros, float), np.asarray(yaw, float)


def quaternion_from_yaw(yaw: ArrayLike) -> NDArray[np.float64]:
    """The unit quaternion (x, y, z, w) of a rotation by `yaw` about REP 103's z axis (up).

    Parameters
    ----------
    yaw : array_like
        [rad].

    Returns
    -------
    ndarray, shape (..., 4)
    """
    half = 0.5 * np.asarray(yaw, float)
    zero = np.zeros_like(half)
    return np.stack([zero, zero, np.sin(half), np.cos(half)], axis=-1)


def yaw_from_quaternion(quaternion: ArrayLike) -> NDArray[np.float64]:
    """The yaw [rad] in (-pi, pi] of a unit quaternion (x, y, z, w) (its z-y-x Euler angle).

    Parameters
    ----------
    quaternion : array_like, shape (..., 4)

    Returns
    -------
    ndarray
    """
    q = np.asarray(quaternion, float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.asarray(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def optical_from_camera(points: ArrayLike) -> NDArray[np.float64]:
    """Camera-frame points (x_c left, y_c up, z_c forward; eq. 2) in REP 103's optical frame.

    The optical frame has x right, y down and z forward, so a point projects to the pixel
    (c_x + f_x x / z, c_y + f_y y / z).

    Parameters
    ----------
    points : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    p = np.asarray(points, float)
    return np.stack([-p[..., 0], -p[..., 1], p[..., 2]], axis=-1)


def camera_from_optical(points: ArrayLike) -> NDArray[np.float64]:
    """The inverse of `optical_from_camera` (the same map: it is its own inverse).

    Parameters
    ----------
    points : array_like, shape (..., 3)
        Points in the optical frame.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    return optical_from_camera(points)


def interpolate_history(history: Sequence[tuple[float, ...]], t: float,
                        angle: int | None = None, extrapolate: bool = False
                        ) -> tuple[float, ...]:
    """A sampled signal at time t: linear between the samples around it, held beyond them (or
    predicted past the newest along its last segment).

    Parameters
    ----------
    history : sequence of (time, value, ...)
        Samples in increasing time.
    t : float
        [s].
    angle : int, optional
        Index (among the values) of an angle, interpolated the short way round (a heading
        that wraps from pi to -pi between two samples).
    extrapolate : bool
        Past the newest sample, continue its last segment's rate to t (a prediction) instead
        of holding the newest value.

    Returns
    -------
    tuple of float
        The values (without the time).
    """
    if t >= history[-1][0]:
        if extrapolate and len(history) >= 2 and t > history[-1][0] > history[-2][0]:
            (t0, *a), (t1, *b) = history[-2], history[-1]
            s = (t - t1) / (t1 - t0)
            return tuple(x1 + s * (math.remainder(x1 - x0, 2 * math.pi) if j == angle
                                   else x1 - x0)
                         for j, (x0, x1) in enumerate(zip(a, b, strict=True)))
        return tuple(history[-1][1:])
    if t <= history[0][0]:
        return tuple(history[0][1:])
    # From the newest sample back: a capture is usually a frame or two old.
    i = len(history) - 1
    while history[i - 1][0] >= t:
        i -= 1
    (t0, *a), (t1, *b) = history[i - 1], history[i]
    if t1 <= t0:
        return tuple(b)
    s = (t - t0) / (t1 - t0)
    return tuple(x0 + s * (math.remainder(x1 - x0, 2 * math.pi) if j == angle else x1 - x0)
                 for j, (x0, x1) in enumerate(zip(a, b, strict=True)))
