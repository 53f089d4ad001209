"""The test oracle: the numpy controller step that `tiltrack.control.controller` was compiled
from (issue 10), one step at a time over a leading trial axis, with its state in a dataclass of
arrays. `tests/oracle/numpy_loop.py` runs it.

It holds the policy without what issue 16 added (coasting, the reacquisition by the gate, the
'predicted' search, the noise estimate and the Huber-weighted updates):
`tiltrack.scenario.legacy_tracking` turns those off in a scenario, and `controller_params`
refuses a scenario that has them on. What issue 16 kept
in every case, the law's features from the filter where one runs, it holds too."""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tests.oracle.integral import integral_correction
from tests.oracle.kalman import (
    kalman_predict,
    kalman_update,
    position_covariance,
    target_position_from_features,
)
from tests.oracle.limits import limit_command
from tests.oracle.pid import fallback_errors, pid_command
from tests.oracle.supervisor import (
    loss_detected,
    search_command,
    singularity_switch,
    stop_ramp,
)
from tests.oracle.turn_rate import (
    turn_rate_from_constant_velocity,
    turn_rate_predict,
    turn_rate_propagate,
    turn_rate_velocity,
)
from tiltrack.control.modes import (
    MODE_FALLBACK,
    MODE_LOST,
    MODE_SEARCHING,
    MODE_TRACKING,
    STATUS_OK,
    STATUS_STOPPED,
)
from tiltrack.control.supervision import AIMED, SEARCH_LOOKAHEAD
from tiltrack.control.tsai_song import tsai_song_law
from tiltrack.model.image_model import signed_singularity_index
from tiltrack.model.projection import (
    MIN_DEPTH,
    camera_coordinates,
    features_from_camera,
    features_in_image,
)
from tiltrack.params import Scenario
from tiltrack.sim.loop import Delivery

__all__ = [
    "ControllerParams",
    "ControllerState",
    "Delivery",
    "StepOutput",
    "controller_params",
    "controller_step",
    "initial_controller_state",
]


Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


@dataclass(frozen=True)
class ControllerParams:
    """What the controller knows, per trial: each entry is an array over the trials.

    Attributes
    ----------
    nominal : dict of str to ndarray, shape (n,)
        fx, fy, cx, cy, width, dy, wheel_base: the parameters it believes (`Nominal.resolve`).
    values : dict of str to ndarray
        Its settings (gains, thresholds, the command limits of `Nominal.resolve_limits`),
        shape (n,) or (n, 3).
    """

    nominal: dict[str, Array]
    values: dict[str, Array]

    @property
    def n(self) -> int:
        """Number of trials."""
        return int(self.nominal["fx"].shape[0])


def _per_trial(scenarios: Sequence[Scenario], get: Callable[[Scenario], Any]) -> Array:
    return np.array([get(s) for s in scenarios], dtype=float)


_SCALARS: dict[str, Callable[[Scenario], Any]] = {
    "image_w": lambda s: s.camera.image_width, "image_h": lambda s: s.camera.image_height,
    "min_si": lambda s: s.controller.min_si, "integral": lambda s: s.controller.integral,
    "k_i": lambda s: s.controller.integral_rate,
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
_TRIPLES: dict[str, Callable[[Scenario], Any]] = {
    "desired": lambda s: s.controller.desired, "rates": lambda s: s.controller.rates,
    "kp": lambda s: s.supervisor.kp, "ki": lambda s: s.supervisor.ki,
    "pid_limits": lambda s: (s.supervisor.max_speed, s.supervisor.max_turn_rate,
                             s.supervisor.max_tilt_rate),
}


def _is_legacy(s: Scenario) -> bool:
    return (s.loss.coast_horizon == 0 and s.loss.search == "last_seen"
            and not s.estimator.adaptive_noise and s.estimator.robust_after == 0)


def controller_params(scenarios: Sequence[Scenario]) -> ControllerParams:
    """The controller's side of each scenario: nominal parameters and settings.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial.

    Returns
    -------
    ControllerParams
    """
    if not all(_is_legacy(s) for s in scenarios):
        raise ValueError("the oracle holds the policy without coasting, the noise estimate and "
                         "the Huber updates: pass legacy_tracking(scenario)")
    resolved = [s.nominal.resolve(s.camera, s.robot, s.target) for s in scenarios]
    nominal = {k: np.array([r[k] for r in resolved], dtype=float) for k in resolved[0]}
    values = {k: _per_trial(scenarios, f) for k, f in (_SCALARS | _TRIPLES).items()}
    # The command limits it applies (tests/oracle/limits.py), the robot's unless [nominal]
    # says otherwise.
    limits = [s.nominal.resolve_limits(s.actuators) for s in scenarios]
    values |= {k: np.array([lim[k] for lim in limits], dtype=float) for k in limits[0]}
    return ControllerParams(nominal, values)


@dataclass(frozen=True)
class ControllerState:
    """Everything the controller carries from one step to the next, per trial.

    Attributes
    ----------
    kf_x, kf_p, kf_on, kf_t, kf_since, kf_count : ndarray
        Constant-velocity filter: state (n, 6), covariance (n, 6, 6), running, time of its
        state, start time, updates since it (re)started.
    ct_x, ct_p, ct_on, ct_t : ndarray
        Turn-rate filter: state (n, 7), covariance (n, 7, 7), running, time of its state.
    aim_ct, aim_kf : ndarray of bool
        The search aims with the turn-rate (or constant-velocity) filter's prediction.
    rejections, last_accept : ndarray
        Gated detections in a row; time of the last accepted one [s].
    mode, t_mode : ndarray
        Mode (`tiltrack.control.modes`) and when the current loss began [s].
    u_prev : ndarray, shape (n, 3)
        The last command (v, w, w_t).
    blend, t_blend : ndarray
        Bumpless transfer: the command gap at the last switch and its time.
    pid_i : ndarray, shape (n, 3)
        The fallback's integrators.
    lost_u : ndarray, shape (n, 3)
        The command when the target was lost (the stop ramp scales it).
    confirm : ndarray
        Detections in a row while lost or searching.
    seen, seen_pos : ndarray, shape (n, 3)
        Features and world position of the last accepted detection.
    sweeping, side : ndarray
        The search sweeps, and to which side (+1 left, -1 right).
    sigma0, sigma, e_ref, e_sum, integ_on : ndarray
        Integral action (`tests.oracle.integral`).
    """

    kf_x: Array
    kf_p: Array
    kf_on: Mask
    kf_t: Array
    kf_since: Array
    kf_count: Array
    ct_x: Array
    ct_p: Array
    ct_on: Mask
    ct_t: Array
    aim_ct: Mask
    rejections: Array
    last_accept: Array
    mode: NDArray[np.int64]
    t_mode: Array
    u_prev: Array
    blend: Array
    t_blend: Array
    pid_i: Array
    lost_u: Array
    confirm: Array
    seen: Array
    seen_pos: Array
    aim_kf: Mask
    sweeping: Mask
    side: Array
    sigma0: Array
    sigma: Array
    e_ref: Array
    e_sum: Array
    integ_on: Mask


def initial_controller_state(n: int) -> ControllerState:
    """The state before the first step: tracking, filters off, zero command.

    Parameters
    ----------
    n : int
        Number of trials.

    Returns
    -------
    ControllerState
    """
    seen = np.zeros((n, 3))
    seen[:, 2] = 1.0
    return ControllerState(
        kf_x=np.zeros((n, 6)), kf_p=np.tile(np.eye(6), (n, 1, 1)), kf_on=np.zeros(n, bool),
        kf_t=np.zeros(n), kf_since=np.zeros(n), kf_count=np.zeros(n),
        ct_x=np.zeros((n, 7)), ct_p=np.tile(np.eye(7), (n, 1, 1)), ct_on=np.zeros(n, bool),
        ct_t=np.zeros(n), aim_ct=np.zeros(n, bool), rejections=np.zeros(n),
        last_accept=np.zeros(n), mode=np.full(n, MODE_TRACKING), t_mode=np.zeros(n),
        u_prev=np.zeros((n, 3)), blend=np.zeros((n, 3)), t_blend=np.zeros(n),
        pid_i=np.zeros((n, 3)), lost_u=np.zeros((n, 3)), confirm=np.zeros(n), seen=seen,
        seen_pos=np.zeros((n, 3)), aim_kf=np.zeros(n, bool), sweeping=np.zeros(n, bool),
        side=np.ones(n), sigma0=np.zeros((n, 3)), sigma=np.zeros((n, 3)), e_ref=np.zeros((n, 3)),
        e_sum=np.zeros((n, 3)), integ_on=np.zeros(n, bool))


@dataclass(frozen=True)
class StepOutput:
    """What a controller step gives, per trial.

    Attributes
    ----------
    command : ndarray, shape (n, 3)
        (v [m/s], w [rad/s], w_t [rad/s]); always finite and within the controller's limits
        (`tests.oracle.limits.limit_command`).
    status : ndarray of int, shape (n,)
        `STATUS_OK`, or `STATUS_STOPPED` where the law's command was refused and the robot
        stopped.
    mode : ndarray of int, shape (n,)
        The mode after the step.
    features : ndarray, shape (n, 3)
        The features the controller used (a fresh measurement or the filter's prediction);
        NaN where it had none.
    si : ndarray, shape (n,)
        SI of eq. 11 from those features [px]; NaN without features.
    det_b : ndarray, shape (n,)
        det B_i of eq. 10; NaN without features.
    velocity : ndarray, shape (n, 3)
        The target velocity fed forward (v_x, v_y, v_z) [m/s].
    accepted : ndarray of bool, shape (n,)
        The delivered detection passed the gate.
    noise_px : ndarray, shape (n,)
        The pixel noise the filter assumes (the configured one); NaN without a filter.
    """

    command: Array
    status: NDArray[np.int64]
    mode: NDArray[np.int64]
    features: Array
    si: Array
    det_b: Array
    velocity: Array
    accepted: Mask
    noise_px: Array


def _where3(mask: Mask, a: Array, b: Array) -> Array:
    return np.where(mask[:, None], a, b)


def _filter_position(at: Array, cv_state: Array, cv_time: Array, ct_state: Array,
                     ct_time: Array, ct_active: Mask) -> Array:
    """The active filter's predicted target position at times `at` (shape (n, 3))."""
    cv = cv_state[:, :3] + cv_state[:, 3:6] * (at - cv_time)[:, None]
    if not np.any(ct_active):
        return cv
    return _where3(ct_active, turn_rate_propagate(ct_state, at - ct_time)[:, :3], cv)


def controller_step(params: ControllerParams, state: ControllerState, t: float, dt: float,
                    delivery: Delivery, odometry: Array, tilt: Array,
                    true_velocity: Array | None = None) -> tuple[StepOutput, ControllerState]:
    """One control step: estimate, supervise, command (eq. 8/12 with its safeguards).

    Parameters
    ----------
    params : ControllerParams
        The controller's parameters.
    state : ControllerState
        Its state after the previous step.
    t : float
        The step's time [s].
    dt : float
        Time since the previous step [s] (the control period); integrators advance by it.
    delivery : Delivery
        The measurement that arrived this step.
    odometry : ndarray, shape (n, 3)
        The robot's odometry (z, x, theta) now.
    tilt : ndarray, shape (n,)
        The tilt joint's angle phi now [rad].
    true_velocity : ndarray, shape (n, 3), optional
        The target's true velocity, fed forward by trials whose estimator is 'true' (only a
        simulation knows it; zeros when not given).

    Returns
    -------
    output : StepOutput
        The command and what the controller saw.
    state : ControllerState
        The state for the next step.
    """
    s, nom, val = state, params.nominal, params.values
    n = params.n
    oz, ox, oth = odometry[:, 0], odometry[:, 1], odometry[:, 2]
    phi = tilt
    z_meas, valid = delivery.features, delivery.valid
    t_cap, cap_pose = delivery.capture_time, delivery.capture_pose
    kf_x, kf_p, kf_on, kf_t, kf_since, kf_count = (s.kf_x, s.kf_p, s.kf_on, s.kf_t, s.kf_since,
                                                   s.kf_count)
    ct_x, ct_p, ct_on, ct_t, aim_ct = s.ct_x, s.ct_p, s.ct_on, s.ct_t, s.aim_ct
    rejections, last_accept, mode, t_mode = s.rejections, s.last_accept, s.mode, s.t_mode
    u_prev, blend, t_blend, pid_i, lost_u = s.u_prev, s.blend, s.t_blend, s.pid_i, s.lost_u
    confirm, seen, seen_pos, aim_kf = s.confirm, s.seen, s.seen_pos, s.aim_kf
    sweeping, side = s.sweeping, s.side
    sigma0, sigma, e_ref, e_sum, integ_on = s.sigma0, s.sigma, s.e_ref, s.e_sum, s.integ_on
    nan3 = np.full((n, 3), np.nan)

    tracking_like = (mode == MODE_TRACKING) | (mode == MODE_FALLBACK)
    # Estimator: reconstruct, gate, update (only while tracking; a reacquisition restarts it).
    kalman = val["kalman"] > 0  # a constant-velocity filter runs for both filter kinds
    turn = val["turn"] > 0
    pos = target_position_from_features(z_meas, cap_pose[:, 0], cap_pose[:, 1], cap_pose[:, 2],
                                        cap_pose[:, 3], nom["fx"], nom["fy"], nom["width"],
                                        nom["dy"])
    r_cov = position_covariance(z_meas, cap_pose[:, 2], cap_pose[:, 3], nom["fx"], nom["fy"],
                                nom["width"], val["meas_px"])
    use_kf = kalman & valid & tracking_like
    start_kf = use_kf & ~kf_on
    step_kf = use_kf & kf_on
    pred_x, pred_p = kalman_predict(kf_x, kf_p, np.maximum(t_cap - kf_t, 0.0), val["accel_std"])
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
        ct_p = np.where(ct_step[:, None, None], np.where(ok[:, None, None], ct_upd_p, ct_pred_p),
                        ct_p)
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
        new_ct_x, new_ct_p = turn_rate_from_constant_velocity(kf_x, kf_p, val["turn_rate_std"])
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
    v_true = (np.zeros((n, 3)) if true_velocity is None else true_velocity) \
        * val["velocity_scale"][:, None]
    v_filter = kf_x[:, 3:6]
    if np.any(ct_active):
        v_filter = _where3(ct_active, turn_rate_velocity(turn_rate_propagate(ct_x, t - ct_t)),
                           v_filter)
    v_ff = np.where(val["use_true"][:, None] > 0, v_true,
                    np.where((kalman & kf_on)[:, None], v_filter, 0.0))
    # Features for the law: the filter's estimate re-projected where a filter runs and its
    # track is confirmed, else the detection as it is (without a filter, or a fresh one the
    # filter could not use at all).
    now_pos = _filter_position(np.full(n, t), kf_x, kf_t, ct_x, ct_t, ct_active)
    px_c, py_c, pz_c = camera_coordinates(oz, ox, oth, phi, now_pos[:, 0], now_pos[:, 1],
                                          now_pos[:, 2], nom["dy"])
    pz_safe = np.where(pz_c > MIN_DEPTH, pz_c, 1.0)
    predicted = np.stack(features_from_camera(px_c, py_c, pz_safe, nom["fx"], nom["fy"],
                                              nom["width"]), axis=1)
    usable = kalman & kf_on & (pz_c > MIN_DEPTH)
    can_predict = usable & (kf_count >= val["confirm"])  # a tentative track: no features
    direct = accepted & (~kalman | ((t_cap >= t) & ~usable))
    feats = _where3(can_predict, predicted, _where3(direct, z_meas, nan3))
    have = can_predict | direct

    # Loss: too long without an accepted detection, repeated rejections, or the predicted
    # box outside the image.
    nom_in = features_in_image(np.nan_to_num(feats, nan=-1e9), nom["cx"], nom["cy"],
                               val["image_w"], val["image_h"])
    lose = loss_detected(tracking_like, t, last_accept, val["timeout"], rejections,
                         val["reject_limit"], ~accepted & have & ~nom_in)
    lost_u = _where3(lose, u_prev, lost_u)
    if np.any(lose):
        # The side a search turns to: where the target was heading in the image (x_i
        # growing: it went right, so turn right), else where it was last seen.
        ahead = _filter_position(np.full(n, t + SEARCH_LOOKAHEAD), kf_x, kf_t, ct_x, ct_t,
                                 ct_active)
        ax_c, _, az_c = camera_coordinates(oz, ox, oth, phi, ahead[:, 0], ahead[:, 1],
                                           ahead[:, 2], nom["dy"])
        drift = -nom["fx"] * ax_c / np.where(az_c > MIN_DEPTH, az_c, 1.0) - predicted[:, 0]
        moving = can_predict & (az_c > MIN_DEPTH) & (np.abs(drift) > 1.0)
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
    pid_u, pid_next = pid_command(pid_e, pid_i, scale, val["kp"], val["ki"], val["pid_limits"],
                                  dt, at_stop)
    in_fallback = (mode == MODE_FALLBACK) & have
    # Bumpless transfer both ways: the gap between the last command and the new controller's
    # first one decays with the blend time. Into the fallback the last command counts only up
    # to the fallback's limits (near the singular set the law's commands grow large, and
    # carrying them on would push the robot further in).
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
    start_sweep = past_horizon & ~sweeping & (np.abs(turn_error) < AIMED)
    if np.any(start_sweep):  # from now on sweep; this step too
        sweeping = sweeping | start_sweep
        search_u, _ = search_command(aim, oz, ox, oth, phi, sweeping, side, val["search_turn"],
                                     val["search_tilt"], val["tilt_min"], val["tilt_max"])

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
    # Whatever the mode, the command is one the robot can carry out: the stop ramp and the
    # search start from it, and a switch between modes goes through the acceleration limit.
    u = limit_command(u, u_prev, phi, nom["wheel_base"], val["max_wheel_speed"],
                      val["max_wheel_accel"], val["max_tilt_rate"], val["tilt_min"],
                      val["tilt_max"], dt, (mode == MODE_LOST) | (mode == MODE_SEARCHING))
    e_sum = np.where(integ_on[:, None], e_sum + errors * dt, e_sum)

    output = StepOutput(command=u, status=status, mode=mode, features=feats, si=si,
                        det_b=np.where(have, det, np.nan), velocity=v_ff, accepted=accepted,
                        noise_px=np.where(kalman, val["meas_px"], np.nan))
    new_state = ControllerState(
        kf_x=kf_x, kf_p=kf_p, kf_on=kf_on, kf_t=kf_t, kf_since=kf_since, kf_count=kf_count,
        ct_x=ct_x, ct_p=ct_p, ct_on=ct_on, ct_t=ct_t, aim_ct=aim_ct, rejections=rejections,
        last_accept=last_accept, mode=mode, t_mode=t_mode, u_prev=u, blend=blend,
        t_blend=t_blend, pid_i=pid_i, lost_u=lost_u, confirm=confirm, seen=seen,
        seen_pos=seen_pos, aim_kf=aim_kf, sweeping=sweeping, side=side, sigma0=sigma0,
        sigma=sigma, e_ref=e_ref, e_sum=e_sum, integ_on=integ_on)
    return output, new_state
