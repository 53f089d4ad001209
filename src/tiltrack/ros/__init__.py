"""ROS 2 nodes (the `ros` extra): the controller on a robot's topics, and the simulator.

- `tiltrack.ros.controller_node`: `tiltrack ros controller`, the compiled controller step of
  `tiltrack.control.controller` on `target/roi` (or `camera/image_raw`), `odom` and `joint_states`,
  commanding `cmd_vel` and `tilt/velocity`.
- `tiltrack.ros.sim_node`: `tiltrack ros sim SCENARIO`, a scenario's world (`tiltrack.sim.loop`)
  publishing what a robot would and obeying those commands; it also publishes `/clock`.
- `tiltrack.ros.convert`: messages to arrays and back, in REP 103's frames
  (`tiltrack.geometry`).

Their parameters are the controller's live settings, `tiltrack.control.settings` (no rclpy).
"""
