"""The loop through pixels: render, detect, features, control, on a static target and on the
paper's circle, with each detector; and `run --vision` from the CLI."""

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra

require_extra("cv2")  # the vision extra (installed by `make test`)

from tiltrack.cli import main  # noqa: E402
from tiltrack.control.modes import MODE_TRACKING  # noqa: E402
from tiltrack.experiments.metrics import feature_statistics  # noqa: E402
from tiltrack.params import Scenario, Target, Vision  # noqa: E402
from tiltrack.scenario import load_builtin  # noqa: E402
from tiltrack.sim import SimulationResult, simulate  # noqa: E402

CIRCLE = Target(width=0.12, motion="diff_drive", z=1.4, x=0.3, y=0.2, heading=np.pi,
                wheel_right=0.12, wheel_left=0.09)


def _seeing(scenario: Scenario, detector: str, duration: float,
            target: Target | None = None) -> Scenario:
    return dataclasses.replace(
        scenario, vision=Vision(detector=detector), target=target or scenario.target,
        estimator=dataclasses.replace(scenario.estimator, kind="kalman"),
        supervisor=dataclasses.replace(scenario.supervisor, enabled=True),
        simulation=dataclasses.replace(scenario.simulation, duration=duration))


def _tail(r: SimulationResult, seconds: float) -> np.ndarray:
    t = r["t"]
    return t >= t[-1] - seconds


# (scenario, detector, bound on max |x_e|, |y_e| and on |d_e| over the last seconds [px])
STATIC = [("static", "blob", 0.5, 0.5), ("static", "aruco", 1.0, 1.0),
          pytest.param("face", "face", 4.0, 12.0, marks=pytest.mark.long)]


@pytest.mark.parametrize(("name", "detector", "centre", "width"), STATIC)
def test_static_target_converges_through_pixels(name: str, detector: str, centre: float,
                                                width: float) -> None:
    base = load_builtin(name)
    still = dataclasses.replace(base.target, motion="static")
    r = simulate(_seeing(base, detector, 40.0, still))
    tail = _tail(r, 10.0)
    e = np.abs(r.errors[tail])
    # Measured (max over the last 10 s): blob 0.05 px on the centre, 0.3 px on the width;
    # aruco 0.2 px; face 0.71 px on the centre and 1.2 px on the width (the eyes; the face box
    # alone: 0.8 px and 3.3 px).
    assert np.max(e[:, :2]) < centre and np.max(e[:, 2]) < width
    assert np.all(r["mode"] == MODE_TRACKING)
    assert feature_statistics(r)["detection_rate"] >= 0.99


CIRCLES = [("paper", "blob", 1.0, 1.0), ("paper", "aruco", 1.5, 1.5),
           pytest.param("face", "face", 6.0, 15.0, marks=pytest.mark.long)]


@pytest.mark.parametrize(("name", "detector", "centre", "width"), CIRCLES)
def test_the_papers_circle_through_pixels(name: str, detector: str, centre: float,
                                          width: float) -> None:
    base = load_builtin(name)
    circle = dataclasses.replace(CIRCLE, width=base.target.width)
    r = simulate(_seeing(base, detector, 90.0, circle))
    tail = _tail(r, 20.0)
    e = np.abs(r.errors[tail])
    # Measured (max over the last 20 s): blob 0.8 px and 0.5 px; aruco 0.7 px and 0.7 px (97 %
    # of the frames detected: the marker turns edge-on at times); face 1.1 px and 0.94 px (the
    # face box alone: 2.9 px and 2.6 px).
    assert np.max(e[:, :2]) < centre and np.max(e[:, 2]) < width
    assert np.all(r["mode"][tail] == MODE_TRACKING)
    assert np.all(np.isfinite(r.commands))


# The face walk as it ships (`tiltrack run face --vision face`) is checked on the installed
# wheel's run: tests/packaging/test_wheel.py.


def test_run_with_vision_writes_the_detector_statistics(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    assert main(["run", "static", "--vision", "blob", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "blob detector: detection rate 1.000 of the frames with the target in view " \
           "(1.000 of all frames)" in printed
    metrics = json.loads((tmp_path / "summary.json").read_text())["metrics"]
    assert metrics["detection_rate"] == 1.0
    assert metrics["feature_error_px"]["x_i"]["rms"] < 0.2
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scenario"]["vision"]["detector"] == "blob"


def test_unknown_detector_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "static", "--vision", "sift", "--out", str(tmp_path)]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('[vision]\ndetector = "sift"\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "vision.detector: must be one of none, blob, aruco, face" in capsys.readouterr().err


def test_the_detection_rate_counts_the_frames_in_view_and_all_of_them(tmp_path: Path) -> None:
    # `lost`: the ball dashes out of view and the robot searches for it. In view it is found
    # in (nearly) every frame; over all frames the rate is the share of frames with a box.
    assert main(["run", "lost", "--vision", "blob", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "summary.json").read_text())["metrics"]
    with (tmp_path / "trace.csv").open() as f:
        measured = np.array([float(r["x_i_meas"]) for r in csv.DictReader(f)])
    assert metrics["detection_rate_all_frames"] == pytest.approx(np.mean(np.isfinite(measured)))
    assert metrics["detection_rate"] >= 0.95
    assert metrics["detection_rate_all_frames"] < metrics["detection_rate"] - 0.02
