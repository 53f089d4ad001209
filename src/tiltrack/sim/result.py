"""Result objects of the simulator: traces with named columns, no plotting or I/O here."""

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.params import Scenario
from tiltrack.sim.layout import COL, METRIC_COLUMNS, SUMMARY_COLUMNS, TRACE_COLUMNS

__all__ = ["ERROR_NAMES", "EXIT_INTERRUPTED", "BatchResult", "RunInterrupted", "SimulationResult"]

ERROR_NAMES = ("x_e", "y_e", "d_e")
"""The image errors' names (eq. 6), the columns of `SimulationResult.errors`."""

EXIT_INTERRUPTED = 130
"""Exit status of a command ended by Ctrl-C or SIGTERM (a shell's code for SIGINT); what it
had simulated is written, marked partial."""


@dataclass(frozen=True)
class SimulationResult:
    """The trace of one run: one row per control step.

    Attributes
    ----------
    scenario : Scenario
        What was simulated.
    trace : ndarray, shape (n_steps, len(TRACE_COLUMNS))
        Rows of the state at the step, the features measured there and the command held after it.
    tally : mapping or None
        The run's metrics as the loop tallied them (`METRIC_COLUMNS`, each defined in
        `tiltrack.sim.tally`); None for a run cut short, which never reached its last step, or
        a trace from elsewhere.
    """

    scenario: Scenario
    trace: NDArray[np.float64]
    tally: Mapping[str, float] | None = None

    columns = TRACE_COLUMNS

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        """One column by name (see `TRACE_COLUMNS`)."""
        return self.trace[:, COL[name]]

    @property
    def features(self) -> NDArray[np.float64]:
        """(x_i, y_i, d_x) at each step [px], shape (n, 3)."""
        return self.trace[:, COL["x_i"]:COL["d_x"] + 1]

    @property
    def errors(self) -> NDArray[np.float64]:
        """Image errors X_e = X_f - X_i (eq. 6) at each step [px], shape (n, 3)."""
        desired: NDArray[np.float64] = np.asarray(self.scenario.controller.desired, dtype=np.float64)
        return desired - self.features

    @property
    def commands(self) -> NDArray[np.float64]:
        """(v, w, w_t) at each step, shape (n, 3)."""
        return self.trace[:, COL["v"]:COL["w_t"] + 1]

    def metric(self, name: str) -> float:
        """One of the loop's tallied metrics (`METRIC_COLUMNS`).

        Raises
        ------
        ValueError
            For a run without a tally (cut short, or a trace from elsewhere).
        """
        if self.tally is None:
            raise ValueError(f"{name}: this run has no tally (it was cut short)")
        return self.tally[name]

    def as_dict(self) -> dict[str, NDArray[np.float64]]:
        """The trace as a dict of columns."""
        return {name: self.trace[:, i] for i, name in enumerate(TRACE_COLUMNS)}


@dataclass(frozen=True)
class BatchResult:
    """Traces and summaries of a batch of trials.

    Attributes
    ----------
    scenarios : tuple of Scenario
        The trials.
    traces : ndarray, shape (n_trials, n_rows, len(TRACE_COLUMNS))
        Every `stride`-th row of each trial (n_rows = 0 when no trace was kept).
    summary : ndarray, shape (n_trials, len(SUMMARY_COLUMNS))
        Final image errors, minimum SI, stopped steps, final command and metrics of each
        trial (`tiltrack.sim.tally`).
    stride : int
        Rows kept: every `stride`-th control step.
    complete : bool
        Whether every trial reached its last step (False for the part of a batch done before
        an interruption: its metrics were never tallied to the end).
    """

    scenarios: tuple[Scenario, ...]
    traces: NDArray[np.float64]
    summary: NDArray[np.float64]
    stride: int
    complete: bool = True

    def __len__(self) -> int:
        return len(self.scenarios)

    def trial(self, i: int) -> SimulationResult:
        """The result of trial i (needs a trace kept with stride 1)."""
        if self.stride != 1 or self.traces.shape[1] == 0:
            raise ValueError("trial: the batch kept no full trace (record_stride must be 1)")
        return SimulationResult(self.scenarios[i], self.traces[i],
                                self.metrics(i) if self.complete else None)

    def summary_column(self, name: str) -> NDArray[np.float64]:
        """One summary column over the trials (see `SUMMARY_COLUMNS`)."""
        return self.summary[:, SUMMARY_COLUMNS.index(name)]

    def metrics(self, i: int) -> dict[str, float]:
        """Trial i's metrics (`METRIC_COLUMNS`, defined in `tiltrack.sim.tally`), kept with or
        without a trace."""
        return {name: float(self.summary[i, SUMMARY_COLUMNS.index(name)])
                for name in METRIC_COLUMNS}


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) during a run: what was simulated before it.

    A `KeyboardInterrupt`, so code that does not look for it stops as before; a command that
    does writes the partial result (marked so) instead of losing it.

    Parameters
    ----------
    partial : object
        The run so far: `(traces, summary)` from the loop, a `BatchResult` from
        `simulate_batch`, a `SimulationResult` from `simulate`.
    steps_done, steps_planned : int
        Control steps simulated, and those the run was to have.
    """

    def __init__(self, partial: Any, steps_done: int, steps_planned: int) -> None:
        super().__init__(f"interrupted after {steps_done} of {steps_planned} steps")
        self.partial = partial
        self.steps_done = steps_done
        self.steps_planned = steps_planned

    def carrying(self, partial: Any) -> "RunInterrupted":
        """The same interruption with the partial result in another form."""
        return RunInterrupted(partial, self.steps_done, self.steps_planned)
