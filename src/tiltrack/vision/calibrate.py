"""Camera calibration from views of a chessboard or a ChArUco board, with OpenCV's own
functions (findChessboardCorners and cornerSubPix, or the ChArUco detector; calibrateCamera),
written as the OpenCV YAML that `tiltrack live --calibration` reads.

`tiltrack calibrate --source VIDEO|CAMERA|FOLDER --board COLSxROWS --square METRES --out F`.
"""

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from tiltrack.params import ParameterError
from tiltrack.vision.boards import Board

__all__ = ["COVERAGE_GRID", "IMAGE_SUFFIXES", "MIN_VIEWS", "Calibration", "calibrate",
           "coverage", "find_board", "source_frames", "write_calibration"]

MIN_VIEWS = 5  # views of the board needed: fewer leave the intrinsics poorly determined
COVERAGE_GRID = (6, 4)
"""(columns, rows) of the grid over the image whose cells the views' corners must reach: the
distortion is fitted where there are points and extrapolated elsewhere."""
PARAMETERS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
"""The intrinsics as calibrateCameraExtended orders their standard deviations."""
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)


@dataclass(frozen=True)
class Calibration:
    """A camera's intrinsics as calibrateCamera found them.

    Attributes
    ----------
    camera_matrix : ndarray, shape (3, 3)
    distortion : ndarray, shape (5,)
        (k1, k2, p1, p2, k3).
    image_size : tuple of int
        (width, height) [px].
    rms_px : float
        RMS reprojection error [px].
    views : int
        Views with the board found, used.
    frames : int
        Frames looked at.
    per_view_px : tuple of float
        Each view's RMS reprojection error [px].
    std : dict of str to float
        The standard deviations of `PARAMETERS` (px, or none for the distortion's); k3's is 0
        when it was held at 0.
    covered : ndarray of bool, shape (rows, columns) of `COVERAGE_GRID`
        The grid's cells that hold a board corner of some view.
    free_k3 : bool
        k3 was fitted (else held at 0, as ROS's camera_calibration does: with views that do
        not reach the image's edges a free k3 bends the edges wildly).
    """

    camera_matrix: NDArray[np.float64]
    distortion: NDArray[np.float64]
    image_size: tuple[int, int]
    rms_px: float
    views: int
    frames: int
    per_view_px: tuple[float, ...] = ()
    std: dict[str, float] | None = None
    covered: NDArray[np.bool_] | None = None
    free_k3: bool = False

    @property
    def coverage_share(self) -> float:
        """The share of the coverage grid's cells the views reach."""
        return float(np.mean(self.covered)) if self.covered is not None else 0.0

    @property
    def corners_covered(self) -> bool:
        """Each of the image's four corner cells holds a board corner."""
        c = self.covered
        return bool(c is not None and c[0, 0] and c[0, -1] and c[-1, 0] and c[-1, -1])


def source_frames(source: str, max_frames: int = 2000) -> Iterator[NDArray[np.uint8]]:
    """The frames of a folder of images (sorted by name), a video file or a camera index.

    Parameters
    ----------
    source : str
    max_frames : int
        At most this many (a camera has no end).

    Yields
    ------
    ndarray
        BGR frames.

    Raises
    ------
    ParameterError
        A source that cannot be read, or a folder without images.
    """
    path = Path(source)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise ParameterError(f"--source: {source!r} holds no images "
                                 f"({', '.join(IMAGE_SUFFIXES)})")
        for file in files[:max_frames]:
            image = cv2.imread(str(file), cv2.IMREAD_COLOR)
            if image is None:
                raise ParameterError(f"--source: {str(file)!r} is not a readable image")
            yield np.asarray(image, dtype=np.uint8)
        return
    from tiltrack.vision.live import open_source

    capture = open_source(source)
    try:
        for _ in range(max_frames):
            ok, image = capture.read()
            if not ok:
                return
            yield np.asarray(image, dtype=np.uint8)
    finally:
        capture.release()


def find_board(image: NDArray[np.uint8], board: Board
               ) -> tuple[NDArray[np.float32], NDArray[np.float32]] | None:
    """The board's corners in one view: (object points [m], image points [px]), or None.

    Parameters
    ----------
    image : ndarray
        BGR.
    board : Board

    Returns
    -------
    tuple of ndarray, or None
        Shapes (n, 1, 3) and (n, 1, 2).
    """
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if board.charuco:
        charuco = board.charuco_board()
        corners, ids, _, _ = cv2.aruco.CharucoDetector(charuco).detectBoard(gray)
        if ids is None or len(ids) < 6:  # too few corners to say much about the lens
            return None
        objects, points = charuco.matchImagePoints(corners, ids)
        return objects.astype(np.float32), points.astype(np.float32)
    ok, corners = cv2.findChessboardCorners(
        gray, (board.cols, board.rows),
        cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    corners = cv2.cornerSubPix(gray, corners, (7, 7), (-1, -1), _SUBPIX)
    grid = np.zeros((board.rows * board.cols, 1, 3), np.float32)
    grid[:, 0, :2] = np.mgrid[0:board.cols, 0:board.rows].T.reshape(-1, 2) * board.square
    return grid, corners.astype(np.float32)


def coverage(points: list[NDArray[np.float32]], size: tuple[int, int],
             grid: tuple[int, int] = COVERAGE_GRID) -> NDArray[np.bool_]:
    """The cells of a (columns, rows) grid over the image that hold a detected corner.

    Parameters
    ----------
    points : list of ndarray, each shape (n, 1, 2)
        The views' corners [px].
    size : tuple of int
        The image's (width, height) [px].
    grid : tuple of int
        (columns, rows).

    Returns
    -------
    ndarray of bool, shape (rows, columns)
    """
    columns, rows = grid
    covered = np.zeros((rows, columns), bool)
    for view in points:
        uv = view.reshape(-1, 2)
        col = np.clip((uv[:, 0] * columns / size[0]).astype(int), 0, columns - 1)
        row = np.clip((uv[:, 1] * rows / size[1]).astype(int), 0, rows - 1)
        covered[row, col] = True
    return covered


def calibrate(frames: Iterator[NDArray[np.uint8]], board: Board, stride: int = 1,
              free_k3: bool = False) -> Calibration:
    """Calibrate from the views in which the board is found (OpenCV's
    calibrateCameraExtended, k3 held at 0 unless `free_k3`).

    Parameters
    ----------
    frames : iterator of ndarray
        BGR, all of one size.
    board : Board
    stride : int
        Look at every `stride`-th frame (a video's neighbouring frames add little).
    free_k3 : bool
        Fit k3 too.

    Returns
    -------
    Calibration

    Raises
    ------
    ParameterError
        Fewer than MIN_VIEWS views with the board, or frames of different sizes.
    """
    objects, points = [], []
    size: tuple[int, int] | None = None
    looked = 0
    for k, image in enumerate(frames):
        if k % stride:
            continue
        looked += 1
        here = (int(image.shape[1]), int(image.shape[0]))
        if size is not None and here != size:
            raise ParameterError(f"--source: frames of different sizes ({size[0]} x {size[1]} "
                                 f"and {here[0]} x {here[1]} px)")
        size = here
        found = find_board(image, board)
        if found is not None:
            objects.append(found[0])
            points.append(found[1])
    kind = "ChArUco board" if board.charuco else "chessboard"
    if len(objects) < MIN_VIEWS or size is None:
        raise ParameterError(f"calibrate: the {board.cols}x{board.rows} {kind} was found in "
                             f"{len(objects)} of {looked} views; needs at least {MIN_VIEWS}")
    flags = 0 if free_k3 else cv2.CALIB_FIX_K3
    rms, matrix, distortion, _, _, std, _, per_view = cv2.calibrateCameraExtended(
        objects, points, size, None, None, flags=flags)
    deviations = np.asarray(std, float).ravel()
    return Calibration(np.asarray(matrix, float), np.asarray(distortion, float).ravel()[:5],
                       size, float(rms), len(objects), looked,
                       tuple(float(e) for e in np.asarray(per_view).ravel()),
                       {name: float(deviations[i]) for i, name in enumerate(PARAMETERS)},
                       coverage(points, size), free_k3)


def write_calibration(calibration: Calibration, path: Path) -> None:
    """Write the calibration as OpenCV YAML or XML (by `path`'s suffix): camera_matrix,
    distortion_coefficients, image_width, image_height, and the RMS error.

    Parameters
    ----------
    calibration : Calibration
    path : Path
    """
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", calibration.image_size[0])
    storage.write("image_height", calibration.image_size[1])
    storage.write("camera_matrix", calibration.camera_matrix)
    storage.write("distortion_coefficients", calibration.distortion.reshape(1, -1))
    storage.write("avg_reprojection_error", calibration.rms_px)
    storage.write("views", calibration.views)
    if calibration.per_view_px:
        storage.write("per_view_reprojection_errors",
                      np.asarray(calibration.per_view_px, float).reshape(1, -1))
    if calibration.std is not None:
        storage.write("std_deviations_intrinsics",
                      np.array([calibration.std[name] for name in PARAMETERS]).reshape(1, -1))
    storage.release()
