"""`tiltrack ros controller`: the compiled controller step (`tiltrack.control.controller`) as a
ROS 2 node.

Topics (relative names, so a namespace or a remapping points it at a robot):

=====================  ====================================  ==================================
topic                  type                                  use
=====================  ====================================  ==================================
``target/roi``         sensor_msgs/RegionOfInterest (in)     the target's box; empty = no target
``target/box``         geometry_msgs/PolygonStamped (in)     the box, stamped (stamped_boxes)
``camera/image_raw``   sensor_msgs/Image (in, --detector)    frames for a built-in detector
``odom``               nav_msgs/Odometry (in)                the robot's pose (REP 103)
``joint_states``       sensor_msgs/JointState (in)           the tilt joint's angle phi (or
                                                             tilt_estimate: commands)
``camera_info``        sensor_msgs/CameraInfo (in)           the camera's intrinsics, when sent
``cmd_vel``            geometry_msgs/Twist (out)             linear.x = v, angular.z = w (or
                                                             TwistStamped: cmd_vel_stamped)
``tilt/velocity``      std_msgs/Float64 (out)                the tilt rate w_t [rad/s], or:
``tilt/position``      std_msgs/Float64 (out)                its set point (tilt_command)
(tilt_command_topic)   std_msgs/Float64MultiArray (out)      either, for ros2_control
``/diagnostics``       diagnostic_msgs/DiagnosticArray (out) mode, SI, image errors, noise, watchdog
=====================  ====================================  ==================================

One control step runs per box (or frame) received. A frame (or a stamped box) is stepped with
the odometry and tilt at its capture stamp: when the newest odometry or joint state is older
than the capture, the step waits for one at or after it (and for the camera info of the frame,
where a camera sends one with each frame), for at most `sync_timeout` in ROS time and in wall
time; past that it predicts them to the stamp and counts the step as extrapolated. So which
odometry goes with which frame is a question of stamps, never of arrival order. A box with no
time stamp (`target/roi`) was captured `detection_latency` before it arrived. A watchdog on the
steady clock publishes zero commands when no detection (or no odometry) has arrived for
`watchdog_timeout` seconds, and says why in the log and the diagnostics. Every parameter of
`tiltrack.control.settings` is a ROS parameter, validated on every change; a refused change
keeps the old value and gives the reason. The inputs are subscribed best effort, as a robot's
sensor drivers publish them, or reliable (`input_reliability`, read only after start).
"""

import math
import time
from collections import deque
from collections.abc import Collection
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PolygonStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from numpy.typing import NDArray
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, JointState, RegionOfInterest
from std_msgs.msg import Float64, Float64MultiArray

from tiltrack.control.controller import ControllerStepper
from tiltrack.control.modes import MODE_NAMES, MODE_TRACKING, STATUS_OK
from tiltrack.control.settings import (
    NODE_PARAMETERS,
    ROBOT_DEFAULT_LIMITS,
    ROS_PARAMETERS,
    START_ONLY_PARAMETERS,
    NodeSettings,
    apply_parameters,
    belief_scenario,
    limits_report,
    parameter_values,
    with_robot_defaults,
)
from tiltrack.geometry import interpolate_history, ros_from_paper
from tiltrack.params import ParameterError, Scenario
from tiltrack.ros.convert import (
    features_from_box,
    features_from_roi,
    frame_from_image,
    intrinsics_from_camera_info,
    pose_from_odometry,
    seconds_from_time,
    tilt_from_joint_state,
    time_from_seconds,
    twist_message,
    twist_stamped_message,
)

__all__ = ["ControllerNode", "input_qos"]


def input_qos(reliability: str) -> QoSProfile:
    """The input subscriptions' QoS.

    Parameters
    ----------
    reliability : str
        'best_effort': it matches both reliable publishers and the sensor-data ones cameras
        use, and lets a lost sample go; 'reliable': a reliable publisher resends what was lost,
        so that in lock step every step's inputs come however loaded the machine is
        (`tiltrack.control.settings.NodeSettings.input_reliability`).

    Returns
    -------
    QoSProfile
        Depth 10, at that reliability.
    """
    policy = {"best_effort": ReliabilityPolicy.BEST_EFFORT,
              "reliable": ReliabilityPolicy.RELIABLE}[reliability]
    return QoSProfile(depth=10, reliability=policy)


_HISTORY = 256  # odometry and joint samples kept for the capture-time lookup

_DESCRIPTIONS = {
    "rho": "scalar factors rho_i of the gains (eq. 12), > 0",
    "beta": "constants beta_i of the gains (eq. 12), > 0; errors decay at rho_i beta_i 1/s",
    "desired": "desired features (x_i, y_i, d_x) [px], inside the image, d_x > 0",
    "min_si": "SI [px] below which the law is never applied (eq. 11)",
    "integral": "integral action against a constant model mismatch",
    "integral_rate": "integral action's rate k_I [1/s]",
    "fx": "focal length f_x [px]", "fy": "focal length f_y [px]",
    "cx": "principal point c_x [px]", "cy": "principal point c_y [px]",
    "image_width": "image width [px]", "image_height": "image height [px]",
    "camera_dy": "head centre to camera, delta y [m] (eq. 2)",
    "target_width": "target width W [m]",
    "supervisor_enabled": "switch to the PID fallback near det B_i = 0",
    "si_threshold": "SI [px] below which the fallback takes over",
    "hysteresis": "SI above the threshold [px] at which the law takes back over",
    "loss_timeout": "seconds without an accepted detection before the target counts as lost",
    "wheel_base": "distance D between the drive wheels [m]",
    "watchdog_timeout": "wall-clock seconds without a detection before zero commands",
    "detection_latency": "seconds from a frame's capture to its box's arrival",
    "control_rate": "expected box rate [Hz] (the first step's period)",
    "tilt_joint": "the tilt joint's name in joint_states",
    "tilt_command": "the tilt's output: velocity (tilt/velocity), position (tilt/position, "
                    "the measured tilt moved by w_t over the period, within the joint "
                    "limits) or ros2_control (Float64MultiArray on tilt_command_topic)",
    "tilt_command_topic": "the ros2_control output's topic",
    "tilt_command_interface": "what the ros2_control output sends: velocity or position",
    "tilt_estimate": "where the tilt comes from: joint_states, or commands (the node's own "
                     "tilt commands integrated, for a servo that reports no position)",
    "cmd_vel_stamped": "cmd_vel as geometry_msgs/TwistStamped (Jazzy's diff_drive_controller)",
    "sync_timeout": "longest wait [s] for the odometry and tilt at a frame's capture stamp",
    "stamped_boxes": "boxes from target/box (PolygonStamped, stamped at capture), not "
                     "target/roi",
    "input_reliability": "the inputs' QoS reliability: best_effort or reliable (read only)",
} | {  # a robot's safe start, where nothing gives a limit
    name: f"{text}; default {ROBOT_DEFAULT_LIMITS[name]:g}" for name, text in {
        "tilt_min": "lower tilt end stop [rad]", "tilt_max": "upper tilt end stop [rad]",
        "max_tilt_rate": "tilt rate limit on tilt/velocity [rad/s] (.inf: none)",
        "max_wheel_speed": "wheel rim speed limit on cmd_vel through wheel_base [m/s] "
                           "(.inf: none)",
        "max_wheel_accel": "wheel acceleration limit on cmd_vel [m/s^2] (.inf: none)",
    }.items()
}


class ControllerNode(Node):
    """The tracking controller on ROS 2 topics (see the module's table).

    Parameters
    ----------
    scenario : Scenario
        Gives the controller's defaults (`tiltrack.control.settings.belief_scenario`).
    detector : str, optional
        'blob', 'aruco' or 'face': detect in `camera/image_raw` instead of reading
        `target/roi` (needs the vision extra).
    settings : NodeSettings, optional
        The node's own defaults (the control rate defaults to the scenario's).
    node_name : str
    intrinsics : dict, optional
        fx, fy, cx, cy, image_width, image_height of a calibration file: over the parameters.
        A CameraInfo on `camera_info` replaces them when one arrives.
    limits_given : collection of str
        The command limits that `scenario`'s file gave (`tiltrack.control.settings.limits_given`).
        Those that neither it nor a ROS parameter gives are
        `tiltrack.control.settings.ROBOT_DEFAULT_LIMITS`; the limits are logged at start, and
        a warning names any asked to be none (``inf``).
    recorder : NodeRecorder, optional
        Records every message received and sent (`tiltrack.ros.record`; `--record`).
    **node_kwargs
        Passed to `rclpy.node.Node` (parameter overrides, a context, ...).
    """

    def __init__(self, scenario: Scenario, detector: str | None = None,
                 settings: NodeSettings | None = None, node_name: str = "tiltrack_controller",
                 intrinsics: dict[str, float] | None = None,
                 limits_given: Collection[str] = (), recorder: Any = None,
                 **node_kwargs: Any) -> None:
        # Undeclared names reach the set-parameters callback, which refuses them with the
        # closest known name (rclpy's own refusal names none).
        super().__init__(node_name, allow_undeclared_parameters=True, **node_kwargs)
        defaults = settings or NodeSettings(control_rate=scenario.simulation.control_rate)
        builtin = set(self._parameters)  # rclpy's own: use_sim_time
        # Values given at start (--ros-args -p name:=value, --params-file) go through the same
        # checks, unknown names included. rclpy keeps them in _parameter_overrides only.
        overrides = {name: p.value for name, p in self._parameter_overrides.items()
                     if name not in builtin}
        given = {*limits_given, *overrides}
        belief = with_robot_defaults(belief_scenario(scenario), given)
        # Typed by our checks, not rclpy's: a wrong type is refused with the one-line reason.
        for name, value in parameter_values(belief, defaults).items():
            self.declare_parameter(name, value, ParameterDescriptor(
                name=name, description=_DESCRIPTIONS.get(name, ""), dynamic_typing=True,
                read_only=name in START_ONLY_PARAMETERS))
        self.belief, self.settings = apply_parameters(belief, defaults, overrides)
        line, unlimited = limits_report(self.belief, given)
        self.get_logger().info(line)
        if unlimited:
            self.get_logger().warning(unlimited)
        if intrinsics:  # a calibration file's, over the parameters
            self.belief, _ = apply_parameters(self.belief, self.settings, intrinsics)
            self.set_parameters([rclpy.parameter.Parameter(name, value=value)
                                 for name, value in intrinsics.items()])
            self.get_logger().info("intrinsics from the calibration: " + ", ".join(
                f"{k} {v:g}" for k, v in intrinsics.items()))
        self.controller = ControllerStepper(self.belief)
        self._input_qos = input_qos(self.settings.input_reliability)
        self.recorder = recorder  # (`tiltrack.ros.record.NodeRecorder`: --record)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._odom: deque[tuple[float, float, float, float]] = deque(maxlen=_HISTORY)
        self._tilt: deque[tuple[float, float]] = deque(maxlen=_HISTORY)
        self._odom_wall: float | None = None
        self._last_detection: float | None = None  # steady clock [s]
        self._t_last: float | None = None
        self._tripped: str | None = None
        self._missing_warned = False
        self.step_seconds: deque[float] = deque(maxlen=10_000)  # box arrival to commands sent
        self.step_cpu_seconds: deque[float] = deque(maxlen=10_000)  # the step's CPU time
        self.steps = 0
        self.extrapolated_steps = 0  # stepped past sync_timeout on predicted odometry or tilt
        self._extrapolated_reported = 0  # as the last diagnostics said
        self.last_output: np.void | None = None
        # A frame or stamped box waiting for the inputs at its capture: (the message or frame,
        # capture, arrival on the perf counter, arrival on the steady clock).
        self._pending: tuple[Any, float, float, float] | None = None
        self._info_stamp: float | None = None  # the newest camera info's stamp
        self._last_capture: float | None = None  # the newest stepped frame's capture

        self.cmd_pub = self._cmd_publisher()
        self.tilt_pub = self._tilt_publisher()
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._subscribe(Odometry, "odom", self._on_odom)
        self._tilt_rate = 0.0  # the tilt rate last commanded (tilt_estimate 'commands')
        if self.settings.tilt_estimate == "commands":
            # No joint to read: the tilt starts where the scenario puts it and moves as commanded.
            self._tilt.append((self.get_clock().now().nanoseconds * 1e-9, self.belief.robot.tilt))
        else:
            self._subscribe(JointState, "joint_states", self._on_joint_state)
        # The ROS convention: a camera's intrinsics come on camera_info, beside its frames.
        self._info_sub = self._subscribe(CameraInfo, "camera_info", self._on_camera_info)
        self._detector_kind = detector
        self._vision = scenario.vision
        self.detector = None
        self._box_sub: Any = None
        if detector is None:
            self._box_sub = self._box_subscription()
        else:
            from tiltrack.vision.detect import features_from_detection, make_detector

            self._features = features_from_detection
            cam = self.belief.camera
            self.detector = make_detector(detector, cam, scenario.vision)
            self._subscribe(Image, "camera/image_raw", self._on_image)
        boxes = "target/box" if self.settings.stamped_boxes else "target/roi"
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = min(0.05, self.settings.watchdog_timeout / 4)
        self._watchdog_timer = self.create_timer(period, self._watchdog, clock=self._steady)
        self.get_logger().info(
            f"tracking on {'camera/image_raw (' + detector + ')' if detector else boxes};"
            f" watchdog {self.settings.watchdog_timeout:g} s")

    # Parameters -------------------------------------------------------------------------

    def _on_set_parameters(self, parameters: list[rclpy.parameter.Parameter[Any]]
                           ) -> SetParametersResult:
        # rclpy's own parameters (use_sim_time) are its business; any other name is ours.
        changes = {p.name: p.value for p in parameters
                   if p.name in ROS_PARAMETERS or p.name in NODE_PARAMETERS
                   or not self.has_parameter(p.name)}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            belief, settings = apply_parameters(self.belief, self.settings, changes)
        except ParameterError as exc:
            self.get_logger().warning(f"parameter refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        tilt_output = ("tilt_command", "tilt_command_topic", "tilt_command_interface")
        rewire = any(getattr(settings, n) != getattr(self.settings, n) for n in tilt_output)
        new_cmd = settings.cmd_vel_stamped != self.settings.cmd_vel_stamped
        new_boxes = settings.stamped_boxes != self.settings.stamped_boxes
        stopping = settings.emergency_stop and not self.settings.emergency_stop
        self.belief, self.settings = belief, settings
        self.controller.set_scenario(belief)
        if stopping:  # zero at once, not at the next box
            self._publish(0.0, 0.0, 0.0)
            self._stopped_by_watchdog()
        if rewire:
            self.destroy_publisher(self.tilt_pub)
            self.tilt_pub = self._tilt_publisher()
        if new_cmd:
            self.destroy_publisher(self.cmd_pub)
            self.cmd_pub = self._cmd_publisher()
        if new_boxes and self._box_sub is not None:
            self.destroy_subscription(self._box_sub)
            self._box_sub = self._box_subscription()
        if "watchdog_timeout" in changes:
            self._watchdog_timer.cancel()
            self.destroy_timer(self._watchdog_timer)
            self._watchdog_timer = self.create_timer(min(0.05, settings.watchdog_timeout / 4),
                                                     self._watchdog, clock=self._steady)
        self.get_logger().info("parameters set: " + ", ".join(f"{k}={v}" for k, v in
                                                               changes.items()))
        return SetParametersResult(successful=True)

    # Inputs ------------------------------------------------------------------------------

    def _on_odom(self, msg: Odometry) -> None:
        t = seconds_from_time(msg.header.stamp)
        z, x, theta = pose_from_odometry(msg)
        if not all(math.isfinite(v) for v in (t, z, x, theta)):
            return
        if self._odom and t < self._odom[-1][0]:
            self._odom.clear()  # time went back (a restarted simulator): start over
        self._odom.append((t, z, x, theta))
        self._odom_wall = time.monotonic()
        self._step_pending()

    def _on_joint_state(self, msg: JointState) -> None:
        phi = tilt_from_joint_state(msg, self.settings.tilt_joint)
        if phi is None:
            return
        t = seconds_from_time(msg.header.stamp)
        if self._tilt and t < self._tilt[-1][0]:
            self._tilt.clear()
        self._tilt.append((t, phi))
        self._step_pending()

    def _on_camera_info(self, msg: CameraInfo) -> None:
        self._apply_camera_info(msg)
        stamp = seconds_from_time(msg.header.stamp)
        self._info_stamp = stamp if self._info_stamp is None else max(self._info_stamp, stamp)
        self._step_pending()

    def _apply_camera_info(self, msg: CameraInfo) -> None:
        intrinsics = intrinsics_from_camera_info(msg)
        if intrinsics is None:
            self.get_logger().warning("camera_info without a usable K: ignored",
                                      throttle_duration_sec=10.0)
            return
        cam = self.belief.camera
        if all(getattr(cam, k) == v for k, v in intrinsics.items()):
            return
        try:
            belief, _ = apply_parameters(self.belief, self.settings, intrinsics)
        except ParameterError as exc:
            self.get_logger().warning(f"camera_info refused: {exc}", throttle_duration_sec=10.0)
            return
        self.belief = belief
        self.controller.set_scenario(belief)
        if self._detector_kind is not None:  # the face's off-axis correction uses them
            from tiltrack.vision.detect import make_detector

            self.detector = make_detector(self._detector_kind, belief.camera, self._vision)
        self.get_logger().info("intrinsics from camera_info: " + ", ".join(
            f"{k} {v:g}" for k, v in intrinsics.items()))

    def _subscribe(self, kind: Any, topic: str, callback: Any) -> Any:
        """An input subscription at the inputs' QoS; with a recorder, each message is recorded
        as it arrives, before its callback."""
        if self.recorder is not None:
            recorder, clock, name = self.recorder, self.get_clock(), self.resolve_topic_name(topic)
            step = callback

            def callback(msg: Any) -> None:
                recorder.put(clock.now().nanoseconds, name, msg)
                step(msg)

        return self.create_subscription(kind, topic, callback, self._input_qos)

    def _send(self, publisher: Any, msg: Any) -> None:
        """Publish, and hand the message to the recorder (if any)."""
        publisher.publish(msg)
        if self.recorder is not None:
            self.recorder.put(self.get_clock().now().nanoseconds, publisher.topic_name, msg)

    def _box_subscription(self) -> Any:
        """Boxes from `target/box` (stamped) or `target/roi` (`stamped_boxes`)."""
        if self.settings.stamped_boxes:
            return self._subscribe(PolygonStamped, "target/box", self._on_box)
        return self._subscribe(RegionOfInterest, "target/roi", self._on_roi)

    def _on_roi(self, msg: RegionOfInterest) -> None:
        arrived = time.perf_counter()
        cam = self.belief.camera
        self._step(features_from_roi(msg, cam.cx, cam.cy), None, arrived)

    def _on_box(self, msg: PolygonStamped) -> None:
        # (Its features are taken at its step, in the intrinsics of the camera info it waits for.)
        self._stamped_input(msg, seconds_from_time(msg.header.stamp), time.perf_counter())

    def _on_image(self, msg: Image) -> None:
        arrived = time.perf_counter()
        try:
            frame = frame_from_image(msg)
        except ValueError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=5.0)
            return
        assert self.detector is not None
        self._stamped_input(frame, seconds_from_time(msg.header.stamp), arrived)

    def _detect(self, frame: Any) -> NDArray[np.float64] | None:
        """The features the detector finds in a frame, in the intrinsics of its step."""
        assert self.detector is not None
        found = self.detector.detect(frame)
        cam = self.belief.camera
        return None if found is None else np.array(self._features(found, cam.cx, cam.cy))

    # Stamps ------------------------------------------------------------------------------

    def _stamped_input(self, what: Any, capture: float, arrived: float) -> None:
        """A frame or a stamped box: stepped once the inputs at its capture are in."""
        if self._pending is not None:  # a newer one came while one waited: that one goes now
            self._step_pending(force=True)
        self._pending = (what, capture, arrived, time.monotonic())
        self._step_pending()

    def _inputs_in(self, capture: float) -> bool:
        """Whether the odometry, the tilt and the camera info at `capture` have come."""
        if not self._odom or self._odom[-1][0] < capture:
            return False
        if self.settings.tilt_estimate != "commands" and (not self._tilt or
                                                          self._tilt[-1][0] < capture):
            return False
        return not self._camera_info_expected(capture)

    def _camera_info_expected(self, capture: float) -> bool:
        """A frame's (or a stamped box's) camera info is waited for where a camera sends one
        with each frame: one is publishing, and none has come yet or the last came with the
        last frame."""
        if self._info_stamp is not None and self._info_stamp >= capture:
            return False
        follows = self._info_stamp is None or (self._last_capture is not None
                                               and self._info_stamp >= self._last_capture)
        # (The subscription's own name: remapped, `camera_info:=...`, the plain name counts
        # another topic's publishers, and every frame would wait for an info that never comes.)
        return follows and self.count_publishers(self._info_sub.topic_name) > 0

    def _step_pending(self, force: bool = False) -> None:
        """Step the waiting frame once its inputs are in, or past `sync_timeout` (or forced)
        on the inputs predicted to its capture."""
        if self._pending is None:
            return
        what, capture, arrived, since = self._pending
        ready = self._inputs_in(capture)
        if not ready and not force:
            limit = self.settings.sync_timeout
            now = self.get_clock().now().nanoseconds * 1e-9
            if time.monotonic() - since <= limit and now - capture <= limit:
                return
        self._pending = None
        if self.detector is None:
            cam = self.belief.camera
            features = features_from_box(what, cam.cx, cam.cy)
        else:
            features = self._detect(what)
        self._step(features, capture, arrived, extrapolate=not ready)


    # The step ----------------------------------------------------------------------------

    def _step(self, features: NDArray[np.float64] | None, capture: float | None,
              arrived: float, extrapolate: bool = False) -> None:
        cpu = time.thread_time()  # the step's own work, which a neighbour's load leaves alone
        if not self._odom or not self._tilt:
            if not self._missing_warned:
                missing = " and ".join(n for n, h in (("odom", self._odom),
                                                      ("joint_states", self._tilt)) if not h)
                self.get_logger().warning(f"box ignored: no {missing} yet")
                self._missing_warned = True
            return
        now = self.get_clock().now().nanoseconds * 1e-9
        # Now: the clock, or the newest stamp where the clock lags its messages (a simulator's
        # /clock delivered after them); a frame is never stepped before its capture.
        t = max(now, self._odom[-1][0], self._tilt[-1][0], -math.inf if capture is None
                else capture)
        if self.settings.tilt_estimate == "commands":
            self._integrate_tilt(t)
        nominal_dt = 1.0 / self.settings.control_rate
        dt = t - self._t_last if self._t_last is not None and t > self._t_last else nominal_dt
        if capture is None:
            capture = t - self.settings.detection_latency
        capture = min(capture, t)
        z, x, theta = interpolate_history(self._odom, capture, angle=2, extrapolate=extrapolate)
        (phi_cap,) = interpolate_history(self._tilt, capture, extrapolate=extrapolate)
        if extrapolate:
            self.extrapolated_steps += 1
        self._last_capture = capture
        valid = features is not None and bool(np.all(np.isfinite(features)))
        out = self.controller.step(t, dt, features, capture, (z, x, theta, phi_cap),
                                   self._odom[-1][1:], self._tilt[-1][1])
        self._t_last = t
        self.steps += 1
        self.last_output = out
        if valid:
            self._last_detection = time.monotonic()
        reason = self._watchdog_reason()
        if reason:
            self._stopped_by_watchdog()
        v, w, w_t = (0.0, 0.0, 0.0) if reason else (float(c) for c in out["command"])
        self._publish(v, w, w_t, dt)
        self.step_seconds.append(time.perf_counter() - arrived)
        self.step_cpu_seconds.append(time.thread_time() - cpu)
        self._publish_diagnostics(t, out, reason)

    def _integrate_tilt(self, t: float) -> None:
        """The tilt estimate at `t`: the last one moved by the tilt rate commanded since, within
        the end stops (tilt_estimate 'commands')."""
        t_last, phi = self._tilt[-1]
        if t > t_last:
            act = self.belief.actuators
            self._tilt.append((t, min(max(phi + self._tilt_rate * (t - t_last), act.tilt_min),
                                      act.tilt_max)))

    def _cmd_publisher(self) -> Any:
        """`cmd_vel`, a Twist or a TwistStamped (`cmd_vel_stamped`)."""
        kind = TwistStamped if self.settings.cmd_vel_stamped else Twist
        return self.create_publisher(kind, "cmd_vel", 10)

    def _tilt_publisher(self) -> Any:
        """The tilt's output, as `tilt_command` selects it (`NodeSettings`)."""
        settings = self.settings
        kind = Float64MultiArray if settings.tilt_command == "ros2_control" else Float64
        return self.create_publisher(kind, settings.tilt_topic, 10)

    def _tilt_position(self, w_t: float, dt: float) -> float:
        """The set point for this period: the measured tilt moved by w_t over it, within the
        joint's limits (a stop holds the joint where it is)."""
        act = self.belief.actuators
        now = self._tilt[-1][1] if self._tilt else 0.0
        return min(max(now + w_t * dt, act.tilt_min), act.tilt_max)

    def _publish(self, v: float, w: float, w_t: float, dt: float = 0.0) -> None:
        # The step never emits NaN (controller_step stops instead); this guards a future change.
        if not all(math.isfinite(c) for c in (v, w, w_t)):
            self.get_logger().error("non-finite command replaced by a stop")
            v = w = w_t = 0.0
        if self.settings.cmd_vel_stamped:
            now = self.get_clock().now().nanoseconds * 1e-9
            stamp = time_from_seconds(max(now, self._t_last or 0.0, 0.0))
            self._send(self.cmd_pub, twist_stamped_message(v, w, stamp))
        else:
            self._send(self.cmd_pub, twist_message(v, w))
        settings = self.settings
        self._tilt_rate = w_t if dt > 0 else 0.0  # (a stop's zeros hold the joint)
        value = self._tilt_position(w_t, dt) if settings.tilt_is_position else w_t
        if settings.tilt_command == "ros2_control":
            self._send(self.tilt_pub, Float64MultiArray(data=[value]))
        else:
            self._send(self.tilt_pub, Float64(data=value))

    # Watchdog and diagnostics ------------------------------------------------------------

    def _watchdog_reason(self) -> str | None:
        now, limit = time.monotonic(), self.settings.watchdog_timeout
        if self.settings.emergency_stop:
            return "emergency stop: emergency_stop is true"
        if self._last_detection is None:
            return "watchdog: no detection yet"
        if now - self._last_detection > limit:
            return (f"watchdog: no detection for {now - self._last_detection:.2f} s "
                    f"(watchdog_timeout {limit:g} s)")
        if self._odom_wall is None or now - self._odom_wall > limit:
            age = math.inf if self._odom_wall is None else now - self._odom_wall
            return f"watchdog: no odometry for {age:.2f} s (watchdog_timeout {limit:g} s)"
        return None

    def _watchdog(self) -> None:
        self._step_pending()  # (a frame whose inputs never came is stepped past its bound)
        reason = self._watchdog_reason()
        if reason is None:
            if self._tripped is not None:
                self.get_logger().info("watchdog: inputs back, tracking resumes")
            self._tripped = None
            return
        self._publish(0.0, 0.0, 0.0)
        self._stopped_by_watchdog()
        if self._tripped is None:
            self.get_logger().warning(f"{reason}: robot stopped")
            now = self.get_clock().now().nanoseconds * 1e-9
            self._publish_diagnostics(now, self.last_output, reason)
        self._tripped = reason

    def _stopped_by_watchdog(self) -> None:
        # The robot got zeros: the acceleration limit starts from them when tracking resumes.
        self.controller.reset_command()

    def _publish_diagnostics(self, t: float, out: np.void | None, reason: str | None) -> None:
        """One status per concern, as a robot's diagnostic aggregator reads them: tracking
        (the mode and the law), inputs (boxes, odometry, tilt, their stamps, the watchdog) and
        limits (the command limits in force), under one hardware_id, the node's full name."""
        hardware = self.get_fully_qualified_name()
        concerns = {"tracking": self._tracking_status(out, reason),
                    "inputs": self._inputs_status(reason), "limits": self._limits_status()}
        msg = DiagnosticArray(status=[
            DiagnosticStatus(name=f"{self.get_name()}: {name}", hardware_id=hardware,
                             level=level, message=message,
                             values=[KeyValue(key=k, value=v) for k, v in values.items()])
            for name, (level, message, values) in concerns.items()])
        msg.header.stamp = time_from_seconds(max(t, 0.0))
        self._send(self.diag_pub, msg)

    def _tracking_status(self, out: np.void | None, reason: str | None
                         ) -> tuple[bytes, str, dict[str, str]]:
        """OK while tracking; WARN in the fallback, coasting, lost or searching; ERROR when the
        law was refused or the robot is held stopped; STALE before the first step."""
        values: dict[str, str] = {"steps": str(self.steps)}
        if out is None:
            level, message = DiagnosticStatus.STALE, "waiting for inputs"
        else:
            mode = int(out["mode"])
            errors = np.asarray(self.belief.controller.desired) - out["features"]
            velocity = ros_from_paper(out["velocity"])
            values.update({
                "mode": MODE_NAMES[mode], "stopped": str(int(out["status"]) != STATUS_OK),
                "si_px": f"{out['si']:.6g}", "det_b": f"{out['det_b']:.6g}",
                "x_e_px": f"{errors[0]:.6g}", "y_e_px": f"{errors[1]:.6g}",
                "d_e_px": f"{errors[2]:.6g}",
                # The command as published, to the last bit (repr reads back the same float).
                "v": repr(float(out["command"][0])), "w": repr(float(out["command"][1])),
                "w_t": repr(float(out["command"][2])),
                "target_velocity_x": f"{velocity[0]:.6g}",
                "target_velocity_y": f"{velocity[1]:.6g}",
                "target_velocity_z": f"{velocity[2]:.6g}",
                "noise_px": f"{out['noise_px']:.6g}",  # the detector noise the filter assumes
            })
            if self.step_seconds:
                values["step_ms"] = f"{1e3 * self.step_seconds[-1]:.3f}"
                values["step_cpu_ms"] = f"{1e3 * self.step_cpu_seconds[-1]:.4f}"
            level = DiagnosticStatus.OK if mode == MODE_TRACKING else DiagnosticStatus.WARN
            message = MODE_NAMES[mode]
            if int(out["status"]) != STATUS_OK:
                level, message = DiagnosticStatus.ERROR, "the law was refused: stopped"
        if reason is not None:
            level, message = DiagnosticStatus.ERROR, reason
        values["watchdog"] = reason or "ok"
        return level, message, values

    def _inputs_status(self, reason: str | None) -> tuple[bytes, str, dict[str, str]]:
        """OK while the inputs come; WARN after a step on extrapolated odometry or tilt;
        ERROR while the watchdog holds the robot for want of them; STALE before any came."""
        now = time.monotonic()

        def age(since: float | None) -> str:
            return "never" if since is None else f"{now - since:.3f}"

        newest = {"odom": self._odom[-1][0] if self._odom else None,
                  "tilt": self._tilt[-1][0] if self._tilt else None}
        values = {"detection_age_s": age(self._last_detection), "odom_age_s": age(self._odom_wall),
                  "extrapolated_steps": str(self.extrapolated_steps),
                  "newest_odom_stamp": "none" if newest["odom"] is None else f"{newest['odom']:.9f}",
                  "newest_tilt_stamp": "none" if newest["tilt"] is None else f"{newest['tilt']:.9f}",
                  "last_capture_stamp": "none" if self._last_capture is None
                  else f"{self._last_capture:.9f}"}
        extrapolated = self.extrapolated_steps > self._extrapolated_reported
        self._extrapolated_reported = self.extrapolated_steps
        if reason is not None and not reason.startswith("emergency stop"):
            return DiagnosticStatus.ERROR, reason, values
        if self._odom_wall is None and self._last_detection is None:
            return DiagnosticStatus.STALE, "no inputs yet", values
        if extrapolated:
            return (DiagnosticStatus.WARN, "stepped on odometry or tilt predicted to the "
                    f"capture (sync_timeout {self.settings.sync_timeout:g} s)", values)
        return DiagnosticStatus.OK, "inputs in", values

    def _limits_status(self) -> tuple[bytes, str, dict[str, str]]:
        """OK with every command limit finite; WARN when one is lifted (inf, as asked)."""
        limits = self.belief.nominal.resolve_limits(self.belief.actuators)
        values = {name: f"{value:g}" for name, value in limits.items()}
        if self.settings.emergency_stop:
            return DiagnosticStatus.WARN, "emergency stop: commands held at zero", values
        lifted = [name for name, value in limits.items() if math.isinf(value)]
        if lifted:
            return DiagnosticStatus.WARN, "no limit on " + ", ".join(lifted), values
        return DiagnosticStatus.OK, "limits in force", values
