"""The mode policy (`tiltrack.control.modes.TRANSITIONS`): the table itself, and each row made to
happen in one controller fed known detections of a static target, the robot held still."""

import dataclasses
import itertools
from collections.abc import Callable

import numpy as np
import pytest

from tests.unit.test_coasting_and_noise import DT, Feeder, _static, _true_features
from tiltrack.control import modes as m
from tiltrack.control.modes import EVENTS, MODE_NAMES, TRANSITIONS, Transition, mode_after, takes
from tiltrack.params import Scenario

HIDE = None  # a step without a detection


def test_the_table_has_one_row_per_mode_and_event_and_no_row_leaves_the_mode() -> None:
    pairs = [(row.source, row.event) for row in TRANSITIONS]
    assert len(pairs) == len(set(pairs))
    assert {row.event for row in TRANSITIONS} == set(EVENTS)
    for mode, event in itertools.product(range(len(MODE_NAMES)), EVENTS):
        row = [r for r in TRANSITIONS if (r.source, r.event) == (mode, event)]
        assert takes(mode, event) == bool(row)
        assert mode_after(mode, event) == (row[0].target if row else mode)
    # Every mode can be left, and every mode but tracking is entered from another.
    assert {r.source for r in TRANSITIONS if r.target != r.source} == set(range(len(MODE_NAMES)))
    assert {r.target for r in TRANSITIONS if r.target != r.source} == set(
        range(len(MODE_NAMES)))


def _with(s: Scenario, section: str, **values: object) -> Scenario:
    return dataclasses.replace(s, **{section: dataclasses.replace(getattr(s, section), **values)})


def _run(s: Scenario, script: list[np.ndarray | None],
         change: Callable[[int, Feeder], None] | None = None) -> list[int]:
    """The mode after each step of `script`; `change(k, feeder)` runs before step k."""
    feeder = Feeder(s)
    modes = []
    for k, z in enumerate(script):
        if change is not None:
            change(k, feeder)
        modes.append(int(feeder.step(z)["mode"]))
    return modes


def _seen(s: Scenario, steps: int) -> list[np.ndarray | None]:
    return [_true_features(s)] * steps


def _far(s: Scenario, steps: int) -> list[np.ndarray | None]:
    return [_true_features(s) + np.array([60.0, 0.0, 0.0])] * steps  # outside every gate


def _after(steps: float) -> int:
    return round(steps / DT)


TIGHT = {"coast_spread": 1e-3}  # a prediction never trusted: no coasting


def _case(row: Transition) -> tuple[list[int], int]:
    """Make `row` happen: the modes of a run, and the step at which its event comes."""
    s = _static()
    hold = _after(2.0)  # two seconds of detections: a confirmed track
    timeout = s.loss.timeout
    match (row.source, row.event):
        case (m.MODE_COASTING, m.EVENT_DETECTION):
            script = _seen(s, hold) + [HIDE] * _after(1.0) + _seen(s, 1)
            return _run(s, script), len(script) - 1
        case (m.MODE_TRACKING, m.EVENT_LOSS_COASTED):
            return _run(s, _seen(s, hold) + [HIDE] * _after(1.0)), hold + _after(timeout)
        case (m.MODE_COASTING, m.EVENT_LOSS_COASTED):
            return _run(s, _seen(s, hold) + [HIDE] * _after(2.0)), hold + _after(1.5)
        case (m.MODE_TRACKING, m.EVENT_LOSS):
            s = _with(s, "loss", **TIGHT)
            return _run(s, _seen(s, hold) + [HIDE] * _after(1.0)), hold + _after(timeout)
        case (m.MODE_FALLBACK, m.EVENT_LOSS):
            s = _with(s, "supervisor", si_threshold=10_000.0)  # SI is always "near singular"
            return _run(s, _seen(s, hold) + [HIDE] * _after(1.0)), hold + _after(timeout)
        case (m.MODE_COASTING, m.EVENT_LOSS):
            s = _with(s, "loss", coast_horizon=1.0)
            return _run(s, _seen(s, hold) + [HIDE] * _after(2.0)), hold + _after(1.0)
        case (m.MODE_LOST, m.EVENT_REGAINED):
            s = _with(s, "loss", **TIGHT)  # lost at the timeout, the ramp lasts stop_time = 1 s
            script = _seen(s, hold) + [HIDE] * _after(timeout + 0.3) + _seen(s, 1)
            return _run(s, script), len(script) - 1
        case (m.MODE_SEARCHING, m.EVENT_REGAINED):
            s = _with(s, "loss", **TIGHT)
            script = _seen(s, hold) + [HIDE] * _after(timeout + 1.5) + _seen(s, 1)
            return _run(s, script), len(script) - 1
        case (m.MODE_LOST, m.EVENT_CONFIRMED):
            s = _with(s, "loss", **TIGHT)
            script = _seen(s, hold) + [HIDE] * _after(timeout + 0.3) + _far(s, 5)
            return _run(s, script), len(script) - 5 + s.loss.confirm_frames - 1
        case (m.MODE_SEARCHING, m.EVENT_CONFIRMED):
            s = _with(s, "loss", **TIGHT)
            script = _seen(s, hold) + [HIDE] * _after(timeout + 1.5) + _far(s, 5)
            return _run(s, script), len(script) - 5 + s.loss.confirm_frames - 1
        case (m.MODE_TRACKING, m.EVENT_NEAR_SINGULAR):
            near = _with(s, "supervisor", si_threshold=10_000.0)

            def raise_threshold(k: int, feeder: Feeder) -> None:
                if k == hold:
                    feeder.stepper.set_scenario(near)

            return _run(s, _seen(s, hold + 30), raise_threshold), hold
        case (m.MODE_FALLBACK, m.EVENT_CLEAR_OF_SINGULAR):
            near = _with(s, "supervisor", si_threshold=10_000.0)

            def lower_threshold(k: int, feeder: Feeder) -> None:
                if k == hold:
                    feeder.stepper.set_scenario(_with(s, "supervisor", si_threshold=0.0,
                                                      hysteresis=0.0))

            return _run(near, _seen(s, hold + 30), lower_threshold), hold
        case (m.MODE_LOST, m.EVENT_STOPPED):
            s = _with(s, "loss", **TIGHT)
            lost_at = hold + _after(timeout)
            return (_run(s, _seen(s, hold) + [HIDE] * _after(timeout + 2.0)),
                    lost_at + _after(s.loss.stop_time))
    raise AssertionError(f"no case for {row}")


@pytest.mark.parametrize("row", TRANSITIONS,
                         ids=lambda r: f"{MODE_NAMES[r.source]}-{r.event}-{MODE_NAMES[r.target]}")
def test_each_transition_happens_when_its_event_comes(row: Transition) -> None:
    modes, at = _case(row)
    # The controller goes from the row's source mode to its target at the step its event
    # comes: within a step of the time worked out from the settings (the loss rule is strict,
    # t - last_accept > timeout, and a detection's step counts from its own).
    if row.source == row.target:  # coasting on: still coasting, a second after it began
        assert modes[at - 1:at + 1] == [row.source, row.target], modes[at - 3:at + 3]
        return
    changes = [k for k in range(1, len(modes))
               if (modes[k - 1], modes[k]) == (row.source, row.target)]
    assert changes, (MODE_NAMES[row.source], EVENTS[row.event], [MODE_NAMES[i] for i in modes])
    first = changes[0]
    assert abs(first - at) <= 1, (first, at, [MODE_NAMES[i] for i in modes[at - 3:at + 3]])
    assert row.target not in modes[:first] or row.target == m.MODE_TRACKING  # not before
