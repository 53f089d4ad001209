"""Writing results: trace CSV, summary JSON and figures, all atomically.

Everything goes to a temporary folder beside the output folder first, and each finished file is
then moved into place with `os.replace`, so a failure leaves nothing half-written behind.
"""

import io
import json
import math
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tiltrack.scenario import scenario_to_dict
from tiltrack.sim.layout import INTEGER_COLUMNS, TRACE_COLUMNS
from tiltrack.sim.result import RunInterrupted, SimulationResult

__all__ = ["columns_csv", "json_safe", "json_writer", "parquet_writer", "summary_dict",
           "text_writer", "trace_csv", "write_atomically", "write_file_atomically"]

Writer = Callable[[Path], None]


def trace_csv(result: SimulationResult) -> str:
    """The trace as CSV text: a header of `TRACE_COLUMNS`, one row per control step (SI units)."""
    buffer = io.StringIO()
    fmt = ["%d" if name in INTEGER_COLUMNS else "%.12g" for name in TRACE_COLUMNS]
    np.savetxt(buffer, result.trace, delimiter=",", header=",".join(TRACE_COLUMNS), comments="",
               fmt=fmt)
    return buffer.getvalue()


def summary_dict(result: SimulationResult, metrics: Mapping[str, Any],
                 interrupted: RunInterrupted | None = None) -> dict[str, Any]:
    """The summary: the resolved parameters (flat keys and the whole scenario) and the metrics.

    Parameters
    ----------
    result : SimulationResult
        The run (or the part of it done before an interruption).
    metrics : mapping
        Its metrics.
    interrupted : RunInterrupted, optional
        Given when the run was cut short: `partial` is then true, with the steps done and
        planned.

    Returns
    -------
    dict
    """
    s = result.scenario
    cam, ctl = s.camera, s.controller
    partial: dict[str, Any] = {"partial": interrupted is not None}
    if interrupted is not None:
        partial |= {"steps_done": interrupted.steps_done,
                    "steps_planned": interrupted.steps_planned}
    return partial | {
        "scenario_name": s.name,
        "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
        "image_width": cam.image_width, "image_height": cam.image_height, "dy": cam.dy,
        "target_width": s.target.width, "wheel_base": s.robot.wheel_base,
        "rho": list(ctl.rho), "beta": list(ctl.beta), "desired": list(ctl.desired),
        "control_rate": s.simulation.control_rate,
        "scenario": scenario_to_dict(s),
        "metrics": dict(metrics),
    }


def write_atomically(out_dir: str | Path, writers: Mapping[str, Writer]) -> list[Path]:
    """Write files into `out_dir` so that none is ever seen half-written.

    Parameters
    ----------
    out_dir : str or Path
        Output folder, created if missing; files of other names in it are left alone.
    writers : mapping of file name to callable
        Each callable writes its file at the path it is given.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    try:
        for name, write in writers.items():
            write(staging / name)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for name in writers:
            os.replace(staging / name, out / name)
            written.append(out / name)
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def write_file_atomically(path: str | Path, write: Writer) -> Path:
    """Write one file so that it is never seen half-written (a temporary file beside it, with
    the same suffix, renamed over it).

    Parameters
    ----------
    path : str or Path
        The file; its folder is created if missing.
    write : callable
        Writes the file at the path it is given.

    Returns
    -------
    Path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Created as open() creates a file (the umask's mode, as the file written in place would
    # have), not as mkstemp does (owner only); exclusive, so a name taken fails, never joins.
    name = str(path.parent / f".{path.name}.tmp-{secrets.token_hex(8)}{path.suffix}")
    with open(name, "x"):
        pass
    try:
        write(Path(name))
        os.replace(name, path)
    finally:
        if os.path.exists(name):
            os.unlink(name)
    return path


def text_writer(text: str) -> Writer:
    """A writer of UTF-8 text."""

    def write(path: Path) -> None:
        path.write_text(text, encoding="utf-8")

    return write


def columns_csv(columns: Mapping[str, Sequence[Any]]) -> str:
    """A table of named columns as CSV text: a header, a row per entry; strings as they are,
    integers as integers, other numbers to 9 significant digits (`nan` where none exists).

    Parameters
    ----------
    columns : mapping of str to sequence
        Columns of equal length.

    Returns
    -------
    str
    """
    def cell(v: Any) -> str:
        if isinstance(v, str):
            return v
        return str(int(v)) if isinstance(v, int | np.integer) else f"{float(v):.9g}"

    names = list(columns)
    n = len(columns[names[0]]) if names else 0
    lines = [",".join(names)]
    lines += [",".join(cell(columns[c][k]) for c in names) for k in range(n)]
    return "\n".join(lines) + "\n"


def parquet_writer(columns: Mapping[str, Sequence[Any]]) -> Writer | None:
    """A writer of the table as Parquet, or None without pyarrow (the `studies` extra).

    Parameters
    ----------
    columns : mapping of str to sequence
        Columns of equal length.

    Returns
    -------
    callable or None
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.table({k: list(v) for k, v in columns.items()})
    return lambda path: pq.write_table(table, path)


def json_writer(data: Any) -> Writer:
    """A writer of indented JSON (NaN and inf are refused)."""
    return text_writer(json.dumps(data, indent=2, allow_nan=False) + "\n")


def json_safe(value: Any) -> Any:
    """`value` with NaN and infinite floats (in dicts, lists and tuples) replaced by None."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
