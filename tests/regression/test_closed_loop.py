"""The closed loop against eq. 9, the analytic steady state, and the kernel against numpy."""

import numpy as np
import pytest

from tests.conftest import with_simulation
from tiltrack.control.tsai_song import tsai_song_command
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import Scenario
from tiltrack.scenario import idealized, load_builtin
from tiltrack.sim import SimulationResult, simulate
from tiltrack.sim.engine import simulate_batch
from tiltrack.sim.steady_state import steady_state


def eq9_deviation(result: SimulationResult) -> np.ndarray:
    """max_t |X_e(t) - X_e(0) exp(-rho_i beta_i t)| per error, as a fraction of |X_e(0)|."""
    t, e = result["t"], result.errors
    rates = np.array(result.scenario.controller.rates)
    return np.max(np.abs(e - e[0] * np.exp(-rates * t[:, None])), axis=0) / np.abs(e[0])


@pytest.mark.parametrize("name", ["paper", "static"])
def test_continuous_law_follows_eq9_exactly(name: str) -> None:
    result = simulate(with_simulation(idealized(load_builtin(name)), duration=40.0, hold="continuous",
                                      substeps=10))
    t, e = result["t"], result.errors
    theory = e[0] * np.exp(-np.array(result.scenario.controller.rates) * t[:, None])
    # 1e-6 relative to eq. 9's curve, plus 1e-9 px where the curve reaches round-off.
    assert np.all(np.abs(e - theory) <= 1e-6 * np.abs(theory) + 1e-9)


@pytest.mark.parametrize("name", ["paper", "static"])
def test_zero_order_hold_deviation_is_first_order_in_the_period(name: str) -> None:
    # Under the hold the command is exact at each sample and stale within the period, so each
    # period adds an error of O(dt^2) (the linear part alone: (rho beta dt)^2 / 2 of the error);
    # summed over the decay this is O(dt): at most rho_i beta_i dt / 2 of |X_e(0)| at 30 Hz, and
    # halving the period halves it.
    scenario = idealized(load_builtin(name))
    dev30 = eq9_deviation(simulate(with_simulation(scenario, duration=40.0, control_rate=30.0)))
    dev60 = eq9_deviation(simulate(with_simulation(scenario, duration=40.0, control_rate=60.0)))
    rates = np.array(scenario.controller.rates)
    assert np.all(dev30 <= 0.5 * rates / 30.0)
    np.testing.assert_allclose(dev30 / dev60, 2.0, rtol=0.05)


def test_zero_order_hold_fitted_rates_match_eq9(paper: Scenario) -> None:
    from tiltrack.experiments.metrics import summarize

    metrics = summarize(simulate(with_simulation(paper, duration=60.0)))
    for name, d in metrics["decay"].items():
        assert abs(d["relative_difference"]) < 0.05, name


def test_static_target_converges_to_the_analytic_rest_pose() -> None:
    scenario = idealized(load_builtin("static"))
    result = simulate(scenario)
    ss = steady_state(scenario)
    assert ss is not None
    np.testing.assert_allclose(result.errors[-1], 0.0, atol=1e-4)
    np.testing.assert_allclose(result.commands[-1], 0.0, atol=1e-6)
    # The robot rests with the target at horizontal distance h and lateral offset l.
    heading = result["robot_theta"][-1]
    rel_x = scenario.target.x - result["robot_x"][-1]
    rel_z = scenario.target.z - result["robot_z"][-1]
    forward = np.sin(heading) * rel_x + np.cos(heading) * rel_z
    left = np.cos(heading) * rel_x - np.sin(heading) * rel_z
    np.testing.assert_allclose([forward, left, result["tilt"][-1]],
                               [ss["distance"], ss["lateral"], ss["tilt"]], atol=1e-6)


def test_paper_moving_target_reaches_the_analytic_steady_state(paper: Scenario) -> None:
    ss = steady_state(paper)
    assert ss is not None
    # By hand: z_c = 294 * 0.12 / 35 = 1.008 m; h = sqrt(0.05^2 + 1.008^2 - 0.2^2);
    # v = sqrt(0.105^2 - (0.075 h)^2); w = 0.075.
    h = np.sqrt(0.05**2 + 1.008**2 - 0.2**2)
    assert ss["distance"] == pytest.approx(h, rel=1e-12)
    assert ss["v"] == pytest.approx(np.sqrt(0.105**2 - (0.075 * h) ** 2), rel=1e-12)
    # The unobserved heading settles slowly (design notes, sec. 1): run long enough for it.
    result = simulate(with_simulation(paper, duration=200.0))
    np.testing.assert_allclose(result.errors[-1], 0.0, atol=1e-6)
    v, w, w_t = result.commands[-1]
    assert v == pytest.approx(ss["v"], rel=1e-4)
    assert w == pytest.approx(ss["w"], rel=1e-4)
    assert abs(w_t) < 1e-8
    assert result["tilt"][-1] == pytest.approx(ss["tilt"], rel=1e-6)
    assert result["si"].min() > 300.0  # far from the singular set all along, as in Fig. 5(d)


def test_kernel_equals_numpy_reference_path(paper_zoh_40s: SimulationResult) -> None:
    r = paper_zoh_40s
    s = r.scenario
    x_c, y_c, z_c = camera_coordinates(r["robot_z"], r["robot_x"], r["robot_theta"], r["tilt"],
                                       r["target_x"], r["target_y"], r["target_z"], s.camera.dy)
    features = np.stack(features_from_camera(x_c, y_c, z_c, s.camera.fx, s.camera.fy,
                                             s.target.width), axis=-1)
    np.testing.assert_allclose(features, r.features, rtol=1e-13, atol=1e-11)
    velocity = np.stack([r["target_vx"], r["target_vy"], r["target_vz"]], axis=-1)
    out = tsai_song_command(r.features, r["tilt"], r["robot_theta"], velocity,
                            np.array(s.controller.desired), np.array(s.controller.rates),
                            s.camera.fx, s.camera.fy, s.target.width, s.camera.dy,
                            s.controller.min_si)
    np.testing.assert_allclose(out.command, r.commands, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out.si, r["si"], rtol=1e-13)
    np.testing.assert_allclose(out.det_b, r["det_b"], rtol=1e-12)


def test_batch_equals_one_by_one() -> None:
    scenarios = [with_simulation(idealized(load_builtin(n)), duration=20.0) for n in
                 ("paper", "static", "straight")]
    batch = simulate_batch(scenarios)
    for i, s in enumerate(scenarios):
        np.testing.assert_array_equal(batch.trial(i).trace, simulate(s).trace)
    summaries = simulate_batch(scenarios, record_stride=None)
    assert summaries.traces.shape == (3, 0, batch.traces.shape[2])
    np.testing.assert_array_equal(summaries.summary, batch.summary)
    np.testing.assert_allclose(summaries.summary_column("e_x"),
                               [s.controller.desired[0] - batch.trial(i)["x_i"][-1]
                                for i, s in enumerate(scenarios)])


def test_same_seed_same_batch_other_seed_other_batch(paper: Scenario) -> None:
    from tiltrack.sim.batch import random_trials

    base = with_simulation(paper, duration=10.0)
    a = simulate_batch(random_trials(base, 8, seed=7))
    b = simulate_batch(random_trials(base, 8, seed=7))
    c = simulate_batch(random_trials(base, 8, seed=8))
    np.testing.assert_array_equal(a.traces, b.traces)
    assert not np.array_equal(a.traces, c.traces)
    # Every perturbed trial still converges: the law does not depend on the initial pose.
    final = simulate_batch(random_trials(with_simulation(paper, duration=60.0), 8, seed=7),
                           record_stride=None)
    assert np.all(np.abs(final.summary[:, :3]) < 0.05)


def test_trace_columns_of_the_issue_exist(paper_zoh_40s: SimulationResult) -> None:
    wanted = ("t robot_z robot_x robot_theta tilt target_x target_y target_z target_vx "
              "target_vy target_vz x_i y_i d_x v w w_t si").split()
    assert set(wanted) <= set(paper_zoh_40s.columns)
    # Every column is finite but the filter's noise estimate: the paper feeds the true
    # velocity forward, and no filter runs.
    filtered = [k for k, name in enumerate(paper_zoh_40s.columns) if name != "noise_px_est"]
    assert np.all(np.isfinite(paper_zoh_40s.trace[:, filtered]))
    assert np.all(np.isnan(paper_zoh_40s["noise_px_est"]))
    np.testing.assert_allclose(np.diff(paper_zoh_40s["t"]), 1 / 30, rtol=1e-9)


def test_the_loop_stops_safely_near_the_singularity() -> None:
    # A target that rises at 5 cm/s soon cannot be kept at the desired width without the robot
    # going under it, toward det B_i = 0 (eq. 10): the tilt nears its end stop and SI falls
    # below min_si while the target is still in the image.
    from tiltrack.control.modes import MODE_LOST, MODE_TRACKING
    from tiltrack.scenario import scenario_from_dict

    scenario = idealized(scenario_from_dict({
        "target": {"motion": "constant_velocity", "z": 1.5, "y": 0.2, "velocity": [0, 0.05, 0]},
        "controller": {"min_si": 250.0}, "simulation": {"duration": 30.0}}))
    r = simulate(scenario)
    assert np.all(np.isfinite(r.commands))
    stopped = r["status"] == 1
    assert stopped.any() and not stopped[:300].any()
    seen = ~np.isnan(r["si"])
    np.testing.assert_array_equal(stopped[seen], r["si"][seen] < 250.0)
    np.testing.assert_array_equal(r.commands[stopped], 0.0)
    first = int(np.argmax(stopped))
    # From the first stop on the robot stands still, the target in view (were it to leave,
    # the loss rule would take over: tests/regression/test_one_loop.py).
    assert not np.any(r["mode"] == MODE_LOST)
    assert np.all(r["mode"] == MODE_TRACKING) and np.all(seen)
    np.testing.assert_array_equal(r["robot_z"][first + 1:], r["robot_z"][first])
    np.testing.assert_array_equal(r["tilt"][first + 1:], r["tilt"][first])


def test_kernel_stops_when_the_threshold_forbids_every_step(paper: Scenario) -> None:
    import dataclasses

    strict = dataclasses.replace(paper, controller=dataclasses.replace(paper.controller,
                                                                       min_si=1000.0))
    r = simulate(with_simulation(strict, duration=2.0))
    np.testing.assert_array_equal(r["status"], 1)
    np.testing.assert_array_equal(r.commands, 0.0)
    np.testing.assert_array_equal(r["robot_z"], 0.0)
