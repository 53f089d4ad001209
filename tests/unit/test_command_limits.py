"""The controller's own command limits (tests/oracle/limits.py): hand cases and properties."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.oracle.actuation import limit_wheel_speeds
from tests.oracle.limits import limit_command

INF = np.array([np.inf])


def limited(command: list[float], previous: list[float] | None = None, tilt: float = 0.0,
            speed: float = np.inf, accel: float = np.inf, rate: float = np.inf,
            tilt_min: float = -1.5, tilt_max: float = 1.5, dt: float = 0.1,
            wheel_base: float = 0.4) -> np.ndarray:
    prev = np.zeros((1, 3)) if previous is None else np.array([previous])
    one = np.ones(1)
    return limit_command(np.array([command]), prev, tilt * one, wheel_base * one, speed * one,
                         accel * one, rate * one, tilt_min * one, tilt_max * one, dt)[0]


def test_wheel_speed_limit_by_hand() -> None:
    # v = 0.2 straight on: both wheels 0.2, scaled to 0.05.
    np.testing.assert_allclose(limited([0.2, 0.0, 0.0], [0.2, 0.0, 0.0], speed=0.05),
                               [0.05, 0.0, 0.0], atol=1e-15)
    # v = 0.1, w = 0.5, D = 0.4: wheels (0.2, 0.0) scaled by 1/4 to (0.05, 0): v 0.025,
    # w 0.125; the curvature w / v = 5 1/m is kept.
    np.testing.assert_allclose(limited([0.1, 0.5, 0.0], [0.1, 0.5, 0.0], speed=0.05),
                               [0.025, 0.125, 0.0], atol=1e-15)


def test_acceleration_limit_by_hand() -> None:
    # From rest, v = 1 with 0.3 m/s^2 over 0.1 s: each wheel 0.03, so v = 0.03.
    np.testing.assert_allclose(limited([1.0, 0.0, 0.0], accel=0.3), [0.03, 0.0, 0.0],
                               atol=1e-15)
    # A turn in place from a straight run at 0.1 m/s: wheels (0.1, 0.1) -> (0.2, -0.2) wanted,
    # (0.13, 0.07) reached: v 0.1, w 0.15.
    np.testing.assert_allclose(limited([0.0, 1.0, 0.0], [0.1, 0.0, 0.0], accel=0.3),
                               [0.1, 0.15, 0.0], atol=1e-15)


def test_tilt_end_stops_and_rate_by_hand() -> None:
    # 0.05 rad below the upper stop, 0.1 s: at most 0.5 rad/s; the rate limit 0.3 then rules.
    assert limited([0.0, 0.0, 1.0], tilt=1.45)[2] == np.float64(1.5 - 1.45) / 0.1
    assert limited([0.0, 0.0, 1.0], tilt=1.45, rate=0.3)[2] == 0.3
    assert limited([0.0, 0.0, -1.0], tilt=-1.5)[2] == 0.0  # at the lower stop
    assert limited([0.0, 0.0, 2.0], tilt=1.5)[2] == 0.0


def test_a_previous_command_above_a_lowered_limit_is_not_kept() -> None:
    # The limit was lowered (a ROS parameter) while the robot ran at 0.5 m/s.
    assert limited([0.5, 0.0, 0.0], [0.5, 0.0, 0.0], speed=0.1, accel=0.3)[0] == 0.1


finite = st.floats(-5.0, 5.0, allow_nan=False)
commands = st.tuples(finite, finite, finite)


@given(commands, commands, st.floats(-1.5, 1.5))
def test_without_limits_the_command_is_untouched_bit_for_bit(
        command: tuple[float, float, float], previous: tuple[float, float, float],
        tilt: float) -> None:
    out = limited(list(command), list(previous), tilt=tilt, tilt_min=-1.55, tilt_max=1.55,
                  dt=1 / 30)
    in_stops = np.clip(command[2], (-1.55 - tilt) * 30, (1.55 - tilt) * 30)
    assert out[0] == command[0] and out[1] == command[1] and out[2] == in_stops


@given(commands, commands, st.floats(1e-3, 2.0), st.floats(1e-3, 5.0), st.floats(1e-3, 3.0),
       st.floats(-1.4, 1.4), st.floats(0.05, 1.0))
def test_every_limit_holds_for_any_command(command: tuple[float, float, float],
                                           previous: tuple[float, float, float], speed: float,
                                           accel: float, rate: float, tilt: float,
                                           wheel_base: float) -> None:
    dt = 1 / 30
    out = limited(list(command), list(previous), tilt=tilt, speed=speed, accel=accel,
                  rate=rate, dt=dt, wheel_base=wheel_base)
    half = 0.5 * wheel_base
    wheels = np.array([out[0] + half * out[1], out[0] - half * out[1]])
    before = np.array([previous[0] + half * previous[1], previous[0] - half * previous[1]])
    assert np.all(np.abs(wheels) <= speed * (1 + 1e-12))
    if np.all(np.abs(before) <= speed):  # from a command within the speed limit
        assert np.all(np.abs(wheels - before) <= accel * dt * (1 + 1e-9) + 1e-12)
    assert abs(out[2]) <= rate and -1.5 - 1e-12 <= tilt + out[2] * dt <= 1.5 + 1e-12


def test_plant_wheel_limit_by_hand() -> None:
    # (0.3, 0.1) scaled to the 0.2 limit: (0.2, 0.0667); from (0.05, 0.05) at most 0.1 per
    # period: (0.15, 0.0667).
    right, left = limit_wheel_speeds(np.array([0.3]), np.array([0.1]), np.array([0.05]),
                                     np.array([0.05]), np.array([0.2]), np.array([1.0]), 0.1)
    np.testing.assert_allclose([right[0], left[0]], [0.15, 0.0667], atol=1e-4)
