"""The ball's colour picked from a frame: robust HSV statistics inside a box around it, in the
units of a scenario's `[vision]` section (hue in degrees, saturation and value as fractions).

`tiltrack vision pick-colour --source F --box X,Y,W,H` prints the lines; `pick_colour` is the
function behind it.
"""

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.params import ParameterError, Vision

__all__ = ["GRID_STEP_PX", "HUE_MARGIN_DEG", "ColourPick", "gridded", "parse_box", "pick_colour",
           "read_frame"]

HUE_MARGIN_DEG = 6.0  # [degrees] added on each side of the ball's hue spread
_LOW_MARGIN = 0.08  # taken off the saturation and value floors (shading on the ball's edge)
_SPREAD = (2.0, 98.0)  # percentiles of the ball's pixels that bound its hue, S and V
_COLOURFUL = 0.25  # a box whose 90th-percentile saturation is lower holds no coloured ball
_BIN_DEG, _BINS = 5.0, 72  # the hue histogram that finds the ball's hue
_NEAR_PEAK_DEG = 30.0  # [degrees]: a pixel this near the peak is the ball's


@dataclass(frozen=True)
class ColourPick:
    """A colour as `[vision]` takes it, with what it was picked from.

    Attributes
    ----------
    hue : tuple of 2 float
        [lo, hi] in degrees; lo > hi wraps through red.
    min_saturation, min_value : float
        In [0, 1].
    centre_hue : float
        The ball pixels' circular mean hue [degrees].
    pixels : int
        The pixels taken as the ball's.
    """

    hue: tuple[float, float]
    min_saturation: float
    min_value: float
    centre_hue: float
    pixels: int

    def toml(self) -> str:
        """The `[vision]` lines that select this colour."""
        return (f"[vision]\n# picked from {self.pixels} px, mean hue {self.centre_hue:.1f} deg\n"
                f"hue = [{self.hue[0]:.1f}, {self.hue[1]:.1f}]\n"
                f"min_saturation = {self.min_saturation:.3f}\n"
                f"min_value = {self.min_value:.3f}\n")


def parse_box(text: str, width: int, height: int) -> tuple[int, int, int, int]:
    """X,Y,W,H [px] inside an image of width x height.

    Parameters
    ----------
    text : str
        'X,Y,W,H'.
    width, height : int
        The image's size.

    Returns
    -------
    tuple of 4 int

    Raises
    ------
    ParameterError
        Not four integers, or a box not inside the image or under 2 x 2 px.
    """
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(f"--box: must be X,Y,W,H in whole pixels (got {text!r})") from None
    if not (0 <= x and 0 <= y and w >= 2 and h >= 2 and x + w <= width and y + h <= height):
        raise ParameterError(f"--box: must lie inside the {width} x {height} px image, at "
                             f"least 2 x 2 px (got {text!r})")
    return x, y, w, h


def read_frame(source: str, frame: int = 0) -> NDArray[np.uint8]:
    """Frame `frame` of a video file, or an image file (frame 0).

    Parameters
    ----------
    source : str
        A path.
    frame : int
        The frame's index, >= 0.

    Returns
    -------
    ndarray, shape (h, w, 3), uint8
        BGR.

    Raises
    ------
    ParameterError
        Not a readable image or video, or too few frames.
    """
    if frame < 0:
        raise ParameterError(f"--frame: must be >= 0 (got {frame})")
    if not Path(source).is_file():
        raise ParameterError(f"--source: {source!r} is not a file")
    image = cv2.imread(source, cv2.IMREAD_COLOR)
    if image is not None:
        if frame != 0:
            raise ParameterError(f"--frame: {source!r} is an image: its only frame is 0")
        return np.asarray(image, dtype=np.uint8)
    from tiltrack.vision.live import open_source  # the one reader of videos

    try:
        capture = open_source(source)
    except ParameterError:
        raise ParameterError(f"--source: cannot read {source!r} as an image or a video"
                             ) from None
    try:
        for k in range(frame + 1):
            ok, image = capture.read()
            if not ok:
                raise ParameterError(f"--frame: {source!r} has {k} frames (got {frame})")
    finally:
        capture.release()
    return np.asarray(image, dtype=np.uint8)


def pick_colour(image: NDArray[np.uint8], box: tuple[int, int, int, int]) -> ColourPick:
    """The colour of the ball inside a box: robust statistics of its pixels' H, S and V.

    The box's colourful pixels (saturation at least half the box's 90th percentile: a box drawn
    around a ball also holds background) within 30 degrees of their hue histogram's peak are
    the ball's. Their hue is taken about its circular mean, so a red ball's hues on both sides
    of 0 degrees give a range that wraps. The range is the 2nd to the 98th percentile of the
    deviations, widened by HUE_MARGIN_DEG each side; the saturation and value floors are the
    pixels' 2nd percentiles, lowered by 0.08.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3), uint8
        BGR.
    box : tuple of 4 int
        X, Y, W, H [px] (`parse_box`).

    Returns
    -------
    ColourPick

    Raises
    ------
    ParameterError
        The box holds no colourful pixels (a grey or dark patch).
    """
    x, y, w, h = box
    hsv = cv2.cvtColor(np.ascontiguousarray(image[y:y + h, x:x + w]), cv2.COLOR_BGR2HSV_FULL)
    hue = hsv[..., 0].astype(float).ravel() * (360.0 / 256.0)
    sat, val = (hsv[..., i].astype(float).ravel() / 255.0 for i in (1, 2))
    ball = sat >= 0.5 * np.percentile(sat, 90)
    if np.percentile(sat, 90) < _COLOURFUL or np.count_nonzero(ball) < 4:
        raise ParameterError(f"--box: {box} holds no colourful pixels to pick a colour from")
    # The ball's hue: the peak of the colourful pixels' hue histogram (circular), so that
    # clutter caught in the box's corners does not pull it; then the pixels near that peak.
    counts = np.bincount((hue[ball] // _BIN_DEG).astype(int) % _BINS, minlength=_BINS)
    smooth = counts + 0.5 * (np.roll(counts, 1) + np.roll(counts, -1))
    peak = (np.argmax(smooth) + 0.5) * _BIN_DEG
    near = np.abs((hue - peak + 180.0) % 360.0 - 180.0) <= _NEAR_PEAK_DEG
    ball &= near
    angles = np.radians(hue[ball])
    centre = float(np.degrees(np.arctan2(np.mean(np.sin(angles)), np.mean(np.cos(angles)))))
    deviation = (hue[ball] - centre + 180.0) % 360.0 - 180.0
    lo_dev, hi_dev = np.percentile(deviation, _SPREAD)
    span = min(hi_dev - lo_dev + 2 * HUE_MARGIN_DEG, 359.0)
    lo = (centre + (lo_dev + hi_dev) / 2 - span / 2) % 360.0
    hi = (lo + span) % 360.0
    floor_s = max(0.0, float(np.percentile(sat[ball], _SPREAD[0])) - _LOW_MARGIN)
    floor_v = max(0.0, float(np.percentile(val[ball], _SPREAD[0])) - _LOW_MARGIN)
    pick = ColourPick((round(float(lo), 1) % 360.0, round(float(hi), 1) % 360.0),
                      round(floor_s, 3), round(floor_v, 3), centre % 360.0,
                      int(np.count_nonzero(ball)))
    Vision(hue=pick.hue, min_saturation=pick.min_saturation, min_value=pick.min_value)
    return pick


GRID_STEP_PX = 50
"""Spacing of the grid `gridded` draws over a frame, labelled in pixels, to read a box off."""


def gridded(image: NDArray[np.uint8], step: int = GRID_STEP_PX) -> NDArray[np.uint8]:
    """A copy of a frame with a labelled pixel grid, to read `pick-colour`'s box off.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3), uint8
        BGR.
    step : int
        Grid spacing [px].

    Returns
    -------
    ndarray, shape (h, w, 3), uint8
        The frame, lines every `step` pixels in both directions, each labelled with its x or y.
    """
    out = image.copy()
    h, w = out.shape[:2]
    for x in range(step, w, step):
        cv2.line(out, (x, 0), (x, h - 1), (255, 255, 255), 1)
        cv2.putText(out, str(x), (x + 2, 12), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 255), 1)
    for y in range(step, h, step):
        cv2.line(out, (0, y), (w - 1, y), (255, 255, 255), 1)
        cv2.putText(out, str(y), (2, y - 2), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 255), 1)
    return np.asarray(out, dtype=np.uint8)

