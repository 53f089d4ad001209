"""The laws, compiled: eq. 12 with its integral action, the PID fallback and the bumpless blend.

One trial at a time (numba), on a `LAW_STATE` record with a `LAW_PARAMS` record:
- the law of eq. 12 (`tiltrack.control.tsai_song.tsai_song_law`) with the integral action's
  set-point shift X_f - sigma / (rho_i beta_i), which leaves eq. 9 untouched when the model is
  exact;
- the PID fallback near the singular set: v on the signed SI's margin,
  w on x_e, w_t on y_e, with anti-windup at saturation and at the tilt's end stops;
- the bumpless transfer: the gap between the last command and a new controller's first one
  decays with `blend_time`.
Their numpy versions over batches (`tests/oracle/integral.py`, `tests/oracle/pid.py`) are the
tests' oracle.
"""

import math
from typing import Any

import numpy as np
from numba.extending import register_jitable

from tiltrack._jit import Record, Vector
from tiltrack.control.tsai_song import tsai_song_law_rotated
from tiltrack.model.image_model import signed_singularity_index_rotated

__all__ = ["LAW_PARAMS", "LAW_STATE", "LEARNED_INPUTS", "LEARNED_WEIGHTS", "initial_law_state"]

LEARNED_INPUTS = ("range_error_m", "bearing_error_rad", "elevation_error_rad",
                  "target_forward_m_s", "target_across_m_s", "target_up_m_s")
"""The 'learned' policy's inputs, in the order of its weights' columns
(`tiltrack.control.baselines.learned_inputs`)."""
LEARNED_WEIGHTS = 3 * len(LEARNED_INPUTS)
"""Its weights: a row for each of (v, w, w_t), a column for each input, row by row."""

LAW_STATE = np.dtype([
    ("blend", "f8", (3,)),     # the command gap at the last switch
    ("t_blend", "f8"),         # and its time [s]
    ("pid_i", "f8", (3,)),     # the fallback's integrators
    ("sigma0", "f8", (3,)),    # integral action: sigma when it (re)started [px/s]
    ("sigma", "f8", (3,)),     # its correction [px/s]
    ("e_ref", "f8", (3,)),     # X_e when it (re)started [px]
    ("e_sum", "f8", (3,)),     # sum of X_e dt since [px s]
    ("integ_on", "?"),         # it runs
    ("base_i", "f8", (3,)),    # the PID baseline's integrators (tiltrack.control.baselines)
    ("base_e", "f8", (3,)),    # and its last errors, for the derivative
    ("base_on", "?"),          # it drove the robot at the last step
])
"""What the laws carry between steps, one record per trial."""

LAW_PARAMS = np.dtype([
    ("desired", "f8", (3,)),   # X_f [px]
    ("rates", "f8", (3,)),     # rho_i beta_i [1/s] (eq. 9)
    ("min_si", "f8"),          # the law's command is refused below this SI [px]
    ("integral", "?"),         # integral action on
    ("k_i", "f8"),             # its rate [1/s]
    ("kp", "f8", (3,)),        # fallback gains [1/s]
    ("ki", "f8", (3,)),        # [1/s^2]
    ("pid_limits", "f8", (3,)),  # |v|, |w|, |w_t| of the fallback
    ("si_goal", "f8"),         # the SI the fallback's v channel regulates to [px]
    ("blend_time", "f8"),      # [s]
    ("kind", "i8"),            # the law: tiltrack.control.baselines.KIND_*
    ("ibvs_gain", "f8", (3,)),  # the baselines' gains (tiltrack.params.Controller)
    ("ibvs_damping", "f8"),
    ("pid_kp", "f8", (3,)),
    ("pid_ki", "f8", (3,)),
    ("pid_kd", "f8", (3,)),
    ("pbvs_gain", "f8", (3,)),
    ("learned_weights", "f8", (LEARNED_WEIGHTS,)),
])
"""The laws' settings, one record per trial (`tiltrack.params.Controller`, `Supervisor`)."""


def initial_law_state(n: int) -> np.ndarray:
    """The laws before the first step, for n trials: integrators at zero.

    Parameters
    ----------
    n : int
        Number of trials.

    Returns
    -------
    ndarray of structured records, shape (n,)
    """
    return np.zeros(n, LAW_STATE)


@register_jitable
def integral_setpoint(law: Record, prm: Record, errors: Vector, integ: bool, hold: bool,
                      dt: float, out: Record) -> Any:
    """The integral action's set point X_f - sigma / (rho_i beta_i), written into `out`.

    sigma = sigma0 - k_I (X_e - X_e(t0) + Lambda_dt sum X_e dt), Lambda_dt = (1 - exp(-rho_i
    beta_i dt)) / dt (the sampled decay of eq. 9). `integ` says the action runs this step; a
    (re)start keeps sigma and measures from here. `hold` keeps the shift of the last sigma
    without integrating (coasting on a prediction).
    """
    if integ and not law.integ_on:
        for i in range(3):
            law.sigma0[i] = law.sigma[i]
            law.e_ref[i] = errors[i]
            law.e_sum[i] = 0.0
    if integ:
        for i in range(3):
            sampled = -math.expm1(-prm.rates[i] * dt) / dt
            residual = errors[i] - law.e_ref[i] + sampled * law.e_sum[i]
            law.sigma[i] = law.sigma0[i] - prm.k_i * residual
    law.integ_on = integ
    for i in range(3):
        out[i] = (prm.desired[i] - law.sigma[i] / prm.rates[i] if integ or hold
                  else prm.desired[i])


@register_jitable
def fallback_command(law: Record, prm: Record, feats: Vector, sin_phi: float, cos_phi: float,
                     nominal: Record, at_stop: float, dt: float, out: Record) -> Any:
    """The PID fallback's command into `out`; returns its next integrators (e0, e1, e2 step).

    Errors ((SI - SI*) z_c / f_y [m], x_e, y_e [px]) times (1, 1 / f_x, -1 / f_y) drive (v, w,
    w_t); an output saturating in the direction of its error, or pushing the tilt into an end
    stop (`at_stop` +1 / -1), holds its integrator.
    """
    fx, fy = nominal.fx, nominal.fy
    z_c = fx * nominal.width / feats[2]
    signed = signed_singularity_index_rotated(feats[1], feats[2], sin_phi, cos_phi, fx, fy,
                                              nominal.width, nominal.dy)
    out[0], next_v = _pid_channel((signed - prm.si_goal) * z_c / fy, 1.0, law, prm, 0, 0.0, dt)
    out[1], next_w = _pid_channel(prm.desired[0] - feats[0], 1.0 / fx, law, prm, 1, 0.0, dt)
    out[2], next_wt = _pid_channel(prm.desired[1] - feats[1], -1.0 / fy, law, prm, 2, at_stop,
                                   dt)
    return next_v, next_w, next_wt


@register_jitable
def _pid_channel(error: float, scale: float, law: Record, prm: Record, i: int, blocked: float,
                 dt: float) -> Any:
    """One channel of the fallback: (output, next integrator); the integrator is held where the
    output saturates in the direction of its error or pushes into a blocked direction."""
    raw = scale * (prm.kp[i] * error + prm.ki[i] * law.pid_i[i])
    lim = prm.pid_limits[i]
    held = abs(raw) > lim and np.sign(scale * error) == np.sign(raw)
    held = held or (blocked != 0 and np.sign(raw) == blocked)
    return min(max(raw, -lim), lim), law.pid_i[i] if held else law.pid_i[i] + error * dt


@register_jitable(inline="always")
def law_command(feats: Vector, sin_phi: float, cos_phi: float, sin_heading: float,
                cos_heading: float, v_ff: Vector, desired: Vector, prm: Record,
                nominal: Record) -> Any:
    """Eq. 12 at the features, from the tilt's and the heading's sines and cosines: (v, w, w_t,
    det B_i); not finite where det B_i = 0."""
    v, w, w_t, det, _ = tsai_song_law_rotated(
        feats[0], feats[1], feats[2], sin_phi, cos_phi, sin_heading, cos_heading, v_ff[0],
        v_ff[1], v_ff[2], desired[0],
        desired[1], desired[2], prm.rates[0], prm.rates[1], prm.rates[2], nominal.fx,
        nominal.fy, nominal.width, nominal.dy)
    return v, w, w_t, det


@register_jitable
def blend_fade(law: Record, prm: Record, t: float) -> Any:
    """The share of the switch's command gap left at t: exp(-(t - t_switch) / blend_time)."""
    tau = prm.blend_time
    return math.exp(-(t - law.t_blend) / tau) if tau > 0 else 0.0
