"""`tiltrack ros sim SCENARIO`: a scenario's world as a ROS 2 node, driven by `cmd_vel`.

The world is the simulator's own loop (`tiltrack.sim.loop.run_loop`), with the controller
replaced by DDS: each control period the node publishes what a robot with a camera and a
detector would, then applies the last commands it received.

=====================  ====================================  ==================================
topic                  type                                  content
=====================  ====================================  ==================================
``/clock``             rosgraph_msgs/Clock (out)             simulated time
``target/roi``         sensor_msgs/RegionOfInterest (out)    the detected box, whole pixels;
                                                             empty when there is none
``camera_info``        sensor_msgs/CameraInfo (out, --image) its intrinsics (the truth)
``camera/image_raw``   sensor_msgs/Image (out, --image)      the rendered frame (bgr8)
``odom``               nav_msgs/Odometry (out)               wheel odometry, odom -> base_link
``joint_states``       sensor_msgs/JointState (out)          the tilt joint (phi, w_t)
``target/box``         geometry_msgs/PolygonStamped (out)    the same box's corners, stamped
                                                             at its frame's capture
``cmd_vel``            geometry_msgs/Twist (in)              (v, w) applied to the wheels
                                                             (TwistStamped: cmd_vel_stamped)
``tilt/velocity``      std_msgs/Float64 (in)                 w_t applied to the tilt joint (or,
                                                             with --tilt-command, tilt/position
                                                             or a Float64MultiArray)
=====================  ====================================  ==================================

Like a robot's base (ros2_control's diff_drive_controller), the node stops the wheels and the
tilt when no `cmd_vel` has come for its ROS parameter `cmd_timeout` (0.5 s of ROS time): a
controller that dies or hangs leaves a stopped robot. Its ROS parameter `cmd_vel_stamped` takes
`cmd_vel` as geometry_msgs/TwistStamped, as ROS 2 Jazzy's diff_drive_controller does.

Boxes are whole pixels, so the node simulates with `sensing.whole_pixel_box` on; a scenario's
sensing faults (noise, drops, latency, occlusions) and actuators apply as in `tiltrack run`.
It runs `rate_factor` times faster than real time, or in lock step: each period it waits for
the controller's answer before going on: diagnostics that count one more step, and the
cmd_vel and tilt/velocity they say that step published. Either way it counts the answers
missed: not in within `answer_timeout` in lock step, not in by the period's end in real time.
"""

import dataclasses
import math
import time
from array import array
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from numpy.typing import NDArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState, RegionOfInterest
from std_msgs.msg import Float64, Float64MultiArray

from tiltrack.control.controller import STEP_OUTPUT
from tiltrack.control.modes import MODE_NAMES
from tiltrack.control.settings import BASE_PARAMETERS, TILT_JOINT, NodeSettings, base_settings
from tiltrack.params import ParameterError, Scenario
from tiltrack.ros.convert import (
    box_message,
    camera_info_message,
    command_from_twist,
    image_message,
    joint_state_message,
    odometry_message,
    roi_message,
    seconds_from_time,
    time_from_seconds,
)
from tiltrack.sim.loop import Delivery, run_loop
from tiltrack.sim.result import RunInterrupted, SimulationResult

__all__ = ["SimulatorNode", "ros_world"]


def ros_world(scenario: Scenario) -> Scenario:
    """The scenario as the simulator node runs it: boxes in whole pixels.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    Scenario
    """
    return dataclasses.replace(scenario, sensing=dataclasses.replace(scenario.sensing,
                                                                     whole_pixel_box=True))


class SimulatorNode(Node):
    """A scenario's world on ROS 2 topics (see the module's table).

    Parameters
    ----------
    scenario : Scenario
        The world; `ros_world` is applied.
    rate_factor : float
        Simulated seconds per wall-clock second, in (0, 1000] (1: real time).
    lockstep : bool
        Wait for the controller's answer to each period instead of the clock.
    publish_image : bool
        Render and publish frames (needs a [vision] detector for the target's look and the
        vision extra).
    answer_timeout : float
        In lock step, wall seconds to wait for an answer before going on with the last
        command.
    tilt_joint : str
        The tilt joint's name in `joint_states`.
    tilt : NodeSettings, optional
        How the controller commands the tilt (its `tilt_command` fields); the default's
        velocity on `tilt/velocity` without.
    frame_sink : callable, optional
        Also given each rendered frame (`tiltrack.vision.camera.FrameInfo`): a recording's
        `tiltrack.recording.run.FrameRecorder`.
    node_name : str
    **node_kwargs
        Passed to `rclpy.node.Node`.
    """

    def __init__(self, scenario: Scenario, rate_factor: float = 1.0, lockstep: bool = False,
                 publish_image: bool = False, answer_timeout: float = 2.0,
                 tilt_joint: str = TILT_JOINT, tilt: NodeSettings | None = None,
                 frame_sink: Callable[[Any], None] | None = None,
                 node_name: str = "tiltrack_sim", **node_kwargs: Any) -> None:
        if not (math.isfinite(rate_factor) and 0 < rate_factor <= 1000):
            raise ParameterError(f"--rate-factor: must be in (0, 1000] (got {rate_factor})")
        if publish_image and scenario.vision.detector == "none":
            raise ParameterError("--image: needs a detector's target to draw (--vision "
                                 "blob|aruco|face or a [vision] section)")
        super().__init__(node_name, **node_kwargs)
        # Its own parameters, given at start (--ros-args -p cmd_timeout:=1.0), checked as the
        # controller's are; declared so that `ros2 param get` shows them.
        self.base = base_settings({name: p.value for name, p in
                                   self._parameter_overrides.items()})
        for name in BASE_PARAMETERS:
            self.declare_parameter(name, getattr(self.base, name))
        self.scenario = ros_world(scenario)
        self.rate_factor, self.lockstep = rate_factor, lockstep
        self.publish_image, self.answer_timeout = publish_image, answer_timeout
        self.tilt_joint, self.frame_sink = tilt_joint, frame_sink
        # Boxes in the detector's pixels: the controller's principal point and focal lengths.
        cam = self.scenario.camera
        nom = self.scenario.nominal.resolve(cam, self.scenario.robot, self.scenario.target)
        self._box_camera = (nom["cx"], nom["cy"], nom["fx"], nom["fy"], cam.image_width,
                            cam.image_height)
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.roi_pub = self.create_publisher(RegionOfInterest, "target/roi", 10)
        self.box_pub = self.create_publisher(PolygonStamped, "target/box", 10)
        self.odom_pub = self.create_publisher(Odometry, "odom", 10)
        self.joint_pub = self.create_publisher(JointState, "joint_states", 10)
        self.image_pub = self.create_publisher(Image, "camera/image_raw", 2) \
            if publish_image else None
        # Beside the frames, the camera's intrinsics (its truth: what a calibration finds).
        self.info_pub = self.create_publisher(CameraInfo, "camera_info", 10) \
            if publish_image else None
        self.twist_sub = self.create_subscription(
            TwistStamped if self.base.cmd_vel_stamped else Twist, "cmd_vel",
            (lambda m: self._on_twist(m.twist)) if self.base.cmd_vel_stamped else self._on_twist,
            10)
        self._cmd_time: float | None = None  # ROS time of the last cmd_vel [s]
        self.base_timeouts = 0  # steps the base stopped for want of cmd_vel
        # The tilt as the controller commands it (its `tilt_command` settings): a position
        # set point moves the joint to it over the period.
        tilt = tilt or NodeSettings()
        as_position = tilt.tilt_is_position
        if tilt.tilt_command == "ros2_control":
            self.create_subscription(
                Float64MultiArray, tilt.tilt_topic,
                lambda m: self._on_tilt_value(m.data[0] if len(m.data) == 1 else math.nan,
                                              as_position), 10)
        else:
            self.create_subscription(Float64, tilt.tilt_topic,
                                     lambda m: self._on_tilt_value(m.data, as_position), 10)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.executor_ = SingleThreadedExecutor(context=self.context)
        self.executor_.add_node(self)
        self.command = np.zeros(3)
        self._tilt_now = self.scenario.robot.tilt
        self._period = self.scenario.simulation.dt
        self._stamped: float | None = None  # the last step's time stamp [s]
        self.mode = 0
        self.si = math.nan
        self.controller_steps = 0  # the controller's step count in its newest diagnostics
        self._answer = np.zeros(3)  # the command that step published, as its diagnostics say
        self.missed_answers = 0
        self.first_missed_answer: float | None = None  # the time of the first step missed [s]
        # Each answered step's time and the controller's latency and CPU time for it, as its
        # diagnostics say (compact arrays: a soak keeps hours of them).
        self._answer_t = array("d")
        self._answer_ms = array("d")
        self._answer_cpu_ms = array("d")
        self.extrapolated_steps = 0  # the controller's count, from its inputs status
        self._wall0: float | None = None
        self._frame: Any = None

    # Subscriptions -----------------------------------------------------------------------

    def _on_twist(self, msg: Twist) -> None:
        v, w = command_from_twist(msg)
        if math.isfinite(v) and math.isfinite(w):
            self.command[0], self.command[1] = v, w
            self._cmd_time = self._stamped

    def _on_tilt_value(self, value: float, position: bool) -> None:
        if not math.isfinite(value):
            return
        if not position:
            self.command[2] = float(value)
            return
        # A servo reaches its set point over the period: the rate from the tilt now, over the
        # period as the controller sees it (between the time stamps, whole nanoseconds).
        self.command[2] = (float(value) - self._tilt_now) / self._period

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(": inputs"):
                for kv in status.values:
                    if kv.key == "extrapolated_steps" and kv.value.isdigit():
                        self.extrapolated_steps = int(kv.value)
            if not status.name.endswith(": tracking"):
                continue
            values = {kv.key: kv.value for kv in status.values}
            if values.get("mode") in MODE_NAMES:
                self.mode = MODE_NAMES.index(values["mode"])
            try:
                self.si = float(values.get("si_px", "nan"))
            except ValueError:
                self.si = math.nan
            try:
                steps = int(values.get("steps", "0"))
                # What that step published: its command, or zeros when the watchdog held it.
                held = values.get("watchdog", "ok") != "ok"
                command = np.zeros(3) if held else np.array(
                    [float(values[k]) for k in ("v", "w", "w_t")])
            except (KeyError, ValueError):
                continue
            if steps > self.controller_steps:
                self.controller_steps, self._answer = steps, command
                self._answer_t.append(self._stamped if self._stamped is not None else math.nan)
                for name, kept in (("step_ms", self._answer_ms),
                                   ("step_cpu_ms", self._answer_cpu_ms)):
                    try:
                        kept.append(float(values.get(name, "nan")))
                    except ValueError:
                        kept.append(math.nan)

    # The loop's controller ---------------------------------------------------------------

    def _spin_until(self, done: Any, wall_deadline: float) -> bool:
        while not done():
            left = wall_deadline - time.monotonic()
            if left <= 0:
                return False
            self.executor_.spin_once(timeout_sec=min(left, 0.01))
        return True

    def _keep_frame(self, info: Any) -> None:
        # Rendered before the step; published in it, after the odometry of its time.
        self._frame = info
        if self.frame_sink is not None:
            self.frame_sink(info)

    def step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
             tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]) -> NDArray[np.void]:
        """Publish the period's measurements and return the commands that came back.

        Parameters
        ----------
        t, dt : float
            Time and control period [s].
        delivery : Delivery
            The box that reaches the controller now (after the scenario's latency).
        odometry : ndarray, shape (1, 3)
            Wheel odometry (z, x, theta).
        tilt : ndarray, shape (1,)
            The tilt joint [rad].
        true_velocity : ndarray
            Unused: a controller on DDS does not get the truth.

        Returns
        -------
        ndarray of STEP_OUTPUT, shape (1,)
            The commands received; mode and SI from the controller's diagnostics.
        """
        if self._wall0 is None:
            self._wall0 = time.monotonic()
        if not self.lockstep:
            self._spin_until(lambda: False, self._wall0 + t / self.rate_factor)
        stamp = time_from_seconds(t)
        now = seconds_from_time(stamp)
        if self._stamped is not None and now > self._stamped:
            self._period = now - self._stamped
        self._stamped = now
        if self._cmd_time is not None and now - self._cmd_time > self.base.cmd_timeout:
            # The base's own timeout: no cmd_vel for cmd_timeout, the robot stops.
            if self.command.any():
                self.get_logger().warning(
                    f"no cmd_vel for {now - self._cmd_time:.3f} s (cmd_timeout "
                    f"{self.base.cmd_timeout:g} s): wheels and tilt stopped")
            self.command[:] = 0.0
            self.base_timeouts += 1
        self.clock_pub.publish(Clock(clock=stamp))
        z, x, theta = (float(v) for v in odometry[0])
        self.odom_pub.publish(odometry_message(z, x, theta, self.command[0], self.command[1],
                                               stamp))
        self._tilt_now = float(tilt[0])
        self.joint_pub.publish(joint_state_message(self.tilt_joint, float(tilt[0]),
                                                   float(self.command[2]), stamp))
        if self.image_pub is not None and self._frame is not None:
            frame_stamp = time_from_seconds(self._frame.t)
            self._publish_camera_info(frame_stamp)
            self.image_pub.publish(image_message(self._frame.frame, frame_stamp))
            self._frame = None
        features = delivery.features[0] if bool(delivery.valid[0]) else None
        box = roi_message(features, *self._box_camera)
        self.box_pub.publish(box_message(box, time_from_seconds(float(delivery.capture_time[0]))))
        self.roi_pub.publish(box)
        # The answer: diagnostics that count one more step, and the cmd_vel and tilt/velocity
        # they say that step published (three topics arrive in any order, and a watchdog's
        # zeros from before the step are no answer). In lock step it is waited for; in real
        # time the period ends when it ends, and an answer not in by then is missed (the
        # step goes on with the commands that were).
        steps = self.controller_steps
        if not self._spin_until(lambda: self.controller_steps > steps and np.allclose(
                self.command, self._answer, rtol=1e-8, atol=1e-12),
                                time.monotonic() + self.answer_timeout if self.lockstep
                                else self._wall0 + (t + dt) / self.rate_factor):
            self.missed_answers += 1
            if self.first_missed_answer is None:
                self.first_missed_answer = t
        if not self.lockstep:
            self._spin_until(lambda: False, self._wall0 + (t + dt) / self.rate_factor)
        out = np.zeros(1, STEP_OUTPUT)
        out["command"], out["mode"], out["si"] = self.command, self.mode, self.si
        out["features"], out["det_b"], out["velocity"] = np.nan, np.nan, np.nan
        out["accepted"] = bool(delivery.valid[0])
        return out

    def wait_for_controller(self, timeout: float) -> bool:
        """Spin until a controller listens to the boxes (or frames) and publishes `cmd_vel`.

        Parameters
        ----------
        timeout : float
            Wall seconds.

        Returns
        -------
        bool
            Whether one was found in time.
        """
        inputs = [self.image_pub] if self.image_pub is not None else [self.roi_pub,
                                                                       self.box_pub]
        found = self._spin_until(lambda: any(p.get_subscription_count() > 0 for p in inputs)
                                 and self.twist_sub.get_publisher_count() > 0,
                                 time.monotonic() + timeout)
        if found and self.info_pub is not None:
            # The intrinsics before the first frame, so that its step already uses them.
            info = self.info_pub
            self._spin_until(lambda: info.get_subscription_count() > 0,
                             time.monotonic() + timeout)
            self._publish_camera_info(time_from_seconds(0.0))
            self._spin_until(lambda: False, time.monotonic() + 0.2)
        return found

    def _publish_camera_info(self, stamp: Any) -> None:
        if self.info_pub is not None:
            cam = self.scenario.camera
            self.info_pub.publish(camera_info_message(cam.fx, cam.fy, cam.cx, cam.cy,
                                                      cam.image_width, cam.image_height, stamp))

    def answer_times(self) -> NDArray[np.float64]:
        """The time of each step the controller answered [s]."""
        return np.frombuffer(self._answer_t, dtype=np.float64).copy()

    def answer_latencies_ms(self) -> NDArray[np.float64]:
        """The controller's step latency for each answered step [ms] (NaN: not said)."""
        return np.frombuffer(self._answer_ms, dtype=np.float64).copy()

    def answer_cpu_ms(self) -> NDArray[np.float64]:
        """The CPU time of the controller's step for each answered step [ms] (NaN: not said)."""
        return np.frombuffer(self._answer_cpu_ms, dtype=np.float64).copy()

    def run(self, progress: Callable[[int], None] | None = None,
            record_stride: int = 1) -> SimulationResult:
        """Simulate the whole scenario over DDS.

        Parameters
        ----------
        progress : callable, optional
            Called with the steps done (see `tiltrack.sim.loop.run_loop`).
        record_stride : int
            Keep every `record_stride`-th step in the trace (a long soak keeps few).

        Returns
        -------
        SimulationResult
            The trace; its commands and modes are those the controller sent.

        Raises
        ------
        RunInterrupted
            On Ctrl-C or SIGTERM; its `partial` is the `SimulationResult` of the steps done.
        """
        cameras = None
        if self.publish_image:
            from tiltrack.sim.world import scene_camera

            cameras = {0: scene_camera(self.scenario, 0, self._keep_frame)}
        try:
            traces, _ = run_loop([self.scenario], record_stride, cameras, controller=self,
                                 progress=progress)
        except RunInterrupted as stop:
            raise stop.carrying(SimulationResult(self.scenario, stop.partial[0][0])) from None
        return SimulationResult(self.scenario, traces[0])

