"""Theorem 2 measured: delta f(u) of eq. 16 along runs, the bounds of eq. 17, a robustness map.

Eq. 14-16 with V = X_e^T X_e / 2: dV/dt = -X_e^T dX_i/dt = -(f(u) + delta f(u)), where f(u) =
X_e^T (A_i X_i + C_i + B_i u) is the nominal model's and delta f(u) = X_e^T (delta A_i X_i +
delta C_i + delta B_i u) the mismatch (true model minus nominal, at the same X_i and u). With
the law of eq. 12 f(u) = X_e^T diag(rho_i beta_i) X_e, and Theorem 2 asks for a diagonal Q~
with -delta f(u) <= X_e^T Q~ X_e (the direction that matters for dV/dt < 0; eq. 17 is printed
with the other sign) and rho_i beta_i > delta~_i.

For a moving target with a wrong f_x, W or feed-forward velocity, the mismatch rate does not
vanish at X_e = 0: delta_i -> g_i != 0, so -delta f_i / x_{e,i}^2 ~ -g_i / x_{e,i} grows without
bound as the error shrinks, no finite Q~ exists near X_e = 0, and the loop settles where
rho_i beta_i x_{e,i} = -delta_i: an offset of order |g_i| / (rho_i beta_i). `mismatch_rates`
measures all of this along a trace; `robustness_map` classifies the seeded trials of a sweep
(the shipped specs `theorem2_map` and `theorem2_map_integral`, `tiltrack sweep NAME`).
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.control.tsai_song import tsai_song_command
from tiltrack.experiments.sweep import LEVEL_KEY, SweepSpec, sweep_points, sweep_rows
from tiltrack.model.image_model import image_model_matrices
from tiltrack.model.kinematics import unicycle_from_wheels
from tiltrack.params import Scenario
from tiltrack.sim.result import SimulationResult
from tiltrack.sim.tally import OUTCOMES

__all__ = [
    "MapData",
    "MismatchRates",
    "goal_mismatch",
    "map_from_rows",
    "mismatch_rates",
    "required_bounds",
    "robustness_map",
]



def _feature_rate(features: NDArray[np.float64], tilt: NDArray[np.float64],
                  heading: NDArray[np.float64], velocity: NDArray[np.float64],
                  command: NDArray[np.float64], fx: float, fy: float, width: float,
                  dy: float) -> NDArray[np.float64]:
    """dX_i/dt = A_i X_i + B_i u + C_i (eq. 5)."""
    a, b, c = image_model_matrices(features, tilt, heading, velocity, fx, fy, width, dy)
    return np.asarray(a * features + np.einsum("...ij,...j->...i", b, command) + c,
                      dtype=np.float64)


@dataclass(frozen=True)
class MismatchRates:
    """eq. 14-16 along a trace.

    Attributes
    ----------
    t : ndarray, shape (n,)
    errors : ndarray, shape (n, 3)
        X_e [px].
    delta : ndarray, shape (n, 3)
        dX_i/dt (true model, applied command) - dX_i/dt (nominal model, law's command) [px/s].
    f : ndarray, shape (n,)
        f(u) = X_e^T (A_i X_i + C_i + B_i u), nominal [px^2/s].
    delta_f : ndarray, shape (n, 3)
        Per-error terms x_{e,i} delta_i of delta f(u) [px^2/s].
    lyapunov_rate : ndarray, shape (n,)
        -(f + delta f): dV/dt by eq. 16 [px^2/s].
    """

    t: NDArray[np.float64]
    errors: NDArray[np.float64]
    delta: NDArray[np.float64]
    f: NDArray[np.float64]
    delta_f: NDArray[np.float64]
    lyapunov_rate: NDArray[np.float64]


def mismatch_rates(result: SimulationResult) -> MismatchRates:
    """delta f(u) of eq. 16 along a run, from its trace (features as measured, no noise).

    Parameters
    ----------
    result : SimulationResult
        A run of the full loop (true and nominal parameters may differ).

    Returns
    -------
    MismatchRates
    """
    s = result.scenario
    nom = s.nominal.resolve(s.camera, s.robot, s.target)
    true_velocity = np.stack([result["target_vx"], result["target_vy"], result["target_vz"]],
                             axis=1)
    used_velocity = np.stack([result["target_vx_est"], result["target_vy_est"],
                              result["target_vz_est"]], axis=1)
    v_applied, w_applied = unicycle_from_wheels(result["wheel_r"], result["wheel_l"],
                                                s.robot.wheel_base)
    applied = np.stack([v_applied, w_applied, result["w_t"]], axis=1)
    features = result.features
    heading, tilt = result["robot_theta"], result["tilt"]
    true_rate = _feature_rate(features, tilt, heading, true_velocity, applied, s.camera.fx,
                              s.camera.fy, s.target.width, s.camera.dy)
    nominal_rate = _feature_rate(features, tilt, heading, used_velocity, result.commands,
                                 nom["fx"], nom["fy"], nom["width"], nom["dy"])
    errors = result.errors
    delta = true_rate - nominal_rate
    f = np.einsum("ni,ni->n", errors, nominal_rate)
    delta_f = errors * delta
    return MismatchRates(result["t"], errors, delta, f, delta_f, -(f + delta_f.sum(axis=1)))


def required_bounds(rates: MismatchRates, floors: NDArray[np.float64]) -> NDArray[np.float64]:
    """The smallest delta~_i of eq. 17 over the samples with |x_{e,i}| >= each floor.

    delta~_i(floor) = max(0, max over |x_{e,i}| >= floor of -x_{e,i} delta_i / x_{e,i}^2).

    Parameters
    ----------
    rates : MismatchRates
        From `mismatch_rates`.
    floors : ndarray, shape (m,)
        Error magnitudes [px].

    Returns
    -------
    ndarray, shape (m, 3)
        [1/s]; NaN where no sample is that large.
    """
    e = rates.errors
    ratio = -rates.delta_f / np.where(e != 0, e**2, np.inf)
    out = np.full((len(floors), 3), np.nan)
    for j, floor in enumerate(floors):
        for i in range(3):
            big = np.abs(e[:, i]) >= floor
            if np.any(big):
                out[j, i] = max(0.0, float(np.max(ratio[big, i])))
    return out


def goal_mismatch(scenario: Scenario, exact: SimulationResult) -> NDArray[np.float64]:
    """g_i: the true dX_i/dt at X_i = X_f under the mismatched law, along an exact run's path.

    The nominal model predicts zero there, so g is the mismatch that no gain removes; the
    offset it leaves is about -g_i / (rho_i beta_i).

    Parameters
    ----------
    scenario : Scenario
        The mismatched controller (its nominal parameters and feed-forward scale).
    exact : SimulationResult
        A run with exact parameters that reaches X_f (the robot and target poses to evaluate at).

    Returns
    -------
    ndarray, shape (n, 3)
        [px/s].
    """
    s = scenario
    nom = s.nominal.resolve(s.camera, s.robot, s.target)
    n = len(exact["t"])
    goal = np.tile(np.asarray(s.controller.desired, float), (n, 1))
    velocity = np.stack([exact["target_vx"], exact["target_vy"], exact["target_vz"]], axis=1)
    used = velocity * (s.estimator.velocity_scale if s.estimator.kind == "true" else 1.0)
    law = tsai_song_command(goal, exact["tilt"], exact["robot_theta"], used,
                            np.asarray(s.controller.desired), np.asarray(s.controller.rates),
                            nom["fx"], nom["fy"], nom["width"], nom["dy"])
    return _feature_rate(goal, exact["tilt"], exact["robot_theta"], velocity, law.command,
                         s.camera.fx, s.camera.fy, s.target.width, s.camera.dy)


@dataclass(frozen=True)
class MapData:
    """Outcome of seeded trials over gain scales and uncertainty levels.

    Attributes
    ----------
    gain_scales : ndarray, shape (g,)
        Factors on rho (all three).
    levels : ndarray, shape (u,)
        Uncertainty levels epsilon: f_x, W and the feed-forward each off by up to epsilon.
    fractions : ndarray, shape (g, u, 3)
        Fraction of trials per outcome (`OUTCOMES`).
    median_offset_px : ndarray, shape (g, u)
        Median over the trials of the largest |x_{e,i}| in the last part of the run.
    integral : bool
        Whether the law had integral action.
    trials : int
        Trials per cell.
    """

    gain_scales: NDArray[np.float64]
    levels: NDArray[np.float64]
    fractions: NDArray[np.float64]
    median_offset_px: NDArray[np.float64]
    integral: bool
    trials: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"gain_scales": self.gain_scales.tolist(), "levels": self.levels.tolist(),
                "outcomes": list(OUTCOMES), "fractions": self.fractions.tolist(),
                "median_offset_px": self.median_offset_px.tolist(), "integral": self.integral,
                "trials_per_cell": self.trials}


def map_from_rows(spec: SweepSpec, rows: NDArray[Any]) -> MapData:
    """A robustness map from a sweep over (a scale on `controller.rho`, `uncertainty.level`).

    Parameters
    ----------
    spec : SweepSpec
        A grid over those two axes, in that order, with f_x, W and the feed-forward (or any
        other keys) drawn per trial within +-level.
    rows : ndarray
        Its rows (`tiltrack.experiments.sweep.run_sweep` or `sweep_rows`).

    Returns
    -------
    MapData
        Fractions from the rows' `converged` and `lost`; the median of `tail_offset_px`.

    Raises
    ------
    ValueError
        Not such a sweep.
    """
    keys = [a.key for a in spec.axes]
    if spec.layout != "grid" or keys != ["controller.rho", LEVEL_KEY] or not spec.axes[0].scale:
        raise ValueError("a robustness map needs a grid over a scale on controller.rho and "
                         f"{LEVEL_KEY}, in that order (got {keys})")
    scales, levels = spec.axes[0].scale, spec.axes[1].values
    fractions = np.zeros((len(scales), len(levels), 3))
    median = np.zeros((len(scales), len(levels)))
    for p, (scale, level) in enumerate(sweep_points(spec)):
        gi, li = scales.index(scale), levels.index(level)
        here = rows[rows["point"] == p]
        converged, lost = np.mean(here["converged"]), np.mean(here["lost"])
        fractions[gi, li] = (converged, 1.0 - converged - lost, lost)
        median[gi, li] = float(np.median(here["tail_offset_px"]))
    return MapData(np.asarray(scales, float), np.asarray(levels, float), fractions, median,
                   spec.base.controller.integral, spec.trials)


def robustness_map(spec: SweepSpec) -> MapData:
    """Run a robustness sweep here (`sweep_rows`) and classify its trials: converged, bounded
    offset or lost (`tiltrack.sim.tally`), per gain scale and level.

    Each trial draws its errors uniformly in [-epsilon, epsilon]; every gain scale meets the
    same draws (`tiltrack.experiments.sweep.point_draws`).

    Parameters
    ----------
    spec : SweepSpec
        As `map_from_rows` takes.

    Returns
    -------
    MapData
    """
    return map_from_rows(spec, sweep_rows(spec))
