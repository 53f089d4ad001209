"""Metrics of a run, one definition each: decay rates against eq. 9, final errors, SI, steady
state, RMS error, settling time, time lost, the fallback's share. The summaries, the studies
and the figures all use these."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.control.modes import MODE_COASTING, MODE_FALLBACK
from tiltrack.sim.result import ERROR_NAMES, SimulationResult
from tiltrack.sim.steady_state import steady_state
from tiltrack.sim.tally import SETTLE_FLOOR_PX, SETTLE_FRACTION

__all__ = ["fallback_entries", "feature_statistics", "fitted_decay_rate",
           "in_view", "mode_switches", "noise_estimate", "rms", "robustness_metrics", "settling_time",
           "summarize", "time_coasting", "time_in_fallback", "velocity_error"]

STEADY_WINDOW_S = 10.0  # [s]: the steady state is the mean command over the run's last 10 s
# Fit ln|e| while |e| stays above 2 % of |e(0)| (about four time constants): below that, the
# zero-order hold's small residual (of order 0.1 % of |e(0)|) would bend the fit.
FIT_FLOOR = 0.02


def settling_time(t: NDArray[np.float64], error: NDArray[np.float64]) -> float | None:
    """The time after which |e| stays within max(2 % |e(0)|, 0.5 px) to the end of the run:
    the one definition of a settling time, which the compiled loop tallies for each error
    (`tiltrack.sim.tally`: its ``settling_time_s`` is the latest of the three, NaN for None).

    Parameters
    ----------
    t : ndarray
        Times [s].
    error : ndarray
        One image error [px]; NaN where the target was not seen (counts as outside the band).

    Returns
    -------
    float or None
        [s]; None when the error is outside the band at the end.
    """
    e0 = float(error[0]) if np.isfinite(error[0]) else 0.0
    band = max(SETTLE_FRACTION * abs(e0), SETTLE_FLOOR_PX)
    outside = np.flatnonzero(~(np.abs(error) <= band))
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(error) - 1:
        return None
    return float(t[outside[-1] + 1])


def velocity_error(result: SimulationResult) -> NDArray[np.float64]:
    """|V_est - V_true| at each step [m/s].

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    ndarray, shape (n,)
    """
    est = np.stack([result[f"target_v{c}_est"] for c in "xyz"], axis=1)
    true = np.stack([result[f"target_v{c}"] for c in "xyz"], axis=1)
    return np.asarray(np.linalg.norm(est - true, axis=1), dtype=np.float64)


def rms(values: NDArray[np.float64]) -> float | None:
    """Root mean square over the finite samples (NaN: not seen, left out).

    Parameters
    ----------
    values : ndarray
        Samples.

    Returns
    -------
    float or None
        None when no sample is finite.
    """
    finite = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else None


def time_coasting(result: SimulationResult) -> float:
    """Seconds the law ran on the estimator's prediction, the target unseen (coasting).

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    float
        [s].
    """
    return float(np.count_nonzero(result["mode"].astype(int) == MODE_COASTING)
                 * result.scenario.simulation.dt)


def noise_estimate(result: SimulationResult) -> dict[str, float | None]:
    """The pixel noise the filter assumed: configured, at the end, and its median over the
    run's second half (None without a filter).

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    dict
        assumed_px (the filter's measurement noise as configured, `[estimator]
        measurement_noise_px`), final_px, median_second_half_px (its online estimate).
    """
    noise, t = result["noise_px_est"], result["t"]
    if not np.any(np.isfinite(noise)):
        return {"assumed_px": None, "final_px": None, "median_second_half_px": None}
    return {"assumed_px": result.scenario.estimator.measurement_noise_px,
            "final_px": float(noise[-1]),
            "median_second_half_px": float(np.nanmedian(noise[t >= t[-1] / 2]))}


def time_in_fallback(result: SimulationResult) -> float:
    """Seconds the PID fallback drove the robot (near the singular set, eq. 10-11).

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    float
        [s].
    """
    return float(np.count_nonzero(result["mode"].astype(int) == MODE_FALLBACK)
                 * result.scenario.simulation.dt)


def fallback_entries(result: SimulationResult) -> int:
    """How often the supervisor handed over to the fallback.

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    int
    """
    mode = result["mode"].astype(int)
    return int(np.count_nonzero((mode[1:] == MODE_FALLBACK) & (mode[:-1] != MODE_FALLBACK)))


def mode_switches(result: SimulationResult) -> int:
    """How often the mode changed.

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    int
    """
    return int(np.count_nonzero(np.diff(result["mode"].astype(int)) != 0))


def robustness_metrics(result: SimulationResult) -> dict[str, Any]:
    """Metrics of a real-robot run: RMS error, settling, peak command, loss, switches, estimate.

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    dict
        rms_image_error_px (whole run and its second half, NaN samples left out),
        settling_time_s, max_abs_command (v, w, w_t), max_abs_wheel_speed and time_lost_s
        (lost or searching; from the loop's tally, None for a run cut short),
        time_coasting_s, mode_switches and fallback_entries, the estimate's RMS error [m/s]
        (whole run and second half, where a velocity was used) and the filter's noise
        estimate (`noise_estimate`).
    """
    t, errors = result["t"], result.errors
    half = t >= t[-1] / 2
    speed_error = velocity_error(result)
    tallied = dict(result.tally or {})
    return {
        "rms_image_error_px": {
            name: {"all": rms(errors[:, i]), "second_half": rms(errors[half, i])}
            for i, name in enumerate(ERROR_NAMES)},
        "settling_time_s": {name: settling_time(t, errors[:, i])
                            for i, name in enumerate(ERROR_NAMES)},
        "max_abs_command": {name: float(np.max(np.abs(result[name])))
                            for name in ("v", "w", "w_t")},
        # The loop's tally is these two's one definition (None for a run cut short).
        "max_abs_wheel_speed": tallied.get("max_wheel_speed"),
        "time_lost_s": tallied.get("time_lost_s"),
        "time_coasting_s": time_coasting(result),
        "mode_switches": mode_switches(result),
        "fallback_entries": fallback_entries(result),
        "velocity_estimate_rms_error": {"all": rms(speed_error),
                                        "second_half": rms(speed_error[half])},
        "noise_estimate": noise_estimate(result),
        **feature_statistics(result),
    }


def in_view(result: SimulationResult) -> NDArray[np.bool_]:
    """The steps at which the target (its exact box centre) was inside the image.

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    cam = result.scenario.camera
    exact = result.features
    u, v = cam.cx + exact[:, 0], cam.cy - exact[:, 1]
    return np.asarray(np.isfinite(u) & (u >= 0) & (u <= cam.image_width) & (v >= 0)
                      & (v <= cam.image_height))


def feature_statistics(result: SimulationResult) -> dict[str, Any]:
    """How the measured features compare with the exact ones, and how often a detection came.

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    dict
        detection_rate: delivered detections over the steps with the target in the image;
        detection_rate_all_frames: delivered detections over all the steps;
        feature_error_px: mean, RMS and largest |error| of x_i, y_i, d_x as measured minus
        exact, over the steps with both (in the controller's pixel convention: a wrong
        nominal principal point shows up here as a mean error).
    """
    exact = result.features
    measured = np.stack([result["x_i_meas"], result["y_i_meas"], result["d_x_meas"]], axis=1)
    seen = in_view(result)
    delivered = np.isfinite(measured[:, 0])
    both = seen & delivered
    error = measured[both] - exact[both]
    stats = {}
    for i, name in enumerate(("x_i", "y_i", "d_x")):
        e = error[:, i]
        stats[name] = ({"mean": float(np.mean(e)), "rms": float(np.sqrt(np.mean(e**2))),
                        "max_abs": float(np.max(np.abs(e)))} if e.size else None)
    rate = float(np.count_nonzero(both) / np.count_nonzero(seen)) if np.any(seen) else None
    return {"detection_rate": rate,
            "detection_rate_all_frames": float(np.mean(delivered)) if delivered.size else None,
            "feature_error_px": stats}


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
    if not e0 >= 1e-9:  # also NaN: no image of the target at the start
        return None
    below = np.flatnonzero(~(np.abs(error) >= FIT_FLOOR * e0))  # NaN (target unseen) ends it too
    end = int(below[0]) if below.size else len(error)
    if end < 3:
        return None
    slope = np.polyfit(t[:end], np.log(np.abs(error[:end])), 1)[0]
    return float(-slope)


def summarize(result: SimulationResult) -> dict[str, Any]:
    """The metrics of the summary: per-error decay, final errors, SI, steady state, the
    robustness metrics, and the loop's tally (``tallied``: the suite's and the sweeps' metrics
    of this run, None for a run cut short).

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
            "max_deviation_from_eq9_px": float(np.nanmax(np.abs(
                errors[:, i] - errors[0, i] * np.exp(-rates[i] * t)))),
        }
    tail = t >= t[-1] - STEADY_WINDOW_S
    measured = {name: float(np.mean(result[name][tail])) for name in ("v", "w", "w_t", "tilt")}
    spread = {name: float(np.std(result[name][tail])) for name in ("v", "w", "w_t")}
    return {
        "decay": decay,
        "final_errors_px": {name: float(errors[-1, i]) for i, name in enumerate(ERROR_NAMES)},
        "max_abs_error_last_10s_px": {
            name: float(np.nanmax(np.abs(errors[tail, i]))) if np.any(np.isfinite(errors[tail, i]))
            else None for i, name in enumerate(ERROR_NAMES)},
        "min_si_px": float(np.nanmin(result["si"])) if np.any(np.isfinite(result["si"]))
        else None,
        "stopped_steps": int(np.count_nonzero(result["status"] != 0)),
        "steady_state": {
            "window_s": STEADY_WINDOW_S,
            "measured": measured,
            "measured_std": spread,
            "analytic": steady_state(scenario),
        },
        **robustness_metrics(result),
        # The metrics the suite and the sweeps report, as the loop tallied them.
        "tallied": None if result.tally is None else dict(result.tally),
    }
