"""The console's hand on a robot's controller: the emergency stop, pause, set points and gains.

`ConsoleOperator` is a `tiltrack.sim.loop.LoopController` around the onboard controller
(`tiltrack.control.controller.ControllerStepper`): a console's commands (`protocol.Command`)
change what it does from the next step on, and never wait on the loop or hold it up. The
emergency stop zeroes the commands at once and stays latched until a resume; a pause holds the
robot still while the controller keeps its estimate; a change of parameters goes through the
same checks as a ROS parameter (`tiltrack.control.settings.apply_parameters`), and a refusal is its
one-line reason, the controller unchanged.
"""

import dataclasses
import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiltrack.console.protocol import Command
from tiltrack.control.controller import STEP_OUTPUT, ControllerStepper
from tiltrack.control.modes import MODE_NAMES, STATUS_STOPPED
from tiltrack.control.settings import ROS_PARAMETERS, NodeSettings, apply_parameters
from tiltrack.params import ParameterError, Scenario
from tiltrack.sim.loop import Delivery

__all__ = ["Applied", "ConsoleOperator", "page_state", "step_state", "with_sections_of"]


@dataclasses.dataclass(frozen=True)
class Applied:
    """One command a console sent, as the operator took it.

    Attributes
    ----------
    before_step : int
        The steps done when it came: it acts from step `before_step` on (counted from 0).
    command : Command
    refused : str or None
        Why it was refused; None: carried out.
    """

    before_step: int
    command: Command
    refused: str | None


class ConsoleOperator:
    """One robot's controller, as a console operates it (a `LoopController` of one trial).

    Parameters
    ----------
    scenario : Scenario
        The controller's belief and settings.

    Attributes
    ----------
    scenario : Scenario
        The belief now (after the parameters set).
    stopped : bool
        The emergency stop is latched.
    paused : bool
        Tracking is paused.
    aim : callable or None
        What a click on the image does, given the pixel (`process.ConsoleProcess.aim`): None
        when done, else why not; None: this source takes no aim.
    log : list of Applied
        Every command carried out or refused, in order, with the step it came before.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.stepper = ControllerStepper(scenario)
        self.stopped = False
        self.paused = False
        self.aim: Callable[[tuple[float, float]], str | None] | None = None
        self.log: list[Applied] = []
        self._steps = 0
        self._node = NodeSettings()
        self._output = np.zeros(1, STEP_OUTPUT)
        # A console's thread applies, the loop's steps: one at a time (an apply takes
        # microseconds; the loop never waits on a connection).
        self._lock = threading.Lock()

    def apply(self, command: Command) -> str | None:
        """Carry out a console's command from the next step on.

        Parameters
        ----------
        command : Command
            'stop', 'resume', 'pause', 'track' or 'set'.

        Returns
        -------
        str or None
            None when done; else why it was refused, in one line.
        """
        with self._lock:
            reason = self._apply(command)
            self.log.append(Applied(self._steps, command, reason))
            return reason

    def _apply(self, command: Command) -> str | None:
        if command.kind == "stop":
            self.stopped = True
        elif command.kind == "resume":
            if self.stopped:
                self.stepper.reset_command()  # the limits start from rest
            self.stopped = False
        elif command.kind == "pause":
            self.paused = True
        elif command.kind == "track":
            if self.paused:
                self.stepper.reset_command()
            self.paused = False
        elif command.kind == "set":
            try:
                belief, _ = apply_parameters(self.scenario, self._node, command.parameters)
            except ParameterError as exc:
                return str(exc)
            # The controller's settings change; its belief of where things started does not
            # (apply_parameters re-anchors the start, which only a ROS node's belief uses).
            self.scenario = with_sections_of(self.scenario, belief, command.parameters)
            self.stepper.set_scenario(self.scenario)
        elif command.kind == "aim" and self.aim is not None and command.pixel is not None:
            return self.aim(command.pixel)
        else:
            return f"{command.kind}: not taken by this source"
        return None

    def state(self, t: float, record: NDArray[np.void]) -> dict[str, Any]:
        """What the console's page shows of one step (`page_state`).

        Parameters
        ----------
        t : float
            The step's time [s].
        record : ndarray of STEP_OUTPUT, shape ()
            The step's output.

        Returns
        -------
        dict
        """
        return step_state(t, record, self.scenario, self.stopped, self.paused)

    def step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
             tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]) -> NDArray[np.void]:
        """The commands for this period (`LoopController`), zero while stopped or paused.

        Parameters
        ----------
        t, dt : float
            Now and the period [s].
        delivery : Delivery
            The measurement that arrived (one trial).
        odometry : ndarray, shape (1, 3)
            (z, x, theta) by odometry.
        tilt : ndarray, shape (1,)
            phi [rad].
        true_velocity : ndarray, shape (1, 3)
            The target's velocity (estimator 'true').

        Returns
        -------
        ndarray of STEP_OUTPUT, shape (1,)
        """
        with self._lock:
            self._steps += 1
            return self._step(t, dt, delivery, odometry, tilt, true_velocity)

    def _step(self, t: float, dt: float, delivery: Delivery, odometry: NDArray[np.float64],
              tilt: NDArray[np.float64], true_velocity: NDArray[np.float64]) -> NDArray[np.void]:
        features = delivery.features[0] if delivery.valid[0] else None
        out = self.stepper.step(t, dt, features, float(delivery.capture_time[0]),
                                tuple(delivery.capture_pose[0]), tuple(odometry[0]),
                                float(tilt[0]), tuple(true_velocity[0]))
        self._output[0] = out
        if self.stopped or self.paused:
            self._output[0]["command"] = 0.0
            self._output[0]["status"] = STATUS_STOPPED
            self.stepper.reset_command()  # what the robot got was zero
        return self._output


def _finite_or_none(value: Any) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def step_state(t: float, record: NDArray[np.void], scenario: Scenario, stopped: bool,
               paused: bool) -> dict[str, Any]:
    """The state the console's page shows of one controller step (`page_state`).

    Parameters
    ----------
    t : float
        The step's time [s].
    record : ndarray of STEP_OUTPUT, shape ()
        The step's output.
    scenario : Scenario
        The controller's settings now.
    stopped, paused : bool
        The emergency stop is latched; tracking is paused.

    Returns
    -------
    dict
    """
    return page_state(t, MODE_NAMES[int(record["mode"])], float(record["si"]),
                      record["features"], record["command"], record["velocity"], scenario,
                      stopped, paused)


def page_state(t: float, mode: str, si: float | None, features: Any, command: Any,
               velocity: Any, scenario: Scenario, stopped: bool, paused: bool
               ) -> dict[str, Any]:
    """The state the console's page shows, JSON-safe (NaN and None as null), whatever the
    source (the loop's step, a ROS controller node's diagnostics).

    Parameters
    ----------
    t : float
        Its time [s].
    mode : str
        One of `tiltrack.control.modes.MODE_NAMES`, or what the source says before one.
    si : float or None
        SI of eq. 11 [px].
    features : sequence of 3 float or None
        (x_i, y_i, d_x) the law used [px].
    command : sequence of 3 float
        (v, w, w_t) [m/s, rad/s, rad/s].
    velocity : sequence of 3 float or None
        The target velocity fed forward [m/s].
    scenario : Scenario
        The controller's settings now: desired, gains, switch threshold.
    stopped, paused : bool
        The emergency stop is latched; tracking is paused.

    Returns
    -------
    dict
        t, mode, si and si_threshold [px]; the features, the desired ones and the errors
        X_e = desired - features (eq. 6) [px]; the command; the velocity; rho and beta;
        stopped and paused.
    """
    c = scenario.controller
    seen = [_finite_or_none(v) for v in features]
    return {
        "t": float(t), "mode": mode, "si": _finite_or_none(si),
        "si_threshold": float(scenario.supervisor.si_threshold),
        "features": seen, "desired": [float(v) for v in c.desired],
        "errors": [None if f is None else d - f for f, d in zip(seen, c.desired, strict=True)],
        "command": [float(v) for v in command],
        "velocity": [_finite_or_none(v) for v in velocity],
        "rho": [float(v) for v in c.rho], "beta": [float(v) for v in c.beta],
        "stopped": stopped, "paused": paused}


def with_sections_of(scenario: Scenario, changed: Scenario, names: Any) -> Scenario:
    """`scenario` with the sections that `names` (ROS parameter names) touch taken from
    `changed` (a console's set changes the controller's settings, nothing else).

    Parameters
    ----------
    scenario, changed : Scenario
    names : iterable of str
        Keys of `tiltrack.control.settings.ROS_PARAMETERS`.

    Returns
    -------
    Scenario
    """
    sections = {ROS_PARAMETERS[name][0] for name in names}
    return dataclasses.replace(scenario, **{s: getattr(changed, s) for s in sections})
