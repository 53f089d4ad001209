"""The MuJoCo world (`tiltrack.physics`, the physics extra) against independent truths: the
kinematic world where the physics is made stiff and slip-free, eq. 2 at the camera MuJoCo
places, a first-order servo's step response, Coulomb's bound on a slippery floor, Newton's
second law under a torque limit, and the exported model's numbers."""

import dataclasses
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import require_extra
from tiltrack.control.modes import MODE_LOST, MODE_SEARCHING, MODE_TRACKING
from tiltrack.experiments.metrics import summarize
from tiltrack.model.projection import camera_coordinates, features_from_camera
from tiltrack.params import Scenario, World
from tiltrack.scenario import load_builtin
from tiltrack.sim import simulate

# Fast motors, high friction, a light body: the physics the kinematic world assumes.
STIFF = {"wheel_gain": 0.5, "wheel_torque": 100.0, "tilt_gain": 0.5, "tilt_torque": 100.0,
         "friction": 3.0, "body_mass": 0.3, "wheel_mass": 0.02, "head_mass": 0.02,
         "wheel_armature": 3e-3, "tilt_armature": 3e-3}


@pytest.fixture(scope="module")
def mujoco() -> Any:
    return require_extra("mujoco")


def in_mujoco(scenario: Scenario, **world: Any) -> Scenario:
    return dataclasses.replace(scenario, world=dataclasses.replace(scenario.world,
                                                                   engine="mujoco", **world))


def servo_time_constant(world: World) -> float:
    """The wheel servo's time constant as both wheels drive half the robot's mass [s]:
    (I_wheel + M r^2 / 2) / k_v."""
    from tiltrack.params import CASTER_MASS_KG

    mass = world.body_mass + 2 * world.wheel_mass + world.head_mass + 2 * CASTER_MASS_KG
    return (world.wheel_inertia + mass * world.wheel_radius ** 2 / 2) / world.wheel_gain


def _world(scenario: Scenario) -> Any:
    from tiltrack.physics.world import MujocoWorld

    world = MujocoWorld([scenario])
    world.reset()
    return world


def test_a_stiff_slip_free_world_reproduces_the_kinematic_one(mujoco: Any) -> None:
    # The paper's 120 s run in both worlds: the same path, features, tilt and eq. 9's decay.
    paper = load_builtin("paper")
    kinematic, physical = simulate(paper), simulate(in_mujoco(paper, **STIFF))
    path = np.hypot(kinematic["robot_z"] - physical["robot_z"],
                    kinematic["robot_x"] - physical["robot_x"])
    assert np.max(path) <= 0.01
    assert np.max(np.abs(kinematic.features - physical.features)) <= 0.5
    assert np.max(np.abs(kinematic["tilt"] - physical["tilt"])) <= 1e-3
    fitted = {name: d["fitted_rate"] for name, d in summarize(physical)["decay"].items()}
    for name, d in summarize(kinematic)["decay"].items():
        assert fitted[name] == pytest.approx(d["fitted_rate"], rel=0.02), name
        assert abs(fitted[name] - d["eq9_rate"]) / d["eq9_rate"] < 0.05, name


def test_the_exact_features_are_eq2_at_mujocos_camera(mujoco: Any) -> None:
    # A turned robot with its head tilted, and a target off to its left and above: MuJoCo's
    # camera frame, through eq. 2, gives the paper's features of the same pose.
    paper = load_builtin("paper")
    scenario = dataclasses.replace(
        paper, robot=dataclasses.replace(paper.robot, z=0.4, x=-0.2, theta=0.3, tilt=0.25),
        camera=dataclasses.replace(paper.camera, fx=280.0, fy=330.0, cx=150.0, cy=131.0),
        target=dataclasses.replace(paper.target, z=2.0, x=0.5, y=0.6))
    truth = _world(in_mujoco(scenario, **STIFF)).reset()
    z, x, theta, tilt = truth.pose[0]
    assert abs(theta - 0.3) < 1e-3 and abs(tilt - 0.25) < 1e-3  # settled where it was put
    tgt, cam = scenario.target, scenario.camera
    x_c, y_c, z_c = camera_coordinates(z, x, theta, tilt, tgt.x, tgt.y, tgt.z, cam.dy)
    expected = features_from_camera(x_c, y_c, z_c, cam.fx, cam.fy, tgt.width)
    np.testing.assert_allclose(truth.features[0], expected, atol=0.02)
    assert truth.features[0, 0] < 0 and truth.features[0, 1] > 0  # left: x_i < 0; above: > 0


def test_a_wheel_speed_step_shows_the_servos_first_order_lag(mujoco: Any) -> None:
    # Both wheels from rest to 0.1 m/s: each drives half the robot's mass, so the speed rises
    # as 1 - exp(-t / tau) with `servo_time_constant`'s tau.
    scenario = in_mujoco(load_builtin("paper"))
    trial = _world(scenario).trials[0]
    m, d, w = trial.model, trial.data, scenario.world
    tau = servo_time_constant(w)
    d.ctrl[trial.actuator["wheel_right"]] = d.ctrl[trial.actuator["wheel_left"]] = \
        0.1 / w.wheel_radius
    times, speeds = [], []
    joint = m.joint("wheel_right").dofadr[0]
    for _ in range(round(5 * tau / m.opt.timestep)):
        mujoco.mj_step(m, d)
        times.append(d.time)
        speeds.append(d.qvel[joint] * w.wheel_radius)
    reached = np.interp(1 - math.exp(-1), np.array(speeds) / 0.1, times)  # 63 %: one tau
    assert reached == pytest.approx(tau, rel=0.10)
    assert speeds[-1] == pytest.approx(0.1 * (1 - math.exp(-5)), rel=0.02)


def _ramp_to(world: Any, speed: float, accel: float, periods: int) -> tuple[float, float]:
    """Both wheels ramped to `speed` at `accel`: (the odometry's travel, the truth's) [m]."""
    trial = world.trials[0]
    start = trial.truth()[0][0]
    odometry = 0.0
    for k in range(periods):
        v = min(speed, (k + 1) * trial.dt * accel)
        step = world.advance(np.array([[v, v]]), np.array([0.0]))
        odometry += float(np.mean(step.wheel_speeds[0])) * trial.dt
    return odometry, float(step.pose[0, 0] - start)


def test_on_a_slippery_floor_the_odometry_departs_from_the_truth(mujoco: Any) -> None:
    # Wheels ramped at 1 m/s^2 to 0.3 m/s, for 2 s. On the default floor (friction 1) they
    # grip: the odometry is the truth within 2 mm. At friction 0.05 no floor pushes the robot
    # harder than mu g = 0.49 m/s^2 (Coulomb), so it reaches 0.3 m/s 0.31 s after its wheels
    # do: from then on they lag it by at least the two ramps' areas apart, 0.3 (0.61 - 0.30)
    # / 2 = 4.7 cm, less what the servo's lag (tau) takes off the wheels' own travel.
    paper = in_mujoco(load_builtin("paper"))
    odometry, truth = _ramp_to(_world(paper), 0.3, 1.0, 60)
    assert abs(odometry - truth) < 0.002
    odometry, truth = _ramp_to(_world(in_mujoco(paper, friction=0.05)), 0.3, 1.0, 60)
    coulomb = 0.3 * (0.3 / (0.05 * 9.81) - 0.3 / 1.0) / 2
    assert odometry - truth >= coulomb - 0.3 * servo_time_constant(paper.world)
    assert odometry - truth >= 0.035


def test_the_torque_limit_caps_the_acceleration(mujoco: Any) -> None:
    # A 0.02 N m limit and a step command: the wheels push with 2 tau / r, which accelerates
    # the robot's mass and the wheels' inertia: a = 2 tau / (r (M + 2 I / r^2)).
    from tiltrack.params import CASTER_MASS_KG

    scenario = in_mujoco(load_builtin("paper"), wheel_torque=0.02)
    world = _world(scenario)
    w, dt = scenario.world, world.trials[0].dt
    speeds = []
    for _ in range(20):
        step = world.advance(np.array([[0.3, 0.3]]), np.array([0.0]))
        speeds.append(float(np.mean(step.wheel_speeds[0])))
    measured = np.polyfit(np.arange(4, 20) * dt, speeds[4:20], 1)[0]
    mass = w.body_mass + 2 * w.wheel_mass + w.head_mass + 2 * CASTER_MASS_KG
    r = w.wheel_radius
    assert measured == pytest.approx(2 * 0.02 / (r * (mass + 2 * w.wheel_inertia / r ** 2)),
                                     rel=0.05)
    assert max(speeds) < 0.3  # still accelerating, not at the command


def test_the_exported_model_gives_the_scenarios_numbers_back(mujoco: Any, tmp_path: Path
                                                             ) -> None:
    out = tmp_path / "robot.xml"
    done = subprocess.run([sys.executable, "-m", "tiltrack.cli", "world", "export", "paper",
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    m = mujoco.MjModel.from_xml_path(str(out))
    paper = in_mujoco(load_builtin("paper"))
    cam, w = paper.camera, paper.world
    right, left = m.body("wheel_right").pos, m.body("wheel_left").pos
    assert left[1] - right[1] == pytest.approx(paper.robot.wheel_base)
    assert m.geom("wheel_right").size[0] == pytest.approx(w.wheel_radius)
    camera = m.camera("eye")
    assert camera.pos[2] == pytest.approx(cam.dy)
    # The intrinsics as MuJoCo holds them (lengths on its sensor), back in pixels.
    focal_x, focal_y, offset_x, offset_y = m.cam_intrinsic[camera.id]
    width, height = m.cam_resolution[camera.id]
    sensor_w, sensor_h = m.cam_sensorsize[camera.id]
    assert (width, height) == (cam.image_width, cam.image_height)
    assert focal_x * width / sensor_w == pytest.approx(cam.fx, rel=1e-6)
    assert focal_y * height / sensor_h == pytest.approx(cam.fy, rel=1e-6)
    # MuJoCo's offset (x to the left, y up) is from the image's centre, its pixel k spanning
    # [k, k + 1]; the project's pixel k is centred on k.
    assert width / 2 - offset_x * width / sensor_w - 0.5 == pytest.approx(cam.cx, abs=1e-3)
    assert height / 2 - offset_y * height / sensor_h - 0.5 == pytest.approx(cam.cy, abs=1e-3)


def test_the_law_in_the_default_physics_world(mujoco: Any) -> None:
    paper = simulate(in_mujoco(load_builtin("paper")))
    assert np.all(np.abs(paper.errors[-1]) < 1.0)
    noisy = simulate(in_mujoco(load_builtin("noisy")))
    after = noisy["t"] >= 5.0
    assert np.mean(noisy["mode"][after].astype(int) == MODE_TRACKING) >= 0.95
    # `lost`: the README's stop bound: the wheels' command is zero loss.stop_time after the
    # loss, the search begins at the next step, and the robot truly stands (MuJoCo's own
    # motion, not the command): it turns in place, its head centre still.
    scenario = in_mujoco(load_builtin("lost"))
    lost = simulate(scenario)
    mode, t, dt = lost["mode"].astype(int), lost["t"], scenario.simulation.dt
    first = np.flatnonzero(mode == MODE_LOST)[0]
    stop = np.flatnonzero(t >= t[first] + scenario.loss.stop_time - 1e-9)[0]
    assert max(abs(lost["wheel_r"][stop]), abs(lost["wheel_l"][stop])) < 1e-12  # (rounding)
    assert mode[stop + 1] == MODE_SEARCHING
    speed = np.hypot(np.diff(lost["robot_z"][stop:stop + 3]),
                     np.diff(lost["robot_x"][stop:stop + 3])) / dt
    assert np.all(speed < 0.005), speed


def test_the_traces_odometry_is_the_encoders_and_drifts_where_the_wheels_slip(
        mujoco: Any) -> None:
    # The paper's first 30 s: exact in the kinematic world (its wheels never slip and the
    # wheel base is the true one); within millimetres of MuJoCo's truth on the default floor;
    # centimetres off on friction 0.05, where starting and turning slip the wheels.
    paper = load_builtin("paper")
    paper = dataclasses.replace(paper, simulation=dataclasses.replace(paper.simulation,
                                                                      duration=30.0))

    def drift(scenario: Scenario) -> float:
        r = simulate(scenario)
        return float(np.max(np.hypot(r["odom_z"] - r["robot_z"], r["odom_x"] - r["robot_x"])))

    assert drift(paper) == 0.0
    assert drift(in_mujoco(paper)) < 0.005
    assert drift(in_mujoco(paper, friction=0.05)) > 0.02
