"""Synthetic camera frames of the simulated scene: numpy and OpenCV drawing, no 3-D engine.

The target is drawn where the pinhole camera of eq. 2 sees it: a coloured ball of diameter W
(an ellipse of axes f_x W / z_c and f_y W / z_c, so its width is the paper's d_x = k_x W); a
square ArUco marker of side W on a plane perpendicular to the target robot's heading, so that it
foreshortens as the target turns (printed on both faces, with a white quiet zone); or a face
(the astronaut image that scikit-image ships) of width W on a plane that turns toward the
camera, as a person looks at the robot. Behind it: a textured, cluttered
panorama that pans with the heading and the tilt, a brightness that drifts, and sensor noise.
Everything random comes from the scene's seed; frame k is a pure function of the state and k.
"""

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.model.projection import MIN_DEPTH, camera_coordinates

__all__ = [
    "BALL_BGR",
    "CLUTTER_HUES",
    "MARKER_MARGIN",
    "TARGET_KINDS",
    "Scene",
    "face_texture",
    "make_scene",
    "marker_texture",
    "project_points",
    "render_frame",
]

TARGET_KINDS = ("ball", "marker", "face")
BALL_BGR = (20, 110, 235)  # a saturated orange: hue about 12 in OpenCV's 0-180 scale
CLUTTER_HUES = (80.0, 330.0)  # [degrees]: the background's clutter, away from the orange ball
ARUCO_DICTIONARY = cv2.aruco.DICT_4X4_50
MARKER_MARGIN = 1 / 6  # quiet zone on each side, as a fraction of the marker's side
_NOISE_BANK = 8  # precomputed noise frames, cycled: drawing fresh noise would cost ~10 ms
_SUB = 4  # fixed-point bits for sub-pixel drawing
_AA_GROWTH = 0.75  # [px]: how far OpenCV's anti-aliased fill reaches beyond an ellipse's axes
# The astronaut's face in scikit-image's 512 x 512 image (rows, columns), a square around it.
_FACE_ROWS, _FACE_COLS = (40, 180), (160, 300)


@dataclass(frozen=True)
class Scene:
    """What a frame is drawn from, prepared once (see `make_scene`).

    Attributes
    ----------
    kind : str
        'ball', 'marker' or 'face'.
    width, height : int
        Image size [px].
    background : ndarray, shape (2 height, 4 width, 3), uint8
        The panorama; the camera sees a window of it that moves with heading and tilt.
    texture : ndarray or None
        The marker or face image (BGR, square), None for the ball.
    noise_up, noise_down : ndarray, shape (bank, height, width, 3), uint8
        Positive and negative parts of the sensor noise bank.
    brightness : float
        Relative amplitude of the brightness drift.
    brightness_period : float
        Its period [s].
    ball_bgr : tuple of 3 int
        The ball's colour (BGR).
    """

    kind: str
    width: int
    height: int
    background: NDArray[np.uint8]
    texture: NDArray[np.uint8] | None
    noise_up: NDArray[np.uint8]
    noise_down: NDArray[np.uint8]
    brightness: float
    brightness_period: float
    ball_bgr: tuple[int, int, int] = BALL_BGR


def marker_texture(marker_id: int, side_px: int = 192) -> NDArray[np.uint8]:
    """An ArUco marker (4x4, dictionary 50) of `side_px` with a white quiet zone, as BGR.

    The quiet zone is one cell (a sixth of the marker) wide on each side, as on a printed
    marker; it keeps dark clutter from merging with the marker's black border.

    Parameters
    ----------
    marker_id : int
        The marker's id, in [0, 50).
    side_px : int
        Size of the marker itself (its black border included) [px].

    Returns
    -------
    ndarray, shape (side_px * 4 / 3, side_px * 4 / 3, 3), uint8
    """
    dictionary = cv2.aruco.getPredefinedDictionary(ARUCO_DICTIONARY)
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, side_px, borderBits=1)
    margin = round(side_px * MARKER_MARGIN)
    padded = cv2.copyMakeBorder(marker, margin, margin, margin, margin, cv2.BORDER_CONSTANT,
                                value=255)
    return np.asarray(cv2.cvtColor(padded, cv2.COLOR_GRAY2BGR), dtype=np.uint8)


def face_texture(side_px: int = 200) -> NDArray[np.uint8]:
    """The astronaut's face from scikit-image's sample image, square, as BGR.

    Parameters
    ----------
    side_px : int
        Texture size [px].

    Returns
    -------
    ndarray, shape (side_px, side_px, 3), uint8
    """
    from skimage import data

    rgb = data.astronaut()[_FACE_ROWS[0]:_FACE_ROWS[1], _FACE_COLS[0]:_FACE_COLS[1]]
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    return np.asarray(cv2.resize(bgr, (side_px, side_px), interpolation=cv2.INTER_AREA),
                      dtype=np.uint8)


def _panorama(width: int, height: int, clutter: int, rng: np.random.Generator,
              hues: tuple[float, float] = CLUTTER_HUES) -> NDArray[np.uint8]:
    """Smooth texture plus clutter, its hues drawn in `hues` [degrees] (by default away from
    the ball's: greens to violets)."""
    big_w, big_h = 4 * width, 2 * height
    coarse = rng.uniform(60, 190, (big_h // 16 + 2, big_w // 16 + 2, 3)).astype(np.float32)
    pano = cv2.resize(coarse, (big_w, big_h), interpolation=cv2.INTER_CUBIC)
    fine = rng.normal(0.0, 12.0, (big_h, big_w, 1)).astype(np.float32)
    pano = np.clip(pano * 0.6 + 40 + cv2.GaussianBlur(fine, (0, 0), 1.5)[..., None], 0, 255)
    # Desaturate the texture so that only clutter and the target carry strong colour.
    gray = pano.mean(axis=2, keepdims=True)
    pano = (0.35 * pano + 0.65 * gray).astype(np.uint8)
    for _ in range(clutter * 4):  # clutter per image-sized window, four windows
        hue = int(rng.uniform(hues[0], hues[1]) % 360.0 / 2.0)  # OpenCV's 0-179
        hsv = np.array([[[hue, int(rng.uniform(60, 220)), int(rng.uniform(50, 230))]]], np.uint8)
        colour = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
        c = tuple(int(v) for v in colour[0, 0])
        x, y = int(rng.uniform(0, big_w)), int(rng.uniform(0, big_h))
        size = int(rng.uniform(8, height / 4))
        if rng.random() < 0.5:
            cv2.rectangle(pano, (x, y), (x + size, y + int(size * rng.uniform(0.3, 2))), c, -1)
        else:
            cv2.circle(pano, (x, y), size // 2, c, -1, cv2.LINE_AA)
    return np.asarray(pano, dtype=np.uint8)


def make_scene(kind: str, width: int, height: int, seed: int, marker_id: int = 7,
               clutter: int = 12, noise_std: float = 2.0, brightness: float = 0.1,
               brightness_period: float = 10.0,
               ball_bgr: tuple[int, int, int] = BALL_BGR,
               clutter_hues: tuple[float, float] = CLUTTER_HUES) -> Scene:
    """Prepare the background, the target's texture and the noise bank of a scene.

    Parameters
    ----------
    kind : str
        'ball', 'marker' or 'face'.
    width, height : int
        Image size [px].
    seed : int
        Seed of the panorama, the clutter and the noise.
    marker_id : int
        ArUco id ('marker').
    clutter : int
        Clutter shapes per image-sized window.
    noise_std : float
        Sensor noise standard deviation [grey levels].
    brightness : float
        Relative amplitude of the brightness drift.
    brightness_period : float
        Its period [s].
    ball_bgr : tuple of 3 int
        The ball's colour (BGR; the default is the orange of `tiltrack.params.Vision`'s hue).
    clutter_hues : tuple of 2 float
        The range of the clutter's hues [degrees]; (0, 360) puts the ball's colour in it too.

    Returns
    -------
    Scene
    """
    if kind not in TARGET_KINDS:
        raise ValueError(f"kind: must be one of {', '.join(TARGET_KINDS)} (got {kind!r})")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4242]))
    texture = {"ball": None, "marker": marker_texture(marker_id), "face": face_texture()}[kind]
    noise = rng.normal(0.0, noise_std, (_NOISE_BANK, height, width, 3))
    up = np.clip(noise, 0, 255).astype(np.uint8)
    down = np.clip(-noise, 0, 255).astype(np.uint8)
    return Scene(kind, width, height, _panorama(width, height, clutter, rng, clutter_hues),
                 texture, up, down,
                 brightness, brightness_period, ball_bgr)


def project_points(points: NDArray[np.float64], robot_z: float, robot_x: float, heading: float,
                   tilt: float, fx: float, fy: float, cx: float, cy: float, dy: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixel coordinates (u, v) and depths z_c of world points (eq. 2 and the pinhole).

    Parameters
    ----------
    points : ndarray, shape (m, 3)
        (x, y, z) in the world frame [m].
    robot_z, robot_x, heading, tilt : float
        The camera's pose (head centre, heading, tilt).
    fx, fy, cx, cy, dy : float
        Camera parameters.

    Returns
    -------
    uv : ndarray, shape (m, 2)
        u = c_x - f_x x_c / z_c, v = c_y - f_y y_c / z_c [px].
    depth : ndarray, shape (m,)
        z_c [m].
    """
    x_c, y_c, z_c = camera_coordinates(robot_z, robot_x, heading, tilt, points[:, 0],
                                       points[:, 1], points[:, 2], dy)
    safe = np.where(z_c > MIN_DEPTH, z_c, 1.0)
    uv = np.stack([cx - fx * x_c / safe, cy - fy * y_c / safe], axis=1)
    return uv, np.asarray(z_c, dtype=np.float64)


def _draw_plane(frame: NDArray[np.uint8], texture: NDArray[np.uint8], corners: NDArray[np.float64]
                ) -> None:
    """Warp `texture` onto the quadrilateral `corners` (top-left, top-right, bottom-right,
    bottom-left, in pixels), touching only its bounding box."""
    h, w = frame.shape[:2]
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return
    side = texture.shape[0] - 1
    src = np.array([[0, 0], [side, 0], [side, side], [0, side]], np.float32)
    dst = np.asarray(corners - [x0, y0], np.float32)
    matrix = cv2.getPerspectiveTransform(src, dst)
    roi = frame[y0:y1, x0:x1]
    cv2.warpPerspective(texture, matrix, (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_TRANSPARENT)


def render_frame(scene: Scene, fx: float, fy: float, cx: float, cy: float, dy: float,
                 robot_z: float, robot_x: float, heading: float, tilt: float,
                 target: NDArray[np.float64], target_heading: float, target_width: float,
                 t: float, frame_index: int, out: NDArray[np.uint8] | None = None
                 ) -> NDArray[np.uint8]:
    """One camera frame (BGR, uint8) of the scene at a state.

    Parameters
    ----------
    scene : Scene
        From `make_scene`.
    fx, fy, cx, cy, dy : float
        The true camera.
    robot_z, robot_x, heading, tilt : float
        The robot's true pose and tilt.
    target : ndarray, shape (3,)
        Target centre (x, y, z) [m].
    target_heading : float
        The target's heading [rad]: the marker's plane is perpendicular to it (the face's
        turns to the camera).
    target_width : float
        W [m].
    t : float
        Time [s] (brightness drift).
    frame_index : int
        Frame number (picks the sensor noise).
    out : ndarray, shape (height, width, 3), uint8, C-contiguous, optional
        Where to write the frame (its last step writes there: no copy); None: a new array.

    Returns
    -------
    ndarray, shape (height, width, 3), uint8
        The frame: `out` when given.
    """
    w, h = scene.width, scene.height
    bg = scene.background
    # The panorama's window pans with the heading and the tilt (a small-angle model).
    u0 = round(-fx * heading) % bg.shape[1]
    v0 = int(np.clip(round(bg.shape[0] / 2 - h / 2 - fy * tilt), 0, bg.shape[0] - h))
    cols = (np.arange(w) + u0) % bg.shape[1]
    frame = np.ascontiguousarray(bg[v0:v0 + h][:, cols] if u0 + w > bg.shape[1]
                                 else bg[v0:v0 + h, u0:u0 + w])
    centre = np.asarray(target, float)[None]
    if scene.kind == "ball":
        uv, depth = project_points(centre, robot_z, robot_x, heading, tilt, fx, fy, cx, cy, dy)
        if depth[0] > MIN_DEPTH:
            # OpenCV fills an anti-aliased ellipse out to about 0.75 px beyond its axes
            # (measured: detected widths came out 1.5 px wide at every size); draw it smaller by
            # that much so the ball's image is d_x = f_x W / z_c wide.
            axes = (max(0.5 * fx * target_width / depth[0] - _AA_GROWTH, 0.5),
                    max(0.5 * fy * target_width / depth[0] - _AA_GROWTH, 0.5))
            if max(axes) < 4 * (w + h):
                scale = 1 << _SUB
                cv2.ellipse(frame, (round(uv[0, 0] * scale), round(uv[0, 1] * scale)),
                            (round(axes[0] * scale), round(axes[1] * scale)), 0, 0, 360,
                            scene.ball_bgr, -1, cv2.LINE_AA, _SUB)
    else:
        assert scene.texture is not None
        camera = np.array([robot_x, 0.0, robot_z])
        facing = target_heading
        if scene.kind == "face":  # a person looks at the robot: the face turns to the camera
            facing = float(np.arctan2(robot_x - centre[0, 0], robot_z - centre[0, 2]))
        forward = np.array([np.sin(facing), 0.0, np.cos(facing)])
        left = np.array([np.cos(facing), 0.0, -np.sin(facing)])
        if np.dot(camera - centre[0], forward) < 0:  # seen from behind: the back face's print
            left = -left
        # The marker's black square is W wide; its quiet zone lies outside.
        half = 0.5 * target_width * ((1 + 2 * MARKER_MARGIN) if scene.kind == "marker" else 1.0)
        up = np.array([0.0, half, 0.0])
        # Facing the plane, the target's left is the camera's right: the texture's right edge.
        quad = np.stack([centre[0] - half * left + up, centre[0] + half * left + up,
                         centre[0] + half * left - up, centre[0] - half * left - up])
        uv, depth = project_points(quad, robot_z, robot_x, heading, tilt, fx, fy, cx, cy, dy)
        if np.all(depth > MIN_DEPTH) and np.all(np.abs(uv) < 8 * (w + h)):
            _draw_plane(frame, scene.texture, uv)
    gain = 1.0 + scene.brightness * np.sin(2.0 * np.pi * t / scene.brightness_period)
    if gain != 1.0:
        frame = cv2.convertScaleAbs(frame, alpha=gain)
    k = (frame_index * 5) % scene.noise_up.shape[0]
    cv2.add(frame, scene.noise_up[k], dst=frame)
    if out is None:
        out = frame
    elif out.shape != frame.shape or out.dtype != np.uint8 or not out.flags.c_contiguous:
        raise ValueError(f"out: must be a C-contiguous uint8 array of shape {frame.shape} "
                         f"(got {out.dtype} {out.shape})")
    cv2.subtract(frame, scene.noise_down[k], dst=out)
    return out
