"""The real-robot settings: every one validated with a one-line error, exit status 2 from the
CLI, the nominal parameters resolved, and the CLI's robustness command."""

import importlib.util
import json
import math
import os
from pathlib import Path

import pytest

from tiltrack.cli import main
from tiltrack.params import Actuators, Nominal, ParameterError
from tiltrack.scenario import load_builtin, scenario_from_dict

BAD = [
    ({"sensing": {"noise_px": -1.0}}, "sensing.noise_px: must be in [0, 50] px"),
    ({"sensing": {"noise_model": "pixels"}}, "sensing.noise_model: must be one of"),
    ({"sensing": {"drop_probability": 1.5}}, "sensing.drop_probability: must be in [0, 0.95]"),
    ({"sensing": {"drop_burst": 0.5}}, "sensing.drop_burst: must be in [1, 1000] frames"),
    ({"sensing": {"latency_frames": 2.5}}, "sensing.latency_frames: expected an integer"),
    ({"sensing": {"latency_frames": 31}}, "sensing.latency_frames: must be an integer in [0, 30]"),
    ({"sensing": {"outlier_probability": 0.9}}, "sensing.outlier_probability: must be in"),
    ({"sensing": {"occlusions": [[5.0, 2.0]]}}, "sensing.occlusions[0]: must be [start, end]"),
    ({"sensing": {"occlusions": [5.0]}}, "sensing.occlusions[0]: expected"),
    ({"estimator": {"kind": "magic"}}, "estimator.kind: must be one of kalman, turn_rate"),
    ({"estimator": {"process_noise": 0.0}}, "estimator.process_noise: must be in"),
    ({"estimator": {"gate": 0.5}}, "estimator.gate: must be in [1, 1e+06]"),
    ({"actuators": {"max_wheel_speed": 0.0}}, "actuators.max_wheel_speed: must be in (0, 100] m/s or inf"),
    ({"actuators": {"wheel_quantum": -0.01}}, "actuators.wheel_quantum: must be in [0, 1] m/s"),
    ({"actuators": {"quantizer": "dither"}}, "actuators.quantizer: must be one of"),
    ({"actuators": {"tilt_min": 0.5, "tilt_max": 0.2}}, "actuators.tilt_max: must be >"),
    ({"actuators": {"tilt_max": 1.6}}, "actuators.tilt_max: must be in [-1.55, 1.55] rad"),
    ({"actuators": {"tilt_max": 0.1}, "robot": {"tilt": 0.2}}, "robot.tilt: must be within"),
    ({"supervisor": {"si_threshold": -5.0}}, "supervisor.si_threshold: must be in"),
    ({"supervisor": {"kp": [1.0, 0.0, 1.0]}}, "supervisor.kp[1]: must be in (0, 100]"),
    ({"supervisor": {"max_speed": 0.0}}, "supervisor.max_speed: must be in"),
    ({"loss": {"timeout": -1.0}}, "loss.timeout: must be in [0, 3600] s"),
    ({"loss": {"confirm_frames": 0}}, "loss.confirm_frames: must be an integer in [1, 1000]"),
    ({"nominal": {"fx_error": 5.0}}, "nominal.fx_error: must be in [-0.9, 2]"),
    ({"nominal": {"fx": -3.0}}, "nominal.fx: must be in (0, 100000] px"),
    ({"nominal": {"fx": 300.0, "fx_error": 0.1}}, "nominal.fx_error: must be 0 when nominal.fx"),
    ({"nominal": {"zoom": 1.0}}, "nominal.zoom: unknown key"),
    ({"controller": {"integral_rate": 0.0}}, "controller.integral_rate: must be in"),
    ({"simulation": {"seed": -1}}, "simulation.seed: must be an integer"),
    ({"simulation": {"hold": "continuous"}}, "simulation.hold: must be 'zoh' unless"),
    ({"target": {"motion": "waypoints", "waypoints": [[1.0, 0.0, 0.5, 1.0]]}},
     "target.waypoints[0]: must be [z, x] or [z, x, y]"),
]


@pytest.mark.parametrize(("data", "message"), BAD)
def test_bad_settings_are_refused_in_one_line(data: dict, message: str) -> None:
    with pytest.raises(ParameterError) as info:
        scenario_from_dict(data)
    text = str(info.value)
    assert message in text and "\n" not in text


@pytest.mark.parametrize(("data", "message"), BAD[:6])
def test_cli_exits_2_on_bad_settings(data: dict, message: str, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    import tomli_w

    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_nominal_parameters_resolve_absolute_or_relative() -> None:
    s = load_builtin("paper")
    nominal = Nominal(fx=300.0, width_error=0.2, cy=118.0)
    values = nominal.resolve(s.camera, s.robot, s.target)
    assert values["fx"] == 300.0 and values["fy"] == 312.0 and values["cy"] == 118.0
    assert values["width"] == pytest.approx(0.144) and values["wheel_base"] == 0.4
    assert not nominal.is_exact and Nominal().is_exact


def test_infinite_limits_are_allowed_and_mean_none() -> None:
    assert Actuators(max_wheel_speed=float("inf")).is_ideal
    assert not Actuators(max_wheel_speed=0.5).is_ideal
    with pytest.raises(ParameterError, match=r"actuators\.max_wheel_accel"):
        Actuators(max_wheel_accel=float("nan"))


def test_run_of_a_real_robot_scenario_prints_its_robustness(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    assert main(["run", "occluded", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "time lost" in text and "target velocity estimate" in text
    metrics = json.loads((tmp_path / "summary.json").read_text())["metrics"]
    for key in ("rms_image_error_px", "settling_time_s", "max_abs_command", "time_lost_s",
                "time_coasting_s", "mode_switches", "velocity_estimate_rms_error",
                "noise_estimate"):
        assert key in metrics
    # The suite's and the sweeps' metrics come from the loop's tally, as the numpy oracle
    # computes them from the trace written beside them; the summary's own time lost and
    # largest wheel speed are the tally's.
    from tests.oracle.metrics import trial_metrics
    from tiltrack.sim.engine import simulate

    oracle = trial_metrics(simulate(load_builtin("occluded")))
    tallied = metrics["tallied"]
    assert set(tallied) == set(oracle)
    for name, value in oracle.items():
        assert tallied[name] == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True) or \
            (tallied[name] is None and math.isnan(value)), name
    assert metrics["time_lost_s"] == tallied["time_lost_s"]
    assert metrics["max_abs_wheel_speed"] == tallied["max_wheel_speed"]
    # 3 s occlusion: coasting on the prediction from 0.5 s on, tracking again at its end.
    assert metrics["time_lost_s"] == 0.0 and 2.4 < metrics["time_coasting_s"] < 2.6
    assert "coasting 2.5" in text and "detector noise estimate" in text
    assert "assumed measurement noise" in text and "configured" not in text
    header = (tmp_path / "trace.csv").read_text().splitlines()[0].split(",")
    for column in ("mode", "target_vx_est", "target_vy_est", "target_vz_est", "x_i_meas",
                   "y_i_meas", "d_x_meas", "wheel_r", "wheel_l"):
        assert column in header


def test_robustness_command_writes_its_figures_and_numbers(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    studies = {"estimator", "noise", "quantization", "singularity", "loss", "occlusion",
               "theorem2"}
    if importlib.util.find_spec("mujoco") is not None or os.environ.get(
            "TILTRACK_REQUIRE_EXTRAS") == "1":  # the physics extra: its study, one cell here
        from tiltrack.experiments import physics

        monkeypatch.setattr(physics, "WHEEL_TIME_CONSTANTS_S", (0.04,))
        monkeypatch.setattr(physics, "FRICTIONS", (1.0,))
        studies.add("physics")
    assert main(["robustness", "--out", str(tmp_path), "--trials", "1"]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert {f"{name}.png" for name in studies} | {"integral.png", "robustness.json"} <= names
    numbers = json.loads((tmp_path / "robustness.json").read_text())
    assert set(numbers) == studies
    assert main(["robustness", "--out", str(tmp_path / "x"), "--trials", "0"]) == 2


def test_missing_vision_extra_gives_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    import sys

    # As without the extra: importing cv2 (or the vision modules built on it) fails.
    for name in ("cv2", "tiltrack.vision.camera"):
        monkeypatch.setitem(sys.modules, name, None)
    assert main(["run", "static", "--vision", "blob", "--out", str(tmp_path / "a")]) == 2
    assert "needs the vision extra" in capsys.readouterr().err
    assert main(["live", "--source", "x.mp4", "--detector", "blob", "--out",
                 str(tmp_path / "b")]) == 2
    assert "live: needs the vision extra" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
