"""The paper's law (eq. 12, with the project's tracker, supervisor and limits: the onboard
controller's step, `tiltrack.control.controller.ControllerStepper`) as a policy of
``tiltrack/Track-v0``; any other controller kind (a baseline, the learned one) alike."""

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["PaperPolicy"]


class PaperPolicy:
    """Maps a step's observation and info to the action the onboard controller would take.

    It is stateful (the controller's tracker and filter): call `reset` when its environment
    resets. It reads what the info carries, as the onboard controller reads it: the delivered
    features and whether they are valid, their capture time and pose, the odometry, the tilt and
    the target's true velocity (fed forward by the estimator 'true' only).

    Parameters
    ----------
    env : TrackEnv
        The environment it drives (its scenario, its action space's kind and scale).
    kind : str, optional
        The controller (`[controller] kind`): the scenario's by default (eq. 12 unless it names
        another), else a baseline or 'learned', with the scenario's gains.
    """

    def __init__(self, env: Any, kind: str | None = None) -> None:
        self.trials = env.unwrapped.trials
        scenario = self.trials.scenario
        if kind is not None:
            scenario = dataclasses.replace(scenario, controller=dataclasses.replace(
                scenario.controller, kind=kind))  # (checked: a kind not registered is refused)
        self.scenario = scenario
        self.reset()

    def reset(self) -> None:
        """A new episode: the controller from its initial state."""
        from tiltrack.control.controller import ControllerStepper

        self.stepper = ControllerStepper(self.scenario)
        self.last: np.void | None = None

    def __call__(self, observation: NDArray[np.float64], info: dict[str, Any]
                 ) -> NDArray[np.float64]:
        """The action for this step.

        Parameters
        ----------
        observation : ndarray, shape (8,)
            Not read: the info holds the controller's inputs at full precision.
        info : dict
            The step's info (`tiltrack.gym.env`).

        Returns
        -------
        ndarray, shape (3,)
            In the action space (the controller's command over the action's scale).
        """
        trials = self.trials
        out = self.stepper.step(float(info["time"]), trials.dt,
                                info["features"] if info["valid"] else None,
                                float(info["capture_time"]), tuple(info["capture_pose"]),
                                tuple(info["odometry"]), float(info["tilt"]),
                                tuple(info["true_velocity"]))
        self.last = out
        v, w, w_t = (float(c) for c in out["command"])
        if trials.action == "wheels":
            command = np.array([v + 0.5 * w * trials.base, v - 0.5 * w * trials.base, w_t])
        else:
            command = np.array([v, w, w_t])
        scaled: NDArray[np.float64] = command / trials.scale
        return scaled
