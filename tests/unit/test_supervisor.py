"""The supervisor's decisions by hand: the hysteresis switch, the loss rule, the stop ramp and
the search's direction."""

import math

import numpy as np

from tests.oracle.supervisor import (
    loss_detected,
    search_command,
    singularity_switch,
    stop_ramp,
)
from tiltrack.control.modes import MODE_FALLBACK, MODE_LOST, MODE_TRACKING


def test_switch_has_hysteresis() -> None:
    T, F, L = MODE_TRACKING, MODE_FALLBACK, MODE_LOST
    mode = np.array([T, T, T, F, F, F, F, L, T])
    si = np.array([300.0, 230.0, 210.0, 210.0, 250.0, 281.0, -50.0, 10.0, 10.0])
    have = np.array([True] * 8 + [False])
    new, to_f, to_l = singularity_switch(mode, si, have, np.ones(9, bool), np.full(9, 220.0),
                                         np.full(9, 280.0))
    np.testing.assert_array_equal(new, [T, T, F, F, F, T, F, L, T])
    np.testing.assert_array_equal(to_f, [0, 0, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(to_l, [0, 0, 0, 0, 0, 1, 0, 0, 0])
    # Off: the law keeps the robot even at SI = 0.
    new, _, _ = singularity_switch(np.array([T]), np.array([0.0]), np.array([True]),
                                   np.array([False]), np.array([220.0]), np.array([280.0]))
    assert new[0] == T


def test_loss_rule() -> None:
    lost = loss_detected(np.array([True, True, True, True, False]), 10.0,
                         np.array([9.0, 9.8, 9.8, 9.8, 0.0]), np.full(5, 0.5),
                         np.array([0, 0, 5, 0, 9]), np.full(5, 5),
                         np.array([False, False, False, True, True]))
    np.testing.assert_array_equal(lost, [True, False, True, True, False])


def test_stop_ramp_by_hand() -> None:
    np.testing.assert_allclose(stop_ramp(2.5, np.array([2.0, 2.0, 0.0, 2.5]),
                                         np.array([1.0, 2.0, 1.0, 0.0])), [0.5, 0.75, 0.0, 0.0])


def test_search_turns_toward_its_aim_and_sweeps_to_its_side() -> None:
    # Robot at the origin facing +z; aim 1 m ahead and 1 m to the left (+x): 45 degrees left.
    aim = np.array([[1.0, 0.5, 1.0], [1.0, 0.5, 1.0]])
    zero = np.zeros(2)
    u, error = search_command(aim, zero, zero, zero, zero, np.array([False, True]),
                              np.array([1.0, -1.0]), np.full(2, 0.5), np.full(2, 0.3),
                              np.full(2, -1.5), np.full(2, 1.5))
    np.testing.assert_allclose(error, math.pi / 4)
    np.testing.assert_allclose(u[0], [0.0, 0.5, 0.3])  # turn left at the limit, tilt up
    np.testing.assert_allclose(u[1, :2], [0.0, -0.5])  # sweeping right regardless
    assert np.all(u[:, 0] == 0.0)  # the search turns on the spot
