"""A sink that writes the camera's view with an overlay: the detected box, the desired box, the
image errors, the mode, and a top-down inset of both robots. MP4 or lossless AVI (OpenCV) and
GIF (Pillow).

Frames are written as they come (nothing is kept but the GIF's few downscaled frames) into
temporary files beside the outputs, which are moved into place by `close` only when complete.
"""

import os
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.control.modes import MODE_NAMES
from tiltrack.params import Scenario
from tiltrack.vision.camera import FrameInfo

__all__ = ["VideoSink"]

_GREEN, _BLUE, _RED, _WHITE = (60, 200, 60), (255, 120, 0), (40, 40, 230), (255, 255, 255)
_INSET = 150  # [px]: the top-down inset's size
_GIF_STEP = 4  # every fourth frame in the GIF, at a quarter of the frame rate
_GIF_WIDTH = 320  # [px]: a wider view is halved for the GIF, and its overlay drawn at that size
_GIF_COLOURS = 255  # one adaptive palette for all frames (one entry is left for Pillow)


class VideoSink:
    """Writes the annotated camera view of a run.

    Parameters
    ----------
    scenario : Scenario
        Camera, set point and control rate.
    video : str or Path, optional
        MP4 file to write.
    gif : str or Path, optional
        GIF file to write (the first `gif_seconds`, at half size).
    gif_seconds : float
        Length of the GIF [s].
    raw : bool
        Write the camera's frames as they are, without the overlay. An `.avi` file is then
        lossless (FFV1), so `tiltrack live` can replay exactly what the simulator saw.
    """

    def __init__(self, scenario: Scenario, video: str | Path | None = None,
                 gif: str | Path | None = None, gif_seconds: float = 12.0,
                 raw: bool = False) -> None:
        cam, ctl = scenario.camera, scenario.controller
        self.size = (cam.image_width, cam.image_height)
        self.cx, self.cy, self.fx, self.fy = cam.cx, cam.cy, cam.fx, cam.fy
        self.desired = ctl.desired
        self.rate = scenario.simulation.control_rate
        self.video = None if video is None else Path(video)
        self.gif = None if gif is None else Path(gif)
        self.gif_frames: list[NDArray[np.uint8]] = []
        self.gif_last = round(gif_seconds * self.rate)
        self.trail: list[tuple[float, float, float, float]] = []
        self.writer = None
        self.frames = 0
        self.raw = raw
        if self.video is not None:
            suffix = self.video.suffix.lower()
            codec = "FFV1" if suffix == ".avi" else "mp4v"
            self._video_tmp = self.video.with_name(f".{self.video.name}.tmp{suffix}")
            self.writer = cv2.VideoWriter(str(self._video_tmp), cv2.VideoWriter.fourcc(*codec),
                                          self.rate, self.size)
            if not self.writer.isOpened():
                raise OSError(f"video: cannot write {str(self.video)!r}")

    def annotate(self, info: FrameInfo, zoom: float = 1.0) -> NDArray[np.uint8]:
        """The frame with the overlay drawn on a copy.

        Parameters
        ----------
        info : FrameInfo
            A frame, its detection and the state.
        zoom : float
            Scale of the picture (0.5: half size); the overlay is drawn at that size, so its
            text stays sharp.

        Returns
        -------
        ndarray, uint8
        """
        img = info.frame.copy() if zoom == 1.0 else _scaled(info.frame, zoom)

        def px(*values: float) -> tuple[int, ...]:
            return tuple(round(v * zoom) for v in values)

        xd, yd, dd = self.desired
        hd = dd * self.fy / self.fx
        ud, vd = self.cx + xd, self.cy - yd
        cv2.rectangle(img, px(ud - dd / 2, vd - hd / 2), px(ud + dd / 2, vd + hd / 2), _BLUE, 1,
                      cv2.LINE_AA)
        lines = [f"t {info.t:5.1f} s  {MODE_NAMES[info.mode]}"]
        if info.detection is not None:
            x, y, w, h = info.detection.box
            cv2.rectangle(img, px(x, y), px(x + w, y + h), _GREEN, 2, cv2.LINE_AA)
            u, v = info.detection.u, info.detection.v
            cv2.drawMarker(img, px(u, v), _GREEN, cv2.MARKER_CROSS, 10, 1)
            e = (xd - (u - self.cx), yd - (self.cy - v), dd - info.detection.width)
            lines.append(f"e ({e[0]:+.1f}, {e[1]:+.1f}, {e[2]:+.1f}) px")
        else:
            lines.append("no detection")
        self._inset(img, info)
        # White text on a dark band, at least 0.4 (13 px letters) whatever the picture's size.
        scale = max(0.4, img.shape[1] / 1000)
        height = round(22 * scale / 0.4)
        band = img[:height * len(lines) + 4, :]
        band[:] = (0.3 * band).astype(np.uint8)
        for i, text in enumerate(lines):
            cv2.putText(img, text, (5, height * (i + 1) - 4), cv2.FONT_HERSHEY_SIMPLEX, scale,
                        _WHITE, 1, cv2.LINE_AA)
        return img

    def _inset(self, img: NDArray[np.uint8], info: FrameInfo) -> None:
        """Top-down view (x to the left, z up) of both paths so far (`trail`, kept by
        `__call__`), in the bottom-right corner."""
        if not self.trail:
            return
        pts = np.array(self.trail)
        finite = np.isfinite(pts)
        zs = np.concatenate([pts[:, 0], pts[finite[:, 2], 2]])
        xs = np.concatenate([pts[:, 1], pts[finite[:, 3], 3]])
        span = max(2.0, float(np.ptp(zs)), float(np.ptp(xs))) * 1.15
        zc, xc = 0.5 * (zs.min() + zs.max()), 0.5 * (xs.min() + xs.max())
        s = min(round(_INSET * img.shape[1] / self.size[0]), img.shape[0] // 2,
                img.shape[1] // 2)
        x0, y0 = img.shape[1] - s - 4, img.shape[0] - s - 4
        roi = img[y0:y0 + s, x0:x0 + s]
        roi[:] = (0.35 * roi).astype(np.uint8)

        def to_px(z: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.int32]:
            col = (0.5 - (x - xc) / span) * s  # +x is to the left
            row = (0.5 - (z - zc) / span) * s  # +z is up
            return np.stack([col, row], axis=-1).astype(np.int32)

        robot = to_px(pts[:, 0], pts[:, 1])
        cv2.polylines(roi, [robot.reshape(-1, 1, 2)], False, _BLUE, 1, cv2.LINE_AA)
        cv2.circle(roi, tuple(int(v) for v in robot[-1]), 3, _BLUE, -1)
        if np.any(finite[:, 2]):
            target = to_px(pts[finite[:, 2], 2], pts[finite[:, 3], 3])
            cv2.polylines(roi, [target.reshape(-1, 1, 2)], False, _RED, 1, cv2.LINE_AA)
            cv2.circle(roi, tuple(int(v) for v in target[-1]), 3, _RED, -1)

    def __call__(self, info: FrameInfo) -> None:
        """Annotate and write one frame."""
        target = (np.nan, np.nan) if info.target is None else (info.target[2], info.target[0])
        self.trail.append((float(info.robot[0]), float(info.robot[1]), float(target[0]), float(target[1])))
        img = info.frame if self.raw else self.annotate(info)
        self.frames += 1
        if self.writer is not None:
            self.writer.write(img)
        if self.gif is not None and info.k <= self.gif_last and info.k % _GIF_STEP == 0:
            zoom = 1.0 if self.size[0] <= _GIF_WIDTH else 0.5
            if zoom == 1.0:
                small = img
            else:  # the overlay drawn at the GIF's size, so that its text stays readable
                small = _scaled(info.frame, zoom) if self.raw else self.annotate(info, zoom)
            self.gif_frames.append(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))

    def close(self) -> list[Path]:
        """Finish the files and move them into place; returns those written."""
        written = []
        if self.writer is not None and self.video is not None:
            self.writer.release()
            os.replace(self._video_tmp, self.video)
            written.append(self.video)
        if self.gif is not None and self.gif_frames:
            from PIL import Image

            tmp = self.gif.with_name(f".{self.gif.name}.tmp.gif")
            # One palette fitted to every frame (a tile of them all), each frame mapped to it
            # without dithering: the colours are the video's, and the text stays crisp.
            palette = Image.fromarray(np.concatenate(self.gif_frames, axis=0)).quantize(
                _GIF_COLOURS, method=Image.Quantize.MEDIANCUT)
            images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
                      for f in self.gif_frames]
            images[0].save(tmp, save_all=True, append_images=images[1:], loop=0,
                           duration=round(1000 * _GIF_STEP / self.rate), optimize=True)
            os.replace(tmp, self.gif)
            written.append(self.gif)
        return written


def _scaled(frame: NDArray[np.uint8], zoom: float) -> NDArray[np.uint8]:
    """The frame resized by `zoom` (area averaging)."""
    size = (round(frame.shape[1] * zoom), round(frame.shape[0] * zoom))
    return np.asarray(cv2.resize(frame, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
