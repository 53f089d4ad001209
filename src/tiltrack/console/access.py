"""Who may reach the console and act through it.

- **Only its own Host names** (`HostRule`): a request naming any other host is refused, so a
  web page of a rebound domain (DNS rebinding) reaches nothing.
- **A token beyond loopback.** Bound to 127.0.0.1 (the default) the console needs none; bound
  to any other address it needs one, generated at start and printed once, or read from a file.
  Every request compares it in constant time (`token_matches`).
- **One operator at a time.** The first client that asks to operate gets the seat; the others
  view until it is given back, and then the oldest that asked gets it (`OperatorSeat`). The
  emergency stop is everyone's.
- **A rate limit** on each client's commands (`RateLimiter`, a token bucket), kept per address
  and credential so that reconnecting does not refill it (`RateLimits`): a flood is refused, not
  queued, and the robot's loop never waits on it.
"""

import hmac
import ipaddress
import secrets
import stat
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tiltrack.params import ParameterError

__all__ = ["LOOPBACK_NAMES", "MIN_TOKEN_CHARS", "HostRule", "OperatorSeat", "RateLimiter",
           "RateLimits", "console_token", "is_loopback", "token_file_warning", "token_matches"]

MIN_TOKEN_CHARS = 16  # a token file's token: at least this long (a generated one has 43)
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
"""Host names a console always answers to."""
WILDCARD_ADDRESSES = ("0.0.0.0", "::")  # bound to every interface: reached by any address


def _host_name(header: str) -> str:
    """The name in a Host header, without its port, lower case ('[::1]:80' -> '::1')."""
    header = header.strip().lower()
    if header.startswith("["):
        return header[1:header.find("]")] if "]" in header else header
    name = header.rsplit(":", 1)[0] if header.count(":") == 1 else header
    return name.rstrip(".")


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class HostRule:
    """The Host names a console is served on; every other is refused (DNS rebinding).

    A web page of another site whose name an attacker points at this machine's address sends
    its own name as Host, and its Origin says the same, so an Origin check alone lets it in.

    Attributes
    ----------
    names : frozenset of str
        Accepted names (lower case): the loopback names, the bound address and those allowed.
    any_ip : bool
        Bound to every interface (0.0.0.0, ::): any IP literal is accepted too.
    """

    names: frozenset[str]
    any_ip: bool = False

    @classmethod
    def of(cls, bound: str, allowed: Sequence[str] = ()) -> "HostRule":
        """The rule of a console bound to `bound` with `--allow-host` names `allowed`.

        Parameters
        ----------
        bound : str
            The address bound.
        allowed : sequence of str
            Other names it is reached by (a DNS name of the robot).

        Returns
        -------
        HostRule
        """
        names = {*LOOPBACK_NAMES, _host_name(bound), *(_host_name(a) for a in allowed)}
        return cls(frozenset(names), bound in WILDCARD_ADDRESSES)

    def allows(self, header: str | None) -> bool:
        """Whether a request's Host header names this console.

        Parameters
        ----------
        header : str or None
            The Host header (None: none was sent, refused).

        Returns
        -------
        bool
        """
        if not header:
            return False
        name = _host_name(header)
        return name in self.names or (self.any_ip and _is_ip(name))


def is_loopback(host: str) -> bool:
    """Whether `host` binds the loopback interface only ('127.0.0.1', '::1', 'localhost').

    Parameters
    ----------
    host : str

    Returns
    -------
    bool
    """
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a name: it may resolve beyond loopback
        return False


def console_token(host: str, token_file: Path | None) -> str | None:
    """The token the console requires, or None on loopback without a token file.

    Parameters
    ----------
    host : str
        The address bound.
    token_file : Path or None
        A file holding the token (its first line, at least `MIN_TOKEN_CHARS` characters);
        without one a token is generated (`secrets.token_urlsafe`), to be printed once.

    Returns
    -------
    str or None

    Raises
    ------
    ParameterError
        A token file that cannot be read or holds too short a token; one line.
    """
    if token_file is None:
        return None if is_loopback(host) else secrets.token_urlsafe(32)
    try:
        text = token_file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"--token-file: cannot read {str(token_file)!r} "
                             f"({getattr(exc, 'strerror', None) or 'not UTF-8 text'})") from None
    token = text.strip().splitlines()[0].strip() if text.strip() else ""
    if len(token) < MIN_TOKEN_CHARS or not token.isprintable():
        raise ParameterError(f"--token-file: {str(token_file)!r} must hold a token of at least "
                             f"{MIN_TOKEN_CHARS} printable characters on its first line")
    return token


def token_file_warning(token_file: Path | None) -> str | None:
    """A warning when a token file can be read by others than its owner, else None.

    Parameters
    ----------
    token_file : Path or None

    Returns
    -------
    str or None
        One line naming the file and its mode.
    """
    if token_file is None:
        return None
    try:
        mode = stat.S_IMODE(token_file.stat().st_mode)
    except OSError:
        return None
    if mode & 0o077 == 0:
        return None
    return (f"--token-file: {str(token_file)!r} can be read by others (mode {mode:04o}): "
            f"whoever reads it can operate the robot; chmod 600 it")


def token_matches(expected: str | None, given: str | None) -> bool:
    """Whether a request's token is the console's, compared in constant time.

    Parameters
    ----------
    expected : str or None
        The console's token; None: none is required.
    given : str or None
        The request's.

    Returns
    -------
    bool
    """
    if expected is None:
        return True
    if given is None:
        return False
    return hmac.compare_digest(expected.encode("utf-8", "surrogatepass"),
                               given.encode("utf-8", "surrogatepass"))


@dataclass
class OperatorSeat:
    """The one operator's seat: whoever holds it may act, everyone else views.

    A client that asked for it while it was taken waits in line; when the holder gives it back
    (or its connection is found dead), the oldest in line gets it.

    Attributes
    ----------
    holder : str or None
        The client holding it.
    waiting : list of str
        The clients that asked for it, oldest first.
    """

    holder: str | None = None
    waiting: list[str] = field(default_factory=list)

    def claim(self, client: str) -> str:
        """Ask for the seat; returns the client's role, 'operator' or 'viewer'.

        Parameters
        ----------
        client : str
            The connection's id.

        Returns
        -------
        str
        """
        if self.holder is None:
            self.holder = client
        elif self.holder != client and client not in self.waiting:
            self.waiting.append(client)
        return self.role(client)

    def role(self, client: str) -> str:
        """'operator' for the holder, else 'viewer'.

        Parameters
        ----------
        client : str

        Returns
        -------
        str
        """
        return "operator" if self.holder == client else "viewer"

    def release(self, client: str) -> None:
        """Give the seat back, or leave the line (to the oldest waiting client).

        Parameters
        ----------
        client : str
        """
        if client in self.waiting:
            self.waiting.remove(client)
        if self.holder == client:
            self.holder = self.waiting.pop(0) if self.waiting else None


@dataclass
class RateLimiter:
    """A token bucket: at most `burst` commands at once, refilled at `rate` per second.

    Attributes
    ----------
    rate : float
        Commands per second in the long run, > 0.
    burst : int
        Commands allowed at once, >= 1.
    """

    rate: float = 20.0
    burst: int = 40
    _level: float = field(init=False, repr=False)  # commands allowed now
    _last: float | None = field(default=None, init=False, repr=False)  # the last one's time

    def __post_init__(self) -> None:
        if not (self.rate > 0 and self.burst >= 1):
            raise ParameterError(f"console.rate: must be > 0 with a burst >= 1 (got "
                                 f"{self.rate}, {self.burst})")
        self._level = float(self.burst)  # a full bucket to start

    def allow(self, now: float) -> bool:
        """Whether a command at time `now` [s, monotonic] is taken (and count it if so).

        Parameters
        ----------
        now : float

        Returns
        -------
        bool
        """
        if self._last is not None:
            self._level = min(float(self.burst), self._level + (now - self._last) * self.rate)
        self._last = now
        if self._level >= 1.0:
            self._level -= 1.0
            return True
        return False


@dataclass
class RateLimits:
    """A `RateLimiter` per client, by its address and credential: a client that reconnects
    finds its bucket as it left it.

    Attributes
    ----------
    rate, burst : float, int
        Each bucket's (`RateLimiter`).
    capacity : int
        Buckets kept; the least recently used goes first (a bucket left that long is full
        again anyway at any sane rate).
    """

    rate: float = 20.0
    burst: int = 40
    capacity: int = 1024
    _buckets: "OrderedDict[tuple[str, str | None], RateLimiter]" = field(
        default_factory=OrderedDict, init=False, repr=False)

    def allow(self, client: tuple[str, str | None], now: float) -> bool:
        """Whether a command from `client` at time `now` is taken (and count it if so).

        Parameters
        ----------
        client : tuple of (str, str or None)
            Its address and the credential it showed.
        now : float
            [s, monotonic].

        Returns
        -------
        bool
        """
        bucket = self._buckets.pop(client, None) or RateLimiter(self.rate, self.burst)
        self._buckets[client] = bucket  # the newest at the end
        while len(self._buckets) > self.capacity:
            self._buckets.popitem(last=False)
        return bucket.allow(now)
