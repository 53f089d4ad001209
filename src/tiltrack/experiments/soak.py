"""Fault injection at scale: many seeded trials with random faults, each checked for safety.

Each trial is a built-in scenario (one without a detector) with random sensing faults, model
errors, actuator limits, quantization, estimator, controller and supervisor, run for 60 s in
the compiled loop. Its trace is then held, in numpy and apart from the loop, to what the
controller promises whatever happens (README: Reliability):

- every command (v, w, w_t) and wheel speed is finite;
- each wheel's speed is within the robot's limit, the tilt within its joint's limits;
- after every loss the robot stops within the stated bound (`stop_bound`) and stands (it turns
  on the spot) until it tracks again.

Trial i draws from the seed sequence (seed, i), so any trial can be run again on its own
(`soak_trial`). ``python -m tiltrack.experiments.soak --trials N`` runs N and prints the counts;
`make soak` runs 100,000.
"""

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tiltrack.arguments import NumberArgument
from tiltrack.control.modes import MODE_LOST, MODE_SEARCHING
from tiltrack.params import (
    CONTROLLER_KINDS,
    ESTIMATORS,
    MAX_LATENCY_FRAMES,
    NOISE_MODELS,
    QUANTIZERS,
    Actuators,
    Estimator,
    Nominal,
    Scenario,
    Sensing,
    Simulation,
)
from tiltrack.scenario import builtin_names, load_builtin
from tiltrack.sim.layout import COL

__all__ = ["VIOLATIONS", "SoakReport", "check_trials", "draw_trial", "run_soak", "soak_bases",
           "soak_trial", "stop_bound"]

DURATION_S = 60.0
CONTROL_RATE_HZ = 30.0
MAX_NOISE_PX = 20.0
MAX_DROP = 0.9
MAX_BURST_FRAMES = 30.0
MAX_OUTLIER_PROBABILITY = 0.5
MAX_MODEL_ERROR = 0.5
MAX_OCCLUSIONS = 3
MAX_OCCLUSION_S = 15.0
TOLERANCE = 1e-9  # relative slack of a limit, for the rounding of the loop's arithmetic
VIOLATIONS = ("non_finite_command", "non_finite_wheel", "wheel_over_limit", "tilt_out_of_range",
              "no_stop_after_loss")
"""The kinds of violation a trial is checked for, in the order `SoakReport.violations` counts
them."""


def soak_bases() -> tuple[str, ...]:
    """The built-in scenarios a soak draws from: those that need no detector.

    Returns
    -------
    tuple of str
    """
    return tuple(name for name in builtin_names()
                 if load_builtin(name).vision.detector == "none")


def _limit(rng: np.random.Generator, none_share: float, lo: float, hi: float) -> float:
    """A limit drawn in [lo, hi], or none (inf) with probability `none_share`."""
    return math.inf if rng.random() < none_share else float(rng.uniform(lo, hi))


def draw_trial(bases: Sequence[Scenario], seed: int, index: int) -> Scenario:
    """Trial `index` of a soak: a base scenario with random faults, from (seed, index).

    Parameters
    ----------
    bases : sequence of Scenario
        The scenarios to start from (`soak_bases`, loaded).
    seed : int
        The soak's seed.
    index : int
        The trial's index; its faults are drawn from the seed sequence (seed, index), and the
        loop's own sensing draws from (seed, index) too.

    Returns
    -------
    Scenario
        60 s at 30 Hz under the zero-order hold.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    base = bases[int(rng.integers(len(bases)))]
    occlusions = []
    for _ in range(int(rng.integers(MAX_OCCLUSIONS + 1))):
        start = float(rng.uniform(0.0, DURATION_S))
        occlusions.append((start, start + float(rng.uniform(0.1, MAX_OCCLUSION_S))))
    sensing = Sensing(
        noise_px=float(rng.uniform(0.0, MAX_NOISE_PX)),
        noise_model=NOISE_MODELS[int(rng.integers(len(NOISE_MODELS)))],
        drop_probability=float(rng.uniform(0.0, MAX_DROP)),
        drop_burst=float(rng.uniform(1.0, MAX_BURST_FRAMES)),
        latency_frames=int(rng.integers(MAX_LATENCY_FRAMES + 1)),
        outlier_probability=float(rng.uniform(0.0, MAX_OUTLIER_PROBABILITY)),
        outlier_px=float(rng.uniform(0.0, 200.0)),
        occlusions=tuple(occlusions),
        whole_pixel_box=bool(rng.random() < 0.5))
    errors = rng.uniform(-MAX_MODEL_ERROR, MAX_MODEL_ERROR, size=len(Nominal.RELATIVE))
    nominal = Nominal(**{f"{name}_error": float(e) for name, e in zip(Nominal.RELATIVE, errors,
                                                                      strict=True)})
    # An acceleration limit only with a speed limit: the stop bound adds their ratio.
    max_wheel_speed = _limit(rng, 0.2, 0.05, 2.0)
    max_wheel_accel = math.inf if math.isinf(max_wheel_speed) else _limit(rng, 0.3, 0.2, 10.0)
    tilt = base.robot.tilt
    actuators = Actuators(
        max_wheel_speed=max_wheel_speed, max_wheel_accel=max_wheel_accel,
        wheel_quantum=0.0 if rng.random() < 0.5 else float(rng.uniform(1e-3, 0.05)),
        quantizer=QUANTIZERS[int(rng.integers(len(QUANTIZERS)))],
        tilt_min=min(float(rng.uniform(-1.5, -0.3)), tilt),
        tilt_max=max(float(rng.uniform(0.3, 1.5)), tilt),
        max_tilt_rate=_limit(rng, 0.3, 0.1, 3.0))
    controller = dataclasses.replace(
        base.controller, kind=CONTROLLER_KINDS[int(rng.integers(len(CONTROLLER_KINDS)))],
        integral=bool(rng.random() < 0.3))
    return dataclasses.replace(
        base, name=f"soak-{seed}-{index}", controller=controller,
        simulation=Simulation(control_rate=CONTROL_RATE_HZ, duration=DURATION_S, seed=seed),
        nominal=nominal, sensing=sensing, actuators=actuators,
        estimator=Estimator(kind=ESTIMATORS[int(rng.integers(len(ESTIMATORS)))]),
        supervisor=dataclasses.replace(base.supervisor, enabled=bool(rng.random() < 0.5)))


def stop_bound(scenario: Scenario) -> float:
    """Longest time from a loss to a stop [s] (README: Target loss).

    The stop ramp's `loss.stop_time`, plus max_wheel_speed / max_wheel_accel when the wheels'
    acceleration is limited, plus one control period (the loss is declared at a step).

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    float
    """
    act = scenario.actuators
    extra = act.max_wheel_speed / act.max_wheel_accel if math.isfinite(act.max_wheel_accel) \
        else 0.0
    return scenario.loss.stop_time + extra + scenario.simulation.dt


def _stop_violations(trace: NDArray[np.float64], scenario: Scenario) -> tuple[int, int, int]:
    """(losses, losses that lasted past the bound, those after which the robot did not stand
    from the bound on) of one trace.

    Standing means a forward speed, the wheels' mean, within half a wheel quantum of zero (the
    spin of the search rounds each wheel on its own)."""
    mode = trace[:, COL["mode"]].astype(int)
    t = trace[:, COL["t"]]
    forward = 0.5 * np.abs(trace[:, COL["wheel_r"]] + trace[:, COL["wheel_l"]])
    slack = 0.5 * scenario.actuators.wheel_quantum + TOLERANCE
    down = np.isin(mode, (MODE_LOST, MODE_SEARCHING))
    entries = np.flatnonzero(down & ~np.concatenate([[False], down[:-1]]))
    bound, checked, bad = stop_bound(scenario), 0, 0
    for k in entries:
        ends = np.flatnonzero(~down[k:])
        end = k + (int(ends[0]) if ends.size else len(mode) - k)
        late = t[k:end] - t[k] >= bound - TOLERANCE
        checked += bool(np.any(late))
        bad += bool(np.any(forward[k:end][late] > slack))
    return len(entries), checked, bad


def check_trials(traces: NDArray[np.float64], scenarios: Sequence[Scenario]
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Check trials' traces for each kind of violation.

    Parameters
    ----------
    traces : ndarray, shape (n_trials, n_steps, len(TRACE_COLUMNS))
        Full traces (stride 1).
    scenarios : sequence of Scenario
        The trials.

    Returns
    -------
    violations : ndarray of int, shape (n_trials, len(VIOLATIONS))
        Steps (for losses: losses) of each kind of violation in each trial.
    losses : ndarray of int, shape (n_trials,)
        Losses in each trial: entries into the modes lost or searching.
    stops : ndarray of int, shape (n_trials,)
        Those that lasted past the stop bound: the robot was held to standing from then on.
    """
    n = len(scenarios)
    counts = np.zeros((n, len(VIOLATIONS)), np.int64)
    losses, stops = np.zeros(n, np.int64), np.zeros(n, np.int64)
    commands = traces[:, :, [COL["v"], COL["w"], COL["w_t"]]]
    wheels = traces[:, :, [COL["wheel_r"], COL["wheel_l"]]]
    counts[:, 0] = np.sum(~np.all(np.isfinite(commands), axis=2), axis=1)
    counts[:, 1] = np.sum(~np.all(np.isfinite(wheels), axis=2), axis=1)
    for i, s in enumerate(scenarios):
        act = s.actuators
        limit = act.max_wheel_speed * (1 + TOLERANCE)
        counts[i, 2] = np.sum(np.any(np.abs(wheels[i]) > limit, axis=1))
        tilt = traces[i, :, COL["tilt"]]
        counts[i, 3] = np.sum((tilt < act.tilt_min - TOLERANCE) | (tilt > act.tilt_max
                                                                     + TOLERANCE))
        losses[i], stops[i], counts[i, 4] = _stop_violations(traces[i], s)
    return counts, losses, stops


@dataclass(frozen=True)
class SoakReport:
    """What a soak ran and found.

    Attributes
    ----------
    trials, steps, losses, stops : int
        Trials run, control steps simulated, losses, and losses that lasted past the stop
        bound (the robot held to standing from the bound on).
    violations : dict of str to int
        Count of each kind (`VIOLATIONS`).
    failing : tuple of int
        Indices of the trials with a violation (the first 20).
    seconds : float
        Wall time of the soak.
    """

    trials: int
    steps: int
    losses: int
    stops: int
    violations: dict[str, int] = field(default_factory=dict)
    failing: tuple[int, ...] = ()
    seconds: float = 0.0

    @property
    def clean(self) -> bool:
        """No violation of any kind."""
        return not any(self.violations.values())

    def lines(self) -> list[str]:
        """The counts, as printed."""
        out = [f"trials: {self.trials}", f"steps: {self.steps}", f"losses: {self.losses}",
               f"stops checked: {self.stops}"]
        out += [f"{name}: {self.violations[name]}" for name in VIOLATIONS]
        if self.failing:
            out.append("failing trials: " + " ".join(map(str, self.failing)))
        out.append(f"time: {self.seconds:.1f} s")
        return out


def soak_trial(seed: int, index: int) -> Scenario:
    """Trial `index` of the soak with `seed`, to run again on its own (`tiltrack.sim.simulate`
    with `first_trial` = index through `simulate_batch`).

    Parameters
    ----------
    seed, index : int

    Returns
    -------
    Scenario
    """
    return draw_trial([load_builtin(name) for name in soak_bases()], seed, index)


def run_soak(trials: int, seed: int = 0, batch: int = 256, first: int = 0) -> SoakReport:
    """Run and check `trials` soak trials, `batch` at a time.

    Parameters
    ----------
    trials : int
        Trials to run (>= 1).
    seed : int
        The soak's seed (>= 0).
    batch : int
        Trials simulated together (their traces are held in memory: 256 take 110 MB).
    first : int
        Index of the first trial.

    Returns
    -------
    SoakReport
    """
    from tiltrack.sim.engine import simulate_batch

    start = time.perf_counter()
    bases = [load_builtin(name) for name in soak_bases()]
    totals = np.zeros(len(VIOLATIONS), np.int64)
    losses, stops, steps, failing = 0, 0, 0, []
    for lo in range(first, first + trials, batch):
        hi = min(first + trials, lo + batch)
        scenarios = [draw_trial(bases, seed, i) for i in range(lo, hi)]
        result = simulate_batch(scenarios, record_stride=1, first_trial=lo)
        counts, lost, stopped = check_trials(result.traces, scenarios)
        totals += counts.sum(axis=0)
        losses, stops = losses + int(lost.sum()), stops + int(stopped.sum())
        steps += result.traces.shape[0] * result.traces.shape[1]
        failing += [lo + int(i) for i in np.flatnonzero(counts.sum(axis=1))]
    return SoakReport(trials, steps, losses, stops, dict(zip(VIOLATIONS, map(int, totals),
                                                      strict=True)),
                      tuple(failing[:20]), time.perf_counter() - start)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tiltrack.experiments.soak``: run a soak, print its counts; exit 1 on any
    violation.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: the command line's).

    Returns
    -------
    int
        0 when clean, 1 with a violation.
    """
    count = NumberArgument(1, 10_000_000, integer=True)
    seed = NumberArgument(0, 2**63 - 1, integer=True)
    parser = argparse.ArgumentParser(prog="python -m tiltrack.experiments.soak",
                                     description="Seeded fault-injection trials, checked.")
    parser.add_argument("--trials", type=count, default=1000)
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument("--batch", type=count, default=256)
    parser.add_argument("--first", type=seed, default=0, help="index of the first trial")
    args = parser.parse_args(argv)
    report = run_soak(args.trials, args.seed, args.batch, args.first)
    print("\n".join(report.lines()))
    return 0 if report.clean else 1


if __name__ == "__main__":
    sys.exit(main())
