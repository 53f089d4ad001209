"""Helpers of the ROS 2 tests: a loopback-only domain per test, node processes, a probe node."""

import itertools
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tiltrack.ros.soak import LOCKSTEP_PARAMETERS

_domains = itertools.count()

UNLIMITED = ("-p", "max_wheel_speed:=.inf", "-p", "max_wheel_accel:=.inf", "-p",
             "max_tilt_rate:=.inf", "-p", "tilt_min:=-1.5", "-p", "tilt_max:=1.5")
"""The controller node's limits given as the pure loop's (none, and `Actuators`' end stops):
without them the node starts with a robot's safe defaults."""

STAMPED = LOCKSTEP_PARAMETERS
"""The controller in lock step with the simulator: each step taken with its own stamped inputs,
whatever order DDS delivers them in, none of them lost (`tiltrack.ros.soak`)."""


def fresh_domain() -> int:
    """A ROS_DOMAIN_ID for one test: unique within the run, spread over runs by the pid; under
    pytest-xdist each worker draws from a range of its own (ids 1-100 split between them), so
    no two workers' nodes ever share a domain."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw"))
    span = 100 // workers
    return 1 + worker * span + (os.getpid() * 13 + next(_domains)) % span


def ros_env(domain: int) -> dict[str, str]:
    """The environment of a node process: discovery on loopback only, in `domain`."""
    return os.environ | {"ROS_DOMAIN_ID": str(domain),
                         "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                         "PYTHONUNBUFFERED": "1"}


def start(args: list[str], domain: int, log: Path) -> subprocess.Popen[bytes]:
    """Start `tiltrack ARGS` as its own process, its output to `log`."""
    with log.open("wb") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen([sys.executable, "-m", "tiltrack.cli", *args],
                                env=ros_env(domain), stdout=out, stderr=subprocess.STDOUT)


def wait_for_line(log: Path, text: str, timeout: float) -> None:
    """Wait until `text` appears in a process's log."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in {log} after {timeout} s:\n{log.read_text()}")


def stop(process: subprocess.Popen[bytes], timeout: float = 10.0) -> int:
    """SIGTERM a node process and wait for it."""
    if process.poll() is None:
        process.terminate()
    return process.wait(timeout)


class Probe:
    """A node in the test process: subscriptions that log (arrival time, message)."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list[tuple[float, Any]]] = {}

    def listen(self, msg_type: Any, topic: str) -> list[tuple[float, Any]]:
        from rclpy.qos import QoSProfile

        log: list[tuple[float, Any]] = self.received.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic,
                                      lambda m: log.append((time.monotonic(), m)),
                                      QoSProfile(depth=100))
        return log

    def wait_for_publisher(self, topic: str, timeout: float = 60.0) -> None:
        """Spin until discovery shows a publisher of `topic` (a node's, started before): its
        messages from then on reach this probe's subscription, however loaded the machine."""
        assert self.spin_until(lambda: self.node.count_publishers(topic) > 0, timeout), topic

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not done():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
