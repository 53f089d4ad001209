"""The one compiled loop against its numpy oracle, and its policy where features run out.

The oracle (tests/oracle) is the numpy loop and controller step the compiled ones were ported
from; the compiled loop must give its numbers at every step, in every built-in scenario and
where the target leaves the view or passes behind the camera, with issue 16's additions off
(`legacy_tracking`: they have their own tests in tests/regression/test_real_world_tracking.py).
The policy (one home: `tiltrack.control.controller`), without coasting: without features the
last command is held until the loss rule declares the target lost (no accepted detection for
`loss.timeout`), then it ramps to a stop over `loss.stop_time` and the search begins; a refused
law (not finite, SI < min_si) stops the robot with STATUS_STOPPED; a target nearer than
MIN_DEPTH gives no features.
"""

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from tests.conftest import with_simulation
from tests.oracle import numpy_loop
from tiltrack.control.modes import (
    MODE_FALLBACK,
    MODE_LOST,
    MODE_SEARCHING,
    MODE_TRACKING,
    STATUS_OK,
)
from tiltrack.model.projection import MIN_DEPTH, camera_coordinates
from tiltrack.params import Scenario
from tiltrack.scenario import (
    builtin_names,
    idealized,
    legacy_tracking,
    load_builtin,
    scenario_from_dict,
)
from tiltrack.sim.layout import COL
from tiltrack.sim.loop import run_loop

SECONDS = 20.0  # of each built-in scenario (the golden traces hold their whole length)


def assert_same_traces(compiled: np.ndarray, oracle: np.ndarray, what: str) -> None:
    np.testing.assert_allclose(compiled, oracle, rtol=1e-9, atol=1e-9, equal_nan=True,
                               err_msg=what)


@pytest.mark.parametrize("name", [n for n in builtin_names()
                                  if load_builtin(n).vision.detector == "none"])
def test_the_compiled_loop_is_the_numpy_oracle_step_by_step(name: str) -> None:
    scenario = legacy_tracking(with_simulation(load_builtin(name), duration=SECONDS))
    trials = [scenario] * 3  # trial i draws from (seed, i)
    compiled, summary = run_loop(trials, 1)
    oracle, oracle_summary = numpy_loop.run_loop(trials, 1)
    assert_same_traces(compiled, oracle, name)
    assert_same_traces(summary, oracle_summary, name)


def leaving_the_view() -> Scenario:
    """A robot that may not move (min_si above any SI: the law is always refused) and a target
    that drives out of the image to its left."""
    return scenario_from_dict({
        "target": {"motion": "constant_velocity", "z": 1.2, "x": 0.0, "y": 0.15,
                   "velocity": [1.0, 0.0, 0.0]},
        "controller": {"min_si": 1000.0}, "simulation": {"duration": 5.0}})


def passing_behind() -> Scenario:
    """The same robot and a target that drives at the camera and through it: it stays in the
    image until its depth falls below MIN_DEPTH, then it is behind the camera."""
    return scenario_from_dict({
        "target": {"motion": "constant_velocity", "z": 1.2, "x": 0.0, "y": 0.05,
                   "velocity": [0.0, 0.0, -1.0]},
        "controller": {"min_si": 1000.0}, "simulation": {"duration": 5.0}})


def singular() -> Scenario:
    return with_simulation(load_builtin("singular"), duration=25.0)


CASES = {"singular": singular, "leaving the view": leaving_the_view,
         "passing behind": passing_behind}


def every_effect_off(s: Scenario) -> Scenario:
    return legacy_tracking(idealized(s))


def supervisor_on(s: Scenario) -> Scenario:
    return legacy_tracking(dataclasses.replace(idealized(s), supervisor=dataclasses.replace(
        s.supervisor, enabled=True)))


@pytest.mark.parametrize("variant", [every_effect_off, supervisor_on])
@pytest.mark.parametrize("case", list(CASES))
def test_where_the_features_run_out_the_robot_follows_the_policy(
        case: str, variant: Callable[[Scenario], Scenario]) -> None:
    scenario = variant(CASES[case]())
    trace = run_loop([scenario], 1)[0][0]
    oracle = numpy_loop.run_loop([scenario], 1)[0][0]
    assert_same_traces(trace, oracle, case)
    col = {name: trace[:, i] for name, i in COL.items()}
    u = trace[:, [COL["v"], COL["w"], COL["w_t"]]]
    assert np.all(np.isfinite(u)), case
    # The world: no features where the target is nearer than MIN_DEPTH (or behind).
    _, _, depth = camera_coordinates(col["robot_z"], col["robot_x"], col["robot_theta"],
                                     col["tilt"], col["target_x"], col["target_y"],
                                     col["target_z"], scenario.camera.dy)
    assert np.array_equal(np.isnan(col["x_i"]), ~(depth > MIN_DEPTH)), case
    measured = ~np.isnan(col["x_i_meas"])
    mode = col["mode"].astype(int)
    gone = np.flatnonzero(~measured)
    if not gone.size:  # the fallback kept it in view: tracking all along
        assert variant is supervisor_on and case == "singular"
        assert np.all(np.isin(mode, [MODE_TRACKING, MODE_FALLBACK]))
        return
    first = int(gone[0])
    dt, loss = scenario.simulation.dt, scenario.loss
    # Without features the last command is held, status OK, until the loss rule says lost:
    # the first step whose time is more than `timeout` after the last detection.
    last_seen = col["t"][first - 1]
    lost_at = int(np.argmax(col["t"] - last_seen > loss.timeout + 1e-12))
    assert not measured[first:lost_at + 1].any(), case
    held = slice(first, lost_at)
    np.testing.assert_array_equal(u[held, :2], np.broadcast_to(u[first - 1, :2],
                                                              u[held, :2].shape))
    # (the tilt rate too, within the end stops: it stops at them)
    limits = scenario.nominal.resolve_limits(scenario.actuators)
    phi = col["tilt"][held]
    np.testing.assert_allclose(u[held, 2], np.clip(u[first - 1, 2],
                                                   (limits["tilt_min"] - phi) / dt,
                                                   (limits["tilt_max"] - phi) / dt), atol=1e-9)
    assert np.all(col["status"][held] == STATUS_OK), case
    assert np.all(np.isin(mode[held], [MODE_TRACKING, MODE_FALLBACK])), case
    assert mode[lost_at] == MODE_LOST, case
    # Then the ramp: the held command times 1 - (t - t_lost) / stop_time, down to a stop.
    ramp_steps = round(loss.stop_time / dt)
    for j in range(1, ramp_steps):
        k = lost_at + j
        if measured[k]:
            break
        factor = max(0.0, 1.0 - j * dt / loss.stop_time)
        np.testing.assert_allclose(u[k, :2], u[first - 1, :2] * factor, rtol=1e-9, atol=1e-12)
    # The search from the first step at which the ramp has reached zero.
    ramp = 1.0 - (col["t"] - col["t"][lost_at]) / loss.stop_time
    after = int(np.argmax((ramp <= 0.0) & (np.arange(len(ramp)) > lost_at)))
    if after > lost_at and not measured[lost_at:after + 1].any():
        assert np.all(mode[lost_at:after] == MODE_LOST), case
        assert mode[after] == MODE_SEARCHING and u[after, 0] == 0.0, case


def test_a_metrics_only_batch_in_blocks_is_the_whole_batch(monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    # Blocks of two trials (the memory bound shrunk to fit two): the same seeds, the same
    # summaries as the batch run whole with its traces.
    from tiltrack.sim import loop

    trials = [with_simulation(load_builtin("noisy"), duration=5.0)] * 5
    whole = run_loop(trials, 1)[1]
    monkeypatch.setattr(loop, "_DRAW_BYTES", 2 * trials[0].simulation.n_steps
                        * loop._DRAWN_PER_STEP)
    traces, blocked = run_loop(trials, None)
    assert traces.shape == (5, 0, len(COL))
    np.testing.assert_array_equal(blocked, whole)


def test_faults_drawn_side_by_side_are_those_drawn_one_by_one(monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    # A batch big enough for several drawing threads, mixing trials with random faults, with an
    # occlusion and with none: each trial's rows are those of its own seed drawn alone.
    from tiltrack.sim import loop

    kinds = [load_builtin("noisy"), load_builtin("occluded"), load_builtin("paper")]
    trials = [with_simulation(kinds[i % 3], duration=42.0)
              for i in range(4 * loop._DRAWS_PER_WORKER)]
    side_by_side = loop.sensing_draws(trials, first_trial=7)
    monkeypatch.setattr(loop, "_DRAWS_PER_WORKER", len(trials) + 1)  # one thread
    one_by_one = loop.sensing_draws(trials, first_trial=7)
    for a, b in zip(side_by_side, one_by_one, strict=True):
        np.testing.assert_array_equal(a, b)
    assert side_by_side.dropped[::3].any() and side_by_side.hidden[1::3].any()
