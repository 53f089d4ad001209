"""The loop's world seam (`tiltrack.sim.world`): the kinematic world through the `World`
protocol, stepped between the compiled phases as MuJoCo is, gives the fused loop's numbers
at every step, and a batch keeps to one engine."""

import dataclasses

import numpy as np
import pytest

from tests.conftest import with_simulation
from tiltrack.params import ParameterError, World
from tiltrack.scenario import load_builtin
from tiltrack.sim.loop import ClosedLoop, KinematicWorld, run_loop
from tiltrack.sim.world import batch_engine, physics_world


@pytest.mark.parametrize("name", ["paper", "noisy", "quantized", "mismatch", "lost"])
def test_the_kinematic_world_through_the_seam_gives_the_fused_loop(name: str) -> None:
    # Faults drawn per trial, limits, quantization, a wrong wheel base (odometry apart from the
    # truth) and a lost target: three trials of each, so that the batch axis is there too.
    scenario = with_simulation(load_builtin(name), duration=12.0)
    scenarios = [scenario] * 3
    fused = run_loop(scenarios, 1)
    loop = ClosedLoop(scenarios, 1, physics=KinematicWorld(scenarios))
    while loop.done < loop.n_steps:
        loop.step_around({}, None)
    stepped = loop.result()
    np.testing.assert_array_equal(stepped[0], fused[0])
    np.testing.assert_array_equal(stepped[1], fused[1])


def test_a_batch_keeps_to_one_engine() -> None:
    paper = load_builtin("paper")
    physical = dataclasses.replace(paper, world=World(engine="mujoco"))
    assert batch_engine([paper, paper]) == "kinematic" and physics_world([paper]) is None
    with pytest.raises(ParameterError, match=r"^world\.engine: all trials of a batch must "
                                             r"share it \(got kinematic, mujoco\)$"):
        batch_engine([paper, physical])
