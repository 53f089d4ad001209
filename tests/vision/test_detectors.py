"""Render, then detect: each detector's features against the exact projection (eq. 2), over
distances from 0.5 m to 3 m and off-centre positions, and its detection rate."""

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_extra

cv2 = require_extra("cv2")  # the vision extra (installed by `make test`)

from tiltrack.model.projection import camera_coordinates, features_from_camera  # noqa: E402
from tiltrack.params import Camera  # noqa: E402
from tiltrack.vision.detect import (  # noqa: E402
    Detection,
    features_from_detection,
    make_detector,
)
from tiltrack.vision.render import make_scene, render_frame  # noqa: E402

FX, FY, CX, CY, DY = 588.0, 624.0, 320.0, 240.0, 0.05  # a 640 x 480 camera


def _poses(n: int, seed: int, turn: float) -> list[tuple[np.ndarray, float]]:
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        dist = rng.uniform(0.5, 3.0)
        target = np.array([rng.uniform(-0.35, 0.35) * dist, rng.uniform(-0.2, 0.25) * dist, dist])
        poses.append((target, np.pi + rng.uniform(-turn, turn)))
    return poses


def _run(kind: str, detector: str, width: float, turn: float, n: int = 200,
         detector_object: object = None, coarse: list[np.ndarray] | None = None
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact d_x, detected-minus-exact features (NaN when missed), over random poses with the
    whole target in view (its box and a margin of a quarter of its width inside the frame).
    `coarse` (the face): gets the face box's own measure's errors, frame by frame."""
    scene = make_scene(kind, 640, 480, seed=3)
    det = detector_object or make_detector(detector, Camera(fx=FX, fy=FY, cx=CX, cy=CY,
                                                            image_width=640, image_height=480,
                                                            dy=DY))
    exact_d, errors, tilts = [], [], []
    for k, (target, heading) in enumerate(_poses(n, 11, turn)):
        tilt = 0.1 * np.sin(k)
        frame = render_frame(scene, FX, FY, CX, CY, DY, 0.0, 0.0, 0.0, tilt, target, heading,
                             width, k / 30, k)
        det.reset()  # every frame a fresh search: no help from the previous one
        found = det.detect(frame)
        x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, tilt, *target, DY)
        exact = np.array(features_from_camera(x_c, y_c, z_c, FX, FY, width))
        reach = 0.75 * exact[2]
        u, v = CX + exact[0], CY - exact[1]
        if not (reach <= u <= 640 - reach and reach * FY / FX <= v <= 480 - reach * FY / FX):
            continue
        exact_d.append(exact[2])
        tilts.append(tilt)
        errors.append(np.full(3, np.nan) if found is None
                      else np.array(features_from_detection(found, CX, CY)) - exact)
        if coarse is not None:
            coarse.append(np.full(3, np.nan) if found is None else np.array(
                features_from_detection(det.box_measure(found.box), CX, CY)) - exact)
    return np.array(exact_d), np.array(errors), np.array(tilts)


def test_ball_features_within_half_a_pixel_and_always_found() -> None:
    d, e, _ = _run("ball", "blob", 0.12, 0.0)
    assert len(d) > 150
    assert np.all(np.isfinite(e))  # all found (the issue asks 99 %)
    assert np.max(np.abs(e)) < 0.75  # measured: 0.18 px (x_i, y_i), 0.50 px (d_x)


def test_marker_features_within_a_pixel_or_two_while_it_turns() -> None:
    d, e, _ = _run("marker", "aruco", 0.12, 0.6)  # turned up to 34 degrees: foreshortened
    assert len(d) > 150
    found = np.isfinite(e[:, 0])
    assert found.mean() >= 0.99  # measured: 99.5 %
    # Measured: 0.75 px on the centre, 1.8 px on d_x; the vertical sides that give d_x
    # foreshorten by cos(elevation) when the marker sits high or low in the view.
    assert np.max(np.abs(e[found, :2])) < 1.0
    assert np.max(np.abs(e[found, 2])) < 2.5


@pytest.mark.long
def test_face_features_and_detection_rate_for_faces_of_40_px_and_more() -> None:
    boxed: list[np.ndarray] = []
    d, e, _ = _run("face", "face", 0.16, 0.0, coarse=boxed)
    big = d >= 40.0
    assert big.sum() > 100
    found = np.isfinite(e[:, 0])
    assert found[big].mean() >= 0.95  # measured: all
    centre = np.abs(e[big & found, :2])
    assert np.max(centre) < 2.0  # measured: 1.26 px (the face box alone: 2.4 px)
    # The eyes measure the size: d_x within 3 % RMS (the target) and 10 % at worst
    # (measured 1.8 % and 7.9 %; the cascade's face box alone: 5.9 % and 19 %).
    relative = e[big & found, 2] / d[big & found]
    assert np.sqrt(np.mean(relative**2)) <= 0.03
    assert np.max(np.abs(relative)) < 0.10
    # The justification of the eyes, on the same frames and the same face boxes: without them
    # (and without the off-axis correction) the face box's width scatters more than twice as
    # much.
    coarse = np.array(boxed)[big & found, 2] / d[big & found]
    assert np.sqrt(np.mean(coarse**2)) > 0.045


def test_the_face_box_alone_is_the_detectors_measure_without_its_eyes() -> None:
    # What the test above compares the eyes with: a detector that knows no eyes (and no
    # camera, so no off-axis correction) measures its face boxes as `box_measure` does.
    from tiltrack.vision.detect import FaceDetector

    eyed = FaceDetector(fx=FX, cx=CX)
    boxed = FaceDetector()
    boxed.eye_ratio = 0.0  # no eyes: the face box's own calibration
    scene = make_scene("face", 640, 480, seed=3)
    compared = 0
    for k, (target, heading) in enumerate(_poses(12, 11, 0.0)):
        frame = render_frame(scene, FX, FY, CX, CY, DY, 0.0, 0.0, 0.0, 0.0, target, heading,
                             0.16, k / 30, k)
        with_eyes, alone = eyed.detect(frame), boxed.detect(frame)
        eyed.reset()
        boxed.reset()
        assert (with_eyes is None) == (alone is None)
        if alone is not None and with_eyes is not None:
            assert alone == eyed.box_measure(with_eyes.box)
            compared += 1
    assert compared >= 8


def test_features_from_a_detection_follow_the_papers_convention() -> None:
    det = Detection(u=200.0, v=100.0, width=30.0, box=(185.0, 85.0, 30.0, 30.0),
                    confidence=1.0)
    # x_i = u - c_x (right positive), y_i = c_y - v (up positive).
    assert features_from_detection(det, 160.0, 120.0) == (40.0, 20.0, 30.0)


def test_blob_ignores_the_clutter_and_tracks_from_its_last_box() -> None:
    scene = make_scene("ball", 320, 240, seed=5, clutter=60)
    det = make_detector("blob")
    frame = render_frame(scene, 294.0, 312.0, 160.0, 120.0, 0.05, 0.0, 0.0, 0.0, 0.0,
                         np.array([0.0, 0.0, 1.0]), 0.0, 0.12, 0.0, 0)
    first = det.detect(frame)
    assert first is not None and abs(first.u - 160.0) < 0.5
    empty = render_frame(scene, 294.0, 312.0, 160.0, 120.0, 0.05, 0.0, 0.0, 0.0, 0.0,
                         np.array([0.0, 0.0, -1.0]), 0.0, 0.12, 0.0, 1)  # behind the camera
    assert det.detect(empty) is None  # no false ball among 60 clutter shapes a window


def test_same_seed_same_frame() -> None:
    a = make_scene("marker", 320, 240, seed=1)
    b = make_scene("marker", 320, 240, seed=1)
    args = (294.0, 312.0, 160.0, 120.0, 0.05, 0.0, 0.0, 0.3, 0.1, np.array([0.2, 0.2, 1.5]),
            2.0, 0.12, 1.0, 17)
    np.testing.assert_array_equal(render_frame(a, *args), render_frame(b, *args))
    c = make_scene("marker", 320, 240, seed=2)
    assert not np.array_equal(render_frame(a, *args), render_frame(c, *args))


def test_a_ball_that_returns_nearer_is_found_again_at_once() -> None:
    # The clip: a ball 50 px wide leaves the image to the left, and comes back from
    # the left 1.1 s later much nearer, 118 px wide. Found again within 0.1 s (3 frames) of
    # being wholly in view: after a miss, the track's size rule relaxes with the frames since
    # the last detection (it was made for a ball in view, not for one coming back).
    cam = Camera(fx=294.0, fy=312.0, cx=160.0, cy=120.0, image_width=320, image_height=240)
    scene = make_scene("ball", 320, 240, seed=3)
    det = make_detector("blob", cam)
    far, near = cam.fx * 0.12 / 50.0, cam.fx * 0.12 / 118.0  # the depths of 50 and 118 px
    rate, frames = 30.0, []
    for k in range(120):
        t = k / rate
        if t < 1.0:  # in view, then leaving to the left (x > 0 is the left)
            z, x = far, max(0.0, t - 0.3) * 0.9
        else:  # back from the left at 118 px, wholly in view 1.1 s after it left
            z, x = near, max(0.0, 0.28 - (t - 1.6) * 0.5) if t >= 1.6 else 0.28
        frames.append((t, np.array([x, 0.0, z])))
    first_whole = None
    found_at = None
    for k, (t, target) in enumerate(frames):
        frame = render_frame(scene, cam.fx, cam.fy, cam.cx, cam.cy, cam.dy, 0.0, 0.0, 0.0, 0.0,
                             target, np.pi, 0.12, t, k)
        x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, 0.0, *target, cam.dy)
        x_i, _, d_x = features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, 0.12)
        whole = abs(x_i) + d_x / 2 <= cam.cx - 1
        found = det.detect(frame)
        if t < 0.3:
            assert found is not None and abs(found.width - 50.0) < 3.0, k
        if t >= 1.6 and whole and first_whole is None:
            first_whole = t
        if first_whole is not None and found is not None and found_at is None:
            found_at = t
            assert abs(found.width - 118.0) < 6.0
    assert first_whole is not None and found_at is not None
    assert found_at - first_whole <= 0.1


TOY_MODULE = '''
from tiltrack.vision.detect import BlobDetector


class Toy:
    """The blob detector under a name of its own, counting the frames it is shown."""

    def __init__(self, vision):
        self.inner = BlobDetector(vision.hue, vision.min_saturation, vision.min_value)
        self.frames = 0

    def detect(self, frame):
        self.frames += 1
        return self.inner.detect(frame)


def build(camera, vision):
    return Toy(vision)
'''


def test_a_detector_in_a_module_of_its_own_registered_once_is_known_everywhere(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import dataclasses

    from tiltrack.cli import _parser
    from tiltrack.detectors import DETECTORS, DetectorEntry
    from tiltrack.params import ParameterError, Vision
    from tiltrack.scenario import load_builtin
    from tiltrack.vision.camera import RenderedCamera

    (tmp_path / "toy_detector.py").write_text(TOY_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(DETECTORS, "toy", DetectorEntry("toy_detector:build", "ball",
                                                        "the blob detector, renamed"))
    # The scenario's check and the command line's choices read the registry.
    scenario = dataclasses.replace(load_builtin("static"), vision=Vision(detector="toy"))
    assert _parser().parse_args(["run", "static", "--vision", "toy", "--out", "o"]).vision == "toy"
    assert _parser().parse_args(["live", "--source", "v.avi", "--detector", "toy",
                                 "--out", "o"]).detector == "toy"
    with pytest.raises(ParameterError, match=r"^vision.detector: must be one of none, blob, "
                                             r"aruco, face, toy \(got 'nope'\)$"):
        Vision(detector="nope")
    # The rendered camera builds it and draws its scene (the ball): it sees what 'blob' sees.
    toy = RenderedCamera(scenario, 0)
    blob = RenderedCamera(dataclasses.replace(scenario, vision=Vision(detector="blob")), 0)
    r, t = scenario.robot, scenario.target
    pose, target = (r.z, r.x, r.theta, r.tilt), np.array([t.x, t.y, t.z, 0.0, 0.0, 0.0])
    seen = toy.see(0.0, 0, pose, target, 0)
    assert type(toy.detector).__name__ == "Toy" and toy.detector.frames == 1
    assert seen is not None and seen == blob.see(0.0, 0, pose, target, 0)
