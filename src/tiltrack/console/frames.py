"""The camera's frames for the console: each annotated frame (the detected box, the desired
box, the mode: `tiltrack.vision.video.VideoSink.annotate`), JPEG-encoded, published to the hub
as the loop renders it (needs the vision extra)."""

from typing import Any

import cv2

from tiltrack.params import Scenario
from tiltrack.vision.camera import FrameInfo, Sink
from tiltrack.vision.video import VideoSink

__all__ = ["JPEG_QUALITY", "ConsoleFrames"]

JPEG_QUALITY = 80


class ConsoleFrames:
    """A camera sink (`tiltrack.vision.camera.Sink`) that publishes each frame to the console.

    Parameters
    ----------
    hub : ConsoleHub
        Where the frames go (`ConsoleHub.publish_frame`); its operator's set point is drawn.
    scenario : Scenario
        The camera and the control rate.
    then : Sink, optional
        Another sink that gets each frame first (a video of the run).
    """

    def __init__(self, hub: Any, scenario: Scenario, then: Sink | None = None) -> None:
        self.hub, self.then = hub, then
        self.annotator = VideoSink(scenario)

    def __call__(self, info: FrameInfo) -> None:
        """Publish one frame.

        Parameters
        ----------
        info : FrameInfo
        """
        if self.then is not None:
            self.then(info)
        self.annotator.desired = self.hub.operator.scenario.controller.desired
        ok, jpeg = cv2.imencode(".jpg", self.annotator.annotate(info),
                                [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if ok:
            self.hub.publish_frame(jpeg.tobytes(), info.t)
