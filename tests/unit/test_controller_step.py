"""The compiled controller step (tiltrack.control.controller): one code path for one trial and
a batch, held to the numpy oracle of tests/oracle step by step."""

import dataclasses

import numpy as np

from tiltrack.control.controller import ControllerStepper
from tiltrack.control.modes import STATUS_STOPPED
from tiltrack.params import Simulation
from tiltrack.scenario import load_builtin
from tiltrack.sim.loop import run_loop


def test_a_batch_is_its_trials_run_alone() -> None:
    # Trial 0 draws its faults from (seed, 0) alone or in the batch; the others have none.
    sim = Simulation(duration=8.0)
    trials = [dataclasses.replace(load_builtin(n), simulation=sim)
              for n in ("noisy", "lost", "quantized", "singular")]
    batch, _ = run_loop(trials, 1)
    for i, s in enumerate(trials):
        alone, _ = run_loop([s], 1)
        assert np.array_equal(batch[i], alone[0], equal_nan=True)


def test_a_delayed_box_is_not_used_as_if_it_were_fresh() -> None:
    # With no filter ('none'), a box captured before the step is used as it is (stale); with
    # the Kalman filter the law gets the filter's prediction at the step's time instead.
    stepper = ControllerStepper(load_builtin("static"))
    f = np.array([10.0, 5.0, 30.0])
    pose = (0.0, 0.0, 0.0, 0.0)
    out0 = stepper.step(0.0, 1 / 30, f, 0.0, pose, pose[:3], pose[3])
    # A first detection starts a tentative track: no features for the law, the (zero)
    # command held; the second confirms it.
    assert out0["accepted"] and np.all(np.isnan(out0["features"]))
    np.testing.assert_array_equal(out0["command"], 0.0)
    out0 = stepper.step(0.1, 1 / 30, f, 0.1, pose, pose[:3], pose[3])
    np.testing.assert_allclose(out0["features"], f, atol=1e-9)  # fresh, at the step's time
    out1 = stepper.step(0.3, 1 / 30, f, 0.2, pose, (0.05, 0.0, 0.0), pose[3])
    assert out1["accepted"] and not np.allclose(out1["features"], f)
    # Re-projected from the robot's new odometry: 5 cm closer, the box looks wider.
    assert out1["features"][2] > f[2]


def test_no_detection_holds_no_features_and_a_finite_command() -> None:
    stepper = ControllerStepper(load_builtin("static"))
    pose = (0.0, 0.0, 0.0, 0.0)
    stepper.step(0.0, 1 / 30, np.array([10.0, 5.0, 30.0]), 0.0, pose, pose[:3], pose[3])
    out = stepper.step(1 / 30, 1 / 30, None, 1 / 30, pose, pose[:3], pose[3])
    assert not out["accepted"]
    assert np.all(np.isfinite(out["command"]))


def test_a_degenerate_box_stops_the_robot_instead_of_raising() -> None:
    # A box of zero width: every division by d_x is a division by zero. The compiled step
    # follows IEEE arithmetic (inf, NaN), the gate rejects, the law is refused: a stop.
    stepper = ControllerStepper(load_builtin("noisy"))
    pose = (0.0, 0.0, 0.0, 0.0)
    out = stepper.step(0.0, 1 / 30, np.array([10.0, 5.0, 0.0]), 0.0, pose, pose[:3], pose[3])
    assert np.all(np.isfinite(out["command"]))
    np.testing.assert_array_equal(out["command"], 0.0)
    assert out["status"] == STATUS_STOPPED
