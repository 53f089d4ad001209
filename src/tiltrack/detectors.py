"""The registry of detectors: each name a scenario's ``[vision] detector`` or the command
line's ``--vision``/``--detector`` may give, where its detector is built, and what a simulated
scene shows for it.

A new detector is one module with a factory ``(camera, vision) -> detector`` (an object whose
``detect(frame)`` gives a `tiltrack.vision.detect.Detection` or None), registered here once:
the scenario's check, the command line's choices and `tiltrack.vision.detect.make_detector`
read this table. The factories are named as ``"module:function"`` and imported only when a
detector is built, so this module, low in the layers, imports none of them.
"""

from typing import NamedTuple

__all__ = ["DETECTORS", "NO_DETECTOR", "DetectorEntry", "scene_of", "vision_detectors"]


class DetectorEntry(NamedTuple):
    """One registered detector."""

    build: str
    """``"module:function"``: called with (camera, vision), gives the detector."""
    scene: str
    """What a simulated scene draws for it: 'ball', 'marker' or 'face' (`tiltrack.vision.render`
    and `tiltrack.physics.mjcf` draw these)."""
    summary: str
    """What it finds, in a few words (the command line's help)."""


DETECTORS: dict[str, DetectorEntry] = {
    "blob": DetectorEntry("tiltrack.vision.detect:blob_detector", "ball",
                          "a coloured ball, by its hue"),
    "aruco": DetectorEntry("tiltrack.vision.detect:marker_detector", "marker",
                           "an ArUco marker, by its id"),
    "face": DetectorEntry("tiltrack.vision.detect:face_detector", "face",
                          "a human face (OpenCV's Haar cascades)"),
}
"""The detectors by name."""

NO_DETECTOR = "none"
"""The ``[vision] detector`` of a run without pixels: the exact features, through sensing."""


def vision_detectors() -> tuple[str, ...]:
    """What ``[vision] detector`` may be: 'none', then every registered detector.

    Returns
    -------
    tuple of str
    """
    return (NO_DETECTOR, *DETECTORS)


def scene_of(detector: str) -> str:
    """What a simulated scene draws as the target for a ``[vision] detector``.

    Parameters
    ----------
    detector : str
        'none' (the scene a run without pixels would show: the ball) or a registered name.

    Returns
    -------
    str
        'ball', 'marker' or 'face'.
    """
    return "ball" if detector == NO_DETECTOR else DETECTORS[detector].scene
