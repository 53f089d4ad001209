"""The compiled kernels, into their on-disk cache before the test workers start.

Under pytest-xdist each worker is a process of its own: without this, each would compile the
loop's kernels (tens of seconds each) where it first needs them, the same work on every core.
`tests/conftest.py` runs one process per group below, side by side, before the workers start;
the workers, and the command-line processes the tests start, then load the machine code.

    python -m tests.kernels fused|phases|controller
"""

import sys
from collections.abc import Callable

import numpy as np


def fused() -> None:
    """The fused loop (`ClosedLoop.run`, a run without a camera or a world in Python), the
    sensing draws and the targets' closed-form paths."""
    from tests.conftest import with_simulation
    from tiltrack.model.kinematics import target_states
    from tiltrack.scenario import load_builtin
    from tiltrack.sim import simulate

    simulate(with_simulation(load_builtin("noisy"), duration=0.5))
    target_states(np.zeros(2), 0, np.zeros(3), np.zeros(8), np.zeros((2, 4)))


def phases() -> None:
    """The loop's phases one by one (`ClosedLoop.step_around`: a camera, a world in Python, an
    outside controller)."""
    from tests.conftest import with_simulation
    from tiltrack.scenario import load_builtin
    from tiltrack.sim.loop import ClosedLoop, KinematicWorld

    scenarios = [with_simulation(load_builtin("paper"), duration=0.5)]
    loop = ClosedLoop(scenarios, 1, physics=KinematicWorld(scenarios))
    while loop.done < loop.n_steps:
        loop.step_around({}, None)


def controller() -> None:
    """One robot's step from Python (`ControllerStepper`: the ROS 2 node, the console)."""
    from tiltrack.control.controller import ControllerStepper
    from tiltrack.scenario import load_builtin

    stepper = ControllerStepper(load_builtin("paper"))
    stepper.step(0.0, 0.1, np.array([-60.0, 30.0, 25.0]), 0.0, (0.0, 0.0, 0.0, 0.0),
                 (0.0, 0.0, 0.0), 0.0)


GROUPS: dict[str, Callable[[], None]] = {"fused": fused, "phases": phases,
                                         "controller": controller}


if __name__ == "__main__":
    GROUPS[sys.argv[1]]()
