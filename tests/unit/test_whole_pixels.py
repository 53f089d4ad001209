"""Whole-pixel boxes (`sensing.whole_pixel_box`), what a sensor_msgs/RegionOfInterest carries."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tiltrack.model.projection import box_from_features, features_from_box
from tiltrack.sensing import round_to_whole_pixels, whole_pixel_box

CAM = {"cx": 160.0, "cy": 120.0, "fx": 294.0, "fy": 312.0}


def test_box_and_features_are_inverse() -> None:
    f = np.array([[12.3, -40.25, 35.5], [0.0, 0.0, 10.0]])
    box = box_from_features(f, CAM["cx"], CAM["cy"], CAM["fx"], CAM["fy"])
    assert np.allclose(features_from_box(box, CAM["cx"], CAM["cy"]), f)
    # Hand case: centre (172.3, 160.25), 35.5 wide, 35.5 * 312 / 294 high.
    h = 35.5 * 312 / 294
    assert np.allclose(box[0], [172.3 - 17.75, 160.25 - h / 2, 35.5, h])


@given(st.floats(-100, 100), st.floats(-80, 80), st.floats(2, 60))
def test_rounding_moves_centre_half_a_pixel_and_width_one(x: float, y: float, d: float) -> None:
    f = np.array([x, y, d])
    box = whole_pixel_box(f, **CAM, image_width=320, image_height=240)
    assert np.array_equal(box, np.rint(box))
    g = round_to_whole_pixels(f, **CAM, image_width=320, image_height=240)
    assert abs(g[0] - x) <= 0.5 + 1e-9 and abs(g[1] - y) <= 0.5 + 1e-9
    assert abs(g[2] - d) <= 1.0 + 1e-9
    # Rounding again leaves x_i and d_x (the height, and so y_i, is recomputed from d_x).
    again = round_to_whole_pixels(g, **CAM, image_width=320, image_height=240)
    assert again[0] == g[0] and again[2] == g[2]


def test_a_box_over_the_edge_is_clipped_to_the_image() -> None:
    # Centre 5 px from the left edge, 30 px wide: the box starts at u = -10 and is cut at 0.
    f = np.array([-155.0, 0.0, 30.0])
    box = whole_pixel_box(f, **CAM, image_width=320, image_height=240)
    assert box[0] == 0 and box[2] == 20
    assert np.allclose(round_to_whole_pixels(f, **CAM, image_width=320, image_height=240)[:1],
                       [10 - 160.0])
