"""The simulator's entry points: a batch of trials or one scenario, through the one loop.

Every scenario, ideal or not, runs through the compiled loop of `tiltrack.sim.loop`: the ideal
one is that loop with every effect off.
"""

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from tiltrack.params import Scenario
from tiltrack.sim.loop import LoopController, run_loop
from tiltrack.sim.result import BatchResult, RunInterrupted, SimulationResult

__all__ = ["simulate", "simulate_batch"]


def simulate_batch(scenarios: Sequence[Scenario], record_stride: int | None = 1,
                   cameras: Mapping[int, Any] | None = None,
                   progress: Callable[[int], None] | None = None,
                   first_trial: int = 0, controller: LoopController | None = None
                   ) -> BatchResult:
    """Simulate many trials of the same simulation settings, in parallel.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial; they share `simulation`; trial i
        draws its faults from the seed sequence (seed, i).
    record_stride : int or None
        Keep every `record_stride`-th trace row; None keeps no trace (the per-trial summaries
        only: a batch of any size then takes little memory).
    cameras : mapping of trial index to camera, optional
        Cameras for the loop through pixels (see `tiltrack.sim.loop.run_loop`).
    progress : callable, optional
        Called with the steps done as the loop goes.
    first_trial : int
        The trials' place in a larger set run in parts (`tiltrack.sim.loop.run_loop`): trial i
        draws from (seed, first_trial + i).
    controller : LoopController, optional
        What commands the robots instead of the onboard controller (a console's operator, the
        ROS 2 simulator's bridge); see `tiltrack.sim.loop.run_loop`.

    Returns
    -------
    BatchResult

    Raises
    ------
    RunInterrupted
        On Ctrl-C; its `partial` is the `BatchResult` of the steps done.
    """
    stride = 1 if record_stride is None else int(record_stride)
    if stride < 1:
        raise ValueError(f"record_stride: must be >= 1 or None (got {record_stride!r})")
    try:
        traces, summary = run_loop(scenarios, record_stride, cameras, controller, progress,
                                   first_trial)
    except RunInterrupted as stop:
        traces, summary = stop.partial
        raise stop.carrying(BatchResult(tuple(scenarios), traces, summary, stride,
                                        complete=False)) from None
    return BatchResult(tuple(scenarios), traces, summary, stride)


def simulate(scenario: Scenario, camera: Any = None,
             progress: Callable[[int], None] | None = None,
             controller: LoopController | None = None) -> SimulationResult:
    """Simulate one scenario; the same loop as `simulate_batch`, with one trial.

    Parameters
    ----------
    scenario : Scenario
        The experiment.
    camera : object, optional
        A camera of `tiltrack.vision.camera` to see through instead of the default.
    progress : callable, optional
        See `simulate_batch`.
    controller : LoopController, optional
        See `simulate_batch`.

    Returns
    -------
    SimulationResult
        The full trace (one row per control step).

    Raises
    ------
    RunInterrupted
        On Ctrl-C; its `partial` is the `SimulationResult` of the steps done.
    """
    try:
        return simulate_batch([scenario], cameras=None if camera is None else {0: camera},
                              progress=progress, controller=controller).trial(0)
    except RunInterrupted as stop:
        raise stop.carrying(stop.partial.trial(0)) from None
