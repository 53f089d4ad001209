"""Scenario files (TOML) to parameters, with one-line errors that name the field.

A scenario file has the optional top-level keys ``name`` and ``description`` and the sections
``[camera]``, ``[robot]``, ``[target]``, ``[controller]``, ``[simulation]`` (the paper's world)
and ``[nominal]``, ``[sensing]``, ``[estimator]``, ``[actuators]``, ``[supervisor]``, ``[loss]``
(the real robot) and ``[vision]`` (the loop through pixels), whose keys are the fields of the
dataclasses in `tiltrack.params`. A missing key takes its default; an unknown key, a wrong type
or an out-of-range value raises `ParameterError`. One key is not a field: ``[controller]
desired_distance`` [m] gives the desired width d_x = f_x W / distance through the controller's
nominal f_x and W, with ``desired = [x_i, y_i]`` for the rest of the set point.
"""

import dataclasses
import math
import tomllib
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from tiltrack.files import read_toml
from tiltrack.model.projection import MIN_DEPTH, features_from_camera
from tiltrack.params import (
    Actuators,
    Camera,
    Controller,
    Estimator,
    Loss,
    Nominal,
    ParameterError,
    Range,
    Robot,
    Scenario,
    Sensing,
    Simulation,
    Supervisor,
    Target,
    Vision,
    World,
    did_you_mean,
)

__all__ = [
    "builtin_names",
    "builtin_table",
    "convert_field",
    "idealized",
    "legacy_tracking",
    "load_builtin",
    "load_scenario",
    "resolve_scenario",
    "scenario_from_dict",
    "scenario_table",
    "scenario_to_dict",
    "scenario_to_toml",
]

SECTIONS: dict[str, type] = {
    "camera": Camera,
    "robot": Robot,
    "target": Target,
    "controller": Controller,
    "simulation": Simulation,
    "nominal": Nominal,
    "sensing": Sensing,
    "estimator": Estimator,
    "actuators": Actuators,
    "supervisor": Supervisor,
    "loss": Loss,
    "vision": Vision,
    "world": World,
}
TOP_LEVEL = ("name", "description")
MAX_DISTANCE = 100.0
"""[m]: the largest `[controller] desired_distance`."""
DESIRED_DISTANCE = Range(MIN_DEPTH, MAX_DISTANCE, "m")
"""What ``[controller] desired_distance``, the one key that is not a field, allows."""


def _optional_of(hint: Any) -> Any:
    """T for a hint `T | None`, else None."""
    if isinstance(hint, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return None


def _type_name(hint: Any) -> str:
    if _optional_of(hint) is not None:
        return _type_name(_optional_of(hint))
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            if typing.get_origin(args[0]) is tuple:
                return "a list of lists of numbers"
            return "a list of numbers"
        return f"a list of {len(args)} numbers"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}[hint]


def convert_field(name: str, value: Any, hint: Any) -> Any:
    """Check a value against a dataclass field's type hint and convert it.

    Parameters
    ----------
    name : str
        The field's name in messages (``section.key``).
    value : object
        A TOML (or ROS parameter) value: lists for tuples.
    hint : type
        The field's type hint.

    Returns
    -------
    object
        The value in the field's type (tuples for lists, float for an integer number).

    Raises
    ------
    ParameterError
        "name: expected <type> (got value)".
    """
    if _optional_of(hint) is not None:
        return convert_field(name, value, _optional_of(hint))  # None is never written: absent key
    wrong = ParameterError(f"{name}: expected {_type_name(hint)} (got {value!r})")
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list):
            raise wrong
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert_field(f"{name}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(value) != len(args):
            raise wrong
        return tuple(convert_field(f"{name}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args,
                                                                                    strict=True)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise wrong
        try:
            return float(value)
        except OverflowError:  # an integer beyond a float's range: an infinity, out of range
            return math.inf if value > 0 else -math.inf
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong
        return value
    if not isinstance(value, hint):
        raise wrong
    return value


def _section(name: str, cls: type, table: Any) -> Any:
    if not isinstance(table, dict):
        raise ParameterError(f"{name}: expected a table [{name}] (got {table!r})")
    hints = typing.get_type_hints(cls)
    allowed = [f.name for f in dataclasses.fields(cls)]
    for key in table:
        if key not in allowed:
            raise ParameterError(f"{name}.{key}: unknown key{did_you_mean(key, allowed)} "
                                 f"(allowed: {', '.join(allowed)})")
    return cls(**{k: convert_field(f"{name}.{k}", v, hints[k]) for k, v in table.items()})


def _desired_distance(table: dict[str, Any]) -> float:
    """Take `desired_distance` [m] out of a [controller] table; its `desired` is then
    [x_i, y_i] (the distance gives d_x)."""
    distance = float(convert_field("controller.desired_distance", table.pop("desired_distance"),
                                   float))
    if not DESIRED_DISTANCE.admits(distance, MIN_DEPTH, MAX_DISTANCE):
        raise ParameterError(f"controller.desired_distance: must be {DESIRED_DISTANCE.words()} "
                             f"(got {distance!r})")
    if "desired" in table:
        given = table["desired"]
        if not (isinstance(given, list) and len(given) == 2):
            raise ParameterError(
                "controller.desired_distance: give it or desired's d_x, not both: with "
                f"desired_distance, desired is [x_i, y_i] (got desired = {given!r})")
        table["desired"] = [convert_field(f"controller.desired[{i}]", v, float)
                            for i, v in enumerate(given)]
    return distance


def scenario_from_dict(data: dict[str, Any], default_name: str = "custom") -> Scenario:
    """Build a validated `Scenario` from the parsed TOML of a scenario file.

    Parameters
    ----------
    data : dict
        The parsed file.
    default_name : str
        Name used when the file has no ``name`` key.

    Returns
    -------
    Scenario
    """
    for key in data:
        if key not in SECTIONS and key not in TOP_LEVEL:
            allowed = ", ".join([*TOP_LEVEL, *(f"[{s}]" for s in SECTIONS)])
            raise ParameterError(f"{key}: unknown key (allowed: {allowed})")
    for key in TOP_LEVEL:
        if key in data and not isinstance(data[key], str):
            raise ParameterError(f"{key}: expected a string (got {data[key]!r})")
    tables = {name: data.get(name, {}) for name in SECTIONS}
    distance = None
    if isinstance(tables["controller"], dict) and "desired_distance" in tables["controller"]:
        tables["controller"] = dict(tables["controller"])
        distance = _desired_distance(tables["controller"])
    parts = {name: _section(name, cls, tables[name]) for name, cls in SECTIONS.items()
             if name != "controller" or distance is None}
    if distance is not None:
        # d_x = f_x W / z_c (sec. II) with the controller's own f_x and W.
        nom = parts["nominal"].resolve(parts["camera"], parts["robot"], parts["target"])
        _, _, d_x = features_from_camera(0.0, 0.0, distance, nom["fx"], nom["fy"], nom["width"])
        x_i, y_i = tables["controller"].pop("desired", [0.0, 0.0])
        tables["controller"]["desired"] = [x_i, y_i, float(d_x)]
        parts["controller"] = _section("controller", Controller, tables["controller"])
    return Scenario(name=data.get("name", default_name), description=data.get("description", ""),
                    **parts)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        A TOML file.

    Returns
    -------
    Scenario
    """
    path = Path(path)
    return scenario_from_dict(read_toml(path, "scenario file"), default_name=path.stem)


def builtin_names() -> list[str]:
    """Names of the built-in scenarios."""
    folder = resources.files("tiltrack") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_builtin(name: str) -> Scenario:
    """A built-in scenario by name.

    Parameters
    ----------
    name : str
        One of `builtin_names()`.

    Returns
    -------
    Scenario
    """
    return scenario_from_dict(builtin_table(name), default_name=name)


def scenario_table(spec: str) -> tuple[dict[str, Any], str]:
    """A built-in name's or a scenario file's table as read, and its default name.

    Parameters
    ----------
    spec : str
        A built-in scenario's name (`builtin_names`) or a TOML file's path; a name that is both
        is the built-in unless a file (not a folder: a run's output) has it.

    Returns
    -------
    tuple of (dict, str)

    Raises
    ------
    ParameterError
        Where it is neither (one line, with the nearest built-in name).
    """
    names = builtin_names()
    if spec in names and not Path(spec).is_file():  # a folder of its name (its run's out) is no file
        return builtin_table(spec), spec
    if not Path(spec).is_file() and not spec.endswith(".toml") and "/" not in spec:
        raise ParameterError(f"scenario: {spec!r} is neither a built-in scenario"
                             f"{did_you_mean(spec, names)} nor a file (built-ins: "
                             f"{', '.join(names)})")
    return read_toml(Path(spec), "scenario file"), Path(spec).stem


def resolve_scenario(spec: str) -> Scenario:
    """A built-in scenario by name or a scenario file, validated (`scenario_table`).

    Parameters
    ----------
    spec : str
        A built-in name or a TOML file's path.

    Returns
    -------
    Scenario
    """
    table, name = scenario_table(spec)
    return scenario_from_dict(table, default_name=name)


def builtin_table(name: str) -> dict[str, Any]:
    """A built-in scenario's file as read (sections of the keys it gives).

    Parameters
    ----------
    name : str
        One of `builtin_names()`.

    Returns
    -------
    dict
    """
    names = builtin_names()
    if name not in names:
        raise ParameterError(f"scenario: unknown built-in {name!r}{did_you_mean(name, names)} "
                             f"(allowed: {', '.join(names)})")
    text = (resources.files("tiltrack") / "scenarios" / f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text)


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """Every resolved parameter of a scenario, as the nested dict of a scenario file.

    Parameters
    ----------
    scenario : Scenario
        Any scenario.

    Returns
    -------
    dict
        Sections of keys; parameters that are None (absent) are left out.
    """

    def plain(value: Any) -> Any:
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    out: dict[str, Any] = {"name": scenario.name, "description": scenario.description}
    for name in SECTIONS:
        part = getattr(scenario, name)
        out[name] = {f.name: plain(getattr(part, f.name)) for f in dataclasses.fields(part)
                     if getattr(part, f.name) is not None}  # TOML has no null: absent is None
    return out


def scenario_to_toml(scenario: Scenario) -> str:
    """The resolved scenario as TOML: `load` of this text gives the same scenario.

    Parameters
    ----------
    scenario : Scenario
        Any scenario.

    Returns
    -------
    str
    """
    return str(tomli_w.dumps(scenario_to_dict(scenario)))


def idealized(scenario: Scenario) -> Scenario:
    """A copy with the paper's ideal loop: true parameters, features, actuators and velocity.

    Keeps the world ([camera], [robot], [target], [controller] gains and set point,
    [simulation]); the real-robot sections go back to exact values, the estimator to the true
    velocity, and the supervisor and the integral action off, so `Scenario.is_ideal` holds.

    Parameters
    ----------
    scenario : Scenario
        Any scenario.

    Returns
    -------
    Scenario
    """
    act = scenario.actuators
    return dataclasses.replace(
        scenario,
        nominal=Nominal(),
        sensing=Sensing(),
        estimator=Estimator(kind="true"),
        actuators=Actuators(tilt_min=act.tilt_min, tilt_max=act.tilt_max),
        supervisor=dataclasses.replace(scenario.supervisor, enabled=False),
        controller=dataclasses.replace(scenario.controller, integral=False),
        vision=Vision(),
    )


def legacy_tracking(scenario: Scenario) -> Scenario:
    """A copy with the tracker as it was before coasting and the noise estimate: the prediction
    is never coasted on (nor gated against after a loss), the search aims at the last
    prediction and sweeps toward the side the target went, the filter trusts its configured
    pixel noise and rejects whatever fails its gate.

    The 'before' of the studies that measure those additions, and the policy the tests' numpy
    oracle holds.

    Parameters
    ----------
    scenario : Scenario
        Any scenario.

    Returns
    -------
    Scenario
    """
    return dataclasses.replace(
        scenario,
        loss=dataclasses.replace(scenario.loss, coast_horizon=0.0, search="last_seen"),
        estimator=dataclasses.replace(scenario.estimator, adaptive_noise=False, robust_after=0))
