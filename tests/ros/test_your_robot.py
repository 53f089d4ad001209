"""The README's "Your robot" section followed from start to finish, with `tiltrack ros sim`
standing in for the robot: its camera calibrated from views of a chessboard (`tiltrack
calibrate`), the ball's colour picked from a frame (`vision frame`, `vision pick-colour`), the
example parameters file edited for the robot with the first run's limits, and the controller
run on the camera's frames with the calibration, the scenario file and the parameters
(the ros and vision extras)."""

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra
from tests.ros.support import fresh_domain, start, stop, wait_for_line
from tiltrack.cli import main
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import Camera
from tiltrack.scenario import load_builtin, scenario_to_toml
from tiltrack.sim.layout import TRACE_COLUMNS

require_extra("rclpy")
cv2 = require_extra("cv2")

DURATION = 20.0


def _board_views(folder: Path, cam: Camera) -> Path:
    """22 views of a 7 x 5 chessboard by the simulated robot's camera, four near each corner
    of its image and six about its middle (step 1: any chessboard will do)."""
    from tiltrack.vision.boards import Board, render_board_view

    board = Board(7, 5, 0.03)
    k = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
    sx, sy = board.squares
    centre = np.array([sx, sy]) * board.square / 2 - board.square
    rng = np.random.default_rng(5)
    folder.mkdir()
    for n, (u, v) in enumerate([(-1, -1), (1, -1), (-1, 1), (1, 1)] * 4 + [(0, 0)] * 6):
        rvec = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2)])
        rotation, _ = cv2.Rodrigues(rvec)
        z = rng.uniform(0.45, 0.6)
        at = np.array([0.2 * z * u, 0.16 * z * v, z])
        image = render_board_view(board, k, np.zeros(5), rvec,
                                  at - rotation @ np.array([*centre, 0.0]),
                                  (cam.image_width, cam.image_height))
        cv2.imwrite(str(folder / f"view_{n:02d}.png"), image)
    return folder


@pytest.mark.long
def test_your_robot_followed_from_start_to_finish(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    robot = load_builtin("static")  # the simulated robot, its 320 x 240 camera, a ball ahead
    cam, target = robot.camera, robot.target
    # 1. The camera: calibrated from its own views of a board.
    assert main(["calibrate", "--source", str(_board_views(tmp_path / "views", cam)),
                 "--board", "7x5", "--square", "0.03", "--out", str(tmp_path / "calib.yaml")]) == 0
    capsys.readouterr()
    # ... and the ball's colour, from a frame of the camera: the frame with its grid, then the
    # box around the ball (read off the grid; here from the ball's projection).
    short = tmp_path / "clip.toml"
    short.write_text(scenario_to_toml(dataclasses.replace(
        robot, simulation=dataclasses.replace(robot.simulation, duration=1.0))))
    assert main(["run", str(short), "--vision", "blob", "--video", str(tmp_path / "clip.avi"),
                 "--raw", "--out", str(tmp_path / "clip")]) == 0
    assert main(["vision", "frame", "--source", str(tmp_path / "clip.avi"), "--out",
                 str(tmp_path / "frame.png")]) == 0
    x_c, y_c, z_c = camera_coordinates(robot.robot.z, robot.robot.x, robot.robot.theta,
                                       robot.robot.tilt, target.x, target.y, target.z, cam.dy)
    x_i, y_i, d_x = features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, target.width)
    u, v, side = cam.cx + x_i, cam.cy - y_i, 1.3 * d_x
    box = f"{round(u - side / 2)},{round(v - side / 2)},{round(side)},{round(side)}"
    capsys.readouterr()
    assert main(["vision", "pick-colour", "--source", str(tmp_path / "clip.avi"), "--box",
                 box]) == 0
    my_robot = tmp_path / "my_robot.toml"
    my_robot.write_text(capsys.readouterr().out)  # (>> my_robot.toml)
    assert "[vision]" in my_robot.read_text()
    # 2 and 3. The parameters file: the example's, changed for this robot: its image size,
    # its wheel base, the ball kept 1 m away (d_x = f_x W / distance), the first run's limits.
    example = (Path(__file__).parents[2] / "examples" / "robot.params.yaml").read_text()
    changes = {"image_width": "320", "image_height": "240", "wheel_base": "0.40",
               "max_wheel_speed": "0.05", "max_tilt_rate": "0.3", "tilt_min": "-1.5",
               "tilt_max": "1.5", "desired": f"[0.0, 0.0, {cam.fx * target.width / 1.0:.2f}]",
               "detection_latency": "0.0"}
    for name, value in changes.items():
        example, count = re.subn(rf"^(\s+{name}:)[ \t]*[^#\n]*?([ \t]+#[^\n]*)?$",
                                 rf"\g<1> {value}\g<2>", example, flags=re.MULTILINE)
        assert count == 1, name
    params = tmp_path / "my_robot.params.yaml"
    params.write_text(example)
    # 4. The controller on the camera's frames, with the calibration (camera_info, which the
    # simulator also sends with the truth, is remapped away: the calibration's numbers are
    # the ones used), the scenario file's colour and the parameters; the simulator as robot.
    domain = fresh_domain()
    ctl_log, sim_log, out = tmp_path / "controller.log", tmp_path / "sim.log", tmp_path / "run"
    controller = start(["ros", "controller", "--detector", "blob", "--calibration",
                        str(tmp_path / "calib.yaml"), "--scenario", str(my_robot),
                        "--ros-args", "--params-file", str(params), "-p", "use_sim_time:=true",
                        "-r", "camera_info:=not_the_truth"], domain, ctl_log)
    try:
        wait_for_line(ctl_log, "tracking on camera/image_raw (blob)", 90)
        sim = start(["ros", "sim", "static", "--vision", "blob", "--image", "--lockstep",
                     "--duration", str(DURATION), "--out", str(out)], domain, sim_log)
        assert sim.wait(240) == 0, sim_log.read_text()
    finally:
        stop(controller)
    said = ctl_log.read_text()
    fx = float(re.search(r"intrinsics from the calibration: fx ([0-9.]+)", said)[1])  # type: ignore[index]
    # The calibration's (291.7 against the true 294 here: a 320 x 240 camera's board views).
    assert fx == pytest.approx(cam.fx, rel=0.02)
    data = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    trace = np.stack([data[c] for c in TRACE_COLUMNS], axis=1)
    col = {c: trace[:, i] for i, c in enumerate(TRACE_COLUMNS)}
    # 6. The first run: every wheel within its 0.05 m/s, the ball found and centred.
    assert np.max(np.abs(np.stack([col["wheel_r"], col["wheel_l"]]))) <= 0.05 + 1e-9
    moving = np.abs(col["wheel_r"]) + np.abs(col["wheel_l"]) > 0
    assert moving.any()
    assert abs(col["x_i"][-1]) < 0.25 * abs(col["x_i"][0])
    # Every frame stepped with its own odometry and tilt: none waited out sync_timeout for a
    # camera info that its remapped topic never brings.
    assert json.loads((out / "summary.json").read_text())["metrics"]["extrapolated_steps"] == 0
