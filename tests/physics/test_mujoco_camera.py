"""MuJoCo's offscreen camera (EGL on Mesa, no GPU) through the project's detectors: eq. 2's
features of a target at a known pose, with f_x != f_y and an off-centre principal point, and
the law tracking through rendered frames (the physics and vision extras)."""

import dataclasses
from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra
from tiltrack.control.modes import MODE_TRACKING
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import Scenario
from tiltrack.scenario import load_builtin
from tiltrack.sim import simulate


@pytest.fixture(scope="module")
def extras() -> Any:
    require_extra("cv2")
    return require_extra("mujoco")


def _posed(detector: str, tilt: float) -> Scenario:
    """A turned robot and a target ahead of it, a little left of and above its camera's axis,
    in a camera whose focal lengths differ and whose principal point is off the centre."""
    paper = load_builtin("paper")
    robot_z, robot_x, theta = 0.3, -0.1, 0.2
    target_z, target_x = 1.3, 0.15
    return dataclasses.replace(
        paper,
        robot=dataclasses.replace(paper.robot, z=robot_z, x=robot_x, theta=theta, tilt=tilt),
        camera=dataclasses.replace(paper.camera, fx=280.0, fy=330.0, cx=150.0, cy=131.0),
        # (a marker's plate faces the robot: its box's centre is then its centre's image)
        target=dataclasses.replace(
            paper.target, z=target_z, x=target_x, y=0.10, motion="static",
            heading=float(np.arctan2(robot_x - target_x, robot_z - target_z))),
        vision=dataclasses.replace(paper.vision, detector=detector),
        world=dataclasses.replace(paper.world, engine="mujoco"))


def _seen(scenario: Scenario) -> tuple[Any, Any]:
    """(the features detected in MuJoCo's first frame, eq. 2's at the pose MuJoCo holds)."""
    from tiltrack.physics.camera import MujocoCamera
    from tiltrack.physics.world import MujocoWorld

    world = MujocoWorld([scenario])
    truth = world.reset()
    camera = MujocoCamera(scenario)
    camera.bind_world(world, 0)
    z, x, theta, tilt = truth.pose[0]
    seen = camera.see(0.0, 0, (z, x, theta, tilt), truth.target[0], 0)
    camera.close()
    tgt, cam = scenario.target, scenario.camera
    x_c, y_c, z_c = camera_coordinates(z, x, theta, tilt, tgt.x, tgt.y, tgt.z, cam.dy)
    return seen, np.array(features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, tgt.width))


@pytest.mark.parametrize("detector", ["blob", "aruco"])
def test_the_rendered_frame_gives_eq2s_features_through_the_detector(extras: Any,
                                                                     detector: str) -> None:
    seen, expected = _seen(_posed(detector, 0.0))
    assert seen is not None
    np.testing.assert_allclose(seen, expected, atol=0.5)
    # The conventions: left of the axis x_i < 0, above it y_i > 0 (here -12.6 and 16.0 px);
    # raising the tilt by 0.1 rad lowers the target in the image, below the axis (to -17 px).
    assert expected[0] < -10 and expected[1] > 10
    raised, expected_raised = _seen(_posed(detector, 0.1))
    assert raised is not None and expected_raised[1] < -10
    np.testing.assert_allclose(raised, expected_raised, atol=0.5)


@pytest.mark.long
def test_a_face_and_a_marker_are_tracked_through_rendered_frames(extras: Any) -> None:
    # The face walks (the `face` scenario, 640 x 480, the Haar cascade); the marker stands
    # (`static`). Each is tracked as in the kinematic world, which draws its own frames.
    for name, detector, duration in (("face", "face", 10.0), ("static", "aruco", 8.0)):
        base = load_builtin(name)
        base = dataclasses.replace(
            base, vision=dataclasses.replace(base.vision, detector=detector),
            simulation=dataclasses.replace(base.simulation, duration=duration))
        physical = simulate(dataclasses.replace(
            base, world=dataclasses.replace(base.world, engine="mujoco")))
        kinematic = simulate(base)
        assert np.mean(physical["mode"].astype(int) == MODE_TRACKING) >= 0.95, name
        assert np.mean(np.isfinite(physical["x_i_meas"])) >= 0.95, name
        np.testing.assert_allclose(physical.errors[-1], kinematic.errors[-1], atol=1.5)
