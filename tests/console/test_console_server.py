"""The console's server on loopback, a real uvicorn and real WebSocket clients: the token on
the state and every WebSocket, one operator, the emergency stop over the socket, and a flood of
bad messages that closes only its own connections while the robot's loop runs exactly as
without a console. As an attacker tries it (issue 28): foreign Host names, a silent operator,
crafted and oversized messages, reconnect floods, idle and slow connections.
(The page itself, in a browser: test_page.py.)"""

import itertools
import math
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra, with_simulation
from tiltrack.scenario import load_builtin

TOKEN = "a-token-of-twenty-four-c"


@pytest.fixture(scope="module")
def extras() -> None:
    for module in ("starlette", "uvicorn", "websockets"):
        require_extra(module)


@contextmanager
def serving(hub: Any) -> Iterator[str]:
    from tiltrack.console.server import serve

    console = serve(hub)
    try:
        yield console.address
    finally:
        console.stop()


def _hub(scenario: Any, token: str | None = TOKEN, **kwargs: Any) -> Any:
    from tiltrack.console.operator import ConsoleOperator
    from tiltrack.console.server import ConsoleHub

    return ConsoleHub(ConsoleOperator(scenario), token, **kwargs)


def _get(url: str, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}),
                                    timeout=10) as answer:
            return answer.status, answer.read()
    except urllib.error.HTTPError as refused:
        return refused.code, b""


def test_the_state_shows_the_token_and_the_page_holds_none(extras: None) -> None:
    hub = _hub(load_builtin("static"))
    hub.publish({"t": 1.5, "mode": "tracking"})
    with serving(hub) as address:
        path = "/state"
        assert _get(f"http://{address}{path}")[0] == 401
        assert _get(f"http://{address}{path}?token=wrong-{TOKEN}")[0] == 401
        assert _get(f"http://{address}{path}", {"Authorization": "Bearer nope"})[0] == 401
        assert _get(f"http://{address}{path}?token={TOKEN}")[0] == 200
        for path in ("/", "/console.js", "/console.css"):  # nothing secret: open to all
            assert _get(f"http://{address}{path}")[0] == 200
        with urllib.request.urlopen(f"http://{address}/?token={TOKEN}", timeout=10) as answer:
            assert answer.headers.get("Set-Cookie") is None  # no credential in a cookie
        status, page = _get(f"http://{address}/")
        assert status == 200 and b"Emergency stop" in page
        assert b"http://" not in page and b"https://" not in page  # nothing from elsewhere
        assert b"http://" not in _get(f"http://{address}/console.js?token={TOKEN}")[1]
        assert _get(f"http://{address}/state?token={TOKEN}")[1] == \
            b'{"t":1.5,"mode":"tracking"}'


def _connect(address: str, token: str | None, role: str = "operator") -> Any:
    from websockets.sync.client import connect

    query = f"?role={role}" + ("" if token is None else f"&token={token}")
    return connect(f"ws://{address}/ws{query}", open_timeout=10, max_size=2**22)


def _reply(ws: Any) -> dict[str, Any]:
    """The next message that is not a state push."""
    import json

    while True:
        message = json.loads(ws.recv(timeout=10))
        if message["type"] != "state":
            return message


def test_a_websocket_needs_the_token_and_one_client_operates(extras: None) -> None:
    from websockets.exceptions import ConnectionClosed, InvalidStatus

    hub = _hub(load_builtin("static"))
    with serving(hub) as address:
        for token in (None, "wrong", TOKEN + "x"):
            with pytest.raises((InvalidStatus, ConnectionClosed)):
                with _connect(address, token) as ws:
                    if token is None:  # asked for it (a page's user types it in), then closed
                        assert _reply(ws) == {"type": "auth-required"}
                    ws.recv(timeout=10)
        with _connect(address, TOKEN) as first, _connect(address, TOKEN) as second:
            assert _reply(first) == {"type": "hello", "role": "operator"}
            assert _reply(second) == {"type": "hello", "role": "viewer"}
            second.send('{"type": "pause"}')
            assert _reply(second)["reason"] == "viewer: another client operates"
            assert not hub.operator.stopped and not hub.operator.paused
            second.send('{"type": "stop"}')  # the emergency stop is everyone's
            assert _reply(second) == {"type": "done"} and hub.operator.stopped
            first.send('{"type": "resume"}')
            assert _reply(first) == {"type": "done"} and not hub.operator.stopped
            first.send('{"type": "stop"}')
            assert _reply(first) == {"type": "done"} and hub.operator.stopped
            first.send('{"type": "set", "parameters": {"rho": [-1, 1, 1]}}')
            assert _reply(first)["reason"].startswith("rho refused: controller.rho[0]")
            first.send('{"type": "resume"}')
            assert _reply(first) == {"type": "done"} and not hub.operator.stopped
        # The seat is given back once the server has seen both close, which on a loaded
        # machine comes a little after the clients' side has closed.
        end = time.monotonic() + 10
        while hub.seat.holder is not None and time.monotonic() < end:
            time.sleep(0.01)
        assert hub.seat.holder is None
        with _connect(address, TOKEN) as third:  # the seat was given back
            assert _reply(third)["role"] == "operator"


def test_past_the_rate_limit_commands_are_refused_but_never_the_stop(extras: None) -> None:
    hub = _hub(load_builtin("static"), rate=1.0, burst=3)
    with serving(hub) as address, _connect(address, TOKEN) as ws:
        _reply(ws)
        replies = []
        for _ in range(5):
            ws.send('{"type": "pause"}')
            replies.append(_reply(ws)["type"])
        assert replies == ["done"] * 3 + ["refused"] * 2
        ws.send('{"type": "stop"}')
        assert _reply(ws) == {"type": "done"} and hub.operator.stopped


BAD = ['{"type": "stop"', "[]", '{"type": "launch"}', '{"type": "set", "parameters": {"fx": 1}}',
       '{"type": "aim", "u": -1, "v": 0}', "x" * 20_000, '{"a": ' * 40 + "1" + "}" * 40,
       '{"type": "set", "parameters": {"rho": [NaN, 1, 1]}}']


def test_a_thousand_bad_messages_close_their_connections_and_leave_the_loop_untouched(
        extras: None) -> None:
    from websockets.exceptions import ConnectionClosed

    from tiltrack.sim.loop import run_loop

    scenario = with_simulation(load_builtin("noisy"), duration=240.0)
    hub = _hub(scenario)

    class Publishing:
        def step(self, *args: Any) -> Any:
            out = hub.operator.step(*args)
            hub.publish({"t": float(args[0]), "v": float(out[0]["command"][0])})
            return out

    traces: list[Any] = []
    loop = threading.Thread(target=lambda: traces.append(
        run_loop([scenario], 1, controller=Publishing())[0]))
    with serving(hub) as address:
        loop.start()
        closed = 0
        for k in range(1000):
            with _connect(address, TOKEN) as ws:
                _reply(ws)
                ws.send(BAD[k % len(BAD)])
                try:
                    while True:
                        ws.recv(timeout=10)
                except ConnectionClosed:
                    closed += 1
        assert loop.is_alive() or traces, "the loop ended early"
        with _connect(address, TOKEN) as ws:  # the server is still up, the seat free
            assert _reply(ws)["role"] == "operator"
        loop.join(300)
    assert closed == 1000 and hub.refused_messages == 1000
    assert not hub.operator.stopped and hub.operator.scenario == scenario
    alone, _ = run_loop([scenario], 1)
    np.testing.assert_array_equal(traces[0][0], alone[0])  # as if no console were there


def test_tiltrack_run_console_stops_the_simulated_robot_from_the_socket(
        extras: None, tmp_path: Path) -> None:
    # The run at real time with the console: the stop sent when the page shows t = 1.5 s; the
    # trace has zero commands from the next steps on, latched to the end (no resume).
    import json
    import subprocess
    import sys

    from tiltrack.scenario import scenario_to_toml

    path = tmp_path / "short.toml"
    path.write_text(scenario_to_toml(with_simulation(load_builtin("static"), duration=5.0)))
    out = tmp_path / "out"
    with subprocess.Popen([sys.executable, "-m", "tiltrack.cli", "run", str(path), "--out",
                           str(out), "--console", "--port", "0"], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True) as process:
        try:
            line = process.stdout.readline()  # type: ignore[union-attr]
            assert line.startswith("console: http://127.0.0.1:"), line
            address = line.split("//")[1].split("/")[0]
            with _connect(address, None) as ws:
                assert _reply(ws)["role"] == "operator"
                seen = 0.0
                while seen < 1.5:
                    message = json.loads(ws.recv(timeout=30))
                    if message["type"] == "state" and message["state"]:
                        seen = message["state"]["t"]
                ws.send('{"type": "stop"}')
                assert _reply(ws) == {"type": "done"}
            rest, err = process.communicate(timeout=60)
            assert process.returncode == 0, err
        finally:
            process.kill()
    # The same metrics as a run without the console (issue 27: it printed one line).
    for said in ("x_e: decay rate", "steady state (last", "RMS image error, second half",
                 "time lost", "wrote 7 files"):
        assert said in rest, rest
    trace = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    moving = np.abs(trace["v"]) + np.abs(trace["w"]) + np.abs(trace["w_t"]) > 0
    first_zero = trace["t"][np.flatnonzero(~moving & (trace["t"] > seen))[0]]
    assert np.any(moving[(trace["t"] > 0.1) & (trace["t"] < seen)])
    # Measured here: zero from the next step on (0.033 s after the state the page saw, 3 runs).
    assert first_zero - seen < 0.5
    assert not np.any(moving[trace["t"] >= first_zero])  # latched


def test_the_page_gets_the_camera_at_its_frame_rate(extras: None) -> None:
    # A 30 Hz run through rendered frames, paced at real time: the frames reach a client as
    # JPEG messages at >= 25 of the camera's 30 a second, each one a new picture of the
    # camera's size. (A second of the camera's is one of robot time: on a loaded machine the
    # paced loop falls behind the wall clock, and the console is held to what the camera made.)
    cv2 = require_extra("cv2")
    from websockets.exceptions import ConnectionClosed

    from tiltrack.cli import _with_vision
    from tiltrack.console.frames import ConsoleFrames
    from tiltrack.console.server import PacedOperator
    from tiltrack.sim.loop import run_loop
    from tiltrack.vision.camera import RenderedCamera, camera_seed

    scenario = with_simulation(_with_vision(load_builtin("straight"), "blob"), duration=4.0)
    hub = _hub(scenario)
    camera = RenderedCamera(scenario, camera_seed(scenario, 0), ConsoleFrames(hub, scenario))
    loop = threading.Thread(target=lambda: run_loop([scenario], 1, {0: camera},
                                                    controller=PacedOperator(hub)))
    with serving(hub) as address, _connect(address, TOKEN, role="viewer") as ws:
        loop.start()
        frames: list[tuple[float, bytes]] = []
        try:
            while True:
                message = ws.recv(timeout=10)
                if isinstance(message, bytes):
                    frames.append((time.monotonic(), message))
                if not loop.is_alive():
                    break
        except (ConnectionClosed, TimeoutError):
            pass
        loop.join(60)
    from tiltrack.console.server import FRAME_HEADER

    stamps = [FRAME_HEADER.unpack(data[:FRAME_HEADER.size]) for _, data in frames]
    # Over the middle two seconds of the run (the first and last frames: start-up and the end).
    t = np.array([stamp[1] for stamp in stamps])
    middle = (t > 0.5) & (t < 2.5)
    rate = (middle.sum() - 1) / (t[middle][-1] - t[middle][0])
    wall = np.array([when for when, _ in frames])[middle]
    assert rate >= 25.0, (rate, (middle.sum() - 1) / (wall[-1] - wall[0]))
    assert all(b[1] > a[1] for a, b in itertools.pairwise(stamps))  # t, in order, each new
    pictures = [cv2.imdecode(np.frombuffer(data[FRAME_HEADER.size:], np.uint8),
                             cv2.IMREAD_COLOR) for _, data in frames[:10]]
    assert all(p.shape == (240, 320, 3) for p in pictures)
    assert all(a.tobytes() != b.tobytes() for a, b in itertools.pairwise(pictures))


def test_a_page_hands_its_token_in_its_first_message_when_asked_and_other_origins_are_refused(
        extras: None) -> None:
    # No cookie: the page's WebSocket shows the token in its first message. A WebSocket from
    # a page of another origin is refused even with it.
    import json

    from websockets.exceptions import ConnectionClosed, InvalidStatus
    from websockets.sync.client import connect

    hub = _hub(load_builtin("static"))
    with serving(hub) as address:
        with urllib.request.urlopen(f"http://{address}/", timeout=10) as answer:
            policy = answer.headers["Content-Security-Policy"]
        assert "script-src 'self'" in policy and "frame-ancestors 'none'" in policy
        with connect(f"ws://{address}/ws", open_timeout=10,
                     origin=f"http://{address}") as ws:  # type: ignore[arg-type]
            assert _reply(ws) == {"type": "auth-required"}
            ws.send(json.dumps({"type": "auth", "token": TOKEN}))
            assert _reply(ws)["type"] == "hello"
        for first in (json.dumps({"type": "auth", "token": "wrong" * 5}), '{"type": "stop"}'):
            with pytest.raises(ConnectionClosed) as closed:
                with connect(f"ws://{address}/ws", open_timeout=10) as ws:
                    ws.send(first)
                    assert _reply(ws) == {"type": "auth-required"}
                    ws.recv(timeout=10)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
        assert not hub.operator.stopped
        for origin in ("http://evil.example", f"https://{address}"):  # a site, a scheme
            with pytest.raises((InvalidStatus, ConnectionClosed)):
                with connect(f"ws://{address}/ws?token={TOKEN}", open_timeout=10,
                             origin=origin) as ws:  # type: ignore[arg-type]
                    ws.recv(timeout=10)


def test_the_paced_operator_waits_for_each_step_and_counts_only_the_loops_own_time(
        extras: None) -> None:
    # A hand-computed case with a scripted clock: steps at t = 0, 0.1, 0.2 s at twice real time
    # (due at wall 10.0, 10.05, 10.1 s). The clock reads (entered, woke, done) per step.
    from tiltrack.console.server import PacedOperator
    from tiltrack.control.controller import STEP_OUTPUT

    events: list[tuple[str, float]] = []  # what the pacer did, in order

    class Operator:
        def step(self, t: float, *args: Any) -> Any:
            events.append(("step", t))
            return np.zeros(1, STEP_OUTPUT)

    class Hub:
        def __init__(self) -> None:
            self.operator = Operator()

        def publish_step(self, t: float, record: Any) -> None:
            events.append(("published", t))

        def hand_over(self) -> None:
            events.append(("hand over", math.nan))

    readings = iter([10.0, 10.0, 10.002,  # step 0: starts the clock, no wait
                     10.010, 10.05, 10.053,  # step 1: entered 8 ms after step 0 ended
                     10.120, 10.120, 10.121])  # step 2: late (due 10.1): no wait
    pacer = PacedOperator(Hub(), rate_factor=2.0, clock=lambda: next(readings),
                          sleep=lambda s: events.append(("wait", s)), keep_busy=True)
    for t in (0.0, 0.1, 0.2):
        pacer.step(t, 0.1, None, None, None, None)  # type: ignore[arg-type]
    assert pacer.busy_s is not None
    np.testing.assert_allclose(pacer.busy_s, [0.008 + 0.003, 0.067 + 0.001])
    # Each step hands the console the last one's work before it waits (the console's work
    # falls in the wait), then steps and publishes.
    names = [name for name, _ in events]
    assert names == ["hand over", "step", "published",  # step 0: no wait
                     "hand over", "wait", "step", "published",
                     "hand over", "step", "published"]  # step 2: late
    np.testing.assert_allclose([v for name, v in events if name == "wait"], [0.04])
    assert [v for name, v in events if name == "published"] == [0.0, 0.1, 0.2]
