"""Eq. 1: the unicycle arc against an ODE solver, wheel speeds, the target motions by hand."""

import math

import numpy as np
from hypothesis import example, given
from scipy.integrate import solve_ivp

from tests.strategies import reals
from tiltrack.model.kinematics import (
    MOTION_CODES,
    SERIES_BELOW,
    diff_drive_motion,
    target_state,
    target_states,
    unicycle_arc,
    unicycle_arc_turned,
    unicycle_from_wheels,
    wheels_from_unicycle,
)
from tiltrack.params import Target
from tiltrack.sim.layout import waypoint_table


@given(reals(-2, 2), reals(-2, 2), reals(-math.pi, math.pi), reals(-1, 1), reals(-2, 2),
       reals(0.0, 3.0))
def test_arc_matches_ode_solution(z: float, x: float, th: float, v: float, w: float,
                                  dt: float) -> None:
    sol = solve_ivp(lambda _t, s: [v * math.cos(s[2]), v * math.sin(s[2]), w], (0.0, dt),
                    [z, x, th], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(unicycle_arc(z, x, th, v, w, dt), sol.y[:, -1], atol=1e-9)


@given(reals(-2, 2), reals(-2, 2), reals(-math.pi, math.pi), reals(-1, 1), reals(-20, 20),
       reals(0.0, 0.5))
@example(0.3, -0.2, 1.0, 0.5, 0.0, 0.1)                        # no turn: the series at h = 0
@example(0.3, -0.2, 1.0, 0.5, 2 * SERIES_BELOW / 0.1, 0.1)     # h at the threshold
@example(0.3, -0.2, 1.0, 0.5, 2 * SERIES_BELOW / 0.1 * (1 - 1e-12), 0.1)  # just below it
def test_arc_from_the_headings_trig_is_the_arc(z: float, x: float, th: float, v: float,
                                               w: float, dt: float) -> None:
    # The loop's plant: the same arc from the heading's sine and cosine, the half turn's from
    # its series below SERIES_BELOW.
    turned = unicycle_arc_turned(z, x, th, math.sin(th), math.cos(th), v, w, dt)
    np.testing.assert_allclose(turned, unicycle_arc(z, x, th, v, w, dt), rtol=0, atol=2e-15)


def test_arc_straight_and_quarter_circle_by_hand() -> None:
    np.testing.assert_allclose(unicycle_arc(0.0, 0.0, 0.0, 0.5, 0.0, 2.0), (1.0, 0.0, 0.0))
    # v = 1, w = 1 (left turn), t = pi/2 from heading 0: a quarter circle of radius 1 to the left.
    np.testing.assert_allclose(unicycle_arc(0.0, 0.0, 0.0, 1.0, 1.0, math.pi / 2),
                               (1.0, 1.0, math.pi / 2), atol=1e-15)


def test_wheel_speeds_by_hand_and_round_trip() -> None:
    v, w = unicycle_from_wheels(0.12, 0.09, 0.40)  # the paper's target
    assert math.isclose(v, 0.105) and math.isclose(w, 0.075)
    np.testing.assert_allclose(wheels_from_unicycle(v, w, 0.40), (0.12, 0.09))


def test_paper_target_circle() -> None:
    start = np.array([0.3, 0.2, 1.4, math.pi])
    params = diff_drive_motion(0.105, 0.075, math.pi)
    times = np.linspace(0, 200, 2001)
    s = target_states(times, MOTION_CODES["diff_drive"], start, params, np.zeros((1, 4)))
    # Radius v / w = 1.4 m about (x, z) = (-1.1, 1.4): the centre is to the target's left.
    np.testing.assert_allclose(np.hypot(s[:, 0] + 1.1, s[:, 2] - 1.4), 1.4, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(s[:, 3], s[:, 5]), 0.105, rtol=1e-12)
    assert np.all(s[:, 1] == 0.2) and np.all(s[:, 4] == 0.0)
    # Velocity is the derivative of position (central differences).
    h = 1e-5
    for t0 in (0.0, 13.0, 77.7):
        p1 = np.array(target_state(t0 + h, 2, start, params, np.zeros((1, 4)))[:3])
        p0 = np.array(target_state(t0 - h, 2, start, params, np.zeros((1, 4)))[:3])
        np.testing.assert_allclose((p1 - p0) / (2 * h),
                                   target_state(t0, 2, start, params, np.zeros((1, 4)))[3:],
                                   atol=1e-9)
    # Counter-clockwise seen from above: at the start it heads to -z, and it turns toward -x.
    assert s[10, 0] < 0.3


def test_waypoints_by_hand() -> None:
    # Start at (z, x) = (0, 0), go to (1, 0) then (1, 2) at 0.5 m/s.
    table = np.array([[0.0, 0.0, 0.3, 0.0], [1.0, 0.0, 0.3, 1.0], [1.0, 2.0, 0.3, 3.0]])
    start = np.array([0.0, 0.3, 0.0, 0.0])
    params = np.array([0.5, 0.0, 0, 0, 0])
    code = MOTION_CODES["waypoints"]
    np.testing.assert_allclose(target_state(1.0, code, start, params, table),
                               (0.0, 0.3, 0.5, 0.0, 0.0, 0.5))
    np.testing.assert_allclose(target_state(4.0, code, start, params, table),
                               (1.0, 0.3, 1.0, 0.5, 0.0, 0.0))
    np.testing.assert_allclose(target_state(10.0, code, start, params, table),
                               (2.0, 0.3, 1.0, 0.0, 0.0, 0.0))  # stopped at the end
    looping = np.array([0.5, 1.0, 0, 0, 0])
    closed = np.vstack([table, [0.0, 0.0, 0.3, 3.0 + math.sqrt(5.0)]])
    period = closed[-1, 3] / 0.5
    np.testing.assert_allclose(target_state(1.0 + period, code, start, looping, closed),
                               target_state(1.0, code, start, looping, closed), atol=1e-12)


def test_waypoints_in_height_by_hand() -> None:
    # A 3-4-5 climb: from (z, x, y) = (0, 0, 0.2) to (0.4, 0, 0.5) at 0.1 m/s, then hold.
    target = Target(motion="waypoints", z=0.0, x=0.0, y=0.2, waypoints=((0.4, 0.0, 0.5),),
                    speed=0.1)
    table = waypoint_table(target)
    np.testing.assert_allclose(table, [[0.0, 0.0, 0.2, 0.0], [0.4, 0.0, 0.5, 0.5]])
    start = np.array([0.0, 0.2, 0.0, 0.0])
    params = np.array([0.1, 0.0, 0, 0, 0])
    np.testing.assert_allclose(target_state(2.5, MOTION_CODES["waypoints"], start, params, table),
                               (0.0, 0.35, 0.2, 0.0, 0.06, 0.08))


def test_static_and_constant_velocity() -> None:
    start = np.array([0.1, 0.2, 0.3, 0.0])
    assert target_state(5.0, 0, start, np.zeros(5), np.zeros((1, 4))) == (0.1, 0.2, 0.3, 0, 0, 0)
    vel = np.array([0.1, -0.2, 0.3, 0, 0])
    np.testing.assert_allclose(target_state(2.0, 1, start, vel, np.zeros((1, 4))),
                               (0.3, -0.2, 0.9, 0.1, -0.2, 0.3))
