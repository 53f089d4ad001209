"""`make ros-interop`: this project's ROS 2 controller node (the ros extra's wheels) against a
robot on another distribution's wheels from PyPI (Jazzy's, in a venv of their own), over
loopback DDS.

    python tests/ros/distro_interop.py OTHER_PYTHON

OTHER_PYTHON is the other distribution's interpreter (`.venv-jazzy/bin/python`). It runs
`distro_robot.py` there: odometry, the tilt joint and a box right of the image's centre go
out, and the commands that come back must turn right. Exit 0 when they do.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent


def main() -> int:
    other = sys.argv[1]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(100 + os.getpid() % 100))
    # This interpreter's ROS wheels restart it at its start with their libraries on
    # LD_LIBRARY_PATH, and mark it done; the other distribution's interpreter must do its own.
    other_env = {k: v for k, v in env.items()
                 if k not in ("LD_LIBRARY_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")}
    versions = subprocess.run([other, "-c", "import importlib.metadata as m; "
                               "print(m.version('ros-rclpy'), m.version('ros-rmw-fastrtps-cpp'))"],
                              capture_output=True, text=True, env=other_env,
                              check=True).stdout.split()
    from importlib import metadata

    print(f"this controller: ros-rclpy {metadata.version('ros-rclpy')}, rmw_fastrtps_cpp "
          f"{metadata.version('ros-rmw-fastrtps-cpp')}; the robot: ros-rclpy {versions[0]}, "
          f"rmw_fastrtps_cpp {versions[1]}")
    controller = subprocess.Popen([sys.executable, "-m", "tiltrack.cli", "ros", "controller",
                                   "--duration", "40"], env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
    try:
        time.sleep(8)  # the node up (its kernels compiled: a first run takes longer)
        done = subprocess.run([other, str(HERE / "distro_robot.py"), "20"], env=other_env,
                              timeout=120)
        return done.returncode
    finally:
        controller.terminate()
        controller.wait(30)


if __name__ == "__main__":
    sys.exit(main())
