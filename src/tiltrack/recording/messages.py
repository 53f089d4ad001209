"""ROS 2 messages without ROS: built, serialised and described by `rosbags`' type store.

The recordings hold ROS 2 messages (CDR, with their `ros2msg` schemas), so that Foxglove,
PlotJuggler, `ros2 bag` and any MCAP reader open them; no ROS installation is needed to write or
read them. A message is built from its fields by name; the fields left out are zero (a number),
empty (a string or a sequence) or a zero message, as a ROS 2 message's constructor makes them.
"""

from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np

__all__ = ["TYPESTORE", "build", "message_class", "message_definition", "seconds_from_stamp",
           "serialize", "stamp", "stamp_parts", "typestore"]

# The type store of the ROS 2 distribution the nodes' wheels are (`rosbags.typesys.Stores`).
TYPESTORE = "ROS2_KILTED"

_NUMPY = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
          "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
          "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64, "float32": np.float32,
          "float64": np.float64}


@cache
def typestore() -> Any:
    """The `rosbags` type store of `TYPESTORE`: the types' definitions and serialisers.

    Returns
    -------
    rosbags.typesys.store.Typestore
    """
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(getattr(Stores, TYPESTORE))


def _zero_factory(node: tuple[Any, Any]) -> Callable[[], Any]:
    """What makes the zero value of a field of `rosbags`' field definitions."""
    from rosbags.interfaces import Nodetype

    kind, what = node
    if kind == Nodetype.BASE:
        name = what[0]
        zero: Any = "" if name == "string" else False if name == "bool" else 0.0 if \
            name.startswith("float") else 0
        return lambda: zero
    if kind == Nodetype.NAME:
        return lambda: build(what)
    inner, count = what
    size = count if kind == Nodetype.ARRAY else 0
    if inner[0] == Nodetype.BASE and inner[1][0] in _NUMPY:
        dtype = _NUMPY[inner[1][0]]
        return lambda: np.zeros(size, dtype)
    element = _zero_factory(inner)
    return lambda: [element() for _ in range(size)]


@cache
def _layout(typename: str) -> tuple[Any, tuple[str, ...], frozenset[str],
                                    tuple[Callable[[], Any], ...]]:
    """A type's class, its fields in order and what makes each one's zero."""
    store = typestore()
    definitions = store.fielddefs[typename][1]
    names = tuple(name for name, _ in definitions)
    return (store.types[typename], names, frozenset(names),
            tuple(_zero_factory(node) for _, node in definitions))


def build(typename: str, **fields: Any) -> Any:
    """A message of `typename` ('nav_msgs/msg/Odometry') with `fields`; the rest zero.

    Parameters
    ----------
    typename : str
        A ROS 2 message type the type store knows.
    **fields : object
        Field values by name: numbers, strings, messages (`build`'s), lists of messages, or
        numpy arrays for numeric arrays and sequences.

    Returns
    -------
    object
        The type store's message object.

    Raises
    ------
    KeyError
        An unknown type or field.
    """
    kind, names, known, zeros = _layout(typename)
    if not known.issuperset(fields):
        raise KeyError(f"{typename}: no field {sorted(set(fields) - known)[0]!r}")
    return kind(*[fields[name] if name in fields else zero()
                  for name, zero in zip(names, zeros, strict=True)])


def message_class(typename: str) -> Any:
    """A type's message class, whose constructor takes every field in order: for the many small
    messages of a hot path (points, key-value pairs), where `build`'s checks cost more than the
    message.

    Parameters
    ----------
    typename : str

    Returns
    -------
    type
    """
    return _layout(typename)[0]


def stamp_parts(t: float) -> tuple[int, int]:
    """A time stamp's (sec, nanosec) of t seconds, rounded to the nanosecond.

    Parameters
    ----------
    t : float
        [s], >= 0.

    Returns
    -------
    tuple of int
    """
    ns = round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def seconds_from_stamp(stamp: Any) -> float:
    """Seconds of a `builtin_interfaces/Time` (rclpy's, rosbags', any with sec and nanosec).

    Parameters
    ----------
    stamp : Time

    Returns
    -------
    float
    """
    # From the integer nanoseconds, as a node's clock gives them (Time.nanoseconds * 1e-9), so
    # that a stamp and the clock at the same instant compare equal.
    return (int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)) * 1e-9


def stamp(t: float) -> Any:
    """A `builtin_interfaces/msg/Time` of t seconds (rounded to the nanosecond).

    Parameters
    ----------
    t : float
        [s], >= 0.

    Returns
    -------
    object
    """
    return message_class("builtin_interfaces/msg/Time")(*stamp_parts(t))


def serialize(message: Any) -> bytes:
    """A message's CDR bytes, as a ROS 2 publisher sends them.

    Parameters
    ----------
    message : object
        A message of `build`.

    Returns
    -------
    bytes
    """
    return bytes(typestore().serialize_cdr(message, message.__msgtype__))


@cache
def message_definition(typename: str) -> str:
    """The `ros2msg` schema of a type: its definition with those of the types it holds.

    Parameters
    ----------
    typename : str

    Returns
    -------
    str
    """
    text: str = typestore().generate_msgdef(typename, ros_version=2)[0]
    return text
