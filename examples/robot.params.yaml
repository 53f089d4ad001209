# ROS 2 parameters of `tiltrack ros controller` for a real robot:
#   tiltrack ros controller --detector blob --ros-args --params-file examples/robot.params.yaml
# Values for a small differential-drive base (a TurtleBot-sized robot) with a 640 x 480 USB
# camera on a hobby-servo tilt; replace each with your robot's (README: "Your robot").
# Every name is checked at start: a misspelt one or a wrong type stops the node with one line.
tiltrack_controller:
  ros__parameters:
    # The camera, from its calibration (camera_matrix: fx, fy, cx, cy).
    fx: 600.0
    fy: 600.0
    cx: 320.0
    cy: 240.0
    image_width: 640
    image_height: 480
    camera_dy: 0.05            # m, head centre (tilt axis) to the camera
    # The target: its width W, and where it should sit in the image (x_i, y_i, d_x) [px].
    # d_x = fx * W / distance: a 0.12 m ball kept 1.2 m away is 600 * 0.12 / 1.2 = 60 px.
    target_width: 0.12
    desired: [0.0, 0.0, 60.0]
    # The drive and the tilt joint: cmd_vel and tilt/velocity never ask for more.
    wheel_base: 0.16           # m
    max_wheel_speed: 0.2       # m/s, each wheel's rim
    max_wheel_accel: 0.5       # m/s^2
    tilt_min: -0.6             # rad, the servo's end stops
    tilt_max: 0.9
    max_tilt_rate: 1.0         # rad/s
    # Gains (Table I's) and the loss and watchdog times.
    rho: [0.0625, 0.125, 0.0625]
    beta: [5.0, 6.0, 4.0]
    loss_timeout: 0.5          # s without an accepted detection: coast on the prediction (up to
                               # coast_horizon), then lost: ramp down, search
    watchdog_timeout: 1.0      # s without a box or odometry: zero commands
    detection_latency: 0.05    # s from capture to the box's arrival
    control_rate: 30.0         # Hz, the camera's frame rate
    tilt_joint: tilt_joint
    # Frames are stepped with the odometry and tilt at their capture stamp; wait this long for
    # them (s, ROS time and wall time) before predicting them.
    sync_timeout: 0.1
    # ROS 2 Jazzy's diff_drive_controller takes TwistStamped on cmd_vel; most other bases Twist.
    cmd_vel_stamped: false
    # Best effort takes a sensor driver's samples as they come (a lost one is replaced by the
    # next); reliable is for lock step. Read only after start.
    input_reliability: best_effort
