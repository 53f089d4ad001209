"""The test oracle: the numpy loop that `tiltrack.sim.loop` was compiled from (issue 10).

It is the loop as it was before the port, vectorised over trials with a Python loop over steps
(about a thousand steps a second), calling the numpy controller step of
`tests.oracle.numpy_controller`. `tests/regression/test_one_loop.py` holds the compiled loop
to it at every step. Changes since the port: the target's motion comes from
`layout.target_motion`, and the turn-rate filter's Jacobian is in closed form (both loops).
"""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from tests.oracle.actuation import integrate_tilt, limit_wheel_speeds, quantize
from tests.oracle.metrics import trial_metrics
from tests.oracle.numpy_controller import (
    ControllerState,
    Delivery,
    StepOutput,
    controller_params,
    controller_step,
    initial_controller_state,
)
from tiltrack.control.modes import STATUS_OK
from tiltrack.model.kinematics import (
    MOTION_CODES,
    target_states,
    unicycle_arc,
    unicycle_from_wheels,
    wheels_from_unicycle,
)
from tiltrack.model.projection import (
    MIN_DEPTH,
    camera_coordinates,
    features_from_camera,
    features_in_image,
)
from tiltrack.params import ParameterError, Scenario
from tiltrack.sensing import draw_sensing, occluded, round_to_whole_pixels
from tiltrack.sim import layout as L  # noqa: N812
from tiltrack.sim.loop import _cameras, batch_simulation
from tiltrack.sim.result import RunInterrupted, SimulationResult

__all__ = ["LoopController", "OnboardController", "run_loop"]


class LoopController(Protocol):
    """What drives the simulated robot: called once per control period for all trials."""

    def step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
             tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]) -> StepOutput:
        """The command for this period (see `tiltrack.control.step.controller_step`)."""
        ...


class OnboardController:
    """The controller of `tiltrack.control.step`, holding its state between steps.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial; their nominal parameters and controller settings.
    """

    def __init__(self, scenarios: Sequence[Scenario]) -> None:
        self.params = controller_params(scenarios)
        self.state: ControllerState = initial_controller_state(len(scenarios))

    def step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
             tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]) -> StepOutput:
        """One step of `controller_step`; the state is kept for the next.

        Parameters
        ----------
        t, dt : float
            Time and control period [s].
        delivery : Delivery
            The measurement that arrived.
        odometry : ndarray, shape (n, 3)
            (z, x, theta) by odometry.
        tilt : ndarray, shape (n,)
            Tilt [rad].
        true_velocity : ndarray, shape (n, 3)
            The target's velocity (for trials whose estimator is 'true').

        Returns
        -------
        StepOutput
        """
        out, self.state = controller_step(self.params, self.state, t, dt, delivery, odometry,
                                          tilt, true_velocity)
        return out


@dataclass(frozen=True)
class _Params:
    """Per-trial parameters of the world and the actuators (shared settings as scalars)."""

    true: dict[str, NDArray[np.float64]]
    nominal: dict[str, NDArray[np.float64]]
    values: dict[str, NDArray[np.float64]]


def _per_trial(scenarios: Sequence[Scenario], get: Callable[[Scenario], Any]) -> NDArray[Any]:
    return np.array([get(s) for s in scenarios], dtype=float)


def _collect(scenarios: Sequence[Scenario]) -> _Params:
    true = {
        "fx": _per_trial(scenarios, lambda s: s.camera.fx),
        "fy": _per_trial(scenarios, lambda s: s.camera.fy),
        "cx": _per_trial(scenarios, lambda s: s.camera.cx),
        "cy": _per_trial(scenarios, lambda s: s.camera.cy),
        "width": _per_trial(scenarios, lambda s: s.target.width),
        "dy": _per_trial(scenarios, lambda s: s.camera.dy),
        "wheel_base": _per_trial(scenarios, lambda s: s.robot.wheel_base),
    }
    resolved = [s.nominal.resolve(s.camera, s.robot, s.target) for s in scenarios]
    nominal = {k: np.array([r[k] for r in resolved]) for k in true}
    g = {
        "image_w": lambda s: s.camera.image_width, "image_h": lambda s: s.camera.image_height,
        "latency": lambda s: s.sensing.latency_frames,
        "whole_pixel": lambda s: s.sensing.whole_pixel_box,
        "max_wheel_speed": lambda s: s.actuators.max_wheel_speed,
        "max_wheel_accel": lambda s: s.actuators.max_wheel_accel,
        "quantum": lambda s: s.actuators.wheel_quantum,
        "error_feedback": lambda s: s.actuators.quantizer == "error_feedback",
        "tilt_min": lambda s: s.actuators.tilt_min, "tilt_max": lambda s: s.actuators.tilt_max,
        "max_tilt_rate": lambda s: s.actuators.max_tilt_rate,
    }
    values: dict[str, NDArray[np.float64]] = {k: _per_trial(scenarios, f) for k, f in g.items()}
    values["desired"] = _per_trial(scenarios, lambda s: s.controller.desired)
    return _Params(true, nominal, values)


def _target_trajectories(scenarios: Sequence[Scenario], times: NDArray[np.float64]
                         ) -> NDArray[np.float64]:
    """(n_trials, n_steps, 6): each target's closed-form state at the control instants."""
    out = np.empty((len(scenarios), times.size, 6))
    for i, s in enumerate(scenarios):
        start, motion = L.target_motion(s.target)
        out[i] = target_states(times, MOTION_CODES[s.target.motion], start, motion,
                               L.waypoint_table(s.target))
    return out


def _where3(mask: NDArray[np.bool_], a: NDArray[np.float64], b: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    return np.where(mask[:, None], a, b)


def run_loop(scenarios: Sequence[Scenario], record_stride: int | None = 1,
             cameras: Mapping[int, Any] | None = None,
             controller: LoopController | None = None,
             progress: Callable[[int], None] | None = None
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Simulate trials of the full loop; returns their traces.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial; they share the [simulation] settings (trial i draws its faults from the
        seed sequence (seed, i)).
    record_stride : int or None
        Keep every `record_stride`-th row; None keeps no trace.
    cameras : mapping of trial index to camera, optional
        Cameras (`tiltrack.vision.camera`) that replace the exact features of those trials by
        detections: by default a `RenderedCamera` for each trial with a [vision] detector;
        a `VideoCamera` runs the controller on a real video (live mode), the plant then being
        dead reckoning of the commands.
    controller : LoopController, optional
        What turns each period's delivery, odometry and tilt into commands: by default an
        `OnboardController` of the scenarios; the ROS 2 simulator node passes one that sends
        them over DDS to a controller node.
    progress : callable, optional
        Called after each control step with the number of steps done (a progress bar).

    Returns
    -------
    traces : ndarray, shape (n_trials, ceil(n_steps / record_stride), len(TRACE_COLUMNS))
    summary : ndarray, shape (n_trials, len(SUMMARY_COLUMNS))
        As the kernel's: final errors, minimum SI, stopped steps, final command.

    Raises
    ------
    RunInterrupted
        On Ctrl-C after the first step: its `partial` is (traces, summary) of the steps done.
    """
    sim = batch_simulation(scenarios)
    if sim.hold != "zoh":
        raise ParameterError("simulation.hold: the full loop runs under the zero-order hold "
                             "(got 'continuous')")
    n, n_steps, dt = len(scenarios), sim.n_steps, sim.dt
    times = np.arange(n_steps, dtype=np.float64) * dt
    params = _collect(scenarios)
    tr, nom, val = params.true, params.nominal, params.values
    traj = _target_trajectories(scenarios, times)
    draws = [draw_sensing(s.sensing, n_steps, np.random.default_rng(np.random.SeedSequence(
        [sim.seed, i]))) for i, s in enumerate(scenarios)]
    dropped = np.stack([d.dropped for d in draws], axis=1)  # (n_steps, n)
    noise = np.stack([d.noise for d in draws], axis=1)
    outlier = np.stack([d.outlier for d in draws], axis=1)
    outlier_offset = np.stack([d.outlier_offset for d in draws], axis=1)
    hidden = np.stack([occluded(s.sensing, times) for s in scenarios], axis=1)
    latency = val["latency"].astype(int)
    trial = np.arange(n)
    eyes = _cameras(scenarios) if cameras is None else dict(cameras)

    # Plant, odometry and the histories the delayed measurements need.
    rz = _per_trial(scenarios, lambda s: s.robot.z)
    rx = _per_trial(scenarios, lambda s: s.robot.x)
    th = _per_trial(scenarios, lambda s: s.robot.theta)
    phi = _per_trial(scenarios, lambda s: s.robot.tilt)
    oz, ox, oth = rz.copy(), rx.copy(), th.copy()
    pose_hist = np.zeros((n_steps, n, 4))
    meas_hist = np.zeros((n_steps, n, 3))
    valid_hist = np.zeros((n_steps, n), bool)
    brain = OnboardController(scenarios) if controller is None else controller
    mode = np.zeros(n, dtype=np.int64)
    wheels_prev = np.zeros((n, 2))
    residual = np.zeros((n, 2))

    stride = n_steps if record_stride is None else int(record_stride)
    n_rec = 0 if record_stride is None else -(-n_steps // stride)
    min_si = np.full(n, np.inf)
    stopped = np.zeros(n)
    traces = np.zeros((n, n_rec, len(L.TRACE_COLUMNS)))
    rec: dict[str, Any] = {}
    nan3 = np.full((n, 3), np.nan)
    steps_done, done_rec = 0, rec
    try:
        for k in range(n_steps):
            t = times[k]
            target = traj[:, k]
            # World: the exact features (true parameters).
            x_c, y_c, z_c = camera_coordinates(rz, rx, th, phi, target[:, 0], target[:, 1],
                                               target[:, 2], tr["dy"])
            safe_z = np.where(z_c > MIN_DEPTH, z_c, 1.0)
            true_f = np.stack(features_from_camera(x_c, y_c, safe_z, tr["fx"], tr["fy"],
                                                   tr["width"]), axis=1)
            true_f = _where3(z_c > MIN_DEPTH, true_f, nan3)
            visible = (z_c > MIN_DEPTH) & features_in_image(np.nan_to_num(true_f, nan=-1e9), tr["cx"],
                                                     tr["cy"], val["image_w"], val["image_h"])
            # Sensing: a detection in the controller's pixel convention (its own principal point).
            shift = np.stack([tr["cx"] - nom["cx"], nom["cy"] - tr["cy"], np.zeros(n)], axis=1)
            captured = np.nan_to_num(true_f) + shift + noise[k]
            wrong = captured + np.stack([outlier_offset[k, :, 0], outlier_offset[k, :, 1],
                                         np.zeros(n)], axis=1)
            wrong[:, 2] = np.nan_to_num(true_f[:, 2]) * outlier_offset[k, :, 2]
            captured = _where3(outlier[k], wrong, captured)
            captured[:, 2] = np.maximum(captured[:, 2], 1.0)  # a box is at least a pixel wide
            detected = visible.copy()
            if eyes:
                # Through pixels: render the true scene, detect, take the box's features in the
                # controller's pixel convention; a miss is a dropped frame.
                for i, eye in eyes.items():
                    box = eye.see(t, k, (rz[i], rx[i], th[i], phi[i]), target[i], int(mode[i]))
                    detected[i] = box is not None
                    if box is not None:
                        captured[i] = (box[0] + tr["cx"][i] - nom["cx"][i],
                                       box[1] + nom["cy"][i] - tr["cy"][i], box[2])
                        if outlier[k, i]:
                            captured[i] = wrong[i]
            whole = val["whole_pixel"] > 0
            if np.any(whole):
                captured = _where3(whole, round_to_whole_pixels(
                    captured, nom["cx"], nom["cy"], nom["fx"], nom["fy"], val["image_w"],
                    val["image_h"]), captured)
            meas_hist[k] = captured
            valid_hist[k] = detected & ~dropped[k] & ~hidden[k]
            pose_hist[k] = np.stack([oz, ox, oth, phi], axis=1)
            # Delivery after the latency.
            src = k - latency
            arrived = src >= 0
            src = np.maximum(src, 0)
            z_meas = meas_hist[src, trial]
            valid = arrived & valid_hist[src, trial]
            cap_pose = pose_hist[src, trial]
            t_cap = times[src]

            out = brain.step(float(t), dt, Delivery(z_meas, valid, t_cap, cap_pose),
                             np.stack([oz, ox, oth], axis=1), phi, target[:, 3:6])
            u, status, mode, si = out.command, out.status, out.mode, out.si

            # Actuators: wheels through the nominal wheel base; the plant through the true one.
            right, left = wheels_from_unicycle(u[:, 0], u[:, 1], nom["wheel_base"])
            right, left = limit_wheel_speeds(right, left, wheels_prev[:, 0], wheels_prev[:, 1],
                                             val["max_wheel_speed"], val["max_wheel_accel"], dt)
            wheels_prev = np.stack([right, left], axis=1)
            fb = val["error_feedback"] > 0
            right_q, res_r = quantize(right, val["quantum"], residual[:, 0], fb,
                                      val["max_wheel_speed"])
            left_q, res_l = quantize(left, val["quantum"], residual[:, 1], fb,
                                     val["max_wheel_speed"])
            residual = np.stack([res_r, res_l], axis=1)
            v_true, w_true = unicycle_from_wheels(right_q, left_q, tr["wheel_base"])
            v_odo, w_odo = unicycle_from_wheels(right_q, left_q, nom["wheel_base"])

            min_si = np.fmin(min_si, si)
            stopped += status != STATUS_OK
            if k % stride == 0 or k == n_steps - 1:
                rec = {
                    "t": np.full(n, t), "robot_z": rz, "robot_x": rx, "robot_theta": th,
                    "tilt": phi,
                    "target_x": target[:, 0], "target_y": target[:, 1], "target_z": target[:, 2],
                    "target_vx": target[:, 3], "target_vy": target[:, 4], "target_vz": target[:, 5],
                    "x_i": true_f[:, 0], "y_i": true_f[:, 1], "d_x": true_f[:, 2],
                    "v": u[:, 0], "w": u[:, 1], "w_t": u[:, 2], "si": si,
                    "det_b": out.det_b,
                    "target_vx_est": out.velocity[:, 0], "target_vy_est": out.velocity[:, 1],
                    "target_vz_est": out.velocity[:, 2],
                    "x_i_meas": np.where(valid, z_meas[:, 0], np.nan),
                    "y_i_meas": np.where(valid, z_meas[:, 1], np.nan),
                    "d_x_meas": np.where(valid, z_meas[:, 2], np.nan),
                    "wheel_r": right_q, "wheel_l": left_q, "status": status, "mode": mode,
                    "noise_px_est": out.noise_px,
                    "odom_z": oz, "odom_x": ox, "odom_theta": oth,
                }
                if k % stride == 0 and n_rec:
                    traces[:, k // stride] = np.stack([rec[c] for c in L.TRACE_COLUMNS], axis=1)
            # Plant and odometry over the period.
            rz, rx, th = unicycle_arc(rz, rx, th, v_true, w_true, dt)
            oz, ox, oth = unicycle_arc(oz, ox, oth, v_odo, w_odo, dt)
            phi, _ = integrate_tilt(phi, u[:, 2], val["max_tilt_rate"], val["tilt_min"],
                                    val["tilt_max"], dt)
            steps_done, done_rec = k + 1, rec
            if progress is not None:
                progress(steps_done)
    except KeyboardInterrupt:
        if steps_done == 0:
            raise
        n_rows = 0 if record_stride is None else -(-steps_done // stride)
        raise RunInterrupted((traces[:, :n_rows], _summary(val["desired"], done_rec, min_si,
                                                           stopped)),
                             steps_done, n_steps) from None
    summary = _summary(val["desired"], rec, min_si, stopped)
    if stride == 1 and n_rec:  # the metrics, from the whole trace (else NaN)
        for i, s in enumerate(scenarios):
            metrics = trial_metrics(SimulationResult(s, traces[i]))
            for name in L.METRIC_COLUMNS:
                summary[i, L.SUMMARY_COLUMNS.index(name)] = metrics[name]
    return traces, summary


def _summary(desired: NDArray[np.float64], rec: Mapping[str, NDArray[np.float64]],
             min_si: NDArray[np.float64], stopped: NDArray[np.float64]) -> NDArray[np.float64]:
    """The kernel's summary columns from the last recorded step (the metrics NaN)."""
    summary = np.full((len(desired), len(L.SUMMARY_COLUMNS)), np.nan)
    column = L.SUMMARY_COLUMNS.index
    for j, (name, feature) in enumerate((("e_x", "x_i"), ("e_y", "y_i"), ("e_d", "d_x"))):
        summary[:, column(name)] = desired[:, j] - rec[feature]
    summary[:, column("min_si")] = min_si
    summary[:, column("stopped_steps")] = stopped
    for name in ("v", "w", "w_t"):
        summary[:, column(name)] = rec[name]
    return summary
