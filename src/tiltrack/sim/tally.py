"""A trial's metrics, tallied step by step inside the compiled loop (no trace needed).

One definition of each metric the suite and the sweeps report, kept as running sums and extremes
in the world state (`TALLY`, one record per trial) and turned into the summary's metric columns
(`layout.METRIC_COLUMNS`) at the last step. A batch run without a trace (`record_stride=None`)
then still gives every trial's metrics, at little memory; tests/oracle/metrics.py computes the
same numbers from a trace with numpy, and the tests hold the two equal.

Per step k (t = k dt) of n, with X_e = X_f - X_i the exact image error:

- rms_error_px, max_error_px: |X_e| over the steps with t >= t_{n-1} / 2 and the target in view
  (NaN when there are none);
- in_view: the share of steps with the exact box centre inside the image;
- losses: entries into MODE_LOST; time_lost_s: steps lost or searching, times dt;
- settling_time_s: the latest of the three errors' settling times, each the time after which
  |e_i| stays within max(SETTLE_FRACTION |e_i(0)|, SETTLE_FLOOR_PX) to the end, unseen steps
  outside (`tiltrack.experiments.metrics.settling_time` over a trace, its one definition);
  NaN when one never settles (outside at the last step: that function's None);
- effort_v_m, effort_w_rad, effort_wt_rad: the sums of |v|, |w|, |w_t| times dt;
- max_wheel_speed: the largest |wheel speed| applied;
- failed: 1 when a step of the last second (`final_steps`) had the target out of view or the
  law neither tracking nor in its fallback, or any command was not finite;
- tail_offset_px: the largest |x_{e,i}| over the last TAIL_S seconds (infinite if one is not
  finite); converged, lost: how the run ends there (Theorem 2's robustness maps): lost when
  a step was not tracking or the offset exceeds LOST_PX, converged when it stays below
  CONVERGED_PX.
"""

from typing import Any

import numpy as np
from numba.extending import register_jitable

from tiltrack._jit import Record
from tiltrack.control.modes import MODE_FALLBACK, MODE_LOST, MODE_SEARCHING, MODE_TRACKING

__all__ = ["CONVERGED_PX", "LOST_PX", "OUTCOMES", "SETTLE_FLOOR_PX", "SETTLE_FRACTION", "TAIL_S",
           "TALLY", "final_steps", "initial_tally", "tally_close", "tally_step"]

# Settled: |e| stays within max(SETTLE_FRACTION |e(0)|, SETTLE_FLOOR_PX) for the rest of the run.
SETTLE_FRACTION = 0.02
SETTLE_FLOOR_PX = 0.5
# The outcome of a run (Theorem 2's robustness maps), from its last TAIL_S seconds.
OUTCOMES = ("converged", "bounded offset", "lost")
TAIL_S = 15.0  # [s]
CONVERGED_PX = 1.0  # [px]: every image error stays within this over the tail
LOST_PX = 100.0  # [px]: an error this large, a loss or a fallback in the tail counts as lost

TALLY = np.dtype([
    ("seen", "f8"),                    # steps with the target in view
    ("late", "f8"), ("late_sq", "f8"), ("late_max", "f8"),  # |X_e| in the second half, seen
    ("mode", "f8"),                    # the previous step's mode
    ("losses", "f8"), ("lost_steps", "f8"),
    ("band", "f8", (3,)),              # each error's settling band (from step 0)
    ("outside", "f8", (3,)),           # the last step outside it (-1: none)
    ("effort", "f8", (3,)),            # sums of |v|, |w|, |w_t|
    ("wheel_max", "f8"),
    ("bad_command", "?"),              # a command was not finite
    ("bad_final", "?"),                # a step of the last second failed
    ("tail_max", "f8"), ("tail_bad", "?"),  # the tail's largest |x_e,i|; a step not tracking
])
"""The running sums and extremes of a trial's metrics (a field of the world state)."""


def initial_tally(tally: Any) -> None:
    """Set a zeroed array of `TALLY` records to the tally before the first step.

    Parameters
    ----------
    tally : ndarray of TALLY
        In place.
    """
    tally["late_max"] = tally["tail_max"] = -np.inf
    tally["outside"] = -1.0


def final_steps(dt: float, n_steps: int) -> int:
    """The first step of the run's last second (the window that decides `failed`).

    Parameters
    ----------
    dt : float
        The control period [s].
    n_steps : int
        The run's steps.

    Returns
    -------
    int
        n_steps - round(1 / dt), or 0 when the run is no longer than that (or 1 / dt rounds
        to zero).
    """
    m = round(1.0 / dt)
    return 0 if m == 0 or m >= n_steps else n_steps - m


@register_jitable
def _nan_max(current: float, value: float) -> float:
    """max that keeps a NaN once one came (as numpy's max over the samples)."""
    return value if (value > current or value != value) else current


@register_jitable
def tally_step(tally: Record, k: int, t: float, dt: float, n_steps: int, final_from: int,
               image_w: float, image_h: float, cx: float, cy: float, desired: Any,
               features: Any, command: Any, mode: int, wheel_r: float, wheel_l: float) -> Any:
    """Add step k to a trial's tally.

    Parameters
    ----------
    tally : record of TALLY
    k, t, dt, n_steps : int, float, float, int
        The step, its time, the period and the run's steps.
    final_from : int
        `final_steps`.
    image_w, image_h, cx, cy : float
        The true camera's image size and principal point [px].
    desired, features, command : arrays of 3
        X_f, the exact features X_i (eq. 2), the command (v, w, w_t).
    mode : int
        The controller's mode.
    wheel_r, wheel_l : float
        The wheel speeds applied [m/s].
    """
    u, v = cx + features[0], cy - features[1]
    seen = u >= 0.0 and u <= image_w and v >= 0.0 and v <= image_h  # False for NaN
    e0, e1, e2 = desired[0] - features[0], desired[1] - features[1], desired[2] - features[2]
    t_last = (n_steps - 1) * dt
    if k == 0:  # the settling bands, from the errors at the start
        for i, e in enumerate((e0, e1, e2)):
            start = e if (seen and np.isfinite(e)) else 0.0
            tally.band[i] = max(SETTLE_FRACTION * abs(start), SETTLE_FLOOR_PX)
    if seen:
        tally.seen += 1.0
        if t >= t_last / 2:
            magnitude = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            tally.late += 1.0
            tally.late_sq += magnitude * magnitude
            tally.late_max = _nan_max(tally.late_max, magnitude)
    for i, e in enumerate((e0, e1, e2)):
        if not (seen and abs(e) <= tally.band[i]):
            tally.outside[i] = float(k)
    if mode == MODE_LOST and k > 0 and tally.mode != MODE_LOST:
        tally.losses += 1.0
    if mode == MODE_LOST or mode == MODE_SEARCHING:
        tally.lost_steps += 1.0
    tally.mode = float(mode)
    for i in range(3):
        tally.effort[i] += abs(command[i])
        if not np.isfinite(command[i]):
            tally.bad_command = True
    tally.wheel_max = _nan_max(_nan_max(tally.wheel_max, abs(wheel_r)), abs(wheel_l))
    if k >= final_from and not (seen and (mode == MODE_TRACKING or mode == MODE_FALLBACK)):
        tally.bad_final = True
    if t >= t_last - TAIL_S:
        for e in (e0, e1, e2):
            tally.tail_max = np.inf if (not np.isfinite(e) or tally.tail_max == np.inf) else max(
                tally.tail_max, abs(e))
        if mode != MODE_TRACKING:
            tally.tail_bad = True


@register_jitable
def tally_close(tally: Record, summary: Record, dt: float, n_steps: int) -> Any:
    """The summary's metric columns from a trial's tally, at its last step.

    Parameters
    ----------
    tally : record of TALLY
    summary : record of the summary row (`layout.SUMMARY_COLUMNS`)
    dt : float
    n_steps : int
    """
    if tally.late > 0:
        summary.rms_error_px = np.sqrt(tally.late_sq / tally.late)
        summary.max_error_px = tally.late_max
    else:
        summary.rms_error_px = np.nan
        summary.max_error_px = np.nan
    summary.in_view = tally.seen / n_steps
    summary.losses = tally.losses
    summary.time_lost_s = tally.lost_steps * dt
    settle = 0.0
    for i in range(3):
        last = tally.outside[i]
        if last == n_steps - 1:
            settle = np.nan  # never settled
            break
        if last >= 0:
            settle = max(settle, (last + 1.0) * dt)
    summary.settling_time_s = settle
    summary.effort_v_m = tally.effort[0] * dt
    summary.effort_w_rad = tally.effort[1] * dt
    summary.effort_wt_rad = tally.effort[2] * dt
    summary.max_wheel_speed = tally.wheel_max
    summary.failed = 1.0 if (tally.bad_final or tally.bad_command) else 0.0
    offset = tally.tail_max
    summary.tail_offset_px = offset
    lost = tally.tail_bad or offset > LOST_PX
    summary.lost = 1.0 if lost else 0.0
    summary.converged = 1.0 if (not lost and offset < CONVERGED_PX) else 0.0
