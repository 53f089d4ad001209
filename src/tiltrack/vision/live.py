"""Live mode: the detector and the controller on a real video source (a file or a camera).

The same loop as the simulator's (`tiltrack.sim.loop.run_loop`), with a `VideoCamera` in place
of the rendered one: each frame of the source is one control step at the source's frame rate,
its detection goes through the estimator, the supervisor and the law, and the commands are
what the robot would be sent. Without the robot's odometry, the pose and the tilt the
controller needs are dead reckoning of its own commands (as the simulator's odometry is), so on
a video the simulator rendered, the commands are those of the simulation, frame for frame.
"""

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.params import (
    MAX_IMAGE_PX,
    MAX_STEPS,
    Camera,
    ParameterError,
    Scenario,
    Sensing,
    Simulation,
)
from tiltrack.progress import progress_bar
from tiltrack.sim.layout import COL
from tiltrack.sim.loop import run_loop
from tiltrack.sim.result import RunInterrupted
from tiltrack.vision.camera import Sink, VideoCamera

__all__ = ["COMMAND_COLUMNS", "LiveRun", "calibration_intrinsics", "is_camera_index",
           "open_source", "read_calibration", "run_live"]

MAX_CAMERA_INDEX = 1023  # OpenCV's camera indices (V4L2 devices /dev/video0 ...)
COMMAND_COLUMNS = ("t", "frame", "v", "w", "w_t", "wheel_r", "wheel_l", "mode", "status",
                   "x_i_meas", "y_i_meas", "d_x_meas", "si")
"""Columns of the live mode's commands.csv (the trace's, without the simulator's truth)."""


def read_calibration(path: str | Path) -> tuple[dict[str, float], NDArray[np.float64] | None]:
    """Intrinsics from an OpenCV calibration file (YAML or XML, `cv2.FileStorage`).

    Reads `camera_matrix` (3 x 3), and optionally `distortion_coefficients`, `image_width`,
    `image_height` (the names OpenCV's calibration sample writes).

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    intrinsics : dict
        fx, fy, cx, cy, and image_width, image_height when present.
    distortion : ndarray or None
    """
    where = f"calibration: {str(path)!r}"
    if not Path(path).is_file():
        raise ParameterError(f"{where} is not a readable file")
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise ParameterError(f"{where} is not an OpenCV calibration file ({exc.msg})") from exc
    except SystemError as exc:  # OpenCV's parser failing inside the binding (malformed YAML)
        cause = exc.__cause__ or exc.__context__
        detail = getattr(cause, "msg", None) or "not valid YAML or XML"
        raise ParameterError(f"{where} is not an OpenCV calibration file "
                             f"({str(detail).strip().splitlines()[0]})") from None
    if not storage.isOpened():
        raise ParameterError(f"{where} is not an OpenCV calibration file")
    try:
        matrix = storage.getNode("camera_matrix").mat()
        if matrix is None or np.shape(matrix) != (3, 3):
            raise ParameterError(f"{where}: needs camera_matrix, a 3 x 3 matrix")
        out = {"fx": float(matrix[0, 0]), "fy": float(matrix[1, 1]), "cx": float(matrix[0, 2]),
               "cy": float(matrix[1, 2])}
        for key in ("image_width", "image_height"):
            node = storage.getNode(key)
            if not node.empty():
                out[key] = float(node.real())
        node = storage.getNode("distortion_coefficients")
        distortion = None if node.empty() else np.asarray(node.mat(), float).ravel()
    finally:
        storage.release()
    # The camera's own ranges (`tiltrack.params.Camera`), said of the file; without an image
    # size the principal point may lie anywhere an image could reach.
    given: dict[str, Any] = {"image_width": MAX_IMAGE_PX, "image_height": MAX_IMAGE_PX}
    for key, value in out.items():  # a whole size as an int, anything else as it is (refused)
        given[key] = int(value) if key.startswith("image_") and math.isfinite(value) and \
            value == int(value) else value
    try:
        Camera(**given)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    if distortion is not None and not (distortion.size in (4, 5, 8, 12, 14)
                                       and np.all(np.isfinite(distortion))):
        raise ParameterError(f"{where}: distortion_coefficients must be 4, 5, 8, 12 or 14 "
                             f"finite numbers (got {distortion.size})")
    return out, distortion


def calibration_intrinsics(path: str | Path) -> dict[str, float | int]:
    """A calibration file's intrinsics as the camera's parameters: fx, fy, cx, cy [px] and,
    when the file gives them, image_width and image_height as whole pixels.

    Parameters
    ----------
    path : str or Path
        An OpenCV calibration file (`read_calibration`).

    Returns
    -------
    dict
    """
    intrinsics = read_calibration(path)[0]
    return {k: (int(v) if k.startswith("image_") else v) for k, v in intrinsics.items()}


def is_camera_index(source: str) -> bool:
    """Whether a --source names a camera ('0', '1', ...) rather than a file.

    Parameters
    ----------
    source : str

    Returns
    -------
    bool
    """
    return source.isascii() and source.isdigit()  # ('¹' is a digit to str.isdigit, not to int)


def open_source(source: str) -> Any:
    """An opened `cv2.VideoCapture` of a file path or a camera index.

    Parameters
    ----------
    source : str
        A video file's path, or a camera index ('0', '1', ...).

    Returns
    -------
    cv2.VideoCapture
    """
    if is_camera_index(source):
        if int(source) > MAX_CAMERA_INDEX:
            raise ParameterError(f"--source: a camera index must be in [0, {MAX_CAMERA_INDEX}] "
                                 f"(got {source})")
        opened: int | str = int(source)
        what = f"camera {source}"
    else:
        if not Path(source).is_file():
            raise ParameterError(f"--source: {source!r} is not a file or a camera index")
        opened, what = source, repr(source)
    # OpenCV logs each backend it tries; the error below is the one line that counts.
    quiet = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        capture = cv2.VideoCapture(opened)
    finally:
        cv2.utils.logging.setLogLevel(quiet)
    if not capture.isOpened():
        raise ParameterError(f"--source: cannot open {what} as a video")
    return capture


@dataclasses.dataclass(frozen=True)
class LiveRun:
    """The commands of a live run, one row per frame (`COMMAND_COLUMNS`), and its scenario;
    `interrupted` when Ctrl-C ended it before the source did; `trace`, the loop's rows of the
    frames done (`tiltrack.sim.layout.COL`: its world is the commands integrated, not a
    truth)."""

    scenario: Scenario
    commands: NDArray[np.float64]
    frames: int
    interrupted: bool = False
    trace: NDArray[np.float64] = dataclasses.field(
        default_factory=lambda: np.zeros((0, len(COL))), repr=False)

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        return self.commands[:, COMMAND_COLUMNS.index(name)]


def run_live(source: str, detector: str, scenario: Scenario,
             calibration: str | Path | None = None, duration: float | None = None,
             fps: float | None = None,
             make_sink: Callable[[Scenario], Sink] | None = None,
             progress: bool = False,
             make_controller: Callable[[Scenario, VideoCamera], Any] | None = None,
             each_frame: Callable[[NDArray[np.float64]], None] | None = None) -> LiveRun:
    """Run the detector and the controller on every frame of a video source.

    Parameters
    ----------
    source : str
        A video file, or a camera index.
    detector : str
        'blob', 'aruco' or 'face'.
    scenario : Scenario
        Controller, estimator, supervisor and loss settings, the camera (unless `calibration`
        gives it) and the robot's initial pose and tilt. The estimator cannot be 'true'.
    calibration : str or Path, optional
        An OpenCV calibration file with the intrinsics.
    duration : float, optional
        Seconds to run; needed for a camera, else the whole file.
    fps : float, optional
        Frame rate, when the source does not say.
    make_sink : callable, optional
        Given the scenario actually run (the source's camera and frame rate), returns a sink
        called with each frame (for a video of the run).
    progress : bool
        Show a bar of the frames done on a terminal (`tiltrack.progress`).
    make_controller : callable, optional
        Given the scenario run and its camera, returns the `tiltrack.sim.loop.LoopController`
        that turns each frame's detection into commands (the console's operator) instead of
        the onboard controller.
    each_frame : callable, optional
        Called with each frame's row of `commands` (`COMMAND_COLUMNS`) as soon as its commands
        are computed.

    Returns
    -------
    LiveRun
    """
    if scenario.estimator.kind == "true":
        raise ParameterError("estimator.kind: 'true' needs the simulator's truth; live, use "
                             "'kalman', 'turn_rate' or 'none'")
    capture = open_source(source)
    try:
        rate = fps or float(capture.get(cv2.CAP_PROP_FPS))
        if not (np.isfinite(rate) and rate > 0):
            raise ParameterError("--fps: the source gives no frame rate; say it with --fps")
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        if duration is None:
            if count <= 0 and not is_camera_index(source):
                raise ParameterError(f"--source: {source!r} holds no frames")
            if count <= 0:
                raise ParameterError("--duration: a camera source needs a duration [s]")
            duration = count / rate
        if duration * rate > MAX_STEPS:  # checked before the run is prepared, named here
            raise ParameterError(f"--duration: must be <= {MAX_STEPS} frames at {rate:g} Hz "
                                 f"(got {duration:g} s)")
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        cam = scenario.camera
        distortion = None
        if calibration is not None:
            intrinsics, distortion = read_calibration(calibration)
            cam = Camera(fx=intrinsics["fx"], fy=intrinsics["fy"], cx=intrinsics["cx"],
                         cy=intrinsics["cy"], image_width=width, image_height=height, dy=cam.dy)
        elif (width, height) != (cam.image_width, cam.image_height):
            raise ParameterError(
                f"camera.image_width: the source is {width} x {height} px but the scenario's "
                f"camera is {cam.image_width} x {cam.image_height}; give its calibration")
        live = dataclasses.replace(
            scenario, camera=cam, vision=dataclasses.replace(scenario.vision, detector=detector),
            sensing=Sensing(), simulation=Simulation(control_rate=rate, duration=duration,
                                                     seed=scenario.simulation.seed))
        sink = None if make_sink is None else make_sink(live)
        camera = VideoCamera(capture, detector, live, distortion, sink)
        controller = None if make_controller is None else make_controller(live, camera)
        interrupted = False
        with progress_bar(live.simulation.n_steps, "live", unit="frame", shown=progress,
                          defer_interrupt=True) as bar:
            try:
                traces, _ = run_loop([live], 1, {0: camera}, controller, progress=bar,
                                     each_step=None if each_frame is None else (
                                         lambda row: each_frame(_command_row(
                                             row, live.simulation.dt))))
            except RunInterrupted as stop:  # keep the frames done
                (traces, _), interrupted = stop.partial, True
    finally:
        capture.release()
    done = min(camera.frames_read, traces.shape[1])
    commands = _command_row(traces[0][:done], live.simulation.dt)
    return LiveRun(live, commands, done, interrupted, traces[0][:done])


def _command_row(trace: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """`COMMAND_COLUMNS` of trace rows, shape (n, columns) or one row (then one row back): the
    frame index is the step, t / dt."""
    rows = np.atleast_2d(trace)
    t = rows[:, COL["t"]]
    out = np.stack([t, np.rint(t / dt)] + [rows[:, COL[c]] for c in COMMAND_COLUMNS[2:]],
                   axis=1)
    return out[0] if trace.ndim == 1 else out
