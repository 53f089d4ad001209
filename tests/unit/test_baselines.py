"""The baseline controllers (`[controller] kind`): each against a hand-computed case or an
independent solver, ibvs against eq. 12 where the math says they agree, and each driving the
one loop to its set point on a static target."""

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given

from tests.strategies import reals
from tiltrack.control.baselines import (
    ibvs_command,
    interaction_matrix,
    learned_command,
    pbvs_command,
    pid_advance,
    pid_command,
)
from tiltrack.control.laws import LAW_PARAMS, LAW_STATE
from tiltrack.control.tsai_song import tsai_song_law
from tiltrack.controllers import CONTROLLERS
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import ParameterError
from tiltrack.scenario import load_builtin, scenario_from_dict
from tiltrack.sim.engine import simulate

NOMINAL = {"fx": 294.0, "fy": 312.0, "width": 0.12, "dy": 0.05}


def _record(dtype: np.dtype) -> np.record:
    return np.zeros(1, dtype).view(np.recarray)[0]


def _nominal() -> np.record:
    nom = _record(np.dtype([(k, "f8") for k in NOMINAL]))
    for k, v in NOMINAL.items():
        setattr(nom, k, v)
    return nom


@given(reals(-80, 80), reals(-60, 60), reals(15, 60), reals(-0.6, 0.6), reals(-3, 3))
def test_ibvs_is_eq_12_on_a_static_target(x: float, y: float, d: float, tilt: float,
                                         heading: float) -> None:
    # No target velocity: A_i = C_i = 0 in eq. 5, and eq. 12 is u = B_i^-1 diag(rho beta) X_e,
    # the IBVS law with lambda_i = rho_i beta_i and the exact inverse (no damping above si_on).
    feats, desired = np.array([x, y, d]), np.array([0.0, 0.0, 35.0])
    rates = np.array([0.3125, 0.75, 0.25])
    v, w, w_t, det = ibvs_command(feats, math.sin(tilt), math.cos(tilt), math.sin(heading),
                                  math.cos(heading), desired, rates, 50.0, 300.0, 280.0,
                                  _nominal())
    ref = tsai_song_law(x, y, d, tilt, heading, 0.0, 0.0, 0.0, *desired, *rates,
                        *NOMINAL.values())
    np.testing.assert_allclose([v, w, w_t], ref[:3], rtol=1e-7, atol=1e-10)
    assert det == pytest.approx(ref[3], rel=1e-9)


def test_damped_ibvs_is_the_least_squares_solution_with_damping() -> None:
    # Below si_on: u minimises |L u - r|^2 + mu^2 |u|^2, i.e. lstsq of [L; mu I] u = [r; 0].
    feats, desired, gain = np.array([12.0, 40.0, 28.0]), np.array([0.0, 0.0, 35.0]), \
        np.array([0.3, 0.7, 0.2])
    tilt, heading, damping, si, si_on = 0.4, 0.2, 50.0, 120.0, 280.0
    nom = _nominal()
    v, w, w_t, _ = ibvs_command(feats, math.sin(tilt), math.cos(tilt), math.sin(heading),
                                math.cos(heading), desired, gain, damping, si, si_on, nom)
    lm = np.array(interaction_matrix(feats, math.sin(tilt), math.cos(tilt), math.sin(heading),
                                     math.cos(heading), nom)).reshape(3, 3)
    mu = damping * (1 - si / si_on)
    stacked = np.vstack([lm, mu * np.eye(3)])
    rhs = np.r_[gain * (desired - feats), np.zeros(3)]
    expected = np.linalg.lstsq(stacked, rhs, rcond=None)[0]
    np.testing.assert_allclose([v, w, w_t], expected, rtol=1e-9)
    # The damping shrinks the command where the plain inverse would grow.
    plain = np.linalg.solve(lm, gain * (desired - feats))
    assert np.linalg.norm(expected) < np.linalg.norm(plain)


def test_pid_by_hand() -> None:
    prm, law = _record(LAW_PARAMS), _record(LAW_STATE)
    prm.pid_kp[:] = (0.3, 0.5, 0.5)
    prm.pid_ki[:] = (0.1, 0.2, 0.0)
    prm.pid_kd[:] = (0.05, 0.0, 0.1)
    nom, desired = _nominal(), np.array([0.0, 0.0, 35.0])
    feats, dt = np.array([10.0, 5.0, 30.0]), 0.1
    # Range error z_c - z_c* = f_x W (1/30 - 1/35) m; x_e / f_x = -10/294; -y_e / f_y = 5/312.
    e = np.array([294 * 0.12 * (1 / 30 - 1 / 35), -10 / 294, 5 / 312])
    u = pid_command(feats, desired, law, prm, nom, dt)  # first step: no I, no D yet
    np.testing.assert_allclose(u, [0.3 * e[0], 0.5 * e[1], 0.5 * e[2]], rtol=1e-12)
    assert u[0] > 0 and u[1] < 0 and u[2] > 0  # too far: on; right of centre: turn right; up
    pid_advance(feats, desired, law, nom, dt, True, False, False, False)
    feats2 = np.array([8.0, 4.0, 31.0])
    e2 = np.array([294 * 0.12 * (1 / 31 - 1 / 35), -8 / 294, 4 / 312])
    u2 = pid_command(feats2, desired, law, prm, nom, dt)
    expected = prm.pid_kp * e2 + prm.pid_ki * e * dt + prm.pid_kd * (e2 - e) / dt
    np.testing.assert_allclose(u2, expected, rtol=1e-12)
    # Anti-windup: a channel the limits cut (here w) keeps its integral.
    pid_advance(feats2, desired, law, nom, dt, True, False, True, False)
    np.testing.assert_allclose(law.base_i, [(e[0] + e2[0]) * dt, e[1] * dt, (e[2] + e2[2]) * dt],
                               rtol=1e-12)
    pid_advance(feats2, desired, law, nom, dt, False, False, False, False)  # not driving:
    assert not law.base_on and np.all(law.base_i == 0.0)  # it starts afresh


def test_pbvs_by_hand() -> None:
    # The robot at the origin heading +z; the target 1.5 m ahead, 0.4 m to the left, 0.3 m up,
    # walking at (0.1, 0, -0.05) m/s; tilt 0.1.
    nom, gain, desired = _nominal(), np.array([0.3, 0.8, 0.6]), np.array([0.0, 0.0, 35.0])
    target, velocity, tilt = np.array([0.4, 0.3, 1.5]), np.array([0.1, 0.0, -0.05]), 0.1
    c = camera_coordinates(0.0, 0.0, 0.0, tilt, *target, NOMINAL["dy"])
    feats = np.array(features_from_camera(*c, NOMINAL["fx"], NOMINAL["fy"], NOMINAL["width"]))
    v, w, w_t = pbvs_command(feats, 0.0, 0.0, 0.0, tilt, 0.0, 1.0, math.sin(tilt),
                             math.cos(tilt), velocity, desired, gain, nom)
    rho, h, dy = math.hypot(0.4, 1.5), 0.3, NOMINAL["dy"]
    r = math.sqrt(rho**2 + h**2 - dy**2)
    alpha = math.atan2(0.4, 1.5)
    z_star = 294 * 0.12 / 35
    assert v == pytest.approx(0.3 * (r - z_star) * math.cos(alpha) - 0.05, rel=1e-9)
    bearing_rate = (1.5 * 0.1 - 0.4 * -0.05) / rho**2
    assert w == pytest.approx(0.8 * alpha + bearing_rate, rel=1e-9)
    rho_rate = (0.4 * 0.1 + 1.5 * -0.05) / rho
    aim = math.atan2(h, rho) - math.asin(dy / math.hypot(rho, h))
    assert w_t == pytest.approx(0.6 * (aim - tilt) - h * rho_rate / (rho**2 + h**2), rel=1e-9)


@given(reals(-80, 80), reals(-60, 60), reals(15, 60), reals(-3, 3), reals(-0.5, 0.5),
       reals(-0.5, 0.5), reals(-0.2, 0.2))
def test_the_learned_policy_is_its_matrix_on_its_inputs_by_hand(
        x: float, y: float, d: float, heading: float, vx: float, vz: float, vy: float) -> None:
    from tiltrack.control.laws import LEARNED_INPUTS, LEARNED_WEIGHTS
    from tiltrack.params import Controller

    weights = np.array(Controller().learned_weights)
    assert len(LEARNED_INPUTS) == 6 and weights.shape == (LEARNED_WEIGHTS,)
    feats, desired = np.array([x, y, d]), np.array([10.0, -5.0, 35.0])
    fx, fy, width = NOMINAL["fx"], NOMINAL["fy"], NOMINAL["width"]
    # The robot looks along (sin heading, cos heading) in (x, z); across is to its right.
    forward = vx * math.sin(heading) + vz * math.cos(heading)
    across = vx * math.cos(heading) - vz * math.sin(heading)
    s = np.array([fx * width / d - fx * width / 35.0, (10.0 - x) / fx, -(-5.0 - y) / fy,
                  forward, across, vy])
    u = learned_command(feats, desired, math.sin(heading), math.cos(heading),
                        np.array([vx, vy, vz]), weights, _nominal())
    np.testing.assert_allclose(u, weights.reshape(3, 6) @ s, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_each_controller_brings_a_static_target_to_its_set_point(kind: str) -> None:
    s = load_builtin("static")
    r = simulate(dataclasses.replace(s, controller=dataclasses.replace(s.controller, kind=kind)))
    assert np.all(np.abs(r.errors[-30:]) < 0.5), kind
    assert np.all(np.isfinite(r.commands))


def test_every_registered_kind_reaches_a_command_of_its_own() -> None:
    # The registry is the one list of kinds: distinct codes, gains that are [controller] keys,
    # and the compiled step dispatches each code to its own command (no two kinds' first
    # commands agree on the same run).
    from tiltrack.params import CONTROLLER_KINDS, Controller

    assert CONTROLLER_KINDS == tuple(CONTROLLERS)
    assert sorted(e.code for e in CONTROLLERS.values()) == list(range(len(CONTROLLERS)))
    keys = {f.name for f in dataclasses.fields(Controller)}
    assert all(set(e.gains) <= keys for e in CONTROLLERS.values())
    s = load_builtin("static")
    first = {}
    for kind in CONTROLLERS:
        run = dataclasses.replace(s, simulation=dataclasses.replace(s.simulation, duration=0.5),
                                  controller=dataclasses.replace(s.controller, kind=kind))
        first[kind] = simulate(run).commands[:5]
    for a, b in itertools.combinations(CONTROLLERS, 2):
        assert not np.allclose(first[a], first[b]), (a, b)


def test_a_bad_kind_or_gain_is_one_line() -> None:
    with pytest.raises(ParameterError, match=r"^controller\.kind: must be one of tsai_song, "
                       r"ibvs, pid, pbvs, learned \(got 'lqr'\)$"):
        scenario_from_dict({"controller": {"kind": "lqr"}})
    with pytest.raises(ParameterError, match=r"^controller\.pbvs_gain\[1\]: must be in \(0, 100\]"):
        scenario_from_dict({"controller": {"pbvs_gain": [0.3, 0.0, 0.8]}})
    with pytest.raises(ParameterError, match=r"^simulation\.hold: must be 'zoh' with a baseline"):
        scenario_from_dict({"controller": {"kind": "pid"}, "simulation": {"hold": "continuous"},
                            "estimator": {"kind": "true"}, "supervisor": {"enabled": False}})
