"""MuJoCo as the loop's world (`tiltrack.sim.world.World`): one model and its data per trial,
stepped one control period at a time under the applied wheel speeds and tilt command.

What the loop gets back is MuJoCo's, not eq. 1's: the head centre's position and the base's
heading, the tilt joint's angle, and the exact features of eq. 2 applied to MuJoCo's camera
frame (so a body that pitches as it brakes pitches the camera too). The wheel speeds come from
the wheel joints' turns through the wheel radius, as a robot's encoders give them: the odometry
the loop keeps from them drifts from the truth where the wheels slip. The target is a mocap
body that follows the scenario's motion (its closed form, `model.kinematics.target_state`).
"""

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from tiltrack.detectors import scene_of
from tiltrack.model.kinematics import MOTION_CODES, target_state
from tiltrack.model.projection import MIN_DEPTH, features_from_camera
from tiltrack.params import Scenario
from tiltrack.physics.mjcf import (
    CAMERA,
    JOINTS,
    TARGET,
    TEXTURE_FILE,
    plate_facing,
    robot_mjcf,
    target_texture,
    to_mujoco,
)
from tiltrack.sim import layout as L  # noqa: N812
from tiltrack.sim.world import WorldStep

__all__ = ["SETTLE_S", "MujocoWorld", "periods_substeps"]

SETTLE_S = 0.5
"""[s] The robot settles on the floor this long before the run starts."""


def periods_substeps(dt: float, timestep: float) -> int:
    """Physics steps per control period: the nearest whole number, at least one.

    Parameters
    ----------
    dt : float
        The control period [s].
    timestep : float
        The physics step asked for [s] (`params.World.timestep`).

    Returns
    -------
    int
        Steps per period; each then lasts dt / steps.
    """
    return max(1, round(dt / timestep))


class _Trial:
    """One trial's model, data and what the loop needs of them."""

    def __init__(self, scenario: Scenario) -> None:
        s, w = scenario, scenario.world
        self.scenario = s
        self.dt = s.simulation.dt
        self.substeps = periods_substeps(self.dt, w.timestep)
        texture = target_texture(s)
        self.model = mujoco.MjModel.from_xml_string(
            robot_mjcf(s), {} if texture is None else {TEXTURE_FILE: texture})
        self.model.opt.timestep = self.dt / self.substeps  # a period is whole steps
        self.data = mujoco.MjData(self.model)
        m = self.model
        joint = {name: m.joint(name) for name in JOINTS}
        self.qpos = {name: int(j.qposadr[0]) for name, j in joint.items()}
        self.actuator = {name: m.actuator(name).id for name in joint}
        self.camera = m.camera(CAMERA).id
        self.head = m.body("head").id
        self.base = m.body("base").id
        self.mocap = int(m.body_mocapid[m.body(TARGET).id])
        self.radius, self.head_height = w.wheel_radius, w.head_height
        self.position_servo = w.tilt_servo == "position"
        act = s.actuators
        self.tilt_range = (act.tilt_min, act.tilt_max)
        self.max_tilt_rate = act.max_tilt_rate
        self.motion = MOTION_CODES[s.target.motion]
        self.target_start, self.target_motion = L.target_motion(s.target)
        self.waypoints = L.waypoint_table(s.target)
        self.cam = s.camera
        self.width = s.target.width
        self.look = scene_of(s.vision.detector)

    def reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.qpos["tilt"]] = self.scenario.robot.tilt
        self.tilt_reference = self.scenario.robot.tilt
        # Settled on its wheels and casters before t = 0, the servos holding still: placed at
        # the contacts' edge, it would sink and slip through the first periods.
        d.ctrl[:] = 0.0
        if self.position_servo:
            d.ctrl[self.actuator["tilt"]] = self.tilt_reference
        mujoco.mj_step(m, d, nstep=max(1, round(SETTLE_S / m.opt.timestep)))
        d.time = 0.0
        self.k = 0
        self.heading = self.scenario.robot.theta
        self.target_heading = self.scenario.target.heading
        self._place_target()
        self.wheel_angles = self._wheel_angles()

    def _wheel_angles(self) -> NDArray[np.float64]:
        q = self.data.qpos
        return np.array([q[self.qpos["wheel_right"]], q[self.qpos["wheel_left"]]])

    def _place_target(self) -> None:
        """The target at this step's time, and every frame's pose for it (kinematics only)."""
        state = target_state(self.k * self.dt, self.motion, self.target_start,
                             self.target_motion, self.waypoints)
        self.target = np.array(state, np.float64)
        d = self.data
        d.mocap_pos[self.mocap] = to_mujoco(state[0], state[1], state[2], self.head_height)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        if self.look in ("marker", "face"):  # a plate: turned as its print is seen
            if state[3] ** 2 + state[5] ** 2 > 1e-12:  # a moving target faces where it goes
                self.target_heading = math.atan2(state[3], state[5])
            forward, left, up = d.cam_xpos[self.camera]
            yaw = plate_facing(self.look, (state[0], state[1], state[2]), self.target_heading,
                               (left, up - self.head_height, forward))
            d.mocap_quat[self.mocap] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            mujoco.mj_kinematics(self.model, d)

    def advance(self, right: float, left: float, tilt_rate: float) -> None:
        d, a = self.data, self.actuator
        d.ctrl[a["wheel_right"]] = right / self.radius
        d.ctrl[a["wheel_left"]] = left / self.radius
        rate = min(max(tilt_rate, -self.max_tilt_rate), self.max_tilt_rate)
        if self.position_servo:  # a hobby servo: the command integrated into an angle
            lo, hi = self.tilt_range
            self.tilt_reference = min(max(self.tilt_reference + rate * self.dt, lo), hi)
            d.ctrl[a["tilt"]] = self.tilt_reference
        else:
            d.ctrl[a["tilt"]] = rate
        mujoco.mj_step(self.model, d, nstep=self.substeps)
        self.k += 1
        self._place_target()

    def encoders(self) -> NDArray[np.float64]:
        """The wheels' rim speeds over the last period from their turns [m/s]."""
        angles = self._wheel_angles()
        speeds = (angles - self.wheel_angles) * self.radius / self.dt
        self.wheel_angles = angles
        return speeds

    def truth(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(pose (z, x, theta, phi), exact features) in the paper's frame."""
        d = self.data
        head = d.xpos[self.head]
        qw, qx, qy, qz = d.xquat[self.base]
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        # Unwrapped, as eq. 1's heading is: the nearest turn to the last one.
        self.heading += math.remainder(yaw - self.heading, 2.0 * math.pi)
        pose = np.array([head[0], head[1], self.heading, d.qpos[self.qpos["tilt"]]])
        # eq. 2 in MuJoCo's camera frame (x right, y up, looking along -z).
        rotation = d.cam_xmat[self.camera].reshape(3, 3)
        right, up, back = rotation.T @ (d.mocap_pos[self.mocap] - d.cam_xpos[self.camera])
        x_c, y_c, z_c = -right, up, -back
        if z_c > MIN_DEPTH:
            features = np.array(features_from_camera(x_c, y_c, z_c, self.cam.fx, self.cam.fy,
                                                     self.width), np.float64)
        else:
            features = np.full(3, np.nan)
        return pose, features


class MujocoWorld:
    """The trials' robots in MuJoCo, one model each (`physics.mjcf.robot_mjcf`).

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per trial, each with its own `[world]` physics.
    first_trial : int
        Their place in a larger batch (the physics draws nothing at random).
    """

    def __init__(self, scenarios: Sequence[Scenario], first_trial: int = 0) -> None:
        self.trials = [_Trial(s) for s in scenarios]

    def reset(self) -> WorldStep:
        for trial in self.trials:
            trial.reset()
        return self._step(np.zeros((len(self.trials), 2)))

    def advance(self, wheel_speeds: NDArray[np.float64],
                tilt_command: NDArray[np.float64]) -> WorldStep:
        for i, trial in enumerate(self.trials):
            trial.advance(float(wheel_speeds[i, 0]), float(wheel_speeds[i, 1]),
                          float(tilt_command[i]))
        return self._step(np.array([trial.encoders() for trial in self.trials]))

    def _step(self, wheel_speeds: NDArray[np.float64]) -> WorldStep:
        truths = [trial.truth() for trial in self.trials]
        return WorldStep(np.array([pose for pose, _ in truths]),
                         np.array([trial.target for trial in self.trials]),
                         np.array([features for _, features in truths]), wheel_speeds,
                         np.zeros(len(self.trials), np.bool_))
