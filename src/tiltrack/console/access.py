"""Who may reach the console and act through it.

- **A token beyond loopback.** Bound to 127.0.0.1 (the default) the console needs none; bound
  to any other address it needs one, generated at start and printed once, or read from a file.
  Every request compares it in constant time (`token_matches`).
- **One operator at a time.** The first client that asks to operate gets the seat; the others
  view until it is given back (`OperatorSeat`).
- **A rate limit** on each connection's commands (`RateLimiter`, a token bucket): a flood is
  refused, not queued, and the robot's loop never waits on it.
"""

import hmac
import ipaddress
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from tiltrack.params import ParameterError

__all__ = ["MIN_TOKEN_CHARS", "OperatorSeat", "RateLimiter", "console_token", "is_loopback",
           "token_matches"]

MIN_TOKEN_CHARS = 16  # a token file's token: at least this long (a generated one has 43)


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

    Attributes
    ----------
    holder : str or None
        The client holding it.
    """

    holder: str | None = None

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
        return "operator" if self.holder == client else "viewer"

    def release(self, client: str) -> None:
        """Give the seat back (a client that does not hold it changes nothing).

        Parameters
        ----------
        client : str
        """
        if self.holder == client:
            self.holder = None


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
