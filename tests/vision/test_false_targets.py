"""No false targets: a blob counts as the ball only when it looks like one (compact, large
enough) and, while tracked, like this ball (its size and place); out of view, no target.

Two rendered clips of 8 s at 30 fps, from a still camera, in which the ball twice leaves the
frame for about a second: with clutter of every colour (the ball's own among them), and a red
ball with the colour `pick_colour` takes from the first frame on clutter of every other hue
(the issue's case: orange patches behind a red ball)."""

import numpy as np
import pytest

from tests.conftest import require_extra

cv2 = require_extra("cv2")  # the vision extra (installed by `make test`)

from tiltrack.model.projection import camera_coordinates, features_from_camera  # noqa: E402
from tiltrack.vision.colour import pick_colour  # noqa: E402
from tiltrack.vision.detect import BlobDetector, Detection  # noqa: E402
from tiltrack.vision.render import Scene, make_scene, render_frame  # noqa: E402

FX, FY, CX, CY, DY, WIDTH = 294.0, 312.0, 160.0, 120.0, 0.05, 0.12
FRAMES = 240
RED = (40, 25, 215)


def ball_at(k: int) -> np.ndarray:
    """Side to side at 1.5 m: out of the 320 px frame for about 1 s at each end."""
    t = k / 30
    return np.array([0.95 * np.sin(2 * np.pi * t / 8), 0.05 + 0.05 * np.sin(t), 1.5])


def exact(target: np.ndarray) -> tuple[float, float, float]:
    x_c, y_c, z_c = camera_coordinates(0.0, 0.0, 0.0, 0.0, *target, DY)
    x, y, d = features_from_camera(x_c, y_c, z_c, FX, FY, WIDTH)
    return CX + x, CY - y, d


def frame(scene: Scene, k: int) -> np.ndarray:
    return render_frame(scene, FX, FY, CX, CY, DY, 0.0, 0.0, 0.0, 0.0, ball_at(k), 0.0, WIDTH,
                        k / 30, k)


def run_clip(scene: Scene, detector: BlobDetector
             ) -> tuple[int, int, list[tuple[float, float] | None]]:
    """Frames out of view, detections among them, and per frame with the whole ball in view
    (a margin of half its width) the centre and width errors of the detection (None: missed)."""
    out = false = 0
    errors: list[tuple[float, float] | None] = []
    for k in range(FRAMES):
        found: Detection | None = detector.detect(frame(scene, k))
        u, v, d = exact(ball_at(k))
        if u + d / 2 < 0 or u - d / 2 > 320:
            out += 1
            false += found is not None
        elif d <= u <= 320 - d:
            errors.append(None if found is None else (
                max(abs(found.u - u), abs(found.v - v)), abs(found.width - d)))
    return out, false, errors


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_clutter_of_the_ball_s_colour_gives_no_false_target(seed: int) -> None:
    scene = make_scene("ball", 320, 240, seed=seed, clutter=30, clutter_hues=(0.0, 360.0))
    out, false, errors = run_clip(scene, BlobDetector())
    assert 50 <= out <= 70  # two excursions of about a second
    assert false <= 2
    found = [e for e in errors if e is not None]
    assert len(found) >= len(errors) / 2
    assert max(e[0] for e in found) < 1.5  # whatever it reports is the ball
    # Without the gates (any blob of the colour, the largest), the clutter is taken for the
    # ball in every frame out of view.
    ungated = BlobDetector(min_area=6, min_compactness=0.0, size_ratio=1e9, memory=0)
    assert run_clip(scene, ungated)[1] == out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_picked_colour_finds_the_ball_in_every_frame_in_view(seed: int) -> None:
    scene = make_scene("ball", 320, 240, seed=seed, clutter=30, clutter_hues=(25.0, 335.0),
                       ball_bgr=RED)
    u, v, d = exact(ball_at(0))
    pick = pick_colour(frame(scene, 0), (round(u - 0.6 * d), round(v - 0.6 * d),
                                          round(1.2 * d), round(1.2 * d)))
    _, false, errors = run_clip(scene, BlobDetector(pick.hue, pick.min_saturation,
                                                    pick.min_value))
    assert false <= 2
    found = np.array([e for e in errors if e is not None])
    assert len(found) >= 0.99 * len(errors)
    assert np.percentile(found[:, 0], 95) <= 1.0 and np.percentile(found[:, 1], 95) <= 1.5
