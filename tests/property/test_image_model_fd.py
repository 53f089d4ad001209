"""Eq. 5 against finite differences of the projected features, at random states."""

import math

import numpy as np
from hypothesis import given

from tests.strategies import cameras, commands, states, target_from, velocities
from tiltrack.model.image_model import error_rate, image_model_matrices
from tiltrack.model.projection import camera_coordinates, features_from_camera

H = 1e-5  # [s]: central differences are exact to O(H^2) ~ 1e-10 relative


def features_at(state: dict[str, float], target: tuple[float, float, float],
                cam: dict[str, float]) -> np.ndarray:
    x_c, y_c, z_c = camera_coordinates(state["robot_z"], state["robot_x"], state["heading"],
                                       state["tilt"], *target, cam["dy"])
    return np.array(features_from_camera(x_c, y_c, z_c, cam["fx"], cam["fy"], cam["width"]))


def moved(state: dict[str, float], target: tuple[float, float, float],
          u: tuple[float, float, float], vel: tuple[float, float, float],
          dt: float) -> tuple[dict[str, float], tuple[float, float, float]]:
    """State after dt of eq. 1 at constant (u, V): exact arc for the robot."""
    v, w, w_t = u
    th = state["heading"]
    # The exact arc, written out here independently of the package's kinematics, in its
    # half-angle form (v / w (sin(th + w dt) - sin th) loses every digit when w dt is tiny):
    # the chord v dt sin(h) / h along the mid-arc heading th + h, h = w dt / 2.
    h = 0.5 * w * dt
    sinc = math.sin(h) / h if h != 0.0 else 1.0  # (no cancellation: sin h ~ h to the last bit)
    dz, dx = v * dt * sinc * math.cos(th + h), v * dt * sinc * math.sin(th + h)
    new = dict(state, robot_z=state["robot_z"] + dz, robot_x=state["robot_x"] + dx,
               heading=th + w * dt, tilt=state["tilt"] + w_t * dt)
    return new, (target[0] + vel[0] * dt, target[1] + vel[1] * dt, target[2] + vel[2] * dt)


@given(states, cameras, commands, velocities)
def test_eq5_matches_finite_differences(state: dict[str, float], cam: dict[str, float],
                                        u: tuple[float, float, float],
                                        vel: tuple[float, float, float]) -> None:
    target = target_from(state)
    x_i = features_at(state, target, cam)
    plus = features_at(*moved(state, target, u, vel, H), cam)
    minus = features_at(*moved(state, target, u, vel, -H), cam)
    numeric = (plus - minus) / (2 * H)
    a, b, c = image_model_matrices(x_i, state["tilt"], state["heading"], np.array(vel),
                                   cam["fx"], cam["fy"], cam["width"], cam["dy"])
    model = a * x_i + b @ np.array(u) + c
    scale = np.max(np.abs(numeric)) + np.max(np.abs(x_i))
    np.testing.assert_allclose(model, numeric, atol=1e-6 * scale)


@given(states, cameras, commands, velocities)
def test_error_model_eq7_is_minus_eq5(state: dict[str, float], cam: dict[str, float],
                                      u: tuple[float, float, float],
                                      vel: tuple[float, float, float]) -> None:
    x_i = features_at(state, target_from(state), cam)
    desired = np.array([3.0, -2.0, 40.0])
    a, b, c = image_model_matrices(x_i, state["tilt"], state["heading"], np.array(vel),
                                   cam["fx"], cam["fy"], cam["width"], cam["dy"])
    rate = error_rate(desired - x_i, desired, a, b, c, np.array(u))
    np.testing.assert_allclose(rate, -(a * x_i + b @ np.array(u) + c), rtol=1e-10,
                               atol=1e-9 * np.max(np.abs(b)))
