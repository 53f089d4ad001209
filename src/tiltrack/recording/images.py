"""Camera frames out of ROS 2 image messages, as a node receives them or a recording holds them:
`sensor_msgs/Image` (raw, bgr8, rgb8 or mono8) and `sensor_msgs/CompressedImage` (JPEG or PNG).
Any object with the messages' fields will do (rclpy's, rosbags')."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["frame_from_compressed", "frame_from_image"]


def frame_from_image(msg: Any) -> NDArray[np.uint8]:
    """A BGR uint8 array of a `sensor_msgs/Image` in bgr8, rgb8 or mono8.

    Parameters
    ----------
    msg : Image

    Returns
    -------
    ndarray, shape (h, w, 3), uint8

    Raises
    ------
    ValueError
        Another encoding.
    """
    h, w = int(msg.height), int(msg.width)
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if msg.encoding in ("bgr8", "rgb8"):
        frame = data.reshape(h, int(msg.step))[:, :w * 3].reshape(h, w, 3)
        return np.ascontiguousarray(frame if msg.encoding == "bgr8" else frame[:, :, ::-1])
    if msg.encoding == "mono8":
        gray = data.reshape(h, int(msg.step))[:, :w]
        return np.repeat(gray[:, :, None], 3, axis=2)
    raise ValueError(f"image.encoding: must be bgr8, rgb8 or mono8 (got {msg.encoding!r})")


def frame_from_compressed(msg: Any) -> NDArray[np.uint8]:
    """A BGR uint8 array of a `sensor_msgs/CompressedImage` (JPEG or PNG; the vision extra).

    Parameters
    ----------
    msg : CompressedImage

    Returns
    -------
    ndarray, shape (h, w, 3), uint8

    Raises
    ------
    ValueError
        Data that does not decode as an image.
    """
    import cv2

    frame = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
    if frame is None:
        raise ValueError(f"image.data: not a picture OpenCV decodes (format {msg.format!r})")
    return np.asarray(frame, dtype=np.uint8)
