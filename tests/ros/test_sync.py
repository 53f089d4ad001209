"""Stamp-true steps over real DDS: the controller node as its own process, fed by a publisher in
the test process that plays a lock-step simulator's messages (those of the pure loop's run) and
waits for each step's answer.

- Reordering: each step's messages go out in a seeded random order across topics; the commands
  are those of in-order delivery, bit for bit, over 300 steps, and the pure loop's.
- Late inputs: the odometry and the joint states come 40 ms after the box they belong to, and
  the camera info (the right intrinsics, over wrong parameters) after the box: the commands are
  the in-order run's with the right intrinsics, and no step was extrapolated.
- The simulator's base timeout: a controller killed with SIGKILL leaves the simulated robot
  stopped within `cmd_timeout` plus one period.
- TwistStamped on `cmd_vel`, between the two nodes and to an outside subscriber.
"""

import json
import signal
from pathlib import Path

import numpy as np

from tests.conftest import require_extra
from tests.ros.support import STAMPED, UNLIMITED, Probe, fresh_domain, start, stop, wait_for_line

require_extra("rclpy")

from tests.ros.test_nodes import READY, pure_trace, read_trace  # noqa: E402
from tiltrack.sim.layout import COL  # noqa: E402

STEPS = 300
DT = 1 / 30


def _inputs(trace: np.ndarray) -> list[dict[str, object]]:
    """Each step's messages as the simulator node would publish them."""
    from rosgraph_msgs.msg import Clock

    from tiltrack.ros.convert import (
        box_message,
        camera_info_message,
        joint_state_message,
        odometry_message,
        roi_message,
        time_from_seconds,
    )
    from tiltrack.scenario import load_builtin

    cam = load_builtin("paper").camera
    box_camera = (cam.cx, cam.cy, cam.fx, cam.fy, cam.image_width, cam.image_height)
    steps = []
    for row in trace[:STEPS]:
        stamp = time_from_seconds(float(row[COL["t"]]))
        meas = row[[COL["x_i_meas"], COL["y_i_meas"], COL["d_x_meas"]]]
        features = meas if np.all(np.isfinite(meas)) else None
        steps.append({
            "/clock": Clock(clock=stamp),
            "odom": odometry_message(float(row[COL["odom_z"]]), float(row[COL["odom_x"]]),
                                     float(row[COL["odom_theta"]]), 0.0, 0.0, stamp),
            "joint_states": joint_state_message("tilt_joint", float(row[COL["tilt"]]), 0.0,
                                                stamp),
            "camera_info": camera_info_message(cam.fx, cam.fy, cam.cx, cam.cy, cam.image_width,
                                               cam.image_height, stamp),
            "target/box": box_message(roi_message(features, *box_camera), stamp),
        })
    return steps


def _replay(tmp_path: Path, name: str, steps: list[dict[str, object]], seed: int | None = None,
            late: tuple[str, ...] = (), ros_args: tuple[str, ...] = (), late_from: int = 0
            ) -> tuple[np.ndarray, int]:
    """Play `steps` to a fresh controller node, each step once the last was answered: in order,
    shuffled across topics (`seed`), or with the topics `late` sent 40 ms after the others
    (from step `late_from` on).
    Returns the commands of the answers and the extrapolated steps the node counted."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PolygonStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CameraInfo, JointState

    domain = fresh_domain()
    log = tmp_path / f"{name}.log"
    controller = start(["ros", "controller", "--ros-args", "-p", "use_sim_time:=true",
                        *UNLIMITED, *STAMPED, *ros_args], domain, log)
    probe = Probe(domain)
    try:
        wait_for_line(log, READY, 60)
        kinds = {"/clock": Clock, "odom": Odometry, "joint_states": JointState,
                 "camera_info": CameraInfo, "target/box": PolygonStamped}
        pubs = {topic: probe.node.create_publisher(kind, topic, 10)
                for topic, kind in kinds.items()}
        answers: dict[int, tuple[np.ndarray, int]] = {}

        def on_diagnostics(msg: DiagnosticArray) -> None:
            values = {s.name.rsplit(": ", 1)[-1]: {kv.key: kv.value for kv in s.values}
                      for s in msg.status}
            steps_done = int(values["tracking"]["steps"])
            if steps_done and "v" in values["tracking"]:
                answers[steps_done] = (np.array([float(values["tracking"][k])
                                                 for k in ("v", "w", "w_t")]),
                                       int(values["inputs"]["extrapolated_steps"]))

        probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
        assert probe.spin_until(lambda: all(p.get_subscription_count() > 0
                                            for p in pubs.values()), 60)
        # In lock step nothing may be lost, however loaded the machine: reliable inputs. (The
        # graph's endpoint information comes on its own, after the match: waited for.)
        def reliabilities() -> list[set[object]]:
            return [{i.qos_profile.reliability
                     for i in probe.node.get_subscriptions_info_by_topic("/" + topic)
                     if i.node_name == "tiltrack_controller"}
                    for topic in kinds if topic != "/clock"]

        assert probe.spin_until(lambda: all(reliabilities()), 30), reliabilities()
        assert reliabilities() == [{ReliabilityPolicy.RELIABLE}] * (len(kinds) - 1)
        probe.spin_until(lambda: False, 0.5)
        rng = None if seed is None else np.random.default_rng(seed)
        for k, messages in enumerate(steps):
            order = list(messages)
            if rng is not None:
                rng.shuffle(order)
            behind = late if k >= late_from else ()
            for topic in [t for t in order if t not in behind]:
                pubs[topic].publish(messages[topic])
            if behind:
                probe.spin_until(lambda: False, 0.04)
                for topic in behind:
                    pubs[topic].publish(messages[topic])
            assert probe.spin_until(lambda k=k: k + 1 in answers, 20), f"step {k} unanswered"
    finally:
        stop(controller)
        probe.close()
    commands = np.stack([answers[k + 1][0] for k in range(len(steps))])
    return commands, answers[len(steps)][1]


def test_shuffled_topics_give_the_in_order_commands_bit_for_bit(tmp_path: Path) -> None:
    pure = pure_trace(STEPS * DT)
    steps = _inputs(pure)
    in_order, _ = _replay(tmp_path, "in_order", steps)
    shuffled, extrapolated = _replay(tmp_path, "shuffled", steps, seed=5)
    np.testing.assert_array_equal(shuffled, in_order)
    assert extrapolated == 0
    # And they are the pure loop's (its period exact, the stamps' whole nanoseconds here).
    commands = pure[:STEPS, COL["v"]:COL["w_t"] + 1]
    np.testing.assert_allclose(in_order, commands, rtol=1e-6, atol=1e-9)
    assert np.ptp(commands[:, 0]) > 0.05  # a run that moves


def test_late_odometry_and_camera_info_give_the_right_commands(tmp_path: Path) -> None:
    pure = pure_trace(STEPS * DT)
    steps = _inputs(pure)
    right, _ = _replay(tmp_path, "right", steps)
    late, extrapolated = _replay(tmp_path, "late", steps,
                                 late=("odom", "joint_states", "camera_info", "/clock"),
                                 ros_args=("-p", "fx:=400.0", "-p", "fy:=350.0", "-p",
                                           "cx:=150.0"))
    np.testing.assert_array_equal(late, right)
    assert extrapolated == 0
    # Without the wait (the first step's inputs in time, to start from) every later box is
    # stepped on odometry and tilt predicted from the step before's: counted, and another run.
    hurried, extrapolated = _replay(tmp_path, "hurried", steps[:60],
                                    late=("odom", "joint_states", "camera_info", "/clock"),
                                    ros_args=("-p", "sync_timeout:=0.0"), late_from=1)
    assert extrapolated == 59
    assert np.max(np.abs(hurried - right[:60])) > 1e-6


def test_the_simulated_base_stops_when_its_controller_is_killed(tmp_path: Path) -> None:
    from rosgraph_msgs.msg import Clock

    domain = fresh_domain()
    probe = Probe(domain)
    clock = probe.listen(Clock, "/clock")
    ctl_log, sim_log = tmp_path / "controller.log", tmp_path / "sim.log"
    controller = start(["ros", "controller", "--ros-args", "-p", "use_sim_time:=true",
                        *UNLIMITED], domain, ctl_log)
    try:
        wait_for_line(ctl_log, READY, 60)
        sim = start(["ros", "sim", "paper", "--duration", "8", "--out", str(tmp_path / "out"),
                     "--ros-args", "-p", "cmd_timeout:=0.5"], domain, sim_log)
        # Two seconds of tracking first (real time), however long the simulator took to start.
        assert probe.spin_until(lambda: bool(clock) and clock[-1][1].clock.sec >= 2, 120)
        controller.send_signal(signal.SIGKILL)
        controller.wait(10)
        assert sim.wait(60) == 0, sim_log.read_text()
    finally:
        stop(controller)
        probe.close()
    trace = read_trace(tmp_path / "out")
    t, v, w = trace[:, COL["t"]], trace[:, COL["v"]], trace[:, COL["w"]]
    changed = np.flatnonzero((np.diff(v) != 0) | (np.diff(w) != 0)) + 1
    moving = changed[(v[changed] != 0) | (w[changed] != 0)]
    last_answer = t[moving[-1]]  # the last command the killed controller sent
    assert 1.5 < last_answer < 7.5
    stopped = t[(t > last_answer) & (v == 0) & (w == 0)]
    assert stopped.size and stopped[0] - last_answer <= 0.5 + DT + 1e-9
    after = t > stopped[0]
    assert np.all(trace[after, COL["wheel_r"]] == 0) and np.all(trace[after, COL["wheel_l"]] == 0)
    assert "no cmd_vel for" in sim_log.read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["metrics"]
    assert summary["base_timeout_steps"] == np.count_nonzero(t >= stopped[0])


def test_cmd_vel_as_twist_stamped_between_the_nodes(tmp_path: Path) -> None:
    from geometry_msgs.msg import TwistStamped

    domain = fresh_domain()
    probe = Probe(domain)
    heard = probe.listen(TwistStamped, "cmd_vel")
    ctl_log, sim_log = tmp_path / "controller.log", tmp_path / "sim.log"
    controller = start(["ros", "controller", "--ros-args", "-p", "use_sim_time:=true",
                        *UNLIMITED, *STAMPED, "-p", "cmd_vel_stamped:=true"], domain, ctl_log)
    try:
        wait_for_line(ctl_log, READY, 60)
        probe.wait_for_publisher("cmd_vel")  # (a loaded CI once heard none of a run's twists)
        sim = start(["ros", "sim", "paper", "--lockstep", "--duration", "5", "--out",
                     str(tmp_path / "out"), "--ros-args", "-p", "cmd_vel_stamped:=true"],
                    domain, sim_log)
        assert probe.spin_until(lambda: sim.poll() is not None, 120)
        assert sim.returncode == 0, sim_log.read_text()
    finally:
        stop(controller)
        probe.close()
    assert "0 answers missed" in sim_log.read_text()
    moving = [m for _, m in heard if m.twist.linear.x != 0.0]
    assert len(moving) > 100 and all(m.header.frame_id == "base_link" for _, m in heard)
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in moving]
    assert stamps == sorted(stamps) and stamps[-1] > 4.0
    # The simulator drove on them: the run is the pure one.
    ros, pure = read_trace(tmp_path / "out"), pure_trace(5.0)
    i = COL["x_i"]
    assert np.max(np.abs(ros[:, i:i + 3] - pure[:, i:i + 3])) < 1e-3
