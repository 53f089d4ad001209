"""The tracker in the real world (issue 16): occlusions of several seconds, a prediction that
turns out wrong, and detectors noisier than the filter was told.

The truths these runs are held to: the time from the target's return to tracking on a
detection again; the stated stop bound (the prediction's horizon, then the stop ramp); the
commands' finiteness and the wheels' limits; and, for the noise, the same run with the filter
told the true noise.
"""

import dataclasses

import numpy as np
import pytest

from tests.conftest import require_extra, with_simulation
from tiltrack.control.modes import (
    MODE_COASTING,
    MODE_LOST,
    MODE_SEARCHING,
    MODE_TRACKING,
)
from tiltrack.experiments import robustness as studies
from tiltrack.experiments.soak import stop_bound
from tiltrack.params import Scenario
from tiltrack.scenario import legacy_tracking, load_builtin, scenario_from_dict
from tiltrack.sim.engine import simulate
from tiltrack.sim.result import SimulationResult

PHASES = studies.OCCLUSION_PHASES_S


def _replace(s: Scenario, section: str, **changes: object) -> Scenario:
    return dataclasses.replace(s, **{section: dataclasses.replace(getattr(s, section),
                                                                  **changes)})


def _assert_safe(r: SimulationResult) -> None:
    """Finite commands and wheel speeds, the wheels within their limit."""
    assert np.all(np.isfinite(r.commands))
    wheels = np.concatenate([r["wheel_r"], r["wheel_l"]])
    assert np.all(np.isfinite(wheels))
    assert np.all(np.abs(wheels) <= r.scenario.actuators.max_wheel_speed + 1e-12)


def _last_detection_before(r: SimulationResult, t: float) -> float:
    seen = np.flatnonzero(np.isfinite(r["x_i_meas"]) & (r["t"] < t))
    return float(r["t"][seen[-1]])


@pytest.mark.parametrize("length", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
def test_an_occlusion_of_up_to_6_s_is_tracked_again_within_1_s(length: float) -> None:
    for phase in PHASES:
        r = simulate(studies.occluded_at(phase, length))
        # Measured: 0.03 s at every length and phase (before coasting: 0.07 s up to 3 s, then
        # 9.3 to 11.6 s).
        assert studies.return_delay(r, phase + length) < 1.0, (phase, length)
        hidden = (r["t"] >= phase + r.scenario.loss.timeout + 0.1) & (r["t"] < phase + length)
        mode = r["mode"].astype(int)
        if length <= 5.0:  # the prediction stays trusted: it coasts through, without a stop
            assert np.all(mode[hidden] == MODE_COASTING), (phase, length)
        _assert_safe(r)


@pytest.mark.parametrize("length", [8.0, 12.0])
def test_a_long_occlusion_stops_in_time_and_the_search_finds_the_target(length: float) -> None:
    for phase in PHASES:
        s = studies.occluded_at(phase, length)
        if phase == PHASES[0]:  # once with the wheels limited, the stop bound grows
            s = _replace(s, "actuators", max_wheel_speed=0.3, max_wheel_accel=1.0)
        r = simulate(s)
        back = phase + length
        events = studies.loss_events(r)
        assert len(events) == 1, (phase, length)
        ev = events[0]
        # The prediction runs out within the horizon of the last detection ...
        last = _last_detection_before(r, back)
        assert ev["t_lost"] <= last + s.loss.coast_horizon + s.simulation.dt + 1e-9
        # ... then the robot is stopped within the stated bound, and stays stopped (it turns
        # on the spot) until it has the target again.
        assert ev["t_stopped"] is not None and ev["t_found"] is not None
        assert ev["t_stopped"] - ev["t_lost"] <= stop_bound(s) + 1e-9, (phase, length)
        v = 0.5 * (r["wheel_r"] + r["wheel_l"])
        still = (r["t"] >= ev["t_stopped"]) & (r["t"] < ev["t_found"])
        np.testing.assert_allclose(v[still], 0.0, atol=1e-12)
        assert np.any(r["mode"][still] == MODE_SEARCHING)
        # Measured: found 0.07 s (8 s) and 1.6 to 1.7 s (12 s) after the target shows again.
        assert studies.return_delay(r, back) < 5.0, (phase, length)
        _assert_safe(r)


def test_a_target_that_turns_away_while_hidden_stops_the_robot_then_it_searches() -> None:
    # The target walks left across the view, turns away behind the occluder and walks off:
    # the prediction (straight on to the left) is wrong, and nothing contradicts it.
    s = scenario_from_dict({
        "target": {"motion": "waypoints", "z": 1.2, "x": -0.6, "y": 0.15,
                   "waypoints": [[1.2, 0.6], [4.2, 0.6]], "speed": 0.15, "loop": False},
        "sensing": {"occlusions": [[8.0, 40.0]]},
        "simulation": {"duration": 40.0}})
    r = simulate(s)
    mode, t = r["mode"].astype(int), r["t"]
    last = _last_detection_before(r, 40.0)
    assert last < 8.0
    # It coasts on the prediction, then never drives on it beyond the horizon: lost, the stop
    # ramp, and from then on it stands (turning on the spot) and searches.
    assert np.any(mode == MODE_COASTING)
    lost = int(np.argmax(mode == MODE_LOST))
    assert t[lost] <= last + s.loss.coast_horizon + s.simulation.dt + 1e-9
    v = 0.5 * (r["wheel_r"] + r["wheel_l"])
    after = t >= t[lost] + stop_bound(s)
    np.testing.assert_allclose(v[after], 0.0, atol=1e-12)
    assert np.all(np.isin(mode[after], (MODE_SEARCHING,)))
    assert np.any(np.abs(r["w"][after]) > 0.1)  # the search turns
    _assert_safe(r)


@pytest.mark.long
def test_the_face_walks_behind_an_occluder_for_4_s_and_is_tracked_again() -> None:
    require_extra("cv2")
    face = with_simulation(load_builtin("face"), duration=24.0)
    r = simulate(_replace(face, "sensing", occlusions=((12.0, 16.0),)))
    mode = r["mode"].astype(int)
    assert np.all(mode[(r["t"] > 11.0) & (r["t"] < 12.0)] == MODE_TRACKING)  # it had the face
    # Measured: coasting through, tracking again 0.03 s after the face shows.
    assert studies.return_delay(r, 16.0) < 1.0
    assert np.all(mode[r["t"] >= 17.0] == MODE_TRACKING)
    _assert_safe(r)


@pytest.fixture(scope="module")
def noise() -> studies.NoiseStudy:
    return studies.noise_study()


def test_the_filter_tracks_through_noise_it_was_not_told(noise: studies.NoiseStudy) -> None:
    # The filter assumes 0.5 px (the `noisy` scenario); the detector's noise is 0.5 to 5 px,
    # on the features or on the box's corners.
    assert noise.levels == (0.5, 1.0, 2.0, 3.0, 5.0)
    assert np.all(noise.tracking["after"] >= 0.95)
    # Within 1.5 times the image error of the same run with the filter told the true noise
    # (measured: at most 1.06 times).
    assert np.all(noise.rms_px["after"] <= 1.5 * noise.rms_px["told"])
    # Before the noise estimate, the same runs lost the target from 2 px on.
    assert np.all(noise.tracking["before"][:, 2:] < 0.5)


def test_commands_stay_finite_and_the_estimate_follows_the_real_noise() -> None:
    for model in studies.NOISE_MODELS:
        for level in (0.5, 5.0):
            r = simulate(studies.noise_trial(level, model, "after"))
            _assert_safe(r)
            late = r["t"] >= 60.0
            estimate = float(np.median(r["noise_px_est"][late]))
            if model == "features":  # the noise the filter models: each feature's own
                assert estimate == pytest.approx(level, rel=0.3), (model, level)
            else:  # on the corners, x_i and y_i (means of two edges) have level / sqrt 2,
                # d_x (a difference) level * sqrt 2: one estimate for all three lies between.
                assert level / np.sqrt(2) < estimate < level * np.sqrt(2), (model, level)


def test_gross_outliers_stay_out_of_the_noise_estimate_and_the_law() -> None:
    # `noisy` itself: 0.5 px edge noise, 2 % outliers 40 px off, drops and latency.
    noisy = load_builtin("noisy")
    r = simulate(noisy)
    late = r["t"] >= 60.0
    assert np.median(r["noise_px_est"][late]) < 1.0
    assert np.all(r["mode"].astype(int) == MODE_TRACKING)
    # The same faults with the filter trusting its 0.5 px: the image error is no smaller.
    trusting = simulate(legacy_tracking(noisy))
    e, e0 = r.errors[late, 0], trusting.errors[late, 0]
    assert np.sqrt(np.mean(e**2)) < 1.5 * np.sqrt(np.mean(e0**2))
