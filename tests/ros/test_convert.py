"""Messages to arrays and back (tiltrack.ros.convert), and the capture-time lookup."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import require_extra

require_extra("rclpy")

from tiltrack.ros.convert import (  # noqa: E402
    command_from_twist,
    features_from_roi,
    frame_from_image,
    image_message,
    joint_state_message,
    odometry_message,
    pose_from_odometry,
    roi_message,
    seconds_from_time,
    tilt_from_joint_state,
    time_from_seconds,
    twist_message,
)
from tiltrack.sensing import round_to_whole_pixels  # noqa: E402

CAM = (160.0, 120.0, 294.0, 312.0)


@given(st.floats(-150, 150), st.floats(-110, 110), st.floats(1, 80))
def test_roi_carries_the_whole_pixel_features(x: float, y: float, d: float) -> None:
    f = np.array([x, y, d])
    roi = roi_message(f, *CAM, 320, 240)
    got = features_from_roi(roi, CAM[0], CAM[1])
    assert got is not None
    assert np.array_equal(got, round_to_whole_pixels(f, *CAM, 320, 240))


def test_no_detection_is_an_empty_roi() -> None:
    roi = roi_message(None, *CAM, 320, 240)
    assert (roi.width, roi.height) == (0, 0)
    assert features_from_roi(roi, CAM[0], CAM[1]) is None
    assert features_from_roi(roi_message(np.array([np.nan, 0, 30]), *CAM, 320, 240), 160,
                             120) is None


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi + 1e-6, math.pi))
def test_odometry_round_trips_the_papers_pose(z: float, x: float, theta: float) -> None:
    msg = odometry_message(z, x, theta, 0.1, -0.2, time_from_seconds(3.25))
    # REP 103: x forward (the paper's z), y left (the paper's x).
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (z, x)
    back = pose_from_odometry(msg)
    assert back[:2] == (z, x) and math.isclose(back[2], theta, abs_tol=1e-12)
    assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (0.1, -0.2)
    assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")


def test_twist_time_and_joint_state() -> None:
    assert command_from_twist(twist_message(0.25, -0.5)) == (0.25, -0.5)
    stamp = time_from_seconds(12.345678901)
    assert (stamp.sec, stamp.nanosec) == (12, 345678901)
    assert seconds_from_time(stamp) == pytest.approx(12.345678901, abs=1e-9)
    js = joint_state_message("tilt_joint", 0.3, -0.1, stamp)
    assert tilt_from_joint_state(js, "tilt_joint") == 0.3
    assert tilt_from_joint_state(js, "pan_joint") is None


def test_images_round_trip_in_three_encodings() -> None:
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (6, 5, 3), dtype=np.uint8)
    msg = image_message(frame, time_from_seconds(1.0))
    assert (msg.encoding, msg.step) == ("bgr8", 15)
    assert np.array_equal(frame_from_image(msg), frame)
    msg.encoding, msg.data = "rgb8", frame[:, :, ::-1].tobytes()
    assert np.array_equal(frame_from_image(msg), frame)
    msg.encoding, msg.step, msg.data = "mono8", 5, frame[:, :, 0].tobytes()
    assert np.array_equal(frame_from_image(msg)[:, :, 2], frame[:, :, 0])
    msg.encoding = "yuv422"
    with pytest.raises(ValueError, match=r"image\.encoding: must be bgr8, rgb8 or mono8"):
        frame_from_image(msg)


