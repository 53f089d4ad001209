"""The one closed loop, compiled: world, sensing, controller, actuators, and the world again.

Per trial and control step k (t = k dt), design notes sec. 4:
1. the world (true parameters): the target's closed-form state and the exact features (eq. 2);
2. sensing: the controller's principal point, noise, outliers, drops, occlusions, whole-pixel
   boxes and latency (`tiltrack.sensing` draws the random part up front, per trial);
3. the controller step (`tiltrack.control.controller.controller_step`);
4. the actuators: wheel speeds through the nominal wheel base, the robot's own limits and
   quantization, the plant through the true wheel base; the odometry through the nominal one;
   the tilt joint (`tiltrack.actuation`);
5. the trace row (`TRACE_ROW`, named columns) and the plant over the period: the exact arc under
   the zero-order hold, or RK4 with the law of eq. 12 at every stage ('continuous', ideal runs).
The ideal loop is this loop with every effect off. Trials run in parallel (numba prange); their
state is kept in structured records between calls, so the loop can run in chunks of steps
(progress, Ctrl-C), and step by step around a camera or an outside controller in Python
(`ClosedLoop.step_around`: the same phases, compiled as `_sense_batch`, `_deliver_batch`,
`_control_batch` and `_actuate_batch`).
"""

import math
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numba
import numpy as np
from numba import prange
from numba.extending import register_jitable
from numpy.typing import NDArray

from tiltrack import actuation, sensing
from tiltrack._jit import Record, Vector, compiled_kernel, is_cached
from tiltrack.actuation import limit_wheels, quantize_speed, tilt_after
from tiltrack.control.controller import (
    NOMINAL,
    SOURCES,
    STEP_OUTPUT,
    controller_params,
    controller_step,
    initial_controller_state,
)
from tiltrack.control.modes import STATUS_OK
from tiltrack.control.tsai_song import law_accepted, tsai_song_law
from tiltrack.extras import install_hint
from tiltrack.model.kinematics import (
    MOTION_CODES,
    target_state,
    unicycle_arc,
    unicycle_arc_turned,
    unicycle_from_wheels,
    wheels_from_unicycle,
)
from tiltrack.model.projection import (
    MIN_DEPTH,
    camera_coordinates,
    camera_coordinates_rotated,
    features_from_camera,
)
from tiltrack.params import MAX_LATENCY_FRAMES, ParameterError, Scenario, Simulation
from tiltrack.sensing import draw_sensing_into, occluded
from tiltrack.sim import layout as L  # noqa: N812
from tiltrack.sim import tally
from tiltrack.sim.result import RunInterrupted
from tiltrack.sim.tally import TALLY, final_steps, initial_tally, tally_close, tally_step
from tiltrack.sim.world import World, WorldStep, physics_world, scene_camera

__all__ = ["SUMMARY_ROW", "TRACE_ROW", "WORLD_PARAMS", "WORLD_STATE", "ClosedLoop", "Delivery",
           "KinematicWorld", "LoopArrays", "LoopController", "Timing", "kernels_cached",
           "run_loop", "trial_camera"]

TRACE_ROW = np.dtype([(name, "f8") for name in L.TRACE_COLUMNS])
"""One trace row with its columns named (`layout.TRACE_COLUMNS`); a trace of these rows views
as a float array of shape (rows, columns)."""
SUMMARY_ROW = np.dtype([(name, "f8") for name in L.SUMMARY_COLUMNS])
"""One trial's summary (`layout.SUMMARY_COLUMNS`)."""

@dataclass(frozen=True)
class Delivery:
    """The measurement that reaches an outside controller at a step, per trial.

    Attributes
    ----------
    features : ndarray, shape (n, 3)
        Measured (x_i, y_i, d_x) in the controller's pixel convention [px].
    valid : ndarray of bool, shape (n,)
        A detection arrived (False: a dropped frame, a miss, nothing yet).
    capture_time : ndarray, shape (n,)
        When its frame was captured [s]; earlier than the step's time under latency.
    capture_pose : ndarray, shape (n, 4)
        Odometry (z, x, theta) and tilt at the capture time.
    """

    features: NDArray[np.float64]
    valid: NDArray[np.bool_]
    capture_time: NDArray[np.float64]
    capture_pose: NDArray[np.float64]


class LoopController(Protocol):
    """What drives the simulated robot from outside: called once per period for all trials."""

    def step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
             tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]
             ) -> NDArray[np.void]:
        """The commands for this period: an array of `STEP_OUTPUT` records, one per trial
        (`tiltrack.control.controller`)."""
        ...


_HISTORY = MAX_LATENCY_FRAMES + 1  # frames the delayed measurements need

WORLD_PARAMS = np.dtype([
    ("fx", "f8"), ("fy", "f8"), ("cx", "f8"), ("cy", "f8"), ("width", "f8"), ("dy", "f8"),
    ("wheel_base", "f8"),              # the truth
    ("shift", "f8", (2,)),             # the controller's principal point minus the true one
    ("nominal", NOMINAL),              # what the controller believes (boxes, odometry)
    ("image_w", "f8"), ("image_h", "f8"),
    ("latency", "i8"),                 # [frames]
    ("whole_pixel", "?"),              # boxes with edges on whole pixels
    ("max_wheel_speed", "f8"), ("max_wheel_accel", "f8"), ("quantum", "f8"),
    ("error_feedback", "?"),           # the quantizer carries its rounding error
    ("max_tilt_rate", "f8"), ("tilt_min", "f8"), ("tilt_max", "f8"),
    ("start", "f8", (4,)),             # the robot's (z, x, theta, tilt)
    ("motion", "i8"), ("target_start", "f8", (4,)), ("target_motion", "f8", (5,)),
    ("n_waypoints", "i8"),             # rows of its waypoint table (`layout.waypoint_table`)
    ("desired", "f8", (3,)),
    ("final_from", "i8"),              # the first step of the last second (`tally.final_steps`)
])
"""The world of one trial: the true camera, target, robot and actuators, and the sensing."""

WORLD_STATE = np.dtype([
    ("rz", "f8"), ("rx", "f8"), ("th", "f8"), ("phi", "f8"),  # the plant
    ("sin_th", "f8"), ("cos_th", "f8"), ("sin_phi", "f8"), ("cos_phi", "f8"),  # this step's
    ("oz", "f8"), ("ox", "f8"), ("oth", "f8"),                # the odometry
    ("wheels", "f8", (2,)),            # the limited speeds of the last period (right, left)
    ("applied", "f8", (2,)),           # this period's speeds after quantization (right, left)
    ("residual", "f8", (2,)),          # the quantizer's carried error
    ("meas", "f8", (_HISTORY, 3)),     # ring buffers for the latency: the measured features,
    ("valid", "u1", (_HISTORY,)),      # whether they were a detection (numba: no bool arrays),
    ("pose", "f8", (_HISTORY, 4)),     # and the odometry and tilt at their capture
    ("target", "f8", (6,)),            # the target's state this step
    ("true_f", "f8", (3,)),            # the exact features this step (NaN: behind the camera)
    ("captured", "f8", (3,)),          # what the sensor gives this step
    ("wrong", "f8", (3,)),             # an outlier's box this step (a camera's too)
    ("detected", "?"),                 # it saw the target
    ("z", "f8", (3,)), ("delivered", "?"), ("t_cap", "f8"),  # what reaches the controller
    ("cap_pose", "f8", (4,)),
    ("min_si", "f8"), ("stopped", "f8"),
    ("tally", TALLY),                  # the trial's metrics so far (`tiltrack.sim.tally`)
])
"""What the world carries between steps, one record per trial."""


def world_params(scenarios: Sequence[Scenario], tables: Sequence[NDArray[np.float64]]
                 ) -> NDArray[np.void]:
    """The world of each scenario (its true parameters and sensing settings), with its target's
    waypoint table (`layout.waypoint_table`)."""
    out = np.zeros(len(scenarios), WORLD_PARAMS)
    for i, (s, table) in enumerate(zip(scenarios, tables, strict=True)):
        w, cam, act = out[i], s.camera, s.actuators
        nom = s.nominal.resolve(s.camera, s.robot, s.target)
        w["fx"], w["fy"], w["cx"], w["cy"], w["dy"] = cam.fx, cam.fy, cam.cx, cam.cy, cam.dy
        w["width"], w["wheel_base"] = s.target.width, s.robot.wheel_base
        w["shift"] = (cam.cx - nom["cx"], nom["cy"] - cam.cy)
        for name, value in nom.items():
            w["nominal"][name] = value
        w["image_w"], w["image_h"] = cam.image_width, cam.image_height
        w["latency"], w["whole_pixel"] = s.sensing.latency_frames, s.sensing.whole_pixel_box
        w["max_wheel_speed"], w["max_wheel_accel"] = act.max_wheel_speed, act.max_wheel_accel
        w["quantum"], w["error_feedback"] = act.wheel_quantum, act.quantizer == "error_feedback"
        w["max_tilt_rate"], w["tilt_min"], w["tilt_max"] = (act.max_tilt_rate, act.tilt_min,
                                                            act.tilt_max)
        w["start"] = (s.robot.z, s.robot.x, s.robot.theta, s.robot.tilt)
        w["motion"] = MOTION_CODES[s.target.motion]
        w["target_start"], w["target_motion"] = L.target_motion(s.target)
        w["n_waypoints"] = table.shape[0]
        w["desired"] = s.controller.desired
        w["final_from"] = final_steps(s.simulation.dt, s.simulation.n_steps)
    return out


def initial_world_state(params: NDArray[np.void]) -> NDArray[np.void]:
    """The world before the first step: the robot at its start, odometry exact."""
    state = np.zeros(params.shape[0], WORLD_STATE)
    for name, j in (("rz", 0), ("rx", 1), ("th", 2), ("phi", 3), ("oz", 0), ("ox", 1),
                    ("oth", 2)):
        state[name] = params["start"][:, j]
    state["min_si"] = np.inf
    initial_tally(state["tally"])
    return state


# --- the phases of a step, one trial each ------------------------------------------------------

@register_jitable
def _whole_pixel_features(f: Vector, wp: Record) -> Any:
    """`sensing.round_to_whole_pixels` for one box, in place (the controller's camera)."""
    nom = wp.nominal
    cx, cy, fx, fy = nom.cx, nom.cy, nom.fx, nom.fy
    height = f[2] * fy / fx
    left0 = cx + f[0] - 0.5 * f[2]
    top0 = cy - f[1] - 0.5 * height
    left = min(max(np.rint(left0), 0.0), wp.image_w - 1.0)
    top = min(max(np.rint(top0), 0.0), wp.image_h - 1.0)
    right = min(max(np.rint(left0 + f[2]), left + 1.0), wp.image_w)
    bottom = min(max(np.rint(top0 + height), top + 1.0), wp.image_h)
    f[0] = left + 0.5 * (right - left) - cx
    f[1] = cy - (top + 0.5 * (bottom - top))
    f[2] = right - left


class Timing(NamedTuple):
    """A batch's step settings, as the compiled phases take them."""

    dt: float          # the control period [s]
    n_steps: int
    substeps: int      # RK4 steps per period of the continuous hold
    continuous: bool   # the continuous hold (an ideal run)
    stride: int        # keep every stride-th trace row


class LoopArrays(NamedTuple):
    """Every array of a batch that the compiled phases read or write, one bundle (a new array
    is a new field here, not a new argument in each phase)."""

    world: Any         # WORLD_PARAMS, (n,)
    state: Any         # WORLD_STATE, (n,)
    ctrl_state: Any    # the controller's state (`controller.initial_controller_state`), (n,)
    ctrl_params: Any   # its parameters (`controller.controller_params`), (n,)
    output: Any        # STEP_OUTPUT, (n,)
    waypoints: Any     # (n, rows, 4): the targets' waypoint tables
    dropped: Any       # the pre-drawn sensing (`BatchDraws`), (n, steps or 1, ...)
    noise: Any
    outlier: Any
    offset: Any
    hidden: Any
    traces: Any        # TRACE_ROW, (n, rows)
    summary: Any       # SUMMARY_ROW, (n,)


@register_jitable
def _draw_row(k: int, a: Any) -> int:
    """The row of the pre-drawn sensing at step k (a batch without faults has one of zeros)."""
    return k if a.dropped.shape[1] > 1 else 0


@register_jitable
def _waypoints(a: Any, i: int) -> Any:
    return a.waypoints[i, :a.world[i].n_waypoints]


@register_jitable
def _kinematic_truth(t: float, wp: Record, ws: Record, waypoints: Vector) -> Any:
    """Step 1 in the kinematic world: the target's closed-form state and the exact features
    (eq. 2) from the plant's pose."""
    tgt = ws.target
    tgt[0], tgt[1], tgt[2], tgt[3], tgt[4], tgt[5] = target_state(
        t, wp.motion, wp.target_start, wp.target_motion, waypoints)
    # Kept for the plant's arc and the controller (its tilt is this one; its heading too while
    # the odometry is exact).
    ws.sin_th, ws.cos_th = math.sin(ws.th), math.cos(ws.th)
    ws.sin_phi, ws.cos_phi = math.sin(ws.phi), math.cos(ws.phi)
    x_c, y_c, z_c = camera_coordinates_rotated(ws.rz, ws.rx, ws.sin_th, ws.cos_th, ws.sin_phi,
                                               ws.cos_phi, tgt[0], tgt[1], tgt[2], wp.dy)
    tf = ws.true_f
    if z_c > MIN_DEPTH:
        tf[0], tf[1], tf[2] = features_from_camera(x_c, y_c, z_c, wp.fx, wp.fy, wp.width)
    else:
        tf[0], tf[1], tf[2] = np.nan, np.nan, np.nan


@register_jitable
def _sense(wp: Record, ws: Record, noise: Vector, outlier: Vector, offset: Vector,
           j: int) -> Any:
    """Step 2 up to the sensor: the captured box from the exact features (NaN: behind the
    camera), with row j of the trial's drawn faults (rows, not views of them, so that a step
    makes no array)."""
    tf = ws.true_f
    ahead = not np.isnan(tf[2])
    f0, f1, f2 = (tf[0], tf[1], tf[2]) if ahead else (0.0, 0.0, 0.0)
    u, v = wp.cx + f0, wp.cy - f1
    ws.detected = (ahead and u >= 0 and u <= wp.image_w and v >= 0 and v <= wp.image_h
                   and f2 > 0)
    # The detection in the controller's pixel convention (its own principal point).
    c = ws.captured
    c[0] = f0 + wp.shift[0] + noise[j, 0]
    c[1] = f1 + wp.shift[1] + noise[j, 1]
    c[2] = f2 + noise[j, 2]
    ws.wrong[0] = c[0] + offset[j, 0]
    ws.wrong[1] = c[1] + offset[j, 1]
    ws.wrong[2] = f2 * offset[j, 2]
    if outlier[j]:
        c[0], c[1], c[2] = ws.wrong[0], ws.wrong[1], ws.wrong[2]
    c[2] = max(c[2], 1.0)  # a box is at least a pixel wide


@register_jitable
def _deliver(k: int, t: float, dt: float, wp: Record, ws: Record, dropped: Vector,
             hidden: Vector) -> Any:
    """Step 2's end: whole pixels, the latency's ring buffer, what reaches the controller."""
    if wp.whole_pixel:
        _whole_pixel_features(ws.captured, wp)
    slot = k % _HISTORY
    for i in range(3):
        ws.meas[slot, i] = ws.captured[i]
    ws.valid[slot] = ws.detected and not dropped and not hidden
    ws.pose[slot, 0], ws.pose[slot, 1], ws.pose[slot, 2] = ws.oz, ws.ox, ws.oth
    ws.pose[slot, 3] = ws.phi
    src = k - wp.latency
    arrived = src >= 0
    src = max(src, 0)
    s = src % _HISTORY
    for i in range(3):
        ws.z[i] = ws.meas[s, i]
    for i in range(4):
        ws.cap_pose[i] = ws.pose[s, i]
    ws.delivered = arrived and ws.valid[s]
    ws.t_cap = src * dt


@register_jitable
def _control(t: float, dt: float, wp: Record, ws: Record, cs: Record, cp: Record,
             out: Record) -> Any:
    """Step 3: the controller, from the delivery, the odometry and the tilt."""
    if ws.oth == ws.th:
        sin_oth, cos_oth = ws.sin_th, ws.cos_th
    else:
        sin_oth, cos_oth = math.sin(ws.oth), math.cos(ws.oth)
    controller_step(cs, cp, t, dt, ws.z, ws.delivered, ws.t_cap, ws.cap_pose, ws.oz, ws.ox,
                    ws.oth, ws.phi, sin_oth, cos_oth, ws.sin_phi, ws.cos_phi, ws.target[3:6],
                    out)


@register_jitable
def _ideal_rates(t: float, wp: Record, cp: Record, waypoints: Vector, rz: float, rx: float,
                 th: float, phi: float) -> Any:
    """The law of eq. 12 on the exact features at a state (the continuous hold's RK4 stages):
    (v, w, w_t), zero where it is refused or the target is closer than `MIN_DEPTH`."""
    tx, ty, tz, tvx, tvy, tvz = target_state(t, wp.motion, wp.target_start, wp.target_motion,
                                             waypoints)
    x_c, y_c, z_c = camera_coordinates(rz, rx, th, phi, tx, ty, tz, wp.dy)
    if not z_c > MIN_DEPTH:
        return 0.0, 0.0, 0.0
    x_i, y_i, d_x = features_from_camera(x_c, y_c, z_c, wp.fx, wp.fy, wp.width)
    law, nom = cp.law, cp.nominal
    v, w, w_t, _, si = tsai_song_law(
        x_i, y_i, d_x, phi, th, tvx, tvy, tvz, law.desired[0], law.desired[1], law.desired[2],
        law.rates[0], law.rates[1], law.rates[2], nom.fx, nom.fy, nom.width, nom.dy)
    if not law_accepted(v, w, w_t, si, law.min_si):
        return 0.0, 0.0, 0.0
    return v, w, w_t


@register_jitable
def _rk4_period(t0: float, dt: float, substeps: int, wp: Record, cp: Record, waypoints: Vector,
                ws: Record) -> Any:
    """The plant over one period with the law evaluated continuously (RK4 stages)."""
    h = dt / substeps
    rz, rx, th, phi = ws.rz, ws.rx, ws.th, ws.phi
    k = np.zeros((4, 4))
    for j in range(substeps):
        t = t0 + j * h
        for stage in range(4):
            step = 0.0 if stage == 0 else (h if stage == 3 else 0.5 * h)
            prev = 0 if stage == 0 else stage - 1
            s_z, s_x = rz + step * k[prev, 0], rx + step * k[prev, 1]
            s_th, s_phi = th + step * k[prev, 2], phi + step * k[prev, 3]
            v, w, w_t = _ideal_rates(t + step, wp, cp, waypoints, s_z, s_x, s_th, s_phi)
            k[stage, 0], k[stage, 1] = v * np.cos(s_th), v * np.sin(s_th)
            k[stage, 2], k[stage, 3] = w, w_t
        rz += h / 6.0 * (k[0, 0] + 2.0 * k[1, 0] + 2.0 * k[2, 0] + k[3, 0])
        rx += h / 6.0 * (k[0, 1] + 2.0 * k[1, 1] + 2.0 * k[2, 1] + k[3, 1])
        th += h / 6.0 * (k[0, 2] + 2.0 * k[1, 2] + 2.0 * k[2, 2] + k[3, 2])
        phi += h / 6.0 * (k[0, 3] + 2.0 * k[1, 3] + 2.0 * k[2, 3] + k[3, 3])
    ws.rz, ws.rx, ws.th, ws.phi = rz, rx, th, phi


@register_jitable
def _apply(k: int, t: float, tm: Timing, wp: Record, ws: Record, out: Record, trace: Vector,
           summary: Record) -> Any:
    """Step 4 and the trace: the wheel speeds through the nominal wheel base, the robot's
    limits and quantization (`applied`), the trace row and the tally."""
    u, dt = out.command, tm.dt
    right, left = wheels_from_unicycle(u[0], u[1], wp.nominal.wheel_base)
    right, left = limit_wheels(right, left, ws.wheels[0], ws.wheels[1], wp.max_wheel_speed,
                               wp.max_wheel_accel, dt, False)
    ws.wheels[0], ws.wheels[1] = right, left
    ws.applied[0], ws.residual[0] = quantize_speed(right, wp.quantum, ws.residual[0],
                                                   wp.error_feedback, wp.max_wheel_speed)
    ws.applied[1], ws.residual[1] = quantize_speed(left, wp.quantum, ws.residual[1],
                                                   wp.error_feedback, wp.max_wheel_speed)
    right_q, left_q = ws.applied[0], ws.applied[1]
    ws.min_si = np.fmin(ws.min_si, out.si)
    if out.status != STATUS_OK:
        ws.stopped += 1.0
    if k % tm.stride == 0 and k // tm.stride < trace.shape[0]:
        _record(trace[k // tm.stride], t, ws, out, right_q, left_q)
    tally_step(ws.tally, k, t, dt, tm.n_steps, wp.final_from, wp.image_w, wp.image_h, wp.cx,
               wp.cy, wp.desired, ws.true_f, u, out.mode, right_q, left_q)
    if k == tm.n_steps - 1:
        _summarize(summary, wp, ws, out)
        tally_close(ws.tally, summary, dt, tm.n_steps)


@register_jitable
def _odometry(wp: Record, ws: Record, right: float, left: float, dt: float, exact: bool,
              z: float, x: float, th: float) -> Any:
    """The odometry over the period from the wheel speeds its encoders give, through the
    nominal wheel base; `exact`: the plant moved by the same arc from the same pose, to
    (z, x, th) (the same numbers, without their rounding)."""
    if exact:
        ws.oz, ws.ox, ws.oth = z, x, th
    else:
        v_odo, w_odo = unicycle_from_wheels(right, left, wp.nominal.wheel_base)
        ws.oz, ws.ox, ws.oth = unicycle_arc(ws.oz, ws.ox, ws.oth, v_odo, w_odo, dt)


@register_jitable
def _kinematic_advance(t: float, tm: Timing, wp: Record, ws: Record, cp: Record,
                       out: Record, waypoints: Vector) -> Any:
    """Step 5 in the kinematic world: the plant over the period (eq. 1 through the true wheel
    base: the exact arc under the zero-order hold, or RK4 with the law of eq. 12 at every
    stage) and the tilt joint; then the odometry."""
    dt = tm.dt
    if tm.continuous:
        # An ideal run: exact parameters, so the odometry is the plant.
        _rk4_period(t, dt, tm.substeps, wp, cp, waypoints, ws)
        ws.oz, ws.ox, ws.oth = ws.rz, ws.rx, ws.th
        return
    right, left = ws.applied[0], ws.applied[1]
    v_true, w_true = unicycle_from_wheels(right, left, wp.wheel_base)
    v_odo, w_odo = unicycle_from_wheels(right, left, wp.nominal.wheel_base)
    rz, rx, th = ws.rz, ws.rx, ws.th
    ws.rz, ws.rx, ws.th = unicycle_arc_turned(rz, rx, th, ws.sin_th, ws.cos_th, v_true, w_true,
                                              dt)
    ws.phi = tilt_after(ws.phi, out.command[2], wp.max_tilt_rate, wp.tilt_min, wp.tilt_max, dt)
    _odometry(wp, ws, right, left, dt, v_odo == v_true and w_odo == w_true and ws.oz == rz
              and ws.ox == rx and ws.oth == th, ws.rz, ws.rx, ws.th)


@register_jitable
def _record(row: Record, t: float, ws: Record, out: Record, wheel_r: float, wheel_l: float) -> Any:
    """The trace row at a step: the true state and features, the command, what the
    controller saw and measured, the wheels, the odometry."""
    row.t, row.robot_z, row.robot_x, row.robot_theta, row.tilt = t, ws.rz, ws.rx, ws.th, ws.phi
    row.target_x, row.target_y, row.target_z = ws.target[0], ws.target[1], ws.target[2]
    row.target_vx, row.target_vy, row.target_vz = ws.target[3], ws.target[4], ws.target[5]
    row.x_i, row.y_i, row.d_x = ws.true_f[0], ws.true_f[1], ws.true_f[2]
    row.v, row.w, row.w_t = out.command[0], out.command[1], out.command[2]
    row.si, row.det_b = out.si, out.det_b
    row.target_vx_est, row.target_vy_est = out.velocity[0], out.velocity[1]
    row.target_vz_est = out.velocity[2]
    row.x_i_meas = ws.z[0] if ws.delivered else np.nan
    row.y_i_meas = ws.z[1] if ws.delivered else np.nan
    row.d_x_meas = ws.z[2] if ws.delivered else np.nan
    row.wheel_r, row.wheel_l = wheel_r, wheel_l
    row.status, row.mode = float(out.status), float(out.mode)
    row.noise_px_est = out.noise_px
    row.odom_z, row.odom_x, row.odom_theta = ws.oz, ws.ox, ws.oth


@register_jitable
def _summarize(summary: Record, wp: Record, ws: Record, out: Record) -> Any:
    """The trial's summary at its last step: final image errors, minimum SI, stopped steps,
    final command."""
    summary.e_x = wp.desired[0] - ws.true_f[0]
    summary.e_y = wp.desired[1] - ws.true_f[1]
    summary.e_d = wp.desired[2] - ws.true_f[2]
    summary.min_si, summary.stopped_steps = ws.min_si, ws.stopped
    summary.v, summary.w, summary.w_t = out.command[0], out.command[1], out.command[2]


@register_jitable
def _steps(k0: int, k1: int, tm: Timing, a: LoopArrays, i: int) -> Any:
    """Steps k0 .. k1 - 1 of trial i in the kinematic world, every phase compiled."""
    wp, ws, cs, cp, out = a.world[i], a.state[i], a.ctrl_state[i], a.ctrl_params[i], a.output[i]
    waypoints = _waypoints(a, i)
    for k in range(k0, k1):
        t = k * tm.dt
        j = _draw_row(k, a)
        _kinematic_truth(t, wp, ws, waypoints)
        _sense(wp, ws, a.noise[i], a.outlier[i], a.offset[i], j)
        _deliver(k, t, tm.dt, wp, ws, a.dropped[i, j], a.hidden[i, j])
        _control(t, tm.dt, wp, ws, cs, cp, out)
        _apply(k, t, tm, wp, ws, out, a.traces[i], a.summary[i])
        _kinematic_advance(t, tm, wp, ws, cp, out, waypoints)


_SOURCES = (*SOURCES, actuation, sensing, L, tally, sys.modules[__name__])
_kernel = compiled_kernel(*_SOURCES)
_parallel = compiled_kernel(*_SOURCES, parallel=True)


@_parallel
def _run_steps(k0: int, k1: int, tm: Timing, a: LoopArrays) -> None:
    for i in prange(a.world.shape[0]):
        _steps(k0, k1, tm, a, i)


# The phases one step at a time, for all trials, with Python between them (a camera, an
# outside controller, a world that is not compiled).

@_kernel
def _truth_batch(k: int, tm: Timing, a: LoopArrays) -> None:
    for i in range(a.world.shape[0]):
        _kinematic_truth(k * tm.dt, a.world[i], a.state[i], _waypoints(a, i))


@_kernel
def _sense_batch(k: int, a: LoopArrays) -> None:
    j = _draw_row(k, a)
    for i in range(a.world.shape[0]):
        _sense(a.world[i], a.state[i], a.noise[i], a.outlier[i], a.offset[i], j)


@_kernel
def _deliver_batch(k: int, tm: Timing, a: LoopArrays) -> None:
    j = _draw_row(k, a)
    for i in range(a.world.shape[0]):
        _deliver(k, k * tm.dt, tm.dt, a.world[i], a.state[i], a.dropped[i, j], a.hidden[i, j])


@_kernel
def _control_batch(k: int, tm: Timing, a: LoopArrays) -> None:
    for i in range(a.world.shape[0]):
        _control(k * tm.dt, tm.dt, a.world[i], a.state[i], a.ctrl_state[i], a.ctrl_params[i],
                 a.output[i])


@_kernel
def _apply_batch(k: int, tm: Timing, a: LoopArrays) -> None:
    for i in range(a.world.shape[0]):
        _apply(k, k * tm.dt, tm, a.world[i], a.state[i], a.output[i], a.traces[i],
               a.summary[i])


@_kernel
def _advance_batch(k: int, tm: Timing, a: LoopArrays) -> None:
    for i in range(a.world.shape[0]):
        _kinematic_advance(k * tm.dt, tm, a.world[i], a.state[i], a.ctrl_params[i],
                           a.output[i], _waypoints(a, i))


@_kernel
def _odometry_batch(tm: Timing, a: LoopArrays, wheel_speeds: Any, slip_free: Any,
                    pose: Any) -> None:
    """A world's step: the odometry from its encoders (the truth still the period's start)."""
    for i in range(a.world.shape[0]):
        wp, ws = a.world[i], a.state[i]
        exact = (slip_free[i] and wp.nominal.wheel_base == wp.wheel_base and ws.oz == ws.rz
                 and ws.ox == ws.rx and ws.oth == ws.th)
        _odometry(wp, ws, wheel_speeds[i, 0], wheel_speeds[i, 1], tm.dt, exact, pose[i, 0],
                  pose[i, 1], pose[i, 2])


@_kernel
def _pose_trig_batch(a: LoopArrays) -> None:
    """The sines and cosines of a world's heading and tilt, as the kinematic truth takes
    them."""
    for i in range(a.world.shape[0]):
        ws = a.state[i]
        ws.sin_th, ws.cos_th = math.sin(ws.th), math.cos(ws.th)
        ws.sin_phi, ws.cos_phi = math.sin(ws.phi), math.cos(ws.phi)


# The halves of a step with each trial at its own step k (an environment's trials end and
# start again apart: `tiltrack.gym`), over the trials in parallel; the commands come from
# outside, between the two.

@register_jitable
def _draw_row_at(k: int, a: Any) -> int:
    """The draws' row of step k, or the last step's at the step after it (an episode's final
    observation)."""
    return min(_draw_row(k, a), a.dropped.shape[1] - 1)


@_parallel
def _sense_at(ks: Any, tm: Timing, a: LoopArrays) -> None:
    """Steps 1-2 of trial i's step ks[i]: the truth and the sensing."""
    for i in prange(a.world.shape[0]):
        k = ks[i]
        wp, ws = a.world[i], a.state[i]
        _kinematic_truth(k * tm.dt, wp, ws, _waypoints(a, i))
        _sense(wp, ws, a.noise[i], a.outlier[i], a.offset[i], _draw_row_at(k, a))


@_parallel
def _deliver_at(ks: Any, tm: Timing, a: LoopArrays) -> None:
    """Step 3 of trial i's step ks[i]: the delivery to the controller."""
    for i in prange(a.world.shape[0]):
        k = ks[i]
        j = _draw_row_at(k, a)
        _deliver(k, k * tm.dt, tm.dt, a.world[i], a.state[i], a.dropped[i, j], a.hidden[i, j])


@_parallel
def _act_at(ks: Any, active: Any, tm: Timing, a: LoopArrays) -> None:
    """Steps 4-5 of trial i's step ks[i] with its `output` command, where `active[i]`."""
    for i in prange(a.world.shape[0]):
        if active[i]:
            k = ks[i]
            _apply(k, k * tm.dt, tm, a.world[i], a.state[i], a.output[i], a.traces[i],
                   a.summary[i])
            _kinematic_advance(k * tm.dt, tm, a.world[i], a.state[i], a.ctrl_params[i],
                               a.output[i], _waypoints(a, i))


def kernels_cached(phases: bool) -> bool:
    """Whether the loop's kernels are compiled already (`_jit.is_cached`): where not, the
    first run waits for the compiler (`tiltrack.cli` says so first).

    Parameters
    ----------
    phases : bool
        The kernels by phase (`ClosedLoop.step_around`: a camera, an outside controller, a
        world in Python); False: the fused one (`ClosedLoop.run`).

    Returns
    -------
    bool
    """
    kernels = ((_truth_batch, _sense_batch, _deliver_batch, _control_batch, _apply_batch,
                _advance_batch, _odometry_batch, _pose_trig_batch) if phases else (_run_steps,))
    return all(is_cached(k) for k in kernels)


def _chunk_steps(n_trials: int) -> int:
    """Steps per kernel call: enough to hide the call, few enough for a responsive Ctrl-C."""
    return max(1, min(100_000, 2_000_000 // max(n_trials, 1)))


# A metrics-only batch's pre-drawn sensing faults take at most this much memory, reused from
# block to block of trials (first touching fresh memory costs as much as drawing into it).
_DRAW_BYTES = 32 * 2**20
# [bytes] a trial-step: drop, outlier and occlusion flags, noise and outlier offset (3 each)
_DRAWN_PER_STEP = 3 * np.dtype(np.bool_).itemsize + 6 * np.dtype(np.float64).itemsize
_DRAWS_PER_WORKER = 16  # trials for each extra drawing thread (a smaller batch draws in this one)


class BatchDraws(NamedTuple):
    """The pre-drawn sensing of a batch, (n_trials, n_steps, ...) each: a trial's
    `sensing.SensingDraws` and its occlusions."""

    dropped: NDArray[np.bool_]
    noise: NDArray[np.float64]
    outlier: NDArray[np.bool_]
    offset: NDArray[np.float64]
    hidden: NDArray[np.bool_]


def sensing_draws(scenarios: Sequence[Scenario], first_trial: int = 0,
                  reuse: BatchDraws | None = None) -> BatchDraws:
    """Each trial's faults from the seed sequence (seed, i), i its index in the whole batch.

    A trial without random faults draws nothing (its draws are all zeros); a batch of such
    trials gets a single step of zeros, which the loop reads at every step. `reuse`: arrays of
    an earlier block to draw into (at least as many trials; memory touched once for a batch).
    """
    sim = scenarios[0].simulation
    n, n_steps = len(scenarios), sim.n_steps
    if all(s.sensing.is_ideal for s in scenarios):
        return BatchDraws(np.zeros((n, 1), bool), np.zeros((n, 1, 3)), np.zeros((n, 1), bool),
                            np.zeros((n, 1, 3)), np.zeros((n, 1), bool))
    if reuse is not None and reuse.dropped.shape[0] >= n and reuse.dropped.shape[1] == n_steps:
        out = BatchDraws(reuse.dropped[:n], reuse.noise[:n], reuse.outlier[:n],
                           reuse.offset[:n], reuse.hidden[:n])
    else:
        out = BatchDraws(np.zeros((n, n_steps), bool), np.zeros((n, n_steps, 3)),
                           np.zeros((n, n_steps), bool), np.zeros((n, n_steps, 3)),
                           np.zeros((n, n_steps), bool))
    draw_rows(out, scenarios, range(n), range(first_trial, first_trial + n))
    return out


def draw_rows(out: BatchDraws, scenarios: Sequence[Scenario], rows: Sequence[int],
              numbers: Sequence[int]) -> None:
    """Trial `numbers[j]`'s faults (the seed sequence (seed, numbers[j])) into row `rows[j]`
    of `out`, for scenario `scenarios[j]` (`sensing_draws` for a batch; an environment's
    trials starting again).

    Parameters
    ----------
    out : BatchDraws
        Arrays of a row per trial and a column per step.
    scenarios : sequence of Scenario
    rows, numbers : sequence of int
    """
    sim = scenarios[0].simulation
    times = np.arange(out.dropped.shape[1], dtype=np.float64) * sim.dt

    def draw(j: int) -> None:
        s, i = scenarios[j], rows[j]
        if s.sensing.is_ideal:
            for a in out:
                a[i] = 0
            return
        out.hidden[i] = False
        rng = np.random.default_rng(np.random.SeedSequence([sim.seed, numbers[j]]))
        draw_sensing_into(s.sensing, rng, sensing.SensingDraws(out.dropped[i], out.noise[i],
                                                                out.outlier[i], out.offset[i]))
        if s.sensing.occlusions:
            out.hidden[i] = occluded(s.sensing, times)

    # Each trial draws from its own generator into its own rows, so the trials can draw side by
    # side: the compiled draws release the GIL (numba's threads, one per core, are idle now).
    n = len(rows)
    workers = min(numba.get_num_threads(), max(1, n // _DRAWS_PER_WORKER))
    if workers == 1:
        for j in range(n):
            draw(j)
    else:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(draw, range(n)))


class ClosedLoop:
    """A batch of trials in the one loop, with its state between calls.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial; they share the [simulation] settings.
    record_stride : int or None
        Keep every `record_stride`-th trace row; None keeps none.
    first_trial : int
        Index of the first of them in a larger batch (picks their seeds).
    reuse : BatchDraws, optional
        The draws' arrays of the batch's previous block, to draw into.
    physics : World, optional
        A world in Python (`tiltrack.sim.world`) for these trials, stepped by `step_around`;
        None: the kinematic world, compiled into the loop.
    """

    def __init__(self, scenarios: Sequence[Scenario], record_stride: int | None = 1,
                 first_trial: int = 0, reuse: BatchDraws | None = None,
                 physics: "World | None" = None) -> None:
        # The records are built once per distinct scenario object ([s] * 10_000 is one).
        by_id = {id(s): s for s in scenarios}  # in the order they first appear
        slot = {key: i for i, key in enumerate(by_id)}
        index = np.array([slot[id(s)] for s in scenarios])
        distinct = list(by_id.values())
        tables = [L.waypoint_table(s.target) for s in distinct]
        self.waypoints = np.zeros((len(distinct), max(t.shape[0] for t in tables), 4))
        for i, table in enumerate(tables):
            self.waypoints[i, :table.shape[0]] = table
        world, params = world_params(distinct, tables), controller_params(distinct)
        if len(distinct) < len(scenarios):  # (copies of structured records take time)
            self.waypoints, world, params = self.waypoints[index], world[index], params[index]
        sim = self.simulation = scenarios[0].simulation
        n, n_steps = len(scenarios), sim.n_steps
        self.n_trials, self.n_steps, self.dt = n, n_steps, sim.dt
        self.stride = n_steps if record_stride is None else int(record_stride)
        self.n_rec = 0 if record_stride is None else -(-n_steps // self.stride)
        self.world, self.params = world, params
        self.world_state = initial_world_state(self.world)
        self.state = initial_controller_state(n)
        self.output = np.zeros(n, STEP_OUTPUT)
        self.draws = sensing_draws(scenarios, first_trial, reuse)
        self.traces = np.zeros((n, self.n_rec), TRACE_ROW)
        self.summary = np.zeros(n, SUMMARY_ROW)
        self.timing = Timing(sim.dt, n_steps, sim.substeps, sim.hold == "continuous",
                             self.stride)
        d = self.draws
        self.arrays = LoopArrays(world, self.world_state, self.state, params, self.output,
                                 self.waypoints, d.dropped, d.noise, d.outlier, d.offset,
                                 d.hidden, self.traces, self.summary)
        self.physics = physics
        self._truth: WorldStep | None = None
        self.done = 0

    def run(self, k1: int) -> None:
        """Simulate up to (not including) step k1 (the kinematic world, every phase compiled)."""
        if self.physics is not None:
            raise RuntimeError("ClosedLoop.run: a world that is not compiled steps with "
                               "step_around")
        _run_steps(self.done, k1, self.timing, self.arrays)
        self.done = k1

    def step_around(self, cameras: Mapping[int, Any],
                    controller: "LoopController | None") -> None:
        """Simulate the next step with cameras, an outside controller or a world in Python.

        The same phases as `run`, with each camera's detection in place of the exact features
        of its trial (a miss is a dropped frame; an outlier still replaces it), the commands of
        `controller` (all trials) in place of the onboard controller's, and the world's truth
        and motion from `physics` (`tiltrack.sim.world.World`) where it is not kinematic.
        """
        if self.done == 0:
            self._compile_phases()
            for i, eye in cameras.items():  # a camera of the world's own renders its trial
                bind = getattr(eye, "bind_world", None)
                if bind is not None and self.physics is not None:
                    bind(self.physics, i)
        k, dt, tm, a = self.done, self.dt, self.timing, self.arrays
        ws, out = self.world_state, self.output
        if self.physics is None:
            _truth_batch(k, tm, a)
        else:
            truth = self.physics.reset() if k == 0 else self._truth
            assert truth is not None  # (advanced at the step before)
            self._take_truth(truth)
        _sense_batch(k, a)
        for i, eye in cameras.items():
            self._see(i, k, eye)
        _deliver_batch(k, tm, a)
        if controller is None:
            _control_batch(k, tm, a)
        else:
            answer = controller.step(
                k * dt, dt, Delivery(ws["z"].copy(), ws["delivered"].copy(), ws["t_cap"].copy(),
                                     ws["cap_pose"].copy()),
                np.stack([ws["oz"], ws["ox"], ws["oth"]], axis=1), ws["phi"].copy(),
                ws["target"][:, 3:6].copy())
            out[:] = answer
        _apply_batch(k, tm, a)
        if self.physics is None:
            _advance_batch(k, tm, a)
        else:
            truth = self._truth = self.physics.advance(ws["applied"].copy(),
                                                       out["command"][:, 2].copy())
            _odometry_batch(tm, a, np.ascontiguousarray(truth.wheel_speeds, np.float64),
                            np.ascontiguousarray(truth.slip_free, np.bool_),
                            np.ascontiguousarray(truth.pose, np.float64))
        self.done = k + 1

    def _see(self, i: int, k: int, eye: Any) -> None:
        """Camera `eye`'s detection at step k in place of trial i's exact features: a miss is a
        dropped frame; a drawn outlier still replaces it."""
        w = self.world_state[i]
        box = eye.see(k * self.dt, k, (float(w["rz"]), float(w["rx"]), float(w["th"]),
                                       float(w["phi"])), w["target"].copy(),
                      int(self.output[i]["mode"]))
        w["detected"] = box is not None
        if box is not None and not self.draws.outlier[i, _draw_row_at(k, self.arrays)]:
            shift = self.world[i]["shift"]
            w["captured"] = (box[0] + shift[0], box[1] + shift[1], box[2])
        elif box is not None:
            w["captured"] = w["wrong"]

    def _take_truth(self, truth: "WorldStep") -> None:
        """A world's truth at this step into the loop's state (what `_kinematic_truth` gives in
        the kinematic world)."""
        ws = self.world_state
        for j, name in enumerate(("rz", "rx", "th", "phi")):
            ws[name] = truth.pose[:, j]
        _pose_trig_batch(self.arrays)
        ws["target"] = truth.target
        ws["true_f"] = truth.features

    def _compile_phases(self) -> None:
        """Compile (or load) the phase kernels on copies of the state: a loop paced by the wall
        clock (the ROS 2 simulator node) must not wait for the compiler after its first step."""
        tm = self.timing._replace(continuous=False)
        a = self.arrays._replace(state=self.world_state.copy(),
                                 ctrl_state=self.state.copy(), output=self.output.copy(),
                                 traces=self.traces.copy(), summary=self.summary.copy())
        _truth_batch(0, tm, a)
        _sense_batch(0, a)
        _deliver_batch(0, tm, a)
        _control_batch(0, tm, a)
        _apply_batch(0, tm, a)
        _advance_batch(0, tm, a)
        _odometry_batch(tm, a, np.zeros((self.n_trials, 2)), np.zeros(self.n_trials, np.bool_),
                        np.zeros((self.n_trials, 4)))
        _pose_trig_batch(a)

    def result(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(traces, summary) as float arrays of the steps done (`layout` columns)."""
        n_rows = 0 if self.n_rec == 0 else -(-self.done // self.stride)
        traces = self.traces.view(np.float64).reshape(
            self.n_trials, self.n_rec, len(L.TRACE_COLUMNS))[:, :n_rows]
        if self.done == self.n_steps:
            summary = self.summary.view(np.float64).reshape(self.n_trials,
                                                            len(L.SUMMARY_COLUMNS))
            return traces, summary.copy()
        return traces, _partial_summary(traces, self.world, self.world_state)

    def observe_at(self, ks: NDArray[np.int64], cameras: Mapping[int, Any] | None = None
                   ) -> None:
        """The first half of each trial's step ks[i] in the kinematic world (its truth, its
        sensing and the delivery to the controller): what an outside policy sees before it
        commands (`tiltrack.gym`). Each trial is at its own step.

        Parameters
        ----------
        ks : ndarray of int, shape (n_trials,)
        cameras : mapping of trial index to camera, optional
            As `step_around` takes them: their detections in place of the exact features.
        """
        _sense_at(ks, self.timing, self.arrays)
        for i, eye in (cameras or {}).items():
            self._see(i, int(ks[i]), eye)
        _deliver_at(ks, self.timing, self.arrays)

    def act_at(self, ks: NDArray[np.int64], active: NDArray[np.bool_]) -> None:
        """The second half of step ks[i] for the `active` trials, with the commands in
        `output` (the limits, quantization, the tally and the plant over the period).

        Parameters
        ----------
        ks : ndarray of int, shape (n_trials,)
        active : ndarray of bool, shape (n_trials,)
        """
        _act_at(ks, active, self.timing, self.arrays)

    def restart(self, rows: Sequence[int], scenario: Scenario, numbers: Sequence[int]) -> None:
        """Trials `rows` from their start again, trial rows[j] drawing its faults as trial
        numbers[j] of the seed (an environment's new episodes).

        Parameters
        ----------
        rows : sequence of int
        scenario : Scenario
            Their scenario.
        numbers : sequence of int
            Their faults' draws: the seed sequences (seed, number).
        """
        index = np.asarray(rows, np.int64)
        self.world_state[index] = initial_world_state(self.world[index])
        self.state[index] = initial_controller_state(len(index))
        self.output[index] = np.zeros(len(index), STEP_OUTPUT)
        self.summary[index] = np.zeros(len(index), SUMMARY_ROW)
        if self.draws.dropped.shape[1] > 1:  # (a batch without faults reads one row of zeros)
            draw_rows(self.draws, [scenario] * len(index), list(rows), list(numbers))


class KinematicWorld:
    """The kinematic world (eq. 1 with the true parameters) through the `World` protocol: the
    same compiled truth and plant as the loop's own kernels, on arrays of its own. The loop
    never needs it (it compiles this world in); it shows that the seam carries the same loop.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial (the zero-order hold).
    first_trial : int
        Their place in a larger batch (the kinematic world draws nothing).
    """

    def __init__(self, scenarios: Sequence[Scenario], first_trial: int = 0) -> None:
        self._own = ClosedLoop(scenarios, None, first_trial)
        self._k = 0

    def reset(self) -> WorldStep:
        own = self._own
        own.world_state[:] = initial_world_state(own.world)
        self._k = 0
        _truth_batch(0, own.timing, own.arrays)
        return self._step(np.zeros((own.n_trials, 2)))

    def advance(self, wheel_speeds: NDArray[np.float64],
                tilt_command: NDArray[np.float64]) -> WorldStep:
        own = self._own
        own.world_state["applied"] = wheel_speeds
        own.output["command"][:, 2] = tilt_command
        _advance_batch(self._k, own.timing, own.arrays)
        self._k += 1
        _truth_batch(self._k, own.timing, own.arrays)
        return self._step(np.array(wheel_speeds, np.float64))  # its encoders are exact

    def _step(self, wheel_speeds: NDArray[np.float64]) -> WorldStep:
        ws = self._own.world_state
        return WorldStep(np.stack([ws["rz"], ws["rx"], ws["th"], ws["phi"]], axis=1),
                         ws["target"].copy(), ws["true_f"].copy(), wheel_speeds,
                         np.ones(len(ws), np.bool_))


def batch_simulation(scenarios: Sequence[Scenario]) -> Simulation:
    """The `[simulation]` settings a batch's trials share.

    Raises
    ------
    ParameterError
        For an empty batch, or trials whose settings differ.
    """
    if not scenarios:
        raise ParameterError("batch: must hold at least one scenario (got 0)")
    sim = scenarios[0].simulation
    if any(s.simulation != sim for s in scenarios[1:]):
        raise ParameterError("batch: all trials must share the [simulation] settings")
    return sim


def run_loop(scenarios: Sequence[Scenario], record_stride: int | None = 1,
             cameras: Mapping[int, Any] | None = None,
             controller: "LoopController | None" = None,
             progress: Callable[[int], None] | None = None, first_trial: int = 0,
             each_step: Callable[[NDArray[np.float64]], None] | None = None
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Simulate trials of the one loop; returns their traces and summaries.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial; they share the [simulation] settings (trial i draws its faults from the
        seed sequence (seed, i)).
    record_stride : int or None
        Keep every `record_stride`-th row; None keeps no trace (summaries only). A batch
        without traces runs in blocks of trials, so that its pre-drawn faults stay under
        32 MB whatever its size.
    cameras : mapping of trial index to camera, optional
        Cameras (`tiltrack.vision.camera`) that replace the exact features of those trials by
        detections: by default a `RenderedCamera` for each trial with a [vision] detector; a
        `VideoCamera` runs the controller on a real video (live mode), the plant then being
        dead reckoning of the commands.
    controller : LoopController, optional
        What turns each period's delivery, odometry and tilt into commands instead of the
        onboard controller (`tiltrack.control.controller`): the ROS 2 simulator node passes one
        that sends them over DDS to a controller node.
    progress : callable, optional
        Called with the number of steps done after each chunk of steps.
    first_trial : int
        Index of the first trial in a larger set run in parts: trial i here draws its faults
        from (seed, first_trial + i), so that the parts give the numbers of the whole.
    each_step : callable, optional
        Called with trial 0's trace row (`TRACE_COLUMNS`) after each step of a loop stepped
        one step at a time (cameras, an outside controller, a world in Python; every row
        kept): a live run's lines as they happen.

    Returns
    -------
    traces : ndarray, shape (n_trials, ceil(n_steps / record_stride), len(TRACE_COLUMNS))
    summary : ndarray, shape (n_trials, len(SUMMARY_COLUMNS))
        Final errors, minimum SI, stopped steps, final command.

    Raises
    ------
    RunInterrupted
        On Ctrl-C after the first chunk: its `partial` is (traces, summary) of the steps done.
    """
    sim = batch_simulation(scenarios)
    n, n_steps = len(scenarios), sim.n_steps
    eyes = _cameras(scenarios) if cameras is None else dict(cameras)
    if sim.hold != "zoh" and (eyes or controller is not None):
        raise ParameterError("simulation.hold: a loop through a camera or an outside "
                             "controller runs under the zero-order hold (got 'continuous')")
    block = n
    if record_stride is None and not eyes and controller is None \
            and all(s.world.engine == "kinematic" for s in scenarios):
        block = max(1, min(n, _DRAW_BYTES // (n_steps * _DRAWN_PER_STEP)))
    summaries: list[NDArray[np.float64]] = []
    draws = None
    for first in range(0, n, block):
        part = scenarios[first:first + block]
        loop = ClosedLoop(part, record_stride, first_trial + first, draws,
                          physics_world(part, first_trial + first))
        draws = loop.draws
        around = bool(eyes) or controller is not None or loop.physics is not None
        chunk = 1 if around else (n_steps if progress is None else _chunk_steps(loop.n_trials))
        try:
            while loop.done < n_steps:
                if around:
                    loop.step_around(eyes, controller)
                    if each_step is not None and loop.stride == 1:
                        each_step(loop.traces[0:1, loop.done - 1].view(np.float64).copy())
                else:
                    loop.run(min(n_steps, loop.done + chunk))
                if progress is not None:
                    progress((first * n_steps + loop.done * loop.n_trials) // n)
        except KeyboardInterrupt:
            if loop.done == 0 and first == 0:
                raise
            traces, summary = loop.result()
            rest = np.full((n - first - loop.n_trials, summary.shape[1]), np.nan)
            raise RunInterrupted((traces, np.concatenate([*summaries, summary, rest])),
                                 loop.done, n_steps) from None
        if block == n:
            return loop.result()
        summaries.append(loop.result()[1])
    return np.zeros((n, 0, len(L.TRACE_COLUMNS))), np.concatenate(summaries)


def _cameras(scenarios: Sequence[Scenario]) -> dict[int, Any]:
    """The trials that see through pixels, with their rendering cameras."""
    return {i: trial_camera(s, i) for i, s in enumerate(scenarios)
            if s.vision.detector != "none"}


def trial_camera(scenario: Scenario, trial: int) -> Any:
    """Trial number `trial`'s camera, as a run through pixels makes it
    (`tiltrack.sim.world.scene_camera`).

    Parameters
    ----------
    scenario : Scenario
        With a [vision] detector.
    trial : int
        The trial's number (its scene's seed).

    Returns
    -------
    RenderedCamera or MujocoCamera

    Raises
    ------
    ParameterError
        Where the vision extra (or the engine's) is not installed.
    """
    try:
        return scene_camera(scenario, trial)
    except ImportError as exc:
        raise ParameterError(f"vision.detector: needs the vision extra "
                             f"({install_hint('vision')}): {exc}") from exc


def _partial_summary(traces: NDArray[np.float64], wp: NDArray[np.void], ws: NDArray[np.void]
                     ) -> NDArray[np.float64]:
    """The summary of an interrupted run: from its last recorded row and the steps done (the
    metrics, which need the whole run, NaN)."""
    summary = np.full(traces.shape[0], np.nan, SUMMARY_ROW)
    if traces.shape[1]:
        last = traces[:, -1]
        for j, (name, feature) in enumerate((("e_x", "x_i"), ("e_y", "y_i"), ("e_d", "d_x"))):
            summary[name] = wp["desired"][:, j] - last[:, L.COL[feature]]
        for name in ("v", "w", "w_t"):
            summary[name] = last[:, L.COL[name]]
    summary["min_si"], summary["stopped_steps"] = ws["min_si"], ws["stopped"]
    return summary.view(np.float64).reshape(traces.shape[0], len(L.SUMMARY_COLUMNS))
