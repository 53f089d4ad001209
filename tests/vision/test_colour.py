"""The ball's colour, configurable in `[vision]` (degrees and fractions) and picked from a frame
with `tiltrack vision pick-colour`."""

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra

cv2 = require_extra("cv2")  # the vision extra (installed by `make test`)

from tiltrack.cli import main  # noqa: E402
from tiltrack.model.projection import camera_coordinates, features_from_camera  # noqa: E402
from tiltrack.params import ParameterError, Vision  # noqa: E402
from tiltrack.scenario import load_builtin, scenario_from_dict  # noqa: E402
from tiltrack.vision.detect import hsv_ranges, make_detector  # noqa: E402
from tiltrack.vision.render import make_scene, render_frame  # noqa: E402

FX, FY, CX, CY, DY = 294.0, 312.0, 160.0, 120.0, 0.05
RED = (40, 25, 215)  # BGR: hue about 356 degrees, on both sides of 0 once shaded and noisy
TARGET = np.array([0.1, 0.05, 1.0])


def frame_of(scene: object, target: np.ndarray, k: int = 0) -> np.ndarray:
    return render_frame(scene, FX, FY, CX, CY, DY, 0.0, 0.0, 0.0, 0.0, target, 0.0, 0.12,
                        k / 30, k)


def test_the_default_colour_is_the_old_orange_ball() -> None:
    # Degrees and fractions in [vision]; OpenCV's 0-179 and 0-255 are the detector's business.
    (lower, upper), = hsv_ranges(Vision().hue, Vision().min_saturation, Vision().min_value)
    assert lower.tolist() == [3, 120, 80] and upper.tolist() == [22, 255, 255]
    wrapped = hsv_ranges((340.0, 20.0), 0.5, 0.25)
    assert [(lo.tolist(), hi.tolist()) for lo, hi in wrapped] == [
        ([170, 128, 64], [179, 255, 255]), ([0, 128, 64], [10, 255, 255])]


@pytest.mark.parametrize(("table", "reason"), [
    ({"hue": [340.0, 360.0]}, "vision.hue[1]: must be in [0, 360) degrees (got 360.0)"),
    ({"hue": [10.0]}, "vision.hue"),
    ({"min_saturation": 1.5}, "vision.min_saturation: must be in [0, 1] (got 1.5)"),
    ({"min_value": -0.1}, "vision.min_value: must be in [0, 1] (got -0.1)"),
])
def test_a_bad_colour_is_one_line(table: dict[str, object], reason: str) -> None:
    with pytest.raises(ParameterError) as info:
        scenario_from_dict({"vision": table})
    assert reason in str(info.value) and "\n" not in str(info.value)


def test_a_red_ball_needs_its_colour_and_is_found_with_it() -> None:
    scene = make_scene("ball", 320, 240, seed=5, clutter=30, ball_bgr=RED)
    frame = frame_of(scene, TARGET)
    assert make_detector("blob").detect(frame) is None  # the orange default: not this ball
    red = scenario_from_dict({"vision": {"hue": [340.0, 20.0], "min_saturation": 0.5,
                                         "min_value": 0.3}}).vision
    found = make_detector("blob", vision=red).detect(frame)
    x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, 0.0, *TARGET, DY)
    x, y, d = features_from_camera(x_c, y_c, z_c, FX, FY, 0.12)
    assert found is not None
    assert abs(found.u - (CX + x)) < 0.5 and abs(found.v - (CY - y)) < 0.5
    assert abs(found.width - d) < 1.0


def test_pick_colour_prints_a_range_that_finds_the_ball_and_not_the_background(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = make_scene("ball", 320, 240, seed=5, clutter=30, ball_bgr=RED)
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), frame_of(scene, TARGET))
    x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, 0.0, *TARGET, DY)
    x, y, d = features_from_camera(x_c, y_c, z_c, FX, FY, 0.12)
    u, v = CX + x, CY - y
    box = f"{round(u - 0.6 * d)},{round(v - 0.6 * d)},{round(1.2 * d)},{round(1.2 * d)}"
    assert main(["vision", "pick-colour", "--source", str(image), "--box", box]) == 0
    printed = capsys.readouterr().out
    vision = scenario_from_dict(tomllib.loads(printed)).vision
    assert vision.hue[0] > vision.hue[1]  # red: the range wraps through 0 degrees
    detector = make_detector("blob", vision=vision)
    # The ball in 30 frames along a path, each found at its projection ...
    for k in range(30):
        target = TARGET + np.array([0.01 * k - 0.15, 0.003 * k, 0.02 * k])
        frame = frame_of(scene, target, k)
        detector.reset()
        found = detector.detect(frame)
        x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, 0.0, *target, DY)
        x, y, d = features_from_camera(x_c, y_c, z_c, FX, FY, 0.12)
        assert found is not None, k
        assert abs(found.u - (CX + x)) < 1.0 and abs(found.v - (CY - y)) < 1.0, k
    # ... and nothing in the same background without it (the camera turned about the scene).
    for k in range(12):
        empty = render_frame(scene, FX, FY, CX, CY, DY, 0.0, 0.0, 0.5 * k, 0.1 * (k % 3),
                             np.array([0.0, 50.0, 1.0]), 0.0, 0.12, k / 30, k)  # far above
        assert detector.detect(empty) is None, k


def test_pick_colour_refuses_bad_input_in_one_line(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    scene = make_scene("ball", 320, 240, seed=5, clutter=0, ball_bgr=RED)
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), frame_of(scene, TARGET))
    for argv, reason in [
        (["--box", "300,200,40,40"], "--box: must lie inside the 320 x 240 px image"),
        (["--box", "1,2,3"], "--box: must be X,Y,W,H in whole pixels"),
        (["--box", "0,0,12,12"], "holds no colourful pixels"),
        (["--box", "10,10,20,20", "--frame", "3"], "--frame: "),
    ]:
        assert main(["vision", "pick-colour", "--source", str(image), *argv]) == 2
        err = capsys.readouterr().err
        assert reason in err and err.count("\n") == 1, err
    missing = tmp_path / "none.png"
    assert main(["vision", "pick-colour", "--source", str(missing), "--box", "0,0,4,4"]) == 2
    assert "is not a file" in capsys.readouterr().err


def test_live_applies_the_scenario_s_colour(tmp_path: Path) -> None:
    # A clip of the red ball: `live --scenario` with the ball's [vision] colour finds it in every
    # frame; without it, in none.
    from tiltrack.vision.live import COMMAND_COLUMNS, run_live

    scene = make_scene("ball", 320, 240, seed=5, clutter=30, ball_bgr=RED)
    clip = tmp_path / "red.avi"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (320, 240))
    for k in range(20):
        writer.write(frame_of(scene, TARGET + np.array([0.005 * k, 0.0, 0.0]), k))
    writer.release()
    base = load_builtin("noisy")  # a 320 x 240 camera, the Kalman filter
    red = dataclasses.replace(base, vision=dataclasses.replace(
        base.vision, hue=(340.0, 20.0), min_saturation=0.5, min_value=0.3))
    seen = {}
    for name, scenario in (("red", red), ("default", base)):
        run = run_live(str(clip), "blob", scenario, None, None, None)
        seen[name] = np.isfinite(run.commands[:, COMMAND_COLUMNS.index("x_i_meas")])
    assert seen["red"].all() and not seen["default"].any()


def test_a_frame_is_written_with_a_grid_to_read_the_box_off(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # `vision frame`: frame 3 of a video as a picture, with a labelled grid every 50 px (the
    # frame itself under it) or without one; a box read off the grid then picks the colour.
    scene = make_scene("ball", 320, 240, seed=5, clutter=0, ball_bgr=RED)
    frames = [frame_of(scene, TARGET + np.array([0.02 * k, 0.0, 0.0]), k) for k in range(5)]
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (320, 240))
    for frame in frames:
        writer.write(frame)
    writer.release()
    out, plain = tmp_path / "frame3.png", tmp_path / "plain.png"
    assert main(["vision", "frame", "--source", str(video), "--frame", "3", "--out",
                 str(out)]) == 0
    assert "frame 3 (320 x 240 px, a grid every 50 px)" in capsys.readouterr().out
    assert main(["vision", "frame", "--source", str(video), "--frame", "3", "--no-grid",
                 "--out", str(plain)]) == 0
    gridded, bare = cv2.imread(str(out)), cv2.imread(str(plain))
    np.testing.assert_array_equal(bare, frames[3])  # a lossless clip: the frame itself
    lines = np.all(gridded == 255, axis=2)
    assert np.all(lines[:, 50]) and np.all(lines[100, :]) and not np.all(lines[:, 51])
    same = ~np.any(gridded != bare, axis=2)
    assert same.mean() > 0.9  # the rest is the frame
    assert main(["vision", "frame", "--source", str(video), "--out",
                 str(tmp_path / "f.txt")]) == 2
    assert "--out: must end in .png or .jpg" in capsys.readouterr().err
