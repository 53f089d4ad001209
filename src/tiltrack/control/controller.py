"""The whole controller of a real robot, compiled: one step for one trial (numba).

What it does with each delivered measurement (design notes, sec. 4), in this order:
1. the tracker (`tiltrack.estimation.tracker`) reconstructs the target from the features and
   the odometry at capture time, gates, and filters its velocity;
2. the supervisor (`tiltrack.control.supervision`) decides loss, reacquisition, and the switch
   to the PID fallback near the singular set of eq. 10-11;
3. the laws (`tiltrack.control.laws`): eq. 12 with its integral action, the fallback, the
   stop ramp or the search give the command;
4. the actuators' limits bound it whatever the mode (`tiltrack.control.actuators`).
The controller only sees its nominal parameters, its odometry, its tilt joint and its
measurements. Its state and parameters are numpy structured records (`CONTROLLER_STATE`,
`CONTROLLER_PARAMS`), one per trial, built of each part's own record; the simulator's loop
(`tiltrack.sim.loop`, and through it live mode) calls `controller_step` per trial and step,
and `ControllerStepper` calls it for one robot from Python (the ROS 2 controller node).

The policy when there are no features, and when the law is refused (one home,
`tiltrack.control.modes`): where a filter runs, the law's features are its estimate
re-projected, and past `loss.timeout` without a detection the law coasts on them while the
prediction is trustworthy (`supervision.coast_trusted`); without features (no detection and no
prediction, a target closer than `MIN_DEPTH` included) the last command is held until the loss
rule declares the target lost, then the stop ramp and the search take over; where the law's
command is not finite or SI is below `min_si`, the command is zero and the status
`STATUS_STOPPED`.
"""

import math
import sys
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from numba.extending import register_jitable
from numpy.typing import NDArray

from tiltrack import actuation, controllers
from tiltrack._jit import Record, Vector, compiled_kernel, is_cached
from tiltrack.control import actuators, baselines, laws, modes, supervision, tsai_song
from tiltrack.control.actuators import LIMIT_PARAMS, limit_command
from tiltrack.control.baselines import KIND_PID, KIND_TSAI_SONG, baseline_command, pid_advance
from tiltrack.control.laws import (
    LAW_PARAMS,
    LAW_STATE,
    blend_fade,
    fallback_command,
    integral_setpoint,
    law_command,
)
from tiltrack.control.modes import (
    EVENT_DETECTION,
    EVENT_LOSS,
    EVENT_LOSS_COASTED,
    EVENT_REGAINED,
    EVENT_STOPPED,
    MODE_COASTING,
    MODE_FALLBACK,
    MODE_LOST,
    MODE_SEARCHING,
    MODE_TRACKING,
    STATUS_OK,
    STATUS_STOPPED,
    mode_after,
    takes,
)
from tiltrack.control.supervision import (
    AIMED,
    SEARCH_LOOKAHEAD,
    SUPERVISOR_PARAMS,
    SUPERVISOR_STATE,
    bearing_and_rate,
    coast_trusted,
    declare_lost,
    in_image,
    is_tracking,
    loss_detected,
    reacquired,
    search_command,
    search_side,
    singularity_switch,
    stop_ramp,
    sweep_offset,
)
from tiltrack.control.tsai_song import law_accepted
from tiltrack.controllers import controller_code
from tiltrack.estimation import tracker
from tiltrack.estimation.tracker import (
    TRACKER_PARAMS,
    TRACKER_SCRATCH,
    TRACKER_STATE,
    assumed_noise_px,
    filter_position,
    filter_state,
    predicted_features,
    predicted_spread,
    seen_position,
    start_track,
    track,
    turn_active,
)
from tiltrack.model import image_model, kinematics, projection
from tiltrack.model.image_model import signed_singularity_index_rotated
from tiltrack.model.projection import MIN_DEPTH, camera_coordinates_rotated
from tiltrack.params import Scenario

__all__ = ["CONTROLLER_PARAMS", "CONTROLLER_STATE", "NOMINAL", "SOURCES", "STEP_OUTPUT",
           "ControllerStepper", "controller_params", "controller_step",
           "initial_controller_state", "kernels_cached"]

NOMINAL = np.dtype([(name, "f8") for name in ("fx", "fy", "cx", "cy", "width", "dy",
                                               "wheel_base")])
"""What the controller believes of its camera, target and robot (`Nominal.resolve`)."""

CONTROLLER_PARAMS = np.dtype([
    ("nominal", NOMINAL), ("tracker", TRACKER_PARAMS), ("supervisor", SUPERVISOR_PARAMS),
    ("law", LAW_PARAMS), ("limits", LIMIT_PARAMS),
    ("use_true", "?"),          # feed the true target velocity forward (a simulation's 'true')
    ("velocity_scale", "f8"),   # times this factor
])
"""Everything the controller knows, one record per trial."""

CONTROLLER_WORK = np.dtype([
    ("features", "f8", (3,)),   # the law's features, 1.0 where there are none (finite arithmetic)
    ("errors", "f8", (3,)),     # X_e = X_f - those features (eq. 6)
    ("desired", "f8", (3,)),    # the law's set point (the integral action's shift included)
    ("pid_u", "f8", (3,)),      # the fallback's command
])
"""Work arrays of one controller step (so that a step allocates nothing)."""

CONTROLLER_STATE = np.dtype([
    ("tracker", TRACKER_STATE), ("supervisor", SUPERVISOR_STATE), ("law", LAW_STATE),
    ("u_prev", "f8", (3,)),     # the last command (v, w, w_t), after the limits
    ("scratch", TRACKER_SCRATCH),
    ("work", CONTROLLER_WORK),
])
"""Everything the controller carries from one step to the next, one record per trial."""

STEP_OUTPUT = np.dtype([
    ("command", "f8", (3,)),    # (v, w, w_t): finite, within the controller's limits
    ("status", "i8"),           # tiltrack.control.modes.STATUS_*
    ("mode", "i8"),             # the mode after the step
    ("features", "f8", (3,)),   # what the law used (a detection or the prediction); NaN: none
    ("si", "f8"),               # SI of eq. 11 from them [px]; NaN without features
    ("det_b", "f8"),            # det B_i of eq. 10; NaN without features
    ("velocity", "f8", (3,)),   # the target velocity fed forward [m/s]
    ("accepted", "?"),          # the delivered detection passed the gate
    ("noise_px", "f8"),         # the pixel noise the filter assumes now [px]; NaN: no filter
])
"""What a controller step gives."""

SOURCES = (tracker, supervision, laws, baselines, actuators, actuation, modes, tsai_song,
           image_model, kinematics, projection, controllers, sys.modules[__name__])
"""The modules whose functions `controller_step` compiles in (for the kernels' cache key)."""


def initial_controller_state(n: int) -> NDArray[np.void]:
    """The controller before the first step, for n trials: tracking, filters off, no command.

    Parameters
    ----------
    n : int
        Number of trials.

    Returns
    -------
    ndarray of structured records, shape (n,)
    """
    state = np.zeros(n, CONTROLLER_STATE)
    state["tracker"] = tracker.initial_tracker_state(n)
    state["supervisor"] = supervision.initial_supervisor_state(n)
    state["law"] = laws.initial_law_state(n)
    return state


def controller_params(scenarios: Sequence[Scenario]) -> NDArray[np.void]:
    """The controller's side of each scenario (its nominal parameters and settings).

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial.

    Returns
    -------
    ndarray of CONTROLLER_PARAMS, shape (n,)
    """
    out = np.zeros(len(scenarios), CONTROLLER_PARAMS)
    for i, s in enumerate(scenarios):
        p = out[i]
        for name, value in s.nominal.resolve(s.camera, s.robot, s.target).items():
            p["nominal"][name] = value
        est, loss, sup, ctl = s.estimator, s.loss, s.supervisor, s.controller
        trk = p["tracker"]
        trk["kalman"] = est.kind in ("kalman", "turn_rate")
        trk["turn"] = est.kind == "turn_rate"
        trk["accel_std"], trk["turn_accel_std"] = est.process_noise, est.turn_process_noise
        trk["turn_rate_std"], trk["turn_warmup"] = est.initial_turn_rate_std, est.turn_warmup
        trk["turn_min_speed"], trk["meas_px"] = est.turn_min_speed, est.measurement_noise_px
        trk["vel_std"], trk["gate"], trk["confirm"] = (est.initial_velocity_std, est.gate,
                                                       loss.confirm_frames)
        trk["adaptive"], trk["robust_after"] = est.adaptive_noise, est.robust_after
        trk["gross_gate"] = est.gross_gate
        trk["noise_log_max"] = 2.0 * math.log(max(tracker.NOISE_CEILING_PX
                                                  / est.measurement_noise_px, 1.0))
        spv = p["supervisor"]
        spv["supervised"], spv["si_enter"] = sup.enabled, sup.si_threshold
        spv["si_leave"] = sup.si_threshold + sup.hysteresis
        spv["timeout"], spv["reject_limit"] = loss.timeout, loss.reject_limit
        spv["stop_time"], spv["search_turn"] = loss.stop_time, loss.search_turn_rate
        spv["search_tilt"], spv["horizon"] = loss.search_tilt_rate, loss.predict_horizon
        spv["confirm"] = loss.confirm_frames
        spv["image_w"], spv["image_h"] = s.camera.image_width, s.camera.image_height
        spv["coast_horizon"], spv["coast_spread"] = loss.coast_horizon, loss.coast_spread
        spv["search_predicted"] = loss.search == "predicted"
        law = p["law"]
        law["desired"], law["rates"], law["min_si"] = ctl.desired, ctl.rates, ctl.min_si
        law["integral"], law["k_i"] = ctl.integral, ctl.integral_rate
        law["kp"], law["ki"] = sup.kp, sup.ki
        law["pid_limits"] = (sup.max_speed, sup.max_turn_rate, sup.max_tilt_rate)
        law["si_goal"], law["blend_time"] = sup.si_threshold + sup.hysteresis, sup.blend_time
        law["kind"] = controller_code(ctl.kind)
        law["ibvs_gain"], law["ibvs_damping"] = ctl.ibvs_gain, ctl.ibvs_damping
        law["pid_kp"], law["pid_ki"], law["pid_kd"] = ctl.pid_kp, ctl.pid_ki, ctl.pid_kd
        law["pbvs_gain"], law["learned_weights"] = ctl.pbvs_gain, ctl.learned_weights
        limits = p["limits"]
        for name, value in s.nominal.resolve_limits(s.actuators).items():
            limits[name] = value
        limits["wheel_base"] = p["nominal"]["wheel_base"]
        p["use_true"], p["velocity_scale"] = est.kind == "true", est.velocity_scale
    return out


@register_jitable
def _search_rates(state: Record, prm: Record, t: float, oz: float, ox: float, oth: float,
                  phi: float) -> Any:
    """The search's turn and tilt rates (v = 0), from the odometry and tilt now.

    The aim: the filter's prediction up to the horizon after the loss (it follows a target
    that went on moving, or hides), else the last detection's position; with the 'predicted'
    search, turned to the bearing extrapolated at the rate it was changing. Facing the aim after
    the horizon without a detection, it sweeps on: back and forth about the bearing
    ('predicted'), or one way round ('last_seen').
    """
    trk, sup = state.tracker, state.supervisor
    spv, lim, nom = prm.supervisor, prm.limits, prm.nominal
    predicted = spv.search_predicted and sup.aim_kf
    if sup.aim_kf:
        aim_x, aim_y, aim_z = filter_position(trk, sup.aim_ct, min(t, sup.t_mode + spv.horizon))
    else:
        aim_x, aim_y, aim_z = seen_position(trk, nom)
    if predicted:
        bearing = sup.bearing + sup.bearing_rate * (t - sup.t_mode)
        if sup.sweeping:
            bearing += sweep_offset(t - sup.t_sweep, spv.search_turn,
                                    math.atan2(0.5 * spv.image_w, nom.fx), sup.side)
        reach = math.hypot(aim_x - ox, aim_z - oz)
        aim_x, aim_z = ox + reach * math.sin(bearing), oz + reach * math.cos(bearing)
    search_w, search_wt, turn_error = search_command(
        aim_x, aim_y, aim_z, oz, ox, oth, phi, sup.sweeping and not predicted, sup.side,
        spv.search_turn, spv.search_tilt, lim.tilt_min, lim.tilt_max)
    if t - sup.t_mode >= spv.horizon and not sup.sweeping and abs(turn_error) < AIMED:
        sup.sweeping = True  # from now on sweep (the 'last_seen' search: this step too)
        sup.t_sweep = t
        if not predicted:
            search_w, search_wt, _ = search_command(
                aim_x, aim_y, aim_z, oz, ox, oth, phi, True, sup.side, spv.search_turn,
                spv.search_tilt, lim.tilt_min, lim.tilt_max)
    return search_w, search_wt


@register_jitable
def controller_step(state: Record, prm: Record, t: float, dt: float, z: Vector, valid: bool,
                    t_cap: float, pose: Vector, oz: float, ox: float, oth: float, phi: float,
                    sin_oth: float, cos_oth: float, sin_phi: float, cos_phi: float,
                    true_velocity: Vector, out: Record) -> Any:
    """One control step of one trial: estimate, supervise, command (eq. 8/12 with its
    safeguards); the state is updated in place and the result written into `out`.

    Parameters
    ----------
    state : CONTROLLER_STATE record
        The state after the previous step (updated).
    prm : CONTROLLER_PARAMS record
    t, dt : float
        The step's time and the control period [s].
    z : ndarray, shape (3,)
        The delivered features (x_i, y_i, d_x) in the controller's pixel convention [px].
    valid : bool
        They are a detection (False: a dropped frame, a miss, nothing yet).
    t_cap : float
        When their frame was captured [s]; earlier than t under latency.
    pose : ndarray, shape (4,)
        Odometry (z, x, theta) and tilt at the capture time.
    oz, ox, oth, phi : float
        Odometry and tilt now.
    sin_oth, cos_oth, sin_phi, cos_phi : float
        The sines and cosines of oth and phi (a caller that holds them passes them: every
        equation of the step shares them).
    true_velocity : ndarray, shape (3,)
        The target's true velocity (fed forward by the estimator 'true' only).
    out : STEP_OUTPUT record
        Written.
    """
    trk, sup, law = state.tracker, state.supervisor, state.law
    nom, lim, spv = prm.nominal, prm.limits, prm.supervisor
    scratch = state.scratch
    u_prev = state.u_prev
    tracking = is_tracking(sup)
    coasting = sup.mode == MODE_COASTING
    # Lost or searching, a detection is checked against the kept prediction while that is
    # within the coasting horizon (of a confirmed track): passing the gate, it resumes at once.
    against_kept = (takes(sup.mode, EVENT_REGAINED) and valid and sup.aim_kf
              and spv.coast_horizon > 0
              and trk.kf_count >= prm.tracker.confirm
              and t_cap - trk.last_accept <= spv.coast_horizon)
    if against_kept:
        trk.kf_on = True
        trk.ct_on = sup.aim_ct
    accepted, weighted = track(trk, prm.tracker, z, valid, t_cap, pose,
                               tracking or coasting or against_kept, nom, scratch)
    if against_kept and not accepted:
        trk.kf_on = False
        trk.ct_on = False
    use_turn = turn_active(trk, prm.tracker)
    kalman_on = prm.tracker.kalman and trk.kf_on

    # The target now as the filter has it: position and velocity.
    tx, ty, tz, tvx, tvy, tvz = (filter_state(trk, use_turn, t) if kalman_on
                                 else (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    # Feed-forward velocity: the truth (a simulation's 'true'), else the filter's, else none.
    if prm.use_true:
        vff0 = true_velocity[0] * prm.velocity_scale
        vff1 = true_velocity[1] * prm.velocity_scale
        vff2 = true_velocity[2] * prm.velocity_scale
    else:
        vff0, vff1, vff2 = tvx, tvy, tvz
    # Features for the law: the filter's estimate re-projected where a filter runs (it weighs
    # a detection by its noise, and bridges drops and latency) and its track is confirmed (a
    # tentative one rests on a single detection, which may be wild: none, the last command
    # is held), else the detection as it is (without a filter; or a fresh one the filter
    # could not use at all, a degenerate box, which the law refuses).
    p0, p1, p2, depth = 0.0, 0.0, 0.0, -np.inf
    if kalman_on:
        p0, p1, p2, depth = predicted_features(tx, ty, tz, oz, ox, sin_oth, cos_oth, sin_phi,
                                               cos_phi, nom)
    usable = kalman_on and depth > MIN_DEPTH
    can_predict = usable and trk.kf_count >= prm.tracker.confirm
    direct = accepted and (not prm.tracker.kalman or (not weighted and t_cap >= t
                                                      and not usable))
    feats = out.features
    if can_predict:
        feats[0], feats[1], feats[2] = p0, p1, p2
    elif direct:
        feats[0], feats[1], feats[2] = z[0], z[1], z[2]
    else:
        feats[0], feats[1], feats[2] = np.nan, np.nan, np.nan
    have = can_predict or direct

    # Loss: too long without an accepted detection, repeated rejections, or the predicted box
    # outside the image. Past the timeout a trustworthy prediction is coasted on instead.
    outside = (not accepted and have
               and not in_image(feats[0], feats[1], feats[2], nom.cx, nom.cy, spv.image_w,
                                spv.image_h))
    lose = False
    if accepted and takes(sup.mode, EVENT_DETECTION):
        sup.mode = mode_after(sup.mode, EVENT_DETECTION)  # coasting: tracking again, at once
    elif takes(sup.mode, EVENT_LOSS) and loss_detected(t, trk.last_accept, trk.rejections,
                                                       outside, spv):
        # (Not out of the fallback, nor on a tentative track or after rejections.)
        trusted = False
        if (takes(sup.mode, EVENT_LOSS_COASTED) and can_predict and spv.coast_horizon > 0
                and trk.kf_count >= prm.tracker.confirm and trk.rejections < spv.reject_limit):
            spread_x, spread_y = predicted_spread(trk, prm.tracker, use_turn, t, oz, ox,
                                                  sin_oth, cos_oth, sin_phi, cos_phi, nom,
                                                  scratch)
            trusted = coast_trusted(t - trk.last_accept, not outside, spread_x, spread_y, spv)
        if trusted:
            sup.mode = mode_after(sup.mode, EVENT_LOSS_COASTED)
        else:
            lose = True
    if lose:
        # The side a search turns to: where the filter says the target is heading in the image
        # ('last_seen'), or the way its bearing was turning ('predicted').
        ax, ay, az = filter_position(trk, use_turn, t + SEARCH_LOOKAHEAD)
        ax_c, _, az_c = camera_coordinates_rotated(oz, ox, sin_oth, cos_oth, sin_phi, cos_phi,
                                                   ax, ay, az, nom.dy)
        drift = -nom.fx * ax_c / (az_c if az_c > MIN_DEPTH else 1.0) - p0
        moving = can_predict and az_c > MIN_DEPTH and abs(drift) > 1.0
        side = search_side(drift, moving, trk.seen[0])
        bearing, bearing_rate = bearing_and_rate(tx, tz, tvx, tvz, oz, ox)
        if spv.search_predicted and kalman_on and bearing_rate != 0.0:
            side = 1.0 if bearing_rate > 0 else -1.0
        declare_lost(sup, t, u_prev, side)
        sup.bearing, sup.bearing_rate = bearing, bearing_rate
        sup.aim_kf = trk.kf_on
        # The turn-rate filter keeps its state for the search's aim, flagged inactive for use.
        sup.aim_ct = use_turn
        trk.kf_on = False
        trk.ct_on = False
        law.integ_on = False
    # Reacquisition: a detection within the gate of the kept prediction resumes at once;
    # otherwise consecutive detections while lost or searching restart the track.
    regained = against_kept and accepted
    if regained:
        sup.mode = mode_after(sup.mode, EVENT_REGAINED)
        sup.aim_ct = False
    found = reacquired(sup, valid, spv)
    if found:
        tracker.reconstruct(z, pose, nom.fx, nom.fy, nom.width, nom.dy,
                            assumed_noise_px(trk, prm.tracker), scratch.pos, scratch.r)
        start_track(trk, scratch.pos, scratch.r, prm.tracker.vel_std, t_cap)
        if prm.tracker.kalman:
            trk.kf_on = True
        trk.ct_on = False
        trk.last_accept = t_cap
        trk.rejections = 0.0
        for i in range(3):
            trk.seen[i] = z[i]
            feats[i] = z[i]
        have = True
    found = found or regained

    # Supervisor: the signed SI of eq. 11 from the features and the nominal parameters.
    f0 = feats[0] if math.isfinite(feats[0]) else 1.0
    f1 = feats[1] if math.isfinite(feats[1]) else 1.0
    f2 = feats[2] if math.isfinite(feats[2]) else 1.0
    safe = state.work.features
    safe[0], safe[1], safe[2] = f0, f1, f2
    signed_si = (signed_singularity_index_rotated(f1, f2, sin_phi, cos_phi, nom.fx, nom.fy,
                                                  nom.width, nom.dy) if have else np.nan)
    si = abs(signed_si)
    to_fallback, to_law = singularity_switch(sup, signed_si, have, spv)
    errors = state.work.errors
    for i in range(3):
        errors[i] = prm.law.desired[i] - safe[i]
    if to_fallback:
        for i in range(3):
            law.pid_i[i] = 0.0

    # The law (eq. 12) with the integral action's set-point shift.
    integ = prm.law.integral and sup.mode == MODE_TRACKING and have
    desired = state.work.desired
    hold = prm.law.integral and sup.mode == MODE_COASTING
    integral_setpoint(law, prm.law, errors, integ, hold, dt, desired)
    kind = prm.law.kind
    if kind == KIND_TSAI_SONG:
        v, w, w_t, det = law_command(safe, sin_phi, cos_phi, sin_oth, cos_oth,
                                     (vff0, vff1, vff2), desired, prm.law, nom)
    else:  # a baseline, through the same safeguards
        v, w, w_t, det = baseline_command(kind, safe, oz, ox, oth, phi, sin_oth, cos_oth,
                                          sin_phi, cos_phi, (vff0, vff1, vff2), desired, si,
                                          law, prm.law, nom, dt)
    law_ok = law_accepted(v, w, w_t, si, prm.law.min_si)
    at_stop = 1.0 if phi >= lim.tilt_max else (-1.0 if phi <= lim.tilt_min else 0.0)
    pid_u = state.work.pid_u
    in_fallback = sup.mode == MODE_FALLBACK and have
    n0, n1, n2 = 0.0, 0.0, 0.0
    if in_fallback or to_fallback:
        n0, n1, n2 = fallback_command(law, prm.law, safe, sin_phi, cos_phi, nom, at_stop, dt,
                                      pid_u)
    # Bumpless transfer both ways: the gap between the last command and the new controller's
    # first one decays with the blend time. Into the fallback the last command counts only up
    # to the fallback's limits (near the singular set the law's commands grow large).
    if to_law or found:
        law.blend[0] = u_prev[0] - (v if math.isfinite(v) else 0.0)
        law.blend[1] = u_prev[1] - (w if math.isfinite(w) else 0.0)
        law.blend[2] = u_prev[2] - (w_t if math.isfinite(w_t) else 0.0)
    if to_fallback:
        for i in range(3):
            lim_i = prm.law.pid_limits[i]
            law.blend[i] = min(max(u_prev[i], -lim_i), lim_i) - pid_u[i]
    if to_law or found or to_fallback:
        law.t_blend = t
    gap = law.blend[0] != 0.0 or law.blend[1] != 0.0 or law.blend[2] != 0.0
    fade = blend_fade(law, prm.law, t) if gap else 0.0  # (no gap: nothing to fade)
    if in_fallback:
        law.pid_i[0], law.pid_i[1], law.pid_i[2] = n0, n1, n2
    # Lost: ramp down; then search.
    ramp = stop_ramp(t, sup.t_mode, spv.stop_time)
    if ramp <= 0.0 and takes(sup.mode, EVENT_STOPPED):
        sup.mode = mode_after(sup.mode, EVENT_STOPPED)
    search_w, search_wt = 0.0, 0.0
    if sup.mode == MODE_SEARCHING:
        search_w, search_wt = _search_rates(state, prm, t, oz, ox, oth, phi)

    status = STATUS_OK
    u = out.command
    # Coasting, the law runs on the predicted features with the same safeguards.
    track_now = (sup.mode == MODE_TRACKING or sup.mode == MODE_COASTING) and have
    stop = track_now and not law_ok
    if sup.mode == MODE_SEARCHING:
        u[0], u[1], u[2] = 0.0, search_w, search_wt
    elif sup.mode == MODE_LOST:
        for i in range(3):
            u[i] = sup.lost_u[i] * ramp
    elif in_fallback:
        for i in range(3):
            u[i] = pid_u[i] + law.blend[i] * fade
    elif stop:
        u[0], u[1], u[2] = 0.0, 0.0, 0.0
    elif track_now:
        u[0] = v + law.blend[0] * fade
        u[1] = w + law.blend[1] * fade
        u[2] = w_t + law.blend[2] * fade
    else:
        for i in range(3):
            u[i] = u_prev[i]  # no features (a drop without a filter): hold the last command
    if not (math.isfinite(u[0]) and math.isfinite(u[1]) and math.isfinite(u[2])):
        u[0], u[1], u[2] = 0.0, 0.0, 0.0
        status = STATUS_STOPPED
    if stop:
        status = STATUS_STOPPED
    # Whatever the mode, the command is one the robot can carry out: the stop ramp and the
    # search start from it, and a switch between modes goes through the acceleration limit.
    raw0, raw1, raw2 = u[0], u[1], u[2]
    limit_command(u, u_prev, phi, lim, dt,
                  sup.mode == MODE_LOST or sup.mode == MODE_SEARCHING)
    if law.integ_on:
        for i in range(3):
            law.e_sum[i] = law.e_sum[i] + errors[i] * dt
    if kind == KIND_PID:
        pid_advance(safe, desired, law, nom, dt, track_now and law_ok, u[0] != raw0,
                    u[1] != raw1, u[2] != raw2)
    for i in range(3):
        u_prev[i] = u[i]
    out.velocity[0], out.velocity[1], out.velocity[2] = vff0, vff1, vff2
    out.status = status
    out.mode = sup.mode
    out.si = si
    out.det_b = det if have else np.nan
    out.accepted = accepted
    out.noise_px = assumed_noise_px(trk, prm.tracker) if prm.tracker.kalman else np.nan


_step_kernel = compiled_kernel(*SOURCES)


@_step_kernel
def _step_one(state: Any, prm: Any, t: float, dt: float, z: Any, valid: bool, t_cap: float,
              pose: Any, oz: float, ox: float, oth: float, phi: float, true_velocity: Any,
              out: Any) -> None:
    controller_step(state[0], prm[0], t, dt, z, valid, t_cap, pose, oz, ox, oth, phi,
                    math.sin(oth), math.cos(oth), math.sin(phi), math.cos(phi), true_velocity,
                    out[0])


def kernels_cached() -> bool:
    """Whether the one-robot step's kernel is compiled already (`_jit.is_cached`)."""
    return is_cached(_step_one)


class ControllerStepper:
    """`controller_step` for one robot, called from Python: the ROS 2 node, tests, tools.

    Parameters
    ----------
    scenario : Scenario
        What the controller believes (its nominal parameters) and its settings.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.params = controller_params([scenario])
        self.state = initial_controller_state(1)
        self.output = np.zeros(1, STEP_OUTPUT)
        self._inputs = (np.zeros(3), np.zeros(4), np.zeros(3))  # reused: no allocation a step
        # Compile (or load from the cache) now, on a throwaway state: a node's first box must
        # not wait for the compiler.
        _step_one(initial_controller_state(1), self.params, 0.0, 0.1, np.ones(3), False, 0.0,
                  np.zeros(4), 0.0, 0.0, 0.0, 0.0, np.zeros(3), np.zeros(1, STEP_OUTPUT))

    def set_scenario(self, scenario: Scenario) -> None:
        """New parameters and settings from the next step on; the state is kept."""
        self.params = controller_params([scenario])

    def reset_command(self) -> None:
        """The robot was stopped from outside (a watchdog): the limits start from rest."""
        self.state["u_prev"] = 0.0

    def step(self, t: float, dt: float, features: NDArray[np.float64] | None,
             capture_time: float, capture_pose: Sequence[float], odometry: Sequence[float],
             tilt: float, true_velocity: Sequence[float] = (0.0, 0.0, 0.0)) -> np.void:
        """One control step.

        Parameters
        ----------
        t, dt : float
            Now and the time since the last step [s].
        features : ndarray, shape (3,), or None
            The detection (x_i, y_i, d_x) [px]; None (or not finite): none this step.
        capture_time : float
            When its frame was taken [s].
        capture_pose : sequence of 4 float
            Odometry (z, x, theta) and tilt at the capture.
        odometry : sequence of 3 float
            Odometry (z, x, theta) now.
        tilt : float
            phi now [rad].
        true_velocity : sequence of 3 float
            Fed forward by the estimator 'true' only.

        Returns
        -------
        numpy.void
            A `STEP_OUTPUT` record (a read-only copy).
        """
        # Element by element, with Python floats: a box's whole step takes a few microseconds
        # (numpy calls on three numbers cost more than the compiled step).
        z, pose, velocity = self._inputs
        valid = features is not None
        if features is not None:
            z[0], z[1], z[2] = float(features[0]), float(features[1]), float(features[2])
            valid = math.isfinite(z[0]) and math.isfinite(z[1]) and math.isfinite(z[2])
        if not valid:
            z[0] = z[1] = z[2] = 0.0
        pose[0], pose[1], pose[2], pose[3] = capture_pose
        velocity[0], velocity[1], velocity[2] = true_velocity
        oz, ox, oth = odometry
        _step_one(self.state, self.params, float(t), float(dt), z, valid, float(capture_time),
                  pose, float(oz), float(ox), float(oth), float(tilt), velocity, self.output)
        # A read-only copy through bytes (a structured array's own copy is ten times slower).
        return cast(np.void, np.frombuffer(self.output.tobytes(), STEP_OUTPUT)[0])
