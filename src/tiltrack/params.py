"""Frozen parameter dataclasses, validated on construction.

Every field is in SI units (m, s, rad) or pixels. A value out of its range raises
`ParameterError` with a one-line message that names the field (``section.key``) and the allowed
range. Defaults for what the paper leaves open are those of the design notes, sec. 2.
"""

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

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
    "Loss",
    "Nominal",
    "ParameterError",
    "Robot",
    "Scenario",
    "Sensing",
    "Simulation",
    "Supervisor",
    "Target",
    "Vision",
    "World",
    "did_you_mean",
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
CONTROLLER_KINDS = ("tsai_song", "ibvs", "pid", "pbvs")  # codes: tiltrack.control.baselines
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


LIMIT_RANGES = (("max_wheel_speed", MAX_SPEED_M_S, "m/s"), ("max_wheel_accel", MAX_ACCEL_M_S2,
                                                             "m/s^2"),
                ("max_tilt_rate", MAX_TILT_RATE_RAD_S, "rad/s"))
"""The actuator limits' ranges, the robot's (`Actuators`) and the controller's (`Nominal`)."""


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
    return isinstance(value, int) or (isinstance(value, float) and math.isfinite(value))


def _finite(name: str, value: float) -> None:
    _require(_is_number(value), name, "a finite number", value)


def _positive(name: str, value: float) -> None:
    _finite(name, value)
    _require(value > 0, name, "> 0", value)


def _up_to(name: str, value: float, hi: float, unit: str) -> None:
    """A positive value at most `hi`: "must be in (0, hi] unit" (NaN and inf too)."""
    _require(_is_number(value) and 0 < value <= hi, name,
             f"in (0, {hi:g}]{' ' + unit if unit else ''}", value)


def _in_range(name: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    _require(_is_number(value) and lo <= value <= hi, name,
             f"in [{lo:g}, {hi:g}]{' ' + unit if unit else ''}", value)


def _count(name: str, value: int, lo: int, hi: int) -> None:
    _require(isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi, name,
             f"an integer in [{lo}, {hi}]", value)


def _limit(name: str, value: float, hi: float, unit: str) -> None:
    """A limit: in (0, hi], and inf means none."""
    _require(isinstance(value, int | float) and not math.isnan(value) and
             (0 < value <= hi or value == math.inf), name,
             f"in (0, {hi:g}] {unit} or inf (no limit)", value)


def _heading(name: str, value: float) -> None:
    _in_range(name, value, -FULL_TURN, FULL_TURN, "rad (one turn either way)")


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

    fx: float = 294.0
    fy: float = 312.0
    cx: float = 160.0
    cy: float = 120.0
    image_width: int = 320
    image_height: int = 240
    dy: float = 0.05

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            _up_to(f"camera.{name}", getattr(self, name), MAX_FOCAL_PX, "px")
        for name in ("image_width", "image_height"):
            value = getattr(self, name)
            _count(f"camera.{name}", value, 1, MAX_IMAGE_PX)
        _finite("camera.cx", self.cx)
        _require(0 <= self.cx <= self.image_width, "camera.cx", f"in [0, {self.image_width}]",
                 self.cx)
        _finite("camera.cy", self.cy)
        _require(0 <= self.cy <= self.image_height, "camera.cy", f"in [0, {self.image_height}]",
                 self.cy)
        _finite("camera.dy", self.dy)
        _require(abs(self.dy) <= 1.0, "camera.dy", "in [-1, 1] m", self.dy)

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
        Initial tilt phi [rad], in (-pi/2, pi/2).
    """

    wheel_base: float = 0.40
    z: float = 0.0
    x: float = 0.0
    theta: float = 0.0
    tilt: float = 0.0

    def __post_init__(self) -> None:
        _up_to("robot.wheel_base", self.wheel_base, MAX_WHEEL_BASE_M, "m")
        for name in ("z", "x"):
            _in_range(f"robot.{name}", getattr(self, name), -MAX_POSITION_M, MAX_POSITION_M, "m")
        _heading("robot.theta", self.theta)
        _finite("robot.tilt", self.tilt)
        _require(abs(self.tilt) < math.pi / 2, "robot.tilt", "in (-pi/2, pi/2) rad", self.tilt)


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

    width: float = 0.12
    motion: str = "static"
    z: float = 1.0
    x: float = 0.0
    y: float = 0.20
    heading: float = 0.0
    wheel_right: float = 0.0
    wheel_left: float = 0.0
    wheel_base: float = 0.40
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    waypoints: tuple[tuple[float, ...], ...] = ()
    speed: float = 0.1
    loop: bool = False

    def __post_init__(self) -> None:
        _up_to("target.width", self.width, MAX_TARGET_WIDTH, "m")
        _require(self.motion in MOTIONS, "target.motion", f"one of {', '.join(MOTIONS)}",
                 self.motion)
        for name in ("z", "x", "y"):
            _in_range(f"target.{name}", getattr(self, name), -MAX_POSITION_M, MAX_POSITION_M,
                      "m")
        _heading("target.heading", self.heading)
        for name in ("wheel_right", "wheel_left"):
            _in_range(f"target.{name}", getattr(self, name), -MAX_SPEED_M_S, MAX_SPEED_M_S,
                      "m/s")
        _up_to("target.wheel_base", self.wheel_base, MAX_WHEEL_BASE_M, "m")
        _require(len(self.velocity) == 3, "target.velocity", "3 numbers [vx, vy, vz]",
                 self.velocity)
        for i, v in enumerate(self.velocity):
            _in_range(f"target.velocity[{i}]", v, -MAX_SPEED_M_S, MAX_SPEED_M_S, "m/s")
        for i, point in enumerate(self.waypoints):
            _require(len(point) in (2, 3), f"target.waypoints[{i}]", "[z, x] or [z, x, y]", point)
            for v in point:
                _in_range(f"target.waypoints[{i}]", v, -MAX_POSITION_M, MAX_POSITION_M, "m")
        _up_to("target.speed", self.speed, MAX_SPEED_M_S, "m/s")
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
        Desired features X_f = (x_i, y_i, d_x) [px]; inside the image, d_x > 0.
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
        `tiltrack.control.baselines`: 'ibvs', 'pid' or 'pbvs'. Each runs with the same
        estimator, supervisor and limits.
    ibvs_gain : tuple of 3 float
        lambda_i of 'ibvs' [1/s], > 0.
    ibvs_damping : float
        Its damped least-squares mu at SI = 0, fading to 0 at the supervisor's hand-back SI
        (`si_threshold + hysteresis`), in [0, 1e4].
    pid_kp, pid_ki, pid_kd : tuple of 3 float
        'pid' gains of the v (range error, m), w (x_e / f_x) and w_t (-y_e / f_y) channels:
        [1/s], [1/s^2], [1], each in [0, 100].
    pbvs_gain : tuple of 3 float
        'pbvs' gains on the range error, the bearing error and the tilt error [1/s], > 0.
    """

    rho: tuple[float, float, float] = (1 / 16, 1 / 8, 1 / 16)
    beta: tuple[float, float, float] = (5.0, 6.0, 4.0)
    desired: tuple[float, float, float] = (0.0, 0.0, 35.0)
    min_si: float = 1.0
    integral: bool = False
    integral_rate: float = 0.5
    kind: str = "tsai_song"
    # The baselines' gains as `tiltrack.experiments.suite.tune` found them (README: Studies).
    ibvs_gain: tuple[float, float, float] = (20.0, 48.0, 16.0)
    ibvs_damping: float = 50.0
    pid_kp: tuple[float, float, float] = (4.8, 8.0, 8.0)
    pid_ki: tuple[float, float, float] = (4.8, 8.0, 8.0)  # kp x 1 [1/s] (`tune_pid_terms`)
    pid_kd: tuple[float, float, float] = (0.24, 0.4, 0.4)  # kp x 0.05 [s]
    pbvs_gain: tuple[float, float, float] = (9.6, 25.6, 25.6)

    def __post_init__(self) -> None:
        _require(self.kind in CONTROLLER_KINDS, "controller.kind",
                 f"one of {', '.join(CONTROLLER_KINDS)}", self.kind)
        for name in ("ibvs_gain", "pid_kp", "pid_ki", "pid_kd", "pbvs_gain"):
            value = getattr(self, name)
            _require(len(value) == 3, f"controller.{name}", "3 numbers", value)
            for i in range(3):
                if name in ("ibvs_gain", "pbvs_gain"):  # a pure gain: none would never move
                    _up_to(f"controller.{name}[{i}]", value[i], 100.0, "")
                else:
                    _in_range(f"controller.{name}[{i}]", value[i], 0.0, 100.0)
        _in_range("controller.ibvs_damping", self.ibvs_damping, 0.0, 1e4)
        for name in ("rho", "beta", "desired"):
            value = getattr(self, name)
            _require(len(value) == 3, f"controller.{name}", "3 numbers", value)
        for i in range(3):
            _up_to(f"controller.rho[{i}]", self.rho[i], MAX_GAIN, "")
            _up_to(f"controller.beta[{i}]", self.beta[i], MAX_GAIN, "")
            _in_range(f"controller.desired[{i}]", self.desired[i], -MAX_IMAGE_PX, MAX_IMAGE_PX,
                      "px")
        _require(self.desired[2] > 0, "controller.desired[2]", "> 0 (the desired width d_x, px)",
                 self.desired[2])
        _in_range("controller.min_si", self.min_si, 0.0, MAX_SI_PX, "px")
        _in_range("controller.integral_rate", self.integral_rate, 1e-3, 100.0, "1/s")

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
        evaluated at every RK4 stage (eq. 9's idealisation).
    substeps : int
        RK4 steps per control period in 'continuous' mode (the 'zoh' plant is integrated exactly).
    seed : int
        Seed of every random draw of the run (sensing faults); trial i of a batch draws from
        (seed, i).
    """

    control_rate: float = 30.0
    duration: float = 120.0
    hold: str = "zoh"
    substeps: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        _in_range("simulation.control_rate", self.control_rate, MIN_CONTROL_RATE_HZ,
                  MAX_CONTROL_RATE_HZ, "Hz")
        _positive("simulation.duration", self.duration)
        _require(self.hold in HOLDS, "simulation.hold", f"one of {', '.join(HOLDS)}", self.hold)
        _require(isinstance(self.substeps, int) and 1 <= self.substeps <= 10_000,
                 "simulation.substeps", "an integer in [1, 10000]", self.substeps)
        _count("simulation.seed", self.seed, 0, 2**63 - 1)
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
        Relative errors, in [-0.9, 2].
    max_wheel_speed, max_wheel_accel, max_tilt_rate, tilt_min, tilt_max : float or None
        The limits the controller applies to its own commands (`tiltrack.control.actuators`)
        [m/s, m/s^2, rad/s, rad, rad]; each is the robot's (`[actuators]`) unless given here,
        so a controller that misjudges its robot can be simulated.
    """

    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    width: float | None = None
    dy: float | None = None
    wheel_base: float | None = None
    fx_error: float = 0.0
    fy_error: float = 0.0
    width_error: float = 0.0
    dy_error: float = 0.0
    wheel_base_error: float = 0.0
    max_wheel_speed: float | None = None
    max_wheel_accel: float | None = None
    max_tilt_rate: float | None = None
    tilt_min: float | None = None
    tilt_max: float | None = None

    RELATIVE = ("fx", "fy", "width", "dy", "wheel_base")
    LIMITS = ("max_wheel_speed", "max_wheel_accel", "max_tilt_rate", "tilt_min", "tilt_max")

    def __post_init__(self) -> None:
        # The truth's ranges (`Camera`, `Target`, `Robot`).
        for name, hi, unit in (("fx", MAX_FOCAL_PX, "px"), ("fy", MAX_FOCAL_PX, "px"),
                               ("width", MAX_TARGET_WIDTH, "m"),
                               ("wheel_base", MAX_WHEEL_BASE_M, "m")):
            if getattr(self, name) is not None:
                _up_to(f"nominal.{name}", getattr(self, name), hi, unit)
        for name, lo, hi, unit in (("cx", 0.0, MAX_IMAGE_PX, "px"), ("cy", 0.0, MAX_IMAGE_PX, "px"),
                                   ("dy", -1.0, 1.0, "m")):
            if getattr(self, name) is not None:
                _in_range(f"nominal.{name}", getattr(self, name), lo, hi, unit)
        for name in self.RELATIVE:
            error = getattr(self, f"{name}_error")
            _in_range(f"nominal.{name}_error", error, -0.9, 2.0)
            _require(error == 0.0 or getattr(self, name) is None, f"nominal.{name}_error",
                     f"0 when nominal.{name} is given (one or the other)", error)
        for name, hi, unit in LIMIT_RANGES:
            if getattr(self, name) is not None:
                _limit(f"nominal.{name}", getattr(self, name), hi, unit)
        for name in ("tilt_min", "tilt_max"):
            if getattr(self, name) is not None:
                _in_range(f"nominal.{name}", getattr(self, name), -1.55, 1.55, "rad")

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
        Standard deviation of Gaussian pixel noise [px], in [0, 50].
    noise_model : str
        'features': on x_i, y_i and d_x each; 'corners': on the box's left, right, top and
        bottom edges, so d_x gets sqrt(2) times and the centre 1/sqrt(2) times the noise.
    drop_probability : float
        Long-run fraction of frames with no detection, in [0, 0.95].
    drop_burst : float
        Mean length of a run of dropped frames [frames], >= 1 (1: independent drops).
    latency_frames : int
        Frames between capture and delivery of a measurement, in [0, 30].
    outlier_probability : float
        Fraction of frames whose detection is a wrong box, in [0, 0.5].
    outlier_px : float
        Offset of an outlier's centre from the true one [px]; its width is off by up to 50 %.
    occlusions : tuple of (start, end)
        Time intervals [s] in which the target is hidden.
    whole_pixel_box : bool
        The detector reports its box in whole pixels, clipped to the image, as a
        `sensor_msgs/RegionOfInterest` carries it (`tiltrack.sensing.round_to_whole_pixels`).
    """

    noise_px: float = 0.0
    noise_model: str = "features"
    drop_probability: float = 0.0
    drop_burst: float = 1.0
    latency_frames: int = 0
    outlier_probability: float = 0.0
    outlier_px: float = 40.0
    occlusions: tuple[tuple[float, ...], ...] = ()
    whole_pixel_box: bool = False

    def __post_init__(self) -> None:
        _require(isinstance(self.whole_pixel_box, bool), "sensing.whole_pixel_box",
                 "true or false", self.whole_pixel_box)
        _in_range("sensing.noise_px", self.noise_px, 0.0, 50.0, "px")
        _require(self.noise_model in NOISE_MODELS, "sensing.noise_model",
                 f"one of {', '.join(NOISE_MODELS)}", self.noise_model)
        _in_range("sensing.drop_probability", self.drop_probability, 0.0, 0.95)
        _in_range("sensing.drop_burst", self.drop_burst, 1.0, 1000.0, "frames")
        _count("sensing.latency_frames", self.latency_frames, 0, MAX_LATENCY_FRAMES)
        _in_range("sensing.outlier_probability", self.outlier_probability, 0.0, 0.5)
        _in_range("sensing.outlier_px", self.outlier_px, 0.0, 10_000.0, "px")
        for i, interval in enumerate(self.occlusions):
            _require(len(interval) == 2 and all(isinstance(v, int | float) and math.isfinite(v)
                                                for v in interval) and
                     0 <= interval[0] <= interval[1] <= MAX_DURATION_S, f"sensing.occlusions[{i}]",
                     f"[start, end] with 0 <= start <= end <= {MAX_DURATION_S:g} (s)", interval)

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
        outlier), in [gate, 1e6].
    """

    kind: str = "kalman"
    velocity_scale: float = 1.0
    process_noise: float = 0.05
    measurement_noise_px: float = 1.0
    initial_velocity_std: float = 0.3
    gate: float = 16.27
    turn_process_noise: float = 0.02
    initial_turn_rate_std: float = 0.3
    turn_warmup: float = 2.0
    turn_min_speed: float = 0.03
    adaptive_noise: bool = True
    robust_after: int = 2
    gross_gate: float = 400.0

    def __post_init__(self) -> None:
        _require(self.kind in ESTIMATORS, "estimator.kind", f"one of {', '.join(ESTIMATORS)}",
                 self.kind)
        _in_range("estimator.velocity_scale", self.velocity_scale, -10.0, 10.0)
        _in_range("estimator.process_noise", self.process_noise, 1e-6, 100.0, "m/s^2")
        _in_range("estimator.measurement_noise_px", self.measurement_noise_px, 1e-3, 100.0, "px")
        _in_range("estimator.initial_velocity_std", self.initial_velocity_std, 1e-6, 100.0,
                  "m/s")
        _in_range("estimator.gate", self.gate, 1.0, 1e6)
        _in_range("estimator.turn_process_noise", self.turn_process_noise, 1e-6, 100.0,
                  "rad/s^2")
        _in_range("estimator.initial_turn_rate_std", self.initial_turn_rate_std, 1e-6, 100.0,
                  "rad/s")
        _in_range("estimator.turn_warmup", self.turn_warmup, 0.0, 600.0, "s")
        _in_range("estimator.turn_min_speed", self.turn_min_speed, 0.0, 100.0, "m/s")
        _count("estimator.robust_after", self.robust_after, 0, 1000)
        _in_range("estimator.gross_gate", self.gross_gate, self.gate, 1e6)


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
        Wheel-speed resolution [m/s], in [0, 1] and at most `max_wheel_speed`; 0 means none.
        The applied speeds are its multiples within the speed limit.
    quantizer : str
        'error_feedback': the rounding error is carried into the next period (our robust
        design, see the README); 'plain': each command is rounded on its own.
    tilt_min, tilt_max : float
        Tilt joint limits [rad], inside (-pi/2, pi/2).
    max_tilt_rate : float
        Tilt rate limit [rad/s].
    """

    max_wheel_speed: float = math.inf
    max_wheel_accel: float = math.inf
    wheel_quantum: float = 0.0
    quantizer: str = "error_feedback"
    tilt_min: float = -1.5
    tilt_max: float = 1.5
    max_tilt_rate: float = math.inf

    def __post_init__(self) -> None:
        for name, hi, unit in LIMIT_RANGES:
            _limit(f"actuators.{name}", getattr(self, name), hi, unit)
        _in_range("actuators.wheel_quantum", self.wheel_quantum, 0.0, 1.0, "m/s")
        # The levels are the multiples of the quantum within the limit: at least one above 0.
        _require(self.wheel_quantum <= self.max_wheel_speed, "actuators.wheel_quantum",
                 f"<= actuators.max_wheel_speed ({self.max_wheel_speed:g} m/s)",
                 self.wheel_quantum)
        _require(self.quantizer in QUANTIZERS, "actuators.quantizer",
                 f"one of {', '.join(QUANTIZERS)}", self.quantizer)
        _in_range("actuators.tilt_min", self.tilt_min, -1.55, 1.55, "rad")
        _in_range("actuators.tilt_max", self.tilt_max, -1.55, 1.55, "rad")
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
        Watch SI and switch; without it the law runs until SI < `controller.min_si`.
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

    enabled: bool = True
    si_threshold: float = 220.0
    hysteresis: float = 60.0
    kp: tuple[float, float, float] = (0.5, 0.6, 0.8)
    ki: tuple[float, float, float] = (0.05, 0.05, 0.05)
    max_speed: float = 0.3
    max_turn_rate: float = 1.0
    max_tilt_rate: float = 1.0
    blend_time: float = 0.5

    def __post_init__(self) -> None:
        _in_range("supervisor.si_threshold", self.si_threshold, 0.0, MAX_SI_PX, "px")
        _in_range("supervisor.hysteresis", self.hysteresis, 0.0, MAX_SI_PX, "px")
        for name in ("kp", "ki"):
            value = getattr(self, name)
            _require(len(value) == 3, f"supervisor.{name}", "3 numbers", value)
            for i in range(3):
                if name == "kp":
                    _up_to(f"supervisor.kp[{i}]", value[i], 100.0, "")
                else:
                    _in_range(f"supervisor.ki[{i}]", value[i], 0.0, 100.0)
        _in_range("supervisor.max_speed", self.max_speed, 1e-3, 10.0, "m/s")
        _in_range("supervisor.max_turn_rate", self.max_turn_rate, 1e-3, 20.0, "rad/s")
        _in_range("supervisor.max_tilt_rate", self.max_tilt_rate, 1e-3, 20.0, "rad/s")
        _in_range("supervisor.blend_time", self.blend_time, 0.0, 10.0, "s")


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
        image's half-width (x) and half-height (y), in (0, 10].
    search : str
        'predicted': the search turns the way and at the rate the target's bearing was
        changing, and tilts toward its predicted height, then sweeps on that way; 'last_seen':
        it turns and tilts toward the estimator's predicted position, then sweeps toward the
        side the target went in the image.
    """

    timeout: float = 0.5
    reject_limit: int = 5
    stop_time: float = 1.0
    search_turn_rate: float = 0.5
    search_tilt_rate: float = 0.3
    predict_horizon: float = 2.0
    confirm_frames: int = 2
    coast_horizon: float = 8.0
    coast_spread: float = 1.0
    search: str = "predicted"

    def __post_init__(self) -> None:
        _in_range("loss.timeout", self.timeout, 0.0, 3600.0, "s")
        _count("loss.reject_limit", self.reject_limit, 1, 1_000_000)
        _in_range("loss.stop_time", self.stop_time, 0.0, 60.0, "s")
        _in_range("loss.search_turn_rate", self.search_turn_rate, 0.0, 10.0, "rad/s")
        _in_range("loss.search_tilt_rate", self.search_tilt_rate, 0.0, 10.0, "rad/s")
        _in_range("loss.predict_horizon", self.predict_horizon, 0.0, 60.0, "s")
        _count("loss.confirm_frames", self.confirm_frames, 1, 1000)
        _in_range("loss.coast_horizon", self.coast_horizon, 0.0, 600.0, "s")
        _in_range("loss.coast_spread", self.coast_spread, 1e-3, 10.0)
        _require(self.search in SEARCH_PATTERNS, "loss.search",
                 f"one of {', '.join(SEARCH_PATTERNS)}", self.search)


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
        Sensor noise [grey levels], in [0, 50].
    brightness : float
        Relative amplitude of a slow brightness drift, in [0, 0.5].
    brightness_period : float
        Its period [s].
    clutter : int
        Clutter shapes in the background per image-sized window, in [0, 200].
    marker_id : int
        ArUco id ('aruco'), in [0, 49].
    hue : tuple of 2 float
        The ball's hue range ('blob') [degrees], each in [0, 360); lo > hi wraps through red
        (340, 20). The default (6, 44) is the rendered orange ball's.
    min_saturation, min_value : float
        The ball's least HSV saturation and value, in [0, 1].
    """

    detector: str = "none"
    noise_std: float = 2.0
    brightness: float = 0.1
    brightness_period: float = 10.0
    clutter: int = 12
    marker_id: int = 7
    hue: tuple[float, float] = (6.0, 44.0)
    min_saturation: float = 0.47
    min_value: float = 0.314

    def __post_init__(self) -> None:
        detectors = vision_detectors()  # the registry, read when checked: one added is known
        _require(self.detector in detectors, "vision.detector", f"one of {', '.join(detectors)}",
                 self.detector)
        _in_range("vision.noise_std", self.noise_std, 0.0, 50.0, "grey levels")
        _in_range("vision.brightness", self.brightness, 0.0, 0.5)
        _in_range("vision.brightness_period", self.brightness_period, 0.1, 3600.0, "s")
        _count("vision.clutter", self.clutter, 0, 200)
        _count("vision.marker_id", self.marker_id, 0, 49)
        _require(len(self.hue) == 2, "vision.hue", "[lo, hi] in degrees", list(self.hue))
        for i in range(2):
            _require(0.0 <= self.hue[i] < 360.0, f"vision.hue[{i}]", "in [0, 360) degrees",
                     self.hue[i])
        _in_range("vision.min_saturation", self.min_saturation, 0.0, 1.0)
        _in_range("vision.min_value", self.min_value, 0.0, 1.0)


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
        Drive wheel radius [m], in [0.005, 0.5]; the odometry counts the wheels' turns
        through it.
    head_height : float
        Height of the tilt axis (the head centre, the paper's y = 0) above the floor [m], in
        [0.02, 3]; at least the wheel radius.
    body_mass : float
        The body's mass [kg], in [0.01, 500] (a box of `body_length` by the wheel base by
        `body_height`).
    body_length, body_height : float
        The body box's length and height [m], in [0.02, 5].
    wheel_mass : float
        Each drive wheel's mass [kg], in [0.001, 50] (a solid disc).
    head_mass : float
        The tilting head's mass with its camera [kg], in [0.001, 50].
    wheel_gain : float
        The wheel velocity servo's gain k_v [N m s/rad], in (0, 1e4]: torque
        k_v (omega_command - omega). With the inertia it sets the wheels' time constant.
    wheel_torque : float
        The wheel motors' torque limit [N m], in (0, 1e4].
    wheel_armature, tilt_armature : float
        The motors' rotor inertia as the joint sees it through the gears [kg m^2], in
        [0, 10]. The servos are integrated explicitly: a servo's gain times `timestep` must
        stay under twice its joint's inertia (a one-line error says so).
    tilt_servo : str
        'velocity' (the tilt rate command drives a velocity servo) or 'position' (it is
        integrated into an angle that a position servo holds, as a hobby servo).
    tilt_gain : float
        The tilt servo's gain, in (0, 1e4]: k_v [N m s/rad] ('velocity') or k_p [N m/rad]
        ('position').
    tilt_torque : float
        The tilt motor's torque limit [N m], in (0, 1e4].
    friction : float
        Sliding friction between the wheels and the floor, in [0.01, 5].
    timestep : float
        The physics step [s], in [1e-4, 0.02]; a control period is a whole number of them
        (the nearest, at least one).
    """

    engine: str = "kinematic"
    wheel_radius: float = 0.035
    head_height: float = 0.20
    body_mass: float = 2.0
    body_length: float = 0.30
    body_height: float = 0.08
    wheel_mass: float = 0.10
    head_mass: float = 0.20
    wheel_gain: float = 0.05
    wheel_torque: float = 0.6
    wheel_armature: float = 2e-4
    tilt_servo: str = "velocity"
    tilt_gain: float = 0.05
    tilt_torque: float = 0.5
    tilt_armature: float = 2e-4
    friction: float = 1.0
    timestep: float = 0.005

    def __post_init__(self) -> None:
        _require(self.engine in WORLD_ENGINES, "world.engine",
                 f"one of {', '.join(WORLD_ENGINES)}", self.engine)
        _in_range("world.wheel_radius", self.wheel_radius, 0.005, 0.5, "m")
        _in_range("world.head_height", self.head_height, 0.02, 3.0, "m")
        _require(self.head_height >= self.wheel_radius, "world.head_height",
                 f">= world.wheel_radius ({self.wheel_radius:g} m)", self.head_height)
        _in_range("world.body_mass", self.body_mass, 0.01, 500.0, "kg")
        for name in ("body_length", "body_height"):
            _in_range(f"world.{name}", getattr(self, name), 0.02, 5.0, "m")
        for name in ("wheel_mass", "head_mass"):
            _in_range(f"world.{name}", getattr(self, name), 0.001, 50.0, "kg")
        _up_to("world.wheel_gain", self.wheel_gain, 1e4, "N m s/rad")
        _up_to("world.wheel_torque", self.wheel_torque, 1e4, "N m")
        _require(self.tilt_servo in TILT_SERVOS, "world.tilt_servo",
                 f"one of {', '.join(TILT_SERVOS)}", self.tilt_servo)
        _up_to("world.tilt_gain", self.tilt_gain, 1e4,
               "N m s/rad" if self.tilt_servo == "velocity" else "N m/rad")
        _up_to("world.tilt_torque", self.tilt_torque, 1e4, "N m")
        for name in ("wheel_armature", "tilt_armature"):
            _in_range(f"world.{name}", getattr(self, name), 0.0, 10.0, "kg m^2")
        _in_range("world.friction", self.friction, 0.01, 5.0)
        _in_range("world.timestep", self.timestep, 1e-4, 0.02, "s")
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
