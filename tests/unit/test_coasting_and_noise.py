"""Coasting, the reacquisition by the gate, the predicted search, the noise estimate and the
Huber updates (issue 16), piece by piece: against scipy, hand-computed cases, finite
differences, and one controller fed known detections."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given
from hypothesis import strategies as st

from tests.oracle.kalman import kalman_predict
from tests.strategies import reals
from tiltrack.control.controller import ControllerStepper
from tiltrack.control.modes import MODE_COASTING, MODE_LOST, MODE_TRACKING
from tiltrack.control.supervision import (
    SUPERVISOR_PARAMS,
    bearing_and_rate,
    coast_trusted,
    sweep_offset,
)
from tiltrack.estimation import tracker
from tiltrack.estimation.tracker import TRACKER_PARAMS, TRACKER_SCRATCH, TRACKER_STATE
from tiltrack.model.projection import MIN_DEPTH, camera_coordinates, features_from_camera
from tiltrack.params import Scenario
from tiltrack.scenario import legacy_tracking, load_builtin

DT = 1 / 30


def _record(dtype: np.dtype) -> np.record:
    return np.zeros(1, dtype).view(np.recarray)[0]


def test_the_median_is_that_of_chi_square_with_3_degrees_of_freedom() -> None:
    assert tracker.CHI2_3_MEDIAN == pytest.approx(scipy.stats.chi2.ppf(0.5, 3), rel=1e-12)


def test_the_sweep_swings_wider_each_time() -> None:
    # Rate 1 rad/s, steps of 0.5 rad, first to the left: 0 -> +0.5 (0.5 s) -> -1.0 (1.5 s)
    # -> +1.5 (2.5 s) -> ...
    for elapsed, offset in ((0.0, 0.0), (0.25, 0.25), (0.5, 0.5), (1.0, 0.0), (2.0, -1.0),
                            (3.0, 0.0), (3.5, 0.5), (4.5, 1.5), (5.0, 1.0)):
        assert sweep_offset(elapsed, 1.0, 0.5, 1.0) == pytest.approx(offset, abs=1e-12)
        assert sweep_offset(elapsed, 1.0, 0.5, -1.0) == pytest.approx(-offset, abs=1e-12)
    # Never beyond half a turn either way; a search that may not turn stays put.
    swing = [sweep_offset(t, 1.0, 0.5, 1.0) for t in np.linspace(0.0, 60.0, 601)]
    assert math.pi - 0.1 < max(swing) <= math.pi + 1e-12
    assert -math.pi - 1e-12 <= min(swing) < -math.pi + 0.1
    assert sweep_offset(10.0, 0.0, 0.5, 1.0) == 0.0


@given(reals(-3, 3), reals(0.2, 3), reals(-1, 1), reals(-1, 1), reals(-1, 1), reals(-1, 1))
def test_the_bearing_rate_is_the_bearing_s_derivative(px: float, pz: float, vx: float, vz: float,
                                                     ox: float, oz: float) -> None:
    pz += oz  # ahead of the robot
    bearing, rate = bearing_and_rate(px, pz, vx, vz, oz, ox)
    assert bearing == pytest.approx(math.atan2(px - ox, pz - oz))
    h = 1e-6
    ahead, _ = bearing_and_rate(px + h * vx, pz + h * vz, vx, vz, oz, ox)
    behind, _ = bearing_and_rate(px - h * vx, pz - h * vz, vx, vz, oz, ox)
    assert rate == pytest.approx((ahead - behind) / (2 * h), rel=1e-5, abs=1e-7)


def test_the_prediction_is_trusted_within_the_horizon_and_the_view() -> None:
    prm = _record(SUPERVISOR_PARAMS)
    prm.coast_horizon, prm.coast_spread, prm.image_w, prm.image_h = 8.0, 1.0, 320.0, 240.0
    assert coast_trusted(8.0, True, 160.0, 120.0, prm)
    assert not coast_trusted(8.01, True, 10.0, 10.0, prm)      # past the horizon
    assert not coast_trusted(1.0, False, 10.0, 10.0, prm)      # the predicted box outside
    assert not coast_trusted(1.0, True, 160.1, 10.0, prm)      # too wide a spread in x
    assert not coast_trusted(1.0, True, 10.0, 120.1, prm)      # or in y
    prm.coast_horizon = 0.0
    assert not coast_trusted(0.0, True, 0.0, 0.0, prm)         # coasting off


@given(st.integers(0, 10_000), reals(0.0, 3.0), reals(-0.6, 0.6), reals(-0.5, 0.5))
def test_the_predicted_spread_is_the_covariance_carried_into_the_image(
        seed: int, dt: float, heading: float, tilt: float) -> None:
    rng = np.random.default_rng(seed)
    trk, prm, scratch = _record(TRACKER_STATE), _record(TRACKER_PARAMS), _record(TRACKER_SCRATCH)
    nominal = {"fx": 294.0, "fy": 312.0, "width": 0.12, "dy": 0.05}
    oz, ox = 0.1, -0.2
    # A target ahead of the camera, and a random covariance.
    ahead = np.array([math.sin(heading), 0.3, math.cos(heading)]) * rng.uniform(0.8, 3.0)
    trk.kf_x[:] = np.r_[ahead + np.array([ox, 0.0, oz]), rng.normal(0, 0.2, 3)]
    a = rng.normal(0, 0.1, (6, 6))
    trk.kf_p[:] = a @ a.T + 1e-4 * np.eye(6)
    prm.accel_std = 0.05
    nom = _record(np.dtype([(k, "f8") for k in nominal]))
    for k, v in nominal.items():
        setattr(nom, k, v)
    sx, sy = tracker.predicted_spread(trk, prm, False, dt, oz, ox, math.sin(heading),
                                      math.cos(heading), math.sin(tilt), math.cos(tilt), nom,
                                      scratch)
    # The oracle: the covariance predicted by the numpy filter, through a finite-difference
    # Jacobian of the projection (eq. 2).
    x, p = kalman_predict(np.array(trk.kf_x), np.array(trk.kf_p), np.array(dt), np.array(0.05))
    depth = camera_coordinates(oz, ox, heading, tilt, x[0], x[1], x[2], nominal["dy"])[2]
    if depth <= MIN_DEPTH:  # predicted behind the camera: no spread to trust
        assert sx == sy == math.inf
        return

    def project(pos: np.ndarray) -> np.ndarray:
        c = camera_coordinates(oz, ox, heading, tilt, pos[0], pos[1], pos[2], nominal["dy"])
        f = features_from_camera(*c, nominal["fx"], nominal["fy"], nominal["width"])
        return np.array(f[:2])

    jac = np.empty((2, 3))
    for j in range(3):
        step = np.zeros(3)
        step[j] = 1e-6
        jac[:, j] = (project(x[:3] + step) - project(x[:3] - step)) / 2e-6
    cov = jac @ p[:3, :3] @ jac.T
    assert sx == pytest.approx(math.sqrt(cov[0, 0]), rel=1e-5)
    assert sy == pytest.approx(math.sqrt(cov[1, 1]), rel=1e-5)


# One controller fed known detections of a static target, the robot held still -------------

def _static(**estimator: object) -> Scenario:
    """`static` with the target 1.2 m ahead (a box about 30 px wide)."""
    s = load_builtin("static")
    return dataclasses.replace(s, estimator=dataclasses.replace(s.estimator, **estimator),
                               target=dataclasses.replace(s.target, z=1.2, x=0.1))


def _true_features(s: Scenario) -> np.ndarray:
    r, t = s.robot, s.target
    c = camera_coordinates(r.z, r.x, r.theta, r.tilt, t.x, t.y, t.z, s.camera.dy)
    return np.array(features_from_camera(*c, s.camera.fx, s.camera.fy, t.width))


class Feeder:
    """A `ControllerStepper` at the scenario's start pose, fed one detection a step."""

    def __init__(self, s: Scenario) -> None:
        self.stepper = ControllerStepper(s)
        self.pose = (s.robot.z, s.robot.x, s.robot.theta, s.robot.tilt)
        self.k = 0

    def step(self, features: np.ndarray | None) -> np.void:
        t = self.k * DT
        self.k += 1
        return self.stepper.step(t, DT, features, t, self.pose, self.pose[:3], self.pose[3])


@pytest.mark.parametrize("noise_px", [2.0, 4.0, 6.0])
def test_the_noise_estimate_finds_a_noise_it_was_not_told(noise_px: float) -> None:
    s = _static(measurement_noise_px=1.0)
    f, rng = _true_features(s), np.random.default_rng(3)
    feeder = Feeder(s)
    outs = [feeder.step(f + rng.normal(0.0, noise_px, 3)) for _ in range(1800)]
    late = np.array([o["noise_px"] for o in outs[900:]])
    assert np.median(late) == pytest.approx(noise_px, rel=0.2)
    assert np.mean([o["accepted"] for o in outs[900:]]) > 0.98
    assert all(o["mode"] == MODE_TRACKING for o in outs)


def test_the_noise_estimate_stays_at_the_configured_floor_and_ignores_gross_outliers() -> None:
    s = _static(measurement_noise_px=1.0)
    f, rng = _true_features(s), np.random.default_rng(4)
    feeder = Feeder(s)
    outs = []
    for k in range(1800):  # 0.3 px of real noise, and one detection in 50 60 px off
        z = f + rng.normal(0.0, 0.3, 3)
        if k % 50 == 49:
            z[0] += 60.0
        outs.append(feeder.step(z))
    assert max(o["noise_px"] for o in outs) < 1.1
    assert not any(o["accepted"] for k, o in enumerate(outs) if k % 50 == 49)


def test_rejections_in_a_row_give_way_to_a_huber_update_but_not_for_gross_outliers() -> None:
    s = _static(measurement_noise_px=1.0, adaptive_noise=False)
    f = _true_features(s)
    feeder = Feeder(s)
    for _ in range(60):
        feeder.step(f)
    # 8 px off (d^2 about 64: beyond the gate 16.27, within the gross gate 400): rejected
    # `robust_after` times, then weighted in, and the rejections no longer grow.
    off = f + np.array([8.0, 0.0, 0.0])
    first = [feeder.step(off) for _ in range(6)]
    assert [bool(o["accepted"]) for o in first] == [False, False, True, True, True, True]
    # Weighted: the law's features come from the filter, pulled toward the detection by less
    # than the gate allows (within sqrt(16.27) sigma of the prediction each time).
    assert f[0] < first[2]["features"][0] < off[0]
    assert all(o["mode"] == MODE_TRACKING for o in first)
    # 60 px off: a gross outlier, always rejected; `reject_limit` of them in a row are a loss.
    feeder = Feeder(s)
    for _ in range(60):
        feeder.step(f)
    gross = [feeder.step(f + np.array([60.0, 0.0, 0.0])) for _ in range(6)]
    assert not any(o["accepted"] for o in gross)
    assert gross[s.loss.reject_limit - 1]["mode"] == MODE_LOST


def test_coasting_ends_at_the_first_detection_within_the_gate() -> None:
    s = _static()
    f = _true_features(s)
    feeder = Feeder(s)
    for _ in range(60):
        feeder.step(f)
    hidden = [feeder.step(None) for _ in range(30)]  # 1 s without a detection
    assert hidden[int(s.loss.timeout / DT) - 2]["mode"] == MODE_TRACKING
    assert hidden[-1]["mode"] == MODE_COASTING
    back = feeder.step(f)
    assert back["accepted"] and back["mode"] == MODE_TRACKING


def test_after_a_loss_a_detection_within_the_gate_resumes_at_once() -> None:
    # The prediction's spread bound so tight that it is never trusted: no coasting, lost at
    # the timeout; the filter's prediction is kept for the gate.
    s = dataclasses.replace(_static(), loss=dataclasses.replace(load_builtin("static").loss,
                                                                coast_spread=1e-3))
    f = _true_features(s)
    for scenario, steps_to_track in ((s, 1), (legacy_tracking(s), s.loss.confirm_frames)):
        feeder = Feeder(scenario)
        for _ in range(60):
            feeder.step(f)
        hidden = [feeder.step(None) for _ in range(20)]  # lost at the timeout (0.5 s)
        assert hidden[-1]["mode"] != MODE_TRACKING and MODE_COASTING not in \
            {int(o["mode"]) for o in hidden}
        modes = [int(feeder.step(f)["mode"]) for _ in range(steps_to_track)]
        assert modes[-1] == MODE_TRACKING and MODE_TRACKING not in modes[:-1]
    # A detection far from the prediction still needs the confirmation frames.
    feeder = Feeder(s)
    for _ in range(60):
        feeder.step(f)
    for _ in range(20):
        feeder.step(None)
    far = f + np.array([60.0, 0.0, 0.0])
    modes = [int(feeder.step(far)["mode"]) for _ in range(s.loss.confirm_frames)]
    assert modes[-1] == MODE_TRACKING and MODE_TRACKING not in modes[:-1]


def test_a_wild_first_detection_never_drives_the_law() -> None:
    # A box 2 px wide where the target's is about 30: it starts a tentative track, which the
    # law does not act on (the zero command is held). The next, true box confirms the track
    # and, the wild one's depth being so uncertain, the estimate sits on it.
    s = _static()
    f = _true_features(s)
    wild = f.copy()
    wild[2] = 2.0
    feeder, fresh = Feeder(s), Feeder(s)
    first = feeder.step(wild)
    assert first["accepted"] and np.all(np.isnan(first["features"]))
    np.testing.assert_array_equal(first["command"], 0.0)
    second = feeder.step(f)
    np.testing.assert_allclose(second["features"], f, atol=0.5)
    # Its command is that of two true boxes, to a few per cent (the raw wild box would have
    # asked for the target 15 times farther away).
    fresh.step(f)
    true = fresh.step(f)
    np.testing.assert_allclose(second["command"], true["command"], rtol=0.05, atol=1e-3)
