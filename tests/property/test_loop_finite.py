"""For any fault settings and target motion, the full loop's commands stay finite."""

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.strategies import reals
from tiltrack.params import Actuators, Estimator, Nominal, Sensing, Simulation, Supervisor
from tiltrack.scenario import load_builtin

faults = st.fixed_dictionaries({
    "sensing": st.builds(Sensing, noise_px=reals(0, 20), drop_probability=reals(0, 0.9),
                         drop_burst=reals(1, 20), latency_frames=st.integers(0, 10),
                         outlier_probability=reals(0, 0.5), outlier_px=reals(0, 500)),
    "estimator": st.builds(Estimator, kind=st.sampled_from(["kalman", "turn_rate", "true",
                                                            "none"])),
    "nominal": st.builds(Nominal, fx_error=reals(-0.5, 0.5), width_error=reals(-0.5, 0.5),
                         wheel_base_error=reals(-0.5, 0.5)),
    "actuators": st.builds(Actuators, max_wheel_speed=reals(0.01, 2.0),
                           wheel_quantum=reals(0, 0.05), max_tilt_rate=reals(0.1, 3.0)),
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
