"""The console's web server (Starlette on uvicorn; the `console` extra): the page, the robot's
state and the operator's commands, over HTTP and one WebSocket.

- **Host.** Every request and WebSocket must name one of the console's own hosts
  (`access.HostRule`: the loopback names, the bound address, `--allow-host`); any other is
  refused (400, or a WebSocket closed before it opens), so a rebound domain reaches nothing.
- **The credential** never travels in a cookie (a cookie goes to every port of the host). The
  page's user types the token into the page, which keeps it in memory only and hands it to
  the WebSocket when asked (``{"type": "auth-required"}``), in its first message,
  ``{"type": "auth", "token": ...}``: it is never in an address, which a browser records in
  its history and sessions, fragment and query alike.
  A script may show it as ``Authorization: Bearer`` or ``?token=`` on `/ws` and `/state`.
  The page's own files are served to anyone; `/state` and `/ws` need the token. A WebSocket
  from a page of another origin (its scheme included) is refused.
- **Roles.** The first client that asks (``?role=operator``) operates and everyone else views;
  when the seat frees, the oldest that asked gets it and is told (``{"type": "role"}``). The
  emergency stop is anyone's, never rate-limited, and stops arriving together are carried out
  once. An operator's other messages are rate-limited per address and credential, parsed
  (`protocol.parse_command`) and carried out (`operator.ConsoleOperator.apply`), each answered
  with ``{"type": "done"}`` or ``{"type": "refused", "reason": ...}``.
- **Bounds.** A message that is not valid closes its connection with 1007 and one log line;
  one too large is refused by the WebSocket layer (1009) before it is buffered. A dead client
  misses its pings and is dropped within `transport.LIVENESS_TIMEOUT_S`; headers must arrive
  within `transport.HEADER_TIMEOUT_S`; connections and WebSockets are capped.

The loop is never waited on: it publishes its steps (`StatePublisher.publish_step`) and its
frames, and the server sends the latest to each client.
"""

import asyncio
import contextlib
import itertools
import json
import logging
import math
import struct
import threading
import time
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlsplit

import numpy as np
from numpy.typing import NDArray
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from tiltrack.console.access import HostRule, OperatorSeat, RateLimits, token_matches
from tiltrack.console.protocol import MAX_TALK_BYTES, Command, ProtocolError, parse_command
from tiltrack.sim.loop import Delivery

__all__ = ["STATE_PERIOD_S", "ConsoleHub", "PacedOperator", "RunningConsole", "StatePublisher",
           "check_tls", "console_app", "serve"]

STATE_PERIOD_S = 0.1  # the state is sent to each client ten times a second
AUTH_TIMEOUT_S = 5.0  # a page's first message, its token, within this [s]
MAX_CLIENTS = 32  # WebSockets open at once
CLOSE_POLICY = 1008  # WebSocket close codes (RFC 6455): a policy violation (no token, a flood)
CLOSE_BAD_DATA = 1007  # a message that is not one
CLOSE_ERROR = 1011  # the server failed
CLOSE_FULL = 1013  # try again later: too many clients

_log = logging.getLogger("tiltrack.console")

STATIC = {  # what the page is made of: served by the project, nothing from elsewhere
    "/": ("index.html", "text/html; charset=utf-8"),
    "/console.js": ("console.js", "text/javascript; charset=utf-8"),
    "/console.css": ("console.css", "text/css; charset=utf-8"),
}
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self'; "
                               "img-src 'self' blob:; connect-src 'self'; media-src 'self' "
                               "blob:; frame-ancestors 'none'; base-uri 'none'; form-action "
                               "'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}
FRAME_HEADER = struct.Struct("<dd")  # a frame message: rendered [ms since the epoch], t [s]


def _static(name: str) -> bytes:
    return (resources.files("tiltrack.console") / "static" / name).read_bytes()


class ConsoleHub:
    """What the server's connections and the robot's loop share.

    Parameters
    ----------
    operator : ConsoleOperator or tiltrack.ros.console_node.RosOperator
        What the operator acts on: its ``apply(command)``, and its ``scenario`` (the camera,
        the set point drawn).
    token : str or None
        The token every request must show (`access.console_token`); None: none.
    rate, burst : float, int
        Each client's command rate limit (`access.RateLimits`: per address and credential).
    talk : RobotTalk, optional
        The robot's side of two-way audio (`tiltrack.console.talk`); None: no sound.
    """

    def __init__(self, operator: Any, token: str | None, rate: float = 20.0,
                 burst: int = 40, talk: Any = None) -> None:
        self.operator = operator
        self.talk = talk
        self.token = token
        self.limits = RateLimits(rate, burst)
        self.seat = OperatorSeat()
        self._stopping: asyncio.Future[str | None] | None = None  # the stop being carried out
        self.state: dict[str, Any] = {}
        self.frame: tuple[int, bytes] | None = None  # (number, the message: header, JPEG)
        self.refused_messages = 0
        self.clients = 0  # WebSockets open now
        self._ids = itertools.count()
        # Each connection's sender waits on its event; a new frame sets them all, from the
        # thread that made it, through the server's event loop.
        self._server_loop: asyncio.AbstractEventLoop | None = None
        self._frame_waiters: set[asyncio.Event] = set()

    def publish(self, state: dict[str, Any]) -> None:
        """The loop's latest state (JSON-safe values); never blocks the loop.

        Parameters
        ----------
        state : dict
        """
        self.state = state  # one reference swapped: the server reads whole snapshots

    def publish_frame(self, jpeg: bytes, t: float, rendered: float) -> None:
        """The camera's latest frame, JPEG; never blocks the loop.

        Parameters
        ----------
        jpeg : bytes
        t : float
            Its time [s].
        rendered : float
            The wall time it was rendered at [s since the epoch] (the page measures its
            latency from it).
        """
        number = 1 if self.frame is None else self.frame[0] + 1
        self.frame = (number, FRAME_HEADER.pack(rendered * 1000.0, t) + jpeg)
        loop = self._server_loop
        if loop is not None and self._frame_waiters:
            try:
                loop.call_soon_threadsafe(self._wake_senders)
            except RuntimeError:  # the server has stopped
                pass

    def publish_step(self, t: float, record: NDArray[np.void]) -> None:
        """A loop's latest step, as the page's state (`operator.ConsoleOperator.state`).

        Parameters
        ----------
        t : float
            Its time [s].
        record : ndarray of STEP_OUTPUT, shape ()
        """
        self.publish(self.operator.state(t, record))

    def hand_over(self) -> None:
        """Nothing to do: in this process the state and frames are published as they come
        (`process.ConsoleProcess.hand_over` hands them to a console in a process of its
        own)."""

    def _wake_senders(self) -> None:
        for event in self._frame_waiters:
            event.set()

    @property
    def image_size(self) -> tuple[int, int]:
        """The camera's (width, height) [px]: an aim's range."""
        camera = self.operator.scenario.camera
        return camera.image_width, camera.image_height

    def client_id(self) -> str:
        """A new connection's id."""
        return f"client-{next(self._ids)}"

    async def emergency_stop(self, command: Command) -> str | None:
        """Carry out an emergency stop, once for all the stops that arrive while it runs.

        In a worker thread: the ROS operator waits for the controller node's answer, and the
        server's other connections must not wait with it.

        Parameters
        ----------
        command : Command
            The stop.

        Returns
        -------
        str or None
            The operator's refusal, or None.
        """
        if self._stopping is None or self._stopping.done():
            self._stopping = asyncio.ensure_future(asyncio.to_thread(self.operator.apply,
                                                                     command))
        return await asyncio.shield(self._stopping)


def _token_of(headers: Any, query: Any) -> str | None:
    """A script's token: ``Authorization: Bearer`` or ``?token=`` (a page's comes in its
    WebSocket's first message)."""
    auth = headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return str(auth[7:].strip())
    given = query.get("token")
    return None if given is None else str(given)


def _same_origin(headers: Any, tls: bool) -> bool:
    """A browser's WebSocket comes from a page of this console (no Origin: not a browser's).

    A page elsewhere could open a WebSocket here (cross-site WebSocket hijacking); its Origin
    names that other site, or this one over the other scheme.
    """
    origin = headers.get("origin")
    if origin is None:
        return True
    parts = urlsplit(str(origin))
    return bool(parts.scheme == ("https" if tls else "http")
                and parts.netloc == str(headers.get("host")))


def _auth_token(raw: str | bytes | None) -> str | None:
    """The token of a page's first message, ``{"type": "auth", "token": T}``; else None."""
    if raw is None or len(raw) > 1024:
        return None
    try:
        data = json.loads(raw)
    except ValueError:
        return None
    if not (isinstance(data, dict) and data.get("type") == "auth"
            and isinstance(data.get("token"), str)):
        return None
    return str(data["token"])


class _HostGuard:
    """ASGI middleware: a request or WebSocket whose Host is not the console's is refused
    before any route sees it."""

    def __init__(self, app: Any, hosts: HostRule) -> None:
        self.app, self.hosts = app, hosts

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] in ("http", "websocket"):
            host = next((v.decode("latin-1") for k, v in scope["headers"] if k == b"host"),
                        None)
            if not self.hosts.allows(host):
                if scope["type"] == "http":
                    await Response("host not allowed\n", status_code=400)(scope, receive, send)
                else:
                    await send({"type": "websocket.close", "code": CLOSE_POLICY})
                return
        await self.app(scope, receive, send)


def console_app(hub: ConsoleHub, hosts: HostRule | None = None, tls: bool = False) -> Any:
    """The console's ASGI application.

    Parameters
    ----------
    hub : ConsoleHub
    hosts : HostRule, optional
        The Host names it answers to; default: loopback's only.
    tls : bool
        It is served over TLS: a page's Origin must be https.

    Returns
    -------
    ASGI application
        Starlette's, behind the Host check.
    """
    files = {path: (_static(name), kind) for path, (name, kind) in STATIC.items()}

    async def static(request: Request) -> Response:
        # The page's own files hold nothing secret: anyone on an allowed Host may load them.
        body, kind = files[request.url.path]
        return Response(body, media_type=kind, headers=SECURITY_HEADERS)

    async def state(request: Request) -> Response:
        if not token_matches(hub.token, _token_of(request.headers, request.query_params)):
            return Response("token required\n", status_code=401)
        return JSONResponse(hub.state, headers=SECURITY_HEADERS)

    async def socket(ws: WebSocket) -> None:
        full = hub.clients >= MAX_CLIENTS
        if full or not _same_origin(ws.headers, tls):
            await ws.close(code=CLOSE_FULL if full else CLOSE_POLICY)
            return
        shown = _token_of(ws.headers, ws.query_params)
        if hub.token is not None and shown is None:
            # A page's token, typed into it, comes in its first message once asked for
            # (never in an address or a cookie).
            await ws.accept()
            with contextlib.suppress(TimeoutError, WebSocketDisconnect, RuntimeError):
                await ws.send_json({"type": "auth-required"})
                first = await asyncio.wait_for(ws.receive(), AUTH_TIMEOUT_S)
                shown = _auth_token(first.get("text") or first.get("bytes"))
            if not token_matches(hub.token, shown):
                with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                    await ws.close(code=CLOSE_POLICY)
                return
        elif not token_matches(hub.token, shown):
            await ws.close(code=CLOSE_POLICY)
            return
        else:
            await ws.accept()
        address = ws.client.host if ws.client else "?"
        hub.clients += 1
        client = hub.client_id()
        wants = ws.query_params.get("role") == "operator"
        role = hub.seat.claim(client) if wants else "viewer"
        try:
            await _serve_client(ws, hub, client, (address, shown), role)
        finally:
            hub.seat.release(client)
            hub.clients -= 1

    app = Starlette(routes=[*(Route(path, static) for path in STATIC), Route("/state", state),
                            WebSocketRoute("/ws", socket)])
    return _HostGuard(app, hosts or HostRule.of("127.0.0.1"))


async def _serve_client(ws: WebSocket, hub: ConsoleHub, client: str,
                        credential: tuple[str, str | None], role: str) -> None:
    """One accepted WebSocket: its frames and state out, its commands in, until it ends."""
    await ws.send_json({"type": "hello", "role": role})
    announced = role

    async def push() -> None:
        # Each new frame as a binary message once it is there (a slow client skips frames
        # rather than queue them), the state ten times a second, a change of role at once.
        nonlocal announced
        hub._server_loop = asyncio.get_running_loop()
        new_frame = asyncio.Event()
        hub._frame_waiters.add(new_frame)
        sent_state, sent_frame = -math.inf, 0
        try:
            while True:
                now_role = hub.seat.role(client)
                if now_role != announced:
                    announced = now_role
                    await ws.send_json({"type": "role", "role": now_role})
                frame = hub.frame
                if frame is not None and frame[0] != sent_frame:
                    sent_frame = frame[0]
                    await ws.send_bytes(frame[1])
                now = time.monotonic()
                if now - sent_state >= STATE_PERIOD_S:
                    sent_state = now
                    await ws.send_json({"type": "state", "state": hub.state})
                new_frame.clear()
                if hub.frame is None or hub.frame[0] == sent_frame:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(new_frame.wait(),
                                               sent_state + STATE_PERIOD_S - now)
        finally:
            hub._frame_waiters.discard(new_frame)

    talking = False

    async def talk(command: Any) -> str | None:
        if hub.talk is None:
            return "talk: this console has no sound (--talk-play, --talk-record)"
        if command.kind == "hangup":
            await hub.talk.hangup()
            return None
        try:
            answer = await hub.talk.answer(command.sdp)
        except Exception as exc:  # aiortc and FFmpeg raise their own kinds
            await hub.talk.hangup()
            return f"talk: the call failed ({type(exc).__name__}: {str(exc)[:80]})"
        await ws.send_json({"type": "talk-answer", "sdp": answer})
        return None

    pusher = asyncio.create_task(push())
    try:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                break
            text, data = message.get("text"), message.get("bytes")
            raw: str | bytes = text if isinstance(text, str) else bytes(data or b"")
            try:
                command = parse_command(raw, hub.image_size)
            except ProtocolError as exc:
                hub.refused_messages += 1
                _log.warning("%s: message refused, connection closed: %s", client,
                             str(exc)[:160])
                await ws.close(code=CLOSE_BAD_DATA, reason=str(exc)[:120])
                break
            operating = hub.seat.role(client) == "operator"
            if command.kind == "stop":  # anyone's, never rate-limited
                reason = await hub.emergency_stop(command)
            elif not operating:
                reason = "viewer: another client operates"
            elif not hub.limits.allow(credential, time.monotonic()):
                reason = (f"rate: at most {hub.limits.burst} commands at once, "
                          f"{hub.limits.rate:g} a second")
            elif command.kind in ("talk", "hangup"):
                reason = await talk(command)
                talking = command.kind == "talk" and reason is None
                if talking:
                    continue  # answered with the SDP
            else:
                # In a worker thread: the ROS operator waits for the controller node's
                # answer, and the server's other connections must not wait with it.
                reason = await asyncio.to_thread(hub.operator.apply, command)
            await ws.send_json({"type": "done"} if reason is None
                               else {"type": "refused", "reason": reason})
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass  # the client went: nothing to say
    except Exception as exc:  # one line, never a traceback per client
        _log.error("%s: connection closed on %s: %s", client, type(exc).__name__,
                   str(exc)[:160])
        with contextlib.suppress(Exception):
            await ws.close(code=CLOSE_ERROR)
    finally:
        pusher.cancel()
        await asyncio.gather(pusher, return_exceptions=True)  # its end, retrieved
        if talking and hub.talk is not None:
            await hub.talk.hangup()


class StatePublisher(Protocol):
    """Where a paced loop publishes: a `ConsoleHub`, or a `process.ConsoleProcess` for a
    console served from a process of its own."""

    operator: Any

    def publish_step(self, t: float, record: NDArray[np.void]) -> None:
        """The loop's latest step: its time [s] and its STEP_OUTPUT record."""

    def hand_over(self) -> None:
        """The loop is about to wait for its next period."""


class PacedOperator:
    """The console's operator driving a simulation paced at real time (a `LoopController`):
    each step hands the console what the loop made since the last (`StatePublisher.hand_over`),
    waits for its wall-clock time, then steps the controller and publishes the step.

    Parameters
    ----------
    hub : StatePublisher
        Its operator steps; each step is published (`StatePublisher.publish_step`).
    rate_factor : float
        Simulated seconds per wall second, > 0.
    clock, sleep : callable
        The wall clock [s] and a sleep (tests give their own).
    keep_busy : bool
        Keep each step's busy time in `busy_s` (the benchmark of the console's cost).

    Attributes
    ----------
    busy_s : list of float or None
        For each step after the first, the loop's own time of the period [s]: from the last
        step's end to this one's wait (the plant, the camera, the detector), plus this step
        after its wait (the controller, the state published).
    """

    def __init__(self, hub: StatePublisher, rate_factor: float = 1.0,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, keep_busy: bool = False) -> None:
        self.hub, self.rate_factor = hub, rate_factor
        self._clock, self._sleep = clock, sleep
        self._start: float | None = None
        self._left: float | None = None
        self.busy_s: list[float] | None = [] if keep_busy else None

    def step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
             tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]) -> NDArray[np.void]:
        """One paced step (`LoopController`); see `ConsoleOperator.step`.

        Parameters
        ----------
        t, dt : float
        delivery : Delivery
        odometry, tilt, true_velocity : ndarray

        Returns
        -------
        ndarray of STEP_OUTPUT, shape (1,)
        """
        self.hub.hand_over()  # (the console's work falls in the wait; its cost is the loop's)
        entered = self._clock()
        if self._start is None:
            self._start = entered - t / self.rate_factor
        wait = self._start + t / self.rate_factor - entered
        if wait > 0:
            self._sleep(wait)
        woke = self._clock()
        out: NDArray[np.void] = self.hub.operator.step(t, dt, delivery, odometry, tilt,
                                                       true_velocity)
        self.hub.publish_step(t, out[0])
        done = self._clock()
        if self.busy_s is not None and self._left is not None:
            self.busy_s.append(entered - self._left + done - woke)
        self._left = done
        return out


class RunningConsole:
    """A console served by uvicorn in a thread of its own.

    Attributes
    ----------
    address : str
        'host:port' bound (a port 0 asked for is the one the system gave).
    url : str
        The page's address: http:// or, with TLS, https://.
    """

    def __init__(self, server: Any, thread: threading.Thread, address: str, tls: bool) -> None:
        self._server, self._thread, self.address = server, thread, address
        self.url = f"{'https' if tls else 'http'}://{address}/"

    def stop(self) -> None:
        """Stop serving (the open connections are closed)."""
        self._server.should_exit = True
        self._thread.join(10)


def check_tls(certfile: Path | None, keyfile: Path | None) -> None:
    """Both TLS files or neither, and a certificate chain and key that load.

    Parameters
    ----------
    certfile, keyfile : Path or None
        PEM files: the certificate (with its chain) and its private key.

    Raises
    ------
    ParameterError
        One without the other, a missing file, or files that do not load as a pair.
    """
    import ssl

    from tiltrack.params import ParameterError

    if (certfile is None) != (keyfile is None):
        raise ParameterError("--certfile: TLS needs --certfile and --keyfile together")
    if certfile is None or keyfile is None:
        return
    for flag, path in (("--certfile", certfile), ("--keyfile", keyfile)):
        if not path.is_file():
            raise ParameterError(f"{flag}: {str(path)!r} is not a file")
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(certfile, keyfile)
    except (ssl.SSLError, ValueError) as exc:
        raise ParameterError(f"--certfile: {str(certfile)!r} and --keyfile {str(keyfile)!r} do "
                             f"not load as a PEM certificate and its key ({exc})") from None


def serve(hub: ConsoleHub, host: str = "127.0.0.1", port: int = 0,
          start_timeout: float = 30.0, certfile: Path | None = None,
          keyfile: Path | None = None, allow_hosts: Sequence[str] = ()) -> RunningConsole:
    """Serve the console in a background thread; returns once it listens.

    Parameters
    ----------
    hub : ConsoleHub
    host : str
        The address to bind (loopback by default; any other needs the hub's token).
    port : int
        The port; 0: one the system picks.
    start_timeout : float
        Seconds to wait for it to listen [s].
    certfile, keyfile : Path, optional
        Serve over TLS (https, wss) with this PEM certificate and key (`check_tls`).
    allow_hosts : sequence of str
        Host names it answers to besides loopback's and `host` (`access.HostRule`).

    Returns
    -------
    RunningConsole

    Raises
    ------
    ParameterError
        The address cannot be bound (in use, not this machine's), no token beyond loopback,
        or TLS files that do not load.
    """
    import uvicorn

    from tiltrack.console.access import is_loopback
    from tiltrack.params import ParameterError

    if hub.token is None and not is_loopback(host):
        raise ParameterError(f"--host: {host!r} is beyond loopback: the console needs a token")
    check_tls(certfile, keyfile)
    from tiltrack.console.transport import (
        LIVENESS_TIMEOUT_S,
        PING_INTERVAL_S,
        ConsoleHttp,
        ConsoleWebSocket,
    )

    tls = certfile is not None
    server = uvicorn.Server(uvicorn.Config(
        console_app(hub, HostRule.of(host, allow_hosts), tls), host=host, port=port,
        log_level="error", http=ConsoleHttp, ws=ConsoleWebSocket,
        loop="tiltrack.console.transport:ConsoleLoop",
        ws_ping_interval=PING_INTERVAL_S, ws_ping_timeout=LIVENESS_TIMEOUT_S,
        # The size bound holds before a message is buffered; no compression, so none is
        # inflated (the frames are JPEG, the state small).
        ws_max_size=MAX_TALK_BYTES, ws_per_message_deflate=False,
        ssl_certfile=None if certfile is None else str(certfile),
        ssl_keyfile=None if keyfile is None else str(keyfile)))

    thread = threading.Thread(target=server.run, name="tiltrack-console", daemon=True)
    thread.start()
    end = time.monotonic() + start_timeout
    while not server.started:
        if not thread.is_alive() or time.monotonic() > end:
            server.should_exit = True
            raise ParameterError(f"--port: cannot serve the console on {host}:{port}")
        time.sleep(0.01)
    bound = server.servers[0].sockets[0].getsockname()
    shown = f"[{host}]" if ":" in host else host
    return RunningConsole(server, thread, f"{shown}:{bound[1]}", certfile is not None)
