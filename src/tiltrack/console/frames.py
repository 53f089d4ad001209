"""The camera's frames for the console: each annotated frame (the detected box, the desired
box, the mode: `tiltrack.vision.video.VideoSink.annotate`), JPEG-encoded, published to the hub
(needs the vision extra); and a click on a frame, which sets the blob detector's colour
(`aim_blob`).

Whoever has a frame only hands it over (`ConsoleFrames.__call__`, a reference swapped): the
overlay and the JPEG are made in a thread of their own, for the newest frame only and only
while a page is connected. It runs where the server runs: in the console's own process for a
run's loop (`process.ConsoleProcess`), in the ROS console's node.
"""

import threading
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.params import ParameterError, Scenario
from tiltrack.vision.camera import FrameInfo
from tiltrack.vision.colour import pick_colour
from tiltrack.vision.detect import BlobDetector
from tiltrack.vision.video import VideoSink

__all__ = ["AIM_BOX_PX", "JPEG_QUALITY", "ConsoleFrames", "aim_blob"]

JPEG_QUALITY = 80
AIM_BOX_PX = 21  # the square around a click whose pixels give the blob's colour


class ConsoleFrames:
    """A camera sink (`tiltrack.vision.camera.Sink`) that publishes each frame to the console.

    Parameters
    ----------
    hub : ConsoleHub
        Where the frames go (`ConsoleHub.publish_frame`); its operator's set point is drawn.
    scenario : Scenario
        The camera and the control rate.
    """

    def __init__(self, hub: Any, scenario: Scenario) -> None:
        self.hub = hub
        self.annotator = VideoSink(scenario)
        self._latest: FrameInfo | None = None
        self._new = threading.Condition()
        self._closed = False
        self._encoder = threading.Thread(target=self._encode_frames, daemon=True,
                                         name="tiltrack-console-frames")
        self._encoder.start()

    def __call__(self, info: FrameInfo) -> None:
        """Hand one frame over (to be annotated and encoded off the loop).

        Parameters
        ----------
        info : FrameInfo
        """
        with self._new:
            self._latest = info
            self._new.notify()

    def _encode_frames(self) -> None:
        done: FrameInfo | None = None
        while True:
            with self._new:
                while not self._closed and (self._latest is None or self._latest is done):
                    self._new.wait()
                if self._closed or self._latest is None:
                    return
                done = info = self._latest
            if self.hub.clients == 0:
                continue  # nobody watches: nothing to encode
            self.annotator.desired = self.hub.operator.scenario.controller.desired
            ok, jpeg = cv2.imencode(".jpg", self.annotator.annotate(info),
                                    [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if ok:
                self.hub.publish_frame(jpeg.tobytes(), info.t, info.captured)

    def close(self) -> None:
        """Stop the encoding thread."""
        with self._new:
            self._closed = True
            self._new.notify()
        self._encoder.join(10)


def aim_blob(holder: Any, frame: NDArray[np.uint8] | None,
             pixel: tuple[float, float]) -> str | None:
    """Set `holder`'s blob detector to the colour about a clicked pixel of `frame`.

    Parameters
    ----------
    holder : object or None
        What holds the detector (its ``detector`` attribute: a
        `tiltrack.vision.camera.RenderedCamera` or a live run's); None: this source has none.
    frame : ndarray, shape (h, w, 3), uint8, or None
        The newest frame (BGR); None: none yet.
    pixel : tuple of 2 float
        (u, v) [px], inside the image.

    Returns
    -------
    str or None
        None when done; else why not, in one line.
    """
    if holder is None or not isinstance(holder.detector, BlobDetector):
        kind = "no" if holder is None else type(holder.detector).__name__
        return f"aim: picks a blob detector's colour; this source has {kind} detector"
    if frame is None:
        return "aim: no frame yet"
    height, width = frame.shape[:2]
    half = AIM_BOX_PX // 2
    x = min(max(round(pixel[0]) - half, 0), width - AIM_BOX_PX)
    y = min(max(round(pixel[1]) - half, 0), height - AIM_BOX_PX)
    try:
        pick = pick_colour(frame, (x, y, AIM_BOX_PX, AIM_BOX_PX))
    except ParameterError:
        return (f"aim: the {AIM_BOX_PX} px square about ({pixel[0]:.0f}, {pixel[1]:.0f}) "
                "holds no colourful pixels to pick a colour from")
    holder.detector = BlobDetector(pick.hue, pick.min_saturation, pick.min_value)
    return None
