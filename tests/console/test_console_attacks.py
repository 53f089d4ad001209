"""The console as an attacker on the same machine meets it (issue 28), over loopback only, a
real uvicorn and raw sockets where a well-behaved client library would not misbehave:

- a request or WebSocket naming a foreign Host is refused (DNS rebinding);
- a silent operator (it stopped reading after the handshake) does not keep anyone from the
  emergency stop, and loses the seat within its liveness timeout, to the oldest client that
  asked for it;
- crafted messages (deep nesting, huge numbers) close their connection with 1007 and one log
  line; an oversized one is refused (1009) before its payload is even sent;
- reconnecting does not refill the rate limit;
- idle and slow-header connections are closed within their timeouts, and connections beyond
  the cap at once;
- a disconnect prints nothing.
"""

import base64
import json
import logging
import os
import socket
import struct
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from tests.conftest import require_extra
from tiltrack.scenario import load_builtin

TOKEN = "a-token-of-twenty-four-c"


@pytest.fixture(scope="module")
def extras() -> None:
    for module in ("starlette", "uvicorn", "websockets"):
        require_extra(module)


def _hub(token: str | None = TOKEN, **kwargs: Any) -> Any:
    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.server import ConsoleHub

    return ConsoleHub(ConsoleOperator(load_builtin("static")), token, **kwargs)


@contextmanager
def serving(hub: Any, **kwargs: Any) -> Iterator[tuple[str, int]]:
    from tiltrack.console.server import serve

    console = serve(hub, **kwargs)
    try:
        host, port = console.address.rsplit(":", 1)
        yield host, int(port)
    finally:
        console.stop()


def _http(port: int, host_header: str, path: str = "/") -> int:
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: {host_header}\r\nConnection: close\r\n\r\n"
                  .encode())
        head = s.recv(4096).decode("latin-1")
    return int(head.split()[1])


def _raw_websocket(port: int, query: str, host_header: str | None = None,
                   receive_buffer: int | None = None) -> tuple[socket.socket, bytes]:
    """A WebSocket opened by hand: the socket and what came after the handshake's headers."""
    s = socket.socket()
    if receive_buffer is not None:  # a small window: a client that stops reading fills it
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
    s.settimeout(10)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws{query} HTTP/1.1\r\nHost: {host_header or f'127.0.0.1:{port}'}\r\n"
               "Upgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               "Sec-WebSocket-Extensions: permessage-deflate; client_max_window_bits\r\n"
               "\r\n").encode())
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = s.recv(4096)
        if not chunk:
            break
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 101"), head
    assert b"sec-websocket-extensions" not in head.lower()  # no compression to inflate
    return s, rest


def _frame(payload: bytes, opcode: int = 1, length: int | None = None) -> bytes:
    """A masked client frame (RFC 6455); `length` may claim more than the payload."""
    n = len(payload) if length is None else length
    head = bytes([0x80 | opcode])
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 1 << 16:
        head += bytes([0x80 | 126]) + struct.pack("!H", n)
    else:
        head += bytes([0x80 | 127]) + struct.pack("!Q", n)
    mask = os.urandom(4)
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def _close_code(s: socket.socket, timeout: float = 10.0) -> int | None:
    """Read server frames until a close frame: its code (None: the connection just ended)."""
    s.settimeout(timeout)
    buffer = b""
    while True:
        try:
            chunk = s.recv(65536)
        except (ConnectionResetError, TimeoutError):
            return None
        if not chunk:
            return None
        buffer += chunk
        while len(buffer) >= 2:
            opcode, n = buffer[0] & 0x0F, buffer[1] & 0x7F
            at = 2
            if n == 126:
                n, at = struct.unpack("!H", buffer[2:4])[0], 4
            elif n == 127:
                n, at = struct.unpack("!Q", buffer[2:10])[0], 10
            if len(buffer) < at + n:
                break
            if opcode == 8:
                return int(struct.unpack("!H", buffer[at:at + 2])[0])
            buffer = buffer[at + n:]


def _client(port: int, role: str = "operator") -> Any:
    from websockets.sync.client import connect

    return connect(f"ws://127.0.0.1:{port}/ws?role={role}&token={TOKEN}", open_timeout=10)


def _next(ws: Any, kind: str, timeout: float = 10.0) -> dict[str, Any]:
    end = time.monotonic() + timeout
    while True:
        message = ws.recv(timeout=max(end - time.monotonic(), 0.01))
        if isinstance(message, str) and json.loads(message)["type"] == kind:
            return dict(json.loads(message))


def test_the_host_rule_takes_the_console_s_own_names_only() -> None:
    from tiltrack.console.access import HostRule

    loopback = HostRule.of("127.0.0.1")
    for host in ("127.0.0.1:8812", "localhost:8812", "LOCALHOST", "[::1]:8812", "localhost."):
        assert loopback.allows(host), host
    for host in ("attacker.example:8812", "10.0.0.5:8812", "127.0.0.1.attacker.example", "",
                 None, "[::1", "localhost:8812:9"):
        assert not loopback.allows(host), host
    named = HostRule.of("192.168.1.20", ["robot.local"])
    assert named.allows("192.168.1.20:8812") and named.allows("Robot.Local:8812")
    assert not named.allows("192.168.1.21:8812")
    every = HostRule.of("0.0.0.0")
    assert every.allows("192.168.1.21:8812") and every.allows("[fe80::1]:80")
    assert not every.allows("attacker.example:8812")


def test_a_foreign_host_is_refused_on_every_request_and_websocket(extras: None) -> None:
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    hub = _hub(token=None)  # loopback without a token: the default
    with serving(hub, allow_hosts=["robot.local"]) as (_, port):
        for path in ("/", "/console.js", "/state", "/nowhere"):
            assert _http(port, f"attacker.example:{port}", path) == 400
        assert _http(port, f"127.0.0.1:{port}") == 200
        assert _http(port, f"localhost:{port}") == 200
        assert _http(port, f"robot.local:{port}") == 200
        foreign = f"attacker.example:{port}"
        with pytest.raises(InvalidStatus):
            with connect(f"ws://127.0.0.1:{port}/ws?role=operator", open_timeout=10,
                         additional_headers={"Host": foreign},
                         origin=f"http://{foreign}") as ws:  # type: ignore[arg-type]
                ws.send('{"type": "stop"}')
        assert hub.seat.holder is None and not hub.operator.stopped


def test_a_silent_operator_neither_blocks_the_stop_nor_keeps_the_seat(extras: None) -> None:
    from tiltrack.console.transport import LIVENESS_TIMEOUT_S, PING_INTERVAL_S

    hub = _hub()
    hub.publish({"pad": "x" * 2000})  # the state pushed ten times a second fills its window
    with serving(hub) as (_, port):
        silent, _ = _raw_websocket(port, f"?role=operator&token={TOKEN}", receive_buffer=4096)
        try:
            end = time.monotonic() + 10
            while hub.seat.holder is None and time.monotonic() < end:
                time.sleep(0.01)
            holder = hub.seat.holder
            assert holder is not None
            with _client(port) as waiting:  # it asked to operate: it waits in line
                assert _next(waiting, "hello")["role"] == "viewer"
                waiting.send('{"type": "stop"}')  # the stop is never refused
                assert _next(waiting, "done") == {"type": "done"}
                assert hub.operator.stopped
                asked = time.monotonic()
                assert _next(waiting, "role", timeout=3 * (PING_INTERVAL_S +
                                                           LIVENESS_TIMEOUT_S)) == \
                    {"type": "role", "role": "operator"}
                freed_after = time.monotonic() - asked
                assert hub.seat.holder != holder
                waiting.send('{"type": "resume"}')  # it operates now
                assert _next(waiting, "done") == {"type": "done"}
                assert not hub.operator.stopped
        finally:
            silent.close()
    assert freed_after <= PING_INTERVAL_S + LIVENESS_TIMEOUT_S + 1.0, freed_after


def test_stops_that_arrive_together_are_carried_out_once(extras: None) -> None:
    import asyncio
    import threading

    from tiltrack.console.protocol import Command

    calls: list[str] = []
    release = threading.Event()

    class Operator:
        def apply(self, command: Command) -> None:
            calls.append(command.kind)
            release.wait(5)  # a ROS controller slow to answer

    hub = _hub()
    hub.operator = Operator()

    async def many() -> list[str | None]:
        stops = [asyncio.ensure_future(hub.emergency_stop(Command("stop"))) for _ in range(50)]
        await asyncio.sleep(0.1)
        release.set()
        return list(await asyncio.gather(*stops))

    assert asyncio.run(many()) == [None] * 50
    assert calls == ["stop"]


CRAFTED = [
    '{"type":"stop","x":' + "[" * 600 + "]" * 600 + "}",  # nesting past any recursion
    '{"type":"aim","u":' + "9" * 400 + ',"v":3}',  # an integer no float holds
    '{"type":"set","parameters":{"rho":[' + "1" * 400 + ',1,1]}}',
    '{"type":"set","parameters":{"rho":[1e999,1,1]}}',
    '{"type":"stop"' + "," * 3000 + "}",
    '{"type":"stop","x":"\\ud800"}',
    "\u0000" * 100,
]


def test_crafted_messages_close_with_1007_and_one_log_line_each(
        extras: None, caplog: pytest.LogCaptureFixture, capfd: pytest.CaptureFixture[str]
        ) -> None:
    hub = _hub()
    caplog.set_level(logging.DEBUG)
    with serving(hub) as (_, port):
        codes = []
        for k in range(1000):
            s, _ = _raw_websocket(port, f"?role=viewer&token={TOKEN}")
            with s:
                s.sendall(_frame(CRAFTED[k % len(CRAFTED)].encode("utf-8", "surrogatepass")))
                codes.append(_close_code(s))
        # Bytes that are not UTF-8 in a text frame are refused by the WebSocket layer.
        s, _ = _raw_websocket(port, f"?role=viewer&token={TOKEN}")
        with s:
            s.sendall(_frame(b"\xff\xfe"))
            invalid_utf8 = _close_code(s)
    assert codes == [1007] * 1000 and invalid_utf8 == 1007
    assert hub.refused_messages == 1000
    records = [r for r in caplog.records if r.name.startswith(("tiltrack", "uvicorn",
                                                                "asyncio", "websockets"))
               and r.levelno >= logging.INFO]  # (not asyncio's debug line at start)
    refused = [r for r in records if "message refused" in r.getMessage()]
    # One line per connection: the 1000 and the one not UTF-8, and nothing else.
    assert len(refused) == 1001 and all("\n" not in r.getMessage() for r in refused)
    assert len(records) == 1001, [r.getMessage() for r in records if r not in refused][:5]
    assert all(r.exc_info is None for r in records)
    err = capfd.readouterr().err
    assert "Traceback" not in err and "never retrieved" not in err
    assert not hub.operator.stopped


def test_an_oversized_message_is_refused_before_it_is_sent(extras: None) -> None:
    from tiltrack.console.protocol import MAX_TALK_BYTES

    hub = _hub()
    with serving(hub) as (_, port):
        for claimed in (MAX_TALK_BYTES + 1, 15 << 20):
            s, _ = _raw_websocket(port, f"?role=operator&token={TOKEN}")
            with s:
                s.sendall(_frame(b"{", length=claimed)[:-1])  # the header and mask alone
                assert _close_code(s) == 1009  # "too big", with nothing buffered


def test_reconnecting_does_not_refill_the_rate_limit(extras: None) -> None:
    hub = _hub(rate=2.0, burst=10)
    accepted = 0
    start = time.monotonic()
    with serving(hub) as (_, port):
        for _ in range(5):
            with _client(port) as ws:
                _next(ws, "hello")
                for _ in range(20):
                    ws.send('{"type": "pause"}')
                    reply = json.loads(ws.recv(timeout=10))
                    while reply["type"] == "state":
                        reply = json.loads(ws.recv(timeout=10))
                    accepted += reply["type"] == "done"
    elapsed = time.monotonic() - start
    # One bucket for the five connections: its burst and what it refilled meanwhile.
    assert 10 <= accepted <= 10 + 2.0 * elapsed + 1, (accepted, elapsed)


def test_idle_and_slow_connections_are_closed_and_connections_are_capped(extras: None) -> None:
    from tiltrack.console.transport import HEADER_TIMEOUT_S, MAX_CONNECTIONS

    hub = _hub()
    with serving(hub) as (_, port):
        idle = [socket.create_connection(("127.0.0.1", port), timeout=30) for _ in range(10)]
        slow = [socket.create_connection(("127.0.0.1", port), timeout=30) for _ in range(10)]
        start = time.monotonic()
        for s in slow:
            s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        ended: dict[int, float] = {}
        while len(ended) < 20 and time.monotonic() - start < HEADER_TIMEOUT_S + 10:
            for k, s in enumerate(slow):  # a header byte a second, never the end
                if k + 10 not in ended:
                    try:
                        s.sendall(b"X")
                    except OSError:
                        ended[k + 10] = time.monotonic() - start
            for k, s in enumerate(idle + slow):
                if k not in ended:
                    s.setblocking(False)
                    try:
                        if s.recv(1) == b"":
                            ended[k] = time.monotonic() - start
                    except BlockingIOError:
                        pass
                    except OSError:
                        ended[k] = time.monotonic() - start
            time.sleep(1.0)
        for s in idle + slow:
            s.close()
        assert len(ended) == 20 and max(ended.values()) <= HEADER_TIMEOUT_S + 2.5, ended
        assert min(ended.values()) >= HEADER_TIMEOUT_S - 0.5
        # Beyond the cap a connection is closed at once; the server serves again after.
        many = [socket.create_connection(("127.0.0.1", port), timeout=10)
                for _ in range(MAX_CONNECTIONS + 5)]
        try:
            time.sleep(0.5)
            closed = 0
            for s in many:
                s.setblocking(False)
                try:
                    closed += s.recv(1) == b""
                except BlockingIOError:
                    pass
                except OSError:
                    closed += 1
            assert closed >= 5
        finally:
            for s in many:
                s.close()
        time.sleep(0.5)
        assert _http(port, f"127.0.0.1:{port}") == 200


def test_a_disconnect_prints_nothing(extras: None, caplog: pytest.LogCaptureFixture,
                                     capfd: pytest.CaptureFixture[str]) -> None:
    import gc

    hub = _hub()
    caplog.set_level(logging.DEBUG)
    with serving(hub) as (_, port):
        for k in range(30):
            s, _ = _raw_websocket(port, f"?role={'operator' if k % 2 else 'viewer'}"
                                        f"&token={TOKEN}")
            if k % 3 == 0:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            s.close()  # gone without a close frame (a reset, every third)
        with _client(port) as ws:
            _next(ws, "hello")
        time.sleep(0.5)
        gc.collect()  # an unretrieved task's exception is reported when it is collected
    assert hub.clients == 0 and hub.seat.holder is None
    said = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert said == []
    err = capfd.readouterr().err
    assert "Traceback" not in err and "never retrieved" not in err
