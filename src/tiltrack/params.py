"""Frozen parameter dataclasses, validated on construction.

Every field is in SI units (m, s, rad) or pixels. A value out of its range raises
`ParameterError` with a one-line message that names the field (``section.key``) and the allowed
range. Defaults for what the paper leaves open are those of the design notes, sec. 2.
"""

import difflib
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields
from typing import ClassVar, TypeVar

from tiltrack.controllers import controller_kinds
from tiltrack.detectors import vision_detectors
from tiltrack.model.projection import (
    MIN_DEPTH,
    camera_coordinates,
    features_from_camera,
    pixel_from_features,
)

__all__ = [
    "MAX_LATENCY_FRAMES",
    "Actuators",
    "Camera",
    "Controller",
    "Estimator",
    "Flag",
    "Loss",
    "Nominal",
    "OneOf",
    "ParameterError",
    "Points",
    "Range",
    "Robot",
    "Rule",
    "Scenario",
    "Sensing",
    "Simulation",
    "Supervisor",
    "Target",
    "Vision",
    "World",
    "check_settings",
    "did_you_mean",
    "integer_in",
    "limit_up_to",
    "positive_up_to",
    "rules_of",
    "setting",
]

MOTIONS = ("static", "constant_velocity", "diff_drive", "waypoints")
HOLDS = ("zoh", "continuous")
ESTIMATORS = ("kalman", "turn_rate", "true", "none")
NOISE_MODELS = ("features", "corners")
QUANTIZERS = ("error_feedback", "plain")
SEARCH_PATTERNS = ("predicted", "last_seen")
WORLD_ENGINES = ("kinematic", "mujoco")  # where each is built: tiltrack.sim.world.ENGINES
TILT_SERVOS = ("velocity", "position")
HEAD_BOX_M = (0.02, 0.03, 0.02)  # [m] the head's half sizes (forward, side, up) in the physics world
CASTER_MASS_KG = 0.001  # [kg] each of its two casters (frictionless balls that hold the body up)
CONTROLLER_KINDS = controller_kinds()  # the registry: tiltrack.controllers
MAX_STEPS = 20_000_000
MAX_FOCAL_PX = 1e5  # [px]: a focal length beyond any camera's (an 8k sensor's telephoto)
MAX_TARGET_WIDTH = 10.0  # [m]: a target no wider than a truck
MAX_POSITION_M = 1e4  # [m]: positions within 10 km of the origin
MAX_SPEED_M_S = 100.0  # [m/s]: a target or wheel speed a ground robot could meet
MAX_WHEEL_BASE_M = 10.0  # [m]
MAX_LATENCY_FRAMES = 30  # a detection may arrive up to this many frames late
MAX_ACCEL_M_S2 = 1000.0  # [m/s^2]: a wheel acceleration limit (100 g: any motor's)
MAX_TILT_RATE_RAD_S = 100.0  # [rad/s]: a tilt rate limit (16 turns a second)
MAX_GAIN = 1000.0  # rho_i and beta_i: decay rates rho_i beta_i up to 1e6 1/s
MAX_SI_PX = 10_000.0  # [px]: an SI threshold (det B_i scale of a 1e4 px image)
MAX_IMAGE_PX = 100_000  # [px]: an image side
MIN_CONTROL_RATE_HZ = 0.1
MAX_CONTROL_RATE_HZ = 100_000.0
MAX_DURATION_S = MAX_STEPS / MIN_CONTROL_RATE_HZ  # the longest run the step cap allows
FULL_TURN = 2 * math.pi  # headings in [-2 pi, 2 pi]: either convention, [-pi, pi] or [0, 2 pi)




class ParameterError(ValueError):
    """A parameter is missing, of the wrong type or out of its range; the message names it."""


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """A hint for a misspelt name: " (did you mean 'paper'?)", or "" when nothing is close.

    Parameters
    ----------
    word : str
        What was given.
    choices : iterable of str
        The names allowed.

    Returns
    -------
    str
    """
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _require(ok: bool, name: str, allowed: str, value: object) -> None:
    if not ok:
        raise ParameterError(f"{name}: must be {allowed} (got {value!r})")


def _is_number(value: object) -> bool:
    # (an int is finite, and math.isfinite cannot take one too large for a float)
    return (isinstance(value, int) and not isinstance(value, bool)) or \
        (isinstance(value, float) and math.isfinite(value))


Bound = float | str
"""An end of a range: a number, or the name of another key of the same section."""


def _number_text(value: float) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


@dataclass(frozen=True)
class Range:
    """The numbers a key allows: an interval, each end closed or open.

    Attributes
    ----------
    lo, hi : float or str
        The ends; a name is another key of the section (its value, checked first). An infinite
        end leaves that side open ("> 0"); both infinite: any finite number.
    unit : str
        The unit, after the interval in messages and in the reference.
    open_lo, open_hi : bool
        Whether an end is left out.
    integer : bool
        Integers only ("an integer in [lo, hi]").
    unlimited : bool
        ``inf`` is allowed too, meaning no limit.
    shown : str
        The interval as a reader writes it, where its numbers read badly ("(-pi/2, pi/2)").
    note : str
        Words after the unit.
    """

    lo: Bound = -math.inf
    hi: Bound = math.inf
    unit: str = ""
    open_lo: bool = False
    open_hi: bool = False
    integer: bool = False
    unlimited: bool = False
    shown: str = ""
    note: str = ""

    def bounds(self, part: object) -> tuple[float, float]:
        """The ends as numbers, named keys read from `part` (the section's dataclass)."""
        return (float(getattr(part, self.lo)) if isinstance(self.lo, str) else self.lo,
                float(getattr(part, self.hi)) if isinstance(self.hi, str) else self.hi)

    def admits(self, value: object, lo: float, hi: float) -> bool:
        """Whether `value` is in the range with ends `lo`, `hi`."""
        if self.integer and (not isinstance(value, int) or isinstance(value, bool)):
            return False
        if self.unlimited and isinstance(value, float) and value == math.inf:
            return True
        if not _is_number(value):
            return False
        v: float = value  # type: ignore[assignment]  # (an int compared as it is: no overflow)
        return (lo < v if self.open_lo else lo <= v) and (v < hi if self.open_hi else v <= hi)

    def words(self, lo: Bound | None = None, hi: Bound | None = None) -> str:
        """What a message says it must be: "in (0, 100] m/s or inf (no limit)".

        Parameters
        ----------
        lo, hi : float or str, optional
            The ends to state (a named end's value, in a message); the declared ones by default.
        """
        lo = self.lo if lo is None else lo
        hi = self.hi if hi is None else hi

        def end(value: Bound) -> str:
            return f"`{value}`" if isinstance(value, str) else _number_text(value)

        if self.integer:
            return f"an integer in {self.shown or f'[{end(lo)}, {end(hi)}]'}"
        unit = f" {self.unit}" if self.unit else ""
        note = f" {self.note}" if self.note else ""
        if hi == math.inf and lo == -math.inf:
            return "a finite number"
        if hi == math.inf:
            return f"{'>' if self.open_lo else '>='} {end(lo)}{unit}{note}"
        interval = self.shown or \
            f"{'(' if self.open_lo else '['}{end(lo)}, {end(hi)}{')' if self.open_hi else ']'}"
        more = " or inf (no limit)" if self.unlimited else ""
        return f"in {interval}{unit}{more}{note}"


def positive_up_to(hi: float, unit: str = "") -> Range:
    """A number in (0, hi]."""
    return Range(0.0, hi, unit, open_lo=True)


def limit_up_to(hi: float, unit: str) -> Range:
    """A limit: in (0, hi], or inf for none."""
    return Range(0.0, hi, unit, open_lo=True, unlimited=True)


def integer_in(lo: int, hi: int) -> Range:
    """An integer in [lo, hi]."""
    return Range(lo, hi, integer=True)


@dataclass(frozen=True)
class OneOf:
    """A name from a list, or from a registry read when checked (so that one added is known).

    Attributes
    ----------
    choices : tuple of str, or a function that gives them
    """

    choices: tuple[str, ...] | Callable[[], Sequence[str]]

    def names(self) -> Sequence[str]:
        """The names allowed."""
        return self.choices if isinstance(self.choices, tuple) else self.choices()

    def words(self) -> str:
        """What a message says it must be."""
        return f"one of {', '.join(self.names())}"


@dataclass(frozen=True)
class Flag:
    """True or false."""

    def words(self) -> str:
        """What a message says it must be."""
        return "true or false"


@dataclass(frozen=True)
class Points:
    """A list of points (or intervals), each a few numbers in one range.

    Attributes
    ----------
    each : Range
        The range of every number.
    sizes : tuple of int
        How many numbers a point may have.
    shape : str
        A point as a reader writes it ("[z, x] or [z, x, y]").
    ordered : bool
        Each point's numbers must not decrease (an interval's start <= end).
    """

    each: Range
    sizes: tuple[int, ...]
    shape: str
    ordered: bool = False

    def words(self) -> str:
        """What the reference says each point must be."""
        order = " with start <= end" if self.ordered else ""
        return f"a list of {self.shape}{order}, each number {self.each.words()}"


Rule = Range | OneOf | Flag | Points
"""What a scenario key allows (`setting`): the one table both the checks and the scenario key
reference read."""

T = TypeVar("T")


def setting(default: T, rule: Rule | None = None) -> T:
    """A parameter dataclass's field with its default and the rule its values must follow.

    Parameters
    ----------
    default : object
        The key's default.
    rule : Range, OneOf, Flag or Points, optional
        What it allows; a tuple's rule holds for each of its numbers. None: no rule (free text).

    Returns
    -------
    dataclasses.Field
        (typed as its default's type, so that the field keeps its own).
    """
    return field(default=default, metadata={"rule": rule})


def rules_of(cls: type) -> dict[str, Rule]:
    """Every key's rule of a parameter dataclass (`setting`), in field order.

    Parameters
    ----------
    cls : type
        A dataclass of this module.

    Returns
    -------
    dict
        Field name -> rule, for the fields that have one.
    """
    return {f.name: f.metadata["rule"] for f in fields(cls) if f.metadata.get("rule") is not None}


def _tuple_size(default: object) -> int | None:
    return len(default) if isinstance(default, tuple) else None


def check_settings(part: object, section: str) -> None:
    """Check every key of a parameter dataclass against its rule (`setting`).

    Keys whose range ends name other keys are checked after those. A None value is an absent
    optional key. A fixed-size tuple must keep its default's size and each number its rule.

    Parameters
    ----------
    part : dataclass instance
        A section's parameters.
    section : str
        Its name in messages ("camera": "camera.fx: must be ..."); "" names the key alone.

    Raises
    ------
    ParameterError
        One line: the key, what it allows and the value given.
    """
    table = [(f, f.metadata["rule"]) for f in fields(part)  # type: ignore[arg-type]
             if f.metadata.get("rule") is not None]
    dependent = [(f, r) for f, r in table if isinstance(r, Range) and
                 (isinstance(r.lo, str) or isinstance(r.hi, str))]
    for f, rule in [item for item in table if item not in dependent] + dependent:
        value = getattr(part, f.name)
        name = f"{section}.{f.name}" if section else f.name
        if value is None and f.default is None:
            continue
        if isinstance(rule, OneOf):
            _require(value in rule.names(), name, rule.words(), value)
        elif isinstance(rule, Flag):
            _require(isinstance(value, bool), name, rule.words(), value)
        elif isinstance(rule, Points):
            _check_points(name, value, rule)
        else:
            lo, hi = rule.bounds(part)
            size = _tuple_size(f.default)
            if size is None:
                _require(rule.admits(value, lo, hi), name, rule.words(lo, hi), value)
                continue
            _require(isinstance(value, tuple | list) and len(value) == size, name,
                     f"{size} numbers", value)
            for i, v in enumerate(value):
                _require(rule.admits(v, lo, hi), f"{name}[{i}]", rule.words(lo, hi), v)


def _check_points(name: str, value: object, rule: Points) -> None:
    _require(isinstance(value, tuple | list), name, f"a list of {rule.shape}", value)
    points: Sequence[object] = value  # type: ignore[assignment]
    lo, hi = rule.each.bounds(None)
    for i, point in enumerate(points):
        at = f"{name}[{i}]"
        _require(isinstance(point, tuple | list) and len(point) in rule.sizes, at, rule.shape,
                 point)
        numbers: Sequence[float] = point  # type: ignore[assignment]
        for v in numbers:
            _require(rule.each.admits(v, lo, hi), at, rule.each.words(), v)
        _require(not rule.ordered or list(numbers) == sorted(numbers), at,
                 f"{rule.shape} with start <= end", point)


# Ranges that several keys share.
POSITION = Range(-MAX_POSITION_M, MAX_POSITION_M, "m")
HEADING = Range(-FULL_TURN, FULL_TURN, "rad", shown="[-2 pi, 2 pi]", note="(one turn either way)")
SPEED = Range(-MAX_SPEED_M_S, MAX_SPEED_M_S, "m/s")
RELATIVE_ERROR = Range(-0.9, 2.0)
TILT_STOP = Range(-1.55, 1.55, "rad")
# The actuator limits, the robot's (`Actuators`) and the controller's (`Nominal`).
WHEEL_SPEED_LIMIT = limit_up_to(MAX_SPEED_M_S, "m/s")
WHEEL_ACCEL_LIMIT = limit_up_to(MAX_ACCEL_M_S2, "m/s^2")
TILT_RATE_LIMIT = limit_up_to(MAX_TILT_RATE_RAD_S, "rad/s")


@dataclass(frozen=True)
class Camera:
    """Pinhole camera on the tilt platform (Table I; notes sec. 2).

    Attributes
    ----------
    fx, fy : float
        Focal lengths [px] (Table I: 294, 312).
    cx, cy : float
        Principal point [px], within the image.
    image_width, image_height : int
        Image size [px].
    dy : float
        Distance delta y from the head centre to the camera [m] (eq. 2).
    """

    fx: float = setting(294.0, positive_up_to(MAX_FOCAL_PX, "px"))
    fy: float = setting(312.0, positive_up_to(MAX_FOCAL_PX, "px"))
    cx: float = setting(160.0, Range(0.0, "image_width", "px"))
    cy: float = setting(120.0, Range(0.0, "image_height", "px"))
    image_width: int = setting(320, integer_in(1, MAX_IMAGE_PX))
    image_height: int = setting(240, integer_in(1, MAX_IMAGE_PX))
    dy: float = setting(0.05, Range(-1.0, 1.0, "m"))

    def __post_init__(self) -> None:
        check_settings(self, "camera")

    def x_range(self) -> tuple[float, float]:
        """Range of x_i inside the image [px]: u = c_x + x_i in [0, width]."""
        return -self.cx, self.image_width - self.cx

    def y_range(self) -> tuple[float, float]:
        """Range of y_i inside the image [px]: v = c_y - y_i in [0, height]."""
        return self.cy - self.image_height, self.cy


@dataclass(frozen=True)
class Robot:
    """The tracking robot: differential drive with a tilt camera (eq. 1).

    Attributes
    ----------
    wheel_base : float
        Distance D between the drive wheels [m] (Table I: 0.40).
    z, x, theta : float
        Initial head-centre position [m] and heading [rad].
    tilt : float
        Initial tilt phi [rad], within the tilt joint's limits.
    """

    wheel_base: float = setting(0.40, positive_up_to(MAX_WHEEL_BASE_M, "m"))
    z: float = setting(0.0, POSITION)
    x: float = setting(0.0, POSITION)
    theta: float = setting(0.0, HEADING)
    tilt: float = setting(0.0, Range(-math.pi / 2, math.pi / 2, "rad", open_lo=True,
                                     open_hi=True, shown="(-pi/2, pi/2)"))

    def __post_init__(self) -> None:
        check_settings(self, "robot")


@dataclass(frozen=True)
class Target:
    """The tracked target: its width and its motion (eq. 1: holonomic).

    Attributes
    ----------
    width : float
        Target width W [m] (Table I: 0.12).
    motion : str
        'static', 'constant_velocity', 'diff_drive' (a robot driven by constant wheel speeds,
        the paper's target) or 'waypoints' (a polyline at constant speed).
    z, x, y : float
        Initial centre [m]; y is the height above the tracker's head centre.
    heading : float
        Initial heading [rad] (diff_drive).
    wheel_right, wheel_left, wheel_base : float
        Wheel speeds [m/s] and wheel base [m] (diff_drive).
    velocity : tuple of 3 float
        (v_x, v_y, v_z) [m/s] (constant_velocity).
    waypoints : tuple of (z, x) or (z, x, y)
        Points visited after the start (waypoints); a point without y keeps the start's height.
    speed : float
        Path speed [m/s] (waypoints).
    loop : bool
        Return to the start and repeat (waypoints).
    """

    width: float = setting(0.12, positive_up_to(MAX_TARGET_WIDTH, "m"))
    motion: str = setting("static", OneOf(MOTIONS))
    z: float = setting(1.0, POSITION)
    x: float = setting(0.0, POSITION)
    y: float = setting(0.20, POSITION)
    heading: float = setting(0.0, HEADING)
    wheel_right: float = setting(0.0, SPEED)
    wheel_left: float = setting(0.0, SPEED)
    wheel_base: float = setting(0.40, positive_up_to(MAX_WHEEL_BASE_M, "m"))
    velocity: tuple[float, float, float] = setting((0.0, 0.0, 0.0), SPEED)
    waypoints: tuple[tuple[float, ...], ...] = setting(
        (), Points(POSITION, (2, 3), "[z, x] or [z, x, y]"))
    speed: float = setting(0.1, positive_up_to(MAX_SPEED_M_S, "m/s"))
    loop: bool = setting(False, Flag())

    def __post_init__(self) -> None:
        check_settings(self, "target")
        if self.motion == "waypoints":
            _require(len(self.waypoints) >= 1, "target.waypoints", "at least one [z, x] pair",
                     self.waypoints)


@dataclass(frozen=True)
class Controller:
    """Gains and desired features of the law (Table I, eq. 12).

    Attributes
    ----------
    rho, beta : tuple of 3 float
        Positive scalar factors and constants; the image errors decay at rho_i beta_i (eq. 9).
    desired : tuple of 3 float
        Desired features X_f = (x_i, y_i, d_x) [px]: inside the image, d_x > 0 and no wider than
        the image.
    min_si : float
        SI [px] below which the law is never applied and the robot stops (eq. 11); the
        supervisor's switch to the PID fallback happens well above it.
    integral : bool
        Add integral action: a set-point shift that cancels a constant model mismatch and is
        exactly zero when the model is exact (see `tiltrack.control.laws`).
    integral_rate : float
        Rate k_I [1/s] at which the integral action's estimate of the mismatch converges.
    kind : str
        The law: 'tsai_song' (eq. 12, the paper's) or a baseline of
        `tiltrack.control.baselines`: 'ibvs' (u = lambda L^+ (X_f - X) with L = B_i of eq. 5, no
        feed-forward, damped least squares near the singular set), 'pid' (decoupled: v on the
        range error from d_x, w on x_e, w_t on y_e) or 'pbvs' (the target's position
        reconstructed, a unicycle pursuit to the standoff range with the estimated velocity fed
        forward, the tilt pointed at it). Each runs with the same estimator, supervisor and
        limits.
    ibvs_gain : tuple of 3 float
        lambda_i of 'ibvs' [1/s], tuned (Studies). With lambda_i = rho_i beta_i of Table I,
        (0.3125, 0.75, 0.25), 'ibvs' is eq. 12 on a static target.
    ibvs_damping : float
        Its damped least-squares mu at SI = 0, fading to 0 at the supervisor's hand-back SI
        (`si_threshold + hysteresis`).
    pid_kp, pid_ki, pid_kd : tuple of 3 float
        'pid' gains of the v (range error, m), w (x_e / f_x) and w_t (-y_e / f_y) channels:
        [1/s], [1/s^2], [1], tuned (Studies). The integral holds while a limit cuts its channel
        (anti-windup).
    pbvs_gain : tuple of 3 float
        'pbvs' gains on the range error, the bearing error and the tilt error [1/s], tuned
        (Studies).
    learned_weights : tuple of 18 float
        'learned': the linear policy's weights W, (v, w, w_t) = W s, row by row (v's six, w's,
        w_t's), on s = (z_c - z_c* [m], x_e / f_x, -y_e / f_y [rad], the target's estimated
        velocity forward, across and up in the robot's frame [m/s])
        (`tiltrack.control.baselines.learned_command`); the shipped ones are learned by CMA-ES
        on the tuning scenario (`make learn`, Learning).
    """

    rho: tuple[float, float, float] = setting((1 / 16, 1 / 8, 1 / 16), positive_up_to(MAX_GAIN))
    beta: tuple[float, float, float] = setting((5.0, 6.0, 4.0), positive_up_to(MAX_GAIN))
    desired: tuple[float, float, float] = setting((0.0, 0.0, 35.0),
                                                  Range(-MAX_IMAGE_PX, MAX_IMAGE_PX, "px"))
    min_si: float = setting(1.0, Range(0.0, MAX_SI_PX, "px"))
    integral: bool = setting(False, Flag())
    integral_rate: float = setting(0.5, Range(1e-3, 100.0, "1/s"))
    kind: str = setting("tsai_song", OneOf(CONTROLLER_KINDS))
    # The baselines' gains as their shipped tuning specs found them, the least RMS image
    # error on their Pareto fronts (`tiltrack tune <kind>_tuning`, Studies), to 3 digits.
    # A pure gain of 0 would never move: (0, 100]; a PID term may be off: [0, 100].
    ibvs_gain: tuple[float, float, float] = setting((56.8, 20.1, 18.3), positive_up_to(100.0))
    ibvs_damping: float = setting(50.0, Range(0.0, 1e4))
    pid_kp: tuple[float, float, float] = setting((2.90, 4.83, 4.83), Range(0.0, 100.0))
    pid_ki: tuple[float, float, float] = setting((4.87, 8.11, 8.11), Range(0.0, 100.0))
    pid_kd: tuple[float, float, float] = setting((0.125, 0.208, 0.208), Range(0.0, 100.0))
    pbvs_gain: tuple[float, float, float] = setting((0.223, 0.666, 28.3), positive_up_to(100.0))
    # As `python -m tiltrack.experiments.learning` learns them (`make learn`), to 3 digits.
    learned_weights: tuple[float, ...] = setting(
        (0.491, 0.0, -14.4, 0.984, 0.0, -0.261,
         0.0, 0.556, 0.0, 0.0, 1.01, 0.0,
         -0.305, 0.0, 20.0, 0.0248, 0.0, -6.92), Range(-MAX_GAIN, MAX_GAIN))

    def __post_init__(self) -> None:
        check_settings(self, "controller")
        _require(self.desired[2] > 0, "controller.desired[2]", "> 0 (the desired width d_x, px)",
                 self.desired[2])

    @property
    def rates(self) -> tuple[float, float, float]:
        """The closed-loop decay rates rho_i beta_i [1/s] of eq. 9."""
        return (self.rho[0] * self.beta[0], self.rho[1] * self.beta[1], self.rho[2] * self.beta[2])


@dataclass(frozen=True)
class Simulation:
    """How the loop is simulated.

    Attributes
    ----------
    control_rate : float
        Controller (camera) rate [Hz]; the command is held between samples (zero-order hold).
    duration : float
        Simulated time [s].
    hold : str
        'zoh': the command is held for a control period (the real loop); 'continuous': the law is
        evaluated at every RK4 stage (eq. 9's idealisation), for ideal runs only (`Scenario.is_ideal`:
        exact parameters and features, the true velocity, no supervisor).
    substeps : int
        RK4 steps per control period in 'continuous' mode (the 'zoh' plant is integrated exactly).
    seed : int
        Seed of every random draw of the run (sensing faults); trial i of a batch draws from
        (seed, i).
    """

    control_rate: float = setting(30.0, Range(MIN_CONTROL_RATE_HZ, MAX_CONTROL_RATE_HZ, "Hz"))
    duration: float = setting(120.0, Range(
        0.0, open_lo=True, unit="s",
        note=f"(at most {MAX_STEPS:,} control periods, duration x control_rate)"))
    hold: str = setting("zoh", OneOf(HOLDS))
    substeps: int = setting(10, integer_in(1, 10_000))
    seed: int = setting(0, Range(0, 2**63 - 1, integer=True, shown="[0, 2^63 - 1]"))

    def __post_init__(self) -> None:
        check_settings(self, "simulation")
        # The product first: rounding an overflowing one would raise, not refuse.
        _require(self.duration * self.control_rate <= MAX_STEPS, "simulation.duration",
                 f"<= {MAX_STEPS} control periods (duration * control_rate)", self.duration)

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate

    @property
    def n_steps(self) -> int:
        """Number of control steps, duration * control_rate rounded."""
        return max(1, round(self.duration * self.control_rate))


@dataclass(frozen=True)
class Nominal:
    """The controller's belief about the parameters, apart from the plant's truth.

    Each parameter is the truth unless given here, either as an absolute value or as a relative
    error (nominal = truth * (1 + error)); giving both for one parameter is an error.

    Attributes
    ----------
    fx, fy, cx, cy : float or None
        Focal lengths and principal point the controller uses [px].
    width : float or None
        Target width W [m].
    dy : float or None
        Head-centre-to-camera distance [m].
    wheel_base : float or None
        Wheel base D [m] used to turn (v, w) into wheel speeds and for odometry.
    fx_error, fy_error, width_error, dy_error, wheel_base_error : float
        Relative errors, each for its parameter that is not given (one or the other).
    max_wheel_speed, max_wheel_accel, max_tilt_rate, tilt_min, tilt_max : float or None
        The limits the controller applies to its own commands (`tiltrack.control.actuators`)
        [m/s, m/s^2, rad/s, rad, rad]; each is the robot's (`[actuators]`) unless given here,
        so a controller that misjudges its robot can be simulated.
    """

    # The truth's ranges (`Camera`, `Target`, `Robot`, `Actuators`); absent: the truth.
    fx: float | None = setting(None, positive_up_to(MAX_FOCAL_PX, "px"))
    fy: float | None = setting(None, positive_up_to(MAX_FOCAL_PX, "px"))
    cx: float | None = setting(None, Range(0.0, MAX_IMAGE_PX, "px"))
    cy: float | None = setting(None, Range(0.0, MAX_IMAGE_PX, "px"))
    width: float | None = setting(None, positive_up_to(MAX_TARGET_WIDTH, "m"))
    dy: float | None = setting(None, Range(-1.0, 1.0, "m"))
    wheel_base: float | None = setting(None, positive_up_to(MAX_WHEEL_BASE_M, "m"))
    fx_error: float = setting(0.0, RELATIVE_ERROR)
    fy_error: float = setting(0.0, RELATIVE_ERROR)
    width_error: float = setting(0.0, RELATIVE_ERROR)
    dy_error: float = setting(0.0, RELATIVE_ERROR)
    wheel_base_error: float = setting(0.0, RELATIVE_ERROR)
    max_wheel_speed: float | None = setting(None, WHEEL_SPEED_LIMIT)
    max_wheel_accel: float | None = setting(None, WHEEL_ACCEL_LIMIT)
    max_tilt_rate: float | None = setting(None, TILT_RATE_LIMIT)
    tilt_min: float | None = setting(None, TILT_STOP)
    tilt_max: float | None = setting(None, TILT_STOP)

    RELATIVE: ClassVar[tuple[str, ...]] = ("fx", "fy", "width", "dy", "wheel_base")
    LIMITS: ClassVar[tuple[str, ...]] = ("max_wheel_speed", "max_wheel_accel", "max_tilt_rate",
                                         "tilt_min", "tilt_max")

    def __post_init__(self) -> None:
        check_settings(self, "nominal")
        for name in self.RELATIVE:
            error = getattr(self, f"{name}_error")
            _require(error == 0.0 or getattr(self, name) is None, f"nominal.{name}_error",
                     f"0 when nominal.{name} is given (one or the other)", error)

    def resolve(self, camera: Camera, robot: Robot, target: Target) -> dict[str, float]:
        """The nominal values: fx, fy, cx, cy, width, dy, wheel_base."""
        truth = {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy,
                 "width": target.width, "dy": camera.dy, "wheel_base": robot.wheel_base}
        out = {}
        for name, true_value in truth.items():
            given = getattr(self, name)
            error = getattr(self, f"{name}_error", 0.0)
            out[name] = float(given) if given is not None else true_value * (1.0 + error)
        return out

    def resolve_limits(self, actuators: "Actuators") -> dict[str, float]:
        """The controller's command limits: max_wheel_speed, max_wheel_accel, max_tilt_rate,
        tilt_min, tilt_max (the robot's unless given here)."""
        out = {name: getattr(actuators, name) if getattr(self, name) is None
               else float(getattr(self, name)) for name in self.LIMITS}
        _require(out["tilt_min"] < out["tilt_max"], "nominal.tilt_max",
                 f"> the controller's tilt_min ({out['tilt_min']:g})", out["tilt_max"])
        return out

    @property
    def is_exact(self) -> bool:
        """True when every parameter is the truth."""
        return all(getattr(self, f) is None for f in ("fx", "fy", "cx", "cy", "width", "dy",
                                                       "wheel_base", *self.LIMITS)) and \
            all(getattr(self, f"{n}_error") == 0.0 for n in self.RELATIVE)


@dataclass(frozen=True)
class Sensing:
    """Faults of the measured features, all drawn from the run's seed (`simulation.seed`).

    Attributes
    ----------
    noise_px : float
        Standard deviation of Gaussian pixel noise [px].
    noise_model : str
        'features': on x_i, y_i and d_x each; 'corners': on the box's left, right, top and
        bottom edges, so d_x gets sqrt(2) times and the centre 1/sqrt(2) times the noise.
    drop_probability : float
        Long-run fraction of frames with no detection.
    drop_burst : float
        Mean length of a run of dropped frames [frames] (1: independent drops).
    latency_frames : int
        Frames between capture and delivery of a measurement.
    outlier_probability : float
        Fraction of frames whose detection is a wrong box.
    outlier_px : float
        Offset of an outlier's centre from the true one [px]; its width is off by up to 50 %.
    occlusions : tuple of (start, end)
        Time intervals [s] in which the target is hidden.
    whole_pixel_box : bool
        The detector reports its box in whole pixels, clipped to the image, as a
        `sensor_msgs/RegionOfInterest` carries it (`tiltrack.sensing.round_to_whole_pixels`;
        `tiltrack ros sim` turns it on).
    """

    noise_px: float = setting(0.0, Range(0.0, 50.0, "px"))
    noise_model: str = setting("features", OneOf(NOISE_MODELS))
    drop_probability: float = setting(0.0, Range(0.0, 0.95))
    drop_burst: float = setting(1.0, Range(1.0, 1000.0, "frames"))
    latency_frames: int = setting(0, integer_in(0, MAX_LATENCY_FRAMES))
    outlier_probability: float = setting(0.0, Range(0.0, 0.5))
    outlier_px: float = setting(40.0, Range(0.0, 10_000.0, "px"))
    occlusions: tuple[tuple[float, ...], ...] = setting(
        (), Points(Range(0.0, MAX_DURATION_S, "s"), (2,), "[start, end]", ordered=True))
    whole_pixel_box: bool = setting(False, Flag())

    def __post_init__(self) -> None:
        check_settings(self, "sensing")

    @property
    def is_ideal(self) -> bool:
        """True when the features are exact and always delivered at once."""
        return (self.noise_px == 0 and self.drop_probability == 0 and self.latency_frames == 0
                and self.outlier_probability == 0 and not self.occlusions
                and not self.whole_pixel_box)


@dataclass(frozen=True)
class Estimator:
    """Where the law's target-velocity feed-forward comes from (the paper does not say).

    Attributes
    ----------
    kind : str
        'kalman': a constant-velocity Kalman filter on the target position reconstructed from
        the features and the odometry; 'turn_rate': a turn-rate extended Kalman filter for
        targets that drive like robots (started from the constant-velocity one); 'true': the
        simulator's true velocity (the paper's assumption); 'none': zero (the static-target
        law).
    velocity_scale : float
        Factor on the true velocity ('true' only): a wrong feed-forward, for robustness studies.
    process_noise : float
        Standard deviation of the target's acceleration the filter allows [m/s^2].
    measurement_noise_px : float
        Pixel noise the filter assumes on each feature [px]; with `adaptive_noise`, the least
        it assumes (it estimates a larger noise online).
    initial_velocity_std : float
        Prior standard deviation of the target's velocity [m/s].
    gate : float
        Innovation gate: a measurement whose squared Mahalanobis distance exceeds it is
        rejected as an outlier (16.27: chi-square, 3 degrees of freedom, 99.9 %).
    turn_process_noise : float
        Standard deviation of the turn rate's rate of change ('turn_rate') [rad/s^2].
    initial_turn_rate_std : float
        Prior standard deviation of the turn rate [rad/s].
    turn_warmup : float
        Time the constant-velocity filter runs before the turn-rate one starts from it [s].
    turn_min_speed : float
        Speed the target must show before the turn-rate filter starts [m/s].
    adaptive_noise : bool
        Estimate the detector's pixel noise online from the innovations, starting from
        `measurement_noise_px` and never below it (a median tracker of the normalized
        innovation; see `tiltrack.estimation.tracker`); False: trust `measurement_noise_px`.
    robust_after : int
        Rejections in a row after which a detection that fails the gate, but not the gross
        gate, updates the filter with a Huber weight instead of being rejected (so rejections
        never starve the track); 0: never.
    gross_gate : float
        Squared Mahalanobis distance beyond which a detection is always rejected (a gross
        outlier), at least `gate`.
    """

    kind: str = setting("kalman", OneOf(ESTIMATORS))
    velocity_scale: float = setting(1.0, Range(-10.0, 10.0))
    process_noise: float = setting(0.05, Range(1e-6, 100.0, "m/s^2"))
    measurement_noise_px: float = setting(1.0, Range(1e-3, 100.0, "px"))
    initial_velocity_std: float = setting(0.3, Range(1e-6, 100.0, "m/s"))
    gate: float = setting(16.27, Range(1.0, 1e6))
    turn_process_noise: float = setting(0.02, Range(1e-6, 100.0, "rad/s^2"))
    initial_turn_rate_std: float = setting(0.3, Range(1e-6, 100.0, "rad/s"))
    turn_warmup: float = setting(2.0, Range(0.0, 600.0, "s"))
    turn_min_speed: float = setting(0.03, Range(0.0, 100.0, "m/s"))
    adaptive_noise: bool = setting(True, Flag())
    robust_after: int = setting(2, integer_in(0, 1000))
    gross_gate: float = setting(400.0, Range("gate", 1e6))

    def __post_init__(self) -> None:
        check_settings(self, "estimator")


@dataclass(frozen=True)
class Actuators:
    """The differential drive and the tilt joint between the command and the plant.

    Attributes
    ----------
    max_wheel_speed : float
        Wheel rim speed limit [m/s]; both wheels are scaled together, keeping the curvature.
    max_wheel_accel : float
        Wheel acceleration limit [m/s^2].
    wheel_quantum : float
        Wheel-speed resolution [m/s], at most `max_wheel_speed`; 0 means none.
        The applied speeds are its multiples within the speed limit.
    quantizer : str
        'error_feedback': the rounding error is carried into the next period (our robust
        design, see the README); 'plain': each command is rounded on its own.
    tilt_min, tilt_max : float
        Tilt joint limits [rad], tilt_min < tilt_max.
    max_tilt_rate : float
        Tilt rate limit [rad/s].
    """

    max_wheel_speed: float = setting(math.inf, WHEEL_SPEED_LIMIT)
    max_wheel_accel: float = setting(math.inf, WHEEL_ACCEL_LIMIT)
    wheel_quantum: float = setting(0.0, Range(0.0, 1.0, "m/s"))
    quantizer: str = setting("error_feedback", OneOf(QUANTIZERS))
    tilt_min: float = setting(-1.5, TILT_STOP)
    tilt_max: float = setting(1.5, TILT_STOP)
    max_tilt_rate: float = setting(math.inf, TILT_RATE_LIMIT)

    def __post_init__(self) -> None:
        check_settings(self, "actuators")
        # The levels are the multiples of the quantum within the limit: at least one above 0.
        _require(self.wheel_quantum <= self.max_wheel_speed, "actuators.wheel_quantum",
                 f"<= actuators.max_wheel_speed ({self.max_wheel_speed:g} m/s)",
                 self.wheel_quantum)
        _require(self.tilt_min < self.tilt_max, "actuators.tilt_max",
                 f"> actuators.tilt_min ({self.tilt_min:g})", self.tilt_max)

    @property
    def is_ideal(self) -> bool:
        """True when the command reaches the plant unchanged (the tilt limits aside)."""
        return (math.isinf(self.max_wheel_speed) and math.isinf(self.max_wheel_accel)
                and self.wheel_quantum == 0 and math.isinf(self.max_tilt_rate))


@dataclass(frozen=True)
class Supervisor:
    """The singularity switch (eq. 10-11) between the law and a PID fallback.

    Attributes
    ----------
    enabled : bool
        Watch SI and switch; without it the law runs until SI < `controller.min_si` (off in
        `paper`).
    si_threshold : float
        SI [px] below which the PID fallback takes over.
    hysteresis : float
        The law takes over again once SI > si_threshold + hysteresis [px].
    kp, ki : tuple of 3 float
        Proportional [1/s] and integral [1/s^2] gains of the fallback's channels: the forward
        distance to the target (driven by v), x_e (by w) and y_e (by w_t); see
        `tiltrack.control.laws`.
    max_speed, max_turn_rate, max_tilt_rate : float
        Output limits of the fallback [m/s, rad/s, rad/s].
    blend_time : float
        Time constant [s] of the bumpless transfer between the law and the fallback, both ways:
        the gap from the last command to the new controller's fades out exponentially.
    """

    enabled: bool = setting(True, Flag())
    si_threshold: float = setting(220.0, Range(0.0, MAX_SI_PX, "px"))
    hysteresis: float = setting(60.0, Range(0.0, MAX_SI_PX, "px"))
    kp: tuple[float, float, float] = setting((0.5, 0.6, 0.8), positive_up_to(100.0))
    ki: tuple[float, float, float] = setting((0.05, 0.05, 0.05), Range(0.0, 100.0))
    max_speed: float = setting(0.3, Range(1e-3, 10.0, "m/s"))
    max_turn_rate: float = setting(1.0, Range(1e-3, 20.0, "rad/s"))
    max_tilt_rate: float = setting(1.0, Range(1e-3, 20.0, "rad/s"))
    blend_time: float = setting(0.5, Range(0.0, 10.0, "s"))

    def __post_init__(self) -> None:
        check_settings(self, "supervisor")


@dataclass(frozen=True)
class Loss:
    """What the robot does when it loses the target.

    Attributes
    ----------
    timeout : float
        Time without an accepted detection after which the controller stops trusting its last
        detection [s]: it coasts on the estimator's prediction if that is still trustworthy
        (`coast_horizon`, `coast_spread`), else the target counts as lost.
    reject_limit : int
        Consecutive rejections by the estimator after which it counts as lost.
    stop_time : float
        Time in which the commands ramp down to zero once lost [s].
    search_turn_rate : float
        Largest turn rate of the search [rad/s].
    search_tilt_rate : float
        Largest tilt rate of the search [rad/s].
    predict_horizon : float
        How long after the loss the search follows the estimator's prediction before it
        sweeps [s].
    confirm_frames : int
        Consecutive detections needed to resume tracking after a loss (a detection that passes
        the estimator's gate against its prediction resumes at once while the prediction is
        within `coast_horizon`).
    coast_horizon : float
        Longest time after the last accepted detection for which the law may run on the
        estimator's prediction (the mode 'coasting') [s]; 0: never coast.
    coast_spread : float
        Largest one-sigma spread of the predicted box centre, carried from the estimator's
        covariance into the image, for which the prediction is trusted, as a fraction of the
        image's half-width (x) and half-height (y).
    search : str
        'predicted': the search turns the way and at the rate the target's bearing was
        changing, and tilts toward its predicted height, then sweeps on that way; 'last_seen':
        it turns and tilts toward the estimator's predicted position, then sweeps toward the
        side the target went in the image.
    """

    timeout: float = setting(0.5, Range(0.0, 3600.0, "s"))
    reject_limit: int = setting(5, integer_in(1, 1_000_000))
    stop_time: float = setting(1.0, Range(0.0, 60.0, "s"))
    search_turn_rate: float = setting(0.5, Range(0.0, 10.0, "rad/s"))
    search_tilt_rate: float = setting(0.3, Range(0.0, 10.0, "rad/s"))
    predict_horizon: float = setting(2.0, Range(0.0, 60.0, "s"))
    confirm_frames: int = setting(2, integer_in(1, 1000))
    coast_horizon: float = setting(8.0, Range(0.0, 600.0, "s"))
    coast_spread: float = setting(1.0, Range(1e-3, 10.0))
    search: str = setting("predicted", OneOf(SEARCH_PATTERNS))

    def __post_init__(self) -> None:
        check_settings(self, "loss")


@dataclass(frozen=True)
class Vision:
    """The loop through pixels: render the camera's frame, detect the target, take its box.

    With a detector the exact features are replaced by render -> detect -> features; a missed
    detection is a dropped frame (the `[sensing]` faults still apply on top). The target is
    drawn to suit the detector: a ball for 'blob', an ArUco marker for 'aruco', a face for
    'face'. Needs the `vision` extra (OpenCV, scikit-image).

    Attributes
    ----------
    detector : str
        'none' (exact features), 'blob', 'aruco' or 'face'.
    noise_std : float
        Sensor noise [grey levels].
    brightness : float
        Relative amplitude of a slow brightness drift.
    brightness_period : float
        The drift's period [s].
    clutter : int
        Clutter shapes in the background per image-sized window.
    marker_id : int
        ArUco id ('aruco', dictionary 4x4_50).
    hue : tuple of 2 float
        The ball's hue range ('blob') [degrees]; lo > hi wraps through red
        (340, 20). The default (6, 44) is the rendered orange ball's.
    min_saturation, min_value : float
        The ball's least HSV saturation and value ('blob').
    """

    detector: str = setting("none", OneOf(vision_detectors))  # the registry, read when checked
    noise_std: float = setting(2.0, Range(0.0, 50.0, "grey levels"))
    brightness: float = setting(0.1, Range(0.0, 0.5))
    brightness_period: float = setting(10.0, Range(0.1, 3600.0, "s"))
    clutter: int = setting(12, integer_in(0, 200))
    marker_id: int = setting(7, integer_in(0, 49))
    hue: tuple[float, float] = setting((6.0, 44.0), Range(0.0, 360.0, "degrees", open_hi=True))
    min_saturation: float = setting(0.47, Range(0.0, 1.0))
    min_value: float = setting(0.314, Range(0.0, 1.0))

    def __post_init__(self) -> None:
        check_settings(self, "vision")


@dataclass(frozen=True)
class World:
    """The world the robot moves in: the paper's kinematics, or a physics engine.

    'kinematic' is eq. 1 with the true parameters (`tiltrack.sim.loop`). 'mujoco' builds the
    robot from the scenario in MuJoCo (`tiltrack.physics`, the `physics` extra): two driven
    wheels at `robot.wheel_base` on hinge joints with velocity servos, two frictionless casters,
    a body with mass and inertia, the tilt joint at the head with the camera `camera.dy` above
    it, on a floor with friction. The other keys describe that robot; the kinematic world
    ignores them. Defaults: a small indoor robot.

    Attributes
    ----------
    engine : str
        'kinematic' or 'mujoco'.
    wheel_radius : float
        Drive wheel radius [m]; the odometry counts the wheels' turns
        through it.
    head_height : float
        Height of the tilt axis (the head centre, the paper's y = 0) above the floor [m];
        at least the wheel radius.
    body_mass : float
        The body's mass [kg] (a box of `body_length` by the wheel base by
        `body_height`).
    body_length, body_height : float
        The body box's length and height [m] (its width: the wheel base).
    wheel_mass : float
        Each drive wheel's mass [kg] (a solid disc).
    head_mass : float
        The tilting head's mass with its camera [kg].
    wheel_gain : float
        The wheel velocity servo's gain k_v [N m s/rad]: torque
        k_v (omega_command - omega). With the inertia it sets the wheels' time constant.
    wheel_torque : float
        The wheel motors' torque limit [N m].
    wheel_armature, tilt_armature : float
        The motors' rotor inertia as the joint sees it through the gears [kg m^2]. The
        servos are integrated explicitly: a servo's gain times `timestep` must
        stay under twice its joint's inertia (a one-line error says so).
    tilt_servo : str
        'velocity' (the tilt rate command drives a velocity servo) or 'position' (it is
        integrated into an angle that a position servo holds, as a hobby servo).
    tilt_gain : float
        The tilt servo's gain: k_v [N m s/rad] ('velocity') or k_p [N m/rad]
        ('position').
    tilt_torque : float
        The tilt motor's torque limit [N m].
    friction : float
        Sliding friction between the wheels and the floor.
    timestep : float
        The physics step [s]; a control period is a whole number of them
        (the nearest, at least one).
    """

    engine: str = setting("kinematic", OneOf(WORLD_ENGINES))
    wheel_radius: float = setting(0.035, Range(0.005, 0.5, "m"))
    head_height: float = setting(0.20, Range(0.02, 3.0, "m"))
    body_mass: float = setting(2.0, Range(0.01, 500.0, "kg"))
    body_length: float = setting(0.30, Range(0.02, 5.0, "m"))
    body_height: float = setting(0.08, Range(0.02, 5.0, "m"))
    wheel_mass: float = setting(0.10, Range(0.001, 50.0, "kg"))
    head_mass: float = setting(0.20, Range(0.001, 50.0, "kg"))
    wheel_gain: float = setting(0.05, positive_up_to(1e4, "N m s/rad"))
    wheel_torque: float = setting(0.6, positive_up_to(1e4, "N m"))
    wheel_armature: float = setting(2e-4, Range(0.0, 10.0, "kg m^2"))
    tilt_servo: str = setting("velocity", OneOf(TILT_SERVOS))
    tilt_gain: float = setting(0.05, positive_up_to(1e4, "(N m s/rad or N m/rad)"))
    tilt_torque: float = setting(0.5, positive_up_to(1e4, "N m"))
    tilt_armature: float = setting(2e-4, Range(0.0, 10.0, "kg m^2"))
    friction: float = setting(1.0, Range(0.01, 5.0))
    timestep: float = setting(0.005, Range(1e-4, 0.02, "s"))

    def __post_init__(self) -> None:
        check_settings(self, "world")
        _require(self.head_height >= self.wheel_radius, "world.head_height",
                 f">= world.wheel_radius ({self.wheel_radius:g} m)", self.head_height)
        # The servos' damping is explicit (MuJoCo's Euler): stable while gain * step < 2 I,
        # with I the joint's own inertia (a wheel that lifts off carries no body).
        for servo, inertia in (("wheel", self.wheel_inertia), ("tilt", self.head_inertia)):
            damping = getattr(self, f"{servo}_gain")
            if servo == "tilt" and self.tilt_servo == "position":  # critically damped
                damping = 2.0 * math.sqrt(damping * inertia)
            bound = 2.0 * inertia / damping
            _require(self.timestep < bound, "world.timestep",
                     f"< {bound:.3g} s for a stable {servo} servo (2 x its joint's inertia / its "
                     f"damping; lower world.{servo}_gain or raise world.{servo}_armature)",
                     self.timestep)

    @property
    def wheel_inertia(self) -> float:
        """A drive wheel's inertia about its axle with its motor's armature [kg m^2] (a solid
        disc)."""
        return 0.5 * self.wheel_mass * self.wheel_radius ** 2 + self.wheel_armature

    @property
    def robot_mass(self) -> float:
        """The whole robot's mass: body, wheels, head and casters [kg]."""
        return self.body_mass + 2 * self.wheel_mass + self.head_mass + 2 * CASTER_MASS_KG

    @property
    def wheel_time_constant(self) -> float:
        """The wheel servos' time constant as both drive the robot straight [s]: each turns its
        own inertia and carries half the robot's mass, (I + M r^2 / 2) / k_v."""
        return (self.wheel_inertia + self.robot_mass * self.wheel_radius ** 2 / 2) / self.wheel_gain

    @property
    def head_inertia(self) -> float:
        """The head's inertia about the tilt axis with its motor's armature [kg m^2]."""
        return self.head_mass * (HEAD_BOX_M[0] ** 2 + HEAD_BOX_M[2] ** 2) / 3.0 + self.tilt_armature


@dataclass(frozen=True)
class Scenario:
    """A whole experiment: camera, robot, target, controller and simulation settings.

    Construction checks that the target starts in front of the camera and inside the image.
    The sections after `simulation` describe the real robot (README: robustness); their defaults
    are a careful robot's: a Kalman estimate of the target's velocity, the singularity
    supervisor and the loss handling, with exact parameters, sensing and actuators.
    """

    name: str = "custom"
    description: str = ""
    camera: Camera = field(default_factory=Camera)
    robot: Robot = field(default_factory=Robot)
    target: Target = field(default_factory=Target)
    controller: Controller = field(default_factory=Controller)
    simulation: Simulation = field(default_factory=Simulation)
    nominal: Nominal = field(default_factory=Nominal)
    sensing: Sensing = field(default_factory=Sensing)
    estimator: Estimator = field(default_factory=Estimator)
    actuators: Actuators = field(default_factory=Actuators)
    supervisor: Supervisor = field(default_factory=Supervisor)
    loss: Loss = field(default_factory=Loss)
    vision: Vision = field(default_factory=Vision)
    world: World = field(default_factory=World)

    @property
    def is_ideal(self) -> bool:
        """True when the paper's ideal loop describes the run exactly.

        Exact parameters, features and actuators (within the tilt limits), the true target
        velocity, no integral action and no supervisor: the one loop (`tiltrack.sim.loop`) with
        every effect off, the only kind of run that may use the continuous hold.
        """
        return (self.nominal.is_exact and self.sensing.is_ideal and self.actuators.is_ideal
                and self.estimator.kind == "true" and self.estimator.velocity_scale == 1.0
                and not self.supervisor.enabled and not self.controller.integral
                and self.vision.detector == "none" and self.world.engine == "kinematic")

    def __post_init__(self) -> None:
        self._check_initial_view()
        _require(self.simulation.hold == "zoh" or self.is_ideal, "simulation.hold",
                 "'zoh' unless the loop is ideal ([estimator] kind = 'true', [supervisor] "
                 "enabled = false, no faults or errors, the kinematic world)", self.simulation.hold)
        _require(self.simulation.hold == "zoh" or self.controller.kind == "tsai_song",
                 "simulation.hold", "'zoh' with a baseline controller (the continuous hold "
                 "evaluates eq. 12 only)", self.simulation.hold)
        self.nominal.resolve_limits(self.actuators)  # the controller's tilt range is a range
        rob, act = self.robot, self.actuators
        _require(act.tilt_min <= rob.tilt <= act.tilt_max, "robot.tilt",
                 f"within the tilt limits [{act.tilt_min:g}, {act.tilt_max:g}] rad", rob.tilt)
        cam, ctl = self.camera, self.controller
        lo, hi = cam.x_range()
        _require(lo <= ctl.desired[0] <= hi, "controller.desired[0]",
                 f"in [{lo:g}, {hi:g}] px (inside the image)", ctl.desired[0])
        lo, hi = cam.y_range()
        _require(lo <= ctl.desired[1] <= hi, "controller.desired[1]",
                 f"in [{lo:g}, {hi:g}] px (inside the image)", ctl.desired[1])
        _require(ctl.desired[2] <= cam.image_width, "controller.desired[2]",
                 f"in (0, {cam.image_width}] px (no wider than the image)", ctl.desired[2])

    def _check_initial_view(self) -> None:
        """The target must start in front of the camera (eq. 2) and inside the image."""
        cam, rob, tgt = self.camera, self.robot, self.target
        x_c, y_c, z_c = camera_coordinates(rob.z, rob.x, rob.theta, rob.tilt, tgt.x, tgt.y, tgt.z,
                                           cam.dy)
        if not z_c > MIN_DEPTH:
            raise ParameterError(
                f"target: starts behind or at the camera (depth z_c = {float(z_c):.3g} m; must be "
                f"> {MIN_DEPTH:g} m): check target.z, target.x and robot.z, robot.x, robot.theta")
        x_i, y_i, _ = features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, tgt.width)
        u, v = pixel_from_features(x_i, y_i, cam.cx, cam.cy)
        if not (0 <= u <= cam.image_width and 0 <= v <= cam.image_height):
            raise ParameterError(
                f"target: starts outside the image (pixel ({float(u):.1f}, {float(v):.1f}); must "
                f"be in [0, {cam.image_width}] x [0, {cam.image_height}]): check target.z, "
                "target.x, target.y and the robot's initial pose and tilt")
