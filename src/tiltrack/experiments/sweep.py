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
    metric = "rms_error_px"          # the maps' metric (tiltrack.sim.layout.METRIC_COLUMNS)

    [[axis]]
    key = "nominal.fx_error"         # section.field of the scenario
    values = [-0.3, 0.0, 0.3]        # a grid's values; 'random' and 'lhs' take range = [lo, hi]

    [[axis]]
    key = "controller.rho"
    scale = [0.5, 1.0, 2.0]          # factors on the base's value (a number or a vector)

    [set.supervisor]                 # fixed changes to the base, as in a scenario file
    enabled = true

    [uncertainty]                    # per-trial errors: each key off by U[-level, level]
    keys = ["nominal.fx_error", "nominal.width_error", "estimator.velocity_scale"]
    level = 0.2                      # or an axis: key = "uncertainty.level"

Trial k of the whole sweep (points in order, `trials` each) draws its faults from the seed
sequence (seed of its scenario, k), whatever the chunking, the number of workers or the order
in which chunks finish. Trial j of a point draws its parameter errors from the j-th row of a
stream seeded with (seed, the index of the point's level on the level axis): every other axis
(the gains, say) meets the same errors. Each finished chunk is written at once
(`chunks/NNNNN.npy`: the metrics only, the traces stay in the worker); a rerun skips the chunks
already there.

The specs that ship with the project (`shipped_specs`, run by name: `tiltrack sweep
theorem2_map`) include the robustness maps of Theorem 2, which `tiltrack robustness` draws.
"""

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.files import read_toml, shipped_names, spec_file
from tiltrack.params import ParameterError, Scenario
from tiltrack.scenario import SECTIONS, scenario_from_dict, scenario_to_dict
from tiltrack.sim.layout import METRIC_COLUMNS

__all__ = ["LAYOUTS", "LEVEL_KEY", "Axis", "SweepSpec", "chunk_plan",
           "fingerprint", "load_spec", "point_draws", "point_means", "row_dtype", "run_chunk", "run_sweep",
           "shipped_spec", "shipped_specs", "spec_from_dict", "sweep_points", "sweep_rows",
           "sweep_scenario"]

LAYOUTS = ("grid", "random", "lhs")
LEVEL_KEY = "uncertainty.level"
"""The axis key of the uncertainty level (not a scenario key)."""
_KEYS = {"base", "trials", "chunk", "layout", "samples", "seed", "metric", "axis", "set",
         "uncertainty"}
_SHIPPED = Path(__file__).resolve().parents[1] / "sweeps"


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
    uncertainty: tuple[str, ...] = ()
    level: float = 0.0

    def level_axis(self) -> int | None:
        """The index of the `LEVEL_KEY` axis, if there is one."""
        keys = [a.key for a in self.axes]
        return keys.index(LEVEL_KEY) if LEVEL_KEY in keys else None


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
    base = _with_set(resolve(data["base"]), data.get("set", {}))
    layout = data.get("layout", "grid")
    if layout not in LAYOUTS:
        raise _bad("layout", f"one of {', '.join(LAYOUTS)}", layout)
    metric = data.get("metric", "rms_error_px")
    if metric not in METRIC_COLUMNS:
        raise _bad("metric", f"one of {', '.join(METRIC_COLUMNS)}", metric)
    uncertainty, level = _uncertainty(base, data.get("uncertainty", {}))
    tables = data.get("axis")
    if not isinstance(tables, list) or not tables:
        raise _bad("axis", "one or more [[axis]] tables", tables)
    axes = [_axis(k, table, layout, uncertainty) for k, table in enumerate(tables)]
    keys = [a.key for a in axes]
    for key in keys:
        if keys.count(key) > 1 or key in uncertainty:
            raise _bad("axis", "axes over distinct keys, none of them an uncertainty key", key)
    spec = SweepSpec(base, tuple(axes), _count(data, "trials", 4, 1, 100_000),
                     _count(data, "chunk", 32, 1, 100_000), layout,
                     _count(data, "samples", 16, 1, 1_000_000),
                     _count(data, "seed", 0, 0, 2**63 - 1), metric, uncertainty, level)
    for point in sweep_points(spec):  # every point's scenario valid, before any work
        reach = _level(spec, point)
        for sign in ((-1.0, 1.0) if uncertainty else (0.0,)):  # both ends of every error
            sweep_scenario(spec, point, [sign * reach] * len(uncertainty))
    return spec


def _with_set(base: Scenario, changes: object) -> Scenario:
    """The base with the spec's `[set]` tables (as in a scenario file) over it."""
    if not (isinstance(changes, dict) and all(isinstance(t, dict) for t in changes.values())):
        raise _bad("set", "tables of scenario sections ([set.controller] ...)", changes)
    data = scenario_to_dict(base)
    for section, table in changes.items():
        data.setdefault(section, {}).update(table)
    try:
        return scenario_from_dict(data, base.name)
    except ParameterError as exc:
        raise ParameterError(f"sweep.set: {exc}") from None


def _scenario_key(name: str, key: object) -> tuple[str, str]:
    section, _, field = key.partition(".") if isinstance(key, str) else ("", "", "")
    if section not in SECTIONS or field not in {
            f.name for f in dataclasses.fields(SECTIONS[section])}:
        raise _bad(name, "a scenario key 'section.field'", key)
    return section, field


def _uncertainty(base: Scenario, table: object) -> tuple[tuple[str, ...], float]:
    """The `[uncertainty]` table: keys of numbers drawn per trial, and a fixed level."""
    if not isinstance(table, dict):
        raise _bad("uncertainty", "a table with keys and level", table)
    extra = sorted(set(table) - {"keys", "level"})
    if extra:
        raise _bad(f"uncertainty.{extra[0]}", "one of keys, level", extra[0])
    keys = table.get("keys", [])
    if not isinstance(keys, list) or (table and not keys):
        raise _bad("uncertainty.keys", "a non-empty list of scenario keys", keys)
    for key in keys:
        section, field = _scenario_key("uncertainty.keys", key)
        if section == "simulation" or not isinstance(getattr(getattr(base, section), field),
                                                     float) or keys.count(key) > 1:
            raise _bad("uncertainty.keys", "distinct keys of numbers outside [simulation]",
                       key)
    level = table.get("level", 0.0)
    if not (isinstance(level, int | float) and not isinstance(level, bool)
            and 0.0 <= level <= 1.0):
        raise _bad("uncertainty.level", "a number in [0, 1]", level)
    return tuple(keys), float(level)


def _axis(k: int, table: object, layout: str, uncertainty: tuple[str, ...]) -> Axis:
    name = f"axis[{k}]"
    if not isinstance(table, dict):
        raise _bad(name, "a table", table)
    extra = sorted(set(table) - {"key", "values", "scale", "range"})
    if extra:
        raise _bad(f"{name}.{extra[0]}", "one of key, values, scale, range", extra[0])
    key = table.get("key")
    if key == LEVEL_KEY:
        if not uncertainty:
            raise _bad(f"{name}.key", "an [uncertainty] table's keys with its level axis", key)
    else:
        _scenario_key(f"{name}.key", key)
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
        raise _bad(f"{name}.{given[0]}", "a range in a random or lhs layout", list(numbers))
    if key == LEVEL_KEY and (given[0] == "scale" or not all(0 <= v <= 1 for v in numbers)):
        raise _bad(f"{name}.{given[0]}", "levels in [0, 1] (values or range)", list(numbers))
    return Axis(str(key), **{given[0]: numbers})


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
    data = read_toml(path, "sweep")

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


def _level(spec: SweepSpec, point: Sequence[float]) -> float:
    """A point's uncertainty level: its value on the level axis, else the fixed one."""
    axis = spec.level_axis()
    return spec.level if axis is None else float(point[axis])


def point_draws(spec: SweepSpec, point: Sequence[float], index: int, first: int,
                count: int) -> NDArray[np.float64]:
    """The parameter errors of trials first .. first + count - 1 of a point: row j of
    U[-level, level] draws from the seed sequence (seed, stream), one column per
    `spec.uncertainty` key. In a grid the stream is the index of the point's level on the
    level axis (0 without one), so every other axis meets the same draws; a sampled layout's
    points each have their own (the point's index).

    Parameters
    ----------
    spec : SweepSpec
    point : sequence of float
        The point (`sweep_points`).
    index : int
        Its index.
    first, count : int
        Its trials (0 .. spec.trials - 1).

    Returns
    -------
    ndarray, shape (count, len(spec.uncertainty))
    """
    if not spec.uncertainty:
        return np.zeros((count, 0))
    level, axis = _level(spec, point), spec.level_axis()
    if axis is None:
        stream = 0
    elif spec.layout == "grid":
        stream = spec.axes[axis].values.index(level)
    else:
        stream = index
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, stream]))
    return rng.uniform(-level, level, (first + count, len(spec.uncertainty)))[first:]


def sweep_scenario(spec: SweepSpec, point: Sequence[float],
                   draw: Sequence[float] | None = None) -> Scenario:
    """The base scenario at a point (each axis's value set, or its factor applied), with one
    trial's parameter errors added to the `spec.uncertainty` keys.

    Parameters
    ----------
    spec : SweepSpec
    point : sequence of float
    draw : sequence of float, optional
        One value per uncertainty key, added to its value (`point_draws`); none: zero.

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
        if axis.key == LEVEL_KEY:
            continue
        section, _, field = axis.key.partition(".")
        table = data.setdefault(section, {})
        if axis.scale:
            current = getattr(getattr(spec.base, section), field)
            table[field] = ([value * c for c in current] if isinstance(current, tuple)
                            else value * current)
        else:
            table[field] = value
    for key, error in zip(spec.uncertainty, draw if draw is not None
                          else [0.0] * len(spec.uncertainty), strict=True):
        section, _, field = key.partition(".")
        data[section][field] = data[section][field] + float(error)
    try:
        return scenario_from_dict(data, spec.base.name)
    except ParameterError as exc:
        where = tuple(point) if draw is None else f"{tuple(point)} with errors {tuple(draw)}"
        raise ParameterError(f"sweep point {where}: {exc}") from None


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


def row_dtype(spec: SweepSpec) -> np.dtype[Any]:
    """A trial's row: its index, its point, its parameter errors (one field per uncertainty
    key) and `METRIC_COLUMNS`.

    Parameters
    ----------
    spec : SweepSpec

    Returns
    -------
    numpy.dtype
        Structured.
    """
    return np.dtype([("trial", np.int64), ("point", np.int64)]
                    + [(key, np.float64) for key in spec.uncertainty]
                    + [(name, np.float64) for name in METRIC_COLUMNS])


def run_chunk(spec: SweepSpec, first: int, count: int) -> NDArray[Any]:
    """Trials first .. first + count - 1 of the sweep, as one batch of the compiled loop that
    keeps no trace, only each trial's tallied metrics (`row_dtype`).

    Parameters
    ----------
    spec : SweepSpec
    first, count : int
        The trials.

    Returns
    -------
    ndarray, shape (count,)
        Structured rows (`row_dtype`).
    """
    from tiltrack.sim.engine import simulate_batch

    points = sweep_points(spec)
    rows = np.zeros(count, dtype=row_dtype(spec))
    rows["trial"] = np.arange(first, first + count)
    rows["point"] = rows["trial"] // spec.trials
    scenarios: list[Scenario] = []
    for p in range(first // spec.trials, (first + count - 1) // spec.trials + 1):
        lo, hi = max(first, p * spec.trials), min(first + count, (p + 1) * spec.trials)
        draws = point_draws(spec, points[p], p, lo - p * spec.trials, hi - lo)
        for k, key in enumerate(spec.uncertainty):
            rows[key][lo - first:hi - first] = draws[:, k]
        if spec.uncertainty:
            scenarios += [sweep_scenario(spec, points[p], d) for d in draws]
        else:  # each point's scenario built once: its trials share it (the loop its records)
            scenarios += [sweep_scenario(spec, points[p])] * (hi - lo)
    batch = simulate_batch(scenarios, record_stride=None, first_trial=first)  # metrics only
    for name in METRIC_COLUMNS:
        rows[name] = batch.summary_column(name)
    return rows


def sweep_rows(spec: SweepSpec, progress: Callable[[int], None] | None = None) -> NDArray[Any]:
    """Every trial's row, its chunks run here one after another, nothing written.

    Parameters
    ----------
    spec : SweepSpec
    progress : callable, optional
        Called with the trials done so far.

    Returns
    -------
    ndarray, shape (trials,)
        Structured rows (`row_dtype`), in trial order.
    """
    parts, done = [], 0
    for _, first, count in chunk_plan(spec):
        parts.append(run_chunk(spec, first, count))
        done += count
        if progress is not None:
            progress(done)
    return np.concatenate(parts)


def _chunk_path(out: Path, index: int) -> Path:
    return out / "chunks" / f"{index:05d}.npy"


def fingerprint(spec: SweepSpec) -> str:
    """A short hash of everything that sets the sweep's rows (the spec, the rows' layout).

    Parameters
    ----------
    spec : SweepSpec

    Returns
    -------
    str
        16 hex digits.
    """
    import hashlib

    text = repr((spec, row_dtype(spec).descr))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _claim(out: Path, stamp: str) -> None:
    """Mark `out/chunks` as this spec's; refuse chunks of another spec (or of another version
    of the project's rows), which a resume would otherwise mix in."""
    mark = out / "chunks" / "SPEC"
    if mark.exists():
        if mark.read_text(encoding="utf-8").strip() != stamp:
            raise ParameterError(f"sweep: {out / 'chunks'} holds the chunks of another spec; "
                                 "give another --out or remove it")
        return
    if (out / "chunks").exists() and any((out / "chunks").glob("*.npy")):
        raise ParameterError(f"sweep: {out / 'chunks'} holds chunks of an unknown spec; "
                             "give another --out or remove it")
    mark.parent.mkdir(parents=True, exist_ok=True)
    mark.write_text(stamp + "\n", encoding="utf-8")


def _save(path: Path, rows: NDArray[Any]) -> None:
    """Write a chunk so that it is never seen half-written."""
    import os

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, rows)
    os.replace(tmp, path)


def run_sweep(spec: SweepSpec, out: Path, scheduler: str | None = None,
              workers: int | None = None, in_process: bool = False,
              progress: Callable[[int], None] | None = None) -> NDArray[Any]:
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
    ndarray, shape (trials,)
        Structured rows (`row_dtype`), in trial order.
    """
    plan = chunk_plan(spec)
    stamp = fingerprint(spec)
    _claim(out, stamp)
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
        from dask.distributed import as_completed

        from tiltrack.experiments.cluster import dask_client

        with dask_client(scheduler, workers) as client:
            futures = {client.submit(run_chunk, spec, first, count, pure=True,
                                     key=f"tiltrack-sweep-{stamp}-{index}"): (index, count)
                       for index, first, count in todo}
            for future in as_completed(futures):
                index, count = futures[future]
                _save(_chunk_path(out, index), future.result())
                done += count
                if progress is not None:
                    progress(done)
    return np.concatenate([np.load(_chunk_path(out, c[0])) for c in plan])


def point_means(spec: SweepSpec, rows: NDArray[Any], metric: str
                ) -> tuple[list[tuple[float, ...]], NDArray[np.float64], NDArray[np.float64]]:
    """Per point: the mean of `metric` over its trials and its success rate (no failure).

    Parameters
    ----------
    spec : SweepSpec
    rows : ndarray
        From `run_sweep` or `sweep_rows`.
    metric : str
        One of `METRIC_COLUMNS`.

    Returns
    -------
    points : list of tuple
    mean, success : ndarray, shape (points,)
    """
    points = sweep_points(spec)
    mean, success = np.full(len(points), np.nan), np.full(len(points), np.nan)
    for p in range(len(points)):
        here = rows[rows["point"] == p]
        values = here[metric][np.isfinite(here[metric])]
        mean[p] = np.mean(values) if len(values) else np.nan
        success[p] = 1.0 - np.mean(here["failed"])
    return points, mean, success


def shipped_specs() -> list[str]:
    """The names of the sweep specs that ship with the project.

    Returns
    -------
    list of str
    """
    return shipped_names(_SHIPPED)


def shipped_spec(name: str) -> Path:
    """A spec's file: a file as given (`tiltrack.files.spec_file`), else a shipped spec's.

    Parameters
    ----------
    name : str
        A spec file, or one of `shipped_specs`.

    Returns
    -------
    Path

    Raises
    ------
    ParameterError
        Not a shipped spec.
    """
    return spec_file(name, _SHIPPED, "sweep")
