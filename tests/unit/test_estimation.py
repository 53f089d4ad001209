"""The estimator: reconstruction against the projection, its covariance against finite
differences, the Kalman filters on exact trajectories, gating, the turn-rate model against
the target's closed-form circle."""

import math

import numpy as np
import pytest
from hypothesis import given

from tests.oracle.kalman import (
    kalman_predict,
    kalman_update,
    position_covariance,
    target_position_from_features,
)
from tests.oracle.turn_rate import (
    turn_rate_from_constant_velocity,
    turn_rate_jacobian,
    turn_rate_predict,
    turn_rate_propagate,
    turn_rate_velocity,
)
from tests.strategies import cameras, states, target_from
from tiltrack.model.kinematics import MOTION_CODES, diff_drive_motion, target_states
from tiltrack.model.projection import camera_coordinates, features_from_camera


def _features(state: dict[str, float], cam: dict[str, float]) -> np.ndarray:
    tx, ty, tz = target_from(state)
    x_c, y_c, z_c = camera_coordinates(state["robot_z"], state["robot_x"], state["heading"],
                                       state["tilt"], tx, ty, tz, cam["dy"])
    return np.array(features_from_camera(x_c, y_c, z_c, cam["fx"], cam["fy"], cam["width"]))


@given(states, cameras)
def test_reconstruction_inverts_the_projection(state: dict[str, float],
                                               cam: dict[str, float]) -> None:
    f = _features(state, cam)
    pos = target_position_from_features(f, np.array(state["robot_z"]), np.array(state["robot_x"]),
                                        np.array(state["heading"]), np.array(state["tilt"]),
                                        cam["fx"], cam["fy"], cam["width"], cam["dy"])
    np.testing.assert_allclose(pos, target_from(state), atol=1e-9)


@given(states, cameras)
def test_covariance_is_the_reconstruction_jacobian_squared(state: dict[str, float],
                                                           cam: dict[str, float]) -> None:
    f = _features(state, cam)
    args = (np.array(state["robot_z"]), np.array(state["robot_x"]), np.array(state["heading"]),
            np.array(state["tilt"]), cam["fx"], cam["fy"], cam["width"], cam["dy"])
    jac = np.empty((3, 3))
    for j in range(3):
        h = 1e-5 * max(1.0, abs(f[j]))
        step = np.zeros(3)
        step[j] = h
        jac[:, j] = (target_position_from_features(f + step, *args)
                     - target_position_from_features(f - step, *args)) / (2 * h)
    cov = position_covariance(f, np.array(state["heading"]), np.array(state["tilt"]), cam["fx"],
                              cam["fy"], cam["width"], np.array(0.7))
    # (Absolute errors relative to the largest entry: central differences with steps of 1e-5
    # of a feature round to about 1e-11 of it, and off-diagonal entries can be 1e-9 of it.)
    expected = 0.49 * jac @ jac.T
    np.testing.assert_allclose(cov, expected, rtol=1e-5, atol=1e-9 * np.max(np.abs(expected)))


def test_constant_velocity_filter_recovers_a_straight_line_exactly() -> None:
    velocity = np.array([0.1, -0.02, 0.05])
    x = np.concatenate([[0.3, 0.2, 1.0], np.zeros(3)])[None]
    p = np.eye(6)[None] * 0.5
    r = np.eye(3)[None] * 1e-4
    dt = 1 / 30
    for k in range(1, 300):
        x, p = kalman_predict(x, p, np.array([dt]), np.array([0.05]))
        truth = np.array([0.3, 0.2, 1.0]) + velocity * k * dt
        x, p, ok, _ = kalman_update(x, p, truth[None], r, np.array([16.27]))
        assert ok[0]
    np.testing.assert_allclose(x[0, 3:], velocity, atol=1e-4)
    # Prediction without noise is the constant-velocity motion, P goes through F.
    x2, p2 = kalman_predict(x, p, np.array([2.0]), np.array([0.0]))
    np.testing.assert_allclose(x2[0, :3], x[0, :3] + 2.0 * x[0, 3:])
    f = np.block([[np.eye(3), 2.0 * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    np.testing.assert_allclose(p2[0], f @ p[0] @ f.T, rtol=1e-12, atol=1e-18)
    # With noise, it adds the white-noise-acceleration covariance q^2 [dt^3/3, dt^2/2; ., dt].
    _, p3 = kalman_predict(x, p, np.array([2.0]), np.array([0.5]))
    np.testing.assert_allclose(p3[0] - p2[0], 0.25 * np.block(
        [[8 / 3 * np.eye(3), 2 * np.eye(3)], [2 * np.eye(3), 2 * np.eye(3)]]), atol=1e-15)


def test_the_gate_rejects_an_outlier_and_leaves_the_state() -> None:
    x = np.concatenate([[0.0, 0.2, 1.0], [0.1, 0, 0]])[None]
    p = np.eye(6)[None] * 1e-4
    r = np.eye(3)[None] * 1e-4
    far = np.array([[0.5, 0.2, 1.0]])  # 0.5 m off: about 35 sigma
    x2, p2, ok, d2 = kalman_update(x, p, far, r, np.array([16.27]))
    assert not ok[0] and d2[0] > 16.27
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(p2, p)
    near = np.array([[0.001, 0.2, 1.0]])
    assert kalman_update(x, p, near, r, np.array([16.27]))[2][0]


def test_turn_rate_model_follows_the_targets_circle_exactly() -> None:
    # The paper's target: v = 0.105 m/s, w = 0.075 rad/s, from (x, z) = (0.3, 1.4), heading pi.
    v, w = 0.105, 0.075
    times = np.linspace(0.0, 60.0, 7)
    truth = target_states(times, MOTION_CODES["diff_drive"], np.array([0.3, 0.2, 1.4, math.pi]),
                          diff_drive_motion(v, w, math.pi), np.zeros((1, 4)))
    state = np.array([0.3, 0.2, 1.4, 0.0, math.pi, v, w])
    for k, t in enumerate(times):
        moved = turn_rate_propagate(state[None], np.array([t]))[0]
        np.testing.assert_allclose(moved[:3], truth[k, :3], atol=1e-12)
        np.testing.assert_allclose(turn_rate_velocity(moved), truth[k, 3:], atol=1e-12)


def test_turn_rate_prediction_jacobian_and_start_from_constant_velocity() -> None:
    state = np.array([[0.3, 0.2, 1.4, 0.01, 2.0, 0.1, 0.07]])
    cov = np.eye(7)[None] * 1e-6
    new, new_cov = turn_rate_predict(state, cov, np.array([0.5]), np.array([0.0]),
                                     np.array([0.0]))
    np.testing.assert_allclose(new, turn_rate_propagate(state, np.array([0.5])))
    assert np.allclose(new_cov, new_cov.transpose(0, 2, 1))
    cv = np.array([[0.3, 0.2, 1.4, 0.06, 0.01, -0.08]])
    ct, ct_cov = turn_rate_from_constant_velocity(cv, np.eye(6)[None] * 1e-4, np.array([0.3]))
    np.testing.assert_allclose(turn_rate_velocity(ct), cv[:, 3:], atol=1e-15)
    assert ct[0, 6] == 0.0 and ct_cov[0, 6, 6] == 0.09
    # Speed and heading get the velocity's variance through the polar map (isotropic here).
    np.testing.assert_allclose(ct_cov[0, 5, 5], 1e-4)
    np.testing.assert_allclose(ct_cov[0, 4, 4], 1e-4 / 0.1**2)


@pytest.mark.parametrize("turn_rate", [0.0, 1e-9, -0.07, 0.39999, 0.40001, 3.0, -12.0])
def test_turn_rate_jacobian_is_the_derivative_of_the_arc(turn_rate: float) -> None:
    # Central differences of the propagation (the oracle); |w dt / 2| = 0.1 at w = 0.4, where
    # the closed form takes over from its series.
    state = np.array([0.3, 0.2, 1.4, 0.01, 2.0, 0.1, turn_rate])
    dt = np.array(0.5)
    numeric = np.zeros((7, 7))
    for j in range(7):
        step = np.zeros(7)
        step[j] = 1e-6
        numeric[:, j] = (turn_rate_propagate(state + step, dt)
                         - turn_rate_propagate(state - step, dt)) / 2e-6
    np.testing.assert_allclose(turn_rate_jacobian(state, dt), numeric, atol=1e-8)
