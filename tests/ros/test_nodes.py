"""Both nodes as separate processes over real DDS (loopback only, a domain per test).

- Lock step: the paper's run over DDS is the pure simulation of the same world (whole-pixel
  boxes, the controller's Kalman estimate): the features agree to 1e-3 px at every step, and
  the image errors fall from (63, -33, 9.8) px to under 1.1 px.
- Real time (x2): the same run, paced by the wall clock, agrees to 1e-3 px up to the first answer
  that came after its period (none on a quiet machine), and converges.
- Through pixels: the simulator publishes rendered frames, the controller detects the ball in
  them; the run is the pure loop through pixels (`[vision] detector = "blob"`) to 1e-4 px.
- The watchdog: when the simulator stops, the controller publishes zero commands within
  `watchdog_timeout` (+ one timer period and scheduling: 0.25 s).
- A bad parameter is refused with its reason; the node keeps its old value and goes on.
"""

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import has_extra, require_extra
from tests.ros.support import (
    STAMPED,
    UNLIMITED,
    Probe,
    fresh_domain,
    start,
    stop,
    wait_for_line,
)

require_extra("rclpy")

from tiltrack.control.controller import ControllerStepper  # noqa: E402
from tiltrack.control.settings import NodeSettings, apply_parameters, belief_scenario  # noqa: E402
from tiltrack.ros.sim_node import ros_world  # noqa: E402
from tiltrack.scenario import load_builtin  # noqa: E402
from tiltrack.sim.layout import TRACE_COLUMNS  # noqa: E402
from tiltrack.sim.loop import run_loop  # noqa: E402

READY = "tracking on"


def pure_trace(duration: float, engine: str = "kinematic") -> np.ndarray:
    """The pure simulation of what the two nodes run: the world of `tiltrack ros sim paper`
    (in `engine`'s world) and the controller node's belief (the paper's, with the Kalman
    estimate)."""
    paper = load_builtin("paper")
    world = ros_world(dataclasses.replace(paper, simulation=dataclasses.replace(
        paper.simulation, duration=duration)))
    world = dataclasses.replace(world, estimator=belief_scenario(paper).estimator,
                                world=dataclasses.replace(world.world, engine=engine))
    return run_loop([world], 1)[0][0]


def read_trace(folder: Path) -> np.ndarray:
    data = np.genfromtxt(folder / "trace.csv", delimiter=",", names=True)
    return np.stack([data[c] for c in TRACE_COLUMNS], axis=1)


def run_pair(tmp_path: Path, sim_args: list[str], duration: float, timeout: float,
             controller_args: tuple[str, ...] = (), ros_args: tuple[str, ...] = UNLIMITED,
             world: str = "paper") -> np.ndarray:
    """The controller node and `ros sim WORLD` in their own processes; the trace.

    `ros_args` are the controller's; by default its limits are the pure loop's.
    """
    domain = fresh_domain()
    ctl_log, sim_log = tmp_path / "controller.log", tmp_path / "sim.log"
    controller = start(["ros", "controller", *controller_args, "--ros-args", "-p",
                        "use_sim_time:=true", *STAMPED, *ros_args], domain, ctl_log)
    try:
        wait_for_line(ctl_log, READY, 60)
        sim = start(["ros", "sim", world, "--duration", str(duration), "--out",
                     str(tmp_path / "out"), *sim_args], domain, sim_log)
        assert sim.wait(timeout) == 0, sim_log.read_text()
    finally:
        stop(controller)
    assert "0 answers missed" in sim_log.read_text() or "--lockstep" not in sim_args
    return read_trace(tmp_path / "out")


def features(trace: np.ndarray) -> np.ndarray:
    i = TRACE_COLUMNS.index("x_i")
    return trace[:, i:i + 3]


def test_lockstep_run_over_dds_is_the_pure_simulation(tmp_path: Path) -> None:
    duration = 40.0
    ros = run_pair(tmp_path, ["--lockstep"], duration, 120)
    pure = pure_trace(duration)
    assert ros.shape == pure.shape
    assert np.max(np.abs(features(ros) - features(pure))) < 1e-3
    errors = np.array([0.0, 0.0, 35.0]) - features(ros)
    assert np.all(np.abs(errors[0]) > [60, 30, 9])
    tail = ros[:, 0] >= duration - 10
    assert np.all(np.max(np.abs(errors[tail]), axis=0) < [1.1, 0.2, 0.1])


def test_lockstep_run_in_the_mujoco_world_is_its_pure_simulation(tmp_path: Path) -> None:
    # `ros sim --world mujoco`: the physics world behind the topics, the same controller node.
    require_extra("mujoco")
    duration = 10.0
    ros = run_pair(tmp_path, ["--lockstep", "--world", "mujoco"], duration, 120)
    pure = pure_trace(duration, "mujoco")
    assert ros.shape == pure.shape
    assert np.max(np.abs(features(ros) - features(pure))) < 1e-3
    kinematic = pure_trace(duration)
    assert np.max(np.abs(features(pure) - features(kinematic))) > 1e-3  # another world


def test_a_servo_that_reports_no_position_tracks_on_its_own_commands(tmp_path: Path) -> None:
    # tilt_estimate:=commands, and no joint_states at all (remapped away): the node integrates
    # its tilt commands as the joint's estimate, from the scenario's tilt. The simulated joint
    # follows them exactly, so the run is the pure simulation's.
    duration = 20.0
    ros = run_pair(tmp_path, ["--lockstep"], duration, 120, ros_args=(
        *UNLIMITED, "-p", "tilt_estimate:=commands", "-r", "joint_states:=no_joint_states"))
    pure = pure_trace(duration)
    assert ros.shape == pure.shape
    assert np.max(np.abs(features(ros) - features(pure))) < 1e-3
    assert "no joint_states" not in (tmp_path / "controller.log").read_text()


def test_real_time_run_is_the_pure_simulation_until_an_answer_is_missed(tmp_path: Path) -> None:
    # Paced by the wall clock, an answer that comes after its period is missed (the step goes on
    # with the commands that were in): up to the first one the run is the pure simulation's,
    # and on a loaded machine some are late, so from there on it only has to converge.
    duration = 12.0
    ros = run_pair(tmp_path, ["--rate-factor", "2"], duration, 60)
    pure = pure_trace(duration)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["metrics"]
    first = summary["first_missed_answer_s"]
    assert (first is None) == (summary["missed_answers"] == 0)
    on_time = ros[:, 0] < (duration if first is None else first)
    assert np.max(np.abs(features(ros)[on_time] - features(pure)[on_time]), initial=0) < 1e-3
    errors = np.abs(np.array([0.0, 0.0, 35.0]) - features(ros))
    assert np.all(np.max(errors[ros[:, 0] >= duration - 1], axis=0) < 0.15 * errors[0])


def test_the_controller_node_publishes_commands_within_the_robot_limits(tmp_path: Path) -> None:
    # The case: the paper's world (a robot without limits of its own, so nothing but
    # the controller limits it), and a controller told the wheels take 0.05 m/s.
    duration = 15.0
    ros = run_pair(tmp_path, ["--lockstep"], duration, 120,
                   ros_args=(*UNLIMITED, "-p", "max_wheel_speed:=0.05", "-p",
                             "max_wheel_accel:=0.5"))
    half = 0.5 * load_builtin("paper").robot.wheel_base
    v, w = ros[:, TRACE_COLUMNS.index("v")], ros[:, TRACE_COLUMNS.index("w")]
    wheels = np.stack([v + half * w, v - half * w], axis=1)
    csv = 1e-11  # [m/s]: trace.csv keeps 12 significant digits of v and w
    assert np.max(np.abs(wheels)) <= 0.05 + csv
    assert np.max(np.abs(wheels)) >= 0.05 - csv  # it wanted more: the limit acted
    # The node's period comes from /clock, in whole nanoseconds.
    assert np.max(np.abs(np.diff(wheels, axis=0))) <= 0.5 * (1 / 30 + 1e-9) + 2 * csv


FAR_AND_FAST = """
name = "far_and_fast"
[target]
motion = "constant_velocity"
z = 4.0
x = 0.4
y = 0.3
velocity = [-0.8, 0.0, 0.6]
[simulation]
duration = 6.0
"""
"""A world whose robot has no limits of its own: the trace holds the commands as sent."""


def wheel_speeds(trace: np.ndarray, wheel_base: float) -> np.ndarray:
    v, w = trace[:, TRACE_COLUMNS.index("v")], trace[:, TRACE_COLUMNS.index("w")]
    return np.stack([v + 0.5 * wheel_base * w, v - 0.5 * wheel_base * w], axis=1)


@pytest.mark.parametrize("asked", ["nothing", "inf"])
def test_a_robot_is_safe_by_default_and_unlimited_only_when_asked(tmp_path: Path,
                                                                  asked: str) -> None:
    from tiltrack.control.settings import ROBOT_DEFAULT_LIMITS as SAFE

    world = tmp_path / "far_and_fast.toml"
    world.write_text(FAR_AND_FAST)
    controller_args: tuple[str, ...] = ()
    if asked == "inf":  # the controller's scenario asks for no limits, by name
        mine = tmp_path / "unlimited.toml"
        mine.write_text("[actuators]\nmax_wheel_speed = inf\nmax_wheel_accel = inf\n"
                        "max_tilt_rate = inf\n")
        controller_args = ("--scenario", str(mine))
    ros = run_pair(tmp_path, ["--lockstep"], 6.0, 120, controller_args, ros_args=(),
                   world=str(world))
    log = (tmp_path / "controller.log").read_text()
    wheels = np.abs(wheel_speeds(ros, load_builtin("paper").robot.wheel_base))
    w_t = np.abs(ros[:, TRACE_COLUMNS.index("w_t")])
    phi = ros[:, TRACE_COLUMNS.index("tilt")]
    csv = 1e-11  # [m/s]: trace.csv keeps 12 significant digits
    if asked == "nothing":
        assert ("command limits: wheels 0.3 m/s (default), wheel acceleration 1 m/s^2 "
                "(default), tilt rate 1 rad/s (default), end stops -0.6 to 0.6 rad "
                "(default)") in log
        assert "unlimited" not in log
        # From the first command on: within the speed, acceleration and tilt limits.
        accel = np.abs(np.diff(np.vstack([[0.0, 0.0], wheels]), axis=0))
        assert np.max(accel) <= SAFE["max_wheel_accel"] * (1 / 30 + 1e-9) + 2 * csv
        assert np.max(wheels) <= SAFE["max_wheel_speed"] + csv
        assert np.max(w_t) <= SAFE["max_tilt_rate"] + csv
        assert np.all((phi >= SAFE["tilt_min"] - 1e-9) & (phi <= SAFE["tilt_max"] + 1e-9))
        assert np.max(wheels) >= SAFE["max_wheel_speed"] - csv  # it wanted more: it acted
    else:
        assert "command limits: wheels inf m/s, wheel acceleration inf m/s^2, tilt rate inf " \
            "rad/s, end stops -0.6 to 0.6 rad (default)" in log
        assert "[WARN]" in log and "unlimited motion, as asked: max_wheel_speed, " \
            "max_wheel_accel, max_tilt_rate = inf" in log
        assert np.max(wheels) > 2 * SAFE["max_wheel_speed"]  # lifted


def test_image_path_over_dds_is_the_pure_loop_through_pixels(tmp_path: Path) -> None:
    require_extra("cv2")
    duration = 10.0
    recording = tmp_path / "world.mcap"
    record = has_extra("mcap_ros2.decoder")  # the recording extra's reader: check it too
    ros = run_pair(tmp_path, ["--lockstep", "--vision", "blob", "--image"]
                   + (["--mcap", str(recording)] if record else []), duration, 120,
                   ("--detector", "blob"))
    paper = load_builtin("paper")
    through_pixels = dataclasses.replace(
        paper, simulation=dataclasses.replace(paper.simulation, duration=duration),
        vision=dataclasses.replace(paper.vision, detector="blob"),
        estimator=belief_scenario(paper).estimator)
    pure = run_loop([through_pixels], 1)[0][0]
    assert np.max(np.abs(features(ros) - features(pure))) < 1e-4
    errors = np.array([0.0, 0.0, 35.0]) - features(ros)
    assert np.all(np.abs(errors[-1]) < np.abs(errors[0]) / 5)
    # `ros sim --mcap` records the frames it published, with their camera info and the box it
    # sent on target/roi drawn on each.
    if not record:
        return
    from tests.recording.support import decoded
    from tiltrack.recording.run import run_topics

    counts: dict[str, int] = {}
    for topic, schema, _, _ in decoded(recording):
        assert schema == run_topics(True)[topic]
        counts[topic] = counts.get(topic, 0) + 1
    assert set(counts) == set(run_topics(True))
    assert {counts[t] for t in ("/camera/image_raw/compressed", "/camera/camera_info",
                                "/camera/detection", "/cmd_vel")} == {len(ros)}


def test_watchdog_stops_the_robot_when_the_simulator_stops(tmp_path: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import RegionOfInterest

    domain, limit = fresh_domain(), 0.5
    probe = Probe(domain)
    twists = probe.listen(Twist, "cmd_vel")
    boxes = probe.listen(RegionOfInterest, "target/roi")
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")
    ctl_log = tmp_path / "controller.log"
    controller = start(["ros", "controller", "--ros-args", "-p", "use_sim_time:=true", "-p",
                        f"watchdog_timeout:={limit}"], domain, ctl_log)
    try:
        wait_for_line(ctl_log, READY, 60)
        probe.wait_for_publisher("cmd_vel")
        sim = start(["ros", "sim", "paper", "--duration", "3"], domain, tmp_path / "sim.log")
        assert probe.spin_until(lambda: sim.poll() is not None, 60)
        probe.spin_until(lambda: False, 1.5)
        assert controller.poll() is None  # the controller runs on
    finally:
        stop(controller)
        probe.close()
    last_box = boxes[-1][0]
    moving = [t for t, m in twists if t <= last_box and abs(m.linear.x) + abs(m.angular.z) > 0]
    assert len(moving) > 30  # it was tracking
    after = [(t, m.linear.x, m.angular.z) for t, m in twists if t > last_box]
    stopped_at = next(t for t, v, w in after if v == 0.0 and w == 0.0)
    assert stopped_at - last_box <= limit + 0.25
    assert all(v == 0.0 and w == 0.0 for t, v, w in after if t >= stopped_at)
    # While tracking, the diagnostics carry the detector noise the filter assumes: the
    # configured 1 px (the boxes' whole-pixel rounding is less).
    while_tracking = [{kv.key: kv.value for kv in s.values} for t, d in diagnostics
                      if t <= last_box for s in d.status]
    assert any(v.get("mode") == "tracking" and float(v["noise_px"]) == 1.0
               for v in while_tracking)
    # (Over all the diagnostics: the probe stamps each message as its callback runs, and under
    # load it may run the diagnostics' callback before the last box's, so receive times do not
    # order messages of two topics. The watchdog's message comes only when it trips.) The
    # simulator's end stops its boxes and its odometry at once: the watchdog names whichever
    # it finds older first (under load the last box can come tens of ms after the last
    # odometry, and the odometry trips it).
    reasons = ("watchdog: no detection for", "watchdog: no odometry for")
    why = [s.message for _, d in diagnostics for s in d.status]
    tripped = [m for m in why if m.startswith(reasons) and "watchdog_timeout 0.5 s" in m]
    assert tripped, why
    assert f"{tripped[0]}: robot stopped" in ctl_log.read_text()


def test_bad_parameter_is_refused_and_the_node_goes_on(tmp_path: Path) -> None:
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import JointState, RegionOfInterest

    from tiltrack.ros.convert import (
        features_from_roi,
        joint_state_message,
        odometry_message,
        time_from_seconds,
    )

    domain = fresh_domain()
    probe = Probe(domain)
    twists = probe.listen(Twist, "cmd_vel")
    ctl_log = tmp_path / "controller.log"
    controller = start(["ros", "controller"], domain, ctl_log)
    try:
        wait_for_line(ctl_log, READY, 60)
        client = AsyncParameterClient(probe.node, "tiltrack_controller")
        assert client.wait_for_services(timeout_sec=30)

        def set_parameters(*params: Parameter) -> list[object]:
            future = client.set_parameters(list(params))
            assert probe.spin_until(future.done, 10)
            return list(future.result().results)

        def get(name: str) -> list[float]:
            future = client.get_parameters([name])
            assert probe.spin_until(future.done, 10)
            return list(future.result().values[0].double_array_value)

        refused = set_parameters(Parameter("rho", value=[-1.0, 0.125, 0.0625]))[0]
        assert not refused.successful
        assert refused.reason == "rho refused: controller.rho[0]: must be in (0, 1000] (got -1.0)"
        assert get("rho") == [0.0625, 0.125, 0.0625]
        outside = set_parameters(Parameter("desired", value=[0.0, 500.0, 35.0]))[0]
        assert not outside.successful and "controller.desired[1]: must be in [-120, 120]" \
            in outside.reason
        assert not set_parameters(Parameter("watchdog_timeout", value=-1.0))[0].successful
        # A wrong type, and a misspelt name, are refused with their reasons too.
        wrong = set_parameters(Parameter("rho", value=0.1))[0]
        assert not wrong.successful
        assert wrong.reason == "rho refused: controller.rho: expected a list of 3 numbers " \
            "(got 0.1)"
        unknown = set_parameters(Parameter("rhoo", value=[0.1, 0.2, 0.3]))[0]
        assert not unknown.successful
        assert unknown.reason.startswith("rhoo: unknown parameter (did you mean 'rho'?)")
        assert set_parameters(Parameter("rho", value=[0.125, 0.25, 0.125]))[0].successful
        assert get("rho") == [0.125, 0.25, 0.125]
        # The inputs' QoS is fixed with their subscriptions: best effort unless asked at start,
        # and read only after it.
        fixed = set_parameters(Parameter("input_reliability", value="reliable"))[0]
        assert not fixed.successful and "read-only" in fixed.reason
        def odometry_reliability() -> list[object]:
            return [i.qos_profile.reliability for i in
                    probe.node.get_subscriptions_info_by_topic("/odom")]

        assert probe.spin_until(lambda: bool(odometry_reliability()), 30)
        assert odometry_reliability() == [ReliabilityPolicy.BEST_EFFORT]
        assert controller.poll() is None
        # It goes on, with the new gains: one box, odometry and tilt in, the command the
        # step function gives for them out.
        odom_pub = probe.node.create_publisher(Odometry, "odom", 10)
        joint_pub = probe.node.create_publisher(JointState, "joint_states", 10)
        roi_pub = probe.node.create_publisher(RegionOfInterest, "target/roi", 10)
        assert probe.spin_until(lambda: roi_pub.get_subscription_count() > 0, 30)
        roi = RegionOfInterest(x_offset=180, y_offset=90, width=30, height=32)
        stamp = time_from_seconds(time.time())
        for _ in range(6):  # best effort on the controller's side: send until it answers
            odom_pub.publish(odometry_message(0.0, 0.0, 0.0, 0.0, 0.0, stamp))
            joint_pub.publish(joint_state_message("tilt_joint", 0.1, 0.0, stamp))
            probe.spin_until(lambda: False, 0.3)
            roi_pub.publish(roi)
            if probe.spin_until(lambda: any(m.linear.x != 0.0 for _, m in twists), 2):
                break
        answer = next(m for _, m in twists if m.linear.x != 0.0)
    finally:
        stop(controller)
        probe.close()
    belief, _ = apply_parameters(belief_scenario(load_builtin("paper")), NodeSettings(),
                                 {"rho": [0.125, 0.25, 0.125]})
    f = features_from_roi(roi, 160.0, 120.0)
    pose = (0.0, 0.0, 0.0, 0.1)
    # (The first box starts a tentative track, which the law does not act on: zeros. The
    # second, the same box, confirms it: the filter's estimate is the box again.)
    stepper = ControllerStepper(belief)
    first = stepper.step(1.0, 1 / 30, f, 1.0, pose, pose[:3], pose[3])
    np.testing.assert_array_equal(first["command"], 0.0)
    out = stepper.step(1.5, 1 / 30, f, 1.5, pose, pose[:3], pose[3])
    assert math.isclose(answer.linear.x, out["command"][0], rel_tol=1e-9)
    assert math.isclose(answer.angular.z, out["command"][1], rel_tol=1e-9)


@pytest.mark.parametrize(("args", "reason"), [
    (["ros", "sim", "paper", "--rate-factor", "0"], "--rate-factor: must be in (0, 1000]"),
    (["ros", "controller", "--ros-args", "-p", "fx:=-3.0"],
     "fx refused: camera.fx: must be in (0, 100000] px"),
    (["ros", "controller", "--ros-args", "-p", "rho:=0.1"],
     "rho refused: controller.rho: expected a list of 3 numbers (got 0.1)"),
    (["ros", "controller", "--ros-args", "-p", "rhoo:=[0.1, 0.2, 0.3]"],
     "rhoo: unknown parameter (did you mean 'rho'?)"),
    (["ros", "controller", "--ros-args", "-p", "input_reliability:=sometimes"],
     "input_reliability: must be one of"),
])
def test_bad_start_values_exit_2_with_one_line(tmp_path: Path, args: list[str],
                                               reason: str) -> None:
    log = tmp_path / "log"
    process = start(args, fresh_domain(), log)
    assert process.wait(60) == 2
    text = log.read_text()
    errors = [line for line in text.splitlines() if line.startswith("tiltrack:")]
    assert len(errors) == 1 and reason in errors[0], text
    assert "Traceback" not in text


def test_the_example_parameters_file_is_loaded(tmp_path: Path) -> None:
    import yaml
    from rclpy.parameter_client import AsyncParameterClient

    path = Path(__file__).parents[2] / "examples" / "robot.params.yaml"
    expected = yaml.safe_load(path.read_text())["tiltrack_controller"]["ros__parameters"]
    domain = fresh_domain()
    probe = Probe(domain)
    ctl_log = tmp_path / "controller.log"
    controller = start(["ros", "controller", "--ros-args", "--params-file", str(path)], domain,
                       ctl_log)
    try:
        wait_for_line(ctl_log, READY, 60)
        client = AsyncParameterClient(probe.node, "tiltrack_controller")
        assert client.wait_for_services(timeout_sec=30)
        future = client.get_parameters(list(expected))
        assert probe.spin_until(future.done, 10)
        values = future.result().values
    finally:
        stop(controller)
        probe.close()
    from rclpy.parameter import parameter_value_to_python

    got = {name: parameter_value_to_python(v) for name, v in zip(expected, values, strict=True)}
    for name, value in expected.items():
        assert (list(got[name]) if isinstance(value, list) else got[name]) == value, name
    # The node runs with them: its belief is the file's (through the same checks).
    belief, settings = apply_parameters(belief_scenario(load_builtin("paper")), NodeSettings(),
                                        expected)
    assert belief.actuators.max_wheel_speed == 0.2 and belief.robot.wheel_base == 0.16
    assert belief.camera.image_width == 640 and settings.watchdog_timeout == 1.0


def test_an_interrupted_simulator_writes_what_it_simulated(tmp_path: Path) -> None:
    import json

    from tests.ros.support import ros_env
    from tests.terminal import Terminal

    out = tmp_path / "out"
    term = Terminal(["ros", "sim", "paper", "--wait", "0", "--duration", "60", "--out",
                     str(out)], tmp_path, ros_env(fresh_domain()))
    term.wait_for(rb" [1-9]\d+/1800 ", 60)  # simulating, at real time, with a bar
    term.process.terminate()  # a process manager's stop, as Ctrl-C
    assert term.finish(30) == 130
    assert b"(partial)" in term.shown and b"Traceback" not in term.shown
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and summary["steps_planned"] == 1800
    assert 10 <= summary["steps_done"] < 1800
    assert read_trace(out).shape[0] == summary["steps_done"]


def test_a_controller_that_got_no_box_says_so(tmp_path: Path) -> None:
    log = tmp_path / "log"
    process = start(["ros", "controller", "--duration", "1"], fresh_domain(), log)
    assert process.wait(60) == 0
    text = log.read_text()
    assert "tiltrack ros controller: 0 steps; no box received" in text and "nan" not in text
