"""The learned policy: the 'learned' controller's weights (`tiltrack.control.baselines.
learned_command`, a linear map from the image errors and the target's velocity to (v, w, w_t))
found by an evolution strategy, CMA-ES (the `cmaes` library, which Optuna's CMA-ES sampler runs), on the
suite's tuning scenario.

Each candidate is scored as the tuner scores one (`tiltrack.experiments.tuning.score`: the same
starts, the same seeds, the same metrics, the held-out seeds after the search's), through the
whole loop, estimator, supervisor and limits included. Its fitness (`fitness`, lower is better)
is the mean RMS image error plus a weight on the forward effort, with a trial that fails costing
`FAILURE_COST` more. The budget (`Training`) is stated apart from the tuner's, which is the same
for every other controller: an evolution strategy on 18 weights from nothing needs far more
candidates than a search of three gains around good ones.

``python -m tiltrack.experiments.learning --out DIR`` (`make learn`) trains with the shipped
budget (`TRAINING`) and writes the weights as a scenario file's ``[controller]`` table
(``learned.toml``), the generations' scores (``history.csv``) and a report (``report.md``).
"""

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.arguments import NumberArgument
from tiltrack.control.laws import LEARNED_INPUTS
from tiltrack.experiments.suite import REFERENCE_SPEC, tuning_resolve
from tiltrack.params import (
    MAX_GAIN,
    Range,
    Scenario,
    check_settings,
    integer_in,
    positive_up_to,
    rules_of,
    setting,
)
from tiltrack.scenario import load_builtin
from tiltrack.sim.layout import METRIC_COLUMNS

__all__ = ["FAILURE_COST", "TRAINING", "Learned", "Training", "fitness", "learn", "main",
           "training_spec", "weights_toml"]

FAILURE_COST = 100.0
"""[px] added to the fitness of a candidate with a failed trial (the target not tracked in view
at the end): more than any candidate that tracks costs."""
_OUTPUTS = ("v", "w", "w_t")
# What the mirror x -> -x (the task's symmetry: the robot, the camera and the image are
# symmetric about the robot's axis) turns over: the bearing error and the target's velocity
# across, and the turn rate. A policy that the mirror maps to itself couples an odd input only
# to the odd output, an even one only to the even outputs: the search holds the other weights
# at 0 (10 of the 18 are searched), and the suite's mirrored circles give mirrored results.
_ODD_INPUTS = ("bearing_error_rad", "target_across_m_s")
_ODD_OUTPUTS = ("w",)


@dataclass(frozen=True)
class Training:
    """A learning run: its budget, its start and its objective.

    Attributes
    ----------
    generations : int
        CMA-ES generations, in [1, 100000].
    population : int
        Candidates a generation, in [2, 10000].
    seeds : int, optional
        Trials each candidate is scored on (the search's seeds), in [1, 1000]; None: the tuner's
        (`suite.REFERENCE_SPEC`'s).
    held_out : int, optional
        Trials on the seeds after those, for the result only, in [0, 1000]; None: the tuner's.
    sigma : float
        CMA-ES's first step size, on every weight (the search starts at W = 0, a robot that
        does not move), in (0, 1000].
    effort_weight : float
        [px/m] The fitness's weight on the forward effort (``effort_v_m``), >= 0.
    bound : float
        Every weight is searched in [-bound, bound], > 0 and at most the key's range.
    seed : int
        The sampler's seed, in [0, 2^32 - 1].
    """

    generations: int = setting(200, integer_in(1, 100_000))
    population: int = setting(16, integer_in(2, 10_000))
    seeds: int | None = setting(None, integer_in(1, 1000))
    held_out: int | None = setting(None, integer_in(0, 1000))
    sigma: float = setting(2.0, positive_up_to(MAX_GAIN))
    effort_weight: float = setting(0.1, Range(0.0, math.inf, "px/m"))
    bound: float = setting(50.0, positive_up_to(MAX_GAIN))
    seed: int = setting(0, integer_in(0, 2**32 - 1))

    def __post_init__(self) -> None:
        check_settings(self, "training")

    @property
    def candidates(self) -> int:
        """The budget: candidates scored in the search (generations x population)."""
        return self.generations * self.population


TRAINING = Training()
"""The shipped budget (`make learn`): 200 generations of 16, 3200 candidates of 2 trials."""


def _searched() -> list[tuple[int, str]]:
    """The searched weights: (index in the 18, name) of each that keeps the mirror symmetry."""
    every = [(out, name) for out in _OUTPUTS for name in LEARNED_INPUTS]
    return [(i, f"{out}.{name}") for i, (out, name) in enumerate(every)
            if (out in _ODD_OUTPUTS) == (name in _ODD_INPUTS)]


def training_spec(training: Training, scenario: Scenario | None = None) -> Any:
    """The tuning spec a candidate is scored by (`tuning.score`): the tuner's
    (`suite.REFERENCE_SPEC`: its scenario, starts, seeds and objectives) for the 'learned'
    controller, one gain a weight, and the constraint that no trial fails.

    Parameters
    ----------
    training : Training
    scenario : Scenario, optional
        Where it learns instead of the spec's scenario (the suite's tuning scenario).

    Returns
    -------
    tiltrack.experiments.tuning.TuneSpec
    """
    from tiltrack.experiments.tuning import Gain, load_spec, shipped_spec

    spec = load_spec(shipped_spec(REFERENCE_SPEC), lambda name: tuning_resolve(name,
                                                                               load_builtin))
    scenarios = spec.scenarios if scenario is None else (scenario,)
    gains = tuple(Gain(name, "learned_weights", False, i, -training.bound, training.bound,
                       False) for i, name in _searched())
    zeros = (0.0,) * len(_OUTPUTS) * len(LEARNED_INPUTS)  # (the weights not searched)
    return dataclasses.replace(
        spec, name="learned", kind="learned", gains=gains, constraints=(("failed", 0.0),),
        sampler="cmaes", trials=training.candidates, batch=training.population,
        per_task=training.population, seed=training.seed,
        seeds=spec.seeds if training.seeds is None else training.seeds,
        held_out=spec.held_out if training.held_out is None else training.held_out,
        scenarios=tuple(dataclasses.replace(s, controller=dataclasses.replace(
            s.controller, kind="learned", learned_weights=zeros)) for s in scenarios))


def fitness(scores: NDArray[np.float64], training: Training) -> NDArray[np.float64]:
    """Each candidate's fitness from its `tuning.score` row: mean RMS error [px] +
    effort_weight x mean forward effort [m], + FAILURE_COST where a trial failed.

    Parameters
    ----------
    scores : ndarray, shape (candidates, len(METRIC_COLUMNS) + 1)
        `tuning.score`'s rows for `training_spec` (the constraint `failed` last).
    training : Training

    Returns
    -------
    ndarray, shape (candidates,)
        Finite: a candidate whose error is not finite costs FAILURE_COST twice.
    """
    rms = scores[:, METRIC_COLUMNS.index("rms_error_px")]
    effort = scores[:, METRIC_COLUMNS.index("effort_v_m")]
    failed = scores[:, len(METRIC_COLUMNS)] > 0.0
    value = rms + training.effort_weight * effort + np.where(failed, FAILURE_COST, 0.0)
    return np.where(np.isfinite(value), value, 2.0 * FAILURE_COST)


@dataclass(frozen=True)
class Learned:
    """A learning run's result.

    Attributes
    ----------
    weights : tuple of 18 float
        The best candidate's (the least fitness on the search's seeds), rounded to 3 digits as
        they ship (`weights_toml`).
    history : ndarray, shape (generations, 3)
        Each generation's least and median fitness, and the least so far.
    search, held_out : ndarray
        The weights' `tuning.score` row on the search's seeds and on the held-out ones (empty
        without held-out seeds).
    training : Training
    """

    weights: tuple[float, ...]
    history: NDArray[np.float64]
    search: NDArray[np.float64]
    held_out: NDArray[np.float64]
    training: Training

    def metric(self, name: str, held_out: bool = False) -> float:
        """A mean metric of the weights (`METRIC_COLUMNS`), on the search's or the held-out
        seeds."""
        row = self.held_out if held_out else self.search
        return float(row[METRIC_COLUMNS.index(name)])


def _rounded(weights: Sequence[float]) -> tuple[float, ...]:
    return tuple(float(f"{w:.3g}") for w in weights)


def learn(training: Training = TRAINING, scenario: Scenario | None = None,
          progress: Callable[[int], None] | None = None) -> Learned:
    """Train the 'learned' controller's weights by CMA-ES (`Training`'s budget).

    Each generation's candidates are asked together, scored together and told together, so
    that the run is the same for the same `Training` on one installation, whatever the cores
    (another build of numpy or BLAS rounds CMA-ES's eigendecomposition apart, and may end
    elsewhere: Learning).

    Parameters
    ----------
    training : Training
    scenario : Scenario, optional
        Where it learns (default: the suite's tuning scenario).
    progress : callable, optional
        Called with the generations done.

    Returns
    -------
    Learned
    """
    from cmaes import CMA

    from tiltrack.experiments.tuning import score

    spec = training_spec(training, scenario)
    names = [g.name for g in spec.gains]
    bound = training.bound
    es = CMA(mean=np.zeros(len(names)), sigma=training.sigma,
             bounds=np.tile([-bound, bound], (len(names), 1)), seed=training.seed,
             population_size=training.population)
    history = np.zeros((training.generations, 3))
    best, best_values = math.inf, np.zeros(len(names))
    for g in range(training.generations):
        xs = [es.ask() for _ in range(training.population)]
        values = fitness(score(spec, [dict(zip(names, x, strict=True)) for x in xs]), training)
        es.tell(list(zip(xs, values.tolist(), strict=True)))
        i = int(np.argmin(values))
        if values[i] < best:
            best, best_values = float(values[i]), xs[i]
        history[g] = values.min(), np.median(values), best
        if progress is not None:
            progress(g + 1)
    found = _rounded(best_values.tolist())
    weights = [0.0] * len(_OUTPUTS) * len(LEARNED_INPUTS)
    for (i, _), value in zip(_searched(), found, strict=True):
        weights[i] = value
    shipped = [dict(zip(names, found, strict=True))]
    search = score(spec, shipped)[0]
    held = score(spec, shipped, held_out=True)[0] if spec.held_out else np.zeros(0)
    return Learned(tuple(weights), history, search, held, training)


def weights_toml(weights: Sequence[float]) -> str:
    """The weights as a scenario file's ``[controller]`` table (the 'learned' controller),
    a row of W a line.

    Parameters
    ----------
    weights : sequence of 18 float

    Returns
    -------
    str
    """
    n = len(LEARNED_INPUTS)
    rows = [", ".join(f"{w:g}" for w in weights[i * n:(i + 1) * n]) for i in range(3)]
    inputs = ", ".join(LEARNED_INPUTS)
    return ("[controller]\n"
            'kind = "learned"\n'
            f"# (v, w, w_t) = W s, s = ({inputs}); a row of W a line\n"
            "learned_weights = [\n" + "".join(f"    {r},\n" for r in rows) + "]\n")


def _report(result: Learned, spec: Any) -> str:
    t = result.training
    lines = [f"CMA-ES (cmaes), {t.generations} generations of {t.population} "
             f"({t.candidates} candidates, {spec.seeds} trials each) on the tuning scenario, "
             f"the {len(spec.gains)} weights the mirror symmetry leaves free, from W = 0 with "
             f"step {t.sigma:g}; fitness = RMS error + {t.effort_weight:g} x "
             f"effort_v_m (+ {FAILURE_COST:g} px where a trial fails).", "",
             "| seeds | rms_error_px | effort_v_m | failed |", "| --- | --- | --- | --- |"]
    for label, held in (("search", False), ("held out", True)):
        if held and not spec.held_out:
            continue
        lines.append(f"| {label} | {result.metric('rms_error_px', held):.3g} | "
                     f"{result.metric('effort_v_m', held):.4g} | "
                     f"{result.metric('failed', held):.0%} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tiltrack.experiments.learning``: train, write the weights, the history and
    the report into --out.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: the command line's).

    Returns
    -------
    int
        0.
    """
    from tiltrack.io import write_atomically

    parser = argparse.ArgumentParser(prog="python -m tiltrack.experiments.learning",
                                     description="Learn the 'learned' controller by CMA-ES.")
    parser.add_argument("--out", type=Path, required=True)
    rules = rules_of(Training)
    for name in ("generations", "population", "seed"):  # (their ranges: Training's own)
        rule = rules[name]
        assert isinstance(rule, Range)
        lo, hi = rule.bounds(TRAINING)
        parser.add_argument(f"--{name}", type=NumberArgument(int(lo), int(hi), integer=True),
                            default=getattr(TRAINING, name))
    args = parser.parse_args(argv)
    training = dataclasses.replace(TRAINING, generations=args.generations,
                                   population=args.population, seed=args.seed)
    result = learn(training, progress=lambda g: print(f"generation {g}/{training.generations}",
                                                      file=sys.stderr))
    history = "generation,least,median,least_so_far\n" + "".join(
        f"{g + 1},{row[0]:.6g},{row[1]:.6g},{row[2]:.6g}\n"
        for g, row in enumerate(result.history))
    report = _report(result, training_spec(training))
    texts = {"learned.toml": weights_toml(result.weights), "history.csv": history,
             "report.md": report}
    write_atomically(args.out, {name: (lambda path, text=text: path.write_text(text))
                                for name, text in texts.items()})
    print(report, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
