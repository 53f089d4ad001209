"""The robot's camera in MuJoCo: each control step renders the camera of the physics world's
trial (`physics.mjcf.CAMERA`, the scenario's intrinsics) offscreen and runs the scenario's
detector on the frame, as `tiltrack.vision.camera.RenderedCamera` does on its drawn ones.
Needs the physics and vision extras.
"""

import time
from collections.abc import Callable
from typing import Any

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from tiltrack.params import Scenario
from tiltrack.physics.mjcf import CAMERA
from tiltrack.vision.camera import FrameInfo, Sink
from tiltrack.vision.detect import features_from_detection, make_detector

__all__ = ["MujocoCamera", "mujoco_camera"]


class MujocoCamera:
    """Renders a MuJoCo trial's camera and detects the target in the frame.

    Parameters
    ----------
    scenario : Scenario
        Its [vision] detector and camera.
    sink : callable, optional
        Called with a `FrameInfo` for every frame.
    buffers : callable, optional
        Gives the array to write the next frame into, or None for a new one (a console's
        shared memory, as for `RenderedCamera`).

    Notes
    -----
    The loop binds it to its trial's model and data (`bind_world`) before the first frame.
    """

    def __init__(self, scenario: Scenario, sink: Sink | None = None,
                 buffers: Callable[[], NDArray[np.uint8] | None] | None = None) -> None:
        self.camera, self.vision = scenario.camera, scenario.vision
        self.detector = make_detector(scenario.vision.detector, scenario.camera,
                                      scenario.vision)
        self.sink, self.buffers = sink, buffers
        self._renderer: Any = None
        self._data: Any = None

    def bind_world(self, world: Any, trial: int) -> None:
        """Render trial `trial` of `world` (a `physics.world.MujocoWorld`).

        Parameters
        ----------
        world : MujocoWorld
            The loop's physics world.
        trial : int
            The trial's index in it.
        """
        bound = world.trials[trial]
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = mujoco.Renderer(bound.model, self.camera.image_height,
                                         self.camera.image_width)
        self._data = bound.data

    def see(self, t: float, k: int, robot: tuple[float, float, float, float],
            target: NDArray[np.float64], mode: int) -> tuple[float, float, float] | None:
        """The detected features (x_i, y_i, d_x) at step k (true principal point), or None.

        Parameters
        ----------
        t : float
            Time [s].
        k : int
            Step.
        robot : tuple of 4 float
            The robot's true (z, x, theta, tilt) (for the sink).
        target : ndarray, shape (6,)
            The target's true position and velocity (for the sink).
        mode : int
            The controller's last mode (for the sink).

        Returns
        -------
        tuple of 3 float or None
        """
        if self._renderer is None:
            raise RuntimeError("MujocoCamera.see: not bound to a world (bind_world)")
        self._renderer.update_scene(self._data, camera=CAMERA)
        rgb = self._renderer.render()
        out = None if self.buffers is None else self.buffers()
        frame = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR, dst=out), dtype=np.uint8)
        captured = time.time()
        found = self.detector.detect(frame)
        if self.sink is not None:
            self.sink(FrameInfo(k, t, frame, found, robot, np.asarray(target[:3]), mode,
                                captured))
        c = self.camera
        return None if found is None else features_from_detection(found, c.cx, c.cy)

    def close(self) -> None:
        """Free the renderer's OpenGL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def mujoco_camera(scenario: Scenario, trial: int, sink: Sink | None = None,
                  buffers: Callable[[], NDArray[np.uint8] | None] | None = None) -> MujocoCamera:
    """A MuJoCo world's camera for a trial (the entry point `tiltrack.sim.world.ENGINES` names);
    the loop binds it to the trial's model (`MujocoCamera.bind_world`).

    Parameters
    ----------
    scenario : Scenario
        The trial's scenario.
    trial : int
        Its index in the batch (bound later, by the loop).
    sink, buffers : callable, optional
        As `MujocoCamera` takes them.

    Returns
    -------
    MujocoCamera
    """
    return MujocoCamera(scenario, sink, buffers)
