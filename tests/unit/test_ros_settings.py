"""The controller node's ROS parameters (tiltrack.control.settings): pure, no rclpy needed."""

import dataclasses

import pytest

from tiltrack.control.settings import (
    NODE_PARAMETERS,
    ROS_PARAMETERS,
    NodeSettings,
    apply_parameters,
    belief_scenario,
    parameter_values,
)
from tiltrack.params import ParameterError, Scenario


def test_belief_takes_the_nominal_values_and_no_truth(paper: Scenario) -> None:
    wrong = dataclasses.replace(paper, nominal=dataclasses.replace(paper.nominal, fx_error=0.2,
                                                                   width=0.15))
    belief = belief_scenario(wrong)
    assert belief.camera.fx == pytest.approx(294.0 * 1.2)
    assert belief.target.width == 0.15
    assert belief.nominal.is_exact
    assert paper.estimator.kind == "true" and belief.estimator.kind == "kalman"
    assert belief.sensing.is_ideal


def test_every_parameter_has_a_value(paper: Scenario) -> None:
    values = parameter_values(belief_scenario(paper), NodeSettings())
    assert set(values) == set(ROS_PARAMETERS) | set(NODE_PARAMETERS)
    assert values["rho"] == [0.0625, 0.125, 0.0625] and values["watchdog_timeout"] == 1.0


@pytest.mark.parametrize(("changes", "reason"), [
    ({"rho": [-1.0, 0.125, 0.0625]}, "rho refused: controller.rho[0]: must be in (0, 1000] (got -1.0)"),
    ({"beta": [1.0, 2.0]}, "beta refused: controller.beta: expected a list of 3 numbers"),
    ({"desired": [0.0, 500.0, 35.0]}, "controller.desired[1]: must be in [-120, 120] px"),
    ({"fx": 0.0}, "fx refused: camera.fx: must be in (0, 100000] px (got 0.0)"),
    ({"cx": 400.0}, "camera.cx: must be in [0, 320]"),
    ({"target_width": -0.1}, "target.width: must be in (0, 10] m"),
    ({"watchdog_timeout": 0.0}, "watchdog_timeout: must be in (0, 60] s (got 0.0)"),
    ({"detection_latency": 9.0}, "detection_latency: must be in [0, 5] s"),
    ({"tilt_joint": ""}, "tilt_joint: must be a non-empty joint name"),
    ({"coast_horizon": -1.0}, "coast_horizon refused: loss.coast_horizon: must be in [0, 600] s"),
    ({"search": "spiral"}, "search refused: loss.search: must be one of predicted, last_seen"),
])
def test_bad_values_are_refused_with_the_reason(paper: Scenario, changes: dict[str, object],
                                                reason: str) -> None:
    belief, settings = belief_scenario(paper), NodeSettings()
    with pytest.raises(ParameterError) as info:
        apply_parameters(belief, settings, changes)
    assert reason in str(info.value) and "\n" not in str(info.value)


def test_a_good_change_is_applied_and_the_inputs_stay(paper: Scenario) -> None:
    belief, settings = belief_scenario(paper), NodeSettings()
    new, new_settings = apply_parameters(belief, settings, {
        "rho": [0.1, 0.2, 0.3], "image_width": 640, "cx": 320.0, "watchdog_timeout": 2,
        "coast_horizon": 3.0, "search": "last_seen"})
    assert new.controller.rho == (0.1, 0.2, 0.3) and new.camera.cx == 320.0
    assert new.loss.coast_horizon == 3.0 and new.loss.search == "last_seen"
    assert new.camera.image_width == 640 and new_settings.watchdog_timeout == 2.0
    assert belief.controller.rho == paper.controller.rho and settings.watchdog_timeout == 1.0


def test_a_change_of_tilt_limits_keeps_the_belief_valid(paper: Scenario) -> None:
    # The belief's start follows the limits (the robot's real tilt comes from joint_states).
    new, _ = apply_parameters(belief_scenario(paper), NodeSettings(), {"tilt_min": 0.2})
    assert new.robot.tilt == 0.2 and new.actuators.tilt_min == 0.2


@pytest.mark.parametrize(("changes", "reason"), [
    # A ROS parameter of the wrong type: one line naming the parameter, the field and the type.
    ({"rho": 0.1}, "rho refused: controller.rho: expected a list of 3 numbers (got 0.1)"),
    ({"fx": "wide"}, "fx refused: camera.fx: expected a number (got 'wide')"),
    ({"integral": 1}, "integral refused: controller.integral: expected true or false (got 1)"),
    ({"image_width": 640.5}, "image_width refused: camera.image_width: expected an integer"),
    ({"tilt_joint": 3}, "tilt_joint refused: tilt_joint: expected a string (got 3)"),
    ({"max_wheel_speed": -0.1},
     "max_wheel_speed refused: actuators.max_wheel_speed: must be in (0, 100] m/s or inf"),
])
def test_wrong_types_are_refused_in_one_line(paper: Scenario, changes: dict[str, object],
                                             reason: str) -> None:
    with pytest.raises(ParameterError) as info:
        apply_parameters(belief_scenario(paper), NodeSettings(), changes)
    assert reason in str(info.value) and "\n" not in str(info.value)


def test_an_unknown_name_is_refused_with_the_closest_known_one(paper: Scenario) -> None:
    with pytest.raises(ParameterError) as info:
        apply_parameters(belief_scenario(paper), NodeSettings(), {"rhoo": [0.1, 0.2, 0.3]})
    assert str(info.value).startswith("rhoo: unknown parameter (did you mean 'rho'?)")
    assert "\n" not in str(info.value)
    with pytest.raises(ParameterError, match="max_wheel_sped: unknown parameter "
                                             r"\(did you mean 'max_wheel_speed'\?\)"):
        apply_parameters(belief_scenario(paper), NodeSettings(), {"max_wheel_sped": 1.0})


def test_whole_numbers_and_ros_arrays_are_taken(paper: Scenario) -> None:
    from array import array

    new, _ = apply_parameters(belief_scenario(paper), NodeSettings(), {
        "fx": 600, "desired": array("d", [0.0, 0.0, 40.0]), "max_wheel_speed": 0.3})
    assert new.camera.fx == 600.0 and isinstance(new.camera.fx, float)
    assert new.controller.desired == (0.0, 0.0, 40.0) and new.actuators.max_wheel_speed == 0.3


def test_the_belief_limits_are_the_nominal_ones(paper: Scenario) -> None:
    limited = dataclasses.replace(
        paper, actuators=dataclasses.replace(paper.actuators, max_wheel_speed=0.2,
                                             max_wheel_accel=1.0),
        nominal=dataclasses.replace(paper.nominal, max_wheel_speed=0.1, tilt_max=0.8))
    belief = belief_scenario(limited)
    values = parameter_values(belief, NodeSettings())
    assert values["max_wheel_speed"] == 0.1 and values["max_wheel_accel"] == 1.0
    assert values["tilt_max"] == 0.8 and values["wheel_base"] == paper.robot.wheel_base
    assert values["max_tilt_rate"] == float("inf")


def test_a_robot_starts_with_the_safe_limits_where_none_is_given(paper: Scenario) -> None:
    from tiltrack.control.settings import ROBOT_DEFAULT_LIMITS, limits_report, with_robot_defaults

    belief = with_robot_defaults(belief_scenario(paper), given=())
    act = belief.actuators
    assert (act.max_wheel_speed, act.max_wheel_accel, act.max_tilt_rate, act.tilt_min,
            act.tilt_max) == (0.3, 1.0, 1.0, -0.6, 0.6)
    assert set(ROBOT_DEFAULT_LIMITS) == set(paper.nominal.LIMITS)
    line, warning = limits_report(belief, given=())
    assert line == ("command limits: wheels 0.3 m/s (default), wheel acceleration 1 m/s^2 "
                    "(default), tilt rate 1 rad/s (default), end stops -0.6 to 0.6 rad "
                    "(default)")
    assert warning is None


def test_a_given_limit_stays_and_an_explicit_inf_warns(paper: Scenario) -> None:
    import math

    from tiltrack.control.settings import limits_given, limits_report, with_robot_defaults
    from tiltrack.scenario import scenario_from_dict

    table = {"actuators": {"max_wheel_speed": math.inf, "tilt_max": 1.0},
             "nominal": {"max_tilt_rate": 2.0}, "loss": {"timeout": 1.0}}
    given = limits_given(table)
    assert given == {"max_wheel_speed", "tilt_max", "max_tilt_rate"}
    belief = with_robot_defaults(belief_scenario(scenario_from_dict(table)), given)
    act = belief.actuators
    assert math.isinf(act.max_wheel_speed) and act.max_wheel_accel == 1.0
    assert act.max_tilt_rate == 2.0 and (act.tilt_min, act.tilt_max) == (-0.6, 1.0)
    line, warning = limits_report(belief, given)
    assert "wheels inf m/s," in line and "end stops -0.6 to 1 rad," not in line
    assert line.endswith("end stops -0.6 to 1 rad")  # one of the two given: not "(default)"
    assert warning is not None and "max_wheel_speed = inf" in warning
    assert "max_tilt_rate" not in warning


def test_an_end_stop_that_contradicts_the_default_other_names_both(paper: Scenario) -> None:
    from tiltrack.control.settings import with_robot_defaults

    belief, _ = apply_parameters(belief_scenario(paper), NodeSettings(), {"tilt_min": 0.8})
    with pytest.raises(ParameterError) as info:
        with_robot_defaults(belief, given={"tilt_min"})
    text = str(info.value)
    assert "tilt_max" in text and "give both" in text and "\n" not in text


def test_the_tilt_estimate_is_one_of_its_two_sources() -> None:
    from tiltrack.control.settings import NODE_PARAMETERS, NodeSettings

    assert "tilt_estimate" in NODE_PARAMETERS
    assert NodeSettings().tilt_estimate == "joint_states"
    assert NodeSettings(tilt_estimate="commands").tilt_estimate == "commands"
    with pytest.raises(ParameterError, match=r"^tilt_estimate: must be one of joint_states, "
                                             r"commands \(got 'servo'\)$"):
        NodeSettings(tilt_estimate="servo")
