"""The console's connections under uvicorn, bounded in time and number.

uvicorn times out a connection idle between two requests, but not one that never finishes its
first request's headers, and it caps requests but not connections. A dead WebSocket's keepalive
timeout closes its transport, which waits for a send buffer that a client that stopped reading
never drains, so the application never hears of it. These protocol classes close the gaps:

- `ConsoleHttp`: a request's headers must be complete within `HEADER_TIMEOUT_S` of the
  connection's start or of the last response; at most `MAX_CONNECTIONS` connections are open
  (a new one beyond is closed at once).
- `ConsoleLoop`: a TLS handshake must be done within `TLS_HANDSHAKE_TIMEOUT_S` (asyncio's
  default is 60 s, and uvicorn passes none).
- `ConsoleWebSocket`: a WebSocket that misses its pong is aborted, so the application sees it
  end and frees what it held (the operator's seat) at once; a text message that is not UTF-8
  closes it with 1007 and one log line (uvicorn's own logs a traceback).
"""

import asyncio
import logging
from typing import Any

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

__all__ = ["HEADER_TIMEOUT_S", "LIVENESS_TIMEOUT_S", "MAX_CONNECTIONS", "PING_INTERVAL_S",
           "TLS_HANDSHAKE_TIMEOUT_S", "ConsoleHttp", "ConsoleLoop", "ConsoleWebSocket"]

HEADER_TIMEOUT_S = 5.0
"""Seconds a connection may take to send a request's headers."""
TLS_HANDSHAKE_TIMEOUT_S = 5.0
"""Seconds a connection to the TLS console may take to finish its handshake."""
PING_INTERVAL_S = 1.0
"""Seconds between a WebSocket's pings."""
LIVENESS_TIMEOUT_S = 3.0
"""Seconds a WebSocket may take to answer a ping before it counts as dead."""
MAX_CONNECTIONS = 64
"""Connections open at once, HTTP and WebSocket together."""

_log = logging.getLogger("tiltrack.console")


class ConsoleLoop(asyncio.SelectorEventLoop):
    """asyncio's event loop, whose TLS servers give a handshake `TLS_HANDSHAKE_TIMEOUT_S`
    (uvicorn takes it by name: ``loop="tiltrack.console.transport:ConsoleLoop"``)."""

    async def create_server(self, *args: Any, **kwargs: Any) -> asyncio.Server:
        """As asyncio's, with the console's handshake timeout where TLS is served."""
        if kwargs.get("ssl") is not None:
            kwargs.setdefault("ssl_handshake_timeout", TLS_HANDSHAKE_TIMEOUT_S)
        return await super().create_server(*args, **kwargs)


class ConsoleHttp(H11Protocol):
    """uvicorn's HTTP/1.1 protocol with a header timeout and a cap on connections."""

    _header_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        """Refuse a connection beyond the cap; start the header timer."""
        super().connection_made(transport)
        if len(self.connections) > MAX_CONNECTIONS:
            self.connections.discard(self)
            transport.abort()
            return
        self._arm_header_timer()

    def _arm_header_timer(self) -> None:
        self._disarm_header_timer()
        self._header_timer = self.loop.call_later(HEADER_TIMEOUT_S, self._header_timeout)

    def _disarm_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        # Still on this protocol (not upgraded to a WebSocket) and no request begun.
        if self.transport.get_protocol() is self and self.conn.their_state is h11.IDLE \
                and not self.transport.is_closing():
            self.transport.abort()

    def data_received(self, data: bytes) -> None:
        """Feed uvicorn; the headers complete, the timer stops."""
        super().data_received(data)
        if self.conn.their_state is not h11.IDLE:
            self._disarm_header_timer()

    def on_response_complete(self) -> None:
        """The next request's headers are timed as the first's."""
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm_header_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        """Stop the timer with the connection."""
        self._disarm_header_timer()
        super().connection_lost(exc)


class ConsoleWebSocket(WebSocketsSansIOProtocol):
    """uvicorn's WebSocket protocol, whose keepalive timeout ends the connection at once."""

    def send_receive_event_to_app(self) -> None:
        """Hand a whole message to the application; refuse text that is not UTF-8."""
        if self.curr_msg_data_type == "text" and not self.close_sent:
            try:
                b"".join(self.frames).decode()
            except UnicodeDecodeError:
                self.frames = []
                _log.warning("websocket: message refused, connection closed: not UTF-8 text")
                self.conn.send_close(1007)
                self.handle_parser_exception()
                return
        super().send_receive_event_to_app()

    def keepalive_timeout(self) -> None:
        """No pong in time: close as uvicorn does, then abort what is left unsent."""
        super().keepalive_timeout()
        transport: Any = self.transport
        if transport is not None:
            transport.abort()  # connection_lost follows at once, and the app's receive ends
