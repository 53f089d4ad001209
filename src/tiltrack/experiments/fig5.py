"""The experiment of Table I and Fig. 5: run(...) -> data, plot(data) -> Figure."""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from matplotlib.figure import Figure

from tiltrack.experiments.metrics import summarize
from tiltrack.params import Scenario
from tiltrack.plotting import fig5
from tiltrack.sim.engine import simulate
from tiltrack.sim.result import RunInterrupted, SimulationResult

__all__ = ["Fig5Data", "plot", "run"]


@dataclass(frozen=True)
class Fig5Data:
    """A run and its metrics."""

    result: SimulationResult
    metrics: dict[str, Any]


def run(scenario: Scenario, camera: Any = None,
        progress: Callable[[int], None] | None = None, controller: Any = None) -> Fig5Data:
    """Simulate a scenario and compute its metrics (the paper's: `load_builtin('paper')`).

    Parameters
    ----------
    scenario : Scenario
        What to simulate.
    camera : object, optional
        A camera of `tiltrack.vision.camera` to see through (for a video of the run).
    progress : callable, optional
        Called with the steps done (see `tiltrack.sim.loop.run_loop`).
    controller : LoopController, optional
        What commands the robot instead of the onboard controller (a console's operator).

    Returns
    -------
    Fig5Data

    Raises
    ------
    RunInterrupted
        On Ctrl-C; its `partial` is the `Fig5Data` of the steps done.
    """
    try:
        result = simulate(scenario, camera, progress, controller)
    except RunInterrupted as stop:
        raise stop.carrying(Fig5Data(stop.partial, summarize(stop.partial))) from None
    return Fig5Data(result, summarize(result))


def plot(data: Fig5Data) -> Figure:
    """Fig. 5's four panels."""
    return fig5(data.result)
