"""The trace's and the summary's columns (declared once), and the target's motion as the
compiled loop reads it."""

import numpy as np
from numpy.typing import NDArray

from tiltrack.model.kinematics import diff_drive_motion, unicycle_from_wheels
from tiltrack.params import Target

TRACE_COLUMNS = (
    "t", "robot_z", "robot_x", "robot_theta", "tilt",
    "target_x", "target_y", "target_z", "target_vx", "target_vy", "target_vz",
    "x_i", "y_i", "d_x", "v", "w", "w_t", "si", "det_b",
    "target_vx_est", "target_vy_est", "target_vz_est", "x_i_meas", "y_i_meas", "d_x_meas",
    "wheel_r", "wheel_l", "status", "mode", "noise_px_est",
    "odom_z", "odom_x", "odom_theta",
)
"""Columns of a trace row: the true state at the control step and the exact features there; the
command (v, w, w_t) the controller computed, held until the next step, with the SI and det B_i
it saw; the target velocity it used as feed-forward; the features as it measured them (NaN when
no detection arrived); the wheel speeds actually applied; the status and the mode; the pixel
noise its filter assumed (its online estimate; NaN without a filter); the robot's pose as its
odometry has it (its encoders through the nominal wheel base; the truth's in an exact world).
New columns are appended, so a trace recorded earlier holds the first ones."""
INTEGER_COLUMNS = ("status", "mode")
COL = {name: i for i, name in enumerate(TRACE_COLUMNS)}

METRIC_COLUMNS = (
    "rms_error_px", "max_error_px", "in_view", "losses", "time_lost_s", "settling_time_s",
    "effort_v_m", "effort_w_rad", "effort_wt_rad", "max_wheel_speed", "failed",
    "tail_offset_px", "converged", "lost",
)
"""A trial's metrics, tallied by the loop (`tiltrack.sim.tally` defines each)."""
SUMMARY_COLUMNS = ("e_x", "e_y", "e_d", "min_si", "stopped_steps", "v", "w", "w_t",
                   *METRIC_COLUMNS)
"""Per-trial summary kept by the kernel even without a trace: final image errors, minimum SI,
count of steps with a stopped robot, the final command, and the trial's metrics."""


def waypoint_table(target: Target) -> NDArray[np.float64]:
    """Rows (z, x, y, cumulative length) of a target's path, from its start (`target_state`)."""
    start = (target.z, target.x, target.y)
    points = [start, *(p if len(p) == 3 else (p[0], p[1], target.y) for p in target.waypoints)]
    if target.motion == "waypoints" and target.loop:
        points.append(start)
    table = np.zeros((len(points), 4))
    table[:, :3] = points
    table[1:, 3] = np.cumsum(np.linalg.norm(np.diff(table[:, :3], axis=0), axis=1))
    return table


def target_motion(target: Target) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The target's start (x, y, z, heading) and motion parameters, as `target_state` takes them.

    Parameters
    ----------
    target : Target
        The target.

    Returns
    -------
    start : ndarray, shape (4,)
    motion : ndarray, shape (5,)
        constant_velocity: (v_x, v_y, v_z, 0, 0); diff_drive: `diff_drive_motion` of
        the wheel speeds' (v, w); waypoints: (speed, loop, 0, 0, 0); static: zeros.
    """
    start = np.array([target.x, target.y, target.z, target.heading])
    motion = np.zeros(5)
    if target.motion == "constant_velocity":
        motion[:3] = target.velocity
    elif target.motion == "diff_drive":
        v, w = unicycle_from_wheels(target.wheel_right, target.wheel_left, target.wheel_base)
        motion = diff_drive_motion(v, w, target.heading)
    elif target.motion == "waypoints":
        motion[:2] = target.speed, float(target.loop)
    return start, motion
