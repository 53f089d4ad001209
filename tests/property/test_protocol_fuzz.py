"""The console's message parser (`tiltrack.console.protocol.parse_command`) on any bytes: a
`Command` or a one-line `ProtocolError`, never another exception (issue 28: nesting past the
recursion limit, numbers past a float's range). `make test` runs 300 examples a strategy,
`make fuzz` 100,000 (`TILTRACK_FUZZ_EXAMPLES`)."""

import json
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tiltrack.console.protocol import COMMANDS, Command, ProtocolError, parse_command

EXAMPLES = int(os.environ.get("TILTRACK_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])
IMAGE = (320, 240)


def _parsed_or_refused(raw: str | bytes) -> None:
    try:
        command = parse_command(raw, IMAGE)
    except ProtocolError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert isinstance(command, Command) and command.kind in COMMANDS


@FUZZ
@given(st.binary(max_size=5000))
def test_any_bytes_give_a_command_or_a_protocol_error(raw: bytes) -> None:
    _parsed_or_refused(raw)


# JSON near the valid messages: their types and fields, with any values, nested anyhow.
_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20)
    | st.sampled_from(["9" * 400, "1e999", "-0", "NaN"]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=30)
_messages = st.fixed_dictionaries(
    {"type": st.sampled_from([*COMMANDS, "auth", ""])},
    optional={"parameters": st.dictionaries(st.sampled_from(["rho", "desired", "search",
                                                             "fx"]), _values, max_size=3),
              "u": _values, "v": _values, "sdp": _values, "x": _values})


@FUZZ
@given(_messages, st.booleans())
def test_messages_near_the_valid_ones_give_a_command_or_a_protocol_error(
        message: dict[str, object], as_bytes: bool) -> None:
    text = json.dumps(message, allow_nan=True)
    _parsed_or_refused(text.encode() if as_bytes else text)


@FUZZ
@given(st.integers(min_value=0, max_value=3000), st.sampled_from("[{"),
       st.sampled_from(["1", "9" * 500, '"x"', ""]))
def test_deep_nesting_and_long_numbers_are_refused_in_one_line(
        depth: int, opener: str, leaf: str) -> None:
    closer = "]" if opener == "[" else "}"
    inner = opener * depth + (leaf if opener == "[" else "") + closer * depth
    if opener == "{" and depth:
        inner = '{"a":' * depth + (leaf or "1") + "}" * depth
    _parsed_or_refused('{"type":"stop","x":' + (inner or "1") + "}")
