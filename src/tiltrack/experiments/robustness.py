"""The robustness studies: each effect of a real robot in numbers and data for its figure.

    estimator_study     Kalman velocity estimate against the true velocity, under faults
    quantization_study  quantized wheel speeds: the plain rounding against error feedback
    singularity_study   the supervisor's switch to the PID fallback and back
    loss_study          target loss: stop, search, reacquisition
    occlusion_study     occlusions of 1 to 12 s on the paper's circle: the delay to tracking
                        again, before and after coasting and the predicted search
    noise_study         detector noise the filter was not told: tracking and image error,
                        before and after the noise estimate and the Huber updates
    theorem2_study      delta f of eq. 16, the bounds of eq. 17, the robustness maps and
                        integral action

Every study runs built-in scenarios (seeded) and returns plain data; `tiltrack.plotting`
draws it and `tiltrack robustness` writes both.
"""

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.control.modes import MODE_FALLBACK, MODE_LOST, MODE_TRACKING
from tiltrack.experiments.metrics import (
    fallback_entries,
    rms,
    time_in_fallback,
    velocity_error,
)
from tiltrack.experiments.sweep import load_spec, shipped_spec
from tiltrack.experiments.theorem2 import (
    MapData,
    MismatchRates,
    goal_mismatch,
    mismatch_rates,
    required_bounds,
    robustness_map,
)
from tiltrack.params import Scenario
from tiltrack.scenario import legacy_tracking, load_builtin
from tiltrack.sim.engine import simulate, simulate_batch
from tiltrack.sim.result import SimulationResult

__all__ = ["EstimatorStudy", "LossStudy", "NoiseStudy", "OcclusionStudy", "QuantizationStudy",
           "SingularityStudy", "Theorem2Study", "estimator_study", "loss_events", "loss_study",
           "noise_study", "noise_trial", "occluded_at", "occlusion_study",
           "quantization_metrics", "quantization_study", "return_delay", "singularity_study",
           "steady_errors", "theorem2_study", "tracking_share", "velocity_error"]

STEADY_S = 30.0  # [s]: the steady state is the last 30 s of a run


def _with(scenario: Scenario, section: str, **changes: Any) -> Scenario:
    return dataclasses.replace(scenario, **{section: dataclasses.replace(
        getattr(scenario, section), **changes)})


def steady_errors(result: SimulationResult, window_s: float = STEADY_S) -> NDArray[np.float64]:
    """Image errors over the last `window_s` seconds [px].

    Parameters
    ----------
    result : SimulationResult
        A run.
    window_s : float
        Window length [s].

    Returns
    -------
    ndarray, shape (m, 3)
    """
    t = result["t"]
    return np.asarray(result.errors[t >= t[-1] - window_s], dtype=np.float64)


@dataclass(frozen=True)
class EstimatorStudy:
    """The `noisy` scenario with the Kalman estimate and with the true velocity."""

    kalman: SimulationResult
    true_velocity: SimulationResult
    metrics: dict[str, Any]


def estimator_study() -> EstimatorStudy:
    """Velocity estimate error and tracking error, Kalman against the true velocity."""
    noisy = load_builtin("noisy")
    kalman = simulate(noisy)
    true = simulate(_with(noisy, "estimator", kind="true"))
    t = kalman["t"]
    late = t >= t[-1] - 60.0
    err = velocity_error(kalman)

    def steady_rms(r: SimulationResult) -> list[float | None]:
        e = steady_errors(r, 60.0)
        return [rms(e[:, i]) for i in range(3)]

    metrics = {
        "scenario": "noisy",
        "velocity_error_rms_last_60s_m_s": rms(err[late]),
        "velocity_error_max_last_60s_m_s": float(np.max(err[late])),
        "mean_velocity_error_vector_last_60s_m_s": np.mean(
            np.stack([kalman[f"target_v{c}_est"] - kalman[f"target_v{c}"] for c in "xyz"],
                     axis=1)[late], axis=0).tolist(),
        "target_speed_m_s": float(np.mean(np.hypot(kalman["target_vx"], kalman["target_vz"]))),
        "image_error_rms_last_60s_px": {"kalman": steady_rms(kalman),
                                        "true_velocity": steady_rms(true)},
        "time_lost_s": kalman.metric("time_lost_s"),
        "detections_delivered": float(np.mean(np.isfinite(kalman["x_i_meas"]))),
    }
    return EstimatorStudy(kalman, true, metrics)


def quantization_metrics(result: SimulationResult) -> dict[str, Any]:
    """Steady-state error and chattering: max |e|, peak-to-peak e, wheel level changes per s.

    Parameters
    ----------
    result : SimulationResult
        A run; its last `STEADY_S` seconds are measured.

    Returns
    -------
    dict
    """
    t = result["t"]
    tail = t >= t[-1] - STEADY_S
    e = result.errors[tail]
    changes = (np.count_nonzero(np.diff(result["wheel_r"][tail]))
               + np.count_nonzero(np.diff(result["wheel_l"][tail])))
    return {"max_abs_error_px": np.max(np.abs(e), axis=0).tolist(),
            "peak_to_peak_px": np.ptp(e, axis=0).tolist(),
            "wheel_level_changes_per_s": float(changes / STEADY_S / 2.0)}


@dataclass(frozen=True)
class QuantizationStudy:
    """The `quantized` scenario with each quantizer."""

    plain: SimulationResult
    error_feedback: SimulationResult
    metrics: dict[str, Any]


def quantization_study() -> QuantizationStudy:
    """Plain rounding against error feedback, wheel speeds in steps of 1 cm/s."""
    base = load_builtin("quantized")
    plain = simulate(_with(base, "actuators", quantizer="plain"))
    robust = simulate(_with(base, "actuators", quantizer="error_feedback"))
    metrics = {"wheel_quantum_m_s": base.actuators.wheel_quantum,
               "window_s": STEADY_S,
               "plain": quantization_metrics(plain),
               "error_feedback": quantization_metrics(robust)}
    return QuantizationStudy(plain, robust, metrics)


@dataclass(frozen=True)
class SingularityStudy:
    """The `singular` scenario with the supervisor and without it."""

    supervised: SimulationResult
    unsupervised: SimulationResult
    metrics: dict[str, Any]


def _switches(result: SimulationResult) -> list[dict[str, Any]]:
    mode = result["mode"].astype(int)
    k = np.flatnonzero(np.diff(mode) != 0) + 1
    return [{"t": float(result["t"][j]), "to": int(mode[j]),
             "si_px": None if not np.isfinite(result["si"][j]) else float(result["si"][j])}
            for j in k]


def singularity_study() -> SingularityStudy:
    """The switch to the fallback and back, and what happens without it."""
    base = load_builtin("singular")
    supervised = simulate(base)
    unsupervised = simulate(_with(base, "supervisor", enabled=False))

    def summary(r: SimulationResult) -> dict[str, Any]:
        final = r.errors[-1]
        return {"min_si_px": float(np.nanmin(r["si"])),
                "fallback_entries": fallback_entries(r),
                "time_in_fallback_s": time_in_fallback(r),
                "time_lost_s": r.metric("time_lost_s"),
                "max_abs_command": np.max(np.abs(r.commands), axis=0).tolist(),
                "commands_finite": bool(np.all(np.isfinite(r.commands))),
                "final_errors_px": [float(v) if np.isfinite(v) else None for v in final]}

    metrics = {"supervised": {**summary(supervised), "switches": _switches(supervised)},
               "unsupervised": summary(unsupervised),
               "si_threshold_px": base.supervisor.si_threshold,
               "si_hand_back_px": base.supervisor.si_threshold + base.supervisor.hysteresis}
    return SingularityStudy(supervised, unsupervised, metrics)


def loss_events(result: SimulationResult) -> list[dict[str, float | None]]:
    """Each loss: when it was declared, when the robot stopped, when tracking resumed.

    Stopped means no forward motion (the two wheels' mean speed is zero): the search that
    follows turns on the spot.

    Parameters
    ----------
    result : SimulationResult
        A run.

    Returns
    -------
    list of dict
        t_lost, t_stopped (None if never) and t_found (None if never) [s].
    """
    t, mode = result["t"], result["mode"].astype(int)
    still = np.abs(result["wheel_r"] + result["wheel_l"]) < 1e-12
    events: list[dict[str, float | None]] = []
    for k in np.flatnonzero((mode[1:] == MODE_LOST) & (mode[:-1] != MODE_LOST)) + 1:
        stopped = np.flatnonzero(still[k:])
        found = np.flatnonzero(mode[k:] == MODE_TRACKING)
        events.append({"t_lost": float(t[k]),
                       "t_stopped": float(t[k + stopped[0]]) if stopped.size else None,
                       "t_found": float(t[k + found[0]]) if found.size else None})
    return events


@dataclass(frozen=True)
class LossStudy:
    """The `lost` (dash out of view) and `occluded` scenarios."""

    lost: SimulationResult
    occluded: SimulationResult
    metrics: dict[str, Any]


def loss_study() -> LossStudy:
    """Loss, stop and reacquisition in both scenarios."""
    lost = simulate(load_builtin("lost"))
    occluded = simulate(load_builtin("occluded"))
    metrics = {}
    for name, r in (("lost", lost), ("occluded", occluded)):
        loss = r.scenario.loss
        metrics[name] = {"events": loss_events(r), "stop_time_s": loss.stop_time,
                         "timeout_s": loss.timeout,
                         "final_errors_px": [float(v) for v in r.errors[-1]]}
    return LossStudy(lost, occluded, metrics)


OCCLUSION_LENGTHS_S = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 12.0)
OCCLUSION_PHASES_S = (37.0, 58.0, 77.0)  # three phases of the paper's circle (84 s a turn)
AFTER_RETURN_S = 20.0  # [s] each occlusion run goes on after the target shows again


def occluded_at(start: float, length: float) -> Scenario:
    """The `occluded` scenario (the paper's circle, Kalman estimate) with one occlusion of
    `length` seconds from `start`, run until `AFTER_RETURN_S` after it.

    Parameters
    ----------
    start, length : float
        [s].

    Returns
    -------
    Scenario
    """
    s = _with(load_builtin("occluded"), "sensing", occlusions=((start, start + length),))
    return _with(s, "simulation", duration=start + length + AFTER_RETURN_S)


def return_delay(result: SimulationResult, back: float) -> float:
    """Seconds from `back` (the target shows again) to the first step that tracks on a
    detection (tracking or fallback, with one delivered); inf if none does.

    Parameters
    ----------
    result : SimulationResult
        A run.
    back : float
        [s].

    Returns
    -------
    float
        [s].
    """
    t, mode = result["t"], result["mode"].astype(int)
    tracking = (t >= back) & np.isin(mode, (MODE_TRACKING, MODE_FALLBACK)) & \
        np.isfinite(result["x_i_meas"])
    return float(t[np.argmax(tracking)] - back) if np.any(tracking) else float("inf")


@dataclass(frozen=True)
class OcclusionStudy:
    """Delay to tracking again against the occlusion's length and phase, before and after.

    `before` and `after` have shape (phases, lengths) [s]; `hidden` is the longest occlusion
    at the first phase, after (it stops and searches)."""

    lengths: tuple[float, ...]
    phases: tuple[float, ...]
    before: NDArray[np.float64]
    after: NDArray[np.float64]
    hidden: SimulationResult
    metrics: dict[str, Any]


def occlusion_study() -> OcclusionStudy:
    """Occlusions of `OCCLUSION_LENGTHS_S` at `OCCLUSION_PHASES_S` of the paper's circle,
    with the tracker before (`legacy_tracking`) and after coasting and the predicted search."""
    cases = [(p, n) for p in OCCLUSION_PHASES_S for n in OCCLUSION_LENGTHS_S]
    delays = {}
    hidden = None
    for variant, change in (("before", legacy_tracking), ("after", lambda s: s)):
        values = []
        for p, n in cases:  # one run each: every case has its own duration
            r = simulate(change(occluded_at(p, n)))
            values.append(return_delay(r, p + n))
            if variant == "after" and (p, n) == (OCCLUSION_PHASES_S[0], OCCLUSION_LENGTHS_S[-1]):
                hidden = r
        delays[variant] = np.array(values).reshape(len(OCCLUSION_PHASES_S), -1)
    assert hidden is not None
    metrics = {"lengths_s": list(OCCLUSION_LENGTHS_S), "phases_s": list(OCCLUSION_PHASES_S),
               "return_delay_s": {k: v.tolist() for k, v in delays.items()},
               "hidden_events": loss_events(hidden)}
    return OcclusionStudy(OCCLUSION_LENGTHS_S, OCCLUSION_PHASES_S, delays["before"],
                          delays["after"], hidden, metrics)


NOISE_LEVELS_PX = (0.5, 1.0, 2.0, 3.0, 5.0)
NOISE_MODELS = ("features", "corners")
NOISE_SEEDS = 4
NOISE_SETTLE_S = 5.0  # [s]: tracking and the image error are measured after this


def noise_trial(noise_px: float, model: str, variant: str) -> Scenario:
    """The `noisy` scenario (the paper's circle, turn-rate filter assuming 0.5 px) with pixel
    noise only: `noise_px` on the features or on the box's corners.

    Parameters
    ----------
    noise_px : float
        The real noise [px].
    model : str
        'features' or 'corners'.
    variant : str
        'before' (`legacy_tracking`), 'after' (the filter's 0.5 px, estimated online) or
        'told' (the filter told `noise_px`, and trusting it).

    Returns
    -------
    Scenario
    """
    s = _with(load_builtin("noisy"), "sensing", noise_px=noise_px, noise_model=model,
              drop_probability=0.0, latency_frames=0, outlier_probability=0.0)
    if variant == "before":
        return legacy_tracking(s)
    if variant == "told":
        return _with(s, "estimator", measurement_noise_px=noise_px, adaptive_noise=False)
    return s


def tracking_share(result: SimulationResult, after: float = NOISE_SETTLE_S) -> float:
    """Share of the steps after `after` seconds spent tracking (or in the fallback).

    Parameters
    ----------
    result : SimulationResult
        A run.
    after : float
        [s].

    Returns
    -------
    float
    """
    late = result["t"] >= after
    return float(np.mean(np.isin(result["mode"][late].astype(int), (MODE_TRACKING,
                                                                      MODE_FALLBACK))))


@dataclass(frozen=True)
class NoiseStudy:
    """Tracking share and RMS image error against the real pixel noise, per noise model and
    variant ('before', 'after', 'told'): arrays of shape (models, levels), means over seeds."""

    levels: tuple[float, ...]
    models: tuple[str, ...]
    tracking: dict[str, NDArray[np.float64]]
    rms_px: dict[str, NDArray[np.float64]]
    metrics: dict[str, Any]


def noise_study(seeds: int = NOISE_SEEDS) -> NoiseStudy:
    """`noise_trial` over `NOISE_LEVELS_PX` and `NOISE_MODELS`, each variant.

    Parameters
    ----------
    seeds : int
        Trials per cell (trial i draws its noise from the seed sequence (seed, i)).

    Returns
    -------
    NoiseStudy
    """
    tracking: dict[str, NDArray[np.float64]] = {}
    errors: dict[str, NDArray[np.float64]] = {}
    for variant in ("before", "after", "told"):
        share = np.zeros((len(NOISE_MODELS), len(NOISE_LEVELS_PX)))
        rms_px = np.zeros_like(share)
        for m, model in enumerate(NOISE_MODELS):
            for k, level in enumerate(NOISE_LEVELS_PX):
                batch = simulate_batch([noise_trial(level, model, variant)] * seeds)
                runs = [batch.trial(i) for i in range(seeds)]
                share[m, k] = np.mean([tracking_share(r) for r in runs])
                rms_px[m, k] = np.mean([
                    float(np.sqrt(np.nanmean(r.errors[r["t"] >= NOISE_SETTLE_S] ** 2)))
                    for r in runs])
        tracking[variant], errors[variant] = share, rms_px
    metrics = {"levels_px": list(NOISE_LEVELS_PX), "models": list(NOISE_MODELS),
               "assumed_px": load_builtin("noisy").estimator.measurement_noise_px,
               "seeds": seeds, "after_s": NOISE_SETTLE_S,
               "tracking_share": {k: v.tolist() for k, v in tracking.items()},
               "rms_image_error_px": {k: v.tolist() for k, v in errors.items()}}
    return NoiseStudy(NOISE_LEVELS_PX, NOISE_MODELS, tracking, errors, metrics)


@dataclass(frozen=True)
class Theorem2Study:
    """eq. 16-17 measured on a moving and a static target, the maps and integral action."""

    moving: SimulationResult
    moving_integral: SimulationResult
    static: SimulationResult
    moving_rates: MismatchRates
    static_rates: MismatchRates
    floors: NDArray[np.float64]
    moving_bounds: NDArray[np.float64]
    static_bounds: NDArray[np.float64]
    plain_map: MapData
    integral_map: MapData
    metrics: dict[str, Any]


def theorem2_study(trials: int = 8, seed: int = 2) -> Theorem2Study:
    """Measure Theorem 2 on the paper's circle (20 % errors in f_x and W) and a static target.

    Parameters
    ----------
    trials : int
        Trials per cell of the robustness maps (the shipped specs' 8 by default).
    seed : int
        Seed of the maps' draws (theirs, 2, by default).

    Returns
    -------
    Theorem2Study
    """
    moving = simulate(load_builtin("mismatch"))
    moving_integral = simulate(load_builtin("mismatch_integral"))
    static_base = load_builtin("static")
    static = simulate(dataclasses.replace(
        static_base, nominal=load_builtin("mismatch").nominal,
        estimator=dataclasses.replace(static_base.estimator, kind="true")))
    moving_rates, static_rates = mismatch_rates(moving), mismatch_rates(static)
    floors = np.geomspace(0.01, 30.0, 25)
    moving_bounds = required_bounds(moving_rates, floors)
    static_bounds = required_bounds(static_rates, floors)
    exact = simulate(load_builtin("paper"))
    g = goal_mismatch(load_builtin("mismatch"), exact)
    late = exact["t"] >= exact["t"][-1] - STEADY_S
    rates = np.asarray(moving.scenario.controller.rates)
    g_late = g[late].mean(axis=0)
    # The maps are the sweeps that ship with the project (`tiltrack sweep theorem2_map`).
    plain_map, integral_map = (robustness_map(dataclasses.replace(
        load_spec(shipped_spec(name), load_builtin), trials=trials, seed=seed))
        for name in ("theorem2_map", "theorem2_map_integral"))
    metrics = {
        "moving": {
            "steady_offset_px": np.mean(steady_errors(moving), axis=0).tolist(),
            "steady_offset_with_integral_px": np.max(np.abs(steady_errors(moving_integral)),
                                                     axis=0).tolist(),
            "goal_mismatch_g_px_s": g_late.tolist(),
            "predicted_offset_minus_g_over_rate_px": (-g_late / rates).tolist(),
            "required_bound_at_floor": {f"{fl:.3g}px": moving_bounds[j].tolist()
                                        for j, fl in enumerate(floors) if j % 6 == 0},
        },
        "static": {
            "final_errors_px": static.errors[-1].tolist(),
            "required_bound_at_floor": {f"{fl:.3g}px": static_bounds[j].tolist()
                                        for j, fl in enumerate(floors) if j % 6 == 0},
            "rates": list(static.scenario.controller.rates),
        },
        "lyapunov_check_max_relative_gap": _lyapunov_gap(moving_rates),
        "maps": {"plain": plain_map.as_dict(), "integral": integral_map.as_dict()},
    }
    return Theorem2Study(moving, moving_integral, static, moving_rates, static_rates, floors,
                         moving_bounds, static_bounds, plain_map, integral_map, metrics)


def _lyapunov_gap(rates: MismatchRates) -> float:
    """max |dV/dt (central differences) - (-(f + delta f))| / max |dV/dt| over the run."""
    v = 0.5 * np.sum(rates.errors**2, axis=1)
    measured = np.gradient(v, rates.t)
    return float(np.max(np.abs(measured - rates.lyapunov_rate)[1:-1])
                 / np.max(np.abs(measured)))
