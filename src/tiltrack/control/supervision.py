"""The supervisor, compiled: the mode automaton, target loss, coasting, reacquisition, stop ramp
and search.

One trial at a time (numba), on a `SUPERVISOR_STATE` record with a `SUPERVISOR_PARAMS` record.
The modes are those of `tiltrack.control.modes`, and which one follows which is its table
(`TRANSITIONS`, through `mode_after`); in words:
- tracking <-> fallback on the signed singularity index of eq. 11, with hysteresis (the PID
  fallback near det B_i = 0, eq. 10);
- tracking -> coasting when no detection was accepted for `timeout` but the filter's prediction
  is trustworthy (`coast_trusted`): the law runs on the predicted features; coasting ->
  tracking at the first detection that passes the filter's gate;
- tracking, fallback or coasting -> lost when no detection was accepted for `timeout` and the
  prediction is not trustworthy (or it no longer is), after `reject_limit` rejections in a row,
  or when the predicted box leaves the image;
- lost: the last command ramps down to a stop over `stop_time`; then searching (`search`):
  along the target's predicted bearing ('predicted') or toward the filter's predicted position
  ('last_seen'), up to `predict_horizon`, then a sweep;
- lost or searching -> tracking at once on a detection that passes the gate against the kept
  prediction (within `coast_horizon` of the last detection), else after `confirm_frames`
  detections in a row.
Its numpy version over batches, `tests/oracle/supervisor.py`, is the tests' oracle (of the
policy without coasting: `coast_horizon = 0`, `search = 'last_seen'`).
"""

import math
from typing import Any

import numpy as np
from numba.extending import register_jitable

from tiltrack._jit import Record, Vector
from tiltrack.control.modes import (
    EVENT_CLEAR_OF_SINGULAR,
    EVENT_CONFIRMED,
    EVENT_LOSS,
    EVENT_NEAR_SINGULAR,
    MODE_FALLBACK,
    MODE_TRACKING,
    mode_after,
    takes,
)

__all__ = ["SEARCH_GAIN", "SUPERVISOR_PARAMS", "SUPERVISOR_STATE", "initial_supervisor_state"]

SEARCH_GAIN = 2.0  # [1/s]: the search's turn and tilt servo toward its aim
AIMED = 0.05  # [rad]: facing the aim this closely, a search that has not found it sweeps
SEARCH_LOOKAHEAD = 0.5  # [s]: how far ahead the filter's prediction picks the search's side

SUPERVISOR_STATE = np.dtype([
    ("mode", "i8"),            # tiltrack.control.modes
    ("t_mode", "f8"),          # when the current loss began [s]
    ("lost_u", "f8", (3,)),    # the command when the target was lost (the stop ramp scales it)
    ("confirm", "f8"),         # detections in a row while lost or searching
    ("aim_kf", "?"),           # the search aims with the filter's prediction
    ("aim_ct", "?"),           # with the turn-rate filter's
    ("sweeping", "?"),         # the search sweeps
    ("side", "f8"),            # toward +1 (left) or -1 (right)
    ("bearing", "f8"),         # the target's predicted bearing from the robot at the loss [rad]
    ("bearing_rate", "f8"),    # and its rate of change [rad/s]
    ("t_sweep", "f8"),         # when the sweep began [s]
])
"""What the supervisor carries between steps, one record per trial."""

SUPERVISOR_PARAMS = np.dtype([
    ("supervised", "?"),       # the fallback takes over near the singular set
    ("si_enter", "f8"),        # below this signed SI [px]
    ("si_leave", "f8"),        # and hands back above this one [px]
    ("timeout", "f8"),         # [s] without an accepted detection: lost
    ("reject_limit", "f8"),    # rejections in a row: lost
    ("stop_time", "f8"),       # [s] of the stop ramp
    ("search_turn", "f8"),     # the search's turn-rate limit [rad/s]
    ("search_tilt", "f8"),     # and tilt-rate limit [rad/s]
    ("horizon", "f8"),         # [s] the filter's prediction is trusted after a loss
    ("confirm", "f8"),         # detections in a row that reacquire
    ("image_w", "f8"),         # image size [px]: a predicted box outside it is a loss
    ("image_h", "f8"),
    ("coast_horizon", "f8"),   # [s] after the last detection the law may run on the prediction
    ("coast_spread", "f8"),    # the prediction's largest spread, a fraction of the half-image
    ("search_predicted", "?"),  # the search follows the predicted bearing (else 'last_seen')
])
"""The supervisor's settings, one record per trial (`tiltrack.params.Supervisor`, `Loss`)."""


def initial_supervisor_state(n: int) -> np.ndarray:
    """The supervisor before the first step, for n trials: tracking.

    Parameters
    ----------
    n : int
        Number of trials.

    Returns
    -------
    ndarray of structured records, shape (n,)
    """
    state = np.zeros(n, SUPERVISOR_STATE)
    state["mode"] = MODE_TRACKING
    state["side"] = 1.0
    return state


@register_jitable
def is_tracking(sup: Record) -> Any:
    """Tracking or in the fallback: the modes in which the target can be lost."""
    return sup.mode == MODE_TRACKING or sup.mode == MODE_FALLBACK


@register_jitable
def in_image(x_i: float, y_i: float, d_x: float, cx: float, cy: float, image_w: float,
             image_h: float) -> Any:
    """The box's centre inside the image and d_x > 0 (NaN: outside)."""
    u, v = cx + x_i, cy - y_i
    return u >= 0 and u <= image_w and v >= 0 and v <= image_h and d_x > 0


@register_jitable
def loss_detected(t: float, last_accept: float, rejections: float, predicted_outside: bool,
                  prm: Record) -> Any:
    """No detection accepted for `timeout`, `reject_limit` rejections, or the predicted box
    outside the image (for a trial that is tracking)."""
    return (t - last_accept > prm.timeout or rejections >= prm.reject_limit
            or predicted_outside)


@register_jitable
def declare_lost(sup: Record, t: float, u_prev: Vector, side: float) -> Any:
    """Enter the lost mode (`EVENT_LOSS`): keep the command for the ramp and the side for the
    search."""
    sup.mode = mode_after(sup.mode, EVENT_LOSS)
    sup.t_mode = t
    sup.sweeping = False
    sup.side = side
    for i in range(3):
        sup.lost_u[i] = u_prev[i]


@register_jitable
def coast_trusted(since_detection: float, predicted_in_image: bool, spread_x: float,
                  spread_y: float, prm: Record) -> Any:
    """The prediction may stand in for detections: within `coast_horizon` of the last one, the
    predicted box in the image, and its one-sigma spread within `coast_spread` of the half-image
    (in x and in y)."""
    return (prm.coast_horizon > 0 and since_detection <= prm.coast_horizon and predicted_in_image
            and spread_x <= prm.coast_spread * 0.5 * prm.image_w
            and spread_y <= prm.coast_spread * 0.5 * prm.image_h)


@register_jitable
def bearing_and_rate(px: float, pz: float, pvx: float, pvz: float, oz: float, ox: float) -> Any:
    """Bearing of a target at (px, pz) moving at (pvx, pvz), seen from (ox, oz), in the heading's
    convention (atan2(dx, dz), growing with a left turn), and its rate of change [rad/s] with
    the robot still."""
    dx, dz = px - ox, pz - oz
    r2 = dx * dx + dz * dz
    rate = (dz * pvx - dx * pvz) / r2 if r2 > 0 else 0.0
    return math.atan2(dx, dz), rate


@register_jitable
def sweep_offset(elapsed: float, rate: float, step: float, side: float) -> Any:
    """The 'predicted' search's sweep about the predicted bearing: back and forth at `rate`,
    first toward `side`, each swing reaching one `step` further (up to half a turn to either
    side), so that the arc looked at widens as the prediction grows old. Returns the offset
    [rad] after `elapsed` seconds."""
    travelled = rate * elapsed
    start = 0.0
    for k in range(1, 1_000_000):
        reach = min(k * step, math.pi)
        end = reach if k % 2 == 1 else -reach
        leg = abs(end - start)
        if travelled <= leg:
            return side * (start + math.copysign(travelled, end - start))
        travelled -= leg
        start = end
    return side * start


@register_jitable
def search_side(drift: float, moving: bool, seen_x: float) -> Any:
    """Where a search turns: where the target was heading in the image (x_i growing: it went
    right, so turn right), else where it was last seen."""
    if moving:
        return -np.sign(drift)
    return -1.0 if seen_x > 0 else 1.0


@register_jitable
def reacquired(sup: Record, valid: bool, prm: Record) -> Any:
    """Count detections while lost or searching; True once `confirm` came in a row
    (`EVENT_CONFIRMED`)."""
    hunting = takes(sup.mode, EVENT_CONFIRMED)
    sup.confirm = sup.confirm + 1.0 if (hunting and valid) else 0.0
    if hunting and sup.confirm >= prm.confirm:
        sup.mode = mode_after(sup.mode, EVENT_CONFIRMED)
        sup.confirm = 0.0
        sup.aim_ct = False
        return True
    return False


@register_jitable
def singularity_switch(sup: Record, signed_si: float, have: bool, prm: Record) -> Any:
    """Hand over to the fallback below `si_enter`, back to the law above `si_leave` (eq. 10-11).

    On the signed index, so that a robot that has overshot under the target (eq. 11's SI
    large again, beyond the singular set) counts as near it too. Returns (to_fallback, to_law).
    """
    to_fallback = (prm.supervised and have and takes(sup.mode, EVENT_NEAR_SINGULAR)
                   and signed_si < prm.si_enter)
    to_law = have and takes(sup.mode, EVENT_CLEAR_OF_SINGULAR) and signed_si > prm.si_leave
    if to_fallback:
        sup.mode = mode_after(sup.mode, EVENT_NEAR_SINGULAR)
    elif to_law:
        sup.mode = mode_after(sup.mode, EVENT_CLEAR_OF_SINGULAR)
    return to_fallback, to_law


@register_jitable
def stop_ramp(t: float, t_lost: float, stop_time: float) -> Any:
    """Factor on the last command while lost: 1 at the loss down to 0 after `stop_time`."""
    if stop_time > 0:
        return min(max(1.0 - (t - t_lost) / stop_time, 0.0), 1.0)
    return 0.0


@register_jitable
def search_command(aim_x: float, aim_y: float, aim_z: float, oz: float, ox: float, oth: float,
                   phi: float, sweeping: bool, side: float, turn_limit: float,
                   tilt_rate_limit: float, tilt_min: float, tilt_max: float) -> Any:
    """The search: turn on the spot and tilt toward a point, or sweep to one side.

    Returns (w, w_t, turn_error): the command's turn and tilt rates (v = 0) and the aim's
    bearing relative to the heading, in (-pi, pi].
    """
    dx, dz = aim_x - ox, aim_z - oz
    a = math.atan2(dx, dz) - oth
    turn_error = math.atan2(math.sin(a), math.cos(a))
    elevation = min(max(math.atan2(aim_y, math.hypot(dx, dz)), tilt_min), tilt_max)
    if sweeping:
        turn = side * turn_limit
    else:
        turn = min(max(SEARCH_GAIN * turn_error, -turn_limit), turn_limit)
    tilt_rate = min(max(SEARCH_GAIN * (elevation - phi), -tilt_rate_limit), tilt_rate_limit)
    return turn, tilt_rate, turn_error
