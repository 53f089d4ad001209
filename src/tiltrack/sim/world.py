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

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from tiltrack.extras import entry_point, install_hint
from tiltrack.params import ParameterError, Scenario

__all__ = ["ENGINES", "Engine", "World", "WorldStep", "batch_engine", "physics_world",
           "scene_camera"]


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


class Engine(NamedTuple):
    """Where a world and its camera are built: ``"module:name"``, imported only when a scenario
    names the engine (so this layer imports neither, and an absent extra costs nothing)."""

    world: str
    """Called with (scenarios, first_trial), gives a `World`; '' for one compiled into the loop."""
    camera: str
    """Called with (scenario, trial, sink, buffers), gives the camera that renders the trial and
    detects the target in its frames."""
    extra: str
    """The optional extra the world needs."""


ENGINES = {
    "kinematic": Engine("", "tiltrack.vision.camera:rendered_camera", "vision"),
    "mujoco": Engine("tiltrack.physics.world:MujocoWorld", "tiltrack.physics.camera:mujoco_camera",
                     "physics"),
}
"""The worlds a scenario's ``[world] engine`` names: where each and its camera are built."""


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
    engine = ENGINES[batch_engine(scenarios)]
    if not engine.world:
        return None
    try:
        build = entry_point(engine.world)
    except ImportError as exc:
        raise ParameterError(f"world.engine: needs the {engine.extra} extra "
                             f"({install_hint(engine.extra)}): {exc}") from exc
    world: World = build(scenarios, first_trial)
    return world


def scene_camera(scenario: Scenario, trial: int, sink: Callable[[Any], None] | None = None,
                 buffers: Callable[[], NDArray[np.uint8] | None] | None = None) -> Any:
    """A simulated trial's camera, as its world renders it: drawn from the true state in the
    kinematic world (`tiltrack.vision.camera.RenderedCamera`), rendered by MuJoCo
    (`tiltrack.physics.camera.MujocoCamera`, bound to the trial by the loop) in its.

    Parameters
    ----------
    scenario : Scenario
        The trial's scenario: its [world] engine and [vision] detector.
    trial : int
        Its index in the batch (the drawn scene's seed).
    sink : callable, optional
        Called with each frame's `tiltrack.vision.camera.FrameInfo`.
    buffers : callable, optional
        Gives the array to render the next frame into, or None for a new one.

    Returns
    -------
    RenderedCamera or MujocoCamera

    Raises
    ------
    ImportError
        Where the vision extra (or the engine's) is not installed.
    """
    camera = entry_point(ENGINES[scenario.world.engine].camera)
    return camera(scenario, trial, sink, buffers)
