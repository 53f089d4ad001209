"""Metrics of a run: decay rates against eq. 9, final errors, SI, steady state."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.model.steady_state import steady_state
from tiltrack.sim.result import SimulationResult

__all__ = ["ERROR_NAMES", "fitted_decay_rate", "summarize"]

ERROR_NAMES = ("x_e", "y_e", "d_e")
STEADY_WINDOW_S = 10.0  # [s]: the steady state is the mean command over the run's last 10 s
# Fit ln|e| while |e| stays above 2 % of |e(0)| (about four time constants): below that, the
# zero-order hold's small residual (of order 0.1 % of |e(0)|) would bend the fit.
FIT_FLOOR = 0.02


def fitted_decay_rate(t: NDArray[np.float64], error: NDArray[np.float64]) -> float | None:
    """Least-squares rate lambda of |e(t)| ~ |e(0)| exp(-lambda t) (eq. 9).

    Fitted on the samples before |e| first falls below `FIT_FLOOR` |e(0)|.

    Parameters
    ----------
    t : ndarray
        Times [s].
    error : ndarray
        One image error [px].

    Returns
    -------
    float or None
        The rate [1/s], or None when the error starts at zero or too few samples remain.
    """
    e0 = abs(float(error[0]))
    if e0 < 1e-9:
        return None
    below = np.flatnonzero(np.abs(error) < FIT_FLOOR * e0)
    end = int(below[0]) if below.size else len(error)
    if end < 3:
        return None
    slope = np.polyfit(t[:end], np.log(np.abs(error[:end])), 1)[0]
    return float(-slope)


def summarize(result: SimulationResult) -> dict[str, Any]:
    """The metrics of the summary: per-error decay, final errors, SI, steady state.

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    dict
        JSON-ready metrics.
    """
    scenario = result.scenario
    t = result["t"]
    errors = result.errors
    rates = scenario.controller.rates
    decay = {}
    for i, name in enumerate(ERROR_NAMES):
        fitted = fitted_decay_rate(t, errors[:, i])
        decay[name] = {
            "initial_px": float(errors[0, i]),
            "fitted_rate": fitted,
            "eq9_rate": rates[i],
            "relative_difference": None if fitted is None else (fitted - rates[i]) / rates[i],
            "max_deviation_from_eq9_px": float(np.max(np.abs(
                errors[:, i] - errors[0, i] * np.exp(-rates[i] * t)))),
        }
    tail = t >= t[-1] - STEADY_WINDOW_S
    measured = {name: float(np.mean(result[name][tail])) for name in ("v", "w", "w_t", "tilt")}
    spread = {name: float(np.std(result[name][tail])) for name in ("v", "w", "w_t")}
    return {
        "decay": decay,
        "final_errors_px": {name: float(errors[-1, i]) for i, name in enumerate(ERROR_NAMES)},
        "max_abs_error_last_10s_px": {
            name: float(np.max(np.abs(errors[tail, i]))) for i, name in enumerate(ERROR_NAMES)},
        "min_si_px": float(np.min(result["si"])),
        "stopped_steps": int(np.count_nonzero(result["status"] != 0)),
        "steady_state": {
            "window_s": STEADY_WINDOW_S,
            "measured": measured,
            "measured_std": spread,
            "analytic": steady_state(scenario),
        },
    }
