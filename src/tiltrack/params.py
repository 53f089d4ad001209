"""Frozen parameter dataclasses, validated on construction.

Every field is in SI units (m, s, rad) or pixels. A value out of its range raises
`ParameterError` with a one-line message that names the field (``section.key``) and the allowed
range. Defaults for what the paper leaves open are those of the design notes, sec. 2.
"""

import math
from dataclasses import dataclass, field

from tiltrack.model.projection import camera_coordinates, features_from_camera, pixel_from_features

__all__ = [
    "Camera",
    "Controller",
    "ParameterError",
    "Robot",
    "Scenario",
    "Simulation",
    "Target",
]

MOTIONS = ("static", "constant_velocity", "diff_drive", "waypoints")
HOLDS = ("zoh", "continuous")
MAX_STEPS = 20_000_000


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type or out of its range; the message names it."""


def _require(ok: bool, name: str, allowed: str, value: object) -> None:
    if not ok:
        raise ParameterError(f"{name}: must be {allowed} (got {value!r})")


def _finite(name: str, value: float) -> None:
    _require(isinstance(value, int | float) and math.isfinite(value), name, "a finite number",
             value)


def _positive(name: str, value: float) -> None:
    _finite(name, value)
    _require(value > 0, name, "> 0", value)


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
        _positive("camera.fx", self.fx)
        _positive("camera.fy", self.fy)
        for name in ("image_width", "image_height"):
            value = getattr(self, name)
            _require(isinstance(value, int) and 1 <= value <= 100_000, f"camera.{name}",
                     "an integer in [1, 100000]", value)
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
        _positive("robot.wheel_base", self.wheel_base)
        for name in ("z", "x", "theta"):
            _finite(f"robot.{name}", getattr(self, name))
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
    waypoints : tuple of (z, x) pairs
        Points visited after the start (waypoints).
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
    waypoints: tuple[tuple[float, float], ...] = ()
    speed: float = 0.1
    loop: bool = False

    def __post_init__(self) -> None:
        _positive("target.width", self.width)
        _require(self.motion in MOTIONS, "target.motion", f"one of {', '.join(MOTIONS)}",
                 self.motion)
        for name in ("z", "x", "y", "heading", "wheel_right", "wheel_left"):
            _finite(f"target.{name}", getattr(self, name))
        _positive("target.wheel_base", self.wheel_base)
        _require(len(self.velocity) == 3, "target.velocity", "3 numbers [vx, vy, vz]",
                 self.velocity)
        for i, v in enumerate(self.velocity):
            _finite(f"target.velocity[{i}]", v)
        for i, point in enumerate(self.waypoints):
            _require(len(point) == 2, f"target.waypoints[{i}]", "a pair [z, x]", point)
            for v in point:
                _finite(f"target.waypoints[{i}]", v)
        if self.motion == "waypoints":
            _require(len(self.waypoints) >= 1, "target.waypoints", "at least one [z, x] pair",
                     self.waypoints)
            _positive("target.speed", self.speed)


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
        SI [px] below which the law is not trusted and the robot stops (eq. 11).
    """

    rho: tuple[float, float, float] = (1 / 16, 1 / 8, 1 / 16)
    beta: tuple[float, float, float] = (5.0, 6.0, 4.0)
    desired: tuple[float, float, float] = (0.0, 0.0, 35.0)
    min_si: float = 1.0

    def __post_init__(self) -> None:
        for name in ("rho", "beta", "desired"):
            value = getattr(self, name)
            _require(len(value) == 3, f"controller.{name}", "3 numbers", value)
        for i in range(3):
            _positive(f"controller.rho[{i}]", self.rho[i])
            _positive(f"controller.beta[{i}]", self.beta[i])
            _finite(f"controller.desired[{i}]", self.desired[i])
        _require(self.desired[2] > 0, "controller.desired[2]", "> 0 (the desired width d_x, px)",
                 self.desired[2])
        _finite("controller.min_si", self.min_si)
        _require(self.min_si >= 0, "controller.min_si", ">= 0 px", self.min_si)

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
    """

    control_rate: float = 30.0
    duration: float = 120.0
    hold: str = "zoh"
    substeps: int = 10

    def __post_init__(self) -> None:
        _positive("simulation.control_rate", self.control_rate)
        _require(self.control_rate <= 100_000, "simulation.control_rate", "<= 100000 Hz",
                 self.control_rate)
        _positive("simulation.duration", self.duration)
        _require(self.hold in HOLDS, "simulation.hold", f"one of {', '.join(HOLDS)}", self.hold)
        _require(isinstance(self.substeps, int) and 1 <= self.substeps <= 10_000,
                 "simulation.substeps", "an integer in [1, 10000]", self.substeps)
        _require(self.n_steps <= MAX_STEPS, "simulation.duration",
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
class Scenario:
    """A whole experiment: camera, robot, target, controller and simulation settings.

    Construction checks that the target starts in front of the camera and inside the image.
    """

    name: str = "custom"
    description: str = ""
    camera: Camera = field(default_factory=Camera)
    robot: Robot = field(default_factory=Robot)
    target: Target = field(default_factory=Target)
    controller: Controller = field(default_factory=Controller)
    simulation: Simulation = field(default_factory=Simulation)

    def __post_init__(self) -> None:
        self._check_initial_view()
        cam, ctl = self.camera, self.controller
        lo, hi = cam.x_range()
        _require(lo <= ctl.desired[0] <= hi, "controller.desired[0]",
                 f"in [{lo:g}, {hi:g}] px (inside the image)", ctl.desired[0])
        lo, hi = cam.y_range()
        _require(lo <= ctl.desired[1] <= hi, "controller.desired[1]",
                 f"in [{lo:g}, {hi:g}] px (inside the image)", ctl.desired[1])

    def _check_initial_view(self) -> None:
        """The target must start in front of the camera (eq. 2) and inside the image."""
        cam, rob, tgt = self.camera, self.robot, self.target
        x_c, y_c, z_c = camera_coordinates(rob.z, rob.x, rob.theta, rob.tilt, tgt.x, tgt.y, tgt.z,
                                           cam.dy)
        if not z_c > 0.05:
            raise ParameterError(
                f"target: starts behind or at the camera (depth z_c = {float(z_c):.3g} m; must be "
                "> 0.05 m): check target.z, target.x and robot.z, robot.x, robot.theta")
        x_i, y_i, _ = features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, tgt.width)
        u, v = pixel_from_features(x_i, y_i, cam.cx, cam.cy)
        if not (0 <= u <= cam.image_width and 0 <= v <= cam.image_height):
            raise ParameterError(
                f"target: starts outside the image (pixel ({float(u):.1f}, {float(v):.1f}); must "
                f"be in [0, {cam.image_width}] x [0, {cam.image_height}]): check target.z, "
                "target.x, target.y and the robot's initial pose and tilt")
