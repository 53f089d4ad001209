"""The console's hand on the controller (issue 13, begun), in the real loop: no command leaves
the run as it was; the emergency stop zeroes the commands from the next step and stays latched
until resumed; a new desired feature is where the image error then decays to; a bad value is
refused with the one-line reason of a ROS parameter, the controller unchanged."""

import numpy as np
from numpy.typing import NDArray

from tests.conftest import with_simulation
from tiltrack.console.operator import ConsoleOperator
from tiltrack.console.protocol import parse_command
from tiltrack.scenario import load_builtin
from tiltrack.sim.layout import COL
from tiltrack.sim.loop import Delivery, run_loop


class Scheduled:
    """The operator, with console messages sent at given times."""

    def __init__(self, operator: ConsoleOperator, messages: list[tuple[float, str]]) -> None:
        self.operator, self.refused = operator, []
        self.messages = sorted(messages, key=lambda m: m[0])  # stable: in order at one time

    def step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
             tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]) -> NDArray[np.void]:
        while self.messages and self.messages[0][0] <= t + 1e-9:
            reason = self.operator.apply(parse_command(self.messages.pop(0)[1], (320, 240)))
            if reason is not None:
                self.refused.append(reason)
        return self.operator.step(t, dt, delivery, odometry, tilt, true_velocity)


def _run(scenario, messages):  # type: ignore[no-untyped-def]
    driver = Scheduled(ConsoleOperator(scenario), messages)
    traces, _ = run_loop([scenario], 1, controller=driver)
    return traces[0], driver


def test_without_commands_the_operated_run_is_the_onboard_run() -> None:
    noisy = with_simulation(load_builtin("noisy"), duration=10.0)
    trace, _ = _run(noisy, [])
    onboard, _ = run_loop([noisy], 1)
    np.testing.assert_array_equal(trace, onboard[0])


def test_the_emergency_stop_is_at_the_next_step_and_latched_until_resume() -> None:
    paper = with_simulation(load_builtin("straight"), duration=12.0)
    trace, _ = _run(paper, [(3.0, '{"type": "stop"}'), (5.0, '{"type": "pause"}'),
                            (6.0, '{"type": "track"}'), (8.0, '{"type": "resume"}')])
    t, u = trace[:, COL["t"]], trace[:, [COL["v"], COL["w"], COL["w_t"]]]
    wheels = trace[:, [COL["wheel_r"], COL["wheel_l"]]]
    assert np.all(np.abs(u[(t > 0.1) & (t < 3.0 - 1e-9)]).sum(axis=1) > 0)  # it was moving
    stopped = (t >= 3.0 - 1e-9) & (t < 8.0 - 1e-9)  # a track command does not lift the stop
    assert np.all(u[stopped] == 0.0) and np.all(wheels[stopped] == 0.0)
    assert np.abs(u[t >= 8.0 - 1e-9]).sum(axis=1)[1:].min() > 0  # going again after resume


def test_a_new_desired_feature_is_where_the_error_decays_to() -> None:
    static = with_simulation(load_builtin("static"), duration=55.0)
    trace, driver = _run(static, [(25.0, '{"type": "set", "parameters": '
                                         '{"desired": [20.0, -10.0, 40.0]}}')])
    assert driver.refused == []
    assert driver.operator.scenario.controller.desired == (20.0, -10.0, 40.0)
    t = trace[:, COL["t"]]
    before = trace[(t > 24.0) & (t < 25.0)]
    np.testing.assert_allclose(before[:, [COL["x_i"], COL["y_i"], COL["d_x"]]],
                               np.broadcast_to(static.controller.desired, (len(before), 3)),
                               atol=0.5)
    end = trace[t > 53.0][:, [COL["x_i"], COL["y_i"], COL["d_x"]]]
    np.testing.assert_allclose(end, np.broadcast_to([20.0, -10.0, 40.0], end.shape), atol=0.5)


def test_a_bad_value_is_refused_with_its_one_line_reason_and_changes_nothing() -> None:
    static = with_simulation(load_builtin("static"), duration=4.0)
    trace, driver = _run(static, [(1.0, '{"type": "set", "parameters": {"rho": [-1, 1, 1]}}'),
                                  (1.0, '{"type": "set", "parameters": '
                                        '{"desired": [0, 500, 35]}}')])
    assert driver.refused[0] == "rho refused: controller.rho[0]: must be in (0, 1000] (got -1.0)"
    assert driver.refused[1].startswith("desired refused: controller.desired[1]: must be in")
    assert driver.operator.scenario == static
    onboard, _ = run_loop([static], 1)
    np.testing.assert_array_equal(trace, onboard[0])


def test_the_pages_state_gives_eq_6s_errors_and_no_nan() -> None:
    # A hand case: features (5, -2, 30) against the desired (0, 0, 35): X_e = (-5, 2, 5) px
    # (eq. 6: desired minus features); NaN (no target velocity yet) becomes None (JSON null).
    import json

    from tiltrack.control.controller import STEP_OUTPUT

    operator = ConsoleOperator(load_builtin("static"))
    record = np.zeros((), STEP_OUTPUT)
    record["features"] = (5.0, -2.0, 30.0)
    record["si"] = 300.0
    record["velocity"] = (np.nan, 0.0, 0.0)
    state = operator.state(1.25, record)
    assert state["errors"] == [-5.0, 2.0, 5.0] and state["desired"] == [0.0, 0.0, 35.0]
    assert state["velocity"] == [None, 0.0, 0.0] and state["mode"] == "tracking"
    assert state["si_threshold"] == operator.scenario.supervisor.si_threshold
    json.dumps(state, allow_nan=False)  # valid JSON throughout
