"""Two ROS 2 outputs and one input of the controller node, each over real DDS between the two
nodes as separate processes, in lock step (so a run is the same run whatever carries it):

- the tilt as the hardware takes it (`tilt_command`): a velocity on `tilt/velocity`, a
  position set point on `tilt/position` (the integral of w_t within the joint's limits), or a
  one-element Float64MultiArray for ros2_control, of either; the simulator takes each form;
- the intrinsics from a `sensor_msgs/CameraInfo` on `camera_info`, which `ros sim --image`
  publishes beside its frames: a controller started with wrong intrinsics runs as one started
  with the right ones.
"""

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra
from tests.ros.support import STAMPED, Probe, fresh_domain, start, stop, wait_for_line

require_extra("rclpy")

from tiltrack.sim.layout import TRACE_COLUMNS  # noqa: E402

READY = "tracking on"
DURATION = 6.0


def lockstep_run(tmp_path: Path, name: str, sim_args: list[str], ros_args: list[str],
                 controller_args: tuple[str, ...] = (),
                 listen: tuple[type, str] | None = None) -> tuple[np.ndarray, list, str]:
    """A lock-step run of `ros sim paper`: its trace, what a probe heard on `listen`, and the
    controller's log."""
    folder = tmp_path / name
    folder.mkdir()
    domain = fresh_domain()
    probe = None if listen is None else Probe(domain)
    heard = [] if probe is None else probe.listen(*listen)
    ctl_log, sim_log = folder / "controller.log", folder / "sim.log"
    controller = start(["ros", "controller", *controller_args, "--ros-args", "-p",
                        "use_sim_time:=true", *STAMPED, *ros_args], domain, ctl_log)
    try:
        wait_for_line(ctl_log, READY, 60)
        if probe is not None:  # matched with the controller's output before the run begins
            topic = listen[1] if listen is not None else ""
            assert probe.spin_until(lambda: probe.node.count_publishers(topic) > 0, 60)
            probe.spin_until(lambda: False, 1.0)
        sim = start(["ros", "sim", "paper", "--lockstep", "--duration", str(DURATION), "--out",
                     str(folder / "out"), *sim_args], domain, sim_log)
        while sim.poll() is None:
            if probe is not None:
                probe.spin_until(lambda: sim.poll() is not None, 120)
            else:
                sim.wait(120)
        assert sim.returncode == 0, sim_log.read_text()
        if probe is not None:
            probe.spin_until(lambda: False, 0.5)
    finally:
        stop(controller)
        if probe is not None:
            probe.close()
    assert "0 answers missed" in sim_log.read_text(), sim_log.read_text()
    data = np.genfromtxt(folder / "out" / "trace.csv", delimiter=",", names=True)
    return np.stack([data[c] for c in TRACE_COLUMNS], axis=1), heard, ctl_log.read_text()


def column(trace: np.ndarray, name: str) -> np.ndarray:
    return trace[:, TRACE_COLUMNS.index(name)]


@pytest.mark.long
def test_each_tilt_output_drives_the_same_run(tmp_path: Path) -> None:
    from std_msgs.msg import Float64, Float64MultiArray

    velocity, _, _ = lockstep_run(tmp_path, "velocity", [], [])
    position, positions, _ = lockstep_run(
        tmp_path, "position", ["--tilt-command", "position"], ["-p", "tilt_command:=position"],
        listen=(Float64, "tilt/position"))
    arrays = {}
    for interface in ("velocity", "position"):
        arrays[interface] = lockstep_run(
            tmp_path, f"ros2_control_{interface}",
            ["--tilt-command", "ros2_control", "--tilt-topic", "tilt_group/commands",
             "--tilt-interface", interface],
            ["-p", "tilt_command:=ros2_control", "-p", "tilt_command_topic:=tilt_group/commands",
             "-p", f"tilt_command_interface:={interface}"],
            listen=(Float64MultiArray, "tilt_group/commands"))
    moving = np.ptp(column(velocity, "tilt")) > 0.05
    assert moving  # the tilt works in this run
    for trace in (position, arrays["velocity"][0], arrays["position"][0]):
        np.testing.assert_allclose(trace, velocity, rtol=1e-7, atol=1e-9)
    # Each step's set point is the measured tilt moved by w_t over the period: the tilt of the
    # next step. What the probe heard holds every step's value, in order (after the watchdog's
    # holds from before the first box).
    w_t, tilt = column(velocity, "w_t"), column(velocity, "tilt")
    expected = tilt[:-1] + w_t[:-1] / 30.0
    np.testing.assert_allclose(expected, tilt[1:], atol=1e-9)
    assert in_order(expected, [m.data for _, m in positions])
    held = [list(m.data) for _, m in arrays["velocity"][1]]
    assert all(len(v) == 1 for v in held)
    assert in_order(w_t, [v[0] for v in held])
    assert in_order(expected, [m.data[0] for _, m in arrays["position"][1]])


def in_order(expected: np.ndarray, heard: list[float], tol: float = 1e-9) -> bool:
    """Whether `expected` is a subsequence of `heard` (each value within `tol`)."""
    i = 0
    for value in heard:
        if i < len(expected) and abs(value - expected[i]) <= tol:
            i += 1
    return i == len(expected)


def test_a_camera_info_replaces_wrong_intrinsic_parameters(tmp_path: Path) -> None:
    require_extra("cv2")
    image = ["--vision", "blob", "--image"]
    right, _, _ = lockstep_run(tmp_path, "right", image, [], ("--detector", "blob"))
    wrong, _, log = lockstep_run(tmp_path, "wrong", image,
                                 ["-p", "fx:=400.0", "-p", "fy:=350.0", "-p", "cx:=150.0"],
                                 ("--detector", "blob"))
    assert "intrinsics from camera_info: fx 294, fy 312, cx 160, cy 120" in log
    np.testing.assert_allclose(wrong, right, rtol=1e-9, atol=1e-9)


def test_the_parameters_rule_without_a_camera_info(tmp_path: Path) -> None:
    # The same wrong values on the box path (no camera_info is published): they are used.
    right, _, _ = lockstep_run(tmp_path, "right", [], [])
    wrong, _, log = lockstep_run(tmp_path, "wrong", [], ["-p", "fx:=400.0"])
    assert "camera_info" not in log
    assert np.max(np.abs(column(wrong, "v") - column(right, "v"))) > 1e-3


def test_the_controller_s_detector_takes_the_scenario_s_colour() -> None:
    # `tiltrack ros controller --scenario FILE --detector blob`: the ball's [vision] colour.
    require_extra("cv2")
    import dataclasses
    import os

    import rclpy

    from tiltrack.ros.controller_node import ControllerNode
    from tiltrack.scenario import load_builtin
    from tiltrack.vision.detect import hsv_ranges

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    paper = load_builtin("paper")
    red = dataclasses.replace(paper, vision=dataclasses.replace(
        paper.vision, hue=(340.0, 20.0), min_saturation=0.5, min_value=0.3))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain())
    try:
        node = ControllerNode(red, "blob", context=context)
        expected = hsv_ranges((340.0, 20.0), 0.5, 0.3)
        assert [(lo.tolist(), hi.tolist()) for lo, hi in node.detector.ranges] == [
            (lo.tolist(), hi.tolist()) for lo, hi in expected]
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_calibration_file_sets_the_intrinsics_over_the_parameters(tmp_path: Path) -> None:
    # `tiltrack ros controller --calibration F.yaml`: the file `tiltrack calibrate` writes, read
    # as `live` reads it, over the parameters given at start.
    require_extra("cv2")
    import os

    import rclpy
    from rclpy.parameter import Parameter

    from tiltrack.ros.controller_node import ControllerNode
    from tiltrack.scenario import load_builtin
    from tiltrack.vision.calibrate import Calibration, write_calibration
    from tiltrack.vision.live import calibration_intrinsics

    k = np.array([[301.5, 0.0, 158.25], [0.0, 309.0, 121.5], [0.0, 0.0, 1.0]])
    path = tmp_path / "calib.yaml"
    write_calibration(Calibration(k, np.zeros(5), (320, 240), 0.2, 12, 12), path)
    intrinsics = calibration_intrinsics(path)
    assert intrinsics["image_width"] == 320 and isinstance(intrinsics["image_width"], int)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain())
    try:
        node = ControllerNode(load_builtin("paper"), intrinsics=intrinsics, context=context,
                              parameter_overrides=[Parameter("fx", value=500.0)])
        cam = node.belief.camera
        assert (cam.fx, cam.fy, cam.cx, cam.cy) == (301.5, 309.0, 158.25, 121.5)
        assert node.get_parameter("fx").value == 301.5
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
