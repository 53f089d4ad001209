"""The full loop of a real robot: each effect of the robustness issue, measured and asserted.

Bounds stated here are also in the README; each is about twice what the run measures (the
measured value is in the comment), so a regression shows while seeds and platforms do not.
"""

import dataclasses

import numpy as np
import pytest

from tests.conftest import with_simulation
from tiltrack.control.modes import (
    MODE_COASTING,
    MODE_FALLBACK,
    MODE_LOST,
    MODE_SEARCHING,
    MODE_TRACKING,
)
from tiltrack.experiments import robustness as studies
from tiltrack.model.image_model import signed_singularity_index
from tiltrack.params import Scenario
from tiltrack.scenario import idealized, load_builtin
from tiltrack.sim.engine import simulate, simulate_batch
from tiltrack.sim.loop import run_loop


@pytest.fixture(scope="module")
def quantization() -> studies.QuantizationStudy:
    return studies.quantization_study()


@pytest.fixture(scope="module")
def singularity() -> studies.SingularityStudy:
    return studies.singularity_study()


@pytest.fixture(scope="module")
def loss() -> studies.LossStudy:
    return studies.loss_study()


@pytest.fixture(scope="module")
def theorem2() -> studies.Theorem2Study:
    return studies.theorem2_study(trials=2)


def test_ideal_scenario_gives_the_kernels_trace_through_the_full_loop(paper: Scenario) -> None:
    scenario = with_simulation(paper, duration=30.0)
    assert scenario.is_ideal
    kernel = simulate(scenario).trace
    traces, _ = run_loop([scenario])
    np.testing.assert_allclose(traces[0], kernel, rtol=1e-9, atol=1e-9)


def test_velocity_estimate_converges_on_the_circle_under_faults() -> None:
    # noisy: 0.5 px edge noise, 10 % drops in bursts of 3, 2 frames of latency, 2 % outliers.
    noisy = load_builtin("noisy")
    for kind, rms_bound, max_bound in (("turn_rate", 0.01, 0.03), ("kalman", 0.04, 0.12)):
        r = simulate(dataclasses.replace(noisy, estimator=dataclasses.replace(noisy.estimator,
                                                                              kind=kind)))
        late = r["t"] >= 60.0
        err = studies.velocity_error(r)[late]
        # Measured: turn_rate RMS 0.0038, max 0.012 m/s; kalman RMS 0.021, max 0.065 m/s
        # (the target moves at 0.105 m/s).
        assert np.sqrt(np.mean(err**2)) < rms_bound, kind
        assert np.max(err) < max_bound, kind
        assert np.all(r["mode"] == MODE_TRACKING)
    assert 0.85 < np.mean(np.isfinite(r["x_i_meas"])) < 0.91  # the drops were on (0.88)
    # The filter's gate keeps the 2 % outliers from the law: with the true velocity and raw
    # detections the image error is larger (measured RMS x_e 0.12 against 0.43 px).
    filtered = simulate(noisy)
    raw = simulate(dataclasses.replace(noisy, estimator=dataclasses.replace(noisy.estimator,
                                                                            kind="true")))
    late = filtered["t"] >= 60.0
    assert np.sqrt(np.mean(filtered.errors[late, 0] ** 2)) < 0.25
    assert np.sqrt(np.mean(raw.errors[late, 0] ** 2)) > 2 * np.sqrt(
        np.mean(filtered.errors[late, 0] ** 2))


def test_quantization_robust_design_bounds_the_error_and_plain_rounding_does_not(
        quantization: studies.QuantizationStudy) -> None:
    m = quantization.metrics
    # Measured: max |x_e| over the last 30 s 0.24 px with error feedback, 8.3 px plain.
    assert max(m["error_feedback"]["max_abs_error_px"]) < 0.5
    assert m["plain"]["max_abs_error_px"][0] > 2.0
    for r in (quantization.plain, quantization.error_feedback):
        q = r.scenario.actuators.wheel_quantum
        np.testing.assert_allclose(np.round(r["wheel_r"] / q) * q, r["wheel_r"], atol=1e-12)


def _signed_si(r: studies.SimulationResult) -> np.ndarray:
    s = r.scenario
    return np.asarray(signed_singularity_index(r["y_i_meas"], r["d_x_meas"], r["tilt"],
                                               s.camera.fx, s.camera.fy, s.target.width,
                                               s.camera.dy))


def test_supervisor_switches_at_the_threshold_with_hysteresis(
        singularity: studies.SingularityStudy) -> None:
    r = singularity.supervised
    sup = r.scenario.supervisor
    mode, si = r["mode"].astype(int), _signed_si(r)
    assert np.all(np.isfinite(si))  # exact features, no latency: the controller saw these
    enter, leave = sup.si_threshold, sup.si_threshold + sup.hysteresis
    prev, now = mode[:-1], mode[1:]
    s = si[1:]
    assert np.all(s[(prev == MODE_TRACKING) & (now == MODE_FALLBACK)] < enter)
    assert np.all(s[(prev == MODE_TRACKING) & (now == MODE_TRACKING)] >= enter)
    assert np.all(s[(prev == MODE_FALLBACK) & (now == MODE_TRACKING)] > leave)
    assert np.all(s[(prev == MODE_FALLBACK) & (now == MODE_FALLBACK)] <= leave)
    # Some steps sit inside the band in each mode, so the hysteresis matters.
    band = (si >= enter) & (si <= leave)
    assert np.any(band & (mode == MODE_FALLBACK)) and np.any(band & (mode == MODE_TRACKING))
    assert singularity.metrics["supervised"]["fallback_entries"] >= 2


def test_supervisor_keeps_commands_finite_and_bumpless_and_the_run_recovers(
        singularity: studies.SingularityStudy) -> None:
    r = singularity.supervised
    u, mode = r.commands, r["mode"].astype(int)
    assert np.all(np.isfinite(r.trace[:, :19]))
    sup, act = r.scenario.supervisor, r.scenario.actuators
    limits = np.array([sup.max_speed, sup.max_turn_rate, sup.max_tilt_rate])
    half = 0.5 * r.scenario.robot.wheel_base
    step = act.max_wheel_accel * r.scenario.simulation.dt
    for k in np.flatnonzero(np.diff(mode) != 0) + 1:
        if mode[k] == MODE_FALLBACK:
            # It continues from the last command toward that command within the fallback's
            # limits, each wheel by at most the acceleration limit.
            goal = np.clip(u[k - 1], -limits, limits)
            for sign in (1.0, -1.0):
                before, now, aim = (c[0] + sign * half * c[1] for c in (u[k - 1], u[k], goal))
                assert abs(now - before) <= step + 1e-12
                assert min(before, aim) - 1e-12 <= now <= max(before, aim) + 1e-12
                assert abs(now - aim) <= 1e-12 or abs(abs(now - before) - step) <= 1e-12
            assert u[k, 2] == pytest.approx(goal[2], abs=1e-12)
        elif mode[k] == MODE_TRACKING:  # the law's first command is the last one
            np.testing.assert_allclose(u[k], u[k - 1], atol=1e-12)
    t = r["t"]
    tail = t >= t[-1] - 10.0
    assert np.all(mode[tail] == MODE_TRACKING)
    assert np.max(np.abs(r.errors[tail])) < 0.5
    # Without the supervisor the same run loses the target.
    assert singularity.metrics["unsupervised"]["time_lost_s"] > 5.0


def test_lost_target_stops_in_time_and_the_search_finds_it(loss: studies.LossStudy) -> None:
    # (Occlusions long enough to stop: tests/regression/test_real_world_tracking.py.)
    for name, r in (("lost", loss.lost),):
        s = r.scenario
        events = studies.loss_events(r)
        assert len(events) == 1, name
        ev = events[0]
        assert ev["t_stopped"] is not None and ev["t_found"] is not None
        # Stated bound: the ramp time, plus what the wheels' acceleration limit adds.
        bound = s.loss.stop_time + s.actuators.max_wheel_speed / s.actuators.max_wheel_accel \
            if np.isfinite(s.actuators.max_wheel_accel) else s.loss.stop_time
        assert ev["t_stopped"] - ev["t_lost"] <= bound + s.simulation.dt + 1e-9, name
        v = 0.5 * (r["wheel_r"] + r["wheel_l"])
        ramp = (r["t"] >= ev["t_lost"]) & (r["t"] <= ev["t_stopped"])
        assert np.all(np.diff(np.abs(v[ramp])) <= 1e-12), name  # slows down, never speeds up
        stopped = (r["t"] >= ev["t_stopped"]) & (r["t"] < ev["t_found"])
        np.testing.assert_allclose(v[stopped], 0.0, atol=1e-12)
        assert np.any(r["mode"][stopped] == MODE_SEARCHING)
        assert np.max(np.abs(r.errors[-30:])) < 1.0, name
    # 'occluded' (3 s): past the timeout it coasts on the prediction, no loss, no stop, and
    # tracks again at the first detection (measured: 0.03 s after the target shows again).
    r = loss.occluded
    (start, end), = r.scenario.sensing.occlusions
    assert studies.loss_events(r) == []
    mode, t = r["mode"].astype(int), r["t"]
    coasting = np.flatnonzero(mode == MODE_COASTING)
    assert start + r.scenario.loss.timeout <= t[coasting[0]] <= start + 0.6
    assert end - 0.1 <= t[coasting[-1]] < end + 0.1
    assert np.all(mode[~np.isin(np.arange(len(t)), coasting)] == MODE_TRACKING)
    assert studies.return_delay(r, end) < 0.1
    assert np.max(np.abs(r.errors[-30:])) < 1.0


def test_box_leaving_the_image_counts_as_lost_at_once(loss: studies.LossStudy) -> None:
    r = loss.lost
    ev = studies.loss_events(r)[0]
    k = int(np.argmax(r["t"] >= ev["t_lost"]))
    half = r.scenario.camera.image_width - r.scenario.camera.cx
    assert r["x_i"][k] > half and np.all(r["x_i"][:k - 1] < half + 15.0)
    assert r["mode"][k] == MODE_LOST


def test_plain_law_keeps_an_offset_and_integral_action_removes_it(
        theorem2: studies.Theorem2Study) -> None:
    m = theorem2.metrics["moving"]
    # f_x and W 20 % too large on the circle. Measured: 25.6 px plain, 0.033 px integral.
    assert m["steady_offset_px"][0] > 5.0
    assert max(m["steady_offset_with_integral_px"]) < 1.0
    # The offset is of order |g_i| / (rho_i beta_i) (measured 21.2 against 25.6 px).
    assert 0.5 < m["predicted_offset_minus_g_over_rate_px"][0] / m["steady_offset_px"][0] < 2.0


def test_integral_action_keeps_eq9_when_the_model_is_exact(paper: Scenario) -> None:
    exact = dataclasses.replace(paper, controller=dataclasses.replace(paper.controller,
                                                                      integral=True))
    r = simulate(with_simulation(exact, duration=40.0))
    plain = simulate(with_simulation(paper, duration=40.0))
    t, e = r["t"], r.errors
    rates = np.array(paper.controller.rates)
    deviation = np.max(np.abs(e - e[0] * np.exp(-rates * t[:, None])), axis=0) / np.abs(e[0])
    assert np.all(deviation <= 0.5 * rates / 30.0)  # the same bound as the law alone (ZOH)
    np.testing.assert_allclose(e, plain.errors, atol=0.01 * np.max(np.abs(e[0])))


def test_eq16_holds_along_the_simulated_loop() -> None:
    from tiltrack.experiments.theorem2 import mismatch_rates

    fine = with_simulation(load_builtin("mismatch"), duration=20.0, control_rate=300.0)
    rates = mismatch_rates(simulate(fine))
    v = 0.5 * np.sum(rates.errors**2, axis=1)
    measured = np.gradient(v, rates.t)[1:-1]
    gap = np.max(np.abs(measured - rates.lyapunov_rate[1:-1])) / np.max(np.abs(measured))
    assert gap < 1e-3  # measured 5e-3 at 30 Hz, first order in the period
    # And dV/dt goes positive at times: f + delta f < 0 somewhere, eq. 17 fails there.
    assert np.any(rates.lyapunov_rate > 0)


def test_theorem2_bounds_finite_for_a_static_target_unbounded_on_the_circle(
        theorem2: studies.Theorem2Study) -> None:
    rates = np.array(theorem2.static.scenario.controller.rates)
    static = np.nan_to_num(theorem2.static_bounds, nan=0.0)
    assert np.all(static < rates)  # Theorem 2 holds: rho_i beta_i > delta~_i ...
    assert np.max(np.abs(theorem2.static.errors[-1])) < 1e-3  # ... and the errors vanish
    floors = theorem2.floors
    x_bound = theorem2.moving_bounds[:, 0]
    small, large = x_bound[np.argmin(np.abs(floors - 0.1))], x_bound[np.argmin(np.abs(floors - 10))]
    assert small > 10 * large  # grows as the error shrinks: no finite Q~ near X_e = 0
    assert small > rates[0]


def test_robustness_maps(theorem2: studies.Theorem2Study) -> None:
    plain, integral = theorem2.plain_map, theorem2.integral_map
    lv = list(plain.levels)
    g1 = list(plain.gain_scales).index(1.0)
    converged = 0
    assert np.all(plain.fractions[:, lv.index(0.0), converged] == 1.0)
    assert plain.fractions[g1, lv.index(0.2), converged] == 0.0
    assert np.all(integral.fractions[g1, [lv.index(0.1), lv.index(0.2), lv.index(0.3)],
                                     converged] == 1.0)
    # Offsets shrink as the gain grows (order |g| / (rho beta)).
    column = plain.median_offset_px[:, lv.index(0.2)]
    assert np.all(np.diff(column) < 0)


def test_seeded_runs_are_identical_and_seeds_matter() -> None:
    noisy = with_simulation(load_builtin("noisy"), duration=10.0)
    a, b = simulate(noisy), simulate(noisy)
    np.testing.assert_array_equal(a.trace, b.trace)
    other = simulate(with_simulation(noisy, seed=2))
    assert not np.array_equal(np.nan_to_num(a.trace), np.nan_to_num(other.trace))
    batch = simulate_batch([noisy, noisy])
    np.testing.assert_array_equal(batch.trial(0).trace, a.trace)  # trial 0 draws (seed, 0)
    assert not np.array_equal(np.nan_to_num(batch.trial(1).trace), np.nan_to_num(a.trace))


def test_batch_of_the_full_loop_equals_one_by_one_without_random_faults() -> None:
    runs = [with_simulation(load_builtin(n), duration=10.0) for n in ("static", "quantized",
                                                                      "mismatch")]
    batch = simulate_batch(runs)
    for i, s in enumerate(runs):
        np.testing.assert_array_equal(batch.trial(i).trace, simulate(s).trace)


def test_wrong_wheel_base_is_seen_in_odometry_only(paper: Scenario) -> None:
    wrong = dataclasses.replace(paper, nominal=dataclasses.replace(paper.nominal,
                                                                   wheel_base_error=0.1),
                                estimator=dataclasses.replace(paper.estimator, kind="kalman"))
    r = simulate(with_simulation(wrong, duration=60.0))
    # Turns come out 10 % weaker than commanded, yet the loop still converges in the image.
    w_applied = (r["wheel_r"] - r["wheel_l"]) / paper.robot.wheel_base
    np.testing.assert_allclose(w_applied, r["w"] * 1.1, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(r.errors[-300:])) < 2.0


def test_principal_point_error_shifts_the_set_point() -> None:
    s = load_builtin("static")
    shifted = dataclasses.replace(s, nominal=dataclasses.replace(s.nominal, cx=165.0),
                                  estimator=dataclasses.replace(s.estimator, kind="none"))
    r = simulate(shifted)
    # The controller centres the target on the column it believes central, u = 165: that is
    # x_i = u - c_x = +5 px in the true camera.
    np.testing.assert_allclose(r["x_i"][-1], 5.0, atol=1e-3)
    np.testing.assert_allclose(r["x_i_meas"][-1], 0.0, atol=1e-3)


def test_idealized_copy_is_ideal() -> None:
    for name in ("noisy", "quantized", "singular", "lost", "mismatch_integral"):
        assert idealized(load_builtin(name)).is_ideal
        assert not load_builtin(name).is_ideal


def test_repeated_rejections_count_as_a_loss(paper: Scenario) -> None:
    # Half the detections are 200 px off and the timeout is long: the target stays in the image
    # and detections keep arriving, so a loss can only come from `reject_limit` rejections.
    s = dataclasses.replace(
        paper,
        sensing=dataclasses.replace(paper.sensing, outlier_probability=0.5, outlier_px=200.0),
        estimator=dataclasses.replace(paper.estimator, kind="kalman"),
        loss=dataclasses.replace(paper.loss, reject_limit=3, timeout=10.0))
    r = simulate(with_simulation(s, duration=20.0))
    mode = r["mode"].astype(int)
    entries = np.flatnonzero((mode[1:] == MODE_LOST) & (mode[:-1] != MODE_LOST)) + 1
    assert entries.size >= 1
    cam = s.camera
    assert np.all(np.abs(r["x_i"]) < cam.cx) and np.all(np.abs(r["y_i"]) < cam.cy)
    off = np.abs(r["x_i_meas"] - r["x_i"])
    for k in entries:
        delivered = np.flatnonzero(np.isfinite(off[:k + 1]))[-3:]
        assert delivered.size == 3 and np.any(off[delivered] > 100.0)
        assert np.any(mode[k:] == MODE_TRACKING)  # and it is found again
    # With the default limit of 5, losses are rarer.
    relaxed = simulate(with_simulation(dataclasses.replace(
        s, loss=dataclasses.replace(s.loss, reject_limit=5)), duration=20.0))
    fewer = np.count_nonzero(np.diff((relaxed["mode"] == MODE_LOST).astype(int)) == 1)
    assert fewer < entries.size
    assert np.all(np.isfinite(r.commands))
