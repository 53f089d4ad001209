"""The physics study (`tiltrack robustness`, the physics extra): what a body with mass, motors
with a bandwidth and a floor with friction (MuJoCo, `tiltrack.physics`) do to tracking, beside
the kinematic world's prediction.

    physics_study   the paper's run in both worlds (paths, errors); the `square` walk's image
                    error and the `lost` dash's time lost over the wheels' time constant and
                    the floor's friction

It sits beside Theorem 2's maps (parametric errors): these are the errors no parameter of
eq. 1 describes.
"""

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.params import Scenario, World
from tiltrack.scenario import load_builtin
from tiltrack.sim.engine import simulate, simulate_batch
from tiltrack.sim.result import SimulationResult

__all__ = ["ERROR_SCENARIO", "FRICTIONS", "LOSS_SCENARIO", "WHEEL_TIME_CONSTANTS_S",
           "PhysicsStudy", "in_physics", "physics_study"]

ERROR_SCENARIO = "square"  # a target that walks a square: each corner asks the wheels to turn
LOSS_SCENARIO = "lost"  # a target that dashes out of view: the stop, the search, the return
WHEEL_TIME_CONSTANTS_S = (0.02, 0.04, 0.08, 0.16, 0.32)
FRICTIONS = (0.05, 0.1, 0.2, 1.0)


def in_physics(scenario: Scenario, time_constant: float | None = None, **world: Any) -> Scenario:
    """`scenario` in the MuJoCo world, its wheel servo's gain set for `time_constant` [s]
    (`World.wheel_time_constant`; None: the default gain), other `[world]` keys as given.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    time_constant : float, optional
        The wheels' time constant as they drive the robot straight [s].
    **world
        `[world]` keys.

    Returns
    -------
    Scenario
    """
    physical = dataclasses.replace(scenario.world, engine="mujoco", **world)
    if time_constant is not None:
        gain = physical.wheel_gain * physical.wheel_time_constant / time_constant
        physical = dataclasses.replace(physical, wheel_gain=gain)
    return dataclasses.replace(scenario, world=physical)


@dataclass(frozen=True)
class PhysicsStudy:
    """The paper's run in both worlds; `rms_px` (`ERROR_SCENARIO`'s RMS image error) and
    `time_lost_s` (`LOSS_SCENARIO`'s) in the MuJoCo world, shape (frictions, time constants),
    with the kinematic world's values."""

    kinematic: SimulationResult
    physical: SimulationResult
    time_constants: tuple[float, ...]
    frictions: tuple[float, ...]
    rms_px: NDArray[np.float64]
    time_lost_s: NDArray[np.float64]
    kinematic_rms_px: float
    kinematic_time_lost_s: float
    metrics: dict[str, Any]


def _grid(name: str, metric: str, time_constants: tuple[float, ...],
          frictions: tuple[float, ...]) -> tuple[NDArray[np.float64], float]:
    """A scenario's metric over the grid in MuJoCo, shape (frictions, time constants), and in
    the kinematic world."""
    scenario = load_builtin(name)
    values = np.array([[simulate_batch([in_physics(scenario, tau, friction=mu)],
                                       record_stride=None).metrics(0)[metric]
                        for tau in time_constants] for mu in frictions])
    return values, simulate_batch([scenario], record_stride=None).metrics(0)[metric]


def physics_study(time_constants: tuple[float, ...] | None = None,
                  frictions: tuple[float, ...] | None = None) -> PhysicsStudy:
    """The paper's run in the kinematic and the default MuJoCo world, and `ERROR_SCENARIO`'s
    RMS image error and `LOSS_SCENARIO`'s time lost over the wheels' time constants and the
    floor's frictions.

    Parameters
    ----------
    time_constants : tuple of float, optional
        The wheel servos' time constants [s] (`in_physics`); default `WHEEL_TIME_CONSTANTS_S`.
    frictions : tuple of float, optional
        The floor's frictions; default `FRICTIONS`.

    Returns
    -------
    PhysicsStudy
    """
    time_constants = WHEEL_TIME_CONSTANTS_S if time_constants is None else time_constants
    frictions = FRICTIONS if frictions is None else frictions
    paper = load_builtin("paper")
    kinematic, physical = simulate(paper), simulate(in_physics(paper))
    path_gap = np.hypot(kinematic["robot_z"] - physical["robot_z"],
                        kinematic["robot_x"] - physical["robot_x"])
    rms, base_rms = _grid(ERROR_SCENARIO, "rms_error_px", time_constants, frictions)
    lost, base_lost = _grid(LOSS_SCENARIO, "time_lost_s", time_constants, frictions)
    metrics: dict[str, Any] = {
        "paper": {
            "path_gap_max_m": float(np.max(path_gap)),
            "feature_gap_max_px": np.nanmax(np.abs(kinematic.features - physical.features),
                                            axis=0).tolist(),
            "final_errors_px": {"kinematic": kinematic.errors[-1].tolist(),
                                "mujoco": physical.errors[-1].tolist()},
            "default_wheel_time_constant_s": World().wheel_time_constant},
        "wheel_time_constants_s": list(time_constants),
        "frictions": list(frictions),
        ERROR_SCENARIO: {"rms_error_px": rms.tolist(), "kinematic_rms_error_px": base_rms},
        LOSS_SCENARIO: {"time_lost_s": lost.tolist(), "kinematic_time_lost_s": base_lost}}
    return PhysicsStudy(kinematic, physical, time_constants, frictions, rms, lost, base_rms,
                        base_lost, metrics)
