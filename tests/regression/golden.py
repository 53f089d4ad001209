"""Golden traces of every built-in scenario, recorded from the code before a port.

`python -m tests.regression.golden` records them into `golden_traces.npz` (about 1 MB); the test
`tests/regression/test_golden.py` runs the same batches and holds each trace to them to
1e-9. Each scenario runs as a batch of `TRIALS` trials, so its seeded draws differ per trial
(trial i draws from (seed, i)), and every `STRIDE`-th row is kept, with the last. The face
scenario, seen through rendered frames, runs its first `FACE_SECONDS` only.
"""

import dataclasses
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tiltrack.scenario import builtin_names, load_builtin
from tiltrack.sim.engine import simulate_batch
from tiltrack.sim.layout import TRACE_COLUMNS

TRIALS = 3
STRIDE = 30  # [steps]: a row a second at 30 Hz
GOLDEN_COLUMNS = TRACE_COLUMNS[:TRACE_COLUMNS.index("noise_px_est") + 1]
"""The trace's columns when the traces were recorded (columns are appended since: the test
compares these)."""
FACE_SECONDS = 10.0
PATH = Path(__file__).with_name("golden_traces.npz")


def golden_batch(name: str) -> NDArray[np.float64]:
    """(trials, rows, columns): the kept rows of a built-in scenario's golden batch, in
    `GOLDEN_COLUMNS`."""
    scenario = load_builtin(name)
    trials = TRIALS
    if scenario.vision.detector != "none":
        trials = 1
        scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
            scenario.simulation, duration=FACE_SECONDS))
    traces = simulate_batch([scenario] * trials).traces
    keep = np.unique(np.r_[np.arange(0, traces.shape[1], STRIDE), traces.shape[1] - 1])
    return traces[:, keep][:, :, [TRACE_COLUMNS.index(c) for c in GOLDEN_COLUMNS]]


def record(path: Path = PATH) -> None:
    """Record every built-in scenario's golden batch into `path`."""
    np.savez_compressed(path, **{name: golden_batch(name) for name in builtin_names()})


if __name__ == "__main__":
    record()
    print(f"wrote {PATH}")
