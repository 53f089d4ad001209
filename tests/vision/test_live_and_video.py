"""Video of a run, and the live mode on a video the simulator rendered first: one command per
frame, the simulation's commands on a lossless video, and one-line errors for bad input."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra

cv2 = require_extra("cv2")  # the vision extra (installed by `make test`)

from tiltrack.cli import main  # noqa: E402
from tiltrack.params import ParameterError, Scenario, Vision  # noqa: E402
from tiltrack.scenario import load_builtin  # noqa: E402
from tiltrack.sim import simulate  # noqa: E402
from tiltrack.vision.camera import RenderedCamera, camera_seed  # noqa: E402
from tiltrack.vision.live import read_calibration, run_live  # noqa: E402
from tiltrack.vision.video import VideoSink  # noqa: E402


def _scenario(detector: str, duration: float = 8.0) -> Scenario:
    s = load_builtin("straight")  # a moving target: the estimator and the law both work
    return dataclasses.replace(s, vision=Vision(detector=detector),
                               simulation=dataclasses.replace(s.simulation, duration=duration))


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, Path, Path, object]:
    """A simulated run with the blob detector, its frames as lossless AVI and as MP4."""
    folder = tmp_path_factory.mktemp("video")
    s = _scenario("blob")
    raw = VideoSink(s, folder / "camera.avi", raw=True)
    result = simulate(s, camera=RenderedCamera(s, camera_seed(s, 0), raw))
    raw.close()
    annotated = VideoSink(s, folder / "annotated.mp4", folder / "start.gif", gif_seconds=2.0)
    simulate(s, camera=RenderedCamera(s, camera_seed(s, 0), annotated))
    annotated.close()
    np.save(folder / "gif_frames.npy", np.stack(annotated.gif_frames))  # before the palette
    return s, folder / "camera.avi", folder, result


def test_video_and_gif_are_written(rendered: tuple) -> None:
    s, _, folder, result = rendered
    capture = cv2.VideoCapture(str(folder / "annotated.mp4"))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == len(result["t"])
    ok, frame = capture.read()
    assert ok and frame.shape == (s.camera.image_height, s.camera.image_width, 3)
    from PIL import Image

    with Image.open(folder / "start.gif") as gif:
        assert gif.n_frames == 2 * 30 // 4 + 1  # the first 2 s, every fourth frame
        shown = []
        for i in range(gif.n_frames):
            gif.seek(i)
            shown.append(np.asarray(gif.convert("RGB"), dtype=float))
    assert not list(folder.glob(".*tmp*"))  # nothing half-written left behind
    # The GIF looks like the video: one adaptive palette for all frames keeps each colour
    # within 2.6 grey levels on average (a 64-colour palette per frame, as before: 3.9) and
    # every channel's mean within 1.6.
    source = np.load(folder / "gif_frames.npy").astype(float)
    gif_frames = np.stack(shown)
    assert gif_frames.shape == source.shape
    bias = np.abs((gif_frames - source).mean(axis=(0, 1, 2)))
    assert np.all(bias < 2.0), bias
    assert np.mean(np.abs(gif_frames - source)) < 3.0
    # The overlay reads: white letters on a dark band across the top, kept through the palette.
    band = source[:, :40]
    letters = np.all(band > 230, axis=-1)
    assert letters.sum() > 200
    assert np.all(gif_frames[:, :40][letters] > 200)
    assert np.median(band[~letters]) < 60


def test_live_on_a_lossless_rendering_gives_the_simulations_commands(rendered: tuple) -> None:
    s, video, _, result = rendered
    live = run_live(str(video), "blob", s)
    assert live.frames == len(result["t"])
    assert live.commands.shape[0] == live.frames  # one command per frame
    for name in ("v", "w", "w_t", "wheel_r", "wheel_l", "x_i_meas", "y_i_meas", "d_x_meas"):
        np.testing.assert_allclose(live[name], result[name], rtol=0, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(live["mode"], result["mode"])


def test_an_interrupted_live_run_keeps_the_frames_done(rendered: tuple) -> None:
    # Ctrl-C arrives while frame 40 is seen: the 40 frames done are kept, with the commands
    # of the run that was not interrupted, and the run says it was cut short.
    s, video, _, result = rendered

    def make_sink(live: object) -> object:
        def sink(info: object) -> None:
            if info.k == 40:  # type: ignore[attr-defined]
                raise KeyboardInterrupt

        return sink

    live = run_live(str(video), "blob", s, make_sink=make_sink)
    assert live.interrupted and live.frames == 40 and live.commands.shape[0] == 40
    np.testing.assert_allclose(live["v"], result["v"][:40], rtol=0, atol=1e-12)


def test_live_on_a_compressed_video_stays_close(rendered: tuple, tmp_path: Path) -> None:
    s, video, _, result = rendered
    capture = cv2.VideoCapture(str(video))
    mp4 = tmp_path / "camera.mp4"
    writer = cv2.VideoWriter(str(mp4), cv2.VideoWriter.fourcc(*"mp4v"), 30.0,
                             (s.camera.image_width, s.camera.image_height))
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        writer.write(frame)
    writer.release()
    live = run_live(str(mp4), "blob", s)
    assert live.frames == len(result["t"])
    assert np.mean(np.isfinite(live["x_i_meas"])) >= 0.99
    # Compression moves the ball's edges a little, and the commands and the dead reckoning
    # drift apart with it: the measured centre stays within 1 px (measured 0.53 px).
    assert np.nanmax(np.abs(live["x_i_meas"] - result["x_i_meas"])) < 1.0


def test_live_cli_writes_one_command_per_frame(rendered: tuple, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    _, video, _, result = rendered
    assert main(["live", "--source", str(video), "--detector", "blob", "--scenario", "straight",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    per_frame = [line for line in out if line.startswith("t ")]
    assert len(per_frame) == len(result["t"])
    assert "m/s" in per_frame[0] and "tracking" in per_frame[0]
    rows = (tmp_path / "commands.csv").read_text().splitlines()
    assert rows[0].startswith("t,frame,v,w,w_t") and len(rows) == len(result["t"]) + 1


def test_live_hands_each_frames_commands_over_as_they_are_computed(rendered: tuple) -> None:
    # Each frame's row reaches `each_frame` once its step is done, in order: the rows the
    # run returns at its end, bit for bit; the CLI prints each line from there, flushed.
    s, video, _, _ = rendered
    rows: list[np.ndarray] = []
    live = run_live(str(video), "blob", s, each_frame=rows.append)
    np.testing.assert_array_equal(np.array(rows), live.commands)


def test_live_lines_stream_while_the_run_goes_on(rendered: tuple, tmp_path: Path) -> None:
    # Piped, at the file's own frame rate (with the console): the first frame's line arrives
    # while the 8 s run still has seconds to go, not all at its end.
    import subprocess
    import sys
    import time

    _, video, _, _ = rendered
    require_extra("starlette")
    start = time.monotonic()
    with subprocess.Popen([sys.executable, "-m", "tiltrack.cli", "live", "--source", str(video),
                           "--detector", "blob", "--scenario", "straight", "--out",
                           str(tmp_path / "out"), "--console", "--port", "0"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as process:
        try:
            assert process.stdout is not None
            line = process.stdout.readline()
            while not line.startswith("t "):
                line = process.stdout.readline()
            first = time.monotonic() - start
            assert process.poll() is None and line.startswith("t    0.000 s  frame      0")
            _, err = process.communicate(timeout=120)
            total = time.monotonic() - start
            assert process.returncode == 0, err
        finally:
            process.kill()
    assert total - first > 4.0  # most of the 8 s still to come when the first line came


def test_calibration_file_gives_the_intrinsics(rendered: tuple, tmp_path: Path) -> None:
    s, video, _, result = rendered
    path = tmp_path / "camera.yaml"
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    cam = s.camera
    storage.write("camera_matrix", np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]]))
    storage.write("distortion_coefficients", np.zeros((1, 5)))
    storage.write("image_width", cam.image_width)
    storage.write("image_height", cam.image_height)
    storage.release()
    intrinsics, distortion = read_calibration(path)
    assert (intrinsics["fx"], intrinsics["cy"]) == (cam.fx, cam.cy)
    assert distortion is not None and distortion.shape == (5,)
    live = run_live(str(video), "blob", s, calibration=path)
    np.testing.assert_allclose(live["v"], result["v"], atol=1e-12)


def test_bad_live_input_gets_one_line_and_exit_2(rendered: tuple, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    _, video, _, _ = rendered
    junk = tmp_path / "junk.avi"
    junk.write_text("not a video")
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("%YAML:1.0\n---\nfocal: 3\n")
    cases = [
        (["--source", str(tmp_path / "missing.mp4")], "--source: "),
        (["--source", str(junk)], "--source: cannot open"),
        (["--source", str(video), "--calibration", str(garbage)], "calibration: "),
        (["--source", str(video), "--calibration", str(tmp_path / "none.yaml")],
         "is not a readable file"),
        (["--source", str(video), "--scenario", "paper"], "estimator.kind: 'true'"),
    ]
    for extra, message in cases:
        code = main(["live", "--detector", "blob", "--out", str(tmp_path / "o"), *extra])
        err = capsys.readouterr().err.strip()
        assert code == 2, extra
        assert message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o").exists()
    assert main(["live", "--source", str(video), "--detector", "sift", "--out",
                 str(tmp_path)]) == 2
    capsys.readouterr()
    # argparse's errors are one line too.
    assert main(["live", "--source", str(video), "--detector", "blob", "--fps=-3", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("tiltrack: error: argument --fps: must be in (0, 1000] Hz (got -3)")
    with pytest.raises(ParameterError, match=r"camera\.image_width"):
        run_live(str(video), "blob", load_builtin("face"))  # 640 x 480 camera, 320 x 240 video


def test_run_video_needs_a_detector(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "static", "--video", str(tmp_path / "v.mp4"), "--out",
                 str(tmp_path / "o")]) == 2
    assert "--video: needs a detector" in capsys.readouterr().err
    # A GIF alone: the error names --gif, the flag given.
    assert main(["run", "paper", "--gif", str(tmp_path / "x.gif"), "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--gif: needs a detector" in err and "--video" not in err
    assert main(["run", "paper", "--vision", "blob", "--gif", str(tmp_path / "no" / "x.gif"),
                 "--out", str(tmp_path / "o")]) == 2
    assert "--gif: no folder for" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
