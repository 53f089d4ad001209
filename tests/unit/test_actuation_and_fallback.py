"""Actuators (saturation, quantization, tilt joint), the PID fallback's signs and limits, and
the integral action's residual, each against a hand-computed or model-based truth."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.oracle.actuation import integrate_tilt, limit_wheel_speeds, quantize
from tests.oracle.integral import integral_correction, sampled_rates
from tests.oracle.pid import fallback_errors, pid_command
from tests.strategies import reals
from tiltrack.model.image_model import image_model_matrices, signed_singularity_index


@given(reals(-2, 2), reals(-2, 2), reals(0.05, 1.0))
def test_speed_limit_keeps_the_curvature(right: float, left: float, limit: float) -> None:
    r_out, l_out = limit_wheel_speeds(np.array(right), np.array(left), np.array(right),
                                      np.array(left), np.array(limit), np.array(np.inf), 1 / 30)
    assert max(abs(r_out), abs(l_out)) <= limit * (1 + 1e-12)
    # Same direction of travel and turn: the wheels are scaled by one factor.
    assert np.isclose(r_out * left, l_out * right, atol=1e-12)


def test_acceleration_limit_by_hand() -> None:
    wheels = limit_wheel_speeds(np.array(0.5), np.array(-0.5), np.array(0.0), np.array(0.0),
                                np.array(np.inf), np.array(3.0), 0.1)
    np.testing.assert_allclose(wheels, [0.3, -0.3], rtol=1e-15)


def test_forward_first_stops_a_creeping_spin_by_hand() -> None:
    # Found by the soak: a stop ramp that ended with the wheels at (5.8, 2.0) mm/s, then the
    # search's spin. Each wheel clipped to its step (15.4 mm/s) moves both by the step in
    # opposite directions and keeps the forward 3.9 mm/s for as long as the spin swings;
    # forward first, it is gone in one step.
    from tiltrack.actuation import limit_wheels

    step = 0.462 / 30
    each = limit_wheels(0.1, -0.1, 0.0058, 0.0020, np.inf, 0.462, 1 / 30, False)
    np.testing.assert_allclose(each, [0.0058 + step, 0.0020 - step])  # forward: still 3.9 mm/s
    right, left = limit_wheels(0.1, -0.1, 0.0058, 0.0020, np.inf, 0.462, 1 / 30, True)
    assert abs(right + left) < 1e-15
    # The rest of the step goes to the turn.
    np.testing.assert_allclose((right - left) / 2 - 0.0019, step - 0.0039, rtol=1e-12)
    oracle = limit_wheel_speeds(np.array(0.1), np.array(-0.1), np.array(0.0058),
                                np.array(0.0020), np.array(np.inf), np.array(0.462), 1 / 30,
                                np.array(True))
    assert (float(oracle[0]), float(oracle[1])) == (right, left)


@given(reals(-1, 1), reals(-1, 1), reals(-1, 1), reals(-1, 1), reals(0.1, 10))
def test_forward_first_serves_the_forward_speed_within_each_wheels_step(
        right: float, left: float, prev_right: float, prev_left: float, accel: float) -> None:
    from tiltrack.actuation import limit_wheels

    dt = 1 / 30
    step = accel * dt
    r, lft = limit_wheels(right, left, prev_right, prev_left, np.inf, accel, dt, True)
    assert abs(r - prev_right) <= step + 1e-12 and abs(lft - prev_left) <= step + 1e-12
    gap, now = (right + left) / 2 - (prev_right + prev_left) / 2, (r + lft) / 2 - (
        prev_right + prev_left) / 2
    # The forward speed moves by the whole step toward its command, or reaches it.
    assert abs(now - (gap if abs(gap) <= step else np.sign(gap) * step)) < 1e-12


@given(st.lists(reals(-0.5, 0.5), min_size=1, max_size=200), reals(0.001, 0.05))
def test_error_feedback_tracks_the_running_sum(commands: list[float], q: float) -> None:
    residual = np.array(0.0)
    applied = []
    for c in commands:
        a, residual = quantize(np.array(c), np.array(q), residual, np.array(True))
        applied.append(float(a))
        assert abs(residual) <= q / 2 + 1e-12
        assert abs(a / q - round(a / q)) < 1e-9
    # The applied speeds' running sum never drifts from the commands' by more than q / 2.
    drift = np.cumsum(commands) - np.cumsum(applied)
    assert np.all(np.abs(drift) <= q / 2 + 1e-9)


@given(reals(-3.0, 3.0), reals(0.001, 0.05), reals(-0.025, 0.025), st.booleans(),
       reals(0.05, 2.0))
def test_a_quantized_wheel_never_exceeds_its_limit(value: float, q: float, residual: float,
                                                   feedback: bool, limit: float) -> None:
    # Found by the soak: a limit that is not a level was rounded past (0.2875 m/s on a wheel
    # limited to 0.2813 with q = 0.0261). The compiled function and the oracle agree.
    from tiltrack.actuation import quantize_speed

    value = min(max(value, -limit), limit)
    residual = min(max(residual, -q / 2), q / 2)
    applied, carried = quantize_speed(value, q, residual, feedback, limit)
    assert abs(applied) <= limit
    assert abs(applied / q - round(applied / q)) < 1e-9
    assert abs(carried) <= q / 2 + 1e-15
    expected = quantize(np.array(value), np.array(q), np.array(residual), np.array(feedback),
                        np.array(limit))
    assert (applied, carried) == (float(expected[0]), float(expected[1]))


def test_the_top_level_is_the_last_multiple_within_the_limit_by_hand() -> None:
    from tiltrack.actuation import quantize_speed

    q, limit = 0.02613, 0.2813  # 10 q = 0.2613 <= limit < 11 q = 0.28743
    assert quantize_speed(0.2813, q, 0.0, False, limit) == (10 * q, 0.0)
    applied, carried = quantize_speed(-0.2813, q, -0.01, True, limit)
    assert applied == -10 * q and carried == -q / 2  # the carried error stays within q / 2
    assert quantize_speed(0.2813, q, 0.0, True, np.inf)[0] == round(0.2813 / q) * q


def test_plain_rounding_keeps_its_error() -> None:
    a, residual = quantize(np.full(10, 0.074), np.array(0.01), np.zeros(10), np.array(False))
    np.testing.assert_allclose(a, 0.07)
    np.testing.assert_array_equal(residual, 0.0)
    a, _ = quantize(np.array(0.0743), np.array(0.0), np.array(0.0), np.array(True))
    assert a == 0.0743  # no quantum: untouched


def test_tilt_joint_by_hand() -> None:
    phi, rate = integrate_tilt(np.array([0.0, 1.45, 0.0]), np.array([2.0, 2.0, -0.5]),
                               np.array(1.0), np.array(-1.5), np.array(1.5), 0.1)
    np.testing.assert_allclose(phi, [0.1, 1.5, -0.05])
    np.testing.assert_allclose(rate, [1.0, 0.5, -0.5])


def _sample(x_i: float, y_i: float, d_x: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
    f = np.array([x_i, y_i, d_x])
    _, b, _ = image_model_matrices(f, tilt, 0.0, np.zeros(3), 294.0, 312.0, 0.12, 0.05)
    return f, b


@given(reals(-60, 60), reals(-60, 60), reals(20, 60), reals(-0.5, 0.8))
def test_fallback_turns_and_tilts_toward_the_set_point(x_i: float, y_i: float, d_x: float,
                                                       tilt: float) -> None:
    # The image model (eq. 5) as the oracle: each channel's command alone reduces its error.
    f, b = _sample(x_i, y_i, d_x, tilt)
    desired = np.array([0.0, 0.0, 35.0])
    errors, scale = fallback_errors(f, np.array(tilt), desired, np.array(200.0), 294.0, 312.0,
                                    0.12, 0.05)
    limits = np.array([10.0, 10.0, 10.0])
    for channel, error_index in ((1, 0), (2, 1)):  # w -> x_e, w_t -> y_e
        kp = np.zeros(3)
        kp[channel] = 1.0
        u, _ = pid_command(errors, np.zeros(3), scale, kp, np.zeros(3), limits, 1 / 30)
        e = desired - f
        e_rate = -(b @ u)  # d(X_f - X_i)/dt from the command (the rest does not depend on it)
        assert e_rate[error_index] * e[error_index] <= 1e-12


def test_fallback_backs_away_when_the_margin_is_short() -> None:
    # Target steeply above: SI small, so the margin is negative and v < 0.
    f = np.array([0.0, 20.0, 35.0])
    tilt = 1.35
    si = signed_singularity_index(f[1], f[2], tilt, 294.0, 312.0, 0.12, 0.05)
    assert si < 200.0
    errors, scale = fallback_errors(f, np.array(tilt), np.array([0.0, 0.0, 35.0]),
                                    np.array(200.0), 294.0, 312.0, 0.12, 0.05)
    z_c = 294.0 * 0.12 / 35.0
    np.testing.assert_allclose(errors[0], (si - 200.0) * z_c / 312.0)
    u, _ = pid_command(errors, np.zeros(3), scale, np.array([0.5, 0.6, 0.8]), np.zeros(3),
                       np.array([0.3, 1.0, 1.0]), 1 / 30)
    assert -0.3 <= u[0] < 0.0


def test_pid_anti_windup_holds_a_saturated_integrator() -> None:
    e = np.array([1.0, 100.0, 0.0])
    scale = np.array([1.0, 1 / 294.0, -1 / 312.0])
    limits = np.array([0.3, 1.0, 1.0])
    u, i = pid_command(e, np.zeros(3), scale, np.ones(3), np.ones(3), limits, 0.1)
    np.testing.assert_allclose(u, [0.3, 100 / 294.0, 0.0])
    np.testing.assert_allclose(i, [0.0, 10.0, 0.0])  # v saturated: held; w not: integrates
    blocked = np.array([0.0, 1.0, 0.0])  # w pushing into an end stop: held too
    _, i = pid_command(e, np.zeros(3), scale, np.ones(3), np.ones(3), np.full(3, 10.0), 0.1,
                       blocked)
    np.testing.assert_allclose(i, [0.1, 0.0, 0.0])


def test_integral_residual_is_zero_on_the_sampled_decay_of_eq9() -> None:
    rates = np.array([0.3125, 0.75, 0.25])
    dt = 1 / 30
    e0 = np.array([63.0, -33.4, 9.8])
    a = np.exp(-rates * dt)
    total = np.zeros(3)
    for k in range(1, 200):
        total += e0 * a ** (k - 1)  # sum of X_e over the steps before k
        sigma = integral_correction(e0 * a**k, e0, total * dt, np.zeros(3), rates,
                                    np.array(0.5), dt)
        np.testing.assert_allclose(sigma, 0.0, atol=1e-10)
    np.testing.assert_allclose(sampled_rates(rates, dt), (1 - a) / dt)
    # A constant error left alone integrates at k_I * rate: sigma = -k_I (rate_dt * e * t).
    sigma = integral_correction(e0, e0, e0 * 1.0, np.zeros(3), rates, np.array(0.5), dt)
    np.testing.assert_allclose(sigma, -0.5 * sampled_rates(rates, dt) * e0)
