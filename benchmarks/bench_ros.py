"""ROS 2 controller latency and sustained rate over DDS (loopback), against an echo node.

    python benchmarks/bench_ros.py [--json FILE] [--boxes N]

Starts `tiltrack ros controller` as its own process and, as the baseline measured in the same
run, an echo node (a process that answers each box with a zero Twist at once: DDS and rclpy
alone). This process feeds odometry, the tilt joint and boxes, and reports:
- in the node: box arrival (callback entry) to cmd_vel and tilt/velocity published, median
  and 99th percentile (the node's own --stats);
- round trip: box published here to its cmd_vel received here, for the controller and the
  echo node, and their ratio;
- sustained rate: boxes answered per second when each box is sent as soon as the last was
  answered (ping-pong), and when boxes are sent at 1 kHz without waiting (flood);
- at a camera's pace: boxes at 30 Hz for 10 s to a fresh node, its own box-to-commands time
  and the round trips (the node idles between boxes, as on a robot).
Needs the ros extra.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def echo_node(domain: int) -> None:
    """The baseline: a node that answers every box on target/roi with a Twist on cmd_vel."""
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import RegionOfInterest

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("echo", context=context)
    pub = node.create_publisher(Twist, "cmd_vel", 10)
    node.create_subscription(RegionOfInterest, "target/roi", lambda m: pub.publish(Twist()),
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    print("tracking on (echo)", flush=True)
    try:
        rclpy.spin(node, executor=rclpy.executors.SingleThreadedExecutor(context=context))
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown(context=context)


class Feeder:
    """Publishes odometry, joint states and boxes; times the answers on cmd_vel."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState, RegionOfInterest

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("feeder", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.odom = self.node.create_publisher(Odometry, "odom", 10)
        self.joint = self.node.create_publisher(JointState, "joint_states", 10)
        self.roi = self.node.create_publisher(RegionOfInterest, "target/roi", 10)
        self.answers: list[float] = []
        self.node.create_subscription(Twist, "cmd_vel", lambda m: self.answers.append(
            time.perf_counter()) if m.linear.x != 0.0 or m.angular.z != 0.0 or self.echo
            else None, 100)
        self.echo = False
        self.box = RegionOfInterest(x_offset=180, y_offset=90, width=30, height=32)

    def feed_state(self) -> None:
        from tiltrack.ros.convert import joint_state_message, odometry_message, time_from_seconds

        stamp = time_from_seconds(time.time())
        self.odom.publish(odometry_message(0.0, 0.0, 0.0, 0.0, 0.0, stamp))
        self.joint.publish(joint_state_message("tilt_joint", 0.1, 0.0, stamp))

    def spin_for(self, seconds: float) -> None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self.executor.spin_once(timeout_sec=0.001)

    def wait_connected(self) -> None:
        end = time.monotonic() + 30
        while self.roi.get_subscription_count() == 0 and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        self.spin_for(0.5)

    def round_trip(self) -> float | None:
        """One box sent, waited for (up to 1 s): its round trip [s], or None unanswered."""
        have = len(self.answers)
        sent = time.perf_counter()
        self.roi.publish(self.box)
        while len(self.answers) == have and time.perf_counter() - sent < 1.0:
            self.executor.spin_once(timeout_sec=0.0005)
        return self.answers[have] - sent if len(self.answers) > have else None

    def ping_pong(self, n: int) -> tuple[list[float], float]:
        """Round trips of n boxes, each sent when the last was answered; and the rate."""
        trips = []
        start = time.perf_counter()
        for k in range(n):
            if k % 10 == 0:
                self.feed_state()
            trip = self.round_trip()
            if trip is not None:
                trips.append(trip)
        return trips, len(trips) / (time.perf_counter() - start)

    def flood(self, rate: float, seconds: float) -> tuple[int, int, float]:
        """Boxes sent at `rate` for `seconds`: (sent, answered, answers per second)."""
        have = len(self.answers)
        start = time.perf_counter()
        sent = 0
        while (now := time.perf_counter()) - start < seconds:
            if sent < (now - start) * rate:
                if sent % 50 == 0:
                    self.feed_state()
                self.roi.publish(self.box)
                sent += 1
            self.executor.spin_once(timeout_sec=0.0)
        self.spin_for(0.5)
        answered = len(self.answers) - have
        return sent, answered, answered / seconds

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _start(args: list[str], domain: int, log: Path) -> subprocess.Popen[bytes]:
    env = os.environ | {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE":
                        "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, *args], env=env, stdout=out,
                                stderr=subprocess.STDOUT)


def _wait_ready(log: Path) -> None:
    end = time.monotonic() + 60
    while "tracking on" not in (log.read_text() if log.exists() else ""):
        if time.monotonic() > end:
            raise RuntimeError(f"node not ready:\n{log.read_text()}")
        time.sleep(0.05)


def measure(node_args: list[str], domain: int, boxes: int, echo: bool, folder: Path
            ) -> dict[str, Any]:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    log = folder / f"{'echo' if echo else 'controller'}.log"
    process = _start(node_args, domain, log)
    feeder = Feeder(domain)
    feeder.echo = echo
    try:
        _wait_ready(log)
        feeder.wait_connected()
        feeder.feed_state()
        feeder.spin_for(0.2)
        feeder.ping_pong(50)  # warm up
        trips, rate = feeder.ping_pong(boxes)
        sent, answered, flood_rate = feeder.flood(1000.0, 3.0)
    finally:
        feeder.close()
        process.terminate()
        process.wait(20)
    from tiltrack.ros.main import latency_stats

    return {"round_trip": latency_stats(trips), "ping_pong_per_s": rate,
            "flood": {"sent": sent, "answered": answered, "answers_per_s": flood_rate}}


def measure_paced(domain: int, folder: Path, rate: float, seconds: float,
                  node_options: tuple[str, ...] = (), tag: str = "paced") -> dict[str, Any]:
    """The controller fed boxes at a camera's `rate` [Hz] (and the odometry and joint with
    each): its own box-to-commands time (a fresh node's --stats: these boxes only) and the
    round trips, at the pace a robot's camera sets rather than as fast as it answers.
    `node_options` go to `ros controller` (`--record F`)."""
    stats_file = folder / f"{tag}_stats.json"
    log = folder / f"{tag}.log"
    process = _start(["-m", "tiltrack.cli", "ros", "controller", "--stats", str(stats_file),
                      *node_options], domain, log)
    feeder = Feeder(domain)
    trips = []
    try:
        _wait_ready(log)
        feeder.wait_connected()
        feeder.ping_pong(50)  # warm up (the first steps page the code in)
        start = time.perf_counter()
        for k in range(int(rate * seconds)):
            due = start + k / rate
            while time.perf_counter() < due:
                feeder.executor.spin_once(timeout_sec=max(0.0, due - time.perf_counter()))
            feeder.feed_state()
            trip = feeder.round_trip()
            if trip is not None:
                trips.append(trip)
    finally:
        feeder.close()
        process.terminate()
        process.wait(20)
    from tiltrack.ros.main import latency_stats

    return {"rate_hz": rate, "in_node": json.loads(stats_file.read_text()),
            "round_trip": latency_stats(trips)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    parser.add_argument("--boxes", type=int, default=2000, help="boxes per ping-pong run")
    parser.add_argument("--echo-node", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.echo_node is not None:
        echo_node(args.echo_node)
        return
    domain = 1 + os.getpid() % 100
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        stats_file = folder / "stats.json"
        controller = measure(["-m", "tiltrack.cli", "ros", "controller", "--stats",
                              str(stats_file)], domain, args.boxes, False, folder)
        in_node = json.loads(stats_file.read_text())
        echo = measure([str(Path(__file__).resolve()), "--echo-node", str(domain)], domain,
                       args.boxes, True, folder)
        paced = measure_paced(domain, folder, 30.0, 10.0)
    out = {"in_node": in_node, "controller": controller, "echo_baseline": echo,
           "round_trip_ratio_median": controller["round_trip"]["median_ms"]
           / echo["round_trip"]["median_ms"], "paced_30_hz": paced}
    c, e = controller, echo
    print(f"in the node, box to commands: median {in_node['median_ms']:.3f} ms, "
          f"p99 {in_node['p99_ms']:.3f} ms ({in_node['count']} boxes)")
    for name, r in (("controller", c), ("echo node", e)):
        rt = r["round_trip"]
        print(f"{name:10s}: round trip median {rt['median_ms']:.3f} ms, p99 {rt['p99_ms']:.3f} ms;"
              f" ping-pong {r['ping_pong_per_s']:.0f} boxes/s; flood at 1 kHz: "
              f"{r['flood']['answers_per_s']:.0f} answers/s "
              f"({r['flood']['answered']}/{r['flood']['sent']})")
    print(f"round trip, controller / echo: x{out['round_trip_ratio_median']:.2f}")
    pn, pr = paced["in_node"], paced["round_trip"]
    print(f"at a camera's 30 Hz: in the node median {pn['median_ms']:.3f} ms, p99 "
          f"{pn['p99_ms']:.3f} ms ({pn['count']} boxes); round trip median "
          f"{pr['median_ms']:.3f} ms, p99 {pr['p99_ms']:.3f} ms")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
