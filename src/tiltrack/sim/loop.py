"""The full loop of a real robot, one control step at a time, vectorised over trials.

Per step (design notes, sec. 4): the world (true parameters) gives the exact features; sensing
adds noise, drops, outliers, occlusions and latency; the estimator reconstructs the target's
position from the delivered features and the odometry and filters its velocity; the supervisor
picks the mode (tracking, PID fallback near the singular set, lost, searching); the command goes
through the differential drive and the tilt joint; the plant moves. The controller never sees
the truth: it uses the nominal parameters, its odometry and its measurements.

Each stage is a pure function over arrays with a leading trial axis (`tiltrack.sensing`,
`tiltrack.estimation.kalman`, `tiltrack.control`, `tiltrack.actuation`); this module only holds
the state between steps. It is numpy, not compiled: a run of 3600 steps takes about a second
and a batch of hundreds of trials hardly longer. An ideal scenario (`Scenario.is_ideal`) gives
the same trace as the compiled kernel of `tiltrack.sim.engine`, which a test checks.
"""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.actuation import integrate_tilt, limit_wheel_speeds, quantize
from tiltrack.control.integral import integral_correction
from tiltrack.control.modes import MODE_FALLBACK, MODE_LOST, MODE_SEARCHING, MODE_TRACKING
from tiltrack.control.pid import fallback_errors, pid_command
from tiltrack.control.supervisor import (
    loss_detected,
    search_command,
    singularity_switch,
    stop_ramp,
)
from tiltrack.control.tsai_song import STATUS_OK, STATUS_STOPPED, tsai_song_law
from tiltrack.estimation.kalman import (
    kalman_predict,
    kalman_update,
    position_covariance,
    target_position_from_features,
)
from tiltrack.estimation.turn_rate import (
    turn_rate_from_constant_velocity,
    turn_rate_predict,
    turn_rate_propagate,
    turn_rate_velocity,
)
from tiltrack.model.image_model import signed_singularity_index
from tiltrack.model.kinematics import (
    MOTION_CODES,
    target_states,
    unicycle_arc,
    unicycle_from_wheels,
    wheels_from_unicycle,
)
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import ParameterError, Scenario
from tiltrack.sensing import draw_sensing, occluded
from tiltrack.sim import layout as L  # noqa: N812

__all__ = ["run_loop"]

_MIN_DEPTH = 0.05  # [m]: a target closer to the camera than this gives no detection
_AIMED = 0.05  # [rad]: facing the aim this closely, a search that has not found it sweeps
_SEARCH_LOOKAHEAD = 0.5  # [s]: how far ahead the filter's prediction picks the search's side


@dataclass(frozen=True)
class _Params:
    """Per-trial parameters, each an array over the trials (shared settings as scalars)."""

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
        "min_si": lambda s: s.controller.min_si, "integral": lambda s: s.controller.integral,
        "k_i": lambda s: s.controller.integral_rate,
        "latency": lambda s: s.sensing.latency_frames,
        "kalman": lambda s: s.estimator.kind in ("kalman", "turn_rate"),
        "turn": lambda s: s.estimator.kind == "turn_rate",
        "turn_accel_std": lambda s: s.estimator.turn_process_noise,
        "turn_rate_std": lambda s: s.estimator.initial_turn_rate_std,
        "turn_warmup": lambda s: s.estimator.turn_warmup,
        "turn_min_speed": lambda s: s.estimator.turn_min_speed,
        "use_true": lambda s: s.estimator.kind == "true",
        "velocity_scale": lambda s: s.estimator.velocity_scale,
        "accel_std": lambda s: s.estimator.process_noise,
        "meas_px": lambda s: s.estimator.measurement_noise_px,
        "vel_std": lambda s: s.estimator.initial_velocity_std,
        "gate": lambda s: s.estimator.gate,
        "max_wheel_speed": lambda s: s.actuators.max_wheel_speed,
        "max_wheel_accel": lambda s: s.actuators.max_wheel_accel,
        "quantum": lambda s: s.actuators.wheel_quantum,
        "error_feedback": lambda s: s.actuators.quantizer == "error_feedback",
        "tilt_min": lambda s: s.actuators.tilt_min, "tilt_max": lambda s: s.actuators.tilt_max,
        "max_tilt_rate": lambda s: s.actuators.max_tilt_rate,
        "supervised": lambda s: s.supervisor.enabled,
        "si_enter": lambda s: s.supervisor.si_threshold,
        "si_leave": lambda s: s.supervisor.si_threshold + s.supervisor.hysteresis,
        "blend_time": lambda s: s.supervisor.blend_time,
        "timeout": lambda s: s.loss.timeout, "reject_limit": lambda s: s.loss.reject_limit,
        "stop_time": lambda s: s.loss.stop_time,
        "search_turn": lambda s: s.loss.search_turn_rate,
        "search_tilt": lambda s: s.loss.search_tilt_rate,
        "horizon": lambda s: s.loss.predict_horizon,
        "confirm": lambda s: s.loss.confirm_frames,
    }
    values = {k: _per_trial(scenarios, f) for k, f in g.items()}
    for k, f3 in {
        "desired": lambda s: s.controller.desired, "rates": lambda s: s.controller.rates,
        "kp": lambda s: s.supervisor.kp, "ki": lambda s: s.supervisor.ki,
        "pid_limits": lambda s: (s.supervisor.max_speed, s.supervisor.max_turn_rate,
                                 s.supervisor.max_tilt_rate),
    }.items():
        values[k] = _per_trial(scenarios, f3)
    return _Params(true, nominal, values)


def _target_trajectories(scenarios: Sequence[Scenario], times: NDArray[np.float64]
                         ) -> NDArray[np.float64]:
    """(n_trials, n_steps, 6): each target's closed-form state at the control instants."""
    out = np.empty((len(scenarios), times.size, 6))
    for i, s in enumerate(scenarios):
        row = L.pack_scenario(s)
        out[i] = target_states(times, MOTION_CODES[s.target.motion],
                               row[L.TARGET_START:L.TARGET_START + 4],
                               row[L.TARGET_MOTION:L.TARGET_MOTION + 5], L.waypoint_table(s.target))
    return out


def _in_image(features: NDArray[np.float64], cx: NDArray[np.float64], cy: NDArray[np.float64],
              width: NDArray[np.float64], height: NDArray[np.float64]) -> NDArray[np.bool_]:
    u, v = cx + features[..., 0], cy - features[..., 1]
    return np.asarray((u >= 0) & (u <= width) & (v >= 0) & (v <= height) & (features[..., 2] > 0))


def _where3(mask: NDArray[np.bool_], a: NDArray[np.float64], b: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    return np.where(mask[:, None], a, b)


def _cameras(scenarios: Sequence[Scenario]) -> dict[int, Any]:
    """The trials that see through pixels, with their rendering cameras."""
    if all(s.vision.detector == "none" for s in scenarios):
        return {}
    try:
        from tiltrack.vision.camera import RenderedCamera, camera_seed
    except ImportError as exc:
        raise ParameterError(f"vision.detector: needs the vision extra (pip install "
                             f"'tiltrack[vision]'): {exc}") from exc

    return {i: RenderedCamera(s, camera_seed(s, i)) for i, s in enumerate(scenarios)
            if s.vision.detector != "none"}


def _filter_position(at: NDArray[np.float64], cv_state: NDArray[np.float64],
                     cv_time: NDArray[np.float64], ct_state: NDArray[np.float64],
                     ct_time: NDArray[np.float64], ct_active: NDArray[np.bool_]
                     ) -> NDArray[np.float64]:
    """The active filter's predicted target position at times `at` (shape (n, 3))."""
    cv = cv_state[:, :3] + cv_state[:, 3:6] * (at - cv_time)[:, None]
    if not np.any(ct_active):
        return cv
    return _where3(ct_active, turn_rate_propagate(ct_state, at - ct_time)[:, :3], cv)


def run_loop(scenarios: Sequence[Scenario], record_stride: int | None = 1,
             cameras: Mapping[int, Any] | None = None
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

    Returns
    -------
    traces : ndarray, shape (n_trials, ceil(n_steps / record_stride), len(TRACE_COLUMNS))
    summary : ndarray, shape (n_trials, len(SUMMARY_COLUMNS))
        As the kernel's: final errors, minimum SI, stopped steps, final command.
    """
    if not scenarios:
        raise ParameterError("batch: must hold at least one scenario (got 0)")
    sim = scenarios[0].simulation
    for s in scenarios[1:]:
        if s.simulation != sim:
            raise ParameterError("batch: all trials must share the [simulation] settings")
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
    # Estimator.
    kf_x = np.zeros((n, 6))
    kf_p = np.tile(np.eye(6), (n, 1, 1))
    kf_on = np.zeros(n, bool)
    kf_t = np.zeros(n)
    kf_since = np.zeros(n)
    kf_count = np.zeros(n)  # updates since the filter (re)started
    ct_x = np.zeros((n, 7))
    ct_p = np.tile(np.eye(7), (n, 1, 1))
    ct_on = np.zeros(n, bool)
    ct_t = np.zeros(n)
    aim_ct = np.zeros(n, bool)
    rejections = np.zeros(n)
    last_accept = np.zeros(n)
    # Supervisor, fallback, loss, integral action, actuators.
    mode = np.full(n, MODE_TRACKING)
    t_mode = np.zeros(n)
    u_prev = np.zeros((n, 3))
    blend = np.zeros((n, 3))
    t_blend = np.zeros(n)
    pid_i = np.zeros((n, 3))
    lost_u = np.zeros((n, 3))
    confirm = np.zeros(n)
    seen = np.zeros((n, 3))
    seen[:, 2] = 1.0
    seen_pos = np.zeros((n, 3))  # world position of the last accepted detection
    aim_kf = np.zeros(n, bool)  # the filter was running when the target was lost
    sweeping = np.zeros(n, bool)
    side = np.ones(n)
    sigma0 = np.zeros((n, 3))
    sigma = np.zeros((n, 3))
    e_ref = np.zeros((n, 3))
    e_sum = np.zeros((n, 3))
    integ_on = np.zeros(n, bool)
    wheels_prev = np.zeros((n, 2))
    residual = np.zeros((n, 2))

    stride = n_steps if record_stride is None else int(record_stride)
    n_rec = 0 if record_stride is None else -(-n_steps // stride)
    min_si = np.full(n, np.inf)
    stopped = np.zeros(n)
    traces = np.zeros((n, n_rec, len(L.TRACE_COLUMNS)))
    rec: dict[str, Any] = {}
    nan3 = np.full((n, 3), np.nan)
    for k in range(n_steps):
        t = times[k]
        target = traj[:, k]
        # World: the exact features (true parameters).
        x_c, y_c, z_c = camera_coordinates(rz, rx, th, phi, target[:, 0], target[:, 1],
                                           target[:, 2], tr["dy"])
        safe_z = np.where(z_c > _MIN_DEPTH, z_c, 1.0)
        true_f = np.stack(features_from_camera(x_c, y_c, safe_z, tr["fx"], tr["fy"],
                                               tr["width"]), axis=1)
        true_f = _where3(z_c > _MIN_DEPTH, true_f, nan3)
        visible = (z_c > _MIN_DEPTH) & _in_image(np.nan_to_num(true_f, nan=-1e9), tr["cx"],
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

        tracking_like = (mode == MODE_TRACKING) | (mode == MODE_FALLBACK)
        # Estimator: reconstruct, gate, update (only while tracking; a reacquisition restarts it).
        kalman = val["kalman"] > 0  # a constant-velocity filter runs for both filter kinds
        turn = val["turn"] > 0
        pos = target_position_from_features(z_meas, cap_pose[:, 0], cap_pose[:, 1],
                                            cap_pose[:, 2], cap_pose[:, 3], nom["fx"], nom["fy"],
                                            nom["width"], nom["dy"])
        r_cov = position_covariance(z_meas, cap_pose[:, 2], cap_pose[:, 3], nom["fx"], nom["fy"],
                                    nom["width"], val["meas_px"])
        use_kf = kalman & valid & tracking_like
        start_kf = use_kf & ~kf_on
        step_kf = use_kf & kf_on
        pred_x, pred_p = kalman_predict(kf_x, kf_p, np.maximum(t_cap - kf_t, 0.0),
                                        val["accel_std"])
        upd_x, upd_p, ok, _ = kalman_update(pred_x, pred_p, pos, r_cov, val["gate"])
        ct_active = turn & ct_on
        if np.any(turn):
            # The turn-rate filter, once started, decides on outliers for both.
            ct_pred_x, ct_pred_p = turn_rate_predict(ct_x, ct_p, np.maximum(t_cap - ct_t, 0.0),
                                                     val["accel_std"], val["turn_accel_std"])
            ct_upd_x, ct_upd_p, ct_ok, _ = kalman_update(ct_pred_x, ct_pred_p, pos, r_cov,
                                                         val["gate"])
            ok = np.where(ct_active, ct_ok, ok)
            ct_step = step_kf & ct_active
            ct_x = np.where(ct_step[:, None], np.where(ok[:, None], ct_upd_x, ct_pred_x), ct_x)
            ct_p = np.where(ct_step[:, None, None],
                            np.where(ok[:, None, None], ct_upd_p, ct_pred_p), ct_p)
            ct_t = np.where(ct_step, t_cap, ct_t)
        # A track is tentative for its first `confirm_frames` updates: a detection it would
        # reject then restarts it there (the first detection may have been the outlier).
        restart = step_kf & ~ok & (kf_count < val["confirm"])
        begin = start_kf | restart
        accepted = np.where(kalman, step_kf & ok | begin, valid & tracking_like)
        init_x = np.concatenate([pos, np.zeros((n, 3))], axis=1)
        init_p = np.zeros((n, 6, 6))
        init_p[:, :3, :3] = r_cov
        init_p[:, 3:, 3:] = np.eye(3) * (val["vel_std"] ** 2)[:, None, None]
        kf_x = np.where(step_kf[:, None], np.where(ok[:, None], upd_x, pred_x), kf_x)
        kf_p = np.where(step_kf[:, None, None], np.where(ok[:, None, None], upd_p, pred_p), kf_p)
        kf_x = np.where(begin[:, None], init_x, kf_x)
        kf_p = np.where(begin[:, None, None], init_p, kf_p)
        kf_t = np.where(use_kf, t_cap, kf_t)
        kf_since = np.where(begin, t_cap, kf_since)
        kf_count = np.where(begin, 1, np.where(step_kf & ok, kf_count + 1, kf_count))
        kf_on = kf_on | start_kf
        ct_on = ct_on & ~restart
        if np.any(turn):
            # Start the turn-rate filter from the constant-velocity one once that has seen the
            # target move for a while (its heading is undefined before).
            start_ct = (turn & step_kf & ~ct_on & (t_cap - kf_since >= val["turn_warmup"])
                        & (np.hypot(kf_x[:, 3], kf_x[:, 5]) > val["turn_min_speed"]))
            new_ct_x, new_ct_p = turn_rate_from_constant_velocity(kf_x, kf_p,
                                                                  val["turn_rate_std"])
            ct_x = np.where(start_ct[:, None], new_ct_x, ct_x)
            ct_p = np.where(start_ct[:, None, None], new_ct_p, ct_p)
            ct_t = np.where(start_ct, kf_t, ct_t)
            ct_on = ct_on | start_ct
        ct_active = turn & ct_on

        rejected = step_kf & ~ok & ~restart
        rejections = np.where(rejected, rejections + 1, np.where(accepted, 0, rejections))
        last_accept = np.where(accepted, t_cap, last_accept)
        seen = _where3(accepted, z_meas, seen)
        seen_pos = _where3(accepted, pos, seen_pos)

        # Feed-forward velocity.
        v_true = target[:, 3:6] * val["velocity_scale"][:, None]
        v_filter = kf_x[:, 3:6]
        if np.any(ct_active):
            v_filter = _where3(ct_active, turn_rate_velocity(turn_rate_propagate(ct_x, t - ct_t)),
                               v_filter)
        v_ff = np.where(val["use_true"][:, None] > 0, v_true,
                        np.where((kalman & kf_on)[:, None], v_filter, 0.0))
        # Features for the law: a fresh measurement, else the filter's prediction re-projected.
        fresh = accepted & (latency == 0)
        now_pos = _filter_position(np.full(n, t), kf_x, kf_t, ct_x, ct_t, ct_active)
        px_c, py_c, pz_c = camera_coordinates(oz, ox, oth, phi, now_pos[:, 0], now_pos[:, 1],
                                              now_pos[:, 2], nom["dy"])
        pz_safe = np.where(pz_c > _MIN_DEPTH, pz_c, 1.0)
        predicted = np.stack(features_from_camera(px_c, py_c, pz_safe, nom["fx"], nom["fy"],
                                                  nom["width"]), axis=1)
        can_predict = kalman & kf_on & (pz_c > _MIN_DEPTH)
        stale = accepted & ~fresh & ~kalman  # delayed measurement and no filter: use it as is
        feats = _where3(fresh | stale, z_meas, _where3(can_predict, predicted, nan3))
        have = fresh | stale | can_predict

        # Loss: too long without an accepted detection, repeated rejections, or the predicted
        # box outside the image.
        nom_in = _in_image(np.nan_to_num(feats, nan=-1e9), nom["cx"], nom["cy"], val["image_w"],
                           val["image_h"])
        lose = loss_detected(tracking_like, t, last_accept, val["timeout"], rejections,
                             val["reject_limit"], ~accepted & have & ~nom_in)
        lost_u = _where3(lose, u_prev, lost_u)
        if np.any(lose):
            # The side a search turns to: where the target was heading in the image (x_i
            # growing: it went right, so turn right), else where it was last seen.
            ahead = _filter_position(np.full(n, t + _SEARCH_LOOKAHEAD), kf_x, kf_t, ct_x, ct_t,
                                     ct_active)
            ax_c, _, az_c = camera_coordinates(oz, ox, oth, phi, ahead[:, 0], ahead[:, 1],
                                               ahead[:, 2], nom["dy"])
            drift = (-nom["fx"] * ax_c / np.where(az_c > _MIN_DEPTH, az_c, 1.0)
                     - predicted[:, 0])
            moving = can_predict & (az_c > _MIN_DEPTH) & (np.abs(drift) > 1.0)
            side = np.where(lose, np.where(moving, -np.sign(drift),
                                           np.where(seen[:, 0] > 0, -1.0, 1.0)), side)
        t_mode = np.where(lose, t, t_mode)
        mode = np.where(lose, MODE_LOST, mode)
        aim_kf = np.where(lose, kf_on, aim_kf)
        sweeping = sweeping & ~lose
        kf_on = kf_on & ~lose
        # The turn-rate filter keeps its state for the search's aim, flagged inactive for use.
        aim_ct = np.where(lose, ct_active, aim_ct)
        ct_on = ct_on & ~lose
        integ_on = integ_on & ~lose
        # Reacquisition: consecutive detections while lost or searching.
        hunting = (mode == MODE_LOST) | (mode == MODE_SEARCHING)
        confirm = np.where(hunting & valid, confirm + 1, 0)
        found = hunting & (confirm >= val["confirm"])
        if np.any(found):
            new_x = np.concatenate([pos, np.zeros((n, 3))], axis=1)
            kf_x = np.where(found[:, None], new_x, kf_x)
            kf_p = np.where(found[:, None, None], init_p, kf_p)
            kf_t = np.where(found, t_cap, kf_t)
            kf_on = kf_on | (found & kalman)
            kf_since = np.where(found, t_cap, kf_since)
            kf_count = np.where(found, 1, kf_count)
            ct_on = ct_on & ~found
            aim_ct = aim_ct & ~found
            last_accept = np.where(found, t_cap, last_accept)
            rejections = np.where(found, 0, rejections)
            seen = _where3(found, z_meas, seen)
            feats = _where3(found, z_meas, feats)
            have = have | found
            mode = np.where(found, MODE_TRACKING, mode)
            confirm = np.where(found, 0, confirm)

        # Supervisor: SI of eq. 11 from the features and the nominal parameters. It switches on
        # the signed index, so that a robot that has overshot under the target (SI large again,
        # on the far side of the singular set) counts as near it too.
        safe_feats = np.where(np.isfinite(feats), feats, 1.0)
        signed_si = np.where(have, signed_singularity_index(
            safe_feats[:, 1], safe_feats[:, 2], phi, nom["fx"], nom["fy"], nom["width"],
            nom["dy"]), np.nan)
        si = np.abs(signed_si)
        supervised = val["supervised"] > 0
        mode, to_fallback, to_law = singularity_switch(mode, signed_si, have, supervised,
                                                       val["si_enter"], val["si_leave"])
        errors = val["desired"] - safe_feats
        pid_e, scale = fallback_errors(safe_feats, phi, val["desired"], val["si_leave"], nom["fx"],
                                       nom["fy"], nom["width"], nom["dy"])
        pid_i = _where3(to_fallback, np.zeros((n, 3)), pid_i)

        # The law (eq. 12), with the integral action's set-point shift.
        rates = val["rates"]
        integ = (val["integral"] > 0) & (mode == MODE_TRACKING) & have
        integ_start = integ & ~integ_on  # (re)start: keep sigma, measure from here
        sigma0 = _where3(integ_start, sigma, sigma0)
        e_ref = _where3(integ_start, errors, e_ref)
        e_sum = _where3(integ_start, np.zeros((n, 3)), e_sum)
        sigma = _where3(integ, integral_correction(errors, e_ref, e_sum, sigma0, rates, val["k_i"],
                                                   dt), sigma)
        integ_on = integ
        desired = val["desired"] - np.where(integ_on[:, None], sigma, 0.0) / rates
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            v, w, w_t, det, _ = tsai_song_law(
                safe_feats[:, 0], safe_feats[:, 1], safe_feats[:, 2], phi, oth,
                v_ff[:, 0], v_ff[:, 1], v_ff[:, 2], desired[:, 0], desired[:, 1], desired[:, 2],
                rates[:, 0], rates[:, 1], rates[:, 2], nom["fx"], nom["fy"], nom["width"],
                nom["dy"])
        u_law = np.stack([v, w, w_t], axis=1)
        law_ok = np.all(np.isfinite(u_law), axis=1) & (si >= val["min_si"])
        at_stop = np.zeros((n, 3))  # the tilt joint at an end stop cannot go further
        at_stop[:, 2] = np.where(phi >= val["tilt_max"], 1.0,
                                 np.where(phi <= val["tilt_min"], -1.0, 0.0))
        pid_u, pid_next = pid_command(pid_e, pid_i, scale, val["kp"], val["ki"],
                                      val["pid_limits"], dt, at_stop)
        in_fallback = (mode == MODE_FALLBACK) & have
        # Bumpless transfer both ways: the gap between the last command and the new
        # controller's first one decays with the blend time. Into the fallback the last
        # command counts only up to the fallback's limits (near the singular set the law's
        # commands grow large, and carrying them on would push the robot further in).
        finite_law = np.where(np.isfinite(u_law), u_law, 0.0)
        limits = val["pid_limits"]
        blend = _where3(to_law | found, u_prev - finite_law, blend)
        blend = _where3(to_fallback, np.clip(u_prev, -limits, limits) - pid_u, blend)
        t_blend = np.where(to_law | found | to_fallback, t, t_blend)
        tau = val["blend_time"]
        fade = np.where(tau > 0, np.exp(-(t - t_blend) / np.where(tau > 0, tau, 1.0)), 0.0)
        u_track = u_law + blend * fade[:, None]
        u_fallback = pid_u + blend * fade[:, None]
        pid_i = _where3(in_fallback, pid_next, pid_i)
        # Lost: ramp down; then search toward where the target was last seen.
        ramp = stop_ramp(t, t_mode, val["stop_time"])
        to_search = (mode == MODE_LOST) & (ramp <= 0.0)
        mode = np.where(to_search, MODE_SEARCHING, mode)
        # The aim: the filter's prediction up to the horizon after the loss (it follows a target
        # that went on moving, or hides), else the last detection's position. Once facing the
        # aim after the horizon without a detection, sweep toward the side the target went.
        t_aim = np.minimum(t, t_mode + val["horizon"]) if np.any(aim_kf) else t
        aim_cv = kf_x[:, :3] + kf_x[:, 3:6] * (t_aim - kf_t)[:, None]
        if np.any(aim_ct):
            aim_cv = _where3(aim_ct, turn_rate_propagate(ct_x, t_aim - ct_t)[:, :3], aim_cv)
        aim = _where3(aim_kf, aim_cv, seen_pos)
        search_u, turn_error = search_command(aim, oz, ox, oth, phi, sweeping, side,
                                              val["search_turn"], val["search_tilt"],
                                              val["tilt_min"], val["tilt_max"])
        past_horizon = (mode == MODE_SEARCHING) & (t - t_mode >= val["horizon"])
        start_sweep = past_horizon & ~sweeping & (np.abs(turn_error) < _AIMED)
        if np.any(start_sweep):  # from now on sweep; this step too
            sweeping = sweeping | start_sweep
            search_u, _ = search_command(aim, oz, ox, oth, phi, sweeping, side,
                                         val["search_turn"], val["search_tilt"],
                                         val["tilt_min"], val["tilt_max"])

        status = np.full(n, STATUS_OK)
        track_now = (mode == MODE_TRACKING) & have
        u = u_prev.copy()  # no features (a drop without a filter): hold the last command
        u = _where3(track_now & law_ok, u_track, u)
        stop = track_now & ~law_ok
        u = _where3(stop, np.zeros((n, 3)), u)
        u = _where3(in_fallback, u_fallback, u)
        u = _where3(mode == MODE_LOST, lost_u * ramp[:, None], u)
        u = _where3(mode == MODE_SEARCHING, search_u, u)
        bad = ~np.all(np.isfinite(u), axis=1)
        u = _where3(bad, np.zeros((n, 3)), u)
        status = np.where(stop | bad, STATUS_STOPPED, status)
        e_sum = np.where(integ_on[:, None], e_sum + errors * dt, e_sum)

        # Actuators: wheels through the nominal wheel base; the plant through the true one.
        right, left = wheels_from_unicycle(u[:, 0], u[:, 1], nom["wheel_base"])
        right, left = limit_wheel_speeds(right, left, wheels_prev[:, 0], wheels_prev[:, 1],
                                         val["max_wheel_speed"], val["max_wheel_accel"], dt)
        wheels_prev = np.stack([right, left], axis=1)
        fb = val["error_feedback"] > 0
        right_q, res_r = quantize(right, val["quantum"], residual[:, 0], fb)
        left_q, res_l = quantize(left, val["quantum"], residual[:, 1], fb)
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
                "det_b": np.where(have, det, np.nan),
                "target_vx_est": v_ff[:, 0], "target_vy_est": v_ff[:, 1],
                "target_vz_est": v_ff[:, 2],
                "x_i_meas": np.where(valid, z_meas[:, 0], np.nan),
                "y_i_meas": np.where(valid, z_meas[:, 1], np.nan),
                "d_x_meas": np.where(valid, z_meas[:, 2], np.nan),
                "wheel_r": right_q, "wheel_l": left_q, "status": status, "mode": mode,
            }
            if k % stride == 0 and n_rec:
                traces[:, k // stride] = np.stack([rec[c] for c in L.TRACE_COLUMNS], axis=1)
        # Plant and odometry over the period.
        rz, rx, th = unicycle_arc(rz, rx, th, v_true, w_true, dt)
        oz, ox, oth = unicycle_arc(oz, ox, oth, v_odo, w_odo, dt)
        phi, _ = integrate_tilt(phi, u[:, 2], val["max_tilt_rate"], val["tilt_min"],
                                val["tilt_max"], dt)
        u_prev = u
    summary = np.zeros((n, len(L.SUMMARY_COLUMNS)))
    summary[:, 0:3] = val["desired"] - np.stack([rec["x_i"], rec["y_i"], rec["d_x"]], axis=1)
    summary[:, 3] = min_si
    summary[:, 4] = stopped
    summary[:, 5:8] = np.stack([rec["v"], rec["w"], rec["w_t"]], axis=1)
    return traces, summary
