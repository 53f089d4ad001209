"""The controller's live settings: names, defaults, validation. Pure Python (no rclpy).

A ROS node's parameters and a console's set points are these settings.

Each ROS parameter is a field of the controller's scenario (`ROS_PARAMETERS`) or of the node
(`NodeSettings`). A change goes through the same frozen dataclasses as a scenario file, so a
bad value is refused with their one-line reason and the old value stays.
"""

import dataclasses
import math
import typing
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

from tiltrack.params import (
    Estimator,
    Flag,
    Nominal,
    OneOf,
    ParameterError,
    Range,
    Scenario,
    Sensing,
    check_settings,
    did_you_mean,
    positive_up_to,
    setting,
)
from tiltrack.scenario import convert_field

__all__ = [
    "BASE_PARAMETERS",
    "INPUT_RELIABILITIES",
    "NODE_PARAMETERS",
    "ROBOT_DEFAULT_LIMITS",
    "ROS_PARAMETERS",
    "START_ONLY_PARAMETERS",
    "TILT_COMMANDS",
    "TILT_ESTIMATES",
    "TILT_JOINT",
    "BaseSettings",
    "NodeSettings",
    "apply_parameters",
    "base_settings",
    "belief_scenario",
    "limits_given",
    "limits_report",
    "parameter_values",
    "with_robot_defaults",
]

ROS_PARAMETERS: dict[str, tuple[str, str]] = {
    "rho": ("controller", "rho"),
    "beta": ("controller", "beta"),
    "desired": ("controller", "desired"),
    "min_si": ("controller", "min_si"),
    "integral": ("controller", "integral"),
    "integral_rate": ("controller", "integral_rate"),
    "fx": ("camera", "fx"),
    "fy": ("camera", "fy"),
    "cx": ("camera", "cx"),
    "cy": ("camera", "cy"),
    "image_width": ("camera", "image_width"),
    "image_height": ("camera", "image_height"),
    "camera_dy": ("camera", "dy"),
    "target_width": ("target", "width"),
    "supervisor_enabled": ("supervisor", "enabled"),
    "si_threshold": ("supervisor", "si_threshold"),
    "hysteresis": ("supervisor", "hysteresis"),
    "loss_timeout": ("loss", "timeout"),
    "coast_horizon": ("loss", "coast_horizon"),
    "coast_spread": ("loss", "coast_spread"),
    "search": ("loss", "search"),
    "tilt_min": ("actuators", "tilt_min"),
    "tilt_max": ("actuators", "tilt_max"),
    "max_tilt_rate": ("actuators", "max_tilt_rate"),
    "max_wheel_speed": ("actuators", "max_wheel_speed"),
    "max_wheel_accel": ("actuators", "max_wheel_accel"),
    "wheel_base": ("robot", "wheel_base"),
}
"""ROS parameter name -> (scenario section, field) of the controller's belief."""


ROBOT_DEFAULT_LIMITS: dict[str, float] = {
    "max_wheel_speed": 0.3,  # [m/s]
    "max_wheel_accel": 1.0,  # [m/s^2]
    "max_tilt_rate": 1.0,  # [rad/s]
    "tilt_min": -0.6,  # [rad]
    "tilt_max": 0.6,  # [rad]
}
"""The controller node's command limits where neither its scenario (``[actuators]``,
``[nominal]``) nor its ROS parameters give one: a robot's safe start. A scenario's omitted key
means no limit in a simulation; on a robot, no limit must be asked for (``inf``)."""

MAX_WAIT_S = 3600.0
"""Longest wall time the simulator node waits for a controller before it starts [s]."""

TILT_COMMANDS = ("velocity", "position", "ros2_control")
"""The tilt's outputs (`NodeSettings.tilt_command`)."""
TILT_JOINT = "tilt_joint"
"""The tilt joint's name in `joint_states` where none is given (`NodeSettings.tilt_joint`, the
simulator's, a recording's)."""
TILT_ESTIMATES = ("joint_states", "commands")
"""Where the node's tilt comes from (`NodeSettings.tilt_estimate`)."""
INPUT_RELIABILITIES = ("best_effort", "reliable")
"""The QoS reliability of the node's input subscriptions (`NodeSettings.input_reliability`)."""


@dataclass(frozen=True)
class NodeSettings:
    """What the controller node needs beyond the controller itself.

    Attributes
    ----------
    watchdog_timeout : float
        Wall-clock seconds without a detection (or without odometry) after which the node
        publishes zero commands, in (0, 60]. It runs on the steady clock, so a simulator that
        stopped, and with it `/clock`, still trips it.
    detection_latency : float
        Seconds from a frame's capture to its box's arrival, in [0, 5]: a RegionOfInterest has
        no time stamp, so its capture time is the arrival time minus this.
    control_rate : float
        Expected box rate [Hz], in (0, 1000]: the first step's period.
    tilt_joint : str
        Name of the tilt joint in `joint_states`.
    tilt_command : str
        How the tilt is commanded (`TILT_COMMANDS`): 'velocity', w_t as std_msgs/Float64 on
        `tilt/velocity`; 'position', the set point w_t reaches over the period from the
        measured tilt, within the joint's limits, as Float64 on `tilt/position` (a
        position-controlled servo; a stop holds the joint where it is); 'ros2_control', a
        one-element std_msgs/Float64MultiArray on `tilt_command_topic`, as ros2_control's
        forward command controllers take it.
    tilt_command_topic : str
        The topic of 'ros2_control'.
    tilt_command_interface : str
        What 'ros2_control' sends: 'velocity' or 'position'.
    tilt_estimate : str
        Where the tilt phi comes from (`TILT_ESTIMATES`): 'joint_states', the joint's
        measured position; 'commands', the node's own tilt commands integrated from the
        scenario's `robot.tilt` within the end stops, for a servo that reports no position (a
        hobby servo). It is then only as good as the servo follows: a servo that lags or
        misses steps leaves the estimate wrong, and the law acts on the wrong tilt.
    emergency_stop : bool
        While true the node publishes zero commands, at once and then every watchdog period,
        latched until it is set false (the remote console's stop).
    cmd_vel_stamped : bool
        Publish `cmd_vel` as geometry_msgs/TwistStamped (stamped with the step's time, frame
        `base_link`), as ROS 2 Jazzy's diff_drive_controller takes it; false: a plain Twist.
    sync_timeout : float
        Longest wait [s] for the odometry and tilt at a frame's capture stamp (and the camera
        info that comes with the frames), in ROS time and in wall time; past it the step
        predicts them to the stamp and counts itself extrapolated. 0: never wait.
    stamped_boxes : bool
        Take the boxes from `target/box` (geometry_msgs/PolygonStamped: the box's corners in
        pixels, stamped at the frame's capture) instead of `target/roi`, whose boxes carry no
        stamp; a stamped box is stepped as a frame is.
    input_reliability : str
        The QoS reliability of the input subscriptions (odometry, joint states, camera info,
        frames, boxes; `INPUT_RELIABILITIES`): 'best_effort', as a robot's sensor drivers
        publish, where a late sample is worth less than the next; 'reliable', where every
        step's inputs must come (lock step with `ros sim`, the soak). Set at start only
        (`START_ONLY_PARAMETERS`): a subscription's QoS is fixed when it is made.
    """

    watchdog_timeout: float = setting(1.0, positive_up_to(60.0, "s"))
    detection_latency: float = setting(0.0, Range(0.0, 5.0, "s"))
    control_rate: float = setting(30.0, positive_up_to(1000.0, "Hz"))
    tilt_joint: str = TILT_JOINT
    tilt_command: str = setting("velocity", OneOf(TILT_COMMANDS))
    tilt_command_topic: str = "tilt_controller/commands"
    tilt_command_interface: str = setting("velocity", OneOf(("velocity", "position")))
    tilt_estimate: str = setting("joint_states", OneOf(TILT_ESTIMATES))
    emergency_stop: bool = setting(False, Flag())
    cmd_vel_stamped: bool = setting(False, Flag())
    sync_timeout: float = setting(0.1, Range(0.0, 5.0, "s"))
    stamped_boxes: bool = setting(False, Flag())
    input_reliability: str = setting("best_effort", OneOf(INPUT_RELIABILITIES))

    def __post_init__(self) -> None:
        def bad(name: str, allowed: str, value: object) -> ParameterError:
            return ParameterError(f"{name}: must be {allowed} (got {value!r})")

        check_settings(self, "")  # ROS parameters are named alone
        if not (isinstance(self.tilt_joint, str) and self.tilt_joint):
            raise bad("tilt_joint", "a non-empty joint name", self.tilt_joint)
        topic = self.tilt_command_topic
        if not (isinstance(topic, str) and topic and all(
                part and (part[0].isalpha() or part[0] == "_")
                and all(c.isalnum() or c == "_" for c in part)
                for part in topic.lstrip("/").split("/"))):
            raise bad("tilt_command_topic", "a ROS topic name (letters, digits, _ and /)",
                      topic)


    @property
    def tilt_topic(self) -> str:
        """The topic of the tilt's output."""
        return {"velocity": "tilt/velocity", "position": "tilt/position"}.get(
            self.tilt_command, self.tilt_command_topic)

    @property
    def tilt_is_position(self) -> bool:
        """Whether the tilt's output is a position set point (else the rate w_t)."""
        return self.tilt_command == "position" or (self.tilt_command == "ros2_control" and
                                                   self.tilt_command_interface == "position")


NODE_PARAMETERS = tuple(f.name for f in dataclasses.fields(NodeSettings))
"""The node's own ROS parameters (`NodeSettings`' fields)."""
START_ONLY_PARAMETERS = ("input_reliability",)
"""The node's parameters read only at start (read-only ROS parameters once declared)."""


@dataclass(frozen=True)
class BaseSettings:
    """What the simulator node does as a robot base does (its ROS parameters).

    Attributes
    ----------
    cmd_timeout : float
        Seconds of ROS time without a `cmd_vel` after which the base stops its wheels and the
        tilt (as ros2_control's diff_drive_controller and twist_mux do): a controller that dies
        or hangs leaves a stopped robot.
    cmd_vel_stamped : bool
        Take `cmd_vel` as geometry_msgs/TwistStamped (ROS 2 Jazzy's diff_drive_controller);
        false: a plain Twist.
    """

    cmd_timeout: float = setting(0.5, positive_up_to(60.0, "s"))
    cmd_vel_stamped: bool = setting(False, Flag())

    def __post_init__(self) -> None:
        check_settings(self, "")  # ROS parameters are named alone


BASE_PARAMETERS = tuple(f.name for f in dataclasses.fields(BaseSettings))
"""The simulator node's ROS parameters (`BaseSettings`' fields)."""


def base_settings(values: Mapping[str, Any]) -> BaseSettings:
    """The simulator node's settings from its ROS parameters, validated.

    Parameters
    ----------
    values : mapping of str to value
        ROS parameter name -> value; names that are not `BASE_PARAMETERS` are another's
        (rclpy's use_sim_time) and left alone.

    Returns
    -------
    BaseSettings

    Raises
    ------
    ParameterError
        One line: the parameter and what it allows.
    """
    given = {name: _converted(name, value, BaseSettings, name) for name, value in values.items()
             if name in BASE_PARAMETERS}
    return BaseSettings(**given)


def _anchored(scenario: Scenario, **sections: Any) -> Scenario:
    """The scenario with `sections` replaced, the robot at the origin and a static target on
    the optical axis, 2 m ahead.

    The controller's belief has no initial view to check (the robot's odometry and the boxes
    give the state), so its start is put where `Scenario`'s checks always pass.
    """
    camera = sections.get("camera", scenario.camera)
    actuators = sections.get("actuators", scenario.actuators)
    robot = sections.get("robot", scenario.robot)
    phi = min(max(robot.tilt, actuators.tilt_min), actuators.tilt_max)
    robot = dataclasses.replace(robot, z=0.0, x=0.0, theta=0.0, tilt=phi)
    # X_t = R(phi, 0)^T [0, dy, 2]: on the optical axis (eq. 2).
    dy = camera.dy
    target = dataclasses.replace(sections.get("target", scenario.target), motion="static",
                                 x=0.0, y=math.cos(phi) * dy + 2.0 * math.sin(phi),
                                 z=2.0 * math.cos(phi) - math.sin(phi) * dy)
    return dataclasses.replace(scenario, **(sections | {"robot": robot, "target": target}))


def belief_scenario(scenario: Scenario) -> Scenario:
    """The controller's own view of a scenario: what a node on a real robot runs with.

    Its camera, target width, wheel base and command limits are the scenario's nominal values
    (`[nominal]`, else the robot's own), with exact `[nominal]`; it measures (no simulated
    sensing faults); an estimator 'true' becomes 'kalman', since no robot knows the target's
    velocity.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    Scenario
    """
    nom = scenario.nominal.resolve(scenario.camera, scenario.robot, scenario.target)
    camera = dataclasses.replace(scenario.camera, fx=nom["fx"], fy=nom["fy"], cx=nom["cx"],
                                 cy=nom["cy"], dy=nom["dy"])
    target = dataclasses.replace(scenario.target, width=nom["width"])
    robot = dataclasses.replace(scenario.robot, wheel_base=nom["wheel_base"])
    limits: dict[str, Any] = scenario.nominal.resolve_limits(scenario.actuators)
    actuators = dataclasses.replace(scenario.actuators, **limits)
    estimator = scenario.estimator
    if estimator.kind == "true":
        estimator = Estimator()
    return _anchored(scenario, camera=camera, target=target, robot=robot, actuators=actuators,
                     nominal=Nominal(), sensing=Sensing(), estimator=estimator)


def limits_given(table: Mapping[str, Any]) -> frozenset[str]:
    """The command limits (`ROBOT_DEFAULT_LIMITS`' names) that a scenario file's table gives.

    Parameters
    ----------
    table : mapping
        The scenario file as read (sections of keys), before defaults fill it.

    Returns
    -------
    frozenset of str
        The names given in ``[actuators]`` or ``[nominal]`` (the controller's own limits).
    """
    return frozenset(name for section in ("actuators", "nominal")
                     for name in table.get(section, {}) if name in ROBOT_DEFAULT_LIMITS)


def with_robot_defaults(belief: Scenario, given: Collection[str]) -> Scenario:
    """The controller's belief with `ROBOT_DEFAULT_LIMITS` where a limit was not given.

    Parameters
    ----------
    belief : Scenario
        The controller's belief (`belief_scenario`).
    given : collection of str
        The limits given by the scenario or the ROS parameters (an explicit ``inf`` counts).

    Returns
    -------
    Scenario

    Raises
    ------
    ParameterError
        A given end stop that the default other one contradicts (a tilt_min above 0.6 rad
        with no tilt_max, say): one line naming both.
    """
    missing = {k: v for k, v in ROBOT_DEFAULT_LIMITS.items() if k not in given}
    if not missing:
        return belief
    try:
        return apply_parameters(belief, NodeSettings(), missing)[0]
    except ParameterError as exc:
        raise ParameterError(f"{exc}; the default end stops are "
                             f"{ROBOT_DEFAULT_LIMITS['tilt_min']:g} and "
                             f"{ROBOT_DEFAULT_LIMITS['tilt_max']:g} rad: give both") from exc


def limits_report(belief: Scenario, given: Collection[str]) -> tuple[str, str | None]:
    """The node's command limits in one line, and a warning line when any is unlimited.

    Parameters
    ----------
    belief : Scenario
        The controller's belief, limits resolved.
    given : collection of str
        The limits that were given (the others are `ROBOT_DEFAULT_LIMITS`').

    Returns
    -------
    line : str
    warning : str or None
        Names the limits asked to be none (``inf``).
    """
    act = belief.actuators

    def mark(*names: str) -> str:
        return "" if any(n in given for n in names) else " (default)"

    line = (f"command limits: wheels {act.max_wheel_speed:g} m/s{mark('max_wheel_speed')}, "
            f"wheel acceleration {act.max_wheel_accel:g} m/s^2{mark('max_wheel_accel')}, "
            f"tilt rate {act.max_tilt_rate:g} rad/s{mark('max_tilt_rate')}, end stops "
            f"{act.tilt_min:g} to {act.tilt_max:g} rad{mark('tilt_min', 'tilt_max')}")
    unlimited = [n for n in ("max_wheel_speed", "max_wheel_accel", "max_tilt_rate")
                 if math.isinf(getattr(act, n))]
    warning = None if not unlimited else (
        f"unlimited motion, as asked: {', '.join(unlimited)} = inf; the robot moves as fast "
        "as the law commands")
    return line, warning


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


def parameter_values(scenario: Scenario, settings: NodeSettings) -> dict[str, Any]:
    """Every ROS parameter's value, as declared (lists for triples).

    Parameters
    ----------
    scenario : Scenario
        The controller's belief (`belief_scenario`).
    settings : NodeSettings

    Returns
    -------
    dict
    """
    out = {name: _plain(getattr(getattr(scenario, section), field))
           for name, (section, field) in ROS_PARAMETERS.items()}
    out.update({name: getattr(settings, name) for name in NODE_PARAMETERS})
    return out


def _converted(where: str, value: Any, cls: type, field: str) -> Any:
    """A ROS value in the field's own type, checked as a scenario file's is.

    ROS sends arrays as array('d') or lists and a whole number given to a double parameter as
    an integer; `tiltrack.scenario.convert_field` accepts both and refuses any other type.
    """
    if hasattr(value, "__len__") and not isinstance(value, str | bytes):
        value = list(value)
    return convert_field(where, value, typing.get_type_hints(cls)[field])


def _unknown(name: str) -> ParameterError:
    known = [*ROS_PARAMETERS, *NODE_PARAMETERS]
    shown = name if name.isidentifier() else repr(name)  # one line, whatever the name holds
    return ParameterError(f"{shown}: unknown parameter{did_you_mean(name, known)} (known: "
                          f"{', '.join(known)})")


def apply_parameters(scenario: Scenario, settings: NodeSettings, changes: Mapping[str, Any]
                     ) -> tuple[Scenario, NodeSettings]:
    """The belief and settings with some ROS parameters changed, validated.

    Parameters
    ----------
    scenario : Scenario
        The current belief.
    settings : NodeSettings
        The current settings.
    changes : mapping of str to value
        ROS parameter name -> new value.

    Returns
    -------
    scenario, settings
        New objects; the inputs are unchanged.

    Raises
    ------
    ParameterError
        One line: the ROS parameter, the value and the reason (the allowed range or type);
        an unknown name, with the closest known one.
    """
    sections: dict[str, dict[str, Any]] = {}
    node: dict[str, Any] = {}
    for name, value in changes.items():
        if name not in ROS_PARAMETERS and name not in NODE_PARAMETERS:
            raise _unknown(name)
        try:
            if name in ROS_PARAMETERS:
                section, field = ROS_PARAMETERS[name]
                cls = type(getattr(scenario, section))
                sections.setdefault(section, {})[field] = _converted(f"{section}.{field}",
                                                                     value, cls, field)
            else:
                node[name] = _converted(name, value, NodeSettings, name)
        except ParameterError as exc:
            raise ParameterError(f"{name} refused: {exc}") from exc
    try:
        replaced = {section: dataclasses.replace(getattr(scenario, section), **fields)
                    for section, fields in sections.items()}
        new = _anchored(scenario, **replaced) if replaced else scenario
        new_settings = dataclasses.replace(settings, **node) if node else settings
    except ParameterError as exc:
        raise ParameterError(f"{', '.join(_culprits(scenario, settings, changes))} refused: "
                             f"{exc}") from exc
    return new, new_settings


def _culprits(scenario: Scenario, settings: NodeSettings, changes: Mapping[str, Any]
              ) -> list[str]:
    """The changes refused on their own; all of them when only their combination is."""
    if len(changes) == 1:
        return list(changes)
    alone = []
    for name, value in changes.items():
        try:
            apply_parameters(scenario, settings, {name: value})
        except ParameterError:
            alone.append(name)
    return alone or list(changes)
