"""ROS 2 messages to tiltrack's arrays and back, in REP 103's frames (`tiltrack.geometry`).

- A box is a `sensor_msgs/RegionOfInterest` in whole pixels, d_x wide: its centre gives
  (x_i, y_i), its width d_x; a zero-sized box means "no detection in this frame". A stamped
  box is a `geometry_msgs/PolygonStamped` of its four corners in pixels (u right, v down),
  stamped at its frame's capture; no corners: no detection.
- `nav_msgs/Odometry` in the odom frame (x forward, y left): the paper's (z, x, theta) is
  (x, y, yaw), and its twist (linear.x, angular.z) is (v, w).
- `geometry_msgs/Twist` on `cmd_vel`: linear.x = v, angular.z = w (REP 103); or a
  `geometry_msgs/TwistStamped` of it, in the frame `base_link`.
- The tilt is a joint of `sensor_msgs/JointState` whose position is phi (positive raises the
  optical axis: the joint's axis is -y of base_link) and velocity is w_t.
- A camera's intrinsics are a `sensor_msgs/CameraInfo`'s K (fx, fy, cx, cy) and its size.
"""

import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point32, PolygonStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from numpy.typing import NDArray
from sensor_msgs.msg import CameraInfo, Image, JointState, RegionOfInterest

from tiltrack.geometry import (
    paper_pose_from_ros,
    quaternion_from_yaw,
    ros_pose_from_paper,
    yaw_from_quaternion,
)
from tiltrack.model.projection import features_from_box_edges
from tiltrack.recording.images import frame_from_image
from tiltrack.recording.messages import seconds_from_stamp, stamp_parts
from tiltrack.sensing import whole_pixel_box

__all__ = [
    "box_message",
    "camera_info_message",
    "command_from_twist",
    "features_from_box",
    "features_from_roi",
    "frame_from_image",
    "image_message",
    "intrinsics_from_camera_info",
    "joint_state_message",
    "odometry_message",
    "pose_from_odometry",
    "roi_message",
    "seconds_from_time",
    "tilt_from_joint_state",
    "time_from_seconds",
    "twist_message",
    "twist_stamped_message",
]


def time_from_seconds(t: float) -> Time:
    """A `builtin_interfaces/Time` of t seconds (rounded to the nanosecond:
    `tiltrack.recording.messages.stamp_parts`).

    Parameters
    ----------
    t : float
        [s], >= 0.

    Returns
    -------
    Time
    """
    sec, nanosec = stamp_parts(t)
    return Time(sec=sec, nanosec=nanosec)


seconds_from_time = seconds_from_stamp  # (one rule for rclpy's stamps and a recording's)


def roi_message(features: NDArray[np.float64] | None, cx: float, cy: float, fx: float, fy: float,
                image_width: int, image_height: int) -> RegionOfInterest:
    """The box of a detection in whole pixels (`sensing.whole_pixel_box`), or an empty one.

    Parameters
    ----------
    features : ndarray, shape (3,), or None
        (x_i, y_i, d_x) [px]; None for no detection.
    cx, cy, fx, fy : float
        The camera's principal point and focal lengths [px].
    image_width, image_height : int
        [px].

    Returns
    -------
    RegionOfInterest
    """
    if features is None or not np.all(np.isfinite(features)):
        return RegionOfInterest()
    box = whole_pixel_box(np.asarray(features, float), cx, cy, fx, fy, image_width,
                          image_height)
    return RegionOfInterest(x_offset=int(box[0]), y_offset=int(box[1]), height=int(box[3]),
                            width=int(box[2]), do_rectify=False)


def features_from_roi(roi: Any, cx: float, cy: float) -> NDArray[np.float64] | None:
    """(x_i, y_i, d_x) of a box, or None for an empty box (no detection).

    Parameters
    ----------
    roi : RegionOfInterest
    cx, cy : float
        The principal point the controller uses [px].

    Returns
    -------
    ndarray, shape (3,), or None
    """
    if roi.width == 0 or roi.height == 0:
        return None
    return np.array(features_from_box_edges(float(roi.x_offset), float(roi.y_offset),
                                            float(roi.width), float(roi.height), cx, cy))


def box_message(roi: RegionOfInterest, stamp: Time, frame_id: str = "camera_optical"
                ) -> PolygonStamped:
    """A box as a stamped polygon: its four corners in pixels, stamped at its frame's capture.

    Parameters
    ----------
    roi : RegionOfInterest
        The box (a zero-sized one: no detection, no corners).
    stamp : Time
        When its frame was captured.
    frame_id : str
        The camera's optical frame.

    Returns
    -------
    PolygonStamped
    """
    msg = PolygonStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    if roi.width > 0 and roi.height > 0:
        u0, v0 = float(roi.x_offset), float(roi.y_offset)
        u1, v1 = u0 + float(roi.width), v0 + float(roi.height)
        msg.polygon.points = [Point32(x=u, y=v, z=0.0) for u, v in
                              ((u0, v0), (u1, v0), (u1, v1), (u0, v1))]
    return msg


def features_from_box(msg: Any, cx: float, cy: float) -> NDArray[np.float64] | None:
    """(x_i, y_i, d_x) of a stamped box's corners, or None without a box (no detection).

    Parameters
    ----------
    msg : PolygonStamped
        Its points' bounding box is the box (u right, v down, in pixels).
    cx, cy : float
        The principal point the controller uses [px].

    Returns
    -------
    ndarray, shape (3,), or None
    """
    points = msg.polygon.points
    if len(points) < 2:
        return None
    us, vs = [float(p.x) for p in points], [float(p.y) for p in points]
    width, height = max(us) - min(us), max(vs) - min(vs)
    if not (width > 0 and height > 0 and all(map(math.isfinite, us + vs))):
        return None
    return np.array(features_from_box_edges(min(us), min(vs), width, height, cx, cy))


def odometry_message(z: float, x: float, theta: float, v: float, w: float, stamp: Time,
                     frame_id: str = "odom", child_frame_id: str = "base_link") -> Odometry:
    """The robot's odometry: pose (z, x, theta) and twist (v, w) of eq. 1 in REP 103.

    Parameters
    ----------
    z, x, theta : float
        Head-centre position [m] and heading [rad] in the paper's frame.
    v, w : float
        Forward speed [m/s] and turn rate [rad/s].
    stamp : Time
    frame_id, child_frame_id : str

    Returns
    -------
    Odometry
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    x_r, y_r, yaw = ros_pose_from_paper(z, x, theta)
    msg.pose.pose.position.x = float(x_r)
    msg.pose.pose.position.y = float(y_r)
    q = quaternion_from_yaw(yaw)
    msg.pose.pose.orientation.x, msg.pose.pose.orientation.y = float(q[0]), float(q[1])
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = float(q[2]), float(q[3])
    msg.twist.twist.linear.x = float(v)
    msg.twist.twist.angular.z = float(w)
    return msg


def pose_from_odometry(msg: Any) -> tuple[float, float, float]:
    """The paper's (z, x, theta) from a `nav_msgs/Odometry`.

    Parameters
    ----------
    msg : Odometry

    Returns
    -------
    z, x, theta : float
    """
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    z, x, theta = paper_pose_from_ros(p.x, p.y, yaw_from_quaternion([q.x, q.y, q.z, q.w]))
    return float(z), float(x), float(theta)


def twist_message(v: float, w: float) -> Twist:
    """`cmd_vel`: linear.x = v [m/s], angular.z = w [rad/s] (REP 103).

    Parameters
    ----------
    v, w : float

    Returns
    -------
    Twist
    """
    msg = Twist()
    msg.linear.x = float(v)
    msg.angular.z = float(w)
    return msg


def twist_stamped_message(v: float, w: float, stamp: Time,
                          frame_id: str = "base_link") -> TwistStamped:
    """`cmd_vel` as a `geometry_msgs/TwistStamped` (ROS 2 Jazzy's diff_drive_controller).

    Parameters
    ----------
    v, w : float
    stamp : Time
        When the command was computed.
    frame_id : str

    Returns
    -------
    TwistStamped
    """
    msg = TwistStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.twist = twist_message(v, w)
    return msg


def command_from_twist(msg: Any) -> tuple[float, float]:
    """(v, w) of a `geometry_msgs/Twist`.

    Parameters
    ----------
    msg : Twist

    Returns
    -------
    v, w : float
    """
    return float(msg.linear.x), float(msg.angular.z)


def joint_state_message(name: str, tilt: float, tilt_rate: float, stamp: Time) -> JointState:
    """The tilt joint's state: position phi [rad], velocity w_t [rad/s].

    Parameters
    ----------
    name : str
        Joint name.
    tilt, tilt_rate : float
    stamp : Time

    Returns
    -------
    JointState
    """
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = [name]
    msg.position = [float(tilt)]
    msg.velocity = [float(tilt_rate)]
    return msg


def tilt_from_joint_state(msg: Any, name: str) -> float | None:
    """phi [rad] of joint `name` in a `sensor_msgs/JointState`, or None if it is not there.

    Parameters
    ----------
    msg : JointState
    name : str

    Returns
    -------
    float or None
    """
    names = list(msg.name)
    if name not in names:
        return None
    i = names.index(name)
    if i >= len(msg.position):
        return None
    value = float(msg.position[i])
    return value if np.isfinite(value) else None


def image_message(frame: NDArray[np.uint8], stamp: Time, frame_id: str = "camera_optical_frame"
                  ) -> Image:
    """A BGR frame as a `sensor_msgs/Image` (encoding bgr8).

    Parameters
    ----------
    frame : ndarray, shape (h, w, 3), uint8
    stamp : Time
    frame_id : str

    Returns
    -------
    Image
    """
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(frame.shape[0]), int(frame.shape[1])
    msg.encoding = "bgr8"
    msg.is_bigendian = 0
    msg.step = int(frame.shape[1]) * 3
    msg.data = np.ascontiguousarray(frame, dtype=np.uint8).tobytes()
    return msg


def camera_info_message(fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                        stamp: Time, frame_id: str = "camera_optical_frame") -> CameraInfo:
    """A sensor_msgs/CameraInfo of a pinhole camera without distortion (plumb_bob, zeros).

    Parameters
    ----------
    fx, fy, cx, cy : float
        Intrinsics [px].
    width, height : int
        Image size [px].
    stamp : Time
    frame_id : str

    Returns
    -------
    CameraInfo
    """
    msg = CameraInfo()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def intrinsics_from_camera_info(msg: Any) -> dict[str, float] | None:
    """fx, fy, cx, cy, image_width, image_height of a CameraInfo, or None when its K is not a
    usable pinhole matrix (zeros, as an uncalibrated driver sends, or not finite).

    Parameters
    ----------
    msg : CameraInfo

    Returns
    -------
    dict or None
    """
    k = [float(v) for v in msg.k]
    if len(k) != 9 or not all(math.isfinite(v) for v in k) or k[0] <= 0 or k[4] <= 0:
        return None
    out = {"fx": k[0], "fy": k[4], "cx": k[2], "cy": k[5]}
    if msg.width > 0 and msg.height > 0:
        out.update(image_width=int(msg.width), image_height=int(msg.height))
    return out
