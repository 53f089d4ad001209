"""Fuzzing the command line (issue 14): any value of a numeric option, any --source, box,
board or scenario name, and any ROS parameter set at run time is taken, within its stated
range, or refused in one line that names it, with exit 2; never a traceback.

`make test` runs a few hundred examples of each, `make fuzz` as many as the scenario fuzz test
(`TILTRACK_FUZZ_EXAMPLES`).
"""

import argparse
import contextlib
import io
import math
import os
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tiltrack.arguments import NumberArgument
from tiltrack.cli import _parser
from tiltrack.params import ParameterError

EXAMPLES = int(os.environ.get("TILTRACK_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

# The least each command needs besides the option fuzzed (its other values valid).
REQUIRED = {
    ("run",): ["run", "paper", "--out", "o"],
    ("live",): ["live", "--source", "s", "--detector", "blob", "--out", "o"],
    ("vision", "pick-colour"): ["vision", "pick-colour", "--source", "s", "--box", "1,1,2,2"],
    ("vision", "frame"): ["vision", "frame", "--source", "s", "--out", "f.png"],
    ("calibrate",): ["calibrate", "--source", "s", "--board", "9x6", "--square", "0.02",
                     "--out", "c.yaml"],
    ("robustness",): ["robustness", "--out", "o"],
    ("suite",): ["suite", "--out", "o"],
    ("sweep",): ["sweep", "spec.toml", "--out", "o"],
    ("tune",): ["tune", "spec.toml", "--out", "o"],
    ("ros", "controller"): ["ros", "controller"],
    ("ros", "sim"): ["ros", "sim", "paper"],
    ("ros", "soak"): ["ros", "soak"],
    ("ros", "console"): ["ros", "console"],
}


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
              ) -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every (sub)command's path and parser."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [(path, parser)]
    return [found for name, sub in subs[0].choices.items()
            for found in _commands(sub, (*path, name))]


NUMERIC = sorted((path, action.option_strings[-1], action.type)
                 for path, sub in _commands(_parser()) for action in sub._actions
                 if isinstance(action.type, NumberArgument))


def test_every_numeric_option_has_a_range() -> None:
    # Every option the parser turns into a number does so through a range.
    plain = [(path, a.option_strings) for path, sub in _commands(_parser())
             for a in sub._actions if a.type in (int, float)]
    assert not plain, plain
    assert {option for _, option, _ in NUMERIC} >= {"--fps", "--duration", "--rate-factor",
                                                   "--wait", "--gif-seconds", "--square"}
    assert all(path in REQUIRED for path, _, _ in NUMERIC)


VALUES = st.one_of(
    st.sampled_from(["nan", "-nan", "inf", "-inf", "1e400", "-1e400", "0", "-0", "1e-320", "",
                     " ", "1_000", "0x10", "1e3", "5", "30", "-1", "2.5", "1" * 40,
                     "\uff19", "1,5", "None", "--out"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.text(max_size=10),
)


def _parse(argv: list[str]) -> tuple[argparse.Namespace | None, int | None, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return _parser().parse_args(argv), None, err.getvalue()
        except SystemExit as stop:
            return None, int(stop.code or 0), err.getvalue()


@FUZZ
@given(st.sampled_from(NUMERIC), VALUES, st.booleans())
def test_a_numeric_option_is_in_its_range_or_one_line_and_exit_2(
        case: tuple[tuple[str, ...], str, NumberArgument], text: str, joined: bool) -> None:
    path, option, kind = case
    given_as = [f"{option}={text}"] if joined else [option, text]
    args, code, err = _parse(REQUIRED[path] + given_as)
    if args is None:
        assert code == 2
        assert err.count("\n") == 1 and option in err and "error:" in err, err
        return
    value = getattr(args, option.lstrip("-").replace("-", "_"))
    assert isinstance(value, int if kind.integer else float)
    assert (kind.lo < value if kind.open_low else kind.lo <= value) and value <= kind.hi
    assert kind.integer or math.isfinite(value)


NAMES = st.one_of(st.text(max_size=12), st.sampled_from(
    ["0", "1", "1023", "1024", "-1", "99999999999999999999", ".", "/", "..", "paper", "paper.toml",
     "/dev/null", "nope/x.toml", "a\x00b", "~", "1,2,3,4", "1,2,3", "9x6", "0x0", "64x64",
     "65x2", "1e3,1,1,1", "-1,-1,5,5", "nan,1,2,3", "3x", "x3"]))


def _one_line(run: Any, *args: Any) -> Any:
    """The call's value, or None after a one-line ParameterError."""
    try:
        return run(*args)
    except ParameterError as exc:
        assert str(exc) and "\n" not in str(exc), str(exc)
        return None


@FUZZ
@given(NAMES)
def test_a_source_box_board_or_scenario_name_is_taken_or_one_line(text: str) -> None:
    from tiltrack.cli import _resolve

    scenario = _one_line(_resolve, text)
    assert scenario is None or scenario.simulation.duration > 0
    try:
        import cv2  # noqa: F401
    except ImportError:  # the vision extra's readers need OpenCV
        return
    from tiltrack.vision.boards import parse_board
    from tiltrack.vision.colour import parse_box
    from tiltrack.vision.live import open_source

    capture = _one_line(open_source, text)
    if capture is not None:
        capture.release()
    box = _one_line(parse_box, text, 320, 240)
    assert box is None or (box[2] > 0 and box[3] > 0 and box[0] + box[2] <= 320
                           and box[1] + box[3] <= 240)
    _one_line(parse_board, text, 0.025, False)


ROS_VALUES = st.one_of(
    st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=True),
    st.text(max_size=8), st.lists(st.floats(allow_nan=True), max_size=4),
    st.lists(st.integers(-(2**31), 2**31), max_size=4), st.lists(st.text(max_size=3),
                                                                 max_size=3))


@pytest.fixture(scope="module")
def belief() -> Any:
    from tiltrack.control.settings import NodeSettings, belief_scenario
    from tiltrack.scenario import load_builtin

    return belief_scenario(load_builtin("paper")), NodeSettings()


@FUZZ
@given(data=st.data())
def test_a_ros_parameter_set_at_run_time_is_taken_or_one_line(belief: Any, data: Any) -> None:
    # What the controller node's set-parameters callback runs: a refusal is its reason, one line
    # that starts with the parameter's name; a change taken is a valid belief.
    from tiltrack.control.settings import (
        NODE_PARAMETERS,
        ROS_PARAMETERS,
        NodeSettings,
        apply_parameters,
    )
    from tiltrack.params import Scenario

    names = st.sampled_from(sorted([*ROS_PARAMETERS, *NODE_PARAMETERS]))
    changes = data.draw(st.dictionaries(st.one_of(names, names, st.text(max_size=6)),
                                        ROS_VALUES, min_size=1, max_size=3))
    scenario, node = belief
    try:
        new, new_node = apply_parameters(scenario, node, changes)
    except ParameterError as exc:
        message = str(exc)
        assert "\n" not in message, message
        assert any(message.startswith(name if name.isidentifier() else repr(name))
                   for name in changes), message
    else:
        assert isinstance(new, Scenario) and isinstance(new_node, NodeSettings)
