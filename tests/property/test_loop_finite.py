"""For any fault settings and target motion, the full loop's commands stay finite."""

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.strategies import reals
from tiltrack.params import Actuators, Estimator, Nominal, Sensing, Simulation, Supervisor
from tiltrack.scenario import load_builtin


@st.composite
def actuators(draw: st.DrawFn) -> Actuators:
    """Wheel and tilt limits, with a wheel quantum no coarser than the speed limit (as
    `Actuators` requires: its levels are the quantum's multiples within the limit)."""
    speed = draw(reals(0.01, 2.0))
    return Actuators(max_wheel_speed=speed, wheel_quantum=draw(reals(0, min(0.05, speed))),
                     max_tilt_rate=draw(reals(0.1, 3.0)))


faults = st.fixed_dictionaries({
    "sensing": st.builds(Sensing, noise_px=reals(0, 20), drop_probability=reals(0, 0.9),
                         drop_burst=reals(1, 20), latency_frames=st.integers(0, 10),
                         outlier_probability=reals(0, 0.5), outlier_px=reals(0, 500)),
    "estimator": st.builds(Estimator, kind=st.sampled_from(["kalman", "turn_rate", "true",
                                                            "none"])),
    "nominal": st.builds(Nominal, fx_error=reals(-0.5, 0.5), width_error=reals(-0.5, 0.5),
                         wheel_base_error=reals(-0.5, 0.5)),
    "actuators": actuators(),
    "supervisor": st.builds(Supervisor, enabled=st.booleans()),
    "seed": st.integers(0, 2**31),
    "name": st.sampled_from(["paper", "straight", "singular", "lost"]),
})


@settings(max_examples=60)
@given(faults)
def test_commands_and_wheels_stay_finite(case: dict) -> None:
    from tiltrack.sim import simulate

    base = load_builtin(case["name"])
    scenario = dataclasses.replace(
        base, sensing=case["sensing"], estimator=case["estimator"], nominal=case["nominal"],
        actuators=dataclasses.replace(case["actuators"], tilt_min=base.actuators.tilt_min,
                                      tilt_max=base.actuators.tilt_max),
        supervisor=case["supervisor"],
        simulation=Simulation(duration=6.0, seed=case["seed"]))
    r = simulate(scenario)
    for name in ("v", "w", "w_t", "wheel_r", "wheel_l", "robot_z", "robot_x", "tilt",
                 "target_vx_est", "target_vy_est", "target_vz_est"):
        assert np.all(np.isfinite(r[name])), name


boxes = st.one_of(st.none(), st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6),
                                       st.floats(-1e3, 1e6)))


@settings(max_examples=200)
@given(st.sampled_from(["noisy", "paper", "singular", "lost"]),
       st.lists(st.tuples(boxes, reals(-3.0, 3.0), reals(0.0, 0.5)), min_size=1, max_size=12))
def test_the_compiled_step_gives_finite_commands_within_the_limits_for_any_box(
        name: str, steps: list) -> None:
    # Any box (zero or negative widths, far outside the image, none at all), any tilt, any
    # latency: a finite command, within the controller's limits, whatever the mode.
    from tiltrack.control.controller import ControllerStepper

    scenario = load_builtin(name)
    limits = scenario.nominal.resolve_limits(scenario.actuators)
    stepper = ControllerStepper(scenario)
    dt = scenario.simulation.dt
    for k, (box, tilt, latency) in enumerate(steps):
        t = k * dt
        features = None if box is None else np.array(box)
        out = stepper.step(t, dt, features, t - latency, (0.0, 0.0, 0.0, tilt), (0.0, 0.0, 0.0),
                           tilt)
        u = out["command"]
        assert np.all(np.isfinite(u)), (k, box)
        half = 0.5 * scenario.robot.wheel_base * abs(u[1])
        assert abs(u[0]) + half <= limits["max_wheel_speed"] * (1 + 1e-12)
        assert abs(u[2]) <= limits["max_tilt_rate"] * (1 + 1e-12)
