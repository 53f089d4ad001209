"""The controller applies the robot's limits to what it commands, in every mode.

A robot that trusts its command topic gets what the controller sends, so the commands in the
trace (the controller's output, before the simulated robot's own limits) must respect the
limits: wheel speeds through the nominal wheel base, the acceleration, the tilt. The stop ramp
of a loss starts from the limited command, so the wheels slow from the first step.
"""

import dataclasses

import numpy as np

from tiltrack.control.modes import MODE_LOST, MODE_SEARCHING, MODE_TRACKING
from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin
from tiltrack.sim.engine import simulate
from tiltrack.sim.result import SimulationResult


def with_actuators(s: Scenario, **limits: float) -> Scenario:
    return dataclasses.replace(s, actuators=dataclasses.replace(s.actuators, **limits))


def commanded_wheels(r: SimulationResult) -> np.ndarray:
    """(n, 2): the wheel speeds the commands (v, w) imply through the nominal wheel base."""
    half = 0.5 * r.scenario.robot.wheel_base
    return np.stack([r["v"] + half * r["w"], r["v"] - half * r["w"]], axis=1)


def test_no_command_exceeds_the_wheel_limit_and_the_errors_still_converge() -> None:
    # The case: the paper's run with 0.05 m/s wheels asked for up to 0.21 m/s before.
    paper = simulate(with_actuators(load_builtin("paper"), max_wheel_speed=0.05))
    assert np.max(np.abs(commanded_wheels(paper))) <= 0.05 * (1 + 1e-12)
    # A target the limit lets it reach: the static one, 1 m away, taken at 5 cm/s.
    static = simulate(with_actuators(load_builtin("static"), max_wheel_speed=0.05))
    wheels = commanded_wheels(static)
    assert np.max(np.abs(wheels)) <= 0.05 * (1 + 1e-12)
    assert np.max(np.abs(wheels)) >= 0.05 * (1 - 1e-9)  # the limit acted
    assert np.all(np.abs(static.errors[-1]) < 0.01)


def test_the_controller_uses_its_own_belief_of_the_limits() -> None:
    # It believes 0.04 m/s wheels on a robot that could do 0.1: it commands at most 0.04.
    s = with_actuators(load_builtin("static"), max_wheel_speed=0.1)
    s = dataclasses.replace(s, nominal=dataclasses.replace(s.nominal, max_wheel_speed=0.04))
    assert np.max(np.abs(commanded_wheels(simulate(s)))) <= 0.04 * (1 + 1e-12)


def fleeing(accel: float) -> SimulationResult:
    # The case: a target that flees at 0.46 m/s from a tracker with 0.06 m/s wheels.
    lost = load_builtin("lost")
    return simulate(with_actuators(
        dataclasses.replace(lost, target=dataclasses.replace(lost.target, speed=0.46)),
        max_wheel_speed=0.06, max_wheel_accel=accel))


def test_after_a_loss_the_wheels_fall_steadily_to_zero_in_the_stop_time() -> None:
    for accel in (np.inf, 0.5):
        r = fleeing(accel)
        mode, t = r["mode"].astype(int), r["t"]
        wheels = np.abs(np.stack([r["wheel_r"], r["wheel_l"]], axis=1))
        lost = np.flatnonzero(mode == MODE_LOST)
        first, searching = lost[0], np.flatnonzero(mode == MODE_SEARCHING)[0]
        assert np.all(mode[first:searching] == MODE_LOST)
        assert np.max(wheels[first - 1]) >= 0.06 * (1 - 1e-9)  # at the limit when lost
        ramp = wheels[first - 1:searching]
        # From the loss on, no wheel is ever faster than a step before, and each slows at
        # every step (the ramp's first step holds the command) until both stand still.
        assert np.all(np.diff(ramp, axis=0) <= 1e-12)
        assert np.all(np.diff(ramp[1:], axis=0) < 0)
        # The ramp reaches zero `stop_time` after the loss, where the search takes over: the
        # last step of the ramp is one ramp step (dt / stop_time of the start) from zero.
        stop_time, dt = r.scenario.loss.stop_time, r.scenario.simulation.dt
        assert t[searching] - t[first] <= stop_time + 1e-9
        assert np.all(ramp[-1] <= ramp[0] * dt / stop_time * (1 + 1e-6))


def test_with_an_acceleration_limit_no_switch_of_modes_jumps() -> None:
    r = fleeing(0.5)
    mode = r["mode"].astype(int)
    step = 0.5 * r.scenario.simulation.dt
    jumps = np.max(np.abs(np.diff(commanded_wheels(r), axis=0)), axis=1)
    assert np.all(jumps <= step * (1 + 1e-9))
    # Through the ramp into the search and back to tracking, all within the limit.
    switches = np.flatnonzero(np.diff(mode) != 0)
    assert {MODE_LOST, MODE_SEARCHING, MODE_TRACKING} <= set(mode[switches + 1])
    assert np.max(jumps) >= step * (1 - 1e-9)  # the limit acted


def test_the_tilt_rate_and_end_stops_hold_in_the_commands() -> None:
    s = load_builtin("singular")
    s = with_actuators(s, max_tilt_rate=0.2, tilt_max=0.9)
    r = simulate(s)
    dt = s.simulation.dt
    assert np.max(np.abs(r["w_t"])) <= 0.2
    assert np.all(r["tilt"][:-1] + r["w_t"][:-1] * dt <= 0.9 + 1e-12)
    assert np.max(r["tilt"]) >= 0.9 - 1e-9  # it climbed to the end stop
