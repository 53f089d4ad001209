"""`tiltrack run --world mujoco` as a user runs it: through rendered frames with a video, and
at real time with the console, whose page gets MuJoCo's frames and whose stop stops the
robot (the physics, vision and console extras)."""

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra, with_simulation
from tiltrack.cli import main
from tiltrack.scenario import load_builtin, scenario_to_toml


@pytest.fixture(scope="module")
def extras() -> None:
    for module in ("mujoco", "cv2"):
        require_extra(module)


def _short(tmp_path: Path, name: str, duration: float) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(scenario_to_toml(with_simulation(load_builtin(name), duration=duration)))
    return path


def test_run_in_mujoco_through_frames_writes_its_video_and_results(extras: None,
                                                                   tmp_path: Path) -> None:
    cv2 = require_extra("cv2")
    out, video = tmp_path / "out", tmp_path / "view.avi"
    assert main(["run", str(_short(tmp_path, "static", 3.0)), "--world", "mujoco", "--vision",
                 "blob", "--video", str(video), "--raw", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"]["world"]["engine"] == "mujoco"
    trace = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    assert np.mean(np.isfinite(trace["x_i_meas"])) > 0.95  # the ball found in MuJoCo's frames
    capture = cv2.VideoCapture(str(video))
    frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, first = capture.read()
    capture.release()
    assert ok and frames == len(trace) and first.shape == (240, 320, 3)


def test_run_in_mujoco_with_the_console_shows_its_frames_and_stops(extras: None,
                                                                   tmp_path: Path) -> None:
    require_extra("websockets")
    from websockets.sync.client import connect

    out = tmp_path / "out"
    with subprocess.Popen([sys.executable, "-m", "tiltrack.cli", "run",
                           str(_short(tmp_path, "static", 5.0)), "--world", "mujoco",
                           "--vision", "blob", "--out", str(out), "--console", "--port", "0"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as process:
        try:
            line = process.stdout.readline()  # type: ignore[union-attr]
            assert line.startswith("console: http://127.0.0.1:"), line
            address = line.split("//")[1].split("/")[0]
            frames, seen = 0, 0.0
            with connect(f"ws://{address}/ws?role=operator", open_timeout=10,
                         max_size=2**22) as ws:
                while seen < 1.5 or frames < 10:
                    message: Any = ws.recv(timeout=30)
                    if isinstance(message, bytes):
                        frames += 1
                    elif json.loads(message)["type"] == "state" and json.loads(message)["state"]:
                        seen = json.loads(message)["state"]["t"]
                ws.send('{"type": "stop"}')
                while not (isinstance(message := ws.recv(timeout=30), str)
                           and json.loads(message)["type"] == "done"):
                    pass
            _, err = process.communicate(timeout=60)
            assert process.returncode == 0, err
        finally:
            process.kill()
    trace = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    after = trace["t"] > seen + 0.5
    assert np.all(trace["v"][after] == 0) and np.all(trace["w"][after] == 0)
