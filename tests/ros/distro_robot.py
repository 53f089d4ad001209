"""A robot on another ROS 2 distribution, for `make ros-interop`: run by that distribution's
rclpy, it publishes odometry, the tilt joint and a box to the right of the image's centre, at
30 Hz, and reports the commands that come back on cmd_vel. Exit 0 when they turn right."""

import sys
import time

import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState, RegionOfInterest

rclpy.init()
node = rclpy.create_node("interop_robot")
odom = node.create_publisher(Odometry, "odom", 10)
joints = node.create_publisher(JointState, "joint_states", 10)
roi = node.create_publisher(RegionOfInterest, "target/roi", 10)
got: list[Twist] = []
node.create_subscription(Twist, "cmd_vel", got.append, 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end and len(got) < 30:
    stamp = node.get_clock().now().to_msg()
    o = Odometry()
    o.header.stamp = stamp
    o.pose.pose.orientation.w = 1.0
    odom.publish(o)
    j = JointState(name=["tilt_joint"], position=[0.0])
    j.header.stamp = stamp
    joints.publish(j)
    # 35 px wide, its centre 40 px right of a 320 x 240 image's centre.
    roi.publish(RegionOfInterest(x_offset=182, y_offset=102, width=35, height=36))
    rclpy.spin_once(node, timeout_sec=1 / 30)
print(f"rclpy {sys.modules['rclpy'].__file__}: {len(got)} commands received; last angular.z "
      f"{got[-1].angular.z if got else float('nan'):+.4f} rad/s")
sys.exit(0 if len(got) >= 10 and got[-1].angular.z < 0 else 1)
