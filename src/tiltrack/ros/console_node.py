"""The remote console on a ROS 2 graph (`tiltrack ros console`): a node that watches the
controller node's topics and acts through its parameters.

| topic | type | what the console does with it |
| --- | --- | --- |
| `/diagnostics` | diagnostic_msgs/DiagnosticArray | the controller's state (mode, SI, errors...) |
| `cmd_vel` | geometry_msgs/Twist | the commands the robot gets (v, w) |
| `tilt/velocity` | std_msgs/Float64 | the tilt rate w_t |
| `target/roi` | sensor_msgs/RegionOfInterest | the detected box, drawn on the frames |
| `camera/image_raw` | sensor_msgs/Image | the frames the page shows (when a camera publishes them) |

The emergency stop sets the controller node's `emergency_stop` parameter (it publishes zeros at
once, latched until a resume sets it false); a change of set point or gains sets those
parameters, and a refusal is the node's own one-line reason. The console never sits in the
loop: the controller runs on without it.
"""

import threading
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, RegionOfInterest
from std_msgs.msg import Float64

from tiltrack.console.operator import Applied, page_state, with_sections_of
from tiltrack.console.protocol import Command
from tiltrack.control.settings import NodeSettings, apply_parameters, belief_scenario
from tiltrack.params import Scenario
from tiltrack.ros.convert import (
    command_from_twist,
    features_from_roi,
    frame_from_image,
    seconds_from_time,
)

__all__ = ["PARAMETER_TIMEOUT_S", "ConsoleNode", "RosOperator", "state_from_diagnostics"]

PARAMETER_TIMEOUT_S = 2.0  # the longest a console's command waits for the controller node


def _number(values: dict[str, str], key: str) -> float | None:
    try:
        value = float(values[key])
    except (KeyError, ValueError):
        return None
    return value if np.isfinite(value) else None


def state_from_diagnostics(values: dict[str, str], t: float, command: tuple[float, ...],
                           scenario: Scenario, stopped: bool) -> dict[str, Any]:
    """The console page's state (`tiltrack.console.operator.page_state`) from the controller
    node's diagnostics.

    Parameters
    ----------
    values : dict of str to str
        The DiagnosticStatus' key-values (`controller_node.ControllerNode`).
    t : float
        Its stamp [s].
    command : tuple of 3 float
        (v, w, w_t) as last seen on `cmd_vel` and `tilt/velocity`.
    scenario : Scenario
        The controller's settings as the console knows them (desired, gains, threshold).
    stopped : bool
        The emergency stop is set.

    Returns
    -------
    dict
    """
    # The node reports X_e = desired - features (eq. 6).
    errors = [_number(values, k) for k in ("x_e_px", "y_e_px", "d_e_px")]
    features = [None if e is None else d - e
                for e, d in zip(errors, scenario.controller.desired, strict=True)]
    return page_state(t, values.get("mode", "waiting"), _number(values, "si_px"), features,
                      command, [_number(values, f"target_velocity_{k}") for k in "xyz"],
                      scenario, stopped, False)


class RosOperator:
    """The console's hand on a controller node: its parameters, the emergency stop among them
    (what `tiltrack.console.server.ConsoleHub` needs of an operator).

    Parameters
    ----------
    scenario : Scenario
        The controller's settings as the console knows them.

    Attributes
    ----------
    node : ConsoleNode or None
        Calls the controller node's set_parameters service (set once the node is made).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = belief_scenario(scenario)
        self.node: ConsoleNode | None = None
        self.stopped = False
        self.paused = False
        self.aim = None
        self.log: list[Applied] = []
        self._lock = threading.Lock()

    def apply(self, command: Command) -> str | None:
        """Carry out a console's command on the controller node.

        Parameters
        ----------
        command : Command

        Returns
        -------
        str or None
            None when done; else why not, in one line.
        """
        with self._lock:
            reason = self._apply(command)
            steps = 0 if self.node is None else self.node.steps_seen
            self.log.append(Applied(steps, command, reason))
            return reason

    def _apply(self, command: Command) -> str | None:
        if self.node is None:
            return "ros: the console's node is not up yet"
        if command.kind in ("stop", "resume"):
            stop = command.kind == "stop"
            reason = self.node.set_parameters_of_controller({"emergency_stop": stop})
            if reason is None:
                self.stopped = stop
            return reason
        if command.kind == "set":
            values = {name: [float(v) for v in value] if isinstance(value, list) else value
                      for name, value in command.parameters.items()}
            reason = self.node.set_parameters_of_controller(values)
            if reason is None:  # what the node took, kept to draw and show
                belief, _ = apply_parameters(self.scenario, NodeSettings(), values)
                self.scenario = with_sections_of(self.scenario, belief, values)
            return reason
        return (f"{command.kind}: not taken by the ROS source (the emergency stop and the "
                "parameters are)")


class ConsoleNode(Node):
    """Watches a controller node for the console and sets its parameters.

    Parameters
    ----------
    hub : ConsoleHub
        Where the state and the frames go.
    frames : ConsoleFrames or None
        Annotates and encodes `camera/image_raw` (the vision extra); None: no video.
    controller_node : str
        The controller node's name (its set_parameters service).
    **node_kwargs
        Passed to `rclpy.node.Node` (a context, ...).
    """

    def __init__(self, hub: Any, frames: Any, controller_node: str = "tiltrack_controller",
                 **node_kwargs: Any) -> None:
        super().__init__("tiltrack_console", **node_kwargs)
        self.hub, self.frames = hub, frames
        self.controller_node = controller_node
        self.steps_seen = 0
        self._command = (0.0, 0.0, 0.0)
        self._roi: Any = None
        self._frames_seen = 0
        sensor = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.create_subscription(Twist, "cmd_vel", self._on_cmd_vel, 10)
        self.create_subscription(Float64, "tilt/velocity", self._on_tilt, 10)
        self.create_subscription(RegionOfInterest, "target/roi", self._on_roi, sensor)
        if frames is not None:
            self.create_subscription(Image, "camera/image_raw", self._on_image, sensor)
        self._parameter_client: Any = self.create_client(SetParameters,
                                              f"/{controller_node}/set_parameters")

    def set_parameters_of_controller(self, values: dict[str, Any]) -> str | None:
        """Set the controller node's parameters; None when it took them, else its reason.

        Parameters
        ----------
        values : dict of str to value

        Returns
        -------
        str or None
        """
        if not self._parameter_client.wait_for_service(timeout_sec=PARAMETER_TIMEOUT_S):
            return f"ros: no controller node {self.controller_node!r} answers set_parameters"
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        future = self._parameter_client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        answer = future.result() if done.wait(PARAMETER_TIMEOUT_S) else None
        if answer is None:
            return f"ros: {self.controller_node!r} did not answer in {PARAMETER_TIMEOUT_S:g} s"
        results = answer.results
        refused = [r.reason for r in results if not r.successful]
        return refused[0] if refused else None

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name == f"{self.controller_node}: tracking":
                values = {kv.key: kv.value for kv in status.values}
                self.steps_seen = int(values.get("steps", self.steps_seen))
                operator = self.hub.operator
                self.hub.publish(state_from_diagnostics(
                    values, seconds_from_time(msg.header.stamp), self._command,
                    operator.scenario, operator.stopped))

    def _on_cmd_vel(self, msg: Any) -> None:
        v, w = command_from_twist(msg)
        self._command = (v, w, self._command[2])

    def _on_tilt(self, msg: Any) -> None:
        self._command = (*self._command[:2], float(msg.data))

    def _on_roi(self, msg: Any) -> None:
        self._roi = msg

    def _on_image(self, msg: Any) -> None:
        from tiltrack.control.modes import MODE_NAMES
        from tiltrack.vision.camera import FrameInfo
        from tiltrack.vision.detect import Detection

        frame = frame_from_image(msg)
        captured = time.time()
        camera = self.hub.operator.scenario.camera
        found = None
        roi = self._roi
        if roi is not None and features_from_roi(roi, camera.cx, camera.cy) is not None:
            box = (float(roi.x_offset), float(roi.y_offset), float(roi.width),
                   float(roi.height))
            found = Detection(box[0] + box[2] / 2, box[1] + box[3] / 2, box[2], box, 1.0)
        mode = self.hub.state.get("mode", "tracking")
        self._frames_seen += 1
        self.frames(FrameInfo(self._frames_seen, seconds_from_time(msg.header.stamp), frame,
                              found, (0.0, 0.0, 0.0, 0.0), None,
                              MODE_NAMES.index(mode) if mode in MODE_NAMES else 0, captured))
