"""Checks of a scenario's initial geometry: the target must start visible."""

from typing import TYPE_CHECKING

from tiltrack.model.projection import camera_coordinates, features_from_camera, pixel_from_features

if TYPE_CHECKING:
    from tiltrack.params import Scenario


def check_initial_view(scenario: "Scenario") -> None:
    """Raise `ParameterError` unless the target starts in front of the camera and in the image.

    Parameters
    ----------
    scenario : Scenario
        The scenario to check.
    """
    from tiltrack.params import ParameterError

    cam, rob, tgt = scenario.camera, scenario.robot, scenario.target
    x_c, y_c, z_c = camera_coordinates(rob.z, rob.x, rob.theta, rob.tilt, tgt.x, tgt.y, tgt.z,
                                       cam.dy)
    if not z_c > 0.05:
        raise ParameterError(
            f"target: starts behind or at the camera (depth z_c = {float(z_c):.3g} m; must be "
            "> 0.05 m): check target.z, target.x and robot.z, robot.x, robot.theta")
    x_i, y_i, _ = features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, tgt.width)
    u, v = pixel_from_features(x_i, y_i, cam.cx, cam.cy)
    if not (0 <= u <= cam.image_width and 0 <= v <= cam.image_height):
        raise ParameterError(
            f"target: starts outside the image (pixel ({float(u):.1f}, {float(v):.1f}); must be "
            f"in [0, {cam.image_width}] x [0, {cam.image_height}]): check target.z, target.x, "
            "target.y and the robot's initial pose and tilt")
