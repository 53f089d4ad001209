"""Cameras for the loop through pixels: one that renders the simulated scene, one that reads a
real video source. Each `see`s a frame per control step and returns the detected features.

Both hand every frame, with its detection and the state, to an optional sink (the video
writer of `tiltrack.vision.video`), so nothing keeps the frames in memory.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.detectors import scene_of
from tiltrack.params import Scenario
from tiltrack.vision.detect import Detection, features_from_detection, make_detector
from tiltrack.vision.render import make_scene, render_frame

__all__ = ["FrameInfo", "RenderedCamera", "VideoCamera", "camera_seed", "rendered_camera"]


@dataclass(frozen=True)
class FrameInfo:
    """What a sink gets with each frame.

    Attributes
    ----------
    k : int
        Control step.
    t : float
        Time [s].
    frame : ndarray, shape (h, w, 3), uint8
        The BGR image.
    detection : Detection or None
        What the detector found.
    robot : tuple of 4 float
        (z, x, theta, tilt) of the robot (the simulator's truth, or dead reckoning live).
    target : ndarray, shape (3,) or None
        The target's true position, when known (simulation).
    mode : int
        The controller's mode at the previous step.
    captured : float
        The wall time the frame was rendered or read at [s since the epoch] (the console
        measures its latency to the page from it).
    """

    k: int
    t: float
    frame: NDArray[np.uint8]
    detection: Detection | None
    robot: tuple[float, float, float, float]
    target: NDArray[np.float64] | None
    mode: int
    captured: float


Sink = Callable[[FrameInfo], None]


def camera_seed(scenario: Scenario, trial: int) -> int:
    """The seed of a trial's rendered scene, from the run's seed.

    Parameters
    ----------
    scenario : Scenario
        The trial's scenario.
    trial : int
        Its index in the batch.

    Returns
    -------
    int
    """
    return scenario.simulation.seed * 1_000_003 + trial


class RenderedCamera:
    """Renders the simulated scene from the true state and detects the target in it.

    Parameters
    ----------
    scenario : Scenario
        Its [vision] detector chooses the target's look; its camera and target give the rest.
    seed : int
        The scene's seed.
    sink : callable, optional
        Called with a `FrameInfo` for every frame.
    buffers : callable, optional
        Gives the array to render the next frame into (`render_frame`'s `out`), or None for a
        new one: a console's shared memory (`tiltrack.console.process.ConsoleProcess
        .frame_buffer`), so that the frame it shows needs no copy.
    """

    def __init__(self, scenario: Scenario, seed: int, sink: Sink | None = None,
                 buffers: Callable[[], NDArray[np.uint8] | None] | None = None) -> None:
        vis, cam = scenario.vision, scenario.camera
        self.scene = make_scene(scene_of(vis.detector), cam.image_width, cam.image_height, seed,
                                vis.marker_id, vis.clutter, vis.noise_std, vis.brightness,
                                vis.brightness_period)
        # (no detector: frames only, `frame`; the scene is the ball's, `scene_of`)
        self.detector = None if vis.detector == "none" else make_detector(vis.detector, cam, vis)
        self.camera, self.width = cam, scenario.target.width
        self.heading = scenario.target.heading
        self.sink, self.buffers = sink, buffers

    def frame(self, t: float, k: int, robot: tuple[float, float, float, float],
              target: NDArray[np.float64]) -> NDArray[np.uint8]:
        """The camera's frame (BGR) at step k, without detecting (`see`'s arguments).

        Returns
        -------
        ndarray, shape (height, width, 3), uint8
        """
        vx, vz = target[3], target[5]
        if vx * vx + vz * vz > 1e-12:  # the target faces where it goes
            self.heading = float(np.arctan2(vx, vz))
        c = self.camera
        return render_frame(self.scene, c.fx, c.fy, c.cx, c.cy, c.dy, *robot, target[:3],
                            self.heading, self.width, t, k,
                            None if self.buffers is None else self.buffers())

    def see(self, t: float, k: int, robot: tuple[float, float, float, float],
            target: NDArray[np.float64], mode: int) -> tuple[float, float, float] | None:
        """The detected features (x_i, y_i, d_x) at step k (true principal point), or None.

        Parameters
        ----------
        t : float
            Time [s].
        k : int
            Step (picks the sensor noise).
        robot : tuple of 4 float
            The robot's true (z, x, theta, tilt).
        target : ndarray, shape (6,)
            The target's true position and velocity.
        mode : int
            The controller's last mode (for the sink).

        Returns
        -------
        tuple of 3 float or None
        """
        if self.detector is None:
            raise ValueError("vision.detector: a camera that detects needs one (got 'none')")
        c = self.camera
        frame = self.frame(t, k, robot, target)
        captured = time.time()
        found = self.detector.detect(frame)
        if self.sink is not None:
            self.sink(FrameInfo(k, t, frame, found, robot, np.asarray(target[:3]), mode,
                                captured))
        return None if found is None else features_from_detection(found, c.cx, c.cy)


def rendered_camera(scenario: Scenario, trial: int, sink: Sink | None = None,
                    buffers: Callable[[], NDArray[np.uint8] | None] | None = None
                    ) -> "RenderedCamera":
    """A kinematic world's camera for a trial (the entry point `tiltrack.sim.world.ENGINES`
    names): a `RenderedCamera` on the trial's seed (`camera_seed`).

    Parameters
    ----------
    scenario : Scenario
        The trial's scenario.
    trial : int
        Its index in the batch.
    sink, buffers : callable, optional
        As `RenderedCamera` takes them.

    Returns
    -------
    RenderedCamera
    """
    return RenderedCamera(scenario, camera_seed(scenario, trial), sink, buffers)


class VideoCamera:
    """Reads the frames of a video source (a file or a camera) and detects the target.

    Parameters
    ----------
    capture : cv2.VideoCapture
        An opened source.
    detector : str
        'blob', 'aruco' or 'face'.
    scenario : Scenario
        Its camera gives the intrinsics.
    distortion : ndarray or None
        OpenCV distortion coefficients; the detected centre is undistorted with them.
    sink : callable, optional
        Called with a `FrameInfo` for every frame.
    """

    def __init__(self, capture: Any, detector: str, scenario: Scenario,
                 distortion: NDArray[np.float64] | None = None, sink: Sink | None = None) -> None:
        cam = scenario.camera
        self.capture = capture
        self.detector = make_detector(detector, cam, scenario.vision)
        self.camera = cam
        self.matrix = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]], float)
        self.distortion = distortion
        self.sink = sink
        self.frames_read = 0

    def see(self, t: float, k: int, robot: tuple[float, float, float, float],
            target: NDArray[np.float64], mode: int) -> tuple[float, float, float] | None:
        """The detected features in the next frame, or None (no frame or no target).

        Parameters
        ----------
        t : float
            Time [s].
        k : int
            Step.
        robot : tuple of 4 float
            The robot's (z, x, theta, tilt) by dead reckoning.
        target : ndarray
            Unused (live, the target's state is not known).
        mode : int
            The controller's last mode (for the sink).

        Returns
        -------
        tuple of 3 float or None
        """
        ok, frame = self.capture.read()
        captured = time.time()
        if not ok:
            return None
        self.frames_read += 1
        frame = np.asarray(frame, dtype=np.uint8)
        found = self.detector.detect(frame)
        if self.sink is not None:
            self.sink(FrameInfo(k, t, frame, found, robot, None, mode, captured))
        if found is None:
            return None
        c = self.camera
        u, v = found.u, found.v
        if self.distortion is not None and np.any(self.distortion != 0):
            point = np.array([[[u, v]]], float)
            u, v = cv2.undistortPoints(point, self.matrix, self.distortion,
                                       P=self.matrix)[0, 0]
        return float(u - c.cx), float(c.cy - v), found.width
