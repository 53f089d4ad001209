"""The law of eq. 12: it places the poles of eq. 9 at every state, and stops safely."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import cameras, reals, states, target_from, velocities
from tiltrack.control.modes import STATUS_OK, STATUS_STOPPED
from tiltrack.control.tsai_song import tsai_song_command
from tiltrack.model.image_model import error_rate, image_model_matrices
from tiltrack.model.projection import camera_coordinates, features_from_camera

RATES = np.array([1 / 16 * 5, 1 / 8 * 6, 1 / 16 * 4])  # Table I: rho_i beta_i


@given(states, cameras, velocities, st.tuples(reals(-50, 50), reals(-50, 50), reals(10, 80)))
def test_law_gives_eq9_rates_at_any_state(state: dict[str, float], cam: dict[str, float],
                                          vel: tuple[float, float, float],
                                          desired: tuple[float, float, float]) -> None:
    x_c, y_c, z_c = camera_coordinates(state["robot_z"], state["robot_x"], state["heading"],
                                       state["tilt"], *target_from(state), cam["dy"])
    x_i = np.array(features_from_camera(x_c, y_c, z_c, cam["fx"], cam["fy"], cam["width"]))
    xf = np.array(desired)
    out = tsai_song_command(x_i, state["tilt"], state["heading"], np.array(vel), xf, RATES,
                            cam["fx"], cam["fy"], cam["width"], cam["dy"])
    if out.status != STATUS_OK:  # only near det B_i = 0, where SI < 1e-? px
        assert float(out.si) < 1e-6 * cam["fy"] and np.all(out.command == 0.0)
        return
    a, b, c = image_model_matrices(x_i, state["tilt"], state["heading"], np.array(vel),
                                   cam["fx"], cam["fy"], cam["width"], cam["dy"])
    rate = error_rate(xf - x_i, xf, a, b, c, out.command)
    # Eq. 9: dX_e/dt = -diag(rho_i beta_i) X_e. The residual is the solve's round-off, which
    # grows with the condition number of B_i.
    cond = np.linalg.cond(b)
    tol = 1e-12 * cond * (np.max(np.abs(b @ out.command)) + np.max(np.abs(c)) + 1.0)
    np.testing.assert_allclose(rate, -RATES * (xf - x_i), atol=tol)


def test_law_by_hand_static_target_on_axis() -> None:
    # Target centred, at the desired width, static: zero error and no feed-forward, so u = 0.
    x_i = np.array([0.0, 0.0, 35.0])
    out = tsai_song_command(x_i, 0.15, 0.3, np.zeros(3), x_i, RATES, 294.0, 312.0, 0.12, 0.05)
    np.testing.assert_allclose(out.command, 0.0, atol=1e-15)
    # Only a width error: d_x too small by 1 px. The rows of B_i for x_i and y_i then need
    # v = -B13/B11... solved here by numpy as an independent oracle.
    x_i = np.array([0.0, 0.0, 34.0])
    desired = np.array([0.0, 0.0, 35.0])
    out = tsai_song_command(x_i, 0.15, 0.3, np.zeros(3), desired, RATES, 294.0, 312.0, 0.12, 0.05)
    _, b, _ = image_model_matrices(x_i, 0.15, 0.3, np.zeros(3), 294.0, 312.0, 0.12, 0.05)
    expected = np.linalg.solve(b, RATES * (desired - x_i))
    np.testing.assert_allclose(out.command, expected, rtol=1e-12)
    assert expected[0] > 0  # forward, to grow the image of the target


def test_singular_state_stops_safely() -> None:
    fx, fy, width, dy, tilt, d_x = 294.0, 312.0, 0.12, 0.05, 0.6, 30.0
    s = fy * dy / (fx * width)
    y_singular = fy / math.tan(tilt) - s * d_x
    x_i = np.array([[0.0, y_singular, d_x], [0.0, y_singular + 0.5, d_x], [0.0, 0.0, d_x]])
    out = tsai_song_command(x_i, tilt, 0.0, np.zeros(3), np.array([0.0, 0.0, 35.0]), RATES,
                            fx, fy, width, dy, min_si=1.0)
    assert np.all(np.isfinite(out.command))
    np.testing.assert_array_equal(out.status, [STATUS_STOPPED, STATUS_STOPPED, STATUS_OK])
    np.testing.assert_array_equal(out.command[:2], 0.0)
    assert np.all(out.si[:2] < 1.0) and out.si[2] > 1.0
