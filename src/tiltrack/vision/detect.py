"""Detectors that turn a camera frame into a box and a confidence, or nothing.

    BlobDetector    a colour ball: HSV threshold, the largest connected component, moments
    MarkerDetector  an ArUco marker (`cv2.aruco.ArucoDetector`); its vertical sides give d_x
    FaceDetector    OpenCV's Haar frontal-face cascade, searched near the last box

Each detector searches a window around its last detection first (three times the box) and the
whole frame when that fails, which keeps the per-frame cost low while tracking.
`features_from_detection` turns a detection into the paper's features (x_i, y_i, d_x) (design
notes, sec. 3): x_i = u - c_x, y_i = c_y - v, d_x the target's apparent width.
"""

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.detectors import DETECTORS
from tiltrack.extras import entry_point
from tiltrack.params import Camera, Vision
from tiltrack.vision.render import ARUCO_DICTIONARY, face_texture

__all__ = ["BlobDetector", "Detection", "FaceDetector", "MarkerDetector", "blob_detector",
           "colour_mask", "face_detector", "features_from_detection", "hsv_ranges",
           "make_detector", "marker_detector"]

_WINDOW = 3.0  # the local search window, in box sizes
# The eyes' search, chosen on the rendered face test for accuracy at little cost (5.5 ms a
# face): the face box scaled to EYE_NORM_PX wide, eye boxes of EYE_SIZES of it, scale steps of
# EYE_SCALE_STEP. At 200 px and steps of 1.03 it was as accurate and took 75 ms.
EYE_NORM_PX = 100.0
EYE_SIZES = (0.15, 0.35)
EYE_SCALE_STEP = 1.05


@dataclass(frozen=True)
class Detection:
    """A detected target.

    Attributes
    ----------
    u, v : float
        Centre in pixel coordinates (column, row) [px].
    width : float
        Apparent width of the target, the paper's d_x [px].
    box : tuple of 4 float
        Bounding box (x, y, w, h) [px].
    confidence : float
        In [0, 1].
    """

    u: float
    v: float
    width: float
    box: tuple[float, float, float, float]
    confidence: float


def features_from_detection(detection: Detection, cx: float, cy: float
                            ) -> tuple[float, float, float]:
    """(x_i, y_i, d_x) of a detection in the paper's convention: x_i = u - c_x, y_i = c_y - v.

    Parameters
    ----------
    detection : Detection
        A detection.
    cx, cy : float
        The principal point the controller uses [px].

    Returns
    -------
    x_i, y_i, d_x : float
        [px].
    """
    return detection.u - cx, cy - detection.v, detection.width


def _window(last: Detection | None, shape: tuple[int, ...]) -> tuple[int, int, int, int] | None:
    """The local search window (x0, y0, x1, y1) around the last detection, or None."""
    if last is None:
        return None
    w, h = last.box[2], last.box[3]
    half = 0.5 * _WINDOW * max(w, h, 8.0)
    x0, y0 = int(max(0, last.u - half)), int(max(0, last.v - half))
    x1, y1 = int(min(shape[1], last.u + half)), int(min(shape[0], last.v + half))
    return (x0, y0, x1, y1) if x1 - x0 >= 8 and y1 - y0 >= 8 else None


class BlobDetector:
    """The ball: a blob of its colour that looks like a ball and, while tracked, like this ball.

    HSV threshold (`hsv_ranges`), connected components, then for each blob of at least
    `min_area` pixels:
    - compactness: its area against its enclosing circle's, at least `min_compactness` (a disc
      is about 1, a square 0.64, a bar or a ball cut in half by the frame's edge 0.5 or less);
    - while a ball was found in the last `memory` frames: a width within a factor
      size_ratio ** (1 + misses / size_relax) of its width, and a centre within
      (2 + misses / 5) of its widths of its last centre. Both gates open while the ball stays
      unseen: one that left the view and comes back nearer or farther is found by its look,
      not by the size it had when it left; they are gone with the track.

    Of those, the one nearest the track (in widths of distance plus the log of the size ratio),
    or the largest without a track. The centre is the blob's centroid; d_x is the width of the
    ellipse with the same second moments, 4 sqrt(mu20 / m00), which does not depend on the
    threshold's edge pixels as a bounding box would. No blob passing: no target (the loss
    handling takes over).

    Parameters
    ----------
    hue : tuple of 2 float
        Hue range [degrees, 0-360]; lo > hi wraps through red (`tiltrack.params.Vision`).
    min_saturation, min_value : float
        Lower bounds of saturation and value, in [0, 1].
    min_area : int
        Smallest blob [px].
    min_compactness : float
        Least area / (pi r^2) of the enclosing circle.
    size_ratio : float
        Largest width change against the track from one frame to the next, as a factor.
    memory : int
        Frames a track is kept without a detection.
    size_relax : float
        Missed frames over which the size gate's exponent grows by one (10: after a third of
        a second at 30 Hz the ball may be 2.25 times as wide or as narrow, after a second 32
        times).
    """

    def __init__(self, hue: tuple[float, float] = (6.0, 44.0), min_saturation: float = 0.47,
                 min_value: float = 0.314, min_area: int = 12, min_compactness: float = 0.7,
                 size_ratio: float = 1.5, memory: int = 45, size_relax: float = 10.0) -> None:
        self.ranges = hsv_ranges(hue, min_saturation, min_value)
        self.min_area, self.min_compactness = min_area, min_compactness
        self.size_ratio, self.memory, self.size_relax = size_ratio, memory, size_relax
        self.track: Detection | None = None  # the last ball found, kept `memory` frames
        self.misses = 0  # frames since it was found

    def reset(self) -> None:
        """Forget the track: the next frame is searched afresh."""
        self.track, self.misses = None, 0

    def _candidates(self, image: NDArray[np.uint8], x0: int, y0: int) -> list[Detection]:
        """The blobs of the ball's colour in an image (window at x0, y0) that look like a ball."""
        mask = colour_mask(image, self.ranges)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        found = []
        for j in range(1, n):
            x, y, w, h, area = (int(v) for v in stats[j, :5])
            if area < self.min_area:
                continue
            blob = (labels[y:y + h, x:x + w] == j).astype(np.uint8)
            points = cv2.findNonZero(blob)
            _, radius = cv2.minEnclosingCircle(points)
            if area < self.min_compactness * np.pi * (radius + 0.5) ** 2:
                continue
            m = cv2.moments(blob, binaryImage=True)
            a = 2.0 * np.sqrt(m["mu20"] / m["m00"])  # semi-axes of the equal-moment ellipse
            b = 2.0 * np.sqrt(m["mu02"] / m["m00"])
            fill = float(m["m00"] / (np.pi * a * b)) if a * b > 0 else 0.0
            found.append(Detection(m["m10"] / m["m00"] + x + x0, m["m01"] / m["m00"] + y + y0,
                                   2.0 * a, (x + x0, y + y0, w, h), min(1.0, fill)))
        return found

    def _choose(self, candidates: list[Detection]) -> Detection | None:
        track = self.track
        if track is None:
            return max(candidates, key=lambda d: d.box[2] * d.box[3], default=None)
        reach = (2.0 + self.misses / 5.0) * track.width
        widest = self.size_ratio ** (1.0 + self.misses / self.size_relax)
        best, best_cost = None, np.inf
        for d in candidates:
            ratio = d.width / track.width
            distance = float(np.hypot(d.u - track.u, d.v - track.v))
            if not (1.0 / widest <= ratio <= widest and distance <= reach):
                continue
            cost = distance / track.width + abs(np.log(ratio))
            if cost < best_cost:
                best, best_cost = d, cost
        return best

    def detect(self, image: NDArray[np.uint8]) -> Detection | None:
        """The ball in a BGR frame, or None."""
        # The local window around the ball found in the previous frame.
        window = _window(self.track if self.misses == 0 else None, image.shape)
        found = None
        if window is not None:
            x0, y0, x1, y1 = window
            found = self._choose(self._candidates(image[y0:y1, x0:x1], x0, y0))
        if found is None:
            found = self._choose(self._candidates(image, 0, 0))
        if found is not None:
            self.track, self.misses = found, 0
        elif self.track is not None:
            self.misses += 1
            if self.misses > self.memory:
                self.track, self.misses = None, 0
        return found


def hsv_ranges(hue: tuple[float, float], min_saturation: float, min_value: float
               ) -> list[tuple[NDArray[np.uint8], NDArray[np.uint8]]]:
    """OpenCV's inRange bounds (H 0-179, S and V 0-255) of a colour given in degrees and
    fractions: one range, or two where the hue wraps through red.

    Parameters
    ----------
    hue : tuple of 2 float
        [lo, hi] in degrees; lo > hi wraps.
    min_saturation, min_value : float
        In [0, 1].

    Returns
    -------
    list of (lower, upper)
    """
    lo, hi = (min(179, round(h / 2.0)) for h in hue)
    s, v = round(255 * min_saturation), round(255 * min_value)
    spans = [(lo, hi)] if hue[0] <= hue[1] else [(lo, 179), (0, hi)]
    return [(np.array([a, s, v], np.uint8), np.array([b, 255, 255], np.uint8)) for a, b in spans]


def colour_mask(image: NDArray[np.uint8], ranges: list[tuple[NDArray[np.uint8],
                                                            NDArray[np.uint8]]]
                ) -> NDArray[np.uint8]:
    """The pixels of a BGR image within any of `hsv_ranges`' bounds (255), else 0.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3), uint8
    ranges : list
        From `hsv_ranges`.

    Returns
    -------
    ndarray, shape (h, w), uint8
    """
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, *ranges[0])
    for lower, upper in ranges[1:]:
        mask = cv2.bitwise_or(mask, cv2.inRange(hsv, lower, upper))
    return np.asarray(mask, dtype=np.uint8)


class MarkerDetector:
    """An ArUco marker of a given id (dictionary 4x4_50); d_x from its vertical sides.

    The centre is the intersection of the diagonals (the projection of the marker's centre);
    the width is the harmonic mean of the two vertical sides' lengths times f_x / f_y: a vertical
    side keeps its length when the marker turns about the vertical, so d_x stays f_x W / z_c
    while the marker foreshortens.

    Parameters
    ----------
    marker_id : int
        The id to track.
    fx_over_fy : float
        f_x / f_y of the camera.
    """

    def __init__(self, marker_id: int = 7, fx_over_fy: float = 1.0) -> None:
        dictionary = cv2.aruco.getPredefinedDictionary(ARUCO_DICTIONARY)
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self.detector = cv2.aruco.ArucoDetector(dictionary, parameters)
        self.marker_id = marker_id
        self.ratio = fx_over_fy
        self.last: Detection | None = None

    def _search(self, gray: NDArray[np.uint8], x0: int, y0: int) -> Detection | None:
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None:
            return None
        for quad, marker in zip(corners, ids.ravel(), strict=True):
            if int(marker) != self.marker_id:
                continue
            p = quad.reshape(4, 2).astype(float) + np.array([x0, y0])  # TL, TR, BR, BL
            # Diagonals p0-p2 and p1-p3 meet at the projected centre.
            d1, d2 = p[2] - p[0], p[3] - p[1]
            denom = d1[0] * d2[1] - d1[1] * d2[0]
            if abs(denom) < 1e-9:
                return None
            s = ((p[1][0] - p[0][0]) * d2[1] - (p[1][1] - p[0][1]) * d2[0]) / denom
            centre = p[0] + s * d1
            # The harmonic mean of the two sides, f_y W 2 / (z_1 + z_2), is exact for the
            # centre's depth when the marker turns (the plain mean is not).
            left, right = np.linalg.norm(p[3] - p[0]), np.linalg.norm(p[2] - p[1])
            side = 2.0 * left * right / (left + right)
            x, y = p.min(axis=0)
            w, h = p.max(axis=0) - p.min(axis=0)
            return Detection(float(centre[0]), float(centre[1]), float(side * self.ratio),
                             (float(x), float(y), float(w), float(h)), 1.0)
        return None

    def reset(self) -> None:
        """Forget the last detection: the next frame is searched afresh."""
        self.last = None

    def detect(self, image: NDArray[np.uint8]) -> Detection | None:
        """The marker in a BGR frame, or None."""
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        window = _window(self.last, gray.shape)
        found = None
        if window is not None:
            x0, y0, x1, y1 = window
            found = self._search(np.ascontiguousarray(gray[y0:y1, x0:x1]), x0, y0)
        if found is None:
            found = self._search(gray, 0, 0)
        self.last = found
        return found


class FaceDetector:
    """OpenCV's Haar frontal-face cascade for the face, its eye cascade for its size and centre.

    The face cascade's box is a coarse measure: its scale comes in steps of 8 %, and the box
    wanders over the face (5.9 % RMS scatter of the width on the rendered test). Within the
    box, scaled to a face `EYE_NORM_PX` wide, the eye cascade finds the two eyes; the distance
    between their centres and their midpoint give the face's width and centre, by ratios that
    the detector calibrates once on the face texture. Without two plausible eyes (a small or
    turned face) the face box's own calibration is used.

    A face that looks at the camera from off its axis appears wider than f_x W / z_c by
    sec(alpha), alpha the ray's angle; with the camera's f_x and c_x the width is brought back
    to eq. 2's d_x by cos(alpha).

    Parameters
    ----------
    min_size : int
        Smallest face searched in a full-frame search [px].
    fx, cx : float, optional
        The camera's focal length and principal point [px], for the off-axis correction.
    """

    def __init__(self, min_size: int = 20, fx: float | None = None,
                 cx: float | None = None) -> None:
        data = str(cv2.data.haarcascades)  # type: ignore[attr-defined]
        self.cascade = cv2.CascadeClassifier(data + "haarcascade_frontalface_default.xml")
        self.eyes = cv2.CascadeClassifier(data + "haarcascade_eye.xml")
        if self.cascade.empty() or self.eyes.empty():
            raise RuntimeError(f"face detector: cannot load the cascades in {data!r}")
        self.min_size = min_size
        self.fx, self.cx = fx, cx
        self.last: Detection | None = None
        self.width_ratio, self.offset = 1.0, (0.0, 0.0)
        self.eye_ratio, self.eye_offset = 0.0, (0.0, 0.0)
        self._calibrate()

    def reset(self) -> None:
        """Forget the last detection: the next frame is searched afresh."""
        self.last = None

    def _calibrate(self) -> None:
        # Over the sizes the loop sees: the cascade's box is not the same fraction of the face
        # at every scale, so take the median over several.
        ratios, offsets, eye_ratios, eye_offsets = [], [], [], []
        for side in (48, 64, 80, 112, 160, 200):
            canvas = np.full((side * 3, side * 3, 3), 127, np.uint8)
            canvas[side:2 * side, side:2 * side] = face_texture(side)
            gray = cv2.cvtColor(canvas, cv2.COLOR_BGR2GRAY)
            boxes = self._boxes(gray, 20, 0)
            if len(boxes) == 0:
                continue
            x, y, w, h = boxes[0]
            ratios.append(w / side)
            offsets.append(((x + w / 2 - 1.5 * side) / side, (y + h / 2 - 1.5 * side) / side))
            eyes = self._eye_pair(gray, boxes[0])
            if eyes is not None:
                eye_ratios.append(float(np.linalg.norm(eyes[1] - eyes[0])) / side)
                middle = eyes.mean(axis=0)
                eye_offsets.append(((1.5 * side - middle[0]) / side,
                                    (1.5 * side - middle[1]) / side))
        if not ratios:
            raise RuntimeError("face detector: the cascade finds no face in the face texture")
        self.width_ratio = float(np.median(ratios))
        self.offset = (float(np.median([o[0] for o in offsets])),
                       float(np.median([o[1] for o in offsets])))
        if eye_ratios:
            self.eye_ratio = float(np.median(eye_ratios))
            self.eye_offset = (float(np.median([o[0] for o in eye_offsets])),
                               float(np.median([o[1] for o in eye_offsets])))

    def _boxes(self, gray: NDArray[np.uint8], min_size: int, max_size: int
               ) -> NDArray[np.float64]:
        found, counts = self.cascade.detectMultiScale2(
            gray, scaleFactor=1.08, minNeighbors=3, minSize=(min_size, min_size),
            maxSize=(max_size, max_size) if max_size else (0, 0))
        if len(found) == 0:
            return np.zeros((0, 4))
        order = np.argsort(-np.asarray(counts).ravel())
        return np.asarray(found, float)[order]

    def _eye_pair(self, gray: NDArray[np.uint8], box: NDArray[np.float64]
                  ) -> NDArray[np.float64] | None:
        """The centres of the left and right eyes in a face box [px], or None."""
        x, y, w, h = (float(v) for v in box)
        scale = EYE_NORM_PX / w
        x0, y0 = int(max(0.0, x - 0.1 * w)), int(max(0.0, y))
        x1, y1 = int(min(gray.shape[1], x + 1.1 * w)), int(min(gray.shape[0], y + 0.6 * h))
        if x1 - x0 < 8 or y1 - y0 < 8:
            return None
        roi = cv2.resize(gray[y0:y1, x0:x1], None, fx=scale, fy=scale,
                         interpolation=cv2.INTER_CUBIC)
        least, most = (int(f * EYE_NORM_PX) for f in EYE_SIZES)
        found, counts = self.eyes.detectMultiScale2(roi, scaleFactor=EYE_SCALE_STEP,
                                                    minNeighbors=4,
                                                    minSize=(least, least),
                                                    maxSize=(most, most))
        if len(found) < 2:
            return None
        boxes, votes = np.asarray(found, float), np.asarray(counts).ravel()
        centres = boxes[:, :2] + boxes[:, 2:] / 2
        middle = (x - x0 + 0.5 * w) * scale
        left, right = centres[:, 0] < middle, centres[:, 0] >= middle
        if not (left.any() and right.any()):
            return None
        pick = [np.flatnonzero(side)[np.argmax(votes[side])] for side in (left, right)]
        return np.asarray(centres[pick] / scale + np.array([x0, y0]), dtype=np.float64)

    def box_measure(self, box: tuple[float, float, float, float]) -> Detection:
        """The face box's own measure: its centre and width through the face box's calibration
        alone, without the eyes and without the off-axis correction.

        Parameters
        ----------
        box : tuple of 4 float
            The cascade's face box (x, y, w, h) in the frame [px].

        Returns
        -------
        Detection
            The coarser measure `detect` refines with the eyes.
        """
        x, y, w, h = box
        width = w / self.width_ratio
        return Detection(float(x + w / 2 - self.offset[0] * width),
                         float(y + h / 2 - self.offset[1] * width), float(width),
                         (x, y, w, h), 1.0)

    def _search(self, gray: NDArray[np.uint8], x0: int, y0: int, min_size: int,
                max_size: int) -> Detection | None:
        boxes = self._boxes(gray, min_size, max_size)
        if len(boxes) == 0:
            return None
        x, y, w, h = boxes[0]
        coarse = self.box_measure((x0 + x, y0 + y, w, h))
        u, v, width = coarse.u, coarse.v, coarse.width
        eyes = self._eye_pair(gray, boxes[0]) if self.eye_ratio > 0 else None
        if eyes is not None:
            by_eyes = float(np.linalg.norm(eyes[1] - eyes[0])) / self.eye_ratio
            if 0.8 <= by_eyes / width <= 1.25:  # two eyes where a face's eyes would be
                width = by_eyes
                middle = eyes.mean(axis=0)
                u = x0 + middle[0] + self.eye_offset[0] * width
                v = y0 + middle[1] + self.eye_offset[1] * width
        if self.fx is not None and self.cx is not None:
            width *= float(np.cos(np.arctan((u - self.cx) / self.fx)))
        return Detection(float(u), float(v), float(width), coarse.box, 1.0)

    def detect(self, image: NDArray[np.uint8]) -> Detection | None:
        """The face in a BGR frame, or None."""
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        window = _window(self.last, gray.shape)
        found = None
        if window is not None and self.last is not None:
            x0, y0, x1, y1 = window
            w = self.last.box[2]
            found = self._search(np.ascontiguousarray(gray[y0:y1, x0:x1]), x0, y0,
                                 max(12, int(0.7 * w)), int(1.5 * w) + 2)
        if found is None:
            found = self._search(gray, 0, 0, self.min_size, 0)
        self.last = found
        return found


def blob_detector(camera: Camera | None, vision: Vision) -> BlobDetector:
    """The 'blob' detector of `tiltrack.detectors.DETECTORS`: the ball's colour from `vision`.

    Parameters
    ----------
    camera : Camera or None
        Unused (the ball's moments need no intrinsics).
    vision : Vision
        Its hue range and least saturation and value.

    Returns
    -------
    BlobDetector
    """
    return BlobDetector(vision.hue, vision.min_saturation, vision.min_value)


def marker_detector(camera: Camera | None, vision: Vision) -> MarkerDetector:
    """The 'aruco' detector of `tiltrack.detectors.DETECTORS`.

    Parameters
    ----------
    camera : Camera or None
        Its f_x / f_y scales the marker's vertical sides to d_x (1 without a camera).
    vision : Vision
        The marker's id.

    Returns
    -------
    MarkerDetector
    """
    return MarkerDetector(vision.marker_id, 1.0 if camera is None else camera.fx / camera.fy)


def face_detector(camera: Camera | None, vision: Vision) -> FaceDetector:
    """The 'face' detector of `tiltrack.detectors.DETECTORS`.

    Parameters
    ----------
    camera : Camera or None
        Its f_x and c_x give the off-axis correction of the width (none without a camera).
    vision : Vision
        Unused.

    Returns
    -------
    FaceDetector
    """
    return FaceDetector() if camera is None else FaceDetector(fx=camera.fx, cx=camera.cx)


def make_detector(kind: str, camera: Camera | None = None, vision: Vision | None = None) -> Any:
    """A fresh detector of a registered kind (`tiltrack.detectors.DETECTORS`), set up for a
    camera and a scenario's `[vision]` section.

    Parameters
    ----------
    kind : str
        A registered detector's name: 'blob', 'aruco', 'face', or one registered since.
    camera : Camera, optional
        Its f_x / f_y (the marker's d_x), f_x and c_x (the face's off-axis correction).
    vision : Vision, optional
        The ball's colour ('blob') and the marker's id ('aruco'); the defaults without it.

    Returns
    -------
    object
        The detector: its ``detect(frame)`` gives a `Detection` or None.

    Raises
    ------
    ValueError
        For a name that is not registered.
    """
    if kind not in DETECTORS:
        raise ValueError(f"detector: must be one of {', '.join(DETECTORS)} (got {kind!r})")
    return entry_point(DETECTORS[kind].build)(camera, Vision() if vision is None else vision)
