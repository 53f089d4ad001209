"""What a console page may send, parsed and bounded before anything acts on it.

A message is one JSON object of at most `MAX_MESSAGE_BYTES`, nested at most `MAX_DEPTH` deep:

- ``{"type": "stop"}``: the emergency stop (zero commands, latched); ``{"type": "resume"}``;
- ``{"type": "pause"}`` and ``{"type": "track"}``: hold the robot still, then track again;
- ``{"type": "set", "parameters": {NAME: VALUE, ...}}``: the controller's parameters, by their
  ROS names (`CONSOLE_PARAMETERS`); their values are checked later, where every change of the
  controller's belief is (`tiltrack.control.settings.apply_parameters`), with the same one-line
  reasons;
- ``{"type": "aim", "u": U, "v": V}``: a click on the image, in pixels (the blob's colour
  there);
- ``{"type": "talk", "sdp": OFFER}`` and ``{"type": "hangup"}``: start and end the two-way
  audio (`tiltrack.console.talk`); an offer may be up to `MAX_TALK_BYTES`.

Anything else is a `ProtocolError` with a one-line reason; the server closes that connection
and nothing else.
"""

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["COMMANDS", "CONSOLE_PARAMETERS", "MAX_DEPTH", "MAX_MESSAGE_BYTES", "MAX_TALK_BYTES",
           "Command",
           "ProtocolError", "parse_command"]

MAX_MESSAGE_BYTES = 4096
MAX_TALK_BYTES = 65536  # a WebRTC offer, with its ICE candidates
MAX_DEPTH = 3  # {"type": "set", "parameters": {"desired": [0, 0, 40]}} is 3 deep
COMMANDS = ("stop", "resume", "pause", "track", "set", "aim", "talk", "hangup")
CONSOLE_PARAMETERS = ("desired", "rho", "beta", "min_si", "integral", "integral_rate",
                      "si_threshold", "hysteresis", "supervisor_enabled", "search")
"""The controller parameters a console may set (`tiltrack.control.settings.ROS_PARAMETERS`' names):
the set point and the gains; not the camera, the robot or the limits."""


class ProtocolError(ValueError):
    """A message the console refuses; the message says why, in one line."""


@dataclass(frozen=True)
class Command:
    """One parsed message.

    Attributes
    ----------
    kind : str
        One of `COMMANDS`.
    parameters : mapping of str to value
        'set': the parameters to change (numbers, booleans, strings or lists of numbers).
    pixel : tuple of 2 float, or None
        'aim': the clicked pixel (u, v), inside the image.
    sdp : str or None
        'talk': the page's WebRTC offer.
    """

    kind: str
    parameters: Mapping[str, Any] = field(default_factory=dict)
    pixel: tuple[float, float] | None = None
    sdp: str | None = None


def _too_large(size: int) -> str:
    return (f"message: must be at most {MAX_MESSAGE_BYTES} bytes, {MAX_TALK_BYTES} for a talk "
            f"offer (got {size})")


def _refuse(constant: str) -> Any:
    raise ProtocolError(f"message: {constant} is not a number JSON allows")


def _nested_deeper(raw: str, limit: int) -> bool:
    """Whether JSON text nests containers deeper than `limit`, read without parsing it (so no
    nesting, however deep, reaches a recursive parser)."""
    depth, in_string, escaped = 0, False, False
    for char in raw:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            if depth > limit:
                return True
        elif char in "]}":
            depth -= 1
    return False


MAX_NUMBER_CHARS = 32
"""The longest number a message may hold, in characters: no parameter needs more, and a
400-digit integer is no float."""


def _parse_number(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise ProtocolError(f"message: numbers must be at most {MAX_NUMBER_CHARS} characters "
                            f"(got {len(text)})")
    return float(text)


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _parameter_value(name: str, value: Any) -> Any:
    ok = (isinstance(value, bool | str) and len(str(value)) <= 64) or _number(value) or (
        isinstance(value, list) and 1 <= len(value) <= 3 and all(_number(v) for v in value))
    if not ok:
        raise ProtocolError(f"set.{name}: must be a finite number, true or false, a short "
                            f"string or 1 to 3 finite numbers (got {json.dumps(value)[:40]})")
    return value


def parse_command(raw: str | bytes, image_size: tuple[int, int]) -> Command:
    """One message from a page, as a `Command`.

    Parameters
    ----------
    raw : str or bytes
        The WebSocket message.
    image_size : tuple of 2 int
        (width, height) of the camera's image [px]: an aim must fall inside it.

    Returns
    -------
    Command

    Raises
    ------
    ProtocolError
        Oversized, not UTF-8 JSON, nested too deep, not an object, an unknown type or
        parameter, a value of the wrong kind; one line.
    """
    size = len(raw.encode("utf-8", "surrogatepass") if isinstance(raw, str) else raw)
    if size > MAX_TALK_BYTES:
        raise ProtocolError(_too_large(size))
    try:
        text = raw if isinstance(raw, str) else raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ProtocolError("message: must be a JSON object (UTF-8 text)") from None
    if _nested_deeper(text, MAX_DEPTH):
        raise ProtocolError(f"message: must be nested at most {MAX_DEPTH} deep")
    try:
        # Every number a float: a 400-digit integer is refused by its length, 1e999 as
        # infinite below, and nothing overflows later.
        data = json.loads(text, parse_constant=_refuse, parse_int=_parse_number,
                          parse_float=_parse_number)
    except ProtocolError:
        raise
    except (ValueError, RecursionError):  # not JSON
        raise ProtocolError("message: must be a JSON object") from None
    if not isinstance(data, dict):
        raise ProtocolError("message: must be a JSON object")
    kind = data.get("type")
    if kind not in COMMANDS:
        raise ProtocolError(f"type: must be one of {', '.join(COMMANDS)} "
                            f"(got {json.dumps(kind)[:40]})")
    if size > MAX_MESSAGE_BYTES and kind != "talk":
        raise ProtocolError(_too_large(size))
    allowed = {"set": {"type", "parameters"}, "aim": {"type", "u", "v"},
               "talk": {"type", "sdp"}}.get(kind, {"type"})
    extra = sorted(set(data) - allowed)
    if extra:
        raise ProtocolError(f"{kind}: unknown field {extra[0][:40]!r} (allowed: "
                            f"{', '.join(sorted(allowed))})")
    if kind == "set":
        changes = data.get("parameters")
        if not isinstance(changes, dict) or not changes:
            raise ProtocolError("set.parameters: must be an object of at least one parameter")
        for name in changes:
            if name not in CONSOLE_PARAMETERS:
                raise ProtocolError(f"set: {name[:40]!r} is not a parameter a console may set "
                                    f"({', '.join(CONSOLE_PARAMETERS)})")
        return Command(kind, {n: _parameter_value(n, v) for n, v in changes.items()})
    if kind == "aim":
        width, height = image_size
        for key, hi in (("u", width), ("v", height)):
            value: Any = data.get(key)
            if not (_number(value) and 0 <= value <= hi):
                raise ProtocolError(f"aim.{key}: must be in [0, {hi}] px "
                                    f"(got {json.dumps(value)[:40]})")
        return Command(kind, pixel=(float(data["u"]), float(data["v"])))
    if kind == "talk":
        sdp = data.get("sdp")
        if not (isinstance(sdp, str) and sdp.startswith("v=0")):
            raise ProtocolError("talk.sdp: must be a WebRTC offer (SDP text starting v=0)")
        return Command(kind, sdp=sdp)
    return Command(kind)
