"""Camera calibration (`tiltrack calibrate`) on rendered views of a board, taken by a camera
whose intrinsics and radial distortion are known, read back as `live --calibration` reads it."""

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra

cv2 = require_extra("cv2")  # the vision extra (installed by `make test`)

from tiltrack.cli import main  # noqa: E402
from tiltrack.vision.boards import (  # noqa: E402
    Board,
    distort_normalized,
    render_board_view,
    undistort_normalized,
)
from tiltrack.vision.live import read_calibration  # noqa: E402

SIZE = (640, 480)
TRUE_K = np.array([[600.0, 0.0, 322.0], [0.0, 590.0, 236.0], [0.0, 0.0, 1.0]])
TRUE_D = np.array([-0.22, 0.06, 0.0, 0.0, 0.0])  # barrel distortion


def views(board: Board, n: int, seed: int) -> list[np.ndarray]:
    """n views of the board, tilted up to 35 degrees, 0.45 to 0.8 m away, about the centre."""
    rng = np.random.default_rng(seed)
    sx, sy = board.squares
    extent = np.array([sx, sy]) * board.square
    centre = extent / 2 - (0 if board.charuco else board.square)  # from the board's origin
    frames = []
    for _ in range(n):
        rvec = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3)])
        rotation, _ = cv2.Rodrigues(rvec)
        at = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06),
                       rng.uniform(0.45, 0.8)])
        tvec = at - rotation @ np.array([centre[0], centre[1], 0.0])
        frames.append(render_board_view(board, TRUE_K, TRUE_D, rvec, tvec, SIZE))
    return frames


def write_views(folder: Path, frames: list[np.ndarray]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"view_{k:03d}.png"), image)
    return folder


def test_the_lens_model_inverts() -> None:
    x, y = np.meshgrid(np.linspace(-0.6, 0.6, 21), np.linspace(-0.45, 0.45, 17))
    xd, yd = distort_normalized(x, y, TRUE_D)
    back = undistort_normalized(xd, yd, TRUE_D)
    np.testing.assert_allclose(back, (x, y), atol=1e-10)
    # OpenCV's own projection of the same points agrees with the model.
    points = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)
    pixels, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), TRUE_K, TRUE_D)
    np.testing.assert_allclose(pixels[:, 0, 0], TRUE_K[0, 0] * xd.ravel() + TRUE_K[0, 2],
                               atol=1e-6)


@pytest.mark.parametrize("charuco", [False, True])
def test_calibration_recovers_the_camera(tmp_path: Path, charuco: bool,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    board = Board(9, 7, 0.03, charuco) if charuco else Board(9, 6, 0.025)
    folder = write_views(tmp_path / "views", views(board, 14, seed=4))
    out = tmp_path / "calib.yaml"
    argv = ["calibrate", "--source", str(folder), "--board", f"{board.cols}x{board.rows}",
            "--square", str(board.square), "--out", str(out)]
    assert main([*argv, "--charuco"] if charuco else argv) == 0
    printed = capsys.readouterr().out
    assert "views of 14 used" in printed and "RMS reprojection error" in printed
    intrinsics, distortion = read_calibration(out)  # as `live --calibration` reads it
    assert intrinsics["fx"] == pytest.approx(600.0, rel=0.005)
    assert intrinsics["fy"] == pytest.approx(590.0, rel=0.005)
    assert abs(intrinsics["cx"] - 322.0) <= 2.0 and abs(intrinsics["cy"] - 236.0) <= 2.0
    assert (intrinsics["image_width"], intrinsics["image_height"]) == SIZE
    assert distortion is not None and distortion[0] == pytest.approx(-0.22, abs=0.03)


def test_too_few_views_is_one_line_and_writes_nothing(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    board = Board(9, 6, 0.025)
    frames = views(board, 3, seed=5) + [np.full((480, 640, 3), 128, np.uint8)] * 4
    folder = write_views(tmp_path / "views", frames)
    out = tmp_path / "calib.yaml"
    assert main(["calibrate", "--source", str(folder), "--board", "9x6", "--square", "0.025",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "found in 3 of 7 views; needs at least 5" in err and err.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "views"]


@pytest.mark.parametrize(("argv", "reason"), [
    (["--board", "9by6"], "--board: must be COLSxROWS"),
    (["--board", "1x6"], "--board: each count must be in [2, 64]"),
    (["--square", "0"], "--square: must be in (0, 1] m"),
    (["--out", "calib.txt"], "--out: must end in .yaml, .yml or .xml"),
    (["--source", "nowhere"], "--source: 'nowhere' is not a file or a camera index"),
])
def test_bad_arguments_are_one_line(tmp_path: Path, argv: list[str], reason: str,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    args = {"--source": str(tmp_path), "--board": "9x6", "--square": "0.025",
            "--out": str(tmp_path / "calib.yaml")}
    args.update(dict(zip(argv[::2], argv[1::2], strict=True)))
    write_views(tmp_path, [np.full((48, 64, 3), 128, np.uint8)])
    assert main(["calibrate", *[x for kv in args.items() for x in kv]]) == 2
    err = capsys.readouterr().err
    assert reason in err and err.count("\n") == 1


def _corner_error_px(intrinsics: dict[str, float], distortion: np.ndarray) -> float:
    """How far the calibration puts the image's four corner pixels, undistorted, from where
    the true lens puts them (cv2.undistortPoints, each with its own camera matrix) [px]."""
    corners = np.array([[[0.0, 0.0]], [[SIZE[0], 0.0]], [[0.0, SIZE[1]]], [[SIZE[0], SIZE[1]]]])
    fitted = np.array([[intrinsics["fx"], 0, intrinsics["cx"]],
                       [0, intrinsics["fy"], intrinsics["cy"]], [0, 0, 1]])
    true = cv2.undistortPoints(corners, TRUE_K, TRUE_D, P=TRUE_K)
    found = cv2.undistortPoints(corners, fitted, np.asarray(distortion, float), P=fitted)
    return float(np.max(np.hypot(*(true - found).reshape(-1, 2).T)))


def test_views_that_leave_the_corners_empty_are_warned_of_and_k3_is_held(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 14 views about the centre, none near the image's corners: the calibration says so, with
    # the coverage grid, the per-view errors and the standard deviations; k3 is held at 0
    # unless --free-k3.
    board = Board(9, 6, 0.025)
    folder = write_views(tmp_path / "views", views(board, 14, seed=4))
    argv = ["calibrate", "--source", str(folder), "--board", "9x6", "--square", "0.025"]
    assert main([*argv, "--out", str(tmp_path / "held.yaml")]) == 0
    said = capsys.readouterr()
    assert "no view puts the board in every corner" in said.err
    assert "coverage of the image (6 x 4 cells" in said.out and "standard deviations: fx" in said.out
    assert "per view: RMS" in said.out and "k3 held at 0" in said.out
    grid = [line.strip() for line in said.out.splitlines() if set(line.strip()) <= {"#", "."}
            and len(line.strip()) == 6]
    assert len(grid) == 4 and grid[0][0] == "." and grid[-1][-1] == "."
    _, held = read_calibration(tmp_path / "held.yaml")
    assert held is not None and held[4] == 0.0
    assert main([*argv, "--free-k3", "--out", str(tmp_path / "free.yaml")]) == 0
    capsys.readouterr()
    _, free = read_calibration(tmp_path / "free.yaml")
    assert free is not None and free[4] != 0.0


def test_views_that_reach_every_corner_are_not_warned_of_and_fit_the_corners(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 17 views, three near each corner of the image and five about its middle, 0.45 to 0.75 m
    # away and tilted up to 30 degrees: every cell covered, no warning, and with k3 held at 0
    # the corners' undistorted pixels within 2 px of the true lens's (1.0 px measured).
    board = Board(9, 6, 0.025)
    sx, sy = board.squares
    centre = np.array([sx, sy]) * board.square / 2 - board.square
    rng = np.random.default_rng(3)
    frames = []
    for u, v in [(-1, -1), (1, -1), (-1, 1), (1, 1)] * 3 + [(0, 0), (0, -1), (-1, 0), (1, 0),
                                                            (0, 1)]:
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        rotation, _ = cv2.Rodrigues(rvec)
        z = rng.uniform(0.45, 0.75)
        at = np.array([0.3 * z * u, 0.22 * z * v, z])
        frames.append(render_board_view(board, TRUE_K, TRUE_D, rvec,
                                        at - rotation @ np.array([*centre, 0.0]), SIZE))
    folder = write_views(tmp_path / "views", frames)
    assert main(["calibrate", "--source", str(folder), "--board", "9x6", "--square", "0.025",
                 "--out", str(tmp_path / "c.yaml")]) == 0
    said = capsys.readouterr()
    assert "no view puts the board" not in said.err and "views of 17 used" in said.out
    assert "coverage of the image (6 x 4 cells, # a cell with board corners): 100 %" in said.out
    intrinsics, distortion = read_calibration(tmp_path / "c.yaml")
    assert distortion is not None and distortion[4] == 0.0
    assert _corner_error_px(intrinsics, distortion) <= 2.0
