"""Eq. 2 and the features: hand-computed cases, the rotation, the inverse."""

import math

import numpy as np
from hypothesis import given

from tests.strategies import cameras, states, target_from
from tiltrack.geometry import rotation_world_to_camera
from tiltrack.model.projection import (
    camera_coordinates,
    camera_from_features,
    features_from_camera,
    pixel_from_features,
)


def test_paper_initial_features_by_hand() -> None:
    # Robot at the origin, heading 0, tilt 0; target at x = 0.3, y = 0.2, z = 1.4; dy = 0.05:
    # X_c = (0.3, 0.15, 1.4), x_i = -294 * 0.3 / 1.4 = -63, y_i = 312 * 0.15 / 1.4, d_x = 25.2.
    x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, 0.0, 0.3, 0.2, 1.4, 0.05)
    assert (x_c, y_c, z_c) == (0.3, 0.15000000000000002, 1.4)
    x_i, y_i, d_x = features_from_camera(x_c, y_c, z_c, 294.0, 312.0, 0.12)
    np.testing.assert_allclose([x_i, y_i, d_x], [-63.0, 312 * 0.15 / 1.4, 25.2], rtol=1e-14)
    assert pixel_from_features(x_i, y_i, 160.0, 120.0) == (97.0, 120.0 - y_i)


def test_heading_quarter_turn_by_hand() -> None:
    # Heading pi/2 faces +x: a target at x = 2 is straight ahead, one at z = -1 is to the left.
    x_c, y_c, z_c = camera_coordinates(0.0, 0.0, math.pi / 2, 0.0, 2.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose([x_c, y_c, z_c], [0.0, 0.0, 2.0], atol=1e-15)
    x_c, _, z_c = camera_coordinates(0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0, -1.0, 0.0)
    np.testing.assert_allclose([x_c, z_c], [1.0, 0.0], atol=1e-15)


def test_tilt_raises_the_axis_by_hand() -> None:
    # Tilt +30 deg: a target up the tilted axis at distance 2 sits on the optical axis.
    phi = math.radians(30)
    x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, phi, 0.0, 2 * math.sin(phi),
                                       2 * math.cos(phi), 0.0)
    np.testing.assert_allclose([x_c, y_c, z_c], [0.0, 0.0, 2.0], atol=1e-15)


@given(states)
def test_rotation_is_orthonormal_and_matches_eq2(state: dict[str, float]) -> None:
    r = rotation_world_to_camera(state["tilt"], state["heading"])
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
    assert math.isclose(np.linalg.det(r), 1.0, rel_tol=1e-13)
    tx, ty, tz = target_from(state)
    rel = np.array([tx - state["robot_x"], ty, tz - state["robot_z"]])
    expected = r @ rel - np.array([0.0, 0.1, 0.0])
    got = camera_coordinates(state["robot_z"], state["robot_x"], state["heading"], state["tilt"],
                             tx, ty, tz, 0.1)
    np.testing.assert_allclose(got, expected, atol=1e-12)


@given(states, cameras)
def test_features_round_trip(state: dict[str, float], cam: dict[str, float]) -> None:
    x_c, y_c, z_c = state["left"], state["up"], state["forward"]
    f = features_from_camera(x_c, y_c, z_c, cam["fx"], cam["fy"], cam["width"])
    back = camera_from_features(*f, cam["fx"], cam["fy"], cam["width"])
    np.testing.assert_allclose(back, (x_c, y_c, z_c), rtol=1e-12, atol=1e-12)


def test_batch_axis_broadcasts() -> None:
    rng = np.random.default_rng(1)
    n = 7
    z, x, th, phi = rng.uniform(-1, 1, (4, n))
    batch = camera_coordinates(z, x, th, phi, 0.5, 0.2, 3.0, 0.05)
    for i in range(n):
        one = camera_coordinates(z[i], x[i], th[i], phi[i], 0.5, 0.2, 3.0, 0.05)
        np.testing.assert_array_equal([b[i] for b in batch], one)
