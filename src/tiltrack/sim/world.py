"""The world around the loop: what moves the robot, its tilt joint and the target, and what
the camera would see exactly.

A world is reset from the trials' scenarios (and their seeds), then advanced one control
period at a time under the wheel speeds and tilt command that the actuators applied
(design notes sec. 7). Each call returns a `WorldStep`: the true pose, the tilt, the target
and the exact features in the world's own camera, and the wheel speeds the robot's encoders
measured, from which the loop keeps the odometry.

Two worlds implement it:
- the kinematic world, the paper's eq. 1 with the true parameters. The loop compiles it into
  its own kernels (`tiltrack.sim.loop`, fused with the other phases); `loop.KinematicWorld`
  is the same code through this protocol;
- MuJoCo (`tiltrack.physics`, the `physics` extra): wheels and a body with mass, motors, a
  floor with friction, a tilt servo, stepped between the loop's compiled phases.
"""

import importlib
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from tiltrack.params import ParameterError, Scenario

__all__ = ["ENGINES", "World", "WorldStep", "batch_engine", "physics_world"]


class WorldStep(NamedTuple):
    """A world's truth at the start of a control period, for each trial.

    Attributes
    ----------
    pose : ndarray, shape (n, 4)
        The robot's true (z, x, theta) [m, m, rad] and tilt phi [rad] (paper frame).
    target : ndarray, shape (n, 6)
        The target's centre (x, y, z) [m] and velocity [m/s].
    features : ndarray, shape (n, 3)
        The exact (x_i, y_i, d_x) in the world's own camera (eq. 2) [px]; NaN where the target
        is behind it.
    wheel_speeds : ndarray, shape (n, 2)
        The (right, left) rim speeds over the last period as the robot's encoders measure them,
        through the nominal wheel radius [m/s] (zeros at the reset).
    slip_free : ndarray of bool, shape (n,)
        The robot moved by exactly the arc its encoders read, on its true wheel base (eq. 1:
        the kinematic world's; never a physics engine's). Where the odometry's wheel base is
        the true one and it started from the true pose, the loop then takes the true pose for
        it, as the fused loop does.
    """

    pose: NDArray[np.float64]
    target: NDArray[np.float64]
    features: NDArray[np.float64]
    wheel_speeds: NDArray[np.float64]
    slip_free: NDArray[np.bool_]


class World(Protocol):
    """A world in Python for a batch of trials."""

    def reset(self) -> WorldStep:
        """Back to the scenarios' start: the truth at t = 0."""
        ...

    def advance(self, wheel_speeds: NDArray[np.float64],
                tilt_command: NDArray[np.float64]) -> WorldStep:
        """One control period under the applied (right, left) wheel speeds [m/s], shape
        (n, 2), and tilt-rate commands [rad/s], shape (n,): the truth at its end."""
        ...


ENGINES = {
    "kinematic": "",  # compiled into the loop
    "mujoco": "tiltrack.physics.world:MujocoWorld",
}
"""The worlds a scenario's ``[world] engine`` names: where each is built."""


def batch_engine(scenarios: Sequence[Scenario]) -> str:
    """The engine a batch's trials share.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The batch's trials.

    Returns
    -------
    str
        Their `[world] engine` ('kinematic' for an empty batch).

    Raises
    ------
    ParameterError
        For trials of different engines.
    """
    engines = {s.world.engine for s in scenarios}
    if len(engines) > 1:
        raise ParameterError(f"world.engine: all trials of a batch must share it (got "
                             f"{', '.join(sorted(engines))})")
    return engines.pop() if engines else "kinematic"


def physics_world(scenarios: Sequence[Scenario], first_trial: int = 0) -> World | None:
    """The world in Python for these trials; None for the kinematic world (compiled).

    Parameters
    ----------
    scenarios : sequence of Scenario
        The trials, of one engine (`batch_engine`).
    first_trial : int
        Their place in a larger batch.

    Returns
    -------
    World or None
        Built from `ENGINES`.

    Raises
    ------
    ParameterError
        For an engine whose extra is not installed.
    """
    where = ENGINES[batch_engine(scenarios)]
    if not where:
        return None
    module, name = where.split(":")
    try:
        built = importlib.import_module(module)
    except ImportError as exc:
        from tiltrack.extras import install_hint

        raise ParameterError(f"world.engine: needs the physics extra "
                             f"({install_hint('physics')}): {exc}") from exc
    world: World = getattr(built, name)(scenarios, first_trial)
    return world
