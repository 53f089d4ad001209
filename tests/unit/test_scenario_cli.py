"""Scenario files, the CLI, its outputs and its one-line errors with exit status 2."""

import csv
import json
import math
from pathlib import Path

import pytest

from tiltrack.cli import main
from tiltrack.params import ParameterError
from tiltrack.scenario import (
    builtin_names,
    load_builtin,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)


@pytest.mark.parametrize("name", builtin_names())
def test_show_round_trips(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["show", name]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "copy.toml"
    path.write_text(text)
    assert load_scenario(path) == load_builtin(name)
    assert scenario_to_toml(load_builtin(name)) == text


def test_paper_scenario_is_table_one() -> None:
    s = load_builtin("paper")
    assert (s.target.width, s.robot.wheel_base, s.camera.fx, s.camera.fy) == (0.12, 0.4, 294, 312)
    assert s.controller.desired == (0, 0, 35) and s.controller.rho == (1 / 16, 1 / 8, 1 / 16)
    assert s.controller.beta == (5, 6, 4)
    assert (s.target.z, s.target.x, s.target.heading) == (1.4, 0.3, math.pi)
    assert (s.target.wheel_right, s.target.wheel_left) == (0.12, 0.09)
    assert "paper" in builtin_names()


def test_scenarios_lists_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in builtin_names())


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


BAD = [
    ("[camera]\nfxx = 3\n", "camera.fxx: unknown key"),
    ("speed = 3\n", "speed: unknown key"),
    ("[camera]\nfx = 'wide'\n", "camera.fx: expected a number"),
    ("[camera]\nfx = true\n", "camera.fx: expected a number"),
    ("[camera]\nimage_width = 320.5\n", "camera.image_width: expected an integer"),
    ("[camera]\nfx = -294\n", "camera.fx: must be in (0, 100000] px"),
    ("[camera]\nfy = 0\n", "camera.fy: must be in (0, 100000] px"),
    ("[target]\nwidth = 0\n", "target.width: must be in (0, 10] m"),
    ("[simulation]\ncontrol_rate = 0\n", "simulation.control_rate: must be in [0.1, 100000] Hz"),
    ("[simulation]\nduration = -1\n", "simulation.duration: must be > 0"),
    ("[controller]\ndesired = [0, 0, -35]\n", "controller.desired[2]: must be > 0"),
    ("[controller]\ndesired = [0, 0]\n", "controller.desired: expected a list of 3 numbers"),
    ("[controller]\nrho = [0.1, 0, 0.1]\n", "controller.rho[1]: must be in (0, 1000]"),
    ("[controller]\ndesired = [500, 0, 35]\n", "controller.desired[0]: must be in [-160, 160]"),
    ("[target]\nmotion = 'flying'\n", "target.motion: must be one of"),
    ("[target]\nz = -1.0\n", "target: starts behind or at the camera"),
    ("[target]\nz = 1.0\nx = 3.0\n", "target: starts outside the image"),
    ("[robot]\ntilt = 2.0\n", "robot.tilt: must be in (-pi/2, pi/2)"),
    ("[camera\nfx = 1\n", "is not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_bad_input_one_line_exit_2_nothing_written(text: str, message: str, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["run", str(write(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tiltrack: error: ")
    assert message in err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["scenario.toml"]  # no staging left


def test_missing_file_and_unknown_builtin(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["show", "nope"]) == 2
    assert "'nope' is neither a built-in scenario nor a file" in capsys.readouterr().err
    # A misspelt built-in name gets the closest one.
    assert main(["run", "papr", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "scenario: 'papr' is neither a built-in scenario (did you mean 'paper'?)" in err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_a_folder_named_as_a_built_in_does_not_hide_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # `tiltrack run face --out face` leaves a folder `face`; the next `tiltrack run face` there
    # means the built-in still (a file of that name would be read instead).
    monkeypatch.chdir(tmp_path)
    (tmp_path / "face").mkdir()
    assert main(["show", "face"]) == 0
    assert capsys.readouterr().out == scenario_to_toml(load_builtin("face"))
    (tmp_path / "out").mkdir()  # and a folder of another name is no scenario file
    assert main(["show", "out"]) == 2
    assert "'out' is neither a built-in scenario" in capsys.readouterr().err


def test_dataclasses_validate_on_their_own() -> None:
    with pytest.raises(ParameterError, match=r"^camera\.fx: must be in \(0, 100000\] px \(got -1\.0\)$"):
        scenario_from_dict({"camera": {"fx": -1.0}})
    with pytest.raises(ParameterError, match=r"target\.waypoints"):
        scenario_from_dict({"target": {"motion": "waypoints"}})


def test_paper_command_writes_every_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out)]) == 0
    assert "wrote 7 files" in capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert names == {"trace.csv", "summary.json", "fig5.png", "fig5_paths.png",
                     "fig5_errors.png", "fig5_commands.png", "fig5_si.png"}
    with (out / "trace.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3600
    assert float(rows[0]["x_i"]) == pytest.approx(-63.0) and float(rows[0]["d_x"]) == 25.2
    assert float(rows[1]["t"]) == pytest.approx(1 / 30)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("fx", "fy", "cx", "cy", "image_width", "image_height", "dy", "target_width",
                "wheel_base", "rho", "beta", "desired", "control_rate"):
        assert key in summary
    assert summary["fx"] == 294.0 and summary["desired"] == [0.0, 0.0, 35.0]
    m = summary["metrics"]
    assert m["decay"]["y_e"]["eq9_rate"] == 0.75
    assert m["steady_state"]["analytic"]["v"] == pytest.approx(0.0743006, rel=1e-5)
    assert (out / "fig5.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_writes_into_an_existing_folder_and_keeps_other_files(tmp_path: Path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    path = write(tmp_path, "[simulation]\nduration = 5.0\n")
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "trace.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "scenario.toml"]


def test_desired_distance_gives_the_desired_width() -> None:
    # d_x = f_x W / z_c: Table I's 35 px is 294 * 0.12 / 35 = 1.008 m.
    s = scenario_from_dict({"controller": {"desired_distance": 1.008}})
    assert s.controller.desired == pytest.approx((0.0, 0.0, 35.0), abs=1e-12)
    # Through the controller's nominal f_x and W, with the image position from desired.
    s = scenario_from_dict({"controller": {"desired_distance": 1.5, "desired": [10, -5]},
                            "nominal": {"fx_error": 0.1, "width": 0.2}})
    assert s.controller.desired == pytest.approx((10.0, -5.0, 294 * 1.1 * 0.2 / 1.5))


@pytest.mark.parametrize(("controller", "message"), [
    ({"desired_distance": 1.0, "desired": [0, 0, 35]},
     "controller.desired_distance: give it or desired's d_x, not both"),
    ({"desired_distance": 0.0}, "controller.desired_distance: must be in [0.05, 100] m"),
    ({"desired_distance": "far"}, "controller.desired_distance: expected a number"),
    ({"desired_distance": 1.0, "desired": [0, "x"]}, "controller.desired[1]: expected a number"),
])
def test_desired_distance_errors(controller: dict[str, object], message: str) -> None:
    with pytest.raises(ParameterError) as info:
        scenario_from_dict({"controller": controller})
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_the_robot_keeps_the_desired_distance() -> None:
    from tiltrack.model.projection import camera_coordinates
    from tiltrack.scenario import load_builtin, scenario_to_dict
    from tiltrack.sim import simulate

    data = scenario_to_dict(load_builtin("static"))
    del data["controller"]["desired"]
    data["controller"]["desired_distance"] = 1.3
    r = simulate(scenario_from_dict(data))
    s = r.scenario
    _, _, depth = camera_coordinates(r["robot_z"][-1], r["robot_x"][-1], r["robot_theta"][-1],
                                     r["tilt"][-1], s.target.x, s.target.y, s.target.z,
                                     s.camera.dy)
    assert float(depth) == pytest.approx(1.3, abs=1e-3)


def test_the_install_hint_matches_the_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import json
    from importlib import metadata

    from tiltrack.extras import install_hint

    class Distribution:
        def __init__(self, direct: dict[str, object] | None) -> None:
            self.direct = direct

        def read_text(self, name: str) -> str | None:
            return None if self.direct is None else json.dumps(self.direct)

    for direct, hint in (({"url": "file:///src/tiltrack", "dir_info": {"editable": True}},
                          "pip install -e '.[vision]'"),
                         ({"url": "file:///w/tiltrack.whl", "archive_info": {}},
                          "pip install 'tiltrack[vision]'"),
                         (None, "pip install 'tiltrack[vision]'")):  # from an index
        monkeypatch.setattr(metadata, "distribution", lambda name, d=direct: Distribution(d))
        assert install_hint("vision") == hint


def test_csv_files_write_nan_for_a_missing_value(tmp_path: Path) -> None:
    # `lost` has steps without a detection: their x_i_meas, ... cells are nan, never empty.
    assert main(["run", "lost", "--out", str(tmp_path / "o")]) == 0
    rows = (tmp_path / "o" / "trace.csv").read_text().splitlines()[1:]
    cells = [c for row in rows for c in row.split(",")]
    assert "" not in cells and "nan" in cells
