"""The console's core (issue 13, begun): its messages parsed and bounded, its access rules.

The server and the page are not built yet; these are the rules they will run on, each against
a hand-computed case or a property over any input.
"""

import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tiltrack.console.access import (
    MIN_TOKEN_CHARS,
    OperatorSeat,
    RateLimiter,
    console_token,
    is_loopback,
    token_matches,
)
from tiltrack.console.protocol import (
    CONSOLE_PARAMETERS,
    MAX_MESSAGE_BYTES,
    Command,
    ProtocolError,
    parse_command,
)
from tiltrack.control.settings import ROS_PARAMETERS
from tiltrack.params import ParameterError

IMAGE = (320, 240)
EXAMPLES = int(os.environ.get("TILTRACK_FUZZ_EXAMPLES", "300"))


@pytest.mark.parametrize(("message", "command"), [
    ('{"type": "stop"}', Command("stop")),
    ('{"type": "resume"}', Command("resume")),
    ('{"type": "pause"}', Command("pause")),
    ('{"type": "set", "parameters": {"desired": [10, -5, 40], "rho": [0.1, 0.1, 0.1]}}',
     Command("set", {"desired": [10, -5, 40], "rho": [0.1, 0.1, 0.1]})),
    ('{"type": "set", "parameters": {"supervisor_enabled": false}}',
     Command("set", {"supervisor_enabled": False})),
    ('{"type": "aim", "u": 160.5, "v": 0}', Command("aim", pixel=(160.5, 0.0))),
])
def test_the_messages_a_page_sends_parse(message: str, command: Command) -> None:
    assert parse_command(message, IMAGE) == command
    assert parse_command(message.encode(), IMAGE) == command


@pytest.mark.parametrize(("message", "reason"), [
    ("", "message: must be a JSON object"),
    ("[1, 2]", "message: must be a JSON object"),
    (b"\xff\xfe{}", "message: must be a JSON object"),
    ('{"type": "launch"}', "type: must be one of stop, resume, pause, track, set, aim, talk, hangup"),
    ('{"type": "stop", "force": 1}', "stop: unknown field 'force'"),
    ('{"type": "set", "parameters": {}}', "set.parameters: must be an object of at least one"),
    ('{"type": "set", "parameters": {"max_wheel_speed": 9}}',
     "set: 'max_wheel_speed' is not a parameter a console may set"),
    ('{"type": "set", "parameters": {"rho": [NaN, 1, 1]}}', "message: NaN is not a number"),
    ('{"type": "set", "parameters": {"rho": [1e999, 1, 1]}}', "set.rho: must be a finite"),
    ('{"type": "set", "parameters": {"desired": {"x": 1}}}', "set.desired: must be"),
    ('{"type": "set", "parameters": {"desired": [[1], 2, 3]}}', "message: must be nested at"),
    ('{"type": "aim", "u": 400, "v": 10}', "aim.u: must be in [0, 320] px"),
    ('{"type": "aim", "u": 10, "v": true}', "aim.v: must be in [0, 240] px"),
    ('{"type": "stop", "x": ' + "[" * 50 + "]" * 50 + "}", "message: must be nested at most"),
    ('{"type": "stop", "pad": "' + "x" * MAX_MESSAGE_BYTES + '"}',
     f"message: must be at most {MAX_MESSAGE_BYTES} bytes"),
])
def test_a_bad_message_is_refused_in_one_line(message: str | bytes, reason: str) -> None:
    with pytest.raises(ProtocolError) as info:
        parse_command(message, IMAGE)
    assert str(info.value).startswith(reason) and "\n" not in str(info.value), str(info.value)


def test_the_console_sets_only_controller_parameters_the_node_knows() -> None:
    assert set(CONSOLE_PARAMETERS) <= set(ROS_PARAMETERS)
    assert not {"max_wheel_speed", "fx", "wheel_base", "tilt_max"} & set(CONSOLE_PARAMETERS)


JSONISH = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4), max_leaves=12)


@st.composite
def messages(draw: st.DrawFn) -> str | bytes:
    """Any bytes or text, or JSON that looks like a command with a part wrong."""
    kind = draw(st.sampled_from(["bytes", "text", "near"]))
    if kind == "bytes":
        return draw(st.binary(max_size=64))
    if kind == "text":
        return draw(st.text(max_size=64))
    body = {"type": draw(st.sampled_from(["stop", "set", "aim", "Stop", "", None]))}
    body |= draw(st.dictionaries(st.sampled_from(["parameters", "u", "v", "type", "x"]),
                                 JSONISH, max_size=3))
    if draw(st.booleans()):
        body["parameters"] = draw(st.dictionaries(st.sampled_from([*CONSOLE_PARAMETERS, "fx"]),
                                                  JSONISH, max_size=3))
    return json.dumps(body)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(messages())
def test_any_message_is_a_command_or_one_line(raw: str | bytes) -> None:
    try:
        command = parse_command(raw, IMAGE)
    except ProtocolError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert command.kind in ("stop", "resume", "pause", "track", "set", "aim")
        if command.pixel is not None:
            assert 0 <= command.pixel[0] <= 320 and 0 <= command.pixel[1] <= 240


def test_loopback_needs_no_token_and_any_other_address_does(tmp_path: Path) -> None:
    for host in ("127.0.0.1", "::1", "localhost", "127.0.0.2"):
        assert is_loopback(host) and console_token(host, None) is None
    for host in ("0.0.0.0", "192.168.1.20", "::", "robot.local"):
        assert not is_loopback(host)
        token = console_token(host, None)
        assert token is not None and len(token) >= 40
        assert console_token(host, None) != token  # a fresh one each start
    path = tmp_path / "token"
    path.write_text("s3cret-token-of-20ch\n")
    assert console_token("0.0.0.0", path) == "s3cret-token-of-20ch"
    assert console_token("127.0.0.1", path) == "s3cret-token-of-20ch"  # a file's always counts
    path.write_text("short\n")
    with pytest.raises(ParameterError, match=f"at least {MIN_TOKEN_CHARS} printable"):
        console_token("0.0.0.0", path)
    with pytest.raises(ParameterError, match="--token-file: cannot read"):
        console_token("0.0.0.0", tmp_path / "missing")


def test_the_token_comparison_takes_only_the_token() -> None:
    assert token_matches(None, None) and token_matches(None, "anything")
    assert token_matches("abc-123-def-456-ghi", "abc-123-def-456-ghi")
    for wrong in (None, "", "abc-123-def-456-gh", "abc-123-def-456-ghi ", "ABC-123-def-456-ghi",
                  "\udcff"):
        assert not token_matches("abc-123-def-456-ghi", wrong)


def test_one_operator_at_a_time() -> None:
    seat = OperatorSeat()
    assert seat.claim("a") == "operator"
    assert seat.claim("b") == "viewer" and seat.claim("a") == "operator"
    seat.release("b")  # not the holder: nothing changes
    assert seat.claim("b") == "viewer"
    seat.release("a")
    assert seat.claim("b") == "operator" and seat.claim("a") == "viewer"


def test_the_rate_limit_by_hand() -> None:
    limit = RateLimiter(rate=10.0, burst=5)
    assert [limit.allow(0.0) for _ in range(7)] == [True] * 5 + [False] * 2
    assert limit.allow(0.05) is False  # half a command refilled
    assert limit.allow(0.1) is True  # one
    assert sum(limit.allow(10.0) for _ in range(10)) == 5  # refilled to the burst, no more
    with pytest.raises(ParameterError):
        RateLimiter(rate=0.0)


@given(st.lists(st.floats(0.0, 0.5), min_size=1, max_size=300))
def test_the_rate_limit_never_lets_more_through_than_burst_plus_rate_times_time(
        gaps: list[float]) -> None:
    limit = RateLimiter(rate=20.0, burst=40)
    now, taken = 0.0, 0
    for gap in gaps:
        now += gap
        taken += limit.allow(now)
    assert taken <= 40 + 20.0 * now + 1e-9


def test_a_freed_seat_goes_to_the_oldest_client_that_asked() -> None:
    seat = OperatorSeat()
    assert [seat.claim(c) for c in ("a", "b", "c", "d")] == ["operator"] + ["viewer"] * 3
    seat.release("c")  # it left the line
    seat.release("a")
    assert seat.holder == "b" and seat.role("b") == "operator" and seat.role("d") == "viewer"
    seat.release("b")
    assert seat.holder == "d" and seat.waiting == []
    seat.release("d")
    assert seat.holder is None


def test_one_bucket_per_address_and_credential() -> None:
    from tiltrack.console.access import RateLimits

    limits = RateLimits(rate=1.0, burst=3, capacity=2)
    me, other = ("127.0.0.1", "t"), ("127.0.0.2", "t")
    assert [limits.allow(me, 0.0) for _ in range(4)] == [True] * 3 + [False]
    assert limits.allow(other, 0.0)  # another address: its own bucket
    assert not limits.allow(me, 0.5)  # the same client, later: half a command refilled
    assert limits.allow(me, 1.0)
    limits.allow(("127.0.0.3", None), 1.0)  # over capacity: the least recent goes
    assert len(limits._buckets) == 2 and other not in limits._buckets


def test_a_token_file_readable_by_others_is_warned_of(tmp_path: Path) -> None:
    from tiltrack.console.access import token_file_warning

    path = tmp_path / "token"
    path.write_text("s3cret-token-of-20ch\n")
    path.chmod(0o600)
    assert token_file_warning(path) is None and token_file_warning(None) is None
    path.chmod(0o644)
    warning = token_file_warning(path)
    assert warning is not None and "mode 0644" in warning and "chmod 600" in warning
    assert "\n" not in warning


def test_the_token_is_printed_only_when_made_and_never_in_the_address(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tiltrack.cli import ConsoleOptions, _print_console

    _print_console("http://0.0.0.0:8800/", "made-here-0123456789", ConsoleOptions("0.0.0.0"))
    assert capsys.readouterr().out == ("console: http://0.0.0.0:8800/ token: made-here-0123456789"
                                       " (type it into the page)\n")
    given = ConsoleOptions("0.0.0.0", token_file=tmp_path / "token")
    _print_console("http://0.0.0.0:8800/", "from-a-file-0123456789", given)
    out = capsys.readouterr().out
    assert "from-a-file" not in out and out.startswith("console: http://0.0.0.0:8800/ (")
    _print_console("http://127.0.0.1:8800/", None, ConsoleOptions())
    assert capsys.readouterr().out == "console: http://127.0.0.1:8800/\n"
