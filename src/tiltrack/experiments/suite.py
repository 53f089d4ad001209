"""The benchmark suite: every controller (`[controller] kind`) on the same named scenarios,
seeded trials each, and the metrics a researcher compares them by.

`SUITE` names the scenarios; `run_suite` runs each controller on each through the one loop
(the same estimator, supervisor and actuators for all) and returns one row per trial
(`TrialRow`); `summary_table` reduces them per controller and scenario. `tiltrack suite`
writes the rows (CSV, Parquet), a Markdown report and the figures (`tiltrack.plotting`).
"""

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.params import CONTROLLER_KINDS, Scenario
from tiltrack.scenario import load_builtin, scenario_from_dict
from tiltrack.sim.batch import random_trials
from tiltrack.sim.engine import simulate_batch
from tiltrack.sim.result import BatchResult

__all__ = ["METRICS", "REFERENCE_SPEC", "SUITE", "Fronts", "TrialRow", "fronts_report",
           "markdown_report", "rows_columns", "run_suite", "suite_scenario", "summary_table",
           "tuned_fronts", "tuning_resolve", "tuning_scenario"]

_CIRCLE = {"width": 0.12, "motion": "diff_drive", "z": 1.40, "x": 0.30, "y": 0.20,
           "heading": math.pi, "wheel_right": 0.12, "wheel_left": 0.09, "wheel_base": 0.40}


def _static(z: float, x: float, y: float) -> dict[str, Any]:
    return {"target": {"motion": "static", "z": z, "x": x, "y": y},
            "simulation": {"duration": 40.0}}


def _walk(seed: int, steps: int) -> list[list[float]]:
    """A person-like random walk: turns of up to 60 degrees between legs of 0.5-1.2 m, kept
    inside a 3 m square ahead of the robot (the suite's own seed: every run draws the same)."""
    rng = np.random.default_rng(seed)
    z, x, heading, points = 1.5, 0.0, 0.0, []
    for _ in range(steps):
        heading += rng.uniform(-math.pi / 3, math.pi / 3)
        leg = rng.uniform(0.5, 1.2)
        z = min(max(z + leg * math.cos(heading), 1.0), 4.0)
        x = min(max(x + leg * math.sin(heading), -1.5), 1.5)
        points.append([z, x])
    return points


def _figure_eight() -> list[list[float]]:
    """Two loops of radius 0.6 m, 2.2 m ahead, as 24 waypoints (a lemniscate)."""
    t = np.linspace(0.0, 2.0 * math.pi, 25)[1:]
    return [[2.2 + 0.6 * math.sin(2 * a), 1.2 * math.sin(a)] for a in t]


SUITE: dict[str, Callable[[], Scenario]] = {
    "static_near": lambda: scenario_from_dict(_static(0.8, 0.1, 0.1)),
    "static_far": lambda: scenario_from_dict(_static(3.5, 0.3, 0.2)),
    "static_off_centre": lambda: scenario_from_dict(_static(1.6, 0.75, 0.2)),
    # Steeply above the head: the camera starts tilted up, the target near the image's top.
    "static_high": lambda: scenario_from_dict(_static(1.4, 0.0, 1.0) | {"robot": {"tilt": 0.35}}),
    "crossing": lambda: scenario_from_dict({
        "target": {"motion": "constant_velocity", "z": 1.6, "x": -0.8, "y": 0.2,
                   "velocity": [0.1, 0.0, 0.0]},
        "simulation": {"duration": 30.0}}),
    "circle_left": lambda: scenario_from_dict({"target": _CIRCLE,
                                               "simulation": {"duration": 90.0}}),
    "circle_right": lambda: scenario_from_dict({
        "target": _CIRCLE | {"x": -0.30, "wheel_right": 0.09, "wheel_left": 0.12},
        "simulation": {"duration": 90.0}}),
    "figure_eight": lambda: scenario_from_dict({
        "target": {"motion": "waypoints", "z": 2.2, "x": 0.0, "y": 0.2,
                   "waypoints": _figure_eight(), "speed": 0.1, "loop": True},
        "simulation": {"duration": 90.0}}),
    "square": lambda: load_builtin("square"),
    "stop_and_go": lambda: scenario_from_dict({
        # Forward and back along the view: the target stops at every reversal.
        "target": {"motion": "waypoints", "z": 1.5, "x": 0.0, "y": 0.2,
                   "waypoints": [[2.5, 0.3], [1.8, 0.3], [2.8, -0.3], [1.5, 0.0]],
                   "speed": 0.15, "loop": True},
        "simulation": {"duration": 90.0}}),
    "random_walk": lambda: scenario_from_dict({
        "target": {"motion": "waypoints", "z": 1.5, "x": 0.0, "y": 0.3,
                   "waypoints": _walk(16, 20), "speed": 0.2, "loop": False},
        "simulation": {"duration": 90.0}}),
    "faster_than_wheels": lambda: scenario_from_dict({
        "target": {"motion": "constant_velocity", "z": 1.2, "x": 0.0, "y": 0.2,
                   "velocity": [0.0, 0.0, 0.25]},
        "actuators": {"max_wheel_speed": 0.15},
        "simulation": {"duration": 30.0}}),
    "circle_faults": lambda: load_builtin("noisy"),
    "circle_quantized": lambda: dataclasses.replace(
        load_builtin("quantized"), estimator=load_builtin("occluded").estimator),
    "circle_errors_20pc": lambda: dataclasses.replace(
        load_builtin("mismatch"), estimator=load_builtin("occluded").estimator),
    "circle_occluded": lambda: load_builtin("occluded"),
}
"""The suite's scenarios by name. Every one runs with a filter estimating the target's velocity
(none of them is told it) and the supervisor on."""

ROBOT_LIMITS = {"max_wheel_speed": 0.5, "max_wheel_accel": 2.0, "max_tilt_rate": 2.0}
"""The limits of the suite's robot (m/s, m/s^2, rad/s) where a scenario sets none: every
controller is tuned and compared on a robot that has them."""


SUITE_SEED = 11  # the robot's perturbed starts (`run_suite`): the same for every controller
START_SPREAD = (0.1, 0.1)  # [m], [rad]: their half-widths in position and heading

METRICS = ("rms_error_px", "max_error_px", "in_view", "losses", "time_lost_s",
           "settling_time_s", "effort_v_m", "effort_w_rad", "effort_wt_rad",
           "max_wheel_speed", "failed")
"""The suite's metrics of a trial, as the loop tallies them (`tiltrack.sim.tally` defines each)."""


def _suite_metrics(batch: BatchResult, i: int) -> dict[str, float]:
    metrics = batch.metrics(i)
    return {name: metrics[name] for name in METRICS}


def suite_scenario(name: str, kind: str) -> Scenario:
    """A suite scenario with controller `kind`.

    Parameters
    ----------
    name : str
        A key of `SUITE`.
    kind : str
        One of `CONTROLLER_KINDS`.

    Returns
    -------
    Scenario
    """
    return _with_kind(_limited(SUITE[name]()), kind, name)


def _limited(s: Scenario) -> Scenario:
    """The scenario with `ROBOT_LIMITS` where it has no limit of its own."""
    act = s.actuators
    limits: dict[str, Any] = {k: v for k, v in ROBOT_LIMITS.items()
                              if math.isinf(getattr(act, k))}
    return dataclasses.replace(s, actuators=dataclasses.replace(act, **limits))


def _with_kind(s: Scenario, kind: str, name: str) -> Scenario:
    """The scenario with controller `kind` (its default gains are the tuned ones: the shipped
    tuning specs, `tuned_fronts`)."""
    return dataclasses.replace(s, name=name, controller=dataclasses.replace(s.controller,
                                                                            kind=kind))


@dataclass(frozen=True)
class TrialRow:
    """One trial of the suite: which controller, scenario and seed, and its metrics."""

    controller: str
    scenario: str
    trial: int
    metrics: Mapping[str, float]


def run_suite(controllers: Sequence[str] = CONTROLLER_KINDS, seeds: int = 4,
              scenarios: Sequence[str] | None = None,
              progress: Callable[[int], None] | None = None,
              engine: str = "kinematic") -> list[TrialRow]:
    """Every controller on every suite scenario, `seeds` seeded trials each: trial i starts the
    robot from a pose drawn within `START_SPREAD` of the scenario's (`random_trials`, seeded
    with `SUITE_SEED`) and draws its faults from the seed sequence (seed, i), so that every
    controller meets the same starts and the same faults.

    Parameters
    ----------
    controllers : sequence of str
        Kinds of `CONTROLLER_KINDS`.
    seeds : int
        Trials per controller and scenario, >= 1.
    scenarios : sequence of str, optional
        Keys of `SUITE` (default: all).
    progress : callable, optional
        Called with the number of trials done so far.
    engine : str
        The world every trial runs in (`[world] engine`: the physics world's defaults there).

    Returns
    -------
    list of TrialRow
    """
    names = list(SUITE) if scenarios is None else list(scenarios)
    rows: list[TrialRow] = []
    for name in names:
        for kind in controllers:
            scenario = suite_scenario(name, kind)
            scenario = dataclasses.replace(scenario, world=dataclasses.replace(scenario.world,
                                                                               engine=engine))
            batch = simulate_batch(random_trials(scenario, seeds, SUITE_SEED, *START_SPREAD),
                                   record_stride=None)
            for i in range(seeds):
                rows.append(TrialRow(kind, name, i, _suite_metrics(batch, i)))
            if progress is not None:
                progress(len(rows))
    return rows


def summary_table(rows: Sequence[TrialRow], metric: str = "rms_error_px"
                  ) -> tuple[list[str], list[str], NDArray[np.float64], NDArray[np.float64]]:
    """The mean and standard deviation over seeds of one metric, controller by scenario.

    Parameters
    ----------
    rows : sequence of TrialRow
        From `run_suite`.
    metric : str
        One of `METRICS`.

    Returns
    -------
    controllers, scenarios : list of str
        In first-seen order.
    mean, spread : ndarray, shape (controllers, scenarios)
    """
    controllers = list(dict.fromkeys(r.controller for r in rows))
    scenarios = list(dict.fromkeys(r.scenario for r in rows))
    mean = np.full((len(controllers), len(scenarios)), np.nan)
    spread = np.full_like(mean, np.nan)
    for i, c in enumerate(controllers):
        for j, s in enumerate(scenarios):
            values = np.array([r.metrics[metric] for r in rows
                               if r.controller == c and r.scenario == s])
            if values.size:
                mean[i, j], spread[i, j] = np.mean(values), np.std(values)
    return controllers, scenarios, mean, spread


def rows_columns(rows: Sequence[TrialRow]) -> dict[str, list[Any]]:
    """The rows as columns: controller, scenario, trial, then each of `METRICS`.

    Parameters
    ----------
    rows : sequence of TrialRow

    Returns
    -------
    dict of str to list
    """
    columns: dict[str, list[Any]] = {"controller": [r.controller for r in rows],
                                     "scenario": [r.scenario for r in rows],
                                     "trial": [r.trial for r in rows]}
    for name in METRICS:
        columns[name] = [float(r.metrics[name]) for r in rows]
    return columns


def markdown_report(rows: Sequence[TrialRow]) -> str:
    """The suite's report: per scenario, each controller's mean (and spread over seeds) of the
    RMS image error, with its failures and time lost where any; the best in bold.

    Parameters
    ----------
    rows : sequence of TrialRow

    Returns
    -------
    str
    """
    controllers, scenarios, mean, spread = summary_table(rows)
    failed = summary_table(rows, "failed")[2]
    lost = summary_table(rows, "time_lost_s")[2]
    seeds = len({r.trial for r in rows})
    lines = [f"RMS image error |X_f - X| over each run's second half [px], mean +- spread over "
             f"{seeds} seeds; `F` marks failures (the share of trials that ended without the "
             "target tracked in view), `L` the mean time lost [s] where any.", "",
             "| scenario | " + " | ".join(controllers) + " |",
             "| --- |" + " --- |" * len(controllers)]
    for j, name in enumerate(scenarios):
        best = np.nanargmin(mean[:, j]) if np.any(np.isfinite(mean[:, j])) else -1
        cells = []
        for i in range(len(controllers)):
            cell = f"{mean[i, j]:.3g} +- {spread[i, j]:.2g}"
            if i == best:
                cell = f"**{cell}**"
            if failed[i, j] > 0:
                cell += f" F {failed[i, j]:.0%}"
            if lost[i, j] > 0:
                cell += f" L {lost[i, j]:.2g}"
            cells.append(cell)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"




def tuning_scenario() -> Scenario:
    """The scenario the controllers are tuned on, not in the suite: a target circling at 0.08
    m/s on a 1 m radius to the right, seen with `noisy`'s faults, by the suite's robot
    (`ROBOT_LIMITS`), for 60 s."""
    noisy = load_builtin("noisy")
    return _limited(dataclasses.replace(scenario_from_dict({
        "target": _CIRCLE | {"x": -0.2, "wheel_right": 0.06, "wheel_left": 0.10},
        "simulation": {"duration": 60.0, "seed": 5}}), sensing=noisy.sensing,
        estimator=noisy.estimator, name="tuning"))


Fronts = dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
"""Kind -> (every feasible candidate's two objectives, shape (n, 2); their Pareto front)."""


def tuned_fronts(kinds: Sequence[str], resolve: Callable[[str], Scenario],
                 progress: Callable[[int], None] | None = None
                 ) -> tuple[tuple[str, ...], Fronts]:
    """Each controller tuned by its shipped spec (`<kind>_tuning`, in process, the same
    budget for all): every feasible candidate's (error, effort) and their Pareto front. A
    controller without a spec (the learned one, trained apart) is its shipped gains' one point,
    scored as a candidate of `REFERENCE_SPEC` is.

    Parameters
    ----------
    kinds : sequence of str
        Controller kinds, each with a shipped spec.
    resolve : callable
        The specs' scenario names -> Scenario ("tuning": `tuning_scenario`).
    progress : callable, optional
        Called with the controllers done.

    Returns
    -------
    objectives : tuple of str
        The specs' two objectives (the same in every shipped spec).
    fronts : Fronts
    """
    import tempfile
    from pathlib import Path

    from tiltrack.experiments import tuning

    out: Fronts = {}
    objectives: set[tuple[str, ...]] = set()
    shipped = set(tuning.shipped_specs())
    with tempfile.TemporaryDirectory() as folder:
        for done, kind in enumerate(kinds, 1):
            if f"{kind}_tuning" not in shipped:  # (trained apart: its shipped gains' point)
                shared, points = _defaults_point(kind, resolve)
                objectives.add(shared)
                out[kind] = (points, tuning.pareto_front(points))
                if progress is not None:
                    progress(done)
                continue
            spec = tuning.load_spec(tuning.shipped_spec(f"{kind}_tuning"), resolve)
            objectives.add(spec.objectives)
            study = tuning.run_tuning(spec, Path(folder) / kind, in_process=True)
            table = tuning.trial_table(spec, study)
            feasible = np.array(table["feasible"], bool)
            points = np.column_stack([np.array(table[m], float)[feasible]
                                      for m in spec.objectives])
            out[kind] = (points, tuning.pareto_front(points))
            if progress is not None:
                progress(done)
    (shared,) = objectives  # the same two for every controller, or the fronts do not compare
    return shared, out


REFERENCE_SPEC = "tsai_song_tuning"
"""The shipped spec whose scenarios, seeds and objectives score a controller that has no spec of
its own (the learned one, trained apart: `tiltrack.experiments.learning`)."""


def _defaults_point(kind: str, resolve: Callable[[str], Scenario]
                    ) -> tuple[tuple[str, ...], NDArray[np.float64]]:
    """A controller's shipped gains scored as the tuner scores a candidate (`REFERENCE_SPEC`'s
    scenarios, seeds and objectives): the objectives, and one point, shape (1, 2), or (0, 2)
    where a trial fails."""
    from tiltrack.experiments import tuning
    from tiltrack.sim.layout import METRIC_COLUMNS

    spec = tuning.load_spec(tuning.shipped_spec(REFERENCE_SPEC), resolve)
    spec = dataclasses.replace(spec, kind=kind, gains=(), scenarios=tuple(
        dataclasses.replace(s, controller=dataclasses.replace(s.controller, kind=kind))
        for s in spec.scenarios))
    row = tuning.score(spec, [{}])[0]
    feasible = all(row[len(METRIC_COLUMNS) + k] <= 0 for k in range(len(spec.constraints)))
    point = np.array([[row[METRIC_COLUMNS.index(m)] for m in spec.objectives]])
    return spec.objectives, (point if feasible else point[:0])


def fronts_report(objectives: Sequence[str], fronts: Fronts) -> str:
    """The tuned fronts in words: each controller's range of error and effort, and where eq. 12
    ('tsai_song') dominates another's front, is dominated by it, or crosses it.

    Parameters
    ----------
    objectives : sequence of str
        The fronts' two objectives (error, effort).
    fronts : Fronts
        `tuned_fronts`' result.

    Returns
    -------
    str
        Markdown.
    """
    from tiltrack.experiments.tuning import compare_fronts

    error, effort = objectives
    lines = [f"Tuned by the shipped specs (the same budget each), the Pareto fronts of {error} "
             f"against {effort} on the tuning scenario, of the feasible candidates:", "",
             f"| controller | {error} | {effort} | eq. 12's front |", "| --- | --- | --- | --- |"]
    own = fronts.get("tsai_song")
    for kind, (_, front) in fronts.items():
        against = ("" if own is None or kind == "tsai_song"
                   else compare_fronts(own[1], front))
        lines.append(f"| {kind} | {front[:, 0].min():.3g}-{front[:, 0].max():.3g} | "
                     f"{front[:, 1].min():.4g}-{front[:, 1].max():.4g} | {against} |")
    return "\n".join(lines) + "\n"


def tuning_resolve(name: str, resolve: Callable[[str], Scenario]) -> Scenario:
    """A tuning spec's scenario: "tuning" is `tuning_scenario` (unless a file of that name is
    there), any other name `resolve`'s (a built-in or a file).

    Parameters
    ----------
    name : str
    resolve : callable
        Built-in name or file -> Scenario.

    Returns
    -------
    Scenario
    """
    from pathlib import Path

    return tuning_scenario() if name == "tuning" and not Path(name).is_file() else resolve(name)
