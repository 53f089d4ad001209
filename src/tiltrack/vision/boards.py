"""Calibration boards: their geometry, their printable images, and views of them rendered by a
camera with known intrinsics and lens distortion (OpenCV's model: k1, k2, p1, p2, k3).

A view is drawn backwards: each pixel of the distorted image is undistorted (fixed-point
iteration of the distortion model), cast as a ray, met with the board's plane and given the
colour of the board's image there. The camera that drew it is known exactly, which is what a
calibration is checked against (tests/vision/test_calibrate.py).
"""

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.params import ParameterError

__all__ = ["CHARUCO_DICTIONARY", "Board", "board_image", "distort_normalized", "parse_board",
           "render_board_view", "undistort_normalized"]

CHARUCO_DICTIONARY = cv2.aruco.DICT_5X5_100
_PX_PER_SQUARE = 64  # the board image's resolution
_MARGIN_SQUARES = 0.5  # white border around the board, in squares


@dataclass(frozen=True)
class Board:
    """A calibration board.

    Attributes
    ----------
    cols, rows : int
        Chessboard: its inner corners across and down (OpenCV's pattern size). ChArUco: its
        squares.
    square : float
        A square's side [m].
    charuco : bool
        A ChArUco board (dictionary `CHARUCO_DICTIONARY`, markers 0.7 of a square).
    """

    cols: int
    rows: int
    square: float
    charuco: bool = False

    @property
    def squares(self) -> tuple[int, int]:
        """Squares across and down."""
        return (self.cols, self.rows) if self.charuco else (self.cols + 1, self.rows + 1)

    def charuco_board(self) -> cv2.aruco.CharucoBoard:
        """OpenCV's board object (ChArUco only)."""
        return cv2.aruco.CharucoBoard(self.squares, self.square, 0.7 * self.square,
                                      cv2.aruco.getPredefinedDictionary(CHARUCO_DICTIONARY))


def parse_board(text: str, square: float, charuco: bool = False) -> Board:
    """A board from 'COLSxROWS' and a square's side.

    Parameters
    ----------
    text : str
        'COLSxROWS' (inner corners of a chessboard, squares of a ChArUco board).
    square : float
        [m], in (0, 1].
    charuco : bool

    Returns
    -------
    Board

    Raises
    ------
    ParameterError
        A bad size or square.
    """
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ParameterError(f"--board: must be COLSxROWS, such as 9x6 (got {text!r})") from None
    least = 3 if charuco else 2
    if not (least <= cols <= 64 and least <= rows <= 64):
        raise ParameterError(f"--board: each count must be in [{least}, 64] (got {text!r})")
    if not (np.isfinite(square) and 0.0 < square <= 1.0):
        raise ParameterError(f"--square: must be in (0, 1] m (got {square})")
    return Board(cols, rows, square, charuco)


def board_image(board: Board) -> NDArray[np.uint8]:
    """The board's image (grey, with a white margin of half a square), `_PX_PER_SQUARE` per
    square: the top-left square black, as OpenCV's pattern generators draw it."""
    sx, sy = board.squares
    margin = round(_MARGIN_SQUARES * _PX_PER_SQUARE)
    if board.charuco:
        image = board.charuco_board().generateImage(
            (sx * _PX_PER_SQUARE + 2 * margin, sy * _PX_PER_SQUARE + 2 * margin),
            marginSize=margin)
        return np.asarray(image, dtype=np.uint8)
    cells = (np.add.outer(np.arange(sy), np.arange(sx)) % 2 == 1).astype(np.uint8) * 255
    image = np.kron(cells, np.ones((_PX_PER_SQUARE, _PX_PER_SQUARE), np.uint8))
    return np.pad(image, margin, constant_values=255)


def distort_normalized(x: NDArray[np.float64], y: NDArray[np.float64],
                       distortion: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                 NDArray[np.float64]]:
    """OpenCV's lens model on normalized coordinates: (k1, k2, p1, p2[, k3]).

    Parameters
    ----------
    x, y : ndarray
        Undistorted normalized coordinates.
    distortion : ndarray, shape (4,) or (5,)

    Returns
    -------
    x_d, y_d : ndarray
    """
    k1, k2, p1, p2 = distortion[:4]
    k3 = distortion[4] if len(distortion) > 4 else 0.0
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


def undistort_normalized(x_d: NDArray[np.float64], y_d: NDArray[np.float64],
                         distortion: NDArray[np.float64], iterations: int = 30
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """`distort_normalized` inverted by fixed-point iteration (moderate distortion).

    Parameters
    ----------
    x_d, y_d : ndarray
        Distorted normalized coordinates.
    distortion : ndarray
    iterations : int

    Returns
    -------
    x, y : ndarray
    """
    x, y = x_d.copy(), y_d.copy()
    for _ in range(iterations):
        fx, fy = distort_normalized(x, y, distortion)
        x, y = x + (x_d - fx), y + (y_d - fy)
    return x, y


def render_board_view(board: Board, camera_matrix: NDArray[np.float64],
                      distortion: NDArray[np.float64], rvec: NDArray[np.float64],
                      tvec: NDArray[np.float64], size: tuple[int, int],
                      background: int = 128) -> NDArray[np.uint8]:
    """The board as a camera with these intrinsics and distortion sees it (BGR).

    Parameters
    ----------
    board : Board
    camera_matrix : ndarray, shape (3, 3)
    distortion : ndarray, shape (5,)
    rvec, tvec : ndarray, shape (3,)
        The board's pose in the camera frame (OpenCV's: X_c = R X_b + t, the board in its
        z = 0 plane, its first inner corner at the origin).
    size : tuple of int
        (width, height) [px].
    background : int
        The grey behind the board.

    Returns
    -------
    ndarray, shape (height, width, 3), uint8
    """
    width, height = size
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    fx, fy, cx, cy = (camera_matrix[0, 0], camera_matrix[1, 1], camera_matrix[0, 2],
                      camera_matrix[1, 2])
    x, y = undistort_normalized((u - cx) / fx, (v - cy) / fy, np.asarray(distortion, float))
    rotation, _ = cv2.Rodrigues(np.asarray(rvec, float))
    t = np.asarray(tvec, float).ravel()
    normal = rotation[:, 2]
    ray = np.stack([x, y, np.ones_like(x)], axis=-1)
    scale = (normal @ t) / (ray @ normal)
    board_xyz = (ray * scale[..., None] - t) @ rotation  # R^T (X_c - t), row-wise
    image = board_image(board)
    origin = _MARGIN_SQUARES + (0.0 if board.charuco else 1.0)  # the origin, in squares
    map_x = ((board_xyz[..., 0] / board.square + origin) * _PX_PER_SQUARE - 0.5)
    map_y = ((board_xyz[..., 1] / board.square + origin) * _PX_PER_SQUARE - 0.5)
    behind = scale <= 0
    map_x[behind], map_y[behind] = -1e6, -1e6
    grey = cv2.remap(image, map_x.astype(np.float32), map_y.astype(np.float32),
                     cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=background)
    return np.asarray(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
