"""Monte Carlo sweeps: a base scenario, axes over any of its keys, seeded trials per point, the
suite's metrics per trial; run in chunks in-process or on a Dask cluster, resumable and
deterministic.

A spec (TOML, `load_spec`)::

    base = "noisy"                   # a built-in name or a scenario file
    trials = 4                       # seeded trials per point
    chunk = 32                       # trials per task
    layout = "grid"                  # 'grid', 'random' or 'lhs' (Latin hypercube)
    samples = 16                     # points of 'random' and 'lhs'
    seed = 0                         # their draw
    metric = "rms_error_px"          # the maps' metric (tiltrack.experiments.suite.METRICS)

    [[axis]]
    key = "nominal.fx_error"         # section.field of the scenario
    values = [-0.3, 0.0, 0.3]        # a grid's values; 'random' and 'lhs' take range = [lo, hi]

    [[axis]]
    key = "controller.rho"
    scale = [0.5, 1.0, 2.0]          # factors on the base's value (a number or a vector)

Trial k of the whole sweep (points in order, `trials` each) draws its faults from the seed
sequence (seed of its scenario, k), whatever the chunking, the number of workers or the order
in which chunks finish. Each finished chunk is written at once (`chunks/NNNNN.npz`); a rerun
skips the chunks already there.
"""

import dataclasses
import itertools
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.experiments.suite import METRICS, trial_metrics
from tiltrack.params import ParameterError, Scenario
from tiltrack.scenario import SECTIONS, scenario_from_dict, scenario_to_dict

__all__ = ["LAYOUTS", "Axis", "SweepSpec", "chunk_plan", "load_spec", "point_means", "run_chunk",
           "run_sweep", "spec_from_dict", "sweep_points", "sweep_scenario"]

LAYOUTS = ("grid", "random", "lhs")
_KEYS = {"base", "trials", "chunk", "layout", "samples", "seed", "metric", "axis"}


@dataclass(frozen=True)
class Axis:
    """One axis: a scenario key and its values (set), its factors (scaled) or its range."""

    key: str
    values: tuple[float, ...] = ()
    scale: tuple[float, ...] = ()
    range: tuple[float, ...] = ()


@dataclass(frozen=True)
class SweepSpec:
    """A sweep, validated (`spec_from_dict`)."""

    base: Scenario
    axes: tuple[Axis, ...]
    trials: int = 4
    chunk: int = 32
    layout: str = "grid"
    samples: int = 16
    seed: int = 0
    metric: str = "rms_error_px"


def _bad(name: str, allowed: str, value: object) -> ParameterError:
    return ParameterError(f"sweep.{name}: must be {allowed} (got {value!r})")


def _count(data: dict[str, Any], name: str, default: int, lo: int, hi: int) -> int:
    value = data.get(name, default)
    if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
        raise _bad(name, f"an integer in [{lo}, {hi}]", value)
    return value


def _numbers(name: str, value: object) -> tuple[float, ...]:
    if not (isinstance(value, list) and value and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value)):
        raise _bad(name, "a non-empty list of finite numbers", value)
    return tuple(float(v) for v in value)


def spec_from_dict(data: dict[str, Any], resolve: Callable[[str], Scenario]) -> SweepSpec:
    """A sweep spec from its TOML table, every point's scenario checked before any work.

    Parameters
    ----------
    data : dict
        The spec's table.
    resolve : callable
        Base name or file -> Scenario.

    Returns
    -------
    SweepSpec

    Raises
    ------
    ParameterError
        One line naming the key: an unknown key, an empty axis, a value out of its range (for
        the first point where one is).
    """
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _bad(unknown[0], f"one of {', '.join(sorted(_KEYS))}", unknown[0])
    if not isinstance(data.get("base"), str):
        raise _bad("base", "a built-in scenario name or a scenario file", data.get("base"))
    base = resolve(data["base"])
    layout = data.get("layout", "grid")
    if layout not in LAYOUTS:
        raise _bad("layout", f"one of {', '.join(LAYOUTS)}", layout)
    metric = data.get("metric", "rms_error_px")
    if metric not in METRICS:
        raise _bad("metric", f"one of {', '.join(METRICS)}", metric)
    tables = data.get("axis")
    if not isinstance(tables, list) or not tables:
        raise _bad("axis", "one or more [[axis]] tables", tables)
    axes = []
    for k, table in enumerate(tables):
        name = f"axis[{k}]"
        if not isinstance(table, dict):
            raise _bad(name, "a table", table)
        extra = sorted(set(table) - {"key", "values", "scale", "range"})
        if extra:
            raise _bad(f"{name}.{extra[0]}", "one of key, values, scale, range", extra[0])
        key = table.get("key")
        section, _, field = key.partition(".") if isinstance(key, str) else ("", "", "")
        if section not in SECTIONS or field not in {
                f.name for f in dataclasses.fields(SECTIONS[section])}:
            raise _bad(f"{name}.key", "a scenario key 'section.field'", key)
        given = [n for n in ("values", "scale", "range") if n in table]
        if len(given) != 1:
            raise _bad(name, "exactly one of values, scale, range", sorted(table))
        numbers = _numbers(f"{name}.{given[0]}", table[given[0]])
        if given[0] == "range":
            if len(numbers) != 2 or not numbers[0] < numbers[1]:
                raise _bad(f"{name}.range", "[lo, hi] with lo < hi", list(numbers))
            if layout == "grid":
                raise _bad(f"{name}.range", "values or scale in a grid (range: random, lhs)",
                           list(numbers))
        elif layout != "grid":
            raise _bad(f"{name}.{given[0]}", "a range in a random or lhs layout",
                       list(numbers))
        axes.append(Axis(str(key), **{given[0]: numbers}))
    spec = SweepSpec(base, tuple(axes), _count(data, "trials", 4, 1, 100_000),
                     _count(data, "chunk", 32, 1, 100_000), layout,
                     _count(data, "samples", 16, 1, 1_000_000),
                     _count(data, "seed", 0, 0, 2**63 - 1), metric)
    for point in sweep_points(spec):  # every point's scenario valid, before any work
        sweep_scenario(spec, point)
    return spec


def load_spec(path: str | Path, resolve: Callable[[str], Scenario]) -> SweepSpec:
    """Read and validate a sweep spec (TOML); a relative `base` file is next to the spec.

    Parameters
    ----------
    path : str or Path
        The spec.
    resolve : callable
        Base name or file -> Scenario.

    Returns
    -------
    SweepSpec
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParameterError(f"sweep: cannot read {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"sweep: {path} is not valid TOML: {exc}") from None

    def near(name: str) -> Scenario:
        local = path.parent / name
        return resolve(str(local) if local.suffix == ".toml" and local.exists() else name)

    return spec_from_dict(data, near)


def sweep_points(spec: SweepSpec) -> list[tuple[float, ...]]:
    """The points: one value per axis (the value set, or the factor of a scaled axis).

    Parameters
    ----------
    spec : SweepSpec

    Returns
    -------
    list of tuple
        A grid's in row-major order (the last axis fastest); 'random' and 'lhs' draw
        `samples` points from `seed`.
    """
    if spec.layout == "grid":
        return list(itertools.product(*(a.values or a.scale for a in spec.axes)))
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed))
    n, d = spec.samples, len(spec.axes)
    if spec.layout == "random":
        u = rng.random((n, d))
    else:  # Latin hypercube: one sample in each of n strata per axis, strata shuffled
        u = (np.stack([rng.permutation(n) for _ in range(d)], axis=1) + rng.random((n, d))) / n
    lo = np.array([a.range[0] for a in spec.axes])
    hi = np.array([a.range[1] for a in spec.axes])
    return [tuple(float(v) for v in row) for row in lo + u * (hi - lo)]


def sweep_scenario(spec: SweepSpec, point: Sequence[float]) -> Scenario:
    """The base scenario at a point (each axis's value set, or its factor applied).

    Parameters
    ----------
    spec : SweepSpec
    point : sequence of float

    Returns
    -------
    Scenario

    Raises
    ------
    ParameterError
        A value out of its range, naming the key and the point.
    """
    data = scenario_to_dict(spec.base)
    for axis, value in zip(spec.axes, point, strict=True):
        section, _, field = axis.key.partition(".")
        table = data.setdefault(section, {})
        if axis.scale:
            current = getattr(getattr(spec.base, section), field)
            table[field] = ([value * c for c in current] if isinstance(current, tuple)
                            else value * current)
        else:
            table[field] = value
    try:
        return scenario_from_dict(data, spec.base.name)
    except ParameterError as exc:
        raise ParameterError(f"sweep point {tuple(point)}: {exc}") from None


def chunk_plan(spec: SweepSpec) -> list[tuple[int, int, int]]:
    """The tasks: (chunk index, first trial, trials) over the sweep's trials in order (point
    after point, `trials` each), at most `chunk` each and never across points whose
    simulation settings differ (a batch shares them).

    Parameters
    ----------
    spec : SweepSpec

    Returns
    -------
    list of tuple
    """
    points = sweep_points(spec)
    sims = [sweep_scenario(spec, p).simulation for p in points]
    plan: list[tuple[int, int, int]] = []
    start, n = 0, len(points) * spec.trials
    while start < n:
        end = min(start + spec.chunk, n)
        first_point = start // spec.trials
        for k in range(start, end):  # cut where the simulation settings change
            if sims[k // spec.trials] != sims[first_point]:
                end = k
                break
        plan.append((len(plan), start, end - start))
        start = end
    return plan


def run_chunk(spec: SweepSpec, first: int, count: int) -> NDArray[np.float64]:
    """Trials first .. first + count - 1 of the sweep: rows of (trial, point, the metrics of
    `METRICS`), as one batch of the compiled loop per run of points with the same simulation.

    Parameters
    ----------
    spec : SweepSpec
    first, count : int
        The trials.

    Returns
    -------
    ndarray, shape (count, 2 + len(METRICS))
    """
    from tiltrack.sim.engine import simulate_batch

    points = sweep_points(spec)
    # Each point's scenario built once: its trials share it (and the loop its records).
    at = {p: sweep_scenario(spec, points[p])
          for p in range(first // spec.trials, (first + count - 1) // spec.trials + 1)}
    batch = simulate_batch([at[k // spec.trials] for k in range(first, first + count)],
                           first_trial=first)
    rows = np.empty((count, 2 + len(METRICS)))
    for i in range(count):
        metrics = trial_metrics(batch.trial(i))
        rows[i, 0], rows[i, 1] = first + i, (first + i) // spec.trials
        rows[i, 2:] = [metrics[m] for m in METRICS]
    return rows


def _chunk_path(out: Path, index: int) -> Path:
    return out / "chunks" / f"{index:05d}.npy"


def _save(path: Path, rows: NDArray[np.float64]) -> None:
    """Write a chunk so that it is never seen half-written."""
    import os

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, rows)
    os.replace(tmp, path)


def run_sweep(spec: SweepSpec, out: Path, scheduler: str | None = None,
              workers: int | None = None, in_process: bool = False,
              progress: Callable[[int], None] | None = None) -> NDArray[np.float64]:
    """Run the sweep's chunks not already in `out/chunks`, then return every trial's row.

    Parameters
    ----------
    spec : SweepSpec
    out : Path
        Output folder (the chunks go to `out/chunks/`).
    scheduler : str, optional
        The address of a running Dask scheduler; by default a `LocalCluster` with `workers`
        worker processes (one per core), on loopback.
    workers : int, optional
        Its workers.
    in_process : bool
        Run the chunks here, one after another (no Dask).
    progress : callable, optional
        Called with the trials done so far (the chunks on disk included).

    Returns
    -------
    ndarray, shape (trials, 2 + len(METRICS))
        Rows of `run_chunk`, in trial order.
    """
    plan = chunk_plan(spec)
    todo = [c for c in plan if not _chunk_path(out, c[0]).exists()]
    done = sum(c[2] for c in plan) - sum(c[2] for c in todo)
    if progress is not None:
        progress(done)
    if in_process:
        for index, first, count in todo:
            _save(_chunk_path(out, index), run_chunk(spec, first, count))
            done += count
            if progress is not None:
                progress(done)
    elif todo:
        import os

        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                   threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0")
        with Client(scheduler if cluster is None else cluster) as client:
            futures = {client.submit(run_chunk, spec, first, count, pure=True,
                                     key=f"tiltrack-sweep-chunk-{index}"): (index, count)
                       for index, first, count in todo}
            for future in as_completed(futures):
                index, count = futures[future]
                _save(_chunk_path(out, index), future.result())
                done += count
                if progress is not None:
                    progress(done)
        if cluster is not None:
            cluster.close()
    return np.concatenate([np.load(_chunk_path(out, c[0])) for c in plan])


def point_means(spec: SweepSpec, rows: NDArray[np.float64], metric: str
                ) -> tuple[list[tuple[float, ...]], NDArray[np.float64], NDArray[np.float64]]:
    """Per point: the mean of `metric` over its trials and its success rate (no failure).

    Parameters
    ----------
    spec : SweepSpec
    rows : ndarray
        From `run_sweep`.
    metric : str
        One of `METRICS`.

    Returns
    -------
    points : list of tuple
    mean, success : ndarray, shape (points,)
    """
    points = sweep_points(spec)
    column, failed = 2 + METRICS.index(metric), 2 + METRICS.index("failed")
    index = rows[:, 1].astype(int)
    mean = np.array([np.nanmean(rows[index == p, column]) if np.any(
        np.isfinite(rows[index == p, column])) else np.nan for p in range(len(points))])
    success = np.array([1.0 - np.mean(rows[index == p, failed]) for p in range(len(points))])
    return points, mean, success
