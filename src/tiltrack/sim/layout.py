"""Packing of scenarios into the flat arrays the compiled kernel reads.

One row of floats per trial; the column indices below are compile-time constants in the kernel.
The plant's parameters (truth) and the controller's (belief) have separate columns, equal today.
"""

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from tiltrack.model.kinematics import MOTION_CODES, unicycle_from_wheels
from tiltrack.params import ParameterError, Scenario, Target

# Plant (true) parameters.
FX, FY, DY, WIDTH = 0, 1, 2, 3
# Controller (nominal) parameters.
CTL_FX, CTL_FY, CTL_DY, CTL_WIDTH = 4, 5, 6, 7
RATE_X, RATE_Y, RATE_D = 8, 9, 10
DES_X, DES_Y, DES_D = 11, 12, 13
MIN_SI = 14
# Initial robot state.
ROBOT_Z, ROBOT_X, ROBOT_THETA, TILT = 15, 16, 17, 18
# Target: motion code, start (x, y, z, heading), motion parameters (5).
MOTION = 19
TARGET_START = 20  # 4 entries
TARGET_MOTION = 24  # 5 entries
WHEEL_BASE = 29
TILT_MIN, TILT_MAX = 30, 31
N_PARAMS = 32

TRACE_COLUMNS = (
    "t", "robot_z", "robot_x", "robot_theta", "tilt",
    "target_x", "target_y", "target_z", "target_vx", "target_vy", "target_vz",
    "x_i", "y_i", "d_x", "v", "w", "w_t", "si", "det_b",
    "target_vx_est", "target_vy_est", "target_vz_est", "x_i_meas", "y_i_meas", "d_x_meas",
    "wheel_r", "wheel_l", "status", "mode",
)
"""Columns of a trace row: the true state at the control step and the exact features there; the
command (v, w, w_t) the controller computed, held until the next step, with the SI and det B_i
it saw; the target velocity it used as feed-forward; the features as it measured them (NaN when
no detection arrived); the wheel speeds actually applied; the status and the mode."""
INTEGER_COLUMNS = ("status", "mode")
COL = {name: i for i, name in enumerate(TRACE_COLUMNS)}
# Column indices the kernel reads (plain ints: numba freezes them as constants).
COL_X_I, COL_Y_I, COL_D_X = (TRACE_COLUMNS.index(n) for n in ("x_i", "y_i", "d_x"))
COL_V, COL_W, COL_W_T = (TRACE_COLUMNS.index(n) for n in ("v", "w", "w_t"))
COL_SI, COL_STATUS = TRACE_COLUMNS.index("si"), TRACE_COLUMNS.index("status")

SUMMARY_COLUMNS = ("e_x", "e_y", "e_d", "min_si", "stopped_steps", "v", "w", "w_t")
"""Per-trial summary kept by the kernel even without a trace: final image errors, minimum SI,
count of steps with a stopped robot, and the final command."""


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


def pack_scenario(scenario: Scenario) -> NDArray[np.float64]:
    """One kernel parameter row for a scenario."""
    cam, rob, tgt, ctl = scenario.camera, scenario.robot, scenario.target, scenario.controller
    row = np.zeros(N_PARAMS)
    row[[FX, FY, DY, WIDTH]] = cam.fx, cam.fy, cam.dy, tgt.width
    row[[CTL_FX, CTL_FY, CTL_DY, CTL_WIDTH]] = cam.fx, cam.fy, cam.dy, tgt.width
    row[[RATE_X, RATE_Y, RATE_D]] = ctl.rates
    row[[DES_X, DES_Y, DES_D]] = ctl.desired
    row[MIN_SI] = ctl.min_si
    row[WHEEL_BASE] = rob.wheel_base
    row[TILT_MIN], row[TILT_MAX] = scenario.actuators.tilt_min, scenario.actuators.tilt_max
    row[[ROBOT_Z, ROBOT_X, ROBOT_THETA, TILT]] = rob.z, rob.x, rob.theta, rob.tilt
    row[MOTION] = MOTION_CODES[tgt.motion]
    row[TARGET_START:TARGET_START + 4] = tgt.x, tgt.y, tgt.z, tgt.heading
    motion = row[TARGET_MOTION:TARGET_MOTION + 5]
    if tgt.motion == "constant_velocity":
        motion[:3] = tgt.velocity
    elif tgt.motion == "diff_drive":
        motion[:2] = unicycle_from_wheels(tgt.wheel_right, tgt.wheel_left, tgt.wheel_base)
    elif tgt.motion == "waypoints":
        motion[:2] = tgt.speed, float(tgt.loop)
    return row


def pack_batch(scenarios: Sequence[Scenario]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Parameter rows and the shared waypoint table for a batch.

    All scenarios of a batch share the simulation settings and the target's path.
    """
    if not scenarios:
        raise ParameterError("batch: must hold at least one scenario (got 0)")
    first = scenarios[0]
    table = waypoint_table(first.target)
    for s in scenarios[1:]:
        if s.simulation != first.simulation:
            raise ParameterError("batch: all trials must share the [simulation] settings")
        if s.target.motion == "waypoints" and not np.array_equal(waypoint_table(s.target), table):
            raise ParameterError("batch: all trials must share the target's waypoint path")
    params = np.stack([pack_scenario(s) for s in scenarios])
    return params, table
