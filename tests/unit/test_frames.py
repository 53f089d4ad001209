"""Paper <-> REP 103 frame conversions (design notes, sec. 3): round trips both ways, a hand
case, handedness, motion and the optical frame's pinhole projection; a stamped history read
between its samples."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tiltrack.geometry import (
    camera_from_optical,
    interpolate_history,
    optical_from_camera,
    paper_from_ros,
    paper_pose_from_ros,
    quaternion_from_yaw,
    ros_from_paper,
    ros_pose_from_paper,
    yaw_from_quaternion,
)
from tiltrack.model.kinematics import unicycle_arc
from tiltrack.model.projection import features_from_camera, pixel_from_features

finite = st.floats(-1e3, 1e3, allow_nan=False)
vectors = arrays(np.float64, (5, 3), elements=finite)


@given(vectors)
def test_vectors_round_trip_both_ways(v: np.ndarray) -> None:
    assert np.array_equal(paper_from_ros(ros_from_paper(v)), v)
    assert np.array_equal(ros_from_paper(paper_from_ros(v)), v)


def test_hand_case_the_papers_target() -> None:
    # The paper's target starts 1.40 m ahead, 0.30 m to the left and 0.20 m up (paper x, y, z =
    # 0.30, 0.20, 1.40): REP 103 has it at x 1.40 forward, y 0.30 left, z 0.20 up.
    assert np.array_equal(ros_from_paper([0.30, 0.20, 1.40]), [1.40, 0.30, 0.20])


@given(vectors, vectors)
def test_the_map_is_a_rotation_both_frames_right_handed(a: np.ndarray, b: np.ndarray) -> None:
    ra, rb = ros_from_paper(a), ros_from_paper(b)
    assert np.allclose(ros_from_paper(np.cross(a, b)), np.cross(ra, rb), rtol=1e-12, atol=1e-6)
    assert np.allclose(np.linalg.norm(ra, axis=1), np.linalg.norm(a, axis=1))


@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi), st.floats(-1, 1),
       st.floats(-2, 2))
def test_unicycle_motion_is_ros_motion(z: float, x: float, theta: float, v: float,
                                       w: float) -> None:
    # The paper's arc (eq. 1) moved into REP 103 equals the arc a ROS base drives with the same
    # (linear.x, angular.z), integrated here in closed form in ROS's own terms.
    dt = 0.7
    z1, x1, th1 = unicycle_arc(z, x, theta, v, w, dt)
    px, py, yaw = ros_pose_from_paper(z, x, theta)
    if abs(w) > 1e-9:
        ex = px + v / w * (math.sin(yaw + w * dt) - math.sin(yaw))
        ey = py - v / w * (math.cos(yaw + w * dt) - math.cos(yaw))
    else:
        ex, ey = px + v * dt * math.cos(yaw), py + v * dt * math.sin(yaw)
    got = ros_pose_from_paper(z1, x1, th1)
    assert math.isclose(float(got[0]), ex, abs_tol=1e-9)
    assert math.isclose(float(got[1]), ey, abs_tol=1e-9)
    assert math.isclose(float(got[2]), yaw + w * dt, abs_tol=1e-12)
    back = paper_pose_from_ros(*got)
    assert np.allclose(np.array(back, float), [z1, x1, th1])


@given(arrays(np.float64, 50, elements=st.floats(-math.pi + 1e-9, math.pi)))
def test_yaw_round_trips_through_the_quaternion(yaw: np.ndarray) -> None:
    q = quaternion_from_yaw(yaw)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(yaw_from_quaternion(q), yaw, atol=1e-12)


def test_quaternion_turns_forward_toward_left() -> None:
    # Rotating x_ros by q(yaw) with v' = v + 2 w (u x v) + 2 u x (u x v) gives (cos, sin, 0).
    for yaw in (0.3, 2.0, -1.2):
        q = quaternion_from_yaw(yaw)
        u, w = q[:3], q[3]
        e = np.array([1.0, 0.0, 0.0])
        turned = e + 2 * w * np.cross(u, e) + 2 * np.cross(u, np.cross(u, e))
        assert np.allclose(turned, [math.cos(yaw), math.sin(yaw), 0.0])


@given(arrays(np.float64, (20, 3), elements=st.floats(0.2, 5.0)))
def test_optical_frame_projects_with_the_plain_pinhole(p: np.ndarray) -> None:
    # Camera points in front (z_c > 0), anywhere across the view.
    p = p - np.array([2.6, 2.6, 0.0])
    fx, fy, cx, cy = 294.0, 312.0, 160.0, 120.0
    o = optical_from_camera(p)
    u_ref, v_ref = cx + fx * o[:, 0] / o[:, 2], cy + fy * o[:, 1] / o[:, 2]
    x_i, y_i, _ = features_from_camera(p[:, 0], p[:, 1], p[:, 2], fx, fy, 0.12)
    u, v = pixel_from_features(x_i, y_i, cx, cy)
    assert np.allclose(u, u_ref) and np.allclose(v, v_ref)
    assert np.array_equal(camera_from_optical(o), p)


def test_history_interpolates_between_samples_and_holds_beyond() -> None:
    h = [(0.0, 1.0, 2.0, 3.1), (1.0, 2.0, 4.0, -3.1)]
    assert interpolate_history(h, 2.0, angle=2) == (2.0, 4.0, -3.1)
    assert interpolate_history(h, -1.0, angle=2) == (1.0, 2.0, 3.1)
    assert interpolate_history(h, 0.5)[2] == pytest.approx(0.0)  # no angle: plain linear
    mid = interpolate_history(h, 0.5, angle=2)
    assert mid[:2] == (1.5, 3.0)
    # The heading goes the short way round through pi, not back through 0.
    assert math.isclose(mid[2], 3.1 + 0.5 * (2 * math.pi - 6.2))
