"""Automatic tuning: a controller's gains searched by Optuna, each candidate scored through the
compiled batch loop (metrics only) on seeded trials of one or more scenarios, in process or on
Dask, in a study that survives a crash and resumes.

A spec (TOML, `load_spec`)::

    name = "tsai_song_tuning"        # the study's name
    controller = "tsai_song"         # a kind of tiltrack.controllers
    scenarios = ["tuning"]           # built-in names, scenario files, or "tuning" (the suite's)
    seeds = 2                        # seeded trials of each scenario a candidate is scored on
    held_out = 4                     # seeds after those, scored for the best only
    start_spread = [0.1, 0.1]        # each trial's robot start drawn within +-0.1 m, +-0.1 rad
    start_seed = 11                  # of the scenario's (as the suite draws them); default none
    objectives = ["rms_error_px"]    # one or two metrics (tiltrack.sim.layout), minimised
    sampler = "tpe"                  # 'tpe', 'cmaes', 'nsga2' or 'random'
    trials = 64                      # the budget: candidates scored
    batch = 8                        # candidates asked for, then told, together
    per_task = 4                     # candidates in one Dask task
    seed = 0                         # the sampler's

    [gains.rho]                      # a parameter (its name): the controller's key `key`
    key = "rho"                      # (default: the parameter's name)
    scale = true                     # a factor on the default (every channel), else the value
    channel = 1                      # one channel (0-2; 0-17 of learned_weights) only; default: every channel
    low = 0.25
    high = 4.0
    log = true

    [constraints]                    # metric = its largest allowed mean over the trials
    failed = 0.0
    max_wheel_speed = 0.5

A candidate's score on a metric is its mean over every scenario's seeded trials; a candidate
with a trial that breaks a constraint is infeasible (Optuna's constraints: samplers prefer the
feasible). Trial i of a scenario draws its faults from (the scenario's seed, i) and its start
as the i-th draw of `random_trials` (start_seed): every candidate meets the same faults and
starts, and the held-out seeds are trials ``seeds`` onwards.

Determinism and resuming: the study lives in Optuna's journal file (`study.log`); each batch's
sampler is seeded with (seed, the batch's index), so the candidates of a batch are a function
of the study before it, and a run stopped after any batch, or killed inside one (its asked
candidates are scored again from their stored parameters), resumes to the same trials as one
run straight through; a larger budget goes on from the same first trials, and another spec
is refused.
"""

import dataclasses
import hashlib
import itertools
import math
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.controllers import CONTROLLERS
from tiltrack.experiments.cluster import dask_client
from tiltrack.files import read_toml, shipped_names, spec_file
from tiltrack.params import Controller, ParameterError, Scenario
from tiltrack.sim.layout import METRIC_COLUMNS

__all__ = ["SAMPLERS", "Gain", "TuneSpec", "best_scenario", "candidate_scenario",
           "compare_fronts", "default_values", "fingerprint", "importances", "load_spec",
           "pareto_front", "run_tuning", "score", "shipped_spec", "shipped_specs",
           "spec_from_dict", "trial_table"]

SAMPLERS = ("tpe", "cmaes", "nsga2", "random")
"""Optuna's samplers a spec may name."""

_KEYS = {"name", "controller", "scenarios", "seeds", "held_out", "objectives", "sampler",
         "trials", "batch", "per_task", "seed", "gains", "constraints", "start_spread",
         "start_seed"}
_GAIN_KEYS = {"key", "scale", "channel", "low", "high", "log"}


@dataclass(frozen=True)
class Gain:
    """One searched parameter: a ``[controller]`` key, all its channels or one, as a value or
    as a factor on the default."""

    name: str
    key: str
    scale: bool
    channel: int | None
    low: float
    high: float
    log: bool


@dataclass(frozen=True)
class TuneSpec:
    """A tuning study: what is searched, on what, for what, with which budget."""

    name: str
    kind: str
    scenarios: tuple[Scenario, ...]
    seeds: int
    held_out: int
    objectives: tuple[str, ...]
    gains: tuple[Gain, ...]
    constraints: tuple[tuple[str, float], ...]
    sampler: str
    trials: int
    batch: int
    per_task: int
    seed: int
    start_spread: tuple[float, float] = (0.0, 0.0)
    start_seed: int = 0


def _bad(name: str, allowed: str, value: object) -> ParameterError:
    return ParameterError(f"tune.{name}: must be {allowed} (got {value!r})")


def _count(data: Mapping[str, Any], name: str, default: int, lo: int, hi: int) -> int:
    value = data.get(name, default)
    if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
        raise _bad(name, f"an integer in [{lo}, {hi}]", value)
    return value


def _number(name: str, value: object) -> float:
    if not (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value)):
        raise _bad(name, "a finite number", value)
    return float(value)


def _gain(kind: str, name: str, table: object, scenarios: Sequence[Scenario]) -> Gain:
    where = f"gains.{name}"
    if not isinstance(table, dict):
        raise _bad(where, "a table (key, scale, channel, low, high, log)", table)
    unknown = sorted(set(table) - _GAIN_KEYS)
    if unknown:
        raise _bad(f"{where}.{unknown[0]}", f"one of {', '.join(sorted(_GAIN_KEYS))}",
                   unknown[0])
    key = table.get("key", name)
    gains = CONTROLLERS[kind].gains
    if key not in gains:
        raise _bad(f"{where}.key", f"a gain of '{kind}' ({', '.join(gains)})", key)
    channel = table.get("channel")
    size = len(getattr(scenarios[0].controller, key))
    if channel is not None and (not isinstance(channel, int) or isinstance(channel, bool)
                                or not 0 <= channel < size):
        raise _bad(f"{where}.channel", f"an integer in [0, {size - 1}]", channel)
    low, high = (_number(f"{where}.{end}", table.get(end)) for end in ("low", "high"))
    log = table.get("log", False)
    if not isinstance(log, bool) or not isinstance(table.get("scale", False), bool):
        raise _bad(f"{where}.log", "true or false", log)
    if not low < high or (log and low <= 0.0):
        raise _bad(f"{where}.low", f"below high ({high:g}), and above 0 on a log scale", low)
    gain = Gain(name, key, bool(table.get("scale", False)), channel, low, high, log)
    # Both ends within the key's validated range, in every scenario, before any work.
    for end, scenario in itertools.product((low, high), scenarios):
        try:
            _controller_with(scenario.controller, (gain,), {name: end})
        except ParameterError as exc:
            raise _bad(f"{where}.{'low' if end == low else 'high'}",
                       f"within controller.{key}'s range ({exc})", end) from None
    return gain


def _controller_with(base: Controller, gains: Sequence[Gain], values: Mapping[str, float]
                     ) -> Controller:
    """`base` with each gain's value applied (in the spec's order: a channel after the
    whole key), checked as a scenario's controller is."""
    changes: dict[str, list[float]] = {}
    for gain in gains:
        current = changes.get(gain.key, list(getattr(base, gain.key)))
        default = getattr(base, gain.key)
        channels = range(len(default)) if gain.channel is None else (gain.channel,)
        for c in channels:
            current[c] = values[gain.name] * default[c] if gain.scale else values[gain.name]
        changes[gain.key] = current
    whole: dict[str, Any] = {k: tuple(v) for k, v in changes.items()}
    return dataclasses.replace(base, **whole)


def spec_from_dict(data: Mapping[str, Any], resolve: Callable[[str], Scenario]) -> TuneSpec:
    """A tuning spec from its TOML table, checked whole before any work.

    Parameters
    ----------
    data : mapping
        The spec's table.
    resolve : callable
        A scenario name or file -> Scenario ("tuning" is the suite's tuning scenario).

    Returns
    -------
    TuneSpec

    Raises
    ------
    ParameterError
        One line naming the key: an unknown key or metric, a gain the controller does not
        have, a range beyond the gain's validated one, an empty budget.
    """
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _bad(unknown[0], f"one of {', '.join(sorted(_KEYS))}", unknown[0])
    kind = data.get("controller")
    if kind not in CONTROLLERS:
        raise _bad("controller", f"one of {', '.join(CONTROLLERS)}", kind)
    names = data.get("scenarios")
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise _bad("scenarios", "a non-empty list of scenario names or files", names)
    resolved = [resolve(n) for n in names]
    scenarios = tuple(dataclasses.replace(s, controller=dataclasses.replace(s.controller,
                                                                            kind=kind))
                      for s in resolved)
    objectives = data.get("objectives", ["rms_error_px"])
    if not (isinstance(objectives, list) and 1 <= len(objectives) <= 2):
        raise _bad("objectives", "a list of one or two metrics", objectives)
    for metric in objectives:
        if metric not in METRIC_COLUMNS:
            raise _bad("objectives", f"metrics of {', '.join(METRIC_COLUMNS)}", metric)
    tables = data.get("gains")
    if not (isinstance(tables, dict) and tables):
        raise _bad("gains", "one or more [gains.NAME] tables", tables)
    gains = tuple(_gain(kind, name, table, scenarios) for name, table in tables.items())
    constraints = data.get("constraints", {})
    if not isinstance(constraints, dict):
        raise _bad("constraints", "a table of metric = largest mean", constraints)
    for metric, bound in constraints.items():
        if metric not in METRIC_COLUMNS:
            raise _bad("constraints", f"metrics of {', '.join(METRIC_COLUMNS)}", metric)
        _number(f"constraints.{metric}", bound)
    sampler = data.get("sampler", "tpe")
    if sampler not in SAMPLERS:
        raise _bad("sampler", f"one of {', '.join(SAMPLERS)}", sampler)
    if sampler == "cmaes" and (len(objectives) > 1 or len(gains) < 2):
        raise _bad("sampler", "tpe, nsga2 or random for two objectives or one gain "
                   "(CMA-ES searches two or more gains for one objective)", sampler)
    spread = data.get("start_spread", [0.0, 0.0])
    if not (isinstance(spread, list) and len(spread) == 2
            and all(_number("start_spread", v) >= 0.0 for v in spread)):
        raise _bad("start_spread", "[position m, heading rad], each >= 0", spread)
    name = data.get("name", f"{kind}_tuning")
    if not (isinstance(name, str) and name.replace("_", "").replace("-", "").isalnum()):
        raise _bad("name", "letters, digits, - and _", name)
    return TuneSpec(name, kind, scenarios, _count(data, "seeds", 2, 1, 1000),
                    _count(data, "held_out", 4, 0, 1000), tuple(objectives), gains,
                    tuple((m, float(b)) for m, b in constraints.items()), sampler,
                    _count(data, "trials", 64, 1, 100_000), _count(data, "batch", 8, 1, 1000),
                    _count(data, "per_task", 4, 1, 1000), _count(data, "seed", 0, 0, 2**32 - 1),
                    (float(spread[0]), float(spread[1])),
                    _count(data, "start_seed", 0, 0, 2**63 - 1))


def load_spec(path: str | Path, resolve: Callable[[str], Scenario]) -> TuneSpec:
    """Read and check a tuning spec file (`spec_from_dict`).

    Parameters
    ----------
    path : str or Path
        The TOML file.
    resolve : callable
        A scenario name or file -> Scenario.

    Returns
    -------
    TuneSpec
    """
    return spec_from_dict(read_toml(Path(path), "tuning spec"), resolve)


def shipped_specs() -> list[str]:
    """The names of the specs that ship with the project (`tiltrack tune NAME`).

    Returns
    -------
    list of str
    """
    return shipped_names(_SHIPPED)


def shipped_spec(name: str) -> Path:
    """A spec's file: a file as given (`tiltrack.files.spec_file`), else a shipped spec's,
    else a one-line error naming the shipped ones.

    Parameters
    ----------
    name : str
        A spec file, or one of `shipped_specs`.

    Returns
    -------
    Path
    """
    return spec_file(name, _SHIPPED, "tune")


_SHIPPED = Path(__file__).resolve().parent.parent / "tunings"


def candidate_scenario(spec: TuneSpec, scenario: Scenario, values: Mapping[str, float]
                       ) -> Scenario:
    """A scenario with a candidate's gains in its controller.

    Parameters
    ----------
    spec : TuneSpec
    scenario : Scenario
        One of the spec's.
    values : mapping
        A value for every gain of the spec, by name.

    Returns
    -------
    Scenario
    """
    return dataclasses.replace(scenario, controller=_controller_with(scenario.controller,
                                                                     spec.gains, values))


def score(spec: TuneSpec, candidates: Sequence[Mapping[str, float]], held_out: bool = False
          ) -> NDArray[np.float64]:
    """Each candidate's metrics, the mean over every scenario's seeded trials, and whether any
    trial broke a constraint.

    Parameters
    ----------
    spec : TuneSpec
    candidates : sequence of mapping
        Each a value for every gain of the spec, by name.
    held_out : bool
        Score on the held-out seeds (trials ``seeds`` to ``seeds + held_out - 1``) instead of
        the search's (trials 0 to ``seeds - 1``).

    Returns
    -------
    ndarray, shape (candidates, len(METRIC_COLUMNS) + len(spec.constraints))
        The mean of each metric (`METRIC_COLUMNS`), then each constraint's worst excess over
        its bound among the trials (<= 0: met).
    """
    from tiltrack.sim.batch import random_trials
    from tiltrack.sim.engine import simulate_batch

    first, count = (spec.seeds, spec.held_out) if held_out else (0, spec.seeds)
    out = np.zeros((len(candidates), len(METRIC_COLUMNS) + len(spec.constraints)))
    for c, values in enumerate(candidates):
        rows = []
        for scenario in spec.scenarios:
            candidate = candidate_scenario(spec, scenario, values)
            # Every candidate meets the same starts (drawn from the seed, not the gains).
            trials = (random_trials(candidate, first + count, spec.start_seed,
                                    *spec.start_spread)[first:] if any(spec.start_spread)
                      else [candidate] * count)
            batch = simulate_batch(trials, record_stride=None, first_trial=first)
            rows.append(np.stack([batch.summary_column(m) for m in METRIC_COLUMNS], axis=1))
        metrics = np.concatenate(rows)
        out[c, :len(METRIC_COLUMNS)] = metrics.mean(axis=0)
        for k, (metric, bound) in enumerate(spec.constraints):
            out[c, len(METRIC_COLUMNS) + k] = np.max(metrics[:, METRIC_COLUMNS.index(metric)]) - bound
    return out


def fingerprint(spec: TuneSpec) -> str:
    """A short hash of everything that sets the study's trials (a resume checks it), the
    budget left out: a larger one goes on from the same first trials.

    Parameters
    ----------
    spec : TuneSpec

    Returns
    -------
    str
        16 hex digits.
    """
    return hashlib.sha256(repr(dataclasses.replace(spec, trials=0)).encode()).hexdigest()[:16]


def _sampler(spec: TuneSpec, batch_index: int) -> Any:
    import optuna

    # (The constraints are each trial's own, `Trial.set_constraint`: the samplers read them.)
    seed = int(np.random.SeedSequence([spec.seed, batch_index]).generate_state(1)[0])
    if spec.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, spec.trials))
    if spec.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(2, spec.batch))
    if spec.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed)
    return optuna.samplers.RandomSampler(seed=seed)


def _study(spec: TuneSpec, storage: Any, batch_index: int) -> Any:
    import optuna

    return optuna.create_study(study_name=spec.name, storage=storage,
                               sampler=_sampler(spec, batch_index), load_if_exists=True,
                               directions=["minimize"] * len(spec.objectives))


def _suggest(spec: TuneSpec, trial: Any) -> dict[str, float]:
    return {g.name: float(trial.suggest_float(g.name, g.low, g.high, log=g.log))
            for g in spec.gains}


class _Scoring:
    """Chunks of candidates scored as they are asked: here (no client) when the results are
    wanted, or each chunk sent to a Dask task as soon as it is full, so that the workers score
    while the sampler asks for the rest of the batch."""

    def __init__(self, spec: TuneSpec, client: Any) -> None:
        self.spec, self.client = spec, client
        self.pending: list[dict[str, float]] = []
        self.chunks: list[Any] = []

    def add(self, values: dict[str, float]) -> None:
        self.pending.append(values)
        if len(self.pending) == self.spec.per_task:
            self._send()

    def _send(self) -> None:
        chunk, self.pending = self.pending, []
        self.chunks.append(chunk if self.client is None
                           else self.client.submit(score, self.spec, chunk, pure=False))

    def results(self) -> NDArray[np.float64]:
        """Every candidate's `score` row, in the order they were added."""
        if self.pending:
            self._send()
        rows = [score(self.spec, c) if self.client is None else c.result() for c in self.chunks]
        self.chunks = []
        return np.concatenate(rows)


def run_tuning(spec: TuneSpec, out: Path, scheduler: str | None = None,
               workers: int | None = None, in_process: bool = False,
               progress: Callable[[int], None] | None = None,
               stop_after: int | None = None, start_here: bool = True) -> Any:
    """Run the study's batches not yet told, in `out/study.log`, and return the study.

    Parameters
    ----------
    spec : TuneSpec
    out : Path
        The study's folder: its journal `study.log` (created, or resumed).
    scheduler : str, optional
        A running Dask scheduler's address; by default a `LocalCluster` of `workers`
        processes on loopback.
    workers : int, optional
    in_process : bool
        Score here, without Dask.
    progress : callable, optional
        Called with the candidates scored so far.
    stop_after : int, optional
        Stop after this many batches (a test's interrupted run).
    start_here : bool
        On Dask, score the batches here while the cluster starts and its workers load the
        kernels (a few seconds, which a short study would otherwise spend waiting), and on the
        workers once they are ready; False waits for them. The trials are the same either way.

    Returns
    -------
    optuna.Study
    """
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    out.mkdir(parents=True, exist_ok=True)
    storage = JournalStorage(JournalFileBackend(str(out / "study.log")))
    stamp = fingerprint(spec)
    with _optuna_quiet():
        study = _study(spec, storage, 0)
        known = study.user_attrs.get("spec")
        if known is None:
            study.set_user_attr("spec", stamp)
        elif known != stamp:
            raise ParameterError(f"tune: {out / 'study.log'} holds the study of another spec; "
                                 "give another --out or remove it")
        if in_process:
            return _batches(spec, storage, study, lambda: None, progress, stop_after)
        with _Workers(spec, scheduler, workers) as cluster:
            if not start_here:
                cluster.wait()
            return _batches(spec, storage, study, cluster.client, progress, stop_after)


class _Workers:
    """A Dask client opened, its workers' kernels loaded, and closed, in a thread of its own
    (a client is closed in the context it was opened in): `client()` is None until it is
    ready (the batches are scored here till then), and a failure to reach the cluster is
    raised at the next call."""

    def __init__(self, spec: TuneSpec, scheduler: str | None, workers: int | None) -> None:
        import threading

        self._spec, self._scheduler, self._workers = spec, scheduler, workers
        self._ready, self._done = threading.Event(), threading.Event()
        self._client: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._hold, name="tune-dask", daemon=True)

    def _hold(self) -> None:
        try:
            with dask_client(self._scheduler, self._workers) as client:
                # Any candidate will do: the first call on a worker loads the compiled loop.
                client.run(score, self._spec, [{g.name: g.low for g in self._spec.gains}])
                self._client = client
                self._ready.set()
                self._done.wait()
        except BaseException as exc:  # raised in the caller's thread, at its next look
            self._error = exc
        finally:
            self._ready.set()

    def __enter__(self) -> "_Workers":
        self._thread.start()
        return self

    def __exit__(self, kind: object, *exc: object) -> None:
        self._done.set()
        self._thread.join()  # (a cluster that started is closed whatever happened)
        if kind is None:  # a cluster asked for and not reached is an error, the study done or not
            self.client()

    def wait(self) -> None:
        """Block until the workers are ready."""
        self._ready.wait()
        self.client()

    def client(self) -> Any:
        """The ready client, or None while it starts."""
        if self._error is not None:
            raise self._error
        return self._client if self._ready.is_set() else None


@contextmanager
def _optuna_quiet() -> Iterator[None]:
    """Optuna's log held to warnings while a study runs (else a line a study and a trial),
    and given back as it was."""
    import optuna

    said = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(said)


def _batches(spec: TuneSpec, storage: Any, study: Any, client: Callable[[], Any],
             progress: Callable[[int], None] | None, stop_after: int | None) -> Any:
    """Ask, score and tell batch after batch until the budget is spent (or `stop_after`);
    each batch is scored on `client()`, or here while that is None."""
    import optuna

    batches = 0
    while True:
        trials = study.get_trials(deepcopy=False)
        study = _study(spec, storage, len(trials) // spec.batch)
        done = len(_completed(study))
        if progress is not None:
            progress(done)
        if done == len(trials) >= spec.trials:  # the budget spent, and none left unscored
            return study
        if stop_after is not None and batches >= stop_after:
            return study
        # A batch killed after its asks: its candidates again, from their stored values.
        # (Optuna gives a stored trial's handle by its id, which only the frozen trial has.)
        asked = [(optuna.trial.Trial(study, t._trial_id),
                  {k: float(v) for k, v in t.params.items()})
                 for t in trials if t.state == optuna.trial.TrialState.RUNNING]
        scoring = _Scoring(spec, client())
        for _, values in asked:
            scoring.add(values)
        if not asked:
            for _ in range(min(spec.batch, spec.trials - len(trials))):
                trial = study.ask()
                asked.append((trial, _suggest(spec, trial)))
                scoring.add(asked[-1][1])
        scores = scoring.results()
        for (trial, _), row in zip(asked, scores, strict=True):
            excess = row[len(METRIC_COLUMNS):]
            # One attribute for them all: each is a write to the journal.
            trial.set_user_attr("metrics", dict(zip(METRIC_COLUMNS, map(float, row),
                                                    strict=False))
                                | {"excess": float(np.max(excess)) if len(excess) else -1.0})
            for (metric, _), value in zip(spec.constraints, excess, strict=True):
                trial.set_constraint(metric, float(value))
            # A metric with no value (no step with the target in view to average) is the
            # worst: Optuna takes inf, not NaN.
            told = [float(row[METRIC_COLUMNS.index(m)]) for m in spec.objectives]
            study.tell(trial, [math.inf if math.isnan(v) else v for v in told])
        batches += 1


def trial_table(spec: TuneSpec, study: Any) -> dict[str, list[Any]]:
    """The study's trials as columns: number, each gain, each metric's mean, the constraints'
    worst excess, and whether it is feasible and on the Pareto front (or the best).

    Parameters
    ----------
    spec : TuneSpec
    study : optuna.Study
        `run_tuning`'s.

    Returns
    -------
    dict of str to list
        One entry a completed candidate in each column.
    """
    trials = _completed(study)
    best = {t.number for t in _best_trials(spec, study)}
    columns: dict[str, list[Any]] = {"trial": [t.number for t in trials]}
    for gain in spec.gains:
        columns[gain.name] = [t.params[gain.name] for t in trials]
    for metric in METRIC_COLUMNS:
        columns[metric] = [t.user_attrs["metrics"][metric] for t in trials]
    columns["constraint_excess"] = [t.user_attrs["metrics"]["excess"] for t in trials]
    columns["feasible"] = [int(t.user_attrs["metrics"]["excess"] <= 0.0) for t in trials]
    columns["best"] = [int(t.number in best) for t in trials]
    return columns


def _dominated(point: NDArray[np.float64], by: NDArray[np.float64]) -> bool:
    """Whether a row of `by` is no worse than `point` in every objective and better in one."""
    return bool(np.any(np.all(by <= point, axis=1) & np.any(by < point, axis=1)))


def _completed(study: Any) -> list[Any]:
    """The study's scored trials (a killed batch's asked ones are not)."""
    import optuna

    return list(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


def _best_trials(spec: TuneSpec, study: Any) -> list[Any]:
    """The feasible trials on the Pareto front (one objective: the best feasible one)."""
    feasible = [t for t in _completed(study) if t.user_attrs["metrics"]["excess"] <= 0.0]
    if not feasible:
        return []
    values = np.array([t.values for t in feasible])
    front = [t for t, v in zip(feasible, values, strict=True) if not _dominated(v, values)]
    return sorted(front, key=lambda t: (tuple(t.values), t.number))


def best_scenario(spec: TuneSpec, study: Any) -> tuple[Scenario, dict[str, float]] | None:
    """The best feasible candidate (the first objective's best on the front) as its first
    scenario with the tuned gains, and its values; None when no candidate was feasible.

    Parameters
    ----------
    spec : TuneSpec
    study : optuna.Study

    Returns
    -------
    tuple of (Scenario, dict) or None
    """
    front = _best_trials(spec, study)
    if not front:
        return None
    values = {k: float(v) for k, v in front[0].params.items()}
    return candidate_scenario(spec, spec.scenarios[0], values), values


def default_values(spec: TuneSpec) -> dict[str, float] | None:
    """The candidate that is the controller's default gains (a factor 1, or the default's
    value), or None where a gain over every channel has no one default value.

    Parameters
    ----------
    spec : TuneSpec

    Returns
    -------
    dict or None
    """
    ctl = spec.scenarios[0].controller
    values: dict[str, float] = {}
    for gain in spec.gains:
        default = getattr(ctl, gain.key)
        channels = {default[c] for c in (range(3) if gain.channel is None else (gain.channel,))}
        if gain.scale:
            values[gain.name] = 1.0
        elif len(channels) == 1:
            values[gain.name] = float(channels.pop())
        else:
            return None
        if not gain.low <= values[gain.name] <= gain.high:
            return None
    return values


def importances(spec: TuneSpec, study: Any) -> dict[str, dict[str, float]]:
    """Optuna's parameter importances for each objective (PED-ANOVA, which needs no
    scikit-learn), over the candidates scored; empty where fewer than two were.

    Parameters
    ----------
    spec : TuneSpec
    study : optuna.Study

    Returns
    -------
    dict
        Objective -> gain -> importance (summing to 1).
    """
    import optuna

    if len(_completed(study)) < 2:
        return {}

    def objective(k: int) -> Callable[[Any], float]:
        return lambda trial: float(trial.values[k])

    out = {}
    for k, name in enumerate(spec.objectives):
        with warnings.catch_warnings():  # its note that it ranks for low targets: ours are
            warnings.simplefilter("ignore", UserWarning)
            found = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                target=objective(k))
        out[name] = {gain: float(v) for gain, v in found.items()}
    return out


def pareto_front(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """The points no other point dominates (every objective minimised), sorted by the second.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Each candidate's two objectives (NaN or inf: left out).

    Returns
    -------
    ndarray, shape (m, 2)
    """
    pts = np.asarray(points, float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    keep = [p for p in pts if not _dominated(p, pts)]
    front = np.array(keep).reshape(-1, 2)
    return front[np.argsort(front[:, 1], kind="stable")]


def compare_fronts(first: NDArray[np.float64], second: NDArray[np.float64]) -> str:
    """How one front stands to another, in words: 'dominates' (every point of `second` is
    dominated by one of `first`), 'is dominated by', or 'crosses' (each beats the other
    somewhere), with the second objective's values where that happens.

    Parameters
    ----------
    first, second : ndarray, shape (n, 2)
        Two Pareto fronts (`pareto_front`), objectives (error, effort).

    Returns
    -------
    str
    """
    second_beaten = [_dominated(p, first) for p in second]
    first_beaten = [_dominated(p, second) for p in first]
    if all(second_beaten):
        return "dominates"
    if all(first_beaten):
        return "is dominated by"
    where = first[[not b for b in first_beaten], 1]
    return f"crosses (undominated at efforts {where.min():.3g}-{where.max():.3g})"
